"""The estimator node's inputs as rclpy hands them: CDR bytes, each judged by its stamp before it
is decoded (issue 11), then given to the `stream.SensorStream` (issue 30: what estimator_node
did by hand).

Pure (the contract's decoders, no rclpy). The sensors come in the registry's order
(tripod_scenario.sensors.SENSORS): the node subscribes to the sensors that wait (IMU, base
pose) before the one that steps the filter (/joint_states), so in one process their samples,
published before /joint_states, are taken at the same step (a lock-step run is reproducible).
Every method raises tripod_common.errors.MessageError for a sample the stream refuses or a
message that does not decode; the node counts it as a rejection of the sensor's topic.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from tripod_estimator.status import EventCounts
from tripod_estimator.stream import STEPPING, Estimate, SensorStream
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import topics
from tripod_msgs_py.cdr import cdr_leading_stamp_ns, cdr_stamp_s
from tripod_scenario.sensors import SENSORS


@dataclass(frozen=True)
class SensorInput:
    """One sensor's subscription: its name in the registry, its topic, whether it steps."""

    sensor: str
    topic: str
    steps: bool


# in the registry's order (see the module docstring)
SENSOR_INPUTS = tuple(SensorInput(s.name, topics.SENSOR_TOPICS[s.name], s.steps) for s in SENSORS)
# the inputs a second publisher of would be a second run (graph.SourceCheck, issue 18)
SOURCES = (topics.CLOCK, *(s.topic for s in SENSOR_INPUTS))


@dataclass(frozen=True)
class Step:
    """What an encoder sample did: the estimate to answer with (None: a re-sent sample, to
    answer again with the last one, filtered once), its stamp as sent, in ns (echoed exactly
    in the answer), and what the node warns of (`status.EventCounts`, throttled)."""

    estimate: Estimate | None
    stamp_ns: int
    warnings: tuple[str, ...] = ()  # the filter's recoveries since they were last said


class EstimatorInputs:
    """The samples and commands of the node (CDR bytes) into ``stream``, judged against the
    sim clock the node's clock guard last took (`clock`; None: none, as before the first
    /clock or without ``use_sim_time``)."""

    def __init__(self, stream: SensorStream, *, predict_ahead: bool):
        self.stream = stream
        self.predict_ahead = predict_ahead
        self.now_s: float | None = None
        self._events = EventCounts()  # the filter's recoveries, said when they grow
        # a waiting sensor's decoder, (t_s, z) of its CDR, by its name
        self._decode = {s.sensor: conv.SAMPLE_FROM_CDR[s.sensor] for s in SENSOR_INPUTS
                        if not s.steps}

    def clock(self, t_s: float) -> None:
        """A /clock the guard took (rclpy's own clock costs 6 µs a read: kept here)."""
        self.now_s = t_s

    def parameters_set(self, parameters: Iterable) -> None:
        """Parameters (name, value) set on the node: ``use_sim_time`` false stops the
        TimeSource taking /clock, so the sim clock kept is forgotten."""
        for p in parameters:
            if p.name == "use_sim_time" and not p.value:
                self.now_s = None

    def sample(self, sensor: str, data: bytes) -> bool:
        """A sample of a sensor that waits (IMU, base pose): kept for the step of its stamp;
        False for one the stream does not take (a copy, a late one: counted there)."""
        now_s = self.now_s
        if not self.stream.admits(sensor, cdr_stamp_s(data), now_s=now_s):
            return False
        t_s, z = self._decode[sensor](data)
        return self.stream.take(sensor, t_s, z, now_s=now_s)

    def joints(self, data: bytes, *, before: Callable[[], None]) -> Step | None:
        """An encoder sample (/joint_states): the filter's step; None if the stream does not
        take it. ``before()`` runs once it is admitted, before it is decoded and filtered
        (the node takes the parameter changes accepted since the last sample)."""
        now_s = self.now_s
        if not self.stream.admits(STEPPING, cdr_stamp_s(data), now_s=now_s):
            return None
        before()
        t_s, z, effort = conv.encoder_measurement_from_cdr(data)
        est = self.stream.joints(t_s, z, effort, now_s=now_s)
        ukf = self.stream.ukf
        warnings = () if est is None or ukf is None else tuple(
            f"UKF {what} ({n} so far): {event}" for what, n, event in self._events.news(ukf))
        return Step(est, cdr_leading_stamp_ns(data), warnings)

    def answered(self) -> None:
        """After the answer to a step went out: while periods come late, the prediction of
        the held torque too (`SensorStream.predict_held`; with ``predict_ahead`` only)."""
        if self.predict_ahead:
            self.stream.predict_held()

    def command(self, data: bytes, *, before: Callable[[], None]) -> bool:
        """The controller's answer to the last estimate (/controller/effort_commands): the
        coming period predicted now, before its /joint_states; judged by its stamp first (any
        other costs a stamp read). ``before()`` runs once it is wanted, before it is decoded
        (the period predicted ahead is the next one). False if the stream does not take it
        (by its stamp, undecoded; or, decoded, any after the first of a step)."""
        t_s = cdr_stamp_s(data)
        if not self.stream.wants_command(t_s):
            return False
        before()
        _, tau = conv.effort_command_from_cdr(data)
        return self.stream.command(t_s, tau)

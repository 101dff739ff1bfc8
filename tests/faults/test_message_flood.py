"""Issue 7, case 2: a flood of valid messages, 10 kHz, from another process; issue 17: each
flood compared with quiet phases of the same run, at the rate the simulator actually runs.

Into the simulator (free run at real time, 500 Hz, a stand-in controller answering every
measurement): stale effort commands. Into the estimator: IMU copies, while the test feeds
the sensor stream at the pace of a lock-step run (each /imu and /joint_states sample after
the estimate answering the last: the estimator alone costs about 1.25 ms a period, more
than a loaded 2-core machine leaves it at 500 Hz of wall time beside the test's own nodes).
Each run alternates quiet and flooded phases of 250 control periods, so that the load of
the machine weighs on both alike, and compares them in counts: periods stepped and late,
samples answered, IMU samples used. Beside the comparison: the flood's commands are refused
(never applied), its IMU publisher is reported as a second source, the memory stays bounded,
and nothing queues without limit: the subscriptions keep the last few messages (KEEP_LAST,
qos.py) and, once the flood ends, the nodes stop receiving within a few.
"""
from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time

import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from sensor_msgs.msg import Imu, JointState

from tests.faults_support import Pipeline, Probe, node_args
from tests.harness import spin_until
from tripod_description import ACTUATED, RobotModel
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics

FLOOD_HZ = 10_000
PERIOD_S = 0.002       # the control period: the simulator's rate at real time
BLOCK_PERIODS = 250    # periods of each quiet or flooded phase (0.5 s at real time)
PAIRS = 2              # quiet + flooded phase pairs per run
FLOODED_MESSAGES = 2000  # flood messages the imu flooder sends over its phases (at least)
RSS_GROWTH_LIMIT_MB = 30.0  # 20 000 messages kept in Python would be ~40 MB or more

# The flooder, another process: at FLOOD_HZ while on, either zero effort commands stamped
# 0.0 (valid messages, older than any held command) or IMU samples stamped with the newest
# /joint_states it has read (valid copies, each refused as a copy or as stale); SIGUSR1
# switches it on and off (it starts off), SIGINT ends it. Paced by sleeping: its cost to
# the machine is its messages, not a core kept spinning.
FLOODER = r'''
import signal, sys, time
import numpy as np
import rclpy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu, JointState
from tripod_msgs_py import conversions as conv, qos, topics
mode, rate_hz = sys.argv[1], float(sys.argv[2])
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
# SIGINT stops the loop below, by a flag: a KeyboardInterrupt raised inside rclpy's take
# of a message surfaced as "Unable to convert call argument" instead (even where SIGINT was
# inherited as ignored, a background job, this handler is installed)
stop = [False]
signal.signal(signal.SIGINT, lambda *_: stop.__setitem__(0, True))
on = [False, 0.0, 0]  # flooding, since (monotonic s), sent at that time
def toggle(*_):
    on[:] = [not on[0], time.monotonic(), sent]
signal.signal(signal.SIGUSR1, toggle)
node = rclpy.create_node("flooder")
latest = [0.0]
if mode == "commands":
    pub = node.create_publisher(JointState, topics.CONTROLLER_EFFORT_COMMANDS, qos.COMMAND_QOS)
    msg = conv.effort_command_to_msg(0.0, np.zeros(12))
    make = lambda: msg
else:
    pub = node.create_publisher(Imu, topics.IMU, qos.SENSOR_QOS)
    node.create_subscription(JointState, topics.JOINT_STATES,
                             lambda m: latest.__setitem__(0, conv.stamp_to_s(m.header.stamp)),
                             qos.SENSOR_QOS)
    eye = np.eye(3) * 1e-4
    make = lambda: conv.imu_to_msg(latest[0], [1, 0, 0, 0], [0, 0, 0], [0, 0, 9.81],
                                   orientation_cov=eye, angular_velocity_cov=eye,
                                   linear_acceleration_cov=eye)
while pub.get_subscription_count() == 0:
    rclpy.spin_once(node, timeout_sec=0.01)
print("ready", flush=True)
sent = 0


def read_stamps():
    # the stamps the flood copies; a signal landing inside rclpy's take of a message can fail
    # that take ("Unable to convert call argument"): that sample is skipped, not fatal
    try:
        rclpy.spin_once(node, timeout_sec=0.0)
    except RuntimeError:
        pass


try:
    while not stop[0]:
        if on[0] and sent - on[2] < (time.monotonic() - on[1]) * rate_hz:
            pub.publish(make())
            sent += 1
            if mode != "commands" and sent % 20 == 0:
                read_stamps()
        else:
            if mode != "commands":
                read_stamps()
            time.sleep(0.0005)
except KeyboardInterrupt:  # the test has seen enough
    pass
print("sent", sent, flush=True)
node.destroy_node()
rclpy.shutdown()
'''


def _rss_mb() -> float:
    with open(f"/proc/{os.getpid()}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS")


def _start(script: str, *args) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", script, *map(str, args)],
                            stdout=subprocess.PIPE, env=dict(os.environ))
    proc.output = b""
    return proc


def _read(proc: subprocess.Popen) -> str:
    fd = proc.stdout.fileno()
    while select.select([fd], [], [], 0)[0]:
        chunk = os.read(fd, 4096)
        if not chunk:
            break
        proc.output += chunk
    return proc.output.decode()


def _stop(proc: subprocess.Popen) -> int:
    """SIGINT the flooder; the number of messages it sent."""
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 0
    return int(_read(proc).split("sent")[-1].split()[0])


class StandInController(Node):
    """Answers each /joint_states with the torque ``tau`` stamped with the measurement's stamp
    (the controller's contract)."""

    def __init__(self, *, context, tau):
        super().__init__("stand_in_controller", context=context)
        self.tau = tau
        self._pub = self.create_publisher(JointState, topics.CONTROLLER_EFFORT_COMMANDS,
                                          qos.COMMAND_QOS)
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joints,
                                 qos.SENSOR_QOS)

    def _on_joints(self, msg) -> None:
        self._pub.publish(conv.effort_command_to_msg(msg.header.stamp, self.tau))


TAU = np.linspace(-0.3, 0.3, 12)  # the stand-in's torque, inside every ctrlrange
# The simulator's stepping rate under the flood against the quiet phases' (measured 0.94-1.49,
# six runs beside the other sessions' tests, load average 5-8 on 2 cores) is printed, not
# bounded: periods per wall second follow the machine's load (issue 26). README's requirement
# for a flood, at least half the quiet rate, is bench/faults.py's figure.


def test_command_flood_into_the_sim(ros_context):
    assert qos.COMMAND_QOS.history == HistoryPolicy.KEEP_LAST and qos.COMMAND_QOS.depth <= 100
    pipe = Pipeline(ros_context, node_args("--duration", "60", "--free-run",
                                           "--real-time-factor", "1.0", nodes=("sim_node",)))
    flooder = None
    try:
        probe = pipe.add(Probe(context=ros_context, skip=(topics.CONTROLLER_EFFORT_COMMANDS,)))
        probe.keep.add(topics.JOINT_STATES)
        ex, node = pipe.executor, pipe.nodes["sim_node"]
        sim = node.sim
        flooder = _start(FLOODER, "commands", FLOOD_HZ)
        assert spin_until(ex, lambda: "ready" in _read(flooder), 30.0), "flooder did not start"
        pipe.add(StandInController(context=ros_context, tau=TAU))
        # the stand-in's first answers start the free run (the flooder is off until then)
        assert spin_until(ex, lambda: sim.stepping.ever_commanded, 30.0)
        c = sim.counters
        phases = {"quiet": np.zeros(4), "flood": np.zeros(4)}  # periods, late, wall s, refused
        flood_stamps = []
        rss0 = None
        for _ in range(PAIRS):
            for name in ("quiet", "flood"):
                if name == "flood":
                    flooder.send_signal(signal.SIGUSR1)  # on; the first of it arrives
                    r0 = node.rejections.total
                    assert spin_until(ex, lambda: node.rejections.total > r0 + 20, 30.0)
                    rss0 = _rss_mb() if rss0 is None else rss0
                p0, late0, r0, w0 = c.periods, c.late_commands, node.rejections.total, \
                    time.monotonic()
                t0 = sim.t_s
                assert spin_until(ex, lambda: c.periods >= p0 + BLOCK_PERIODS, 120.0)
                phases[name] += (c.periods - p0, c.late_commands - late0,
                                 time.monotonic() - w0, node.rejections.total - r0)
                if name == "flood":
                    flood_stamps.append((t0, sim.t_s))
                    flooder.send_signal(signal.SIGUSR1)  # off
        rss1 = _rss_mb()
        sent = _stop(flooder)
        flooder = None
        received_at_end = node.runner.commands_received
        # what was in flight arrives; then nothing but the stand-in's answers (one a period)
        periods_end = c.periods
        assert spin_until(ex, lambda: c.periods >= periods_end + 50, 60.0)
        received_after = node.runner.commands_received - received_at_end - (c.periods - periods_end)
    finally:
        if flooder is not None:
            _stop(flooder)
        pipe.close()
    (pq, lq, wq, _), (pf, lf, wf, refused) = phases["quiet"], phases["flood"]
    rate_kept = (pf / wf) / (pq / wq)
    print(f"quiet: {pq:.0f} periods, {lq:.0f} late; flood: {pf:.0f} periods, {lf:.0f} late, "
          f"{refused:.0f} flood commands refused; stepping rate kept {rate_kept:.2f}; "
          f"sent {sent}; after the flood {received_after} beyond the answers")
    # it was a flood, and every command of it was refused by its stamp (older than the held
    # one): the flood never drove the robot, the torque applied stayed the stand-in's, or,
    # while its answers were pushed out of the queue for longer than the drives' command
    # timeout, the drives' own stance hold (issue 25; never the flood's zero torque)
    # (a flood counted against the loop's own periods, not the flooder's wall-clock rate:
    # more stale commands refused than periods stepped while it was on; measured 827 for 500
    # flooded periods at load average 11-14, thousands on a quieter machine; issue 26)
    assert refused > pf, (refused, pf)
    assert set(node.rejections.counts) == {f"{topics.CONTROLLER_EFFORT_COMMANDS}:stamp"}, \
        node.rejections.counts
    held = [m for m in probe.messages[topics.JOINT_STATES]
            if any(a < conv.stamp_to_s(m.header.stamp) <= b for a, b in flood_stamps)]
    # (the probe's share of the flooded periods' samples only sizes the evidence below, which
    # holds for every sample seen; its best-effort reader keeps fewer on a loaded machine:
    # measured 248 of 500 at load average 11-14)
    assert len(held) >= PAIRS * BLOCK_PERIODS // 4
    efforts = np.array([conv.encoders_from_msg(m).effort for m in held])
    by_drives = ~(efforts == TAU).all(axis=1)
    print(f"flooded periods on the drives' hold: {by_drives.sum()} of {len(held)} sent")
    assert by_drives.sum() <= sim.drives.hold_periods
    assert np.abs(efforts[by_drives]).max(axis=1).min(initial=1.0) > 0.5  # weight carried
    # the free run kept stepping under the flood: each flooded block counted its
    # BLOCK_PERIODS periods within the hang deadline above (its pace against the quiet
    # phases' is printed, bench/faults.py measures it; the share of periods whose answer came
    # in time is printed too: the flood's 20 commands a period push the stand-in's answer out
    # of the keep-last-10 queue: measured 114-366 of 500 periods late quiet and 482-500
    # flooded, on the loaded machine; README, "flood of valid messages"; the defence is the
    # second-source report)
    assert pf >= PAIRS * BLOCK_PERIODS, pf
    # bounded: a queue's depth plus what was in flight arrives after the flood, not the
    # thousands it sent (measured 6-16 at load average 6-9; the stand-in's own answers are
    # subtracted at one a period, which a loaded machine does not hold exactly: 2 x depth + 10)
    assert received_after <= 2 * qos.COMMAND_DEPTH + 10, received_after
    assert rss1 - rss0 < RSS_GROWTH_LIMIT_MB, (rss0, rss1)
    assert probe.non_finite == []


# The share of the estimator's steps that had an IMU sample of their stamp, flooded against
# quiet (quiet: every step). Measured 0.77-0.99 flooded beside the other sessions' tests at a
# load average of 4-8 on 2 cores, down to 0.51 at 6.7: the flooder's copies carry the newest
# stamp it has read, a period old while the next sample is on its way, and 20 of them a
# period push that good sample out of the keep-last-10 queue before it is read (the valid
# flood's real cost; the defence is the second-source report checked below). The bound, a
# quarter, guards against the flood taking over the filter's IMU input altogether.
IMU_KEPT = 0.25


def test_imu_flood_into_the_estimator(ros_context):
    """The estimator at the pace of a lock-step run (the simulator's actual rate there: each
    sample after the estimate answering the last), quiet and flooded phases alternating: it
    answers every sample exactly once in both, and uses the IMU sample of most steps under
    the flood (message counts and the filter's update counters)."""
    assert qos.SENSOR_QOS.history == HistoryPolicy.KEEP_LAST and qos.SENSOR_QOS.depth <= 100
    pipe = Pipeline(ros_context, {"estimator_node": ["--ros-args"]})
    flooder = None
    try:
        probe = pipe.add(Probe(context=ros_context, skip=(topics.IMU,)))
        ex, est = pipe.executor, pipe.nodes["estimator_node"]
        feeder = pipe.add(Node("sensor_feeder", context=ros_context))
        imu_pub = feeder.create_publisher(Imu, topics.IMU, qos.SENSOR_QOS)
        joints_pub = feeder.create_publisher(JointState, topics.JOINT_STATES, qos.SENSOR_QOS)
        q = RobotModel.load().stance_q()[ACTUATED]
        eye = np.eye(3) * 1e-4
        k = [0]

        def imu_count() -> int:
            return est.ukf.status.updates["imu"] + est.ukf.status.gated["imu"]

        def phase(n: int) -> tuple[int, int, int]:
            """n samples, each after the last one's estimate: (answered, IMU updates, IMU
            copies refused)."""
            a0, imu0, dup0 = probe.counts[topics.ESTIMATOR_STATE], imu_count(), \
                est.stream.duplicate_samples
            for _ in range(n):
                k[0] += 1
                t = k[0] * PERIOD_S
                imu_pub.publish(conv.imu_to_msg(t, [1, 0, 0, 0], [0, 0, 0], [0, 0, 9.81],
                                                orientation_cov=eye, angular_velocity_cov=eye,
                                                linear_acceleration_cov=eye))
                joints_pub.publish(conv.encoders_to_msg(t, q, np.zeros(12), np.zeros(12)))
                want = probe.counts[topics.ESTIMATOR_STATE] + 1
                assert spin_until(ex, lambda: probe.counts[topics.ESTIMATOR_STATE] >= want,
                                  30.0), k[0]
            return (probe.counts[topics.ESTIMATOR_STATE] - a0, imu_count() - imu0,
                    est.stream.duplicate_samples - dup0)
        flooder = _start(FLOODER, "imu", FLOOD_HZ)
        assert spin_until(ex, lambda: "ready" in _read(flooder), 30.0), "flooder did not start"
        # start-up first (the filter's first steps compile its kinematics, tens of MB that
        # stay): the growth measured is the flood's
        phase(25)
        rss0 = _rss_mb()
        phases = {"quiet": np.zeros(3, dtype=int), "flood": np.zeros(3, dtype=int)}
        for _ in range(PAIRS):
            phases["quiet"] += phase(BLOCK_PERIODS)
            flooder.send_signal(signal.SIGUSR1)  # on
            d0 = est.stream.duplicate_samples
            assert spin_until(ex, lambda: est.stream.duplicate_samples > d0 + 20, 30.0)
            phases["flood"] += phase(BLOCK_PERIODS)
            flooder.send_signal(signal.SIGUSR1)  # off
        second = [str(f) for f in est.sources.check()]  # the flooder: a second /imu source
        rss1 = _rss_mb()
        pending = {key: len(v) for key, v in est.stream.pending.items()}
        sent = _stop(flooder)
        flooder = None
    finally:
        if flooder is not None:
            _stop(flooder)
        pipe.close()
    (ans_q, imu_q, _), (ans_f, imu_f, refused) = phases["quiet"], phases["flood"]
    n = PAIRS * BLOCK_PERIODS
    print(f"quiet: {ans_q} answered, {imu_q} IMU updates; flood: {ans_f} answered, {imu_f} "
          f"IMU updates, {refused} IMU copies refused of {sent} sent")
    print("second sources:", second)
    assert sent >= FLOODED_MESSAGES  # it was a flood (the copies refused: printed)
    # the estimator names the flood's publisher as a second source of /imu (issue 18)
    assert any(topics.IMU in f for f in second), second
    # every sample answered exactly once, quiet or flooded
    assert ans_q == ans_f == n, (ans_q, ans_f)
    # quiet, each step used its IMU sample; flooded, most did. (A flood sample still in flight
    # when the flood is turned off may be taken once more at the next quiet block's first
    # step: seen once, 501 of 500, on a loaded machine; at most one a pair)
    assert n <= imu_q <= n + PAIRS, imu_q
    assert imu_f >= IMU_KEPT * imu_q, (imu_f, imu_q)
    # the IMU samples it keeps between steps are bounded (the newest few)
    assert max(pending.values()) <= 4
    assert rss1 - rss0 < RSS_GROWTH_LIMIT_MB, (rss0, rss1)
    assert probe.non_finite == []

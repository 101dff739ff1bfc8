"""Offline analysis of recordings: the paper's comparison figures (DESIGN.md section 7, issue 6).

Pure (no rclpy), and it reads recordings only: the CDR bytes are decoded with the definition
stored in the file (mcap_ros2) and go through the contract's ``*_from_msg`` conversions, so a
malformed message is reported, never used. `load_run` turns one file into time-aligned arrays
(`RunData`), `compute_metrics` into the figures of `METRIC_DEFINITIONS`.

Namespaces (issue 18): channels are read under their contract names, the run's namespace
stripped where a recording's names carry it (`Recording.contract_topics`); the run info gets
the run's ``namespace``.

Alignment: every stream is keyed by its message stamp (sim time). The reference, estimate and
encoder samples are matched to the ground truth sample of the same stamp (the reference with a
zero-order hold: the latest reference stamped at or before the truth sample).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Mapping, NamedTuple

import numpy as np
from mcap_ros2.decoder import DecoderFactory

from tripod_bringup.recording.mcap_file import (
    RecorderAccount,
    Recording,
    RecordingError,
    open_recording,
)
from tripod_common.errors import MessageError
from tripod_common.stamps import NS_PER_S
from tripod_description import RobotModel
from tripod_loop import metrics
from tripod_loop.metrics import (  # noqa: F401 (the analysis API re-exports them)
    METRIC_DEFINITIONS,
    AnalysisConfig,
    RunArrays,
    com_path,
    contact_points,
    foot_slip,
    json_safe,
    settling_time,
)
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import topics
from tripod_scenario.scenario import ScenarioConfig

STAMP_KEY_US = 1e6  # stamps are matched at 1 us resolution (sim stamps are ms multiples)
REQUIRED_TOPICS = (topics.GROUND_TRUTH_STATE, topics.CONTROLLER_REFERENCE,
                   topics.CONTROLLER_EFFORT_COMMANDS)

@dataclass(frozen=True)
class Stream:
    """Samples of one topic: stamps t_s [n], log times log_ns [n] and named arrays [n, ...]."""

    t_s: np.ndarray
    log_ns: np.ndarray
    values: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class RunData:
    """One recording, decoded: streams by topic, run info and the scenario timing used."""

    name: str
    run_info: Mapping[str, str]
    scenario: Mapping[str, float]
    scenario_source: str
    streams: Mapping[str, Stream]
    truncated: bool
    # the recorder's own account of what it lost (``tripod_recorder`` record); unknown where
    # the file has none
    recorder: RecorderAccount = field(default_factory=lambda: RecorderAccount.from_metadata(None))

    def stream(self, topic: str) -> Stream | None:
        s = self.streams.get(topic)
        return s if s is not None and len(s) else None


# --- reading --------------------------------------------------------------------------------

def _joint_reader(kind: str, from_cdr: bool) -> Callable:
    """A topic's reader: its message (``from_cdr`` False) or its CDR bytes -> (t_s, arrays),
    with the contract's checks (MessageError)."""
    coordinates = conv.coordinates_from_cdr if from_cdr else conv.coordinates_from_msg
    encoders = conv.encoders_from_cdr if from_cdr else conv.encoders_from_msg
    effort = conv.effort_command_from_cdr if from_cdr else conv.effort_command_from_msg

    def read(msg) -> tuple[float, dict]:
        if kind == "coords":
            a = coordinates(msg)
            return a.t_s, {"q": a.position, "qd": a.velocity}
        if kind == "encoders":
            a = encoders(msg)
            return a.t_s, {"q": a.position, "qd": a.velocity, "effort": a.effort}
        if kind == "effort":
            t_s, tau = effort(msg)
            return t_s, {"tau": tau}
        a = coordinates(msg, require=("effort",))
        return a.t_s, {"d": a.effort}
    return read


class TopicReader(NamedTuple):
    """How `load_run` reads a topic: its contract type, and its readers of the CDR bytes
    (the loop's own fast readers) and of a decoded message (a channel of another type)."""

    type_name: str
    from_cdr: Callable
    from_msg: Callable


def _topic_reader(kind: str, type_name: str = "sensor_msgs/msg/JointState") -> TopicReader:
    return TopicReader(type_name, _joint_reader(kind, True), _joint_reader(kind, False))


READERS: Mapping[str, TopicReader] = {
    topics.GROUND_TRUTH_STATE: _topic_reader("coords"),
    topics.CONTROLLER_REFERENCE: _topic_reader("coords"),
    topics.ESTIMATOR_STATE: _topic_reader("coords"),
    topics.JOINT_STATES: _topic_reader("encoders"),
    topics.CONTROLLER_EFFORT_COMMANDS: _topic_reader("effort"),
    topics.DISTURBANCE: _topic_reader("disturbance"),
    topics.CLOCK: TopicReader("rosgraph_msgs/msg/Clock",
                              lambda data: (conv.clock_from_cdr(data), {}),
                              lambda msg: (conv.clock_from_msg(msg), {})),
}


def _scenario(run_info: Mapping[str, str]) -> tuple[dict, str]:
    d = ScenarioConfig()
    keys = ("shock_start_s", "shock_end_s", "load_start_s", "square_side_m")
    out, source = {}, "run_info"
    for k in keys:
        try:
            out[k] = float(run_info[k])
        except (KeyError, ValueError):
            out[k] = float(getattr(d, k))
            source = "defaults of ScenarioConfig for " + ", ".join(
                x for x in keys if x not in run_info)
    # the plant's world (issue 28): recorded off its defaults only, flat ground without
    for k in TERRAIN_KEYS:
        if k in run_info:
            try:
                v = [float(x) for x in run_info[k].split()]
            except ValueError:
                continue
            out[k] = tuple(v) if isinstance(getattr(d, k), tuple) else v[0]
    return out, source


TERRAIN_KEYS = ("terrain_heights_m", "slope_deg", "slope_axis_deg", "foot_friction",
                "payload_mass_kg", "payload_attach_s", "payload_release_s")


def terrain_of(scenario: dict) -> ScenarioConfig | None:
    """The run's ground and payload as a ScenarioConfig, None on flat ground without one (or
    values no scenario takes: the pictures then draw tripod.xml's floor)."""
    kw = {k: scenario[k] for k in TERRAIN_KEYS if k in scenario}
    if not kw:
        return None
    try:
        return ScenarioConfig(**kw)
    except ValueError:
        return None


def load_run(recording: Recording, name: str | None = None) -> RunData:
    """Decode the topics of `READERS` of ``recording``; RecordingError naming the topic and
    message for a message that breaks the contract, or for a missing required topic."""
    factory = DecoderFactory()
    names = recording.contract_topics()  # recorded topic -> contract topic
    present = set(names.values())
    missing = [t for t in REQUIRED_TOPICS if t not in present]
    if missing:
        raise RecordingError(f"{recording.path}: no {', '.join(missing)} in the recording (it has "
                             f"{sorted(present) or 'no topics'}); analysis needs the ground "
                             f"truth, the reference and the commands")
    # channel id -> (contract topic, its reader of the message's bytes): the CDR bytes read
    # as the nodes read them (issue 24: mcap_ros2's decoding was most of an analysis), a
    # channel of another type decoded by its schema first (and refused by the contract)
    readers = {}
    for cid, ch in recording.channels.items():
        topic = names.get(ch.topic)
        if topic not in READERS:
            continue
        schema = recording.schemas[ch.schema_id]
        if schema.name == READERS[topic].type_name:
            readers[cid] = topic, READERS[topic].from_cdr
        else:
            decode, from_msg = factory.decoder_for(ch.message_encoding, schema), \
                READERS[topic].from_msg
            readers[cid] = topic, lambda data, _d=decode, _r=from_msg: _r(_d(data))
    rows: dict[str, list] = {t: [] for t in READERS}
    for m in recording.messages:
        topic, read = readers.get(m.channel_id, (None, None))
        if read is None:
            continue
        try:
            t_s, values = read(m.data)
        except MessageError as exc:
            raise RecordingError(f"{recording.path}: a message on {m.topic} at log time "
                                 f"{m.log_time_ns} ns breaks the contract: {exc}") from None
        except Exception as exc:  # a CDR buffer that does not match its schema
            raise RecordingError(f"{recording.path}: cannot decode a message on {m.topic} "
                                 f"({type(exc).__name__}: {exc})") from None
        rows[topic].append((t_s, m.log_time_ns, values))
    streams = {t: _stack(r) for t, r in rows.items()}
    for t in REQUIRED_TOPICS:
        if not len(streams[t]):
            raise RecordingError(f"{recording.path}: {t} has no messages; nothing to analyze")
    run_info = {**recording.run_info, "namespace": recording.namespace}
    scenario, source = _scenario(run_info)
    return RunData(name=name or recording.path.stem, run_info=run_info, scenario=scenario,
                   scenario_source=source, streams=streams, truncated=recording.truncated,
                   recorder=recording.recorder_account)


def _stack(rows: list) -> Stream:
    if not rows:
        return Stream(np.zeros(0), np.zeros(0, dtype=np.int64), {})
    rows = sorted(rows, key=lambda r: (r[0], r[1]))
    keys = rows[0][2].keys()
    return Stream(t_s=np.array([r[0] for r in rows]),
                  log_ns=np.array([r[1] for r in rows], dtype=np.int64),
                  values={k: np.array([r[2][k] for r in rows]) for k in keys})


def load_file(path, name: str | None = None) -> RunData:
    """`load_run` of `open_recording(path)` (a truncated file is refused)."""
    return load_run(open_recording(path), name)


# --- alignment ------------------------------------------------------------------------------

def _key(t_s: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(t_s) * STAMP_KEY_US).astype(np.int64)


def match_exact(t_query: np.ndarray, t_src: np.ndarray) -> np.ndarray:
    """Index into t_src of the sample with the same stamp as each query, −1 where none
    (the first of duplicates)."""
    kq, ks = _key(t_query), _key(t_src)
    order = np.argsort(ks, kind="stable")
    pos = np.searchsorted(ks[order], kq)
    pos = np.minimum(pos, len(ks) - 1) if len(ks) else pos
    out = np.full(len(kq), -1, dtype=np.int64)
    if len(ks):
        hit = ks[order][pos] == kq
        out[hit] = order[pos[hit]]
    return out


def match_hold(t_query: np.ndarray, t_src: np.ndarray) -> np.ndarray:
    """Index of the latest t_src stamped at or before each query (t_src sorted), −1 before
    the first."""
    return np.searchsorted(_key(t_src), _key(t_query), side="right") - 1


# --- metrics --------------------------------------------------------------------------------

def _truth_and_reference(run: RunData):
    """t [n], q, q̇ [n, 18] of the truth samples that have a reference, and q_d [n, 18]
    (the latest reference stamped at or before each)."""
    truth = run.stream(topics.GROUND_TRUTH_STATE)
    ref = run.stream(topics.CONTROLLER_REFERENCE)
    j = match_hold(truth.t_s, ref.t_s)
    ok = j >= 0
    if not ok.any():
        raise RecordingError(f"{run.name}: no ground-truth sample after the first reference")
    return truth.t_s[ok], truth.values["q"][ok], truth.values["qd"][ok], ref.values["q"][j[ok]]


def run_arrays(run: RunData) -> RunArrays:
    """The recording as the arrays of `tripod_loop.metrics` (every stream matched to the
    ground-truth stamps: the reference with a zero-order hold, the estimate and the encoders
    exactly)."""
    t, q, qd, q_ref = _truth_and_reference(run)

    def aligned(stream, key, width):
        if stream is None:
            return None
        out = np.full((len(t), width), np.nan)
        i = match_exact(stream.t_s, t)
        good = i >= 0
        out[i[good]] = stream.values[key][good]
        return out

    est, enc = run.stream(topics.ESTIMATOR_STATE), run.stream(topics.JOINT_STATES)
    cmd = run.stream(topics.CONTROLLER_EFFORT_COMMANDS)
    return RunArrays(
        t=t, q=q, qd=qd, q_ref=q_ref, tau_t=cmd.t_s, tau=cmd.values["tau"],
        scenario=run.scenario, controller=run.run_info.get("controller", "unknown"),
        estimator=run.run_info.get("estimator", "unknown"),
        q_est=aligned(est, "q", 18), qd_est=aligned(est, "qd", 18),
        enc_q=aligned(enc, "q", 12), enc_qd=aligned(enc, "qd", 12),
        latency_ms=latencies_ms(run), real_time_factor=real_time_factor(run),
        extra={"scenario_source": run.scenario_source, "truncated": run.truncated})


def tracking(run: RunData) -> dict[str, np.ndarray]:
    """Truth samples with a reference: t [n], q, q_d [n, 18], e_xy [n] (m), e_arm [n, 3]."""
    t, q, _, q_d = _truth_and_reference(run)
    return {"t": t, "q": q, "q_d": q_d, "e_xy": np.linalg.norm(q[:, 0:2] - q_d[:, 0:2], axis=1),
            "e_arm": q[:, 15:18] - q_d[:, 15:18]}


def latencies_ms(run: RunData) -> np.ndarray:
    """Per command: its log time − the log time of the /joint_states of the same stamp (ms)."""
    cmd, js = run.stream(topics.CONTROLLER_EFFORT_COMMANDS), run.stream(topics.JOINT_STATES)
    if js is None:
        return np.zeros(0)
    i = match_exact(cmd.t_s, js.t_s)
    ok = i >= 0
    return (cmd.log_ns[ok] - js.log_ns[i[ok]]) / 1e6


def real_time_factor(run: RunData) -> float:
    s = run.stream(topics.CLOCK) or run.stream(topics.GROUND_TRUTH_STATE)
    wall = (s.log_ns.max() - s.log_ns.min()) / NS_PER_S
    return float((s.t_s.max() - s.t_s.min()) / wall) if wall > 0 else math.nan


def compute_metrics(run: RunData, robot: RobotModel, cfg: AnalysisConfig = AnalysisConfig()
                    ) -> dict:
    """The figures of `METRIC_DEFINITIONS` for one recording (nan where undefined)."""
    arrays = run_arrays(run)
    if run.run_info.get("estimator") == "off":  # the raw pass-through is still an estimate
        arrays = replace(arrays, estimator="raw")
    return {"recording": run.name, **metrics.compute_metrics(arrays, robot, cfg),
            **recording_holes(run)}


MISSING_KEYS: Mapping[str, str] = {  # loop topic -> its metric of periods without a message
    topics.JOINT_STATES: "missing_measurements", topics.ESTIMATOR_STATE: "missing_estimates",
    topics.CONTROLLER_EFFORT_COMMANDS: "missing_commands",
    topics.GROUND_TRUTH_STATE: "missing_truth"}
RECORDING_DEFINITIONS: Mapping[str, str] = {
    "recorder_lost": "messages the recorder lost, by its own account (tripod_recorder record: "
                     "publisher sequence numbers that never arrived, and messages received but "
                     "not written); – where the file has no account",
    "recorder_lost_topics": "the same per topic, as 'topic n, ...' ('' for none)",
    **{key: f"control periods of the run (the first to the last stamp of the ground truth or "
            f"of {topic}) without a {topic} message: the recorder's losses, a publisher that "
            "skipped a sample (the estimator over a late measurement), or one whose stream "
            "began after the recording did" for topic, key in MISSING_KEYS.items()},
}


def recording_holes(run: RunData) -> dict:
    """`RECORDING_DEFINITIONS` of one run: the recorder's account and the stamp holes of the
    loop topics, a period being the ground truth's median stamp step (None where undefined)."""
    truth = run.stream(topics.GROUND_TRUTH_STATE)
    run_keys = np.unique(_key(truth.t_s)) if truth is not None else np.zeros(0)
    steps = np.diff(run_keys)
    out = dict.fromkeys(MISSING_KEYS.values())
    if len(steps):
        period = float(np.median(steps))
        for t, key in MISSING_KEYS.items():
            s = run.stream(t)
            if s is not None:
                k = np.unique(_key(s.t_s))
                first, last = min(k[0], run_keys[0]), max(k[-1], run_keys[-1])
                out[key] = int(round((last - first) / period)) + 1 - len(k)
    account = run.recorder
    lost = ", ".join(f"{t} {n}" for t, n in sorted(account.lost.items()))
    return {"recorder_lost": account.total_lost if account.known else None,
            "recorder_lost_topics": lost if account.known else None, **out}

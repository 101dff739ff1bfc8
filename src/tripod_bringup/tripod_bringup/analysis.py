"""Offline analysis of recordings: the paper's comparison figures (DESIGN.md section 7, issue 6).

Pure (no rclpy), and it reads recordings only: the CDR bytes are decoded with the definition
stored in the file (mcap_ros2) and go through the contract's ``*_from_msg`` conversions, so a
malformed message is reported, never used. `load_run` turns one file into time-aligned arrays
(`RunData`), `compute_metrics` into the figures of `METRIC_DEFINITIONS`.

Alignment: every stream is keyed by its message stamp (sim time). The reference, estimate and
encoder samples are matched to the ground truth sample of the same stamp (the reference with a
zero-order hold: the latest reference stamped at or before the truth sample).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np
from mcap_ros2.decoder import DecoderFactory

from tripod_bringup.recording import Recording, RecordingError, open_recording
from tripod_controller.scenario import ScenarioConfig
from tripod_description import ACTUATED, ARM, RobotModel, support_margin
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import topics
from tripod_msgs_py.errors import MessageError

NS_PER_S = 1_000_000_000
STAMP_KEY_US = 1e6  # stamps are matched at 1 us resolution (sim stamps are ms multiples)
REQUIRED_TOPICS = (topics.GROUND_TRUTH_STATE, topics.CONTROLLER_REFERENCE,
                   topics.CONTROLLER_EFFORT_COMMANDS)

METRIC_DEFINITIONS: Mapping[str, str] = {
    "controller": "run_info `controller` of the recording (dhsmc, ismc, id)",
    "estimator": "run_info `estimator` (ukf, or off: the controller acted on the raw sensors passed through)",
    "duration_s": "sim-time span of /ground_truth/state (last − first stamp), s",
    "base_xy_rmse_mm": "RMS over the run of e_xy = ‖(x_b, y_b)_true − (x_b, y_b)_d‖ (truth vs "
                       "/controller/reference), mm",
    "base_xy_max_err_mm": "max of e_xy over the run, mm",
    "shock_peak_err_mm": "max of e_xy from shock_start_s to load_start_s (to shock_end_s if the "
                         "load starts first), mm",
    "load_mean_err_mm": "mean of e_xy from load_start_s to the end, mm",
    "arm_rmse_deg": "RMS of q_true − q_d over the three arm joints and the run, degrees",
    "settling_time_s": "time from shock_start_s until e_xy enters the band settle_band_mm "
                       "(default 1 mm) for good; 0 if it never leaves it, null if it is outside "
                       "at the end",
    "torque_tv_per_s": "total variation of the commanded torques, Σ_k Σ_j |τ_j(k) − τ_j(k−1)| "
                       "over /controller/effort_commands, divided by their time span, N m/s",
    "torque_rms_nm": "RMS of the commanded torques over the 12 joints and the run, N m",
    "com_margin_min_mm": "min over the run of the signed distance of the true CoM's ground "
                         "projection to the nearest edge of the triangle of the true contact "
                         "points (RobotModel, support_margin; < 0: outside), mm",
    "foot_slip_max_mm": "max over feet and run of the horizontal norm of (c(q_true(t)) − "
                        "c(q_true(t0))) − (c(q_d(t)) − c(q_d(t0))), c = contact points of the "
                        "rolling sphere feet (foot centre − r ẑ) from RobotModel: the motion of "
                        "a contact point the reference did not plan (planned rolling excluded), "
                        "mm",
    "est_q_rmse": "RMS of q_est − q_true over the 12 actuated joints (/estimator/state vs truth, "
                  "same stamps), rad; null without an estimator",
    "raw_q_rmse": "RMS of the encoder position (/joint_states) − q_true, 12 joints, rad",
    "est_qd_rmse": "as est_q_rmse for the velocities, rad/s",
    "raw_qd_rmse": "as raw_q_rmse for the velocities, rad/s",
    "latency_p50_ms": "median over commands of log time of the /controller/effort_commands "
                      "message − log time of the /joint_states message with the same stamp, ms",
    "latency_p99_ms": "99th percentile of the same latency, ms",
    "real_time_factor": "sim-time span / log-time (wall) span of /clock (of the truth if /clock "
                        "was not recorded)",
}


@dataclass(frozen=True)
class AnalysisConfig:
    settle_band_mm: float = 1.0   # band of the settling time

    def __post_init__(self):
        if not (math.isfinite(self.settle_band_mm) and self.settle_band_mm > 0):
            raise ValueError(f"settle_band_mm must be a finite number > 0, got "
                             f"{self.settle_band_mm!r}")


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

    def stream(self, topic: str) -> Stream | None:
        s = self.streams.get(topic)
        return s if s is not None and len(s) else None


# --- reading --------------------------------------------------------------------------------

def _joint_reader(kind: str) -> Callable:
    def read(msg) -> tuple[float, dict]:
        if kind == "coords":
            a = conv.coordinates_from_msg(msg)
            return a.t_s, {"q": a.position, "qd": a.velocity}
        if kind == "encoders":
            a = conv.encoders_from_msg(msg)
            return a.t_s, {"q": a.position, "qd": a.velocity, "effort": a.effort}
        if kind == "effort":
            t_s, tau = conv.effort_command_from_msg(msg)
            return t_s, {"tau": tau}
        a = conv.coordinates_from_msg(msg, require=("effort",))
        return a.t_s, {"d": a.effort}
    return read


READERS: Mapping[str, Callable] = {
    topics.GROUND_TRUTH_STATE: _joint_reader("coords"),
    topics.CONTROLLER_REFERENCE: _joint_reader("coords"),
    topics.ESTIMATOR_STATE: _joint_reader("coords"),
    topics.JOINT_STATES: _joint_reader("encoders"),
    topics.CONTROLLER_EFFORT_COMMANDS: _joint_reader("effort"),
    topics.DISTURBANCE: _joint_reader("disturbance"),
    topics.CLOCK: lambda msg: (conv.clock_from_msg(msg), {}),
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
    return out, source


def load_run(recording: Recording, name: str | None = None) -> RunData:
    """Decode the topics of `READERS` of ``recording``; RecordingError naming the topic and
    message for a message that breaks the contract, or for a missing required topic."""
    factory = DecoderFactory()
    present = set(recording.topics)
    missing = [t for t in REQUIRED_TOPICS if t not in present]
    if missing:
        raise RecordingError(f"{recording.path}: no {', '.join(missing)} in the recording (it has "
                             f"{sorted(present) or 'no topics'}); analysis needs the ground "
                             f"truth, the reference and the commands")
    decoders = {}
    for cid, ch in recording.channels.items():
        if ch.topic in READERS:
            decoders[cid] = factory.decoder_for(ch.message_encoding,
                                                recording.schemas[ch.schema_id])
    rows: dict[str, list] = {t: [] for t in READERS}
    for m in recording.messages:
        dec = decoders.get(m.channel_id)
        if dec is None:
            continue
        try:
            t_s, values = READERS[m.topic](dec(m.data))
        except MessageError as exc:
            raise RecordingError(f"{recording.path}: a message on {m.topic} at log time "
                                 f"{m.log_time_ns} ns breaks the contract: {exc}") from None
        except Exception as exc:  # a CDR buffer that does not match its schema
            raise RecordingError(f"{recording.path}: cannot decode a message on {m.topic} "
                                 f"({type(exc).__name__}: {exc})") from None
        rows[m.topic].append((t_s, m.log_time_ns, values))
    streams = {t: _stack(r) for t, r in rows.items()}
    for t in REQUIRED_TOPICS:
        if not len(streams[t]):
            raise RecordingError(f"{recording.path}: {t} has no messages; nothing to analyze")
    run_info = recording.run_info
    scenario, source = _scenario(run_info)
    return RunData(name=name or recording.path.stem, run_info=run_info, scenario=scenario,
                   scenario_source=source, streams=streams, truncated=recording.truncated)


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

def _rms(x) -> float:
    x = np.asarray(x, dtype=np.float64)
    return float(np.sqrt(np.mean(x ** 2))) if x.size else math.nan


def tracking(run: RunData) -> dict[str, np.ndarray]:
    """Truth samples with a reference: t [n], q, q_d [n, 18], e_xy [n] (m), e_arm [n, 3]."""
    truth = run.stream(topics.GROUND_TRUTH_STATE)
    ref = run.stream(topics.CONTROLLER_REFERENCE)
    j = match_hold(truth.t_s, ref.t_s)
    ok = j >= 0
    q, q_d = truth.values["q"][ok], ref.values["q"][j[ok]]
    return {"t": truth.t_s[ok], "q": q, "q_d": q_d,
            "e_xy": np.linalg.norm(q[:, 0:2] - q_d[:, 0:2], axis=1), "e_arm": q[:, ARM] - q_d[:, ARM]}


def settling_time(t: np.ndarray, err: np.ndarray, t_from: float, band: float) -> float:
    """Time from ``t_from`` until ``err`` is ≤ ``band`` for good (0: never outside after
    t_from; nan: outside at the end)."""
    after = t >= t_from
    t, err = t[after], err[after]
    if not t.size:
        return math.nan
    outside = np.flatnonzero(err > band)
    if not outside.size:
        return 0.0
    last = outside[-1]
    if last == len(t) - 1:
        return math.nan
    return float(t[last + 1] - t_from)


def contact_points(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """[n, 3, 3] contact points of the rolling sphere feet at each q [n, 18]."""
    r = np.array([0.0, 0.0, robot.foot_radius])
    return np.array([robot.feet_fk(qi) - r for qi in q])


def com_path(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """[n, 3] whole-body CoM at each q [n, 18] (velocities do not matter)."""
    data = robot.make_data()
    zero = np.zeros(q.shape[1])
    out = np.empty((len(q), 3))
    for i, qi in enumerate(q):
        robot.set_state(data, qi, zero)
        out[i] = robot.com(data)
    return out


def foot_slip(c_true: np.ndarray, c_ref: np.ndarray) -> np.ndarray:
    """[n, 3] horizontal unplanned displacement of each contact point, (c − c0) − (c_d − c_d0)."""
    slip = (c_true - c_true[0]) - (c_ref - c_ref[0])
    return np.linalg.norm(slip[:, :, 0:2], axis=2)


def _estimation(run: RunData, truth) -> dict:
    out = {}
    for label, topic, sl in (("est", topics.ESTIMATOR_STATE, ACTUATED),
                             ("raw", topics.JOINT_STATES, slice(0, 12))):
        s = run.stream(topic)
        if s is None:
            out.update({f"{label}_q_rmse": math.nan, f"{label}_qd_rmse": math.nan})
            continue
        i = match_exact(s.t_s, truth.t_s)
        ok = i >= 0
        out[f"{label}_q_rmse"] = _rms(s.values["q"][ok][:, sl] - truth.values["q"][i[ok]][:, ACTUATED])
        out[f"{label}_qd_rmse"] = _rms(s.values["qd"][ok][:, sl]
                                       - truth.values["qd"][i[ok]][:, ACTUATED])
    return out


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
    """The figures of `METRIC_DEFINITIONS` for one run (nan where undefined)."""
    sc = run.scenario
    tr = tracking(run)
    t, e = tr["t"], tr["e_xy"]
    if not t.size:
        raise RecordingError(f"{run.name}: no ground-truth sample after the first reference")
    shock_to = sc["load_start_s"] if sc["load_start_s"] > sc["shock_start_s"] else sc["shock_end_s"]
    shock = (t >= sc["shock_start_s"]) & (t < shock_to)
    load = t >= sc["load_start_s"]
    cmd = run.stream(topics.CONTROLLER_EFFORT_COMMANDS)
    tau = cmd.values["tau"]
    span = cmd.t_s[-1] - cmd.t_s[0]
    margin = [support_margin(c, p) for c, p in zip(com_path(robot, tr["q"]),
                                                   contact_points(robot, tr["q"]))]
    slip = foot_slip(contact_points(robot, tr["q"]), contact_points(robot, tr["q_d"]))
    lat = latencies_ms(run)
    truth = run.stream(topics.GROUND_TRUTH_STATE)
    m = {
        "controller": run.run_info.get("controller", "unknown"),
        "estimator": run.run_info.get("estimator", "unknown"),
        "duration_s": float(truth.t_s[-1] - truth.t_s[0]),
        "base_xy_rmse_mm": _rms(e) * 1e3,
        "base_xy_max_err_mm": float(e.max()) * 1e3,
        "shock_peak_err_mm": float(e[shock].max()) * 1e3 if shock.any() else math.nan,
        "load_mean_err_mm": float(e[load].mean()) * 1e3 if load.any() else math.nan,
        "arm_rmse_deg": math.degrees(_rms(tr["e_arm"])),
        "settling_time_s": settling_time(t, e, sc["shock_start_s"], cfg.settle_band_mm * 1e-3),
        "torque_tv_per_s": float(np.abs(np.diff(tau, axis=0)).sum() / span) if span > 0
        else math.nan,
        "torque_rms_nm": _rms(tau),
        "com_margin_min_mm": float(min(margin)) * 1e3,
        "foot_slip_max_mm": float(slip.max()) * 1e3,
        **_estimation(run, truth),
        "latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else math.nan,
        "latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else math.nan,
        "real_time_factor": real_time_factor(run),
    }
    return {"recording": run.name, **m, "samples": int(t.size),
            "scenario_source": run.scenario_source, "truncated": run.truncated}


def json_safe(metrics: dict) -> dict:
    """nan/inf -> None so that metrics.json is strict JSON."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in metrics.items()}

"""tripod-analyze: every metric on synthetic recordings with known answers (issue 6)."""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer
from rclpy.serialization import serialize_message

import tripod_bringup.analysis.run_data as an
from tripod_bringup.analysis.report import analyze
from tripod_bringup.recording.recorder import ChannelSpec, McapRecordingWriter
from tripod_description import ARM, support_margin
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_msgs_py.mcap_schema import ros2msg_schema

DT = 0.002                 # control period of the synthetic run (s)
N = 500                    # 1.0 s of samples
WALL_PER_SIM = 2.0         # log time runs twice as slow as sim time -> RTF 0.5
LATENCY_NS = 1_500_000     # command log time − joint_states log time: 1.5 ms
TAU_AMPLITUDE = 0.8        # τ_j(k) = ±0.8 N m, alternating sign
RUN_INFO = {"controller": "dhsmc", "estimator": "ukf", "seed": "7", "shock_start_s": "0.3",
            "shock_end_s": "0.4", "load_start_s": "0.6", "square_side_m": "0.09"}
ALL = [topics.CLOCK, topics.GROUND_TRUTH_STATE, topics.CONTROLLER_REFERENCE,
       topics.CONTROLLER_EFFORT_COMMANDS, topics.ESTIMATOR_STATE, topics.JOINT_STATES]


def _specs(names):
    out = []
    for t in names:
        s = ros2msg_schema(topics.topic_type(t))
        out.append(ChannelSpec(t, s.name, s.data, qos.topic_offered_qos_yaml(t)))
    return out


def write_run(path, robot, base_dx_m, *, arm_offset_rad=math.radians(1.0), est_dq=0.01,
              raw_dq=0.02, est_dqd=0.03, raw_dqd=0.04, run_info=RUN_INFO, lost=None,
              skip_estimates=()):
    """A run at the stance: reference q_d = stance; truth = q_d + base_dx_m(t) on base_x and
    + arm_offset on the three arm joints; estimate/encoders = truth + constant offsets.
    ``lost``: {topic: n} for a ``tripod_recorder`` record (None: no record); the periods
    ``skip_estimates`` have no estimate (an estimator that skipped them)."""
    q_d = robot.stance_q()
    w = McapRecordingWriter(path, _specs(ALL), run_info=run_info, compression="none")
    wall0 = 1_700_000_000 * 10 ** 9
    for k in range(N):
        t = k * DT
        log = wall0 + int(round(k * DT * WALL_PER_SIM * 1e9))
        q = q_d.copy()
        q[0] += base_dx_m(t)
        q[ARM] += arm_offset_rad
        qd = np.full(18, 0.1)
        msgs = [
            (topics.CLOCK, conv.clock_to_msg(t), log),
            (topics.GROUND_TRUTH_STATE, conv.coordinates_to_msg(t, q, qd), log),
            (topics.JOINT_STATES, conv.encoders_to_msg(t, q[6:] + raw_dq, qd[6:] + raw_dqd,
                                                       np.zeros(12)), log + 1000),
            (topics.ESTIMATOR_STATE, conv.coordinates_to_msg(
                t, q + np.r_[np.zeros(6), np.full(12, est_dq)],
                qd + np.r_[np.zeros(6), np.full(12, est_dqd)]), log + 2000),
            (topics.CONTROLLER_REFERENCE, conv.coordinates_to_msg(t, q_d, np.zeros(18)),
             log + 3000),
            (topics.CONTROLLER_EFFORT_COMMANDS, conv.effort_command_to_msg(
                t, np.full(12, TAU_AMPLITUDE * (-1) ** k)), log + 1000 + LATENCY_NS),
        ]
        for topic, msg, log_ns in msgs:
            if topic == topics.ESTIMATOR_STATE and k in skip_estimates:
                continue
            w.write(topic, serialize_message(msg), log_time_ns=log_ns,
                    publish_time_ns=int(round(t * 1e9)))
    if lost is not None:
        w.add_metadata("tripod_recorder", {
            **{f"received {t}": str(N) for t in ALL}, **{f"dropped {t}": "0" for t in ALL},
            **{f"dropped {t}": str(n) for t, n in lost.items()}})
    return w.close()


BUMP_MM = 5.0
BUMP = (0.32, 0.42)  # the base is pushed 5 mm in x during this interval (sim s)


def bump(t):
    return BUMP_MM * 1e-3 if BUMP[0] <= t < BUMP[1] else 0.0


@pytest.fixture(scope="module")
def runs(tmp_path_factory, robot):
    d = tmp_path_factory.mktemp("analysis")
    write_run(d / "constant.mcap", robot, lambda t: 0.002)
    write_run(d / "bump.mcap", robot, bump)
    return d, {name: an.compute_metrics(an.load_file(d / f"{name}.mcap"), robot)
               for name in ("constant", "bump")}


def test_constant_error_gives_known_tracking_metrics(runs):
    m = runs[1]["constant"]
    # every sample has e_xy = 2 mm exactly (float64 rounding only)
    for key in ("base_xy_rmse_mm", "base_xy_max_err_mm", "shock_peak_err_mm", "load_mean_err_mm"):
        assert m[key] == pytest.approx(2.0, abs=1e-9), key
    assert m["arm_rmse_deg"] == pytest.approx(1.0, abs=1e-9)
    assert math.isnan(m["settling_time_s"])   # 2 mm is outside the 1 mm band at the end
    assert m["foot_slip_max_mm"] == pytest.approx(0.0, abs=1e-9)  # constant offset: no slip
    assert (m["controller"], m["estimator"]) == ("dhsmc", "ukf")
    assert m["duration_s"] == pytest.approx((N - 1) * DT, abs=1e-9)
    assert m["scenario_source"] == "run_info"


def test_bump_gives_known_shock_settling_and_slip(runs):
    m = runs[1]["bump"]
    n_bump = sum(BUMP[0] <= k * DT < BUMP[1] for k in range(N))
    assert m["base_xy_max_err_mm"] == pytest.approx(BUMP_MM, abs=1e-9)
    assert m["shock_peak_err_mm"] == pytest.approx(BUMP_MM, abs=1e-9)  # window 0.3..0.6 s
    assert m["load_mean_err_mm"] == pytest.approx(0.0, abs=1e-12)
    assert m["base_xy_rmse_mm"] == pytest.approx(BUMP_MM * math.sqrt(n_bump / N), rel=1e-9)
    # back inside the band at the first sample >= 0.42 s, counted from shock_start 0.3 s
    first_after = min(k * DT for k in range(N) if k * DT >= BUMP[1] - 1e-12)
    assert m["settling_time_s"] == pytest.approx(first_after - 0.3, abs=1e-9)
    # the legs are unchanged, so the whole robot (feet too) is pushed: the feet slide 5 mm
    # (and back)
    assert m["foot_slip_max_mm"] == pytest.approx(BUMP_MM, abs=1e-6)


def test_torque_latency_rtf_and_estimation_metrics(runs):
    m = runs[1]["constant"]
    span = (N - 1) * DT
    assert m["torque_rms_nm"] == pytest.approx(TAU_AMPLITUDE, rel=1e-12)
    assert m["torque_tv_per_s"] == pytest.approx(
        2 * TAU_AMPLITUDE * 12 * (N - 1) / span, rel=1e-9)
    assert m["latency_p50_ms"] == pytest.approx(1.5, abs=1e-6)
    assert m["latency_p99_ms"] == pytest.approx(1.5, abs=1e-6)
    assert m["real_time_factor"] == pytest.approx(1 / WALL_PER_SIM, rel=1e-6)
    for key, want in (("est_q_rmse", 0.01), ("raw_q_rmse", 0.02), ("est_qd_rmse", 0.03),
                      ("raw_qd_rmse", 0.04)):
        assert m[key] == pytest.approx(want, rel=1e-9), key


def test_com_margin_matches_the_known_triangle(runs, robot):
    q = robot.stance_q()
    q[0] += 0.002
    q[ARM] += math.radians(1.0)
    data = robot.make_data()
    robot.set_state(data, q, np.zeros(18))
    cp = an.contact_points(robot, q[None])[0]
    # the stance feet stand on a circle of radius 0.30 m: an equilateral triangle of inradius
    # 150 mm (1 mm: the MJCF keyframe is given to 4 digits)
    side = np.linalg.norm(cp[0, :2] - cp[1, :2])
    assert side / (2 * math.sqrt(3)) == pytest.approx(0.150, abs=1e-3)
    want = support_margin(robot.com(data), robot.contact_points(data)) * 1e3
    assert runs[1]["constant"]["com_margin_min_mm"] == pytest.approx(want, abs=1e-9)
    assert 0 < want <= 150.0


def test_settling_time_definition():
    t = np.arange(10) * 0.1
    err = np.array([0, 0, 0, 5, 5, 0.5, 3, 0.5, 0.5, 0.5])
    assert an.settling_time(t, err, 0.25, 1.0) == pytest.approx(0.7 - 0.25)
    assert an.settling_time(t, np.zeros(10), 0.25, 1.0) == 0.0
    assert math.isnan(an.settling_time(t, np.r_[np.zeros(9), 2.0], 0.25, 1.0))


def test_analyze_writes_metrics_report_and_plots(runs, tmp_path):
    d = runs[0]
    metrics = analyze([d / "constant.mcap", d / "bump.mcap"], tmp_path)
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert [m["recording"] for m in doc] == ["constant", "bump"]
    assert set(an.METRIC_DEFINITIONS) <= set(doc[0])
    assert doc[0]["settling_time_s"] is None  # nan becomes null: strict JSON
    assert doc == json.loads(json.dumps(metrics))
    report = (tmp_path / "report.md").read_text()
    assert report.count("| constant |") == 1 and report.count("| bump |") == 1
    for png in ("base_xy", "com_support", "tracking_errors", "torques", "estimation"):
        assert (tmp_path / f"{png}.png").stat().st_size > 5000, png


def _analyze_cli(*args):
    return subprocess.run([sys.executable, "-c", "from tripod_bringup.analysis.report import "
                           "cli_main; cli_main()", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def test_analyze_refuses_bad_files_without_traceback(runs, tmp_path):
    good = (runs[0] / "constant.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good[: len(good) // 2])
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as f:  # a valid MCAP of another profile
        w = Writer(f)
        w.start(profile="", library="test")
        w.finish()
    no_truth = tmp_path / "no_truth.mcap"
    McapRecordingWriter(no_truth, _specs([topics.CLOCK])).close()
    cases = {cut: "truncated", junk: "not an MCAP file", foreign: "not a ROS 2 recording",
             no_truth: "/ground_truth/state", tmp_path / "missing.mcap": "no such file"}
    for path, words in cases.items():
        r = _analyze_cli(path, "--out", tmp_path / "out")
        assert r.returncode == 1, (path, r.stderr)
        assert "Traceback" not in r.stderr, r.stderr
        assert r.stderr.startswith("tripod-analyze: error:") and words in r.stderr, r.stderr


def test_the_recorders_loss_is_reported_and_told_apart_from_skipped_estimates(robot, tmp_path,
                                                                             capsys):
    # the recorder's account (12 lost /joint_states) against the stamps: 5 estimates that
    # the estimator never published (2 of them before its first) show as missing periods,
    # not as the recorder's loss
    from tripod_bringup.analysis.report import main
    write_run(tmp_path / "lossy.mcap", robot, lambda t: 0.0,
              lost={topics.JOINT_STATES: 12}, skip_estimates=(0, 1, 100, 101, 300))
    write_run(tmp_path / "whole.mcap", robot, lambda t: 0.0, lost={})
    write_run(tmp_path / "unknown.mcap", robot, lambda t: 0.0)
    assert main([str(tmp_path / f"{n}.mcap") for n in ("lossy", "whole", "unknown")]
                + ["--out", str(tmp_path / "out"), "--no-plots"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [
        "tripod-analyze: warning: lossy: the recorder lost 12 messages (/joint_states 12): its "
        "metrics are computed over a recording with holes",
        "tripod-analyze: warning: unknown: the recorder's account is missing (the file was not "
        "closed by tripod's recorder): nothing says it is whole"]
    lossy, whole, unknown = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert (lossy["recorder_lost"], lossy["recorder_lost_topics"]) == (12, "/joint_states 12")
    assert [lossy[k] for k in ("missing_measurements", "missing_estimates", "missing_commands",
                               "missing_truth")] == [0, 5, 0, 0]
    assert (whole["recorder_lost"], whole["recorder_lost_topics"]) == (0, "")
    assert unknown["recorder_lost"] is None
    report = (tmp_path / "out" / "report.md").read_text()
    assert "lossy: the recorder lost 12 messages (/joint_states 12)" in report


def test_the_demo_refuses_a_recording_with_holes(robot, tmp_path, monkeypatch, capsys):
    # make demo's step after each run: a recording whose recorder lost messages ends the demo
    # (exit 1, one line naming the run, the file and the topics) before any analysis
    from tripod_bringup import demo

    def lossy_launch(argv):  # the run's recording, as a recorder that lost 7 would close it
        out = Path(argv[argv.index("--record") + 1])
        write_run(out, robot, lambda t: 0.0, lost={topics.CONTROLLER_EFFORT_COMMANDS: 7,
                                                   topics.JOINT_STATES: 2})
        return 0
    monkeypatch.setattr(demo.launch_main, "main", lossy_launch)
    out = tmp_path / "results"
    assert demo.main(["--out", str(out), "--runs", "id_ukf", "--duration", "1"]) == 1
    err = capsys.readouterr().err
    assert (f"tripod-demo: run id_ukf: {out / 'id_ukf.mcap'}: lost 9 of "
            f"{len(ALL) * N + 9} messages (/controller/effort_commands 7, /joint_states 2); "
            "refusing to analyse a recording with holes") in err
    assert not (out / "metrics.json").exists()
    # a recording without the recorder's account is refused alike; a whole one is not
    from tripod_bringup.analysis.report import LossyRecording, refuse_holes
    write_run(tmp_path / "unknown.mcap", robot, lambda t: 0.0)
    with pytest.raises(LossyRecording, match="run u: .*loss unknown"):
        refuse_holes(tmp_path / "unknown.mcap", "u")
    write_run(tmp_path / "whole.mcap", robot, lambda t: 0.0, lost={})
    refuse_holes(tmp_path / "whole.mcap", "w")


def test_tripod_launch_prints_the_recorders_account_beside_the_simulators_counts(
        robot, tmp_path, capsys):
    # the end of a run: the account of the file, on stderr when anything is missing, and
    # what the simulator says it published beyond the last message recorded
    from types import SimpleNamespace

    from tripod_bringup.launch.progress import print_recording_account
    lossy, whole = tmp_path / "lossy.mcap", tmp_path / "whole.mcap"
    write_run(lossy, robot, lambda t: 0.0, lost={topics.CLOCK: 4})
    write_run(whole, robot, lambda t: 0.0, lost={})
    last = {f"last {t}": str(N) for t in ALL}  # the recorder received numbers up to N
    w = McapRecordingWriter(tmp_path / "tail.mcap", _specs(ALL), run_info=RUN_INFO)
    w.add_metadata("tripod_recorder", {**{f"received {t}": str(N) for t in ALL},
                                       **{f"dropped {t}": "0" for t in ALL}, **last})
    w.close()
    sim = {"published /joint_states": N + 6, "published /clock": N, "periods": N}
    for path, quiet in ((lossy, True), (whole, False), (tmp_path / "tail.mcap", True)):
        print_recording_account(SimpleNamespace(record=str(path), quiet=quiet),
                                SimpleNamespace(sim_diagnostics=sim))
    out, err = capsys.readouterr()
    assert out == f"[tripod-launch] recording {whole}: lost none\n"
    assert err.splitlines() == [
        f"[tripod-launch] recording {lossy}: lost 4 of {len(ALL) * N + 4} messages "
        "(/clock 4)",
        f"[tripod-launch] recording {tmp_path / 'tail.mcap'}: lost none; by the simulator's "
        "counts, never received after the last one recorded: /joint_states 6"]

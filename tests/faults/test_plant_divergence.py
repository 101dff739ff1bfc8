"""Issue 7, case 5: the plant diverges.

A shock of 1e30 N m (scenario parameters; commands cannot do it, the motors' ctrlrange
saturates them) blows MuJoCo's state up. The simulator must stop stepping, report which
quantity diverged and when (log and /diagnostics), publish nothing non-finite, and the
recorder, running beside it, must still close a readable MCAP file.
"""
from __future__ import annotations

import math

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from tests.faults.test_stopped_publisher import StandInController
from tests.faults_support import Pipeline, Probe
from tests.harness import spin_until
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import topics

SHOCK_START_S = 0.05


def test_divergence_stops_the_sim_reports_it_and_the_recording_stays_readable(
        ros_context, tmp_path):
    out = tmp_path / "diverged.mcap"
    args = {
        "sim_node": ["--ros-args", "-p", "diagnostics_period_s:=0.1",
                     "-p", f"scenario.shock_start_s:={SHOCK_START_S}",
                     "-p", f"scenario.shock_end_s:={SHOCK_START_S + 0.05}",
                     "-p", "scenario.shock_torque_nm:=1.0e30"],
        "recorder_node": ["--ros-args", "-p", f"output:={out}"],
    }
    pipe = Pipeline(ros_context, args)
    closed = False
    try:
        probe = pipe.add(Probe(context=ros_context))
        pipe.add(StandInController(context=ros_context, tau=np.zeros(12)))
        ex, sim = pipe.executor, pipe.nodes["sim_node"]
        assert spin_until(ex, lambda: sim.sim.diverged != "", 30.0), "the plant did not diverge"
        t_div, t_after = sim.sim.diverged_at_s, sim.sim.t_s
        n_clock = probe.counts[topics.CLOCK]
        # it stays stopped: nothing more is stepped or published but diagnostics
        assert spin_until(ex, lambda: probe.diagnostics.get("tripod_sim", {}).get(
            "diverged", "no") != "no", 5.0)
        spin_until(ex, lambda: False, 0.5)
        assert sim.sim.t_s == t_after and probe.counts[topics.CLOCK] == n_clock
        assert sim.exit_code == 1  # the executable exits non-zero
        pipe.close()
        closed = True
    finally:
        if not closed:
            pipe.close()

    # it happened during the shock, and the report names the quantity and the time
    assert SHOCK_START_S - 0.002 <= t_div <= SHOCK_START_S + 0.05
    diag = probe.diagnostics["tripod_sim"]
    assert diag["diverged_at_s"] == round(t_div, 6)
    assert diag["diverged"] in ("qpos", "qvel", "qacc") or diag["diverged"].startswith("qacc")
    # MuJoCo's own "Nan, Inf or huge value" warning is counted there, not printed (issue 11)
    assert diag["mujoco_warnings"] >= 1
    assert any(k.startswith("mujoco_warnings Nan, Inf or huge value") for k in diag), diag
    errors = [m.msg for m in probe.logs if m.name == "sim_node" and m.level >= 40]
    assert any("diverged" in e and f"t = {t_div:.3f} s" in e and diag["diverged"] in e
               for e in errors), errors
    assert probe.non_finite == []

    # the recorder closed a readable file holding the run up to the divergence and the report
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None  # a footer and summary: the file was closed properly
        seen, last_diag = {}, None
        for _, channel, _, msg in reader.iter_decoded_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == topics.DIAGNOSTICS:
                values = conv.counters_from_msg(msg).get("tripod_sim")
                last_diag = values or last_diag
            if channel.topic == topics.JOINT_STATES:
                assert all(math.isfinite(v) for v in [*msg.position, *msg.velocity, *msg.effort])
    assert seen.get(topics.JOINT_STATES, 0) >= 10
    assert last_diag is not None and last_diag["diverged"] == diag["diverged"]

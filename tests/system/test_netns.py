"""The nodes on separate hosts (issue 12, item 6; DESIGN.md section 9).

The test makes three hosts of its own: network namespaces joined by a bridge in a fourth
(tests/system/netns_support.py; 10.213.12.0/24, no route anywhere else, nothing created in the
machine's namespace). The simulator and the recorder run on one (tests/system/netns_sim_host.py:
tripod-launch's own start and stop), the estimator on the second, the controller on the
third, in lock-step for 0.5 s of sim time. Inside the namespaces DDS is told what it would be
told on real machines: the domain id, the discovery range and, in one variant, the peers; and
Fast DDS gets UDPv4 only, as the namespaces share /dev/shm and its shared-memory transport
would otherwise carry the samples around the network. The bridge ports' packet counters show
that the loop ran over the veths.

The run is then compared with the single-host run of the same seed: the pure `ClosedLoop`
of the same cores and parameter files, in this process.
"""
from __future__ import annotations

import os
import selectors
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import tripod_bringup.analysis.run_data as analysis
from tests.conftest import next_domain_id
from tests.harness import stop_processes
from tests.system import netns_support
from tripod_bringup.launch.arguments import parse_args
from tripod_bringup.launch.planning import plan
from tripod_description import RobotModel
from tripod_estimator.config import EstimatorConfig
from tripod_loop.closed_loop import ClosedLoop
from tripod_loop.metrics import compute_metrics, from_loop
from tripod_msgs_py import topics
from tripod_scenario import SensorSpec, load_scenario

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
PREFIX = f"tripod{os.getpid()}"  # namespace names are machine-wide: ours carry our pid
SUBNET = "10.213.12"
DURATION_S = 0.5
SEED = 4
RUN_DEADLINE_S = 180.0  # ~12 s here (start-up, discovery, 250 periods); only against a hang
STOP_TIMEOUT_S = 15.0
NODES = {"est": "estimator_node", "ctrl": "controller_node"}
# The estimator fuses the encoders alone here. Across processes an IMU or base-pose sample can
# reach it after the encoders of its period and is then used one period later (README,
# Timing), which makes two runs differ in the last bits from that period on; with /joint_states
# its only input the lock-step chain is one ordered sequence per period, so the three hosts
# must give the single-host run's numbers exactly: a lost, doubled or reordered message or a
# different seed would not.
ESTIMATOR_OFF = ("use_imu", "use_base_pose")
# Compared on a run this short (before the shock): tracking, torques, balance, estimate.
COMPARED = ("base_xy_rmse_mm", "base_xy_max_err_mm", "arm_rmse_deg", "torque_rms_nm",
            "torque_tv_per_s", "com_margin_min_mm", "foot_slip_max_mm", "est_q_rmse",
            "est_qd_rmse", "est_base_xy_rmse_mm", "kept_footing")


def _root_links() -> set[str]:
    r = subprocess.run(["ip", "-o", "link", "show"], capture_output=True, text=True, timeout=30)
    return {ln.split(":")[1].strip().split("@")[0] for ln in r.stdout.splitlines()}


@pytest.fixture
def hosts():
    before = _root_links() if netns_support.IP else set()
    try:
        h = netns_support.create(PREFIX, ["sim", *NODES], SUBNET)
    except netns_support.NetnsUnavailable as exc:
        pytest.skip(f"cannot make network namespaces here: {exc}")
    try:
        assert _root_links() == before  # nothing of ours in the machine's namespace
        yield h
    finally:
        errors = netns_support.remove(h)
        assert not errors, errors
        assert not netns_support.existing(PREFIX)


def single_host_run(seed: int):
    """The same run on one host: ClosedLoop with the launcher's parameter files, as the
    RunArrays of `tripod_loop.metrics`."""
    scenario = load_scenario(CONFIG / "scenario.yaml")
    loop = ClosedLoop(scenario, controller="dhsmc", law_params=CONFIG / "dhsmc.yaml",
                      estimator="ukf",
                      estimator_config=replace(EstimatorConfig.from_yaml(
                          CONFIG / "estimator.yaml"), **{k: False for k in ESTIMATOR_OFF}),
                      sensors=SensorSpec.from_yaml(CONFIG / "noise.yaml"), seed=seed)
    log = loop.run(DURATION_S)
    loop.close()
    return from_loop(log, scenario, controller="dhsmc", estimator="ukf")


def _rows(run, keep, cmd_keep):
    return replace(run, t=run.t[keep], q=run.q[keep], qd=run.qd[keep], q_ref=run.q_ref[keep],
                   q_est=run.q_est[keep], qd_est=run.qd_est[keep], enc_q=run.enc_q[keep],
                   enc_qd=run.enc_qd[keep], tau_t=run.tau_t[cmd_keep], tau=run.tau[cmd_keep])


def _ns(t) -> np.ndarray:
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


def on_common_samples(recorded, ref_t, single):
    """Both runs on the same samples: each stamp of the single-host run that the recording
    holds, with its reference (``ref_t``: the recorded reference stamps), once. Until the
    loop closes the simulator re-sends t = 0 (as often as discovery takes), and a recorder
    starved of CPU misses samples (its publishers keep only the last few for a slow
    reader); the metrics of either run are then taken over the same rows, the estimate and
    encoder rows the recording lacks blanked in both."""
    t_rec, first = np.unique(_ns(recorded.t), return_index=True)
    cmd_rec, cmd_first = np.unique(_ns(recorded.tau_t), return_index=True)
    common = np.intersect1d(np.intersect1d(t_rec, _ns(ref_t)), _ns(single.t))
    common_cmd = np.intersect1d(cmd_rec, _ns(single.tau_t))
    rec = _rows(recorded, first[np.isin(t_rec, common)],
                cmd_first[np.isin(cmd_rec, common_cmd)])
    one = _rows(single, np.flatnonzero(np.isin(_ns(single.t), common)),
                np.flatnonzero(np.isin(_ns(single.tau_t), common_cmd)))
    for key in ("q_est", "qd_est", "enc_q", "enc_qd"):
        missing = ~np.isfinite(getattr(rec, key)).all(axis=1)
        blanked = getattr(one, key).copy()
        blanked[missing] = np.nan
        one = replace(one, **{key: blanked})
    return rec, one


def read_until(proc, marker: str, lines: list[str], deadline_s: float) -> bool:
    """Read ``proc``'s stderr line by line into ``lines`` until one holds ``marker``
    (True), the process ends or ``deadline_s`` passes (False)."""
    end = time.monotonic() + deadline_s
    sel = selectors.DefaultSelector()
    sel.register(proc.stderr, selectors.EVENT_READ)
    try:
        while time.monotonic() < end:
            if not sel.select(timeout=max(0.0, end - time.monotonic())):
                continue
            line = proc.stderr.readline()
            if not line:
                return False
            lines.append(line)
            if marker in line:
                return True
        return False
    finally:
        sel.close()


def host_env(hosts, host: str, domain: int, discovery: str) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"  # not shared memory: the network
    env.pop("ROS_STATIC_PEERS", None)
    if discovery == "multicast":
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    else:  # unicast to the listed peers only, as between two machines without multicast
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env["ROS_STATIC_PEERS"] = ";".join(a for h, a in hosts.addresses.items() if h != host)
    return env


@pytest.mark.timeout(300)
@pytest.mark.parametrize("discovery", ["multicast", "static_peers"])
def test_nodes_on_three_hosts_close_the_loop_with_the_single_host_metrics(hosts, tmp_path,
                                                                         discovery):
    mcap = tmp_path / "run.mcap"
    argv = ["--duration", str(DURATION_S), "--seed", str(SEED), "--config-dir", str(CONFIG),
            "--record", str(mcap), "--quiet",
            *(a for k in ESTIMATOR_OFF for a in ("--set", "estimator_node", f"{k}:=false"))]
    args = plan(parse_args(argv)).args
    domain = next_domain_id()
    procs, logs = {}, {}
    sim_log: list[str] = []
    try:
        # the simulator's host first: its recorder must match the simulator before the loop
        # can close, so the estimator and the controller start once the simulator is up (it
        # holds t = 0 until the first command)
        sim = subprocess.Popen(
            hosts.exec_prefix("sim") + [sys.executable,
                                        str(REPO / "tests" / "system" / "netns_sim_host.py"),
                                        *argv],
            env=host_env(hosts, "sim", domain, discovery), stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, text=True)
        up = read_until(sim, "simulating at", sim_log, RUN_DEADLINE_S)
        assert up, "the simulator did not start:\n" + "".join(sim_log)[-3000:]
        for host, node in NODES.items():
            logs[host] = open(tmp_path / f"{node}.stderr", "w")
            module = {"est": "tripod_estimator", "ctrl": "tripod_controller"}[host]
            procs[host] = subprocess.Popen(
                hosts.exec_prefix(host) + [sys.executable, "-m", f"{module}.{node}",
                                           *args[node]],
                env=host_env(hosts, host, domain, discovery), stdout=subprocess.DEVNULL,
                stderr=logs[host])
        procs["sim"] = sim
        sim_code = sim.wait(timeout=RUN_DEADLINE_S)
        sim_log.append(sim.stderr.read())
        early = {h: p.returncode for h, p in procs.items() if h != "sim" and p.poll() is not None}
        packets = hosts.port_packets()
    finally:
        codes = stop_processes({h: p for h, p in procs.items()
                                if h != "sim" or p.poll() is None}, timeout_s=STOP_TIMEOUT_S)
        for f in logs.values():
            f.close()

    def tail(host):
        return (tmp_path / f"{NODES[host]}.stderr").read_text(errors="replace")[-1500:]

    assert sim_code == 0, "simulator host:\n" + "".join(sim_log)[-3000:] + "\n" + \
        "\n".join(f"--- {h}\n{tail(h)}" for h in NODES)
    assert not early, f"nodes exited during the run: {early}"
    assert codes == {h: 0 for h in NODES}, codes
    periods = int(round(DURATION_S / load_scenario(CONFIG / 'scenario.yaml').control_period_s))
    # every period's estimate and command crossed the bridge: at least a packet each way
    assert packets["est"] >= 2 * periods and packets["ctrl"] >= 2 * periods, packets

    robot = RobotModel.load()
    single = single_host_run(SEED)
    data = analysis.load_file(mcap)
    recorded, one_host = on_common_samples(
        analysis.run_arrays(data), data.stream(topics.CONTROLLER_REFERENCE).t_s, single)
    n = len(recorded.t)
    same = sum(np.array_equal(a, b) for a, b in zip(recorded.q, one_host.q))
    print(f"{n} of {periods} periods recorded ({len(recorded.tau_t)} commands); the true "
          f"state equal to the single-host run's to the last bit at {same} of them")
    assert n >= periods // 4 and np.array_equal(recorded.t, one_host.t)
    assert same == n
    np.testing.assert_array_equal(recorded.tau, one_host.tau)
    multi, single_m = compute_metrics(recorded, robot), compute_metrics(one_host, robot)
    assert multi["kept_footing"]
    for key in COMPARED:
        print(f"{key}: three hosts {multi[key]!r}, one host {single_m[key]!r}")
    # exactly equal (assert_equal: a NaN, should a recorder have lost every estimate,
    # equals a NaN)
    np.testing.assert_equal({k: multi[k] for k in COMPARED}, {k: single_m[k] for k in COMPARED})

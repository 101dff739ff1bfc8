"""sim_node services (only its reset restarts the pipeline), the estimator's raw pass-through,
and the launcher's exit status."""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, TimeReference
from std_srvs.srv import SetBool, Trigger

from tests.harness import spin_until
from tripod_bringup.launch.arguments import parse_args
from tripod_bringup.launch.nodes import build_nodes
from tripod_bringup.launch.planning import plan
from tripod_description import ACTUATED
from tripod_msgs_py import conversions as conv
from tripod_msgs_py import qos, topics
from tripod_runtime.spinning import make_executor

CONFIG = Path(__file__).resolve().parents[2] / "config"




def pipeline(ctx, *extra):
    nodes = build_nodes(plan(parse_args(["--config-dir", str(CONFIG), "--duration", "5",
                                         *extra])).args, context=ctx)
    ex = make_executor(ctx)
    for n in nodes.values():
        ex.add_node(n)
    return nodes, ex


def close(ex, nodes):
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()


def call(ex, client, request):
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(request)
    assert spin_until(ex, future.done)
    return future.result()


def test_pause_holds_the_clock_and_reset_restarts_the_pipeline(ros_context):
    nodes, ex = pipeline(ros_context)
    sim = nodes["sim_node"]
    user = rclpy.create_node("user", context=ros_context)
    ex.add_node(user)
    pause = user.create_client(SetBool, "/sim_node/pause")
    reset = user.create_client(Trigger, "/sim_node/reset")
    assert spin_until(ex, lambda: sim.sim.t_s >= 0.2)
    assert call(ex, pause, SetBool.Request(data=True)).success
    t_paused = sim.sim.t_s
    for _ in range(50):  # 50 executor turns: a running lock-step loop advances > 10 periods
        ex.spin_once(timeout_sec=0.01)
    assert sim.sim.t_s == t_paused
    assert call(ex, pause, SetBool.Request(data=False)).success
    assert spin_until(ex, lambda: sim.sim.t_s > t_paused + 0.05)
    t_before = sim.sim.t_s
    r = call(ex, reset, Trigger.Request())
    assert r.success and "reset" in r.message
    assert sim.sim.t_s < t_before
    # The estimator and controller see time go back to 0 and start over: the lock-step loop
    # runs on from the stance without a single timeout, and the estimate follows the truth.
    assert spin_until(ex, lambda: sim.sim.t_s >= 0.3)
    assert sim.sim.counters.lock_step_timeouts == 0
    est = nodes["estimator_node"].ukf
    # 1 mm / 10 mrad: the UKF's steady error is ~0.1 mm and ~1 mrad (test_estimator_*)
    assert np.max(np.abs(est.q[:3] - sim.sim.plant.q[:3])) < 1e-3
    assert np.max(np.abs(est.q[3:] - sim.sim.plant.q[3:])) < 1e-2
    # Samples of the old run still in flight at the reset may be dropped, as stamps ahead of
    # the new clock; nothing else is. The reset was taken once, as the simulator announced it.
    for node in ("estimator_node", "controller_node"):
        assert all(k.endswith(":stamp") for k in nodes[node].rejections.counts), node
        assert nodes[node].clock_guard.resets == 1, node
    assert nodes["estimator_node"].stream.restarts == 1
    # what each node published is counted (for /diagnostics): two runs announced, and an
    # estimate and a command for every period stepped (more: start-up re-sends are answered)
    published = {n: nodes[n].published.counts for n in nodes}
    assert published["sim_node"][topics.SIM_RUN] == 2
    assert published["estimator_node"][topics.ESTIMATOR_STATE] >= 0.3 / 0.002
    assert published["controller_node"][topics.CONTROLLER_EFFORT_COMMANDS] >= 0.3 / 0.002
    close(ex, [*nodes.values(), user])


def test_a_past_clock_from_another_node_restarts_nothing(ros_context):
    """Only the simulator resets a run (issue 11): valid /clock messages stamped in the past
    by another node, even beside a replayed (older) run announcement, are refused and counted
    by the estimator and the controller, and the lock-step run goes on untouched."""
    nodes, ex = pipeline(ros_context)
    sim, est, ctrl = nodes["sim_node"], nodes["estimator_node"], nodes["controller_node"]
    foreign = rclpy.create_node("foreign_clock", context=ros_context)
    ex.add_node(foreign)
    clock_pub = foreign.create_publisher(Clock, topics.CLOCK, qos.CLOCK_QOS)
    run_pub = foreign.create_publisher(TimeReference, topics.SIM_RUN, qos.RUN_QOS)
    key = f"{topics.CLOCK}:stamp"
    pause = foreign.create_client(SetBool, "/sim_node/pause")
    assert spin_until(ex, lambda: sim.sim.t_s >= 0.3 and clock_pub.get_subscription_count() >= 2)
    # paused, no clock of the simulator's is in flight: /clock keeps only the newest sample
    # (depth 1), so one sent meanwhile could replace ours before a node took it
    assert call(ex, pause, SetBool.Request(data=True)).success
    run_pub.publish(conv.run_start_to_msg(1))  # a recording's run, long before this one
    for k in range(1, 6):  # one at a time, so that each is counted exactly once
        clock_pub.publish(conv.clock_to_msg(0.05 * k))
        assert spin_until(ex, lambda: min(est.rejections.counts[key],
                                          ctrl.rejections.counts[key]) >= k)
    assert call(ex, pause, SetBool.Request(data=False)).success
    t_attack = sim.sim.t_s
    assert spin_until(ex, lambda: sim.sim.t_s >= t_attack + 0.1)  # 50 periods more
    close(ex, [*nodes.values(), foreign])
    assert est.rejections.counts[key] == ctrl.rejections.counts[key] == 5
    assert est.stream.restarts == 0
    assert est.clock_guard.resets == ctrl.clock_guard.resets == 0
    assert est.clock_guard.last_s >= t_attack and ctrl.supervisor.clock_s >= t_attack
    assert sim.sim.counters.lock_step_timeouts == 0


def test_disabled_estimator_passes_the_encoders_through(ros_context):
    nodes, ex = pipeline(ros_context, "--no-ukf")
    assert nodes["estimator_node"].ukf is None
    probe = rclpy.create_node("probe", context=ros_context)
    ex.add_node(probe)
    enc, est = {}, {}
    probe.create_subscription(JointState, topics.JOINT_STATES,
                              lambda m: enc.setdefault(conv.stamp_to_s(m.header.stamp),
                                                       conv.encoders_from_msg(m)), qos.SENSOR_QOS)
    probe.create_subscription(JointState, topics.ESTIMATOR_STATE,
                              lambda m: est.setdefault(conv.stamp_to_s(m.header.stamp),
                                                       conv.coordinates_from_msg(m)), qos.STATE_QOS)
    assert spin_until(ex, lambda: len(set(enc) & set(est)) >= 50)
    for t in sorted(set(enc) & set(est)):
        # Raw means raw: the very encoder values, bit for bit.
        assert np.array_equal(est[t].position[ACTUATED], enc[t].position)
        assert np.array_equal(est[t].velocity[ACTUATED], enc[t].velocity)
    close(ex, [*nodes.values(), probe])


def test_launcher_exits_2_for_a_parameter_a_node_would_refuse(tmp_path):
    """Issue 25: the README's exit 2 for a bad parameter file, said by the launcher itself
    before any node starts (it used to start them and exit 1 when the controller refused)."""
    cfg = tmp_path / "config"
    shutil.copytree(CONFIG, cfg)
    (cfg / "dhsmc.yaml").write_text("/**/controller_node:\n  ros__parameters:\n"
                                    "    controller: dhsmc\n    k1: -1.0\n")
    r = subprocess.run([sys.executable, "-m", "tripod_bringup.launch.main", "--duration", "1",
                        "--config-dir", str(cfg), "--quiet"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "controller_node" in r.stderr and "k1" in r.stderr


def _nodes_of(launcher_pid: int) -> list[int]:
    """Pids of the live node processes a tripod-launch started (their environment names it)."""
    from tripod_runtime.process import PARENT_ENV
    mark = f"{PARENT_ENV}={launcher_pid}".encode()
    found = []
    for d in Path("/proc").iterdir():
        try:
            if d.name.isdigit() and mark in (d / "environ").read_bytes().split(b"\0") and \
                    (d / "stat").read_text().split()[2] != "Z":
                found.append(int(d.name))
        except OSError:
            continue  # gone, or not ours to read
    return found


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_no_node_outlives_the_launcher(how):
    """SIGTERM (a `timeout`, a supervisor) stops the nodes as Ctrl-C does; after a SIGKILL,
    which the launcher cannot catch, the kernel tells each node (PR_SET_PDEATHSIG) and they
    stop too: no orphaned simulator keeps publishing into the next run."""
    launcher = subprocess.Popen([sys.executable, "-m", "tripod_bringup.launch.main", "--duration",
                                 "1000", "--config-dir", str(CONFIG), "--quiet"])
    try:
        deadline = time.monotonic() + 60.0
        while len(_nodes_of(launcher.pid)) < 3 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert len(_nodes_of(launcher.pid)) == 3, "the three nodes did not start"
        launcher.send_signal(how)
        launcher.wait(timeout=60.0)
        deadline = time.monotonic() + 30.0
        while _nodes_of(launcher.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _nodes_of(launcher.pid), "nodes outlived their launcher"
    finally:
        for pid in _nodes_of(launcher.pid):
            os.kill(pid, signal.SIGKILL)
        if launcher.poll() is None:
            launcher.kill()


def test_launcher_set_overrides_the_parameter_files(ros_context):
    # noise.yaml sets sensors.imu.rate_hz: 250; --set must win over every file.
    args = plan(parse_args(["--config-dir", str(CONFIG), "--set", "sim_node",
                            "sensors.imu.rate_hz:=125", "--set", "sim_node",
                            "lock_step_timeout_s:=2.5"])).args
    sim = build_nodes({"sim_node": args["sim_node"]}, context=ros_context)["sim_node"]
    try:
        assert sim.sensors.imu.rate_hz == 125.0
        assert sim.runner.cfg.lock_step_timeout_s == 2.5
    finally:
        sim.destroy_node()


def test_the_clock_guard_takes_what_the_simulator_could_have_run_and_resets_once_per_run():
    """ClockGuard (the decision behind guard_sim_clock, pure): a far jump ahead is refused
    unless the wall time since the last clock taken lets the simulator have run that far (a
    node held up follows the simulation again); a clock going back is refused unless the
    simulator announced a newer run, and then taken as a reset exactly once."""
    import pytest

    from tripod_common.errors import MessageError
    from tripod_common.stamps import ClockGuard
    guard = ClockGuard(0.5, max_speed=100.0)
    guard.announce(1000)                         # the run the node joins
    assert guard.take(1.0, wall_s=0.0) is False  # the first clock is taken as it comes
    with pytest.raises(MessageError, match="ahead"):
        guard.take(3.0, wall_s=0.001)            # 2 s of sim in 1 ms of wall: limit 0.6 s
    assert guard.take(1.002, wall_s=0.002) is False
    assert guard.take(4.0, wall_s=0.1) is False  # held up 98 ms: limit 0.5 + 9.8 s
    with pytest.raises(MessageError, match="goes back"):
        guard.take(0.5, wall_s=0.2)              # a valid past clock, no new run: refused
    guard.announce(500)                          # an older announcement changes nothing
    with pytest.raises(MessageError, match="goes back"):
        guard.take(0.5, wall_s=0.3)
    guard.announce(2000)                         # the simulator's ~/reset
    assert guard.take(0.0, wall_s=0.4) is True   # the reset, once
    assert guard.take(0.01, wall_s=0.5) is False
    with pytest.raises(MessageError, match="goes back"):
        guard.take(0.005, wall_s=0.6)            # the same announcement: no second reset
    assert guard.resets == 1


def test_spin_while_in_chunks_handles_every_event_and_stops_on_its_condition(ros_context):
    # spin_while(poll_s=...) (issue 10): the events of a chunk are handled without a return to
    # Python, the condition is asked between chunks, and every wait stays bounded
    from tripod_runtime.spinning import spin_while
    node = rclpy.create_node("spin_probe", context=ros_context)
    ex = make_executor(ros_context)
    ex.add_node(node)
    try:
        ticks = []
        node.create_timer(0.002, lambda: ticks.append(time.monotonic()))
        # true until 100 timer events were handled: chunks of 20 ms hold ~10 events each
        assert spin_while(ex, lambda: len(ticks) < 100, timeout_s=30.0, poll_s=0.02)
        assert 100 <= len(ticks) < 100 + 20  # stopped within one chunk of the condition
        # a condition that never turns false ends at the timeout, with False
        t0 = time.monotonic()
        assert not spin_while(ex, lambda: True, timeout_s=0.2, poll_s=0.05)
        assert 0.2 <= time.monotonic() - t0 < 5.0  # (generous: only against a hang)
    finally:
        ex.remove_node(node)
        node.destroy_node()


def test_spin_while_in_chunks_keeps_its_memory_flat(ros_context):
    # issue 25: a node spins in chunks for a whole run (`run`); each chunk's wait must leave
    # nothing behind. With one future kept for the whole spin, the SingleThreadedExecutor
    # (the recorder's: it reads the message info) added two done callbacks to it per chunk,
    # ~490 B: 975 kB over these 2000 chunks (the recorder grew 7.6 % in a 10-minute soak).
    # Measured now: 1.5 kB. The bound, 58 kB, is ~17x under the leak and ~40x over that
    # (tracemalloc counts Python allocations only; an iterator counts the chunks, no list)
    import tracemalloc

    from tripod_runtime.spinning import spin_while
    node = rclpy.create_node("spin_memory_probe", context=ros_context)
    ex = make_executor(ros_context, message_info=True)
    ex.add_node(node)
    try:
        def chunks(n):
            left = iter(range(n))
            return lambda: next(left, None) is not None

        assert spin_while(ex, chunks(200), timeout_s=60.0, poll_s=1e-4)  # (warm-up)
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        assert spin_while(ex, chunks(2000), timeout_s=60.0, poll_s=1e-4)
        grown = tracemalloc.get_traced_memory()[0] - before
        tracemalloc.stop()
        assert grown < 58_000, grown
    finally:
        ex.remove_node(node)
        node.destroy_node()

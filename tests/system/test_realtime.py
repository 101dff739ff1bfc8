"""Real-time scheduling of the loop's processes (issue 10): `--rt-priority`, $TRIPOD_RT_PRIORITY
and `tripod_runtime.realtime.realtime_scheduling`.

A node process asked for SCHED_FIFO puts every one of its threads under it (the middleware's
included: a thread left at normal priority is one the loop waits for), or says why not and
runs at normal priority; the launcher asks for it in a paced free run only.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from tests.harness import kill_processes
from tripod_bringup.launch.arguments import parse_args
from tripod_bringup.launch.planning import DEFAULT_RT_PRIORITY, LOOP_NODES, plan
from tripod_runtime.realtime import RT_PRIORITY_ENV, realtime_priority_from_env

WAIT_S = 60.0  # only against a hang (a node process starts in 2-5 s)


@pytest.mark.core
def test_the_priority_variable_is_read_and_checked():
    assert realtime_priority_from_env({}) == 0
    assert realtime_priority_from_env({RT_PRIORITY_ENV: " "}) == 0
    assert realtime_priority_from_env({RT_PRIORITY_ENV: "7"}) == 7
    for bad in ("high", "-1", "100", "2.5"):
        with pytest.raises(ValueError, match=RT_PRIORITY_ENV):
            realtime_priority_from_env({RT_PRIORITY_ENV: bad})


def _env(*argv: str) -> dict[str, dict[str, str]]:
    return plan(parse_args(["--quiet", *argv])).env


@pytest.mark.core
def test_the_launcher_asks_for_it_in_a_paced_free_run_only():
    free = _env("--free-run")
    assert {n: free[n][RT_PRIORITY_ENV] for n in LOOP_NODES} == \
        dict.fromkeys(LOOP_NODES, str(DEFAULT_RT_PRIORITY))
    # the recorder below the loop (at normal priority it fell behind and lost messages)
    recorded = _env("--free-run", "--record", "/tmp/x.mcap")
    assert recorded["recorder_node"][RT_PRIORITY_ENV] == str(DEFAULT_RT_PRIORITY - 5)
    assert recorded["sim_node"][RT_PRIORITY_ENV] == str(DEFAULT_RT_PRIORITY)
    assert _env("--record", "/tmp/x.mcap")["recorder_node"][RT_PRIORITY_ENV] == "0"
    assert _env("--free-run", "--rt-priority", "3", "--record", "/tmp/x.mcap")[
        "recorder_node"][RT_PRIORITY_ENV] == "1"
    # in lock-step (no period is late there) at the loop's own: it is never outrun
    assert _env("--rt-priority", "3", "--record", "/tmp/x.mcap")[
        "recorder_node"][RT_PRIORITY_ENV] == "3"
    for argv in ((), ("--free-run", "--real-time-factor", "0"),  # lock-step; never sleeps
                 ("--free-run", "--rt-priority", "0")):
        assert {e[RT_PRIORITY_ENV] for e in _env(*argv).values()} == {"0"}, argv
    assert _env("--rt-priority", "3")["sim_node"][RT_PRIORITY_ENV] == "3"  # asked for: given
    with pytest.raises(SystemExit):
        parse_args(["--rt-priority", "urgent"])


@pytest.mark.core
def test_on_a_single_cpu_auto_leaves_the_loop_to_the_normal_scheduler():
    # (taskset -c 0: three real-time processes of one priority starved each other and the
    # recorder; measured p50 command latency 2.3 s at 1x) an explicit priority is still given
    from tripod_bringup.launch.planning import rt_priority
    paced = parse_args(["--quiet", "--free-run"])
    assert rt_priority(paced, cpus=2) == DEFAULT_RT_PRIORITY
    assert rt_priority(paced, cpus=1) == 0
    assert rt_priority(parse_args(["--quiet", "--free-run", "--rt-priority", "7"]), cpus=1) == 7


def _policies(pid: int) -> set[tuple[int, int]]:
    out = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out.add((os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)).sched_priority))
        except ProcessLookupError:
            continue
    return out


def _permitted() -> bool:
    """Whether this machine lets us make a thread SCHED_FIFO (checked in a child)."""
    child = subprocess.run([sys.executable, "-c", "import os; os.sched_setscheduler(0, "
                            "os.SCHED_FIFO, os.sched_param(1))"], capture_output=True)
    return child.returncode == 0


def test_a_node_process_puts_every_thread_under_sched_fifo(tmp_path):
    log = tmp_path / "controller.log"
    env = {**os.environ, RT_PRIORITY_ENV: "5"}  # (the test's own ROS domain: conftest)
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, "-m", "tripod_controller.controller_node"],
                                env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and proc.poll() is None and \
                "SCHED_FIFO priority 5" not in log.read_text():
            time.sleep(0.05)
        text = log.read_text()
        assert "SCHED_FIFO priority 5" in text, text
        policies = _policies(proc.pid)
        threads = len(os.listdir(f"/proc/{proc.pid}/task"))
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=WAIT_S) == 0, log.read_text()
    finally:
        kill_processes([proc])
    if _permitted():
        assert "running under SCHED_FIFO priority 5" in text
        # the executor's and every middleware thread (Fast DDS runs several per process)
        assert threads > 1 and policies == {(os.SCHED_FIFO, 5)}, policies
    else:
        assert "not permitted" in text and "running at normal priority" in text
        assert policies == {(os.SCHED_OTHER, 0)}, policies


def test_a_bad_priority_variable_stops_the_node_with_exit_2():
    env = {**os.environ, RT_PRIORITY_ENV: "urgent"}
    done = subprocess.run([sys.executable, "-m", "tripod_sim.sim_node"], env=env,
                          capture_output=True, text=True, timeout=WAIT_S)
    assert done.returncode == 2, done.stderr
    assert RT_PRIORITY_ENV in done.stderr and "urgent" in done.stderr


@pytest.mark.core
def test_the_demo_runs_its_lock_step_runs_real_time_on_two_cpus_or_more():
    # (a lock-step chain is one core's worth of work; nothing but the recorder watches a demo
    # run) the launcher's own default leaves lock-step at normal priority
    from tripod_bringup.launch.planning import rt_priority, unattended_priority
    assert unattended_priority(cpus=2) == DEFAULT_RT_PRIORITY
    assert unattended_priority(cpus=1) == 0
    assert rt_priority(parse_args(["--quiet"]), cpus=2) == 0

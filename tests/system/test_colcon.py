"""The workspace builds with colcon and its installed executables run the closed loop the way
``ros2 run <pkg> <exe>`` starts them (issue 5, DESIGN.md section 1).

colcon comes from PyPI (colcon-core, colcon-ros, colcon-python-setup-py; requirements.txt).
The environment of the nodes is what sourcing ``install/setup.sh`` gives (PYTHONPATH with each
package's ``lib/python3.11/site-packages`` first, AMENT_PREFIX_PATH), taken from a real shell
that sources it. The nodes run with ``PYTHONVERBOSE=1``, so their stderr names the file every
module was loaded from: that is how the test knows the code came from ``install/`` and not
from the editable source checkout in the venv.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import next_domain_id
from tests.harness import kill_processes, stop_processes

REPO = Path(__file__).resolve().parents[2]
COLCON = Path(sys.executable).parent / "colcon"
EXECUTABLES = {"sim_node": "tripod_sim", "estimator_node": "tripod_estimator",
               "controller_node": "tripod_controller"}
PACKAGES = tuple(sorted(p.name for p in
                        (Path(__file__).resolve().parents[2] / "src").glob("tripod_*")
                        if p.is_dir()))
BUILD_TIMEOUT_S = 120.0   # ~5 s on this machine; generous for a loaded CI box
# A hang guard, not a speed bound: warm start-up is ~5 s, but a fresh install compiles the
# kernels in three processes at once on 2 cores, and a loaded CI box missed 30 s.
LOOP_DEADLINE_S = 150.0
SIM_TIME_TARGET_S = 0.3   # 150 control periods at 500 Hz
STOP_TIMEOUT_S = 60.0    # a hang guard: a node still starting (cold imports) handles SIGINT late
# A module load line of PYTHONVERBOSE: "# code object from /p/x.py" or "# /p/__pycache__/x.pyc
# matches /p/x.py".
LOADED_FROM = re.compile(r"^# (?:code object from|\S+ matches) '?(\S+?\.py)'?$", re.M)


@pytest.fixture(scope="module")
def install(tmp_path_factory) -> Path:
    if not COLCON.is_file():
        pytest.fail(f"colcon is not installed beside {sys.executable} (requirements.txt)")
    tmp = tmp_path_factory.mktemp("colcon")
    r = subprocess.run([str(COLCON), "--log-base", str(tmp / "log"), "build",
                        "--base-paths", str(REPO / "src"), "--build-base", str(tmp / "build"),
                        "--install-base", str(tmp / "install")],
                       cwd=tmp, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert r.returncode == 0, f"colcon build failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return tmp / "install"


def sourced_env(install: Path) -> dict[str, str]:
    """The environment after ``. install/setup.sh`` in a POSIX shell, on our own domain."""
    r = subprocess.run(["sh", "-c", '. "$1/setup.sh" && env -0', "sh", str(install)],
                       capture_output=True, text=True, timeout=30, check=True)
    env = dict(line.split("=", 1) for line in r.stdout.split("\0") if "=" in line)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(next_domain_id())
    return env


def test_workspace_installs_every_package_and_the_config(install):
    for pkg in PACKAGES:
        marker = install / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg
        assert marker.is_file(), f"{pkg} is not registered in the ament index of {install}"
    for exe, pkg in EXECUTABLES.items():
        assert os.access(install / pkg / "lib" / pkg / exe, os.X_OK), f"{pkg} {exe} missing"
    env = sourced_env(install)
    first = env["PYTHONPATH"].split(os.pathsep)[0]
    assert first.startswith(str(install)), f"PYTHONPATH does not start in install/: {first}"
    # The launcher finds the parameter files in the installed share/ through ament_index.
    r = subprocess.run([sys.executable, "-c", "from tripod_bringup.launch.planning import "
                        "default_config_dir; print(default_config_dir())"],
                       env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    config = Path(r.stdout.strip())
    assert config == install / "tripod_bringup" / "share" / "tripod_bringup" / "config"
    assert {"scenario.yaml", "noise.yaml", "estimator.yaml", "dhsmc.yaml"} <= \
        {p.name for p in config.glob("*.yaml")}


class ClockProbe:
    """Subscribes /clock in its own rclpy Context and reports the latest sim time."""

    def __init__(self, domain_id: int):
        import rclpy
        from rosgraph_msgs.msg import Clock

        from tripod_msgs_py import conversions as conv
        from tripod_msgs_py import qos, topics
        self._rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node("colcon_test_probe", context=self.ctx)
        self.t_s = -1.0
        self.node.create_subscription(
            Clock, topics.CLOCK, lambda m: setattr(self, "t_s", conv.clock_from_msg(m)),
            qos.CLOCK_QOS)
        from tripod_runtime.spinning import make_executor
        self.executor = make_executor(self.ctx)
        self.executor.add_node(self.node)

    def wait_for(self, t_s: float, deadline_s: float, procs) -> bool:
        end = time.monotonic() + deadline_s
        while time.monotonic() < end and self.t_s < t_s:
            self.executor.spin_once(timeout_sec=0.1)
            if any(p.poll() is not None for p in procs.values()):
                return False
        return self.t_s >= t_s

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.ctx)


def test_installed_executables_close_the_loop_and_stop_cleanly(install, tmp_path):
    from tripod_bringup.launch.arguments import parse_args
    from tripod_bringup.launch.planning import plan
    env = sourced_env(install)
    env["PYTHONVERBOSE"] = "1"  # stderr names the file of every imported module
    config = install / "tripod_bringup" / "share" / "tripod_bringup" / "config"
    # Lock-step with the launcher's parameter files; end_time 5 s so the sim is still
    # running when the probe looks.
    args = plan(parse_args(["--duration", "5", "--config-dir", str(config)])).args
    probe = ClockProbe(int(env["ROS_DOMAIN_ID"]))
    procs, logs = {}, {}
    try:
        for exe, pkg in EXECUTABLES.items():
            logs[exe] = open(tmp_path / f"{exe}.stderr", "w")
            # ros2 run <pkg> <exe> --ros-args ... execs this file with the sourced environment.
            procs[exe] = subprocess.Popen([str(install / pkg / "lib" / pkg / exe), *args[exe]],
                                          env=env, stdout=subprocess.DEVNULL, stderr=logs[exe])
        # Lock-step: the sim steps only on a command answering its latest measurement, or
        # after a 1 s timeout per period; 150 periods within the deadline need the loop closed.
        reached = probe.wait_for(SIM_TIME_TARGET_S, LOOP_DEADLINE_S, procs)
        early = {n: p.returncode for n, p in procs.items() if p.poll() is not None}
        codes = stop_processes(procs, timeout_s=STOP_TIMEOUT_S)  # -9: ignored SIGINT
    finally:
        kill_processes(procs.values())
        for f in logs.values():
            f.close()
        probe.close()

    stderr = {n: (tmp_path / f"{n}.stderr").read_text(errors="replace") for n in procs}

    def tail(n):
        lines = [ln for ln in stderr[n].splitlines() if not ln.startswith(("#", "import "))]
        return "\n".join(lines[-20:])

    assert not early, f"nodes exited before the loop ran: {early}\n" + \
        "\n".join(f"--- {n}\n{tail(n)}" for n in early)
    assert reached, f"sim time reached only {probe.t_s:.3f} s within {LOOP_DEADLINE_S} s"
    assert codes == {n: 0 for n in procs}, "exit codes after SIGINT: " + str(codes) + "\n" + \
        "\n".join(f"--- {n}\n{tail(n)}" for n in procs)
    for exe, pkg in EXECUTABLES.items():
        ours = [Path(p) for p in LOADED_FROM.findall(stderr[exe]) if "/tripod_" in p]
        assert any(p.name == f"{exe}.py" and pkg in p.parts for p in ours), \
            f"{exe}: no load of {pkg}/{exe}.py seen in its verbose import log"
        outside = [str(p) for p in ours if not p.is_relative_to(install)]
        assert not outside, f"{exe} imported our modules from outside install/: {outside[:5]}"

"""Repository layout (DESIGN.md section 1, STYLE.md convention 1)."""
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = tuple(sorted(p.name for p in
                        (Path(__file__).resolve().parents[1] / "src").glob("tripod_*")
                        if p.is_dir()))
# Shell modules: the nodes, and the bringup tools that drive nodes. rclpy.qos is plain data
# (profiles) and rclpy.serialization the C (de)serializer of the messages (no node, no init),
# so the contract may use them; nothing else in a core may touch rclpy.
ROS_SHELLS = re.compile(r"(_node|launch|ros_runtime)\.py$")
# The rclpy side of a shell too long for one file, named here (no policy: what it feeds is
# pure and tested apart): the recorder's receive thread (a wait set) and the viewer's clients
# of the nodes' parameter services.
ALLOWED_CORE_RCLPY = {("tripod_msgs_py", "qos.py"), ("tripod_msgs_py", "cdr.py"),
                      ("tripod_bringup", "recorder_receive.py"),
                      ("tripod_bringup", "run_parameters.py")}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_each_package_is_an_ament_python_package(pkg):
    d = ROOT / "src" / pkg
    for f in ("package.xml", "setup.py", "setup.cfg", f"resource/{pkg}", f"{pkg}/__init__.py"):
        assert (d / f).exists(), f"{pkg}: missing {f}"
    xml = ET.parse(d / "package.xml").getroot()
    assert xml.get("format") == "3"
    assert xml.findtext("name") == pkg
    assert xml.find("export/build_type").text == "ament_python"
    assert f"lib/{pkg}" in (d / "setup.cfg").read_text()


@pytest.mark.parametrize("pkg", PACKAGES)
def test_core_is_ros_free(pkg):
    for f in (ROOT / "src" / pkg / pkg).rglob("*.py"):
        if ROS_SHELLS.search(f.name) or (pkg, f.name) in ALLOWED_CORE_RCLPY:
            continue
        bad = re.search(r"^\s*(import|from) rclpy", f.read_text(), re.M)
        assert bad is None, f"{f.relative_to(ROOT)} imports rclpy in a core module"


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_declares_every_tripod_package_it_imports(pkg):
    """colcon orders the build and rosdep installs by package.xml: it must not lie."""
    d = ROOT / "src" / pkg
    declared = {e.text for e in ET.parse(d / "package.xml").getroot().iter("exec_depend")}
    for f in (d / pkg).rglob("*.py"):
        for used in re.findall(r"^\s*(?:from|import) (tripod_[a-z_]+)", f.read_text(), re.M):
            assert used == pkg or used in declared, \
                f"{f.relative_to(ROOT)} imports {used}, not an exec_depend of {pkg}"


# DESIGN.md section 1: dependencies point down only. The bottom layer (description, contract,
# scenario) imports no package above it; the simulator and the estimator never the controller.
LAYER_FORBIDDEN = {
    "tripod_description": {"tripod_scenario", "tripod_sim", "tripod_estimator",
                           "tripod_controller", "tripod_bringup"},
    "tripod_scenario": {"tripod_sim", "tripod_estimator", "tripod_controller", "tripod_bringup"},
    "tripod_sim": {"tripod_estimator", "tripod_controller", "tripod_bringup"},
    "tripod_estimator": {"tripod_sim", "tripod_controller", "tripod_bringup"},
    "tripod_controller": {"tripod_sim", "tripod_estimator", "tripod_bringup"},
}


@pytest.mark.parametrize("pkg", sorted(LAYER_FORBIDDEN))
def test_dependencies_point_down_only(pkg):
    for f in (ROOT / "src" / pkg / pkg).rglob("*.py"):
        for used in re.findall(r"^\s*(?:from|import) (tripod_[a-z_]+)", f.read_text(), re.M):
            assert used not in LAYER_FORBIDDEN[pkg], f"{f.relative_to(ROOT)} imports {used}"


# STYLE.md convention 6 (issue 30): a node shell holds parameters, publishers, subscriptions,
# conversions and one core call, about SHELL_LINES lines; its policy lives in pure modules
# with their own tests (sim: runner.py, pacing.py, sim_messages.py; controller: supervised.py;
# estimator: stream.py, status.py, estimate_messages.py; recorder: recorder.py's
# ReceiveStalls, DrainWait; the tools' command lines: node_cli.py). The shells still above it
# may not grow: the ratchet below only falls.
SHELL_LINES = 150
SHELL_LINES_NOW = {"sim_node.py": 167, "controller_node.py": 155, "estimator_node.py": 177,
                   "recorder_node.py": 206}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_node_shells_stay_within_their_line_budget(pkg):
    for f in (ROOT / "src" / pkg / pkg).glob("*_node.py"):
        lines = len(f.read_text().splitlines())
        budget = SHELL_LINES_NOW.get(f.name, SHELL_LINES)
        assert lines <= budget, (f"{f.relative_to(ROOT)}: {lines} lines, budget {budget}: "
                                 "move its policy into a pure module of its package")


def test_the_policy_modules_of_the_shells_are_ros_free():
    """What left the shells must not take rclpy with it (test_core_is_ros_free covers every
    core module; these are named so that a rename cannot slip one into ROS_SHELLS)."""
    for rel in ("tripod_sim/tripod_sim/runner.py", "tripod_sim/tripod_sim/pacing.py",
                "tripod_sim/tripod_sim/sim_messages.py",
                "tripod_estimator/tripod_estimator/estimate_messages.py",
                "tripod_controller/tripod_controller/supervised.py",
                "tripod_estimator/tripod_estimator/status.py",
                "tripod_bringup/tripod_bringup/node_cli.py"):
        f = ROOT / "src" / rel
        assert not ROS_SHELLS.search(f.name)
        assert re.search(r"^\s*(import|from) rclpy", f.read_text(), re.M) is None, rel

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
# Modules that may import rclpy: the node shells (*_node.py), the node runtime, and the
# launcher's process control and in-process run, and the rclpy side of a shell too long for
# one file (no policy: what it feeds is pure and tested apart): the recorder's receive thread
# (a wait set) and the viewer's clients of the nodes' parameter services. rclpy.qos is plain
# data (profiles) and rclpy.serialization the C (de)serializer of the messages (no node, no
# init), so the contract may use them; nothing else in a core may touch rclpy.
ROS_SHELLS = re.compile(r"_node\.py$")
ROS_MODULES = {"tripod_msgs_py/qos.py", "tripod_msgs_py/cdr.py",
               "tripod_bringup/launch/processes.py", "tripod_bringup/launch/in_process.py",
               "tripod_bringup/launch/planning.py", "tripod_bringup/recording/recorder_receive.py",
               "tripod_bringup/view/run_parameters.py"}
ROS_PACKAGES = {"tripod_runtime"}  # except its pure modules below
PURE_RUNTIME = {"sources.py", "realtime.py", "node_cli.py", "version.py"}


def may_import_rclpy(pkg: str, f: Path) -> bool:
    rel = f.relative_to(ROOT / "src" / pkg).as_posix()
    if ROS_SHELLS.search(f.name) or rel in ROS_MODULES:
        return True
    return pkg in ROS_PACKAGES and f.name not in PURE_RUNTIME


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
        if may_import_rclpy(pkg, f):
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


# DESIGN.md section 1: the layers, bottom up, and what each may import; nothing runs back up.
# A layer is a package, or for tripod_bringup one of its subpackages (its top-level modules,
# the demo, are the layer "tripod_bringup", above them all). Within a layer anything goes.
_CORE = {"tripod_common", "tripod_description", "tripod_scenario", "tripod_msgs_py",
         "tripod_runtime"}
_BELOW_BRINGUP = _CORE | {"tripod_sim", "tripod_estimator", "tripod_controller", "tripod_loop"}
ALLOWED_IMPORTS = {
    "tripod_common": set(),
    "tripod_description": {"tripod_common"},
    "tripod_scenario": {"tripod_common", "tripod_description"},
    "tripod_msgs_py": {"tripod_common", "tripod_description"},  # the message contract only
    "tripod_runtime": {"tripod_common", "tripod_description", "tripod_msgs_py"},
    "tripod_sim": _CORE,
    "tripod_estimator": _CORE,
    "tripod_controller": _CORE,
    "tripod_loop": _CORE | {"tripod_sim", "tripod_estimator", "tripod_controller"},
    "tripod_bringup.recording": _CORE,
    "tripod_bringup.view": _CORE,
    "tripod_bringup.analysis": _BELOW_BRINGUP | {"tripod_bringup.recording"},
    # the launcher builds the nodes of an in-process run and records it
    "tripod_bringup.launch": _BELOW_BRINGUP | {"tripod_bringup.recording"},
    # the sweep takes the launcher's parameter files (launch.planning.default_config_dir)
    "tripod_bringup.sweep": _BELOW_BRINGUP | {"tripod_bringup.launch"},
    "tripod_bringup": _BELOW_BRINGUP | {"tripod_bringup.launch", "tripod_bringup.recording",
                                        "tripod_bringup.analysis", "tripod_bringup.sweep",
                                        "tripod_bringup.view"},
}
IMPORT = re.compile(r"^\s*(?:from|import) (tripod_[a-z_]+(?:\.[a-z_]+)?)", re.M)


def layer_of(module: str) -> str:
    """"tripod_bringup.sweep.grid" -> "tripod_bringup.sweep"; "tripod_sim.plant" -> "tripod_sim"."""
    parts = module.split(".")
    sub = ".".join(parts[:2])
    return sub if parts[0] == "tripod_bringup" and sub in ALLOWED_IMPORTS else parts[0]


def module_of(f: Path) -> str:
    return ".".join(f.relative_to(ROOT / "src" / f.relative_to(ROOT / "src").parts[0])
                    .with_suffix("").parts)


def test_every_package_and_subpackage_is_a_layer():
    found = set(PACKAGES) | {f"tripod_bringup.{d.name}" for d in
                             (ROOT / "src/tripod_bringup/tripod_bringup").iterdir()
                             if (d / "__init__.py").is_file()}
    assert found == set(ALLOWED_IMPORTS), "ALLOWED_IMPORTS must name every layer once"


@pytest.mark.parametrize("pkg", PACKAGES)
def test_dependencies_point_down_only(pkg):
    for f in (ROOT / "src" / pkg / pkg).rglob("*.py"):
        layer = layer_of(module_of(f))
        for used in IMPORT.findall(f.read_text()):
            target = layer_of(used)
            assert target == layer or target in ALLOWED_IMPORTS[layer], \
                f"{f.relative_to(ROOT)} ({layer}) imports {used} ({target}): not below it"


# STYLE.md convention 6 (issue 30): a node shell holds parameters, publishers, subscriptions,
# conversions and one core call, at most SHELL_LINES lines; its policy lives in pure modules
# with their own tests (sim: runner.py, pacing.py, sim_messages.py; controller: supervised.py;
# estimator: stream.py, inputs.py, status.py, estimate_messages.py; recorder: recorder.py's
# ReceiveStalls, DrainWait, TruthGate, open_sink, finish_recording; the tools' command lines:
# tripod_runtime's node_cli.py).
SHELL_LINES = 150


@pytest.mark.parametrize("pkg", PACKAGES)
def test_node_shells_stay_within_their_line_budget(pkg):
    for f in (ROOT / "src" / pkg / pkg).rglob("*_node.py"):
        lines = len(f.read_text().splitlines())
        assert lines <= SHELL_LINES, (f"{f.relative_to(ROOT)}: {lines} lines, budget "
                                      f"{SHELL_LINES}: move its policy into a pure module of "
                                      "its package")


def test_the_policy_modules_of_the_shells_are_ros_free():
    """What left the shells must not take rclpy with it (test_core_is_ros_free covers every
    core module; these are named so that a rename cannot slip one into ROS_SHELLS)."""
    for rel in ("tripod_sim/tripod_sim/runner.py", "tripod_sim/tripod_sim/pacing.py",
                "tripod_sim/tripod_sim/sim_messages.py",
                "tripod_estimator/tripod_estimator/estimate_messages.py",
                "tripod_controller/tripod_controller/supervised.py",
                "tripod_estimator/tripod_estimator/status.py",
                "tripod_estimator/tripod_estimator/inputs.py",
                "tripod_runtime/tripod_runtime/node_cli.py",
                "tripod_runtime/tripod_runtime/sources.py",
                "tripod_runtime/tripod_runtime/realtime.py"):
        f = ROOT / "src" / rel
        assert not may_import_rclpy(rel.split("/")[0], f)
        assert re.search(r"^\s*(import|from) rclpy", f.read_text(), re.M) is None, rel

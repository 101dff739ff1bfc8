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
ALLOWED_CORE_RCLPY = {("tripod_msgs_py", "qos.py"), ("tripod_msgs_py", "cdr.py")}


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

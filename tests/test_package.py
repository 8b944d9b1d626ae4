"""package.xml declares every ROS package the code imports (issue 14, point 8)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CODE_DIRS = ("emp_ros", "sim", "emp_perception")
_IMPORT = re.compile(r"^\s*(?:from|import)\s+([A-Za-z_][A-Za-z0-9_]*)", re.MULTILINE)
_TYPE_NAME = re.compile(r"[\"']([a-z][a-z0-9_]*)/(?:msg|srv|action)/[A-Z]\w*[\"']")


def _is_ros_package(name: str) -> bool:
    return name == "rclpy" or name.endswith(("_msgs", "_interfaces", "_srvs"))


def _ros_packages_used() -> dict[str, str]:
    """{ROS package: first file using it}, from imports and 'pkg/msg/Type' names."""
    used: dict[str, str] = {}
    for d in CODE_DIRS:
        for path in sorted((REPO / d).rglob("*.py")):
            text = path.read_text()
            for name in _IMPORT.findall(text) + _TYPE_NAME.findall(text):
                if _is_ros_package(name):
                    used.setdefault(name, str(path.relative_to(REPO)))
    return used


def _declared() -> set[str]:
    root = ET.parse(REPO / "package.xml").getroot()
    tags = ("depend", "exec_depend", "build_depend", "build_export_depend")
    return {e.text.strip() for t in tags for e in root.iter(t) if e.text}


def test_every_imported_ros_package_is_declared():
    used = _ros_packages_used()
    assert {"rclpy", "rcl_interfaces", "std_msgs", "sensor_msgs"} <= set(used)  # the scan works
    missing = {pkg: where for pkg, where in used.items() if pkg not in _declared()}
    assert not missing, f"not in package.xml: {missing}"


def test_python_dependencies_use_rosdep_keys():
    declared = _declared()
    for key in ("python3-numpy", "python3-scipy", "python3-yaml", "python3-opencv"):
        assert key in declared
    # pip-only packages by their '-pip' rosdep key where rosdistro has one
    assert "python3-pybullet-pip" in declared
    # no bare pip names (rosdep cannot resolve them)
    assert not declared & {"numpy", "scipy", "pybullet", "cvxpy", "opencv-python-headless"}

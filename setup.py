"""setuptools shim: the ROS package data files, and `setup.py` for colcon's ament_python.

All metadata (name, version, dependencies, packages, console scripts) lives in
pyproject.toml; this file only adds the files that make an install visible to ROS tools:
the ament index marker and package.xml (``ros2 run emp_ros <executable>``, ``ros2 pkg``), and
the bundled configuration (scenes, tag bodies, parameter files, graphs).
Non-editable pip installs and colcon builds install them; editable installs do not.
"""

from glob import glob

from setuptools import setup

PACKAGE = "emp_ros"

setup(
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        # the bundled configuration (emp_core.config_files finds it under share/emp_ros/config)
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/config/graphs", sorted(glob("config/graphs/*.yaml"))),
        (f"share/{PACKAGE}/config/scenes", sorted(glob("config/scenes/*.yaml"))),
    ],
)

"""setuptools shim: the ROS package data files, and `setup.py` for colcon's ament_python.

All metadata (name, version, dependencies, packages, console scripts) lives in
pyproject.toml; this file only adds the files that make an install visible to ROS tools:
the ament index marker and package.xml (``ros2 run emp_ros <executable>``, ``ros2 pkg``).
Non-editable pip installs and colcon builds install them; editable installs do not.
"""

from glob import glob

from setuptools import setup

PACKAGE = "emp_ros"

setup(
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config/graphs", sorted(glob("config/graphs/*.yaml"))),
    ],
)

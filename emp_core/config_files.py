"""Where the bundled configuration lives: scenes, tag bodies, parameter files, graphs.

The files are kept once, in the repository's ``config/``. An install carries them as ROS
package data in ``<prefix>/share/emp_ros/config`` (``setup.py``'s data files: a wheel installed
with pip into a virtual environment, or a colcon build's ``install/emp_ros``). The lookup, in
order:

1. ``$EMP_CONFIG_DIR`` (a folder laid out like ``config/``);
2. the checkout ``emp_core`` is imported from (``pyproject.toml`` and ``config/`` beside it);
3. ``share/emp_ros/config`` under the installation prefix of this package (derived from where
   ``emp_core`` is installed: ``<prefix>/lib/pythonX.Y/site-packages``), beside the packages
   (``pip install --target DIR``), under ``sys.prefix``, and under every
   ``$AMENT_PREFIX_PATH`` entry.

:func:`config_dir` raises :class:`~emp_core.exceptions.PolicyFileError` naming every place it
looked when none holds the files.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from .exceptions import PolicyFileError

__all__ = ["config_dir", "config_file", "config_dir_candidates"]

_PACKAGE = "emp_ros"
_MARKER = "controller.yaml"  # present in every complete config folder


def config_dir_candidates() -> list[Path]:
    """The folders :func:`config_dir` tries, in order (existing or not)."""
    out: list[Path] = []
    env = os.environ.get("EMP_CONFIG_DIR")
    if env:
        out.append(Path(env))
    root = Path(__file__).resolve().parents[1]
    if (root / "pyproject.toml").is_file():
        out.append(root / "config")
    share = Path("share") / _PACKAGE / "config"
    # site-packages -> pythonX.Y -> lib -> prefix (a venv, a colcon install); and beside the
    # packages themselves (pip install --target DIR puts share/ into DIR)
    if len(root.parents) > 2:
        out.append(root.parents[2] / share)
    out.append(root / share)
    out.append(Path(sys.prefix) / share)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            out.append(Path(prefix) / share)
    seen: set[Path] = set()
    unique = []
    for p in out:
        if p not in seen:
            seen.add(p)
            unique.append(p)
    return unique


def config_dir() -> Path:
    """The configuration folder (see the module docstring for the lookup order)."""
    tried = config_dir_candidates()
    env = os.environ.get("EMP_CONFIG_DIR")
    if env:  # an explicit choice is not second-guessed
        p = Path(env)
        if not p.is_dir():
            raise PolicyFileError(f"$EMP_CONFIG_DIR={env} is not a folder")
        return p
    for p in tried:
        if (p / _MARKER).is_file():
            return p
    raise PolicyFileError(
        "the bundled configuration (scenes, tag configs, parameter files) was not found; "
        f"looked in: {', '.join(str(p) for p in tried)}. Install the package with pip or colcon "
        "(it installs share/emp_ros/config), run from a checkout, or set $EMP_CONFIG_DIR"
    )


def config_file(*parts: str) -> Path:
    """A file of the configuration folder, e.g. ``config_file("scenes", "empty.yaml")``.

    The path is returned whether or not the file exists (callers say what is missing).
    """
    return config_dir().joinpath(*parts)

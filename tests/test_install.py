"""An installed copy (a wheel, outside the checkout) finds its bundled configuration.

The wheel is built from this checkout, installed with ``pip install --no-deps --target`` into
a temporary folder (the dependencies come from the test's own environment), and used from a
working directory outside the checkout: scenes, tag configs and the parameter files resolve
under the install's ``share/emp_ros/config``, and the simulator node starts on a bundled scene.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from emp_ros.testing import node_env, unique_domain_id

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("install")
    wheels = tmp / "wheels"
    run = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(REPO)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    (whl,) = wheels.glob("*.whl")
    target = tmp / "site"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--target",
            str(target),
            str(whl),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    outside = tmp / "elsewhere"
    outside.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target)}
    for var in ("EMP_CONFIG_DIR", "EMP_SCENES_DIR", "EMP_TAG_CONFIG", "EMP_DATASETS"):
        env.pop(var, None)
    return target, outside, env


def test_installed_copy_resolves_its_config_outside_the_checkout(installed):
    target, outside, env = installed
    code = (
        "import emp_core, json\n"
        "from emp_core.config_files import config_dir\n"
        "from sim.scene import resolve_scene_path, load_scene\n"
        "from emp_perception.bodies import default_tag_config_path\n"
        "scene = resolve_scene_path('demo_book_placing')\n"
        "load_scene(scene)\n"  # follows its relative tag config (../tags.yaml)
        "print(json.dumps([emp_core.__file__, str(config_dir()), str(scene),\n"
        "                  str(default_tag_config_path())]))\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code],
        cwd=outside,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    import json

    core, cfg, scene, tags = json.loads(run.stdout.strip().splitlines()[-1])
    assert core.startswith(str(target)), core  # the installed copy, not the checkout
    share = target / "share" / "emp_ros" / "config"
    assert Path(cfg) == share
    assert Path(scene) == share / "scenes" / "demo_book_placing.yaml"
    assert Path(tags) == share / "tags.yaml"
    for name in ("controller.yaml", "fr3_franka_ros2.yaml", "graphs/closed_loop.yaml"):
        assert (share / name).is_file(), name


def test_missing_config_names_where_it_looked(installed, tmp_path):
    target, outside, env = installed
    broken = tmp_path / "site"
    subprocess.run(["cp", "-r", str(target), str(broken)], check=True)
    subprocess.run(["rm", "-rf", str(broken / "share")], check=True)
    code = "from sim.scene import resolve_scene_path; resolve_scene_path('empty')"
    run = subprocess.run(
        [sys.executable, "-c", code],
        cwd=outside,
        env={**env, "PYTHONPATH": str(broken)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode != 0
    assert "bundled configuration" in run.stderr and "EMP_CONFIG_DIR" in run.stderr, run.stderr


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_installed_sim_node_starts_on_a_bundled_scene(installed):
    target, outside, env = installed
    dom = unique_domain_id()
    node = node_env(dom, {"PYTHONPATH": str(target)})
    log = outside / "sim.log"
    with open(log, "w") as f:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sim.sim_node",
                "--ros-args",
                "-p",
                "scene:=book_placing",
                "-p",
                "camera_enabled:=false",
            ],
            cwd=outside,
            env=node,
            stdout=f,
            stderr=subprocess.STDOUT,
        )
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and "sim ready" not in log.read_text():
            assert proc.poll() is None, log.read_text()[-3000:]
            time.sleep(0.2)
        text = log.read_text()
        assert "sim ready" in text, text[-3000:]
        assert str(target / "share" / "emp_ros" / "config" / "scenes") in text
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()

"""Pick and place in the sim: the rigid grasp model, and one nominal multi-step trial."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pybullet")
pytest.importorskip("pinocchio")

from benchmarks.pick_and_place import (  # noqa: E402
    BOX,
    CUBES,
    in_box,
    learn,
    load_pick_and_place_scene,
    nominal_layout,
    ood_layout,
    run_trial,
)
from emp_core.exceptions import InvalidInputError  # noqa: E402
from sim.grasp import RigidGrasp  # noqa: E402
from sim.robot import FrankaSim  # noqa: E402

pytestmark = pytest.mark.timeout(120)


def _hold_tcp_at(sim, steps):
    """Keep the arm still (gravity compensation) for ``steps`` physics steps."""
    for _ in range(steps):
        sim.command_torque(sim.gravity_torque())
        sim.step()


@pytest.fixture()
def sim_with_cube_at_tcp():
    scene = load_pick_and_place_scene()
    with FrankaSim(scene) as sim:
        tcp = sim.ee_pose()
        # cube centred between the open fingers, 50 g, gravity on: it would fall if not held
        sim.set_object_pose("cube_a", np.r_[tcp[:3], 0.0, 0.0, 0.0, 1.0])
        yield sim


def test_grasp_attaches_on_closing_and_releases_on_opening(sim_with_cube_at_tcp):
    sim = sim_with_cube_at_tcp
    grasp = RigidGrasp(sim, CUBES)
    grasp.update()
    assert grasp.held is None  # gripper open: no grasp
    sim.set_gripper_width(0.0)
    for _ in range(300):
        _hold_tcp_at(sim, 1)
        if grasp.update() is not None:
            break
    assert grasp.held == "cube_a"
    assert 0.035 < sim.gripper_width < 0.045  # fingers stopped by the 4 cm cube
    rel0 = grasp.held_object2tcp()
    _hold_tcp_at(sim, 500)  # 0.5 s: held against gravity at the same relative pose
    rel1 = grasp.held_object2tcp()
    assert np.linalg.norm(rel1[:3] - rel0[:3]) < 2e-3
    z_held = sim.object_pose("cube_a")[2]
    sim.set_gripper_width(0.08)
    ev = grasp.update()
    assert ev is not None and ev.kind == "release" and grasp.held is None
    _hold_tcp_at(sim, 500)
    assert sim.object_pose("cube_a")[2] < z_held - 0.1  # fell once released
    assert [e.kind for e in grasp.events] == ["attach", "release"]


def test_grasp_needs_the_object_between_the_fingers():
    scene = load_pick_and_place_scene()
    with FrankaSim(scene) as sim:
        grasp = RigidGrasp(sim, CUBES)
        sim.set_gripper_width(0.0)  # closing in the air, cubes far away
        for _ in range(300):
            _hold_tcp_at(sim, 1)
            assert grasp.update() is None
        assert grasp.held is None
        with pytest.raises(InvalidInputError, match="no object"):
            RigidGrasp(sim, ["mug"])
        with pytest.raises(InvalidInputError, match="capture_radius"):
            RigidGrasp(sim, CUBES, capture_radius=0.0)


def test_in_box_footprint():
    lay = nominal_layout(load_pick_and_place_scene())
    box = lay[BOX]
    inside = np.r_[box[:3] + [0.0, 0.0, 0.026], 0.0, 0.0, 0.0, 1.0]
    outside = np.r_[box[:3] + [0.0, 0.2, 0.02], 0.0, 0.0, 0.0, 1.0]
    assert in_box(inside, box)
    assert not in_box(outside, box)


def test_ood_layout_puts_the_box_between_the_cubes():
    rng = np.random.default_rng(3)
    for _ in range(20):
        lay = ood_layout(rng)
        assert lay["cube_a"][1] < lay[BOX][1] - 0.15 < lay[BOX][1] + 0.15 < lay["cube_b"][1]


@pytest.fixture(scope="module")
def learned():
    return learn(seed=0)


def test_one_demo_gives_gripper_cut_segments(learned):
    segments, demo, objects, _ = learned
    widths = [s.gripper_after for s in segments if s.gripper_after is not None]
    assert widths == [0.0, 0.08, 0.0, 0.08]  # close, open, close, open
    ends = [s.task.end.object for s in segments]
    assert ends[0] == "cube_a" and "cube_b" in ends and ends[-1] == BOX


def test_nominal_trial_succeeds(learned):
    segments, _, objects, _ = learned
    res = run_trial(segments, objects, "emp", t_max=30.0)
    assert res.success, res.reason
    assert res.segments_done == len(segments)
    assert [g[:2] for g in res.grasps] == [
        ("attach", "cube_a"), ("release", "cube_a"), ("attach", "cube_b"), ("release", "cube_b")
    ]

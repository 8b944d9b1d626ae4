"""ROS-free tests of the PyBullet FR3 stand-in (sim.robot, sim.scene, sim.render_worker)."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("pybullet")

from emp_core.exceptions import InvalidInputError  # noqa: E402
from emp_core.robot.fr3 import Q_HOME, TAU_MAX  # noqa: E402
from sim.render_worker import RenderWorker  # noqa: E402
from sim.robot import BrakeCounters, FrankaSim, TorqueCheck  # noqa: E402
from sim.scene import (  # noqa: E402
    SceneError,
    load_scene,
    resolve_scene_path,
    scene_from_dict,
)

TABLE = {"size": [1.0, 1.4, 0.04], "position": [0.35, 0.0, -0.02]}


def _hold_still(sim: FrankaSim, n: int) -> None:
    """n steps under exact gravity compensation (PyBullet inverse dynamics, zero vel/acc)."""
    for _ in range(n):
        sim.command_torque(sim.gravity_torque())
        sim.step()


def _position_jacobian_fd(sim: FrankaSim, h: float = 1e-6) -> np.ndarray:
    """(3, 7) TCP position Jacobian by central finite differences of the simulator's own FK."""
    q0, _, _ = sim.read_state()
    J = np.zeros((3, 7))
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        sim.reset_arm(q0 + dq)
        p_plus = sim.ee_pose()[:3]
        sim.reset_arm(q0 - dq)
        p_minus = sim.ee_pose()[:3]
        J[:, i] = (p_plus - p_minus) / (2 * h)
    sim.reset_arm(q0)
    return J


@pytest.fixture
def sim():
    s = FrankaSim()
    yield s
    s.close()


def test_gravity_compensation_holds_the_arm_still(sim):
    p0 = sim.ee_pose()
    q0, _, _ = sim.read_state()
    _hold_still(sim, 2000)  # 2 s of simulated time at 1 kHz
    q, dq, _ = sim.read_state()
    assert sim.time == pytest.approx(2.0, abs=1e-12)
    assert np.linalg.norm(sim.ee_pose()[:3] - p0[:3]) < 1e-3
    assert np.max(np.abs(q - q0)) < 1e-4
    assert np.max(np.abs(dq)) < 1e-3
    assert sim.gripper_width == pytest.approx(0.08, abs=1e-4)


def test_zero_torque_lets_the_arm_fall(sim):
    # Control for the test above: without compensation the same 0.2 s moves the TCP a lot.
    p0 = sim.ee_pose()
    sim.step(200)
    assert np.linalg.norm(sim.ee_pose()[:3] - p0[:3]) > 5e-3


def test_torque_is_clamped_counted_and_reported_as_effort(sim):
    tau = 2.0 * TAU_MAX * np.array([1, -1, 1, -1, 1, -1, 1])
    tau_before = tau.copy()
    assert sim.command_torque(tau) == TorqueCheck.CLAMPED
    np.testing.assert_array_equal(tau, tau_before)  # caller's array untouched
    _, _, effort = sim.read_state()
    np.testing.assert_allclose(effort, TAU_MAX * np.array([1, -1, 1, -1, 1, -1, 1]), rtol=0, atol=0)
    assert sim.counters.clamped == 1
    ok = 0.5 * TAU_MAX
    assert sim.command_torque(ok) == TorqueCheck.OK
    assert sim.counters.clamped == 1
    np.testing.assert_allclose(sim.read_state()[2], ok, rtol=0, atol=0)


def test_non_finite_and_wrong_length_torques_are_rejected_and_brake_the_arm(sim):
    valid = np.linspace(-1.0, 1.0, 7)
    assert sim.command_torque(valid) == TorqueCheck.OK
    assert not sim.braking
    bad = valid.copy()
    bad[3] = np.nan
    assert sim.command_torque(bad) == TorqueCheck.REJECTED_NONFINITE
    assert sim.braking and sim.brake_reason == "rejected"
    assert sim.command_torque(np.r_[valid[:6], np.inf]) == TorqueCheck.REJECTED_NONFINITE
    assert sim.command_torque(np.zeros(6)) == TorqueCheck.REJECTED_LENGTH
    assert sim.command_torque(np.zeros(8)) == TorqueCheck.REJECTED_LENGTH
    # at rest the brake torque is the gravity torque (no earlier command left in force)
    np.testing.assert_allclose(sim.applied_torque, sim.gravity_torque(), rtol=0, atol=1e-12)
    c = sim.counters
    assert (c.commands, c.rejected_nonfinite, c.rejected_length, c.clamped) == (5, 2, 2, 0)
    assert sim.brake_counters.engaged == 1  # one engagement while it stays braked
    assert sim.command_torque(valid) == TorqueCheck.OK  # a valid command releases it
    assert not sim.braking
    np.testing.assert_array_equal(sim.applied_torque, valid)


def test_brake_after_a_saturated_command_stops_and_holds_the_arm(sim):
    p0 = sim.ee_pose()
    sim.command_torque(sim.gravity_torque() + np.r_[TAU_MAX[0], np.zeros(6)])
    sim.step(50)  # 50 ms of saturated joint-1 torque: the arm swings
    v_swing = abs(sim.read_state()[1][0])
    assert v_swing > 1.0
    assert sim.command_torque(np.full(7, np.nan)) == TorqueCheck.REJECTED_NONFINITE
    sim.step(1)
    tau = sim.applied_torque
    assert tau[0] < 0.0  # not the saturated command: the damping works against the swing
    # the brake torque is recomputed every step: gravity at q minus damping * dq
    sim.step(599)
    q, dq, tau = sim.read_state()
    assert np.max(np.abs(dq)) < 0.02, dq  # from 16 rad/s (joint 1) to rest in 0.6 s
    expected = np.clip(sim.gravity_torque() - sim.brake_damping * dq, -TAU_MAX, TAU_MAX)
    sim.step(1)  # the torque of each step is computed from the state it starts from
    np.testing.assert_allclose(sim.applied_torque, expected, rtol=0, atol=1e-9)
    p1 = sim.ee_pose()
    sim.step(500)  # and it holds where it stopped (gravity compensated)
    assert np.linalg.norm(sim.ee_pose()[:3] - p1[:3]) < 2e-3
    assert np.linalg.norm(p1[:3] - p0[:3]) > 0.01  # it had moved: the test did something
    assert sim.brake_counters.steps == 1101


def test_command_timeout_brakes_after_command_timeout_s_of_sim_time():
    with FrankaSim(command_timeout_s=0.05) as s:
        assert s.command_timeout_s == 0.05
        cmd = s.gravity_torque() + np.r_[np.zeros(6), 0.2]
        s.command_torque(cmd)
        s.step(50)  # steps 0..49 start < 50 ms after the command
        assert not s.braking
        np.testing.assert_array_equal(s.applied_torque, cmd)
        s.step(1)  # step 50 starts 50 ms after it: brakes
        assert s.braking and s.brake_reason == "timeout"
        assert s.brake_counters == BrakeCounters(engaged=1, timeouts=1, steps=1)
        s.step(300)
        assert np.max(np.abs(s.read_state()[1])) < 0.01
        assert s.brake_counters.timeouts == 1  # one timeout per silence
        s.command_torque(s.gravity_torque())
        assert not s.braking and s.steps_since_command == 0
        s.step(50)
        assert not s.braking
        s.step(1)
        assert s.brake_counters.timeouts == 2
    with FrankaSim() as s:  # default: no timeout, the last command stays
        s.command_torque(s.gravity_torque())
        s.step(2000)
        assert not s.braking and s.brake_counters == BrakeCounters(0, 0, 0)


def test_joint_armature_adds_the_motor_inertia_to_the_joint_space_mass_matrix():
    import pybullet as pb

    A = np.array([0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.02])
    with FrankaSim(joint_armature=A) as s:
        np.testing.assert_array_equal(s.joint_armature, A)
        q = s.dof_positions().tolist()
        M = np.array(pb.calculateMassMatrix(s.robot, q, physicsClientId=s.client))[:7, :7]
        tau = s.gravity_torque() + np.array([1.0, -1.0, 0.5, 0.5, 0.2, -0.2, 0.1])
        s.command_torque(tau)
        s.step(1)
        qdd = s.read_state()[1] / s.dt  # from rest
        expected = np.linalg.solve(M + np.diag(A), tau - s.gravity_torque())
        np.testing.assert_allclose(qdd, expected, rtol=0, atol=2e-3 * np.abs(expected).max())
        np.testing.assert_array_equal(s.applied_torque, tau)  # effort = the motor command
        without = np.linalg.solve(M, tau - s.gravity_torque())
        assert abs(qdd[6]) < 0.5 * abs(without[6])  # the wrist is much heavier with its motor


def test_brake_parameters_are_checked():
    with pytest.raises(InvalidInputError, match="brake_damping"):
        FrankaSim(brake_damping=[1.0] * 6)
    with pytest.raises(InvalidInputError, match="brake_damping"):
        FrankaSim(brake_damping=-1.0)
    with pytest.raises(InvalidInputError, match="command_timeout_s"):
        FrankaSim(command_timeout_s=0.0)
    with pytest.raises(InvalidInputError, match="command_timeout_s"):
        FrankaSim(command_timeout_s=float("nan"))
    with pytest.raises(InvalidInputError, match="joint_armature"):
        FrankaSim(joint_armature=[0.1] * 8)
    with pytest.raises(InvalidInputError, match="joint_armature"):
        FrankaSim(joint_armature=-0.1)
    with FrankaSim(brake_damping=2.0) as s:
        np.testing.assert_array_equal(s.brake_damping, np.full(7, 2.0))
        with pytest.raises(ValueError):
            s.brake_damping[0] = 1.0  # read-only


def test_torque_command_lasts_for_every_step_until_replaced(sim):
    # A constant torque on joint 7 must keep accelerating it on every step (PyBullet clears
    # torques after each step; the wrapper re-sends them).
    g = sim.gravity_torque()
    sim.command_torque(g + np.r_[np.zeros(6), 0.5])
    sim.step(1)
    v1 = sim.read_state()[1][6]
    sim.step(9)
    v10 = sim.read_state()[1][6]
    assert v1 > 0
    assert v10 == pytest.approx(10 * v1, rel=0.05)


def test_same_commands_give_bitwise_identical_trajectories():
    rng = np.random.default_rng(3)
    cmds = rng.uniform(-5, 5, size=(300, 7))
    runs = []
    for _ in range(2):
        with FrankaSim(load_scene(resolve_scene_path("book_placing"))) as s:
            for c in cmds:
                s.command_torque(s.gravity_torque() + c)
                s.step()
            runs.append(np.concatenate([*s.read_state(), s.object_poses().ravel()]))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_joint_position_limits_of_the_urdf_are_enforced(sim):
    tau = sim.gravity_torque()
    tau[0] = TAU_MAX[0]
    for _ in range(1500):
        g = sim.gravity_torque()
        g[0] = TAU_MAX[0]
        sim.command_torque(g)
        sim.step()
    q, _, _ = sim.read_state()
    assert q[0] > sim.q_upper[0] - 0.05  # it got there...
    assert q[0] < sim.q_upper[0] + 1e-3  # ...and no further


def test_ee_wrench_acceleration_matches_the_rigid_body_model(sim):
    import pybullet as pb

    J = _position_jacobian_fd(sim)
    M9 = np.array(
        pb.calculateMassMatrix(sim.robot, sim.dof_positions().tolist(), physicsClientId=sim.client)
    )
    force = np.array([3.0, -2.0, 20.0])
    # Fingers are position-held (rigid w.r.t. the hand): the arm block of the mass matrix.
    qdd_expected = np.linalg.solve(M9[:7, :7], J.T @ force)
    sim.command_torque(sim.gravity_torque())
    sim.set_ee_wrench(np.r_[force, 0.0, 0.0, 0.0], duration_s=0.001)
    sim.step(1)
    qdd = sim.read_state()[1] / sim.dt
    np.testing.assert_allclose(qdd, qdd_expected, rtol=0, atol=1e-3 * np.max(np.abs(qdd_expected)))
    assert not sim.ee_wrench_active  # one step = 1 ms


def test_ee_wrench_moves_the_ee_for_its_duration_only(sim):
    p0 = sim.ee_pose()[:3]
    sim.set_ee_wrench([0.0, 0.0, 15.0, 0.0, 0.0, 0.0], duration_s=0.1)
    assert sim.ee_wrench_active
    _hold_still(sim, 100)
    assert not sim.ee_wrench_active
    p1 = sim.ee_pose()[:3]
    assert p1[2] - p0[2] > 2e-3  # pushed up by millimetres
    # After the wrench ends the compensated arm coasts (no more acceleration from it).
    _, dq1, _ = sim.read_state()
    _hold_still(sim, 20)
    _, dq2, _ = sim.read_state()
    np.testing.assert_allclose(dq2, dq1, atol=0.02 * np.max(np.abs(dq1)))
    with pytest.raises(InvalidInputError, match="shape"):
        sim.set_ee_wrench([1.0, 2.0, 3.0])
    with pytest.raises(InvalidInputError, match="finite"):
        sim.set_ee_wrench([np.nan, 0, 0, 0, 0, 0])


def test_gripper_follows_the_width_command(sim):
    sim.set_gripper_width(0.02)
    _hold_still(sim, 1000)
    assert sim.gripper_width == pytest.approx(0.02, abs=1e-3)
    pos, _ = sim.finger_state()
    assert pos[0] == pytest.approx(pos[1], abs=1e-4)
    for bad in (-0.01, 0.09, float("nan")):
        with pytest.raises(InvalidInputError, match="gripper width"):
            sim.set_gripper_width(bad)


def test_objects_rest_on_the_table_and_can_be_teleported():
    with FrankaSim(load_scene(resolve_scene_path("book_placing"))) as s:
        assert s.object_names == ("book", "rack")
        book0 = s.object_pose("book")
        _hold_still(s, 500)
        book = s.object_pose("book")
        assert np.linalg.norm(book[:3] - book0[:3]) < 2e-3  # resting, not sinking or flying
        target = np.array([0.3, 0.4, 0.11, 0.0, 0.0, np.sin(0.3), np.cos(0.3)])
        s.set_object_pose("book", target)
        np.testing.assert_allclose(s.object_pose("book"), target, atol=1e-6)
        _hold_still(s, 300)
        np.testing.assert_allclose(s.object_pose("book")[:3], target[:3], atol=3e-3)
        rack = s.object_pose("rack")
        np.testing.assert_allclose(rack[:3], [0.45, -0.25, 0.0], atol=1e-9)  # static
        with pytest.raises(InvalidInputError, match="no object"):
            s.set_object_pose("mug", target)
        with pytest.raises(InvalidInputError, match="shape"):
            s.set_object_pose("book", target[:3])


def test_input_checks_of_the_constructor():
    with pytest.raises(InvalidInputError, match="q_init"):
        FrankaSim(q_init=np.zeros(6))
    with pytest.raises(InvalidInputError, match="outside the URDF limits"):
        FrankaSim(q_init=np.zeros(7))  # joint 4 upper limit is below 0
    with pytest.raises(InvalidInputError, match="step_hz"):
        FrankaSim(step_hz=0.0)
    with pytest.raises(InvalidInputError, match="URDF not found"):
        FrankaSim(urdf_path="/nonexistent/robot.urdf")


def test_initial_configuration_is_q_init():
    q = np.array(Q_HOME) + np.array([0.1, -0.1, 0.05, 0.1, -0.2, 0.1, 0.3])
    with FrankaSim(q_init=q) as s:
        q_read, dq, tau = s.read_state()
        np.testing.assert_allclose(q_read, q, atol=1e-12)
        np.testing.assert_array_equal(dq, 0.0)
        np.testing.assert_array_equal(tau, 0.0)


# ----------------------------------------------------------------------------- scenes
def test_bundled_scenes_load():
    empty = load_scene(resolve_scene_path("empty"))
    assert empty.table is not None and empty.objects == () and empty.camera is None
    book = load_scene(resolve_scene_path("book_placing"))
    assert book.object_names == ("book", "rack")
    assert book.object("book").mass > 0 and book.object("rack").is_static
    assert len(book.object("rack").parts) == 5
    assert book.camera is not None and book.camera.width == 320


def test_bad_yaml_gives_a_clear_error(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("version: 1\nobjects:\n  - name: box\n    size: [0.1, 0.1\n")
    with pytest.raises(SceneError, match=r"broken.yaml: invalid YAML at line \d+"):
        load_scene(p)
    with pytest.raises(SceneError, match="not found"):
        load_scene(tmp_path / "missing.yaml")
    with pytest.raises(SceneError, match="unknown scene 'nope'"):
        resolve_scene_path("nope")


@pytest.mark.parametrize(
    "objects, match",
    [
        ([{"name": "a", "size": [0.1, 0.1, 0.1], "pose": [0, 0, 0, 0, 0, 0, 0]}], "non-zero"),
        ([{"name": "a", "size": [0.1, -0.1, 0.1], "pose": [0, 0, 0, 0, 0, 0, 1]}], "positive"),
        ([{"name": "a", "size": [0.1, 0.1], "pose": [0, 0, 0, 0, 0, 0, 1]}], "3 numbers"),
        ([{"name": "1a", "size": [0.1, 0.1, 0.1], "pose": [0, 0, 0, 0, 0, 0, 1]}], "invalid"),
        (
            [{"name": "a", "size": [0.1, 0.1, 0.1], "pose": [0, 0, 0, 0, 0, 0, 1], "colour": 1}],
            "unknown keys",
        ),
        ([{"name": "a", "size": [0.1, 0.1, 0.1], "pose": [0, 0, 0, 0, 0, 0, 1]}] * 2, "duplicate"),
        (
            [{"name": "a", "size": [0.1, 0.1, 0.1], "pose": [0, 0, 0, 0, 0, 0, 1], "mass": -1}],
            ">= 0",
        ),
        (
            [{"name": "a", "shape": "mesh", "mesh": "no.obj", "pose": [0, 0, 0, 0, 0, 0, 1]}],
            "mesh file not found",
        ),
        ([{"name": "a", "shape": "compound", "pose": [0, 0, 0, 0, 0, 0, 1]}], "parts"),
        ([{"name": "a", "pose": [0, 0, 0, 0, 0, 0, 1]}], "needs 'size'"),
    ],
)
def test_scene_validation(objects, match, tmp_path):
    with pytest.raises(SceneError, match=match):
        scene_from_dict({"version": 1, "table": TABLE, "objects": objects}, tmp_path)


def test_scene_validation_of_camera_and_version(tmp_path):
    with pytest.raises(SceneError, match="unsupported version"):
        scene_from_dict({"version": 2})
    cam = {
        "width": 64,
        "height": 48,
        "fov_y_deg": 60.0,
        "position": [1, 0, 1],
        "look_at": [1, 0, 1],
    }
    with pytest.raises(SceneError, match="look_at must differ"):
        scene_from_dict({"camera": cam})
    cam2 = dict(cam, look_at=[0, 0, 0], pose=[0, 0, 0, 0, 0, 0, 1])
    with pytest.raises(SceneError, match="either pose or position"):
        scene_from_dict({"camera": cam2})
    cam3 = {"width": 64, "height": 48, "fx": 50.0, "position": [1, 0, 1], "look_at": [0, 0, 0]}
    with pytest.raises(SceneError, match="missing intrinsics"):
        scene_from_dict({"camera": cam3})


def test_look_at_camera_has_an_optical_frame_looking_at_the_target():
    from emp_core.geometry.rotations import matrix_from_quaternion

    s = scene_from_dict(
        {
            "camera": {
                "width": 64,
                "height": 48,
                "fov_y_deg": 60.0,
                "position": [1.0, 0.2, 0.8],
                "look_at": [0.4, 0.0, 0.1],
            }
        }
    )
    R = matrix_from_quaternion(s.camera.pose[3:])
    z = np.array([0.4, 0.0, 0.1]) - np.array([1.0, 0.2, 0.8])
    np.testing.assert_allclose(R[:, 2], z / np.linalg.norm(z), atol=1e-9)
    assert R[2, 1] < 0  # image y (down) points down in the world
    np.testing.assert_allclose(s.camera.project([[0.4, 0.0, 0.1]])[0], [31.5, 23.5], atol=1e-9)


# ----------------------------------------------------------------------------- camera
_CAMERA = {
    "width": 160,
    "height": 120,
    "fx": 150.0,
    "fy": 140.0,
    "cx": 70.0,
    "cy": 65.0,
    "position": [1.2, -0.3, 0.7],
    "look_at": [0.5, 0.0, 0.1],
    "rate_hz": 5.0,
}


def _marker_scene(marker_xyz, camera=_CAMERA):
    """A thin red square facing the camera (its silhouette is centred on its projection)."""
    facing = scene_from_dict({"camera": camera}).camera.pose[3:]
    return scene_from_dict(
        {
            "table": TABLE,
            "objects": [
                {
                    "name": "marker",
                    "size": [0.05, 0.05, 0.001],
                    "mass": 0.0,
                    "pose": [*marker_xyz, *facing],
                    "color": [1.0, 0.0, 0.0, 1.0],
                }
            ],
            "camera": camera,
        }
    )


def _red_centroid(rgb):
    mask = (rgb[:, :, 0] > 150) & (rgb[:, :, 1] < 60) & (rgb[:, :, 2] < 60)
    vs, us = np.nonzero(mask)
    return mask.sum(), np.array([us.mean(), vs.mean()])


@pytest.mark.parametrize("marker", [[0.55, 0.12, 0.2], [0.3, -0.2, 0.05], [0.7, 0.25, 0.3]])
def test_camera_image_matches_the_pinhole_model(marker):
    scene = _marker_scene(marker)
    with FrankaSim(scene) as s:
        t0 = time.perf_counter()
        rgb = s.render_camera()
        render_ms = 1e3 * (time.perf_counter() - t0)
    assert rgb.shape == (120, 160, 3) and rgb.dtype == np.uint8
    n, centroid = _red_centroid(rgb)
    assert n > 30
    expected = scene.camera.project([marker])[0]  # off-centre principal point, fx != fy
    # Sub-pixel agreement (silhouette quantisation only): AprilTag work relies on it.
    np.testing.assert_allclose(centroid, expected, atol=0.5)
    assert render_ms < 2000.0  # sanity; typical 10-80 ms


def test_render_worker_gives_the_inline_image_of_the_snapshot():
    scene = _marker_scene([0.5, 0.0, 0.15])
    with FrankaSim(scene) as s:
        s.step(50)  # the arm falls a bit: the snapshot is not the initial state
        dofs, poses = s.dof_positions(), s.object_poses()
        inline = s.render_camera()
    worker = RenderWorker(scene, s.urdf_path)
    try:
        assert worker.request(123, dofs, poses)
        assert not worker.request(124, dofs, poses)  # one in flight at a time
        res = None
        deadline = time.monotonic() + 30.0
        while res is None and time.monotonic() < deadline:
            res = worker.poll(0.1)
        assert res is not None
        assert res.stamp_ns == 123
        img = np.frombuffer(res.rgb, dtype=np.uint8).reshape(inline.shape)
        np.testing.assert_array_equal(img, inline)
        assert res.render_s > 0
    finally:
        worker.close()
    assert not worker.alive


def test_mesh_object_with_texture_loads_falls_and_renders(tmp_path):
    import shutil

    import pybullet_data

    data = tmp_path / "meshes"
    data.mkdir()
    shutil.copy(f"{pybullet_data.getDataPath()}/cube.obj", data / "cube.obj")
    shutil.copy(f"{pybullet_data.getDataPath()}/checker_blue.png", data / "checker.png")
    scene_file = tmp_path / "mesh_scene.yaml"
    scene_file.write_text(
        "version: 1\n"
        "table: {size: [1.0, 1.4, 0.04], position: [0.35, 0.0, -0.02]}\n"
        "objects:\n"
        "  - {name: cube, shape: mesh, mesh: meshes/cube.obj, texture: meshes/checker.png,\n"
        "     mesh_scale: [0.05, 0.05, 0.05], mass: 0.2, pose: [0.5, 0.2, 0.2, 0, 0, 0, 1]}\n"
        "camera: {width: 96, height: 72, fov_y_deg: 50.0, position: [0.9, 0.2, 0.4],\n"
        "         look_at: [0.5, 0.2, 0.05]}\n"
    )
    scene = load_scene(scene_file)
    assert scene.object("cube").mesh_path == data / "cube.obj"
    with FrankaSim(scene) as s:
        _hold_still(s, 1000)
        z = s.object_pose("cube")[2]
        assert z == pytest.approx(0.025, abs=3e-3)  # a 0.05 m cube (obj spans +-0.5) on z = 0
        rgb = s.render_camera()
    assert rgb.shape == (72, 96, 3)
    assert rgb.std() > 5.0

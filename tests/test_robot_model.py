"""RobotModel (pinocchio): FK on recorded FR3 data, PyBullet agreement, derivatives, checks."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import (
    quaternion_distance,
    quaternion_from_matrix,
    rotvec_from_quaternion,
)
from emp_core.robot.fr3 import Q_HOME, default_urdf_path
from emp_core.robot.model import DynamicsTerms, RobotModel

FINGER = 0.03  # deliberately not the default, so a mismatch would show


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel(finger_position=FINGER)


@pytest.fixture(scope="module")
def bullet():
    pb = pytest.importorskip("pybullet")
    c = pb.connect(pb.DIRECT)
    rid = pb.loadURDF(
        str(default_urdf_path()),
        useFixedBase=True,
        flags=pb.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=c,
    )
    pb.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
    dof = [
        j
        for j in range(pb.getNumJoints(rid, physicsClientId=c))
        if pb.getJointInfo(rid, j, physicsClientId=c)[2] != pb.JOINT_FIXED
    ]
    links = {
        pb.getJointInfo(rid, j, physicsClientId=c)[12].decode(): j
        for j in range(pb.getNumJoints(rid, physicsClientId=c))
    }
    yield pb, c, rid, dof, links["panda_hand_tcp"]
    pb.disconnect(physicsClientId=c)


def _random_states(model: RobotModel, n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        q = rng.uniform(model.q_lower + 0.05, model.q_upper - 0.05)
        yield q, rng.normal(scale=1.0, size=7), rng.normal(scale=2.0, size=7)


def test_fk_reproduces_recorded_fr3_poses(model, datasets_dir):
    """FK of the recorded joints at panda_hand_tcp matches the robot's own O_T_EE (all demos)."""
    path = datasets_dir / "se3_demos" / "book_placing.h5"
    with h5py.File(path, "r") as f:
        demos = sorted(k for k in f if k.startswith("demo_"))
        assert len(demos) >= 1
        for name in demos:
            q = f[name]["q"][:]
            ee2base = f[name]["O_T_EE"][:].reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
            fk = np.array([model.tcp2base(qi) for qi in q])
            pos_err = np.linalg.norm(fk[:, :3, 3] - ee2base[:, :3, 3], axis=1)
            ang_err = quaternion_distance(
                quaternion_from_matrix(fk[:, :3, :3]), quaternion_from_matrix(ee2base[:, :3, :3])
            )
            assert pos_err.max() < 1e-3, (
                f"{name}: max FK position error {pos_err.max() * 1e3:.3f} mm"
            )
            assert np.degrees(ang_err.max()) < 0.5, (
                f"{name}: max FK angle error {np.degrees(ang_err.max()):.3f} deg"
            )


def test_gravity_consistent_with_recorded_torques(model, datasets_dir):
    """g(q) of the stand-in URDF vs the robot's tau_J - tau_ext (slow kinesthetic demos).

    The Panda URDF's inertias are estimates, not Franka's model, so the bound is loose: the
    shoulder and elbow (joints 2 and 4, ~20-30 N m) agree to within 10 %.
    """
    path = datasets_dir / "se3_demos" / "book_placing.h5"
    with h5py.File(path, "r") as f:
        g = f["demo_001"]
        q, tau_j, tau_ext = g["q"][:], g["tau_J"][:], g["tau_ext"][:]
    grav = np.array([model.gravity(qi) for qi in q])
    measured = tau_j - tau_ext
    mean_abs = np.abs(grav - measured).mean(axis=0)
    assert np.all(mean_abs < 3.0), f"mean |g - (tau_J - tau_ext)| per joint: {mean_abs.round(2)}"
    for j in (1, 3):
        rel = mean_abs[j] / np.abs(measured[:, j]).mean()
        assert rel < 0.10, f"joint {j + 1}: relative gravity error {rel:.3f}"


def test_inverse_dynamics_and_fk_match_pybullet(model, bullet):
    pb, c, rid, dof, tcp_link = bullet
    for q, dq, ddq in _random_states(model, 10, seed=0):
        fingers = [FINGER, FINGER]
        tau_pb = pb.calculateInverseDynamics(
            rid,
            q.tolist() + fingers,
            dq.tolist() + [0.0, 0.0],
            ddq.tolist() + [0.0, 0.0],
            physicsClientId=c,
        )
        np.testing.assert_allclose(
            model.inverse_dynamics(q, dq, ddq), tau_pb[:7], atol=1e-8, rtol=0
        )
        for j, v in zip(dof, q.tolist() + fingers, strict=True):
            pb.resetJointState(rid, j, v, 0.0, physicsClientId=c)
        ls = pb.getLinkState(rid, tcp_link, computeForwardKinematics=True, physicsClientId=c)
        pose = model.tcp_pose(q)
        np.testing.assert_allclose(pose[:3], ls[4], atol=1e-6)
        q_pb = np.array(ls[5])  # float32 inside PyBullet: compare components, not arccos
        np.testing.assert_allclose(pose[3:] * np.sign(pose[3:] @ q_pb), q_pb, atol=1e-6)


def test_jacobian_matches_finite_differences(model):
    h = 1e-6
    for q, _, _ in _random_states(model, 5, seed=1):
        J = model.jacobian(q)
        T0 = model.tcp2base(q)
        num = np.empty((6, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            Tp, Tm = model.tcp2base(q + dq), model.tcp2base(q - dq)
            num[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            # angular velocity in the base frame: rotvec(R(q+h) R(q-h)^T) / 2h
            num[3:, i] = rotvec_from_quaternion(
                quaternion_from_matrix(Tp[:3, :3] @ Tm[:3, :3].T)
            ) / (2 * h)
        np.testing.assert_allclose(J, num, atol=1e-6)
        assert T0.shape == (4, 4)


def test_dynamics_terms_are_consistent(model):
    for q, dq, ddq in _random_states(model, 5, seed=2):
        M = model.mass_matrix(q)
        np.testing.assert_allclose(M, M.T, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > 0.0
        g = model.gravity(q)
        nle = model.nonlinear_effects(q, dq)
        np.testing.assert_allclose(model.nonlinear_effects(q, np.zeros(7)), g, atol=1e-10)
        np.testing.assert_allclose(model.inverse_dynamics(q, dq, ddq), M @ ddq + nle, atol=1e-9)
        np.testing.assert_allclose(model.coriolis_torque(q, dq), nle - g, atol=1e-10)
        t = model.terms(q, dq)
        assert isinstance(t, DynamicsTerms)
        np.testing.assert_allclose(t.mass, M, atol=1e-12)
        np.testing.assert_allclose(t.mass_inverse, np.linalg.inv(M), rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(t.mass_inverse @ M, np.eye(7), atol=1e-9)
        np.testing.assert_allclose(t.nonlinear, nle, atol=1e-12)
        np.testing.assert_allclose(t.gravity, g, atol=1e-12)
        np.testing.assert_allclose(t.jacobian, model.jacobian(q), atol=1e-12)
        pose = model.tcp_pose(q)
        np.testing.assert_allclose(t.tcp_position, pose[:3], atol=1e-12)
        assert t.tcp_quaternion[3] >= 0.0
        np.testing.assert_allclose(t.tcp_quaternion, pose[3:], atol=1e-9)  # both have w >= 0
        np.testing.assert_allclose(model.tcp_twist(q, dq), t.jacobian @ dq, atol=1e-12)


def test_terms_are_copies_not_views(model):
    a = model.terms(Q_HOME, np.zeros(7))
    before = a.jacobian.copy(), a.gravity.copy(), a.tcp_position.copy()
    model.terms(Q_HOME + 0.3, np.ones(7))
    np.testing.assert_array_equal(a.jacobian, before[0])
    np.testing.assert_array_equal(a.gravity, before[1])
    np.testing.assert_array_equal(a.tcp_position, before[2])


def test_home_pose_is_in_front_pointing_down(model):
    T = model.tcp2base(Q_HOME)
    assert 0.25 < T[0, 3] < 0.4 and abs(T[1, 3]) < 1e-6 and 0.4 < T[2, 3] < 0.6
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-6)  # TCP z points down


def test_caller_arrays_not_mutated(model):
    q = Q_HOME.copy()
    q.setflags(write=True)
    dq = np.full(7, 0.1)
    q0, dq0 = q.copy(), dq.copy()
    model.terms(q, dq)
    model.inverse_dynamics(q, dq, dq)
    np.testing.assert_array_equal(q, q0)
    np.testing.assert_array_equal(dq, dq0)


def test_input_checks(model, tmp_path):
    with pytest.raises(InvalidInputError, match=r"shape \(7,\)"):
        model.gravity(np.zeros(6))
    with pytest.raises(InvalidInputError, match="finite q"):
        model.tcp2base(np.full(7, np.nan))
    with pytest.raises(InvalidInputError, match="finite dq"):
        model.nonlinear_effects(Q_HOME, [0, 0, 0, np.inf, 0, 0, 0])
    with pytest.raises(InvalidInputError, match="finger_position"):
        RobotModel(finger_position=0.05)
    with pytest.raises(InvalidInputError, match="URDF not found"):
        RobotModel(tmp_path / "missing.urdf")
    with pytest.raises(InvalidInputError, match="no frame"):
        RobotModel(tcp_frame="not_a_frame")


def test_hot_path_quaternion_matches_the_checked_conversion(model):
    """terms_unchecked's Shepperd branch choice is right for every rotation (random + edges)."""
    rng = np.random.default_rng(5)
    qs = list(rng.uniform(model.q_lower, model.q_upper, size=(200, 7)))
    for q in qs:
        t = model.terms_unchecked(np.asarray(q, dtype=float), np.zeros(7))
        ref = quaternion_from_matrix(model.tcp2base(q)[:3, :3])
        np.testing.assert_allclose(t.tcp_quaternion, ref, atol=1e-12)
        assert t.tcp_quaternion[3] >= 0.0
    from emp_core.robot.model import _quaternion_from_rotation  # noqa: PLC0415

    for R in (
        np.eye(3),
        np.diag([1.0, -1.0, -1.0]),
        np.diag([-1.0, 1.0, -1.0]),
        np.diag([-1.0, -1.0, 1.0]),
    ):
        np.testing.assert_allclose(
            np.abs(_quaternion_from_rotation(R.tolist())),
            np.abs(quaternion_from_matrix(R)),
            atol=1e-12,
        )


def test_terms_without_mass_are_the_same_terms():
    """mass=False (the controller's tick) skips M only: the other terms bit for bit as with it,
    in either call order on the same pinocchio data."""
    a, b = RobotModel(), RobotModel()
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = rng.uniform(-2.0, 2.0, 7)
        dq = rng.normal(size=7)
        t_full = a.terms_unchecked(q, dq)
        t_lean = b.terms_unchecked(q, dq, mass=False)
        assert t_lean.mass is None and t_full.mass is not None
        for name in ("tcp_position", "tcp_quaternion", "jacobian", "nonlinear", "gravity",
                     "mass_inverse"):
            np.testing.assert_array_equal(getattr(t_lean, name), getattr(t_full, name))
        np.testing.assert_allclose(t_full.mass @ t_lean.mass_inverse, np.eye(7), atol=1e-9)

"""emp_core.control.impedance: passive DS damping, projectors, limits, the composed controller."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from emp_core.control.impedance import (
    ImpedanceCommand,
    ImpedanceGains,
    PassiveDsImpedance,
    _nullspace_torque,  # noqa: PLC2701 - hot-path twin of the public one
    damping_basis,
    ds_damping_matrix,
    joint_limit_torque,
    limit_torque_rate,
    nullspace_projector,
    pose_error_wrench,
    saturate_torque,
)
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import quaternion_from_rotvec


@pytest.fixture(autouse=True, params=["compiled", "numpy"])
def law(request, monkeypatch):
    """Every test of the controller runs on both implementations of a tick's law: the
    compiled kernel (the default when numba is there) and the numpy code (its reference and
    fallback), so the behaviour pinned here -- limits, hold, guards -- holds for both (and a
    mutant of either is caught here, tools/mutants.yaml)."""
    from emp_core.control import impedance_kernel

    if request.param == "numpy":
        monkeypatch.setattr(impedance_kernel, "AVAILABLE", False)
    elif not impedance_kernel.AVAILABLE:
        pytest.skip("numba not available: the compiled law is not used")
    return request.param


LAM = np.array([120.0, 60.0, 30.0])
Q_HOME = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])
Q_LO = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])
Q_HI = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])


def _gains(**kw) -> ImpedanceGains:
    base = dict(
        linear_damping=LAM,
        angular_damping=5.0,
        posture=Q_HOME,
        q_lower=Q_LO,
        q_upper=Q_HI,
        torque_limits=TAU_MAX,
    )
    base.update(kw)
    return ImpedanceGains(**base)


def _random_spd(rng, n: int) -> np.ndarray:
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def test_core_module_imports_without_ros_or_pinocchio():
    code = (
        "import sys; import emp_core.control.impedance; "
        "bad = [m for m in ('rclpy', 'pinocchio', 'pybullet') if m in sys.modules]; "
        "sys.exit(1 if bad else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


# ---------------------------------------------------------------- damping
def test_damping_first_eigenvector_along_desired_velocity():
    rng = np.random.default_rng(0)
    for _ in range(50):
        f = rng.normal(size=3) * rng.uniform(0.05, 1.0)
        D, basis = ds_damping_matrix(f, LAM)
        np.testing.assert_allclose(D, D.T, atol=1e-12)
        np.testing.assert_allclose(basis.T @ basis, np.eye(3), atol=1e-12)
        assert np.linalg.det(basis) == pytest.approx(1.0, abs=1e-12)
        e1 = f / np.linalg.norm(f)
        np.testing.assert_allclose(basis[:, 0], e1, atol=1e-12)
        np.testing.assert_allclose(D @ e1, LAM[0] * e1, atol=1e-9)
        np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(D)), np.sort(LAM), atol=1e-9)
        for k in (1, 2):
            np.testing.assert_allclose(D @ basis[:, k], LAM[k] * basis[:, k], atol=1e-9)


def test_damping_at_zero_velocity_is_finite_and_falls_back():
    D0, b0 = ds_damping_matrix(np.zeros(3), LAM)
    np.testing.assert_allclose(D0, LAM[0] * np.eye(3))  # isotropic without history
    np.testing.assert_allclose(b0, np.eye(3))
    _, prev = ds_damping_matrix([0.0, 0.3, 0.0], LAM)
    D_prev = (prev * LAM) @ prev.T
    for f in ([0.0, 0.0, 0.0], [1e-300, 0.0, 0.0], [0.0, 0.0, -1e-5]):
        D, kept = ds_damping_matrix(f, LAM, prev)
        assert np.all(np.isfinite(D))
        np.testing.assert_allclose(kept, prev)  # a trickle of f does not rotate the basis
        np.testing.assert_allclose(D, D_prev, atol=LAM[0] * 2e-3)


def test_damping_is_continuous_in_f_including_the_threshold():
    rng = np.random.default_rng(1)
    _, prev = ds_damping_matrix(rng.normal(size=3), LAM)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    speeds = np.linspace(0.0, 0.03, 3001)  # threshold 0.01 inside
    Ds = [ds_damping_matrix(s * direction, LAM, prev, speed_threshold=0.01)[0] for s in speeds]
    jumps = [np.abs(a - b).max() for a, b in zip(Ds[:-1], Ds[1:], strict=True)]
    assert max(jumps) < 0.5, (
        f"largest change of D between neighbouring speeds: {max(jumps):.3f} N s/m"
    )


def test_basis_turns_continuously_with_f():
    f = np.array([0.2, 0.0, 0.0])
    _, basis = ds_damping_matrix(f, LAM)
    for k in range(1, 400):  # rotate f by 2 pi about z in small steps
        a = 2 * np.pi * k / 400
        f = 0.2 * np.array([np.cos(a), np.sin(a), 0.0])
        _, new = ds_damping_matrix(f, LAM, basis)
        assert np.abs(new - basis).max() < 0.05
        basis = new


def test_damping_basis_weight_and_checks():
    b, w = damping_basis([0.0, 0.005, 0.0], speed_threshold=0.01)
    assert w == pytest.approx(0.5)
    np.testing.assert_allclose(b[:, 0], [0.0, 1.0, 0.0])
    with pytest.raises(InvalidInputError, match=r"desired_velocity with shape \(3,\)"):
        damping_basis(np.zeros(2))
    with pytest.raises(InvalidInputError, match="finite desired_velocity"):
        ds_damping_matrix([np.nan, 0.0, 0.0], LAM)
    with pytest.raises(InvalidInputError, match="positive damping eigenvalues"):
        ds_damping_matrix([1.0, 0.0, 0.0], [1.0, 0.0, 1.0])
    with pytest.raises(InvalidInputError, match="orthonormal previous_basis"):
        ds_damping_matrix([1.0, 0.0, 0.0], LAM, 2 * np.eye(3))
    with pytest.raises(InvalidInputError, match="speed_threshold > 0"):
        ds_damping_matrix([1.0, 0.0, 0.0], LAM, speed_threshold=0.0)


# ---------------------------------------------------------------- projector
def test_dynamically_consistent_projector_causes_no_task_acceleration():
    rng = np.random.default_rng(2)
    for _ in range(20):
        J = rng.normal(size=(6, 7))
        M = _random_spd(rng, 7)
        N = nullspace_projector(J, M, regularization=0.0)
        np.testing.assert_allclose(J @ np.linalg.solve(M, N), 0.0, atol=1e-9)
        np.testing.assert_allclose(N @ N, N, atol=1e-9)
        np.testing.assert_allclose(N @ J.T, 0.0, atol=1e-9)  # task wrenches pass through N as 0
        tau0 = rng.normal(size=7)
        np.testing.assert_allclose(
            _nullspace_torque(tau0, J, np.linalg.inv(M), 0.0), N @ tau0, atol=1e-9
        )


def test_pseudoinverse_projector():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(6, 7))
    N = nullspace_projector(J, regularization=0.0)
    np.testing.assert_allclose(N @ J.T, 0.0, atol=1e-10)
    np.testing.assert_allclose(N, N.T, atol=1e-10)
    np.testing.assert_allclose(N @ N, N, atol=1e-10)
    tau0 = rng.normal(size=7)
    np.testing.assert_allclose(_nullspace_torque(tau0, J, None, 0.0), N @ tau0, atol=1e-10)
    with pytest.raises(InvalidInputError, match="jacobian"):
        nullspace_projector(np.zeros((8, 7)))
    with pytest.raises(InvalidInputError, match="mass"):
        nullspace_projector(J, np.eye(6))


# ---------------------------------------------------------------- limits
def test_saturate_and_rate_limit():
    tau = np.array([100.0, -100.0, 1.0, 0.0, 13.0, -1.0, 0.5])
    orig = tau.copy()
    out, n = saturate_torque(tau, TAU_MAX)
    np.testing.assert_array_equal(out, [87.0, -87.0, 1.0, 0.0, 12.0, -1.0, 0.5])
    assert n == 3
    np.testing.assert_array_equal(tau, orig)
    lim, k = limit_torque_rate(tau, np.zeros(7), max_rate=1000.0, dt=0.001)
    np.testing.assert_array_equal(lim, [1.0, -1.0, 1.0, 0.0, 1.0, -1.0, 0.5])
    assert k == 3  # +-1.0 sit exactly on the bound: not clipped
    with pytest.raises(InvalidInputError, match="non-negative torque limits"):
        saturate_torque(tau, -TAU_MAX)
    with pytest.raises(InvalidInputError, match="max_rate > 0"):
        limit_torque_rate(tau, np.zeros(7), max_rate=0.0, dt=0.001)
    with pytest.raises(InvalidInputError, match=r"tau_previous with shape \(7,\)"):
        limit_torque_rate(tau, np.zeros(6), max_rate=1.0, dt=0.001)


def test_joint_limit_torque_pushes_away_only_near_limits():
    q = Q_HOME.copy()
    np.testing.assert_array_equal(
        joint_limit_torque(q, Q_LO, Q_HI, margin=0.1, stiffness=20.0), 0.0
    )
    q[0] = Q_LO[0] + 0.04  # 0.06 rad inside the lower band
    q[3] = Q_HI[3] - 0.02  # 0.08 rad inside the upper band
    tau = joint_limit_torque(q, Q_LO, Q_HI, margin=0.1, stiffness=20.0)
    assert tau[0] == pytest.approx(20.0 * 0.06)
    assert tau[3] == pytest.approx(-20.0 * 0.08)
    assert np.count_nonzero(tau) == 2
    with pytest.raises(InvalidInputError, match="q_upper > q_lower"):
        joint_limit_torque(q, Q_HI, Q_LO, margin=0.1, stiffness=1.0)


def test_pose_error_wrench():
    q_ref = quaternion_from_rotvec([0.0, 0.0, 0.2])
    w = pose_error_wrench(
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.01, 0.0, 0.0],
        q_ref,
        linear_stiffness=300.0,
        angular_stiffness=10.0,
    )
    np.testing.assert_allclose(w, [3.0, 0.0, 0.0, 0.0, 0.0, 2.0], atol=1e-12)
    w_neg = pose_error_wrench(
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, -1.0],
        [0.01, 0.0, 0.0],
        -q_ref,
        linear_stiffness=300.0,
        angular_stiffness=10.0,
    )
    np.testing.assert_allclose(w_neg, w, atol=1e-12)  # quaternion sign does not matter
    clipped = pose_error_wrench(
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [1.0, 0.0, 0.0],
        q_ref,
        linear_stiffness=300.0,
        angular_stiffness=10.0,
        max_error=0.05,
        max_angle=0.1,
    )
    np.testing.assert_allclose(clipped, [15.0, 0.0, 0.0, 0.0, 0.0, 1.0], atol=1e-12)
    with pytest.raises(InvalidInputError, match="unit quaternions"):
        pose_error_wrench(
            np.zeros(3),
            [0, 0, 0, 2.0],
            np.zeros(3),
            q_ref,
            linear_stiffness=1.0,
            angular_stiffness=1.0,
        )


# ---------------------------------------------------------------- gains
def test_gains_validation_and_read_only():
    g = _gains()
    assert not g.posture.flags.writeable and not g.linear_damping.flags.writeable
    with pytest.raises(InvalidInputError, match="positive linear_damping"):
        _gains(linear_damping=[1.0, -1.0, 1.0])
    with pytest.raises(InvalidInputError, match="projector"):
        _gains(projector="magic")
    with pytest.raises(InvalidInputError, match="torque_rate_limit > 0"):
        _gains(torque_rate_limit=0.0)
    with pytest.raises(InvalidInputError, match="nullspace_stiffness >= 0"):
        _gains(nullspace_stiffness=-1.0)
    with pytest.raises(InvalidInputError, match="q_upper > q_lower"):
        _gains(q_lower=Q_HI, q_upper=Q_LO)
    with pytest.raises(InvalidInputError, match="joint_limit_margin < half"):
        _gains(joint_limit_margin=1.5)
    with pytest.raises(InvalidInputError, match=r"posture with shape \(7,\)"):
        _gains(posture=np.zeros(6))
    with pytest.raises(InvalidInputError, match="ImpedanceGains"):
        PassiveDsImpedance({"linear_damping": LAM})


# ---------------------------------------------------------------- controller
def _random_terms(rng):
    J = rng.normal(size=(6, 7)) * 0.3
    M = _random_spd(rng, 7) * 0.1
    return dict(
        q=Q_HOME + rng.normal(scale=0.2, size=7),
        dq=rng.normal(scale=0.3, size=7),
        position=rng.normal(size=3) * 0.3,
        quaternion=quaternion_from_rotvec(rng.normal(size=3) * 0.5),
        jacobian=J,
        mass_inverse=np.linalg.inv(M),
        nonlinear=rng.normal(size=7),
        gravity=rng.normal(size=7) * 5,
    )


def test_controller_wrench_is_the_passive_ds_law():
    rng = np.random.default_rng(4)
    ctl = PassiveDsImpedance(
        _gains(
            nullspace_stiffness=0.0,
            nullspace_damping=0.0,
            joint_limit_stiffness=0.0,
            torque_rate_limit=1e9,
        )
    )
    for _ in range(20):
        t = _random_terms(rng)
        twist_des = rng.normal(size=6) * 0.2
        prev = ctl.basis
        cmd = ctl.step(**t, desired_twist=twist_des)
        assert isinstance(cmd, ImpedanceCommand)
        v = t["jacobian"] @ t["dq"]
        D, basis = ds_damping_matrix(twist_des[:3], LAM, prev)
        np.testing.assert_allclose(ctl.basis, basis, atol=1e-12)
        np.testing.assert_allclose(cmd.wrench[:3], -D @ (v[:3] - twist_des[:3]), atol=1e-9)
        np.testing.assert_allclose(cmd.wrench[3:], -5.0 * (v[3:] - twist_des[3:]), atol=1e-9)
        expected = np.clip(t["nonlinear"] + t["jacobian"].T @ cmd.wrench, -TAU_MAX, TAU_MAX)
        np.testing.assert_allclose(cmd.torque, expected, atol=1e-9)


def test_controller_is_dissipative_without_desired_motion():
    """f = 0, w_d = 0, no hold: the task wrench never injects power (F . v + M . w <= 0)."""
    rng = np.random.default_rng(5)
    ctl = PassiveDsImpedance(_gains())
    for _ in range(100):
        t = _random_terms(rng)
        cmd = ctl.step(**t, desired_twist=np.zeros(6))
        power = cmd.wrench @ (t["jacobian"] @ t["dq"])
        assert power <= 1e-12


def test_hold_spring_pulls_back_to_the_latched_pose():
    rng = np.random.default_rng(6)
    ctl = PassiveDsImpedance(_gains())
    t = _random_terms(rng)
    t["dq"] = np.zeros(7)
    hold = np.concatenate([t["position"] + [0.01, 0.0, 0.0], t["quaternion"]])
    cmd = ctl.step(**t, desired_twist=np.zeros(6), hold_pose=hold)
    np.testing.assert_allclose(cmd.wrench, [3.0, 0, 0, 0, 0, 0], atol=1e-9)  # 300 N/m * 1 cm
    # moving: the brake hold_damping (isotropic) replaces the DS damping
    t["dq"] = np.linalg.lstsq(t["jacobian"], np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]), rcond=None)[
        0
    ]
    cmd = ctl.step(**t, desired_twist=np.zeros(6), hold_pose=hold)
    np.testing.assert_allclose(cmd.wrench, [3.0 - 300.0 * 0.1, 0, 0, 0, 0, 0], atol=1e-6)


def test_controller_rate_and_magnitude_limits_and_counts():
    rng = np.random.default_rng(7)
    ctl = PassiveDsImpedance(_gains())
    t = _random_terms(rng)
    t["jacobian"] = t["jacobian"] * 50.0  # huge task torques
    prev = t["gravity"].copy()
    for k in range(300):
        cmd = ctl.step(**t, desired_twist=np.array([1.0, 0, 0, 0, 0, 1.0]))
        assert np.all(np.abs(cmd.torque) <= TAU_MAX + 1e-12)
        step = np.abs((cmd.torque - t["gravity"]) - (prev - t["gravity"]))
        assert np.all(step <= 1.0 + 1e-9), f"tick {k}: torque step {step.max():.3f} > 1 N m"
        prev = cmd.torque
        if k == 0:
            assert cmd.rate_limited > 0
    assert cmd.saturated > 0  # after 300 ticks the command reached the magnitude limits
    ctl.reset()
    first = ctl.step(**t, desired_twist=np.zeros(6))
    assert np.all(np.abs(first.torque - np.clip(t["gravity"], -TAU_MAX, TAU_MAX)) <= 1.0 + 1e-9)


def test_controller_joint_limit_term_matches_the_public_function():
    rng = np.random.default_rng(9)
    ctl_on = PassiveDsImpedance(_gains(torque_rate_limit=1e9))
    ctl_off = PassiveDsImpedance(_gains(torque_rate_limit=1e9, joint_limit_stiffness=0.0))
    t = _random_terms(rng)
    t["q"] = Q_LO + np.array(
        [0.02, 0.5, 0.5, 0.5, 0.5, 0.5, 0.05]
    )  # joints 1 and 7 near the lower limit
    t["gravity"] = np.zeros(7)
    t["nonlinear"] = np.zeros(7)
    t["dq"] = np.zeros(7)
    d = (
        ctl_on.step(**t, desired_twist=np.zeros(6)).torque
        - ctl_off.step(**t, desired_twist=np.zeros(6)).torque
    )
    np.testing.assert_allclose(
        d, joint_limit_torque(t["q"], Q_LO, Q_HI, margin=0.1, stiffness=20.0), atol=1e-9
    )
    assert d[0] > 0 and d[6] > 0 and np.count_nonzero(np.abs(d) > 1e-12) == 2


def test_controller_does_not_mutate_inputs_and_checks_them():
    rng = np.random.default_rng(8)
    ctl = PassiveDsImpedance(_gains())
    t = _random_terms(rng)
    copies = {k: v.copy() for k, v in t.items()}
    tw = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    ctl.step(**t, desired_twist=tw, hold_pose=np.concatenate([t["position"], t["quaternion"]]))
    for k, v in t.items():
        np.testing.assert_array_equal(v, copies[k])
    np.testing.assert_array_equal(tw, [0.1, 0, 0, 0, 0, 0])
    bad = dict(t)
    bad["jacobian"] = np.zeros((7, 6))
    with pytest.raises(InvalidInputError, match=r"jacobian with shape \(6, 7\)"):
        ctl.step(**bad, desired_twist=tw)
    with pytest.raises(InvalidInputError, match="finite desired_twist"):
        ctl.step(**t, desired_twist=[np.nan, 0, 0, 0, 0, 0])
    bad = dict(t)
    bad["quaternion"] = np.array([0.0, 0.0, 0.0, 3.0])
    with pytest.raises(InvalidInputError, match="unit quaternion"):
        ctl.step(**bad, desired_twist=tw)
    with pytest.raises(InvalidInputError, match="hold_pose quaternion"):
        ctl.step(**t, desired_twist=tw, hold_pose=np.zeros(7))


# ---------------------------------------------------------------- real-robot semantics (issue 14)
DQ_MAX = np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])


def test_without_gravity_compensation_the_command_is_the_law_minus_gravity():
    """libfranka adds g itself: at rest, in hold with zero twist, the command = hold law - g."""
    rng = np.random.default_rng(21)
    with_g = PassiveDsImpedance(_gains(torque_rate_limit=1e9))
    without = PassiveDsImpedance(_gains(torque_rate_limit=1e9, gravity_compensation=False))
    for _ in range(20):
        t = _random_terms(rng)
        t["dq"] = np.zeros(7)
        t["nonlinear"] = t["gravity"].copy()  # at rest: C dq = 0
        hold = np.concatenate([t["position"] + rng.normal(scale=0.005, size=3), t["quaternion"]])
        a = with_g.step(**t, desired_twist=np.zeros(6), hold_pose=hold)
        b = without.step(**t, desired_twist=np.zeros(6), hold_pose=hold)
        assert a.saturated == 0 and b.saturated == 0
        np.testing.assert_allclose(b.torque, a.torque - t["gravity"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.wrench, a.wrench, rtol=0, atol=1e-12)


@pytest.mark.parametrize("gravity_compensation", [True, False])
def test_torque_rate_between_commands_never_exceeds_the_limit(gravity_compensation):
    """The limited quantity is u = tau - g, the torque above gravity: without gravity
    compensation that is the command itself, so consecutive COMMANDS differ by at most
    rate * period; with it the command additionally carries g(q)'s own change."""
    rng = np.random.default_rng(22)
    rate, period = 1000.0, 0.001
    ctl = PassiveDsImpedance(
        _gains(
            torque_rate_limit=rate,
            control_period=period,
            gravity_compensation=gravity_compensation,
            joint_velocity_limits=DQ_MAX,
        )
    )
    step = rate * period
    t = _random_terms(rng)
    prev_u = np.zeros(7)  # libfranka: the first command must start from tau_d = 0
    for k in range(400):
        # gravity and the law jump around every tick (much faster than a real arm)
        t["gravity"] = t["gravity"] + rng.normal(scale=2.0, size=7)
        t["nonlinear"] = t["gravity"] + rng.normal(scale=1.0, size=7)
        t["dq"] = rng.normal(scale=1.5, size=7)
        twist = rng.normal(size=6) * (5.0 if k % 3 else 0.0)
        if k % 17 == 5:
            cmd_t = ctl.fallback(t["gravity"])  # a tick without a usable state
        else:
            cmd_t = ctl.step(**t, desired_twist=twist).torque
        u = cmd_t - t["gravity"] if gravity_compensation else cmd_t
        assert np.max(np.abs(u - prev_u)) <= step + 1e-12, f"tick {k}"
        prev_u = u


def test_without_gravity_compensation_both_command_and_joint_torque_are_bounded():
    rng = np.random.default_rng(23)
    ctl = PassiveDsImpedance(_gains(torque_rate_limit=1e9, gravity_compensation=False))
    for _ in range(50):
        t = _random_terms(rng)
        t["jacobian"] = t["jacobian"] * 50.0
        t["gravity"] = rng.uniform(-0.9, 0.9, size=7) * TAU_MAX  # an arm that can hold itself
        cmd = ctl.step(**t, desired_twist=rng.normal(size=6))
        assert np.all(np.abs(cmd.torque) <= TAU_MAX + 1e-9)
        assert np.all(np.abs(cmd.torque + t["gravity"]) <= TAU_MAX + 1e-9)


def test_velocity_guard_engages_near_dq_max_only():
    rng = np.random.default_rng(24)
    margin = 0.5
    kw = dict(torque_rate_limit=1e9, joint_limit_stiffness=0.0, torque_limits=np.full(7, 1e4))
    guarded = PassiveDsImpedance(
        _gains(joint_velocity_limits=DQ_MAX, joint_velocity_margin=margin, **kw)
    )
    free = PassiveDsImpedance(_gains(**kw))
    engaged = 0
    for _ in range(200):
        t = _random_terms(rng)
        t["dq"] = rng.uniform(-0.5, 0.5, size=7) * (DQ_MAX - margin)  # outside every band
        twist = rng.normal(size=6)
        a = guarded.step(**t, desired_twist=twist)
        b = free.step(**t, desired_twist=twist)
        assert a.velocity_limited == 0
        np.testing.assert_allclose(a.torque, b.torque, rtol=0, atol=1e-12)
        # one joint near its limit (between dq_max - margin and dq_max), or beyond it
        i = int(rng.integers(7))
        sign = rng.choice([-1.0, 1.0])
        t["dq"][i] = sign * (DQ_MAX[i] - margin * rng.uniform(0.0, 0.99))
        a = guarded.step(**t, desired_twist=twist)
        b = free.step(**t, desired_twist=twist)
        assert a.velocity_limited == 1
        u_a = (a.torque - t["gravity"])[i]
        u_b = (b.torque - t["gravity"])[i]
        if u_b * sign > 0.0:  # the law drives the joint faster: the guard scales that down
            assert abs(u_a) < abs(u_b) or u_a * sign <= 0.0
            engaged += 1
        # never more drive than the unguarded law; always some brake
        assert u_a * sign < max(u_b * sign, 0.0) + 1e-12
        t["dq"][i] = sign * (DQ_MAX[i] + 0.01)  # past the limit: no drive at all, only brake
        a = guarded.step(**t, desired_twist=twist)
        assert (a.torque - t["gravity"])[i] * sign < 0.0
    assert engaged > 20


def test_real_robot_gains_are_checked():
    with pytest.raises(InvalidInputError, match="joint_velocity_limits > joint_velocity_margin"):
        _gains(joint_velocity_limits=np.full(7, 0.4), joint_velocity_margin=0.5)
    with pytest.raises(InvalidInputError, match=r"joint_velocity_limits with shape \(7,\)"):
        _gains(joint_velocity_limits=np.ones(6))
    with pytest.raises(InvalidInputError, match="gravity_compensation True or False"):
        _gains(gravity_compensation="no")
    with pytest.raises(InvalidInputError, match="joint_velocity_margin > 0"):
        _gains(joint_velocity_margin=0.0)
    with pytest.raises(InvalidInputError, match="joint_velocity_damping >= 0"):
        _gains(joint_velocity_damping=-1.0)


def test_fallback_goes_to_gravity_compensation_at_the_rate_limit():
    rng = np.random.default_rng(25)
    for gc in (True, False):
        ctl = PassiveDsImpedance(_gains(gravity_compensation=gc))
        t = _random_terms(rng)
        t["jacobian"] = t["jacobian"] * 50.0
        for _ in range(30):  # build up a large torque above gravity
            ctl.step(**t, desired_twist=np.array([1.0, 0, 0, 0, 0, 1.0]))
        g = t["gravity"]
        u = ctl._last_cmd.copy()
        assert np.max(np.abs(u)) > 5.0
        for _ in range(200):
            out = ctl.fallback(g)
            u_new = out - g if gc else out
            assert np.max(np.abs(u_new - u)) <= 1.0 + 1e-12
            assert np.max(np.abs(u_new)) <= np.max(np.abs(u)) + 1e-12
            u = u_new
        np.testing.assert_allclose(out, np.clip(g, -TAU_MAX, TAU_MAX) if gc else 0.0, atol=1e-12)


def test_a_non_finite_tick_does_not_become_the_rate_limits_reference():
    """A tick whose terms are not finite (a model failure) gives a non-finite command, which
    the node replaces by the fallback; the rate limit keeps the last finite command as its
    reference, so the fallback itself is finite and one step from what was sent."""
    rng = np.random.default_rng(26)
    for gc in (True, False):
        ctl = PassiveDsImpedance(_gains(gravity_compensation=gc))
        t = _random_terms(rng)
        for _ in range(5):
            ctl.step(**t, desired_twist=np.array([0.2, 0, 0, 0, 0, 0.5]))
        sent = ctl._last_cmd.copy()
        assert np.all(np.isfinite(sent)) and np.any(sent != 0.0)
        cmd = ctl.step_unchecked(
            t["q"], t["dq"], t["position"], t["quaternion"], t["jacobian"],
            t["mass_inverse"], np.full(7, np.nan), t["gravity"], np.zeros(6), None,
        )  # fmt: skip
        assert not np.all(np.isfinite(cmd.torque))
        np.testing.assert_array_equal(ctl._last_cmd, sent)
        g = t["gravity"]
        out = ctl.fallback(g)
        assert np.all(np.isfinite(out))
        u = out - g if gc else out
        assert np.max(np.abs(u - sent)) <= 1.0 + 1e-12

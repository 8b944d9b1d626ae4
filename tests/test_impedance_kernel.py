"""emp_core.control.impedance_kernel: the compiled law equals the numpy code it replaces."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from emp_core.control import impedance_kernel
from emp_core.control.impedance import ImpedanceGains, PassiveDsImpedance

pytestmark = pytest.mark.skipif(
    not impedance_kernel.AVAILABLE, reason="numba missing or EMP_NUMBA=0: no kernel to compare"
)

Q_HOME = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])
Q_LO = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])
Q_HI = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
DQ_MAX = np.array([2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26])


def _gains(**kw) -> ImpedanceGains:
    base = dict(
        linear_damping=np.array([120.0, 60.0, 30.0]),
        angular_damping=5.0,
        posture=Q_HOME,
        q_lower=Q_LO,
        q_upper=Q_HI,
        torque_limits=TAU_MAX,
        joint_velocity_limits=DQ_MAX,
        control_period=0.002,
    )
    base.update(kw)
    return ImpedanceGains(**base)


def _random_terms(rng):
    """Random but plausible model terms: J (6, 7), M^-1 SPD, n, g (7,), a unit quaternion."""
    J = rng.normal(scale=0.4, size=(6, 7))
    A = rng.normal(size=(7, 7))
    Minv = np.linalg.inv(A @ A.T + 0.5 * np.eye(7))
    g = rng.normal(scale=8.0, size=7)
    nle = g + rng.normal(scale=0.5, size=7)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    return J, Minv, nle, g, rng.normal(scale=0.3, size=3), quat


CASES = {
    "default": {},
    "pseudoinverse projector": {"projector": "pseudoinverse"},
    "no null space": {"nullspace_stiffness": 0.0, "nullspace_damping": 0.0},
    "no joint-limit spring": {"joint_limit_stiffness": 0.0},
    "no velocity guard": {"joint_velocity_limits": None},
    "without gravity compensation": {"gravity_compensation": False},
    "tight limits": {"torque_rate_limit": 50.0, "torque_limits": TAU_MAX * 0.2},
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_law_equals_the_numpy_code(case):
    gains = _gains(**CASES[case])
    compiled, reference = PassiveDsImpedance(gains), PassiveDsImpedance(gains, compiled=False)
    assert compiled.compiled and not reference.compiled
    rng = np.random.default_rng(sorted(CASES).index(case))
    q = Q_HOME.copy()
    seen = {"rate": 0, "sat": 0, "vel": 0, "hold": 0}
    for k in range(400):
        # near the joint limits now and then, fast joints now and then, slow desired motion
        q = np.clip(q + rng.normal(scale=0.05, size=7), Q_LO + 0.02, Q_HI - 0.02)
        dq = rng.normal(scale=0.3, size=7)
        if k % 9 == 0:
            dq *= DQ_MAX / np.abs(dq).max() * rng.uniform(0.85, 1.0)  # inside the guard band
        J, Minv, nle, g, x, quat = _random_terms(rng)
        twist = rng.normal(scale=0.1, size=6) * rng.choice([0.0, 0.05, 1.0, 5.0])
        hold = None
        if k % 5 == 0:
            hold = np.r_[x + rng.normal(scale=0.02, size=3), quat]
            twist = np.zeros(6)
        args = (q, dq, x, quat, J, Minv, nle, g, twist, hold)
        a, b = compiled.step_unchecked(*args), reference.step_unchecked(*args)
        # same formulas, other summation orders: equal to rounding
        np.testing.assert_allclose(a.torque, b.torque, rtol=1e-11, atol=1e-10)
        np.testing.assert_allclose(a.wrench, b.wrench, rtol=1e-11, atol=1e-10)
        np.testing.assert_allclose(compiled._last_cmd, reference._last_cmd, rtol=1e-11, atol=1e-10)
        assert (a.saturated, a.rate_limited, a.velocity_limited) == (
            b.saturated,
            b.rate_limited,
            b.velocity_limited,
        )
        assert compiled._basis_cols == reference._basis_cols
        seen["rate"] += a.rate_limited > 0
        seen["sat"] += a.saturated > 0
        seen["vel"] += a.velocity_limited > 0
        seen["hold"] += hold is not None
    # the run went through the branches it compares
    assert seen["hold"] == 80 and seen["rate"] > 10
    assert seen["vel"] > 10 if gains.joint_velocity_limits is not None else seen["vel"] == 0
    if case == "tight limits":
        assert seen["sat"] > 10


def test_compiled_law_does_not_mutate_its_inputs():
    rng = np.random.default_rng(7)
    J, Minv, nle, g, x, quat = _random_terms(rng)
    args = [Q_HOME + 0.1, rng.normal(size=7), x, quat, J, Minv, nle, g, rng.normal(size=6), None]
    before = [None if a is None else a.copy() for a in args]
    PassiveDsImpedance(_gains()).step_unchecked(*args)
    for a, b in zip(args, before, strict=True):
        if a is not None:
            np.testing.assert_array_equal(a, b)


def test_a_singular_null_space_system_falls_back_to_the_numpy_code():
    # J = 0 and no regularisation: J M^-1 J^T is singular, the kernel refuses, numpy's least
    # squares answers (the same as the numpy controller's)
    gains = _gains(regularization=0.0)
    compiled, reference = PassiveDsImpedance(gains), PassiveDsImpedance(gains, compiled=False)
    rng = np.random.default_rng(3)
    _, Minv, nle, g, x, quat = _random_terms(rng)
    args = (Q_HOME, np.zeros(7), x, quat, np.zeros((6, 7)), Minv, nle, g, np.zeros(6), None)
    np.testing.assert_array_equal(
        compiled.step_unchecked(*args).torque, reference.step_unchecked(*args).torque
    )


def test_without_numba_the_numpy_code_runs():
    code = (
        "from emp_core.control import impedance_kernel as k; "
        "from emp_core.control.impedance import PassiveDsImpedance; "
        "import sys; sys.exit(0 if not k.AVAILABLE and k.NUMBA is None else 1)"
    )
    env = {**os.environ, "EMP_NUMBA": "0"}
    assert subprocess.run([sys.executable, "-c", code], env=env, check=False).returncode == 0

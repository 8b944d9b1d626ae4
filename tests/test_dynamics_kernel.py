"""The compiled rigid-body terms (emp_core.robot.dynamics_kernel) against pinocchio, their
reference: TCP pose, Jacobian, n = C dq + g, g and M^-1 at many states within and beyond the
joint limits, other models (finger opening, TCP frame, armature), refusals and fallbacks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from emp_core.exceptions import InvalidInputError
from emp_core.robot import dynamics_kernel as dk
from emp_core.robot.fr3 import Q_HOME
from emp_core.robot.model import RobotModel

needs_numba = pytest.mark.skipif(not dk.AVAILABLE, reason="numba not available")
TERMS = ("pose", "jacobian", "nonlinear", "gravity", "mass_inverse")
# relative to each term's largest entry; measured: <= 2e-15 for pose, J, n, g; 7e-14 for M^-1
RTOL = {"pose": 1e-13, "jacobian": 1e-13, "nonlinear": 1e-12, "gravity": 1e-12,
        "mass_inverse": 1e-12}  # fmt: skip


def _kernel_terms(model, chain, tcp, q, dq):
    out = (np.empty(7), np.empty((6, 7)), np.empty(7), np.empty(7), np.empty((7, 7)))
    ok = dk.arm_terms(q, dq, chain, tcp, *out)
    return ok, dict(zip(TERMS, out, strict=True))


def _pinocchio_terms(reference: RobotModel, q, dq):
    t = reference.terms_unchecked(q, dq, mass=False)
    pose = np.concatenate((t.tcp_position, t.tcp_quaternion))
    return dict(zip(TERMS, (pose, t.jacobian, t.nonlinear, t.gravity, t.mass_inverse), strict=True))


def _states(model: RobotModel, n: int, seed: int):
    """(q, dq) within, at and beyond the joint limits, slow and fast."""
    rng = np.random.default_rng(seed)
    span = model.q_upper - model.q_lower
    for i in range(n):
        if i % 3 == 0:
            q = rng.uniform(model.q_lower, model.q_upper)
        elif i % 3 == 1:
            q = rng.uniform(model.q_lower - 0.5 * span, model.q_upper + 0.5 * span)
        else:
            q = np.where(rng.random(7) < 0.5, model.q_lower, model.q_upper)
        yield q, rng.normal(scale=(0.01, 1.0, 5.0)[i % 3], size=7)


def _worst(a: dict, b: dict) -> dict:
    return {k: float(np.abs(a[k] - b[k]).max() / np.abs(b[k]).max()) for k in TERMS}


@needs_numba
@pytest.mark.parametrize(
    ("finger", "tcp_frame"), [(0.04, "panda_hand_tcp"), (0.0, "panda_hand_tcp"), (0.02, "panda_link8")]
)
def test_kernel_matches_pinocchio_at_many_states(finger, tcp_frame):
    reference = RobotModel(finger_position=finger, tcp_frame=tcp_frame, compiled=False)
    chain, tcp = dk.chain_parameters(reference._model, reference._tcp_id).packed()
    worst = dict.fromkeys(TERMS, 0.0)
    for q, dq in _states(reference, 600, seed=1):
        ok, got = _kernel_terms(reference, chain, tcp, q, dq)
        assert ok == 1
        ref = _pinocchio_terms(reference, q, dq)
        assert got["pose"][6] >= 0.0
        for k, v in _worst(got, ref).items():
            worst[k] = max(worst[k], v)
    assert all(worst[k] <= RTOL[k] for k in TERMS), worst


@needs_numba
def test_kernel_includes_the_armature_as_pinocchio_does():
    reference = RobotModel(compiled=False)
    model = reference._model
    model.armature = np.array([0.3, 0.3, 0.3, 0.3, 0.1, 0.1, 0.1])
    reference._data = model.createData()
    chain, tcp = dk.chain_parameters(model, reference._tcp_id).packed()
    plain, _ = dk.chain_parameters(RobotModel(compiled=False)._model, reference._tcp_id).packed()
    assert np.any(chain != plain)  # the armature is in the packed parameters
    for q, dq in _states(reference, 30, seed=2):
        _, got = _kernel_terms(reference, chain, tcp, q, dq)
        ref = _pinocchio_terms(reference, q, dq)
        worst = _worst(got, ref)
        assert all(worst[k] <= RTOL[k] for k in TERMS), worst


def test_chain_parameters_refuse_what_the_kernel_does_not_model():
    import pinocchio as pin

    reference = RobotModel(compiled=False)
    full = pin.buildModelFromUrdf(str(reference.urdf_path))  # fingers not locked: 9 joints
    with pytest.raises(InvalidInputError, match="7-joint"):
        dk.chain_parameters(full, full.getFrameId("panda_hand_tcp"))
    model = reference._model.copy()
    model.rotorInertia = np.full(7, 0.1)
    with pytest.raises(InvalidInputError, match="rotorInertia"):
        dk.chain_parameters(model, reference._tcp_id)
    model = reference._model.copy()
    model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81]), np.array([0.0, 0.0, 1.0]))
    with pytest.raises(InvalidInputError, match="angular"):
        dk.chain_parameters(model, reference._tcp_id)
    prismatic = pin.Model()
    parent = 0
    for k in range(7):
        joint = pin.JointModelPZ() if k == 3 else pin.JointModelRZ()
        parent = prismatic.addJoint(parent, joint, pin.SE3.Identity(), f"j{k}")
        prismatic.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    with pytest.raises(InvalidInputError, match="not a revolute joint"):
        dk.chain_parameters(prismatic, 0)


@needs_numba
def test_a_mass_matrix_that_is_not_positive_definite_is_refused():
    reference = RobotModel(compiled=False)
    chain, tcp = dk.chain_parameters(reference._model, reference._tcp_id).packed()
    bad = chain.copy()
    bad[:, 15] = -1.0  # negative masses
    bad[:, 19:28] *= -1.0
    ok, _ = _kernel_terms(reference, bad, tcp, Q_HOME.copy(), np.zeros(7))
    assert ok == 0


@needs_numba
def test_model_uses_the_kernel_and_falls_back_to_pinocchio(monkeypatch):
    fast, reference = RobotModel(), RobotModel(compiled=False)
    assert fast.compiled and not reference.compiled
    q, dq = Q_HOME + 0.1, np.full(7, 0.3)
    got = dict(zip(TERMS, fast.tick_terms(q, dq), strict=True))
    worst = _worst(got, _pinocchio_terms(reference, q, dq))
    assert all(worst[k] <= RTOL[k] for k in TERMS), worst
    # the kernel refusing (M not positive definite): that call is pinocchio's
    chain, tcp = fast._kernel_args
    bad = chain.copy()
    bad[:, 15] = -1.0
    bad[:, 19:28] *= -1.0
    fast._kernel_args = (bad, tcp)
    got = dict(zip(TERMS, fast.tick_terms(q, dq), strict=True))
    ref = _pinocchio_terms(reference, q, dq)
    for k in TERMS:
        np.testing.assert_array_equal(got[k], ref[k])
    # a kernel that disagrees with pinocchio is not used at all (checked at construction)
    params = dk.chain_parameters

    def heavier(model, frame):
        p = params(model, frame)
        return dataclasses.replace(p, mass=p.mass * 1.01)

    monkeypatch.setattr(dk, "chain_parameters", heavier)
    with pytest.warns(RuntimeWarning, match="compiled dynamics off"):
        fast._enable_kernel()
    assert not fast.compiled


def test_model_without_numba_uses_pinocchio(monkeypatch):
    monkeypatch.setattr(dk, "AVAILABLE", False)
    model = RobotModel()
    assert not model.compiled
    t = model.terms(Q_HOME, np.zeros(7))
    np.testing.assert_allclose(t.gravity, model.gravity(Q_HOME), atol=1e-12)


@needs_numba
def test_tick_terms_are_new_arrays_each_call():
    model = RobotModel()
    a = model.tick_terms(Q_HOME.copy(), np.zeros(7))
    before = [x.copy() for x in a]
    model.tick_terms(Q_HOME + 0.3, np.ones(7))
    for x, y in zip(a, before, strict=True):
        np.testing.assert_array_equal(x, y)

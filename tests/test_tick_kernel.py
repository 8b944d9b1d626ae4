"""The fused controller tick (emp_core.control.tick_kernel, via PassiveDsImpedance.step_fused)
against its parts run separately -- pinocchio's terms and the numpy law -- over whole
sequences of ticks: tracking, hold (latched pose and spring), resuming, joint-limit band,
velocity guard, rate and magnitude limits, both projectors and gravity conventions."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.control import tick_kernel
from emp_core.control.impedance import ImpedanceGains, PassiveDsImpedance
from emp_core.robot import dynamics_kernel as dk
from emp_core.robot.fr3 import DQ_MAX, Q_HOME, Q_LOWER, Q_UPPER, TAU_MAX
from emp_core.robot.model import RobotModel

pytestmark = pytest.mark.skipif(not tick_kernel.AVAILABLE, reason="numba not available")


def _gains(**kw) -> ImpedanceGains:
    base = dict(
        linear_damping=np.array([120.0, 60.0, 30.0]),
        angular_damping=5.0,
        posture=Q_HOME,
        q_lower=Q_LOWER,
        q_upper=Q_UPPER,
        torque_limits=TAU_MAX,
        joint_velocity_limits=DQ_MAX,
        joint_velocity_margin=0.5,
        torque_rate_limit=300.0,
        control_period=0.002,
    )
    base.update(kw)
    return ImpedanceGains(**base)


@pytest.fixture(scope="module")
def reference():
    model = RobotModel(compiled=False)
    return model, dk.chain_parameters(model._model, model._tcp_id).packed()


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"gravity_compensation": False, "projector": "pseudoinverse"},
        {"nullspace_stiffness": 0.0, "nullspace_damping": 0.0, "joint_limit_stiffness": 50.0},
    ],
)
def test_fused_tick_equals_the_separate_calls(reference, kw):
    model, (chain, tcp) = reference
    gains = _gains(**kw)
    fused, parts = PassiveDsImpedance(gains), PassiveDsImpedance(gains, compiled=False)
    assert fused.fused
    rng = np.random.default_rng(7)
    q = Q_HOME.copy()
    hold_f = hold_p = None
    seen = {"rate": 0, "sat": 0, "vel": 0}
    for k in range(400):
        dq = rng.normal(scale=0.6, size=7)
        if k % 50 == 25:
            dq[rng.integers(7)] = np.sign(rng.normal()) * (DQ_MAX[0] - 0.2)  # guard band
        if k % 70 == 10:
            q = np.where(rng.random(7) < 0.5, Q_LOWER + 0.02, Q_UPPER - 0.02)  # limit band
        q = q + 0.002 * dq
        tracking = not 150 <= k < 260
        twist = rng.normal(scale=(0.3, 0.3, 0.3, 0.8, 0.8, 0.8)) if tracking else np.zeros(6)
        if k % 40 == 0:
            twist[:3] *= 1e-3  # below the speed threshold: the damping basis blends
        latch = not tracking and hold_f is None
        if tracking:
            hold_f = hold_p = None
        elif latch:
            hold_f = np.empty(7)
        res = fused.step_fused(q, dq, chain, tcp, twist, hold_f, latch)
        t = model.terms_unchecked(q, dq, mass=False)
        pose = np.concatenate((t.tcp_position, t.tcp_quaternion))
        if not tracking and hold_p is None:
            hold_p = pose.copy()
        cmd = parts.step_unchecked(
            q, dq, t.tcp_position, t.tcp_quaternion, t.jacobian, t.mass_inverse, t.nonlinear,
            t.gravity, twist, hold_p,
        )  # fmt: skip
        assert res is not None, k
        out, n_rate, n_sat, n_vel, ratio = res
        np.testing.assert_allclose(out[0:7], cmd.torque, rtol=1e-10, atol=1e-10, err_msg=str(k))
        assert (n_rate, n_sat, n_vel) == (cmd.rate_limited, cmd.saturated, cmd.velocity_limited)
        np.testing.assert_allclose(out[7:14], pose, atol=1e-12)
        np.testing.assert_allclose(out[14:21], t.gravity, rtol=1e-12, atol=1e-11)
        np.testing.assert_allclose(out[21:27], t.jacobian @ dq, atol=1e-12)
        np.testing.assert_allclose(out[125:131], cmd.wrench, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(fused._last_cmd, parts._last_cmd, rtol=1e-10, atol=1e-10)
        assert ratio == pytest.approx(np.max(np.abs(cmd.torque) / TAU_MAX), rel=1e-9)
        if hold_p is not None:
            np.testing.assert_allclose(hold_f, hold_p, atol=1e-12)
        if fused.basis is not None or parts.basis is not None:
            np.testing.assert_allclose(fused.basis, parts.basis, atol=1e-12)
        seen["rate"] += n_rate > 0
        seen["sat"] += n_sat > 0
        seen["vel"] += n_vel > 0
    assert seen["rate"] > 0 and seen["vel"] > 0  # the limits were exercised


def test_an_unchanged_twist_reuses_its_damping_and_every_change_recomputes_it(reference):
    """The damping D of a desired velocity is kept while the same twist comes again (the
    controller ticks faster than the policy sends twists); a new twist, a slow one (the basis
    blends), hold and resume, new gains and a refused tick all recompute it: the torques stay
    those of the law recomputing D every tick."""
    model, (chain, tcp) = reference
    fused, parts = PassiveDsImpedance(_gains()), PassiveDsImpedance(_gains(), compiled=False)
    rng = np.random.default_rng(11)
    q = Q_HOME.copy()
    bad = chain.copy()
    bad[:, 15] = -1.0  # negative masses: the fused tick refuses
    bad[:, 19:28] *= -1.0
    reused = 0
    for k in range(300):
        if k % 5 == 0:  # a new twist every 5 ticks, some below the speed threshold
            twist = rng.normal(scale=(0.3, 0.3, 0.3, 0.8, 0.8, 0.8))
            if k % 35 == 0:
                twist[:3] *= 1e-3
        if k == 150:
            fused.gains = parts.gains = _gains(linear_damping=np.array([90.0, 70.0, 40.0]))
        dq = rng.normal(scale=0.3, size=7)
        q = q + 0.002 * dq
        hold = 100 <= k < 110  # hold, then resume with the twist held before
        hold_f = np.empty(7) if hold else None
        if k % 23 == 0:
            assert fused.step_fused(q, dq, bad, tcp, twist, hold_f, hold) is None
        key = fused._damp_key
        res = fused.step_fused(q, dq, chain, tcp, twist, hold_f, hold)
        reused += key is not None and fused._damp_key is key
        t = model.terms_unchecked(q, dq, mass=False)
        hold_p = np.concatenate((t.tcp_position, t.tcp_quaternion)) if hold else None
        cmd = parts.step_unchecked(
            q, dq, t.tcp_position, t.tcp_quaternion, t.jacobian, t.mass_inverse, t.nonlinear,
            t.gravity, twist, hold_p,
        )  # fmt: skip
        assert res is not None, k
        np.testing.assert_allclose(res[0][0:7], cmd.torque, rtol=1e-10, atol=1e-10, err_msg=str(k))
        np.testing.assert_allclose(res[0][125:131], cmd.wrench, rtol=1e-10, atol=1e-10)
        if not hold:
            np.testing.assert_allclose(fused.basis, parts.basis, atol=1e-12)
    assert reused > 150  # most ticks reused their twist's damping


def test_fused_tick_refuses_and_changes_nothing(reference):
    model, (chain, tcp) = reference
    ctl = PassiveDsImpedance(_gains())
    q, dq, twist = Q_HOME + 0.1, np.full(7, 0.2), np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.3])
    for _ in range(3):
        assert ctl.step_fused(q, dq, chain, tcp, twist, None) is not None
    last, basis = ctl._last_cmd.copy(), ctl.basis
    bad = chain.copy()
    bad[:, 15] = -1.0  # negative masses: M not positive definite
    bad[:, 19:28] *= -1.0
    assert ctl.step_fused(q, dq, bad, tcp, -twist, None) is None
    huge = np.array([np.inf, 0.0, 0.0, 0.0, 0.0, 0.0])  # a non-finite wrench
    assert ctl.step_fused(q, dq, chain, tcp, huge, None) is None
    np.testing.assert_array_equal(ctl._last_cmd, last)
    np.testing.assert_array_equal(ctl.basis, basis)


def test_the_fused_tick_cache_is_stamped_with_the_kernels_it_calls():
    """numba checks only this module's file for its disk cache: the stamp of the two kernel
    modules compiled into it sits next to the cache and matches their current source."""
    stamp_file = tick_kernel.Path(tick_kernel.control_tick._cache._cache_path) / "tick_kernel.deps"
    if not stamp_file.is_file():
        pytest.skip("uncached build (numba's cache internals not found)")
    assert stamp_file.read_text() == tick_kernel._deps_stamp()


def test_the_tick_from_message_bytes_equals_the_tick_on_decoded_arrays(reference):
    """control_tick_bytes reads q, dq from the message bytes (any alignment), writes the
    torque into the command bytes on success only, refuses a non-finite state (status 3,
    nothing written), and raises TypeError (never compiles) for other argument types."""
    _, (chain, tcp) = reference
    ctl = PassiveDsImpedance(_gains())
    rng = np.random.default_rng(5)
    z = np.zeros(7)
    for shift in (0, 1, 3, 4):  # byte offsets of the doubles: every alignment
        q, dq = Q_HOME + rng.normal(scale=0.2, size=7), rng.normal(scale=0.3, size=7)
        raw = bytes(shift) + q.tobytes() + bytes(5) + dq.tobytes()
        ip, iv = shift, shift + 56 + 5
        cmd = bytearray(80)
        args = (chain, tcp, np.array([0.1, 0, 0, 0, 0, 0.2]), np.eye(3) * 50.0, 0, np.zeros(7),
                ctl._hold_gains, ctl._law7, ctl._law_s, z)  # fmt: skip
        out_a, out_b = np.empty(tick_kernel.OUT_SIZE), np.empty(tick_kernel.OUT_SIZE)
        ra = tick_kernel.control_tick(q, dq, *args, out_a)
        rb = tick_kernel.control_tick_bytes(raw, ip, iv, *args, out_b, cmd, 3 + shift)
        assert ra == rb and ra[0] == 1
        np.testing.assert_array_equal(out_a, out_b)
        np.testing.assert_array_equal(np.frombuffer(bytes(cmd), "<f8", 7, 3 + shift), out_a[:7])
        nan = bytes(shift) + np.r_[q[:6], np.nan].tobytes() + bytes(5) + dq.tobytes()
        before = bytes(cmd)
        assert tick_kernel.control_tick_bytes(nan, ip, iv, *args, out_b, cmd, 3 + shift)[0] == 3
        assert bytes(cmd) == before
    with pytest.raises(TypeError):  # a bytearray state: not a compiled signature
        tick_kernel.control_tick_bytes(bytearray(raw), ip, iv, *args, out_b, cmd, 3)

import numpy as np
import pytest

from emp_core.control.pose_gate import PoseGate
from emp_core.geometry.rotations import quat_multiply, quaternion_distance, quaternion_from_rotvec

P0 = np.array([0.5, 0.0, 0.2, 0, 0, 0, 1.0])


def test_accepts_clean_and_renormalises():
    g = PoseGate()
    p = P0.copy()
    p[3:] *= 1.01
    d = g.check(p, stamp=1.0, now=1.01)
    assert d.accepted and np.isclose(np.linalg.norm(d.pose[3:]), 1.0)
    assert p[6] == 1.01  # caller's array untouched


def test_rejects_nan_unnormalised_stale():
    g = PoseGate(max_age=0.2)
    bad = P0.copy()
    bad[0] = np.nan
    assert not g.check(bad, 1.0, 1.0).accepted
    un = P0.copy()
    un[3:] = [0, 0, 0, 2.0]
    d = g.check(un, 1.0, 1.0)
    assert not d.accepted and d.reason.startswith("unnormalised")
    d = g.check(P0, 1.0, 1.5)
    assert not d.accepted and d.reason.startswith("stale")
    assert g.rejected == {"non-finite": 1, "unnormalised": 1, "stale": 1}
    assert g.last is None


def test_jump_rejected_then_confirmed():
    g = PoseGate(max_jump_m=0.1, confirm_after=3)
    assert g.check(P0, 0.0, 0.0).accepted
    far = P0.copy()
    far[0] += 0.5
    assert not g.check(far, 0.1, 0.1).accepted  # single outlier
    assert g.check(P0, 0.2, 0.2).accepted  # back to normal
    results = [g.check(far, 0.3 + 0.1 * i, 0.3 + 0.1 * i).accepted for i in range(3)]
    assert results == [False, False, True]  # confirmed by 3 consistent poses
    assert np.allclose(g.last, far)


def _rotated(pose: np.ndarray, rotvec) -> np.ndarray:
    """``pose`` with its orientation turned by the world-frame rotation vector [rad]."""
    out = pose.copy()
    out[3:] = quat_multiply(quaternion_from_rotvec(rotvec), pose[3:])
    return out


def test_rotation_jump_at_the_same_position_is_rejected_then_confirmed():
    g = PoseGate(max_jump_m=0.1, max_jump_rad=0.8, confirm_after=3)
    assert g.check(P0, 0.0, 0.0).accepted
    turned = _rotated(P0, [0.0, 0.0, 1.2])  # 1.2 rad > 0.8 rad, position unchanged
    d = g.check(turned, 0.1, 0.1)
    assert not d.accepted and d.reason.startswith("jump")
    assert "1.200 rad" in d.reason
    np.testing.assert_array_equal(g.last, P0)
    assert g.check(P0, 0.2, 0.2).accepted  # the outlier did not move the gate
    results = [g.check(turned, 0.3 + 0.1 * i, 0.3 + 0.1 * i).accepted for i in range(3)]
    assert results == [False, False, True]  # confirmed by 3 consistent poses
    assert quaternion_distance(g.last[3:], turned[3:]) < 1e-12


def test_rotation_jump_threshold_is_max_jump_rad():
    # seeded property: from a fresh gate, a turn about a random axis is accepted below
    # max_jump_rad and rejected above it (whatever the axis)
    rng = np.random.default_rng(5)
    for _ in range(50):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        for angle, accepted in ((rng.uniform(0.0, 0.75), True), (rng.uniform(0.85, 3.0), False)):
            g = PoseGate(max_jump_rad=0.8)
            assert g.check(P0, 0.0, 0.0).accepted
            d = g.check(_rotated(P0, angle * axis), 0.01, 0.01)
            assert d.accepted == accepted, (angle, d.reason)


def test_disagreeing_confirmations_never_confirm_a_jump():
    g = PoseGate(max_jump_m=0.1, max_jump_rad=0.8, confirm_after=3)
    assert g.check(P0, 0.0, 0.0).accepted
    a = P0.copy()
    a[0] += 0.5
    b = P0.copy()
    b[1] += 0.5  # as far from P0 as a, 0.71 m from a
    c = _rotated(a, [0.0, 0.0, 1.5])  # a's position, but turned by 1.5 rad
    # every pose is a jump from the last accepted one, none agrees with the one before it
    run = [a, b, a, b, c, a, c, b, c, a, b, a]
    results = [g.check(p, 0.1 * (i + 1), 0.1 * (i + 1)) for i, p in enumerate(run)]
    assert [d.accepted for d in results] == [False] * len(run)
    assert all(d.reason.startswith("jump") for d in results)
    np.testing.assert_array_equal(g.last, P0)
    assert g.rejected == {"jump": len(run)}
    # a run of agreeing poses still confirms, counted from its own start
    t = 0.1 * (len(run) + 1)
    results = [g.check(c, t + 0.1 * i, t + 0.1 * i).accepted for i in range(3)]
    assert results == [False, False, True]
    np.testing.assert_allclose(g.last, c, atol=1e-12)


def test_confirmation_counts_only_consecutive_agreeing_poses():
    # a confirming run interrupted by a pose near the accepted one starts again
    g = PoseGate(max_jump_m=0.1, confirm_after=3)
    assert g.check(P0, 0.0, 0.0).accepted
    far = P0.copy()
    far[2] += 0.4
    near = P0.copy()
    near[2] += 0.01  # within max_jump_m of P0: accepted, resets the candidate
    seq = [far, far, near, far, far, far]
    got = [g.check(p, 0.1 * i, 0.1 * i).accepted for i, p in enumerate(seq)]
    assert got == [False, False, True, False, False, True]


def test_stamps_from_the_future_are_rejected():
    g = PoseGate(max_future=0.05)
    d = g.check(P0, stamp=10.2, now=10.0)  # 0.2 s ahead of the receiver's clock
    assert not d.accepted and d.reason.startswith("future: stamp 0.200 s ahead")
    assert g.last is None and g.rejected == {"future": 1}
    assert g.check(P0, stamp=10.04, now=10.0).accepted  # within max_future
    assert PoseGate(max_future=-1.0).check(P0, stamp=1e6, now=0.0).accepted  # disabled


def test_stream_age_is_the_larger_of_stamp_age_and_arrival_age():
    g = PoseGate(max_age=0.5)
    assert g.age(0.0) == float("inf") and g.is_stale(0.0)
    # stamped 0.1 s before it arrived; arrival clock (steady) at 100.0
    assert g.check(P0, stamp=1.9, now=2.0, received=100.0).accepted
    assert g.age(2.2, received=100.1) == pytest.approx(0.3, abs=1e-12)  # the stamp's age
    # the stamps' clock stopped (a dead simulator): the arrival clock still ages the stream
    assert g.age(2.0, received=100.7) == pytest.approx(0.7, abs=1e-12)
    assert g.is_stale(2.0, received=100.7) and not g.is_stale(2.0, received=100.3)
    assert not PoseGate(max_age=0.0).is_stale(1e9)  # disabled

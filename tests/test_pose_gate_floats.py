"""PoseGate's float checks decide as the numpy formulas did, on every input."""

import numpy as np

from emp_core.control.pose_gate import PoseGate


def _numpy_decision(pose, tol):
    """The gate's first two rules written with numpy (its code before the float path)."""
    p = np.asarray(pose, dtype=float)
    if p.shape != (7,) or not np.all(np.isfinite(p)):
        return "non-finite", None
    with np.errstate(over="ignore"):
        n = float(np.linalg.norm(p[3:]))
    if abs(n - 1.0) > tol:
        return "unnormalised", None
    q = p.copy()
    q[3:] /= n
    return "", q


def test_float_checks_equal_the_numpy_rules():
    rng = np.random.default_rng(11)
    tol = 0.05
    cases = []
    for _ in range(3000):
        pose = np.concatenate([rng.normal(size=3), rng.normal(size=4)])
        u = rng.uniform()
        if u < 0.6:  # norms at and around the tolerance band's edges
            target = 1.0 + rng.choice([-1.0, 1.0]) * tol * (1.0 + rng.normal(scale=1e-9))
            pose[3:] *= target / np.linalg.norm(pose[3:])
        elif u < 0.75:
            pose[rng.integers(7)] = rng.choice([np.nan, np.inf, -np.inf])
        elif u < 0.8:
            pose[3:] *= 1e200  # overflowing squares
        cases.append(pose)
    cases.append(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0 + tol]))
    cases.append(np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0 - tol]))
    accepted = 0
    for pose in cases:
        gate = PoseGate(max_age=0.0, max_future=-1.0, quat_norm_tol=tol)
        d = gate.check(pose, 0.0, 0.0)
        reason, ref = _numpy_decision(pose, tol)
        assert d.accepted == (reason == ""), (pose, d.reason)
        if d.accepted:
            accepted += 1
            np.testing.assert_allclose(d.pose, ref, rtol=0, atol=4e-16)
        else:
            assert d.reason.startswith(reason)
    assert 500 < accepted < len(cases) - 500  # both outcomes exercised


def test_float_checks_do_not_modify_the_input():
    pose = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.02])
    before = pose.copy()
    d = PoseGate(max_age=0.0).check(pose, 0.0, 0.0)
    assert d.accepted
    np.testing.assert_array_equal(pose, before)
    assert d.pose is not pose
    assert abs(np.linalg.norm(d.pose[3:]) - 1.0) < 1e-15


def _unit(q):
    return q / np.linalg.norm(q)


def test_jump_rule_on_floats_decides_as_the_numpy_formulas():
    """The jump test (position step, quaternion angle) on the floats accepts and refuses the
    poses numpy's norm and angle did, at, near and away from both thresholds."""
    from emp_core.geometry.rotations import (
        quat_multiply,
        quaternion_distance,
        quaternion_from_rotvec,
    )

    rng = np.random.default_rng(5)
    max_m, max_rad = 0.15, 0.8
    jumps = 0
    for i in range(3000):
        q0 = _unit(rng.normal(size=4))
        first = np.concatenate([rng.normal(size=3), q0])
        step = rng.normal(size=3)
        kind = i % 4
        dist = max_m * (1.0 + rng.choice([-1.0, 0.0, 1.0]) * 10 ** rng.uniform(-16, -1))
        step *= (dist if kind in (0, 1) else rng.uniform(0.0, max_m)) / np.linalg.norm(step)
        axis = _unit(rng.normal(size=3))
        angle = max_rad * (1.0 + rng.choice([-1.0, 0.0, 1.0]) * 10 ** rng.uniform(-12, -1))
        if kind in (0, 3):
            angle = rng.uniform(0.0, 0.5 * max_rad) if kind == 0 else angle
        elif kind == 2:
            angle = rng.uniform(0.0, 1e-7)  # near zero: arccos amplifies rounding
        else:
            angle = rng.uniform(0.0, max_rad)
        q1 = _unit(quat_multiply(quaternion_from_rotvec(axis * angle), q0))
        if rng.uniform() < 0.5:
            q1 = -q1  # the same rotation
        second = np.concatenate([first[:3] + step, q1])
        gate = PoseGate(max_age=0.0, max_future=-1.0, max_jump_m=max_m, max_jump_rad=max_rad,
                        confirm_after=10)
        assert gate.check(first, 0.0, 0.0).accepted
        last = gate.last.copy()
        d = gate.check(second, 0.0, 0.0)
        p = d.pose if d.accepted else None
        if p is None:  # the gate's normalised candidate, as it compared it
            n = np.linalg.norm(second[3:])
            p = np.concatenate([second[:3], second[3:] / n])
        jump = bool(
            np.linalg.norm(last[:3] - p[:3]) > max_m
            or quaternion_distance(last[3:], p[3:]) > max_rad
        )
        assert d.accepted == (not jump), (first, second, d.reason)
        jumps += jump
    assert 300 < jumps < 2700  # both outcomes exercised


def test_check_values_decides_as_check_on_every_input():
    """check_values (the 7 floats, as the policy node reads them from a message) gives check's
    decision, reason, cleaned pose and gate state on a random stream with bad poses, jumps,
    stale and future stamps."""
    rng = np.random.default_rng(17)
    kw = dict(max_age=0.5, max_future=0.05, max_jump_m=0.15, max_jump_rad=0.8, confirm_after=3)
    a, b = PoseGate(**kw), PoseGate(**kw)
    base = np.array([0.4, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0])
    outcomes = set()
    for i in range(2000):
        pose = base.copy()
        pose[:3] += rng.normal(scale=0.1, size=3)
        q = rng.normal(size=4)
        pose[3:] = q / np.linalg.norm(q) * (1.0 + rng.choice([0.0, 0.01, 0.0499999999999, 0.2]))
        if rng.uniform() < 0.05:
            pose[rng.integers(7)] = rng.choice([np.nan, np.inf])
        now = 0.01 * i
        stamp = now - rng.choice([0.0, 0.1, 0.6, -0.1])
        da = a.check(pose, stamp, now, now + 1.0)
        db = b.check_values(pose.tolist(), stamp, now, now + 1.0)
        assert (da.accepted, da.reason) == (db.accepted, db.reason)
        if da.accepted:
            np.testing.assert_array_equal(da.pose, db.pose)
        outcomes.add(da.reason.split(":")[0])
        assert (a.last_time, a.last_arrival, a.rejected) == (b.last_time, b.last_arrival, b.rejected)
    assert {"", "stale", "future", "unnormalised", "non-finite", "jump"} <= outcomes, outcomes

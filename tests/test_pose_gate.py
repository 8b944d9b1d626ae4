import numpy as np

from emp_core.pose_gate import PoseGate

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
    assert g.check(P0, 0.2, 0.2).accepted       # back to normal
    results = [g.check(far, 0.3 + 0.1 * i, 0.3 + 0.1 * i).accepted for i in range(3)]
    assert results == [False, False, True]       # confirmed by 3 consistent poses
    assert np.allclose(g.last, far)

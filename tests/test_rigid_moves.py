"""A segment whose constraints all moved by one rigid motion is served its last morph moved by
it (issue 19): the equivariance it rests on, the checks that refuse it, and SegmentAdapters."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pinocchio")  # the pick and place's start pose (benchmarks.pick_and_place)

from benchmarks.pick_and_place import BOX, learn, ood_layout  # noqa: E402
from emp_core.adapt.report import AdaptationReport, AdaptationResult  # noqa: E402
from emp_core.adapt.rigid import RigidMotion, move_policy  # noqa: E402
from emp_core.ds.certificate import certify  # noqa: E402
from emp_core.geometry.poses import compose_poses  # noqa: E402
from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec  # noqa: E402
from emp_core.tasks.remorph import common_motion  # noqa: E402
from emp_core.tasks.sequencer import SegmentAdapters  # noqa: E402

pytestmark = pytest.mark.timeout(300)

IN_BOX = (2, 5)  # the pick and place's segments in the box's frame alone


@pytest.fixture(scope="module")
def task():
    segments, _, nominal, start = learn(seed=0)
    layout = ood_layout(np.random.default_rng(3), nominal)
    return segments, nominal, start, layout


def _turned(pose, rotvec, dx=(0.0, 0.0, 0.0)):
    out = np.array(pose, dtype=float)
    out[:3] += dx
    q = quat_multiply(quaternion_from_rotvec(rotvec), out[3:])
    out[3:] = q / np.linalg.norm(q)
    return out


def _max_rel(a, b, keys=None) -> float:
    xa, xb = a.to_arrays(), b.to_arrays()
    worst = 0.0
    for k in keys or [k for k in xa if k != "header"]:
        u, v = np.asarray(xa[k], dtype=float), np.asarray(xb[k], dtype=float)
        assert u.shape == v.shape, k
        worst = max(worst, float(np.max(np.abs(u - v)) / max(1.0, float(np.max(np.abs(v))))))
    return worst


def _same_policy(a, b) -> bool:
    xa, xb = a.to_arrays(), b.to_arrays()
    return all(np.array_equal(xa[k], xb[k]) for k in xa if k != "header")


# ---------------------------------------------------------------------- the motion


def test_common_motion_of_input_tuples():
    rng = np.random.default_rng(0)

    def pose():
        q = rng.normal(size=4)
        return np.concatenate([rng.uniform(-0.5, 0.5, 3), q / np.linalg.norm(q)])

    a, b = pose(), pose()
    T = RigidMotion.between(pose(), pose())
    ta, tb = T.apply(a), T.apply(b)
    got = common_motion((a, b), (ta, tb))
    assert got is not None
    np.testing.assert_allclose(got.R, T.R, atol=1e-12)
    np.testing.assert_allclose(got.t, T.t, atol=1e-12)
    assert common_motion((a, "box", None), (ta, "box", None)) is not None
    # a sign-flipped quaternion is the same orientation
    assert common_motion((a, b), (ta, np.concatenate([tb[:3], -tb[3:]]))) is not None
    # b moved otherwise (1 um, or a turn of 1e-6 rad): not one motion
    off = tb.copy()
    off[0] += 1e-6
    assert common_motion((a, b), (ta, off)) is None
    assert common_motion((a, b), (ta, _turned(tb, [0.0, 0.0, 1e-6]))) is None
    # the tolerance resolves nanoradians (an angle by atan2, not acos of a dot product)
    assert T.takes(a, ta, (1e-9, 1e-9))
    assert T.takes(a, _turned(ta, [0.0, 5e-10, 0.0]), (1e-9, 1e-9))
    assert not T.takes(a, _turned(ta, [0.0, 3e-9, 0.0]), (1e-9, 1e-9))
    # nothing to move, mismatched or malformed entries
    assert common_motion(("box",), ("box",)) is None
    assert common_motion((a, "box"), (ta, "cube")) is None
    assert common_motion((a, None), (ta, tb)) is None
    assert common_motion((a,), (ta, tb)) is None
    assert common_motion(None, (ta,)) is None
    for bad in (np.full(7, np.nan), np.zeros(7), np.zeros(6), ()):
        assert common_motion((a,), (bad,)) is None
        assert common_motion((bad,), (a,)) is None


# ---------------------------------------------------------------------- one adapter


@pytest.mark.parametrize("k", IN_BOX)
def test_a_moved_morph_is_the_morph_at_the_moved_constraints(task, k):
    """adapt_moved(morph at layout, T) against a fresh morph at the box moved by T: A and P
    to the solver's tolerance, everything else to rounding; the report's fields agree."""
    segments, nominal, _, layout = task
    rng = np.random.default_rng(k)
    base_ad = segments[k].make_adapter("emp")
    base = base_ad.adapt(layout)
    assert base.report.ok and base.report.joint_positions.shape == (
        segments[k].policy.n_components - 1, 3
    )
    for _ in range(3):
        poses = dict(layout)
        poses[BOX] = ood_layout(rng, nominal)[BOX]
        motion = RigidMotion.between(layout[BOX], poses[BOX])
        moved = base_ad.adapt_moved(base, motion, poses)
        ref = segments[k].make_adapter("emp").adapt(poses)
        assert moved.report.ok, moved.report.reason
        assert ref.report.ok
        assert _max_rel(moved.policy, ref.policy, ["pos_A", "pos_P", "ori_A", "ori_P"]) < 1e-7
        others = [n for n in moved.policy.to_arrays() if n not in
                  ("header", "pos_A", "pos_P", "ori_A", "ori_P")]  # fmt: skip
        assert _max_rel(moved.policy, ref.policy, others) < 1e-12
        assert base_ad.current_policy is moved.policy
        r, m = ref.report, moved.report
        np.testing.assert_allclose(m.target_pose, r.target_pose, atol=1e-12)
        np.testing.assert_allclose(m.start_pose, r.start_pose, atol=1e-12)
        np.testing.assert_allclose(m.joint_positions, r.joint_positions, atol=1e-12)
        np.testing.assert_allclose(m.joint_displacement, r.joint_displacement, atol=1e-12)
        np.testing.assert_allclose(m.elastic_displacement, r.elastic_displacement, atol=1e-12)
        np.testing.assert_allclose(
            m.orientation_joint_displacement, r.orientation_joint_displacement, atol=1e-9
        )
        assert m.shape_error == pytest.approx(r.shape_error, abs=1e-12)
        assert m.target_error[0] < 1e-12 and m.target_error[1] < 1e-7
        assert m.certificate is not None and m.certificate.ok
        assert set(m.stage_latency_s) == {"validate", "rigid_motion", "certify"}
        # the moved policy's own certificate (not the base's): its LMIs are the base's
        np.testing.assert_allclose(
            m.certificate.position_lmi, base.report.certificate.position_lmi, rtol=1e-9
        )


def test_move_policy_conjugates_the_ds(task):
    """f'(T x) = R f(x) for the position DS and the angular velocity; the rigid baseline's
    transform (move_policy about the attractor) is unchanged."""
    segments, _, _, _ = task
    pol = segments[1].policy
    T = RigidMotion.between(
        np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
        np.concatenate([[0.05, -0.1, 0.02], quaternion_from_rotvec([0.1, -0.2, 0.4])]),
    )
    moved = move_policy(pol, T)
    assert certify(moved).ok
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = pol.position.attractor + rng.normal(0.0, 0.1, 3)
        np.testing.assert_allclose(
            moved.position.velocity(T.R @ x + T.t), T.R @ pol.position.velocity(x), atol=1e-12
        )


@pytest.mark.parametrize("what", ["other motion", "not ok", "no joints", "outside"])
def test_adapt_moved_refuses_what_is_not_a_moved_morph(task, what):
    segments, nominal, _, layout = task
    ad = segments[2].make_adapter("emp")
    base = ad.adapt(layout)
    current = ad.current_policy
    poses = dict(layout)
    poses[BOX] = _turned(layout[BOX], [0.0, 0.0, 0.3], [0.03, 0.02, 0.0])
    motion = RigidMotion.between(layout[BOX], poses[BOX])
    if what == "other motion":  # the box turned about another point than the motion says
        motion = RigidMotion.between(layout[BOX], _turned(poses[BOX], [0.0, 0.0, 0.0], [1e-4] * 3))
    elif what == "not ok":
        base = AdaptationResult(base.policy, AdaptationReport(ok=False, reason="failed"))
    elif what == "no joints":
        base = AdaptationResult(
            base.policy, AdaptationReport(ok=True, target_pose=base.report.target_pose)
        )
    else:  # the box 3 m away: the target leaves the workspace
        poses[BOX] = layout[BOX].copy()
        poses[BOX][0] += 3.0
        motion = RigidMotion.between(layout[BOX], poses[BOX])
    res = ad.adapt_moved(base, motion, poses)
    assert not res.report.ok and res.report.reason
    assert res.policy is current and ad.current_policy is current
    if what == "outside":
        assert "workspace" in res.report.reason


# ---------------------------------------------------------------------- SegmentAdapters


def test_segments_move_from_their_last_morph_not_from_the_last_move(task):
    """Two box moves in a row: the second moved policy is the FIRST update's morph moved by
    the whole motion (bit for bit), so nothing accumulates; a later real morph becomes the
    new base."""
    segments, _, start, layout = task
    ads = SegmentAdapters([s.make_adapter("emp") for s in segments], segments)
    first = ads.adapt(layout, start)
    p1 = dict(layout)
    p1[BOX] = _turned(layout[BOX], [0.0, 0.0, 0.2], [0.02, 0.01, 0.0])
    p2 = dict(layout)
    p2[BOX] = _turned(layout[BOX], [0.0, 0.0, -0.15], [-0.01, 0.03, 0.0])
    r1 = ads.adapt(p1, start)
    r2 = ads.adapt(p2, start)
    for r in (r1, r2):
        assert tuple(k for k, v in sorted(r.items()) if v.moved) == IN_BOX
        assert all(v.report.ok for v in r.values())
    for k in IN_BOX:
        ad = segments[k].make_adapter("emp")
        base = ad.adapt(layout)
        assert _same_policy(base.policy, first[k].policy)
        again = ad.adapt_moved(base, RigidMotion.between(layout[BOX], p2[BOX]), p2)
        assert _same_policy(again.policy, r2[k].policy), k
    # segment 2's start and segment 1's goal: one pose of the box
    np.testing.assert_allclose(
        r2[1].policy.attractor_pose[:3], r2[2].report.start_pose[:3], atol=1e-12
    )
    np.testing.assert_allclose(
        r2[2].policy.attractor_pose[:3],
        compose_poses(p2[BOX], segments[2].task.end.keypose)[:3],
        atol=1e-12,
    )


class _RefusingMoves:
    """A real adapter whose rigid moves always fail (as a failed certificate would)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.moves = 0

    def adapt(self, object_poses, robot_pose=None):
        return self.inner.adapt(object_poses, robot_pose)

    def adapt_moved(self, base, motion, object_poses, robot_pose=None):
        self.moves += 1
        return AdaptationResult(base.policy, AdaptationReport(ok=False, reason="refused"))

    @property
    def current_policy(self):
        return self.inner.current_policy


@pytest.mark.parametrize("how", ["refused", "off"])
def test_a_refused_or_disabled_move_falls_back_to_the_morph(task, how):
    segments, _, start, layout = task
    ref = SegmentAdapters([s.make_adapter("emp") for s in segments], segments, min_change=None)
    if how == "refused":
        wrapped = [_RefusingMoves(s.make_adapter("emp")) for s in segments]
        ads = SegmentAdapters(wrapped, segments)
    else:
        ads = SegmentAdapters(
            [s.make_adapter("emp") for s in segments], segments, rigid_moves=False
        )
    ads.adapt(layout, start)
    ref.adapt(layout, start)
    moved = dict(layout)
    moved[BOX] = _turned(layout[BOX], [0.0, 0.0, 0.2], [0.02, 0.0, 0.0])
    a, b = ads.adapt(moved, start), ref.adapt(moved, start)
    assert not any(r.moved for r in a.values())
    assert tuple(k for k, r in sorted(a.items()) if not r.reused) == (1, 2, 3, 4, 5)
    assert all(_same_policy(a[k].policy, b[k].policy) for k in a)
    if how == "refused":
        assert [w.moves for w in wrapped] == [0, 0, 1, 0, 0, 1]


def test_the_rigid_baseline_moves_too(task):
    segments, _, start, layout = task
    ads = SegmentAdapters([s.make_adapter("baseline") for s in segments], segments)
    ads.adapt(layout, start)
    moved = dict(layout)
    moved[BOX] = _turned(layout[BOX], [0.0, 0.0, 0.25], [0.0, 0.03, 0.0])
    res = ads.adapt(moved, start)
    assert tuple(k for k, r in sorted(res.items()) if r.moved) == IN_BOX
    for k in IN_BOX:
        ref = segments[k].make_adapter("baseline").adapt(moved)
        assert res[k].report.ok and _max_rel(res[k].policy, ref.policy) < 1e-12

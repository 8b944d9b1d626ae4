"""Re-morphing only the segments whose inputs changed (issue 19): the decision, equality with an
unconditional re-morph, the reused-segment report, the chain, failures, object symmetries."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("pinocchio")  # the pick and place's start pose (benchmarks.pick_and_place)

from benchmarks.pick_and_place import BOX, learn, ood_layout  # noqa: E402
from emp_core.adapt.report import AdaptationReport, AdaptationResult  # noqa: E402
from emp_core.control.policy_serving import ObjectSymmetries  # noqa: E402
from emp_core.control.task_adapter import make_task_adapter  # noqa: E402
from emp_core.exceptions import InvalidInputError  # noqa: E402
from emp_core.geometry.poses import compose_poses  # noqa: E402
from emp_core.geometry.rotations import (  # noqa: E402
    quat_multiply,
    quaternion_distance,
    quaternion_from_rotvec,
)
from emp_core.tasks.remorph import (  # noqa: E402
    DEFAULT_MIN_CHANGE,
    PoseSnapper,
    check_min_change,
    same_inputs,
)
from emp_core.tasks.sequencer import (  # noqa: E402
    CachedSegmentResults,
    SegmentAdapters,
    TaskSequencer,
)
from emp_core.tasks.taskfile import (  # noqa: E402
    TaskBundle,
    save_task_file,
    segment_adapters_from_task_file,
)

pytestmark = pytest.mark.timeout(300)

TOL_M, TOL_RAD = DEFAULT_MIN_CHANGE
ALL = (0, 1, 2, 3, 4, 5)
# which segments depend on what (robot -> cube_a -> box -> box -> cube_b -> box -> box)
USES = {"cube_a": (0, 1), "cube_b": (3, 4), BOX: (1, 2, 3, 4, 5), "robot": (0,)}


@pytest.fixture(scope="module")
def task():
    segments, _, nominal, start = learn(seed=0)
    layout = ood_layout(np.random.default_rng(3), nominal)
    return segments, nominal, start, layout


def _adapters(segments, **kw):
    return SegmentAdapters([s.make_adapter("emp") for s in segments], segments, **kw)


def _same_policy(a, b) -> bool:
    """Every array bit for bit (the header aside: its meta counts the adapter's morphs)."""
    xa, xb = a.to_arrays(), b.to_arrays()
    return all(np.array_equal(xa[k], xb[k]) for k in xa if k != "header")


def _close_policy(a, b, rtol: float = 1e-7) -> bool:
    """Equal to the solver's tolerance: A and P within ``rtol`` of the largest entry, every
    other array (means, covariances, priors, attractors) within 1e-12 of it."""
    xa, xb = a.to_arrays(), b.to_arrays()
    for k in xa:
        if k == "header":
            continue
        u, v = np.asarray(xa[k], dtype=float), np.asarray(xb[k], dtype=float)
        tol = rtol if k.endswith(("_A", "_P")) else 1e-12
        if u.shape != v.shape or np.max(np.abs(u - v)) > tol * max(1.0, np.max(np.abs(v))):
            return False
    return True


def _turned(pose, rotvec, dx=(0.0, 0.0, 0.0)):
    out = np.array(pose, dtype=float)
    out[:3] += dx
    q = quat_multiply(quaternion_from_rotvec(rotvec), out[3:])
    out[3:] = q / np.linalg.norm(q)
    return out


def _split(res):
    """(re-morphed or moved, reused) segment indices."""
    return (
        tuple(k for k, r in sorted(res.items()) if not r.reused),
        tuple(k for k, r in sorted(res.items()) if r.reused),
    )


def _moved(res):
    return tuple(k for k, r in sorted(res.items()) if r.moved)


# ---------------------------------------------------------------------- the decision, pure


def test_snapper_keeps_a_pose_until_it_moved_min_change_from_it():
    snap = PoseSnapper((1e-3, 0.01))
    p0 = np.array([0.4, 0.1, 0.02, 0.0, 0.0, 0.0, 1.0])
    kept = snap.snap("a", p0)
    np.testing.assert_array_equal(kept, p0)
    assert not kept.flags.writeable
    # small moves keep the first pose -- measured from it, not from the previous measurement
    for dx in (4e-4, 8e-4, 9.9e-4):
        assert snap.snap("a", p0 + [dx, 0, 0, 0, 0, 0, 0]) is kept
    moved = snap.snap("a", p0 + [1e-3, 0, 0, 0, 0, 0, 0])
    assert moved is not kept and moved[0] == pytest.approx(0.401)
    # a turn at the threshold counts, below it does not; q and -q are the same rotation
    assert snap.snap("a", _turned(moved, [0.0, 0.0, 0.009])) is moved
    flipped = moved.copy()
    flipped[3:] *= -1.0
    assert snap.snap("a", flipped) is moved
    turned = snap.snap("a", _turned(moved, [0.0, 0.0, 0.0101]))
    assert turned is not moved
    # a malformed pose is passed on as given (the adapter reports it) and forgets the kept one
    bad = np.full(7, np.nan)
    assert snap.snap("a", bad) is bad
    assert snap.snap("a", [1.0, 2.0]) == [1.0, 2.0]
    again = snap.snap("a", turned)
    assert again is not turned and np.array_equal(again, turned)
    # the caller's array is not changed or shared
    src = p0.copy()
    out = snap.snap("b", src)
    src[0] = 9.0
    assert out[0] == pytest.approx(0.4)


def test_same_inputs_and_min_change_checks():
    a = np.arange(7.0)
    assert same_inputs((a, None, "x"), (a.copy(), None, "x"))
    assert not same_inputs((a,), (a + 1e-15 * (a == 0),))  # bit for bit
    assert not same_inputs((a,), (a, a))
    assert not same_inputs(((),), ((),))  # a missing object never compares equal
    assert not same_inputs((np.full(7, np.nan),), (np.full(7, np.nan),))
    assert not same_inputs(None, (a,))
    assert check_min_change(None) is None
    assert check_min_change((0, 0)) == (0.0, 0.0)
    for bad in ((-1e-3, 0.1), (1e-3,), (np.nan, 0.1), "1 mm"):
        with pytest.raises(InvalidInputError, match="min_change"):
            check_min_change(bad)
    with pytest.raises(InvalidInputError, match="min_change"):
        SegmentAdapters([SimpleNamespace(adapt=lambda *a, **k: None)], min_change=(1.0, -1.0))


# ---------------------------------------------------------------------- against today's


def test_only_the_segments_of_what_moved_are_remorphed_and_equal_todays(task):
    """Each update moves one input; the served policies equal those of an unconditional
    re-morph (``min_change=None``) after every update: bit for bit, but for the segments in
    the box's frame alone (2 and 5), which a box move moves rigidly (to the solver's
    tolerance)."""
    segments, nominal, start, layout = task
    reuse, ref = _adapters(segments), _adapters(segments, min_change=None)
    rng = np.random.default_rng(11)
    poses, robot = {k: v.copy() for k, v in layout.items()}, start.copy()
    updates = [("first", ALL)]
    for name in ("cube_a", "cube_b", BOX, "robot", "cube_a"):
        updates.append((name, tuple(sorted(USES[name]))))
    served_moved: set[int] = set()
    for name, expected in updates:
        if name == "robot":
            robot = _turned(robot, [0.0, 0.1, 0.0], [0.03, -0.02, 0.01])
        elif name != "first":
            poses[name] = ood_layout(rng, nominal)[name]
        a = reuse.adapt(poses, robot, first_segment=0)
        b = ref.adapt(poses, robot, first_segment=0)
        remorphed, reused = _split(a)
        assert remorphed == expected, name
        assert reused == tuple(k for k in ALL if k not in expected)
        assert all(r.report.ok for r in a.values()), [r.report.reason for r in a.values()]
        assert _split(b) == (ALL, ())  # the reference re-morphs everything, always
        assert _moved(b) == ()
        assert _moved(a) == ((2, 5) if name == BOX else ())
        # served moved (now or since): to the tolerance; morphed: bit for bit
        served_moved = {k for k in served_moved | set(_moved(a)) if k not in remorphed
                        or a[k].moved}  # fmt: skip
        for k in ALL:
            same = _close_policy if k in served_moved else _same_policy
            assert same(a[k].policy, b[k].policy), (name, k)
        # a reused entry is the served policy itself, with the report of its morph
        for k in reused:
            assert a[k].report.ok and a[k].report.certificate is not None
    # nothing moved: nothing is re-morphed; exactly the same poses re-morph nothing either
    a = reuse.adapt(poses, robot, first_segment=0)
    assert _split(a) == ((), ALL)
    # the remaining segments only: segment 3 active (its start is in the box frame)
    poses[BOX] = _turned(poses[BOX], [0.0, 0.0, 0.2], [0.02, 0.0, 0.0])
    a = reuse.adapt(poses, robot, first_segment=3)
    b = ref.adapt(poses, robot, first_segment=3)
    assert sorted(a) == [3, 4, 5] and _split(a) == ((3, 4, 5), ()) and _moved(a) == (5,)
    assert all(_same_policy(a[k].policy, b[k].policy) for k in (3, 4))
    assert _close_policy(a[5].policy, b[5].policy)


@pytest.mark.parametrize("rigid_moves", [False, True])
def test_every_input_changed_gives_todays_policies(task, rigid_moves):
    """Bit for bit without rigid moves; with them, segments 2 and 5 (the box's frame alone)
    are their first morph moved with the box, equal to today's to the solver's tolerance."""
    segments, nominal, start, layout = task
    reuse = _adapters(segments, rigid_moves=rigid_moves)
    reuse.adapt(layout, start)
    rng = np.random.default_rng(5)
    moved = ood_layout(rng, nominal)
    robot = _turned(start, [0.05, 0.0, 0.1], [0.02, 0.02, -0.01])
    a = reuse.adapt(moved, robot)
    assert _split(a) == (ALL, ())
    assert _moved(a) == ((2, 5) if rigid_moves else ())
    # today's: every segment morphed by a fresh adapter, chained by the previous attractor
    fresh = [s.make_adapter("emp") for s in segments]
    for k, (seg, ad) in enumerate(zip(segments, fresh, strict=True)):
        rp = robot if seg.task.start.type == "robot" else None
        res = ad.adapt(moved, robot_pose=rp)
        assert res.report.ok, res.report.reason
        same = _close_policy if a[k].moved else _same_policy
        assert same(a[k].policy, res.policy), k


def test_min_change_none_remorphs_every_segment_every_time(task):
    segments, _, start, layout = task
    ads = _adapters(segments, min_change=None)
    for _ in range(2):
        res = ads.adapt(layout, start, first_segment=2)
        assert _split(res) == ((2, 3, 4, 5), ())
    # (0, 0): only bit-identical inputs are reused
    exact = _adapters(segments, min_change=(0.0, 0.0))
    exact.adapt(layout, start, first_segment=4)
    nudged = {k: v.copy() for k, v in layout.items()}
    nudged[BOX][0] += 1e-9
    assert _split(exact.adapt(layout, start, first_segment=4)) == ((), (4, 5))
    assert _split(exact.adapt(nudged, start, first_segment=4)) == ((4, 5), ())


# ---------------------------------------------------------------------- the chain


def test_the_chain_reads_one_kept_pose_of_each_object(task):
    """A sub-threshold box move next to a real cube_a move: segment 1 (cube_a -> box) is
    re-morphed with the KEPT box pose, the one segment 2 (box -> box, reused) starts from, so
    segment 1's goal is segment 2's start; the goal at the newest box pose is within the bound
    of the module docstring."""
    segments, nominal, start, layout = task
    ads = _adapters(segments)
    ads.adapt(layout, start)
    poses = {k: v.copy() for k, v in layout.items()}
    poses["cube_a"] = _turned(poses["cube_a"], [0.0, 0.0, 0.3], [0.04, 0.02, 0.0])
    poses[BOX] = _turned(poses[BOX], [0.0, 0.0, 0.6 * TOL_RAD], [0.6 * TOL_M, 0.0, 0.0])
    res = ads.adapt(poses, start)
    assert _split(res) == ((0, 1), (2, 3, 4, 5))
    goal1 = np.asarray(res[1].policy.attractor_pose)
    kept_goal1 = compose_poses(layout[BOX], segments[1].task.end.keypose)
    assert np.linalg.norm(goal1[:3] - kept_goal1[:3]) < 1e-12
    start2 = np.asarray(res[2].report.start_pose)
    kept_start2 = compose_poses(layout[BOX], segments[2].task.start.keypose)
    assert np.linalg.norm(start2[:3] - kept_start2[:3]) < 1e-12
    assert np.linalg.norm(goal1[:3] - start2[:3]) < 2e-3  # the demo's shared boundary frame
    # the served goals stay within 1 mm + r * 0.5 deg of those at the newest box pose
    for k in (1, 2, 3, 4, 5):
        att = np.asarray(res[k].policy.attractor_pose)
        if segments[k].task.end.object != BOX:
            continue
        new_goal = compose_poses(poses[BOX], segments[k].task.end.keypose)
        r = np.linalg.norm(segments[k].task.end.keypose[:3])
        assert np.linalg.norm(att[:3] - new_goal[:3]) <= TOL_M + r * TOL_RAD + 1e-9
        assert quaternion_distance(att[3:], new_goal[3:]) <= TOL_RAD
    # the box keeps drifting: measured from the kept pose, 1.2 x the threshold re-morphs all
    # that use it, every one of them from the same (new) box pose
    poses[BOX] = _turned(layout[BOX], [0.0, 0.0, 0.0], [1.2 * TOL_M, 0.0, 0.0])
    res = ads.adapt(poses, start)
    assert _split(res) == ((1, 2, 3, 4, 5), (0,))
    for k in (1, 2, 4, 5):
        goal = compose_poses(poses[BOX], segments[k].task.end.keypose)
        np.testing.assert_allclose(res[k].policy.attractor_pose[:3], goal[:3], atol=1e-9)


def test_a_robot_start_after_the_first_follows_the_previous_served_goal(task):
    """Without tasks every segment depends on every object; a robot-start segment to come
    starts at the previous segment's served attractor, reused or not."""
    segments, _, start, layout = task

    class Recording:
        def __init__(self, inner):
            self.inner, self.robot_poses = inner, []
            self.current_policy = inner.current_policy

        def adapt(self, object_poses, robot_pose=None):
            self.robot_poses.append(None if robot_pose is None else np.array(robot_pose))
            return self.inner.adapt(object_poses, robot_pose=robot_pose)

    # segments 1 and 2 as "robot start" segments: task=None path (SimpleNamespace segments)
    segs = [SimpleNamespace(task=SimpleNamespace(start=SimpleNamespace(type=t), objects=o))
            for t, o in (("robot", ("cube_a",)), ("robot", ("cube_a", BOX)))]  # fmt: skip
    ads = [Recording(segments[0].make_adapter("emp")), Recording(segments[1].make_adapter("emp"))]
    sa = SegmentAdapters(ads, segs)
    res = sa.adapt(layout, start)
    np.testing.assert_array_equal(ads[1].robot_poses[-1], res[0].policy.attractor_pose)
    moved = {k: v.copy() for k, v in layout.items()}
    moved[BOX] = _turned(moved[BOX], [0.0, 0.0, 0.1], [0.02, 0.0, 0.0])
    res = sa.adapt(moved, start)
    assert _split(res) == ((1,), (0,))  # segment 0 reused: segment 1's start did not move
    np.testing.assert_array_equal(ads[1].robot_poses[-1], res[0].policy.attractor_pose)
    assert len(ads[0].robot_poses) == 1
    # no tasks at all: every object passed counts, and so do the names
    plain = SegmentAdapters([segments[2].make_adapter("emp")])
    assert _split(plain.adapt(layout)) == ((0,), ())
    assert _split(plain.adapt(layout)) == ((), (0,))
    assert _split(plain.adapt({**layout, "other": layout[BOX]})) == ((0,), ())
    moved_a = {**layout, "other": layout[BOX], "cube_a": moved[BOX]}
    assert _split(plain.adapt(moved_a)) == ((0,), ())


# ---------------------------------------------------------------------- failures, the report


class _FailOnDemand:
    """An adapter whose morphs fail while ``fail`` is set (reporting or raising)."""

    def __init__(self, inner):
        self.inner, self.fail, self.calls = inner, None, 0

    @property
    def current_policy(self):
        return self.inner.current_policy

    def adapt(self, object_poses, robot_pose=None):
        self.calls += 1
        if self.fail == "raise":
            raise RuntimeError("solver exploded")
        if self.fail == "report":
            return AdaptationResult(
                self.inner.current_policy, AdaptationReport(ok=False, reason="certificate failed")
            )
        return self.inner.adapt(object_poses, robot_pose=robot_pose)


@pytest.mark.parametrize("how", ["report", "raise"])
def test_a_failed_segment_keeps_its_policy_and_is_tried_again(task, how):
    segments, nominal, start, layout = task
    adapters = [s.make_adapter("emp") for s in segments]
    flaky = _FailOnDemand(adapters[4])
    adapters[4] = flaky
    seq = TaskSequencer(adapters, segments)
    res = seq.adapt(layout, start)
    assert res.report.ok and res.report.adapted == ALL and res.report.reused == ()
    before = seq.policies
    moved = {k: v.copy() for k, v in layout.items()}
    moved["cube_b"] = ood_layout(np.random.default_rng(8), nominal)["cube_b"]
    flaky.fail = how
    for _ in range(2):  # the same poses again: segment 4 is morphed again, not reused
        calls = flaky.calls
        res = seq.adapt(moved, start)
        rep = res.report
        assert not rep.ok and rep.failed == (4,) and "segment 4" in rep.reason
        assert flaky.calls == calls + 1
        assert seq.policies[4] is before[4]  # served: its last certified policy
        assert rep.adapted in ((3,), ()) and set(rep.adapted + rep.reused) == {0, 1, 2, 3, 5}
        assert seq.policies[3] is not before[3]
        assert all(seq.policies[k] is before[k] for k in (0, 1, 2, 5))
    flaky.fail = None
    res = seq.adapt(moved, start)
    assert res.report.ok and res.report.adapted == (4,) and res.report.reused == (0, 1, 2, 3, 5)
    goal = compose_poses(moved["cube_b"], segments[3].task.end.keypose)
    np.testing.assert_allclose(seq.policies[3].attractor_pose[:3], goal[:3], atol=1e-9)


def test_sequencer_report_partitions_the_remaining_segments(task):
    segments, _, start, layout = task
    seq = TaskSequencer([s.make_adapter("emp") for s in segments], segments, dwell_s=0.0)
    first = seq.adapt(layout, start)
    assert first.report.adapted == ALL and first.report.reused == () and first.report.failed == ()
    policies = seq.policies
    # segment 0 done: 1 .. 5 remain
    assert seq.step(np.asarray(policies[0].attractor_pose), 0.0).switched
    moved = {k: v.copy() for k, v in layout.items()}
    moved["cube_b"] = _turned(moved["cube_b"], [0.0, 0.0, 0.2], [0.0, 0.03, 0.0])
    moved["cube_a"] = _turned(moved["cube_a"], [0.0, 0.0, 0.2], [0.0, 0.03, 0.0])
    res = seq.adapt(moved)
    rep = res.report
    assert rep.ok and rep.active_segment == 1
    assert rep.adapted == (1, 3, 4) and rep.reused == (2, 5) and rep.failed == ()
    assert seq.policies[0] is policies[0]  # finished: left alone (cube_a moved too)
    assert all(seq.policies[k] is policies[k] for k in (2, 5))
    assert all(seq.policies[k] is not policies[k] for k in (1, 3, 4))
    assert res.policy is seq.current_policy is seq.policies[1]
    assert rep.certificate is not None and rep.certificate.ok
    # nothing moved: every remaining segment reused; the active one's certificate is reported
    res = seq.adapt(moved)
    assert res.report.adapted == () and res.report.reused == (1, 2, 3, 4, 5)
    assert res.report.certificate is rep.certificate
    assert all(seq.policies[k] is res.policies[k] for k in range(6))


# ---------------------------------------------------------------------- symmetries, wiring


def test_a_symmetric_equivalent_of_a_cube_pose_remorphs_nothing(task):
    """The policy node maps cube poses to the equivalent nearest the demonstration's
    (ObjectSymmetries) before they reach the sequencer: a cube measured tipped onto another
    face gives the same canonical pose, and nothing is re-morphed; a real turn is."""
    segments, nominal, start, layout = task
    bundle = TaskBundle(tuple(segments))
    sym = ObjectSymmetries("", bundle.object_names, nominal, np.deg2rad(10.0),
                           task_groups=bundle.symmetries)  # fmt: skip
    assert sym.groups == {"cube_a": "cube", "cube_b": "cube"}
    ads = _adapters(segments)

    def mapped(poses):
        return {k: sym.map(k, v)[0] for k, v in poses.items()}

    ads.adapt(mapped(layout), start)
    tipped = {k: v.copy() for k, v in layout.items()}
    # cube_a on another face (90 deg about its x axis) and a quarter turn of cube_b, with noise
    tipped["cube_a"][3:] = quat_multiply(layout["cube_a"][3:], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    tipped["cube_b"][3:] = quat_multiply(layout["cube_b"][3:], [0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    tipped["cube_b"] = _turned(tipped["cube_b"], [0.0, 1e-3, 0.0], [2e-4, 0.0, 0.0])
    res = ads.adapt(mapped(tipped), start)
    assert _split(res) == ((), ALL)
    turned = {k: v.copy() for k, v in tipped.items()}
    turned["cube_a"] = _turned(turned["cube_a"], [0.0, 0.0, np.deg2rad(12.0)])
    res = ads.adapt(mapped(turned), start)
    assert _split(res) == ((0, 1), (2, 3, 4, 5))


def test_task_file_and_node_wiring_pass_min_change(task, tmp_path):
    segments, _, start, layout = task
    path = save_task_file(tmp_path / "pp.npz", segments, name="pp")
    off = segment_adapters_from_task_file(path, "emp", min_change=None)
    assert off.min_change is None
    assert segment_adapters_from_task_file(path, "emp").min_change == DEFAULT_MIN_CHANGE
    bundle = TaskBundle(tuple(segments))
    served = make_task_adapter(path, bundle, "emp", in_process=True, position_tol=0.01,
                               orientation_tol=0.087, dwell_s=0.5, min_change=(2e-3, 0.01))  # fmt: skip
    assert served.sequencer is not None
    served.sequencer.adapt(layout, start)
    moved = {k: v.copy() for k, v in layout.items()}
    moved["cube_a"][0] += 1.5e-3  # below this sequencer's 2 mm
    assert served.sequencer.adapt(moved, start).report.reused == ALL


def test_reused_segments_are_not_sent_back_and_are_filled_in(task):
    """send_reused=False leaves the reused entries empty (what a child process pickles); the
    calling side's CachedSegmentResults fills them in from what it received, and asks again
    in full for a reused segment it never received."""
    segments, nominal, start, layout = task
    remote = _adapters(segments)
    calls: list[bool] = []

    class Spy:  # the remote side as a ProcessAdapter forwards it (keyword arguments)
        def adapt(self, poses, robot_pose=None, **kw):
            calls.append(kw.get("send_reused", True))
            return remote.adapt(poses, robot_pose, **kw)

    near = CachedSegmentResults(Spy(), len(segments))
    first = near.adapt(layout, start)
    assert _split(first) == (ALL, ()) and calls == [False]
    moved = {k: v.copy() for k, v in layout.items()}
    moved["cube_b"] = ood_layout(np.random.default_rng(8), nominal)["cube_b"]
    raw = remote.adapt(moved, start, send_reused=False)
    assert [k for k, r in raw.items() if r.policy is None] == [0, 1, 2, 5]
    assert all(raw[k].reused and raw[k].report is None for k in (0, 1, 2, 5))
    # cube_b's new morphs (3, 4) went out through `raw`, not through `near`: the remote
    # reuses them, near holds older ones of 3 and 4 (other served_ids) and asks in full
    again = near.adapt(moved, start)
    assert _split(again) == ((), ALL) and calls == [False, False, True]
    assert all(again[k].policy is not None and again[k].report.ok for k in ALL)
    for k in ALL:
        assert again[k].served_id == raw[k].served_id > 0
        assert again[k].policy is remote.adapt(moved, start)[k].policy, k
    calls.clear()
    assert _split(near.adapt(moved, start)) == ((), ALL) and calls == [False]
    fresh = CachedSegmentResults(Spy(), len(segments))
    calls.clear()
    res = fresh.adapt(moved, start)  # nothing received yet, everything reused remotely
    assert calls == [False, True] and _split(res) == ((), ALL)
    assert all(res[k].policy is not None for k in ALL)


# ---------------------------------------------------------------------- the policy node


@pytest.mark.ros
@pytest.mark.parametrize(
    "reuse, remorphed, reused", [(True, "3,4", "0,1,2,5"), (False, "0,1,2,3,4,5", "")]
)
def test_policy_node_status_names_the_remorphed_and_reused_segments(
    task, tmp_path, reuse, remorphed, reused
):
    """Real policy node over DDS (adaptation in its child process): after the objects settle,
    a move of cube_b alone re-morphs segments 3 and 4, then a box move 1-5, of which 2 and 5
    moved rigidly; the status says so. With the node parameter ``segment_reuse`` false every
    segment is re-morphed at every update."""
    pytest.importorskip("rclpy")
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped

    from emp_ros.conversions import fill_pose_msg
    from emp_ros.testing import NodeProcess, TestClient, unique_domain_id, wait_until

    segments, nominal, start, layout = task
    path = save_task_file(tmp_path / "pp.npz", segments, name="pick_and_place")
    dom = unique_domain_id()
    params = {"task_file": str(path), "control_rate_hz": 50.0, "pose_max_age_s": 0.0,
              "status_rate_hz": 10.0, "segment_reuse": reuse}  # fmt: skip

    def msg(client, pose):
        m = PoseStamped()
        m.header.frame_id = "fr3_link0"
        m.header.stamp = client.node.get_clock().now().to_msg()
        fill_pose_msg(m.pose, pose)
        return m

    def values(st):
        return {kv.key: kv.value for kv in st.status[0].values}

    with (
        NodeProcess("emp_ros.policy_node", domain_id=dom, params=params) as node,
        TestClient(dom) as client,
    ):
        status = client.subscribe("/emp/status", DiagnosticArray)
        topics = ["/ee_pose"] + [f"/objects/{n}/pose" for n in layout]
        for t in topics:
            client.publisher(t, PoseStamped)
            assert client.wait_for_matched(t, timeout=30.0), node.log_tail()
        poses = {k: v.copy() for k, v in layout.items()}

        def publish_all() -> None:
            client.publish("/ee_pose", msg(client, start))
            for n, p in poses.items():
                client.publish(f"/objects/{n}/pose", msg(client, p))

        def settled() -> bool:  # every object seen, every submitted update adapted
            publish_all()
            st = status.last
            if st is None:
                return False
            v = values(st)
            return int(v["poses_accepted"]) >= 3 * len(poses) and v["adaptations"] != "0"

        assert wait_until(settled, timeout=60.0, period=0.3), node.log_tail()
        time.sleep(1.5)  # the last layout update in (the node re-morphs nothing for repeats)
        before = values(status.last)
        assert before["adaptation_failures"] == "0", before
        n0 = int(before["adaptations"])
        poses["cube_b"] = _turned(poses["cube_b"], [0.0, 0.0, 0.25], [0.03, -0.02, 0.0])

        def moved_in() -> bool:
            publish_all()
            v = values(status.last)
            return int(v["adaptations"]) > n0 and v["segments_remorphed"] == remorphed

        assert wait_until(moved_in, timeout=30.0, period=0.2), (values(status.last),
                                                                node.log_tail())  # fmt: skip
        v = values(status.last)
        assert v["segments_reused"] == reused and v["adaptation_failures"] == "0", v
        assert v["segments_moved"] == "", v
        if not reuse:
            return
        # a box move: segments 1-5 brought up to date, 2 and 5 (the box's frame alone) moved
        n1 = int(v["adaptations"])
        poses[BOX] = _turned(poses[BOX], [0.0, 0.0, -0.2], [-0.02, 0.02, 0.0])

        def box_in() -> bool:
            publish_all()
            v = values(status.last)
            return int(v["adaptations"]) > n1 and v["segments_remorphed"] == "1,2,3,4,5"

        assert wait_until(box_in, timeout=30.0, period=0.2), (values(status.last),
                                                              node.log_tail())  # fmt: skip
        v = values(status.last)
        assert v["segments_moved"] == "2,5" and v["segments_reused"] == "0", v
        assert v["adaptation_failures"] == "0", v


def test_benchmark_passes_repeat_the_same_work(task):
    """benchmarks.multistep_morph's smoke case: every pass serves the first pass's policies
    bit for bit (its ``best`` columns rely on it), the counts and the two sides' agreement."""
    from benchmarks.multistep_morph import run_scenario, scenarios

    segments, nominal, start, _ = task
    streams = scenarios(np.random.default_rng(5), nominal, start, 4)
    row = run_scenario(segments, streams["cube_a moves"], block=2, passes=2)
    assert row["passes"] == 2 and row["updates"] == 4
    assert row["deterministic_passes"]
    assert row["identical_updates"] == 4  # only cube_a moved: reuse = re-morph, bit for bit
    assert row["segments_remorphed_mean"] == 2.0 and row["segments_moved_mean"] == 0.0
    assert row["failed_segment_morphs"] == 0
    for side in ("reuse", "reference"):
        r = row[side]
        assert 0.0 < r["cpu_best_p50_ms"] <= r["cpu_best_p99_ms"] < float("inf")
        assert 0.0 < r["cpu_p50_ms"] <= r["cpu_p99_ms"] < float("inf")
    row = run_scenario(segments, streams[f"{BOX} moves"], block=3, passes=2)
    assert row["deterministic_passes"] and row["segments_moved_mean"] == 2.0

"""TaskSequencer: one-hot activation, gripper events, re-morphing of the remaining segments."""

from __future__ import annotations

import functools
from types import SimpleNamespace

import numpy as np
import pytest
from test_segmentation import _pick_and_place

from emp_core.adapt.runtime import AdaptiveServer, ProcessAdapter
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.poses import compose_poses
from emp_core.geometry.rotations import quat_multiply, quaternion_distance, quaternion_from_rotvec
from emp_core.tasks.multistep import learn_multistep_task, relevant_objects
from emp_core.tasks.sequencer import SegmentAdapters, TaskSequencer
from emp_core.tasks.taskfile import TaskBundle, save_task_file, segment_adapters_from_task_file

DT = 0.01
POS_TOL = 0.01
ORI_TOL = np.deg2rad(5.0)


@pytest.fixture(scope="module")
def task():
    demo, _, objects = _pick_and_place(seed=0)
    segments = learn_multistep_task(demo, objects)
    return demo, objects, segments


def _sequencer(segments, **kw):
    kw.setdefault("position_tol", POS_TOL)
    kw.setdefault("orientation_tol", ORI_TOL)
    return TaskSequencer([s.make_adapter("emp") for s in segments], segments, **kw)


def _integrate(pose, v, w, dt=DT):
    p = pose.copy()
    p[:3] += v * dt
    q = quat_multiply(quaternion_from_rotvec(w * dt), p[3:])
    p[3:] = q / np.linalg.norm(q)
    return p


def _run(seq, start, max_steps=8000, max_speed=0.25):
    """Closed loop of the kinematic robot on the sequencer; returns per-step logs."""
    p = np.array(start, dtype=float)
    log = []
    for i in range(max_steps):
        t = i * DT
        res = seq.step(p, t)
        log.append((t, p.copy(), res))
        if res.finished:
            break
        v, w = seq.current_policy.velocity(p)
        s = np.linalg.norm(v)
        if s > max_speed:
            v = v * max_speed / s
        p = _integrate(p, v, w)
    return log


def test_learned_segments_relevant_objects(task):
    demo, objects, segments = task
    # approach the cube, lift (the cube is in the hand: the goal is in the target frame),
    # carry to the target, retreat
    assert [s.task.end.object for s in segments] == ["cube", "target", "target", "target"]
    assert segments[0].task.start.type == "robot"
    for prev, seg in zip(segments[:-1], segments[1:], strict=True):
        assert seg.task.start.type == "object" and seg.task.start.object == prev.task.end.object
        # the start of each segment is the previous goal (the shared boundary frame)
        start = seg.task.nominal_start_pose()
        goal = prev.task.nominal_end_pose()
        assert np.linalg.norm(start[:3] - goal[:3]) < 2e-3
    assert [s.gripper_after for s in segments] == [0.0, None, 0.08, None]
    with pytest.raises(InvalidInputError, match="at least one object"):
        relevant_objects(demo, [], {})


def test_activation_order_and_gripper_events_at_completion(task):
    demo, objects, segments = task
    seq = _sequencer(segments, dwell_s=0.3)
    seq.adapt(objects, demo.poses[0])
    log = _run(seq, demo.poses[0])
    assert log[-1][2].finished, log[-1][2]
    actives = [r.active_segment for _, _, r in log]
    assert actives == sorted(actives)  # never back
    assert sorted(set(actives)) == [0, 1, 2, 3]
    events = [(t, p, e) for t, p, r in log for e in r.events]
    assert [(e.segment, e.width) for _, _, e in events] == [(0, 0.0), (2, 0.08)]
    for t, p, e in events:
        # fired exactly when the segment's goal was reached (within the tolerances)
        goal = seq.policies[e.segment].attractor_pose
        assert np.linalg.norm(p[:3] - goal[:3]) <= POS_TOL
        assert quaternion_distance(p[3:], goal[3:]) <= ORI_TOL
        assert e.t == pytest.approx(t)
    # events come only from completing steps; the dwell delays the hand-over after them
    for _, _, r in log:
        if r.events:
            assert r.switched
    t_close = events[0][0]
    t_seg1 = next(t for t, _, r in log if r.active_segment == 1)
    assert 0.3 - 1e-9 <= t_seg1 - t_close <= 0.3 + 2 * DT
    # no dwell where no gripper event fired: segment 1 -> 2 hands over in the same step
    i2 = actives.index(2)
    assert log[i2][2].switched and not log[i2][2].events and actives[i2 - 1] == 1
    # the final pose is the last goal
    p_end = log[-1][1]
    goal = seq.policies[-1].attractor_pose
    assert np.linalg.norm(p_end[:3] - goal[:3]) <= POS_TOL
    assert seq.current_policy is seq.policies[-1]


def test_tolerances(task):
    _, _, segments = task
    seq = _sequencer(segments, dwell_s=0.0)
    goal = np.asarray(seq.policies[0].attractor_pose)
    off = goal.copy()
    off[0] += 1.5 * POS_TOL  # position outside
    r = seq.step(off, 0.0)
    assert not r.switched and r.active_segment == 0
    assert r.position_error == pytest.approx(1.5 * POS_TOL, rel=1e-9)
    turned = goal.copy()
    turned[3:] = quat_multiply(quaternion_from_rotvec([0, 0, 1.5 * ORI_TOL]), goal[3:])
    r = seq.step(turned, 0.01)
    assert not r.switched and r.orientation_error == pytest.approx(1.5 * ORI_TOL, rel=1e-6)
    inside = goal.copy()
    inside[0] += 0.5 * POS_TOL
    inside[3:] = quat_multiply(quaternion_from_rotvec([0, 0, 0.5 * ORI_TOL]), goal[3:])
    r = seq.step(inside, 0.02)
    assert r.switched and r.active_segment == 1 and [e.width for e in r.events] == [0.0]
    np.testing.assert_allclose(seq.activation_pose, inside)
    # input checks
    with pytest.raises(InvalidInputError, match="position_tol"):
        _sequencer(segments, position_tol=0.0)
    with pytest.raises(InvalidInputError, match="dwell_s"):
        _sequencer(segments, dwell_s=-1.0)
    with pytest.raises(InvalidInputError, match="shape"):
        seq.step(np.zeros(6), 0.0)
    with pytest.raises(InvalidInputError, match="one segment per adapter"):
        TaskSequencer([segments[0].make_adapter("emp")], segments)
    with pytest.raises(InvalidInputError, match="first_segment"):
        SegmentAdapters([s.make_adapter("nominal") for s in segments]).adapt({}, first_segment=4)


def test_remorph_active_and_future_segments_only(task):
    demo, objects, segments = task
    seq = _sequencer(segments, dwell_s=0.0)
    nominal = seq.policies
    # finish segment 0 (the grasp)
    seq.step(np.asarray(nominal[0].attractor_pose), 0.0)
    assert seq.active_segment == 1
    moved = {k: v.copy() for k, v in objects.items()}
    moved["target"][:3] += [0.06, -0.04, 0.02]
    moved["target"][3:] = quat_multiply(quaternion_from_rotvec([0, 0, 0.3]), objects["target"][3:])
    moved["cube"][:3] += [0.05, 0.0, 0.0]  # the cube moves too: segment 0 is done, left alone
    res = seq.adapt(moved)
    assert res.report.ok, res.report.reason
    assert res.report.adapted == (1, 2, 3) and res.report.active_segment == 1
    assert seq.policies[0] is nominal[0]
    assert res.policy is seq.current_policy is seq.policies[1]
    for k in (1, 2, 3):
        goal = compose_poses(moved["target"], segments[k].task.end.keypose)
        att = seq.policies[k].attractor_pose
        assert np.linalg.norm(att[:3] - goal[:3]) < 1e-6
        assert quaternion_distance(att[3:], goal[3:]) < 1e-6
    # the activation now uses the new goals
    goal1 = np.asarray(seq.policies[1].attractor_pose)
    assert not seq.step(np.asarray(nominal[1].attractor_pose), 0.1).switched
    assert seq.step(goal1, 0.2).switched


def test_stale_attractor_does_not_complete_before_the_adaptation(task):
    """Objects moved, adaptation not in yet: no gripper event at the old attractor."""
    _, objects, segments = task
    seq = _sequencer(segments, dwell_s=0.0)
    seq.step(np.asarray(seq.policies[0].attractor_pose), 0.0)  # the grasp
    assert seq.active_segment == 1
    seq.step(np.asarray(seq.policies[1].attractor_pose), 0.1)  # the lift
    assert seq.active_segment == 2
    moved = {k: v.copy() for k, v in objects.items()}
    moved["target"][:3] += [0.05, -0.05, 0.0]
    seq.set_object_poses(moved)  # what the node does when the poses arrive
    goal2 = compose_poses(moved["target"], segments[2].task.end.keypose)
    np.testing.assert_allclose(seq.goals[2], goal2)
    stale = np.asarray(seq.policies[2].attractor_pose)  # the nominal place
    for i in range(3):
        r = seq.step(stale, 0.2 + 0.01 * i)
        assert not r.switched and not r.events and r.position_error < 1e-9
    # the goal alone does not complete either while the served policy points elsewhere
    assert not seq.step(goal2, 0.3).switched
    res = seq.adapt(moved)
    assert res.report.ok, res.report.reason
    assert not seq.step(stale, 0.4).switched
    r = seq.step(goal2, 0.5)
    assert r.switched and [e.width for e in r.events] == [0.08]
    # without object poses the attractor alone decides again
    seq.reset()
    seq.set_object_poses(None)
    assert all(g is None for g in seq.goals)
    assert seq.step(np.asarray(seq.policies[0].attractor_pose), 0.0).switched
    with pytest.raises(InvalidInputError, match="object pose 'target'"):
        seq.set_object_poses({"target": np.zeros(7)})


def test_a_segment_finished_during_the_adaptation_is_left_alone(task):
    """The control path completes segment 0 while the adaptation runs: its result is not
    installed (the robot has moved on), the segments still to come are."""
    _, objects, segments = task
    inner = SegmentAdapters([s.make_adapter("emp") for s in segments], segments)
    holder = {}

    class Racing:
        n_segments = inner.n_segments

        def adapt(self, object_poses, robot_pose=None, *, first_segment=0):
            out = inner.adapt(object_poses, robot_pose, first_segment=first_segment)
            seq = holder["seq"]  # meanwhile, the robot reaches segment 0's (served) goal
            assert seq.step(np.asarray(seq.policies[0].attractor_pose), 0.0).switched
            return out

    seq = TaskSequencer(Racing(), segments, position_tol=POS_TOL, orientation_tol=ORI_TOL,
                        dwell_s=0.0)  # fmt: skip
    holder["seq"] = seq
    nominal = seq.policies
    moved = {k: v.copy() for k, v in objects.items()}
    moved["cube"][:3] += [0.04, 0.0, 0.0]
    moved["target"][:3] += [0.0, 0.05, 0.0]
    res = seq.adapt(moved)
    assert res.report.ok, res.report.reason
    assert res.report.active_segment == 0 and seq.active_segment == 1
    assert res.report.adapted == (1, 2, 3) and res.report.failed == ()
    assert seq.policies[0] is nominal[0]  # finished: left alone
    assert all(seq.policies[k] is not nominal[k] for k in (1, 2, 3))
    assert res.policy is seq.current_policy is seq.policies[1]


class _Failing:
    def __init__(self, policy, raise_exc=False):
        self.current_policy = policy
        self.raise_exc = raise_exc

    def adapt(self, object_poses, robot_pose=None):
        if self.raise_exc:
            raise RuntimeError("solver exploded")
        return SimpleNamespace(
            policy=self.current_policy,
            report=SimpleNamespace(ok=False, reason="certificate failed", certificate=None),
        )


@pytest.mark.parametrize("raise_exc", [False, True])
def test_never_serves_uncertified(task, raise_exc):
    _, objects, segments = task
    adapters = [s.make_adapter("emp") for s in segments]
    bad_policy = segments[3].policy  # what a broken adapter would hand back for segment 2
    adapters[2] = _Failing(bad_policy, raise_exc)
    seq = TaskSequencer(adapters, segments)
    before = seq.policies[2]
    moved = {k: v.copy() for k, v in objects.items()}
    moved["target"][:3] += [0.03, 0.02, 0.0]
    res = seq.adapt(moved)
    assert not res.report.ok and res.report.failed == (2,)
    assert "segment 2" in res.report.reason
    assert seq.policies[2] is before  # the last valid policy stays
    assert set(res.report.adapted) == {0, 1, 3}
    # the AdaptiveServer counts it as a failure and keeps serving a certified policy
    before_server = seq.current_policy
    server = AdaptiveServer(seq, before_server)
    try:
        server.submit(moved)
        assert server.wait_idle(30.0)
        st = server.stats()
        assert st.failures == 1 and "segment 2" in st.last_error
        # the server keeps its last policy; the sequencer (what the node serves for a
        # multi-step task) installed the certified segments and kept segment 2's
        assert server.policy is before_server
        assert seq.policies[2] is before
    finally:
        server.close()


def test_adaptive_server_and_process_boundary(task, tmp_path):
    demo, objects, segments = task
    path = save_task_file(tmp_path / "pp.npz", segments, name="pp")
    proc = ProcessAdapter(
        functools.partial(segment_adapters_from_task_file, str(path), "emp"), niceness=0
    )
    seq = TaskSequencer(proc, segments)
    try:
        server = AdaptiveServer(seq, seq.current_policy)
        moved = {k: v.copy() for k, v in objects.items()}
        moved["cube"][:3] += [0.04, 0.03, 0.0]
        server.submit(moved, robot_pose=demo.poses[0])
        assert server.wait_idle(60.0)
        assert server.stats().failures == 0, server.stats().last_error
        assert server.policy is seq.current_policy
        goal = compose_poses(moved["cube"], segments[0].task.end.keypose)
        assert np.linalg.norm(seq.current_policy.attractor_pose[:3] - goal[:3]) < 1e-6
        # the same adaptation in-process gives the same policy (deterministic)
        local = _sequencer(segments).adapt(moved, demo.poses[0])
        np.testing.assert_allclose(
            local.policy.position.A, seq.current_policy.position.A, atol=1e-9
        )
        server.close()
    finally:
        seq.close()
    # a multi-segment bundle builds a sequencer
    assert isinstance(TaskBundle(tuple(segments)).make_adapter("emp"), TaskSequencer)

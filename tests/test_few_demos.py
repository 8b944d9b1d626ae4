"""Learning from a few demonstrations: alignment, the fit, reproduction, the morph, the tools.

Synthetic data: the generated book-placing demonstration (:mod:`emp_core.data.synthetic`)
with other seeds (other wobble), with its start moved (a blended offset that leaves the goal
where it is), shortened, reversed, rigidly moved with its object (another layout), or with
its goal moved. Real data: the shared se3_demos' book_placing.h5 (5 demonstrations of one
task in one layout); those tests skip when ``../shared/datasets`` is absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from emp_core.data.demo_set import (
    DEFAULT_GOAL_TOL_M,
    STACK_GAP_S,
    DemoSet,
    express_in_layout,
    make_demo_set,
    split_stacked,
)
from emp_core.data.demonstration import Demonstration
from emp_core.data.preprocess import preprocess
from emp_core.data.synthetic import generate_demo
from emp_core.ds.lpvds import fit_lpvds
from emp_core.ds.policy import Se3Policy
from emp_core.ds.reproduction import fit_reproducing, reproduction_measures
from emp_core.exceptions import DemonstrationError, InvalidInputError
from emp_core.geometry.poses import compose_poses
from emp_core.geometry.rotations import quaternion_distance, quaternion_from_rotvec

SHARED = Path(os.environ.get("EMP_SHARED_DATASETS", Path(__file__).resolve().parents[2] /
                             "shared" / "datasets"))
BOOK_H5 = SHARED / "se3_demos" / "book_placing.h5"
needs_shared = pytest.mark.skipif(
    not BOOK_H5.is_file(), reason=f"shared data set absent: {BOOK_H5} (set EMP_SHARED_DATASETS)"
)


def _smooth(s):
    return s * s * (3.0 - 2.0 * s)


def _phase(x):
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(x, axis=0), axis=1))])
    return arc / arc[-1]


def _book(seed: int = 0) -> Demonstration:
    return preprocess(generate_demo(kind="book_placing", seed=seed))


def _moved_start(demo: Demonstration, offset, name: str) -> Demonstration:
    """``demo`` with its start moved by ``offset`` [m], blended out towards the goal."""
    x = np.array(demo.positions)
    x += (1.0 - _smooth(_phase(x)))[:, None] * np.asarray(offset, dtype=float)
    return Demonstration(t=demo.t, positions=x, quaternions=demo.quaternions, name=name)


def _moved_goal(demo: Demonstration, offset, name: str) -> Demonstration:
    x = np.array(demo.positions)
    x += _smooth(_phase(x))[:, None] * np.asarray(offset, dtype=float)
    return Demonstration(t=demo.t, positions=x, quaternions=demo.quaternions, name=name)


def _renamed(demo: Demonstration, name: str) -> Demonstration:
    return Demonstration(t=demo.t, positions=demo.positions, quaternions=demo.quaternions,
                         name=name)


@pytest.fixture(scope="module")
def two_starts():
    """Two synthetic demonstrations of one task from starts 8 cm apart (the second's goal
    2 cm off the first's, within the tolerance)."""
    a = _renamed(_book(0), "a")
    b = _moved_start(_moved_goal(_book(1), [0.0, 0.02, 0.0], "b"), [0.0, -0.08, 0.03], "b")
    return a, b


@pytest.fixture(scope="module")
def fitted_two(two_starts):
    policy, report = fit_reproducing(list(two_starts))
    return policy, report, make_demo_set(list(two_starts))


# ----------------------------------------------------------------------------- alignment


def test_one_demonstration_is_kept_as_it_is():
    d = _book(0)
    ds = make_demo_set(d)
    assert ds.n_demos == 1 and ds.demos[0] is d and ds.stacked() is d
    assert np.array_equal(ds.goal, d.poses[-1]) and ds.goal_offsets_m[0] == 0.0


def test_goals_within_tolerance_are_brought_exactly_to_their_mean(two_starts):
    a, b = two_starts
    ds = make_demo_set([a, b])
    goal = ds.goal
    np.testing.assert_allclose(goal[:3], 0.5 * (a.positions[-1] + b.positions[-1]), atol=1e-12)
    for raw, al, off in zip((a, b), ds.demos, ds.goal_offsets_m, strict=True):
        np.testing.assert_allclose(al.positions[-1], goal[:3], atol=1e-12)
        assert quaternion_distance(al.quaternions[-1], goal[3:]) < 1e-9
        np.testing.assert_array_equal(al.positions[0], raw.positions[0])  # start not moved
        moved = np.linalg.norm(al.positions - raw.positions, axis=1)
        assert np.max(moved) <= off + 1e-12  # no sample moves more than the goal offset
        assert np.all(np.diff(moved[::10]) >= -1e-12)  # the warp grows along the path
    np.testing.assert_allclose(ds.goal_offsets_m, 0.01, atol=1e-6)
    # the inputs were not changed
    assert np.isclose(np.linalg.norm(b.positions[-1] - a.positions[-1]), 0.02, atol=1e-3)


def test_goals_far_apart_are_refused_naming_the_demonstrations():
    a = _renamed(_book(0), "shelf_top")
    b = _moved_goal(_book(1), [0.0, 0.0, -0.15], "shelf_bottom")
    c = _renamed(_book(2), "shelf_top_again")
    with pytest.raises(DemonstrationError, match=r"'shelf_top'.* and .*'shelf_bottom'.* 15\.0 cm"):
        make_demo_set([a, b, c])
    with pytest.raises(DemonstrationError, match="shelf_bottom"):
        Se3Policy.fit([a, b])
    # a stricter tolerance refuses goals 2 cm apart; the default accepts them
    d = _moved_goal(_book(1), [0.02, 0.0, 0.0], "d")
    assert make_demo_set([a, d]).n_demos == 2
    with pytest.raises(DemonstrationError, match=r"within 1 cm"):
        make_demo_set([a, d], goal_tol_m=0.01)


def test_orientation_goals_far_apart_are_refused():
    from emp_core.geometry.rotations import quat_multiply

    a = _book(0)
    rv = np.array([0.0, 0.0, np.deg2rad(40.0)])
    w = _smooth(_phase(np.asarray(a.positions)))
    Q = quat_multiply(quaternion_from_rotvec(w[:, None] * rv), np.asarray(a.quaternions))
    b = Demonstration(t=a.t, positions=a.positions, quaternions=Q, name="turned")
    with pytest.raises(DemonstrationError, match=r"'turned'.* 40\.0 deg apart"):
        make_demo_set([a, b])


def test_a_reversed_demonstration_is_refused_and_named():
    a = _renamed(_book(0), "forward")
    r = Demonstration(t=a.t, positions=a.positions[::-1], quaternions=a.quaternions[::-1],
                      name="backward")
    with pytest.raises(DemonstrationError, match=r"'backward'.*starts where the others end"):
        make_demo_set([a, r])


def test_demonstrations_in_other_layouts_are_expressed_in_the_first_one():
    a = _renamed(_book(0), "here")
    shelf = np.array([0.6, 0.2, 0.15, 0.0, 0.0, 0.0, 1.0])
    # the same motion recorded with the shelf moved 20 cm and turned 30 deg about z
    moved = np.concatenate([[0.45, 0.35, 0.15],
                            quaternion_from_rotvec([0.0, 0.0, np.deg2rad(30.0)])])
    b = express_in_layout(_renamed(_book(1), "there"), shelf, moved)
    assert np.linalg.norm(b.positions[-1] - a.positions[-1]) > 0.1
    with pytest.raises(DemonstrationError, match="'there'"):
        make_demo_set([a, b])  # taken as one layout, the goals disagree
    ds = make_demo_set([a, b], object_poses=[shelf, moved])
    assert ds.goal_offsets_m.max() < 2e-3  # the two seeds' wobble only
    keypose_a = compose_poses(
        np.concatenate([-shelf[:3], [0.0, 0.0, 0.0, 1.0]]), a.poses[-1]
    )  # ee2shelf (the shelf is not rotated)
    policy = Se3Policy.fit(ds, n_components=6)
    att = policy.attractor_pose
    assert np.linalg.norm(att[:3] - (shelf[:3] + keypose_a[:3])) < 2e-3
    np.testing.assert_allclose(att, ds.goal, atol=1e-12)
    with pytest.raises(InvalidInputError, match="one end-object pose per demonstration"):
        make_demo_set([a, b], object_poses=[shelf])


def test_stacked_demonstrations_split_back():
    a, b = _book(0), _moved_start(_book(1), [0.0, -0.05, 0.0], "b")
    ds = make_demo_set([a, b])
    st = ds.stacked()
    assert st.n_samples == a.n_samples + b.n_samples
    assert np.min(np.diff(st.t)) > 0.0 and np.max(np.diff(st.t)) == pytest.approx(STACK_GAP_S)
    # finite differences across the gap are one-sided within each demonstration
    np.testing.assert_allclose(st.velocities(), ds.velocities(), atol=1e-6)
    parts = split_stacked(st)
    assert len(parts) == 2
    for p, d in zip(parts, ds.demos, strict=True):
        np.testing.assert_array_equal(p.positions, d.positions)
        assert p.name == d.name or p.name


def test_bad_inputs():
    with pytest.raises(InvalidInputError, match="at least one demonstration"):
        make_demo_set([])
    with pytest.raises(InvalidInputError, match="demonstration 1 to be a Demonstration"):
        make_demo_set([_book(0), "book.h5"])
    planar = Demonstration.from_arrays(np.arange(20) * 0.1, np.c_[np.arange(20.0), np.zeros(20)])
    with pytest.raises(DemonstrationError, match="planar"):
        Se3Policy.fit([_book(0), planar])
    with pytest.raises(InvalidInputError, match="goal tolerances"):
        make_demo_set([_book(0), _book(1)], goal_tol_m=0.0)
    ds = make_demo_set([_book(0), _book(1)])
    assert make_demo_set(ds) is ds
    with pytest.raises(InvalidInputError, match="already in one layout"):
        make_demo_set(ds, object_poses=[np.r_[0, 0, 0, 0, 0, 0, 1.0]] * 2)
    with pytest.raises(InvalidInputError, match="needs the object_poses"):
        make_demo_set([_book(0), _book(1)], nominal_object_pose=np.r_[0, 0, 0, 0, 0, 0, 1.0])


# ----------------------------------------------------------------------------- the fit


def test_a_list_of_one_demonstration_is_the_single_demonstration_fit():
    d = _book(0)
    p1, l1 = Se3Policy.fit_with_labels(d, n_components=5)
    p2, l2 = Se3Policy.fit_with_labels([d], n_components=5)
    np.testing.assert_array_equal(l1, l2)
    for k, v in p1.to_arrays().items():
        if k != "header":
            np.testing.assert_array_equal(v, p2.to_arrays()[k])
    assert "demos" not in p2.meta


def test_every_sample_of_every_demonstration_is_used(two_starts):
    ds = make_demo_set(list(two_starts))
    policy, labels = Se3Policy.fit_with_labels(ds, n_components=6)
    N = ds.n_samples
    assert labels.shape == (N,)
    for a, b in ds.ranges:  # each demonstration's samples run from the start to the goal
        lab = labels[a:b]
        assert len(np.unique(lab)) >= 3 and lab[-1] == 5 and lab[0] < lab[-1]
    # the orientation mixture's priors count the samples of both
    np.testing.assert_allclose(
        policy.orientation.mixture.priors, np.bincount(labels, minlength=6) / N, atol=1e-12
    )
    # the position P-QLF and A_k are those of the stacked samples
    ref = fit_lpvds(ds.positions, ds.velocities(), policy.position.mixture,
                    attractor=ds.goal[:3], labels=labels, rate=policy.position.rate)
    np.testing.assert_allclose(ref.P, policy.position.P, atol=1e-10)
    np.testing.assert_allclose(ref.A, policy.position.A, atol=1e-8)
    # a fit to the first demonstration alone is a different policy
    alone = Se3Policy.fit(ds.demos[0], n_components=6)
    assert not np.allclose(alone.position.A, policy.position.A, atol=1e-3)
    assert policy.meta["demos"][1]["name"] == "b" and len(policy.meta["demo_ranges"]) == 2
    # the certified rate uses the longest demonstration
    assert policy.position.rate == pytest.approx(0.1 / ds.durations.max())


@pytest.mark.parametrize("p_method", ["gmm", "convex"])
def test_the_orientation_p_qlf_and_a_k_use_every_sample(two_starts, p_method):
    from emp_core.ds.quaternion_ds import fit_quaternion_ds

    ds = make_demo_set(list(two_starts))
    policy, labels = Se3Policy.fit_with_labels(ds, n_components=6, orientation_p_method=p_method)
    t = np.concatenate([d.t for d in ds.demos])
    ref = fit_quaternion_ds(ds.quaternions, t, labels, trajectory_ids=ds.trajectory_ids,
                            attractor=ds.goal[3:], p_method=p_method,
                            rate=policy.orientation.rate)
    np.testing.assert_allclose(ref.P, policy.orientation.P, atol=1e-10)
    np.testing.assert_allclose(ref.A, policy.orientation.A, atol=1e-8)
    first = slice(*ds.ranges[0])
    alone = fit_quaternion_ds(ds.quaternions[first], t[first], labels[first] * 0,
                              p_method=p_method, rate=policy.orientation.rate)
    assert not np.allclose(alone.P, policy.orientation.P, atol=1e-3)
    assert policy.certify().ok


def test_stacked_orientations_need_their_trajectory_ids(two_starts):
    from emp_core.ds.quaternion_ds import fit_quaternion_ds

    ds = make_demo_set(list(two_starts))
    t = np.concatenate([d.t - d.t[0] for d in ds.demos])  # each demonstration from t = 0
    labels = np.zeros(ds.n_samples, dtype=int)
    with pytest.raises(DemonstrationError, match="strictly increasing"):
        fit_quaternion_ds(ds.quaternions, t, labels)
    fit_quaternion_ds(ds.quaternions, t, labels, trajectory_ids=ds.trajectory_ids)
    with pytest.raises(InvalidInputError, match="consecutive rows"):
        fit_quaternion_ds(ds.quaternions, t, labels,
                          trajectory_ids=np.arange(ds.n_samples) % 2)
    with pytest.raises(InvalidInputError, match="integer trajectory_ids"):
        fit_quaternion_ds(ds.quaternions, t, labels, trajectory_ids=np.zeros(3, dtype=int))


def test_the_policy_reproduces_each_demonstration_and_converges_from_each_start(fitted_two):
    policy, report, ds = fitted_two
    assert report.ok, report.summary()
    assert len(report.demo_deviations_m) == 2
    for dev, tol in zip(report.demo_deviations_m, report.demo_tolerances_m, strict=True):
        assert dev <= tol
    assert policy.certify().ok
    for d in ds.demos:
        r = policy.rollout(d.poses[0], max_steps=4000, max_speed=0.25)
        assert r.converged, (d.name, r.status, r.position_error)
    # the single-demonstration policy of "a" does not follow "b" from its own start
    alone, _ = fit_reproducing(ds.demos[0])
    m_alone = reproduction_measures(alone, ds.demos[1])
    m_both = reproduction_measures(policy, ds.demos[1])
    assert m_both.deviation_m < m_alone.deviation_m


def test_perturbed_starts_converge(fitted_two):
    policy, _, ds = fitted_two
    rng = np.random.default_rng(3)
    from emp_core.geometry.rotations import quat_multiply

    for i in range(8):
        d = ds.demos[i % 2]
        p = np.array(d.poses[0])
        p[:3] += rng.normal(0.0, 0.05, 3)
        p[3:] = quat_multiply(quaternion_from_rotvec(rng.normal(0.0, 0.2, 3)), p[3:])
        r = policy.rollout(p, max_steps=6000, max_speed=0.25)
        assert r.converged, (i, r.status)


def test_a_much_shorter_demonstration_is_learned_with_the_long_one():
    a = _renamed(_book(0), "full")
    n0 = int(0.6 * a.n_samples)
    short = Demonstration(t=a.t[n0:], positions=_book(1).positions[n0:],
                          quaternions=_book(1).quaternions[n0:], name="last_40_percent")
    assert short.n_samples < 0.45 * a.n_samples
    policy, report = fit_reproducing([a, short])
    assert report.ok, report.summary()
    assert policy.certify().ok and policy.meta["demos"][1]["name"] == "last_40_percent"


def test_a_demonstration_that_does_not_move_gets_a_clear_error():
    a = _book(0)
    tiny = Demonstration(t=a.t[-12:], positions=a.positions[-12:],
                         quaternions=a.quaternions[-12:], name="tiny")
    with pytest.raises(DemonstrationError, match=r"'tiny'\) moves 0\.\d cm"):
        Se3Policy.fit([a, tiny])


# ----------------------------------------------------------------------------- the morph


@pytest.fixture(scope="module")
def segment_two(two_starts):
    from emp_core.tasks.learning import learn_task

    return learn_task(list(two_starts), end_object="shelf")


def test_the_elastic_morph_of_a_two_demonstration_policy(segment_two):
    from emp_core.adapt.elastic import ElasticMotionPolicy
    from emp_core.geometry.rotations import quat_multiply

    seg = segment_two
    assert len(split_stacked(seg.demo)) == 2
    emp = ElasticMotionPolicy(seg.policy, seg.demo, seg.task, labels=seg.labels)
    nominal = dict(seg.task.nominal_object_poses)
    same = emp.adapt(nominal)
    assert same.report.ok
    # identity poses give the nominal policy back (to solver tolerance)
    np.testing.assert_allclose(same.policy.position.A, seg.policy.position.A, atol=1e-4)
    rng = np.random.default_rng(0)
    for _ in range(3):
        o = nominal["shelf"].copy()
        o[:3] += rng.normal(0.0, 0.06, 3)
        o[3:] = quat_multiply(quaternion_from_rotvec([0.0, 0.0, rng.normal(0.0, 0.4)]), o[3:])
        robot = np.array(seg.demo.poses[0])
        robot[:3] += rng.normal(0.0, 0.03, 3)
        res = emp.adapt({"shelf": o}, robot_pose=robot)
        assert res.report.ok, res.report.reason
        assert res.report.certificate.ok
        target = compose_poses(o, seg.task.end.keypose)
        # the end constraint is exact: the new attractor is the task's keypose
        assert np.linalg.norm(res.policy.position.attractor - target[:3]) < 1e-9
        assert quaternion_distance(res.policy.orientation.attractor, target[3:]) < 1e-7
        # the start constraint: the chain's first node is the robot's pose
        np.testing.assert_allclose(res.report.start_pose, robot, atol=1e-12)
        r = res.policy.rollout(robot, max_steps=5000, max_speed=0.25)
        assert r.converged


def test_learn_task_expresses_each_layout_in_the_first_one():
    from emp_core.tasks.learning import learn_task

    a = _renamed(_book(0), "here")
    shelf = np.array([0.6, 0.2, 0.15, 0.0, 0.0, 0.0, 1.0])
    moved = np.concatenate([[0.5, 0.3, 0.18],
                            quaternion_from_rotvec([0.0, 0.0, np.deg2rad(-25.0)])])
    b = express_in_layout(_moved_start(_book(1), [0.0, -0.06, 0.0], "there"), shelf, moved)
    table = np.array([0.45, -0.25, 0.0, 0.0, 0.0, 0.0, 1.0])
    seg = learn_task([a, b], end_object="shelf", end_object_pose=np.stack([shelf, moved]),
                     start_object="table", start_object_pose=table)
    task = seg.task
    np.testing.assert_allclose(task.nominal_object_poses["shelf"], shelf)
    # the goal is the task's keypose at the nominal (first) layout
    np.testing.assert_allclose(task.nominal_end_pose()[:3], seg.policy.position.attractor,
                               atol=1e-9)
    assert np.linalg.norm(seg.policy.position.attractor - a.positions[-1]) < 2e-3
    # the start is the first demonstration's, in the start object's frame
    np.testing.assert_allclose(task.nominal_start_pose()[:3], a.positions[0], atol=1e-9)
    with pytest.raises(InvalidInputError, match=r"shape \(7,\) or \(2, 7\)"):
        learn_task([a, b], end_object="shelf", end_object_pose=np.stack([shelf] * 3))


def test_the_task_file_records_the_demonstrations(segment_two, tmp_path):
    from emp_core.tasks.taskfile import load_task_file, save_task_file

    path = save_task_file(tmp_path / "two.npz", segment_two, name="two")
    seg = load_task_file(path).segments[0]
    assert [d["name"] for d in seg.policy.meta["demos"]] == ["a", "b"]
    parts = split_stacked(seg.demo)
    assert [p.n_samples for p in parts] == [d["n_samples"] for d in seg.policy.meta["demos"]]
    assert seg.make_adapter("emp").adapt(dict(seg.task.nominal_object_poses)).report.ok


def test_emp_learn_takes_several_demonstrations(tmp_path, capsys):
    from emp_core.tasks.taskfile import load_task_file
    from emp_ros.learn import main

    out = tmp_path / "t.npz"
    assert main(["builtin:book_placing", "--demos", "1,2", "-o", str(out)]) == 0
    seg = load_task_file(out).segments[0]
    assert [d["name"] for d in seg.policy.meta["demos"]] == ["book_placing#1", "book_placing#2"]
    assert "2 demonstrations" in capsys.readouterr().out
    assert main(["builtin:book_placing", "--demos", "0", "-o", str(out)]) == 1
    assert "--demos" in capsys.readouterr().err
    pose = ["0.5", "0.2", "0.2", "0", "0", "0", "1"]
    rc = main(["builtin:book_placing", "--demos", "1,2,3", "-o", str(out),
               "--end-object-pose", *pose, "--end-object-pose", *pose])
    assert rc == 1 and "once per demonstration (3)" in capsys.readouterr().err


def test_the_multistep_learner_takes_several_demonstrations():
    from emp_core.tasks.multistep import learn_multistep_task

    a, b = _reach_and_lift(seed=0), _reach_and_lift(seed=1)
    segs = learn_multistep_task([a, b], OBJECTS)
    assert len(segs) == 2
    for s in segs:
        assert len(s.policy.meta["demos"]) == 2 and len(split_stacked(s.demo)) == 2
        assert s.policy.certify().ok
    with pytest.raises(InvalidInputError, match="one per demonstration"):
        learn_multistep_task([a, b], [OBJECTS])


OBJECTS = {
    "cube": np.array([0.5, -0.4, 0.08, 0.0, 0.0, 0.0, 1.0]),
    "box": np.array([0.2, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0]),
}


def _reach_and_lift(seed: int) -> Demonstration:
    """A reach to the cube (gripper closes at 2.8 s) and a 12 cm lift, with noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 4.0, 0.01)
    s = np.clip(t / 2.5, 0.0, 1.0)
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    lift = np.clip((t - 3.0) / 0.8, 0.0, 1.0)
    a, b = np.array([0.3, 0.3, 0.3]) + rng.normal(0.0, 0.02, 3), np.array([0.5, -0.4, 0.1])
    X = a + mj[:, None] * (b - a)
    X[:, 2] += 0.08 * np.sin(np.pi * mj) + 0.12 * (10 * lift**3 - 15 * lift**4 + 6 * lift**5)
    X += 3e-4 * rng.normal(size=X.shape)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (t.size, 1))
    return Demonstration(t=t, positions=X, quaternions=q, gripper=t >= 2.8, name=f"reach{seed}")


# ----------------------------------------------------------------------------- real data


@needs_shared
def test_book_placing_two_real_demonstrations():
    from emp_core.tasks.learning import load_demos

    demos = load_demos([str(BOOK_H5)], [1, 2])
    ds = make_demo_set(demos)
    assert ds.goal_offsets_m.max() < DEFAULT_GOAL_TOL_M
    policy, report = fit_reproducing(ds)
    assert report.ok, report.summary()
    for d in ds.demos:
        assert policy.rollout(d.poses[0], max_steps=4000, max_speed=0.25).converged


@needs_shared
def test_emp_learn_on_two_real_files(tmp_path):
    from emp_core.tasks.taskfile import load_task_file
    from emp_ros.learn import main

    out = tmp_path / "book.npz"
    assert main([str(BOOK_H5), "--demos", "2,4", "-o", str(out)]) == 0
    seg = load_task_file(out).segments[0]
    assert [d["name"] for d in seg.policy.meta["demos"]] == ["book_placing#2", "book_placing#4"]
    assert seg.policy.meta["reproduction_failures"] == []


@needs_shared
def test_all_five_real_demonstrations_share_a_goal():
    from emp_core.tasks.learning import load_demos

    ds = make_demo_set(load_demos([str(BOOK_H5)], [1, 2, 3, 4, 5]))
    assert isinstance(ds, DemoSet) and ds.n_demos == 5
    assert ds.goal_offsets_m.max() < DEFAULT_GOAL_TOL_M
    policy = Se3Policy.fit(ds)
    assert policy.certify().ok


def test_a_rigid_move_of_the_whole_scene_moves_the_two_demonstration_policy_rigidly(two_starts):
    """Both ends move by one rigid motion: the chain (and every Gaussian and sample with it)
    moves rigidly, so the rollout from the moved second start is the moved nominal rollout."""
    from emp_core.geometry.rotations import matrix_from_quaternion
    from emp_core.tasks.learning import learn_task

    seg = learn_task(list(two_starts), end_object="shelf", start_object="table")
    emp = seg.make_adapter("emp")
    move_q = quaternion_from_rotvec([0.0, 0.0, np.deg2rad(20.0)])
    move = np.concatenate([[0.05, -0.03, 0.02], move_q])
    poses = {k: compose_poses(move, v) for k, v in seg.task.nominal_object_poses.items()}
    res = emp.adapt(poses)
    assert res.report.ok, res.report.reason
    start_b = np.asarray(split_stacked(seg.demo)[1].poses[0])
    nominal = seg.policy.rollout(start_b, max_steps=4000, max_speed=0.25)
    moved = res.policy.rollout(compose_poses(move, start_b), max_steps=4000, max_speed=0.25)
    assert nominal.converged and moved.converged
    R = matrix_from_quaternion(move_q)
    expected = nominal.poses[:, :3] @ R.T + move[:3]
    n = min(len(expected), len(moved.poses))
    assert np.max(np.linalg.norm(moved.poses[:n, :3] - expected[:n], axis=1)) < 3e-3


def test_demo_numbers_of_the_command_lines(capsys):
    from emp_ros.learn import parse_demo_numbers
    from emp_ros.learn_multistep import main as multistep_main

    assert parse_demo_numbers(None) is None
    assert parse_demo_numbers("1, 3") == [1, 3]
    for bad in ("", "a,b", "0,2", "-1"):
        with pytest.raises(ValueError, match="--demos"):
            parse_demo_numbers(bad)
    rc = multistep_main(["builtin:book_placing", "--demos", "x", "-o", "/tmp/never.npz",
                         "--object", "cube", "0.5", "0", "0", "0", "0", "0", "1"])
    assert rc == 1 and "--demos" in capsys.readouterr().err


@needs_shared
def test_the_morph_of_a_policy_from_two_real_demonstrations():
    from emp_core.geometry.rotations import quat_multiply
    from emp_core.tasks.learning import learn_task, load_demos

    seg = learn_task(load_demos([str(BOOK_H5)], [1, 2]), end_object="shelf")
    emp = seg.make_adapter("emp")
    shelf = np.array(seg.task.nominal_object_poses["shelf"])
    rng = np.random.default_rng(1)
    for _ in range(3):
        o = shelf.copy()
        o[:3] += rng.normal(0.0, 0.05, 3)
        o[3:] = quat_multiply(quaternion_from_rotvec([0.0, 0.0, rng.normal(0.0, 0.3)]), o[3:])
        res = emp.adapt({"shelf": o})
        assert res.report.ok and res.report.certificate.ok, res.report.reason
        assert res.report.target_error[0] < 1e-9
        for part in split_stacked(seg.demo):  # from each demonstration's start
            assert res.policy.rollout(part.poses[0], max_steps=5000, max_speed=0.25).converged

"""Tests of the Elastic Motion Policy, its task file and the rigid baseline.

Acceptance (issue 3) on the real demonstrations of ``se3_demos``: the data has no object
poses, so the "start object" frame is the demonstration's first end-effector pose and the
"end object" frame is the policy's attractor pose (both keyposes are then the identity).
Random new object poses: translation up to 0.3 m (uniform direction, uniform length),
rotation up to 90 deg about the vertical axis then up to 30 deg about a random horizontal
axis (world frame, about the object's origin).

The acceptance policies use K = ACCEPTANCE_K Gaussians (the automatic choice gives 5-6 on
these demos: a chain that coarse bends at one or two free joints, and the rollouts then
cut the corner into the approach; measured approach errors up to 30-50 deg with K = 5).
The approach direction is the chord from the last path point at APPROACH_RADIUS from the
target to the target, in the end-object frame. Asserted: the nominal policy's rollout from
the demo's start approaches within APPROACH_TOL_DEG of the demonstration; the adapted
rollouts approach like the nominal policy (the property the elastic edit is responsible
for): median angle below APPROACH_MEDIAN_DEG and at least APPROACH_MIN_SHARE of the poses
within APPROACH_TOL_DEG. The angles to the demonstration itself are printed. Measured on
umi over 8 draws of 60 poses (rng seeds 100-103, both object orders): median 1.5-2.0 deg,
48-56 of 60 within 5 deg; with 30 poses a draw's median spread 0.9-3.3 deg, too wide for a
threshold, hence 60. book_placing and bottle2shelf stay within ~2.5 deg. The misses are
start placements only ~0.1 m from the target, or on the far side of it: the edited path then
runs past the target before turning into the approach (up to ~150 deg at the 3 cm chord).
umi's noisy demonstration itself turns by ~40 deg between 1 and 3 cm from the target.
The draws are deterministic: one seeded generator, objects in the task's fixed order (an
earlier task built its object mapping from a set, whose order changed with the process's
hash seed, and CI drew the other half of the poses).
``pouring`` ends with a slow pouring curl hovering ~3 cm around the target: no approach
direction exists at that scale (the nominal policy is ~90 deg off the demo), so it is
reported, not asserted.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from emp_core.adapt.baseline import RigidObjectCentricPolicy, rigid_transform_policy
from emp_core.adapt.elastic import AdaptationResult, ElasticMotionPolicy
from emp_core.data.datasets import load_demo
from emp_core.data.preprocess import preprocess
from emp_core.data.synthetic import generate_demo
from emp_core.ds.policy import Se3Policy
from emp_core.exceptions import (
    AdaptationError,
    InvalidInputError,
    OptimizationError,
    PolicyFileError,
)
from emp_core.geometry.poses import compose_poses, relative_pose
from emp_core.geometry.riemannian import chart_from_quaternions, tangent_basis
from emp_core.geometry.rotations import (
    matrix_from_quaternion,
    quat_conjugate,
    quat_multiply,
    quaternion_distance,
    quaternion_from_rotvec,
)
from emp_core.tasks.task import (
    EndConstraint,
    StartConstraint,
    Task,
    task_from_demo,
)

DEMOS = {
    "book_placing": ("book_placing.h5", {"demo": "demo_001"}),
    "umi": ("umi_traj1.npy", {}),
    "pouring": ("pouring_clfd.npy", {"demo_index": 0}),
    "bottle2shelf": ("bottle2shelf.npy", {"demo_index": 0}),
}
N_POSES = 60
ACCEPTANCE_K = 12
ROLLOUT_DT = 0.01
ROLLOUT_MAX_STEPS = 6000
POS_TOL = 1e-3  # [m]
ORI_TOL = np.deg2rad(0.5)  # [rad]
APPROACH_TOL_DEG = 5.0
#: share of the random poses whose adapted approach must be within APPROACH_TOL_DEG (see the
#: module docstring: a few random start/end placements make the edited path double back past
#: the target, which a first-order DS cannot follow)
APPROACH_MIN_SHARE = 0.75
#: median over the poses of the adapted-vs-nominal approach angle [deg]
APPROACH_MEDIAN_DEG = 2.5
#: the approach direction is the chord from the last point at this distance [m] to the target
APPROACH_RADIUS = 0.03


# ----------------------------------------------------------------------------- helpers


def random_delta(
    rng: np.random.Generator,
    max_t: float = 0.3,
    max_yaw_deg: float = 90.0,
    max_tilt_deg: float = 30.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(translation (3,), quaternion (4,)) of a random object motion (module docstring)."""
    d = rng.normal(size=3)
    t = d / np.linalg.norm(d) * rng.uniform(0.0, max_t)
    yaw = quaternion_from_rotvec([0.0, 0.0, np.deg2rad(rng.uniform(-max_yaw_deg, max_yaw_deg))])
    a = rng.uniform(0.0, 2.0 * np.pi)
    tilt = quaternion_from_rotvec(
        np.deg2rad(rng.uniform(0.0, max_tilt_deg)) * np.array([np.cos(a), np.sin(a), 0.0])
    )
    return t, quat_multiply(tilt, yaw)


def moved(pose: np.ndarray, t: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Object pose rotated by dq about its own origin (world axes) and translated by t."""
    q = quat_multiply(dq, pose[3:])
    return np.concatenate([pose[:3] + t, q / np.linalg.norm(q)])


def make_task(demo, policy) -> Task:
    poses = {
        "start_object": np.asarray(demo.poses[0]),
        "end_object": np.asarray(policy.attractor_pose),
    }
    return task_from_demo(
        demo,
        poses,
        end_object="end_object",
        start_object="start_object",
        end_pose=policy.attractor_pose,
    )


def approach_direction(
    positions: np.ndarray, target: np.ndarray, radius: float = APPROACH_RADIUS
) -> np.ndarray:
    """Unit chord from the last point at >= radius from the target to the target."""
    dist = np.linalg.norm(positions - target, axis=1)
    idx = np.flatnonzero(dist >= radius)
    if idx.size == 0:
        raise AssertionError("path never leaves the approach radius")
    d = target - positions[idx[-1]]
    return d / np.linalg.norm(d)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.rad2deg(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def assert_policies_close(a: Se3Policy, b: Se3Policy, *, geom_atol: float, dyn_rtol: float) -> None:
    for ma, mb in (
        (a.position.mixture, b.position.mixture),
        (a.orientation.mixture, b.orientation.mixture),
    ):
        np.testing.assert_allclose(ma.priors, mb.priors, atol=1e-12)
        np.testing.assert_allclose(ma.means, mb.means, atol=geom_atol)
        np.testing.assert_allclose(ma.covariances, mb.covariances, atol=geom_atol)
    np.testing.assert_allclose(a.position.attractor, b.position.attractor, atol=geom_atol)
    assert quaternion_distance(a.orientation.attractor, b.orientation.attractor) < geom_atol
    for Aa, Ab in (
        (a.position.A, b.position.A),
        (a.orientation.A, b.orientation.A),
        (a.position.P, b.position.P),
    ):
        scale = max(float(np.max(np.abs(Ab))), 1e-12)
        assert float(np.max(np.abs(np.asarray(Aa) - np.asarray(Ab)))) <= dyn_rtol * scale


# ----------------------------------------------------------------------------- fixtures


def _fit(demo, n_components=None) -> Se3Policy:
    return Se3Policy.fit(demo, n_components=n_components)


@pytest.fixture(scope="module")
def synthetic():
    demo = preprocess(generate_demo("book_placing", seed=0))
    policy = _fit(demo)
    return demo, policy, make_task(demo, policy)


@pytest.fixture(scope="module")
def real_demos(datasets_dir):
    out = {}
    for name, (fname, kw) in DEMOS.items():
        path = datasets_dir / "se3_demos" / fname
        demo = preprocess(load_demo(path, **kw))
        policy = _fit(demo, n_components=ACCEPTANCE_K)
        out[name] = (demo, policy, make_task(demo, policy))
    return out


# ----------------------------------------------------------------------------- chart facts


def test_left_multiplication_is_the_rotation_in_chart_coordinates():
    """B(dq q*)^T L(dq) B(q*) = R(dq), and charts of dq Q at dq q* are R(dq) z."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        dq = rng.normal(size=4)
        dq /= np.linalg.norm(dq)
        L = np.stack([quat_multiply(dq, e) for e in np.eye(4)], axis=1)  # q -> dq q
        C = tangent_basis(quat_multiply(dq, q)).T @ L @ tangent_basis(q)
        np.testing.assert_allclose(C, matrix_from_quaternion(dq), atol=1e-12)
        Q = rng.normal(size=(6, 4))
        Q /= np.linalg.norm(Q, axis=1, keepdims=True)
        Z = chart_from_quaternions(q, Q)
        Z2 = chart_from_quaternions(quat_multiply(dq, q), quat_multiply(dq[None], Q))
        np.testing.assert_allclose(Z2, Z @ matrix_from_quaternion(dq).T, atol=1e-12)


# ----------------------------------------------------------------------------- task


def test_task_round_trip_and_poses(tmp_path, synthetic):
    demo, policy, task = synthetic
    assert task.objects == ("end_object", "start_object")
    np.testing.assert_allclose(task.nominal_end_pose()[:3], policy.attractor_pose[:3], atol=1e-12)
    assert quaternion_distance(task.nominal_end_pose()[3:], policy.attractor_pose[3:]) < 1e-9
    np.testing.assert_allclose(task.nominal_start_pose()[:3], demo.positions[0], atol=1e-12)
    for suffix in (".yaml", ".json"):
        path = task.save(tmp_path / f"task{suffix}")
        back = Task.load(path)
        assert back.start == task.start and back.end == task.end and back.name == task.name
        np.testing.assert_allclose(back.end.keypose, task.end.keypose, atol=0)
        np.testing.assert_allclose(back.start.keypose, task.start.keypose, atol=0)
        for k, v in task.nominal_object_poses.items():
            np.testing.assert_allclose(back.nominal_object_poses[k], v, atol=0)
    with pytest.raises(TypeError):
        task.nominal_object_poses["x"] = np.zeros(7)  # read-only mapping
    robot = Task(StartConstraint("robot"), task.end, dict(task.nominal_object_poses))
    assert robot.objects == ("end_object",)
    assert Task.from_dict(robot.to_dict()).start.type == "robot"


def test_task_file_errors(tmp_path, synthetic):
    _, _, task = synthetic
    d = task.to_dict()
    bad = dict(d, version=99)
    (tmp_path / "v.json").write_text(json.dumps(bad))
    with pytest.raises(PolicyFileError, match="unsupported task file version 99"):
        Task.load(tmp_path / "v.json")
    (tmp_path / "f.json").write_text(json.dumps(dict(d, format="other")))
    with pytest.raises(PolicyFileError, match="not an emp-task file"):
        Task.load(tmp_path / "f.json")
    nokey = {k: v for k, v in d.items() if k != "end"}
    (tmp_path / "k.json").write_text(json.dumps(nokey))
    with pytest.raises(PolicyFileError, match="malformed task file"):
        Task.load(tmp_path / "k.json")
    short = dict(d, end={"object": "end_object", "keypose": [0, 0, 0]})
    (tmp_path / "s.json").write_text(json.dumps(short))
    with pytest.raises(PolicyFileError, match=r"invalid task file.*shape \(7,\)"):
        Task.load(tmp_path / "s.json")
    (tmp_path / "t.yaml").write_text("a: [1, 2\n")
    with pytest.raises(PolicyFileError, match="cannot read task file"):
        Task.load(tmp_path / "t.yaml")
    with pytest.raises(PolicyFileError, match="not found"):
        Task.load(tmp_path / "missing.yaml")
    with pytest.raises(InvalidInputError, match="gives no nominal pose"):
        Task(task.start, task.end, {"end_object": np.r_[0, 0, 0, 0, 0, 0, 1.0]})
    with pytest.raises(InvalidInputError, match="'robot' or 'object'"):
        StartConstraint("table")
    with pytest.raises(InvalidInputError, match="non-empty object name"):
        EndConstraint("", np.r_[0, 0, 0, 0, 0, 0, 1.0])


def test_pose_composition_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(10):
        a = np.concatenate([rng.normal(size=3), rng.normal(size=4)])
        a[3:] /= np.linalg.norm(a[3:])
        c = np.concatenate([rng.normal(size=3), rng.normal(size=4)])
        c[3:] /= np.linalg.norm(c[3:])
        rel = relative_pose(c, a)
        back = compose_poses(a, rel)
        np.testing.assert_allclose(back[:3], c[:3], atol=1e-12)
        assert quaternion_distance(back[3:], c[3:]) < 1e-7


# ----------------------------------------------------------------------------- EMP basics


def test_identity_poses_return_the_nominal_policy(synthetic):
    demo, policy, task = synthetic
    emp = ElasticMotionPolicy(policy, demo, task)
    res = emp.adapt(dict(task.nominal_object_poses))
    assert res.report.ok, res.report.reason
    assert res.report.certificate is not None and res.report.certificate.ok
    assert res.report.shape_error < 1e-12 and res.report.orientation_shape_error < 1e-12
    assert np.max(res.report.joint_displacement) < 1e-12
    assert_policies_close(res.policy, policy, geom_atol=1e-10, dyn_rtol=1e-5)
    # and the policy behaves the same: velocities at random poses
    rng = np.random.default_rng(2)
    for _ in range(20):
        p = np.concatenate(
            [
                demo.positions[rng.integers(demo.n_samples)] + rng.normal(scale=0.02, size=3),
                demo.quaternions[rng.integers(demo.n_samples)],
            ]
        )
        v0, w0 = policy.velocity(p)
        v1, w1 = res.policy.velocity(p)
        np.testing.assert_allclose(v1, v0, atol=1e-5 * (1 + np.linalg.norm(v0)))
        np.testing.assert_allclose(w1, w0, atol=1e-5 * (1 + np.linalg.norm(w0)))


def test_new_attractor_is_exactly_the_target_and_constraints_hold(synthetic):
    demo, policy, task = synthetic
    emp = ElasticMotionPolicy(policy, demo, task)
    rng = np.random.default_rng(3)
    nominal = task.nominal_object_poses
    for _ in range(5):
        poses = {k: moved(v, *random_delta(rng)) for k, v in nominal.items()}
        res = emp.adapt(poses)
        assert res.report.ok, res.report.reason
        target = compose_poses(poses["end_object"], task.end.keypose)
        np.testing.assert_allclose(res.policy.position.attractor, target[:3], atol=1e-12)
        assert quaternion_distance(res.policy.orientation.attractor, target[3:]) < 1e-7
        assert max(res.report.target_error) < 1e-7
        # the last Gaussian moved rigidly with the end object, the first with the start object
        _, R_e = _delta(target[3:], policy.attractor_pose[3:])
        start = compose_poses(poses["start_object"], task.start.keypose)
        _, R_s = _delta(start[3:], demo.quaternions[0])
        mu0, mu1 = policy.position.mixture.means, res.policy.position.mixture.means
        np.testing.assert_allclose(
            mu1[-1] - target[:3], R_e @ (mu0[-1] - policy.position.attractor), atol=1e-10
        )
        np.testing.assert_allclose(
            mu1[0] - start[:3], R_s @ (mu0[0] - demo.positions[0]), atol=1e-10
        )
        c0, c1 = policy.position.mixture.covariances, res.policy.position.mixture.covariances
        np.testing.assert_allclose(c1[-1], R_e @ c0[-1] @ R_e.T, atol=1e-12)
        np.testing.assert_allclose(c1[0], R_s @ c0[0] @ R_s.T, atol=1e-12)
        # orientation: last chart Gaussian rotated by R_e in the canonical chart of the target
        z0, z1 = policy.orientation.mixture.means, res.policy.orientation.mixture.means
        np.testing.assert_allclose(z1[-1], R_e @ z0[-1], atol=1e-10)
        assert emp.current_policy is res.policy
    assert emp.version == 5


def _delta(q_new, q_old):
    dq = quat_multiply(q_new, quat_conjugate(q_old))
    return dq, matrix_from_quaternion(dq / np.linalg.norm(dq))


def _frame_beside(ee_pose, offset, rotvec) -> np.ndarray:
    """An object frame ``offset`` [m] from ``ee_pose`` and turned by ``rotvec`` [rad]."""
    q = quat_multiply(quaternion_from_rotvec(rotvec), ee_pose[3:])
    return np.concatenate([np.asarray(ee_pose[:3]) + offset, q / np.linalg.norm(q)])


def _expected_ee2base(object2base, keypose) -> tuple[np.ndarray, np.ndarray]:
    """(position, quaternion) of ``object2base * keypose``, written out."""
    x = object2base[:3] + matrix_from_quaternion(object2base[3:]) @ keypose[:3]
    return x, quat_multiply(object2base[3:], keypose[3:])


@pytest.fixture(scope="module")
def offset_task(synthetic):
    """The synthetic task with object frames that are NOT the end-effector's start/end poses
    (10-16 cm away, turned by 0.9-1.2 rad): non-identity keyposes."""
    demo, policy, _ = synthetic
    objects = {
        "start_object": _frame_beside(demo.poses[0], [0.10, -0.05, 0.0], [0.3, 0.0, 0.8]),
        "end_object": _frame_beside(policy.attractor_pose, [-0.12, 0.08, -0.05], [0.0, -0.4, 1.1]),
    }
    task = task_from_demo(
        demo, objects, end_object="end_object", start_object="start_object",
        end_pose=policy.attractor_pose,
    )  # fmt: skip
    for kp in (task.start.keypose, task.end.keypose):
        assert np.linalg.norm(kp[:3]) > 0.1
        assert quaternion_distance(kp[3:], [0.0, 0.0, 0.0, 1.0]) > 0.8
    return demo, policy, task


def test_non_identity_keyposes_turn_with_their_objects(offset_task):
    demo, policy, task = offset_task
    emp = ElasticMotionPolicy(policy, demo, task)
    base = RigidObjectCentricPolicy(policy, task)
    rng = np.random.default_rng(21)
    nominal = task.nominal_object_poses
    for _ in range(4):
        # turned by 30-90 deg about the vertical (plus a tilt): a keypose offset that were
        # not rotated with its object would miss by 8-20 cm
        poses = {}
        for name, pose in nominal.items():
            t, dq = random_delta(rng, max_t=0.1)
            while quaternion_distance(dq, [0.0, 0.0, 0.0, 1.0]) < np.deg2rad(30.0):
                t, dq = random_delta(rng, max_t=0.1)
            poses[name] = moved(pose, t, dq)
        res = emp.adapt(poses)
        assert res.report.ok, res.report.reason
        x_t, q_t = _expected_ee2base(poses["end_object"], task.end.keypose)
        np.testing.assert_allclose(res.policy.position.attractor, x_t, atol=1e-12)
        assert quaternion_distance(res.policy.orientation.attractor, q_t) < 1e-7
        x_s, q_s = _expected_ee2base(poses["start_object"], task.start.keypose)
        np.testing.assert_allclose(res.report.start_pose[:3], x_s, atol=1e-12)
        assert quaternion_distance(res.report.start_pose[3:], q_s) < 1e-7
        # the keyposes are constant in the object frames
        kp_end = relative_pose(res.policy.attractor_pose, poses["end_object"])
        np.testing.assert_allclose(kp_end[:3], task.end.keypose[:3], atol=1e-10)
        assert quaternion_distance(kp_end[3:], task.end.keypose[3:]) < 1e-7
        # the rigid baseline's target is the same pose
        rb = base.adapt({"end_object": poses["end_object"]})
        assert rb.report.ok, rb.report.reason
        np.testing.assert_allclose(rb.policy.position.attractor, x_t, atol=1e-12)
        assert quaternion_distance(rb.policy.orientation.attractor, q_t) < 1e-7
    # an object inside the workspace whose keypose puts the target outside it
    obj = np.array(nominal["end_object"], dtype=float)
    obj[:3] = np.array([1.6, 0.0, 0.3]) - matrix_from_quaternion(obj[3:]) @ task.end.keypose[:3]
    assert np.all(np.abs(obj[:3]) < 1.5)  # DEFAULT_WORKSPACE: |x|, |y| < 1.5, -1 < z < 2
    for adapter, poses in (
        (emp, dict(nominal, end_object=obj)),
        (base, {"end_object": obj}),
    ):
        before = adapter.current_policy
        res = adapter.adapt(poses)
        assert not res.report.ok
        assert res.report.reason.startswith("target end-effector pose: position [1.6, ")
        assert "outside the workspace box" in res.report.reason
        assert res.policy is before and adapter.current_policy is before


def test_common_rigid_motion_matches_the_rigid_baseline(synthetic):
    """Moving start and end objects together: EMP = rigidly moved nominal (equivariance)."""
    demo, policy, task = synthetic
    emp = ElasticMotionPolicy(policy, demo, task)
    base = RigidObjectCentricPolicy(policy, task)
    rng = np.random.default_rng(4)
    t, dq = random_delta(rng)
    poses = {k: moved(v, t, dq) for k, v in task.nominal_object_poses.items()}
    # rotate both about the same point: move the start object as the end object's frame moves
    e_old = task.nominal_object_poses["end_object"]
    e_new = poses["end_object"]
    s_old = task.nominal_object_poses["start_object"]
    poses["start_object"] = compose_poses(e_new, relative_pose(s_old, e_old))
    r1 = emp.adapt(poses)
    r2 = base.adapt(poses)
    assert r1.report.ok and r2.report.ok
    assert r1.report.shape_error < 1e-9 and np.max(r1.report.elastic_displacement) < 1e-9
    assert_policies_close(r1.policy, r2.policy, geom_atol=1e-9, dyn_rtol=1e-3)


def test_adapt_does_not_modify_its_inputs(synthetic):
    demo, policy, task = synthetic
    emp = ElasticMotionPolicy(policy, demo, task)
    rng = np.random.default_rng(9)
    poses = {k: moved(v, *random_delta(rng)) for k, v in task.nominal_object_poses.items()}
    poses["end_object"][3:] *= 1.0 + 5e-4  # within tolerance: normalised on a copy
    copies = {k: v.copy() for k, v in poses.items()}
    robot = np.asarray(demo.poses[0]).copy()
    res = emp.adapt(poses, robot_pose=robot)
    assert res.report.ok
    for k, v in poses.items():
        np.testing.assert_array_equal(v, copies[k])
    np.testing.assert_array_equal(robot, demo.poses[0])
    assert not res.policy.position.A.flags.writeable


def test_small_pose_change_gives_a_small_policy_change(synthetic):
    demo, policy, task = synthetic
    emp = ElasticMotionPolicy(policy, demo, task, warm_start=False)
    poses = {k: v.copy() for k, v in task.nominal_object_poses.items()}
    poses["start_object"] = moved(
        poses["start_object"], np.array([1e-4, 0.0, 0.0]), quaternion_from_rotvec([0.0, 0.0, 1e-4])
    )
    res = emp.adapt(poses)
    assert res.report.ok
    assert np.max(res.report.joint_displacement) < 2e-4
    rng = np.random.default_rng(5)
    for _ in range(10):
        p = np.concatenate([demo.positions[rng.integers(demo.n_samples)], demo.quaternions[-1]])
        v0, _ = policy.velocity(p)
        v1, _ = res.policy.velocity(p)
        assert np.linalg.norm(v1 - v0) < 0.05 * (1e-3 + np.linalg.norm(v0))


def test_robot_start_constraint(synthetic):
    demo, policy, task = synthetic
    robot_task = Task(
        StartConstraint("robot"), task.end, {"end_object": task.nominal_object_poses["end_object"]}
    )
    emp = ElasticMotionPolicy(policy, demo, robot_task)
    # without a robot pose: the demo's start is kept
    r0 = emp.adapt(dict(robot_task.nominal_object_poses))
    assert r0.report.ok
    np.testing.assert_allclose(r0.report.start_pose, demo.poses[0], atol=1e-12)
    robot_pose = moved(
        np.asarray(demo.poses[0]),
        np.array([0.05, -0.1, 0.05]),
        quaternion_from_rotvec([0.0, 0.0, 0.5]),
    )
    r1 = emp.adapt(dict(robot_task.nominal_object_poses), robot_pose=robot_pose)
    assert r1.report.ok, r1.report.reason
    np.testing.assert_allclose(r1.report.start_pose, robot_pose, atol=1e-12)
    _, R_s = _delta(robot_pose[3:], demo.quaternions[0])
    mu0, mu1 = policy.position.mixture.means, r1.policy.position.mixture.means
    np.testing.assert_allclose(
        mu1[0] - robot_pose[:3], R_s @ (mu0[0] - demo.positions[0]), atol=1e-10
    )
    roll = r1.policy.rollout(robot_pose, dt=ROLLOUT_DT, max_steps=ROLLOUT_MAX_STEPS)
    assert roll.converged


def test_object_start_snaps_to_a_nearby_robot_pose(synthetic):
    demo, policy, task = synthetic
    emp = ElasticMotionPolicy(policy, demo, task)
    poses = dict(task.nominal_object_poses)
    start = compose_poses(poses["start_object"], task.start.keypose)
    near = moved(start, np.array([0.0, 0.0, 0.004]), quaternion_from_rotvec([0.0, 0.02, 0.0]))
    r = emp.adapt(poses, robot_pose=near)
    assert r.report.ok, r.report.reason
    np.testing.assert_allclose(r.report.start_pose, near, atol=1e-12)  # the robot is the start
    mu0, mu1 = policy.position.mixture.means, r.policy.position.mixture.means
    assert np.linalg.norm((mu1[0] - mu0[0]) - (near[:3] - start[:3])) < 2e-3  # moved with it
    far = moved(start, np.array([0.0, 0.0, 0.05]), quaternion_from_rotvec([0.0, 0.0, 0.0]))
    r = emp.adapt(poses, robot_pose=far)
    np.testing.assert_allclose(r.report.start_pose[:3], start[:3], atol=1e-9)  # object start
    off = ElasticMotionPolicy(policy, demo, task, start_snap=(0.0, 0.0))
    r = off.adapt(poses, robot_pose=near)
    np.testing.assert_allclose(r.report.start_pose[:3], start[:3], atol=1e-9)
    with pytest.raises(InvalidInputError, match="start_snap"):
        ElasticMotionPolicy(policy, demo, task, start_snap=(-1.0, 0.0))


# ----------------------------------------------------------------------------- failures


def test_failure_injection_keeps_the_last_valid_policy(synthetic):
    demo, policy, task = synthetic
    emp = ElasticMotionPolicy(policy, demo, task)
    good = {
        k: moved(v, np.array([0.05, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))
        for k, v in task.nominal_object_poses.items()
    }
    first = emp.adapt(good)
    assert first.report.ok
    valid = emp.current_policy
    nan_pose = dict(good, end_object=np.full(7, np.nan))
    unnormalised = dict(
        good, end_object=np.r_[good["end_object"][:3], 1.5 * good["end_object"][3:]]
    )
    far = dict(good, start_object=np.r_[100.0, 0.0, 0.0, good["start_object"][3:]])
    below = dict(good, end_object=np.r_[0.4, 0.0, -1.2, good["end_object"][3:]])
    cases = [
        (nan_pose, "NaN/inf"),
        (unnormalised, "quaternion norm 1.5"),
        (far, "outside the workspace box"),
        (below, r"object 'end_object': position \[0.4, 0.0, -1.2\] m is outside the workspace"),
        ({"end_object": good["end_object"]}, "no pose given for object 'start_object'"),
        (dict(good, end_object=np.zeros(3)), r"shape \(7,\)"),
        ([1, 2, 3], "must be a mapping"),
        (dict(good, end_object="abc"), "not a numeric pose"),
    ]
    for poses, match in cases:
        res = emp.adapt(poses)
        assert isinstance(res, AdaptationResult)
        assert not res.report.ok
        assert res.report.reason and __import__("re").search(match, res.report.reason), (
            res.report.reason
        )
        assert res.policy is valid and emp.current_policy is valid
        assert res.report.certificate is None
    # a small quaternion-norm error is tolerated (renormalised)
    slightly = dict(
        good, end_object=np.r_[good["end_object"][:3], (1 + 1e-4) * good["end_object"][3:]]
    )
    assert emp.adapt(slightly).report.ok
    # robot pose checks on a robot-start task
    robot_task = Task(
        StartConstraint("robot"), task.end, {"end_object": task.nominal_object_poses["end_object"]}
    )
    emp2 = ElasticMotionPolicy(policy, demo, robot_task)
    res = emp2.adapt({"end_object": good["end_object"]}, robot_pose=np.full(7, np.nan))
    assert not res.report.ok and "robot pose" in res.report.reason and res.policy is policy
    # strict mode raises
    strict = ElasticMotionPolicy(policy, demo, task, raise_on_failure=True)
    with pytest.raises(AdaptationError, match="NaN/inf"):
        strict.adapt(nan_pose)


def test_solver_and_certificate_failures_never_serve_an_uncertified_policy(synthetic, monkeypatch):
    demo, policy, task = synthetic
    import emp_core.adapt.elastic as elastic_module
    import emp_core.ds.certificate as certificate_module
    import emp_core.ds.lmi as lmi_module

    emp = ElasticMotionPolicy(policy, demo, task)
    poses = {
        k: moved(v, np.array([0.0, 0.05, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]))
        for k, v in task.nominal_object_poses.items()
    }

    def broken_solver(*args, **kwargs):
        raise OptimizationError("injected solver failure")

    monkeypatch.setattr(lmi_module, "fit_lpv_matrices", broken_solver)
    res = emp.adapt(poses)
    assert not res.report.ok and "injected solver failure" in res.report.reason
    assert res.policy is policy
    monkeypatch.undo()

    real_certify = certificate_module.certify

    def failing_certify(p, **kw):
        rep = real_certify(p, **kw)
        return type(rep)(
            False,
            rep.position_lmi,
            rep.orientation_lmi,
            rep.position_vdot_max,
            rep.orientation_vdot_max,
            rep.n_samples,
            ("injected certificate failure",),
        )

    monkeypatch.setattr(elastic_module, "certify", failing_certify)
    res = emp.adapt(poses)
    assert not res.report.ok and "injected certificate failure" in res.report.reason
    assert res.policy is policy and emp.current_policy is policy
    monkeypatch.undo()
    assert emp.adapt(poses).report.ok

    # the rigid baseline: a rigidly moved policy that fails its certificate is not served
    import emp_core.adapt.baseline as baseline_module

    base = RigidObjectCentricPolicy(policy, task)
    end_only = {"end_object": poses["end_object"]}
    first = base.adapt(end_only)
    assert first.report.ok and base.current_policy is first.policy
    monkeypatch.setattr(baseline_module, "certify", failing_certify)
    res = base.adapt(end_only)
    assert not res.report.ok and "injected certificate failure" in res.report.reason
    assert res.policy is first.policy and base.current_policy is first.policy
    assert res.report.certificate is None
    assert base.version == 1


def test_constructor_checks(synthetic):
    demo, policy, task = synthetic
    with pytest.raises(InvalidInputError, match="Expected an Se3Policy"):
        ElasticMotionPolicy("policy", demo, task)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="Expected a Task"):
        ElasticMotionPolicy(policy, demo, {"end": "x"})  # type: ignore[arg-type]
    shifted = Task(
        task.start,
        EndConstraint("end_object", np.r_[0.01, 0, 0, 0, 0, 0, 1.0]),
        dict(task.nominal_object_poses),
    )
    with pytest.raises(InvalidInputError, match="nominal end pose differs"):
        ElasticMotionPolicy(policy, demo, shifted)
    with pytest.raises(InvalidInputError, match="workspace"):
        ElasticMotionPolicy(policy, demo, task, workspace=((0, 0, 0), (-1, 1, 1)))
    with pytest.raises(InvalidInputError, match="max_samples >= 2 K"):
        ElasticMotionPolicy(policy, demo, task, max_samples=3)
    with pytest.raises(InvalidInputError, match="position_eps > 0"):
        ElasticMotionPolicy(policy, demo, task, position_eps=-1.0)


def test_subsampled_relearning_still_adapts(synthetic):
    demo, policy, task = synthetic
    emp = ElasticMotionPolicy(policy, demo, task, max_samples=150)
    rng = np.random.default_rng(6)
    poses = {k: moved(v, *random_delta(rng)) for k, v in task.nominal_object_poses.items()}
    res = emp.adapt(poses)
    assert res.report.ok, res.report.reason
    roll = res.policy.rollout(res.report.start_pose, dt=ROLLOUT_DT, max_steps=ROLLOUT_MAX_STEPS)
    assert roll.converged


# ----------------------------------------------------------------------------- baseline


def test_rigid_baseline_is_equivariant(synthetic):
    demo, policy, task = synthetic
    base = RigidObjectCentricPolicy(policy, task)
    rng = np.random.default_rng(7)
    for _ in range(3):
        t, dq = random_delta(rng)
        poses = {"end_object": moved(task.nominal_object_poses["end_object"], t, dq)}
        res = base.adapt(poses)
        assert res.report.ok and res.report.certificate.ok
        target = compose_poses(poses["end_object"], task.end.keypose)
        np.testing.assert_allclose(res.policy.position.attractor, target[:3], atol=1e-12)
        assert quaternion_distance(res.policy.orientation.attractor, target[3:]) < 1e-7
        dq_e, R = _delta(target[3:], policy.attractor_pose[3:])
        np.testing.assert_allclose(
            np.linalg.eigvalsh(res.policy.position.P),
            np.linalg.eigvalsh(policy.position.P),
            atol=1e-12,
        )
        for _ in range(10):
            x = demo.positions[rng.integers(demo.n_samples)] + rng.normal(scale=0.02, size=3)
            q = demo.quaternions[rng.integers(demo.n_samples)]
            v0, w0 = policy.velocity(np.r_[x, q])
            x1 = R @ (x - policy.position.attractor) + target[:3]
            q1 = quat_multiply(dq_e, q)
            v1, w1 = res.policy.velocity(np.r_[x1, q1 / np.linalg.norm(q1)])
            np.testing.assert_allclose(v1, R @ v0, atol=1e-10)
            np.testing.assert_allclose(w1, R @ w0, atol=1e-8)
    bad = base.adapt({"end_object": np.full(7, np.nan)})
    assert not bad.report.ok and bad.policy is base.current_policy
    # the helper alone
    moved_policy = rigid_transform_policy(policy, policy.attractor_pose)
    assert_policies_close(moved_policy, policy, geom_atol=1e-12, dyn_rtol=1e-12)


# ----------------------------------------------------------------------------- K extremes


@pytest.mark.parametrize("K", [2, 20])
def test_extreme_number_of_gaussians(K, synthetic):
    demo, _, _ = synthetic
    policy = _fit(demo, n_components=K)
    assert policy.n_components == K
    task = make_task(demo, policy)
    emp = ElasticMotionPolicy(policy, demo, task)
    ident = emp.adapt(dict(task.nominal_object_poses))
    assert ident.report.ok
    assert_policies_close(ident.policy, policy, geom_atol=1e-10, dyn_rtol=1e-5)
    rng = np.random.default_rng(8)
    for _ in range(4):
        poses = {k: moved(v, *random_delta(rng)) for k, v in task.nominal_object_poses.items()}
        res = emp.adapt(poses)
        assert res.report.ok, res.report.reason
        roll = res.policy.rollout(res.report.start_pose, dt=ROLLOUT_DT, max_steps=ROLLOUT_MAX_STEPS)
        assert roll.converged, (roll.status, roll.position_error, roll.orientation_error)


# ----------------------------------------------------------------------------- acceptance


@pytest.mark.data
@pytest.mark.parametrize("name", list(DEMOS))
def test_acceptance_on_real_demonstrations(name, real_demos):
    demo, policy, task = real_demos[name]
    emp = ElasticMotionPolicy(policy, demo, task)
    rng = np.random.default_rng(100)
    nominal = task.nominal_object_poses
    R_end0 = matrix_from_quaternion(nominal["end_object"][3:])
    demo_dir = R_end0.T @ approach_direction(np.asarray(demo.positions), policy.position.attractor)
    nominal_roll = policy.rollout(demo.poses[0], dt=ROLLOUT_DT, max_steps=ROLLOUT_MAX_STEPS)
    nominal_err = angle_deg(
        R_end0.T @ approach_direction(nominal_roll.poses[:, :3], policy.position.attractor),
        demo_dir,
    )
    nominal_dir = R_end0.T @ approach_direction(
        nominal_roll.poses[:, :3], policy.position.attractor
    )
    pos_err, ori_err, app_err, app_nom, shape, oshape, lat = [], [], [], [], [], [], []
    for _ in range(N_POSES):
        poses = {k: moved(v, *random_delta(rng)) for k, v in nominal.items()}
        res = emp.adapt(poses)
        assert res.report.ok, res.report.reason
        assert res.report.certificate.ok
        start = res.report.start_pose
        target = compose_poses(poses["end_object"], task.end.keypose)
        roll = res.policy.rollout(start, dt=ROLLOUT_DT, max_steps=ROLLOUT_MAX_STEPS)
        assert roll.converged, (roll.status, roll.position_error, roll.orientation_error)
        final = roll.poses[-1]
        pos_err.append(float(np.linalg.norm(final[:3] - target[:3])))
        ori_err.append(float(quaternion_distance(final[3:], target[3:])))
        R_end = matrix_from_quaternion(poses["end_object"][3:])
        d = R_end.T @ approach_direction(roll.poses[:, :3], target[:3])
        app_err.append(angle_deg(d, demo_dir))
        app_nom.append(angle_deg(d, nominal_dir))
        shape.append(res.report.shape_error)
        oshape.append(res.report.orientation_shape_error)
        lat.append(res.report.latency_s)
    n_within = int(np.sum(np.asarray(app_nom) < APPROACH_TOL_DEG))
    print(
        f"\n[{name}] K={policy.n_components}: max final error {max(pos_err) * 1e3:.3f} mm / "
        f"{np.rad2deg(max(ori_err)):.3f} deg; approach angle error max {max(app_err):.2f} deg "
        f"(nominal policy {nominal_err:.2f} deg; adapted vs nominal max {max(app_nom):.2f}, "
        f"within {APPROACH_TOL_DEG:g} deg: {n_within}/{N_POSES}) "
        f"(median {np.median(app_err):.2f}); shape error median {np.median(shape):.3f} "
        f"max {max(shape):.3f}; "
        f"orientation shape error median {np.median(oshape):.3f}; "
        f"adapt p50 {np.median(lat) * 1e3:.2f} ms"
    )
    assert max(pos_err) < POS_TOL
    assert max(ori_err) < ORI_TOL
    if nominal_err < APPROACH_TOL_DEG:
        assert np.median(app_nom) < APPROACH_MEDIAN_DEG
        assert np.mean(np.asarray(app_nom) < APPROACH_TOL_DEG) >= APPROACH_MIN_SHARE
    else:
        assert name == "pouring", (
            f"the nominal policy misses the demo's approach by {nominal_err:.1f} deg"
        )
    assert all(np.isfinite(shape)) and all(np.isfinite(oshape))


def test_scalar_pose_helpers_equal_the_array_versions():
    # the update's hot path composes single poses on Python floats and differentiates the
    # moved samples with precomputed coefficients: the same as the generic helpers
    from emp_core.adapt.samples import TimeDerivative as _TimeDerivative
    from emp_core.geometry.poses import compose_poses_floats as _compose_pose
    from emp_core.geometry.poses import rotation_delta as _rotation_delta
    from emp_core.geometry.rotations import matrix_from_quaternion, quat_conjugate, quat_multiply
    rng = np.random.default_rng(11)
    for _ in range(20):
        qa, qb = rng.normal(size=(2, 4))
        qa /= np.linalg.norm(qa)
        qb /= np.linalg.norm(qb)
        a2b = np.concatenate([rng.normal(size=3), qa])
        c2a = np.concatenate([rng.normal(size=3), qb])
        np.testing.assert_allclose(_compose_pose(a2b, c2a), compose_poses(a2b, c2a), atol=1e-15)
        dq, R = _rotation_delta(qa, qb)
        ref = quat_multiply(qa, quat_conjugate(qb))
        np.testing.assert_allclose(dq, ref / np.linalg.norm(ref), atol=1e-15)
        np.testing.assert_allclose(R, matrix_from_quaternion(dq), atol=1e-15)
    F = rng.normal(size=(40, 3))
    for t in (np.arange(40) * 0.01, np.cumsum(rng.uniform(0.005, 0.02, size=40))):
        np.testing.assert_array_equal(_TimeDerivative(t)(F), np.gradient(F, t, axis=0))

"""The compiled point evaluation of a served policy equals the policy's numpy code."""

import dataclasses
import gc
import os
import subprocess
import sys
import weakref

import numpy as np
import pytest

from emp_core.data.datasets import load_demo
from emp_core.data.preprocess import preprocess
from emp_core.ds import serve_kernels
from emp_core.ds.policy import Se3Policy
from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec

DEMO_FILES = ["book_placing.h5", "pouring_clfd.npy"]


@pytest.fixture(scope="module")
def policies(datasets_dir):
    return [Se3Policy.fit(preprocess(load_demo(datasets_dir / "se3_demos" / n))) for n in DEMO_FILES]


def _random_poses(policy, rng, n):
    """Poses around the attractor: positions within ~0.3 m, rotations up to ~170 deg, plus
    the attractor itself (zero chart point, zero velocity) and the opposite quaternion sign."""
    att = policy.attractor_pose
    out = [att.copy(), np.concatenate([att[:3], -att[3:]])]
    for _ in range(n):
        x = att[:3] + rng.normal(scale=0.15, size=3)
        axis = rng.normal(size=3)
        angle = rng.uniform(0.0, 3.0) if rng.uniform() < 0.8 else rng.uniform(0.0, 1e-7)
        dq = quaternion_from_rotvec(axis / np.linalg.norm(axis) * angle)
        q = quat_multiply(dq, att[3:])
        if rng.uniform() < 0.5:
            q = -q
        out.append(np.concatenate([x, q / np.linalg.norm(q)]))
    return out


@pytest.mark.skipif(not serve_kernels.AVAILABLE, reason="numba not available")
def test_compiled_twist_equals_numpy_policy(policies):
    rng = np.random.default_rng(7)
    out = np.empty(6)
    worst = 0.0
    for policy in policies:
        for pose in _random_poses(policy, rng, 300):
            serve_kernels.twist_into(policy, pose, out)
            v, w = policy.velocity(pose)
            ref = np.concatenate([v, w])
            err = np.max(np.abs(out - ref)) / max(1.0, np.max(np.abs(ref)))
            worst = max(worst, err)
    assert worst < 1e-12, worst


@pytest.mark.skipif(not serve_kernels.AVAILABLE, reason="numba not available")
def test_tables_follow_the_policy_and_are_not_kept(policies):
    a, b = policies
    pose = a.attractor_pose + np.array([0.05, -0.02, 0.03, 0, 0, 0, 0])
    out_a, out_b = np.empty(6), np.empty(6)
    serve_kernels.twist_into(a, pose, out_a)
    serve_kernels.twist_into(b, pose, out_b)
    assert not np.allclose(out_a, out_b)  # each policy its own tables
    np.testing.assert_allclose(out_a, np.concatenate(a.velocity(pose)), rtol=1e-12, atol=1e-14)
    moved = dataclasses.replace(a)  # equal arrays, another object
    serve_kernels.twist_into(moved, pose, out_b)
    np.testing.assert_array_equal(out_a, out_b)
    ref = weakref.ref(moved)
    del moved
    gc.collect()
    assert ref() is None  # the tables cache does not keep a replaced policy alive

def test_pose_is_not_modified(policies):
    policy = policies[0]
    pose = policy.attractor_pose + np.array([0.05, 0.0, 0.0, 0, 0, 0, 0])
    before = pose.copy()
    serve_kernels.twist_into(policy, pose, np.empty(6))
    np.testing.assert_array_equal(pose, before)


def test_tables_refuse_a_non_se3_policy(policies):
    class Planar:
        position = policies[0].position
        orientation = type("O", (), {"attractor": np.zeros(3)})()
        orientation_dt = 0.01

    with pytest.raises(ValueError, match="Expected a 3-D position DS"):
        serve_kernels.PointTables.of(Planar())


def test_numpy_fallback_with_emp_numba_0():
    code = (
        "import numpy as np\n"
        "from emp_core.ds import serve_kernels as s\n"
        "from emp_core.data.synthetic import generate_demo\n"
        "from emp_core.ds.policy import Se3Policy\n"
        "assert not s.AVAILABLE\n"
        "p = Se3Policy.fit(generate_demo(seed=3))\n"
        "pose = p.attractor_pose + np.array([0.05, 0.01, 0, 0, 0, 0, 0])\n"
        "out = np.empty(6); s.twist_into(p, pose, out)\n"
        "v, w = p.velocity(pose)\n"
        "assert np.array_equal(out, np.concatenate([v, w])), out\n"
        "s.warm_up()\n"
        "print('ok')\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "EMP_NUMBA": "0"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


@pytest.mark.skipif(not serve_kernels.AVAILABLE, reason="numba not available")
def test_packed_tables_give_the_kernel_s_values_bit_for_bit(policies):
    """twist_into passes the tables as one array (se3_twist_packed): the same kernel on the
    same numbers as the fifteen-argument call."""
    rng = np.random.default_rng(9)
    for policy in policies:
        t = serve_kernels.PointTables.of(policy)
        for pose in _random_poses(policy, rng, 100):
            a, b = np.empty(6), np.empty(6)
            t.twist_into(pose, a)
            serve_kernels.se3_twist(
                pose, t.x_means, t.x_linv, t.x_log_norm, t.x_A, t.x_att, t.q_means, t.q_linv,
                t.q_log_norm, t.q_A, t.q_att, t.q_basis_t, t.dt, b, np.empty_like(t.scratch),
            )  # fmt: skip
            np.testing.assert_array_equal(a, b)

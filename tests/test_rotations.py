import numpy as np
import pytest

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import (
    check_pose,
    check_quaternion,
    check_quaternions,
    invert_transform,
    make_sign_continuous,
    matrix_from_quaternion,
    pose_from_transform,
    quat_conjugate,
    quat_multiply,
    quat_wxyz_from_xyzw,
    quat_xyzw_from_wxyz,
    quaternion_distance,
    quaternion_from_matrix,
    quaternion_from_rotvec,
    rotvec_from_quaternion,
    transform_from_pose,
)


def random_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_matrix_quaternion_round_trip_and_product():
    rng = np.random.default_rng(1)
    Q = random_quaternions(rng, 200)
    R = matrix_from_quaternion(Q)
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    Q2 = quaternion_from_matrix(R)
    assert np.all(Q2[:, 3] >= 0)
    assert np.allclose(np.abs(np.sum(Q * Q2, axis=1)), 1.0, atol=1e-12)
    P = random_quaternions(rng, 200)
    assert np.allclose(
        matrix_from_quaternion(quat_multiply(Q, P)), R @ matrix_from_quaternion(P), atol=1e-12
    )
    ident = quat_multiply(Q, quat_conjugate(Q))
    assert np.allclose(ident, [0, 0, 0, 1], atol=1e-12)


def test_rotvec_round_trip_safe_at_zero():
    rng = np.random.default_rng(2)
    v = rng.normal(size=(100, 3))
    v *= rng.uniform(0, np.pi - 1e-3, size=(100, 1)) / np.linalg.norm(v, axis=1, keepdims=True)
    assert np.allclose(rotvec_from_quaternion(quaternion_from_rotvec(v)), v, atol=1e-10)
    assert np.allclose(quaternion_from_rotvec(np.zeros(3)), [0, 0, 0, 1])
    assert np.allclose(rotvec_from_quaternion(np.array([0, 0, 0, 1.0])), 0)
    assert np.all(np.isfinite(rotvec_from_quaternion(np.array([0, 0, 0, -1.0]))))
    # q and -q are the same rotation
    q = quaternion_from_rotvec(v[0])
    assert np.allclose(rotvec_from_quaternion(-q), v[0], atol=1e-10)


def test_sign_continuity_and_distance():
    rng = np.random.default_rng(3)
    q = quaternion_from_rotvec(np.linspace([0, 0, 0], [0, 0, 2.5], 50))
    flipped = q * np.where(rng.random(50) < 0.5, -1, 1)[:, None]
    before = flipped.copy()
    cont = make_sign_continuous(flipped)
    assert np.array_equal(flipped, before)  # caller's array untouched
    assert np.all(np.sum(cont[1:] * cont[:-1], axis=1) >= 0)
    assert quaternion_distance(q[0], -q[0]) == pytest.approx(0.0, abs=1e-7)
    assert quaternion_distance(q[0], q[-1]) == pytest.approx(2.5, abs=1e-9)


def test_transforms_round_trip():
    rng = np.random.default_rng(4)
    pose = np.concatenate([rng.normal(size=3), random_quaternions(rng, 1)[0]])
    T = transform_from_pose(pose)
    p2 = pose_from_transform(T)
    assert np.allclose(p2[:3], pose[:3])
    assert quaternion_distance(p2[3:], pose[3:]) < 1e-7
    assert np.allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)


def test_scalar_order_converters():
    q = np.array([0.1, 0.2, 0.3, 0.9])
    assert np.allclose(quat_xyzw_from_wxyz(quat_wxyz_from_xyzw(q)), q)
    assert np.allclose(quat_wxyz_from_xyzw(q), [0.9, 0.1, 0.2, 0.3])


def test_bad_input_errors():
    with pytest.raises(InvalidInputError, match="shape \\(4,\\)"):
        check_quaternion([1, 0, 0])
    with pytest.raises(InvalidInputError, match="finite"):
        check_quaternion([np.nan, 0, 0, 1])
    with pytest.raises(InvalidInputError, match="non-zero"):
        check_quaternion([0, 0, 0, 0])
    with pytest.raises(InvalidInputError, match="unit"):
        check_quaternion([0, 0, 0, 2], normalize=False)
    with pytest.raises(InvalidInputError, match="shape \\(n, 4\\)"):
        check_quaternions(np.zeros(4))
    with pytest.raises(InvalidInputError, match="shape \\(7,\\)"):
        check_pose(np.zeros(6))
    assert np.allclose(check_quaternion([0, 0, 0, 2]), [0, 0, 0, 1])

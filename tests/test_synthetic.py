"""Tests of emp_core.data.synthetic: the built-in generated demonstrations."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.data.preprocess import preprocess
from emp_core.data.synthetic import DEMO_KINDS, generate_demo, minimum_jerk
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import (
    matrix_from_quaternion,
    quat_conjugate,
    quat_multiply,
    quaternion_distance,
    rotvec_from_quaternion,
)

SHOULDER = np.array([0.0, 0.0, 0.333])  # FR3 joint-2 axis height above fr3_link0


def _common_checks(d, dt=0.01):
    np.testing.assert_allclose(np.diff(d.t), dt, atol=1e-9)
    q = d.quaternions
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert np.min(np.sum(q[1:] * q[:-1], axis=1)) > 0.0
    assert q[-1, 3] >= 0.0
    reach = np.linalg.norm(d.positions - SHOULDER, axis=1)
    assert reach.max() < 0.75 and d.positions[:, 2].min() > 0.1  # inside the Franka workspace
    # starts and ends at rest (mean velocity over the first / last 0.05 s; the white
    # sensor noise makes single finite differences noisy at small dt)
    k = int(round(0.05 / dt))
    assert np.linalg.norm(d.positions[k] - d.positions[0]) / (k * dt) < 0.01
    assert np.linalg.norm(d.positions[-1] - d.positions[-1 - k]) / (k * dt) < 0.01
    assert np.linalg.norm(d.velocities(), axis=1).max() < 0.4


def test_minimum_jerk():
    s = np.linspace(-0.5, 1.5, 201)
    p = minimum_jerk(s)
    assert p[0] == 0.0 and p[-1] == 1.0 and minimum_jerk(np.array(0.5)) == pytest.approx(0.5)
    assert np.all(np.diff(p) >= 0.0)


def test_book_placing_geometry_and_timing():
    d = generate_demo("book_placing", seed=0)
    _common_checks(d)
    assert d.name == "synthetic/book_placing"
    assert 4.0 <= d.duration <= 5.0
    np.testing.assert_allclose(d.positions[0], [0.45, -0.25, 0.35], atol=0.005)
    np.testing.assert_allclose(d.positions[-1], [0.55, 0.20, 0.20], atol=0.005)
    assert 0.5 < d.path_length() < 0.7
    # one bell-shaped speed profile, peaking in the middle
    speed = np.linalg.norm(d.velocities(), axis=1)
    t_peak = d.t[np.argmax(speed)]
    assert 0.3 * d.duration < t_peak < 0.7 * d.duration
    assert 0.15 < speed.max() < 0.35


def test_book_placing_straight_final_approach():
    d = generate_demo("book_placing", seed=0)
    target = d.meta["target"]
    direction = d.meta["approach_direction"]
    last = d.t >= d.meta["approach_start_time"]
    seg = d.positions[last]
    assert np.linalg.norm(seg[0] - target) == pytest.approx(0.08, abs=0.003)
    along = (seg - target) @ direction
    lateral = np.linalg.norm((seg - target) - np.outer(along, direction), axis=1)
    assert lateral.max() < 1e-3  # straight along the fixed direction (sensor noise only)
    assert np.all(np.diff(along) > -2e-4)  # moving monotonically into the target
    # the orientation is fixed during the approach
    assert quaternion_distance(d.quaternions[last][0], d.quaternions[-1]) < np.radians(0.5)


def test_book_placing_rotation():
    d = generate_demo("book_placing", seed=0)
    assert np.radians(70) < d.rotation_angle() < np.radians(90)
    rv = rotvec_from_quaternion(quat_multiply(d.quaternions[-1], quat_conjugate(d.quaternions[0])))
    axis = rv / np.linalg.norm(rv)
    assert abs(axis[2]) > 0.8  # mostly about the vertical
    tilt = np.degrees(np.arccos(abs(axis[2])))
    assert 5.0 < tilt < 35.0  # plus some tilt
    # starts with the gripper pointing down
    assert matrix_from_quaternion(d.quaternions[0])[2, 2] < -0.99


def test_pouring():
    d = generate_demo("pouring", seed=0)
    _common_checks(d)
    assert 6.0 < d.duration < 7.5
    ang = quaternion_distance(d.quaternions[0], d.quaternions)
    assert np.radians(95) < ang.max() < np.radians(105)
    i = int(np.argmax(ang))
    rv = rotvec_from_quaternion(quat_multiply(d.quaternions[i], quat_conjugate(d.quaternions[0])))
    assert abs(rv[2]) / np.linalg.norm(rv) < 0.2  # about a horizontal axis
    assert d.rotation_angle() < np.radians(3)  # back upright at the end
    assert 0.35 < d.path_length() < 0.65


def test_reproducible_and_seeded():
    a = generate_demo("book_placing", seed=7)
    b = generate_demo("book_placing", seed=7)
    c = generate_demo("book_placing", seed=8)
    nominal = generate_demo("book_placing", seed=8, noise_scale=0.0)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.quaternions, b.quaternions)
    assert np.max(np.abs(a.positions - c.positions)) > 1e-4
    # noise is small: within 1 cm / 3 deg of the nominal motion
    assert np.max(np.linalg.norm(c.positions - nominal.positions, axis=1)) < 0.01
    assert np.max(quaternion_distance(c.quaternions, nominal.quaternions)) < np.radians(3)
    # the nominal motion is smooth: bounded acceleration and jerk (no curvature jump where
    # the curve meets the straight approach)
    acc = np.gradient(nominal.velocities(), nominal.t, axis=0)
    jerk = np.gradient(acc, nominal.t, axis=0)
    assert np.linalg.norm(acc, axis=1).max() < 1.5
    assert np.linalg.norm(jerk, axis=1).max() < 15.0


@pytest.mark.parametrize("kind", DEMO_KINDS)
def test_dt_and_preprocess(kind):
    d = generate_demo(kind, dt=0.005)
    _common_checks(d, dt=0.005)
    out = preprocess(d)
    np.testing.assert_allclose(np.diff(out.t), 0.01, atol=1e-9)
    assert out.duration < d.duration  # the holds are trimmed
    for arr in (d.t, d.positions, d.quaternions):
        assert not arr.flags.writeable


def test_errors():
    with pytest.raises(InvalidInputError, match="Unknown demo kind 'juggling'"):
        generate_demo("juggling")
    with pytest.raises(InvalidInputError, match=r"dt in \(0, 0.1\]"):
        generate_demo(dt=0.0)
    with pytest.raises(InvalidInputError, match=r"dt in \(0, 0.1\]"):
        generate_demo(dt=0.5)
    with pytest.raises(InvalidInputError, match="non-negative noise_scale"):
        generate_demo(noise_scale=-1.0)

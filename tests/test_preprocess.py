"""Tests of emp_core.data.preprocess and the Demonstration helpers it relies on."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.data.datasets import lasa_motion_names, load_demo, load_franka_h5, load_lasa
from emp_core.data.demonstration import Demonstration
from emp_core.data.preprocess import (
    check_demonstration,
    preprocess,
    resample,
    smooth,
    total_rotation,
    trim_still,
)
from emp_core.exceptions import DemonstrationError, InvalidInputError
from emp_core.geometry.rotations import (
    quat_multiply,
    quaternion_distance,
    quaternion_from_rotvec,
)

Z = np.array([0.0, 0.0, 1.0])
Q0 = quaternion_from_rotvec([np.pi, 0.0, 0.0])  # gripper pointing down


def _rotating(t: np.ndarray, rate: float = 0.8, axis=Z) -> np.ndarray:
    """q(t) = exp(rate * t * axis) * Q0: constant world-frame angular velocity."""
    return quat_multiply(quaternion_from_rotvec(np.outer(rate * t, axis)), Q0)


def _still_move_still(dt: float = 0.01, noise: float = 0.0, seed: int = 0) -> Demonstration:
    """1 s still, 2 s minimum-jerk move of 0.3 m with 1 rad about z, 1 s still."""
    t = np.arange(0.0, 4.0 + 1e-9, dt)
    s = np.clip(t - 1.0, 0.0, 2.0) / 2.0
    phase = s**3 * (10 - 15 * s + 6 * s**2)
    x = np.stack([0.4 + 0.3 * phase, 0.1 * np.ones_like(t), 0.3 * np.ones_like(t)], axis=1)
    q = quat_multiply(quaternion_from_rotvec(np.outer(phase, Z)), Q0)
    rng = np.random.default_rng(seed)
    x = x + noise * rng.standard_normal(x.shape)
    return Demonstration.from_arrays(t, x, q, name="smm")


# --------------------------------------------------------------------------- Demonstration


def test_angular_velocities_world_frame():
    t = np.sort(np.random.default_rng(1).uniform(0.0, 2.0, 60))
    axis = np.array([0.3, -0.4, 0.866])
    axis /= np.linalg.norm(axis)
    q = _rotating(t, rate=1.3, axis=axis)
    q[::3] *= -1.0  # signs must not matter
    d = Demonstration.from_arrays(t, np.zeros((60, 3)), q)
    np.testing.assert_allclose(d.angular_velocities(), np.tile(1.3 * axis, (60, 1)), atol=1e-9)
    assert d.rotation_angle() == pytest.approx(1.3 * (t[-1] - t[0]), abs=1e-9)
    assert total_rotation(d) == pytest.approx(1.3 * (t[-1] - t[0]), abs=1e-9)


def test_path_length():
    t = np.linspace(0.0, 1.0, 11)
    d = Demonstration.from_arrays(t, np.outer(t, [0.3, 0.4, 0.0]))
    assert d.path_length() == pytest.approx(0.5, abs=1e-12)


# --------------------------------------------------------------------------- resample


def test_resample_uniform_grid_and_exact_for_smooth_motion():
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.005, 0.025, 200))  # irregular, like the Franka gaps
    x = np.stack([0.1 * t, 0.2 - 0.05 * t, 0.02 * t**2], axis=1)
    q = _rotating(t)
    q[50:120] *= -1.0
    d = Demonstration.from_arrays(t, x, q)
    r = resample(d, 0.01)
    np.testing.assert_allclose(np.diff(r.t), 0.01, rtol=0, atol=1e-9)
    assert r.t[-1] == d.t[-1]  # the grid ends on the last sample (the attractor)
    assert d.t[0] <= r.t[0] < d.t[0] + 0.01
    xr = np.stack([0.1 * r.t, 0.2 - 0.05 * r.t, 0.02 * r.t**2], axis=1)
    np.testing.assert_allclose(r.positions, xr, atol=1e-9)  # cubic spline exact on quadratics
    # slerp of a constant-rate rotation is exact; signs are continuous
    np.testing.assert_allclose(quaternion_distance(r.quaternions, _rotating(r.t)), 0.0, atol=1e-7)
    assert np.min(np.sum(r.quaternions[1:] * r.quaternions[:-1], axis=1)) > 0.0
    for method in ("linear", "pchip"):
        rm = resample(d, 0.02, method=method)
        np.testing.assert_allclose(np.diff(rm.t), 0.02, atol=1e-9)
        np.testing.assert_allclose(rm.positions[:, 0], 0.1 * rm.t, atol=1e-9)  # linear axis


def test_resample_does_not_mutate_and_is_read_only():
    t = np.linspace(0.0, 2.0, 101)
    x = np.outer(t, [0.1, 0.0, 0.0])
    q = _rotating(t)
    t0, x0, q0 = t.copy(), x.copy(), q.copy()
    d = Demonstration.from_arrays(t, x, q)
    out = preprocess(d, dt=0.015)
    for a, b in ((t, t0), (x, x0), (q, q0)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(d.positions, x0)
    assert out is not d
    for arr in (out.t, out.positions, out.quaternions):
        assert not arr.flags.writeable
        with pytest.raises(ValueError):
            arr[0] = 0.0


def test_resample_errors():
    d = _still_move_still()
    with pytest.raises(InvalidInputError, match=r"positive dt \[s\]"):
        resample(d, 0.0)
    with pytest.raises(InvalidInputError, match=r"positive dt \[s\]"):
        resample(d, float("nan"))
    with pytest.raises(InvalidInputError, match="Expected method"):
        resample(d, 0.01, method="quintic")
    with pytest.raises(DemonstrationError, match="too short to resample"):
        resample(d, 1.0)
    with pytest.raises(InvalidInputError, match="Expected a Demonstration"):
        resample(np.zeros((10, 3)), 0.01)


# --------------------------------------------------------------------------- trim


def test_trim_still_removes_still_parts():
    for noise in (0.0, 5e-5):
        d = _still_move_still(noise=noise)
        tr = trim_still(d)
        # the move spans t in [1, 3]; min-jerk is slower than 1 cm/s for its first/last 0.09 s
        assert 1.0 <= tr.t[0] < 1.25 and 2.75 < tr.t[-1] <= 3.0, (noise, tr.t[0], tr.t[-1])
        assert tr.path_length() > 0.99 * 0.3
        assert tr.meta["preprocessing"][-1]["step"] == "trim_still"
        assert d.n_samples == 401  # input untouched


def test_trim_keeps_rotation_in_place():
    t = np.arange(0.0, 3.0, 0.01)
    s = np.clip(t - 1.0, 0.0, 1.0)
    q = quat_multiply(quaternion_from_rotvec(np.outer(1.5 * s**2 * (3 - 2 * s), Z)), Q0)
    d = Demonstration.from_arrays(t, np.tile([0.5, 0.0, 0.3], (len(t), 1)), q)
    tr = trim_still(d)
    assert 0.95 <= tr.t[0] < 1.2 and 1.8 < tr.t[-1] <= 2.05
    assert tr.rotation_angle() == pytest.approx(1.5, abs=0.01)


def test_trim_slices_per_sample_meta_and_gripper():
    d0 = _still_move_still()
    joint = np.arange(d0.n_samples * 7, dtype=float).reshape(-1, 7)
    joint.setflags(write=False)
    grip = d0.t > 2.0
    d = Demonstration(
        t=d0.t,
        positions=d0.positions,
        quaternions=d0.quaternions,
        gripper=grip,
        name="g",
        meta={"q": joint, "note": "x"},
    )
    tr = trim_still(d)
    i0, i1 = tr.meta["preprocessing"][-1]["kept"]
    np.testing.assert_array_equal(tr.meta["q"], joint[i0 : i1 + 1])
    np.testing.assert_array_equal(tr.gripper, grip[i0 : i1 + 1])
    assert tr.meta["note"] == "x"
    r = resample(tr, 0.02)
    assert "q" not in r.meta and r.meta["note"] == "x"
    assert r.gripper.shape == (r.n_samples,) and r.gripper[-1] and not r.gripper[0]


def test_trim_errors():
    t = np.arange(0.0, 2.0, 0.01)
    still = Demonstration.from_arrays(t, np.tile([0.5, 0.0, 0.3], (len(t), 1)))
    with pytest.raises(DemonstrationError, match="has no motion: speed never exceeds"):
        trim_still(still)
    with pytest.raises(DemonstrationError, match="has no motion: path length"):
        preprocess(still)
    blip = np.tile([0.5, 0.0, 0.3], (len(t), 1))
    blip[100:, 0] += 0.02  # a 2 cm jump between two samples: moving for 3 samples only
    with pytest.raises(DemonstrationError, match="too short after trimming"):
        trim_still(Demonstration.from_arrays(t, blip), margin_samples=0, filter_window_s=0.0)
    with pytest.raises(InvalidInputError, match="non-negative speed_threshold"):
        trim_still(still, speed_threshold=-1.0)
    with pytest.raises(InvalidInputError, match="margin_samples >= 0"):
        trim_still(still, margin_samples=-1)


# --------------------------------------------------------------------------- smooth


def test_smooth_preserves_polynomials_and_constant_rotation():
    t = np.arange(0.0, 2.0, 0.01)
    x = np.stack([t**3 - t, 0.5 * t**2, np.ones_like(t)], axis=1) * 0.1
    q = _rotating(t, rate=1.1, axis=np.array([0.0, 0.6, 0.8]))
    d = Demonstration.from_arrays(t, x, q)
    s = smooth(d, window_s=0.2, polyorder=3)
    np.testing.assert_allclose(s.positions, x, atol=1e-12)
    np.testing.assert_allclose(quaternion_distance(s.quaternions, q), 0.0, atol=1e-7)
    np.testing.assert_array_equal(s.t, d.t)


def test_smooth_reduces_noise():
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 3.0, 0.01)
    x_true = np.stack([0.1 * np.sin(t), 0.1 * np.cos(t), 0.05 * t], axis=1)
    q_true = _rotating(t, rate=0.7)
    x = x_true + 1e-3 * rng.standard_normal(x_true.shape)
    q = quat_multiply(quaternion_from_rotvec(0.01 * rng.standard_normal((len(t), 3))), q_true)
    q[::7] *= -1.0
    s = smooth(Demonstration.from_arrays(t, x, q))
    err_before = np.sqrt(np.mean(np.sum((x - x_true) ** 2, axis=1)))
    err_after = np.sqrt(np.mean(np.sum((s.positions - x_true) ** 2, axis=1)))
    assert err_after < 0.5 * err_before
    ang_before = np.sqrt(np.mean(quaternion_distance(q, q_true) ** 2))
    ang_after = np.sqrt(np.mean(quaternion_distance(s.quaternions, q_true) ** 2))
    assert ang_after < 0.5 * ang_before
    np.testing.assert_allclose(np.linalg.norm(s.quaternions, axis=1), 1.0, atol=1e-12)
    assert np.min(np.sum(s.quaternions[1:] * s.quaternions[:-1], axis=1)) > 0.0


def test_smooth_errors():
    t = np.cumsum(np.r_[0.0, np.full(49, 0.01), 0.02, np.full(49, 0.01)])
    d = Demonstration.from_arrays(t, np.outer(t, [0.1, 0.0, 0.0]))
    with pytest.raises(InvalidInputError, match="needs uniformly sampled time stamps"):
        smooth(d)
    u = resample(d, 0.01)
    with pytest.raises(InvalidInputError, match="polyorder >= 1"):
        smooth(u, polyorder=0)
    with pytest.raises(InvalidInputError, match=r"positive window_s \[s\]"):
        smooth(u, window_s=-0.1)


# --------------------------------------------------------------------------- validation


def test_construction_errors():
    t = np.linspace(0.0, 1.0, 50)
    x = np.outer(t, [0.2, 0.0, 0.0])
    x_nan = x.copy()
    x_nan[12, 2] = np.nan
    with pytest.raises(
        DemonstrationError, match=r"positions contains NaN/inf \(first at sample 12\)"
    ):
        Demonstration.from_arrays(t, x_nan)
    t_bad = t.copy()
    t_bad[20] = t_bad[19]
    with pytest.raises(DemonstrationError, match="strictly increasing"):
        Demonstration.from_arrays(t_bad, x)
    with pytest.raises(DemonstrationError, match="too short: 5 samples"):
        Demonstration.from_arrays(t[:5], x[:5])


def test_check_demonstration():
    t = np.linspace(0.0, 1.0, 50)
    tiny = Demonstration.from_arrays(t, np.outer(t, [0.005, 0.0, 0.0]), name="tiny")
    with pytest.raises(DemonstrationError, match="'tiny' has no motion: path length 0.005 m"):
        check_demonstration(tiny)
    assert check_demonstration(tiny, min_path_length=0.001) is tiny
    quick = Demonstration.from_arrays(t * 0.1, np.outer(t, [0.2, 0.0, 0.0]))
    with pytest.raises(DemonstrationError, match="too short: lasts 0.1 s"):
        preprocess(quick)
    with pytest.raises(DemonstrationError, match="too short: 50 samples, need >= 60"):
        check_demonstration(quick, min_samples=60)
    # a rotation without translation is motion
    spin = Demonstration.from_arrays(t, np.zeros((50, 3)), _rotating(t, rate=0.5))
    assert check_demonstration(spin) is spin


# --------------------------------------------------------------------------- pipeline


def _assert_preprocessed(out: Demonstration, raw: Demonstration, dt: float = 0.01) -> None:
    np.testing.assert_allclose(np.diff(out.t), dt, atol=1e-9)
    assert np.min(np.sum(out.quaternions[1:] * out.quaternions[:-1], axis=1)) > 0.0
    assert out.quaternions[-1, 3] >= 0.0
    assert out.duration <= raw.duration
    assert 0.6 * raw.path_length() < out.path_length() <= 1.01 * raw.path_length()
    assert abs(out.rotation_angle() - raw.rotation_angle()) < np.radians(2.0)
    assert np.linalg.norm(out.positions[-1] - raw.positions[-1]) < 5e-3


def test_preprocess_synthetic_pipeline():
    raw = _still_move_still(noise=5e-5)
    out = preprocess(raw)
    _assert_preprocessed(out, raw)
    assert [s["step"] for s in out.meta["preprocessing"]] == ["trim_still", "resample", "smooth"]
    assert out.duration < 2.6
    untrimmed = preprocess(raw, trim=False, smooth_window_s=None, dt=0.02)
    assert untrimmed.duration == pytest.approx(raw.duration, abs=0.02)


@pytest.mark.parametrize(
    "fname", ["book_placing.h5", "umi_traj1.npy", "bottle2shelf.npy", "pouring_clfd.npy"]
)
def test_preprocess_defaults_on_real_files(datasets_dir, fname):
    raw = load_demo(datasets_dir / "se3_demos" / fname)
    out = preprocess(raw)
    _assert_preprocessed(out, raw)
    speed = np.linalg.norm(out.velocities(), axis=1)
    assert speed.max() < 0.4


def test_preprocess_book_placing_trims_still(datasets_dir):
    path = datasets_dir / "se3_demos" / "book_placing.h5"
    for demo in ("demo_001", "demo_005"):
        raw = load_franka_h5(path, demo)
        out = preprocess(raw)
        raw_speed = np.linalg.norm(raw.velocities(), axis=1)
        assert raw_speed[:20].max() < 0.01  # the recording starts still...
        assert out.duration < raw.duration - 0.3  # ...and the still parts are gone
        speed = np.linalg.norm(out.velocities(), axis=1)
        assert speed[0] < 0.03 and speed[5] > 0.01


def test_preprocess_defaults_on_lasa(datasets_dir):
    for name in lasa_motion_names(datasets_dir):
        raw = load_lasa(name, datasets_dir)[0]
        out = preprocess(raw)
        assert out.dim == 2
        np.testing.assert_allclose(np.diff(out.t), 0.01, atol=1e-9)
        assert 0.95 * raw.path_length() < out.path_length() <= 1.01 * raw.path_length(), name
        assert np.linalg.norm(out.positions[-1]) < 1e-3, name  # within 1 mm of the attractor


# ----------------------------------------------------------------------------- issue 20: noise, units


def _noisy(x, q, rng, pos_sigma=5e-4, rot_sigma_deg=0.2):
    from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec

    x = x + pos_sigma * rng.standard_normal(x.shape)
    dq = quaternion_from_rotvec(np.deg2rad(rot_sigma_deg) * rng.standard_normal((x.shape[0], 3)))
    return x, quat_multiply(dq, q)


def test_a_hand_held_still_under_tracking_noise_is_no_motion():
    rng = np.random.default_rng(20)
    t = np.arange(0.0, 10.0, 0.01)
    x, q = _noisy(np.tile([0.5, 0.0, 0.3], (len(t), 1)), np.tile([0, 0, 0, 1.0], (len(t), 1)), rng)
    demo = Demonstration(t=t, positions=x, quaternions=q, name="still")
    assert demo.path_length() > 0.5  # the sample-to-sample path is mostly noise
    with pytest.raises(DemonstrationError, match="'still' has no motion"):
        preprocess(demo)


def test_a_still_end_under_noise_is_trimmed_like_a_clean_one():
    rng = np.random.default_rng(21)
    t = np.arange(0.0, 5.0, 0.01)
    s = np.clip(t / 3.0, 0.0, 1.0)
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5
    x = np.array([0.4, -0.2, 0.3]) + np.outer(mj, [0.2, 0.3, -0.1])  # still for the last 2 s
    q = np.tile([0, 0, 0, 1.0], (len(t), 1))
    clean = trim_still(Demonstration(t=t, positions=x, quaternions=q))
    xn, _ = _noisy(x, q, rng, rot_sigma_deg=0.0)
    noisy = trim_still(Demonstration(t=t, positions=xn, quaternions=q))
    i_clean = clean.meta["preprocessing"][-1]["kept"][1]
    i_noisy = noisy.meta["preprocessing"][-1]["kept"][1]
    assert i_clean < 320  # the motion ends at 3 s
    assert abs(i_noisy - i_clean) <= 30  # within 0.3 s (before: the noisy end was kept whole)


def test_implausible_units_are_named():
    t = np.arange(0.0, 2.0, 0.01)
    x = np.outer(t, [0.1, 0.0, 0.0]) + [0.4, 0.0, 0.3]
    with pytest.raises(DemonstrationError, match="millimetres"):
        check_demonstration(Demonstration.from_arrays(t, 1000.0 * x))
    with pytest.raises(DemonstrationError, match="milliseconds"):
        check_demonstration(Demonstration.from_arrays(1000.0 * t, x))

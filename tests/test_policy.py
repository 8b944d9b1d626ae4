"""Se3Policy: learning from ONE real demonstration, certificate, rollouts, files (issue: Core)."""

import json

import numpy as np
import pytest

from emp_core.data.datasets import load_demo
from emp_core.data.preprocess import preprocess
from emp_core.data.synthetic import generate_demo
from emp_core.ds.certificate import certify
from emp_core.ds.policy import Se3Policy
from emp_core.exceptions import CertificateError, DemonstrationError, PolicyFileError
from emp_core.geometry.rotations import quat_multiply, quaternion_distance, quaternion_from_rotvec

DEMO_FILES = ["book_placing.h5", "umi_traj1.npy", "pouring_clfd.npy", "bottle2shelf.npy"]


@pytest.fixture(scope="module")
def fitted(datasets_dir):
    out = {}
    for name in DEMO_FILES:
        demo = preprocess(load_demo(datasets_dir / "se3_demos" / name))
        out[name] = (demo, Se3Policy.fit(demo))
    return out


def _distance_to_path(poses, demo):
    d = np.linalg.norm(poses[:, None, :3] - np.asarray(demo.positions)[None], axis=2)
    i = np.argmin(d, axis=1)
    ang = quaternion_distance(poses[:, 3:], np.asarray(demo.quaternions)[i])
    return d.min(axis=1), ang


@pytest.mark.parametrize("name", DEMO_FILES)
def test_real_demo_certified_and_converges_near_demo(fitted, name, record_property):
    demo, policy = fitted[name]
    rep = certify(policy)
    assert rep.ok, rep.summary()
    assert np.all(rep.position_lmi < 0) and np.all(rep.orientation_lmi < 0)
    roll = policy.rollout(demo.poses[0], dt=0.01, max_steps=6000)
    assert roll.converged, roll.status
    assert roll.position_error < 1e-3
    assert roll.orientation_error < np.deg2rad(0.5)
    dist, ang = _distance_to_path(roll.poses, demo)
    record_property("K", policy.n_components)
    record_property("mean_dist_mm", 1e3 * dist.mean())
    record_property("max_dist_mm", 1e3 * dist.max())
    record_property("mean_ori_dist_deg", np.rad2deg(ang.mean()))
    # "stays close to the demo": generous bounds, the numbers are reported above
    assert dist.mean() < 0.02 and dist.max() < 0.06, (dist.mean(), dist.max())
    assert np.rad2deg(ang.mean()) < 10.0


@pytest.mark.parametrize("name", DEMO_FILES)
def test_random_starts_converge(fitted, name):
    demo, policy = fitted[name]
    rng = np.random.default_rng(7)
    start = np.asarray(demo.poses[0])
    failures = []
    for i in range(50):
        d = rng.normal(size=3)
        d *= rng.uniform(0.0, 0.3) / np.linalg.norm(d)
        ax = rng.normal(size=3)
        ax *= np.deg2rad(rng.uniform(0.0, 60.0)) / np.linalg.norm(ax)
        s = np.concatenate([start[:3] + d, quat_multiply(quaternion_from_rotvec(ax), start[3:])])
        r = policy.rollout(
            s, dt=0.02, max_steps=4000, position_tol=1e-3, orientation_tol=np.deg2rad(0.5)
        )
        if not r.converged:
            failures.append((i, r.status, r.position_error, np.rad2deg(r.orientation_error)))
    assert not failures, failures


def test_synthetic_demo_without_the_data_sets(tmp_path):
    demo = generate_demo(kind="book_placing", seed=0)
    policy = Se3Policy.fit(demo)
    assert policy.n_components >= 3
    roll = policy.rollout(demo.poses[0], dt=0.01, max_steps=6000)
    assert roll.converged
    path = policy.save(tmp_path / "p.npz")
    back = Se3Policy.load(path)
    pose = demo.poses[len(demo.t) // 3]
    v1, w1 = policy.velocity(pose)
    v2, w2 = back.velocity(pose)
    assert np.allclose(v1, v2, atol=1e-12) and np.allclose(w1, w2, atol=1e-12)
    # the file is plain arrays + JSON: readable without our classes and without pickles
    with np.load(path, allow_pickle=False) as data:
        header = json.loads(str(data["header"]))
        assert header["format"] == "emp-se3-policy" and header["version"] == 2
        assert data["pos_A"].shape == (policy.n_components, 3, 3)


def test_certified_rates_come_from_the_demo_duration(monkeypatch):
    import emp_core.ds.policy as policy_module

    demo = generate_demo(kind="book_placing", seed=0)
    T = demo.duration
    # defaults: orientation 1/T, position 0.1/T (module docstring, "Certified rate": 0.25/T
    # timed out a Table II book OOD trial)
    assert policy_module.DEFAULT_RATE_PER_DURATION == 1.0
    assert policy_module.DEFAULT_POSITION_RATE_PER_DURATION == 0.1
    p = Se3Policy.fit(demo, n_components=4)
    assert p.orientation.rate == pytest.approx(1.0 / T)
    assert p.position.rate == pytest.approx(0.1 / T)
    assert p.meta["position_rate_per_duration"] == 0.1 and p.meta["rate_per_duration"] == 1.0
    cert = certify(p, n_samples=64)
    assert cert.ok and cert.position_rate >= p.position.rate > 0.0
    # the keywords override, 0 = the margin only; the module constants are read at call time
    q = Se3Policy.fit(demo, n_components=4, position_rate_per_duration=0.0, rate_per_duration=0.5)
    assert q.position.rate == 0.0 and q.orientation.rate == pytest.approx(0.5 / T)
    monkeypatch.setattr(policy_module, "DEFAULT_POSITION_RATE_PER_DURATION", 0.05)
    r = Se3Policy.fit(demo, n_components=4)
    assert r.position.rate == pytest.approx(0.05 / T)


def test_forced_component_counts():
    demo = generate_demo(kind="book_placing", seed=1)
    for K in (2, 12):
        policy = Se3Policy.fit(demo, n_components=K)
        assert policy.n_components == K
        assert policy.rollout(demo.poses[0], dt=0.01, max_steps=6000).converged


def test_policy_file_errors(tmp_path):
    demo = generate_demo(kind="book_placing", seed=0)
    policy = Se3Policy.fit(demo)
    good = policy.save(tmp_path / "good.npz")
    with pytest.raises(PolicyFileError, match="not found"):
        Se3Policy.load(tmp_path / "missing.npz")
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(good.read_bytes()[:200])
    with pytest.raises(PolicyFileError, match="cannot read"):
        Se3Policy.load(trunc)
    arrays = policy.to_arrays()
    del arrays["pos_A"]
    np.savez(tmp_path / "noA.npz", **arrays)
    with pytest.raises(PolicyFileError, match="lacks array"):
        Se3Policy.load(tmp_path / "noA.npz")
    arrays = policy.to_arrays()
    arrays["header"] = np.array(json.dumps({"format": "emp-se3-policy", "version": 99}))
    np.savez(tmp_path / "v99.npz", **arrays)
    with pytest.raises(PolicyFileError, match="version"):
        Se3Policy.load(tmp_path / "v99.npz")
    # a tampered, unstable policy file is refused by its certificate
    arrays = policy.to_arrays()
    arrays["pos_A"] = -np.asarray(arrays["pos_A"])
    np.savez(tmp_path / "unstable.npz", **arrays)
    with pytest.raises(CertificateError, match="fails its certificate"):
        Se3Policy.load(tmp_path / "unstable.npz")


def test_bad_inputs():
    demo = generate_demo(kind="book_placing", seed=0)
    policy = Se3Policy.fit(demo)
    with pytest.raises(ValueError, match="shape \\(7,\\)"):
        policy.velocity(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        policy.velocity(np.array([np.nan, 0, 0, 0, 0, 0, 1.0]))
    planar = type(demo).from_arrays(demo.t, demo.positions[:, :2])
    with pytest.raises(DemonstrationError, match="3D"):
        Se3Policy.fit(planar)
    pose = np.array(demo.poses[0])
    before = pose.copy()
    policy.velocity(pose)
    policy.rollout(pose, max_steps=10)
    assert np.array_equal(pose, before)

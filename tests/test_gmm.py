"""Tests of emp_core.ds.gmm: directionality-aware, ordered clustering (fit_damm)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from emp_core.data.preprocess import preprocess
from emp_core.data.synthetic import spiral_path
from emp_core.ds.gmm import ClusteringResult, fit_damm
from emp_core.exceptions import DemonstrationError, InvalidInputError

# ------------------------------------------------------------------------ synthetic data


_spiral = spiral_path  # the clustering tests' 3-D curve (emp_core.data.synthetic)


def _out_and_back(n: int = 200, offset: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """Along a 1 m line and back on (almost) the same line; (2n, 2) positions."""
    s = np.linspace(0.0, 1.0, n)
    x = np.vstack([np.c_[s, np.full(n, offset)], np.c_[s[::-1], np.full(n, -offset)]])
    return x, np.gradient(x, 0.01, axis=0)


def _leg_purity(labels: np.ndarray, leg: np.ndarray) -> np.ndarray:
    """(K,) fraction of each component's samples that lie on its majority leg."""
    return np.array([max(np.mean(leg[labels == k]), 1.0 - np.mean(leg[labels == k]))
                     for k in range(labels.max() + 1)])


# ---------------------------------------------------------------------------- real data


def _se3_demos(datasets_dir):
    from emp_core.data.datasets import load_clfd_npy, load_franka_h5, load_umi_npy

    d = datasets_dir / "se3_demos"
    return {
        "book_placing": load_franka_h5(d / "book_placing.h5", "demo_001"),
        "umi_traj1": load_umi_npy(d / "umi_traj1.npy"),
        "pouring_clfd": load_clfd_npy(d / "pouring_clfd.npy", 0),
        "bottle2shelf": load_clfd_npy(d / "bottle2shelf.npy", 0),
    }


def _prepare(demo, mode: str):
    if mode == "preprocessed":
        demo = preprocess(demo, dt=0.01)
    return np.asarray(demo.positions), demo.velocities()


def _lasa_arrays(demos):
    xs = [np.asarray(d.positions) for d in demos]
    vs = [np.asarray(d.meta.get("velocities", d.velocities())) for d in demos]
    ids = np.repeat(np.arange(len(demos)), [len(x) for x in xs])
    return xs, vs, ids


# ------------------------------------------------------------------------------- tests


def test_result_shapes_posterior_and_readonly():
    x, v = _spiral()
    res = fit_damm(x, v)
    assert isinstance(res, ClusteringResult)
    K = res.n_components
    gm = res.mixture
    assert gm.means.shape == (K, 3) and gm.covariances.shape == (K, 3, 3)
    assert res.labels.shape == (500,) and res.labels.dtype == np.int64
    assert set(np.unique(res.labels)) == set(range(K))
    assert np.all(gm.priors > 0.0)
    np.testing.assert_allclose(gm.priors, np.bincount(res.labels) / 500, atol=1e-12)
    post = gm.posterior(x)
    np.testing.assert_allclose(post.sum(axis=1), 1.0, atol=1e-12)
    far = gm.posterior(x * 50.0 + 10.0)  # far from every Gaussian: still finite, rows sum to 1
    assert np.all(np.isfinite(far))
    np.testing.assert_allclose(far.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(res.directions, axis=1), 1.0, atol=1e-9)
    assert np.all((res.concentrations >= 0.0) & (res.concentrations <= 50.0 + 1e-9))
    assert np.all(np.diff(res.phases) > 0.0)
    for name in ("labels", "directions", "concentrations", "phases", "spans", "criterion"):
        with pytest.raises(ValueError):
            getattr(res, name)[0] = 0


def test_deterministic_and_seed_independent():
    x, v = _spiral()
    a = fit_damm(x, v, seed=0)
    b = fit_damm(x, v, seed=0)
    c = fit_damm(x, v, seed=123)
    for other in (b, c):
        np.testing.assert_array_equal(a.labels, other.labels)
        np.testing.assert_array_equal(a.mixture.means, other.mixture.means)
        np.testing.assert_array_equal(a.mixture.covariances, other.mixture.covariances)
        np.testing.assert_array_equal(a.mixture.priors, other.mixture.priors)


def test_does_not_mutate_inputs():
    x, v = _spiral()
    v[-40:] = 0.0
    x0, v0 = x.copy(), v.copy()
    fit_damm(x, v)
    np.testing.assert_array_equal(x, x0)
    np.testing.assert_array_equal(v, v0)


def test_unit_invariance():
    # every threshold is relative: the same demo in millimetres gives the same clustering
    x, v = _spiral()
    a = fit_damm(x, v)
    b = fit_damm(1000.0 * x, 1000.0 * v)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_allclose(1000.0 * a.mixture.means, b.mixture.means, rtol=1e-9, atol=1e-9)


def test_ordering_single_trajectory():
    x, v = _spiral()
    res = fit_damm(x, v)
    K = res.n_components
    assert K >= 3
    # labels run 0, 0, ..., 1, 1, ..., K-1 in time: consecutive components are neighbours
    steps = np.diff(res.labels)
    assert set(np.unique(steps)) <= {0, 1}
    assert res.labels[0] == 0 and res.labels[-1] == K - 1
    mean_index = np.array([np.mean(np.flatnonzero(res.labels == k)) for k in range(K)])
    assert np.all(np.diff(mean_index) > 0.0)
    np.testing.assert_array_equal(res.spans[1:, 0], res.spans[:-1, 1] + 1)
    # component K-1 is the one nearest the attractor (last sample)
    d_att = np.linalg.norm(res.mixture.means - x[-1], axis=1)
    assert np.argmin(d_att) == K - 1
    # at each hand-over sample the posterior mass sits on the two neighbours k, k+1
    post = res.mixture.posterior(x[res.spans[:-1, 1]])
    pair = post[np.arange(K - 1), np.arange(K - 1)] + post[np.arange(K - 1), np.arange(1, K)]
    assert np.all(pair > 0.9)


@pytest.mark.parametrize("K", [2, 3, 7, 20])
def test_forced_number_of_components(K):
    x, v = _spiral()
    res = fit_damm(x, v, n_components=K)
    assert res.n_components == K
    assert set(np.unique(np.diff(res.labels))) <= {0, 1}
    assert np.all(np.bincount(res.labels, minlength=K) >= 4)  # default min_samples


def test_covariances_well_conditioned_on_straight_line():
    n = 300
    s = np.linspace(0.0, 1.0, n)
    x = np.c_[s, 2.0 * s, -s]  # exactly straight: ML covariances are rank 1
    v = np.gradient(x, 0.01, axis=0)
    res = fit_damm(x, v, n_components=3, cov_floor=0.03)
    scale = np.sqrt(np.mean(np.sum((x - x.mean(0)) ** 2, axis=1)))
    ev = np.linalg.eigvalsh(res.mixture.covariances)
    floor = (0.03 * scale) ** 2
    np.testing.assert_allclose(ev[:, 0], floor, rtol=1e-6)  # the floor, not 0
    assert np.all(ev[:, -1] / ev[:, 0] < 1e3)


def test_zero_speed_samples_have_no_direction_and_no_warnings():
    x, v = _spiral()
    x[-100:] = x[-100]  # stands still for the last 100 samples
    v[-100:] = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = fit_damm(x, v)
    assert np.all(np.isfinite(res.mixture.means)) and np.all(np.isfinite(res.concentrations))
    assert res.labels[-1] == res.n_components - 1


def test_directionality_out_and_back():
    # two legs 4 mm apart moving in opposite directions: position alone cannot tell them
    # apart at this resolution, the velocity direction does
    x, v = _out_and_back()
    leg = np.r_[np.zeros(200), np.ones(200)]
    res = fit_damm(x, v)
    assert res.n_components >= 2
    assert np.all(_leg_purity(res.labels, leg) > 0.95)
    forced = fit_damm(x, v, n_components=2)
    assert np.all(_leg_purity(forced.labels, leg) > 0.97)
    np.testing.assert_allclose(forced.directions[0], [1.0, 0.0], atol=0.05)
    np.testing.assert_allclose(forced.directions[1], [-1.0, 0.0], atol=0.05)
    # position-only clustering (direction_weight=0) merges the two legs
    blind = fit_damm(x, v, direction_weight=0.0)
    assert np.min(_leg_purity(blind.labels, leg)) < 0.8


def test_directionality_two_trajectories_opposite():
    # two demonstrations over the same path in opposite directions (trajectory_ids)
    n = 200
    s = np.linspace(0.0, 1.0, n)
    a = np.c_[s, 0.05 * np.sin(3.0 * s)]
    b = a[::-1].copy()
    x = np.vstack([a, b])
    v = np.vstack([np.gradient(a, 0.01, axis=0), np.gradient(b, 0.01, axis=0)])
    ids = np.r_[np.zeros(n, dtype=int), np.ones(n, dtype=int)]
    res = fit_damm(x, v, trajectory_ids=ids)
    assert np.all(_leg_purity(res.labels, ids.astype(float)) > 0.95)
    blind = fit_damm(x, v, trajectory_ids=ids, direction_weight=0.0)
    assert np.min(_leg_purity(blind.labels, ids.astype(float))) < 0.8


def test_multiple_trajectories_same_motion_share_components():
    # three noisy copies of one path: components are shared, ordered by phase
    rng = np.random.default_rng(0)
    xs, vs = [], []
    base, _ = _spiral(300)
    for _ in range(3):
        xi = base + rng.normal(0.0, 0.002, size=base.shape) * np.linspace(1, 0, 300)[:, None]
        xs.append(xi)
        vs.append(np.gradient(xi, 0.01, axis=0))
    ids = np.repeat(np.arange(3), 300)
    res = fit_damm(np.vstack(xs), np.vstack(vs), trajectory_ids=ids)
    K = res.n_components
    assert 3 <= K <= 15
    for j in range(3):
        lab = res.labels[ids == j]
        assert lab[0] == 0 and lab[-1] == K - 1
        assert len(np.unique(lab)) >= K - 1  # each trajectory visits (almost) every component


def test_fit_n500_finishes_and_is_repeatable():
    # its time is measured by benchmarks.micro_timing (fit_damm, N = 500), not asserted here
    x, v = _spiral(500)
    a, b = fit_damm(x, v), fit_damm(x, v)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.mixture.means, b.mixture.means)
    np.testing.assert_array_equal(a.mixture.covariances, b.mixture.covariances)


@pytest.mark.parametrize("mode", ["raw", "preprocessed"])
def test_real_se3_demos_k_bounds(datasets_dir, mode):
    for name, demo in _se3_demos(datasets_dir).items():
        x, v = _prepare(demo, mode)
        res = fit_damm(x, v)
        assert 3 <= res.n_components <= 15, (name, res.n_components)
        assert set(np.unique(np.diff(res.labels))) <= {0, 1}, name
        np.testing.assert_allclose(res.mixture.posterior(x).sum(axis=1), 1.0, atol=1e-12)


def test_real_demo_forced_k(datasets_dir):
    demo = _se3_demos(datasets_dir)["book_placing"]
    x, v = np.asarray(demo.positions), demo.velocities()
    for K in (2, 20):
        res = fit_damm(x, v, n_components=K)
        assert res.n_components == K
        assert set(np.unique(np.diff(res.labels))) <= {0, 1}
        assert np.all(np.linalg.eigvalsh(res.mixture.covariances)[:, 0] > 0.0)


def test_lasa_k_bounds_single_and_all(datasets_dir):
    from emp_core.data.datasets import lasa_motion_names, load_lasa

    names = lasa_motion_names(datasets_dir)
    assert len(names) == 30
    for name in names:
        xs, vs, ids = _lasa_arrays(load_lasa(name, datasets_dir))
        single = fit_damm(xs[0], vs[0])
        assert 1 <= single.n_components <= 15, (name, single.n_components)
        assert set(np.unique(np.diff(single.labels))) <= {0, 1}, name
        allr = fit_damm(np.vstack(xs), np.vstack(vs), trajectory_ids=ids)
        assert 1 <= allr.n_components <= 15, (name, allr.n_components)
        assert np.all(np.diff(allr.phases) > 0.0)
        # no trajectory starts in a later component than it ends in
        ends = np.cumsum([len(x) for x in xs]) - 1
        starts = np.r_[0, ends[:-1] + 1]
        assert np.all(allr.labels[starts] <= allr.labels[ends]), name


# ------------------------------------------------------------------------ input checks


def test_bad_inputs():
    x, v = _spiral(100)
    with pytest.raises(InvalidInputError, match=r"positions with shape \(N, d\)"):
        fit_damm(x[:, :1], v[:, :1])
    with pytest.raises(InvalidInputError, match=r"positions with shape \(N, d\)"):
        fit_damm(x[:, 0], v[:, 0])
    with pytest.raises(InvalidInputError, match="velocities with shape"):
        fit_damm(x, v[:-1])
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InvalidInputError, match="finite positions"):
        fit_damm(bad, v)
    badv = v.copy()
    badv[0, 0] = np.inf
    with pytest.raises(InvalidInputError, match="finite velocities"):
        fit_damm(x, badv)
    with pytest.raises(InvalidInputError, match="trajectory_ids with shape"):
        fit_damm(x, v, trajectory_ids=np.zeros(99, dtype=int))
    with pytest.raises(InvalidInputError, match="integer trajectory_ids"):
        fit_damm(x, v, trajectory_ids=np.zeros(100))
    with pytest.raises(InvalidInputError, match="consecutive rows"):
        fit_damm(x, v, trajectory_ids=np.r_[np.zeros(30), np.ones(40), np.zeros(30)].astype(int))
    for K in (0, -1, True, 2.5):
        with pytest.raises(InvalidInputError, match="n_components"):
            fit_damm(x, v, n_components=K)
    with pytest.raises(InvalidInputError, match="exceeds the"):
        fit_damm(x, v, n_components=60)
    with pytest.raises(InvalidInputError, match="cov_floor"):
        fit_damm(x, v, cov_floor=0.0)
    with pytest.raises(InvalidInputError, match="direction_weight"):
        fit_damm(x, v, direction_weight=-1.0)
    with pytest.raises(InvalidInputError, match="kappa_max"):
        fit_damm(x, v, kappa_max=np.nan)
    with pytest.raises(InvalidInputError, match="effective_samples"):
        fit_damm(x, v, effective_samples=0.0)
    with pytest.raises(InvalidInputError, match="max_components"):
        fit_damm(x, v, min_components=4, max_components=3)
    with pytest.raises(InvalidInputError, match="min_samples"):
        fit_damm(x, v, min_samples=0)


def test_degenerate_demonstrations():
    x, v = _spiral(100)
    with pytest.raises(DemonstrationError, match="do not move"):
        fit_damm(np.ones((100, 3)), np.zeros((100, 3)))
    with pytest.raises(DemonstrationError, match="zero median speed"):
        fit_damm(x, np.zeros_like(v))
    with pytest.raises(DemonstrationError, match="Trajectory 1 has 5 samples"):
        fit_damm(x[:55], v[:55], trajectory_ids=np.r_[np.zeros(50), np.ones(5)].astype(int))
    with pytest.raises(DemonstrationError, match="at least one sample"):
        fit_damm(np.zeros((0, 3)), np.zeros((0, 3)))

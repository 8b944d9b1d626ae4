"""Tests of emp_core.control.obstacles: DS modulation around spheres and ellipsoids."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.control.obstacles import (
    EllipsoidObstacle,
    ModulatedDs,
    SphereObstacle,
    gamma,
    modulate,
    modulate_batch,
    modulate_impl,
    modulation_matrix,
)
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import matrix_from_quaternion

ATTRACTOR = np.array([0.55, 0.20, 0.25])


def _random_quaternion(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _linear_ds(A, x_star):
    """f(x) = -A (x - x*) for rows X (N, 3) or a point (3,)."""
    return lambda X: -(np.asarray(X) - x_star) @ A.T


def _boundary_points(obs, u):
    """Points on the inflated boundary (Gamma = 1) in the directions u (N, 3) of its frame."""
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    R = obs.rotation
    return obs.center + (u * obs.inflated_axes) @ R.T


def _random_obstacles(rng):
    return [
        SphereObstacle(rng.uniform(-0.5, 0.5, 3), rng.uniform(0.02, 0.3), rng.uniform(0.0, 0.05)),
        EllipsoidObstacle(rng.uniform(-0.5, 0.5, 3), rng.uniform(0.02, 0.3, 3),
                          _random_quaternion(rng), rng.uniform(0.0, 0.05)),
    ]


# ----------------------------------------------------------------------- distance function


def test_gamma_is_one_on_the_inflated_boundary_and_normal_is_the_gradient():
    rng = np.random.default_rng(0)
    for _ in range(20):
        for obs in _random_obstacles(rng):
            P = _boundary_points(obs, rng.normal(size=(50, 3)))
            np.testing.assert_allclose(obs.gamma(P), 1.0, atol=1e-12)
            # outside / inside
            assert np.all(obs.gamma(obs.center + 1.01 * (P - obs.center)) > 1.0)
            assert np.all(obs.gamma(obs.center + 0.99 * (P - obs.center)) < 1.0)
            # unit normal = normalised finite-difference gradient
            x = P[0] + 0.01 * rng.normal(size=3)
            h = 1e-6
            grad = np.array([(obs.gamma(x + h * e) - obs.gamma(x - h * e)) / (2 * h)
                             for e in np.eye(3)])
            np.testing.assert_allclose(obs.normal(x), grad / np.linalg.norm(grad), atol=1e-6)
    assert gamma(P, _random_obstacles(rng)).shape == (50, 2)


def test_ellipsoid_margin_clearance():
    """Clearance of the axis-inflated ellipsoid: = margin on the axes, >= the documented bound."""
    axes, m = np.array([0.30, 0.04, 0.10]), 0.05
    obs = EllipsoidObstacle([0.1, 0.2, 0.3], axes, [0.1, 0.2, 0.3, 0.9], margin=m)
    rng = np.random.default_rng(1)
    # dense sample of the original surface in the obstacle frame
    uu = rng.normal(size=(60_000, 3))
    surface = axes * uu / np.linalg.norm(uu, axis=1, keepdims=True)
    probe_dirs = np.vstack([np.eye(3), -np.eye(3), rng.normal(size=(100, 3))])
    probe_dirs /= np.linalg.norm(probe_dirs, axis=1, keepdims=True)
    probes = probe_dirs * (axes + m)  # on the inflated boundary, obstacle frame
    np.testing.assert_allclose(obs.gamma(obs.center + probes @ obs.rotation.T), 1.0, atol=1e-12)
    clearance = np.array([np.min(np.linalg.norm(surface - p, axis=1)) for p in probes])
    np.testing.assert_allclose(clearance[:6], m, atol=2e-4)
    bound = m * (2 * axes.min() + m) / (2 * axes.max() + m)
    assert clearance.min() >= bound - 2e-4
    assert clearance.min() < m - 1e-3  # the bound is needed: clearance < margin off-axis


# ----------------------------------------------------------------------- modulation


def test_velocity_never_points_into_the_obstacle_at_the_boundary():
    rng = np.random.default_rng(2)
    worst = np.inf
    for _ in range(30):
        for obs in _random_obstacles(rng):
            P = _boundary_points(obs, rng.normal(size=(200, 3)))
            A = rng.normal(size=(3, 3)) + 2.0 * np.eye(3)
            F = _linear_ds(A, rng.uniform(-1, 1, 3))(P)
            F[:50] = rng.normal(size=(50, 3))  # and arbitrary velocities
            Xd = modulate_batch(P, F, [obs], rho=rng.uniform(0.5, 3.0))
            nd = np.sum(obs.normal(P) * Xd, axis=1)
            worst = min(worst, float(nd.min()))
            for i in range(0, 200, 40):  # the single-point path agrees with the batch
                np.testing.assert_allclose(modulate(P[i], F[i], obs), Xd[i], atol=1e-12)
    assert worst >= -1e-12


def test_boundary_of_one_of_two_obstacles_only_that_one_acts():
    rng = np.random.default_rng(3)
    s = SphereObstacle([0.0, 0.0, 0.0], 0.1, 0.02)
    e = EllipsoidObstacle([0.5, 0.0, 0.0], [0.1, 0.2, 0.05], _random_quaternion(rng), 0.01)
    for obs, other in ((s, e), (e, s)):
        P = _boundary_points(obs, rng.normal(size=(100, 3)))
        assert np.all(other.gamma(P) > 1.0)
        F = rng.normal(size=(100, 3))
        both = modulate_batch(P, F, [s, e])
        np.testing.assert_allclose(both, modulate_batch(P, F, [obs]), atol=1e-12)
        assert np.min(np.sum(obs.normal(P) * both, axis=1)) >= -1e-12
        for i in range(0, 100, 25):
            np.testing.assert_allclose(modulation_matrix(P[i], F[i], [s, e]) @ F[i], both[i],
                                       atol=1e-12)


def test_identity_far_away_and_attractor_stays_stationary():
    s = SphereObstacle([0.0, 0.0, 0.0], 0.1)
    rng = np.random.default_rng(4)
    for g in (1e2, 1e4, 1e6):
        x = rng.normal(size=3)
        x = x / np.linalg.norm(x) * 0.1 * np.sqrt(g)
        assert s.gamma(x) == pytest.approx(g)
        f = rng.normal(size=3)
        f = f - 2.0 * max(f @ x, 0.0) * x / (x @ x)  # approaching: the full modulation acts
        dev = np.linalg.norm(modulation_matrix(x, f, s) - np.eye(3), 2)
        assert dev == pytest.approx(1.0 / g, rel=1e-6)  # |M - I| = 1/Gamma^(1/rho)
    assert np.linalg.norm(modulation_matrix(x, f, s) - np.eye(3)) < 1e-5
    # a zero nominal velocity stays zero (static obstacle): x* remains stationary
    np.testing.assert_array_equal(modulate([0.3, 0.0, 0.0], np.zeros(3), s), np.zeros(3))
    # outside the obstacle M is invertible (lambda_n > 0)
    M = modulation_matrix([0.101, 0.0, 0.0], [-1.0, 0.2, 0.0], s)
    assert np.linalg.cond(M) < 1e3


def test_tail_effect_velocity_unchanged_when_moving_away():
    rng = np.random.default_rng(5)
    for obs in _random_obstacles(rng):
        P = obs.center + (_boundary_points(obs, rng.normal(size=(300, 3))) - obs.center) * \
            rng.uniform(1.0, 1.5, (300, 1))
        n = obs.normal(P)
        t = rng.normal(size=(300, 3))
        t -= np.sum(t * n, axis=1, keepdims=True) * n
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        cos = rng.uniform(0.25, 1.0, (300, 1))  # n . f / |f| >= tail_blend = 0.25
        F = rng.uniform(0.1, 2.0, (300, 1)) * (cos * n + np.sqrt(1 - cos**2) * t)
        np.testing.assert_allclose(modulate_batch(P, F, obs), F, atol=1e-14)
        for i in range(0, 300, 60):
            np.testing.assert_allclose(modulation_matrix(P[i], F[i], obs), np.eye(3), atol=1e-14)
        # approaching with the same speed: modulated (the tail test is what switches it off)
        assert np.min(np.linalg.norm(modulate_batch(P, F - 2 * np.sum(F * n, 1)[:, None] * n, obs)
                                     - (F - 2 * np.sum(F * n, 1)[:, None] * n), axis=1)) > 1e-3
        # continuous across n . f = 0
        for i in range(0, 300, 30):
            for eps in (1e-3, 1e-6):
                a = modulate(P[i], t[i] + eps * n[i], obs)
                b = modulate(P[i], t[i] - eps * n[i], obs)
                assert np.linalg.norm(a - b) < 20 * eps


def test_tail_effect_along_a_trajectory():
    """A uniform flow past a sphere is not pulled back towards the axis behind it."""
    c, r, m = np.array([0.3, 0.0, 0.0]), 0.1, 0.02
    s = SphereObstacle(c, r, m)
    f = np.array([0.2, 0.0, 0.0])
    x = np.array([0.0, 0.01, 0.0])
    dt = 0.005
    path = [x]
    while x[0] < 0.9:
        x = x + dt * modulate(x, f, s)
        path.append(x)
    path = np.array(path)
    assert np.min(s.gamma(path)) >= 1.0
    behind = path[:, 0] > c[0] + 0.05  # n . f / |f| >= 0.25 there on this path
    assert np.sum(behind) > 50
    np.testing.assert_allclose(path[behind, 1], path[behind, 1][0], atol=1e-14)  # straight on
    assert path[-1, 1] > 0.9 * (r + m)  # no tail: it does not close in behind the obstacle


# ----------------------------------------------------------------------- rollouts


def _rollout(obstacles, f, X0, *, dt=0.005, t_end=16.0, centers_at=None):
    """Euler integration of 100 starts at once; returns final X and min Gamma per obstacle."""
    X = X0.copy()
    min_g = np.full((len(X0), len(obstacles)), np.inf)
    obs = list(obstacles)
    for k in range(int(round(t_end / dt))):
        if centers_at is not None:
            obs = [o.translated(centers_at(o_i, k * dt)) for o_i, o in enumerate(obstacles)]
        min_g = np.minimum(min_g, gamma(X, obs))
        X = X + dt * modulate_batch(X, f(X), obs)
    return X, min_g


def _starts(rng, obstacles, n=100):
    out = []
    while len(out) < n:
        x = rng.uniform([0.0, -0.4, 0.0], [0.9, 0.6, 0.5])
        if np.all(gamma(x, obstacles) > 1.05):
            out.append(x)
    return np.array(out)


CASES = {
    "sphere": lambda rng: [SphereObstacle([0.40, 0.10, 0.25], 0.10, margin=0.03)],
    "ellipsoid": lambda rng: [EllipsoidObstacle([0.40, 0.10, 0.25], [0.06, 0.18, 0.10],
                                                [0.0, 0.0, 0.3826834, 0.9238795], margin=0.02)],
    "two": lambda rng: [SphereObstacle([0.35, 0.05, 0.20], 0.07, margin=0.02),
                        EllipsoidObstacle([0.45, 0.30, 0.30], [0.05, 0.08, 0.15],
                                          _random_quaternion(rng), margin=0.02)],
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("ds", ["linear", "spiral"])
def test_rollouts_avoid_and_converge(case, ds):
    rng = np.random.default_rng(6)
    obstacles = CASES[case](rng)
    assert np.all(gamma(ATTRACTOR, obstacles) > 1.0)
    A = np.eye(3) if ds == "linear" else np.array([[1.0, -1.5, 0.0], [1.5, 1.0, 0.0],
                                                    [0.0, 0.0, 1.0]])
    f = _linear_ds(A, ATTRACTOR)
    X0 = _starts(rng, obstacles)
    X, min_g = _rollout(obstacles, f, X0)
    assert min_g.min() >= 1.0  # never inside the margin-inflated obstacle
    # the obstacles matter: many trajectories pass close to them
    assert np.mean(min_g.min(axis=1) < 1.5) > 0.15
    err = np.linalg.norm(X - ATTRACTOR, axis=1)
    assert err.max() < 1e-3, f"{np.sum(err >= 1e-3)} trajectories did not converge"


def test_lpvds_rollouts_through_the_wrapper():
    """A (hand-built, nonlinear) LpvDs wrapped in ModulatedDs: no entry, convergence."""
    from emp_core.ds import lpvds
    from emp_core.ds.mixture import GaussianMixture

    mix = GaussianMixture(priors=[0.5, 0.5], means=[[0.2, 0.0, 0.3], [0.5, 0.2, 0.25]],
                          covariances=np.array([np.eye(3), np.eye(3)]) * 0.02)
    A = np.array([[[-1.0, -1.2, 0.0], [1.2, -1.0, 0.0], [0.0, 0.0, -1.0]],
                  np.diag([-1.5, -0.8, -1.2])])  # A_k + A_k^T < 0: V = |x - x*|^2, P = I
    ds = lpvds.LpvDs(mixture=mix, A=A, attractor=ATTRACTOR, P=np.eye(3))
    obstacles = CASES["ellipsoid"](None)
    mds = ModulatedDs(ds, obstacles)
    X = _starts(np.random.default_rng(10), obstacles)
    min_g = np.full(len(X), np.inf)
    for _ in range(3200):  # 16 s at 5 ms
        min_g = np.minimum(min_g, obstacles[0].gamma(X))
        X = X + 0.005 * mds.velocities(X)
    assert min_g.min() >= 1.0 and np.mean(min_g < 1.5) > 0.1
    assert np.linalg.norm(X - ATTRACTOR, axis=1).max() < 1e-3
    np.testing.assert_allclose(mds.velocity(X[0]), modulate(X[0], ds.velocity(X[0]), obstacles))


def test_moving_obstacle_no_penetration_in_its_frame():
    rng = np.random.default_rng(7)
    v = np.array([0.0, -0.15, 0.0])
    c0 = ATTRACTOR + [0.0, 0.45, 0.0]  # sweeps over the attractor at t = 3 s
    obstacles = [EllipsoidObstacle(c0, [0.08, 0.05, 0.12], _random_quaternion(rng),
                                   margin=0.02, velocity=v)]
    f = _linear_ds(np.eye(3), ATTRACTOR)
    X0 = _starts(rng, obstacles)
    X, min_g = _rollout(obstacles, f, X0, t_end=14.0, centers_at=lambda i, t: c0 + v * t)
    assert min_g.min() >= 1.0 - 1e-9
    assert np.mean(min_g[:, 0] < 1.2) > 0.5  # most were pushed along by it
    # once the obstacle has swept past, everything converges
    assert np.linalg.norm(X - ATTRACTOR, axis=1).max() < 1e-3


def test_moving_obstacle_pushes_a_resting_point():
    """At rest at x* (f = 0), an approaching obstacle pushes the point along (relative DS)."""
    x = np.array([0.0, 0.0, 0.0])
    s = SphereObstacle([0.2, 0.0, 0.0], 0.1, velocity=[-0.1, 0.0, 0.0])
    xd = modulate(x, np.zeros(3), s)
    assert xd[0] < 0.0  # moves away from the incoming obstacle
    on_boundary = np.array([0.1, 0.0, 0.0])
    xd = modulate(on_boundary, np.zeros(3), s)
    np.testing.assert_allclose(xd, s.velocity, atol=1e-12)  # carried along, not penetrated


# ----------------------------------------------------------------------- wrapper, API


class _Lin:
    def __init__(self, A, x_star):
        self.f = _linear_ds(A, x_star)
        self.calls = 0

    def velocity(self, x):
        self.calls += 1
        return self.f(x)

    def velocities(self, X):
        return self.f(X)


def test_modulated_ds_wrapper():
    rng = np.random.default_rng(8)
    obstacles = CASES["two"](rng)
    base = _Lin(np.eye(3), ATTRACTOR)
    mds = ModulatedDs(base, obstacles)
    X = _starts(rng, obstacles, 20)
    ref = modulate_batch(X, base.f(X), obstacles)
    np.testing.assert_allclose(mds.velocities(X), ref, atol=1e-14)
    np.testing.assert_allclose(mds.velocity(X[0]), ref[0], atol=1e-14)
    np.testing.assert_allclose(mds.velocity_impl(X[1]), ref[1], atol=1e-14)
    assert base.calls == 2
    fn_only = ModulatedDs(base.f, obstacles)  # plain callable, no velocities(): row by row
    np.testing.assert_allclose(fn_only.velocities(X), ref, atol=1e-14)
    moved = mds.with_obstacles([o.translated(o.center + 0.1) for o in obstacles])
    assert moved.ds is base and not np.allclose(moved.velocities(X), ref)
    np.testing.assert_allclose(ModulatedDs(base).velocities(X), base.f(X))
    with pytest.raises(InvalidInputError, match="velocity"):
        ModulatedDs(42, obstacles)
    with pytest.raises(InvalidInputError, match="DS velocities"):
        ModulatedDs(lambda X: np.zeros((1, 3)), obstacles).velocities(X)


def test_inputs_are_not_mutated_and_obstacles_are_read_only():
    c = np.array([0.1, 0.2, 0.3])
    ax = np.array([0.1, 0.2, 0.3])
    e = EllipsoidObstacle(c, ax, [0, 0, 0, 2.0])  # normalised on input
    c[0] = 9.0
    ax[0] = 9.0
    assert e.center[0] == 0.1 and e.axes[0] == 0.1
    np.testing.assert_allclose(e.orientation, [0, 0, 0, 1])
    with pytest.raises(ValueError):
        e.center[0] = 1.0
    X = np.array([[0.3, 0.2, 0.3], [0.1, 0.5, 0.3]])
    F = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    X0, F0 = X.copy(), F.copy()
    modulate_batch(X, F, e)
    modulate(X[0], F[0], e)
    modulate_impl(X[0], F[0], (e,))
    np.testing.assert_array_equal(X, X0)
    np.testing.assert_array_equal(F, F0)
    np.testing.assert_allclose(e.rotation, matrix_from_quaternion([0, 0, 0, 1]))


def test_bad_inputs_raise():
    with pytest.raises(InvalidInputError, match="positive sphere radius"):
        SphereObstacle([0, 0, 0], -0.1)
    with pytest.raises(InvalidInputError, match="positive sphere radius"):
        SphereObstacle([0, 0, 0], 0.0)
    with pytest.raises(InvalidInputError, match="finite sphere center"):
        SphereObstacle([np.nan, 0, 0], 0.1)
    with pytest.raises(InvalidInputError, match="sphere center with shape"):
        SphereObstacle([0, 0], 0.1)
    with pytest.raises(InvalidInputError, match="non-negative sphere margin"):
        SphereObstacle([0, 0, 0], 0.1, margin=-0.01)
    with pytest.raises(InvalidInputError, match="finite sphere velocity"):
        SphereObstacle([0, 0, 0], 0.1, velocity=[np.inf, 0, 0])
    with pytest.raises(InvalidInputError, match="positive ellipsoid axes"):
        EllipsoidObstacle([0, 0, 0], [0.1, 0.0, 0.1])
    with pytest.raises(InvalidInputError, match="positive ellipsoid axes"):
        EllipsoidObstacle([0, 0, 0], [0.1, -0.2, 0.1])
    with pytest.raises(InvalidInputError, match="finite ellipsoid center"):
        EllipsoidObstacle([0, np.nan, 0], [0.1, 0.1, 0.1])
    with pytest.raises(InvalidInputError, match="non-zero ellipsoid orientation"):
        EllipsoidObstacle([0, 0, 0], [0.1, 0.1, 0.1], [0, 0, 0, 0])
    s = SphereObstacle([0, 0, 0], 0.1)
    with pytest.raises(InvalidInputError, match="x with shape"):
        modulate([0, 0], [0, 0, 0], s)
    with pytest.raises(InvalidInputError, match="finite f"):
        modulate([1, 0, 0], [np.nan, 0, 0], s)
    with pytest.raises(InvalidInputError, match="obstacle 1"):
        modulate([1, 0, 0], [0, 0, 0], [s, "sphere"])
    with pytest.raises(InvalidInputError, match="sequence of SphereObstacle"):
        modulate([1, 0, 0], [0, 0, 0], 3.0)
    with pytest.raises(InvalidInputError, match="reactivity rho"):
        modulate([1, 0, 0], [0, 0, 0], s, rho=0.0)
    with pytest.raises(InvalidInputError, match="tail_blend"):
        modulate([1, 0, 0], [0, 0, 0], s, tail_blend=0.0)
    with pytest.raises(InvalidInputError, match="F with shape"):
        modulate_batch(np.zeros((4, 3)), np.zeros((3, 3)), s)
    with pytest.raises(InvalidInputError, match="finite X and F"):
        modulate_batch(np.full((4, 3), np.nan), np.zeros((4, 3)), s)
    with pytest.raises(InvalidInputError, match="shape"):
        s.gamma(np.zeros((2, 2)))


def test_modulate_impl_agrees_with_the_batch_and_matrix_forms():
    """The control-rate path (scalar, unchecked) against the batch rows and M (f - v) + v
    (its per-call cost is measured by benchmarks.micro_timing, not asserted here)."""
    rng = np.random.default_rng(9)
    obstacles = CASES["two"](rng) + [SphereObstacle([0.6, -0.2, 0.3], 0.05, 0.02)]
    for obs in (tuple(obstacles[:1]), tuple(obstacles)):
        X = np.array([0.30, 0.05, 0.22]) + rng.normal(scale=0.1, size=(50, 3))
        F = rng.normal(scale=0.1, size=(50, 3))
        rows = modulate_batch(X, F, obs)
        for x, f, row in zip(X, F, rows, strict=True):
            out = modulate_impl(x, f, obs)
            np.testing.assert_allclose(out, row, rtol=0, atol=1e-12)
            if not any(np.any(o.velocity) for o in obs):  # static: v = 0
                M = modulation_matrix(x, f, obs)
                np.testing.assert_allclose(out, M @ f, rtol=0, atol=1e-12)

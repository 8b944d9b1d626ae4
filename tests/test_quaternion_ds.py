"""Tests of emp_core.ds.quaternion_ds: the orientation LPV-DS in the chart at the attractor."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from emp_core.ds import quaternion_ds
from emp_core.ds.linalg import lmi_max_eigenvalues
from emp_core.ds.mixture import GaussianMixture
from emp_core.ds.quaternion_ds import QuaternionDs, fit_quaternion_ds, rollout_orientation
from emp_core.exceptions import CertificateError, DemonstrationError, InvalidInputError
from emp_core.geometry.riemannian import chart_from_quaternions, quaternions_from_chart
from emp_core.geometry.rotations import (
    quat_conjugate,
    quat_multiply,
    quaternion_distance,
    quaternion_from_rotvec,
    rotvec_from_quaternion,
)

DEMO_FILE = Path("se3_demos") / "book_placing.h5"
HALF_DEG = np.deg2rad(0.5)


def _unit(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    q = rng.normal(size=(4,) if n is None else (n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _stable_matrix(rng: np.random.Generator, margin: float) -> np.ndarray:
    """Random A with A + A^T <= -2 margin I: symmetric negative part plus a rotation part."""
    M = rng.normal(size=(3, 3))
    S = -(M @ M.T) - margin * np.eye(3)
    W = rng.normal(size=(3, 3))
    return S + (W - W.T)


@pytest.fixture(scope="module")
def synthetic_ds() -> QuaternionDs:
    rng = np.random.default_rng(0)
    mixture = GaussianMixture(
        priors=np.array([0.4, 0.6]),
        means=np.array([[0.5, 0.2, -0.3], [0.05, 0.0, 0.02]]),
        covariances=np.stack([0.05 * np.eye(3), 0.02 * np.eye(3)]),
    )
    A = np.stack([_stable_matrix(rng, 0.5), _stable_matrix(rng, 0.5)])
    return QuaternionDs(mixture=mixture, A=A, attractor=_unit(rng))


@pytest.fixture(scope="module")
def book_demo(datasets_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    h5py = pytest.importorskip("h5py")
    path = datasets_dir / DEMO_FILE
    with h5py.File(path, "r") as f:
        g = f["demo_001"]
        return np.asarray(g["ee_quat_xyzw"], dtype=float), np.asarray(g["t_robot"], dtype=float)


def _time_split_labels(n: int, K: int) -> np.ndarray:
    return np.minimum((np.arange(n) * K) // n, K - 1)


@pytest.fixture(scope="module")
def book_ds(book_demo: tuple[np.ndarray, np.ndarray]) -> QuaternionDs:
    Q, t = book_demo
    return fit_quaternion_ds(Q, t, _time_split_labels(len(t), 4), eps=1e-2)


# ------------------------------------------------------------------- value object


def test_construction_validates_and_freezes(synthetic_ds: QuaternionDs) -> None:
    ds = synthetic_ds
    assert ds.attractor[3] >= 0.0
    assert not ds.A.flags.writeable and not ds.attractor.flags.writeable
    assert np.all(ds.lmi_max_eigenvalues < 0.0) and ds.lmi_margin > 0.0
    # an attractor with w < 0 is stored as the same rotation with w >= 0
    flipped = QuaternionDs(ds.mixture, np.asarray(ds.A), -np.asarray(ds.attractor))
    np.testing.assert_allclose(flipped.attractor, ds.attractor, atol=1e-15)
    unstable = np.array(ds.A)
    unstable[1] = np.eye(3) * 0.1
    with pytest.raises(CertificateError, match="not negative definite"):
        QuaternionDs(ds.mixture, unstable, ds.attractor)
    marginal = np.array(ds.A)
    marginal[0] = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # margin 0
    with pytest.raises(CertificateError, match=r"k = \[0\]"):
        QuaternionDs(ds.mixture, marginal, ds.attractor)
    with pytest.raises(InvalidInputError, match=r"shape \(2, 3, 3\)"):
        QuaternionDs(ds.mixture, np.asarray(ds.A)[:1], ds.attractor)
    with pytest.raises(InvalidInputError, match="finite system"):
        QuaternionDs(ds.mixture, np.full((2, 3, 3), np.nan), ds.attractor)
    with pytest.raises(InvalidInputError, match="non-zero"):
        QuaternionDs(ds.mixture, ds.A, np.zeros(4))
    with pytest.raises(InvalidInputError, match="GaussianMixture"):
        QuaternionDs({"priors": [1.0]}, ds.A, ds.attractor)  # type: ignore[arg-type]
    mix2 = GaussianMixture(np.array([1.0]), np.zeros((1, 2)), np.eye(2)[None])
    with pytest.raises(InvalidInputError, match="3-D chart"):
        QuaternionDs(mix2, ds.A[:1], ds.attractor)


_DS_ARRAYS = ("A", "attractor", "_basis", "_basis_T", "_A_flat", "_lmi", "_W", "_c", "_log_norm")


def test_hot_path_tables_and_trusted_constructor(synthetic_ds: QuaternionDs) -> None:
    ds = synthetic_ds
    mix = ds.mixture
    # the scheduling tables (the mixture's own arrays) are those of its Cholesky factors
    chol = np.linalg.cholesky(mix.covariances)
    chol_inv = np.linalg.inv(chol)
    np.testing.assert_array_equal(ds._W, chol_inv.reshape(-1, 3))
    np.testing.assert_array_equal(ds._c, np.einsum("kij,kj->ki", chol_inv, mix.means).ravel())
    log_norm = (
        np.log(mix.priors) - np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
        - 1.5 * np.log(2 * np.pi)
    )  # fmt: skip
    np.testing.assert_array_equal(ds._log_norm, log_norm)
    z = np.array([0.1, -0.2, 0.05])
    np.testing.assert_allclose(ds._gamma(z), mix.posterior_one(z), rtol=0, atol=1e-15)
    # the internal constructor (solver-verified matrices and eigenvalues) stores the same
    q = -2.0 * np.asarray(ds.attractor)  # not unit, w < 0
    pub = QuaternionDs(mix, np.asarray(ds.A), q)
    lmi = lmi_max_eigenvalues(np.asarray(ds.A))
    fast = QuaternionDs._trusted(mix, np.array(ds.A), q, lmi)
    for nm in _DS_ARRAYS:
        a, b = getattr(pub, nm), getattr(fast, nm)
        np.testing.assert_array_equal(a, b, err_msg=nm)
        assert not b.flags.writeable, nm
        assert a.flags.c_contiguous == b.flags.c_contiguous, nm
    assert lmi.flags.writeable  # the caller's array is not frozen
    with pytest.raises(CertificateError, match="not stable"):
        QuaternionDs._trusted(mix, np.array(ds.A), q, np.array([-1.0, 0.0]))


def test_dict_round_trip(synthetic_ds: QuaternionDs) -> None:
    ds2 = QuaternionDs.from_dict(synthetic_ds.to_dict())
    rng = np.random.default_rng(1)
    for q in _unit(rng, 20):
        np.testing.assert_array_equal(
            ds2.angular_velocity(q, 0.01), synthetic_ds.angular_velocity(q, 0.01)
        )
    with pytest.raises(InvalidInputError, match="lacks key"):
        QuaternionDs.from_dict({"A": []})


def test_impl_matches_reference_composition(synthetic_ds: QuaternionDs) -> None:
    ds = synthetic_ds
    rng = np.random.default_rng(2)
    Q = _unit(rng, 100)
    Z = chart_from_quaternions(ds.attractor, Q)
    Zdot = ds.chart_velocities(Z)
    for q, z, zdot in zip(Q, Z, Zdot, strict=True):
        np.testing.assert_allclose(ds.chart_coordinates(q), z, atol=1e-14)
        np.testing.assert_allclose(ds.chart_velocity(q), zdot, atol=1e-12)
        np.testing.assert_allclose(ds.chart_velocity(-q), zdot, atol=1e-12)  # sign-invariant
        for dt in (1e-3, 0.05):
            q_next = ds.next_orientation(q, dt)
            assert q_next @ q >= 0.0
            expect = quaternions_from_chart(ds.attractor, (z + dt * zdot)[None])[0]
            np.testing.assert_allclose(q_next, np.sign(q_next @ expect) * expect, atol=1e-14)
            omega = rotvec_from_quaternion(quat_multiply(q_next, quat_conjugate(q))) / dt
            np.testing.assert_allclose(ds.angular_velocity_impl(q, dt), omega, atol=1e-9)
            np.testing.assert_allclose(ds.angular_velocity(-q, dt), omega, atol=1e-9)
    # at the attractor the DS is at rest
    np.testing.assert_allclose(ds.angular_velocity(ds.attractor, 0.01), 0.0, atol=1e-15)
    np.testing.assert_allclose(ds.chart_velocity(ds.attractor), 0.0, atol=1e-15)


def test_angular_velocity_matches_quaternion_derivative(synthetic_ds: QuaternionDs) -> None:
    """FD check: omega (small dt) = 2 vec(qdot * q^-1) along q(t) = chart^-1(z + t zdot)."""
    ds = synthetic_ds
    rng = np.random.default_rng(3)
    h = 1e-6
    for q in _unit(rng, 50):
        z = ds.chart_coordinates(q)
        zdot = ds.chart_velocity(q)
        qp = quaternions_from_chart(ds.attractor, (z + h * zdot)[None])[0]
        qm = quaternions_from_chart(ds.attractor, (z - h * zdot)[None])[0]
        q_h = quaternions_from_chart(ds.attractor, z[None])[0]
        qdot = (qp - qm) / (2 * h)
        omega_fd = 2.0 * quat_multiply(qdot, quat_conjugate(q_h))[:3]  # world frame
        np.testing.assert_allclose(
            ds.angular_velocity(q, 1e-7), omega_fd, atol=1e-5 * (1 + np.linalg.norm(omega_fd))
        )


def test_world_frame_integration_reaches_the_attractor(synthetic_ds: QuaternionDs) -> None:
    ds = synthetic_ds
    rng = np.random.default_rng(4)
    dt, n = 0.01, 1500
    body_errors = []
    for _ in range(3):
        ax = rng.normal(size=3)
        q0 = quat_multiply(
            quaternion_from_rotvec(np.deg2rad(80) * ax / np.linalg.norm(ax)), ds.attractor
        )
        Q = rollout_orientation(ds, q0, dt, n)
        assert Q.shape == (n + 1, 4)
        assert quaternion_distance(Q[-1], ds.attractor) < HALF_DEG
        # the same omega applied in the body frame (q <- q exp(omega dt)) is wrong
        q = q0.copy()
        for _ in range(n):
            q = quat_multiply(q, quaternion_from_rotvec(ds.angular_velocity_impl(q, dt) * dt))
            q /= np.linalg.norm(q)
        body_errors.append(quaternion_distance(q, ds.attractor))
    assert max(body_errors) > np.deg2rad(5.0)


def test_lyapunov_decreases_at_random_states(synthetic_ds: QuaternionDs) -> None:
    ds = synthetic_ds
    rng = np.random.default_rng(5)
    for q in _unit(rng, 500):
        V = ds.lyapunov(q)
        if V < 1e-12:
            continue
        assert ds.lyapunov_derivative(q) <= -ds.lmi_margin * V * (1 - 1e-9)
        assert ds.lyapunov(ds.next_orientation(q, 1e-3)) < V
    assert ds.lyapunov(ds.attractor) == pytest.approx(0.0, abs=1e-30)


def test_bad_state_inputs_raise(synthetic_ds: QuaternionDs) -> None:
    ds = synthetic_ds
    q = np.array([0.0, 0.0, 0.0, 1.0])
    with pytest.raises(InvalidInputError, match="finite"):
        ds.angular_velocity([np.nan, 0.0, 0.0, 1.0], 0.01)
    with pytest.raises(InvalidInputError, match="non-zero"):
        ds.next_orientation(np.zeros(4), 0.01)
    with pytest.raises(InvalidInputError, match=r"shape \(4,\)"):
        ds.chart_velocity(np.ones(3))
    with pytest.raises(InvalidInputError, match="dt > 0"):
        ds.angular_velocity(q, 0.0)
    with pytest.raises(InvalidInputError, match="dt > 0"):
        ds.next_orientation(q, np.nan)
    with pytest.raises(InvalidInputError, match=r"shape \(N, 3\)"):
        ds.chart_velocities(np.zeros(3))
    with pytest.raises(InvalidInputError, match="n_steps"):
        rollout_orientation(ds, q, 0.01, -1)


# ------------------------------------------------------------------- fitting


def test_fit_on_synthetic_rotation_recovers_a_stable_ds() -> None:
    """A demonstration generated by a known stable linear DS in the chart is fitted closely."""
    rng = np.random.default_rng(6)
    q_att = _unit(rng)
    A_true = np.array([[-1.0, -0.8, 0.0], [0.8, -1.0, 0.0], [0.0, 0.0, -0.6]])
    dt = 0.01
    t = np.arange(400) * dt
    z = np.array([0.6, -0.3, 0.4])
    Z = [z]
    for _ in range(len(t) - 1):
        z = z + dt * A_true @ z
        Z.append(z)
    Q = quaternions_from_chart(q_att, np.asarray(Z))
    Q[::7] *= -1.0  # antipodal sign flips in the data are harmless
    ds = fit_quaternion_ds(Q, t, _time_split_labels(len(t), 2), attractor=q_att, eps=0.05)
    assert np.all(ds.lmi_max_eigenvalues <= -0.05 * (1 - 1e-6))
    Zs = chart_from_quaternions(ds.attractor, Q)
    rel = np.linalg.norm(ds.chart_velocities(Zs) - Zs @ A_true.T) / np.linalg.norm(Zs @ A_true.T)
    assert rel < 0.05


def test_fit_on_book_placing_demo(
    book_demo: tuple[np.ndarray, np.ndarray], book_ds: QuaternionDs
) -> None:
    Q, t = book_demo
    ds = book_ds
    assert ds.n_components == 4
    assert ds.attractor[3] >= 0.0
    assert quaternion_distance(ds.attractor, Q[-1]) < 1e-12  # default attractor: last sample
    # strict LMI margin, checked directly on the matrices (with the learned P-QLF)
    PA = ds.P[None] @ ds.A
    sym_max = np.linalg.eigvalsh(PA + np.swapaxes(PA, 1, 2))[:, -1]
    assert np.all(sym_max <= -1e-2 * (1 - 1e-6))
    assert np.all(sym_max < 0.0)
    # rollout from the demonstration's start, at the demonstration's rate
    Qr = rollout_orientation(ds, Q[0], 0.01, 3000)
    err = quaternion_distance(Qr, ds.attractor)
    assert err[0] > np.deg2rad(70.0)  # the demo rotates ~80 deg
    assert err[-1] < HALF_DEG
    assert np.all(np.isfinite(Qr))


def test_book_placing_random_starts_converge(
    book_demo: tuple[np.ndarray, np.ndarray], book_ds: QuaternionDs
) -> None:
    Q, _ = book_demo
    ds = book_ds
    q0 = Q[0] / np.linalg.norm(Q[0])
    rng = np.random.default_rng(7)
    final = []
    for _ in range(50):
        ax = rng.normal(size=3)
        angle = np.deg2rad(60.0) * rng.uniform() ** (1 / 3)  # uniform in the 60 deg ball
        start = quat_multiply(quaternion_from_rotvec(angle * ax / np.linalg.norm(ax)), q0)
        final.append(
            quaternion_distance(rollout_orientation(ds, start, 0.02, 500)[-1], ds.attractor)
        )
    assert max(final) < HALF_DEG


def test_book_placing_lyapunov_decreases(book_ds: QuaternionDs) -> None:
    rng = np.random.default_rng(8)
    for q in _unit(rng, 300):
        V = book_ds.lyapunov(q)
        assert book_ds.lyapunov_derivative(q) < 0.0
        assert book_ds.lyapunov(book_ds.next_orientation(q, 1e-3)) < V


def test_fit_is_invariant_to_sign_flips(
    book_demo: tuple[np.ndarray, np.ndarray], book_ds: QuaternionDs
) -> None:
    Q, t = book_demo
    rng = np.random.default_rng(9)
    signs = rng.choice([-1.0, 1.0], size=(len(t), 1))
    Q_in = signs * Q
    Q_copy = Q_in.copy()
    ds = fit_quaternion_ds(Q_in, t, _time_split_labels(len(t), 4), eps=1e-2)
    np.testing.assert_array_equal(Q_in, Q_copy)  # caller's array untouched
    np.testing.assert_allclose(ds.attractor, book_ds.attractor, atol=1e-15)
    np.testing.assert_allclose(ds.mixture.means, book_ds.mixture.means, atol=1e-12)
    np.testing.assert_allclose(ds.A, book_ds.A, atol=1e-5)


def test_fit_with_position_clustering_labels(
    book_demo: tuple[np.ndarray, np.ndarray], datasets_dir: Path
) -> None:
    from emp_core.ds import gmm

    h5py = pytest.importorskip("h5py")
    Q, t = book_demo
    with h5py.File(datasets_dir / DEMO_FILE, "r") as f:
        X = np.asarray(f["demo_001"]["ee_pos"], dtype=float)
    clustering = gmm.fit_damm(X, np.gradient(X, t, axis=0))
    ds = fit_quaternion_ds(Q, t, clustering.labels)
    assert ds.n_components == clustering.n_components
    assert (
        quaternion_distance(rollout_orientation(ds, Q[0], 0.01, 3000)[-1], ds.attractor) < HALF_DEG
    )


def test_fit_bad_inputs_raise(book_demo: tuple[np.ndarray, np.ndarray]) -> None:
    Q, t = book_demo
    n = len(t)
    labels = _time_split_labels(n, 3)
    bad = Q.copy()
    bad[5, 1] = np.nan
    with pytest.raises(InvalidInputError, match="finite"):
        fit_quaternion_ds(bad, t, labels)
    bad = Q.copy()
    bad[7] = 0.0
    with pytest.raises(InvalidInputError, match="non-zero"):
        fit_quaternion_ds(bad, t, labels)
    with pytest.raises(InvalidInputError, match=r"shape \(n, 4\)"):
        fit_quaternion_ds(Q[:, :3], t, labels)
    with pytest.raises(InvalidInputError, match=rf"t with shape \({n},\)"):
        fit_quaternion_ds(Q, t[:-1], labels)
    with pytest.raises(InvalidInputError, match=rf"labels with shape \({n},\)"):
        fit_quaternion_ds(Q, t, labels[:-1])
    with pytest.raises(InvalidInputError, match="integer"):
        fit_quaternion_ds(Q, t, labels + 0.5)
    with pytest.raises(InvalidInputError, match=r"empty: \[1\]"):
        fit_quaternion_ds(Q, t, np.where(labels == 1, 2, labels))
    with pytest.raises(InvalidInputError, match="non-negative"):
        fit_quaternion_ds(Q, t, labels - 1)
    t_bad = t.copy()
    t_bad[10] = t_bad[9]
    with pytest.raises(DemonstrationError, match="strictly increasing"):
        fit_quaternion_ds(Q, t_bad, labels)
    with pytest.raises(InvalidInputError, match="eps > 0"):
        fit_quaternion_ds(Q, t, labels, eps=0.0)
    with pytest.raises(InvalidInputError, match="cov_floor > 0"):
        fit_quaternion_ds(Q, t, labels, cov_floor=-1.0)
    with pytest.raises(InvalidInputError, match="attractor"):
        fit_quaternion_ds(Q, t, labels, attractor=[0.0, 0.0, 0.0, 0.0])
    glitch = Q.copy()
    glitch[100] = quat_multiply(quaternion_from_rotvec([0.0, 0.0, 1.5]), glitch[100])
    with pytest.raises(DemonstrationError, match="jumps"):
        fit_quaternion_ds(glitch, t, labels)


def test_fit_rejects_matrices_that_miss_the_margin(
    book_demo: tuple[np.ndarray, np.ndarray], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The LMIs are re-checked after the solver: a result with half the margin is refused."""
    Q, t = book_demo
    labels = _time_split_labels(len(t), 3)

    def weak_solver(x_rel, xdot, gamma, P, *, eps, max_norm, rate=0.0):  # noqa: ANN001, ANN202
        return np.tile(-0.25 * eps * np.eye(3), (gamma.shape[1], 1, 1))  # A + A^T = -eps/2 I

    monkeypatch.setattr(quaternion_ds, "fit_lpv_matrices", weak_solver)
    with pytest.raises(CertificateError, match="violate"):
        fit_quaternion_ds(Q, t, labels, eps=0.1, p_method="identity")


def test_fit_infeasible_bounds_raise(book_demo: tuple[np.ndarray, np.ndarray]) -> None:
    Q, t = book_demo
    with pytest.raises(InvalidInputError, match="Infeasible bounds"):
        fit_quaternion_ds(Q, t, _time_split_labels(len(t), 3), eps=10.0, max_norm=1.0)


def _still_hand_demo(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A demo whose hand turns by 0.6 deg in 3.6 s, seen through 0.05 deg tracker noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 3.6, 0.01)
    s = t / t[-1]
    q_goal = _unit(rng)
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    rv = np.outer((1.0 - (10 * s**3 - 15 * s**4 + 6 * s**5)) * np.deg2rad(0.6), axis)
    rv += np.deg2rad(0.05) * rng.normal(size=rv.shape)
    Q = np.stack([quat_multiply(quaternion_from_rotvec(r), q_goal) for r in rv])
    labels = np.minimum((4 * s).astype(int), 3)
    return Q, t, labels


def test_rate_prior_tames_a_nearly_constant_orientation() -> None:
    """Without the prior the noise-driven fit spirals; with it the DS converges at ~1/s."""
    Q, t, labels = _still_hand_demo()
    plain = fit_quaternion_ds(Q, t, labels, prior_scale=0.0)
    ds = fit_quaternion_ds(Q, t, labels)
    def rates(d):
        eig = np.concatenate([np.linalg.eigvals(A) for A in d.A])
        return float(np.max(np.abs(eig.imag))), float(np.min(-eig.real))
    imag_plain, slow_plain = rates(plain)
    imag, slow = rates(ds)
    assert imag_plain > 3.0 or slow_plain < 0.1, (imag_plain, slow_plain)  # what the prior fixes
    assert imag < 1.0 and slow > 0.3, (imag, slow)
    # a 5 deg error closes to < 0.5 deg within 5 s (the plain fit need not)
    q0 = quat_multiply(quaternion_from_rotvec(np.deg2rad([5.0, 0.0, 0.0])), ds.attractor)
    traj = rollout_orientation(ds, q0, 0.01, 500)
    assert quaternion_distance(traj[-1], ds.attractor) < np.deg2rad(0.5)


def test_rate_prior_barely_moves_a_well_excited_fit() -> None:
    """A demo turning by ~90 deg: the prior's pull is of order (scale / spread)^2."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 4.0, 0.01)
    s = t / t[-1]
    q_goal = _unit(rng)
    rv = np.outer(1.0 - (10 * s**3 - 15 * s**4 + 6 * s**5), np.array([1.2, -0.6, 0.5]))
    Q = np.stack([quat_multiply(quaternion_from_rotvec(r), q_goal) for r in rv])
    labels = np.minimum((3 * s).astype(int), 2)
    plain = fit_quaternion_ds(Q, t, labels, prior_scale=0.0)
    ds = fit_quaternion_ds(Q, t, labels)
    # the demonstrated motion is reproduced as without the prior (the data span one axis of
    # the chart: the A_k off that axis are the prior's, and were arbitrary before)
    Z = chart_from_quaternions(ds.attractor, Q)
    rel = np.linalg.norm(ds.chart_velocities(Z) - plain.chart_velocities(Z)) / np.linalg.norm(
        plain.chart_velocities(Z)
    )
    assert rel < 0.02, rel


def test_rate_prior_samples_and_bad_values() -> None:
    gamma = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0], [0.0, 1.0]])
    Z, Zd, G = quaternion_ds.orientation_prior_samples(gamma, rate=2.0, scale=0.1)
    assert Z.shape == (6, 3) and G.shape == (6, 2)
    np.testing.assert_allclose(Zd, -2.0 * Z)
    # squared residual of A on the pseudo-samples = scale^2 N_k ||A_k + rate I||_F^2
    A = np.stack([_stable_matrix(np.random.default_rng(1), 0.1)] * 2)
    res = np.einsum("nk,kij,nj->ni", G, A, Z) - Zd
    expected = sum(
        0.01 * nk * np.sum((A[k] + 2.0 * np.eye(3)) ** 2) for k, nk in enumerate([1.5, 2.5])
    )
    assert np.sum(res**2) == pytest.approx(expected, rel=1e-12)
    assert quaternion_ds.orientation_prior_samples(gamma, scale=0.0)[0].shape == (0, 3)
    with pytest.raises(InvalidInputError, match="prior_rate"):
        quaternion_ds.orientation_prior_samples(gamma, rate=0.0)
    with pytest.raises(InvalidInputError, match="prior_scale"):
        quaternion_ds.orientation_prior_samples(gamma, scale=float("nan"))
    with pytest.raises(InvalidInputError, match="gamma"):
        quaternion_ds.orientation_prior_samples(np.ones(3))

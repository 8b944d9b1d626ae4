"""Stability certificates of a learned SE(3) policy.

A policy is certified when

1. every position LMI holds: ``max eig(A_k^T P + P A_k) <= -margin`` for all k,
2. every orientation LMI holds: ``max eig(A_k^T P_q + P_q A_k) <= -margin`` for all k
   (``P_q`` the orientation DS's P-QLF; the identity for the paper's fixed V),
3. each part has the exponential rate it claims (``LpvDs.rate``, ``QuaternionDs.rate``):
   the certified rate ``alpha = min_k -lambda_max(T^-T (A_k^T P + P A_k) T^-1) / 2``
   (``P = T^T T``; the largest alpha with ``A_k^T P + P A_k <= -2 alpha P``, so the
   P-norm of the error decays at least as ``exp(-alpha t)``) is at least the claimed one,
4. the Lyapunov derivatives are negative at random states sampled around the
   policy's Gaussians and attractor (a numerical cross-check of 1-3 that also catches
   a wrong attractor or non-finite parameters):
   ``Vdot_x(x) = 2 (x - x*)^T P f(x) < 0`` and ``Vdot_q(z) = 2 z^T P_q zdot(z) < 0``.

The LMIs are the certificate (they imply global asymptotic stability of the position
DS and asymptotic stability of the orientation DS on the open hemisphere around q*);
the samples are evidence that the implementation evaluates what the LMIs certify.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from . import mixture_kernels
from .lpvds import LpvDs
from .mixture import GaussianMixture
from .quaternion_ds import QuaternionDs

__all__ = ["CertifiablePolicy", "CertificateReport", "certify"]

DEFAULT_MARGIN = 1e-6


class CertifiablePolicy(Protocol):
    """What :func:`certify` reads of a policy: its two parts (an
    :class:`~emp_core.ds.policy.Se3Policy` is one; typed structurally so that the certificate
    does not depend on the policy module, which depends on it)."""

    @property
    def position(self) -> LpvDs: ...

    @property
    def orientation(self) -> QuaternionDs: ...


@dataclass(frozen=True)
class CertificateReport:
    """Outcome of :func:`certify`.

    Attributes
    ----------
    ok : bool
        True when every check passed.
    position_lmi : (K,) max eigenvalue of ``A_k^T P + P A_k`` per Gaussian (must be < 0).
    orientation_lmi : (K,) max eigenvalue of ``A_k^T P_q + P_q A_k`` per Gaussian (< 0).
    position_vdot_max : max over samples of ``Vdot_x / |x - x*|^2`` [1/s] (must be < 0).
    orientation_vdot_max : max over samples of ``Vdot_q / |z|^2`` [1/s] (must be < 0).
    n_samples : number of random states checked per DS.
    failures : human-readable reasons, empty when ``ok``.
    position_rate, orientation_rate : certified exponential rates [1/s] of the two parts
        (module docstring, item 3; nan when P is not positive definite).
    position_rate_required, orientation_rate_required : the rates the DSs claim [1/s].
    """

    ok: bool
    position_lmi: NDArray[np.float64]
    orientation_lmi: NDArray[np.float64]
    position_vdot_max: float
    orientation_vdot_max: float
    n_samples: int
    failures: tuple[str, ...] = field(default_factory=tuple)
    position_rate: float = float("nan")
    orientation_rate: float = float("nan")
    position_rate_required: float = 0.0
    orientation_rate_required: float = 0.0

    def summary(self) -> str:
        status = "certified" if self.ok else "NOT certified: " + "; ".join(self.failures)
        return (
            f"{status} (max eig pos {np.max(self.position_lmi):.3g}, ori {np.max(self.orientation_lmi):.3g}; "
            f"rate pos {self.position_rate:.3g} >= {self.position_rate_required:.3g}, "
            f"ori {self.orientation_rate:.3g} >= {self.orientation_rate_required:.3g} 1/s; "
            f"sampled Vdot/|e|^2 pos {self.position_vdot_max:.3g}, ori {self.orientation_vdot_max:.3g})"
        )


def _draws(
    rng: np.random.Generator, n: int, K: int, d: int, spread: float
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """The random numbers of one set of sample points (:func:`_points_around`): components
    (n,), uniform coordinates (n, d) and standard normal offsets (n // 4, d)."""
    ks = rng.integers(0, K, size=n)
    z = rng.uniform(-spread, spread, size=(n, d))
    # rng.normal(scale=s) is s * standard_normal (bit for bit): scaled in _points_around
    g = rng.standard_normal(size=(n // 4, d))
    return ks, z, g


@lru_cache(maxsize=32)
def _cached_draws(seed: int, n: int, shapes: tuple[tuple[int, int], ...], spread: float):
    """The draws of consecutive sample sets (one :func:`_draws` per (K, d) in ``shapes``)
    from ``default_rng(seed)``: they depend on nothing else, so repeated certificates (one
    per elastic update) reuse them. Read-only arrays."""
    rng = np.random.default_rng(seed)
    out = []
    for K, d in shapes:
        arrs = _draws(rng, n, K, d, spread)
        for a in arrs:
            a.setflags(write=False)
        out.append(arrs)
    return tuple(out)


def _points_around(
    mixture,
    center: NDArray[np.float64],
    ks: NDArray[np.int64],
    z: NDArray[np.float64],
    g: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Points around the Gaussians (within ``spread`` sigma) and around ``center``, from the
    draws of :func:`_draws`."""
    L = mixture._chol  # np.linalg.cholesky(mixture.covariances), computed by the mixture
    pts = mixture.means[ks] + np.einsum("nij,nj->ni", L[ks], z)
    # a quarter of the samples around the attractor, at the scale of the whole mixture
    # (the largest per-axis peak-to-peak of the means and the centre)
    means = mixture.means
    span = np.maximum(means.max(axis=0), center) - np.minimum(means.min(axis=0), center)
    scale = span.max() + 1e-3
    pts[: g.shape[0]] = center + scale * g
    return pts


def _row_dots(A: NDArray[np.float64], B: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N,) ``(A * B).sum(axis=1)`` of (N, d) arrays, d < 8: the same sums in the same
    order (numpy adds fewer than 8 terms in sequence), as column additions (a reduction
    over a length-3 axis costs ~3x more)."""
    P = A * B
    out = P[:, 0].copy()
    for j in range(1, P.shape[1]):
        out += P[:, j]
    return out


def certify(
    policy: CertifiablePolicy,
    *,
    n_samples: int = 400,
    margin: float = DEFAULT_MARGIN,
    seed: int = 0,
) -> CertificateReport:
    """Check every LMI of ``policy`` and sample the Lyapunov derivatives; see module docstring.

    Parameters
    ----------
    policy : CertifiablePolicy
        An :class:`~emp_core.ds.policy.Se3Policy` (anything with its ``position`` LpvDs and
        ``orientation`` QuaternionDs).
    n_samples : int
        Random states per DS (seeded, reproducible).
    margin : float
        Required negativity of the LMI eigenvalues (> 0 means strict).
    seed : int
    """
    failures: list[str] = []
    pos = policy.position
    ori = policy.orientation
    Pq = np.asarray(ori.P, dtype=float)  # always set (identity when built without P)
    parts = (pos.A, pos.P, pos.attractor, ori.A, Pq, ori.attractor)
    # one finiteness test of all parameters (their shapes are checked below, by use)
    finite = bool(np.isfinite(np.concatenate([np.ravel(a) for a in parts])).all())
    if not finite:
        nan = np.array([np.nan])
        return CertificateReport(
            False, nan, nan, float("nan"), float("nan"), 0, ("non-finite parameters",)
        )
    A = np.asarray(pos.A)
    Pm = np.asarray(pos.P)
    K = A.shape[0]
    Ao = np.asarray(ori.A)
    # the compiled kernels (3-D parts) or numpy: the same values up to rounding
    use_kernels = (
        mixture_kernels.use_kernels() and A.shape[1:] == (3, 3) and Ao.shape[1:] == (3, 3)
    )
    # eigenvalues of P, of every position LMI (as emp_core.ds.linalg.lmi_max_eigenvalues,
    # per matrix) and of the rate matrices of both parts, in one call (eigvalsh works
    # matrix by matrix: the same values as separate calls)
    if use_kernels:
        # the same eigenvalues, matrix by matrix in one compiled call
        pos_lmi, top, pmins = mixture_kernels.certificate_eigenvalues(A, Pm, Ao, Pq)
        p_min = pmins[0]
        pos_rate, ori_rate = _rates(top, K, pmins > 0.0)
    else:
        PA = Pm[None] @ A
        sym_b, rate_ok = _rate_matrices(A, Pm, Ao, Pq)
        ev = np.linalg.eigvalsh(np.concatenate([Pm[None], PA + PA.transpose(0, 2, 1), sym_b]))
        p_min = ev[0, 0]
        pos_lmi = ev[1 : K + 1, -1]
        pos_rate, ori_rate = _rates(ev[K + 1 :, -1], K, rate_ok)
    # the orientation DS's own max eigenvalues of A_k + A_k^T, computed from its (read-only)
    # A when it was built (emp_core.ds.linalg.lmi_max_eigenvalues(ori.A, ori.P), bit for bit)
    ori_lmi = np.array(ori.lmi_max_eigenvalues)
    if p_min <= 0.0:
        failures.append("P is not positive definite")
    if (pos_lmi > -margin).any():
        failures.append(
            f"position LMI violated for Gaussian(s) {np.flatnonzero(pos_lmi > -margin).tolist()}"
        )
    if (ori_lmi > -margin).any():
        failures.append(
            f"orientation LMI violated for Gaussian(s) {np.flatnonzero(ori_lmi > -margin).tolist()}"
        )
    for part, got, need in (
        ("position", pos_rate, float(pos.rate)),
        ("orientation", ori_rate, float(ori.rate)),
    ):
        if not got >= need * (1.0 - _RATE_RTOL):  # (nan fails too)
            failures.append(f"{part} rate {got:.4g} 1/s below the claimed {need:.4g} 1/s")

    # the draws of default_rng(seed) for the position, then the orientation samples
    draws_x, draws_z = _cached_draws(
        int(seed),
        int(n_samples),
        (pos.mixture.means.shape, ori.mixture.means.shape),
        3.0,
    )
    if use_kernels and _standard_evaluation(pos, ori):
        # the same points and Vdot ratios as below, each DS in one compiled loop
        pos_vdot = mixture_kernels.sampled_vdot_max(
            pos.mixture, A, Pm, np.asarray(pos.attractor), draws_x, 0.0
        )
        ori_vdot = mixture_kernels.sampled_vdot_max(
            ori.mixture, np.asarray(ori.A), Pq, _ZERO3, draws_z, _CHART_RADIUS
        )
    else:
        pos_vdot, ori_vdot = _sampled_vdots(pos, ori, Pq, draws_x, draws_z)
    if not np.isfinite(pos_vdot) or pos_vdot >= 0.0:
        failures.append(f"sampled position Vdot not negative (max Vdot/|e|^2 = {pos_vdot:.3g})")
    if not np.isfinite(ori_vdot) or ori_vdot >= 0.0:
        failures.append(f"sampled orientation Vdot not negative (max Vdot/|z|^2 = {ori_vdot:.3g})")
    return CertificateReport(
        ok=not failures,
        position_lmi=pos_lmi,
        orientation_lmi=ori_lmi,
        position_vdot_max=pos_vdot,
        orientation_vdot_max=ori_vdot,
        n_samples=n_samples,
        failures=tuple(failures),
        position_rate=pos_rate,
        orientation_rate=ori_rate,
        position_rate_required=float(pos.rate),
        orientation_rate_required=float(ori.rate),
    )


def _standard_evaluation(pos: LpvDs, ori: QuaternionDs) -> bool:
    """Whether both DS evaluate by the library's own formulas (their classes' and their
    mixtures' methods not overridden), which the compiled sampled check computes from the
    same stored arrays (tested equal up to rounding). A DS evaluated otherwise is sampled
    through its own methods (the check is evidence that the implementation evaluates what
    the LMIs certify)."""
    return (
        type(pos)._velocities is LpvDs._velocities
        and type(ori)._chart_velocities is QuaternionDs._chart_velocities
        and type(pos.mixture) is GaussianMixture
        and type(ori.mixture) is GaussianMixture
    )


def _sampled_vdots(pos, ori, Pq, draws_x, draws_z) -> tuple[float, float]:
    """The max sampled ``Vdot / |e|^2`` of both DS (module docstring, item 4) in numpy
    (:func:`emp_core.ds.mixture_kernels.sampled_vdot_max` is the compiled version)."""
    X = _points_around(pos.mixture, np.asarray(pos.attractor), *draws_x)
    E = X - pos.attractor
    # the policy's own (unchecked: X is finite) evaluation of the DS
    F = pos._velocities(X)
    e2 = _row_dots(E, E)
    keep = e2 > 1e-12
    vdot_x = 2.0 * _row_dots(E @ pos.P, F)
    pos_vdot = float(np.max(vdot_x[keep] / e2[keep])) if keep.any() else -np.inf

    Z = _points_around(ori.mixture, _ZERO3, *draws_z)
    # stay inside the chart's domain (geodesic distance < pi/2 on S^3)
    nz = np.sqrt(_row_dots(Z, Z))  # = np.linalg.norm(Z, axis=1)
    Z = np.where(
        (nz > _CHART_RADIUS)[:, None], Z * (_CHART_RADIUS / np.maximum(nz, 1e-12))[:, None], Z
    )
    Zdot = ori._chart_velocities(Z)
    z2 = _row_dots(Z, Z)
    keepz = z2 > 1e-12
    vdot_q = 2.0 * _row_dots(Z @ Pq, Zdot)
    ori_vdot = float(np.max(vdot_q[keepz] / z2[keepz])) if keepz.any() else -np.inf
    return pos_vdot, ori_vdot


# radius [rad] of the chart points of the orientation samples (|z| = half the rotation
# angle to the attractor: inside the chart's domain |z| < pi/2)
_CHART_RADIUS = 1.5
_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)

#: Relative slack on the claimed rates (the LMI solver certifies them with eps > 0 to spare).
_RATE_RTOL = 1e-6


def _rate_matrices(
    A_pos: NDArray[np.float64],
    P_pos: NDArray[np.float64],
    A_ori: NDArray[np.float64],
    P_ori: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The (K_pos + K_ori, 3, 3) matrices ``sym(T A_k T^-1)`` whose largest eigenvalues give
    the certified rates (module docstring, item 3: ``min_k -lambda_max`` with ``P = T^T T``)
    of the position and the orientation part, and whether each part's P is positive
    definite (2,) (else its rate is nan)."""
    lam, U = np.linalg.eigh(np.stack([P_pos, P_ori]))
    ok = lam[:, 0] > 0.0
    s = np.sqrt(np.where(ok[:, None], lam, 1.0))
    T = s[:, :, None] * np.swapaxes(U, 1, 2)  # (2, 3, 3): T = diag(sqrt(lam)) U^T
    Ti = U / s[:, None, :]
    B = np.concatenate([T[0] @ A_pos @ Ti[0], T[1] @ A_ori @ Ti[1]])
    return 0.5 * (B + np.swapaxes(B, 1, 2)), ok


def _rates(top: NDArray[np.float64], K_pos: int, ok: NDArray[np.bool_]) -> tuple[float, float]:
    """The two rates from the largest eigenvalues ``top`` of :func:`_rate_matrices`'s."""
    pos = float(-top[:K_pos].max()) if ok[0] else float("nan")
    ori = float(-top[K_pos:].max()) if ok[1] else float("nan")
    return pos, ori

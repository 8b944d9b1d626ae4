"""Stability certificates of a learned SE(3) policy.

A policy is certified when

1. every position LMI holds: ``max eig(A_k^T P + P A_k) <= -margin`` for all k,
2. every orientation LMI holds: ``max eig(A_k + A_k^T) <= -margin`` for all k,
3. the Lyapunov derivatives are negative at random states sampled around the
   policy's Gaussians and attractor (a numerical cross-check of 1-2 that also catches
   a wrong attractor or non-finite parameters):
   ``Vdot_x(x) = 2 (x - x*)^T P f(x) < 0`` and ``Vdot_q(z) = 2 z^T zdot(z) < 0``.

The LMIs are the certificate (they imply global asymptotic stability of the position
DS and asymptotic stability of the orientation DS on the open hemisphere around q*);
the samples are evidence that the implementation evaluates what the LMIs certify.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # pragma: no cover
    from .policy import Se3Policy

__all__ = ["CertificateReport", "certify", "lmi_max_eigenvalues"]

DEFAULT_MARGIN = 1e-6


@dataclass(frozen=True)
class CertificateReport:
    """Outcome of :func:`certify`.

    Attributes
    ----------
    ok : bool
        True when every check passed.
    position_lmi : (K,) max eigenvalue of ``A_k^T P + P A_k`` per Gaussian (must be < 0).
    orientation_lmi : (K,) max eigenvalue of ``A_k + A_k^T`` per Gaussian (must be < 0).
    position_vdot_max : max over samples of ``Vdot_x / |x - x*|^2`` [1/s] (must be < 0).
    orientation_vdot_max : max over samples of ``Vdot_q / |z|^2`` [1/s] (must be < 0).
    n_samples : number of random states checked per DS.
    failures : human-readable reasons, empty when ``ok``.
    """

    ok: bool
    position_lmi: NDArray[np.float64]
    orientation_lmi: NDArray[np.float64]
    position_vdot_max: float
    orientation_vdot_max: float
    n_samples: int
    failures: tuple[str, ...] = field(default_factory=tuple)

    def summary(self) -> str:
        status = "certified" if self.ok else "NOT certified: " + "; ".join(self.failures)
        return (
            f"{status} (max eig pos {np.max(self.position_lmi):.3g}, ori {np.max(self.orientation_lmi):.3g}; "
            f"sampled Vdot/|e|^2 pos {self.position_vdot_max:.3g}, ori {self.orientation_vdot_max:.3g})"
        )


def lmi_max_eigenvalues(
    A: NDArray[np.float64], P: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """(K,) max eigenvalue of ``A_k^T P + P A_k`` (``P=None``: ``A_k + A_k^T``) for A (K, d, d)."""
    if P is None:
        S = A + np.swapaxes(A, 1, 2)
    else:
        PA = P[None] @ A
        S = PA + np.swapaxes(PA, 1, 2)
    return np.asarray(np.linalg.eigvalsh(S)[:, -1], dtype=np.float64)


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
    policy: Se3Policy, *, n_samples: int = 400, margin: float = DEFAULT_MARGIN, seed: int = 0
) -> CertificateReport:
    """Check every LMI of ``policy`` and sample the Lyapunov derivatives; see module docstring.

    Parameters
    ----------
    policy : Se3Policy
    n_samples : int
        Random states per DS (seeded, reproducible).
    margin : float
        Required negativity of the LMI eigenvalues (> 0 means strict).
    seed : int
    """
    failures: list[str] = []
    pos = policy.position
    ori = policy.orientation
    finite = all(np.isfinite(a).all() for a in (pos.A, pos.P, pos.attractor, ori.A, ori.attractor))
    if not finite:
        nan = np.array([np.nan])
        return CertificateReport(
            False, nan, nan, float("nan"), float("nan"), 0, ("non-finite parameters",)
        )
    A = np.asarray(pos.A)
    Pm = np.asarray(pos.P)
    # eigenvalues of P and of every position LMI in one call (as lmi_max_eigenvalues, per
    # matrix)
    PA = Pm[None] @ A
    ev = np.linalg.eigvalsh(np.concatenate([Pm[None], PA + PA.transpose(0, 2, 1)]))
    p_min = ev[0, 0]
    pos_lmi = ev[1:, -1]
    # the orientation DS's own max eigenvalues of A_k + A_k^T, computed from its (read-only)
    # A when it was built (lmi_max_eigenvalues(ori.A), bit for bit)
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

    # the draws of default_rng(seed) for the position, then the orientation samples
    draws_x, draws_z = _cached_draws(
        int(seed),
        int(n_samples),
        (pos.mixture.means.shape, ori.mixture.means.shape),
        3.0,
    )
    X = _points_around(pos.mixture, np.asarray(pos.attractor), *draws_x)
    E = X - pos.attractor
    # the policy's own (unchecked: X is finite) evaluation of the DS
    F = pos._velocities(X)
    e2 = _row_dots(E, E)
    keep = e2 > 1e-12
    vdot_x = 2.0 * _row_dots(E @ pos.P, F)
    pos_vdot = float(np.max(vdot_x[keep] / e2[keep])) if keep.any() else -np.inf

    Z = _points_around(ori.mixture, np.zeros(3), *draws_z)
    # stay inside the chart's domain (geodesic distance < pi/2 on S^3)
    nz = np.sqrt(_row_dots(Z, Z))  # = np.linalg.norm(Z, axis=1)
    Z = np.where((nz > 1.5)[:, None], Z * (1.5 / np.maximum(nz, 1e-12))[:, None], Z)
    Zdot = ori._chart_velocities(Z)
    z2 = _row_dots(Z, Z)
    keepz = z2 > 1e-12
    vdot_q = 2.0 * _row_dots(Z, Zdot)
    ori_vdot = float(np.max(vdot_q[keepz] / z2[keepz])) if keepz.any() else -np.inf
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
    )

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


def _sample_around(
    mixture, center: NDArray[np.float64], n: int, rng: np.random.Generator, spread: float = 3.0
) -> NDArray[np.float64]:
    """Points around the Gaussians (within ``spread`` sigma) and around ``center``."""
    K, d = mixture.means.shape
    ks = rng.integers(0, K, size=n)
    L = np.linalg.cholesky(mixture.covariances)
    z = rng.uniform(-spread, spread, size=(n, d))
    pts = mixture.means[ks] + np.einsum("nij,nj->ni", L[ks], z)
    # a quarter of the samples around the attractor, at the scale of the whole mixture
    scale = np.max(np.ptp(np.vstack([mixture.means, center[None]]), axis=0)) + 1e-3
    m = n // 4
    pts[:m] = center + rng.normal(scale=scale, size=(m, d))
    return pts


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
    finite = all(
        np.all(np.isfinite(a)) for a in (pos.A, pos.P, pos.attractor, ori.A, ori.attractor)
    )
    if not finite:
        nan = np.array([np.nan])
        return CertificateReport(
            False, nan, nan, float("nan"), float("nan"), 0, ("non-finite parameters",)
        )
    if np.min(np.linalg.eigvalsh(pos.P)) <= 0.0:
        failures.append("P is not positive definite")
    pos_lmi = lmi_max_eigenvalues(np.asarray(pos.A), np.asarray(pos.P))
    ori_lmi = lmi_max_eigenvalues(np.asarray(ori.A))
    if np.any(pos_lmi > -margin):
        failures.append(
            f"position LMI violated for Gaussian(s) {np.flatnonzero(pos_lmi > -margin).tolist()}"
        )
    if np.any(ori_lmi > -margin):
        failures.append(
            f"orientation LMI violated for Gaussian(s) {np.flatnonzero(ori_lmi > -margin).tolist()}"
        )

    rng = np.random.default_rng(seed)
    X = _sample_around(pos.mixture, np.asarray(pos.attractor), n_samples, rng)
    E = X - pos.attractor
    # the policy's own (unchecked: X is finite) evaluation of the DS
    F = pos._velocities(X)
    e2 = np.sum(E * E, axis=1)
    keep = e2 > 1e-12
    vdot_x = 2.0 * np.sum((E @ pos.P) * F, axis=1)
    pos_vdot = float(np.max(vdot_x[keep] / e2[keep])) if np.any(keep) else -np.inf

    Z = _sample_around(ori.mixture, np.zeros(3), n_samples, rng)
    # stay inside the chart's domain (geodesic distance < pi/2 on S^3)
    nz = np.linalg.norm(Z, axis=1)
    Z = np.where((nz > 1.5)[:, None], Z * (1.5 / np.maximum(nz, 1e-12))[:, None], Z)
    Zdot = ori._chart_velocities(Z)
    z2 = np.sum(Z * Z, axis=1)
    keepz = z2 > 1e-12
    vdot_q = 2.0 * np.sum(Z * Zdot, axis=1)
    ori_vdot = float(np.max(vdot_q[keepz] / z2[keepz])) if np.any(keepz) else -np.inf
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

"""Position LPV-DS: the certified first-order dynamical system of the end-effector position.

    f(x) = sum_k gamma_k(x) A_k (x - x*),      V(x) = (x - x*)^T P (x - x*),

with ``gamma_k`` the posterior of a :class:`~emp_core.ds.mixture.GaussianMixture` (K
Gaussians in position space) and ``A_k^T P + P A_k <= -eps I`` for every k, so that
``Vdot = 2 (x - x*)^T P f(x) <= -eps |x - x*|^2 < 0`` away from the attractor: the DS is
globally asymptotically stable at x*. Shapes: x (d,) or X (N, d) [m] in the base frame,
velocities [m/s], d = 3 (or 2 for planar data such as LASA).

:class:`LpvDs` is the (frozen) value object; :func:`fit_lpvds` learns one from a
demonstration and a mixture (P by :mod:`emp_core.ds.lyapunov`, A_k by :mod:`emp_core.ds.lmi`)
and refuses to return one that fails its LMIs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import CertificateError, InvalidInputError, OptimizationError

from .linalg import lmi_max_eigenvalues
from .lmi import DEFAULT_EPS, DEFAULT_MAX_NORM, fit_lpv_matrices, rate_prior_samples
from .lyapunov import DEFAULT_EPS as DEFAULT_P_EPS
from .lyapunov import fit_p_baseline, fit_p_convex, fit_p_gmm
from .mixture import GaussianMixture

__all__ = ["LpvDs", "fit_lpvds", "P_METHODS"]

#: Accepted ``p_method`` values of :func:`fit_lpvds`.
P_METHODS = ("gmm", "convex", "baseline")


@dataclass(frozen=True, eq=False)
class LpvDs:
    """A position LPV-DS (see the module docstring).

    Attributes
    ----------
    mixture : GaussianMixture
        K Gaussians in R^d (the scheduling functions).
    A : NDArray, shape (K, d, d)
        System matrices [1/s].
    attractor : NDArray, shape (d,)
        Target x* [m].
    P : NDArray, shape (d, d)
        Symmetric positive definite Lyapunov matrix.
    rate : float
        Exponential rate [1/s] the DS claims, >= 0 (default 0): ``A_k^T P + P A_k <=
        -2 rate P``, so ``|x - x*|_P`` decays at least as ``exp(-rate t)``; checked by
        :func:`emp_core.ds.certificate.certify`.

    Inputs are validated (shapes, finiteness, P symmetric positive definite) and copied;
    stored arrays are read-only. The LMIs are NOT checked here (a loaded file may be
    uncertified): see :meth:`lmi_max_eigenvalues` and :func:`emp_core.ds.certificate.certify`.
    """

    mixture: GaussianMixture
    A: NDArray[np.float64]
    attractor: NDArray[np.float64]
    P: NDArray[np.float64]
    rate: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.mixture, GaussianMixture):
            raise InvalidInputError(
                f"Expected a GaussianMixture, got {type(self.mixture).__name__}"
            )
        K, d = self.mixture.n_components, self.mixture.dim
        A = np.array(self.A, dtype=float)
        x_att = np.array(self.attractor, dtype=float)
        P = np.array(self.P, dtype=float)
        if A.shape != (K, d, d):
            raise InvalidInputError(f"Expected A with shape ({K}, {d}, {d}), got {A.shape}")
        if x_att.shape != (d,):
            raise InvalidInputError(f"Expected attractor with shape ({d},), got {x_att.shape}")
        if P.shape != (d, d):
            raise InvalidInputError(f"Expected P with shape ({d}, {d}), got {P.shape}")
        for nm, a in (("A", A), ("attractor", x_att), ("P", P)):
            if not np.all(np.isfinite(a)):
                raise InvalidInputError(f"Expected finite {nm}")
        if not np.allclose(P, P.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(P).max()))):
            raise InvalidInputError("Expected a symmetric P")
        P = 0.5 * (P + P.T)
        if np.linalg.eigvalsh(P)[0] <= 0.0:
            raise InvalidInputError("Expected a positive definite P")
        r = float(self.rate)
        if not (np.isfinite(r) and r >= 0.0):
            raise InvalidInputError(f"Expected a rate >= 0 [1/s], got {self.rate}")
        object.__setattr__(self, "rate", r)
        self._store(A, x_att, P)

    @classmethod
    def _trusted(
        cls,
        mixture: GaussianMixture,
        A: NDArray[np.float64],
        attractor: NDArray[np.float64],
        P: NDArray[np.float64],
        rate: float = 0.0,
    ) -> LpvDs:
        """Internal constructor for a DS whose parts its caller has just computed and
        verified: ``mixture`` a GaussianMixture of dimension d, ``A`` finite float
        (K, d, d), ``attractor`` finite float (d,), ``P`` a finite float (d, d) that the
        caller checked symmetric positive definite (e.g. by the LMI solver's
        eigendecomposition, :func:`emp_core.ds.lmi.fit_lpv_matrices`). The same stored arrays
        as the public constructor (copies; P symmetrised), without its checks.
        """
        self = object.__new__(cls)
        object.__setattr__(self, "mixture", mixture)
        object.__setattr__(self, "rate", float(rate))
        self._store(np.array(A, dtype=float), np.array(attractor, dtype=float), 0.5 * (P + P.T))
        return self

    def _store(
        self, A: NDArray[np.float64], x_att: NDArray[np.float64], P: NDArray[np.float64]
    ) -> None:
        """Set the read-only arrays from checked values the DS owns."""
        # (K, d*d) view for the hot path: f = (gamma @ A_flat).reshape(d, d) @ e
        for nm, a in (
            ("A", A),
            ("attractor", x_att),
            ("P", P),
            ("_A_flat", A.reshape(A.shape[0], -1)),
        ):
            a.setflags(write=False)
            object.__setattr__(self, nm, a)

    # ------------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        return int(self.attractor.shape[0])

    @property
    def n_components(self) -> int:
        return int(self.A.shape[0])

    # ------------------------------------------------------------------ evaluation
    def _check_point(self, x: npt.ArrayLike) -> NDArray[np.float64]:
        arr = np.asarray(x, dtype=float)
        if arr.shape != (self.dim,):
            raise InvalidInputError(
                f"Expected a position with shape ({self.dim},), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError("Expected a finite position")
        return arr

    def _check_points(self, X: npt.ArrayLike) -> NDArray[np.float64]:
        arr = np.asarray(X, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != self.dim:
            raise InvalidInputError(
                f"Expected positions with shape (N, {self.dim}), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError("Expected finite positions")
        return arr

    def velocity(self, x: npt.ArrayLike) -> NDArray[np.float64]:
        """Desired velocity f(x) (d,) [m/s] at position x (d,) [m]."""
        return self._velocity(self._check_point(x))

    def _velocity(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unchecked hot path of :meth:`velocity` (x: float array (d,))."""
        gamma = self.mixture._posterior_unchecked(x[None, :])[0]
        d = self.dim
        return (gamma @ self._A_flat).reshape(d, d) @ (x - self.attractor)  # type: ignore[attr-defined]

    def velocities(self, X: npt.ArrayLike) -> NDArray[np.float64]:
        """Desired velocities (N, d) [m/s] at positions X (N, d) [m]."""
        return self._velocities(self._check_points(X))

    def _velocities(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        gamma = self.mixture._posterior_unchecked(X)
        E = X - self.attractor
        # the blended matrices first (one product), then one matrix-vector product per
        # point: ~5x faster than the three-operand einsum (equal up to rounding)
        d = self.dim
        M = (gamma @ self._A_flat).reshape(-1, d, d)  # type: ignore[attr-defined]
        return np.einsum("nij,nj->ni", M, E)

    def lyapunov(self, x: npt.ArrayLike) -> float:
        """V(x) = (x - x*)^T P (x - x*) [m^2] (P is normalised to trace 1 by the fits)."""
        e = self._check_point(x) - self.attractor
        return float(e @ self.P @ e)

    def lyapunov_derivative(self, x: npt.ArrayLike) -> float:
        """Vdot(x) = 2 (x - x*)^T P f(x) [m^2/s]; negative away from x* for a certified DS."""
        xx = self._check_point(x)
        e = xx - self.attractor
        return float(2.0 * e @ self.P @ self._velocity(xx))

    def lmi_max_eigenvalues(self) -> NDArray[np.float64]:
        """(K,) largest eigenvalue of ``A_k^T P + P A_k`` (all < 0 for a stable DS)."""
        return lmi_max_eigenvalues(self.A, self.P)

    def rollout(
        self, x0: npt.ArrayLike, *, dt: float = 0.01, n_steps: int = 1000, tol: float = 0.0
    ) -> NDArray[np.float64]:
        """Explicit-Euler rollout ``x_{t+1} = x_t + dt f(x_t)`` from x0 (d,).

        Returns the (M, d) states including x0, M <= n_steps + 1; stops early once
        ``|x - x*| <= tol`` (tol > 0).
        """
        x = self._check_point(x0).copy()
        h = float(dt)
        if not (h > 0.0 and np.isfinite(h)):
            raise InvalidInputError(f"Expected dt > 0, got {dt}")
        if int(n_steps) != n_steps or n_steps < 0:
            raise InvalidInputError(f"Expected an integer n_steps >= 0, got {n_steps}")
        out = [x.copy()]
        for _ in range(int(n_steps)):
            if tol > 0.0 and np.linalg.norm(x - self.attractor) <= tol:
                break
            x = x + h * self._velocity(x)
            out.append(x.copy())
        return np.array(out)

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        """Plain-list representation (for YAML/JSON files)."""
        return {
            "mixture": self.mixture.to_dict(),
            "A": self.A.tolist(),
            "attractor": self.attractor.tolist(),
            "P": self.P.tolist(),
            "rate": self.rate,
        }

    @classmethod
    def from_dict(cls, d: dict) -> LpvDs:
        try:
            return cls(
                mixture=GaussianMixture.from_dict(d["mixture"]),
                A=np.asarray(d["A"], dtype=float),
                attractor=np.asarray(d["attractor"], dtype=float),
                P=np.asarray(d["P"], dtype=float),
                rate=float(d.get("rate", 0.0)),
            )
        except KeyError as exc:
            raise InvalidInputError(f"LPV-DS dictionary lacks key {exc}") from exc


def _mean_velocities(
    velocities: NDArray[np.float64], gamma: NDArray[np.float64], labels: NDArray[np.int64] | None
) -> NDArray[np.float64]:
    """(K, d) mean velocity of each component: of its labelled samples, else gamma-weighted."""
    K = gamma.shape[1]
    wsum = gamma.sum(axis=0)
    soft = (gamma.T @ velocities) / np.maximum(wsum, 1e-300)[:, None]
    if labels is None:
        return soft
    counts = np.bincount(labels, minlength=K)
    hard = np.zeros((K, velocities.shape[1]))
    np.add.at(hard, labels, velocities)
    hard = hard / np.maximum(counts, 1)[:, None]
    return np.where(counts[:, None] > 0, hard, soft)


#: Rate [1/s] of the isotropic DS the A_k fit is regularised towards (see fit_lpvds).
DEFAULT_PRIOR_RATE = 1.0
#: Spread [units of x] the rate prior is worth per sample (see fit_lpvds); 0 disables it.
DEFAULT_PRIOR_SCALE = 0.005


def fit_lpvds(
    positions: npt.ArrayLike,
    velocities: npt.ArrayLike,
    mixture: GaussianMixture,
    attractor: npt.ArrayLike | None = None,
    *,
    p_method: str = "gmm",
    labels: npt.ArrayLike | None = None,
    eps: float = DEFAULT_EPS,
    max_norm: float = DEFAULT_MAX_NORM,
    p_eps: float = DEFAULT_P_EPS,
    prior_rate: float = DEFAULT_PRIOR_RATE,
    prior_scale: float = DEFAULT_PRIOR_SCALE,
    rate: float = 0.0,
) -> LpvDs:
    """Learn a certified position LPV-DS from demonstration samples and a mixture.

    Steps: ``x_rel = positions - attractor``; ``gamma = mixture.posterior(positions)``;
    P by ``p_method`` -- ``"gmm"``: :func:`~emp_core.ds.lyapunov.fit_p_gmm` on the means
    ``mu_k - x*`` and the mean velocity of each component (of the samples with that label
    when ``labels`` are given, else gamma-weighted), ``"convex"``:
    :func:`~emp_core.ds.lyapunov.fit_p_convex` on all samples, ``"baseline"``:
    :func:`~emp_core.ds.lyapunov.fit_p_baseline`; then A_k by
    :func:`~emp_core.ds.lmi.fit_lpv_matrices`. The LMIs are verified with eigenvalues.

    Parameters
    ----------
    positions : array-like, shape (N, d)
        Demonstrated positions [m] (one or several trajectories stacked).
    velocities : array-like, shape (N, d)
        Demonstrated velocities [m/s].
    mixture : GaussianMixture
        K Gaussians in R^d (e.g. ``emp_core.ds.gmm.fit_damm(...).mixture``).
    attractor : array-like, shape (d,), optional
        Target x* [m]; default: the last position.
    p_method : {"gmm", "convex", "baseline"}
        P-QLF estimator.
    labels : array-like of int, shape (N,), optional
        Component of each sample (hard assignment), in 0..K-1; used by ``"gmm"``.
    eps : float
        LMI margin [1/s] of ``A_k^T P + P A_k <= -eps I``.
    max_norm : float
        Norm bound [1/s] of :func:`~emp_core.ds.lmi.fit_lpv_matrices`.
    p_eps : float
        Eigenvalue bound of the convex P estimators (trace P = 1).
    prior_rate, prior_scale : float
        Ridge of the A_k fit towards ``xdot = -prior_rate (x - x*)`` [1/s], worth
        ``prior_scale`` (units of x, default 5 mm) of spread per sample
        (:func:`emp_core.ds.lmi.rate_prior_samples`); ``prior_scale=0``: plain least squares.
        Without it the components where the demonstration slows down fit the noise:
        measured on the table2 pouring segments, A_k eigenvalues -0.02 +- 11.5j 1/s (the
        robot circled the goal); with it the largest imaginary part is 0.2-0.6 and the
        se3_demos' reproduction is unchanged (0.3-0.8 cm).
    rate : float
        Certified exponential rate [1/s], >= 0: ``A_k^T P + P A_k <= -eps I - 2 rate P``
        (default 0; :meth:`emp_core.ds.policy.Se3Policy.fit` chooses it from the
        demonstration's duration).

    Returns
    -------
    LpvDs

    Raises
    ------
    InvalidInputError
        Bad shapes or values.
    OptimizationError
        A solver failed.
    CertificateError
        The fitted A_k fail their LMIs (never returned).
    """
    X = np.array(positions, dtype=float, copy=True)
    V = np.array(velocities, dtype=float, copy=True)
    if not isinstance(mixture, GaussianMixture):
        raise InvalidInputError(f"Expected a GaussianMixture, got {type(mixture).__name__}")
    d = mixture.dim
    if X.ndim != 2 or X.shape[1] != d or X.shape[0] < 2:
        raise InvalidInputError(f"Expected positions with shape (N, {d}), N >= 2, got {X.shape}")
    if V.shape != X.shape:
        raise InvalidInputError(f"Expected velocities with shape {X.shape}, got {V.shape}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(V))):
        raise InvalidInputError("Expected finite positions and velocities")
    if p_method not in P_METHODS:
        raise InvalidInputError(f"Expected p_method in {P_METHODS}, got {p_method!r}")
    x_att = X[-1].copy() if attractor is None else np.array(attractor, dtype=float, copy=True)
    if x_att.shape != (d,) or not np.all(np.isfinite(x_att)):
        raise InvalidInputError(f"Expected a finite attractor with shape ({d},), got {x_att.shape}")
    K = mixture.n_components
    lab = None
    if labels is not None:
        lab_raw = np.asarray(labels)
        if lab_raw.shape != (X.shape[0],) or not np.issubdtype(lab_raw.dtype, np.integer):
            raise InvalidInputError(f"Expected integer labels with shape ({X.shape[0]},)")
        if lab_raw.min() < 0 or lab_raw.max() >= K:
            raise InvalidInputError(f"Expected labels in 0..{K - 1}")
        lab = lab_raw.astype(np.int64)

    x_rel = X - x_att
    gamma = mixture.posterior(X)
    if p_method == "gmm":
        mean_v = _mean_velocities(V, gamma, lab)
        P = fit_p_gmm(np.asarray(mixture.means) - x_att, mean_v, eps=p_eps)
    elif p_method == "convex":
        P = fit_p_convex(x_rel, V, eps=p_eps)
    else:
        P = fit_p_baseline(x_rel, V)
    Xp, Vp, Gp = rate_prior_samples(gamma, prior_rate, prior_scale, X.shape[1])
    try:
        A = fit_lpv_matrices(
            np.vstack([x_rel, Xp]), np.vstack([V, Vp]), np.vstack([gamma, Gp]), P,
            eps=eps, max_norm=max_norm, rate=rate,
        )
    except OptimizationError as exc:
        if "fails its LMI" in str(exc):
            raise CertificateError(str(exc)) from exc
        raise
    lmi = lmi_max_eigenvalues(A, P)
    if not np.all(lmi <= -eps * (1.0 - 1e-9)):
        k = int(np.argmax(lmi))
        raise CertificateError(
            f"A_{k} fails its LMI: max eig(A^T P + P A) = {lmi[k]:.6g} > -{eps:.6g}"
        )
    return LpvDs(mixture=mixture, A=A, attractor=x_att, P=P, rate=rate)

"""Gaussian mixtures: the value object shared by clustering, LPV-DS and elastic editing.

A mixture of K Gaussians in R^d:

* ``priors`` (K,), positive, sum to 1,
* ``means`` (K, d),
* ``covariances`` (K, d, d), symmetric positive definite.

For an ordered mixture (see :func:`emp_core.ds.gmm.fit_damm`) component k is the k-th
segment along the demonstration, component K-1 the one nearest the attractor.

The scheduling function of an LPV-DS is the posterior
``gamma_k(x) = pi_k N(x | mu_k, Sigma_k) / sum_j pi_j N(x | mu_j, Sigma_j)``,
computed with log-sum-exp so it is finite far from every Gaussian.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

__all__ = ["GaussianMixture"]

# log-ratio floor of the posterior weights (exp(-300) ~ 5e-131; see _posterior)
_LOG_FLOOR = 300.0


@lru_cache(maxsize=16)
def _block_sums(K: int, d: int) -> NDArray[np.float64]:
    """(K d, K) matrix summing each consecutive block of d columns (read-only)."""
    out = np.repeat(np.eye(K), d, axis=0)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class GaussianMixture:
    """K Gaussians in R^d with priors; see the module docstring for shapes.

    Inputs are copied and validated (shapes, finiteness, priors > 0 summing to 1 within
    1e-6 -- they are renormalised --, covariances symmetrised and checked positive
    definite). Stored arrays are read-only. Precomputed Cholesky factors make
    :meth:`posterior` cheap.
    """

    priors: NDArray[np.float64]
    means: NDArray[np.float64]
    covariances: NDArray[np.float64]

    def __post_init__(self) -> None:
        pri = np.array(self.priors, dtype=float)
        mu = np.array(self.means, dtype=float)
        cov = np.array(self.covariances, dtype=float)
        if mu.ndim != 2:
            raise InvalidInputError(f"Expected means with shape (K, d), got {mu.shape}")
        K, d = mu.shape
        if K < 1:
            raise InvalidInputError("Expected at least one Gaussian")
        if pri.shape != (K,):
            raise InvalidInputError(f"Expected priors with shape ({K},), got {pri.shape}")
        if cov.shape != (K, d, d):
            raise InvalidInputError(
                f"Expected covariances with shape ({K}, {d}, {d}), got {cov.shape}"
            )
        for nm, a in (("priors", pri), ("means", mu), ("covariances", cov)):
            if not np.all(np.isfinite(a)):
                raise InvalidInputError(f"Expected finite mixture {nm}")
        if np.any(pri <= 0.0):
            raise InvalidInputError("Expected strictly positive priors")
        if abs(pri.sum() - 1.0) > 1e-6:
            raise InvalidInputError(f"Expected priors summing to 1, got {pri.sum():.8g}")
        pri = pri / pri.sum()
        cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
        self._store(pri, mu, cov)

    @classmethod
    def _trusted(
        cls, priors: NDArray[np.float64], means: NDArray[np.float64], covariances: NDArray[np.float64]
    ) -> GaussianMixture:
        """Internal constructor for a mixture its caller has just computed from a valid one
        (float arrays of consistent shapes, priors > 0 summing to 1 up to rounding; e.g. the
        Gaussians moved by :mod:`emp_core.adapt.elastic`).

        The same arithmetic and stored arrays as the public constructor (priors renormalised,
        covariances symmetrised, their Cholesky factors), without its shape and prior checks
        and its defensive copies: ``means`` is stored as given (the caller must not keep it).
        Non-finite means or covariances and covariances that are not positive definite still
        raise :class:`~emp_core.exceptions.InvalidInputError`.
        """
        self = object.__new__(cls)
        if not np.isfinite(means).all():
            raise InvalidInputError("Expected finite mixture means")
        if not np.isfinite(covariances).all():
            raise InvalidInputError("Expected finite mixture covariances")
        cov = 0.5 * (covariances + np.swapaxes(covariances, 1, 2))
        self._store(priors / priors.sum(), means, cov)
        return self

    @classmethod
    def _trusted_many(
        cls,
        priors: list[NDArray[np.float64]],
        means: list[NDArray[np.float64]],
        covariances: list[NDArray[np.float64]],
    ) -> list[GaussianMixture]:
        """``[_trusted(p, m, c) for ...]`` of mixtures of the same (K, d), bit for bit, with
        the symmetrisation, Cholesky factors, inverses and log normalisers of all of them
        as one set of (per-matrix, per-row) array operations; each mixture's tables are
        read-only slices of the stacked ones. Raises as :meth:`_trusted` (the first bad
        mixture's error)."""
        R = len(means)
        K, d = means[0].shape
        if any(m.shape != (K, d) for m in means):
            return [cls._trusted(p, m, c) for p, m, c in zip(priors, means, covariances, strict=True)]
        for m, c in zip(means, covariances, strict=True):
            if not (np.isfinite(m).all() and np.isfinite(c).all()):
                # one at a time: the error _trusted raises first
                return [
                    cls._trusted(p, m, c) for p, m, c in zip(priors, means, covariances, strict=True)
                ]
        covs = np.concatenate(covariances)
        cov = 0.5 * (covs + np.swapaxes(covs, 1, 2))
        pri = np.concatenate([p / p.sum() for p in priors])
        mu = np.concatenate(means)
        chol, log_norm, chol_inv, chol_inv_t, c = cls._tables(pri, mu, cov)
        out = []
        for r in range(R):
            rows = slice(r * K, (r + 1) * K)
            self = object.__new__(cls)
            self._set(
                pri[rows], means[r], cov[rows], chol[rows], log_norm[rows], chol_inv[rows],
                chol_inv_t[rows], c[rows].ravel(),
            )  # fmt: skip
            out.append(self)
        return out

    @staticmethod
    def _tables(
        pri: NDArray[np.float64], mu: NDArray[np.float64], cov: NDArray[np.float64]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(chol, log_norm, chol_inv, chol_inv_t, c (K, d)) of checked, normalised values
        (per Gaussian: the rows of several mixtures stacked give their tables stacked)."""
        try:
            chol = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError as exc:
            raise InvalidInputError("Expected positive definite covariances") from exc
        d = mu.shape[1]
        # log pi_k - 0.5 log det Sigma_k - d/2 log 2 pi
        logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
        log_norm = np.log(pri) - 0.5 * logdet - 0.5 * d * np.log(2 * np.pi)
        chol_inv = np.linalg.inv(chol)
        # (K, d, d) transposed copy: the batched whitening is one matmul
        chol_inv_t = np.ascontiguousarray(np.swapaxes(chol_inv, 1, 2))
        # stacked whitening: rows k d .. k d + d - 1 of (W x - c) are L_k^-1 (x - mu_k)
        c = np.einsum("kij,kj->ki", chol_inv, mu)
        return chol, log_norm, chol_inv, chol_inv_t, c

    def _store(
        self, pri: NDArray[np.float64], mu: NDArray[np.float64], cov: NDArray[np.float64]
    ) -> None:
        """Set the (read-only) arrays from checked, normalised values the mixture may own."""
        chol, log_norm, chol_inv, chol_inv_t, c = self._tables(pri, mu, cov)
        self._set(pri, mu, cov, chol, log_norm, chol_inv, chol_inv_t, c.ravel())

    def _set(self, pri, mu, cov, chol, log_norm, chol_inv, chol_inv_t, c) -> None:
        """Store the arrays and the tables of :meth:`_tables` (``c`` raveled), read-only."""
        for nm, a in (("priors", pri), ("means", mu), ("covariances", cov)):
            a.setflags(write=False)
            object.__setattr__(self, nm, a)
        for nm, table in (
            ("_chol", chol),
            ("_log_norm", log_norm),
            ("_chol_inv", chol_inv),
            ("_chol_inv_t", chol_inv_t),
            ("_c", c),
        ):
            table.setflags(write=False)
            object.__setattr__(self, nm, table)

    @property
    def n_components(self) -> int:
        return int(self.means.shape[0])

    @property
    def dim(self) -> int:
        return int(self.means.shape[1])

    def log_joint(self, X: npt.ArrayLike) -> NDArray[np.float64]:
        """(N, K) values of log(pi_k N(x_n | mu_k, Sigma_k)) for points X (N, d)."""
        arr = np.asarray(X, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != self.dim:
            raise InvalidInputError(f"Expected points with shape (N, {self.dim}), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError("Expected finite points")
        return self._log_joint(arr)

    def _log_joint(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        # whitened differences (x - mu_k)^T L_k^-T, shape (K, N, d) (matmul; einsum: 4x slower)
        diff = X[None, :, :] - self.means[:, None, :]
        z = diff @ self._chol_inv_t  # type: ignore[attr-defined]
        z *= z
        d = z.shape[2]
        if d < 8:
            # the squared norms as d - 1 additions of coordinate planes: the same sums, in
            # the same order, as np.sum(z * z, axis=2) (numpy adds fewer than 8 terms in
            # sequence; a reduction over a length-3 axis is ~3x slower than the additions)
            sq = z[:, :, 0].copy()
            for j in range(1, d):
                sq += z[:, :, j]
        else:
            sq = np.sum(z, axis=2)
        out = np.ascontiguousarray(sq.T)  # (N, K), C order
        out *= -0.5
        out += self._log_norm  # type: ignore[attr-defined]
        return out

    def posterior(self, X: npt.ArrayLike) -> NDArray[np.float64]:
        """(N, K) responsibilities gamma_k(x_n) of points X (N, d); rows sum to 1."""
        arr = np.asarray(X, dtype=float)
        if arr.ndim == 1:
            raise InvalidInputError(
                f"Expected points with shape (N, {self.dim}); use posterior_one for (d,)"
            )
        return self._posterior(np.asarray(self.log_joint(arr)))

    def posterior_one(self, x: npt.ArrayLike) -> NDArray[np.float64]:
        """(K,) responsibilities of one point x (d,)."""
        arr = np.asarray(x, dtype=float)
        if arr.shape != (self.dim,):
            raise InvalidInputError(f"Expected point with shape ({self.dim},), got {arr.shape}")
        return self.posterior(arr[None, :])[0]

    @staticmethod
    def _posterior(logj: NDArray[np.float64]) -> NDArray[np.float64]:
        """Responsibilities (N, K) from log joints (N, K), computed in place in ``logj``."""
        m = np.max(logj, axis=1, keepdims=True)
        # floor at exp(-_LOG_FLOOR) ~ 1e-130: below it exp() returns subnormal numbers, whose
        # arithmetic here and in every consumer (products, fits) is ~10x slower
        w = np.subtract(logj, m, out=logj)
        np.maximum(w, -_LOG_FLOOR, out=w)
        np.exp(w, out=w)
        w /= np.sum(w, axis=1, keepdims=True)
        return w

    def _posterior_unchecked(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """Hot-loop version of :meth:`posterior` (no checks)."""
        return self._posterior(self._log_joint(X))

    def _posterior_stacked(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`_posterior_unchecked` of many points X (N, d) with the whitening of all
        K Gaussians as one matrix product ``X W^T - c`` (W (K d, d) the stacked
        ``L_k^-1``, ``c_k = L_k^-1 mu_k``) and the squared norms as a second one: ~5x
        faster for hundreds of points. Equal to it up to rounding (the differences
        ``x - mu_k`` are not formed first: log densities within ~1e-12 absolute on the
        se3_demos), not bit for bit; used for the batch posteriors of the elastic
        re-learning.
        """
        return self._posterior(self._log_joint_stacked(X))

    def _log_joint_stacked(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """The (N, K) log joints of :meth:`_posterior_stacked`."""
        K, d = self.means.shape
        z = X @ self._chol_inv.reshape(K * d, d).T  # type: ignore[attr-defined]
        z -= self._c  # type: ignore[attr-defined]
        z *= z
        logj = z @ _block_sums(K, d)
        logj *= -0.5
        logj += self._log_norm  # type: ignore[attr-defined]
        return logj

    @staticmethod
    def _posteriors_stacked(
        mixtures: tuple[GaussianMixture, ...], Xs: tuple[NDArray[np.float64], ...]
    ) -> list[NDArray[np.float64]]:
        """``[m._posterior_stacked(X) for m, X in zip(mixtures, Xs)]`` of mixtures with the
        same K (the same arrays, bit for bit: the normalisation is row-wise), normalised as
        one (sum N, K) array; the results are row blocks of it."""
        logj = np.concatenate([m._log_joint_stacked(X) for m, X in zip(mixtures, Xs, strict=True)])
        w = GaussianMixture._posterior(logj)
        ends = np.cumsum([X.shape[0] for X in Xs]).tolist()
        return [w[a:b] for a, b in zip([0] + ends[:-1], ends, strict=True)]

    def to_dict(self) -> dict[str, list]:
        """Plain-list representation (for YAML/JSON files)."""
        return {
            "priors": self.priors.tolist(),
            "means": self.means.tolist(),
            "covariances": self.covariances.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> GaussianMixture:
        try:
            return cls(
                priors=np.asarray(d["priors"]),
                means=np.asarray(d["means"]),
                covariances=np.asarray(d["covariances"]),
            )
        except KeyError as exc:
            raise InvalidInputError(f"Mixture dictionary lacks key {exc}") from exc

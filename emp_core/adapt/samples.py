"""The demonstration samples an elastic policy moves with its Gaussians and re-learns from.

:class:`DemoSamples` holds, once per policy, everything an update needs about the samples:
positions and velocities, their chart coordinates at the nominal attractor and their time
derivatives, the Gaussian each sample belongs to (the clustering labels), the posterior
weights that blend the segment maps, and the time-derivative operator of the sample times.
All arrays are read-only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.data.demonstration import Demonstration
from emp_core.ds.policy import Se3Policy
from emp_core.exceptions import EmpError, InvalidInputError
from emp_core.geometry.riemannian import chart_from_quaternions_impl

from . import edit_kernels

__all__ = ["DemoSamples", "TimeDerivative", "recover_labels"]


class TimeDerivative:
    """``np.gradient(F, t, axis=0)`` (edge order 1) for a fixed sample time vector t (N,),
    with its coefficients computed once: the same formulas (and results) as numpy's. With
    the compiled kernels (:func:`emp_core.adapt.edit_kernels.use_kernels`) float64 (N, d)
    samples go through one compiled loop (the same formulas element by element: the same
    values, ~10 numpy calls fewer)."""

    def __init__(self, t: NDArray[np.float64]) -> None:
        dx = np.diff(t)
        if dx.shape[0] < 1:
            raise InvalidInputError("Expected at least two samples")
        self._uniform = bool((dx == dx[0]).all())
        self._n = t.shape[0]
        if self._uniform:
            self._dx = float(dx[0])
            self._flat = (_EMPTY, _EMPTY, _EMPTY, self._dx, self._dx)
        else:
            dx1, dx2 = dx[:-1], dx[1:]
            self._a = (-(dx2) / (dx1 * (dx1 + dx2)))[:, None]
            self._b = ((dx2 - dx1) / (dx1 * dx2))[:, None]
            self._c = (dx1 / (dx2 * (dx1 + dx2)))[:, None]
            self._dx0, self._dxn = dx[0], dx[-1]
            self._flat = (
                _read_only(self._a[:, 0]), _read_only(self._b[:, 0]),
                _read_only(self._c[:, 0]), float(self._dx0), float(self._dxn),
            )  # fmt: skip

    def __call__(self, F: NDArray[np.float64]) -> NDArray[np.float64]:
        """Time derivative (N, d) of the samples ``F`` (N, d) at the times ``t``."""
        if (
            type(F) is np.ndarray and F.dtype == _F8 and F.ndim == 2
            and F.shape[0] == self._n and edit_kernels.use_kernels()
        ):  # fmt: skip
            a, b, c, dx0, dxn = self._flat
            return edit_kernels.time_derivative(F, a, b, c, dx0, dxn, self._uniform)
        out = np.empty_like(F)
        if self._uniform:
            out[1:-1] = (F[2:] - F[:-2]) / (2.0 * self._dx)
            out[0] = (F[1] - F[0]) / self._dx
            out[-1] = (F[-1] - F[-2]) / self._dx
        else:
            out[1:-1] = self._a * F[:-2] + self._b * F[1:-1] + self._c * F[2:]
            out[0] = (F[1] - F[0]) / self._dx0
            out[-1] = (F[-1] - F[-2]) / self._dxn
        return out


_F8 = np.dtype(np.float64)
_EMPTY = np.zeros(0)
_EMPTY.setflags(write=False)


def _read_only(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """A C-contiguous read-only copy of ``a``."""
    out = np.ascontiguousarray(a, dtype=float).copy()
    out.setflags(write=False)
    return out


def recover_labels(
    policy: Se3Policy, X: NDArray[np.float64], V: NDArray[np.float64]
) -> NDArray[np.int64]:
    """(N,) clustering labels of the demo samples ``X``, ``V`` (N, 3) the policy was fitted to.

    ``policy.meta["labels"]`` if present; else the clustering re-run on the samples
    (:func:`emp_core.ds.gmm.fit_damm`, deterministic), whose labels are used when its mixture
    is the policy's; otherwise the most likely Gaussian of each sample.
    """
    mix = policy.position.mixture
    K = mix.n_components
    meta_labels = policy.meta.get("labels") if isinstance(policy.meta, Mapping) else None
    if meta_labels is not None:
        lab = np.asarray(meta_labels)
        if lab.shape == (X.shape[0],) and np.issubdtype(lab.dtype, np.integer):
            return lab.astype(np.int64)
    from emp_core.ds.gmm import fit_damm

    for n_comp in (None, K):
        try:
            res = fit_damm(X, V, n_components=n_comp, seed=int(policy.meta.get("seed", 0)))
        except (EmpError, ValueError):
            continue
        m = res.mixture
        if (
            m.n_components == K
            and np.allclose(m.means, mix.means, rtol=0, atol=1e-9)
            and np.allclose(m.covariances, mix.covariances, rtol=0, atol=1e-12)
        ):
            return np.asarray(res.labels, dtype=np.int64)
    return np.argmax(mix.posterior(X), axis=1).astype(np.int64)


@dataclass(frozen=True, eq=False)
class DemoSamples:
    """The (possibly subsampled) demonstration samples of an elastic policy, read-only.

    Attributes
    ----------
    X, V : (N, 3)
        Positions [m] and velocities [m/s] (base frame).
    Z, Zdot : (N, 3)
        Chart coordinates of the orientations at the nominal attractor
        (:mod:`emp_core.geometry.riemannian`) and their time derivative [1/s].
    labels : (N,) int
        Gaussian of each sample.
    t : (N,)
        Sample times [s].
    time_derivative : TimeDerivative
        ``np.gradient(., t, axis=0)`` for these times.
    label_average : (K, N)
        Row k averages the samples with label k (their mean as one product).
    Wx, Wz : (N, K)
        Posterior weights of the samples under the nominal position / orientation mixture.
    mean_v : (K, 3)
        Mean velocity [m/s] of each Gaussian's samples.
    z_start : (3,)
        Chart coordinates of the demonstration's first orientation.
    """

    X: NDArray[np.float64]
    V: NDArray[np.float64]
    Z: NDArray[np.float64]
    Zdot: NDArray[np.float64]
    labels: NDArray[np.int64]
    t: NDArray[np.float64]
    time_derivative: TimeDerivative
    label_average: NDArray[np.float64]
    Wx: NDArray[np.float64]
    Wz: NDArray[np.float64]
    mean_v: NDArray[np.float64]
    z_start: NDArray[np.float64]

    @classmethod
    def from_demo(
        cls,
        policy: Se3Policy,
        demo: Demonstration,
        labels: npt.ArrayLike | None = None,
        max_samples: int | None = None,
    ) -> DemoSamples:
        """The samples of ``demo`` for ``policy`` (see ``labels`` and ``max_samples`` of
        :class:`~emp_core.adapt.elastic.ElasticMotionPolicy`); raises InvalidInputError."""
        K = policy.n_components
        q_att = np.array(policy.orientation.attractor, dtype=float)
        X = np.asarray(demo.positions, dtype=float)
        V = demo.velocities()
        N = X.shape[0]
        if labels is None:
            lab = recover_labels(policy, X, V)
        else:
            lab = np.array(labels)  # a copy: it is made read-only below
            if (
                lab.shape != (N,)
                or not np.issubdtype(lab.dtype, np.integer)
                or lab.min() < 0
                or lab.max() >= K
            ):
                raise InvalidInputError(f"Expected integer labels (N={N},) in 0..{K - 1}")
        counts = np.bincount(lab, minlength=K)
        if np.any(counts == 0):
            raise InvalidInputError(
                f"Gaussians {np.flatnonzero(counts == 0).tolist()} own no demo samples"
            )
        Z = chart_from_quaternions_impl(q_att, np.asarray(demo.quaternions, dtype=float))
        Zdot = np.gradient(Z, np.asarray(demo.t, dtype=float), axis=0)
        z_start = Z[0].copy()
        idx = None
        if max_samples is not None:
            m = int(max_samples)
            if m < 2 * K:
                raise InvalidInputError(f"Expected max_samples >= 2 K = {2 * K}, got {max_samples}")
            if m < N:
                idx = np.unique(np.round(np.linspace(0, N - 1, m)).astype(int))
                # every Gaussian keeps at least its first sample
                firsts = np.array([np.flatnonzero(lab == k)[0] for k in range(K)])
                idx = np.union1d(idx, firsts)
                X, V, Z, Zdot, lab = X[idx], V[idx], Z[idx], Zdot[idx], lab[idx]
        t = (
            np.asarray(demo.t, dtype=float)[idx]
            if idx is not None
            else np.asarray(demo.t, dtype=float)
        )
        time_derivative = TimeDerivative(t)  # np.gradient(., t, axis=0)
        avg = np.zeros((K, lab.shape[0]))
        avg[lab, np.arange(lab.shape[0])] = 1.0
        avg /= avg.sum(axis=1, keepdims=True)
        avg.setflags(write=False)
        Wx = policy.position.mixture.posterior(X)
        Wz = policy.orientation.mixture.posterior(Z)
        mean_v = np.stack([V[lab == k].mean(axis=0) for k in range(K)])
        for a in (X, V, Z, Zdot, lab, t, Wx, Wz, mean_v, z_start):
            a.setflags(write=False)
        return cls(
            X=X, V=V, Z=Z, Zdot=Zdot, labels=lab, t=t, time_derivative=time_derivative,
            label_average=avg, Wx=Wx, Wz=Wz, mean_v=mean_v, z_start=z_start,
        )  # fmt: skip

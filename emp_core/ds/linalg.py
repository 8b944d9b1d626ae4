"""Small dense matrix kernels of the LMI and P-QLF solvers, in closed form on stacks.

The interior-point methods of :mod:`emp_core.ds.lmi_ipm` and :mod:`emp_core.ds.lyapunov_ipm`
work on many 2 x 2 or 3 x 3 symmetric blocks per iteration. numpy's LAPACK wrappers cost
several times the arithmetic of one such block, so the hot operations are written out for
whole stacks (one set of array operations for all blocks):

* :func:`spd_inverses` -- inverses of symmetric positive definite matrices (B, d, d),
* :func:`min_generalized_eigenvalues` -- the smallest eigenvalue of ``M_b^{-1} dM_b`` per
  block (the step-length test ``M + alpha dM > 0`` of an interior point), and
  :func:`min_generalized_eigenvalue`, its minimum over the stack,
* :func:`lmi_max_eigenvalues` -- the largest eigenvalue of ``A_k^T P + P A_k (+ 2 rate P)``
  per system matrix (the stability LMI of an LPV-DS), the one implementation the fits, the
  DS value objects and the certificate share.

Shapes: d in {2, 3} for the closed forms; (B, d, d) stacks, (B,) results.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

__all__ = [
    "lmi_max_eigenvalues",
    "min_generalized_eigenvalue",
    "min_generalized_eigenvalues",
    "spd_inverses",
]

# gathered index tables of a 3x3 matrix f (row-major, 9 entries), one gather per call.
# Inverse: cof = f[i1] f[i2] - f[i3] f[i4] (the rows of _INV_IDX).
_INV_IDX = np.array(
    [
        [4, 5, 3, 2, 0, 1, 1, 2, 0],
        [8, 6, 7, 7, 8, 6, 5, 3, 4],
        [5, 3, 4, 1, 2, 0, 2, 0, 1],
        [7, 8, 6, 8, 6, 7, 4, 5, 3],
    ]
).ravel()
_TWO_PI_3 = 2.0 * math.pi / 3.0


def spd_inverses(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverses (B, d, d) of a stack (B, d, d), d in {2, 3}, of symmetric positive definite
    matrices (closed form: cofactors over the determinant; unchecked)."""
    B, d = M.shape[0], M.shape[1]
    if d == 2:
        f = M.reshape(B, 4)
        det = f[:, 0] * f[:, 3] - f[:, 1] * f[:, 1]
        sign = np.array([1.0, -1.0, -1.0, 1.0])
        return (f[:, [3, 1, 2, 0]] * sign / det[:, None]).reshape(B, 2, 2)
    f = M.reshape(B, 9)
    g = f[:, _INV_IDX].reshape(B, 2, 2, 9)
    pr = g[:, :, 0] * g[:, :, 1]
    cof = pr[:, 0] - pr[:, 1]
    det = (f[:, :3] * cof[:, :3]).sum(axis=1)
    cof /= det[:, None]
    return cof.reshape(B, 3, 3)  # symmetric: adj = cof^T = cof


def min_generalized_eigenvalue(Minv: NDArray[np.float64], dM: NDArray[np.float64]) -> float:
    """Smallest eigenvalue over the stack of ``M_b^{-1} dM_b`` (``Minv`` (B, d, d) the
    inverses of SPD matrices M_b, ``dM`` (B, d, d) symmetric)."""
    return float(np.min(min_generalized_eigenvalues(Minv, dM)))


def min_generalized_eigenvalues(
    Minv: NDArray[np.float64], dM: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(B,) smallest eigenvalue of each ``M_b^{-1} dM_b`` (``Minv`` (B, d, d) the inverses
    of SPD matrices M_b, ``dM`` (B, d, d) symmetric, d in {2, 3}), closed form."""
    A = Minv @ dM
    B, d = A.shape[0], A.shape[1]
    if d == 2:
        f = A.reshape(B, 4)
        tr = f[:, 0] + f[:, 3]
        det = f[:, 0] * f[:, 3] - f[:, 1] * f[:, 2]
        disc = np.sqrt(np.maximum(0.25 * tr * tr - det, 0.0))
        return 0.5 * tr - disc
    # d = 3: smallest real root of the characteristic polynomial l^3 - tr l^2 + c1 l - det
    # (A is similar to a symmetric matrix, so its roots are real), trigonometric form. The
    # coefficients are signed sums of products of three entries (a row of ones stands in
    # for the missing factors): one gather, two products and one matrix product for all.
    F = np.empty((10, B))
    F[:9] = A.reshape(B, 9).T
    F[9] = 1.0
    g = F[_CHARPOLY_IDX]  # (3, n_terms, B)
    tr, c1, det = _CHARPOLY_SIGNS @ (g[0] * g[1] * g[2])
    q = tr * (1.0 / 3.0)
    qq = q * q
    p3 = np.maximum(qq - c1 * (1.0 / 3.0), 0.0)  # -p/3 of the depressed cubic t^3 + p t + r
    s = np.sqrt(p3)
    # -r / (2 s p3) with r = q (c1 - 2 q^2) - det; a (numerically) triple root has s ~ 0
    # and any argument gives q
    arg = (det - q * (c1 - 2.0 * qq)) / np.maximum(2.0 * s * p3, 1e-300)
    arg = np.minimum(np.maximum(arg, -1.0), 1.0)
    return q + 2.0 * s * np.cos(np.arccos(arg) * (1.0 / 3.0) + _TWO_PI_3)


def _charpoly_tables() -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Index (3, T) and sign (3, T) tables of the trace, the sum of the principal 2x2
    minors and the determinant of a 3x3 matrix as sums of T products of three entries
    (row-major indices 0..8; 9 = a factor one)."""
    one = 9
    terms = (
        # trace
        (0, 0, one, one, 1.0), (0, 4, one, one, 1.0), (0, 8, one, one, 1.0),
        # principal 2x2 minors
        (1, 0, 4, one, 1.0), (1, 0, 8, one, 1.0), (1, 4, 8, one, 1.0),
        (1, 1, 3, one, -1.0), (1, 2, 6, one, -1.0), (1, 5, 7, one, -1.0),
        # determinant
        (2, 0, 4, 8, 1.0), (2, 1, 5, 6, 1.0), (2, 2, 3, 7, 1.0),
        (2, 0, 5, 7, -1.0), (2, 1, 3, 8, -1.0), (2, 2, 4, 6, -1.0),
    )  # fmt: skip
    idx = np.array([t[1:4] for t in terms], dtype=np.intp).T.copy()
    signs = np.zeros((3, len(terms)))
    for i, t in enumerate(terms):
        signs[t[0], i] = t[4]
    idx.setflags(write=False)
    signs.setflags(write=False)
    return idx, signs


_CHARPOLY_IDX, _CHARPOLY_SIGNS = _charpoly_tables()


def lmi_max_eigenvalues(
    A: npt.ArrayLike, P: npt.ArrayLike | None = None, rate: float = 0.0
) -> NDArray[np.float64]:
    """(K,) largest eigenvalue of ``A_k^T P + P A_k + 2 rate P`` for each A_k.

    Parameters
    ----------
    A : array-like, shape (K, d, d)
        System matrices [1/s].
    P : array-like, shape (d, d), optional
        Symmetric Lyapunov matrix; None: the identity (``A_k + A_k^T``).
    rate : float
        Exponential rate [1/s] whose shifted LMI is evaluated (default 0: the plain LMI;
        ``A_k^T P + P A_k <= -2 rate P`` holds where the result is <= 0).

    Returns
    -------
    NDArray, shape (K,)
        ``A_k^T P + P A_k`` is formed as ``P A_k + (P A_k)^T`` (exactly symmetric).
    """
    Am = np.asarray(A, dtype=float)
    if P is None:
        if Am.ndim != 3 or Am.shape[1] != Am.shape[2]:
            raise InvalidInputError(f"Expected A (K, d, d), got {Am.shape}")
        S = Am + np.swapaxes(Am, 1, 2)
        if rate != 0.0:
            S = S + 2.0 * rate * np.eye(Am.shape[1])
    else:
        Pm = np.asarray(P, dtype=float)
        if Am.ndim != 3 or Am.shape[1:] != Pm.shape or Pm.shape[0] != Pm.shape[1]:
            raise InvalidInputError(
                f"Expected A (K, d, d) and P (d, d), got {Am.shape} and {Pm.shape}"
            )
        PA = Pm[None] @ Am
        S = PA + np.swapaxes(PA, 1, 2)
        if rate != 0.0:
            S = S + 2.0 * rate * Pm
    return np.asarray(np.linalg.eigvalsh(S)[:, -1], dtype=np.float64)

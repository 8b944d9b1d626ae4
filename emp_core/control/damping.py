"""State-dependent damping of the passive DS controller (Kronander & Billard, IEEE RA-L 2016).

``D(x) = Q diag(l1, l2, l3) Q^T`` with the first column of the orthonormal basis Q along the
desired velocity f(x) (3,) [m/s] (base frame): damping ``l1`` against errors along the motion,
``l2``, ``l3`` across it. The basis is undefined when |f| -> 0; below a speed threshold the
damping blends towards the previous basis (or isotropic damping ``l1 I`` when there is none), so
D is continuous and never NaN. The second column of the previous basis seeds the new one, so the
basis turns continuously with f.

:func:`damping_basis` and :func:`ds_damping_matrix` check their input; :func:`ds_damping_lists`
is the unchecked float-tuple form the controller calls at its control rate (for 3-vectors plain
float arithmetic is several times faster than numpy calls).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import positive
from emp_core.control._arrays import check_matrix, check_vector
from emp_core.exceptions import InvalidInputError

__all__ = ["damping_basis", "ds_damping_matrix", "ds_damping_lists", "basis_from_columns"]


def _orthonormal_basis(e1: tuple[float, float, float], hint: tuple[float, float, float] | None):
    """Columns (e1, e2, e3) as float tuples, right-handed; e2 = hint orthogonalised against e1.

    Plain float arithmetic: for 3-vectors it is several times faster than numpy calls.
    """
    x1, y1, z1 = e1
    n2 = 0.0
    if hint is not None:
        d = hint[0] * x1 + hint[1] * y1 + hint[2] * z1
        x2, y2, z2 = hint[0] - d * x1, hint[1] - d * y1, hint[2] - d * z1
        n2 = math.sqrt(x2 * x2 + y2 * y2 + z2 * z2)
    if n2 < 1e-3:
        # Least-aligned base axis: always at least 1/sqrt(3) away from parallel to e1.
        ax, ay, az = abs(x1), abs(y1), abs(z1)
        if ax <= ay and ax <= az:
            x2, y2, z2 = 1.0 - x1 * x1, -x1 * y1, -x1 * z1
        elif ay <= az:
            x2, y2, z2 = -y1 * x1, 1.0 - y1 * y1, -y1 * z1
        else:
            x2, y2, z2 = -z1 * x1, -z1 * y1, 1.0 - z1 * z1
        n2 = math.sqrt(x2 * x2 + y2 * y2 + z2 * z2)
    x2, y2, z2 = x2 / n2, y2 / n2, z2 / n2
    e3 = (y1 * z2 - z1 * y2, z1 * x2 - x1 * z2, x1 * y2 - y1 * x2)
    return (x1, y1, z1), (x2, y2, z2), e3


def basis_from_columns(cols) -> NDArray[np.float64]:
    """The basis (3, 3) whose columns are ``cols`` (three 3-tuples)."""
    return np.array(cols).T


def _damping_from_basis(cols, lam: tuple[float, float, float]) -> list[list[float]]:
    """Q diag(lam) Q^T as nested lists, Q given by its three column tuples."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = cols
    l1, l2, l3 = lam
    d00 = l1 * a0 * a0 + l2 * b0 * b0 + l3 * c0 * c0
    d11 = l1 * a1 * a1 + l2 * b1 * b1 + l3 * c1 * c1
    d22 = l1 * a2 * a2 + l2 * b2 * b2 + l3 * c2 * c2
    d01 = l1 * a0 * a1 + l2 * b0 * b1 + l3 * c0 * c1
    d02 = l1 * a0 * a2 + l2 * b0 * b2 + l3 * c0 * c2
    d12 = l1 * a1 * a2 + l2 * b1 * b2 + l3 * c1 * c2
    return [[d00, d01, d02], [d01, d11, d12], [d02, d12, d22]]


def damping_basis(
    desired_velocity: npt.ArrayLike,
    previous_basis: npt.ArrayLike | None = None,
    *,
    speed_threshold: float = 0.01,
) -> tuple[NDArray[np.float64], float]:
    """Orthonormal basis Q (3, 3) whose first column is along the desired velocity.

    Parameters
    ----------
    desired_velocity : array-like, shape (3,)
        f(x) [m/s], base frame.
    previous_basis : array-like, shape (3, 3), optional
        Basis of the previous tick; its second column seeds the new second column so the basis
        turns continuously with f.
    speed_threshold : float
        [m/s] below which the direction of f is considered unreliable.

    Returns
    -------
    basis : ndarray, shape (3, 3)
        Columns (e1, e2, e3), e1 = f / |f| (any unit vector when f = 0).
    weight : float
        min(|f| / speed_threshold, 1): how much the new direction is trusted.
    """
    f = check_vector(desired_velocity, 3, "desired_velocity")
    prev = None if previous_basis is None else check_matrix(previous_basis, (3, 3), "previous_basis")
    thr = positive(speed_threshold, "speed_threshold")
    return _damping_basis_impl(f, prev, thr)


def _damping_basis_impl(
    f: NDArray[np.float64], prev: NDArray[np.float64] | None, thr: float
) -> tuple[NDArray[np.float64], float]:
    cols, w = _basis_cols(
        f.tolist(), None if prev is None else tuple(map(tuple, prev.T.tolist())), thr
    )
    return basis_from_columns(cols), w


def _basis_cols(f, prev_cols, thr: float):
    """(basis columns, trust weight) for desired velocity f (3 floats); see damping_basis."""
    fx, fy, fz = f
    speed = math.sqrt(fx * fx + fy * fy + fz * fz)
    if speed < 1e-12:
        return (prev_cols if prev_cols is not None else _IDENTITY_COLS), 0.0
    hint = prev_cols[1] if prev_cols is not None else None
    return _orthonormal_basis((fx / speed, fy / speed, fz / speed), hint), min(speed / thr, 1.0)


_IDENTITY_COLS = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def ds_damping_matrix(
    desired_velocity: npt.ArrayLike,
    eigenvalues: npt.ArrayLike,
    previous_basis: npt.ArrayLike | None = None,
    *,
    speed_threshold: float = 0.01,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """State-dependent damping D (3, 3) of the passive DS controller, and the basis to keep.

    ``D = w Q diag(l) Q^T + (1 - w) D_fallback`` with ``w = min(|f| / speed_threshold, 1)``,
    ``D_fallback`` built from ``previous_basis`` (or ``l1 I`` without one). D is symmetric positive
    definite and continuous in f, including at f = 0.

    Parameters
    ----------
    desired_velocity : array-like, shape (3,)
        f(x) [m/s], base frame.
    eigenvalues : array-like, shape (3,)
        (l1, l2, l3) [N s/m], > 0: damping along f, then across it.
    previous_basis : array-like, shape (3, 3), optional
        The basis returned by the previous call.
    speed_threshold : float
        [m/s], > 0.

    Returns
    -------
    damping : ndarray, shape (3, 3)
    basis : ndarray, shape (3, 3)
        The basis to pass as ``previous_basis`` next tick: the new one when |f| >= threshold,
        else the previous one unchanged (a trickle of tiny f does not rotate it).
    """
    f = check_vector(desired_velocity, 3, "desired_velocity")
    lam = check_vector(eigenvalues, 3, "eigenvalues")
    if np.any(lam <= 0.0):
        raise InvalidInputError(f"Expected positive damping eigenvalues, got {lam}")
    prev = None if previous_basis is None else check_matrix(previous_basis, (3, 3), "previous_basis")
    if prev is not None and np.max(np.abs(prev.T @ prev - np.eye(3))) > 1e-6:
        raise InvalidInputError("Expected an orthonormal previous_basis")
    thr = positive(speed_threshold, "speed_threshold")
    return _ds_damping_impl(f, lam, prev, thr)


def _ds_damping_impl(
    f: NDArray[np.float64], lam: NDArray[np.float64], prev: NDArray[np.float64] | None, thr: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    prev_cols = None if prev is None else tuple(map(tuple, prev.T.tolist()))
    D, cols = ds_damping_lists(f.tolist(), tuple(lam.tolist()), prev_cols, thr)
    return np.array(D), basis_from_columns(cols)


def ds_damping_lists(f, lam, prev_cols, thr: float):
    """:func:`ds_damping_matrix` without checks, on floats: (D as nested lists, basis columns
    to keep as float tuples); ``f`` 3 floats [m/s], ``lam`` 3 floats > 0, ``prev_cols`` the
    previous basis' columns or None. The control-rate path of the impedance controller."""
    cols, w = _basis_cols(f, prev_cols, thr)
    if w >= 1.0:
        return _damping_from_basis(cols, lam), cols
    keep = prev_cols if prev_cols is not None else _IDENTITY_COLS
    if prev_cols is not None:
        fallback = _damping_from_basis(prev_cols, lam)
    else:
        l1 = lam[0]
        fallback = [[l1, 0.0, 0.0], [0.0, l1, 0.0], [0.0, 0.0, l1]]
    if w <= 0.0:
        return fallback, keep
    new = _damping_from_basis(cols, lam)
    v = 1.0 - w
    return [[w * new[i][j] + v * fallback[i][j] for j in range(3)] for i in range(3)], keep

"""Riemannian geometry of unit quaternions as points of the sphere S^3 in R^4.

Conventions
-----------
* Quaternions are ``(x, y, z, w)``, scalar last, seen as unit vectors of R^4.
* A tangent vector at ``p`` is a 4-vector ``v`` with ``p . v = 0``; its norm is the
  geodesic (great-circle) distance on S^3, i.e. **half** the rotation angle [rad].
* ``log_map(p, q)`` / ``exp_map(p, v)`` are the sphere's logarithm and exponential maps.
  They work on S^3, not on SO(3): ``q`` and ``-q`` have different logarithms. The
  double cover is handled by the chart functions, which first flip each quaternion to the
  hemisphere of the base point (``q . p >= 0``), never by duplicating data.
* :func:`tangent_basis` returns the orthonormal frame ``B(p) = [e_x * p, e_y * p, e_z * p]``
  (quaternion products with the pure unit quaternions, left multiplication). It is smooth in
  ``p`` and defined everywhere (S^3 is parallelisable). With it the chart coordinates
  ``z = B(q*)^T log_{q*}(q)`` equal **half the rotation vector of q * q*^-1, expressed in the
  world (base) frame**: ``|z|`` is half the rotation angle between q and q*.

Singular inputs (documented behaviour, always finite)
-----------------------------------------------------
* ``q = p``: the logarithm is exactly zero; no 0/0 (Taylor branch).
* ``q = -p`` (antipode, within ~1e-9): the geodesic is not unique. :func:`log_map` returns
  ``pi * B(p)[:, 0]`` (length pi along the first tangent basis vector), and
  :func:`parallel_transport` transports along that same geodesic.
* Chart coordinates always satisfy ``|z| <= pi/2``; quaternions at exactly 180 deg of
  rotation from the chart's base lie on the hemisphere boundary, where the chart is
  discontinuous (``z`` and ``-z`` describe the same rotation).

Checked public functions validate their input and hand off to unchecked ``_impl``
versions meant for the control loop (they assume unit, finite float arrays of the right
shape).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

from .rotations import check_quaternion, check_quaternions

__all__ = [
    "log_map",
    "exp_map",
    "parallel_transport",
    "tangent_basis",
    "chart_from_quaternions",
    "quaternions_from_chart",
    "log_map_impl",
    "exp_map_impl",
    "parallel_transport_impl",
    "tangent_basis_impl",
    "chart_from_quaternions_impl",
    "quaternions_from_chart_impl",
]

# |q - (q.p) p| below which q is treated as +-p (Taylor branch / antipodal fallback).
_SMALL_SIN = 1e-9
# Tolerated component of a "tangent" vector along the base point (relative to 1 + |v|).
_TANGENT_TOL = 1e-6


# ----------------------------------------------------------------------------- checks


def _check_points(Q: npt.ArrayLike, name: str) -> NDArray[np.float64]:
    """One (4,) or a batch (N, 4) of quaternions, normalised copy (shape preserved)."""
    arr = np.asarray(Q, dtype=float)
    if arr.ndim == 1:
        return check_quaternion(arr, name=name)
    return check_quaternions(arr, name=name)


def _check_vectors(V: npt.ArrayLike, p: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    """Tangent vectors (4,) or (N, 4) at p; raise if not tangent, return a projected copy."""
    arr = np.array(V, dtype=float)
    if not (arr.shape == (4,) or (arr.ndim == 2 and arr.shape[1] == 4)):
        raise InvalidInputError(
            f"Expected {name} with shape (4,) or (N, 4), got array with shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"Expected finite {name}")
    along = arr @ p
    norms = np.linalg.norm(arr, axis=-1)
    bad = np.abs(along) > _TANGENT_TOL * (1.0 + norms)
    if np.any(bad):
        raise InvalidInputError(
            f"Expected {name} tangent at the base point (orthogonal to it); "
            f"largest component along it: {np.max(np.abs(along)):.3g}"
        )
    # remove the rounding-level normal component
    return arr - np.multiply.outer(along, p)


# ----------------------------------------------------------------------------- basis


def tangent_basis_impl(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unchecked :func:`tangent_basis`."""
    x, y, z, w = p
    # columns: e_x * p, e_y * p, e_z * p  (Hamilton products, xyzw)
    return np.array(
        [
            [w, z, -y],
            [-z, w, x],
            [y, -x, w],
            [-x, -y, -z],
        ]
    )


def tangent_basis(p: npt.ArrayLike) -> NDArray[np.float64]:
    """Orthonormal basis (4, 3) of the tangent space of S^3 at the unit quaternion p.

    Column i is the quaternion product ``e_i * p`` with ``e_i`` the pure unit quaternion
    along axis i (x, y, z). The columns are orthonormal and orthogonal to p, the basis is
    smooth (linear) in p and ``tangent_basis(-p) = -tangent_basis(p)``. A tangent vector
    ``B @ (a/2)`` at p points towards ``exp(a) * p``: a rotation by the world-frame rotation
    vector ``a`` applied after p.

    Parameters
    ----------
    p : array-like, shape (4,)
        Base quaternion (x, y, z, w); normalised if not unit.

    Returns
    -------
    B : ndarray, shape (4, 3)
    """
    return tangent_basis_impl(check_quaternion(p, name="base quaternion p"))


# ----------------------------------------------------------------------------- log / exp


def log_map_impl(p: NDArray[np.float64], Q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unchecked :func:`log_map` (p (4,), Q (4,) or (N, 4))."""
    d = Q @ p
    V = Q - np.multiply.outer(d, p)
    s = np.linalg.norm(V, axis=-1)
    theta = np.arctan2(s, d)
    small = s < _SMALL_SIN
    # theta / sin(theta) -> 1 + s^2 / 6 as s -> 0 on the near side (no 0/0)
    k = np.where(small, 1.0 + s * s / 6.0, theta / np.where(small, 1.0, s))
    out = V * k[..., None] if V.ndim == 2 else V * k
    antipodal = small & (d < 0.0)
    if np.any(antipodal):
        fallback = np.pi * tangent_basis_impl(p)[:, 0]
        if out.ndim == 1:
            out = fallback.copy()
        else:
            out[antipodal] = fallback
    return out


def log_map(p: npt.ArrayLike, Q: npt.ArrayLike) -> NDArray[np.float64]:
    """Logarithm map of S^3 at p: tangent vectors at p pointing to Q along the geodesic.

    Parameters
    ----------
    p : array-like, shape (4,)
        Base quaternion (x, y, z, w); normalised.
    Q : array-like, shape (4,) or (N, 4)
        Quaternion(s) (x, y, z, w); normalised. Signs matter (S^3, not SO(3)).

    Returns
    -------
    V : ndarray, same shape as Q
        Tangent vectors at p (``V @ p = 0``), ``|V|`` = geodesic distance in [0, pi] [rad]
        (= half the rotation angle when ``Q . p >= 0``). Zero at ``Q = p``; at the antipode
        ``Q = -p`` the documented fallback ``pi * tangent_basis(p)[:, 0]``.

    Raises
    ------
    InvalidInputError
        Wrong shapes, non-finite or zero quaternions.
    """
    pp = check_quaternion(p, name="base quaternion p")
    QQ = _check_points(Q, "quaternion(s) Q")
    return log_map_impl(pp, QQ)


def exp_map_impl(p: NDArray[np.float64], V: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unchecked :func:`exp_map` (p (4,), V (4,) or (N, 4))."""
    theta = np.linalg.norm(V, axis=-1)
    c = np.cos(theta)
    k = np.sinc(theta / np.pi)  # sin(theta) / theta, 1 at theta = 0
    if V.ndim == 2:
        out = c[:, None] * p[None, :] + k[:, None] * V
        return out / np.linalg.norm(out, axis=1, keepdims=True)
    out = c * p + k * V
    return out / np.linalg.norm(out)


def exp_map(p: npt.ArrayLike, V: npt.ArrayLike) -> NDArray[np.float64]:
    """Exponential map of S^3 at p: follow the geodesic from p with initial velocity V.

    Parameters
    ----------
    p : array-like, shape (4,)
        Base quaternion (x, y, z, w); normalised.
    V : array-like, shape (4,) or (N, 4)
        Tangent vector(s) at p (orthogonal to p within 1e-6 (1 + |V|); the remaining
        rounding-level normal component is removed). ``|V|`` [rad] is the geodesic length;
        lengths above pi wrap around the sphere.

    Returns
    -------
    Q : ndarray, same shape as V
        Unit quaternion(s) ``cos|V| p + sin|V| V/|V|``; exactly p for V = 0.

    Raises
    ------
    InvalidInputError
        Wrong shapes, non-finite values, zero p, or V not tangent at p.
    """
    pp = check_quaternion(p, name="base quaternion p")
    VV = _check_vectors(V, pp, "tangent vector(s) V")
    return exp_map_impl(pp, VV)


# ----------------------------------------------------------------------------- transport


def parallel_transport_impl(
    p: NDArray[np.float64], q: NDArray[np.float64], V: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Unchecked :func:`parallel_transport` (p, q (4,), V (4,) or (N, 4))."""
    u = log_map_impl(p, q)
    theta = float(np.linalg.norm(u))
    # V + (u.V) [ (cos t - 1)/t^2 u - (sin t / t) p ]  : rotation in the plane (p, u)
    if theta < 1e-4:
        a = -0.5 + theta * theta / 24.0
    else:
        a = (np.cos(theta) - 1.0) / (theta * theta)
    b = np.sinc(theta / np.pi)
    uv = V @ u
    return V + np.multiply.outer(uv, a * u - b * p)


def parallel_transport(p: npt.ArrayLike, q: npt.ArrayLike, V: npt.ArrayLike) -> NDArray[np.float64]:
    """Parallel transport of tangent vectors from T_p to T_q along the geodesic p -> q.

    The map is a linear isometry T_p S^3 -> T_q S^3 (norms and inner products are
    preserved); the component of V along the geodesic direction is carried to the
    geodesic's direction at q, the orthogonal components are unchanged. At the antipode
    ``q = -p`` the geodesic of :func:`log_map`'s fallback is used.

    Parameters
    ----------
    p, q : array-like, shape (4,)
        Start and end quaternions (x, y, z, w); normalised.
    V : array-like, shape (4,) or (N, 4)
        Tangent vector(s) at p (orthogonal to p within 1e-6 (1 + |V|)).

    Returns
    -------
    W : ndarray, same shape as V
        Tangent vector(s) at q.

    Raises
    ------
    InvalidInputError
        Wrong shapes, non-finite values, zero quaternions, or V not tangent at p.
    """
    pp = check_quaternion(p, name="start quaternion p")
    qq = check_quaternion(q, name="end quaternion q")
    VV = _check_vectors(V, pp, "tangent vector(s) V")
    return parallel_transport_impl(pp, qq, VV)


# ----------------------------------------------------------------------------- chart


def chart_from_quaternions_impl(
    q_att: NDArray[np.float64], Q: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Unchecked :func:`chart_from_quaternions` (q_att (4,), Q (4,) or (N, 4))."""
    sign = np.where(Q @ q_att < 0.0, -1.0, 1.0)
    Qh = Q * (sign[..., None] if Q.ndim == 2 else sign)
    return log_map_impl(q_att, Qh) @ tangent_basis_impl(q_att)


def chart_from_quaternions(q_att: npt.ArrayLike, Q: npt.ArrayLike) -> NDArray[np.float64]:
    """Chart coordinates (N, 3) of orientations Q in the tangent space at q_att.

    ``z = B^T log_{q_att}(Q')`` with ``B = tangent_basis(q_att)`` and ``Q'`` each row of Q
    flipped to the hemisphere of q_att (``Q' . q_att >= 0``), so q and -q (the same
    rotation) get the same coordinates. ``z`` is half the rotation vector of
    ``Q * q_att^-1`` expressed in the world (base) frame; ``|z| <= pi/2`` [rad].

    Parameters
    ----------
    q_att : array-like, shape (4,)
        Chart base (attractor) quaternion (x, y, z, w); normalised.
    Q : array-like, shape (N, 4)
        Quaternions (x, y, z, w), any signs; normalised.

    Returns
    -------
    Z : ndarray, shape (N, 3) [rad]

    Raises
    ------
    InvalidInputError
        Wrong shapes, non-finite or zero quaternions.
    """
    p = check_quaternion(q_att, name="chart base quaternion q_att")
    QQ = check_quaternions(Q, name="quaternions Q")
    return chart_from_quaternions_impl(p, QQ)


def quaternions_from_chart_impl(
    q_att: NDArray[np.float64], Z: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Unchecked :func:`quaternions_from_chart` (q_att (4,), Z (3,) or (N, 3))."""
    return exp_map_impl(q_att, Z @ tangent_basis_impl(q_att).T)


def quaternions_from_chart(q_att: npt.ArrayLike, Z: npt.ArrayLike) -> NDArray[np.float64]:
    """Quaternions (N, 4) with chart coordinates Z at q_att (inverse of the chart).

    ``Q = exp_{q_att}(B Z)``. For ``|z| < pi/2`` the result lies in the open hemisphere of
    q_att and ``chart_from_quaternions(q_att, Q) == Z``; larger coordinates are mapped too
    (the chart wraps), but do not round-trip.

    Parameters
    ----------
    q_att : array-like, shape (4,)
        Chart base (attractor) quaternion (x, y, z, w); normalised.
    Z : array-like, shape (N, 3) [rad]
        Chart coordinates (half world-frame rotation vectors of ``Q * q_att^-1``).

    Returns
    -------
    Q : ndarray, shape (N, 4)
        Unit quaternions (x, y, z, w).

    Raises
    ------
    InvalidInputError
        Wrong shapes, non-finite values, zero q_att.
    """
    p = check_quaternion(q_att, name="chart base quaternion q_att")
    ZZ = np.asarray(Z, dtype=float)
    if ZZ.ndim != 2 or ZZ.shape[1] != 3:
        raise InvalidInputError(
            f"Expected chart coordinates Z with shape (N, 3), got array with shape {ZZ.shape}"
        )
    if not np.all(np.isfinite(ZZ)):
        raise InvalidInputError("Expected finite chart coordinates Z")
    return quaternions_from_chart_impl(p, ZZ)

"""Obstacle avoidance by modulating the position DS (Khansari-Zadeh & Billard 2012).

Reference: S. M. Khansari-Zadeh and A. Billard, "A dynamical system approach to realtime
obstacle avoidance", Autonomous Robots 32(4), 2012.

Notation (all in the robot base frame ``fr3_link0``, SI units)
--------------------------------------------------------------
x       end-effector position [m], (3,)
f(x)    nominal velocity of the position DS [m/s], (3,) (e.g. an LPV-DS)
c, v    obstacle centre [m] and translational velocity [m/s], (3,)
Gamma   distance function of an obstacle, Gamma = 1 on its (margin-inflated) boundary,
        > 1 outside, < 1 inside
n(x)    unit outward normal, n = grad Gamma / |grad Gamma|

Distance functions (the paper's ``Gamma = sum_i (x_i / a_i)^(2 p_i)`` with p_i = 1)
------------------------------------------------------------------------------------
* :class:`SphereObstacle` (centre, radius r, margin m):
  ``Gamma = |x - c|^2 / (r + m)^2``.
* :class:`EllipsoidObstacle` (centre, semi-axes a (3,), orientation quaternion xyzw of the
  obstacle frame in the base frame, margin m): ``Gamma = sum_i (xt_i / (a_i + m))^2`` with
  ``xt = R^T (x - c)`` the position in the obstacle frame. Inflating each semi-axis by
  ``m`` keeps a clearance of exactly ``m`` along the principal axes and of at least
  ``m (2 min(a) + m) / (2 max(a) + m)`` in every direction (equal to ``m`` for a sphere).

Modulation of one obstacle
--------------------------
``xdot = M(x) f(x)`` with ``M = E D E^-1``, ``E = [n, e_1, e_2]`` (e_1, e_2 an orthonormal
basis of the tangent plane) and ``D = diag(lambda_n, lambda_t, lambda_t)``,

    lambda_n = 1 - 1 / Gamma^(1/rho),      lambda_t = 1 + 1 / Gamma^(1/rho),

rho > 0 the reactivity (larger rho: the obstacle is felt from further away). Because both
tangent eigenvalues are equal, ``M = lambda_t I + (lambda_n - lambda_t) n n^T`` whatever
the tangent basis, which is what is computed. On the boundary lambda_n = 0: the normal
component of the velocity vanishes and the flow slides along the surface; far away
(Gamma -> inf) M -> I.

Tail effect. Once the motion leaves the obstacle (``s = n . f / |f| >= 0``) the paper sets
lambda_n = 1. Here lambda_t is also relaxed to 1, linearly in s over ``0 <= s <= tail_blend``
(default 0.25), so ``M = I`` (the velocity is unchanged) whenever the flow points away from
the obstacle by more than ``asin(tail_blend)`` (~14.5 deg) from the tangent plane, and the
field stays continuous at s = 0 (where the jump of lambda_n multiplies n . f = 0).

Moving obstacles. The relative velocity is modulated, ``xdot = M (f - v) + v``; on the
boundary n . (xdot - v) >= 0, i.e. there is no penetration in the obstacle's frame. Only
translation is modelled (a rotating obstacle: update its orientation each call).

Several obstacles (the paper's Sec. 4)
--------------------------------------
``M = M_1 M_2 ... M_K`` (applied right to left), each ``M_k`` built with its eigenvalues'
deviation from 1 scaled by the weight

    w_k = prod_{j != k} (Gamma_j - 1) / ((Gamma_k - 1) + (Gamma_j - 1)),

with ``Gamma - 1`` clipped at 0 and 0/0 taken as 1, so w_k = 1 on obstacle k's boundary
and every other M_j = I there (impenetrability holds obstacle by obstacle). Moving obstacles
use the weighted velocity ``v = sum_k w_k v_k`` (= v_k on obstacle k's boundary). The tail
test of every obstacle uses the unmodulated relative velocity ``f - v``.

Where convergence is (and is not) preserved
-------------------------------------------
* The modulation is a local deformation: M is invertible wherever Gamma > 1 (lambda_n > 0,
  lambda_t >= 1) and M -> I as Gamma -> inf. For static obstacles the zeros of the
  modulated field outside the obstacles are exactly those of f: the attractor x* stays a
  stationary point and no new one appears off the boundaries.
* x* stays (locally) asymptotically stable when it is well outside every inflated obstacle
  (M(x*) ~ I). Close to an obstacle the local dynamics become ``M A`` (A = df/dx at x*)
  with M switching with the direction of f (tail effect): this is stable e.g. for
  ``A + A^T < 0`` (take V = e^T M^-1 e for the modulated piece) but not proved for every
  P-QLF-certified LPV-DS. The tests check convergence from 100 random starts with the
  attractor 5-10 cm from the inflated obstacles (Gamma(x*) = 1.9-4.9; linear and
  spiralling DS).
* On the boundary new stationary points appear where f is exactly normal and pointing in
  (lambda_n = 0). For a linear DS and a sphere there is one, a saddle on the far side of
  the obstacle on the line through x* and the centre (ellipsoids and nonlinear DS can
  have a few). Only the trajectories on its stable manifold (measure zero) stop there;
  the others slow down near it, go around and converge.
* Not guaranteed: an attractor inside an inflated obstacle (unreachable, the flow stops on
  the boundary), overlapping or touching obstacles and concave unions of them (spurious
  equilibria and trapped regions where the combined normal pushes against f), and moving
  obstacles that sweep over the attractor. The Lyapunov certificate of the learned DS is
  not a certificate of the modulated DS.
* The orientation DS is untouched: only the position velocity is modulated.
* Inside an obstacle (Gamma < 1, e.g. after a disturbance) lambda_n < 0 pushes the state
  back out; at the very centre the normal is undefined (the base frame's x axis is used).

The public functions check their input; :func:`modulate_impl` is the unchecked control-rate
path (tuples of validated obstacle objects, float (3,) arrays).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import readonly
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import check_quaternion, matrix_from_quaternion

__all__ = [
    "DEFAULT_RHO",
    "DEFAULT_TAIL_BLEND",
    "SphereObstacle",
    "EllipsoidObstacle",
    "Obstacle",
    "gamma",
    "modulation_matrix",
    "modulate",
    "modulate_impl",
    "modulate_batch",
    "ModulatedDs",
]

DEFAULT_RHO = 1.0
DEFAULT_TAIL_BLEND = 0.25
_GAMMA_FLOOR = 1e-12  # Gamma is clipped here before 1 / Gamma (obstacle centre)
_NORMAL_EPS = 1e-15  # |grad Gamma| below this: normal undefined (obstacle centre)
_X_AXIS = np.array([1.0, 0.0, 0.0])
_X_AXIS.setflags(write=False)


def _vec3(value: Any, name: str) -> NDArray[np.float64]:
    arr = np.array(value, dtype=float)
    if arr.shape != (3,):
        raise InvalidInputError(f"Expected {name} with shape (3,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"Expected a finite {name}, got {arr}")
    return arr


def _length(value: Any, name: str, *, positive: bool) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0.0 or (positive and v == 0.0):
        kind = "positive" if positive else "non-negative"
        raise InvalidInputError(f"Expected a finite {kind} {name} [m], got {value}")
    return v


@dataclass(frozen=True)
class SphereObstacle:
    """Spherical obstacle, inflated by a safety margin.

    Parameters
    ----------
    center : array-like, shape (3,)
        Centre [m], base frame.
    radius : float
        Radius [m], > 0.
    margin : float
        Safety margin [m], >= 0; the avoided sphere has radius ``radius + margin``.
    velocity : array-like, shape (3,)
        Translational velocity [m/s] of the obstacle, base frame (zero: static).
    """

    center: NDArray[np.float64]
    radius: float
    margin: float = 0.0
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    _inv_axes2: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _moving: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = _vec3(self.center, "sphere center")
        r = _length(self.radius, "sphere radius", positive=True)
        m = _length(self.margin, "sphere margin", positive=False)
        v = _vec3(self.velocity, "sphere velocity")
        object.__setattr__(self, "center", readonly(c, float))
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "margin", m)
        object.__setattr__(self, "velocity", readonly(v, float))
        object.__setattr__(self, "_inv_axes2", readonly(np.full(3, 1.0 / (r + m) ** 2), float))
        object.__setattr__(self, "_moving", bool(np.any(v != 0.0)))

    @property
    def rotation(self) -> NDArray[np.float64]:
        """(3, 3) obstacle frame to base frame rotation (identity for a sphere)."""
        return np.eye(3)

    @property
    def inflated_axes(self) -> NDArray[np.float64]:
        """(3,) semi-axes [m] of the avoided (margin-inflated) shape."""
        return np.full(3, self.radius + self.margin)

    def gamma(self, x: npt.ArrayLike) -> NDArray[np.float64] | float:
        """Distance function Gamma at x (3,) or X (N, 3) [m]: 1 on the inflated boundary."""
        return _gamma_public(self, x)

    def normal(self, x: npt.ArrayLike) -> NDArray[np.float64]:
        """Unit outward normal(s) (3,) or (N, 3) at x (3,) or X (N, 3) [m]."""
        return _normal_public(self, x)

    def _gamma_grad(self, X: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        d = X - self.center
        g = d * self._inv_axes2
        return np.sum(d * g, axis=-1), g

    def translated(
        self, center: npt.ArrayLike, velocity: npt.ArrayLike | None = None
    ) -> SphereObstacle:
        """Copy at a new centre [m] (and velocity [m/s], unchanged if None)."""
        v = self.velocity if velocity is None else velocity
        return SphereObstacle(
            np.asarray(center, dtype=float), self.radius, self.margin, np.asarray(v, dtype=float)
        )


@dataclass(frozen=True)
class EllipsoidObstacle:
    """Ellipsoidal obstacle, each semi-axis inflated by a safety margin.

    Parameters
    ----------
    center : array-like, shape (3,)
        Centre [m], base frame.
    axes : array-like, shape (3,)
        Semi-axes [m] along the obstacle frame's x, y, z, all > 0.
    orientation : array-like, shape (4,)
        Unit quaternion (x, y, z, w) of the obstacle frame in the base frame (normalised
        on input; identity by default).
    margin : float
        Safety margin [m], >= 0, added to every semi-axis (see the module docstring for the
        clearance this gives).
    velocity : array-like, shape (3,)
        Translational velocity [m/s], base frame.
    """

    center: NDArray[np.float64]
    axes: NDArray[np.float64]
    orientation: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    margin: float = 0.0
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    _rotation: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _inv_axes2: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _moving: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = _vec3(self.center, "ellipsoid center")
        a = _vec3(self.axes, "ellipsoid axes")
        if np.any(a <= 0.0):
            raise InvalidInputError(f"Expected positive ellipsoid axes [m], got {a}")
        q = check_quaternion(self.orientation, name="ellipsoid orientation")
        m = _length(self.margin, "ellipsoid margin", positive=False)
        v = _vec3(self.velocity, "ellipsoid velocity")
        object.__setattr__(self, "center", readonly(c, float))
        object.__setattr__(self, "axes", readonly(a, float))
        object.__setattr__(self, "orientation", readonly(q, float))
        object.__setattr__(self, "margin", m)
        object.__setattr__(self, "velocity", readonly(v, float))
        object.__setattr__(self, "_rotation", readonly(matrix_from_quaternion(q), float))
        object.__setattr__(self, "_inv_axes2", readonly(1.0 / (a + m) ** 2, float))
        object.__setattr__(self, "_moving", bool(np.any(v != 0.0)))

    @property
    def rotation(self) -> NDArray[np.float64]:
        """(3, 3) obstacle frame to base frame rotation."""
        return self._rotation.copy()

    @property
    def inflated_axes(self) -> NDArray[np.float64]:
        """(3,) semi-axes [m] of the avoided (margin-inflated) shape, obstacle frame."""
        return self.axes + self.margin

    def gamma(self, x: npt.ArrayLike) -> NDArray[np.float64] | float:
        """Distance function Gamma at x (3,) or X (N, 3) [m]: 1 on the inflated boundary."""
        return _gamma_public(self, x)

    def normal(self, x: npt.ArrayLike) -> NDArray[np.float64]:
        """Unit outward normal(s) (3,) or (N, 3), base frame, at x (3,) or X (N, 3) [m]."""
        return _normal_public(self, x)

    def _gamma_grad(self, X: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        # xt = R^T (x - c) row-wise is (x - c) @ R; the gradient (up to the factor 2) is
        # R (xt / a^2), row-wise (xt / a^2) @ R^T.
        xt = (X - self.center) @ self._rotation
        g = xt * self._inv_axes2
        return np.sum(xt * g, axis=-1), g @ self._rotation.T

    def translated(
        self, center: npt.ArrayLike, velocity: npt.ArrayLike | None = None
    ) -> EllipsoidObstacle:
        """Copy at a new centre [m] (and velocity [m/s], unchanged if None)."""
        v = self.velocity if velocity is None else velocity
        return EllipsoidObstacle(
            np.asarray(center, dtype=float), self.axes, self.orientation, self.margin,
            np.asarray(v, dtype=float),
        )


Obstacle = SphereObstacle | EllipsoidObstacle


def _check_points(x: npt.ArrayLike, name: str) -> tuple[NDArray[np.float64], bool]:
    arr = np.array(x, dtype=float)
    single = arr.ndim == 1
    if arr.shape[-1:] != (3,) or arr.ndim not in (1, 2):
        raise InvalidInputError(f"Expected {name} with shape (3,) or (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"Expected finite {name}")
    return np.atleast_2d(arr), single


def _gamma_public(obs: Obstacle, x: npt.ArrayLike) -> NDArray[np.float64] | float:
    X, single = _check_points(x, "x")
    gam, _ = obs._gamma_grad(X)
    return float(gam[0]) if single else gam


def _unit_normals(grad: NDArray[np.float64]) -> NDArray[np.float64]:
    norm = np.linalg.norm(grad, axis=-1, keepdims=True)
    bad = norm[..., 0] < _NORMAL_EPS
    n = grad / np.where(norm < _NORMAL_EPS, 1.0, norm)
    if np.any(bad):
        n[bad] = [1.0, 0.0, 0.0]
    return n


def _normal_public(obs: Obstacle, x: npt.ArrayLike) -> NDArray[np.float64]:
    X, single = _check_points(x, "x")
    n = _unit_normals(obs._gamma_grad(X)[1])
    return n[0] if single else n


def _check_obstacles(obstacles: Any) -> tuple[Obstacle, ...]:
    if isinstance(obstacles, SphereObstacle | EllipsoidObstacle):
        return (obstacles,)
    try:
        obs = tuple(obstacles)
    except TypeError:
        raise InvalidInputError(
            "Expected a sequence of SphereObstacle/EllipsoidObstacle, got "
            f"{type(obstacles).__name__}"
        ) from None
    for k, o in enumerate(obs):
        if not isinstance(o, SphereObstacle | EllipsoidObstacle):
            raise InvalidInputError(
                f"Expected obstacle {k} to be a SphereObstacle or EllipsoidObstacle, "
                f"got {type(o).__name__}"
            )
    return obs


def _check_params(rho: float, tail_blend: float) -> tuple[float, float]:
    r = float(rho)
    if not np.isfinite(r) or r <= 0.0:
        raise InvalidInputError(f"Expected a positive finite reactivity rho, got {rho}")
    tb = float(tail_blend)
    if not np.isfinite(tb) or not 0.0 < tb <= 1.0:
        raise InvalidInputError(f"Expected tail_blend in (0, 1], got {tail_blend}")
    return r, tb


def gamma(x: npt.ArrayLike, obstacles: Obstacle | Sequence[Obstacle]) -> NDArray[np.float64]:
    """Distance functions of several obstacles.

    Parameters
    ----------
    x : array-like, shape (3,) or (N, 3)
        Position(s) [m], base frame.
    obstacles : obstacle or sequence of K obstacles

    Returns
    -------
    ndarray, shape (K,) or (N, K)
        Gamma of every obstacle (1 on its inflated boundary).
    """
    obs = _check_obstacles(obstacles)
    X, single = _check_points(x, "x")
    out = np.stack([o._gamma_grad(X)[0] for o in obs], axis=-1) if obs else np.zeros((len(X), 0))
    return out[0] if single else out


# --------------------------------------------------------------------------- core math


def _weights(gam: NDArray[np.float64]) -> NDArray[np.float64]:
    """Weights (N, K) of the paper's Sec. 4 from Gamma (N, K)."""
    k_obs = gam.shape[-1]
    if k_obs == 1:
        return np.ones_like(gam)
    delta = np.maximum(gam - 1.0, 0.0)
    w = np.ones_like(gam)
    for k in range(k_obs):
        for j in range(k_obs):
            if j == k:
                continue
            den = delta[:, k] + delta[:, j]
            w[:, k] *= np.where(den > 0.0, delta[:, j] / np.where(den > 0.0, den, 1.0), 1.0)
    return w


def _eigenvalues(
    gam: NDArray, w: NDArray, s: NDArray, rho: float, tail_blend: float
) -> tuple[NDArray, NDArray]:
    """lambda_n, lambda_t (N,) from Gamma, weight and the cosine s = n . f / |f|."""
    inv = w / np.maximum(gam, _GAMMA_FLOOR) ** (1.0 / rho)
    away = s >= 0.0
    lam_n = np.where(away, 1.0, 1.0 - inv)
    relax = np.clip(s / tail_blend, 0.0, 1.0)
    lam_t = 1.0 + inv * np.where(away, 1.0 - relax, 1.0)
    return lam_n, lam_t


def _modulate_rows(
    X: NDArray, F: NDArray, obs: tuple[Obstacle, ...], rho: float, tail_blend: float
) -> NDArray[np.float64]:
    """Modulated velocities (N, 3); X, F float (N, 3); obstacles validated."""
    if not obs:
        return F.copy()
    gams, normals = [], []
    for o in obs:
        gam, grad = o._gamma_grad(X)
        gams.append(gam)
        normals.append(_unit_normals(grad))
    gam = np.stack(gams, axis=-1)
    w = _weights(gam)
    v_obs = np.zeros_like(F)
    for k, o in enumerate(obs):
        if o._moving:
            v_obs += w[:, k : k + 1] * o.velocity
    f_rel = F - v_obs
    speed = np.linalg.norm(f_rel, axis=1)
    out = f_rel.copy()
    for k in range(len(obs) - 1, -1, -1):  # M = M_1 ... M_K: apply M_K first
        n = normals[k]
        s = np.sum(n * f_rel, axis=1) / np.where(speed > 0.0, speed, 1.0)
        lam_n, lam_t = _eigenvalues(gam[:, k], w[:, k], s, rho, tail_blend)
        out = lam_t[:, None] * out + ((lam_n - lam_t) * np.sum(n * out, axis=1))[:, None] * n
    return out + v_obs


def modulate_impl(
    x: NDArray[np.float64],
    f: NDArray[np.float64],
    obstacles: tuple[Obstacle, ...],
    rho: float = DEFAULT_RHO,
    tail_blend: float = DEFAULT_TAIL_BLEND,
) -> NDArray[np.float64]:
    """Unchecked :func:`modulate` for the control loop.

    ``x``, ``f``: float (3,) arrays; ``obstacles``: tuple of validated obstacles; ``rho > 0``
    and ``0 < tail_blend <= 1`` not checked. Returns a new (3,) array [m/s].
    """
    if not obstacles:
        return np.array(f, dtype=float, copy=True)
    # Per-point scalar version of _modulate_rows (numpy on (3,) vectors, Python floats for
    # the weights): ~10x faster than the batch code for a single point.
    gams: list[float] = []
    normals: list[NDArray[np.float64]] = []
    for o in obstacles:
        gam_a, grad = o._gamma_grad(x)
        gnorm = float(np.sqrt(grad @ grad))
        normals.append(grad / gnorm if gnorm >= _NORMAL_EPS else _X_AXIS)
        gams.append(float(gam_a))
    k_obs = len(obstacles)
    if k_obs == 1:
        weights = [1.0]
        v = obstacles[0].velocity
    else:
        delta = [max(g - 1.0, 0.0) for g in gams]
        weights = []
        for k in range(k_obs):
            w = 1.0
            for j in range(k_obs):
                if j != k:
                    den = delta[k] + delta[j]
                    w *= delta[j] / den if den > 0.0 else 1.0
            weights.append(w)
        v = np.zeros(3)
        for w, o in zip(weights, obstacles, strict=True):
            if w != 0.0 and o._moving:
                v = v + w * o.velocity
    f_rel = f - v
    speed = float(np.sqrt(f_rel @ f_rel))
    out = f_rel
    for k in range(k_obs - 1, -1, -1):  # M = M_1 ... M_K: apply M_K first
        w = weights[k]
        if w == 0.0:
            continue
        n = normals[k]
        nf = float(n @ f_rel)
        inv = w / max(gams[k], _GAMMA_FLOOR) ** (1.0 / rho)
        if nf < 0.0:
            lam_n, lam_t = 1.0 - inv, 1.0 + inv
        else:
            s = nf / speed if speed > 0.0 else 0.0
            lam_n, lam_t = 1.0, 1.0 + inv * (1.0 - min(s / tail_blend, 1.0))
        out = lam_t * out + ((lam_n - lam_t) * float(n @ out)) * n
    return out + v


def modulate(
    x: npt.ArrayLike,
    f: npt.ArrayLike,
    obstacles: Obstacle | Sequence[Obstacle],
    *,
    rho: float = DEFAULT_RHO,
    tail_blend: float = DEFAULT_TAIL_BLEND,
) -> NDArray[np.float64]:
    """Modulated velocity ``M(x) (f - v) + v`` at one position.

    Parameters
    ----------
    x : array-like, shape (3,)
        Position [m], base frame.
    f : array-like, shape (3,)
        Nominal DS velocity at x [m/s], base frame.
    obstacles : obstacle or sequence of obstacles
        :class:`SphereObstacle` / :class:`EllipsoidObstacle` (an empty sequence returns f).
    rho : float
        Reactivity, > 0 (default 1).
    tail_blend : float
        In (0, 1]: M = I once n . f / |f| >= tail_blend (see the module docstring).

    Returns
    -------
    ndarray, shape (3,)
        Modulated velocity [m/s], base frame.

    Raises
    ------
    InvalidInputError
        Bad shapes, non-finite values, non-obstacle entries, rho <= 0 or tail_blend
        outside (0, 1].
    """
    xa = _vec3(x, "x")
    fa = _vec3(f, "f")
    obs = _check_obstacles(obstacles)
    r, tb = _check_params(rho, tail_blend)
    return modulate_impl(xa, fa, obs, r, tb)


def modulate_batch(
    X: npt.ArrayLike,
    F: npt.ArrayLike,
    obstacles: Obstacle | Sequence[Obstacle],
    *,
    rho: float = DEFAULT_RHO,
    tail_blend: float = DEFAULT_TAIL_BLEND,
) -> NDArray[np.float64]:
    """Modulated velocities for N positions at once.

    Parameters
    ----------
    X : array-like, shape (N, 3)
        Positions [m], base frame.
    F : array-like, shape (N, 3)
        Nominal DS velocities [m/s] at X.
    obstacles, rho, tail_blend
        As in :func:`modulate`.

    Returns
    -------
    ndarray, shape (N, 3)
        Modulated velocities [m/s].
    """
    Xa = np.array(X, dtype=float)
    Fa = np.array(F, dtype=float)
    if Xa.ndim != 2 or Xa.shape[1] != 3:
        raise InvalidInputError(f"Expected X with shape (N, 3), got {Xa.shape}")
    if Fa.shape != Xa.shape:
        raise InvalidInputError(f"Expected F with shape {Xa.shape}, got {Fa.shape}")
    if not (np.all(np.isfinite(Xa)) and np.all(np.isfinite(Fa))):
        raise InvalidInputError("Expected finite X and F")
    obs = _check_obstacles(obstacles)
    r, tb = _check_params(rho, tail_blend)
    return _modulate_rows(Xa, Fa, obs, r, tb)


def modulation_matrix(
    x: npt.ArrayLike,
    f: npt.ArrayLike,
    obstacles: Obstacle | Sequence[Obstacle],
    *,
    rho: float = DEFAULT_RHO,
    tail_blend: float = DEFAULT_TAIL_BLEND,
) -> NDArray[np.float64]:
    """The combined (3, 3) matrix ``M = M_1 ... M_K`` at x for the velocity f.

    f [m/s] is needed because the tail effect and the obstacle-velocity weighting depend on
    it: the modulated velocity is ``M @ (f - v) + v`` with v the weighted obstacle velocity.
    Parameters as in :func:`modulate`. For tests and visualisation; not the hot path.
    """
    xa = _vec3(x, "x")
    fa = _vec3(f, "f")
    obs = _check_obstacles(obstacles)
    r, tb = _check_params(rho, tail_blend)
    M = np.eye(3)
    if not obs:
        return M
    X = xa[None, :]
    gam = np.stack([o._gamma_grad(X)[0] for o in obs], axis=-1)
    w = _weights(gam)
    v_obs = sum((w[0, k] * o.velocity for k, o in enumerate(obs)), np.zeros(3))
    f_rel = fa - v_obs
    speed = float(np.linalg.norm(f_rel))
    for k, o in enumerate(obs):
        n = _unit_normals(o._gamma_grad(X)[1])[0]
        s = np.array([n @ f_rel / speed if speed > 0.0 else 0.0])
        lam_n, lam_t = _eigenvalues(gam[:, k], w[:, k], s, r, tb)
        M = M @ (lam_t[0] * np.eye(3) + (lam_n[0] - lam_t[0]) * np.outer(n, n))
    return M


class ModulatedDs:
    """A position DS whose velocity is modulated around obstacles.

    Parameters
    ----------
    ds : object with ``velocity(x)`` or a callable ``x (3,) -> (3,)``
        The nominal position DS (e.g. an LPV-DS), base frame, [m] -> [m/s]. If it also has
        ``velocities(X)`` ((N, 3) -> (N, 3)) it is used by :meth:`velocities`.
    obstacles : obstacle or sequence of obstacles
    rho, tail_blend
        As in :func:`modulate`.

    The obstacles are fixed for the object's life; for moving obstacles build a new wrapper
    with :meth:`with_obstacles` each time their poses arrive (cheap: no copy of the DS).
    """

    def __init__(
        self,
        ds: Any,
        obstacles: Obstacle | Sequence[Obstacle] = (),
        *,
        rho: float = DEFAULT_RHO,
        tail_blend: float = DEFAULT_TAIL_BLEND,
    ) -> None:
        if hasattr(ds, "velocity") and callable(ds.velocity):
            fn: Callable[[NDArray], NDArray] = ds.velocity
        elif callable(ds):
            fn = ds
        else:
            raise InvalidInputError(
                f"Expected a DS with velocity(x) or a callable, got {type(ds).__name__}"
            )
        self._ds = ds
        self._fn = fn
        batch = getattr(ds, "velocities", None)
        self._batch_fn = batch if callable(batch) else None
        self._obstacles = _check_obstacles(obstacles)
        self._rho, self._tail_blend = _check_params(rho, tail_blend)

    @property
    def ds(self) -> Any:
        """The wrapped nominal DS."""
        return self._ds

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        return self._obstacles

    def with_obstacles(self, obstacles: Obstacle | Sequence[Obstacle]) -> ModulatedDs:
        """A new wrapper around the same DS with other obstacles."""
        return ModulatedDs(self._ds, obstacles, rho=self._rho, tail_blend=self._tail_blend)

    def velocity(self, x: npt.ArrayLike) -> NDArray[np.float64]:
        """Modulated velocity (3,) [m/s] at x (3,) [m], base frame."""
        xa = _vec3(x, "x")
        f = _vec3(self._fn(xa), "DS velocity")
        return modulate_impl(xa, f, self._obstacles, self._rho, self._tail_blend)

    def velocity_impl(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unchecked :meth:`velocity` (x: float (3,) array)."""
        f = np.asarray(self._fn(x), dtype=float)
        return modulate_impl(x, f, self._obstacles, self._rho, self._tail_blend)

    def velocities(self, X: npt.ArrayLike) -> NDArray[np.float64]:
        """Modulated velocities (N, 3) [m/s] at X (N, 3) [m]."""
        Xa, _ = _check_points(X, "X")
        if self._batch_fn is not None:
            F = np.asarray(self._batch_fn(Xa), dtype=float)
        else:
            F = np.stack([np.asarray(self._fn(x), dtype=float) for x in Xa])
        if F.shape != Xa.shape or not np.all(np.isfinite(F)):
            raise InvalidInputError(f"DS velocities must be finite with shape {Xa.shape}")
        return _modulate_rows(Xa, F, self._obstacles, self._rho, self._tail_blend)

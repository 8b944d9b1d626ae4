"""Orientation dynamical system of the SE(3) LPV-DS, in the tangent space at the attractor.

Following Sun & Figueroa, "SE(3) Linear Parameter Varying Dynamical Systems for Globally
Asymptotically Stable End-Effector Control" (IROS 2024) and the appendix of the Elastic
Motion Policy paper, an orientation q (unit quaternion (x, y, z, w)) is represented by its
chart coordinates at the attractor q* (see :mod:`emp_core.geometry.riemannian`):

    z = B(q*)^T log_{q*}(q')  in R^3 [rad],   q' = q flipped to the hemisphere q' . q* >= 0,

i.e. half the rotation vector of ``q * q*^-1`` in the world (base) frame. The DS is

    zdot = sum_k gamma_k(z) A_k z,      A_k^T P + P A_k <= -eps I - 2 rate P,

with ``gamma_k`` the posterior of a K-component :class:`~emp_core.ds.mixture.GaussianMixture`
in the chart and P (3, 3) symmetric positive definite. ``V(z) = z^T P z`` is a Lyapunov
function: ``Vdot = 2 z^T P zdot <= -2 rate V`` (and < 0 by the strict margin eps), so every
orientation except the exact 180 deg rotation from q* (the chart boundary) converges to q*,
``|z|_P`` at least as fast as ``exp(-rate t)``. Both q and -q give the same z: the double
cover is handled by the hemisphere choice, not by duplicating data.

Orientation P-QLF
-----------------
The paper certifies the orientation DS with the fixed ``V = z^T z`` (``P = I``,
``A_k + A_k^T < 0``): the distance to q* must fall monotonically. A demonstration whose
hand first turns away from its final orientation (the angle to q* grows before it falls)
cannot be followed under that V; the least-squares fit then puts the symmetric part of
the A_k of those components at the margin (rate ~eps/2 = 0.005 1/s along the data) and the
rollout lingers near the start orientation. :func:`fit_quaternion_ds` therefore learns P
from the demonstration as the position DS does (``p_method="gmm"``: the GMM-informed convex
P-QLF of :func:`emp_core.ds.lyapunov.fit_p_gmm` on the Gaussians' chart means and mean chart
velocities; ``"convex"``: on all samples), with ``lambda_min(P) >= 0.01`` and trace 1;
``p_method="identity"`` is the paper's fixed V. The certified rate ``rate`` is a floor on
the contraction in EVERY direction of the chart (see :mod:`emp_core.ds.policy` for how it is
chosen from the demonstration's duration), which removes nearly marginal directions.

Prior on the rates (pseudo-observations)
----------------------------------------
Least squares on ``zdot`` alone is ill-posed when a component sees little rotation: with a
demonstration that turns by half a degree (book placing: the hand keeps its orientation)
the samples span a fraction of a degree in the chart and the tracker's noise in ``zdot``
dominates. The unregularised fit then returns A_k with skew parts near the norm bound: a
certified but barely damped spiral around the attractor, which a compliant robot tracks so
slowly that it stalls degrees away from the goal. The fit therefore adds, per component k, three
pseudo-samples ``z = a_k e_i`` with one-hot scheduling and ``zdot = -prior_rate z``; their
squared residual is ``a_k^2 ||A_k + prior_rate I||_F^2``, a ridge towards the isotropic DS
``zdot = -prior_rate z``, with ``a_k^2 = prior_scale^2 N_k`` (``N_k = sum_n gamma_nk``, the
component's share of the samples). This is "N_k samples spread over prior_scale": where the
demonstrated rotation spans much more than ``prior_scale`` (default 0.01 rad of chart, ~1.1
deg of rotation) the data decide and the bias is of order ``(prior_scale / spread)^2``;
where it spans less, the component converges isotropically at ``prior_rate`` (default 1/s).
On the se3_demos the prior leaves the orientation errors of the rollouts about as they were
and removes the fast spirals (largest imaginary eigenvalue parts from ~14 to ~1 1/s).
:func:`orientation_prior_samples` builds the pseudo-samples; the elastic re-learning
(:mod:`emp_core.adapt.elastic`) uses the same ones.

The robot is commanded an angular velocity ``omega`` [rad/s] **in the world/base frame**
(``fr3_link0``): over a control period dt, ``q_next = exp(omega dt) * q`` with
``omega = rotvec(q_next * q^-1) / dt``, where q_next is the DS step in the chart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import (
    CertificateError,
    DemonstrationError,
    InvalidInputError,
    OptimizationError,
)
from emp_core.geometry.riemannian import (
    chart_from_quaternions_impl,
    exp_map_impl,
    tangent_basis_impl,
)
from emp_core.geometry.rotations import (
    check_quaternion,
    check_quaternions,
    quat_multiply,
    quaternion_from_rotvec,
)

from .linalg import lmi_max_eigenvalues
from .lmi import fit_lpv_matrices, rate_prior_samples
from .lyapunov import fit_p_convex, fit_p_gmm
from .mixture import GaussianMixture

__all__ = [
    "ORIENTATION_P_METHODS",
    "DEFAULT_PRIOR_RATE",
    "DEFAULT_PRIOR_SCALE",
    "QuaternionDs",
    "fit_quaternion_ds",
    "orientation_prior_samples",
    "rollout_orientation",
]

#: Default LMI margin eps [1/s]: A_k + A_k^T <= -eps I, so V = z^T z decays at least
#: as exp(-eps t).
DEFAULT_EPS = 1e-2
#: Default bound on the Frobenius norm (hence on the spectral norm) of each A_k [1/s] (keeps
#: the fit well-posed when a component sees nearly no motion).
DEFAULT_MAX_NORM = 20.0
#: Default rate [1/s] of the isotropic DS the fit is regularised towards (module docstring).
DEFAULT_PRIOR_RATE = 1.0
#: Default chart spread [rad] the prior is worth per sample (module docstring); 0 disables it.
DEFAULT_PRIOR_SCALE = 0.01
#: Default covariance floor [rad^2] added to each orientation Gaussian's covariance
#: (chart units; 1e-3 rad^2 ~ a chart std of 0.032 rad ~ 3.6 deg of rotation). Orientation
#: is often nearly constant within a segment, which would otherwise give singular Gaussians
#: and switch-like scheduling.
DEFAULT_COV_FLOOR = 1e-3
#: Relative slack on the LMI check after fitting: max eig(A_k + A_k^T) must be
#: <= -(1 - LMI_CHECK_RTOL) eps (solver tolerance), and always < 0.
LMI_CHECK_RTOL = 1e-6
#: Largest chart step between consecutive demonstration samples [rad] before the
#: demonstration is rejected (crosses the 180 deg boundary, or a glitch).
MAX_CHART_JUMP = 0.25

_SMALL_SIN = 1e-9
#: Accepted ``p_method`` values of :func:`fit_quaternion_ds`: GMM-informed or convex P-QLF
#: in the chart, or the paper's fixed ``V = z^T z``.
ORIENTATION_P_METHODS = ("gmm", "convex", "identity")
_EYE3 = np.eye(3)
_EYE3.setflags(write=False)


def _check_p(P: npt.ArrayLike | None) -> NDArray[np.float64]:
    """Symmetric positive definite (3, 3) P (None: the identity), symmetrised copy."""
    if P is None:
        return np.eye(3)
    Pm = np.array(P, dtype=float)
    if Pm.shape != (3, 3):
        raise InvalidInputError(f"Expected P with shape (3, 3), got array with shape {Pm.shape}")
    if not np.all(np.isfinite(Pm)):
        raise InvalidInputError("Expected a finite P")
    if not np.allclose(Pm, Pm.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(Pm).max()))):
        raise InvalidInputError("Expected a symmetric P")
    Pm = 0.5 * (Pm + Pm.T)
    if np.linalg.eigvalsh(Pm)[0] <= 0.0:
        raise InvalidInputError("Expected a positive definite P")
    return Pm


def _check_rate(rate: float) -> float:
    r = float(rate)
    if not (math.isfinite(r) and r >= 0.0):
        raise InvalidInputError(f"Expected a rate >= 0 [1/s], got {rate}")
    return r


def _check_dt(dt: float) -> float:
    dtf = float(dt)
    if not np.isfinite(dtf) or dtf <= 0.0:
        raise InvalidInputError(f"Expected a finite time step dt > 0 [s], got {dt}")
    return dtf


@dataclass(frozen=True, eq=False)
class QuaternionDs:
    """Orientation LPV-DS in the chart at the attractor (see the module docstring).

    Parameters
    ----------
    mixture : GaussianMixture
        K Gaussians in the 3-D chart (coordinates z [rad]); scheduling ``gamma_k(z)``.
    A : array-like, shape (K, 3, 3) [1/s]
        System matrices; each must satisfy ``max eig(A_k^T P + P A_k + 2 rate P) < 0``.
    attractor : array-like, shape (4,)
        Target orientation q* (x, y, z, w); normalised and stored with w >= 0.
    P : array-like, shape (3, 3), optional
        Symmetric positive definite Lyapunov matrix of ``V = z^T P z`` (default: the
        identity, the paper's fixed V).
    rate : float
        Exponential rate [1/s] the DS claims (``A_k^T P + P A_k <= -2 rate P``), >= 0
        (default 0); checked here and by :func:`emp_core.ds.certificate.certify`.

    Raises
    ------
    InvalidInputError
        Wrong types/shapes, non-finite values, zero attractor, P not symmetric positive
        definite, negative rate.
    CertificateError
        Some ``A_k^T P + P A_k`` is not negative definite, or the claimed rate does not hold
        (the DS would not be certified stable).

    Notes
    -----
    Arrays are copied and stored read-only. Methods without underscore check their input;
    the ``*_impl`` methods are unchecked (unit (4,) float quaternion, dt > 0) for the
    control loop.
    """

    mixture: GaussianMixture
    A: NDArray[np.float64]
    attractor: NDArray[np.float64]
    P: NDArray[np.float64] | None = None
    rate: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.mixture, GaussianMixture):
            raise InvalidInputError(
                f"Expected mixture to be a GaussianMixture, got {type(self.mixture).__name__}"
            )
        if self.mixture.dim != 3:
            raise InvalidInputError(
                f"Expected a mixture in the 3-D chart, got dimension {self.mixture.dim}"
            )
        K = self.mixture.n_components
        A = np.array(self.A, dtype=float)
        if A.shape != (K, 3, 3):
            raise InvalidInputError(
                f"Expected A with shape ({K}, 3, 3), got array with shape {A.shape}"
            )
        if not np.all(np.isfinite(A)):
            raise InvalidInputError("Expected finite system matrices A")
        q_att = check_quaternion(self.attractor, name="attractor quaternion")
        if q_att[3] < 0.0:
            q_att = -q_att
        P = _check_p(self.P)
        rate = _check_rate(self.rate)
        lmi = lmi_max_eigenvalues(A, P)
        if np.any(lmi >= 0.0):
            bad = np.flatnonzero(lmi >= 0.0).tolist()
            raise CertificateError(
                f"Orientation DS not stable: A_k^T P + P A_k not negative definite for k = {bad} "
                f"(max eigenvalues {lmi[bad]})"
            )
        if rate > 0.0:
            shifted = lmi_max_eigenvalues(A, P, rate)
            if np.any(shifted >= 0.0):
                bad = np.flatnonzero(shifted >= 0.0).tolist()
                raise CertificateError(
                    f"Orientation DS does not have its rate {rate:.4g} 1/s: A_k^T P + P A_k "
                    f"+ 2 rate P not negative definite for k = {bad}"
                )
        self._store(A, q_att, lmi, P, rate)

    @classmethod
    def _trusted(
        cls,
        mixture: GaussianMixture,
        A: NDArray[np.float64],
        attractor: NDArray[np.float64],
        lmi: NDArray[np.float64],
        P: NDArray[np.float64] | None = None,
        rate: float = 0.0,
    ) -> QuaternionDs:
        """Internal constructor for matrices the LMI solver has just fitted and verified.

        ``mixture`` a 3-D GaussianMixture, ``A`` a finite float (K, 3, 3) array, ``lmi`` the
        (K,) max eigenvalues of ``A_k^T P + P A_k`` computed from exactly this A (the
        solver's final check, which also verified ``rate``, see
        :func:`emp_core.ds.lmi.fit_lpv_matrices_batch_with_lmi`), ``P`` the solver's symmetric positive definite
        (3, 3) matrix (None: identity), ``attractor`` a finite non-zero float (4,)
        quaternion. The same stored arrays as the public constructor (the
        attractor normalised and flipped to w >= 0, A copied), without its type and shape
        checks and without recomputing the eigenvalues; a non-negative ``lmi`` still raises
        :class:`~emp_core.exceptions.CertificateError`.
        """
        if (lmi >= 0.0).any():
            raise CertificateError(
                f"Orientation DS not stable: max eigenvalues of A_k + A_k^T {lmi.tolist()}"
            )
        self = object.__new__(cls)
        object.__setattr__(self, "mixture", mixture)
        # check_quaternion's normalisation (np.linalg.norm of a vector: sqrt of its dot)
        q_att = attractor / math.sqrt(float(attractor.dot(attractor)))
        if q_att[3] < 0.0:
            q_att = -q_att
        Pm = np.eye(3) if P is None else 0.5 * (P + P.T)
        self._store(np.array(A, dtype=float), q_att, lmi, Pm, float(rate))
        return self

    def _store(
        self,
        A: NDArray[np.float64],
        q_att: NDArray[np.float64],
        lmi: NDArray[np.float64],
        P: NDArray[np.float64],
        rate: float,
    ) -> None:
        """Set the read-only arrays (A, unit attractor with w >= 0, its LMI eigenvalues, P:
        owned by the DS), the rate and the hot-path tables."""
        object.__setattr__(self, "rate", rate)
        K = A.shape[0]
        basis = tangent_basis_impl(q_att)
        mix = self.mixture
        # Hot-path scheduling: whitened residuals w = W z - c, stacked over the K Gaussians
        # (W = blockrows L_k^-1, c = L_k^-1 mu_k), and log(pi_k) - log det L_k - 3/2 log 2 pi:
        # the mixture's own arrays (its log normaliser is that sum)
        for nm, a in (
            ("A", A),
            ("attractor", q_att),
            ("P", P),
            ("_basis", basis),
            ("_basis_T", np.ascontiguousarray(basis.T)),
            ("_A_flat", A.reshape(K, 9)),
            ("_lmi", np.array(lmi, dtype=float)),
            ("_W", mix._chol_inv.reshape(3 * K, 3)),  # type: ignore[attr-defined]
            ("_c", mix._c),  # type: ignore[attr-defined]
            ("_log_norm", mix._log_norm),  # type: ignore[attr-defined]
        ):
            a.setflags(write=False)
            object.__setattr__(self, nm, a)

    # ------------------------------------------------------------------ properties

    @property
    def n_components(self) -> int:
        return self.mixture.n_components

    @property
    def lmi_max_eigenvalues(self) -> NDArray[np.float64]:
        """(K,) max eigenvalue of ``A_k^T P + P A_k`` [1/s]; all strictly negative."""
        return self._lmi  # type: ignore[attr-defined]

    @property
    def lmi_margin(self) -> float:
        """Certified margin ``-max_k max eig(A_k^T P + P A_k)`` [1/s] (> 0):
        ``Vdot <= -margin |z|^2``."""
        return float(-np.max(self._lmi))  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ chart

    def _check_q(self, q: npt.ArrayLike) -> NDArray[np.float64]:
        return check_quaternion(q, name="orientation quaternion q")

    def chart_coordinates(self, q: npt.ArrayLike) -> NDArray[np.float64]:
        """Chart coordinates z (3,) [rad] of the orientation q (4,) (x, y, z, w), any sign."""
        return self.chart_coordinates_impl(self._check_q(q))

    def chart_coordinates_impl(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unchecked :meth:`chart_coordinates` (q unit (4,))."""
        return self._z_of(q)

    def chart_velocities(self, Z: npt.ArrayLike) -> NDArray[np.float64]:
        """DS velocities zdot (N, 3) [rad/s] at chart coordinates Z (N, 3) [rad]."""
        ZZ = np.asarray(Z, dtype=float)
        if ZZ.ndim != 2 or ZZ.shape[1] != 3:
            raise InvalidInputError(
                f"Expected chart coordinates with shape (N, 3), got array with shape {ZZ.shape}"
            )
        if not np.all(np.isfinite(ZZ)):
            raise InvalidInputError("Expected finite chart coordinates")
        return self._chart_velocities(ZZ)

    def _chart_velocities(self, Z: NDArray[np.float64]) -> NDArray[np.float64]:
        gamma = self.mixture._posterior_unchecked(Z)  # (N, K); Z finite (N, 3) floats
        M = (gamma @ self._A_flat).reshape(-1, 3, 3)  # type: ignore[attr-defined]
        return np.einsum("nij,nj->ni", M, Z)

    def chart_velocity(self, q: npt.ArrayLike) -> NDArray[np.float64]:
        """DS velocity zdot (3,) [rad/s] in the chart at the orientation q (4,) (x, y, z, w)."""
        return self.chart_velocity_impl(self._check_q(q))

    def chart_velocity_impl(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unchecked :meth:`chart_velocity`."""
        return self._zdot(self.chart_coordinates_impl(q))

    def _gamma(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(K,) posterior of one chart point z (3,); equals ``mixture.posterior``."""
        w = self._W @ z - self._c  # type: ignore[attr-defined]
        logj = self._log_norm - 0.5 * np.sum((w * w).reshape(-1, 3), axis=1)  # type: ignore[attr-defined]
        e = np.exp(logj - logj.max())
        return e / e.sum()

    def _zdot(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        return (self._gamma(z) @ self._A_flat).reshape(3, 3) @ z  # type: ignore[attr-defined]

    def _z_of(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Chart coordinates of a unit q (4,), hemisphere-flipped: (theta / s) B^T q'."""
        d = float(q @ self.attractor)
        u = self._basis_T @ q  # type: ignore[attr-defined]
        if d < 0.0:
            u = -u
            d = -d
        s = math.sqrt(float(u @ u))
        k = math.atan2(s, d) / s if s > _SMALL_SIN else 1.0 + s * s / 6.0
        return k * u

    # ------------------------------------------------------------------ stepping

    def next_orientation(self, q: npt.ArrayLike, dt: float) -> NDArray[np.float64]:
        """Orientation after one DS step of dt [s] from q (4,) (x, y, z, w).

        ``q_next = exp_{q*}(B (z + zdot dt))`` (explicit Euler in the chart), returned with
        the sign of q (``q_next . q >= 0``).
        """
        return self.next_orientation_impl(self._check_q(q), _check_dt(dt))

    def next_orientation_impl(self, q: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        """Unchecked :meth:`next_orientation` (q unit (4,), dt > 0)."""
        z = self._z_of(q)
        z_next = z + dt * self._zdot(z)
        q_next = exp_map_impl(self.attractor, self._basis @ z_next)  # type: ignore[attr-defined]
        return -q_next if q_next @ q < 0.0 else q_next

    def angular_velocity(self, q: npt.ArrayLike, dt: float) -> NDArray[np.float64]:
        """Commanded angular velocity omega (3,) [rad/s], **world/base frame**.

        ``omega = rotvec(q_next * q^-1) / dt`` with q_next = :meth:`next_orientation`, so
        that rotating q by ``exp(omega dt)`` in the world frame (left multiplication)
        gives q_next.

        Parameters
        ----------
        q : array-like, shape (4,)
            Current end-effector orientation (x, y, z, w) in the base frame, any sign.
        dt : float
            Control period [s], > 0.
        """
        return self.angular_velocity_impl(self._check_q(q), _check_dt(dt))

    def angular_velocity_impl(self, q: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
        """Unchecked :meth:`angular_velocity` (q unit (4,), dt > 0)."""
        # With q' = e(z) * q* (hemisphere-flipped q, e(z) = (sin|z| z/|z|, cos|z|)) the step
        # q_next * q'^-1 = e(z_next) * e(z)^-1: no product with q* needed.
        z = self._z_of(q)
        zx, zy, zz = z
        nx, ny, nz = z + dt * self._zdot(z)
        tb = math.sqrt(zx * zx + zy * zy + zz * zz)
        ta = math.sqrt(nx * nx + ny * ny + nz * nz)
        kb = math.sin(tb) / tb if tb > 1e-8 else 1.0 - tb * tb / 6.0
        ka = math.sin(ta) / ta if ta > 1e-8 else 1.0 - ta * ta / 6.0
        bx, by, bz, bw = kb * zx, kb * zy, kb * zz, math.cos(tb)
        ax, ay, az, aw = ka * nx, ka * ny, ka * nz, math.cos(ta)
        # r = a * conj(b) = (bw a_v - aw b_v - a_v x b_v, aw bw + a_v . b_v)
        rx = bw * ax - aw * bx - (ay * bz - az * by)
        ry = bw * ay - aw * by - (az * bx - ax * bz)
        rz = bw * az - aw * bz - (ax * by - ay * bx)
        rw = aw * bw + ax * bx + ay * by + az * bz
        if rw < 0.0:
            rx, ry, rz, rw = -rx, -ry, -rz, -rw
        s = math.sqrt(rx * rx + ry * ry + rz * rz)
        # rotation angle / sin(angle / 2) -> 2 + s^2 / 3 near the identity
        k = 2.0 * math.atan2(s, rw) / s if s > 1e-8 else 2.0 + s * s / 3.0
        return np.array([rx, ry, rz]) * (k / dt)

    # ------------------------------------------------------------------ Lyapunov

    def lyapunov(self, q: npt.ArrayLike) -> float:
        """Lyapunov function V = z^T P z [rad^2] at the orientation q (4,) (x, y, z, w)."""
        z = self.chart_coordinates(q)
        return float(z @ self.P @ z)  # type: ignore[operator]

    def lyapunov_derivative(self, q: npt.ArrayLike) -> float:
        """Vdot = 2 z^T P zdot [rad^2/s] of the continuous-time DS at q (4,); < 0 unless q = q*."""
        z = self.chart_coordinates(q)
        return float(2.0 * z @ self.P @ self._zdot(z))  # type: ignore[operator]

    # ------------------------------------------------------------------ files

    def to_dict(self) -> dict:
        """Plain-list representation (YAML/JSON): mixture, A (K,3,3), attractor (xyzw),
        P (3,3), rate [1/s]."""
        return {
            "mixture": self.mixture.to_dict(),
            "A": self.A.tolist(),
            "attractor_xyzw": self.attractor.tolist(),
            "P": self.P.tolist(),  # type: ignore[union-attr]
            "rate": self.rate,
        }

    @classmethod
    def from_dict(cls, d: dict) -> QuaternionDs:
        """Inverse of :meth:`to_dict` (re-validates and re-checks the certificate)."""
        try:
            return cls(
                mixture=GaussianMixture.from_dict(d["mixture"]),
                A=np.asarray(d["A"], dtype=float),
                attractor=np.asarray(d["attractor_xyzw"], dtype=float),
                P=np.asarray(d["P"], dtype=float) if "P" in d else None,
                rate=float(d.get("rate", 0.0)),
            )
        except KeyError as exc:
            raise InvalidInputError(f"Orientation DS dictionary lacks key {exc}") from exc


# ---------------------------------------------------------------------------- fitting


def orientation_prior_samples(
    gamma: npt.ArrayLike,
    rate: float = DEFAULT_PRIOR_RATE,
    scale: float = DEFAULT_PRIOR_SCALE,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pseudo-samples of the rate prior (module docstring) for scheduling weights ``gamma``.

    Parameters
    ----------
    gamma : array-like, shape (N, K)
        Scheduling weights of the real samples (``N_k`` = column sums).
    rate : float
        Prior convergence rate [1/s], > 0.
    scale : float
        Chart spread [rad] the prior is worth per sample, >= 0 (0: no pseudo-samples).

    Returns
    -------
    Z : (3 K', 3) [rad], Zdot : (3 K', 3) [rad/s], G : (3 K', K)
        To be stacked under the real ``(z, zdot, gamma)``; K' = number of components with
        ``N_k > 0`` (none when ``scale == 0``).
    """
    return rate_prior_samples(gamma, rate, scale, 3)


def fit_quaternion_ds(
    quaternions: npt.ArrayLike,
    t: npt.ArrayLike,
    labels: npt.ArrayLike,
    *,
    attractor: npt.ArrayLike | None = None,
    eps: float = DEFAULT_EPS,
    max_norm: float = DEFAULT_MAX_NORM,
    cov_floor: float = DEFAULT_COV_FLOOR,
    prior_rate: float = DEFAULT_PRIOR_RATE,
    prior_scale: float = DEFAULT_PRIOR_SCALE,
    p_method: str = "gmm",
    rate: float = 0.0,
    trajectory_ids: npt.ArrayLike | None = None,
) -> QuaternionDs:
    """Learn the orientation DS from one or several demonstrations, with Gaussians from labels.

    Steps: chart coordinates ``z_n`` of the samples at the attractor (each sample flipped to
    the attractor's hemisphere, so antipodal sign flips in the data are harmless); chart
    velocities by finite differences of z(t) (:func:`numpy.gradient`, second order, non-uniform
    t); one Gaussian per label with prior = share of samples, mean and covariance of that
    component's z plus ``cov_floor * I``; P by ``p_method`` (module docstring, "Orientation
    P-QLF"); ``A_k`` by :func:`emp_core.ds.lmi.fit_lpv_matrices` (least squares on zdot with
    ``A_k^T P + P A_k <= -eps I - 2 rate P``, ``||T A_k T^-1||_F <= max_norm``), with the
    rate prior's pseudo-samples (module docstring); the LMIs are re-checked here.

    Parameters
    ----------
    quaternions : array-like, shape (N, 4)
        Demonstrated orientations (x, y, z, w), base frame, any signs; normalised. Several
        demonstrations are stacked (see ``trajectory_ids``).
    t : array-like, shape (N,)
        Time stamps [s], strictly increasing within each demonstration.
    labels : array-like of int, shape (N,)
        Component index per sample (e.g. from the position clustering); K = max + 1 and
        every component 0..K-1 must own at least one sample.
    attractor : array-like, shape (4,), optional
        Target orientation q* (x, y, z, w). Default: the last sample. Stored with w >= 0.
    eps : float
        Strict LMI margin [1/s], > 0 (default :data:`DEFAULT_EPS`).
    max_norm : float
        Bound on the Frobenius norm of each A_k [1/s], > 0 (default :data:`DEFAULT_MAX_NORM`);
        the LMI solver requires ``eps * sqrt(3) / 2 < max_norm``.
    cov_floor : float
        Variance [rad^2] added to every covariance, > 0 (default :data:`DEFAULT_COV_FLOOR`).
    prior_rate, prior_scale : float
        Rate prior [1/s] and its weight as a chart spread [rad] per sample (module
        docstring; defaults :data:`DEFAULT_PRIOR_RATE`, :data:`DEFAULT_PRIOR_SCALE`;
        ``prior_scale=0`` is the plain least-squares fit).
    p_method : {"gmm", "convex", "identity"}
        Orientation P-QLF (default "gmm"); "identity" is the paper's fixed ``V = z^T z``.
    rate : float
        Certified exponential rate [1/s] of ``|z|_P``, >= 0 (default 0: the margin eps
        only); :meth:`emp_core.ds.policy.Se3Policy.fit` chooses it from the demonstration.
    trajectory_ids : array-like of int, shape (N,), optional
        Demonstration of each sample when several are stacked (the samples of one are
        consecutive rows); the chart velocities and the jump check are per demonstration.
        Default: one demonstration. ``attractor`` then defaults to the last sample too.

    Returns
    -------
    QuaternionDs

    Raises
    ------
    InvalidInputError
        Bad shapes, non-finite values, zero quaternions, bad labels or parameters
        (including infeasible ``eps``/``max_norm``, raised by the LMI solver).
    DemonstrationError
        Non-increasing time stamps, fewer than 3 samples, or a chart jump larger than
        :data:`MAX_CHART_JUMP` between samples (the demonstration passes 180 deg away from the
        attractor, or has a glitch).
    OptimizationError
        The LMI solver failed (or its own LMI/norm check failed).
    CertificateError
        The fitted matrices do not satisfy ``max eig(A_k^T P + P A_k) <= -(1 - 1e-6) eps``.
    """
    Q = check_quaternions(quaternions, name="quaternions")
    n = Q.shape[0]
    tt = np.asarray(t, dtype=float)
    if tt.shape != (n,):
        raise InvalidInputError(f"Expected t with shape ({n},), got array with shape {tt.shape}")
    if not np.all(np.isfinite(tt)):
        raise InvalidInputError("Expected finite time stamps t")
    if n < 3:
        raise DemonstrationError(f"Expected at least 3 samples, got {n}")
    runs = _trajectory_runs(trajectory_ids, n)
    for a, b in runs:
        if b - a < 3:
            raise DemonstrationError(f"Expected at least 3 samples per demonstration, got {b - a}")
        if np.any(np.diff(tt[a:b]) <= 0.0):
            i = a + int(np.argmax(np.diff(tt[a:b]) <= 0.0))
            raise DemonstrationError(
                f"Time stamps must be strictly increasing (violated at sample {i + 1})"
            )
    lab_raw = np.asarray(labels)
    if lab_raw.shape != (n,):
        raise InvalidInputError(
            f"Expected labels with shape ({n},), got array with shape {lab_raw.shape}"
        )
    if not np.issubdtype(lab_raw.dtype, np.integer):
        if not (
            np.all(np.isfinite(lab_raw.astype(float))) and np.all(lab_raw == np.round(lab_raw))
        ):
            raise InvalidInputError("Expected integer component labels")
    lab = lab_raw.astype(int)
    if np.any(lab < 0):
        raise InvalidInputError("Expected non-negative component labels")
    K = int(lab.max()) + 1
    counts = np.bincount(lab, minlength=K)
    if np.any(counts == 0):
        empty = np.flatnonzero(counts == 0).tolist()
        raise InvalidInputError(f"Every component 0..{K - 1} needs samples; empty: {empty}")
    for nm, val in (("eps", eps), ("max_norm", max_norm), ("cov_floor", cov_floor)):
        if not np.isfinite(float(val)) or float(val) <= 0.0:
            raise InvalidInputError(f"Expected {nm} > 0, got {val}")
    if p_method not in ORIENTATION_P_METHODS:
        raise InvalidInputError(f"Expected p_method in {ORIENTATION_P_METHODS}, got {p_method!r}")
    rate_f = _check_rate(rate)

    if attractor is None:
        q_att = Q[-1].copy()
    else:
        q_att = check_quaternion(attractor, name="attractor quaternion")
    if q_att[3] < 0.0:
        q_att = -q_att

    Z = chart_from_quaternions_impl(q_att, Q)
    jumps = np.linalg.norm(np.diff(Z, axis=0), axis=1)
    for _, b in runs[:-1]:
        jumps[b - 1] = 0.0  # between two demonstrations
    if np.max(jumps) > MAX_CHART_JUMP:
        i = int(np.argmax(jumps))
        raise DemonstrationError(
            f"Orientation jumps by {jumps[i]:.3g} rad in the chart between samples {i} and {i + 1} "
            "(the demonstration passes 180 deg away from the attractor, or has a glitch)"
        )
    if len(runs) == 1:
        Zdot = np.gradient(Z, tt, axis=0)
    else:
        Zdot = np.vstack([np.gradient(Z[a:b], tt[a:b], axis=0) for a, b in runs])

    priors = counts / n
    means = np.stack([Z[lab == k].mean(axis=0) for k in range(K)])
    covs = np.empty((K, 3, 3))
    for k in range(K):
        D = Z[lab == k] - means[k]
        covs[k] = D.T @ D / max(counts[k], 1) + float(cov_floor) * np.eye(3)
    mixture = GaussianMixture(priors=priors, means=means, covariances=covs)
    gamma = mixture.posterior(Z)
    Zp, Zdp, Gp = orientation_prior_samples(gamma, prior_rate, prior_scale)
    P = _orientation_p(Z, Zdot, means, lab, p_method)

    A = np.asarray(
        fit_lpv_matrices(
            np.vstack([Z, Zp]), np.vstack([Zdot, Zdp]), np.vstack([gamma, Gp]), P,
            eps=eps, max_norm=max_norm, rate=rate_f,
        ),
        dtype=float,
    )
    if A.shape != (K, 3, 3) or not np.all(np.isfinite(A)):
        raise OptimizationError("Orientation LMI fit returned non-finite or mis-shaped matrices")
    lmi = lmi_max_eigenvalues(A, P)
    limit = -(1.0 - LMI_CHECK_RTOL) * float(eps)
    if np.any(lmi > limit):
        bad = np.flatnonzero(lmi > limit).tolist()
        raise CertificateError(
            f"Fitted orientation matrices violate A_k^T P + P A_k <= -eps I (eps={eps}) for "
            f"k = {bad}: max eigenvalues {lmi[bad]}"
        )
    return QuaternionDs(mixture=mixture, A=A, attractor=q_att, P=P, rate=rate_f)


def _trajectory_runs(trajectory_ids: npt.ArrayLike | None, n: int) -> list[tuple[int, int]]:
    """``(first, stop)`` rows of each demonstration (InvalidInputError on bad ids)."""
    if trajectory_ids is None:
        return [(0, n)]
    tid = np.asarray(trajectory_ids)
    if tid.shape != (n,) or not np.issubdtype(tid.dtype, np.integer):
        raise InvalidInputError(f"Expected integer trajectory_ids with shape ({n},)")
    cuts = np.flatnonzero(np.diff(tid) != 0) + 1
    if len(np.unique(tid)) != cuts.size + 1:
        raise InvalidInputError("Expected the samples of each trajectory to be consecutive rows")
    edges = [0, *cuts.tolist(), n]
    return list(zip(edges[:-1], edges[1:], strict=True))


def _orientation_p(
    Z: NDArray[np.float64],
    Zdot: NDArray[np.float64],
    means: NDArray[np.float64],
    labels: NDArray[np.int64],
    p_method: str,
) -> NDArray[np.float64]:
    """Orientation P-QLF (module docstring): (3, 3) P for chart samples ``Z``, ``Zdot``.

    ``"gmm"``: :func:`emp_core.ds.lyapunov.fit_p_gmm` on the component means ``means`` (K, 3)
    and the mean chart velocity of the samples of each label; ``"convex"``:
    :func:`emp_core.ds.lyapunov.fit_p_convex` on all samples; ``"identity"``: ``I`` (the
    paper's fixed V, also used when the demonstration does not rotate, so that P is
    undetermined). Unchecked (internal): finite arrays, labels in 0..K-1, each owned.
    """
    if p_method == "identity":
        return np.eye(3)

    try:
        if p_method == "convex":
            return np.asarray(fit_p_convex(Z, Zdot), dtype=float)
        K = means.shape[0]
        avg = np.zeros((K, Z.shape[0]))
        avg[labels, np.arange(Z.shape[0])] = 1.0
        mean_zdot = (avg @ Zdot) / avg.sum(axis=1, keepdims=True)
        return np.asarray(fit_p_gmm(means, mean_zdot), dtype=float)
    except InvalidInputError as exc:
        if "undetermined" not in str(exc):
            raise
        # the demonstration does not rotate (no chart velocity away from q*): nothing to
        # learn P from, the fixed V
        return np.eye(3)


# ---------------------------------------------------------------------------- rollout


def rollout_orientation(
    ds: QuaternionDs, q0: npt.ArrayLike, dt: float, n_steps: int
) -> NDArray[np.float64]:
    """Integrate the commanded world-frame angular velocity as the robot would.

    ``q_{k+1} = exp(omega_k dt) * q_k`` with ``omega_k = ds.angular_velocity(q_k, dt)``
    (left multiplication: omega in the base frame).

    Parameters
    ----------
    ds : QuaternionDs
    q0 : array-like, shape (4,)
        Initial orientation (x, y, z, w), normalised.
    dt : float
        Time step [s], > 0.
    n_steps : int
        Number of steps, >= 0.

    Returns
    -------
    Q : ndarray, shape (n_steps + 1, 4)
        Orientations (x, y, z, w), starting with q0 (normalised), sign-continuous.
    """
    q = check_quaternion(q0, name="initial quaternion q0")
    dtf = _check_dt(dt)
    if int(n_steps) != n_steps or n_steps < 0:
        raise InvalidInputError(f"Expected a non-negative integer n_steps, got {n_steps}")
    out = np.empty((int(n_steps) + 1, 4))
    out[0] = q
    for k in range(int(n_steps)):
        omega = ds.angular_velocity_impl(q, dtf)
        q = quat_multiply(quaternion_from_rotvec(omega * dtf), q)
        q /= np.linalg.norm(q)
        out[k + 1] = q
    return out

"""Rigid-body model of the FR3 arm (pinocchio), ROS-free.

Loads the same URDF as the simulator (:func:`emp_core.robot.fr3.default_urdf_path`), locks the two
finger joints at the opening the simulator holds them at, and exposes what the impedance
controller needs, all in the base frame ``fr3_link0`` (URDF ``panda_link0``) at the TCP
frame ``panda_hand_tcp`` (ROS name ``fr3_hand_tcp``):

* forward kinematics ``tcp2base`` (4, 4) and the pose (7,) = (x, y, z, qx, qy, qz, qw),
* the TCP frame Jacobian (6, 7) in ``LOCAL_WORLD_ALIGNED``: rows (v_x, v_y, v_z, w_x, w_y, w_z),
  linear velocity of the TCP origin and angular velocity, both expressed in the base frame,
* gravity torque g(q), nonlinear effects C(q, dq) dq + g(q), mass matrix M(q), inverse dynamics.

Joint vectors are (7,) in URDF order ``panda_joint1..7`` (= ``fr3_joint1..7``), [rad], [rad/s],
[rad/s^2]; torques [N m]. The checked public methods validate their input; the control loop calls
:meth:`RobotModel.terms_unchecked` or :meth:`RobotModel.tick_terms`, which skip the checks.

Those two compute their terms with one compiled function (:mod:`emp_core.robot.dynamics_kernel`,
numba) when it is available, handles the model (7 revolute joints in a chain) and agrees with
pinocchio at a few states checked at construction; otherwise, or with ``compiled=False``, with
pinocchio, the reference (``tests/test_dynamics_kernel.py`` keeps both equal to ~1e-13).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import pose_from_transform

from . import dynamics_kernel as _dyn
from .fr3 import FINGER_JOINT_NAMES, URDF_JOINT_NAMES, URDF_TCP_FRAME, default_urdf_path

__all__ = ["DEFAULT_FINGER_POSITION", "DynamicsTerms", "RobotModel"]

#: Opening of each finger [m] the model assumes when nobody says otherwise (fully open).
DEFAULT_FINGER_POSITION = 0.04
_N_ARM = 7


@dataclass(frozen=True)
class DynamicsTerms:
    """Everything one controller tick needs, evaluated at one (q, dq).

    Attributes
    ----------
    tcp_position : ndarray, shape (3,)
        TCP position in the base frame [m].
    tcp_quaternion : ndarray, shape (4,)
        TCP orientation in the base frame, (x, y, z, w), w >= 0.
    jacobian : ndarray, shape (6, 7)
        TCP frame Jacobian, ``LOCAL_WORLD_ALIGNED`` (linear rows first), base-frame axes.
    nonlinear : ndarray, shape (7,)
        C(q, dq) dq + g(q) [N m].
    gravity : ndarray, shape (7,)
        g(q) [N m].
    mass : ndarray, shape (7, 7), or None
        Joint-space mass matrix M(q) [kg m^2], symmetric positive definite (None from
        ``terms_unchecked(..., mass=False)``: the controller's tick needs only M^-1).
    mass_inverse : ndarray, shape (7, 7)
        M(q)^-1, symmetric.
    """

    tcp_position: NDArray[np.float64]
    tcp_quaternion: NDArray[np.float64]
    jacobian: NDArray[np.float64]
    nonlinear: NDArray[np.float64]
    gravity: NDArray[np.float64]
    mass: NDArray[np.float64] | None
    mass_inverse: NDArray[np.float64]


class RobotModel:
    """Pinocchio model of the 7-joint arm with the fingers locked.

    Parameters
    ----------
    urdf_path : str or Path, optional
        URDF file; default :func:`emp_core.robot.fr3.default_urdf_path` (the simulator's URDF).
    finger_position : float
        Opening of each finger joint [m] at which the fingers are locked, in [0, 0.04]. Must be the
        value the simulator (or real gripper) holds them at, or gravity compensation is biased.
    tcp_frame : str
        URDF frame used as TCP (default ``panda_hand_tcp``).
    compiled : bool
        Use the compiled terms (:mod:`emp_core.robot.dynamics_kernel`) on the hot path when
        possible (:attr:`compiled` says whether they are used).

    Raises
    ------
    InvalidInputError
        Missing URDF, unknown TCP frame, finger opening out of range, or a URDF without the
        expected arm joints.
    """

    def __init__(
        self,
        urdf_path: str | Path | None = None,
        *,
        finger_position: float = DEFAULT_FINGER_POSITION,
        tcp_frame: str = URDF_TCP_FRAME,
        compiled: bool = True,
    ) -> None:
        import pinocchio as pin

        self._pin = pin
        path = Path(urdf_path) if urdf_path else default_urdf_path()
        if not path.is_file():
            raise InvalidInputError(f"URDF not found: {path}")
        finger_position = float(finger_position)
        if not (np.isfinite(finger_position) and 0.0 <= finger_position <= 0.04):
            raise InvalidInputError(
                f"Expected finger_position in [0, 0.04] m, got {finger_position}"
            )
        full = pin.buildModelFromUrdf(str(path))
        names = list(full.names)
        missing = [n for n in URDF_JOINT_NAMES if n not in names]
        if missing:
            raise InvalidInputError(f"URDF {path} lacks arm joints {missing}")
        lock_ids = [full.getJointId(n) for n in FINGER_JOINT_NAMES if n in names]
        q_ref = pin.neutral(full)
        for jid in lock_ids:
            q_ref[full.joints[jid].idx_q] = finger_position
        model = pin.buildReducedModel(full, lock_ids, q_ref) if lock_ids else full
        if model.nq != _N_ARM or model.nv != _N_ARM:
            raise InvalidInputError(
                f"Expected a 7-joint arm after locking fingers, got nq={model.nq}"
            )
        if [model.names[i] for i in range(1, model.njoints)] != list(URDF_JOINT_NAMES):
            raise InvalidInputError(f"Unexpected joint order {list(model.names)[1:]}")
        if not model.existFrame(tcp_frame):
            raise InvalidInputError(f"URDF {path} has no frame {tcp_frame!r}")
        self._model = model
        self._data = model.createData()
        self._tcp_id = model.getFrameId(tcp_frame)
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        # Older pinocchio releases fill only the upper triangle of M^-1; check once.
        probe = np.array(pin.computeMinverse(model, self._data, pin.neutral(model)))
        self._minv_upper_only = not np.allclose(probe, probe.T)
        self.urdf_path = path
        self.finger_position = finger_position
        self.tcp_frame = tcp_frame
        self.q_lower = np.array(model.lowerPositionLimit, dtype=float)
        self.q_upper = np.array(model.upperPositionLimit, dtype=float)
        self.q_lower.setflags(write=False)
        self.q_upper.setflags(write=False)
        #: whether the hot path runs the compiled kernel (else pinocchio)
        self.compiled = False
        self._kernel_args: tuple[NDArray[np.float64], NDArray[np.float64]] = (
            np.empty((7, 29)), np.empty(16))
        if compiled and _dyn.AVAILABLE:
            self._enable_kernel()

    def _enable_kernel(self) -> None:
        """Use the compiled terms if the kernel handles this model and agrees with pinocchio
        (to 1e-9 of each term's size at a few states in and beyond the joint limits); else
        warn and keep pinocchio."""
        import warnings

        try:
            self._kernel_args = _dyn.chain_parameters(self._model, self._tcp_id).packed()
            _dyn.warm_up()
            self.compiled = True
            rng = np.random.default_rng(0)
            for _ in range(8):
                q = rng.uniform(self.q_lower - 0.5, self.q_upper + 0.5)
                dq = rng.uniform(-3.0, 3.0, _N_ARM)
                got = self.tick_terms(q, dq)
                self.compiled = False
                ref = self.tick_terms(q, dq)
                self.compiled = True
                for a, b in zip(got, ref, strict=True):
                    if not np.abs(a - b).max() <= 1e-9 * max(np.abs(b).max(), 1.0):
                        raise InvalidInputError(f"compiled terms differ from pinocchio at q={q}")
        except Exception as exc:  # noqa: BLE001 - any failure: pinocchio, and say so
            self.compiled = False
            warnings.warn(
                f"robot model: compiled dynamics off ({type(exc).__name__}: {exc}); "
                "using pinocchio",
                RuntimeWarning,
                stacklevel=3,
            )

    @property
    def kernel_parameters(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(chain (7, 29), tcp (16,)): the arm as :mod:`emp_core.robot.dynamics_kernel` takes
        it (meaningful while :attr:`compiled`)."""
        return self._kernel_args

    @property
    def nq(self) -> int:
        """Number of arm joints (7)."""
        return _N_ARM

    # ------------------------------------------------------------------ checked API
    def tcp2base(self, q: npt.ArrayLike) -> NDArray[np.float64]:
        """TCP pose in the base frame, (4, 4) homogeneous transform [m], for joints q (7,) [rad]."""
        qa = self._check(q, "q")
        pin = self._pin
        pin.framesForwardKinematics(self._model, self._data, qa)
        return np.array(self._data.oMf[self._tcp_id].homogeneous)

    def tcp_pose(self, q: npt.ArrayLike) -> NDArray[np.float64]:
        """TCP pose (7,) = (x, y, z, qx, qy, qz, qw) in the base frame, quaternion w >= 0."""
        return pose_from_transform(self.tcp2base(q))

    def jacobian(self, q: npt.ArrayLike) -> NDArray[np.float64]:
        """TCP Jacobian (6, 7), ``LOCAL_WORLD_ALIGNED``: [v; w] = J dq, base-frame axes."""
        qa = self._check(q, "q")
        pin = self._pin
        return np.array(
            pin.computeFrameJacobian(self._model, self._data, qa, self._tcp_id, self._lwa)
        )

    def tcp_twist(self, q: npt.ArrayLike, dq: npt.ArrayLike) -> NDArray[np.float64]:
        """TCP twist (6,) = (v [m/s], w [rad/s]) in the base frame for joint velocities dq (7,)."""
        return self.jacobian(q) @ self._check(dq, "dq")

    def gravity(self, q: npt.ArrayLike) -> NDArray[np.float64]:
        """Gravity torque g(q) (7,) [N m] (the torque that holds the arm still)."""
        qa = self._check(q, "q")
        return np.array(self._pin.computeGeneralizedGravity(self._model, self._data, qa))

    def nonlinear_effects(self, q: npt.ArrayLike, dq: npt.ArrayLike) -> NDArray[np.float64]:
        """C(q, dq) dq + g(q) (7,) [N m]."""
        qa, va = self._check(q, "q"), self._check(dq, "dq")
        return np.array(self._pin.nonLinearEffects(self._model, self._data, qa, va))

    def coriolis_torque(self, q: npt.ArrayLike, dq: npt.ArrayLike) -> NDArray[np.float64]:
        """Coriolis and centrifugal torque C(q, dq) dq (7,) [N m]."""
        return self.nonlinear_effects(q, dq) - self.gravity(q)

    def mass_matrix(self, q: npt.ArrayLike) -> NDArray[np.float64]:
        """Joint-space mass matrix M(q) (7, 7) [kg m^2], symmetric."""
        qa = self._check(q, "q")
        M = np.array(self._pin.crba(self._model, self._data, qa))
        return np.triu(M) + np.triu(M, 1).T

    def inverse_dynamics(
        self, q: npt.ArrayLike, dq: npt.ArrayLike, ddq: npt.ArrayLike
    ) -> NDArray[np.float64]:
        """Joint torque (7,) [N m] producing acceleration ddq (7,) at (q, dq) (RNEA)."""
        qa, va, aa = self._check(q, "q"), self._check(dq, "dq"), self._check(ddq, "ddq")
        return np.array(self._pin.rnea(self._model, self._data, qa, va, aa))

    def terms(self, q: npt.ArrayLike, dq: npt.ArrayLike) -> DynamicsTerms:
        """All controller terms at (q, dq), checked; see :class:`DynamicsTerms`."""
        return self.terms_unchecked(self._check(q, "q"), self._check(dq, "dq"))

    # ------------------------------------------------------------------ hot path
    def terms_unchecked(
        self, q: NDArray[np.float64], dq: NDArray[np.float64], *, mass: bool = True
    ) -> DynamicsTerms:
        """Like :meth:`terms` without input checks: q, dq must be finite float64 arrays (7,).

        The returned arrays are new arrays (pinocchio returns copies of M, M^-1, n, g and the
        Jacobian; the TCP pose, a view into pinocchio's data, is copied here). ``mass=False``
        skips M (its ``crba``; ``mass`` is then None): M^-1 has its own algorithm.
        """
        if self.compiled:
            pose, J, nle, g, Minv = self.tick_terms(q, dq)
            M = None
            if mass:
                M = self._pin.crba(self._model, self._data, q)
                M = np.triu(M) + np.triu(M, 1).T
            return DynamicsTerms(pose[:3], pose[3:], J, nle, g, M, Minv)
        return self._terms_pinocchio(q, dq, mass)

    def tick_terms(
        self, q: NDArray[np.float64], dq: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], ...]:
        """(pose (7,), J (6, 7), n (7,), g (7,), M^-1 (7, 7)) at (q, dq), new arrays, unchecked.

        The terms of :class:`DynamicsTerms` without building it (the controller's tick): pose =
        TCP (x, y, z, qx, qy, qz, qw) in the base frame [m], w >= 0; the rest as there. q, dq
        must be finite float64 arrays (7,) [rad], [rad/s].
        """
        if self.compiled:
            pose, J, nle, g, Minv = (np.empty(7), np.empty((6, 7)), np.empty(7), np.empty(7),
                                     np.empty((7, 7)))  # fmt: skip
            chain, tcp = self._kernel_args
            if _dyn.arm_terms(q, dq, chain, tcp, pose, J, nle, g, Minv):
                return pose, J, nle, g, Minv
        t = self._terms_pinocchio(q, dq, False)
        return (np.concatenate((t.tcp_position, t.tcp_quaternion)), t.jacobian, t.nonlinear,
                t.gravity, t.mass_inverse)  # fmt: skip

    def _terms_pinocchio(self, q, dq, mass: bool) -> DynamicsTerms:
        """:meth:`terms_unchecked` by pinocchio (the reference of the compiled kernel)."""
        pin, model, data = self._pin, self._model, self._data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, self._tcp_id)
        J = pin.getFrameJacobian(model, data, self._tcp_id, self._lwa)
        oMf = data.oMf[self._tcp_id]
        position = oMf.translation.copy()
        quat = _quaternion_from_rotation(oMf.rotation.tolist())
        nle = pin.nonLinearEffects(model, data, q, dq)
        g = pin.computeGeneralizedGravity(model, data, q)
        M = pin.crba(model, data, q) if mass else None
        Minv = pin.computeMinverse(model, data, q)
        if self._minv_upper_only:
            Minv = np.triu(Minv) + np.triu(Minv, 1).T
        return DynamicsTerms(position, quat, J, nle, g, M, Minv)

    def gravity_unchecked(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """g(q) without input checks (fallback path of the controller)."""
        return np.array(self._pin.computeGeneralizedGravity(self._model, self._data, q))

    @staticmethod
    def _check(x: npt.ArrayLike, name: str) -> NDArray[np.float64]:
        arr = np.array(x, dtype=float)
        if arr.shape != (_N_ARM,):
            raise InvalidInputError(
                f"Expected {name} with shape (7,), got array with shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError(f"Expected a finite {name}, got {arr}")
        return arr


def _quaternion_from_rotation(R: list[list[float]]) -> NDArray[np.float64]:
    """(x, y, z, w), w >= 0, of a rotation matrix given as nested lists (Shepperd's method).

    Hot-path twin of :func:`emp_core.geometry.rotations.quaternion_from_matrix` (which first projects
    onto SO(3) with an SVD): plain float arithmetic on an already orthonormal matrix.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        s = 2.0 * math.sqrt(1.0 + tr)
        x, y, z, w = (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s
    elif r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        x, y, z, w = 0.25 * s, (r01 + r10) / s, (r02 + r20) / s, (r21 - r12) / s
    elif r11 >= r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        x, y, z, w = (r01 + r10) / s, 0.25 * s, (r12 + r21) / s, (r02 - r20) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        x, y, z, w = (r02 + r20) / s, (r12 + r21) / s, 0.25 * s, (r10 - r01) / s
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if w < 0.0:
        n = -n
    return np.array([x / n, y / n, z / n, w / n])

"""PyBullet FR3 stand-in: a torque-controlled arm, a position-controlled gripper, a scene.

ROS-free. One :class:`FrankaSim` owns one PyBullet ``DIRECT`` client (explicit client id,
no GUI, real-time simulation off, fixed time step). The world frame of the client is the
robot base frame ``fr3_link0``. Units: [rad], [rad/s], [N m], [m], [N], [s].

Model: the Panda URDF of example-robot-data (FR3 stand-in, see :mod:`emp_core.robot.fr3`), or any
URDF with ``panda_joint1..7`` or ``fr3_joint1..7``, finger joints ``*_finger_joint1/2`` and a
TCP link ``*_hand_tcp``. It is loaded with a fixed base and ``URDF_USE_INERTIA_FROM_FILE``
(so PyBullet's dynamics are the URDF's, the model the controllers use). The joint
position limits are the URDF's (PyBullet enforces them as constraints). Link damping is set
to 0 (PyBullet's default of 0.04 is not in the URDF and no model-based controller knows it).

Arm: ``TORQUE_CONTROL`` after the default velocity motors are disabled. Commands are
checked: finite commands are clamped to the FR3 limits ``TAU_MAX`` (counted); wrong length
and non-finite commands are rejected (counted) and switch the arm to the *brake* at once, so
a rejected command never leaves an earlier (e.g. saturated) torque in force. The measured
effort is the applied torque: the (clamped) command, or the brake torque while braking.

Brake (what libfranka does when a control loop stops: hold the arm, don't drop it): while
braking, the torque is recomputed before every physics step as

    tau = clip(g(q) - D dq, -tau_max, tau_max)

with g(q) the gravity torque of PyBullet's inverse dynamics at the current configuration
(zero velocity and acceleration, the fingers where they are; the URDF is loaded with its
inertia, so this is the model a gravity-compensating controller uses) and D =
``brake_damping`` (7,) [N m s/rad] diagonal. The brake is engaged by :meth:`FrankaSim.brake`,
by a rejected command, and -- with ``command_timeout_s`` set -- by a command timeout: a physics
step that starts ``command_timeout_s`` or more of simulated time after the last valid command
brakes. The next valid command releases it. The damping acts explicitly (semi-implicit Euler
of the physics step): it is stable while ``dt * max eig(M(q)^-1 D) < 2``, which the default
:data:`~sim.torque.BRAKE_DAMPING` (10, 10, 10, 10, 3, 3, 1) keeps at 1 kHz. Without
``command_timeout_s`` (the default) nothing brakes on its own, so an in-process harness that
commands every control period is unaffected.

Motor inertia (``joint_armature``, default 0 = off): the reflected inertia A (7,) [kg m^2] of
each joint's motor and gear, which the URDF does not model. The arm then moves as
``(M(q) + diag(A)) qdd = tau - h(q, dq)`` (h: Coriolis, centrifugal and gravity terms;
tau: the applied command): before every physics step the torque handed to PyBullet is
``h + M (M + diag(A))^-1 (tau - h)`` (PyBullet's mass matrix and inverse dynamics at the
current state). External wrenches and contacts still act on the links alone (an
approximation). Why: with the URDF's bare wrist a joint impedance controller that answers a
few steps late goes unstable; the real arm's motors reflect ~0.1 kg m^2 (MuJoCo Menagerie's
Panda), which tolerates that delay. The measured effort stays the applied command tau (the motor torque).

Gripper: the two fingers are position-controlled to half the commanded width each, with a
force limit; the width is the sum of the two finger positions, in [0, 0.08] m.

External wrench: a (6,) wrench (force [N], torque [N m]) in ``fr3_link0``, applied at the
TCP origin during each following step until cleared or until its duration ends.

Tags and the demonstration gripper (scene keys ``tags`` and ``demo_gripper``): objects named
like the tag bodies of the scene's tag config carry textured tag plates (plus the config's
base reference tag cube, a static box); a scene with a ``demo_gripper`` gets the visual-only
tagged handheld gripper of :mod:`sim.demo_gripper`, placed with :meth:`FrankaSim.set_demo_gripper`.
An object held with :meth:`FrankaSim.hold_object` is carried kinematically with the gripper's
TCP (teleported at every :meth:`FrankaSim.set_demo_gripper`) until :meth:`FrankaSim.release_object`.

The torque interface's codes and counters are in :mod:`sim.torque`, the camera matrices in
:mod:`sim.camera` (both re-exported here), the object bodies in :mod:`sim.scene_bodies`, the URDF
lookup in :mod:`sim.urdf_joints`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.poses import compose_poses
from emp_core.geometry.rotations import check_pose
from emp_core.robot.fr3 import Q_HOME, TAU_MAX, default_urdf_path

from .camera import opengl_projection_matrix, opengl_view_matrix
from .scene_bodies import create_object_body
from .scene_model import Scene, empty_scene
from .torque import BRAKE_DAMPING, BrakeCounters, TorqueCheck, TorqueCounters
from .urdf_joints import find_arm_joints

__all__ = [
    "FrankaSim",
    "TorqueCheck",
    "TorqueCounters",
    "BrakeCounters",
    "BRAKE_DAMPING",
    "GRIPPER_WIDTH_MAX",
    "opengl_view_matrix",
    "opengl_projection_matrix",
]

GRIPPER_WIDTH_MAX = 0.08  # [m] Franka Hand


def _per_joint(value: npt.ArrayLike, name: str, unit: str) -> NDArray[np.float64]:
    """A read-only (7,) array of finite values >= 0 from a scalar or 7 values [``unit``]."""
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(7, float(arr))
    if arr.shape != (7,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InvalidInputError(
            f"Expected {name} with shape (7,) (or a scalar), finite and >= 0 [{unit}], "
            f"got {value!r}"
        )
    arr.setflags(write=False)
    return arr


class FrankaSim:
    """A PyBullet FR3 stand-in with a scene, stepped explicitly at a fixed rate.

    Parameters
    ----------
    scene : Scene, optional
        Table, objects, camera (default: an empty scene, no table).
    urdf_path : path, optional
        Robot URDF (default :func:`emp_core.robot.fr3.default_urdf_path`).
    step_hz : float
        Physics rate [Hz]; the time step is ``1 / step_hz`` (rounded to whole nanoseconds).
    q_init : (7,) array-like, optional
        Initial arm joint positions [rad] (default ``Q_HOME``); must lie within the URDF limits.
    gripper_width : float
        Initial and commanded gripper width [m], in [0, 0.08].
    gripper_force : float
        Force limit of each finger's position motor [N].
    tau_max : (7,) array-like, optional
        Torque limits [N m] (default FR3 ``TAU_MAX``).
    brake_damping : (7,) array-like or float, optional
        Joint damping of the brake [N m s/rad], >= 0 (default :data:`BRAKE_DAMPING`).
    command_timeout_s : float, optional
        Brake when no valid torque command came for this long [s of simulated time], > 0;
        None (default): never brake on a timeout.
    joint_armature : (7,) array-like or float, optional
        Reflected motor inertia of each joint [kg m^2], >= 0 (default None: 0, off).

    Notes
    -----
    The arm starts at rest at ``q_init`` with zero torque command, not braking (call
    :meth:`brake` to start braked). Nothing happens until :meth:`step` is called.
    """

    def __init__(
        self,
        scene: Scene | None = None,
        *,
        urdf_path: str | Path | None = None,
        step_hz: float = 1000.0,
        q_init: npt.ArrayLike | None = None,
        gripper_width: float = GRIPPER_WIDTH_MAX,
        gripper_force: float = 70.0,
        tau_max: npt.ArrayLike | None = None,
        brake_damping: npt.ArrayLike | None = None,
        command_timeout_s: float | None = None,
        joint_armature: npt.ArrayLike | None = None,
    ) -> None:
        import pybullet as pb

        self._pb = pb
        if not (
            isinstance(step_hz, int | float)
            and math.isfinite(step_hz)
            and 10.0 <= step_hz <= 100000.0
        ):
            raise InvalidInputError(f"Expected step_hz in [10, 100000] Hz, got {step_hz!r}")
        self.step_ns = int(round(1e9 / float(step_hz)))
        self.dt = self.step_ns * 1e-9
        self.scene = scene if scene is not None else empty_scene()
        if not isinstance(self.scene, Scene):
            raise InvalidInputError(f"Expected a Scene, got {type(scene).__name__}")
        self.tau_max = np.array(TAU_MAX if tau_max is None else tau_max, dtype=float)
        if (
            self.tau_max.shape != (7,)
            or not np.all(np.isfinite(self.tau_max))
            or np.any(self.tau_max <= 0)
        ):
            raise InvalidInputError(
                f"Expected tau_max with shape (7,), positive and finite, got {tau_max!r}"
            )
        self.tau_max.setflags(write=False)
        self.brake_damping = _per_joint(
            BRAKE_DAMPING if brake_damping is None else brake_damping,
            "brake_damping",
            "N m s/rad",
        )
        armature = _per_joint(
            0.0 if joint_armature is None else joint_armature, "joint_armature", "kg m^2"
        )
        self.joint_armature = armature
        self._armature = np.diag(armature) if np.any(armature > 0) else None
        if self._armature is not None:
            from scipy.linalg.lapack import dposv

            self._dposv = dposv
        if command_timeout_s is None:
            self._timeout_steps = 0
        elif (
            isinstance(command_timeout_s, bool)
            or not isinstance(command_timeout_s, int | float)
            or not math.isfinite(command_timeout_s)
            or command_timeout_s <= 0
        ):
            raise InvalidInputError(
                f"Expected command_timeout_s > 0 [s] or None, got {command_timeout_s!r}"
            )
        else:
            self._timeout_steps = max(1, int(math.ceil(command_timeout_s / self.dt - 1e-9)))
        self.command_timeout_s = command_timeout_s
        q0 = np.array(Q_HOME if q_init is None else q_init, dtype=float)
        if q0.shape != (7,) or not np.all(np.isfinite(q0)):
            raise InvalidInputError(f"Expected q_init with shape (7,) and finite, got {q_init!r}")
        self._check_gripper_width(gripper_width)
        if not (
            isinstance(gripper_force, int | float)
            and math.isfinite(gripper_force)
            and gripper_force > 0
        ):
            raise InvalidInputError(f"Expected a positive gripper_force [N], got {gripper_force!r}")
        self.urdf_path = Path(urdf_path) if urdf_path else default_urdf_path()
        if not self.urdf_path.is_file():
            raise InvalidInputError(f"URDF not found: {self.urdf_path}")

        self.client = pb.connect(pb.DIRECT)
        if self.client < 0:
            raise RuntimeError("PyBullet: could not create a DIRECT client")
        self._closed = False
        try:
            self._build(q0, float(gripper_width), float(gripper_force))
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ construction
    def _build(self, q0: NDArray[np.float64], width: float, gripper_force: float) -> None:
        pb, c = self._pb, self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSubSteps=0, physicsClientId=c)
        pb.setRealTimeSimulation(0, physicsClientId=c)
        pb.setGravity(*self.scene.gravity.tolist(), physicsClientId=c)
        self.robot = pb.loadURDF(
            str(self.urdf_path),
            useFixedBase=True,
            flags=pb.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=c,
        )
        found = find_arm_joints(c, self.robot, self.urdf_path)
        self.urdf_joint_names = found.urdf_joint_names
        self.arm_joints = list(found.arm)
        self.finger_joints = list(found.fingers)
        self.tcp_link = tcp = found.tcp_link
        ls = pb.getLinkState(self.robot, tcp, physicsClientId=c)
        self._tcp_inertial_inv = pb.invertTransform(ls[2], ls[3])
        self._tcp_inertial_is_identity = bool(
            np.allclose(ls[2], 0.0, atol=1e-12) and np.allclose(ls[3], [0, 0, 0, 1], atol=1e-12)
        )
        self.q_lower = found.q_lower.copy()
        self.q_upper = found.q_upper.copy()
        if np.any(q0 < self.q_lower) or np.any(q0 > self.q_upper):
            raise InvalidInputError(
                f"q_init {np.round(q0, 4).tolist()} is outside the URDF limits "
                f"[{np.round(self.q_lower, 4).tolist()}, {np.round(self.q_upper, 4).tolist()}]"
            )
        self.dof_joints = list(found.dof)
        for link in range(-1, pb.getNumJoints(self.robot, physicsClientId=c)):
            pb.changeDynamics(
                self.robot, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=c
            )
        for j, q in zip(self.arm_joints, q0, strict=True):
            pb.resetJointState(self.robot, j, float(q), 0.0, physicsClientId=c)
        for j in self.finger_joints:
            pb.resetJointState(self.robot, j, width / 2.0, 0.0, physicsClientId=c)
        # Default velocity motors off, or the arm stays braked under torque control.
        pb.setJointMotorControlArray(
            self.robot, self.arm_joints, pb.VELOCITY_CONTROL, forces=[0.0] * 7, physicsClientId=c
        )
        self._gripper_force = gripper_force
        self.set_gripper_width(width)

        self._tau = np.zeros(7)  # applied (clamped) torque [N m]
        self._tau_list = [0.0] * 7
        self._clip_buf = np.zeros(7)
        self._n_commands = 0
        self._n_clamped = 0
        self._n_rejected_length = 0
        self._n_rejected_nonfinite = 0
        self._braking = False
        self._brake_reason = ""
        self._n_brakes = 0
        self._n_brake_timeouts = 0
        self._n_brake_steps = 0
        self._last_valid_step = 0  # the step from which the last valid command applies
        self._arm_dof = [self.dof_joints.index(j) for j in self.arm_joints]
        self._arm_dof_leading = self._arm_dof == list(range(7))
        self._damping_list = self.brake_damping.tolist()
        self._tau_max_list = self.tau_max.tolist()
        self._wrench_force = [0.0, 0.0, 0.0]
        self._wrench_torque = [0.0, 0.0, 0.0]
        self._wrench_steps_left = 0  # -1: until cleared
        self.steps = 0

        self._object_ids: dict[str, int] = {}
        if self.scene.table is not None:
            self._table_id = create_object_body(self.client, self.scene.table)
        for obj in self.scene.objects:
            self._object_ids[obj.name] = create_object_body(self.client, obj)
        self.tag_attachments: dict = {}
        self.demo_gripper = None
        self._held: tuple[int, NDArray[np.float64]] | None = None
        self._held_name: str | None = None
        if self.scene.tags is not None:
            self._build_tags()
        self._camera_view: list[float] | None = None
        self._camera_proj: list[float] | None = None
        if self.scene.camera is not None:
            self._camera_view = opengl_view_matrix(self.scene.camera.pose)
            self._camera_proj = opengl_projection_matrix(self.scene.camera)
        self.read_state()

    def _build_tags(self) -> None:
        from emp_perception.bodies import load_tag_config

        from .tags import attach_config_tags

        config = load_tag_config(self.scene.tags)
        self.tag_config = config
        self.tag_attachments = attach_config_tags(self.client, self._object_ids, config)
        spec = self.scene.demo_gripper
        if spec is not None:
            from .demo_gripper import DemoGripperBody

            try:
                body = config.body(spec.tag_body)
            except KeyError as exc:
                raise InvalidInputError(f"demo_gripper: {exc.args[0]}") from None
            self.demo_gripper = DemoGripperBody(self.client, body, spec.tcp2body)
            self.demo_gripper.set_state(spec.pose, spec.width)

    # ------------------------------------------------------------------ commands
    def command_torque(self, tau: npt.ArrayLike) -> int:
        """Set the arm torque command [N m] applied from the next step on.

        Returns a :class:`TorqueCheck` code. A command of the wrong length or with a
        non-finite element is rejected and engages the brake at once (reason ``rejected``;
        no earlier command stays in force). A finite command is clamped element-wise to
        ``[-tau_max, tau_max]`` (code ``CLAMPED`` if any element was), releases the brake and
        restarts the command timeout. The input is never modified.
        """
        self._n_commands += 1
        arr = np.asarray(tau, dtype=float)
        if arr.shape != (7,):
            self._n_rejected_length += 1
            self.brake("rejected")
            return TorqueCheck.REJECTED_LENGTH
        if not np.isfinite(arr).all():
            self._n_rejected_nonfinite += 1
            self.brake("rejected")
            return TorqueCheck.REJECTED_NONFINITE
        buf = self._clip_buf
        np.clip(arr, -self.tau_max, self.tau_max, out=buf)
        code = TorqueCheck.OK
        if not np.array_equal(buf, arr):
            self._n_clamped += 1
            code = TorqueCheck.CLAMPED
        self._tau[:] = buf
        self._tau_list = buf.tolist()
        self._braking = False
        self._last_valid_step = self.steps
        return code

    def brake(self, reason: str = "requested") -> None:
        """Engage the brake now (gravity compensation minus joint damping, see the module doc).

        ``reason`` is reported by :attr:`brake_reason` (``start``, ``timeout``, ``rejected``,
        ...). A no-op except for the reason if already braking. Released by the next valid
        :meth:`command_torque`.
        """
        if not self._braking:
            self._braking = True
            self._n_brakes += 1
        self._brake_reason = str(reason)
        self._set_brake_torque()

    def _set_brake_torque(self) -> None:
        pb, c = self._pb, self.client
        states = pb.getJointStates(self.robot, self.dof_joints, physicsClientId=c)
        q = [s[0] for s in states]
        zeros = [0.0] * len(q)
        g = pb.calculateInverseDynamics(self.robot, q, zeros, zeros, physicsClientId=c)
        tau, lim, d = self._tau, self._tau_max_list, self._damping_list
        for i, k in enumerate(self._arm_dof):
            v = g[k] - d[i] * states[k][1]
            tau[i] = min(max(v, -lim[i]), lim[i])
        self._tau_list = tau.tolist()

    @property
    def braking(self) -> bool:
        """True while the brake holds the arm (until the next valid command)."""
        return self._braking

    @property
    def brake_reason(self) -> str:
        """Why the brake was last engaged (``""`` if it never was)."""
        return self._brake_reason

    @property
    def steps_since_command(self) -> int:
        """Physics steps since the last valid command took effect (since start if none)."""
        return self.steps - self._last_valid_step

    @staticmethod
    def _check_gripper_width(width: float) -> None:
        if (
            isinstance(width, bool)
            or not isinstance(width, int | float)
            or not math.isfinite(width)
        ):
            raise InvalidInputError(f"Expected a finite gripper width [m], got {width!r}")
        if not 0.0 <= width <= GRIPPER_WIDTH_MAX:
            raise InvalidInputError(
                f"Expected a gripper width in [0, {GRIPPER_WIDTH_MAX}] m, got {width!r}"
            )

    def set_gripper_width(self, width: float) -> None:
        """Command the gripper opening [m] in [0, 0.08] (each finger moves to width / 2)."""
        self._check_gripper_width(width)
        pb = self._pb
        self.gripper_command = float(width)
        pb.setJointMotorControlArray(
            self.robot,
            self.finger_joints,
            pb.POSITION_CONTROL,
            targetPositions=[width / 2.0] * 2,
            forces=[self._gripper_force] * 2,
            physicsClientId=self.client,
        )

    def set_ee_wrench(self, wrench: npt.ArrayLike, duration_s: float | None = None) -> None:
        """Apply an external wrench (6,) = force [N], torque [N m] in ``fr3_link0`` at the TCP.

        ``duration_s`` [s of simulated time]: None or <= 0 holds it until :meth:`clear_ee_wrench`
        or a new wrench; otherwise it ends after ``ceil(duration_s / dt)`` steps.
        """
        w = np.array(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise InvalidInputError(f"Expected a finite wrench with shape (6,), got {wrench!r}")
        if duration_s is not None and not math.isfinite(duration_s):
            raise InvalidInputError(f"Expected a finite wrench duration [s], got {duration_s!r}")
        self._wrench_force = w[:3].tolist()
        self._wrench_torque = w[3:].tolist()
        if duration_s is None or duration_s <= 0.0:
            self._wrench_steps_left = -1
        else:
            self._wrench_steps_left = max(1, int(math.ceil(duration_s / self.dt - 1e-9)))
        if not np.any(w):
            self._wrench_steps_left = 0

    def clear_ee_wrench(self) -> None:
        """Stop applying the external wrench."""
        self._wrench_steps_left = 0

    @property
    def ee_wrench_active(self) -> bool:
        return self._wrench_steps_left != 0

    # ------------------------------------------------------------------ stepping
    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps with the current torque command (and wrench, if any)."""
        pb, c, rid = self._pb, self.client, self.robot
        torque_control = pb.TORQUE_CONTROL
        timeout_steps = self._timeout_steps
        for i in range(n):
            if timeout_steps and not self._braking:
                if self.steps + i - self._last_valid_step >= timeout_steps:
                    self._n_brake_timeouts += 1
                    self.brake("timeout")
            elif self._braking:
                self._set_brake_torque()
            if self._braking:
                self._n_brake_steps += 1
            # Torque commands (and external forces) last one step in PyBullet: re-send every step.
            forces = self._tau_list if self._armature is None else self._link_torque()
            pb.setJointMotorControlArray(
                rid, self.arm_joints, torque_control, forces=forces, physicsClientId=c
            )
            if self._wrench_steps_left:
                self._apply_wrench()
            pb.stepSimulation(physicsClientId=c)
        self.steps += n

    def _link_torque(self) -> list[float]:
        """The torque on the links with the motor inertia: h + M (M + A)^-1 (tau - h)."""
        pb, c = self._pb, self.client
        states = pb.getJointStates(self.robot, self.dof_joints, physicsClientId=c)
        q = [s[0] for s in states]
        dq = [s[1] for s in states]
        zeros = [0.0] * len(q)
        idx = self._arm_dof
        h = np.array(pb.calculateInverseDynamics(self.robot, q, dq, zeros, physicsClientId=c))[idx]
        M = np.array(pb.calculateMassMatrix(self.robot, q, physicsClientId=c))
        M = M[:7, :7] if self._arm_dof_leading else M[np.ix_(idx, idx)]
        x, info = self._dposv(M + self._armature, self._tau - h)[1:]  # M + A is SPD
        if info != 0:  # not positive definite (cannot happen for a physical model)
            x = np.linalg.solve(M + self._armature, self._tau - h)
        return (h + M @ x).tolist()

    def _apply_wrench(self) -> None:
        pb, c = self._pb, self.client
        tcp_pos = self.ee_pose()[:3].tolist()
        pb.applyExternalForce(
            self.robot,
            self.tcp_link,
            self._wrench_force,
            tcp_pos,
            pb.WORLD_FRAME,
            physicsClientId=c,
        )
        pb.applyExternalTorque(
            self.robot, self.tcp_link, self._wrench_torque, pb.WORLD_FRAME, physicsClientId=c
        )
        if self._wrench_steps_left > 0:
            self._wrench_steps_left -= 1

    @property
    def time_ns(self) -> int:
        """Simulated time [ns] = steps * step_ns (exact)."""
        return self.steps * self.step_ns

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.time_ns * 1e-9

    # ------------------------------------------------------------------ state
    def read_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Read the arm state: (q (7,) [rad], dq (7,) [rad/s], tau (7,) [N m] applied command).

        Returns new arrays (one PyBullet call).
        """
        states = self._pb.getJointStates(self.robot, self.arm_joints, physicsClientId=self.client)
        q = np.array([s[0] for s in states])
        dq = np.array([s[1] for s in states])
        return q, dq, self._tau.copy()

    def read_state_lists(self) -> tuple[list[float], list[float], list[float]]:
        """Like :meth:`read_state` but as Python lists (cheapest path into ROS messages)."""
        states = self._pb.getJointStates(self.robot, self.arm_joints, physicsClientId=self.client)
        return [s[0] for s in states], [s[1] for s in states], self._tau_list

    @property
    def applied_torque(self) -> NDArray[np.float64]:
        """(7,) torque [N m] applied at the last/next step (copy)."""
        return self._tau.copy()

    def finger_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(positions (2,) [m], velocities (2,) [m/s]) of the two fingers."""
        states = self._pb.getJointStates(
            self.robot, self.finger_joints, physicsClientId=self.client
        )
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    @property
    def gripper_width(self) -> float:
        """Measured gripper opening [m] (sum of the finger positions)."""
        return float(np.sum(self.finger_state()[0]))

    def dof_positions(self) -> NDArray[np.float64]:
        """Positions of every movable joint in PyBullet dof order (arm then fingers), (9,)."""
        states = self._pb.getJointStates(self.robot, self.dof_joints, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def ee_pose(self) -> NDArray[np.float64]:
        """TCP pose (7,) in ``fr3_link0``: position [m], quaternion xyzw."""
        ls = self._pb.getLinkState(
            self.robot, self.tcp_link, computeForwardKinematics=True, physicsClientId=self.client
        )
        # ls[4:6] (URDF link frame) are single precision; ls[0:2] (inertial frame) are double.
        # link = inertial * inv(local inertial offset), with the offset fixed at build time.
        if self._tcp_inertial_is_identity:
            return np.array(ls[0] + ls[1])
        pos, orn = self._pb.multiplyTransforms(
            ls[0], ls[1], *self._tcp_inertial_inv, physicsClientId=self.client
        )
        return np.array(pos + orn)

    def gravity_torque(self) -> NDArray[np.float64]:
        """(7,) arm torques [N m] that hold the current configuration at rest (PyBullet ID).

        Uses the current finger positions; zero joint velocities and accelerations.
        """
        q = self.dof_positions().tolist()
        zeros = [0.0] * len(q)
        tau = self._pb.calculateInverseDynamics(
            self.robot, q, zeros, zeros, physicsClientId=self.client
        )
        idx = [self.dof_joints.index(j) for j in self.arm_joints]
        return np.array(tau)[idx]

    def reset_arm(self, q: npt.ArrayLike) -> None:
        """Teleport the arm to ``q`` (7,) [rad] at rest (no physics step)."""
        arr = np.array(q, dtype=float)
        if arr.shape != (7,) or not np.all(np.isfinite(arr)):
            raise InvalidInputError(f"Expected finite q with shape (7,), got {q!r}")
        for j, v in zip(self.arm_joints, arr, strict=True):
            self._pb.resetJointState(self.robot, j, float(v), 0.0, physicsClientId=self.client)

    # ------------------------------------------------------------------ objects
    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(self._object_ids)

    def _object_id(self, name: str) -> int:
        try:
            return self._object_ids[name]
        except KeyError:
            raise InvalidInputError(
                f"no object {name!r}; objects: {list(self._object_ids)}"
            ) from None

    def object_pose(self, name: str) -> NDArray[np.float64]:
        """Pose (7,) of object ``name`` in ``fr3_link0``."""
        pos, orn = self._pb.getBasePositionAndOrientation(
            self._object_id(name), physicsClientId=self.client
        )
        return np.array(pos + orn)

    def object_poses(self) -> NDArray[np.float64]:
        """Poses (n, 7) of all objects, in :attr:`object_names` order."""
        out = np.empty((len(self._object_ids), 7))
        for i, body in enumerate(self._object_ids.values()):
            pos, orn = self._pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
            out[i, :3] = pos
            out[i, 3:] = orn
        return out

    def set_object_pose(self, name: str, pose: npt.ArrayLike) -> None:
        """Teleport object ``name`` to ``pose`` (7,) in ``fr3_link0`` and zero its velocity."""
        body = self._object_id(name)
        p = check_pose(pose)
        self._pb.resetBasePositionAndOrientation(
            body, p[:3].tolist(), p[3:].tolist(), physicsClientId=self.client
        )
        self._pb.resetBaseVelocity(
            body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=self.client
        )

    # ------------------------------------------------------------------ demo gripper
    def _require_demo_gripper(self):
        if self.demo_gripper is None:
            raise InvalidInputError("the scene has no demo_gripper")
        return self.demo_gripper

    def set_demo_gripper(self, tcp_pose: npt.ArrayLike, width: float) -> None:
        """Place the demonstration gripper: TCP pose (7,) in ``fr3_link0``, width [m].

        A held object is teleported along (at rest). Visuals follow at the next render.
        """
        g = self._require_demo_gripper()
        p = check_pose(tcp_pose, name="demo gripper TCP pose")
        g.set_state(p, float(width))
        if self._held is not None:
            body, object2tcp = self._held
            o = compose_poses(p, object2tcp)
            self._pb.resetBasePositionAndOrientation(
                body, o[:3].tolist(), o[3:].tolist(), physicsClientId=self.client
            )
            self._pb.resetBaseVelocity(body, [0.0] * 3, [0.0] * 3, physicsClientId=self.client)

    def demo_gripper_state(self) -> tuple[NDArray[np.float64], float] | None:
        """(TCP pose (7,) in ``fr3_link0``, width [m]) of the demonstration gripper, or None."""
        if self.demo_gripper is None:
            return None
        return self.demo_gripper.tcp_pose.copy(), float(self.demo_gripper.width)

    def demo_gripper_body_pose(self) -> NDArray[np.float64]:
        """(7,) pose of the gripper's tag cube (its tag-body frame) in ``fr3_link0``."""
        return self._require_demo_gripper().body_pose()

    def hold_object(self, name: str, object2tcp: npt.ArrayLike) -> None:
        """Carry object ``name`` with the demonstration gripper at ``object2tcp`` (7,)."""
        self._require_demo_gripper()
        self._held = (self._object_id(name), check_pose(object2tcp, name="object2tcp"))
        self._held_name = name

    def release_object(self) -> None:
        """Let go of the held object (it falls under physics from where it is)."""
        self._held = None
        self._held_name = None

    @property
    def held_object(self) -> str | None:
        """Name of the object carried by the demonstration gripper, if any."""
        return self._held_name

    # ------------------------------------------------------------------ camera
    def set_visual_state(
        self,
        dof_positions: npt.ArrayLike,
        object_poses: npt.ArrayLike,
        demo_gripper: tuple[npt.ArrayLike, float] | None = None,
    ) -> None:
        """Teleport robot (9,) dof positions, (n, 7) object poses and (optionally) the demo
        gripper ``(tcp_pose (7,), width)`` (used by a render mirror)."""
        pb, c = self._pb, self.client
        if demo_gripper is not None and self.demo_gripper is not None:
            self.demo_gripper.set_state(*demo_gripper)
        for j, v in zip(self.dof_joints, np.asarray(dof_positions, dtype=float), strict=True):
            pb.resetJointState(self.robot, j, float(v), 0.0, physicsClientId=c)
        for body, pose in zip(
            self._object_ids.values(), np.asarray(object_poses, dtype=float), strict=True
        ):
            pb.resetBasePositionAndOrientation(
                body, pose[:3].tolist(), pose[3:].tolist(), physicsClientId=c
            )

    def render_camera(self) -> NDArray[np.uint8]:
        """RGB image (height, width, 3) uint8 of the scene camera (TinyRenderer, CPU).

        Costs roughly 25-80 ms per frame (320x240 to 640x480) and blocks the caller.
        """
        cam = self.scene.camera
        if cam is None:
            raise InvalidInputError("the scene has no camera")
        pb = self._pb
        for att in self.tag_attachments.values():
            att.sync()
        if self.demo_gripper is not None:
            self.demo_gripper.apply()
        _, _, rgba, _, _ = pb.getCameraImage(
            cam.width,
            cam.height,
            self._camera_view,
            self._camera_proj,
            renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK,
            physicsClientId=self.client,
        )
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(cam.height, cam.width, 4)
        return np.ascontiguousarray(rgba[:, :, :3])

    # ------------------------------------------------------------------ bookkeeping
    @property
    def counters(self) -> TorqueCounters:
        """Torque command counters: received, clamped, rejected (length), rejected (non-finite)."""
        return TorqueCounters(
            self._n_commands, self._n_clamped, self._n_rejected_length, self._n_rejected_nonfinite
        )

    @property
    def brake_counters(self) -> BrakeCounters:
        """Brake counters: engagements (any cause), command timeouts, physics steps braked."""
        return BrakeCounters(self._n_brakes, self._n_brake_timeouts, self._n_brake_steps)

    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        if not getattr(self, "_closed", True):
            self._closed = True
            try:
                self._pb.disconnect(physicsClientId=self.client)
            except Exception:  # noqa: BLE001 - already gone
                pass

    def __enter__(self) -> FrankaSim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        self.close()

"""ROS 2 node around :class:`sim.robot.FrankaSim`: joint states out, joint torques in.

Run: ``emp-sim --ros-args -p scene:=book_placing -p mode:=lockstep`` (or ``python -m sim``).
Every topic below is relative (namespaceable) except ``/clock``, and every one is remappable
with ``-r from:=to``.

Topics
------
Published (all RELIABLE, so reliable and best-effort subscribers both match):

- ``joint_states`` (sensor_msgs/JointState): ``fr3_joint1..7``, position [rad], velocity
  [rad/s], effort = applied (clamped) torque [N m]; one per control period; keep-last 10.
- ``/clock`` (rosgraph_msgs/Clock): simulated time, with the joint states, at most
  ``clock_hz`` (lower it to spare ``use_sim_time`` nodes a wake-up per step; the exact time
  of a state is its header stamp).
- ``gripper/joint_states`` (sensor_msgs/JointState): ``fr3_finger_joint1/2`` [m], at
  ``ground_truth_hz``. The fingers are NOT in ``joint_states`` (that one is exactly the arm).
- ``sim/ee_pose`` (geometry_msgs/PoseStamped): TCP (``fr3_hand_tcp``) in ``fr3_link0``, at
  ``ground_truth_hz``.
- ``sim/objects/<name>/pose`` (geometry_msgs/PoseStamped): object frame in ``fr3_link0``, at
  ``ground_truth_hz`` and after every set_pose; transient-local (late joiners get the last).
- ``camera/color/image_raw`` (sensor_msgs/Image, rgb8) and ``camera/color/camera_info``
  (sensor_msgs/CameraInfo, plumb_bob, zero distortion), same stamp, frame
  ``camera_color_optical_frame``, at the camera rate of simulated time.
- With a scene ``demo_gripper`` (see :mod:`sim.demonstrator`), at ``ground_truth_hz``:
  ``sim/demo_gripper/pose`` (PoseStamped: the gripper's tag-cube frame, the frame the tracker
  estimates), ``sim/demo_gripper/tcp_pose`` (PoseStamped: its TCP) and
  ``demo_gripper/joint_states`` (sensor_msgs/JointState, name ``demo_gripper_width``,
  position = width [m]: what the handheld gripper itself reports); with a scripted
  demonstration also ``sim/demonstrator/state`` (std_msgs/String, transient-local:
  ``waiting`` | ``running`` | ``done``).
- ``sim/status`` (diagnostic_msgs/DiagnosticArray, transient-local) and ``/diagnostics``:
  every ``status_period_s`` of wall (steady) time, also while simulated time stands still:
  steps per wall second, real-time factor, physics step time, torque command, clamp, reject
  and stale counts, the brake and command timeouts, lockstep timeouts, camera frames. See
  *Status* below.

Subscribed:

- ``effort_controller/commands`` (std_msgs/Float64MultiArray): 7 joint torques [N m] (the
  ros2_control effort-controller convention); reliable (publish it reliable), depth 10 in
  lockstep (every answer counts), depth 1 in realtime (the newest command wins: one that a
  newer one replaced before the simulator took it never takes effect). Optionally tagged
  with the stamp of the joint state it answers (see *Timing modes*).
- ``gripper/command`` (std_msgs/Float64): gripper width [m], clamped to [0, 0.08].
- ``sim/ee_wrench`` (geometry_msgs/WrenchStamped): external wrench at the TCP, frame
  ``fr3_link0`` (or empty) or ``fr3_hand_tcp`` (rotated into ``fr3_link0`` on receipt), held
  for ``ee_wrench_duration_s`` of simulated time (<= 0: until replaced); a zero wrench clears.
- ``sim/objects/<name>/set_pose`` (geometry_msgs/PoseStamped): teleport an object at rest
  (frame ``fr3_link0`` or empty).
- ``sim/demonstrator/start`` (std_msgs/Empty): start the scene's scripted demonstration
  (``start: trigger``) at the current simulated time.

Parameters
----------
Read-only unless marked (runtime); validated at start (a bad value ends the node with a
message naming the parameter).

- ``urdf_path`` ("": the Panda URDF of example-robot-data, ``$EMP_URDF`` overrides)
- ``scene`` ("empty"): a bundled scene name (``config/scenes/<name>.yaml``) or a YAML path
- ``mode`` ("lockstep" | "realtime"), ``step_hz`` (1000.0), ``control_decimation`` (1:
  physics steps per published state, i.e. per torque answer in lockstep)
- ``lockstep_timeout_s`` (1.0, runtime), ``lockstep_on_timeout`` ("republish" | "step",
  runtime), ``lockstep_burst_s`` (0.02: how long the torque callback (lockstep) or the
  realtime tick keeps serving the exchange before yielding to the other callbacks; 0
  disables the fast path)
- ``realtime_factor`` (1.0), ``max_catchup_steps`` (20): realtime mode
- ``lockstep_max_rtf`` (0.0 = as fast as possible): in lockstep, never run faster than this
  real-time factor. Unpaced lockstep takes every free cycle; pacing at 1.0 leaves CPU to the
  other nodes of a closed loop on a small machine, and makes their wall-clock rates (pose
  streams, adaptation rates) mean the same as in sim time.
- ``q_init`` (Q_HOME, 7 values [rad]), ``gripper_width_init`` (0.08 m)
- ``ground_truth_hz`` (100.0; 0 = only at start), ``clock_hz`` (1000.0; 0 = every state)
- ``camera_enabled`` (true; only if the scene has a camera), ``camera_rate_hz`` (0.0 = the
  scene's), ``camera_worker`` (true)
- ``ee_wrench_duration_s`` (1.0, runtime), ``status_period_s`` (1.0)
- ``command_timeout_s`` (0.05): brake when no valid torque command came for this long [s of
  simulated time]; at least one control period, at most 10 s (see *Command timeout and brake*)
- ``command_max_age_s`` (0.02, runtime): realtime mode, the oldest tagged command accepted [s
  of simulated time], in [one physics step, 10 s]
- ``brake_damping`` ([10, 10, 10, 10, 3, 3, 1]): the brake's joint damping [N m s/rad], 7
  values >= 0
- ``joint_armature`` (-1.0 = the mode's default: 0 in lockstep, 0.1 in realtime): reflected
  motor inertia of every joint [kg m^2] (:class:`sim.robot.FrankaSim`). Lockstep answers
  every state before stepping, so the plant is the controller's model exactly (benchmarks
  bit for bit). In realtime a command acts a step or more after the state it answers; with
  the URDF's bare wrist (~0.007 kg m^2) two steps of delay already destabilise the default
  impedance controller, while the real arm's motors (~0.1 kg m^2, the value of MuJoCo
  Menagerie's Panda) tolerate ~10 (measured in-process: held pose, delays of 0-10 steps).
- ``demonstrator_enabled`` (true): play the scene's scripted demonstration (false: the
  demonstration gripper stays at rest and nothing is carried)

Timing modes (parameter ``mode``)
---------------------------------
``lockstep`` (default; deterministic): after publishing the state of step k (stamp
t_k = k * dt) the simulator waits for ONE torque message, applies it for
``control_decimation`` physics steps, then publishes the state of the next control period.
Convention: *the next torque message received after the state at t_k was published answers
t_k.* A message that is rejected (wrong length, non-finite) still answers: the brake is applied
for that period (see below). Optional exact matching: a controller may tag its answer
with the stamp it answers, ``layout.dim[0] = MultiArrayDimension(label="stamp",
size=stamp.sec, stride=stamp.nanosec)``; tagged answers to another stamp are dropped as stale
(counted). Start-up: the initial state is published at construction and again whenever a
new torque publisher or joint-state subscriber appears before the first answer. If no answer
arrives within ``lockstep_timeout_s`` (wall) the timeout is counted and, by
``lockstep_on_timeout``, the state (and the ground truth) is re-published unchanged
(``republish``, the clock does not move) or the held torque -- the brake once it is
``command_timeout_s`` old -- is applied for one control period (``step``). The
joint-state/torque exchange is RELIABLE keep-last: a lost state would stall the loop until
the timeout.

``realtime``: a wall-clock timer at the control rate advances the physics to
``realtime_factor`` * wall time (at most ``max_catchup_steps`` per tick; a larger backlog is
dropped and shows up as a real-time factor < 1), applying the latest valid torque (at most
``command_timeout_s``, see below). Commands are applied when they arrive. An untagged command
counts as current. A tagged command (the controller node tags every answer) is accepted if
its tag t_c satisfies ``t - command_max_age_s <= t_c <= t`` at the simulated time t of its
arrival, i.e. it answers a state already published and not older than
``command_max_age_s``; otherwise it is dropped (``stale_commands``; a tag from the future,
e.g. a controller still answering a previous simulator run, also counts in
``future_commands``) and the previous command or the brake stays. The default 0.02 s (20
control periods at 1 kHz) covers the answer to the state before the last tick even when the
simulator catches up ``max_catchup_steps`` = 20 steps in one tick. The status reports the
ages of the accepted tags (``command_age_ms_p50`` / ``_max``, last 1000). Fast path (like
lockstep's, ``lockstep_burst_s``): each tick keeps stepping on the wall clock and, between
steps, waits on the torque subscription alone, so a command is applied as soon as it comes
(through the executor it would wait for the next timer tick: median ages of 6-9 ms were
measured that way on a busy 2-core machine, ~0-2 ms with the fast path). With the torque
subscription at depth 1 only the newest command is ever taken.

Command timeout and brake
-------------------------
The simulator brakes the arm as libfranka does when a control loop stops, instead of
applying a stale torque or none: the brake torque ``clip(g(q) - brake_damping * dq,
-tau_max, tau_max)`` (gravity compensation by PyBullet's inverse dynamics minus joint damping,
recomputed every physics step; :class:`sim.robot.FrankaSim`). It is engaged

- at start, until the first valid command (a controller coming up finds the arm held);
- by a rejected command (wrong length or non-finite; counted in ``torque_rejected_*``), at
  once: a NaN never leaves an earlier (e.g. saturated) torque in force;
- by the command timeout: a physics step that starts ``command_timeout_s`` or more of
  simulated time after the last valid command took effect brakes (``command_timeouts``
  counts each such silence once; a warning is logged, throttled). In realtime mode that is a
  controller that stopped or whose answers are all stale. In lockstep mode every answer
  steps the physics, so simulated time passes without a command only in the timeout steps of
  ``lockstep_on_timeout: step``: the held torque is applied for at most
  ``command_timeout_s`` of simulated time, then the brake.

The first valid command releases the brake. Stale (dropped) commands neither release it nor
restart the timeout.

Status
------
``sim/status`` (one DiagnosticStatus, name ``sim``) is published by
:class:`emp_ros.common.StatusReporter` on the steady clock. Level ERROR in realtime mode when
no valid torque command came for more than 1 s of wall time (the arm is left to the brake);
otherwise WARN while braking or when commands were rejected or dropped as stale, or
lockstep / command timeouts happened, since the previous report; else OK. Values include
``torque_commands`` (commands that reached the checks), ``torque_clamped``,
``torque_rejected_length``, ``torque_rejected_nonfinite``, ``stale_commands``,
``future_commands``, ``lockstep_stale_answers`` (the lockstep part of ``stale_commands``),
``command_timeouts``, ``braking`` (true/false), ``brake_reason`` (start | timeout | rejected),
``brakes`` (engagements), ``brake_time_s`` (simulated time braked, total),
``last_command_age_s`` (simulated time since the last valid command), ``lockstep_answers``,
``lockstep_timeouts``, ``steps_per_wall_s``, ``real_time_factor``, camera counters.

Camera: rendering (TinyRenderer, 25-80 ms per frame) runs by default in a child process
(``camera_worker: true``) so the physics loop is not blocked; frames come at the configured
simulated-time rate, are stamped with the simulated time of the snapshot they show, and are
skipped while the previous one is still rendering (counted). ``camera_worker: false`` renders
inline: deterministic, but each frame stalls the loop for the render time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Empty, Float64, Float64MultiArray, String

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import check_pose, matrix_from_quaternion
from emp_core.robot.fr3 import BASE_FRAME, JOINT_NAMES, Q_HOME, TCP_FRAME
from emp_ros.common import (
    ParamSpec,
    StatusReporter,
    command_qos,
    latched_qos,
    run_node,
    usage_text,
)

from .robot import BRAKE_DAMPING, GRIPPER_WIDTH_MAX, FrankaSim, TorqueCheck
from .scene import load_scene, resolve_scene_path

__all__ = ["SimNodeConfig", "SimNode", "main", "FINGER_JOINT_NAMES_ROS", "MODES", "TIMEOUT_ACTIONS"]

MODES = ("lockstep", "realtime")
TIMEOUT_ACTIONS = ("republish", "step")
FINGER_JOINT_NAMES_ROS = ("fr3_finger_joint1", "fr3_finger_joint2")
_STAMP_TAG = "stamp"
#: Realtime mode: no valid torque command for longer than this [s, wall] -> status ERROR.
REALTIME_NO_COMMAND_ERROR_S = 1.0
#: Default reflected motor inertia per joint [kg m^2] in realtime mode (parameter joint_armature).
REALTIME_JOINT_ARMATURE = 0.1


@dataclass(frozen=True)
class SimNodeConfig:
    """Validated node parameters (defaults = the declared ROS parameter defaults)."""

    urdf_path: str = ""
    scene: str = "empty"
    mode: str = "lockstep"
    step_hz: float = 1000.0
    control_decimation: int = 1
    lockstep_timeout_s: float = 1.0
    lockstep_on_timeout: str = "republish"
    lockstep_burst_s: float = 0.02
    realtime_factor: float = 1.0
    lockstep_max_rtf: float = 0.0
    max_catchup_steps: int = 20
    q_init: tuple[float, ...] = tuple(float(v) for v in Q_HOME)
    gripper_width_init: float = GRIPPER_WIDTH_MAX
    ground_truth_hz: float = 100.0
    clock_hz: float = 1000.0
    camera_enabled: bool = True
    camera_rate_hz: float = 0.0
    camera_worker: bool = True
    ee_wrench_duration_s: float = 1.0
    status_period_s: float = 1.0
    demonstrator_enabled: bool = True
    command_timeout_s: float = 0.05
    command_max_age_s: float = 0.02
    brake_damping: tuple[float, ...] = BRAKE_DAMPING
    joint_armature: float = -1.0

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> InvalidInputError:
            return InvalidInputError(f"parameter {name}: {why}, got {getattr(self, name)!r}")

        if self.mode not in MODES:
            raise bad("mode", f"expected one of {MODES}")
        if self.lockstep_on_timeout not in TIMEOUT_ACTIONS:
            raise bad("lockstep_on_timeout", f"expected one of {TIMEOUT_ACTIONS}")
        for name, lo, hi in (
            ("step_hz", 10.0, 100000.0),
            ("lockstep_timeout_s", 1e-3, 3600.0),
            ("realtime_factor", 1e-3, 1000.0),
            ("status_period_s", 0.01, 3600.0),
            ("lockstep_burst_s", 0.0, 1.0),
            ("lockstep_max_rtf", 0.0, 1000.0),
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise bad(name, f"expected a number in [{lo}, {hi}]")
        for name in ("ground_truth_hz", "camera_rate_hz", "clock_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= self.step_hz):
                raise bad(
                    name, f"expected a rate in [0, step_hz = {self.step_hz}] Hz (0: default/off)"
                )
        if not math.isfinite(self.ee_wrench_duration_s):
            raise bad(
                "ee_wrench_duration_s", "expected a finite duration [s] (<= 0: until cleared)"
            )
        if not 1 <= self.control_decimation <= 1000:
            raise bad("control_decimation", "expected an integer in [1, 1000]")
        if not 1 <= self.max_catchup_steps <= 100000:
            raise bad("max_catchup_steps", "expected an integer in [1, 100000]")
        if len(self.q_init) != 7 or not all(math.isfinite(v) for v in self.q_init):
            raise bad("q_init", "expected 7 finite joint positions [rad]")
        period = self.control_decimation / self.step_hz
        v = self.command_timeout_s
        if not (math.isfinite(v) and period - 1e-12 <= v <= 10.0):
            raise bad(
                "command_timeout_s",
                f"expected a duration [s] in [one control period = {period:g}, 10]",
            )
        v = self.command_max_age_s
        if not (math.isfinite(v) and 1.0 / self.step_hz - 1e-12 <= v <= 10.0):
            raise bad(
                "command_max_age_s",
                f"expected a duration [s] in [one physics step = {1.0 / self.step_hz:g}, 10]",
            )
        if not (math.isfinite(self.joint_armature) and self.joint_armature <= 10.0):
            raise bad("joint_armature", "expected an inertia [kg m^2] <= 10 (< 0: mode default)")
        if len(self.brake_damping) != 7 or not all(
            math.isfinite(v) and v >= 0.0 for v in self.brake_damping
        ):
            raise bad("brake_damping", "expected 7 finite joint dampings >= 0 [N m s/rad]")
        if not (
            math.isfinite(self.gripper_width_init)
            and 0.0 <= self.gripper_width_init <= GRIPPER_WIDTH_MAX
        ):
            raise bad("gripper_width_init", f"expected a width in [0, {GRIPPER_WIDTH_MAX}] m")


_RUNTIME_PARAMS = (
    "lockstep_timeout_s",
    "lockstep_on_timeout",
    "ee_wrench_duration_s",
    "command_max_age_s",
)

#: Description (with unit) of every parameter, for its ParameterDescriptor and ``--help``; the
#: ranges and choices are checked by :class:`SimNodeConfig` (a bad value: a clear error).
DESCRIPTIONS: dict[str, str] = {
    "urdf_path": "robot URDF ('': the Panda URDF of example-robot-data; $EMP_URDF overrides)",
    "scene": "bundled scene name (config/scenes/<name>.yaml) or a scene YAML path",
    "mode": "lockstep (deterministic, waits for each torque answer) | realtime (wall clock)",
    "step_hz": "physics rate [Hz], 10..100000",
    "control_decimation": "physics steps per published state (per torque answer), 1..1000",
    "lockstep_timeout_s": "lockstep: wall time [s] to wait for an answer before acting",
    "lockstep_on_timeout": "lockstep timeout action: republish | step",
    "lockstep_burst_s": "wall time [s] the torque callback keeps serving the loop (0: off)",
    "realtime_factor": "realtime: simulated seconds per wall second",
    "lockstep_max_rtf": "lockstep: never run faster than this real-time factor (0: unpaced)",
    "max_catchup_steps": "realtime: most physics steps per timer tick",
    "q_init": "initial joint positions, 7 values [rad]",
    "gripper_width_init": "initial gripper opening [m], 0..0.08",
    "ground_truth_hz": "ground-truth pose rate [Hz] of simulated time (0: only at start)",
    "clock_hz": "most /clock messages per simulated second [Hz] (0: every state)",
    "camera_enabled": "render the scene's camera (if it has one)",
    "camera_rate_hz": "camera rate [Hz] of simulated time (0: the scene's)",
    "camera_worker": "render in a child process (false: inline, deterministic but stalls)",
    "ee_wrench_duration_s": "how long [s] of simulated time an ee wrench is held (<= 0: until "
    "replaced)",
    "status_period_s": "status report period [s] of wall time",
    "demonstrator_enabled": "play the scene's scripted demonstration",
    "command_timeout_s": "brake after this long [s] of simulated time without a valid torque",
    "command_max_age_s": "realtime: oldest accepted tagged torque command [s] of simulated time",
    "brake_damping": "joint damping of the brake, 7 values [N m s/rad]",
    "joint_armature": "reflected motor inertia per joint [kg m^2] (-1: the mode's default, "
    "0 lockstep, 0.1 realtime)",
}


def _stamp(msg_stamp, t_ns: int) -> None:
    msg_stamp.sec = t_ns // 1_000_000_000
    msg_stamp.nanosec = t_ns % 1_000_000_000


def _fill_pose(pose_msg, pose) -> None:
    p, o = pose_msg.position, pose_msg.orientation
    p.x, p.y, p.z = float(pose[0]), float(pose[1]), float(pose[2])
    o.x, o.y, o.z, o.w = float(pose[3]), float(pose[4]), float(pose[5]), float(pose[6])


def _reliable(depth: int) -> QoSProfile:
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        durability=DurabilityPolicy.VOLATILE,
    )


class _SubscriptionTaker:
    """Take messages from ONE subscription, waiting on a wait set that holds only it.

    Uses the rclpy C-extension wait set (what the executors use internally): far cheaper per
    wake-up than a full executor spin over every entity of the node.
    """

    def __init__(self, subscription, context) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self._sub = subscription
        self._ctx = context
        with context.handle:
            self._ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, context.handle)

    def take(self, timeout_s: float):
        """The next message, waiting up to ``timeout_s`` [s]; None if none came."""
        sub = self._sub
        with sub.handle, self._ctx.handle:
            info = sub.handle.take_message(sub.msg_type, False)
            if info is not None:
                return info[0]
            ws = self._ws
            ws.clear_entities()
            ws.add_subscription(sub.handle)
            ws.wait(int(timeout_s * 1e9))
            if not ws.get_ready_entities("subscription"):
                return None
            info = sub.handle.take_message(sub.msg_type, False)
            return None if info is None else info[0]


class SimNode(Node):
    """PyBullet FR3 simulator node (see the module docstring for topics and timing)."""

    def __init__(self, node_name: str = "sim", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self.cfg = self._declare_and_read()
        self._closed = False
        self._worker = None
        scene_path = resolve_scene_path(self.cfg.scene)
        self.scene = load_scene(scene_path)
        self.sim = FrankaSim(
            self.scene,
            urdf_path=self.cfg.urdf_path or None,
            step_hz=self.cfg.step_hz,
            q_init=self.cfg.q_init,
            gripper_width=self.cfg.gripper_width_init,
            brake_damping=self.cfg.brake_damping,
            command_timeout_s=self.cfg.command_timeout_s,
            joint_armature=self._armature(),
        )
        self.sim.brake("start")  # held until a controller's first valid command
        self._setup_demo_gripper()
        self._decim = self.cfg.control_decimation
        self._lockstep = self.cfg.mode == "lockstep"
        self._max_rtf = float(self.cfg.lockstep_max_rtf)
        self._pace_anchor: tuple[float, int] | None = None
        self._timeout_s = self.cfg.lockstep_timeout_s
        self._on_timeout_step = self.cfg.lockstep_on_timeout == "step"
        self._wrench_duration = self.cfg.ee_wrench_duration_s
        self._wrench_msgs = 0
        self._gripper_rejected = 0
        self._pose_rejected = 0
        self._wrench_rejected = 0
        self._stale = 0
        self._lockstep_stale = 0
        self._future = 0
        self._ages_ns = np.zeros(1000, dtype=np.int64)  # realtime: ages of the accepted tags
        self._n_ages = 0
        self._max_age_ns = int(round(self.cfg.command_max_age_s * 1e9))
        self._last_valid_wall = time.monotonic()
        self._seen_command_timeouts = 0
        self._was_braking = True
        self._reported = (0, 0, 0, 0, 0)  # problem counters at the last status report
        self._timeouts = 0
        self._answers = 0
        self._republishes = 0
        self._step_time_s = 0.0
        self._step_count_window = 0
        self._realtime_dropped = 0

        # ---- publishers (pre-built messages, reused every step) ----
        self._js_pub = self.create_publisher(JointState, "joint_states", _reliable(10))
        self._clock_pub = self.create_publisher(Clock, "/clock", _reliable(10))
        self._js = JointState()
        self._js.name = list(JOINT_NAMES)
        self._clock_msg = Clock()
        hz = self.cfg.clock_hz
        self._clock_period_ns = int(round(1e9 / hz)) if hz > 0 else 0
        self._next_clock_ns = 0
        gt_hz = self.cfg.ground_truth_hz
        self._gt_every = max(1, int(round(self.cfg.step_hz / gt_hz))) if gt_hz > 0 else 0
        self._next_gt_step = 0
        self._ee_pub = self.create_publisher(PoseStamped, "sim/ee_pose", _reliable(10))
        self._ee_msg = PoseStamped()
        self._ee_msg.header.frame_id = BASE_FRAME
        self._finger_pub = self.create_publisher(JointState, "gripper/joint_states", _reliable(10))
        self._finger_msg = JointState()
        self._finger_msg.name = list(FINGER_JOINT_NAMES_ROS)
        self._obj_pubs = []
        self._obj_msgs = []
        for name in self.sim.object_names:
            self._obj_pubs.append(
                self.create_publisher(PoseStamped, f"sim/objects/{name}/pose", latched_qos(1))
            )
            m = PoseStamped()
            m.header.frame_id = BASE_FRAME
            self._obj_msgs.append(m)
            self.create_subscription(
                PoseStamped,
                f"sim/objects/{name}/set_pose",
                lambda msg, n=name: self._on_set_pose(n, msg),
                _reliable(10),
            )

        # ---- camera ----
        self._cam = self.scene.camera if self.cfg.camera_enabled else None
        self._frames = 0
        self._frames_skipped = 0
        self._render_time_s = 0.0
        if self._cam is not None:
            rate = self.cfg.camera_rate_hz or self._cam.rate_hz
            self._cam_period_ns = max(self.sim.step_ns, int(round(1e9 / rate)))
            self._next_frame_ns = 0
            self._img_pub = self.create_publisher(Image, "camera/color/image_raw", _reliable(2))
            self._info_pub = self.create_publisher(
                CameraInfo, "camera/color/camera_info", _reliable(2)
            )
            self._img = Image()
            self._img.header.frame_id = self._cam.frame_id
            self._img.height, self._img.width = self._cam.height, self._cam.width
            self._img.encoding = "rgb8"
            self._img.is_bigendian = 0
            self._img.step = 3 * self._cam.width
            self._info = CameraInfo()
            self._info.header.frame_id = self._cam.frame_id
            self._info.height, self._info.width = self._cam.height, self._cam.width
            self._info.distortion_model = "plumb_bob"
            self._info.d = [0.0] * 5
            self._info.k = self._cam.K.reshape(-1).tolist()
            self._info.r = np.eye(3).reshape(-1).tolist()
            P = np.zeros((3, 4))
            P[:, :3] = self._cam.K
            self._info.p = P.reshape(-1).tolist()
            if self.cfg.camera_worker:
                from .render_worker import RenderWorker

                self._worker = RenderWorker(self.scene, self.sim.urdf_path)
            self._cam_timing = (
                f"{rate:g} Hz sim time, {'worker process' if self._worker else 'inline'}"
            )
        elif self.scene.camera is not None:
            self._cam_timing = "disabled"
        else:
            self._cam_timing = "none in scene"

        # ---- subscriptions ----
        self._torque_sub = self.create_subscription(
            Float64MultiArray,
            "effort_controller/commands",
            self._on_torque,
            _reliable(10 if self._lockstep else 1),
        )
        self._burst_s = self.cfg.lockstep_burst_s
        self._fast = None
        if self._burst_s > 0.0:
            self._fast = _SubscriptionTaker(self._torque_sub, self.context)
        self.create_subscription(Float64, "gripper/command", self._on_gripper, command_qos(1))
        self.create_subscription(WrenchStamped, "sim/ee_wrench", self._on_wrench, _reliable(10))

        # ---- robot description and TF (for RViz / Foxglove) ----
        self._publish_robot_description()
        self._tf_pub = None
        try:  # tf2_msgs: in a real ROS 2 install (not among the PyPI wheels used here)
            from tf2_msgs.msg import TFMessage
        except ImportError:
            TFMessage = None
        if TFMessage is not None:
            self._setup_tf(TFMessage)

        # ---- status (steady clock: also while simulated time stands still) ----
        self._window_wall = time.monotonic()
        self._window_sim_ns = 0
        self._window_steps = 0
        self._status = StatusReporter(
            self, "sim/status", self.cfg.status_period_s, self._build_status
        )
        self.add_on_set_parameters_callback(self._on_set_parameters)

        # ---- loop ----
        self._pending_ns = 0
        self._published_wall = time.monotonic()
        self._torque_publishers_seen = 0
        self._js_subscribers_seen = 0
        self._publish_state()
        self._publish_ground_truth()
        if self._lockstep:
            period = min(0.02, self._timeout_s / 4.0)
            self._watchdog = self.create_timer(period, self._on_watchdog)
        else:
            self._rt_anchor_wall = time.monotonic()
            self._rt_anchor_steps = 0
            self.create_timer(self._decim / self.cfg.step_hz, self._on_realtime_tick)
        self.get_logger().info(
            f"sim ready: scene {self.scene.name!r} ({scene_path}), mode {self.cfg.mode}, "
            f"{self.cfg.step_hz:g} Hz physics, control every {self._decim} step(s), objects "
            f"{list(self.sim.object_names)}, camera: {self._cam_timing}, joint armature "
            f"{float(self.sim.joint_armature[0]):g} kg m^2, command timeout "
            f"{self.cfg.command_timeout_s:g} s"
        )

    def _armature(self) -> float:
        a = self.cfg.joint_armature
        if a >= 0.0:
            return a
        return REALTIME_JOINT_ARMATURE if self.cfg.mode == "realtime" else 0.0

    # ------------------------------------------------------------ demo gripper
    def _setup_demo_gripper(self) -> None:
        self._player = None
        self._demo_state = "none"
        spec = self.scene.demo_gripper
        if spec is None:
            return
        pub = self.create_publisher
        self._dg_pub = pub(PoseStamped, "sim/demo_gripper/pose", _reliable(10))
        self._dg_tcp_pub = pub(PoseStamped, "sim/demo_gripper/tcp_pose", _reliable(10))
        self._dg_width_pub = pub(JointState, "demo_gripper/joint_states", _reliable(10))
        self._dg_msg = PoseStamped()
        self._dg_msg.header.frame_id = BASE_FRAME
        self._dg_tcp_msg = PoseStamped()
        self._dg_tcp_msg.header.frame_id = BASE_FRAME
        self._dg_width_msg = JointState()
        self._dg_width_msg.name = ["demo_gripper_width"]
        if spec.demonstration is None or not self.cfg.demonstrator_enabled:
            return
        from .demonstrator import DemonstrationPlayer, ScriptedDemonstrator

        frames = {n: self.sim.object_pose(n) for n in self.sim.object_names}
        demo = ScriptedDemonstrator(spec.demonstration, frames, spec.width)
        self._player = DemonstrationPlayer(self.sim, demo)
        self._demo_state_pub = pub(String, "sim/demonstrator/state", latched_qos(1))
        self.create_subscription(
            Empty, "sim/demonstrator/start", self._on_demo_start, _reliable(10)
        )
        self._publish_demo_state()
        n_via = len(spec.demonstration.via_points)
        self.get_logger().info(
            f"scripted demonstration: {demo.duration_s:.2f} s, {n_via} via-points, "
            f"start: {spec.demonstration.start}"
        )

    def _publish_demo_state(self) -> None:
        self._demo_state = self._player.state
        self._demo_state_pub.publish(String(data=self._demo_state))

    def _on_demo_start(self, _msg) -> None:
        if self._player.start(self.sim.time):
            self.get_logger().info(f"demonstration started at t = {self.sim.time:.3f} s")
            self._publish_demo_state()

    # ------------------------------------------------------------ parameters
    def _declare_and_read(self) -> SimNodeConfig:
        d = SimNodeConfig()
        values = {}
        for name in SimNodeConfig.__dataclass_fields__:
            default = getattr(d, name)
            if isinstance(default, tuple):
                default = list(default)
            desc = ParameterDescriptor(
                description=DESCRIPTIONS[name], read_only=name not in _RUNTIME_PARAMS
            )
            values[name] = self.declare_parameter(name, default, desc).value
        values["q_init"] = tuple(float(v) for v in values["q_init"])
        values["brake_damping"] = tuple(float(v) for v in values["brake_damping"])
        return SimNodeConfig(**values)

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in _RUNTIME_PARAMS}
        try:
            cfg = SimNodeConfig(**{**self.cfg.__dict__, **changes})
        except (InvalidInputError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.cfg = cfg
        self._timeout_s = cfg.lockstep_timeout_s
        self._on_timeout_step = cfg.lockstep_on_timeout == "step"
        self._wrench_duration = cfg.ee_wrench_duration_s
        self._max_age_ns = int(round(cfg.command_max_age_s * 1e9))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------ the loop
    def _on_torque(self, msg) -> None:
        self._handle_torque(msg)
        if self._fast is None or not self._lockstep:
            return
        # Lockstep fast path: keep answering states from this callback, waiting on the torque
        # subscription alone (the executor's generic wait costs ~0.3 ms per wake-up), for at
        # most lockstep_burst_s; then return so the other callbacks are served.
        deadline = time.perf_counter() + self._burst_s
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                return
            if not self.context.ok():  # shutting down
                return
            nxt = self._fast.take(remaining)
            if nxt is None:
                return
            self._handle_torque(nxt)

    def _handle_torque(self, msg) -> None:
        dims = msg.layout.dim
        if dims and dims[0].label == _STAMP_TAG:
            tag_ns = dims[0].size * 1_000_000_000 + dims[0].stride
            if self._lockstep:
                if tag_ns != self._pending_ns:  # exact matching: answers another state
                    self._stale += 1
                    self._lockstep_stale += 1
                    return
            else:
                t_ns = self.sim.time_ns
                if tag_ns > t_ns or t_ns - tag_ns > self._max_age_ns:
                    self._stale += 1
                    if tag_ns > t_ns:
                        self._future += 1
                    self.get_logger().warn(
                        f"torque command tagged t = {tag_ns * 1e-9:.3f} s dropped at sim time "
                        f"{t_ns * 1e-9:.3f} s ({'from the future' if tag_ns > t_ns else 'stale'}"
                        f"; accepted: not older than command_max_age_s = "
                        f"{self._max_age_ns * 1e-9:g} s); {self._stale} dropped so far",
                        throttle_duration_sec=2.0,
                    )
                    return
                ages = self._ages_ns
                ages[self._n_ages % ages.size] = t_ns - tag_ns
                self._n_ages += 1
        code = self.sim.command_torque(
            np.frombuffer(msg.data, dtype=np.float64) if len(msg.data) else np.empty(0)
        )
        if code >= TorqueCheck.REJECTED_LENGTH:
            why = "wrong length" if code == TorqueCheck.REJECTED_LENGTH else "non-finite values"
            self.get_logger().warn(
                f"torque command rejected ({why}, {len(msg.data)} values); braking "
                "(gravity compensation + joint damping) until the next valid command",
                throttle_duration_sec=2.0,
            )
            self._was_braking = True
        else:
            self._last_valid_wall = time.monotonic()
            if self._was_braking:
                self._was_braking = False
                self.get_logger().info(
                    f"brake released by a valid torque command at t = {self.sim.time:.3f} s",
                    throttle_duration_sec=2.0,
                )
        if self._lockstep:
            self._answers += 1
            self._advance(self._decim)

    def _advance(self, n: int) -> None:
        if self._max_rtf > 0.0:
            self._pace()
        t0 = time.perf_counter()
        self.sim.step(n)
        if self._player is not None:
            self._player.update(self.sim.time)
            if self._player.state != self._demo_state:
                self._publish_demo_state()
        self._step_time_s += time.perf_counter() - t0
        self._step_count_window += n
        if self.sim.braking:
            self._note_brake()
        self._publish_state()
        if self._gt_every and self.sim.steps >= self._next_gt_step:
            self._publish_ground_truth()
        if self._cam is not None:
            self._camera_tick()

    def _pace(self) -> None:
        """Sleep while simulated time is ahead of ``lockstep_max_rtf`` * wall time."""
        now = time.perf_counter()
        if self._pace_anchor is None:
            self._pace_anchor = (now, self.sim.time_ns)
            return
        wall0, sim0 = self._pace_anchor
        ahead = (self.sim.time_ns - sim0) * 1e-9 / self._max_rtf - (now - wall0)
        if ahead > 1e-3:
            time.sleep(ahead)
        elif ahead < -0.1:  # fell far behind (a stall): re-anchor instead of racing to catch up
            self._pace_anchor = (now, self.sim.time_ns)

    def _publish_state(self, force_clock: bool = False) -> None:
        q, dq, tau = self.sim.read_state_lists()
        js = self._js
        t_ns = self.sim.time_ns
        _stamp(js.header.stamp, t_ns)
        js.position = q
        js.velocity = dq
        js.effort = tau
        self._js_pub.publish(js)
        if force_clock or t_ns >= self._next_clock_ns:
            _stamp(self._clock_msg.clock, t_ns)
            self._clock_pub.publish(self._clock_msg)
            if self._clock_period_ns:
                self._next_clock_ns = (t_ns // self._clock_period_ns + 1) * self._clock_period_ns
        self._pending_ns = t_ns
        self._published_wall = time.monotonic()

    def _publish_robot_description(self) -> None:
        """``robot_description`` (std_msgs/String, transient local): the simulated URDF with the
        FR3 link and joint names that ``joint_states`` and the frames use."""
        from emp_core.robot.fr3 import fr3_named_urdf

        self._description_pub = self.create_publisher(String, "robot_description", latched_qos(1))
        text = fr3_named_urdf(Path(self.sim.urdf_path).read_text())
        self._description_pub.publish(String(data=text))

    def _setup_tf(self, TFMessage) -> None:
        """With tf2_msgs importable: ``/tf`` (TCP and objects in the base frame, with the ground
        truth) and ``/tf_static`` (the scene camera's optical frame)."""
        from geometry_msgs.msg import TransformStamped

        self._tf_pub = self.create_publisher(TFMessage, "/tf", _reliable(100))
        self._TFMessage, self._TransformStamped = TFMessage, TransformStamped
        self._tf_children = [TCP_FRAME, *self.sim.object_names]
        if self.scene.camera is not None:
            static = self.create_publisher(TFMessage, "/tf_static", latched_qos(1))
            static.publish(TFMessage(transforms=[self._transform(
                self.scene.camera.frame_id, self.scene.camera.pose, 0)]))

    def _transform(self, child: str, pose, t_ns: int):
        tf = self._TransformStamped()
        _stamp(tf.header.stamp, t_ns)
        tf.header.frame_id = BASE_FRAME
        tf.child_frame_id = child
        tr, q = tf.transform.translation, tf.transform.rotation
        tr.x, tr.y, tr.z = float(pose[0]), float(pose[1]), float(pose[2])
        q.x, q.y, q.z, q.w = float(pose[3]), float(pose[4]), float(pose[5]), float(pose[6])
        return tf

    def _publish_tf(self, t_ns: int) -> None:
        poses = [self.sim.ee_pose(), *self.sim.object_poses()]
        self._tf_pub.publish(self._TFMessage(transforms=[
            self._transform(c, p, t_ns) for c, p in zip(self._tf_children, poses, strict=True)
        ]))

    def _publish_ground_truth(self) -> None:
        sim = self.sim
        if self._gt_every:
            self._next_gt_step = sim.steps + self._gt_every
        t_ns = sim.time_ns
        m = self._ee_msg
        _stamp(m.header.stamp, t_ns)
        _fill_pose(m.pose, sim.ee_pose())
        self._ee_pub.publish(m)
        pos, vel = sim.finger_state()
        f = self._finger_msg
        _stamp(f.header.stamp, t_ns)
        f.position = pos.tolist()
        f.velocity = vel.tolist()
        self._finger_pub.publish(f)
        for pub, om, pose in zip(self._obj_pubs, self._obj_msgs, sim.object_poses(), strict=True):
            _stamp(om.header.stamp, t_ns)
            _fill_pose(om.pose, pose)
            pub.publish(om)
        if sim.demo_gripper is not None:
            tcp, width = sim.demo_gripper_state()
            for pub, dm, pose in (
                (self._dg_pub, self._dg_msg, sim.demo_gripper_body_pose()),
                (self._dg_tcp_pub, self._dg_tcp_msg, tcp),
            ):
                _stamp(dm.header.stamp, t_ns)
                _fill_pose(dm.pose, pose)
                pub.publish(dm)
            wm = self._dg_width_msg
            _stamp(wm.header.stamp, t_ns)
            wm.position = [width]
            self._dg_width_pub.publish(wm)
        if self._tf_pub is not None:
            self._publish_tf(t_ns)

    def _on_watchdog(self) -> None:
        self._poll_worker()
        if self._answers == 0:
            # Start-up: a new torque publisher or joint-state subscriber (a controller coming
            # up) cannot have seen the states published before it matched: send it again.
            n_pub = self._torque_sub.get_publisher_count()
            n_sub = self._js_pub.get_subscription_count()
            new_peer = n_pub > self._torque_publishers_seen or n_sub > self._js_subscribers_seen
            self._torque_publishers_seen, self._js_subscribers_seen = n_pub, n_sub
            if new_peer and n_pub > 0:
                self._republish()
                return
        if time.monotonic() - self._published_wall < self._timeout_s:
            return
        self._timeouts += 1
        action = (
            "applying the held torque for one period" if self._on_timeout_step else "re-publishing"
        )
        self.get_logger().warn(
            f"lockstep: no torque answer to t = {self._pending_ns * 1e-9:.3f} s within "
            f"{self._timeout_s:g} s ({self._timeouts} timeouts); {action}",
            throttle_duration_sec=5.0,
        )
        if self._on_timeout_step:
            self._advance(self._decim)
        else:
            self._republish()

    def _republish(self) -> None:
        self._republishes += 1
        self._publish_state(force_clock=True)
        self._publish_ground_truth()

    def _on_realtime_tick(self) -> None:
        if not self._realtime_advance():
            self._poll_worker()
        if self._fast is None:
            return
        # Realtime fast path: for up to lockstep_burst_s, wait for torque commands on the
        # torque subscription alone until the next control period is due, then step; the
        # executor's generic wait (~0.3 ms per wake-up, and a timer that fires late under
        # load) would add that much to every command's age. Then return so the other
        # callbacks are served.
        rate = self.cfg.realtime_factor * self.cfg.step_hz
        deadline = time.monotonic() + self._burst_s
        while self.context.ok():
            due = (
                self._rt_anchor_wall + (self.sim.steps + self._decim - self._rt_anchor_steps) / rate
            )
            now = time.monotonic()
            if due > deadline:
                return
            # a command that came meanwhile first (also when behind: no wait then)
            msg = self._fast.take(max(due - now, 0.0))
            if msg is not None:
                self._handle_torque(msg)
                continue
            self._realtime_advance()

    def _realtime_advance(self) -> bool:
        """Step the physics up to ``realtime_factor`` * wall time; False if nothing was due."""
        now = time.monotonic()
        target = self._rt_anchor_steps + int(
            (now - self._rt_anchor_wall) * self.cfg.realtime_factor * self.cfg.step_hz
        )
        n = target - self.sim.steps
        if n <= 0:
            return False
        if n > self.cfg.max_catchup_steps:
            self._realtime_dropped += n - self.cfg.max_catchup_steps
            n = self.cfg.max_catchup_steps
            self._rt_anchor_wall = now
            self._rt_anchor_steps = self.sim.steps + n
        self._advance(n)
        return True

    # ------------------------------------------------------------ camera
    def _camera_tick(self) -> None:
        sim = self.sim
        t_ns = sim.time_ns
        if self._worker is not None:
            self._poll_worker()
        if t_ns < self._next_frame_ns:
            return
        self._next_frame_ns += self._cam_period_ns
        if self._next_frame_ns <= t_ns:  # fell behind (e.g. a big decimation): skip ahead
            self._next_frame_ns = t_ns + self._cam_period_ns
        if self._worker is not None:
            if not self._worker.request(
                t_ns, sim.dof_positions(), sim.object_poses(), sim.demo_gripper_state()
            ):
                self._frames_skipped += 1
        else:
            t0 = time.perf_counter()
            rgb = sim.render_camera()
            self._render_time_s += time.perf_counter() - t0
            self._publish_image(t_ns, rgb.tobytes())

    def _poll_worker(self) -> None:
        if self._worker is None:
            return
        res = self._worker.poll()
        if res is not None:
            self._render_time_s += res.render_s
            self._publish_image(res.stamp_ns, res.rgb)

    def _publish_image(self, t_ns: int, rgb: bytes) -> None:
        _stamp(self._img.header.stamp, t_ns)
        self._img.data = rgb
        _stamp(self._info.header.stamp, t_ns)
        self._img_pub.publish(self._img)
        self._info_pub.publish(self._info)
        self._frames += 1

    # ------------------------------------------------------------ inputs
    def _on_gripper(self, msg) -> None:
        w = float(msg.data)
        if not math.isfinite(w):
            self._gripper_rejected += 1
            self.get_logger().warn(
                "gripper command rejected (non-finite)", throttle_duration_sec=2.0
            )
            return
        clamped = min(max(w, 0.0), GRIPPER_WIDTH_MAX)
        if clamped != w:
            self.get_logger().warn(
                f"gripper width {w} m clamped to {clamped} m", throttle_duration_sec=2.0
            )
        self.sim.set_gripper_width(clamped)

    def _on_wrench(self, msg) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        w = np.array([f.x, f.y, f.z, t.x, t.y, t.z])
        frame = msg.header.frame_id
        if not np.all(np.isfinite(w)) or frame not in ("", BASE_FRAME, TCP_FRAME):
            self._wrench_rejected += 1
            self.get_logger().warn(
                f"ee wrench rejected (non-finite or frame {frame!r} not in "
                f"['', {BASE_FRAME!r}, {TCP_FRAME!r}])",
                throttle_duration_sec=2.0,
            )
            return
        if frame == TCP_FRAME:
            R = matrix_from_quaternion(self.sim.ee_pose()[3:])
            w = np.concatenate([R @ w[:3], R @ w[3:]])
        self._wrench_msgs += 1
        self.sim.set_ee_wrench(w, self._wrench_duration)

    def _on_set_pose(self, name: str, msg) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        frame = msg.header.frame_id
        try:
            if frame not in ("", BASE_FRAME):
                raise InvalidInputError(f"frame {frame!r} is not {BASE_FRAME!r}")
            pose = check_pose([p.x, p.y, p.z, o.x, o.y, o.z, o.w])
        except InvalidInputError as exc:
            self._pose_rejected += 1
            self.get_logger().warn(
                f"set_pose for {name!r} rejected: {exc}", throttle_duration_sec=2.0
            )
            return
        self.sim.set_object_pose(name, pose)
        i = self.sim.object_names.index(name)
        om = self._obj_msgs[i]
        _stamp(om.header.stamp, self.sim.time_ns)
        _fill_pose(om.pose, self.sim.object_pose(name))
        self._obj_pubs[i].publish(om)

    # ------------------------------------------------------------ status
    def status_values(self) -> dict[str, str]:
        """The current status key/values (also published on ``sim/status``)."""
        now = time.monotonic()
        wall = max(now - self._window_wall, 1e-9)
        sim_ns = self.sim.time_ns
        steps = self.sim.steps
        rate = (steps - self._window_steps) / wall
        rtf = (sim_ns - self._window_sim_ns) * 1e-9 / wall
        n_step = self._step_count_window
        step_us = 1e6 * self._step_time_s / n_step if n_step else float("nan")
        c = self.sim.counters
        b = self.sim.brake_counters
        ages = self._ages_ns[: min(self._n_ages, self._ages_ns.size)]
        values = {
            "mode": self.cfg.mode,
            "joint_armature": f"{float(self.sim.joint_armature[0]):g}",
            "sim_time_s": f"{sim_ns * 1e-9:.6f}",
            "steps": str(steps),
            "steps_per_wall_s": f"{rate:.1f}",
            "real_time_factor": f"{rtf:.4f}",
            "physics_step_us": f"{step_us:.1f}",
            "torque_commands": str(c.commands),
            "torque_clamped": str(c.clamped),
            "torque_rejected_length": str(c.rejected_length),
            "torque_rejected_nonfinite": str(c.rejected_nonfinite),
            "stale_commands": str(self._stale),
            "future_commands": str(self._future),
            "command_timeouts": str(b.timeouts),
            "braking": str(self.sim.braking).lower(),
            "brake_reason": self.sim.brake_reason if self.sim.braking else "",
            "brakes": str(b.engaged),
            "brake_time_s": f"{b.steps * self.sim.dt:.3f}",
            "last_command_age_s": f"{self.sim.steps_since_command * self.sim.dt:.3f}",
            "command_age_ms_p50": f"{np.percentile(ages, 50) * 1e-6:.1f}" if ages.size else "nan",
            "command_age_ms_max": f"{ages.max() * 1e-6:.1f}" if ages.size else "nan",
            "lockstep_answers": str(self._answers),
            "lockstep_stale_answers": str(self._lockstep_stale),
            "lockstep_timeouts": str(self._timeouts),
            "lockstep_republishes": str(self._republishes),
            "realtime_dropped_steps": str(self._realtime_dropped),
            "gripper_width_m": f"{self.sim.gripper_width:.5f}",
            "gripper_command_m": f"{self.sim.gripper_command:.5f}",
            "gripper_rejected": str(self._gripper_rejected),
            "ee_wrench_active": str(self.sim.ee_wrench_active).lower(),
            "ee_wrench_messages": str(self._wrench_msgs),
            "ee_wrench_rejected": str(self._wrench_rejected),
            "set_pose_rejected": str(self._pose_rejected),
            "camera": self._cam_timing,
            "camera_frames": str(self._frames),
            "camera_frames_skipped": str(self._frames_skipped),
            "camera_render_ms": (
                f"{1e3 * self._render_time_s / self._frames:.1f}" if self._frames else "nan"
            ),
            "demonstrator": self._demo_state,
            "held_object": self.sim.held_object or "",
        }
        return values

    def _build_status(self) -> list[DiagnosticStatus]:
        """The ``sim`` DiagnosticStatus of one report (for :class:`StatusReporter`).

        Starts a new measurement window (rates, step times) and a new window of problem
        counts: WARN/ERROR say what happened since the previous report (module docstring).
        """
        values = self.status_values()
        now = time.monotonic()
        self._window_wall = now
        self._window_sim_ns = self.sim.time_ns
        self._window_steps = self.sim.steps
        self._step_time_s = 0.0
        self._step_count_window = 0
        c = self.sim.counters
        counts = (
            c.rejected_length + c.rejected_nonfinite,
            self._stale,
            self._timeouts,
            self.sim.brake_counters.timeouts,
            self._future,
        )
        new = [a - b for a, b in zip(counts, self._reported, strict=True)]
        self._reported = counts
        problems = [
            f"{n} {what}"
            for n, what in zip(
                new[:4],
                ("rejected commands", "stale commands", "lockstep timeouts", "command timeouts"),
                strict=True,
            )
            if n
        ]
        if self.sim.braking:
            problems.insert(0, f"braking ({self.sim.brake_reason})")
        no_command_s = now - self._last_valid_wall
        st = DiagnosticStatus(name="sim", hardware_id="pybullet")
        if not self._lockstep and no_command_s > REALTIME_NO_COMMAND_ERROR_S:
            st.level = DiagnosticStatus.ERROR
            problems.insert(0, f"no valid torque command for {no_command_s:.1f} s")
        elif problems:
            st.level = DiagnosticStatus.WARN
        else:
            st.level = DiagnosticStatus.OK
        st.message = (
            f"{values['mode']}: {values['steps_per_wall_s']} steps/s, "
            f"RTF {values['real_time_factor']}, t = {float(values['sim_time_s']):.3f} s"
        )
        if problems:
            st.message += "; " + ", ".join(problems)
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        self.get_logger().info(st.message, throttle_duration_sec=10.0)
        return [st]

    def _note_brake(self) -> None:
        """After physics steps that braked: remember it, log a new command timeout."""
        self._was_braking = True
        n = self.sim.brake_counters.timeouts
        if n > self._seen_command_timeouts:
            self._seen_command_timeouts = n
            self.get_logger().warn(
                f"no valid torque command for command_timeout_s = {self.cfg.command_timeout_s:g} "
                f"s of simulated time (t = {self.sim.time:.3f} s): braking (gravity "
                f"compensation + joint damping) until the next valid command; {n} command "
                "timeouts so far",
                throttle_duration_sec=2.0,
            )

    # ------------------------------------------------------------ shutdown
    def close(self) -> None:
        """Stop the render worker and the PyBullet client (called by run_node; idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._worker is not None:
            self._worker.close()
            self._worker = None
        self.sim.close()


def usage() -> str:
    """``emp-sim --help``: what the node is and every parameter with its default."""
    d = SimNodeConfig()
    specs = {
        n: ParamSpec(getattr(d, n), DESCRIPTIONS[n], read_only=n not in _RUNTIME_PARAMS)
        for n in SimNodeConfig.__dataclass_fields__
    }
    return usage_text(__doc__, "emp-sim", specs)


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``emp-sim``: run the node with standard ``--ros-args``."""
    import sys

    code = run_node(SimNode, argv, usage=usage())
    if argv is None:
        sys.exit(code)
    return code


if __name__ == "__main__":
    main()

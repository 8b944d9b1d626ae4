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
  every ``status_period_s`` of wall (steady) time, also while simulated time stands still
  (*Status* below).

Subscribed:

- ``effort_controller/commands`` (std_msgs/Float64MultiArray): 7 joint torques [N m] (the
  ros2_control effort-controller convention); reliable (publish it reliable), depth 10 in
  lockstep (every answer counts), depth 1 in realtime (the newest command wins: one that a
  newer one replaced before the simulator took it never takes effect). Optionally tagged
  with the stamp of the joint state it answers (*Timing and the brake* below).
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
Declared with their descriptions (``emp-sim --help`` lists them with defaults); what each one
means and its range: :mod:`sim.node.config`. Read-only unless marked runtime; validated at
start (a bad value ends the node with a message naming the parameter).

Timing and the brake
--------------------
``mode: lockstep`` (default; deterministic): after publishing the state stamped t_k the
simulator waits for ONE torque message, the answer to t_k, and applies it for
``control_decimation`` physics steps. ``mode: realtime``: the physics follows
``realtime_factor`` * wall time, applying the latest valid torque when it arrives. Torque
commands may be tagged with the stamp they answer (stale ones are dropped); without a valid
command the arm brakes (as libfranka does). The rules, in full: :mod:`sim.node`.

Status
------
``sim/status`` (one DiagnosticStatus, name ``sim``; :class:`emp_ros.common.StatusReporter`, on
the steady clock): the values and levels of :mod:`sim.node.status` -- ERROR in realtime when
no valid torque command came for more than 1 s of wall time, WARN while braking or after
rejected, stale or timed-out commands since the previous report, else OK.

Camera: frames at the camera rate of simulated time, stamped with the simulated time they
show, rendered in a child process (``camera_worker: true``; a frame due while one is still
rendering is skipped) or inline (deterministic, but it stalls the loop): :mod:`sim.node.camera`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Empty, Float64, Float64MultiArray, String

from emp_core.exceptions import InvalidInputError
from emp_core.robot.fr3 import BASE_FRAME, JOINT_NAMES, TCP_FRAME
from emp_ros.common import (
    ParamSpec,
    StatusReporter,
    SubscriptionWaitSet,
    command_qos,
    latched_qos,
    run_node,
    usage_text,
)

from .camera import camera_info_matrices
from .node.camera import CameraStream
from .node.commands import (
    STAMP_TAG,
    WRENCH_FRAMES,
    BrakeWatch,
    CommandGate,
    gripper_width_command,
    set_pose_in_base,
    wrench_in_base,
)
from .node.config import DESCRIPTIONS, MODES, RUNTIME_PARAMS, TIMEOUT_ACTIONS, SimNodeConfig
from .node.status import (
    NodeCounters,
    ProblemTracker,
    StatusWindow,
    report_message,
    status_values,
)
from .node.timing import (
    ClockSchedule,
    LockstepPacer,
    LockstepWatchdog,
    RealtimeClock,
    StepSchedule,
)
from .robot import FrankaSim, TorqueCheck
from .scene import load_scene, resolve_scene_path

__all__ = ["SimNodeConfig", "SimNode", "main", "FINGER_JOINT_NAMES_ROS", "MODES", "TIMEOUT_ACTIONS"]

FINGER_JOINT_NAMES_ROS = ("fr3_finger_joint1", "fr3_finger_joint2")
#: Report levels of sim.node.status -> DiagnosticStatus levels.
_LEVELS = {"OK": DiagnosticStatus.OK, "WARN": DiagnosticStatus.WARN, "ERROR": DiagnosticStatus.ERROR}


def _stamp(msg_stamp, t_ns: int) -> None:
    msg_stamp.sec = t_ns // 1_000_000_000
    msg_stamp.nanosec = t_ns % 1_000_000_000


def _fill_pose(pose_msg, pose) -> None:
    p, o = pose_msg.position, pose_msg.orientation
    p.x, p.y, p.z = float(pose[0]), float(pose[1]), float(pose[2])
    o.x, o.y, o.z, o.w = float(pose[3]), float(pose[4]), float(pose[5]), float(pose[6])


def _reliable(depth: int):
    """Reliable keep-last, volatile (:func:`emp_ros.common.command_qos`): every topic here."""
    return command_qos(depth)


class _PoseOut:
    """A PoseStamped publisher (frame ``fr3_link0``) with its message, reused every time."""

    def __init__(self, node: Node, topic: str, qos) -> None:
        self.pub = node.create_publisher(PoseStamped, topic, qos)
        self.msg = PoseStamped()
        self.msg.header.frame_id = BASE_FRAME

    def publish(self, t_ns: int, pose) -> None:
        m = self.msg
        _stamp(m.header.stamp, t_ns)
        _fill_pose(m.pose, pose)
        self.pub.publish(m)


class SimNode(Node):
    """PyBullet FR3 simulator node (see the module docstring for topics and timing)."""

    def __init__(self, node_name: str = "sim", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self.cfg = self._declare_and_read()
        self._closed = False
        self._camera = None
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
            joint_armature=self.cfg.effective_joint_armature,
        )
        self.sim.brake("start")  # held until a controller's first valid command
        self._setup_demo_gripper()
        self._decim = self.cfg.control_decimation
        self._lockstep = self.cfg.mode == "lockstep"
        self._pacer = (
            LockstepPacer(self.cfg.lockstep_max_rtf) if self.cfg.lockstep_max_rtf > 0.0 else None
        )
        self._gate = CommandGate(self._lockstep, self.cfg.command_max_age_s)
        self._counts = NodeCounters()
        self._problems = ProblemTracker()
        self._brake_watch = BrakeWatch(time.monotonic())
        self._rt_clock: RealtimeClock | None = None

        # ---- publishers (pre-built messages, reused every step) ----
        self._js_pub = self.create_publisher(JointState, "joint_states", _reliable(10))
        self._clock_pub = self.create_publisher(Clock, "/clock", _reliable(10))
        self._js = JointState()
        self._js.name = list(JOINT_NAMES)
        self._clock_msg = Clock()
        self._clock_schedule = ClockSchedule(self.cfg.clock_hz)
        self._gt_schedule = StepSchedule(self.cfg.ground_truth_hz, self.cfg.step_hz)
        self._ee_out = _PoseOut(self, "sim/ee_pose", _reliable(10))
        self._finger_pub = self.create_publisher(JointState, "gripper/joint_states", _reliable(10))
        self._finger_msg = JointState()
        self._finger_msg.name = list(FINGER_JOINT_NAMES_ROS)
        self._obj_outs = []
        for name in self.sim.object_names:
            self._obj_outs.append(_PoseOut(self, f"sim/objects/{name}/pose", latched_qos(1)))
            self.create_subscription(
                PoseStamped,
                f"sim/objects/{name}/set_pose",
                lambda msg, n=name: self._on_set_pose(n, msg),
                _reliable(10),
            )

        # ---- camera ----
        self._cam = self.scene.camera if self.cfg.camera_enabled else None
        if self._cam is not None:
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
            info = self._info
            info.d, info.k, info.r, info.p = camera_info_matrices(self._cam)
            rate = self.cfg.camera_rate_hz or self._cam.rate_hz
            self._camera = CameraStream(
                self.sim, self.scene, rate, self.cfg.camera_worker, self._counts
            )
            self._cam_timing = self._camera.timing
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
            self._fast = SubscriptionWaitSet(self.context, 1)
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
        self._window = StatusWindow(time.monotonic())
        self._status = StatusReporter(
            self, "sim/status", self.cfg.status_period_s, self._build_status
        )
        self.add_on_set_parameters_callback(self._on_set_parameters)

        # ---- loop ----
        self._pending_ns = 0
        self._published_wall = time.monotonic()
        self._watchdog_state = LockstepWatchdog()
        self._publish_state()
        self._publish_ground_truth()
        if self._lockstep:
            period = min(0.02, self.cfg.lockstep_timeout_s / 4.0)
            self._watchdog = self.create_timer(period, self._on_watchdog)
        else:
            self._rt_clock = RealtimeClock(
                self.cfg.realtime_factor,
                self.cfg.step_hz,
                self.cfg.max_catchup_steps,
                time.monotonic(),
            )
            self.create_timer(self._decim / self.cfg.step_hz, self._on_realtime_tick)
        self.get_logger().info(
            f"sim ready: scene {self.scene.name!r} ({scene_path}), mode {self.cfg.mode}, "
            f"{self.cfg.step_hz:g} Hz physics, control every {self._decim} step(s), objects "
            f"{list(self.sim.object_names)}, camera: {self._cam_timing}, joint armature "
            f"{float(self.sim.joint_armature[0]):g} kg m^2, command timeout "
            f"{self.cfg.command_timeout_s:g} s"
        )

    # ------------------------------------------------------------ demo gripper
    def _setup_demo_gripper(self) -> None:
        self._player = None
        self._demo_state = "none"
        spec = self.scene.demo_gripper
        if spec is None:
            return
        pub = self.create_publisher
        self._dg_out = _PoseOut(self, "sim/demo_gripper/pose", _reliable(10))
        self._dg_tcp_out = _PoseOut(self, "sim/demo_gripper/tcp_pose", _reliable(10))
        self._dg_width_pub = pub(JointState, "demo_gripper/joint_states", _reliable(10))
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
            desc = ParameterDescriptor(
                description=DESCRIPTIONS[name], read_only=name not in RUNTIME_PARAMS
            )
            values[name] = self.declare_parameter(name, d.parameter_value(name), desc).value
        return SimNodeConfig.from_parameters(values)

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in RUNTIME_PARAMS}
        try:
            cfg = SimNodeConfig(**{**self.cfg.__dict__, **changes})
        except (InvalidInputError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.cfg = cfg
        self._gate.set_max_age(cfg.command_max_age_s)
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
            nxt = self._fast.take(self._torque_sub, remaining)
            if nxt is None:
                return
            self._handle_torque(nxt)

    def _handle_torque(self, msg) -> None:
        dims = msg.layout.dim
        if dims and dims[0].label == STAMP_TAG:
            tag_ns = dims[0].size * 1_000_000_000 + dims[0].stride
            t_ns = self.sim.time_ns
            if not self._gate.accept(tag_ns, self._pending_ns, t_ns):
                if not self._lockstep:
                    self.get_logger().warn(
                        f"torque command tagged t = {tag_ns * 1e-9:.3f} s dropped at sim time "
                        f"{t_ns * 1e-9:.3f} s ({'from the future' if tag_ns > t_ns else 'stale'}"
                        f"; accepted: not older than command_max_age_s = "
                        f"{self._gate.max_age_ns * 1e-9:g} s); {self._gate.stale} dropped so far",
                        throttle_duration_sec=2.0,
                    )
                return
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
            self._brake_watch.rejected()
        elif self._brake_watch.valid(time.monotonic()):
            self.get_logger().info(
                f"brake released by a valid torque command at t = {self.sim.time:.3f} s",
                throttle_duration_sec=2.0,
            )
        if self._lockstep:
            self._counts.lockstep_answers += 1
            self._advance(self._decim)

    def _advance(self, n: int) -> None:
        if self._pacer is not None:
            self._pace()
        t0 = time.perf_counter()
        self.sim.step(n)
        if self._player is not None:
            self._player.update(self.sim.time)
            if self._player.state != self._demo_state:
                self._publish_demo_state()
        self._window.add_steps(n, time.perf_counter() - t0)
        if self.sim.braking:
            self._note_brake()
        self._publish_state()
        if self._gt_schedule.due(self.sim.steps):
            self._publish_ground_truth()
        if self._camera is not None:
            for frame in self._camera.tick():
                self._publish_image(*frame)

    def _pace(self) -> None:
        """Sleep while simulated time is ahead of ``lockstep_max_rtf`` * wall time."""
        delay = self._pacer.delay(time.perf_counter(), self.sim.time_ns)
        if delay > 0.0:
            time.sleep(delay)

    def _publish_state(self, force_clock: bool = False) -> None:
        q, dq, tau = self.sim.read_state_lists()
        js = self._js
        t_ns = self.sim.time_ns
        _stamp(js.header.stamp, t_ns)
        js.position = q
        js.velocity = dq
        js.effort = tau
        self._js_pub.publish(js)
        if self._clock_schedule.due(t_ns, force_clock):
            _stamp(self._clock_msg.clock, t_ns)
            self._clock_pub.publish(self._clock_msg)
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
        self._gt_schedule.published(sim.steps)
        t_ns = sim.time_ns
        self._ee_out.publish(t_ns, sim.ee_pose())
        pos, vel = sim.finger_state()
        f = self._finger_msg
        _stamp(f.header.stamp, t_ns)
        f.position = pos.tolist()
        f.velocity = vel.tolist()
        self._finger_pub.publish(f)
        for out, pose in zip(self._obj_outs, sim.object_poses(), strict=True):
            out.publish(t_ns, pose)
        if sim.demo_gripper is not None:
            tcp, width = sim.demo_gripper_state()
            self._dg_out.publish(t_ns, sim.demo_gripper_body_pose())
            self._dg_tcp_out.publish(t_ns, tcp)
            wm = self._dg_width_msg
            _stamp(wm.header.stamp, t_ns)
            wm.position = [width]
            self._dg_width_pub.publish(wm)
        if self._tf_pub is not None:
            self._publish_tf(t_ns)

    def _on_watchdog(self) -> None:
        self._poll_worker()
        answers = self._counts.lockstep_answers
        action = self._watchdog_state.check(
            answers=answers,
            publishers=self._torque_sub.get_publisher_count() if answers == 0 else 0,
            subscribers=self._js_pub.get_subscription_count() if answers == 0 else 0,
            waited_s=time.monotonic() - self._published_wall,
            timeout_s=self.cfg.lockstep_timeout_s,
        )
        if action == "republish":  # a controller coming up: it missed the earlier states
            self._republish()
            return
        if action is None:
            return
        self._counts.lockstep_timeouts += 1
        step = self.cfg.lockstep_on_timeout == "step"
        what = "applying the held torque for one period" if step else "re-publishing"
        self.get_logger().warn(
            f"lockstep: no torque answer to t = {self._pending_ns * 1e-9:.3f} s within "
            f"{self.cfg.lockstep_timeout_s:g} s ({self._counts.lockstep_timeouts} timeouts); "
            f"{what}",
            throttle_duration_sec=5.0,
        )
        if step:
            self._advance(self._decim)
        else:
            self._republish()

    def _republish(self) -> None:
        self._counts.lockstep_republishes += 1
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
        deadline = time.monotonic() + self._burst_s
        while self.context.ok():
            due = self._rt_clock.due_time(self.sim.steps + self._decim)
            now = time.monotonic()
            if due > deadline:
                return
            # a command that came meanwhile first (also when behind: no wait then)
            msg = self._fast.take(self._torque_sub, max(due - now, 0.0))
            if msg is not None:
                self._handle_torque(msg)
                continue
            self._realtime_advance()

    def _realtime_advance(self) -> bool:
        """Step the physics up to ``realtime_factor`` * wall time; False if nothing was due."""
        n = self._rt_clock.steps_due(time.monotonic(), self.sim.steps)
        if n <= 0:
            return False
        self._advance(n)
        return True

    # ------------------------------------------------------------ camera
    def _poll_worker(self) -> None:
        frame = self._camera.poll() if self._camera is not None else None
        if frame is not None:
            self._publish_image(*frame)

    def _publish_image(self, t_ns: int, rgb: bytes) -> None:
        _stamp(self._img.header.stamp, t_ns)
        self._img.data = rgb
        _stamp(self._info.header.stamp, t_ns)
        self._img_pub.publish(self._img)
        self._info_pub.publish(self._info)

    # ------------------------------------------------------------ inputs
    def _on_gripper(self, msg) -> None:
        w = float(msg.data)
        clamped = gripper_width_command(w)
        if clamped is None:
            self._counts.gripper_rejected += 1
            self.get_logger().warn(
                "gripper command rejected (non-finite)", throttle_duration_sec=2.0
            )
            return
        if clamped != w:
            self.get_logger().warn(
                f"gripper width {w} m clamped to {clamped} m", throttle_duration_sec=2.0
            )
        self.sim.set_gripper_width(clamped)

    def _on_wrench(self, msg) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        frame = msg.header.frame_id
        tcp_quat = self.sim.ee_pose()[3:] if frame == TCP_FRAME else None
        w = wrench_in_base([f.x, f.y, f.z, t.x, t.y, t.z], frame, tcp_quat)
        if w is None:
            self._counts.ee_wrench_rejected += 1
            self.get_logger().warn(
                f"ee wrench rejected (non-finite or frame {frame!r} not in "
                f"{list(WRENCH_FRAMES)})",
                throttle_duration_sec=2.0,
            )
            return
        self._counts.ee_wrench_messages += 1
        self.sim.set_ee_wrench(w, self.cfg.ee_wrench_duration_s)

    def _on_set_pose(self, name: str, msg) -> None:
        p, o = msg.pose.position, msg.pose.orientation
        frame = msg.header.frame_id
        try:
            pose = set_pose_in_base([p.x, p.y, p.z, o.x, o.y, o.z, o.w], frame)
        except InvalidInputError as exc:
            self._counts.set_pose_rejected += 1
            self.get_logger().warn(
                f"set_pose for {name!r} rejected: {exc}", throttle_duration_sec=2.0
            )
            return
        self.sim.set_object_pose(name, pose)
        i = self.sim.object_names.index(name)
        self._obj_outs[i].publish(self.sim.time_ns, self.sim.object_pose(name))

    # ------------------------------------------------------------ status
    def status_values(self) -> dict[str, str]:
        """The current status key/values (also published on ``sim/status``)."""
        sim = self.sim
        return status_values(
            sim,
            mode=self.cfg.mode,
            rates=self._window.rates(time.monotonic(), sim.time_ns, sim.steps),
            gate=self._gate,
            counters=self._counts,
            realtime_dropped=self._rt_clock.dropped if self._rt_clock is not None else 0,
            camera=self._cam_timing,
            demonstrator=self._demo_state,
        )

    def _build_status(self) -> list[DiagnosticStatus]:
        """The ``sim`` DiagnosticStatus of one report (for :class:`StatusReporter`).

        Starts a new measurement window (rates, step times) and a new window of problem
        counts: WARN/ERROR say what happened since the previous report (:mod:`sim.node.status`).
        """
        values = self.status_values()
        now = time.monotonic()
        sim = self.sim
        self._window.restart(now, sim.time_ns, sim.steps)
        c = sim.counters
        gate = self._gate
        level, problems = self._problems.assess(
            (
                c.rejected_length + c.rejected_nonfinite,
                gate.stale,
                self._counts.lockstep_timeouts,
                sim.brake_counters.timeouts,
                gate.future,
            ),
            braking=sim.braking,
            brake_reason=sim.brake_reason,
            realtime=not self._lockstep,
            no_command_s=now - self._brake_watch.last_valid_wall,
        )
        st = DiagnosticStatus(name="sim", hardware_id="pybullet")
        st.level = _LEVELS[level]
        st.message = report_message(values, problems)
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        self.get_logger().info(st.message, throttle_duration_sec=10.0)
        return [st]

    def _note_brake(self) -> None:
        """After physics steps that braked: remember it, log a new command timeout."""
        n = self.sim.brake_counters.timeouts
        if self._brake_watch.braked(n):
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
        if self._camera is not None:
            self._camera.close()
        self.sim.close()


def usage() -> str:
    """``emp-sim --help``: what the node is and every parameter with its default."""
    d = SimNodeConfig()
    specs = {
        n: ParamSpec(getattr(d, n), DESCRIPTIONS[n], read_only=n not in RUNTIME_PARAMS)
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

"""EMP policy node: desired twist at the control rate, re-morphed on object poses.

Run: ``emp-policy --ros-args -p task_file:=task.npz`` (or ``python -m emp_ros.policy_node``).

Topics (all relative: ``__ns:=/arm`` moves them all; all remappable)
--------------------------------------------------------------------
subscribes  ``ee_pose``                  geometry_msgs/PoseStamped   measured TCP pose (base frame)
            ``objects/<name>/pose``      geometry_msgs/PoseStamped   one per object the task names
            ``obstacles/<name>/pose``    geometry_msgs/PoseStamped   one per tracked obstacle (optional)
publishes   ``emp/desired_twist``        geometry_msgs/TwistStamped  base frame, at ``control_rate_hz``
            ``emp/status``, ``/diagnostics``  diagnostic_msgs/DiagnosticArray (wall-clock timer)
            ``emp/markers``              visualization_msgs/MarkerArray (Gaussians, path, attractor)
            ``gripper/command``          std_msgs/Float64 (multi-step tasks: width at subtask ends)

In the root namespace these are ``/ee_pose``, ``/objects/<name>/pose``, ... (the topic map of
the README); ``/diagnostics`` stays global, as the diagnostics tools expect.

Inputs (what is refused, and why)
---------------------------------
Every pose input -- ``/ee_pose``, the object poses, the tracked obstacles -- is checked the
same way before it is used, and every refusal is counted (``rejected_by_reason_<reason>`` in
the status; the status goes WARN while new ones come in) and logged (throttled):

* **frame**: ``header.frame_id`` must be ``base_frame`` or a frame listed in
  ``frame_transforms`` (YAML ``{frame: [x, y, z, qx, qy, qz, qw]}``, the pose of that frame in
  the base frame, e.g. camera extrinsics: such poses are transformed into the base frame). An
  empty ``frame_id`` is refused unless ``accept_empty_frame_id``. A pose in another frame is
  never used as if it were in the base frame.
* **stamps** on this node's clock (simulated time with ``use_sim_time``): a stamp more than
  ``pose_max_future_s`` ahead is refused (another clock: e.g. wall-clock stamps in a sim-time
  graph); one older than ``pose_max_age_s`` (object and obstacle poses) or
  ``ee_pose_timeout_s`` (``/ee_pose``) is refused as stale. ``pose_max_age_s <= 0`` switches
  the stale-stamp rules off (a bag replayed without its clock).
* **staleness of a stream** is judged by its stamps AND by the wall-clock time since its last
  accepted message, so a stream that stops is stale after ``pose_max_age_s`` whatever its
  stamps said, and a dead simulator (sim time frozen) cannot make old data look fresh.
* NaN/inf, unnormalised quaternions and unconfirmed jumps: see :mod:`emp_core.control.pose_gate`.
* **floods**: pose topics are not executor callbacks. ``/ee_pose`` is read at the start of
  every control tick, the object and obstacle topics every 1 / ``input_rate_hz`` s, newest
  message wins (keep-last 1: DDS drops the older ones without waking Python), so a 1 kHz
  stream on any of them costs the node what a 100 Hz one does; a burst of poses on one topic
  is seen as its newest pose.

Status (``/emp/status`` and ``/diagnostics``, every 1 / ``status_rate_hz`` s of WALL time, so it
keeps coming when simulated time stops): ERROR when no ``/ee_pose`` arrived for
``ee_pose_timeout_s`` of wall time after one had (controller or simulator down), when the
control timer has not ticked for ``control_stall_s`` of wall time (its clock stopped), or after
``max_consecutive_failures`` failed adaptations in a row (the last certified policy is still
served); WARN while waiting for the first ``/ee_pose``, with stale object poses, after a failed
adaptation, with control ticks late (gaps over 2 periods) or poses refused since the previous
report, and when the TCP got no closer to the served goal (the active policy's attractor) for
``stall_window_s`` of the node clock while its twist was served and the TCP was outside the
activation tolerances: a goal out of the arm's reach or an arm blocked is reported, not waited
on in silence (:class:`~emp_core.control.policy_serving.ProgressMonitor`; ``no_progress_s``,
``goal_distance_m``, ``goal_angle_rad`` in the status). The message lists every problem, worst first.

Behaviour
---------
* Object poses pass a :class:`~emp_core.control.pose_gate.PoseGate` (NaN, unnormalised, stale,
  jumping poses are rejected with a warning and counted); accepted poses that differ from
  the last adapted ones are submitted to an :class:`~emp_core.adapt.runtime.AdaptiveServer`, which
  re-morphs the policy in a worker thread (coalescing bursts to the newest poses) and swaps
  the certified result in atomically. The control timer only reads the current policy.
* Objects with a symmetry (the task file's, :attr:`~emp_core.tasks.task.Task.symmetries`,
  overridden per object by ``object_symmetries``, e.g. ``"cube_a:cube"``) are adapted to the
  equivalent pose whose orientation is nearest their demonstration pose, with
  ``symmetry_hysteresis`` [rad] (:class:`~emp_core.control.policy_serving.ObjectSymmetries`;
  ``poses_symmetry_mapped`` counts the accepted poses that were mapped).
* Until every object the task names has been seen, the nominal (demonstration) object
  poses are assumed (``assume_nominal_objects``, default true) or nothing is adapted. A
  zero twist is sent until the first certified adaptation is in whenever the task starts at
  the robot's pose or the objects are not assumed (the nominal policy does not start where
  the robot is).
* The twist is saturated at ``max_linear_speed`` / ``max_angular_speed``; a non-finite
  result or a missing/stale ``/ee_pose`` gives a zero twist (counted, reported).
* Scheduling (when the OS permits real-time scheduling: ``CAP_SYS_NICE`` or an rtprio
  limit; otherwise everything stays normal, logged and reported): the node's threads -- the
  one that spins it (control timer, input callbacks), the DDS threads delivering ``/clock``
  and the poses, the adaptation result thread, the marker thread -- run under
  ``SCHED_FIFO`` at ``control_priority`` (default 10), the adaptation worker process below
  it at ``adaptation_priority`` (default 5): the worker never delays a twist, and both run
  ahead of the simulator, the controller and other jobs (0 = normal scheduling;
  ``control_scheduling``, ``adaptation_scheduling`` in the status;
  :mod:`emp_core.control.scheduling`). The adaptation runs in its own process
  (``adaptation_process``), so it shares no GIL with the control path; markers are built by
  one long-lived thread, off the control path.
* Hot path: rclpy's executor costs ~0.5-1 ms of Python per wake-up here, and with
  ``use_sim_time`` every ``/clock`` message is one. So the control timer's callback runs a tick
  and then, for up to ``control_burst_s`` [s] of wall time (default 0.25), serves ``/clock``
  itself from a private wait set (:class:`~emp_ros.control_burst.ControlBurst`; the messages
  read as CDR bytes and set on the node clock by :class:`~emp_ros.common.RawClockReader`) and
  runs the ticks that fall due -- on the node clock, at the multiples of the control period, as
  the timer would -- and the input polls; without ``use_sim_time`` it sleeps until the next
  tick is due. With ``use_sim_time`` a tick runs at the first ``/clock`` at or after its time,
  so ``/clock`` must come at least at ``control_rate_hz`` (the closed-loop graphs set the
  simulator's ``clock_hz`` to it; every faster message only wakes this node once more): a
  median tick gap over 1.5 periods is logged as a warning. The status report is made in the
  burst when it falls due (on its wall-clock period); markers and parameter services run
  between bursts (at most ``control_burst_s`` late); ``control_burst_s: 0`` gives every tick
  from the executor's timer. Every pose input is read as CDR bytes
  (:class:`emp_core.io.cdr.PoseStampedParser`), the twist published as pre-serialised bytes,
  the status built as plain values (:class:`~emp_core.io.diagnostics_cdr.DiagnosticRecord`,
  written as CDR bytes). Markers are built only while ``emp/markers`` has a subscriber.
* ``/emp/status`` reports the gaps between control ticks: ``max_control_gap_ms`` (wall
  clock, since start), and on the timer's own clock -- simulated time with
  ``use_sim_time``, the time base of the control period and of the twists' stamps --
  ``control_gap_ms_p50`` / ``_p99`` / ``_max_recent`` (last 1000 ticks) and
  ``control_gaps_over_2_periods`` (count since start). With ``use_sim_time`` the wall-clock
  gaps include the simulator's own slow-downs.

Multi-step tasks (task files with several segments)
---------------------------------------------------
A :class:`~emp_core.tasks.sequencer.TaskSequencer` holds one certified policy per segment. The
control timer runs its cheap activation step (segment i is active until the TCP is within
``activation_position_tol`` [m] / ``activation_orientation_tol`` [rad] of its attractor AND
of its goal at the newest object poses -- a robot at the attractor of a policy adapted to
old poses waits for the new one instead of firing the gripper in the wrong place)
and publishes the segment's ``gripper_after`` width on ``/gripper/command`` when -- and only
when -- a segment completes; the next segment activates ``gripper_dwell_s`` later (at once
without a gripper event). The adaptation worker (the child process with
``adaptation_process``) re-morphs the active segment and the ones to come; finished ones
are left alone. A segment with a robot start uses the TCP pose at its activation.
Held objects: when a segment completes with a closing gripper command (a width below half
the task's largest ``gripper_after``), its end object is held until the next opening
command (``held_at_start`` names an object in the hand from the start). While held, that
object's pose is frozen at its last pose before the grasp for the adaptation (its stream
still counts for staleness): a tracked object in the hand moves with
the robot, and a segment whose start is fixed to it (the lift after a grasp) would otherwise
be re-morphed at every pose to start where the robot already is, and stall.
``/emp/status`` reports ``active_segment``, ``n_segments`` and ``task_finished``, and of the last
update the segments re-morphed (``segments_remorphed``) and those that kept their policy because
none of their inputs moved ``segment_min_change_m`` / ``_rad`` (default 1 mm / 0.5 deg;
``segments_reused``; :mod:`emp_core.tasks.remorph`); of the re-morphed ones, those whose
inputs all moved by one rigid motion were served their last morph moved by it
(``segments_moved``: certified, equal to a morph to the solver's tolerance;
:mod:`emp_core.adapt.rigid`). ``segment_reuse: false`` re-morphs every remaining segment at
every update.

Obstacles
---------
``obstacles`` (a YAML or JSON string) lists spheres / ellipsoids, e.g.
``"[{name: ball, center: [0.5, 0.0, 0.3], radius: 0.09}]"`` (an ellipsoid gives
``axes: [a, b, c]`` and optionally ``orientation: [qx, qy, qz, qw]``; optional ``margin`` [m]
overrides ``obstacle_margin``). An entry with ``topic: true`` (or without ``center``) follows
``<obstacle_topic_prefix>/<name>/pose`` (PoseStamped, base frame); its velocity is the finite
difference of consecutive poses (low-pass filtered, zeroed when the stream is older than
``pose_max_age_s``; :mod:`emp_core.control.obstacle_tracking`); it is ignored until its first
pose. The control path modulates the linear velocity of the active policy
(:func:`emp_core.control.obstacles.modulate_impl`, reactivity ``obstacle_rho``) before
saturation (which keeps its direction). ``/emp/status`` reports ``n_obstacles`` and
``min_gamma`` (smallest distance function at the TCP; 1 = on a margin-inflated boundary).
On the command line quote the value so that rcl reads one YAML string:
``-p obstacles:="'[{name: ball, center: [0.5, 0.0, 0.3], radius: 0.09}]'"``; in a parameter
file it is a plain string.
"""

from __future__ import annotations

import functools
import math
import multiprocessing
import sys
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import Float64
from visualization_msgs.msg import MarkerArray

from emp_core.adapt.runtime import AdaptiveServer
from emp_core.control.obstacle_tracking import ObstacleSet, parse_obstacles
from emp_core.control.policy_serving import (
    ObjectSymmetries,
    PolicyHealth,
    ProgressMonitor,
    TickGaps,
    TickSchedule,
    poses_moved,
    serve_twist,
)
from emp_core.control.pose_gate import PoseInputGates
from emp_core.control.reaction import ReactionClock
from emp_core.control.scheduling import check_priorities, scheduling_of, set_control_priority
from emp_core.control.task_adapter import make_task_adapter
from emp_core.ds.serve_kernels import warm_up as warm_up_point_kernel
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.frames import FrameResolver, parse_frame_transforms
from emp_core.io.cdr import PoseStampedParser, TwistStampedEncoder
from emp_core.io.diagnostics_cdr import DiagnosticRecord
from emp_core.tasks.taskfile import load_task_file

from .common import (
    NewestJobThread,
    PolledSubscription,
    StatusReporter,
    command_qos,
    declare_parameters,
    latched_qos,
    run_node,
    sensor_qos,
    usage_text,
)
from .control_burst import ControlBurst
from .markers import policy_markers
from .policy_parameters import GATE_PARAMETERS, LIVE_PARAMETERS, PARAMETERS, SPECS, refusal

__all__ = ["PolicyNode", "make_policy_node_class", "main", "PARAMETERS", "SPECS"]

_RECENT_TICKS = 1000  # control ticks behind the status' control_gap_ms_p50/p99/max_recent


class PolicyNode(Node):
    """See the module docstring. ``counts`` holds the counters reported on ``emp/status``."""

    def __init__(self) -> None:
        super().__init__("emp_policy")
        declare_parameters(self, SPECS)
        # run-time tunables read on every control tick: cached here, refreshed by the
        # parameter callback (no get_parameter() calls in the control path)
        self._live = {n: float(self.get_parameter(n).value) for n in LIVE_PARAMETERS}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        task_file = str(g("task_file"))
        if not task_file:
            raise ValueError(
                "parameter task_file is required (a task file written by emp-extract / emp_core)"
            )
        priority = int(g("control_priority"))
        adaptation_priority = int(g("adaptation_priority"))
        check_priorities(priority, adaptation_priority)
        self.bundle = load_task_file(task_file)
        self.method = str(g("method"))
        warm_up_point_kernel()  # the compiled twist of the served policy, before the first tick
        served = make_task_adapter(
            task_file,
            self.bundle,
            self.method,
            in_process=not g("adaptation_process"),
            priority=adaptation_priority,
            niceness=int(g("adaptation_niceness")),
            position_tol=float(g("activation_position_tol")),
            orientation_tol=float(g("activation_orientation_tol")),
            dwell_s=float(g("gripper_dwell_s")),
            min_change=(
                (float(g("segment_min_change_m")), float(g("segment_min_change_rad")))
                if g("segment_reuse")
                else None
            ),
        )
        self.adapter, self.sequencer, initial = served.adapter, served.sequencer, served.initial
        self.obstacle_margin = float(g("obstacle_margin"))
        self.obstacle_rho = float(g("obstacle_rho"))
        if not self.obstacle_rho > 0:
            raise ValueError("parameter obstacle_rho must be > 0")
        self.obstacles = ObstacleSet(parse_obstacles(str(g("obstacles")), self.obstacle_margin))
        self.object_names = list(self.bundle.object_names)
        self.symmetries = ObjectSymmetries(
            str(g("object_symmetries")),
            self.object_names,
            self.bundle.nominal_object_poses,
            float(g("symmetry_hysteresis")),
            task_groups=self.bundle.symmetries,
        )
        self.reaction = ReactionClock(self.adapter)  # frame -> twist stamps (status)
        self.server = AdaptiveServer(self.reaction, initial)
        self._initial_policy = initial
        self._await_first_adaptation = bool(
            self.bundle.needs_robot_start or not g("assume_nominal_objects")
        )
        base_frame = str(g("base_frame"))
        self._base_frame = base_frame
        self.frames = FrameResolver(
            base_frame,
            parse_frame_transforms(str(g("frame_transforms")), base_frame),
            accept_empty=bool(g("accept_empty_frame_id")),
        )
        # /ee_pose: frame and stamp rules; its stamp may be ee_pose_timeout_s old (off with
        # pose_max_age_s <= 0, as for the object poses: replaying a bag on another clock)
        self.inputs = PoseInputGates(
            self.object_names,
            self.obstacles.tracked_names,
            max_age=g("pose_max_age_s"),
            max_future=float(g("pose_max_future_s")),
            max_jump_m=g("max_pose_jump_m"),
            max_jump_rad=g("max_pose_jump_rad"),
            confirm_after=int(g("jump_confirm_count")),
            ee_timeout=float(g("ee_pose_timeout_s")),
        )
        self.gates, self.obstacle_gates = self.inputs.objects, self.inputs.obstacles
        self.health = PolicyHealth(int(g("max_consecutive_failures")), float(g("control_stall_s")))
        self.progress = ProgressMonitor(
            float(g("stall_window_s")),
            (float(g("stall_min_progress_m")), float(g("stall_min_progress_rad"))),
            (float(g("activation_position_tol")), float(g("activation_orientation_tol"))),
        )
        self._driving = False  # the last control tick served the policy's twist
        self.object_poses: dict[str, np.ndarray] = {}
        # multi-step: the object in the gripper (its pose frozen while held)
        self.held_object: str | None = str(g("held_at_start")) or None
        if self.held_object is not None and self.held_object not in self.bundle.object_names:
            raise ValueError(f"held_at_start: {self.held_object!r} is not an object of the task")
        widths = [s.gripper_after for s in self.bundle.segments if s.gripper_after is not None]
        self._closed_below = 0.5 * max(widths) if widths else 0.0
        if g("assume_nominal_objects"):
            self.object_poses = {
                n: np.array(p) for n, p in self.bundle.nominal_object_poses.items()
            }
        self.last_submitted: dict[str, np.ndarray] | None = None
        self.ee_pose: np.ndarray | None = None
        self.ee_time = -np.inf
        self.ee_wall: float | None = None  # steady-clock arrival of the last /ee_pose
        self.robot_start_pose: np.ndarray | None = None
        self.counts = {
            "twists": 0,
            "zero_twist_no_pose": 0,
            "non_finite": 0,
            "saturated": 0,
            "poses_accepted": 0,
            "poses_rejected": 0,
            "zero_twist_waiting": 0,
            "gripper_commands": 0,
            "held_poses_frozen": 0,
            "obstacle_poses": 0,
            "control_gaps_over_2_periods": 0,
            "poses_symmetry_mapped": 0,
            "ee_poses_rejected": 0,
            "obstacle_poses_rejected": 0,
        }
        self.last_warn: dict[str, float] = {}
        self.control_period = 1.0 / float(g("control_rate_hz"))
        self.gaps = TickGaps(self.control_period, _RECENT_TICKS)

        self.twist_pub = self.create_publisher(TwistStamped, "emp/desired_twist", command_qos())
        self.marker_pub = self.create_publisher(
            MarkerArray, "emp/markers", latched_qos(depth=1)
        )
        self.gripper_pub = self.create_publisher(Float64, "gripper/command", command_qos())
        # Pose inputs are polled (PolledSubscription): /ee_pose at every control tick, the
        # object and obstacle poses at input_rate_hz -- a flood on any of them is dropped
        # by DDS (keep-last 1) and never reaches Python (module docstring, "Inputs").
        self._ee_sub = PolledSubscription(self, PoseStamped, "ee_pose", sensor_qos(1), raw=True)
        self._ee_parser = PoseStampedParser()
        prefix = str(g("object_topic_prefix")).rstrip("/")
        oprefix = str(g("obstacle_topic_prefix")).rstrip("/")
        # read as CDR bytes too, one parser per stream (it keeps the stream's frame id)
        self._pose_inputs = [
            (PolledSubscription(self, PoseStamped, f"{prefix}/{n}/pose", sensor_qos(1), raw=True),
             functools.partial(self._on_object_pose, n, PoseStampedParser()))
            for n in self.object_names
        ] + [
            (PolledSubscription(self, PoseStamped, f"{oprefix}/{n}/pose", sensor_qos(1), raw=True),
             functools.partial(self._on_obstacle_pose, n, PoseStampedParser()))
            for n in self.obstacles.tracked_names
        ]
        input_rate = float(g("input_rate_hz"))
        if not input_rate > 0:
            raise InvalidInputError(f"input_rate_hz must be > 0, got {input_rate}")
        self._twist_enc = TwistStampedEncoder(str(g("base_frame")))
        self._twist_handle = self.twist_pub.handle
        self._twist_buf = np.zeros(6)
        self._clock_handle = self.get_clock().handle
        self._tick_schedule = TickSchedule(max(1, round(self.control_period * 1e9)))
        self._input_schedule = TickSchedule(max(1, round(1e9 / input_rate)))
        self.create_timer(self.control_period, self._on_control)
        self._input_timer = self.create_timer(1.0 / input_rate, self._poll_inputs)
        # status on the steady clock: it keeps reporting when simulated time stops
        self.status = StatusReporter(
            self, "emp/status", 1.0 / float(g("status_rate_hz")), self._status_report
        )
        burst_s = float(g("control_burst_s"))
        self._burst = None if burst_s <= 0.0 else ControlBurst(
            self, self.status, burst_s, self._step_if_due,
            lambda: self._tick_schedule.next_ns, self._now_ns,
        )  # fmt: skip
        # markers are built off the control path, by one long-lived thread
        self._markers = NewestJobThread(
            lambda job: self.marker_pub.publish(policy_markers(*job)),
            "emp-markers",
            lambda exc: self._warn("markers", f"marker generation failed: {exc}", 10.0),
        )
        self.create_timer(1.0 / float(g("marker_rate_hz")), self._publish_markers)
        if self.object_poses and not self.bundle.needs_robot_start:
            self._maybe_submit(force=True)
        # run_node spins this node in the constructing thread; the workers exist by now
        self.control_scheduling = set_control_priority(priority)
        workers = [p for p in multiprocessing.active_children() if p.name == "emp-adapt-worker"]
        self.adaptation_scheduling = (
            ",".join(scheduling_of(p.pid) for p in workers) if workers else "in-process"
        )
        self.get_logger().info(
            f"control thread scheduling: {self.control_scheduling}; adaptation worker: "
            f"{self.adaptation_scheduling}"
        )
        self.get_logger().info(
            f"loaded task {task_file}: objects {self.object_names}, method {g('method')}, "
            f"{self.bundle.n_segments} segment(s), K={initial.n_components}, "
            f"{len(self.obstacles)} obstacle(s)"
        )

    # -------------------------------------------------------------- parameters
    def _on_set_parameters(self, params):
        """Apply a runtime parameter at once, or refuse it with a reason (never ignore it).

        rclpy has already enforced the descriptors (read-only, ranges); what is left are
        the rules ranges cannot say. Read-only parameters are refused by rclpy after start.
        """
        refused = refusal(params)
        if refused is not None:
            return refused
        result = SetParametersResult
        if not hasattr(self, "bundle"):
            return result(successful=True)  # declaration time: read in __init__
        for p in params:
            if p.name in LIVE_PARAMETERS:
                self._live[p.name] = float(p.value)
            if p.name == "status_rate_hz":
                self.status.timer.timer_period_ns = int(1e9 / float(p.value))
            elif p.name in GATE_PARAMETERS:
                self.inputs.configure(**{GATE_PARAMETERS[p.name]: p.value})
        return result(successful=True)

    def _now(self) -> float:
        return self._now_ns() * 1e-9

    def _warn(self, key: str, text: str, period: float = 2.0) -> None:
        t = time.monotonic()
        if t - self.last_warn.get(key, -np.inf) > period:
            self.last_warn[key] = t
            self.get_logger().warning(text)

    # -------------------------------------------------------------- inputs
    def _decode(self, parser, gate, raw: bytes, what: str):
        """(sec, nanosec, frame_id, pose as 7 floats) of a pose message's CDR bytes, or None
        (counted as an ``undecodable`` refusal of ``gate``)."""
        try:
            return parser.parse_values(raw)
        except InvalidInputError as exc:
            gate.reject(f"undecodable: {exc}")
            self._warn(f"cdr-{what}", f"{what}: undecodable message ({exc})")
            return None

    def _gate(self, gate, frame: str, pose, stamp: float, what: str, now: float):
        """Frame, then the gate's rules, for a pose (its 7 floats) in ``frame`` stamped ``stamp``
        [s], at ``now`` [s] on the node clock: the accepted pose (7,) in the base frame, or
        None."""
        why = self.frames.refusal(frame)
        if why:
            gate.reject(why)
            self._warn(f"frame-{what}", f"{what}: pose rejected ({why})", 5.0)
            return None
        if frame != self._base_frame:  # in the base frame the gate reads the floats
            d = gate.check(self.frames.to_base(pose, frame), stamp, now, time.monotonic())
        else:
            d = gate.check_values(pose, stamp, now, time.monotonic())
        if not d.accepted:
            self._warn(f"pose-{what}", f"{what}: pose rejected ({d.reason})")
            return None
        return d.pose

    def _poll_inputs(self) -> None:
        for sub, handle in self._pose_inputs:
            msg = sub.take_latest()
            if msg is not None:
                handle(msg)

    def _on_ee_pose(self, raw: bytes, now: float) -> None:
        """One /ee_pose, as CDR bytes (decoded here: rclpy's message objects cost ~50 us), at
        ``now`` [s] on the node clock."""
        m = self._decode(self._ee_parser, self.inputs.ee, raw, "/ee_pose")
        p = None if m is None else self._gate(
            self.inputs.ee, m[2], m[3], m[0] + 1e-9 * m[1], "/ee_pose", now
        )
        if p is None:
            self.counts["ee_poses_rejected"] += 1
            return
        self.ee_pose = p
        self.ee_time = now
        self.ee_wall = time.monotonic()
        if self.robot_start_pose is None:
            self.robot_start_pose = p.copy()
            if self.bundle.needs_robot_start:
                self._maybe_submit(force=True)

    def _on_object_pose(self, name: str, parser, raw: bytes) -> None:
        what = f"object '{name}'"
        m = self._decode(parser, self.gates[name], raw, what)
        stamp = 0.0 if m is None else m[0] + 1e-9 * m[1]  # = stamp_to_sec of the message
        accepted = None if m is None else self._gate(
            self.gates[name], m[2], m[3], stamp, what, self._now()
        )
        if accepted is None:
            self.counts["poses_rejected"] += 1
            return
        self.counts["poses_accepted"] += 1
        self.reaction.note_stamp(stamp)
        if name == self.held_object:
            self.counts["held_poses_frozen"] += 1
            return  # in the hand: frozen at its grasp pose (module docstring)
        pose, mapped = self.symmetries.map(name, accepted)
        if mapped:
            self.counts["poses_symmetry_mapped"] += 1
        self.object_poses[name] = pose
        self._maybe_submit()

    def _maybe_submit(self, force: bool = False) -> None:
        if any(n not in self.object_poses for n in self.object_names):
            return
        if self.bundle.needs_robot_start and self.robot_start_pose is None:
            return
        if not force and self.last_submitted is not None:
            dm, dr = self._live["min_pose_change_m"], self._live["min_pose_change_rad"]
            if not poses_moved(self.object_poses, self.last_submitted, self.object_names, dm, dr):
                return
        self.last_submitted = {n: p.copy() for n, p in self.object_poses.items()}
        if self.sequencer is not None and self.method != "nominal":
            # a segment completes only at its goal for these poses (not at a stale attractor)
            self.sequencer.set_object_poses(self.last_submitted)
        robot_pose = self.robot_start_pose
        if self.sequencer is not None and self.sequencer.activation_pose is not None:
            robot_pose = self.sequencer.activation_pose  # start of the active segment
        self.reaction.submitted(self.last_submitted)
        self.server.submit(self.last_submitted, robot_pose=robot_pose)

    # -------------------------------------------------------------- obstacles
    def _on_obstacle_pose(self, name: str, parser, raw: bytes) -> None:
        what, gate = f"obstacle '{name}'", self.obstacle_gates[name]
        m = self._decode(parser, gate, raw, what)
        p = None if m is None else self._gate(gate, m[2], m[3], m[0] + 1e-9 * m[1], what, self._now())
        if p is None:
            self.counts["obstacle_poses_rejected"] += 1
            return
        # the gate normalised the quaternion
        self.obstacles.update(name, p, self.obstacle_gates[name].last_time)
        self.counts["obstacle_poses"] += 1

    # -------------------------------------------------------------- control path
    def _on_control(self) -> None:
        """The control timer: a tick; with ``control_burst_s`` the ticks that follow too."""
        if self._burst is None:
            self._control_tick(self._now_ns())
            return
        self._step_if_due()
        try:
            self._burst.serve()
        finally:
            self._input_timer.reset()  # the burst polled the inputs

    def _step_if_due(self, now_ns: int | None = None) -> None:
        """The input poll and the control tick due at ``now_ns`` [ns] (default: clock's now)."""
        if now_ns is None:
            now_ns = self._now_ns()
        if self._input_schedule.due(now_ns):
            self._poll_inputs()
        if self._tick_schedule.due(now_ns):
            self._control_tick(now_ns)

    def _now_ns(self) -> int:
        with self._clock_handle:  # = get_clock().now(), without building a Time object
            return self._clock_handle.get_now().nanoseconds

    def _control_tick(self, now_ns: int) -> None:
        now_s = now_ns * 1e-9
        # gaps on the wall clock and on the timer's own clock (simulated time with
        # use_sim_time): the stamps' time base
        if self.gaps.tick(time.perf_counter(), now_s):
            self.counts["control_gaps_over_2_periods"] += 1
        ee_raw = self._ee_sub.take_latest()
        if ee_raw is not None:
            self._on_ee_pose(ee_raw, now_s)  # sim time: only this thread moves the clock
        twist = self._twist_buf
        twist[:] = 0.0
        if (
            self.sequencer is None
            and self._await_first_adaptation
            and self.server.policy is self._initial_policy
        ):
            # the nominal policy neither starts at the robot nor knows the objects yet:
            # hold still until the first certified adaptation is in
            self.counts["zero_twist_waiting"] += 1
            self._driving = False
        elif self.ee_pose is not None and now_s - self.ee_time <= self._live["ee_pose_timeout_s"]:
            outcome, error = serve_twist(
                self._select_policy,
                self.ee_pose,
                self.obstacles.active,
                self.obstacle_rho,
                self._live["max_linear_speed"],
                self._live["max_angular_speed"],
                twist,
            )
            self._driving = outcome in ("ok", "saturated")
            if outcome == "failed":
                self._warn("vel", f"policy evaluation failed: {error}")
            elif outcome != "ok":
                self.counts[outcome] += 1  # non_finite, saturated
        else:
            self._driving = False
            self.counts["zero_twist_no_pose"] += 1
        sec, nanosec = divmod(now_ns, 1_000_000_000)
        handle = self._twist_handle  # = twist_pub.publish(bytes), without its type tests
        with handle:
            handle.publish_raw(self._twist_enc.encode(sec, nanosec, twist))
        self.counts["twists"] += 1
        self.reaction.served(self.server.policy, now_s)

    def _served_policy(self):
        """The policy the control timer serves now (the active segment's for a multi-step
        task), without the activation step."""
        return self.server.policy if self.sequencer is None else self.sequencer.current_policy

    def _select_policy(self):
        return self.server.policy if self.sequencer is None else self._sequence_step()

    def _sequence_step(self):
        """Activation step of a multi-step task; returns the active segment's policy."""
        seq = self.sequencer
        res = seq.step_impl(self.ee_pose, self._now())
        for e in res.events:
            m = Float64()
            m.data = float(e.width)
            self.gripper_pub.publish(m)
            self.counts["gripper_commands"] += 1
            self.get_logger().info(f"segment {e.segment} done: gripper -> {e.width:.3f} m")
            if float(e.width) < self._closed_below:
                self.held_object = self.bundle.segments[e.segment].task.end.object
                self.get_logger().info(f"holding '{self.held_object}': its pose is frozen")
            else:
                self.held_object = None
        if res.switched and not res.finished and not seq.waiting:
            self.get_logger().info(f"segment {res.active_segment} active")
            self._maybe_submit(force=True)
        return seq.current_policy

    # -------------------------------------------------------------- reporting
    def _min_gamma(self) -> str:
        gamma = None if self.ee_pose is None else self.obstacles.min_gamma(self.ee_pose[:3])
        return "" if gamma is None else f"{gamma:.4f}"

    def _health(self, st, stale: list[str]) -> tuple[int, str, dict[str, str]]:
        """(level, message, extra values) of the status (:class:`PolicyHealth`)."""
        ee_age = None if self.ee_wall is None else time.monotonic() - self.ee_wall
        last_tick = self.gaps.last_wall
        tick_age = None if last_tick is None else time.perf_counter() - last_tick
        rejections = self.inputs.rejections()
        policy = self._served_policy()
        finished = self.sequencer is not None and self.sequencer.finished
        self.progress.update(
            self._now(),
            self.ee_pose,
            None if policy is None or finished else policy.attractor_pose,
            getattr(self.adapter, "active_segment", 0),
            self._driving,
        )
        level, message = self.health.assess(
            ee_age=ee_age,
            ee_timeout_s=self._live["ee_pose_timeout_s"],
            tick_age=tick_age,
            consecutive_failures=st.consecutive_failures,
            last_error=st.last_error,
            stale=stale,
            late_ticks=self.counts["control_gaps_over_2_periods"],
            rejections=rejections,
            stalled=self.progress.message,
        )
        stalled_s, (goal_m, goal_rad) = self.progress.stalled_s, self.progress.distance
        extra = {
            "no_progress_s": "" if stalled_s is None else f"{stalled_s:.2f}",
            "goal_distance_m": "" if math.isnan(goal_m) else f"{goal_m:.4f}",
            "goal_angle_rad": "" if math.isnan(goal_rad) else f"{goal_rad:.4f}",
            "ee_pose_age_s": "" if ee_age is None else f"{ee_age:.3f}",
            "control_tick_age_s": "" if tick_age is None else f"{tick_age:.3f}",
            "consecutive_failures": str(st.consecutive_failures),
            **{f"rejected_by_reason_{k}": str(v) for k, v in rejections.items()},
            "input_messages_dropped": str(
                self._ee_sub.dropped + sum(sub.dropped for sub, _ in self._pose_inputs)
            ),
            **self.reaction.status(),
        }
        return level, message, extra

    def _status_report(self) -> list[DiagnosticRecord]:
        self.obstacles.expire(self._now(), self._live["pose_max_age_s"])
        st = self.server.stats()
        now = self._now()
        wall = time.monotonic()
        stale = [n for n in self.object_names if self.gates[n].is_stale(now, wall)]
        level, message, extra = self._health(st, stale)
        report = getattr(self.server.last_result, "report", None)
        cert = getattr(report, "certificate", None)
        values = {
            "policy_version": st.version,
            "adaptations": st.adaptations,
            "adaptation_failures": st.failures,
            "coalesced": st.coalesced,
            "adaptation_rate_hz": f"{st.rate_hz:.2f}",
            "adaptation_latency_ms": f"{st.last_latency_s * 1e3:.2f}",
            "max_adaptation_latency_ms": f"{st.max_latency_s * 1e3:.2f}",
            "last_error": st.last_error,
            "certified": "" if cert is None else str(bool(getattr(cert, "ok", False))),
            "stale_objects": ",".join(stale),
            "held_object": self.held_object or "",
            "max_control_gap_ms": f"{self.gaps.max_wall_gap * 1e3:.2f}",
            **self.gaps.recent_values(),
            "control_scheduling": self.control_scheduling,
            "adaptation_scheduling": self.adaptation_scheduling,
            "active_segment": str(getattr(self.adapter, "active_segment", 0)),
            "n_segments": self.bundle.n_segments,
            "task_finished": "" if self.sequencer is None else str(self.sequencer.finished),
            "segments_remorphed": ",".join(str(k) for k in getattr(report, "adapted", ())),
            "segments_reused": ",".join(str(k) for k in getattr(report, "reused", ())),
            "segments_moved": ",".join(str(k) for k in getattr(report, "moved", ())),
            "n_obstacles": len(self.obstacles.active),
            "min_gamma": self._min_gamma(),
            **{k: v for k, v in self.counts.items()},
            **{
                f"rejected_{n}": sum(self.gates[n].rejected.values()) for n in self.object_names
            },
            **extra,
        }
        self._check_tick_rate(str(values["control_gap_ms_p50"]))
        pairs = [(k, str(v)) for k, v in values.items()]  # no message objects: plain values
        return [DiagnosticRecord(level, "emp_policy", message, "emp", pairs)]

    def _check_tick_rate(self, p50_ms: str) -> None:
        """Warn when the ticks come slower than the control rate (module docstring)."""
        period_ms = 1e3 * self.control_period
        if p50_ms and float(p50_ms) > 1.5 * period_ms:
            self._warn(
                "tick-rate",
                f"control ticks come every {p50_ms} ms (median), not every {period_ms:.2f} ms: "
                "with use_sim_time a tick waits for a /clock message -- is /clock slower than "
                "control_rate_hz (the simulator's clock_hz)?",
                30.0,
            )

    def _publish_markers(self) -> None:
        # The predicted path is a rollout (~10 ms of Python): the marker thread builds and
        # publishes it, so the control timer is never held up by it (the GIL switch
        # interval is 0.5 ms, see main()). A job not started yet is replaced by the newest.
        # Nobody listening: nothing is built (a late subscriber gets the next period's).
        if self.marker_pub.get_subscription_count() == 0:
            return
        policy = self._served_policy()
        pose = None if self.ee_pose is None else self.ee_pose.copy()
        frame = self.get_parameter("base_frame").value
        stamp = self.get_clock().now().to_msg()
        self._markers.submit((policy, pose, frame, stamp))

    def close(self) -> None:
        for sub in [self._ee_sub, *(sub for sub, _ in self._pose_inputs)]:
            sub.destroy()
        self._markers.close(2.0)
        self.server.close()
        close = getattr(self.adapter, "close", None)
        if callable(close):
            close()


def make_policy_node_class() -> type[PolicyNode]:
    """:class:`PolicyNode` (the factory of the time its rclpy imports were deferred)."""
    return PolicyNode


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``emp-policy``; accepts standard ``--ros-args``."""
    sys.setswitchinterval(5e-4)  # keep the control timer responsive while the worker adapts
    return run_node(PolicyNode, argv, usage=usage_text(__doc__, "emp-policy", SPECS))


if __name__ == "__main__":
    sys.exit(main())

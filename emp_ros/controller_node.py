"""Passive DS impedance controller node: desired twist + joint states -> joint torques.

Run: ``emp-controller`` (or ``python -m emp_ros.controller_node``), with standard ``--ros-args``
(``--params-file config/controller.yaml``, ``-p use_sim_time:=true``, ``-r`` remaps).

Topics (relative names, all remappable; QoS chosen for compatibility and purpose)
--------------------------------------------------------------------------------
subscribes
  ``joint_states`` (sensor_msgs/JointState): reliable keep-last 1 (``joint_states_reliability``
  = best_effort for sensor-data publishers). Joints matched by name (``joint_names``).
  ``emp/desired_twist`` (geometry_msgs/TwistStamped): best effort keep-last 1 (matches both
  reliable and best-effort publishers); frame ``fr3_link0`` or empty; linear [m/s] and angular
  [rad/s] velocity of the TCP, both in the base frame.
publishes
  ``effort_controller/commands`` (std_msgs/Float64MultiArray): reliable keep-last 1, 7 torques
  [N m]: gravity included with ``gravity_compensation`` true (the simulator), excluded with false
  (libfranka / franka_ros2 add gravity themselves; ``config/fr3_franka_ros2.yaml``,
  ``docs/real_robot.md``).
  ``ee_pose`` (geometry_msgs/PoseStamped) and ``ee_twist`` (geometry_msgs/TwistStamped):
  reliable keep-last 1 (reliable and best-effort readers both match); the TCP
  ``fr3_hand_tcp`` (URDF ``panda_hand_tcp``) in ``fr3_link0`` from pinocchio FK, and its twist
  J dq (base frame), every ``publish_divider``-th tick while the topic has a subscriber (the
  counts are read at each status report).
  ``emp/status`` (diagnostic_msgs/DiagnosticArray): reliable transient-local keep-last 1.

Behaviour
---------
* Every JointState is answered by exactly one torque command, straight from the subscription
  callback (so a lockstep simulator never waits on a timer). The command carries the stamp of
  the state it answers in ``layout.dim[0]`` (label ``stamp``, size = sec, stride = nanosec),
  the exact-matching convention of ``sim/sim_node.py``. The torque is computed by
  :class:`emp_core.control.impedance.PassiveDsImpedance` on the rigid-body terms of
  :class:`emp_core.robot.model.RobotModel` (compiled, :mod:`emp_core.robot.dynamics_kernel`;
  pinocchio without numba); ``ee_pose``/``ee_twist`` are stamped with the joint state's stamp
  (the measurement they describe).
* Watchdog: a twist older than ``watchdog_timeout`` [s] of the node clock (sim time with
  ``use_sim_time``) -- or none yet -- switches to *hold*: zero desired velocity plus a weak
  Cartesian spring (``hold_linear_stiffness``, ``hold_angular_stiffness``) to the pose latched at
  the switch, and the linear damping raised to ``hold_damping`` (a brake for a moving arm).
  The DS impedance alone only damps, so without that spring the arm would not hold a pose
  against model errors or pushes. A fresh twist resumes tracking.
* Non-finite or wrongly framed twists are rejected (counted); twists faster than
  ``max_linear_speed`` / ``max_angular_speed`` are scaled down (counted). A non-finite joint
  state or torque is answered with gravity compensation only (counted), never a NaN: the
  torque above gravity goes to 0 at the rate limit, not in one jump.
* Guards and limits (:mod:`emp_core.control.impedance`), all on the torque above gravity u = tau - g
  (what libfranka's torque interface takes): a joint within ``joint_velocity_margin`` of
  ``joint_velocity_limits`` (FR3 dq_max) gets no torque driving it faster and a brake
  (``velocity_limited_ticks``); ``torque_rate_limit`` bounds the change of u per command to
  ``torque_rate_limit * control_period`` (libfranka aborts a command whose rate exceeds
  1000 N m/s); ``torque_limits`` bound the joint torque (and, without gravity compensation, the
  command itself); joints within ``joint_limit_margin`` of an FR3 position limit are pushed
  back. Hits are counted.
* Every parameter has a descriptor (description with its unit, range, read-only flag;
  :data:`SPECS`, ``ros2 param describe``); rclpy refuses out-of-range and read-only updates with
  a reason, :func:`validate_parameters` the rest, and an accepted set is applied whole. Model
  and wiring parameters (``urdf_path``, ``finger_position``, ``urdf_tcp_frame``,
  ``joint_names``, ``gravity_compensation``, ``joint_states_reliability``) are read-only after
  start. Defaults: :data:`SPECS` (mirrored by ``config/controller.yaml``).

Hot path
--------
rclpy's message objects and its executor's generic wait each cost a few hundred us per tick
on a 2-core machine, more than the control law itself. So ``joint_states`` is subscribed raw
and decoded by :mod:`emp_core.io.cdr`, the torque command and ``ee_pose``/``ee_twist`` are
published as pre-serialised bytes, and after answering a state the callback keeps waiting
for ``joint_states`` directly on a private wait set for up to ``lockstep_burst_s`` [s] (0
disables it), making the status report there when it falls due; parameter services run
between bursts (so a parameter change waits up to one burst). A state with the byte
layout of the last one decoded (length, frame id, names in the configured order) goes from its
message bytes to the command's bytes in one compiled call -- the rigid-body terms, the law,
the limits (:meth:`emp_core.control.impedance.PassiveDsImpedance.step_fused_bytes`); any other
state is decoded first, and a state that call refuses (not finite, say) takes that path too,
so it is answered the same way. The three tick times are recorded in one call. Nothing else
wakes the loop: when a joint state comes, the newest ``emp/desired_twist`` (raw,
:class:`emp_core.io.cdr.TwistStampedParser`; a polled keep-last 1 reader) is read first -- on
the node clock it arrived at, which moves only with ``/clock`` at the states -- then the
newest ``/clock`` (``use_sim_time``, as bytes), before the node clock is used, so the twist
ages are on a clock at most one ``/clock`` period behind the state.

Status (``emp/status`` and the standard ``/diagnostics``, name ``controller``, every
``status_period`` of WALL time -- a steady-clock timer, so it keeps reporting when joint states or
``/clock`` stop -- and on every watchdog change): level OK (tracking), WARN (hold or waiting, or
joint states late: stamp gaps over 2 ``control_period`` since the last report), ERROR (no
``joint_states`` for ``joint_state_timeout_s`` of wall time -- the simulator or robot is gone and
no torque is being commanded -- or a fallback since the last report); values ``watchdog`` (waiting,
active or hold), ``compute_us_p50/p99`` (state received -> torque ready),
``tick_time_us_p50/p99/max`` (-> torque published), ``tick_cpu_us_p50/p99`` (thread CPU time of the
same span), over the last 2000 ticks; ``max_torque_ratio`` (max |tau| / limit), ``hold_pose``,
``hold_error_m``, ``limit_hits`` (= ``saturated_ticks`` + ``rate_limited_ticks``), ``ticks``,
``fallbacks``, ``twists``, ``rejected_twists``, ``clipped_twists``, ``watchdog_trips``,
``late_states``, ``joint_state_age_s`` (wall time since the last joint state).
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from emp_core.control.impedance import PassiveDsImpedance
from emp_core.control.torque_loop import (
    HoldWatchdog,
    JointOrder,
    TickTimes,
    controller_health,
    guard_twist,
)
from emp_core.exceptions import InvalidInputError
from emp_core.io.cdr import (
    Float64ArrayEncoder,
    JointStateParser,
    PoseStampedEncoder,
    TwistStampedEncoder,
    TwistStampedParser,
)
from emp_core.io.diagnostics_cdr import DiagnosticRecord
from emp_core.robot.model import RobotModel

from .common import (
    PolledSubscription,
    RawClockReader,
    StatusReporter,
    SubscriptionWaitSet,
    command_qos,
    declare_parameters,
    run_node,
    sensor_qos,
    usage_text,
)
from .controller_parameters import (
    PARAMETERS,
    READ_ONLY_PARAMETERS,
    SPECS,
    checked_parameter_set,
    gains_from_parameters,
    validate_parameters,
)

__all__ = [
    "PARAMETERS",
    "SPECS",
    "READ_ONLY_PARAMETERS",
    "ControllerNode",
    "gains_from_parameters",
    "validate_parameters",
    "make_controller_node_class",
    "main",
]

class ControllerNode(Node):
    """See the module docstring. ``counts`` holds the counters reported on ``emp/status``."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("controller", **kwargs)
        values = declare_parameters(self, SPECS)
        validate_parameters(values)
        self._values = values
        self.model = RobotModel(
            values["urdf_path"] or None,
            finger_position=values["finger_position"],
            tcp_frame=values["urdf_tcp_frame"],
        )
        self.controller = PassiveDsImpedance(gains_from_parameters(values))
        #: the whole tick as one compiled call when both the terms and the law are compiled
        self._fused = self.model.compiled and self.controller.fused
        self._chain = self.model.kernel_parameters
        self._apply_runtime(values)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.counts = {
            "ticks": 0,
            "fallbacks": 0,
            "saturated_ticks": 0,
            "rate_limited_ticks": 0,
            "velocity_limited_ticks": 0,
            "twists": 0,
            "rejected_twists": 0,
            "clipped_twists": 0,
            "watchdog_trips": 0,
            "late_states": 0,
        }
        self.watchdog = HoldWatchdog()
        self.max_torque_ratio = 0.0
        self._twist = np.zeros(6)
        self._zero_twist = np.zeros(6)
        self._twist_ns: int | None = None
        self._joints = JointOrder(
            values["joint_names"],
            on_missing=lambda missing: self._warn("names", f"joint_states lacks joints {missing}"),
        )
        self._last_gravity = np.zeros(7)
        self._last_pose = np.full(7, math.nan)
        self._js_wall: float | None = None  # perf_counter time of the last joint state
        self._last_state_ns: int | None = None
        self._late_reported = 0
        self._last_warn: dict[str, float] = {}
        # per tick, in one call: wall time state received -> torque ready (no DDS), -> torque
        # published, and the CPU time of that span (robust to a busy machine)
        self._times = TickTimes(columns=3)
        self._torque_limits = np.array(values["torque_limits"], dtype=float)
        self._inv_torque_limits = 1.0 / self._torque_limits

        # Hot-path messages are (de)serialised by hand (emp_core.io.cdr). The torque command is
        # tagged with the stamp it answers (sim/sim_node.py lockstep convention).
        self._parser = JointStateParser()
        self._cmd_enc = Float64ArrayEncoder(7, label="stamp")
        self._cmd_buf, self._cmd_data_at = self._cmd_enc.buffer, self._cmd_enc.data_offset
        self._make_encoders()
        self._ee_valid = False
        self._ee_vel = np.zeros(6)
        self._ee_jacobian: np.ndarray | None = None  # J, dq of the tick (None: _ee_vel is J dq)
        self._ee_dq = np.zeros(7)
        # ee_pose / ee_twist go out while read (subscriber counts, refreshed by the status
        # timer): a publication nobody takes costs its encoding and the DDS write per tick
        self._ee_pose_read = self._ee_twist_read = True
        self._cmd_pub = self.create_publisher(
            Float64MultiArray, "effort_controller/commands", command_qos(1)
        )
        # reliable keep-last 1: default-QoS (reliable) readers such as RViz match too, and a
        # best-effort reader (the policy) still gets every message it can take
        self._pose_pub = self.create_publisher(PoseStamped, "ee_pose", command_qos(1))
        self._ee_twist_pub = self.create_publisher(TwistStamped, "ee_twist", command_qos(1))
        # Reliable by default: in lockstep a lost state stalls the loop until the simulator's
        # timeout (best_effort for sensor-data publishers, which a reliable reader rejects).
        js_qos = (
            command_qos(1)
            if values["joint_states_reliability"] == "reliable"
            else sensor_qos(1)
        )
        self._js_sub = self.create_subscription(
            JointState, "joint_states", self._on_joint_state_sub, js_qos, raw=True
        )
        # read at each joint state (newest wins), never a wake-up of its own (module docstring)
        self._twist_sub = PolledSubscription(
            self, TwistStamped, "emp/desired_twist", sensor_qos(1), raw=True
        )
        self._twist_parser = TwistStampedParser()
        self._clock_reader = RawClockReader(self)
        self._fast = SubscriptionWaitSet(self.context, 1)
        self._clock_handle = self.get_clock().handle
        # Status on the steady clock: it keeps flowing when joint states or /clock stop.
        self.status = StatusReporter(
            self, "emp/status", float(values["status_period"]), self._status_report
        )
        self.get_logger().info(
            f"controller ready: URDF {self.model.urdf_path.name}, fingers at "
            f"{self.model.finger_position} m, watchdog {self._watchdog_ns * 1e-9:.3f} s, "
            f"use_sim_time={self.get_parameter('use_sim_time').value}"
        )

    @property
    def mode(self) -> str:
        """``"waiting"`` (no twist yet), ``"active"`` (tracking) or ``"hold"``."""
        return self.watchdog.mode

    @property
    def hold_pose(self) -> np.ndarray | None:
        """The latched TCP pose (7,) while not tracking, else None."""
        return self.watchdog.hold_pose

    @hold_pose.setter
    def hold_pose(self, pose: np.ndarray | None) -> None:
        self.watchdog.hold_pose = pose

    # ------------------------------------------------------------------ parameters
    def _apply_runtime(self, values: dict[str, Any]) -> None:
        self._watchdog_ns = int(float(values["watchdog_timeout"]) * 1e9)
        self._js_timeout_s = float(values["joint_state_timeout_s"])
        self._control_period_ns = int(float(values["control_period"]) * 1e9)
        if hasattr(self, "status"):
            self.status.timer.timer_period_ns = int(float(values["status_period"]) * 1e9)
        self._max_v = float(values["max_linear_speed"])
        self._max_w = float(values["max_angular_speed"])
        self._divider = int(values["publish_divider"])
        self._base_frame = str(values["base_frame"])
        self._burst_s = float(values["lockstep_burst_s"])

    def _on_set_parameters(self, params):
        """Apply a parameter set whole, or refuse it whole with a reason (never drop one).

        rclpy has already enforced the descriptors (read-only after start, ranges); this
        checks the rest (:func:`validate_parameters`) and applies every runtime value.
        """
        result, new, gains = checked_parameter_set(self._values, params)
        if new is None or gains is None:
            return result
        self._values = new
        self.controller.gains = gains
        self._torque_limits = np.array(new["torque_limits"], dtype=float)
        self._inv_torque_limits = 1.0 / self._torque_limits
        self._apply_runtime(new)
        self._make_encoders()
        return result

    def _make_encoders(self) -> None:
        self._pose_enc = PoseStampedEncoder(self._base_frame)
        self._twist_enc = TwistStampedEncoder(self._base_frame)

    def _warn(self, key: str, text: str, period: float = 2.0) -> None:
        t = time.monotonic()
        if t - self._last_warn.get(key, -math.inf) > period:
            self._last_warn[key] = t
            self.get_logger().warning(text)

    # ------------------------------------------------------------------ inputs
    def _on_twist(self, msg) -> None:
        """A desired twist as a geometry_msgs/TwistStamped object."""
        t = msg.twist
        tw = np.array([t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z])
        self._accept_twist(tw, msg.header.frame_id)

    def _on_twist_raw(self, raw: bytes) -> None:
        """The subscription callback: CDR bytes (rclpy's message object costs ~30-80 us)."""
        try:
            _, _, frame, tw = self._twist_parser.parse(raw)
        except InvalidInputError as exc:
            self.counts["rejected_twists"] += 1
            self._warn("cdr-twist", f"rejected an undecodable desired twist: {exc}")
            return
        self._accept_twist(tw, frame)

    def _accept_twist(self, tw: np.ndarray, frame: str) -> None:
        verdict = guard_twist(tw, frame, self._base_frame, self._max_v, self._max_w)
        if verdict == "frame":
            self.counts["rejected_twists"] += 1
            self._warn(
                "frame", f"rejected desired twist in frame {frame!r} (expected {self._base_frame!r})"
            )
            return
        if verdict == "non-finite":
            self.counts["rejected_twists"] += 1
            self._warn("nan", "rejected a non-finite desired twist")
            return
        if verdict == "clipped":
            self.counts["clipped_twists"] += 1
        self._twist = tw
        with self._clock_handle:  # = get_clock().now(), without building a Time object
            self._twist_ns = self._clock_handle.get_now().nanoseconds
        self.counts["twists"] += 1

    # ------------------------------------------------------------------ control path
    def _on_joint_state_sub(self, raw: bytes) -> None:
        """Subscription callback: answer, then serve the loop's topics for a short burst."""
        self._on_joint_state_raw(raw)
        if self._burst_s > 0.0:
            self._serve_burst()

    def _serve_burst(self) -> None:
        """Keep serving joint states without the executor.

        The executor's generic wait over every entity of the node costs a few hundred us per
        wake-up on a 2-core machine; in a 1 kHz loop that is most of the budget. For at most
        ``lockstep_burst_s`` [s] the joint states are waited on directly (the desired twist
        and ``/clock`` are read at each of them); timers and parameter services run in between
        bursts. The status report is made here when it falls due (its timer restarted): the
        report stays on its wall-clock period however long the burst, and the executor, whose
        wake-ups cost more than a report, runs a few times a second instead of after every
        report.
        """
        js, handle, fast, status = self._js_sub, self._on_joint_state_raw, self._fast, self.status
        perf_counter, ok = time.perf_counter, self.context.ok
        deadline = perf_counter() + self._burst_s
        served = 0
        while ok():
            while True:  # the context is checked every 16 states (~2 us a check)
                now = perf_counter()
                if now >= deadline:
                    return
                due = status.next_due
                if now >= due:
                    status.publish_if_due(now)
                    break
                raw = fast.wait_and_take(js, (deadline if deadline < due else due) - now)
                if raw is None:
                    if due >= deadline:
                        return  # no joint state for the rest of the burst: the executor
                    break
                handle(raw)
                served += 1
                if not served & 15:
                    break

    def _poll_twist(self) -> None:
        """The newest desired twist, if one came since the last state (before the clock moves
        on to this state: the twist is stamped with the node clock it arrived at)."""
        raw = self._twist_sub.take_latest()
        if raw is not None:
            self._on_twist_raw(raw)

    def close(self) -> None:
        """Release the polled subscription (:func:`emp_ros.common.run_node` calls it)."""
        self._twist_sub.destroy()

    def _on_joint_state_raw(self, raw: bytes) -> None:
        """The subscription callback: raw CDR bytes (rclpy's message objects cost ~30 us)."""
        t0 = time.perf_counter()
        c0 = time.thread_time()
        self._poll_twist()
        self._clock_reader.drain()  # /clock (use_sim_time) is read here, never waited for
        parser = self._parser
        if self._fused and parser.names is self._joints.identity_names:
            # the layout of the last state, whose names mapped 1:1: the compiled tick reads
            # the state from the message and writes the torque into the command's bytes
            stamp = parser.stamp_if_cached(raw)
            if stamp is not None and self._tick_bytes(t0, c0, stamp[0], stamp[1], raw):
                return
        try:
            sec, nanosec, names, pos, vel = parser.parse_state(raw)
        except InvalidInputError as exc:
            self._warn("cdr", f"undecodable joint state: {exc}")
            return  # no stamp to answer
        self._tick(t0, c0, sec, nanosec, names, pos, vel)

    def _on_joint_state(self, msg) -> None:
        """Same as the raw callback, for a sensor_msgs/JointState object."""
        t0 = time.perf_counter()
        c0 = time.thread_time()
        self._poll_twist()
        st = msg.header.stamp
        self._tick(
            t0,
            c0,
            st.sec,
            st.nanosec,
            tuple(msg.name),
            np.array(msg.position, dtype=float),
            np.array(msg.velocity, dtype=float),
        )

    def _tick_bytes(self, t0: float, c0: float, sec: int, nanosec: int, raw: bytes) -> bool:
        """:meth:`_tick` for a state of the cached layout with its names in order, in one
        compiled call from the message bytes to the command's; False when that call refused
        the tick (non-finite state, M or the null-space system not positive definite):
        nothing was counted or sent, decode the state and run :meth:`_tick`."""
        clock = self._clock_handle
        with clock:  # = get_clock().now(), without building a Time object
            now_ns = clock.get_now().nanoseconds
        ip, n_p, iv, n_v = self._parser.state_offsets
        if n_p != 7 or n_v != 7:
            return False
        fresh = self._watch_twist(now_ns)
        hold_pose, latch = self._fused_hold(fresh)
        chain, tcp = self._chain
        try:
            res = self.controller.step_fused_bytes(
                raw, ip, iv, self._cmd_buf, self._cmd_data_at, chain, tcp,
                self._twist if fresh else self._zero_twist, hold_pose, latch,
            )  # fmt: skip
            if res is None or self._commit_fused(res, latch, hold_pose) is None:
                return False
        except Exception:  # noqa: BLE001 - the general path answers, and reports it
            return False
        self._count_state(t0, sec, nanosec)
        self._send(self._cmd_enc.encode_data(sec, nanosec), t0, c0, sec, nanosec)
        return True

    def _count_state(self, t0: float, sec: int, nanosec: int) -> None:
        """Count a state answered now: ticks, wall time, stamp gaps over 2 periods."""
        counts = self.counts
        counts["ticks"] += 1
        self._js_wall = t0
        stamp_ns = sec * 1_000_000_000 + nanosec
        last = self._last_state_ns
        if last is not None and stamp_ns - last > 2 * self._control_period_ns:
            counts["late_states"] += 1  # a state (and so its torque) came late
        self._last_state_ns = stamp_ns

    def _send(self, out: bytes, t0: float, c0: float, sec: int, nanosec: int) -> None:
        """Publish the command ``out``, record the tick's times, then ee_pose / ee_twist."""
        t1 = time.perf_counter()
        self._cmd_pub.publish(out)
        self._times.add(t1 - t0, time.perf_counter() - t0, time.thread_time() - c0)
        if self._ee_valid and self.counts["ticks"] % self._divider == 0:
            if self._ee_pose_read:
                self._pose_pub.publish(self._pose_enc.encode(sec, nanosec, self._last_pose))
            if self._ee_twist_read:
                if self._ee_jacobian is not None:
                    self._ee_vel = self._ee_jacobian @ self._ee_dq
                self._ee_twist_pub.publish(self._twist_enc.encode(sec, nanosec, self._ee_vel))

    def _tick(self, t0: float, c0: float, sec: int, nanosec: int, names, pos, vel) -> None:
        """Answer one joint state with exactly one torque command (never a non-finite one)."""
        clock = self._clock_handle
        with clock:  # = get_clock().now(), without building a Time object
            now_ns = clock.get_now().nanoseconds
        self._count_state(t0, sec, nanosec)
        counts = self.counts
        self._ee_valid = False
        joints = self._joints
        if names is joints.identity_names and len(pos) == 7 and len(vel) == 7:
            # = joints.select(names, pos, vel) for the names it last mapped 1:1: NaN/inf
            # anywhere makes the sum non-finite (so does a sum over ~1e308, refused as well);
            # on floats, ~3x cheaper than a numpy reduction of 7-vectors
            finite = math.isfinite(sum(pos.tolist()) + sum(vel.tolist()))
            state = (pos, vel) if finite else None
        else:
            state = joints.select(names, pos, vel)
        tau = None
        if state is not None:
            q, dq = state
            try:
                tau = self._compute(q, dq, now_ns)
            except Exception as exc:  # noqa: BLE001 - the answer must go out
                self._warn("compute", f"controller step failed: {type(exc).__name__}: {exc}")
                tau = None
            if tau is None:
                self._ee_valid = False
                try:
                    g = self.model.gravity_unchecked(q)
                    if np.all(np.isfinite(g)):
                        self._last_gravity = g
                except Exception:  # noqa: BLE001
                    pass
        if tau is None:
            counts["fallbacks"] += 1
            self._warn(
                "fallback", "non-finite state or torque: sending gravity compensation only"
            )
            # u -> 0 at the rate limit: gravity compensation (or, when libfranka adds gravity,
            # a zero command) without a torque jump
            tau = self.controller.fallback(self._last_gravity)
        self._send(self._cmd_enc.encode(tau, sec, nanosec), t0, c0, sec, nanosec)

    def _watch_twist(self, now_ns: int) -> bool:
        """Whether the desired twist is fresh at ``now_ns`` [ns] of the node clock; the
        watchdog switches (and says so) when that changed. Calling it again at the same time
        changes nothing."""
        # now_ns == 0: use_sim_time before the first /clock -- no trustworthy age, hold.
        twist_ns = self._twist_ns
        fresh = twist_ns is not None and now_ns > 0 and now_ns - twist_ns <= self._watchdog_ns
        watchdog = self.watchdog
        if fresh is not (watchdog.mode == "active"):
            event = watchdog.update(fresh)
            if event == "resumed":
                self._log_mode("tracking the desired twist")
            elif event == "tripped":
                self.counts["watchdog_trips"] += 1
                self._log_mode(
                    f"no desired twist for > {self._watchdog_ns * 1e-9:.3f} s: holding pose",
                    warn=True,
                )
        return fresh

    def _compute(self, q: np.ndarray, dq: np.ndarray, now_ns: int) -> np.ndarray | None:
        """The torque (7,) [N m] for the state (q, dq), or None when it is not finite."""
        fresh = self._watch_twist(now_ns)
        if self._fused:  # the whole tick in one compiled call (emp_core.control.tick_kernel)
            torque = self._compute_fused(q, dq, fresh)
            if torque is not None:
                return torque
        watchdog = self.watchdog
        # the law needs M^-1 only; pose (7,) is a new array each tick
        pose, J, nle, g, Minv = self.model.tick_terms(q, dq)
        self._last_gravity = g
        self._last_pose = pose
        if fresh:
            twist, hold = self._twist, None
        else:
            twist, hold = self._zero_twist, watchdog.latch(pose)
        cmd = self.controller.step_unchecked(
            q, dq, pose[:3], pose[3:], J, Minv, nle, g, twist, hold
        )
        if cmd.saturated or cmd.rate_limited or cmd.velocity_limited:
            counts = self.counts
            if cmd.saturated:
                counts["saturated_ticks"] += 1
            if cmd.rate_limited:
                counts["rate_limited_ticks"] += 1
            if cmd.velocity_limited:
                counts["velocity_limited_ticks"] += 1
        torque = cmd.torque
        # one reduction: NaN/inf anywhere makes it non-finite; |tau| / limit at its max
        r = float((np.abs(torque) * self._inv_torque_limits).max())
        if not math.isfinite(r):
            return None
        if r > self.max_torque_ratio:
            self.max_torque_ratio = r
        self._ee_jacobian, self._ee_dq = J, dq  # ee_twist = J dq, when published
        self._ee_valid = True
        return torque

    def _compute_fused(self, q: np.ndarray, dq: np.ndarray, fresh: bool) -> np.ndarray | None:
        """:meth:`_compute` after the watchdog in one compiled call; None when that call
        refused the tick (nothing changed: the separate calls then run it)."""
        hold_pose, latch = self._fused_hold(fresh)
        chain, tcp = self._chain
        res = self.controller.step_fused(
            q, dq, chain, tcp, self._twist if fresh else self._zero_twist, hold_pose, latch
        )
        return None if res is None else self._commit_fused(res, latch, hold_pose)

    def _fused_hold(self, fresh: bool) -> tuple[np.ndarray | None, bool]:
        """(hold pose (7,) or None while tracking, latch): a new array for the kernel to fill
        with this tick's pose when holding starts (the watchdog takes it on commit)."""
        if fresh:
            return None, False
        hold_pose = self.watchdog.hold_pose
        if hold_pose is None:
            return np.empty(7), True
        return hold_pose, False

    def _commit_fused(self, res, latch: bool, hold_pose) -> np.ndarray | None:
        """Take the fused tick's result ``res`` (``step_fused``'s): the hold latch, counts,
        pose, gravity, J dq; the torque (7,) [N m], or None when it is not finite."""
        out, n_rate, n_sat, n_vel, r = res
        if not math.isfinite(r):  # the kernel refuses those already: never publish one
            return None
        if latch:
            self.watchdog.hold_pose = hold_pose
        if n_sat or n_rate or n_vel:
            counts = self.counts
            if n_sat:
                counts["saturated_ticks"] += 1
            if n_rate:
                counts["rate_limited_ticks"] += 1
            if n_vel:
                counts["velocity_limited_ticks"] += 1
        if r > self.max_torque_ratio:
            self.max_torque_ratio = r
        self._last_pose = out[7:14]
        self._last_gravity = out[14:21]
        self._ee_jacobian = None
        self._ee_vel = out[21:27]  # J dq
        self._ee_valid = True
        return out[0:7]

    def _log_mode(self, text: str, warn: bool = False) -> None:
        # rclpy loggers pin the severity per call site: one call site per severity.
        if warn:
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)
        self.status.publish()  # report the change right away

    # ------------------------------------------------------------------ status
    def status_values(self) -> dict[str, str]:
        """The key/values reported on ``emp/status`` (strings)."""
        k50, k99, _ = self._times.percentiles_us(0)
        p50, p99, pmax = self._times.percentiles_us(1)
        c50, c99, _ = self._times.percentiles_us(2)
        hold_err = math.nan
        if self.hold_pose is not None and np.all(np.isfinite(self._last_pose)):
            hold_err = float(np.linalg.norm(self._last_pose[:3] - self.hold_pose[:3]))
        vals = {
            "watchdog": self.mode,
            "compute_us_p50": f"{k50:.1f}",
            "compute_us_p99": f"{k99:.1f}",
            "tick_time_us_p50": f"{p50:.1f}",
            "tick_time_us_p99": f"{p99:.1f}",
            "tick_time_us_max": f"{pmax:.1f}",
            "tick_cpu_us_p50": f"{c50:.1f}",
            "tick_cpu_us_p99": f"{c99:.1f}",
            "max_torque_ratio": f"{self.max_torque_ratio:.4f}",
            "hold_error_m": f"{hold_err:.5f}",
            "hold_pose": ""
            if self.hold_pose is None
            else " ".join(f"{x:.6f}" for x in self.hold_pose),
            "limit_hits": str(
                self.counts["saturated_ticks"] + self.counts["rate_limited_ticks"]
            ),
            "joint_state_age_s": ""
            if self._js_wall is None
            else f"{time.perf_counter() - self._js_wall:.3f}",
        }
        vals.update({k: str(v) for k, v in self.counts.items()})
        return vals

    def _status_report(self) -> list:
        """One DiagnosticStatus: ERROR without joint states for ``joint_state_timeout_s``
        (wall) -- no torque is being commanded, whatever the last mode was -- or after a
        fallback since the last report; WARN in hold / waiting, or when states came late
        (stamp gaps over 2 control periods) since the last report; OK while tracking."""
        self._ee_pose_read = _has_readers(self._pose_pub)
        self._ee_twist_read = _has_readers(self._ee_twist_pub)
        js_age = None if self._js_wall is None else time.perf_counter() - self._js_wall
        late = self.counts["late_states"] - self._late_reported
        self._late_reported = self.counts["late_states"]
        fallbacks = self.counts["fallbacks"]
        level, message = controller_health(
            js_age,
            self._js_timeout_s,
            bool(fallbacks and self._last_fallbacks_reported != fallbacks),
            self.mode,
            late,
        )
        self._last_fallbacks_reported = fallbacks
        # plain values, written as CDR by the reporter (no message objects)
        return [DiagnosticRecord(level, "controller", message, "fr3",
                                 tuple(self.status_values().items()))]  # fmt: skip

    _last_fallbacks_reported = 0


def _has_readers(publisher) -> bool:
    """Whether ``publisher`` has a subscriber (True for one that cannot tell)."""
    count = getattr(publisher, "get_subscription_count", None)
    return True if count is None else count() > 0


def make_controller_node_class() -> type[ControllerNode]:
    """:class:`ControllerNode` (the factory of the time its rclpy imports were deferred)."""
    return ControllerNode


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``emp-controller``; accepts standard ``--ros-args``."""
    usage = usage_text(__doc__, "emp-controller", SPECS)
    return run_node(ControllerNode, argv, usage=usage)


if __name__ == "__main__":
    sys.exit(main())

"""EMP policy node: desired twist at the control rate, re-morphed on object poses.

Run: ``emp-policy --ros-args -p task_file:=task.npz`` (or ``python -m emp_ros.policy_node``).

Topics (all remappable)
-----------------------
subscribes  ``/ee_pose``                 geometry_msgs/PoseStamped   measured TCP pose (base frame)
            ``/objects/<name>/pose``     geometry_msgs/PoseStamped   one per object the task names
publishes   ``/emp/desired_twist``       geometry_msgs/TwistStamped  base frame, at ``control_rate_hz``
            ``/emp/status``              diagnostic_msgs/DiagnosticArray
            ``/emp/markers``             visualization_msgs/MarkerArray (Gaussians, path, attractor)
            ``/gripper/command``         std_msgs/Float64 (multi-step tasks: width at subtask ends)

Behaviour
---------
* Object poses pass a :class:`~emp_core.pose_gate.PoseGate` (NaN, unnormalised, stale,
  jumping poses are rejected with a warning and counted); accepted poses that differ from
  the last adapted ones are submitted to an :class:`~emp_core.runtime.AdaptiveServer`, which
  re-morphs the policy in a worker thread (coalescing bursts to the newest poses) and swaps
  the certified result in atomically. The control timer only reads the current policy.
* Until every object the task names has been seen, the nominal (demonstration) object
  poses are assumed (``assume_nominal_objects``, default true) or a zero twist is sent.
* The twist is saturated at ``max_linear_speed`` / ``max_angular_speed``; a non-finite
  result or a missing/stale ``/ee_pose`` gives a zero twist (counted, reported).
"""

from __future__ import annotations

import functools
import sys
import time

import numpy as np

from .common import command_qos, latched_qos, run_node, sensor_qos
from .conversions import fill_twist_msg, pose_from_msg, stamp_to_sec

__all__ = ["make_policy_node_class", "main", "PARAMETERS"]

PARAMETERS = {
    "task_file": "",
    "method": "emp",  # emp | baseline | nominal
    "control_rate_hz": 200.0,
    "status_rate_hz": 5.0,
    "marker_rate_hz": 1.0,
    "max_linear_speed": 0.25,  # [m/s]
    "max_angular_speed": 1.0,  # [rad/s]
    "ee_pose_timeout_s": 0.25,
    "pose_max_age_s": 0.5,
    "max_pose_jump_m": 0.15,
    "max_pose_jump_rad": 0.8,
    "jump_confirm_count": 5,
    "min_pose_change_m": 2e-4,
    "min_pose_change_rad": 1e-3,
    "object_topic_prefix": "/objects",
    "base_frame": "fr3_link0",
    "assume_nominal_objects": True,
    "adaptation_process": True,  # adapt in a child process (no GIL shared with the control path)
}


def make_policy_node_class():
    """The rclpy node class (built lazily so importing this module does not need rclpy)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.node import Node
    from std_msgs.msg import Float64
    from visualization_msgs.msg import MarkerArray

    from emp_core.pose_gate import PoseGate
    from emp_core.runtime import AdaptiveServer, ProcessAdapter
    from emp_core.rotations import quaternion_distance
    from emp_core.taskfile import adapter_from_task_file, load_task_file

    from .markers import policy_markers

    class _PolicyNode(Node):
        def __init__(self) -> None:
            super().__init__("emp_policy")
            for name, default in PARAMETERS.items():
                self.declare_parameter(name, default)
            self.add_on_set_parameters_callback(self._on_set_parameters)
            g = lambda n: self.get_parameter(n).value  # noqa: E731
            task_file = str(g("task_file"))
            if not task_file:
                raise ValueError("parameter task_file is required (a task file written by emp-extract / emp_core)")
            self.bundle = load_task_file(task_file)
            method = str(g("method"))
            if g("adaptation_process") and self.bundle.n_segments == 1:
                self.adapter = ProcessAdapter(functools.partial(adapter_from_task_file, task_file, method))
                initial = self.bundle.segments[0].policy
            else:
                self.adapter = self.bundle.make_adapter(method)
                initial = self.adapter.current_policy
            self.object_names = list(self.bundle.object_names)
            self.server = AdaptiveServer(self.adapter, initial)
            self.gates = {n: PoseGate(max_age=g("pose_max_age_s"), max_jump_m=g("max_pose_jump_m"),
                                      max_jump_rad=g("max_pose_jump_rad"),
                                      confirm_after=int(g("jump_confirm_count"))) for n in self.object_names}
            self.object_poses: dict[str, np.ndarray] = {}
            if g("assume_nominal_objects"):
                self.object_poses = {n: np.array(p) for n, p in self.bundle.nominal_object_poses.items()}
            self.last_submitted: dict[str, np.ndarray] | None = None
            self.ee_pose: np.ndarray | None = None
            self.ee_time = -np.inf
            self.robot_start_pose: np.ndarray | None = None
            self.counts = {"twists": 0, "zero_twist_no_pose": 0, "non_finite": 0, "saturated": 0,
                           "poses_accepted": 0, "poses_rejected": 0}
            self.last_warn: dict[str, float] = {}
            self.control_period = 1.0 / float(g("control_rate_hz"))
            self.max_dt_seen = 0.0
            self.last_tick_wall: float | None = None

            self.twist_pub = self.create_publisher(TwistStamped, "/emp/desired_twist", command_qos())
            self.status_pub = self.create_publisher(DiagnosticArray, "/emp/status", latched_qos(depth=1))
            self.marker_pub = self.create_publisher(MarkerArray, "/emp/markers", latched_qos(depth=1))
            self.gripper_pub = self.create_publisher(Float64, "/gripper/command", command_qos())
            self.create_subscription(PoseStamped, "/ee_pose", self._on_ee_pose, sensor_qos())
            prefix = str(g("object_topic_prefix")).rstrip("/")
            for n in self.object_names:
                self.create_subscription(PoseStamped, f"{prefix}/{n}/pose",
                                         lambda msg, n=n: self._on_object_pose(n, msg), sensor_qos())
            self._twist_msg = TwistStamped()
            self._twist_msg.header.frame_id = str(g("base_frame"))
            self.create_timer(self.control_period, self._on_control)
            self.create_timer(1.0 / float(g("status_rate_hz")), self._publish_status)
            self.create_timer(1.0 / float(g("marker_rate_hz")), self._publish_markers)
            self._DiagnosticArray, self._DiagnosticStatus, self._KeyValue = DiagnosticArray, DiagnosticStatus, KeyValue
            self._MarkerArray, self._Float64 = MarkerArray, Float64
            self._policy_markers = policy_markers
            self._qdist = quaternion_distance
            self._SetParametersResult = SetParametersResult
            if self.object_poses and not self.bundle.needs_robot_start:
                self._maybe_submit(force=True)
            self.get_logger().info(
                f"loaded task {task_file}: objects {self.object_names}, method {g('method')}, "
                f"{self.bundle.n_segments} segment(s), K={initial.n_components}")

        # -------------------------------------------------------------- parameters
        def _on_set_parameters(self, params):
            for p in params:
                if p.name in ("control_rate_hz", "status_rate_hz", "marker_rate_hz") and not p.value > 0:
                    return self._SetParametersResult(successful=False, reason=f"{p.name} must be > 0")
                if p.name in ("max_linear_speed", "max_angular_speed", "ee_pose_timeout_s") and not p.value > 0:
                    return self._SetParametersResult(successful=False, reason=f"{p.name} must be > 0")
                if p.name == "method" and p.value not in ("emp", "baseline", "nominal"):
                    return self._SetParametersResult(successful=False, reason="method: emp | baseline | nominal")
                if p.name in ("task_file", "method", "control_rate_hz", "object_topic_prefix") and hasattr(self, "bundle"):
                    return self._SetParametersResult(successful=False, reason=f"{p.name} is read-only after start")
            return self._SetParametersResult(successful=True)

        def _now(self) -> float:
            return self.get_clock().now().nanoseconds * 1e-9

        def _warn(self, key: str, text: str, period: float = 2.0) -> None:
            t = time.monotonic()
            if t - self.last_warn.get(key, -np.inf) > period:
                self.last_warn[key] = t
                self.get_logger().warning(text)

        # -------------------------------------------------------------- inputs
        def _on_ee_pose(self, msg) -> None:
            p = pose_from_msg(msg)
            n = np.linalg.norm(p[3:])
            if not np.all(np.isfinite(p)) or n < 0.5:
                self._warn("ee", "rejected a non-finite /ee_pose")
                return
            p[3:] /= n
            self.ee_pose = p
            self.ee_time = self._now()
            if self.robot_start_pose is None:
                self.robot_start_pose = p.copy()
                if self.bundle.needs_robot_start:
                    self._maybe_submit(force=True)

        def _on_object_pose(self, name: str, msg) -> None:
            d = self.gates[name].check(pose_from_msg(msg), stamp_to_sec(msg.header.stamp), self._now())
            if not d.accepted:
                self.counts["poses_rejected"] += 1
                self._warn(f"pose-{name}", f"object '{name}': pose rejected ({d.reason})")
                return
            self.counts["poses_accepted"] += 1
            self.object_poses[name] = d.pose
            self._maybe_submit()

        def _maybe_submit(self, force: bool = False) -> None:
            if any(n not in self.object_poses for n in self.object_names):
                return
            if self.bundle.needs_robot_start and self.robot_start_pose is None:
                return
            if not force and self.last_submitted is not None:
                g = self.get_parameter
                dm, dr = g("min_pose_change_m").value, g("min_pose_change_rad").value
                if all(np.linalg.norm(self.object_poses[n][:3] - self.last_submitted[n][:3]) < dm
                       and self._qdist(self.object_poses[n][3:], self.last_submitted[n][3:]) < dr
                       for n in self.object_names):
                    return
            self.last_submitted = {n: p.copy() for n, p in self.object_poses.items()}
            self.server.submit(self.last_submitted, robot_pose=self.robot_start_pose)

        # -------------------------------------------------------------- control path
        def _on_control(self) -> None:
            wall = time.perf_counter()
            if self.last_tick_wall is not None:
                self.max_dt_seen = max(self.max_dt_seen, wall - self.last_tick_wall)
            self.last_tick_wall = wall
            msg = self._twist_msg
            msg.header.stamp = self.get_clock().now().to_msg()
            v = w = None
            if self.ee_pose is not None and self._now() - self.ee_time <= self.get_parameter("ee_pose_timeout_s").value:
                try:
                    v, w = self.server.policy._velocity(self.ee_pose)
                except Exception as exc:  # noqa: BLE001 - never let the control path die
                    self._warn("vel", f"policy evaluation failed: {exc}")
                if v is not None and not (np.all(np.isfinite(v)) and np.all(np.isfinite(w))):
                    self.counts["non_finite"] += 1
                    v = w = None
            else:
                self.counts["zero_twist_no_pose"] += 1
            if v is None:
                v = w = np.zeros(3)
            else:
                vmax = self.get_parameter("max_linear_speed").value
                wmax = self.get_parameter("max_angular_speed").value
                sv, sw = np.linalg.norm(v), np.linalg.norm(w)
                if sv > vmax or sw > wmax:
                    self.counts["saturated"] += 1
                if sv > vmax:
                    v = v * (vmax / sv)
                if sw > wmax:
                    w = w * (wmax / sw)
            fill_twist_msg(msg.twist, v, w)
            self.twist_pub.publish(msg)
            self.counts["twists"] += 1

        # -------------------------------------------------------------- reporting
        def _publish_status(self) -> None:
            st = self.server.stats()
            now = self._now()
            stale = [n for n in self.object_names if self.gates[n].age(now) > self.gates[n].max_age > 0]
            level = self._DiagnosticStatus.OK
            message = "tracking"
            if stale:
                level, message = self._DiagnosticStatus.WARN, f"stale object poses: {stale} (holding the last adaptation)"
            if self.ee_pose is None:
                level, message = self._DiagnosticStatus.WARN, "waiting for /ee_pose"
            report = getattr(self.server.last_result, "report", None)
            cert = getattr(report, "certificate", None)
            values = {
                "policy_version": st.version, "adaptations": st.adaptations, "adaptation_failures": st.failures,
                "coalesced": st.coalesced, "adaptation_rate_hz": f"{st.rate_hz:.2f}",
                "adaptation_latency_ms": f"{st.last_latency_s * 1e3:.2f}",
                "max_adaptation_latency_ms": f"{st.max_latency_s * 1e3:.2f}",
                "last_error": st.last_error,
                "certified": "" if cert is None else str(bool(getattr(cert, "ok", False))),
                "stale_objects": ",".join(stale),
                "max_control_gap_ms": f"{self.max_dt_seen * 1e3:.2f}",
                "active_segment": str(getattr(self.adapter, "active_segment", 0)),
                **{k: v for k, v in self.counts.items()},
                **{f"rejected_{n}": sum(self.gates[n].rejected.values()) for n in self.object_names},
            }
            arr = self._DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            s = self._DiagnosticStatus(level=level, name="emp_policy", message=message, hardware_id="emp")
            s.values = [self._KeyValue(key=k, value=str(v)) for k, v in values.items()]
            arr.status = [s]
            self.status_pub.publish(arr)

        def _publish_markers(self) -> None:
            try:
                arr = self._policy_markers(self.server.policy, self.ee_pose, self.get_parameter("base_frame").value,
                                           self.get_clock().now().to_msg())
                self.marker_pub.publish(arr)
            except Exception as exc:  # noqa: BLE001
                self._warn("markers", f"marker generation failed: {exc}", 10.0)

        def close(self) -> None:
            self.server.close()
            close = getattr(self.adapter, "close", None)
            if callable(close):
                close()

    return _PolicyNode


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``emp-policy``; accepts standard ``--ros-args``."""
    sys.setswitchinterval(5e-4)  # keep the control timer responsive while the worker adapts
    cls = make_policy_node_class()
    return run_node(cls, argv)


if __name__ == "__main__":
    sys.exit(main())

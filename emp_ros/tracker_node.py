"""AprilTag tracker node: camera images in, object and demo-gripper poses out.

Run: ``emp-tracker`` (or ``python -m emp_ros.tracker_node``), e.g.
``emp-tracker --ros-args -p tag_config:=config/tags.yaml``.

Topics (relative names unless a tag config gives an absolute one; all remappable)
----------------------------------------------------------------------------------
subscribes  ``/camera/color/image_raw``    sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8)
            ``/camera/color/camera_info``  sensor_msgs/CameraInfo (K, D; plumb_bob / rational)
publishes   ``/objects/<name>/pose``       geometry_msgs/PoseStamped, one per ``object`` body
            ``/demo_gripper/pose``         geometry_msgs/PoseStamped, per ``gripper`` body
                                           (topics as set in the tag config)
            ``/emp/status``, ``/diagnostics`` diagnostic_msgs/DiagnosticArray (``emp_tracker``),
                                           every 1 / ``status_rate_hz`` s of wall time

Poses are stamped with the image's stamp and expressed in the tag config's base frame
(``fr3_link0``) through the base reference tag body, or a fixed ``camera2base``, or (``base_source
= camera``) in the image's frame. A body is published only in frames where its fused pose passed
every check (see :mod:`emp_perception.tags`): no tag visible, inconsistent tags, too uncertain,
blurred or oblique tags, or a jump the filter gates -> nothing is published for it, and
``/emp/status`` says why. Any other node publishing PoseStamped on the same topics can replace
this one (the simulator's ground truth ``/sim/objects/<name>/pose``, motion capture...).

Status values: frames, per-frame latency (``latency_ms``: image stamp to publication on the
node's clock; ``processing_ms``: detection + fusion), detections, rejections per reason, and
per body ``<name>_state`` / ``<name>_reason`` / ``<name>_published`` / ``<name>_outlier_tags``.

Parameters (``PARAMETERS`` has the defaults)
--------------------------------------------
``tag_config`` (bundled config/tags.yaml), ``base_source`` (auto | reference | extrinsic |
camera), ``camera2base`` (7 doubles x y z qx qy qz qw, optical frame in the base frame; empty:
the config's), ``static_camera``, ``image_topic``, ``camera_info_topic``, ``image_reliable``
(false: best-effort images; a large image is sent in fragments and best effort loses most of
them over shared memory -- set it true with a reliable publisher such as the simulator),
``status_rate_hz``,
detector (``edge_refinement``, ``min_tag_side_px``), fusion (``max_position_std_m``,
``max_rotation_std_deg``, ``max_tag_rms_px``, ``max_body_rms_px``, ``corner_noise_px``,
``max_view_angle_deg``), filter (``filter``, ``filter_min_cutoff_hz``, ``filter_beta_pos``,
``filter_beta_rot``, ``max_jump_m``, ``max_jump_deg``, ``jump_confirm_count``).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from emp_core.geometry.rotations import transform_from_pose
from emp_perception.bodies import default_tag_config_path, load_tag_config
from emp_perception.filters import PoseFilter
from emp_perception.tags import CameraModel, FusionSettings, TagDetector, TagTracker

from .common import (
    ParamSpec,
    StatusReporter,
    command_qos,
    declare_parameters,
    run_node,
    sensor_qos,
    usage_text,
)
from .conversions import fill_pose_msg, stamp_to_sec

__all__ = ["TrackerNode", "make_tracker_node_class", "main", "PARAMETERS", "SPECS", "image_to_array"]

#: Every parameter: default, description (unit), range; all read-only but ``status_rate_hz``.
SPECS: dict[str, ParamSpec] = {
    "tag_config": ParamSpec("", "tag-body YAML (empty: the bundled config/tags.yaml)"),
    "base_source": ParamSpec(
        "auto",
        "how poses reach the base frame",
        choices=("auto", "reference", "extrinsic", "camera"),
    ),
    "camera2base": ParamSpec(
        [0.0], "optical frame in the base frame, 7 values x y z qx qy qz qw [m] ([0.0]: unset)"
    ),
    "static_camera": ParamSpec(True, "the camera does not move relative to the base"),
    "image_topic": ParamSpec("camera/color/image_raw", "image topic (sensor_msgs/Image)"),
    "camera_info_topic": ParamSpec(
        "camera/color/camera_info", "camera info topic (sensor_msgs/CameraInfo)"
    ),
    "image_reliable": ParamSpec(
        False, "subscribe images RELIABLE (needs a reliable publisher; module docstring)"
    ),
    "status_rate_hz": ParamSpec(
        2.0, "status report rate [Hz] of wall time", 0.1, 100.0, read_only=False
    ),
    "edge_refinement": ParamSpec(True, "AprilTag corner refinement"),
    "min_tag_side_px": ParamSpec(8.0, "smallest tag side [px] accepted", 1.0, 1000.0),
    "max_position_std_m": ParamSpec(
        0.004, "largest fused position std [m] published", 1e-6, 1.0
    ),
    "max_rotation_std_deg": ParamSpec(
        2.0, "largest fused rotation std [deg] published", 1e-3, 90.0
    ),
    "max_tag_rms_px": ParamSpec(1.5, "largest reprojection RMS of one tag [px]", 1e-3, 100.0),
    "max_body_rms_px": ParamSpec(1.0, "largest reprojection RMS of a body [px]", 1e-3, 100.0),
    "corner_noise_px": ParamSpec(0.25, "assumed corner noise [px]", 1e-3, 10.0),
    "max_view_angle_deg": ParamSpec(75.0, "most oblique tag view used [deg]", 1.0, 90.0),
    "filter": ParamSpec(True, "low-pass filter the published poses (one-euro)"),
    "filter_min_cutoff_hz": ParamSpec(2.0, "filter minimum cutoff [Hz]", 1e-3, 1000.0),
    "filter_beta_pos": ParamSpec(40.0, "filter speed coefficient, position [1/m]", 0.0, 1e6),
    "filter_beta_rot": ParamSpec(4.0, "filter speed coefficient, rotation [1/rad]", 0.0, 1e6),
    "max_jump_m": ParamSpec(0.05, "pose jump [m] refused until confirmed", 1e-4, 100.0),
    "max_jump_deg": ParamSpec(20.0, "pose jump [deg] refused until confirmed", 1e-3, 180.0),
    "jump_confirm_count": ParamSpec(3, "consecutive poses that confirm a jump", 1, 1000),
}
#: Parameter defaults (``SPECS`` holds their descriptions and ranges).
PARAMETERS = {name: spec.default for name, spec in SPECS.items()}

_ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8UC1": 1, "8UC3": 3}


def image_to_array(msg) -> np.ndarray:
    """(h, w) grey or (h, w, 3) RGB uint8 array from a sensor_msgs/Image (a copy).

    Raises
    ------
    ValueError
        Unsupported encoding or inconsistent size/step.
    """
    enc = msg.encoding
    if enc not in _ENCODINGS:
        raise ValueError(f"unsupported image encoding {enc!r} (supported: {sorted(_ENCODINGS)})")
    ch = _ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    try:
        data = np.frombuffer(msg.data, dtype=np.uint8)  # bytes / array('B'): no copy
    except TypeError:
        data = np.asarray(msg.data, dtype=np.uint8)
    if h < 1 or w < 1 or step < w * ch or data.size < h * step:
        raise ValueError(f"image {w}x{h} {enc}: step {step} / {data.size} bytes do not fit")
    img = data[: h * step].reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if ch == 1:
        return img[:, :, 0].copy()
    if enc in ("bgr8", "bgra8"):
        return np.ascontiguousarray(img[:, :, 2::-1])
    return np.ascontiguousarray(img[:, :, :3])


class TrackerNode(Node):
    """See the module docstring. ``counts`` holds the counters reported on ``emp/status``."""

    def __init__(self) -> None:
        super().__init__("emp_tracker")
        declare_parameters(self, SPECS)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        g = lambda n: self.get_parameter(n).value  # noqa: E731
        path = str(g("tag_config")) or str(default_tag_config_path())
        self.config = load_tag_config(path)
        extr = [float(v) for v in g("camera2base")]
        camera2base = None
        if len(extr) == 7:
            camera2base = transform_from_pose(np.array(extr))
        elif extr not in ([], [0.0]):
            raise ValueError(f"camera2base: expected 7 numbers (x y z qx qy qz qw), got {extr}")
        fusion = FusionSettings(
            max_tag_rms_px=float(g("max_tag_rms_px")),
            max_body_rms_px=float(g("max_body_rms_px")),
            corner_noise_px=float(g("corner_noise_px")),
            max_position_std_m=float(g("max_position_std_m")),
            max_rotation_std_rad=math.radians(float(g("max_rotation_std_deg"))),
            max_view_angle_rad=math.radians(float(g("max_view_angle_deg"))),
        )
        detector = TagDetector(
            edge_refinement=bool(g("edge_refinement")), min_side_px=float(g("min_tag_side_px"))
        )
        if g("filter"):

            def filter_factory() -> PoseFilter:
                return PoseFilter(
                    min_cutoff_hz=float(g("filter_min_cutoff_hz")),
                    beta_pos=float(g("filter_beta_pos")),
                    beta_rot=float(g("filter_beta_rot")),
                    max_jump_m=float(g("max_jump_m")),
                    max_jump_rad=math.radians(float(g("max_jump_deg"))),
                    confirm_after=int(g("jump_confirm_count")),
                )
        else:

            def filter_factory() -> None:
                return None

        self.tracker = TagTracker(
            self.config,
            base_source=str(g("base_source")),
            camera2base=camera2base,
            static_camera=bool(g("static_camera")),
            detector=detector,
            fusion=fusion,
            filter_factory=filter_factory,
        )
        self.camera: CameraModel | None = None
        self.camera_error = ""
        self.last_stamp: float | None = None
        self.pubs = {
            # reliable: default-QoS (reliable) readers match too; best-effort readers as well
            b.name: self.create_publisher(PoseStamped, b.topic, command_qos(5))
            for b in self.tracker.tracked_bodies
        }
        image_qos = command_qos(1) if g("image_reliable") else sensor_qos(depth=1)
        self.create_subscription(Image, str(g("image_topic")), self._on_image, image_qos)
        self.create_subscription(
            CameraInfo, str(g("camera_info_topic")), self._on_info, sensor_qos(depth=1)
        )
        # status on the steady clock (keeps reporting when sim time stops), + /diagnostics
        self.status = StatusReporter(
            self, "emp/status", 1.0 / float(g("status_rate_hz")), self._status_report
        )
        self.counts = {
            "frames": 0,
            "frames_bad": 0,
            "frames_without_camera_info": 0,
            "detections": 0,
            "unknown_tag_detections": 0,
            "duplicate_tags_dropped": 0,
            "small_tags_dropped": 0,
            "stamp_resets": 0,
        }
        self.body_counts = {
            b.name: {"published": 0, "rejected": 0, "gated": 0, "not_visible": 0, "no_base": 0}
            for b in self.tracker.tracked_bodies
        }
        self.outlier_counts: dict[str, dict[int, int]] = {
            b.name: {} for b in self.config.bodies
        }
        self.reasons: dict[str, int] = {}
        self.last_result = None
        self.last_frame_wall: float | None = None
        self.proc_ms: list[float] = []
        self.latency_ms: list[float] = []
        self.last_warn: dict[str, float] = {}
        self._msg = PoseStamped()
        self.get_logger().info(
            f"tag config {path}: bodies {list(self.config.body_names)}, base via {self.tracker.base_source}, "
            f"publishing {[b.topic for b in self.tracker.tracked_bodies]}"
        )

    # -------------------------------------------------------------- parameters
    def _on_set_parameters(self, params):
        # rclpy enforces the descriptors (read-only after start, ranges); apply the rest
        for p in params:
            if p.name == "base_source" and p.value not in SPECS["base_source"].choices:
                return SetParametersResult(
                    successful=False,
                    reason="base_source: auto | reference | extrinsic | camera",
                )
        if hasattr(self, "status"):
            for p in params:
                if p.name == "status_rate_hz":
                    self.status.timer.timer_period_ns = int(1e9 / float(p.value))
        return SetParametersResult(successful=True)

    def _warn(self, key: str, text: str, period: float = 5.0) -> None:
        t = time.monotonic()
        if t - self.last_warn.get(key, -math.inf) > period:
            self.last_warn[key] = t
            self.get_logger().warning(text)

    # -------------------------------------------------------------- inputs
    def _on_info(self, msg) -> None:
        try:
            K = np.array(msg.k, dtype=float).reshape(3, 3)
            d = np.array(msg.d, dtype=float)
            if d.size and np.all(d == 0):
                d = np.zeros(0)
            self.camera = CameraModel(
                K=K, dist=d, width=int(msg.width), height=int(msg.height)
            )
            self.camera_error = ""
        except (ValueError, TypeError) as exc:
            self.camera = None
            self.camera_error = str(exc)
            self._warn("info", f"unusable CameraInfo: {exc}")

    def _on_image(self, msg) -> None:
        t0 = time.perf_counter()
        self.counts["frames"] += 1
        self.last_frame_wall = time.monotonic()
        if self.camera is None:
            self.counts["frames_without_camera_info"] += 1
            self._warn("noinfo", "image received but no (valid) CameraInfo yet: skipping")
            return
        try:
            img = image_to_array(msg)
        except ValueError as exc:
            self.counts["frames_bad"] += 1
            self._warn("img", f"bad image: {exc}")
            return
        if img.shape[0] != self.camera.height or img.shape[1] != self.camera.width:
            self.counts["frames_bad"] += 1
            self._warn(
                "size",
                f"image {img.shape[1]}x{img.shape[0]} does not match CameraInfo "
                f"{self.camera.width}x{self.camera.height}: skipping",
            )
            return
        stamp = stamp_to_sec(msg.header.stamp)
        if self.last_stamp is not None and stamp <= self.last_stamp:
            if stamp < self.last_stamp - 1.0:
                self.counts["stamp_resets"] += 1
                self.tracker.reset()
                self.get_logger().info("image stamps jumped back (clock reset?): tracker reset")
            else:
                self.counts["frames_bad"] += 1
                return
        self.last_stamp = stamp
        res = self.tracker.process(img, self.camera, stamp)
        self.last_result = res
        self.counts["detections"] += len(res.detections)
        self.counts["unknown_tag_detections"] += len(res.unknown_ids)
        self.counts["duplicate_tags_dropped"] += res.dropped.get("duplicate", 0)
        self.counts["small_tags_dropped"] += res.dropped.get("small", 0)
        frame_id = (
            res.frame_id if res.frame_id != "camera" else (msg.header.frame_id or "camera")
        )
        for name, r in res.bodies.items():
            bc = self.body_counts[name]
            est = r.estimate
            if est is not None:
                for i in est.outlier_ids:
                    oc = self.outlier_counts[name]
                    oc[i] = oc.get(i, 0) + 1
            if r.state == "tracked" and r.pose is not None and np.all(np.isfinite(r.pose)):
                m = self._msg
                m.header.stamp = msg.header.stamp
                m.header.frame_id = frame_id
                fill_pose_msg(m.pose, r.pose)
                self.pubs[name].publish(m)
                bc["published"] += 1
            else:
                bc[r.state if r.state in bc else "rejected"] += 1
                if r.state not in ("not_visible",):
                    key = r.reason.split(":")[0].split("(")[0].strip() or r.state
                    self.reasons[key] = self.reasons.get(key, 0) + 1
        if res.reference is not None:
            for i in res.reference.outlier_ids:
                oc = self.outlier_counts[res.reference.name]
                oc[i] = oc.get(i, 0) + 1
        self.proc_ms.append(1e3 * (time.perf_counter() - t0))
        self.latency_ms.append(1e3 * (self.get_clock().now().nanoseconds * 1e-9 - stamp))
        del self.proc_ms[:-100], self.latency_ms[:-100]

    # -------------------------------------------------------------- reporting
    def _status_report(self) -> list:
        S = DiagnosticStatus
        res = self.last_result
        level, message = S.OK, "tracking"
        values: dict[str, str] = {}
        if self.camera is None:
            level, message = S.ERROR, f"no valid CameraInfo {self.camera_error}".strip()
        elif self.last_frame_wall is None or time.monotonic() - self.last_frame_wall > 2.0:
            level, message = S.WARN, "no images for 2 s"
        elif res is not None:
            if res.base_state.startswith("unknown"):
                level, message = S.ERROR, f"base frame {res.base_state}"
            else:
                missing = [n for n, r in res.bodies.items() if r.state != "tracked"]
                if missing:
                    level = S.WARN
                    message = "; ".join(
                        f"{n}: {res.bodies[n].state} ({res.bodies[n].reason})"
                        if res.bodies[n].reason
                        else f"{n}: {res.bodies[n].state}"
                        for n in missing
                    )
        suspects = [
            f"{n}:{i}" for n, oc in self.outlier_counts.items() for i, c in oc.items() if c >= 3
        ]
        if suspects and level == S.OK:
            level = S.WARN
        if suspects:
            message += f"; tags repeatedly inconsistent with their body (check size/tag2body): {suspects}"
        if res is not None:
            values.update(
                base_state=res.base_state,
                frame_id=res.frame_id,
                last_detections=str(len(res.detections)),
                last_tag_ids=",".join(str(d.id) for d in res.detections),
                unknown_tag_ids=",".join(str(i) for i in res.unknown_ids),
                detect_ms=f"{res.detect_s * 1e3:.2f}",
                fuse_ms=f"{res.fuse_s * 1e3:.2f}",
            )
            for n, r in res.bodies.items():
                values[f"{n}_state"] = r.state
                values[f"{n}_reason"] = r.reason
                if r.estimate is not None and r.estimate.ok:
                    values[f"{n}_tags"] = ",".join(str(i) for i in r.estimate.tag_ids)
                    values[f"{n}_rms_px"] = f"{r.estimate.rms_px:.3f}"
                    values[f"{n}_position_std_mm"] = f"{r.estimate.position_std_m * 1e3:.2f}"
        if self.proc_ms:
            values.update(
                processing_ms=f"{self.proc_ms[-1]:.2f}",
                processing_ms_mean=f"{np.mean(self.proc_ms):.2f}",
                processing_ms_max=f"{np.max(self.proc_ms):.2f}",
                latency_ms=f"{self.latency_ms[-1]:.2f}",
                latency_ms_max=f"{np.max(self.latency_ms):.2f}",
            )
        values.update({k: str(v) for k, v in self.counts.items()})
        for n, bc in self.body_counts.items():
            for k, v in bc.items():
                values[f"{n}_{k}"] = str(v)
            values[f"{n}_outlier_tags"] = ",".join(
                f"{i}x{c}" for i, c in self.outlier_counts[n].items()
            )
        values.update({f"rejected: {k}": str(v) for k, v in self.reasons.items()})
        s = S(level=level, name="emp_tracker", message=message, hardware_id="emp")
        s.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        return [s]


def make_tracker_node_class() -> type[TrackerNode]:
    """:class:`TrackerNode` (the factory of the time its rclpy imports were deferred)."""
    return TrackerNode


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``emp-tracker``; accepts standard ``--ros-args``."""
    return run_node(TrackerNode, argv, usage=usage_text(__doc__, "emp-tracker", SPECS))


if __name__ == "__main__":
    sys.exit(main())

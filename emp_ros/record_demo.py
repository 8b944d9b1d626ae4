"""``emp-record-demo``: record a camera-tracked demonstration to a rosbag2 MCAP bag.

Usage::

    emp-record-demo -o demo1                       # until Ctrl-C
    emp-record-demo -o demo1 --duration 20         # 20 s of the node's clock
    emp-record-demo -o demo1 --images              # also the camera images
    emp-record-demo -o demo1 --start-demonstrator --until-done --ground-truth \\
        --ros-args -p use_sim_time:=true           # the simulator's scripted demonstrator

What is recorded (types discovered from the graph, bytes stored as received; see
:mod:`emp_ros.record`):

* ``--gripper-topic`` (``/demo_gripper/pose``, geometry_msgs/PoseStamped): the demonstration
  gripper's tag-body pose from the tracker (camera-derived, base frame) -- required;
* ``--gripper-state-topic`` (``/demo_gripper/joint_states``): the gripper's opening, as
  sensor_msgs/JointState (width [m] = position[0]), std_msgs/Float64 (width [m]) or
  std_msgs/Bool (True = closed);
* every ``<object prefix>/<name>/pose`` (``--object-prefix /objects``), or only the
  ``--objects`` named: the tracked objects;
* ``/emp/status`` (the tracker's diagnostics), and with ``--images`` the camera topics,
  with ``--ground-truth`` the simulator's ``/sim/objects/*/pose``, ``/sim/demo_gripper/*`` and
  ``/sim/ee_pose`` (for evaluation only: :mod:`emp_ros.extract` never reads them).

Synchronisation with the simulator's scripted demonstrator (``--demonstrator /sim/demonstrator``):
``--start-demonstrator`` publishes std_msgs/Empty on ``<ns>/start`` once the recorder has
received a first gripper pose (the tracker sees the gripper) -- so the recording holds the
whole demonstration, still start included; ``--until-done`` stops when ``<ns>/state``
(std_msgs/String) says ``done``. ``--duration`` counts from the start request when there is
one, else from the first gripper pose.

Exit codes: 0 on success; 1 when no gripper pose was recorded (the bag is still written:
"is the tracker running and the gripper in view?"), when the wait for the first gripper pose
times out (``--wait-timeout``), or on a runtime error; 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from emp_core.io.bag import BagError, BagWriter

from .common import configure_single_host_transport
from .record import DRAIN_S, RecordOptions, default_output, make_recorder_node

__all__ = ["DemoRecordOptions", "main", "DEFAULT_GRIPPER_TOPIC", "DEFAULT_GRIPPER_STATE_TOPIC"]

DEFAULT_GRIPPER_TOPIC = "/demo_gripper/pose"
DEFAULT_GRIPPER_STATE_TOPIC = "/demo_gripper/joint_states"
CAMERA_TOPICS = ("/camera/color/image_raw", "/camera/color/camera_info")
GROUND_TRUTH_PATTERNS = (
    r"/sim/objects/[^/]+/pose",
    r"/sim/demo_gripper/pose",
    r"/sim/demo_gripper/tcp_pose",
    r"/sim/ee_pose",
)


class DemoRecordOptions(RecordOptions):
    """Which topics a demonstration recording holds (see ``emp-record-demo --help``)."""

    def __init__(
        self,
        output: Path,
        *,
        gripper_topic: str = DEFAULT_GRIPPER_TOPIC,
        gripper_state_topic: str | None = DEFAULT_GRIPPER_STATE_TOPIC,
        object_prefix: str = "/objects",
        objects: Sequence[str] = (),
        images: bool = False,
        ground_truth: bool = False,
        demonstrator: str = "/sim/demonstrator",
        duration: float | None = None,
        depth: int = 1000,
        start_demonstrator: bool = False,
        until_done: bool = False,
        wait_timeout: float = 60.0,
    ) -> None:
        super().__init__(output, all_topics=True, duration=None, depth=depth)
        for name, topic in (
            ("--gripper-topic", gripper_topic),
            ("--gripper-state-topic", gripper_state_topic),
            ("--object-prefix", object_prefix),
            ("--demonstrator", demonstrator),
        ):
            if topic is not None and (
                not topic.startswith("/") or topic.endswith("/") and topic != "/"
            ):
                raise BagError(
                    f"{name} must be an absolute name without a trailing '/', got {topic!r}"
                )
        for name in objects:
            if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
                raise BagError(f"--objects: {name!r} is not a valid object name")
        if duration is not None and not duration > 0.0:
            raise BagError(f"--duration must be > 0 s, got {duration}")
        if not wait_timeout > 0.0:
            raise BagError(f"--wait-timeout must be > 0 s, got {wait_timeout}")
        self.gripper_topic = gripper_topic
        self.gripper_state_topic = gripper_state_topic
        self.object_prefix = object_prefix
        self.objects = tuple(objects)
        self.demonstrator = demonstrator
        self.demo_duration = duration
        self.start_demonstrator = start_demonstrator
        self.until_done = until_done
        self.wait_timeout = wait_timeout
        prefix = re.escape(object_prefix)
        names = "|".join(re.escape(n) for n in objects) if objects else r"[^/]+"
        patterns = [re.escape(gripper_topic), rf"{prefix}/(?:{names})/pose", r"/emp/status"]
        if gripper_state_topic:
            patterns.append(re.escape(gripper_state_topic))
        if images:
            patterns += [re.escape(t) for t in CAMERA_TOPICS]
        if ground_truth:
            patterns += list(GROUND_TRUTH_PATTERNS)
        if start_demonstrator or until_done:
            patterns.append(re.escape(f"{demonstrator}/state"))
        self._patterns = [re.compile(p) for p in patterns]

    def wants(self, topic: str) -> bool:
        return any(p.fullmatch(topic) for p in self._patterns)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="emp-record-demo",
        description="Record a camera-tracked demonstration (gripper pose, gripper state, "
        "object poses) "
        "to a rosbag2 MCAP bag.",
        epilog="Standard ROS arguments go after --ros-args (e.g. -p use_sim_time:=true).",
    )
    p.add_argument("-o", "--output", type=Path, default=None, help="bag directory to create")
    p.add_argument("--gripper-topic", default=DEFAULT_GRIPPER_TOPIC)
    p.add_argument(
        "--gripper-state-topic",
        default=DEFAULT_GRIPPER_STATE_TOPIC,
        help="JointState (width = position[0]), Float64 (width) or Bool (closed); '' for none",
    )
    p.add_argument("--object-prefix", default="/objects", help="records <prefix>/<name>/pose")
    p.add_argument(
        "--objects", nargs="*", default=(), help="only these object names (default: all)"
    )
    p.add_argument(
        "--images", action="store_true", help="also record the camera image and camera info"
    )
    p.add_argument(
        "--ground-truth", action="store_true", help="also the simulator's ground-truth poses"
    )
    p.add_argument(
        "--duration", type=float, default=None, help="stop after this long [s, node clock]"
    )
    p.add_argument(
        "--demonstrator", default="/sim/demonstrator", help="namespace of the scripted demonstrator"
    )
    p.add_argument(
        "--start-demonstrator",
        action="store_true",
        help="start the scripted demonstrator once the gripper is tracked",
    )
    p.add_argument(
        "--until-done", action="store_true", help="stop when the demonstrator reports 'done'"
    )
    p.add_argument(
        "--wait-timeout",
        type=float,
        default=60.0,
        help="give up when no gripper pose arrives within this long [s, wall]",
    )
    p.add_argument("--depth", type=int, default=1000, help="subscription history depth")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point of ``emp-record-demo``; returns the exit code."""
    argv = list(sys.argv if argv is None else argv)
    ros_at = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    args = _parser().parse_args(argv[1:ros_at])
    prog = "emp-record-demo"
    try:
        opts = DemoRecordOptions(
            args.output or default_output(),
            gripper_topic=args.gripper_topic,
            gripper_state_topic=args.gripper_state_topic or None,
            object_prefix=args.object_prefix,
            objects=args.objects,
            images=args.images,
            ground_truth=args.ground_truth,
            demonstrator=args.demonstrator,
            duration=args.duration,
            depth=args.depth,
            start_demonstrator=args.start_demonstrator,
            until_done=args.until_done,
            wait_timeout=args.wait_timeout,
        )
        writer = BagWriter(opts.output)
    except BagError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2

    configure_single_host_transport()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from .common import latched_qos

    stop: dict[str, Any] = {"signal": None}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signal"] = signum

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = SingleThreadedExecutor()
    code = 0
    failure = ""
    try:
        node = make_recorder_node(opts, writer)
        executor.add_node(node)
        log = node.get_logger()
        demo_state = {"value": None}
        start_pub = None
        if opts.start_demonstrator or opts.until_done:
            from std_msgs.msg import Empty, String

            node.create_subscription(
                String,
                f"{opts.demonstrator}/state",
                lambda m: demo_state.__setitem__("value", m.data),
                latched_qos(1),
            )
            if opts.start_demonstrator:
                start_pub = node.create_publisher(Empty, f"{opts.demonstrator}/start", 10)
        t_wall0 = time.monotonic()
        t_ref = None  # node-clock time the duration counts from [s]
        start_sent_wall = None
        while stop["signal"] is None and rclpy.ok():
            executor.spin_once(timeout_sec=0.02)
            now = node.get_clock().now().nanoseconds * 1e-9
            have_gripper = writer.counts.get(opts.gripper_topic, 0) > 0
            if not have_gripper and t_ref is None:
                if time.monotonic() - t_wall0 > opts.wait_timeout:
                    failure = (
                        f"no {opts.gripper_topic} message within {opts.wait_timeout:g} s: "
                        "is the tracker "
                        "running and the demonstration gripper in the camera's view?"
                    )
                    break
                continue
            if (
                start_pub is not None
                and demo_state["value"] != "running"
                and demo_state["value"] != "done"
            ):
                # (re-)request the start until the demonstrator says it runs
                if start_pub.get_subscription_count() > 0 and (
                    start_sent_wall is None or time.monotonic() - start_sent_wall > 2.0
                ):
                    start_pub.publish(Empty())
                    start_sent_wall = time.monotonic()
                    log.info(f"demonstrator start requested on {opts.demonstrator}/start")
                continue
            if t_ref is None:
                t_ref = now
                log.info("recording the demonstration")
            if opts.demo_duration is not None and now - t_ref >= opts.demo_duration:
                break
            if opts.until_done and demo_state["value"] == "done":
                log.info("demonstrator done")
                break
        drain_until = time.monotonic() + DRAIN_S
        while time.monotonic() < drain_until and rclpy.ok():
            executor.spin_once(timeout_sec=0.01)
    except Exception as exc:  # noqa: BLE001 - one line, still close the bag
        failure = f"{type(exc).__name__}: {exc}"
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    try:
        info = writer.close()
    except BagError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    counts = {t.name: t.message_count for t in info.topics}
    if failure:
        print(f"{prog}: error: {failure}", file=sys.stderr)
        code = 1
    elif counts.get(opts.gripper_topic, 0) == 0:
        print(
            f"{prog}: error: no {opts.gripper_topic} messages recorded: "
            "is the tracker running and the "
            "demonstration gripper in the camera's view?",
            file=sys.stderr,
        )
        code = 1
    if opts.gripper_state_topic and counts.get(opts.gripper_state_topic, 0) == 0:
        print(f"{prog}: warning: no gripper state on {opts.gripper_state_topic}", file=sys.stderr)
    n_obj = sum(1 for t in counts if t.startswith(opts.object_prefix + "/"))
    if n_obj == 0:
        print(f"{prog}: warning: no object poses under {opts.object_prefix}/", file=sys.stderr)
    summary = ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())) or "no topics"
    print(
        f"{prog}: wrote {info.message_count} messages over {info.duration_s:.3f} s "
        f"to {writer.path} ({summary})",
        file=sys.stderr,
    )
    return code


if __name__ == "__main__":
    sys.exit(main())

"""``emp-record``: record ROS 2 topics to a rosbag2 MCAP bag (our small ``ros2 bag record``).

Usage::

    emp-record -o run1 /joint_states /ee_pose /emp/desired_twist   # chosen topics
    emp-record -o run1 --all --exclude '^/camera/'                 # everything but ...
    emp-record -o run1 --duration 10 /joint_states --ros-args -p use_sim_time:=true
    python -m emp_ros.record ...                                   # same thing

Each topic's type is discovered from the ROS graph (``get_topic_names_and_types``) -- no type
arguments -- and its message class imported dynamically, so any installed message package
works as long as the Jazzy type store of ``rosbags`` knows the type (all standard messages).
Topics may appear late; the recorder subscribes as soon as a publisher shows up. The bytes
stored are exactly what the middleware delivered (``raw=True`` subscriptions), stamped with the
receive time on the node's clock (``use_sim_time`` is honoured).

Subscription QoS adapts to the publishers present when the topic is discovered: best effort
if any of them is best effort, transient local if all of them are (so latched messages are
recorded); history keep-last, depth ``--depth`` (1000). Their offered QoS goes to
``metadata.yaml``. ``--all`` skips ``/rosout`` and ``/parameter_events``.

Stop with Ctrl-C / SIGINT / SIGTERM (or ``--duration``): the bag is closed properly
(``metadata.yaml`` written, ``ros2 bag info`` works). A SIGKILL leaves an unreadable bag.
Exit codes: 0 on success, 1 on a runtime error, 2 on bad arguments (one-line message).
"""

from __future__ import annotations

import argparse
import importlib
import re
import signal
import sys
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from emp_core.io.bag import BagError, BagWriter, QosSpec, is_known_msgtype

from .common import configure_single_host_transport

__all__ = [
    "import_message_class",
    "qos_spec_from_profile",
    "qos_profile_for_publishers",
    "RecordOptions",
    "default_output",
    "make_recorder_node",
    "main",
]

SYSTEM_TOPICS = ("/rosout", "/parameter_events")
DRAIN_S = 0.25  # after a stop request, keep writing messages already received [s]
_TYPE_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)/(msg)/([A-Za-z_][A-Za-z0-9_]*)$")


def import_message_class(msgtype: str) -> type:
    """Import the Python class of a ROS 2 message type.

    Parameters
    ----------
    msgtype : str
        ``"pkg/msg/Type"``, as reported by the ROS graph.

    Raises
    ------
    BagError
        The name is malformed or the package is not installed.
    """
    match = _TYPE_RE.match(msgtype)
    if match is None:
        raise BagError(f"not a message type name 'pkg/msg/Type': {msgtype!r}")
    pkg, sub, name = match.groups()
    try:
        module = importlib.import_module(f"{pkg}.{sub}")
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f"cannot import message type {msgtype} ({exc})") from exc


def qos_spec_from_profile(profile: Any) -> QosSpec:
    """Convert an rclpy ``QoSProfile`` to a :class:`~emp_core.io.bag.QosSpec` (unknown -> default)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    reliability = (
        "best_effort" if profile.reliability == ReliabilityPolicy.BEST_EFFORT else "reliable"
    )
    durability = (
        "transient_local"
        if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        else "volatile"
    )
    history = "keep_all" if profile.history == HistoryPolicy.KEEP_ALL else "keep_last"
    return QosSpec(reliability, durability, history, max(int(profile.depth), 0))


def qos_profile_for_publishers(offered: Sequence[QosSpec], depth: int) -> Any:
    """The subscription QoS that matches every offered publisher QoS.

    Best effort if any publisher is best effort (a reliable reader cannot match a best-effort
    writer), transient local only if every publisher is (a transient-local reader cannot match
    a volatile writer); keep-last with ``depth``.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    best_effort = any(q.reliability == "best_effort" for q in offered)
    latched = bool(offered) and all(q.durability == "transient_local" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class RecordOptions:
    """Validated recorder options (see ``emp-record --help``)."""

    def __init__(
        self,
        output: Path,
        topics: Sequence[str] = (),
        all_topics: bool = False,
        exclude: str | None = None,
        duration: float | None = None,
        depth: int = 1000,
        discovery_period: float = 0.2,
    ) -> None:
        if not topics and not all_topics:
            raise BagError("give topics to record, or --all")
        if topics and all_topics:
            raise BagError("give topics or --all, not both")
        for name in topics:
            if not name.startswith("/"):
                raise BagError(f"topic names must be absolute (start with '/'), got {name!r}")
        if duration is not None and not duration > 0.0:
            raise BagError(f"--duration must be > 0 s, got {duration}")
        if depth < 1:
            raise BagError(f"--depth must be >= 1, got {depth}")
        try:
            self.exclude = re.compile(exclude) if exclude else None
        except re.error as exc:
            raise BagError(f"--exclude is not a valid regular expression: {exc}") from exc
        self.output = Path(output)
        self.topics = tuple(dict.fromkeys(topics))
        self.all_topics = all_topics
        self.duration = duration
        self.depth = depth
        self.discovery_period = discovery_period

    def wants(self, topic: str) -> bool:
        """Whether ``topic`` is to be recorded."""
        if self.all_topics:
            if topic in SYSTEM_TOPICS:
                return False
            return self.exclude is None or not self.exclude.search(topic)
        return topic in self.topics


def make_recorder_node(options: RecordOptions, writer: BagWriter) -> Any:
    """Create the recorder node (rclpy must be initialised). It writes into ``writer``."""
    from rclpy.node import Node

    class RecorderNode(Node):
        """Discovers the wanted topics, subscribes raw, writes every message to the bag."""

        def __init__(self) -> None:
            super().__init__("emp_recorder")
            self._rec_options = options
            self._rec_writer = writer
            self._rec_subs: dict[str, Any] = {}
            self._rec_skipped: set[str] = set()
            self.done = False
            self._rec_started = time.monotonic()
            self._discover()
            self.create_timer(options.discovery_period, self._discover)
            what = "all topics" if options.all_topics else ", ".join(options.topics)
            self.get_logger().info(f"recording {what} to {writer.path}")

        def _discover(self) -> None:
            if options.duration is not None and (
                time.monotonic() - self._rec_started >= options.duration
            ):
                self.done = True
            for name, types in self.get_topic_names_and_types():
                if name in self._rec_subs or name in self._rec_skipped:
                    continue
                if not options.wants(name):
                    continue
                if len(types) != 1:
                    self._skip(name, f"it has {len(types)} types {types}")
                    continue
                publishers = self.get_publishers_info_by_topic(name)
                if not publishers:
                    continue  # only subscribers so far: wait for a publisher, to match its QoS
                self._subscribe(name, types[0], publishers)

        def _skip(self, name: str, why: str) -> None:
            self._rec_skipped.add(name)
            self.get_logger().warning(f"not recording {name}: {why}")

        def _subscribe(self, name: str, msgtype: str, publishers: Sequence[Any]) -> None:
            if not is_known_msgtype(msgtype):
                self._skip(name, f"type {msgtype} is not in the rosbags Jazzy type store")
                return
            try:
                msg_class = import_message_class(msgtype)
            except BagError as exc:
                self._skip(name, str(exc))
                return
            offered = [qos_spec_from_profile(p.qos_profile) for p in publishers]
            self._rec_writer.add_topic(name, msgtype, offered)
            qos = qos_profile_for_publishers(offered, options.depth)
            self._rec_subs[name] = self.create_subscription(
                msg_class, name, lambda data, topic=name: self._on_message(topic, data), qos,
                raw=True,
            )
            self.get_logger().info(
                f"subscribed {name} [{msgtype}] ({qos.reliability.name.lower()}, "
                f"{qos.durability.name.lower()})"
            )

        def _on_message(self, topic: str, data: bytes) -> None:
            self._rec_writer.write(topic, self.get_clock().now().nanoseconds, data)

        def missing_topics(self) -> list[str]:
            """Requested topics never subscribed."""
            return [t for t in options.topics if t not in self._rec_subs]

    return RecorderNode()


def default_output() -> Path:
    """A bag directory named after the local time now, as ``ros2 bag record`` names it."""
    return Path(datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="emp-record",
        description="Record ROS 2 topics to a rosbag2 MCAP bag (types discovered from the graph).",
        epilog="Standard ROS arguments go after --ros-args (-r, -p, --params-file).",
    )
    parser.add_argument("topics", nargs="*", help="absolute topic names to record")
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="bag directory to create (default: rosbag2_<date>-<time>)")
    parser.add_argument("-a", "--all", action="store_true",
                        help="record every topic except /rosout and /parameter_events")
    parser.add_argument("--exclude", default=None, help="with --all: skip topics matching REGEX")
    parser.add_argument("--duration", type=float, default=None,
                        help="stop after this many seconds [s]")
    parser.add_argument("--depth", type=int, default=1000, help="subscription history depth")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point of ``emp-record``; returns the exit code."""
    argv = list(sys.argv if argv is None else argv)
    ros_args_at = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    parser = _parser()
    args = parser.parse_args(argv[1:ros_args_at])
    try:
        options = RecordOptions(
            output=args.output or default_output(), topics=args.topics, all_topics=args.all,
            exclude=args.exclude, duration=args.duration, depth=args.depth,
        )
        writer = BagWriter(options.output)
    except BagError as exc:
        print(f"emp-record: error: {exc}", file=sys.stderr)
        return 2

    configure_single_host_transport()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    # Our own handlers: a KeyboardInterrupt raised in the middle of a bag write would corrupt
    # the chunk being built, so signals only set a flag that the spin loop checks.
    stop = {"signal": None}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signal"] = signum

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = SingleThreadedExecutor()
    code = 0
    try:
        node = make_recorder_node(options, writer)
        executor.add_node(node)
        while stop["signal"] is None and not node.done and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
        # Drain what the middleware has already delivered to our readers.
        drain_until = time.monotonic() + DRAIN_S
        while time.monotonic() < drain_until and rclpy.ok():
            executor.spin_once(timeout_sec=0.01)
    except Exception as exc:  # noqa: BLE001 - report in one line, still close the bag
        print(f"emp-record: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        code = 1
    finally:
        missing = node.missing_topics() if node is not None else []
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
        print(f"emp-record: error: {exc}", file=sys.stderr)
        return 1
    for name in missing:
        print(f"emp-record: warning: topic {name} never appeared", file=sys.stderr)
    counts = ", ".join(f"{t.name}: {t.message_count}" for t in info.topics) or "no topics"
    print(
        f"emp-record: wrote {info.message_count} messages over {info.duration_s:.3f} s "
        f"to {writer.path} ({counts})",
        file=sys.stderr,
    )
    return code


if __name__ == "__main__":
    sys.exit(main())

"""``emp-play``: replay a rosbag2 bag's messages on their original timing (our ``ros2 bag play``).

Usage::

    emp-play run1                              # all topics, real time
    emp-play run1 --rate 2.0 --topics /ee_pose /objects/box/pose
    emp-play run1 --wait-for-subscribers 1     # start once every topic has a subscriber
    emp-play run1 --ros-args -r /ee_pose:=/replay/ee_pose
    python -m emp_ros.play ...                 # same thing

Message ``i`` is published at ``t_start + (stamp_i - stamp_0) / rate`` on the monotonic clock,
as the stored bytes, unchanged (``Publisher.publish(bytes)``): header stamps inside the messages
keep their recorded values. Publishers are reliable, keep-last (depth ``--depth``, 100), and
transient local only if the recorded publishers all were. Before exiting the player waits (up
to 2 s) until reliable subscribers acknowledged everything.

The bag is verified first (chunk CRCs, counts, every message decodes; ``--no-verify`` skips
this), so a corrupted or truncated bag fails before anything is published. Exit codes: 0 done
(or stopped by Ctrl-C / SIGINT / SIGTERM), 1 bad bag or runtime error, 2 bad arguments; errors
are one line on stderr (``emp-play: error: ...``). The summary line reports the count
published and the maximum lag behind schedule.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from emp_core.io.bag import BagError, BagInfo, BagReader, read_bag_info, verify_bag

from .common import configure_single_host_transport
from .record import import_message_class

__all__ = ["PlayStats", "main"]

ACK_TIMEOUT_S = 2.0  # wait this long for reliable subscribers to acknowledge at the end [s]


class PlayStats:
    """What a playback did: messages published and lag behind schedule [s]."""

    def __init__(self) -> None:
        self.published = 0
        self.max_lag_s = 0.0
        self.sum_lag_s = 0.0

    def add(self, lag_s: float) -> None:
        self.published += 1
        self.sum_lag_s += lag_s
        self.max_lag_s = max(self.max_lag_s, lag_s)

    @property
    def mean_lag_s(self) -> float:
        return self.sum_lag_s / self.published if self.published else 0.0


def _publisher_qos(info: BagInfo, topic: str, depth: int) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    offered = info.topic(topic).offered_qos
    latched = bool(offered) and all(q.durability == "transient_local" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(depth, max((q.depth for q in offered), default=0)),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _sleep_until(deadline_ns: int, stop: dict) -> None:
    while stop["signal"] is None:
        remaining = deadline_ns - time.monotonic_ns()
        if remaining <= 0:
            return
        time.sleep(min(remaining * 1e-9, 0.05))


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="emp-play",
        description="Replay a rosbag2 bag on its original timing.",
        epilog="Standard ROS arguments go after --ros-args (-r to remap topics).",
    )
    parser.add_argument("bag", type=Path, help="rosbag2 directory (or .mcap file)")
    parser.add_argument("-r", "--rate", type=float, default=1.0,
                        help="playback speed factor (2.0 = twice as fast)")
    parser.add_argument("--topics", nargs="+", default=None, help="only these topics")
    parser.add_argument("--loop", action="store_true", help="start over at the end, forever")
    parser.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                        help="before starting, wait until every publisher has N subscribers")
    parser.add_argument("--wait-timeout", type=float, default=10.0,
                        help="give up waiting for subscribers after this long [s] (then play)")
    parser.add_argument("--start-delay", type=float, default=0.0,
                        help="sleep this long after creating publishers [s]")
    parser.add_argument("--depth", type=int, default=100, help="publisher history depth")
    parser.add_argument("--no-verify", action="store_true",
                        help="skip the integrity check before playing")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point of ``emp-play``; returns the exit code."""
    argv = list(sys.argv if argv is None else argv)
    ros_args_at = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    args = _parser().parse_args(argv[1:ros_args_at])
    if not args.rate > 0.0:
        print(f"emp-play: error: --rate must be > 0, got {args.rate}", file=sys.stderr)
        return 2
    try:
        info = read_bag_info(args.bag) if args.no_verify else verify_bag(args.bag)
        topics = [t.name for t in info.topics] if args.topics is None else list(args.topics)
        for name in topics:
            info.topic(name)  # raises BagError on an unknown topic
        classes = {name: import_message_class(info.topic(name).msgtype) for name in topics}
    except BagError as exc:
        print(f"emp-play: error: {exc}", file=sys.stderr)
        return 1

    configure_single_host_transport()
    import rclpy
    from rclpy.duration import Duration
    from rclpy.signals import SignalHandlerOptions

    stop = {"signal": None}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signal"] = signum

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = rclpy.create_node("emp_player")
    log = node.get_logger()
    stats = PlayStats()
    code = 0
    try:
        publishers = {
            name: node.create_publisher(classes[name], name, _publisher_qos(info, name, args.depth))
            for name in topics
        }
        if args.wait_for_subscribers > 0:
            deadline = time.monotonic() + args.wait_timeout
            while stop["signal"] is None and time.monotonic() < deadline:
                lacking = [n for n, p in publishers.items()
                           if p.get_subscription_count() < args.wait_for_subscribers]
                if not lacking:
                    break
                time.sleep(0.02)
            else:
                if stop["signal"] is None:
                    log.warning(f"playing although these topics lack subscribers: {lacking}")
        if args.start_delay > 0.0:
            _sleep_until(time.monotonic_ns() + int(args.start_delay * 1e9), stop)
        log.info(f"playing {info.message_count} messages of {args.bag} at rate {args.rate}")
        while stop["signal"] is None:
            with BagReader(args.bag) as reader:
                start_ns = time.monotonic_ns()
                first_stamp = None
                for msg in reader.messages(topics):
                    if first_stamp is None:
                        first_stamp = msg.timestamp_ns
                    due = start_ns + int((msg.timestamp_ns - first_stamp) / args.rate)
                    _sleep_until(due, stop)
                    if stop["signal"] is not None:
                        break
                    publishers[msg.topic].publish(msg.data)
                    stats.add((time.monotonic_ns() - due) * 1e-9)
            if not args.loop:
                break
        for pub in publishers.values():
            pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
    except BagError as exc:
        print(f"emp-play: error: {exc}", file=sys.stderr)
        code = 1
    except Exception as exc:  # noqa: BLE001 - one line, non-zero
        print(f"emp-play: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        code = 1
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    print(
        f"emp-play: published {stats.published} messages, lag behind schedule: "
        f"max {stats.max_lag_s * 1e3:.2f} ms, mean {stats.mean_lag_s * 1e3:.2f} ms",
        file=sys.stderr,
    )
    return code


if __name__ == "__main__":
    sys.exit(main())

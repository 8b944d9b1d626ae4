"""Shared rclpy plumbing for every EMP node: process set-up, QoS profiles, main runner.

Keep node files thin: they convert messages to arrays, call the core, and convert back.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable, Sequence

__all__ = [
    "configure_single_host_transport",
    "sensor_qos",
    "command_qos",
    "latched_qos",
    "run_node",
]


def configure_single_host_transport() -> None:
    """Default Fast DDS to shared-memory transport only (no traffic on the network interface).

    Respects a value the user already set (multi-host use: ``FASTDDS_BUILTIN_TRANSPORTS=DEFAULT``).
    Must run before ``rclpy.init``.
    """
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")


def _keep_last_qos(depth: int, reliable: bool, transient_local: bool):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        history=HistoryPolicy.KEEP_LAST,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if transient_local
        else DurabilityPolicy.VOLATILE,
    )


def sensor_qos(depth: int = 5):
    """Best-effort, shallow, volatile: high-rate measurements (poses, joint states, images)."""
    return _keep_last_qos(depth, reliable=False, transient_local=False)


def command_qos(depth: int = 1):
    """Reliable keep-last: commands (torques, twists, gripper)."""
    return _keep_last_qos(depth, reliable=True, transient_local=False)


def latched_qos(depth: int = 1):
    """Reliable transient-local: slow-changing state a late joiner must still get (status, scene)."""
    return _keep_last_qos(depth, reliable=True, transient_local=True)


def run_node(
    node_factory: Callable[[], object],
    argv: Sequence[str] | None = None,
    multithreaded: bool = False,
) -> int:
    """Initialise rclpy with ``argv`` (standard ``--ros-args``), spin the node, shut down cleanly.

    Returns a process exit code: 0 on Ctrl-C / SIGINT / SIGTERM / external shutdown, 1 on an
    exception raised while constructing or spinning the node (the error is logged, not
    swallowed).

    Signals: rclpy's handlers shut the context down and wake the executor; the Python-level
    handlers installed here only record the signal, so no ``KeyboardInterrupt`` is raised in
    the middle of a callback (it can surface as an unrelated pybind11 error, "Unable to
    convert call argument", and a spurious exit code 1). An exception a callback raises
    because the context was shut down under it counts as part of the shutdown, not a failure.
    """
    configure_single_host_transport()
    import rclpy
    from rclpy.executors import (
        ExternalShutdownException,
        MultiThreadedExecutor,
        SingleThreadedExecutor,
    )

    args = list(sys.argv if argv is None else argv)
    signals_received: list[int] = []
    previous = {
        s: signal.signal(s, lambda signum, _frame: signals_received.append(signum))
        for s in (signal.SIGINT, signal.SIGTERM)
    }
    rclpy.init(args=args)  # its C handlers chain to the Python ones above
    node = None
    executor = MultiThreadedExecutor(num_threads=2) if multithreaded else SingleThreadedExecutor()
    code = 0
    try:
        node = node_factory()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - report and exit non-zero
        if signals_received or not rclpy.ok():
            print(
                f"[info] shutdown interrupted a callback: {type(exc).__name__}: {exc}",
                file=sys.stderr,
            )
        elif node is not None:
            node.get_logger().fatal(f"{type(exc).__name__}: {exc}")
            code = 1
        else:
            print(f"[fatal] {type(exc).__name__}: {exc}", file=sys.stderr)
            code = 1
    finally:
        executor.shutdown()
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return code

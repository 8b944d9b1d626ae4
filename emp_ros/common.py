"""Shared rclpy plumbing for every EMP node: process set-up, QoS profiles, main runner.

Keep node files thin: they convert messages to arrays, call the core, and convert back.
"""

from __future__ import annotations

import gc
import os
import signal
import struct
import sys
import threading
import time
from collections.abc import Callable, Sequence

__all__ = [
    "configure_single_host_transport",
    "sensor_qos",
    "command_qos",
    "latched_qos",
    "run_node",
    "freeze_startup_heap",
    "DIAGNOSTICS_TOPIC",
    "StatusReporter",
    "PolledSubscription",
    "SubscriptionWaitSet",
    "RawView",
    "RawClockReader",
    "NewestJobThread",
    "ParamSpec",
    "declare_parameters",
    "usage_text",
    "wants_help",
]

#: The standard ROS diagnostics topic (diagnostic_aggregator, rqt_robot_monitor read it).
DIAGNOSTICS_TOPIC = "/diagnostics"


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


def freeze_startup_heap() -> None:
    """Collect once, then exempt every object alive now from the cyclic garbage collector.

    A full (generation 2) collection walks every tracked object: ~0.1 M of them in a node
    (the imported modules, the learned policy) take 20-50 ms, a pytest process near the end
    of the suite (0.3 M) took up to 240 ms. Such a pause in a node that streams desired twists
    trips the controller's 0.1 s watchdog. After :func:`gc.freeze` a collection walks only
    what was allocated since; objects freed by reference counting are freed as before.
    """
    gc.collect()
    gc.freeze()


def run_node(
    node_factory: Callable[[], object],
    argv: Sequence[str] | None = None,
    multithreaded: bool = False,
    usage: str | None = None,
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

    ``usage``: printed (exit code 0, no node started) when ``-h`` / ``--help`` comes before
    any ``--ros-args``.
    """
    args = list(sys.argv if argv is None else argv)
    if usage is not None and wants_help(args):
        print(usage)
        return 0
    configure_single_host_transport()
    import rclpy
    from rclpy.executors import (
        ExternalShutdownException,
        MultiThreadedExecutor,
        SingleThreadedExecutor,
    )

    signals_received: list[int] = []
    previous = {
        s: signal.signal(s, lambda signum, _frame: signals_received.append(signum))
        for s in (signal.SIGINT, signal.SIGTERM)
    }
    rclpy.init(args=args)  # its C handlers chain to the Python ones above
    node = None
    executor = MultiThreadedExecutor(num_threads=2) if multithreaded else SingleThreadedExecutor()
    if os.environ.get("EMP_EXECUTOR_" + str(getattr(node_factory, "__name__", ""))) == "events":
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    code = 0
    try:
        node = node_factory()
        freeze_startup_heap()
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


class StatusReporter:
    """Publishes a node's ``DiagnosticArray`` on its status topic and on ``/diagnostics``.

    The report is made by a timer on the **steady (wall) clock**, never on the node's ROS
    clock: with ``use_sim_time`` a ROS timer stops when ``/clock`` stops (a dead simulator),
    and so would the one message that should say so. ``build()`` returns the node's statuses:
    :class:`emp_core.io.diagnostics_cdr.DiagnosticRecord` tuples (plain values: the cheap
    way) or :class:`diagnostic_msgs.msg.DiagnosticStatus` messages; the array is stamped with
    the node clock's time, so status messages line up with the data they describe, and
    written as CDR bytes once for both topics (:func:`~emp_core.io.diagnostics_cdr.
    encode_diagnostic_array`: the bytes ``serialize_message`` would write; ~0.1-0.2 ms for
    a report of 60 values where the message objects and rclpy's serialisation took ~1.5 ms
    of the node's thread on a loaded 2-core machine).

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the publishers and the timer.
    status_topic : str
        The node's own status topic (e.g. ``emp/status``), reliable transient-local depth 1.
    period_s : float
        Report period [s] of wall time (> 0).
    build : callable
        ``build() -> list[DiagnosticRecord | DiagnosticStatus]``; an exception (or a status
        that cannot be written: a level outside 0..255, a text that is not a string) is
        logged and reported as an ERROR status named after the node, never raised into the
        executor.
    """

    def __init__(self, node, status_topic: str, period_s: float, build) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType

        if not period_s > 0:
            raise ValueError(f"status period must be > 0 s, got {period_s!r}")
        self._node = node
        self._build = build
        self._status_pub = node.create_publisher(DiagnosticArray, status_topic, latched_qos(1))
        self._diag_pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, command_qos(10))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = node.create_timer(period_s, self.publish, clock=self._steady)
        self.published = 0
        #: ``time.perf_counter()`` [s] at which the next report is due (see
        #: :meth:`publish_if_due`; the timer keeps its own schedule)
        self.next_due = time.perf_counter() + period_s

    def publish_if_due(self, now: float) -> bool:
        """Publish the report if it is due at ``now`` (``time.perf_counter()`` [s]) and restart
        the timer's period: for a loop that serves its topics without the executor for a while
        (the report stays on time; the timer does not fire again right after). True if it
        published."""
        if now < self.next_due:
            return False
        self.publish()
        self.timer.reset()
        return True

    def publish(self) -> None:
        """Build and publish one report now (also called by the timer)."""
        from emp_core.exceptions import InvalidInputError
        from emp_core.io.diagnostics_cdr import encode_diagnostic_array

        name = self._node.get_name()
        try:
            statuses = [_as_record(s) for s in self._build()]
        except Exception as exc:  # noqa: BLE001 - a status must still go out
            statuses = [self._failed(name, f"status report failed: {type(exc).__name__}: {exc}")]
        sec, nanosec = divmod(self._node.get_clock().now().nanoseconds, 1_000_000_000)
        try:
            raw = encode_diagnostic_array(sec, nanosec, "", statuses)
        except InvalidInputError as exc:  # a level or a text that no message can carry
            raw = encode_diagnostic_array(
                sec, nanosec, "", [self._failed(name, f"status report failed: {exc}")]
            )
        self._status_pub.publish(raw)  # the same bytes on both topics
        self._diag_pub.publish(raw)
        self.published += 1
        self.next_due = time.perf_counter() + self.timer.timer_period_ns * 1e-9

    def _failed(self, name: str, text: str):
        """The ERROR status of a report that could not be built (logged, throttled)."""
        from emp_core.control.status import ERROR
        from emp_core.io.diagnostics_cdr import DiagnosticRecord

        self._node.get_logger().error(text, throttle_duration_sec=5.0)
        return DiagnosticRecord(ERROR, name, text, "", ())


def _as_record(status):
    """A :class:`~emp_core.io.diagnostics_cdr.DiagnosticRecord` (returned as it is) or a
    ``DiagnosticStatus`` message, as a record."""
    from emp_core.io.diagnostics_cdr import DiagnosticRecord

    if type(status) is DiagnosticRecord:
        return status
    level = status.level  # a message's byte field: bytes of length 1
    return DiagnosticRecord(
        level[0] if isinstance(level, bytes) and len(level) == 1 else level,
        status.name,
        status.message,
        status.hardware_id,
        [(kv.key, kv.value) for kv in status.values],
    )


class PolledSubscription:
    """A subscription read by polling (:meth:`take_latest`), never by an executor callback.

    For inputs whose rate the node does not control (poses from a tracker, a motion-capture
    system, another stack): each message an executor dispatches costs a Python callback
    (~0.1-0.3 ms here), so a 1 kHz stream on one topic could take a third of a core and
    starve the timers. This subscription lives on the node (its name is resolved and
    remapped like any other, it shows in the graph) but is not registered with the node's
    executor: the DDS layer keeps the newest ``depth`` messages (keep-last) and drops the
    rest without waking Python; the node reads them when IT wants to, at its own rate.

    Parameters
    ----------
    node : rclpy.node.Node
    msg_type : message class (e.g. ``geometry_msgs.msg.PoseStamped``)
    topic : str
        Topic name (relative names resolve in the node's namespace; remaps apply).
    qos : rclpy.qos.QoSProfile
        Use keep-last with a small depth (1: only the newest message is ever read).
    raw : bool
        :meth:`take_latest` returns the CDR bytes (decoded by the caller, e.g. with
        :mod:`emp_core.io.cdr`: rclpy's message objects cost tens of us) instead of a message.
    """

    def __init__(self, node, msg_type, topic: str, qos, raw: bool = False) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.qos import HistoryPolicy
        from rclpy.type_support import check_is_valid_msg_type

        check_is_valid_msg_type(msg_type)  # imports the type support the C layer needs
        self.msg_type = msg_type
        self.raw = bool(raw)
        self.topic = node.resolve_topic_name(topic)
        with node.handle:
            self._handle = _rclpy.Subscription(
                node.handle, msg_type, topic, qos.get_c_qos_profile()
            )
        self.received = 0  # messages taken (read) so far
        self.dropped = 0  # messages taken but superseded by a newer one in the same poll
        # keep-last 1: the reader holds the newest message only, one take reads it
        self._single = qos.history == HistoryPolicy.KEEP_LAST and qos.depth == 1

    def take_latest(self):
        """The newest message waiting (older waiting ones are discarded), or None."""
        if self._single:
            with self._handle:
                info = self._handle.take_message(self.msg_type, self.raw)
            if info is None:
                return None
            self.received += 1
            return info[0]
        latest = None
        with self._handle:
            while True:
                info = self._handle.take_message(self.msg_type, self.raw)
                if info is None:
                    break
                if latest is not None:
                    self.dropped += 1
                latest = info[0]
                self.received += 1
        return latest

    def publisher_count(self) -> int:
        """Publishers matched to this subscription."""
        with self._handle:
            return self._handle.get_publisher_count()

    def destroy(self) -> None:
        """Release the subscription (idempotent)."""
        if self._handle is not None:
            self._handle.destroy_when_not_in_use()
            self._handle = None


class SubscriptionWaitSet:
    """Take messages from a few subscriptions, waiting on a wait set that holds only them.

    The executors' generic wait over every entity of a node costs a few hundred us per wake-up
    on a small machine; a lockstep loop (the controller answering joint states, the simulator
    waiting for the torque that answers its state) waits on its hot subscriptions directly with
    this rclpy C-extension wait set, the device the executors use internally. Timers and
    services still run through the executor between such waits.

    Parameters
    ----------
    context : rclpy.context.Context
        The nodes' context.
    capacity : int
        The most subscriptions waited on at once.
    """

    def __init__(self, context, capacity: int) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self._ctx = context
        with context.handle:
            self._ws = _rclpy.WaitSet(capacity, 0, 0, 0, 0, 0, context.handle)

    def _wait(self, subscriptions, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` [s] for one of ``subscriptions``; False if none got data."""
        ws = self._ws
        with self._ctx.handle:
            ws.clear_entities()
            for sub in subscriptions:
                with sub.handle:
                    ws.add_subscription(sub.handle)
            ws.wait(int(timeout_s * 1e9))
            return bool(ws.get_ready_entities("subscription"))

    def take(self, sub, timeout_s: float):
        """The next message of ``sub``, waiting up to ``timeout_s`` [s]; None if none came."""
        with sub.handle, self._ctx.handle:
            info = sub.handle.take_message(sub.msg_type, sub.raw)
        if info is None:
            if not self._wait((sub,), timeout_s):
                return None
            with sub.handle, self._ctx.handle:
                info = sub.handle.take_message(sub.msg_type, sub.raw)
        return None if info is None else info[0]

    def wait_and_take(self, sub, timeout_s: float):
        """The next message of ``sub``: wait up to ``timeout_s`` [s], then take it; None if
        none came. One take per message where :meth:`take` tries one before waiting: for a
        stream that is read as it arrives (a message already waiting ends the wait at once).
        The take follows the wait whatever woke it (a timeout finds nothing to take): one
        pass through the wait set's entities fewer than :meth:`_wait`, on a path taken at the
        control rate."""
        ws, handle = self._ws, sub.handle
        with self._ctx.handle, handle:
            ws.clear_entities()
            ws.add_subscription(handle)
            ws.wait(int(timeout_s * 1e9))
            info = handle.take_message(sub.msg_type, sub.raw)
        return None if info is None else info[0]

    def serve(self, entries, timeout_s: float) -> bool:
        """Dispatch every message ready on ``entries`` ((subscription, handler) pairs, in priority
        order); wait up to ``timeout_s`` [s] if none is. False if nothing came."""
        for attempt in (0, 1):
            took = False
            for sub, handler in entries:
                with sub.handle, self._ctx.handle:
                    info = sub.handle.take_message(sub.msg_type, sub.raw)
                if info is not None:
                    handler(info[0])
                    took = True
            if took or attempt:
                return took
            if not self._wait([sub for sub, _ in entries], timeout_s):
                return False
        return False


class RawView:
    """A subscription as :class:`SubscriptionWaitSet` reads it, as CDR bytes whatever its own
    ``raw`` flag (e.g. rclpy's ``/clock`` reader, a plain subscription, read raw on a fast
    path).

    Parameters
    ----------
    sub : rclpy.subscription.Subscription
    """

    __slots__ = ("handle", "msg_type", "raw")

    def __init__(self, sub) -> None:
        self.handle = sub.handle
        self.msg_type = sub.msg_type
        self.raw = True


class RawClockReader:
    """rclpy's ``/clock`` reader of a node (``use_sim_time``), for a fast path's wait set.

    :meth:`entry` is the (subscription, handler) pair for :meth:`SubscriptionWaitSet.serve`:
    the message is taken as CDR bytes and its time handed to the node's time source. rclpy's
    own path (a Python Clock message, ``TimeSource.clock_callback``, a ``Time`` object per
    clock) costs ~50 us per message on a loaded 2-core machine; here the stamp is unpacked
    from the bytes and set on each clock of the time source through its C handle, the same
    call ``ROSClock.set_ros_time_override`` makes (an rclpy without those internals gets
    ``clock_callback`` with a message, as before). ``undecodable`` counts messages that were
    not a Clock; ``newest_ns`` is the newest time set [ns] (None before the first).

    Parameters
    ----------
    node : rclpy.node.Node
    """

    def __init__(self, node) -> None:
        from rclpy.clock import ClockType
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.time import Time
        from rosgraph_msgs.msg import Clock

        self._stamp = struct.Struct("<iI")  # parse_clock's format, read inline (hot path)
        self._time_source = node._time_source
        self._msg = Clock()
        self._Time = Time
        self._point = _rclpy.rcl_time_point_t
        self._ros_time = ClockType.ROS_TIME
        self._fast = isinstance(getattr(self._time_source, "_associated_clocks", None), set)
        self.undecodable = 0
        self.newest_ns: int | None = None

    def entry(self):
        """(RawView of the /clock reader, handler), or None without ``use_sim_time``."""
        sub = getattr(self._time_source, "_clock_sub", None)
        return None if sub is None else (RawView(sub), self.on_raw)

    def view(self):
        """The /clock reader as a :class:`RawView`, or None without ``use_sim_time``."""
        sub = getattr(self._time_source, "_clock_sub", None)
        return None if sub is None else RawView(sub)

    def drain(self) -> None:
        """Take the newest /clock waiting, if any, into the time source (no wait; reading it
        when its time is needed instead of waking up for every message)."""
        sub = getattr(self._time_source, "_clock_sub", None)
        if sub is None:
            return
        latest = None
        with sub.handle:
            while True:
                info = sub.handle.take_message(sub.msg_type, True)
                if info is None:
                    break
                latest = info[0]
        if latest is not None:
            self.on_raw(latest)

    def on_raw(self, raw: bytes) -> int | None:
        """One /clock message as CDR bytes (:func:`emp_core.io.cdr.parse_clock`'s format):
        the node's clock jumps to it. Returns the time set [ns] (None: not a Clock, counted in
        ``undecodable``; the clock is left as it was)."""
        if len(raw) < 12 or raw[:2] != b"\x00\x01":  # what parse_clock refuses
            self.undecodable += 1
            return None
        sec, nanosec = self._stamp.unpack_from(raw, 4)
        ns = sec * 1_000_000_000 + nanosec
        if sec < 0 or ns >= 1 << 63:
            self.undecodable += 1
            return None
        self.newest_ns = ns
        ts = self._time_source
        if not self._fast:
            c = self._msg.clock
            c.sec, c.nanosec = sec, nanosec
            ts.clock_callback(self._msg)
            return ns
        point = self._point(ns, self._ros_time)
        for clock in ts._associated_clocks:
            handle = clock.handle
            with handle:
                handle.set_ros_time_override(point)
        # what clock_callback keeps for a clock attached later
        last = self._Time.__new__(self._Time)
        last._time_handle = point
        ts._last_time_set = last
        return ns


class NewestJobThread:
    """One long-lived thread that runs ``work(job)`` on the newest job submitted.

    For slow side work of a node (building markers) that must never hold up its timers: a job
    not started yet is replaced by a newer one, and the thread exists once -- starting a thread
    per job would block the submitting thread in ``Thread.start()`` until the new one runs.
    An exception of ``work`` goes to ``on_error(exc)`` and the thread carries on.
    """

    def __init__(
        self,
        work: Callable[[object], None],
        name: str,
        on_error: Callable[[Exception], None] | None = None,
    ) -> None:
        self._work = work
        self._on_error = on_error
        self._cv = threading.Condition()
        self._job: object | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: object) -> None:
        """Hand over ``job`` (replacing one not started yet)."""
        with self._cv:
            self._job = job
            self._cv.notify()

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (a job running is finished first; waits up to ``timeout_s`` [s])."""
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout_s)

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._job is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                job, self._job = self._job, None
            try:
                self._work(job)
            except Exception as exc:  # noqa: BLE001 - side work never ends the thread
                if self._on_error is not None:
                    self._on_error(exc)


def wants_help(argv: Sequence[str]) -> bool:
    """``-h`` / ``--help`` among the arguments before ``--ros-args`` (``argv[0]`` = program)."""
    head = list(argv[1:])
    if "--ros-args" in head:
        head = head[: head.index("--ros-args")]
    return "-h" in head or "--help" in head


class ParamSpec:
    """A node parameter: default, description (with its unit), range, read-only flag.

    ``low``/``high`` give a FloatingPointRange (float default) or IntegerRange (int default)
    that rclpy enforces on every set; ``read_only`` parameters are refused after start, with
    rclpy's reason.
    """

    __slots__ = ("default", "description", "low", "high", "read_only", "choices")

    def __init__(
        self,
        default,
        description: str,
        low: float | None = None,
        high: float | None = None,
        read_only: bool = True,
        choices: Sequence[str] | None = None,
    ) -> None:
        self.default = default
        self.description = description
        self.low, self.high = low, high
        self.read_only = read_only
        self.choices = tuple(choices) if choices else None

    def descriptor(self):
        """The ``rcl_interfaces/ParameterDescriptor`` of this parameter."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

        text = self.description
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        d = ParameterDescriptor(description=text, read_only=self.read_only)
        if self.low is not None and self.high is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high))]
            elif isinstance(self.default, float):
                d.floating_point_range = [
                    FloatingPointRange(from_value=float(self.low), to_value=float(self.high))
                ]
        return d


def declare_parameters(node, specs: dict[str, ParamSpec]) -> dict:
    """Declare every parameter of ``specs`` on ``node`` with its descriptor; return the values."""
    return {
        name: node.declare_parameter(name, spec.default, spec.descriptor()).value
        for name, spec in specs.items()
    }


def usage_text(doc: str | None, program: str, specs: dict[str, ParamSpec]) -> str:
    """``--help`` text: the module docstring's first paragraph, how to run, the parameters."""
    head = (doc or "").strip().split("\n\n")[0]
    lines = [
        head,
        "",
        f"usage: {program} [-h] [--ros-args -p NAME:=VALUE ... -r FROM:=TO ... "
        "--params-file FILE]",
        "",
        "parameters (default; range; [runtime] = may be changed while running):",
    ]
    for name, sp in specs.items():
        rng = f"; [{sp.low:g}, {sp.high:g}]" if sp.low is not None and sp.high is not None else ""
        rt = "" if sp.read_only else " [runtime]"
        default = repr(sp.default)
        if len(default) > 40:
            default = default[:37] + "..."
        lines.append(f"  {name} ({default}{rng}){rt}: {sp.description}")
    return "\n".join(lines)

"""Harness for node-level tests: isolated DDS domains, node processes, an in-process client.

Used by every test that starts real nodes over real DDS (shared-memory transport only).

- :func:`unique_domain_id` -- a ``ROS_DOMAIN_ID`` in 1..200 that no other process using
  this module holds at the same time (an exclusive lock file per id), so parallel pytest
  runs on one machine do not see each other's nodes.
- :class:`NodeProcess` -- context manager that runs ``python -m <module> [args] --ros-args
  ...`` in that domain with ``FASTDDS_BUILTIN_TRANSPORTS=SHM``, logs to a file, and stops it
  with SIGINT (then SIGKILL) on exit, keeping the exit code.
- :class:`TestClient` -- an rclpy context + node in that domain, spun in a background
  thread, with ``wait_for_publisher``, ``wait_for_subscriber``, ``wait_for_message``,
  collecting subscriptions and cached publishers.
- :class:`PoseStreamer` -- publishes a (settable or moving) PoseStamped at a fixed wall-clock
  rate from a thread through a :class:`TestClient` (object pose streams).

Discovery is waited for with timeouts (default 15 s), never with fixed sleeps.

The zero-torque echo peer of the simulator's lockstep loop is :mod:`emp_ros.zero_torque_echo`.

Example::

    from emp_ros.testing import NodeProcess, TestClient, unique_domain_id

    dom = unique_domain_id()
    with NodeProcess("sim", domain_id=dom, params={"mode": "lockstep"}) as sim, \\
            TestClient(dom) as client:
        client.wait_for_publisher("/joint_states")
        msg = client.wait_for_message("/joint_states", JointState, timeout=10.0)
"""

from __future__ import annotations

import fcntl
import itertools
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from emp_core.robot.fr3 import BASE_FRAME
from emp_ros.common import freeze_startup_heap

__all__ = [
    "REPO_ROOT",
    "DISCOVERY_TIMEOUT_S",
    "unique_domain_id",
    "node_env",
    "format_param",
    "ros_args",
    "NodeProcess",
    "closed_loop_graph",
    "Collector",
    "TestClient",
    "wait_until",
    "CpuMonitor",
    "PoseStreamer",
]

REPO_ROOT = Path(__file__).resolve().parents[1]
DISCOVERY_TIMEOUT_S = 15.0
_DOMAIN_MIN, _DOMAIN_MAX = 1, 200
_LOCK_DIR = Path(tempfile.gettempdir()) / "emp_ros_domain_locks"
_domain_locks: dict[int, int] = {}  # domain id -> open lock fd (held for the process lifetime)
_domain_counter = itertools.count()
_domain_mutex = threading.Lock()


def unique_domain_id() -> int:
    """A ``ROS_DOMAIN_ID`` in [1, 200] not currently held by any other process using this module.

    Each call returns a different id (a per-process counter, offset by the pid, picks the
    candidate; an exclusive ``flock`` on ``$TMPDIR/emp_ros_domain_locks/<id>.lock`` claims it).
    Locks are released when the process exits. If every id is taken, the oldest id this process
    holds is reused.
    """
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    n = _DOMAIN_MAX - _DOMAIN_MIN + 1
    with _domain_mutex:
        start = (os.getpid() * 37 + next(_domain_counter) * 7) % n
        for k in range(n):
            dom = _DOMAIN_MIN + (start + k) % n
            if dom in _domain_locks:
                continue
            fd = os.open(_LOCK_DIR / f"{dom}.lock", os.O_CREAT | os.O_RDWR, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            _domain_locks[dom] = fd
            return dom
        # Everything is taken: reuse our own oldest claim.
        dom = next(iter(_domain_locks))
        _domain_locks[dom] = _domain_locks.pop(dom)
        return dom


def node_env(domain_id: int, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment of a child node: this one, plus the domain, SHM-only DDS, unbuffered output.

    ``_ROS_WHEELS_BOOTSTRAP_COMPLETE`` is removed so the child's ROS wheels start-up hook sets
    its own library path (a child that inherits the flag without the path fails to import rclpy).
    """
    env = dict(os.environ)
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "SHM"
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    env.setdefault("MPLBACKEND", "Agg")
    pp = env.get("PYTHONPATH", "")
    env["PYTHONPATH"] = str(REPO_ROOT) + (os.pathsep + pp if pp else "")
    if extra:
        env.update(extra)
    return env


def format_param(value: Any) -> str:
    """A Python value as a ``-p name:=value`` string that ROS parses back to the same type.

    Floats always carry a decimal point (``30`` would be an integer and a double parameter
    rejects it), booleans are ``true``/``false``, sequences become YAML lists.
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        r = repr(value)
        return r if any(c in r for c in ".eEn") else r + ".0"
    if isinstance(value, str):
        return value
    if isinstance(value, Iterable):
        return "[" + ", ".join(format_param(v) for v in value) + "]"
    raise TypeError(f"cannot format parameter value {value!r}")


def ros_args(
    params: Mapping[str, Any] | None = None,
    remaps: Mapping[str, str] | None = None,
    params_file: str | Path | None = None,
    node_name: str | None = None,
) -> list[str]:
    """``--ros-args`` list for the given parameters, remappings, parameter file and node name."""
    out = ["--ros-args"]
    if node_name:
        out += ["-r", f"__node:={node_name}"]
    for k, v in (remaps or {}).items():
        out += ["-r", f"{k}:={v}"]
    if params_file is not None:
        out += ["--params-file", str(params_file)]
    for k, v in (params or {}).items():
        out += ["-p", f"{k}:={format_param(v)}"]
    return out


class NodeProcess:
    """Run ``python -m <module> [args] --ros-args ...`` in a domain; stop it on exit.

    Parameters
    ----------
    module : str
        Module run with ``python -m`` (from the repository root), e.g. ``"sim"``.
    domain_id : int
        ``ROS_DOMAIN_ID`` of the child.
    params, remaps, params_file, node_name
        Turned into ``--ros-args`` (see :func:`ros_args`).
    args : sequence of str
        Arguments placed before ``--ros-args``.
    env : mapping, optional
        Extra environment variables.
    log_path : path, optional
        Where stdout+stderr go (default: a temporary file, kept after exit for inspection).
    stop_timeout_s : float
        Wait after SIGINT before SIGKILL [s].

    Attributes
    ----------
    returncode : int or None
        Exit code after :meth:`stop` (negative: killed by that signal).
    killed : bool
        True if SIGKILL was needed.
    """

    def __init__(
        self,
        module: str,
        *,
        domain_id: int,
        params: Mapping[str, Any] | None = None,
        remaps: Mapping[str, str] | None = None,
        params_file: str | Path | None = None,
        node_name: str | None = None,
        args: Sequence[str] = (),
        env: Mapping[str, str] | None = None,
        log_path: str | Path | None = None,
        stop_timeout_s: float = 10.0,
    ) -> None:
        self.module = module
        self.domain_id = int(domain_id)
        self.cmd = [
            sys.executable,
            "-m",
            module,
            *args,
            *ros_args(params, remaps, params_file, node_name),
        ]
        self.env = node_env(self.domain_id, env)
        if log_path is None:
            fd, name = tempfile.mkstemp(prefix=f"{module.replace('.', '_')}_", suffix=".log")
            os.close(fd)
            log_path = name
        self.log_path = Path(log_path)
        self.stop_timeout_s = stop_timeout_s
        self.proc: subprocess.Popen | None = None
        self.returncode: int | None = None
        self.killed = False

    def start(self) -> NodeProcess:
        """Start the process (idempotent)."""
        if self.proc is None:
            self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in stop()
            self.proc = subprocess.Popen(
                self.cmd,
                env=self.env,
                cwd=REPO_ROOT,
                stdout=self._log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
            )
        return self

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def running(self) -> bool:
        """True while the process is alive."""
        return self.proc is not None and self.proc.poll() is None

    def assert_running(self) -> None:
        """Raise AssertionError (with the log tail) if the process has exited."""
        if not self.running():
            code = None if self.proc is None else self.proc.returncode
            raise AssertionError(f"{self.module} exited with code {code}:\n{self.log_tail()}")

    def log_text(self) -> str:
        """The whole log so far."""
        try:
            return self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def log_tail(self, n_lines: int = 40) -> str:
        return "\n".join(self.log_text().splitlines()[-n_lines:])

    def wait_for_log(self, text: str, timeout: float = DISCOVERY_TIMEOUT_S) -> bool:
        """Wait until ``text`` appears in the log (or the process dies); True if it did."""
        return (
            wait_until(lambda: text in self.log_text() or not self.running(), timeout)
            and text in self.log_text()
        )

    def stop(self, timeout: float | None = None) -> int | None:
        """SIGINT, wait ``timeout`` (default ``stop_timeout_s``), then SIGKILL; returns the code."""
        if self.proc is None:
            return self.returncode
        timeout = self.stop_timeout_s if timeout is None else timeout
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.killed = True
                self.proc.kill()
                self.proc.wait(5.0)
        self.returncode = self.proc.returncode
        self._log.close()
        return self.returncode

    def __enter__(self) -> NodeProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def closed_loop_graph(
    description: str,
    task_file: str | Path,
    *,
    sim: Mapping[str, Any] | None = None,
    controller: Mapping[str, Any] | None = None,
    policy: Mapping[str, Any] | None = None,
    policy_module: str = "emp_ros.policy_node",
) -> dict[str, Any]:
    """The emp-launch graph (a dict, for ``yaml.safe_dump``) of sim + controller + policy.

    Base parameters: the sim in lockstep at 1 kHz in the ``empty`` scene without camera,
    ``/clock`` at the policy's control rate (``clock_hz`` = ``control_rate_hz``, default 200:
    the policy's ticks fall on /clock messages, and a faster /clock only costs every
    ``use_sim_time`` node a message per step), the controller and the policy (``task_file``)
    on sim time; ``sim`` / ``controller`` / ``policy`` add to or override them.
    ``on_exit: stop_all``, ``stop_timeout`` 5 s.
    """
    clock_hz = float((policy or {}).get("control_rate_hz", 200.0))
    base_sim = {
        "scene": "empty",
        "mode": "lockstep",
        "step_hz": 1000.0,
        "camera_enabled": False,
        "clock_hz": clock_hz,
    }
    return {
        "description": description,
        "on_exit": "stop_all",
        "stop_timeout": 5.0,
        "nodes": [
            {"name": "sim", "module": "sim.sim_node", "parameters": [{**base_sim, **(sim or {})}]},
            {
                "name": "controller",
                "module": "emp_ros.controller_node",
                "parameters": [{"use_sim_time": True, **(controller or {})}],
            },
            {
                "name": "policy",
                "module": policy_module,
                "parameters": [
                    {"task_file": str(task_file), "use_sim_time": True, **(policy or {})}
                ],
            },
        ],
    }


def launch_graph(
    graph: str | Path,
    domain_id: int,
    log_path: str | Path,
    extra_env: Mapping[str, str] | None = None,
) -> subprocess.Popen:
    """Start ``emp_ros.launch graph`` in its own process group, output to ``log_path``.

    Stop it with :func:`stop_launched` (which also closes the log file).
    """
    log = open(log_path, "wb")  # noqa: SIM115 - closed by stop_launched
    proc = subprocess.Popen(
        [sys.executable, "-m", "emp_ros.launch", str(graph)],
        cwd=REPO_ROOT,
        env=node_env(domain_id, extra_env),
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    proc.log_file = log  # type: ignore[attr-defined]
    return proc


def stop_launched(proc: subprocess.Popen) -> None:
    """SIGINT the launcher's process group (SIGKILL after 30 s); close its log."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(30.0)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10.0)
    log = getattr(proc, "log_file", None)
    if log is not None:
        log.close()


def bag_poses(bag: str | Path, topic: str):
    """(n, 8) rows (header stamp [s], pose (7,)) of a PoseStamped topic of a bag."""
    import numpy as np

    from emp_core.io.bag import BagReader, deserialize_message

    rows = []
    with BagReader(bag) as reader:
        for m in reader.messages([topic]):
            msg = deserialize_message(m.data, m.msgtype)
            p, o = msg.pose.position, msg.pose.orientation
            stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            rows.append((stamp, p.x, p.y, p.z, o.x, o.y, o.z, o.w))
    return np.array(rows).reshape(-1, 8)


def wait_until(predicate: Callable[[], bool], timeout: float, period: float = 0.02) -> bool:
    """Poll ``predicate`` until it is true or ``timeout`` [s] passes; returns its last value."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(period)


class CpuMonitor:
    """How much CPU other processes used while ours ran (Linux ``/proc``), for perf tests.

    ``start()`` then ``stop()`` gives ``others_cores``: the average number of cores busy with
    processes other than ``pids`` (and this process) over the interval, so a performance test
    can tell "our code is slow" from "the machine was busy".
    """

    def __init__(self, pids: Iterable[int | None] = ()) -> None:
        self.pids = [p for p in pids if p is not None] + [os.getpid()]
        self._tick = os.sysconf("SC_CLK_TCK")
        self.others_cores: float | None = None
        self.ours_cores: float | None = None

    @staticmethod
    def _busy_ticks() -> int:
        with open("/proc/stat") as f:
            vals = [int(v) for v in f.readline().split()[1:]]
        idle = vals[3] + (vals[4] if len(vals) > 4 else 0)
        return sum(vals[:8]) - idle

    def _ours_ticks(self) -> int:
        total = 0
        for pid in self.pids:
            try:
                with open(f"/proc/{pid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                total += int(fields[11]) + int(fields[12])  # utime, stime
            except (FileNotFoundError, ProcessLookupError, IndexError):
                pass
        return total

    def start(self) -> CpuMonitor:
        self._t0 = time.monotonic()
        self._busy0 = self._busy_ticks()
        self._ours0 = self._ours_ticks()
        return self

    def stop(self) -> float:
        """Returns ``others_cores`` (also stored, with ``ours_cores``)."""
        wall = max(time.monotonic() - self._t0, 1e-9)
        busy = (self._busy_ticks() - self._busy0) / self._tick
        ours = (self._ours_ticks() - self._ours0) / self._tick
        self.ours_cores = ours / wall
        self.others_cores = max(busy - ours, 0.0) / wall
        return self.others_cores


class Collector:
    """Messages of one subscription, with their arrival times (``time.monotonic``).

    ``messages`` and ``times`` are bounded deques (``maxlen``); ``count`` counts all.
    Waiting raises RuntimeError once the client that feeds it has stopped taking messages
    (:meth:`fail`): a wait would otherwise time out and blame the node under test.
    """

    def __init__(self, maxlen: int = 100000) -> None:
        self.messages: deque = deque(maxlen=maxlen)
        self.times: deque = deque(maxlen=maxlen)
        self.count = 0
        self._cond = threading.Condition()
        self._failure: str | None = None

    def fail(self, reason: str) -> None:
        """No more messages will come (``reason``): wake and fail every wait."""
        with self._cond:
            self._failure = reason
            self._cond.notify_all()

    def _check(self) -> None:
        if self._failure is not None:
            raise RuntimeError(f"the test client stopped taking messages: {self._failure}")

    def _add(self, msg: Any) -> None:
        with self._cond:
            self.messages.append(msg)
            self.times.append(time.monotonic())
            self.count += 1
            self._cond.notify_all()

    @property
    def last(self) -> Any:
        with self._cond:
            return self.messages[-1] if self.messages else None

    def snapshot(self) -> list:
        with self._cond:
            return list(self.messages)

    def clear(self) -> None:
        with self._cond:
            self.messages.clear()
            self.times.clear()

    def wait_for(
        self,
        predicate: Callable[[Any], bool] | None = None,
        timeout: float = 10.0,
        after_count: int = 0,
    ) -> Any:
        """Wait for a message numbered > ``after_count`` matching ``predicate`` (None: timeout)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                first_new = max(0, len(self.messages) - (self.count - after_count))
                for msg in itertools.islice(self.messages, first_new, None):
                    if predicate is None or predicate(msg):
                        return msg
                self._check()
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(remaining)

    def wait_for_count(self, n: int, timeout: float = 10.0) -> bool:
        """Wait until at least ``n`` messages arrived in total."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.count < n:
                self._check()
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._cond.wait(remaining)
            return True


class TestClient:
    """An rclpy node in its own context and domain, spun in a background thread.

    Parameters
    ----------
    domain_id : int
    name : str
        Node name.
    use_sim_time : bool
        Follow ``/clock`` (for stamping messages sent into a simulated-time graph).

    Notes
    -----
    Subscriptions default to RELIABLE keep-last(100) (matches reliable publishers only);
    pass ``qos=emp_ros.common.sensor_qos()`` for best-effort publishers. Callbacks run in the
    spin thread; :class:`Collector` is thread-safe.
    """

    __test__ = False  # not a pytest test class

    def __init__(
        self, domain_id: int, name: str = "test_client", use_sim_time: bool = False
    ) -> None:
        os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        self.domain_id = int(domain_id)
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        # use_sim_time: the client's clock follows /clock, so what it stamps is on the graph's
        # clock (nodes reject stamps from the future and judge staleness by them)
        overrides = [Parameter("use_sim_time", value=True)] if use_sim_time else []
        self.node = rclpy.create_node(name, context=self.context, parameter_overrides=overrides)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
        self.collectors: dict[str, Collector] = {}
        self._subs: dict[str, Any] = {}
        self._pubs: dict[str, Any] = {}
        self._thread = threading.Thread(target=self._spin, name=f"{name}-spin", daemon=True)
        self._closed = False
        # the client often plays a real-time part (the policy's twist stream of a closed-loop
        # test): a full garbage collection of the pytest process's heap paused it for up to
        # 240 ms late in a suite run, more than the controller's watchdog allows
        freeze_startup_heap()
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except (ExternalShutdownException, KeyboardInterrupt):
            pass
        except Exception as exc:  # noqa: BLE001 - shutting down under the executor's feet
            if not self._closed:
                # e.g. a test's callback raised: every collector's wait fails with the cause
                with self._lock:
                    collectors = list(self.collectors.values())
                for col in collectors:
                    col.fail(f"its executor thread ended with {type(exc).__name__}: {exc}")
                raise

    @staticmethod
    def _default_qos(depth: int = 100):
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        return QoSProfile(
            depth=depth,
            reliability=ReliabilityPolicy.RELIABLE,
            history=HistoryPolicy.KEEP_LAST,
            durability=DurabilityPolicy.VOLATILE,
        )

    # ---------------------------------------------------------------- graph
    def wait_for_publisher(
        self, topic: str, timeout: float = DISCOVERY_TIMEOUT_S, count: int = 1
    ) -> bool:
        """Wait until ``topic`` has at least ``count`` publishers (from this node's view)."""
        return wait_until(lambda: self.node.count_publishers(topic) >= count, timeout)

    def wait_for_subscriber(
        self, topic: str, timeout: float = DISCOVERY_TIMEOUT_S, count: int = 1
    ) -> bool:
        """Wait until ``topic`` has at least ``count`` subscribers other than this client's."""

        def enough() -> bool:
            infos = self.node.get_subscriptions_info_by_topic(topic)
            others = [
                i
                for i in infos
                if i.node_name != self.node.get_name()
                or i.node_namespace != self.node.get_namespace()
            ]
            return len(others) >= count

        return wait_until(enough, timeout)

    def wait_for_matched(
        self, topic: str, timeout: float = DISCOVERY_TIMEOUT_S, count: int = 1
    ) -> bool:
        """Wait until this client's subscription/publisher on ``topic`` is matched ``count`` times.

        Stronger than :meth:`wait_for_publisher`: data will now flow between the two ends.
        """

        def matched() -> bool:
            n = 0
            if topic in self._subs:
                n = max(n, self._subs[topic].get_publisher_count())
            if topic in self._pubs:
                n = max(n, self._pubs[topic].get_subscription_count())
            return n >= count

        return wait_until(matched, timeout)

    # ---------------------------------------------------------------- subscriptions
    def subscribe(
        self, topic: str, msg_type: type, qos: Any = None, maxlen: int = 100000
    ) -> Collector:
        """Start collecting ``topic`` (idempotent per topic); returns its :class:`Collector`."""
        with self._lock:
            if topic in self.collectors:
                return self.collectors[topic]
            col = Collector(maxlen)
            self.collectors[topic] = col
            self._subs[topic] = self.node.create_subscription(
                msg_type, topic, col._add, qos if qos is not None else self._default_qos()
            )
            return col

    def wait_for_message(
        self,
        topic: str,
        msg_type: type,
        timeout: float = DISCOVERY_TIMEOUT_S,
        predicate: Callable[[Any], bool] | None = None,
        qos: Any = None,
        new_only: bool = False,
    ) -> Any:
        """First message on ``topic`` matching ``predicate`` (subscribes if needed); None: timeout.

        ``new_only``: ignore messages already collected before this call.
        """
        col = self.subscribe(topic, msg_type, qos)
        return col.wait_for(predicate, timeout, after_count=col.count if new_only else 0)

    # ---------------------------------------------------------------- publishers
    def publisher(self, topic: str, msg_type: type, qos: Any = None):
        """A cached publisher (RELIABLE keep-last(10) by default)."""
        with self._lock:
            if topic not in self._pubs:
                self._pubs[topic] = self.node.create_publisher(
                    msg_type, topic, qos if qos is not None else self._default_qos(10)
                )
            return self._pubs[topic]

    def publish(self, topic: str, msg: Any, qos: Any = None) -> None:
        """Publish ``msg`` on ``topic`` (creating the publisher on first use)."""
        self.publisher(topic, type(msg), qos).publish(msg)

    # ---------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Stop spinning and shut the context down (idempotent)."""
        if self._closed:
            return
        self._closed = True
        import rclpy

        self.executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)
        self._thread.join(5.0)

    def __enter__(self) -> TestClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class PoseStreamer:
    """Publishes a geometry_msgs/PoseStamped on ``topic`` at ``rate_hz`` (wall clock) from a thread.

    ``pose`` (7,) = (x, y, z, qx, qy, qz, qw) [m], base frame ``frame_id``, is sent as is
    unless ``motion`` is set: a callable monotonic time [s] -> pose (7,), sampled per message
    (then ``pose`` holds the last pose sent). ``sent`` counts the messages. Stop with
    :meth:`stop`.
    """

    def __init__(
        self,
        client: TestClient,
        topic: str,
        pose: Any,
        rate_hz: float = 30.0,
        frame_id: str = BASE_FRAME,
    ) -> None:
        import numpy as np

        self.client, self.topic, self.frame_id = client, topic, frame_id
        self.pose, self.period = np.array(pose, dtype=float), 1.0 / rate_hz
        self.motion: Callable[[float], Any] | None = None
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pose-streamer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from geometry_msgs.msg import PoseStamped

        from .conversions import fill_pose_msg

        next_t = time.monotonic()
        while not self._stop.is_set():
            m = PoseStamped()
            m.header.frame_id = self.frame_id
            m.header.stamp = self.client.node.get_clock().now().to_msg()
            motion = self.motion
            if motion is not None:
                self.pose = motion(time.monotonic())
            fill_pose_msg(m.pose, self.pose)
            try:
                self.client.publish(self.topic, m)
            except Exception:  # noqa: BLE001
                if self.client._closed or not self.client.context.ok():
                    return  # the client closed under the stream (a test ending): done
                raise
            self.sent += 1
            next_t += self.period
            time.sleep(max(0.0, next_t - time.monotonic()))

    def stop(self) -> None:
        """Stop publishing (idempotent)."""
        self._stop.set()
        self._thread.join(2.0)

"""Run-time serving of an adaptive policy: adaptation beside the control path.

:class:`AdaptiveServer` owns the policy the control loop reads and a worker thread that
re-morphs it whenever new object poses arrive:

* :meth:`submit` stores the newest object poses and wakes the worker; bursts are
  coalesced (only the newest poses are adapted to, older ones are dropped and counted);
* the worker calls ``adapter.adapt(object_poses, robot_pose=...)`` off the control path;
* a certified result replaces the served policy atomically (one reference assignment);
  a failed one keeps the last valid policy and records why;
* :attr:`policy` is what the control loop evaluates, never ``None``, never uncertified.

``adapter`` is anything with ``adapt(object_poses, robot_pose=None)`` returning an
object with ``policy`` and ``report`` (``report.ok``, ``report.reason``) -- an
:class:`emp_core.adapt.elastic.ElasticMotionPolicy`, the rigid baseline, or a sequencer.
No ROS in here: the policy node wires it to topics.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["AdaptiveServer", "ServerStats", "ProcessAdapter"]


@dataclass(frozen=True)
class ServerStats:
    """Snapshot of an :class:`AdaptiveServer` (for status messages).

    version : number of successful adaptations (0 = nominal policy).
    adaptations, failures, coalesced : counters.
    rate_hz : successful adaptations per second over the last ``window_s``.
    last_latency_s, max_latency_s : adaptation latency (wall clock) [s].
    last_error : reason of the last failed adaptation ("" if none).
    busy : an adaptation is running.
    consecutive_failures : failures since the last successful adaptation (0 after one).
    """

    version: int
    adaptations: int
    failures: int
    coalesced: int
    rate_hz: float
    last_latency_s: float
    max_latency_s: float
    last_error: str
    busy: bool
    consecutive_failures: int = 0


class AdaptiveServer:
    """Serve ``initial_policy`` and re-morph it in a worker thread; see module docstring.

    Parameters
    ----------
    adapter : object with ``adapt(object_poses, robot_pose=None)``
    initial_policy : the policy served until the first successful adaptation
    on_swap : optional callback ``(policy, result)`` run in the worker after a swap
    window_s : averaging window [s] of the adaptation rate
    """

    def __init__(
        self,
        adapter: Any,
        initial_policy: Any,
        *,
        on_swap: Callable[[Any, Any], None] | None = None,
        window_s: float = 2.0,
    ) -> None:
        self._adapter = adapter
        self._policy = initial_policy
        self._on_swap = on_swap
        self._window_s = float(window_s)
        self._cv = threading.Condition()
        self._pending: tuple[dict, Any] | None = None
        self._stop = False
        self._busy = False
        self._version = 0
        self._adaptations = 0
        self._failures = 0
        self._consecutive_failures = 0
        self._coalesced = 0
        self._last_latency = 0.0
        self._max_latency = 0.0
        self._last_error = ""
        self._last_result: Any = None
        self._times: deque[float] = deque(maxlen=2000)
        self._thread = threading.Thread(target=self._run, name="emp-adapt", daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------- control side
    @property
    def policy(self) -> Any:
        """The certified policy to evaluate now (atomic read)."""
        return self._policy

    @property
    def last_result(self) -> Any:
        return self._last_result

    def submit(
        self, object_poses: dict[str, np.ndarray], robot_pose: np.ndarray | None = None
    ) -> None:
        """Queue an adaptation to ``object_poses`` (name -> pose (7,)); newest wins."""
        with self._cv:
            if self._pending is not None:
                self._coalesced += 1
            self._pending = (
                {k: np.array(v, dtype=float) for k, v in object_poses.items()},
                None if robot_pose is None else np.array(robot_pose, dtype=float),
            )
            self._cv.notify()

    def stats(self) -> ServerStats:
        now = time.monotonic()
        with self._cv:
            recent = [t for t in self._times if now - t <= self._window_s]
            span = self._window_s if len(recent) < 2 else max(now - recent[0], 1e-6)
            rate = len(recent) / span if recent else 0.0
            return ServerStats(
                self._version,
                self._adaptations,
                self._failures,
                self._coalesced,
                rate,
                self._last_latency,
                self._max_latency,
                self._last_error,
                self._busy,
                self._consecutive_failures,
            )

    def wait_idle(self, timeout: float = 5.0) -> bool:
        """Block until no adaptation is pending or running (tests, scripts)."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while self._pending is not None or self._busy:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(left)
        return True

    def close(self, timeout: float = 2.0) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        self._thread.join(timeout)

    # ---------------------------------------------------------------- worker side
    def _run(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._stop:
                    self._cv.wait()
                pending = self._pending
                if self._stop or pending is None:
                    return
                poses, robot_pose = pending
                self._pending = None
                self._busy = True
            t0 = time.perf_counter()
            result = None
            error = ""
            try:
                result = self._adapter.adapt(poses, robot_pose=robot_pose)
                report = getattr(result, "report", None)
                if result is None or getattr(result, "policy", None) is None:
                    error = "adaptation returned no policy"
                elif report is not None and not getattr(report, "ok", True):
                    error = getattr(report, "reason", "") or "adaptation not certified"
            except Exception as exc:  # noqa: BLE001 - any failure keeps the last valid policy
                error = f"{type(exc).__name__}: {exc}"
            latency = time.perf_counter() - t0
            with self._cv:
                self._busy = False
                self._last_latency = latency
                self._max_latency = max(self._max_latency, latency)
                self._last_result = result
                if error or result is None:
                    self._failures += 1
                    self._consecutive_failures += 1
                    self._last_error = error
                else:
                    self._consecutive_failures = 0
                    self._policy = result.policy  # the atomic swap
                    self._version += 1
                    self._adaptations += 1
                    self._times.append(time.monotonic())
                self._cv.notify_all()
            if not error and result is not None and self._on_swap is not None:
                self._on_swap(result.policy, result)


# ----------------------------------------------------------------------------- process worker


def _adapter_process_main(conn, factory, niceness: int) -> None:
    """Child process: build the adapter once, then answer adapt requests until told to stop."""
    import os
    import signal

    # the parent owns our lifetime (a None request or a closed pipe ends us): a Ctrl-C sent
    # to the whole process group must not kill us mid-answer with a KeyboardInterrupt
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    if niceness:
        try:
            os.nice(niceness)
        except OSError:
            pass
    try:
        adapter = factory()
    except Exception as exc:  # noqa: BLE001 - reported to the parent
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", None))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        poses, robot_pose, kwargs = msg
        try:
            conn.send(("ok", adapter.adapt(poses, robot_pose=robot_pose, **kwargs)))
        except Exception as exc:  # noqa: BLE001
            conn.send(("error", f"{type(exc).__name__}: {exc}"))


class ProcessAdapter:
    """Run an adapter in a child process (no GIL shared with the control loop).

    ``factory`` is a picklable zero-argument callable (e.g. a ``functools.partial`` of a
    module-level function) that builds the adapter in the child; ``adapt`` forwards the
    call and returns the child's result (policy and report are sent back through a pipe).
    ``niceness`` lowers the child's scheduling priority so that on a loaded machine the
    control path wins the CPU. The child is started with the ``spawn`` method (the parent
    may hold DDS threads, which ``fork`` would copy in an undefined state).

    Raises
    ------
    RuntimeError
        The child failed to build the adapter, or died.
    """

    def __init__(
        self, factory: Callable[[], Any], *, niceness: int = 5, start_timeout: float = 60.0
    ) -> None:
        import multiprocessing as mp
        import os

        # the child is a fresh interpreter: one BLAS thread (tiny problems; see the Makefile)
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_adapter_process_main,
            args=(child, factory, niceness),
            name="emp-adapt-worker",
            daemon=True,
        )
        self._proc.start()
        child.close()
        self._lock = threading.Lock()
        if not self._conn.poll(start_timeout):
            self.close()
            raise RuntimeError("adaptation worker did not start in time")
        kind, info = self._conn.recv()
        if kind != "ready":
            self.close()
            raise RuntimeError(f"adaptation worker failed to start: {info}")

    def adapt(
        self,
        object_poses: dict[str, np.ndarray],
        robot_pose: np.ndarray | None = None,
        **kwargs: Any,
    ) -> Any:
        """Forward ``adapter.adapt(object_poses, robot_pose=robot_pose, **kwargs)`` to the child."""
        with self._lock:
            try:
                self._conn.send((object_poses, robot_pose, kwargs))
                kind, payload = self._conn.recv()
            except (EOFError, OSError, BrokenPipeError) as exc:
                raise RuntimeError(f"adaptation worker died: {exc}") from exc
        if kind != "ok":
            raise RuntimeError(payload)
        return payload

    def close(self) -> None:
        try:
            self._conn.send(None)
        except (OSError, BrokenPipeError, EOFError):
            pass
        self._proc.join(2.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(2.0)
        self._conn.close()

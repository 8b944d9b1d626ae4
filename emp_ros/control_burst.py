"""A node's control ticks served without the executor for a while: the policy node's burst.

rclpy's executor costs ~0.5-1 ms of Python per wake-up on a 2-core machine (its generic wait
over every timer, service, subscription and event handler of the node), and with
``use_sim_time`` every ``/clock`` message would be one. :class:`ControlBurst` takes over
after a control tick: for up to ``burst_s`` [s] of wall time it waits for ``/clock`` on a
private wait set (:class:`~emp_ros.common.SubscriptionWaitSet`; the messages read as CDR
bytes and set on the node clock by :class:`~emp_ros.common.RawClockReader`) and hands each
new time to ``step``, which runs the ticks and input polls that fall due; without
``use_sim_time`` it sleeps until the next tick is due. The node's status report is made here
when it falls due (:meth:`~emp_ros.common.StatusReporter.publish_if_due`, its timer
restarted), so it stays on its wall-clock period however long the burst; everything else the
executor runs (parameter services, other timers, QoS events) waits until the burst ends, at
most ``burst_s``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.node import Node

from .common import RawClockReader, StatusReporter, SubscriptionWaitSet

__all__ = ["ControlBurst"]


class ControlBurst:
    """Serve a node's control ticks for up to ``burst_s`` [s] of wall time (module docstring).

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its context, and with ``use_sim_time`` its ``/clock`` reader).
    status : StatusReporter
        The node's report, made during the burst when it falls due.
    burst_s : float
        [s] of wall time per burst (> 0).
    step : callable
        ``step(now_ns)``: what falls due at ``now_ns`` [ns] on the node clock (None: the
        clock's now); called at every ``/clock`` message, or when the next tick is due.
    next_tick_ns : callable
        ``next_tick_ns() -> int``: the node-clock time [ns] the next tick is due at.
    now_ns : callable
        ``now_ns() -> int``: the node clock's now [ns].
    """

    def __init__(
        self,
        node: Node,
        status: StatusReporter,
        burst_s: float,
        step: Callable[[int | None], None],
        next_tick_ns: Callable[[], int],
        now_ns: Callable[[], int],
    ) -> None:
        if not burst_s > 0.0:
            raise ValueError(f"burst_s must be > 0 [s], got {burst_s!r}")
        self.burst_s = float(burst_s)
        self._ok = node.context.ok
        self._status = status
        self._step, self._next_tick_ns, self._now_ns = step, next_tick_ns, now_ns
        self._reader = RawClockReader(node)
        self._clock = self._reader.view()  # None without use_sim_time
        self._fast = SubscriptionWaitSet(node.context, 1)

    def serve(self) -> None:
        """One burst: returns after ``burst_s``, when the context shuts down (seen at most 16
        ``/clock`` messages later, or at the wait's timeout when they stop), or (with
        ``use_sim_time``) when no ``/clock`` came until the end of the burst."""
        if self._clock is None:
            self._serve_wall()
            return
        perf_counter, ok, status = time.perf_counter, self._ok, self._status
        take, clock, on_raw, step = self._fast.wait_and_take, self._clock, self._reader.on_raw, self._step
        deadline = perf_counter() + self.burst_s
        served = 0
        while ok():
            while True:  # the context is checked every 16 messages (~2 us of Python a check)
                now = perf_counter()
                if now >= deadline:
                    return
                due = status.next_due
                if now >= due:
                    status.publish_if_due(now)  # on its wall-clock period, timer restarted
                    break
                raw = take(clock, (deadline if deadline < due else due) - now)
                if raw is None:
                    if due >= deadline:
                        return  # /clock stopped: the executor (parameters, markers) takes over
                    break
                # the time /clock set is the node clock's now (None: not a Clock, read it)
                step(on_raw(raw))
                served += 1
                if not served & 15:
                    break

    def _serve_wall(self) -> None:
        """Without ``use_sim_time``: sleep until each tick (or the report) is due."""
        perf_counter, ok, status = time.perf_counter, self._ok, self._status
        deadline = perf_counter() + self.burst_s
        while ok():
            now = perf_counter()
            if now >= deadline:
                return
            due = status.next_due
            if now >= due:
                status.publish_if_due(now)
                continue
            wait = (self._next_tick_ns() - self._now_ns()) * 1e-9
            until = (deadline if deadline < due else due) - now
            if wait > until:
                if due >= deadline:
                    return  # the next tick falls after this burst
                time.sleep(until)  # the report falls due first
                continue
            if wait > 0.0:
                time.sleep(wait)
            self._step(None)

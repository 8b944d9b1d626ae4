"""Real-time scheduling of a control process's threads and of its worker process (Linux).

The policy node runs its threads -- the one that spins it (control timer, input callbacks),
the DDS threads that deliver ``/clock`` and the poses, the adaptation result thread, the
marker thread -- under ``SCHED_FIFO`` at a control priority, and its adaptation worker process
below it: the worker never delays a twist, and both run ahead of a simulator, a controller and
other jobs on the same cores. A normal-priority thread that holds the GIL while preempted
would stall the control timer, hence every thread of the process, not only the spinning one.

Needs ``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO`` at least the priority; without it everything
keeps normal scheduling and the functions say so (the node reports it in its status).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TypeVar

__all__ = [
    "check_priorities",
    "set_control_priority",
    "build_adapter_at_priority",
    "scheduling_of",
]

T = TypeVar("T")


def check_priorities(control_priority: int, adaptation_priority: int) -> None:
    """Raise ValueError unless ``control_priority`` is 0 (normal scheduling) or a SCHED_FIFO
    priority, and ``adaptation_priority`` is 0 or below it (the worker never preempts the
    control thread)."""
    max_priority = os.sched_get_priority_max(os.SCHED_FIFO) if hasattr(os, "SCHED_FIFO") else 99
    if not 0 <= control_priority <= max_priority:
        raise ValueError(
            f"parameter control_priority must be in [0, {max_priority}], got {control_priority}"
        )
    if not (adaptation_priority == 0 or 0 < adaptation_priority < control_priority):
        raise ValueError(
            "parameter adaptation_priority must be 0 or below control_priority "
            f"({control_priority}), got {adaptation_priority}"
        )


def set_control_priority(priority: int) -> str:
    """Run the threads this process has now under ``SCHED_FIFO`` at ``priority`` (1..99).

    The calling thread first, then every thread of ``/proc/self/task``. With
    ``SCHED_RESET_ON_FORK``: threads and processes started later get normal scheduling (a
    worker process started before keeps its own). ``0`` leaves everything alone. Returns what
    was applied, for a status: ``"SCHED_FIFO 10"``, ``"normal"``,
    ``"normal (SCHED_FIFO not permitted: ...)"``.
    """
    if priority <= 0:
        return "normal"
    if not hasattr(os, "sched_setscheduler"):
        return "normal (no SCHED_FIFO on this platform)"
    try:
        tids = sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:
        tids = [0]  # no /proc: the calling thread only
    policy, param = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority)
    try:
        os.sched_setscheduler(0, policy, param)  # the calling (spinning) thread first
    except OSError as exc:
        return f"normal (SCHED_FIFO not permitted: {exc.strerror})"
    for tid in tids:
        try:
            os.sched_setscheduler(tid, policy, param)
        except ProcessLookupError:
            pass  # the thread ended meanwhile
    return f"SCHED_FIFO {priority}"


def build_adapter_at_priority(priority: int, factory: Callable[[], T]) -> T:
    """In the adaptation worker process: ``SCHED_FIFO`` at ``priority`` (if permitted), then
    ``factory()``.

    Below the control thread's priority, the worker never delays a twist, and it runs ahead
    of the simulator, the controller and other jobs -- its latency (and so the adaptation
    rate, and where a bag replay's swaps land) does not depend on the machine's load.
    ``0`` (or no permission) leaves the worker at normal scheduling.
    """
    if priority > 0 and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(
                0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority)
            )
        except OSError:
            pass  # reported by the node (adaptation_scheduling)
    return factory()


def scheduling_of(pid: int) -> str:
    """``"SCHED_FIFO <priority>"`` or ``"normal"`` for a process (``"?"`` if unknown)."""
    try:
        if os.sched_getscheduler(pid) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO:
            return f"SCHED_FIFO {os.sched_getparam(pid).sched_priority}"
        return "normal"
    except (OSError, AttributeError):
        return "?"

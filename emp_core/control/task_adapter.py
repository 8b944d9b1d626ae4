"""What a policy node serves from a task file: the adapter, the multi-step sequencer, the
initial policy (pure logic, used by ``emp_ros.policy_node``).

The adapter re-morphs the policy on new object poses. With ``in_process=False`` it runs in a
child process (:class:`~emp_core.adapt.runtime.ProcessAdapter`): it shares no GIL with the
control path, and the child runs at ``priority`` (:mod:`emp_core.control.scheduling`). A task
file with several segments is served by a :class:`~emp_core.tasks.sequencer.TaskSequencer`
over one adapter per segment.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from emp_core.adapt.runtime import ProcessAdapter
from emp_core.control.scheduling import build_adapter_at_priority
from emp_core.tasks.remorph import DEFAULT_MIN_CHANGE
from emp_core.tasks.sequencer import CachedSegmentResults, SegmentAdapters, TaskSequencer
from emp_core.tasks.taskfile import (
    TaskBundle,
    adapter_from_task_file,
    segment_adapters_from_task_file,
)

__all__ = ["TaskAdapter", "make_task_adapter"]


@dataclass(frozen=True)
class TaskAdapter:
    """``adapter``: what adapts (the sequencer of a multi-step task); ``sequencer``: the
    :class:`TaskSequencer`, or None for a single segment; ``initial``: the policy served until
    the first adaptation."""

    adapter: Any
    sequencer: TaskSequencer | None
    initial: Any


def make_task_adapter(
    task_file: str | Path,
    bundle: TaskBundle,
    method: str,
    *,
    in_process: bool,
    priority: int = 0,
    niceness: int = 0,
    position_tol: float,
    orientation_tol: float,
    dwell_s: float,
    min_change: tuple[float, float] | None = DEFAULT_MIN_CHANGE,
) -> TaskAdapter:
    """The adapter of ``bundle`` (loaded from ``task_file``) for ``method`` (emp | baseline |
    nominal).

    ``in_process``: adapt in this process, else in a child process at SCHED_FIFO ``priority``
    (0: normal) and ``niceness``. ``position_tol`` [m], ``orientation_tol`` [rad], ``dwell_s``
    [s]: a multi-step task's activation tolerances and gripper dwell
    (:class:`~emp_core.tasks.sequencer.TaskSequencer`); ``min_change`` ([m], [rad] or None):
    its segments are re-morphed only when their inputs moved this much
    (:mod:`emp_core.tasks.remorph`; None: every remaining segment at every update).
    """
    task_file = str(task_file)
    if bundle.n_segments > 1:
        segs = bundle.segments
        inner: CachedSegmentResults | SegmentAdapters
        if not in_process:
            remote = ProcessAdapter(
                functools.partial(
                    build_adapter_at_priority,
                    priority,
                    functools.partial(
                        segment_adapters_from_task_file, task_file, method, min_change=min_change
                    ),
                ),
                niceness=niceness,
            )
            # the reused segments' policies stay on this side (only what changed is pickled)
            inner = CachedSegmentResults(remote, len(segs))
        else:
            inner = SegmentAdapters(
                [s.make_adapter(method) for s in segs], segs, min_change=min_change
            )
        sequencer = TaskSequencer(
            inner,
            segs,
            position_tol=position_tol,
            orientation_tol=orientation_tol,
            dwell_s=dwell_s,
        )
        return TaskAdapter(sequencer, sequencer, sequencer.current_policy)
    if not in_process:
        adapter = ProcessAdapter(
            functools.partial(
                build_adapter_at_priority,
                priority,
                functools.partial(adapter_from_task_file, task_file, method),
            ),
            niceness=niceness,
        )
        return TaskAdapter(adapter, None, bundle.segments[0].policy)
    adapter = bundle.make_adapter(method)
    return TaskAdapter(adapter, None, adapter.current_policy)

"""What an extraction writes: the task file, the extraction report and the PNG summary.

:func:`write_outputs` writes the task file (:func:`emp_core.tasks.taskfile.save_task_file`,
format ``emp-task-file`` version 1), an extraction report (YAML, format ``emp-extraction``
version :data:`EXTRACTION_FORMAT_VERSION`, documented in :func:`write_outputs`) and a PNG
summary (:func:`~emp_perception.extract.plot.plot_extraction`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from .fitting import policy_check
from .pipeline import Extraction
from .plot import plot_extraction
from .settings import ROBOT_START

__all__ = ["EXTRACTION_FORMAT_VERSION", "extraction_report", "write_outputs"]

EXTRACTION_FORMAT_VERSION = 1


def extraction_report(extraction: Extraction, segment=None) -> dict[str, Any]:
    """The extraction report (see :func:`write_outputs`) as a plain mapping."""
    ex = extraction
    rep: dict[str, Any] = {
        "format": "emp-extraction",
        "version": EXTRACTION_FORMAT_VERSION,
        "source": ex.recording.source,
        "base_frame": ex.recording.base_frame,
        "settings": ex.settings.to_dict(),
        "samples": {
            "gripper_poses": ex.recording.gripper.n,
            "used": int(ex.tcp_t.size),
            "outliers": ex.outliers,
            "max_gap_s": ex.max_gap_s,
            "window_start": ex.n_window_start,
            "window_end": ex.n_window_end,
            "demo_samples": ex.demo.n_samples,
            "demo_duration_s": ex.demo.duration,
            "end_pinned_m": float(ex.demo.meta.get("pinned_end_m", 0.0)),
            "end_pinned_rad": float(ex.demo.meta.get("pinned_end_rad", 0.0)),
        },
        "t_motion_s": list(ex.t_motion),
        "t_end_s": ex.t_end,
        "end_reason": ex.end_reason,
        "start_pose": ex.start_pose.tolist(),
        "end_pose": ex.end_pose.tolist(),
        "end": {
            "object": ex.end_object,
            "object_pose": ex.end_object_pose.tolist(),
            "keypose": ex.end_keypose.tolist(),
        },
        "start": (
            {"type": "robot"}
            if ex.start_object == ROBOT_START
            else {
                "type": "object",
                "object": ex.start_object,
                "object_pose": ex.start_object_pose.tolist(),
                "keypose": ex.start_keypose.tolist(),
            }
        ),
        "gripper_after": ex.gripper_after,
        "objects": {k: v.to_dict() for k, v in ex.objects.items()},
        "timings_s": dict(ex.timings_s),
        "warnings": list(ex.warnings),
    }
    if segment is not None:
        rep["policy"] = {"n_components": int(segment.policy.n_components)}
    return rep


def write_outputs(
    path: str | Path, extraction: Extraction, segment, *, plot: bool = True
) -> dict[str, Path]:
    """Write the task file, the extraction report and the PNG summary.

    Files (``<stem>`` = ``path`` without its suffix):

    * ``<stem>.npz`` -- the task file (:func:`emp_core.tasks.taskfile.save_task_file`, format
      ``emp-task-file`` version 1): policy, cleaned demonstration, labels, task (start/end
      constraints with keyposes, nominal object poses), ``gripper_after``;
    * ``<stem>_extraction.yaml`` -- the report, format ``emp-extraction`` version 1: source,
      settings, sample counts, motion times, start/end poses, end object + keypose, start
      constraint, every object's summary (moved?, poses, distances), timings, warnings;
    * ``<stem>_summary.png`` -- :func:`plot_extraction` (unless ``plot=False``).

    Returns
    -------
    dict with keys ``"task"``, ``"report"`` (and ``"summary"``) -> paths written.
    """
    import yaml

    from emp_core.tasks.taskfile import save_task_file

    p = Path(path)
    stem = p.with_suffix("") if p.suffix == ".npz" else p
    t0 = time.perf_counter()
    out = {"task": save_task_file(stem.with_suffix(".npz"), segment, name=segment.name)}
    t_check = time.perf_counter()
    check = policy_check(extraction, segment)
    extraction.timings_s["policy_check"] = time.perf_counter() - t_check
    if plot:
        t1 = time.perf_counter()
        fig = plot_extraction(extraction, segment, rollout=check["rollout"])
        png = stem.parent / f"{stem.name}_summary.png"
        fig.savefig(png, dpi=100, bbox_inches="tight")
        import matplotlib.pyplot as plt

        plt.close(fig)
        out["summary"] = png
        extraction.timings_s["plot"] = time.perf_counter() - t1
    spent = extraction.timings_s.get("plot", 0.0) + extraction.timings_s["policy_check"]
    extraction.timings_s["write"] = time.perf_counter() - t0 - spent
    report = stem.parent / f"{stem.name}_extraction.yaml"
    content = extraction_report(extraction, segment)
    content["policy"]["rollout_from_demo_start"] = {
        k: v for k, v in check.items() if k != "rollout"
    }
    report.write_text(yaml.safe_dump(content, sort_keys=False))
    out["report"] = report
    return out

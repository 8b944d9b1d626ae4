"""PNG summary of an extraction: 3D and top views, TCP position and speed over time.

matplotlib is imported when a figure is drawn (the Agg backend: files, no display).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.geometry.rotations import matrix_from_quaternion
from emp_core.robot.fr3 import BASE_FRAME

from .pipeline import Extraction
from .robust import secant_speeds
from .settings import ROBOT_START

__all__ = ["plot_extraction"]


def _triad(
    ax, pose: NDArray[np.float64], length: float, *, dims=(0, 1, 2), lw: float = 1.5, label=None
) -> None:
    R = matrix_from_quaternion(pose[3:])
    o = pose[:3]
    for k, c in enumerate("rgb"):
        e = o + length * R[:, k]
        pts = [[o[d], e[d]] for d in dims]
        ax.plot(*pts, color=c, lw=lw)
    if label:
        ax.text(*[o[d] for d in dims], f" {label}", fontsize=8)


def plot_extraction(extraction: Extraction, segment=None, *, rollout: npt.ArrayLike | None = None):
    """PNG summary figure: 3D view, top view, TCP position vs time, speed vs time.

    Shows the raw tracked TCP samples, the cleaned demonstration, the still windows, the
    gripper state, every tracked object (frame triads; moved ones dashed) and the start / end
    keyposes; with a ``segment``, a rollout (n, 7) of its policy from the demonstration's start
    (``rollout``, or computed here).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ex = extraction
    fig = plt.figure(figsize=(13, 9))
    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    axt = fig.add_subplot(2, 2, 2)
    axp = fig.add_subplot(2, 2, 3)
    axv = fig.add_subplot(2, 2, 4)
    raw = ex.tcp_poses
    X = np.asarray(ex.demo.positions)
    if rollout is not None:
        rollout = np.asarray(rollout, dtype=float)
    elif segment is not None:
        try:
            rollout = segment.policy.rollout(
                np.asarray(ex.demo.poses[0]), dt=0.01, max_steps=3000
            ).poses
        except Exception:  # noqa: BLE001 - the figure must not fail on a rollout problem
            rollout = None
    for ax, dims in ((ax3, (0, 1, 2)), (axt, (0, 1))):
        ax.plot(*[raw[:, d] for d in dims], ".", color="0.6", ms=4, label="tracked TCP")
        ax.plot(*[X[:, d] for d in dims], "-", color="k", lw=1.5, label="cleaned demonstration")
        if rollout is not None:
            ax.plot(
                *[rollout[:, d] for d in dims],
                "--",
                color="tab:purple",
                lw=1.2,
                label="policy rollout",
            )
        for name, o in ex.objects.items():
            pose = o.pose_end if o.pose_end is not None else o.pose_start
            if pose is None:
                continue
            tag = f"{name}{' (moved)' if o.moved else ''}"
            if name == ex.end_object:
                tag += " [end]"
            if name == ex.start_object:
                tag += " [start]"
            _triad(ax, pose, 0.05, dims=dims, lw=1.0 if o.moved else 2.0, label=tag)
            if o.moved and o.pose_start is not None:
                _triad(ax, o.pose_start, 0.04, dims=dims, lw=0.8)
        _triad(ax, np.asarray(ex.demo.poses[-1]), 0.04, dims=dims, lw=2.5, label="end keypose")
        _triad(ax, np.asarray(ex.demo.poses[0]), 0.04, dims=dims, lw=2.5, label="start")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title(f"{ex.recording.source or 'demonstration'}", fontsize=9)
    axt.set_aspect("equal", adjustable="datalim")
    axt.set_xlabel("x [m]")
    axt.set_ylabel("y [m]")
    axt.set_title(f"top view ({BASE_FRAME})")
    axt.legend(fontsize=7, loc="best")
    t = ex.tcp_t
    t_demo = np.asarray(ex.demo.t) + float(ex.demo.meta.get("t0", t[0]))
    for k, c in enumerate("rgb"):
        axp.plot(t, raw[:, k], ".", color=c, ms=3)
        axp.plot(t_demo, X[:, k], "-", color=c, lw=1.2, label="xyz"[k])
    v, w = secant_speeds(t, raw, ex.settings.speed_window_s)
    axv.plot(t, v, "-", color="k", label="speed [m/s]")
    axv.plot(t, w, "-", color="tab:orange", label="angular speed [rad/s]")
    axv.axhline(ex.settings.still_speed, color="k", ls=":", lw=0.8)
    axv.axhline(ex.settings.still_angular_speed, color="tab:orange", ls=":", lw=0.8)
    gs = ex.recording.gripper_state
    for ax in (axp, axv):
        ax.axvspan(ex.t_motion[0], ex.t_motion[1], color="tab:green", alpha=0.08, label="motion")
        ax.axvline(ex.t_end, color="tab:red", ls="--", lw=1.0, label=f"end ({ex.end_reason})")
        if gs is not None and gs.t.size:
            closed = gs.closed.astype(float)
            ymax = ax.get_ylim()[1]
            ax.fill_between(
                gs.t, 0, closed * ymax, step="post", color="tab:blue", alpha=0.07, label="closed"
            )
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7, loc="best")
    axp.set_ylabel("TCP position [m]")
    ek = ex.end_keypose
    start = "robot" if ex.start_object == ROBOT_START else ex.start_object
    fig.suptitle(
        f"end object {ex.end_object}: keypose ({ek[0]:.3f}, {ek[1]:.3f}, {ek[2]:.3f}) m; "
        f"start: {start}; "
        f"demo {ex.demo.duration:.2f} s, {ex.recording.gripper.n} gripper poses"
        + (f"; K = {segment.policy.n_components}" if segment is not None else ""),
        fontsize=10,
    )
    fig.tight_layout()
    return fig

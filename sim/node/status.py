"""The simulator node's status (ROS-free): the values of a report and its level.

A report (``sim/status``, every ``status_period_s`` of wall time) carries the key/values of
:func:`status_values` -- rates over the window since the previous report, and counters since
start -- and a level from :class:`ProblemTracker`:

* ERROR in realtime mode when no valid torque command came for more than
  :data:`~sim.node.config.REALTIME_NO_COMMAND_ERROR_S` of wall time (the arm is left to the
  brake);
* otherwise WARN while braking, or when commands were rejected or dropped as stale, or
  lockstep / command timeouts happened, since the previous report;
* else OK.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .commands import CommandGate
from .config import REALTIME_NO_COMMAND_ERROR_S

__all__ = [
    "NodeCounters",
    "StatusWindow",
    "ProblemTracker",
    "status_values",
    "report_message",
    "LEVELS",
]

#: Report levels, most severe last.
LEVELS = ("OK", "WARN", "ERROR")


@dataclass
class NodeCounters:
    """What the node counts for its status, since start (mutable; the node increments it)."""

    lockstep_answers: int = 0
    lockstep_timeouts: int = 0
    lockstep_republishes: int = 0
    ee_wrench_messages: int = 0
    ee_wrench_rejected: int = 0
    gripper_rejected: int = 0
    set_pose_rejected: int = 0
    camera_frames: int = 0
    camera_frames_skipped: int = 0
    render_time_s: float = 0.0


class StatusWindow:
    """Rates over the wall time since the window started: steps per second, real-time factor,
    mean physics step time."""

    def __init__(self, now: float, sim_ns: int = 0, steps: int = 0) -> None:
        self.restart(now, sim_ns, steps)

    def restart(self, now: float, sim_ns: int, steps: int) -> None:
        """Start a new window at wall time ``now`` [s], simulated time ``sim_ns``, ``steps``."""
        self.wall = now
        self.sim_ns = sim_ns
        self.steps = steps
        self.step_time_s = 0.0
        self.step_count = 0

    def add_steps(self, n: int, seconds: float) -> None:
        """``n`` physics steps took ``seconds`` [s] of wall time."""
        self.step_time_s += seconds
        self.step_count += n

    def rates(self, now: float, sim_ns: int, steps: int) -> tuple[float, float, float]:
        """(steps per wall second, real-time factor, mean physics step [us] or NaN)."""
        wall = max(now - self.wall, 1e-9)
        rate = (steps - self.steps) / wall
        rtf = (sim_ns - self.sim_ns) * 1e-9 / wall
        n = self.step_count
        step_us = 1e6 * self.step_time_s / n if n else float("nan")
        return rate, rtf, step_us


class ProblemTracker:
    """The level and problems of a report: what went wrong since the previous report."""

    _WHAT = ("rejected commands", "stale commands", "lockstep timeouts", "command timeouts")

    def __init__(self) -> None:
        self._reported = (0, 0, 0, 0, 0)  # problem counters at the last report

    def assess(
        self,
        counts: tuple[int, int, int, int, int],
        *,
        braking: bool,
        brake_reason: str,
        realtime: bool,
        no_command_s: float,
    ) -> tuple[str, list[str]]:
        """(level in :data:`LEVELS`, problems) of a report; remembers ``counts`` for the next.

        ``counts``: (rejected torque commands, stale commands, lockstep timeouts, command
        timeouts, commands from the future), all since start; ``no_command_s``: wall time [s]
        since the last valid torque command.
        """
        new = [a - b for a, b in zip(counts, self._reported, strict=True)]
        self._reported = tuple(counts)
        problems = [f"{n} {what}" for n, what in zip(new[:4], self._WHAT, strict=True) if n]
        if braking:
            problems.insert(0, f"braking ({brake_reason})")
        if realtime and no_command_s > REALTIME_NO_COMMAND_ERROR_S:
            problems.insert(0, f"no valid torque command for {no_command_s:.1f} s")
            return "ERROR", problems
        return ("WARN" if problems else "OK"), problems


def status_values(
    sim,
    *,
    mode: str,
    rates: tuple[float, float, float],
    gate: CommandGate,
    counters: NodeCounters,
    realtime_dropped: int,
    camera: str,
    demonstrator: str,
) -> dict[str, str]:
    """The key/values of a report (strings, in a fixed order).

    ``sim``: the :class:`~sim.robot.FrankaSim`; ``rates``: of :meth:`StatusWindow.rates`;
    ``camera``: how frames are made; ``demonstrator``: the scripted demonstration's state.
    """
    rate, rtf, step_us = rates
    c = sim.counters
    b = sim.brake_counters
    ages = gate.ages_ns()
    k = counters
    return {
        "mode": mode,
        "joint_armature": f"{float(sim.joint_armature[0]):g}",
        "sim_time_s": f"{sim.time_ns * 1e-9:.6f}",
        "steps": str(sim.steps),
        "steps_per_wall_s": f"{rate:.1f}",
        "real_time_factor": f"{rtf:.4f}",
        "physics_step_us": f"{step_us:.1f}",
        "torque_commands": str(c.commands),
        "torque_clamped": str(c.clamped),
        "torque_rejected_length": str(c.rejected_length),
        "torque_rejected_nonfinite": str(c.rejected_nonfinite),
        "stale_commands": str(gate.stale),
        "future_commands": str(gate.future),
        "command_timeouts": str(b.timeouts),
        "braking": str(sim.braking).lower(),
        "brake_reason": sim.brake_reason if sim.braking else "",
        "brakes": str(b.engaged),
        "brake_time_s": f"{b.steps * sim.dt:.3f}",
        "last_command_age_s": f"{sim.steps_since_command * sim.dt:.3f}",
        "command_age_ms_p50": f"{np.percentile(ages, 50) * 1e-6:.1f}" if ages.size else "nan",
        "command_age_ms_max": f"{ages.max() * 1e-6:.1f}" if ages.size else "nan",
        "lockstep_answers": str(k.lockstep_answers),
        "lockstep_stale_answers": str(gate.lockstep_stale),
        "lockstep_timeouts": str(k.lockstep_timeouts),
        "lockstep_republishes": str(k.lockstep_republishes),
        "realtime_dropped_steps": str(realtime_dropped),
        "gripper_width_m": f"{sim.gripper_width:.5f}",
        "gripper_command_m": f"{sim.gripper_command:.5f}",
        "gripper_rejected": str(k.gripper_rejected),
        "ee_wrench_active": str(sim.ee_wrench_active).lower(),
        "ee_wrench_messages": str(k.ee_wrench_messages),
        "ee_wrench_rejected": str(k.ee_wrench_rejected),
        "set_pose_rejected": str(k.set_pose_rejected),
        "camera": camera,
        "camera_frames": str(k.camera_frames),
        "camera_frames_skipped": str(k.camera_frames_skipped),
        "camera_render_ms": (
            f"{1e3 * k.render_time_s / k.camera_frames:.1f}" if k.camera_frames else "nan"
        ),
        "demonstrator": demonstrator,
        "held_object": sim.held_object or "",
    }


def report_message(values: dict[str, str], problems: list[str]) -> str:
    """The one-line message of a report: mode, rates, simulated time, then the problems."""
    msg = (
        f"{values['mode']}: {values['steps_per_wall_s']} steps/s, "
        f"RTF {values['real_time_factor']}, t = {float(values['sim_time_s']):.3f} s"
    )
    if problems:
        msg += "; " + ", ".join(problems)
    return msg

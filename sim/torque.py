"""The arm's torque interface: outcome codes of a command, command and brake counters.

Plain values, shared by :class:`sim.robot.FrankaSim` (which checks commands and brakes) and the
simulator node (which reports them). Torques [N m], damping [N m s/rad].
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TorqueCheck", "TorqueCounters", "BrakeCounters", "BRAKE_DAMPING"]

#: Default joint damping of the brake [N m s/rad] (stability: see :mod:`sim.robot`).
BRAKE_DAMPING = (10.0, 10.0, 10.0, 10.0, 3.0, 3.0, 1.0)


class TorqueCheck:
    """Outcome codes of :meth:`sim.robot.FrankaSim.command_torque` (plain ints, cheap to compare)."""

    OK = 0
    CLAMPED = 1
    REJECTED_LENGTH = 2
    REJECTED_NONFINITE = 3


@dataclass(frozen=True)
class TorqueCounters:
    """Torque commands received, clamped, rejected for length, rejected as non-finite."""

    commands: int
    clamped: int
    rejected_length: int
    rejected_nonfinite: int


@dataclass(frozen=True)
class BrakeCounters:
    """Brake engagements (all causes), of them by command timeout, and physics steps braked."""

    engaged: int
    timeouts: int
    steps: int

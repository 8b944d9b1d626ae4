"""Parameters of the demonstration-to-task extraction, with their documented defaults.

:class:`ExtractionSettings` holds every threshold of
:func:`~emp_perception.extract.pipeline.extract_demonstration`;
:data:`DEFAULT_TCP2GRIPPER` is the TCP of the bundled demonstration gripper in its tag-cube
frame; :data:`ROBOT_START` is the start "object" meaning "wherever the robot is".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import check_pose

__all__ = ["DEFAULT_TCP2GRIPPER", "ROBOT_START", "ExtractionSettings"]

#: TCP frame of the bundled demonstration gripper in its tag-cube (body) frame, (7,) =
#: (x, y, z, qx, qy, qz, qw): the TCP lies 0.11 m along the cube's -z, its approach axis z
#: pointing away from the cube's +z face; the cube is mounted turned by 45 deg about that axis
#: (so a camera facing the gripper's side sees two side tags and the top one).
DEFAULT_TCP2GRIPPER = (0.0, 0.0, -0.11, 0.9238795325112867, 0.3826834323650898, 0.0, 0.0)

#: Start object name of a motion that starts wherever the robot is (no start object).
ROBOT_START = "robot"


@dataclass(frozen=True)
class ExtractionSettings:
    """Parameters of :func:`extract_demonstration` (documented defaults).

    Attributes
    ----------
    tcp2gripper : (7,)
        TCP frame in the gripper's tag-body frame (default :data:`DEFAULT_TCP2GRIPPER`).
    dt : float
        Sample period of the cleaned demonstration [s] (0.01).
    smooth_window_s : float
        Savitzky-Golay window of the preprocessing [s] (0.2).
    speed_window_s : float
        Half-width of the secant speed estimate [s] (0.25: several samples at tracker rates of
        ~10 Hz, so that 1-2 mm / 0.5 deg of tracking noise stays well below the thresholds).
    still_speed, still_angular_speed : float
        Below both the hand is still [m/s] (0.03), [rad/s] (0.2); a human hand moves at
        0.2-1 m/s, a held one at < 0.01 m/s.
    window_s : float
        Longest still phase averaged into the start / end pose [s] (0.8).
    min_pause_s : float
        A still phase inside the motion (a pause: the hand held at a grasp, a release, a
        via-point) lasting at least this long is replaced by the robust mean of its samples
        [s] (0.3), as the start and end phases are: its tracking noise would otherwise be
        a jitter of a few mm/s around the sub-goal that UVD cuts at (spurious sub-goals)
        and the policy learns as its final approach.
    outlier_m, outlier_rad : float
        A sample this far from the median of its +-2 neighbours is dropped [m] (0.02),
        [rad] (0.2).
    max_gap_s : float
        Longest tolerated gap between gripper samples during the motion [s] (1.0).
    min_duration_s : float
        Shortest usable motion [s] (0.5).
    min_move_s : float
        Moving blips and pauses shorter than this are ignored when finding the motion [s]
        (0.25: tracker noise on a still hand, a slow-down at a via-point).
    min_path_m : float
        Shortest usable path of the TCP [m] (0.03).
    moved_m, moved_rad : float
        An object whose position / rotation spread exceeds these moved during the
        demonstration [m] (0.02), [rad] (0.1).
    start_radius : float
        The start object must lie within this of the start pose [m] (0.15), and nearer
        than the robot base, else the motion starts at the robot (``"robot"``).
    object_window_s : float
        An object's pose at an instant: robust mean of its samples within +- this [s] (0.5).
    end_object, start_object : str or None
        Override the automatic choice (``start_object="robot"``: robot start).
    closed_below : float
        Width below which a width signal counts as closed [m] (0.06; used by readers).
    end_at_release : bool
        True (default, single-step tasks): the demonstration ends when the gripper starts
        opening for the first time after the motion started. False (multi-step tasks, cut
        afterwards by :func:`emp_core.data.segmentation.segment_demonstration`): it runs to the
        end of the recording and keeps every gripper event; the end pose is the still phase
        at the end of the recording.
    """

    tcp2gripper: NDArray[np.float64] = field(default_factory=lambda: np.array(DEFAULT_TCP2GRIPPER))
    dt: float = 0.01
    smooth_window_s: float = 0.2
    speed_window_s: float = 0.25
    still_speed: float = 0.03
    still_angular_speed: float = 0.2
    window_s: float = 0.8
    min_pause_s: float = 0.3
    outlier_m: float = 0.02
    outlier_rad: float = 0.2
    max_gap_s: float = 1.0
    min_duration_s: float = 0.5
    min_move_s: float = 0.25
    min_path_m: float = 0.03
    moved_m: float = 0.02
    moved_rad: float = 0.1
    start_radius: float = 0.15
    object_window_s: float = 0.5
    end_object: str | None = None
    start_object: str | None = None
    closed_below: float = 0.06
    end_at_release: bool = True

    def __post_init__(self) -> None:
        p = check_pose(self.tcp2gripper, name="tcp2gripper")
        p.setflags(write=False)
        object.__setattr__(self, "tcp2gripper", p)
        for name in (
            "dt",
            "smooth_window_s",
            "speed_window_s",
            "still_speed",
            "still_angular_speed",
            "window_s",
            "min_pause_s",
            "outlier_m",
            "outlier_rad",
            "max_gap_s",
            "min_duration_s",
            "min_move_s",
            "min_path_m",
            "moved_m",
            "moved_rad",
            "start_radius",
            "object_window_s",
            "closed_below",
        ):
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not math.isfinite(v)
                or v <= 0
            ):
                raise InvalidInputError(
                    f"ExtractionSettings.{name}: expected a positive number, got {v!r}"
                )
            object.__setattr__(self, name, float(v))
        for name in ("end_object", "start_object"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, str) or not v):
                raise InvalidInputError(
                    f"ExtractionSettings.{name}: expected an object name or None, got {v!r}"
                )
        if not isinstance(self.end_at_release, bool | np.bool_):
            raise InvalidInputError(
                f"ExtractionSettings.end_at_release: expected a bool, got {self.end_at_release!r}"
            )
        object.__setattr__(self, "end_at_release", bool(self.end_at_release))
        if self.end_object == ROBOT_START:
            raise InvalidInputError(
                "ExtractionSettings.end_object: the end needs an object, not 'robot'"
            )

    def to_dict(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["tcp2gripper"] = self.tcp2gripper.tolist()
        return out

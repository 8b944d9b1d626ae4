"""The policy node's parameters (:mod:`emp_ros.policy_node`): defaults, units, ranges, and the
rules of a parameter set that a range cannot say.

``emp-policy --help`` and ``ros2 param describe`` show them; the module docstring of
:mod:`emp_ros.policy_node` says what each behaviour does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from emp_core.robot.fr3 import BASE_FRAME

from .common import ParamSpec

if TYPE_CHECKING:
    from rclpy.parameter import Parameter

__all__ = ["SPECS", "PARAMETERS", "LIVE_PARAMETERS", "GATE_PARAMETERS", "refusal"]

#: Every parameter: default, description (unit), range, runtime or read-only (``--help`` lists them).
SPECS: dict[str, ParamSpec] = {
    "task_file": ParamSpec("", "task file (.npz) written by emp-learn / emp-extract; required"),
    "method": ParamSpec(
        "emp", "adaptation method", choices=("emp", "baseline", "nominal")
    ),
    "control_rate_hz": ParamSpec(200.0, "desired-twist rate [Hz] (node clock)", 1.0, 2000.0),
    "status_rate_hz": ParamSpec(
        5.0, "status report rate [Hz] of wall time", 0.1, 100.0, read_only=False
    ),
    "marker_rate_hz": ParamSpec(1.0, "marker rate [Hz] (node clock)", 0.01, 30.0),
    "max_linear_speed": ParamSpec(
        0.25, "saturation of the linear twist [m/s]", 1e-3, 100.0, read_only=False
    ),
    "max_angular_speed": ParamSpec(
        1.0, "saturation of the angular twist [rad/s]", 1e-3, 100.0, read_only=False
    ),
    "ee_pose_timeout_s": ParamSpec(
        0.25,
        "/ee_pose older than this [s] (stamp, or arrival on the node clock) gives a zero twist",
        1e-3,
        10.0,
        read_only=False,
    ),
    "pose_max_age_s": ParamSpec(
        0.5,
        "object / obstacle pose stamps older than this [s] are refused; <= 0: no stamp-age "
        "check on any pose input (replaying a bag without its clock)",
        -1.0,
        3600.0,
        read_only=False,
    ),
    "pose_max_future_s": ParamSpec(
        0.05,
        "pose stamps more than this [s] ahead of the node clock are refused (< 0: off)",
        -1.0,
        10.0,
        read_only=False,
    ),
    "frame_transforms": ParamSpec(
        "",
        "YAML {frame: [x, y, z, qx, qy, qz, qw]}: poses in these frames (frame2base [m]) are "
        "transformed into base_frame; poses in other frames are refused",
    ),
    "accept_empty_frame_id": ParamSpec(
        False, "treat an empty header.frame_id as base_frame (default: refuse)"
    ),
    "input_rate_hz": ParamSpec(
        100.0, "object / obstacle pose topics are read at this rate [Hz], newest wins", 1.0, 1000.0
    ),
    "control_burst_s": ParamSpec(
        0.25,
        "after a control tick, serve /clock and the ticks that follow without the executor "
        "this long [s] of wall time, the status report included (parameter services and "
        "markers wait up to this long; 0: every tick from the executor's timer)",
        0.0,
        1.0,
    ),
    "max_consecutive_failures": ParamSpec(
        3, "failed adaptations in a row before the status says ERROR", 1, 1000
    ),
    "control_stall_s": ParamSpec(
        0.5, "wall time [s] without a control tick before the status says ERROR", 0.01, 60.0
    ),
    "stall_window_s": ParamSpec(
        5.0,
        "status WARN when the TCP got no closer to the served goal for this long [s] of the "
        "node clock (a goal out of reach, an arm blocked)",
        0.1,
        600.0,
    ),
    "stall_min_progress_m": ParamSpec(
        0.005, "progress = a new best distance to the goal, this much closer [m]", 1e-5, 1.0
    ),
    "stall_min_progress_rad": ParamSpec(
        0.0349066, "... or this much closer in angle [rad] (2 deg)", 1e-5, 3.14159
    ),
    "max_pose_jump_m": ParamSpec(
        0.15, "object pose jump [m] refused until confirmed", 1e-4, 100.0, read_only=False
    ),
    "max_pose_jump_rad": ParamSpec(
        0.8, "object pose jump [rad] refused until confirmed", 1e-4, 4.0, read_only=False
    ),
    "jump_confirm_count": ParamSpec(
        5, "consecutive consistent poses that confirm a jump", 1, 1000, read_only=False
    ),
    "min_pose_change_m": ParamSpec(
        2e-4, "object moves below this [m] (and min_pose_change_rad) do not re-morph",
        0.0, 1.0, read_only=False,
    ),
    "min_pose_change_rad": ParamSpec(
        1e-3, "object turns below this [rad] do not re-morph", 0.0, 1.0, read_only=False
    ),
    "object_topic_prefix": ParamSpec("objects", "object pose topics: <prefix>/<name>/pose"),
    "base_frame": ParamSpec(BASE_FRAME, "frame of every pose and twist the node uses"),
    "assume_nominal_objects": ParamSpec(
        True, "assume the demonstration's object poses until every object has been seen"
    ),
    "adaptation_process": ParamSpec(
        True, "adapt in a child process (no GIL shared with the control path)"
    ),
    "adaptation_niceness": ParamSpec(0, "nice increment of the adaptation process", 0, 19),
    "control_priority": ParamSpec(
        10, "SCHED_FIFO priority of the node's threads (0: normal scheduling)", 0, 99
    ),
    "adaptation_priority": ParamSpec(
        5, "SCHED_FIFO priority of the adaptation process (below control_priority; 0: normal)",
        0, 98,
    ),
    "activation_position_tol": ParamSpec(
        0.01, "multi-step: a segment completes within this distance [m] of its goal", 1e-4, 1.0
    ),
    "activation_orientation_tol": ParamSpec(
        0.0872664626, "multi-step: ... and within this angle [rad] (5 deg)", 1e-4, 3.14159
    ),
    "gripper_dwell_s": ParamSpec(
        0.5, "wait [s] after a gripper command before the next segment", 0.0, 60.0
    ),
    "segment_reuse": ParamSpec(
        True,
        "multi-step: re-morph only the segments whose inputs moved by segment_min_change_m / "
        "_rad since their last morph (false: every remaining segment at every update)",
    ),
    "segment_min_change_m": ParamSpec(
        1e-3, "multi-step: a segment input moved less than this [m] keeps its morph", 0.0, 1.0
    ),
    "segment_min_change_rad": ParamSpec(
        0.0087266463,
        "multi-step: ... and turned less than this [rad] (0.5 deg)",
        0.0,
        3.14159,
    ),
    "held_at_start": ParamSpec(
        "", "multi-step: object in the gripper at the start (its pose frozen until released)"
    ),
    "object_symmetries": ParamSpec(
        "",
        "override of the task file's object symmetry groups, e.g. 'cube_a:cube, cube_b:none' "
        "(groups of emp_core.geometry.symmetry; 'none' turns one off)"
    ),
    "symmetry_hysteresis": ParamSpec(
        0.1745329252, "keep the previous symmetric equivalent within this angle [rad]", 0.0, 3.14159
    ),
    "obstacles": ParamSpec(
        "", "YAML/JSON list of spheres / ellipsoids (module docstring, 'Obstacles')"
    ),
    "obstacle_margin": ParamSpec(0.02, "default obstacle safety margin [m]", 0.0, 1.0),
    "obstacle_rho": ParamSpec(1.0, "reactivity of the obstacle modulation (> 0)", 1e-3, 100.0),
    "obstacle_topic_prefix": ParamSpec(
        "obstacles", "tracked obstacle topics: <prefix>/<name>/pose"
    ),
}
#: Parameter defaults (``SPECS`` holds their descriptions and ranges).
PARAMETERS = {name: spec.default for name, spec in SPECS.items()}


#: Runtime parameters read on the hot paths (every tick, object pose, report): cached by the node.
LIVE_PARAMETERS = (
    "ee_pose_timeout_s",
    "max_linear_speed",
    "max_angular_speed",
    "min_pose_change_m",
    "min_pose_change_rad",
    "pose_max_age_s",
)
#: Runtime parameters of the pose gates -> ``PoseInputGates.configure`` keyword.
GATE_PARAMETERS = {
    "pose_max_age_s": "max_age",
    "pose_max_future_s": "max_future",
    "max_pose_jump_m": "max_jump_m",
    "max_pose_jump_rad": "max_jump_rad",
    "jump_confirm_count": "confirm_after",
    "ee_pose_timeout_s": "ee_timeout",
}


def refusal(params: Sequence[Parameter]):
    """The ``rcl_interfaces/SetParametersResult`` refusing ``params`` (rclpy Parameters), or None.

    rclpy enforces the descriptors (read-only after start, ranges); this says the rest:
    ``method`` is one of ``emp``, ``baseline``, ``nominal``.
    """
    from rcl_interfaces.msg import SetParametersResult

    for p in params:
        if p.name == "method" and p.value not in SPECS["method"].choices:
            return SetParametersResult(successful=False, reason="method: emp | baseline | nominal")
    return None

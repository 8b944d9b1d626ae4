"""The controller node's parameters (:mod:`emp_ros.controller_node`): defaults, units, ranges,
read-only flags, and the rules of a parameter set that a range cannot say.

``emp-controller --help`` and ``ros2 param describe`` show them; ``config/controller.yaml``
mirrors the defaults; the module docstring of :mod:`emp_ros.controller_node` says what each
behaviour does.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

from emp_core.control.impedance import ImpedanceGains
from emp_core.control.torque_loop import gains_from_values, validate_values
from emp_core.exceptions import InvalidInputError
from emp_core.robot.fr3 import BASE_FRAME, DQ_MAX, JOINT_NAMES, Q_HOME, TAU_MAX, URDF_TCP_FRAME

from .common import ParamSpec

__all__ = [
    "PARAMETERS",
    "SPECS",
    "READ_ONLY_PARAMETERS",
    "gains_from_parameters",
    "validate_parameters",
    "checked_parameter_set",
]

_INF = 1e9  # "no upper bound" in a parameter range

#: Every parameter: default, description (unit), range, runtime or read-only. The defaults live
#: here (``config/controller.yaml`` mirrors them); rclpy enforces the ranges and read-only flags,
#: :func:`validate_parameters` the rules a range cannot say (> 0, array shapes, FR3 limits).
SPECS: dict[str, ParamSpec] = {
    "urdf_path": ParamSpec(
        "", "robot model URDF; empty: emp_core.robot.fr3.default_urdf_path(), the simulator's URDF"
    ),
    "finger_position": ParamSpec(
        0.04, "opening per finger [m] in the model (the gripper holds them there)", 0.0, 0.04
    ),
    "urdf_tcp_frame": ParamSpec(
        URDF_TCP_FRAME, "URDF frame of the TCP (published as fr3_hand_tcp)"
    ),
    "joint_names": ParamSpec(
        list(JOINT_NAMES), "the 7 arm joints in joint_states, in controller order"
    ),
    "base_frame": ParamSpec(
        BASE_FRAME,
        "frame of the desired twist (or empty) and of ee_pose / ee_twist",
        read_only=False,
    ),
    "linear_damping": ParamSpec(
        [100.0, 100.0, 100.0],
        "DS damping eigenvalues [N s/m], each > 0: along f(x), then across it",
        read_only=False,
    ),
    "angular_damping": ParamSpec(
        5.0, "damping on (w - w_d) [N m s/rad]", 0.01, 1000.0, read_only=False
    ),
    "speed_threshold": ParamSpec(
        0.01,
        "below this desired speed [m/s] the damping basis blends to the previous one",
        1e-4,
        1.0,
        read_only=False,
    ),
    "hold_damping": ParamSpec(
        300.0,
        "isotropic linear damping while holding (a brake) [N s/m]",
        1.0,
        10000.0,
        read_only=False,
    ),
    "hold_linear_stiffness": ParamSpec(
        300.0, "hold spring to the latched position [N/m]", 0.0, 10000.0, read_only=False
    ),
    "hold_angular_stiffness": ParamSpec(
        10.0, "hold spring to the latched orientation [N m/rad]", 0.0, 1000.0, read_only=False
    ),
    "hold_max_error": ParamSpec(
        0.05, "clip of the hold spring's position error [m]", 1e-4, 1.0, read_only=False
    ),
    "hold_max_angle": ParamSpec(
        0.5, "clip of the hold spring's angle error [rad]", 1e-3, math.pi, read_only=False
    ),
    "nullspace_stiffness": ParamSpec(
        10.0, "null-space spring to nullspace_posture [N m/rad]", 0.0, 1000.0, read_only=False
    ),
    "nullspace_damping": ParamSpec(
        2.0, "null-space joint damping [N m s/rad]", 0.0, 1000.0, read_only=False
    ),
    "nullspace_posture": ParamSpec(
        [float(v) for v in Q_HOME], "null-space posture, 7 joint angles [rad]", read_only=False
    ),
    "nullspace_projector": ParamSpec(
        "dynamic",
        "null-space projector (dynamic: M-consistent)",
        choices=("dynamic", "pseudoinverse"),
        read_only=False,
    ),
    "joint_limit_margin": ParamSpec(
        0.1,
        "repulsive spring inside this band [rad] of an FR3 joint limit (libfranka q_min/q_max)",
        0.0,
        0.5,
        read_only=False,
    ),
    "joint_limit_stiffness": ParamSpec(
        20.0, "joint-limit spring [N m/rad] (0 disables it)", 0.0, 1000.0, read_only=False
    ),
    "torque_limits": ParamSpec(
        [float(v) for v in TAU_MAX],
        "magnitude limit per joint [N m], in (0, FR3 tau_max = 87 87 87 87 12 12 12]",
        read_only=False,
    ),
    "torque_rate_limit": ParamSpec(
        1000.0,
        "limit of the change of the torque above gravity [N m/s] per command "
        "(x control_period per command; libfranka aborts above 1000)",
        1.0,
        1e6,
        read_only=False,
    ),
    "control_period": ParamSpec(
        0.001, "nominal tick [s]: the rate limit's step per command", 1e-4, 0.1, read_only=False
    ),
    "gravity_compensation": ParamSpec(
        True,
        "true: the command includes gravity g(q) (simulator); false: it excludes it "
        "(libfranka / franka_ros2 add gravity themselves)",
    ),
    "joint_velocity_limits": ParamSpec(
        [float(v) for v in DQ_MAX],
        "velocity guard dq_max per joint [rad/s], in (joint_velocity_margin, FR3 dq_max]",
        read_only=False,
    ),
    "joint_velocity_margin": ParamSpec(
        0.5,
        "velocity guard band [rad/s] below dq_max: torque driving a joint faster fades out",
        0.01,
        2.0,
        read_only=False,
    ),
    "joint_velocity_damping": ParamSpec(
        10.0,
        "velocity guard brake [N m s/rad] per rad/s inside the band",
        0.0,
        100.0,
        read_only=False,
    ),
    "watchdog_timeout": ParamSpec(
        0.1,
        "hold when the newest desired twist is older than this [s] of the node clock",
        1e-3,
        10.0,
        read_only=False,
    ),
    "max_linear_speed": ParamSpec(
        1.0, "faster desired linear twists are scaled down [m/s]", 1e-3, 3.0, read_only=False
    ),
    "max_angular_speed": ParamSpec(
        2.5, "faster desired angular twists are scaled down [rad/s]", 1e-3, 5.0, read_only=False
    ),
    "publish_divider": ParamSpec(
        1, "ee_pose / ee_twist every n-th tick [ticks]", 1, 1000, read_only=False
    ),
    "status_period": ParamSpec(
        0.1, "emp/status and /diagnostics period [s] of wall time", 1e-3, 10.0, read_only=False
    ),
    "joint_state_timeout_s": ParamSpec(
        0.5,
        "status ERROR after this long [s] of wall time without joint_states",
        1e-3,
        60.0,
        read_only=False,
    ),
    "lockstep_burst_s": ParamSpec(
        0.25,
        "after a joint state, serve joint states, twists and the status report without the "
        "executor this long [s] of wall time (0: off; parameter services wait up to this long)",
        0.0,
        1.0,
        read_only=False,
    ),
    "joint_states_reliability": ParamSpec(
        "reliable",
        "QoS reliability of the joint_states reader",
        choices=("reliable", "best_effort"),
    ),
}
#: Parameter defaults (from :data:`SPECS`).
PARAMETERS: dict[str, Any] = {name: spec.default for name, spec in SPECS.items()}
READ_ONLY_PARAMETERS = frozenset(name for name, spec in SPECS.items() if spec.read_only)


def gains_from_parameters(values: dict[str, Any]) -> ImpedanceGains:
    """:class:`ImpedanceGains` from a parameter mapping (missing keys take :data:`PARAMETERS`).

    Raises
    ------
    InvalidInputError
        A value is out of range (the message names the parameter).
    """
    return gains_from_values({**PARAMETERS, **values})


def validate_parameters(values: dict[str, Any]) -> None:
    """Check a full or partial parameter mapping; raise :class:`InvalidInputError` if unusable."""
    validate_values({**PARAMETERS, **values})


def checked_parameter_set(
    values: dict[str, Any], params: Sequence[Parameter]
) -> tuple[SetParametersResult, dict[str, Any] | None, ImpedanceGains | None]:
    """A parameter set (rclpy ``Parameter`` objects) checked whole against the current
    ``values``: (result, new values, their gains), or (refusal with a reason, None, None).

    rclpy has already enforced the descriptors (read-only after start, ranges); this checks
    the rest (:func:`validate_parameters`); names not in :data:`PARAMETERS` (``use_sim_time``
    and friends) are rclpy's and pass.
    """
    new = dict(values)
    for p in params:
        if p.name not in PARAMETERS:
            continue
        if p.name in READ_ONLY_PARAMETERS and p.value != values[p.name]:
            return (
                SetParametersResult(successful=False, reason=f"{p.name} is read-only after start"),
                None,
                None,
            )
        new[p.name] = p.value
    try:
        validate_parameters(new)
        gains = gains_from_parameters(new)
    except (InvalidInputError, TypeError, ValueError) as exc:
        return SetParametersResult(successful=False, reason=str(exc)), None, None
    return SetParametersResult(successful=True), new, gains

"""The simulator node's parameters: defaults, descriptions and their checks (ROS-free).

:class:`SimNodeConfig` holds the validated values; its defaults are the declared ROS parameter
defaults of :mod:`sim.sim_node`, :data:`DESCRIPTIONS` the text of each parameter's descriptor
(and of ``emp-sim --help``), :data:`RUNTIME_PARAMS` the ones that may change while it runs
(marked runtime below).

- ``urdf_path`` ("": the Panda URDF of example-robot-data, ``$EMP_URDF`` overrides)
- ``scene`` ("empty"): a bundled scene name (``config/scenes/<name>.yaml``) or a YAML path
- ``mode`` ("lockstep" | "realtime"), ``step_hz`` (1000.0), ``control_decimation`` (1:
  physics steps per published state, i.e. per torque answer in lockstep)
- ``lockstep_timeout_s`` (1.0, runtime), ``lockstep_on_timeout`` ("republish" | "step",
  runtime), ``lockstep_burst_s`` (0.02: how long the torque callback (lockstep) or the
  realtime tick keeps serving the exchange before yielding to the other callbacks; 0
  disables the fast path)
- ``realtime_factor`` (1.0), ``max_catchup_steps`` (20): realtime mode
- ``lockstep_max_rtf`` (0.0 = as fast as possible): in lockstep, never run faster than this
  real-time factor (1.0 leaves CPU to the other nodes of a closed loop; :mod:`sim.node.timing`)
- ``q_init`` (Q_HOME, 7 values [rad]), ``gripper_width_init`` (0.08 m)
- ``ground_truth_hz`` (100.0; 0 = only at start), ``clock_hz`` (1000.0; 0 = every state)
- ``camera_enabled`` (true; only if the scene has a camera), ``camera_rate_hz`` (0.0 = the
  scene's), ``camera_worker`` (true)
- ``ee_wrench_duration_s`` (1.0, runtime), ``status_period_s`` (1.0)
- ``command_timeout_s`` (0.05): brake when no valid torque command came for this long [s of
  simulated time]; at least one control period, at most 10 s (:mod:`sim.sim_node`)
- ``command_max_age_s`` (0.02, runtime): realtime mode, the oldest tagged command accepted [s
  of simulated time], in [one physics step, 10 s]
- ``brake_damping`` ([10, 10, 10, 10, 3, 3, 1]): the brake's joint damping [N m s/rad], 7
  values >= 0
- ``joint_armature`` (-1.0 = the mode's default: 0 in lockstep, 0.1 in realtime): reflected
  motor inertia of every joint [kg m^2] (:class:`sim.robot.FrankaSim`): lockstep keeps the
  plant the controllers' model exactly; in realtime a command acts a step or more after the
  state it answers, which the real arm's motor inertia tolerates and the URDF's bare wrist
  does not
- ``demonstrator_enabled`` (true): play the scene's scripted demonstration (false: the
  demonstration gripper stays at rest and nothing is carried)

The timing modes, the command timeout and the brake: :mod:`sim.sim_node`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from emp_core.exceptions import InvalidInputError
from emp_core.robot.fr3 import Q_HOME

from ..robot import GRIPPER_WIDTH_MAX
from ..torque import BRAKE_DAMPING

__all__ = [
    "SimNodeConfig",
    "DESCRIPTIONS",
    "RUNTIME_PARAMS",
    "MODES",
    "TIMEOUT_ACTIONS",
    "REALTIME_NO_COMMAND_ERROR_S",
    "REALTIME_JOINT_ARMATURE",
]

MODES = ("lockstep", "realtime")
TIMEOUT_ACTIONS = ("republish", "step")
#: Realtime mode: no valid torque command for longer than this [s, wall] -> status ERROR.
REALTIME_NO_COMMAND_ERROR_S = 1.0
#: Default reflected motor inertia per joint [kg m^2] in realtime mode (parameter joint_armature).
REALTIME_JOINT_ARMATURE = 0.1


@dataclass(frozen=True)
class SimNodeConfig:
    """Validated node parameters (defaults = the declared ROS parameter defaults)."""

    urdf_path: str = ""
    scene: str = "empty"
    mode: str = "lockstep"
    step_hz: float = 1000.0
    control_decimation: int = 1
    lockstep_timeout_s: float = 1.0
    lockstep_on_timeout: str = "republish"
    lockstep_burst_s: float = 0.02
    realtime_factor: float = 1.0
    lockstep_max_rtf: float = 0.0
    max_catchup_steps: int = 20
    q_init: tuple[float, ...] = tuple(float(v) for v in Q_HOME)
    gripper_width_init: float = GRIPPER_WIDTH_MAX
    ground_truth_hz: float = 100.0
    clock_hz: float = 1000.0
    camera_enabled: bool = True
    camera_rate_hz: float = 0.0
    camera_worker: bool = True
    ee_wrench_duration_s: float = 1.0
    status_period_s: float = 1.0
    demonstrator_enabled: bool = True
    command_timeout_s: float = 0.05
    command_max_age_s: float = 0.02
    brake_damping: tuple[float, ...] = BRAKE_DAMPING
    joint_armature: float = -1.0

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> InvalidInputError:
            return InvalidInputError(f"parameter {name}: {why}, got {getattr(self, name)!r}")

        if self.mode not in MODES:
            raise bad("mode", f"expected one of {MODES}")
        if self.lockstep_on_timeout not in TIMEOUT_ACTIONS:
            raise bad("lockstep_on_timeout", f"expected one of {TIMEOUT_ACTIONS}")
        for name, lo, hi in (
            ("step_hz", 10.0, 100000.0),
            ("lockstep_timeout_s", 1e-3, 3600.0),
            ("realtime_factor", 1e-3, 1000.0),
            ("status_period_s", 0.01, 3600.0),
            ("lockstep_burst_s", 0.0, 1.0),
            ("lockstep_max_rtf", 0.0, 1000.0),
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise bad(name, f"expected a number in [{lo}, {hi}]")
        for name in ("ground_truth_hz", "camera_rate_hz", "clock_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= self.step_hz):
                raise bad(
                    name, f"expected a rate in [0, step_hz = {self.step_hz}] Hz (0: default/off)"
                )
        if not math.isfinite(self.ee_wrench_duration_s):
            raise bad(
                "ee_wrench_duration_s", "expected a finite duration [s] (<= 0: until cleared)"
            )
        if not 1 <= self.control_decimation <= 1000:
            raise bad("control_decimation", "expected an integer in [1, 1000]")
        if not 1 <= self.max_catchup_steps <= 100000:
            raise bad("max_catchup_steps", "expected an integer in [1, 100000]")
        if len(self.q_init) != 7 or not all(math.isfinite(v) for v in self.q_init):
            raise bad("q_init", "expected 7 finite joint positions [rad]")
        period = self.control_decimation / self.step_hz
        v = self.command_timeout_s
        if not (math.isfinite(v) and period - 1e-12 <= v <= 10.0):
            raise bad(
                "command_timeout_s",
                f"expected a duration [s] in [one control period = {period:g}, 10]",
            )
        v = self.command_max_age_s
        if not (math.isfinite(v) and 1.0 / self.step_hz - 1e-12 <= v <= 10.0):
            raise bad(
                "command_max_age_s",
                f"expected a duration [s] in [one physics step = {1.0 / self.step_hz:g}, 10]",
            )
        if not (math.isfinite(self.joint_armature) and self.joint_armature <= 10.0):
            raise bad("joint_armature", "expected an inertia [kg m^2] <= 10 (< 0: mode default)")
        if len(self.brake_damping) != 7 or not all(
            math.isfinite(v) and v >= 0.0 for v in self.brake_damping
        ):
            raise bad("brake_damping", "expected 7 finite joint dampings >= 0 [N m s/rad]")
        if not (
            math.isfinite(self.gripper_width_init)
            and 0.0 <= self.gripper_width_init <= GRIPPER_WIDTH_MAX
        ):
            raise bad("gripper_width_init", f"expected a width in [0, {GRIPPER_WIDTH_MAX}] m")

    @classmethod
    def from_parameters(cls, values: dict) -> SimNodeConfig:
        """The config of parameter values as ROS hands them (lists for the tuple fields)."""
        values = dict(values)
        for name in ("q_init", "brake_damping"):
            values[name] = tuple(float(v) for v in values[name])
        return cls(**values)

    def parameter_value(self, name: str):
        """Field ``name`` as a ROS parameter value (a tuple as a list)."""
        v = getattr(self, name)
        return list(v) if isinstance(v, tuple) else v

    @property
    def effective_joint_armature(self) -> float:
        """``joint_armature`` [kg m^2], or the mode's default when it is < 0 (0 in lockstep:
        the plant is the controllers' model exactly; :data:`REALTIME_JOINT_ARMATURE` in
        realtime, where a command acts a step or more after the state it answers)."""
        a = self.joint_armature
        if a >= 0.0:
            return a
        return REALTIME_JOINT_ARMATURE if self.mode == "realtime" else 0.0


#: Parameters that may change while the node runs (the others are read-only).
RUNTIME_PARAMS = (
    "lockstep_timeout_s",
    "lockstep_on_timeout",
    "ee_wrench_duration_s",
    "command_max_age_s",
)

#: Description (with unit) of every parameter, for its ParameterDescriptor and ``--help``; the
#: ranges and choices are checked by :class:`SimNodeConfig` (a bad value: a clear error).
DESCRIPTIONS: dict[str, str] = {
    "urdf_path": "robot URDF ('': the Panda URDF of example-robot-data; $EMP_URDF overrides)",
    "scene": "bundled scene name (config/scenes/<name>.yaml) or a scene YAML path",
    "mode": "lockstep (deterministic, waits for each torque answer) | realtime (wall clock)",
    "step_hz": "physics rate [Hz], 10..100000",
    "control_decimation": "physics steps per published state (per torque answer), 1..1000",
    "lockstep_timeout_s": "lockstep: wall time [s] to wait for an answer before acting",
    "lockstep_on_timeout": "lockstep timeout action: republish | step",
    "lockstep_burst_s": "wall time [s] the torque callback keeps serving the loop (0: off)",
    "realtime_factor": "realtime: simulated seconds per wall second",
    "lockstep_max_rtf": "lockstep: never run faster than this real-time factor (0: unpaced)",
    "max_catchup_steps": "realtime: most physics steps per timer tick",
    "q_init": "initial joint positions, 7 values [rad]",
    "gripper_width_init": "initial gripper opening [m], 0..0.08",
    "ground_truth_hz": "ground-truth pose rate [Hz] of simulated time (0: only at start)",
    "clock_hz": "most /clock messages per simulated second [Hz] (0: every state)",
    "camera_enabled": "render the scene's camera (if it has one)",
    "camera_rate_hz": "camera rate [Hz] of simulated time (0: the scene's)",
    "camera_worker": "render in a child process (false: inline, deterministic but stalls)",
    "ee_wrench_duration_s": "how long [s] of simulated time an ee wrench is held (<= 0: until "
    "replaced)",
    "status_period_s": "status report period [s] of wall time",
    "demonstrator_enabled": "play the scene's scripted demonstration",
    "command_timeout_s": "brake after this long [s] of simulated time without a valid torque",
    "command_max_age_s": "realtime: oldest accepted tagged torque command [s] of simulated time",
    "brake_damping": "joint damping of the brake, 7 values [N m s/rad]",
    "joint_armature": "reflected motor inertia per joint [kg m^2] (-1: the mode's default, "
    "0 lockstep, 0.1 realtime)",
}


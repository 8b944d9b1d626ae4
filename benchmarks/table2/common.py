"""What every part of the Table II harness shares: the loop's settings, seeds, scenes, poses, IK.

* the closed loop's settings (:data:`POS_TOL` ... :data:`CONTROLLER_PARAMETERS`), the same for
  both backends and every method;
* :func:`trial_seed` (one seed per trial, the same for every method) and the record of one
  trial, :class:`TrialOutcome`;
* the scenes (:func:`load_task_scene`, cached) and the object poses they place
  (:func:`nominal_poses`);
* planar pose helpers (:func:`yaw_quat`, :func:`planar_pose`, :func:`tcp_down`) and the
  robot's home TCP pose;
* :func:`ik`: joint angles for a TCP pose, inside the joint limits (the pouring start, the
  feasibility of a layout, the diagnosis of a timeout).

Poses are (7,) = (x, y, z, qx, qy, qz, qw) in ``fr3_link0`` [m]; yaws [rad] about the vertical.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CELLS",
    "CONTROLLER_PARAMETERS",
    "DEMO_SOURCES",
    "DWELL_S",
    "HOLD_START_S",
    "IK_SEEDS",
    "JOINT_LIMIT_MARGIN",
    "MAX_ANGULAR",
    "MAX_LINEAR",
    "METHODS",
    "ORI_TOL",
    "PAPER",
    "POLICY_DECIMATION",
    "POS_TOL",
    "SETTLE_S",
    "TrialOutcome",
    "home_tcp_pose",
    "ik",
    "load_task_scene",
    "nominal_poses",
    "planar_pose",
    "round_layout",
    "tcp_down",
    "trial_seed",
    "yaw_of",
    "yaw_quat",
]

PAPER = {  # the paper's Table II (real FR3), OOD successes out of 10
    "book": {"emp": 8, "baseline": 4},
    "cube_pouring": {"emp": 9, "baseline": 4},
    "pick_and_place": {"emp": 7, "baseline": 1},
}
METHODS = ("emp", "baseline", "dmp")
CELLS = ("ID", "OOD")
DEMO_SOURCES = ("script", "camera")
POS_TOL = 0.01  # [m]
ORI_TOL = float(np.deg2rad(5.0))
DWELL_S = 0.5
POLICY_DECIMATION = 5  # 1 kHz / 200 Hz
MAX_LINEAR = 0.25  # [m/s]
MAX_ANGULAR = 1.0  # [rad/s]
SETTLE_S = 1.5  # [s]
HOLD_START_S = 0.3  # [s] closing on the cup before the clock starts (pouring)
#: Controller parameters of every trial (both backends, every method), over the controller
#: node's defaults. linear_damping 200 N s/m (default 100): the passive DS law's velocity
#: error is ~(force needed) / damping; at 100 the arm drifts off the policy's own rollout on
#: the long pick-and-place traverses and the hand lands a finger on cube_b.
CONTROLLER_PARAMETERS = {"linear_damping": [200.0, 200.0, 200.0]}
JOINT_LIMIT_MARGIN = float(np.deg2rad(1.0))
IK_SEEDS = (  # [rad] extra IK starts: forward-horizontal hand (x up), left, right
    np.array([0.0, 0.3, 0.0, -2.0, 0.0, 3.4, 0.785]),
    np.array([0.5, 0.3, 0.0, -2.0, 0.0, 3.4, 0.785]),
    np.array([-0.5, 0.3, 0.0, -2.0, 0.0, 3.4, 0.785]),
)

_DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # TCP z pointing down (x, y, z, w)


def trial_seed(seed: int, task: str, cell: str, trial: int) -> int:
    """Deterministic per-trial seed (the same for every method)."""
    return int(seed) * 100003 + sum(ord(c) for c in task) * 1009 + (cell == "OOD") * 503 + trial


@dataclass
class TrialOutcome:
    """One trial's result (JSON-friendly, apart from ``trace``)."""

    task: str
    cell: str
    method: str
    trial: int
    seed: int
    success: bool
    reasons: list
    time_s: float
    segments_done: int
    n_segments: int
    layout: dict
    final: dict = field(default_factory=dict)
    grasps: list = field(default_factory=list)
    adapt_s: float = 0.0
    wall_s: float = 0.0
    backend: str = "inproc"
    demo_source: str = "script"
    trace: list = field(default_factory=list)  # (n, 3) TCP positions at 50 Hz


def round_layout(layout: dict) -> dict:
    """A layout (name -> (7,)) as lists rounded to 0.1 mm / 1e-4 (the trial records)."""
    return {k: np.round(np.asarray(v), 4).tolist() for k, v in layout.items()}


# ============================================================================ scenes, poses
@lru_cache(maxsize=4)
def load_task_scene(name: str):
    """The :class:`sim.scene.Scene` of a scene name (``config/scenes/<name>.yaml``), cached."""
    from sim.scene import load_scene, resolve_scene_path

    return load_scene(resolve_scene_path(name))


def nominal_poses(scene_name: str, names) -> dict[str, NDArray[np.float64]]:
    """name -> (7,) pose of the objects ``names`` where the scene places them (copies)."""
    scene = load_task_scene(scene_name)
    return {o.name: np.asarray(o.pose, dtype=float).copy()
            for o in scene.objects if o.name in names}


def yaw_quat(yaw: float) -> NDArray[np.float64]:
    """(4,) quaternion (x, y, z, w) of a rotation by ``yaw`` [rad] about z."""
    return np.array([0.0, 0.0, np.sin(yaw / 2.0), np.cos(yaw / 2.0)])


def yaw_of(q) -> float:
    """Yaw [rad] of a quaternion (x, y, z, w) that rotates about z only."""
    return float(2.0 * np.arctan2(q[2], q[3]))


def planar_pose(x: float, y: float, z: float, yaw: float) -> NDArray[np.float64]:
    """(7,) pose at (x, y, z) [m] turned by ``yaw`` [rad] about the vertical."""
    return np.concatenate([[x, y, z], yaw_quat(yaw)])


def tcp_down(position, yaw: float = 0.0) -> NDArray[np.float64]:
    """(7,) TCP pose pointing down, turned by ``yaw`` [rad] about the vertical."""
    from emp_core.geometry.rotations import quat_multiply

    return np.concatenate([np.asarray(position, dtype=float), quat_multiply(yaw_quat(yaw), _DOWN)])


def home_tcp_pose() -> NDArray[np.float64]:
    """(7,) TCP pose of the robot's home configuration."""
    from emp_core.robot.fr3 import Q_HOME
    from emp_core.robot.model import RobotModel

    return RobotModel().tcp_pose(np.asarray(Q_HOME, dtype=float))


# ============================================================================ IK
def ik(model, target, q_seed, *, reg: float = 1e-3, n_random: int = 12) -> NDArray[np.float64]:
    """Joint angles (7,) [rad] putting the TCP at ``target`` (7,), inside the joint limits.

    Bounded least squares (scipy ``trf``) on the position [m] and rotation-vector [rad]
    errors, with a small pull (``reg``) towards the start; started from ``q_seed``,
    :data:`IK_SEEDS` and ``n_random`` seeded random configurations; of the solutions the
    one farthest from the joint limits (relative to the range) is returned.

    Raises
    ------
    EmpError when no solution within 1 mm / 0.5 deg exists from the seed.
    """
    from scipy.optimize import least_squares

    from emp_core.exceptions import EmpError
    from emp_core.geometry.rotations import quat_conjugate, quat_multiply, rotvec_from_quaternion

    tgt = np.asarray(target, dtype=float)
    seed = np.asarray(q_seed, dtype=float)
    lo, hi = np.asarray(model.q_lower), np.asarray(model.q_upper)

    def residual(q):
        p = model.tcp_pose(q)
        rot = rotvec_from_quaternion(quat_multiply(tgt[3:], quat_conjugate(p[3:])))
        return np.concatenate([tgt[:3] - p[:3], 0.3 * rot, reg * (q - seed)])

    rng = np.random.default_rng(0)
    starts = [seed, *IK_SEEDS] + [rng.uniform(lo, hi) for _ in range(n_random)]
    best, best_margin = None, -np.inf
    for q_start in starts:
        sol = least_squares(residual, np.clip(q_start, lo + 1e-3, hi - 1e-3), bounds=(lo, hi),
                            xtol=1e-10, ftol=1e-10)
        r = residual(sol.x)
        if np.linalg.norm(r[:3]) < 1e-3 and np.linalg.norm(r[3:6]) / 0.3 < np.deg2rad(0.5):
            margin = float(np.min(np.minimum(sol.x - lo, hi - sol.x) / (hi - lo)))
            if margin > best_margin:
                best, best_margin = sol.x, margin
    if best is None:
        raise EmpError(f"IK: target {np.round(tgt[:3], 3).tolist()} unreachable")
    return best

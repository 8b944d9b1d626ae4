"""The EMP paper's Table II in simulation: book placing, cube pouring, pick and place (issue 8).

Tasks, demonstrations, layouts and judges: :mod:`benchmarks.table2_tasks` (scenes
``config/scenes/table2_*.yaml`` and ``pick_and_place.yaml``; judges in :mod:`sim.judges`).
Each task is learned from ONE scripted demonstration by the normal multi-step pipeline
(:func:`emp_ros.learn_multistep.learn_multistep_task`).

Methods (same scenes, same layouts, same seeds):

* ``emp``: :class:`~emp_core.adapt.elastic.ElasticMotionPolicy` per segment;
* ``baseline``: :class:`~emp_core.adapt.baseline.RigidObjectCentricPolicy` (the nominal policy
  rigidly transformed by the end object's pose change, as in the paper);
* ``dmp``: one ``movement_primitives`` :class:`CartesianDMP` per segment, imitating the
  segment's demonstration (execution time = its duration, 30 weights per dimension); at
  activation its start is the measured TCP pose and its goal the segment's keypose
  transformed by the current object pose (the same keyposes as EMP); the open-loop rollout
  is tracked with feed-forward + proportional feedback (``DMP_KP`` [1/s]). A segment
  completes when the rollout has ended and the TCP is within the sequencer's tolerances,
  or ``DMP_GRACE_S`` after the rollout ended (then the gripper event fires anyway).

Backends:

* ``inproc`` (default): the classes the nodes run, in one process (as
  :mod:`benchmarks.pick_and_place`): :class:`sim.robot.FrankaSim` (1 kHz, DIRECT), the
  controller node's passive DS impedance law (default gains, pinocchio terms), the policy
  node's loop at 200 Hz (:class:`~emp_core.tasks.sequencer.TaskSequencer`, 1 cm / 5 deg, 0.5 s
  dwell after gripper events, twist saturated at 0.25 m/s / 1 rad/s), re-adaptation to the
  ground-truth object poses at every activation; :class:`sim.grasp.RigidGrasp` grasps.
* ``ros``: EMP trials through the real ROS nodes (:mod:`benchmarks.table2_ros`).

Per trial, the simulator judges success after the task finished (or timed out) and
``SETTLE_S`` of settling; failure reasons: timeout in a segment (with the remaining
error), adaptation failed, collision (book against the rack before insertion), wrong
entry, object not where it should be, never grasped, joint limit (a joint within 1 deg
of its limit while the task timed out = unreachable).

Run::

    python -m benchmarks.table2 [--trials 10] [--tasks book cube_pouring pick_and_place]
        [--methods emp baseline dmp] [--cells ID OOD] [--quick] [--jobs 2] [--seed 0]
        [--demo-source script|camera]

writes ``benchmarks/results/table2.json`` (``{task: {"ID"|"OOD": {method: {"success": n,
"trials": n}}}}``; cells run before are kept, the cells run now replaced),
``table2_trials.json`` (every trial: layout, success, reasons, time) and
``table2_<task>.png`` (executed TCP paths, top view); ``--backend ros`` writes the same as
``table2_ros*``; ``--quick`` writes only ``table2_trials_quick.json`` (and ``table2.json``
when there is none). ``--demo-source camera`` learns every task from its ONE scripted
demonstration recorded through the simulated camera and the tag tracker
(:mod:`benchmarks.table2_camera`) instead of the script's TCP trajectory, and writes
``table2_camera*`` (``--backend ros``: ``table2_ros_camera*``; the policy node's task file
is then learned from the camera-derived demonstration) plus ``table2_camera_demos.json`` (per task: the camera-derived
demonstration's deviation from the placed TCP, the tracked object poses' errors, the learned
segments and keyposes against the script-derived ones).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "run_trial", "TrialOutcome", "PAPER", "DmpSequence", "ik", "main", "trial_seed", "Progress",
]

PAPER = {  # the paper's Table II (real FR3), OOD successes out of 10
    "book": {"emp": 8, "baseline": 4},
    "cube_pouring": {"emp": 9, "baseline": 4},
    "pick_and_place": {"emp": 7, "baseline": 1},
}
METHODS = ("emp", "baseline", "dmp")
CELLS = ("ID", "OOD")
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
#: error is ~(force needed) / damping, and at 100 the arm drifted 1.5-2.5 cm off the
#: policy's own rollout on the long pick-and-place traverses; the hand then landed a finger
#: on cube_b (ROS pick and place ID 6/10 at 100, 10/10 at 200).
CONTROLLER_PARAMETERS = {"linear_damping": [200.0, 200.0, 200.0]}
DMP_KP = 4.0  # [1/s] position / orientation feedback of the DMP tracking
DMP_GRACE_S = 3.0  # [s]
JOINT_LIMIT_MARGIN = float(np.deg2rad(1.0))
IK_SEEDS = (  # [rad] extra IK starts: forward-horizontal hand (x up), left, right
    np.array([0.0, 0.3, 0.0, -2.0, 0.0, 3.4, 0.785]),
    np.array([0.5, 0.3, 0.0, -2.0, 0.0, 3.4, 0.785]),
    np.array([-0.5, 0.3, 0.0, -2.0, 0.0, 3.4, 0.785]),
)


def trial_seed(seed: int, task: str, cell: str, trial: int) -> int:
    """Deterministic per-trial seed (the same for every method)."""
    return int(seed) * 100003 + sum(ord(c) for c in task) * 1009 + (cell == "OOD") * 503 + trial


DEMO_SOURCES = ("script", "camera")


@lru_cache(maxsize=8)
def learned(task: str, seed: int = 0, demo_source: str = "script"):
    """(segments, demo, nominal layout) of a task (cached per process).

    ``demo_source``: ``"script"`` (the scripted TCP trajectory taken directly) or
    ``"camera"`` (the same script recorded through the simulated camera and the tag
    tracker, :mod:`benchmarks.table2_camera`; ``nominal`` stays the scene's layout).
    """
    from benchmarks.table2_tasks import get_task

    if demo_source == "camera":
        return _learned_camera(task, seed)[:3]
    if demo_source != "script":
        raise ValueError(f"demo_source: expected one of {DEMO_SOURCES}, got {demo_source!r}")
    return get_task(task).learn(seed)


@lru_cache(maxsize=4)
def _learned_camera(task: str, seed: int = 0):
    """(segments, demo, nominal, CameraLearned) of the camera-recorded demonstration."""
    from benchmarks.table2_camera import learn_from_camera

    c = learn_from_camera(task, seed=seed)
    return c.segments, c.demo, c.nominal, c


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


# ============================================================================ DMP baseline
class DmpSequence:
    """The ``dmp`` method: one CartesianDMP per segment (module docstring), sequenced.

    Same interface as the part of :class:`~emp_core.tasks.sequencer.TaskSequencer` the loop uses:
    ``step(pose, t, object_poses)`` -> (twist (6,), events [(width [m])], finished).
    """

    def __init__(self, segments, *, n_weights: int = 30) -> None:
        from movement_primitives.dmp import CartesianDMP

        self.segments = tuple(segments)
        self.dmps = []
        for s in self.segments:
            d = s.demo
            T = np.asarray(d.t) - float(d.t[0])
            Y = np.hstack([np.asarray(d.positions), _wxyz(np.asarray(d.quaternions))])
            dmp = CartesianDMP(execution_time=float(T[-1]), dt=0.01, n_weights_per_dim=n_weights)
            dmp.imitate(T, Y)
            self.dmps.append(dmp)
        self.active = 0
        self.finished = False
        self._plan: tuple[NDArray, NDArray] | None = None
        self._t0 = 0.0
        self._wait_until = -np.inf

    def _start(self, pose, t, object_poses) -> None:
        from emp_core.geometry.rotations import make_sign_continuous

        seg = self.segments[self.active]
        goal = seg.task.end_pose(object_poses)
        dmp = self.dmps[self.active]
        start = np.concatenate([pose[:3], _wxyz(pose[3:][None])[0]])
        g = np.concatenate([goal[:3], _wxyz(goal[3:][None])[0]])
        if np.dot(g[3:], start[3:]) < 0.0:
            g[3:] = -g[3:]
        dmp.configure(start_y=start, goal_y=g)
        T, Y = dmp.open_loop()
        q = make_sign_continuous(_xyzw(Y[:, 3:]))
        self._plan = (np.asarray(T), np.hstack([Y[:, :3], q]))
        self._t0 = t

    def step(self, pose, t, object_poses):
        from emp_core.geometry.rotations import (
            quat_conjugate,
            quat_multiply,
            quaternion_distance,
            rotvec_from_quaternion,
        )

        events = []
        if self.finished or t < self._wait_until:
            return self._hold(pose), events, self.finished
        if self._plan is None:
            self._start(pose, t, object_poses)
        T, P = self._plan
        tau = t - self._t0
        i = int(np.clip(np.searchsorted(T, tau), 0, len(T) - 1))
        j = min(i + 1, len(T) - 1)
        dt = max(T[j] - T[i], 1e-3) if j > i else 1.0
        v_ff = (P[j, :3] - P[i, :3]) / dt if j > i else np.zeros(3)
        w_ff = (rotvec_from_quaternion(quat_multiply(P[j, 3:], quat_conjugate(P[i, 3:]))) / dt
                if j > i else np.zeros(3))
        v = v_ff + DMP_KP * (P[i, :3] - pose[:3])
        w = w_ff + DMP_KP * rotvec_from_quaternion(
            quat_multiply(P[i, 3:], quat_conjugate(pose[3:])))
        done_rollout = tau >= T[-1]
        near = (np.linalg.norm(pose[:3] - P[-1, :3]) < POS_TOL
                and quaternion_distance(pose[3:], P[-1, 3:]) < ORI_TOL)
        self.last_error = (float(np.linalg.norm(pose[:3] - P[-1, :3])),
                           float(quaternion_distance(pose[3:], P[-1, 3:])))
        if done_rollout and (near or tau > T[-1] + DMP_GRACE_S):
            self.missed = getattr(self, "missed", [])
            if not near:
                self.missed.append(self.active)
            width = self.segments[self.active].gripper_after
            if width is not None:
                events.append(float(width))
                self._wait_until = t + DWELL_S
            self._goal_hold = P[-1].copy()
            if self.active == len(self.segments) - 1:
                self.finished = True
            else:
                self.active += 1
                self._plan = None
        return np.concatenate([v, w]), events, self.finished

    def _hold(self, pose):
        from emp_core.geometry.rotations import (
            quat_conjugate,
            quat_multiply,
            rotvec_from_quaternion,
        )

        g = getattr(self, "_goal_hold", None)
        if g is None:
            return np.zeros(6)
        return np.concatenate([DMP_KP * (g[:3] - pose[:3]), DMP_KP * rotvec_from_quaternion(
            quat_multiply(g[3:], quat_conjugate(pose[3:])))])


def _wxyz(q):
    return np.asarray(q)[:, [3, 0, 1, 2]]


def _xyzw(q):
    return np.asarray(q)[:, [1, 2, 3, 0]]


# ============================================================================ one trial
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


def _near_joint_limit(model, q) -> list[int]:
    lo = np.asarray(model.q_lower) + JOINT_LIMIT_MARGIN
    hi = np.asarray(model.q_upper) - JOINT_LIMIT_MARGIN
    return [int(i) + 1 for i in np.flatnonzero((q < lo) | (q > hi))]


def run_trial(task_name: str, layout: dict, method: str, *, seed: int = 0, cell: str = "",
              trial: int = 0, demo_source: str = "script") -> TrialOutcome:
    """One closed-loop execution of ``task_name`` in ``layout`` with ``method`` (in-process),
    learned from the demonstration of ``demo_source`` (:func:`learned`)."""
    from benchmarks.table2_tasks import _scene, get_task
    from emp_core.control.impedance import PassiveDsImpedance
    from emp_core.exceptions import EmpError
    from emp_core.geometry.symmetry import canonical_poses
    from emp_core.robot.fr3 import Q_HOME
    from emp_core.robot.model import RobotModel
    from emp_core.tasks.sequencer import TaskSequencer
    from emp_core.tasks.task import compose_poses
    from emp_ros.controller_node import gains_from_parameters
    from sim.grasp import RigidGrasp
    from sim.judges import RobotContactLog
    from sim.robot import FrankaSim

    t_wall = time.perf_counter()
    task = get_task(task_name)
    segments, demo, nominal = learned(task_name, 0, demo_source)
    model = RobotModel()
    ctrl = PassiveDsImpedance(gains_from_parameters(CONTROLLER_PARAMETERS))
    reasons: list[str] = []
    q0 = np.asarray(Q_HOME, dtype=float)
    if task.start_in_hand:
        # the TCP at the demonstrated start keypose in the cup's frame
        from emp_core.tasks.task import relative_pose

        held = task.graspable[0]
        start = compose_poses(layout[held], relative_pose(np.asarray(demo.poses[0]), nominal[held]))
        try:
            q0 = ik(model, start, q0)
        except EmpError as exc:
            return TrialOutcome(task_name, cell, method, trial, seed, False,
                                [f"unreachable start: {exc}"], 0.0, 0, len(segments),
                                _round_layout(layout), demo_source=demo_source)
    seq = dmp = None
    if method == "dmp":
        dmp = DmpSequence(segments)
    else:
        seq = TaskSequencer([s.make_adapter(method) for s in segments], segments,
                            position_tol=POS_TOL, orientation_tol=ORI_TOL, dwell_s=DWELL_S)
    twist = np.zeros(6)
    trace = []
    adapt_s = 0.0
    with FrankaSim(_scene(task.scene), q_init=q0) as sim:
        for name, pose in layout.items():
            sim.set_object_pose(name, pose)
        grasp = RigidGrasp(sim, task.graspable, capture_radius=task.capture_radius)
        monitor = task.setup(sim, layout, grasp) if task.setup is not None else None
        contacts = RobotContactLog(sim, ignore=task.graspable + task.contact_ok)
        hold_q = q0.copy()
        if task.start_in_hand:
            sim.set_gripper_width(0.0)
            for k in range(int(round(HOLD_START_S / sim.dt))):
                q, dq, _ = sim.read_state()
                terms = model.terms_unchecked(q, dq)
                cmd = ctrl.step_unchecked(q, dq, terms.tcp_position, terms.tcp_quaternion,
                                          terms.jacobian, terms.mass_inverse, terms.nonlinear,
                                          terms.gravity, np.zeros(6), None)
                sim.command_torque(cmd.torque)
                sim.step()
                if k % 10 == 0:
                    grasp.update()
            if grasp.held != task.graspable[0]:
                reasons.append(f"{task.graspable[0]} not grasped at the start")
        t_start = sim.time

        def poses_now():
            raw = {n: sim.object_pose(n) for n in task.policy_objects}
            return canonical_poses(raw, nominal, task.symmetries)

        def adapt(robot_pose):
            t0 = time.perf_counter()
            poses = poses_now()
            seq.set_object_poses(poses)
            res = seq.adapt(poses, robot_pose=robot_pose)
            return res, time.perf_counter() - t0

        q, dq, _ = sim.read_state()
        terms = model.terms_unchecked(q, dq)
        if seq is not None:
            res, dt_a = adapt(np.concatenate([terms.tcp_position, terms.tcp_quaternion]))
            adapt_s += dt_a
            if not res.report.ok:
                reasons.append(f"adaptation failed: {res.report.reason}")
        n_steps = int(round(task.t_max / sim.dt))
        finished_at = None
        last_err = (np.nan, np.nan)
        for k in range(n_steps):
            q, dq, _ = sim.read_state()
            terms = model.terms_unchecked(q, dq)
            t = k * sim.dt
            if k % POLICY_DECIMATION == 0:
                pose = np.concatenate([terms.tcp_position, terms.tcp_quaternion])
                if seq is not None:
                    step = seq.step_impl(pose, t)
                    last_err = (step.position_error, step.orientation_error)
                    for e in step.events:
                        sim.set_gripper_width(float(e.width))
                    if step.switched and not step.finished and not seq.waiting:
                        res, dt_a = adapt(seq.activation_pose)
                        adapt_s += dt_a
                        if not res.report.ok:
                            reasons.append(f"adaptation failed in segment {seq.active_segment}: "
                                           f"{res.report.reason}")
                    done = seq.finished
                    v, w = seq.current_policy._velocity(pose)
                else:
                    tw, events, done = dmp.step(pose, t, poses_now())
                    last_err = getattr(dmp, "last_error", last_err)
                    for width in events:
                        sim.set_gripper_width(width)
                    v, w = tw[:3], tw[3:]
                if done and finished_at is None:
                    finished_at = t
                sv, sw = np.linalg.norm(v), np.linalg.norm(w)
                twist[:3] = v if sv <= MAX_LINEAR else v * (MAX_LINEAR / sv)
                twist[3:] = w if sw <= MAX_ANGULAR else w * (MAX_ANGULAR / sw)
            if k % 20 == 0:
                trace.append(terms.tcp_position.round(4).tolist())
            cmd = ctrl.step_unchecked(q, dq, terms.tcp_position, terms.tcp_quaternion,
                                      terms.jacobian, terms.mass_inverse, terms.nonlinear,
                                      terms.gravity, twist, None)
            sim.command_torque(cmd.torque)
            sim.step()
            if k % 10 == 0:
                grasp.update()
                contacts.update(t)
            if monitor is not None and k % task.monitor_every == 0:
                monitor.update()
            if finished_at is not None and t >= finished_at + SETTLE_S:
                break
        hold_q = sim.read_state()[0]
        final_poses = poses_now()
        ok, why, final = task.judge(sim, layout, grasp, monitor)
        t_end = sim.time - t_start
    active = seq.active_segment if seq is not None else dmp.active
    n_done = len(segments) if finished_at is not None else active
    if finished_at is None:
        ok = False
        msg = (f"timeout in segment {active} (error {last_err[0] * 100:.1f} cm, "
               f"{np.rad2deg(last_err[1]):.1f} deg)")
        lim = _near_joint_limit(model, hold_q)
        if lim:
            msg += f"; joint limit (joints {lim})"
        tail = np.asarray(trace[-250:])  # the last 5 s at 50 Hz
        if len(tail) > 10:
            moved = float(np.sum(np.linalg.norm(np.diff(tail, axis=0), axis=1)))
            if moved > 0.10:
                msg += f"; circling the goal ({moved * 100:.0f} cm of path in the last 5 s)"
            elif moved < 0.01:
                msg += "; stalled"
        goal = segments[active].task.end_pose(final_poses)
        try:
            ik(model, goal, hold_q, n_random=6)
        except EmpError:
            msg += "; unreachable: no IK solution for the segment's goal within the joint limits"
        reasons.append(msg)
    if dmp is not None and getattr(dmp, "missed", None):
        reasons.append(f"missed target of segments {dmp.missed} (moved on after the rollout)")
    reasons += why
    ok = ok and not any(r.startswith("adaptation failed") for r in reasons)
    if not ok:  # diagnostics of a failure (contacts alone do not fail a trial)
        reasons += contacts.reasons()
    return TrialOutcome(
        task=task_name, cell=cell, method=method, trial=trial, seed=seed, success=bool(ok),
        reasons=reasons, time_s=round(float(t_end), 3), segments_done=int(n_done),
        n_segments=len(segments), layout=_round_layout(layout), final=final,
        grasps=[(e.kind, e.object, round(e.t, 3)) for e in grasp.events],
        adapt_s=round(adapt_s, 3), wall_s=round(time.perf_counter() - t_wall, 1),
        demo_source=demo_source, trace=trace)


def _round_layout(layout: dict) -> dict:
    return {k: np.round(np.asarray(v), 4).tolist() for k, v in layout.items()}


# ============================================================================ the table
def _job(args):
    task, cell, method, trial, seed, backend, demo_source = args
    from benchmarks.table2_tasks import get_task

    _, _, nominal = learned(task, 0, demo_source)
    s = trial_seed(seed, task, cell, trial)
    layout = get_task(task).layout(cell, np.random.default_rng(s), nominal)
    if backend == "ros":
        from benchmarks.table2_ros import run_trial_ros

        out = run_trial_ros(task, layout, method, seed=s, cell=cell, trial=trial,
                            demo_source=demo_source)
    else:
        out = run_trial(task, layout, method, seed=s, cell=cell, trial=trial,
                        demo_source=demo_source)
    return asdict(out)


TRACE_STORE_EVERY = 5  # keep every 5th 50 Hz trace sample (10 Hz) in *_traces.npz


def _trace_key(r: dict) -> str:
    return f"{r['task']}|{r['cell']}|{r['method']}|{r['trial']}"


def _update_traces(path: Path, rows: list[dict]) -> dict[str, NDArray[np.float64]]:
    """Merge this run's TCP traces (50 Hz, decimated to 10 Hz, float32) into ``path``
    (an ``.npz`` keyed ``task|cell|method|trial``) and return every trace on record: the
    plots then show the cells of earlier runs too (a run of one method or cell would
    otherwise redraw the task's figure with that method or cell alone)."""
    traces: dict[str, NDArray[np.float64]] = {}
    if path.is_file():
        try:
            with np.load(path) as z:
                traces = {k: np.asarray(z[k], dtype=float) for k in z.files}
        except (OSError, ValueError) as exc:  # unreadable: start afresh, say so
            print(f"[table2] ignoring unreadable {path.name}: {exc}", flush=True)
    for r in rows:
        tr = np.asarray(r.get("trace") or np.zeros((0, 3)), dtype=float).reshape(-1, 3)
        if len(tr):
            tr = np.vstack([tr[::TRACE_STORE_EVERY], tr[-1:]])
        traces[_trace_key(r)] = tr
    np.savez_compressed(path, **{k: v.astype(np.float32) for k, v in traces.items()})
    return traces


def _plot(path: Path, task: str, demo, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    cells = [c for c in CELLS if any(r["cell"] == c for r in rows)]
    fig, axes = plt.subplots(len(cells), len(methods) + 1,
                             figsize=(4.2 * (len(methods) + 1), 4.2 * len(cells)), squeeze=False)
    X = np.asarray(demo.positions)
    for i, c in enumerate(cells):
        ax = axes[i, 0]
        ax.plot(X[:, 1], X[:, 0], "k-", lw=1.2)
        ax.set_title(f"{task}: the demonstration")
        for j, m in enumerate(methods, start=1):
            ax = axes[i, j]
            sel = [r for r in rows if r["method"] == m and r["cell"] == c]
            for r in sel:
                tr = np.asarray(r["trace"])
                if len(tr):
                    ax.plot(tr[:, 1], tr[:, 0], lw=0.9,
                            color="tab:blue" if r["success"] else "tab:red")
                for name, p in r["layout"].items():
                    if not name.startswith("cube_") or task == "pick_and_place":
                        ax.plot(p[1], p[0], ".", color="grey", ms=4)
            n_ok = sum(r["success"] for r in sel)
            ax.set_title(f"{m} {c}: {n_ok}/{len(sel)} (blue ok, red failed)")
    for ax in axes.ravel():
        ax.set_xlabel("y [m]")
        ax.set_ylabel("x [m]")
        ax.invert_xaxis()
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    fig.suptitle(f"Table II in simulation, {task}: TCP paths, top view (grey: object positions)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _git_commit() -> str:
    """HEAD commit (and "+dirty") of the working tree the harness runs from, "" if unknown."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return head + ("+dirty" if dirty else "")


def format_table(table: dict) -> str:
    """The measured table beside the paper's OOD numbers (text)."""
    lines = [f"{'task':<16}{'cell':<5}" + "".join(f"{m:>12}" for m in METHODS)
             + f"{'paper EMP':>12}{'paper base':>12}"]
    for task, cells in table.items():
        for cell, methods in cells.items():
            row = f"{task:<16}{cell:<5}"
            for m in METHODS:
                v = methods.get(m)
                cell_txt = "-" if v is None else f"{v['success']}/{v['trials']}"
                row += f"{cell_txt:>12}"
            if cell == "OOD" and task in PAPER:
                row += f"{PAPER[task]['emp']:>9}/10{PAPER[task]['baseline']:>9}/10"
            lines.append(row)
    return "\n".join(lines)


def _camera_reports(out: Path, tasks) -> dict:
    """Record, extract and learn each task from the camera; print and write
    ``table2_camera_demos.json`` (:func:`benchmarks.table2_camera.camera_report`, against
    the script-derived learning)."""
    from benchmarks.table2_camera import camera_report

    reports = {}
    for task in tasks:
        t0 = time.perf_counter()
        c = _learned_camera(task, 0)[3]
        reports[task] = camera_report(c, learned(task, 0, "script")[0])
        reports[task]["wall_s"] = round(time.perf_counter() - t0, 1)
        r = reports[task]
        print(f"[camera demo {task}] tracked TCP {r['tracked_tcp_mm']} mm, demo {r['demo_mm']} mm, "
              f"{r['n_segments']} segments, keyposes "
              f"{[(x.get('keypose_mm'), x.get('keypose_deg')) for x in r['segments']]} (mm, deg)",
              flush=True)
    (out / "table2_camera_demos.json").write_text(json.dumps(reports, indent=1))
    return reports


def _duration(s: float) -> str:
    """``1h02m``, ``4m05s``, ``12s``."""
    s = max(0.0, float(s))
    h, rem = divmod(int(round(s)), 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")


class Progress:
    """One plain line per finished trial on stderr: ``i/N``, elapsed time and an ETA.

    The ETA is (elapsed / done) x (left), the mean wall time per finished trial so far (with
    parallel jobs, per trial of the pool). Plain lines, no carriage returns: they stay readable
    in logs and CI output.
    """

    def __init__(self, total: int, label: str = "table2", stream=None,
                 clock=time.perf_counter) -> None:
        self.total, self.label, self.done = int(total), label, 0
        self.stream = sys.stderr if stream is None else stream
        self._clock = clock
        self._t0 = clock()

    def line(self, what: str = "") -> str:
        """The progress line after ``self.done`` trials."""
        elapsed = self._clock() - self._t0
        left = self.total - self.done
        eta = elapsed / self.done * left if self.done else float("nan")
        pct = 100.0 * self.done / self.total if self.total else 100.0
        eta_s = "?" if eta != eta else _duration(eta)
        return (f"[{self.label} {self.done}/{self.total} {pct:3.0f}%] elapsed "
                f"{_duration(elapsed)}, ETA {eta_s}" + (f" -- {what}" if what else ""))

    def step(self, what: str = "") -> None:
        """Count one finished trial and print the line."""
        self.done += 1
        print(self.line(what), file=self.stream, flush=True)


def main(argv: list[str] | None = None) -> int:
    from benchmarks.table2_tasks import OOD_RANGES, TASKS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--cells", nargs="+", default=list(CELLS), choices=list(CELLS))
    ap.add_argument("--quick", action="store_true", help="1 trial per cell (CI smoke)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--backend", choices=("inproc", "ros"), default="inproc")
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--demo-source", choices=DEMO_SOURCES, default="script",
                    help="script: the scripted TCP trajectory taken directly; camera: the same "
                         "script recorded through the simulated camera and the tag tracker "
                         "(writes table2_camera* / table2_ros_camera*)")
    args = ap.parse_args(argv)
    trials = 1 if args.quick else args.trials
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    jobs = [(task, cell, m, i, args.seed, args.backend, args.demo_source)
            for task in args.tasks for cell in args.cells for m in args.methods
            for i in range(trials)]
    if args.backend == "ros":
        args.jobs = 1  # the ROS graph uses both cores on its own
    rows: list[dict] = []
    print(f"[table2] {len(jobs)} trials ({len(args.tasks)} tasks x {len(args.cells)} cells x "
          f"{len(args.methods)} methods x {trials}), {args.jobs} job(s)", file=sys.stderr,
          flush=True)

    def report(r):
        rows.append(r)
        progress.step(f"{r['task']} {r['cell']} {r['method']} #{r['trial']} "
                      f"{'ok' if r['success'] else 'FAIL'}")
        print(f"[{r['task']} {r['cell']} {r['method']} #{r['trial']}] "
              f"{'ok' if r['success'] else 'FAIL'} t={r['time_s']} s wall={r['wall_s']} s "
              f"segments {r['segments_done']}/{r['n_segments']} {'; '.join(r['reasons'])}",
              flush=True)

    if args.demo_source == "camera":
        _camera_reports(out, args.tasks)  # records + learns once; forked workers inherit it
    # after the camera recording: the ETA counts trials only
    progress = Progress(len(jobs), label="table2" if args.backend == "inproc" else "table2 ros")
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for r in pool.map(_job, jobs):
                report(r)
    else:
        for j in jobs:
            report(_job(j))
    table: dict = {}
    for r in rows:
        cell = table.setdefault(r["task"], {}).setdefault(r["cell"], {})
        c = cell.setdefault(r["method"], {"success": 0, "trials": 0})
        c["trials"] += 1
        c["success"] += int(r["success"])
    stem = "table2" if args.backend == "inproc" else "table2_ros"
    if args.demo_source == "camera":
        stem += "_camera"
    path = out / f"{stem}.json"
    if path.is_file() and not args.quick:  # merge with cells run before
        old = json.loads(path.read_text())
        for task, cells in table.items():
            for cell, methods in cells.items():
                old.setdefault(task, {}).setdefault(cell, {}).update(methods)
        table = old
    if not args.quick or not path.is_file():
        path.write_text(json.dumps(table, indent=2, sort_keys=True))
    trials_path = out / (f"{stem}_trials_quick.json" if args.quick else f"{stem}_trials.json")
    meta = {"seed": args.seed, "backend": args.backend, "demo_source": args.demo_source,
            "ood_ranges": OOD_RANGES,
            "wall_s": round(time.perf_counter() - t0, 1), "commit": _git_commit(),
            "tasks_run": args.tasks, "methods_run": args.methods, "cells_run": args.cells}
    new_rows = [{k: v for k, v in r.items() if k != "trace"} for r in rows]
    if trials_path.is_file() and not args.quick:  # keep the trials of the cells not rerun
        done = {(r["task"], r["cell"], r["method"]) for r in new_rows}
        old_rows = [r for r in json.loads(trials_path.read_text()).get("trials", [])
                    if (r["task"], r["cell"], r["method"]) not in done]
        new_rows = old_rows + new_rows
    trials_path.write_text(json.dumps({"meta": meta, "trials": new_rows}, indent=1))
    if not args.quick:
        traces = _update_traces(out / f"{stem}_traces.npz", rows)
        for task in args.tasks:
            # every trial on record for the task (earlier runs' cells too), with its trace
            plot_rows = [dict(r, trace=traces.get(_trace_key(r), np.zeros((0, 3))))
                         for r in new_rows if r["task"] == task]
            _plot(out / f"{stem}_{task}.png", task, learned(task, 0, args.demo_source)[1],
                  plot_rows)
    print(format_table(table))
    print(f"wall {meta['wall_s']} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

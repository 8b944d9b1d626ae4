"""One Table II trial in-process: the classes the nodes run, in one loop.

:class:`sim.robot.FrankaSim` (1 kHz, DIRECT), the controller node's passive DS impedance law
(default gains over :data:`~benchmarks.table2.common.CONTROLLER_PARAMETERS`, pinocchio terms),
the policy node's loop at 200 Hz (:class:`~emp_core.tasks.sequencer.TaskSequencer`, 1 cm /
5 deg, 0.5 s dwell after gripper events, twist saturated at 0.25 m/s / 1 rad/s), re-adaptation
to the ground-truth object poses at every activation; :class:`sim.grasp.RigidGrasp` grasps.
Methods: ``emp`` (:class:`~emp_core.adapt.elastic.ElasticMotionPolicy` per segment),
``baseline`` (:class:`~emp_core.adapt.baseline.RigidObjectCentricPolicy`: the nominal policy
rigidly transformed by the end object's pose change, as in the paper), ``dmp``
(:mod:`benchmarks.table2.dmp`).

The simulator judges success after the task finished (or timed out) and ``SETTLE_S`` of
settling; failure reasons: timeout in a segment (with the remaining error), adaptation
failed, collision (book against the rack before insertion), wrong entry, object not where it
should be, never grasped, joint limit (a joint within 1 deg of its limit while the task timed
out = unreachable).

:func:`learned` is the policy every trial of a process uses (learned once per task, demo
source and seed).
"""

from __future__ import annotations

import time
from functools import lru_cache

import numpy as np

from benchmarks.table2.camera import learn_from_camera
from benchmarks.table2.common import (
    CONTROLLER_PARAMETERS,
    DEMO_SOURCES,
    DWELL_S,
    HOLD_START_S,
    JOINT_LIMIT_MARGIN,
    MAX_ANGULAR,
    MAX_LINEAR,
    ORI_TOL,
    POLICY_DECIMATION,
    POS_TOL,
    SETTLE_S,
    TrialOutcome,
    ik,
    load_task_scene,
    round_layout,
)
from benchmarks.table2.dmp import DmpSequence
from benchmarks.table2.tasks import get_task

__all__ = ["learned", "learned_camera", "run_trial"]


@lru_cache(maxsize=8)
def learned(task: str, seed: int = 0, demo_source: str = "script"):
    """(segments, demo, nominal layout) of a task (cached per process).

    ``demo_source``: ``"script"`` (the scripted TCP trajectory taken directly) or
    ``"camera"`` (the same script recorded through the simulated camera and the tag
    tracker, :mod:`benchmarks.table2.camera`; ``nominal`` stays the scene's layout).
    """
    if demo_source == "camera":
        return learned_camera(task, seed)[:3]
    if demo_source != "script":
        raise ValueError(f"demo_source: expected one of {DEMO_SOURCES}, got {demo_source!r}")
    return get_task(task).learn(seed)


@lru_cache(maxsize=4)
def learned_camera(task: str, seed: int = 0):
    """(segments, demo, nominal, CameraLearned) of the camera-recorded demonstration (cached)."""
    c = learn_from_camera(task, seed=seed)
    return c.segments, c.demo, c.nominal, c


def _near_joint_limit(model, q) -> list[int]:
    lo = np.asarray(model.q_lower) + JOINT_LIMIT_MARGIN
    hi = np.asarray(model.q_upper) - JOINT_LIMIT_MARGIN
    return [int(i) + 1 for i in np.flatnonzero((q < lo) | (q > hi))]


def run_trial(task_name: str, layout: dict, method: str, *, seed: int = 0, cell: str = "",
              trial: int = 0, demo_source: str = "script") -> TrialOutcome:
    """One closed-loop execution of ``task_name`` in ``layout`` with ``method`` (in-process),
    learned from the demonstration of ``demo_source`` (:func:`learned`)."""
    from emp_core.control.impedance import PassiveDsImpedance
    from emp_core.exceptions import EmpError
    from emp_core.geometry.poses import compose_poses
    from emp_core.geometry.symmetry import canonical_poses
    from emp_core.robot.fr3 import Q_HOME
    from emp_core.robot.model import RobotModel
    from emp_core.tasks.sequencer import TaskSequencer
    from emp_core.tasks.taskfile import TaskBundle
    from emp_ros.controller_node import gains_from_parameters
    from sim.grasp import RigidGrasp
    from sim.judges import RobotContactLog
    from sim.robot import FrankaSim

    t_wall = time.perf_counter()
    task = get_task(task_name)
    segments, demo, nominal = learned(task_name, 0, demo_source)
    symmetries = TaskBundle(tuple(segments)).symmetries
    # pinocchio's terms, as this trial's results on record were made with (the compiled terms
    # differ at ~1e-14, and a pouring's contacts amplify that: the cube_pouring ID trial of
    # tests/test_table2.py lands 6 of 8 cubes with them, 8 of 8 with pinocchio's)
    model = RobotModel(compiled=False)
    ctrl = PassiveDsImpedance(gains_from_parameters(CONTROLLER_PARAMETERS))
    reasons: list[str] = []
    q0 = np.asarray(Q_HOME, dtype=float)
    if task.start_in_hand:
        # the TCP at the demonstrated start keypose in the cup's frame
        from emp_core.geometry.poses import relative_pose

        held = task.graspable[0]
        start = compose_poses(layout[held], relative_pose(np.asarray(demo.poses[0]), nominal[held]))
        try:
            q0 = ik(model, start, q0)
        except EmpError as exc:
            return TrialOutcome(task_name, cell, method, trial, seed, False,
                                [f"unreachable start: {exc}"], 0.0, 0, len(segments),
                                round_layout(layout), demo_source=demo_source)
    seq = dmp = None
    if method == "dmp":
        dmp = DmpSequence(segments)
    else:
        seq = TaskSequencer([s.make_adapter(method) for s in segments], segments,
                            position_tol=POS_TOL, orientation_tol=ORI_TOL, dwell_s=DWELL_S)
    twist = np.zeros(6)
    trace = []
    adapt_s = 0.0
    with FrankaSim(load_task_scene(task.scene), q_init=q0) as sim:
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
            return canonical_poses(raw, nominal, symmetries)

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
        n_segments=len(segments), layout=round_layout(layout), final=final,
        grasps=[(e.kind, e.object, round(e.t, 3)) for e in grasp.events],
        adapt_s=round(adapt_s, 3), wall_s=round(time.perf_counter() - t_wall, 1),
        demo_source=demo_source, trace=trace)

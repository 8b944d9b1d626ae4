"""Pick and place of two cubes into a box from ONE demonstration (issue 7, the paper's OOD case).

Scene ``config/scenes/pick_and_place.yaml``: two 4 cm cubes (``cube_a``, ``cube_b``, 50 g)
and a static open box (inner 0.20 x 0.14 m, walls 5 cm) on a table. In the nominal
(demonstration) layout both cubes are on the robot's right and the box is to the side of
both (+y).

Demonstration (ONE, scripted, :func:`scripted_demo`): human-like legs, each one path of
a straight vertical 5 cm lift off the grasp / place point, a cubic Bezier (leaving
upwards, arriving vertically) into a point 6 cm above the next grasp / place point, a
straight vertical 6 cm descent, the whole leg traversed with one minimum-jerk speed
profile (no stop at the via points), the yaw turning on its own minimum-jerk profile, with
a smooth 1 mm wobble and 0.1 mm white noise: start (the robot's home pose) -> grasp
``cube_a`` [close] -> place it at spot 1 of the box [open] -> grasp ``cube_b`` [close] ->
place it at spot 2 [open] -> retreat 12 cm up. The gripper stops 0.6 s at every grasp /
place (the event in the middle of the stop). The demonstrated grasps are top-down, aligned
with the cube's yaw; the places are aligned with the box (spots at -/+ 4.5 cm along the
box's x axis).

Learning: :func:`emp_core.tasks.multistep.learn_multistep_task` (gripper cuts + UVD inside,
one certified SE(3) policy per segment, relevant object per segment) with the nominal object
poses of the scene. It finds 6 segments: grasp ``cube_a`` [close] -> place in box [open] ->
lift (UVD cut: the 5 cm lift heads away from ``cube_b``'s lower grasp height; box frame) ->
grasp ``cube_b`` [close] -> place in box [open] -> retreat (box frame).

Test time (:func:`ood_layout`): the box is placed BETWEEN the cubes: ``cube_a`` at
(0.45, -0.24) m, ``cube_b`` at (0.50, +0.24) m, box at (0.50, 0.0) m, each position
perturbed uniformly by +-3 cm (cubes) / +-2 cm (box) in x and y, yaws uniform within
+-20 deg (cubes) and +-15 deg (box) of their nominal yaws (30, 20, -15 deg). The ID
trial uses the nominal layout.

Execution, in-process like :mod:`benchmarks.obstacle_avoidance`: :class:`sim.robot.FrankaSim`
at 1 kHz (DIRECT), the controller node's passive DS impedance law
(:class:`emp_core.control.impedance.PassiveDsImpedance`, default gains, pinocchio terms), the
policy node's loop at 200 Hz: :class:`emp_core.tasks.sequencer.TaskSequencer` (one-hot activation,
1 cm / 5 deg, 0.5 s dwell after gripper events), twist saturated at 0.25 m/s / 1 rad/s,
the gripper commanded with the segment's ``gripper_after`` width when a segment completes.
The sequencer adapts all segments to the ground-truth object poses before the start and
re-adapts the remaining ones at every activation (as the policy node does on
``/objects/*/pose``). Methods: ``emp`` (elastic, :class:`~emp_core.adapt.elastic.ElasticMotionPolicy`)
and ``baseline`` (rigid object-centric, :class:`~emp_core.adapt.baseline.RigidObjectCentricPolicy`).
Grasping: :class:`sim.grasp.RigidGrasp` (a suction-like rigid grasp triggered by a
closing gripper around the object; see that module).

Success (judged by the simulator after the task finished and 1.5 s of settling): both cubes
at rest (< 1 cm/s) with their centres inside the box's inner footprint, below the wall tops,
and not held. Failure reasons: ``timeout in segment k``, ``adaptation failed``, ``<cube> not
in the box`` (where it ended up), ``<cube> never grasped``.

Run: ``python -m benchmarks.pick_and_place [--trials 10] [--methods emp baseline] [--seed 0]``;
writes ``benchmarks/results/pick_and_place.json`` and ``pick_and_place_paths.png``.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from benchmarks.table2.common import tcp_down, yaw_of, yaw_quat

CUBES = ("cube_a", "cube_b")
#: the cubes' symmetry group, recorded in the learned task (a cube tipped onto another face is
#: grasped top-down as the demonstration did)
SYMMETRIES = {name: "cube" for name in CUBES}
BOX = "box"
BOX_INNER = (0.20, 0.14)  # [m] inner footprint (x, y) in the box frame
BOX_WALL_TOP = 0.05  # [m] above the box frame
SPOTS = ((-0.045, 0.0, 0.04), (0.045, 0.0, 0.04))  # [m] TCP place points in the box frame
# (cube centre 1.4 cm above its resting height: room for a 1 cm grasp offset)
GRASP_Z = 0.0  # [m] TCP at the cube centre (cube frame)
LIFT_H = 0.05  # [m] straight vertical lift off a grasp / place point
ARC_LIFT_H = 0.08  # [m] Bezier control point above the end of the lift
DESCENT_H = 0.06  # [m] final straight vertical descent onto a grasp / place point
ARC_H = 0.07  # [m] control point above the descent start
POS_TOL = 0.01  # [m] sequencer activation tolerance
ORI_TOL = float(np.deg2rad(5.0))
DWELL_S = 0.5
POLICY_DECIMATION = 5  # 1 kHz physics / 200 Hz policy
MAX_LINEAR = 0.25  # [m/s]
MAX_ANGULAR = 1.0  # [rad/s]
T_MAX = 45.0  # [s] simulated, per trial
SETTLE_S = 1.5  # [s] after the task finished
REST_SPEED = 0.01  # [m/s]
YAW_RANGE_DEG = {"cube_a": 20.0, "cube_b": 20.0, BOX: 15.0}  # test-time yaw +- around nominal
_DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # TCP z pointing down (x, y, z, w)


def load_pick_and_place_scene():
    from sim.scene import load_scene, resolve_scene_path

    return load_scene(resolve_scene_path("pick_and_place"))


def nominal_layout(scene) -> dict[str, NDArray[np.float64]]:
    """name -> (7,) object pose of the scene file (the demonstration layout)."""
    return {o.name: np.asarray(o.pose, dtype=float).copy() for o in scene.objects}


def ood_layout(rng: np.random.Generator, nominal=None) -> dict[str, NDArray[np.float64]]:
    """A randomised test layout with the box BETWEEN the cubes (module docstring).

    Yaws are drawn around the nominal (scene file) yaws: ``YAW_RANGE_DEG``.
    """
    nominal = nominal if nominal is not None else nominal_layout(load_pick_and_place_scene())

    def pose(name, x, y, dxy, z):
        p = np.array([x, y, z]) + np.r_[rng.uniform(-dxy, dxy, 2), 0.0]
        yaw = yaw_of(nominal[name][3:]) + np.deg2rad(rng.uniform(-1.0, 1.0) * YAW_RANGE_DEG[name])
        return np.concatenate([p, yaw_quat(yaw)])

    return {
        "cube_a": pose("cube_a", 0.45, -0.24, 0.03, 0.02),
        "cube_b": pose("cube_b", 0.50, 0.24, 0.03, 0.02),
        BOX: pose(BOX, 0.50, 0.0, 0.02, 0.0),
    }


def grasp_pose(cube_pose) -> NDArray[np.float64]:
    from emp_core.geometry.poses import compose_poses

    return compose_poses(cube_pose, tcp_down([0.0, 0.0, GRASP_Z], 0.0))


def place_pose(box_pose, spot: int) -> NDArray[np.float64]:
    from emp_core.geometry.poses import compose_poses

    return compose_poses(box_pose, tcp_down(SPOTS[spot], 0.0))


def _leg(p0, p1, yaw0, yaw1, t_move, dt, lift, descent):
    """Positions (n, 3) and yaws (n,) of one leg, minimum-jerk along its arc length.

    Path: straight up ``lift`` [m] from ``p0``, a cubic Bezier (leaving upwards, arriving
    vertically) to the point ``descent`` [m] above ``p1``, then straight down to ``p1``.
    """
    from emp_core.data.synthetic import along_polyline, bezier, minimum_jerk

    up = np.array([0.0, 0.0, 1.0])
    above = p1 + descent * up
    arc_h = ARC_H if descent > 0.0 else 0.0
    top = p0 + lift * up
    lift_h = ARC_LIFT_H if lift > 0.0 else 0.0
    ctrl = np.stack([top, top + lift_h * up, above + arc_h * up, above])
    dense = bezier(ctrl, np.linspace(0.0, 1.0, 2001))
    if lift > 0.0:
        dense = np.vstack([p0 + np.linspace(0.0, 1.0, 101)[:-1, None] * (top - p0), dense])
    if descent > 0.0:
        dense = np.vstack([dense, above + np.linspace(0.0, 1.0, 101)[1:, None] * (p1 - above)])
    length = float(np.sum(np.linalg.norm(np.diff(dense, axis=0), axis=1)))
    n = int(round(t_move / dt))
    tau = np.arange(1, n + 1) / n
    x = along_polyline(dense, minimum_jerk(tau) * length)
    yaw = yaw0 + minimum_jerk(np.clip(tau / 0.8, 0.0, 1.0)) * (yaw1 - yaw0)  # done before set-down
    return x, yaw


def scripted_demo(objects, start_pose, *, dt: float = 0.01, seed: int = 0, wobble: float = 1e-3,
                  noise: float = 1e-4):
    """ONE human-like pick-and-place demonstration (module docstring), base frame.

    Parameters
    ----------
    objects : mapping name -> (7,)
        Object poses of the demonstration layout (``cube_a``, ``cube_b``, ``box``).
    start_pose : (7,)
        TCP start pose (the robot's home pose), pointing down.
    dt : [s] sample period; seed : noise seed; wobble, noise : [m] amplitudes.

    Returns
    -------
    Demonstration
        With the gripper signal (True = closed).
    """
    from emp_core.data.demonstration import Demonstration
    from emp_core.geometry.rotations import (
        make_sign_continuous,
        quat_multiply,
        quaternion_from_rotvec,
    )

    rng = np.random.default_rng(seed)
    start = np.asarray(start_pose, dtype=float)
    targets = [  # (TCP pose, move [s], stop [s], event in the middle of the stop)
        (grasp_pose(objects["cube_a"]), 2.6, 0.6, "close"),
        (place_pose(objects[BOX], 0), 3.0, 0.6, "open"),
        (grasp_pose(objects["cube_b"]), 2.6, 0.6, "close"),
        (place_pose(objects[BOX], 1), 3.0, 0.6, "open"),
    ]
    retreat = place_pose(objects[BOX], 1)
    retreat[2] += 0.12
    targets.append((retreat, 1.0, 0.3, None))
    hold0 = 0.3
    xs = [np.tile(start[:3], (int(round(hold0 / dt)), 1))]
    yaw0 = yaw_of(quat_multiply(start[3:], [-1.0, 0.0, 0.0, 0.0]))  # start = yaw * DOWN
    yaws = [np.full(len(xs[0]), yaw0)]
    closed = [np.zeros(len(xs[0]), dtype=bool)]
    state, p0 = False, start[:3]
    for k, (goal, t_move, stop, event) in enumerate(targets):
        yaw1 = yaw_of(quat_multiply(goal[3:], [-1.0, 0.0, 0.0, 0.0]))
        yaw1 = yaw0 + (yaw1 - yaw0 + np.pi) % (2 * np.pi) - np.pi
        lift = 0.0 if k == 0 or event is None else LIFT_H
        descent = DESCENT_H if event is not None else 0.0
        x, yaw = _leg(p0, goal[:3], yaw0, yaw1, t_move, dt, lift, descent)
        n_stop = int(round(stop / dt))
        xs += [x, np.tile(goal[:3], (n_stop, 1))]
        yaws += [yaw, np.full(n_stop, yaw1)]
        g = np.full(len(x) + n_stop, state)
        if event is not None:
            state = event == "close"
            g[len(x) + n_stop // 2 :] = state
        closed.append(g)
        p0, yaw0 = goal[:3], yaw1
    x = np.concatenate(xs)
    yaw = np.concatenate(yaws)
    n = len(x)
    t = np.arange(n) * dt
    # wobble that vanishes at the stops (scaled by the normalised speed)
    speed = np.linalg.norm(np.gradient(x, dt, axis=0), axis=1)
    env = speed / max(float(speed.max()), 1e-9)
    freq, phase = rng.uniform(0.5, 1.2, 3), rng.uniform(0, 2 * np.pi, 3)
    x = x + wobble * env[:, None] * np.sin(2 * np.pi * freq * t[:, None] + phase)
    x = x + noise * rng.standard_normal(x.shape)
    rv = yaw[:, None] * np.array([0.0, 0.0, 1.0]) + np.deg2rad(0.1) * rng.standard_normal((n, 3))
    q = make_sign_continuous(quat_multiply(quaternion_from_rotvec(rv), _DOWN))
    return Demonstration(t=t, positions=x, quaternions=q, gripper=np.concatenate(closed),
                         name="scripted/pick_and_place")


def learn(scene=None, *, seed: int = 0):
    """(segments, demo, nominal objects, start pose): ONE demo -> a multi-step task."""
    from emp_core.robot.fr3 import Q_HOME
    from emp_core.robot.model import RobotModel
    from emp_core.tasks.multistep import learn_multistep_task

    scene = scene if scene is not None else load_pick_and_place_scene()
    objects = nominal_layout(scene)
    terms = RobotModel().terms_unchecked(np.asarray(Q_HOME, dtype=float), np.zeros(7))
    start = np.concatenate([terms.tcp_position, terms.tcp_quaternion])
    demo = scripted_demo(objects, start, seed=seed)
    segments = learn_multistep_task(demo, objects, seed=seed, symmetries=SYMMETRIES)
    return segments, demo, objects, start


@dataclass
class TrialResult:
    success: bool
    reason: str
    t_end: float
    segments_done: int
    final: dict = field(default_factory=dict)  # cube -> pose in the box frame (7,)
    grasps: list = field(default_factory=list)
    trace: NDArray[np.float64] | None = None  # (n, 3) TCP positions at 50 Hz
    adapt_s: float = 0.0


def in_box(obj_pose, box_pose) -> bool:
    """True when the object's centre is inside the box's inner footprint, below the wall tops."""
    from emp_core.geometry.poses import relative_pose

    rel = relative_pose(obj_pose, box_pose)
    return bool(abs(rel[0]) < BOX_INNER[0] / 2 and abs(rel[1]) < BOX_INNER[1] / 2
                and 0.0 < rel[2] < BOX_WALL_TOP)


def run_trial(segments, layout, method: str, scene=None, *, t_max: float = T_MAX) -> TrialResult:
    """One closed-loop execution of the multi-step task in ``layout`` (module docstring)."""
    from emp_core.control.impedance import PassiveDsImpedance
    from emp_core.geometry.poses import relative_pose
    from emp_core.robot.model import RobotModel
    from emp_core.tasks.sequencer import TaskSequencer
    from emp_ros.controller_node import gains_from_parameters
    from sim.grasp import RigidGrasp
    from sim.robot import FrankaSim

    scene = scene if scene is not None else load_pick_and_place_scene()
    model = RobotModel()
    ctrl = PassiveDsImpedance(gains_from_parameters({}))
    seq = TaskSequencer([s.make_adapter(method) for s in segments], segments,
                        position_tol=POS_TOL, orientation_tol=ORI_TOL, dwell_s=DWELL_S)
    twist = np.zeros(6)
    trace = []
    adapt_s = 0.0
    reason = ""
    with FrankaSim(scene) as sim:
        for name, pose in layout.items():
            sim.set_object_pose(name, pose)
        grasp = RigidGrasp(sim, CUBES)

        def adapt(robot_pose):
            t0 = time.perf_counter()
            poses = {n: sim.object_pose(n) for n in layout}
            res = seq.adapt(poses, robot_pose=robot_pose)
            return res, time.perf_counter() - t0

        q, dq, _ = sim.read_state()
        terms = model.terms_unchecked(q, dq)
        start = np.concatenate([terms.tcp_position, terms.tcp_quaternion])
        res, dt_a = adapt(start)
        adapt_s += dt_a
        if not res.report.ok:
            reason = f"adaptation failed: {res.report.reason}"
        n_steps = int(round(t_max / sim.dt))
        finished_at = None
        last_err = (np.nan, np.nan)
        for k in range(n_steps):
            q, dq, _ = sim.read_state()
            terms = model.terms_unchecked(q, dq)
            if k % POLICY_DECIMATION == 0:
                pose = np.concatenate([terms.tcp_position, terms.tcp_quaternion])
                step = seq.step_impl(pose, k * sim.dt)
                last_err = (step.position_error, step.orientation_error)
                for e in step.events:
                    sim.set_gripper_width(float(e.width))
                if step.switched and not step.finished and not seq.waiting:
                    res, dt_a = adapt(seq.activation_pose)
                    adapt_s += dt_a
                    if not res.report.ok and not reason:
                        reason = f"adaptation failed: {res.report.reason}"
                if seq.finished and finished_at is None:
                    finished_at = k * sim.dt
                v, w = seq.current_policy._velocity(pose)
                sv, sw = np.linalg.norm(v), np.linalg.norm(w)
                twist[:3] = v if sv <= MAX_LINEAR else v * (MAX_LINEAR / sv)
                twist[3:] = w if sw <= MAX_ANGULAR else w * (MAX_ANGULAR / sw)
            if k % 20 == 0:
                trace.append(terms.tcp_position.copy())
            cmd = ctrl.step_unchecked(q, dq, terms.tcp_position, terms.tcp_quaternion,
                                      terms.jacobian, terms.mass_inverse, terms.nonlinear,
                                      terms.gravity, twist, None)
            sim.command_torque(cmd.torque)
            sim.step()
            if k % 10 == 0:
                grasp.update()
            if finished_at is not None and k * sim.dt >= finished_at + SETTLE_S:
                break
        t_end = sim.time
        box = sim.object_pose(BOX)
        final, ok_all, why = {}, True, []
        grasped = {e.object for e in grasp.events if e.kind == "attach"}
        for c in CUBES:
            p = sim.object_pose(c)
            lin, _ = sim._pb.getBaseVelocity(sim._object_id(c), physicsClientId=sim.client)
            final[c] = relative_pose(p, box).round(4).tolist()
            inside = in_box(p, box) and np.linalg.norm(lin) < REST_SPEED and grasp.held != c
            if not inside:
                ok_all = False
                if c not in grasped:
                    why.append(f"{c} never grasped")
                else:
                    where = "held" if grasp.held == c else f"at {np.round(p[:3], 3).tolist()}"
                    why.append(f"{c} not in the box ({where})")
    if finished_at is None:
        ok_all = False
        why.insert(0, f"timeout in segment {seq.active_segment} (error {last_err[0] * 100:.1f} cm, "
                      f"{np.rad2deg(last_err[1]):.1f} deg)")
    if reason:
        why.insert(0, reason)
    return TrialResult(
        success=ok_all,
        reason="; ".join(why),
        t_end=round(t_end, 3),
        segments_done=seq.n_segments if seq.finished else seq.active_segment,
        final=final,
        grasps=[(e.kind, e.object, round(e.t, 3)) for e in grasp.events],
        trace=np.asarray(trace),
        adapt_s=adapt_s,
    )


def _plot(path: Path, demo, layouts, results_by_method, nominal):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from emp_core.geometry.poses import compose_poses

    methods = list(results_by_method)
    fig, axes = plt.subplots(1, len(methods) + 1, figsize=(5.2 * (len(methods) + 1), 5.4))
    axes = np.atleast_1d(axes)

    def draw_layout(ax, lay, alpha):
        hx, hy = BOX_INNER[0] / 2, BOX_INNER[1] / 2
        corners = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0], [-hx, -hy, 0]])
        c = np.array([compose_poses(lay[BOX], np.r_[p, 0, 0, 0, 1])[:3] for p in corners])
        ax.plot(c[:, 1], c[:, 0], color="saddlebrown", alpha=alpha, lw=1)
        for name, col in zip(CUBES, ("tab:red", "tab:green"), strict=True):
            ax.plot(lay[name][1], lay[name][0], "s", color=col, alpha=alpha, ms=5)

    ax = axes[0]
    X = np.asarray(demo.positions)
    ax.plot(X[:, 1], X[:, 0], "k-", lw=1.2, label="demonstration")
    draw_layout(ax, nominal, 1.0)
    ax.set_title("demonstration (nominal layout)")
    for ax, m in zip(axes[1:], methods, strict=True):
        rows = results_by_method[m]
        for lay, r in zip(layouts, rows, strict=True):
            draw_layout(ax, lay, 0.35)
            ax.plot(r.trace[:, 1], r.trace[:, 0], "-", lw=0.9,
                    color="tab:blue" if r.success else "tab:red")
        n_ok = sum(r.success for r in rows)
        ax.set_title(f"{m}: {n_ok}/{len(rows)} OOD successes (blue ok, red failed)")
    for ax in axes:
        ax.set_xlabel("y [m]")
        ax.set_ylabel("x [m]")
        ax.invert_xaxis()
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("pick and place: TCP paths, top view (box between the cubes at test time)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--methods", nargs="+", default=["emp", "baseline"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scene = load_pick_and_place_scene()
    segments, demo, nominal, _ = learn(scene, seed=args.seed)
    desc = [f"{s.task.end.object}" + ("" if s.gripper_after is None else f" [{s.gripper_after}]")
            for s in segments]
    print(f"learned {len(segments)} segments: {', '.join(desc)} ({time.perf_counter() - t0:.1f} s)")
    rng = np.random.default_rng(args.seed)
    layouts = [ood_layout(rng, nominal) for _ in range(args.trials)]
    summary: dict = {
        "trials": args.trials,
        "seed": args.seed,
        "segments": desc,
        "demo_duration_s": round(float(demo.t[-1]), 2),
        "layout": {
            "nominal": {k: np.round(v, 4).tolist() for k, v in nominal.items()},
            "ood": "cube_a (0.45, -0.24) +-3 cm, cube_b (0.50, 0.24) +-3 cm, yaw nominal +-20 deg; "
                   "box (0.50, 0.0) +-2 cm, yaw nominal +-15 deg",
        },
        "methods": {},
    }
    results_by_method = {}
    for m in args.methods:
        nom = run_trial(segments, nominal, m, scene)
        print(f"[{m}] nominal: success={nom.success} t={nom.t_end} s {nom.reason}")
        rows = []
        for i, lay in enumerate(layouts):
            r = run_trial(segments, lay, m, scene)
            rows.append(r)
            print(f"[{m}] OOD trial {i}: success={r.success} t={r.t_end} s "
                  f"segments={r.segments_done}/{len(segments)} adapt={r.adapt_s:.2f} s {r.reason}")
        results_by_method[m] = rows
        n_ok = sum(r.success for r in rows)
        summary["methods"][m] = {
            "nominal_success": nom.success,
            "nominal_reason": nom.reason,
            "nominal_time_s": nom.t_end,
            "ood_successes": n_ok,
            "ood_success_rate": n_ok / max(args.trials, 1),
            "rows": [
                {
                    "trial": i,
                    "layout": {k: np.round(v, 4).tolist() for k, v in lay.items()},
                    "success": r.success,
                    "reason": r.reason,
                    "time_s": r.t_end,
                    "segments_done": r.segments_done,
                    "grasps": r.grasps,
                    "final_in_box_frame": r.final,
                    "adapt_wall_s": round(r.adapt_s, 3),
                }
                for i, (lay, r) in enumerate(zip(layouts, rows, strict=True))
            ],
        }
        print(f"[{m}] OOD success rate {n_ok}/{args.trials}")
    summary["wall_s"] = round(time.perf_counter() - t0, 1)
    (out / "pick_and_place.json").write_text(json.dumps(summary, indent=2))
    _plot(out / "pick_and_place_paths.png", demo, layouts, results_by_method, nominal)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""``python -m benchmarks.table2 --live``: Table II with the camera in the loop, moving objects
and a push on the arm (issue 15).

One trial (:func:`run_trial_live`) runs the real nodes, each in its own process but the sim
(own ``ROS_DOMAIN_ID``, ``FASTDDS_BUILTIN_TRANSPORTS=SHM``):

* :class:`sim.sim_node.SimNode` IN this process (lockstep, 1 kHz physics, control decimation 2,
  paced at most at real time) in the task's LIVE scene (``config/scenes/table2_*_live.yaml``:
  the tagged Table II objects, a 640x480 camera placed for the robot's hand, no demonstration
  gripper); its own camera is off: the harness renders the scene camera
  (:class:`benchmarks.table2.live_camera.LiveCamera`: the arm's collision meshes, windows
  around the objects) at 30 frames per second of simulated time, inline after the lockstep
  advance the frame shows (no frame is ever skipped, each is stamped with the simulated time of
  the state it shows; lockstep runs as slowly as rendering needs -- the real-time factor
  reached is measured and reported), and publishes it as the sim node would;
* ``emp_ros.tracker_node`` (``config/tags_table2.yaml``, the camera's scene pose as a fixed
  extrinsic, the gates of :data:`benchmarks.table2.camera.TRACKER_PARAMETERS`) publishes
  ``/objects/<name>/pose`` from the images: the policy node reads ONLY these (nothing
  publishes ground truth on them);
* ``emp_ros.controller_node`` and ``emp_ros.policy_node`` (``method`` emp or baseline) as in
  :mod:`benchmarks.table2.ros`.

During the trial the harness moves one object per task kinematically and pushes the arm once
(:mod:`benchmarks.table2.live_scenario`: ranges, triggers, seeds); layouts are drawn from each
task's ID distribution. The policy node assumes the nominal (demonstration) pose of an object
until the tracker has published it once (``assume_nominal_objects``: pouring starts with the
cup in the hand, which hides all but one of its tags -- a single tag's pose is ambiguous and
the tracker refuses it -- and the cup matters only for the last segment, after it is set
down, where it is seen; while it is in the hand the policy node freezes it, ``held_at_start``).
Occlusions: a tag hidden
by the arm or by the held object makes the tracker publish nothing for that body (its
``<name>_state`` on ``/emp/status`` says ``not_visible`` / ``rejected``); the policy node HOLDS
the last accepted pose (the policy stays adapted to it; ``stale_objects`` in its status names
the object after ``pose_max_age_s``) and re-morphs as soon as the body is seen again; a held
object's pose is frozen by the policy node while it is in the hand (its docstring). The trial
records, per object, the frames it was published in and its longest gap.

**Reaction latency** (end to end, all stamps simulated time): for a motion that begins at
``t_m`` (the first lockstep advance at which the harness set a moved pose), take the first
served adaptation whose newest object pose comes from a camera frame stamped at or after
``t_m`` (the frames after the onset show the object moving; the policy node adapts when a pose
moved more than ``min_pose_change_m`` / ``_rad`` since the last submission), and the first
desired twist computed with it, stamped ``t_twist``: ``reaction = t_twist - t_m`` (camera
sampling + tracker + transport + pose gate + adaptation + swap + next control tick). The
policy node reports, per swap, the pair (image stamp of the newest pose in the adapted set,
stamp of the first twist from it) (:class:`emp_core.control.reaction.ReactionClock`); the
per-swap ``t_twist - t_frame`` (``frame_to_twist_ms``) is reported beside it, over every swap
of every trial.

Results: per trial one line in ``<out>/table2_live_trials.jsonl`` (resumable: a rerun skips
the trials already there), the table in ``<out>/table2_live.json``, the traces with the
objects' paths in ``<out>/table2_live_<task>.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.table2.common import CONTROLLER_PARAMETERS, SETTLE_S, ik, trial_seed
from benchmarks.table2.live_scenario import MOTION_RANGES, Scenario, draw_scenario
from benchmarks.table2.tasks import get_task
from benchmarks.table2.trial import learned

__all__ = ["LIVE_SCENES", "run_trial_live", "summarize", "main"]

LIVE_SCENES = {"book": "table2_book_live", "cube_pouring": "table2_pouring_live",
               "pick_and_place": "table2_pick_and_place_live"}
CAMERA_HZ = 30.0  # [Hz] of simulated time
WALL_TIMEOUT_FACTOR = 15.0  # wall budget = this x t_max + 90 s (rendering: RTF ~0.1-0.3)
LIVE_TASKS = ("book", "cube_pouring", "pick_and_place")
LIVE_METHODS = ("emp", "baseline")


def _domain_id() -> int:
    return 10 + (os.getpid() * 13 + int(time.time() * 1000)) % 90


def _tracker_parameters(camera_pose) -> dict:
    from benchmarks.table2.camera import TRACKER_PARAMETERS
    from emp_core.config_files import config_file

    return {"tag_config": str(config_file("tags_table2.yaml")), "base_source": "extrinsic",
            "camera2base": [float(v) for v in camera_pose], "image_reliable": True,
            "status_rate_hz": 5.0, **TRACKER_PARAMETERS}


def _reliable_qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=2, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


def _camera_messages(cam):
    """(Image, CameraInfo) messages of ``cam`` with everything but stamps and data filled."""
    from sensor_msgs.msg import CameraInfo, Image

    from sim.camera import camera_info_matrices

    img = Image()
    img.header.frame_id = cam.frame_id
    img.height, img.width = cam.height, cam.width
    img.encoding = "rgb8"
    img.is_bigendian = 0
    img.step = 3 * cam.width
    info = CameraInfo()
    info.header.frame_id = cam.frame_id
    info.height, info.width = cam.height, cam.width
    info.distortion_model = "plumb_bob"
    info.d, info.k, info.r, info.p = camera_info_matrices(cam)
    return img, info


def _stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def run_trial_live(task_name: str, layout: dict, method: str, scenario: Scenario, *,
                   seed: int = 0, trial: int = 0, t_max: float | None = None) -> dict:
    """One live trial (module docstring); a JSON-friendly record. ``t_max`` [s of simulated
    time] cuts the trial short (the smoke test; default: the task's)."""
    from emp_core.exceptions import InvalidInputError
    from emp_core.geometry.poses import compose_poses, relative_pose
    from emp_core.robot.fr3 import Q_HOME
    from emp_core.robot.model import RobotModel
    from emp_core.tasks.taskfile import save_task_file

    if method not in LIVE_METHODS:
        raise InvalidInputError(f"live trials run {LIVE_METHODS} through the nodes, got {method!r}")
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
    t_wall = time.perf_counter()
    task = get_task(task_name)
    t_end_max = float(task.t_max if t_max is None else t_max)
    segments, demo, nominal = learned(task_name, 0, "script")
    q0 = np.asarray(Q_HOME, dtype=float)
    if task.start_in_hand:
        held0 = task.graspable[0]
        start = compose_poses(layout[held0],
                              relative_pose(np.asarray(demo.poses[0]), nominal[held0]))
        q0 = ik(RobotModel(), start, q0)
    tmp = Path(tempfile.mkdtemp(prefix="table2_live_"))
    task_file = save_task_file(tmp / f"{task_name}.npz", segments, name=task_name)
    dom = _domain_id()
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import CameraInfo, Image

    from benchmarks.table2.common import load_task_scene
    from benchmarks.table2.live_camera import LiveCamera
    from emp_ros.conversions import pose_from_msg
    from emp_ros.launch import Launcher, parse_graph
    from sim.grasp import RigidGrasp
    from sim.judges import RobotContactLog
    from sim.sim_node import SimNode

    scene_name = LIVE_SCENES[task_name]
    cam_pose = load_task_scene(scene_name).camera.pose
    graph = parse_graph({
        "description": "table2 live trial: tracker + controller + policy (sim in the harness)",
        "env": {"ROS_DOMAIN_ID": str(dom)},
        "on_exit": "stop_all",
        "stop_timeout": 5.0,
        "nodes": [
            {"name": "tracker", "module": "emp_ros.tracker_node",
             "parameters": [_tracker_parameters(cam_pose)]},
            {"name": "controller", "module": "emp_ros.controller_node",
             "parameters": [{"use_sim_time": True, "publish_divider": 2,
                             "control_period": 0.002, **CONTROLLER_PARAMETERS}]},
            {"name": "policy", "module": "emp_ros.policy_node",
             "parameters": [{"task_file": str(task_file), "use_sim_time": True,
                             "method": method, "object_topic_prefix": "/objects",
                             "assume_nominal_objects": True, "status_rate_hz": 5.0,
                             "held_at_start": task.graspable[0] if task.start_in_hand else ""}]},
        ],
    }, Path.cwd(), "<table2 live graph>")
    log = open(tmp / "graph.log", "w")  # noqa: SIM115
    ctx = Context()
    rclpy.init(context=ctx, domain_id=dom)
    params = [Parameter("scene", value=scene_name), Parameter("mode", value="lockstep"),
              Parameter("step_hz", value=1000.0), Parameter("control_decimation", value=2),
              Parameter("lockstep_max_rtf", value=1.0), Parameter("camera_enabled", value=False),
              Parameter("q_init", value=[float(v) for v in q0]),
              Parameter("demonstrator_enabled", value=False)]
    sim_node = SimNode(context=ctx, parameter_overrides=params)
    sim = sim_node.sim
    for name, pose in layout.items():
        sim.set_object_pose(name, pose)
    camera = LiveCamera(load_task_scene(scene_name), sim, task.policy_objects)
    grasp = RigidGrasp(sim, task.graspable, capture_radius=task.capture_radius)
    monitor = task.setup(sim, layout, grasp) if task.setup is not None else None
    contacts = RobotContactLog(sim, ignore=task.graspable + task.contact_ok)
    if task.start_in_hand:
        sim.set_gripper_width(0.0)
    motion, push = scenario.motion, scenario.push
    st: dict[str, Any] = {"finished_at": None, "segment": 0, "n": len(segments), "steps": 0,
          "trigger_t": None, "onset": None, "motion_start_pose": None, "pushed_at": None,
          "released": set(), "next_frame": 0.0}
    t_start = sim.time
    orig_advance = sim_node._advance

    def world_events() -> None:  # before the physics steps: the pose the next frame shows
        t = sim.time - t_start
        kind, obj = motion.trigger
        if st["trigger_t"] is None:
            if (kind == "time" or (kind == "grasp" and grasp.held == obj)
                    or (kind == "release" and obj in st["released"])
                    or (kind == "segment" and st["segment"] >= obj)):
                st["trigger_t"] = t
        elif t >= st["trigger_t"] + motion.delay_s:
            if st["motion_start_pose"] is None:
                st["motion_start_pose"] = sim.object_pose(motion.object)
                st["onset"] = t
            s = t - st["onset"]
            if s <= motion.duration_s + 0.01:
                sim.set_object_pose(motion.object, motion.pose_at(st["motion_start_pose"], s))
        if st["pushed_at"] is None and t >= push.t_s:
            sim.set_ee_wrench([*push.force, 0.0, 0.0, 0.0], push.duration_s)
            st["pushed_at"] = t

    def advance(n: int) -> None:
        world_events()
        orig_advance(n)
        st["steps"] += n
        if sim.time - t_start >= st["next_frame"] - 1e-9:  # the frame shows this state
            publish_frame()
            st["next_frame"] += 1.0 / CAMERA_HZ
        if st["steps"] % 10 < n:
            grasp.update()
            for e in grasp.events:
                if e.kind == "release":
                    st["released"].add(e.object)
            contacts.update(sim.time - t_start)
        if monitor is not None and st["steps"] % task.monitor_every < n:
            monitor.update()

    sim_node._advance = advance  # type: ignore[method-assign]
    client = rclpy.create_node("table2_live_client", context=ctx)
    img_msg, info_msg = _camera_messages(camera.cam)
    img_pub = client.create_publisher(Image, "/camera/color/image_raw", _reliable_qos())
    info_pub = client.create_publisher(CameraInfo, "/camera/color/camera_info", _reliable_qos())

    def publish_frame() -> None:
        t_ns = sim.time_ns
        rgb = camera.render()
        for m in (img_msg, info_msg):
            m.header.stamp.sec = int(t_ns // 1_000_000_000)
            m.header.stamp.nanosec = int(t_ns % 1_000_000_000)
        img_msg.data = rgb.tobytes()
        img_pub.publish(img_msg)
        info_pub.publish(info_msg)
    pairs: list[tuple[float, float]] = []
    tracker_status: dict[str, str] = {}
    policy_flags: dict[str, Any] = {"stale_seen": set(), "max_failures": 0}

    def on_status(msg):
        for s in msg.status:
            kv = {k.key: k.value for k in s.values}
            if s.name == "emp_tracker":
                tracker_status.update(kv)
                continue
            if s.name != "emp_policy":
                continue
            st["segment"] = int(kv.get("active_segment", st["segment"]) or 0)
            for a in filter(None, kv.get("reaction_recent", "").split(";")):
                tp, tt = a.split(":")
                pairs.append((float(tp) - t_start, float(tt) - t_start))
            for n in filter(None, kv.get("stale_objects", "").split(",")):
                policy_flags["stale_seen"].add(n)
            said = [m for m in s.message.split("; ") if m.startswith("no progress toward")]
            if said and "no_progress" not in policy_flags:
                policy_flags["no_progress"] = (round(sim.time - t_start, 3), said[0])
            policy_flags["max_failures"] = max(policy_flags["max_failures"],
                                               int(kv.get("adaptation_failures", 0) or 0))
            if kv.get("task_finished", "") in ("True", "true", "1") and st["finished_at"] is None:
                st["finished_at"] = sim.time

    client.create_subscription(DiagnosticArray, "/emp/status", on_status, 50)
    tracked: dict[str, list] = {n: [] for n in task.policy_objects}  # (stamp, x, y, z, err)
    truth: dict[str, list] = {n: [] for n in task.policy_objects}  # (t, x, y, z) at 10 Hz

    def on_pose(name: str):
        def cb(msg):
            ts = _stamp_s(msg.header.stamp) - t_start
            p = pose_from_msg(msg)
            gt = sim.object_pose(name)
            tracked[name].append((round(ts, 4), *np.round(p[:3], 4).tolist(),
                                  round(float(np.linalg.norm(p[:3] - gt[:3])), 5)))
        return cb

    for n in task.policy_objects:
        client.create_subscription(PoseStamped, f"/objects/{n}/pose", on_pose(n), 50)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(sim_node)
    ex.add_node(client)
    launcher = Launcher(graph, stdout=log, stderr=log)
    exit_code: dict = {}
    runner = threading.Thread(target=lambda: exit_code.setdefault("rc", launcher.run()),
                              daemon=True)
    reasons: list[str] = []
    trace: list[list[float]] = []
    t_loop0 = None
    try:
        runner.start()
        deadline = time.monotonic() + WALL_TIMEOUT_FACTOR * t_end_max + 90.0
        next_trace = next_truth = 0.0
        while time.monotonic() < deadline and runner.is_alive():
            ex.spin_once(timeout_sec=0.01)
            t = sim.time - t_start
            if t_loop0 is None and t > 0.0:
                t_loop0 = (time.perf_counter(), t)
            if t >= next_trace:
                trace.append(sim.ee_pose()[:3].round(4).tolist())
                next_trace += 0.02
            if t >= next_truth:
                for n in task.policy_objects:
                    truth[n].append((round(t, 3), *np.round(sim.object_pose(n)[:3], 4).tolist()))
                next_truth += 0.1
            fin = st["finished_at"]
            if fin is not None and sim.time >= fin + SETTLE_S:
                break
            if t >= t_end_max:
                break
        else:
            if not runner.is_alive():
                reasons.append(f"graph exited early (code {exit_code.get('rc')}, log {tmp})")
            else:
                reasons.append("wall-clock budget exceeded")
    finally:
        t_sim_end = sim.time - t_start
        rtf = math.nan
        if t_loop0 is not None and time.perf_counter() > t_loop0[0]:
            rtf = (t_sim_end - t_loop0[1]) / (time.perf_counter() - t_loop0[0])
        launcher.request_stop()
        runner.join(30.0)
        ok, why, final = task.judge(sim, layout, grasp, monitor)
        frames = camera.frames
        render_ms = 1e3 * camera.render_s / max(camera.frames, 1)
        camera.close()
        ex.shutdown()
        client.destroy_node()
        sim_node.close()
        sim_node.destroy_node()
        rclpy.shutdown(context=ctx)
        log.close()
    if st["finished_at"] is None:
        ok = False
        reasons.append(f"timeout in segment {st['segment']}")
        if "no_progress" in policy_flags:  # what the policy node said of it (ProgressMonitor)
            t_np, text = policy_flags["no_progress"]
            reasons.append(f"policy node at t = {t_np} s: {text}")
    if st["onset"] is None:
        reasons.append("note: the object motion never started (trigger not reached)")
    reasons += why
    if not ok:
        reasons += contacts.reasons()
    onset = st["onset"]
    reaction = None
    if onset is not None:
        after = [(tp, tt) for tp, tt in pairs if tp >= onset - 1e-6]
        if after:
            reaction = round((min(after)[1] - onset) * 1e3, 2)
    perception = {}
    for n, rows in tracked.items():
        ts = np.array([r[0] for r in rows]) if rows else np.zeros(0)
        gaps = np.diff(np.concatenate([[0.0], ts, [t_sim_end]])) if ts.size else np.array(
            [t_sim_end])
        errs = np.array([r[4] for r in rows]) if rows else np.zeros(0)
        perception[n] = {"published": int(ts.size), "frames": frames,
                         "max_gap_s": round(float(gaps.max()), 3),
                         "err_mm_p50": round(float(np.median(errs)) * 1e3, 2) if errs.size else None,
                         "err_mm_max": round(float(errs.max()) * 1e3, 2) if errs.size else None}
    return {
        "task": task_name, "method": method, "trial": trial, "seed": seed, "success": bool(ok),
        "reasons": reasons, "time_s": round(float(t_sim_end), 3),
        "wall_s": round(time.perf_counter() - t_wall, 1), "rtf": round(float(rtf), 4),
        "segments_done": st["n"] if st["finished_at"] is not None else st["segment"],
        "n_segments": st["n"], "scenario": scenario.as_dict(),
        "motion_onset_s": None if onset is None else round(onset, 3),
        "pushed_at_s": None if st["pushed_at"] is None else round(st["pushed_at"], 3),
        "reaction_latency_ms": reaction, "frames": frames, "render_ms": round(render_ms, 1),
        "frame_to_twist_ms": [round((tt - tp) * 1e3, 2) for tp, tt in pairs],
        "perception": perception, "stale_objects_seen": sorted(policy_flags["stale_seen"]),
        "adaptation_failures": policy_flags["max_failures"],
        "no_progress_reported": policy_flags.get("no_progress"),
        "tracker_states": {k: v for k, v in tracker_status.items()
                           if k.endswith(("_state", "_reason")) and v not in ("", "not_visible")},
        "layout": {k: np.round(np.asarray(v), 4).tolist() for k, v in layout.items()},
        "final": final, "grasps": [(e.kind, e.object, round(e.t, 3)) for e in grasp.events],
        "trace": trace, "objects_truth": truth,
        "objects_tracked": {n: [r[:4] for r in rows[::3]] for n, rows in tracked.items()},
    }


# ============================================================================ the table
def live_seed(seed: int, task: str, trial: int) -> int:
    """The seed of live trial ``trial`` of ``task`` (the same for every method): the layout
    (the task's ID layout distribution) and the scenario are drawn from it in that order."""
    return trial_seed(seed, task, "ID", 1000 + int(trial))


def draw_trial(task: str, seed: int, trial: int):
    """(seed, layout, scenario) of one live trial (the motion one the robot can still do:
    :func:`keyposes_reachable`)."""
    s = live_seed(seed, task, trial)
    rng = np.random.default_rng(s)
    layout = get_task(task).layout("ID", rng, learned(task, 0, "script")[2])
    moved = str(MOTION_RANGES[task]["object"])
    return s, layout, draw_scenario(
        task, rng, layout, reachable=lambda pose: keyposes_reachable(task, moved, pose)
    )


def keyposes_reachable(task: str, obj: str, pose) -> str | None:
    """None when every keypose of ``task``'s segments tied to ``obj`` (their start or end
    object) has, with ``obj`` at ``pose`` (7,), an inverse kinematics solution inside the joint
    limits (:func:`benchmarks.table2.common.ik`, the trials' own); else the reason. Segments
    with the same keypose are checked once; answers are kept per (task, object, pose) for the
    process (a draw is repeated for every method)."""
    from emp_core.exceptions import EmpError
    from emp_core.geometry.poses import compose_poses
    from emp_core.robot.fr3 import Q_HOME
    from emp_core.robot.model import RobotModel

    pose = np.asarray(pose, dtype=float)
    key = (task, obj, tuple(pose.tolist()))
    if key in _REACHABLE:
        return _REACHABLE[key]
    model = _REACHABLE.setdefault("model", RobotModel())
    q0 = np.asarray(Q_HOME, dtype=float)
    seen: list[np.ndarray] = []
    answer = None
    for i, seg in enumerate(learned(task, 0, "script")[0]):
        ends = [("end", seg.task.end.object, seg.task.end.keypose)]
        if seg.task.start.type == "object":
            ends.append(("start", seg.task.start.object, seg.task.start.keypose))
        for which, name, keypose in ends:
            kp = np.asarray(keypose, dtype=float)
            if answer is not None or name != obj or any(np.allclose(kp, k) for k in seen):
                continue
            seen.append(kp)
            target = compose_poses(pose, kp)
            try:  # the four fixed starts find most solutions; the random ones only if not
                try:
                    ik(model, target, q0, n_random=0)
                except EmpError:
                    ik(model, target, q0)
            except EmpError:
                r = float(np.hypot(target[0], target[1]))
                answer = (f"segment {i} {which} keypose at {np.round(target[:3], 3).tolist()} m "
                          f"({r:.3f} m from the base axis) has no IK solution in the joint limits")
    _REACHABLE[key] = answer
    return answer


_REACHABLE: dict = {}  # keyposes_reachable's answers (and its RobotModel)


def _failure_key(reason: str) -> str:
    """A reason without its numbers (the failures dict's key)."""
    import re

    key = re.sub(r"\(.*?\)", "", reason.split(";")[0]).strip()
    return re.sub(r"-?\d+(\.\d+)?", "#", key)


def _never_tracked(rows: list[dict]) -> dict:
    """task -> object -> trials in which the tracker never published it (the policy node then
    ran on its nominal pose all along)."""
    out: dict = {}
    for r in rows:
        for n, p in r.get("perception", {}).items():
            if p["published"] == 0:
                d = out.setdefault(r["task"], {})
                d[n] = d.get(n, 0) + 1
    return out


def _pct(values, q) -> float | None:
    v = [x for x in values if x is not None]
    return round(float(np.percentile(v, q)), 1) if v else None


def summarize(rows: list[dict], meta_extra: dict | None = None) -> dict:
    """The issue's table from trial records (``_meta`` first, then task -> method)."""
    table: dict = {}
    for r in rows:
        c = table.setdefault(r["task"], {}).setdefault(
            r["method"], {"success": 0, "trials": 0, "failures": {}})
        c["trials"] += 1
        c["success"] += int(r["success"])
        if not r["success"]:
            key = next((_failure_key(x) for x in r["reasons"] if not x.startswith("note")),
                       "unknown")
            c["failures"][key] = c["failures"].get(key, 0) + 1
    rtf = [r["rtf"] for r in rows if r.get("rtf") is not None and math.isfinite(r["rtf"])]
    def latencies(method: str | None) -> tuple[dict, dict]:
        mine = [r for r in rows if method is None or r["method"] == method]
        reaction = [r["reaction_latency_ms"] for r in mine if r.get("reaction_latency_ms")]
        per_swap = [x for r in mine for x in r.get("frame_to_twist_ms", [])]
        return ({"p50": _pct(reaction, 50), "p99": _pct(reaction, 99), "n": len(reaction)},
                {"p50": _pct(per_swap, 50), "p99": _pct(per_swap, 99), "n": len(per_swap)})

    methods = sorted({r["method"] for r in rows})
    by_method = {m: latencies(m) for m in methods}
    # the headline figures are EMP's (the method measured); every method's are beside them
    reaction, per_swap = by_method["emp"] if "emp" in by_method else latencies(None)
    meta = {
        "pose_source": "tracker", "moving_objects": True, "push": True,
        "rtf": round(float(np.median(rtf)), 3) if rtf else None,
        "rtf_min_max": [round(min(rtf), 3), round(max(rtf), 3)] if rtf else None,
        "reaction_latency_ms": reaction,
        "frame_to_twist_ms": per_swap,
        "latency_ms_by_method": {m: {"reaction": a, "frame_to_twist": b}
                                 for m, (a, b) in by_method.items()},
        "camera_hz_sim": CAMERA_HZ,
        "objects_never_tracked": _never_tracked(rows),
        "trials_run": {t: {m: c["trials"] for m, c in ms.items()} for t, ms in table.items()},
        **(meta_extra or {}),
    }
    return {"_meta": meta, **table}


def _plot(path: Path, task: str, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in LIVE_METHODS if any(r["method"] == m for r in rows)]
    fig, axes = plt.subplots(1, len(methods), figsize=(max(7.5, 5.0 * len(methods)), 5.5),
                             squeeze=False)
    for j, m in enumerate(methods):
        ax = axes[0, j]
        sel = [r for r in rows if r["method"] == m]
        for r in sel:
            tr = np.asarray(r["trace"])
            if len(tr):
                ax.plot(tr[:, 1], tr[:, 0], lw=0.9,
                        color="tab:blue" if r["success"] else "tab:red")
            for name, pts in r["objects_truth"].items():
                p = np.asarray(pts)
                moved = name == r["scenario"]["object"]
                if len(p):
                    ax.plot(p[:, 2], p[:, 1], "-", color="0.2" if moved else "0.75",
                            lw=2.0 if moved else 0.8)
                    ax.plot(p[-1, 2], p[-1, 1], "s", color="0.2" if moved else "0.75", ms=3)
                q = np.asarray(r["objects_tracked"].get(name, []))
                if len(q):
                    ax.plot(q[:, 2], q[:, 1], ".", color="tab:orange", ms=1.5)
        n_ok = sum(r["success"] for r in sel)
        ax.set_title(f"{task} {m}: {n_ok}/{len(sel)} (blue ok, red failed)")
        ax.set_xlabel("y [m]")
        ax.set_ylabel("x [m]")
        ax.invert_xaxis()
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    fig.suptitle(f"Table II live, {task}: TCP paths (top view)\ndark grey: the moved object's "
                 "true path, light grey: the others', squares: ends; orange: tracked poses",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def format_live_table(table: dict) -> str:
    """Successes per task and method, the meta line (text)."""
    lines = [f"{'task':<16}" + "".join(f"{m:>12}" for m in LIVE_METHODS)]
    for task in LIVE_TASKS:
        if task not in table:
            continue
        cells = [f"{table[task][m]['success']}/{table[task][m]['trials']}"
                 if m in table[task] else "-" for m in LIVE_METHODS]
        lines.append(f"{task:<16}" + "".join(f"{c:>12}" for c in cells))
    m = table.get("_meta", {})
    lines.append(f"rtf {m.get('rtf')}, reaction latency ms {m.get('reaction_latency_ms')}, "
                 f"frame->twist ms {m.get('frame_to_twist_ms')}")
    return "\n".join(lines)


def _load_rows(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        if line.strip():
            rows.append(json.loads(line))
    return rows


def main(argv: list[str] | None = None) -> int:
    """``python -m benchmarks.table2 --live [--tasks ...] [--methods ...] [--trials N]``."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.table2 --live",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--live", action="store_true", help="(the switch that selects this runner)")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--tasks", nargs="+", default=list(LIVE_TASKS), choices=list(LIVE_TASKS))
    ap.add_argument("--methods", nargs="+", default=list(LIVE_METHODS), choices=list(LIVE_METHODS))
    ap.add_argument("--order", choices=("method", "task"), default="method",
                    help="method: every task's trials of the first method, then the next")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--plots-only", action="store_true", help="rebuild table and plots")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows_path = out / "table2_live_trials.jsonl"
    rows = _load_rows(rows_path)
    done = {(r["task"], r["method"], r["trial"], r["seed"]) for r in rows}
    if args.order == "method":
        jobs = [(t, m, i) for m in args.methods for i in range(args.trials) for t in args.tasks]
    else:
        jobs = [(t, m, i) for t in args.tasks for m in args.methods for i in range(args.trials)]
    t0 = time.perf_counter()
    for n, (task, method, i) in enumerate(jobs if not args.plots_only else []):
        if (task, method, i, live_seed(args.seed, task, i)) in done:
            continue
        s, layout, scenario = draw_trial(task, args.seed, i)
        r = run_trial_live(task, layout, method, scenario, seed=s, trial=i)
        rows.append(r)
        with rows_path.open("a") as f:
            f.write(json.dumps(r, default=str) + "\n")
        print(f"[live {n + 1}/{len(jobs)}] {task} {method} #{i} "
              f"{'ok' if r['success'] else 'FAIL'} t={r['time_s']} s wall={r['wall_s']} s "
              f"rtf={r['rtf']} reaction={r['reaction_latency_ms']} ms "
              f"{'; '.join(r['reasons'])}", flush=True)
        _write(out, rows, args)
    _write(out, rows, args, plots=True)
    print(format_live_table(summarize(rows)))
    print(f"wall {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


def _write(out: Path, rows: list[dict], args, plots: bool = False) -> None:
    from benchmarks.table2.live_scenario import MOTION_RANGES

    extra = {"seed": args.seed, "layouts": "each task's ID layout distribution",
             "motions": "kinematic (benchmarks/table2/live_scenario.py)",
             "motion_ranges": MOTION_RANGES, "dmp": "not run live: the DMP baseline exists "
             "in-process only (no policy-node method)", "cpu": f"{os.cpu_count()} cores, shared"}
    (out / "table2_live.json").write_text(json.dumps(summarize(rows, extra), indent=2))
    if plots:
        for task in LIVE_TASKS:
            sel = [r for r in rows if r["task"] == task]
            if sel:
                _plot(out / f"table2_live_{task}.png", task, sel)

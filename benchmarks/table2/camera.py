"""Table II demonstrations recorded through the simulated camera and the tag tracker (issue 8).

``python -m benchmarks.table2 --demo-source camera`` learns every task from its ONE scripted
demonstration recorded the way the perception issue records them, in-process (no ROS, no
DDS; deterministic):

1. **Play.** The task's scripted hand motion (:class:`HandMotion`: the TCP trajectory and the
   gripper width of :class:`sim.demonstrator.ScriptedDemonstrator` for book and pouring, of
   :func:`benchmarks.pick_and_place.scripted_demo` for pick and place) moves the tagged
   handheld demonstration gripper of a tagged scene (:data:`TAGGED_SCENES`: the task's
   objects verbatim, plus tag plates, a camera, the base reference tag cube and the gripper)
   in a :class:`sim.robot.FrankaSim` stepped at 1 kHz (the arm parked out of view at
   :data:`Q_PARK` by a joint PD + gravity law). The hand rests ``start_delay_s`` at the
   script's start pose, runs the script, then rests ``tail_s`` at its end pose. While the
   width is below :data:`GRASP_BELOW` the graspable object nearest the TCP (within
   ``grasp_radius``) is carried kinematically (:meth:`~sim.robot.FrankaSim.hold_object`);
   above it, it is let go (physics).
2. **Camera.** The scene camera is rendered at its rate (10 Hz of simulated time) and each
   frame goes to :class:`emp_perception.tags.TagTracker` (base frame through the base
   reference tag cube; ``emp-tracker``'s defaults with :data:`TRACKER_PARAMETERS`: the jump
   gate of the recorded pick-and-place test, wider uncertainty gates); the tracked
   gripper and object poses become :class:`~emp_perception.extract.PoseTrack` s. The gripper
   reports its width at 100 Hz (:class:`~emp_perception.extract.GripperTrack`, closed below
   ``ExtractionSettings.closed_below``), as ``demo_gripper/joint_states`` does.
3. **Extract.** :func:`emp_perception.extract.extract_demonstration` with
   ``end_at_release=False`` (every gripper event kept) and the scene gripper's ``tcp2body``;
   the demonstration's object poses: a carried object's pose before the motion
   (``pose_start``, as ``emp-learn-multistep`` takes them), a static object's robust mean
   over the recording (``pose_end``: the stand is hidden behind the hand at the start).

Ground truth for the report (:func:`compare_with_script`): the TCP the hand was placed at
(100 Hz, simulated time) and the script-derived learning of :mod:`benchmarks.table2.demos`.

Poses are (7,) = (x, y, z, qx, qy, qz, qw) [m] in ``fr3_link0``; times [s] of simulated time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from benchmarks.table2 import demos
from benchmarks.table2.common import home_tcp_pose, load_task_scene, nominal_poses
from emp_core.exceptions import InvalidInputError

__all__ = [
    "HandMotion",
    "CameraRecording",
    "record_demonstration",
    "tracker_from_parameters",
    "extract",
    "compare_with_script",
    "TAGGED_SCENES",
    "TRACKER_PARAMETERS",
    "Q_PARK",
    "GRASP_BELOW",
    "CameraLearned",
    "camera_report",
    "learn_from_camera",
    "task_motion",
]

#: Tagged scene of each task (objects identical to the task's untagged scene).
TAGGED_SCENES = {
    "book": "table2_book_tagged",
    "cube_pouring": "table2_pouring_tagged",
    "pick_and_place": "table2_pick_and_place_tagged",
}
#: Overrides of :data:`emp_ros.tracker_node.PARAMETERS`: the jump gate of the recorded
#: pick-and-place demonstration (tests/test_segmentation_recorded.py: the hand moves up to
#: ~0.6 m/s), wider uncertainty gates (the cup's and the stand's 30-32 mm tags are seen one
#: at a time before the motion: 12 mm / 4 deg rejected them as too uncertain).
TRACKER_PARAMETERS = {"max_position_std_m": 0.025, "max_rotation_std_deg": 6.0, "max_jump_m": 0.1}
#: [rad] the arm while recording: turned away from the workspace (joint 1 at -150 deg), folded.
Q_PARK = np.array([-2.6, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])
Q_PARK.setflags(write=False)
GRASP_BELOW = 0.075  # [m] the hand carries an object while its width is below this
PARK_KP = 300.0  # [N m / rad]
PARK_KD = 30.0  # [N m s / rad]
HAND_HZ = 100.0  # [Hz] hand pose / width updates (and the ground truth, the width signal)
CLOSED_WIDTH_PP = 0.035  # [m] width of the pick-and-place hand while closed (4 cm cubes)
OPEN_WIDTH_PP = 0.08  # [m]


@dataclass(frozen=True)
class HandMotion:
    """A scripted hand: TCP trajectory and gripper width on the script's clock.

    Attributes
    ----------
    t : (M,) [s] from 0, increasing.
    tcp_poses : (M, 7) TCP poses in ``fr3_link0`` (sign-continuous quaternions).
    widths : (M,) gripper width [m].
    meta : dict (e.g. ``tilt_start_s``: script times of known instants)
    """

    t: NDArray[np.float64]
    tcp_poses: NDArray[np.float64]
    widths: NDArray[np.float64]
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=float)
        P = np.array(self.tcp_poses, dtype=float)
        w = np.array(self.widths, dtype=float)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0.0):
            raise InvalidInputError(f"HandMotion.t: expected increasing (M,) times, got {t.shape}")
        if P.shape != (t.size, 7) or w.shape != t.shape:
            raise InvalidInputError(
                f"HandMotion: expected poses ({t.size}, 7) and widths ({t.size},), got "
                f"{P.shape}, {w.shape}"
            )
        if not (np.all(np.isfinite(P)) and np.all(np.isfinite(w))):
            raise InvalidInputError("HandMotion: poses and widths must be finite")
        for name, a in (("t", t - t[0]), ("tcp_poses", P), ("widths", w)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    @classmethod
    def from_demonstrator(cls, demonstrator, meta: Mapping | None = None) -> HandMotion:
        """From a :class:`sim.demonstrator.ScriptedDemonstrator` (its own samples up to the end
        of its last hold: a sample past it by more than half a period keeps the first
        via-point's pose, an artefact of the demonstrator's sampling)."""
        d = demonstrator
        total = float(d.arrival_times[-1] + d.spec.via_points[-1].hold_s)
        keep = np.asarray(d.t) <= total + 0.5 / d.spec.rate_hz
        return cls(np.asarray(d.t)[keep], np.asarray(d.tcp_poses)[keep],
                   np.asarray(d.widths)[keep], dict(meta or {}))

    @classmethod
    def from_demonstration(cls, demo, *, open_width: float = OPEN_WIDTH_PP,
                           closed_width: float = CLOSED_WIDTH_PP) -> HandMotion:
        """From a :class:`~emp_core.data.demonstration.Demonstration` with a gripper signal (True = closed)."""
        g = np.asarray(demo.gripper, dtype=bool)
        P = np.hstack([np.asarray(demo.positions), np.asarray(demo.quaternions)])
        return cls(np.asarray(demo.t, dtype=float), P, np.where(g, closed_width, open_width))

    def state(self, s: float) -> tuple[NDArray[np.float64], float]:
        """(TCP pose (7,), width [m]) at script time ``s`` [s] (clamped; linear interpolation,
        normalised quaternion lerp)."""
        x = min(max(float(s), 0.0), self.duration_s)
        i = int(np.clip(np.searchsorted(self.t, x, side="right") - 1, 0, self.t.size - 2))
        a = (x - self.t[i]) / (self.t[i + 1] - self.t[i])
        p = (1.0 - a) * self.tcp_poses[i] + a * self.tcp_poses[i + 1]
        p[3:] /= np.linalg.norm(p[3:])
        return p, float((1.0 - a) * self.widths[i] + a * self.widths[i + 1])


@dataclass(frozen=True, eq=False)
class CameraRecording:
    """What :func:`record_demonstration` produced.

    Attributes
    ----------
    recording : DemoRecording
        Tracked gripper (tag-cube frame) and object poses, the 100 Hz width signal.
    script_start_s : float
        Simulated time at which the script started [s] (script time 0).
    truth_t : (K,) [s]; truth_tcp : (K, 7)
        The TCP the hand was placed at (100 Hz).
    frames : int
        Camera frames rendered and tracked.
    tracked : dict name -> int
        Frames in which each body was tracked (published).
    reasons : dict
        Why bodies were not tracked, counted (``<body>: <reason>``).
    tcp2body : (7,)
        The gripper's TCP in its tag-cube frame.
    """

    recording: object
    script_start_s: float
    truth_t: NDArray[np.float64]
    truth_tcp: NDArray[np.float64]
    frames: int
    tracked: dict
    reasons: dict
    tcp2body: NDArray[np.float64]


def tracker_from_parameters(config, overrides: Mapping | None = None):
    """A :class:`~emp_perception.tags.TagTracker` configured like ``emp-tracker`` with the
    parameters :data:`emp_ros.tracker_node.PARAMETERS` updated by ``overrides``."""
    from emp_perception.filters import PoseFilter
    from emp_perception.tags import FusionSettings, TagDetector, TagTracker
    from emp_ros.tracker_node import PARAMETERS

    unknown = sorted(set(overrides or {}) - set(PARAMETERS))
    if unknown:
        raise InvalidInputError(f"unknown tracker parameters {unknown}")
    p = {**PARAMETERS, **dict(overrides or {})}
    fusion = FusionSettings(
        max_tag_rms_px=float(p["max_tag_rms_px"]),
        max_body_rms_px=float(p["max_body_rms_px"]),
        corner_noise_px=float(p["corner_noise_px"]),
        max_position_std_m=float(p["max_position_std_m"]),
        max_rotation_std_rad=math.radians(float(p["max_rotation_std_deg"])),
        max_view_angle_rad=math.radians(float(p["max_view_angle_deg"])),
    )
    detector = TagDetector(edge_refinement=bool(p["edge_refinement"]),
                           min_side_px=float(p["min_tag_side_px"]))

    def filter_factory():
        if not p["filter"]:
            return None
        return PoseFilter(min_cutoff_hz=float(p["filter_min_cutoff_hz"]),
                          beta_pos=float(p["filter_beta_pos"]),
                          beta_rot=float(p["filter_beta_rot"]),
                          max_jump_m=float(p["max_jump_m"]),
                          max_jump_rad=math.radians(float(p["max_jump_deg"])),
                          confirm_after=int(p["jump_confirm_count"]))

    return TagTracker(config, base_source=str(p["base_source"]),
                      static_camera=bool(p["static_camera"]), detector=detector, fusion=fusion,
                      filter_factory=filter_factory)


def record_demonstration(scene, motion: HandMotion, layout: Mapping[str, npt.ArrayLike], *,
                         graspable: Sequence[str], grasp_radius: float = 0.15,
                         start_delay_s: float = 1.0, tail_s: float = 1.0,
                         camera_rate_hz: float | None = None,
                         tracker_parameters: Mapping | None = None) -> CameraRecording:
    """Play ``motion`` with the tagged demonstration gripper of ``scene`` and track it.

    Parameters
    ----------
    scene : sim.scene.Scene
        With tags (and a base reference body), a camera and a ``demo_gripper``.
    motion : HandMotion
    layout : mapping name -> (7,)
        Object poses to place before the start (``fr3_link0``).
    graspable : names of the objects the hand may carry
    grasp_radius : [m] an object is picked up when its frame lies within this of the TCP
    start_delay_s, tail_s : [s] the hand rests at the start / end pose this long
    camera_rate_hz : frames per second of simulated time (default: the scene camera's)
    tracker_parameters : overrides of :data:`emp_ros.tracker_node.PARAMETERS`
        (default :data:`TRACKER_PARAMETERS`)

    Returns
    -------
    CameraRecording
    """
    from emp_core.geometry.poses import relative_pose
    from emp_perception.bodies import load_tag_config
    from emp_perception.extract import DemoRecording, ExtractionSettings, GripperTrack, PoseTrack
    from emp_perception.tags import CameraModel
    from sim.robot import FrankaSim

    if scene.camera is None or scene.demo_gripper is None or scene.tags is None:
        raise InvalidInputError(f"scene {scene.name!r}: needs tags, a camera and a demo_gripper")
    config = load_tag_config(scene.tags)
    if config.base_reference is None:
        raise InvalidInputError(f"tag config {scene.tags}: needs a base_reference")
    tracker = tracker_from_parameters(
        config, TRACKER_PARAMETERS if tracker_parameters is None else tracker_parameters)
    cam = scene.camera
    camera = CameraModel(K=np.asarray(cam.K, dtype=float), width=int(cam.width),
                         height=int(cam.height))
    gripper_body = scene.demo_gripper.tag_body
    rate = float(camera_rate_hz) if camera_rate_hz is not None else float(cam.rate_hz)
    if not (math.isfinite(rate) and rate > 0.0):
        raise InvalidInputError(f"camera_rate_hz: expected a positive number, got {rate!r}")
    tracks: dict[str, tuple[list, list]] = {b.name: ([], []) for b in tracker.tracked_bodies}
    reasons: dict[str, int] = {}
    truth_t, truth_tcp, width_t, widths = [], [], [], []
    frames = 0
    with FrankaSim(scene, q_init=Q_PARK) as sim:
        for name, pose in layout.items():
            sim.set_object_pose(name, pose)
        dt = sim.dt
        frame_every = max(1, int(round(1.0 / (rate * dt))))  # physics steps per frame
        hand_every = max(1, int(round(1.0 / (HAND_HZ * dt))))
        n_steps = int(round((start_delay_s + motion.duration_s + tail_s) / dt))
        for k in range(n_steps + 1):
            t = k * dt
            if k % hand_every == 0:
                pose, width = motion.state(t - start_delay_s)
                held = sim.held_object
                if width < GRASP_BELOW and held is None:
                    best = min(graspable, key=lambda n: float(
                        np.linalg.norm(sim.object_pose(n)[:3] - pose[:3])))
                    if np.linalg.norm(sim.object_pose(best)[:3] - pose[:3]) <= grasp_radius:
                        sim.hold_object(best, relative_pose(sim.object_pose(best), pose))
                elif width >= GRASP_BELOW and held is not None:
                    sim.release_object()
                sim.set_demo_gripper(pose, width)
                truth_t.append(t)
                truth_tcp.append(pose)
                width_t.append(t)
                widths.append(width)
            if k % frame_every == 0:
                res = tracker.process(sim.render_camera(), camera, t)
                frames += 1
                for name, r in res.bodies.items():
                    if r.state == "tracked" and r.pose is not None:
                        tracks[name][0].append(t)
                        tracks[name][1].append(np.array(r.pose))
                    elif r.state != "not_visible":
                        key = f"{name}: {r.state} ({r.reason.split(':')[0]})"
                        reasons[key] = reasons.get(key, 0) + 1
            q, dq, _ = sim.read_state()
            if k % 10 == 0:
                g = sim.gravity_torque()
            sim.command_torque(g + PARK_KP * (Q_PARK - q) - PARK_KD * dq)
            sim.step()
    grip = tracks.pop(gripper_body)
    if len(grip[0]) < 2:
        raise InvalidInputError(
            f"the demonstration gripper was tracked in {len(grip[0])} of {frames} frames")
    objects = {n: PoseTrack(np.array(ts), np.array(ps)) for n, (ts, ps) in tracks.items()
               if len(ts) >= 1}
    state = GripperTrack.from_widths(width_t, widths, ExtractionSettings().closed_below)
    rec = DemoRecording(gripper=PoseTrack(np.array(grip[0]), np.array(grip[1])), objects=objects,
                        gripper_state=state, source=f"in-process camera recording ({scene.name})")
    counts = {gripper_body: len(grip[0]), **{n: v.n for n, v in objects.items()}}
    return CameraRecording(recording=rec, script_start_s=float(start_delay_s),
                           truth_t=np.array(truth_t), truth_tcp=np.array(truth_tcp), frames=frames,
                           tracked=counts, reasons=reasons,
                           tcp2body=np.asarray(scene.demo_gripper.tcp2body, dtype=float))


def extract(cam: CameraRecording):
    """(Extraction, object poses name -> (7,)) of a camera recording: module docstring, step 3.

    The object poses: a moved (carried) object's pose before the motion, a static object's
    robust mean over the whole recording (``ObjectSummary.pose_end``).
    """
    from emp_perception.extract import ExtractionSettings, extract_demonstration

    ex = extract_demonstration(cam.recording, ExtractionSettings(
        end_at_release=False, tcp2gripper=cam.tcp2body))
    objects = {}
    for k, o in ex.objects.items():
        pose = o.pose_start if o.moved else o.pose_end
        if pose is not None:
            objects[k] = np.array(pose)
    return ex, objects


def _pose_errors(A, B) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Position [m] and rotation [rad] errors between pose batches (n, 7)."""
    from emp_core.geometry.rotations import quaternion_distance

    A, B = np.atleast_2d(A), np.atleast_2d(B)
    dp = np.linalg.norm(A[:, :3] - B[:, :3], axis=1)
    dr = np.array([quaternion_distance(a[3:], b[3:]) for a, b in zip(A, B, strict=True)])
    return dp, dr


def compare_with_script(cam: CameraRecording, extraction, camera_segments,
                        script_segments=None) -> dict:
    """Deviation of the camera-derived demonstration from the ground truth (JSON-friendly).

    Returns a dict with: ``tracked_tcp_mm`` (median / p95 / max position error of every
    tracked TCP sample against the placed TCP at the same instant), ``tracked_tcp_deg``,
    ``demo_mm`` / ``demo_deg`` (the cleaned 10 ms demonstration against the placed TCP),
    ``frames``, ``tracked`` (frames per body), and with ``script_segments`` the per-segment
    comparison ``segments``: relevant object, reason-free summary (duration [s], gripper
    width after) of both, and the keypose errors (end keypose in its object's frame, [mm] and
    [deg]) where the relevant objects agree.
    """
    from emp_core.geometry.poses import compose_poses_batch

    def stats(x, scale):
        x = np.asarray(x) * scale
        return {"median": round(float(np.median(x)), 2), "p95": round(float(np.percentile(x, 95)), 2),
                "max": round(float(np.max(x)), 2)}

    def truth_at(ts):
        idx = np.clip(np.searchsorted(cam.truth_t, np.asarray(ts) - 1e-9), 0, cam.truth_t.size - 1)
        return cam.truth_tcp[idx]

    g = cam.recording.gripper
    tcp = compose_poses_batch(np.asarray(g.poses), cam.tcp2body)
    dp, dr = _pose_errors(tcp, truth_at(g.t))
    demo = extraction.demo
    t_rec = np.asarray(demo.t) + float(demo.meta["t0"])
    # the cleaned demonstration lies on the 100 Hz grid only up to rounding: interpolate truth
    T = np.stack([np.interp(t_rec, cam.truth_t, cam.truth_tcp[:, i]) for i in range(7)], axis=1)
    T[:, 3:] /= np.linalg.norm(T[:, 3:], axis=1, keepdims=True)
    ep, er = _pose_errors(np.asarray(demo.poses), T)
    out = {
        "frames": cam.frames, "tracked": dict(cam.tracked), "not_tracked": dict(cam.reasons),
        "tracked_tcp_mm": stats(dp, 1e3), "tracked_tcp_deg": stats(dr, 180.0 / np.pi),
        "demo_mm": stats(ep, 1e3), "demo_deg": stats(er, 180.0 / np.pi),
        "demo_duration_s": round(float(demo.t[-1]), 2),
        "outliers": int(extraction.outliers), "warnings": list(extraction.warnings),
    }
    if script_segments is not None:
        rows = []
        for k in range(max(len(camera_segments), len(script_segments))):
            row = {"k": k}
            for tag, segs in (("camera", camera_segments), ("script", script_segments)):
                if k < len(segs):
                    s = segs[k]
                    row[tag] = {"object": s.task.end.object,
                                "duration_s": round(float(s.demo.t[-1] - s.demo.t[0]), 2),
                                "gripper_after": s.gripper_after}
            if (k < len(camera_segments) and k < len(script_segments)
                    and camera_segments[k].task.end.object == script_segments[k].task.end.object):
                p, r = _pose_errors(camera_segments[k].task.end.keypose,
                                    script_segments[k].task.end.keypose)
                row["keypose_mm"] = round(float(p[0]) * 1e3, 2)
                row["keypose_deg"] = round(float(np.rad2deg(r[0])), 2)
            rows.append(row)
        out["segments"] = rows
        out["n_segments"] = {"camera": len(camera_segments), "script": len(script_segments)}
    return out


# ============================================================================ the tasks
def task_motion(task: str, *, seed: int = 0):
    """(HandMotion, nominal layout name -> (7,), graspable names, grasp radius [m]) of a
    Table II task's ONE scripted demonstration (the script of :mod:`benchmarks.table2.demos`)."""
    if task == "book":
        nominal = nominal_poses("table2_book", ("book", "rack"))
        d = demos.book_demonstrator(nominal, home_tcp_pose(), seed=seed)
        return HandMotion.from_demonstrator(d), nominal, ("book",), 0.15
    if task == "cube_pouring":
        nominal = nominal_poses("table2_pouring", ("stand", "cup", "pot"))
        d, tilt = demos.pouring_demonstrator(nominal, seed=seed)
        return HandMotion.from_demonstrator(d, {"tilt_start_s": tilt}), nominal, ("cup",), 0.15
    if task == "pick_and_place":
        from benchmarks.pick_and_place import (
            load_pick_and_place_scene,
            nominal_layout,
            scripted_demo,
        )

        nominal = nominal_layout(load_pick_and_place_scene())
        demo = scripted_demo(nominal, home_tcp_pose(), seed=seed)
        return HandMotion.from_demonstration(demo), nominal, ("cube_a", "cube_b"), 0.05
    raise InvalidInputError(f"Unknown task {task!r}; tasks: {list(TAGGED_SCENES)}")


@dataclass(frozen=True, eq=False)
class CameraLearned:
    """A task learned from its camera-recorded demonstration (:func:`learn_from_camera`).

    Attributes
    ----------
    segments : list of TaskSegment
    demo : Demonstration
        The extracted (camera-derived) demonstration.
    nominal : dict name -> (7,)
        The scene's (ground-truth) object poses of the demonstration layout: the trials'
        layouts are drawn around them.
    objects : dict name -> (7,)
        The tracked object poses the task was learned with.
    camera : CameraRecording
    extraction : Extraction
    """

    segments: list
    demo: object
    nominal: dict
    objects: dict
    camera: CameraRecording
    extraction: object


def learn_from_camera(task: str, *, seed: int = 0) -> CameraLearned:
    """Record ``task``'s ONE demonstration through the camera, extract it, learn it.

    Learning as for the script-derived demonstration (:mod:`benchmarks.table2.demos`):
    :func:`emp_core.tasks.multistep.learn_multistep_task` with the task's segmentation
    options; pouring keeps its extra tilt cut, at the script's tilt start mapped onto the
    extracted demonstration's clock.
    """
    from emp_core.tasks.multistep import learn_multistep_task

    motion, nominal, graspable, radius = task_motion(task, seed=seed)
    scene = load_task_scene(TAGGED_SCENES[task])
    cam = record_demonstration(scene, motion, nominal, graspable=graspable, grasp_radius=radius)
    ex, tracked = extract(cam)
    missing = [n for n in nominal if n not in tracked]
    if missing:
        raise InvalidInputError(
            f"{task}: objects {missing} were not tracked before the demonstration's motion "
            f"(tracked frames: {cam.tracked})")
    objects = {n: tracked[n] for n in nominal}
    demo = ex.demo
    if task == "book":
        segments = learn_multistep_task(demo, objects, seed=seed, **demos.BOOK_SEGMENTATION)
    elif task == "cube_pouring":
        tilt = cam.script_start_s + motion.meta["tilt_start_s"] - float(demo.meta["t0"])
        cuts = demos.pouring_segments(demo, objects, tilt)
        segments = learn_multistep_task(demo, objects, seed=seed, segments=cuts)
    else:
        from benchmarks.pick_and_place import SYMMETRIES

        segments = learn_multistep_task(demo, objects, seed=seed, symmetries=SYMMETRIES)
    return CameraLearned(segments, demo, dict(nominal), objects, cam, ex)


def camera_report(learned: CameraLearned, script_segments=None) -> dict:
    """:func:`compare_with_script` plus the tracked object poses' errors [mm] / [deg]
    against the scene's (JSON-friendly)."""
    out = compare_with_script(learned.camera, learned.extraction, learned.segments,
                              script_segments)
    objs = {}
    for n, p in learned.objects.items():
        dp, dr = _pose_errors(p, learned.nominal[n])
        objs[n] = {"mm": round(float(dp[0]) * 1e3, 2), "deg": round(float(np.rad2deg(dr[0])), 2)}
    out["object_pose_errors"] = objs
    return out

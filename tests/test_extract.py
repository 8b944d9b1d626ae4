"""Keypose extraction (emp_perception.extract) and its bag reader / CLI (emp_ros.extract).

ROS-free and fast: recordings are synthesised from the scripted demonstrator of
config/scenes/demo_book_placing.yaml (the tagged gripper carries the book into the rack) and
sampled like the tracker publishes them (10 Hz, jittery stamps, ~1 mm / 0.3 deg noise, a dropped
frame now and then); the ground-truth keypose is the script's TCP pose at the release in the
rack frame. The recording through the simulated camera is tested in tests/test_record_demo.py.
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.poses import compose_poses, relative_pose
from emp_core.geometry.rotations import quat_multiply, quaternion_distance, quaternion_from_rotvec
from emp_perception.extract import (
    DEFAULT_TCP2GRIPPER,
    DemoRecording,
    ExtractionError,
    ExtractionSettings,
    GripperTrack,
    PoseTrack,
    extract_demonstration,
    fit_task,
    mean_pose,
    write_outputs,
)
from sim.demonstrator import DemoNoise, ScriptedDemonstrator
from sim.scene import load_scene

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "config" / "scenes" / "demo_book_placing.yaml"
IDENTITY = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
GRIPPER2TCP = relative_pose(IDENTITY, np.array(DEFAULT_TCP2GRIPPER))


def _errors(a, b) -> tuple[float, float]:
    """(position error [m], rotation error [rad]) between poses (7,)."""
    return float(np.linalg.norm(a[:3] - b[:3])), float(quaternion_distance(a[3:], b[3:]))


class Synthetic:
    """A scripted demonstration sampled like the tracker output, with its ground truth."""

    def __init__(
        self,
        *,
        seed: int = 0,
        noise_m: float = 1e-3,
        noise_rad: float = 0.005,
        rate_hz: float = 10.0,
        drop: float = 0.05,
        human_noise: bool = True,
    ) -> None:
        scene = load_scene(SCENE)
        spec = scene.demo_gripper.demonstration
        spec = replace(spec, seed=seed, noise=spec.noise if human_noise else DemoNoise.none())
        self.frames = {o.name: np.array(o.pose) for o in scene.objects}
        self.demo = d = ScriptedDemonstrator(spec, self.frames, scene.demo_gripper.width)
        rng = np.random.default_rng(100 + seed)
        t = np.arange(0.0, d.duration_s + 0.3, 1.0 / rate_hz)
        t = np.sort(t + rng.uniform(-0.01, 0.01, t.size)).clip(0.0, d.duration_s)
        t = np.unique(t[rng.random(t.size) > drop])
        self.t = t
        tcp = np.array([d.state(x)[0] for x in t])
        grasp, release = d.events[0], d.events[1]
        self.t_release = release.t_start
        # the book is carried from the end of the closing ramp to the start of the opening one
        tcp_grasp = d.state(grasp.t_end)[0]
        book2tcp = relative_pose(self.frames["book"], tcp_grasp)
        book = np.tile(self.frames["book"], (t.size, 1))
        carried = (t >= grasp.t_end) & (t < release.t_start)
        book[carried] = [compose_poses(p, book2tcp) for p in tcp[carried]]
        book[t >= release.t_start] = compose_poses(d.state(release.t_start)[0], book2tcp)
        self.book_final = book[-1]
        body = np.array([compose_poses(p, GRIPPER2TCP) for p in tcp])
        self.gripper = self._noisy(rng, body, noise_m, noise_rad)
        self.book = self._noisy(rng, book, noise_m, noise_rad)
        self.rack = self._noisy(
            rng, np.tile(self.frames["rack"], (t.size, 1)), 0.5 * noise_m, 0.5 * noise_rad
        )
        tw = np.arange(0.0, d.duration_s, 0.01)
        self.t_width = tw
        self.width = np.array([d.state(x)[1] for x in tw])
        self.end_keypose_gt = relative_pose(d.state(self.t_release)[0], self.frames["rack"])
        self.start_keypose_gt = relative_pose(d.state(0.0)[0], self.frames["book"])

    @staticmethod
    def _noisy(rng, poses, sm, sr):
        out = np.array(poses, dtype=float)
        out[:, :3] += rng.normal(0.0, sm, (len(out), 3))
        out[:, 3:] = quat_multiply(
            quaternion_from_rotvec(rng.normal(0.0, sr, (len(out), 3))), out[:, 3:]
        )
        return out

    def recording(self, **overrides) -> DemoRecording:
        kw = dict(
            gripper=PoseTrack(self.t, self.gripper),
            objects={"book": PoseTrack(self.t, self.book), "rack": PoseTrack(self.t, self.rack)},
            gripper_state=GripperTrack.from_widths(self.t_width, self.width, 0.06),
            source="synthetic",
        )
        kw.update(overrides)
        return DemoRecording(**kw)


@pytest.fixture(scope="module")
def synth() -> Synthetic:
    return Synthetic()


@pytest.fixture(scope="module")
def extraction(synth):
    return extract_demonstration(synth.recording())


# ---------------------------------------------------------------------------- extraction


def test_end_keypose_relevant_objects_and_events_from_a_noisy_demonstration(synth, extraction):
    ex = extraction
    assert ex.end_object == "rack"
    assert ex.objects["book"].moved and not ex.objects["rack"].moved
    assert ex.start_object == "book"
    assert ex.end_reason == "gripper opened"
    assert abs(ex.t_end - synth.t_release) < 0.02
    pe, re = _errors(ex.end_keypose, synth.end_keypose_gt)
    assert pe < 2e-3 and re < math.radians(1.0), (pe, math.degrees(re))
    pe, re = _errors(ex.start_keypose, synth.start_keypose_gt)
    assert pe < 2e-3 and re < math.radians(1.0), (pe, math.degrees(re))
    # still phases averaged: several samples in each window
    assert ex.n_window_start >= 5 and ex.n_window_end >= 4
    assert ex.gripper_after == pytest.approx(0.08, abs=1e-6)


def test_cleaned_demonstration_ends_at_the_keypose_uniformly_sampled_and_gripper_labelled(
    extraction,
):
    ex = extraction
    demo = ex.demo
    assert np.allclose(np.diff(demo.t), 0.01, atol=1e-9)
    np.testing.assert_allclose(demo.positions[-1], ex.end_pose[:3], atol=1e-9)
    assert quaternion_distance(demo.quaternions[-1], ex.end_pose[3:]) < 1e-6
    np.testing.assert_allclose(
        compose_poses(ex.end_object_pose, ex.end_keypose)[:3], demo.positions[-1], atol=1e-9
    )
    dots = np.sum(demo.quaternions[1:] * demo.quaternions[:-1], axis=1)
    assert np.all(dots > 0.0)  # sign-continuous
    assert demo.quaternions[-1, 3] >= 0.0
    assert demo.gripper is not None and demo.gripper.all()  # carried the book all the way
    # the motion (lift, carry, insert) is kept: 2.5-4.5 s of it, path length of the script
    assert 2.5 < demo.duration < 4.5
    assert 0.5 < demo.path_length() < 0.8


PAUSE_MARGIN_S = 0.15  # [s] inside a pause, away from the smoothing at its ends


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_pause_inside_the_motion_becomes_its_mean_pose(seed):
    """The hand held still at the grasp (1 s, the gripper closing) of a whole recording
    (``end_at_release=False``): with the pause refinement the cleaned demonstration rests at
    the pause's mean pose (measured: < 0.5 mm spread, < 9 mm/s); without it (``min_pause_s``
    longer than the pause) the 10 Hz tracking noise remains as a 3-5 mm, 36-54 mm/s jitter
    around the sub-goal that a multi-step segmentation cuts at."""
    s = Synthetic(seed=seed)
    grasp = s.demo.events[1]  # events[0]: the gripper opening before the motion
    ex = extract_demonstration(s.recording(), ExtractionSettings(end_at_release=False))
    assert len(ex.pauses) == 1, ex.pauses
    ((a, b),) = ex.pauses
    assert a < grasp.t_start and grasp.t_end < b  # the hold at the grasp
    plain = extract_demonstration(
        s.recording(), ExtractionSettings(end_at_release=False, min_pause_s=100.0)
    )
    assert plain.pauses == ()
    truth = np.array([s.demo.state(x)[0][:3] for x in np.linspace(a, b, 30)[5:-5]])
    spreads, speeds = [], []
    for e in (ex, plain):
        d = e.demo
        t = d.t + d.meta["t0"]
        inside = (t > a + PAUSE_MARGIN_S) & (t < b - PAUSE_MARGIN_S)
        P = np.asarray(d.positions)[inside]
        spreads.append(float(np.ptp(P, axis=0).max()))
        speeds.append(float(np.linalg.norm(d.velocities()[inside], axis=1).max()))
        if e is ex:
            assert np.linalg.norm(P.mean(axis=0) - truth.mean(axis=0)) < 0.0015
    assert spreads[0] < 0.001 and speeds[0] < 0.012, (spreads, speeds)
    assert spreads[1] > 0.002 and speeds[1] > 0.025, (spreads, speeds)


def test_noise_free_demonstration_gives_the_exact_keypose():
    s = Synthetic(noise_m=0.0, noise_rad=0.0, drop=0.0, human_noise=False)
    ex = extract_demonstration(s.recording())
    pe, re = _errors(ex.end_keypose, s.end_keypose_gt)
    assert pe < 2e-4 and re < 1e-3, (pe, re)


def test_seeds_all_within_the_acceptance_tolerance():
    for seed in (1, 2, 3):
        s = Synthetic(seed=seed, noise_m=1.5e-3, noise_rad=0.008)
        ex = extract_demonstration(s.recording())
        pe, re = _errors(ex.end_keypose, s.end_keypose_gt)
        assert ex.end_object == "rack" and ex.start_object == "book"
        assert pe < 3e-3 and re < math.radians(1.5), (seed, pe, math.degrees(re))


def test_quaternion_sign_flips_in_the_input_change_nothing(synth, extraction):
    g = synth.gripper.copy()
    g[::2, 3:] *= -1.0
    ex = extract_demonstration(synth.recording(gripper=PoseTrack(synth.t, g)))
    pe, re = _errors(ex.end_keypose, extraction.end_keypose)
    assert pe < 1e-9 and re < 1e-6


def test_an_outlier_pose_is_dropped_and_counted(synth, extraction):
    g = synth.gripper.copy()
    k = len(g) // 2
    g[k, :3] += [0.0, 0.0, 0.12]
    ex = extract_demonstration(synth.recording(gripper=PoseTrack(synth.t, g)))
    assert ex.outliers >= 1
    assert not np.any(np.abs(ex.tcp_t - synth.t[k]) < 1e-12)
    assert (
        np.max(np.asarray(ex.demo.positions)[:, 2]) < np.max(extraction.demo.positions[:, 2]) + 0.01
    )


def test_inputs_are_not_modified(synth):
    rec = synth.recording()
    before = rec.gripper.poses.copy()
    extract_demonstration(rec)
    np.testing.assert_array_equal(rec.gripper.poses, before)
    assert not rec.gripper.poses.flags.writeable


def test_start_is_the_robot_when_no_object_is_near_the_first_pose(synth):
    rec = synth.recording(objects={"rack": PoseTrack(synth.t, synth.rack)})
    ex = extract_demonstration(rec)
    assert ex.start_object == "robot" and ex.start_keypose is None
    ex2 = extract_demonstration(synth.recording(), ExtractionSettings(start_object="robot"))
    assert ex2.start_object == "robot"
    ex3 = extract_demonstration(synth.recording(), ExtractionSettings(start_radius=0.05))
    assert ex3.start_object == "robot"


def test_object_overrides(synth):
    ex = extract_demonstration(synth.recording(), ExtractionSettings(end_object="book"))
    assert ex.end_object == "book"
    assert any("moved" in w for w in ex.warnings)
    with pytest.raises(ExtractionError, match="end object 'shelf' was not tracked"):
        extract_demonstration(synth.recording(), ExtractionSettings(end_object="shelf"))
    with pytest.raises(ExtractionError, match="start object 'shelf' was not tracked"):
        extract_demonstration(synth.recording(), ExtractionSettings(start_object="shelf"))
    with pytest.raises(InvalidInputError, match="end needs an object"):
        ExtractionSettings(end_object="robot")


def test_without_gripper_state_the_demonstration_ends_with_the_recording(synth):
    ex = extract_demonstration(synth.recording(gripper_state=None))
    assert ex.end_reason == "end of recording"
    assert ex.gripper_after is None and ex.demo.gripper is None
    # it then ends after the retreat (0.1 m above the placing pose)
    assert ex.end_keypose[2] > synth.end_keypose_gt[2] + 0.05


# ---------------------------------------------------------------------------- bad input


def test_too_few_gripper_poses(synth):
    rec = synth.recording(gripper=PoseTrack(synth.t[:5], synth.gripper[:5]))
    with pytest.raises(ExtractionError, match="only 5 gripper poses recorded"):
        extract_demonstration(rec)


def test_a_gripper_that_never_moves(synth):
    still = np.tile(synth.gripper[0], (synth.t.size, 1))
    with pytest.raises(ExtractionError, match="never moves"):
        extract_demonstration(synth.recording(gripper=PoseTrack(synth.t, still)))


def test_a_too_short_demonstration(synth):
    # keep the first 1.5 s of the script: the lift has only just begun
    sel = synth.t < 1.5
    rec = synth.recording(gripper=PoseTrack(synth.t[sel], synth.gripper[sel]))
    with pytest.raises(ExtractionError, match="demonstration too short"):
        extract_demonstration(rec)


def test_a_long_tracking_gap_during_the_motion(synth):
    sel = ~((synth.t > 2.2) & (synth.t < 3.6))
    rec = synth.recording(gripper=PoseTrack(synth.t[sel], synth.gripper[sel]))
    with pytest.raises(ExtractionError, match="not tracked for 1.[0-9]+ s during the motion"):
        extract_demonstration(rec)


def test_no_static_object_to_anchor_the_end(synth):
    with pytest.raises(ExtractionError, match="no static tracked object"):
        extract_demonstration(synth.recording(objects={"book": PoseTrack(synth.t, synth.book)}))
    with pytest.raises(ExtractionError, match="tracked: none"):
        extract_demonstration(synth.recording(objects={}))


def test_value_object_checks():
    with pytest.raises(InvalidInputError, match=r"shape \(3, 7\)"):
        PoseTrack(t=[0.0, 0.1, 0.2], poses=np.zeros((2, 7)))
    with pytest.raises(InvalidInputError, match="non-decreasing"):
        PoseTrack(t=[0.0, 0.2, 0.1], poses=np.tile(IDENTITY, (3, 1)))
    with pytest.raises(InvalidInputError, match="unit norm"):
        PoseTrack(t=[0.0], poses=[[0, 0, 0, 0, 0, 0, 2.0]])
    with pytest.raises(InvalidInputError, match="finite"):
        PoseTrack(t=[np.nan], poses=[IDENTITY])
    with pytest.raises(InvalidInputError, match="positive number"):
        ExtractionSettings(dt=0.0)
    with pytest.raises(InvalidInputError, match="Expected a DemoRecording"):
        extract_demonstration("bag")


def test_mean_pose_is_robust_and_sign_invariant():
    rng = np.random.default_rng(0)
    truth = np.array([0.4, -0.1, 0.3, *quaternion_from_rotvec([0.3, -0.2, 1.0])])
    P = np.tile(truth, (20, 1))
    P[:, :3] += rng.normal(0.0, 5e-4, (20, 3))
    P[::3, 3:] *= -1.0
    P[5, :3] += 0.2  # outlier
    m = mean_pose(P)
    pe, re = _errors(m, truth)
    assert pe < 5e-4 and re < 1e-9 and m[6] >= 0.0


# ---------------------------------------------------------------------------- fit and files


def test_fit_task_uses_the_extracted_keyposes_and_writes_documented_files(extraction, tmp_path):
    from emp_core.tasks.taskfile import load_task_file

    seg = fit_task(extraction)
    assert seg.task.end.object == "rack" and seg.task.start.type == "object"
    pe, re = _errors(np.asarray(seg.task.end.keypose), extraction.end_keypose)
    assert pe < 1e-6 and re < 1e-6
    # the task's nominal end pose is the policy's attractor (what the elastic adapter checks)
    pe, re = _errors(seg.task.nominal_end_pose(), seg.policy.attractor_pose)
    assert pe < 1e-6 and re < 1e-6
    assert seg.gripper_after == pytest.approx(0.08)
    out = write_outputs(tmp_path / "task.npz", extraction, seg)
    assert set(out) == {"task", "report", "summary"}
    bundle = load_task_file(out["task"])
    pe, _ = _errors(np.asarray(bundle.segments[0].task.end.keypose), extraction.end_keypose)
    assert pe < 1e-9
    rep = yaml.safe_load(out["report"].read_text())
    assert rep["format"] == "emp-extraction" and rep["version"] == 1
    assert rep["end"]["object"] == "rack" and rep["start"]["object"] == "book"
    assert rep["objects"]["book"]["moved"] is True
    roll = rep["policy"]["rollout_from_demo_start"]
    assert roll["status"] == "converged" and roll["final_error_m"] < 5e-3
    assert out["summary"].stat().st_size > 20_000


# ---------------------------------------------------------------------------- bags and CLI

needs_rosbags = pytest.mark.skipif(
    importlib.util.find_spec("rosbags") is None, reason="rosbags not installed"
)


def _write_bag(
    path: Path,
    synth: Synthetic,
    *,
    gripper=True,
    state="joint_states",
    frame="fr3_link0",
    objects=("book", "rack"),
) -> Path:
    from rosbags.typesys import Stores, get_typestore

    from emp_core.io.bag import BagWriter, serialize_message

    ts = get_typestore(Stores.ROS2_JAZZY)
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    Pose, PS = ts.types["geometry_msgs/msg/Pose"], ts.types["geometry_msgs/msg/PoseStamped"]
    Point, Quat = ts.types["geometry_msgs/msg/Point"], ts.types["geometry_msgs/msg/Quaternion"]

    def stamp(t):
        return Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)) % 1_000_000_000)

    def pose_msg(t, p):
        return PS(
            header=Header(stamp=stamp(t), frame_id=frame),
            pose=Pose(
                position=Point(x=p[0], y=p[1], z=p[2]),
                orientation=Quat(x=p[3], y=p[4], z=p[5], w=p[6]),
            ),
        )

    tracks = {"/objects/book/pose": synth.book, "/objects/rack/pose": synth.rack}
    tracks = {k: v for k, v in tracks.items() if k.split("/")[2] in objects}
    if gripper:
        tracks["/demo_gripper/pose"] = synth.gripper
    with BagWriter(path) as bag:
        for topic, poses in tracks.items():
            bag.add_topic(topic, "geometry_msgs/msg/PoseStamped")
            for t, p in zip(synth.t, poses, strict=True):
                bag.write(
                    topic,
                    int(t * 1e9) + 1000,
                    serialize_message(pose_msg(t, p), "geometry_msgs/msg/PoseStamped"),
                )
        if state == "joint_states":
            JS = ts.types["sensor_msgs/msg/JointState"]
            bag.add_topic("/demo_gripper/joint_states", "sensor_msgs/msg/JointState")
            for t, w in zip(synth.t_width, synth.width, strict=True):
                m = JS(
                    header=Header(stamp=stamp(t), frame_id=""),
                    name=["demo_gripper_width"],
                    position=np.array([w]),
                    velocity=np.zeros(0),
                    effort=np.zeros(0),
                )
                bag.write(
                    "/demo_gripper/joint_states",
                    int(t * 1e9),
                    serialize_message(m, "sensor_msgs/msg/JointState"),
                )
        elif state == "bool":
            B = ts.types["std_msgs/msg/Bool"]
            bag.add_topic("/demo_gripper/joint_states", "std_msgs/msg/Bool")
            for t, w in zip(synth.t_width, synth.width, strict=True):
                bag.write(
                    "/demo_gripper/joint_states",
                    int(t * 1e9),
                    serialize_message(B(data=bool(w < 0.06)), "std_msgs/msg/Bool"),
                )
    return path


@needs_rosbags
def test_bag_round_trip_gives_the_same_extraction(synth, extraction, tmp_path):
    from emp_ros.extract import read_demo_bag

    rec = read_demo_bag(_write_bag(tmp_path / "bag", synth))
    assert rec.gripper.n == synth.t.size and set(rec.objects) == {"book", "rack"}
    np.testing.assert_allclose(rec.gripper.t, synth.t, atol=2e-9)
    ex = extract_demonstration(rec)
    pe, re = _errors(ex.end_keypose, extraction.end_keypose)
    assert pe < 1e-6 and re < 1e-6


@needs_rosbags
def test_bool_gripper_state_from_a_bag(synth, tmp_path):
    from emp_ros.extract import read_demo_bag

    rec = read_demo_bag(_write_bag(tmp_path / "bag", synth, state="bool"))
    assert rec.gripper_state.width is None and rec.gripper_state.closed.any()
    ex = extract_demonstration(rec)
    assert ex.end_reason == "gripper opened" and ex.gripper_after is None


@needs_rosbags
def test_bad_bags_give_clear_errors(synth, tmp_path):
    from emp_core.io.bag import BagError
    from emp_ros.extract import read_demo_bag

    with pytest.raises(BagError, match="no such bag"):
        read_demo_bag(tmp_path / "missing")
    with pytest.raises(ExtractionError, match="no /demo_gripper/pose topic"):
        read_demo_bag(_write_bag(tmp_path / "nogripper", synth, gripper=False))
    with pytest.raises(ExtractionError, match="is in frame 'camera_color_optical_frame'"):
        read_demo_bag(_write_bag(tmp_path / "camframe", synth, frame="camera_color_optical_frame"))
    # truncated: cut the MCAP file in half
    bag = _write_bag(tmp_path / "trunc", synth)
    mcap = next(bag.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    with pytest.raises(BagError, match="corrupted or truncated|metadata says"):
        read_demo_bag(bag)
    # a directory without metadata (a recording killed with SIGKILL)
    (tmp_path / "nometa").mkdir()
    with pytest.raises(BagError, match="not a complete rosbag2 bag"):
        read_demo_bag(tmp_path / "nometa")


@needs_rosbags
def test_cli_exit_codes_and_outputs(synth, tmp_path, capsys):
    from emp_ros.extract import main

    bag = _write_bag(tmp_path / "bag", synth)
    assert main([str(bag), "-o", str(tmp_path / "out" / "task.npz")]) == 0
    out = capsys.readouterr().out
    assert "end object rack" in out and "start: book" in out and "fit" in out
    for name in ("task.npz", "task_extraction.yaml", "task_summary.png"):
        assert (tmp_path / "out" / name).is_file(), name
    assert main([str(tmp_path / "missing"), "-o", str(tmp_path / "x.npz")]) == 1
    assert "no such bag" in capsys.readouterr().err
    short = _write_bag(tmp_path / "short", Synthetic(seed=0, rate_hz=1.0, drop=0.0))
    assert main([str(short), "-o", str(tmp_path / "y.npz")]) == 1
    assert "gripper poses recorded" in capsys.readouterr().err
    assert main([str(bag), "-o", str(tmp_path / "z.npz"), "--start-radius", "-1"]) == 2
    assert "start_radius" in capsys.readouterr().err

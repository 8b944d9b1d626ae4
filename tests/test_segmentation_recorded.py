"""UVD segmentation of a pick-and-place demonstration recorded through the simulated camera.

Issue 7's acceptance on a *recorded* multi-step demonstration: the simulator plays the scripted
demonstrator of config/scenes/demo_pick_and_place.yaml (a tagged handheld gripper puts two 4 cm
cubes into a box: four gripper events, a stop after each of the three lifts), renders its
800x600 camera at 10 Hz, the tag tracker (config/tags_pick_and_place.yaml) turns the images into
gripper and object poses, emp-record-demo writes the bag. Then, without the ground truth:

* :func:`emp_ros.extract.read_demo_bag` + :func:`emp_perception.extract.extract_demonstration`
  with ``end_at_release=False`` (the whole recording, every gripper event kept);
* :func:`emp_core.data.segmentation.segment_demonstration` (gripper cuts + UVD inside, the
  ``object_relative`` embedding with the tracked objects' poses at the start, as
  emp-learn-multistep uses it, and the plain ``position`` embedding).

Ground truth, from the script the simulator played (rebuilt from the scene file, its start
time fitted to the recorded ``/sim/demo_gripper/tcp_pose``, which it reproduces exactly):

* gripper events: the instant the gripper's opening crosses the "closed" threshold
  (``closed_below``, 0.06 m; mid-ramp of the 0.2 s width ramps);
* UVD sub-goals: the still stops after the lifts (the hand holds there 0.4 s, any frame of the
  stop is the sub-goal pose; each lift rises away from the next, lower goal).

A boundary's error is its distance to the true instant / stop, in units of the shorter of the
two adjacent true segments (lengths between the truth midpoints); acceptance: <= 5 %.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
pytest.importorskip("cv2")
pytest.importorskip("pybullet")

from emp_ros.testing import REPO_ROOT, bag_poses, launch_graph, stop_launched, unique_domain_id  # noqa: E402

pytestmark = pytest.mark.ros

TOL = 0.05  # boundary error allowed: 5 % of the (shorter adjacent) true segment length
SCENE = REPO_ROOT / "config" / "scenes" / "demo_pick_and_place.yaml"
TAG_CONFIG = REPO_ROOT / "config" / "tags_pick_and_place.yaml"
RECORD_TIMEOUT_S = 300.0  # ~45 s here; the CI machine is ~2x slower
N_EVENTS = 4  # close cube_a, open (box), close cube_b, open (box)


def _graph(bag: Path) -> dict:
    """Sim + controller (holding the arm still) + tracker + recorder, like record_demo.yaml."""
    return {
        "description": "recorded pick-and-place demonstration (test_segmentation_recorded)",
        "on_exit": "stop_all",
        # the tracker may be inside an 800x600 tag detection when the recorder exits, which
        # takes seconds on a loaded machine (a 5 s budget SIGKILLed it at RTF 0.06: exit 1)
        "stop_timeout": 20.0,
        "nodes": [
            {
                "name": "sim",
                "module": "sim.sim_node",
                "parameters": [
                    {
                        "scene": str(SCENE),
                        "mode": "lockstep",
                        "step_hz": 1000.0,
                        "control_decimation": 2,  # the arm only holds still: 500 Hz is plenty
                        "camera_worker": False,  # inline rendering: deterministic frames
                    }
                ],
            },
            {
                "name": "controller",
                "module": "emp_ros.controller_node",
                "parameters": [{"use_sim_time": True}],
            },
            {
                "name": "tracker",
                "module": "emp_ros.tracker_node",
                "parameters": [
                    {
                        "use_sim_time": True,
                        "tag_config": str(TAG_CONFIG),
                        "image_reliable": True,
                        "max_position_std_m": 0.012,
                        "max_rotation_std_deg": 4.0,
                        "max_jump_m": 0.1,  # the hand moves at up to ~0.6 m/s: 60 mm per frame
                    }
                ],
            },
            {
                "name": "recorder",
                "module": "emp_ros.record_demo",
                "args": ["-o", str(bag), "--start-demonstrator", "--until-done", "--ground-truth"],
                "ros_args": ["-p", "use_sim_time:=true"],
                "required": True,
            },
        ],
    }


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("segmentation_recorded")
    out = tmp / "demo_bag"
    graph = tmp / "graph.yaml"
    graph.write_text(yaml.safe_dump(_graph(out)))
    log = tmp / "record.log"
    t0 = time.monotonic()
    proc = launch_graph(graph, unique_domain_id(), log)
    try:
        proc.wait(RECORD_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        stop_launched(proc)
        pytest.fail(
            f"recording did not finish in {RECORD_TIMEOUT_S:g} s:\n"
            + log.read_text(errors="replace")[-4000:]
        )
    stop_launched(proc)  # closes the log
    text = log.read_text(errors="replace")
    assert proc.returncode == 0, text[-4000:]
    print(f"\n[segmentation_recorded] recorded {out} in {time.monotonic() - t0:.1f} s wall")
    return out


@pytest.fixture(scope="module")
def script(bag) -> dict:
    """The scripted demonstration the simulator played, on the recording's clock."""
    from sim.demonstrator import ScriptedDemonstrator
    from sim.scene import load_scene

    scene = load_scene(SCENE)
    spec = scene.demo_gripper.demonstration
    frames = {o.name: np.asarray(o.pose, dtype=float) for o in scene.objects}
    demo = ScriptedDemonstrator(spec, frames, scene.demo_gripper.width)
    gt = bag_poses(bag, "/sim/demo_gripper/tcp_pose")
    assert len(gt) > 100, len(gt)

    def mismatch(offset: float) -> float:
        # the player clamps the script time to [0, duration]: before / after it, the ends
        s = np.clip(gt[:, 0] - offset, 0.0, demo.duration_s)
        P = np.stack([np.interp(s, demo.t, demo.tcp_poses[:, k]) for k in range(3)], axis=1)
        return float(np.mean(np.linalg.norm(P - gt[:, 1:4], axis=1)))

    coarse = np.arange(gt[0, 0] - 2.0, gt[-1, 0] - demo.duration_s + 2.0, 0.01)
    best = coarse[int(np.argmin([mismatch(o) for o in coarse]))]
    fine = np.arange(best - 0.01, best + 0.01, 2.5e-4)
    errs = [mismatch(o) for o in fine]
    offset = float(fine[int(np.argmin(errs))])
    # truth: (kind, first [s], last [s]) on the recording's clock, in time order
    from emp_perception.extract import ExtractionSettings

    closed_below = ExtractionSettings().closed_below
    truth = []
    events = list(demo.events)
    last = len(spec.via_points) - 1
    for i, v in enumerate(spec.via_points):
        arrival = float(demo.arrival_times[i]) + offset
        if v.gripper_width is not None:
            ev = events.pop(0)
            crossing = ev.t_start + (ev.t_end - ev.t_start) * (ev.from_width - closed_below) / (
                ev.from_width - ev.to_width
            )
            truth.append(("close" if ev.closing else "open", crossing + offset, crossing + offset))
        elif v.hold_s > 0.0 and 0 < i < last:
            truth.append(("stop", arrival, arrival + v.hold_s))
    return {"demo": demo, "offset": offset, "mismatch_m": float(min(errs)), "truth": truth}


@pytest.fixture(scope="module")
def extraction(bag):
    from emp_perception.extract import ExtractionSettings, extract_demonstration
    from emp_ros.extract import read_demo_bag

    t0 = time.perf_counter()
    rec = read_demo_bag(bag)
    ex = extract_demonstration(rec, ExtractionSettings(end_at_release=False))
    print(f"[segmentation_recorded] read + extraction: {time.perf_counter() - t0:.2f} s")
    return ex


def test_bag_holds_camera_tracked_poses_and_the_gripper_state(bag):
    from emp_core.io.bag import read_bag_info

    counts = {t.name: t.message_count for t in read_bag_info(bag).topics}
    # 10 Hz camera over a ~14.5 s demonstration plus the still start: ~145 frames
    assert counts["/demo_gripper/pose"] >= 120, counts
    assert counts["/objects/box/pose"] >= 100, counts
    # the cubes are small and hidden in the hand while carried: tracked part of the time
    assert counts["/objects/cube_a/pose"] >= 30 and counts["/objects/cube_b/pose"] >= 30, counts
    assert counts["/demo_gripper/joint_states"] >= 1000, counts
    tracked = bag_poses(bag, "/demo_gripper/pose")
    gt = bag_poses(bag, "/sim/demo_gripper/pose")
    idx = np.clip(np.searchsorted(gt[:, 0], tracked[:, 0] + 1e-6) - 1, 0, len(gt) - 1)
    err = np.linalg.norm(tracked[:, 1:4] - gt[idx, 1:4], axis=1)
    print(
        f"[segmentation_recorded] tracked gripper vs ground truth: median "
        f"{np.median(err) * 1e3:.2f} mm, max {err.max() * 1e3:.2f} mm ({len(err)} frames)"
    )
    assert np.median(err) < 3e-3 and err.max() < 1.5e-2, (np.median(err), err.max())
    assert np.median(err) > 5e-5  # camera-derived, not the ground truth


def test_the_scene_script_is_what_the_simulator_played(script):
    # the truth comes from the script: it must reproduce the recorded ground-truth TCP
    assert script["mismatch_m"] < 2e-4, script["mismatch_m"]
    kinds = [k for k, _, _ in script["truth"]]
    assert kinds == ["close", "stop", "open", "stop", "close", "stop", "open"]


def test_multi_step_extraction_keeps_every_gripper_event(bag, extraction, script):
    from emp_core.data.segmentation import gripper_events
    from emp_perception.extract import extract_demonstration
    from emp_ros.extract import read_demo_bag

    ex = extraction
    assert ex.end_reason == "end of recording"
    assert ex.end_object == "box" and ex.start_object == "robot"
    assert ex.objects["cube_a"].moved and ex.objects["cube_b"].moved
    assert not ex.objects["box"].moved
    demo = ex.demo
    events = gripper_events(demo.gripper)
    assert len(events) == N_EVENTS, events
    assert [bool(demo.gripper[e]) for e in events] == [True, False, True, False]
    # each event within one resampled step (+ the 10 ms joint-state period) of the truth
    t_rec = demo.t + demo.meta["t0"]
    crossings = [a for k, a, _ in script["truth"] if k != "stop"]
    np.testing.assert_allclose(t_rec[events], crossings, atol=0.021)
    # the default (single-step) extraction still ends at the first release
    single = extract_demonstration(read_demo_bag(bag))
    assert single.end_reason == "gripper opened"
    first_open = next(ev for ev in script["demo"].events if not ev.closing)
    assert abs(single.t_end - (first_open.t_start + script["offset"])) < 0.02


def _boundary_errors(found_s, truth, t_first, t_last):
    """(errors, centre offsets) of found boundaries [s] in units of the true segment lengths."""
    lo = np.array([a for _, a, _ in truth])
    hi = np.array([b for _, _, b in truth])
    mid = 0.5 * (lo + hi)
    seg_len = np.diff(np.concatenate([[t_first], mid, [t_last]]))
    scale = np.minimum(seg_len[:-1], seg_len[1:])
    err = np.maximum(np.maximum(lo - found_s, found_s - hi), 0.0) / scale
    return err, (found_s - mid) / scale, scale


@pytest.mark.parametrize("embedding", ["object_relative", "position"])
def test_sub_goal_boundaries_within_5_percent_of_the_segment_length(extraction, script, embedding):
    from emp_core.data.segmentation import segment_demonstration, split_demonstration

    ex = extraction
    demo = ex.demo
    # the tracked objects where they stood before the motion (static, as emp-learn-multistep
    # takes them)
    objects = {k: o.pose_start for k, o in ex.objects.items() if o.pose_start is not None}
    assert set(objects) == {"cube_a", "cube_b", "box"}
    segments = segment_demonstration(demo, embedding=embedding, objects=objects)
    reasons = [s.reason for s in segments]
    assert reasons == ["gripper", "uvd", "gripper", "uvd", "gripper", "uvd", "gripper", "end"]
    closed_after = [True, True, False, False, True, True, False, False]
    assert [s.gripper_after for s in segments] == closed_after
    t_rec = demo.t + demo.meta["t0"]
    found = t_rec[[s.goal_index for s in segments[:-1]]]
    truth = script["truth"]
    err, centre, scale = _boundary_errors(found, truth, t_rec[0], t_rec[-1])
    lines = [
        f"  {kind:5s} truth [{a:6.3f}, {b:6.3f}] s  found {f:6.3f} s  error {100 * e:4.1f} %"
        f"  (from the centre {100 * c:+5.1f} % of {s:.2f} s)"
        for (kind, a, b), f, e, c, s in zip(truth, found, err, centre, scale, strict=True)
    ]
    print(f"[segmentation_recorded] {embedding}: boundaries\n" + "\n".join(lines))
    assert np.all(err <= TOL), err
    parts = split_demonstration(demo, segments)
    assert sum(p.n_samples for p in parts) == demo.n_samples + len(parts) - 1


def test_end_at_release_must_be_a_bool():
    from emp_core.exceptions import InvalidInputError
    from emp_perception.extract import ExtractionSettings

    with pytest.raises(InvalidInputError, match="end_at_release: expected a bool"):
        ExtractionSettings(end_at_release="no")

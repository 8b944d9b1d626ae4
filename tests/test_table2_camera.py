"""Table II demonstrations through the simulated camera (benchmarks/table2/camera.py, issue 8).

* The tagged scenes hold exactly the objects of the untagged scenes the trials run in.
* ONE task's scripted demonstration (book placing), played with the tagged handheld gripper,
  rendered by the scene camera and tracked by the tag tracker in-process, then extracted
  (``end_at_release=False``): the camera-derived TCP stays within a stated tolerance of the
  TCP the hand was placed at, keeps both gripper events at their time, and the tracked object
  poses are where the scene put them.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("pybullet")

#: [m] camera-derived TCP against the placed TCP: median / 95th percentile / max over the cleaned
#: demonstration (measured here at 5 Hz: 4.0 / 10.8 / 13.6 mm; at the scene's 10 Hz, as the
#: harness records: 3.9 / 7.1 / 8.5 mm; the camera2base from the base reference cube is ~4 mm
#: off, a bias common to every tracked body)
DEMO_MEDIAN_M = 0.006
DEMO_P95_M = 0.015
DEMO_MAX_M = 0.020
OBJECT_M = 0.008  # [m] tracked object poses against the scene's (measured 2-4 mm)
CAMERA_RATE_HZ = 5.0  # [Hz] half the scene camera's rate: keeps the test < 60 s (31-46 s here
# with other jobs on both cores)


def _objects(scene):
    return [(o.name, o.shape, np.round(np.asarray(o.pose), 9).tolist(), o.mass, o.is_static,
             repr(getattr(o, "size", None)), repr(getattr(o, "parts", None)))
            for o in scene.objects]


@pytest.mark.parametrize("task, untagged", [("book", "table2_book"),
                                            ("cube_pouring", "table2_pouring"),
                                            ("pick_and_place", "pick_and_place")])
def test_tagged_scenes_hold_the_untagged_objects(task, untagged):
    from benchmarks.table2.camera import TAGGED_SCENES
    from sim.scene import load_scene, resolve_scene_path

    tagged = load_scene(resolve_scene_path(TAGGED_SCENES[task]))
    plain = load_scene(resolve_scene_path(untagged))
    assert _objects(tagged) == _objects(plain)
    assert tagged.camera is not None and tagged.demo_gripper is not None
    assert plain.tags is None and plain.demo_gripper is None


@pytest.fixture(scope="module")
def book():
    from benchmarks.table2 import common as T
    from benchmarks.table2.camera import TAGGED_SCENES, extract, record_demonstration, task_motion

    motion, nominal, graspable, radius = task_motion("book")
    t0 = time.perf_counter()
    cam = record_demonstration(T.load_task_scene(TAGGED_SCENES["book"]), motion, nominal,
                               graspable=graspable, grasp_radius=radius,
                               camera_rate_hz=CAMERA_RATE_HZ)
    ex, objects = extract(cam)
    print(f"\n[table2_camera] book recorded + extracted in {time.perf_counter() - t0:.1f} s wall")
    return motion, nominal, cam, ex, objects


def test_camera_derived_book_demo_follows_the_placed_tcp(book):
    from benchmarks.table2.camera import compare_with_script

    motion, nominal, cam, ex, objects = book
    r = compare_with_script(cam, ex, [])
    print(f"[table2_camera] tracked TCP {r['tracked_tcp_mm']} mm, demo {r['demo_mm']} mm, "
          f"{r['demo_deg']} deg, tracked frames {r['tracked']} of {r['frames']}")
    assert r["tracked"]["demo_gripper"] >= 0.9 * r["frames"], r["tracked"]
    assert r["demo_mm"]["median"] < DEMO_MEDIAN_M * 1e3, r["demo_mm"]
    assert r["demo_mm"]["p95"] < DEMO_P95_M * 1e3, r["demo_mm"]
    assert r["demo_mm"]["max"] < DEMO_MAX_M * 1e3, r["demo_mm"]
    assert r["demo_deg"]["max"] < 3.0, r["demo_deg"]
    assert r["demo_mm"]["median"] > 0.05  # camera-derived, not the placed TCP itself
    # the whole script is in the demonstration (it rests 0.3 s at its first and last pose)
    t0 = ex.demo.meta["t0"]
    assert t0 <= cam.script_start_s + 0.35, t0
    assert t0 + ex.demo.t[-1] >= cam.script_start_s + motion.duration_s - 0.35, ex.demo.t[-1]


def test_camera_derived_book_demo_keeps_both_gripper_events(book):
    from emp_core.data.segmentation import gripper_events
    from emp_perception.extract import ExtractionSettings

    motion, _, cam, ex, _ = book
    assert ex.end_reason == "end of recording"
    demo = ex.demo
    events = gripper_events(demo.gripper)
    assert [bool(demo.gripper[e]) for e in events] == [True, False]
    # the script's crossings of the closed threshold, on the recording's clock
    thr = ExtractionSettings().closed_below
    w = np.asarray(motion.widths)
    cross = np.flatnonzero((w[:-1] < thr) != (w[1:] < thr)) + 1
    truth = motion.t[cross] + cam.script_start_s
    np.testing.assert_allclose(demo.t[events] + demo.meta["t0"], truth, atol=0.021)


def test_the_holds_at_the_grasp_and_the_release_are_still_in_the_demo(book):
    """The hand rests 1 s at the grasp and at the release (the gripper closing / opening):
    both holds are pauses the extraction replaced by their mean pose, so the cleaned
    demonstration does not jitter around the sub-goals there (the jitter left the pouring
    policy a weak final approach that stalled 1.4 cm short, 0/3 ID)."""
    from emp_core.data.segmentation import gripper_events

    _, _, _, ex, _ = book
    demo = ex.demo
    t = demo.t + demo.meta["t0"]
    speed = np.linalg.norm(demo.velocities(), axis=1)
    for e in gripper_events(demo.gripper):
        inside = [(a, b) for a, b in ex.pauses if a < t[e] < b]
        assert len(inside) == 1, (t[e], ex.pauses)
        a, b = inside[0]
        assert b - a > 0.5, (a, b)
        core = (t > a + 0.15) & (t < b - 0.15)
        assert speed[core].max() < 0.01, speed[core].max()


def test_tracked_objects_are_where_the_scene_put_them(book):
    from benchmarks.table2.camera import _pose_errors

    _, nominal, _, ex, objects = book
    assert set(objects) == {"book", "rack"}
    assert ex.objects["book"].moved and not ex.objects["rack"].moved
    for name in objects:
        dp, dr = _pose_errors(objects[name], nominal[name])
        assert dp[0] < OBJECT_M and np.rad2deg(dr[0]) < 2.0, (name, dp, dr)


def test_hand_motion_checks_its_input():
    from benchmarks.table2.camera import HandMotion
    from emp_core.exceptions import InvalidInputError

    P = np.tile([0.4, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0], (3, 1))
    with pytest.raises(InvalidInputError, match="expected increasing"):
        HandMotion([0.0, 0.0, 1.0], P, [0.08] * 3)
    with pytest.raises(InvalidInputError, match="expected poses"):
        HandMotion([0.0, 0.5, 1.0], P[:2], [0.08] * 3)
    m = HandMotion([0.0, 0.5, 1.0], P, [0.08, 0.04, 0.08])
    assert m.state(0.25)[1] == pytest.approx(0.06)
    assert m.state(5.0)[1] == pytest.approx(0.08)


def test_recording_needs_a_camera_and_a_demo_gripper():
    from benchmarks.table2 import common as T
    from benchmarks.table2.camera import HandMotion, record_demonstration
    from emp_core.exceptions import InvalidInputError

    P = np.tile([0.4, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0], (2, 1))
    with pytest.raises(InvalidInputError, match="needs tags, a camera and a demo_gripper"):
        record_demonstration(T.load_task_scene("table2_book"), HandMotion([0.0, 1.0], P, [0.08] * 2), {},
                             graspable=("book",))

"""Table II live (benchmarks.table2.live): scenarios, the harness camera, the reaction clock, the
table, and a short smoke of one trial through the real nodes with the camera in the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest


def test_scenarios_are_seeded_and_inside_their_documented_ranges():
    from benchmarks.table2.live import draw_trial
    from benchmarks.table2.live_scenario import MOTION_RANGES, PUSH_TIME_S

    for task, r in MOTION_RANGES.items():
        for trial in range(3):
            s1, layout1, sc1 = draw_trial(task, 0, trial)
            s2, layout2, sc2 = draw_trial(task, 0, trial)
            assert s1 == s2 and sc1 == sc2
            m, p = sc1.motion, sc1.push
            assert m.object == r["object"]
            assert r["distance_m"][0] - 1e-9 <= m.distance <= r["distance_m"][1] + 1e-9
            assert abs(math.degrees(m.dyaw)) <= r["yaw_deg"] + 1e-9
            assert 0.0 < m.speed <= 0.05 + 1e-12  # up to 5 cm/s
            assert PUSH_TIME_S[0] <= p.t_s <= PUSH_TIME_S[1]
            assert np.linalg.norm(p.force) == pytest.approx(15.0)
            assert p.duration_s == pytest.approx(0.5)
            start = np.asarray(layout1[m.object])
            end = m.pose_at(start, m.duration_s + 1.0)
            assert np.linalg.norm(end[:2] - start[:2]) == pytest.approx(m.distance, abs=1e-9)
            half = m.pose_at(start, 0.5 * m.duration_s)
            assert np.linalg.norm(half[:2] - start[:2]) == pytest.approx(0.5 * m.distance)
    assert draw_trial("book", 0, 0)[2] != draw_trial("book", 0, 1)[2]


def test_a_motion_the_robot_cannot_follow_is_drawn_again():
    """draw_scenario's ``reachable``: an accepted first draw is the draw without it; a refused
    one is drawn again and the reason kept. The first live run's book trial 8 (rack moved so
    that the pre-place pose was 10 cm from the base axis, no IK solution) is drawn again."""
    from benchmarks.table2.live import draw_trial, keyposes_reachable
    from benchmarks.table2.live_scenario import MAX_MOTION_DRAWS, draw_scenario
    from emp_core.exceptions import InvalidInputError

    layout = {"rack": np.array([0.5, -0.25, 0.0, 0.0, 0.0, 0.0, 1.0])}
    plain = draw_scenario("book", np.random.default_rng(3), layout)
    assert draw_scenario("book", np.random.default_rng(3), layout, lambda p: None) == plain
    refusals = []

    def refuse_first(pose):
        refusals.append(pose)
        return "refused" if len(refusals) == 1 else None

    again = draw_scenario("book", np.random.default_rng(3), layout, refuse_first)
    assert again.redrawn == ("refused",) and again.motion != plain.motion
    assert again.as_dict()["motions_redrawn"] == ["refused"]
    assert np.allclose(refusals[0], plain.motion.pose_at(layout["rack"], 1e9))
    with pytest.raises(InvalidInputError, match="no reachable book motion"):
        draw_scenario("book", np.random.default_rng(3), layout, lambda p: "never")
    assert len(refusals) == 2 and MAX_MOTION_DRAWS > 1

    _, layout8, sc8 = draw_trial("book", 0, 8)
    assert len(sc8.redrawn) == 1 and "segment 1 end keypose" in sc8.redrawn[0], sc8.redrawn
    m = sc8.motion
    assert keyposes_reachable("book", "rack", m.pose_at(layout8["rack"], m.duration_s)) is None


def test_yaw_rotate_turns_about_the_vertical():
    from benchmarks.table2.common import yaw_of, yaw_quat
    from benchmarks.table2.live_scenario import yaw_rotate

    pose = np.r_[0.5, -0.2, 0.0, yaw_quat(0.3)]
    out = yaw_rotate(pose, 0.25)
    assert yaw_of(out[3:]) == pytest.approx(0.55)
    assert np.allclose(out[:3], pose[:3])
    assert np.allclose(pose[3:], yaw_quat(0.3))  # the input is not changed


def test_windows_render_the_same_pixels_as_the_full_frame():
    from benchmarks.table2.common import load_task_scene
    from benchmarks.table2.live import LIVE_SCENES, draw_trial
    from benchmarks.table2.live_camera import BACKGROUND, LiveCamera
    from benchmarks.table2.tasks import get_task
    from emp_core.robot.fr3 import Q_HOME
    from sim.robot import FrankaSim

    scene = load_task_scene(LIVE_SCENES["pick_and_place"])
    task = get_task("pick_and_place")
    _, layout, _ = draw_trial("pick_and_place", 0, 0)
    with FrankaSim(scene, q_init=np.asarray(Q_HOME)) as sim:
        for n, p in layout.items():
            sim.set_object_pose(n, p)
        full = LiveCamera(scene, sim, task.policy_objects, windows=False)
        win = LiveCamera(scene, sim, task.policy_objects)
        try:
            a, b = full.render(), win.render()
            rects = win._window_rects()
        finally:
            full.close()
            win.close()
    assert a.shape == b.shape == (scene.camera.height, scene.camera.width, 3)
    assert len(rects) >= 2
    inside = np.zeros(a.shape[:2], dtype=bool)
    for u0, v0, u1, v1 in rects:
        inside[v0:v1, u0:u1] = True
    same = np.all(a == b, axis=2)
    assert same[inside].mean() > 0.995  # a few edge pixels may round differently
    assert np.all(b[~inside] == BACKGROUND)
    assert inside.mean() < 0.25  # the point: most of the frame is not rendered


def test_reaction_clock_pairs_each_served_policy_with_its_pose_stamp():
    from emp_core.control.reaction import ReactionClock

    class Result:
        def __init__(self, policy):
            self.policy = policy

    class Adapter:
        extra = "read through"

        def adapt(self, poses, robot_pose=None):
            return Result(object())

    clock = ReactionClock(Adapter())
    assert clock.extra == "read through"
    poses = {"box": np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])}
    clock.note_stamp(1.000)
    clock.submitted(poses)
    poses["box"][0] = 9.0  # the clock keeps its own copy
    res = clock.adapt({"box": np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])})
    clock.served(res.policy, 1.120)
    clock.served(res.policy, 1.125)  # the same policy again: no new sample
    st = clock.status()
    assert st["reaction_samples"] == "1"
    assert float(st["reaction_ms_p50"]) == pytest.approx(120.0)
    assert st["reaction_recent"] == "1.0000:1.1200"
    assert clock.status()["reaction_recent"] == ""  # reported once
    other = clock.adapt({"box": np.zeros(7)})  # never submitted: no stamp, no sample
    clock.served(other.policy, 2.0)
    assert clock.status()["reaction_samples"] == "1"
    with pytest.raises(ValueError, match="history"):
        ReactionClock(Adapter(), history=0)


def test_summary_has_the_issue_schema():
    from benchmarks.table2.live import summarize

    rows = [
        {"task": "book", "method": "emp", "success": True, "reasons": [], "rtf": 0.2,
         "reaction_latency_ms": 80.0, "frame_to_twist_ms": [50.0, 60.0]},
        {"task": "book", "method": "emp", "success": False, "rtf": 0.3,
         "reasons": ["note: x", "timeout in segment 2 (error 3.1 cm)"],
         "reaction_latency_ms": 120.0, "frame_to_twist_ms": [70.0]},
        {"task": "book", "method": "baseline", "success": True, "reasons": [], "rtf": 0.25,
         "reaction_latency_ms": 2000.0, "frame_to_twist_ms": [900.0]},
    ]
    t = summarize(rows)
    m = t["_meta"]
    assert (m["pose_source"], m["moving_objects"], m["push"]) == ("tracker", True, True)
    assert m["rtf"] == pytest.approx(0.25)
    assert set(m["reaction_latency_ms"]) >= {"p50", "p99"}
    # the headline latencies are EMP's; each method's are beside them
    assert m["reaction_latency_ms"]["p50"] == pytest.approx(100.0)
    assert m["frame_to_twist_ms"]["n"] == 3
    by = m["latency_ms_by_method"]
    assert by["baseline"]["reaction"]["p50"] == pytest.approx(2000.0)
    assert by["emp"]["reaction"] == m["reaction_latency_ms"]
    assert t["book"]["emp"] == {"success": 1, "trials": 2,
                                "failures": {"timeout in segment #": 1}}


@pytest.mark.ros
@pytest.mark.timeout(240)
def test_live_smoke_one_short_pouring_trial_reads_the_tracker_and_reacts():
    """2.5 s of simulated time of one pouring trial: the pot starts moving at 0.3 s, the arm
    is pushed at 0.6 s; the tracker's poses reach the policy and it reacts."""
    import dataclasses

    from benchmarks.table2.live import CAMERA_HZ, draw_trial, run_trial_live

    seed, layout, sc = draw_trial("cube_pouring", 0, 0)
    sc = dataclasses.replace(sc, motion=dataclasses.replace(sc.motion, delay_s=0.3),
                             push=dataclasses.replace(sc.push, t_s=0.6))
    r = run_trial_live("cube_pouring", layout, "emp", sc, seed=seed, t_max=2.5)
    assert r["time_s"] >= 2.45, r["reasons"]
    assert r["frames"] == pytest.approx(r["time_s"] * CAMERA_HZ, abs=2)
    assert r["motion_onset_s"] == pytest.approx(0.3, abs=0.01)
    assert r["pushed_at_s"] == pytest.approx(0.6, abs=0.01)
    pot = r["perception"]["pot"]
    assert pot["published"] >= 0.5 * r["frames"]  # the pot is in view all along
    assert pot["err_mm_p50"] < 10.0  # tracked, not ground truth: small but nonzero errors
    assert pot["err_mm_p50"] > 0.0
    assert r["reaction_latency_ms"] is not None and 0.0 < r["reaction_latency_ms"] < 1000.0
    assert r["frame_to_twist_ms"] and min(r["frame_to_twist_ms"]) > 0.0
    assert 0.0 < r["rtf"] <= 1.05

"""The scripted demonstrator and the tagged demonstration gripper in the simulator (ROS-free)."""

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
from emp_core.geometry.rotations import quaternion_distance
from sim.demonstrator import DemoNoise, ScriptedDemonstrator, ViaPoint
from sim.scene import SceneError, load_scene, scene_from_dict

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "config" / "scenes" / "demo_book_placing.yaml"
IDENTITY = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def scene():
    return load_scene(SCENE)


def _frames(scene):
    return {o.name: np.array(o.pose) for o in scene.objects}


def test_noise_free_script_meets_its_via_points_and_timing(scene):
    spec = replace(scene.demo_gripper.demonstration, noise=DemoNoise.none())
    d = ScriptedDemonstrator(spec, _frames(scene), 0.08)
    vps = spec.via_points
    expected = np.cumsum([0.0] + [v.duration_s for v in vps[1:]]) + np.cumsum(
        [0.0] + [v.hold_s for v in vps[:-1]]
    )
    np.testing.assert_allclose(d.arrival_times, expected, atol=1e-12)
    assert d.duration_s == pytest.approx(expected[-1] + vps[-1].hold_s, abs=2.0 / spec.rate_hz)
    for v, t, placed in zip(vps, d.arrival_times, d.via_point_poses, strict=True):
        frame = IDENTITY if v.frame == "fr3_link0" else _frames(scene)[v.frame]
        np.testing.assert_allclose(placed[:3], compose_poses(frame, v.pose)[:3], atol=1e-12)
        pose, _ = d.state(t)
        assert np.linalg.norm(pose[:3] - placed[:3]) < 1e-9
        assert quaternion_distance(pose[3:], placed[3:]) < 1e-6
    # still where it holds or works the gripper, moving through the other via-points
    speed = np.linalg.norm(np.gradient(d.tcp_poses[:, :3], d.t, axis=0), axis=1)
    for v, t in zip(vps, d.arrival_times, strict=True):
        s = speed[min(int(round(t * spec.rate_hz)), speed.size - 1)]
        if v.hold_s > 0 or v.gripper_width is not None:
            assert s < 1e-3
        else:
            assert s > 0.05
    # gripper: closes to 0.03 m on the book, opens to 0.08 m in the rack, at the set speed
    assert len(d.events) == 2 and d.events[0].closing and not d.events[1].closing
    assert d.events[0].t_end - d.events[0].t_start == pytest.approx(0.05 / spec.gripper_speed)
    assert d.state(d.events[0].t_end + 0.01)[1] == pytest.approx(0.03)
    assert d.widths[-1] == pytest.approx(0.08)
    # smooth: bounded accelerations (a human hand, not a step)
    acc = np.linalg.norm(
        np.gradient(np.gradient(d.tcp_poses[:, :3], d.t, axis=0), d.t, axis=0), axis=1
    )
    assert acc.max() < 5.0


@pytest.mark.parametrize("last_hold_s", [0.3, 0.3004, 0.3006])
def test_the_script_ends_at_its_last_via_point(scene, last_hold_s):
    """The sample count is rounded up, so the last sample can lie up to one period past the
    script's end: it must hold the last via-point (it kept the FIRST one, a jump back)."""
    spec = replace(scene.demo_gripper.demonstration, noise=DemoNoise.none())
    vps = (*spec.via_points[:-1], replace(spec.via_points[-1], hold_s=last_hold_s))
    d = ScriptedDemonstrator(replace(spec, via_points=vps), _frames(scene), 0.08)
    np.testing.assert_allclose(d.tcp_poses[-1], d.via_point_poses[-1], atol=1e-9)
    steps = np.linalg.norm(np.diff(d.tcp_poses[:, :3], axis=0), axis=1)
    assert steps.max() < 0.5 / spec.rate_hz  # < 0.5 m/s between any two samples
    np.testing.assert_allclose(d.state(d.duration_s)[0], d.via_point_poses[-1], atol=1e-9)


def test_noise_is_seeded_bounded_and_human_sized(scene):
    spec = scene.demo_gripper.demonstration
    a = ScriptedDemonstrator(spec, _frames(scene))
    b = ScriptedDemonstrator(spec, _frames(scene))
    c = ScriptedDemonstrator(replace(spec, seed=7), _frames(scene))
    np.testing.assert_array_equal(a.tcp_poses, b.tcp_poses)
    n = min(a.t.size, c.t.size)  # the timing varies too
    assert a.t.size != c.t.size or not np.allclose(a.tcp_poses[:n], c.tcp_poses[:n])
    clean = ScriptedDemonstrator(replace(spec, noise=DemoNoise.none()), _frames(scene))
    # while holding at the first via-point only tremor moves the hand: ~tremor_m per axis
    hold = a.t < spec.via_points[0].hold_s - 0.05
    std = np.std(a.tcp_poses[hold, :3] - a.tcp_poses[hold, :3].mean(axis=0), axis=0)
    assert np.all(std > 0.3 * spec.noise.tremor_m) and np.all(std < 3.0 * spec.noise.tremor_m), std
    # via-points placed within a few standard deviations of the script
    d = np.linalg.norm(a.via_point_poses[:, :3] - clean.via_point_poses[:, :3], axis=1)
    assert np.all(d < 5 * math.sqrt(3) * spec.noise.placement_m) and np.any(d > 0)
    # the path deviates from the clean one by centimetres at most (bulge + drift), not decimetres
    # (distance of every 10th sample from the clean path: the timing differs too)
    P, C = a.tcp_poses[::10, :3], clean.tcp_poses[:, :3]
    dev = np.min(np.linalg.norm(P[:, None, :] - C[None, :, :], axis=2), axis=1)
    assert 1e-3 < dev.max() < 0.04, dev.max()


def test_scene_validation_of_the_demo_gripper(scene, tmp_path):
    data = yaml.safe_load(SCENE.read_text())
    data["tags"] = str(REPO / "config" / "tags.yaml")

    def load(d):
        return scene_from_dict(d, SCENE.parent)

    assert load(data).demo_gripper.demonstration is not None
    bad = yaml.safe_load(yaml.safe_dump(data))
    bad["demo_gripper"]["demonstration"]["via_points"][1]["frame"] = "shelf"
    with pytest.raises(SceneError, match=r"via-point frames \['shelf'\] are not scene objects"):
        load(bad)
    bad = yaml.safe_load(yaml.safe_dump(data))
    bad["demo_gripper"]["demonstration"]["via_points"][1]["duration_s"] = 0.0
    with pytest.raises(SceneError, match=r"via_points\[1\]: duration_s must be > 0"):
        load(bad)
    bad = yaml.safe_load(yaml.safe_dump(data))
    bad["demo_gripper"]["demonstration"]["noise"]["wobble"] = 1.0
    with pytest.raises(SceneError, match=r"noise: unknown keys \['wobble'\]"):
        load(bad)
    bad = yaml.safe_load(yaml.safe_dump(data))
    bad["demo_gripper"]["demonstration"]["start"] = "now"
    with pytest.raises(SceneError, match="start: expected one of"):
        load(bad)
    bad = yaml.safe_load(yaml.safe_dump(data))
    del bad["tags"]
    with pytest.raises(SceneError, match="needs a tag config"):
        load(bad)
    bad = yaml.safe_load(yaml.safe_dump(data))
    bad["tags"] = "nowhere.yaml"
    with pytest.raises(SceneError, match="tag config file not found"):
        load(bad)
    with pytest.raises(SceneError, match="width: expected a number in"):
        ViaPoint(pose=[0, 0, 0, 0, 0, 0, 1], gripper_width=0.5)
    with pytest.raises(InvalidInputError, match="unknown frames"):
        ScriptedDemonstrator(
            scene.demo_gripper.demonstration, {"book": np.array([0, 0, 0, 0, 0, 0, 1.0])}
        )


needs_sim = pytest.mark.skipif(
    importlib.util.find_spec("pybullet") is None or importlib.util.find_spec("cv2") is None,
    reason="needs pybullet and opencv",
)


@needs_sim
def test_player_carries_the_book_into_the_rack_and_the_camera_tracks_the_gripper(scene):
    from emp_perception.tags import CameraModel, FusionSettings, TagTracker
    from sim.demonstrator import DemonstrationPlayer
    from sim.robot import FrankaSim

    sim = FrankaSim(scene)
    try:
        demo = ScriptedDemonstrator(
            scene.demo_gripper.demonstration, _frames(scene), scene.demo_gripper.width
        )
        player = DemonstrationPlayer(sim, demo)
        assert player.state == "waiting"
        for _ in range(100):  # nothing happens before the trigger
            sim.command_torque(sim.gravity_torque())
            sim.step(5)
            player.update(sim.time)
        assert player.state == "waiting"
        np.testing.assert_allclose(sim.demo_gripper_state()[0], demo.state(0.0)[0])
        assert player.start(sim.time) and not player.start(sim.time)
        t0 = sim.time
        book2tcp = None
        cam = scene.camera
        camera = CameraModel(K=cam.K, width=cam.width, height=cam.height)
        # uncertainty gates as in config/graphs/record_demo.yaml (this camera is ~0.8 m away)
        fusion = FusionSettings(max_position_std_m=0.012, max_rotation_std_rad=math.radians(4.0))
        tracker = TagTracker(sim.tag_config, fusion=fusion, filter_factory=lambda: None)
        errors = []
        while player.state != "done":
            sim.command_torque(sim.gravity_torque())
            sim.step(5)
            player.update(sim.time)
            s = sim.time - t0
            tcp = sim.demo_gripper_state()[0]
            if sim.held_object == "book":
                rel = relative_pose(sim.object_pose("book"), tcp)
                book2tcp = rel if book2tcp is None else book2tcp
                assert np.linalg.norm(rel[:3] - book2tcp[:3]) < 1e-6  # carried rigidly
            if abs(s - 2.5) < 0.0026 or abs(s - 4.6) < 0.0026:  # two frames: carrying, placing
                res = tracker.process(sim.render_camera(), camera, stamp=s)
                r = res.bodies["demo_gripper"]
                assert r.state == "tracked", r.reason
                errors.append(np.linalg.norm(r.pose[:3] - sim.demo_gripper_body_pose()[:3]))
        assert book2tcp is not None and sim.held_object is None
        assert len(errors) == 2 and max(errors) < 5e-3, errors
        # released into the middle slot: it settles upright between the dividers
        for _ in range(500):
            sim.command_torque(sim.gravity_torque())
            sim.step(2)
        book_in_rack = relative_pose(sim.object_pose("book"), sim.object_pose("rack"))
        assert abs(book_in_rack[1] + 0.002) < 0.012 and abs(book_in_rack[2] - 0.12) < 0.01, (
            book_in_rack
        )
        assert quaternion_distance(book_in_rack[3:], [0, 0, 0, 1]) < math.radians(10.0)
    finally:
        sim.close()


@needs_sim
def test_render_worker_mirrors_the_demo_gripper(scene):
    from sim.render_worker import RenderWorker
    from sim.robot import FrankaSim

    sim = FrankaSim(scene)
    worker = RenderWorker(scene, sim.urdf_path)
    try:
        pose = compose_poses(_frames(scene)["rack"], np.array([0.0, 0.0, 0.35, 1.0, 0.0, 0.0, 0.0]))
        sim.set_demo_gripper(pose, 0.05)
        inline = sim.render_camera()
        assert worker.request(7, sim.dof_positions(), sim.object_poses(), sim.demo_gripper_state())
        res = worker.poll(30.0)
        assert res is not None and res.stamp_ns == 7
        mirrored = np.frombuffer(res.rgb, dtype=np.uint8).reshape(inline.shape)
        assert np.mean(mirrored != inline) < 1e-3
        # and the gripper is in the picture: it differs from a frame without it
        assert worker.request(
            8, sim.dof_positions(), sim.object_poses(), (np.array([0, 0, -5.0, 0, 0, 0, 1]), 0.05)
        )
        res = worker.poll(30.0)
        without = np.frombuffer(res.rgb, dtype=np.uint8).reshape(inline.shape)
        assert np.mean(without != inline) > 0.005
    finally:
        worker.close()
        sim.close()

"""AprilTag tracking without ROS: config, camera conventions, detection, fusion, filter, bad input.

Images are rendered in a PyBullet DIRECT client (benchmarks.tracking.TagScene) with the
tag bodies of config/tags.yaml; ground truth comes from the same client.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
pb = pytest.importorskip("pybullet")

from benchmarks.tracking import (  # noqa: E402
    TagScene,
    _table_pose,
    accuracy_trials,
    default_camera,
    look_at,
    pose_error,
    random_view,
)
from emp_core.geometry.rotations import (  # noqa: E402
    invert_transform,
    matrix_from_quaternion,
    pose_from_transform,
    quaternion_from_rotvec,
    transform_from_pose,
)
from emp_perception.bodies import (  # noqa: E402
    FACES,
    TagBody,
    TagConfig,
    TagConfigError,
    TagSpec,
    default_tag_config_path,
    load_tag_config,
    tag2body_from_face,
    tag_config_from_dict,
)
from emp_perception.filters import PoseFilter  # noqa: E402
from emp_perception.tags import (  # noqa: E402
    CameraModel,
    TagDetection,
    TagDetector,
    TagTracker,
    estimate_body,
    project_body_corners,
    tag_pose_candidates,
)
from sim.tags import (  # noqa: E402
    degrade_image,
    intrinsics_from_projection_matrix,
    project_points_gl,
    projection_matrix_from_intrinsics,
    render_camera,
    tag_image,
    view_matrix_from_camera_pose,
)

POS_TOL_M = 0.005
ROT_TOL_RAD = math.radians(2.0)


@pytest.fixture(scope="module")
def config() -> TagConfig:
    return load_tag_config(default_tag_config_path())


@pytest.fixture(scope="module")
def scene(config):
    s = TagScene(config, bodies=("book", "rack", "base_ref"), table=False)
    yield s
    s.close()


def _view_of(scene: TagScene, name: str, seed: int, distance=(0.5, 0.8)):
    """Place ``name`` on the table at a random pose; a random camera looking at it."""
    rng = np.random.default_rng(seed)
    for other in scene.bodies:
        scene.hide(other)
    T = _table_pose(rng, name)
    scene.set_pose(name, T)
    C, _ = random_view(rng, T[:3, 3], distance=distance)
    return C


def _front_view(scene: TagScene, distance: float = 0.6, yaw_deg: float = 20.0):
    """The book upright, its -y face (tags 20, 21) and +x end towards the camera."""
    for other in scene.bodies:
        scene.hide(other)
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion(quaternion_from_rotvec([0.0, 0.0, math.radians(yaw_deg)]))
    T[:3, 3] = [0.5, 0.0, 0.11]
    scene.set_pose("book", T)
    eye = T[:3, 3] + distance * np.array([0.3, -0.9, 0.35]) / np.linalg.norm([0.3, -0.9, 0.35])
    return look_at(eye, T[:3, 3]), T


# ---------------------------------------------------------------------------- config


def test_bundled_config_has_objects_gripper_and_reference(config):
    assert {"book", "rack", "demo_gripper", "base_ref"} <= set(config.body_names)
    assert config.base_reference is not None and config.base_reference.body == "base_ref"
    # relative by default: they resolve in the tracker's namespace
    assert config.body("demo_gripper").topic == "demo_gripper/pose"
    assert config.body("book").topic == "objects/book/pose"
    ids = [t.id for b in config.bodies for t in b.tags]
    assert len(ids) == len(set(ids))


def test_face_frames_are_right_handed_and_point_out():
    for face, R in FACES.items():
        assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
        axis = {"x": 0, "y": 1, "z": 2}[face[1]]
        normal = np.zeros(3)
        normal[axis] = 1.0 if face[0] == "+" else -1.0
        assert np.allclose(R[:, 2], normal), face
    # Side faces are upright: tag y is body +z.
    assert np.allclose(tag2body_from_face("-y", [0, 0, 0])[:3, 1], [0, 0, 1])
    T = tag2body_from_face("+x", [0.1, 0.0, 0.0], spin_deg=90.0)
    assert np.allclose(T[:3, 0], [0, 0, 1]) and np.allclose(T[:3, 3], [0.1, 0, 0])


@pytest.mark.parametrize(
    "data, match",
    [
        (
            {
                "bodies": [
                    {
                        "name": "a",
                        "tags": [{"id": 1, "size": 0.05, "face": "+q", "position": [0, 0, 0]}],
                    }
                ]
            },
            "face must be one of",
        ),
        (
            {
                "bodies": [
                    {
                        "name": "a",
                        "tags": [{"id": 1, "size": 0.05, "face": "+x", "position": [0, 0, 0]}],
                    },
                    {
                        "name": "b",
                        "tags": [{"id": 1, "size": 0.05, "face": "+x", "position": [0, 0, 0]}],
                    },
                ]
            },
            "tag id 1 is used by both",
        ),
        (
            {
                "bodies": [
                    {
                        "name": "a",
                        "tags": [{"id": 1, "size": -0.05, "face": "+x", "position": [0, 0, 0]}],
                    }
                ]
            },
            "size: expected 0 < size",
        ),
        (
            {
                "bodies": [
                    {
                        "name": "a",
                        "tags": [{"id": 900, "size": 0.05, "face": "+x", "position": [0, 0, 0]}],
                    }
                ]
            },
            "expected 0..586",
        ),
        (
            {"bodies": [{"name": "a", "tags": [{"id": 1, "size": 0.05}]}]},
            "needs 'tag2body' or 'face'",
        ),
        ({"bodies": [{"name": "a", "colour": 1, "tags": []}]}, "unknown keys"),
        (
            {
                "base_reference": {"body": "a", "body2base": [0, 0, 0, 0, 0, 0, 1]},
                "bodies": [
                    {
                        "name": "a",
                        "tags": [{"id": 1, "size": 0.05, "face": "+x", "position": [0, 0, 0]}],
                    }
                ],
            },
            "must have role 'reference'",
        ),
        ({"version": 2, "bodies": []}, "unsupported version"),
        (
            {
                "bodies": [
                    {
                        "name": "a",
                        "tags": [{"id": 1, "size": 0.05, "tag2body": [0, 0, 0, 0, 0, 0, 0]}],
                    }
                ]
            },
            "non-zero",
        ),
    ],
)
def test_config_input_checks(data, match):
    with pytest.raises(TagConfigError, match=match):
        tag_config_from_dict(data)


def test_load_tag_config_reports_yaml_position(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("bodies:\n  - name: a\n    tags: [\n")
    with pytest.raises(TagConfigError, match="line"):
        load_tag_config(p)
    with pytest.raises(TagConfigError, match="not found"):
        load_tag_config(tmp_path / "missing.yaml")


def test_tag_spec_copies_and_freezes_its_transform():
    T = np.eye(4)
    spec = TagSpec(3, 0.05, T)
    T[0, 3] = 1.0
    assert spec.tag2body[0, 3] == 0.0
    with pytest.raises(ValueError):
        spec.tag2body[0, 3] = 2.0


# ---------------------------------------------------------------------------- camera conventions


def test_projection_matrix_round_trip_and_same_pixel_as_K():
    rng = np.random.default_rng(0)
    w, h = 640, 480
    fx, fy, cx, cy = 612.3, 608.9, 322.7, 236.1
    P = projection_matrix_from_intrinsics(fx, fy, cx, cy, w, h, 0.05, 4.0)
    assert np.allclose(
        intrinsics_from_projection_matrix(P.T.flatten(), w, h), (fx, fy, cx, cy), atol=1e-9
    )
    C = look_at(np.array([1.0, 0.2, 0.7]), np.array([0.3, -0.1, 0.1]))
    V = view_matrix_from_camera_pose(C)
    pts = np.array([0.3, -0.1, 0.1]) + rng.uniform(-0.3, 0.3, (50, 3))
    uv_gl = project_points_gl(pts, V.T.flatten(), P.T.flatten(), w, h)
    cam = (np.hstack([pts, np.ones((50, 1))]) @ invert_transform(C).T)[:, :3]
    uv_k = np.column_stack([fx * cam[:, 0] / cam[:, 2] + cx, fy * cam[:, 1] / cam[:, 2] + cy])
    assert np.max(np.abs(uv_gl - uv_k)) < 1e-6
    # A centred camera gives PyBullet's own FOV matrix.
    fov = 50.0
    f = 0.5 * h / math.tan(math.radians(fov) / 2)
    P2 = projection_matrix_from_intrinsics(f, f, (w - 1) / 2, (h - 1) / 2, w, h, 0.05, 4.0)
    ref = np.array(pb.computeProjectionMatrixFOV(fov, w / h, 0.05, 4.0))
    assert np.allclose(P2.T.flatten(), ref, atol=1e-6)


def test_projection_input_checks():
    with pytest.raises(ValueError, match="fx"):
        projection_matrix_from_intrinsics(-1.0, 1.0, 0.0, 0.0, 10, 10, 0.1, 1.0)
    with pytest.raises(ValueError, match="far"):
        projection_matrix_from_intrinsics(1.0, 1.0, 0.0, 0.0, 10, 10, 1.0, 0.5)
    with pytest.raises(ValueError, match="K"):
        CameraModel(K=np.eye(2))
    with pytest.raises(ValueError, match="dist"):
        CameraModel(K=np.eye(3), dist=np.zeros(3))


@pytest.mark.parametrize("supersample", [1, 2])
def test_rendered_edges_land_where_K_says(supersample):
    """A dark square's edges follow the pixel-centre rule of the OpenCV model (no half-pixel shift)."""
    c = pb.connect(pb.DIRECT)
    try:
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=[0.1, 0.1, 0.001], rgbaColor=[0, 0, 0, 1], physicsClientId=c
        )
        pb.createMultiBody(0, -1, vis, basePosition=[0.1, 0.1, -0.001], physicsClientId=c)
        C = np.eye(4)
        C[:3, :3] = np.diag([1.0, -1.0, -1.0])
        C[:3, 3] = [0.0, 0.0, 0.6]
        for sub in (0.2, 0.7):
            K = np.array([[600.0, 0, 100.0 + sub], [0, 600.0, 200.0 + sub], [0, 0, 1]])
            img = render_camera(
                c,
                width=321,
                height=241,
                K=K,
                camera2world=C,
                ambient=1.0,
                diffuse=0.0,
                supersample=supersample,
            )
            g = img[:, :, 0].astype(float)
            # World square x, y in [0, 0.2] -> u in [cx, cx + 200], v in [cy - 200, cy].
            row = g[int(200 + sub) - 100]
            col = g[:, int(100 + sub) + 100]

            # Sub-pixel edge = where intensity crosses half way (linear interpolation).
            def crossing(profile, start, stop):
                seg = profile[start:stop]
                i = int(np.nonzero(np.diff(np.sign(seg - 127.5)))[0][0])
                return start + i + (127.5 - seg[i]) / (seg[i + 1] - seg[i])

            u_edge = crossing(row, 90, 110)
            v_edge = crossing(col, 190, 210)
            # Hard (aliased) edges are only known to a pixel; anti-aliased ones to a fraction.
            tol = 0.51 if supersample == 1 else 0.3
            assert abs(u_edge - (100 + sub)) <= tol, (sub, u_edge)
            assert abs(v_edge - (200 + sub)) <= tol, (sub, v_edge)
    finally:
        pb.disconnect(physicsClientId=c)


def test_apriltag_corner_convention_on_a_synthetic_tag():
    """Corners of a tag pasted at known pixels come out in OpenCV's convention (offset removed)."""
    img = np.full((240, 320), 255, np.uint8)
    t = tag_image(7, pixels_per_cell=10, border_cells=2)  # black square: 80 px from offset 20
    img[30 : 30 + t.shape[0], 50 : 50 + t.shape[1]] = t
    ideal = np.array([[69.5, 49.5], [149.5, 49.5], [149.5, 129.5], [69.5, 129.5]])  # pixel edges
    for edge in (False, True):
        dets = TagDetector(edge_refinement=edge).detect(img)
        assert [d.id for d in dets] == [7]
        assert np.max(np.abs(dets[0].corners - ideal)) < 0.1, dets[0].corners


def test_rendered_tag_corners_unbiased(scene, config):
    camera = default_camera()
    det = TagDetector()
    errs = []
    for seed in range(4):
        C, T = _front_view(scene, 0.55 + 0.05 * seed, yaw_deg=10.0 * seed)
        img = scene.render(camera, C, supersample=2)
        proj = project_body_corners(config.body("book"), invert_transform(C) @ T, camera)
        for d in det.detect(img):
            if d.id in proj:
                errs.append(d.corners - proj[d.id])
    e = np.concatenate(errs)
    assert len(e) >= 16
    assert np.all(np.abs(e.mean(axis=0)) < 0.1), e.mean(axis=0)
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.35


# ---------------------------------------------------------------------------- accuracy and fusion


def test_accuracy_20_random_poses(scene):
    """Published poses within 5 mm / 2 deg at 0.5-1.0 m; most views give one."""
    rows = accuracy_trials(scene, "book", 10, seed=11) + accuracy_trials(scene, "rack", 10, seed=12)
    ok = [r for r in rows if r["ok"]]
    assert len(ok) >= 10, [r["reason"] for r in rows]
    pe = np.array([r["pos_err_m"] for r in ok])
    re = np.array([r["rot_err_rad"] for r in ok])
    assert pe.max() < POS_TOL_M, pe.max()
    assert re.max() < ROT_TOL_RAD, math.degrees(re.max())
    assert np.mean(pe) < 0.002


def test_fusion_at_least_as_good_as_single_tags(scene, config):
    camera = default_camera()
    det = TagDetector()
    fused, single = [], []
    for name, seeds in (("book", range(20, 34)), ("rack", range(40, 54))):
        body = config.body(name)
        for seed in seeds:
            C = _view_of(scene, name, seed)
            img = scene.render(camera, C, supersample=2)
            dets = det.detect(img)
            est = estimate_body(body, dets, camera)
            if not est.ok or len(est.tag_ids) < 2:
                continue
            gt = invert_transform(C) @ scene.body2world(name)
            fused.append(pose_error(est.body2camera, gt))
            for d in dets:
                if d.id in est.tag_ids:
                    tag = body.tag(d.id)
                    T = tag_pose_candidates(d.corners, tag.size, camera)[0][0] @ invert_transform(
                        tag.tag2body
                    )
                    single.append(pose_error(T, gt))
    assert len(fused) >= 4
    f, s = np.array(fused), np.array(single)
    assert f[:, 0].mean() <= s[:, 0].mean() and f[:, 1].mean() <= s[:, 1].mean()
    assert np.median(f[:, 0]) <= np.median(s[:, 0])


def test_partial_occlusion_still_gives_a_pose(scene, config):
    camera = default_camera()
    C, T = _front_view(scene, 0.55)
    img = scene.render(camera, C, supersample=2)
    body = config.body("book")
    full = estimate_body(body, TagDetector().detect(img), camera)
    assert full.ok and {20, 21} <= set(full.tag_ids)
    # Cover tag 21 (and its surroundings) with a grey occluder.
    corners = project_body_corners(body, invert_transform(C) @ T, camera)[21]
    lo, hi = corners.min(axis=0).astype(int) - 6, corners.max(axis=0).astype(int) + 6
    occluded = img.copy()
    occluded[lo[1] : hi[1], lo[0] : hi[0]] = 128
    est = estimate_body(body, TagDetector().detect(occluded), camera)
    assert est.ok, est.reason
    assert 21 not in est.visible_ids
    pe, re = pose_error(est.body2camera, invert_transform(C) @ T)
    assert pe < POS_TOL_M and re < ROT_TOL_RAD


def test_no_tag_gives_no_pose_and_a_reason(config):
    camera = default_camera()
    tracker = TagTracker(config)
    blank = np.full((480, 640, 3), 200, np.uint8)
    res = tracker.process(blank, camera, stamp=1.0)
    assert res.detections == ()
    assert all(r.state == "not_visible" and r.pose is None for r in res.bodies.values())
    assert res.base_state.startswith("unknown")
    assert estimate_body(config.body("book"), (), camera).reason == "not visible"


def test_mis_sized_tag_is_detected(scene, config):
    """One tag configured 20 % too small: flagged as outlier or the body is rejected; never a bad pose."""
    camera = default_camera()
    C, T = _front_view(scene, 0.55)
    img = scene.render(camera, C, supersample=2)
    dets = TagDetector().detect(img)
    book = config.body("book")
    bad_tags = tuple(
        TagSpec(t.id, t.size * (0.8 if t.id == 21 else 1.0), t.tag2body) for t in book.tags
    )
    bad = TagBody("book", bad_tags)
    est = estimate_body(bad, dets, camera)
    assert (not est.ok) or (21 in est.outlier_ids), est
    if est.ok:
        pe, re = pose_error(est.body2camera, invert_transform(C) @ T)
        assert pe < POS_TOL_M and re < ROT_TOL_RAD
    else:
        assert "inconsistent" in est.reason
    # Only the two big tags: they disagree and the body is rejected.
    two = [d for d in dets if d.id in (20, 21)]
    est2 = estimate_body(bad, two, camera)
    assert not est2.ok and "inconsistent" in est2.reason


@pytest.mark.parametrize(
    "degrade",
    [
        {"blur_px": 6.0, "blur_angle_deg": 30.0},
        {"blur_px": 14.0, "blur_angle_deg": 0.0},
        {"gain": 0.12, "noise_std": 3.0},
        {"gain": 0.06, "noise_std": 4.0},
    ],
)
def test_blurred_or_dark_images_give_no_bogus_pose(scene, config, degrade):
    camera = default_camera()
    det = TagDetector()
    rng = np.random.default_rng(3)
    n_pose = 0
    for name, seed in (("book", 60), ("rack", 61), ("book", 62), ("rack", 63)):
        C = _view_of(scene, name, seed, distance=(0.5, 0.9))
        img = degrade_image(scene.render(camera, C, supersample=2), rng=rng, **degrade)
        est = estimate_body(config.body(name), det.detect(img), camera)
        if est.ok:
            n_pose += 1
            pe, re = pose_error(est.body2camera, invert_transform(C) @ scene.body2world(name))
            assert pe < POS_TOL_M and re < ROT_TOL_RAD, (degrade, name, pe, math.degrees(re))
        else:
            assert est.reason
    assert n_pose <= 4


def test_duplicate_ids_are_dropped():
    img = np.full((240, 480), 255, np.uint8)
    t = tag_image(5, pixels_per_cell=8, border_cells=2)
    img[40 : 40 + t.shape[0], 40 : 40 + t.shape[1]] = t
    img[40 : 40 + t.shape[0], 260 : 260 + t.shape[1]] = t
    det = TagDetector()
    assert det.detect(img) == ()
    assert det.last_dropped["duplicate"] == 2


def test_detector_input_checks():
    with pytest.raises(ValueError, match="refinement"):
        TagDetector(refinement="magic")
    with pytest.raises(ValueError, match="uint8"):
        TagDetector().detect(np.zeros((10, 10), np.float32))
    with pytest.raises(ValueError, match="corners"):
        TagDetection(1, np.zeros((3, 2)))


# ---------------------------------------------------------------------------- base frame


def test_base_frame_through_the_reference_cube(scene, config):
    camera = default_camera()
    for other in scene.bodies:
        scene.hide(other)
    scene.set_pose("base_ref", config.base_reference.body2base)
    book = np.eye(4)
    book[:3, 3] = [0.6, -0.05, 0.11]
    book[:3, :3] = matrix_from_quaternion(quaternion_from_rotvec([0.0, 0.0, math.radians(60.0)]))
    scene.set_pose("book", book)
    C = look_at(np.array([1.0, -0.25, 0.5]), np.array([0.62, 0.05, 0.08]))
    img = scene.render(camera, C, supersample=2)
    tracker = TagTracker(config)
    res = tracker.process(img, camera, stamp=1.0)
    assert res.base_state == "reference", res.base_state
    pe, re = pose_error(res.camera2base, C)
    assert pe < POS_TOL_M and re < math.radians(1.0), (pe, math.degrees(re))
    r = res.bodies["book"]
    assert r.state == "tracked", r.reason
    pe, re = pose_error(transform_from_pose(r.pose), book)
    assert pe < 2 * POS_TOL_M and re < ROT_TOL_RAD, (pe, math.degrees(re))
    # Reference hidden (static camera): the last camera2base is held.
    scene.hide("base_ref")
    res2 = tracker.process(scene.render(camera, C, supersample=2), camera, stamp=1.1)
    assert res2.base_state.startswith("reference (held")
    assert res2.bodies["book"].state == "tracked"
    # A moving camera (not static) without its reference has no base frame: no pose.
    moving = TagTracker(config, static_camera=False)
    res3 = moving.process(scene.render(camera, C, supersample=2), camera, stamp=1.0)
    assert res3.camera2base is None and res3.bodies["book"].state == "no_base"
    # A fixed extrinsic needs no reference.
    fixed = TagTracker(config, base_source="extrinsic", camera2base=C)
    res4 = fixed.process(scene.render(camera, C, supersample=2), camera, stamp=1.0)
    pe, re = pose_error(transform_from_pose(res4.bodies["book"].pose), book)
    assert pe < POS_TOL_M and re < ROT_TOL_RAD


def test_tracker_input_checks(config):
    with pytest.raises(ValueError, match="base_source"):
        TagTracker(config, base_source="gps")
    with pytest.raises(ValueError, match="extrinsic"):
        TagTracker(config, base_source="extrinsic")
    with pytest.raises(ValueError, match="CameraModel"):
        TagTracker(config).process(np.zeros((4, 4), np.uint8), camera=None, stamp=0.0)


# ---------------------------------------------------------------------------- filter


def _noisy(rng, pose, pos_std, rot_std):
    p = pose.copy()
    p[:3] += rng.normal(0, pos_std, 3)
    T = transform_from_pose(p)
    T[:3, :3] = T[:3, :3] @ matrix_from_quaternion(
        quaternion_from_rotvec(rng.normal(0, rot_std, 3))
    )
    return pose_from_transform(T)


def test_filter_reduces_jitter_of_a_still_pose():
    rng = np.random.default_rng(0)
    truth = np.array([0.5, 0.1, 0.2, 0.0, 0.0, 0.3826834, 0.9238795])
    f = PoseFilter()
    raw_err, filt_err = [], []
    for k in range(300):
        meas = _noisy(rng, truth, 0.002, math.radians(0.5))
        d = f.update(meas, 0.033 * k)
        assert d.accepted
        if k > 30:
            raw_err.append(np.linalg.norm(meas[:3] - truth[:3]))
            filt_err.append(np.linalg.norm(d.pose[:3] - truth[:3]))
    assert np.mean(filt_err) < 0.6 * np.mean(raw_err)


def test_filter_follows_motion_and_gates_spikes():
    f = PoseFilter()
    pose = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    for k in range(60):  # 0.2 m/s along x
        pose[0] = 0.2 * 0.033 * k
        d = f.update(pose, 0.033 * k)
    assert d.accepted and abs(d.pose[0] - pose[0]) < 0.01  # lag < 1 cm at 0.2 m/s
    spike = pose.copy()
    spike[1] += 0.3
    d = f.update(spike, 0.033 * 60)
    assert not d.accepted and d.reason.startswith("jump")
    # The object really moved: confirmed after ``confirm_after`` agreeing measurements.
    moved = pose.copy()
    moved[2] += 0.2
    decisions = [f.update(moved, 0.033 * (61 + i)) for i in range(3)]
    assert [x.accepted for x in decisions] == [False, False, True]
    assert decisions[-1].reason == "confirmed jump"
    assert not f.update(moved, 0.0).accepted  # stamp went back
    assert f.update(moved, 10.0).reason == "restart"  # after a long gap


def test_filter_input_checks():
    with pytest.raises(ValueError, match="min_cutoff_hz"):
        PoseFilter(min_cutoff_hz=0.0)
    with pytest.raises(ValueError, match="confirm_after"):
        PoseFilter(confirm_after=0)
    with pytest.raises(ValueError, match="pose"):
        PoseFilter().update(np.zeros(6), 0.0)
    with pytest.raises(ValueError, match="stamp"):
        PoseFilter().update(np.array([0, 0, 0, 0, 0, 0, 1.0]), float("nan"))
    p = np.array([0, 0, 0, 0, 0, 0, 1.0])
    f = PoseFilter()
    f.update(p, 0.0)
    assert np.array_equal(p, [0, 0, 0, 0, 0, 0, 1.0])  # caller's array untouched


def test_attach_config_tags_follows_scene_objects(config):
    from sim.tags import attach_config_tags

    c = pb.connect(pb.DIRECT)
    try:
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[0.08, 0.015, 0.11], physicsClientId=c)
        book = pb.createMultiBody(0.4, -1, vis, basePosition=[0.5, 0.0, 0.11], physicsClientId=c)
        other = pb.createMultiBody(0.4, -1, vis, basePosition=[0.5, 0.5, 0.11], physicsClientId=c)
        atts = attach_config_tags(c, {"book": book, "mug": other}, config)
        assert set(atts) == {"book", "base_ref"}
        pb.resetBasePositionAndOrientation(
            book, [0.3, 0.1, 0.2], [0, 0, 0.3826834, 0.9238795], physicsClientId=c
        )
        atts["book"].sync()
        T = np.eye(4)
        T[:3, :3] = matrix_from_quaternion(np.array([0, 0, 0.3826834, 0.9238795]))
        T[:3, 3] = [0.3, 0.1, 0.2]
        pos, orn = pb.getBasePositionAndOrientation(atts["book"].plate_ids[0], physicsClientId=c)
        want = T @ config.body("book").tags[0].tag2body
        assert np.allclose(pos, want[:3, 3], atol=1e-6)
        ref_tags = atts["base_ref"].tag2world()
        assert np.allclose(
            ref_tags[0], config.base_reference.body2base @ config.body("base_ref").tag(0).tag2body
        )
    finally:
        pb.disconnect(physicsClientId=c)

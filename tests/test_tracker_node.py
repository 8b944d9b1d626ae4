"""The tracker node over DDS: rendered Image + CameraInfo in, object pose (base frame) out.

Frames are rendered here (PyBullet DIRECT, tag bodies of config/tags.yaml) and published
from a test client; the node runs as its own process in its own ROS domain.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("pybullet")
pytest.importorskip("rclpy")

sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchmarks.tracking import TagScene, default_camera, look_at, pose_error  # noqa: E402
from emp_core.geometry.rotations import (  # noqa: E402
    matrix_from_quaternion,
    quaternion_from_rotvec,
    transform_from_pose,
)
from emp_perception.bodies import default_tag_config_path, load_tag_config  # noqa: E402
from emp_ros.conversions import pose_from_msg  # noqa: E402
from emp_ros.testing import NodeProcess, TestClient, unique_domain_id, wait_until  # noqa: E402

pytestmark = pytest.mark.ros


def _frames():
    """(good RGB frame, frame without tags, book2base ground truth, camera model)."""
    config = load_tag_config(default_tag_config_path())
    scene = TagScene(config, bodies=("book", "base_ref"), table=False)
    try:
        camera = default_camera()
        scene.set_pose("base_ref", config.base_reference.body2base)
        book = np.eye(4)
        book[:3, :3] = matrix_from_quaternion(
            quaternion_from_rotvec([0.0, 0.0, math.radians(60.0)])
        )
        book[:3, 3] = [0.6, -0.05, 0.11]
        scene.set_pose("book", book)
        C = look_at(np.array([1.0, -0.25, 0.5]), np.array([0.62, 0.05, 0.08]))
        good = scene.render(camera, C, supersample=2)
        gt = scene.body2world("book")
    finally:
        scene.close()
    blank = np.full_like(good, 180)
    return good, blank, gt, camera


def _image_msg(rgb, stamp, frame_id="camera_color_optical_frame"):
    from sensor_msgs.msg import Image

    m = Image()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.height, m.width = rgb.shape[:2]
    m.encoding = "rgb8"
    m.step = 3 * rgb.shape[1]
    m.data = rgb.tobytes()
    return m


def _info_msg(camera, stamp, frame_id="camera_color_optical_frame"):
    from sensor_msgs.msg import CameraInfo

    m = CameraInfo()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.width, m.height = camera.width, camera.height
    m.distortion_model = "plumb_bob"
    m.d = [0.0] * 5
    m.k = [float(v) for v in camera.K.ravel()]
    m.p = [
        float(camera.K[0, 0]),
        0.0,
        float(camera.K[0, 2]),
        0.0,
        0.0,
        float(camera.K[1, 1]),
        float(camera.K[1, 2]),
        0.0,
        0.0,
        0.0,
        1.0,
        0.0,
    ]
    return m


def _status_values(msg):
    for s in msg.status:
        if s.name == "emp_tracker":
            return s, {kv.key: kv.value for kv in s.values}
    return None, {}


def test_tracker_node_publishes_book_pose_in_base_frame():
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import CameraInfo, Image

    from emp_ros.common import sensor_qos

    good, blank, gt, camera = _frames()
    dom = unique_domain_id()
    with (
        NodeProcess("emp_ros.tracker_node", domain_id=dom, params={"status_rate_hz": 10.0}) as node,
        TestClient(dom) as client,
    ):
        poses = client.subscribe("/objects/book/pose", PoseStamped, qos=sensor_qos())
        status = client.subscribe("/emp/status", DiagnosticArray)
        img_pub = client.publisher("/camera/color/image_raw", Image)
        info_pub = client.publisher("/camera/color/camera_info", CameraInfo)
        assert client.wait_for_subscriber("/camera/color/image_raw"), node.log_tail()
        assert client.wait_for_subscriber("/camera/color/camera_info"), node.log_tail()
        assert client.wait_for_matched("/objects/book/pose"), node.log_tail()

        def send(rgb):
            st = _stamp(client)
            info_pub.publish(_info_msg(camera, st))
            img_pub.publish(_image_msg(rgb, st))

        # Frames until poses arrive (the first frames may come before CameraInfo is in).
        ok = wait_until(lambda: (send(good) or True) and poses.count >= 3, timeout=20.0, period=0.1)
        node.assert_running()
        assert ok, node.log_tail()
        msg = poses.last
        assert msg.header.frame_id == "fr3_link0"
        pe, re = pose_error(transform_from_pose(pose_from_msg(msg)), gt)
        assert pe < 0.005 and re < math.radians(2.0), (pe, math.degrees(re))
        s = status.wait_for(
            lambda m: _status_values(m)[1].get("book_state") == "tracked", timeout=10.0
        )
        assert s is not None
        _, values = _status_values(s)
        assert values["base_state"] == "reference"
        assert float(values["processing_ms"]) > 0 and math.isfinite(float(values["latency_ms"]))
        assert set(values["book_tags"].split(",")) <= {
            "20",
            "21",
            "22",
            "23",
            "24",
            "25",
            "26",
            "27",
        }

        # No tag in view: no pose is published, the status says why.
        ok = wait_until(
            lambda: (
                (send(blank) or True)
                and status.wait_for(
                    lambda m: _status_values(m)[1].get("book_state") == "not_visible", timeout=0.2
                )
                is not None
            ),
            timeout=10.0,
            period=0.1,
        )
        assert ok, node.log_tail()
        n_before = poses.count  # every good frame has been processed by now

        def blank_frames_counted() -> bool:
            send(blank)
            last = status.last
            return (
                last is not None and int(_status_values(last)[1].get("book_not_visible", "0")) >= 3
            )

        assert wait_until(blank_frames_counted, timeout=10.0, period=0.1), node.log_tail()
        s = status.last
        assert s is not None
        lvl, values = _status_values(s)
        assert lvl.level != lvl.OK and "book: not_visible" in lvl.message
        assert poses.count == n_before  # nothing published for the blank frames
        assert int(values["book_published"]) >= n_before  # best effort: the client may miss one
        assert int(values["frames"]) >= n_before + 3
        node.assert_running()
    assert node.returncode == 0, node.log_tail()


def _stamp(client):
    return client.node.get_clock().now().to_msg()


def test_image_to_array_encodings_and_checks():
    from sensor_msgs.msg import Image

    from emp_ros.tracker_node import image_to_array

    rgb = np.random.default_rng(0).integers(0, 255, (4, 5, 3), dtype=np.uint8)
    m = _image_msg(rgb, Image().header.stamp)
    assert np.array_equal(image_to_array(m), rgb)
    m.encoding = "bgr8"
    assert np.array_equal(image_to_array(m), rgb[:, :, ::-1])
    mono = Image(height=4, width=5, encoding="mono8", step=8, data=bytes(range(32)))  # padded rows
    out = image_to_array(mono)
    assert out.shape == (4, 5) and out[1, 0] == 8
    with pytest.raises(ValueError, match="encoding"):
        image_to_array(Image(height=1, width=1, encoding="yuv422", step=2, data=b"\x00\x00"))
    with pytest.raises(ValueError, match="do not fit"):
        image_to_array(Image(height=4, width=5, encoding="rgb8", step=15, data=b"\x00" * 10))

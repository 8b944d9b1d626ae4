"""A demonstration recorded through the simulated camera, its keypose, and the policy it yields.

The module records ONE scripted demonstration (config/graphs/record_demo.yaml: the simulator
plays the scripted demonstrator of config/scenes/demo_book_placing.yaml -- a tagged handheld
gripper carrying the book into the rack --, renders the 640x480 camera, the tag tracker turns
the images into poses, emp-record-demo writes the bag) and reuses it:

* the bag holds camera-derived gripper and object poses (not the simulator's ground truth,
  recorded alongside for evaluation only);
* ``emp-extract`` on the bag gives a keypose within 5 mm / 3 deg of the ground truth (the
  simulator's TCP pose at the release, in the rack's ground-truth frame);
* the task file drives sim + controller + policy (emp-launch) to that ground-truth keypose;
* emp-record-demo fails clearly when nothing tracks the gripper.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
pytest.importorskip("cv2")
pytest.importorskip("pybullet")

from emp_core.geometry.poses import compose_poses, relative_pose  # noqa: E402
from emp_core.geometry.rotations import (  # noqa: E402
    quat_conjugate,
    quat_multiply,
    quaternion_distance,
    rotvec_from_quaternion,
)
from emp_ros.testing import (  # noqa: E402
    REPO_ROOT,
    TestClient,
    bag_poses,
    closed_loop_graph,
    launch_graph,
    node_env,
    stop_launched,
    unique_domain_id,
    wait_until,
)

pytestmark = pytest.mark.ros

POS_TOL = 5e-3
ANG_TOL = math.radians(3.0)
GRAPH = REPO_ROOT / "config" / "graphs" / "record_demo.yaml"


def _at(rows: np.ndarray, t: float) -> np.ndarray:
    """The pose of the last row stamped at or before ``t``."""
    return rows[max(0, int(np.searchsorted(rows[:, 0], t, side="right")) - 1), 1:]


def _ik(pose: np.ndarray, q_seed: np.ndarray) -> np.ndarray:
    """Joint angles (7,) putting the TCP at ``pose`` (damped least squares, pinocchio model)."""
    from emp_core.robot.model import RobotModel

    model = RobotModel()
    q = np.array(q_seed, dtype=float)
    for _ in range(500):
        p = model.tcp_pose(q)
        qg = pose[3:] if np.dot(pose[3:], p[3:]) >= 0.0 else -pose[3:]
        e = np.concatenate(
            [pose[:3] - p[:3], rotvec_from_quaternion(quat_multiply(qg, quat_conjugate(p[3:])))]
        )
        if np.linalg.norm(e[:3]) < 1e-4 and np.linalg.norm(e[3:]) < 1e-3:
            return q
        J = model.jacobian(q)
        JJ = J @ J.T + 1e-4 * np.eye(6)
        dq = J.T @ np.linalg.solve(JJ, e) + (np.eye(7) - J.T @ np.linalg.solve(JJ, J)) @ (
            0.05 * (q_seed - q)
        )
        q = np.clip(q + dq, model.q_lower + 0.05, model.q_upper - 0.05)
    raise AssertionError(f"IK did not converge for {pose}: residual {e}")


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("record_demo")
    out = tmp / "demo_bag"
    dom = unique_domain_id()
    log = tmp / "record.log"
    t0 = time.monotonic()
    proc = launch_graph(GRAPH, dom, log, {"EMP_DEMO_BAG": str(out)})
    try:
        proc.wait(240.0)
    except subprocess.TimeoutExpired:
        stop_launched(proc)
        pytest.fail(
            "recording did not finish in 240 s:\n" + log.read_text(errors="replace")[-4000:]
        )
    text = log.read_text(errors="replace")
    assert proc.returncode == 0, text[-4000:]
    print(f"\n[record_demo] recorded {out} in {time.monotonic() - t0:.1f} s wall")
    return out


@pytest.fixture(scope="module")
def extracted(bag) -> dict:
    out = bag.parent / "extract" / "task.npz"
    t0 = time.monotonic()
    res = subprocess.run(
        [sys.executable, "-m", "emp_ros.extract", str(bag), "-o", str(out)],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    report = yaml.safe_load((out.parent / "task_extraction.yaml").read_text())
    # ground truth: the simulator's TCP at the release (the gripper starts opening), rack frame
    tcp_gt = bag_poses(bag, "/sim/demo_gripper/tcp_pose")
    rack_gt = bag_poses(bag, "/sim/objects/rack/pose")
    book_gt = bag_poses(bag, "/sim/objects/book/pose")
    t_end, t_start = report["t_end_s"], report["t_motion_s"][0]
    gt_end = relative_pose(_at(tcp_gt, t_end), _at(rack_gt, t_end))
    gt_start = relative_pose(_at(tcp_gt, t_start), _at(book_gt, t_start))
    print(f"[record_demo] emp-extract: {time.monotonic() - t0:.1f} s wall\n{res.stdout}")
    return {
        "task": out,
        "report": report,
        "gt_end": gt_end,
        "gt_start": gt_start,
        "stdout": res.stdout,
        "rack_gt": rack_gt[-1, 1:],
    }


def test_bag_holds_camera_tracked_poses_and_the_gripper_state(bag):
    from emp_core.io.bag import read_bag_info

    counts = {t.name: t.message_count for t in read_bag_info(bag).topics}
    # 10 Hz camera over a ~6.6 s demonstration plus the still start: ~70 frames
    assert counts["/demo_gripper/pose"] >= 50, counts
    assert counts["/objects/rack/pose"] >= 50, counts
    assert counts["/objects/book/pose"] >= 20, counts  # hidden by the rack's dividers at the end
    assert counts["/demo_gripper/joint_states"] >= 500, counts
    assert counts["/sim/demonstrator/state"] >= 2, counts
    # the tracked gripper poses come from the camera: close to the ground truth, but not it
    tracked = bag_poses(bag, "/demo_gripper/pose")
    gt = bag_poses(bag, "/sim/demo_gripper/pose")
    err = np.array([np.linalg.norm(row[1:4] - _at(gt, row[0])[:3]) for row in tracked])
    assert np.median(err) < 3e-3 and err.max() < 1e-2, (np.median(err), err.max())
    assert np.median(err) > 5e-5


def test_extracted_keypose_is_within_5_mm_3_deg_of_the_ground_truth(extracted):
    rep = extracted["report"]
    assert rep["end"]["object"] == "rack" and rep["end_reason"] == "gripper opened"
    assert rep["start"]["type"] == "object" and rep["start"]["object"] == "book"
    assert rep["objects"]["book"]["moved"] is True and rep["objects"]["rack"]["moved"] is False
    ke = np.array(rep["end"]["keypose"])
    pe = float(np.linalg.norm(ke[:3] - extracted["gt_end"][:3]))
    re = float(quaternion_distance(ke[3:], extracted["gt_end"][3:]))
    ks = np.array(rep["start"]["keypose"])
    ps = float(np.linalg.norm(ks[:3] - extracted["gt_start"][:3]))
    rs = float(quaternion_distance(ks[3:], extracted["gt_start"][3:]))
    print(
        f"[record_demo] end keypose error {pe * 1e3:.2f} mm / {math.degrees(re):.3f} deg; "
        "start keypose "
        f"error {ps * 1e3:.2f} mm / {math.degrees(rs):.3f} deg; stages {rep['timings_s']}"
    )
    assert pe < POS_TOL and re < ANG_TOL, (pe, math.degrees(re))
    assert ps < 2 * POS_TOL and rs < ANG_TOL, (ps, math.degrees(rs))
    for name in ("task.npz", "task_summary.png", "task_extraction.yaml"):
        assert (extracted["task"].parent / name).is_file()


# Closed loop of several processes on 2 shared cores: its timing criteria can miss under CPU
# contention, so one rerun is allowed (pytest-rerunfailures; the same assertions).
@pytest.mark.flaky(reruns=1)
def test_task_file_drives_the_policy_node_to_the_ground_truth_keypose(extracted, tmp_path):
    from geometry_msgs.msg import PoseStamped

    from emp_core.robot.fr3 import Q_HOME
    from emp_core.tasks.taskfile import load_task_file
    from emp_ros.conversions import pose_from_msg

    seg = load_task_file(extracted["task"]).segments[0]
    # the robot starts where the demonstration started (holding the book), like the paper's
    # book-placing runs; the hand pointing down with its fingers across the book (q7 turned)
    seed = np.array(Q_HOME, dtype=float)
    seed[6] -= math.pi / 2.0
    q_init = _ik(np.asarray(seg.demo.poses[0]), seed)
    graph = closed_loop_graph(
        "policy from the camera-recorded demonstration",
        extracted["task"],
        sim={
            "scene": "demo_book_placing",
            "lockstep_max_rtf": 1.0,
            "demonstrator_enabled": False,
            "q_init": [float(v) for v in q_init],
        },
        controller={"publish_divider": 5},
        policy={"object_topic_prefix": "/sim/objects", "assume_nominal_objects": False},
    )
    gp = tmp_path / "graph.yaml"
    gp.write_text(yaml.safe_dump(graph))
    dom = unique_domain_id()
    log = tmp_path / "closed_loop.log"
    proc = launch_graph(gp, dom, log)
    t0 = time.monotonic()
    try:
        with TestClient(dom) as client:
            ee = client.subscribe("/sim/ee_pose", PoseStamped)
            rack = client.subscribe("/sim/objects/rack/pose", PoseStamped)
            assert wait_until(lambda: ee.last is not None and rack.last is not None, 60.0), (
                log.read_text(errors="replace")[-3000:]
            )
            goal = compose_poses(pose_from_msg(rack.last), extracted["gt_end"])

            def error():
                p = pose_from_msg(ee.last)
                return float(np.linalg.norm(p[:3] - goal[:3])), float(
                    quaternion_distance(p[3:], goal[3:])
                )

            reached = wait_until(
                lambda: error()[0] < POS_TOL and error()[1] < ANG_TOL, 150.0, period=0.1
            )
            pe, re = error()
            print(
                f"[record_demo] closed loop: {'reached' if reached else 'NOT reached'} "
                "the ground-truth "
                f"keypose, error {pe * 1e3:.2f} mm / {math.degrees(re):.2f} deg after "
                f"{time.monotonic() - t0:.1f} s wall"
            )
            assert reached, (pe, math.degrees(re), log.read_text(errors="replace")[-3000:])
            assert proc.poll() is None, log.read_text(errors="replace")[-3000:]
    finally:
        stop_launched(proc)
    assert proc.returncode == 0, log.read_text(errors="replace")[-3000:]


def test_extract_node_gives_the_cli_result_and_reports_bad_requests(bag, extracted, tmp_path):
    import json

    from std_msgs.msg import String

    from emp_ros.common import latched_qos
    from emp_ros.testing import NodeProcess

    dom = unique_domain_id()
    params = {"bag": str(bag), "output": str(tmp_path / "node_task.npz"), "plot": False}
    with (
        NodeProcess("emp_ros.extract_node", domain_id=dom, params=params) as node,
        TestClient(dom) as client,
    ):
        results = client.subscribe("/emp/extract/result", String, qos=latched_qos(10))
        first = results.wait_for(lambda m: True, timeout=60.0)
        assert first is not None, node.log_tail()
        res = json.loads(first.data)
        assert res["ok"], res
        assert res["end_object"] == "rack" and res["start"] == "book"
        np.testing.assert_allclose(
            res["end_keypose"][:3], extracted["report"]["end"]["keypose"][:3], atol=1e-9
        )
        assert Path(res["task_file"]).is_file()
        request = client.publisher("/emp/extract/request", String)
        assert client.wait_for_subscriber("/emp/extract/request"), node.log_tail()
        request.publish(String(data=str(tmp_path / "missing_bag")))
        bad = results.wait_for(lambda m: "missing_bag" in m.data, timeout=30.0)
        assert bad is not None, node.log_tail()
        res = json.loads(bad.data)
        assert not res["ok"] and "no such bag" in res["error"]
        node.assert_running()


def test_recorder_topic_selection():
    from emp_ros.record_demo import DemoRecordOptions

    o = DemoRecordOptions(Path("unused"), ground_truth=False)
    assert o.wants("/demo_gripper/pose") and o.wants("/demo_gripper/joint_states")
    assert o.wants("/objects/book/pose") and o.wants("/emp/status")
    assert not o.wants("/objects/book/pose/extra") and not o.wants("/camera/color/image_raw")
    assert not o.wants("/sim/objects/book/pose") and not o.wants("/joint_states")
    o = DemoRecordOptions(
        Path("unused"), objects=["rack"], images=True, ground_truth=True, until_done=True
    )
    assert o.wants("/objects/rack/pose") and not o.wants("/objects/book/pose")
    assert o.wants("/camera/color/image_raw") and o.wants("/camera/color/camera_info")
    assert o.wants("/sim/objects/book/pose") and o.wants("/sim/demo_gripper/tcp_pose")
    assert o.wants("/sim/demonstrator/state")
    from emp_core.io.bag import BagError

    with pytest.raises(BagError, match="--objects: 'a/b' is not a valid object name"):
        DemoRecordOptions(Path("unused"), objects=["a/b"])
    with pytest.raises(BagError, match="--gripper-topic must be an absolute name"):
        DemoRecordOptions(Path("unused"), gripper_topic="demo_gripper/pose")


def test_recorder_without_a_tracked_gripper_fails_clearly(tmp_path):
    dom = unique_domain_id()
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "emp_ros.record_demo",
            "-o",
            str(tmp_path / "b"),
            "--wait-timeout",
            "2",
        ],
        cwd=REPO_ROOT,
        env=node_env(dom),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1, res.stderr
    assert "no /demo_gripper/pose message within 2 s" in res.stderr
    assert (tmp_path / "b" / "metadata.yaml").is_file()  # the (empty) bag is still closed properly
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "emp_ros.record_demo",
            "-o",
            str(tmp_path / "c"),
            "--duration",
            "-1",
        ],
        cwd=REPO_ROOT,
        env=node_env(dom),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and "--duration must be > 0" in res.stderr

"""Policy node with a multi-step task over real DDS: segments in order, gripper at subtask ends.

The task file is learned in the test from ONE synthetic pick-and-place demonstration
(4 segments: approach + grasp [close], lift, carry + place [open], retreat). The test
client plays a kinematic robot: it integrates the node's desired twist and publishes the
resulting /ee_pose, so the node drives "the robot" through every segment.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from test_segmentation import _pick_and_place  # noqa: E402

from emp_core.geometry.poses import compose_poses, relative_pose  # noqa: E402
from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec  # noqa: E402
from emp_core.tasks.multistep import learn_multistep_task  # noqa: E402
from emp_core.tasks.taskfile import save_task_file  # noqa: E402
from emp_ros.conversions import fill_pose_msg, twist_from_msg  # noqa: E402
from emp_ros.testing import NodeProcess, TestClient, unique_domain_id, wait_until  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]

POS_TOL = 0.01
SIM_DT = 0.02  # [s] kinematic integration step per exchanged twist


def _status(msg) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


@pytest.fixture(scope="module")
def pick_and_place(tmp_path_factory):
    demo, _, objects = _pick_and_place(seed=0)
    segments = learn_multistep_task(demo, objects)
    path = save_task_file(tmp_path_factory.mktemp("ms") / "pp.npz", segments, name="pick_and_place")
    return path, demo, objects, segments


def _pose_msg(client, pose):
    m = PoseStamped()
    m.header.frame_id = "fr3_link0"
    m.header.stamp = client.node.get_clock().now().to_msg()
    fill_pose_msg(m.pose, pose)
    return m


def test_multistep_segments_and_gripper(pick_and_place):
    path, demo, objects, segments = pick_and_place
    moved = {k: v.copy() for k, v in objects.items()}
    moved["target"][:3] += [0.05, -0.05, 0.0]  # the place target moved since the demo
    goals = [compose_poses(moved[s.task.end.object], s.task.end.keypose) for s in segments]
    dom = unique_domain_id()
    params = {
        "task_file": str(path),
        "control_rate_hz": 200.0,
        "gripper_dwell_s": 0.2,
        "activation_position_tol": POS_TOL,
        "pose_max_age_s": 0.0,
    }
    with (
        NodeProcess("emp_ros.policy_node", domain_id=dom, params=params) as node,
        TestClient(dom) as client,
    ):
        assert client.wait_for_subscriber("/ee_pose", timeout=30.0), node.log_tail()
        assert client.wait_for_subscriber("/objects/target/pose", timeout=30.0), node.log_tail()
        twists = client.subscribe("/emp/desired_twist", TwistStamped)
        status = client.subscribe("/emp/status", DiagnosticArray)
        gripper = client.subscribe("/gripper/command", Float64)
        assert client.wait_for_publisher("/gripper/command", timeout=15.0)
        # the moved poses must arrive (a single publish right after the publisher is created
        # can be lost before the two ends match: the node then runs the nominal layout); the
        # node's status counts what it accepted
        for name in moved:
            client.publisher(f"/objects/{name}/pose", PoseStamped)
            assert client.wait_for_matched(f"/objects/{name}/pose", timeout=30.0), node.log_tail()

        def accepted() -> bool:
            for name, pose in moved.items():
                client.publish(f"/objects/{name}/pose", _pose_msg(client, pose))
            st = status.last
            return st is not None and int(_status(st)["poses_accepted"]) >= len(moved)

        assert wait_until(accepted, timeout=30.0, period=0.25), node.log_tail()
        p = np.array(demo.poses[0])
        trace = []  # (wall time, pose, gripper commands so far)
        deadline = time.monotonic() + 90.0
        finished = False
        # the objects are streamed as a tracker would: the cube rides in the hand between
        # the close and the open command (the node must freeze it, not chase it)
        cube_in_hand, cube = None, moved["cube"]
        step = 0
        while time.monotonic() < deadline:
            if gripper.count == 1:
                if cube_in_hand is None:
                    cube_in_hand = relative_pose(cube, p)
                cube = compose_poses(p, cube_in_hand)
            if step % 3 == 0:
                client.publish("/objects/cube/pose", _pose_msg(client, cube))
                client.publish("/objects/target/pose", _pose_msg(client, moved["target"]))
            step += 1
            client.publish("/ee_pose", _pose_msg(client, p))
            n = twists.count
            if not twists.wait_for_count(n + 2, timeout=2.0):
                continue
            v, w = twist_from_msg(twists.last)
            p = p.copy()
            p[:3] += v * SIM_DT
            q = quat_multiply(quaternion_from_rotvec(w * SIM_DT), p[3:])
            p[3:] = q / np.linalg.norm(q)
            trace.append((time.monotonic(), p.copy(), gripper.count))
            st = status.last
            if st is not None and _status(st).get("task_finished") == "True":
                finished = True
                break
        assert finished, (_status(status.last) if status.last else None, node.log_tail())
        st = _status(status.last)
        assert st["n_segments"] == "4" and st["active_segment"] == "3", st
        assert st["adaptation_failures"] == "0", st
        # the cube in the hand was frozen (and released at the place): the node re-morphed at
        # the segment activations only, not at every pose of the moving cube (600+ without)
        assert int(st["held_poses_frozen"]) > 10 and st["held_object"] == "", st
        assert int(st["adaptations"]) < 40, st
        # the segments were active in order (status samples at 5 Hz)
        seen = [int(_status(m)["active_segment"]) for m in status.snapshot()]
        assert seen == sorted(seen) and set(seen) >= {0, 2, 3}, seen
        # gripper: close after the grasp, open after the place, nothing else
        widths = [m.data for m in gripper.snapshot()]
        assert widths == [0.0, 0.08], widths
        # each command came when the robot was at that segment's (re-morphed) goal: the
        # pose published just before the command arrived
        for k_cmd, seg in ((1, 0), (2, 2)):
            i = next(i for i, (_, _, c) in enumerate(trace) if c >= k_cmd)
            before = trace[max(i - 3, 0)][1]
            assert np.linalg.norm(before[:3] - goals[seg][:3]) < POS_TOL + 0.01, (
                seg,
                before,
                goals[seg],
            )
        # the robot ends at the final (moved) goal
        assert np.linalg.norm(p[:3] - goals[-1][:3]) < POS_TOL
        for m in twists.snapshot()[-100:]:
            v, w = twist_from_msg(m)
            assert np.all(np.isfinite(v)) and np.linalg.norm(v) <= 0.25 + 1e-9

"""Record a closed-loop run to a rosbag2 MCAP, replay its inputs into a fresh policy node.

The run: sim (lockstep, paced) + controller + policy on the generated book-placing task; the
target object's pose is streamed at 30 Hz and moved mid-run. ``emp-record`` records
``/ee_pose``, ``/objects/target/pose`` and ``/emp/desired_twist``. Then ``emp-play`` replays the
two input topics into a new policy node (wall clock): every replayed message arrives, and
the new node's twists match the recorded ones, aligned on bag time.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped, TwistStamped  # noqa: E402

from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec  # noqa: E402
from emp_core.io.bag import BagReader, deserialize_message  # noqa: E402
from emp_core.tasks.learning import learn_task, load_any_demo  # noqa: E402
from emp_core.tasks.taskfile import save_task_file  # noqa: E402
from emp_ros.conversions import fill_pose_msg, twist_from_msg  # noqa: E402
from emp_ros.policy_node import PARAMETERS as POLICY_PARAMETERS  # noqa: E402
from emp_ros.testing import (  # noqa: E402
    REPO_ROOT,
    NodeProcess,
    TestClient,
    node_env,
    unique_domain_id,
    wait_until,
)

pytestmark = pytest.mark.ros  # sim, controller, policy, recorder and player processes

TOPICS = ["/ee_pose", "/objects/target/pose", "/emp/desired_twist"]
TWIST_HZ = float(POLICY_PARAMETERS["control_rate_hz"])  # the policy node's default rate


def _stream(client, stop, holder):
    nxt = time.monotonic()
    while not stop.is_set():
        m = PoseStamped()
        m.header.frame_id = "fr3_link0"
        m.header.stamp = client.node.get_clock().now().to_msg()
        fill_pose_msg(m.pose, holder["pose"])
        client.publish("/objects/target/pose", m)
        nxt += 1.0 / 30.0
        time.sleep(max(0.0, nxt - time.monotonic()))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("replay")
    seg = learn_task(load_any_demo("builtin:book_placing"), end_object="target")
    task_file = save_task_file(tmp / "task.npz", seg)
    nominal = np.array(seg.task.nominal_object_poses["target"])
    dom = unique_domain_id()
    bag = tmp / "run1"
    common = {"use_sim_time": True}
    with (
        NodeProcess(
            "sim.sim_node",
            domain_id=dom,
            params={
                "scene": "empty",
                "mode": "lockstep",
                "lockstep_max_rtf": 1.0,
                "camera_enabled": False,
            },
        ),
        NodeProcess(
            "emp_ros.controller_node", domain_id=dom, params={**common, "publish_divider": 5}
        ),
        NodeProcess(
            "emp_ros.policy_node",
            domain_id=dom,
            params={**common, "task_file": str(task_file), "assume_nominal_objects": False},
        ) as pol,
        TestClient(dom, use_sim_time=True) as client,  # stamps on the graph's (sim) clock
    ):
        assert client.wait_for_subscriber("/objects/target/pose", timeout=60.0), pol.log_tail()
        twists = client.subscribe("/emp/desired_twist", TwistStamped)
        assert twists.wait_for_count(10, timeout=60.0), pol.log_tail()
        holder = {"pose": nominal.copy()}
        stop = threading.Event()
        streamer = threading.Thread(target=_stream, args=(client, stop, holder), daemon=True)
        # the object topic exists (so the recorder can discover it) before anything is sent on it
        client.publisher("/objects/target/pose", PoseStamped)
        rec = NodeProcess("emp_ros.record", domain_id=dom, args=[*TOPICS, "-o", str(bag)])
        with rec:
            for topic in TOPICS:
                assert rec.wait_for_log(f"subscribed {topic} ", timeout=60.0), rec.log_tail()
            # the arm rests (no object pose yet, zero twists) until the recorder listens on all
            # three topics -- the policy and the recorder both matched on the object topic -- so
            # the bag holds the pose the policy latched as its start and the very first object
            # pose the policy adapted to; now the object appears
            assert client.wait_for_matched("/objects/target/pose", timeout=60.0, count=2), (
                rec.log_tail()
            )
            streamer.start()

            def sim_seconds(seconds: float) -> None:
                # the policy publishes TWIST_HZ twists per second of SIM time: counting them
                # paces the script in sim time however slowly a loaded machine runs the sim
                n = twists.count + int(round(seconds * TWIST_HZ))
                assert twists.wait_for_count(n, timeout=60.0 + 20.0 * seconds), pol.log_tail()

            sim_seconds(2.0)  # the arm moves toward the keypose (nominal object)
            for i in range(1, 31):  # then the object moves and turns over 1 s
                s = i / 30.0
                p = nominal.copy()
                p[:3] += s * np.array([0.04, -0.05, 0.02])
                p[3:] = quat_multiply(quaternion_from_rotvec([0, 0, s * 0.3]), nominal[3:])
                holder["pose"] = p
                sim_seconds(1.0 / 30.0)
            sim_seconds(2.0)
            rec.stop()
        stop.set()
        streamer.join(2.0)
        assert rec.returncode == 0, rec.log_tail()
    return bag, task_file


def _messages(bag, topic, msgtype):
    out = []
    with BagReader(bag) as r:
        for m in r.messages([topic]):
            out.append((m.timestamp_ns, deserialize_message(m.data, msgtype)))
    return out


# Closed loop of several processes on 2 shared cores: its timing criteria can miss under CPU
# contention, so one rerun is allowed (pytest-rerunfailures; the same assertions).
@pytest.mark.flaky(reruns=1)
def test_replay_into_fresh_policy_node(recorded):
    bag, task_file = recorded
    ee = _messages(bag, "/ee_pose", "geometry_msgs/msg/PoseStamped")
    obj = _messages(bag, "/objects/target/pose", "geometry_msgs/msg/PoseStamped")
    tw = _messages(bag, "/emp/desired_twist", "geometry_msgs/msg/TwistStamped")
    assert len(ee) > 300 and len(obj) > 100 and len(tw) > 300, (len(ee), len(obj), len(tw))
    t0_bag = min(ee[0][0], obj[0][0])
    # the recording holds every input the policy acted on: it moved only after the first
    # recorded object pose (else the replayed node would lack what the recorded one had)
    t_moving = next(t for t, m in tw if np.linalg.norm(twist_from_msg(m)[0]) > 0.0)
    assert t_moving > obj[0][0], (
        (t_moving - obj[0][0]) * 1e-9,
        "s: twists before the first recorded object pose",
    )
    dom = unique_domain_id()
    with (
        NodeProcess(
            "emp_ros.policy_node",
            domain_id=dom,
            params={
                "task_file": str(task_file),
                "assume_nominal_objects": False,
                "pose_max_age_s": 0.0,
            },
        ) as pol,
        TestClient(dom) as client,
    ):
        got_ee = client.subscribe("/ee_pose", PoseStamped)
        got_obj = client.subscribe("/objects/target/pose", PoseStamped)
        got_tw = client.subscribe("/emp/desired_twist", TwistStamped)
        assert client.wait_for_subscriber("/ee_pose", timeout=60.0), pol.log_tail()
        play = subprocess.run(
            [
                sys.executable,
                "-m",
                "emp_ros.play",
                str(bag),
                "--topics",
                "/ee_pose",
                "/objects/target/pose",
                "--wait-for-subscribers",
                "2",
                "--wait-timeout",
                "30",
            ],
            cwd=REPO_ROOT,
            env=node_env(dom),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert play.returncode == 0, play.stderr
        # every message accounted for: the player published all, our subscribers received all
        assert wait_until(
            lambda: got_ee.count >= len(ee) and got_obj.count >= len(obj), timeout=10.0
        )
        assert got_ee.count == len(ee) and got_obj.count == len(obj), (
            got_ee.count,
            len(ee),
            got_obj.count,
            len(obj),
        )
        # align: the replayed stream's first input arrival <-> the bag's first input
        t_first_in = min(got_ee.times[0], got_obj.times[0])
        rec_t = np.array([(t - t0_bag) * 1e-9 for t, _ in tw])
        # the new node's twists cover the recorded span (it publishes at its control rate)
        assert wait_until(lambda: got_tw.times[-1] - t_first_in > rec_t[-1], timeout=10.0)
    rec_v = np.array([np.concatenate(twist_from_msg(m)) for _, m in tw])
    new_t = np.array(got_tw.times) - t_first_in
    new_v = np.array([np.concatenate(twist_from_msg(m)) for m in got_tw.snapshot()])
    window = (new_t > 0.2) & (new_t < rec_t[-1] - 0.2)
    errs, errs_w = [], []
    cmp_t = new_t[window]
    for t, v in zip(cmp_t, new_v[window], strict=True):
        j = np.searchsorted(rec_t, t)
        cands = [k for k in (j - 2, j - 1, j, j + 1) if 0 <= k < len(rec_t)]
        errs.append(min(np.linalg.norm(rec_v[k, :3] - v[:3]) for k in cands))
        errs_w.append(min(np.linalg.norm(rec_v[k, 3:] - v[3:]) for k in cands))
    errs, errs_w = np.array(errs), np.array(errs_w)
    assert errs.size > 200
    w_scale = np.percentile(np.linalg.norm(rec_v[:, 3:], axis=1), 90)
    print(
        f"\n[replay] angular: median {1e3 * np.median(errs_w):.2f} mrad/s, "
        f"p90 {1e3 * np.percentile(errs_w, 90):.2f} mrad/s, max {1e3 * errs_w.max():.1f} mrad/s "
        f"(recorded |w| p90 {1e3 * w_scale:.1f} mrad/s)"
    )
    # stated tolerance: median below 2 mm/s, 90 % below 10 mm/s. Inputs are identical; what
    # differs between the run and its replay is timing: a few ms of alignment, and when each
    # adaptation swap lands relative to the control ticks (the morph itself is deterministic)
    print(
        f"\n[replay] {errs.size} twists compared: median {1e3 * np.median(errs):.2f} mm/s, "
        f"p90 {1e3 * np.percentile(errs, 90):.2f} mm/s, max {1e3 * errs.max():.1f} mm/s; "
        f"{got_ee.count}/{len(ee)} ee poses and {got_obj.count}/{len(obj)} object poses replayed"
    )
    bad = cmp_t[errs > 1e-2]
    where = (
        f"errors > 10 mm/s at t = {bad.min():.2f} .. {bad.max():.2f} s ({bad.size})"
        if bad.size
        else ""
    )
    assert np.median(errs) < 2e-3, (np.median(errs), where)
    assert np.percentile(errs, 90) < 1e-2, (np.percentile(errs, 90), where)
    # angular twists, stated tolerance: median below 5 mrad/s, 90 % below 20 mrad/s (the
    # recorded |w| reaches ~0.8 rad/s while the object turns; measured: median and p90 0,
    # max 54 mrad/s at the adaptation swaps, as for the linear part)
    bad_w = cmp_t[errs_w > 2e-2]
    where_w = (
        f"errors > 20 mrad/s at t = {bad_w.min():.2f} .. {bad_w.max():.2f} s ({bad_w.size})"
        if bad_w.size
        else ""
    )
    assert w_scale > 0.1  # the run really turns the object (and the hand)
    assert np.median(errs_w) < 5e-3, (np.median(errs_w), where_w)
    assert np.percentile(errs_w, 90) < 2e-2, (np.percentile(errs_w, 90), where_w)

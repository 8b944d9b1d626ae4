"""The EMP policy node over real DDS: twist stream, adaptation, bad input, status."""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped  # noqa: E402

from emp_core.tasks.learning import learn_task, load_any_demo  # noqa: E402
from emp_core.tasks.taskfile import load_task_file, save_task_file  # noqa: E402
from emp_ros.conversions import fill_pose_msg, twist_from_msg  # noqa: E402
from emp_ros.testing import NodeProcess, TestClient, unique_domain_id, wait_until  # noqa: E402

pytestmark = pytest.mark.ros  # every test starts a policy node process


@pytest.fixture(scope="module")
def task_file(tmp_path_factory):
    demo = load_any_demo("builtin:book_placing")
    seg = learn_task(demo, end_object="target")
    return save_task_file(tmp_path_factory.mktemp("task") / "task.npz", seg)


def _status(msg) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


def _pose_msg(client, pose, stamp_now=True):
    m = PoseStamped()
    m.header.frame_id = "fr3_link0"
    if stamp_now:
        m.header.stamp = client.node.get_clock().now().to_msg()
    fill_pose_msg(m.pose, pose)
    return m


@pytest.fixture(scope="module")
def running(task_file):
    dom = unique_domain_id()
    params = {
        "task_file": str(task_file),
        "control_rate_hz": 200.0,
        "pose_max_age_s": 0.5,
        "max_linear_speed": 0.25,
        "max_angular_speed": 1.0,
        "stall_window_s": 1.0,
    }
    with (
        NodeProcess("emp_ros.policy_node", domain_id=dom, params=params) as node,
        TestClient(dom) as client,
    ):
        assert client.wait_for_subscriber("/ee_pose", timeout=30.0), node.log_tail()
        assert client.wait_for_subscriber("/objects/target/pose", timeout=30.0), node.log_tail()
        twists = client.subscribe("/emp/desired_twist", TwistStamped)
        status = client.subscribe("/emp/status", DiagnosticArray)
        yield node, client, twists, status


def _wait_status(status, pred, timeout=15.0):
    return status.wait_for(lambda m: pred(_status(m)), timeout=timeout, after_count=status.count)


def test_zero_twist_without_ee_pose_then_policy_velocity(running, task_file):
    node, client, twists, status = running
    assert twists.wait_for_count(20, timeout=20.0), node.log_tail()
    v, w = twist_from_msg(twists.last)
    assert np.allclose(v, 0) and np.allclose(w, 0)  # no /ee_pose yet -> zero twist
    bundle = load_task_file(task_file)
    seg = bundle.segments[0]
    # the task starts at the robot: with the robot at the demonstration's start and the
    # objects where they were, the adapted policy is (numerically) the nominal one
    pose = np.asarray(seg.demo.poses[0])
    deadline = time.monotonic() + 15.0
    got = None
    while time.monotonic() < deadline:
        client.publish("/ee_pose", _pose_msg(client, pose))
        got = twists.wait_for(
            lambda m: np.linalg.norm(twist_from_msg(m)[0]) > 1e-6,
            timeout=0.2,
            after_count=twists.count,
        )
        if got is not None:
            break
    assert got is not None, node.log_tail()
    v_ref, w_ref = seg.policy.velocity(pose)
    s = np.linalg.norm(v_ref)
    if s > 0.25:
        v_ref = v_ref * 0.25 / s
    v, w = twist_from_msg(got)
    # identity object poses: the adapted policy is (numerically) the nominal one
    assert np.allclose(v, v_ref, atol=1e-4), (v, v_ref)
    assert np.allclose(w, w_ref, atol=1e-3), (w, w_ref)
    # the stream keeps flowing (its rate and gaps are measured by benchmarks.policy_timing)
    n = twists.count
    assert twists.wait_for_count(n + 100, timeout=20.0), node.log_tail()


def test_moved_object_adapts_and_bad_poses_rejected(running, task_file):
    node, client, twists, status = running
    bundle = load_task_file(task_file)
    seg = bundle.segments[0]
    nominal = np.array(bundle.nominal_object_poses["target"])
    first = _wait_status(status, lambda s: True)
    assert first is not None
    v0 = int(_status(first)["policy_version"])
    moved = nominal.copy()
    moved[:3] += [0.05, -0.08, 0.02]
    ok = wait_until(
        lambda: (
            (client.publish("/objects/target/pose", _pose_msg(client, moved)) or True)
            and int(_status(status.last)["policy_version"]) > v0
        ),
        timeout=20.0,
        period=0.05,
    )
    assert ok, node.log_tail()
    st = _status(status.last)
    assert st["last_error"] == "" and float(st["adaptation_latency_ms"]) > 0
    # the served policy now ends at the moved keypose: compare with an in-process adaptation
    adapter = seg.make_adapter("emp")
    res = adapter.adapt({"target": moved}, robot_pose=None)
    assert res.report.ok
    assert (
        np.linalg.norm(res.policy.attractor_pose[:3] - (moved[:3] + seg.task.end.keypose[:3]))
        < 1e-6
    )

    version = int(st["policy_version"])
    rejected = int(st["poses_rejected"])
    bad = moved.copy()
    bad[0] = math.nan
    unnorm = moved.copy()
    unnorm[3:] *= 3.0
    far = moved.copy()
    far[:3] += [2.0, 0, 0]  # a jump: rejected until confirmed
    stale = _pose_msg(client, moved + np.array([0.01, 0, 0, 0, 0, 0, 0]))
    stale.header.stamp.sec -= 5
    # the node reads the newest pose of a topic (keep-last 1): one bad pose at a time
    for i, m in enumerate([*(_pose_msg(client, p) for p in (bad, unnorm, far)), stale]):
        client.publish("/objects/target/pose", m)
        got = _wait_status(status, lambda s, i=i: int(s["poses_rejected"]) >= rejected + i + 1)
        assert got is not None, (i, _status(status.last))
    assert int(_status(got)["policy_version"]) == version
    # the twist stays finite and saturated
    client.publish("/ee_pose", _pose_msg(client, np.asarray(seg.demo.poses[0])))
    for m in twists.snapshot()[-200:]:
        v, w = twist_from_msg(m)
        assert np.all(np.isfinite(v)) and np.all(np.isfinite(w))
        assert np.linalg.norm(v) <= 0.25 + 1e-9 and np.linalg.norm(w) <= 1.0 + 1e-9


def test_stale_object_stream_reported(running):
    node, client, twists, status = running
    # nothing has been published on the object topic for a while: the node holds the last
    # adaptation and says the object is stale
    got = _wait_status(status, lambda s: "target" in s["stale_objects"], timeout=10.0)
    assert got is not None, _status(status.last)
    assert got.status[0].level == DiagnosticStatus.WARN
    n = twists.count
    assert twists.wait_for_count(n + 50, timeout=5.0)  # the twist stream continues


def test_a_tcp_that_gets_no_closer_to_its_goal_is_reported(running, task_file):
    """The arm held 20 cm short of the served goal (out of reach, blocked) while the policy
    drives it: WARN with the distance after stall_window_s (1 s here), and no longer once the
    TCP gets closer."""
    node, client, twists, status = running
    bundle = load_task_file(task_file)
    seg = bundle.segments[0]
    goal = np.asarray(seg.policy.attractor_pose)
    # the object back at its demonstration pose: the served goal is the nominal attractor
    nominal = np.array(bundle.nominal_object_poses["target"])
    v0 = int(_status(status.last)["policy_version"])
    assert wait_until(
        lambda: (client.publish("/objects/target/pose", _pose_msg(client, nominal)) or True)
        and int(_status(status.last)["policy_version"]) > v0,
        timeout=20.0,
        period=0.05,
    ), node.log_tail()
    stuck = goal.copy()
    stuck[:3] += [0.0, 0.2, 0.0]

    def publish(pose):
        return client.publish("/ee_pose", _pose_msg(client, pose)) or True

    def stalled():
        s = None if status.last is None else _status(status.last)
        return s is not None and s["no_progress_s"] != "" and float(s["no_progress_s"]) >= 1.3

    assert wait_until(lambda: publish(stuck) and stalled(), timeout=20.0,
                      period=0.02), (_status(status.last), node.log_tail())  # fmt: skip
    got = status.last  # stalled for 1.3 s or longer (window 1 s)
    assert got.status[0].level == DiagnosticStatus.WARN
    assert "no progress toward the goal for" in got.status[0].message, got.status[0].message
    assert float(_status(got)["goal_distance_m"]) == pytest.approx(0.2, abs=0.03)
    # the TCP moves on toward the goal: progress, the warning goes
    closer = [goal + np.r_[0.0, 0.2 * (1 - f), 0.0, 0, 0, 0, 0] for f in np.linspace(0, 0.9, 60)]
    for pose in closer:
        publish(pose)
        time.sleep(0.02)
    got = _wait_status(status, lambda s: True, timeout=5.0)  # the first report after
    assert got is not None
    assert float(_status(got)["no_progress_s"] or 0.0) < 1.0, _status(got)
    assert "no progress toward the goal" not in got.status[0].message


def test_missing_task_file_fails_cleanly(tmp_path):
    dom = unique_domain_id()
    with NodeProcess(
        "emp_ros.policy_node", domain_id=dom, params={"task_file": str(tmp_path / "nope.npz")}
    ) as node:
        assert wait_until(lambda: not node.running(), timeout=30.0)
        code = node.stop()
    assert code == 1
    assert "task file not found" in node.log_text()


def _child_pids(pid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (an orphan's exit is reaped by init, or not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_control_thread_and_worker_scheduling(running):
    node, client, twists, status = running
    got = _wait_status(status, lambda s: True)
    assert got is not None
    sched = _status(got)["control_scheduling"]
    children = _child_pids(node.pid)  # the adaptation worker (and multiprocessing's tracker)
    workers = [c for c in children if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()]
    assert len(workers) == 1, children
    worker_policy = os.sched_getscheduler(workers[0]) & ~os.SCHED_RESET_ON_FORK
    if sched.startswith("SCHED_FIFO"):
        # the spinning (main) thread; threads and processes it starts get normal scheduling
        assert os.sched_getscheduler(node.pid) == os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        assert os.sched_getparam(node.pid).sched_priority == 10
        # and the threads it had at the end of its construction (DDS delivery, results)
        tids = [int(t) for t in os.listdir(f"/proc/{node.pid}/task")]
        fifo = [
            t for t in tids if os.sched_getscheduler(t) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
        ]
        assert len(fifo) > 1, (len(fifo), len(tids))
        # the worker below the control thread: it can never delay a twist
        assert worker_policy == os.SCHED_FIFO
        assert os.sched_getparam(workers[0]).sched_priority == 5
        assert _status(got)["adaptation_scheduling"] == "SCHED_FIFO 5"
    else:  # not permitted here (no CAP_SYS_NICE / rtprio limit): normal scheduling, said so
        assert sched.startswith("normal ("), sched
        assert os.sched_getscheduler(node.pid) == os.SCHED_OTHER
        assert worker_policy == os.SCHED_OTHER
        assert _status(got)["adaptation_scheduling"] == "normal"


@pytest.mark.parametrize(
    "params, message",
    [
        # the parameter's descriptor range (rclpy refuses it at declaration)
        ({"control_priority": 100}, "control_priority out of range. Min: 0, Max: 99"),
        ({"adaptation_priority": 10}, "adaptation_priority must be 0 or below control_priority"),
        (
            {"control_priority": 0, "adaptation_priority": 5},
            "adaptation_priority must be 0 or below control_priority (0), got 5",
        ),
    ],
)
def test_bad_priorities_fail_cleanly(task_file, params, message):
    dom = unique_domain_id()
    with NodeProcess(
        "emp_ros.policy_node", domain_id=dom, params={"task_file": str(task_file), **params}
    ) as node:
        assert wait_until(lambda: not node.running(), timeout=30.0)
        code = node.stop()
    assert code == 1
    assert message in node.log_text()


def test_killed_node_leaves_no_worker_behind(task_file):
    dom = unique_domain_id()
    with NodeProcess(
        "emp_ros.policy_node", domain_id=dom, params={"task_file": str(task_file)}
    ) as node:
        assert node.wait_for_log("control thread scheduling", timeout=60.0), node.log_tail()
        children = _child_pids(node.pid)
        assert children, "no adaptation worker process"
        os.kill(node.pid, signal.SIGKILL)
        node.proc.wait(10.0)
        # the worker sees its pipe close and exits (they are not our children: poll /proc)
        assert wait_until(lambda: not any(_alive(c) for c in children), timeout=10.0), [
            Path(f"/proc/{c}/cmdline").read_bytes() for c in children if _alive(c)
        ]


def test_symmetric_object_adapted_to_its_nearest_equivalent(task_file):
    """``object_symmetries``: a target tipped 90 deg (a cube symmetry) is adapted to as the
    upright equivalent nearest its demonstration pose, not to its tipped frame."""
    _check_symmetric_adaptation(task_file, {"object_symmetries": "target:cube"})


@pytest.fixture(scope="module")
def symmetric_task_file(task_file, tmp_path_factory):
    """The task file with the target's cube symmetry recorded in its task."""
    import dataclasses

    from emp_core.tasks.taskfile import save_task_file

    seg = load_task_file(task_file).segments[0]
    task = dataclasses.replace(seg.task, symmetries={"target": "cube"})
    out = tmp_path_factory.mktemp("symmetric") / "task.npz"
    return save_task_file(out, [dataclasses.replace(seg, task=task)], name="symmetric")


def test_task_file_symmetries_used_without_the_parameter(symmetric_task_file):
    """The symmetry recorded in the task file applies with ``object_symmetries`` unset."""
    assert load_task_file(symmetric_task_file).symmetries == {"target": "cube"}
    _check_symmetric_adaptation(symmetric_task_file, {})


def test_parameter_overrides_task_file_symmetries(symmetric_task_file):
    """``object_symmetries: "target:none"`` turns the task's symmetry off: no accepted pose of
    the tipped target is mapped to another equivalent."""
    from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec

    bundle = load_task_file(symmetric_task_file)
    nominal = np.array(bundle.nominal_object_poses["target"])
    tipped = nominal.copy()
    tipped[3:] = quat_multiply(nominal[3:], quaternion_from_rotvec([np.pi / 2, 0.0, 0.0]))
    ee = np.asarray(bundle.segments[0].demo.poses[0])
    dom = unique_domain_id()
    params = {"task_file": str(symmetric_task_file), "object_symmetries": "target:none"}
    with (
        NodeProcess("emp_ros.policy_node", domain_id=dom, params=params) as node,
        TestClient(dom) as client,
    ):
        assert client.wait_for_subscriber("/objects/target/pose", timeout=30.0), node.log_tail()
        status = client.subscribe("/emp/status", DiagnosticArray)

        def adapted():
            client.publish("/ee_pose", _pose_msg(client, ee))
            client.publish("/objects/target/pose", _pose_msg(client, tipped))
            st = _status(status.last) if status.last is not None else {}
            return int(st.get("poses_accepted", 0)) >= 5

        assert wait_until(adapted, timeout=30.0, period=0.05), node.log_tail()
        assert int(_status(status.last)["poses_symmetry_mapped"]) == 0


def _check_symmetric_adaptation(task_file, symmetry_params):
    """The node, fed a target tipped 90 deg, serves the twist of the policy adapted to the
    upright equivalent (``symmetry_params``: how the node learns of the symmetry)."""
    from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec
    from emp_core.geometry.symmetry import canonical_pose

    bundle = load_task_file(task_file)
    seg = bundle.segments[0]
    nominal = np.array(bundle.nominal_object_poses["target"])
    tipped = nominal.copy()
    tipped[:3] += [0.03, -0.04, 0.0]
    tipped[3:] = quat_multiply(nominal[3:], quaternion_from_rotvec([np.pi / 2, 0.0, 0.0]))
    upright = canonical_pose(tipped, nominal, "cube")
    ee = np.asarray(seg.demo.poses[0])
    expected = seg.make_adapter("emp").adapt({"target": upright}, robot_pose=ee)
    as_tipped = seg.make_adapter("emp").adapt({"target": tipped}, robot_pose=ee)
    assert expected.report.ok
    v_ref, w_ref = expected.policy.velocity(ee)
    s = np.linalg.norm(v_ref)
    v_ref = v_ref * min(1.0, 0.25 / s)
    w_ref = w_ref * min(1.0, 1.0 / np.linalg.norm(w_ref))
    dom = unique_domain_id()
    params = {"task_file": str(task_file), **symmetry_params,
              "max_linear_speed": 0.25, "max_angular_speed": 1.0}
    with (
        NodeProcess("emp_ros.policy_node", domain_id=dom, params=params) as node,
        TestClient(dom) as client,
    ):
        assert client.wait_for_subscriber("/objects/target/pose", timeout=30.0), node.log_tail()
        status = client.subscribe("/emp/status", DiagnosticArray)
        twists = client.subscribe("/emp/desired_twist", TwistStamped)

        def adapted():
            client.publish("/ee_pose", _pose_msg(client, ee))
            client.publish("/objects/target/pose", _pose_msg(client, tipped))
            st = _status(status.last) if status.last is not None else {}
            return int(st.get("policy_version", 0)) >= 1 and int(st["poses_symmetry_mapped"]) >= 1

        assert wait_until(adapted, timeout=30.0, period=0.05), node.log_tail()
        assert _status(status.last)["last_error"] == ""
        got = None
        deadline = time.monotonic() + 10.0
        while got is None and time.monotonic() < deadline:
            client.publish("/ee_pose", _pose_msg(client, ee))
            got = twists.wait_for(
                lambda m: np.linalg.norm(twist_from_msg(m)[0]) > 1e-6,
                timeout=0.2, after_count=twists.count,
            )
        assert got is not None, node.log_tail()
    v, w = twist_from_msg(got)
    assert np.allclose(v, v_ref, atol=1e-6), (v, v_ref)
    assert np.allclose(w, w_ref, atol=1e-6), (w, w_ref)
    if as_tipped.report.ok:  # the tipped frame gives a twist 1000x farther than the tolerance
        v_tip, w_tip = as_tipped.policy.velocity(ee)
        v_tip = v_tip * min(1.0, 0.25 / np.linalg.norm(v_tip))
        w_tip = w_tip * min(1.0, 1.0 / np.linalg.norm(w_tip))
        assert np.linalg.norm(np.r_[v - v_tip, w - w_tip]) > 1e-3


@pytest.mark.parametrize(
    "spec, message",
    [
        ("shelf:cube", "object_symmetries names ['shelf'], which the task does not use"),
        ("target:sphere", "Unknown symmetry group 'sphere'"),
    ],
)
def test_bad_object_symmetries_fail_cleanly(task_file, spec, message):
    dom = unique_domain_id()
    with NodeProcess(
        "emp_ros.policy_node", domain_id=dom,
        params={"task_file": str(task_file), "object_symmetries": spec},
    ) as node:
        assert wait_until(lambda: not node.running(), timeout=30.0)
        code = node.stop()
    assert code == 1
    assert message in node.log_text()

"""Topic-level safety of the nodes, driven as an outside client would (real nodes over DDS).

* poses in a foreign frame are refused and counted, or transformed when a static transform
  for that frame is configured;
* poses stamped in the future are refused; a stream that stops is stale whatever its stamps;
* status tells the truth: it keeps coming on the steady clock and turns ERROR when the
  simulator dies (controller without joint states, policy without /ee_pose) and when
  adaptations fail repeatedly; it is also on the standard ``/diagnostics``;
* a 1 kHz pose flood on a subscribed topic is read at the node's input rate, not message by
  message (the timing effect is measured by ``benchmarks/policy_timing.py --flood-hz``).

The pure rules (PoseGate, FrameResolver) are unit-tested at the top, without ROS.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from emp_core.control.pose_gate import PoseGate
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.frames import FrameResolver, parse_frame_transforms
from emp_core.geometry.poses import compose_poses
from emp_core.geometry.rotations import quaternion_from_rotvec
from emp_ros.testing import (
    NodeProcess,
    PoseStreamer,
    TestClient,
    closed_loop_graph,
    launch_graph,
    stop_launched,
    unique_domain_id,
    wait_until,
)

IDENTITY = np.array([0.4, 0.1, 0.3, 0.0, 0.0, 0.0, 1.0])
CAMERA = "camera_color_optical_frame"


# ------------------------------------------------------------------------------ pure rules
def test_gate_rejects_stamps_from_the_future_within_tolerance_only():
    gate = PoseGate(max_age=0.5, max_future=0.05)
    assert gate.check(IDENTITY, stamp=10.04, now=10.0).accepted  # 40 ms ahead: clock jitter
    d = gate.check(IDENTITY, stamp=3610.0, now=10.0)  # 1 h ahead
    assert not d.accepted and d.reason.startswith("future:")
    assert gate.rejected == {"future": 1}
    # wall-clock stamps in a sim-time graph
    assert not gate.check(IDENTITY, stamp=1.7e9, now=12.0).accepted


def test_gate_staleness_by_arrival_even_with_fresh_looking_stamps():
    gate = PoseGate(max_age=0.5, max_future=0.05)
    assert gate.check(IDENTITY, stamp=10.03, now=10.0, received=100.0).accepted
    # the node clock froze (a dead simulator) but wall time goes on: stale by arrival
    assert not gate.is_stale(now=10.0, received=100.4)
    assert gate.is_stale(now=10.0, received=100.6)
    assert gate.age(now=10.0, received=101.0) == pytest.approx(1.0)
    # by stamp alone too
    assert gate.is_stale(now=10.7, received=100.1)
    assert PoseGate().age(0.0) == np.inf


def test_frame_resolver_refuses_unknown_frames_and_transforms_configured_ones():
    cam2base = np.concatenate([[0.5, 0.0, 0.8], quaternion_from_rotvec([np.pi / 2, 0.0, 0.0])])
    fr = FrameResolver("fr3_link0", {CAMERA: cam2base})
    assert fr.refusal("fr3_link0") == ""
    assert fr.refusal(CAMERA) == ""
    why = fr.refusal("map")
    assert why.startswith("frame:") and "'map'" in why and CAMERA in why
    assert "empty frame_id" in fr.refusal("")
    assert FrameResolver("fr3_link0", accept_empty=True).refusal("") == ""
    pose = np.array([0.1, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0])
    before = pose.copy()
    out = fr.to_base(pose, CAMERA)
    np.testing.assert_allclose(out, compose_poses(cam2base, pose), atol=1e-12)
    np.testing.assert_allclose(out[:3], [0.6, -0.2, 0.8], atol=1e-12)  # y -> z, z -> -y
    np.testing.assert_array_equal(pose, before)  # the caller's array is untouched
    np.testing.assert_array_equal(fr.to_base(pose, "fr3_link0"), pose)
    with pytest.raises(InvalidInputError, match="frame: pose in 'map'"):
        fr.to_base(pose, "map")


def test_frame_transforms_parameter_is_validated():
    assert parse_frame_transforms("", "fr3_link0") == {}
    got = parse_frame_transforms("{cam: [0, 0, 1, 0, 0, 0, 2.0]}", "fr3_link0")
    np.testing.assert_allclose(got["cam"][3:], [0, 0, 0, 1])  # normalised
    with pytest.raises(InvalidInputError, match="'cam'"):
        parse_frame_transforms("{cam: [0, 0, 1]}", "fr3_link0")
    with pytest.raises(InvalidInputError, match="base frame"):
        parse_frame_transforms("{fr3_link0: [0, 0, 0, 0, 0, 0, 1]}", "fr3_link0")
    with pytest.raises(InvalidInputError, match="mapping"):
        parse_frame_transforms("[1, 2]", "fr3_link0")


# ------------------------------------------------------------------------------ over DDS

@pytest.fixture(scope="module")
def task(tmp_path_factory):
    from emp_core.tasks.learning import learn_task, load_any_demo
    from emp_core.tasks.taskfile import save_task_file

    seg = learn_task(load_any_demo("builtin:book_placing"), end_object="target")
    path = save_task_file(tmp_path_factory.mktemp("safety") / "task.npz", seg)
    return path, seg


def _values(msg, name):
    for st in msg.status:
        if st.name == name:
            return st, {kv.key: kv.value for kv in st.values}
    return None, None


def _pose_msg(client, pose, frame="fr3_link0", ahead_s=0.0):
    from geometry_msgs.msg import PoseStamped

    from emp_ros.conversions import fill_pose_msg

    m = PoseStamped()
    m.header.frame_id = frame
    t = client.node.get_clock().now().nanoseconds + int(ahead_s * 1e9)
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(t, 1_000_000_000)
    fill_pose_msg(m.pose, pose)
    return m


def _policy(dom, task_file, **params):
    base = {
        "task_file": str(task_file),
        "assume_nominal_objects": False,
        "adaptation_process": False,
        "status_rate_hz": 10.0,
        "max_linear_speed": 0.25,
    }
    return NodeProcess("emp_ros.policy_node", domain_id=dom, params={**base, **params})


def _publish_until_adapted(client, status, messages, timeout=20.0) -> bool:
    """Publish ``messages()`` (a list of (topic, msg)) every 50 ms until the policy reports
    its first adaptation (policy_version >= 1); False on timeout."""

    def adapted() -> bool:
        for topic, msg in messages():
            client.publish(topic, msg)
        m = status.last
        return m is not None and int(_values(m, "emp_policy")[1]["policy_version"]) >= 1

    return wait_until(adapted, timeout=timeout, period=0.05)


def _wait_policy(status, pred, timeout=15.0):
    def ok(m):
        st, v = _values(m, "emp_policy")
        return st is not None and pred(st, v)

    return status.wait_for(ok, timeout=timeout, after_count=status.count)


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_policy_refuses_foreign_frames_and_future_stamps_and_transforms_configured_frames(task):
    """Today's policy node used a camera-frame pose as a base-frame one and accepted stamps
    from the future (staleness then never fired): both are refused and counted now, and a
    configured static transform brings a camera-frame pose to the right goal."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import PoseStamped, TwistStamped

    from emp_ros.conversions import twist_from_msg

    task_file, seg = task
    nominal = np.array(seg.task.nominal_object_poses["target"], dtype=float)
    moved = nominal.copy()
    moved[:3] += [0.04, -0.06, 0.0]
    # camera2base: the optical frame 1 m above the base, looking down (a rotation about x)
    cam2base = np.concatenate([[0.0, 0.0, 1.0], quaternion_from_rotvec([np.pi, 0.0, 0.0])])
    from emp_core.geometry.poses import relative_pose

    moved_in_cam = relative_pose(moved, cam2base)  # the same physical pose, camera frame
    # quoted, so that rcl hands the node one YAML string (as for the obstacles parameter)
    values = ", ".join(f"{v:.12g}" for v in cam2base)
    transforms = f"'{{{CAMERA}: [{values}]}}'"
    dom = unique_domain_id()
    with (
        _policy(dom, task_file, frame_transforms=transforms) as node,
        TestClient(dom) as client,
    ):
        assert client.wait_for_subscriber("/objects/target/pose", timeout=30.0), node.log_tail()
        assert client.wait_for_subscriber("/ee_pose", timeout=30.0), node.log_tail()
        status = client.subscribe("/emp/status", DiagnosticArray)
        diagnostics = client.subscribe("/diagnostics", DiagnosticArray)
        twists = client.subscribe("/emp/desired_twist", TwistStamped)
        client.publisher("/objects/target/pose", PoseStamped)
        assert client.wait_for_matched("/objects/target/pose", timeout=30.0), node.log_tail()

        # 1. a pose in an unconfigured frame: refused, counted, reported; nothing adapted
        def frame_rejected(_st, v):
            return int(v.get("rejected_by_reason_frame", 0)) >= 1

        got = None
        for _ in range(50):
            client.publish("/objects/target/pose", _pose_msg(client, moved, frame="map"))
            got = _wait_policy(status, frame_rejected, timeout=0.2)
            if got is not None:
                break
        assert got is not None, node.log_tail()
        st, v = _values(got, "emp_policy")
        assert v["policy_version"] == "0" and v["poses_accepted"] == "0"
        assert st.level == DiagnosticStatus.WARN
        assert "frame" in st.message or "waiting" in st.message, st.message
        assert node.wait_for_log("pose rejected (frame: pose in 'map'", timeout=5.0)

        # 2. stamps 1 h in the future: refused (previously accepted, and never went stale)
        got = None
        for _ in range(50):
            client.publish("/objects/target/pose", _pose_msg(client, moved, ahead_s=3600.0))
            got = _wait_policy(
                status, lambda _s, v: int(v.get("rejected_by_reason_future", 0)) >= 1, 0.2
            )
            if got is not None:
                break
        assert got is not None, node.log_tail()
        assert _values(got, "emp_policy")[1]["policy_version"] == "0"

        # 3. the same physical pose in the camera frame, with camera2base configured: accepted,
        # transformed; the served policy's attractor is the moved keypose: zero twist there
        goal = compose_poses(moved, np.asarray(seg.task.end.keypose))
        start = np.asarray(seg.demo.poses[0])  # the task starts at the robot: it needs /ee_pose
        ok = _publish_until_adapted(
            client,
            status,
            lambda: [("/ee_pose", _pose_msg(client, start)),
                     ("/objects/target/pose", _pose_msg(client, moved_in_cam, CAMERA))],
        )
        assert ok, node.log_tail()

        def twist_at(pose):
            n = twists.count
            for _ in range(20):
                client.publish("/ee_pose", _pose_msg(client, pose))
                m = twists.wait_for(
                    lambda m: np.linalg.norm(twist_from_msg(m)[0]) < 10 or True,
                    timeout=0.1,
                    after_count=n + 3,
                )
                if m is not None:
                    return twist_from_msg(m)
            raise AssertionError(node.log_tail())

        v_goal, _ = twist_at(goal)
        off = goal.copy()
        off[:3] += [0.1, 0.0, 0.0]  # where an untransformed pose would have put it
        v_off, _ = twist_at(off)
        assert np.linalg.norm(v_goal) < 2e-3, v_goal
        assert np.linalg.norm(v_off) > 2e-2, v_off
        # the same report reaches the standard /diagnostics topic
        assert diagnostics.wait_for(
            lambda m: _values(m, "emp_policy")[0] is not None, timeout=5.0
        ), "no emp_policy status on /diagnostics"


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_stopped_stream_goes_stale_and_failed_adaptations_raise_the_level(task):
    """A stream whose stamps are a little ahead (within tolerance) still goes stale when it
    stops; adaptations that keep failing make the status WARN, then ERROR, while the last
    certified policy is served (today's node stayed OK)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    task_file, seg = task
    nominal = np.array(seg.task.nominal_object_poses["target"], dtype=float)
    dom = unique_domain_id()
    with (
        _policy(dom, task_file, max_consecutive_failures=3, max_pose_jump_m=10.0) as node,
        TestClient(dom) as client,
    ):
        assert client.wait_for_subscriber("/objects/target/pose", timeout=30.0), node.log_tail()
        status = client.subscribe("/emp/status", DiagnosticArray)
        # a first good adaptation, stamped 30 ms ahead (inside pose_max_future_s)
        # the robot's pose streams throughout (so only the object stream's state changes)
        ee = PoseStreamer(client, "/ee_pose", np.asarray(seg.demo.poses[0]), rate_hz=50.0)
        ok = _publish_until_adapted(
            client,
            status,
            lambda: [("/objects/target/pose", _pose_msg(client, nominal, ahead_s=0.03))],
        )
        assert ok, node.log_tail()
        # the stream stops: stale within pose_max_age_s (0.5 s) + a report period
        got = _wait_policy(status, lambda _s, v: "target" in v["stale_objects"], timeout=5.0)
        assert got is not None, node.log_tail()
        assert _values(got, "emp_policy")[0].level == DiagnosticStatus.WARN

        # object poses the morph must refuse (outside the workspace box)
        version = int(_values(status.last, "emp_policy")[1]["policy_version"])

        def far(i):
            p = nominal.copy()
            p[:3] = [1.6 + 0.01 * i, 0.0, 0.5]  # emp_core.adapt.elastic.DEFAULT_WORKSPACE: x <= 1.5
            return p

        levels = []
        for i in range(12):
            client.publish("/objects/target/pose", _pose_msg(client, far(i)))
            got = _wait_policy(
                status, lambda _s, v, i=i: int(v["adaptation_failures"]) >= i + 1, timeout=5.0
            )
            assert got is not None, (i, node.log_tail())
            st, v = _values(got, "emp_policy")
            levels.append(st.level)
            if st.level == DiagnosticStatus.ERROR:
                break
        assert levels[0] in (DiagnosticStatus.WARN, DiagnosticStatus.ERROR)
        assert levels[-1] == DiagnosticStatus.ERROR, levels
        assert "adaptations failed in a row" in st.message, st.message
        assert int(v["consecutive_failures"]) >= 3
        assert int(v["policy_version"]) == version  # the last certified policy is kept
        ee.stop()


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_pose_flood_is_read_at_the_input_rate(task):
    """1000 poses in ~1 s on one object topic: the node reads them at input_rate_hz (newest
    wins), instead of dispatching a callback per message; the twist stream keeps going."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, TwistStamped

    task_file, seg = task
    nominal = np.array(seg.task.nominal_object_poses["target"], dtype=float)
    dom = unique_domain_id()
    with (
        _policy(dom, task_file, input_rate_hz=50.0) as node,
        TestClient(dom) as client,
    ):
        assert client.wait_for_subscriber("/objects/target/pose", timeout=30.0), node.log_tail()
        status = client.subscribe("/emp/status", DiagnosticArray)
        twists = client.subscribe("/emp/desired_twist", TwistStamped)
        client.publisher("/objects/target/pose", PoseStamped)
        assert client.wait_for_matched("/objects/target/pose", timeout=30.0), node.log_tail()
        assert twists.wait_for_count(10, timeout=20.0), node.log_tail()
        n_twists = twists.count
        t0 = time.monotonic()
        sent = 0
        while sent < 1000:
            client.publish("/objects/target/pose", _pose_msg(client, nominal))
            sent += 1
            if sent % 10 == 0:
                time.sleep(max(0.0, t0 + sent * 1e-3 - time.monotonic()))
        span = time.monotonic() - t0
        time.sleep(0.2)  # let the last poll happen (input period 20 ms)
        got = _wait_policy(status, lambda _s, v: True, timeout=5.0)
        assert got is not None, node.log_tail()
        v = _values(got, "emp_policy")[1]
        handled = int(v["poses_accepted"]) + int(v["poses_rejected"])
        # at most one pose per poll (50 Hz) over the flood, plus slack for the scheduling
        assert 1 <= handled <= 50.0 * (span + 0.2) * 1.5 + 5, (handled, span)
        assert twists.count > n_twists  # the control stream went on


def _child_running(parent: int, module: str) -> int:
    """pid of the child process of ``parent`` whose command line runs ``module``."""
    import os

    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{d}/cmdline", "rb") as f:
                cmd = f.read().split(b"\0")
        except (OSError, ValueError, IndexError):
            continue
        if ppid == parent and module.encode() in cmd:
            return int(d)
    raise AssertionError(f"no child of {parent} runs {module}")


@pytest.mark.ros
@pytest.mark.timeout(240)
def test_status_says_error_when_the_simulator_dies(task, tmp_path):
    """Kill the simulator of a running closed loop: the controller (which kept saying OK
    "tracking the desired twist") and the policy (which published nothing) keep reporting
    on the steady clock, and both say ERROR; both are on /diagnostics too."""
    import os
    import signal

    import yaml
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    task_file, seg = task
    nominal = np.array(seg.task.nominal_object_poses["target"], dtype=float)
    graph = closed_loop_graph(
        "topic safety: kill the simulator",
        task_file,
        sim={"lockstep_max_rtf": 1.0, "control_decimation": 2},
        controller={"publish_divider": 2, "control_period": 0.002},
        policy={"adaptation_process": False, "status_rate_hz": 5.0},
    )
    graph["on_exit"] = "keep_running"  # the controller and policy outlive the simulator
    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump(graph))
    dom = unique_domain_id()
    log = tmp_path / "launch.log"
    proc = launch_graph(path, dom, log)
    try:
        with TestClient(dom, use_sim_time=True) as client:
            diag = client.subscribe("/diagnostics", DiagnosticArray, maxlen=5000)

            def latest(name):
                for m in reversed(diag.snapshot()):
                    st, v = _values(m, name)
                    if st is not None:
                        return st, v
                return None, None

            assert client.wait_for_subscriber("/objects/target/pose", timeout=90.0), (
                log.read_text()[-3000:]
            )

            def running() -> bool:
                client.publish("/objects/target/pose", _pose_msg(client, nominal))
                c, cv = latest("controller")
                p, pv = latest("emp_policy")
                return (
                    c is not None
                    and c.level == DiagnosticStatus.OK
                    and p is not None
                    and int(pv["policy_version"]) >= 1
                )

            assert wait_until(running, timeout=90.0, period=0.1), log.read_text()[-3000:]
            sim_pid = _child_running(proc.pid, "sim.sim_node")
            os.kill(sim_pid, signal.SIGKILL)
            n = diag.count

            def both_error() -> bool:
                c, _ = latest("controller")
                p, _ = latest("emp_policy")
                return (
                    diag.count > n
                    and c is not None
                    and c.level == DiagnosticStatus.ERROR
                    and p is not None
                    and p.level == DiagnosticStatus.ERROR
                )

            assert wait_until(both_error, timeout=10.0, period=0.1), (
                latest("controller")[0],
                latest("emp_policy")[0],
            )
            c, cv = latest("controller")
            p, _ = latest("emp_policy")
            assert "no joint_states" in c.message, c.message
            assert "no /ee_pose" in p.message or "stalled" in p.message, p.message
            # and they keep coming while the simulator stays dead
            n = diag.count
            assert diag.wait_for_count(n + 4, timeout=5.0)
    finally:
        stop_launched(proc)

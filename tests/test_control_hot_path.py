"""The control nodes' hot path (issue 19): CDR decoders, the tick schedule, one tick's twist,
and the policy node's clock-driven burst on simulated time over real DDS."""

from __future__ import annotations

import time

import numpy as np
import pytest

from emp_core.control.policy_serving import TickSchedule, saturate_twist, serve_twist
from emp_core.exceptions import InvalidInputError
from emp_core.io.cdr import PoseStampedParser, TwistStampedParser, parse_clock


# ---------------------------------------------------------------- CDR decoders
@pytest.mark.parametrize("frame", ["", "a", "fr3_link0", "abcdefg", "abcdefgh", "world_0123"])
def test_pose_and_twist_parsers_match_rclpy_serialization(frame):
    serialization = pytest.importorskip("rclpy.serialization")
    from geometry_msgs.msg import PoseStamped, TwistStamped

    rng = np.random.default_rng(len(frame))
    pose = rng.normal(size=7)
    m = PoseStamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 345_678_901
    p, o = m.pose.position, m.pose.orientation
    p.x, p.y, p.z, o.x, o.y, o.z, o.w = (float(x) for x in pose)
    sec, nanosec, got_frame, got = PoseStampedParser().parse(serialization.serialize_message(m))
    assert (sec, nanosec, got_frame) == (12, 345_678_901, frame)
    np.testing.assert_array_equal(got, pose)
    values = PoseStampedParser().parse_values(serialization.serialize_message(m))
    assert values[:3] == (12, 345_678_901, frame)
    assert type(values[3]) is tuple and values[3] == tuple(pose.tolist())

    twist = rng.normal(size=6)
    t = TwistStamped()
    t.header.frame_id = frame
    t.header.stamp.sec, t.header.stamp.nanosec = -3, 7
    lin, ang = t.twist.linear, t.twist.angular
    lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = (float(x) for x in twist)
    sec, nanosec, got_frame, got = TwistStampedParser().parse(serialization.serialize_message(t))
    assert (sec, nanosec, got_frame) == (-3, 7, frame)
    np.testing.assert_array_equal(got, twist)


def test_parser_returns_new_arrays_and_reuses_the_frame_string():
    serialization = pytest.importorskip("rclpy.serialization")
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.header.frame_id = "fr3_link0"
    raw = serialization.serialize_message(m)
    parser = PoseStampedParser()
    a, b = parser.parse(raw), parser.parse(raw)
    assert a[2] is b[2]  # decoded once while the frame does not change
    a[3][0] = 5.0
    assert b[3][0] == 0.0  # each call a new array, never a view of the buffer


def test_parse_clock_matches_rclpy_serialization():
    serialization = pytest.importorskip("rclpy.serialization")
    from rosgraph_msgs.msg import Clock

    c = Clock()
    c.clock.sec, c.clock.nanosec = 1_700_000_000, 999_999_999
    assert parse_clock(serialization.serialize_message(c)) == (1_700_000_000, 999_999_999)


def test_decoders_refuse_truncated_and_big_endian_bytes():
    serialization = pytest.importorskip("rclpy.serialization")
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.header.frame_id = "fr3_link0"
    raw = serialization.serialize_message(m)
    with pytest.raises(InvalidInputError, match="truncated PoseStamped"):
        PoseStampedParser().parse(raw[:-8])
    with pytest.raises(InvalidInputError, match="truncated PoseStamped"):
        PoseStampedParser().parse(raw[:10])
    with pytest.raises(InvalidInputError, match="encapsulation"):
        PoseStampedParser().parse(b"\x00\x00" + raw[2:])
    for bad, match in ((raw[:-8], "truncated PoseStamped"), (b"\x00\x00" + raw[2:], "encapsulation")):
        with pytest.raises(InvalidInputError, match=match):
            PoseStampedParser().parse_values(bad)  # the same checks as parse
    with pytest.raises(InvalidInputError, match="truncated TwistStamped"):
        TwistStampedParser().parse(raw[:30])
    with pytest.raises(InvalidInputError, match="Clock"):
        parse_clock(b"\x00\x01\x00\x00\x01")


# ---------------------------------------------------------------- TickSchedule
def test_tick_schedule_fires_at_the_first_time_at_or_after_each_multiple():
    s = TickSchedule(5)
    # a 2-unit clock (the simulator's states) against a 5-unit period: 0, 6, 10, 16, 20, ...
    fired = [t for t in range(0, 41, 2) if s.due(t)]
    assert fired == [0, 6, 10, 16, 20, 26, 30, 36, 40]
    assert not s.due(40)  # once per multiple


def test_tick_schedule_skips_missed_multiples_and_restarts_when_the_clock_goes_back():
    s = TickSchedule(5)
    assert s.due(100)
    assert s.due(123)  # 105..120 missed: one event, not a burst of late ones
    assert s.next_ns == 125 and not s.due(124)
    assert s.due(7)  # the clock went back (a simulator restarted)
    assert not s.due(9) and s.due(10)


def test_tick_schedule_refuses_a_non_positive_period():
    with pytest.raises(InvalidInputError, match="period_ns must be > 0"):
        TickSchedule(0)


# ---------------------------------------------------------------- serve_twist
@pytest.fixture(scope="module")
def segment():
    from emp_core.tasks.learning import learn_task, load_any_demo

    return learn_task(load_any_demo("builtin:book_placing"), end_object="target")


@pytest.fixture(scope="module")
def policy(segment):
    return segment.policy


def test_serve_twist_is_the_policy_velocity_saturated(policy):
    rng = np.random.default_rng(3)
    for _ in range(20):
        pose = np.array([0.4, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0])
        pose[:3] += rng.uniform(-0.2, 0.2, 3)
        q = rng.normal(size=4)
        pose[3:] = q / np.linalg.norm(q)
        out = np.full(6, np.nan)
        outcome, error = serve_twist(lambda: policy, pose, (), 1.0, 0.05, 0.2, out)
        v, w = policy._velocity(pose)
        v_ref, w_ref, saturated = saturate_twist(v, w, 0.05, 0.2)
        assert error == ""
        assert outcome == ("saturated" if saturated else "ok")
        # the compiled point evaluation (emp_core.ds.serve_kernels) sums in another order:
        # equal to the numpy policy to rounding (~1e-15 m/s, rad/s)
        np.testing.assert_allclose(out, np.r_[v_ref, w_ref], rtol=0, atol=1e-13)


def test_serve_twist_zero_for_non_finite_and_failures(policy):
    out = np.ones(6)
    bad = np.array([np.nan, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0])
    assert serve_twist(lambda: policy, bad, (), 1.0, 0.25, 1.0, out) == ("non_finite", "")
    np.testing.assert_array_equal(out, 0.0)

    def broken():
        raise RuntimeError("no segment active")

    out[:] = 1.0
    outcome, error = serve_twist(broken, bad, (), 1.0, 0.25, 1.0, out)
    assert (outcome, error) == ("failed", "no segment active")
    np.testing.assert_array_equal(out, 0.0)


# ---------------------------------------------------------------- the policy node on sim time
@pytest.mark.ros
def test_policy_node_on_sim_time_ticks_on_the_period_grid_and_refuses_a_stale_pose(
    tmp_path, segment
):
    """/clock every 2 ms of simulated time, /ee_pose with each 2nd: one twist per 5 ms
    period, stamped with the first /clock at or after its multiple (as the rclpy timer
    would); when /ee_pose stops (the clock going on), zero twists after ee_pose_timeout_s."""
    pytest.importorskip("rclpy")
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from rosgraph_msgs.msg import Clock

    from emp_core.tasks.taskfile import save_task_file
    from emp_ros.common import command_qos
    from emp_ros.conversions import fill_pose_msg, twist_from_msg
    from emp_ros.testing import NodeProcess, TestClient, unique_domain_id, wait_until

    seg = segment
    task = save_task_file(tmp_path / "task.npz", seg)
    dom = unique_domain_id()
    params = {"task_file": str(task), "use_sim_time": True, "ee_pose_timeout_s": 0.25}
    with (
        NodeProcess("emp_ros.policy_node", domain_id=dom, params=params) as node,
        TestClient(dom) as client,
    ):
        assert client.wait_for_subscriber("/ee_pose", timeout=30.0), node.log_tail()
        twists = client.subscribe("/emp/desired_twist", TwistStamped, maxlen=100000)
        clock_pub = client.node.create_publisher(Clock, "/clock", command_qos(10))
        ee_pub = client.node.create_publisher(PoseStamped, "/ee_pose", command_qos(1))
        assert wait_until(lambda: clock_pub.get_subscription_count() > 0, 30.0)
        pose = np.asarray(seg.demo.poses[0], dtype=float)
        clock, ee = Clock(), PoseStamped()
        ee.header.frame_id = "fr3_link0"
        fill_pose_msg(ee.pose, pose)
        sent: list[int] = []

        def run(steps: int, with_pose: bool) -> None:
            t0 = time.monotonic()
            for k in range(steps):
                t_ns = (len(sent) + 1) * 2_000_000
                sec, nanosec = divmod(t_ns, 1_000_000_000)
                if with_pose and len(sent) % 2 == 0:
                    ee.header.stamp.sec, ee.header.stamp.nanosec = sec, nanosec
                    ee_pub.publish(ee)
                clock.clock.sec, clock.clock.nanosec = sec, nanosec
                clock_pub.publish(clock)
                sent.append(t_ns)
                delay = t0 + 0.002 * (k + 1) - time.monotonic()
                if delay > 0:
                    time.sleep(delay)

        def moving() -> bool:
            return any(np.linalg.norm(twist_from_msg(m)[0]) > 1e-6 for m in twists.snapshot())

        for _ in range(40):  # until the first adaptation is in (the task starts at the robot)
            run(250, with_pose=True)
            if moving():
                break
        assert moving(), node.log_tail()
        run(250, with_pose=True)
        n_before, last_pose_ns = twists.count, sent[-1]
        run(500, with_pose=False)  # 1 s without /ee_pose, the clock going on
        time.sleep(0.5)
        msgs = twists.snapshot()
        stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs]
        clocks = set(sent)
        foreign = [s for s in stamps if s not in clocks]
        assert not foreign, (foreign[:5], node.log_tail())  # stamped with a /clock it saw
        periods = [s // 5_000_000 for s in stamps]
        twice = [a for a, b in zip(periods, periods[1:], strict=False) if b <= a]
        assert not twice, (twice[:5], node.log_tail())  # at most one twist per period
        expected = (sent[-1] - stamps[0]) // 5_000_000
        assert len(stamps) >= 0.8 * expected, (len(stamps), expected, node.log_tail())
        # the last ~0.7 s of simulated time without /ee_pose: zero twists only
        late = [m for m, s in zip(msgs[n_before:], stamps[n_before:], strict=True)
                if s > last_pose_ns + 300_000_000]
        assert late, node.log_tail()
        moving_late = [m.header.stamp for m in late if not np.allclose(twist_from_msg(m)[0], 0.0)]
        assert not moving_late, (moving_late[:3], last_pose_ns, node.log_tail())


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_policy_node_reports_on_its_period_and_answers_parameters_during_a_long_burst(
    tmp_path, segment
):
    """The burst (/clock served without the executor) makes the status report when it falls
    due: with a 0.6 s burst and 20 reports per second, a /clock stream every 5 ms still gets
    ~20 reports per second (the executor's timer alone would fire about twice a second), the
    ticks keep coming, and a parameter set is answered within about one burst."""
    pytest.importorskip("rclpy")
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock

    from emp_core.tasks.taskfile import save_task_file
    from emp_ros.common import command_qos
    from emp_ros.testing import NodeProcess, TestClient, unique_domain_id, wait_until

    task = save_task_file(tmp_path / "task.npz", segment)
    dom = unique_domain_id()
    params = {
        "task_file": str(task),
        "use_sim_time": True,
        "status_rate_hz": 20.0,
        "control_burst_s": 0.6,
    }
    with (
        NodeProcess("emp_ros.policy_node", domain_id=dom, params=params) as node,
        TestClient(dom) as client,
    ):
        assert client.wait_for_subscriber("/ee_pose", timeout=30.0), node.log_tail()
        twists = client.subscribe("/emp/desired_twist", TwistStamped, maxlen=100000)
        status = client.subscribe("/emp/status", DiagnosticArray)
        clock_pub = client.node.create_publisher(Clock, "/clock", command_qos(10))
        assert wait_until(lambda: clock_pub.get_subscription_count() > 0, 30.0)
        cli = client.node.create_client(SetParameters, "/emp_policy/set_parameters")
        assert cli.wait_for_service(timeout_sec=20.0)
        req = SetParameters.Request()
        req.parameters = [Parameter("max_linear_speed", value=0.2).to_parameter_msg()]
        clock, k = Clock(), 0

        def tick() -> None:
            nonlocal k
            k += 1
            clock.clock.sec, clock.clock.nanosec = divmod(k * 5_000_000, 1_000_000_000)
            clock_pub.publish(clock)

        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:  # into the bursts
            tick()
            time.sleep(0.005)
        n0, tw0, t0 = status.count, twists.count, time.monotonic()
        future, t_req, t_answered = None, None, None
        while time.monotonic() - t0 < 2.5:
            tick()
            if future is None and time.monotonic() - t0 > 0.8:
                t_req, future = time.monotonic(), cli.call_async(req)
            if future is not None and t_answered is None and future.done():
                t_answered = time.monotonic()
            time.sleep(0.005)
        elapsed = time.monotonic() - t0
        reports, ticks = status.count - n0, twists.count - tw0
        assert ticks > 0.25 * elapsed / 0.005, (ticks, elapsed, node.log_tail())  # ~1 per /clock
        assert reports / elapsed > 10.0, (reports, elapsed)  # ~20/s; ~2/s if only the timer ran
        assert t_answered is not None, "set_parameters not answered during the stream"
        assert future.result().results[0].successful
        # within about one burst (generous: a loaded 2-core machine), not starved
        assert t_answered - t_req < 0.6 + 2.0, t_answered - t_req
        node.assert_running()


def test_freeze_startup_heap_exempts_what_is_alive_and_still_collects_new_cycles():
    """run_node (and the test client) freeze the start-up heap: a full collection afterwards
    walks only newer objects, and cyclic garbage made later is still collected."""
    import gc
    import weakref

    from emp_ros.common import freeze_startup_heap

    class Node:
        pass

    try:
        freeze_startup_heap()
        frozen = gc.get_freeze_count()
        assert frozen > 1000  # the interpreter, numpy, this test module: all exempt now
        a, b = Node(), Node()
        a.other, b.other = b, a  # a cycle made after the freeze
        ref = weakref.ref(a)
        del a, b
        assert ref() is not None  # reference counting cannot free a cycle
        gc.collect()
        assert ref() is None
        assert gc.get_freeze_count() == frozen
    finally:
        gc.unfreeze()  # leave the pytest process as it was

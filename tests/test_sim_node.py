"""Node-level tests of the simulator node: real processes, real DDS (SHM), real PyBullet."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("pybullet")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, JointState  # noqa: E402
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension  # noqa: E402

from emp_core.robot.fr3 import JOINT_NAMES, Q_HOME, TAU_MAX  # noqa: E402
from emp_ros.testing import CpuMonitor, NodeProcess, TestClient, unique_domain_id, wait_until  # noqa: E402
from sim.robot import FrankaSim  # noqa: E402

pytestmark = pytest.mark.ros

T = 15.0  # discovery / message timeout [s]
START_T = 90.0  # process start-up (imports, URDF, render worker) on a loaded 2-core machine [s]


def started(proc: NodeProcess) -> bool:
    """Wait for the simulator's "sim ready" log line."""
    return proc.wait_for_log("sim ready", START_T)


def stamp_ns(msg) -> int:
    s = msg.header.stamp if hasattr(msg, "header") else msg.clock
    return s.sec * 1_000_000_000 + s.nanosec


def status_values(msg: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


def wait_status(client: TestClient, predicate, timeout: float = T) -> dict[str, str]:
    col = client.subscribe("/sim/status", DiagnosticArray)
    msg = col.wait_for(lambda m: predicate(status_values(m)), timeout)
    assert msg is not None, (
        f"no status satisfying the condition; last: {col.last and status_values(col.last)}"
    )
    return status_values(msg)


def torque_msg(tau, tag_ns: int | None = None) -> Float64MultiArray:
    m = Float64MultiArray()
    m.data = [float(v) for v in tau]
    if tag_ns is not None:
        m.layout.dim = [
            MultiArrayDimension(label="stamp", size=tag_ns // 10**9, stride=tag_ns % 10**9)
        ]
    return m


def test_lockstep_waits_for_torques_times_out_and_counts_bad_commands():
    dom = unique_domain_id()
    params = {
        "mode": "lockstep",
        "lockstep_timeout_s": 0.3,
        "status_period_s": 0.2,
        "scene": "empty",
    }
    with NodeProcess("sim", domain_id=dom, params=params) as sim, TestClient(dom) as c:
        assert started(sim), sim.log_tail()
        js = c.subscribe("/joint_states", JointState)
        clock = c.subscribe("/clock", Clock)
        ee = c.subscribe("/sim/ee_pose", PoseStamped)
        fingers = c.subscribe("/gripper/joint_states", JointState)

        first = js.wait_for(timeout=T)
        assert first is not None, sim.log_tail()
        assert tuple(first.name) == JOINT_NAMES
        np.testing.assert_allclose(first.position, Q_HOME, atol=1e-9)
        np.testing.assert_array_equal(first.velocity, np.zeros(7))
        # braked until the first valid command: the effort is the gravity torque at rest
        with FrankaSim() as model:
            np.testing.assert_allclose(first.effort, model.gravity_torque(), rtol=0, atol=1e-9)
        assert stamp_ns(first) == 0

        # No controller: the simulator re-publishes state 0 every 0.3 s and never steps.
        status = c.subscribe("/sim/status", DiagnosticArray)
        a = status_values(status.wait_for(timeout=T, after_count=status.count))
        t_a = time.monotonic()
        n_a = int(a["lockstep_timeouts"])
        msg = status.wait_for(
            lambda m: int(status_values(m)["lockstep_timeouts"]) >= n_a + 3,
            timeout=T,
            after_count=status.count,
        )
        t_b = time.monotonic()
        b = status_values(msg)
        timeouts = int(b["lockstep_timeouts"]) - int(a["lockstep_timeouts"])
        assert timeouts == pytest.approx((t_b - t_a) / 0.3, abs=1.5)  # one per timeout period
        assert int(b["steps"]) == 0 and float(b["sim_time_s"]) == 0.0
        assert int(b["lockstep_republishes"]) >= timeouts
        assert clock.count >= 1 and all(stamp_ns(m) == 0 for m in clock.snapshot())
        assert all(stamp_ns(m) == 0 for m in js.snapshot())

        ee_msg = ee.wait_for(timeout=T)
        assert ee_msg is not None and ee_msg.header.frame_id == "fr3_link0"
        p = ee_msg.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], [0.3069, 0.0, 0.4869], atol=2e-3)
        f = fingers.wait_for(timeout=T)
        assert f is not None and tuple(f.name) == ("fr3_finger_joint1", "fr3_finger_joint2")
        assert sum(f.position) == pytest.approx(0.08, abs=1e-3)

        # Act as the controller: each torque message answers exactly one state.
        pub = c.publisher("/effort_controller/commands", Float64MultiArray)
        assert c.wait_for_matched("/effort_controller/commands", T)
        n = 25
        for k in range(1, n + 1):
            pub.publish(torque_msg(np.zeros(7)))
            msg = js.wait_for(lambda m, k=k: stamp_ns(m) >= k * 1_000_000, timeout=T)
            assert msg is not None, f"no state for step {k}: {sim.log_tail()}"
            assert stamp_ns(msg) == k * 1_000_000  # exactly one 1 ms step per answer
        assert clock.wait_for(lambda m: stamp_ns(m) == n * 1_000_000, timeout=T) is not None
        stamps = {stamp_ns(m) for m in js.snapshot()}
        assert max(stamps) == n * 1_000_000

        # Stale tagged answer: dropped (no step); the right tag steps.
        pub.publish(torque_msg(np.zeros(7), tag_ns=7 * 1_000_000))
        st = wait_status(c, lambda v: int(v["lockstep_stale_answers"]) == 1)
        assert int(st["steps"]) == n
        pub.publish(torque_msg(np.zeros(7), tag_ns=n * 1_000_000))
        assert js.wait_for(lambda m: stamp_ns(m) == (n + 1) * 1_000_000, timeout=T) is not None

        # Bad commands still answer (with the brake, not the last valid torque) and are counted.
        valid = 0.1 * np.arange(7)
        pub.publish(torque_msg(valid))
        applied = js.wait_for(lambda m: stamp_ns(m) == (n + 2) * 1_000_000, timeout=T)
        np.testing.assert_allclose(applied.effort, valid, rtol=0, atol=0)  # effort = applied
        pub.publish(torque_msg([0.0, 1.0, float("nan"), 0.0, 0.0, 0.0, 0.0]))
        braked = js.wait_for(lambda m: stamp_ns(m) == (n + 3) * 1_000_000, timeout=T)
        assert not np.allclose(braked.effort, valid)  # gravity - damping * dq at that step
        assert abs(braked.effort[3]) > 1.0  # joint 4 carries the forearm
        st = wait_status(c, lambda v: int(v["steps"]) == n + 3)  # waits for the next answer
        assert st["braking"] == "true" and st["brake_reason"] == "rejected", st
        pub.publish(torque_msg(np.zeros(6)))
        assert js.wait_for(lambda m: stamp_ns(m) == (n + 4) * 1_000_000, timeout=T) is not None
        pub.publish(torque_msg(3.0 * TAU_MAX))
        clamped = js.wait_for(lambda m: stamp_ns(m) == (n + 5) * 1_000_000, timeout=T)
        np.testing.assert_allclose(clamped.effort, TAU_MAX, rtol=0, atol=0)
        st = wait_status(c, lambda v: int(v["steps"]) == n + 5)
        assert st["torque_rejected_nonfinite"] == "1"
        assert st["torque_rejected_length"] == "1"
        assert st["torque_clamped"] == "1"
        assert st["braking"] == "false"  # the clamped (valid) command released the brake
        assert int(st["torque_commands"]) == n + 5  # the stale one never reached the checks
        assert st["stale_commands"] == st["lockstep_stale_answers"] == "1", st

        # Gripper and wrench inputs are taken (and bad ones rejected).
        c.publish("/gripper/command", Float64(data=0.02))
        w = WrenchStamped()
        w.header.frame_id = "fr3_link0"
        w.wrench.force.z = 10.0
        c.publish("/sim/ee_wrench", w)
        bad = WrenchStamped()
        bad.header.frame_id = "world"
        c.publish("/sim/ee_wrench", bad)
        st = wait_status(
            c,
            lambda v: (
                v["gripper_command_m"] == "0.02000"
                and v["ee_wrench_messages"] == "1"
                and v["ee_wrench_rejected"] == "1"
            ),
        )
        assert st["ee_wrench_active"] == "true"
        sim.assert_running()
    assert sim.returncode == 0, sim.log_tail()


def test_lockstep_step_on_timeout_advances_without_a_controller():
    dom = unique_domain_id()
    params = {
        "lockstep_timeout_s": 0.05,
        "lockstep_on_timeout": "step",
        "control_decimation": 2,
        "command_timeout_s": 0.02,
        "status_period_s": 0.2,
    }
    with NodeProcess("sim", domain_id=dom, params=params) as sim, TestClient(dom) as c:
        assert started(sim), sim.log_tail()
        clock = c.subscribe("/clock", Clock)
        js = c.subscribe("/joint_states", JointState)
        msg = clock.wait_for(lambda m: stamp_ns(m) >= 6_000_000, timeout=T)
        assert msg is not None, sim.log_tail()
        assert all(stamp_ns(m) % 2_000_000 == 0 for m in clock.snapshot())  # 2 steps per period
        # One valid command, then none: the timeout steps apply it for command_timeout_s of
        # simulated time, then the brake.
        pub = c.publisher("/effort_controller/commands", Float64MultiArray)
        assert c.wait_for_matched("/effort_controller/commands", T)
        cmd = np.array(js.last.effort)  # the start brake's gravity torque
        cmd[0] += 0.5
        pub.publish(torque_msg(cmd))
        held = js.wait_for(lambda m: np.allclose(m.effort, cmd, rtol=0, atol=0), timeout=T)
        assert held is not None, sim.log_tail()
        braked = js.wait_for(
            lambda m: stamp_ns(m) > stamp_ns(held) and not np.allclose(m.effort, cmd), timeout=T
        )
        assert braked is not None, sim.log_tail()
        # held for [20, 22) ms: the command is applied at the period it answers; the period
        # that starts 20 ms or more after it brakes
        assert 20_000_000 <= stamp_ns(braked) - stamp_ns(held) <= 22_000_000
        st = wait_status(c, lambda v: v["command_timeouts"] == "1")
        assert st["braking"] == "true" and st["brake_reason"] == "timeout", st
    assert sim.returncode == 0


def test_realtime_scene_ground_truth_set_pose_and_camera():
    dom = unique_domain_id()
    params = {
        "mode": "realtime",
        "scene": "book_placing",
        "camera_rate_hz": 5.0,
        "status_period_s": 0.5,
    }
    with NodeProcess("sim", domain_id=dom, params=params) as sim, TestClient(dom) as c:
        assert started(sim), sim.log_tail()
        clock = c.subscribe("/clock", Clock)
        book = c.subscribe("/sim/objects/book/pose", PoseStamped)
        rack = c.subscribe("/sim/objects/rack/pose", PoseStamped)
        img = c.subscribe("/camera/color/image_raw", Image)
        info = c.subscribe("/camera/color/camera_info", CameraInfo)

        first = clock.wait_for(lambda m: stamp_ns(m) > 0, timeout=T)
        assert first is not None, sim.log_tail()
        t_wall0, t_sim0 = time.monotonic(), stamp_ns(first) * 1e-9
        assert wait_until(
            lambda: clock.last is not None and stamp_ns(clock.last) * 1e-9 > t_sim0 + 1.0, T
        )
        rtf = (stamp_ns(clock.last) * 1e-9 - t_sim0) / (time.monotonic() - t_wall0)
        assert 0.5 < rtf < 1.3, rtf

        r = rack.wait_for(timeout=T)
        assert r is not None and r.header.frame_id == "fr3_link0"
        np.testing.assert_allclose([r.pose.position.x, r.pose.position.y], [0.45, -0.25], atol=1e-6)
        b = book.wait_for(timeout=T)
        np.testing.assert_allclose(
            [b.pose.position.x, b.pose.position.y, b.pose.position.z], [0.53, 0.30, 0.11], atol=3e-3
        )

        target = PoseStamped()
        target.header.frame_id = "fr3_link0"
        target.pose.position.x, target.pose.position.y, target.pose.position.z = 0.35, 0.45, 0.11
        target.pose.orientation.z, target.pose.orientation.w = np.sin(0.2), np.cos(0.2)
        c.publish("/sim/objects/book/set_pose", target)
        moved = book.wait_for(lambda m: abs(m.pose.position.y - 0.45) < 3e-3, timeout=T)
        assert moved is not None
        assert moved.pose.position.x == pytest.approx(0.35, abs=3e-3)
        assert moved.pose.orientation.z == pytest.approx(np.sin(0.2), abs=1e-2)

        im = img.wait_for(timeout=30.0)
        assert im is not None, sim.log_tail()
        assert (im.width, im.height, im.encoding, im.step) == (320, 240, "rgb8", 960)
        assert im.header.frame_id == "camera_color_optical_frame"
        pixels = np.frombuffer(bytes(im.data), dtype=np.uint8).reshape(240, 320, 3)
        assert pixels.std() > 10.0  # a scene, not a blank frame
        ci = info.wait_for(lambda m: stamp_ns(m) == stamp_ns(im), timeout=T)
        assert ci is not None
        np.testing.assert_allclose(
            np.reshape(ci.k, (3, 3)), [[307.5, 0, 159.5], [0, 307.5, 119.5], [0, 0, 1]]
        )
        assert img.wait_for_count(3, timeout=30.0)
        stamps = [stamp_ns(m) for m in img.snapshot()][1:]  # the first is the first tick's
        assert all(
            b - a >= 195_000_000 for a, b in zip(stamps, stamps[1:], strict=False)
        )  # <= 5 Hz

        st = wait_status(c, lambda v: int(v["camera_frames"]) >= 3)
        assert st["mode"] == "realtime"
        assert float(st["real_time_factor"]) > 0.5
        sim.assert_running()
    assert sim.returncode == 0, sim.log_tail()


RATE_TARGET = 900.0  # simulated steps per wall second, lockstep with a separate peer process
QUIET = 0.5  # cores used by other processes below which the 2-core machine counts as ours


def test_lockstep_rate_with_a_zero_torque_echo_peer():
    """The raw lockstep loop (sim + a zero-torque echo process) reaches >= 900 steps/s.

    The target holds on a machine that is not busy with other work; when other processes
    used the cores meanwhile (measured from /proc), only liveness is asserted (and the
    numbers are printed either way).
    """
    dom = unique_domain_id()
    with (
        NodeProcess("sim", domain_id=dom, params={"status_period_s": 1.0}) as sim,
        NodeProcess("emp_ros.zero_torque_echo", domain_id=dom) as echo,
        TestClient(dom) as c,
    ):
        # Only the status topic is watched here: a third process taking every joint state
        # would compete for the two cores.
        assert started(sim), sim.log_tail()
        wait_status(c, lambda v: int(v["steps"]) > 0, timeout=START_T)
        cpu = CpuMonitor([sim.pid, echo.pid]).start()
        rates, step_us = [], []
        for _ in range(5):
            col = c.subscribe("/sim/status", DiagnosticArray)
            msg = col.wait_for(timeout=T, after_count=col.count)
            assert msg is not None
            v = status_values(msg)
            rates.append(float(v["steps_per_wall_s"]))
            step_us.append(float(v["physics_step_us"]))
        others = cpu.stop()
        print(
            f"\nlockstep, zero-torque echo: steps/s per 1 s window {rates}, physics step "
            f"{np.median(step_us):.0f} us; cores: ours {cpu.ours_cores:.2f}, others {others:.2f}"
        )
        assert v["lockstep_timeouts"] == "0", sim.log_tail()
        if others < QUIET:
            assert max(rates) >= RATE_TARGET, rates
        else:
            assert max(rates) >= 100.0, rates  # busy machine: the loop must still run
        sim.assert_running()
        echo.assert_running()
    assert sim.returncode == 0 and echo.returncode == 0


def test_invalid_parameters_exit_with_a_clear_error():
    dom = unique_domain_id()
    with NodeProcess("sim", domain_id=dom, params={"mode": "fast"}) as sim:
        assert wait_until(lambda: not sim.running(), START_T)
    assert sim.returncode == 1
    assert "parameter mode" in sim.log_text()
    with NodeProcess("sim", domain_id=dom, params={"scene": "no_such_scene"}) as sim2:
        assert wait_until(lambda: not sim2.running(), START_T)
    assert sim2.returncode == 1
    assert "unknown scene 'no_such_scene'" in sim2.log_text()
    for params, name in (
        ({"command_timeout_s": 0.0005}, "command_timeout_s"),  # < one control period
        ({"command_max_age_s": 0.0}, "command_max_age_s"),
        ({"brake_damping": [1.0, 1.0]}, "brake_damping"),
    ):
        with NodeProcess("sim", domain_id=dom, params=params) as bad:
            assert wait_until(lambda b=bad: not b.running(), START_T)
        assert bad.returncode == 1
        assert f"parameter {name}" in bad.log_text(), bad.log_tail()

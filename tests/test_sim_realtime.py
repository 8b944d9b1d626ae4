"""The simulator in realtime mode with real nodes over DDS: the loop closes, commands time out.

Every test runs ``mode: realtime`` (the simulator advances with the wall clock, whatever the
controller does) in its own ``ROS_DOMAIN_ID``:

- a controller node (``use_sim_time``, no policy: watchdog hold) keeps the arm where it is,
  its tagged answers accepted (``command_max_age_s``), not dropped as stale;
- sim + controller + policy node (a task file learned from the built-in book-placing
  demonstration) reach the keypose;
- a client that stops sending torques leaves the arm to the brake within
  ``command_timeout_s``, and a NaN after a saturated command brakes at once.

Judged on the simulator's ground truth (``/sim/ee_pose``, ``/joint_states``) and ``/sim/status``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
pytest.importorskip("pybullet")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from emp_core.geometry.poses import compose_poses  # noqa: E402
from emp_core.geometry.rotations import quaternion_distance  # noqa: E402
from emp_core.robot.fr3 import TAU_MAX  # noqa: E402
from emp_ros.common import latched_qos  # noqa: E402
from emp_ros.conversions import pose_from_msg  # noqa: E402
from emp_ros.testing import (  # noqa: E402
    CpuMonitor,
    NodeProcess,
    PoseStreamer,
    TestClient,
    closed_loop_graph,
    launch_graph,
    stop_launched,
    unique_domain_id,
    wait_until,
)
from sim.robot import FrankaSim  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]

T = 15.0  # discovery / message timeout [s]
QUIET = 0.5  # cores used by other processes below which the 2-core machine counts as ours
START_T = 90.0  # process start-up on a loaded 2-core machine [s]
REALTIME = {
    "mode": "realtime",
    "scene": "empty",
    "camera_enabled": False,
    "status_period_s": 0.2,
    "ground_truth_hz": 100.0,
}


def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _values(msg: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


def _torque_msg(tau) -> Float64MultiArray:
    m = Float64MultiArray()
    m.data = [float(v) for v in tau]
    return m


def _status_after(status, t_sim: float, predicate=None, timeout: float = T):
    """The first sim status at simulated time >= ``t_sim`` (and matching ``predicate``)."""
    msg = status.wait_for(
        lambda m: (
            float(_values(m)["sim_time_s"]) >= t_sim
            and (predicate is None or predicate(_values(m)))
        ),
        timeout,
    )
    assert msg is not None, f"no status after t = {t_sim} s; last: {_values(status.last)}"
    return msg


def test_realtime_controller_holds_the_arm_and_its_answers_are_not_stale():
    """(Issue 12) Every tagged answer was dropped as stale and the arm fell 0.24 m in 3 s."""
    dom = unique_domain_id()
    with (
        NodeProcess("sim.sim_node", domain_id=dom, params=REALTIME) as sim,
        NodeProcess("emp_ros.controller_node", domain_id=dom, params={"use_sim_time": True}) as ctl,
        TestClient(dom) as c,
    ):
        cpu = CpuMonitor([sim.pid, ctl.pid]).start()
        ee = c.subscribe("/sim/ee_pose", PoseStamped)
        status = c.subscribe("/sim/status", DiagnosticArray, latched_qos(1))
        ctl_status = c.subscribe("/emp/status", DiagnosticArray, latched_qos(1))
        first = ee.wait_for(timeout=START_T)
        assert first is not None, sim.log_tail()
        z0 = first.pose.position.z
        # the controller is up once it reports (it answers every state it takes)
        up = ctl_status.wait_for(lambda m: int(_values(m).get("ticks", "0")) > 0, timeout=START_T)
        assert up is not None, f"{sim.log_tail()}\n{ctl.log_tail()}"
        t0 = _stamp(ee.last)
        a = _values(_status_after(status, t0 + 0.5))
        assert wait_until(lambda: ee.last is not None and _stamp(ee.last) >= t0 + 3.5, 30.0), (
            sim.log_tail()
        )
        b = _values(_status_after(status, t0 + 3.5))
        z = np.array([m.pose.position.z for m in ee.snapshot() if _stamp(m) <= t0 + 3.5])
        drift = np.max(np.abs(z - z0))
        others = cpu.stop()
        n_cmd = int(b["torque_commands"]) - int(a["torque_commands"])
        n_stale = int(b.get("stale_commands", b["lockstep_stale_answers"])) - int(
            a.get("stale_commands", a["lockstep_stale_answers"])
        )
        span = float(b["sim_time_s"]) - float(a["sim_time_s"])
        print(
            f"\n[realtime hold] TCP z drift {drift * 1e3:.2f} mm over {t0 + 3.5:.1f} s; "
            f"{n_cmd} commands, {n_stale} stale in {span:.2f} s of sim time; RTF "
            f"{b['real_time_factor']}, command timeouts {b.get('command_timeouts')}, command "
            f"age p50 {b.get('command_age_ms_p50')} ms; cores used by other processes "
            f"{others:.2f}"
        )
        # A realtime loop of Python processes on 2 cores: when other jobs took a core or more
        # (measured from /proc), answers come tens of ms apart and the brake takes turns with
        # the controller; the arm must still not fall (today's code: 0.24 m in 3 s).
        tol = 0.01 if others < QUIET else 0.05
        assert drift < tol, f"TCP z moved {drift * 1e3:.1f} mm (z0 = {z0:.3f} m)"
        # Applied: the newest answer when the simulator takes it (answers a newer one replaced
        # are not counted); >= 50 per second even with the machine busy (~150-1000 measured).
        assert n_cmd > 50.0 * span, (a, b)
        assert n_stale <= 0.02 * n_cmd + 2, (a, b)
        assert b["braking"] == "false", b
        ctl_values = {kv.key: kv.value for kv in ctl_status.last.status[0].values}
        assert ctl_values["watchdog"] in ("waiting", "hold"), ctl_values
        sim.assert_running()
        ctl.assert_running()
    assert sim.returncode == 0, sim.log_tail()


def test_command_timeout_brakes_the_arm_and_is_reported():
    """A client sends torques that accelerate joint 1, then stops: the brake stops the arm."""
    dom = unique_domain_id()
    params = {**REALTIME, "command_timeout_s": 0.05}
    with NodeProcess("sim.sim_node", domain_id=dom, params=params) as sim, TestClient(dom) as c:
        js = c.subscribe("/joint_states", JointState)
        status = c.subscribe("/sim/status", DiagnosticArray, latched_qos(1))
        diagnostics = c.subscribe("/diagnostics", DiagnosticArray)
        pub = c.publisher("/effort_controller/commands", Float64MultiArray)
        first = js.wait_for(timeout=START_T)
        assert first is not None, sim.log_tail()
        assert c.wait_for_matched("/effort_controller/commands", T)
        with FrankaSim(q_init=first.position) as model:
            g = model.gravity_torque()  # the torque that holds the arm at its start, at rest
        # gravity + 1 N m on joint 1 for 0.3 s: joint 1 speeds up
        cmd = g + np.r_[1.0, np.zeros(6)]
        n0 = js.count
        msg = _torque_msg(cmd)
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:  # every 2 ms of wall time
            pub.publish(msg)
            time.sleep(0.002)
        t_stop = _stamp(js.last)
        v_stop = abs(js.last.velocity[0])
        applied = [m for m in list(js.messages)[n0 - js.count :] if np.allclose(m.effort, cmd)]
        assert applied, (
            f"the commands were never applied: {cmd} vs {js.last.effort}; "
            f"{_values(status.last)}\n{sim.log_tail()}"
        )
        assert v_stop > 0.1, f"joint 1 at {v_stop:.3f} rad/s: the commands did not act"
        # within command_timeout_s + margin of simulated time the arm is braking
        braked = js.wait_for(
            lambda m: _stamp(m) > t_stop and not np.allclose(m.effort, cmd), timeout=T
        )
        assert braked is not None
        t_brake = _stamp(braked)
        assert wait_until(lambda: _stamp(js.last) > t_brake + 1.0, T)
        msgs = [m for m in js.snapshot() if t_stop <= _stamp(m)]
        v1 = np.array([abs(m.velocity[0]) for m in msgs])
        t = np.array([_stamp(m) for m in msgs])
        late = v1[t >= t_brake + 0.5]
        print(
            f"\n[command timeout] last command at ~{t_stop:.3f} s (joint 1 {v_stop:.3f} rad/s), "
            f"braking from {t_brake:.3f} s; joint 1 max {v1.max():.3f} rad/s after the stop, "
            f"{late.max():.4f} rad/s 0.5 s later"
        )
        assert t_brake - t_stop < 0.05 + 0.05, (t_stop, t_brake)  # timeout + ticks and latency
        assert v1.max() < v_stop + 0.5, "the arm kept accelerating after the commands stopped"
        assert late.max() < 0.02, "the brake did not stop joint 1"
        # Started braked (no command yet): the first effort was the brake's, gravity at rest.
        np.testing.assert_allclose(first.effort, g, rtol=0, atol=1e-6)
        st0 = _values(status.snapshot()[0])
        assert st0["braking"] == "true" and st0["brake_reason"] == "start", st0
        st = _values(_status_after(status, t_brake, lambda v: v["braking"] == "true"))
        assert st["brake_reason"] == "timeout" and int(st["command_timeouts"]) >= 1, st
        msg = _status_after(status, t_brake + 0.3)  # braking: WARN, then ERROR after 1 s
        assert msg.status[0].level >= DiagnosticStatus.WARN, msg.status[0].message
        assert "braking (timeout)" in msg.status[0].message, msg.status[0].message
        msg = status.wait_for(
            lambda m: (
                m.status[0].level == DiagnosticStatus.ERROR
                and "no valid torque command" in m.status[0].message
            ),
            T,
        )
        assert msg is not None, status.last.status[0].message
        assert float(_values(msg)["brake_time_s"]) > 0.9, _values(msg)
        # the same report goes to the standard /diagnostics topic
        diag = diagnostics.wait_for(
            lambda m: m.status[0].name == "sim" and m.status[0].level == DiagnosticStatus.ERROR,
            T,
        )
        assert diag is not None
        sim.assert_running()
    assert sim.returncode == 0, sim.log_tail()


def test_nan_after_a_saturated_command_brakes_instead_of_holding_it():
    """(Issue 12) 1.1 s of NaN commands kept the saturated torque of the command before."""
    dom = unique_domain_id()
    with NodeProcess("sim.sim_node", domain_id=dom, params=REALTIME) as sim, TestClient(dom) as c:
        js = c.subscribe("/joint_states", JointState)
        status = c.subscribe("/sim/status", DiagnosticArray, latched_qos(1))
        pub = c.publisher("/effort_controller/commands", Float64MultiArray)
        first = js.wait_for(timeout=START_T)
        assert first is not None, sim.log_tail()
        assert c.wait_for_matched("/effort_controller/commands", T)
        with FrankaSim(q_init=first.position) as model:
            g = model.gravity_torque()
        saturated = g.copy()
        saturated[0] = 3.0 * TAU_MAX[0]  # clamped to TAU_MAX[0]
        pub.publish(_torque_msg(saturated))
        sat = js.wait_for(lambda m: m.effort[0] == TAU_MAX[0], timeout=T)
        assert sat is not None, "the saturated command was never applied"
        nan_cmd = saturated.copy()
        nan_cmd[3] = np.nan
        n0 = js.count
        for _ in range(20):  # ~0.2 s of NaN commands, one per ~10 ms
            pub.publish(_torque_msg(nan_cmd))
            js.wait_for_count(js.count + 10, timeout=1.0)
        after = list(js.messages)[n0 - js.count :]
        st = _values(_status_after(status, _stamp(after[-1])))
        tail = after[len(after) // 4 :]  # the NaNs have arrived
        efforts = np.array([m.effort[0] for m in tail])
        print(
            f"\n[NaN after saturation] joint 1 effort over the last {len(tail)} states: "
            f"{efforts.min():.2f} .. {efforts.max():.2f} N m (saturated: {TAU_MAX[0]}); "
            f"rejected {st['torque_rejected_nonfinite']}, braking {st.get('braking')}"
        )
        assert np.all(efforts < 0.5 * TAU_MAX[0]), efforts  # never the saturated torque again
        assert st["braking"] == "true" and st["brake_reason"] == "rejected", st
        assert int(st["torque_rejected_nonfinite"]) >= 10, st
        # and the brake stops the swing the saturated torque started
        assert wait_until(lambda: _stamp(js.last) > _stamp(after[-1]) + 1.0, T)
        assert abs(js.last.velocity[0]) < 0.05, js.last.velocity
        sim.assert_running()
    assert sim.returncode == 0, sim.log_tail()


@pytest.fixture(scope="module")
def book_task(tmp_path_factory):
    from emp_core.tasks.learning import learn_task, load_any_demo
    from emp_core.tasks.taskfile import save_task_file

    seg = learn_task(load_any_demo("builtin:book_placing"), end_object="target")
    return save_task_file(tmp_path_factory.mktemp("realtime") / "book_task.npz", seg), seg


POS_TOL = 5e-3
ANG_TOL = np.deg2rad(3.0)


# Closed loop of several processes on 2 shared cores, in real time: one rerun is allowed
# (pytest-rerunfailures; the same assertions), as for the lockstep closed-loop tests.
@pytest.mark.flaky(reruns=1)
def test_realtime_closed_loop_reaches_the_keypose(book_task, tmp_path):
    task_file, seg = book_task
    nominal = np.array(seg.task.nominal_object_poses["target"])
    goal = compose_poses(nominal, np.asarray(seg.task.end.keypose))
    graph = closed_loop_graph(
        "realtime closed loop: sim + controller + policy",
        task_file,
        sim={**REALTIME, "status_period_s": 0.5},
        controller={"publish_divider": 5},
        policy={"object_topic_prefix": "/objects", "assume_nominal_objects": False},
    )
    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump(graph))
    dom = unique_domain_id()
    proc = launch_graph(path, dom, tmp_path / "launch.log")

    def tail() -> str:
        return (tmp_path / "launch.log").read_text(errors="replace")[-4000:]

    streamer = None
    try:
        with TestClient(dom, use_sim_time=True) as client:  # stamps poses on sim time
            ee = client.subscribe("/sim/ee_pose", PoseStamped)
            status = client.subscribe("/sim/status", DiagnosticArray, latched_qos(1))
            assert client.wait_for_subscriber("/objects/target/pose", timeout=START_T), tail()
            streamer = PoseStreamer(client, "/objects/target/pose", nominal)

            def error() -> tuple[float, float]:
                m = ee.last
                if m is None:
                    return np.inf, np.inf
                p = pose_from_msg(m)
                return np.linalg.norm(p[:3] - goal[:3]), quaternion_distance(p[3:], goal[3:])

            assert ee.wait_for(timeout=START_T) is not None, tail()
            t_first = _stamp(ee.last)
            reached = wait_until(lambda: all(np.less(error(), (POS_TOL, ANG_TOL))), 60.0, 0.05)
            pos, ang = error()
            st = _values(status.last)
            print(
                f"\n[realtime closed loop] keypose {'reached' if reached else 'NOT reached'} "
                f"after {_stamp(ee.last) - t_first:.2f} s of sim time: {pos * 1e3:.2f} mm, "
                f"{np.degrees(ang):.2f} deg; RTF {st['real_time_factor']}, commands "
                f"{st['torque_commands']}, stale {st.get('stale_commands')}, command timeouts "
                f"{st.get('command_timeouts')}, brake time {st.get('brake_time_s')} s"
            )
            assert reached, (pos, np.degrees(ang), st, tail())
            assert int(st["stale_commands"]) <= 0.1 * int(st["torque_commands"]) + 5, st
            assert proc.poll() is None, tail()
    finally:
        if streamer is not None:
            streamer.stop()
        stop_launched(proc)
    assert proc.returncode == 0, tail()

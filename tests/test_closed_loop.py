"""Closed-loop acceptance tests: real sim + controller processes over DDS, lockstep, sim time.

Each rig = one ``ROS_DOMAIN_ID`` with the controller process (``use_sim_time``), a simulator
process (``mode: lockstep``; restarted to change the start configuration) and an in-process test
client. The client plays the policy: on every ``/ee_pose`` of the controller it publishes a
desired twist computed by the current test's law (constant, or the linear DS
``f(x) = -2 (x - x_target)``, ``w = -2 rotvec(q q_target^-1)``, base frame). Results are checked
on the simulator's ground truth ``/sim/ee_pose`` (PyBullet, not the controller's FK), and every
run ends with the lockstep and torque-limit counters of ``/sim/status`` and ``/emp/status``.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("pybullet")
pytest.importorskip("pinocchio")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped  # noqa: E402

from emp_core.control.impedance import pose_error_wrench  # noqa: E402
from emp_core.geometry.rotations import quat_multiply, quaternion_distance, quaternion_from_rotvec  # noqa: E402
from emp_core.robot.fr3 import Q_HOME  # noqa: E402
from emp_ros.common import command_qos, latched_qos, sensor_qos  # noqa: E402
from emp_ros.testing import NodeProcess, TestClient, unique_domain_id  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]

DISCOVERY_S = 20.0
MIN_RATE = 100.0  # [sim s per wall s * 1000]: slowest lockstep rate we wait for (busy machine)
K_DS = 2.0  # [1/s] gain of the linear DS the client plays
DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # TCP pointing down (x, y, z, w), as at Q_HOME


def _rot_z(deg: float, q: np.ndarray = DOWN) -> np.ndarray:
    return quat_multiply(quaternion_from_rotvec([0.0, 0.0, np.radians(deg)]), q)


def _stamp(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def _pose(msg) -> np.ndarray:
    p, o = msg.pose.position, msg.pose.orientation
    return np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w])


def _values(msg: DiagnosticArray) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


def linear_ds(target: np.ndarray, k: float = K_DS):
    """Desired twist (6,) of the converging DS toward ``target`` (7,) at a pose (7,)."""
    target = np.asarray(target, dtype=float)

    def law(pose: np.ndarray) -> np.ndarray:
        # pose_error_wrench with unit stiffness = (x_t - x, rotvec(q_t q^-1)) in the base frame
        err = pose_error_wrench(
            pose[:3], pose[3:], target[:3], target[3:], linear_stiffness=1.0, angular_stiffness=1.0
        )
        return k * err

    return law


def constant(twist) -> object:
    tw = np.asarray(twist, dtype=float)
    return lambda pose: tw


class Rig:
    """Controller process + test client (+ one simulator process at a time) on one domain."""

    def __init__(self, controller_params: dict | None = None) -> None:
        self.domain = unique_domain_id()
        params = {"use_sim_time": True, "publish_divider": 4}
        params.update(controller_params or {})
        self.controller = NodeProcess(
            "emp_ros.controller_node", domain_id=self.domain, params=params
        ).start()
        self.client = TestClient(self.domain, name="closed_loop_client")
        self.sim: NodeProcess | None = None
        self._law = None
        self._lock = threading.Lock()
        self.last_twist_stamp = -1.0
        node = self.client.node
        self._twist_pub = node.create_publisher(TwistStamped, "/emp/desired_twist", command_qos(1))
        self._twist_msg = TwistStamped()
        node.create_subscription(PoseStamped, "/ee_pose", self._on_pose, sensor_qos(1))
        self.truth = self.client.subscribe("/sim/ee_pose", PoseStamped)
        self.sim_status = self.client.subscribe("/sim/status", DiagnosticArray, latched_qos(1))
        self.ctl_status = self.client.subscribe("/emp/status", DiagnosticArray, latched_qos(1))
        self._wrench_pub = self.client.publisher("/sim/ee_wrench", WrenchStamped)
        # the controller and this client must see each other before a simulator starts the
        # clock (discovery can take ~3 s: the arm would sit in hold for that much sim time)
        assert self.client.wait_for_subscriber("/emp/desired_twist", timeout=DISCOVERY_S), (
            self.controller.log_tail()
        )
        assert self.client.wait_for_publisher("/ee_pose", timeout=DISCOVERY_S), (
            self.controller.log_tail()
        )

    # ------------------------------------------------------------------ policy side
    def _on_pose(self, msg) -> None:
        # under the lock: kill_twist_publisher must not destroy the publisher while this
        # callback publishes on it (the exception would end the client's executor thread, and
        # every later test of the rig would wait for messages that are no longer taken)
        with self._lock:
            law, pub = self._law, self._twist_pub
            if law is None or pub is None:
                return
            tw = law(_pose(msg))
            m = self._twist_msg
            m.header = msg.header
            lin, ang = m.twist.linear, m.twist.angular
            lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = (float(v) for v in tw)
            pub.publish(m)
            self.last_twist_stamp = _stamp(msg)

    def set_law(self, law) -> None:
        with self._lock:
            self._law = law

    def kill_twist_publisher(self) -> float:
        """Destroy the twist publisher (as if the policy died); returns the last twist's stamp."""
        with self._lock:
            pub, self._twist_pub = self._twist_pub, None
            self.client.node.destroy_publisher(pub)
            return self.last_twist_stamp

    def revive_twist_publisher(self) -> None:
        with self._lock:
            if self._twist_pub is None:
                self._twist_pub = self.client.node.create_publisher(
                    TwistStamped, "/emp/desired_twist", command_qos(1)
                )

    def push(self, force, frame: str = "fr3_link0") -> None:
        m = WrenchStamped()
        m.header.frame_id = frame
        m.wrench.force.x, m.wrench.force.y, m.wrench.force.z = (float(v) for v in force)
        self._wrench_pub.publish(m)

    # ------------------------------------------------------------------ simulator side
    def start_sim(self, q_init=Q_HOME, **params) -> NodeProcess:
        self.stop_sim()
        p = {
            "mode": "lockstep",
            "scene": "empty",
            "q_init": [float(v) for v in q_init],
            "status_period_s": 0.2,
            "ground_truth_hz": 200.0,
            # paced at real time: unpaced, the lockstep sim can outrun this test's Python
            # twist client on a slow machine, whose twists then arrive stale in sim time (a
            # fresh-clone run measured 12 % velocity error instead of 1.5 %)
            "lockstep_max_rtf": 1.0,
        }
        p.update(params)
        self.truth.clear()
        self.sim_status.clear()
        self.sim = NodeProcess("sim.sim_node", domain_id=self.domain, params=p).start()
        first = self.truth.wait_for(timeout=DISCOVERY_S, after_count=self.truth.count)
        assert first is not None, (
            f"no ground truth from the simulator:\n{self.sim.log_tail()}\n"
            f"controller:\n{self.controller.log_tail()}"
        )
        assert self.client.wait_for_matched("/sim/ee_wrench", timeout=DISCOVERY_S)
        return self.sim

    def stop_sim(self) -> None:
        if self.sim is not None:
            self.sim.stop()
            self.sim = None

    def now(self) -> float:
        """Latest simulated time seen on the ground truth [s]."""
        last = self.truth.last
        return -1.0 if last is None else _stamp(last)

    def wait_until_time(self, t: float) -> None:
        budget = DISCOVERY_S + 1000.0 * max(t - self.now(), 0.0) / MIN_RATE
        msg = self.truth.wait_for(lambda m: _stamp(m) >= t, timeout=budget)
        assert msg is not None, (
            f"sim time stuck at {self.now():.3f} s (waiting for {t:.3f} s)\n"
            f"sim:\n{self.sim.log_tail()}\ncontroller:\n{self.controller.log_tail()}"
        )

    def run_for(self, duration: float) -> float:
        """Wait ``duration`` [s] of simulated time; returns the end time."""
        end = self.now() + duration
        self.wait_until_time(end)
        return end

    def trajectory(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth (t (n,), poses (n, 7)) with t0 <= t <= t1."""
        msgs = [m for m in self.truth.snapshot() if t0 <= _stamp(m) <= t1]
        return np.array([_stamp(m) for m in msgs]), np.array([_pose(m) for m in msgs])

    def controller_status(self, after_time: float | None = None) -> dict[str, str]:
        def ok(m) -> bool:
            return after_time is None or _stamp(m) >= after_time

        msg = self.ctl_status.wait_for(
            ok, timeout=DISCOVERY_S, after_count=max(self.ctl_status.count - 1, 0)
        )
        assert msg is not None, f"no controller status:\n{self.controller.log_tail()}"
        return _values(msg)

    def wait_for_watchdog(self, mode: str, after_time: float) -> dict[str, str]:
        """The first controller status stamped at or after ``after_time`` [s] whose watchdog
        is ``mode`` (the controller reports every watchdog change at once)."""
        msg = self.ctl_status.wait_for(
            lambda m: _stamp(m) >= after_time and _values(m)["watchdog"] == mode,
            timeout=DISCOVERY_S,
            after_count=max(self.ctl_status.count - 1, 0),
        )
        last = self.ctl_status.last
        assert msg is not None, (
            f"no controller status with watchdog {mode!r} since t = {after_time:.3f} s; last: "
            f"{None if last is None else _values(last)}\n{self.controller.log_tail()}"
        )
        return _values(msg)

    def check_loop_health(self) -> tuple[dict[str, str], dict[str, str]]:
        """Lockstep answered once per state, no torque clamped/rejected, no fallback."""
        t = self.now()
        msg = self.sim_status.wait_for(
            lambda m: float(_values(m)["sim_time_s"]) >= t,
            timeout=DISCOVERY_S,
            after_count=max(self.sim_status.count - 1, 0),
        )
        assert msg is not None, f"no simulator status:\n{self.sim.log_tail()}"
        sim = _values(msg)
        ctl = self.controller_status()
        # A timeout at t = 0 is the start-up race (the first states published before the
        # controller's reader matched the new simulator); none may happen once the loop runs.
        running = [
            _values(m) for m in self.sim_status.snapshot() if float(_values(m)["sim_time_s"]) > 0.0
        ]
        assert running, "no simulator status while running"
        assert int(sim["lockstep_timeouts"]) == int(running[0]["lockstep_timeouts"]), (
            f"lockstep timeouts while running: {sim}\n{self.sim.log_tail()}"
        )
        assert int(sim["lockstep_stale_answers"]) <= 2, sim  # start-up re-publish only
        assert int(sim["torque_clamped"]) == 0, f"a command exceeded TAU_MAX: {sim}"
        assert (
            int(sim["torque_rejected_length"]) == 0 and int(sim["torque_rejected_nonfinite"]) == 0
        ), sim
        assert int(ctl["fallbacks"]) == 0, ctl
        assert float(ctl["max_torque_ratio"]) <= 1.0, ctl
        return sim, ctl

    def close(self) -> None:
        self.stop_sim()
        self.client.close()
        self.controller.stop()


@pytest.fixture(scope="module")
def rig():
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def _converge_and_check(
    r: Rig, target: np.ndarray, duration: float, *, pos_tol=5e-3, ang_tol_deg=2.0
):
    r.set_law(linear_ds(target))
    t_end = r.run_for(duration)
    _, P = r.trajectory(t_end - 0.1, t_end + 1.0)
    final = P[-1]
    pos_err = np.linalg.norm(final[:3] - target[:3])
    ang_err = np.degrees(quaternion_distance(final[3:], target[3:]))
    assert pos_err < pos_tol, f"position error {pos_err * 1e3:.2f} mm after {duration} s"
    assert ang_err < ang_tol_deg, f"orientation error {ang_err:.3f} deg after {duration} s"
    return pos_err, ang_err


@pytest.fixture(scope="class")
def sim(rig):
    """The module rig with a simulator started at Q_HOME, shared by the tests of one class."""
    rig.revive_twist_publisher()
    rig.set_law(constant(np.zeros(6)))
    rig.start_sim(Q_HOME, ee_wrench_duration_s=0.5)
    yield rig
    rig.stop_sim()


class TestOneStart:
    """One simulator started at Q_HOME, several checks in sequence (each from its own start)."""

    def test_gravity_compensation_zero_twist_drift(self, sim):
        r = sim
        r.set_law(constant(np.zeros(6)))
        t0 = r.run_for(0.3)  # the first twists arrive; controller leaves 'waiting'
        # the first status since t0 in which the controller tracks: not simply the first
        # status since t0, which shows 'hold' when this client's own twist stream paused for
        # the 0.1 s watchdog (a CI run caught one, right after the start)
        r.wait_for_watchdog("active", after_time=t0)
        t1 = r.run_for(10.0)
        t, P = r.trajectory(t0, t1)
        assert t[-1] - t[0] >= 9.99 and len(t) > 1000
        drift = np.linalg.norm(P[:, :3] - P[0, :3], axis=1).max()
        print(f"\n[closed-loop] zero twist: drift {drift * 1e3:.4f} mm over {t[-1] - t[0]:.2f} s")
        assert drift < 1e-3, f"drift {drift * 1e3:.3f} mm over {t[-1] - t[0]:.2f} s"
        r.check_loop_health()

    def test_constant_twist_velocity_tracking(self, sim):
        r = sim
        v_des = np.array([0.1, 0.0, 0.0])
        t0 = r.now()
        r.set_law(constant(np.r_[v_des, 0.0, 0.0, 0.0]))
        t1 = r.run_for(1.5)
        r.set_law(constant(np.zeros(6)))
        t, P = r.trajectory(t0 + 0.5, t1)  # steady state: after 0.5 s
        v = np.array([np.polyfit(t - t[0], P[:, i], 1)[0] for i in range(3)])
        err = np.linalg.norm(v - v_des) / np.linalg.norm(v_des)
        print(f"\n[closed-loop] constant twist: v = {v.round(4)} m/s, error {err:.2%}")
        assert err < 0.10, f"steady-state velocity {v.round(4)} m/s vs {v_des}: error {err:.1%}"
        # and in (nearly) every 50 ms window, not only on average: this test's own Python
        # twist client can hiccup for tens of ms on a slow machine (one window of 20 at
        # 0.046 m/s in a fresh-clone run), which is not the controller's doing
        vw = np.diff(P[::10, 0]) / np.diff(t[::10])
        ok = np.abs(vw - 0.1) < 0.01 + 0.1 * 0.1
        assert np.mean(ok) >= 0.9, vw.round(4)
        r.run_for(0.5)
        r.check_loop_health()

    def test_compliance_push_then_converges(self, sim):
        r = sim
        target = np.r_[0.40, -0.05, 0.40, _rot_z(-25.0)]
        r.set_law(linear_ds(target))
        t0 = r.now()
        start = r.trajectory(t0 - 0.05, t0 + 1.0)[1][-1]
        r.wait_until_time(t0 + 0.2)
        r.push([0.0, 20.0, 0.0])  # 20 N along +y for ee_wrench_duration_s = 0.5 s
        t_push = r.now()
        r.wait_until_time(t_push + 0.5)
        t, P = r.trajectory(t0, t_push + 0.6)
        # deviation from the straight line start -> target (the unperturbed DS path), along +y
        d = target[:3] - start[:3]
        d /= np.linalg.norm(d)
        rel = P[:, :3] - start[:3]
        off = rel - np.outer(rel @ d, d)
        peak = np.linalg.norm(off, axis=1).max()
        print(f"\n[closed-loop] 20 N push: peak displacement {peak * 1e3:.1f} mm")
        assert peak > 0.02, f"the push displaced the arm by only {peak * 1e3:.1f} mm"
        assert off[np.argmax(np.linalg.norm(off, axis=1)), 1] > 0.0, "displaced against the push"
        pos, ang = _converge_and_check(r, target, 3.0)
        print(f"[closed-loop] after the push: {pos * 1e3:.2f} mm, {ang:.3f} deg")
        r.check_loop_health()

    def test_watchdog_holds_pose_when_twist_stream_stops(self, sim):
        r = sim
        target = np.r_[0.45, 0.08, 0.45, _rot_z(10.0)]
        r.set_law(linear_ds(target))
        t0 = r.now()
        r.wait_until_time(t0 + 0.25)  # mid-motion
        trips_before = int(r.controller_status()["watchdog_trips"])
        t_last = r.kill_twist_publisher()
        r.wait_until_time(t_last + 0.02)  # the ground truth of that moment has arrived
        t, P = r.trajectory(t_last - 0.03, t_last)
        speed = np.linalg.norm(P[-1, :3] - P[0, :3]) / max(t[-1] - t[0], 1e-9)
        assert speed > 0.05, f"not mid-motion: {speed:.3f} m/s when the stream stopped"
        t_end = r.run_for(1.5)
        st = r.controller_status(after_time=t_end - 0.2)
        assert st["watchdog"] == "hold", st
        assert int(st["watchdog_trips"]) == trips_before + 1, st
        hold = np.array([float(v) for v in st["hold_pose"].split()])
        # the latch happens once the last twist is older than watchdog_timeout (0.1 s)
        t_hold, P_hold = r.trajectory(t_last + 0.15, t_end)
        dev = np.linalg.norm(P_hold[:, :3] - hold[:3], axis=1).max()
        print(f"\n[closed-loop] watchdog: {speed:.3f} m/s when the stream stopped, max "
              f"{dev * 1e3:.1f} mm from the held pose")
        assert dev < 0.01, f"moved {dev * 1e3:.1f} mm away from the held pose"
        v_end = np.linalg.norm(P_hold[-1, :3] - P_hold[-11, :3]) / (t_hold[-1] - t_hold[-11])
        assert v_end < 2e-3, f"still moving at {v_end * 1e3:.2f} mm/s"
        r.check_loop_health()


START_DELTAS = np.array(
    [
        [0.3, -0.2, 0.1, -0.3, 0.2, 0.3, -0.3],
        [-0.4, 0.2, -0.2, 0.3, -0.3, -0.2, 0.4],
        [0.6, 0.3, 0.0, 0.2, 0.0, -0.3, 0.0],
        [-0.2, -0.3, 0.3, -0.4, 0.4, 0.4, -0.5],
        [0.1, 0.4, -0.3, 0.5, -0.2, -0.4, 0.6],
    ]
)
TARGET = np.r_[0.45, 0.05, 0.35, _rot_z(20.0)]


def test_converges_to_target_from_five_start_configurations(rig):
    rig.revive_twist_publisher()
    errors = []
    for delta in START_DELTAS:
        rig.set_law(linear_ds(TARGET))
        rig.start_sim(Q_HOME + delta)
        pos, ang = _converge_and_check(rig, TARGET, 2.5)
        errors.append((pos, ang))
        print(f"\n[closed-loop] start {len(errors)}: {pos * 1e3:.2f} mm, {ang:.3f} deg after 2.5 s")
        rig.check_loop_health()
    rig.stop_sim()
    assert len(errors) == 5


# Closed loop of several processes on 2 shared cores: its timing criteria can miss under CPU
# contention, so one rerun is allowed (pytest-rerunfailures; the same assertions).
@pytest.mark.flaky(reruns=1)
def test_two_simultaneous_rigs_do_not_interfere():
    """Two sim + controller pairs at once, on two domains, each converging to its own target."""
    targets = [np.r_[0.40, 0.15, 0.40, _rot_z(15.0)], np.r_[0.42, -0.15, 0.30, _rot_z(-15.0)]]
    rigs = [Rig(), Rig()]
    try:
        assert rigs[0].domain != rigs[1].domain
        for r, tgt in zip(rigs, targets, strict=True):
            r.set_law(linear_ds(tgt))
        for r in rigs:
            r.start_sim(Q_HOME)
        ends = [r.now() + 2.5 for r in rigs]
        for r, end in zip(rigs, ends, strict=True):
            r.wait_until_time(end)
        for r, tgt, other in zip(rigs, targets, targets[::-1], strict=True):
            _, P = r.trajectory(r.now() - 0.05, r.now() + 1.0)
            final = P[-1]
            assert np.linalg.norm(final[:3] - tgt[:3]) < 5e-3
            assert np.degrees(quaternion_distance(final[3:], tgt[3:])) < 2.0
            assert np.linalg.norm(final[:3] - other[:3]) > 0.2  # not the other rig's target
            r.check_loop_health()
            st = r.controller_status()
            assert int(st["watchdog_trips"]) == 0, st
    finally:
        for r in rigs:
            r.close()

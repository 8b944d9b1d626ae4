"""Controller node: parameters, message handling, fallbacks, watchdog, lockstep answers.

Most tests drive the node's callbacks in-process (deterministic, fast); one starts the node as
a process and plays a lockstep simulator over DDS with remapped topics.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml

from emp_core.exceptions import InvalidInputError
from emp_core.robot.fr3 import DQ_MAX, JOINT_NAMES, Q_HOME, TAU_MAX
from emp_ros.controller_node import (
    PARAMETERS,
    READ_ONLY_PARAMETERS,
    gains_from_parameters,
    validate_parameters,
)

REPO = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_parameter_file_mirrors_the_defaults():
    doc = yaml.safe_load((REPO / "config" / "controller.yaml").read_text())
    assert doc["/**"]["ros__parameters"] == PARAMETERS


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"linear_damping": [100.0, -1.0, 100.0]}, "positive linear_damping"),
        ({"linear_damping": [100.0, 100.0]}, "linear_damping: expected 3"),
        ({"torque_limits": [90.0] * 7}, "torque_limits"),
        ({"publish_divider": 0}, "publish_divider"),
        ({"nullspace_projector": "magic"}, "projector"),
        ({"finger_position": 0.05}, "finger_position"),
        ({"watchdog_timeout": 0.0}, "watchdog_timeout"),
        ({"joint_names": ["a"] * 7}, "joint_names"),
        ({"hold_linear_stiffness": -1.0}, "hold_linear_stiffness"),
        ({"joint_states_reliability": "sometimes"}, "joint_states_reliability"),
        ({"lockstep_burst_s": -0.1}, "lockstep_burst_s"),
    ],
)
def test_validate_parameters_rejects(change, match):
    with pytest.raises(InvalidInputError, match=match):
        validate_parameters(change)


def test_gains_from_default_parameters():
    g = gains_from_parameters({})
    np.testing.assert_array_equal(g.linear_damping, PARAMETERS["linear_damping"])
    np.testing.assert_array_equal(g.torque_limits, TAU_MAX)
    np.testing.assert_array_equal(g.posture, PARAMETERS["nullspace_posture"])


# ---------------------------------------------------------------------------- in-process node
rclpy = pytest.importorskip("rclpy")
pytest.importorskip("pinocchio")

from geometry_msgs.msg import PoseStamped, TwistStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from emp_core.control.impedance import PassiveDsImpedance  # noqa: E402
from emp_core.robot.model import RobotModel  # noqa: E402
from emp_ros.common import command_qos, sensor_qos  # noqa: E402
from emp_ros.controller_node import make_controller_node_class  # noqa: E402
from emp_ros.testing import NodeProcess, TestClient, unique_domain_id, wait_until  # noqa: E402


class _Capture:
    """Stands in for a publisher: keeps copies of what the node publishes."""

    def __init__(self) -> None:
        self.data: list[np.ndarray] = []
        self.tags: list[tuple[str, int, int]] = []

    def publish(self, msg) -> None:
        if isinstance(msg, bytes):  # the node publishes pre-serialised CDR
            msg = deserialize_message(msg, Float64MultiArray)
        self.data.append(np.array(msg.data))
        d = msg.layout.dim[0]
        self.tags.append((d.label, d.size, d.stride))


@pytest.fixture(params=["compiled", "pinocchio"])
def node(request, monkeypatch):
    """The in-process node on both implementations of its rigid-body terms: the compiled
    kernel (emp_core.robot.dynamics_kernel, the default with numba) and pinocchio (its
    reference and fallback)."""
    from emp_core.robot import dynamics_kernel

    if request.param == "pinocchio":
        monkeypatch.setattr(dynamics_kernel, "AVAILABLE", False)
    elif not dynamics_kernel.AVAILABLE:
        pytest.skip("numba not available: the compiled terms are not used")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    n = make_controller_node_class()(
        context=ctx, parameter_overrides=[Parameter("watchdog_timeout", value=0.05)]
    )
    n._cmd_pub = _Capture()
    assert n.model.compiled == (request.param == "compiled")
    try:
        yield n
    finally:
        n.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.fixture(scope="module")
def model():
    return RobotModel()


def joint_state(q, dq=None, names=JOINT_NAMES, t_ns: int = 0) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(t_ns), 1_000_000_000)
    m.name = list(names)
    m.position = [float(v) for v in q]
    m.velocity = [float(v) for v in (np.zeros(len(q)) if dq is None else dq)]
    return m


def twist(v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0), frame="fr3_link0") -> TwistStamped:
    m = TwistStamped()
    m.header.frame_id = frame
    m.twist.linear.x, m.twist.linear.y, m.twist.linear.z = (float(x) for x in v)
    m.twist.angular.x, m.twist.angular.y, m.twist.angular.z = (float(x) for x in w)
    return m


def test_node_declares_every_parameter_with_its_default(node):
    for name, default in PARAMETERS.items():
        value = node.get_parameter(name).value
        if isinstance(default, list):
            assert list(value) == default, name
        elif name == "watchdog_timeout":
            assert value == 0.05  # the override
        else:
            assert value == default, name


def test_parameter_sets_are_validated_and_applied(node):
    bad = node.set_parameters([Parameter("linear_damping", value=[100.0, -5.0, 100.0])])[0]
    assert not bad.successful and "linear_damping" in bad.reason
    ro = node.set_parameters([Parameter("finger_position", value=0.01)])[0]
    assert not ro.successful and "read-only" in ro.reason
    ok = node.set_parameters(
        [Parameter("angular_damping", value=7.5), Parameter("torque_rate_limit", value=500.0)]
    )[0]
    assert ok.successful
    assert node.controller.gains.angular_damping == 7.5
    assert node.controller.gains.torque_rate_limit == 500.0
    assert list(node.get_parameter("linear_damping").value) == PARAMETERS["linear_damping"]


def test_idle_node_answers_with_gravity_and_the_stamp_tag(node, model):
    node._on_joint_state(joint_state(Q_HOME, t_ns=1_234_000_000))
    assert len(node._cmd_pub.data) == 1
    np.testing.assert_allclose(node._cmd_pub.data[0], model.gravity(Q_HOME), atol=1e-9)
    assert node._cmd_pub.tags[0] == ("stamp", 1, 234_000_000)
    assert node.mode == "waiting" and node.hold_pose is not None
    np.testing.assert_allclose(node.hold_pose[:3], model.tcp_pose(Q_HOME)[:3], atol=1e-12)


def test_raw_and_message_callbacks_agree(node):
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, dq = Q_HOME + rng.normal(scale=0.1, size=7), rng.normal(scale=0.1, size=7)
        msg = joint_state(q, dq, t_ns=5_000_000)
        node.controller.reset()
        node._on_joint_state(msg)
        node.controller.reset()
        node._on_joint_state_raw(serialize_message(msg))
        np.testing.assert_array_equal(node._cmd_pub.data[-1], node._cmd_pub.data[-2])
        assert node._cmd_pub.tags[-1] == node._cmd_pub.tags[-2] == ("stamp", 0, 5_000_000)
    node._on_joint_state_raw(b"\x00\x01\x00\x00\x01")  # undecodable: nothing to answer
    assert len(node._cmd_pub.data) == 6


def test_the_compiled_path_from_the_message_bytes_answers_as_the_decoded_path(node):
    """Raw states of the cached layout go through one compiled call from their bytes to the
    command's (PassiveDsImpedance.step_fused_bytes); every command, count and ee_pose equals
    that of a node that decodes every state first -- over tracking with changing twists,
    a hold and its resume, a NaN state and a state with other names in between."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    ref = make_controller_node_class()(
        context=ctx, parameter_overrides=[Parameter("watchdog_timeout", value=0.05)]
    )
    try:
        ref._cmd_pub = _Capture()
        ref._tick_bytes = lambda *a: False  # always decode
        class Poses(list):
            def publish(self, raw: bytes) -> None:
                self.append(raw)

        node._pose_pub, ref._pose_pub = Poses(), Poses()
        taken = []
        real = node.controller.step_fused_bytes

        def counted(*a, **k):
            res = real(*a, **k)
            taken.append(res is not None)
            return res

        node.controller.step_fused_bytes = counted
        rng = np.random.default_rng(21)
        q = Q_HOME.copy()
        perm = [6, 2, 0, 5, 1, 3, 4]
        for k in range(240):
            dq = rng.normal(scale=0.3, size=7)
            q = q + 0.002 * dq
            if k % 3 == 0:
                tw = TwistStamped()
                tw.header.frame_id = "fr3_link0"
                v = rng.normal(scale=0.1, size=6)
                tw.twist.linear.x, tw.twist.linear.y, tw.twist.linear.z = v[:3]
                tw.twist.angular.x, tw.twist.angular.y, tw.twist.angular.z = v[3:]
                node._on_twist(tw)
                ref._on_twist(tw)
                ref._twist_ns = node._twist_ns
            if 100 <= k < 130:  # an old twist: hold, then resume with fresh twists
                node._twist_ns = ref._twist_ns = node._twist_ns - 10**9
            if k == 60:
                bad = q.copy()
                bad[3] = np.nan
                msg = joint_state(bad, dq, t_ns=(k + 1) * 2_000_000)
            elif k == 170:
                msg = joint_state(q[perm], dq[perm], names=[JOINT_NAMES[i] for i in perm],
                                  t_ns=(k + 1) * 2_000_000)  # fmt: skip
            else:
                msg = joint_state(q, dq, t_ns=(k + 1) * 2_000_000)
            raw = serialize_message(msg)
            node._on_joint_state_raw(raw)
            ref._on_joint_state_raw(raw)
            np.testing.assert_array_equal(node._cmd_pub.data[-1], ref._cmd_pub.data[-1], str(k))
            assert node._cmd_pub.tags[-1] == ref._cmd_pub.tags[-1]
            assert node.mode == ref.mode, k
        assert node.counts == ref.counts
        assert node.counts["fallbacks"] == 1 and node.counts["watchdog_trips"] == 1
        assert node._pose_pub == ref._pose_pub and len(node._pose_pub) > 100
        if node._fused:
            assert sum(taken) > 200  # the bytes path answered (all but the odd states)
            assert not all(taken)  # the NaN state was refused and decoded
        else:
            assert not taken
    finally:
        ref.destroy_node()
        rclpy.shutdown(context=ctx)


def test_ee_pose_and_twist_are_the_model_fk(node, model):
    got = {"pose": [], "twist": []}
    node._pose_pub = type("P", (), {"publish": lambda self, b: got["pose"].append(b)})()
    node._ee_twist_pub = type("P", (), {"publish": lambda self, b: got["twist"].append(b)})()
    rng = np.random.default_rng(4)
    q, dq = Q_HOME + rng.normal(scale=0.2, size=7), rng.normal(scale=0.3, size=7)
    node._on_joint_state(joint_state(q, dq, t_ns=2_500_000_000))
    pose = deserialize_message(got["pose"][-1], PoseStamped)
    tw = deserialize_message(got["twist"][-1], TwistStamped)
    for m in (pose, tw):
        assert m.header.frame_id == "fr3_link0"
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (2, 500_000_000)
    p, o = pose.pose.position, pose.pose.orientation
    np.testing.assert_allclose([p.x, p.y, p.z, o.x, o.y, o.z, o.w], model.tcp_pose(q), atol=1e-12)
    lin, ang = tw.twist.linear, tw.twist.angular
    np.testing.assert_allclose(
        [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z], model.tcp_twist(q, dq), atol=1e-12
    )


def test_joints_are_matched_by_name(node):
    rng = np.random.default_rng(0)
    q, dq = Q_HOME + rng.normal(scale=0.1, size=7), rng.normal(scale=0.1, size=7)
    node._on_joint_state(joint_state(q, dq))
    ordered = node._cmd_pub.data[-1]
    node.controller.reset()
    node.hold_pose = None
    perm = [6, 2, 0, 5, 1, 3, 4]
    names = [JOINT_NAMES[i] for i in perm] + ["fr3_finger_joint1"]
    node._on_joint_state(joint_state(np.r_[q[perm], 0.04], np.r_[dq[perm], 0.0], names=names))
    np.testing.assert_allclose(node._cmd_pub.data[-1], ordered, atol=1e-12)


def test_bad_joint_states_get_gravity_compensation(node, model):
    node._on_joint_state(joint_state(Q_HOME))
    q = Q_HOME.copy()
    q[2] = np.nan
    node._on_joint_state(joint_state(q))
    short = joint_state(Q_HOME)
    short.velocity = []
    node._on_joint_state(short)
    node._on_joint_state(joint_state(Q_HOME[:6], names=JOINT_NAMES[:6]))
    assert len(node._cmd_pub.data) == 4  # every state answered, exactly once
    for tau in node._cmd_pub.data[1:]:
        assert np.all(np.isfinite(tau))
        np.testing.assert_allclose(tau, model.gravity(Q_HOME), atol=1e-9)
    assert node.counts["fallbacks"] == 3


def test_non_finite_torque_is_never_published(node, model, monkeypatch):
    def broken(*args, **kwargs):
        raise FloatingPointError("boom")

    node._on_joint_state(joint_state(Q_HOME))
    # the fused tick refusing (as on a non-finite torque) hands the tick to the separate calls
    monkeypatch.setattr(node.controller, "step_fused", lambda *a, **k: None)
    monkeypatch.setattr(node.controller, "step_unchecked", broken)
    q = Q_HOME + 0.05
    node._on_joint_state(joint_state(q))
    np.testing.assert_allclose(node._cmd_pub.data[-1], model.gravity(q), atol=1e-9)
    monkeypatch.setattr(
        node.controller,
        "step_unchecked",
        lambda *a: type(
            "C",
            (),
            {
                "torque": np.full(7, np.nan),
                "saturated": 0,
                "rate_limited": 0,
                "velocity_limited": 0,
            },
        )(),
    )
    node._on_joint_state(joint_state(q))
    assert np.all(np.isfinite(node._cmd_pub.data[-1]))
    assert node.counts["fallbacks"] == 2
    assert node.status_values()["fallbacks"] == "2"


def test_twists_are_checked_clipped_and_used(node):
    node._on_twist(twist(v=(np.nan, 0.0, 0.0)))
    node._on_twist(twist(v=(0.1, 0.0, 0.0), frame="world"))
    assert node.counts["rejected_twists"] == 2 and node._twist_ns is None
    node._on_twist(twist(v=(3.0, 0.0, 0.0), w=(0.0, 0.0, 10.0)))
    assert node.counts["clipped_twists"] == 1
    np.testing.assert_allclose(node._twist, [1.0, 0, 0, 0, 0, 2.5])  # max_linear/angular_speed
    node._on_twist(twist(v=(0.05, 0.0, 0.0), frame=""))  # empty frame = base frame
    node._on_joint_state(joint_state(Q_HOME))
    assert node.mode == "active"
    assert node.counts["twists"] == 2


def _wait_past_watchdog(node, since_ns: int) -> None:
    """Until the node clock is more than ``watchdog_timeout`` past ``since_ns``."""
    timeout_ns = int(node.get_parameter("watchdog_timeout").value * 1e9)
    assert wait_until(lambda: node.get_clock().now().nanoseconds - since_ns > timeout_ns, 5.0)


def test_watchdog_holds_then_resumes(node):
    node._on_twist(twist(v=(0.05, 0.0, 0.0)))
    t_twist = node.get_clock().now().nanoseconds  # (the node stamped the twist before this)
    node._on_joint_state(joint_state(Q_HOME))
    assert node.mode == "active" and node.hold_pose is None
    _wait_past_watchdog(node, t_twist)  # watchdog_timeout = 0.05 s of the (wall) node clock
    q = Q_HOME + 0.01
    node._on_joint_state(joint_state(q))
    assert node.mode == "hold" and node.counts["watchdog_trips"] == 1
    latched = node.hold_pose.copy()
    node._on_joint_state(joint_state(q + 0.01))
    np.testing.assert_array_equal(node.hold_pose, latched)  # latched once, not re-latched
    values = node.status_values()
    assert values["watchdog"] == "hold" and float(values["hold_error_m"]) > 0.0
    node._on_twist(twist(v=(0.05, 0.0, 0.0)))
    node._on_joint_state(joint_state(q))
    assert node.mode == "active" and node.hold_pose is None


def _controller_inputs(model, q, dq) -> dict:
    t = model.terms(q, dq)
    return dict(
        q=q,
        dq=dq,
        position=t.tcp_position,
        quaternion=t.tcp_quaternion,
        jacobian=t.jacobian,
        mass_inverse=t.mass_inverse,
        nonlinear=t.nonlinear,
        gravity=t.gravity,
    )


def test_watchdog_hold_commands_the_hold_law_not_the_stale_twist(node, model):
    # no rate limit (1e6 N m/s): the torque of one tick is the control law's alone
    assert node.set_parameters([Parameter("torque_rate_limit", value=1e6)])[0].successful
    gains = node.controller.gains
    stale = np.array([0.05, -0.03, 0.02, 0.0, 0.0, 0.3])  # within the speed limits
    rng = np.random.default_rng(12)
    q0 = Q_HOME + rng.normal(scale=0.05, size=7)
    node._on_twist(twist(v=stale[:3], w=stale[3:]))
    t_twist = node.get_clock().now().nanoseconds
    node._on_joint_state(joint_state(q0))
    assert node.mode == "active"
    # tracking: the twist is used
    active = PassiveDsImpedance(gains).step(
        **_controller_inputs(model, q0, np.zeros(7)), desired_twist=stale
    )
    np.testing.assert_allclose(node._cmd_pub.data[-1], active.torque, rtol=0, atol=1e-9)

    _wait_past_watchdog(node, t_twist)
    q, dq = q0 + rng.normal(scale=0.01, size=7), rng.normal(scale=0.05, size=7)
    node._on_joint_state(joint_state(q, dq))
    assert node.mode == "hold"
    latched = node.hold_pose.copy()
    np.testing.assert_allclose(latched, model.tcp_pose(q), atol=1e-12)  # latched at the trip
    inputs = _controller_inputs(model, q, dq)
    hold = PassiveDsImpedance(gains).step(**inputs, desired_twist=np.zeros(6), hold_pose=latched)
    np.testing.assert_allclose(node._cmd_pub.data[-1], hold.torque, rtol=0, atol=1e-9)
    # at the latched pose the hold wrench is the brake alone: -hold_damping v, -k_w w
    v = inputs["jacobian"] @ dq
    np.testing.assert_allclose(
        hold.wrench, np.r_[-gains.hold_damping * v[:3], -gains.angular_damping * v[3:]], atol=1e-9
    )
    # ... which is far from what the stale twist would command
    kept = PassiveDsImpedance(gains).step(**inputs, desired_twist=stale, hold_pose=latched)
    assert np.max(np.abs(node._cmd_pub.data[-1] - kept.torque)) > 1.0  # [N m]

    # displaced while holding: the spring pulls back to the latched pose, still no twist
    q2, dq2 = q + rng.normal(scale=0.02, size=7), np.zeros(7)
    node._on_joint_state(joint_state(q2, dq2))
    assert node.mode == "hold"
    np.testing.assert_array_equal(node.hold_pose, latched)
    inputs2 = _controller_inputs(model, q2, dq2)
    hold2 = PassiveDsImpedance(gains).step(**inputs2, desired_twist=np.zeros(6), hold_pose=latched)
    np.testing.assert_allclose(node._cmd_pub.data[-1], hold2.torque, rtol=0, atol=1e-9)
    x_err = latched[:3] - inputs2["position"]
    assert 0.0 < np.linalg.norm(x_err) < gains.hold_max_error
    np.testing.assert_allclose(hold2.wrench[:3], gains.hold_linear_stiffness * x_err, atol=1e-9)


def test_no_tracking_before_the_first_sim_clock(model):
    # use_sim_time without /clock: the node clock reads 0, a twist's age is unknown -> hold
    ctx = Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    n = make_controller_node_class()(
        context=ctx, parameter_overrides=[Parameter("use_sim_time", value=True)]
    )
    n._cmd_pub = _Capture()
    try:
        assert n.get_clock().now().nanoseconds == 0
        n._on_twist(twist(v=(0.05, 0.0, 0.0)))
        assert n.counts["twists"] == 1
        n._on_joint_state(joint_state(Q_HOME))
        assert n.mode == "waiting"
        np.testing.assert_allclose(n._cmd_pub.data[-1], model.gravity(Q_HOME), atol=1e-9)
    finally:
        n.destroy_node()
        rclpy.shutdown(context=ctx)


def test_status_message_reports_the_watchdog_and_limits(node):
    node._on_joint_state(joint_state(Q_HOME))
    (st,) = node._status_report()  # what the steady-clock status timer publishes (a record)
    assert st.name == "controller" and st.hardware_id == "fr3"
    keys = {key for key, _ in st.values}
    assert {
        "watchdog",
        "tick_time_us_p50",
        "tick_time_us_p99",
        "limit_hits",
        "fallbacks",
        "rejected_twists",
        "watchdog_trips",
        "max_torque_ratio",
    } <= keys


# ---------------------------------------------------------------------------- over DDS
@pytest.mark.ros
@pytest.mark.timeout(120)
def test_process_answers_every_state_once_on_remapped_topics(model):
    dom = unique_domain_id()
    remaps = {"joint_states": "/robot/joint_states", "effort_controller/commands": "/robot/torque"}
    with (
        NodeProcess(
            "emp_ros.controller_node", domain_id=dom, remaps=remaps, params={"status_period": 0.01}
        ) as proc,
        TestClient(dom) as c,
    ):
        answers = c.subscribe("/robot/torque", Float64MultiArray, command_qos(10))
        poses = c.subscribe("/ee_pose", PoseStamped, sensor_qos(10))
        pub = c.publisher("/robot/joint_states", JointState, command_qos(10))
        assert c.wait_for_matched("/robot/joint_states", timeout=20.0), proc.log_tail()
        assert c.wait_for_matched("/robot/torque", timeout=20.0), proc.log_tail()
        rng = np.random.default_rng(1)
        n = 200

        def tag(m) -> int:
            return m.layout.dim[0].size * 10**9 + m.layout.dim[0].stride

        # State 0 is re-sent until answered (a best-effort reader may miss what is published
        # before it has matched the writer, as the simulator's start-up re-publish also handles).
        first = joint_state(Q_HOME, t_ns=1_000_000)

        def send_first() -> bool:
            pub.publish(first)
            return answers.count > 0

        assert wait_until(send_first, 20.0, period=0.3), proc.log_tail()
        for k in range(1, n):  # a hand-played lockstep simulator: next state only after the answer
            q = Q_HOME + rng.normal(scale=0.05, size=7)
            t_ns = (k + 1) * 1_000_000
            before = answers.count
            pub.publish(joint_state(q, t_ns=t_ns))
            got = answers.wait_for(lambda m, t=t_ns: tag(m) == t, timeout=10.0, after_count=before)
            assert got is not None, f"no answer to state {k}:\n{proc.log_tail()}"
            assert len(got.data) == 7 and np.all(np.isfinite(got.data))
            assert np.all(np.abs(got.data) <= TAU_MAX)
        time.sleep(0.2)  # let any duplicate arrive before counting
        tags = [tag(m) for m in answers.snapshot() if tag(m) != 1_000_000]
        assert sorted(tags) == [(k + 1) * 1_000_000 for k in range(1, n)], (
            "each state answered exactly once"
        )
        assert poses.wait_for(timeout=5.0) is not None
        last = poses.last
        stamp = last.header.stamp.sec * 10**9 + last.header.stamp.nanosec
        assert last.header.frame_id == "fr3_link0" and 0 < stamp <= n * 1_000_000
        proc.assert_running()


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_status_stays_on_its_period_and_parameters_are_served_during_a_long_burst():
    """The burst (joint states served without the executor) makes the status report when it
    falls due: with a 0.6 s burst and a 0.05 s status period, a steady state stream still
    gets ~20 reports per second (the executor's timer alone would fire about twice a
    second), and a parameter set is answered within about one burst."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import SetParameters

    dom = unique_domain_id()
    params = {"status_period": 0.05, "lockstep_burst_s": 0.6}
    with (
        NodeProcess("emp_ros.controller_node", domain_id=dom, params=params) as proc,
        TestClient(dom) as c,
    ):
        answers = c.subscribe("/effort_controller/commands", Float64MultiArray, command_qos(10))
        status = c.subscribe("/emp/status", DiagnosticArray)
        pub = c.publisher("/joint_states", JointState, command_qos(10))
        assert c.wait_for_matched("/joint_states", timeout=20.0), proc.log_tail()
        assert c.wait_for_matched("/effort_controller/commands", timeout=20.0), proc.log_tail()
        first = joint_state(Q_HOME, t_ns=1_000_000)

        def send_first() -> bool:
            pub.publish(first)
            return answers.count > 0

        assert wait_until(send_first, 20.0, period=0.3), proc.log_tail()
        cli = c.node.create_client(SetParameters, "/controller/set_parameters")
        assert cli.wait_for_service(timeout_sec=20.0)
        req = SetParameters.Request()
        req.parameters = [Parameter("max_linear_speed", value=0.5).to_parameter_msg()]

        k, n0, t0 = 1, status.count, time.monotonic()
        future, t_req, t_answered = None, None, None
        while time.monotonic() - t0 < 2.5:  # a hand-played lockstep simulator, ~0.5-1 kHz
            k += 1
            before = answers.count
            pub.publish(joint_state(Q_HOME, t_ns=k * 1_000_000))
            assert answers.wait_for_count(before + 1, timeout=10.0), proc.log_tail()
            if future is None and time.monotonic() - t0 > 0.8:
                t_req, future = time.monotonic(), cli.call_async(req)
            if future is not None and t_answered is None and future.done():
                t_answered = time.monotonic()
        elapsed = time.monotonic() - t0
        reports = status.count - n0
        assert k > 300, k  # the stream kept the node in its bursts
        assert reports / elapsed > 10.0, (reports, elapsed)  # ~20/s; ~2/s if only the timer ran
        assert t_answered is not None, "set_parameters not answered during the stream"
        assert future.result().results[0].successful
        # within about one burst (generous: a loaded 2-core machine), not starved
        assert t_answered - t_req < 0.6 + 2.0, t_answered - t_req
        proc.assert_running()


# ---------------------------------------------------------------------------- issue 14: descriptors
def test_every_parameter_has_a_descriptor(node):
    from rcl_interfaces.msg import ParameterType

    names = list(PARAMETERS)
    descriptors = node.describe_parameters(names)
    assert len(descriptors) == len(names)
    for name, d in zip(names, descriptors, strict=True):
        assert d.name == name
        assert len(d.description) > 10, name
        assert d.read_only == (name in READ_ONLY_PARAMETERS), name
        if d.type == ParameterType.PARAMETER_DOUBLE:
            assert "[" in d.description, f"{name}: no unit"
            assert len(d.floating_point_range) == 1, name
            rng = d.floating_point_range[0]
            assert rng.from_value <= PARAMETERS[name] <= rng.to_value, name
        elif d.type == ParameterType.PARAMETER_INTEGER:
            assert len(d.integer_range) == 1, name
        elif d.type == ParameterType.PARAMETER_DOUBLE_ARRAY:
            assert "[" in d.description, f"{name}: no unit"
    for name in ("urdf_path", "joint_names", "gravity_compensation", "joint_states_reliability"):
        assert name in READ_ONLY_PARAMETERS


def test_updates_are_applied_or_refused_with_a_reason(node):
    before = node.controller.gains
    for param in (
        Parameter("torque_rate_limit", value=2e6),  # above the descriptor's range
        Parameter("angular_damping", value=0.0),  # below it
        Parameter("publish_divider", value=0),
        Parameter("gravity_compensation", value=False),  # read-only after start
        Parameter("joint_velocity_limits", value=[9.0] * 7),  # above FR3 dq_max
    ):
        r = node.set_parameters([param])[0]
        assert not r.successful and r.reason, param.name
        assert node.controller.gains is before, param.name
    assert node.get_parameter("torque_rate_limit").value == PARAMETERS["torque_rate_limit"]
    ok = node.set_parameters(
        [
            Parameter("joint_velocity_margin", value=0.3),
            Parameter("max_linear_speed", value=0.5),
            Parameter("publish_divider", value=2),
        ]
    )[0]
    assert ok.successful
    assert node.controller.gains.joint_velocity_margin == 0.3
    assert node._max_v == 0.5 and node._divider == 2


def test_help_prints_the_parameters_without_starting_a_node(capsys):
    from emp_ros.controller_node import main

    assert main(["emp-controller", "--help"]) == 0
    out = capsys.readouterr().out
    for name in PARAMETERS:
        assert name in out


# ---------------------------------------------------------------------------- issue 14: real FR3
def test_franka_ros2_profile_loads_and_commands_without_gravity(model):
    """config/fr3_franka_ros2.yaml through rcl's --params-file: libfranka adds gravity, so an
    idle arm at rest is commanded ~0 (the simulator profile commands g)."""
    profile = REPO / "config" / "fr3_franka_ros2.yaml"
    doc = yaml.safe_load(profile.read_text())["/**"]["ros__parameters"]
    assert set(doc) <= set(PARAMETERS)
    validate_parameters(doc)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=unique_domain_id())
    n = make_controller_node_class()(
        context=ctx,
        cli_args=[
            "--ros-args",
            "--params-file",
            str(REPO / "config" / "controller.yaml"),
            "--params-file",
            str(profile),
        ],
    )
    n._cmd_pub = _Capture()
    try:
        for name, value in doc.items():
            got = n.get_parameter(name).value
            assert (list(got) if isinstance(value, list) else got) == value, name
        gains = n.controller.gains
        assert gains.gravity_compensation is False
        assert gains.torque_rate_limit == 500.0
        np.testing.assert_array_equal(gains.joint_velocity_limits, DQ_MAX)
        n._on_joint_state(joint_state(Q_HOME))
        tau = n._cmd_pub.data[-1]
        assert np.max(np.abs(tau)) < 1e-6  # hold at the latched pose, at rest: no torque at all
        assert np.max(np.abs(model.gravity(Q_HOME))) > 10.0  # ... where gravity is not small
        # a displaced, moving arm: commands change by at most rate x period per joint state
        rng = np.random.default_rng(14)
        prev = tau
        for _ in range(50):
            q = Q_HOME + rng.normal(scale=0.05, size=7)
            n._on_joint_state(joint_state(q, rng.normal(scale=0.5, size=7)))
            cmd = n._cmd_pub.data[-1]
            assert np.max(np.abs(cmd - prev)) <= 500.0 * 0.001 + 1e-12
            assert np.all(np.abs(cmd) <= np.array(doc["torque_limits"]) + 1e-12)
            prev = cmd
    finally:
        n.destroy_node()
        rclpy.shutdown(context=ctx)

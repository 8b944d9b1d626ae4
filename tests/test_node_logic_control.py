"""Unit tests of the controller and policy nodes' ROS-free decision logic.

What is pinned (the rules ``emp_ros.controller_node`` and ``emp_ros.policy_node`` rely on):

* :mod:`emp_core.control.torque_loop` -- the parameter rules of :func:`validate_values` /
  :func:`gains_from_values` (each error names its parameter), :class:`JointOrder` (reordering,
  extra / missing joints, short or non-finite states), :func:`guard_twist` (frame, non-finite,
  clipping with the direction kept, in place), the :class:`HoldWatchdog` state machine and its
  latched pose, :func:`controller_health` (level precedence, boundaries) and the
  :class:`TickTimes` ring buffer.
* :mod:`emp_core.control.policy_serving` -- :func:`saturate_twist`, :class:`TickGaps` (late
  ticks, wall gaps, recent percentiles), :class:`PolicyHealth` (levels, worst first, counts
  reported once) and :func:`poses_moved` (thresholds).
* :mod:`emp_core.control.obstacle_tracking` -- :func:`parse_obstacles` (forms, tracked entries,
  margins, clear errors) and :class:`ObstacleSet` (activation, the filtered velocity, expiry).

The controller parameter defaults are the node's own (``emp_ros.controller_node.PARAMETERS``;
importing the node module needs rclpy, which the project's test environment has).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from emp_core.control.impedance import ImpedanceGains
from emp_core.control.obstacle_tracking import ObstacleSet, parse_obstacles
from emp_core.control.obstacles import EllipsoidObstacle, SphereObstacle
from emp_core.control.policy_serving import (
    PolicyHealth,
    ProgressMonitor,
    TickGaps,
    poses_moved,
    saturate_twist,
)
from emp_core.control.status import ERROR, OK, WARN
from emp_core.control.torque_loop import (
    NON_NEGATIVE_PARAMETERS,
    POSITIVE_PARAMETERS,
    HoldWatchdog,
    JointOrder,
    TickTimes,
    controller_health,
    gains_from_values,
    guard_twist,
    validate_values,
)
from emp_core.exceptions import InvalidInputError
from emp_core.robot.fr3 import BASE_FRAME, DQ_MAX, TAU_MAX
from emp_ros.controller_node import PARAMETERS

ARM = [f"fr3_joint{i}" for i in range(1, 8)]

#: The controller node's parameter defaults (its ``SPECS``).
DEFAULTS = PARAMETERS


def _with(**changes):
    return {**DEFAULTS, **changes}


# ---------------------------------------------------------------- parameters


def test_defaults_validate_and_give_the_gains():
    validate_values(DEFAULTS)
    g = gains_from_values(DEFAULTS)
    assert isinstance(g, ImpedanceGains)
    np.testing.assert_array_equal(g.torque_limits, TAU_MAX)
    np.testing.assert_array_equal(g.linear_damping, [100.0, 100.0, 100.0])
    assert g.gravity_compensation is True
    assert g.projector == "dynamic"


def test_every_checked_parameter_has_a_default():
    assert set(POSITIVE_PARAMETERS) <= set(DEFAULTS)
    assert set(NON_NEGATIVE_PARAMETERS) <= set(DEFAULTS)
    assert not set(POSITIVE_PARAMETERS) & set(NON_NEGATIVE_PARAMETERS)


@pytest.mark.parametrize("name", POSITIVE_PARAMETERS)
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_positive_parameters_reject_zero_negative_and_non_finite(name, bad):
    with pytest.raises(InvalidInputError, match=f"^{name}: expected > 0"):
        validate_values(_with(**{name: bad}))


@pytest.mark.parametrize("name", NON_NEGATIVE_PARAMETERS)
def test_non_negative_parameters_accept_zero_and_reject_negative(name):
    validate_values(_with(**{name: 0.0}))
    with pytest.raises(InvalidInputError, match=f"^{name}: expected >= 0"):
        validate_values(_with(**{name: -1e-9}))
    with pytest.raises(InvalidInputError, match=f"^{name}:"):
        validate_values(_with(**{name: math.nan}))


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"publish_divider": 0}, "^publish_divider"),
        ({"finger_position": 0.041}, "^finger_position"),
        ({"finger_position": -0.001}, "^finger_position"),
        ({"finger_position": math.nan}, "^finger_position"),
        ({"joint_names": ARM[:6]}, "^joint_names: expected 7 distinct"),
        ({"joint_names": ARM[:6] + [ARM[0]]}, "^joint_names: expected 7 distinct"),
        ({"joint_states_reliability": "volatile"}, "^joint_states_reliability"),
        ({"base_frame": ""}, "^base_frame"),
        ({"nullspace_posture": [0.0] * 6}, "^nullspace_posture"),
    ],
)
def test_validate_values_rejects_with_the_parameter_named(changes, match):
    with pytest.raises(InvalidInputError, match=match):
        validate_values(_with(**changes))


def test_validate_values_accepts_the_boundaries():
    validate_values(_with(finger_position=0.0, publish_divider=1))
    validate_values(_with(finger_position=0.04, joint_states_reliability="best_effort"))


@pytest.mark.parametrize(
    "tl",
    [
        [float(v) for v in TAU_MAX[:6]],  # 6 values
        [float(v) + 0.01 if i == 4 else float(v) for i, v in enumerate(TAU_MAX)],  # > TAU_MAX
        [0.0] + [float(v) for v in TAU_MAX[1:]],  # zero
        [-1.0] + [float(v) for v in TAU_MAX[1:]],  # negative
    ],
    ids=["short", "above-tau-max", "zero", "negative"],
)
def test_torque_limits_outside_the_fr3_range_raise(tl):
    with pytest.raises(InvalidInputError, match="^torque_limits"):
        gains_from_values(_with(torque_limits=tl))


def test_torque_limits_nan_raise():
    tl = [math.nan] + [float(v) for v in TAU_MAX[1:]]
    with pytest.raises(InvalidInputError, match="torque_limits"):
        gains_from_values(_with(torque_limits=tl))


def test_torque_limits_below_tau_max_are_used():
    tl = [10.0] * 4 + [2.0] * 3
    np.testing.assert_array_equal(gains_from_values(_with(torque_limits=tl)).torque_limits, tl)


def test_linear_damping_shape_and_sign():
    with pytest.raises(InvalidInputError, match="^linear_damping: expected 3 values"):
        gains_from_values(_with(linear_damping=[100.0, 100.0]))
    with pytest.raises(InvalidInputError, match="^invalid controller gains: .*linear_damping"):
        gains_from_values(_with(linear_damping=[100.0, 0.0, 100.0]))


def test_joint_velocity_limits_above_dq_max_or_non_finite_raise():
    dq = [float(v) for v in DQ_MAX]
    dq[4] += 0.01
    with pytest.raises(InvalidInputError, match="^joint_velocity_limits"):
        gains_from_values(_with(joint_velocity_limits=dq))
    dq = [float(v) for v in DQ_MAX]
    dq[0] = math.inf
    with pytest.raises(InvalidInputError, match="^joint_velocity_limits"):
        gains_from_values(_with(joint_velocity_limits=dq))
    with pytest.raises(InvalidInputError, match="^joint_velocity_limits"):
        gains_from_values(_with(joint_velocity_limits=dq[:6]))


def test_joint_velocity_limits_must_exceed_the_margin():
    # documented range: (joint_velocity_margin, DQ_MAX]
    with pytest.raises(InvalidInputError):
        gains_from_values(_with(joint_velocity_limits=[0.5] * 7, joint_velocity_margin=0.5))


@pytest.mark.parametrize("value", ["true", 1, None])
def test_gravity_compensation_must_be_a_bool(value):
    with pytest.raises(InvalidInputError, match="^gravity_compensation"):
        gains_from_values(_with(gravity_compensation=value))


def test_gains_errors_are_prefixed_and_chained():
    with pytest.raises(InvalidInputError, match="^invalid controller gains: ") as info:
        gains_from_values(_with(nullspace_projector="svd"))
    assert isinstance(info.value.__cause__, InvalidInputError)


def test_validate_values_checks_the_gains_too():
    with pytest.raises(InvalidInputError, match="invalid controller gains"):
        validate_values(_with(nullspace_projector="svd"))


# ---------------------------------------------------------------- JointOrder


def _state(names, values):
    pos = np.asarray(values, dtype=float)
    return tuple(names), pos, pos * 10.0


def test_joint_order_unnamed_state_is_taken_in_controller_order():
    jo = JointOrder(ARM)
    q, dq = jo.select((), np.arange(7.0), np.arange(7.0) * 2)
    np.testing.assert_array_equal(q, np.arange(7.0))
    np.testing.assert_array_equal(dq, np.arange(7.0) * 2)


def test_joint_order_reorders_named_joints_and_skips_extra_ones():
    jo = JointOrder(ARM)
    names = ["fr3_finger_joint1"] + ARM[::-1] + ["fr3_finger_joint2"]
    values = [0.04] + [float(i) for i in range(7, 0, -1)] + [0.04]
    q, dq = jo.select(*_state(names, values))
    np.testing.assert_array_equal(q, np.arange(1.0, 8.0))
    np.testing.assert_array_equal(dq, np.arange(1.0, 8.0) * 10)


def test_joint_order_missing_joints_give_none_and_are_reported_once():
    missing = []
    jo = JointOrder(ARM, on_missing=missing.append)
    names = tuple(ARM[:5] + ["other"])
    assert jo.select(names, np.zeros(6), np.zeros(6)) is None
    assert jo.select(names, np.zeros(6), np.zeros(6)) is None
    assert missing == [[ARM[5], ARM[6]]]  # once per change of the names, not per state


def test_joint_order_length_must_match_the_names():
    jo = JointOrder(ARM)
    assert jo.select((), np.zeros(6), np.zeros(7)) is None
    assert jo.select((), np.zeros(7), np.zeros(8)) is None
    names = tuple(ARM + ["fr3_finger_joint1"])
    assert jo.select(names, np.zeros(7), np.zeros(7)) is None  # 8 names, 7 values
    assert jo.select(names, np.zeros(8), np.zeros(8)) is not None


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", ["pos", "vel"])
def test_joint_order_refuses_non_finite_states(bad, where):
    jo = JointOrder(ARM)
    pos, vel = np.zeros(7), np.zeros(7)
    (pos if where == "pos" else vel)[6] = bad
    assert jo.select((), pos, vel) is None


def test_joint_order_non_finite_extra_joint_is_ignored():
    jo = JointOrder(ARM)
    names = tuple(ARM + ["fr3_finger_joint1"])
    pos = np.append(np.ones(7), math.nan)
    q, _ = jo.select(names, pos, np.zeros(8))
    np.testing.assert_array_equal(q, np.ones(7))


def test_joint_order_follows_a_change_of_the_names():
    jo = JointOrder(ARM)
    q, _ = jo.select(tuple(ARM), np.arange(7.0), np.zeros(7))
    np.testing.assert_array_equal(q, np.arange(7.0))
    q, _ = jo.select(tuple(ARM[::-1]), np.arange(7.0), np.zeros(7))
    np.testing.assert_array_equal(q, np.arange(7.0)[::-1])
    # an equal but different tuple object is not a change
    q, _ = jo.select(tuple(list(ARM[::-1])), np.arange(7.0), np.zeros(7))
    np.testing.assert_array_equal(q, np.arange(7.0)[::-1])



def test_joint_order_identity_names_are_the_names_mapped_one_to_one():
    """identity_names: the node's shortcut around select (the state itself) is taken for
    exactly the names select maps 1:1 in controller order, 7 of them."""
    jo = JointOrder(ARM)
    assert jo.identity_names is None
    names = tuple(ARM)
    jo.select(names, np.arange(7.0), np.zeros(7))
    assert jo.identity_names is names
    jo.select(tuple(ARM[::-1]), np.arange(7.0), np.zeros(7))
    assert jo.identity_names is None
    jo.select(tuple(ARM + ["fr3_finger_joint1"]), np.zeros(8), np.zeros(8))
    assert jo.identity_names is None
    jo.select((), np.zeros(7), np.zeros(7))
    assert jo.identity_names == ()

# ---------------------------------------------------------------- guard_twist


def test_guard_twist_refuses_another_frame_untouched():
    tw = np.array([5.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert guard_twist(tw, "world", BASE_FRAME, 1.0, 2.5) == "frame"
    assert tw[0] == 5.0


def test_guard_twist_empty_frame_is_the_base_frame():
    tw = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.1])
    assert guard_twist(tw, "", BASE_FRAME, 1.0, 2.5) == "ok"
    assert guard_twist(tw, BASE_FRAME, BASE_FRAME, 1.0, 2.5) == "ok"


@pytest.mark.parametrize("i", [0, 5])
def test_guard_twist_refuses_non_finite(i):
    tw = np.zeros(6)
    tw[i] = math.nan
    assert guard_twist(tw, "", BASE_FRAME, 1.0, 2.5) == "non-finite"


def test_guard_twist_frame_is_checked_before_finiteness():
    tw = np.full(6, math.nan)
    assert guard_twist(tw, "world", BASE_FRAME, 1.0, 2.5) == "frame"


def test_guard_twist_clips_linear_part_in_place_keeping_direction():
    tw = np.array([3.0, 4.0, 0.0, 0.1, 0.2, 0.3])
    assert guard_twist(tw, "", BASE_FRAME, 1.0, 2.5) == "clipped"
    np.testing.assert_allclose(tw[:3], [0.6, 0.8, 0.0])
    np.testing.assert_array_equal(tw[3:], [0.1, 0.2, 0.3])  # within its limit: untouched


def test_guard_twist_clips_angular_part_only():
    tw = np.array([0.1, 0.0, 0.0, 0.0, 0.0, -5.0])
    assert guard_twist(tw, "", BASE_FRAME, 1.0, 2.5) == "clipped"
    np.testing.assert_allclose(tw, [0.1, 0.0, 0.0, 0.0, 0.0, -2.5])


def test_guard_twist_at_the_limit_is_ok():
    tw = np.array([1.0, 0.0, 0.0, 0.0, 2.5, 0.0])
    assert guard_twist(tw, "", BASE_FRAME, 1.0, 2.5) == "ok"
    np.testing.assert_array_equal(tw, [1.0, 0.0, 0.0, 0.0, 2.5, 0.0])


# ---------------------------------------------------------------- HoldWatchdog


def test_hold_watchdog_waits_until_the_first_fresh_twist():
    wd = HoldWatchdog()
    assert (wd.mode, wd.hold_pose) == ("waiting", None)
    assert wd.update(False) is None
    assert wd.mode == "waiting"
    assert wd.update(True) == "resumed"
    assert wd.mode == "active"
    assert wd.update(True) is None


def test_hold_watchdog_trips_once_and_resumes():
    wd = HoldWatchdog()
    wd.update(True)
    assert wd.update(False) == "tripped"
    assert wd.mode == "hold"
    assert wd.update(False) is None
    assert wd.update(True) == "resumed"
    assert (wd.mode, wd.hold_pose) == ("active", None)


def test_hold_watchdog_latches_a_copy_of_the_first_pose():
    wd = HoldWatchdog()
    wd.update(True)
    wd.update(False)
    pose = np.array([0.3, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0])
    held = wd.latch(pose)
    pose[0] = 9.0  # the caller reuses its buffer
    assert held[0] == 0.3
    later = wd.latch(np.array([0.4, 0.1, 0.5, 0.0, 0.0, 0.0, 1.0]))
    np.testing.assert_array_equal(later, [0.3, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0])


def test_hold_watchdog_latches_a_new_pose_after_each_trip():
    wd = HoldWatchdog()
    first = wd.latch(np.full(7, 1.0))  # waiting: holds the start pose
    wd.update(True)
    assert wd.hold_pose is None
    wd.update(False)
    second = wd.latch(np.full(7, 2.0))
    assert first[0] == 1.0 and second[0] == 2.0


# ---------------------------------------------------------------- controller_health


def test_health_waiting_for_joint_states():
    assert controller_health(None, 0.5, False, "active", 0) == (
        WARN,
        "waiting for joint_states",
    )


def test_health_joint_state_timeout_is_error_whatever_the_mode():
    level, msg = controller_health(0.51, 0.5, True, "active", 3)
    assert level == ERROR
    assert msg.startswith("no joint_states for 0.51 s")
    assert msg.endswith("last mode active")
    assert "late" not in msg


def test_health_timeout_boundary_is_not_an_error():
    assert controller_health(0.5, 0.5, False, "active", 0)[0] == OK


def test_health_fallback_is_error():
    level, msg = controller_health(0.0, 0.5, True, "active", 0)
    assert level == ERROR and "gravity compensation sent" in msg


@pytest.mark.parametrize(
    ("mode", "level", "text"),
    [
        ("active", OK, "tracking the desired twist"),
        ("hold", WARN, "watchdog: no desired twist, holding pose"),
        ("waiting", WARN, "waiting for a desired twist (holding pose)"),
    ],
)
def test_health_by_mode(mode, level, text):
    assert controller_health(0.01, 0.5, False, mode, 0) == (level, text)


def test_health_late_states_turn_ok_into_warn():
    level, msg = controller_health(0.01, 0.5, False, "active", 2)
    assert level == WARN
    assert msg == "tracking the desired twist; 2 joint state(s) late (gap over 2 control periods)"


def test_health_late_states_do_not_change_a_warn():
    assert controller_health(0.01, 0.5, False, "hold", 2) == (
        WARN,
        "watchdog: no desired twist, holding pose",
    )


# ---------------------------------------------------------------- TickTimes


def test_tick_times_empty_is_nan():
    assert all(math.isnan(x) for x in TickTimes().percentiles_us())


def test_tick_times_percentiles_in_us():
    tt = TickTimes(size=100)
    for i in range(1, 101):
        tt.add(i * 1e-6)
    p50, p99, mx = tt.percentiles_us()
    assert p50 == pytest.approx(50.5)
    assert p99 == pytest.approx(99.01)
    assert mx == pytest.approx(100.0)


def test_tick_times_ring_keeps_the_last_ticks():
    tt = TickTimes(size=4)
    for dt in (1.0, 1.0, 1.0, 1.0, 2e-6, 2e-6, 2e-6, 2e-6):
        tt.add(dt)
    assert tt.percentiles_us() == pytest.approx((2.0, 2.0, 2.0))
    assert tt.n == 8


def test_tick_times_percentiles_are_numpys_bit_for_bit():
    rng = np.random.default_rng(8)
    for size, n in ((2000, 2000), (2000, 3333), (7, 5), (1, 3)):
        tt = TickTimes(size=size, columns=3)
        rows = rng.lognormal(mean=-9.0, sigma=0.7, size=(n, 3))
        for r in rows:
            tt.add(*r)
        kept = rows[-min(n, size) :]
        for c in range(3):
            p50, p99 = np.percentile(kept[:, c], [50.0, 99.0])
            assert tt.percentiles_us(c) == (
                float(p50 * 1e6), float(p99 * 1e6), float(kept[:, c].max() * 1e6)
            )


# ---------------------------------------------------------------- saturate_twist


def test_saturate_twist_below_limits_is_unchanged():
    v, w = np.array([0.1, 0.2, 0.0]), np.array([0.0, 0.0, 1.0])
    v2, w2, sat = saturate_twist(v, w, 1.0, 2.5)
    assert sat is False
    np.testing.assert_array_equal(v2, v)
    np.testing.assert_array_equal(w2, w)


def test_saturate_twist_scales_each_part_keeping_direction_without_touching_input():
    v, w = np.array([0.0, 3.0, 4.0]), np.array([6.0, 0.0, 8.0])
    v2, w2, sat = saturate_twist(v, w, 1.0, 2.0)
    assert sat is True
    np.testing.assert_allclose(v2, [0.0, 0.6, 0.8])
    np.testing.assert_allclose(w2, [1.2, 0.0, 1.6])
    np.testing.assert_array_equal(v, [0.0, 3.0, 4.0])  # a new array, the input is kept
    np.testing.assert_array_equal(w, [6.0, 0.0, 8.0])


def test_saturate_twist_one_part_only_and_boundary():
    v2, w2, sat = saturate_twist(np.array([2.0, 0.0, 0.0]), np.array([0.0, 2.5, 0.0]), 1.0, 2.5)
    assert sat is True
    np.testing.assert_allclose(v2, [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(w2, [0.0, 2.5, 0.0])
    _, _, sat = saturate_twist(np.array([1.0, 0.0, 0.0]), np.zeros(3), 1.0, 2.5)
    assert sat is False


# ---------------------------------------------------------------- TickGaps


def test_tick_gaps_first_tick_is_never_late():
    g = TickGaps(0.01)
    assert g.tick(100.0, 5.0) is False
    assert g.max_wall_gap == 0.0 and g.last_wall == 100.0


def test_tick_gaps_late_over_two_periods_of_the_timer_clock():
    g = TickGaps(0.01)
    g.tick(0.0, 0.0)
    assert g.tick(1.0, 0.02) is False  # exactly 2 periods: not late (wall gap irrelevant)
    assert g.tick(1.001, 0.0401) is True  # 2.01 periods
    assert g.max_wall_gap == pytest.approx(1.0)


def test_tick_gaps_recent_values():
    g = TickGaps(0.01, recent=3)
    assert g.recent_values() == {
        "control_gap_ms_p50": "",
        "control_gap_ms_p99": "",
        "control_gap_ms_max_recent": "",
    }
    g.tick(0.0, 0.0)
    assert g.recent_values()["control_gap_ms_p50"] == ""  # one tick: no gap yet
    for stamp in (0.1, 0.11, 0.12, 0.13):  # gaps 100, 10, 10, 10 ms; only 3 kept
        g.tick(stamp, stamp)
    vals = g.recent_values()
    assert vals == {
        "control_gap_ms_p50": "10.00",
        "control_gap_ms_p99": "10.00",
        "control_gap_ms_max_recent": "10.00",
    }
    assert g.max_wall_gap == pytest.approx(0.1)  # the wall maximum is since start


# ---------------------------------------------------------------- PolicyHealth


def _healthy(**changes):
    kw = dict(
        ee_age=0.01,
        ee_timeout_s=0.5,
        tick_age=0.01,
        consecutive_failures=0,
        last_error="",
        stale=[],
        late_ticks=0,
        rejections={},
    )
    kw.update(changes)
    return kw


@pytest.mark.parametrize(("failures", "stall"), [(0, 1.0), (3, 0.0), (3, -1.0), (3, math.nan)])
def test_policy_health_rejects_bad_settings(failures, stall):
    with pytest.raises(InvalidInputError):
        PolicyHealth(failures, stall)


def test_policy_health_ok_when_tracking():
    assert PolicyHealth(3, 1.0).assess(**_healthy()) == (OK, "tracking")


def test_policy_health_waiting_for_ee_pose_is_warn():
    level, msg = PolicyHealth(3, 1.0).assess(**_healthy(ee_age=None, tick_age=None))
    assert (level, msg) == (WARN, "waiting for /ee_pose")


def test_policy_health_ee_pose_timeout_and_stall_are_errors():
    h = PolicyHealth(3, 1.0)
    assert h.assess(**_healthy(ee_age=0.5))[0] == OK  # boundary
    level, msg = h.assess(**_healthy(ee_age=0.51))
    assert level == ERROR and msg.startswith("no /ee_pose for 0.51 s")
    assert h.assess(**_healthy(tick_age=1.0))[0] == OK
    level, msg = h.assess(**_healthy(tick_age=1.5))
    assert level == ERROR and "control loop stalled: no tick for 1.50 s" in msg


def test_policy_health_failed_adaptations():
    h = PolicyHealth(3, 1.0)
    level, msg = h.assess(**_healthy(consecutive_failures=2, last_error="LMI infeasible"))
    assert (level, msg) == (WARN, "last adaptation failed: LMI infeasible")
    level, msg = h.assess(**_healthy(consecutive_failures=3, last_error="LMI infeasible"))
    assert level == ERROR
    assert msg.startswith("3 adaptations failed in a row") and msg.endswith("LMI infeasible")


def test_policy_health_worst_first_in_order_found():
    h = PolicyHealth(3, 1.0)
    level, msg = h.assess(**_healthy(stale=["cube_a"], tick_age=2.0, ee_age=None))
    assert level == ERROR
    parts = msg.split("; ")
    assert parts[0].startswith("control loop stalled")
    assert parts[1] == "waiting for /ee_pose"  # WARNs after, in the order found
    assert parts[2].startswith("stale object poses: ['cube_a']")


def test_policy_health_counts_are_reported_once():
    h = PolicyHealth(3, 1.0)
    level, msg = h.assess(**_healthy(late_ticks=4, rejections={"frame": 2}))
    assert level == WARN
    assert "control loop late: 4 tick gap(s)" in msg
    assert "pose messages rejected since the last report: {'frame': 2}" in msg
    assert h.assess(**_healthy(late_ticks=4, rejections={"frame": 2})) == (OK, "tracking")
    level, msg = h.assess(**_healthy(late_ticks=5, rejections={"frame": 2, "non-finite": 1}))
    assert "control loop late: 1 tick gap(s)" in msg
    assert "{'non-finite': 1}" in msg
    # a reason missing from a later mapping keeps its last reported total
    assert h.assess(**_healthy(late_ticks=5, rejections={"non-finite": 1})) == (OK, "tracking")
    level, msg = h.assess(**_healthy(late_ticks=5, rejections={"frame": 3}))
    assert "{'frame': 1}" in msg


# ---------------------------------------------------------------- poses_moved


ID = [0.0, 0.0, 0.0, 1.0]


def _pose(x=0.0, angle_z=0.0):
    return np.array([x, 0.0, 0.0, 0.0, 0.0, math.sin(angle_z / 2), math.cos(angle_z / 2)])


def test_poses_moved_below_both_thresholds_is_false():
    prev = {"a": _pose(), "b": _pose()}
    now = {"a": _pose(x=0.004, angle_z=0.009), "b": _pose()}
    assert poses_moved(now, prev, ["a", "b"], 0.005, 0.01) is False


def test_poses_moved_translation_or_rotation_at_the_threshold_is_true():
    prev = {"a": _pose()}
    assert poses_moved({"a": _pose(x=0.005)}, prev, ["a"], 0.005, 0.01) is True
    assert poses_moved({"a": _pose(angle_z=0.02)}, prev, ["a"], 0.005, 0.01) is True


def _moved_reference(now, prev, names, dm, dr):
    """poses_moved's rule written with numpy's norm and quaternion angle (its old code)."""
    from emp_core.geometry.rotations import quaternion_distance

    return not all(
        np.linalg.norm(now[n][:3] - prev[n][:3]) < dm
        and quaternion_distance(now[n][3:], prev[n][3:]) < dr
        for n in names
    )


def test_poses_moved_decides_as_the_numpy_rule_near_and_at_the_thresholds():
    # the float path decides away from the thresholds, numpy's formulas within its guard band
    rng = np.random.default_rng(19)
    for _ in range(3000):
        dm, dr = rng.choice([0.0, 2e-4, 0.005]), rng.choice([0.0, 1e-3, 0.01])
        x0, ang0 = rng.uniform(-0.5, 0.5), rng.uniform(-3, 3)
        prev = {"a": _pose(x=x0, angle_z=ang0)}
        kind = int(rng.integers(0, 4))  # at, within rounding of, around, or at zero change
        step = (dm, dm * (1 + rng.choice([-1, 1]) * 1e-15), rng.uniform(0, 2 * dm + 1e-9), 0.0)
        turn = (dr, dr * (1 + rng.choice([-1, 1]) * 1e-12), rng.uniform(0, 2 * dr + 1e-9), 0.0)
        a = _pose(x=x0 + step[kind], angle_z=ang0 + turn[kind])
        now = {"a": a}
        assert poses_moved(now, prev, ["a"], dm, dr) == _moved_reference(now, prev, ["a"], dm, dr)
        same = {"a": prev["a"].copy()}  # the same pose again (a static object)
        assert poses_moved(same, prev, ["a"], dm, dr) == _moved_reference(same, prev, ["a"], dm, dr)


def test_poses_moved_quaternion_sign_does_not_count():
    prev = {"a": _pose()}
    flipped = _pose()
    flipped[3:] *= -1.0
    assert poses_moved({"a": flipped}, prev, ["a"], 0.005, 0.01) is False


def test_poses_moved_only_considers_the_named_objects():
    prev = {"a": _pose(), "b": _pose()}
    now = {"a": _pose(), "b": _pose(x=1.0)}
    assert poses_moved(now, prev, ["a"], 0.005, 0.01) is False
    assert poses_moved(now, prev, ["a", "b"], 0.005, 0.01) is True
    assert poses_moved(now, prev, [], 0.005, 0.01) is False


# ---------------------------------------------------------------- parse_obstacles


def test_parse_obstacles_empty_text():
    assert parse_obstacles("", 0.05) == []
    assert parse_obstacles("  \n", 0.05) == []


def test_parse_obstacles_fixed_sphere_and_default_margin():
    ((name, obs, tracked),) = parse_obstacles(
        "[{name: post, center: [0.5, 0, 0.2], radius: 0.1}]", 0.05
    )
    assert (name, tracked) == ("post", False)
    assert isinstance(obs, SphereObstacle)
    np.testing.assert_array_equal(obs.center, [0.5, 0.0, 0.2])
    assert (obs.radius, obs.margin) == (0.1, 0.05)


def test_parse_obstacles_json_tracked_and_unnamed():
    specs = parse_obstacles(
        '[{"radius": 0.1, "margin": 0.0}, {"center": [1, 0, 0], "radius": 0.2, "topic": true}]',
        0.05,
    )
    (n0, o0, t0), (n1, o1, t1) = specs
    assert (n0, t0) == ("obstacle0", True)  # no center: tracked, at the origin
    np.testing.assert_array_equal(o0.center, np.zeros(3))
    assert o0.margin == 0.0
    assert (n1, t1) == ("obstacle1", True)  # topic: true overrides the center
    assert o1.margin == 0.05


def test_parse_obstacles_mapping_form_and_ellipsoid():
    text = "box: {center: [0, 0, 1], axes: [0.1, 0.2, 0.3]}\nball: {radius: 0.05, topic: false}"
    specs = parse_obstacles(text, 0.02)
    assert [s[0] for s in specs] == ["box", "ball"]
    box, ball = specs[0][1], specs[1][1]
    assert isinstance(box, EllipsoidObstacle) and specs[0][2] is False
    np.testing.assert_array_equal(box.axes, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(box.orientation, ID)
    assert isinstance(ball, SphereObstacle) and ball.margin == 0.02
    assert specs[1][2] is False  # explicit topic: false without a center: fixed at the origin


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[{name: a, radius: 0.1", "not YAML/JSON"),
        ("42", "expected a list of obstacles"),
        ("[3]", "entry 0 is not a mapping"),
        ("[{name: post, center: [0, 0, 0]}]", r"entry 0 \('post'\): needs a radius"),
        ("[{radius: 0.1}, {name: neg, radius: -0.1}]", r"entry 1 \('neg'\)"),
        ("[{name: flat, axes: [0.1, 0.2]}]", r"entry 0 \('flat'\)"),
        ("[{name: s, radius: big}]", r"entry 0 \('s'\)"),
    ],
)
def test_parse_obstacles_errors_name_the_entry(text, match):
    with pytest.raises(ValueError, match=match):
        parse_obstacles(text, 0.05)


def test_parse_obstacles_mapping_with_a_non_mapping_spec_raises_value_error():
    with pytest.raises(ValueError, match="box"):
        parse_obstacles("box: 3", 0.05)


@pytest.mark.parametrize("margin", ["abc", "[1]"])
def test_parse_obstacles_bad_margin_names_the_entry(margin):
    with pytest.raises(ValueError, match=r"entry 0 \('s'\)"):
        parse_obstacles(f"[{{name: s, radius: 0.1, margin: {margin}}}]", 0.05)


# ---------------------------------------------------------------- ObstacleSet


SPECS_TEXT = (
    "[{name: wall, center: [1, 0, 0], radius: 0.1, margin: 0},"
    " {name: hand, radius: 0.05, margin: 0},"
    " {name: box, axes: [0.1, 0.2, 0.3], margin: 0}]"
)


def _set():
    return ObstacleSet(parse_obstacles(SPECS_TEXT, 0.0))


def test_obstacle_set_tracked_ones_are_inactive_until_their_first_pose():
    s = _set()
    assert len(s) == 3
    assert s.tracked_names == ["hand", "box"]
    assert len(s.active) == 1 and s.active[0] is s.entries["wall"].template
    s.update("hand", np.array([0.3, 0.0, 0.4, 0.0, 0.0, 0.0, 1.0]), 1.0)
    assert len(s.active) == 2
    np.testing.assert_array_equal(s.entries["hand"].obstacle.center, [0.3, 0.0, 0.4])
    np.testing.assert_array_equal(s.entries["hand"].velocity, np.zeros(3))  # one pose: no speed


def test_obstacle_set_velocity_is_low_pass_filtered():
    s = _set()
    p = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    s.update("hand", p, 0.0)
    p[0] = 0.1
    s.update("hand", p, 0.1)  # raw 1 m/s
    np.testing.assert_allclose(s.entries["hand"].velocity, [0.5, 0.0, 0.0])
    p[0] = 0.2
    s.update("hand", p, 0.2)
    np.testing.assert_allclose(s.entries["hand"].velocity, [0.75, 0.0, 0.0])
    np.testing.assert_allclose(s.entries["hand"].obstacle.velocity, [0.75, 0.0, 0.0])
    assert s.entries["hand"].stamp == 0.2


def test_obstacle_set_tiny_stamp_step_moves_but_keeps_the_velocity():
    s = _set()
    p = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    s.update("hand", p, 0.0)
    p[0] = 0.1
    s.update("hand", p, 0.1)
    p[0] = 0.5
    s.update("hand", p, 0.1 + 5e-5)  # < 1e-4 s: no velocity estimate (no division blow-up)
    np.testing.assert_allclose(s.entries["hand"].velocity, [0.5, 0.0, 0.0])
    np.testing.assert_array_equal(s.entries["hand"].obstacle.center, [0.5, 0.0, 0.0])


def test_obstacle_set_ellipsoid_takes_the_pose_orientation_and_keeps_its_axes():
    s = _set()
    q = [0.0, 0.0, math.sin(0.5), math.cos(0.5)]
    s.update("box", np.array([0.2, 0.1, 0.0, *q]), 1.0)
    box = s.entries["box"].obstacle
    assert isinstance(box, EllipsoidObstacle)
    np.testing.assert_allclose(box.orientation, q)
    np.testing.assert_array_equal(box.axes, [0.1, 0.2, 0.3])


def test_obstacle_set_expire_zeroes_the_velocity_of_a_lost_obstacle():
    s = _set()
    p = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    s.update("hand", p, 0.0)
    p[1] = 0.1
    s.update("hand", p, 0.1)
    assert s.expire(now=0.5, max_age=0.5) is False  # 0.4 s old
    assert s.expire(now=10.0, max_age=0.0) is False  # max_age <= 0: never
    assert s.expire(now=0.6001, max_age=0.5) is True
    e = s.entries["hand"]
    np.testing.assert_array_equal(e.velocity, np.zeros(3))
    np.testing.assert_array_equal(e.obstacle.velocity, np.zeros(3))
    np.testing.assert_array_equal(e.obstacle.center, [0.0, 0.1, 0.0])  # stays where last seen
    assert any(o is e.obstacle for o in s.active)  # the rebuilt active set uses it
    assert s.expire(now=20.0, max_age=0.5) is False  # already standing still


def test_obstacle_set_expire_keeps_an_ellipsoid_orientation():
    s = _set()
    q = np.array([0.0, 0.0, math.sin(0.5), math.cos(0.5)])
    s.update("box", np.array([0.0, 0.0, 0.0, *q]), 0.0)
    s.update("box", np.array([0.1, 0.0, 0.0, *q]), 0.1)
    assert s.expire(now=5.0, max_age=1.0) is True
    box = s.entries["box"].obstacle
    np.testing.assert_allclose(box.orientation, q)
    np.testing.assert_array_equal(box.velocity, np.zeros(3))


def test_obstacle_set_min_gamma():
    assert ObstacleSet([]).min_gamma(np.zeros(3)) is None
    s = _set()  # only the wall (r = 0.1 at x = 1) is active
    assert s.min_gamma(np.array([1.0, 0.0, 0.0])) == pytest.approx(0.0)
    assert s.min_gamma(np.array([1.1, 0.0, 0.0])) == pytest.approx(1.0)  # on the boundary
    assert s.min_gamma(np.array([1.2, 0.0, 0.0])) > 1.0
    s.update("hand", np.array([1.2, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]), 0.0)
    assert s.min_gamma(np.array([1.2, 0.0, 0.0])) == pytest.approx(0.0)  # the nearest counts


# ---------------------------------------------------------------------- ProgressMonitor

_GOAL = np.array([0.5, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0])


def _at(x: float) -> np.ndarray:
    """A TCP pose ``x`` [m] from the goal along y, with the goal's orientation."""
    return np.r_[0.5, x, 0.3, 1.0, 0.0, 0.0, 0.0]


def test_progress_monitor_reports_a_tcp_that_stops_short_of_its_goal():
    """The first live run's book trial 8: the hand stopped 27 cm short of an unreachable goal."""
    m = ProgressMonitor(5.0, (0.005, 0.035), (0.01, 0.087))
    for i, x in enumerate(np.linspace(0.6, 0.27, 11)):  # 1 s: getting closer
        m.update(0.1 * i, _at(x), _GOAL, 1, True)
        assert m.message == "" and m.stalled_s == 0.0
    for t in np.arange(1.2, 6.0, 0.2):  # then stuck (jitter below the 5 mm of progress)
        m.update(t, _at(0.27 + 0.002 * np.sin(7 * t)), _GOAL, 1, True)
    assert m.message == ""  # 4.8 s
    m.update(6.1, _at(0.27), _GOAL, 1, True)
    assert m.stalled_s == pytest.approx(5.1)
    assert m.message.startswith("no progress toward the goal for 5.1 s: the TCP is 27.0 cm")
    level, msg = PolicyHealth(3, 1.0).assess(**_healthy(stalled=m.message))
    assert level == WARN and msg == m.message
    m.update(6.3, _at(0.26), _GOAL, 1, True)  # 1 cm closer: progress
    assert m.message == "" and m.stalled_s == 0.0


@pytest.mark.parametrize("restart", ["segment", "not_driving", "at_goal", "clock_back", "no_pose"])
def test_progress_monitor_starts_again(restart):
    m = ProgressMonitor(1.0, (0.005, 0.035), (0.01, 0.087))
    for t in np.arange(0.0, 2.0, 0.1):
        m.update(t, _at(0.2), _GOAL, 0, True)
    assert m.message
    args = {"segment": (2.1, _at(0.2), _GOAL, 1, True),
            "not_driving": (2.1, _at(0.2), _GOAL, 0, False),
            "at_goal": (2.1, _at(0.005), _GOAL, 0, True),
            "clock_back": (0.5, _at(0.2), _GOAL, 0, True),
            "no_pose": (2.1, None, _GOAL, 0, True)}[restart]  # fmt: skip
    m.update(*args)
    assert m.message == ""
    assert m.stalled_s == (None if restart in ("not_driving", "no_pose") else 0.0)


def test_progress_monitor_counts_turning_toward_the_goal_as_progress():
    from emp_core.geometry.rotations import quat_multiply, quaternion_from_rotvec

    m = ProgressMonitor(1.0, (0.005, 0.035), (0.01, 0.087))
    for i, t in enumerate(np.arange(0.0, 3.0, 0.1)):  # the same distance, turning 3 deg / 0.1 s
        q = quat_multiply(quaternion_from_rotvec([0.0, 0.0, np.radians(90.0 - 3.0 * i)]), _GOAL[3:])
        m.update(t, np.r_[_at(0.2)[:3], q], _GOAL, 0, True)
        assert m.message == ""


@pytest.mark.parametrize(
    "args", [(0.0, (0.005, 0.03), (0.01, 0.1)), (1.0, (0.0, 0.03), (0.01, 0.1)),
             (1.0, (0.005, 0.03), (-1.0, 0.1)), (1.0, (math.nan, 0.03), (0.01, 0.1))]
)  # fmt: skip
def test_progress_monitor_rejects_bad_settings(args):
    with pytest.raises(InvalidInputError):
        ProgressMonitor(*args)

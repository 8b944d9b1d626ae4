"""Unit tests of the simulator node's ROS-free decision logic (:mod:`sim.node`).

What is pinned (the rules :mod:`sim.sim_node` relies on):

* :mod:`sim.node.commands` -- :class:`CommandGate` (lockstep exact matching, the realtime age
  window and its boundaries, future tags, the kept ages), :class:`BrakeWatch` (when a release
  or a new command timeout is reported), the gripper / wrench / set-pose input checks, and the
  node's torque path (gate -> ``FrankaSim.command_torque`` -> brake watch): a NaN or a
  wrong-length command brakes, a stale one changes nothing.
* :mod:`sim.node.timing` -- lockstep pacing, the lockstep watchdog, the realtime clock and the
  clock / ground-truth / camera schedules.
* :mod:`sim.node.status` -- the rate window, the report level and its problems, the values and
  the one-line message.
* :mod:`sim.node.config` -- :class:`SimNodeConfig` parameter checks and conversions.

No ROS: one PyBullet DIRECT :class:`sim.robot.FrankaSim` (module fixture) for the torque path
and the status values.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from emp_core.exceptions import InvalidInputError
from emp_core.robot.fr3 import BASE_FRAME, TCP_FRAME
from sim.node.commands import (
    AGES_KEPT,
    BrakeWatch,
    CommandGate,
    gripper_width_command,
    set_pose_in_base,
    wrench_in_base,
)
from sim.node.config import (
    DESCRIPTIONS,
    REALTIME_JOINT_ARMATURE,
    REALTIME_NO_COMMAND_ERROR_S,
    RUNTIME_PARAMS,
    SimNodeConfig,
)
from sim.node.status import (
    LEVELS,
    NodeCounters,
    ProblemTracker,
    StatusWindow,
    report_message,
    status_values,
)
from sim.node.timing import (
    PACE_MIN_SLEEP_S,
    PACE_REANCHOR_S,
    ClockSchedule,
    FrameSchedule,
    LockstepPacer,
    LockstepWatchdog,
    RealtimeClock,
    StepSchedule,
)
from sim.robot import GRIPPER_WIDTH_MAX
from sim.torque import TorqueCheck

MS = 1_000_000  # [ns]


@pytest.fixture(scope="module")
def franka():
    from sim.robot import FrankaSim

    s = FrankaSim(command_timeout_s=0.05)
    yield s
    s.close()


# ---------------------------------------------------------------- CommandGate: lockstep


def test_lockstep_accepts_only_the_pending_stamp():
    gate = CommandGate(lockstep=True, max_age_s=0.02)
    assert gate.accept(5 * MS, pending_ns=5 * MS, t_ns=5 * MS)
    assert not gate.accept(4 * MS, pending_ns=5 * MS, t_ns=5 * MS)  # answers an older state
    assert not gate.accept(5 * MS + 1, pending_ns=5 * MS, t_ns=5 * MS)  # off by 1 ns
    assert (gate.stale, gate.lockstep_stale, gate.future) == (2, 2, 0)


def test_lockstep_ignores_the_age_window_and_keeps_no_ages():
    gate = CommandGate(lockstep=True, max_age_s=0.001)
    # an exact answer is accepted however far simulated time is (the window is realtime's)
    assert gate.accept(0, pending_ns=0, t_ns=10_000 * MS)
    # a tag from the "future" in lockstep is only stale, not counted as future
    assert not gate.accept(20_000 * MS, pending_ns=0, t_ns=10_000 * MS)
    assert gate.future == 0
    assert gate.ages_ns().size == 0


# ---------------------------------------------------------------- CommandGate: realtime


def test_realtime_window_boundaries_are_inclusive():
    gate = CommandGate(lockstep=False, max_age_s=0.02)
    assert gate.max_age_ns == 20 * MS
    t = 100 * MS
    assert gate.accept(t, pending_ns=0, t_ns=t)  # age 0
    assert gate.accept(t - 20 * MS, pending_ns=0, t_ns=t)  # exactly max_age
    assert not gate.accept(t - 20 * MS - 1, pending_ns=0, t_ns=t)  # 1 ns too old
    assert (gate.stale, gate.future, gate.lockstep_stale) == (1, 0, 0)


def test_realtime_tag_from_the_future_is_stale_and_future():
    gate = CommandGate(lockstep=False, max_age_s=0.02)
    assert not gate.accept(100 * MS + 1, pending_ns=100 * MS + 1, t_ns=100 * MS)
    assert (gate.stale, gate.future) == (1, 1)
    # a previous simulator run's controller: far in the future
    assert not gate.accept(10_000 * MS, pending_ns=0, t_ns=0)
    assert (gate.stale, gate.future) == (2, 2)


def test_realtime_ignores_the_pending_stamp():
    gate = CommandGate(lockstep=False, max_age_s=0.02)
    # answers an older state than the one last published, but within the window
    assert gate.accept(90 * MS, pending_ns=100 * MS, t_ns=100 * MS)


def test_set_max_age_changes_the_window_at_runtime():
    gate = CommandGate(lockstep=False, max_age_s=0.02)
    t = 1000 * MS
    assert not gate.accept(t - 50 * MS, pending_ns=0, t_ns=t)
    gate.set_max_age(0.05)
    assert gate.max_age_ns == 50 * MS
    assert gate.accept(t - 50 * MS, pending_ns=0, t_ns=t)
    gate.set_max_age(0.001)
    assert not gate.accept(t - 2 * MS, pending_ns=0, t_ns=t)
    assert gate.stale == 2


def test_set_max_age_rounds_to_the_nearest_ns():
    gate = CommandGate(lockstep=False, max_age_s=0.3)  # 0.3 * 1e9 = 299999999.99...
    assert gate.max_age_ns == 300_000_000


def test_realtime_keeps_the_ages_of_accepted_tags_only():
    gate = CommandGate(lockstep=False, max_age_s=0.02)
    t = 100 * MS
    for age in (0, 3 * MS, 7 * MS):
        assert gate.accept(t - age, pending_ns=0, t_ns=t)
    assert not gate.accept(t - 30 * MS, pending_ns=0, t_ns=t)
    assert sorted(gate.ages_ns().tolist()) == [0, 3 * MS, 7 * MS]


def test_ages_ring_keeps_the_last_ages_kept():
    gate = CommandGate(lockstep=False, max_age_s=10.0)
    t = 20_000 * MS
    n = AGES_KEPT + 10
    for i in range(n):
        assert gate.accept(t - i, pending_ns=0, t_ns=t)
    ages = gate.ages_ns()
    assert ages.size == AGES_KEPT
    assert ages.dtype == np.int64
    # the 10 oldest entries (ages 0..9) were overwritten by the newest ones
    assert sorted(ages.tolist()) == list(range(10, n))


def test_tag_decoding_as_the_node_does_it():
    # the node: tag_ns = dim.size * 1e9 + dim.stride (sec, nanosec of the stamp it answers)
    sec, nanosec = 3, 250_000_000
    tag_ns = sec * 1_000_000_000 + nanosec
    gate = CommandGate(lockstep=True, max_age_s=0.02)
    assert gate.accept(tag_ns, pending_ns=3_250_000_000, t_ns=3_250_000_000)


# ---------------------------------------------------------------- BrakeWatch


def test_brake_watch_starts_braked_and_the_first_valid_command_releases():
    bw = BrakeWatch(now=10.0)
    assert bw.last_valid_wall == 10.0
    assert bw.valid(11.0) is True
    assert bw.last_valid_wall == 11.0
    assert bw.valid(12.0) is False  # already released: no second log line
    assert bw.last_valid_wall == 12.0


def test_brake_watch_rejected_command_reengages_without_touching_last_valid():
    bw = BrakeWatch(now=0.0)
    bw.valid(1.0)
    bw.rejected()
    assert bw.last_valid_wall == 1.0  # a rejected command does not count as valid
    assert bw.valid(2.0) is True


def test_brake_watch_reports_each_new_timeout_once():
    bw = BrakeWatch(now=0.0)
    assert bw.braked(0) is False  # braked at start: not a timeout
    assert bw.braked(1) is True
    assert bw.braked(1) is False
    assert bw.braked(3) is True
    assert bw.braked(2) is False  # never goes back
    assert bw.valid(5.0) is True  # a braked step means the next valid command releases


# ---------------------------------------------------------------- inputs


@pytest.mark.parametrize(
    ("width", "expected"),
    [(0.0, 0.0), (0.03, 0.03), (GRIPPER_WIDTH_MAX, GRIPPER_WIDTH_MAX), (-0.01, 0.0), (0.5, 0.08)],
)
def test_gripper_width_is_clamped(width, expected):
    assert gripper_width_command(width) == pytest.approx(expected)
    assert GRIPPER_WIDTH_MAX == pytest.approx(0.08)


@pytest.mark.parametrize("width", [math.nan, math.inf, -math.inf])
def test_gripper_width_non_finite_is_rejected(width):
    assert gripper_width_command(width) is None


@pytest.mark.parametrize("frame", ["", BASE_FRAME])
def test_wrench_in_base_frame_passes_unchanged(frame):
    w = [1.0, -2.0, 3.0, 0.1, 0.2, -0.3]
    out = wrench_in_base(w, frame)
    assert out.shape == (6,)
    np.testing.assert_array_equal(out, w)


def test_wrench_in_tcp_frame_is_rotated_into_the_base():
    s = math.sqrt(0.5)
    quat_z90 = [0.0, 0.0, s, s]  # TCP frame rotated +90 deg about base z (xyzw)
    w = np.array([1.0, 0.0, 2.0, 0.0, 0.5, 0.0])
    out = wrench_in_base(w, TCP_FRAME, quat_z90)
    # force x_tcp -> y_base, torque y_tcp -> -x_base, z unchanged
    np.testing.assert_allclose(out, [0.0, 1.0, 2.0, -0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(w, [1.0, 0.0, 2.0, 0.0, 0.5, 0.0])  # input untouched


def test_wrench_rejects_other_frames_and_non_finite_values():
    assert wrench_in_base([0.0] * 6, "world") is None
    assert wrench_in_base([0.0] * 6, "fr3_link7") is None
    assert wrench_in_base([0.0, math.nan, 0.0, 0.0, 0.0, 0.0], "") is None
    assert wrench_in_base([0.0, 0.0, 0.0, math.inf, 0.0, 0.0], BASE_FRAME) is None


@pytest.mark.parametrize("frame", ["", BASE_FRAME])
def test_set_pose_in_base_normalises_the_quaternion(frame):
    out = set_pose_in_base([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 2.0], frame)
    np.testing.assert_allclose(out, [0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0])


def test_set_pose_in_another_frame_raises_naming_it():
    with pytest.raises(InvalidInputError, match="'world'"):
        set_pose_in_base([0.0] * 6 + [1.0], "world")


@pytest.mark.parametrize(
    "pose",
    [[0.0] * 6, [0.0, 0.0, math.nan, 0.0, 0.0, 0.0, 1.0], [0.0] * 7],
    ids=["short", "nan", "zero-quaternion"],
)
def test_set_pose_rejects_bad_poses(pose):
    with pytest.raises(InvalidInputError):
        set_pose_in_base(pose, "")


# ---------------------------------------------------------------- the node's torque path


def _handle_torque(sim, gate, watch, tau, tag_ns, pending_ns, now):
    """What :meth:`sim.sim_node.SimNode._handle_torque` decides (without the logging)."""
    if tag_ns is not None and not gate.accept(tag_ns, pending_ns, sim.time_ns):
        return "stale"
    code = sim.command_torque(tau)
    if code >= TorqueCheck.REJECTED_LENGTH:
        watch.rejected()
        return "rejected"
    return "released" if watch.valid(now) else "applied"


def test_torque_path_nan_and_wrong_length_brake_stale_does_nothing(franka):
    gate = CommandGate(lockstep=False, max_age_s=0.02)
    watch = BrakeWatch(now=0.0)
    t = franka.time_ns
    zero = np.zeros(7)

    assert _handle_torque(franka, gate, watch, zero, t, 0, now=1.0) == "released"
    assert not franka.braking
    assert _handle_torque(franka, gate, watch, zero, t, 0, now=1.5) == "applied"

    nan = zero.copy()
    nan[3] = math.nan
    assert _handle_torque(franka, gate, watch, nan, None, 0, now=2.0) == "rejected"
    assert franka.braking and franka.brake_reason == "rejected"
    assert watch.last_valid_wall == 1.5
    assert _handle_torque(franka, gate, watch, zero, t, 0, now=3.0) == "released"
    assert not franka.braking

    assert _handle_torque(franka, gate, watch, np.zeros(6), None, 0, now=4.0) == "rejected"
    assert franka.braking

    # a stale (future-tagged) command neither releases the brake nor counts as valid
    assert _handle_torque(franka, gate, watch, zero, t + 1, 0, now=5.0) == "stale"
    assert franka.braking
    assert watch.last_valid_wall == 3.0
    assert (gate.stale, gate.future) == (1, 1)
    c = franka.counters
    assert (c.rejected_length, c.rejected_nonfinite) == (1, 1)


# ---------------------------------------------------------------- LockstepPacer


def test_pacer_first_call_anchors_without_sleeping():
    pacer = LockstepPacer(1.0)
    assert pacer.delay(100.0, 5_000 * MS) == 0.0


def test_pacer_sleeps_by_how_far_simulated_time_is_ahead():
    pacer = LockstepPacer(1.0)
    pacer.delay(100.0, 0)
    assert pacer.delay(100.0, 100 * MS) == pytest.approx(0.1)
    assert pacer.delay(100.05, 100 * MS) == pytest.approx(0.05)


def test_pacer_scales_with_max_rtf():
    pacer = LockstepPacer(2.0)
    pacer.delay(0.0, 0)
    assert pacer.delay(0.0, 100 * MS) == pytest.approx(0.05)  # 0.1 s simulated at RTF 2


def test_pacer_does_not_sleep_within_the_minimum():
    pacer = LockstepPacer(1.0)
    pacer.delay(0.0, 0)
    assert pacer.delay(0.0, int(PACE_MIN_SLEEP_S * 1e9)) == 0.0  # not more than the minimum
    assert pacer.delay(0.0, int(2 * PACE_MIN_SLEEP_S * 1e9)) > 0.0


def test_pacer_reanchors_after_a_stall_instead_of_racing():
    pacer = LockstepPacer(1.0)
    pacer.delay(0.0, 0)
    behind = PACE_REANCHOR_S + 0.4
    assert pacer.delay(behind, 0) == 0.0  # 0.5 s behind: re-anchored at (0.5, 0)
    # measured from the new anchor: 10 ms simulated at once -> sleep 10 ms (no catch-up)
    assert pacer.delay(behind, 10 * MS) == pytest.approx(0.01)


def test_pacer_small_lag_keeps_the_anchor():
    pacer = LockstepPacer(1.0)
    pacer.delay(0.0, 0)
    assert pacer.delay(0.05, 0) == 0.0  # 50 ms behind: within PACE_REANCHOR_S
    # anchor still at (0, 0): 60 ms simulated at wall 0.05 -> 10 ms ahead
    assert pacer.delay(0.05, 60 * MS) == pytest.approx(0.01)


# ---------------------------------------------------------------- LockstepWatchdog


def _check(wd, answers=0, publishers=0, subscribers=0, waited_s=0.0, timeout_s=1.0):
    return wd.check(
        answers=answers,
        publishers=publishers,
        subscribers=subscribers,
        waited_s=waited_s,
        timeout_s=timeout_s,
    )


def test_watchdog_republishes_for_a_new_publisher_once():
    wd = LockstepWatchdog()
    assert _check(wd) is None
    assert _check(wd, publishers=1) == "republish"
    assert _check(wd, publishers=1) is None
    assert _check(wd, publishers=2) == "republish"


def test_watchdog_new_subscriber_republishes_only_with_a_publisher():
    wd = LockstepWatchdog()
    assert _check(wd, subscribers=1) is None  # nobody would answer
    assert _check(wd, publishers=1, subscribers=1) == "republish"
    assert _check(wd, publishers=1, subscribers=2) == "republish"


def test_watchdog_republishes_when_a_controller_comes_back():
    wd = LockstepWatchdog()
    assert _check(wd, publishers=1, subscribers=1) == "republish"
    assert _check(wd, publishers=0, subscribers=0) is None  # the controller went away
    assert _check(wd, publishers=1, subscribers=1) == "republish"  # and came back


def test_watchdog_no_republish_after_the_first_answer():
    wd = LockstepWatchdog()
    assert _check(wd, answers=1, publishers=1, subscribers=1) is None


def test_watchdog_timeout_boundary():
    wd = LockstepWatchdog()
    assert _check(wd, answers=3, waited_s=0.999, timeout_s=1.0) is None
    assert _check(wd, answers=3, waited_s=1.0, timeout_s=1.0) == "timeout"
    # a new peer before the first answer takes precedence over the timeout
    assert _check(wd, publishers=1, waited_s=5.0, timeout_s=1.0) == "republish"
    assert _check(wd, publishers=1, waited_s=5.0, timeout_s=1.0) == "timeout"


# ---------------------------------------------------------------- RealtimeClock


def test_realtime_clock_steps_due_follow_wall_time():
    clk = RealtimeClock(factor=1.0, step_hz=1000.0, max_catchup=20, now=10.0)
    assert clk.steps_due(10.0, 0) == 0
    assert clk.steps_due(10.0105, 0) == 10  # int(): a partial step is not due yet
    assert clk.steps_due(10.0105, 10) == 0  # already taken
    assert clk.steps_due(10.0125, 10) == 2
    assert clk.dropped == 0


def test_realtime_clock_factor_scales_the_rate():
    clk = RealtimeClock(factor=0.5, step_hz=1000.0, max_catchup=100, now=0.0)
    assert clk.steps_due(0.02, 0) == 10


def test_realtime_clock_drops_a_backlog_beyond_max_catchup_and_reanchors():
    clk = RealtimeClock(factor=1.0, step_hz=1000.0, max_catchup=20, now=0.0)
    assert clk.steps_due(0.1, 0) == 20
    assert clk.dropped == 80
    assert (clk.anchor_wall, clk.anchor_steps) == (0.1, 20)
    assert clk.steps_due(0.1, 20) == 0  # the dropped steps are not owed any more
    assert clk.steps_due(0.1055, 20) == 5


def test_realtime_clock_due_time():
    clk = RealtimeClock(factor=2.0, step_hz=1000.0, max_catchup=20, now=1.0, steps=100)
    assert clk.due_time(100) == pytest.approx(1.0)
    assert clk.due_time(120) == pytest.approx(1.01)
    assert clk.steps_due(clk.due_time(120) + 1e-9, 100) == 20


# ---------------------------------------------------------------- schedules


def test_clock_schedule_on_multiples_of_the_period():
    cs = ClockSchedule(100.0)
    assert cs.period_ns == 10 * MS
    assert cs.due(0)
    assert not cs.due(5 * MS)
    assert cs.due(10 * MS)
    assert cs.due(23 * MS)
    assert cs.next_ns == 30 * MS  # next multiple, not 23 + 10
    assert not cs.due(29 * MS)


def test_clock_schedule_force_and_zero_rate():
    cs = ClockSchedule(100.0)
    cs.due(0)
    assert cs.due(5 * MS, force=True)
    assert cs.next_ns == 10 * MS
    every = ClockSchedule(0.0)
    assert every.period_ns == 0
    assert all(every.due(t) for t in (0, 1, 1, 2))


def test_step_schedule_every_n_steps():
    ss = StepSchedule(100.0, 1000.0)
    assert ss.every == 10
    assert ss.due(0)
    ss.published(0)
    assert not ss.due(9)
    assert ss.due(10)
    ss.published(3)  # published out of schedule: the next is 'every' after it
    assert not ss.due(12)
    assert ss.due(13)


def test_step_schedule_rounding_zero_rate_and_faster_than_physics():
    assert StepSchedule(300.0, 1000.0).every == 3
    assert StepSchedule(5000.0, 1000.0).every == 1
    never = StepSchedule(0.0, 1000.0)
    assert never.every == 0
    assert not never.due(0)
    never.published(0)
    assert not never.due(10**9)


def test_frame_schedule_skips_ahead_instead_of_bursting():
    fs = FrameSchedule(10 * MS)
    assert fs.due(0)
    assert not fs.due(9 * MS)
    assert fs.due(10 * MS)
    assert fs.next_ns == 20 * MS
    assert fs.due(55 * MS)  # 3.5 periods late: one frame
    assert fs.next_ns == 65 * MS
    assert not fs.due(60 * MS)


def test_frame_schedule_slightly_late_keeps_the_grid():
    fs = FrameSchedule(10 * MS)
    fs.due(0)
    assert fs.due(12 * MS)
    assert fs.next_ns == 20 * MS


# ---------------------------------------------------------------- status


def test_status_window_rates():
    win = StatusWindow(now=10.0, sim_ns=0, steps=0)
    win.add_steps(500, 0.25)
    win.add_steps(500, 0.25)
    rate, rtf, step_us = win.rates(12.0, 1000 * MS, 1000)
    assert rate == pytest.approx(500.0)
    assert rtf == pytest.approx(0.5)
    assert step_us == pytest.approx(500.0)


def test_status_window_no_steps_gives_nan_and_restart_resets():
    win = StatusWindow(now=0.0)
    win.add_steps(10, 1.0)
    win.restart(5.0, 100 * MS, 10)
    rate, rtf, step_us = win.rates(6.0, 100 * MS, 10)
    assert (rate, rtf) == (0.0, 0.0)
    assert math.isnan(step_us)


def test_status_window_zero_wall_time_does_not_divide_by_zero():
    win = StatusWindow(now=1.0)
    rate, rtf, _ = win.rates(1.0, 0, 0)
    assert rate == 0.0 and rtf == 0.0


def _assess(tracker, counts=(0, 0, 0, 0, 0), braking=False, reason="", realtime=False, idle=0.0):
    return tracker.assess(
        counts, braking=braking, brake_reason=reason, realtime=realtime, no_command_s=idle
    )


def test_problem_tracker_ok_when_nothing_happened():
    assert _assess(ProblemTracker()) == ("OK", [])
    assert LEVELS == ("OK", "WARN", "ERROR")


def test_problem_tracker_warns_about_what_happened_since_the_last_report():
    pt = ProblemTracker()
    level, problems = _assess(pt, (2, 1, 0, 3, 0))
    assert level == "WARN"
    assert problems == ["2 rejected commands", "1 stale commands", "3 command timeouts"]
    assert _assess(pt, (2, 1, 0, 3, 0)) == ("OK", [])  # nothing new
    assert _assess(pt, (2, 1, 4, 3, 0)) == ("WARN", ["4 lockstep timeouts"])


def test_problem_tracker_braking_is_listed_first():
    level, problems = _assess(ProblemTracker(), (1, 0, 0, 0, 0), braking=True, reason="timeout")
    assert level == "WARN"
    assert problems == ["braking (timeout)", "1 rejected commands"]


def test_problem_tracker_future_count_alone_adds_no_problem():
    # future commands are also counted as stale by the gate; the fifth count is not listed
    assert _assess(ProblemTracker(), (0, 0, 0, 0, 5)) == ("OK", [])


def test_problem_tracker_realtime_error_without_commands():
    pt = ProblemTracker()
    level, problems = _assess(
        pt, braking=True, reason="timeout", realtime=True, idle=REALTIME_NO_COMMAND_ERROR_S + 0.5
    )
    assert level == "ERROR"
    assert problems[0] == "no valid torque command for 1.5 s"
    assert problems[1] == "braking (timeout)"


def test_problem_tracker_error_boundary_and_lockstep():
    pt = ProblemTracker()
    assert _assess(pt, realtime=True, idle=REALTIME_NO_COMMAND_ERROR_S)[0] == "OK"
    assert _assess(pt, realtime=True, idle=REALTIME_NO_COMMAND_ERROR_S + 1e-6)[0] == "ERROR"
    assert _assess(pt, realtime=False, idle=100.0)[0] == "OK"  # lockstep waits, no ERROR


def test_problem_tracker_rejects_a_short_counts_tuple():
    with pytest.raises(ValueError):
        _assess(ProblemTracker(), (0, 0, 0, 0))


def test_report_message_format():
    values = {"mode": "realtime", "steps_per_wall_s": "999.5", "real_time_factor": "0.9995",
              "sim_time_s": "12.345678"}
    assert report_message(values, []) == "realtime: 999.5 steps/s, RTF 0.9995, t = 12.346 s"
    assert report_message(values, ["braking (start)", "2 stale commands"]).endswith(
        "t = 12.346 s; braking (start), 2 stale commands"
    )


def test_status_values_of_a_real_sim(franka):
    gate = CommandGate(lockstep=False, max_age_s=0.02)
    counters = NodeCounters(lockstep_answers=4, camera_frames=0)
    kw = dict(
        mode="realtime",
        rates=(1000.0, 1.0, 12.34),
        gate=gate,
        counters=counters,
        realtime_dropped=7,
        camera="off",
        demonstrator="idle",
    )
    v = status_values(franka, **kw)
    assert list(v)[:3] == ["mode", "joint_armature", "sim_time_s"]
    assert all(isinstance(x, str) for x in v.values())
    assert v["mode"] == "realtime"
    assert v["steps_per_wall_s"] == "1000.0"
    assert v["physics_step_us"] == "12.3"
    assert v["realtime_dropped_steps"] == "7"
    assert v["lockstep_answers"] == "4"
    assert v["command_age_ms_p50"] == "nan" and v["command_age_ms_max"] == "nan"
    assert v["camera_render_ms"] == "nan"
    assert v["braking"] in ("true", "false")

    t = 100 * MS
    for age in (2 * MS, 4 * MS, 6 * MS):
        gate.accept(t - age, 0, t)
    gate.accept(t + 1, 0, t)  # future
    counters.camera_frames, counters.render_time_s = 4, 0.01
    v = status_values(franka, **kw)
    assert v["command_age_ms_p50"] == "4.0"
    assert v["command_age_ms_max"] == "6.0"
    assert (v["stale_commands"], v["future_commands"]) == ("1", "1")
    assert v["camera_render_ms"] == "2.5"
    assert list(v) == list(status_values(franka, **kw))  # fixed order


# ---------------------------------------------------------------- config


def test_config_defaults_are_valid_and_documented():
    cfg = SimNodeConfig()
    fields = [f.name for f in dataclasses.fields(SimNodeConfig)]
    assert set(DESCRIPTIONS) == set(fields)
    assert set(RUNTIME_PARAMS) <= set(fields)
    assert cfg.mode == "lockstep"
    assert len(cfg.q_init) == 7 and len(cfg.brake_damping) == 7


def test_config_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SimNodeConfig().mode = "realtime"  # type: ignore[misc]


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("mode", "fast"),
        ("lockstep_on_timeout", "wait"),
        ("step_hz", 9.99),
        ("step_hz", 100001.0),
        ("step_hz", math.nan),
        ("lockstep_timeout_s", 0.0),
        ("realtime_factor", math.inf),
        ("status_period_s", 0.001),
        ("lockstep_burst_s", -0.01),
        ("lockstep_burst_s", 1.5),
        ("lockstep_max_rtf", -1.0),
        ("ground_truth_hz", 1000.1),
        ("camera_rate_hz", -1.0),
        ("clock_hz", math.nan),
        ("ee_wrench_duration_s", math.inf),
        ("control_decimation", 0),
        ("control_decimation", 1001),
        ("max_catchup_steps", 0),
        ("q_init", (0.0,) * 6),
        ("q_init", (0.0,) * 6 + (math.nan,)),
        ("command_timeout_s", 0.0009),
        ("command_timeout_s", 10.01),
        ("command_max_age_s", 0.0009),
        ("command_max_age_s", 11.0),
        ("joint_armature", 10.5),
        ("joint_armature", math.nan),
        ("brake_damping", (1.0,) * 6),
        ("brake_damping", (1.0,) * 6 + (-0.1,)),
        ("gripper_width_init", 0.081),
        ("gripper_width_init", -0.001),
    ],
)
def test_config_rejects_bad_values_naming_the_parameter(name, value):
    with pytest.raises(InvalidInputError, match=f"parameter {name}:"):
        SimNodeConfig(**{name: value})


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("step_hz", 10.0),
        ("step_hz", 100000.0),
        ("lockstep_burst_s", 0.0),
        ("lockstep_max_rtf", 0.0),
        ("ground_truth_hz", 0.0),
        ("clock_hz", 1000.0),
        ("ee_wrench_duration_s", -1.0),
        ("control_decimation", 1000),
        ("command_timeout_s", 0.001),  # one control period at decimation 1
        ("command_timeout_s", 10.0),
        ("command_max_age_s", 0.001),  # one physics step
        ("joint_armature", 10.0),
        ("gripper_width_init", 0.0),
        ("brake_damping", (0.0,) * 7),
    ],
)
def test_config_accepts_boundary_values(name, value):
    kw = {name: value}
    if name == "control_decimation":
        kw["command_timeout_s"] = 1.0  # at least one control period (1000 steps)
    if kw.get("step_hz") == 10.0:  # the durations and rates that depend on step_hz
        kw.update(command_timeout_s=0.1, command_max_age_s=0.1, ground_truth_hz=10.0, clock_hz=10.0)
    assert getattr(SimNodeConfig(**kw), name) == value


def test_config_command_timeout_must_cover_a_control_period():
    with pytest.raises(InvalidInputError, match="one control period = 0.01"):
        SimNodeConfig(control_decimation=10, command_timeout_s=0.009)
    assert SimNodeConfig(control_decimation=10, command_timeout_s=0.01).command_timeout_s == 0.01


def test_config_rates_are_checked_against_step_hz():
    with pytest.raises(InvalidInputError, match="ground_truth_hz"):
        SimNodeConfig(step_hz=100.0, ground_truth_hz=200.0, command_max_age_s=0.02)
    assert SimNodeConfig(step_hz=100.0, ground_truth_hz=100.0, clock_hz=100.0).step_hz == 100.0


def test_config_from_parameters_and_parameter_value_round_trip():
    d = SimNodeConfig()
    values = {name: d.parameter_value(name) for name in DESCRIPTIONS}
    assert isinstance(values["q_init"], list) and isinstance(values["brake_damping"], list)
    values["q_init"] = [0, 0, 0, -1, 0, 1, 0]  # ints as ROS may hand them
    cfg = SimNodeConfig.from_parameters(values)
    assert cfg.q_init == (0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0)
    assert all(isinstance(v, float) for v in cfg.q_init)
    assert isinstance(cfg.brake_damping, tuple)
    assert values["q_init"] == [0, 0, 0, -1, 0, 1, 0]  # the caller's mapping is untouched


def test_config_runtime_change_as_the_node_applies_it():
    cfg = SimNodeConfig(mode="realtime")
    ok = SimNodeConfig(**{**cfg.__dict__, "command_max_age_s": 0.05})
    assert ok.command_max_age_s == 0.05 and ok.mode == "realtime"
    with pytest.raises(InvalidInputError, match="command_max_age_s"):
        SimNodeConfig(**{**cfg.__dict__, "command_max_age_s": 0.0})


def test_config_effective_joint_armature():
    assert SimNodeConfig().effective_joint_armature == 0.0
    assert SimNodeConfig(mode="realtime").effective_joint_armature == REALTIME_JOINT_ARMATURE
    assert SimNodeConfig(mode="realtime", joint_armature=0.0).effective_joint_armature == 0.0
    assert SimNodeConfig(joint_armature=0.3).effective_joint_armature == 0.3

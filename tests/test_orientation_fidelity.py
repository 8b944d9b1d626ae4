"""Morphed policies keep the orientation timing at object yaws (issue 20; the benchmark's
:func:`benchmarks.orientation_fidelity.morph_at_yaws` on the generated turn-away demo)."""

from __future__ import annotations

import numpy as np

from benchmarks.orientation_fidelity import morph_at_yaws
from emp_core.data.preprocess import preprocess
from emp_core.data.synthetic import turn_away_carry
from emp_core.ds.reproduction import DEFAULT_ARRIVAL_FACTOR, DEFAULT_END_ORI_DEG, fit_reproducing
from emp_core.geometry.rotations import quaternion_distance


def test_morphs_at_object_yaws_arrive_within_the_demo_time():
    demo = preprocess(turn_away_carry())
    policy, rep = fit_reproducing(demo)
    assert rep.ok, rep.summary()
    # the slow cases were yaws of -20 to -45 deg (30-50 s where the nominal took 9 s)
    rows = morph_at_yaws(policy, demo, yaws_deg=(-40.0, -25.0, 30.0))
    for yaw, row in rows.items():
        assert row["ok"], (yaw, row)
        assert row["orientation_error_at_demo_end_deg"] <= DEFAULT_END_ORI_DEG, (yaw, row)
        assert row["arrival_over_duration"] <= DEFAULT_ARRIVAL_FACTOR, (yaw, row)
        assert row["final_orientation_deg"] < 1.0, (yaw, row)


def test_the_generated_demo_turns_away_first():
    demo = turn_away_carry()
    to_goal = np.rad2deg(quaternion_distance(np.asarray(demo.quaternions), demo.quaternions[-1]))
    assert 92.0 < to_goal[0] < 94.0
    assert 98.0 < to_goal.max() < 100.0 and to_goal[-1] < 1e-9
    assert np.argmax(to_goal) > 0

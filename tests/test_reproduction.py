"""Automatic K by reproduction: the rollout from the demo's start must follow the demo."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.data.datasets import load_demo
from emp_core.data.demonstration import Demonstration
from emp_core.data.preprocess import preprocess
from emp_core.data.synthetic import turn_away_carry
from emp_core.ds.certificate import certify
from emp_core.ds.policy import Se3Policy
from emp_core.ds.reproduction import (
    DEFAULT_ARRIVAL_FACTOR,
    DEFAULT_END_ORI_DEG,
    fit_reproducing,
    reproduction_deviation,
    reproduction_measures,
    reproduction_tolerance,
)
from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import quaternion_distance


def _corner_demo(seed: int) -> Demonstration:
    """Lift 15 cm, cross 40 cm, descend 15.5 cm (a book into a rack slot), tracker noise."""
    rng = np.random.default_rng(seed)
    via = np.array(
        [[0.50, 0.28, 0.21], [0.50, 0.29, 0.36], [0.50, -0.11, 0.38], [0.50, -0.11, 0.225]]
    )
    legs = []
    for a, b, T in zip(via[:-1], via[1:], (0.8, 1.6, 1.0), strict=True):
        s = np.linspace(0.0, 1.0, int(round(T / 0.01)), endpoint=False)
        legs.append(a + np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, b - a))
    P = np.vstack([*legs, via[-1:]])
    P = P + 4e-4 * rng.normal(size=P.shape)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (P.shape[0], 1))
    t = 0.01 * np.arange(P.shape[0])
    return preprocess(Demonstration(t=t, positions=P, quaternions=q, name="corner"))


@pytest.mark.parametrize("seed", [0, 1])
def test_a_cut_corner_raises_k_until_the_path_is_followed(seed):
    demo = _corner_demo(seed)
    policy, rep = fit_reproducing(demo)
    k_auto, dev_auto = rep.tried[0]
    tol = reproduction_tolerance(demo)
    assert rep.tolerance_m == pytest.approx(tol)
    assert dev_auto > 2.0 * tol  # the automatic K cuts the corner (measured 5.3-5.4 cm)
    assert rep.ok and rep.deviation_m <= tol
    assert policy.n_components == rep.n_components > k_auto
    # the report's number is the policy's own (recomputed) and is recorded in its meta
    assert reproduction_deviation(policy, demo) == pytest.approx(rep.deviation_m, rel=1e-9)
    assert policy.meta["reproduction_deviation_m"] == pytest.approx(rep.deviation_m)
    assert "within" in rep.summary()


def test_no_candidate_passes_gives_the_best_one():
    demo = _corner_demo(2)
    policy, rep = fit_reproducing(demo, tol=1e-3)  # 1 mm: out of reach
    assert not rep.ok and "NOT within" in rep.summary()
    finite = [d for _, d in rep.tried if np.isfinite(d)]
    assert rep.deviation_m == pytest.approx(min(finite))
    # every K once with the default fit options, once more with the fallback options
    n_k = 1 + sum(k > rep.tried[0][0] for k in (6, 8, 10, 12, 14, 16, 20))
    assert len(rep.tried) == 2 * n_k and not rep.ok and rep.failures


def test_a_well_reproduced_demo_keeps_the_automatic_k(datasets_dir):
    path = datasets_dir / "se3_demos" / "book_placing.h5"
    demo = preprocess(load_demo(path))
    policy, rep = fit_reproducing(demo)
    auto = Se3Policy.fit(demo)
    assert rep.ok and len(rep.tried) == 1
    assert policy.n_components == auto.n_components
    np.testing.assert_allclose(policy.position.A, auto.position.A)
    assert rep.deviation_m < 0.006  # measured 4 mm


def test_min_components_raises_an_automatic_k_below_it():
    demo = _corner_demo(0)
    auto = Se3Policy.fit(demo)
    floor = auto.n_components + 3
    policy, rep = fit_reproducing(demo, min_components=floor)
    assert policy.n_components >= floor and rep.tried[0][0] == floor
    same, rep_same = fit_reproducing(demo, min_components=1)
    assert rep_same.tried[0][0] == auto.n_components  # no floor: the automatic K first


def test_bad_arguments():
    demo = _corner_demo(0)
    with pytest.raises(InvalidInputError, match="tol"):
        fit_reproducing(demo, tol=0.0)
    with pytest.raises(InvalidInputError, match="candidate"):
        fit_reproducing(demo, candidates=[6, 0])
    for bad in (0, 2.5, True):
        with pytest.raises(InvalidInputError, match="min_components"):
            fit_reproducing(demo, min_components=bad)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InvalidInputError, match="end_orientation_tol"):
            fit_reproducing(demo, end_orientation_tol=bad)


# ------------------------------------------------------------------ turning away first (issue 20)


def _turn_away_demo(**options) -> Demonstration:
    """:func:`emp_core.data.synthetic.turn_away_carry`, preprocessed (issue 20)."""
    return preprocess(turn_away_carry(**options))


#: (demo options, bound [deg] on the orientation error at the demo's end time; measured
#: 0.29, 0.61, 0.15 deg). The factor on the convergence time is DEFAULT_ARRIVAL_FACTOR (2):
#: measured 0.97, 1.69, 0.89 x the demo's duration.
TURN_AWAY_CASES = [
    ({}, 2.0),
    ({"duration": 10.0, "frac": 0.8}, 2.0),
    ({"angles_deg": (60.0, 80.0), "swing_deg": 80.0}, 2.0),
    # these two pass the 2 x arrival check at the automatic K = 3 while 26.6 and 21.4 deg off
    # at the demo's end time; the end-time check takes them to K = 6 (measured 0.0 deg)
    ({"frac": 0.8, "swing_deg": 150.0}, DEFAULT_END_ORI_DEG),
    ({"duration": 10.0, "frac": 0.5, "swing_deg": 0.0}, DEFAULT_END_ORI_DEG),
]


@pytest.mark.parametrize(("options", "bound_deg"), TURN_AWAY_CASES)
def test_a_demo_that_turns_away_first_is_followed_in_time(options, bound_deg):
    demo = _turn_away_demo(**options)
    Q = np.asarray(demo.quaternions)
    to_goal = np.rad2deg(quaternion_distance(Q, Q[-1]))
    assert to_goal.max() > to_goal[0] + 4.0  # it does turn away first
    policy, rep = fit_reproducing(demo)
    assert rep.ok, rep.summary()
    # orientation at the demo's end time, rolled out from its start as the check does
    m = reproduction_measures(policy, demo)
    assert m.arrival_ratio <= DEFAULT_ARRIVAL_FACTOR
    roll = policy.rollout(
        np.asarray(demo.poses[0]), dt=0.01, max_steps=int(3 * demo.duration / 0.01), max_speed=0.25
    )
    n_end = min(int(round(demo.duration / 0.01)), roll.poses.shape[0] - 1)
    err_end = np.rad2deg(quaternion_distance(roll.poses[n_end, 3:], policy.orientation.attractor))
    assert err_end <= bound_deg
    # certified, with positive rates from the demo's duration, and the orientation LMI with its
    # learned P (not the paper's fixed V)
    cert = certify(policy)
    assert cert.ok, cert.summary()
    ori = policy.orientation
    assert cert.orientation_rate_required == pytest.approx(1.0 / demo.duration)
    assert cert.position_rate_required == pytest.approx(0.1 / demo.duration)
    assert cert.orientation_rate >= cert.orientation_rate_required > 0.0
    assert cert.position_rate >= cert.position_rate_required > 0.0
    Pq = np.asarray(ori.P)
    assert np.linalg.eigvalsh(Pq)[0] > 0.0 and not np.allclose(Pq, np.eye(3))
    PA = Pq[None] @ np.asarray(ori.A)
    assert np.linalg.eigvalsh(PA + np.swapaxes(PA, 1, 2))[:, -1].max() < 0.0


def test_the_timing_check_raises_k_where_the_path_alone_would_pass():
    # the automatic K (2 on a straight line) follows the path to 1 mm, but its orientation
    # arrives after 2.1 x the demo's duration (the Gaussians are the position clusters)
    demo = _turn_away_demo()
    auto = Se3Policy.fit(demo)
    m = reproduction_measures(auto, demo)
    assert m.deviation_m <= reproduction_tolerance(demo)
    assert m.arrival_ratio > DEFAULT_ARRIVAL_FACTOR
    policy, rep = fit_reproducing(demo)
    assert rep.tried[0][0] == auto.n_components < policy.n_components
    assert rep.ok and rep.arrival_ratio <= DEFAULT_ARRIVAL_FACTOR


def test_the_end_time_check_catches_an_orientation_that_arrives_late_within_the_factor():
    # K = 3 on this straight carry: path to the mm and arrival within 2 x the duration, but
    # the orientation turns late -- 26.6 deg from the goal at the demo's end time
    demo = _turn_away_demo(frac=0.8, swing_deg=150.0)
    auto = Se3Policy.fit(demo)
    m = reproduction_measures(auto, demo)
    assert m.deviation_m <= reproduction_tolerance(demo)
    assert m.arrival_ratio <= DEFAULT_ARRIVAL_FACTOR
    assert np.rad2deg(m.orientation_end_rad) > DEFAULT_END_ORI_DEG
    # held to the automatic K alone, the fallback fit options (twice the orientation rate)
    # meet it at the same K
    pol3, rep = fit_reproducing(demo, candidates=())
    assert rep.ok and rep.fallback and pol3.n_components == auto.n_components, rep.summary()
    assert rep.orientation_end_rad <= rep.end_orientation_tolerance_rad
    # a limit nothing meets: the report names the end-time failure
    _, rep = fit_reproducing(demo, candidates=(), end_orientation_tol=1e-6)
    assert not rep.ok
    assert any("demo's end time" in f for f in rep.failures), rep.failures
    assert "end time" in rep.summary()
    # with the candidates, the first pass finds a larger K that meets it
    policy, rep = fit_reproducing(demo)
    assert rep.ok, rep.summary()
    assert policy.n_components > auto.n_components
    assert rep.orientation_end_rad <= rep.end_orientation_tolerance_rad

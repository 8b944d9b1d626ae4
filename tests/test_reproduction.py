"""Automatic K by reproduction: the rollout from the demo's start must follow the demo."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.datasets import load_demo
from emp_core.demo import Demonstration
from emp_core.exceptions import InvalidInputError
from emp_core.policy import Se3Policy
from emp_core.preprocess import preprocess
from emp_core.reproduction import (
    fit_reproducing,
    reproduction_deviation,
    reproduction_tolerance,
)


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

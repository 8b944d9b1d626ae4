"""emp_ros.learn_multistep: the floor on the Gaussians per metre of a segment's path.

A smooth 0.78 m reach (minimum jerk along a gentle arc, 0.3 mm noise), the gripper closing,
a 12 cm lift: the clustering's automatic K for the reach is 4 (19 cm of path per Gaussian,
too coarse for the elastic adaptation to bend it: benchmarks/table2/camera.py's book carry);
with the default floor (one Gaussian per ``MAX_PATH_PER_COMPONENT`` = 0.1 m of the path
sampled every 0.1 s) it is 8; the short lift keeps its automatic K.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from emp_core.data.demonstration import Demonstration
from emp_core.exceptions import InvalidInputError
from emp_core.tasks.multistep import (
    MAX_PATH_PER_COMPONENT,
    _coarse_path_length,
    learn_multistep_task,
)

OBJECTS = {
    "cube": np.array([0.5, -0.4, 0.08, 0.0, 0.0, 0.0, 1.0]),
    "box": np.array([0.2, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0]),
}


def _reach_and_lift(seed: int = 0, noise_m: float = 3e-4) -> Demonstration:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 4.0, 0.01)

    def mj(s):
        s = np.clip(s, 0.0, 1.0)
        return 10 * s**3 - 15 * s**4 + 6 * s**5

    a, b = np.array([0.3, 0.3, 0.3]), np.array([0.5, -0.4, 0.1])
    X = a + mj(t / 2.5)[:, None] * (b - a)
    X[:, 2] += 0.08 * np.sin(np.pi * mj(t / 2.5)) + 0.12 * mj((t - 3.0) / 0.8)
    X += noise_m * rng.normal(size=X.shape)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (t.size, 1))
    return Demonstration(t=t, positions=X, quaternions=q, gripper=t >= 2.8, name="reach")


@pytest.fixture(scope="module")
def learned():
    demo = _reach_and_lift()
    return (
        learn_multistep_task(demo, OBJECTS),
        learn_multistep_task(demo, OBJECTS, max_path_per_component=None),
    )


def test_a_long_smooth_reach_gets_one_gaussian_per_tenth_of_a_metre(learned):
    floored, plain = learned
    assert len(floored) == len(plain) == 2
    reach, lift = floored
    k_min = math.ceil(_coarse_path_length(reach.demo) / MAX_PATH_PER_COMPONENT)
    assert k_min == 8  # 0.78 m
    assert plain[0].policy.n_components < k_min  # the automatic K (measured 4)
    assert reach.policy.n_components >= k_min
    assert reach.policy.certify().ok
    # the lift (12 cm) is not touched: the same K and the same policy
    assert lift.policy.n_components == plain[1].policy.n_components
    np.testing.assert_array_equal(lift.policy.position.A, plain[1].policy.position.A)


def test_the_coarse_path_ignores_sample_noise():
    clean = _coarse_path_length(_reach_and_lift(noise_m=0.0))
    noisy = _reach_and_lift(noise_m=1e-3)
    assert noisy.path_length() > 1.5 * clean  # 1 mm of noise at 100 Hz
    assert _coarse_path_length(noisy) == pytest.approx(clean, rel=0.05)


@pytest.mark.parametrize("bad", [0.0, -0.1, float("nan"), float("inf")])
def test_max_path_per_component_is_checked(bad):
    with pytest.raises(InvalidInputError, match="max_path_per_component"):
        learn_multistep_task(_reach_and_lift(), OBJECTS, max_path_per_component=bad)

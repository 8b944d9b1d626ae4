"""emp_core.control.recent: ring buffer and percentiles equal to np.percentile to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from emp_core.control.recent import RecentSamples, percentile_sorted
from emp_core.exceptions import InvalidInputError

_QS = (0.0, 1.0, 25.0, 50.0, 99.0, 99.9, 100.0)


def _samples(rng: np.random.Generator, n: int) -> np.ndarray:
    kind = rng.integers(0, 4)
    if kind == 0:
        return rng.random(n) * 10.0
    if kind == 1:  # control gaps: a few values repeated (ties), in ms
        return rng.choice([4.0, 5.0, 5.000000001, 6.0, 10.0], size=n)
    if kind == 2:
        return rng.normal(0.0, 1e6, n)
    return np.round(rng.random(n) * 7.0, 3) * 1e-3


def test_percentile_sorted_is_numpys_to_the_bit():
    rng = np.random.default_rng(19)
    for n in list(range(1, 40)) + [999, 1000, 1001, 4095, 4096]:
        for _ in range(5):
            x = _samples(rng, n)
            s = np.sort(x)
            for q in _QS:
                want = float(np.percentile(x, q))
                assert percentile_sorted(s, q) == want, (n, q)
                assert percentile_sorted(s.tolist(), q) == want, (n, q)


def test_ring_keeps_the_newest():
    r = RecentSamples(4)
    assert len(r) == 0 and r.values().size == 0
    for x in range(1, 7):
        r.append(float(x))
    assert len(r) == 4
    assert sorted(r.values().tolist()) == [3.0, 4.0, 5.0, 6.0]
    assert r.sorted(1e3).tolist() == [3e3, 4e3, 5e3, 6e3]
    v = r.values()
    v[:] = 0.0  # a copy
    assert r.sorted().tolist() == [3.0, 4.0, 5.0, 6.0]


def test_ring_equals_a_deque_over_a_long_stream():
    from collections import deque

    rng = np.random.default_rng(3)
    ring, ref = RecentSamples(1000), deque(maxlen=1000)
    for x in rng.random(2500).tolist():
        ring.append(x)
        ref.append(x)
        if rng.random() < 0.01:
            a = np.array(ref) * 1e3
            s = ring.sorted(1e3)
            for q in (50.0, 99.0):
                assert percentile_sorted(s, q) == float(np.percentile(a, q))
            assert s[-1] == float(a.max())


@pytest.mark.parametrize("bad", [0, -1, 2.5, None])
def test_capacity_must_be_positive(bad):
    with pytest.raises(InvalidInputError):
        RecentSamples(bad)

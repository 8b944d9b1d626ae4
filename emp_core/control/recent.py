"""The newest samples of a stream and their percentiles, cheap enough for a status report.

The policy node's status reports percentiles of its last 1000 control-tick gaps and of up to
4096 reaction times, five times a second. ``np.percentile`` of a ``deque`` cost ~0.2-0.5 ms
per report here (the conversion of the Python floats, numpy's generic quantile machinery);
:class:`RecentSamples` keeps the samples in a numpy ring buffer and :func:`percentile_sorted`
interpolates on the sorted values with numpy's own ``"linear"`` rule, operation for
operation, so the results are ``np.percentile``'s to the last bit
(``tests/test_recent.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

__all__ = ["RecentSamples", "percentile_sorted"]


def percentile_sorted(values: Sequence[float] | NDArray[np.float64], q: float) -> float:
    """``np.percentile(values, q)`` (method ``"linear"``) of ``values`` sorted ascending
    (n >= 1 finite floats; not checked), q in [0, 100].

    numpy's rule: quantile ``q / 100``, virtual index ``(n - 1) * quantile``, its floor ``i``
    (the last value when the index reaches ``n - 1``), ``gamma`` = index - i, and between
    ``a = values[i]`` and ``b = values[i + 1]``: ``a + (b - a) * gamma``, or
    ``b - (b - a) * (1 - gamma)`` when ``gamma >= 0.5``.
    """
    n = len(values)
    virtual = (n - 1) * (q / 100.0)
    if virtual >= n - 1:
        return float(values[n - 1])
    if virtual < 0:
        return float(values[0])
    i = math.floor(virtual)
    gamma = virtual - i
    a, b = float(values[i]), float(values[i + 1])
    diff = b - a
    return b - diff * (1 - gamma) if gamma >= 0.5 else a + diff * gamma


class RecentSamples:
    """The newest ``capacity`` samples (float64), in a ring buffer.

    Parameters
    ----------
    capacity : int
        >= 1 samples kept (the oldest is dropped by :meth:`append` when full).
    """

    def __init__(self, capacity: int) -> None:
        if not (isinstance(capacity, int) and capacity >= 1):
            raise InvalidInputError(f"capacity: expected an int >= 1, got {capacity!r}")
        self._buf: NDArray[np.float64] = np.zeros(int(capacity))
        self._next = 0  # where the next sample goes
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, x: float) -> None:
        """Add one sample (dropping the oldest when full)."""
        i = self._next
        self._buf[i] = x
        self._next = 0 if i + 1 == self._buf.size else i + 1
        if self._n < self._buf.size:
            self._n += 1

    def values(self) -> NDArray[np.float64]:
        """The samples kept (a copy, (n,)), in no particular order."""
        return self._buf[: self._n].copy()

    def sorted(self, scale: float = 1.0) -> NDArray[np.float64]:
        """The samples kept times ``scale``, sorted ascending (a new array, (n,))."""
        v = self._buf[: self._n] * scale if scale != 1.0 else self._buf[: self._n].copy()
        v.sort()
        return v

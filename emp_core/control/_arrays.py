"""Array checks of the impedance modules (:mod:`.impedance`, :mod:`.damping`), worded alike:
``Expected <name> with shape (n,), got ...``; number bounds are :func:`emp_core._validate.positive`."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

__all__ = ["check_vector", "check_matrix"]


def check_vector(x: npt.ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    """``x`` as a finite float array of shape (n,) (a copy)."""
    arr = np.array(x, dtype=float)
    if arr.shape != (n,):
        raise InvalidInputError(
            f"Expected {name} with shape ({n},), got array with shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"Expected a finite {name}, got {arr}")
    return arr


def check_matrix(x: npt.ArrayLike, shape: tuple[int, int], name: str) -> NDArray[np.float64]:
    """``x`` as a finite float array of ``shape`` (a copy)."""
    arr = np.array(x, dtype=float)
    if arr.shape != shape:
        raise InvalidInputError(
            f"Expected {name} with shape {shape}, got array with shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"Expected a finite {name}")
    return arr

"""Input checks of the impedance modules (:mod:`.impedance`, :mod:`.damping`), worded alike:
``Expected <name> with shape (n,), got ...``, ``Expected <name> > 0, got ...``."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core._validate import positive
from emp_core.exceptions import InvalidInputError

__all__ = ["check_vector", "check_matrix", "check_bound"]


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


def check_bound(
    x: float, name: str, *, allow_zero: bool = False, allow_inf: bool = False
) -> float:
    """:func:`emp_core._validate.positive`, with the message ``Expected <name> > 0`` (``>= 0``
    with ``allow_zero``) the impedance gains have always used."""
    try:
        return positive(x, name, allow_zero=allow_zero, allow_inf=allow_inf)
    except InvalidInputError:
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidInputError(f"Expected {name} {bound}, got {x}") from None

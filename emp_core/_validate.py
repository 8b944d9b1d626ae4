"""Argument checks shared by every package: read-only arrays, positive numbers, mapping keys.

One implementation of each check, so that every module words the same mistake the same way.
The error class is a parameter: a scene file raises its ``SceneError``, a graph file its
``GraphError``, everything else :class:`~emp_core.exceptions.InvalidInputError`.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Collection, Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from .exceptions import InvalidInputError

__all__ = ["check_keys", "positive", "readonly"]


def readonly(a: npt.ArrayLike, dtype: npt.DTypeLike | None = None) -> NDArray[Any]:
    """A read-only copy of ``a`` (as ``dtype`` when given): value objects hand out arrays nobody
    can change behind their back."""
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


def positive(
    value: float,
    name: str,
    *,
    unit: str = "",
    allow_zero: bool = False,
    allow_inf: bool = False,
    error: type[Exception] = InvalidInputError,
) -> float:
    """``value`` as a float if it is > 0 (>= 0 with ``allow_zero``; +inf only with ``allow_inf``).

    Raises ``error`` naming the parameter, its unit, the bound and the bad value otherwise (NaN
    included), e.g. ``Expected a positive dt [s] (dt > 0, finite), got 0.0``.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    ok = not math.isnan(v) and (v > 0.0 or (allow_zero and v == 0.0))
    if ok and math.isinf(v) and not allow_inf:
        ok = False
    if not ok:
        kind, bound = ("non-negative", ">= 0") if allow_zero else ("positive", "> 0")
        unit_text = f" [{unit}]" if unit else ""
        finite = "" if allow_inf else ", finite"
        raise error(f"Expected a {kind} {name}{unit_text} ({name} {bound}{finite}), got {value!r}")
    return v


def check_keys(
    data: Any,
    allowed: Collection[str],
    where: str,
    *,
    error: type[Exception] = InvalidInputError,
) -> None:
    """Raise ``error`` unless ``data`` is a mapping whose keys are all in ``allowed``.

    The message names ``where`` (e.g. a file and the entry in it), the unknown key, the closest
    allowed key when one is close (a typo), and the allowed keys.
    """
    if not isinstance(data, Mapping):
        raise error(f"{where}: expected a mapping, got {type(data).__name__}")
    names = sorted(allowed)
    unknown = sorted(str(k) for k in data if k not in allowed)
    if unknown:
        hint = difflib.get_close_matches(unknown[0], names, n=1)
        suggestion = f"; did you mean {hint[0]!r}?" if hint else ""
        raise error(f"{where}: unknown keys {unknown}{suggestion} (allowed: {', '.join(names)})")

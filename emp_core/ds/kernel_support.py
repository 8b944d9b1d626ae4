"""What the compiled-kernel modules share outside their kernels (plain Python: editing it
does not invalidate any kernel's disk cache).

:func:`import_numba` -- numba, or None (``EMP_NUMBA=0``, or not installed);
:func:`compile_or_fall_back` -- a module's kernels, or None (its numpy code) with a warning when
this numba cannot compile them; :func:`contiguous` -- an array as the kernels take it.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from types import ModuleType
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = ["import_numba", "compile_or_fall_back", "contiguous"]

_T = TypeVar("_T")


def import_numba() -> ModuleType | None:
    """The numba module, or None: with ``EMP_NUMBA=0`` in the environment (every kernel off,
    the numpy code runs) or when numba is not installed."""
    if os.environ.get("EMP_NUMBA", "1") == "0":
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba


def compile_or_fall_back(compile_kernels: Callable[[], _T], what: str, instead: str) -> _T | None:
    """``compile_kernels()``, or None with a RuntimeWarning "``what`` are off (the error);
    ``instead``" when it raises (e.g. a numba release that changed an internal a kernel
    uses): the caller then runs its numpy code, which is always there."""
    try:
        return compile_kernels()
    except Exception as exc:  # noqa: BLE001 - any numba failure: the numpy code, and say so
        warnings.warn(
            f"{what} are off ({type(exc).__name__}: {exc}); {instead}",
            RuntimeWarning,
            stacklevel=3,
        )
        return None


def contiguous(a: NDArray[Any], dtype: type = np.float64) -> NDArray[Any]:
    """``a`` as the kernels take it: C-contiguous of ``dtype`` (a copy only when needed)."""
    if a.dtype == dtype and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=dtype)

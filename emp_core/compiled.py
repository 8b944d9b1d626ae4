"""The optional compiled (numba) kernels, all of them: compile them into their disk cache now.

Run once after installing (``make`` does it; ``python -m emp_core.compiled``): each kernel
module compiles on first import (or first call) and caches the machine code next to its
source (``cache=True``; numba falls back to a per-user cache directory when the install is
read-only). Without this, the first process to import a module pays its compile -- tens of
seconds of CPU -- in the middle of a node start or a test's time-out.

Without numba, or with ``EMP_NUMBA=0``, every module uses its numpy code and this does
nothing but import them.
"""

from __future__ import annotations

import importlib
import time

__all__ = ["KERNEL_MODULES", "warm_up_all"]

#: Every module of the package that defines numba kernels (``tests/test_compiled.py`` checks
#: that the list is complete).
KERNEL_MODULES = (
    "emp_core.ds.kernel_blocks",
    "emp_core.ds.ipm_kernels",
    "emp_core.ds.mixture_kernels",
    "emp_core.adapt.edit_kernels",
    "emp_core.control.impedance_kernel",
    "emp_core.robot.dynamics_kernel",
    "emp_core.control.tick_kernel",
    "emp_core.ds.serve_kernels",
)


def warm_up_all() -> dict[str, float]:
    """Import every kernel module and call its ``warm_up()`` if it has one (lazily compiled
    kernels); returns module -> seconds it took."""
    out: dict[str, float] = {}
    for name in KERNEL_MODULES:
        t0 = time.perf_counter()
        module = importlib.import_module(name)
        warm = getattr(module, "warm_up", None)
        if callable(warm):
            warm()
        out[name] = time.perf_counter() - t0
    return out


def main() -> int:
    for name, seconds in warm_up_all().items():
        print(f"{name}: {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

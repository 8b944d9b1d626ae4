"""The list of compiled-kernel modules that ``make`` warms is complete, and warming works."""

from __future__ import annotations

import re
from pathlib import Path

from emp_core.compiled import KERNEL_MODULES, warm_up_all

ROOT = Path(__file__).resolve().parents[1]


def test_every_module_with_numba_kernels_is_warmed():
    found = set()
    for pkg in ("emp_core", "emp_perception", "emp_ros", "sim"):
        for path in (ROOT / pkg).rglob("*.py"):
            if re.search(r"\bnjit\b", path.read_text(encoding="utf-8")):
                found.add(".".join(path.relative_to(ROOT).with_suffix("").parts))
    found.discard("emp_core.compiled")
    assert found == set(KERNEL_MODULES)


def test_warm_up_all_imports_every_module():
    took = warm_up_all()
    assert set(took) == set(KERNEL_MODULES) and all(t >= 0.0 for t in took.values())

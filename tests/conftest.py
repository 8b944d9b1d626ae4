"""Shared pytest fixtures.

``datasets_dir``: the shared data sets (``$EMP_DATASETS`` or ``<repo>/../shared/datasets``);
tests that need them skip with a clear reason when they are absent.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "SHM")
os.environ.setdefault("MPLBACKEND", "Agg")
# tiny linear-algebra problems everywhere: threaded BLAS only adds contention on 2 cores
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def find_datasets_dir() -> Path | None:
    env = os.environ.get("EMP_DATASETS")
    cand = Path(env) if env else REPO_ROOT.parent / "shared" / "datasets"
    return cand if cand.is_dir() else None


@pytest.fixture(scope="session")
def datasets_dir() -> Path:
    d = find_datasets_dir()
    if d is None:
        pytest.skip(
            "shared datasets not found: set EMP_DATASETS or place them at ../shared/datasets"
        )
    return d

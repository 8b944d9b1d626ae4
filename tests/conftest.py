"""Shared pytest fixtures.

``datasets_dir``: the data sets, found by :func:`emp_core.data.datasets.require_datasets_dir`
(``$EMP_DATASETS``, else the repository's ``data/``). They ship with the repository, so a
test that needs them fails (it does not skip) when they are missing. Every test that uses
the fixture carries the ``data`` marker (``-m "not data"`` leaves them out).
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


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if "datasets_dir" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.data)


@pytest.fixture(scope="session")
def datasets_dir() -> Path:
    from emp_core.data.datasets import require_datasets_dir
    from emp_core.exceptions import PolicyFileError

    try:
        return require_datasets_dir()
    except PolicyFileError as exc:
        pytest.fail(str(exc), pytrace=False)

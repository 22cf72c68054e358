"""Shared fixtures: the real environment maps in ../shared/data, when present.

The suite runs in parallel worker processes (pytest-xdist, ``-n auto --dist
loadfile`` in pyproject.toml: each test file stays in one worker, so its
module fixtures are built once); ``python -m pytest -n 0`` runs it in one
process.  The workers share the numba cache beside the sources; lightprobe's
kernels save into it under a lock (``lightprobe.kernels.PrebuiltFirst``).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

#: At most this many workers for ``-n auto``: each holds its own kernels and
#: plans (up to about 1.7 GB for the heaviest files), and every kernel runs
#: threads over all cores already.
MAX_AUTO_WORKERS = 4


def pytest_xdist_auto_num_workers(config) -> int:
    """``-n auto``: one worker per available core, at most ``MAX_AUTO_WORKERS``
    (``PYTEST_XDIST_AUTO_NUM_WORKERS`` still decides where it is set)."""
    env = os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS")
    if env:
        return int(env)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(cores or 1, MAX_AUTO_WORKERS))


@pytest.fixture
def shared_data() -> Path:
    """The shared data folder (``../shared/data`` from the repository root), or skip."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared test data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture(autouse=True, scope="session")
def _plan_cache(tmp_path_factory):
    """Keep the tests' plans out of the user's cache (and start from an empty one)."""
    old = os.environ.get("LIGHTPROBE_CACHE")
    os.environ["LIGHTPROBE_CACHE"] = str(tmp_path_factory.mktemp("plans"))
    yield
    if old is None:
        os.environ.pop("LIGHTPROBE_CACHE", None)
    else:
        os.environ["LIGHTPROBE_CACHE"] = old

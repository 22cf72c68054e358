"""Shared fixtures: the real environment maps in ../shared/data, when present.

The suite runs in parallel worker processes (pytest-xdist, ``-n auto --dist
loadfile`` in pyproject.toml: each test file stays in one worker, so its
module fixtures are built once); ``python -m pytest -n 0`` runs it in one
process.  The workers share the numba cache beside the sources, and their
saves into it are serialised here (see ``_serialise_numba_cache_saves``).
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
    return max(1, min(len(os.sched_getaffinity(0)), MAX_AUTO_WORKERS))


def _serialise_numba_cache_saves() -> None:
    """Take an exclusive lock on the cache folder around numba's cache save.

    numba saves a compiled signature by reading the function's index, picking
    the first free data file name ``<function>.<n>.nbc``, and rewriting the
    index, with no lock (numba issues #4807, #10128).  Two workers compiling
    *different* signatures of one kernel at once both pick the same ``n``;
    the index then names one signature and the data file holds the other's
    machine code, which a later process loads for the wrong types.  Under the
    lock the second save reads the first one's index and takes ``n + 1``.
    Loads need no lock: numba writes every file to a temporary name and
    renames it into place, and a load that finds an index entry before its
    data file falls back to compiling.
    """
    import fcntl

    from numba.core import caching

    save = caching.IndexDataCacheFile.save
    if getattr(save, "_lightprobe_locked", False):
        return

    def locked_save(self, key, data):
        with open(os.path.join(self._cache_path, ".numba-save.lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
            return save(self, key, data)

    locked_save._lightprobe_locked = True
    caching.IndexDataCacheFile.save = locked_save


def pytest_configure(config) -> None:
    _serialise_numba_cache_saves()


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

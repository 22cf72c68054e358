"""Shared fixtures: the real environment maps in ../shared/data, when present.

The suite runs in parallel worker processes (pytest-xdist, ``-n auto --dist
loadfile`` in pyproject.toml: each test file stays in one worker, so its
module fixtures are built once, and a few files that compile the same kernels
stay in one worker together, ``GROUPS``; the slowest start first,
``SLOWEST_FIRST``); ``python -m pytest -n 0`` runs it in one process.  The
workers share the numba cache beside the sources; lightprobe's kernels save
into it under a lock (``lightprobe.kernels.PrebuiltFirst``).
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


#: The files that took longest in a cold CI run (fresh numba cache beside
#: the install's prebuilt kernels, 2 cores), longest first: the workers start
#: on these, so that no long file is left running alone at the end.  A file
#: not listed runs after them, files with more tests first.
SLOWEST_FIRST = (
    "tests/test_prefilter.py",
    "reference",
    "stream",
    "tests/test_prefilter_source.py",
    "tests/test_tools.py",
    "tests/fuzz/test_fuzz_plancache.py",
    "tests/test_batch.py",
    "tests/test_prebuild.py",
    "tests/test_irradiance.py",
    "tests/test_cli.py",
    "tests/test_fault_injection.py",
    "tests/test_viewer.py",
    "tests/fuzz/test_fuzz_images.py",
    "tests/test_projections.py",
    "tests/test_bench_scripts.py",
    "tests/test_resample.py",
)

#: Files that compile the same kernels the install does not prebuild (the
#: path-traced reference, the streamed conversion): each group runs in one
#: worker, one file after another, so those kernels compile once, not once in
#: each worker at the same time.
GROUPS = {
    "tests/test_reference.py": "reference",
    "tests/test_render_scene.py": "reference",
    "tests/test_lights.py": "reference",
    "tests/test_sampling.py": "reference",
    "tests/test_progress.py": "reference",
    "tests/test_stream.py": "stream",
    "tests/test_stream_rips.py": "stream",
    "tests/test_tiled.py": "stream",
    "tests/test_stream_area.py": "stream",
}


def work_unit(nodeid: str) -> str:
    """What one worker runs whole: the test's file, or the file's group."""
    path = nodeid.split("::", 1)[0]
    return GROUPS.get(path, path)


def pytest_collection_modifyitems(session, config, items) -> None:
    """The slowest work units first (``SLOWEST_FIRST``), then the others, larger
    first; each unit's tests together and in their own order."""
    units: dict[str, list] = {}
    for item in items:
        units.setdefault(work_unit(item.nodeid), []).append(item)
    rank = {unit: i for i, unit in enumerate(SLOWEST_FIRST)}
    order = sorted(units, key=lambda u: (rank.get(u, len(rank)), -len(units[u])))
    items[:] = [item for unit in order for item in units[unit]]


@pytest.hookimpl(tryfirst=True)
def pytest_xdist_make_scheduler(config, log):
    """``--dist loadfile`` by :func:`work_unit`, in the order of the collection
    (``pytest_collection_modifyitems``) rather than by number of tests."""
    if config.getvalue("dist") != "loadfile":
        return None
    from xdist.scheduler import LoadFileScheduling

    class Scheduling(LoadFileScheduling):
        def _split_scope(self, nodeid: str) -> str:
            return work_unit(nodeid)

    config.option.loadscopereorder = False
    return Scheduling(config, log)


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

"""numba's on-disk cache of lightprobe's kernels is keyed by all their sources.

A kernel inlines functions from sibling modules (the projection switch is
compiled into every resampling kernel), while numba keys a cached kernel by
its own file alone: after an edit to a sibling only, the stale machine code
was loaded (a new projection resampled with the old switch).
"""

import importlib
import pkgutil
import shutil
from pathlib import Path

import numba
import pytest

import lightprobe.kernels as kernels


def _cached_dispatchers():
    for info in pkgutil.iter_modules(kernels.__path__):
        module = importlib.import_module(f"lightprobe.kernels.{info.name}")
        for value in vars(module).values():
            if isinstance(value, numba.core.registry.CPUDispatcher) and value._cache is not None:
                impl = getattr(value._cache, "_impl", None)
                if impl is not None:
                    yield value, impl


def test_every_cached_kernel_is_stamped_by_the_whole_package():
    found = list(_cached_dispatchers())
    assert len(found) > 10
    stamp = kernels.package_stamp(Path(kernels.__file__).parent, kernels.COMPILED_IN)
    for dispatcher, impl in found:
        locator = impl._locator
        assert type(locator).__name__.startswith("Lightprobe"), dispatcher
        assert locator.get_source_stamp() == stamp, dispatcher


def test_the_stamp_changes_with_any_module_of_the_package(tmp_path):
    folder = tmp_path / "kernels"
    shutil.copytree(
        Path(kernels.__file__).parent, folder, ignore=shutil.ignore_patterns("__pycache__")
    )
    before = kernels.package_stamp(folder)
    assert kernels.package_stamp(folder) == before
    (folder / "projections.py").write_text((folder / "projections.py").read_text() + "\n# edit\n")
    assert kernels.package_stamp(folder) != before
    (folder / "new_module.py").write_text("X = 1\n")
    assert len({before, kernels.package_stamp(folder)}) == 2


def test_the_stamp_covers_the_constants_the_kernels_compile_in(tmp_path):
    """The projection kind codes live outside the package but are frozen into
    every kernel that switches on them: a change to them must recompile."""
    assert any(p.name == "kinds.py" and p.is_file() for p in kernels.COMPILED_IN)
    folder = Path(kernels.__file__).parent
    kinds = tmp_path / "kinds.py"
    kinds.write_text(kernels.COMPILED_IN[0].read_text())
    before = kernels.package_stamp(folder, (kinds,))
    assert before != kernels.package_stamp(folder)
    kinds.write_text(kinds.read_text().replace("range(7)", "range(1, 8)"))
    assert kernels.package_stamp(folder, (kinds,)) != before


def _outside_module(folder: Path, name: str):
    """A module ``name`` in ``folder``, outside the package, with one cached
    numba function ``f(x) = x + 1``."""
    source = folder / f"{name}.py"
    source.write_text("import numba\n\n@numba.njit(cache=True)\ndef f(x):\n    return x + 1\n")
    spec = importlib.util.spec_from_file_location(name, source)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_functions_outside_the_package_keep_numba_s_own_locators(tmp_path):
    module = _outside_module(tmp_path, "elsewhere")
    assert not type(module.f._cache._impl._locator).__name__.startswith("Lightprobe")


def test_every_cached_kernel_looks_in_the_prebuilt_folder_first():
    found = list(_cached_dispatchers())
    for dispatcher, _ in found:
        assert isinstance(dispatcher._cache, kernels.PrebuiltFirst), dispatcher
    if kernels.PREBUILT.is_dir() and kernels.prebuilt_wanted():
        assert all(d._cache._prebuilt is not None for d, _ in found)


def test_functions_outside_the_package_never_look_in_the_prebuilt_folder(tmp_path):
    module = _outside_module(tmp_path, "elsewhere2")
    assert module.f._cache._prebuilt is None
    assert module.f(1) == 2


def _lock_is_held(folder) -> bool:
    """Whether another open file description holds the save lock of ``folder``."""
    fcntl = pytest.importorskip("fcntl")
    with open(Path(folder) / kernels.SAVE_LOCK, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
        return False


def test_a_save_holds_the_cache_folder_lock(monkeypatch):
    # numba's save reads the index, names the data file after its length and
    # rewrites it, unlocked: two processes saving at once could index one
    # signature's key with the other's machine code.  Ours saves under a lock.
    cache = next(_cached_dispatchers())[0]._cache
    seen = []
    monkeypatch.setattr(
        cache, "_save_overload", lambda sig, data: seen.append(_lock_is_held(cache._cache_path))
    )
    cache.save_overload(None, None)
    assert seen == [True]
    assert not _lock_is_held(cache._cache_path)  # released after the save


def test_functions_outside_the_package_save_as_numba_does(tmp_path, monkeypatch):
    module = _outside_module(tmp_path, "elsewhere3")
    cache = module.f._cache
    seen = []
    monkeypatch.setattr(
        cache, "_save_overload", lambda sig, data: seen.append(_lock_is_held(cache._cache_path))
    )
    cache.save_overload(None, None)
    assert seen == [False]

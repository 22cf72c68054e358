"""Numba kernels: the only place with ``@njit``.  They know nothing of files,
projections or the CLI; they move numbers between arrays laid out by the
callers in :mod:`lightprobe.resample`.
"""

import functools
import hashlib
import os
from pathlib import Path

import numba as nb
from numba.core import caching, dispatcher, event

from .. import notices

try:
    import fcntl
except ImportError:  # Windows: numba's own unlocked saves
    fcntl = None

_HERE = Path(__file__).resolve().parent
#: Modules outside the package whose values the kernels compile in as constants.
COMPILED_IN = (_HERE.parent / "projections" / "kinds.py",)


def package_stamp(folder: Path, extra: tuple[Path, ...] = ()) -> bytes:
    """SHA-256 over the sources of every module in ``folder`` and of ``extra``, by name.

    numba keys a cached kernel by its own file's contents only, but the
    kernels here inline functions from their sibling modules (the projection
    switch of :mod:`.projections` is compiled into every resampling kernel):
    after a change to a sibling alone, numba would load the stale machine
    code.  Keying every kernel of the package by all of its sources makes any
    change recompile them all, once.  ``extra`` are the modules whose globals
    the kernels freeze at compile time (:data:`COMPILED_IN`: the projection
    kind codes).
    """
    files = sorted(folder.glob("*.py")) + list(extra)
    return _stamp(tuple((str(f), *_mtime_size(f)) for f in files))


def _mtime_size(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_mtime_ns, st.st_size


@functools.cache
def _stamp(files: tuple) -> bytes:
    digest = hashlib.sha256()
    for name, _, _ in files:
        digest.update(Path(name).name.encode() + b"\0" + Path(name).read_bytes())
    return digest.digest()


def _package_locator(base):
    """``base`` (one of numba's cache locators) for this package's kernels only,
    stamped by :func:`package_stamp`."""

    class Locator(base):
        @classmethod
        def from_function(cls, py_func, py_file):
            if Path(py_file).resolve().parent != _HERE:
                return None
            return super().from_function(py_func, py_file)

        def get_source_stamp(self):
            return package_stamp(_HERE, COMPILED_IN)

    Locator.__name__ = Locator.__qualname__ = f"Lightprobe{base.__name__}"
    return Locator


_BASES = (
    caching.UserProvidedCacheLocator,
    caching.InTreeCacheLocator,
    caching.UserWideCacheLocator,
)
if not any(c.__name__.startswith("Lightprobe") for c in caching.CacheImpl._locator_classes):
    caching.CacheImpl._locator_classes[:0] = [_package_locator(b) for b in _BASES]

#: Machine code compiled when the package was installed (by the build backend,
#: ``python -m lightprobe.warmup``): numba cache files of this package's
#: kernels, read only, tried before the locators above.
PREBUILT = _HERE / "_prebuilt"
#: The lock file that serialises saves into a cache folder (:class:`PrebuiltFirst`).
SAVE_LOCK = ".lightprobe-save.lock"


def prebuilt_wanted() -> bool:
    """Whether kernels are looked up in :data:`PREBUILT` first: not when
    ``LIGHTPROBE_PREBUILT=off`` (what the prebuild itself sets, and a way to
    measure the JIT alone)."""
    return os.environ.get("LIGHTPROBE_PREBUILT", "").lower() != "off"


class PrebuiltFirst(caching.FunctionCache):
    """numba's per-function disk cache, which for this package's kernels first
    tries :data:`PREBUILT`.

    An entry there is used only where numba's own index would use it: the
    same numba version, the package stamp (:func:`package_stamp`), the
    kernel's bytecode, its argument types and the CPU (name and features) all
    equal.  Anything else (another CPU, an edited kernel, a type the prebuild
    did not compile, an unreadable file) falls through to the usual
    locators, which load and save as before; nothing is ever written to
    :data:`PREBUILT` at run time.

    Saves into the usual cache hold an exclusive lock on its folder
    (:data:`SAVE_LOCK`).  numba saves a signature by reading the kernel's
    index, naming the data file after the index's length and rewriting the
    index, without a lock: two processes (batch workers, test workers)
    saving two signatures of one kernel at once pick the same data file, and
    the index can then name machine code compiled for the other signature.
    Under the lock the second save reads the first one's index.  Loads need
    none: numba writes each file under a temporary name and renames it.
    """

    def __init__(self, py_func):
        super().__init__(py_func)
        self._prebuilt = None
        if isinstance(self._impl.locator, _LOCATORS) and prebuilt_wanted() and PREBUILT.is_dir():
            self._prebuilt = caching.IndexDataCacheFile(
                cache_path=str(PREBUILT),
                filename_base=self._impl.filename_base,
                source_stamp=self._impl.locator.get_source_stamp(),
            )

    def _load_overload(self, sig, target_context):
        if self._enabled and self._prebuilt is not None:
            try:
                data = self._prebuilt.load(self._index_key(sig, target_context.codegen()))
                if data is not None:
                    return self._impl.rebuild(target_context, data)
            except Exception:  # a damaged or foreign file: the usual cache, or the JIT
                pass
        return super()._load_overload(sig, target_context)

    def save_overload(self, sig, data):
        if fcntl is None or not isinstance(self._impl.locator, _LOCATORS):
            return super().save_overload(sig, data)
        with self._guard_against_spurious_io_errors():
            self._impl.locator.ensure_cache_path()
            with open(os.path.join(self._cache_path, SAVE_LOCK), "a") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
                self._save_overload(sig, data)


_LOCATORS = tuple(
    c for c in caching.CacheImpl._locator_classes if c.__name__.startswith("Lightprobe")
)
# njit(cache=True) makes its cache with the name from numba.core.dispatcher.
if dispatcher.FunctionCache.__name__ in ("FunctionCache", "PrebuiltFirst"):
    dispatcher.FunctionCache = PrebuiltFirst


def thread_count() -> int:
    """How many threads numba's parallel kernels, and the renderer's pool of
    serial ones, run on now (``numba.set_num_threads`` sets it)."""
    return nb.get_num_threads()


class _CompileListener(event.Listener):
    """Tells :mod:`lightprobe.notices` when numba compiles a kernel: its
    ``numba:compile`` event fires only on a cache miss."""

    def on_start(self, ev) -> None:
        notices.first_compile()

    def on_end(self, ev) -> None:
        pass


_listener: _CompileListener | None = None


def listen_for_compiles() -> None:
    """Register the listener (once) while a first-compile notice is wanted."""
    global _listener
    if _listener is None and notices.wanted():
        _listener = _CompileListener()
        event.register("numba:compile", _listener)


listen_for_compiles()

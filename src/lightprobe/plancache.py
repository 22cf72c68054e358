"""Plans kept on disk between processes, so a repeated conversion skips building one.

A plan (see :mod:`lightprobe.resample`) depends only on geometry, and for a
2k lat-long to a 512 cube it takes seconds to build and ~37 MB to
keep.  Like numba's compiled kernels, plans are cached on disk: one folder
of ``.npy`` files per plan, memory-mapped on load, under
``$LIGHTPROBE_CACHE`` (default ``~/.cache/lightprobe/plans``; ``off``
disables it), the least recently used removed beyond
``$LIGHTPROBE_CACHE_MAX`` bytes (default 2 GiB).  Small plans are not worth
a file and stay in memory only.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

#: Plans with fewer output texels than this are not written to disk (a 128² disc
#: or a 64² cube is; building one takes 0.1–0.5 s, reading it back milliseconds).
MIN_TEXELS = 1 << 14
_FORMAT = 4  # 4: a CSR head marks rows without rebase entries


def cache_dir() -> Path | None:
    """The plan folder, or None when caching is off."""
    where = os.environ.get("LIGHTPROBE_CACHE", "")
    if where.lower() == "off":
        return None
    return Path(where) if where else Path.home() / ".cache" / "lightprobe" / "plans"


def _code_digest() -> str:
    """Digest of the code a plan comes from: a changed algorithm never reads old plans.

    Only the files the plan builder runs are hashed, so edits elsewhere in the
    kernels (lighting, rendering) keep the cached plans valid.
    """
    here = Path(__file__).parent
    files = [
        here / "resample.py",
        here / "kernels" / "plan.py",
        here / "kernels" / "projections.py",
        here / "kernels" / "resample.py",
        *sorted((here / "projections").glob("*.py")),
    ]
    h = hashlib.sha1()
    for f in files:
        h.update(f.read_bytes())
    return h.hexdigest()


_CODE = _code_digest()


def key(*parts) -> str:
    """A file-system-safe digest of everything a plan depends on, code included."""
    return hashlib.sha1(repr((_FORMAT, _CODE, *parts)).encode()).hexdigest()


def load(name: str, names: tuple[str, ...]) -> dict | None:
    """The cached plan's arrays ``names`` and its scalars, memory-mapped, or None."""
    root = cache_dir()
    folder = root / name if root else None
    if folder is None or not (folder / "meta.json").exists():
        return None
    try:
        meta = json.loads((folder / "meta.json").read_text())
        arrays = {a: np.load(folder / f"{a}.npy", mmap_mode="r") for a in names}
    except (OSError, ValueError):
        return None
    os.utime(folder)  # least recently used first out
    return {**arrays, **meta}


def store(name: str, arrays: dict, meta: dict) -> None:
    """Write a plan atomically (a temporary folder, then a rename); errors are ignored."""
    root = cache_dir()
    if root is None:
        return
    try:
        root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=root))
        for a, v in arrays.items():
            np.save(tmp / f"{a}.npy", np.ascontiguousarray(v))
        (tmp / "meta.json").write_text(json.dumps(meta))
        try:
            os.replace(tmp, root / name)
        except OSError:  # another process stored it first
            shutil.rmtree(tmp, ignore_errors=True)
        _trim(root)
    except OSError:
        return


def _trim(root: Path) -> None:
    limit = int(os.environ.get("LIGHTPROBE_CACHE_MAX", 2 << 30))
    entries = []
    for folder in root.iterdir():
        if folder.is_dir() and not folder.name.startswith("."):
            size = sum(f.stat().st_size for f in folder.iterdir())
            entries.append((folder.stat().st_mtime, size, folder))
    total = sum(e[1] for e in entries)
    for _, size, folder in sorted(entries):
        if total <= limit:
            break
        shutil.rmtree(folder, ignore_errors=True)
        total -= size

"""Plans kept on disk between processes, so a repeated conversion skips building one.

A plan (see :mod:`lightprobe.resample`) depends only on geometry, and for a
2k lat-long to a 512 cube it takes seconds to build and ~37 MB to
keep.  Like numba's compiled kernels, plans are cached on disk: one folder
of ``.npy`` files per plan under ``$LIGHTPROBE_CACHE`` (default
``~/.cache/lightprobe/plans``; ``off`` disables it), the least recently used
removed beyond ``$LIGHTPROBE_CACHE_MAX`` bytes (default 2 GiB; a byte count
or a size like ``500M`` or ``2G``).  Small plans are not worth a file and
stay in memory only.

Nothing on disk is trusted.  ``meta.json`` records each array's size, dtype,
shape and CRC-32 (:func:`checksum`), and an entry is read into the
process's own memory (not memory-mapped: a file changed or truncated later
cannot reach a kernel) and checked against it; :mod:`lightprobe.resample` then checks every index
against the source before a kernel sees one.  A damaged entry raises
:class:`Damaged` and is replaced by :func:`store`, with one warning line.
An entry is written into a temporary folder and renamed into place, so a
reader sees a whole entry or none, whatever happens to the writer;
temporary folders a killed writer left behind are removed later.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import re
import shutil
import stat
import tempfile
import time
import warnings
from io import BytesIO
from pathlib import Path
from zlib import crc32

import numpy as np

from .errors import LightprobeWarning

#: Plans with fewer output texels than this are not written to disk (a 128² disc
#: or a 64² cube is; building one takes 0.1–0.5 s, reading it back milliseconds).
MIN_TEXELS = 1 << 14
_FORMAT = 6  # 6: meta.json holds each array's size, dtype, shape and CRC-32 (5: SHA-1)
_DEFAULT_MAX = 2 << 30
#: A temporary folder older than this (seconds) belongs to a writer that died.
_STALE = 3600.0
_TMP, _TRASH = ".tmp-", ".trash-"
_META_MAX = 1 << 16  # a meta.json larger than this is not one we wrote
#: What was already said once in this process (an unusable folder, a bad limit).
_said: set[str] = set()


class Damaged(Exception):
    """A cache entry that cannot be used as it is; the message says what is wrong."""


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


def _warn_once(topic: str, message: str) -> None:
    """Warn with ``message`` unless something was already said about ``topic``."""
    if topic not in _said:
        _said.add(topic)
        warnings.warn(message, LightprobeWarning, stacklevel=3)


def _root() -> Path | None:
    """The plan folder when caching is on and it is, or can become, a folder."""
    root = cache_dir()
    if root is not None and root.exists() and not root.is_dir():
        _warn_once(
            str(root), f"LIGHTPROBE_CACHE={root} is not a folder: plans are not kept on disk"
        )
        return None
    return root


def load(name: str, names: tuple[str, ...]) -> dict | None:
    """The cached plan's arrays ``names`` (read-only, in memory) and its scalars.

    Returns
    -------
    dict or None
        None when there is no such entry (or caching is off).

    Raises
    ------
    Damaged
        The entry exists but does not match what its ``meta.json`` records
        (or that is not one this version wrote).
    """
    opened = _open_entry(name)
    if opened is None:
        return None
    folder, fd = opened
    try:
        meta = _read_meta(fd, folder)
        if set(meta["arrays"]) != set(names):
            raise Damaged(f"{folder / 'meta.json'} lists arrays {sorted(meta['arrays'])}")
        arrays = dict(zip(names, _read_arrays(fd, folder, names, meta["arrays"]), strict=True))
    except Damaged:
        if _vanished(fd, folder):  # another process removed or replaced it meanwhile
            return None
        raise
    finally:
        os.close(fd)
    try:
        os.utime(folder)  # least recently used first out
    except OSError:
        pass  # a read-only cache is still read
    return {**meta["scalars"], **arrays}


def shapes(name: str) -> dict | None:
    """The shapes ``meta.json`` of entry ``name`` records for its arrays, without
    reading them (what a caller sizes its work by before it loads the entry),
    or None when there is no such entry, caching is off, or the record is
    not one this version wrote (:func:`load` then says what is wrong)."""
    try:
        opened = _open_entry(name)
    except Damaged:
        return None
    if opened is None:
        return None
    folder, fd = opened
    try:
        arrays = _read_meta(fd, folder)["arrays"]
        out = {a: tuple(r.get("shape")) for a, r in arrays.items()}
    except (Damaged, TypeError):
        return None
    finally:
        os.close(fd)
    ok = all(type(d) is int and d >= 0 for s in out.values() for d in s)
    return out if ok else None


def _open_entry(name: str) -> tuple[Path, int] | None:
    """Entry ``name``'s folder and a descriptor open on it, or None when caching
    is off or there is no such entry.

    Raises
    ------
    Damaged
        Something other than a folder is there.
    """
    root = _root()
    if root is None:
        return None
    folder = root / name
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NONBLOCK)
    except OSError:  # missing (the usual case), or not a folder: nothing to read
        if folder.exists() or folder.is_symlink():
            raise Damaged(f"{folder} is not a folder") from None
        return None
    return folder, fd


def _vanished(fd: int, folder: Path) -> bool:
    """Whether the entry open as ``fd`` is no longer the one at ``folder``."""
    try:
        return os.stat(folder).st_ino != os.fstat(fd).st_ino
    except OSError:
        return True


def _read(fd: int, folder: Path, file: str, limit: int) -> bytes:
    """The bytes of ``file`` in the entry open as ``fd``, refused beyond ``limit``.

    Only a regular file is read: a link, a FIFO (whose open would wait for a
    writer) or a device is refused without waiting.
    """
    try:
        f = os.open(file, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK, dir_fd=fd)
    except FileNotFoundError:
        raise Damaged(f"{folder / file} is missing") from None
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise Damaged(f"{folder / file} is a symbolic link") from None
        raise Damaged(f"{folder / file} cannot be read ({e.strerror})") from None
    with open(f, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise Damaged(f"{folder / file} is not a regular file")
        size = st.st_size
        if size > limit:
            raise Damaged(f"{folder / file} holds {size} bytes, more than the {limit} expected")
        try:
            data = fh.read(size + 1)  # more than fstat said: it grew meanwhile
        except OSError as e:
            raise Damaged(f"{folder / file} cannot be read ({e.strerror})") from None
    return data


def _read_meta(fd: int, folder: Path) -> dict:
    """``meta.json`` of the entry open as ``fd``, checked for the fields this version writes."""
    path = folder / "meta.json"
    try:
        meta = json.loads(_read(fd, folder, "meta.json", _META_MAX))
    except (ValueError, RecursionError):  # not JSON, not UTF-8, nested too deep
        raise Damaged(f"{path} is not valid JSON") from None
    ok = (
        isinstance(meta, dict)
        and meta.get("format") == _FORMAT
        and isinstance(meta.get("scalars"), dict)
        and isinstance(meta.get("arrays"), dict)
        and all(isinstance(v, dict) for v in meta["arrays"].values())
    )
    if not ok:
        raise Damaged(f"{path} is not a format-{_FORMAT} plan record")
    return meta


#: Entries above this many bytes are read and checked on two threads.
_PARALLEL_BYTES = 8 << 20


def _read_arrays(fd: int, folder: Path, names, records: dict) -> list[np.ndarray]:
    """Arrays ``names`` of the entry open as ``fd`` (:func:`_read_array`), a large
    entry's on two threads: the read and the CRC release the GIL
    (bench/README.md, "Whole process")."""
    total = sum(r.get("bytes", 0) for r in records.values() if isinstance(r.get("bytes"), int))
    if total < _PARALLEL_BYTES or len(names) < 2:
        return [_read_array(fd, folder, a, records[a]) for a in names]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(lambda a: _read_array(fd, folder, a, records[a]), names))


def _read_array(fd: int, folder: Path, name: str, record: dict) -> np.ndarray:
    """Array ``name`` of the entry open as ``fd``, checked against ``meta.json``'s ``record``."""
    path = folder / f"{name}.npy"
    size, digest = record.get("bytes"), record.get("crc32")
    if not isinstance(size, int) or isinstance(size, bool) or size < 0:
        raise Damaged(f"{folder / 'meta.json'} records no size for {name}.npy")
    data = _read(fd, folder, f"{name}.npy", size)
    if len(data) != size:
        raise Damaged(f"{path} holds {len(data)} bytes, expected {size}")
    if checksum(data) != digest:
        raise Damaged(f"{path} does not match its checksum")
    array = _parse_npy(data, path)
    if str(array.dtype) != record.get("dtype") or list(array.shape) != record.get("shape"):
        raise Damaged(
            f"{path} holds {array.dtype} {list(array.shape)}, meta.json records "
            f"{record.get('dtype')} {record.get('shape')}"
        )
    return array


def _parse_npy(data: bytes, path: Path) -> np.ndarray:
    """The array in the ``.npy`` bytes ``data``, read-only and sharing their memory."""
    fp = BytesIO(data)
    try:
        version = np.lib.format.read_magic(fp)
        read_header = {
            (1, 0): np.lib.format.read_array_header_1_0,
            (2, 0): np.lib.format.read_array_header_2_0,
        }[version]
        shape, fortran, dtype = read_header(fp)
    except (KeyError, ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        raise Damaged(f"{path} has no valid .npy header") from None
    count = int(np.prod(shape, dtype=np.float64))  # float: a huge shape cannot wrap
    simple = not (dtype.hasobject or dtype.shape or dtype.names) and dtype.itemsize > 0
    if not simple or fortran or min(shape, default=0) < 0:
        raise Damaged(f"{path} holds {dtype} {shape}{' in Fortran order' * fortran}")
    if len(data) - fp.tell() != count * dtype.itemsize:
        raise Damaged(f"{path} holds {len(data) - fp.tell()} bytes of data for {dtype} {shape}")
    return np.frombuffer(data, dtype, count, fp.tell()).reshape(shape)


def checksum(data: bytes) -> str:
    """The CRC-32 of ``data`` that ``meta.json`` records, as 8 hex digits.

    The check is against damage (a flipped bit, a torn or truncated write),
    not against someone who can write the cache: they could rewrite
    ``meta.json`` too, and every index is checked against the source before
    a kernel reads it whatever the files say.  A CRC-32 catches every burst
    of up to 32 flipped bits and all but 2^-32 of the rest, and runs faster
    than SHA-1 (whose check was most of reading a plan: bench/README.md,
    "Whole process").
    """
    return f"{crc32(data):08x}"


class _HashingFile:
    """A binary file that checksums what is written to it (for :func:`numpy.save`)."""

    def __init__(self, fh):
        self.fh, self.crc, self.size = fh, 0, 0

    def write(self, b) -> int:
        """Write ``b`` and add it to the checksum; returns its length."""
        self.crc = crc32(b, self.crc)
        self.size += len(b)
        return self.fh.write(b)


def store(name: str, arrays: dict, scalars: dict, damaged: Damaged | None = None) -> None:
    """Write a plan's ``arrays`` and JSON ``scalars`` as entry ``name``, atomically.

    The entry goes into a temporary folder renamed into place at the end, so
    a reader sees it whole or not at all.  With ``damaged`` (what
    :func:`load` raised for this entry) the damaged entry is removed first
    and one warning says so; otherwise a failure to write (a read-only or
    full disk) is warned about once per process and the plan is simply not
    kept.
    """
    root = _root()
    if root is None:
        return
    tmp = None
    try:
        root.mkdir(parents=True, exist_ok=True)
        if damaged is not None:
            _discard(root, root / name)
        tmp = Path(tempfile.mkdtemp(prefix=_TMP, dir=root))
        _write_entry(tmp, arrays, scalars)
        try:
            os.replace(tmp, root / name)
            tmp = None
        except OSError as e:
            if e.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                raise
            # another process stored it first: keep theirs
        _trim(root)
    except OSError as e:
        problem = f"cannot write to the plan cache {root} ({e.strerror or e})"
        if damaged is not None:
            _said.add(str(root))
            warnings.warn(f"{damaged}: plan rebuilt, but {problem}", LightprobeWarning, 2)
            return
        _warn_once(str(root), f"{problem}: plans are not kept on disk")
        return
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    if damaged is not None:
        warnings.warn(f"{damaged}: plan rebuilt and replaced", LightprobeWarning, 2)


def _write_entry(folder: Path, arrays: dict, scalars: dict) -> None:
    """Each array as ``<name>.npy`` in ``folder``, then ``meta.json`` recording them."""
    records = {}
    for a, v in arrays.items():
        with open(folder / f"{a}.npy", "wb") as fh:
            out = _HashingFile(fh)
            v = np.ascontiguousarray(v)
            np.save(out, v, allow_pickle=False)
        records[a] = {
            "bytes": out.size,
            "crc32": f"{out.crc:08x}",
            "dtype": str(v.dtype),
            "shape": list(v.shape),
        }
    meta = {"format": _FORMAT, "scalars": scalars, "arrays": records}
    (folder / "meta.json").write_text(json.dumps(meta))


def _discard(root: Path, entry: Path) -> None:
    """Remove ``entry``: renamed out of the way first, so no reader sees it half removed."""
    trash = root / f"{_TRASH}{entry.name}-{os.getpid()}-{time.monotonic_ns()}"
    try:
        os.replace(entry, trash)
    except FileNotFoundError:
        return  # another process removed it already
    if trash.is_dir() and not trash.is_symlink():
        shutil.rmtree(trash, ignore_errors=True)
    else:
        trash.unlink(missing_ok=True)


def cache_max() -> int:
    """``$LIGHTPROBE_CACHE_MAX`` in bytes: a byte count or a size like ``500M``, ``2G``.

    Unset or empty gives the default (2 GiB); anything else that is not a
    size warns once, naming the variable and its value, and gives the default.
    """
    text = os.environ.get("LIGHTPROBE_CACHE_MAX", "").strip()
    if not text:
        return _DEFAULT_MAX
    m = re.fullmatch(r"(\d+(?:\.\d*)?)\s*([kKmMgGtT]?)(?:i?[bB])?", text)
    scale = {"": 1, "k": 2**10, "m": 2**20, "g": 2**30, "t": 2**40}
    value = float(m.group(1)) * scale[m.group(2).lower()] if m else math.inf
    if not math.isfinite(value):
        _warn_once(
            f"max:{text}",
            f"LIGHTPROBE_CACHE_MAX={text!r} is not a size like 2G or 500M: "
            f"using the default {_DEFAULT_MAX >> 30}G",
        )
        return _DEFAULT_MAX
    return int(value)


def _trim(root: Path) -> None:
    """Remove the least recently used entries beyond :func:`cache_max` bytes, and
    temporary folders left by writers that died."""
    limit = cache_max()
    now = time.time()
    entries = []
    for folder in root.iterdir():
        try:
            st = folder.lstat()
            if folder.name.startswith(_TRASH) or (
                folder.name.startswith(_TMP) and now - st.st_mtime > _STALE
            ):
                _discard(root, folder)
            elif not folder.name.startswith(".") and folder.is_dir() and not folder.is_symlink():
                size = sum(f.lstat().st_size for f in folder.iterdir())
                entries.append((st.st_mtime, size, folder))
        except OSError:  # removed by another process meanwhile
            continue
    total = sum(e[1] for e in entries)
    for _, size, folder in sorted(entries):
        if total <= limit:
            break
        _discard(root, folder)
        total -= size

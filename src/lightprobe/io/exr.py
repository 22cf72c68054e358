"""A ZIP-compressed scanline OpenEXR writer whose blocks are made in parallel.

OpenImageIO compresses an OpenEXR file's blocks on one thread here, and the
write is the largest part of a 2k or 4k conversion (bench/README.md,
"Whole process").  ZIP compression is per block of 16 scanlines, each block
on its own, and numpy's copies and ufuncs and zlib's deflate release the
GIL, so a pool of threads makes the blocks side by side: each its
scanlines (cut from the image, or assembled from a cube's faces by
:func:`lightprobe.io.layouts.layout_rows`, so a cross's empty cells are
never a whole image), their cast to half, the byte reordering, the
predictor and the deflate.  Only what :func:`lightprobe.io.images.write_image`
writes to a plain ``.exr`` is covered: one part, scanlines, half or float
channels, the standard header attributes and OpenEXR's ``envmap``; MIP
chains and other attributes go through OpenImageIO.

The file layout is OpenEXR's (*Kainz et al. 2013, "Technical Introduction
to OpenEXR"*, and the OpenEXR file layout document): the magic number and
version 2, the header (attributes as name, type, size and value, ending
with a zero byte), the offset table (one 64-bit file position per block),
then each block as its first scanline, its data size and its data.  A
block's data is its scanlines one after another, each holding its channels
in the header's (alphabetical) order, little-endian.  ZIP compression
(``ImfZip.cpp``) splits those bytes into the even-indexed ones followed by
the odd-indexed ones, replaces each byte after the first by its difference
from the one before plus 128 (mod 256), and deflates the result as a zlib
stream; a block that would not shrink is stored as it is.
"""

from __future__ import annotations

import os
import struct
import time
import zlib
from dataclasses import dataclass

import numpy as np

#: Scanlines per block of ZIP compression (OpenEXR's ZIP_COMPRESSION).
LINES = 16
#: zlib level: any but 0 (stored); with :data:`STRATEGY` ``Z_RLE`` zlib
#: ignores which.
LEVEL = 1
#: zlib strategy (:func:`deflate`): runs only, faster and smaller than level 1's
#: matches on these predicted words (bench/README.md, "Whole process").
STRATEGY = zlib.Z_RLE
_MAGIC, _VERSION = 20000630, 2
_HALF, _FLOAT = 1, 2
_ZIP = 3
_ENVMAP = {"latlong": 0, "cube": 1}
#: OpenImageIO's name for each (it writes both attributes).
TEXTUREFORMAT = {"latlong": "LatLong Environment", "cube": "CubeFace Environment"}
#: Channel names by count, as :mod:`lightprobe.io.images` names them.
NAMES = {1: ("Y",), 2: ("Y", "A"), 3: ("R", "G", "B"), 4: ("R", "G", "B", "A")}


@dataclass(frozen=True)
class Spec:
    """What a file of :func:`write` holds besides its pixels."""

    envmap: str | None = None  # OpenEXR's envmap attribute: 'latlong', 'cube' or None
    dtype: str = "half"  # the stored type: 'half' or 'float'

    @property
    def store(self) -> np.dtype:
        """The stored type as numpy's: float16 or float32."""
        return np.dtype(np.float16 if self.dtype == "half" else np.float32)


def _attribute(name: str, kind: str, value: bytes) -> bytes:
    return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(value)) + value


def header(width: int, height: int, names: tuple, pixel: int, envmap: str | None) -> bytes:
    """The header of a ZIP scanline file: OpenImageIO's attributes for such a
    file (its ``capDate`` the local time now; with ``envmap``, its
    ``textureformat`` too), in OpenEXR's order (by name)."""
    # The channel list is sorted by name, as the file's data is (:func:`words`):
    # readers that take the list in file order (three.js's) depend on it.
    chlist = b"".join(
        n.encode() + b"\0" + struct.pack("<iB3xii", pixel, 0, 1, 1) for n in sorted(names)
    )
    box = struct.pack("<4i", 0, 0, width - 1, height - 1)
    attrs = [
        ("capDate", "string", time.strftime("%Y:%m:%d %H:%M:%S").encode()),
        ("channels", "chlist", chlist + b"\0"),
        ("compression", "compression", bytes([_ZIP])),
        ("dataWindow", "box2i", box),
        ("displayWindow", "box2i", box),
        ("lineOrder", "lineOrder", b"\0"),
        ("pixelAspectRatio", "float", struct.pack("<f", 1.0)),
        ("screenWindowCenter", "v2f", struct.pack("<2f", 0.0, 0.0)),
        ("screenWindowWidth", "float", struct.pack("<f", 1.0)),
    ]
    if envmap is not None:
        attrs.append(("envmap", "envmap", bytes([_ENVMAP[envmap]])))
        attrs.append(("textureformat", "string", TEXTUREFORMAT[envmap].encode()))
    attrs.sort(key=lambda a: a[0].encode())
    return b"".join(_attribute(*a) for a in attrs) + b"\0"


def words(data: np.ndarray, dtype=None) -> np.ndarray:
    """``data (H, W, C)`` as the little-endian 16-bit words a file of ``dtype``
    (float16 or float32; default ``data``'s) stores, ``(H, C, W, k)`` (``k``
    words a value): scanlines of channels in alphabetical order, which for
    every set of names here (RGB, RGBA, Y, YA) is the reverse of theirs.  A
    view where ``data`` is C-contiguous, little-endian and of ``dtype``; else
    one cast (numpy's, round to nearest even) and copy."""
    h, w, c = data.shape
    dtype = np.dtype(dtype or data.dtype)
    little = np.ascontiguousarray(data, dtype.newbyteorder("<"))
    k = dtype.itemsize // 2
    return little.view("<u2").reshape(h, w, c, k)[:, :, ::-1].transpose(0, 2, 1, 3)


def _predicted(rows: np.ndarray) -> np.ndarray:
    """ZIP's reordering and predictor of the blocks of ``rows (n, LINES, C, W, k)``
    (:func:`words` of ``n`` blocks): ``(n, L)`` uint8, a block a row.

    The reordering takes a block's even-indexed bytes, then its odd-indexed
    ones: its words' low bytes, then their high bytes, each one strided pass
    over the words (so the channels' reordering costs no copy of its own)."""
    n = rows.shape[0]
    size = 2 * rows[0].size
    split = np.empty((n, size), np.uint8)
    lo = split[:, : size // 2].reshape(rows.shape)
    hi = split[:, size // 2 :].reshape(rows.shape)
    np.bitwise_and(rows, 0xFF, out=lo, casting="unsafe")
    np.right_shift(rows, 8, out=hi, casting="unsafe")
    out = np.empty_like(split)
    out[:, 0] = split[:, 0]
    np.subtract(split[:, 1:], split[:, :-1], out=out[:, 1:])
    out[:, 1:] += np.uint8(128)
    return out


def block_spans(height: int) -> list[tuple[int, int]]:
    """The scanlines ``(y0, y1)`` of each block of a file ``height`` tall."""
    return [(y, min(height, y + LINES)) for y in range(0, height, LINES)]


def deflate(data, level: int = LEVEL) -> bytes:
    """``data`` (bytes-like) as one zlib stream, with zlib's run-length strategy.

    ZIP's predictor turns smooth pixels and a cross's empty cells into long
    runs of one byte value, which ``Z_RLE`` finds (matches at distance 1
    only) faster than level 1's hash chains, and here into smaller files
    (bench/README.md, "Whole process"): any zlib reader inflates it.  zlib
    releases the GIL while it works, so blocks deflate side by side."""
    z = zlib.compressobj(level, zlib.DEFLATED, 15, 8, STRATEGY)
    return z.compress(data) + z.flush()


def _block(rows, dtype: np.dtype, y0: int, y1: int, level: int) -> bytes:
    """The stored bytes of the block of scanlines ``y0:y1``: ``rows(y0, y1)``
    cast to ``dtype``, reordered, predicted and deflated, or as it is where
    that does not shrink it."""
    u = words(np.asarray(rows(y0, y1)), dtype)
    z = deflate(_predicted(u[None])[0], level)
    return z if len(z) < 2 * u.size else np.ascontiguousarray(u).tobytes()


def write(path: str | os.PathLike, data: np.ndarray, envmap: str | None = None,
          level: int = LEVEL, threads: int | None = None, dtype=None) -> None:  # fmt: skip
    """Write ``data (H, W, C)`` (float16 or float32, C = 1-4, named as
    :data:`NAMES`) to ``path`` as a ZIP-compressed scanline OpenEXR file
    of ``dtype`` (float16 or float32; default ``data``'s), with OpenEXR's
    ``envmap`` attribute when ``envmap`` is 'latlong' or 'cube'
    (:func:`write_rows`).  Not atomic: write to a temporary name (as
    :func:`lightprobe.io.images.atomic_write` does).

    Raises
    ------
    OSError
        If the file cannot be written.
    """
    write_rows(path, data.shape, lambda y0, y1: data[y0:y1], dtype or data.dtype, envmap,
               level, threads)  # fmt: skip


def write_rows(path: str | os.PathLike, shape: tuple, rows, dtype, envmap: str | None = None,
               level: int = LEVEL, threads: int | None = None) -> None:  # fmt: skip
    """Write an image of ``shape (H, W, C)`` whose scanlines ``y0:y1`` are
    ``rows(y0, y1)`` (an ``(y1 - y0, W, C)`` array, cast to ``dtype``: float16
    or float32) as :func:`write` does, without the whole image in memory.

    Each block is made, cast, reordered, predicted and deflated on its own
    (:func:`_block`), on ``threads`` threads (default: one per CPU): numpy's
    copies and ufuncs and zlib release the GIL, so the whole pipeline runs
    side by side, not only the deflate.  ``rows`` is called from those
    threads, once per block, and must not depend on the order of the calls.
    Not atomic (see :func:`write`).

    Raises
    ------
    OSError
        If the file cannot be written.
    """
    h, w, c = shape
    dtype = np.dtype(dtype)
    pixel = {np.dtype(np.float16): _HALF, np.dtype(np.float32): _FLOAT}[dtype]
    from concurrent.futures import ThreadPoolExecutor  # (a write needs it; info, sh... do not)

    spans = block_spans(h)
    workers = max(1, min(threads or os.cpu_count() or 1, len(spans)))
    if workers == 1:
        chunks = [_block(rows, dtype, y0, y1, level) for y0, y1 in spans]
    else:
        with ThreadPoolExecutor(workers) as pool:
            chunks = list(pool.map(lambda s: _block(rows, dtype, *s, level), spans))
    head = struct.pack("<ii", _MAGIC, _VERSION) + header(w, h, NAMES[c], pixel, envmap)
    at = len(head) + 8 * len(chunks)
    offsets = []
    for z in chunks:
        offsets.append(at)
        at += 8 + len(z)
    with open(path, "wb") as f:
        f.write(head)
        f.write(struct.pack(f"<{len(offsets)}Q", *offsets))
        for i, z in enumerate(chunks):
            f.write(struct.pack("<ii", i * LINES, len(z)))
            f.write(z)

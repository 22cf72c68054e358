"""A ZIP-compressed scanline OpenEXR writer whose blocks compress in parallel.

OpenImageIO compresses an OpenEXR file's blocks on one thread here, and the
write is the largest part of a 2k or 4k conversion (bench/README.md,
"Whole process").  ZIP compression is per block of 16 scanlines, each block
on its own, and :func:`zlib.compress` releases the GIL, so a pool of threads
compresses the blocks side by side; the byte reordering and the predictor
before it run over the whole image at once in numpy.  Only what
:func:`lightprobe.io.images.write_image` writes to a plain ``.exr`` is
covered: one part, scanlines, half or float channels, the standard header
attributes and OpenEXR's ``envmap``; MIP chains and other attributes go
through OpenImageIO.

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
#: zlib level: the fastest, for files a little larger than OpenEXR's default
#: level makes (bench/README.md, "Whole process", 2026-12-20, the own writer).
LEVEL = 1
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


def words(data: np.ndarray) -> np.ndarray:
    """``data (H, W, C)`` float16 or float32 as the little-endian 16-bit words a
    file stores, ``(H, C, W, k)`` (``k`` words a value): scanlines of channels
    in alphabetical order, which for every set of names here (RGB, RGBA, Y,
    YA) is the reverse of theirs.  A view where ``data`` is C-contiguous and
    little-endian."""
    h, w, c = data.shape
    little = np.ascontiguousarray(data, data.dtype.newbyteorder("<"))
    k = data.dtype.itemsize // 2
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


def write(path: str | os.PathLike, data: np.ndarray, envmap: str | None = None,
          level: int = LEVEL, threads: int | None = None) -> None:  # fmt: skip
    """Write ``data (H, W, C)`` (float16 or float32, C = 1-4, named as
    :data:`NAMES`) to ``path`` as a ZIP-compressed scanline OpenEXR file,
    with OpenEXR's ``envmap`` attribute when ``envmap`` is 'latlong' or
    'cube'.  The blocks compress on ``threads`` threads (default: one per
    CPU).  Not atomic: write to a temporary name (as
    :func:`lightprobe.io.images.atomic_write` does).

    Raises
    ------
    OSError
        If the file cannot be written.
    """
    h, w, c = data.shape
    pixel = {np.dtype(np.float16): _HALF, np.dtype(np.float32): _FLOAT}[data.dtype]
    from concurrent.futures import ThreadPoolExecutor  # (a write needs it; info, sh... do not)

    u = words(data)
    full = h // LINES
    pred = []
    if full:
        pred += list(_predicted(u[: full * LINES].reshape(full, LINES, *u.shape[1:])))
    if h % LINES:
        pred += list(_predicted(u[full * LINES :][None]))
    spans = block_spans(h)
    workers = max(1, min(threads or os.cpu_count() or 1, len(pred)))
    with ThreadPoolExecutor(workers) as pool:
        packed = list(pool.map(lambda b: zlib.compress(b, level), pred))
    del pred
    # A block that does not shrink is stored as it is.
    chunks = [z if len(z) < 2 * u[y0:y1].size else np.ascontiguousarray(u[y0:y1]).tobytes()
              for z, (y0, y1) in zip(packed, spans, strict=True)]  # fmt: skip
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

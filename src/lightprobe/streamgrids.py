"""The sample grids of a streamed conversion, kept between calls in the plan cache.

A streamed conversion (:func:`lightprobe.resample.stream`) keeps no operator,
but the first pass over its output texels, their footprints, levels and grids
(:func:`lightprobe.kernels.stream.stream_counts`), depends only on the two
projections, their sizes and the rotation, and is a large part of the
conversion's cost (bench/README.md, "Scale").  So it is stored, two bytes
an output texel, as the plan cache stores plans (:mod:`lightprobe.plancache`:
one entry, written atomically, each array's CRC-32 checked when read), and a
repeated conversion reads it instead of computing it.

A texel's code is ``lev | a << 3 | (kx - 1) << 7 | (ky - 1) << 11``: its
pyramid level (< 8), column halvings (< 16) and the grid it samples (at most
16 x 16, the grid at level ``(lev + a, lev)`` where ``a > 0``); a texel that
is one area-weighted tap (``a`` = :data:`kernels.stream.AREA`) is
:data:`AREA_CODE`, and one whose samples are placed by its footprint's axes
(:data:`kernels.stream.AFFINE`) has bit 15 set and ``1`` for ``a``.  Texels
outside that, or with no samples, are :data:`ESCAPE` and listed apart with
their five numbers.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import numpy as np

from . import plancache
from .kernels import stream as ks
from .kernels.stream import AFFINE, CODE_AREA, CODE_ESCAPE
from .parallel import threads


@functools.cache
def _code() -> str:
    """Digest of the kernels that compute the grids beyond those the plan cache's
    own code digest covers (:func:`plancache.key`): changed, old grids are not read."""
    return hashlib.sha1((Path(__file__).parent / "kernels" / "stream.py").read_bytes()).hexdigest()


#: The code of a texel listed apart.
ESCAPE = np.uint16(CODE_ESCAPE)
#: The code of a texel that is one area-weighted tap (the only other code with bit 15).
AREA_CODE = np.uint16(CODE_AREA)
_ARRAYS = ("code", "xt", "xg")


class Grids:
    """Codes of a conversion's output texels being computed, a tile at a time."""

    def __init__(self, n: int):
        self.code = np.empty(n, np.uint16)
        self.xt, self.xg = [], []

    def put(self, t0: int, lev, nx, ny, cnt, rips) -> None:
        """Texels ``t0 : t0 + lev.size``: their level, plan grid and samples
        (:func:`kernels.stream.stream_counts`) and :class:`kernels.stream.Rips`."""
        n = lev.size
        code = self.code[t0 : t0 + n]
        threads(ks.grid_codes, n, lev, nx, ny, cnt, rips.a, rips.kx, rips.ky, code, grain=4096)
        bad = np.flatnonzero(code == ESCAPE)
        if bad.size:
            a = rips.a[bad].astype(np.int64)
            on = a > 0
            gx = np.where(on, rips.kx[bad], nx[bad]).astype(np.int64)
            gy = np.where(on, rips.ky[bad], ny[bad]).astype(np.int64)
            c = np.where(on, gx * gy, cnt[bad])
            self.xt.append(t0 + bad)
            self.xg.append(np.stack([lev[bad].astype(np.int64), c, a, gx, gy], axis=1))

    def arrays(self) -> dict:
        xt = np.concatenate(self.xt) if self.xt else np.zeros(0, np.int64)
        xg = np.concatenate(self.xg) if self.xg else np.zeros((0, 5), np.int64)
        return {"code": self.code, "xt": xt.astype(np.int64), "xg": xg.astype(np.int32)}


def name(*parts) -> str:
    """The cache entry of a conversion's grids: everything they depend on."""
    return plancache.key("stream grids", _code(), *parts)


def load(entry: str, n: int, nlev: int, halvings: int):
    """The grids of entry ``entry`` for ``n`` output texels (or None) and what is
    wrong with the entry (a :class:`plancache.Damaged`, or None): none when
    there is no entry, or it is damaged or does not fit this conversion
    (``n`` codes, levels below ``nlev``, halvings below ``halvings``); pass
    what is wrong on to :func:`store`, which then replaces it."""
    try:
        got = plancache.load(entry, _ARRAYS)
    except plancache.Damaged as e:
        return None, e
    if got is None:
        return None, None
    code, xt, xg = got["code"], got["xt"], got["xg"]
    ok = code.dtype == np.uint16 and code.shape == (n,)
    ok = ok and xt.dtype == np.int64 and xt.ndim == 1 and xg.dtype == np.int32
    ok = ok and xg.shape == (xt.size, 5)
    top = max(halvings, 1)
    if ok and xt.size:
        ok = bool(np.all(np.diff(xt) > 0) and xt[0] >= 0 and xt[-1] < n)
        ok = ok and bool(np.all(code[xt] == ESCAPE)) and np.count_nonzero(code == ESCAPE) == xt.size
        lev, cnt, a, kx, ky = xg.T
        a_ok = (a >= 0) & (a < top) | (a == AFFINE)
        ok = ok and bool(np.all((lev >= 0) & (lev < nlev) & a_ok))
        ok = ok and bool(np.all((kx >= 1) & (ky >= 1) & (cnt >= 0)))
    elif ok:
        ok = not np.any(code == ESCAPE)
    if ok:
        c = code[code != ESCAPE].astype(np.int64)
        plain = c[c < 0x8000]  # area and affine codes (bit 15) are checked by `odd`
        ok = bool(np.all((c & 7) < nlev) and np.all(((plain >> 3) & 15) < top))
        odd = (c >= 0x8000) & (c != AREA_CODE) & (((c >> 3) & 15) != 1)
        ok = ok and not np.any(odd)
    if not ok:
        where = plancache.cache_dir() / entry
        return None, plancache.Damaged(f"{where} does not hold this conversion's sample grids")
    return {"code": code, "xt": xt, "xg": xg}, None


def decode(got: dict, t0: int, t1: int):
    """``(lev, nx, ny, cnt, a, kx, ky)`` of texels ``t0 : t1`` of :func:`load`'s grids,
    int32 (``a`` uint8), as :func:`kernels.stream.stream_counts` gives them."""
    n = t1 - t0
    lev, nx, ny, cnt, kx, ky = (np.empty(n, np.int32) for _ in range(6))
    a = np.empty(n, np.uint8)
    threads(ks.grid_decode, n, got["code"][t0:t1], lev, nx, ny, cnt, a, kx, ky, grain=4096)
    xt = got["xt"]
    lo, hi = np.searchsorted(xt, [t0, t1])
    if hi > lo:
        i = xt[lo:hi] - t0
        g = got["xg"][lo:hi]
        lev[i], cnt[i], a[i], kx[i], ky[i] = g.T
        on = a[i] > 0
        nx[i], ny[i] = np.where(on, 1, kx[i]), np.where(on, 1, ky[i])
    return lev, nx, ny, cnt, a, kx, ky


def store(entry: str, grids: Grids, damaged: plancache.Damaged | None = None) -> None:
    """Keep ``grids`` as entry ``entry`` when they fit the cache's budget
    (replacing the entry :func:`load` found ``damaged``)."""
    arrays = grids.arrays()
    if sum(v.nbytes for v in arrays.values()) < plancache.cache_max():
        plancache.store(entry, arrays, {}, damaged)

"""The prefilter's source: the input read at the resolution its lobes need,
in bands of rows, so that a 16k map costs about one small extra copy.

A lat-long much finer than the source cube first shrinks by an integer
factor ``k``: each ``k x k`` block of texels becomes their solid-angle
weighted mean (:func:`lightprobe.resample.shrink`), which is the area
filter the conversion to a cube would apply anyway, computed band by band in
float64 without a copy of the input.  The
statistics :func:`lightprobe.lighting.prefilter.prefilter` needs (non-finite
count, peak, per-channel range) are gathered in the same bands.

The ``direct`` method's source cube is then the (reduced) input's texels
placed in the cube texel their centres fall in (:func:`cube_bins`): the
reference's own terms grouped, with no conversion plan and none of the
resampling kernels.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from ..envmap import EnvMap
from ..frames import turn_rows
from ..projections import get_projection

#: Input values read per band (texels x channels): about 64 MB of float64 work.
_BAND_VALUES = 1 << 23
#: :func:`cube_bins` finds the cube texels of this many input texels at a time.
_BIN_TEXELS = 1 << 20
#: The reduced lat-long keeps at least this many times the source cube's
#: face size across (a cube of n² faces matches a lat-long about 3.5 n wide).
_OVERSAMPLE = 4


class MapStats(NamedTuple):
    """One pass over a map: how many values are not finite, the largest
    ``|L|``, and each channel's least and largest value ``(C,)`` float64."""

    bad: int
    peak: float
    lo: np.ndarray
    hi: np.ndarray


def _bands(rows: int, width: int, channels: int):
    """Row ranges of about :data:`_BAND_VALUES` values."""
    per = max(1, _BAND_VALUES // max(width * channels, 1))
    for r0 in range(0, rows, per):
        yield r0, min(r0 + per, rows)


def map_stats(env: EnvMap) -> MapStats:
    """:class:`MapStats` of ``env``'s pixels, read in bands of rows."""
    f_n, h, w, c_n = env.faces.shape
    bad, peak = 0, 0.0
    lo, hi = np.full(c_n, np.inf), np.full(c_n, -np.inf)
    for f in range(f_n):
        for r0, r1 in _bands(h, w, c_n):
            band = env.faces[f, r0:r1]
            finite = np.isfinite(band)
            n_bad = band.size - int(np.count_nonzero(finite))
            bad += n_bad
            if n_bad:
                band = np.where(finite, band, 0.0)
            peak = max(peak, float(np.max(np.abs(band), initial=0.0)))
            lo = np.minimum(lo, band.min(axis=(0, 1)))
            hi = np.maximum(hi, band.max(axis=(0, 1)))
    return MapStats(bad, peak, lo.astype(np.float64), hi.astype(np.float64))


def own_face(texels: int, size: int) -> int:
    """The ``size · 2^j`` nearest, in ratio, to the face of a cube with
    ``texels`` texels in all (never below ``size``)."""
    own = np.sqrt(texels / 6.0)
    top = size
    while own * own > 2.0 * top * top:
        top *= 2
    return top


def block_factor(h: int, w: int, face: int) -> int:
    """The largest ``k`` dividing ``h`` and ``w`` with ``w / k ≥ _OVERSAMPLE · face``
    (1 if none is above 1): how much an ``h x w`` lat-long shrinks before it
    becomes a cube of ``face``² faces."""
    k = w // (_OVERSAMPLE * face)
    while k > 1 and (h % k or w % k):
        k -= 1
    return max(k, 1)


def reduction_factor(env: EnvMap, face: int) -> int:
    """:func:`block_factor` of a plain lat-long ``env``; 1 for other maps."""
    proj = env.projection
    if proj.name != "latlong" or tuple(proj.pixel_rule) != ("centre", "centre"):
        return 1
    _, h, w = env.shape
    return block_factor(h, w, face)


def reduce_latlong(env: EnvMap, k: int) -> EnvMap:
    """``env`` (a lat-long) with every ``k x k`` block replaced by its
    solid-angle weighted mean, float32, built band by band
    (:func:`lightprobe.resample.shrink`): it keeps ``∫ L dω`` of the map."""
    if k == 1:
        return env
    from ..resample import shrink  # the conversion's module: only a large input needs it

    return dataclasses.replace(env, faces=shrink(env.faces, env.projection, k))


def abs_sum(a: np.ndarray) -> np.ndarray:
    """``Σ_c |a[..., c]|``, channel by channel (a reduction over a short last
    axis is several times slower)."""
    out = np.abs(a[..., 0])
    for c in range(1, a.shape[-1]):
        out += np.abs(a[..., c])
    return out


def cube_bins(env: EnvMap, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every texel of ``env`` placed in the texel of an ``n``² cube its centre
    falls in: per cube texel ``val (6, n, n, C + 1)`` ``(Σ LΩ..., ΣΩ)`` and
    ``wd (6, n, n, 4)`` ``(Σ w d, Σ w)`` with ``w = (Σ_c |L_c| / L̄ + 10⁻⁶) Ω``
    (``L̄`` the map's mean ``Σ_c |L_c|``), float64, in lightprobe's frame.

    Derivation.  The reference :func:`lightprobe.lighting.convolve.exact`
    is ``Σ_j L_j K(n·d_j) Ω_j`` over the input's texels ``j`` at their
    centres ``d_j``.  Grouping its terms by the cube texel ``B`` that holds
    ``d_j`` changes nothing; the direct sum then replaces ``K(n·d_j)`` within
    a group by ``K`` at the group's energy-weighted centroid, which is exact
    to first order in the spread of the ``d_j`` about it (the spread is kept:
    ``|Σ w d| / Σ w``).  So the source is the input's own texels, not a
    resampling of them (which would also blur them by the conversion's area
    filter), and no conversion plan is built.  A cube texel smaller than the
    input's texels around it may hold none: it has no radiance and no solid
    angle (it adds nothing to either sum) and sits at its own centre with the
    least weight (``10⁻⁶`` of its solid angle), so that its blocks' centroids
    stay defined.  Texels outside a disc projection's domain (``Ω = 0``) add
    nothing.
    """
    cube = get_projection("cube")
    c_n = env.channels
    cells = 6 * n * n
    area = env.solid_angles().reshape(-1)
    rad = env.faces.reshape(-1, c_n)
    keep = np.flatnonzero(area > 0)
    a = area[keep]
    lin = rad[keep].astype(np.float64)
    mag = abs_sum(lin)
    mean = float(mag @ a) / (4 * np.pi)
    w = (mag / (mean if mean > 0 else 1.0) + 1e-6) * a
    d = turn_rows(env.projection.directions(env.shape)[0].reshape(-1, 3)[keep], env.frame)
    val, wd = np.zeros((c_n + 1, cells)), np.zeros((4, cells))
    for i in range(0, a.size, _BIN_TEXELS):
        part = slice(i, i + _BIN_TEXELS)
        face, u, v = cube.to_uv(d[part])
        x = np.minimum((u * n).astype(np.int64), n - 1)
        y = np.minimum((v * n).astype(np.int64), n - 1)
        idx = (face * n + y) * n + x
        for c in range(c_n):
            val[c] += np.bincount(idx, lin[part, c] * a[part], cells)
        val[c_n] += np.bincount(idx, a[part], cells)
        for axis in range(3):
            wd[axis] += np.bincount(idx, w[part] * d[part, axis], cells)
        wd[3] += np.bincount(idx, w[part], cells)
    empty = wd[3] <= 0
    if empty.any():  # the directions of these texels alone
        face, rest = np.divmod(np.flatnonzero(empty), n * n)
        y, x = np.divmod(rest, n)
        u, v = cube.pixel_to_uv(x.astype(np.float64), y.astype(np.float64), cube.shape(n))
        centre = cube.from_uv(face, u, v)[0]
        floor = 1e-6 * cube.solid_angles(cube.shape(n)).reshape(-1)[empty]
        wd[:3, empty] = (centre * floor[:, None]).T
        wd[3, empty] = floor
    val = np.ascontiguousarray(val.T).reshape(6, n, n, c_n + 1)
    return val, np.ascontiguousarray(wd.T).reshape(6, n, n, 4)


__all__ = [
    "MapStats",
    "block_factor",
    "cube_bins",
    "map_stats",
    "own_face",
    "reduce_latlong",
    "reduction_factor",
]

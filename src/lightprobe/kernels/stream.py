"""Streamed conversions: each output texel's taps evaluated on the padded source
pyramid directly, with no operator rows built (see :func:`lightprobe.resample.stream`).

The taps are the plan's (:func:`~lightprobe.kernels.plan.texel_taps`, on the
grid :func:`~lightprobe.kernels.plan.sample_counts` chose), except where a
lat-long source allows cheaper ones (:class:`Rips`: column-halved levels, one
area-weighted tap, samples placed by the footprint's axes), and so is their
average: a tap is the validity-weighted bilinear mean of its 2x2 block of
level ``ℓ``, the texel the mean of its valid taps.  The plan expands a
level-``ℓ`` texel into its level-0 descendants with weights ``A_child / Σ A``
and each padded texel into its seam source; the pyramid holds exactly those
sums (its levels are solid-angle box means of their children, its pads the
seam sources' values), so reading it gives ``(W L)_t`` without expanding.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from .plan import (
    _edge,
    _latlong_edges,
    axes_grid,
    direction_at,
    inside_uv,
    level_texel,
    rotate,
    texel_grid,
    to_index,
    to_uv_coord,
)
from .projections import CUBE, CUBE_AXIS, CUBE_S, CUBE_T, LATLONG, from_uv, to_uv


class Rips(NamedTuple):
    """Lat-long levels halved in columns only (a rip-map's ``(ℓ + a, ℓ)`` levels,
    *Williams 1983, "Pyramidal Parametrics"* and its rip-maps), kept for the rows
    near the poles where footprints are long and thin, and which output texels
    read them.

    ``tab[ℓ, a] = (offset, nb, hl, wr)``: level ``ℓ`` of the isotropic pyramid
    (``hl`` rows) with its columns halved ``a`` times (``wr`` columns), rows
    ``0:nb`` and ``hl - nb:hl`` stored from ``values[offset]`` on, row by row
    (all ``hl`` rows when ``nb = hl``); ``offset < 0`` where not built.
    ``a, kx, ky`` per output texel of a tile: its column halvings (0: the
    isotropic taps) and its grid there.
    """

    values: np.ndarray  # (R, C) float32
    tab: np.ndarray  # (L, A, 4) int64
    a: np.ndarray  # (n,) uint8
    kx: np.ndarray  # (n,) int32
    ky: np.ndarray  # (n,) int32


#: Chunks :func:`stream_texels` deals its blocks of texels to, and texels a block.
CHUNKS, BLOCK = 64, 512


#: A footprint more than this many times wider (in source columns) than tall
#: (in rows) reads a level with its columns halved (:class:`Rips`).
ASPECT = 4.0


#: A texel whose footprint is at most this many level-0 source texels wide along
#: both source axes is one area-weighted tap (:func:`area_axes`).
AREA_MAX = 1.5
#: ... and whose footprint's extent along each source axis (its bounding box)
#: is at most this many times the width of the box it is taken as: a
#: footprint turned or sheared further keeps its grid (bench/README.md, "Scale").
AREA_SHEAR = 1.3
#: ``Rips.a`` of a texel that is one area-weighted tap.
AREA = 255
#: ``Rips.a`` of a texel whose plan grid's samples are placed by its footprint's
#: axes from its centre (:func:`_affine_texel`).
AFFINE = 254
#: Rows between an affine texel's footprint and a pole, at least.
AFFINE_ROWS = 2.0
#: Texels an affine texel's curvature term may reach (:func:`affine_ok`).
AFFINE_TOL = 0.02


#: ``atan(t) / t`` on ``0 <= t <= tan(π/8)`` as a polynomial in ``t²``
#: (least squares on Chebyshev nodes reweighted toward minimax):
#: ``|t p(t²) - atan t| < 1.5e-13`` there.
_ATAN = (
    0.999999999994175, -0.3333333316750309, 0.19999986209098528, -0.14285197536917024,
    0.11100774872666011, -0.08972158146244259, 0.06895176958984738, -0.03642991735576831,
)  # fmt: skip
_TAN_PI_8 = 0.41421356237309503


@nb.njit(cache=True, inline="always")
def fast_atan2(y, x):
    """``atan2(y, x)`` to within 2e-13 rad, without libm: the quotient of the
    smaller by the larger of ``|x|, |y|`` in ``[0, 1]``, above ``tan(π/8)``
    moved to ``(t - 1) / (t + 1)`` (``atan t = π/4 + atan((t - 1) / (t + 1))``),
    then :data:`_ATAN` and the octant's symmetries."""
    ax, ay = abs(x), abs(y)
    swap = ay > ax
    num, den = (ax, ay) if swap else (ay, ax)
    if den == 0.0:  # both zero: libm's signed-zero conventions
        return math.atan2(y, x)
    t = num / den
    big = t > _TAN_PI_8
    if big:
        t = (t - 1.0) / (t + 1.0)
    s = t * t
    c0, c1, c2, c3, c4, c5, c6, c7 = _ATAN
    p = ((((((c7 * s + c6) * s + c5) * s + c4) * s + c3) * s + c2) * s + c1) * s + c0
    r = t * p + (0.25 * math.pi if big else 0.0)
    if swap:
        r = 0.5 * math.pi - r
    if x < 0.0:
        r = math.pi - r
    return math.copysign(r, y)


@nb.njit(cache=True, inline="always")
def latlong_uv(x, y, z):
    """:func:`~lightprobe.kernels.projections.to_uv` of a lat-long, ``(u, v)``, with
    :func:`fast_atan2` for both angles (``θ = atan2(|(x, z)|, y)``, the same as
    ``acos y`` for a unit direction): within 5e-14 of ``u`` and ``v``."""
    u = fast_atan2(x, -z) / (2.0 * math.pi) + 0.5
    v = fast_atan2(math.sqrt(x * x + z * z), y) / math.pi
    return u, v


@nb.njit(cache=True, nogil=True, _nrt=False)
def stream_counts(lo, hi, src, dst, m, t0, dst_area, grid_args, lev, nx, ny, cnt, rips):
    """:func:`~lightprobe.kernels.plan.sample_counts` of output texels ``t0 + lo:t0 +
    hi`` (``grid_args = (rim_min, kmax, nmax, slack, nlev)``), and for each the
    column halvings ``a`` and grid of :class:`Rips` it reads instead.

    A texel whose footprint, with edge vectors ``(a0, b0), (a1, b1)`` in
    source texels (columns, rows), spans ``e_x = |a0| + |a1|`` columns and
    ``e_y = |b0| + |b1|`` rows at level ``ℓ`` (the plan's) reads level ``(ℓ +
    a, ℓ)`` with ``a = ⌈log2(e_x / (ASPECT e_y))⌉`` (so ``e_x / 2^a ≤ ASPECT
    e_y``), fewer where the rows it reads (its centre row ± ``e_y / 2`` and a
    bilinear tap's reach) are not all kept.  Its grid spaces samples at most
    one texel of that level apart along both source axes: ``kx = ⌈max(|a0| /
    2^(ℓ + a), |b0| / 2^ℓ) - slack⌉`` and ``ky`` likewise, so a footprint ``w x
    h`` texels takes about ``ASPECT h²`` samples, not ``w h``.  Where the
    halvings are used, the footprint's source axes are in closed form
    (:func:`source_axes`).
    """
    use = rips.tab.shape[0] > 0  # column-halved levels: a lat-long source
    dh, dw = dst[5], dst[6]
    fyx = _face_yx(t0 + lo, dh, dw)
    for t in range(lo, hi):
        _count_texel(t, fyx, src, dst, m, t0, dst_area, grid_args, lev, nx, ny, cnt, rips, use)
        fyx = _next_texel(fyx, dh, dw)


@nb.njit(cache=True, inline="always")
def _count_texel(t, fyx, src, dst, m, t0, dst_area, grid_args, lev, nx, ny, cnt, rips, use):
    """:func:`stream_counts` of texel ``t`` (``fyx``: its face, row and column)."""
    rim_min, kmax, nmax, slack, nlev = grid_args
    cnt[t] = 0
    rips.a[t] = 0
    if dst_area[t] <= 0.0:
        return
    g = t0 + t
    if not use:
        lv, kx, ky, n, _ = texel_grid(src, dst, m, g, rim_min, kmax, nmax, slack, nlev)
        lev[t], nx[t], ny[t], cnt[t] = lv, kx, ky, n
        return
    face, y, x = fyx
    px, py, a0, b0, a1, b1 = source_axes(src, dst, m, face, x, y)
    if area_ok(a0, b0, a1, b1):
        lev[t], nx[t], ny[t], cnt[t] = 0, 1, 1, 1
        rips.a[t], rips.kx[t], rips.ky[t] = AREA, 1, 1
        return
    if not math.isfinite(a0):  # on a pole: the plan's evaluations
        lv, kx, ky, n, axes = texel_grid(src, dst, m, g, rim_min, kmax, nmax, slack, nlev)
    else:
        lv, kx, ky = axes_grid(src, a0, b0, a1, b1, kmax, nmax, slack, nlev)
        n, axes = kx * ky, (a0, b0, a1, b1, px, py)
    lev[t], nx[t], ny[t], cnt[t] = lv, kx, ky, n
    _rip_grid(rips, t, lv, axes, slack, nmax)
    if rips.a[t] == 0 and n > 1 and affine_ok(src, px, py, a0, b0, a1, b1):
        rips.a[t], rips.kx[t], rips.ky[t] = AFFINE, kx, ky


@nb.njit(cache=True, inline="always")
def _rip_grid(rips, t, lv, axes, slack, nmax):
    """:func:`stream_counts`'s halvings and grid of texel ``t`` at level ``lv``."""
    a0, b0, a1, b1, _, py = axes
    ex, ey = abs(a0) + abs(a1), max(abs(b0) + abs(b1), 1e-6)
    if ex <= ASPECT * ey:
        return
    a = min(int(math.ceil(math.log2(ex / (ASPECT * ey)) - 1e-9)), rips.tab.shape[1] - 1)
    sy = 1.0 / (1 << lv)
    gy = (py + 0.5) * sy - 0.5
    reach = 0.5 * ey * sy + 2.0  # half the footprint, the tap's second row, one spare
    r_lo, r_hi = int(math.floor(gy - reach)), int(math.ceil(gy + reach))
    while a > 0:
        off, nb, hl = rips.tab[lv, a, 0], rips.tab[lv, a, 1], rips.tab[lv, a, 2]
        if off >= 0:
            if nb >= hl:
                break
            if r_hi < nb and -1 - r_lo < nb:
                break
            if r_lo >= hl - nb and 2 * hl - 1 - r_hi >= hl - nb:
                break
        a -= 1
    if a == 0:
        return
    sx = sy / (1 << a)
    rips.a[t] = a
    rips.kx[t] = int(min(max(math.ceil(max(abs(a0) * sx, abs(b0) * sy) - slack), 1.0), nmax))
    rips.ky[t] = int(min(max(math.ceil(max(abs(a1) * sx, abs(b1) * sy) - slack), 1.0), nmax))


@nb.njit(cache=True, nogil=True, _nrt=False)
def rip_halve(lo, hi, prev, prev_tab, rips, tab):
    """Stored rows ``lo:hi`` of a :class:`Rips` level ``tab = (offset, nb, hl, wr)``
    into ``rips``: each texel the mean of the two texels of ``prev`` below it
    (the level with one halving fewer, ``prev_tab = (offset, nb, hl, pitch)``
    of row 0 in ``prev``).  A lat-long's texels in a row share one solid
    angle, so the mean is the solid-angle box of the pyramid."""
    off, nb, hl, wr = tab
    c_n = rips.shape[1]
    for s in range(lo, hi):
        r = s if s < nb else s + hl - 2 * nb
        p = _row_start(prev_tab, r)
        d = off + s * wr
        for x in range(wr):
            for c in range(c_n):
                rips[d + x, c] = 0.5 * (prev[p + 2 * x, c] + prev[p + 2 * x + 1, c])


@nb.njit(cache=True, inline="always")
def _row_start(tab, r):
    """Flat start of level row ``r`` of ``tab = (offset, nb, hl, pitch)``."""
    off, nb, hl, pitch = tab
    return off + (r if r < nb else r - hl + 2 * nb) * pitch


@nb.njit(cache=True, nogil=True)
def stream_texels(lo, hi, taps, pyramid, t0, lev, nx, ny, cnt, out, hit, rips):
    """The blocks of chunks ``lo:hi`` of :data:`CHUNKS` of a tile's output texels
    (from its first, ``t0``) into ``out (n, C)`` float32, from the padded
    pyramid, and in ``hit`` whether any of a texel's taps reads a marked
    texel (a bright one's ancestor or itself).  Blocks of :data:`BLOCK`
    texels are dealt round-robin to the chunks, so the few texels of
    thousands of samples (near a lat-long pole) spread over the threads.

    Derivation: row ``t`` of the plan is ``W_t = (1 / n_ok) Σ_k Σ_q (b_kq /
    s_k) E_kq``, the taps ``k`` whose block weight ``s_k = Σ_q b_kq`` is
    positive (``b_kq`` the bilinear weight of corner ``q`` times its
    texel's validity), ``E`` the expansion of a padded texel to level 0.  The
    pyramid's value at a padded texel is ``E L`` (a level's texel is ``Σ A
    L / Σ A`` of its valid children, a pad its seam source's), so ``W_t L``
    is the same sum over the pyramid's values; accumulated in float64.
    Corners of weight 0 are skipped, as the plan has no entry for them (a
    non-finite texel there reads nothing).

    The taps are those of :func:`~lightprobe.kernels.plan.texel_taps` (the
    same ``kx x ky`` grid, the same arithmetic, a texel with no sample inside
    its disc tapped once at the nearest point inside), computed and used in
    one loop rather than stored in arrays.

    A texel with ``rips.a == AREA`` is one area-weighted tap of level 0
    (:func:`_area_texel`).  A texel with other ``rips.a > 0`` reads
    :class:`Rips` instead, on its grid there (:func:`stream_counts`): the
    mean of bilinear taps of level ``(ℓ + a, ℓ)``, each texel of which is
    the solid-angle mean of the ``2^a`` level-``ℓ`` texels beside each
    other in its row.  It is still a mean of samples of the pyramid's
    box-filtered radiance over the footprint, with the box ``2^a`` times
    wider along the source's rows (that is, along the footprint's long
    side), so the count of samples is bounded by the footprint's height
    instead of its area; such a texel reads a bright texel (``hit``) where
    its taps' blocks at level ``ℓ + a`` of the mark pyramid hold a mark, a
    superset of what its plan row reads.

    ``taps`` is ``(src, dst, m, lw, lh, offsets)`` (grids, output-to-source
    rotation, level tables); ``pyramid`` is ``(values (P, C) float32, weight
    (P,) float32, all_valid, mark (P,) uint8 or empty)``; ``lev, nx, ny,
    cnt`` index the tile's texels, and so do ``rips.a, kx, ky``.
    """
    values, weight, all_valid, mark = pyramid
    acc = np.empty(values.shape[1])
    n_blocks = (cnt.size + BLOCK - 1) // BLOCK
    dh, dw = taps[1][5], taps[1][6]
    fast = rips.a.size > 0
    for chunk in range(lo, hi):
        for blk in range(chunk, n_blocks, CHUNKS):
            t_lo = blk * BLOCK
            fyx = _face_yx(t0 + t_lo, dh, dw)
            for t in range(t_lo, min(cnt.size, t_lo + BLOCK)):
                h = rips.a[t] if fast else 0
                if h == AREA:
                    _area_texel(t, fyx, taps, values, mark, out, hit, acc)
                elif h == AFFINE:
                    _affine_texel(t, fyx, taps, values, mark, lev, rips, out, hit, acc)
                elif h > 0:
                    _rip_texel(t, fyx, taps, rips, mark, lev, out, hit, acc)
                else:
                    _texel(t, fyx, taps, values, weight, all_valid, mark, lev, nx, ny, cnt, out,
                           hit, acc, rips)  # fmt: skip
                fyx = _next_texel(fyx, dh, dw)


@nb.njit(cache=True, inline="always")
def _face_yx(g, dh, dw):
    """``(face, y, x)`` of flat texel ``g`` of ``F`` faces ``dh x dw``."""
    return g // (dh * dw), (g // dw) % dh, g % dw


@nb.njit(cache=True, inline="always")
def _next_texel(fyx, dh, dw):
    """:func:`_face_yx` of the texel after ``fyx``, without its divisions."""
    face, y, x = fyx
    x += 1
    if x == dw:
        x = 0
        y += 1
        if y == dh:
            y = 0
            face += 1
    return face, y, x


@nb.njit(cache=True, inline="always")
def _texel(t, fyx, taps, values, weight, all_valid, mark, lev, nx, ny, cnt, out, hit, acc, rips):
    """Output texel ``t`` of :func:`stream_texels`."""
    src, dst, m, lw, lh, offsets = taps
    dk, db, drx, dry, _, dh, dw = dst
    fast = rips.tab.shape[0] > 0  # column-halved levels: a lat-long source, fast trigonometry
    hit[t] = 0
    for c in range(acc.size):
        acc[c] = 0.0
    if cnt[t] > 0:
        face, y, x = fyx
        kx, ky, lv = nx[t], ny[t], lev[t]
        level = (lv, lw[lv], lh[lv], offsets[lv])
        n_ok, k, h = 0, 0, False
        for j in range(ky):
            sy = y - 0.5 + (j + 0.5) / ky
            for i in range(kx):
                sx = x - 0.5 + (i + 0.5) / kx
                ox, oy, oz, ok = direction_at(dk, db, drx, dry, dh, dw, face, sx, sy)
                if not ok:
                    continue
                k += 1
                ok, hi_ = _tap(
                    acc, src, m, level, ox, oy, oz, values, weight, all_valid, mark, fast
                )
                n_ok += ok
                h |= hi_
        if k == 0:
            u, v = inside_uv(dk, to_uv_coord(float(x), dw, drx), to_uv_coord(float(y), dh, dry))
            ox, oy, oz, _ = from_uv(dk, db, face, u, v)
            n_ok, h = _tap(acc, src, m, level, ox, oy, oz, values, weight, all_valid, mark, fast)
        hit[t] = h
        if n_ok > 1:
            for c in range(acc.size):
                acc[c] /= n_ok
    for c in range(acc.size):
        out[t, c] = acc[c]


@nb.njit(cache=True, inline="always")
def area_axes(src, dst, m, face, x, y):
    """The centre ``(px, py)`` of output texel ``(face, x, y)`` in level-0 texels of
    a lat-long source and its footprint's widths ``(wx, wy)`` along the
    source's columns and rows, and whether it is one area-weighted tap
    (both widths at most :data:`AREA_MAX`, and the footprint near enough
    aligned with the source's axes: :data:`AREA_SHEAR`): ``(px, py, wx, wy,
    ok)``.

    The footprint is the parallelogram of the texel's edge vectors ``t_x,
    t_y`` (:func:`~lightprobe.kernels.plan._edge`, rotated into the source)
    mapped by the source's pixel Jacobian at the centre direction ``q``:
    ``u = atan2(x, -z) / 2π + ½`` and ``θ = atan2(s, y)`` (``s = |(x, z)|``)
    give ``∂px = n_x (x dz - z dx) / (2π s²)`` and ``∂py = n_y (y ds - s dy)
    / (π (s² + y²))`` with ``ds = (x dx + z dz) / s``, ``n_x, n_y`` the
    texels per unit of ``u, v``.  With ``(a0, b0) = ∂p(t_x)`` and ``(a1, b1)
    = ∂p(t_y)``, the footprint's second moments along the source axes are
    ``(a0² + a1²) / 12`` and ``(b0² + b1²) / 12``: a box of the same moments
    is ``wx = |(a0, a1)|`` by ``wy = |(b0, b1)|`` texels (exact for a
    footprint aligned with the axes; a turned one is taken as the box of
    its moments, and one turned or sheared so much that its bounding box
    ``|a0| + |a1|`` by ``|b0| + |b1|`` is over :data:`AREA_SHEAR` times that
    box is not one tap: a box of the same moments misses its shape, and its
    plan grid is closer to the area integral).
    """
    px, py, a0, b0, a1, b1 = source_axes(src, dst, m, face, x, y)
    wx, wy = math.sqrt(a0 * a0 + a1 * a1), math.sqrt(b0 * b0 + b1 * b1)
    return px, py, wx, wy, area_ok(a0, b0, a1, b1)


@nb.njit(cache=True, inline="always")
def area_ok(a0, b0, a1, b1):
    """:func:`area_axes`' test of a footprint with edge vectors ``(a0, b0), (a1, b1)``
    (in squares: no roots)."""
    wx2, wy2 = a0 * a0 + a1 * a1, b0 * b0 + b1 * b1
    ok = wx2 <= AREA_MAX * AREA_MAX and wy2 <= AREA_MAX * AREA_MAX
    ex, ey = max(abs(a0) + abs(a1), 1.0), max(abs(b0) + abs(b1), 1.0)
    shear2 = AREA_SHEAR * AREA_SHEAR
    return ok and ex * ex <= shear2 * max(wx2, 1.0) and ey * ey <= shear2 * max(wy2, 1.0)


@nb.njit(cache=True, inline="always")
def source_axes(src, dst, m, face, x, y):
    """The centre ``(px, py)`` of output texel ``(face, x, y)`` in level-0 texels of
    a lat-long source and its edge vectors there, ``(a0, b0)`` along the
    output's x and ``(a1, b1)`` along its y, in source texels (columns, rows):
    ``(px, py, a0, b0, a1, b1)``, infinite on a pole (see :func:`area_axes`)."""
    sk, sb, srx, sry, _, sh, sw = src
    cx, cy, cz, ex, ey, ez, fx, fy, fz = _texel_frame(dst, face, x, y)
    qx, qy, qz = rotate(m, cx, cy, cz)
    txx, txy, txz = rotate(m, ex, ey, ez)
    tyx, tyy, tyz = rotate(m, fx, fy, fz)
    u, v = latlong_uv(qx, qy, qz)
    px, py = to_index(u, sw, srx), to_index(v, sh, sry)
    s2 = qx * qx + qz * qz
    if s2 < 1e-18:  # on a pole
        return px, py, math.inf, math.inf, math.inf, math.inf
    s = math.sqrt(s2)
    kx = (max(sw - 1, 1) if srx == 1 else sw) / (2.0 * math.pi * s2)
    ky = (max(sh - 1, 1) if sry == 1 else sh) / (math.pi * (s2 + qy * qy))
    a0 = kx * (qx * txz - qz * txx)
    a1 = kx * (qx * tyz - qz * tyx)
    k = ky * qy / s
    b0 = k * (qx * txx + qz * txz) - ky * s * txy
    b1 = k * (qx * tyx + qz * tyz) - ky * s * tyy
    return px, py, a0, b0, a1, b1


@nb.njit(cache=True, inline="always")
def affine_ok(src, px, py, a0, b0, a1, b1):
    """Whether the samples of a texel centred at ``(px, py)`` with edge vectors
    ``(a0, b0), (a1, b1)`` (:func:`source_axes`) may be placed by those axes
    (:func:`_affine_texel`): a centre-rule lat-long, a footprint that stays
    :data:`AFFINE_ROWS` rows from both poles, and a curvature term ``(e_x +
    e_y)² / (H sin θ)`` (its extents ``e`` in texels, ``θ`` at its row
    nearest a pole) within :data:`AFFINE_TOL` texels."""
    _, _, srx, sry, _, sh, _ = src
    ey = 0.5 * (abs(b0) + abs(b1))
    ex = 0.5 * (abs(a0) + abs(a1))
    near = min(py - ey, sh - 1.0 - py - ey)
    if srx != 0 or sry != 0 or near < AFFINE_ROWS:
        return False
    e = 2.0 * (ex + ey)
    return e * e <= AFFINE_TOL * sh * math.sin(math.pi * (near + 0.5) / sh)


@nb.njit(cache=True, inline="always")
def _texel_frame(dst, face, x, y):
    """The centre direction of output texel ``(face, x, y)`` and its edge vectors
    ``d(x + ½, y) - d(x - ½, y)`` and ``d(x, y + ½) - d(x, y - ½)``, to second
    order in the texel's size.

    A cube face's ``d = p / |p|`` with ``p = A + s S + t T`` (its axis and
    face coordinates, ``|p|² = 1 + s² + t²``): ``∂d/∂s = (S - d (d·S)) / |p|``
    and ``d·S = s / |p|``, times ``∂s/∂x`` (``2 / W``), and likewise for
    ``t``.  A lat-long's are :func:`~lightprobe.kernels.plan._latlong_edges`;
    other outputs take the differences themselves.
    """
    dk, db, drx, dry, _, dh, dw = dst
    fx, fy = float(x), float(y)
    if dk == CUBE:
        s = 2.0 * to_uv_coord(fx, dw, drx) - 1.0
        t = 2.0 * to_uv_coord(fy, dh, dry) - 1.0
        inv = 1.0 / math.sqrt(1.0 + s * s + t * t)
        cx = (CUBE_AXIS[face, 0] + s * CUBE_S[face, 0] + t * CUBE_T[face, 0]) * inv
        cy = (CUBE_AXIS[face, 1] + s * CUBE_S[face, 1] + t * CUBE_T[face, 1]) * inv
        cz = (CUBE_AXIS[face, 2] + s * CUBE_S[face, 2] + t * CUBE_T[face, 2]) * inv
        ks = inv * 2.0 / (max(dw - 1, 1) if drx == 1 else dw)
        kt = inv * 2.0 / (max(dh - 1, 1) if dry == 1 else dh)
        a, b = s * inv, t * inv
        return (
            cx, cy, cz,
            ks * (CUBE_S[face, 0] - cx * a), ks * (CUBE_S[face, 1] - cy * a),
            ks * (CUBE_S[face, 2] - cz * a),
            kt * (CUBE_T[face, 0] - cx * b), kt * (CUBE_T[face, 1] - cy * b),
            kt * (CUBE_T[face, 2] - cz * b),
        )  # fmt: skip
    cx, cy, cz, _ = direction_at(dk, db, drx, dry, dh, dw, face, fx, fy)
    st = math.sqrt(cx * cx + cz * cz)
    if dk == LATLONG and st > 1e-9:
        ex, ey, ez, gx, gy, gz = _latlong_edges(drx, dry, dh, dw, cx, cy, cz, st)
        return cx, cy, cz, ex, ey, ez, gx, gy, gz
    ex, ey, ez = _edge(dk, db, drx, dry, dh, dw, face, fx, fy, 0.5, 0.0)
    gx, gy, gz = _edge(dk, db, drx, dry, dh, dw, face, fx, fy, 0.0, 0.5)
    return cx, cy, cz, ex, ey, ez, gx, gy, gz


@nb.njit(cache=True, inline="always")
def _box_weights(p, w):
    """The overlaps of the box ``[p - w / 2, p + w / 2]`` (``w = max(width, 1)``,
    at most 2) with texels ``i0, i0 + 1, i0 + 2`` (texel ``i`` centred at
    ``i``), as fractions of the box, and ``i0``.  A width up to 1 is the
    bilinear tap's tent (magnification stays bilinear)."""
    w = min(max(w, 1.0), AREA_MAX)
    lo = p + 0.5 - 0.5 * w
    i0 = math.floor(lo)
    hi = lo + w
    inv = 1.0 / w
    w0 = (min(i0 + 1.0, hi) - lo) * inv
    w1 = (min(i0 + 2.0, hi) - i0 - 1.0) * inv
    w2 = max(hi - i0 - 2.0, 0.0) * inv
    return int(i0), w0, max(w1, 0.0), w2


@nb.njit(cache=True, inline="always")
def _area_texel(t, fyx, taps, values, mark, out, hit, acc):
    """Output texel ``t`` of :func:`stream_texels` as one area-weighted tap: the
    mean of level 0 (the source's texels, constant over each) over the box
    of :func:`area_axes` centred on the texel's centre.

    Derivation: with ``L`` constant over each source texel, ``(1 / |B|) ∫_B L``
    over a box ``B = X x Y`` is ``Σ_ij (|X ∩ x_i| / |X|) (|Y ∩ y_j| / |Y|)
    L_ij``: separable overlap weights, three texels an axis for widths up to
    2.  A lat-long's texels in a row share one solid angle, and over a box
    two texels tall the change of ``sin θ`` between rows is second order, so
    this is the footprint's area mean to that order (bench/README.md,
    "Scale", for its error against the exact integral).  Corners of weight 0
    are not read (a non-finite texel there reads nothing).
    """
    src, dst, m, lw, lh, offsets = taps
    face, y, x = fyx
    px, py, wx, wy, _ = area_axes(src, dst, m, face, x, y)
    ix, x0, x1, x2 = _box_weights(px, wx)
    iy, y0, y1, y2 = _box_weights(py, wy)
    pitch = lw[0] + 2
    base = offsets[0] + (iy + 1) * pitch + ix + 1
    # the first two weights of an axis are positive (the box is at least one
    # texel wide); the third may be 0, and is then not read
    nc, nr = 3 if x2 > 0.0 else 2, 3 if y2 > 0.0 else 2
    for c in range(acc.size):
        acc[c] = 0.0
    for r in range(nr):
        wr = y0 if r == 0 else (y1 if r == 1 else y2)
        p = base + r * pitch
        for c in range(acc.size):
            v = x0 * values[p, c] + x1 * values[p + 1, c]
            if nc == 3:
                v += x2 * values[p + 2, c]
            acc[c] += wr * v
    h = False
    if mark.size:
        for r in range(nr):
            p = base + r * pitch
            for k in range(nc):
                h = h or mark[p + k] != 0
    hit[t] = h
    for c in range(acc.size):
        out[t, c] = acc[c]


@nb.njit(cache=True, inline="always")
def _affine_texel(t, fyx, taps, values, mark, lev, rips, out, hit, acc):
    """Output texel ``t`` of :func:`stream_texels` on its plan grid ``rips.kx x
    rips.ky`` at level ``lev[t]``, its samples placed by the footprint's axes
    (:func:`source_axes`): sample ``(i, j)`` at ``p + o_x (a0, b0) + o_y (a1,
    b1)`` with ``o = (i + ½) / k - ½``, where the plan maps each sample's
    direction.  The difference is the map's curvature over the footprint:
    second order in its size over the distance to a pole
    (:func:`affine_ok`), ``~ e² / (8 sin θ H)`` texels for a footprint
    ``e`` texels wide (bench/README.md, "Scale", for the measured error).
    A lat-long's columns wrap round; every texel is valid."""
    src, dst, m, lw, lh, offsets = taps
    sw = src[6]
    face, y, x = fyx
    px, py, a0, b0, a1, b1 = source_axes(src, dst, m, face, x, y)
    kx, ky, lv = rips.kx[t], rips.ky[t], lev[t]
    lwl, lhl, off = lw[lv], lh[lv], offsets[lv]
    for c in range(acc.size):
        acc[c] = 0.0
    h = False
    for j in range(ky):
        oy = (j + 0.5) / ky - 0.5
        for i in range(kx):
            ox = (i + 0.5) / kx - 0.5
            qx = px + ox * a0 + oy * a1
            qy = py + ox * b0 + oy * b1
            if qx < -0.5:
                qx += sw
            elif qx >= sw - 0.5:
                qx -= sw
            b, s, gx, gy = level_texel(0, qx, qy, lv, lwl, lhl, off)
            w0 = (1.0 - gx) * (1.0 - gy)
            w1 = gx * (1.0 - gy)
            w2 = (1.0 - gx) * gy
            w3 = gx * gy
            for c in range(acc.size):
                v = w0 * values[b, c] + w1 * values[b + 1, c]
                acc[c] += v + w2 * values[b + s, c] + w3 * values[b + s + 1, c]
            if mark.size and not h:
                h = _quad_marked(mark, b, s)
    hit[t] = h
    _mean_out(out, t, acc, kx * ky)


@nb.njit(cache=True, inline="always")
def _rip_texel(t, fyx, taps, rips, mark, lev, out, hit, acc):
    """Output texel ``t`` of :func:`stream_texels` from :class:`Rips` level
    ``(lev[t] + a, lev[t])`` on its ``kx x ky`` grid (a cube or lat-long
    output: every sample is inside)."""
    src, dst, m, lw, lh, offsets = taps
    sk, sb, srx, sry, _, sh, sw = src
    dk, db, drx, dry, _, dh, dw = dst
    face, y, x = fyx
    kx, ky, ly, a = rips.kx[t], rips.ky[t], lev[t], rips.a[t]
    lx = ly + a
    tab = (rips.tab[ly, a, 0], rips.tab[ly, a, 1], rips.tab[ly, a, 2], rips.tab[ly, a, 3])
    mlev = (lx, lw[lx], lh[lx], offsets[lx])
    for c in range(acc.size):
        acc[c] = 0.0
    h = False
    for j in range(ky):
        sy = y - 0.5 + (j + 0.5) / ky
        for i in range(kx):
            sx = x - 0.5 + (i + 0.5) / kx
            ox, oy, oz, _ = direction_at(dk, db, drx, dry, dh, dw, face, sx, sy)
            qx, qy, qz = rotate(m, ox, oy, oz)
            u, v = latlong_uv(qx, qy, qz)
            px, py = to_index(u, sw, srx), to_index(v, sh, sry)
            _rip_tap(acc, rips.values, tab, px, py, lx, ly)
            if mark.size and not h:
                b, s, _, _ = level_texel(0, px, py, mlev[0], mlev[1], mlev[2], mlev[3])
                h = _quad_marked(mark, b, s)
    hit[t] = h
    _mean_out(out, t, acc, kx * ky)


@nb.njit(cache=True, inline="always")
def _quad_marked(mark, b, s):
    """Whether a bilinear tap's four texels at ``b`` (rows ``s`` apart) hold a mark."""
    return mark[b] != 0 or mark[b + 1] != 0 or mark[b + s] != 0 or mark[b + s + 1] != 0


@nb.njit(cache=True, inline="always")
def _mean_out(out, t, acc, n):
    """``out[t] = acc / n``: a texel's mean of its ``n`` samples."""
    inv = 1.0 / n
    for c in range(acc.size):
        out[t, c] = acc[c] * inv


@nb.njit(cache=True, inline="always")
def _rip_tap(acc, values, tab, px, py, lx, ly):
    """Add to ``acc`` the bilinear tap of :class:`Rips` level ``tab`` (``(lx, ly)``)
    at level-0 texel coordinates ``(px, py)``: columns wrap round, and a row
    past a pole is the row beside it half a turn round (as the pyramid's pads
    are filled)."""
    off, nb, hl, wr = tab
    gx = (px + 0.5) / (1 << lx) - 0.5
    gy = (py + 0.5) / (1 << ly) - 0.5
    ix, iy = math.floor(gx), math.floor(gy)
    fx, fy = gx - ix, gy - iy
    ix, iy = int(ix), int(iy)
    for dy in range(2):
        wy = fy if dy else 1.0 - fy
        if wy <= 0.0:
            continue
        r, shift = iy + dy, 0
        if r < 0:
            r, shift = -1 - r, wr // 2
        elif r >= hl:
            r, shift = 2 * hl - 1 - r, wr // 2
        if nb < hl and nb <= r < hl - nb:  # not kept (stream_counts keeps clear): nearest kept
            r = nb - 1 if r < hl // 2 else hl - nb
        p = _row_start(tab, r)
        x0, x1 = (ix + shift) % wr, (ix + 1 + shift) % wr
        for c in range(acc.size):
            acc[c] += wy * ((1.0 - fx) * values[p + x0, c] + fx * values[p + x1, c])


@nb.njit(cache=True, inline="always")
def _tap(acc, src, m, level, ox, oy, oz, values, weight, all_valid, mark, fast):
    """Add to ``acc`` the validity-weighted bilinear mean at output direction
    ``(ox, oy, oz)`` (rotated by ``m`` into the source) of pyramid level
    ``level = (lv, width, height, offset)``: ``(1, marked)`` where the block's
    weight is positive, else nothing and ``(0, False)``.  ``fast``: a lat-long
    source, mapped by :func:`latlong_uv`."""
    sk, sb, srx, sry, _, sh, sw = src
    lv, lwl, lhl, off = level
    qx, qy, qz = rotate(m, ox, oy, oz)
    if fast:
        u, v = latlong_uv(qx, qy, qz)
        f = 0
    else:
        f, u, v = to_uv(sk, sb, qx, qy, qz)
    px, py = to_index(u, sw, srx), to_index(v, sh, sry)
    b, s, gx, gy = level_texel(f, px, py, lv, lwl, lhl, off)
    gx, gy = np.float64(np.float32(gx)), np.float64(np.float32(gy))  # as texel_taps stores them
    w0 = (1.0 - gx) * (1.0 - gy)
    w1 = gx * (1.0 - gy)
    w2 = (1.0 - gx) * gy
    w3 = gx * gy
    if not all_valid:
        w0 *= weight[b]
        w1 *= weight[b + 1]
        w2 *= weight[b + s]
        w3 *= weight[b + s + 1]
    ws = w0 + w1 + w2 + w3
    if ws <= 0.0:
        return 0, False
    inv = 1.0 / ws
    w0, w1, w2, w3 = w0 * inv, w1 * inv, w2 * inv, w3 * inv
    if w0 > 0.0 and w1 > 0.0 and w2 > 0.0 and w3 > 0.0:  # most taps: one sum a channel
        for c in range(acc.size):
            v = w0 * values[b, c] + w1 * values[b + 1, c]
            acc[c] += v + w2 * values[b + s, c] + w3 * values[b + s + 1, c]
    else:
        _corner(acc, values, b, w0)
        _corner(acc, values, b + 1, w1)
        _corner(acc, values, b + s, w2)
        _corner(acc, values, b + s + 1, w3)
    if mark.size == 0:
        return 1, False
    h = (w0 > 0.0 and mark[b] != 0) or (w1 > 0.0 and mark[b + 1] != 0)
    return 1, h or (w2 > 0.0 and mark[b + s] != 0) or (w3 > 0.0 and mark[b + s + 1] != 0)


@nb.njit(cache=True, inline="always")
def _corner(acc, values, p, wq):
    """``acc += wq values[p]`` where ``wq > 0`` (a corner of weight 0 reads nothing)."""
    if wq > 0.0:
        for c in range(acc.size):
            acc[c] += wq * values[p, c]


@nb.njit(cache=True, nogil=True, _nrt=False)
def mark_downsample(lo, hi, mark, area, src_off, src_h, src_w, dst_off, dst_h, dst_w):
    """Level rows ``lo:hi`` of the faces' ``F * dst_h`` of a mark pyramid: a texel
    is marked when a child of positive solid angle is (the children
    :func:`~lightprobe.kernels.resample.downsample` averages)."""
    spw, dpw = src_w + 2, dst_w + 2
    for fy in range(lo, hi):
        f = fy // dst_h
        y = fy % dst_h
        for x in range(dst_w):
            d = dst_off + (f * (dst_h + 2) + y + 1) * dpw + x + 1
            v = 0
            for dy in range(2):
                sy = 2 * y + dy
                if sy >= src_h:
                    continue
                for dx in range(2):
                    sx = 2 * x + dx
                    if sx >= src_w:
                        continue
                    s = src_off + (f * (src_h + 2) + sy + 1) * spw + sx + 1
                    if area[s] > 0.0 and mark[s]:
                        v = 1
            mark[d] = v


#: :mod:`lightprobe.streamgrids`' code of a texel listed apart, and of one area tap.
CODE_ESCAPE, CODE_AREA = 0xFFFF, 0x8000


@nb.njit(cache=True, nogil=True, _nrt=False)
def grid_codes(lo, hi, lev, nx, ny, cnt, a, kx, ky, code):
    """:mod:`lightprobe.streamgrids`' codes of texels ``lo:hi`` of a tile from
    :func:`stream_counts`' ``lev, nx, ny, cnt`` and :class:`Rips`' ``a, kx, ky``
    (the grid a texel samples: ``kx, ky`` where ``a > 0``, else ``nx, ny``):
    ``lev | a << 3 | (kx - 1) << 7 | (ky - 1) << 11``, :data:`CODE_AREA` for an
    area tap, bit 15 and ``a = 1`` for :data:`AFFINE`, :data:`CODE_ESCAPE`
    where a number does not fit (listed apart by the caller)."""
    for t in range(lo, hi):
        h = np.int64(a[t])
        if h == AREA:
            code[t] = CODE_AREA
            continue
        gx, gy = (np.int64(kx[t]), np.int64(ky[t])) if h > 0 else (np.int64(nx[t]), np.int64(ny[t]))
        n = gx * gy if h > 0 else np.int64(cnt[t])
        ok = lev[t] < 8 and 1 <= gx <= 16 and 1 <= gy <= 16 and n == gx * gy and n > 0
        ok = ok and (h == AFFINE or h < 16)
        c = (0x8008 if h == AFFINE else h << 3) | np.int64(lev[t]) | (gx - 1) << 7 | (gy - 1) << 11
        code[t] = c if ok else CODE_ESCAPE


@nb.njit(cache=True, nogil=True, _nrt=False)
def grid_decode(lo, hi, code, lev, nx, ny, cnt, a, kx, ky):
    """:func:`grid_codes` undone for texels ``lo:hi`` (``nx, ny`` are 1 where
    ``a > 0``; a :data:`CODE_ESCAPE` texel is left for the caller)."""
    for t in range(lo, hi):
        c = np.int32(code[t])
        if c == CODE_ESCAPE:
            continue
        h = (c >> 3) & 15
        gx, gy = ((c >> 7) & 15) + 1, ((c >> 11) & 15) + 1
        if c == CODE_AREA:
            h = AREA
        elif c >= 0x8000:
            h = AFFINE
        lev[t], cnt[t], a[t] = c & 7, gx * gy, h
        kx[t], ky[t] = gx, gy
        nx[t], ny[t] = (1, 1) if h > 0 else (gx, gy)

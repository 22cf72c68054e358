"""Streamed conversions: each output texel's taps evaluated on the padded source
pyramid directly, with no operator rows built (see :func:`lightprobe.resample.stream`).

The taps are the plan's (:func:`~lightprobe.kernels.plan.texel_taps`, on the
grid :func:`~lightprobe.kernels.plan.sample_counts` chose), and so is their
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

from .plan import direction_at, inside_uv, level_texel, rotate, texel_grid, to_index, to_uv_coord
from .projections import from_uv, to_uv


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
    c = _ATAN
    p = c[7]
    for k in range(6, -1, -1):
        p = p * s + c[k]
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
    (:func:`~lightprobe.kernels.plan.footprint_axes`).
    """
    rim_min, kmax, nmax, slack, nlev = grid_args
    use = rips.tab.shape[0] > 0  # column-halved levels: a lat-long source
    for t in range(lo, hi):
        cnt[t] = 0
        rips.a[t] = 0
        if dst_area[t] <= 0.0:
            continue
        g = t0 + t
        lv, kx, ky, n, axes = texel_grid(src, dst, m, g, rim_min, kmax, nmax, slack, nlev, use)
        lev[t], nx[t], ny[t], cnt[t] = lv, kx, ky, n
        if use:
            _rip_grid(rips, t, lv, axes, slack, nmax)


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

    A texel with ``rips.a > 0`` reads :class:`Rips` instead, on its grid
    there (:func:`stream_counts`): the mean of bilinear taps of level ``(ℓ +
    a, ℓ)``, each texel of which is the solid-angle mean of the ``2^a``
    level-``ℓ`` texels beside each other in its row.  It is still a mean
    of samples of the pyramid's box-filtered radiance over the footprint, with
    the box ``2^a`` times wider along the source's rows (that is, along the
    footprint's long side), so the count of samples is bounded by the
    footprint's height instead of its area; such a texel reads a bright
    texel (``hit``) where its taps' blocks at level ``ℓ + a`` of the mark
    pyramid hold a mark, a superset of what its plan row reads.

    ``taps`` is ``(src, dst, m, lw, lh, offsets)`` (grids, output-to-source
    rotation, level tables); ``pyramid`` is ``(values (P, C) float32, weight
    (P,) float32, all_valid, mark (P,) uint8 or empty)``; ``lev, nx, ny,
    cnt`` index the tile's texels, and so do ``rips.a, kx, ky``.
    """
    values, weight, all_valid, mark = pyramid
    acc = np.empty(values.shape[1])
    n_blocks = (cnt.size + BLOCK - 1) // BLOCK
    for chunk in range(lo, hi):
        for blk in range(chunk, n_blocks, CHUNKS):
            for t in range(blk * BLOCK, min(cnt.size, (blk + 1) * BLOCK)):
                if rips.a.size and rips.a[t] > 0:
                    _rip_texel(t, taps, rips, mark, t0, lev, out, hit, acc)
                    continue
                _texel(
                    t,
                    taps,
                    values,
                    weight,
                    all_valid,
                    mark,
                    t0,
                    lev,
                    nx,
                    ny,
                    cnt,
                    out,
                    hit,
                    acc,
                    rips,
                )


@nb.njit(cache=True, inline="always")
def _texel(t, taps, values, weight, all_valid, mark, t0, lev, nx, ny, cnt, out, hit, acc, rips):
    """Output texel ``t`` of :func:`stream_texels`."""
    src, dst, m, lw, lh, offsets = taps
    dk, db, drx, dry, _, dh, dw = dst
    fast = rips.tab.shape[0] > 0  # column-halved levels: a lat-long source, fast trigonometry
    hit[t] = 0
    for c in range(acc.size):
        acc[c] = 0.0
    if cnt[t] > 0:
        g = t0 + t
        face, y, x = g // (dh * dw), (g // dw) % dh, g % dw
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
def _rip_texel(t, taps, rips, mark, t0, lev, out, hit, acc):
    """Output texel ``t`` of :func:`stream_texels` from :class:`Rips` level
    ``(lev[t] + a, lev[t])`` on its ``kx x ky`` grid (a cube or lat-long
    output: every sample is inside)."""
    src, dst, m, lw, lh, offsets = taps
    sk, sb, srx, sry, _, sh, sw = src
    dk, db, drx, dry, _, dh, dw = dst
    g = t0 + t
    face, y, x = g // (dh * dw), (g // dw) % dh, g % dw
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
                h = mark[b] != 0 or mark[b + 1] != 0 or mark[b + s] != 0 or mark[b + s + 1] != 0
    hit[t] = h
    inv = 1.0 / (kx * ky)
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

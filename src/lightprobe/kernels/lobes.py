"""The lobe sums of the ``direct`` prefilter: two scales or a band of a
reduced source (:func:`lobe_sum`), a cosine power's band by series, four
normals a pass (:func:`power_band`).

Serial ``nogil`` range kernels, run in threads by
:func:`lightprobe.parallel.threads`.  Apart from the other lighting kernels
(:mod:`lightprobe.kernels.lighting`) so that a prefilter loads numba and
these alone, not the conversion's kernels those import.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

# Probabilists' Gauss-Hermite rule, 5 points: E f(X) for X ~ N(0, 1).
_GH_X = np.array(
    [-2.8569700138728056, -1.3556261799742659, 0.0, 1.3556261799742659, 2.8569700138728056],
    np.float32,
)
_GH_W = np.array(
    [
        0.011257411327720689,
        0.22207592200561266,
        0.5333333333333333,
        0.22207592200561266,
        0.011257411327720689,
    ],
    np.float32,
)


@nb.njit(cache=True, inline="always")
def _child_run(near, r, k_n, g_n):
    """The run of consecutive coarse texels ``near[r:e]`` (of the ``k_n``
    listed) and their children's span ``k0:k1`` among the fine texels
    (``g_n`` children a coarse texel, stored contiguously): ``(e, k0, k1)``."""
    e = r + 1
    while e < k_n and near[e] == near[e - 1] + 1:
        e += 1
    return e, near[r] * g_n, (near[e - 1] + 1) * g_n


@nb.njit(cache=True, fastmath=True, inline="always")
def _coarse_weight(c, spread, tab, lap, half, scale, top, zero):
    """A coarse texel's weight ``max(K + s ∇²K, 0)`` at ``n·d = c``, both read
    from their tables by linear interpolation in ``sin(θ/2)``."""
    g = min(np.sqrt(max(half - half * c, zero)) * scale, top)
    q = np.int32(g)
    f = g - np.float32(q)
    w = tab[q] + f * (tab[q + 1] - tab[q]) + spread * (lap[q] + f * (lap[q + 1] - lap[q]))
    return max(w, zero)


class LobeTexels(NamedTuple):
    """A reduced source for :func:`lobe_sum`, components first (float32).

    ``cd (3, M)``, ``cv (4, M)``: coarse texels' centroids and
    ``(LΩ, LΩ, LΩ, Ω)``; ``cs (M,)`` a quarter of their spread, ``ce (M,)``
    their energy ``Σ_c |LΩ|``; ``fd (3, M g_n)``, ``fv (4, M g_n)`` their
    ``g_n`` fine children each (contiguous), ``fsig (M g_n,)`` the
    deviation of ``n·d`` across a fine texel.
    """

    cd: np.ndarray
    cv: np.ndarray
    cs: np.ndarray
    ce: np.ndarray
    fd: np.ndarray
    fv: np.ndarray
    fsig: np.ndarray
    g_n: int


class LobeRule(NamedTuple):
    """The lobe and how :func:`lobe_sum` splits the sphere for it.

    ``tab``, ``lap``: ``K`` and ``∇²K`` on ``sin(θ/2)`` over ``n·l ≥ 0``
    (float32; ``tab[i]`` at ``i / (len − 1) · √½``, the last two 0).
    ``far``: two scales (coarse texels with ``n·d ≤ cos0`` as themselves,
    the others opened); else a band: only the children of coarse texels with
    ``band_lo ≤ n·d ≤ band_hi`` count (the lobe is negligible elsewhere).
    ``rim``, ``rim_k``, ``horizon``: the horizon's rules (see :func:`lobe_sum`).
    ``power``: 0, or ``s`` where the lobe is ``(n·l)^s`` and every fine
    texel the band reads has ``1 − n·l`` small enough for :func:`power_band`'s
    series (then the fine texels weigh that, not the table).
    """

    tab: np.ndarray
    lap: np.ndarray
    far: bool
    cos0: float
    band_lo: float
    band_hi: float
    rim: float
    rim_k: float
    horizon: bool
    power: float


class NormalTiles(NamedTuple):
    """Output directions ``normals (N, 3)`` float32 in tiles
    ``normals[start[b]:start[b + 1]]`` around ``axis[b]``; a tile's
    candidates are the coarse texels with ``axis·d > cut[b]`` or
    ``|axis·d| < low[b]`` (two scales), ``low[b] ≤ axis·d ≤ cut[b]`` (band)."""

    normals: np.ndarray
    start: np.ndarray
    axis: np.ndarray
    cut: np.ndarray
    low: np.ndarray


class CoarseBlocks(NamedTuple):
    """Blocks of ``r x r`` coarse texels that :func:`lobe_sum` tests before
    their texels, in a band (``r`` 1: none): ``dir (3, B)`` float32 their
    geometric centres on an ``n``² cube (``coarse = r n``); a block can hold a
    tile's candidate only where ``low[b] ≤ axis·dir ≤ cut[b]``."""

    dir: np.ndarray
    low: np.ndarray
    cut: np.ndarray
    n: int
    r: int
    coarse: int


class BandRungs(NamedTuple):
    """Bands narrower than a cosine power's own that a tile may sum
    (:func:`power_band`), each checked at every normal after its sum.

    Rung ``k`` sums the children of the coarse texels ``j`` with
    ``n·d_j ≥ cos(θ_k + ρ_j)`` (``lo_cos``, ``lo_sin`` ``(K,)`` of ``θ_k``,
    ``rho_cos``, ``rho_sin`` ``(M,)`` of ``ρ_j``, the largest angle from
    ``d_j`` to one of its children; ``K`` rungs, the last the lobe's own
    band, taken without a check).  Per tile ``b``: a coarse texel with
    ``axis·d < drop[b, k]`` (``(T, K)``) may hold a child that rung ``k``
    drops at one of the tile's normals, and those with ``axis·d ≥ core[b]``
    give the estimate of its least radiance.  ``dbound (K,)`` bounds
    ``Σ K Ω`` over the children rung ``k`` drops at any normal, ``far``
    ``Σ K E`` over those beyond the last rung's band.  Per coarse texel:
    ``cmax (M,)`` the largest radiance ``Σ_c |L|`` among its children, ``crad
    (M,)`` its mean radiance.  ``tol`` the relative error allowed, ``d_est``
    ``∫ K dω``, ``lanes`` how many of the four lanes hold radiance.
    """

    lo_cos: np.ndarray
    lo_sin: np.ndarray
    rho_cos: np.ndarray
    rho_sin: np.ndarray
    drop: np.ndarray
    core: np.ndarray
    dbound: np.ndarray
    far: float
    cmax: np.ndarray
    crad: np.ndarray
    tol: float
    d_est: float
    lanes: int


@nb.njit(cache=True, nogil=True, fastmath=True)
def power_band(i0, i1, normals, src, rule, rungs, pick, lmax, cand, near, out):
    """The band sum of a cosine power ``K = (n·l)^s`` (``s = rule.power``) for
    the normals ``i0:i1`` of one tile, four at a time, into ``out (N, 4)``.

    Four normals share one pass over the fine children of the coarse texels
    ``cand`` (a tile's candidates, :func:`lobe_sum`) in the band of any of
    them: each child is read once for the four (the pass is bound by reading
    them, not by arithmetic), and a child outside one normal's band adds its
    exact, negligible weight.  No table: with ``t = 1 − n·l``,
    ``ln(n·l) = −(t + t²/2 + … + t⁸/8)`` and
    ``(n·l)^s = (1 + u + u²/2 + … + u⁵/120)^256``, ``u = s ln(n·l) / 256``
    (the accuracy is argued where the rule is made:
    ``lightprobe.lighting.convolve._series_power``); the terms vectorise.

    The group sums rung ``pick`` of ``rungs`` (a :class:`BandRungs`) first:
    its sums stand where, at each of the four normals, ``dbound ≤ tol Σ K Ω``
    and ``lmax dbound + far ≤ tol Σ K LΩ`` (``lmax`` the largest radiance
    the rung may drop within the last rung's band: the derivation is at
    ``lightprobe.lighting.convolve._rungs``); else the group is summed
    again over the last rung, the lobe's own band.
    """
    fx, fy, fz = src.fd[0], src.fd[1], src.fd[2]
    f0, f1, f2, f3 = src.fv[0], src.fv[1], src.fv[2], src.fv[3]
    cx, cy, cz = src.cd[0], src.cd[1], src.cd[2]
    g_n = src.g_n
    b_hi = np.float32(rule.band_hi)
    pw, one, zero = np.float32(rule.power / 256.0), np.float32(1.0), np.float32(0.0)
    last_rung = rungs.lo_cos.size - 1
    rc, rs = rungs.rho_cos, rungs.rho_sin
    tol, far, lanes = rungs.tol, rungs.far, rungs.lanes
    bound = float(rungs.dbound[pick])
    acc = np.empty((4, 4), np.float32)
    for i in range(i0, i1, 4):
        last = min(i + 3, i1 - 1)  # a short group repeats its last normal
        ia, ib, ic, id_ = i, min(i + 1, last), min(i + 2, last), last
        ax, ay, az = normals[ia, 0], normals[ia, 1], normals[ia, 2]
        bx, by, bz = normals[ib, 0], normals[ib, 1], normals[ib, 2]
        qx, qy, qz = normals[ic, 0], normals[ic, 1], normals[ic, 2]
        dx, dy, dz = normals[id_, 0], normals[id_, 1], normals[id_, 2]
        rung = pick
        for _ in range(2):  # the rung picked, then (where it does not hold) the last
            t_cos, t_sin = np.float32(rungs.lo_cos[rung]), np.float32(rungs.lo_sin[rung])
            k_n = 0
            for r in range(cand.size):
                j = cand[r]
                b_lo = t_cos * rc[j] - t_sin * rs[j]  # cos(θ + ρ_j)
                ca = ax * cx[j] + ay * cy[j] + az * cz[j]
                cb = bx * cx[j] + by * cy[j] + bz * cz[j]
                cc = qx * cx[j] + qy * cy[j] + qz * cz[j]
                cd = dx * cx[j] + dy * cy[j] + dz * cz[j]
                if (
                    (b_lo <= ca <= b_hi)
                    or (b_lo <= cb <= b_hi)
                    or (b_lo <= cc <= b_hi)
                    or (b_lo <= cd <= b_hi)
                ):
                    near[k_n] = j
                    k_n += 1
            acc[:] = zero
            r = 0
            while r < k_n:  # runs of consecutive near texels: their children are contiguous
                e, k0, k1 = _child_run(near, r, k_n, g_n)
                x, y, z = fx[k0:k1], fy[k0:k1], fz[k0:k1]
                v0, v1, v2, v3 = f0[k0:k1], f1[k0:k1], f2[k0:k1], f3[k0:k1]
                s00 = s01 = s02 = s03 = s10 = s11 = s12 = s13 = zero
                s20 = s21 = s22 = s23 = s30 = s31 = s32 = s33 = zero
                for k in range(k1 - k0):
                    px, py, pz = x[k], y[k], z[k]
                    wa = _power_weight(one - (ax * px + ay * py + az * pz), pw, one)
                    wb = _power_weight(one - (bx * px + by * py + bz * pz), pw, one)
                    wc = _power_weight(one - (qx * px + qy * py + qz * pz), pw, one)
                    wd = _power_weight(one - (dx * px + dy * py + dz * pz), pw, one)
                    u0, u1, u2, u3 = v0[k], v1[k], v2[k], v3[k]
                    s00 += wa * u0
                    s01 += wa * u1
                    s02 += wa * u2
                    s03 += wa * u3
                    s10 += wb * u0
                    s11 += wb * u1
                    s12 += wb * u2
                    s13 += wb * u3
                    s20 += wc * u0
                    s21 += wc * u1
                    s22 += wc * u2
                    s23 += wc * u3
                    s30 += wd * u0
                    s31 += wd * u1
                    s32 += wd * u2
                    s33 += wd * u3
                acc[0, 0] += s00
                acc[0, 1] += s01
                acc[0, 2] += s02
                acc[0, 3] += s03
                acc[1, 0] += s10
                acc[1, 1] += s11
                acc[1, 2] += s12
                acc[1, 3] += s13
                acc[2, 0] += s20
                acc[2, 1] += s21
                acc[2, 2] += s22
                acc[2, 3] += s23
                acc[3, 0] += s30
                acc[3, 1] += s31
                acc[3, 2] += s32
                acc[3, 3] += s33
                r = e
            if rung == last_rung:
                break
            held = True
            for q in range(last - i + 1):
                n_in = 0.0
                for ch in range(lanes):
                    n_in += acc[q, ch]
                d_in = float(acc[q, 3])
                held = held and bound <= tol * d_in and lmax * bound + far <= tol * n_in
            if held:
                break
            rung = last_rung  # the lobe's own band, which holds everywhere
        for q in range(last - i + 1):
            for ch in range(4):
                out[i + q, ch] = acc[q, ch]


@nb.njit(cache=True, fastmath=True, inline="always")
def _power_weight(t, pw, one):
    """``(1 − t)^s`` by the series of :func:`power_band` (``pw = s / 256``)."""
    f32 = np.float32
    u = t * (f32(0.2) + t * (f32(1 / 6) + t * (f32(1 / 7) + t * f32(0.125))))
    u = -t * (one + t * (f32(0.5) + t * (f32(1 / 3) + t * (f32(0.25) + u)))) * pw
    u = max(u, -one)  # far outside the series' range: 0.367^256, nothing (never grows)
    w = one + u * (one + u * (f32(0.5) + u * (f32(1 / 6) + u * (f32(1 / 24) + u * f32(1 / 120)))))
    for _ in range(8):  # exp(s ln c) = exp(s ln c / 256)^256
        w *= w
    return w


@nb.njit(cache=True, nogil=True)
def _band_candidates(b, tx, ty, tz, cx, cy, cz, t_low, t_cut, blocks, cand):
    """The coarse texels ``j`` with ``t_low ≤ t·d_j ≤ t_cut`` (tile ``b``, axis
    ``t``) into ``cand``, in order, found within the :class:`CoarseBlocks`
    that can hold one (``blocks.low[b] ≤ t·dir ≤ blocks.cut[b]``: the band
    widened by a block's reach); their count."""
    bx, by, bz = blocks.dir[0], blocks.dir[1], blocks.dir[2]
    r, n, coarse = blocks.r, blocks.n, blocks.coarse
    low, cut = blocks.low[b], blocks.cut[b]
    t_n = 0
    for s in range(bx.size):
        c = tx * bx[s] + ty * by[s] + tz * bz[s]
        if c < low or c > cut:
            continue
        f = s // (n * n)
        y = (s - f * n * n) // n
        x = s - f * n * n - y * n
        for a in range(r):
            row = (f * coarse + y * r + a) * coarse + x * r
            for q in range(r):
                j = row + q
                c = tx * cx[j] + ty * cy[j] + tz * cz[j]
                if t_low <= c <= t_cut:
                    cand[t_n] = j
                    t_n += 1
    cand[:t_n].sort()  # runs of consecutive texels, as a scan in order finds them
    return t_n


@nb.njit(cache=True, nogil=True)
def _pick_rung(b, tx, ty, tz, cx, cy, cz, cand, rungs, lmax):
    """The narrowest rung of ``rungs`` (a :class:`BandRungs`) that tile ``b``
    (axis ``t``) can expect to hold, and the largest radiance it may drop
    (``lmax`` scratch ``(K,)``): over the tile's candidates ``cand``, the
    largest child radiance of those a rung may drop and the least mean
    radiance of those in the lobe's core (an estimate of its sum's radiance,
    with half the tolerance to spare; :func:`power_band` checks the sums)."""
    last = rungs.lo_cos.size - 1
    if last == 0:
        return 0, 0.0
    lmax[:] = 0.0
    floor = 3e38
    core = rungs.core[b]
    for r in range(cand.size):
        j = cand[r]
        c = tx * cx[j] + ty * cy[j] + tz * cz[j]
        if c >= core:
            floor = min(floor, float(rungs.crad[j]))
        for k in range(last):
            if c < rungs.drop[b, k]:
                lmax[k] = max(lmax[k], rungs.cmax[j])
    want = 0.5 * rungs.tol * rungs.d_est
    for k in range(last):
        bound = float(rungs.dbound[k])
        if bound <= want and float(lmax[k]) * bound + rungs.far <= want * floor:
            return k, float(lmax[k])
    return last, 0.0


@nb.njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def lobe_sum(lo, hi, nt, src, rule, rungs, blocks, out):
    """Two-scale lobe sum ``Σ_j K(n·d_j) v_j`` for the normals of tiles
    ``lo:hi`` of ``nt`` (a :class:`NormalTiles`), ``v = (LΩ, LΩ, LΩ, Ω)``,
    into ``out (N, 4)``; ``src`` a :class:`LobeTexels`, ``rule`` a
    :class:`LobeRule`, ``rungs`` a :class:`BandRungs` (a cosine power's band
    by series: :func:`power_band`), ``blocks`` a :class:`CoarseBlocks` (a
    band's candidates are looked for in the blocks that can hold one).

    Two scales (``rule.far``): a coarse texel within ``n·d > cos0`` is summed
    over its children, a farther one as itself, unless the horizon may cross
    it (``|n·d| < rim``) and its energy ``ce`` times ``rim_k`` exceeds the
    coarse estimate ``Σ_j w_j ce_j`` of the whole sum: then its children
    replace it.  A coarse texel whose energy spreads with variance ``4 s``
    (``cs``) weighs ``K + s ∇²K``, the second-order mean of ``K`` over it.
    A band (not ``rule.far``): only the children of the coarse texels with
    ``band_lo ≤ n·d ≤ band_hi`` are summed, nothing else.
    A fine texel weighs ``K`` at its centroid, unless (``horizon``) it lies
    within 3 ``fsig`` of the horizon in a coarse texel with ``n·d < rim``:
    then it weighs the mean of ``K`` (0 below the horizon) over a normal
    spread of ``n·l`` with that deviation, by 5-point Gauss-Hermite quadrature.
    The far pass (over every coarse texel, so that it vectorises) comes
    first, then the children of the near ones; the near ones are looked for
    once per tile among its candidates (:class:`NormalTiles`).
    """
    tab, lap = rule.tab, rule.lap
    scale = np.float32((tab.size - 1) / np.sqrt(0.5))
    top = np.float32(tab.size - 1.001)  # int(top) is the last interval
    half, zero = np.float32(0.5), np.float32(0.0)
    rim, cut, gate = np.float32(rule.rim), np.float32(rule.cos0), np.float32(rule.rim_k)
    b_lo, b_hi = np.float32(rule.band_lo), np.float32(rule.band_hi)
    cd, cv, cs, ce = src.cd, src.cv, src.cs, src.ce
    cx, cy, cz = cd[0], cd[1], cd[2]
    c0, c1, c2, c3 = cv[0], cv[1], cv[2], cv[3]
    fx, fy, fz = src.fd[0], src.fd[1], src.fd[2]
    f0, f1, f2, f3 = src.fv[0], src.fv[1], src.fv[2], src.fv[3]
    fsig, g_n = src.fsig, src.g_n
    normals, starts = nt.normals, nt.start
    m_n = cx.size
    near = np.empty(m_n, np.int64)
    cand = np.empty(m_n, np.int64)
    rung_max = np.empty(rungs.lo_cos.size, np.float32)
    for b in range(lo, hi):
        tx, ty, tz = nt.axis[b, 0], nt.axis[b, 1], nt.axis[b, 2]
        t_cut, t_low = nt.cut[b], nt.low[b]
        t_n = 0
        if not rule.far and blocks.r > 1:
            t_n = _band_candidates(b, tx, ty, tz, cx, cy, cz, t_low, t_cut, blocks, cand)
        else:
            for j in range(m_n):
                c = tx * cx[j] + ty * cy[j] + tz * cz[j]
                if rule.far:
                    keep = c > t_cut or abs(c) < t_low
                else:
                    keep = t_low <= c <= t_cut
                if keep:
                    cand[t_n] = j
                    t_n += 1
        if rule.power > 0.0 and not rule.far:
            pick, lmax = _pick_rung(b, tx, ty, tz, cx, cy, cz, cand[:t_n], rungs, rung_max)
            power_band(
                starts[b], starts[b + 1], normals, src, rule, rungs, pick, lmax, cand[:t_n],
                near, out,
            )  # fmt: skip
            continue
        for i in range(starts[b], starts[b + 1]):
            nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
            a0 = a1 = a2 = a3 = ae = zero
            k_n = 0
            if rule.far:
                for j in range(m_n):
                    c = nx * cx[j] + ny * cy[j] + nz * cz[j]
                    w = _coarse_weight(c, cs[j], tab, lap, half, scale, top, zero)
                    ae += w * ce[j]
                    w *= np.float32(c <= cut)
                    a0 += w * c0[j]
                    a1 += w * c1[j]
                    a2 += w * c2[j]
                    a3 += w * c3[j]
                limit = ae / gate
                for r in range(t_n):  # recomputed: storing them stops the pass above vectorising
                    j = cand[r]
                    c = nx * cx[j] + ny * cy[j] + nz * cz[j]
                    if c > cut or (c < rim and c > -rim and ce[j] > limit):
                        near[k_n] = j
                        k_n += 1
            else:
                for r in range(t_n):
                    j = cand[r]
                    c = nx * cx[j] + ny * cy[j] + nz * cz[j]
                    if b_lo <= c <= b_hi:
                        near[k_n] = j
                        k_n += 1
            r = 0
            while r < k_n:  # runs of consecutive near texels: their children are contiguous
                e, k0, k1 = _child_run(near, r, k_n, g_n)
                # views from 0: LLVM vectorises this loop over them, not over
                # k0:k1 of the whole arrays (bench/README.md, "Lighting")
                x, y, z = fx[k0:k1], fy[k0:k1], fz[k0:k1]
                v0, v1, v2, v3 = f0[k0:k1], f1[k0:k1], f2[k0:k1], f3[k0:k1]
                for k in range(k1 - k0):
                    c = nx * x[k] + ny * y[k] + nz * z[k]
                    g = min(np.sqrt(max(half - half * c, zero)) * scale, top)
                    q = np.int32(g)
                    w = tab[q] + (g - np.float32(q)) * (tab[q + 1] - tab[q])
                    a0 += w * v0[k]
                    a1 += w * v1[k]
                    a2 += w * v2[k]
                    a3 += w * v3[k]
                r = e
            for r in range(k_n):
                j = near[r]
                c = nx * cx[j] + ny * cy[j] + nz * cz[j]
                if rule.far and c <= cut:  # counted as itself in the far pass: take it back
                    w = _coarse_weight(c, cs[j], tab, lap, half, scale, top, zero)
                    a0 -= w * c0[j]
                    a1 -= w * c1[j]
                    a2 -= w * c2[j]
                    a3 -= w * c3[j]
                if not rule.horizon or c >= rim:
                    continue  # the horizon crosses none of its children
                for k in range(j * g_n, (j + 1) * g_n):  # the few it crosses: mean - centre
                    c = nx * fx[k] + ny * fy[k] + nz * fz[k]
                    if abs(c) >= 3.0 * fsig[k]:
                        continue
                    w = zero
                    for h in range(6):
                        ch = c + fsig[k] * _GH_X[h] if h < 5 else c
                        g = min(np.sqrt(max(half - half * ch, zero)) * scale, top)
                        q = np.int32(g)
                        kh = tab[q] + (g - np.float32(q)) * (tab[q + 1] - tab[q])
                        w += _GH_W[h] * kh if h < 5 else -kh
                    a0 += w * f0[k]
                    a1 += w * f1[k]
                    a2 += w * f2[k]
                    a3 += w * f3[k]
            out[i, 0], out[i, 1], out[i, 2], out[i, 3] = a0, a1, a2, a3

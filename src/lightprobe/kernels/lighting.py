"""Kernels of the lighting module: SH sums, lobe sums and brute-force references.

Each is a serial ``nogil`` kernel of an index range ``lo:hi``, run in threads
by :func:`lightprobe.parallel.threads` (no ``prange``: numba's parallel pass
costs seconds of compiling per kernel on a first run); the few called with
whole arrays are thin wrappers that do so.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from ..parallel import threads
from .plan import level_texel, texel_direction
from .projections import CUBE, to_uv


class TexelBlocks(NamedTuple):
    """The texels of a cube or lat-long map, in blocks, for :func:`cosine_blocks`.

    Texels ``start[b]:start[b + 1]`` form block ``b``, all within the cone of
    axis ``b_dir[b]`` whose radius has sine-of-complement ``b_sin[b]`` (a
    normal with ``n·b_dir ≥ b_sin`` has the whole block above its horizon).
    Per texel, in the map's stored frame: centre ``dir``, vector solid angle
    ``vec = ∫ ω dω``, sine of its angular radius ``sin_r``, solid angle
    ``area``; for its sub-texels, a cube texel's four corners on the cube's
    surface ``corner`` (x−y−, x+y−, x+y+, x−y+), a lat-long texel's
    ``bounds`` ``(θ0, θ1, φ0, φ1)`` (``latlong`` true).
    """

    start: np.ndarray
    b_dir: np.ndarray
    b_sin: np.ndarray
    dir: np.ndarray
    vec: np.ndarray
    sin_r: np.ndarray
    area: np.ndarray
    corner: np.ndarray
    bounds: np.ndarray
    latlong: bool


# Gauss-Legendre rule, 4 points on [0, 1].
_GL_X = np.array([0.0694318442029737, 0.3300094782075719, 0.6699905217924281, 0.9305681557970263])
_GL_W = np.array([0.1739274225687269, 0.3260725774312731, 0.3260725774312731, 0.1739274225687269])


@nb.njit(cache=True)
def _cube_row(nx, ny, nz, c00, ax, ay, az, beta, b, bx, by, bz):
    """``∫_0^1 max(0, n·p) / |p|⁴ da`` along the row ``p = c00 + b B + a A``:
    ``n·p = α + β a`` is positive on one interval, where the integrand is
    smooth: 4-point Gauss-Legendre there."""
    px, py, pz = c00[0] + b * bx, c00[1] + b * by, c00[2] + b * bz
    alpha = nx * px + ny * py + nz * pz
    lo, hi = 0.0, 1.0
    if beta > 0.0:
        lo = max(lo, -alpha / beta)
    elif beta < 0.0:
        hi = min(hi, -alpha / beta)
    elif alpha <= 0.0:
        return 0.0
    if hi <= lo:
        return 0.0
    row = 0.0
    for g in range(4):
        a = lo + (hi - lo) * _GL_X[g]
        qx, qy, qz = px + a * ax, py + a * ay, pz + a * az
        r2 = qx * qx + qy * qy + qz * qz
        row += _GL_W[g] * max(alpha + beta * a, 0.0) / (r2 * r2)
    return row * (hi - lo)


@nb.njit(cache=True)
def _clipped_cosine_cube(nx, ny, nz, corner):
    """``∫_texel max(0, n·ω) dω`` of a cube texel the horizon crosses.

    The texel is the square ``p(a, b) = c00 + a A + b B`` (``a, b ∈ [0, 1]``)
    on the cube's surface, seen from the centre: ``dω = D da db / |p|³`` with
    ``D = |(A × B)·c00|`` and ``n·ω = n·p / |p|``.  Along a row (``b``
    fixed) ``n·p = α + β a`` is linear, positive on one interval of ``a``
    (:func:`_cube_row`).  The row integral is smooth in ``b`` except where
    the horizon leaves the texel through its sides ``a = 0`` or ``a = 1``
    (``n·(c00 + b B) = 0``, ``n·(c00 + A + b B) = 0``): 4-point
    Gauss-Legendre on each piece between those breaks.
    """
    c00, c10, c01 = corner[0], corner[1], corner[3]
    ax, ay, az = c10[0] - c00[0], c10[1] - c00[1], c10[2] - c00[2]
    bx, by, bz = c01[0] - c00[0], c01[1] - c00[1], c01[2] - c00[2]
    d = abs(
        c00[0] * (ay * bz - az * by) + c00[1] * (az * bx - ax * bz) + c00[2] * (ax * by - ay * bx)
    )
    beta = nx * ax + ny * ay + nz * az
    nb_ = nx * bx + ny * by + nz * bz
    n0 = nx * c00[0] + ny * c00[1] + nz * c00[2]
    cuts = np.empty(4)
    m = 0
    cuts[m] = 0.0
    m += 1
    if nb_ != 0.0:
        for r0 in (-n0 / nb_, -(n0 + beta) / nb_):
            if 0.0 < r0 < 1.0:
                cuts[m] = r0
                m += 1
    cuts[m] = 1.0
    m += 1
    cuts[:m].sort()
    acc = 0.0
    for q in range(m - 1):
        b0, b1 = cuts[q], cuts[q + 1]
        for g in range(4):
            b = b0 + (b1 - b0) * _GL_X[g]
            acc += (
                _GL_W[g] * (b1 - b0) * _cube_row(nx, ny, nz, c00, ax, ay, az, beta, b, bx, by, bz)
            )
    return acc * d


@nb.njit(cache=True)
def _latlong_ring(nx, ny, nz, theta, bounds):
    """``∫_{φ0}^{φ1} max(0, n·d) dφ`` on the ring of polar angle ``θ``.

    ``n·d = a + b sin φ + c cos φ`` (``a = n_y cos θ``, ``b = n_x sin θ``,
    ``c = −n_z sin θ``) has the antiderivative ``G = a φ − b cos φ + c sin φ``;
    its roots are ``φ = ψ ± δ`` with ``(cos ψ, sin ψ) = (c, b)/ρ``,
    ``cos δ = −a/ρ``, ``ρ = |(b, c)|``, so their sines and cosines are
    algebraic; ``G`` is summed over the parts of ``[φ0, φ1]`` between them
    where ``n·d > 0``.  ``bounds`` holds ``θ0, θ1, φ0, φ1`` and the sines and
    cosines of ``φ0, φ1``.
    """
    p0, p1, s0, c0, s1, c1 = bounds[2], bounds[3], bounds[4], bounds[5], bounds[6], bounds[7]
    st, ct = np.sin(theta), np.cos(theta)
    a, b, c = ny * ct, nx * st, -nz * st
    f0 = a + b * s0 + c * c0
    rr2 = b * b + c * c
    disc = rr2 - a * a
    if disc <= 0.0:  # one sign all round the ring
        if f0 <= 0.0:
            return 0.0
        return a * (p1 - p0) - b * (c1 - c0) + c * (s1 - s0)
    sd = np.sqrt(disc)
    width = p1 - p0
    # the roots' offsets from φ0, in [0, 2π), with their sines and cosines
    o1, o2 = 10.0, 10.0
    sr1 = cr1 = sr2 = cr2 = 0.0
    for k in range(2):
        sg = -1.0 if k == 0 else 1.0
        cr = (-a * c - sg * b * sd) / rr2
        sr = (-a * b + sg * c * sd) / rr2
        o = np.arctan2(sr * c0 - cr * s0, cr * c0 + sr * s0)
        if o < 0.0:
            o += 2.0 * np.pi
        if o < width:
            if o < o1:
                o2, sr2, cr2 = o1, sr1, cr1
                o1, sr1, cr1 = o, sr, cr
            else:
                o2, sr2, cr2 = o, sr, cr
    # pieces [φ0, r1], [r1, r2], [r2, φ1], as far as the roots exist
    if o1 >= width:
        return _ring_piece(a, b, c, p0, s0, c0, p1, s1, c1)
    ring = _ring_piece(a, b, c, p0, s0, c0, p0 + o1, sr1, cr1)
    if o2 >= width:
        return ring + _ring_piece(a, b, c, p0 + o1, sr1, cr1, p1, s1, c1)
    ring += _ring_piece(a, b, c, p0 + o1, sr1, cr1, p0 + o2, sr2, cr2)
    return ring + _ring_piece(a, b, c, p0 + o2, sr2, cr2, p1, s1, c1)


@nb.njit(cache=True, inline="always")
def _ring_piece(a, b, c, x0, s0, c0, x1, s1, c1):
    """``G(x1) − G(x0)`` if ``n·d > 0`` on the piece (no root inside it; its
    middle's sine and cosine from the endpoints': it is shorter than π)."""
    sm, cm = s0 + s1, c0 + c1
    if a * np.sqrt(sm * sm + cm * cm) + b * sm + c * cm <= 0.0:
        return 0.0
    return a * (x1 - x0) - b * (c1 - c0) + c * (s1 - s0)


@nb.njit(cache=True)
def _clipped_cosine_latlong(nx, ny, nz, bounds):
    """The same for a lat-long texel ``[θ0, θ1] x [φ0, φ1]``:
    ``∫ sin θ R(θ) dθ`` with ``R`` the ring integral (:func:`_latlong_ring`).
    ``R`` is smooth in ``θ`` except where the horizon crosses the meridians
    ``φ0``, ``φ1`` (``n_y cos θ + sin θ (n_x sin φ − n_z cos φ) = 0``) or
    turns (its extreme polar angles ``|π/2 − θ_n|``, ``π − |π/2 − θ_n|``):
    4-point Gauss-Legendre on each piece between those breaks."""
    t0, t1, p0, p1 = bounds[0], bounds[1], bounds[2], bounds[3]
    cuts = np.empty(6)
    m = 0
    cuts[m] = t0
    m += 1
    t_n = np.arccos(min(max(ny, -1.0), 1.0))
    for phi in (p0, p1):
        r0 = np.arctan2(-ny, nx * np.sin(phi) - nz * np.cos(phi))
        if r0 < 0.0:
            r0 += np.pi
        if t0 < r0 < t1:
            cuts[m] = r0
            m += 1
    for r0 in (abs(0.5 * np.pi - t_n), np.pi - abs(0.5 * np.pi - t_n)):
        if t0 < r0 < t1:
            cuts[m] = r0
            m += 1
    cuts[m] = t1
    m += 1
    cuts[:m].sort()
    acc = 0.0
    for q in range(m - 1):
        x0, x1 = cuts[q], cuts[q + 1]
        for g in range(4):
            th = x0 + (x1 - x0) * _GL_X[g]
            acc += _GL_W[g] * (x1 - x0) * np.sin(th) * _latlong_ring(nx, ny, nz, th, bounds)
    return acc


def cosine_blocks(normals, blocks, block_sum, radiance, out):
    """:func:`cosine_block_range` over every normal, in threads."""
    n = normals.shape[0]
    threads(cosine_block_range, n, normals, blocks, block_sum, radiance, out, grain=8)


@nb.njit(cache=True, nogil=True)
def cosine_block_range(lo, hi, normals, blocks, block_sum, radiance, out):
    """``E(n) = Σ_j L_j ∫_texel_j max(0, n·ω) dω`` for the normals ``lo:hi``, float64.

    ``normals`` in the map's stored frame; ``blocks`` a :class:`TexelBlocks`;
    ``block_sum[b, c]`` is ``Σ_{j ∈ b} L_jc vec_j``.  A block wholly above the
    horizon of ``n`` contributes ``n · block_sum`` (exact: the cosine is
    linear in ω there), one wholly below nothing; in the others, a texel
    wholly above contributes ``L_j n·vec_j``, one the horizon crosses ``L_j``
    times its clipped cosine.
    """
    c_n = radiance.shape[1]
    start, b_dir, b_sin = blocks.start, blocks.b_dir, blocks.b_sin
    t_dir, vec, sin_r = blocks.dir, blocks.vec, blocks.sin_r
    acc = np.empty(c_n)
    for i in range(lo, hi):
        nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        acc[:] = 0.0
        for b in range(b_sin.size):
            c = nx * b_dir[b, 0] + ny * b_dir[b, 1] + nz * b_dir[b, 2]
            if c >= b_sin[b]:
                for ch in range(c_n):
                    acc[ch] += (
                        nx * block_sum[b, ch, 0]
                        + ny * block_sum[b, ch, 1]
                        + nz * block_sum[b, ch, 2]
                    )
                continue
            if c <= -b_sin[b]:
                continue
            for j in range(start[b], start[b + 1]):
                c = nx * t_dir[j, 0] + ny * t_dir[j, 1] + nz * t_dir[j, 2]
                if c <= -sin_r[j]:
                    continue
                if c >= sin_r[j]:
                    w = nx * vec[j, 0] + ny * vec[j, 1] + nz * vec[j, 2]
                elif blocks.latlong:
                    w = _clipped_cosine_latlong(nx, ny, nz, blocks.bounds[j])
                else:
                    w = _clipped_cosine_cube(nx, ny, nz, blocks.corner[j])
                for ch in range(c_n):
                    acc[ch] += w * radiance[j, ch]
        for ch in range(c_n):
            out[i, ch] = acc[ch]


@nb.njit(cache=True, inline="always")
def _v_smith_ggx_correlated(nov, nol, a2):
    """Height-correlated Smith visibility ``G / (4 n·v n·l)`` (Heitz 2014)."""
    gv = nol * np.sqrt(nov * nov * (1.0 - a2) + a2)
    gl = nov * np.sqrt(nol * nol * (1.0 - a2) + a2)
    return 0.5 / (gv + gl)


@nb.njit(cache=True, inline="always")
def _v_smith_ggx_separable(nov, nol, a2):
    """Separable Smith visibility ``G1(v) G1(l) / (4 n·v n·l)``."""
    gv = nov + np.sqrt(nov * nov * (1.0 - a2) + a2)
    gl = nol + np.sqrt(nol * nol * (1.0 - a2) + a2)
    return 1.0 / (gv * gl)


@nb.njit(cache=True, nogil=True)
def dfg_table(lo, hi, nov, roughness, u1, u2, correlated, out):
    """Split-sum DFG terms by GGX importance sampling, float64.

    For ``n·v = nov[i]`` and ``roughness[j]`` (α = roughness², ``j`` in ``lo:hi``), over samples
    ``H`` of the GGX distribution (``u1, u2`` a low-discrepancy set) with
    ``L = reflect(-V, H)``, the weight of a sample is
    ``G_vis = 4 V(n·v, n·l) n·l (v·h) / (n·h)`` and
    ``out[j, i] = (Σ (1 - Fc) G_vis, Σ Fc G_vis) / N`` with ``Fc = (1 - v·h)^5``.
    """
    n_s = u1.size
    cos_phi = np.cos(2.0 * np.pi * u1)  # the per-sample tables, built outside the loops
    for j in range(lo, hi):
        a = roughness[j] * roughness[j]
        a2 = a * a
        hx_k = np.empty(n_s)
        hz_k = np.empty(n_s)
        for k in range(n_s):
            cos_t = np.sqrt((1.0 - u2[k]) / (1.0 + (a2 - 1.0) * u2[k]))
            hx_k[k] = np.sqrt(1.0 - cos_t * cos_t) * cos_phi[k]  # V is in the xz plane:
            hz_k[k] = cos_t  # h.y drops out
        for i in range(nov.size):
            nv = nov[i]
            vx, vz = np.sqrt(1.0 - nv * nv), nv
            sa = 0.0
            sb = 0.0
            for k in range(n_s):
                hx, hz = hx_k[k], hz_k[k]
                voh = vx * hx + vz * hz
                lz = 2.0 * voh * hz - vz
                if lz <= 0.0 or voh <= 0.0:
                    continue
                vis = (
                    _v_smith_ggx_correlated(nv, lz, a2)
                    if correlated
                    else _v_smith_ggx_separable(nv, lz, a2)
                )
                g = 4.0 * vis * lz * voh / hz
                fc = (1.0 - voh) ** 5
                sa += (1.0 - fc) * g
                sb += fc * g
            out[j, i, 0] = sa / n_s
            out[j, i, 1] = sb / n_s


class FisPyramid(NamedTuple):
    """The padded cube pyramid :func:`fis_filter` reads: ``values (B, C)``,
    the cube's ``basis``, level-0 faces ``n0``², and per level its padded
    width ``lw``, height ``lh`` and start ``offsets`` in ``values``."""

    values: np.ndarray
    basis: np.ndarray
    n0: float
    lw: np.ndarray
    lh: np.ndarray
    offsets: np.ndarray


class FisSamples(NamedTuple):
    """Samples fixed in the lobe's frame: ``cos_t, sin_t`` of the angle from
    the axis, ``cos_p, sin_p`` of the azimuth, ``weight`` (summing to 1),
    and the pyramid level ``lev`` (and ``frac`` towards the next) each reads."""

    cos_t: np.ndarray
    sin_t: np.ndarray
    cos_p: np.ndarray
    sin_p: np.ndarray
    weight: np.ndarray
    lev: np.ndarray
    frac: np.ndarray


@nb.njit(cache=True, nogil=True, fastmath=True)
def fis_filter(lo, hi, pyr, smp, dst, out):
    """Filtered importance sampling of a symmetric lobe around the output
    directions ``lo:hi`` of ``dst`` (the plan grid of the output, see
    kernels.plan) into ``out (N, C)``.

    Sample ``k`` of ``smp`` (a :class:`FisSamples`) reads the pyramid ``pyr``
    (a :class:`FisPyramid`) between levels ``lev[k]`` and ``lev[k] + 1`` with
    fraction ``frac[k]`` (*Křivánek & Colbert 2008*); the result is
    ``Σ_k weight[k] L_k``.
    """
    values, basis, n0 = pyr.values, pyr.basis, pyr.n0
    lw, lh, offsets = pyr.lw, pyr.lh, pyr.offsets
    cos_t, sin_t, cos_p, sin_p = smp.cos_t, smp.sin_t, smp.cos_p, smp.sin_p
    weight, lev, frac = smp.weight, smp.lev, smp.frac
    c_n = values.shape[1]
    n_s = cos_t.size
    acc = np.empty(c_n)
    for t in range(lo, hi):
        nx, ny, nz, _ = texel_direction(dst, t)
        # tangent frame around n
        if abs(ny) < 0.999:
            ax, ay, az = nz, 0.0, -nx  # cross((0, 1, 0), n)
        else:
            ax, ay, az = 0.0, -nz, ny  # cross((1, 0, 0), n)
        inv = 1.0 / np.sqrt(ax * ax + ay * ay + az * az)
        ax, ay, az = ax * inv, ay * inv, az * inv
        bx, by, bz = ny * az - nz * ay, nz * ax - nx * az, nx * ay - ny * ax
        acc[:] = 0.0
        for k in range(n_s):
            cp, sp = cos_p[k], sin_p[k]
            lx = cos_t[k] * nx + sin_t[k] * (cp * ax + sp * bx)
            ly = cos_t[k] * ny + sin_t[k] * (cp * ay + sp * by)
            lz = cos_t[k] * nz + sin_t[k] * (cp * az + sp * bz)
            f, u, v = to_uv(np.int64(CUBE), basis, lx, ly, lz)
            px, py = u * n0 - 0.5, v * n0 - 0.5
            w1 = weight[k] * frac[k]
            for step in range(2):
                w = weight[k] - w1 if step == 0 else w1
                if w == 0.0:
                    continue
                lv = lev[k] + step
                b, p, fx, fy = level_texel(f, px, py, lv, lw[lv], lh[lv], offsets[lv])
                w00, w10 = w * (1.0 - fx) * (1.0 - fy), w * fx * (1.0 - fy)
                w01, w11 = w * (1.0 - fx) * fy, w * fx * fy
                for c in range(c_n):
                    acc[c] += (
                        w00 * values[b, c]
                        + w10 * values[b + 1, c]
                        + w01 * values[b + p, c]
                        + w11 * values[b + p + 1, c]
                    )
        for c in range(c_n):
            out[t, c] = acc[c]


@nb.njit(cache=True, nogil=True)
def lobe_convolve(lo, hi, normals, dirs, areas, radiance, theta_step, table, out):
    """``Σ L_j K(∠(n, d_j)) Ω_j / Σ K Ω_j`` for the normals ``lo:hi``, K tabulated
    in angle, float64."""
    c_n = radiance.shape[1]
    n_tab = table.size
    acc = np.empty(c_n)
    for i in range(lo, hi):
        acc[:] = 0.0
        wsum = 0.0
        for j in range(dirs.shape[0]):
            c = normals[i, 0] * dirs[j, 0] + normals[i, 1] * dirs[j, 1] + normals[i, 2] * dirs[j, 2]
            g = np.arccos(min(max(c, -1.0), 1.0)) / theta_step
            k = int(g)
            if k >= n_tab - 1:
                continue
            w = (table[k] + (g - k) * (table[k + 1] - table[k])) * areas[j]
            if w > 0.0:
                wsum += w
                for ch in range(c_n):
                    acc[ch] += w * radiance[j, ch]
        for ch in range(c_n):
            out[i, ch] = acc[ch] / wsum if wsum > 0.0 else 0.0


@nb.njit(cache=True, nogil=True)
def lobe_add(lo, hi, dst, dirs, energy, theta_step, table, norm, out):
    """``out[t] += Σ_j energy_j K(∠(n_t, d_j)) / norm`` for a few bright texels ``j``
    and the output texels ``t`` in ``lo:hi`` of the plan grid ``dst``.

    ``energy_j = L_j Ω_j`` and ``norm = ∫ K dω``: the exact lobe integral of
    texels too bright for sampling to resolve.
    """
    c_n = energy.shape[1]
    n_tab = table.size
    for t in range(lo, hi):
        nx, ny, nz, _ = texel_direction(dst, t)
        for j in range(dirs.shape[0]):
            c = nx * dirs[j, 0] + ny * dirs[j, 1] + nz * dirs[j, 2]
            g = np.arccos(min(max(c, -1.0), 1.0)) / theta_step
            k = int(g)
            if k >= n_tab - 1:
                continue
            w = (table[k] + (g - k) * (table[k + 1] - table[k])) / norm
            if w > 0.0:
                for ch in range(c_n):
                    out[t, ch] += w * energy[j, ch]


@nb.njit(cache=True)
def sh_eval(x, y, z, bands, norm, out):
    """Real SH basis at one unit direction into ``out (bands²,)``.

    ``norm[l, m]`` holds ``sqrt((2l+1)/4π (l−m)!/(l+m)!)``.  Associated Legendre
    functions by the stable recurrence on ``z`` (no Condon-Shortley phase);
    ``cos(mφ) sin^m θ``, ``sin(mφ) sin^m θ`` as ``Re, Im (x + iy)^m``.
    """
    c, s = 1.0, 0.0
    q_mm = 1.0  # (2m - 1)!!
    for m in range(bands):
        if m > 0:
            q_mm *= 2 * m - 1
        q_prev, q = 0.0, q_mm
        for lv in range(m, bands):
            if lv == m + 1:
                q_prev, q = q, z * (2 * m + 1) * q_mm
            elif lv > m + 1:
                q_prev, q = q, ((2 * lv - 1) * z * q - (lv + m - 1) * q_prev) / (lv - m)
            k = norm[lv, m]
            if m == 0:
                out[lv * lv + lv] = k * q
            else:
                out[lv * lv + lv + m] = 1.4142135623730951 * k * q * c
                out[lv * lv + lv - m] = 1.4142135623730951 * k * q * s
        c, s = c * x - s * y, c * y + s * x


@nb.njit(cache=True, nogil=True)
def sh_basis_rows(lo, hi, d, bands, norm, out):
    """:func:`sh_eval` at the directions ``d[lo:hi]`` of ``d (N, 3)`` into ``out (N, bands²)``."""
    for i in range(lo, hi):
        sh_eval(d[i, 0], d[i, 1], d[i, 2], bands, norm, out[i])


def sh_basis_many(d, bands, norm, out):
    """:func:`sh_basis_rows` over every direction, in threads."""
    threads(sh_basis_rows, d.shape[0], d, bands, norm, out, grain=1024)


def sh_basis_few(d, bands, norm, out):
    """:func:`sh_basis_rows` over every direction in this thread (a few
    thousand, where handing them to threads costs more than the work)."""
    sh_basis_rows(0, d.shape[0], d, bands, norm, out)


#: :func:`sh_project` sums a map in this many chunks (then adds them up).
_SH_CHUNKS = 64


def sh_project(grid, frame, area, radiance, bands, norm):
    """``Σ_texels L · Y_k(frame d) · Ω`` of a map, float64 ``(bands², C)``: the
    partial sums of :func:`sh_project_chunks`, in threads, then their sum."""
    part = np.zeros((_SH_CHUNKS, bands * bands, radiance.shape[1]))
    threads(sh_project_chunks, _SH_CHUNKS, grid, frame, area, radiance, bands, norm, part, grain=1)
    return part.sum(axis=0)


@nb.njit(cache=True, nogil=True)
def sh_project_chunks(lo, hi, grid, frame, area, radiance, bands, norm, part):
    """Chunks ``lo:hi`` of ``part.shape[0]`` of ``Σ_texels L · Y_k(frame d) · Ω``
    into ``part[b]`` ``(bands², C)``.

    Directions come from the projection kernels, texel by texel, so no
    direction array is built.
    """
    n = grid[4] * grid[5] * grid[6]
    c_n = radiance.shape[1]
    k_n = bands * bands
    chunks = part.shape[0]
    step = (n + chunks - 1) // chunks
    y_k = np.empty(k_n)
    for b in range(lo, hi):
        for t in range(b * step, min(n, (b + 1) * step)):
            a = area[t]
            if a == 0.0:
                continue
            dx, dy, dz, _ = texel_direction(grid, t)
            sh_eval(
                frame[0, 0] * dx + frame[0, 1] * dy + frame[0, 2] * dz,
                frame[1, 0] * dx + frame[1, 1] * dy + frame[1, 2] * dz,
                frame[2, 0] * dx + frame[2, 1] * dy + frame[2, 2] * dz,
                bands,
                norm,
                y_k,
            )
            for k in range(k_n):
                wk = y_k[k] * a
                for c in range(c_n):
                    part[b, k, c] += wk * radiance[t, c]

"""Building conversion plans: footprints, sample grids, bilinear taps, and the taps
expanded into a sparse operator over level-0 source texels.

See :mod:`lightprobe.resample` for what a plan is and why; this module is
the arithmetic, per output texel, in serial kernels of a range that
:func:`lightprobe.parallel.threads` runs in parallel.  A "grid" below is the tuple
``(kind, basis, rule_x, rule_y, F, H, W)`` describing one projection at one
size; rules are 0 centre ``(i + 0.5) / n``, 1 edge ``i / (n - 1)``, 2 corner
``i / n``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .projections import ANGULAR, PARABOLOID, SPHERE, from_uv, to_uv
from .resample import FRAC_ONE, PLAIN, corner_weights


@nb.njit(cache=True, inline="always")
def to_index(u, n, rule):
    if rule == 1:
        return u * max(n - 1, 1)
    return u * n - (0.5 if rule == 0 else 0.0)


@nb.njit(cache=True, inline="always")
def to_uv_coord(x, n, rule):
    if rule == 1:
        return x / max(n - 1, 1)
    return (x + (0.5 if rule == 0 else 0.0)) / n


@nb.njit(cache=True)
def direction_at(kind, basis, rx, ry, h, w, face, x, y):
    """Direction at continuous texel indices ``(x, y)`` of ``face``."""
    return from_uv(kind, basis, face, to_uv_coord(x, w, rx), to_uv_coord(y, h, ry))


@nb.njit(cache=True, inline="always")
def texel_direction(grid, t):
    """Direction (and inside flag) of the centre of flat texel ``t`` of ``grid``."""
    kind, basis, rx, ry, _, h, w = grid
    face, y, x = t // (h * w), (t // w) % h, t % w
    return direction_at(kind, basis, rx, ry, h, w, face, float(x), float(y))


@nb.njit(cache=True)
def inside_uv(kind, u, v):
    """Pull ``(u, v)`` just inside the disc of a disc projection."""
    if kind == SPHERE or kind == ANGULAR:
        a, b = 2.0 * u - 1.0, 1.0 - 2.0 * v
        r = math.hypot(a, b)
        k = (1.0 - 1e-9) / r if r > 1.0 - 1e-9 else 1.0
        return 0.5 * (a * k + 1.0), 0.5 * (1.0 - b * k)
    if kind == PARABOLOID:
        shift = 0.5 if u >= 0.5 else 0.0
        a, b = 4.0 * (u - shift) - 1.0, 1.0 - 2.0 * v
        r = math.hypot(a, b)
        k = (1.0 - 1e-9) / r if r > 1.0 - 1e-9 else 1.0
        return 0.25 * (a * k + 1.0) + shift, 0.5 * (1.0 - b * k)
    return u, v


@nb.njit(cache=True, inline="always")
def level_texel(f, px, py, lev, lev_w, lev_h, lev_offset):
    """Bilinear tap ``(base, pitch, fx, fy)`` of face ``f`` at level-0 texel
    coordinates ``(px, py)``, read at level ``lev`` of a padded pyramid whose
    width, height and offset there are ``lev_w, lev_h, lev_offset``.

    Level ``l`` texel ``i`` covers level-0 texels ``[i 2^l, (i + 1) 2^l)``, so
    its centre is at level-0 index ``(i + 0.5) 2^l - 0.5``; every level has a
    one-texel pad, hence the ``+ 1``.  Scalars only (no array references are
    counted in a caller's loop).
    """
    scale = 1.0 / (1 << lev)
    gx = (px + 0.5) * scale + 0.5
    gy = (py + 0.5) * scale + 0.5
    ix = min(max(math.floor(gx), 0.0), float(lev_w))
    iy = min(max(math.floor(gy), 0.0), float(lev_h))
    pitch = lev_w + 2
    base = lev_offset + (f * (lev_h + 2) + int(iy)) * pitch + int(ix)
    return base, pitch, min(max(gx - ix, 0.0), 1.0), min(max(gy - iy, 0.0), 1.0)


@nb.njit(cache=True)
def tap(kind, basis, rx, ry, h, w, lw, lh, offsets, x, y, z, lev):
    """Bilinear tap ``(base, stride, fx, fy)`` of direction ``(x, y, z)`` at level
    ``lev`` (:func:`level_texel`).  Callers pass ``lev`` as int64: an int32
    level and a literal 0 compiled it twice."""
    f, u, v = to_uv(kind, basis, x, y, z)
    px, py = to_index(u, w, rx), to_index(v, h, ry)
    return level_texel(f, px, py, lev, lw[lev], lh[lev], offsets[lev])


@nb.njit(cache=True, inline="always")
def rotate(m, x, y, z):
    """``m (3, 3)`` times ``(x, y, z)``."""
    return (
        m[0, 0] * x + m[0, 1] * y + m[0, 2] * z,
        m[1, 0] * x + m[1, 1] * y + m[1, 2] * z,
        m[2, 0] * x + m[2, 1] * y + m[2, 2] * z,
    )


@nb.njit(cache=True)
def _edge(kind, basis, rx, ry, h, w, face, x, y, ox, oy):
    """``d(x + ox, y + oy) - d(x - ox, y - oy)``."""
    x1, y1, z1, _ = direction_at(kind, basis, rx, ry, h, w, face, x + ox, y + oy)
    x0, y0, z0, _ = direction_at(kind, basis, rx, ry, h, w, face, x - ox, y - oy)
    return x1 - x0, y1 - y0, z1 - z0


@nb.njit(cache=True)
def footprint_axes(src, dst, m, face, x, y):
    """The edge vectors of output texel ``(face, x, y)`` in the source's pixel
    axes: ``(a0, b0)`` for the output's x edge and ``(a1, b1)`` for its y edge,
    in level-0 source texels along the source's x and y, and the source
    texel coordinates ``(px, py)`` of its centre.

    The texel's edge vectors ``t`` (in the source frame) are written in the
    source's pixel axes ``e = ∂d/∂x, ∂d/∂y`` by least squares (the streamed
    pass has them in closed form: :func:`lightprobe.kernels.stream.source_axes`).
    """
    sk, sb, srx, sry, _, sh, sw = src
    dk, db, drx, dry, _, dh, dw = dst
    ax, ay, az = _edge(dk, db, drx, dry, dh, dw, face, x, y, 0.5, 0.0)
    txx, txy, txz = rotate(m, ax, ay, az)
    ax, ay, az = _edge(dk, db, drx, dry, dh, dw, face, x, y, 0.0, 0.5)
    tyx, tyy, tyz = rotate(m, ax, ay, az)
    cx, cy, cz, _ = direction_at(dk, db, drx, dry, dh, dw, face, x, y)
    qx, qy, qz = rotate(m, cx, cy, cz)
    sf, su, sv = to_uv(sk, sb, qx, qy, qz)
    px, py = to_index(su, sw, srx), to_index(sv, sh, sry)
    ex, ey, ez = _edge(sk, sb, srx, sry, sh, sw, sf, px, py, 0.5, 0.0)
    fx, fy, fz = _edge(sk, sb, srx, sry, sh, sw, sf, px, py, 0.0, 0.5)
    g11 = ex * ex + ey * ey + ez * ez
    g22 = fx * fx + fy * fy + fz * fz
    g12 = ex * fx + ey * fy + ez * fz
    det = max(g11 * g22 - g12 * g12, 1e-30)
    p, q = ex * txx + ey * txy + ez * txz, fx * txx + fy * txy + fz * txz
    a0, b0 = (g22 * p - g12 * q) / det, (g11 * q - g12 * p) / det
    p, q = ex * tyx + ey * tyy + ez * tyz, fx * tyx + fy * tyy + fz * tyz
    a1, b1 = (g22 * p - g12 * q) / det, (g11 * q - g12 * p) / det
    return a0, b0, a1, b1, px, py


@nb.njit(cache=True, inline="always")
def _latlong_edges(rx, ry, h, w, qx, qy, qz, st):
    """``d(x + ½, y) - d(x - ½, y)`` and ``d(x, y + ½) - d(x, y - ½)`` of a lat-long
    at the texel of unit direction ``q`` (``st = sin θ = |(qx, qz)| > 0``).

    With ``d = (sin θ sin φ, cos θ, -sin θ cos φ)`` and half a texel
    ``δφ = π Δu``, ``δθ = π Δv / 2`` (``Δu, Δv`` a texel's step in ``u, v``):
    ``d(φ + δφ) - d(φ - δφ) = 2 sin δφ sin θ (cos φ, 0, sin φ) = 2 sin δφ (-qz,
    0, qx)`` and ``d(θ + δθ) - d(θ - δθ) = 2 sin δθ (cos θ sin φ, -sin θ, -cos θ
    cos φ) = 2 sin δθ (qy qx / st, -st, qy qz / st)``.
    """
    du = 1.0 / max(w - 1, 1) if rx == 1 else 1.0 / w
    dv = 1.0 / max(h - 1, 1) if ry == 1 else 1.0 / h
    a = 2.0 * math.sin(math.pi * du)
    b = 2.0 * math.sin(0.5 * math.pi * dv)
    k = b * qy / st
    return -a * qz, 0.0, a * qx, k * qx, -b * st, k * qz


@nb.njit(cache=True, inline="always")
def footprint_extent(src, a0, b0, a1, b1):
    """Extent of a texel's footprint in source pixels along the output's x and y,
    and its thinnest width (all in level-0 texels), from its edge vectors in
    the source's pixel axes (:func:`footprint_axes`): what :func:`texel_grid`
    sizes the grid by."""
    _, _, _, _, _, sh, sw = src
    cap = float(max(sh, sw))
    len_x = min(max(max(abs(a0), abs(b0)), 1e-6), cap)
    len_y = min(max(max(abs(a1), abs(b1)), 1e-6), cap)
    longest = max(math.hypot(a0, b0), math.hypot(a1, b1), 1e-12)
    minor = min(max(abs(a0 * b1 - a1 * b0) / longest, 1e-6), cap)
    return len_x, len_y, minor


@nb.njit(cache=True, nogil=True, _nrt=False)
def sample_counts(
    lo, hi, src, dst, m, t0, dst_area, rim_min, kmax, nmax, slack, nlev, lev, nx, ny, cnt
):
    """Pass 1: level, sample grid and number of valid samples of output texels
    ``t0 + lo:t0 + hi``, into ``[lo:hi]`` of ``lev, nx, ny, cnt`` (and
    ``dst_area``, their solid angles): a whole map from ``t0 = 0``, or a tile."""
    for t in range(lo, hi):
        cnt[t] = 0
        if dst_area[t] <= 0.0:
            continue
        lv, kx, ky, n, _ = texel_grid(src, dst, m, t0 + t, rim_min, kmax, nmax, slack, nlev)
        lev[t], nx[t], ny[t], cnt[t] = lv, kx, ky, n


@nb.njit(cache=True, inline="always")
def axes_grid(src, a0, b0, a1, b1, kmax, nmax, slack, nlev):
    """:func:`texel_grid`'s level and grid ``(lv, kx, ky)`` of a footprint with
    edge vectors ``(a0, b0), (a1, b1)`` in source texels (before a rim's)."""
    len_x, len_y, minor = footprint_extent(src, a0, b0, a1, b1)
    lv = max(math.log2(minor / kmax), 0.5 * math.log2(len_x * len_y / nmax))
    lv = min(max(math.ceil(lv - 1e-9), 0.0), nlev - 1.0)
    scale = 2.0**lv
    kx = int(min(max(math.ceil(len_x / scale - slack), 1.0), nmax))
    ky = int(min(max(math.ceil(len_y / scale - slack), 1.0), nmax))
    return int(lv), kx, ky


@nb.njit(cache=True, inline="always")
def texel_grid(src, dst, m, g, rim_min, kmax, nmax, slack, nlev):
    """Level, sample grid ``kx x ky`` and number of valid samples of output
    texel ``g`` (of positive solid angle), and its footprint's edge vectors
    and centre ``(a0, b0, a1, b1, px, py)`` (:func:`footprint_axes`).

    Level ``ℓ`` is the finest at which ``kmax`` samples span the thinnest
    width and ``nmax`` the whole footprint; the grid then spaces its samples
    at most one level-``ℓ`` texel apart along each output axis (less
    ``slack``: a tap's tent spans two texels).
    """
    dk, db, drx, dry, _, dh, dw = dst
    has_rim = dk == SPHERE or dk == ANGULAR or dk == PARABOLOID
    face, y, x = g // (dh * dw), (g // dw) % dh, g % dw
    axes = footprint_axes(src, dst, m, face, float(x), float(y))
    lv, kx, ky = axes_grid(src, axes[0], axes[1], axes[2], axes[3], kmax, nmax, slack, nlev)
    if not direction_at(dk, db, drx, dry, dh, dw, face, float(x), float(y))[3]:
        kx, ky = max(kx, rim_min), max(ky, rim_min)  # the rim crosses it
    if not has_rim:
        n = kx * ky
    else:
        n = 0
        for j in range(ky):
            for i in range(kx):
                sx = x - 0.5 + (i + 0.5) / kx
                sy = y - 0.5 + (j + 0.5) / ky
                n += direction_at(dk, db, drx, dry, dh, dw, face, sx, sy)[3]
    return lv, kx, ky, max(n, 1), axes  # none inside the disc: one sample nearest inside


@nb.njit(cache=True)
def texel_taps(src, dst, m, t, lv, kx, ky, lw, lh, offsets, base, pitch, fx, fy):
    """The taps of output texel ``t`` (a ``kx x ky`` grid at level ``lv``) into
    ``base, pitch, fx, fy[0:n]``; returns ``n``.  A texel with no sample inside
    its disc gets one tap at the nearest point inside."""
    sk, sb, srx, sry, _, sh, sw = src
    dk, db, drx, dry, _, dh, dw = dst
    face, y, x = t // (dh * dw), (t // dw) % dh, t % dw
    k = 0
    for j in range(ky):
        for i in range(kx):
            sx = x - 0.5 + (i + 0.5) / kx
            sy = y - 0.5 + (j + 0.5) / ky
            ox, oy, oz, ok = direction_at(dk, db, drx, dry, dh, dw, face, sx, sy)
            if not ok:
                continue
            qx, qy, qz = rotate(m, ox, oy, oz)
            base[k], pitch[k], fx[k], fy[k] = tap(
                sk, sb, srx, sry, sh, sw, lw, lh, offsets, qx, qy, qz, np.int64(lv)
            )
            k += 1
    if k == 0:
        u, v = inside_uv(dk, to_uv_coord(float(x), dw, drx), to_uv_coord(float(y), dh, dry))
        ox, oy, oz, _ = from_uv(dk, db, face, u, v)
        qx, qy, qz = rotate(m, ox, oy, oz)
        base[0], pitch[0], fx[0], fy[0] = tap(
            sk, sb, srx, sry, sh, sw, lw, lh, offsets, qx, qy, qz, np.int64(lv)
        )
        k = 1
    return k


@nb.njit(cache=True)
def _merge(idx, w, n):
    """Sort ``idx[:n]`` (carrying ``w > 0``), sum duplicates; returns the new length.

    Few entries: insertion sort.  Many within a narrow index range (the
    thousands of samples of a pole texel on a few source rows): a dense
    accumulator over that range.  Otherwise a sort.
    """
    if n <= 32:
        for i in range(1, n):
            a, b = idx[i], w[i]
            j = i - 1
            while j >= 0 and idx[j] > a:
                idx[j + 1], w[j + 1] = idx[j], w[j]
                j -= 1
            idx[j + 1], w[j + 1] = a, b
    else:
        lo, hi = idx[0], idx[0]
        for i in range(1, n):
            lo, hi = min(lo, idx[i]), max(hi, idx[i])
        if hi - lo < 4 * n:
            acc = np.empty(hi - lo + 1)
            for r in range(acc.size):
                acc[r] = 0.0
            for i in range(n):
                acc[idx[i] - lo] += w[i]
            m = 0
            for r in range(acc.size):
                if acc[r] > 0.0:
                    idx[m], w[m] = lo + r, acc[r]
                    m += 1
            return m
        _sort_pairs(idx, w, n)
    m = 0
    for i in range(n):
        if m > 0 and idx[m - 1] == idx[i]:
            w[m - 1] += w[i]
        else:
            idx[m], w[m] = idx[i], w[i]
            m += 1
    return m


@nb.njit(cache=True)
def _sort_pairs(idx, w, n):
    """Sort ``idx[:n]`` in place, carrying ``w``, in the order ``np.argsort(idx[:n])``
    gives (numba's quicksort: median-of-three Hoare partitions, the larger part
    on a stack, insertion sort below 15 entries), so that duplicates are summed
    in the same order.  One function instead of numba's six: its generic
    ``argsort`` is slow to compile (bench/README.md, "Cold start")."""
    if n < 2:
        return
    stack_lo, stack_hi = np.empty(100, np.int64), np.empty(100, np.int64)
    stack_lo[0], stack_hi[0] = 0, n - 1
    s = 1
    while s > 0:
        s -= 1
        low, high = stack_lo[s], stack_hi[s]
        while high - low >= 15:
            mid = (low + high) >> 1
            if idx[mid] < idx[low]:
                idx[low], idx[mid], w[low], w[mid] = idx[mid], idx[low], w[mid], w[low]
            if idx[high] < idx[mid]:
                idx[high], idx[mid], w[high], w[mid] = idx[mid], idx[high], w[mid], w[high]
            if idx[mid] < idx[low]:
                idx[low], idx[mid], w[low], w[mid] = idx[mid], idx[low], w[mid], w[low]
            pivot = idx[mid]
            idx[high], idx[mid], w[high], w[mid] = idx[mid], idx[high], w[mid], w[high]
            i, j = low, high - 1
            while True:
                while i < high and idx[i] < pivot:
                    i += 1
                while j >= low and pivot < idx[j]:
                    j -= 1
                if i >= j:
                    break
                idx[i], idx[j], w[i], w[j] = idx[j], idx[i], w[j], w[i]
                i += 1
                j -= 1
            idx[i], idx[high], w[i], w[high] = idx[high], idx[i], w[high], w[i]
            if high - i > i - low:
                if high > i:
                    stack_lo[s], stack_hi[s] = i + 1, high
                    s += 1
                high = i - 1
            else:
                if i > low:
                    stack_lo[s], stack_hi[s] = low, i - 1
                    s += 1
                low = i + 1
        for a in range(low + 1, high + 1):
            k, kw = idx[a], w[a]
            b = a
            while b > low and k < idx[b - 1]:
                idx[b], w[b] = idx[b - 1], w[b - 1]
                b -= 1
            idx[b], w[b] = k, kw


@nb.njit(cache=True)
def _room(idx, w, need):
    """``idx, w`` with room for ``need`` entries (grown by doubling, contents kept)."""
    if need <= idx.size:
        return idx, w
    cap = max(need, 2 * idx.size)
    i2, w2 = np.empty(cap, np.int64), np.empty(cap, np.float64)
    for i in range(idx.size):  # element by element: a slice assignment compiles for seconds
        i2[i], w2[i] = idx[i], w[i]
    return i2, w2


@nb.njit(cache=True)
def texel_row(src, dst, m, t, lv, kx, ky, pyramid, scratch):
    """Row ``t`` of the conversion operator over level-0 source texels.

    The texel's taps average validity-weighted bilinear blocks of pyramid
    level ``lv`` (as :func:`lightprobe.kernels.resample.texel_average`
    does); every padded texel is replaced by its seam source (``redirect``),
    and every level-``l`` texel by its children at level ``l - 1`` with
    weights ``A_child / Σ A`` (as the solid-angle box of the pyramid does),
    down to level 0.  ``pyramid`` is ``(lw, lh, offsets, redirect, weight,
    area)`` of the padded source pyramid.  Returns ``n`` and the scratch
    buffers, whose 5th and 6th hold the sorted padded level-0 indices and
    their float64 weights (summing to 1) in ``[:n]``.
    """
    lw, lh, offsets, redirect, weight, area = pyramid
    base, pitch, fx, fy, idx, w, idx2, w2 = scratch
    n_taps = texel_taps(src, dst, m, t, lv, kx, ky, lw, lh, offsets, base, pitch, fx, fy)
    idx, w = _room(idx, w, 4 * n_taps)
    n = np.int64(0)  # not the literal 0: that types (and compiles) _merge twice
    n_ok = 0
    for k in range(n_taps):
        b, s = base[k], pitch[k]
        gx, gy = np.float64(fx[k]), np.float64(fy[k])
        bw = (
            (1.0 - gx) * (1.0 - gy) * weight[b],
            gx * (1.0 - gy) * weight[b + 1],
            (1.0 - gx) * gy * weight[b + s],
            gx * gy * weight[b + s + 1],
        )
        ws = bw[0] + bw[1] + bw[2] + bw[3]
        if ws <= 0.0:
            continue
        n_ok += 1
        for q, p in enumerate((b, b + 1, b + s, b + s + 1)):
            r = redirect[p]
            if bw[q] > 0.0 and r >= 0:
                idx[n], w[n] = r, bw[q] / ws
                n += 1
    for i in range(n):
        w[i] /= max(n_ok, 1)
    for lev in range(lv, 0, -1):
        n = _merge(idx, w, n)
        h, wd = lh[lev - 1], lw[lev - 1]
        idx2, w2 = _room(idx2, w2, 4 * n)
        n2 = np.int64(0)
        ph, pw = lh[lev] + 2, lw[lev] + 2
        for i in range(n):
            r = idx[i] - offsets[lev]
            f, yy, xx = r // (ph * pw), (r // pw) % ph - 1, r % pw - 1
            a_sum = 0.0
            for dy in range(2):
                for dx in range(2):
                    cy, cx = 2 * yy + dy, 2 * xx + dx
                    if cy < h and cx < wd:
                        a_sum += area[offsets[lev - 1] + (f * (h + 2) + cy + 1) * (wd + 2) + cx + 1]
            if a_sum <= 0.0:
                continue
            for dy in range(2):
                for dx in range(2):
                    cy, cx = 2 * yy + dy, 2 * xx + dx
                    if cy < h and cx < wd:
                        c = offsets[lev - 1] + (f * (h + 2) + cy + 1) * (wd + 2) + cx + 1
                        if area[c] > 0.0:
                            idx2[n2], w2[n2] = c, w[i] * area[c] / a_sum
                            n2 += 1
        idx, w, idx2, w2 = idx2, w2, idx, w
        n = n2
    n = _merge(idx, w, n)
    scratch = (base, pitch, fx, fy, idx, w, idx2, w2)
    return n, scratch


#: Chunks :func:`operator_rows` deals its blocks of rows to, and rows a block.
ROW_CHUNKS, ROW_BLOCK = 64, 256


@nb.njit(cache=True, nogil=True)
def operator_rows(
    lo, hi, src, dst, m, t0, lev, nx, ny, lw, lh, offsets, redirect, weight, area, rows, bound,
    idx, w, count,
):  # fmt: skip
    """Rows ``rows`` of the conversion operator, a sparse matrix over level-0 source
    texels: the blocks of chunks ``lo:hi`` of :data:`ROW_CHUNKS`.  ``rows``
    index ``lev, nx, ny``; they are output texels ``t0 + rows`` (a tile's
    rows from its first texel ``t0``, a whole map's from 0).

    Row ``rows[i]`` has ``count[i]`` entries; they go to ``idx, w[bound[i]:]``
    (flat source-texel indices ``(f * H + y) * W + x``, float32 weights) when
    they fit in ``bound[i + 1] - bound[i]``, else nothing is written and the
    caller asks again with that much room.  Blocks of rows are dealt
    round-robin to the chunks, so the few expensive rows (a lat-long pole)
    spread over the threads while neighbouring rows, which read neighbouring
    texels, stay together.
    """
    _, _, _, _, _, sh, sw = src
    pyramid = (lw, lh, offsets, redirect, weight, area)
    n_rows = rows.size
    chunks, block = ROW_CHUNKS, ROW_BLOCK
    for c in range(lo, hi):
        cap = 64
        for b in range(c, (n_rows + block - 1) // block, chunks):
            for i in range(b * block, min(n_rows, (b + 1) * block)):
                cap = max(cap, nx[rows[i]] * ny[rows[i]])
        scratch = (
            np.empty(cap, np.int64),
            np.empty(cap, np.int32),
            np.empty(cap, np.float32),
            np.empty(cap, np.float32),
            np.empty(64, np.int64),
            np.empty(64, np.float64),
            np.empty(64, np.int64),
            np.empty(64, np.float64),
        )
        for b in range(c, (n_rows + block - 1) // block, chunks):
            for i in range(b * block, min(n_rows, (b + 1) * block)):
                t = rows[i]
                n, scratch = texel_row(src, dst, m, t0 + t, lev[t], nx[t], ny[t], pyramid, scratch)
                count[i] = n
                if n <= bound[i + 1] - bound[i]:
                    _store_row(scratch[4], scratch[5], n, bound[i], sh, sw, idx, w)


@nb.njit(cache=True, nogil=True, _nrt=False)
def gather_rows(lo, hi, count, bound, idx, w, slot, bound2, idx2, w2, out_idx, out_w, start):
    """Pack rows ``i`` in ``lo:hi`` (``count[i]`` entries each, at ``bound[i]`` of
    ``idx, w``, or at ``bound2[slot[i]]`` of ``idx2, w2`` where ``slot[i] >= 0``)
    into ``out_idx, out_w`` from ``start[i]`` on."""
    for i in range(lo, hi):
        n, k = count[i], start[i]
        if slot[i] < 0:
            s = bound[i]
            for e in range(n):
                out_idx[k + e], out_w[k + e] = idx[s + e], w[s + e]
        else:
            s = bound2[slot[i]]
            for e in range(n):
                out_idx[k + e], out_w[k + e] = idx2[s + e], w2[s + e]


#: Largest change of a weight when a row is written as one bilinear tap: the
#: fixed-point rounding (1 / (2 FRAC_ONE) per fraction) and float32 rounding.
_TAP_TOL = 2e-5


@nb.njit(cache=True, nogil=True, _nrt=False)
def single_taps(lo, hi, ptr, idx, w, pitch, corner, tap):
    """Rows ``lo:hi`` of the operator ``(ptr, idx, w)`` that are one bilinear tap: the 2x2
    block ``j, j + 1, j + pitch, j + pitch + 1`` with weights that factor as
    ``(1 - gx, gx) x (1 - gy, gy)``.  For those, ``corner[t] = j`` and
    ``tap[t] = gx | gy << 16`` in units of ``1 / FRAC_ONE`` (the block's
    weights are then :func:`~lightprobe.kernels.resample.corner_weights`, each
    within ``_TAP_TOL`` of the row's); ``corner[t] = -1`` for the other rows.

    From the weights ``w00, w10, w01, w11`` of the block, ``gx = w10 + w11``
    and ``gy = w01 + w11``.
    """
    for t in range(lo, hi):
        k = ptr[t]
        corner[t] = -1
        if ptr[t + 1] - k != 4:
            continue
        j = idx[k]
        if idx[k + 1] != j + 1 or idx[k + 2] != j + pitch or idx[k + 3] != j + pitch + 1:
            continue
        gx = min(max(np.float64(w[k + 1]) + w[k + 3], 0.0), 1.0)
        gy = min(max(np.float64(w[k + 2]) + w[k + 3], 0.0), 1.0)
        tap[t] = np.uint32(round(gx * FRAC_ONE)) | (np.uint32(round(gy * FRAC_ONE)) << 16)
        w0, w1, w2, w3 = corner_weights(tap, t)
        err = max(abs(w0 - w[k]), abs(w1 - w[k + 1]), abs(w2 - w[k + 2]), abs(w3 - w[k + 3]))
        if err <= _TAP_TOL:
            corner[t] = j


@nb.njit(cache=True, inline="always")
def _weight_code(wi, wmax):
    """A CSR weight as its 16-bit ``q = round(FRAC_ONE w / max w)``."""
    return np.uint32(round(FRAC_ONE * np.float64(wi) / wmax))


@nb.njit(cache=True, inline="always")
def _encoded_row(idx, w, k0, k1, ent, k, write):
    """Entries ``k0:k1`` of a CSR row as a head and
    :func:`~lightprobe.kernels.resample.entry` codes (see
    :func:`~lightprobe.kernels.resample.row_head`), into ``ent[k:]`` when
    ``write``; returns how many words that takes.

    ``q = round(FRAC_ONE w / max w)``.  The first texel's weight is kept at
    ``q >= 1`` (a 0 there would read as an empty row); a later weight that
    rounds to 0 is dropped, and an offset of 2^16 or more from the running
    base is reached by rebase entries first.
    """
    if k1 == k0:
        if write:
            ent[k] = 0
        return 1
    wmax = np.float32(0.0)
    for i in range(k0, k1):
        wmax = max(wmax, w[i])
    n, rebased = _row_tail(idx, w, k0, k1, wmax, ent, 0, False)
    code = n + PLAIN if rebased else n  # the head's length code (see row_head)
    head = 1 if (code < 0xFFFF if rebased else code < PLAIN) else 2
    if write:
        q0 = max(_weight_code(w[k0], wmax), np.uint32(1))
        ent[k] = np.uint32(code if head == 1 else 0xFFFF) | (q0 << 16)
        if head == 2:
            ent[k + 1] = np.uint32(n)
        _row_tail(idx, w, k0, k1, wmax, ent, k + head, True)
    return head + n


@nb.njit(cache=True, inline="always")
def _row_tail(idx, w, k0, k1, wmax, ent, k, write):
    """The entries after a row's head (its texels ``k0 + 1:k1``), into ``ent[k:]``
    when ``write``; returns how many, rebase entries included, and whether
    there is one."""
    m = 0
    rebased = False
    b = np.int64(idx[k0])
    for i in range(k0 + 1, k1):
        q = _weight_code(w[i], wmax)
        if q == 0:
            continue
        while idx[i] - b > 0xFFFF:
            step = min((idx[i] - b) >> 16, 0xFFFF)
            if write:
                ent[k + m] = np.uint32(step)
            b += step << 16
            m += 1
            rebased = True
        if write:
            ent[k + m] = np.uint32(idx[i] - b) | (q << 16)
        m += 1
    return m, rebased


@nb.njit(cache=True, nogil=True, _nrt=False)
def encode_rows(lo, hi, ptr, idx, w, rows, out_ptr, ent, first, write):
    """CSR ``rows[lo:hi]`` of the operator ``(ptr, idx, w)`` in 4-byte words (see
    :func:`~lightprobe.kernels.resample.apply_operator`).  Without ``write``,
    the words row ``i`` takes into ``out_ptr[i + 1]``; with it, its head and
    entries into ``ent[out_ptr[i]:]`` and its first texel, where decoding
    starts, into ``first[i]``."""
    for i in range(lo, hi):
        k0, k1 = ptr[rows[i]], ptr[rows[i] + 1]
        n = _encoded_row(idx, w, k0, k1, ent, out_ptr[i] if write else 0, write)
        if not write:
            out_ptr[i + 1] = n
        else:
            first[i] = idx[k0] if k1 > k0 else 0


@nb.njit(cache=True, inline="always")
def _store_row(ri, rw, n, k, sh, sw, idx, w):
    """Padded level-0 indices ``ri[:n]`` as flat source indices into ``idx[k:]``."""
    for i in range(n):
        r = ri[i]
        f, yy, xx = r // ((sh + 2) * (sw + 2)), (r // (sw + 2)) % (sh + 2), r % (sw + 2)
        idx[k + i] = (f * sh + yy - 1) * sw + xx - 1
        w[k + i] = rw[i]


@nb.njit(cache=True, nogil=True, _nrt=False)
def point_taps(lo, hi, src, lw, lh, offsets, d, base, pitch, fx, fy):
    """Level-0 taps of directions ``d[lo:hi]`` (for point lookups)."""
    sk, sb, srx, sry, _, sh, sw = src
    for k in range(lo, hi):
        base[k], pitch[k], fx[k], fy[k] = tap(
            sk, sb, srx, sry, sh, sw, lw, lh, offsets, d[k, 0], d[k, 1], d[k, 2], np.int64(0)
        )

"""Kernels of the renderer's shading: environment lookups, Fresnel, materials.

Each kernel shades one kind of point (the skybox, mirrors, the split sum's
specular term, the diffuse term) against one environment texture: the
padded, seam-filled pyramid of :mod:`lightprobe.resample` (``values, weight,
all_valid, grid, lw, lh, offsets, nlev, frame_t``), read seam-aware
bilinear at one level, linear between levels.  Material rows are the
material table's, with the columns below.

A texture is unpacked once per kernel call, never per point: numba counts
references to arrays, and an array taken out of a tuple, or handed to a
function that is not inlined, inside the point loop costs atomic increments
and decrements on every point (with two threads contending for them they
were most of the lookup's time).  So the loops call ``to_uv`` (which counts
nothing) and address the level with :func:`~lightprobe.kernels.plan.level_texel`,
the scalar arithmetic inside :func:`~lightprobe.kernels.plan.tap` (``tap``
takes the level tables as arrays and counts four references per call).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .lighting import sh_eval
from .plan import level_texel, rotate, to_index
from .projections import to_uv
from .raster import ray
from .resample import bilinear

MIRROR, SPLIT_SUM, DIFFUSE = 0, 1, 2
F_NONE, F_SCHLICK, F_DIELECTRIC, F_CONDUCTOR = 0, 1, 2, 3
# Columns of the material table (one row per material).
M_KIND, M_BASE, M_METAL, M_ROUGH, M_F0, M_FRESNEL, M_IOR, M_ETA, M_K, M_TINT = (
    0,
    1,
    4,
    5,
    6,
    9,
    10,
    11,
    14,
    17,
)
M_COLUMNS = 20


@nb.njit(cache=True, inline="always")
def _channel(values, o, s, w00, w10, w01, w11, c):
    return (
        w00 * values[o, c]
        + w10 * values[o + 1, c]
        + w01 * values[o + s, c]
        + w11 * values[o + s + 1, c]
    )


@nb.njit(cache=True, inline="always")
def _level(values, weight, all_valid, o, s, gx, gy, wl):
    """``wl`` times the radiance ``(r, g, b)`` of the 2×2 block at ``o``
    (pitch ``s``, fractions ``gx, gy``): bilinear, or, unless ``all_valid``,
    over the texels of non-zero ``weight`` renormalised (zero if none is).
    A one- or two-channel texture repeats its last channel."""
    c1 = min(1, values.shape[1] - 1)
    c2 = min(2, values.shape[1] - 1)
    if all_valid:
        w00, w10 = (1.0 - gx) * (1.0 - gy) * wl, gx * (1.0 - gy) * wl
        w01, w11 = (1.0 - gx) * gy * wl, gx * gy * wl
    else:
        w00, w10, w01, w11, ws = bilinear(weight, o, s, gx, gy)
        if ws <= 0.0:
            return 0.0, 0.0, 0.0
        f = wl / ws
        w00, w10, w01, w11 = w00 * f, w10 * f, w01 * f, w11 * f
    return (
        _channel(values, o, s, w00, w10, w01, w11, 0),
        _channel(values, o, s, w00, w10, w01, w11, c1),
        _channel(values, o, s, w00, w10, w01, w11, c2),
    )


@nb.njit(cache=True, inline="always")
def _facing(normal, view, p):
    """Point ``p``'s normal turned toward the eye (two-sided), its view and n·v."""
    nx, ny, nz = normal[p, 0], normal[p, 1], normal[p, 2]
    vx, vy, vz = view[p, 0], view[p, 1], view[p, 2]
    nov = nx * vx + ny * vy + nz * vz
    if nov < 0.0:
        return -nx, -ny, -nz, vx, vy, vz, -nov
    return nx, ny, nz, vx, vy, vz, nov


@nb.njit(cache=True, nogil=True, fastmath=True)
def skybox(lo, hi, tri, cam, tex, out):
    """Background: the environment along ``eye → pixel centre`` (the direction
    of world position − camera) of every pixel ``(j, i)`` of rows ``lo:hi``
    with ``tri[j, i] < 0`` (nothing drawn), into row ``j W + i`` of ``out``."""
    values, weight, all_valid, grid, lw, lh, offsets, _, frame_t = tex
    kind, basis, rule_x, rule_y, _, h, w = grid
    w0, h0, off0 = lw[0], lh[0], offsets[0]
    height, width = tri.shape
    for j in range(lo, hi):
        for i in range(width):
            if tri[j, i] >= 0:
                continue
            dx, dy, dz = ray(cam, width, height, i + 0.5, j + 0.5)
            inv = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
            qx, qy, qz = rotate(frame_t, dx * inv, dy * inv, dz * inv)
            f, u, v = to_uv(kind, basis, qx, qy, qz)
            px, py = to_index(u, w, rule_x), to_index(v, h, rule_y)
            o, s, gx, gy = level_texel(f, px, py, 0, w0, h0, off0)
            q = j * width + i
            out[q, 0], out[q, 1], out[q, 2] = _level(values, weight, all_valid, o, s, gx, gy, 1.0)


@nb.njit(cache=True, inline="always")
def fresnel_dielectric(cos_i, eta):
    """Unpolarised Fresnel reflectance from outside (index 1) into index ``eta``."""
    s2 = 1.0 - cos_i * cos_i
    t2 = 1.0 - s2 / (eta * eta)
    if t2 <= 0.0:
        return 1.0
    cos_t = math.sqrt(t2)
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return 0.5 * (rs * rs + rp * rp)


@nb.njit(cache=True, inline="always")
def fresnel_conductor(cos_i, eta, k):
    """Unpolarised Fresnel reflectance of a conductor of index ``eta + i k``.

    With ``a² + b² = √((η² − k² − sin²θ)² + 4η²k²)`` and
    ``2a² = a²+b² + η² − k² − sin²θ``: ``Rs = (a²+b² − 2a cosθ + cos²θ)/(a²+b² + 2a cosθ + cos²θ)``,
    ``Rp = Rs (a²+b² cos²θ − 2a cosθ sin²θ + sin⁴θ)/(a²+b² cos²θ + 2a cosθ sin²θ + sin⁴θ)``.
    """
    c2 = cos_i * cos_i
    s2 = 1.0 - c2
    t0 = eta * eta - k * k - s2
    ab2 = math.sqrt(t0 * t0 + 4.0 * eta * eta * k * k)
    a = math.sqrt(max(0.5 * (ab2 + t0), 0.0))
    rs = (ab2 - 2.0 * a * cos_i + c2) / (ab2 + 2.0 * a * cos_i + c2)
    t1 = ab2 * c2 + s2 * s2
    t2 = 2.0 * a * cos_i * s2
    rp = rs * (t1 - t2) / (t1 + t2)
    return 0.5 * (rs + rp)


@nb.njit(cache=True, inline="always")
def _mirror_factor(mats, m, c, nov):
    """Material ``m``'s Fresnel reflectance times tint in channel ``c`` at ``cos θ = nov``."""
    mode = int(mats[m, M_FRESNEL])
    if mode == F_NONE:
        fr = 1.0
    elif mode == F_SCHLICK:
        f0 = mats[m, M_F0 + c]
        fr = f0 + (1.0 - f0) * (1.0 - nov) ** 5
    elif mode == F_DIELECTRIC:
        fr = fresnel_dielectric(nov, mats[m, M_IOR])
    else:
        fr = fresnel_conductor(nov, mats[m, M_ETA + c], mats[m, M_K + c])
    return fr * mats[m, M_TINT + c]


@nb.njit(cache=True, inline="always")
def _lut(lut, nov, rough):
    """Bilinear DFG lookup, texel centres at ``(i + ½)/N`` (columns n·v, rows roughness)."""
    n_r, n_v = lut.shape[0], lut.shape[1]
    gx = min(max(nov * n_v - 0.5, 0.0), n_v - 1.0)
    gy = min(max(rough * n_r - 0.5, 0.0), n_r - 1.0)
    ix, iy = min(int(gx), n_v - 2), min(int(gy), n_r - 2)
    fx, fy = gx - ix, gy - iy
    a = (1 - fy) * ((1 - fx) * lut[iy, ix, 0] + fx * lut[iy, ix + 1, 0]) + fy * (
        (1 - fx) * lut[iy + 1, ix, 0] + fx * lut[iy + 1, ix + 1, 0]
    )
    b = (1 - fy) * ((1 - fx) * lut[iy, ix, 1] + fx * lut[iy, ix + 1, 1]) + fy * (
        (1 - fx) * lut[iy + 1, ix, 1] + fx * lut[iy + 1, ix + 1, 1]
    )
    return a, b


@nb.njit(cache=True, nogil=True, fastmath=True)
def mirror(lo, hi, normal, view, mat_id, dest, mats, tex, out):
    """Mirror points among ``lo:hi`` (unit ``normal``, ``view`` toward the eye):
    ``F(θ) tint L(r)``, ``r = 2(n·v)n − v``, ``cos θ = n·v``, from the sharp
    texture ``tex``, into rows ``dest`` of ``out``; other points are left alone.
    Serial and GIL-free, as all these kernels: callers run chunks in threads."""
    values, weight, all_valid, grid, lw, lh, offsets, _, frame_t = tex
    kind, basis, rule_x, rule_y, _, h, w = grid
    w0, h0, off0 = lw[0], lh[0], offsets[0]
    for p in range(lo, hi):
        m = mat_id[p]
        if mats[m, M_KIND] != MIRROR:
            continue
        nx, ny, nz, vx, vy, vz, nov = _facing(normal, view, p)
        x, y, z = rotate(frame_t, 2.0 * nov * nx - vx, 2.0 * nov * ny - vy, 2.0 * nov * nz - vz)
        f, u, v = to_uv(kind, basis, x, y, z)
        px, py = to_index(u, w, rule_x), to_index(v, h, rule_y)
        o, s, gx, gy = level_texel(f, px, py, 0, w0, h0, off0)
        r, g, b = _level(values, weight, all_valid, o, s, gx, gy, 1.0)
        q = dest[p]
        out[q, 0] = _mirror_factor(mats, m, 0, nov) * r
        out[q, 1] = _mirror_factor(mats, m, 1, nov) * g
        out[q, 2] = _mirror_factor(mats, m, 2, nov) * b


@nb.njit(cache=True, nogil=True, fastmath=True)
def specular(lo, hi, normal, view, mat_id, dest, mats, tex, rough_scale, lut, out):
    """The split sum's specular term ``L̃(d, ρ) (F0 A + B)`` of its points among
    ``lo:hi`` into rows ``dest`` of ``out`` (other points are left alone).

    ``L̃`` is the prefiltered chain ``tex`` at ``lod = ρ (2 − ρ) rough_scale``
    (Filament's schedule), linear between its two levels, ``(A, B)`` the DFG
    table, and ``d`` the lobe's dominant direction
    ``normalize(mix(n, r, (1 − α)(√(1 − α) + α)))``, α = ρ² (*Lagarde & de
    Rousiers 2014, "Moving Frostbite to Physically Based Rendering"*).
    """
    values, weight, all_valid, grid, lw, lh, offsets, nlev, frame_t = tex
    kind, basis, rule_x, rule_y, _, h, w = grid
    for p in range(lo, hi):
        m = mat_id[p]
        if mats[m, M_KIND] != SPLIT_SUM:
            continue
        nx, ny, nz, vx, vy, vz, nov = _facing(normal, view, p)
        rx, ry, rz = 2.0 * nov * nx - vx, 2.0 * nov * ny - vy, 2.0 * nov * nz - vz
        rough = mats[m, M_ROUGH]
        # dominant direction of the lobe, pulled from r toward n as it widens
        al = rough * rough
        k = (1.0 - al) * (math.sqrt(1.0 - al) + al)
        dx, dy, dz = nx + k * (rx - nx), ny + k * (ry - ny), nz + k * (rz - nz)
        inv = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
        x, y, z = rotate(frame_t, dx * inv, dy * inv, dz * inv)
        lv = min(max(rough * (2.0 - rough) * rough_scale, 0.0), nlev - 1.0)
        l0 = int(lv)
        frac = lv - l0
        f, u, v = to_uv(kind, basis, x, y, z)
        px, py = to_index(u, w, rule_x), to_index(v, h, rule_y)
        o, s, gx, gy = level_texel(f, px, py, l0, lw[l0], lh[l0], offsets[l0])
        r, g, b = _level(values, weight, all_valid, o, s, gx, gy, 1.0 - frac)
        if frac > 0.0:
            l1 = min(l0 + 1, nlev - 1)
            o, s, gx, gy = level_texel(f, px, py, l1, lw[l1], lh[l1], offsets[l1])
            r1, g1, b1 = _level(values, weight, all_valid, o, s, gx, gy, frac)
            r, g, b = r + r1, g + g1, b + b1
        a, bias = _lut(lut, max(nov, 1e-4), rough)
        q = dest[p]
        out[q, 0] = r * (mats[m, M_F0] * a + bias)
        out[q, 1] = g * (mats[m, M_F0 + 1] * a + bias)
        out[q, 2] = b * (mats[m, M_F0 + 2] * a + bias)


@nb.njit(cache=True, nogil=True, fastmath=True)
def diffuse(lo, hi, normal, view, mat_id, dest, mats, irr_sh, sh_norm, tex, use_irr, out):
    """The diffuse term ``(1 − m) base E(n)/π`` of diffuse points (``m = 0``,
    written) and of split-sum points with metallic ``m < 1`` (added) among
    ``lo:hi``, into rows ``dest`` of ``out``; other points are left alone.

    ``E`` is the irradiance from nine SH coefficients ``irr_sh`` (already
    convolved with the cosine), or the irradiance texture ``tex`` when
    ``use_irr``.
    """
    values, weight, all_valid, grid, lw, lh, offsets, _, frame_t = tex
    kind, basis, rule_x, rule_y, _, h, w = grid
    w0, h0, off0 = lw[0], lh[0], offsets[0]
    y = np.empty(9)
    e = np.empty(3)
    for p in range(lo, hi):
        m = mat_id[p]
        kind_m = mats[m, M_KIND]
        if kind_m == MIRROR or (kind_m == SPLIT_SUM and mats[m, M_METAL] >= 1.0):
            continue
        nx, ny, nz, _, _, _, _ = _facing(normal, view, p)
        if use_irr:
            qx, qy, qz = rotate(frame_t, nx, ny, nz)
            f, u, v = to_uv(kind, basis, qx, qy, qz)
            px, py = to_index(u, w, rule_x), to_index(v, h, rule_y)
            o, s, gx, gy = level_texel(f, px, py, 0, w0, h0, off0)
            e[0], e[1], e[2] = _level(values, weight, all_valid, o, s, gx, gy, 1.0)
        else:
            sh_eval(nx, ny, nz, 3, sh_norm, y)
            for c in range(3):
                acc = 0.0
                for k in range(9):
                    acc += y[k] * irr_sh[k, c]
                e[c] = max(acc, 0.0)
        q = dest[p]
        metal = 0.0 if kind_m == DIFFUSE else mats[m, M_METAL]
        for c in range(3):
            d = (1.0 - metal) * mats[m, M_BASE + c] * e[c] / math.pi
            out[q, c] = d if kind_m == DIFFUSE else out[q, c] + d

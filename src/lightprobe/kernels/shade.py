"""Kernels of the renderer's shading: environment lookups, Fresnel, materials.

The shading kernel evaluates a material (one row of the material table whose
columns are below) against environment textures.  An environment texture is
the padded, seam-filled pyramid of :mod:`lightprobe.resample` (``values,
weight, grid, lw, lh, offsets, nlev, frame_t``) read with its ``tap``:
seam-aware bilinear at one level, linear between levels.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .lighting import sh_eval
from .plan import tap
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
def lookup(tex, x, y, z, lod):
    """Radiance ``(r, g, b)`` along unit ``(x, y, z)`` from an environment texture
    at ``lod`` (bilinear within a level, linear between levels).  Texels of
    weight 0 (outside a disc) drop out and the rest are renormalised, unless
    the texture has none (``all_valid``)."""
    values, weight, all_valid, grid, lw, lh, offsets, nlev, frame_t = tex
    sk, sb, srx, sry, _, sh, sw = grid
    qx = frame_t[0, 0] * x + frame_t[0, 1] * y + frame_t[0, 2] * z
    qy = frame_t[1, 0] * x + frame_t[1, 1] * y + frame_t[1, 2] * z
    qz = frame_t[2, 0] * x + frame_t[2, 1] * y + frame_t[2, 2] * z
    lv = min(max(lod, 0.0), nlev - 1.0)
    l0 = int(lv)
    frac = lv - l0
    c1 = min(1, values.shape[1] - 1)
    c2 = min(2, values.shape[1] - 1)
    r = g = b = 0.0
    for step in range(2):
        wl = 1.0 - frac if step == 0 else frac
        if wl == 0.0:
            continue
        lev = min(l0 + step, nlev - 1)
        o, s, gx, gy = tap(sk, sb, srx, sry, sh, sw, lw, lh, offsets, qx, qy, qz, lev)
        if all_valid:
            w00, w10 = (1.0 - gx) * (1.0 - gy) * wl, gx * (1.0 - gy) * wl
            w01, w11, ws = (1.0 - gx) * gy * wl, gx * gy * wl, 1.0
        else:
            w00, w10, w01, w11, ws = bilinear(weight, o, s, gx, gy)
            if ws > 0.0:
                f = wl / ws
                w00, w10, w01, w11 = w00 * f, w10 * f, w01 * f, w11 * f
        if ws > 0.0:
            r += w00 * values[o, 0] + w10 * values[o + 1, 0]
            r += w01 * values[o + s, 0] + w11 * values[o + s + 1, 0]
            g += w00 * values[o, c1] + w10 * values[o + 1, c1]
            g += w01 * values[o + s, c1] + w11 * values[o + s + 1, c1]
            b += w00 * values[o, c2] + w10 * values[o + 1, c2]
            b += w01 * values[o + s, c2] + w11 * values[o + s + 1, c2]
    return r, g, b


@nb.njit(cache=True, nogil=True, fastmath=True)
def skybox(lo, hi, samples, dest, cam, width, height, tex, out):
    """Background: the environment along ``eye → pixel centre`` of samples
    ``lo:hi`` ``(row, column)`` (the direction of world position − camera),
    into rows ``dest`` of ``out``."""
    for s in range(lo, hi):
        dx, dy, dz = ray(cam, width, height, samples[s, 1] + 0.5, samples[s, 0] + 0.5)
        inv = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
        d = dest[s]
        out[d, 0], out[d, 1], out[d, 2] = lookup(tex, dx * inv, dy * inv, dz * inv, 0.0)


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
def shade(
    lo,
    hi,
    normal,
    view,
    mat_id,
    dest,
    mats,
    sharp,
    glossy,
    rough_scale,
    lut,
    irr_sh,
    sh_norm,
    irr,
    use_irr,
    out,
):
    """Outgoing radiance at shading points ``lo:hi`` (unit ``normal``, ``view``
    toward the eye) into rows ``dest`` of ``out``.  Serial and GIL-free:
    callers run chunks in threads (the texture tuples cannot enter a parallel
    loop).

    - mirror: ``F(θ) tint L(r)``, ``r = 2(n·v)n − v``, ``cos θ = n·v``;
    - split sum: ``L̃(d, ρ) (F0 A + B) + (1 − m) base E(n)/π`` with ``L̃`` the
      prefiltered chain at ``lod = ρ (2 − ρ) rough_scale`` (Filament's schedule),
      ``(A, B)`` the DFG table, and ``d`` the lobe's dominant direction
      ``normalize(mix(n, r, (1 − α)(√(1 − α) + α)))``, α = ρ² (*Lagarde & de
      Rousiers 2014, "Moving Frostbite to Physically Based Rendering"*);
    - diffuse: ``base E(n)/π``.

    ``E`` is the irradiance from nine SH coefficients ``irr_sh`` (already
    convolved with the cosine), or the irradiance texture ``irr`` when
    ``use_irr``.  A normal facing away from the eye is flipped (two-sided).
    """
    y = np.empty(9)
    rgb = np.empty(3)
    e = np.empty(3)
    for p in range(lo, hi):
        q = dest[p]
        m = mats[mat_id[p]]
        kind = int(m[M_KIND])
        nx, ny, nz = normal[p, 0], normal[p, 1], normal[p, 2]
        vx, vy, vz = view[p, 0], view[p, 1], view[p, 2]
        nov = nx * vx + ny * vy + nz * vz
        if nov < 0.0:
            nx, ny, nz, nov = -nx, -ny, -nz, -nov
        rx, ry, rz = 2.0 * nov * nx - vx, 2.0 * nov * ny - vy, 2.0 * nov * nz - vz
        if kind == MIRROR:
            rgb[0], rgb[1], rgb[2] = lookup(sharp, rx, ry, rz, 0.0)
            mode = int(m[M_FRESNEL])
            for c in range(3):
                if mode == F_NONE:
                    fr = 1.0
                elif mode == F_SCHLICK:
                    f0 = m[M_F0 + c]
                    fr = f0 + (1.0 - f0) * (1.0 - nov) ** 5
                elif mode == F_DIELECTRIC:
                    fr = fresnel_dielectric(nov, m[M_IOR])
                else:
                    fr = fresnel_conductor(nov, m[M_ETA + c], m[M_K + c])
                out[q, c] = fr * m[M_TINT + c] * rgb[c]
            continue
        e[0] = e[1] = e[2] = 0.0
        if kind == DIFFUSE or m[M_METAL] < 1.0:
            if use_irr:
                e[0], e[1], e[2] = lookup(irr, nx, ny, nz, 0.0)
            else:
                sh_eval(nx, ny, nz, 3, sh_norm, y)
                for c in range(3):
                    acc = 0.0
                    for k in range(9):
                        acc += y[k] * irr_sh[k, c]
                    e[c] = max(acc, 0.0)
        if kind == DIFFUSE:
            for c in range(3):
                out[q, c] = m[M_BASE + c] * e[c] / math.pi
            continue
        rough = m[M_ROUGH]
        # dominant direction of the lobe, pulled from r toward n as it widens
        al = rough * rough
        k = (1.0 - al) * (math.sqrt(1.0 - al) + al)
        dx, dy, dz = nx + k * (rx - nx), ny + k * (ry - ny), nz + k * (rz - nz)
        inv = 1.0 / math.sqrt(dx * dx + dy * dy + dz * dz)
        lod = rough * (2.0 - rough) * rough_scale
        rgb[0], rgb[1], rgb[2] = lookup(glossy, dx * inv, dy * inv, dz * inv, lod)
        a, b = _lut(lut, max(nov, 1e-4), rough)
        metal = m[M_METAL]
        for c in range(3):
            f0 = m[M_F0 + c]
            diff = (1.0 - metal) * m[M_BASE + c] * e[c] / math.pi
            out[q, c] = rgb[c] * (f0 * a + b) + diff

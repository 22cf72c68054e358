"""Kernels of the renderer: near-plane clipping, rasterization, G-buffer, shading.

The pipeline is the classic GPU one (see :mod:`lightprobe.render`): clip-space
vertices come in, triangles are clipped against the near plane, binned into
bands of rows and scan-converted band by band in parallel (a band owns its
rows of the depth buffer, so there are no races); the fragment stage turns a
sample's triangle and perspective-correct barycentrics into a position,
normal and view vector, and the shading kernel evaluates a material against
environment textures.  An environment texture is the padded, seam-filled
pyramid of :mod:`lightprobe.resample` (``values, weight, grid, lw, lh,
offsets, nlev, frame_t``) read with its ``tap``: seam-aware bilinear at one
level, linear between levels.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .lighting import sh_eval
from .plan import tap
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


@nb.njit(cache=True)
def clip_near(clip, faces, near):
    """Clip triangles against the plane ``w = near`` in clip space.

    Returns the kept corners ``(T, 3, 4)``, each corner's barycentric
    coordinates in its source triangle ``(T, 3, 3)`` and the source triangle
    of each output ``(T,)``.  Clip-space attributes are linear along an edge,
    so a corner where edge ``a→b`` crosses the plane is ``a + s (b − a)`` with
    ``s = (w_a − near)/(w_a − w_b)``.
    """
    n_f = faces.shape[0]
    out = np.empty((2 * n_f, 3, 4))
    bar = np.zeros((2 * n_f, 3, 3))
    src = np.empty(2 * n_f, np.int64)
    poly = np.empty((4, 4))
    pbar = np.empty((4, 3))
    k = 0
    for f in range(n_f):
        n_in = 0
        for i in range(3):
            if clip[faces[f, i], 3] > near:
                n_in += 1
        if n_in == 0:
            continue
        m = 0
        for i in range(3):
            a, b = faces[f, i], faces[f, (i + 1) % 3]
            wa, wb = clip[a, 3] - near, clip[b, 3] - near
            if wa > 0.0:
                for c in range(4):
                    poly[m, c] = clip[a, c]
                for c in range(3):
                    pbar[m, c] = 1.0 if c == i else 0.0
                m += 1
            if (wa > 0.0) != (wb > 0.0):
                s = wa / (wa - wb)
                for c in range(4):
                    poly[m, c] = clip[a, c] + s * (clip[b, c] - clip[a, c])
                for c in range(3):
                    pbar[m, c] = 0.0
                pbar[m, i] = 1.0 - s
                pbar[m, (i + 1) % 3] = s
                m += 1
        for t in range(m - 2):
            for j, q in enumerate((0, t + 1, t + 2)):
                for c in range(4):
                    out[k, j, c] = poly[q, c]
                for c in range(3):
                    bar[k, j, c] = pbar[q, c]
            src[k] = f
            k += 1
    return out[:k], bar[:k], src[:k]


@nb.njit(cache=True)
def _sphere_hit(inv, eye, dx, dy, dz):
    """Ray parameter of the first hit of ``eye + t d`` with the unit sphere seen
    through the inverse world matrix ``inv`` (0 when it misses)."""
    ox = inv[0, 0] * eye[0] + inv[0, 1] * eye[1] + inv[0, 2] * eye[2] + inv[0, 3]
    oy = inv[1, 0] * eye[0] + inv[1, 1] * eye[1] + inv[1, 2] * eye[2] + inv[1, 3]
    oz = inv[2, 0] * eye[0] + inv[2, 1] * eye[1] + inv[2, 2] * eye[2] + inv[2, 3]
    qx = inv[0, 0] * dx + inv[0, 1] * dy + inv[0, 2] * dz
    qy = inv[1, 0] * dx + inv[1, 1] * dy + inv[1, 2] * dz
    qz = inv[2, 0] * dx + inv[2, 1] * dy + inv[2, 2] * dz
    a = qx * qx + qy * qy + qz * qz
    b = ox * qx + oy * qy + oz * qz
    c = ox * ox + oy * oy + oz * oz - 1.0
    disc = b * b - a * c
    if disc < 0.0:
        return 0.0
    root = math.sqrt(disc)
    t = (-b - root) / a
    if t <= 0.0:
        t = (-b + root) / a
    return max(t, 0.0)


@nb.njit(cache=True, inline="always")
def ray(cam, width, height, x, y):
    """Direction through the continuous pixel position ``(x, y)``: ``f + a r + b u``
    with ``cam`` rows eye, forward, right·tan·aspect, up·tan (not normalised)."""
    a = 2.0 * x / width - 1.0
    b = 1.0 - 2.0 * y / height
    return (
        cam[1, 0] + a * cam[2, 0] + b * cam[3, 0],
        cam[1, 1] + a * cam[2, 1] + b * cam[3, 1],
        cam[1, 2] + a * cam[2, 2] + b * cam[3, 2],
    )


@nb.njit(parallel=True, cache=True)
def rasterize(scr, tri_obj, obj_sphere, obj_inv, cam, width, height, band, tri, b1, b2):
    """Scan-convert triangles into per-sample triangle ids and barycentrics.

    ``scr (T, 3, 3)`` holds each corner's screen ``x, y`` (pixels, row 0 at the
    top) and ``1/w``.  Sample ``(i, j)`` sits at the pixel centre
    ``(i + ½, j + ½)``.  With screen barycentrics ``λ`` the interpolated
    ``1/w = Σ λ_k / w_k`` is exact for a planar triangle, and is the depth
    (larger is nearer); the perspective-correct barycentrics are
    ``β_k = (λ_k / w_k) / Σ λ_j / w_j``.  Triangles of objects flagged in
    ``obj_sphere`` are a circumscribing shell of the unit sphere: a sample
    they cover takes the exact ray-sphere hit, or nothing where the ray misses;
    seen from outside (``obj_sphere == 1``) the shell's back faces (positive
    area with y down) are skipped, since the hit is always on the near side.
    """
    n_t = scr.shape[0]
    n_b = (height + band - 1) // band
    count = np.zeros(n_b + 1, np.int64)
    lo = np.empty(n_t, np.int64)
    hi = np.empty(n_t, np.int64)
    for t in range(n_t):
        y0 = min(scr[t, 0, 1], scr[t, 1, 1], scr[t, 2, 1])
        y1 = max(scr[t, 0, 1], scr[t, 1, 1], scr[t, 2, 1])
        lo[t] = max(int(math.floor(y0 - 0.5)) + 1, 0) // band
        hi[t] = min(int(math.ceil(y1 - 0.5)), height - 1) // band
        for b in range(lo[t], hi[t] + 1):
            count[b + 1] += 1
    start = np.cumsum(count)
    fill = start[:-1].copy()
    items = np.empty(start[-1], np.int64)
    for t in range(n_t):
        for b in range(lo[t], hi[t] + 1):
            items[fill[b]] = t
            fill[b] += 1
    eye = cam[0]
    for b in nb.prange(n_b):
        r0 = b * band
        r1 = min(r0 + band, height)
        depth = np.zeros((r1 - r0, width))
        for k in range(start[b], start[b + 1]):
            t = items[k]
            x0, y0, w0 = scr[t, 0, 0], scr[t, 0, 1], scr[t, 0, 2]
            x1, y1, w1 = scr[t, 1, 0], scr[t, 1, 1], scr[t, 1, 2]
            x2, y2, w2 = scr[t, 2, 0], scr[t, 2, 1], scr[t, 2, 2]
            area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
            if area == 0.0 or not math.isfinite(area):
                continue
            inv_area = 1.0 / area
            ia = max(int(math.floor(min(x0, x1, x2) - 0.5)) + 1, 0)
            ib = min(int(math.ceil(max(x0, x1, x2) - 0.5)), width - 1)
            ja = max(int(math.floor(min(y0, y1, y2) - 0.5)) + 1, r0)
            jb = min(int(math.ceil(max(y0, y1, y2) - 0.5)), r1 - 1)
            o = tri_obj[t]
            sphere = obj_sphere[o]
            if sphere == 1 and area > 0.0:
                continue  # the far side of a sphere's shell seen from outside
            for j in range(ja, jb + 1):
                py = j + 0.5
                for i in range(ia, ib + 1):
                    px = i + 0.5
                    l0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) * inv_area
                    l1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) * inv_area
                    l2 = 1.0 - l0 - l1
                    if l0 < 0.0 or l1 < 0.0 or l2 < 0.0:
                        continue
                    iw = l0 * w0 + l1 * w1 + l2 * w2
                    if sphere:
                        dx, dy, dz = ray(cam, width, height, px, py)
                        th = _sphere_hit(obj_inv[o], eye, dx, dy, dz)
                        if th <= 0.0:
                            continue
                        iw = 1.0 / th  # the ray's forward component is 1
                    if iw <= depth[j - r0, i]:
                        continue
                    depth[j - r0, i] = iw
                    tri[j, i] = t
                    b1[j, i] = l1 * w1 / iw
                    b2[j, i] = l2 * w2 / iw


@nb.njit(parallel=True, cache=True)
def compact(tri):
    """Covered samples ``(row, column, triangle)`` and their flat pixel indices,
    then the uncovered ``(row, column)`` and theirs, in row-major order (rows
    counted, then filled, in parallel)."""
    h, w = tri.shape
    covered = np.zeros(h + 1, np.int64)
    for j in nb.prange(h):
        n = 0
        for i in range(w):
            n += tri[j, i] >= 0
        covered[j + 1] = n
    start = np.cumsum(covered)
    n = start[-1]
    samples = np.empty((n, 3), np.int64)
    pix = np.empty(n, np.int64)
    bg = np.empty((h * w - n, 2), np.int64)
    bg_pix = np.empty(h * w - n, np.int64)
    for j in nb.prange(h):
        a = start[j]
        b = j * w - start[j]
        for i in range(w):
            t = tri[j, i]
            if t >= 0:
                samples[a, 0], samples[a, 1], samples[a, 2] = j, i, t
                pix[a] = j * w + i
                a += 1
            else:
                bg[b, 0], bg[b, 1] = j, i
                bg_pix[b] = j * w + i
                b += 1
    return samples, pix, bg, bg_pix


@nb.njit(parallel=True, cache=True)
def gbuffer(
    samples,
    tri_src,
    corner_bar,
    b1,
    b2,
    faces,
    tri_obj,
    pos,
    nrm,
    uv,
    tan,
    obj_sphere,
    obj_inv,
    obj_mat,
    cam,
    width,
    height,
    tbn,
    out_n,
    out_v,
    out_uv,
    out_t,
):
    """Fragment stage: unit normal and view vector (toward the eye) of each
    sample and, with ``tbn``, its uv and tangent.  Normals facing away from the
    eye are flipped: surfaces are two-sided.

    ``samples (P, 3)``: ``(row, column, clipped triangle)``; ``obj_mat`` and
    ``obj_inv`` are each object's world matrix and its inverse.  A sample's
    barycentrics in its clipped triangle map to the source triangle through
    the corners' barycentrics ``corner_bar``.  Unit-sphere objects take the
    exact hit: position ``eye + t d``, normal ``(M⁻¹)ᵀ p_obj`` normalised, uv of
    the lat-long parameterisation and tangent ``M (−p_z, 0, p_x)``.
    """
    eye = cam[0]
    for s in nb.prange(samples.shape[0]):
        j, i, t = samples[s, 0], samples[s, 1], samples[s, 2]
        f = tri_src[t]
        o = tri_obj[t]
        q1, q2 = b1[j, i], b2[j, i]
        q0 = 1.0 - q1 - q2
        w0 = q0 * corner_bar[t, 0, 0] + q1 * corner_bar[t, 1, 0] + q2 * corner_bar[t, 2, 0]
        w1 = q0 * corner_bar[t, 0, 1] + q1 * corner_bar[t, 1, 1] + q2 * corner_bar[t, 2, 1]
        w2 = q0 * corner_bar[t, 0, 2] + q1 * corner_bar[t, 1, 2] + q2 * corner_bar[t, 2, 2]
        v0, v1, v2 = faces[f, 0], faces[f, 1], faces[f, 2]
        if obj_sphere[o]:
            m = obj_inv[o]
            dx, dy, dz = ray(cam, width, height, i + 0.5, j + 0.5)
            th = _sphere_hit(m, eye, dx, dy, dz)
            wx, wy, wz = eye[0] + th * dx, eye[1] + th * dy, eye[2] + th * dz
            px = m[0, 0] * wx + m[0, 1] * wy + m[0, 2] * wz + m[0, 3]
            py = m[1, 0] * wx + m[1, 1] * wy + m[1, 2] * wz + m[1, 3]
            pz = m[2, 0] * wx + m[2, 1] * wy + m[2, 2] * wz + m[2, 3]
            nx = m[0, 0] * px + m[1, 0] * py + m[2, 0] * pz
            ny = m[0, 1] * px + m[1, 1] * py + m[2, 1] * pz
            nz = m[0, 2] * px + m[1, 2] * py + m[2, 2] * pz
            if tbn:
                rr = math.sqrt(px * px + pz * pz)
                out_uv[s, 0] = math.atan2(px, -pz) / (2.0 * math.pi) + 0.5
                cos_t = py / math.sqrt(rr * rr + py * py)
                out_uv[s, 1] = math.acos(min(max(cos_t, -1.0), 1.0)) / math.pi
                tx, tz = (-pz / rr, px / rr) if rr > 0.0 else (1.0, 0.0)
                g = obj_mat[o]
                for c in range(3):
                    out_t[s, c] = g[c, 0] * tx + g[c, 2] * tz
                out_t[s, 3] = tan[v0, 3]
        else:
            wx = w0 * pos[v0, 0] + w1 * pos[v1, 0] + w2 * pos[v2, 0]
            wy = w0 * pos[v0, 1] + w1 * pos[v1, 1] + w2 * pos[v2, 1]
            wz = w0 * pos[v0, 2] + w1 * pos[v1, 2] + w2 * pos[v2, 2]
            nx = w0 * nrm[v0, 0] + w1 * nrm[v1, 0] + w2 * nrm[v2, 0]
            ny = w0 * nrm[v0, 1] + w1 * nrm[v1, 1] + w2 * nrm[v2, 1]
            nz = w0 * nrm[v0, 2] + w1 * nrm[v1, 2] + w2 * nrm[v2, 2]
            if tbn:
                for c in range(2):
                    out_uv[s, c] = w0 * uv[v0, c] + w1 * uv[v1, c] + w2 * uv[v2, c]
                for c in range(3):
                    out_t[s, c] = w0 * tan[v0, c] + w1 * tan[v1, c] + w2 * tan[v2, c]
                out_t[s, 3] = tan[v0, 3]
        vx, vy, vz = eye[0] - wx, eye[1] - wy, eye[2] - wz
        inv_v = 1.0 / max(math.sqrt(vx * vx + vy * vy + vz * vz), 1e-300)
        out_v[s, 0], out_v[s, 1], out_v[s, 2] = vx * inv_v, vy * inv_v, vz * inv_v
        inv = 1.0 / max(math.sqrt(nx * nx + ny * ny + nz * nz), 1e-300)
        if nx * vx + ny * vy + nz * vz < 0.0:
            inv = -inv
        out_n[s, 0], out_n[s, 1], out_n[s, 2] = nx * inv, ny * inv, nz * inv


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


@nb.njit(parallel=True, cache=True)
def interpolate(samples, tri_src, corner_bar, b1, b2, faces, values, out):
    """Gouraud: per-vertex ``values`` interpolated at each sample (perspective-correct)."""
    for s in nb.prange(samples.shape[0]):
        j, i, t = samples[s, 0], samples[s, 1], samples[s, 2]
        f = tri_src[t]
        q1, q2 = b1[j, i], b2[j, i]
        q0 = 1.0 - q1 - q2
        for k in range(3):
            w = q0 * corner_bar[t, 0, k] + q1 * corner_bar[t, 1, k] + q2 * corner_bar[t, 2, k]
            v = faces[f, k]
            for c in range(values.shape[1]):
                if k == 0:
                    out[s, c] = 0.0
                out[s, c] += w * values[v, c]

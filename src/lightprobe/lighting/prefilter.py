"""Glossy prefiltering: one mip level per roughness, for split-sum IBL.

With ``n = v = r`` (*Karis 2013, "Real Shading in Unreal Engine 4"*) every
lobe here is symmetric about the output direction ``n``, a kernel ``K(θ)``
of the angle between ``n`` and the incoming direction ``l``:

- ``ggx``: ``K = D(h) (n·l)``, ``D`` the GGX distribution with ``α = r²``
  (*Walter et al. 2007*); sampling ``h`` by ``D (n·h)`` and weighting by
  ``n·l``, as Karis does, estimates exactly this.
- ``charlie``: the sheen distribution of *Estevez & Kulla 2017, "Production
  Friendly Microfacet Sheen BRDF"*, ``D = (2 + 1/α) sin(θ_h)^(1/α) / 2π``,
  times ``n·l`` (as glTF-IBL-Sampler).
- ``phong``, ``phongbrdf``, ``blinn``, ``blinnbrdf``: cmft's cosine-power
  lobes ``K = (n·l)^s``, with cmft's mapping of a level to a power:
  glossiness ``g = 1 − level/(levels − 1)``, ``s = 2^(scale g + bias)``,
  then ``s``, ``s + 1``, ``s/4`` and ``s/4 + 1`` for the four models.

The prefiltered radiance is ``L̃(n) = ∫ L(l) K dl / ∫ K dl``.

Three methods compute it:

- ``direct`` (default) sums the lobe over every texel of a cube source
  reduced until its texels are a fraction of the lobe's width, each texel at
  the energy-weighted centroid of the source texels it holds (so a sun keeps
  its exact position), with 4 x 4 blocks standing in for their texels far
  from ``n`` where ``K`` varies slowly (derivation at :func:`_direct`).  It
  has no sampling noise and no fireflies, and matches ``exact`` to well under
  1 % on real maps, suns and studio softboxes included.
- ``fis`` draws the same ``N`` directions for every texel from a pdf
  proportional to ``K`` (inverse CDF of a fine table in θ, a Hammersley set),
  and reads each from a solid-angle-weighted pyramid of the source at
  ``lod = ½ log2(Ω_s / Ω_p) + ½`` with ``Ω_s = 1/(N pdf)`` (*Křivánek &
  Colbert 2008, "Real-time Shading with Filtered Importance Sampling"*); the
  few texels brighter than 16 x the mean (the sun) are not sampled but
  integrated exactly against the lobe.  Its box filters blur sharp,
  high-contrast content (a studio's softboxes on black: tens of % off in the
  dark texels beside them), which ``direct`` does not.
- ``exact`` sums ``K`` over every texel of a reduced source cube in float64,
  at the texel centres: the reference.

Level 0 is the mirror image, area-filtered to size, not a blur.

References
----------
*Karis 2013, "Real Shading in Unreal Engine 4"*; *Walter et al. 2007,
"Microfacet Models for Refraction through Rough Surfaces"*; *Křivánek &
Colbert 2008, "Real-time Shading with Filtered Importance Sampling"*.
"""

from __future__ import annotations

import numpy as np

from .. import resample as rs
from ..envmap import EnvMap
from ..errors import LightprobeError
from ..kernels import lighting as kl
from ..projections import get_projection
from .brdf_lut import hammersley

LOBES = ("ggx", "charlie", "phong", "phongbrdf", "blinn", "blinnbrdf")
SCHEDULES = ("linear", "filament")
METHODS = ("direct", "fis", "exact")
_N_THETA = 1 << 14
#: Texels above this multiple of the mean |L| are integrated exactly, not sampled.
_SPIKE = 16.0
#: FIS samples per texel never exceed this.
_MAX_SAMPLES = 8192
#: Added to the FIS level of detail (Křivánek & Colbert use 1; 0.5 measured
#: better against the exact filter at 256 samples).
_LOD_BIAS = 0.5
_THETA = np.linspace(0.0, np.pi, _N_THETA)
#: ``direct``: fine texels about this fraction of the lobe's median angle wide,
#: never coarser than _MIN_FINE² faces; coarse texels (blocks of fine ones)
#: stand for them beyond _NEAR of their widths; K tabulated at _N_TAB points.
_FINE = 0.4
_MIN_FINE = 32
_NEAR = 3.0
_N_TAB = 4096
#: ``direct`` opens a coarse texel the horizon crosses only where its energy
#: could move the sum by this fraction.
_RIM_TOL = 1e-3
#: ``direct`` looks for a normal's near texels once per tile of _TILE² normals.
_TILE = 8
#: ``direct`` sums every fine texel for every output texel up to this many terms.
_BRUTE = 5e7


def roughness_schedule(levels: int, schedule: str = "linear") -> list[float]:
    """Roughness of each level: ``linear`` ``l/(L−1)`` (glTF-IBL-Sampler) or
    ``filament`` ``1 − sqrt(1 − l/(L−1))`` (the inverse of Filament's
    ``lod = (L−1) r (2 − r)``)."""
    if levels < 1:
        raise LightprobeError(f"levels must be at least 1, got {levels}")
    t = np.arange(levels) / max(levels - 1, 1)
    if schedule == "linear":
        return [float(v) for v in t]
    if schedule == "filament":
        return [float(v) for v in 1 - np.sqrt(1 - t)]
    raise LightprobeError(f"unknown roughness schedule {schedule!r}; known: linear, filament")


def cmft_power(lobe: str, level: int, levels: int, scale: float = 10, bias: float = 1) -> float:
    """cmft's specular power of a level for its four cosine-power models."""
    g = max(0.0, 1.0 - level / (levels - (1.0 + 1e-7)))
    s = 2.0 ** (scale * g + bias)
    return {"phong": s, "phongbrdf": s + 1, "blinn": s / 4, "blinnbrdf": s / 4 + 1}[lobe]


def lobe_table(lobe: str, param: float) -> np.ndarray:
    """``K(θ)`` on ``_THETA`` (roughness for ggx/charlie, power for the others)."""
    c = np.cos(_THETA)
    nol = np.maximum(c, 0.0)
    if lobe == "ggx":
        a2 = max(param, 1e-3) ** 4
        noh2 = (1 + c) / 2
        return a2 / (np.pi * (noh2 * (a2 - 1) + 1) ** 2) * nol
    if lobe == "charlie":
        a = max(param, 1e-3) ** 2
        sin_h = np.sqrt(np.clip((1 - c) / 2, 0, 1))
        return (2 + 1 / a) * sin_h ** (1 / a) / (2 * np.pi) * nol
    if lobe in ("phong", "phongbrdf", "blinn", "blinnbrdf"):
        return nol**param
    raise LightprobeError(f"unknown lobe {lobe!r}; known: {', '.join(LOBES)}")


def _samples(table: np.ndarray, n: int):
    """``n`` directions in the lobe's frame with pdf ∝ K, and their pdf (per sr)."""
    dens = table * 2 * np.pi * np.sin(_THETA)
    cdf = np.concatenate([[0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(_THETA))])
    total = cdf[-1]
    u1, u2 = hammersley(n)
    theta = np.interp(u2 * total, cdf, _THETA)
    pdf = np.interp(theta, _THETA, table) / total
    return np.cos(theta), np.sin(theta), 2 * np.pi * u1, pdf


def prefilter(
    env: EnvMap,
    *,
    lobe: str = "ggx",
    size: int = 256,
    levels: int | None = None,
    schedule: str = "linear",
    roughness: list[float] | None = None,
    method: str = "direct",
    samples: int = 256,
    source_size: int | None = None,
    gloss_scale: float = 10,
    gloss_bias: float = 1,
) -> tuple[list[EnvMap], list[dict]]:
    """Prefiltered mip chain of cube maps and a description of each level.

    Parameters
    ----------
    env : EnvMap
        Radiance, any projection.
    lobe : str
        One of :data:`LOBES`.
    size : int
        Face edge of level 0; level ``l`` is ``size >> l``.
    levels : int, optional
        Default: down to 8² faces.
    schedule : {'linear', 'filament'}
        Roughness per level, unless ``roughness`` lists them.
    method : {'direct', 'fis', 'exact'}
        Two-scale sum over a reduced source, filtered importance sampling,
        or the brute-force reference (see the module docstring).
    samples : int
        ``fis`` only: samples per texel at level 1; level ``l`` takes
        ``2^(l−1)`` times as many (it has a quarter of the texels), up to 8192.

    Returns
    -------
    maps : list of EnvMap
        Cube maps, largest first.
    info : list of dict
        ``size``, ``roughness`` (ggx, charlie) or ``specular_power``.
    """
    if lobe not in LOBES:
        raise LightprobeError(f"unknown lobe {lobe!r}; known: {', '.join(LOBES)}")
    if method not in METHODS:
        raise LightprobeError(f"unknown prefilter method {method!r}; known: {', '.join(METHODS)}")
    cube = get_projection("cube")
    cube.shape(size)
    max_levels = max(int(np.log2(size)) - 2, 1)
    levels = levels or max_levels
    if not 1 <= levels <= int(np.log2(size)) + 1:
        raise LightprobeError(
            f"levels must be between 1 and {int(np.log2(size)) + 1}, got {levels}"
        )
    if roughness is not None:
        if len(roughness) != levels or not all(0 <= r <= 1 for r in roughness):
            raise LightprobeError(f"give {levels} roughness values in [0, 1], got {roughness}")
        rough = [float(r) for r in roughness]
    else:
        rough = roughness_schedule(levels, schedule)
    src = env.to(cube, source_size or max(size, 8))
    maps, info, bins = [], [], None
    for lv in range(levels):
        n = max(size >> lv, 1)
        if lobe in ("ggx", "charlie"):
            param, desc = rough[lv], {"roughness": rough[lv]}
        else:
            param = cmft_power(lobe, lv, levels, gloss_scale, gloss_bias)
            desc = {"specular_power": param}
        if lv == 0 and (lobe in ("ggx", "charlie") and param == 0):
            level = src if src.size == n else env.to(cube, n)
        elif method == "direct":
            if bins is None:
                bins = _bins(src)
            level = EnvMap(_direct(bins, lobe_table(lobe, param), n).reshape(6, n, n, -1), cube)
        elif method == "fis":
            # Each level has a quarter of the texels of the one before and a
            # wider lobe: give it twice the samples, for half the cost.
            count = min(samples * 2 ** max(lv - 1, 0), _MAX_SAMPLES)
            level = _fis(src, lobe_table(lobe, param), n, count)
        else:
            normals, _ = cube.directions(cube.shape(n))
            level = EnvMap(
                exact(src, normals.reshape(-1, 3), lobe, param)
                .reshape(6, n, n, -1)
                .astype(np.float32),
                cube,
            )
        maps.append(level)
        info.append({"level": lv, "size": n, **desc})
    return maps, info


def _fis(src: EnvMap, table: np.ndarray, n: int, samples: int) -> EnvMap:
    """FIS of the map clipped at ``_SPIKE`` x its mean ``|L|``, plus the exact lobe
    integral of the excess of the few texels above it (the sun), which no
    affordable number of samples resolves."""
    cube = src.projection
    cos_t, sin_t, phi, pdf = _samples(table, samples)
    omega_p = 4 * np.pi / (6 * src.size**2)
    pdf = np.maximum(pdf, 1e-30)  # a lobe can vanish where a sample lands (charlie at 0)
    nlev = rs.max_levels(src.shape)
    lod = np.clip(0.5 * np.log2(1.0 / (samples * pdf) / omega_p) + _LOD_BIAS, 0.0, nlev - 1.0)
    lev = np.minimum(np.floor(lod), nlev - 2).astype(np.int64)
    frac = lod - lev
    weight = np.full(samples, 1.0 / samples)
    area = src.solid_angles()
    limit = _SPIKE * np.einsum("fhw,fhwc->c", area, np.abs(src.faces)) / (4 * np.pi)
    limit = limit.astype(np.float32)
    values = rs.build_pyramid(src.faces, cube, nlev, limit)
    lw, lh, offsets = rs.level_tables(src.shape)
    out = np.empty((6 * n * n, src.channels), np.float32)
    dst = rs.grid(cube, (6, n, n))
    kl.fis_filter(
        values,
        cube.basis_matrix(),
        float(src.size),
        lw,
        lh,
        offsets,
        dst,
        cos_t,
        sin_t,
        np.cos(phi),
        np.sin(phi),
        weight,
        lev,
        frac,
        out,
    )
    bright = np.nonzero(np.any(src.faces > limit, axis=-1))
    if bright[0].size:
        excess = np.maximum(src.faces[bright] - limit, 0) * area[bright][:, None]
        dirs = src.directions()[bright]
        norm = float(np.sum(table * 2 * np.pi * np.sin(_THETA)) * _THETA[1])
        acc = out.astype(np.float64)
        kl.lobe_add(dst, dirs, excess.astype(np.float64), float(_THETA[1]), table, norm, acc)
        out = acc.astype(np.float32)
    return EnvMap(out.reshape(6, n, n, -1), cube)


def _bins(src: EnvMap) -> dict:
    """Every power-of-two reduction of a cube source: per texel ``(Σ LΩ..., ΣΩ)`` and
    ``(Σ w d, Σ w)`` over its texels with ``w = (Σ_c |L_c| + ε) Ω``, by face size."""
    area = src.solid_angles().astype(np.float64)
    rad = src.faces.astype(np.float64)
    val = np.concatenate([rad * area[..., None], area[..., None]], axis=-1)
    eps = 1e-6 * float(np.sum(np.abs(val[..., :-1]))) / (4 * np.pi) + 1e-300
    w = (np.sum(np.abs(rad), axis=-1) + eps) * area
    wd = np.concatenate([w[..., None] * src.directions(), w[..., None]], axis=-1)
    out = {src.size: (val, wd)}
    n = src.size
    while n % 2 == 0 and n > 2:
        n //= 2
        val = val.reshape(6, n, 2, n, 2, -1).sum(axis=(2, 4))
        wd = wd.reshape(6, n, 2, n, 2, 4).sum(axis=(2, 4))
        out[n] = (val, wd)
    return out


def _laplacian(table: np.ndarray) -> np.ndarray:
    """The zonal Laplacian ``∇²K = K'' + cot θ K'`` (``2K''`` on the axis), 0 where
    the horizon's kink makes it meaningless."""
    d1 = np.gradient(table, _THETA)
    d2 = np.gradient(d1, _THETA)
    with np.errstate(divide="ignore", invalid="ignore"):
        lap = d2 + np.where(_THETA > 0, d1 / np.tan(_THETA), d2)
    lap[_THETA >= np.pi / 2 - 3 * _THETA[1]] = 0.0
    return lap


def _centroids(wd: np.ndarray):
    """Unit mean directions and a quarter of the spread ``⟨|d − d̄|²⟩ = 2 (1 − R)``
    of ``(Σ w d, Σ w)`` rows."""
    norm = np.linalg.norm(wd[..., :3], axis=-1)
    spread = 2 * np.clip(1 - norm / wd[..., 3], 0, None)
    return wd[..., :3] / norm[..., None], spread / 4


def _direct(bins: dict, table: np.ndarray, n: int) -> np.ndarray:
    """The lobe summed over a reduced source at two scales, ``(6 n², C)`` float32.

    Derivation.  ``L̃(n) = ∫ L K dω / ∫ K dω``.  Cut the sphere into the fine
    texels ``j`` of a reduced source; with ``L`` and ``K`` nearly constant
    over each, ``∫ L K dω ≈ Σ_j K(n·d_j) (LΩ)_j``, and placing ``d_j`` at the
    energy-weighted centroid of the source texels it holds (:func:`_bins`)
    removes the first-order error of that (a sun in a texel's corner).  The
    fine texels are ``_FINE`` x the lobe's median angle wide (at least
    ``_MIN_FINE``² faces).  Farther than ``_NEAR`` of its widths from ``n``,
    where ``K`` varies slowly, a coarse texel (a block of fine ones, at its
    own centroid) stands for its children, unless the horizon crosses it
    where the lobe has weight there.  Its energy spreads around its centroid
    (``⟨|d − d_j|²⟩ = 4 s_j``), and a lobe's tail is convex, so ``K`` at the
    centroid alone would come out low: to second order the mean of ``K`` over
    it is ``K + s_j ∇²K``.  A fine texel the horizon crosses (where the lobe
    has weight there) weighs the mean of ``K`` over a normal spread of
    ``n·d`` with its deviation, by 5-point Gauss-Hermite quadrature.  A small
    level (``36 n² fine² ≤ _BRUTE``) uses the fine texels everywhere.
    Normalising by the same sum over ``Ω`` keeps a constant map constant:

        L̃(n) = Σ_j w_j (LΩ)_j / Σ_j w_j Ω_j,
        w_j = K(n·d_j) (fine),  K(n·d_j) + s_j ∇²K(n·d_j) (coarse).
    """
    dens = table * 2 * np.pi * np.sin(_THETA)
    cdf = np.cumsum(dens)
    median = float(np.interp(0.5 * cdf[-1], cdf, _THETA))
    sizes = sorted(bins)
    fine = next((s for s in sizes if s >= max(2.0 / (_FINE * median), _MIN_FINE)), sizes[-1])
    # About 6 _NEAR² coarse texels are near, each opened into (fine/coarse)²:
    # the coarse size that costs least per output texel.
    # Small levels afford the fine texels everywhere (one scale).
    coarse = min(
        (s for s in sizes if fine % s == 0),
        key=lambda s: 6 * s * s + 6 * _NEAR**2 * (fine // s) ** 2,
    )
    if 36 * n * n * fine * fine <= _BRUTE:
        coarse = fine
    val, wd = bins[fine]
    g = fine // coarse
    c_n = val.shape[-1] - 1
    fv = val.reshape(6, coarse, g, coarse, g, c_n + 1).transpose(0, 1, 3, 2, 4, 5)
    fd = wd.reshape(6, coarse, g, coarse, g, 4).transpose(0, 1, 3, 2, 4, 5)
    fv = fv.reshape(-1, g * g, c_n + 1)
    fd = fd.reshape(-1, g * g, 4)
    cd, cs = _centroids(fd.sum(axis=1))
    cv = fv.sum(axis=1)
    fd, fs = _centroids(fd)
    width = 2.0 / coarse  # a coarse texel's angular width at most
    band = 1.5 * width  # the horizon's band, where the rim rule below decides
    # Coarse texels only where K changes by at most 1/_NEAR of itself across
    # one (4/θ for a GGX tail: from _NEAR widths out) or is negligible, up to
    # the horizon's band; a steep tail (a cosine power) keeps the fine ones.
    slope = np.abs(np.gradient(table, _THETA)) * width
    bad = (slope > 4 / _NEAR * table) & (table > 1e-7 * table.max()) & (_THETA < np.pi / 2 - band)
    theta0 = max(_NEAR * width, _THETA[np.nonzero(bad)[0][-1] + 1] if bad.any() else 0.0)
    cos0 = np.cos(theta0) if theta0 < np.pi else -2.0
    heavy = np.interp(np.pi / 2 - band, _THETA, cdf) < (1 - 1e-4) * cdf[-1]
    rim = np.sin(0.75 * width) if heavy else 0.0  # a coarse texel's reach from its centroid
    # K within a reach of the horizon, over _RIM_TOL: a straddler whose energy
    # times that bound is under _RIM_TOL of the far sum stays coarse.
    rim_k = float(np.interp(np.arccos(min(2 * rim, 1.0)), _THETA, table)) / _RIM_TOL
    t = np.linspace(0.0, np.sqrt(0.5), _N_TAB)
    tab, lap = (
        np.interp(2 * np.arcsin(t), _THETA, k).astype(np.float32)
        for k in (table, _laplacian(table))
    )
    tab[-2:] = lap[-2:] = 0.0  # K(π/2 − 0.0005) is nothing; n·l < 0 reads them
    normals, order, tiles, t_dir, t_rad = _tiles(n)
    margin = t_rad + 1e-3  # float32 dots
    t_cut = np.where(theta0 + margin < np.pi, np.cos(np.minimum(theta0 + margin, np.pi)), -2.0)
    t_lo = np.where(rim > 0, np.sin(np.minimum(np.arcsin(rim) + margin, np.pi / 2)), 0.0)
    f32 = np.float32
    fd_t = np.ascontiguousarray(fd.reshape(-1, 3).T, f32)
    cd_t = np.ascontiguousarray(cd.T, f32)
    energy = np.sum(np.abs(cv[:, :c_n]), axis=-1).astype(f32)
    out = np.empty((len(normals), c_n), np.float32)
    sums = np.empty((len(normals), 4), np.float32)
    for c0 in range(0, c_n, 3):
        ch = list(range(c0, min(c0 + 3, c_n)))
        pick = ch + [c_n] * (4 - len(ch))  # pad with Ω, the last lane is Ω
        kl.lobe_sum(
            normals,
            tiles,
            t_dir,
            t_cut.astype(f32),
            t_lo.astype(f32),
            cd_t,
            np.ascontiguousarray(cv[:, pick].T, f32),
            cs.astype(f32),
            energy,
            fd_t,
            np.ascontiguousarray(fv[:, :, pick].reshape(-1, 4).T, f32),
            np.sqrt(2 * fs).reshape(-1).astype(f32),  # deviation of n·d across a texel
            g * g,
            float(cos0),
            float(rim),
            rim_k,
            bool(heavy),
            tab,
            lap,
            sums,
        )
        den = np.where(sums[:, 3:] > 0, sums[:, 3:], np.inf)
        out[order[:, None], ch] = sums[:, : len(ch)] / den
    return out


def _tiles(n: int):
    """The texels of a cube with ``n``² faces in ``_TILE``² tiles of a face.

    Returns the texel directions in that order ``(6 n², 3)`` float32, the
    order, each tile's start in it (and the end), the tile's unit mean
    direction ``(T, 3)`` float32 and the largest angle from it to one of its
    texels.
    """
    t = -(-n // _TILE)
    f, i, j = np.meshgrid(np.arange(6), np.arange(n), np.arange(n), indexing="ij")
    key = (((f * t + i // _TILE) * t) + j // _TILE).ravel()
    order = np.argsort(key, kind="stable")
    starts = np.flatnonzero(np.diff(key[order], prepend=-1))
    cube = get_projection("cube")
    d = cube.directions(cube.shape(n))[0].reshape(-1, 3)[order]
    tiles = np.r_[starts, len(d)].astype(np.int64)
    mean = np.add.reduceat(d, starts)
    mean /= np.linalg.norm(mean, axis=-1, keepdims=True)
    dots = np.sum(d * np.repeat(mean, np.diff(tiles), axis=0), axis=-1)
    cos_r = np.minimum.reduceat(dots, starts)
    return (
        d.astype(np.float32),
        order,
        tiles,
        mean.astype(np.float32),
        np.arccos(np.clip(cos_r, -1, 1)),
    )


def exact(
    env: EnvMap, normals: np.ndarray, lobe: str, param: float, source_size: int = 64
) -> np.ndarray:
    """Brute-force ``Σ L K Ω / Σ K Ω`` over a ``source_size``² cube, float64 ``(N, C)``."""
    src = _exact_source(env, source_size)
    dirs, area, rad = src
    out = np.zeros((len(normals), rad.shape[1]))
    kl.lobe_convolve(
        np.ascontiguousarray(normals, np.float64),
        dirs,
        area,
        rad,
        float(_THETA[1]),
        lobe_table(lobe, param),
        out,
    )
    return out


def _exact_source(env: EnvMap, source_size: int):
    cube = get_projection("cube")
    src = env.to(cube, source_size)  # a no-op for a cube of that size in our frame
    return (
        src.directions().reshape(-1, 3),
        src.solid_angles().ravel(),
        src.faces.reshape(-1, src.channels).astype(np.float64),
    )


__all__ = [
    "LOBES",
    "SCHEDULES",
    "cmft_power",
    "exact",
    "lobe_table",
    "prefilter",
    "roughness_schedule",
]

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

Three methods compute it (:mod:`lightprobe.lighting.convolve`, where each
one's derivation is):

- ``direct`` (default) sums the lobe over every texel of a cube source
  reduced until its texels are a fraction of the lobe's width, each texel at
  the energy-weighted centroid of the input texels it holds (so a sun keeps
  its exact position; the source cube is the input's own texels placed by
  their centres, :func:`lightprobe.lighting.source.cube_bins`, not a
  resampling), with blocks standing in for their texels far from
  ``n`` where ``K`` varies slowly; a lobe negligible outside a band of
  angles (a cosine power's cap, a sheen's ring) is summed over that band
  only.  It has no sampling noise and no
  fireflies, and matches ``exact`` to well under 1 % on real maps, suns and
  studio softboxes included.
- ``fis``, filtered importance sampling (*Křivánek & Colbert 2008,
  "Real-time Shading with Filtered Importance Sampling"*): the same ``N``
  directions for every texel, drawn from a pdf proportional to ``K``, each
  read from a pyramid of the source at the level of its share of the
  sphere; the few texels brighter than 16 x the mean (the sun) are
  integrated exactly instead.  Its box filters blur sharp, high-contrast
  content (a studio's softboxes on black: tens of % off in the dark texels
  beside them), which ``direct`` does not.
- ``exact`` sums ``K`` over every texel of the input itself in float64, at
  the texel centres: the reference (slow: every input texel for every
  output texel).

The source cube has the input's own resolution (up to 512² faces, finer
only where a lobe needs it), never the output's: a 32² chain is as right as
a 256² one.  A lat-long much finer than that is first averaged in blocks,
band by band (:mod:`lightprobe.lighting.source`), so a 16k input costs
about one small extra copy.

Level 0 is the mirror image, area-filtered to size, not a blur.

References
----------
*Karis 2013, "Real Shading in Unreal Engine 4"*; *Walter et al. 2007,
"Microfacet Models for Refraction through Rough Surfaces"*; *Křivánek &
Colbert 2008, "Real-time Shading with Filtered Importance Sampling"*.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from .. import progress
from ..envmap import EnvMap
from ..errors import LightprobeError
from ..projections import get_projection
from . import convolve as cv
from .convolve import THETA
from .source import map_stats, own_face, reduce_latlong, reduction_factor

LOBES = ("ggx", "charlie", "phong", "phongbrdf", "blinn", "blinnbrdf")
SCHEDULES = ("linear", "filament")
METHODS = ("direct", "fis", "exact")
#: The mirror level is converted from the input itself up to this many texels
#: (a 4k lat-long); from the banded reduction of a larger one.
MIRROR_DIRECT = 1 << 23
#: ``direct`` places the input's texels in the source cube up to this many
#: (about 80 bytes of work a texel); a larger input (a huge cube: lat-longs
#: are reduced first) is converted to the source cube first.
BIN_DIRECT = 1 << 22
#: The source cube is the input's resolution up to faces of this size, finer
#: only where a lobe needs it (its bins take 88 bytes a texel).
SOURCE_CAP = 512
#: FIS samples per texel never exceed this.
_MAX_SAMPLES = 8192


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
    """``K(θ)`` on :data:`~lightprobe.lighting.convolve.THETA` (roughness for
    ggx/charlie, power for the others)."""
    c = np.cos(THETA)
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
    projection: str = "cube",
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

    projection : str
        Projection of the levels: each has as many texels as its cube level
        (``size >> l`` faces) and is evaluated at its own texel centres.

    Returns
    -------
    maps : list of EnvMap
        One per level, largest first.
    info : list of dict
        ``size``, ``roughness`` (ggx, charlie) or ``specular_power``.
    """
    if lobe not in LOBES:
        raise LightprobeError(f"unknown lobe {lobe!r}; known: {', '.join(LOBES)}")
    if method not in METHODS:
        raise LightprobeError(f"unknown prefilter method {method!r}; known: {', '.join(METHODS)}")
    cube = get_projection("cube")
    cube.shape(size)
    proj = get_projection(projection)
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
    stats = map_stats(env)  # in bands: a 16k input is never copied whole
    if stats.bad:
        raise LightprobeError(
            f"the map holds {stats.bad} non-finite values (NaN or Inf); prefiltering needs "
            "finite radiance (loading it with nonfinite zero or clamp replaces them)",
            param="nonfinite",
        )
    # Every level is linear in L: a map near FLT_MAX is filtered scaled down by
    # a power of two (exact) so that no float32 sum on the way overflows, and
    # scaled back at the end in float64, clipped to the map's range (a mean
    # under non-negative weights cannot leave it).
    gain = 2.0 ** (64 - int(np.ceil(np.log2(stats.peak)))) if stats.peak > 2.0**64 else 1.0
    if gain != 1.0:
        env = dataclasses.replace(env, faces=(env.faces * gain).astype(np.float32))
    lo, hi = stats.lo, stats.hi
    params = [_param(lobe, lv, levels, rough, gloss_scale, gloss_bias) for lv in range(levels)]
    with progress.span(0.0, 0.0):  # a plan to build, at most: no share of the bar
        if source_size:
            n, small = source_size, env
        else:
            n = _source_size(env, size, [lobe_table(lobe, p) for p in params if p > 0])
            small = reduce_latlong(env, reduction_factor(env, n))
        # The mirror level is a conversion: from the input itself, unless
        # that is so large that its plan would outgrow the reduced copy.
        mirror_from = env if env.faces[..., 0].size <= MIRROR_DIRECT else small
    src = _Source(small, n)
    maps, info = [], []
    for lv in range(levels):
        n = max(size >> lv, 1)
        param = params[lv]
        key = "roughness" if lobe in ("ggx", "charlie") else "specular_power"
        desc = {key: param}
        shape = cube.shape(n) if proj == cube else proj.shape(_matched_size(proj, n))
        with progress.span(lv / levels, (lv + 1) / levels):
            level = _level(mirror_from, src, proj, shape, lobe, param, lv, method, samples)
        if gain != 1.0 or not np.all(np.isfinite(level.faces)):
            faces = np.clip(level.faces.astype(np.float64) / gain, lo, hi)
            level = dataclasses.replace(level, faces=faces.astype(np.float32))
        maps.append(level)
        info.append({"level": lv, "size": proj.size_of(shape), **desc})
        progress.report((lv + 1) / levels)
    return maps, info


def _param(lobe, lv, levels, rough, gloss_scale, gloss_bias) -> float:
    """Level ``lv``'s roughness (ggx, charlie) or cmft specular power."""
    if lobe in ("ggx", "charlie"):
        return rough[lv]
    return cmft_power(lobe, lv, levels, gloss_scale, gloss_bias)


def _source_size(env: EnvMap, size: int, tables: list[np.ndarray]) -> int:
    """Face size of the source cube, a ``size · 2^j``: the input's own
    resolution (the ``size · 2^j`` nearest, in ratio, to the cube face with as
    many texels as the input; never below ``size``), so that the centroids
    of every reduction come from texels finer than it; for an input finer
    than :data:`SOURCE_CAP`, the largest ``size · 2^j`` up to that, or the
    smallest whose reductions hold the fine texels the narrowest lobe asks
    for (:func:`lightprobe.lighting.convolve.fine_size`) if that is finer."""
    f_n, h, w = env.shape
    texels = (
        f_n * h * w if not env.projection.has_boundary else np.count_nonzero(env.solid_angles())
    )
    top = own_face(texels, size)
    if top <= SOURCE_CAP:
        return top
    options = [size << j for j in range(int(np.log2(top // size)) + 1)]
    return max(
        [size]
        + [s for s in options if s <= SOURCE_CAP]
        + [cv.fine_size(t, options) for t in tables]
    )


def _matched_size(proj, n: int) -> int:
    """The size of ``proj`` with about as many texels as a cube of ``n``² faces."""
    cube = get_projection("cube")
    return EnvMap(np.zeros((6, n, n, 1), np.float32), cube).matched_size(proj)


class _Source:
    """The input at the source cube's resolution ``n``, made as a method first
    asks for it: ``bins`` (``direct``: the texels of ``small`` placed in an
    ``n``² cube, :func:`lightprobe.lighting.convolve.source_bins`; no
    conversion) or ``cube`` (``fis``: ``small`` resampled to one)."""

    def __init__(self, small: EnvMap, n: int):
        self.small, self.n = small, n

    @functools.cached_property
    def cube(self) -> EnvMap:
        src = self.small.to(get_projection("cube"), self.n)
        if not np.all(np.isfinite(src.faces)):
            raise LightprobeError("the map's values overflow float32 when resampled to a cube")
        return src

    @functools.cached_property
    def bins(self) -> cv.SourceBins:
        small = self.small if self.small.faces[..., 0].size <= BIN_DIRECT else self.cube
        return cv.source_bins(small, self.n)


def _level(env, src, proj, shape, lobe, param, lv, method, samples):
    """Prefiltered level ``lv`` of :func:`prefilter` at the texel centres of
    ``proj`` at ``shape`` from ``src`` (a :class:`_Source`)."""
    size = proj.size_of(shape)
    if lv == 0 and (lobe in ("ggx", "charlie") and param == 0):
        return env.to(proj, size)
    inside = proj.solid_angles(shape) > 0
    if method == "direct":
        dirs, _ = proj.directions(shape)
        power = param if lobe in ("phong", "phongbrdf", "blinn", "blinnbrdf") else None
        out = cv.direct(src.bins, lobe_table(lobe, param), dirs, inside, power)
        return EnvMap(out.reshape(*shape, -1), proj)
    if method == "fis":
        # Each level has a quarter of the texels of the one before and a
        # wider lobe: give it twice the samples, for half the cost.
        count = min(samples * 2 ** max(lv - 1, 0), _MAX_SAMPLES)
        return cv.fis(src.cube, lobe_table(lobe, param), proj, shape, count)
    dirs, _ = proj.directions(shape)
    out = np.zeros((*shape, env.channels))
    out[inside] = cv.exact(env, dirs[inside], lobe_table(lobe, param))  # the input itself
    return EnvMap(out.astype(np.float32), proj)


def exact(
    env: EnvMap, normals: np.ndarray, lobe: str, param: float, source_size: int | None = None
) -> np.ndarray:
    """Brute-force ``Σ L K Ω / Σ K Ω`` over every texel of the input ``env`` (or of a
    ``source_size``² cube made from it), float64 ``(N, C)``
    (:func:`lightprobe.lighting.convolve.exact`)."""
    src = env if source_size is None else env.to(get_projection("cube"), source_size)
    return cv.exact(src, normals, lobe_table(lobe, param))


__all__ = [
    "LOBES",
    "SCHEDULES",
    "cmft_power",
    "exact",
    "lobe_table",
    "prefilter",
    "roughness_schedule",
]

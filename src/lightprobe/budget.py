"""Peak memory of the commands that allocate by a size the user gives.

Each estimate is from above, so that a refusal comes before any allocation
(:func:`lightprobe.io.images.check_memory` compares it with the limit).
"""

from __future__ import annotations

import math


def prefilter_bytes(src_shape: tuple[int, int, int], size: int, channels: int = 3) -> int:
    """Peak bytes of prefiltering a ``src_shape`` ``(F, H, W)`` map (held
    already) to a chain of cube levels, level 0 ``size``-square faces.

    From above, the phases added up: the banded pass and reduction of a
    lat-long (bands of 2^23 values in float64, twice, and the reduced copy,
    :mod:`lightprobe.lighting.source`); the plan to the source cube of ``n``²
    faces (:func:`plan_build_bytes`; ``n`` the input's resolution up to
    512, :func:`lightprobe.lighting.prefilter._source_size`), that cube, its
    bins (``C + 5`` float64 a texel, 4/3 for the reductions) and the direct
    sum's float32 copy of the finest (32 bytes a texel); the mirror level's
    plan (from the input up to 2^23 texels, else from the reduced copy) and
    the chain (4/3 of level 0).  A lobe narrower than a 512²
    cube's texels asks for a finer source than this counts.
    """
    from .lighting.prefilter import MIRROR_DIRECT, SOURCE_CAP
    from .lighting.source import _BAND_VALUES, block_factor, own_face

    f, h, w = src_shape
    texels = f * h * w
    n = min(own_face(texels, size), max(size, SOURCE_CAP))
    k = block_factor(h, w, n) if f == 1 and w == 2 * h else 1
    reduced = (1, h // k, w // k) if k > 1 else src_shape
    band = 2 * 8 * _BAND_VALUES if k > 1 else 0
    small = (texels // (k * k)) * channels * 4 if k > 1 else 0
    cube = 6 * n * n
    source = plan_build_bytes(reduced, (6, n, n)) + cube * (
        channels * 4 + (channels + 5) * 8 * 4 // 3 + 32
    )
    mirror = plan_build_bytes(src_shape if texels <= MIRROR_DIRECT else reduced, (6, size, size))
    chain = 4 * 6 * size * size * channels * 4 // 3
    return band + small + source + mirror + chain


def convert_bytes(
    src_shape: tuple[int, int, int] | None,
    dst_shape: tuple[int, int, int],
    channels: int = 3,
    plan: int | None = None,
) -> int:
    """Peak bytes of making a ``dst_shape`` map and writing it: three copies
    of its pixels, and the conversion's working memory from ``src_shape``
    (:func:`lightprobe.resample.conversion_bytes`: a whole plan's build, or
    the source's pyramid when the plan is too big to keep and the conversion
    is streamed; ``plan`` where it is known instead, as for a cached plan
    applied with numpy, :func:`lightprobe.sparse.apply_bytes`), or 24 bytes
    a texel for a map generated (``src_shape`` None; generated a band at a
    time)."""
    texels = dst_shape[0] * dst_shape[1] * dst_shape[2]
    if plan is None and src_shape is None:
        plan = 24 * texels
    elif plan is None:
        from .resample import conversion_bytes  # (numba: only when a conversion runs)

        plan = conversion_bytes(src_shape, dst_shape)
    return plan + 3 * texels * channels * 4


def bake_bytes(
    src_shape: tuple[int, int, int],
    size: int,
    skybox_size: int,
    latlong_width: int | None = None,
) -> int:
    """Peak bytes of a bake: the prefilter, then the skybox and the lat-long
    conversions while the chain (4/3 of ``6 size²`` RGB texels) is held."""
    chain = 4 * 6 * size * size * 3 * 4 // 3
    steps = [
        prefilter_bytes(src_shape, size),
        chain + convert_bytes(src_shape, (6, skybox_size, skybox_size)),
    ]
    if latlong_width:
        steps.append(chain + convert_bytes(src_shape, (1, latlong_width // 2, latlong_width)))
    return max(steps)


def lut_bytes(size: int) -> int:
    """Peak bytes of a ``size``-square BRDF table: the float64 ``(A, B)`` table,
    its float32 copy and the RGB image written (16 + 8 + 12 bytes a texel)."""
    return size * size * 36


def render_bytes(width: int, height: int, spp: int = 1) -> int:
    """Peak bytes a render grows by with its image: 64 a sample (measured
    2026-12-19: ~20 a sample going from 1 to 4 spp at 1024x1024), above the
    environment's own (its prefiltered chain)."""
    return 64 * width * height * max(spp, 1)


def plan_build_bytes(src_shape: tuple[int, int, int], dst_shape: tuple[int, int, int]) -> int:
    """Peak memory of building the plan from ``src_shape`` to ``dst_shape``
    ``(F, H, W)``, an estimate from above (bytes).

    ``180 T + 48 N + 24 max(T, N)`` for ``T`` output and ``N`` source texels,
    checked against measured peaks of conversions between every projection
    (bench/README.md, "Estimates in the code"); disc and
    octahedral outputs come nearest it, since their texels' solid angles
    take more temporaries.
    """
    t, n = math.prod(dst_shape), math.prod(src_shape)
    return 180 * t + 48 * n + 24 * max(t, n)

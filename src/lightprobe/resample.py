"""The conversion engine: one resampler for every pair of projections.

An output texel is the average radiance over its solid angle.  We estimate
that integral by supersampling the texel on an ``n_x x n_y`` grid sized to its
footprint in the source, each sample a bilinear tap into a level of a
solid-angle-weighted box pyramid of the source:

    L_out(texel) ≈ (1 / n) Σ_k  bilerp(level_ℓ, p_k)

The footprint comes from the Jacobian of the mapping: the output texel's edge
vectors ``t_x, t_y`` (in the source frame) are written in the source's local
pixel axes ``e_x = ∂d/∂x, e_y = ∂d/∂y`` by least squares, giving the texel's
extent in source pixels along each output axis and its thinnest width.
Level ``ℓ`` is the finest at which the sample spacing stays within one
texel of that level using at most ``KMAX`` samples across the thinnest width
and ``_NMAX`` in all (the anisotropic-filtering recipe of GPUs, *Schilling et
al. 1996, "Texram"*, with a budget large enough that the thin footprints near
a lat-long pole are not blurred across); magnification gives ``n = 1`` at
level 0: a single bilinear tap.

Seams are handled once, by padding: every pyramid level carries a one-texel
border (and, for disc projections, guard texels outside the disc) filled from
where the projection continues, so a bilinear tap never needs to know about
faces, wrap-around or poles.  Texels with no continuation (outside a mirror
ball) have weight 0 and drop out of the bilinear sum.

The plan.  Taps, levels and seam fills are linear, so each output texel is a
weighted sum of level-0 source texels: the plan expands every texel's taps
through the pyramid and the seams into that sum (a sparse operator ``W`` of
distinct source texels, float32 weights, :func:`kernels.plan.operator_rows`).
Applying it reads the source directly, with no pyramid built, and its cost is
the number of distinct texels, not of samples: the thin footprints near a
lat-long pole get all the samples they need (``_NMAX``) at level 0.  Most
texels (69 % of a 2k lat-long to a 512 cube) are a single bilinear tap, a 2x2
block of source texels; those are kept as the block's first texel and two
16-bit fractions, 8 bytes instead of 32, and the rest as CSR rows of 16-bit
offsets and 16-bit weights, 4 bytes an entry instead of 8, each row's length
in its first entry instead of a row pointer.

Energy.  The rows of ``W`` sum to 1, so a constant map stays constant, but its
columns, ``c_j = Σ_i Ω_i W_ij``, need not deliver exactly each source texel's
``Ω_j``: that cancels over smooth content (~1e-5 of ∫ L dω) but not for a sun
one texel wide (a few %).  So texels brighter than ``_SPIKE`` times the mean
send their excess through ``W diag(Ω / c)``, the column-normalised operator,
which delivers their energy exactly and keeps it where it was: that is ``W``
applied to ``L + δ`` with ``δ_j = excess_j (Ω_j / c_j - 1)`` on those few
texels.  One factor per channel removes the small remainder, so ∫ L dω of the
result equals the source's; both totals, ``Σ Ω_j L_j`` and ``Σ c_j (L + δ)_j``,
come from one pass over the source before ``W`` is applied.

The plan depends only on the two projections, their sizes and the rotation, so
it is built once and cached, in memory and on disk (:mod:`lightprobe.plancache`).

Streams.  A plan grows with the output and with the source texels each row
reads (:func:`plan_bytes`); one that would not fit the cache (a 16k lat-long
to a 4096 cube: ~3 GB) would be built only to be dropped, after each row's
sort, merge and expansion through the levels.  Such a conversion builds the source's
padded pyramid instead and evaluates each output texel's taps on it, a tile
of output texels at a time (:func:`stream`): the same operator, since the
pyramid holds what a row's expansion sums, for a fraction of the cost and
no rows.  The energy terms that need every row are gathered from each
tile: ``Σ c_j L_j = Σ_i Ω_i (W L)_i`` from its output, and the bright
texels' ``c_j`` from the rows of the few texels that read them, built as
the plan builds them.  Memory is then the source, the output, the pyramid
and one tile, whatever the plan's size.  :func:`tiled` builds and applies
the plan's own rows a tile at a time instead (its exact 16-bit weights, at
the plan's cost).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import plancache, progress, sparse, streamgrids
from .budget import plan_build_bytes
from .errors import LightprobeError
from .kernels import plan as kp
from .kernels import resample as kr
from .kernels import stream as ks
from .kernels import thread_count
from .parallel import threads
from .projections import Projection
from .projections.kinds import CUBE, LATLONG
from .sparse import _NMAX, _SLACK, KMAX, Plan, energy_factors, texel_areas


@dataclass(frozen=True, eq=False)
class SourceLayout:
    """Padded pyramid geometry of one source (projection, shape): no pixels."""

    shapes: tuple[tuple[int, int, int], ...]
    offsets: np.ndarray  # flat start of each padded level
    total: int
    area: np.ndarray  # (total,) solid angle per padded texel, 0 on borders/invalid
    weight: np.ndarray  # (total,) bilinear weight: 1 valid or filled, else 0
    fills: tuple[tuple[np.ndarray, np.ndarray], ...]  # per level: (dst, src) flat
    all_valid: bool  # every padded texel has weight 1 (no disc, every pad filled)


def level_shapes(shape: tuple[int, int, int], levels: int) -> tuple[tuple[int, int, int], ...]:
    """``(F, ceil(H/2^l), ceil(W/2^l))`` for l < levels."""
    f, h, w = shape
    return tuple((f, -(-h // 2**lv), -(-w // 2**lv)) for lv in range(levels))


def max_levels(shape: tuple[int, int, int]) -> int:
    return int(np.ceil(np.log2(max(shape[1], shape[2])))) + 1


def _directions_at(proj: Projection, shape, face, x, y):
    """Directions at continuous level-0 texel indices (extrapolating)."""
    u, v = proj.pixel_to_uv(x, y, shape)
    return proj.from_uv(face, u, v)


#: Sources up to this many texels keep their pyramid geometry cached in memory
#: (12 bytes a texel and 4/3 of the source: 134 MB at 2^23 texels); a bigger
#: one (a 16k lat-long's is 2 GB) is built for its call and freed with it.
CACHED_LAYOUT_TEXELS = 2**24


def source_layout(proj: Projection, shape: tuple[int, int, int], levels: int) -> SourceLayout:
    """The padded pyramid geometry of a source, cached where it is small
    (:data:`CACHED_LAYOUT_TEXELS`)."""
    if shape[0] * shape[1] * shape[2] > CACHED_LAYOUT_TEXELS:
        return _build_layout(proj, shape, levels)
    return _cached_layout(proj, shape, levels)


def _build_layout(proj: Projection, shape: tuple[int, int, int], levels: int) -> SourceLayout:
    """Build the padded pyramid geometry of a source."""
    shapes = level_shapes(shape, levels)
    sizes = [f * (h + 2) * (w + 2) for f, h, w in shapes]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    area = np.zeros(offsets[-1], np.float32)
    weight = np.zeros(offsets[-1], np.float32)
    fills = []
    # Each level's solid angles in float64 from the previous level's, only
    # one level at a time: level 0 is a view of the repeating rows or faces.
    cur = None
    for lv, (f, h, w) in enumerate(shapes):
        if lv == 0:
            cur = broadcast_areas(area_table(proj, shape), shape)
        else:
            cur = _box_sums(cur, h, w)
        blk = area[offsets[lv] : offsets[lv + 1]].reshape(f, h + 2, w + 2)
        blk[:, 1:-1, 1:-1] = cur
        valid = blk > 0
        weight[offsets[lv] : offsets[lv + 1]] = valid.ravel()
        dst, src = _fill_table(proj, shape, lv, (f, h, w), valid)
        dst += offsets[lv]
        src = np.where(src >= 0, src + offsets[lv], -1)
        weight[dst] = src >= 0
        fills.append((dst, src))
    return SourceLayout(
        shapes, offsets, int(offsets[-1]), area, weight, tuple(fills), bool(np.all(weight == 1))
    )


_cached_layout = lru_cache(maxsize=16)(_build_layout)


def _box_sums(prev: np.ndarray, h: int, w: int) -> np.ndarray:
    """Sums of the 2x2 blocks of ``prev (F, H', W')`` float64, ``(F, h, w)``
    (``h = ceil(H' / 2)``; a block past the edge sums what it has)."""
    out = np.zeros((prev.shape[0], h, w))
    for dy in (0, 1):
        for dx in (0, 1):
            part = prev[:, dy::2, dx::2]
            out[:, : part.shape[1], : part.shape[2]] += part
    return out


def _fill_table(proj, shape0, lv, shape, valid):
    """Padded-level flat indices of border/invalid texels and their sources."""
    f, h, w = shape
    target = ~valid
    ff, yy, xx = np.nonzero(target)
    scale = 2.0**lv
    x0 = (xx - 1 + 0.5) * scale - 0.5
    y0 = (yy - 1 + 0.5) * scale - 0.5
    dst = ((ff * (h + 2) + yy) * (w + 2) + xx).astype(np.int64)
    src = np.full(dst.shape, -1, np.int64)
    if proj.extrapolates and dst.size:
        d, _ = _directions_at(proj, shape0, ff, x0, y0)
        ok = np.all(np.isfinite(d), axis=-1) & (np.linalg.norm(d, axis=-1) > 0.5)
        sf, su, sv = proj.to_uv(np.where(ok[:, None], d, [0.0, 0.0, -1.0]))
        sx, sy = proj.uv_to_pixel(su, sv, shape0)
        ix = np.rint((sx + 0.5) / scale - 0.5).astype(np.int64)
        ix = (ix % w if proj.periodic_u else np.clip(ix, 0, w - 1)) + 1
        iy = np.clip(np.rint((sy + 0.5) / scale - 0.5), 0, h - 1).astype(np.int64) + 1
        ok &= valid[sf, iy, ix]
        src = np.where(ok, (sf * (h + 2) + iy) * (w + 2) + ix, -1)
    return dst, src


def _key(m: np.ndarray) -> bytes:
    return np.ascontiguousarray(m, np.float64).tobytes()


def plan(
    src: Projection,
    src_shape: tuple[int, int, int],
    dst: Projection,
    dst_shape: tuple[int, int, int],
    matrix: np.ndarray | None = None,
    kmax: int = KMAX,
) -> Plan:
    """The cached taps of a conversion; ``matrix`` maps output to source directions."""
    m = np.eye(3) if matrix is None else np.asarray(matrix, np.float64)
    return _plan(src, tuple(src_shape), dst, tuple(dst_shape), _key(m), int(kmax))


_RULE_CODE = {"centre": 0, "edge": 1, "corner": 2}


def grid(proj: Projection, shape) -> tuple:
    """The kernel-side description of a projection at a size (see kernels.plan)."""
    f, h, w = (int(v) for v in shape)
    rx, ry = (_RULE_CODE[r] for r in proj.pixel_rule)
    return (proj.kind, np.ascontiguousarray(proj.basis_matrix(), np.float64), rx, ry, f, h, w)


def level_tables(src_shape):
    """Width, height and offset of every level of a padded pyramid of ``src_shape``
    ``(lw, lh, offsets)``: how the kernels' ``tap`` addresses it."""
    shapes = level_shapes(src_shape, max_levels(src_shape))
    sizes = [f * (a + 2) * (b + 2) for f, a, b in shapes]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    lw = np.array([s[2] for s in shapes], np.int64)
    lh = np.array([s[1] for s in shapes], np.int64)
    return lw, lh, offsets


_PLAN_ARRAYS = sparse.PLAN_ARRAYS


@lru_cache(maxsize=8)
def _plan(src, src_shape, dst, dst_shape, mkey, kmax) -> Plan:
    """The plan of :func:`plan`: from the disk cache when an entry there passes
    :func:`_check_plan`, else built (and stored, replacing a damaged entry)."""
    name = sparse.plan_name(src, src_shape, dst, dst_shape, mkey, kmax)
    damaged = None
    try:
        p = sparse.cached_plan(src, src_shape, dst, dst_shape, mkey, kmax)  # arrays checked
        if p is not None:
            _check_bounds(p, src_shape, str(plancache.cache_dir() / name))
            return p
    except plancache.Damaged as e:
        damaged = e
    p = _build_plan(src, src_shape, dst, dst_shape, mkey, kmax)
    for a in _PLAN_ARRAYS:
        # Read-only, as the arrays of a cached plan are: the kernels then
        # see one type either way and are compiled once, not twice.
        getattr(p, a).flags.writeable = False
    try:
        _check_plan(p, src_shape, dst_shape, "the plan just built")
    except plancache.Damaged as e:
        raise RuntimeError(f"{e} (a bug in the plan builder)") from None
    if p.corner.size >= plancache.MIN_TEXELS or damaged is not None:
        arrays = {a: getattr(p, a) for a in _PLAN_ARRAYS}
        plancache.store(name, arrays, {"full": p.full}, damaged)
    return p


def _check_plan(p: Plan, src_shape, dst_shape, what: str) -> None:
    """Check that the kernels can apply plan ``p`` from ``src_shape`` to ``dst_shape``.

    Every array must have the dtype, shape and layout a built plan has, and
    every index of the operator must lie inside ``ent`` and the source
    (:func:`kernels.resample.rows_out_of_bounds`).

    Raises
    ------
    plancache.Damaged
        Naming ``what`` holds the plan and the first problem found.
    """
    sparse.check_arrays(p, src_shape, dst_shape, what)
    _check_bounds(p, src_shape, what)


def _check_bounds(p: Plan, src_shape, what: str) -> None:
    """The index part of :func:`_check_plan`, for arrays already checked."""
    f, h, w = src_shape
    bad = rows_out_of_bounds(p.ent, p.corner, p.tap, w, f * h * w)
    if bad:
        raise plancache.Damaged(f"{what}: {bad} rows index outside the source")


def rows_out_of_bounds(ent, corner, tap, pitch: int, n_src: int) -> int:
    """How many rows of an operator ``(ent, corner, tap)`` would read outside
    ``ent`` or a source of ``n_src`` texels (:func:`kernels.resample.rows_out_of_bounds`)."""
    flags = np.zeros(corner.size, np.uint8)
    threads(kr.rows_out_of_bounds, corner.size, ent, corner, tap, pitch, n_src, flags, grain=4096)
    return int(np.count_nonzero(flags))


def _build_plan(src, src_shape, dst, dst_shape, mkey, kmax) -> Plan:
    """Footprints and sample grids per output texel, then each texel's taps
    expanded through the pyramid and the seams into level-0 source texels."""
    m = np.frombuffer(mkey, np.float64).reshape(3, 3).copy()
    dst_area = np.ascontiguousarray(dst.solid_angles(dst_shape).ravel())
    b = _builder(src, src_shape, dst, dst_shape, m, kmax)
    lev, nx, ny, cnt = _sample_counts(b, 0, dst_area)
    levels = int(lev[cnt > 0].max(initial=0)) + 1
    lay = source_layout(src, src_shape, levels)
    rows = (lev, nx, ny, cnt)
    ent, corner, tap = _tile_operator(b, 0, rows, lay, _redirect(lay))
    src_area = src.solid_angles(src_shape)
    full = all(abs(float(np.sum(a)) - 4 * np.pi) < 1e-6 for a in (src_area, dst_area))
    colw = kr.column_sums(ent, corner, tap, src_shape[2], readonly(dst_area), src_area.size)
    area = _row_areas(src_area).astype(np.float32)
    return Plan(ent, corner, tap, area, colw.astype(np.float32), full)


@dataclass(frozen=True, eq=False)
class _Builder:
    """What building rows of a conversion's operator needs, for any range of output texels."""

    src: tuple  # grid of the source (see :func:`grid`)
    dst: tuple  # grid of the output
    m: np.ndarray  # (3, 3) output to source directions
    kmax: int
    nlev: int  # levels of the source's full pyramid
    lw: np.ndarray  # (nlev,) level widths, heights and flat offsets (:func:`level_tables`)
    lh: np.ndarray
    offsets: np.ndarray
    pitch: int  # source width


def _builder(src, src_shape, dst, dst_shape, m, kmax) -> _Builder:
    lw, lh, offsets = level_tables(src_shape)
    return _Builder(
        grid(src, src_shape), grid(dst, dst_shape), np.ascontiguousarray(m, np.float64),
        int(kmax), max_levels(src_shape), lw, lh, offsets, int(src_shape[2]),
    )  # fmt: skip


def _redirect(lay: SourceLayout) -> np.ndarray:
    """Padded pyramid texel -> the texel it reads (its seam source, -1 for none)."""
    redirect = np.arange(lay.total, dtype=np.int32)
    for dst_i, src_i in lay.fills:
        redirect[dst_i] = src_i
    return redirect


def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a``: what a kernel reads is passed read-only on every
    path (as a cached plan's arrays are), so each kernel compiles one type."""
    v = a.view()
    v.flags.writeable = False
    return v


def _sample_counts(b: _Builder, t0: int, dst_area: np.ndarray):
    """Level, grid and sample count ``(lev, nx, ny, cnt)`` of output texels
    ``t0 : t0 + dst_area.size`` (:func:`kernels.plan.sample_counts`)."""
    n = dst_area.size
    dst_area = readonly(dst_area)
    lev, nx, ny, cnt = (np.zeros(n, np.int32) for _ in range(4))
    threads(
        kp.sample_counts, n, b.src, b.dst, b.m, t0, dst_area, 4, float(b.kmax), float(_NMAX),
        _SLACK, b.nlev, lev, nx, ny, cnt, grain=64,
    )  # fmt: skip
    return lev, nx, ny, cnt


def _tile_operator(b: _Builder, t0: int, rows, lay: SourceLayout, redirect: np.ndarray):
    """The compact operator rows ``(ent, corner, tap)`` of output texels
    ``t0 : t0 + n`` whose :func:`_sample_counts` are ``rows``; a row depends
    on its texel only, so a tile's rows are the whole plan's."""
    lev, nx, ny, cnt = rows
    args = (b.src, b.dst, b.m, t0, lev, nx, ny, b.lw, b.lh, b.offsets, redirect, lay.weight)
    # read-only, as a cached plan's arrays are: the kernels compile one type
    return tuple(readonly(a) for a in _compact(*_operator((*args, lay.area), cnt, lev), b.pitch))


def plan_bytes(src_shape: tuple[int, int, int], dst_shape: tuple[int, int, int]) -> int:
    """Size of the built plan from ``src_shape`` to ``dst_shape`` ``(F, H, W)``,
    an estimate (bytes): what keeping it, in memory and in the cache, costs.

    ``8 T + 16 N`` for ``T`` output and ``N`` source texels: 8 bytes a texel's
    ``corner, tap``, 4 a source texel's column sum and the CSR rows, which
    grow with the source texels a row reads.  Built plans come under it for
    cube and lat-long outputs and over it for disc outputs (bench/README.md,
    "Scale").
    """
    t, n = int(np.prod(dst_shape)), int(np.prod(src_shape))
    return 8 * t + 16 * n


def is_tiled(src_shape: tuple[int, int, int], dst_shape: tuple[int, int, int]) -> bool:
    """Whether :func:`resample` builds this conversion in tiles: when its whole
    plan (:func:`plan_bytes`) would not fit the plan cache
    (:func:`plancache.cache_max`), so it would be built only to be dropped."""
    return plan_bytes(src_shape, dst_shape) > plancache.cache_max()


def conversion_bytes(src_shape: tuple[int, int, int], dst_shape: tuple[int, int, int]) -> int:
    """Working memory of converting ``src_shape`` to ``dst_shape`` beyond the
    source and the output pixels, an estimate from above (bytes).

    The whole plan's build (:func:`plan_build_bytes`), or, streamed
    (:func:`is_tiled`), the source's padded pyramid over 4/3 of its texels:
    RGB values (12 bytes), solid angles and validity (8), marks and the seam
    redirect (5), 34 bytes a source texel with the float64 solid angles of
    its level 1 while they are made; a lat-long's column-halved levels
    (:class:`_Rips`: 0.19 of level 0's texels at most, RGB: under 4
    bytes a source texel); the tile (:data:`STREAM_TILE` texels of
    ``_STREAM_TEXEL`` bytes) and its kept grids (2 bytes an output texel).
    """
    if not is_tiled(src_shape, dst_shape):
        return plan_build_bytes(src_shape, dst_shape)
    t = int(np.prod(dst_shape))
    return 40 * int(np.prod(src_shape)) + 2 * t + STREAM_TILE * _STREAM_TEXEL


def _compact(ptr, idx, w, pitch):
    """The operator ``(ptr, idx, w)`` as a plan keeps it: single-bilinear-tap
    rows as ``corner, tap`` (:func:`kernels.plan.single_taps`), the others as
    CSR rows in ``ent`` (:func:`kernels.plan.encode_rows`), their first texel
    in ``tap`` and ``corner = -1 - k`` for a row whose head is ``ent[k]``."""
    corner = np.empty(ptr.size - 1, np.int64)
    tap = np.zeros(ptr.size - 1, np.uint32)
    threads(kp.single_taps, ptr.size - 1, ptr, idx, w, pitch, corner, tap, grain=4096)
    rows = np.flatnonzero(corner < 0)
    sizes = np.zeros(rows.size + 1, np.int64)
    first = np.zeros(rows.size, np.int64)
    none = np.empty(0, np.uint32)
    threads(kp.encode_rows, rows.size, ptr, idx, w, rows, sizes, none, first, False, grain=1024)
    start = np.cumsum(sizes)
    ent = np.empty(int(start[-1]), np.uint32)
    threads(kp.encode_rows, rows.size, ptr, idx, w, rows, start, ent, first, True, grain=1024)
    tap[rows] = first
    corner[rows] = -1 - start[:-1]
    return ent, corner.astype(np.int32 if ent.size < 2**31 else np.int64), tap


def _row_areas(area: np.ndarray) -> np.ndarray:
    """Texel solid angles ``(F, H, W)`` as the fewest rows that repeat: ``(A, W)``
    with source row ``r`` (of ``F * H``) in row ``r % A`` (``A = H`` when every
    face has the same table, as a cube's), one column when each row is constant
    (a lat-long)."""
    f, h, w = area.shape
    rows = area[0] if np.array_equal(area, np.broadcast_to(area[:1], area.shape)) else area
    rows = rows.reshape(-1, w)
    return rows[:, :1] if np.array_equal(rows, np.broadcast_to(rows[:, :1], rows.shape)) else rows


def span_areas(area: np.ndarray, width: int, t0: int, t1: int) -> np.ndarray:
    """:func:`texel_areas` of the flat texels ``t0 : t1``, float64, from whole
    rows of the table rather than an index a texel (what a tile needs)."""
    r0, r1 = t0 // width, -(-t1 // width)
    rows = area[np.arange(r0, r1) % area.shape[0]]
    rows = np.broadcast_to(rows, (r1 - r0, width)) if rows.shape[1] == 1 else rows
    return np.ascontiguousarray(rows, np.float64).reshape(-1)[t0 - r0 * width : t1 - r0 * width]


#: Entries a group of plan rows may hold before they are packed (32 MB).
_GROUP = 1 << 22
#: Rows looked at together when the plan's rows are grouped.
_ROWS = 1 << 16
#: Room reserved per row: its bilinear taps' 4 texels per sample, times 4 per
#: pyramid level expanded, up to this; bigger rows are asked again.
_ROOM = 1 << 13


def _operator(args, cnt, lev):
    """The plan's rows in one pass: runs of rows into a scratch buffer with room
    for what each row can hold, then packed in order into the operator."""
    n_tex = cnt.size

    def room(t0, t1):  # entries row t can hold: 4 texels per tap, x4 per level
        r = cnt[t0:t1].astype(np.int64) << (2 + 2 * lev[t0:t1].astype(np.int64))
        return np.minimum(r, _ROOM)

    # Room for every row: an upper bound but for the few rows asked again; pages
    # never written are never touched, and the tail is given back at the end.
    cap = sum(int(room(t, t + _ROWS).sum()) for t in range(0, n_tex, _ROWS))
    idx, w = np.empty(cap, np.int32), np.empty(cap, np.float32)
    ptr = np.zeros(n_tex + 1, np.int64)
    used, t0 = 0, 0
    while t0 < n_tex:
        base = t0
        r = room(base, min(n_tex, base + _ROWS))
        cut = max(int(np.searchsorted(np.cumsum(r), _GROUP, side="right")), 1)
        t0 = base + cut
        sel = np.flatnonzero(r[:cut])
        if not sel.size:
            continue
        rows = base + sel
        bound = np.concatenate([[0], np.cumsum(r[sel])])
        tmp_i, tmp_w = np.empty(int(bound[-1]), np.int32), np.empty(int(bound[-1]), np.float32)
        n = np.empty(rows.size, np.int64)
        threads(kp.operator_rows, kp.ROW_CHUNKS, *args, rows, bound, tmp_i, tmp_w, n, grain=1)
        over = np.flatnonzero(n > np.diff(bound))
        slot = np.full(rows.size, -1, np.int64)
        slot[over] = np.arange(over.size)
        bound2 = np.concatenate([[0], np.cumsum(n[over])])
        tmp2_i, tmp2_w = np.empty(int(bound2[-1]), np.int32), np.empty(int(bound2[-1]), np.float32)
        if over.size:
            again = (rows[over], bound2, tmp2_i, tmp2_w, np.empty_like(n[over]))
            threads(kp.operator_rows, kp.ROW_CHUNKS, *args, *again, grain=1)
        start = used + np.concatenate([[0], np.cumsum(n)[:-1]])
        used += int(n.sum())
        if used > idx.size:  # rows asked again outgrew their room
            idx.resize(used + idx.size // 2, refcheck=False)
            w.resize(idx.size, refcheck=False)
        packed = (bound, tmp_i, tmp_w, slot, bound2, tmp2_i, tmp2_w, idx, w, start)
        threads(kp.gather_rows, n.size, n, *packed, grain=1024)
        ptr[rows + 1] = n
        progress.report(t0 / n_tex)
    idx.resize(used, refcheck=False)
    w.resize(used, refcheck=False)
    np.cumsum(ptr, out=ptr)
    return ptr, idx, w


def resample(
    data: np.ndarray,
    src: Projection,
    dst: Projection,
    dst_shape: tuple[int, int, int],
    matrix: np.ndarray | None = None,
    kmax: int = KMAX,
    preserve_energy: bool = True,
    tile_bytes: int | None = None,
    method: str | None = None,
) -> np.ndarray:
    """Resample ``data (F, H, W, C)`` from ``src`` to ``dst``, float32 ``(F', H', W', C)``.

    ``matrix`` maps an output direction to the source direction it shows.
    With ``preserve_energy`` (and both projections covering the sphere):
    texels brighter than ``_SPIKE`` times the map's mean ``|L|`` carry their
    excess through the column-normalised operator (see the module notes), so
    a sun keeps exactly its energy and stays where it was; the small
    remainder over the rest (~1e-5) is removed by one factor per channel, so
    the total is exact.

    The operator is built whole and cached (:func:`plan`) when it fits the
    plan cache (:func:`plan_bytes` against :func:`plancache.cache_max`);
    otherwise the taps are evaluated on the source's pyramid a tile of output
    texels at a time with no rows built (:func:`stream`): memory is then the
    source, the output and its pyramid, whatever the plan's size.

    ``method`` forces one way: ``"plan"``, ``"stream"``, ``"stream-plan"``
    (streamed with the plan's taps everywhere, no column-halved levels: the
    plan's operator exactly) or ``"tiled"`` (the plan's rows built and
    applied a tile at a time and dropped, :func:`tiled`: the plan's exact
    weights, at the plan's build cost);
    ``tile_bytes`` alone means ``"tiled"``.  A tile takes about
    ``tile_bytes`` (default :data:`TILE_BYTES` tiled, :data:`STREAM_TILE`
    texels streamed).

    Raises
    ------
    LightprobeError
        If ``method`` is not one of those, or ``tile_bytes`` is not positive.
    """
    data = np.ascontiguousarray(data, np.float32)
    src_shape = data.shape[:3]
    c_n = data.shape[3]
    flat = data.reshape(-1, c_n).view()
    flat.flags.writeable = False  # read-only input then shares the kernels' one compiled type
    how = _method(method, tile_bytes, src_shape, dst_shape)
    if how != "plan":
        m = np.eye(3) if matrix is None else np.asarray(matrix, np.float64)
        b = _builder(src, src_shape, dst, dst_shape, m, kmax)
        run = tiled if how == "tiled" else stream
        args = (b, flat, src, src_shape, dst, dst_shape, preserve_energy, tile_bytes)
        out = run(*args, rips=False) if how == "stream-plan" else run(*args)
        return out.reshape(*dst_shape, c_n)
    p = plan(src, src_shape, dst, dst_shape, matrix, kmax)
    spk, delta = np.empty(0, np.int64), np.empty((0, c_n), np.float32)
    scale = np.ones(c_n, np.float32)
    if preserve_energy and p.full:
        sums, top = _source_stats(flat, p.src_area, p.colw, src_shape[2])
        e_in, e_abs, e_w = sums.sum(axis=0)
        spk, excess = _bright(flat, src_shape[2], e_abs, top)
        # A bright texel's excess goes through W diag(Ω / c): exactly its energy.
        c = p.colw[spk].astype(np.float64)
        delta, scale = energy_factors(p.src_area, src_shape[2], spk, excess, c, e_in, e_abs, e_w)
    out = np.empty((p.corner.size, c_n), np.float32)
    operator = (p.ent, p.corner, p.tap, src_shape[2])
    threads(kr.apply_operator, p.corner.size, *operator, flat, scale, out, grain=4096)
    if spk.size:
        threads(kr.apply_spikes, p.corner.size, *operator, spk, delta, scale, out, grain=4096)
    return out.reshape(*dst_shape, c_n)


METHODS = ("plan", "stream", "stream-plan", "tiled")


def _method(method, tile_bytes, src_shape, dst_shape) -> str:
    """The way :func:`resample` converts: ``method`` if given, ``"tiled"`` for
    a ``tile_bytes`` alone, else :func:`is_tiled` says stream or plan."""
    if method is not None and method not in METHODS:
        raise LightprobeError(
            f"method must be one of {', '.join(METHODS)}, got {method!r}", param="method"
        )
    if tile_bytes is not None and not (isinstance(tile_bytes, int | np.integer) and tile_bytes > 0):
        raise LightprobeError(
            f"tile_bytes must be a positive whole number, got {tile_bytes!r}", param="tile_bytes"
        )
    if method is not None:
        return method
    if tile_bytes is not None:
        return "tiled"
    return "stream" if is_tiled(src_shape, dst_shape) else "plan"


def _source_stats(flat, area, colw, width):
    """Per source row: ``Σ Ω L, Σ Ω |L|, Σ c L`` ``(rows, 3, C)`` float64 and
    ``max L`` ``(rows, C)`` float32 (:func:`kernels.resample.source_stats`)."""
    c_n = flat.shape[1]
    n_rows = flat.shape[0] // width
    sums, top = np.empty((n_rows, 3, c_n)), np.empty((n_rows, c_n), np.float32)
    threads(kr.source_stats, n_rows, flat.ravel(), area, colw, width, c_n, sums, top.view(np.int32),
            grain=max(n_rows // (2 * thread_count()), 1))  # fmt: skip
    return sums, top


def _bright(flat, width, e_abs, top):
    """The sorted flat indices of the texels brighter than ``_SPIKE`` times the
    mean ``|L|`` (``e_abs / 4π``) and their excess over it ``(n, C)``."""
    limit = sparse.spike_limit(e_abs)
    rows = np.nonzero(np.any(top > limit, axis=1))[0]
    if not rows.size:
        return np.empty(0, np.int64), np.empty((0, flat.shape[1]), np.float32)
    return kr.spikes(flat, width, rows, limit)


#: Working memory of one tile of a tiled conversion while its rows are built
#: and applied, by default (bytes).
TILE_BYTES = 256 << 20
#: Bytes an output texel of a tile takes while its rows are built: the
#: output-texel term of :func:`plan_build_bytes`.
_TILE_TEXEL = 180


def tiled(
    b: _Builder,
    flat: np.ndarray,
    src: Projection,
    src_shape: tuple[int, int, int],
    dst: Projection,
    dst_shape: tuple[int, int, int],
    preserve_energy: bool = True,
    tile_bytes: int | None = None,
) -> np.ndarray:
    """:func:`resample` with the operator built and applied a tile of output
    texels at a time, never whole: ``(T, C)`` float32 from the read-only
    source texels ``flat (N, C)``.

    Tile ``k`` holds the output texels ``t0 : t1`` (bands of rows of a
    lat-long, parts of faces of a cube); its rows are those of the whole
    plan (:func:`_tile_operator`), so the result is the one-shot plan's, up
    to float32 rounding of the energy factor (~1e-7).  The energy terms that
    need every row are gathered on the way, each exactly as the plan has it:

    * ``Σ c_j L_j`` is ``Σ_i Ω_i (W L)_i`` (``c = Wᵀ Ω``), summed over
      each tile's output;
    * a bright texel's column sum ``c_j`` and the few entries ``W_ij`` that
      read it are kept from each tile (:func:`kernels.resample.spike_entries`);
      once all are in, ``δ_j = excess_j (Ω_j / c_j - 1)`` is known and ``W δ``
      is added from those entries.

    Memory: the source, the output, the source's padded pyramid tables
    (:func:`source_layout`: 12 bytes a texel, 4/3 of the source) and one tile.
    """
    c_n = flat.shape[1]
    width = src_shape[2]
    n_tex = int(np.prod(dst_shape))
    src_rows, dst_rows, energy = _area_rows(src, src_shape, dst, dst_shape, preserve_energy)
    spk, excess, e_in, e_abs = _energy_inputs(flat, src_rows, width, energy)
    lay = source_layout(src, src_shape, b.nlev)
    redirect = _redirect(lay)
    per = max(int(TILE_BYTES if tile_bytes is None else tile_bytes) // _TILE_TEXEL, 1)
    out = np.empty((n_tex, c_n), np.float32)
    ones = np.ones(c_n, np.float32)
    e_w = np.zeros(c_n)
    hits = []  # per tile: output texel, place in spk, weight (float32 and float64)
    for t0 in range(0, n_tex, per):
        t1 = min(n_tex, t0 + per)
        area = span_areas(dst_rows, dst_shape[2], t0, t1)
        with progress.span(t0 / n_tex, t1 / n_tex):
            rows = _sample_counts(b, t0, area)
            ent, corner, tap = _tile_operator(b, t0, rows, lay, redirect)
        del rows
        part = out[t0:t1]
        threads(kr.apply_operator, t1 - t0, ent, corner, tap, width, flat, ones, part, grain=4096)
        if energy:
            e_w += area @ part.astype(np.float64)
        if spk.size:
            hits.append(_spike_hits(ent, corner, tap, width, spk, t0))
    if energy:
        _energy_finish(out, (src_rows, dst_rows, dst_shape[2], width), spk, excess, hits,
                       (e_in, e_abs, e_w), per)  # fmt: skip
    return out


def _area_rows(src, src_shape, dst, dst_shape, preserve_energy):
    """Both maps' solid-angle tables (:func:`area_table`; the source's float32,
    read-only) and whether the energy step applies (``preserve_energy`` and
    both cover the whole sphere)."""
    src_rows = area_table(src, src_shape)
    dst_rows = area_table(dst, dst_shape)
    full = all(
        abs(_table_total(a, shape) - 4 * np.pi) < 1e-6
        for a, shape in ((src_rows, src_shape), (dst_rows, dst_shape))
    )
    src_rows = src_rows.astype(np.float32)
    src_rows.flags.writeable = False
    return src_rows, dst_rows, bool(preserve_energy and full)


def _energy_inputs(flat, src_rows, width, energy):
    """The bright texels and their excess, ``Σ Ω L`` and ``Σ Ω |L|`` of a source
    (float64 ``(C,)``), from one banded pass (:func:`_banded_stats`); none
    without ``energy``."""
    c_n = flat.shape[1]
    spk, excess = np.empty(0, np.int64), np.empty((0, c_n), np.float32)
    e_in = e_abs = np.zeros(c_n)
    if energy:
        sums, top = _banded_stats(flat, src_rows, width)
        e_in, e_abs = sums[:, 0].sum(axis=0), sums[:, 1].sum(axis=0)
        spk, excess = _bright(flat, width, e_abs, top)
    return spk, excess, e_in, e_abs


def _energy_finish(out, tables, spk, excess, hits, totals, per):
    """The energy step of a conversion made a tile at a time, in place on
    ``out (T, C)``: the bright texels' ``c_j`` from the entries ``hits`` that
    read them (output texel, place in ``spk``, float32 and float64 weight, per
    tile), ``δ_j``, the factor per channel, then ``W δ`` added.

    ``tables`` is ``(src_rows, dst_rows, dst_width, src_width)``;
    ``totals`` is ``(Σ Ω L, Σ Ω |L|, Σ Ω_i (W L)_i)``, float64 ``(C,)`` each.
    """
    src_rows, dst_rows, dst_width, width = tables
    e_in, e_abs, e_w = totals
    c = np.empty(0)
    if spk.size:
        t, q, w32, w64 = (np.concatenate(h) for h in zip(*hits, strict=True))
        g = texel_areas(dst_rows, dst_width, t)
        c = np.bincount(q, weights=g * w64, minlength=spk.size)
        c = c.astype(np.float32).astype(np.float64)  # as a plan keeps its column sums
    delta, scale = energy_factors(src_rows, width, spk, excess, c, e_in, e_abs, e_w)
    for t0 in range(0, out.shape[0], per):  # in place, a tile at a time: no temporary copy
        out[t0 : t0 + per] *= scale
    if spk.size:
        np.add.at(out, t, (scale[None, :] * w32[:, None]) * delta[q])


#: Output texels a tile of a streamed conversion holds, by default.
STREAM_TILE = 1 << 20
#: Bytes an output texel of a streamed tile takes: its level, grid and
#: sample count, whether it reads a bright texel, its solid angle, its
#: column halvings and grid there (:class:`kernels.stream.Rips`).
_STREAM_TEXEL = 41
#: Outputs whose streamed texels may read column-halved levels: every
#: sample of a texel is inside the map (no rim to count samples against).
_RIP_OUTPUTS = (CUBE, LATLONG)
#: Rows of a lat-long level kept with columns halved ``a`` times: those within
#: ``asin(RIP_BAND 2^(1 - a))`` of a pole (and 4 more), where footprints are
#: more than ``ASPECT 2^(a - 1)`` times wider than tall (a cube texel's is
#: about ``1 / sin θ`` times, ``ASPECT`` 4: ``sin θ < 2^(-1 - a)``, so the
#: band has 1.6x to spare); beyond that a texel reads fewer halvings
#: (bench/README.md, "Estimates in the code").
RIP_BAND = 0.4


def stream(
    b: _Builder,
    flat: np.ndarray,
    src: Projection,
    src_shape: tuple[int, int, int],
    dst: Projection,
    dst_shape: tuple[int, int, int],
    preserve_energy: bool = True,
    tile_bytes: int | None = None,
    rips: bool = True,
) -> np.ndarray:
    """:func:`resample` with no operator rows at all: each output texel's taps
    evaluated on the source's padded pyramid, a tile of output texels at a
    time, ``(T, C)`` float32 from the read-only source texels ``flat (N, C)``.

    A texel's level and sample grid are the plan's
    (:func:`kernels.plan.sample_counts`), and so are its taps; the pyramid
    holds what the plan's expansion of a tap sums (level ``ℓ`` texels are
    solid-angle box means of their children, pads their seam sources'), so
    the result is the plan's operator applied, in float64 weights where the
    plan keeps 16-bit ones (:func:`kernels.stream.stream_texels`).  No sort,
    merge or expansion: one pass over the samples.

    With ``rips`` (and a lat-long source, a cube or lat-long output), a texel
    whose footprint is more than :data:`kernels.stream.ASPECT` times wider
    in source columns than tall in rows (near the poles) reads a level of
    the pyramid with its columns halved instead (:class:`_Rips`), on a grid
    sized to that level: a few samples where the plan takes up to
    :data:`_NMAX`.  Those texels are then a box-filtered mean of the source
    over the footprint whose box is ``2^a`` texels wide along the rows, not
    the plan's finer sum.  With ``rips`` too, a texel whose footprint is at
    most :data:`kernels.stream.AREA_MAX` texels wide and near aligned with
    the lat-long's axes is one area-weighted tap of level 0 (the exact mean
    of the source's texels over the box of its footprint's moments:
    :func:`kernels.stream.area_axes`), and one whose plan grid is away from
    the poles has its samples placed by its footprint's axes
    (:func:`kernels.stream.affine_ok`); the others are the plan's.  The
    energy step below is the same, so ∫ L dω is still exact.

    The energy step is the plan's, gathered as :func:`tiled` gathers it:
    ``Σ Ω_i (W L)_i`` from each tile's output, and for the few output texels
    whose taps read a bright texel (a mark pyramid of the bright texels says
    which) their operator rows, built as the plan builds them, give the
    bright texels' column sums ``c_j`` and ``W δ``.

    Memory: the source, the output, the padded pyramid (4/3 of the source's
    texels: its values, solid angles, validity and marks, 21 bytes a texel
    for RGB; levels above the finest a tile reads are never written) and one
    tile (``tile_bytes``, default :data:`STREAM_TILE` texels); the seam
    redirect the bright texels' rows need (4 bytes a texel) is made after
    the pyramid's values are dropped.
    """
    c_n = flat.shape[1]
    width = src_shape[2]
    n_tex = int(np.prod(dst_shape))
    src_rows, dst_rows, energy = _area_rows(src, src_shape, dst, dst_shape, preserve_energy)
    spk, excess, e_in, e_abs = _energy_inputs(flat, src_rows, width, energy)
    lay = source_layout(src, src_shape, b.nlev)
    pyr = _Levels(flat, src_shape, lay, spk)
    rip = _Rips(lay, c_n, rips and src.kind == LATLONG and dst.kind in _RIP_OUTPUTS)
    taps = (b.src, b.dst, b.m, b.lw, b.lh, b.offsets)
    per = STREAM_TILE if tile_bytes is None else max(int(tile_bytes) // _STREAM_TEXEL, 1)
    out = np.empty((n_tex, c_n), np.float32)
    e_w = np.zeros(c_n)
    reads = []  # per tile: the first texel and the grids of the span reading bright texels
    kept, damaged, fresh, entry = None, None, None, None
    if rip.tab.shape[0] and n_tex >= plancache.MIN_TEXELS and plancache.cache_dir() is not None:
        entry = streamgrids.name(src, src_shape, dst, dst_shape, _key(b.m), b.kmax, _NMAX, _SLACK,
                                 ks.ASPECT, RIP_BAND, ks.AREA_MAX, ks.AREA_SHEAR,
                                 ks.AFFINE_ROWS, ks.AFFINE_TOL)  # fmt: skip
        # the grids of a conversion as big as a plan worth keeping, kept between calls
        kept, damaged = streamgrids.load(entry, n_tex, b.nlev, rip.tab.shape[1])
        fresh = streamgrids.Grids(n_tex) if kept is None else None
    for t0 in range(0, n_tex, per):
        t1 = min(n_tex, t0 + per)
        area = span_areas(dst_rows, dst_shape[2], t0, t1)
        part = out[t0:t1]
        with progress.span(t0 / n_tex, t1 / n_tex):
            if kept is not None:
                lev, nx, ny, cnt, grids = _kept_counts(kept, t0, t1, rip)
            else:
                lev, nx, ny, cnt, grids = _stream_counts(b, t0, area, rip)
            if fresh is not None:
                fresh.put(t0, lev, nx, ny, cnt, grids)
            halved = _halvings(grids.a)
            pyr.build(int((lev + halved)[cnt > 0].max(initial=0)))
            rip.build(pyr.values, lev, halved)
            hit = np.zeros(t1 - t0, np.uint8)
            threads(ks.stream_texels, ks.CHUNKS, taps, pyr.args(), t0, lev, nx, ny, cnt, part, hit,
                    grids, grain=1)  # fmt: skip
            _plan_taps_where_bright(b, t0, area, taps, pyr, hit, grids, part)
            if energy:
                e_w += area @ part.astype(np.float64)
            read = np.flatnonzero(hit)
            if read.size:
                a, z = int(read[0]), int(read[-1]) + 1
                span = (lev[a:z].copy(), nx[a:z].copy(), ny[a:z].copy(), cnt[a:z])
                if kept is not None or np.any(grids.a[a:z]):  # the plan's grids there
                    span = _sample_counts(b, t0 + a, area[a:z])
                keep = np.where(hit[a:z] > 0, span[3], 0)
                reads.append((t0 + a, (*span[:3], keep)))
            progress.report(1.0)
    if fresh is not None:
        streamgrids.store(entry, fresh, damaged)
        del fresh
    del pyr, rip  # the pyramid's values, before the seam redirect takes their place
    hits = []
    if reads:  # the rows of the texels that read a bright texel, as the plan builds them
        redirect = _redirect(lay)
        with progress.span(1.0, 1.0):
            for r0, rows in reads:
                ent, corner, tap = _tile_operator(b, r0, rows, lay, redirect)
                hits.append(_spike_hits(ent, corner, tap, width, spk, r0))
        del redirect
    if energy:
        if spk.size and not hits:
            hits = [(np.empty(0, np.int64), np.empty(0, np.int64), np.empty(0, np.float32),
                     np.empty(0))]  # fmt: skip
        _energy_finish(out, (src_rows, dst_rows, dst_shape[2], width), spk, excess, hits,
                       (e_in, e_abs, e_w), per)  # fmt: skip
    return out


def _stream_counts(b: _Builder, t0: int, dst_area: np.ndarray, rip: _Rips):
    """:func:`_sample_counts` of output texels ``t0 : t0 + dst_area.size`` and
    their column halvings and grids (:func:`kernels.stream.stream_counts`):
    ``(lev, nx, ny, cnt, kernels.stream.Rips)``."""
    n = dst_area.size
    dst_area = readonly(dst_area)
    lev, nx, ny, cnt = (np.zeros(n, np.int32) for _ in range(4))
    grids = rip.grids(n)
    args = (4, float(b.kmax), float(_NMAX), _SLACK, b.nlev)
    threads(ks.stream_counts, n, b.src, b.dst, b.m, t0, dst_area, args, lev, nx, ny, cnt, grids,
            grain=64)  # fmt: skip
    return lev, nx, ny, cnt, grids


def _plan_taps_where_bright(b, t0, area, taps, pyr, hit, grids, part):
    """Texels of a tile that read column-halved levels and may read a bright
    texel (``hit``) evaluated again with the plan's taps, in place in ``part``.

    The energy step delivers a bright texel's energy through the column sums
    ``c_j`` of the plan's rows of the texels that read it; with every such
    texel on the plan's taps, those are the streamed operator's own, so
    ∫ L dω stays exact and the sun where the plan puts it.
    """
    redo = np.flatnonzero(hit & (grids.a > 0))
    if not redo.size:
        return
    a, z = int(redo[0]), int(redo[-1]) + 1
    lev, nx, ny, cnt = _sample_counts(b, t0 + a, area[a:z])
    halve = np.where(hit[a:z] > 0, 0, grids.a[a:z]).astype(np.uint8)
    sub = ks.Rips(grids.values, grids.tab, halve, grids.kx[a:z].copy(), grids.ky[a:z].copy())
    again = np.zeros(z - a, np.uint8)
    threads(ks.stream_texels, ks.CHUNKS, taps, pyr.args(), t0 + a, lev, nx, ny, cnt, part[a:z],
            again, sub, grain=1)  # fmt: skip
    hit[a:z] = again
    grids.a[a:z] = halve


def _halvings(a: np.ndarray) -> np.ndarray:
    """The column halvings of texels whose ``Rips.a`` is ``a``: 0 for one area-weighted
    tap (:data:`kernels.stream.AREA`, level 0) and for samples placed by the
    footprint's axes (:data:`kernels.stream.AFFINE`, the plan's level)."""
    return np.where((a == ks.AREA) | (a == ks.AFFINE), 0, a)


def _kept_counts(kept: dict, t0: int, t1: int, rip: _Rips):
    """:func:`_stream_counts` of texels ``t0 : t1`` from grids kept between calls
    (:mod:`lightprobe.streamgrids`); ``nx, ny`` are 1 where a texel reads
    column-halved levels or is placed otherwise (its plan grid is not kept)."""
    lev, nx, ny, cnt, a, kx, ky = streamgrids.decode(kept, t0, t1)
    return lev, nx, ny, cnt, ks.Rips(rip.values, rip.tab, a, kx, ky)


class _Rips:
    """The levels of a lat-long source's pyramid with their columns halved
    (:class:`kernels.stream.Rips`), for the rows near the poles
    (:data:`RIP_BAND`), built as tiles need them; none where not ``enabled``
    (or not a one-face map whose texels are all valid)."""

    def __init__(self, lay: SourceLayout, c_n: int, enabled: bool):
        self.lay = lay
        levels = len(lay.shapes)
        tabs = []
        total = 0
        if enabled and lay.shapes[0][0] == 1 and lay.all_valid:
            for _, hl, wl in lay.shapes:
                row, wr, nb = [(-1, 0, 0, 0)], wl, hl
                while wr % 2 == 0 and wr >= 8:
                    wr //= 2
                    band = min(1.0, RIP_BAND * 2.0 ** (1 - len(row)))  # a = len(row)
                    nb = min(nb, int(np.ceil(hl * np.arcsin(band) / np.pi)) + 4)
                    nb = hl if 2 * nb >= hl else nb
                    row.append((total, nb, hl, wr))
                    total += (hl if nb == hl else 2 * nb) * wr
                tabs.append(row)
        n_a = max((len(r) for r in tabs), default=0)
        self.tab = np.full((len(tabs), n_a, 4), -1, np.int64)
        for lv, row in enumerate(tabs):
            self.tab[lv, : len(row)] = row
        # Pages of levels never built are never touched: they cost nothing.
        self.values = np.empty((total, c_n), np.float32)
        self.built = np.zeros(levels, np.int64)  # halvings built at each level
        self.none = np.zeros(0, np.int32)

    def grids(self, n: int) -> ks.Rips:
        """Empty per-texel halvings and grids for a tile of ``n`` texels."""
        return ks.Rips(self.values, self.tab, np.zeros(n, np.uint8), np.zeros(n, np.int32),
                       np.zeros(n, np.int32))  # fmt: skip

    def build(self, pyramid: np.ndarray, lev: np.ndarray, a: np.ndarray) -> None:
        """The halvings texels at levels ``lev`` read (``a``: :func:`_halvings`
        of their grids), from ``pyramid``'s values (built up to those levels)."""
        sel = np.flatnonzero(a)
        if not sel.size:
            return
        need = np.zeros(self.built.size, np.int64)
        np.maximum.at(need, lev[sel], a[sel].astype(np.int64))
        lay = self.lay
        for lv in np.flatnonzero(need > self.built):
            _, hl, wl = lay.shapes[lv]
            for k in range(int(self.built[lv]) + 1, int(need[lv]) + 1):
                if k == 1:
                    prev = pyramid
                    prev_tab = (int(lay.offsets[lv]) + wl + 3, hl, hl, wl + 2)
                else:
                    prev, prev_tab = self.values, tuple(int(v) for v in self.tab[lv, k - 1])
                tab = tuple(int(v) for v in self.tab[lv, k])
                rows = hl if tab[1] == hl else 2 * tab[1]
                threads(ks.rip_halve, rows, prev, prev_tab, self.values, tab, grain=16)
            self.built[lv] = need[lv]


class _Levels:
    """The padded pyramid of a source (:func:`build_pyramid`'s), built up to the
    levels asked for, and a pyramid of marks of its bright texels ``spk``
    (empty when there are none): a texel is marked when it is bright, the
    pad of one, or has a marked child."""

    def __init__(self, flat, src_shape, lay: SourceLayout, spk):
        f, h, w = src_shape
        self.lay = lay
        # Pages of levels never built are never touched: they cost nothing.
        self.values = _pyramid_base(flat.reshape(f, h, w, -1), lay, None)
        self.mark = np.zeros(lay.total if spk.size else 0, np.uint8)
        if spk.size:
            face, y, x = spk // (h * w), (spk // w) % h, spk % w
            self.mark[int(lay.offsets[0]) + (face * (h + 2) + y + 1) * (w + 2) + x + 1] = 1
            self._fill_marks(0)
        self.built = 0

    def _fill_marks(self, lv):
        dst, src = self.lay.fills[lv]
        self.mark[dst] = np.where(src >= 0, self.mark[np.maximum(src, 0)], 0)

    def build(self, top: int) -> None:
        """Levels up to ``top`` (those not built yet)."""
        lay = self.lay
        for lv in range(self.built + 1, top + 1):
            offs = _pyramid_level(self.values, lay, lv)
            if self.mark.size:
                f, dh, _ = lay.shapes[lv]
                threads(ks.mark_downsample, f * dh, self.mark, lay.area, *offs, grain=16)
                self._fill_marks(lv)
        self.built = max(self.built, top)

    def args(self) -> tuple:
        """``(values, weight, all_valid, mark)`` for :func:`kernels.stream.stream_texels`."""
        return self.values, self.lay.weight, self.lay.all_valid, self.mark


def _spike_hits(ent, corner, tap, pitch, spk, t0):
    """The entries of a tile's operator that read bright texels ``spk``: output
    texel (from ``t0``), place in ``spk``, float32 and float64 weights."""
    n = corner.size
    count = np.zeros(n, np.int64)
    threads(kr.spike_counts, n, ent, corner, tap, pitch, spk, count, grain=4096)
    start = np.concatenate([[0], np.cumsum(count)[:-1]]) if n else count
    k = int(count.sum())
    which, w32, w64 = np.empty(k, np.int64), np.empty(k, np.float32), np.empty(k)
    if k:
        out = (start, which, w32, w64)
        threads(kr.spike_entries, n, ent, corner, tap, pitch, spk, *out, grain=4096)
    return t0 + np.repeat(np.arange(n, dtype=np.int64), count), which, w32, w64


def _banded_stats(flat, area, width):
    """:func:`_source_stats` without an operator (``c = 0``), a band of source
    rows at a time so that no array of the source's size is made."""
    n_rows = flat.shape[0] // width
    band = max(1, (1 << 22) // width)
    zeros = np.zeros(band * width, np.float32)
    zeros.flags.writeable = False
    parts = []
    for r0 in range(0, n_rows, band):
        r1 = min(n_rows, r0 + band)
        rows = area[np.arange(r0, r1) % area.shape[0]]
        rows.flags.writeable = False
        parts.append(_source_stats(flat[r0 * width : r1 * width], rows, zeros, width))
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


#: Texels a band of :func:`bands` holds at most (a row at least).
BAND_TEXELS = 1 << 17


def bands(shape: tuple[int, int, int], texels: int | None = None):
    """``(face, y0, y1)``: the rows of a map ``shape`` ``(F, H, W)`` in bands of
    about ``texels`` (default :data:`BAND_TEXELS`) texels, at least one row,
    face by face, top to bottom."""
    f, h, w = shape
    step = max(1, (BAND_TEXELS if texels is None else texels) // max(w, 1))
    for face in range(f):
        for y0 in range(0, h, step):
            yield face, y0, min(h, y0 + step)


def shrink(data: np.ndarray, proj: Projection, factor: int) -> np.ndarray:
    """``data (F, H, W, C)`` averaged over blocks of ``factor x factor`` texels,
    weighted by solid angle, float32 ``(F, H / factor, W / factor, C)``.

    The solid-angle box of the pyramid, ``L' = Σ Ω L / Σ Ω`` over a block, in
    one step and a band of rows at a time: beyond the source and the result
    it holds one band (:data:`BAND_TEXELS` source texels, in float64).  The
    block's solid angle is its texels' sum, so ``∫ L dω`` is kept to float
    rounding.  A cheap bounded reduction of a big map before a conversion
    or a lighting pass whose output is far smaller (a 16k lat-long, 1.6 GB,
    to the 2k a 256 cube needs: ``shrink(faces, LatLong(), 8)``).

    Raises
    ------
    LightprobeError
        If ``factor`` is not a whole number that divides ``H`` and ``W``.
    """
    f, h, w, c = data.shape
    k = int(factor) if isinstance(factor, int | np.integer) else 0
    if k < 1 or h % k or w % k:
        raise LightprobeError(
            f"factor must be a whole number dividing the map's {w}x{h} texels, got {factor!r}",
            param="factor",
        )
    table = area_table(proj, (f, h, w))
    out = np.empty((f, h // k, w // k, c), np.float32)
    step = max(1, BAND_TEXELS // (w * k))  # output rows a band
    for face in range(f):
        for r0 in range(0, h // k, step):
            r1 = min(h // k, r0 + step)
            y = np.arange(r0 * k, r1 * k)
            band = data[face, r0 * k : r1 * k].reshape(r1 - r0, k, w // k, k, c)
            if table.shape[1] == 1:  # a row's texels share its solid angle: weight row sums
                om = texel_areas(table, w, (face * h + y) * w).reshape(r1 - r0, k)
                num = np.einsum("bi,bijc->bjc", om, band.sum(axis=3, dtype=np.float64))
                den = np.broadcast_to(k * om.sum(axis=1)[:, None, None], num.shape)
            else:
                a = texel_areas(table, w, (face * h + y)[:, None] * w + np.arange(w))
                a = a.reshape(r1 - r0, k, w // k, k)
                num = (band * a[..., None]).sum(axis=(1, 3))
                den = a.sum(axis=(1, 3))[..., None]
            ok = den > 0
            out[face, r0:r1] = np.where(ok, num / np.where(ok, den, 1.0), 0.0)
    return out


def area_table(proj: Projection, shape) -> np.ndarray:
    """Texel solid angles of ``shape`` as :func:`_row_areas` gives them, float64,
    without making the whole ``(F, H, W)`` array where rows or faces repeat:
    one column of a lat-long (centred columns), one face of a cube."""
    f, h, w = shape
    if proj.name == "latlong" and f == 1 and proj.pixel_rule[0] == "centre":
        return proj.solid_angles((1, h, 1))[0] * (1.0 / w)
    if proj.name == "cube":
        return proj.solid_angles((1, h, w))[0]
    return _row_areas(proj.solid_angles(shape))


def broadcast_areas(table: np.ndarray, shape) -> np.ndarray:
    """:func:`area_table`'s ``table`` as a read-only ``(F, H, W)`` view."""
    f, h, w = shape
    rows = np.broadcast_to(table, (f, h, table.shape[1])) if table.shape[0] == h else table
    return np.broadcast_to(rows.reshape(f, h, -1), (f, h, w))


def _table_total(table: np.ndarray, shape) -> float:
    """``Σ Ω`` over a map ``shape`` of :func:`_row_areas`'s table."""
    f, h, w = shape
    per_row = w if table.shape[1] == 1 else 1
    return float(np.sum(table)) * per_row * (f * h // table.shape[0])


def sample(data: np.ndarray, src: Projection, d: np.ndarray) -> np.ndarray:
    """Seam-aware bilinear lookup of ``data (F, H, W, C)`` at directions ``d (..., 3)``."""
    data = np.ascontiguousarray(data, np.float32)
    d = np.asarray(d, np.float64)
    flat = d.reshape(-1, 3)
    n = len(flat)
    base, stride = np.empty(n, np.int64), np.empty(n, np.int32)
    fx, fy = np.empty(n, np.float32), np.empty(n, np.float32)
    lw, lh, offsets = level_tables(data.shape[:3])
    g, flat = grid(src, data.shape[:3]), np.ascontiguousarray(flat)
    threads(kp.point_taps, n, g, lw, lh, offsets, flat, base, stride, fx, fy, grain=4096)
    values = build_pyramid(data, src, 1)
    lay = source_layout(src, data.shape[:3], 1)
    out = np.empty((len(flat), data.shape[3]), np.float32)
    starts = np.arange(len(flat) + 1, dtype=np.int64)
    threads(kr.apply_plan, n, values, lay.weight, starts, base, stride, fx, fy, out, grain=4096)
    return out.reshape(*d.shape[:-1], data.shape[3])


def fill_seams(values: np.ndarray, dst: np.ndarray, src: np.ndarray) -> None:
    """A pyramid level's seam and guard texels: ``values[dst] = values[src]``."""
    threads(kr.fill, dst.size, values, dst, src, grain=4096)


def build_pyramid(
    data: np.ndarray, proj: Projection, levels: int, limit: np.ndarray | None = None
) -> np.ndarray:
    """Padded, seam-filled, solid-angle-weighted pyramid of ``data`` (flat),
    clipped per channel at ``limit`` when given."""
    lay = source_layout(proj, data.shape[:3], levels)
    values = _pyramid_base(data, lay, limit)
    for lv in range(1, levels):
        _pyramid_level(values, lay, lv)
    return values


def _pyramid_base(data: np.ndarray, lay: SourceLayout, limit: np.ndarray | None) -> np.ndarray:
    """The pyramid's values ``(lay.total, C)`` with level 0 of ``data (F, H, W, C)``
    scattered in (clipped at ``limit``) and its seams filled; the levels above
    are left unwritten."""
    values = np.empty((lay.total, data.shape[3]), np.float32)
    f, h, w = lay.shapes[0]
    limit = np.full(data.shape[3], np.inf, np.float32) if limit is None else limit
    threads(kr.scatter_level0, f * h, readonly(data), limit, values, int(lay.offsets[0]), h, w,
            grain=16)  # fmt: skip
    fill_seams(values, *lay.fills[0])
    return values


def _pyramid_level(values: np.ndarray, lay: SourceLayout, lv: int) -> tuple:
    """Level ``lv`` of ``values`` as the solid-angle box of level ``lv - 1``, seams
    filled; returns the ``(src_off, src_h, src_w, dst_off, dst_h, dst_w)`` it used."""
    (f, sh, sw), (_, dh, dw) = lay.shapes[lv - 1], lay.shapes[lv]
    offs = int(lay.offsets[lv - 1]), sh, sw, int(lay.offsets[lv]), dh, dw
    threads(kr.downsample, f * dh, values, lay.area, *offs, grain=16)
    fill_seams(values, *lay.fills[lv])
    return offs

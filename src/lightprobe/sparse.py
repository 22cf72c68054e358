"""A conversion's plan as numpy arrays: its identity, its checks, and its product.

A plan (:mod:`lightprobe.resample`) is a sparse operator ``W`` over the
source's level-0 texels, kept compact: a single bilinear tap as its block's
first texel and two 16-bit fractions, every other row as a CSR row of 16-bit
offsets and 16-bit weights with its length in its head
(:class:`Plan`).  Applying one found in the plan cache needs nothing
compiled: this module decodes the compact rows into gather indices and
float32 weights with whole-array numpy operations, checks every index
against the source as it goes (the same rows refused as
:func:`lightprobe.kernels.resample.rows_out_of_bounds` refuses), and applies
``W`` as gathers, products and one segmented sum (:func:`numpy.add.reduceat`),
with the plan's energy step (:func:`apply`).  A warm conversion then never
imports numba: its import and its first kernel load cost more than the
product itself for maps up to a few million texels (bench/README.md, "Whole
process"), and :func:`worth_it` decides, from the plan's size, when the
compiled kernel wins even with that fixed cost paid.

The module also holds what both ways share: what a plan's cache entry is
named by (:func:`plan_name` and the sampling constants that go in it), the
arrays' structural check (:func:`check_arrays`) and the energy step's
arithmetic (:func:`energy_scale`, :func:`spike_delta`).

The product.  Row ``t`` of ``W`` is ``Σ_k q_k L_k / Σ_k q_k`` for a CSR row of
integer weights ``q_k``, and ``(1-gx)(1-gy) L_00 + gx(1-gy) L_10 +
(1-gx) gy L_01 + gx gy L_11`` for a single tap of fractions ``gx, gy``.  As
in the kernel, a CSR row sums ``q_k L_k`` in float32 and multiplies by
``1 / Σ q`` (float32), and a single tap's weights are the kernel's float32
products; only the order of the float32 additions differs, so the result
is the kernel's to float32 rounding (a few units in the last place; more
for rows of thousands of entries, whose float32 sums neither way is exact).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from . import plancache

#: Most samples along the short axis of an output texel's footprint before a
#: coarser pyramid level is used.
KMAX = 8
#: Most samples per output texel; long thin footprints (a lat-long pole seen
#: from a cube face) get up to this many along their long axis.  Samples cost
#: only plan time: the plan keeps each texel's distinct source texels.
_NMAX = 65536
#: A footprint up to ``1 + _SLACK`` texels long still takes one bilinear tap
#: per axis: the tap's tent spans two texels, so nothing is skipped.
_SLACK = 0.25
#: Texels above this multiple of the mean |L| are resampled energy-exactly.
_SPIKE = 16.0
#: A channel whose ∫ L dω is below this fraction of ∫ |L| dω (signed data that
#: cancels) has no meaningful energy ratio and is not rescaled.
_CANCEL = 1e-3

#: Fixed-point unit of a single-tap row's fractions and of a CSR entry's weight
#: (the kernels' ``FRAC_ONE``).
FRAC_ONE = 65535
#: Head codes from here up mark a row with rebase entries (the kernels' ``PLAIN``).
PLAIN = 0x8000


@dataclass(frozen=True, eq=False)
class Plan:
    """A conversion as a sparse operator ``W`` over level-0 source texels.

    Output texel ``t`` is one bilinear tap where ``corner[t] >= 0`` (most
    texels): the 2x2 block at flat source index ``corner[t]`` (row pitch the
    source width) with fractions ``tap[t]``, 8 bytes instead of 32.  Otherwise
    it is the CSR row whose head is ``ent[-1 - corner[t]]``: flat
    ``(f * H + y) * W + x`` source texels, sorted, from the row's first
    texel ``tap[t]`` on as 16-bit offsets, and 16-bit weights, 4 bytes an
    entry instead of 8, with the row's length in its head (see
    :func:`kernels.resample.apply_operator`).
    """

    ent: np.ndarray  # (E,) uint32 CSR rows: heads and offset | weight << 16
    corner: np.ndarray  # (T,) int32 a single tap's first source texel, or -1 - its row's head
    tap: np.ndarray  # (T,) uint32 fractions gx | gy << 16, or a CSR row's first texel
    src_area: np.ndarray  # (A, 1 or W) float32 Ω of source row r in src_area[r % A]
    colw: np.ndarray  # (N,) float32 c_j = Σ_i Ω_i W_ij: the energy W delivers of texel j
    full: bool  # both projections cover the whole sphere (solid angles sum to 4π)


PLAN_ARRAYS = ("ent", "corner", "tap", "src_area", "colw")


def matrix_key(m: np.ndarray | None) -> bytes:
    """The bytes a rotation ``m (3, 3)`` (identity for None) is keyed by."""
    m = np.eye(3) if m is None else m
    return np.ascontiguousarray(m, np.float64).tobytes()


def plan_name(src, src_shape, dst, dst_shape, mkey: bytes, kmax: int) -> str:
    """The plan cache's name for the plan of a conversion (:func:`plancache.key`
    of everything the plan depends on)."""
    return plancache.key(src, tuple(src_shape), dst, tuple(dst_shape), mkey, int(kmax),
                         _NMAX, _SLACK)  # fmt: skip


def check_arrays(p: Plan, src_shape, dst_shape, what: str) -> None:
    """Check that plan ``p``'s arrays have the dtype, shape and layout a built
    plan has for ``src_shape`` to ``dst_shape`` (not yet its indices).

    Raises
    ------
    plancache.Damaged
        Naming ``what`` holds the plan and the first problem found.
    """
    f, h, w = src_shape
    n_src, n_dst = f * h * w, int(np.prod(dst_shape))
    idx = np.int32 if p.ent.size < 2**31 else np.int64
    want = {
        "ent": (np.uint32, (p.ent.size,)),
        "corner": (idx, (n_dst,)),
        "tap": (np.uint32, (n_dst,)),
        "colw": (np.float32, (n_src,)),
    }
    for a, (dtype, shape) in want.items():
        v = getattr(p, a)
        if v.dtype != dtype or v.shape != shape:
            raise plancache.Damaged(
                f"{what}: {a} is {v.dtype} {v.shape}, expected {np.dtype(dtype)} {shape}"
            )
    area = p.src_area
    rows_ok = area.ndim == 2 and area.shape[0] in (h, f * h) and area.shape[1] in (1, w)
    if area.dtype != np.float32 or not rows_ok:
        raise plancache.Damaged(
            f"{what}: src_area is {area.dtype} {area.shape}, expected float32 rows of {w} or 1"
        )
    if not all(getattr(p, a).flags.c_contiguous for a in PLAN_ARRAYS):
        raise plancache.Damaged(f"{what}: an array is not C-contiguous")
    if not isinstance(p.full, bool):
        raise plancache.Damaged(f"{what}: 'full' is {p.full!r}, expected true or false")


def cached_plan(src, src_shape, dst, dst_shape, mkey: bytes, kmax: int) -> Plan | None:
    """The plan of a conversion from the plan cache, its arrays checked
    (:func:`check_arrays`; its indices are checked as they are decoded), or
    None when there is none.

    Raises
    ------
    plancache.Damaged
        The entry exists but cannot be used.
    """
    name = plan_name(src, src_shape, dst, dst_shape, mkey, kmax)
    ahead = _PREFETCHED.pop(name, None)
    if ahead is not None:
        return ahead.result()
    return _read_plan(name, src_shape, dst_shape)


def _read_plan(name: str, src_shape, dst_shape) -> Plan | None:
    """:func:`cached_plan` of the entry ``name``."""
    cached = plancache.load(name, PLAN_ARRAYS)
    if cached is None:
        return None
    p = Plan(*(cached[a] for a in PLAN_ARRAYS), cached.get("full"))
    check_arrays(p, src_shape, dst_shape, str(plancache.cache_dir() / name))
    return p


#: Plans being read on a thread (:func:`prefetch`): cache name -> future.
_PREFETCHED: dict = {}


def prefetch(src, src_shape, dst, dst_shape, matrix, kmax) -> None:
    """Start reading the cached plan of a conversion the kernels will apply on
    a thread, for :func:`cached_plan` to take: the read and its CRC check
    release the GIL, so they run beside numba's import, which the kernels'
    first use costs (bench/README.md, "Whole process").  Nothing is started
    where the cache holds no such plan, or once the kernels are imported.
    :func:`drop_prefetched` forgets one the kernels did not take (a plan over
    today's cache limit)."""
    if "lightprobe.resample" in sys.modules:  # numba is in: nothing to read beside
        return
    found = _entry(src, tuple(src_shape), dst, tuple(dst_shape), matrix, kmax)
    if found is None or found[0] in _PREFETCHED:
        return
    name = found[0]
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(1, thread_name_prefix="lightprobe-plan")
    _PREFETCHED[name] = pool.submit(_read_plan, name, tuple(src_shape), tuple(dst_shape))
    pool.shutdown(wait=False)


def drop_prefetched() -> None:
    """Forget the plans :func:`prefetch` started that nothing took."""
    _PREFETCHED.clear()


@dataclass(frozen=True, eq=False)
class Rows:
    """A plan's operator decoded for numpy: single taps and CSR rows apart.

    Single tap ``i`` is output texel ``one[i]``: the 2x2 block at source texel
    ``corner[i]`` (and ``+ 1``, ``+ pitch``, ``+ pitch + 1``) with weights
    ``wts[i]``.  CSR row ``r`` is output texel ``many[r]``: the words
    ``heads[r] : heads[r + 1]`` of the plan's ``ent``, each read as source
    texel ``idx`` with integer weight ``q`` (0 for a word that is no texel: a
    long row's length, a rebase), the row being ``Σ q L[idx] · inv[r]``.
    """

    one: np.ndarray  # (S,) int64 output texels of single taps
    corner: np.ndarray  # (S,) int64 their blocks' first source texel
    wts: tuple  # 4 (S,) float32: the weights of the block's texels
    many: np.ndarray  # (R,) int64 output texels of CSR rows
    heads: np.ndarray  # (R,) int64 each row's first word in ent
    idx: np.ndarray  # (E,) int64 the source texel each word reads
    q: np.ndarray  # (E,) float32 its integer weight
    inv: np.ndarray  # (R,) float32 1 / Σ q of each row (1 for an empty row)
    pitch: int  # source row pitch (its width)


def corner_weights(tap: np.ndarray) -> tuple:
    """Weights, four ``(n,)`` float32, of single taps' blocks (corner, right, below,
    below right) from their fixed-point fractions ``tap = gx | gy << 16``,
    computed as the kernels compute them."""
    unit = np.float32(1.0 / FRAC_ONE)
    # (16-bit fractions: as int32, whose conversion to float numpy vectorises)
    gx = np.multiply((tap & 0xFFFF).view(np.int32), unit, dtype=np.float32)
    gy = np.multiply((tap >> 16).view(np.int32), unit, dtype=np.float32)
    hx, hy = np.float32(1.0) - gx, np.float32(1.0) - gy
    return hx * hy, gx * hy, hx * gy, gx * gy


def decode(p: Plan, pitch: int, n_src: int, what: str) -> Rows:
    """Plan ``p``'s operator as :class:`Rows`, every index checked.

    The words of ``ent`` are read as a built plan lays them out: the CSR rows
    one after another in the order of their output texels, each its head
    (the first texel's weight, and the row's length ``n`` in its offset bits,
    or ``0xFFFF`` and ``n`` in the next word), then its ``n`` entries.  So a
    word's row is the number of heads up to it, its texel the row's first
    texel plus its offset (heads: plus 0), its weight its high 16 bits, all
    in whole-array operations; the rare rows with rebase entries (head code
    ``>= PLAIN``) add their rebases' running sum.  A plan whose heads are not
    laid out so, which only a forged or damaged entry can be, is refused.

    A row is refused where :func:`kernels.resample.rows_out_of_bounds` refuses
    it: a single tap whose block leaves the source; a CSR row whose first
    texel or a texel lies outside a source of ``n_src`` texels (row pitch
    ``pitch``), or, without rebase entries, with an entry of weight 0.

    Raises
    ------
    plancache.Damaged
        Naming ``what`` and the problem (how many rows index outside the source).
    """
    ent = p.ent
    n_ent = ent.size
    corner = p.corner.astype(np.int64)
    single = corner >= 0
    one = np.flatnonzero(single)
    many = np.flatnonzero(~single)
    j = corner[one]
    bad_one = int(np.count_nonzero(j + pitch + 1 >= n_src))
    heads = -1 - corner[many]
    base = p.tap[many].astype(np.int64)
    if many.size:
        if heads[0] != 0 or heads[-1] >= n_ent or np.any(np.diff(heads) <= 0):
            raise plancache.Damaged(f"{what}: its rows are not laid out as a plan's")
        word = ent[heads]
        code = (word & 0xFFFF).astype(np.int64)
        long = code == 0xFFFF
        if np.any(long & (heads + 1 >= n_ent)):
            raise plancache.Damaged(f"{what}: a row's length lies outside its words")
        n = np.where(long, ent[np.minimum(heads + 1, n_ent - 1)], code & (PLAIN - 1))
        ends = heads + 1 + long + n.astype(np.int64)
        if np.any(ends[:-1] != heads[1:]) or ends[-1] != n_ent:
            raise plancache.Damaged(f"{what}: its rows are not laid out as a plan's")
        sizes = ends - heads
        q = ent >> 16
        off = ent & 0xFFFF
        off[heads] = 0  # a head's offset bits hold its row's length: it reads the first texel
        lengths = heads[long] + 1
        q[lengths] = off[lengths] = 0  # a long row's length word reads nothing
        zero = q == 0  # entries of weight 0: a rebase, or refused in a plain row
        zero[heads] = False  # a head of weight 0 is an empty row
        zero[lengths] = False
        rb = np.flatnonzero(code >= PLAIN)  # the (few) rows with rebases
        bad_word = zero
        idx = np.repeat(base, sizes)
        idx += off
        if rb.size:  # each rebase adds offset << 16 to its row's base from there on
            lens = sizes[rb]
            first = np.cumsum(lens) - lens  # each such row's first word among theirs
            at = np.repeat(heads[rb] - first, lens) + np.arange(int(lens.sum()))  # their words
            rebase = zero[at]  # a copy: zero is free to change now
            bad_word[at] = False  # a zero weight there is a rebase, not a refusal
            inc = np.where(rebase, off[at].astype(np.int64) << 16, 0)
            run = np.cumsum(inc)
            run -= np.repeat((run - inc)[first], lens)
            idx[at] = np.repeat(base[rb], lens) + np.where(rebase, 0, off[at]) + run
        del zero, off
        bad_word |= idx >= n_src
        bad_rows = base >= n_src
        if np.any(bad_word):
            row = np.repeat(np.arange(many.size), sizes)
            bad_rows |= np.bincount(row[bad_word], minlength=many.size) > 0
        bad_many = int(np.count_nonzero(bad_rows))
        # (q < 2^16: as int32, whose conversion to float numpy vectorises, not uint32's)
        qf = q.view(np.int32).astype(np.float32)
        # Σ q of each row, exact (rows are contiguous, in order, and end at n_ent:
        # checked above); a segmented sum, not a cumulative sum of every word,
        # in int32 where no row can reach 2^31 (numpy's widening casts are slow).
        wide = np.uint64 if sizes.max() >= 1 << 15 else None
        qs = np.add.reduceat(q.view(np.int32), heads, dtype=wide).astype(np.float32)
        del q
        inv = np.float32(1.0) / np.maximum(qs, np.float32(1.0))
    else:
        bad_many, idx, qf = 0, np.empty(0, np.int64), np.empty(0, np.float32)
        inv = np.empty(0, np.float32)
    if bad_one + bad_many:
        raise plancache.Damaged(f"{what}: {bad_one + bad_many} rows index outside the source")
    wts = corner_weights(p.tap[one])
    return Rows(one, j, wts, many, heads, idx, qf, inv, int(pitch))


def apply_rows(rows: Rows, flat: np.ndarray, out: np.ndarray) -> None:
    """``out = W flat`` for the decoded operator ``rows``: ``flat (N, C)``
    float32 source texels, ``out (T, C)`` float32."""
    p = rows.pitch
    j = rows.corner
    wts = rows.wts
    acc = np.take(flat, j, axis=0)
    acc *= wts[0][:, None]
    for i, step in enumerate((1, p, p + 1), 1):
        part = np.take(flat, j + step, axis=0)
        part *= wts[i][:, None]
        acc += part
    out[rows.one] = acc
    del acc, part
    if rows.many.size:
        terms = np.take(flat, rows.idx, axis=0)
        terms *= rows.q[:, None]
        sums = np.add.reduceat(terms, rows.heads, axis=0)
        sums *= rows.inv[:, None]
        out[rows.many] = sums


def spike_rows(rows: Rows, spk: np.ndarray, delta: np.ndarray, out: np.ndarray) -> None:
    """``out += W δ`` where ``δ`` is ``delta (n, C)`` at the sorted source texels
    ``spk`` and 0 elsewhere: only the entries that read one of them, found
    by a table over ``spk``'s range (bright texels are few and near each
    other: a sun)."""
    lo, hi = int(spk[0]), int(spk[-1])
    place = np.full(hi - lo + 1, -1, np.int64)
    place[spk - lo] = np.arange(spk.size)

    def hits(texels):  # (entries, places in spk) of ``texels`` that are bright
        near = np.flatnonzero((texels >= lo) & (texels <= hi))
        at = place[texels[near] - lo]
        keep = at >= 0
        return near[keep], at[keep]

    p = rows.pitch
    for i, step in enumerate((0, 1, p, p + 1)):
        k, at = hits(rows.corner + step)
        if k.size:
            np.add.at(out, rows.one[k], delta[at] * rows.wts[i][k, None])
    k, at = hits(rows.idx)
    if k.size:
        r = np.searchsorted(rows.heads, k, side="right") - 1
        w = rows.q[k] * rows.inv[r]
        np.add.at(out, rows.many[r], delta[at] * w[:, None])


def source_sums(flat: np.ndarray, area: np.ndarray, colw: np.ndarray, width: int):
    """``Σ Ω L``, ``Σ Ω |L|`` and ``Σ c L`` of source texels ``flat (N, C)``,
    float64 ``(C,)`` each, and ``max L`` per channel (float32 ``(C,)``).

    ``area (A, 1 or width)`` holds source row ``r``'s solid angles in row
    ``r % A``; ``colw (N,)`` is what the operator delivers of each texel.
    Float64 sums over bands of rows, so no float64 copy of the whole source
    is made; every reduction runs down the rows of a band seen as
    ``(rows, width * C)`` (numpy reduces an ``(N, 3)`` array's first axis
    many times slower than that).
    """
    c_n = flat.shape[1]
    n_rows = flat.shape[0] // width
    band = max(1, (1 << 17) // width)
    e_in, e_abs, e_w = np.zeros(c_n), np.zeros(c_n), np.zeros(c_n)
    top = np.full(c_n, -np.inf, np.float32)

    def down(x):  # (r, width * C) summed over rows and texels: (C,)
        return x.sum(axis=0).reshape(width, c_n).sum(axis=0)

    for r0 in range(0, n_rows, band):
        r1 = min(n_rows, r0 + band)
        raw = flat[r0 * width : r1 * width].reshape(r1 - r0, width * c_n)
        top = np.maximum(top, raw.max(axis=0).reshape(width, c_n).max(axis=0))
        part = raw.astype(np.float64)
        om = area[np.arange(r0, r1) % area.shape[0]].astype(np.float64)
        if om.shape[1] == 1:
            e_in += (om[:, 0] @ part).reshape(width, c_n).sum(axis=0)
            e_abs += (om[:, 0] @ np.abs(part)).reshape(width, c_n).sum(axis=0)
        else:
            grid = part.reshape(r1 - r0, width, c_n)
            e_in += down((grid * om[:, :, None]).reshape(r1 - r0, -1))
            e_abs += down((np.abs(grid) * om[:, :, None]).reshape(r1 - r0, -1))
        g = colw[r0 * width : r1 * width].astype(np.float64).reshape(r1 - r0, width, 1)
        e_w += down((part.reshape(r1 - r0, width, c_n) * g).reshape(r1 - r0, -1))
    return e_in, e_abs, e_w, top


def spike_limit(e_abs: np.ndarray) -> np.ndarray:
    """Per channel, the radiance above which a texel is bright: ``_SPIKE`` times
    the mean ``|L|`` over the sphere (``e_abs / 4π``), float32."""
    return (_SPIKE * e_abs / (4 * np.pi)).astype(np.float32)


def bright(flat: np.ndarray, limit: np.ndarray):
    """The sorted flat indices of texels where some channel exceeds ``limit``,
    and their excess ``max(L - limit, 0)`` ``(n, C)`` float32."""
    spk = np.unique(np.flatnonzero(flat > limit) // flat.shape[1])
    excess = np.maximum(flat[spk] - limit, np.float32(0.0)).astype(np.float32)
    return spk, excess


def texel_areas(area: np.ndarray, width: int, texels: np.ndarray) -> np.ndarray:
    """Solid angles of flat source ``texels`` from a table of the fewest rows
    that repeat (``(A, W)`` or ``(A, 1)``, row ``r`` in ``area[r % A]``)."""
    col = texels % width if area.shape[1] > 1 else 0
    return area[(texels // width) % area.shape[0], col]


def spike_delta(src_area, width, spk, excess, c):
    """``δ_j = excess_j (Ω_j / c_j - 1)`` of bright texels ``spk`` whose columns
    deliver ``c`` (float64), float32 ``(n, C)``."""
    a = texel_areas(src_area, width, spk).astype(np.float64)
    gain = np.where(c > 0, a / np.where(c > 0, c, 1.0) - 1.0, 0.0)
    return (excess * gain[:, None]).astype(np.float32)


def energy_scale(e_in, e_abs, e_w):
    """The factor per channel that removes what ``W`` leaves over smooth content
    (~1e-5), where the total is positive and not a cancellation (a signed map)."""
    ok = (e_in > _CANCEL * e_abs) & (e_w > 0)
    return np.where(ok, e_in / np.where(ok, e_w, 1.0), 1.0).astype(np.float32)


def energy_factors(src_area, width, spk, excess, c, e_in, e_abs, e_w):
    """The energy step's terms: ``δ`` of the bright texels ``spk``
    (:func:`spike_delta`, ``(n, C)`` float32, ``c`` their column sums) and the
    factor per channel (:func:`energy_scale`) once ``Σ c δ`` is added to
    ``e_w = Σ Ω_i (W L)_i``; ``δ`` is empty where ``spk`` is."""
    if not spk.size:
        return np.empty((0, e_in.size), np.float32), energy_scale(e_in, e_abs, e_w)
    delta = spike_delta(src_area, width, spk, excess, c)
    return delta, energy_scale(e_in, e_abs, e_w + (c[:, None] * delta).sum(axis=0))


def energy_sums(p: Plan, flat: np.ndarray, width: int) -> tuple:
    """What the energy step needs of the source texels ``flat (N, C)`` float32
    (row pitch ``width``) beyond ``W L``: ``Σ Ω L``, ``Σ Ω |L|``, ``Σ c L``
    (:func:`source_sums`), the bright texels and their excess
    (:func:`bright`; an empty index and None where there are none).  It
    reads the source and the plan's areas and column sums only, not its
    rows, so it can run beside the decode and the product (:func:`convert`)."""
    e_in, e_abs, e_w, top = source_sums(flat, p.src_area, p.colw, width)
    limit = spike_limit(e_abs)
    spk, excess = np.empty(0, np.int64), None
    if np.any(top > limit):
        spk, excess = bright(flat, limit)
    return e_in, e_abs, e_w, spk, excess


def apply(p: Plan, rows: Rows, flat: np.ndarray, width: int, preserve_energy: bool,
          sums=None) -> np.ndarray:  # fmt: skip
    """``W L`` of plan ``p`` (decoded as ``rows``) on source texels ``flat (N, C)``
    float32 (row pitch ``width``), with the energy step when
    ``preserve_energy`` and the plan covers the sphere, float32 ``(T, C)``:
    what :func:`lightprobe.resample.resample` computes with its kernels.
    ``sums``, when given, is a callable returning :func:`energy_sums` of
    ``flat`` (a future's ``result``, computed beside this).

    The energy step is the kernels' (see :mod:`lightprobe.resample`): the
    bright texels (above :func:`spike_limit`) send their excess through the
    column-normalised operator, ``δ_j = excess_j (Ω_j / c_j - 1)``, and one
    factor per channel makes ``Σ c (L + δ)`` equal ``Σ Ω L``.
    """
    c_n = flat.shape[1]
    out = np.empty((p.corner.size, c_n), np.float32)
    apply_rows(rows, flat, out)
    if not (preserve_energy and p.full):
        return out
    e_in, e_abs, e_w, spk, excess = sums() if sums else energy_sums(p, flat, width)
    c = p.colw[spk].astype(np.float64)
    delta, scale = energy_factors(p.src_area, width, spk, excess, c, e_in, e_abs, e_w)
    out *= scale
    if spk.size:
        spike_rows(rows, spk, delta * scale, out)
    return out


#: numpy's cost of a product, in the units of :func:`entries_of`, at which it
#: equals numba's fixed cost in a process that has not imported numba yet
#: (its import, its registries and the kernels' loads): above it the kernels
#: win even with that paid (bench/README.md, "Whole process": warm conversions
#: without numba).
NUMPY_ENTRIES = 16_000_000


def entries_of(n_ent: int, n_dst: int, n_src: int) -> int:
    """What numpy's product costs, in words read: each output texel's 4 (a
    single tap's block, the most a texel reads outside a CSR row), each word
    of the CSR rows, and each source texel (the energy step's pass)."""
    return 4 * n_dst + n_ent + n_src


def worth_it(n_ent: int, n_dst: int, n_src: int) -> bool:
    """Whether numpy applies a plan of ``n_ent`` CSR words, ``n_dst`` output and
    ``n_src`` source texels faster than the kernels would in this process:
    never once numba is imported (its fixed cost is then mostly paid), else
    below :data:`NUMPY_ENTRIES`."""
    if "numba" in sys.modules:
        return False
    return entries_of(n_ent, n_dst, n_src) <= NUMPY_ENTRIES


def apply_bytes(n_ent: int, n_dst: int, n_src: int, channels: int = 3) -> int:
    """Peak memory of applying a cached plan with numpy beyond the source and
    the output (bytes), an estimate from above: the plan as loaded (4 bytes
    a word, 8 an output and 4 a source texel), its decoded form and its
    temporaries (44 bytes a word, 72 an output texel) and the gathered
    texels (4 ``channels`` a word or output texel)."""
    per = 4 * channels
    return (48 + per) * n_ent + (80 + per) * n_dst + 4 * n_src


def lookup(src, src_shape, dst, dst_shape, matrix, kmax) -> tuple[str, dict, bytes] | None:
    """The cache name, array shapes (:func:`plancache.shapes`) and matrix key of
    the plan of a conversion when it is in the plan cache and numpy applies it
    faster than the kernels (:func:`worth_it`), else None.  ``matrix`` maps
    output to source directions (identity for None)."""
    found = _entry(src, src_shape, dst, dst_shape, matrix, kmax)
    if found is None:
        return None
    if not worth_it(found[1]["ent"][0], math.prod(dst_shape), math.prod(src_shape)):
        return None
    return found


def _entry(src, src_shape, dst, dst_shape, matrix, kmax) -> tuple[str, dict, bytes] | None:
    """The cache name, array shapes and matrix key of a conversion's plan when
    the plan cache holds one of a plan's arrays, else None."""
    mkey = matrix_key(None if matrix is None else np.asarray(matrix, np.float64))
    name = plan_name(src, src_shape, dst, dst_shape, mkey, kmax)
    if _LAST and _LAST[0][0] == name:
        return name, _LAST[0][3], mkey
    shapes = plancache.shapes(name)
    if shapes is None or set(shapes) != set(PLAN_ARRAYS) or len(shapes["ent"]) != 1:
        return None
    return name, shapes, mkey


#: The last plan this process applied with numpy: (name, plan, rows, shapes).
_LAST: list = []


def convert(
    data: np.ndarray,
    src,
    dst,
    dst_shape: tuple[int, int, int],
    matrix: np.ndarray | None,
    kmax: int,
    preserve_energy: bool,
) -> np.ndarray | None:
    """:func:`lightprobe.resample.resample` of ``data (F, H, W, C)`` with numpy,
    float32 ``(F', H', W', C)``, when the conversion's plan is in the plan
    cache and numpy is the quicker way (:func:`lookup`); else None (the
    caller then resamples with the kernels, which also rebuild and replace a
    damaged entry).

    A plan in the cache is the conversion's operator whichever way
    :func:`lightprobe.resample.resample` would take now: one stored before
    ``$LIGHTPROBE_CACHE_MAX`` was lowered is applied, not streamed.
    """
    src_shape = tuple(data.shape[:3])
    f, h, w = src_shape
    dst_shape = tuple(dst_shape)
    found = lookup(src, src_shape, dst, dst_shape, matrix, kmax)
    if found is None:
        return None
    data = np.ascontiguousarray(data, np.float32)
    flat = data.reshape(-1, data.shape[3])
    name, shapes, mkey = found
    warm = _LAST and _LAST[0][0] == name
    try:
        p = _LAST[0][1] if warm else cached_plan(src, src_shape, dst, dst_shape, mkey, kmax)
    except plancache.Damaged:
        return None
    if p is None:
        return None
    from concurrent.futures import ThreadPoolExecutor

    # The energy step's sums over the source need the plan's areas, not its
    # rows: one thread takes them while this one decodes the rows and applies
    # them (numpy releases the GIL in both; a free core halves that part).
    with ThreadPoolExecutor(1) as pool:
        sums = pool.submit(energy_sums, p, flat, w) if preserve_energy and p.full else None
        if warm:
            rows = _LAST[0][2]
        else:
            try:
                rows = decode(p, w, f * h * w, str(plancache.cache_dir() / name))
            except plancache.Damaged:
                return None
            _LAST[:] = [(name, p, rows, shapes)]
        out = apply(p, rows, flat, w, preserve_energy, sums and sums.result)
    return out.reshape(*dst_shape, data.shape[3])

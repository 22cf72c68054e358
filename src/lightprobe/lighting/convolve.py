"""The three integrators of :mod:`lightprobe.lighting.prefilter`.

Each computes ``L̃(n) = ∫ L K dω / ∫ K dω`` for a lobe ``K(θ)`` symmetric
about ``n``, given tabulated on :data:`THETA`:

- :func:`direct`, the two-scale sum over a reduced cube source
  (:func:`source_bins`);
- :func:`fis`, filtered importance sampling of a pyramid of the source;
- :func:`exact`, the brute-force sum over every texel of a cube, in float64.

Each one's derivation is in its docstring.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ..envmap import EnvMap
from ..errors import LightprobeError
from ..kernels import lobes as klobe
from ..parallel import threads
from ..projections import get_projection
from .source import abs_sum, cube_bins

#: The angles ``θ`` from ``n`` on which lobes are tabulated.
THETA = np.linspace(0.0, np.pi, 1 << 14)
#: ``fis``: texels above this multiple of the mean |L| are integrated exactly, not sampled.
_SPIKE = 16.0
#: ``fis``: added to the level of detail (Křivánek & Colbert use 1; 0.5 measured
#: better against the exact filter at 256 samples).
_LOD_BIAS = 0.5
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
#: ``direct`` drops the lobe where it cannot move any texel's sum by this
#: fraction (:func:`_band`), where that is cheaper than the two scales.
_BAND_TOL = 1e-3
#: ``direct``: a coarse texel's fine children lie within _REACH / its face
#: size (radians) of its centroid (the diagonal is under 2√2 / size), and
#: within _CENTRE_REACH / its size of its geometric centre (half the diagonal).
_REACH = 3.0
_CENTRE_REACH = 1.5
#: ``direct``: a coarse texel in the band costs about this many fine terms
#: (its test and the run of children it starts; measured on the Charlie and
#: Phong levels of a 256² chain).
_NEAR_COST = 4.0
#: ``direct``: a fine texel of a coarse texel the horizon may cross (a lobe heavy
#: against it, Charlie's sheen) is visited again, one at a time, to test it for the
#: horizon's rule: about this many fine terms (measured on Charlie's 0.2 level).
_RIM_COST = 7.0
#: ``direct`` looks for a normal's near texels once per tile of _TILE² normals.
_TILE = 8
#: ``direct`` sums every fine texel for every output texel up to this many terms.
_BRUTE = 5e7
#: ``direct``: the fine texels must integrate the lobe itself to this relative
#: error (:func:`_grid_error`) at each of the _PROBES normals.
_GRID_TOL = 1e-3
_PROBES = np.random.default_rng(12).normal(size=(12, 3))
_PROBES /= np.linalg.norm(_PROBES, axis=1, keepdims=True)


class SourceBins(NamedTuple):
    """Every power-of-two reduction of a cube source (:func:`source_bins`).

    ``sizes`` maps a face size ``n`` to ``(val (6, n, n, C + 1), wd (6, n, n, 4))``
    float64: per texel ``(Σ LΩ..., ΣΩ)`` and ``(Σ w d, Σ w)``; ``lo``, ``hi``
    ``(C,)`` the least and largest radiance per channel; ``energy`` maps ``n``
    to ``(Σ_texels Σ_c |LΩ|, min over texels of Σ_c |LΩ| / Ω)``; ``reach`` the
    largest angle from an input texel's centre to a point of it (inf where
    not known: :func:`_texel_reach`).
    """

    sizes: dict
    lo: np.ndarray
    hi: np.ndarray
    energy: dict
    reach: float = np.inf


def source_bins(src: EnvMap, size: int | None = None) -> SourceBins:
    """Every power-of-two reduction of the texels of ``src`` (any map) placed in a
    ``size``² cube (:func:`lightprobe.lighting.source.cube_bins`; default: a cube
    ``src``'s own size): per cube texel ``(Σ LΩ..., ΣΩ)`` and ``(Σ w d, Σ w)``,
    by face size, and the statistics :func:`direct` needs of them (a
    :class:`SourceBins`)."""
    n = src.size if size is None else size
    # The weights w are relative to the mean |L| (scale-free, so neither a black
    # map nor FLT_MAX texels under- or overflow), plus 1e-6 of it: a texel
    # with no energy sits at its geometric centre, and every weight is
    # positive, so a block's Σ w d (within one face) is never the zero vector.
    val, wd = cube_bins(src, n)
    live = src.solid_angles() > 0
    texels = src.faces[live]
    lo, hi = texels.min(0).astype(np.float64), texels.max(0).astype(np.float64)
    del texels
    out, energy = {}, {}
    while True:
        out[n] = (val, wd)
        e = abs_sum(val[..., :-1])
        held = val[..., -1] > 0  # a texel finer than the input's may hold none
        floor = float(np.min(e[held] / val[..., -1][held])) if held.any() else 0.0
        energy[n] = (float(np.sum(e)), floor)
        if n % 2 or n <= 2:
            break
        n //= 2
        val, wd = _halve(val), _halve(wd)
    return SourceBins(out, lo, hi, energy, _texel_reach(src))


def _texel_reach(src: EnvMap) -> float:
    """The largest angle from a texel's centre to a point of it: a lat-long
    texel's half diagonal at the equator, ``√((π/2H)² + (π/W)²)`` (the
    metric is ``dθ² + sin²θ dφ²``), a cube texel's at the face centre,
    under ``√2 / n``; inf for other maps (no rungs, :func:`_rungs`)."""
    proj = src.projection
    _, h, w = src.shape
    if tuple(proj.pixel_rule) != ("centre", "centre"):
        return np.inf
    if proj.name == "latlong":
        return float(np.hypot(np.pi / (2 * h), np.pi / w))
    if proj.name == "cube":
        return float(np.sqrt(2.0) / h)
    return np.inf


def _halve(a: np.ndarray) -> np.ndarray:
    """Sums of the 2 x 2 blocks of texels of faces ``a (6, n, n, K)``, as
    slices added (a reduction over two axes of a 6-d view is several times
    slower)."""
    rows = a[:, 0::2] + a[:, 1::2]
    return rows[:, :, 0::2] + rows[:, :, 1::2]


def fine_size(table: np.ndarray, sizes: list[int]) -> int:
    """The least of ``sizes`` (cube face sizes) whose texels :func:`direct` can
    sum the lobe ``table`` on: ``_FINE`` x its median angle wide at most, at
    least ``_MIN_FINE``² faces, and integrating the lobe itself to
    ``_GRID_TOL`` (:func:`_grid_error`); the largest if none is."""
    cdf = np.cumsum(_theta_density(table))
    median = float(np.interp(0.5 * cdf[-1], cdf, THETA))
    sizes = sorted(sizes)
    # the largest is the answer whatever its grid error: not computed for it
    return next(
        (
            s
            for s in sizes
            if s >= max(2.0 / (_FINE * median), _MIN_FINE)
            and (s == sizes[-1] or _grid_error(table, s) <= _GRID_TOL)
        ),
        sizes[-1],
    )


def _theta_density(table: np.ndarray) -> np.ndarray:
    """``K(θ) 2π sin θ`` on ``THETA``: the lobe per unit of ``θ``, whose integral
    is ``∫ K dω``."""
    return table * 2 * np.pi * np.sin(THETA)


def _laplacian(table: np.ndarray) -> np.ndarray:
    """The zonal Laplacian ``∇²K = K'' + cot θ K'`` (``2K''`` on the axis), 0 where
    the horizon's kink makes it meaningless."""
    d1 = np.gradient(table, THETA)
    d2 = np.gradient(d1, THETA)
    with np.errstate(divide="ignore", invalid="ignore"):
        lap = d2 + np.where(THETA > 0, d1 / np.tan(THETA), d2)
    lap[THETA >= np.pi / 2 - 3 * THETA[1]] = 0.0
    return lap


#: :func:`_grid_error` bins ``sin(θ/2)`` from its probes into this many cells.
_PROBE_BINS = 1 << 14


@lru_cache(maxsize=8)
def _probe_histogram(n: int) -> np.ndarray:
    """The solid angle of the texels of an ``n``² cube against ``sin(θ/2)`` from
    each of :data:`_PROBES`, ``(P, _PROBE_BINS + 1)``: each texel's ``Ω`` shared
    linearly between the two nodes of ``sin(θ/2) ∈ [0, 1]`` around it, so that
    ``hist @ K(nodes) = Σ_j K_lin(n·d_j) Ω_j`` with ``K`` linear between nodes
    (nodes ``1/_PROBE_BINS`` apart: ``θ`` within ``2/_PROBE_BINS`` rad, far
    below any lobe's width)."""
    cube = get_projection("cube")
    d = cube.directions(cube.shape(n))[0].reshape(-1, 3)
    area = cube.solid_angles(cube.shape(n)).reshape(-1)
    x = np.sqrt(np.clip((1 - _PROBES @ d.T) / 2, 0, 1)) * _PROBE_BINS
    i = np.minimum(x.astype(np.int64), _PROBE_BINS - 1)
    f = (x - i) * area
    i += (np.arange(len(_PROBES)) * (_PROBE_BINS + 1))[:, None]
    cells = len(_PROBES) * (_PROBE_BINS + 1)
    out = np.bincount(i.ravel(), (area - f).ravel(), cells)
    out += np.bincount(i.ravel() + 1, f.ravel(), cells)
    return out.reshape(len(_PROBES), -1)


def _grid_error(table: np.ndarray, n: int) -> float:
    """How well the texel centres of an ``n``² cube resolve the lobe: the worst
    relative error of ``Σ_j K(n·d_j) Ω_j`` against ``∫ K dω`` over a few fixed
    normals.  The direct sum is this quadrature applied to ``L K``; a lobe
    whose weight sits in a thin ring (Charlie's sheen, against the horizon)
    needs finer texels than its median angle says, and this is what shows it."""
    total = float(np.trapezoid(_theta_density(table), THETA))
    nodes = np.linspace(0.0, 1.0, _PROBE_BINS + 1)
    k = np.interp(nodes, np.sin(THETA / 2), table)
    return float(np.max(np.abs(_probe_histogram(n) @ k / total - 1)))


def _centroids(wd: np.ndarray):
    """Unit mean directions and a quarter of the spread ``⟨|d − d̄|²⟩ = 2 (1 − R)``
    of ``(Σ w d, Σ w)`` rows."""
    norm = np.sqrt(np.sum(wd[..., :3] ** 2, axis=-1))
    if not np.all(norm > 0) or not np.all(np.isfinite(norm)):  # finite maps never do this
        raise LightprobeError("a texel block has no mean direction (a NaN or Inf in the map?)")
    spread = 2 * np.clip(1 - norm / wd[..., 3], 0, None)
    return wd[..., :3] / norm[..., None], spread / 4


def direct(
    bins: SourceBins,
    table: np.ndarray,
    dirs: np.ndarray,
    valid: np.ndarray,
    power: float | None = None,
) -> np.ndarray:
    """The lobe summed over a reduced source (``bins``) at two scales, at every output texel
    centre ``dirs (F, H, W, 3)`` (those ``valid``), ``(F H W, C)`` float32 (0 where
    not valid).

    Derivation.  ``L̃(n) = ∫ L K dω / ∫ K dω``.  Cut the sphere into the fine
    texels ``j`` of a reduced source; with ``L`` and ``K`` nearly constant
    over each, ``∫ L K dω ≈ Σ_j K(n·d_j) (LΩ)_j``, and placing ``d_j`` at the
    energy-weighted centroid of the source texels it holds (:func:`source_bins`)
    removes the first-order error of that (a sun in a texel's corner).  The
    fine texels are ``_FINE`` x the lobe's median angle wide (at least
    ``_MIN_FINE``² faces), and finer where that does not integrate the lobe
    itself, ``Σ_j K(n·d_j) Ω_j = ∫ K dω``, to ``_GRID_TOL`` (:func:`_grid_error`:
    Charlie's sheen is a ring of width about ``2α`` against the horizon,
    far narrower than its median angle).  Farther than ``_NEAR`` of its widths from ``n``,
    where ``K`` varies slowly, a coarse texel (a block of fine ones, at its
    own centroid) stands for its children, unless the horizon crosses it
    where the lobe has weight there and its energy ``E_j = Σ_c |LΩ|`` could
    move the sum: ``K`` within its reach of the horizon times ``E_j`` above
    ``_RIM_TOL`` of the all-coarse estimate ``Σ_j K E_j`` (a sun low on a dark
    texel's horizon is opened, sky is not).  Its energy spreads around its centroid
    (``⟨|d − d_j|²⟩ = 4 s_j``), and a lobe's tail is convex, so ``K`` at the
    centroid alone would come out low: to second order the mean of ``K`` over
    it is ``K + s_j ∇²K``.  A fine texel the horizon crosses (where the lobe
    has weight there) weighs the mean of ``K`` over a normal spread of
    ``n·d`` with its deviation, by 5-point Gauss-Hermite quadrature.  A small
    level (``6 T fine² ≤ _BRUTE`` for ``T`` output texels), or a lobe that
    varies across a coarse texel inside the horizon's band even without its
    ``n·l`` (:func:`_near_angle`), uses the fine texels everywhere.
    Where ``K`` outside a band of angles ``[θa, θb]`` from ``n`` cannot move
    any texel's sum by ``_BAND_TOL`` (:func:`_band`: its largest value there
    times the map's energy, against ``∫ K dω`` times the dimmest texel's
    radiance) and that is cheaper, only the fine children of the coarse
    texels within ``[θa − ρ, θb + ρ]`` are summed (``ρ`` a coarse texel's
    reach): a cosine power's cap of a few degrees, a sheen's ring.  A cosine
    power ``K = (n·l)^s`` (``power``; :func:`_series_power` says where) is
    summed there four normals at a time and without the table
    (:func:`lightprobe.kernels.lobes.power_band`), and a tile of normals may
    sum a narrower band where, at each normal, its own sums bound the error
    by the same ``_BAND_TOL`` (:func:`_rungs`).
    Normalising by the same sum over ``Ω`` keeps a constant map constant:

        L̃(n) = Σ_j w_j (LΩ)_j / Σ_j w_j Ω_j,
        w_j = K(n·d_j) (fine),  K(n·d_j) + s_j ∇²K(n·d_j) (coarse).
    """
    cdf = np.cumsum(_theta_density(table))
    sizes = sorted(bins.sizes)
    fine = fine_size(table, sizes)
    slopes = _slopes(table)

    # The coarse size that costs least per output texel: 6 s² coarse texels,
    # and the fine children of those within the near angle.  Small levels
    # afford the fine texels everywhere (one scale).
    def cost(s):
        cap = (1 - np.cos(min(_near_angle(slopes, 2.0 / s)[0], np.pi))) / 2
        return 6 * s * s + 6 * cap * fine * fine

    options = [s for s in sizes if fine % s == 0 and s >= min(8, fine)]
    coarse = min(options, key=cost)
    # A lobe to be opened up to the horizon's band (Charlie's sheen) gains
    # little from coarse texels, and the rim rule, made for lobes that fade
    # towards the horizon, loses accuracy on it (4 % RMS measured): one scale.
    whole = _near_angle(slopes, 2.0 / coarse)[1]
    if 6 * dirs[..., 0].size * fine * fine <= _BRUTE or whole:
        coarse = fine
    two_scale_cost = cost(coarse) if coarse != fine else 6.0 * fine * fine
    lo, hi = bins.lo, bins.hi
    val, wd = bins.sizes[fine]
    # The band where the lobe can matter anywhere: outside it, K times the
    # map's whole energy stays under _BAND_TOL of the least the sum can be
    # (the dimmest fine texel's radiance times ∫ K dω).
    e_total, floor = bins.energy[fine]
    band = _band(table, e_total / floor if floor > 0 else np.inf, cdf[-1] * THETA[1])
    if band is not None:
        # the band against the two scales by their sums alone (as measured
        # when the two were compared); its coarse size with the horizon's visits
        if min(_band_cost(band, s, fine) for s in options) < two_scale_cost:
            coarse = min(options, key=lambda s: _band_cost(band, s, fine, cdf))
        else:
            band = None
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
    # heavy: the lobe keeps weight within 1.5 widths of the horizon, the band
    # where the rim rule below decides
    heavy = _heavy(cdf, width)
    if band is None:
        theta0 = _near_angle(slopes, width)[0]
        cos0 = np.cos(theta0) if theta0 < np.pi else -2.0
        rim = np.sin(0.75 * width) if heavy else 0.0  # a coarse texel's reach from its centroid
        # K within a reach of the horizon, over _RIM_TOL: a straddler whose energy
        # times that bound is under _RIM_TOL of the far sum stays coarse.
        # (the largest K there: a sheen lobe peaks against the horizon)
        rim_k = float(np.max(table[THETA >= np.arccos(min(2 * rim, 1.0))])) / _RIM_TOL
    else:
        # The band picks coarse texels by their geometric centres (only their
        # children are summed), within _CENTRE_REACH / coarse of every child.
        cube = get_projection("cube")
        cd = cube.directions(cube.shape(coarse))[0].reshape(-1, 3)
        reach = _CENTRE_REACH / coarse
        rim = np.sin(reach) if heavy else 0.0
        theta0, rim_k = 0.0, 1.0
        cos0 = -2.0
    t = np.linspace(0.0, np.sqrt(0.5), _N_TAB)
    tab, lap = (
        np.interp(2 * np.arcsin(t), THETA, k).astype(np.float32) for k in (table, _laplacian(table))
    )
    tab[-2:] = lap[-2:] = 0.0  # K(π/2 − 0.0005) is nothing; n·l < 0 reads them
    # The sums run in float32: K scaled to a peak of 1 and LΩ by a power of two
    # (both cancel in the ratio) bound every partial sum by the map's energy,
    # so FLT_MAX texels cannot overflow it.
    peak = float(tab.max())
    if peak > 0:
        tab, lap = tab / np.float32(peak), lap / np.float32(peak)
    energy_max = float(np.max(np.sum(np.abs(cv[:, :c_n]), axis=0)))
    lift = 2.0 ** -max(0, int(np.ceil(np.log2(energy_max))) - 100) if energy_max > 0 else 1.0
    normals, order, tiles, t_dir, t_rad = _tiles(dirs, valid)
    margin = t_rad + 1e-3  # float32 dots
    if band is None:
        t_cut = _cos_below(theta0 + margin)
        t_lo = np.where(rim > 0, np.sin(np.minimum(np.arcsin(rim) + margin, np.pi / 2)), 0.0)
        b_lo = b_hi = 0.0
    else:
        near_a, far_b = band[0] - reach, band[1] + reach
        t_cut = _cos_above(near_a - margin)
        t_lo = _cos_below(far_b + margin)
        b_hi = float(np.cos(near_a + 1e-3)) if near_a > 1e-3 else 2.0
        b_lo = float(np.cos(far_b - 1e-3)) if far_b - 1e-3 < np.pi else -2.0
        b_lo = b_lo if far_b + 1e-3 < np.pi else -2.0
    f32 = np.float32
    fd_t = np.ascontiguousarray(fd.reshape(-1, 3).T, f32)
    cd_t = np.ascontiguousarray(cd.T, f32)
    cv = cv * np.r_[np.full(c_n, lift), 1.0]
    fv = fv * np.r_[np.full(c_n, lift), 1.0]
    energy = np.sum(np.abs(cv[:, :c_n]), axis=-1).astype(f32)
    # The kernel turns n·d into a table index: every direction must be finite.
    if not (np.isfinite(fd_t).all() and np.isfinite(cd_t).all() and np.isfinite(normals).all()):
        raise LightprobeError("the lobe sum needs finite directions (a NaN or Inf in the map?)")
    nt = klobe.NormalTiles(normals, tiles, t_dir, t_cut.astype(f32), t_lo.astype(f32))
    series = _series_power(
        power, band, reach + _group_radius(normals, tiles) if band is not None else 0.0, heavy, peak
    )
    rule = klobe.LobeRule(
        tab, lap, band is None, float(cos0), b_lo, b_hi, float(rim), rim_k, bool(heavy), series
    )
    if band is not None:
        blocks = _blocks(coarse, near_a - margin, far_b + margin)
    else:
        blocks = _blocks(1, margin, margin)
    if series and np.all(lo >= 0) and np.isfinite(bins.reach):
        rho = _child_reach(cd, fd.reshape(len(cd), -1, 3))
        rungs = _rungs(table, band, fine, bins.reach, reach, t_rad, fv, cv, energy, rho, series)
    else:
        rungs = _one_rung(len(tiles) - 1, len(cd), b_lo)
    out = np.zeros((dirs[..., 0].size, c_n), np.float32)
    sums = np.empty((len(normals), 4), np.float32)
    fsig = np.sqrt(2 * fs).reshape(-1).astype(f32)  # deviation of n·d across a texel
    for c0 in range(0, c_n, 3):
        ch = list(range(c0, min(c0 + 3, c_n)))
        pick = ch + [c_n] * (4 - len(ch))  # pad with Ω, the last lane is Ω
        src = klobe.LobeTexels(
            cd_t,
            np.ascontiguousarray(cv[:, pick].T, f32),
            cs.astype(f32),
            energy,
            fd_t,
            np.ascontiguousarray(fv[:, :, pick].reshape(-1, 4).T, f32),
            fsig,
            g * g,
        )
        chunk_rungs = rungs._replace(lanes=len(ch))
        threads(klobe.lobe_sum, len(tiles) - 1, nt, src, rule, chunk_rungs, blocks, sums, grain=1)
        den = np.where(sums[:, 3:] > 0, sums[:, 3:], np.inf)
        # A mean under non-negative weights: within the source's range (which
        # also keeps a FLT_MAX texel's neighbourhood finite after the rounding).
        mean = sums[:, : len(ch)].astype(np.float64) / den / lift
        out[order[:, None], ch] = np.clip(mean, lo[ch], hi[ch])
    return out


def _group_radius(normals: np.ndarray, tiles: np.ndarray) -> float:
    """The largest angle from the first of a group of normals to another, for
    the groups of four consecutive normals of each tile that
    :func:`lightprobe.kernels.lobes.power_band` sums together."""
    count = np.diff(tiles)
    first = (
        np.repeat(tiles[:-1], count)
        + (np.arange(len(normals)) - np.repeat(tiles[:-1], count)) // 4 * 4
    )
    dots = np.sum(normals.astype(np.float64) * normals[first], axis=-1)
    return float(np.arccos(np.clip(dots.min(initial=1.0), -1, 1)))


#: ``direct``: a cosine power's narrower bands (:func:`_rungs`) are made for tiles
#: whose largest radiance near the band's edge is up to these multiples of their least.
_RUNG_RATIOS = 3.0 ** np.arange(7)


def _shell_bound(table: np.ndarray, theta: float, w: float) -> float:
    """A bound of ``Σ K(n·d_j) Ω_j`` over the fine texels ``j`` whose centroids
    lie farther than ``theta`` from ``n``, for any ``n``, where every input
    texel (whose ``Ω`` its fine texel holds) lies within ``w`` of that
    centroid: the centroids fall in shells ``[θ + mw, θ + (m + 1)w]``, where
    ``K ≤ K(θ + mw)`` (``K`` does not grow with the angle; the table's value
    at the grid angle at or below it), and the input texels of a shell lie,
    disjoint, in the shell widened by ``w`` each side:

        Σ_m K(θ + mw) 2π (cos(θ + mw − w) − cos(θ + (m + 1)w + w)).
    """
    a = theta + w * np.arange(int(np.ceil((np.pi - theta) / w)) + 1)
    a = a[a < np.pi]
    k = table[np.searchsorted(THETA, a, side="right") - 1]
    area = np.cos(np.maximum(a - w, 0.0)) - np.cos(np.minimum(a + 2 * w, np.pi))
    return float(np.sum(k * 2 * np.pi * area))


def _child_reach(centres: np.ndarray, children: np.ndarray) -> np.ndarray:
    """The largest angle from each coarse texel's direction ``centres (M, 3)``
    to one of its children's centroids ``children (M, g, 3)``, plus 1e-4."""
    dots = np.einsum("mk,mgk->mg", centres, children).min(axis=1)
    return np.arccos(np.clip(dots, -1.0, 1.0)) + 1e-4


def _rungs(table, band, fine, reach_in, reach, t_rad, fv, cv, energy, rho, power):
    """Bands narrower than the cosine power's own ``band`` for the tiles that
    can take one, and what :func:`lightprobe.kernels.lobes.power_band` checks
    each against (a :class:`~lightprobe.kernels.lobes.BandRungs`).

    Derivation.  The own band ``[0, θg]`` (:func:`_band`) holds for every
    texel from the map's energy and dimmest texel alone.  A narrower one,
    ``[0, θ_k]``, drops more fine texels at a normal ``n``: with ``N = Σ K LΩ``
    and ``D = Σ K Ω`` split into the texels summed (``in``) and dropped
    (``out``), the sum's relative change is

        (N_in / D_in) / (N / D) − 1 = (D_out/D_in − N_out/N_in) / (1 + N_out/N_in),

    at most ``max(D_out/D_in, N_out/N_in)`` in size.  ``D_out`` is at most
    ``dbound_k`` (:func:`_shell_bound` from ``θ_k``; an input texel lies within
    ``w = 2√2/fine + reach_in`` of its fine texel's centroid: the fine cube
    texel's diameter and the input texel's reach).  ``N_out`` is at most
    ``L_k dbound_k + K(θg) E``: ``L_k`` the largest radiance ``Σ_c |L|`` of a
    fine texel the rung may drop within ``θg`` (over the coarse texels of
    the tile's candidates with a child past ``θ_k`` from one of its normals:
    ``θ > θ_k − ρ − r_t``, ``ρ`` a coarse texel's reach, ``r_t`` the tile's
    radius), ``E`` the map's energy beyond ``θg``.  So where, at a normal,
    ``dbound_k ≤ tol D_in`` and ``L_k dbound_k + K(θg) E ≤ tol N_in`` with its
    own sums (``tol`` = ``_BAND_TOL``), the narrower band is off by at most
    ``tol`` there, as the own band is; ``power_band`` checks exactly that
    for each group of four normals and sums the group again over the own
    band where it fails.  Every rung, the own band included, reads the
    children of the coarse texels ``j`` within ``θ + ρ_j + 1e-3`` of ``n``
    (``ρ_j`` the farthest child's angle, ``rho (M,)``): all the fine texels
    within ``θ``.  The rung a tile tries is estimated from its
    least coarse radiance near the lobe's axis (the check is what holds).
    Non-negative radiance only (``N_in`` bounds it below).
    """
    f32 = np.float32
    theta_g = band[1]
    norm = float(np.sum(_theta_density(table)) * THETA[1])
    w = 2 * np.sqrt(2.0) / fine + reach_in
    grid = np.linspace(0.0, theta_g, 97)[1:-1]
    bounds = np.array([_shell_bound(table, t, w) for t in grid])
    picks = sorted(
        {
            int(np.argmax(ok))
            for r in _RUNG_RATIOS
            if (ok := bounds <= 0.5 * _BAND_TOL * norm / r).any()
        }
    )
    theta = grid[picks]
    c_n = cv.shape[-1] - 1
    e_fine = np.sum(np.abs(fv[..., :c_n]), axis=-1)
    omega = fv[..., c_n]
    cmax = np.max(np.where(omega > 0, e_fine / np.where(omega > 0, omega, 1.0), 0.0), axis=1)
    crad = np.where(cv[:, c_n] > 0, energy / np.where(cv[:, c_n] > 0, cv[:, c_n], 1.0), 0.0)
    edge = theta[None, :] - reach - t_rad[:, None] - 1e-3
    drop = _cos_above(edge)
    k_g = table[np.searchsorted(THETA, theta_g, side="right") - 1]
    edges = np.r_[theta, theta_g] + 1e-3
    return klobe.BandRungs(
        np.cos(edges).astype(f32),
        np.sin(edges).astype(f32),
        np.cos(rho).astype(f32),
        np.sin(rho).astype(f32),
        np.c_[drop, np.zeros(len(t_rad))].astype(f32),
        np.cos(np.minimum(1 / np.sqrt(power) + t_rad, np.pi)).astype(f32),
        np.r_[bounds[picks] * (1 + 1e-4), 0.0].astype(f32),
        float(k_g * np.sum(energy, dtype=np.float64)),
        cmax.astype(f32),
        crad.astype(f32),
        _BAND_TOL,
        norm,
        3,
    )


def _blocks(coarse: int, near: np.ndarray, far: np.ndarray):
    """:class:`~lightprobe.kernels.lobes.CoarseBlocks` of 4 x 4 coarse texels
    for a band of ``coarse``² faces whose tiles' candidates lie within the
    angles ``[near, far]`` (per tile) of their axes; where the faces are too
    small for blocks of 4 (or ``coarse`` is 1: no band), one block holding
    every coarse texel.  A block's coarse centres lie within
    ``_CENTRE_REACH`` over its face size of its own centre, so the band
    widened by that (and 1e-3 for float32 dots) holds every block that
    can hold a candidate."""
    f32 = np.float32
    if coarse < 16 or coarse % 4:
        return klobe.CoarseBlocks(
            np.zeros((3, 1), f32), np.zeros(len(near), f32), np.zeros(len(near), f32), 1, 1, 1
        )
    n = coarse // 4
    cube = get_projection("cube")
    centres = np.ascontiguousarray(cube.directions(cube.shape(n))[0].reshape(-1, 3).T, f32)
    spread = _CENTRE_REACH / n + 1e-3
    cut, low = _cos_above(near - spread), _cos_below(far + spread)
    return klobe.CoarseBlocks(centres, low.astype(f32), cut.astype(f32), n, 4, coarse)


def _cos_above(a):
    """``cos a`` where the angle ``a`` from an axis is positive, else 2 (no
    direction has ``n·d`` above it): the bound ``n·d ≤ cos a`` of a band's
    near edge."""
    return np.where(a > 0, np.cos(np.maximum(a, 0.0)), 2.0)


def _cos_below(a):
    """``cos a`` where the angle ``a`` from an axis is below π, else -2: the
    bound ``n·d ≥ cos a`` of a band's far edge."""
    return np.where(a < np.pi, np.cos(np.minimum(a, np.pi)), -2.0)


def _one_rung(tiles: int, texels: int, b_lo: float):
    """:class:`~lightprobe.kernels.lobes.BandRungs` of the lobe's own band alone,
    ``n·d ≥ b_lo`` for every one of ``texels`` coarse texels (its ``ρ`` 0)."""
    f32 = np.float32
    one = np.zeros(1, f32)
    sin = np.sqrt(max(1.0 - b_lo * b_lo, 0.0))
    return klobe.BandRungs(
        np.array([b_lo], f32), np.array([sin], f32), np.ones(texels, f32),
        np.zeros(texels, f32), np.zeros((tiles, 1), f32), np.zeros(tiles, f32), one, 0.0,
        one, one, _BAND_TOL, 1.0, 3,
    )  # fmt: skip


def _series_power(power, band, reach: float, heavy: bool, peak: float) -> float:
    """``s`` for :class:`~lightprobe.kernels.lobes.LobeRule` where the band's fine
    texels may weigh ``(n·l)^s`` by series, else 0.

    ``power_band`` takes ``ln(1 − t) ≈ −(t + t²/2 + … + t⁸/8)`` (``t = 1 − n·l``,
    error under ``t⁹/9``) and ``exp(u) = (1 + u + u²/2 + … + u⁵/120)^256`` of
    ``u = s ln(1 − t) / 256`` (where ``s ln(n·l) ≥ −30``, a weight above
    ``e⁻³⁰`` of the peak, ``|u| < 0.12`` and the error is under
    ``256 u⁶/720``, 1e-6; a smaller weight is off by less than itself; the
    eight squarings multiply the float32 rounding of the polynomial by 256,
    about 1.5e-5, where twelve multiplied it by 4096): right to
    ``s t⁹/9 ≤ 1e-6`` relative, checked at the farthest fine texel read (a
    band's edge plus ``2 reach``: a coarse texel's reach twice and the
    radius of a group of four normals twice, as they share their bands).
    Not where the horizon's rule applies (it reads the table), nor for a lobe
    not normalised to a peak of 1.
    """
    if not power or band is None or heavy or abs(peak - 1.0) > 1e-6 or power < 1:
        return 0.0
    t = 1.0 - np.cos(min(band[1] + 2 * reach, np.pi / 2))
    return float(power) if power * t**9 / 9 <= 1e-6 else 0.0


def _band(table: np.ndarray, ratio: float, norm: float):
    """The angles ``(θa, θb)`` from ``n`` outside which the lobe can be dropped,
    or None when it cannot (it matters almost up to the horizon).

    Dropping ``K`` outside ``[θa, θb]`` changes ``Σ L K Ω / Σ K Ω`` by at most
    ``max K(outside) · E / (∫ K dω · L_min)`` relative (``E`` the map's
    energy, ``L_min`` its dimmest texel's radiance: ``ratio = E / L_min``);
    the band is the narrowest that keeps this under ``_BAND_TOL``.
    ``norm`` is ``∫ K dω``.
    """
    if not np.isfinite(ratio) or norm <= 0:
        return None
    keep = table * ratio > _BAND_TOL * norm
    if not keep.any():
        return None
    idx = np.nonzero(keep)[0]
    a, b = THETA[max(idx[0] - 1, 0)], THETA[min(idx[-1] + 1, len(THETA) - 1)]
    if b >= np.pi / 2 and a <= 0.0:
        return None
    return float(a), float(b)


def _heavy(cdf: np.ndarray, width: float) -> bool:
    """Whether the lobe (its ``cdf`` on ``THETA``) keeps weight within 1.5
    widths ``width`` of coarse texels from the horizon, the band where the rim rule decides."""
    return bool(np.interp(np.pi / 2 - 1.5 * width, THETA, cdf) < (1 - 1e-4) * cdf[-1])


def _band_cost(band, coarse: int, fine: int, cdf: np.ndarray | None = None) -> float:
    """Cost per output texel of the band sum with coarse texels of ``coarse``²
    faces, in fine terms: the fine texels of the band widened by a coarse
    texel's reach, the coarse texels in it (``_NEAR_COST`` each), the
    coarse texels a tile scans (once per ``_TILE``² normals), and for a lobe
    heavy against the horizon (given its ``cdf``) the fine texels of the
    coarse ones within a reach of it, visited again for the horizon's rule
    (``_RIM_COST`` each: the fraction ``sin(reach)`` of the sphere)."""
    reach = _CENTRE_REACH / coarse
    hi, lo = np.cos(max(band[0] - reach, 0.0)), np.cos(min(band[1] + reach, np.pi))
    near = 6.0 * coarse * coarse * (hi - lo) / 2
    heavy = cdf is not None and _heavy(cdf, 2.0 / coarse)
    rim = _RIM_COST * 6.0 * fine * fine * np.sin(reach) if heavy else 0.0
    return (
        6.0 * fine * fine * (hi - lo) / 2
        + _NEAR_COST * near
        + 6.0 * coarse * coarse / _TILE**2
        + rim
    )


class _Slopes(NamedTuple):
    """What :func:`_near_angle` reads of a lobe, for any width: ``K`` and
    ``|dK/dθ|``, the same of ``K / n·l`` (``bare``), where ``K`` is
    significant (``sig``) and where the gradient sees no cut-off (``up``)."""

    table: np.ndarray
    slope: np.ndarray
    bare: np.ndarray
    bare_slope: np.ndarray
    sig: np.ndarray
    up: np.ndarray


def _slopes(table: np.ndarray) -> _Slopes:
    """:class:`_Slopes` of ``table`` (on :data:`THETA`)."""
    live = THETA < np.pi / 2 - THETA[2]
    bare = np.where(live, table / np.maximum(np.cos(THETA), 1e-300), 0.0)
    return _Slopes(
        table,
        np.abs(np.gradient(table, THETA)),
        bare,
        np.abs(np.gradient(bare, THETA)),
        table > 1e-7 * table.max(),
        THETA < np.pi / 2 - THETA[4],
    )


def _near_angle(lobe: _Slopes, width: float) -> float:
    """The angle from ``n`` within which coarse texels of ``width`` are opened,
    and whether the lobe (its :class:`_Slopes`) varies too fast to stay
    coarse inside the horizon's band.

    Coarse texels only where K changes by at most 1/_NEAR of itself across
    one (4/θ for a GGX tail: from _NEAR widths out) or is negligible, up to
    the horizon's band (1.5 widths, where the rim rule decides); a steep tail
    (a cosine power) keeps the fine ones.  The same test on ``K / n·l``, the
    lobe without the horizon's kink that the rim rule handles, runs into the
    band: a lobe that varies fast against the horizon (Charlie's sheen, whose
    weight is a ring just above it) is opened up to it.
    """
    band = 1.5 * width
    sig, up, bare = lobe.sig, lobe.up, lobe.bare
    bad = (lobe.slope * width > 4 / _NEAR * lobe.table) & sig & (THETA < np.pi / 2 - band)
    slope = lobe.bare_slope * width
    bad |= (slope > 4 / _NEAR * bare) & sig & up
    ring = (slope > bare / _NEAR) & sig & up & (THETA >= np.pi / 2 - band)
    last = THETA[np.nonzero(bad)[0][-1] + 1] if bad.any() else 0.0
    return float(max(_NEAR * width, last)), bool(np.any(ring))


def _tiles(dirs: np.ndarray, valid: np.ndarray):
    """The valid texels of a grid ``dirs (F, H, W, 3)`` in ``_TILE``² tiles of a face.

    Returns the texel directions in that order ``(M, 3)`` float32, the order
    (indices into the flattened grid), each tile's start in it (and the end),
    the tile's unit mean direction ``(T, 3)`` float32 and the largest angle
    from it to one of its texels.
    """
    f_n, h, w = valid.shape
    th, tw = -(-h // _TILE), -(-w // _TILE)
    f, i, j = np.meshgrid(np.arange(f_n), np.arange(h), np.arange(w), indexing="ij")
    key = (((f * th + i // _TILE) * tw) + j // _TILE).ravel()
    # within a tile, 2 x 2 quads of texels: the groups of four normals that
    # power_band sums together are then as tight as they can be
    quad = ((i % _TILE // 2 * (_TILE // 2) + j % _TILE // 2) * 4 + i % 2 * 2 + j % 2).ravel()
    rank = key * _TILE**2 + quad  # distinct: the texel's place in that order
    if h % _TILE == 0 and w % _TILE == 0 and valid.all():  # a permutation: no sort
        order = np.empty(rank.size, np.int64)
        order[rank] = np.arange(rank.size)
    else:
        keep = np.flatnonzero(valid.ravel())
        order = keep[np.argsort(rank[keep])]
    starts = np.flatnonzero(np.diff(key[order], prepend=-1))
    d = dirs.reshape(-1, 3)[order].astype(np.float64)
    tiles = np.r_[starts, len(d)].astype(np.int64)
    mean = np.add.reduceat(d, starts)
    norm = np.linalg.norm(mean, axis=-1, keepdims=True)
    # a tile whose texels face every way (a tiny level) has no axis: any axis,
    # and a cone of the whole sphere
    lost = norm[:, 0] <= 1e-6 * np.diff(tiles)
    mean = np.where(lost[:, None], np.array([0.0, 0.0, 1.0]), mean / np.where(norm > 0, norm, 1))
    dots = np.sum(d * np.repeat(mean, np.diff(tiles), axis=0), axis=-1)
    cos_r = np.where(lost, -1.0, np.minimum.reduceat(dots, starts))
    return (
        d.astype(np.float32),
        order,
        tiles,
        mean.astype(np.float32),
        np.arccos(np.clip(cos_r, -1, 1)),
    )


def fis(src: EnvMap, table: np.ndarray, proj, shape, samples: int) -> EnvMap:
    """Filtered importance sampling of the cube ``src`` at the texel centres of
    ``proj`` at ``shape``, an ``EnvMap`` (0 outside a disc projection's domain).

    Derivation (*Křivánek & Colbert 2008, "Real-time Shading with Filtered
    Importance Sampling"*).  With ``N`` directions ``l_k`` drawn from
    ``p ∝ K`` (the inverse CDF of ``K`` in ``θ``, a Hammersley set, the same
    in every texel's frame), ``L̃(n) ≈ (1/N) Σ_k L(l_k)``.  Each sample stands
    for a solid angle ``Ω_s = 1/(N p(l_k))``; reading ``L`` box-filtered over
    about that much instead of at a point removes most of the noise: at
    ``lod = ½ log2(Ω_s / Ω_p) + _LOD_BIAS`` of a solid-angle-weighted pyramid
    of the source (``Ω_p`` a source texel's), trilinearly.  A sun is too
    bright for any affordable ``N``: the map is clipped at ``_SPIKE`` x its
    mean ``|L|`` before the pyramid is built, and the excess ``E_j`` of the
    few texels above it is summed exactly against the lobe:

        L̃(n) = (1/N) Σ_k L_clip(l_k, lod_k) + Σ_j K(n·d_j) E_j Ω_j / ∫ K dω.
    """
    from .. import resample as rs  # the conversion's module: the other methods need none of it
    from ..kernels import lighting as kl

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
    out = np.empty((int(np.prod(shape)), src.channels), np.float32)
    dst = rs.grid(proj, shape)
    pyr = kl.FisPyramid(values, cube.basis_matrix(), float(src.size), lw, lh, offsets)
    smp = kl.FisSamples(cos_t, sin_t, np.cos(phi), np.sin(phi), weight, lev, frac)
    threads(kl.fis_filter, len(out), pyr, smp, dst, out, grain=64)
    bright = np.nonzero(np.any(src.faces > limit, axis=-1))
    if bright[0].size:
        excess = np.maximum(src.faces[bright] - limit, 0) * area[bright][:, None]
        dirs = src.directions()[bright]
        norm = float(np.sum(_theta_density(table)) * THETA[1])
        acc = out.astype(np.float64)
        energy = excess.astype(np.float64)
        threads(kl.lobe_add, len(acc), dst, dirs, energy, float(THETA[1]), table, norm, acc)
        out = acc.astype(np.float32)
    out *= (proj.solid_angles(shape) > 0).reshape(-1, 1)
    return EnvMap(out.reshape(*shape, -1), proj)


def _samples(table: np.ndarray, n: int):
    """``n`` directions in the lobe's frame with pdf ∝ K, and their pdf (per sr)."""
    from .brdf_lut import hammersley  # its kernels are fis's alone

    dens = _theta_density(table)
    cdf = np.concatenate([[0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(THETA))])
    total = cdf[-1]
    u1, u2 = hammersley(n)
    theta = np.interp(u2 * total, cdf, THETA)
    pdf = np.interp(theta, THETA, table) / total
    return np.cos(theta), np.sin(theta), 2 * np.pi * u1, pdf


def exact(src: EnvMap, normals: np.ndarray, table: np.ndarray) -> np.ndarray:
    """Brute-force ``Σ_j L_j K(∠(n, d_j)) Ω_j / Σ_j K Ω_j`` over every texel ``j`` of the
    cube ``src``, at its centre, in float64: the reference, ``(N, C)``."""
    from ..kernels import lighting as kl  # beside the conversion's kernels: not direct's

    out = np.zeros((len(normals), src.channels))
    threads(
        kl.lobe_convolve,
        len(normals),
        np.ascontiguousarray(normals, np.float64),
        src.directions().reshape(-1, 3),
        src.solid_angles().ravel(),
        src.faces.reshape(-1, src.channels).astype(np.float64),
        float(THETA[1]),
        table,
        out,
        grain=4,
    )
    return out

"""Importance sampling of environment maps: directions drawn ∝ luminance.

A map is a piecewise-constant function of direction: texel ``t`` holds
radiance ``L_t`` over its solid angle ``Ω_t``.  Its luminance-weighted
distribution picks texel ``t`` with probability

    P_t = w_t Ω_t / Σ_s w_s Ω_s,      w_t = max(Y(L_t), 0)

(``Y`` the Rec.709 luminance), then a point uniform *in solid angle* inside
the texel, so the density per steradian is constant over each texel:

    p(ω) = P_t / Ω_t = w_t / Σ_s w_s Ω_s    for ω in texel t.

This is the piecewise-constant 2D distribution of *Pharr, Jakob & Humphreys,
"Physically Based Rendering", "Infinite Area Lights"* carried to every
projection: the lat-long's ``sin θ`` and the cube's
``(1 + a² + b²)^(-3/2)`` are both inside ``Ω_t``, which every projection
gives exactly (:meth:`~lightprobe.projections.Projection.solid_angles`).
With the texel's own radiance, the estimator ``L(ω)/p(ω)`` of ``∫ L dω`` has
zero variance in luminance: ``Y(L_t)/p = Σ w Ω`` for every draw.

Drawing the texel.  An alias table (*Walker 1977, "An Efficient Method for
Generating Discrete Random Variables with General Distributions"*, built by
*Vose 1991*'s linear algorithm) draws it in O(1) from one uniform number.
Path tracers that want to invert a CDF instead (it keeps the stratification
of low-discrepancy points, which an alias table scrambles) get the marginal
CDF over the map's rows and each row's conditional CDF
(:func:`cdf_tables`).

Placing the point.  On a lat-long texel ``[u0, u1] x [v0, v1]`` the solid
angle is ``2π (u1 − u0)(cos πv0 − cos πv1)``, so a point uniform in solid
angle is ``u`` uniform and ``cos πv`` uniform.  On a cube texel it is found
by inverting the face's exact area of texture-space rectangles ``A``: first
``u`` with ``A([u0, u], [v0, v1]) = ξ1 Ω_t`` (the marginal), then ``v`` with
``A(strip, [v0, v]) = ξ2 A(strip, [v0, v1])`` on a strip of width ``10⁻⁶``
of the texel around ``u`` (the conditional), both by bisection to 2⁻⁴⁰ of
the texel.  The other projections' exact areas are costly (a quadrature, a
fan of spherical triangles), so there the texel is cut into an 8 x 8 grid
weighted by the midpoint rule and the point is uniform in ``(u, v)`` inside
the cell drawn (:func:`_place_grid`): uniform in solid angle up to the
Jacobian's variation inside a cell, with the texel's probability exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import LightprobeError
from .frames import turn_rows, unit_directions
from .kernels import sampling as ks
from .projections import Cube, LatLong, Projection
from .stats import luminance

#: Bisection steps that place a point inside a texel (to 2**-40 of its width).
_BISECT_STEPS = 40
#: Cells per side of a texel's midpoint grid (projections without a cheap exact area).
_GRID = 8
#: Width of the strip the conditional of ``v`` is measured on, in texels.
_STRIP = 1e-6
#: Sample points keep this fraction of a texel away from its edges, so the
#: direction drawn maps back to the texel drawn despite rounding.
_EDGE = 1e-9


@dataclass(frozen=True, eq=False)
class Distribution:
    """The luminance distribution of one map over its texels.

    Attributes
    ----------
    projection : Projection
        The map's projection.
    shape : (int, int, int)
        ``(F, H, W)`` of the map.
    frame : (3, 3) ndarray
        The map's frame, ``d_ours = frame @ d_stored``.
    probability : (F, H, W) ndarray
        ``P_t``, float64, summing to 1.
    solid_angles : (F, H, W) ndarray
        ``Ω_t``, float64.
    total : float
        ``Σ w_t Ω_t``, the map's ``∫ Y dω`` (for the default weights).
    alias_prob : (F*H*W,) ndarray
        Walker's acceptance probabilities, float64.
    alias : (F*H*W,) ndarray
        Walker's aliases, int64.
    """

    projection: Projection
    shape: tuple[int, int, int]
    frame: np.ndarray
    probability: np.ndarray
    solid_angles: np.ndarray
    total: float
    alias_prob: np.ndarray
    alias: np.ndarray


def distribution(env, weights: np.ndarray | None = None) -> Distribution:
    """The distribution of ``env``'s texels ``∝ w_t Ω_t``.

    Parameters
    ----------
    env : EnvMap
        Any projection, any frame.
    weights : (F, H, W) ndarray, optional
        ``w_t``, non-negative; the luminance clipped at 0 by default.

    Raises
    ------
    LightprobeError
        If the map is not finite, or has no positive weight to sample.

    Examples
    --------
    >>> import numpy as np
    >>> from lightprobe.envmap import EnvMap
    >>> env = EnvMap.from_array(np.ones((8, 16, 3), np.float32), "latlong")
    >>> dist = distribution(env)
    >>> bool(np.isclose(dist.total, 4 * np.pi)), dist.probability.shape
    (True, (1, 8, 16))
    """
    if not np.all(np.isfinite(env.faces)):
        raise LightprobeError("the environment has non-finite radiance (NaN or inf)")
    area = env.solid_angles()
    if weights is None:
        w = np.maximum(luminance(env.faces).astype(np.float64), 0.0)
    else:
        w = np.asarray(weights, np.float64)
        if w.shape != area.shape or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise LightprobeError(
                f"weights must be finite, non-negative and of shape {area.shape}", param="weights"
            )
    energy = w * area
    total = float(energy.sum())
    if not total > 0:
        raise LightprobeError("cannot importance-sample a map without positive luminance")
    p = energy / total
    prob, alias = alias_table(p.ravel())
    return Distribution(env.projection, env.shape, env.frame, p, area, total, prob, alias)


def alias_table(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Walker's alias table of the discrete distribution ``p (N,)`` (any positive sum).

    Returns
    -------
    prob : (N,) ndarray
        float64 acceptance probabilities.
    alias : (N,) ndarray
        int64 aliases; see :func:`lightprobe.kernels.sampling.alias_table`.

    Examples
    --------
    >>> prob, alias = alias_table(np.array([0.5, 0.25, 0.25]))
    >>> prob.round(3).tolist(), alias.tolist()
    ([1.0, 0.75, 0.75], [0, 0, 0])
    """
    p = np.ascontiguousarray(p, np.float64)
    if p.ndim != 1 or not p.size or not np.all(np.isfinite(p)) or np.any(p < 0) or p.sum() <= 0:
        raise LightprobeError("an alias table needs finite weights >= 0 with a positive sum")
    n = p.size
    prob, alias = np.empty(n), np.empty(n, np.int64)
    ks.alias_table(p, prob, alias, np.empty(n, np.int64), np.empty(n, np.int64))
    return prob, alias


def alias_draw(prob: np.ndarray, alias: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Indices ``(N,)`` drawn with the alias table for uniform ``u (N,)`` in [0, 1).

    ``k = ⌊u n⌋`` picks an entry, and the rest of ``u n`` decides between the
    entry and its alias: one uniform number per draw.
    """
    x = np.asarray(u, np.float64) * prob.size
    k = np.minimum(x.astype(np.int64), prob.size - 1)
    return np.where(x - k < prob[k], k, alias[k])


def sample(dist: Distribution, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Directions drawn from ``dist`` for uniform points ``u (N, 3)`` in [0, 1).

    ``u[:, 0]`` draws the texel (alias table), ``u[:, 1:]`` the point in it.

    Returns
    -------
    directions : (N, 3) ndarray
        Unit directions in lightprobe's frame, float64.
    texel : (N,) ndarray
        Flat index into ``(F, H, W)`` of the texel drawn, int64.
    pdf : (N,) ndarray
        Density per steradian, ``P_t / Ω_t``, float64.
    """
    u = np.asarray(u, np.float64)
    if u.ndim != 2 or u.shape[1] != 3:
        raise LightprobeError(f"sample points must have shape (N, 3), got {u.shape}")
    texel = alias_draw(dist.alias_prob, dist.alias, u[:, 0])
    f, y, x = np.unravel_index(texel, dist.shape)
    uu, vv = _place(dist.projection, dist.shape, f, y, x, u[:, 1], u[:, 2])
    d, _ = dist.projection.from_uv(f, uu, vv)
    pdf = dist.probability.ravel()[texel] / dist.solid_angles.ravel()[texel]
    return turn_rows(d, dist.frame), texel, pdf


def texel_index(dist: Distribution, directions: np.ndarray) -> np.ndarray:
    """Flat index into ``(F, H, W)`` of the texel holding each unit direction ``(N, 3)``."""
    d = turn_rows(unit_directions(directions, rows=True), dist.frame.T)  # ours -> stored
    proj, shape = dist.projection, dist.shape
    f, u, v = proj.to_uv(d)
    x, y = proj.uv_to_pixel(u, v, shape)
    _, h, w = shape
    xi = np.clip(np.rint(x).astype(np.int64), 0, w - 1)
    if proj.periodic_u:
        xi = np.rint(x).astype(np.int64) % w
    yi = np.clip(np.rint(y).astype(np.int64), 0, h - 1)
    return np.ravel_multi_index((f.astype(np.int64), yi, xi), shape)


def pdf(dist: Distribution, directions: np.ndarray) -> np.ndarray:
    """Density per steradian ``(N,)`` of :func:`sample` at unit ``directions (N, 3)``."""
    t = texel_index(dist, directions)
    area = dist.solid_angles.ravel()[t]
    p = dist.probability.ravel()[t]
    return np.where(area > 0, p / np.where(area > 0, area, 1.0), 0.0)


def sample_directions(
    env, n: int, rng=None, dist: Distribution | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` directions of ``env`` drawn ∝ luminance, their radiance and pdf.

    Parameters
    ----------
    env : EnvMap
        The map.
    n : int
        Number of samples, at least 0.
    rng : numpy.random.Generator or int, optional
        Random source (or a seed for one); a fresh unseeded one by default.
    dist : Distribution, optional
        ``distribution(env)``, to reuse it across calls.

    Returns
    -------
    directions : (n, 3) ndarray
        Unit directions in lightprobe's frame, float64.
    radiance : (n, C) ndarray
        The drawn texel's radiance (the map as the piecewise-constant function
        whose integral :meth:`EnvMap.integral` is), in the map's float32.
    pdf : (n,) ndarray
        Density per steradian, float64; ``mean(radiance / pdf)`` estimates
        ``∫ L dω`` without bias.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise LightprobeError(f"the sample count must be a whole number >= 0, got {n!r}", param="n")
    if not isinstance(rng, np.random.Generator):
        try:
            rng = np.random.default_rng(rng)
        except (TypeError, ValueError):
            raise LightprobeError(
                f"rng must be a numpy Generator or a seed, got {rng!r}", param="rng"
            ) from None
    dist = distribution(env) if dist is None else dist
    d, texel, p = sample(dist, rng.random((int(n), 3)))
    radiance = env.faces.reshape(-1, env.channels)[texel]
    return d, radiance, p


def cdf_tables(dist: Distribution) -> tuple[np.ndarray, np.ndarray]:
    """The marginal CDF over rows and each row's conditional CDF.

    Rows are the ``F * H`` rows of the faces stacked in face order (one face
    for every projection but the cube).

    Returns
    -------
    marginal : (F*H + 1,) ndarray
        ``[0, P_row0, P_row0 + P_row1, ..., 1]``, float64.
    conditional : (F*H, W + 1) ndarray
        Per row, ``[0, ..., 1]`` over its texels; a row of probability 0
        (never chosen) holds a uniform CDF.
    """
    f, h, w = dist.shape
    p = dist.probability.reshape(f * h, w)
    rows = p.sum(axis=1)
    return cdf(rows), cdf(np.where(rows[:, None] > 0, p, 1.0))


def cdf(p: np.ndarray) -> np.ndarray:
    """Normalised running sums ``[0, p0, p0 + p1, ..., 1]`` along the last axis
    (the last entry exactly 1)."""
    c = np.concatenate([np.zeros(p.shape[:-1] + (1,)), np.cumsum(p, axis=-1)], axis=-1)
    c /= c[..., -1:]
    c[..., -1] = 1.0
    return c


# ---------------------------------------------------------------- placement
def _place(proj: Projection, shape, f, y, x, s1, s2) -> tuple[np.ndarray, np.ndarray]:
    """``(u, v)`` uniform in solid angle inside texels ``(f, y, x)`` for uniform ``s1, s2``."""
    x = x.astype(np.float64)
    y = y.astype(np.float64)
    u0, v0 = proj.pixel_to_uv(x - 0.5, y - 0.5, shape)
    u1, v1 = proj.pixel_to_uv(x + 0.5, y + 0.5, shape)
    v0, v1 = np.clip(v0, 0.0, 1.0), np.clip(v1, 0.0, 1.0)
    if not proj.periodic_u or proj.pixel_rule[0] == "edge":
        u0, u1 = np.clip(u0, 0.0, 1.0), np.clip(u1, 0.0, 1.0)
    s1 = np.clip(s1, _EDGE, 1.0 - _EDGE)
    s2 = np.clip(s2, _EDGE, 1.0 - _EDGE)
    if isinstance(proj, LatLong):
        c0, c1 = np.cos(np.pi * v0), np.cos(np.pi * v1)
        ct = np.clip(c0 + s2 * (c1 - c0), -1.0, 1.0)
        return u0 + s1 * (u1 - u0), np.arccos(ct) / np.pi
    if isinstance(proj, Cube):
        return _place_exact(proj, f, u0, u1, v0, v1, s1, s2)
    return _place_grid(proj, f, y * shape[2] + x, u0, u1, v0, v1, s1, s2)


def _place_exact(proj, f, u0, u1, v0, v1, s1, s2):
    """Invert the exact area of texture-space rectangles (see the module docstring)."""
    area = proj._uv_area
    total = area(f, u0, u1, v0, v1)
    u = _bisect(lambda t: area(f, u0, t, v0, v1) - s1 * total, u0, u1)
    half = 0.5 * _STRIP * (u1 - u0)
    a, b = np.maximum(u - half, u0), np.minimum(u + half, u1)
    strip = area(f, a, b, v0, v1)
    v = _bisect(lambda t: area(f, a, b, v0, t) - s2 * strip, v0, v1)
    return u, v


def _place_grid(proj, f, key, u0, u1, v0, v1, s1, s2):
    """Uniform in solid angle to the resolution of a ``k x k`` grid in each texel.

    The exact area of a texture-space rectangle is costly for the disc and
    octahedral maps (a quadrature, or a fan of spherical triangles), so each
    texel drawn is cut into :data:`_GRID` ² cells weighted by the midpoint
    rule, ``Ω_cell ≈ |∂d/∂u × ∂d/∂v| Δu Δv`` (central differences of the
    map; 0 where the centre is outside the domain); a cell is drawn from
    those weights by inverting their CDFs (columns, then rows in the column)
    and the point is uniform in ``(u, v)`` inside it.  The density then
    differs from ``P_t / Ω_t`` only by the variation of the map's Jacobian
    inside a cell (second order in ``1 / k``), and the texel's probability
    stays exact, so ``mean(L_t / p)`` remains exactly ``Σ L_t Ω_t``.  A
    texel with no cell centre inside the domain (a sliver on a disc's rim)
    falls back to the exact inversion.
    """
    k = _GRID
    key = f * (1 << 40) + key
    uniq, inv = np.unique(key, return_inverse=True)
    first = np.zeros(len(uniq), np.int64)
    first[inv] = np.arange(len(key))
    t = (np.arange(k) + 0.5) / k
    fu = np.repeat(f[first], k * k).reshape(-1, k, k)
    cu = u0[first, None, None] + t[None, None, :] * (u1 - u0)[first, None, None]
    cv = v0[first, None, None] + t[None, :, None] * (v1 - v0)[first, None, None]
    cu, cv = np.broadcast_arrays(cu, cv)
    hu = 1e-4 * (u1 - u0)[first, None, None] / k
    hv = 1e-4 * (v1 - v0)[first, None, None] / k
    _, ok = proj.from_uv(fu, cu, cv)
    du = (proj.from_uv(fu, cu + hu, cv)[0] - proj.from_uv(fu, cu - hu, cv)[0]) / (2 * hu[..., None])
    dv = (proj.from_uv(fu, cu, cv + hv)[0] - proj.from_uv(fu, cu, cv - hv)[0]) / (2 * hv[..., None])
    w = np.linalg.norm(np.cross(du, dv), axis=-1) * ok  # (U, rows, cols)
    w = np.where(np.isfinite(w), w, 0.0)
    good = w.sum(axis=(1, 2)) > 0
    cols = cdf(np.where(good[:, None], w.sum(axis=1), 1.0))[inv]  # (N, k + 1)
    c, r1 = _invert(cols, s1)
    wc = np.take_along_axis(w[inv], c[:, None, None], axis=2)[..., 0]  # (N, rows)
    rows = cdf(np.where(wc.sum(axis=1, keepdims=True) > 0, wc, 1.0))
    r, r2 = _invert(rows, s2)
    u = u0 + (c + r1) / k * (u1 - u0)
    v = v0 + (r + r2) / k * (v1 - v0)
    _, inside = proj.from_uv(f, u, v)
    centre = ~inside  # a point over a disc's rim: its cell's centre, which is inside
    u = np.where(centre, u0 + (c + 0.5) / k * (u1 - u0), u)
    v = np.where(centre, v0 + (r + 0.5) / k * (v1 - v0), v)
    bad = ~good[inv]
    if bad.any():
        ub, vb = _place_exact(proj, f[bad], u0[bad], u1[bad], v0[bad], v1[bad], s1[bad], s2[bad])
        u[bad], v[bad] = ub, vb
    return u, v


def _invert(c: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bin ``j`` of CDF rows ``c (N, k + 1)`` holding ``s (N,)``, and where in it (0..1)."""
    k = c.shape[1] - 1
    j = np.minimum((s[:, None] >= c[:, 1:-1]).sum(axis=1), k - 1)
    lo = np.take_along_axis(c, j[:, None], axis=1)[:, 0]
    hi = np.take_along_axis(c, j[:, None] + 1, axis=1)[:, 0]
    frac = np.clip((s - lo) / np.where(hi > lo, hi - lo, 1.0), _EDGE, 1.0 - _EDGE)
    return j, frac


def _bisect(g, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """A root of the non-decreasing ``g`` in ``[lo, hi]`` (elementwise)."""
    lo, hi = lo.copy(), hi.copy()
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        below = g(mid) < 0
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return 0.5 * (lo + hi)


def table(dist: Distribution) -> tuple[np.ndarray, np.ndarray, dict]:
    """The sampling table a path tracer loads: two images and their description.

    Returns
    -------
    conditional : (F*H, W + 1) ndarray
        float32 image; row ``r`` is the conditional CDF of row ``r`` of the
        faces stacked in face order (:func:`cdf_tables`).
    marginal : (F*H + 1, 1) ndarray
        float32 image; the marginal CDF over those rows.
    layout : dict
        JSON-ready description: sizes, projection, frame, weights and how to
        draw (docs/sampling-table.md).
    """
    marg, cond = cdf_tables(dist)
    f, h, w = dist.shape
    proj = dist.projection
    layout = {
        "format": "lightprobe sampling table 1",
        "projection": proj.name,
        "faces": f,
        "face_order": ["+X", "-X", "+Y", "-Y", "+Z", "-Z"] if f == 6 else None,
        "width": w,
        "height": h,
        "pixel_rule": list(proj.pixel_rule),
        "frame": [[float(x) for x in row] for row in dist.frame],
        "weights": "Rec.709 luminance clipped at 0, times the texel's solid angle",
        "integral": dist.total,
        "rows": f * h,
        "conditional": {"shape": [f * h, w + 1], "meaning": "row r: CDF over its W texels"},
        "marginal": {"shape": [f * h + 1, 1], "meaning": "CDF over the F*H rows"},
        "row_of": "r = face * height + y",
        "probability": "(marginal[r+1] - marginal[r]) * (conditional[r][x+1] - conditional[r][x])",
        "pdf_per_sr": "P / (solid angle of texel (face, y, x)); sample uniformly in solid angle",
        "dtype": "float32",
    }
    return cond.astype(np.float32), marg[:, None].astype(np.float32), layout

"""Streamed lat-long conversions (``method="stream"``, the default for a big map)
whose texels are one area-weighted tap, or whose plan-grid samples are placed
by the footprint's axes, and the codes that keep them between calls.

Truth: a float64 brute-force area integral of the source's texels over each
cube texel (:func:`test_stream_rips._area_truth`); the plan's footprints
(:func:`kernels.plan.footprint_axes`, by differences of evaluated directions);
box overlaps computed here with ``np.clip``; the plan's operator streamed with
its own taps (``method="stream-plan"``), whose samples are each a mapped
direction; and ∫ L dω summed in float64 from the solid angles.
"""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import energy, sunny
from test_stream_rips import _against_truth, _checker

from lightprobe import resample as rs
from lightprobe import streamgrids
from lightprobe.frames import rotation_matrix
from lightprobe.kernels import plan as kp
from lightprobe.kernels import stream as ks
from lightprobe.projections import get_projection

LL, CUBE = get_projection("latlong"), get_projection("cube")


def _kinds(src_shape, n, m=None):
    """``Rips.a`` of each output texel (:data:`ks.AREA`, :data:`ks.AFFINE`, halvings)."""
    shape = CUBE.shape(n)
    b = rs._builder(LL, src_shape, CUBE, shape, np.eye(3) if m is None else m, rs.KMAX)
    rip = rs._Rips(rs.source_layout(LL, src_shape, b.nlev), 3, True)
    area = np.ascontiguousarray(CUBE.solid_angles(shape).ravel())
    return rs._stream_counts(b, 0, area, rip)[4].a.reshape(shape)


@pytest.mark.parametrize(
    "h,n,rot", [(128, 64, None), (128, 50, None), (128, 80, (20.0, 35.0, 10.0))]
)
def test_area_taps_are_at_least_as_close_to_the_area_integral_as_the_plan(h, n, rot):
    m, x, shape, truth, out, plan = _against_truth(h, n, rot)
    on = _kinds(x.shape[:3], n, m) == ks.AREA
    assert on.mean() > 0.4  # most texels at 1-1.6x minification
    mu = truth.mean()
    for f in range(6):
        if on[f].sum() < 20:
            continue
        e_area = np.abs(out[f][on[f]] - truth[f][on[f]]).mean() / mu
        e_plan = np.abs(plan[f][on[f]] - truth[f][on[f]]).mean() / mu
        assert e_area <= 1.02 * e_plan + 1e-6, (f, e_area, e_plan)


def test_area_footprints_are_the_plans():
    """The closed-form footprint is the plan's differences of evaluated directions."""
    src_shape, n = (1, 128, 256), 50
    rng = np.random.default_rng(1)
    for m in (np.eye(3), rotation_matrix(20.0, 35.0, 10.0)):
        b = rs._builder(LL, src_shape, CUBE, CUBE.shape(n), m, rs.KMAX)
        for face, y, x in zip(rng.integers(0, 6, 40), rng.integers(0, n, 40),
                              rng.integers(0, n, 40), strict=True):  # fmt: skip
            px, py, wx, wy, _ = ks.area_axes(b.src, b.dst, b.m, int(face), int(x), int(y))
            a0, b0, a1, b1, qx, qy = kp.footprint_axes(b.src, b.dst, b.m, face, float(x), float(y))
            assert (px, py) == pytest.approx((qx, qy), abs=1e-9)
            assert (wx, wy) == pytest.approx((np.hypot(a0, a1), np.hypot(b0, b1)), rel=2e-3)


def test_box_weights_are_the_box_s_overlaps_with_the_texels():
    rng = np.random.default_rng(2)
    for p, w in zip(rng.uniform(-0.5, 30.0, 500), rng.uniform(0.2, 1.5, 500), strict=True):
        i0, *got = ks._box_weights(p, w)
        wb = max(w, 1.0)  # a box under a texel wide is the bilinear tent
        lo, hi = p - wb / 2, p + wb / 2
        i = np.arange(i0 - 2, i0 + 5)
        over = np.clip(np.minimum(hi, i + 0.5) - np.maximum(lo, i - 0.5), 0, None) / wb
        assert over[:2].sum() == 0 and over[5:].sum() == 0  # nothing outside i0 .. i0 + 2
        np.testing.assert_allclose(got, over[2:5], atol=1e-12)
        if w <= 1.0:  # the bilinear tap's weights
            f = p - np.floor(p)
            np.testing.assert_allclose(got[:2], (1 - f, f) if i0 == np.floor(p) else (1, 0),
                                       atol=1e-12)  # fmt: skip


def test_samples_placed_by_the_axes_are_the_plans_to_1e4():
    x = _checker(1024)
    shape = CUBE.shape(256)
    out = rs.resample(x, LL, CUBE, shape, preserve_energy=False, method="stream")
    plan = rs.resample(x, LL, CUBE, shape, preserve_energy=False, method="stream-plan")
    on = _kinds(x.shape[:3], 256) == ks.AFFINE
    assert on.sum() > 10_000
    d = np.abs(out[on] - plan[on]) / plan.mean()
    assert d.mean() < 1e-4 and d.max() < 1e-3, (d.mean(), d.max())


def test_area_taps_keep_a_sun_s_energy_and_place():
    x = sunny((1, 128, 256), seed=8, suns=2)
    shape = CUBE.shape(64)
    assert (_kinds(x.shape[:3], 64) == ks.AREA).mean() > 0.5
    whole = rs.resample(x, LL, CUBE, shape, method="plan")
    for tile in (997 * rs._STREAM_TEXEL, None):
        out = rs.resample(x, LL, CUBE, shape, method="stream", tile_bytes=tile)
        np.testing.assert_allclose(energy(out, CUBE), energy(x, LL), rtol=2e-6)
        assert np.argmax(out[..., 0]) == np.argmax(whole[..., 0])


def test_a_non_finite_texel_reads_only_where_its_box_covers_it():
    x = _checker(128)
    x[0, 64, 100, 1] = np.inf
    shape = CUBE.shape(64)
    out = rs.resample(x, LL, CUBE, shape, preserve_energy=False, method="stream")
    bad = ~np.isfinite(out[..., 1])
    assert 1 <= bad.sum() <= 9 and np.isfinite(out[..., [0, 2]]).all()


def test_kept_codes_round_trip():
    rng = np.random.default_rng(5)
    n = 4000
    lev = rng.integers(0, 9, n).astype(np.int32)  # 8: listed apart
    nx, ny = (rng.integers(1, 20, n).astype(np.int32) for _ in range(2))
    a = rng.choice(np.array([0, 0, 1, 3, ks.AREA, ks.AFFINE], np.uint8), n)
    kx, ky = (rng.integers(1, 18, n).astype(np.int32) for _ in range(2))
    on = a > 0
    kx[a == ks.AREA], ky[a == ks.AREA], lev[a == ks.AREA] = 1, 1, 0
    cnt = np.where(on, kx * ky, nx * ny).astype(np.int32)
    cnt[a == ks.AREA] = 1
    g = streamgrids.Grids(n)
    rips = ks.Rips(np.zeros((0, 3), np.float32), np.zeros((0, 0, 4), np.int64), a, kx, ky)
    g.put(0, lev, nx, ny, cnt, rips)
    got = streamgrids.decode(g.arrays(), 0, n)
    want = (lev, np.where(on, 1, nx), np.where(on, 1, ny), cnt, a, np.where(on, kx, nx),
            np.where(on, ky, ny))  # fmt: skip
    for name, v, w in zip(("lev", "nx", "ny", "cnt", "a", "kx", "ky"), got, want, strict=True):
        np.testing.assert_array_equal(v, w, err_msg=name)
    assert 0 < g.arrays()["xt"].size < n  # some listed apart, most coded


@pytest.mark.parametrize("halvings", [0, 1, 3])
def test_kept_affine_and_area_codes_load_whatever_the_halvings(monkeypatch, tmp_path, halvings):
    """Affine and area codes hold no halvings: a source with no halved level
    (``halvings`` 0) loads them back instead of calling the entry damaged."""
    monkeypatch.setenv("LIGHTPROBE_CACHE", str(tmp_path))
    n = 64
    lev = np.zeros(n, np.int32)
    nx = ny = np.ones(n, np.int32)
    a = np.tile(np.array([0, ks.AREA, ks.AFFINE, ks.AFFINE], np.uint8), n // 4)
    kx = np.where(a == ks.AFFINE, 2, 1).astype(np.int32)
    ky = kx.copy()
    cnt = (kx * ky).astype(np.int32)
    g = streamgrids.Grids(n)
    rips = ks.Rips(np.zeros((0, 3), np.float32), np.zeros((0, 0, 4), np.int64), a, kx, ky)
    g.put(0, lev, nx, ny, cnt, rips)
    streamgrids.store("grids", g)
    got, damaged = streamgrids.load("grids", n, 1, halvings)
    assert damaged is None and got is not None
    np.testing.assert_array_equal(streamgrids.decode(got, 0, n)[4], a)

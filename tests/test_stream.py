"""Streamed conversions (each texel's taps evaluated on the source's pyramid, no
rows built) against the one-shot plan, at sizes small enough to force many tiles.

Truth: the plan's operator rows before they are packed (float32 weights over
level-0 source texels, applied here in float64): the streamed result with the
plan's taps everywhere (``method="stream-plan"``) is that operator applied, to
1e-6 (the column-halved levels a lat-long's thin footprints read by default
are tested against a brute-force area integral in test_stream_rips.py).  With
the energy step, the packed plan's result (16-bit weights: a few 1e-5 of the
map's range apart) and ∫ L dω summed here in float64 from the projections'
solid angles.
"""

from __future__ import annotations

import numpy as np
import pytest
from synthetic import energy, sunny

from lightprobe import progress
from lightprobe import resample as rs
from lightprobe.errors import LightprobeError
from lightprobe.frames import rotation_matrix
from lightprobe.projections import get_projection

#: A tile of a few dozen output texels: dozens of tiles even at 16².
TINY = 37 * rs._STREAM_TEXEL


def _rows_applied(x, sp, dp, shape, m):
    """``W L`` in float64 from the plan's unpacked rows (float32 weights)."""
    src_shape = x.shape[:3]
    b = rs._builder(sp, src_shape, dp, shape, np.eye(3) if m is None else m, rs.KMAX)
    area = np.ascontiguousarray(dp.solid_angles(shape).ravel())
    lev, nx, ny, cnt = rs._sample_counts(b, 0, area)
    lay = rs.source_layout(sp, src_shape, b.nlev)
    args = (b.src, b.dst, b.m, 0, lev, nx, ny, b.lw, b.lh, b.offsets, rs._redirect(lay))
    ptr, idx, w = rs._operator((*args, lay.weight, lay.area), cnt, lev)
    flat = x.reshape(-1, x.shape[3]).astype(np.float64)
    row = np.repeat(np.arange(ptr.size - 1), np.diff(ptr))
    out = np.stack(
        [np.bincount(row, w * flat[idx, c], minlength=ptr.size - 1) for c in range(x.shape[3])],
        axis=-1,
    )
    return out.reshape(*shape, x.shape[3])


PAIRS = [
    ("latlong", (1, 64, 128), "cube", 24, None),
    ("latlong", (1, 64, 128), "cube", 64, (30.0, 10.0, 5.0)),  # magnified, rotated
    ("cube", (6, 24, 24), "latlong", 96, None),
    ("latlong", (1, 64, 128), "sphere", 48, None),
    ("latlong", (1, 48, 96), "octahedral", 40, None),
    ("latlong", (1, 48, 96), "isocube", 16, (0.0, 20.0, 0.0)),
    ("cube", (6, 20, 20), "angular", 36, (0.0, 45.0, 0.0)),
    ("sphere", (1, 40, 40), "latlong", 64, None),  # not the whole sphere: no energy step
    ("latlong", (1, 256, 512), "cube", 16, None),  # 8x minified: taps at levels 1-3
]


@pytest.mark.parametrize("src,src_shape,dst,size,rot", PAIRS)
def test_stream_is_the_plans_operator_applied(src, src_shape, dst, size, rot):
    sp, dp = get_projection(src), get_projection(dst)
    shape = dp.shape(size)
    m = None if rot is None else rotation_matrix(*rot)
    x = sunny(src_shape, seed=3)
    truth = _rows_applied(x, sp, dp, shape, m)
    for tile in (TINY, None):  # dozens of tiles, one tile
        out = rs.resample(x, sp, dp, shape, m, preserve_energy=False, method="stream-plan",
                          tile_bytes=tile)  # fmt: skip
        assert out.dtype == np.float32 and out.shape == truth.shape
        np.testing.assert_allclose(out, truth, rtol=1e-6, atol=1e-6 * float(np.abs(truth).max()))


@pytest.mark.parametrize("src,src_shape,dst,size,rot", PAIRS[:3] + PAIRS[5:7])
def test_stream_with_energy_step_is_the_one_shot_plans(src, src_shape, dst, size, rot):
    sp, dp = get_projection(src), get_projection(dst)
    shape = dp.shape(size)
    m = None if rot is None else rotation_matrix(*rot)
    x = sunny(src_shape, seed=1)
    whole = rs.resample(x, sp, dp, shape, m, method="plan")
    out = rs.resample(x, sp, dp, shape, m, method="stream-plan", tile_bytes=TINY)
    # the plan's 16-bit weights: within 2e-5 each of the row's largest
    np.testing.assert_allclose(out, whole, rtol=1e-4, atol=3e-5 * float(np.abs(whole).max()))
    np.testing.assert_allclose(energy(out, dp), energy(x, sp), rtol=2e-6)
    # a sun stays put: the brightest output texel is the plan's
    assert np.argmax(out[..., 0]) == np.argmax(whole[..., 0])


def test_stream_keeps_the_energy_of_one_sun_across_tiles():
    sp, dp = get_projection("latlong"), get_projection("cube")
    x = sunny((1, 64, 128), seed=7, suns=1)
    for tile in (TINY, rs._STREAM_TEXEL, None):  # one texel a tile too
        out = rs.resample(x, sp, dp, dp.shape(16), method="stream", tile_bytes=tile)
        np.testing.assert_allclose(energy(out, dp), energy(x, sp), rtol=2e-6)


def test_stream_of_zero_and_non_finite_maps_is_the_plans():
    sp, dp = get_projection("latlong"), get_projection("cube")
    shape = dp.shape(12)
    zero = np.zeros((1, 32, 64, 3), np.float32)
    assert not rs.resample(zero, sp, dp, shape, method="stream", tile_bytes=TINY).any()
    x = sunny((1, 32, 64), seed=2, suns=0)
    x[0, 5, 7, 0] = np.nan
    x[0, 20, 40, 1] = np.inf
    for keep in (False, True):
        whole = rs.resample(x, sp, dp, shape, method="plan", preserve_energy=keep)
        out = rs.resample(x, sp, dp, shape, method="stream-plan", tile_bytes=TINY,
                          preserve_energy=keep)  # fmt: skip
        assert np.array_equal(np.isnan(out), np.isnan(whole))
        assert np.array_equal(np.isposinf(out), np.isposinf(whole))
        ok = np.isfinite(whole)
        np.testing.assert_allclose(out[ok], whole[ok], rtol=1e-4, atol=1e-5)


def test_stream_is_float32_and_one_channel_too():
    sp, dp = get_projection("cube"), get_projection("latlong")
    x = np.random.default_rng(4).normal(size=(6, 8, 8, 1)).astype(np.float32)  # signed
    out = rs.resample(x, sp, dp, dp.shape(32), method="stream", tile_bytes=TINY)
    assert out.dtype == np.float32 and out.shape == (1, 16, 32, 1)
    np.testing.assert_allclose(out, rs.resample(x, sp, dp, dp.shape(32)), rtol=1e-4, atol=1e-4)


def test_stream_reports_progress_up_to_done():
    sp, dp = get_projection("latlong"), get_projection("cube")
    seen = []
    with progress.reporting(seen.append):
        rs.resample(sunny((1, 32, 64)), sp, dp, dp.shape(16), method="stream",
                    tile_bytes=TINY * 10)  # fmt: skip
    assert len(seen) >= 4  # 1536 texels, 370 a tile
    assert np.all(np.diff(seen) >= 0) and seen[-1] == pytest.approx(1.0)


def test_a_plan_over_the_cache_budget_is_streamed(monkeypatch, tmp_path):
    monkeypatch.setenv("LIGHTPROBE_CACHE", str(tmp_path))
    monkeypatch.setenv("LIGHTPROBE_CACHE_MAX", "100000")
    sp, dp = get_projection("latlong"), get_projection("cube")
    src_shape, shape = (1, 64, 128), dp.shape(32)
    assert rs.is_tiled(src_shape, shape)
    monkeypatch.setattr(rs, "plan", None)  # neither a whole plan nor tiled rows
    monkeypatch.setattr(rs, "tiled", None)
    x = sunny(src_shape, seed=4)
    out = rs.resample(x, sp, dp, shape)
    assert not any(tmp_path.iterdir())
    np.testing.assert_allclose(energy(out, dp), energy(x, sp), rtol=2e-6)


BAD = [({"method": "rows"}, "method"), ({"tile_bytes": 0}, "tile_bytes"),
       ({"tile_bytes": 1.5}, "tile_bytes")]  # fmt: skip


@pytest.mark.parametrize("kw,name", BAD)
def test_a_bad_method_or_tile_is_refused_by_name(kw, name):
    sp, dp = get_projection("latlong"), get_projection("cube")
    with pytest.raises(LightprobeError, match=name) as e:
        rs.resample(np.ones((1, 8, 16, 3), np.float32), sp, dp, dp.shape(4), **kw)
    assert e.value.param == name


@pytest.mark.parametrize("name,shape", [("latlong", (1, 16, 32)), ("cube", (6, 8, 8))])
def test_span_areas_are_the_texels_areas(name, shape):
    proj = get_projection(name)
    table = rs.area_table(proj, shape)
    n = int(np.prod(shape))
    for t0, t1 in ((0, n), (5, 77), (31, 32), (40, 40), (n - 9, n)):
        got = rs.span_areas(table, shape[2], t0, t1)
        assert got.dtype == np.float64
        assert np.array_equal(got, rs.texel_areas(table, shape[2], np.arange(t0, t1)))


def test_a_big_source_s_pyramid_geometry_is_not_kept(monkeypatch):
    """Small sources keep their layout cached; one over the bound is rebuilt per
    call, so a 16k map's 2 GB of geometry does not outlive its conversion."""
    proj, shape = get_projection("latlong"), (1, 64, 128)
    assert rs.source_layout(proj, shape, 3) is rs.source_layout(proj, shape, 3)
    monkeypatch.setattr(rs, "CACHED_LAYOUT_TEXELS", 64 * 128 - 1)
    a, b = rs.source_layout(proj, shape, 3), rs.source_layout(proj, shape, 3)
    assert a is not b
    np.testing.assert_array_equal(a.area, b.area)

"""Tiled conversions (the operator built and applied a tile of output texels at a
time) against the one-shot plan, at sizes small enough to force many tiles.

Truth: the whole plan's result (its rows are the same, so only the energy
factor's float32 rounding may differ: 1e-6 relative), and ∫ L dω summed here
in float64 from the projections' solid angles.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from synthetic import energy, sunny

from lightprobe import progress
from lightprobe import resample as rs
from lightprobe.envmap import EnvMap
from lightprobe.frames import rotation_matrix
from lightprobe.generate import sky
from lightprobe.projections import get_projection
from lightprobe.sky import sky_radiance, sun_radiance, sun_solid_angle

#: The pattern module (the package exports a function of that name).
pt = importlib.import_module("lightprobe.pattern")

#: A tile budget of a few dozen output texels: dozens of tiles even at 16².
TINY = 37 * rs._TILE_TEXEL


PAIRS = [
    ("latlong", (1, 64, 128), "cube", 24, None),
    ("latlong", (1, 64, 128), "cube", 64, (30.0, 10.0, 5.0)),  # magnified, rotated
    ("cube", (6, 24, 24), "latlong", 96, None),
    ("latlong", (1, 64, 128), "sphere", 48, None),
    ("latlong", (1, 48, 96), "octahedral", 40, None),
    ("cube", (6, 20, 20), "angular", 36, (0.0, 45.0, 0.0)),
    ("latlong", (1, 32, 64), "paraboloid", 40, None),
    ("sphere", (1, 40, 40), "latlong", 64, None),  # not the whole sphere: no energy step
]


@pytest.mark.parametrize("src,src_shape,dst,size,rot", PAIRS)
def test_tiled_equals_the_one_shot_plan(src, src_shape, dst, size, rot):
    sp, dp = get_projection(src), get_projection(dst)
    shape = dp.shape(size)
    m = None if rot is None else rotation_matrix(*rot)
    x = sunny(src_shape)
    whole = rs.resample(x, sp, dp, shape, m)
    one_each = 1 if np.prod(shape) <= 4096 else TINY
    for tile in (TINY, one_each, 10**9):  # dozens of tiles, one texel a tile, one tile
        part = rs.resample(x, sp, dp, shape, m, tile_bytes=tile)
        assert part.dtype == np.float32 and part.shape == whole.shape
        np.testing.assert_allclose(part, whole, rtol=1e-6, atol=1e-6 * float(np.abs(whole).max()))


@pytest.mark.parametrize("src,src_shape,dst,size,rot", PAIRS[:3])
def test_tiled_without_energy_step_is_bit_for_bit(src, src_shape, dst, size, rot):
    sp, dp = get_projection(src), get_projection(dst)
    shape = dp.shape(size)
    m = None if rot is None else rotation_matrix(*rot)
    x = sunny(src_shape, seed=3)
    whole = rs.resample(x, sp, dp, shape, m, preserve_energy=False)
    part = rs.resample(x, sp, dp, shape, m, preserve_energy=False, tile_bytes=TINY)
    assert np.array_equal(part, whole)


def test_tiled_keeps_the_energy_of_a_sun():
    sp, dp = get_projection("latlong"), get_projection("cube")
    x = sunny((1, 64, 128), seed=1, suns=1)
    out = rs.resample(x, sp, dp, dp.shape(16), tile_bytes=TINY)
    e_in, e_out = energy(x, sp), energy(out, dp)
    np.testing.assert_allclose(e_out, e_in, rtol=1e-5)
    # and the sun stays put: the brightest output texel is the brightest source's
    k = np.unravel_index(np.argmax(out[..., 0]), out.shape[:3])
    d_out, _ = dp.directions(out.shape[:3])
    d_in, _ = sp.directions(x.shape[:3])
    j = np.unravel_index(np.argmax(x[..., 0]), x.shape[:3])
    assert float(d_out[k] @ d_in[j]) > np.cos(np.radians(360 / 16))


def test_signed_data_is_left_unscaled():
    sp, dp = get_projection("latlong"), get_projection("cube")
    x = np.random.default_rng(2).normal(size=(1, 32, 64, 1)).astype(np.float32)
    whole = rs.resample(x, sp, dp, dp.shape(12))
    part = rs.resample(x, sp, dp, dp.shape(12), tile_bytes=TINY)
    np.testing.assert_allclose(part, whole, rtol=1e-6, atol=1e-6)


def test_a_plan_over_the_cache_budget_is_streamed_and_never_stored(monkeypatch, tmp_path):
    """Streamed, no plan is stored: only the sample grids (lightprobe.streamgrids)."""
    monkeypatch.setenv("LIGHTPROBE_CACHE", str(tmp_path))
    sp, dp = get_projection("latlong"), get_projection("cube")
    src_shape, shape = (1, 128, 256), dp.shape(64)  # 24576 output texels: stored when whole
    assert rs.plan_bytes(src_shape, shape) > 500_000
    monkeypatch.setenv("LIGHTPROBE_CACHE_MAX", "500000")
    monkeypatch.setattr(rs, "plan", None)  # a whole plan would fail
    x = sunny(src_shape, seed=4)
    out = rs.resample(x, sp, dp, shape)
    assert {p.name for e in tmp_path.iterdir() for p in e.iterdir()} == {
        "code.npy",
        "xt.npy",
        "xg.npy",
        "meta.json",
    }
    monkeypatch.undo()
    monkeypatch.setenv("LIGHTPROBE_CACHE", str(tmp_path))
    whole = rs.resample(x, sp, dp, shape)
    # the poles' thin footprints read column-halved levels (test_stream_rips.py)
    # and most texels here (1.3x minified) are one area-weighted tap, sharper
    # than the plan's grid (test_stream_area.py): near a sun a few texels move
    # energy by a few %, the total is the same
    np.testing.assert_allclose(energy(out, dp), energy(whole, dp), rtol=2e-6)
    assert np.abs(out - whole).mean() < 1e-2 * np.abs(whole).mean()
    assert any(tmp_path.iterdir())  # under the budget: the whole plan, cached


def test_plan_bytes_bounds_a_built_plan_within_a_third():
    sp, dp = get_projection("latlong"), get_projection("cube")
    for src_shape, size in (((1, 64, 128), 32), ((1, 128, 256), 32), ((1, 64, 128), 64)):
        shape = dp.shape(size)
        p = rs._build_plan(sp, src_shape, dp, shape, rs._key(np.eye(3)), rs.KMAX)
        built = sum(getattr(p, a).nbytes for a in rs._PLAN_ARRAYS)
        assert 0.6 < built / rs.plan_bytes(src_shape, shape) < 1.34


def test_tiles_report_progress_up_to_done():
    sp, dp = get_projection("latlong"), get_projection("cube")
    seen = []
    with progress.reporting(seen.append):
        rs.resample(sunny((1, 32, 64)), sp, dp, dp.shape(16), tile_bytes=TINY * 10)
    assert len(seen) >= 4  # 1536 texels, 370 a tile
    assert np.all(np.diff(seen) >= 0) and seen[-1] == pytest.approx(1.0)


@pytest.mark.parametrize("name,shape", [("latlong", (1, 16, 32)), ("cube", (6, 8, 8))])
def test_area_tables_are_the_full_solid_angles(name, shape):
    proj = get_projection(name)
    full = proj.solid_angles(shape)
    table = rs.area_table(proj, shape)
    assert np.array_equal(np.asarray(rs.broadcast_areas(table, shape)), full)
    assert rs._table_total(table, shape) == pytest.approx(float(full.sum()), rel=1e-12)
    t = np.arange(full.size)
    assert np.array_equal(rs.texel_areas(table, shape[2], t), full.ravel())


@pytest.mark.parametrize("projection,size", [("latlong", 128), ("cube", 24), ("sphere", 48)])
def test_banded_sky_equals_one_band(monkeypatch, projection, size):
    whole = sky(size, projection=projection, sun_elevation=20.0).faces
    monkeypatch.setattr(rs, "BAND_TEXELS", 50)  # a row or two a band
    banded = sky(size, projection=projection, sun_elevation=20.0).faces
    assert np.array_equal(banded, whole)
    # the disc keeps its energy: Ω_sun L_sun more than the sky alone
    sky_only = EnvMap.from_function(
        lambda d: sky_radiance(d, sun=False, sun_elevation=20.0), projection, size, 2
    )
    a = sky_only.projection.solid_angles(whole.shape[:3])
    added = np.einsum("fhw,fhwc->c", a, whole.astype(np.float64) - sky_only.faces)
    np.testing.assert_allclose(added, sun_solid_angle() * sun_radiance(20.0), rtol=1e-4)


def test_banded_pattern_equals_one_band(monkeypatch):
    whole = pt.pattern_faces(40)
    monkeypatch.setattr(pt, "_BAND_TEXELS", 90)  # two rows a band
    assert np.array_equal(pt.pattern_faces(40), whole)


@pytest.mark.parametrize("name,shape,k", [("latlong", (1, 32, 64), 4), ("cube", (6, 12, 12), 3)])
def test_shrink_is_the_solid_angle_box(monkeypatch, name, shape, k):
    proj = get_projection(name)
    x = sunny(shape, seed=5)
    monkeypatch.setattr(rs, "BAND_TEXELS", 1)  # a band of one output row
    small = rs.shrink(x, proj, k)
    f, h, w = shape
    assert small.dtype == np.float32 and small.shape == (f, h // k, w // k, 3)
    # float64 brute force: Σ Ω L / Σ Ω over each block
    a = proj.solid_angles(shape)
    num = (x * a[..., None]).reshape(f, h // k, k, w // k, k, 3).sum(axis=(2, 4))
    den = a.reshape(f, h // k, k, w // k, k).sum(axis=(2, 4))
    np.testing.assert_allclose(small, num / den[..., None], rtol=1e-6)
    np.testing.assert_allclose(energy(small, proj), energy(x, proj), rtol=1e-6)
    if k == 4:  # twice the pyramid's 2x2 box is the 4x4 one
        twice = rs.shrink(rs.shrink(x, proj, 2), proj, 2)
        np.testing.assert_allclose(small, twice, rtol=1e-5)


@pytest.mark.parametrize("factor", [0, 5, 2.0, -2])
def test_shrink_refuses_a_factor_that_does_not_divide(factor):
    from lightprobe.errors import LightprobeError

    with pytest.raises(LightprobeError, match="factor"):
        rs.shrink(np.zeros((1, 8, 16, 3), np.float32), get_projection("latlong"), factor)

"""Streamed lat-long conversions whose thin footprints near the poles read
column-halved levels (``method="stream"``, the default for a big map), and
their sample grids kept between calls.

Truth: a float64 brute-force area integral of the source's texels (each
treated as constant over its rectangle) over each cube texel, 24 x 24
sub-positions a texel weighted by dω/dA; the plan's operator, streamed with
its own taps (``method="stream-plan"``), for the texels that keep them; and
∫ L dω summed in float64 from the solid angles.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from synthetic import energy, sunny

from lightprobe import resample as rs
from lightprobe.errors import LightprobeWarning
from lightprobe.frames import rotation_matrix
from lightprobe.kernels import stream as ks
from lightprobe.projections import get_projection

LL, CUBE = get_projection("latlong"), get_projection("cube")


def _checker(h, seed=0):
    """A 3-texel checker with noise, ``(1, h, 2h, 3)`` float32: detail that any
    extra blur or aliasing shows."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0 : 2 * h]
    g = 1 + 0.5 * ((x // 3 + y // 3) % 2) + 0.2 * rng.random((h, 2 * h))
    return np.stack([g, 0.5 * g + 0.1, np.ones_like(g)], -1)[None].astype(np.float32)


def _area_truth(src, n, m=None, k=24):
    """Each cube texel's mean of the piecewise-constant source over its solid
    angle, float64 ``(6, n, n, C)``."""
    h, w = src.shape[1:3]
    o = (np.arange(k) + 0.5) / k
    u = ((np.arange(n)[:, None] + o).ravel()) / n
    uu, vv = np.meshgrid(u, u)
    jac = (1 + (2 * uu - 1) ** 2 + (2 * vv - 1) ** 2) ** -1.5
    out = np.zeros((6, n, n, src.shape[3]))
    for f in range(6):
        d, _ = CUBE.from_uv(np.full(uu.shape, f), uu, vv)
        d = d if m is None else d @ np.asarray(m).T
        _, su, sv = LL.to_uv(d)
        px = np.clip(np.floor(su * w).astype(int), 0, w - 1)
        py = np.clip(np.floor(sv * h).astype(int), 0, h - 1)
        val = src[0, py, px].astype(np.float64) * jac[..., None]
        num = val.reshape(n, k, n, k, -1).sum((1, 3))
        out[f] = num / jac.reshape(n, k, n, k).sum((1, 3))[..., None]
    return out


def _halvings(src_shape, n, m=None, same=False):
    """Per output texel: the plan's samples, the column halvings and the samples
    there (and with ``same``, whether its level and grid are the plan's)."""
    shape = CUBE.shape(n)
    b = rs._builder(LL, src_shape, CUBE, shape, np.eye(3) if m is None else m, rs.KMAX)
    rip = rs._Rips(rs.source_layout(LL, src_shape, b.nlev), 3, True)
    area = np.ascontiguousarray(CUBE.solid_angles(shape).ravel())
    lev, nx, ny, cnt, g = rs._stream_counts(b, 0, area, rip)
    got = (cnt, g.a, g.kx.astype(np.int64) * g.ky)
    if not same:
        return got
    plan = rs._sample_counts(b, 0, area)
    return (*got, (lev == plan[0]) & (nx == plan[1]) & (ny == plan[2]))


def _against_truth(h, n, rot):
    """A ``2h x h`` checker to cube ``n`` (turned by ``rot``): the matrix, the
    source, the cube's shape, the float64 area integral, the streamed result
    and the plan operator's (both without the energy step)."""
    m = None if rot is None else rotation_matrix(*rot)
    x = _checker(h)
    shape = CUBE.shape(n)
    out = rs.resample(x, LL, CUBE, shape, m, preserve_energy=False, method="stream")
    plan = rs.resample(x, LL, CUBE, shape, m, preserve_energy=False, method="stream-plan")
    return m, x, shape, _area_truth(x, n, m), out, plan


@pytest.mark.parametrize("h,n,rot", [(128, 32, None), (256, 32, (20.0, 35.0, 10.0))])
def test_halved_levels_keep_the_area_filter_s_accuracy(h, n, rot):
    m, x, shape, truth, out, plan = _against_truth(h, n, rot)
    d, _ = CUBE.directions(shape)
    one_tap = rs.sample(x, LL, d if m is None else d @ np.asarray(m).T)  # py360convert's kind
    err = {k: np.abs(v - truth).mean((1, 2, 3)) / truth.mean() for k, v in
           (("rips", out), ("plan", plan), ("tap", one_tap))}  # fmt: skip
    cnt, a, rip_n, same = _halvings(x.shape[:3], n, m, same=True)
    on = a > 0
    assert on.sum() >= 50  # the poles' texels read halved levels...
    assert rip_n[on].sum() * 3 < cnt[on].sum()  # ...with a third of the samples or fewer
    # per face, as accurate as the plan's operator (within 5 %) and far better
    # than one bilinear tap a texel
    assert np.all(err["rips"] <= 1.05 * err["plan"] + 1e-5), err
    assert np.all(err["tap"] > 5 * err["rips"]), err
    # the texels that do not read halved levels (nor are one area tap or placed
    # by their axes, test_stream_area.py) are the plan's, where their grid is:
    # it is sized from the footprint in closed form, the plan's by differences
    # of mapped directions, and a few texels on a grid size's threshold differ
    flat, ref = out.reshape(-1, 3), plan.reshape(-1, 3)
    assert np.mean(~same[~on]) < 2e-3
    keep = ~on & same
    np.testing.assert_allclose(flat[keep], ref[keep], rtol=1e-6, atol=1e-6 * float(ref.max()))


def test_halved_levels_keep_a_polar_sun_s_energy():
    x = sunny((1, 64, 128), seed=5, suns=0)
    x[0, 2, 40] *= 4000.0  # a sun 4° from the pole, where footprints are thin
    x[0, 60, 100] *= 4000.0
    shape = CUBE.shape(32)
    for tile in (37 * rs._STREAM_TEXEL, None):
        out = rs.resample(x, LL, CUBE, shape, method="stream", tile_bytes=tile)
        np.testing.assert_allclose(energy(out, CUBE), energy(x, LL), rtol=2e-6)
    whole = rs.resample(x, LL, CUBE, shape, method="plan")
    # the suns stay where the plan puts them
    for f in (2, 3):
        assert np.argmax(out[f, ..., 0]) == np.argmax(whole[f, ..., 0])
    _, a, _ = _halvings(x.shape[:3], 32)
    assert a.reshape(shape)[2:4].any()


def test_other_sources_are_the_plans_taps_exactly():
    x = sunny((6, 16, 16), seed=2)
    dp = get_projection("latlong")
    out = rs.resample(x, CUBE, dp, dp.shape(64), method="stream")
    assert np.array_equal(out, rs.resample(x, CUBE, dp, dp.shape(64), method="stream-plan"))


def test_fast_atan2_is_libm_s_to_2e13():
    rng = np.random.default_rng(3)
    pts = [*rng.normal(size=(20000, 2)), (0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0),
           (0.0, 0.0), (-0.0, -1.0), (1e-300, 1.0), (1.0, 1.0), (-1.0, -1.0)]  # fmt: skip
    for y, x in pts:
        assert abs(ks.fast_atan2(y, x) - math.atan2(y, x)) < 2e-13, (y, x)


def test_grids_are_kept_between_calls(monkeypatch, tmp_path):
    monkeypatch.setenv("LIGHTPROBE_CACHE", str(tmp_path))
    x = sunny((1, 64, 128), seed=6)
    shape = CUBE.shape(64)  # 24576 texels: as many as a plan worth keeping
    first = rs.resample(x, LL, CUBE, shape, method="stream", tile_bytes=4096 * rs._STREAM_TEXEL)
    (entry,) = tmp_path.iterdir()
    real = ks.stream_counts

    def counted(*a):
        raise AssertionError("the grids were computed again")

    monkeypatch.setattr(ks, "stream_counts", counted)
    again = rs.resample(x, LL, CUBE, shape, method="stream")  # another tiling, too
    assert np.array_equal(again, first)
    # a damaged entry is computed again and replaced, with one warning
    code = entry / "code.npy"
    data = bytearray(code.read_bytes())
    data[-7] ^= 0x10
    code.write_bytes(bytes(data))
    monkeypatch.setattr(ks, "stream_counts", real)
    with pytest.warns(LightprobeWarning, match="replaced"):
        fixed = rs.resample(x, LL, CUBE, shape, method="stream")
    assert np.array_equal(fixed, first)
    monkeypatch.setattr(ks, "stream_counts", counted)
    assert np.array_equal(rs.resample(x, LL, CUBE, shape, method="stream"), first)

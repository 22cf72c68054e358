"""The cosine-power band sum without the table (``kernels.lobes.power_band``)
and the grid check's histogram, against independent sums."""

import numpy as np
import pytest

import lightprobe as lp
from lightprobe.lighting import convolve as cv
from lightprobe.lighting import prefilter as pf


@pytest.fixture(scope="module")
def sun_bins():
    """The built-in sky (a sun disc on a gradient) as a 128² cube source."""
    return cv.source_bins(lp.sky(512).to("cube", 128))


@pytest.mark.parametrize("power", [2049.0, 513.0])
def test_series_matches_the_table_sum(sun_bins, power, monkeypatch):
    """The series weights give the table's sum at every texel of a 64² level
    (both over the same fine texels; the table interpolates K to about 1e-4)."""
    cube = lp.get_projection("cube")
    dirs = cube.directions(cube.shape(64))[0]
    valid = np.ones(dirs.shape[:3], bool)
    table = pf.lobe_table("phongbrdf", power)
    chosen = []
    series = cv._series_power
    monkeypatch.setattr(cv, "_series_power", lambda *a: chosen.append(series(*a)) or chosen[-1])
    fast = cv.direct(sun_bins, table, dirs, valid, power)
    assert chosen == [power]  # the series ran
    ref = cv.direct(sun_bins, table, dirs, valid)
    np.testing.assert_allclose(fast, ref, rtol=2e-3)


def test_series_matches_float64_brute_force(sun_bins, monkeypatch):
    """A narrow power (2049) at 48 texels around the sun, against ``Σ L (n·l)^s Ω``
    over every texel of the same source in float64."""
    src = lp.sky(512).to("cube", 128)
    sun = np.unravel_index(np.argmax(src.faces[..., 0]), src.faces.shape[:3])
    axis = src.directions()[sun]
    rng = np.random.default_rng(3)
    normals = axis + rng.normal(scale=0.01, size=(48, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    chosen = []
    series = cv._series_power
    monkeypatch.setattr(cv, "_series_power", lambda *a: chosen.append(series(*a)) or chosen[-1])
    got = cv.direct(
        sun_bins,
        pf.lobe_table("phongbrdf", 2049.0),
        normals[None, None],
        np.ones((1, 1, 48), bool),
        2049.0,
    )
    d = src.directions().reshape(-1, 3)
    w = np.maximum(normals @ d.T, 0) ** 2049.0 * src.solid_angles().reshape(-1)
    ref = (w @ src.faces.reshape(-1, 3).astype(np.float64)) / w.sum(axis=1, keepdims=True)
    assert chosen == [2049.0]  # the series ran
    np.testing.assert_allclose(got, ref, rtol=2e-3)


def test_series_is_refused_where_it_cannot_hold():
    """A wide band (the series' ``t`` too large), the horizon's rule, a table
    not peaking at 1, or no power: the table is used."""
    assert cv._series_power(3.0, (0.0, 1.4), 0.05, False, 1.0) == 0.0
    assert cv._series_power(2049.0, (0.0, 0.14), 0.05, True, 1.0) == 0.0
    assert cv._series_power(2049.0, (0.0, 0.14), 0.05, False, 0.5) == 0.0
    assert cv._series_power(None, (0.0, 0.14), 0.05, False, 1.0) == 0.0
    assert cv._series_power(2049.0, None, 0.05, False, 1.0) == 0.0


@pytest.mark.parametrize(("lobe", "param"), [("phongbrdf", 2049.0), ("charlie", 0.2), ("ggx", 0.3)])
@pytest.mark.parametrize("n", [32, 64])
def test_grid_error_histogram_is_the_texel_sum(lobe, param, n):
    """The histogram gives ``Σ_j K(n·d_j) Ω_j`` over every texel of an n² cube,
    summed directly in float64 with K read from its table at the same angles."""
    table = pf.lobe_table(lobe, param)
    cube = lp.get_projection("cube")
    d = cube.directions(cube.shape(n))[0].reshape(-1, 3)
    area = cube.solid_angles(cube.shape(n)).reshape(-1)
    total = float(np.trapezoid(cv._theta_density(table), cv.THETA))
    theta = np.arccos(np.clip(cv._PROBES @ d.T, -1, 1))
    direct = np.interp(theta, cv.THETA, table) @ area / total - 1
    assert cv._grid_error(table, n) == pytest.approx(np.max(np.abs(direct)), rel=0.02, abs=2e-6)

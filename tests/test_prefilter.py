"""Glossy prefiltering and the BRDF table, against independent truth."""

import math

import numpy as np
import pytest

import lightprobe as lp
from lightprobe.errors import LightprobeError
from lightprobe.lighting import convolve as cv
from lightprobe.lighting import prefilter as pf
from lightprobe.lighting.brdf_lut import dfg_lut


def sky_like(d):
    """Smooth radiance with a bright but resolvable lobe."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    spot = np.exp((d @ np.array([0.6, 0.64, -0.48]) - 1) * 40)
    return np.stack([1 + 0.5 * y + 20 * spot, 1 + 0.3 * x + 18 * spot, 1 + 0.2 * z], axis=-1)


def rel_errors(got, ref):
    """Relative errors of the luminance-like channel sum, texel by texel."""
    g, r = np.sum(got, axis=-1), np.sum(ref, axis=-1)
    return (g - r) / r


@pytest.mark.parametrize("method", ["direct", "fis"])
@pytest.mark.parametrize("lobe", pf.LOBES)
def test_white_furnace_every_level(lobe, method):
    """Radiance 1 everywhere prefilters to 1 at every level (the weights are
    normalised by the same sum they are applied with)."""
    env = lp.EnvMap.from_array(np.ones((32, 64, 3), np.float32), "latlong")
    maps, info = pf.prefilter(env, lobe=lobe, size=32, samples=64, method=method)
    assert len(maps) == 3 and [m.size for m in maps] == [32, 16, 8]
    for m in maps:
        np.testing.assert_allclose(m.faces, 1.0, rtol=2e-5)


def test_level_zero_is_the_mirror_image():
    env = lp.EnvMap.from_function(sky_like, "latlong", 256, 2)
    maps, info = pf.prefilter(env, size=32, samples=64)
    assert info[0]["roughness"] == 0.0
    np.testing.assert_allclose(maps[0].faces, env.to("cube", 32).faces, rtol=1e-6)


#: ``exact``'s answers by their arguments: the tests of ``direct`` and ``fis``
#: on one map ask for the same reference.
_EXACT = {}


def level_vs_exact(env, m, i, source_size=64, lobe="ggx"):
    d, _ = m.projection.directions(m.shape)
    d = d.reshape(-1, 3)
    param = i.get("roughness", i.get("specular_power"))
    key = (env.projection.name, env.faces.tobytes(), d.tobytes(), lobe, param, source_size)
    if key not in _EXACT:
        _EXACT[key] = pf.exact(env, d, lobe, param, source_size=source_size)
    got = m.faces.reshape(-1, m.channels).astype(np.float64)
    return got, _EXACT[key]


@pytest.mark.parametrize("method", ["direct", "fis"])
def test_smooth_map_matches_exact(method):
    env = lp.EnvMap.from_function(sky_like, "cube", 64, 2)
    maps, info = pf.prefilter(env, size=64, levels=4, samples=256, source_size=64, method=method)
    for m, i in zip(maps[1:], info[1:], strict=True):
        got, ref = level_vs_exact(env, m, i)
        rms = np.sqrt(np.mean((got - ref) ** 2)) / np.sqrt(np.mean(ref**2))
        assert rms <= 0.01, (i, rms)


@pytest.mark.parametrize("method", ["direct", "fis"])
def test_a_sun_leaves_no_fireflies(method):
    """A one-texel 65 000 sun: the prefiltered levels against exact."""
    faces = np.ones((6, 64, 64, 3), np.float32) * 0.5
    faces[4, 20, 41] = 65000.0
    env = lp.EnvMap(faces, lp.get_projection("cube"))
    maps, info = pf.prefilter(env, size=64, levels=3, samples=128, method=method)
    got, ref = level_vs_exact(env, maps[1], info[1])
    rms = np.sqrt(np.mean((got - ref) ** 2)) / np.sqrt(np.mean(ref**2))
    assert rms <= 0.01, rms
    if method == "direct":
        assert np.max(np.abs(rel_errors(got, ref))) <= 0.05


def softboxes(d):
    """Two sharp-edged 2000-nit panels in a 0.1 studio (studio_small_03's case)."""
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    box = ((np.abs(x) < 0.25) & (z < -0.8) & (np.abs(y - 0.2) < 0.15)) | (
        (np.abs(z) < 0.2) & (x > 0.7) & (np.abs(y + 0.1) < 0.3)
    )
    return np.repeat(np.where(box, 2000.0, 0.1)[..., None], 3, axis=-1)


def test_direct_on_softboxes_every_texel():
    """Sharp panels 2 x 10⁴ brighter than the room: every texel of every GGX
    level within 5 % of exact (the dark texels beside a panel, or with one
    just above their horizon, are the hard ones), RMS within 1 %."""
    lobe = "ggx"
    env = lp.EnvMap.from_function(softboxes, "cube", 128, 2)
    maps, info = pf.prefilter(env, lobe=lobe, size=64, levels=4, source_size=128)
    for m, i in zip(maps[1:], info[1:], strict=True):
        got, ref = level_vs_exact(env, m, i, source_size=128, lobe=lobe)
        rel = rel_errors(got, ref)
        assert np.sqrt(np.mean(rel**2)) <= 0.01, (i, np.sqrt(np.mean(rel**2)))
        assert np.max(np.abs(rel)) <= 0.05, (i, np.max(np.abs(rel)))


def test_direct_any_channel_count_and_size():
    """One channel, four channels and a face size that is not a power of two
    give what the three-channel computation gives, channel by channel (to
    1e-3: the texel centroids are weighted by the sum over channels), and
    match exact."""
    env3 = lp.EnvMap.from_function(sky_like, "cube", 48, 2)
    kw = {"size": 24, "levels": 3}
    ref, info = pf.prefilter(env3, **kw)
    four = np.concatenate([env3.faces, env3.faces[..., :1] * 2], axis=-1)
    got4, _ = pf.prefilter(lp.EnvMap(four, env3.projection), **kw)
    got1, _ = pf.prefilter(lp.EnvMap(env3.faces[..., 1:2].copy(), env3.projection), **kw)
    for r, g4, g1 in zip(ref, got4, got1, strict=True):
        np.testing.assert_allclose(g4.faces[..., :3], r.faces, rtol=1e-3)
        np.testing.assert_allclose(g4.faces[..., 3], 2 * r.faces[..., 0], rtol=1e-3)
        np.testing.assert_allclose(g1.faces[..., 0], r.faces[..., 1], rtol=1e-3)
    for m, i in zip(ref[1:], info[1:], strict=True):
        got, want = level_vs_exact(env3, m, i, source_size=48)
        assert np.max(np.abs(rel_errors(got, want))) <= 0.01


REAL_MAPS = [
    "KernerEnvLatLong.exr",
    "dikhololo_night_1k.hdr",
    "empty_warehouse_01_1k.hdr",
    "forest_slope_1k.hdr",
    "kloofendal_overcast_1k.hdr",
    "lebombo_1k.hdr",
    "potsdamer_platz_1k.hdr",
    "rooitou_park_1k.hdr",
    "st_fagans_interior_1k.hdr",
    "studio_small_03_1k.hdr",
    "venice_sunset_1k.hdr",
]


class ExactOnRealMaps:
    """``exact`` (source 128², float64) for several real maps at once.

    Its weights ``K(∠(n, d_j)) Ω_j`` depend on the texel ``n`` and the source
    texel ``j``, not on the map, and each channel's sum is its own: so one
    pass over the maps' 128² cubes side by side (their channels concatenated)
    gives every map's sums, the same numbers as one ``exact`` per map, for the
    cost of about one (the angle and table lookup of each pair are most of it).
    """

    SOURCE = 128

    def __init__(self, names):
        self.names = list(dict.fromkeys(names))
        self.cubes = {}  # name -> its 128² cube
        self.done = {}  # (roughness, texels) -> {name: (N, C) float64}

    def reference(self, folder, name, normals, roughness):
        """``exact`` of map ``name`` (in ``folder/latlong``) at ``normals``, ``(N, C)``."""
        key = (roughness, normals.tobytes())
        if name not in self.done.get(key, {}):
            cube = lp.get_projection("cube")
            names = [n for n in self.names if n != name] + [name]
            for n in names:
                if n not in self.cubes and (folder / "latlong" / n).exists():
                    self.cubes[n] = lp.load(folder / "latlong" / n).to(cube, self.SOURCE)
            names = [n for n in names if n in self.cubes]
            side = np.concatenate([self.cubes[n].faces for n in names], axis=-1)
            got = cv.exact(lp.EnvMap(side, cube), normals, pf.lobe_table("ggx", roughness))
            cuts = np.cumsum([0] + [self.cubes[n].channels for n in names])
            self.done[key] = {
                n: got[:, a:b] for n, a, b in zip(names, cuts[:-1], cuts[1:], strict=True)
            }
        return self.done[key][name]


@pytest.fixture(scope="module")
def exact_on_real_maps(request):
    """One :class:`ExactOnRealMaps` for the real maps this session tests."""
    names = [
        item.callspec.params["name"]
        for item in request.session.items
        if getattr(item, "originalname", "") == "test_direct_matches_exact_on_real_maps"
    ]
    return ExactOnRealMaps(names or REAL_MAPS)


@pytest.mark.parametrize("name", REAL_MAPS)
def test_direct_matches_exact_on_real_maps(shared_data, exact_on_real_maps, name):
    """The issue's bar on every map of ../shared/data/latlong, every level of a
    256² chain: <= 1 % relative RMS and <= 5 % on the worst texel against
    ``exact`` (source 128², float64), by luminance, on 300 random texels per
    level (the same texels for every map; the references of all the maps are
    computed together, :class:`ExactOnRealMaps`)."""
    path = shared_data / "latlong" / name
    if not path.exists():
        pytest.skip(f"{path} not found")
    env = lp.load(path)
    maps, info = pf.prefilter(env, size=256)
    rng = np.random.default_rng(7)
    lum = np.array([0.2126, 0.7152, 0.0722])
    for m, i in zip(maps[1:], info[1:], strict=True):
        d = m.projection.directions(m.shape)[0].reshape(-1, 3)
        idx = np.sort(rng.choice(len(d), min(300, len(d)), replace=False))
        ref = exact_on_real_maps.reference(shared_data, name, d[idx], i["roughness"])
        ref = ref[:, :3] @ lum
        got = m.faces.reshape(-1, m.channels)[idx, :3].astype(np.float64) @ lum
        rel = (got - ref) / ref
        rms, worst = np.sqrt(np.mean(rel**2)), np.max(np.abs(rel))
        print(f"{name} level {i['level']}: RMS {rms:.4f} worst {worst:.4f}")
        assert rms <= 0.01 and worst <= 0.05, (name, i, rms, worst)


def test_exact_on_real_maps_together_is_exact_for_each(shared_data):
    """:class:`ExactOnRealMaps` gives each map what ``exact`` gives it alone, to
    the last bit (two maps, a 4-channel EXR first; 40 texels of a 32² level)."""
    names = ["KernerEnvLatLong.exr", "rooitou_park_1k.hdr"]
    if not all((shared_data / "latlong" / n).exists() for n in names):
        pytest.skip("KernerEnvLatLong.exr or rooitou_park_1k.hdr not found")
    cube = lp.get_projection("cube")
    d = cube.directions(cube.shape(32))[0].reshape(-1, 3)[::150]
    together = ExactOnRealMaps(names)
    for n in names:
        alone = pf.exact(lp.load(shared_data / "latlong" / n), d, "ggx", 0.4, source_size=128)
        np.testing.assert_array_equal(together.reference(shared_data, n, d, 0.4), alone)


def test_schedules_and_cmft_powers():
    assert pf.roughness_schedule(5) == [0.0, 0.25, 0.5, 0.75, 1.0]
    fil = pf.roughness_schedule(5, "filament")
    lods = [4 * r * (2 - r) for r in fil]  # Filament: lod = (L - 1) r (2 - r)
    np.testing.assert_allclose(lods, [0, 1, 2, 3, 4], atol=1e-12)
    # cmft: glossiness 1 at level 0 -> 2^(10 + 1); Blinn is a quarter of Phong
    assert pf.cmft_power("phong", 0, 6) == pytest.approx(2**11)
    assert pf.cmft_power("blinn", 0, 6) == pytest.approx(2**11 / 4)
    assert pf.cmft_power("phongbrdf", 5, 6) == pytest.approx(2**1 + 1)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lobe": "nope"},
        {"method": "magic"},
        {"size": 0},
        {"levels": 40},
        {"roughness": [0.0, 2.0, 0.5]},
        {"schedule": "weird"},
    ],
)
def test_bad_arguments(kwargs):
    env = lp.EnvMap.from_array(np.ones((16, 32, 3), np.float32), "latlong")
    args = {"size": 32, "levels": 3, **kwargs}
    with pytest.raises(LightprobeError):
        pf.prefilter(env, **args)


def _dfg_reference(nov, rough, n=400):
    """A and B by quadrature over the half vector, where the GGX lobe is smooth.

    With ``t = tan²θ_h / α²`` the distribution ``D(h)(n·h)`` is uniform in
    ``u = t / (1 + t)``, so a plain grid in ``u`` resolves even sharp lobes.
    """
    a2 = rough**4
    v = np.array([math.sqrt(1 - nov * nov), 0.0, nov])
    uu = (np.arange(n) + 0.5) / n
    ph = (np.arange(2 * n) + 0.5) / (2 * n) * 2 * np.pi
    u, p = np.meshgrid(uu, ph, indexing="ij")
    cos_h = np.sqrt((1 - u) / (1 + (a2 - 1) * u))  # the GGX inversion of u
    sin_h = np.sqrt(1 - cos_h**2)
    h = np.stack([sin_h * np.cos(p), sin_h * np.sin(p), cos_h], axis=-1)
    voh = h @ v
    lz = 2 * voh * cos_h - nov
    ok = (lz > 0) & (voh > 0)
    vis = 0.5 / (lz * np.sqrt(nov * nov * (1 - a2) + a2) + nov * np.sqrt(lz * lz * (1 - a2) + a2))
    g = np.where(ok, 4 * vis * lz * voh / cos_h, 0.0)
    fc = (1 - voh) ** 5
    return float(np.mean((1 - fc) * g)), float(np.mean(fc * g))


def test_dfg_lut_against_quadrature():
    lut = dfg_lut(16, samples=4096)
    worst = 0.0
    for i, j in [(0, 0), (3, 12), (8, 8), (15, 1), (1, 15), (12, 4)]:
        nov, rough = (i + 0.5) / 16, (j + 0.5) / 16
        a, b = _dfg_reference(nov, rough)
        worst = max(worst, abs(lut[j, i, 0] - a), abs(lut[j, i, 1] - b))
    assert worst <= 1e-3, worst


def test_dfg_lut_bounds_and_errors():
    lut = dfg_lut(32, samples=1024)
    assert lut.shape == (32, 32, 2) and lut.dtype == np.float32
    assert np.all(lut >= 0) and np.all(lut.sum(-1) <= 1.0 + 1e-3)
    ms = dfg_lut(8, samples=256, multiscatter=True)
    base = dfg_lut(8, samples=256)
    np.testing.assert_allclose(ms[..., 1], base.sum(-1), rtol=1e-6)
    with pytest.raises(LightprobeError):
        dfg_lut(1)


def brute_force(env, normals, lobe, param):
    """``Σ L K Ω / Σ K Ω`` over the texels of the cube ``env`` in float64 numpy,
    independent of the package's kernels."""
    d = env.directions().reshape(-1, 3).astype(np.float64)
    area = env.solid_angles().reshape(-1).astype(np.float64)
    rad = env.faces.reshape(-1, env.channels).astype(np.float64)
    theta = np.arccos(np.clip(normals @ d.T, -1, 1))
    k = np.interp(theta, pf.THETA, pf.lobe_table(lobe, param)) * area
    return (k @ rad) / k.sum(axis=1, keepdims=True)


@pytest.mark.parametrize("method", pf.METHODS)
def test_black_map_prefilters_to_black(method):
    """An all-zero map (once a segfault of ``direct``: a zero-norm centroid)."""
    env = lp.EnvMap.from_array(np.zeros((16, 32, 3), np.float32), "latlong")
    maps, _ = pf.prefilter(env, size=16, levels=3, samples=32, method=method)
    for m in maps:
        assert np.all(m.faces == 0.0)


@pytest.mark.parametrize("method", pf.METHODS)
def test_flt_max_texels_stay_finite_and_right(method):
    """A few FLT_MAX texels on a dim map (once a segfault, then Inf): every
    level finite, and the blurred levels match a float64 brute force."""
    big = np.finfo(np.float32).max
    faces = np.full((6, 16, 16, 3), 0.25, np.float32)
    faces[4, 3, 9] = big
    faces[1, 12, 2, 1] = big
    faces[2, 7, 7, 2] = big / 3
    env = lp.EnvMap(faces, lp.get_projection("cube"))
    maps, info = pf.prefilter(env, size=16, levels=3, samples=64, method=method)
    for m, i in zip(maps, info, strict=True):
        assert np.all(np.isfinite(m.faces)) and m.faces.max() <= big
        if i["level"] == 0:
            continue
        d = m.projection.directions(m.shape)[0].reshape(-1, 3)
        ref = brute_force(env, d, "ggx", i["roughness"])
        got = m.faces.reshape(-1, 3).astype(np.float64)
        rms = np.sqrt(np.mean((got - ref) ** 2)) / np.sqrt(np.mean(ref**2))
        assert rms <= (0.01 if method != "fis" else 0.05), (i, rms)


def test_non_finite_input_is_refused():
    a = np.ones((16, 32, 3), np.float32)
    a[3, 4, 1] = np.nan
    a[5, 6, 0] = np.inf
    with pytest.raises(LightprobeError, match="2 non-finite"):
        pf.prefilter(lp.EnvMap.from_array(a, "latlong"), size=16, levels=2)


def lobe_mean_cosine(lobe, param):
    """``∫ K cos θ dω / ∫ K dω`` by 1-D quadrature of the lobe's table."""
    table = pf.lobe_table(lobe, param)
    w = table * np.sin(pf.THETA)
    return float(np.trapezoid(w * np.cos(pf.THETA), pf.THETA) / np.trapezoid(w, pf.THETA))


LOBE_LEVELS = {
    "ggx": {"roughness": [0.0, 0.2, 0.4]},
    "charlie": {"roughness": [0.0, 0.2, 0.4]},
    "phong": {},
    "phongbrdf": {},
    "blinn": {},
    "blinnbrdf": {},
}


@pytest.mark.parametrize("lobe", pf.LOBES)
def test_every_lobe_on_a_linear_map(lobe):
    """Analytic truth: for ``L = a + b·ω`` a lobe symmetric about ``n`` gives
    ``L̃(n) = a + μ b·n`` with ``μ`` its mean cosine (a 1-D integral of its
    table).  Every level of every lobe, ``direct`` within 0.3 %."""
    b = np.array([0.6, -0.5, 0.4])

    def lin(d):
        return (2.0 + d @ b)[..., None] * np.array([1.0, 0.5, 2.0])

    env = lp.EnvMap.from_function(lin, "cube", 64)
    maps, info = pf.prefilter(
        env, lobe=lobe, size=16, levels=3, source_size=64, **LOBE_LEVELS[lobe]
    )
    for m, i in zip(maps, info, strict=True):
        param = i.get("roughness", i.get("specular_power"))
        if lobe in ("ggx", "charlie") and param == 0:
            continue
        d = m.projection.directions(m.shape)[0]
        truth = lin(d * lobe_mean_cosine(lobe, param))  # a + μ b·n, per channel
        rel = np.abs(m.faces - truth) / truth
        assert rel.max() <= 3e-3, (lobe, i, rel.max())


@pytest.mark.parametrize("lobe", pf.LOBES)
def test_every_lobe_matches_exact_on_a_real_map(shared_data, lobe):
    """Every level of every lobe against ``exact`` on the same 64² source
    (rooitou_park, a sun): ≤ 1 % RMS, ≤ 5 % worst texel.  Charlie
    was 2 % RMS at roughness 0.2 here while its fine texels followed the
    median angle of a lobe whose weight is a thin ring on the horizon."""
    path = shared_data / "latlong" / "rooitou_park_1k.hdr"
    if not path.exists():
        pytest.skip(f"{path} not found")
    env = lp.load(path).to("cube", 64)
    maps, info = pf.prefilter(
        env, lobe=lobe, size=16, levels=3, source_size=64, **LOBE_LEVELS[lobe]
    )
    lum = np.array([0.2126, 0.7152, 0.0722])
    for m, i in zip(maps, info, strict=True):
        param = i.get("roughness", i.get("specular_power"))
        if lobe in ("ggx", "charlie") and param == 0:
            continue
        got, ref = level_vs_exact(env, m, i, source_size=64, lobe=lobe)
        rel = (got[:, :3] @ lum - ref[:, :3] @ lum) / (ref[:, :3] @ lum)
        rms, worst = np.sqrt(np.mean(rel**2)), np.max(np.abs(rel))
        print(f"{lobe} level {i['level']} ({param:.4g}): RMS {rms:.4f} worst {worst:.4f}")
        assert rms <= 0.01 and worst <= 0.05, (lobe, i, rms, worst)


@pytest.mark.parametrize("projection", ["latlong", "octahedral", "angular"])
@pytest.mark.parametrize("method", pf.METHODS)
def test_levels_in_other_projections_are_the_lobe_at_their_texels(projection, method):
    """``projection=``: each level is the lobe integral at its own texel
    centres (not the cube level area-resampled: a 6 x 3 lat-long level was
    14 % RMS from that), as many texels as its cube level, 0 outside a disc."""
    env = lp.EnvMap.from_function(sky_like, "cube", 32, 2)
    proj = lp.get_projection(projection)
    kw = {"size": 8, "levels": 4, "samples": 256, "source_size": 32, "method": method}
    maps, info = pf.prefilter(env, projection=projection, **kw)
    cubes, _ = pf.prefilter(env, **kw)
    for m, c, i in zip(maps, cubes, info, strict=True):
        assert m.projection.name == projection and i["size"] == m.size
        assert abs(np.count_nonzero(m.solid_angles()) / c.faces[..., 0].size - 1) <= 0.5
        if i["level"] == 0:
            continue
        inside = m.solid_angles() > 0
        assert np.all(m.faces[~inside] == 0)
        d = m.projection.directions(m.shape)[0][inside]
        ref = pf.exact(env, d, "ggx", i["roughness"], source_size=32)
        got = m.faces[inside].astype(np.float64)
        rms = np.sqrt(np.mean((got - ref) ** 2)) / np.sqrt(np.mean(ref**2))
        assert rms <= (0.01 if method != "fis" else 0.03), (i, rms)
    assert proj.name == projection


def test_direct_refuses_non_finite_bins_before_its_kernel():
    """Called below ``prefilter``'s own check, ``direct`` still never hands a
    NaN direction to the kernel (which would turn it into a table index)."""
    faces = np.ones((6, 8, 8, 3), np.float32)
    faces[2, 3, 3] = np.nan
    bins = cv.source_bins(lp.EnvMap(faces, lp.get_projection("cube")))
    cube = lp.get_projection("cube")
    dirs = cube.directions(cube.shape(4))[0]
    with pytest.raises(LightprobeError):
        cv.direct(bins, pf.lobe_table("ggx", 0.5), dirs, np.ones(dirs.shape[:3], bool))

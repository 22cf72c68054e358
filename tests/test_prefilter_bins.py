"""The direct prefilter's source: the input's own texels placed in a cube by
their centres (``lighting.source.cube_bins``), not a conversion.

Against independent sums in numpy: the bins keep every texel's radiance,
solid angle and (for a one-texel sun) its exact direction, in any frame and
for a disc projection; a cube at its own size is its own bins; and a narrow
cosine power around a one-texel sun matches a float64 brute force over the
input texels themselves, where a source resampled to a cube of the same
size is measurably off.
"""

import numpy as np
import pytest

import lightprobe as lp
from lightprobe.lighting import convolve as cv
from lightprobe.lighting import prefilter as pf
from lightprobe.lighting import source


def sun_latlong(width=256, seed=0, power=2e4):
    """A smooth random sky with one texel ``power`` times brighter, and the sun's index."""
    rng = np.random.default_rng(seed)
    h = width // 2
    y, x = np.mgrid[0:h, 0:width]
    sky = 0.2 + 0.1 * np.sin(x * 2 * np.pi / width * 3 + y / h * 2)[..., None] * [1, 0.8, 0.6]
    faces = (sky + 0.02 * rng.random((h, width, 3)))[None].astype(np.float32)
    sun = (0, int(rng.integers(h // 4, 3 * h // 4)), int(rng.integers(0, width)))
    faces[sun] = power
    return lp.EnvMap(faces, lp.get_projection("latlong")), sun


@pytest.mark.parametrize("turn", [None, (30.0, 20.0, 10.0)])
@pytest.mark.parametrize("n", [16, 64])
def test_bins_keep_every_texel(n, turn):
    """Σ LΩ and ΣΩ over the bins are the input's; the sun's bin has the sun
    texel's direction (its weight dominates), in lightprobe's frame."""
    env, sun = sun_latlong()
    if turn:
        env = env.rotate(*turn)
    val, wd = source.cube_bins(env, n)
    area = env.solid_angles()
    want = np.einsum("fhw,fhwc->c", area, env.faces.astype(np.float64))
    np.testing.assert_allclose(val[..., :3].reshape(-1, 3).sum(0), want, rtol=1e-12)
    np.testing.assert_allclose(val[..., 3].sum(), 4 * np.pi, rtol=1e-12)
    d_sun = env.directions()[sun]
    face, u, v = lp.get_projection("cube").to_uv(d_sun)
    b = (int(face), min(int(v * n), n - 1), min(int(u * n), n - 1))
    got = wd[b][:3] / np.linalg.norm(wd[b][:3])
    assert np.degrees(np.arccos(min(got @ d_sun, 1.0))) < 0.05
    # a bin holds what its texels hold: an empty one nothing, and sits at its centre
    cube = lp.get_projection("cube")
    empty = val[..., 3] == 0
    centre = cube.directions(cube.shape(n))[0][empty]
    np.testing.assert_allclose(wd[empty][:, :3] / wd[empty][:, 3:], centre, atol=1e-12)
    assert not np.any(val[empty][:, :3])


def test_a_cube_at_its_own_size_is_its_own_bins():
    env = lp.sky(128).to("cube", 32)
    val, wd = source.cube_bins(env, 32)
    np.testing.assert_allclose(val[..., :3], env.faces * env.solid_angles()[..., None], rtol=1e-6)
    np.testing.assert_allclose(wd[..., :3] / wd[..., 3:], env.directions(), atol=1e-12)


def test_disc_projection_texels_outside_the_domain_add_nothing():
    """An angular map (a disc in a square): its corners hold garbage, never read."""
    env = lp.sky(256).to("angular", 128)
    faces = env.faces.copy()
    faces[env.solid_angles() == 0] = np.nan
    val, _ = source.cube_bins(lp.EnvMap(faces, env.projection), 32)
    assert np.all(np.isfinite(val))
    np.testing.assert_allclose(val[..., 3].sum(), env.solid_angles().sum(), rtol=1e-12)


def brute(env, normals, power):
    """``Σ L (n·l)^s Ω / Σ (n·l)^s Ω`` over every input texel, float64."""
    d = env.directions().reshape(-1, 3).astype(np.float64)
    area = env.solid_angles().reshape(-1)
    rad = env.faces.reshape(-1, env.channels).astype(np.float64)
    k = np.maximum(normals @ d.T, 0.0) ** power * area
    return (k @ rad) / k.sum(axis=1, keepdims=True)


def test_narrow_lobe_around_a_one_texel_sun_is_the_inputs_sum():
    """Power 2049 (cmft's level 0) at the 48 texels of a 128² level nearest a
    one-texel sun, from a 1024 x 512 lat-long binned into a 256² cube (the
    source a 1k input gets): the binned sum is the brute force over the
    input's own texels to 0.1 % (measured: 0.03 %); the same sum over the
    input resampled to a 256² cube (the area filter spreads the sun's
    energy over its neighbours) is off by over 0.5 % (measured: 1.2 %)."""
    env, sun = sun_latlong(1024, seed=3)
    cube = lp.get_projection("cube")
    dirs = cube.directions(cube.shape(128))[0]
    d_sun = env.directions()[sun]
    near = np.argsort(-(dirs.reshape(-1, 3) @ d_sun))[:48]
    valid = np.zeros(dirs.shape[:3], bool)
    valid.reshape(-1)[near] = True
    table = pf.lobe_table("phongbrdf", 2049.0)
    ref = brute(env, dirs.reshape(-1, 3)[near], 2049.0)

    def worst(bins):
        got = cv.direct(bins, table, dirs, valid, 2049.0).reshape(-1, 3)[near]
        return float(np.max(np.abs(got / ref - 1)))

    binned = worst(cv.source_bins(env, 256))
    resampled = worst(cv.source_bins(env.to(cube, 256)))
    assert binned < 0.001, binned
    assert resampled > 0.005, resampled

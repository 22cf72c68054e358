"""A cosine power's narrower bands (``convolve._rungs``, checked at every normal
by ``kernels.lobes.power_band``) against float64 brute force, on a map
whose sun a band chosen without the check would drop."""

import numpy as np
import pytest

import lightprobe as lp
from lightprobe.lighting import convolve as cv
from lightprobe.lighting import prefilter as pf

POWER = 2049.0


def _sun_sky(sun: float = 1e9) -> lp.EnvMap:
    """A 512 x 256 lat-long: a smooth sky of radiance 0.5-1.5 and one texel
    of radiance ``sun`` (its energy about 1e4 times the sky's)."""
    h, w = 256, 512
    theta = (np.arange(h) + 0.5) / h * np.pi
    sky = 1.0 + 0.5 * np.cos(theta)[:, None] * np.ones(w)
    faces = np.repeat(sky[None, :, :, None], 3, axis=-1).astype(np.float32)
    faces[0, 100, 200] = sun
    return lp.EnvMap(faces, lp.get_projection("latlong"))


@pytest.fixture(scope="module")
def sun_case():
    env = _sun_sky()
    bins = cv.source_bins(env, 256)
    d = env.directions().reshape(-1, 3)
    sun_dir = d[100 * 512 + 200]
    cube = lp.get_projection("cube")
    dirs = cube.directions(cube.shape(256))[0]
    angle = np.arccos(np.clip(dirs @ sun_dir, -1, 1))
    # the normals from just inside the narrowest rung to past the lobe's own band
    ring = (angle > 0.09) & (angle < 0.16)
    pick = np.random.default_rng(5).random(ring.shape) < 0.3
    return env, bins, dirs, ring & pick


#: Farther than this from every normal, ``(n·l)^2049`` is under 1e-80: those
#: texels are left out of the brute force (below float64's resolution of it).
_NEGLIGIBLE = 0.6


def _brute_force(env: lp.EnvMap, normals: np.ndarray) -> np.ndarray:
    """``Σ L (n·l)^s Ω / Σ (n·l)^s Ω`` over the texels of the input, float64."""
    d = env.directions().reshape(-1, 3)
    axis = normals.mean(axis=0)
    axis /= np.linalg.norm(axis)
    spread = np.arccos(np.clip(normals @ axis, -1, 1)).max()
    near = d @ axis > np.cos(spread + _NEGLIGIBLE)
    d = d[near]
    area = env.solid_angles().reshape(-1)[near]
    rad = env.faces.reshape(-1, 3)[near].astype(np.float64)
    w = np.maximum(normals @ d.T, 0.0) ** POWER * area
    return (w @ rad) / w.sum(axis=1, keepdims=True)


def _relative(got: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.abs(got - ref).max(axis=1) / ref.max(axis=1)


def test_shell_bound_holds_for_the_texels_dropped():
    """``_shell_bound`` is at least ``Σ K Ω`` over the fine texels (the bins'
    centroids and solid angles, float64) farther than ``θ`` from each of 60
    normals, and within 30x of it (a bound, not a guess: the widening by a
    texel's reach on both sides of each shell is what it costs)."""
    env = _sun_sky(sun=1.0)
    bins = cv.source_bins(env, 256)
    val, wd = bins.sizes[256]
    d, _ = cv._centroids(wd.reshape(-1, 4))
    omega = val[..., -1].reshape(-1)
    table = pf.lobe_table("phongbrdf", POWER)
    w = 2 * np.sqrt(2.0) / 256 + bins.reach
    rng = np.random.default_rng(2)
    normals = rng.normal(size=(60, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    thetas = np.array([0.08, 0.1, 0.13])
    dropped = np.zeros((len(normals), len(thetas)))
    for i, n in enumerate(normals):  # texels past _NEGLIGIBLE weigh under 1e-80: left out
        cos = d @ n
        near = cos > np.cos(_NEGLIGIBLE)
        c, k = cos[near], cos[near] ** POWER * omega[near]
        dropped[i] = [np.sum(k[c < np.cos(t)]) for t in thetas]
    for t, most in zip(thetas, dropped.max(axis=0), strict=True):
        bound = cv._shell_bound(table, t, w)
        assert most <= bound < 30 * most


def test_rungs_are_tried_and_hold_near_a_sun(sun_case):
    """At normals 0.09-0.16 rad from a sun of 1e4 times the sky's energy the
    narrower bands are tried (and refused where the sun would be lost): the
    level is within 0.1 % of the brute force over the input at every one."""
    env, bins, dirs, valid = sun_case
    made = []
    rungs = cv._rungs
    monkey = pytest.MonkeyPatch()
    monkey.setattr(cv, "_rungs", lambda *a: made.append(rungs(*a)) or made[-1])
    try:
        got = cv.direct(bins, pf.lobe_table("phongbrdf", POWER), dirs, valid, POWER)
    finally:
        monkey.undo()
    assert len(made) == 1 and made[0].lo_cos.size > 1  # rungs besides the lobe's own band
    normals = dirs[valid]
    ref = _brute_force(env, normals)
    err = _relative(got.reshape(*dirs.shape[:3], 3)[valid], ref)
    assert err.max() < 1e-3


def test_rungs_taken_unchecked_lose_the_sun(sun_case, monkeypatch):
    """The same level with the check made void (a tolerance of 1e30: every
    tile takes the narrowest rung and keeps it) is more than 5 % off where
    the sun lies past that band: what the check prevents."""
    env, bins, dirs, valid = sun_case
    rungs = cv._rungs
    monkeypatch.setattr(cv, "_rungs", lambda *a: rungs(*a)._replace(tol=1e30))
    got = cv.direct(bins, pf.lobe_table("phongbrdf", POWER), dirs, valid, POWER)
    ref = _brute_force(env, dirs[valid])
    err = _relative(got.reshape(*dirs.shape[:3], 3)[valid], ref)
    assert err.max() > 0.05


@pytest.mark.parametrize("offset", [0.0, -0.75])
def test_negative_radiance_keeps_the_lobes_own_band(offset, monkeypatch):
    """A map with negative values (``N_in`` bounds nothing there) gets no
    rungs; the same map without them does."""
    env = _sun_sky(sun=50.0)
    env = lp.EnvMap(env.faces + np.float32(offset), env.projection)
    bins = cv.source_bins(env, 256)
    made = []
    rungs = cv._rungs
    monkeypatch.setattr(cv, "_rungs", lambda *a: made.append(rungs(*a)) or made[-1])
    cube = lp.get_projection("cube")
    dirs = cube.directions(cube.shape(32))[0]
    cv.direct(bins, pf.lobe_table("phongbrdf", POWER), dirs, np.ones(dirs.shape[:3], bool), POWER)
    assert len(made) == (1 if offset >= 0 else 0)


@pytest.mark.parametrize("coarse", [16, 64])
def test_blocks_find_every_candidate_a_full_scan_finds(coarse):
    """A band's candidates found through blocks of coarse texels are those a
    scan of every coarse texel finds (up to float32 ties at the edge)."""
    from lightprobe.kernels import lobes as kb

    cube = lp.get_projection("cube")
    cd = np.ascontiguousarray(cube.directions(cube.shape(coarse))[0].reshape(-1, 3).T, np.float32)
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(40, 3))
    axes = (axes / np.linalg.norm(axes, axis=1, keepdims=True)).astype(np.float32)
    near = rng.uniform(-0.2, 0.3, 40)  # no inner edge where negative
    far = np.maximum(near, 0.0) + rng.uniform(0.05, 0.6, 40)
    blocks = cv._blocks(coarse, near, far)
    cut = np.where(near > 0, np.cos(np.maximum(near, 0)), 2.0).astype(np.float32)
    low = np.cos(far).astype(np.float32)
    cand = np.empty(cd.shape[1], np.int64)
    for b, t in enumerate(axes):
        c = t @ cd
        found = cand[: kb._band_candidates(b, *t, *cd, low[b], cut[b], blocks, cand)]
        want = np.flatnonzero((low[b] <= c) & (c <= cut[b]))
        tie = np.minimum(np.abs(c - low[b]), np.abs(c - cut[b])) < 1e-6
        assert np.all(np.diff(found) > 0)
        assert set(found[~tie[found]]) == set(want[~tie[want]])

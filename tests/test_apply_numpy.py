"""A cached plan applied with numpy (lightprobe.sparse): the kernels' result to
float32 rounding on every projection pair, the same rows refused, and the
energy step's bright texels."""

import numpy as np
import pytest

from lightprobe import plancache, resample, sparse
from lightprobe.projections import Angular, Cube, LatLong, Octahedral, Paraboloid, Sphere

PAIRS = [
    (LatLong(), 256, Cube(), 48),
    (LatLong(), 128, Cube(), 96),  # magnification: single taps
    (Cube(), 48, LatLong(), 256),
    (LatLong(), 256, Sphere(), 96),
    (LatLong(), 256, Angular(), 96),
    (LatLong(), 256, Octahedral(), 64),
    (LatLong(), 256, Paraboloid(), 48),
    (Sphere(), 96, LatLong(), 128),
    (Angular(), 96, Cube(), 32),
    (Octahedral(), 64, Cube(), 32),
    (Paraboloid(), 48, LatLong(), 128),
    (Cube(), 32, Cube(), 48),
]


def _map(proj, n, sun=True, seed=0, channels=3):
    """A smooth random map with, if ``sun``, a few texels thousands of times brighter."""
    shape = proj.shape(n)
    rng = np.random.default_rng(seed)
    data = rng.random((*shape, channels), np.float32) + 0.1
    if sun:
        flat = data.reshape(-1, channels)
        flat[rng.choice(flat.shape[0], 3, replace=False)] = 5000.0
    return data * (proj.solid_angles(shape) > 0)[..., None]


def _numpy(data, src, dst, dst_shape, matrix=None, preserve_energy=True):
    """The conversion with numpy, from the plan the kernels' path builds."""
    p = resample.plan(src, data.shape[:3], dst, dst_shape, matrix)
    f, h, w = data.shape[:3]
    rows = sparse.decode(p, w, f * h * w, "test plan")
    flat = np.ascontiguousarray(data, np.float32).reshape(-1, data.shape[3])
    return sparse.apply(p, rows, flat, w, preserve_energy).reshape(*dst_shape, data.shape[3])


def _close(got, want):
    """Equal to float32 rounding: 1e-6 of the value, or of the map's largest
    value where a texel is far darker than its neighbours' sun."""
    assert got.dtype == np.float32 and got.shape == want.shape
    tol = 1e-6 * np.abs(want) + 1e-7 * np.abs(want).max()
    bad = np.abs(got - want) > tol
    assert not bad.any(), (np.count_nonzero(bad), np.abs(got - want).max())


@pytest.mark.parametrize("src, n_src, dst, n_dst", PAIRS, ids=lambda v: getattr(v, "name", str(v)))
def test_numpy_is_the_kernels_on_every_pair(src, n_src, dst, n_dst):
    data = _map(src, n_src)
    dst_shape = dst.shape(n_dst)
    want = resample.resample(data, src, dst, dst_shape)
    _close(_numpy(data, src, dst, dst_shape), want)


@pytest.mark.parametrize("preserve_energy", [True, False])
def test_numpy_is_the_kernels_rotated_and_without_the_energy_step(preserve_energy):
    from lightprobe.frames import rotation_matrix

    m = rotation_matrix(30.0, 20.0, 10.0)
    data = _map(LatLong(), 256, seed=2)
    shape = Cube().shape(40)
    want = resample.resample(data, LatLong(), Cube(), shape, m, preserve_energy=preserve_energy)
    got = _numpy(data, LatLong(), Cube(), shape, m, preserve_energy)
    _close(got, want)


@pytest.mark.parametrize("channels", [1, 4])
def test_numpy_is_the_kernels_for_other_channel_counts(channels):
    data = _map(LatLong(), 128, channels=channels)
    shape = Cube().shape(24)
    _close(
        _numpy(data, LatLong(), Cube(), shape), resample.resample(data, LatLong(), Cube(), shape)
    )


def test_rows_that_rebase_and_run_long_decode_as_the_kernels_read_them():
    """A cube read by a tiny lat-long: rows past 2^15 entries, with rebases.
    Their float32 sums of ~10^4 terms differ with the order of the adds, so
    both are held to a float64 product of the decoded rows: numpy's within
    1e-6, the kernel's (whose texels the decoding must read) within 1e-5."""
    src_shape = (6, 192, 192)
    p = resample.plan(Cube(), src_shape, LatLong(), (1, 2, 4))
    heads = p.ent[-1 - p.corner[p.corner < 0]] & 0xFFFF
    assert (heads == 0xFFFF).any() and (heads >= sparse.PLAIN).all()
    data = _map(Cube(), 192, seed=3)
    flat = data.reshape(-1, 3).astype(np.float64)
    rows = sparse.decode(p, 192, flat.shape[0], "test plan")
    assert rows.one.size == 0
    sums = np.add.reduceat(rows.q[:, None] * flat[rows.idx], rows.heads, axis=0)
    exact = sums / np.add.reduceat(rows.q.astype(np.float64), rows.heads)[:, None]
    kernel = resample.resample(data, Cube(), LatLong(), (1, 2, 4), preserve_energy=False)
    ours = _numpy(data, Cube(), LatLong(), (1, 2, 4), preserve_energy=False)
    np.testing.assert_allclose(ours.reshape(-1, 3)[rows.many], exact, rtol=1e-6)
    np.testing.assert_allclose(kernel.reshape(-1, 3)[rows.many], exact, rtol=1e-5)


def _forged(p, **arrays):
    return sparse.Plan(**{a: arrays.get(a, getattr(p, a)) for a in sparse.PLAN_ARRAYS}, full=p.full)


@pytest.mark.parametrize("seed", range(4))
def test_bad_rows_are_counted_as_the_kernel_counts_them(seed):
    """Indices pushed past the source, row by random row: numpy refuses the
    plan naming as many bad rows as the kernels' bounds check finds."""
    rng = np.random.default_rng(seed)
    src_shape, n_src, w = (1, 64, 128), 64 * 128, 128
    p = resample.plan(LatLong(), src_shape, Cube(), (6, 24, 24))
    corner, tap = p.corner.copy(), p.tap.copy()
    single = np.flatnonzero(corner >= 0)
    many = np.flatnonzero(corner < 0)
    corner[rng.choice(single, 5, replace=False)] = n_src - w  # the block's lower row: outside
    tap[rng.choice(many, 7, replace=False)] = n_src - rng.integers(0, 3, 7)  # the first texel
    q = _forged(p, corner=corner, tap=tap)
    want = resample.rows_out_of_bounds(q.ent, q.corner, q.tap, w, n_src)
    assert want >= 5
    with pytest.raises(plancache.Damaged, match=f"x: {want} rows index outside the source"):
        sparse.decode(q, w, n_src, "x")
    for n in (n_src - 1, n_src // 2):  # a smaller source: rows past its end
        want = resample.rows_out_of_bounds(p.ent, p.corner, p.tap, w, n)
        with pytest.raises(plancache.Damaged, match=f"{want} rows index outside"):
            sparse.decode(p, w, n, "x")


def test_a_weightless_entry_in_a_plain_row_is_refused():
    p = resample.plan(LatLong(), (1, 64, 128), Cube(), (6, 24, 24))
    ent = p.ent.copy()
    head = int(-1 - p.corner[p.corner < 0][0])
    assert ent[head] & 0xFFFF and ent[head] & 0xFFFF < sparse.PLAIN
    ent[head + 1] &= 0xFFFF  # its first entry's weight: 0
    q = _forged(p, ent=ent)
    assert resample.rows_out_of_bounds(q.ent, q.corner, q.tap, 128, 64 * 128) == 1
    with pytest.raises(plancache.Damaged, match="1 rows index outside"):
        sparse.decode(q, 128, 64 * 128, "x")


@pytest.mark.parametrize(
    "change",
    [
        lambda p: np.full_like(p.ent, 0xFFFF_FFFF),  # every head: a 2^32 - 1 long row
        lambda p: np.full_like(p.ent, 0x0001_7FFF),  # plain rows of 32767 entries
        lambda p: p.ent[:-1].copy(),  # the last row cut short
    ],
    ids=["long", "plain", "short"],
)
def test_rows_not_laid_out_as_a_plan_are_refused_without_reading_them(change):
    p = resample.plan(LatLong(), (1, 64, 128), Cube(), (6, 24, 24))
    with pytest.raises(plancache.Damaged, match="not laid out as a plan's|outside"):
        sparse.decode(_forged(p, ent=change(p)), 128, 64 * 128, "x")


def test_convert_uses_the_cached_plan_only_when_told_numpy_wins(tmp_path, monkeypatch):
    monkeypatch.setenv("LIGHTPROBE_CACHE", str(tmp_path))
    monkeypatch.setattr(plancache, "MIN_TEXELS", 1)
    monkeypatch.setattr(sparse, "_LAST", [])
    data = _map(LatLong(), 128, seed=5)
    shape = Cube().shape(24)
    resample._plan.cache_clear()
    assert (
        sparse.convert(data, LatLong(), Cube(), shape, None, sparse.KMAX, True) is None
    )  # no plan
    want = resample.resample(data, LatLong(), Cube(), shape)  # builds and stores it
    assert sparse.lookup(LatLong(), data.shape[:3], Cube(), shape, None, sparse.KMAX) is None
    monkeypatch.setattr(sparse, "worth_it", lambda *a: True)
    got = sparse.convert(data, LatLong(), Cube(), shape, None, sparse.KMAX, True)
    _close(got, want)
    other = sparse.convert(data, LatLong(), Cube(), shape, np.eye(3)[[1, 0, 2]], sparse.KMAX, True)
    assert other is None  # another rotation: another plan, not cached


def test_the_plan_format_constants_are_the_kernels():
    from lightprobe.kernels import resample as kr

    assert (sparse.FRAC_ONE, sparse.PLAIN) == (kr.FRAC_ONE, kr.PLAIN)


def test_worth_it_follows_the_measured_threshold_and_numba(monkeypatch):
    import sys

    monkeypatch.setattr(sparse, "NUMPY_ENTRIES", 1000)
    monkeypatch.delitem(sys.modules, "numba", raising=False)
    assert sparse.worth_it(100, 100, 100) and not sparse.worth_it(1000, 100, 100)
    monkeypatch.setitem(sys.modules, "numba", sys)
    assert not sparse.worth_it(100, 100, 100)


def test_damaged_rows_are_refused_or_read_only_inside_the_source():
    """A seeded mutation fuzzer over a plan's three index arrays (flipped bits,
    edge values, a shuffled stretch): numpy's decoding either refuses the
    plan or reads only texels inside the source, and it accepts only what
    the kernels' bounds check accepts (it is at least as strict: it also
    refuses rows not laid out as a plan's)."""
    rng = np.random.default_rng(19)
    src_shape, w = (1, 32, 64), 64
    n_src = 32 * 64
    p = resample.plan(LatLong(), src_shape, Cube(), (6, 12, 12))
    flat = _map(LatLong(), 64, seed=6).reshape(-1, 3)
    edges = np.array([0, 1, 0xFFFF, 0x8000, 0x7FFF, 0x10000, 2**31 - 1, 2**32 - 1], np.uint64)
    accepted = 0
    for _ in range(300):
        arrays = {a: getattr(p, a).copy() for a in ("ent", "corner", "tap")}
        name = ["ent", "corner", "tap"][rng.integers(3)]
        a = arrays[name]
        bits = a.view(np.uint32)
        k = rng.integers(a.size, size=rng.integers(1, 4))
        how = rng.integers(3)
        if how == 0:
            bits[k] ^= np.uint32(1) << rng.integers(32, size=k.size).astype(np.uint32)
        elif how == 1:
            bits[k] = edges[rng.integers(edges.size, size=k.size)].astype(np.uint32)
        else:
            i = int(rng.integers(max(a.size - 8, 1)))
            bits[i : i + 8] = rng.permutation(bits[i : i + 8])
        q = _forged(p, **arrays)
        kernel_bad = resample.rows_out_of_bounds(q.ent, q.corner, q.tap, w, n_src)
        try:
            rows = sparse.decode(q, w, n_src, "fuzz")
        except plancache.Damaged:
            continue
        accepted += 1
        assert kernel_bad == 0
        texels = np.concatenate([rows.corner, rows.corner + w + 1, rows.idx])
        assert texels.size == 0 or (texels.min() >= 0 and texels.max() < n_src)
        out = np.empty((q.corner.size, 3), np.float32)
        sparse.apply_rows(rows, flat, out)
        assert np.isfinite(out).all()
    assert 0 < accepted < 300  # both outcomes were exercised

"""The on-disk plan cache: a second process gets the same plan without building it."""

import numpy as np

from lightprobe import plancache, resample
from lightprobe.projections import Cube, LatLong


def test_plan_round_trips_through_the_disk_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LIGHTPROBE_CACHE", str(tmp_path))
    monkeypatch.setattr(plancache, "MIN_TEXELS", 1)
    resample._plan.cache_clear()
    args = (LatLong(), (1, 32, 64), Cube(), (6, 16, 16))
    built = resample.plan(*args)
    assert len([p for p in tmp_path.iterdir() if not p.name.startswith(".")]) == 1
    resample._plan.cache_clear()
    monkeypatch.setattr(resample, "_build_plan", None)  # a rebuild would fail
    loaded = resample.plan(*args)
    for a in resample._PLAN_ARRAYS:
        np.testing.assert_array_equal(getattr(loaded, a), getattr(built, a))
        # Built or loaded, read-only: one kernel type, compiled once.
        assert not getattr(built, a).flags.writeable and not getattr(loaded, a).flags.writeable
    assert loaded.full == built.full
    data = np.random.default_rng(0).random((1, 32, 64, 3), np.float32)
    resample._plan.cache_clear()
    out = resample.resample(data, *args[:1], args[2], args[3])
    assert out.shape == (6, 16, 16, 3)
    resample._plan.cache_clear()


def test_cache_off_and_trim(tmp_path, monkeypatch):
    monkeypatch.setenv("LIGHTPROBE_CACHE", "off")
    assert plancache.cache_dir() is None
    plancache.store("x", {}, {})  # no error, nothing written
    monkeypatch.setenv("LIGHTPROBE_CACHE", str(tmp_path))
    monkeypatch.setenv("LIGHTPROBE_CACHE_MAX", "1")
    arrays = {a: np.zeros(10) for a in resample._PLAN_ARRAYS}
    plancache.store("a", arrays, {"full": True})
    plancache.store("b", arrays, {"full": True})
    # over the size limit: the least recently used ones go
    assert len([p for p in tmp_path.iterdir() if not p.name.startswith(".")]) <= 1
    assert plancache.load("missing", resample._PLAN_ARRAYS) is None

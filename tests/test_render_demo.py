"""The demo's renders."""

from __future__ import annotations

import numpy as np

from lightprobe.generate import sky
from lightprobe.render.showcase import SPHERES, showcase


def test_showcase_renders_every_scene():
    out = dict(showcase(sky(128, sun_elevation=25.0), height=24, spp=1))
    assert list(out) == ["spheres", "teapot", "plane", "plane + bumps"]
    assert out["spheres"].shape == (24, 24 * len(SPHERES), 3)
    for img in out.values():
        assert img.dtype == np.float32 and np.all(np.isfinite(img)) and img.min() >= 0
    assert np.abs(out["plane"] - out["plane + bumps"]).max() > 0.1  # the bumps show

"""The demo's renders: spheres from mirror to diffuse, a glossy teapot, and a
plane with and without a normal map, all under one environment."""

from __future__ import annotations

import numpy as np

from ..envmap import EnvMap
from .camera import Camera
from .materials import parse_material
from .mesh import builtin
from .normalmap import get_normal_map
from .raster import transform_matrix
from .renderer import Instance, Scene, render
from .shading import Lighting

#: The row of spheres, mirror to diffuse.
SPHERES = ("mirror", "metal:0.15", "metal:0.4", "plastic:0.3", "plastic:0.7", "diffuse")


def showcase(env: EnvMap, height: int = 160, spp: int = 4) -> list[tuple[str, np.ndarray]]:
    """``(name, image)`` for each render (linear radiance, ``height`` pixels tall)."""
    lighting = Lighting(env, glossy_size=128, glossy_levels=6)  # thumbnails: half the cost
    n = len(SPHERES)
    row = [
        Instance(
            builtin("sphere"),
            parse_material(m),
            transform_matrix((2.2 * (i - (n - 1) / 2), 0.0, 0.0)),
        )
        for i, m in enumerate(SPHERES)
    ]
    wide = Camera(eye=(0.0, 1.0, 19.0), target=(0.0, 0.0, 0.0), fov=7.5)
    out = [("spheres", render(Scene(row, lighting, wide), n * height, height, spp=spp))]
    pot = [Instance(builtin("teapot"), parse_material("glossy:0.2", tint="1,0.78,0.34"))]
    cam = Camera(eye=(1.2, 1.3, 3.4), target=(0.0, 0.0, 0.0), fov=30.0)
    out.append(("teapot", render(Scene(pot, lighting, cam), height * 3 // 2, height, spp=spp)))
    cam = Camera(eye=(0.0, 1.1, 2.6), target=(0.0, 0.0, -0.5), fov=45.0)
    for name, nm in (("plane", None), ("plane + bumps", "bumps:6:0.35")):
        floor = Instance(
            builtin("plane"),
            parse_material("metal:0.05"),
            transform_matrix((0.0, 0.0, 0.0), None, 2.0),
            get_normal_map(nm),
        )
        out.append((name, render(Scene([floor], lighting, cam), height * 3 // 2, height, spp=spp)))
    return out

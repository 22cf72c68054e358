"""Two mirror spheres on a plastic floor, seeing each other through dynamic cube maps.

    python examples/render_dynamic.py out.png [BOUNCES]

Each sphere is ``dynamic``: before the final image, the scene is rendered
from its centre into a 128² cube map (without the sphere itself), and that
cube is its environment.  ``BOUNCES = 0`` shows the plain environment map
(neither sphere sees the other), 1 lets each see the other lit by the sky,
2 shows the reflection of the reflection.  Uses the real map
/work/shared/data/latlong/rooitou_park_1k.hdr when present, else the sky.
"""

import sys
from pathlib import Path

import lightprobe
from lightprobe.io.images import write_image
from lightprobe.render.camera import Camera
from lightprobe.render.materials import parse_material
from lightprobe.render.mesh import builtin
from lightprobe.render.raster import transform_matrix
from lightprobe.render.renderer import Instance, Scene, render
from lightprobe.render.shading import Lighting

MAP = Path("/work/shared/data/latlong/rooitou_park_1k.hdr")


def main(out: str, bounces: int = 2) -> None:
    env = lightprobe.load(MAP) if MAP.exists() else lightprobe.sky(1024, sun_elevation=35)
    chrome = parse_material("mirror", fresnel="exact")  # a conductor (gold-like eta, k)
    glass = parse_material("mirror", fresnel="schlick", ior=1.5, tint="1,0.9,0.8")
    objects = [
        Instance(
            builtin("sphere"), chrome, transform_matrix((-0.6, 0, 0), None, 0.5), dynamic=True
        ),
        Instance(builtin("sphere"), glass, transform_matrix((0.6, 0, 0), None, 0.5), dynamic=True),
        Instance(
            builtin("plane"), parse_material("plastic:0.5"), transform_matrix((0, -0.5, 0), None, 4)
        ),
    ]
    scene = Scene(objects, Lighting(env), Camera(eye=(0.0, 0.7, 3.0), fov=35))
    image = render(scene, 640, 400, spp=4, bounces=bounces)
    write_image(out, image, exposure=-1.0 if MAP.exists() else -4.0)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 2)

#!/usr/bin/env python
"""Benchmark the renderer (issue 4): speed, and what the split sum costs.

    python bench/render.py [--repeats N] [--no-demo] [--reference-spp N]

Everything is measured in one run, on the built-in sky (2048 x 1024):

1. 1024² skybox + mirror sphere (target <= 150 ms warm on 2 cores), and its
   frame by stage (rasterization, fragment stage, shading, skybox);
2. 1024² of a 100 000-triangle torus in ``glossy:0.3`` (target <= 0.5 s), the
   ``Lighting`` (prefiltered chain) built once beforehand and timed apart;
3. ``lightprobe demo`` as a whole process (target <= 10 s, numba cache warm);
4. the Monte Carlo reference's time per sample (``render(..., reference=N)``
   of a 128² plastic sphere, divided by shaded points x N);
5. split sum vs reference: a sphere in each of several materials at 128²,
   mean |split - reference| / mean reference over the sphere, and the same
   for a second reference with another seed (the Monte Carlo noise floor).

Warm repeats of 1 and 2 are interleaved; each number is the median.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
try:
    import lightprobe  # noqa: F401
except ImportError:  # not installed: use the source tree
    sys.path.insert(0, str(ROOT / "src"))

from lightprobe.generate import sky  # noqa: E402
from lightprobe.render.camera import Camera  # noqa: E402
from lightprobe.render.materials import parse_material  # noqa: E402
from lightprobe.render.mesh import builtin, torus  # noqa: E402
from lightprobe.render.raster import Placed, fragment_stage, rasterize, vertex_stage  # noqa: E402
from lightprobe.render.renderer import Instance, Scene, render  # noqa: E402
from lightprobe.render.shading import Lighting  # noqa: E402

MATERIALS = ("plastic:0.3", "plastic:0.7", "metal:0.1", "metal:0.4", "glossy:0.8", "diffuse")


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def stages(scene: Scene, width: int, height: int, repeats: int) -> dict[str, float]:
    """Median seconds of each stage of ``render(scene)`` (one object, at 1 spp)."""
    obj = scene.objects[0]
    world = vertex_stage([Placed(obj.mesh, obj.matrix)])
    frag = rasterize(world, scene.camera, width, height)
    normal, view, _, _ = fragment_stage(world, frag)
    image = np.empty((height * width, 3), np.float32)
    cam = scene.camera.ray_table(width / height)
    steps = {
        "rasterization (coverage, compaction)": lambda: rasterize(
            world, scene.camera, width, height
        ),
        "fragment stage (normals, views)": lambda: fragment_stage(world, frag),
        "shading": lambda: scene.lighting.shade(
            normal, view, frag.obj, [obj.material], image, frag.pix
        ),
        "skybox": lambda: scene.lighting.background(frag.tri, cam, image),
    }
    return {k: statistics.median(_timed(f)[0] for _ in range(repeats)) for k, f in steps.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-demo", action="store_true")
    ap.add_argument("--reference-spp", type=int, default=1024)
    args = ap.parse_args()
    import numba

    print(
        f"lightprobe render benchmark, {numba.get_num_threads()} numba threads, "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    env = sky(2048, sun_elevation=35.0, sun_azimuth=150.0)
    lighting = Lighting(env)
    mirror = Scene([Instance(builtin("sphere"), parse_material("mirror"))], lighting)
    mesh = torus(rings=500, sides=100)
    glossy = Scene(
        [Instance(mesh, parse_material("glossy:0.3"))], lighting, Camera(eye=(0.0, 2.0, 3.0))
    )
    first_mirror, _ = _timed(lambda: render(mirror, 1024, 1024))
    prefilter_s, _ = _timed(lambda: lighting.glossy)
    first_glossy, _ = _timed(lambda: render(glossy, 1024, 1024))
    times = {"mirror": [], "glossy": []}
    for _ in range(args.repeats):
        times["mirror"].append(_timed(lambda: render(mirror, 1024, 1024))[0])
        times["glossy"].append(_timed(lambda: render(glossy, 1024, 1024))[0])
    print("\n| case | first call | warm (median) | target |\n|---|---|---|---|")
    print(
        f"| 1024² skybox + mirror sphere | {first_mirror:.2f} s | "
        f"{statistics.median(times['mirror']) * 1e3:.0f} ms | 150 ms |"
    )
    print(
        f"| 1024² 100k-triangle torus, glossy:0.3 | {first_glossy:.2f} s | "
        f"{statistics.median(times['glossy']) * 1e3:.0f} ms | 500 ms |"
    )
    print(
        f"| prefiltered chain for the glossy case (once per environment) | "
        f"{prefilter_s:.2f} s | | |"
    )
    print("\n| 1024² mirror frame, stage | median |\n|---|---|")
    for name, t in stages(mirror, 1024, 1024, args.repeats).items():
        print(f"| {name} | {t * 1e3:.1f} ms |")
    if not args.no_demo:
        cmd = [sys.executable, "-m", "lightprobe.cli", "demo", "--out"]
        demo = []
        with tempfile.TemporaryDirectory() as tmp:
            for k in range(3):
                t, proc = _timed(
                    lambda k=k: subprocess.run([*cmd, f"{tmp}/d{k}"], capture_output=True)
                )
                if proc.returncode:
                    print(proc.stderr.decode()[-2000:])
                    return 1
                demo.append(t)
        print(
            f"| `lightprobe demo` (process; first, then median of the rest) | {demo[0]:.1f} s | "
            f"{statistics.median(demo[1:]):.1f} s | 10 s |"
        )
    ball = Camera(eye=(0.0, 0.0, 3.2), fov=45.0)

    def sphere(material, **kw):
        scene = Scene(
            [Instance(builtin("sphere"), parse_material(material))], lighting, ball, (0, 0, 0)
        )
        return render(scene, 128, 128, **kw)

    spp = args.reference_spp
    img = sphere("plastic:0.3", reference=16)  # compile
    points = int(np.count_nonzero(np.any(img > 0, axis=-1)))
    t, _ = _timed(lambda: sphere("plastic:0.3", reference=spp))
    print(
        f"\nreference mode: {t / (points * spp) * 1e9:.0f} ns per sample "
        f"({points} points x {spp} spp in {t:.2f} s)"
    )
    print(
        f"\n| material | split sum vs reference ({spp} spp) | reference vs reference "
        "(another seed) |\n|---|---|---|"
    )
    for m in MATERIALS:
        split = sphere(m)
        ref = sphere(m, reference=spp)
        ref2 = sphere(m, reference=spp, seed=1)
        mask = np.any(ref > 0, axis=-1)
        scale = float(np.mean(ref[mask]))
        d = float(np.mean(np.abs(split[mask] - ref[mask]))) / scale
        noise = float(np.mean(np.abs(ref2[mask] - ref[mask]))) / scale
        print(f"| {m} | {100 * d:.2f}% | {100 * noise:.2f}% |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

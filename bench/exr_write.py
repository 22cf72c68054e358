#!/usr/bin/env python
"""The EXR write of a conversion's output: OpenImageIO's ZIP writer beside
lightprobe.io.exr with zlib's run-length strategy (its default) and with
zlib's default strategy at two levels, on two threads and one.

    python bench/exr_write.py [--rounds 5] [--sizes 512,1024]

The images are the hcross crosses of rooitou_park converted to cubes of
each size (half floats, as ``lightprobe convert`` writes them), made once in
this process.  Every writer writes each image once per round, interleaved;
the table gives the median wall time, the median CPU time of this process
(all threads) and the file size, and each writer's wall time as a ratio
to OpenImageIO's in the same rounds.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))
DATA = HERE.parent.parent / "shared" / "data" / "latlong" / "rooitou_park_1k.hdr"


def oiio_write(path, half, compression="zip"):
    import OpenImageIO as oiio

    h, w, c = half.shape
    out = oiio.ImageOutput.create(str(path))
    spec = oiio.ImageSpec(w, h, c, oiio.HALF)
    spec.channelnames = ("R", "G", "B")
    spec.attribute("compression", compression)
    assert out.open(str(path), spec) and out.write_image(half) and out.close()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--sizes", default="512,1024")
    a = ap.parse_args(argv)
    if not DATA.exists():
        raise SystemExit(f"{DATA} not found: this benchmark needs ../shared/data")
    import lightprobe
    from lightprobe.io import exr
    from lightprobe.io.layouts import faces_to_layout

    env = lightprobe.load(DATA)
    images = {}
    for n in map(int, a.sizes.split(",")):
        src = env.to("latlong", 4 * n) if 4 * n != env.shape[2] else env
        cube = src.to("cube", n)
        images[n] = faces_to_layout(cube.faces, "hcross").astype("float16")
    writers = {"OpenImageIO zip": oiio_write}
    writers["OpenImageIO zip:1"] = lambda p, x: oiio_write(p, x, "zip:1")

    def prep(path, x):  # the numpy part of ours alone (heights are multiples of 16)
        u = exr.words(x)
        exr._predicted(u.reshape(-1, exr.LINES, *u.shape[1:]))

    def strategy(st, level=1, threads=None):  # ours with another zlib strategy
        def write(p, x):
            keep, exr.STRATEGY = exr.STRATEGY, st
            try:
                exr.write(p, x, level=level, threads=threads)
            finally:
                exr.STRATEGY = keep

        return write

    writers["ours, reorder and predictor only"] = prep
    writers["ours, Z_RLE (default)"] = lambda p, x: exr.write(p, x)
    writers["ours, Z_RLE, 1 thread"] = lambda p, x: exr.write(p, x, threads=1)
    for level in (1, 2):
        writers[f"ours, level {level}, default strategy"] = strategy(zlib.Z_DEFAULT_STRATEGY, level)
    writers["ours, level 1, default strategy, 1 thread"] = strategy(zlib.Z_DEFAULT_STRATEGY, 1, 1)
    got = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(a.rounds):
            for n, img in images.items():
                for name, write in writers.items():
                    path = Path(tmp) / "x.exr"
                    t, c = time.perf_counter(), time.process_time()
                    write(path, img)
                    size = path.stat().st_size if path.exists() else 0
                    got.setdefault((n, name), []).append(
                        (time.perf_counter() - t, time.process_time() - c, size)
                    )
                    path.unlink(missing_ok=True)
    print(f"EXR writes, median of {a.rounds} interleaved rounds, {os.cpu_count()} CPUs, "
          f"load {os.getloadavg()[0]:.1f}")  # fmt: skip
    print()
    print("| image | writer | wall | CPU | size | wall / OpenImageIO's |")
    print("|---|---|---|---|---|---|")
    for n, img in images.items():
        base = statistics.median(r[0] for r in got[n, "OpenImageIO zip"])
        for name in writers:
            rows = got[n, name]
            wall, cpu = (statistics.median(r[i] for r in rows) for i in (0, 1))
            size = rows[-1][2] / 1e6
            label = f"cube {n} hcross {img.shape[1]}x{img.shape[0]}"
            print(f"| {label} | {name} | {wall:.3f} s | {cpu:.3f} s | {size:.2f} MB "
                  f"| {wall / base:.2f} |")  # fmt: skip


if __name__ == "__main__":
    main()

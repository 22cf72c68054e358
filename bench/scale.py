#!/usr/bin/env python
"""The biggest maps: 4k, 8k, 16k and 24k lat-longs to cube maps, beside py360convert.

    python bench/scale.py [--quick] [--sizes 4k,8k,16k,24k] [--rounds N] [--repeats N]
                          [--in-process]
    python bench/scale.py --operators [--sizes ...] [--repeats N]

Inputs are lat-longs of width 4096, 8192, 16384 and 24576, generated once
(a smooth sky gradient, a 5° checker and a sun disc clamped to the half
float range) and written as half EXR under ``~/.cache/lightprobe-bench/scale``
(or ``$XDG_CACHE_HOME``); each becomes a cube of 1024, 2048, 4096 and 4096.
``--quick`` runs the 4k and 8k cases only.

Each case runs, round after round (``--rounds``, tools interleaved within a
round so that a burst of load hits both alike):

* whole process: ``python -m lightprobe convert IN OUT --to cube --size N``
  with a fresh plan cache ("first") and again with the cache it left
  ("again": the plan, or for a streamed conversion its sample grids);
  py360convert's OpenCV path as a script that reads the same file with the
  same reader, runs ``e2c`` and writes a half EXR.  Wall time and
  peak RSS from ``/usr/bin/time`` (or ``resource`` where that is missing).
* in process: one process per tool that reads the input, then times the
  first conversion and ``--repeats`` more (their median), reporting its own
  peak RSS.

``--operators`` times lightprobe alone in process, streamed (whatever the
plan's size) with the plan's taps everywhere (``method="stream-plan"``) and
as a big map is (``"stream"``: column-halved levels at the poles), one
process each in the same run, wall and CPU seconds of the first call and
the median of ``--repeats`` more (which read the kept sample grids).

``--in-process`` skips the whole-process runs.  Cells are medians over the
rounds; ratios are py360convert / lightprobe.
Results go in bench/README.md, "Scale".
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: Lat-long width -> cube face; "1k" is a smoke test, not in the default run.
CASES = {
    "1k": (1024, 256),
    "4k": (4096, 1024),
    "8k": (8192, 2048),
    "16k": (16384, 4096),
    "24k": (24576, 4096),
}
TIME = shutil.which("time") or ("/usr/bin/time" if Path("/usr/bin/time").exists() else None)


def cache_root() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "lightprobe-bench" / "scale"


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + e.get("PYTHONPATH", "")
    return e


# --------------------------------------------------------------------- inputs
def make_input(width: int) -> Path:
    """The ``width`` lat-long, generated a band of rows at a time into float16."""
    path = cache_root() / f"latlong_{width}.exr"
    if path.exists():
        return path
    import numpy as np

    from lightprobe.io.images import write_image

    path.parent.mkdir(parents=True, exist_ok=True)
    h = width // 2
    out = np.empty((h, width, 3), np.float16)
    sun = np.array([0.5, 0.5, -0.70710678])  # 30° up, 45° round from -Z toward +X
    phi = 2 * np.pi * ((np.arange(width) + 0.5) / width - 0.5)
    step = max(1, (1 << 20) // width)
    for y0 in range(0, h, step):
        theta = np.pi * (np.arange(y0, min(h, y0 + step)) + 0.5) / h
        st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
        d = np.stack(np.broadcast_arrays(st * np.sin(phi), ct, -st * np.cos(phi)), axis=-1)
        checker = (np.floor(np.degrees(phi) / 5) + np.floor(np.degrees(theta) / 5)[:, None]) % 2
        base = (0.2 + 0.8 * np.clip(d[..., 1], 0, 1)) * (0.7 + 0.3 * checker)
        rgb = base[..., None] * np.array([0.6, 0.8, 1.0])
        rgb += np.where(d @ sun > np.cos(np.radians(0.6)), 60000.0, 0.0)[..., None]
        out[y0 : y0 + rgb.shape[0]] = np.minimum(rgb, 65000.0)
    write_image(path, out, dtype="half")
    return path


# --------------------------------------------------------------------- workers
P360_SCRIPT = """
import sys, numpy as np, py360convert, py360convert.utils as u
from lightprobe.io.images import read_image, write_image
assert u.cv2 is not None, "py360convert's OpenCV path needs cv2"
img = read_image(sys.argv[1]).pixels
dice = py360convert.e2c(img, face_w=int(sys.argv[3]), mode="bilinear")
write_image(sys.argv[2], np.ascontiguousarray(dice, np.float32), dtype="half")
"""


def worker(tool: str, src: str, size: int, repeats: int) -> None:
    """In process: read, then the first and repeated conversions; JSON on stdout."""
    from lightprobe.io.images import read_image

    img = read_image(src).pixels
    if tool == "lightprobe":
        from lightprobe.envmap import EnvMap
        from lightprobe.projections import get_projection

        env_map = EnvMap(img[None], get_projection("latlong"))

        def convert():
            return env_map.to("cube", size).faces
    else:
        import py360convert

        def convert():
            return py360convert.e2c(img, face_w=size, mode="bilinear")

    t = time.perf_counter()
    out = convert()
    first = time.perf_counter() - t
    del out
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = convert()
        times.append(time.perf_counter() - t)
        del out
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    again = statistics.median(times) if times else None
    print(json.dumps({"first": first, "again": again, "rss": rss}))


def operators(src: str, size: int, repeats: int, method: str) -> None:
    """In process, lightprobe only: ``resample`` with ``method`` (``stream`` or
    ``stream-plan``, the plan's taps streamed), first and repeated calls' wall
    and CPU seconds; JSON on stdout."""
    import numpy as np

    from lightprobe import resample as rs
    from lightprobe.io.images import read_image
    from lightprobe.projections import get_projection

    x = read_image(src).pixels[None]
    sp, dp = get_projection("latlong"), get_projection("cube")
    small = np.ascontiguousarray(x[:, ::16, ::16])
    rs.resample(small, sp, dp, dp.shape(size // 16), method=method)  # compiled or loaded
    runs = []
    for _ in range(1 + repeats):
        t, c = time.perf_counter(), time.process_time()
        out = rs.resample(x, sp, dp, dp.shape(size), method=method)
        runs.append((time.perf_counter() - t, time.process_time() - c))
        del out
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"runs": runs, "rss": rss}))


def operator_table(names: list[str], repeats: int) -> str:
    """``--operators``: the streamed operator with and without column-halved
    levels, one process each, alternating, in the same run."""
    lines = [
        "| case | method | first: s / CPU-s | repeated: s / CPU-s | peak GB |",
        "|---|---|---|---|---|",
    ]
    for name in names:
        width, size = CASES[name]
        src = make_input(width)
        with tempfile.TemporaryDirectory(prefix="lp-scale-") as tmp:
            for method in ("stream-plan", "stream"):
                e = env()
                e["LIGHTPROBE_CACHE"] = str(Path(tmp) / method)
                cmd = [sys.executable, __file__, "--operators-worker", str(src), str(size)]
                done = subprocess.run([*cmd, str(repeats), method], env=e, capture_output=True,
                                      text=True)  # fmt: skip
                if done.returncode != 0:
                    raise SystemExit(f"{method} failed:\n{done.stderr[-3000:]}")
                r = said(method, json.loads(done.stdout.strip().splitlines()[-1]))
                (fw, fc), again = r["runs"][0], r["runs"][1:]
                rep = "not run"
                if again:
                    rw = statistics.median(w for w, _ in again)
                    rc = statistics.median(c for _, c in again)
                    rep = f"{rw:.1f} / {rc:.1f}"
                lines.append(f"| {name} -> {size} | {method} | {fw:.1f} / {fc:.1f} | {rep} "
                             f"| {r['rss'] / 1e9:.2f} |")  # fmt: skip
    return "\n".join(lines)


def said(label: str, value):
    """``value``, after telling stderr what was measured (a run cut short keeps it)."""
    print(f"  {label}: {value}", file=sys.stderr, flush=True)
    return value


def timed(cmd: list[str], environ: dict) -> tuple[float, int]:
    """Wall seconds and peak RSS (bytes) of a whole process."""
    if TIME:
        cmd = [TIME, "-f", "TIMED %e %M", *cmd]
    t = time.perf_counter()
    done = subprocess.run(cmd, env=environ, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed:\n{done.stderr[-3000:]}")
    if TIME:
        line = [x for x in done.stderr.splitlines() if x.startswith("TIMED ")][-1]
        return float(line.split()[1]), int(line.split()[2]) * 1024
    return wall, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024


def in_process(tool: str, src: Path, size: int, repeats: int, environ: dict) -> dict:
    cmd = [sys.executable, __file__, "--worker", tool, str(src), str(size), str(repeats)]
    done = subprocess.run(cmd, env=environ, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{tool} in process failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def run_case(name: str, rounds: int, repeats: int, whole_process: bool = True) -> dict:
    width, size = CASES[name]
    src = make_input(width)
    cells: dict[str, list] = {}
    sys.path.insert(0, str(ROOT / "src"))
    from lightprobe.resample import is_tiled

    tiled = is_tiled((1, width // 2, width), (6, size, size))
    with tempfile.TemporaryDirectory(prefix="lp-scale-") as tmp:
        out = Path(tmp) / "cube.exr"
        for r in range(rounds):
            e = env()
            e["LIGHTPROBE_CACHE"] = str(Path(tmp) / f"plans{r}")  # first: an empty cache
            lp = [sys.executable, "-m", "lightprobe", "convert", str(src), str(out)]
            lp += ["--to", "cube", "--size", str(size)]
            if whole_process:
                cells.setdefault("lp first", []).append(said("lp first", timed(lp, e)))
                # again: the plan (or, streamed, the sample grids) from the cache the first left
                cells.setdefault("lp again", []).append(said("lp again", timed(lp, e)))
                p3 = [sys.executable, "-c", P360_SCRIPT, str(src), str(out), str(size)]
                cells.setdefault("p360", []).append(said("p360", timed(p3, e)))
            e["LIGHTPROBE_CACHE"] = str(Path(tmp) / f"inproc{r}")
            lp_in = in_process("lightprobe", src, size, repeats, e)
            cells.setdefault("lp in", []).append(said("lp in", lp_in))
            cells.setdefault("p360 in", []).append(
                said("p360 in", in_process("p360", src, size, repeats, e))
            )
            print(f"  {name} round {r + 1}/{rounds} done", file=sys.stderr, flush=True)
    med = statistics.median
    whole = [k for k in cells if not k.endswith(" in")]
    res = {k: (med(w for w, _ in cells[k]), max(m for _, m in cells[k])) for k in whole}
    res["tiled"] = tiled
    for k in ("lp in", "p360 in"):
        v = cells[k]
        again = [x["again"] for x in v if x["again"] is not None]
        first = med(x["first"] for x in v)
        res[k] = (first, med(again) if again else None, max(x["rss"] for x in v))
    res["bytes"] = (width * width // 2 + 6 * size * size) * 3 * 4  # input + output, float32
    return res


def table(name: str, r: dict) -> str:
    width, size = CASES[name]
    gb = 1e9
    io = r["bytes"] / gb
    lines = [
        f"### {name}: lat-long {width}x{width // 2} -> cube {size} "
        f"(input + output as float32: {io:.2f} GB)",
        "",
        "| | lightprobe | py360convert cv2 | ratio p360 / lp |",
        "|---|---:|---:|---:|",
    ]
    p_wall, p_rss = r.get("p360", (None, None))
    again = "whole process, again" + (" (streamed: grids cached)" if r["tiled"] else "")
    for key, label in (("lp first", "whole process, first"), ("lp again", again)):
        if key not in r:
            continue
        w, m = r[key]
        lines.append(
            f"| {label}: s / peak GB | {w:.1f} / {m / gb:.2f} | {p_wall:.1f} / {p_rss / gb:.2f} "
            f"| {p_wall / w:.2f} |"
        )
    lf, la, lm = r["lp in"]
    pf, pa, pm = r["p360 in"]
    lines.append(f"| in process, first call: s | {lf:.2f} | {pf:.2f} | {pf / lf:.2f} |")
    if la is not None and pa is not None:
        lines.append(f"| in process, repeated: s | {la:.2f} | {pa:.2f} | {pa / la:.2f} |")
    lines.append(f"| in process, peak GB | {lm / gb:.2f} | {pm / gb:.2f} | |")
    if "lp first" in r:
        lines.append(
            f"| peak / (input + output), whole process first | {r['lp first'][1] / r['bytes']:.2f} "
            f"| {p_rss / r['bytes']:.2f} | |"
        )
    return "\n".join(lines)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        worker(sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5]))
        return
    if len(sys.argv) > 1 and sys.argv[1] == "--operators-worker":
        operators(sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5])
        return
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="4k and 8k only")
    ap.add_argument("--sizes", help="comma list of 4k, 8k, 16k, 24k")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3, help="repeated calls in process (0: none)")
    ap.add_argument(
        "--operators", action="store_true", help="in process: streamed with and without rips"
    )
    ap.add_argument(
        "--in-process", action="store_true", help="the in-process runs only (no whole process)"
    )
    a = ap.parse_args()
    names = a.sizes.split(",") if a.sizes else (["4k", "8k"] if a.quick else list(CASES)[1:])
    bad = [n for n in names if n not in CASES]
    if bad:
        raise SystemExit(f"--sizes: unknown {', '.join(bad)}; choose from {', '.join(CASES)}")
    sys.path.insert(0, str(ROOT / "src"))
    load = os.getloadavg()[0]
    rounds = "operators, one round" if a.operators else f"rounds {a.rounds}"
    print(f"# scale, {time.strftime('%Y-%m-%d %H:%M')}, load {load:.1f}, {rounds}\n")
    if a.operators:
        print(operator_table(names, a.repeats), flush=True)
        return
    for name in names:
        print(table(name, run_case(name, a.rounds, a.repeats, not a.in_process)), flush=True)
        print()


if __name__ == "__main__":
    main()

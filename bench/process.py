#!/usr/bin/env python
"""Whole processes: lightprobe's commands beside py360convert, skylibs and cmft.

    python bench/process.py [--rounds 5] [--sizes 1k,2k,4k]
                            [--cases e2c,e2c-hdr,c2e,irr,sh,info] [--no-phases]

Every cell is a whole process started from a shell (interpreter start,
imports, reading, work, writing, exit), the median wall time of ``--rounds``
interleaved rounds: each round runs every tool of every case once, so a
burst of load on the shared machine hits them alike.  A second table gives
the same processes' CPU seconds (user + system, every thread), steadier
than wall time where other work shares the cores.  Ratios are the peer's
median over lightprobe's (below 1: the peer is faster).  ``--baseline SRC`` runs another tree's
lightprobe (its ``src`` folder, e.g. the main branch's, exported) as one more
column, for a before/after in the same rounds.

Inputs: rooitou_park_1k.hdr from ../shared/data/latlong, upscaled once by
lightprobe (lat-long area resampling) to 2048 and 4096 wide, written as
.hdr (RGBE, what cmft reads) and .exr, and a 512 cube (hcross .hdr) for
cube -> lat-long, in ``~/.cache/lightprobe-bench/process`` (or
``$XDG_CACHE_HOME``).  Every tool reads the .hdr.  Cases:

* ``e2c``: lat-long 1k/2k/4k -> cube 256/512/1024, an EXR out (half, zip;
  cmft writes .hdr: it has no EXR writer);
* ``e2c-hdr`` (with ``e2c``): the same conversions with lightprobe writing
  the RGBE .hdr hcross cmft writes, beside cmft's row again;
* ``c2e``: cube 512 -> lat-long 2048;
* ``irr``: irradiance cube 32² (lightprobe: SH, its default; cmft:
  ``--filter irradiance``, also SH);
* ``sh``: the 9 SH coefficients (cmft ``--filter shcoeffs``);
* ``info``: ``lightprobe info`` alone (no peer prints statistics).

py360convert runs twice, with its scipy sampler and with OpenCV's (when
``cv2`` imports); each peer is a small ``python -c`` script reading and
writing through OpenImageIO, as lightprobe does.  A peer that is not
installed, or cmft where it cannot be built (``bench/peers.py``), is skipped
with a message.  lightprobe's numba cache and plan cache are warm (one
untimed run of each command first), and its modules' bytecode is cached, as
pip's install leaves it (``PYTHONDONTWRITEBYTECODE`` is unset for the runs).

The floor line times processes that only start Python and import numpy
and OpenImageIO (and numba): what no command of ours can go below.  The
phases table (``--no-phases`` skips it) times one lightprobe process of
each case from inside, started as the console command starts: numpy's
import, the rest of ``lightprobe.cli``'s, the read, numba's import and its
registries (what the first kernel a process loads costs; only a conversion
whose cached plan the kernels apply imports numba at all, the "product"
column says which way it ran, and the script checks that the others do
not), the command's work (with the kernels it loads from numba's cache,
timed and counted) and the write, each the median of ``--rounds``; with
``--baseline``, the baseline's phases too, interleaved with lightprobe's.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = ROOT.parent / "shared" / "data" / "latlong" / "rooitou_park_1k.hdr"
CACHE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "lightprobe-bench"
CACHE = CACHE / "process"
SIZES = {"1k": (1024, 256), "2k": (2048, 512), "4k": (4096, 1024)}

sys.path.insert(0, str(HERE))
import peers  # noqa: E402  (bench/peers.py, beside this file)

# ------------------------------------------------------------- peer scripts
_IO = """
import sys, numpy as np, OpenImageIO as oiio
def read(p):
    i = oiio.ImageInput.open(p); a = i.read_image(0, 0, 0, 3, oiio.FLOAT); i.close(); return a
def write(p, a):
    a = np.ascontiguousarray(a, np.float32); o = oiio.ImageOutput.create(p)
    s = oiio.ImageSpec(a.shape[1], a.shape[0], a.shape[2], oiio.HALF)
    s.attribute("compression", "zip"); o.open(p, s); o.write_image(a); o.close()
"""
_P360 = (
    _IO
    + """
import py360convert, py360convert.utils as u
if sys.argv[1] == "scipy": u.cv2 = None
elif u.cv2 is None: sys.exit("no cv2")
"""
)
P360_E2C = (
    _P360
    + """
write(sys.argv[3], py360convert.e2c(read(sys.argv[2]), face_w=int(sys.argv[4]), mode="bilinear"))
"""
)
P360_C2E = (
    _P360
    + """
w = int(sys.argv[4])
write(sys.argv[3], py360convert.c2e(read(sys.argv[2]), w // 2, w, mode="bilinear"))
"""
)
SKY = (
    _IO
    + """
from envmap import EnvironmentMap
e = EnvironmentMap(read(sys.argv[2]), sys.argv[1])  # its own .hdr reader refuses RLE
if sys.argv[1] == "latlong": write(sys.argv[3], e.convertTo("cube", 4 * int(sys.argv[4])).data)
else: write(sys.argv[3], e.convertTo("latlong", int(sys.argv[4]) // 2).data)
"""
)


def have(module: str) -> bool:
    probe = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True)
    return probe.returncode == 0


def lp(*args) -> list[str]:
    return [sys.executable, "-m", "lightprobe", *map(str, args)]


#: ``--baseline SRC``: another tree's ``src`` folder, run as one more tool.
BASELINE: list[Path] = []


def with_baseline(tools: dict) -> dict:
    """Add the baseline's run of lightprobe's command, right after lightprobe's."""
    if not BASELINE:
        return tools
    run = ["env", f"PYTHONPATH={BASELINE[0]}", *tools["lightprobe"]]
    return {"lightprobe": tools["lightprobe"], "baseline": run} | tools


def cmft_args(binary, src, out, filt, face, fmt="hcross", extra=()) -> list[str]:
    return [
        str(binary), "--input", str(src), "--filter", filt, "--srcFaceSize", "0",
        "--dstFaceSize", str(face), "--useOpenCL", "false", "--numCpuProcessingThreads", "3",
        "--outputNum", "1", "--output0", str(out), "--output0params",
        f"hdr,rgbe,{fmt}", *extra,
    ]  # fmt: skip


# ------------------------------------------------------------------ inputs
def inputs() -> dict:
    """The .hdr / .exr inputs, made once (lightprobe, in this process)."""
    CACHE.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(ROOT / "src"))
    files = {}
    for name, (w, _) in SIZES.items():
        hdr, exr = CACHE / f"rooitou_{name}.hdr", CACHE / f"rooitou_{name}.exr"
        if not (hdr.exists() and exr.exists()):
            import lightprobe

            env = lightprobe.load(DATA)
            if w != env.shape[2]:
                env = env.to("latlong", w)
            lightprobe.save(env, hdr)
            lightprobe.save(env, exr, dtype="float")
        files[name] = hdr
        files[f"{name} exr"] = exr
    cube = CACHE / "rooitou_cube512.hdr"
    if not cube.exists():
        import lightprobe

        lightprobe.save(lightprobe.load(files["2k"]).to("cube", 512), cube, layout="hcross")
    vcross = CACHE / "rooitou_cube512_vcross.hdr"  # skylibs reads vertical crosses
    if not vcross.exists():
        import lightprobe

        lightprobe.save(lightprobe.load(cube), vcross, layout="vcross")
    files["cube512"], files["vcross512"] = cube, vcross
    return files


def cases(files: dict, out: Path, sizes, wanted) -> list:
    """(case label, {tool: argv}) for every case."""
    cm = peers.cmft()
    p360 = have("py360convert")
    cv2 = p360 and have("cv2")
    sky = have("envmap")
    for tool, ok in (("py360convert", p360), ("cv2 (py360convert's OpenCV path)", cv2),
                     ("skylibs", sky)):  # fmt: skip
        if not ok:
            print(f"{tool} skipped: not installed", file=sys.stderr)
    rows = []
    for name in sizes:
        w, face = SIZES[name]
        src = files[name]
        if "e2c" in wanted:
            t = {"lightprobe": lp("convert", src, out / f"lp_{name}.exr", "--to", "cube",
                                  "--size", face)}  # fmt: skip
            if p360:
                for be in ("scipy", "cv2") if cv2 else ("scipy",):
                    t[f"py360 {be}"] = [sys.executable, "-c", P360_E2C, be, src,
                                        out / f"p_{be}_{name}.exr", face]  # fmt: skip
            if sky:
                t["skylibs"] = [sys.executable, "-c", SKY, "latlong", src, out / f"s_{name}.exr",
                                face]  # fmt: skip
            if cm:
                t["cmft"] = cmft_args(cm, src, out / f"c_{name}", "none", face, "hcross")
            rows.append((f"lat-long {w} -> cube {face}, EXR out", with_baseline(t)))
            if "e2c-hdr" in wanted:  # the format cmft writes (RGBE .hdr), beside it
                t = {"lightprobe": lp("convert", src, out / f"lp_{name}.hdr", "--to", "cube",
                                      "--size", face)}  # fmt: skip
                if cm:
                    t["cmft"] = cmft_args(cm, src, out / f"ch_{name}", "none", face, "hcross")
                rows.append((f"lat-long {w} -> cube {face}, HDR out", with_baseline(t)))
        if "irr" in wanted:
            t = {"lightprobe": lp("irradiance", src, out / f"lpi_{name}.exr")}
            if cm:
                t["cmft"] = cmft_args(cm, src, out / f"ci_{name}", "irradiance", 32, "hcross")
            rows.append((f"irradiance (SH, 32²) of lat-long {w}", with_baseline(t)))
        if "sh" in wanted:
            t = {"lightprobe": lp("sh", src, "-o", out / f"lps_{name}.json")}
            if cm:
                t["cmft"] = cmft_args(cm, src, out / f"cs_{name}", "shcoeffs", 32)
            rows.append((f"SH coefficients of lat-long {w}", with_baseline(t)))
        if "info" in wanted:
            rows.append((f"info of lat-long {w}", with_baseline({"lightprobe": lp("info", src)})))
            if name == "2k":
                t = {"lightprobe": lp("info", files[f"{name} exr"])}
                rows.append((f"info of lat-long {w} (EXR)", with_baseline(t)))
    if "c2e" in wanted:
        cube = files["cube512"]
        t = {"lightprobe": lp("convert", cube, out / "lp_c2e.exr", "--to", "latlong",
                              "--size", 2048)}  # fmt: skip
        if p360:
            for be in ("scipy", "cv2") if cv2 else ("scipy",):
                t[f"py360 {be}"] = [sys.executable, "-c", P360_C2E, be, cube,
                                    out / f"p_{be}_c2e.exr", 2048]  # fmt: skip
        if sky:
            vcross = files["vcross512"]
            t["skylibs"] = [sys.executable, "-c", SKY, "cube", vcross, out / "s_c2e.exr", 2048]
        if cm:
            t["cmft"] = cmft_args(cm, cube, out / "c_c2e", "none", 512, "latlong")
        rows.append(("cube 512 -> lat-long 2048", with_baseline(t)))
    return rows


# ------------------------------------------------------------------ phases
PHASES = r"""
import sys, time, json
t0 = time.perf_counter()
from lightprobe.entry import import_numpy, light_numba  # as the console command starts
light_numba()
import_numpy()
t1 = time.perf_counter()
sys.modules.setdefault("scipy.linalg.cython_blas", None); sys.modules.setdefault("cffi", None)
import lightprobe.cli
t2 = time.perf_counter()
kind, src, out, size = sys.argv[1:5]
loads = []
from lightprobe import load, save
env = load(src)
t_read = t3 = time.perf_counter()
numba_path = False
if kind in ("e2c", "c2e"):  # the numpy path (a cached plan, lightprobe.sparse) or numba's?
    from lightprobe import sparse
    from lightprobe.projections import get_projection
    proj = get_projection("cube" if kind == "e2c" else "latlong")
    shape = proj.shape(int(size))
    numba_path = sparse.lookup(env.projection, env.shape, proj, shape, env.frame.T,
                               sparse.KMAX) is None
t3 = time.perf_counter()  # (the look-up is the conversion's again, in its work)
if numba_path:  # numba's import and registries (the first kernel load) apart
    import numba
    t4 = time.perf_counter()
    from numba.core import caching
    from numba.core.registry import cpu_target
    cpu_target.target_context.refresh()
    load_overload = caching.Cache.load_overload
    def timed_load(self, *a, **k):  # each kernel loaded from numba's cache, timed
        t = time.perf_counter()
        try:
            return load_overload(self, *a, **k)
        finally:
            loads.append(time.perf_counter() - t)
    caching.Cache.load_overload = timed_load
else:
    t4 = t3
t5 = time.perf_counter()
if kind == "e2c" or kind == "c2e":
    res = env.to("cube" if kind == "e2c" else "latlong", int(size))
elif kind == "irr":
    from lightprobe.lighting.irradiance import irradiance
    res = irradiance(env, window="auto")
elif kind == "sh":
    from lightprobe.lighting import sh
    c = sh.project(env, 3); sh.window(3, "auto", c); res = None
else:
    from lightprobe.stats import describe
    describe(env); res = None
t6 = time.perf_counter()
if res is not None:
    save(res, out)
t7 = time.perf_counter()
assert numba_path or "numba" not in sys.modules, "numba was imported"
print(json.dumps([t1 - t0, t2 - t1, t4 - t3, t5 - t4, t_read - t2, t6 - t5, sum(loads), len(loads),
                  t7 - t6, numba_path]))
"""


def phases(files, out, trees: dict, rounds) -> dict:
    jobs = [("e2c 1k -> 256", "e2c", files["1k"], 256),
            ("e2c 2k -> 512", "e2c", files["2k"], 512),
            ("e2c 4k -> 1024", "e2c", files["4k"], 1024),
            ("c2e 512 -> 2048", "c2e", files["cube512"], 2048),
            ("irradiance 1k", "irr", files["1k"], 32), ("irradiance 2k", "irr", files["2k"], 32),
            ("sh 1k", "sh", files["1k"], 0), ("sh 2k", "sh", files["2k"], 0),
            ("info 1k", "info", files["1k"], 0),
            ("info 2k (EXR)", "info", files["2k exr"], 0)]  # fmt: skip
    import json

    got = {(t, j[0]): [] for t in trees for j in jobs}
    for _ in range(rounds):
        for label, kind, src, size in jobs:
            for tree, env in trees.items():  # interleaved: each job by each tree in turn
                argv = [sys.executable, "-c", PHASES, kind, str(src), str(out / f"ph_{kind}.exr")]
                argv.append(str(size))
                done = subprocess.run(argv, env=env, capture_output=True, text=True, check=True)
                got[tree, label].append(json.loads(done.stdout.strip().splitlines()[-1]))
    return {
        t: [(j[0], [statistics.median(c) for c in zip(*got[t, j[0]], strict=True)]) for j in jobs]
        for t in trees
    }


def path_of(p) -> str:
    """The way a conversion ran in the phases (the median of a 0/1 flag)."""
    return "numba" if p[9] > 0.5 else "numpy"


def floor_time(env, rounds) -> dict:
    """Whole processes that do nothing but start Python and import what every
    command needs: the floor under any command of ours."""
    argvs = {
        "python": [sys.executable, "-c", "pass"],
        "python + numpy + OpenImageIO": [
            sys.executable, "-c",
            "from lightprobe.entry import import_numpy; import_numpy(); import OpenImageIO",
        ],
        "... + numba": [
            sys.executable, "-c",
            "from lightprobe.entry import import_numpy, light_numba; light_numba(); "
            "import_numpy(); import OpenImageIO, numba",
        ],
    }  # fmt: skip
    times = {k: [] for k in argvs}
    for _ in range(rounds):
        for k, argv in argvs.items():
            times[k].append(peers.wall(argv, env))
    return {k: statistics.median(v) for k, v in times.items()}


def import_time(env, rounds) -> float:
    argv = [sys.executable, "-c", "import lightprobe"]
    return statistics.median(peers.wall(argv, env) for _ in range(rounds))


# -------------------------------------------------------------------- main
def table(rows, tools, got) -> None:
    """A markdown table of each case's medians of ``got``, ratios to lightprobe's."""
    print()
    print("| whole process | " + " | ".join(tools) + " |")
    print("|---|" + "---|" * len(tools))
    for label, r in rows:
        base = statistics.median(got[label, "lightprobe"])
        cells = []
        for t in tools:
            if t not in r:
                cells.append("–")
                continue
            m = statistics.median(got[label, t])
            cells.append(f"{m:.2f} s" if t == "lightprobe" else f"{m:.2f} s ({m / base:.2f}×)")
        print(f"| {label} | " + " | ".join(cells) + " |")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--sizes", default="1k,2k,4k")
    ap.add_argument("--cases", default="e2c,e2c-hdr,c2e,irr,sh,info")
    ap.add_argument("--no-phases", action="store_true")
    ap.add_argument("--baseline", type=Path, help="another tree's src folder, run beside")
    a = ap.parse_args(argv)
    if a.baseline:
        BASELINE.append(a.baseline.resolve())
    if not DATA.exists():
        raise SystemExit(f"{DATA} not found: this benchmark needs ../shared/data")
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONWARNINGS"] = "ignore"
    # As installed (pip compiles every module): with PYTHONDONTWRITEBYTECODE set
    # (as in some sandboxes) every process compiled lightprobe's sources anew,
    # ~0.05-0.1 s that an installed lightprobe, or any installed peer, never pays.
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    for src in (ROOT / "src", *BASELINE):
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(src)], check=True)
    files = inputs()
    out = CACHE / "out"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    rows = cases(files, out, a.sizes.split(","), a.cases.split(","))
    tools = list(dict.fromkeys(t for _, r in rows for t in r))
    for _, r in rows:  # warm lightprobe's numba and plan caches, and the page cache
        for argv in r.values():
            peers.wall(argv, env)
    load = [os.getloadavg()[0]]
    times = {(label, t): [] for label, r in rows for t in r}
    cpu = {(label, t): [] for label, r in rows for t in r}
    for _ in range(a.rounds):
        for label, r in rows:
            for t, argv in r.items():
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                times[label, t].append(peers.wall(argv, env))
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu[label, t].append(after.ru_utime + after.ru_stime
                                     - before.ru_utime - before.ru_stime)  # fmt: skip
        load.append(os.getloadavg()[0])
    print(f"whole processes, median of {a.rounds} interleaved rounds, {os.cpu_count()} CPUs, "
          f"load {min(load):.1f}-{max(load):.1f}; peers: s (ratio to lightprobe)")  # fmt: skip
    table(rows, tools, times)
    print()
    print(
        "CPU seconds of the same processes (user + system, all threads; cmft runs "
        "2 workers): on a loaded machine the steadier measure of work"
    )
    table(rows, tools, cpu)
    print()
    print(f"`import lightprobe` (whole process, median of {a.rounds}): "
          f"{import_time(env, a.rounds):.3f} s")  # fmt: skip
    floor = floor_time(env, a.rounds)
    print(f"floor, whole processes (median of {a.rounds}): "
          + ", ".join(f"{k} {v:.3f} s" for k, v in floor.items()))  # fmt: skip
    if a.no_phases:
        return
    trees = {"lightprobe": env}
    if BASELINE:  # the baseline's phases too, in the same rounds
        trees["baseline"] = env | {"PYTHONPATH": str(BASELINE[0])}
    got = phases(files, out, trees, a.rounds)
    for tree in trees:
        print()
        print(f"{tree} phases inside one process, seconds, median of {a.rounds}:")
        print()
        print(
            "| process | numpy | import cli | numba import | numba registries | read | work "
            "| of which kernel loads (count) | write | product |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|")
        for label, p in got[tree]:
            cells = [f"{v:.3f}" for v in p[:6]] + [f"{p[6]:.3f} ({p[7]:.0f})", f"{p[8]:.3f}"]
            cells.append(path_of(p) if label.startswith(("e2c", "c2e")) else "–")
            print(f"| {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

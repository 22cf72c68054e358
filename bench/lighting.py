#!/usr/bin/env python
"""Benchmark lightprobe's lighting functions: speed and prefilter accuracy.

    python bench/lighting.py [--quick] [--repeats N] [--texels K] [--no-accuracy]

Everything is measured in one run. See the "Lighting" section of
``bench/README.md`` for what every number means.

1. Speed, on one 2048 x 1024 lat-long (rooitou_park_1k upsampled x2 with
   ``env.to('latlong', 2048)``, or ``lightprobe.sky(2048)`` without the shared
   data): SH9 projection, the 32² irradiance cube from SH, the GGX prefilter
   chain to 256² faces (``direct``, the default, and ``fis``), the renderer's
   chain (7 levels, Filament's schedule, ``fis`` at 64 samples, and the same
   by ``direct``), the 6-level chain by ``exact`` at 32² from a 512 x 256
   input (``exact`` integrates every input texel), and
   ``dfg_lut(128)``, and ``phongbrdf``, ``blinnbrdf``, ``charlie`` at 256² with
   6 and 9 levels. The first call of each case in this process is reported
   on its own ("first"). The warm repeats are interleaved: each round runs
   every case that still needs a repeat, so a burst of load hits all cases.
   "warm" is the median of the rounds.
2. Whole process (``--sections whole``): ``python -m lightprobe prefilter IN
   OUT --lobe L --size 256 --levels 6|9`` for phongbrdf, blinnbrdf, charlie
   and ggx, on rooitou_park_1k.hdr and it upsampled to 2k (written as .hdr,
   which cmft reads), beside ``cmft --filter radiance --lightingModel
   phongbrdf|blinnbrdf`` with the same specular power per level (glossScale
   10, glossBias 1; cmft has no GGX or Charlie), in interleaved rounds
   (``--rounds``); medians and the ratio cmft / lightprobe.
3. Accuracy of ``prefilter()`` (``--method``, default ``direct``) against
   ``prefilter.exact(..., source_size=128)``, on every map of
   ../shared/data/latlong (``*.hdr``, ``*.exr``). For each map and level, about
   ``--texels`` random texels of the level are compared by luminance
   (Rec. 709), with ``rel = (L - L_exact) / L_exact``. The table gives the
   RMS of ``rel``, the worst ``|rel|``, the mean ``rel`` (the bias) and the
   worst ``|L - L_exact|`` over the mean ``L_exact`` of the subset. On
   rooitou and on the map with the worst level-1 RMS, a second reference
   (``source_size=256``) measures the reference's own error at the same texels.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import statistics
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
DATA = ROOT.parent / "shared" / "data" / "latlong"
REAL_MAP = DATA / "rooitou_park_1k.hdr"
QUICK_MAPS = ("rooitou_park_1k.hdr", "kloofendal_overcast_1k.hdr")

try:
    import lightprobe
except ImportError:  # not installed: use the source tree
    sys.path.insert(0, str(SRC))
    import lightprobe

from lightprobe import stats  # noqa: E402
from lightprobe.lighting import brdf_lut, sh  # noqa: E402
from lightprobe.lighting import irradiance as irr  # noqa: E402
from lightprobe.lighting import prefilter as pf  # noqa: E402

FAILURES: list[str] = []


# ------------------------------------------------------------------ helpers
def table(headers, rows) -> str:
    cols = [[str(h)] + [str(r[i]) for r in rows] for i, h in enumerate(headers)]
    widths = [max(len(c) for c in col) for col in cols]
    out = [
        "  ".join(
            h.rjust(w) if i else h.ljust(w)
            for i, (h, w) in enumerate(zip(headers, widths, strict=True))
        )
    ]
    out.append("  ".join("-" * w for w in widths))
    for r in rows:
        out.append(
            "  ".join(
                str(v).rjust(w) if i else str(v).ljust(w)
                for i, (v, w) in enumerate(zip(r, widths, strict=True))
            )
        )
    return "\n".join(out)


def fmt_ms(v) -> str:
    if v is None:
        return "FAILED"
    return f"{v:.0f}" if v >= 100 else f"{v:.1f}" if v >= 10 else f"{v:.2f}"


def failed(what: str, exc: BaseException) -> None:
    line = f"{what}: {type(exc).__name__}: {exc}"
    FAILURES.append(line)
    print(f"  FAILED {line}", flush=True)
    traceback.print_exc(limit=3)


def timed(fn):
    t = time.perf_counter()
    fn()
    return (time.perf_counter() - t) * 1e3


def git_state() -> str:
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "src"], cwd=ROOT, capture_output=True, text=True
        ).stdout.split("\n")
        dirty = [ln[3:] for ln in dirty if ln.strip()]
        return rev + (f" + uncommitted {', '.join(dirty)}" if dirty else "")
    except OSError:
        return "unknown"


def header() -> str:
    import numba

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (
        f"lightprobe lighting benchmark  {_dt.datetime.now():%Y-%m-%d %H:%M}  "
        f"cpus={os.cpu_count()}  numba {numba.__version__} threads={numba.get_num_threads()}  "
        f"numpy {np.__version__}  python {platform.python_version()}  "
        f"load avg {load:.2f}\ntree: {git_state()}"
    )


# -------------------------------------------------------------------- input
def speed_input():
    if REAL_MAP.exists():
        env = lightprobe.load(REAL_MAP)
        t = time.perf_counter()
        big = env.to("latlong", 2048)
        note = (
            f"{REAL_MAP.name} {env!r} -> env.to('latlong', 2048) "
            f"({(time.perf_counter() - t) * 1e3:.0f} ms, first resample of the process)"
        )
    else:
        t = time.perf_counter()
        big = lightprobe.sky(2048)
        note = f"lightprobe.sky(2048) ({(time.perf_counter() - t) * 1e3:.0f} ms; no shared data)"
    return big, note


# -------------------------------------------------------------------- speed
def speed(big, quick: bool, repeats: int | None):
    cube32_dirs = lightprobe.get_projection("cube").directions((6, 32, 32))[0].reshape(-1, 3)
    coeffs = {}

    def sh9():
        coeffs["c"] = sh.project(big, 3)

    def irr_eval():
        c = coeffs.get("c")
        if c is None:
            c = sh.project(big, 3)
        sh.evaluate(sh.irradiance_coefficients(c), cube32_dirs).reshape(6, 32, 32, -1)

    small = big.to("latlong", 512)  # exact integrates every input texel
    n = repeats or (5 if quick else 9)
    n_slow = repeats or (3 if quick else 5)
    cases = [
        # name, target ms, fn, repeats
        ("SH9 projection, ll 2048x1024", 15, sh9, n),
        ("irradiance cube 32 from SH9 (evaluate only)", 5, irr_eval, n),
        (
            "irradiance(env, 'sh', size=32) (incl. projection)",
            None,
            lambda: irr.irradiance(big, method="sh", size=32),
            n,
        ),
        (
            "prefilter ggx direct 256, 6 levels (full chain, default)",
            1000,
            lambda: pf.prefilter(big, lobe="ggx", size=256),
            n_slow,
        ),
        (
            "prefilter ggx fis 256, 6 levels (full chain)",
            None,
            lambda: pf.prefilter(big, lobe="ggx", size=256, method="fis"),
            n_slow,
        ),
        (
            "renderer's chain: ggx fis 256, 7 filament levels, 64 samples",
            None,
            lambda: pf.prefilter(
                big, size=256, levels=7, schedule="filament", method="fis", samples=64
            ),
            n_slow,
        ),
        (
            "renderer's chain with direct",
            None,
            lambda: pf.prefilter(big, size=256, levels=7, schedule="filament", method="direct"),
            n_slow,
        ),
        (
            "prefilter ggx exact 32, 6 levels, from a 512x256 input",
            None,
            lambda: pf.prefilter(small, lobe="ggx", size=32, levels=6, method="exact"),
            n_slow,
        ),
        ("dfg_lut(128) (4096 samples)", None, lambda: brdf_lut.dfg_lut(128), n),
    ]
    # cmft's lobes (and Charlie) beside GGX, same size, 6 and 9 levels.
    for lobe in ("phongbrdf", "blinnbrdf", "charlie"):
        for levels in (6, 9):
            cases.append(
                (
                    f"prefilter {lobe} direct 256, {levels} levels",
                    None,
                    lambda lobe=lobe, levels=levels: pf.prefilter(
                        big, lobe=lobe, size=256, levels=levels
                    ),
                    n_slow,
                )
            )
    first, warm, alive = {}, {c[0]: [] for c in cases}, {}
    for name, _, fn, _ in cases:
        try:
            first[name] = timed(fn)
            alive[name] = True
            print(f"  first {name}: {fmt_ms(first[name])} ms", flush=True)
        except Exception as exc:  # report, keep going
            failed(name, exc)
            first[name], alive[name] = None, False
    for r in range(max(c[3] for c in cases)):
        for name, _, fn, reps in cases:
            if alive[name] and r < reps:
                warm[name].append(timed(fn))
    rows = []
    for name, target, _, _ in cases:
        w = statistics.median(warm[name]) if warm[name] else None
        ok = "" if target is None or w is None else ("yes" if w <= target else "NO")
        spread = f"{fmt_ms(min(warm[name]))}-{fmt_ms(max(warm[name]))}" if warm[name] else "-"
        rows.append(
            (
                name,
                fmt_ms(w),
                spread,
                fmt_ms(first[name]),
                "-" if target is None else f"<= {target}",
                ok or "-",
                len(warm[name]),
            )
        )
    return table(["case", "warm ms", "warm range", "first ms", "target", "met", "N"], rows)


# ----------------------------------------------------------------- accuracy
def luminance(rgb: np.ndarray) -> np.ndarray:
    """:func:`lightprobe.stats.luminance` in float64 (alpha dropped, grey for one channel)."""
    return stats.luminance(np.asarray(rgb, np.float64))


def level_texels(n: int, k: int, rng) -> tuple[np.ndarray, np.ndarray]:
    cube = lightprobe.get_projection("cube")
    dirs = cube.directions(cube.shape(n))[0].reshape(-1, 3)
    idx = np.arange(len(dirs)) if len(dirs) <= k else np.sort(rng.choice(len(dirs), k, False))
    return idx, dirs[idx]


def rel_stats(l_fis, l_ref):
    """RMS and max of ``|rel|``, mean ``rel``, and ``max |ΔL| / mean L_ref``."""
    rel = (l_fis - l_ref) / l_ref
    return (
        float(np.sqrt(np.mean(rel**2))),
        float(np.max(np.abs(rel))),
        float(np.mean(rel)),
        float(np.max(np.abs(l_fis - l_ref)) / np.mean(l_ref)),
    )


def accuracy(maps: list[Path], k: int, method: str, seed: int = 1):
    rows, per_level, kept = [], {}, {}
    for path in maps:
        try:
            env = lightprobe.load(path)
            t = time.perf_counter()
            levels, info = pf.prefilter(env, lobe="ggx", size=256, method=method)
            t_fis = time.perf_counter() - t
        except Exception as exc:
            failed(f"prefilter {path.name}", exc)
            continue
        rng = np.random.default_rng(seed)
        t = time.perf_counter()
        for lv, (m, inf) in enumerate(zip(levels, info, strict=True)):
            r, n = inf["roughness"], inf["size"]
            if r == 0:
                rows.append((path.name, lv, f"{r:.2f}", n, "-", "mirror", "-", "-", "-"))
                continue
            idx, dirs = level_texels(n, k, rng)
            l_fis = luminance(m.faces.reshape(-1, m.channels)[idx])
            try:
                l_ref = luminance(pf.exact(env, dirs, "ggx", r, source_size=128))
            except Exception as exc:
                failed(f"exact {path.name} level {lv}", exc)
                continue
            rms, worst, bias, wabs = rel_stats(l_fis, l_ref)
            rows.append(
                (
                    path.name,
                    lv,
                    f"{r:.2f}",
                    n,
                    len(idx),
                    f"{rms:.4f}",
                    f"{worst:.4f}",
                    f"{bias:+.4f}",
                    f"{wabs:.4f}",
                )
            )
            per_level.setdefault((lv, r, n), []).append((path.name, rms, worst))
            kept.setdefault(path, []).append((lv, r, n, dirs, l_fis, l_ref))
        print(
            f"  {path.name}: {method} chain {t_fis:.1f} s, "
            f"exact references {time.perf_counter() - t:.1f} s",
            flush=True,
        )
    worst_rows = []
    for (lv, r, n), vals in sorted(per_level.items()):
        a = max(vals, key=lambda v: v[1])
        b = max(vals, key=lambda v: v[2])
        med = statistics.median(v[1] for v in vals)
        worst_rows.append(
            (lv, f"{r:.2f}", n, f"{med:.4f}", f"{a[1]:.4f}", a[0], f"{b[2]:.4f}", b[0])
        )
    out = [
        table(
            ["map", "level", "rough", "size", "texels", "rel RMS", "worst", "bias", "worst/mean"],
            rows,
        ),
        "",
        "Worst map per level (over the maps above)",
        table(
            ["level", "rough", "size", "median rel RMS", "max rel RMS", "map", "max worst", "map"],
            worst_rows,
        ),
    ]
    # The reference's own error: rooitou, and the map with the worst level-1 RMS.
    check = [p for p in kept if p.name == REAL_MAP.name]
    if per_level:
        worst_map = max(per_level[min(per_level)], key=lambda v: v[1])[0]
        check += [p for p in kept if p.name == worst_map and p not in check]
    selfcheck = []
    for path in check:
        env = lightprobe.load(path)
        for lv, r, n, dirs, l_fis, l_ref in kept[path]:
            try:
                l_256 = luminance(pf.exact(env, dirs, "ggx", r, source_size=256))
            except Exception as exc:
                failed(f"exact(source_size=256) {path.name} level {lv}", exc)
                continue
            a, b = rel_stats(l_ref, l_256), rel_stats(l_fis, l_256)
            selfcheck.append(
                (
                    path.name,
                    lv,
                    f"{r:.2f}",
                    n,
                    len(dirs),
                    f"{a[0]:.4f}",
                    f"{a[1]:.4f}",
                    f"{b[0]:.4f}",
                    f"{b[1]:.4f}",
                )
            )
    if selfcheck:
        out += [
            "",
            f"Reference check, same texels: exact(source_size=128) and {method} against "
            "exact(source_size=256)",
            table(
                [
                    "map",
                    "level",
                    "rough",
                    "size",
                    "texels",
                    "ref128 RMS",
                    "ref128 worst",
                    f"{method} RMS",
                    f"{method} worst",
                ],
                selfcheck,
            ),
        ]
    return "\n".join(out)


# ------------------------------------------------------------ whole process
#: cmft's lighting models (lightprobe's lobes of the same names, same powers).
CMFT_LOBES = ("phongbrdf", "blinnbrdf")
WHOLE_LOBES = ("phongbrdf", "blinnbrdf", "charlie", "ggx")


def whole_inputs(tmp: Path) -> list[Path]:
    """rooitou_park_1k.hdr and it upsampled to 2k (written as .hdr: cmft reads
    no .exr), or the built-in sky at 1k and 2k without the shared data."""
    if REAL_MAP.exists():
        env = lightprobe.load(REAL_MAP)
        out = [REAL_MAP]
    else:
        env = lightprobe.sky(1024)
        out = [tmp / "sky_1k.hdr"]
        lightprobe.save(env, out[0])
    big = tmp / out[0].name.replace("1k", "2k")
    lightprobe.save(env.to("latlong", 2048), big)
    return [out[0], big]


def cmft_command(binary: Path, src: Path, out: Path, lobe: str, levels: int) -> list[str]:
    """cmft's radiance filter with the same specular power per level as
    ``prefilter --lobe LOBE --levels N`` (glossScale 10, glossBias 1)."""
    return [
        str(binary),
        *("--input", str(src), "--filter", "radiance", "--srcFaceSize", "0"),
        *("--dstFaceSize", "256", "--excludeBase", "false", "--mipCount", str(levels)),
        *("--glossScale", "10", "--glossBias", "1", "--lightingModel", lobe),
        *("--edgeFixup", "none", "--useOpenCL", "false"),
        # N - 1 workers when OpenCL is off: 3 gives 2, one per core here
        *("--numCpuProcessingThreads", str((os.cpu_count() or 2) + 1)),
        *("--outputNum", "1", "--output0", str(out), "--output0params", "dds,rgba32f,cubemap"),
    ]


def whole_process(rounds: int, lobes=WHOLE_LOBES, inputs=("1k", "2k")) -> str:
    """``python -m lightprobe prefilter`` against cmft, whole processes,
    interleaved rounds (every case once a round), medians and ratios, on the
    ``inputs`` (``1k``, ``2k``) of :func:`whole_inputs`."""
    import tempfile

    sys.path.insert(0, str(ROOT / "bench"))
    from peers import cmft, wall

    binary = cmft()
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    with tempfile.TemporaryDirectory() as tmp_:
        tmp = Path(tmp_)
        inputs = [p for p, k in zip(whole_inputs(tmp), ("1k", "2k"), strict=True) if k in inputs]
        cases = []  # (input, lobe, levels, tool, command)
        for src in inputs:
            for lobe in lobes:
                for levels in (6, 9):
                    out = tmp / f"lp-{src.stem}-{lobe}-{levels}"
                    cmd = [sys.executable, "-m", "lightprobe", "prefilter", str(src), str(out)]
                    cmd += ["--lobe", lobe, "--size", "256", "--levels", str(levels)]
                    cases.append((src.name, lobe, levels, "lightprobe", cmd))
                    if binary is not None and lobe in CMFT_LOBES:
                        out = tmp / f"cmft-{src.stem}-{lobe}-{levels}"
                        cases.append(
                            (
                                src.name,
                                lobe,
                                levels,
                                "cmft",
                                cmft_command(binary, src, out, lobe, levels),
                            )
                        )
        # one untimed run each: numba's cache, the page cache
        for case in cases:
            if case[3] == "lightprobe":
                wall(case[4], env)
                break
        times = {c[:4]: [] for c in cases}
        for r in range(rounds):
            for case in cases:
                try:
                    times[case[:4]].append(wall(case[4], env))
                    print(
                        f"  {' '.join(map(str, case[:4]))}: {times[case[:4]][-1]:.2f} s", flush=True
                    )
                except Exception as exc:
                    failed(" ".join(map(str, case[:4])), exc)
            load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
            print(f"  round {r + 1}/{rounds} done, load average {load:.2f}", flush=True)
    rows = []
    for (name, lobe, levels, tool), ts in times.items():
        if tool != "lightprobe" or not ts:
            continue
        mine = statistics.median(ts)
        peer = times.get((name, lobe, levels, "cmft"))
        theirs = statistics.median(peer) if peer else None
        rows.append(
            (
                f"{name} {lobe} {levels} levels",
                f"{mine:.2f}",
                f"{min(ts):.2f}-{max(ts):.2f}",
                "-" if theirs is None else f"{theirs:.2f}",
                "-" if theirs is None else f"{theirs / mine:.2f}x",
            )
        )
    note = "" if binary is not None else "  (cmft skipped: see the note above)\n"
    return note + table(
        ["case (256², whole process)", "lightprobe s", "range", "cmft s", "cmft / lp"], rows
    )


# --------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats; accuracy on 2 maps")
    ap.add_argument("--repeats", type=int, default=None, help="warm repeats of every case")
    ap.add_argument("--texels", type=int, default=500, help="texels per level for accuracy")
    ap.add_argument("--no-accuracy", action="store_true")
    ap.add_argument("--method", default="direct", choices=pf.METHODS[:2], help="for accuracy")
    ap.add_argument("--rounds", type=int, default=3, help="whole-process rounds")
    ap.add_argument("--lobes", default=",".join(WHOLE_LOBES), help="whole-process lobes")
    ap.add_argument("--inputs", default="1k,2k", help="whole-process inputs: 1k, 2k or both")
    ap.add_argument(
        "--sections", default="speed,whole,accuracy", help="any of speed, whole, accuracy"
    )
    args = ap.parse_args(argv)
    sections = set(args.sections.split(","))
    t0 = time.perf_counter()
    print(header(), flush=True)
    if "speed" in sections:
        big, note = speed_input()
        print(f"input: {note}", flush=True)
        print(
            "\nSpeed (ms; warm = median of N interleaved repeats, first = first call in "
            "this process)"
        )
        result = speed(big, args.quick, args.repeats)
        print(result, flush=True)
    if "whole" in sections:
        print(
            f"\nWhole process against cmft (s; median of {args.rounds} interleaved rounds, "
            "same input, same specular power per level)",
            flush=True,
        )
        print(whole_process(args.rounds, args.lobes.split(","), args.inputs.split(",")), flush=True)
    if not args.no_accuracy and "accuracy" in sections:
        maps = sorted([*DATA.glob("*.hdr"), *DATA.glob("*.exr")]) if DATA.exists() else []
        if args.quick:
            maps = [p for p in maps if p.name in QUICK_MAPS]
        print(
            f"\nAccuracy of prefilter ggx {args.method} (size 256) against "
            f"exact(source_size=128), luminance, ~{args.texels} random texels per level; "
            f"maps at their own resolution"
        )
        if maps:
            print(accuracy(maps, args.texels, args.method), flush=True)
        else:
            print(f"  skipped: no maps in {DATA}")
    if FAILURES:
        print("\nFailures:\n" + "\n".join(f"  {f}" for f in FAILURES))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\ntotal {time.perf_counter() - t0:.0f} s, load avg at the end {load:.2f}")
    return 1 if FAILURES else 0


if __name__ == "__main__":
    sys.exit(main())

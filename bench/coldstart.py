#!/usr/bin/env python
"""Cold start: the first run of a command after install, beside a warm run.

    python bench/coldstart.py [--repeats N] [--commands convert,prefilter,demo] [--kernels]
                              [--prebuilt both|on|off] [--install]

Each command runs as a whole process (``python -m lightprobe ...``), first
with an empty numba cache (``NUMBA_CACHE_DIR``) and an empty plan cache
(``LIGHTPROBE_CACHE``), both fresh folders, then again with the caches the
cold run left: "cold" and "warm" are the medians over ``--repeats`` pairs.
"compile CPU-s" is the CPU time numba spent compiling in the cold run (its
``numba:compile`` events, summed over top-level kernels), from a probe run
with the same command; ``--kernels`` lists it per top-level kernel (what it
compiled inside included: helpers, numba's own implementations), largest
first.  "JIT" rows run with ``LIGHTPROBE_PREBUILT=off`` (the kernels the
install compiled are not looked at: what a first run costs without them),
"prebuilt" rows as installed (``--prebuilt`` picks; the prebuilt rows need
``src/lightprobe/kernels/_prebuilt``, which ``pip install -e .`` or
``python -m lightprobe.warmup`` writes).

``--install`` first times ``pip install .`` of this checkout into two fresh
venvs, without the prebuild (``LIGHTPROBE_NO_PREBUILD=1``) and with it, then
runs the commands with the second venv's Python (its installed copy, not this
checkout's ``src``).  The input is rooitou_park_1k from ../shared/data when
present, else the built-in sky at 1k. See bench/README.md, "Cold start".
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

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DATA = ROOT.parent / "shared" / "data" / "latlong" / "rooitou_park_1k.hdr"

COMMANDS = {
    "convert": ["convert", "{src}", "{out}/cube.exr", "--to", "cube", "--size", "256"],
    "prefilter": ["prefilter", "{src}", "{out}/pf"],
    "demo": ["demo", "--out", "{out}/demo"],
}

#: A probe run of the command with numba's compile events summed (CPU time).
PROBE = """
import sys, time
from numba.core import event
total = [0.0]
per = {}
class _T(event.Listener):
    depth = 0
    def on_start(self, e):
        if self.depth == 0:
            self.t = time.process_time()
        self.depth += 1
    def on_end(self, e):
        self.depth -= 1
        if self.depth == 0:
            dt = time.process_time() - self.t
            total[0] += dt
            name = e.data["dispatcher"].py_func.__qualname__
            per[name] = per.get(name, 0.0) + dt
event.register("numba:compile", _T())
from lightprobe.cli import main
rc = main(sys.argv[1:])
print(f"COMPILE {total[0]:.2f}", file=sys.stderr)
for name, dt in per.items():
    print(f"KERNEL {name} {dt:.2f}", file=sys.stderr)
sys.exit(rc)
"""


def run(
    args: list[str], env: dict, probe: bool = False, python: str = sys.executable
) -> tuple[float, float | None, dict]:
    """Wall seconds of the command, and in a probe its compile CPU-s in all and
    per top-level kernel."""
    head = ["-c", PROBE] if probe else ["-m", "lightprobe"]
    cmd = [python, *head, *args]
    t = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed:\n{done.stderr[-2000:]}")
    compile_s, kernels = None, {}
    for line in done.stderr.splitlines():
        if line.startswith("COMPILE "):
            compile_s = float(line.split()[1])
        elif line.startswith("KERNEL "):
            _, name, dt = line.split()
            kernels[name] = float(dt)
    return wall, compile_s, kernels


def source(tmp: Path, env: dict, python: str) -> Path:
    if DATA.exists():
        return DATA
    path = tmp / "sky_1k.exr"
    subprocess.run([python, "-m", "lightprobe", "sky", str(path), "--size", "1k"],
                   env=env, check=True, capture_output=True)  # fmt: skip
    return path


def install(tmp: Path) -> tuple[str, list[tuple[str, float]]]:
    """``pip install .`` into fresh venvs without and with the prebuild: the
    second venv's Python, and (what, wall s) of each install."""
    times = []
    for name, extra in (("no prebuild", {"LIGHTPROBE_NO_PREBUILD": "1"}), ("prebuild", {})):
        venv = tmp / f"venv-{len(times)}"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | extra
        t = time.perf_counter()
        done = subprocess.run([str(venv / "bin" / "pip"), "install", "-v", str(ROOT)],
                              env=env, capture_output=True, text=True)  # fmt: skip
        if done.returncode != 0:
            raise SystemExit(f"pip install failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
        times.append((name, time.perf_counter() - t))
        said = [ln.strip() for ln in done.stderr.splitlines() if "lightprobe prebuild:" in ln]
        print(f"pip install . ({name}): {times[-1][1]:.0f} s; {said[-1] if said else ''}")
    return str(venv / "bin" / "python"), times


def measure(name, src, tmp, base, mode, repeats, python):
    """(cold s, warm s, compile CPU-s, per-kernel CPU-s) of command ``name``."""
    cold, warm = [], []
    for k in range(repeats + 1):
        env = dict(base)
        if mode == "JIT":
            env["LIGHTPROBE_PREBUILT"] = "off"
        tag = f"{name}-{mode}-{k}"
        env["NUMBA_CACHE_DIR"] = str(tmp / f"numba-{tag}")
        env["LIGHTPROBE_CACHE"] = str(tmp / f"plans-{tag}")
        out = tmp / f"out-{tag}"
        out.mkdir()
        args = [a.format(src=src, out=out) for a in COMMANDS[name]]
        if k == 0:  # the probe: compile time of a cold run
            _, compile_s, kernels = run(args, env, probe=True, python=python)
            continue
        cold.append(run(args, env, python=python)[0])
        warm.append(run(args, env, python=python)[0])
    return statistics.median(cold), statistics.median(warm), compile_s, kernels


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--commands", default=",".join(COMMANDS))
    ap.add_argument("--kernels", action="store_true", help="compile CPU-s per top-level kernel")
    ap.add_argument("--prebuilt", choices=("both", "on", "off"), default="both")
    ap.add_argument("--install", action="store_true", help="time pip install . first")
    opts = ap.parse_args()
    base = {k: v for k, v in os.environ.items() if k != "LIGHTPROBE_PREBUILT"}
    modes = {"both": ("JIT", "prebuilt"), "on": ("prebuilt",), "off": ("JIT",)}[opts.prebuilt]
    rows, installs = [], []
    with tempfile.TemporaryDirectory() as tmp_:
        tmp = Path(tmp_)
        python = sys.executable
        if opts.install:
            python, installs = install(tmp)
        else:
            base["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + base.get("PYTHONPATH", "")
        src = source(tmp, base, python)
        for name in opts.commands.split(","):
            for mode in modes:
                rows.append(
                    (name, mode, *measure(name, src, tmp, base, mode, opts.repeats, python))
                )
    print(f"load average {os.getloadavg()[0]:.1f}, {os.cpu_count()} CPUs, input {src.name}")
    for what, seconds in installs:
        print(f"pip install . ({what}): {seconds:.0f} s")
    print(f"{'command':<10} {'kernels':<9} {'cold s':>8} {'warm s':>8} {'compile CPU-s':>14}")
    for name, mode, c, w, k, _ in rows:
        print(f"{name:<10} {mode:<9} {c:8.1f} {w:8.1f} {k:14.1f}")
    if opts.kernels:
        for name, mode, *_, kernels in rows:
            print(f"\n{name} ({mode}): compile CPU-s per top-level kernel")
            for kernel, dt in sorted(kernels.items(), key=lambda kv: -kv[1]):
                print(f"  {kernel:<28} {dt:6.2f}")


if __name__ == "__main__":
    main()

"""The prebuild: compile the kernels the commands use before their first run.

    python -m lightprobe.warmup [--into DIR] [--jobs 2] [--timeout S]

The build backend runs this once at install (``pip install``): every command
family below runs on tiny inputs in a fresh process with an empty numba
cache, through the command line itself, so that numba compiles each kernel
for exactly the argument types the commands give it (a plan built and a plan
loaded from the plan cache, read-only, are two types; so are a ``.hdr`` and
a half-float EXR input).  The cache files it writes for
:mod:`lightprobe.kernels` are merged into :data:`lightprobe.kernels.PREBUILT`,
where the kernels look first.  The families run in ``jobs`` processes at
once, each with a cache of its own (numba's index of a kernel is rewritten
whole by whichever process saves last); their entries are merged afterwards.

Nothing here is numba code: the workloads are commands, so they follow the
kernels as those change.  Whatever a family does not reach compiles on first
use as before (``bench/coldstart.py --kernels`` lists it).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

#: Tiny inputs every family starts from (``{t}`` is the family's folder).
INPUTS = (
    ["sky", "{t}/sky.hdr", "--size", "64"],
    ["sky", "{t}/sky.exr", "--size", "64"],
    ["convert", "{t}/sky.exr", "{t}/cube.exr", "--to", "cube", "--size", "16"],
)

_PROJECTIONS = ("cube", "sphere", "angular", "octahedral", "paraboloid", "isocube")
_LOBES = ("ggx", "charlie", "phong", "phongbrdf", "blinn", "blinnbrdf")
_PRESETS = ("gltf", "filament", "threejs", "unity", "unreal", "godot", "raw")


def _twice(*commands: list[str]) -> list[list[str]]:
    """Each command run twice: the second run loads its plan from the plan cache
    (read-only arrays: another type for the kernels that take them)."""
    return [c for c in commands for _ in range(2)]


def _convert() -> list[list[str]]:
    out = []
    for src in ("sky.hdr", "sky.exr"):
        for p in _PROJECTIONS:
            out += _twice(["convert", f"{{t}}/{src}", f"{{t}}/{p}.exr", "--to", p, "--size", "16"])
    for p in _PROJECTIONS:
        back = ["convert", f"{{t}}/{p}.exr", f"{{t}}/{p}_ll.exr", "--from", p, "--to", "latlong"]
        out += _twice([*back, "--size", "32"])
    out += [
        ["convert", "{t}/sky.hdr", "{t}/sky.png", "--to", "cube", "--size", "16"],
        ["convert", "{t}/sky.hdr", "{t}/cross.exr", "--to", "cube", "--layout", "hcross"],
        ["convert", "{t}/sky.hdr", "{t}/rot.exr", "--to", "latlong", "--rotate", "30,10,0"],
        ["convert", "{t}/sky.hdr", "{t}/gl.exr", "--to", "cube", "--out-convention", "gltf"],
        ["convert", "{t}/sky.hdr", "{t}/box.ktx2", "--to", "cube", "--size", "16", "--mips", "box"],
        ["convert", "{t}/sky.hdr", "{t}/ggx.dds", "--to", "cube", "--size", "16", "--mips", "ggx"],
        [
            "convert",
            "{t}/sky.hdr",
            "{t}/e9.ktx",
            "--to",
            "cube",
            "--size",
            "16",
            "--format",
            "rgb9e5",
        ],  # fmt: skip
        ["info", "{t}/sky.hdr"],
        ["info", "{t}/cube.exr"],
        ["uniformity", "--size", "16"],
    ]
    return out


def _lighting() -> list[list[str]]:
    out = []
    for lobe in _LOBES:
        out += _twice(["prefilter", "{t}/sky.hdr", f"{{t}}/pf_{lobe}", "--lobe", lobe,
                       "--size", "16"])  # fmt: skip
    out += [
        ["prefilter", "{t}/sky.exr", "{t}/pf_exr", "--size", "16"],
        ["prefilter", "{t}/cube.exr", "{t}/pf_cube", "--size", "16"],
        [
            "prefilter",
            "{t}/sky.hdr",
            "{t}/pf_fis",
            "--size",
            "16",
            "--method",
            "fis",
            "--samples",
            "16",
        ],  # fmt: skip
        [
            "prefilter",
            "{t}/sky.hdr",
            "{t}/pf_exact",
            "--size",
            "4",
            "--levels",
            "2",
            "--method",
            "exact",
        ],  # fmt: skip
        ["prefilter", "{t}/sky.hdr", "{t}/pf_ll", "--size", "16", "--to", "latlong"],
        ["sh", "{t}/sky.hdr"],
        ["sh", "{t}/cube.exr", "--window", "hann", "--format", "glsl"],
        ["irradiance", "{t}/sky.hdr", "{t}/irr.exr"],
        ["irradiance", "{t}/sky.hdr", "{t}/irr_x.exr", "--method", "exact", "--size", "4"],
        ["lights", "{t}/sky.hdr"],
        ["lights", "{t}/sky.hdr", "--method", "median-cut", "--count", "4"],
        ["sampling-table", "{t}/sky.hdr", "{t}/table.exr"],
        ["lut", "{t}/lut.exr", "--size", "8", "--samples", "64"],
        ["lut", "{t}/lut_ms.exr", "--size", "8", "--samples", "64", "--multiscatter"],
    ]
    return out


def _render() -> list[list[str]]:
    out = [["demo", "--out", "{t}/demo", "--size", "64"]]
    for material in ("mirror", "glossy:0.3", "metal:0.4", "plastic:0.5", "diffuse"):
        out.append(["render", "{t}/sky.hdr", "{t}/r.png", "--material", material,
                    "--size", "24x16"])  # fmt: skip
    out += [
        [
            "render",
            "{t}/sky.hdr",
            "{t}/r.exr",
            "--object",
            "teapot",
            "--detail",
            "2",
            "--size",
            "24x16",
            "--spp",
            "2",
        ],  # fmt: skip
        ["render", "{t}/sky.hdr", "{t}/r_ref.exr", "--size", "8x8", "--reference", "4"],
        [
            "render",
            "{t}/sky.hdr",
            "{t}/r_v.png",
            "--shading",
            "vertex",
            "--size",
            "16x16",
            "--normal-map",
            "bumps",
            "--fresnel",
            "schlick",
        ],  # fmt: skip
        ["render", "{t}/sky.hdr", "{t}/r_b.png", "--bounces", "2", "--size", "16x16"],
    ]
    for preset in _PRESETS:
        out.append(["bake", "{t}/sky.hdr", f"{{t}}/bake_{preset}", "--preset", preset,
                    "--size", "16", "--samples", "16"])  # fmt: skip
    return out


#: Command families, cheapest to compile first; each runs in one process.
FAMILIES = {"convert": _convert, "lighting": _lighting, "render": _render}
#: How the families are shared among two processes (their compile times are
#: about even this way: the conversion kernels are compiled in both).
SPLIT = (("convert", "lighting"), ("render",))


@dataclass
class Result:
    """What :func:`prebuild` did."""

    #: Kernel cache entries (one per kernel and argument types) now in the folder.
    entries: int = 0
    #: Wall seconds.
    seconds: float = 0.0
    #: Commands that failed (their kernels compile on first use): the argv.
    failed: list[str] = field(default_factory=list)
    #: Why it stopped early, if it did ("timed out after 600 s").
    stopped: str = ""

    def line(self) -> str:
        """One line for the installer's log."""
        text = f"{self.entries} kernel entries compiled in {self.seconds:.0f} s"
        if self.failed:
            text += f"; {len(self.failed)} warm-up commands failed (first: {self.failed[0]})"
        if self.stopped:
            text += f"; {self.stopped}"
        return text


def run_families(names: list[str], folder: Path) -> list[str]:
    """Run every command of the families ``names`` in this process, in
    ``folder``; returns the commands that failed (output is discarded)."""
    from .cli import main

    failed = []
    folder.mkdir(parents=True, exist_ok=True)
    for cmd in [*INPUTS, *(c for name in names for c in FAMILIES[name]())]:
        argv = [a.replace("{t}", str(folder)) for a in cmd]
        sink = io.StringIO()
        try:
            with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
                rc = main(argv)
        except BaseException as e:  # a command's bug must not stop the prebuild
            rc = f"{type(e).__name__}: {e}"
        if rc != 0:
            failed.append(" ".join(cmd))
    return failed


def kernel_subfolder(cache_dir: Path) -> Path:
    """Where numba, with ``NUMBA_CACHE_DIR=cache_dir``, writes this package's kernels."""
    from numba.core.caching import _CacheLocator

    from . import kernels

    return cache_dir / _CacheLocator.get_suitable_cache_subpath(kernels.__file__)


def merge(sources: list[Path], into: Path) -> int:
    """Merge numba cache folders ``sources`` (each one ``kernel_subfolder``)
    into ``into``; returns the number of entries there.

    An index lists a kernel's entries by key (argument types, CPU, bytecode)
    and names their data files: entries of a later source missing from
    ``into`` are added under new data file numbers.
    """
    from numba.core.caching import IndexDataCacheFile

    from . import kernels

    stamp = kernels.package_stamp(Path(kernels.__file__).parent, kernels.COMPILED_IN)
    into.mkdir(parents=True, exist_ok=True)
    total = {}
    for src in sources:
        for index in sorted(src.glob("*.nbi")) if src.is_dir() else ():
            base = index.name[: -len(".nbi")]
            theirs = IndexDataCacheFile(str(src), base, stamp)
            ours = IndexDataCacheFile(str(into), base, stamp)
            have = ours._load_index()
            used = set(have.values())
            for key, name in theirs._load_index().items():
                data = Path(theirs._data_path(name))
                if key in have or not data.is_file():
                    continue
                n = 1
                while ours._data_name(n) in used:
                    n += 1
                have[key] = ours._data_name(n)
                used.add(have[key])
                shutil.copyfile(data, ours._data_path(have[key]))
            if have:
                ours._save_index(have)
            total[base] = len(have)
    return sum(total.values())


def prebuild(into: Path, jobs: int = 2, timeout: float = 600.0) -> Result:
    """Compile the commands' kernels into ``into`` (replaced as a whole).

    Runs :data:`FAMILIES` in ``jobs`` processes (:data:`SPLIT` for two, all
    in one for one), each with a fresh numba and plan cache, for ``timeout``
    seconds in all; whatever they compiled by then is merged into ``into``.
    The prebuilt lookup is off in those processes, so that an older
    ``into`` is not what they load.
    """
    t0 = time.perf_counter()
    result = Result()
    groups = SPLIT if jobs >= 2 else (tuple(FAMILIES),)
    root = Path(__file__).resolve().parents[1]
    into = Path(into)
    into.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="lightprobe-prebuild-") as tmp_:
        tmp = Path(tmp_)
        procs = []
        for i, group in enumerate(groups):
            env = {
                **os.environ,
                "NUMBA_CACHE_DIR": str(tmp / f"numba{i}"),
                "LIGHTPROBE_CACHE": str(tmp / f"plans{i}"),
                "LIGHTPROBE_PREBUILT": "off",
                "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]),
            }
            cmd = [sys.executable, "-m", "lightprobe.warmup", "--worker", ",".join(group),
                   "--folder", str(tmp / f"work{i}")]  # fmt: skip
            log = open(tmp / f"log{i}", "w+")  # noqa: SIM115 (closed below)
            procs.append((subprocess.Popen(cmd, env=env, stdout=log, stderr=log), log))
        for proc, log in procs:
            try:
                proc.wait(timeout=max(timeout - (time.perf_counter() - t0), 1.0))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                result.stopped = f"timed out after {timeout:.0f} s"
            log.seek(0)
            lines = log.read().splitlines()
            log.close()
            result.failed += [ln[len("FAILED ") :] for ln in lines if ln.startswith("FAILED ")]
            if proc.returncode not in (0, -9) and not result.stopped:
                result.stopped = f"a warm-up process exited with {proc.returncode}"
        staged = into.parent / f".{into.name}.new-{os.getpid()}"
        shutil.rmtree(staged, ignore_errors=True)
        sources = [kernel_subfolder(tmp / f"numba{i}") for i in range(len(groups))]
        result.entries = merge(sources, staged)
        result.seconds = time.perf_counter() - t0
        _manifest(staged, result)
        old = into.parent / f".{into.name}.old-{os.getpid()}"
        if into.exists():
            into.rename(old)
        staged.rename(into)
        shutil.rmtree(old, ignore_errors=True)
    return result


def _manifest(folder: Path, result: Result) -> None:
    import llvmlite.binding as llvm
    import numba

    manifest = {
        "numba": numba.__version__,
        "python": platform.python_version(),
        "cpu": llvm.get_host_cpu_name(),
        "entries": result.entries,
        "seconds": round(result.seconds, 1),
        "failed": result.failed,
        "stopped": result.stopped,
    }
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    """``python -m lightprobe.warmup``: prebuild into the package (or ``--into``)."""
    ap = argparse.ArgumentParser(prog="python -m lightprobe.warmup", description=__doc__)
    ap.add_argument("--into", type=Path, help="default: the installed package's prebuilt folder")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=600.0)
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--folder", type=Path, help=argparse.SUPPRESS)
    opts = ap.parse_args(argv)
    if opts.worker:
        for cmd in run_families(opts.worker.split(","), opts.folder):
            print(f"FAILED {cmd}", flush=True)
        return 0
    from .kernels import PREBUILT

    result = prebuild(opts.into or PREBUILT, opts.jobs, opts.timeout)
    print(f"lightprobe prebuild: {result.line()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

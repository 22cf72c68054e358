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


def _c(line: str) -> list[str]:
    """A command's arguments from one line (``{t}``: the family's folder)."""
    return line.split()


#: Tiny inputs every family starts from.
INPUTS = (
    _c("sky {t}/sky.hdr --size 64"),
    _c("sky {t}/sky.exr --size 64"),
    _c("convert {t}/sky.exr {t}/cube.exr --to cube --size 16"),
)

_PROJECTIONS = ("cube", "sphere", "angular", "octahedral", "paraboloid", "isocube")
_LOBES = ("ggx", "charlie", "phong", "phongbrdf", "blinn", "blinnbrdf")
_PRESETS = ("gltf", "filament", "threejs", "unity", "unreal", "godot", "raw")
_MATERIALS = ("mirror", "glossy:0.3", "metal:0.4", "plastic:0.5", "diffuse")


def _twice(*commands: list[str]) -> list[list[str]]:
    """Each command run twice: the second run loads its plan from the plan cache
    (read-only arrays: another type for the kernels that take them)."""
    return [c for c in commands for _ in range(2)]


def _convert() -> list[list[str]]:
    out = []
    for src in ("sky.hdr", "sky.exr"):
        for p in _PROJECTIONS:
            out += _twice(_c(f"convert {{t}}/{src} {{t}}/{p}.exr --to {p} --size 16"))
    for p in _PROJECTIONS:
        out += _twice(_c(f"convert {{t}}/{p}.exr {{t}}/{p}_ll.exr --from {p} --to latlong"))
    return out + [
        _c("convert {t}/sky.hdr {t}/sky.png --to cube --size 16"),
        _c("convert {t}/sky.hdr {t}/cross.exr --to cube --layout hcross"),
        _c("convert {t}/sky.hdr {t}/rot.exr --to latlong --rotate 30,10,0"),
        _c("convert {t}/sky.hdr {t}/gl.exr --to cube --out-convention gltf"),
        _c("convert {t}/sky.hdr {t}/box.ktx2 --to cube --size 16 --mips box"),
        _c("convert {t}/sky.hdr {t}/ggx.dds --to cube --size 16 --mips ggx"),
        _c("convert {t}/sky.hdr {t}/e9.ktx --to cube --size 16 --format rgb9e5"),
        _c("info {t}/sky.hdr"),
        _c("info {t}/cube.exr"),
        _c("uniformity --size 16"),
        _c("pattern {t}/pattern.png --size 32"),
    ]


def _lighting() -> list[list[str]]:
    out = []
    for lobe in _LOBES:
        out += _twice(_c(f"prefilter {{t}}/sky.hdr {{t}}/pf_{lobe} --lobe {lobe} --size 16"))
    return out + [
        _c("prefilter {t}/sky.exr {t}/pf_exr --size 16"),
        _c("prefilter {t}/cube.exr {t}/pf_cube --size 16"),
        _c("prefilter {t}/sky.hdr {t}/pf_fis --size 16 --method fis --samples 16"),
        _c("prefilter {t}/sky.hdr {t}/pf_exact --size 4 --levels 2 --method exact"),
        _c("prefilter {t}/sky.hdr {t}/pf_ll --size 16 --to latlong"),
        _c("sh {t}/sky.hdr"),
        _c("sh {t}/cube.exr --window hann --format glsl"),
        _c("irradiance {t}/sky.hdr {t}/irr.exr"),
        _c("irradiance {t}/sky.hdr {t}/irr_x.exr --method exact --size 4"),
        _c("lights {t}/sky.hdr"),
        _c("lights {t}/sky.hdr --method median-cut --count 4"),
        _c("sampling-table {t}/sky.hdr {t}/table.exr"),
        _c("lut {t}/lut.exr --size 8 --samples 64"),
        _c("lut {t}/lut_ms.exr --size 8 --samples 64 --multiscatter"),
    ]


def _render() -> list[list[str]]:
    out = [_c("demo --out {t}/demo --size 64")]
    for m in _MATERIALS:
        out.append(_c(f"render {{t}}/sky.hdr {{t}}/r.png --material {m} --size 24x16"))
    out += [
        _c("render {t}/sky.hdr {t}/r.exr --object teapot --detail 2 --size 24x16 --spp 4"),
        _c("render {t}/sky.hdr {t}/r_ref.exr --size 8x8 --reference 4"),
        _c("render {t}/sky.hdr {t}/r_v.png --shading vertex --size 16x16 --normal-map bumps"),
        _c("render {t}/sky.hdr {t}/r_f.png --fresnel schlick --size 16x16"),
        _c("render {t}/sky.hdr {t}/r_b.png --bounces 2 --size 16x16"),
    ]
    for preset in _PRESETS:
        out.append(_c(f"bake {{t}}/sky.hdr {{t}}/bake_{preset} --preset {preset} --size 16"))
    return out


#: Command families, cheapest to compile first; each runs in one process.
FAMILIES = {"convert": _convert, "lighting": _lighting, "render": _render}
#: How the families are shared among two processes (their compile times are
#: about even this way: the conversion kernels are compiled in both).
SPLIT = (("convert", "lighting"), ("render",))


def groups(jobs: int) -> tuple[tuple[str, ...], ...]:
    """The families each of ``jobs`` processes runs: all in one, :data:`SPLIT`
    for two, one family each for more."""
    if jobs <= 1:
        return (tuple(FAMILIES),)
    return SPLIT if jobs == 2 else tuple((name,) for name in FAMILIES)


def default_jobs() -> int:
    """One process per core, at most one per family."""
    return max(1, min(os.cpu_count() or 1, len(FAMILIES)))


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
    #: Wall seconds of each process, by its families ("convert,lighting").
    processes: dict[str, float] = field(default_factory=dict)

    def line(self) -> str:
        """One line for the installer's log."""
        text = f"{self.entries} kernel entries compiled in {self.seconds:.0f} s"
        if self.failed:
            text += f"; {len(self.failed)} warm-up commands failed (first: {self.failed[0]})"
        if self.stopped:
            text += f"; {self.stopped}"
        return text


def run_families(names: list[str], folder: Path) -> list[str]:
    """Run the inputs and every command of the families ``names`` in this process.

    Parameters
    ----------
    names : list of str
        Keys of :data:`FAMILIES`.
    folder : Path
        Where the commands read and write their files (``{t}``).

    Returns
    -------
    list of str
        The commands that failed, as written in the family (their output,
        like every command's, is discarded).
    """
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
    """Where numba, with ``NUMBA_CACHE_DIR=cache_dir``, writes this package's kernels.

    Parameters
    ----------
    cache_dir : Path
        A ``NUMBA_CACHE_DIR``.

    Returns
    -------
    Path
        Its sub-folder for :mod:`lightprobe.kernels` (numba names it by the
        source folder's path).
    """
    from numba.core.caching import _CacheLocator

    from . import kernels

    return cache_dir / _CacheLocator.get_suitable_cache_subpath(kernels.__file__)


def merge(sources: list[Path], into: Path) -> int:
    """Merge numba cache folders of this package's kernels into one.

    numba keeps one index per kernel (``NAME.nbi``: its entries by key, i.e.
    argument types, CPU and bytecode hash, each naming a data file
    ``NAME.N.nbc``); an entry of a source that ``into`` lacks is copied under
    the next free data file number.

    Parameters
    ----------
    sources : list of Path
        Folders as :func:`kernel_subfolder` names them (missing ones are skipped).
    into : Path
        The merged folder (created; entries already there are kept).

    Returns
    -------
    int
        The number of entries (kernel and argument types) now in ``into``.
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


def prebuild(into: Path, jobs: int | None = None, timeout: float = 600.0) -> Result:
    """Compile the commands' kernels into ``into``, replaced as a whole.

    Runs :data:`FAMILIES` in ``jobs`` processes (:func:`groups`), each with a
    fresh numba and plan cache and the prebuilt lookup off (so that an older
    ``into`` is not what they load), for ``timeout`` seconds in all; whatever
    they compiled by then is merged (:func:`merge`) into a new folder beside
    ``into``, which then takes its place, with a ``manifest.json``.

    Parameters
    ----------
    into : Path
        The prebuilt folder (:data:`lightprobe.kernels.PREBUILT` for the
        package to use it).
    jobs : int, optional
        Processes at once; default :func:`default_jobs`.
    timeout : float
        Seconds for all of them; then they are stopped.

    Returns
    -------
    Result
    """
    t0 = time.perf_counter()
    result = Result()
    shares = groups(default_jobs() if jobs is None else jobs)
    into = Path(into)
    into.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="lightprobe-prebuild-") as tmp_:
        tmp = Path(tmp_)
        procs = [_start(group, tmp / str(i)) for i, group in enumerate(shares)]
        _wait(procs, timeout, result)
        staged = into.parent / f".{into.name}.new-{os.getpid()}"
        shutil.rmtree(staged, ignore_errors=True)
        caches = [kernel_subfolder(tmp / str(i) / "numba") for i in range(len(procs))]
        result.entries = merge(caches, staged)
        result.seconds = time.perf_counter() - t0
        _manifest(staged, result)
        old = into.parent / f".{into.name}.old-{os.getpid()}"
        if into.exists():
            into.rename(old)
        staged.rename(into)
        shutil.rmtree(old, ignore_errors=True)
    return result


def _start(group: tuple[str, ...], folder: Path) -> tuple:
    """A worker process running ``group`` with its own caches in ``folder``."""
    root = Path(__file__).resolve().parents[1]
    env = {
        **os.environ,
        "NUMBA_CACHE_DIR": str(folder / "numba"),
        "LIGHTPROBE_CACHE": str(folder / "plans"),
        "LIGHTPROBE_PREBUILT": "off",
        "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]),
    }
    folder.mkdir(parents=True)
    cmd = [sys.executable, "-m", "lightprobe.warmup", "--worker", ",".join(group),
           "--folder", str(folder / "work")]  # fmt: skip
    log = open(folder / "log", "w+")  # closed by _wait
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=log), log, ",".join(group)


def _wait(procs: list[tuple], timeout: float, result: Result) -> None:
    """Wait for the workers for ``timeout`` seconds (then kill them); their
    seconds, failed commands and any abnormal exit into ``result``."""
    t0 = time.perf_counter()
    deadline = t0 + timeout
    running = list(procs)
    while running:
        time.sleep(0.2)
        late = time.perf_counter() > deadline
        for item in list(running):
            proc, log, name = item
            if proc.poll() is None and not late:
                continue
            if proc.poll() is None:
                proc.kill()
                proc.wait()
                result.stopped = f"timed out after {timeout:.0f} s"
            running.remove(item)
            result.processes[name] = round(time.perf_counter() - t0, 1)
            log.seek(0)
            lines = log.read().splitlines()
            log.close()
            result.failed += [ln[len("FAILED ") :] for ln in lines if ln.startswith("FAILED ")]
            if proc.returncode not in (0, -9) and not result.stopped:
                last = lines[-1] if lines else ""
                result.stopped = f"a warm-up process exited with {proc.returncode}: {last}"


def _manifest(folder: Path, result: Result) -> None:
    import llvmlite.binding as llvm
    import numba

    from . import kernels

    stamp = kernels.package_stamp(Path(kernels.__file__).parent, kernels.COMPILED_IN)
    manifest = {
        "stamp": stamp.hex(),
        "numba": numba.__version__,
        "python": platform.python_version(),
        "cpu": llvm.get_host_cpu_name(),
        "entries": result.entries,
        "seconds": round(result.seconds, 1),
        "failed": result.failed,
        "stopped": result.stopped,
        "processes": result.processes,
    }
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    """``python -m lightprobe.warmup``: prebuild into the package (or ``--into``)."""
    ap = argparse.ArgumentParser(prog="python -m lightprobe.warmup", description=__doc__)
    ap.add_argument("--into", type=Path, help="default: the installed package's prebuilt folder")
    ap.add_argument("--jobs", type=int, help="processes (default: one per core, at most 3)")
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
    return 0 if result.entries else 1


if __name__ == "__main__":
    sys.exit(main())

"""A seeded mutation fuzzer over the plan cache's entry files (issue 14).

Each case takes a good cache entry, damages one of its files (flipped bits,
bytes set to edge values, truncation, growth, a deleted or emptied file, a
FIFO or a link in its place, a rewritten header, meta.json's JSON changed,
the entry itself a file or a dangling link, or an array rewritten as a valid
``.npy`` with its checksum forged to match: values, dtype or shape), runs the
conversion, and requires: no crash, no exception, at most one warning, no
temporary folder left, the same output as with a freshly built plan, and an
entry that reads back silently afterwards.  Where only a forged array's
values changed and every index stays inside the source, the plan is a
different but safe one: then only "no crash, no exception, at most one
warning" is required.

The cases run in a subprocess, many to a process, so a segfault is a
reported failure (and the next process carries on after that case), not a
dead test run.  ``LIGHTPROBE_FUZZ_CASES`` sets how many (default 300);
``LIGHTPROBE_FUZZ_SEED`` the seed (default 14).  In the worker the plan
builder is memoized per conversion: it is deterministic, so a rebuilt plan
is what a fresh build gives, and a case costs milliseconds, not a build.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

#: The conversions fuzzed: single taps and CSR rows; CSR rows that rebase;
#: rows longer than 2^15 entries (a length word after the head).
CONVERSIONS = (
    ("latlong", (1, 32, 64), "cube", (6, 16, 16)),
    ("cube", (6, 128, 128), "latlong", (1, 2, 4)),
    ("cube", (6, 192, 192), "latlong", (1, 2, 4)),
)
FILES = ("ent.npy", "corner.npy", "tap.npy", "src_area.npy", "colw.npy", "meta.json")
#: Integer values that sit on the decoder's edges.
EDGES = (0, 1, 0x7FFF, 0x8000, 0xFFFF, 0x10000, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF)
#: Longest a case may take before the process counts as hung (seconds).
HANG = 5.0


# ----------------------------------------------------------------- mutations


def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """``data`` damaged in one of several ways, chosen by ``rng``."""
    b = bytearray(data)
    kind = int(rng.integers(9))
    n = len(b)
    if kind == 0 and n:  # flip 1-100 bits
        for i in rng.integers(0, n, int(rng.integers(1, 101))):
            b[i] ^= 1 << int(rng.integers(8))
    elif kind == 1 and n:  # a few bytes set to edge values
        for i in rng.integers(0, n, int(rng.integers(1, 9))):
            b[i] = int(rng.choice([0x00, 0xFF, 0x7F, 0x80, 0x01]))
    elif kind == 2 and n:  # a 32-bit word set to an edge value
        i = int(rng.integers(0, max(n - 3, 1))) & ~3
        b[i : i + 4] = int(rng.choice(EDGES)).to_bytes(4, "little")[: len(b[i : i + 4])]
    elif kind == 3:  # truncated (a writer killed half way)
        del b[int(rng.integers(0, n + 1)) :]
    elif kind == 4:  # grown
        b += rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
    elif kind == 5 and n:  # a chunk removed
        i = int(rng.integers(0, n))
        del b[i : i + int(rng.integers(1, 64))]
    elif kind == 6 and n:  # a chunk repeated
        i = int(rng.integers(0, n))
        b[i:i] = b[i : i + int(rng.integers(1, 64))]
    elif kind == 7 and n:  # the header region: where a .npy says what it holds
        for i in rng.integers(0, min(n, 128), int(rng.integers(1, 5))):
            b[i] = int(rng.integers(32, 127))
    else:  # emptied
        b = bytearray()
    return bytes(b)


def mutate_meta(meta: dict, rng: np.random.Generator) -> object:
    """``meta.json``'s content changed as JSON: a wrong type, a missing or odd field."""
    kind = int(rng.integers(7))
    odd = [None, [], {}, -1, 2**70, 1.5, "x", True, [1, 2]]
    if kind == 0:
        return odd[int(rng.integers(len(odd)))]
    meta = json.loads(json.dumps(meta))
    if kind == 1:
        meta.pop(str(rng.choice(list(meta))))
    elif kind == 2:
        meta[str(rng.choice(list(meta)))] = odd[int(rng.integers(len(odd)))]
    elif kind == 3:
        rec = meta["arrays"][str(rng.choice(list(meta["arrays"])))]
        rec[str(rng.choice(list(rec)))] = odd[int(rng.integers(len(odd)))]
    elif kind == 4:
        meta["scalars"]["full"] = odd[int(rng.integers(len(odd)))]
    elif kind == 5:
        meta["arrays"].pop(str(rng.choice(list(meta["arrays"]))))
    else:
        meta["scalars"]["ent"] = [1, 2, 3]  # a scalar named like an array
    return meta


def forge(array: np.ndarray, n_src: int, rng: np.random.Generator) -> tuple[np.ndarray, bool]:
    """``array`` changed and to be written as a valid ``.npy`` with a matching
    checksum; returns it and whether only values changed (same dtype, shape)."""
    kind = int(rng.integers(4))
    if kind == 0 and array.size:  # values only
        v = array.copy()
        picks = rng.integers(0, v.size, int(rng.integers(1, 20)))
        if v.dtype.kind in "iu":
            info = np.iinfo(v.dtype)
            pool = [
                e for e in (*EDGES, n_src - 1, n_src, -1, -(2**31)) if info.min <= e <= info.max
            ]
            v.flat[picks] = rng.choice(pool, picks.size)
        else:
            v.flat[picks] = rng.choice([0.0, -1.0, np.inf, np.nan, 1e30], picks.size)
        return v, True
    if kind == 1:  # another dtype
        dtypes = [np.int32, np.int64, np.uint32, np.float32, np.float64, np.uint16, ">u4"]
        return array.astype(dtypes[int(rng.integers(len(dtypes)))]), False
    if kind == 2 and array.size > 1:  # another shape
        return (array.reshape(1, -1) if array.ndim == 1 else array.ravel()), False
    return array[: int(rng.integers(0, array.size + 1))].copy(), False  # another length


# -------------------------------------------------------------------- worker


def _record(path: Path, data: bytes) -> dict:
    """What meta.json records of a ``.npy`` file of bytes ``data``."""
    from lightprobe.plancache import checksum

    array = np.load(path, allow_pickle=False)
    return {
        "bytes": len(data),
        "crc32": checksum(data),
        "dtype": str(array.dtype),
        "shape": list(array.shape),
    }


class Worker:
    """Runs cases in this process: a cache folder, good entries, fresh results."""

    def __init__(self, root: Path):
        os.environ["LIGHTPROBE_CACHE"] = str(root)
        from lightprobe import plancache, resample
        from lightprobe.projections import get_projection

        self.root, self.plancache, self.resample = root, plancache, resample
        plancache.MIN_TEXELS = 1
        built = {}
        build = resample._build_plan

        def memo(*args):
            if args not in built:
                built[args] = build(*args)
            p = built[args]
            return type(p)(*(np.array(getattr(p, a)) for a in resample._PLAN_ARRAYS), p.full)

        resample._build_plan = memo
        self.convs = [
            (get_projection(s), ss, get_projection(d), ds) for s, ss, d, ds in CONVERSIONS
        ]
        self.good, self.fresh, self.sources = {}, {}, {}
        for k in range(len(self.convs)):
            self.convert(k, 3)
            (entry,) = [e for e in root.iterdir() if not e.name.startswith(".")]
            self.good[k] = (entry.name, {f: (entry / f).read_bytes() for f in FILES})
            shutil.rmtree(entry)

    def data(self, k: int, channels: int) -> np.ndarray:
        """The source of conversion ``k``: smooth noise and one sun (a fresh copy
        each call; drawn once per conversion and channel count)."""
        if (k, channels) not in self.sources:
            shape = self.convs[k][1]
            x = np.random.default_rng(k).random((*shape, channels), np.float32)
            x.reshape(-1, channels)[x.size // channels // 3] = 1e4
            self.sources[k, channels] = x
        return self.sources[k, channels].copy()

    def convert(self, k: int, channels: int) -> np.ndarray:
        """Conversion ``k``, its plan taken from the cache afresh."""
        src, _, dst, dst_shape = self.convs[k]
        self.resample._plan.cache_clear()
        return self.resample.resample(self.data(k, channels), src, dst, dst_shape)

    def reference(self, k: int, channels: int) -> np.ndarray:
        """Conversion ``k`` with a plan just built (no cache)."""
        if (k, channels) not in self.fresh:
            os.environ["LIGHTPROBE_CACHE"] = "off"
            try:
                self.fresh[k, channels] = self.convert(k, channels)
            finally:
                os.environ["LIGHTPROBE_CACHE"] = str(self.root)
        return self.fresh[k, channels]

    def damage(self, k: int, rng: np.random.Generator) -> tuple[str, bool]:
        """Write conversion ``k``'s good entry, then damage it; returns what was
        done and whether only a forged array's values changed."""
        name, files = self.good[k]
        entry = self.root / name
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        elif entry.exists() or entry.is_symlink():
            entry.unlink()
        entry.mkdir()
        for f, data in files.items():
            (entry / f).write_bytes(data)
        target = FILES[int(rng.integers(len(FILES)))]
        how = int(rng.integers(10))
        if how < 5:
            (entry / target).write_bytes(mutate(files[target], rng))
            return f"mutate {target}", False
        if how == 5:  # gone, or not a regular file any more
            (entry / target).unlink()
            instead = int(rng.integers(4))
            if instead == 1:
                os.mkfifo(entry / target)
            elif instead == 2:
                (entry / target).symlink_to(entry / FILES[int(rng.integers(len(FILES)))])
            elif instead == 3:
                (entry / target).symlink_to("/dev/zero")
            kinds = ["deleted", "a FIFO", "a link to a sibling", "a link to /dev/zero"]
            return f"{target} {kinds[instead]}", False
        if how == 6:
            meta = mutate_meta(json.loads(files["meta.json"]), rng)
            (entry / "meta.json").write_text(json.dumps(meta))
            return f"meta.json -> {json.dumps(meta)[:80]}", False
        if how == 7:
            shutil.rmtree(entry)
            instead = int(rng.integers(3))
            if instead == 0:
                entry.write_bytes(b"x")
            elif instead == 1:
                entry.mkdir()
            else:
                entry.symlink_to(self.root / "nowhere")
            return f"entry replaced ({['a file', 'empty', 'a dangling link'][instead]})", False
        array = target if target != "meta.json" else "ent.npy"
        n_src = int(np.prod(CONVERSIONS[k][1]))
        v, values_only = forge(np.load(entry / array), n_src, rng)
        np.save(entry / array, v)
        meta = json.loads(files["meta.json"])
        a = array[: -len(".npy")]
        meta["arrays"][a] = _record(entry / array, (entry / array).read_bytes())
        (entry / "meta.json").write_text(json.dumps(meta))
        return f"forge {array} ({'values' if values_only else 'dtype/shape'})", values_only

    def case(self, seed: int, i: int) -> dict:
        """Case ``i``: damage an entry, convert, check; a dict of what happened."""
        rng = np.random.default_rng([seed, i])
        k = int(rng.integers(len(self.convs)))
        channels = int(rng.choice([3, 3, 1, 4]))
        what, values_only = self.damage(k, rng)
        out = {"i": i, "what": what, "conv": k}
        try:
            with warnings.catch_warnings(record=True) as said:
                warnings.simplefilter("always")
                got = self.convert(k, channels)
            with warnings.catch_warnings(record=True) as again_said:
                warnings.simplefilter("always")
                again = self.convert(k, channels)
        except Exception as e:  # noqa: BLE001 -- what the fuzzer looks for
            return {**out, "fail": f"exception {type(e).__name__}: {e}"}
        ref = self.reference(k, channels)
        same = np.array_equal(got, ref)
        problems = []
        if len(said) > 1:
            problems.append(f"{len(said)} warnings: {[str(w.message) for w in said]}")
        if again_said:
            problems.append(f"warned again: {str(again_said[0].message)}")
        if not same and not (values_only and not said):
            problems.append("output differs from a fresh plan's")
        if not np.array_equal(again, got):
            problems.append("the entry read back gives another output")
        if any(e.name.startswith(".") for e in self.root.iterdir()):
            problems.append("a temporary folder was left")
        out["warned"] = str(said[0].message) if said else ""
        out["safe-forgery"] = bool(values_only and not said and not same)
        return {**out, "fail": "; ".join(problems)} if problems else out


def worker_main(root: str, seed: int, start: int, stop: int) -> None:
    """Cases ``start:stop``, each announced on stdout before it runs (so a crash
    names its case) and its result as one JSON line after."""
    w = Worker(Path(root))
    print(json.dumps({"ready": True}), flush=True)
    for i in range(start, stop):
        print(json.dumps({"start": i}), flush=True)
        print(json.dumps(w.case(seed, i)), flush=True)


# ---------------------------------------------------------------------- test


def run_campaign(root: Path, seed: int, cases: int, batch: int = 2000) -> list[dict]:
    """All ``cases``, in worker processes of up to ``batch`` cases; a crash or a
    hang is that case's result and the next process starts after it."""
    results, i = [], 0
    # One numba thread: on a busy machine a parallel kernel's start costs more
    # than these small plans' work (20-40 ms against ~1 ms), and the kernels'
    # indexing is the same on any number of threads.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "NUMBA_NUM_THREADS": "1"}
    while i < cases:
        stop = min(cases, i + batch)
        shutil.rmtree(root, ignore_errors=True)
        root.mkdir(parents=True)
        cmd = [sys.executable, __file__, str(root), str(seed), str(i), str(stop)]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        try:
            stdout, stderr = proc.communicate(timeout=120 + HANG * (stop - i))
            hung = False
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
            hung = True
        current = None
        for line in stdout.decode().splitlines():
            msg = json.loads(line)
            if "start" in msg:
                current = msg["start"]
            elif "i" in msg:
                results.append(msg)
                current = None
        if proc.returncode == 0:
            i = stop
            continue
        if current is None:  # died before or between cases: not a case's fault
            raise AssertionError(f"fuzz worker failed: {stderr.decode()[-2000:]}")
        why = "hang" if hung else f"crash (status {proc.returncode})"
        results.append({"i": current, "fail": why, "stderr": stderr.decode()[-500:]})
        i = current + 1
    return results


def test_fuzzed_cache_entries_never_crash_and_always_give_the_fresh_result(tmp_path):
    cases = int(os.environ.get("LIGHTPROBE_FUZZ_CASES", "300"))
    seed = int(os.environ.get("LIGHTPROBE_FUZZ_SEED", "14"))
    t0 = time.perf_counter()
    results = run_campaign(tmp_path / "plans", seed, cases)
    failures = [r for r in results if r.get("fail")]
    assert len(results) == cases
    assert not failures, json.dumps(failures[:5], indent=1)
    warned = sum(1 for r in results if r.get("warned"))
    safe = sum(1 for r in results if r.get("safe-forgery"))
    print(
        f"\n{cases} cases (seed {seed}) in {time.perf_counter() - t0:.1f} s: 0 failures, "
        f"{warned} damaged entries rebuilt, {safe} forged in-bounds plans applied"
    )


if __name__ == "__main__":
    worker_main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))

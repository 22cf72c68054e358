"""kill -9 at random moments of ``convert``, ``prefilter`` and ``bake``.

Runs alternate between two inputs, A and B = 2 A, into the same output, so
a mix of an old and a new set shows.  After every kill the output is
absent, or wholly A's, or wholly B's (the bake's manifest SHA-256s match);
the run after the kills leaves no temporary file or folder behind.
``LIGHTPROBE_FAULT_KILLS`` sets the kills per command (default 3).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from checkout import subprocess_env

import lightprobe as lp

KILLS = int(os.environ.get("LIGHTPROBE_FAULT_KILLS") or 3)

COMMANDS = {
    "convert": ["convert", "{inp}", "out.exr", "--to", "cube", "--size", "256", "--dtype", "float"],
    "prefilter": ["prefilter", "{inp}", "out", "--size", "64"],
    "bake": ["bake", "{inp}", "out", "--preset", "raw", "--size", "16"],
}


def _start(work: Path, command: str, inp: str) -> subprocess.Popen:
    argv = [a.format(inp=inp) for a in COMMANDS[command]]
    return subprocess.Popen(
        [sys.executable, "-m", "lightprobe", *argv],
        cwd=work,
        env=subprocess_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def _run(work: Path, command: str, inp: str) -> float:
    t = time.perf_counter()
    proc = _start(work, command, inp)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()
    return time.perf_counter() - t


def _means(work: Path, command: str) -> list[float] | None:
    """Mean of every image of the output set, after checking the set is whole
    and consistent; None where there is no output."""
    if command == "convert":
        out = work / "out.exr"
        return [float(lp.load(out).faces.mean())] if out.exists() else None
    folder = work / "out"
    if not folder.exists():
        return None
    manifest = json.loads((folder / "manifest.json").read_text())
    if command == "bake":
        listed = {f["file"]: f["sha256"] for f in manifest["files"]}
        for name, sha in listed.items():
            assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == sha, name
        images = sorted(n for n in listed if n.endswith("_specular_00.exr") or "skybox" in n)
    else:
        listed = {lv["file"]: None for lv in manifest["levels"]}
        images = sorted(listed)
    present = {p.name for p in folder.iterdir()} - {"manifest.json"}
    assert present == set(listed), (present, listed)
    return [float(lp.load(folder / n).faces.mean()) for n in images]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_kill_9_leaves_an_old_or_a_new_set_and_no_temporaries(tmp_path, command):
    env = lp.EnvMap.from_function(lambda d: 1.2 + d, "latlong", 32)
    lp.save(env, tmp_path / "a.exr", dtype="float")
    lp.save(lp.EnvMap(env.faces * 2, env.projection), tmp_path / "b.exr", dtype="float")
    # One complete set of each input; B's run first also warms numba's cache,
    # so A's run, which replaces B's set, times a warm start.
    _run(tmp_path, command, "b.exr")
    ref_b = _means(tmp_path, command)
    took = _run(tmp_path, command, "a.exr")
    ref_a = _means(tmp_path, command)
    assert not np.allclose(ref_a, ref_b)
    rng = np.random.default_rng(14)
    killed = 0
    for k in range(KILLS):
        proc = _start(tmp_path, command, "b.exr" if k % 2 == 0 else "a.exr")  # over A's set first
        time.sleep(rng.uniform(0.4, 1.0) * took)  # past the imports, mostly
        if proc.poll() is None:
            proc.kill()
            killed += 1
        proc.communicate(timeout=300)
        got = _means(tmp_path, command)
        assert got is not None  # a set was there before: one stays
        assert np.allclose(got, ref_a) or np.allclose(got, ref_b), (got, ref_a, ref_b)
    _run(tmp_path, command, "a.exr")
    assert np.allclose(_means(tmp_path, command), ref_a)
    out = "out.exr" if command == "convert" else "out"
    assert sorted(os.listdir(tmp_path)) == sorted(["a.exr", "b.exr", out])  # no temporaries
    strays = [p for p in tmp_path.rglob(".*")]
    assert strays == [], strays
    assert killed >= 1, f"none of {KILLS} runs was still going when killed"

"""A conversion the kernels apply reads its cached plan on a thread while numba
imports (lightprobe.sparse.prefetch): the kernels then take that plan, and
the result is the one a plan read on the spot gives, bit for bit.  Each
process is fresh (numba not yet imported), as a command's is."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from checkout import subprocess_env

CONVERT = r"""
import sys, threading, numpy as np
import lightprobe
from lightprobe import sparse
sparse.NUMPY_ENTRIES = int(sys.argv[2])  # 0: the kernels' way, even for a cached plan
readers = []
read_plan = sparse._read_plan
def spy(*a):
    readers.append(threading.current_thread().name)
    return read_plan(*a)
sparse._read_plan = spy
rng = np.random.default_rng(1)
env = lightprobe.EnvMap.from_array(rng.random((64, 128, 3), dtype=np.float32) ** 4, "latlong")
out = env.to("cube", 64)  # (a plan the cache keeps on disk)
np.save(sys.argv[1], out.faces)
print(",".join(readers), "|", len(sparse._PREFETCHED))
"""


def _convert(tmp_path, name, entries, env):
    path = tmp_path / f"{name}.npy"
    done = subprocess.run(
        [sys.executable, "-c", CONVERT, str(path), str(entries)],
        capture_output=True, text=True, env=env, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    readers, left = done.stdout.strip().splitlines()[-1].split("|")
    return np.load(path), [r for r in readers.strip().split(",") if r], int(left)


def test_the_kernels_take_the_plan_read_beside_numbas_import(tmp_path):
    env = {**subprocess_env(), "LIGHTPROBE_CACHE": str(tmp_path / "plans")}
    built, readers, _ = _convert(tmp_path, "built", 0, env)  # no plan yet: nothing ahead
    assert readers == ["MainThread"]  # (the kernels' look, finding none, then the build)
    again, readers, left = _convert(tmp_path, "again", 0, env)
    assert len(readers) == 1 and readers[0].startswith("lightprobe-plan"), readers
    assert left == 0  # taken, not left behind
    assert again.tobytes() == built.tobytes()
    numpy_way, readers, _ = _convert(tmp_path, "numpy", 10**9, env)
    assert readers == ["MainThread"]  # the numpy product reads it itself, numba never imported
    np.testing.assert_allclose(numpy_way, built, rtol=1e-5, atol=1e-7)

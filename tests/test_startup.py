"""What a process loads before it works: structure, not timing.

``import lightprobe`` must load none of numpy, numba, OpenImageIO, click or
rich (the command's entry point installs its Ctrl-C handling first);
``--help``, ``--version``, ``info``, ``sh`` and ``irradiance`` of a
lat-long, and a conversion whose plan is cached must not import numba at
all (its import and the first load of a kernel cost 0.3-0.4 s, more than
their work).  Each check runs a fresh
interpreter, through the console command's own entry point.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from checkout import SRC, subprocess_env

HEAVY = ("numpy", "numba", "OpenImageIO", "click", "rich", "scipy")


def loaded_after(code: str, *argv: str, env: dict | None = None) -> set[str]:
    """Top-level and marker modules in ``sys.modules`` after running ``code``."""
    probe = code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"
    done = subprocess.run(
        [sys.executable, "-c", probe, *argv],
        capture_output=True,
        text=True,
        env=subprocess_env() if env is None else env,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return set(json.loads(done.stdout.strip().splitlines()[-1]))


def test_import_lightprobe_loads_nothing_heavy():
    mods = loaded_after("import lightprobe; lightprobe.__version__")
    assert not mods & set(HEAVY), sorted(mods & set(HEAVY))


def test_entry_point_loads_nothing_heavy():
    mods = loaded_after("import lightprobe.entry")
    assert not mods & set(HEAVY), sorted(mods & set(HEAVY))


RUN = """
import sys
from lightprobe.entry import light_numba
light_numba()
from lightprobe.cli import main
sys.modules.setdefault("scipy.linalg.cython_blas", None)
sys.modules.setdefault("cffi", None)
assert main(sys.argv[1:]) == 0
"""


def write_map(tmp_path) -> str:
    from lightprobe.io.images import write_image

    rng = np.random.default_rng(3)
    path = tmp_path / "map.exr"
    write_image(path, rng.random((32, 64, 3), np.float32), dtype="float")
    return str(path)


def test_help_and_version_import_no_numba():
    for argv in (["--help"], ["--version"], ["convert", "--help"]):
        mods = loaded_after(RUN, *argv)
        assert "numba" not in mods, argv
        assert "lightprobe.kernels" not in mods, argv


def test_info_imports_no_numba(tmp_path):
    mods = loaded_after(RUN, "info", write_map(tmp_path), "--json")
    assert "numba" not in mods


def test_info_of_a_cube_imports_no_numba(tmp_path):
    from lightprobe.io.images import write_image

    path = tmp_path / "cross.exr"
    write_image(path, np.random.default_rng(4).random((24, 32, 3), np.float32), dtype="float")
    mods = loaded_after(RUN, "info", str(path), "--json")
    assert "numba" not in mods


def test_sh_of_a_latlong_imports_no_numba(tmp_path):
    mods = loaded_after(RUN, "sh", write_map(tmp_path), "-o", str(tmp_path / "sh.json"))
    assert "numba" not in mods
    assert json.loads((tmp_path / "sh.json").read_text())


def test_irradiance_of_a_latlong_imports_no_numba(tmp_path):
    out = tmp_path / "irr.exr"
    mods = loaded_after(RUN, "irradiance", write_map(tmp_path), str(out), "--size", "8")
    assert "numba" not in mods
    assert out.exists()


def test_convert_imports_numba_without_scipy(tmp_path):
    out = tmp_path / "c.exr"
    argv = ("convert", write_map(tmp_path), str(out), "--to", "cube", "--size", "8")
    mods = loaded_after(RUN, *argv)
    assert "numba" in mods and "scipy" not in mods
    assert out.exists()


@pytest.mark.parametrize("rotate", [(), ("--rotate", "90,10,0")], ids=["plain", "rotated"])
def test_a_warm_convert_imports_no_numba_and_writes_what_the_kernels_write(tmp_path, rotate):
    """Once the plan is cached, a conversion numpy applies faster than numba's
    fixed cost imports no numba, and writes the kernels' result (to half-float
    rounding of values equal to float32 rounding)."""
    from lightprobe.io.images import read_image

    env = {**subprocess_env(), "LIGHTPROBE_CACHE": str(tmp_path / "plans")}
    src = write_map(tmp_path)
    outs = []
    for k in range(2):  # the first builds the plan with numba, the second applies it
        out = tmp_path / f"c{k}.exr"
        argv = ("convert", src, str(out), "--to", "cube", "--size", "64", *rotate)
        mods = loaded_after(RUN, *argv, env=env)
        assert ("numba" in mods) == (k == 0), k
        assert "lightprobe.kernels" not in mods or k == 0
        outs.append(read_image(out).pixels)
    np.testing.assert_allclose(outs[1], outs[0], rtol=1e-3)


def test_numba_imported_later_skips_scipy_and_leaves_it_importable():
    mods = loaded_after(
        "import sys\n"
        "from lightprobe.entry import light_numba\n"
        "light_numba()\n"
        "assert 'numba' not in sys.modules\n"
        "import numba\n"
        "assert numba.njit and 'scipy' not in sys.modules\n"
        "import scipy, yaml  # refused only while numba was imported\n"
        "assert scipy.__version__ and yaml.safe_load('a: 1') == {'a': 1}\n"
    )
    assert {"numba", "scipy", "yaml"} <= mods


BLAS_THREADS = """
import ctypes, os, sys
from lightprobe.entry import import_numpy
before = os.environ.get("OPENBLAS_NUM_THREADS")
import_numpy()
assert "numpy" in sys.modules and os.environ.get("OPENBLAS_NUM_THREADS") == before
libs = sorted({l.split()[-1] for l in open("/proc/self/maps") if "openblas" in l.lower()})
get = getattr(ctypes.CDLL(libs[0]), "scipy_openblas_get_num_threads64_", None) if libs else None
print(get() if get else "unknown")
"""


def test_numpy_is_imported_with_one_blas_thread_and_the_environment_left_as_it_was():
    for extra, want in (({}, "1"), ({"OPENBLAS_NUM_THREADS": "2"}, "2")):
        env = dict(os.environ, PYTHONPATH=str(SRC), **extra)
        for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            if v not in extra:
                env.pop(v, None)
        done = subprocess.run(
            [sys.executable, "-c", BLAS_THREADS], env=env, capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr[-2000:]
        assert done.stdout.strip() in (want, "unknown")

"""Kernels compiled at install: found first, used only where they fit, never
a reason for an install to fail.

The lookup tests run a copy of the package with one small kernel of their
own added to ``lightprobe/kernels`` (it compiles in a fraction of a second),
each step in a fresh process with a fresh ``NUMBA_CACHE_DIR``, and count
numba's ``numba:compile`` events (they fire on a cache miss only).
"""

from __future__ import annotations

import importlib.util
import json
import os
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from checkout import SRC, subprocess_env

from lightprobe import kernels, warmup

ROOT = SRC.parent

PROBE_KERNEL = '''"""A kernel of the tests' own."""

import numba as nb


@nb.njit(cache=True)
def twice(x):
    return 2 * x
'''

#: Runs in the copy: calls ``twice`` on each argument (ints stay ints), prints
#: the results and the number of compiles; or merges cache folders.
DRIVER = """
import json, os, sys
from pathlib import Path
from numba.core import event

compiles = []
class Count(event.Listener):
    def on_start(self, e):
        compiles.append(e.data["dispatcher"].py_func.__qualname__)
    def on_end(self, e):
        pass
event.register("numba:compile", Count())

from lightprobe import warmup
from lightprobe.kernels import _probe

if sys.argv[1] == "merge":  # merge PREBUILT CACHE...
    caches = [warmup.kernel_subfolder(Path(p)) for p in sys.argv[3:]]
    print(json.dumps(warmup.merge(caches, Path(sys.argv[2]))))
else:  # run VALUE... or build PREBUILT VALUE...: then merge this cache into PREBUILT
    values = sys.argv[2:] if sys.argv[1] == "run" else sys.argv[3:]
    args = [int(a) if a.isdigit() else float(a) for a in values]
    out = [_probe.twice(a) for a in args]
    merged = None
    if sys.argv[1] == "build":
        own = warmup.kernel_subfolder(Path(os.environ["NUMBA_CACHE_DIR"]))
        merged = warmup.merge([own], Path(sys.argv[2]))
    print(json.dumps({"out": out, "compiles": compiles, "file": _probe.__file__,
                      "merged": merged}))
"""


@pytest.fixture
def package(tmp_path) -> Path:
    """A copy of ``lightprobe`` with ``kernels/_probe.py``; returns the folder above it."""
    top = tmp_path / "copy"
    ignore = shutil.ignore_patterns("__pycache__", "_prebuilt")
    shutil.copytree(SRC / "lightprobe", top / "lightprobe", ignore=ignore)
    (top / "lightprobe" / "kernels" / "_probe.py").write_text(PROBE_KERNEL)
    (tmp_path / "driver.py").write_text(DRIVER)
    return top


def _run(package: Path, cache: Path, *args, **env) -> dict:
    environ = {k: v for k, v in os.environ.items() if k != "LIGHTPROBE_PREBUILT"}
    environ.update(PYTHONPATH=str(package), NUMBA_CACHE_DIR=str(cache), **env)
    driver = package.parent / "driver.py"
    done = subprocess.run([sys.executable, str(driver), *map(str, args)], env=environ,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1])


def _prebuilt(package: Path) -> Path:
    return package / "lightprobe" / "kernels" / "_prebuilt"


def _prebuild(package: Path, tmp_path: Path, *values) -> Path:
    """Compile ``twice`` for the types of ``values`` and merge that cache into
    the copy's prebuilt folder, as the prebuild does."""
    built = _run(package, tmp_path / "build", "build", _prebuilt(package), *values)
    assert built["compiles"] == ["twice"] * len(values)
    assert built["file"].startswith(str(package)) and built["merged"] == len(values)
    return _prebuilt(package)


def _listing(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def test_prebuilt_kernels_load_with_a_fresh_numba_cache(package, tmp_path):
    """Two processes' caches merged (as the prebuild's two processes are)."""
    caches = [tmp_path / "float", tmp_path / "int"]
    assert _run(package, caches[0], "run", 1.5)["compiles"] == ["twice"]
    assert _run(package, caches[1], "run", 7)["compiles"] == ["twice"]
    prebuilt = _prebuilt(package)
    assert _run(package, tmp_path / "merging", "merge", prebuilt, *caches) == 2
    before = _listing(prebuilt)
    fresh = tmp_path / "fresh"
    ran = _run(package, fresh, "run", 2.25, 7)
    assert ran == {**ran, "out": [4.5, 14], "compiles": []}
    assert not list(fresh.rglob("*_probe.twice*"))  # loaded, so nothing saved
    assert _listing(prebuilt) == before


def test_a_type_not_prebuilt_compiles_and_is_saved_in_the_usual_cache(package, tmp_path):
    prebuilt = _prebuild(package, tmp_path, 1.5)
    before = _listing(prebuilt)
    fresh = tmp_path / "fresh"
    assert _run(package, fresh, "run", 3)["compiles"] == ["twice"]
    again = _run(package, fresh, "run", 3, 0.5)
    assert again["out"] == [6, 1.0] and again["compiles"] == []
    assert list(fresh.rglob("*_probe.twice*.nbc"))
    assert _listing(prebuilt) == before  # never written at run time


def test_an_edit_to_any_kernel_source_stops_the_prebuilt_code_matching(package, tmp_path):
    prebuilt = _prebuild(package, tmp_path, 1.5)
    assert _run(package, tmp_path / "a", "run", 1.5)["compiles"] == []
    sibling = package / "lightprobe" / "kernels" / "resample.py"
    sibling.write_text(sibling.read_text() + "\n# an edited comment\n")
    ran = _run(package, tmp_path / "b", "run", 1.5)
    assert ran["compiles"] == ["twice"] and ran["out"] == [3.0]
    assert list(prebuilt.glob("*.nbi"))  # still there, just not used


def test_code_built_for_another_cpu_is_not_used(package, tmp_path):
    prebuilt = _prebuild(package, tmp_path, 1.5)
    (index,) = prebuilt.glob("_probe.twice-*.nbi")
    with open(index, "rb") as f:
        version = pickle.load(f)
        stamp, overloads = pickle.loads(f.read())
    (key,) = overloads
    sig, (triple, cpu, features), code = key
    assert _run(package, tmp_path / "a", "run", 1.5)["compiles"] == []
    other = {(sig, (triple, "a-cpu-of-another-make", features), code): overloads[key]}
    with open(index, "wb") as f:
        pickle.dump(version, f, protocol=-1)
        f.write(pickle.dumps((stamp, other)))
    assert _run(package, tmp_path / "b", "run", 1.5)["compiles"] == ["twice"]


def test_a_damaged_prebuilt_folder_falls_back_to_the_jit(package, tmp_path):
    prebuilt = _prebuild(package, tmp_path, 1.5)
    for path in prebuilt.glob("_probe.twice-*"):
        path.write_bytes(b"not a pickle")
    ran = _run(package, tmp_path / "a", "run", 1.5)
    assert ran["compiles"] == ["twice"] and ran["out"] == [3.0]


def test_lightprobe_prebuilt_off_ignores_the_folder(package, tmp_path):
    _prebuild(package, tmp_path, 1.5)
    ran = _run(package, tmp_path / "a", "run", 1.5, LIGHTPROBE_PREBUILT="off")
    assert ran["compiles"] == ["twice"]


def test_the_checkout_s_prebuilt_kernels_cover_a_small_conversion(tmp_path):
    """After ``pip install -e .`` (CI's install): a conversion and its input,
    in a fresh process with fresh caches, compile nothing."""
    manifest = kernels.PREBUILT / "manifest.json"
    if not manifest.is_file():
        pytest.skip("no prebuilt kernels in this checkout (pip install -e . builds them)")
    import numba

    info = json.loads(manifest.read_text())
    stamp = kernels.package_stamp(Path(kernels.__file__).parent, kernels.COMPILED_IN)
    if info.get("stamp") != stamp.hex() or info.get("numba") != numba.__version__:
        pytest.skip("the prebuilt kernels are of other sources or another numba (rebuild them)")
    script = (
        "import sys, os\n"
        "from numba.core import event\n"
        "class Stop(event.Listener):\n"
        "    def on_start(self, e):\n"
        "        print('compiled', e.data['dispatcher'].py_func.__qualname__, flush=True)\n"
        "        os._exit(3)\n"
        "    def on_end(self, e):\n"
        "        pass\n"
        "event.register('numba:compile', Stop())\n"
        "from lightprobe.cli import main\n"
        "t = sys.argv[1]\n"
        "assert main(['sky', t + '/sky.hdr', '--size', '64']) == 0\n"
        "assert main(['convert', t + '/sky.hdr', t + '/cube.exr', '--to', 'cube']) == 0\n"
    )
    env = {**subprocess_env(), "NUMBA_CACHE_DIR": str(tmp_path / "nb")}
    env["LIGHTPROBE_CACHE"] = str(tmp_path / "plans")
    env.pop("LIGHTPROBE_PREBUILT", None)
    done = subprocess.run([sys.executable, "-c", script, str(tmp_path)], env=env,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr[-2000:]
    assert (tmp_path / "cube.exr").is_file()


def test_every_command_has_a_warm_up_or_a_reason_not_to():
    from lightprobe.cli import cli

    covered = {cmd[0] for family in warmup.FAMILIES.values() for cmd in family()}
    covered |= {cmd[0] for cmd in warmup.INPUTS}
    reasons = {"batch": "runs the other commands", "view": "a server: its kernels are convert's"}
    assert set(cli.commands) - covered == set(reasons)


def test_the_processes_share_every_family_once():
    for jobs in (1, 2, 3, 8):
        shares = [name for group in warmup.groups(jobs) for name in group]
        assert sorted(shares) == sorted(warmup.FAMILIES)


# The build backend's guard ---------------------------------------------------


@pytest.fixture
def backend(monkeypatch):
    spec = importlib.util.spec_from_file_location("lp_backend", ROOT / "_build" / "backend.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.delenv("LIGHTPROBE_NO_PREBUILD", raising=False)
    return module


def _lines(capsys) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


def test_a_failing_prebuild_says_so_in_one_line_and_lets_the_build_go_on(backend, tmp_path, capsys):
    fail = [sys.executable, "-c", "import sys; print('no numba here'); sys.exit(2)"]
    assert backend.prebuild(tmp_path / "p", command=fail) is False
    (line,) = _lines(capsys)
    assert line.startswith("lightprobe prebuild: not done (no numba here)")
    assert not (tmp_path / "p").exists()


def test_a_prebuild_past_its_time_limit_is_stopped(backend, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(backend, "MARGIN", 0.0)
    hang = [sys.executable, "-c", "import time; time.sleep(60)"]
    assert backend.prebuild(tmp_path / "p", timeout=0.5, command=hang) is False
    (line,) = _lines(capsys)
    assert "past 0 s" in line or "past 1 s" in line


def test_a_prebuild_that_cannot_start_is_one_line(backend, tmp_path, capsys):
    assert backend.prebuild(tmp_path / "p", command=[str(tmp_path / "missing")]) is False
    (line,) = _lines(capsys)
    assert line.startswith("lightprobe prebuild: not done (FileNotFoundError")


def test_no_prebuild_skips_it_and_its_requirements(backend, tmp_path, capsys, monkeypatch):
    # setuptools' own list (it needs a setuptools new enough for this project)
    for hook in ("get_requires_for_build_editable", "get_requires_for_build_wheel"):
        monkeypatch.setattr(backend._setuptools, hook, lambda config_settings=None: ["wheel"])
    with_prebuild = backend.get_requires_for_build_editable()
    assert any(r.startswith("numba") for r in with_prebuild)
    assert any(r.startswith("openimageio") for r in with_prebuild)
    monkeypatch.setenv("LIGHTPROBE_NO_PREBUILD", "1")
    assert not any(r.startswith("numba") for r in backend.get_requires_for_build_wheel())
    ran = tmp_path / "ran"
    touch = [sys.executable, "-c", f"open({str(ran)!r}, 'w')"]
    assert backend.prebuild(tmp_path / "p", command=touch) is False
    assert not ran.exists()
    assert _lines(capsys) == ["lightprobe prebuild: skipped (LIGHTPROBE_NO_PREBUILD is set)"]


RECORD = "lightprobe-0.1.0.dist-info/RECORD"


def _fake_wheel(folder: Path) -> str:
    name = "lightprobe-0.1.0-py3-none-any.whl"
    with zipfile.ZipFile(folder / name, "w") as z:
        z.writestr("lightprobe/__init__.py", "X = 1\n")
        z.writestr(RECORD, f"lightprobe/__init__.py,sha256=x,6\n{RECORD},,\n")
    return name


def test_a_wheel_is_built_when_the_prebuild_fails(backend, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(backend._setuptools, "build_wheel", lambda d, *a: _fake_wheel(Path(d)))
    real = backend.prebuild
    fail = [sys.executable, "-c", "raise SystemExit('boom')"]
    monkeypatch.setattr(backend, "prebuild", lambda into: real(into, command=fail))
    name = backend.build_wheel(str(tmp_path))
    with zipfile.ZipFile(tmp_path / name) as z:
        assert sorted(z.namelist()) == [
            "lightprobe-0.1.0.dist-info/RECORD",
            "lightprobe/__init__.py",
        ]
    assert _lines(capsys) == [
        "lightprobe prebuild: not done (boom); the kernels compile on first use"
    ]


def test_prebuilt_files_join_the_wheel_with_their_record_lines(backend, tmp_path):
    import base64
    import hashlib

    name = _fake_wheel(tmp_path)
    folder = tmp_path / "_prebuilt"
    folder.mkdir()
    (folder / "k.nbi").write_bytes(b"index")
    (folder / "k.1.nbc").write_bytes(bytes(range(256)) * 40)
    assert backend.add_to_wheel(tmp_path / name, folder, backend.PREBUILT) == 2
    with zipfile.ZipFile(tmp_path / name) as z:
        names = z.namelist()
        assert len(names) == len(set(names)) == 4
        record = z.read(RECORD).decode().splitlines()
        assert record[-1] == f"{RECORD},,"
        rows = {line.split(",")[0]: line.split(",")[1:] for line in record}
        for path in ("k.nbi", "k.1.nbc"):
            arc = f"lightprobe/kernels/_prebuilt/{path}"
            data = z.read(arc)
            digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=")
            assert rows[arc] == [f"sha256={digest.decode()}", str(len(data))]
            assert data == (folder / path).read_bytes()

"""lightprobe's build backend: setuptools', with the kernels compiled at install.

Every PEP 517 hook is setuptools' own; in addition, ``build_wheel`` and
``build_editable`` run the prebuild (``python -m lightprobe.warmup``) once
setuptools is done: a fresh Python of the build environment imports
lightprobe from this source tree, runs every command family on tiny inputs,
and keeps numba's machine code for the package's kernels in
``lightprobe/kernels/_prebuilt`` (added to the wheel; written in place for an
editable install, whose package is this tree).  The first command after
install then loads that code instead of compiling it.

The prebuild never fails an install: without numba or the package's other
dependencies in the build environment, with ``LIGHTPROBE_NO_PREBUILD=1``,
past its time limit (``LIGHTPROBE_PREBUILD_TIMEOUT`` seconds, default 600)
or on any error, it prints one line saying so and the install goes on; the
kernels then compile on first use, as without it.  To that end the
requirements of the build are setuptools' plus the project's runtime
dependencies (read from ``pyproject.toml``, so that they are listed once).
"""

from __future__ import annotations

import base64
import hashlib
import os
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

from setuptools import build_meta as _setuptools
from setuptools.build_meta import *  # noqa: F403 (every hook, delegated)

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
#: Where the prebuilt kernels go, relative to the package's parent folder.
PREBUILT = Path("lightprobe") / "kernels" / "_prebuilt"
#: Seconds the warm-up gets beyond its own time limit (which it keeps) before
#: it is stopped from here.
MARGIN = 60.0


def _say(text: str) -> None:
    print(f"lightprobe prebuild: {text}", file=sys.stderr, flush=True)


def skip_reason() -> str:
    """Why the prebuild is not to run ("" when it is)."""
    if os.environ.get("LIGHTPROBE_NO_PREBUILD", "") not in ("", "0"):
        return "skipped (LIGHTPROBE_NO_PREBUILD is set)"
    return ""


def _timeout() -> float:
    try:
        return max(float(os.environ.get("LIGHTPROBE_PREBUILD_TIMEOUT", "600")), 1.0)
    except ValueError:
        return 600.0


def runtime_requires() -> list[str]:
    """The project's ``dependencies`` from ``pyproject.toml`` ([] if unreadable)."""
    try:
        if sys.version_info >= (3, 11):
            import tomllib
        else:
            import tomli as tomllib
        with open(ROOT / "pyproject.toml", "rb") as f:
            return list(tomllib.load(f)["project"]["dependencies"])
    except Exception:
        return []


def get_requires_for_build_wheel(config_settings=None):
    extra = [] if skip_reason() else runtime_requires()
    return _setuptools.get_requires_for_build_wheel(config_settings) + extra


def get_requires_for_build_editable(config_settings=None):
    extra = [] if skip_reason() else runtime_requires()
    return _setuptools.get_requires_for_build_editable(config_settings) + extra


def prebuild(into: Path, timeout: float | None = None, command: list[str] | None = None) -> bool:
    """Run the prebuild into ``into``; says what it did in one line.

    Returns whether ``into`` now holds prebuilt kernels.  Never raises:
    every failure is the one line, and the kernels compile on first use.
    ``command`` replaces the warm-up's (tests).
    """
    reason = skip_reason()
    if reason:
        _say(reason)
        return False
    timeout = _timeout() if timeout is None else timeout
    warmup = [sys.executable, "-m", "lightprobe.warmup", "--into", str(into)]
    cmd = command or [*warmup, "--timeout", str(timeout)]
    path = os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])
    try:
        done = subprocess.run(
            cmd,
            env={**os.environ, "PYTHONPATH": path},
            capture_output=True,
            text=True,
            timeout=timeout + MARGIN,
        )
        lines = (done.stdout + done.stderr).strip().splitlines()
        if done.returncode == 0:
            _say(lines[-1].removeprefix("lightprobe prebuild: ") if lines else "done")
            return Path(into).is_dir()
        why = lines[-1].strip() if lines else f"exit status {done.returncode}"
    except subprocess.TimeoutExpired:
        why = f"past {timeout + MARGIN:.0f} s"
    except Exception as e:  # never fail the install
        why = f"{type(e).__name__}: {e}"
    _say(f"not done ({why}); the kernels compile on first use")
    return False


def add_to_wheel(wheel: Path, folder: Path, arcdir: Path) -> int:
    """Add the files of ``folder`` to ``wheel`` under ``arcdir``, with their
    lines in the wheel's RECORD; returns how many were added.

    The wheel is rewritten beside itself and replaced whole.
    """
    files = sorted(p for p in folder.iterdir() if p.is_file())
    tmp = wheel.with_name(wheel.name + ".tmp")
    with zipfile.ZipFile(wheel) as old, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as new:
        record = next(n for n in old.namelist() if n.endswith(".dist-info/RECORD"))
        lines = old.read(record).decode().splitlines()
        for item in old.infolist():
            if item.filename != record:
                new.writestr(item, old.read(item))
        for path in files:
            data = path.read_bytes()
            name = (arcdir / path.name).as_posix()
            new.writestr(name, data)
            digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=")
            lines.insert(len(lines) - 1, f"{name},sha256={digest.decode()},{len(data)}")
        new.writestr(record, "\n".join(lines) + "\n")
    os.replace(tmp, wheel)
    return len(files)


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    name = _setuptools.build_wheel(wheel_directory, config_settings, metadata_directory)
    with tempfile.TemporaryDirectory(prefix="lightprobe-wheel-") as tmp:
        folder = Path(tmp) / "_prebuilt"
        if prebuild(folder):
            try:
                add_to_wheel(Path(wheel_directory) / name, folder, PREBUILT)
            except Exception as e:  # never fail the install
                _say(f"not added to the wheel ({type(e).__name__}: {e})")
    return name


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    name = _setuptools.build_editable(wheel_directory, config_settings, metadata_directory)
    prebuild(SRC / PREBUILT)
    return name

"""The benchmark scripts still run against the current code (tiny sizes)."""

import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "bench"


def test_operator_anatomy_runs():
    args = ["--size", "128", "--face", "32", "--repeats", "1"]
    r = subprocess.run(
        [sys.executable, str(BENCH / "anatomy.py"), *args],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    for line in ("resample", "statistics pass", "operator, source in L2", "plan read + output"):
        assert line in r.stdout, r.stdout

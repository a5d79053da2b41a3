"""The benchmark suite runs end to end, so no benchmark script rots: a smoke run of two sections
in the fast suite, the whole suite in its quick mode behind the ``slow`` marker."""
from pathlib import Path
import subprocess
import sys

import pytest


REPO = Path(__file__).resolve().parent.parent


def _run(*args):
    r = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", *args], cwd=REPO, capture_output=True,
                       text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def test_benchmark_smoke():
    out = _run("wrench", "decouple")
    for title in ("wrench matrix K", "decouple latency"):
        assert title in out


@pytest.mark.slow
def test_benchmark_suite_runs_quick():
    out = _run()
    for title in ("wrench matrix K", "table build", "decouple latency", "off-grid accuracy",
                  "K error against grid resolution", "current allocation", "measured coil locations",
                  "closed-loop tracking", "failed coils", "memory floor", "single-precision", "linear model",
                  "twin", "fleet", "tolerances", "calibrate: fitted"):
        assert title in out

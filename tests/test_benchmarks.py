"""The benchmark suite runs end to end in its quick mode, so no benchmark script rots."""
from pathlib import Path
import subprocess
import sys

REPO = Path(__file__).resolve().parent.parent


def test_benchmark_suite_runs_quick():
    r = subprocess.run([sys.executable, "-m", "benchmarks", "--quick"], cwd=REPO, capture_output=True,
                       text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-3000:]
    for title in ("wrench matrix K", "table build", "decouple latency", "off-grid accuracy",
                  "K error against grid resolution", "current allocation", "measured coil locations",
                  "closed-loop tracking"):
        assert title in r.stdout

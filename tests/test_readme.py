"""The README's walk-through runs as written: every command between its ``<!-- tour -->`` markers."""
import os
from pathlib import Path
import re
import shlex
import shutil
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])))
CLI = [sys.executable, "-c", "from wrenchtab.cli.main import main; main()"]


def tour_blocks():
    text = (REPO / "README.md").read_text()
    m = re.search(r"<!-- tour -->(.*?)<!-- /tour -->", text, re.S)
    assert m, "README.md has no <!-- tour --> section"
    return re.findall(r"```(bash|python)\n(.*?)```", m.group(1), re.S)


def test_readme_walk_through_runs(tmp_path):
    if shutil.which("gcc") is None:
        pytest.skip("the walk-through's export --check needs gcc")
    (tmp_path / "examples").mkdir()
    shutil.copy(REPO / "examples" / "tour.toml", tmp_path / "examples")
    blocks = tour_blocks()
    commands = [ln for kind, body in blocks if kind == "bash" for ln in body.splitlines() if ln.strip()]
    python = [body for kind, body in blocks if kind == "python"]
    assert len(commands) >= 6 and len(python) == 1
    stages = set()
    for line in commands:
        args = shlex.split(line)
        assert args[0] == "wrenchtab", line
        r = subprocess.run(CLI + args[1:], cwd=tmp_path, capture_output=True, text=True, timeout=900, env=ENV)
        assert r.returncode == 0, f"{line}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
        stages.add(args[1])
        if args[1] == "simulate" and "--fail-coil" in args:
            assert "coil 20 failed at t = 0.1 s" in r.stdout and "not lost" in r.stdout
    assert {"build", "decouple", "verify", "simulate", "export"} <= stages
    for png in ("four_disc_error_map.png", "paper-four-translation_tracking.png"):
        assert (tmp_path / "tour_plots" / png).stat().st_size > 1000, png
    code = subprocess.run([sys.executable, "-c", python[0]], cwd=tmp_path, capture_output=True, text=True,
                          timeout=900, env=ENV)
    assert code.returncode == 0, code.stderr[-3000:]
    assert "(6, 16)" in code.stdout

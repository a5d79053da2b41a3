"""The layer contract (pyproject.toml, import-linter): layers import only downward, and the Numba
kernels import only kernels and the jit policy. Checked on the tree as it is, and shown to fail on a
back-edge planted in a copy of it."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _lint(cwd, package_parent):
    env = {"PYTHONPATH": str(package_parent), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
                           "sys.exit(lint_imports_command())", "--config", str(cwd / "pyproject.toml"), "--no-cache"],
                          cwd=cwd, env=env, capture_output=True, text=True)


def test_the_layer_contracts_hold():
    r = _lint(ROOT, ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "2 kept, 0 broken" in r.stdout


@pytest.mark.parametrize("module, line, edge", [
    ("wrenchtab/physics/coil.py", "import wrenchtab.runtime.table  # noqa", "wrenchtab.physics.coil -> wrenchtab.runtime.table"),
    ("wrenchtab/tables/spec.py", "import wrenchtab.analysis.verify  # noqa", "wrenchtab.tables.spec -> wrenchtab.analysis.verify"),
    ("wrenchtab/runtime/kernels/pinv.py", "from wrenchtab.physics.mover import ROW_NAMES  # noqa",
     "wrenchtab.runtime.kernels.pinv -> wrenchtab.physics.mover"),
])
def test_a_back_edge_breaks_the_contract(tmp_path, module, line, edge):
    shutil.copytree(ROOT / "wrenchtab", tmp_path / "wrenchtab", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    f = tmp_path / module
    f.write_text(f.read_text().replace("\nimport math\n", f"\nimport math\n{line}\n", 1))
    assert line in f.read_text()
    r = _lint(tmp_path, tmp_path)
    assert r.returncode != 0, r.stdout
    assert "BROKEN" in r.stdout and edge in r.stdout, r.stdout

"""The cluster path for real: a dask.distributed scheduler and two workers started as separate
processes (`dask scheduler`, `dask worker`), `wrenchtab build --backend dask --scheduler ADDRESS`
of a tiny coil table, bit-identical to the local build."""
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time

import pytest


pytest.importorskip("distributed")

SPEC = """name = "cluster_tiny"
kind = "coil"
mover = "halbach"
stator = "magfloor"
[activation]
side = 406.4
units = "mm"
slots = 36
[model]
quadrature_order = [1, 1, 1]
[axes.x]
start = 0.0
stop = 210.0
step = 70.0
units = "mm"
[axes.y]
start = 0.0
stop = 210.0
step = 70.0
units = "mm"
[axes.z]
start = -31.0
stop = -14.0
step = 17.0
units = "mm"
[axes.roll]
start = -2.0
stop = 2.0
step = 2.0
units = "deg"
[axes.pitch]
start = -2.0
stop = 2.0
step = 2.0
units = "deg"
[axes.yaw]
start = 0.0
stop = 90.0
step = 45.0
units = "deg"
"""


def _dask():
    exe = shutil.which("dask")
    return [exe] if exe else [sys.executable, "-m", "distributed.cli.dask_scheduler"]


def test_build_on_a_real_dask_cluster_is_bit_identical(tmp_path):
    root = str(Path(__file__).resolve().parent.parent)  # the dask console scripts import wrenchtab from here too
    env = dict(os.environ, SOURCE_DATE_EPOCH="1765000000",
               PYTHONPATH=os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")])))
    spec = tmp_path / "tiny.toml"
    spec.write_text(SPEC)
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen([*_dask(), "scheduler", "--scheduler-file", str(sched_file), "--port", "0",
                                       "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        for _ in range(300):
            if sched_file.exists() and sched_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([*_dask(), "worker", address, "--nthreads", "1", "--no-dashboard",
                                           "--memory-limit", "0"], env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL))
        from distributed import Client
        with Client(address, timeout=60) as c:
            c.wait_for_workers(2, timeout=120)
            assert len(c.scheduler_info()["workers"]) == 2
        cmd = [sys.executable, "-m", "wrenchtab.cli.main", "build", "--spec", str(spec), "-q"]
        r = subprocess.run(cmd + ["--out", str(tmp_path / "cluster.h5"), "--backend", "dask", "--scheduler", address,
                                  "--chunk-size", "16"], env=env, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        r = subprocess.run(cmd + ["--out", str(tmp_path / "local.h5")], env=env, capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0, r.stderr
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    a = Path(tmp_path / "cluster.h5").read_bytes()
    b = Path(tmp_path / "local.h5").read_bytes()
    assert len(a) > 10000 and a == b


class _FakeClient:
    def __init__(self, scheduler="0.1.0", workers=("0.1.0", "0.1.0"), missing=False):
        self.s, self.w, self.missing = scheduler, workers, missing

    def wait_for_workers(self, n, timeout):
        if not self.w:
            raise TimeoutError

    def run_on_scheduler(self, f, arg):
        if self.missing:
            raise ModuleNotFoundError("No module named 'wrenchtab'")
        return self.s

    def run(self, f, arg):
        return {f"tcp://w{i}": v for i, v in enumerate(self.w)}


def test_a_cluster_that_cannot_run_wrenchtab_is_refused_by_name():
    from wrenchtab import __version__
    from wrenchtab.tables.builder import TableError, _check_cluster
    _check_cluster(_FakeClient(__version__, (__version__,) * 2), "tcp://x")
    with pytest.raises(TableError, match="cannot import wrenchtab"):
        _check_cluster(_FakeClient(missing=True), "tcp://x")
    with pytest.raises(TableError, match="worker tcp://w1: 0.0.9"):
        _check_cluster(_FakeClient(__version__, (__version__, "0.0.9")), "tcp://x")
    with pytest.raises(TableError, match="no Dask worker"):
        _check_cluster(_FakeClient(workers=()), "tcp://x", wait_s=0.1)

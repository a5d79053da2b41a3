"""A/B of the exported C decoupler between two checkouts of wrenchtab, run alternately.

    python -m benchmarks.ab_c OLD_DIR NEW_DIR [--table tables/halbach.h5 ...] [--rounds 5]

For each table, each checkout exports it with its own exporter (its own binary format) and its
own C sources, compiled with gcc -std=c99 -O3 (no -march) into its own ``wt_check``; the poses are
the same for both (the 1 kHz trajectory, the thesis-like motion for a coil table, and random
poses, from NEW's ``bench_decouple``). Each round runs OLD then NEW on every pose set (a fresh
process each), so a drifting host load hits both alike; printed: the median over the rounds of
each round's median and p99 (us), and the ratio NEW / OLD of the medians.
"""
import argparse
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile

import numpy as np


_EXPORT = r"""
import sys
from wrenchtab.export.c_export import compile_check_tool, export_c
from wrenchtab.runtime.table import load
t = load(sys.argv[1])
export_c(t.path, sys.argv[2], table=t, force=True)
print(compile_check_tool(sys.argv[2], flags=("-std=c99", "-O3", "-Wall", "-Wextra", "-Werror")))
"""

_POSES = r"""
import sys
import numpy as np
from benchmarks.bench_decouple import random_poses, thesis_trajectory, trajectory
from wrenchtab.runtime.table import load
t = load(sys.argv[1])
n = int(sys.argv[3])
motion = (thesis_trajectory if t.kind == "coil" else trajectory)(t, n)
rand = random_poses(t, n // 4, np.random.default_rng(7))
np.ascontiguousarray(motion, dtype="<f8").tofile(sys.argv[2] + "/motion.f64")
np.ascontiguousarray(rand, dtype="<f8").tofile(sys.argv[2] + "/random.f64")
"""


def _py(checkout, code, *args):
    env = dict(os.environ, PYTHONPATH=str(checkout))
    r = subprocess.run([sys.executable, "-c", code, *map(str, args)], cwd=checkout, env=env, capture_output=True,
                       text=True, check=True)
    return r.stdout.strip()


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.ab_c", description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--table", action="append", default=None, help="table file(s), relative to NEW or absolute")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--poses", type=int, default=20000, help="trajectory length (random: a quarter)")
    a = ap.parse_args(argv)
    tables = a.table or ["tables/halbach.h5", "tables/four_disc.h5"]
    with tempfile.TemporaryDirectory(prefix="wrenchtab-abc-") as tmp:
        for tab in tables:
            path = (a.new / tab).resolve() if not os.path.isabs(tab) else Path(tab)
            work = Path(tmp) / path.stem
            work.mkdir()
            _py(a.new.resolve(), _POSES, path, work, a.poses)
            exes = {}
            for label, checkout in (("old", a.old.resolve()), ("new", a.new.resolve())):
                exes[label] = (_py(checkout, _EXPORT, path, work / label), work / label / "wrenchtab_table.bin")
            res = {}
            for _ in range(a.rounds):
                for pset in ("motion", "random"):
                    for label, (exe, binary) in exes.items():
                        out = work / f"{label}_{pset}.ns"
                        subprocess.run([exe, "bench", str(binary), str(work / f"{pset}.f64"), str(out), "1"], check=True)
                        ns = np.fromfile(out, dtype="<f8") / 1e3
                        res.setdefault((pset, label), []).append((float(np.median(ns)), float(np.percentile(ns, 99))))
            print(f"{path.name}: median / p99 (us), median over {a.rounds} rounds")
            for pset in ("motion", "random"):
                m = {lb: statistics.median(v[0] for v in res[(pset, lb)]) for lb in ("old", "new")}
                p = {lb: statistics.median(v[1] for v in res[(pset, lb)]) for lb in ("old", "new")}
                print(f"  {pset:<7} old {m['old']:7.2f} / {p['old']:7.2f}   new {m['new']:7.2f} / {p['new']:7.2f}   "
                      f"new/old {m['new'] / m['old']:.3f} (p99 {p['new'] / p['old']:.3f})   rounds old "
                      f"{[round(v[0], 2) for v in res[(pset, 'old')]]} new {[round(v[0], 2) for v in res[(pset, 'new')]]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

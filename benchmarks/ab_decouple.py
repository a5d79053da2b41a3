"""A/B of the decouple latency between two checkouts of wrenchtab, run alternately.

    python -m benchmarks.ab_decouple OLD_DIR NEW_DIR [--table tables/four_disc.h5] [--rounds 3]

Each round times, in a fresh process per checkout (cwd = the checkout, so that its own
``wrenchtab`` is imported), ``Table.decouple(pose)`` and ``Table.decouple_into(buf, ibuf)`` per call
on the same 1 kHz trajectory (``bench_decouple.trajectory``; ``thesis_trajectory`` for a coil table) after a warm-up, and prints the
median and p99 of each; the rounds alternate OLD, NEW, OLD, NEW, ... so that a drifting host load
hits both alike. The ratio NEW / OLD of the medians over all rounds is the result.
"""
import argparse
import json
from pathlib import Path
import statistics
import subprocess
import sys


_CHILD = r"""
import json, sys, time
import numpy as np
import wrenchtab
from benchmarks.bench_decouple import thesis_trajectory, trajectory
tbl = wrenchtab.load(sys.argv[1])
poses = (thesis_trajectory if tbl.kind == "coil" else trajectory)(tbl, int(sys.argv[2]))
buf, ibuf = tbl.buffers()
clock = time.perf_counter_ns
def timed(fn, args):
    out = np.empty(len(args))
    for i, a in enumerate(args):
        t = clock(); fn(a); out[i] = clock() - t
    return out / 1e3
def into(p):
    buf[0:6] = p
    tbl.decouple_into(buf, ibuf)
rows = [p for p in poses]
for _ in range(2):
    timed(tbl.decouple, rows[:500]); timed(into, rows[:500])
a = timed(tbl.decouple, rows)
b = timed(into, rows)
print(json.dumps({"file": wrenchtab.__file__, "decouple": [float(np.median(a)), float(np.percentile(a, 99))],
                  "decouple_into": [float(np.median(b)), float(np.percentile(b, 99))]}))
"""


def run_one(checkout, table, n):
    r = subprocess.run([sys.executable, "-c", _CHILD, str(table), str(n)], cwd=checkout, capture_output=True,
                       text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.ab_decouple", description=__doc__.splitlines()[0])
    ap.add_argument("old")
    ap.add_argument("new")
    ap.add_argument("--table", default="tables/four_disc.h5", help="table path (relative to each checkout)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--poses", type=int, default=20000)
    args = ap.parse_args(argv)
    res = {"old": [], "new": []}
    for r in range(args.rounds):
        for which in ("old", "new"):
            d = Path(getattr(args, which))
            out = run_one(d, d / args.table, args.poses)
            res[which].append(out)
            print(f"round {r + 1} {which:3s}: decouple {out['decouple'][0]:.2f} / {out['decouple'][1]:.2f} us, "
                  f"decouple_into {out['decouple_into'][0]:.2f} / {out['decouple_into'][1]:.2f} us "
                  f"(median / p99; {out['file']})", flush=True)
    for key in ("decouple", "decouple_into"):
        o = statistics.median(x[key][0] for x in res["old"])
        n = statistics.median(x[key][0] for x in res["new"])
        print(f"{key}: median of round medians old {o:.2f} us, new {n:.2f} us, new / old = {n / o:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

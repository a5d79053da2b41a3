"""Table build: wall time, poses/s, 1 -> 2 job scaling and peak memory of whole builds.

Each build runs in its own process (`wrenchtab build`), which reports its own peak RSS and the
largest of its workers'. Baseline, side by side: the same build on one job and one thread.
"""
import json
from pathlib import Path
import subprocess
import sys
import tempfile

from wrenchtab.tables.spec import find_shipped_spec


_RUNNER = r"""
import json, resource, sys, time
from wrenchtab.tables.builder import build, resolve_spec
args = json.loads(sys.argv[1])
spec = resolve_spec(spec=args.pop("spec"))
t = time.perf_counter()
res = build(spec, **args)
res["wall"] = time.perf_counter() - t
res["rss_self_mb"] = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM")][0] / 1024
res["rss_worker_mb"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
print(json.dumps(res))
"""

QUICK_SPEC = """name = "bench_small"
mover = "four_disc"
stator = "proto64"
[axes.x]
start = 0.0
stop = 40.0
step = 10.0
units = "mm"
[axes.y]
start = 0.0
stop = 40.0
step = 10.0
units = "mm"
[axes.z]
start = 16.0
stop = 30.0
step = 14.0
units = "mm"
[axes.roll]
start = -10.0
stop = 10.0
step = 10.0
units = "deg"
[axes.pitch]
start = 0.0
stop = 0.0
step = 1.0
units = "deg"
[axes.yaw]
start = 0.0
stop = 90.0
step = 45.0
units = "deg"
"""


def _build(spec_path, out, **kw):
    args = dict(spec=str(spec_path), out=str(out), force=True, **kw)
    r = subprocess.run([sys.executable, "-c", _RUNNER, json.dumps(args)], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    return json.loads(r.stdout.strip().splitlines()[-1])


def run(quick=False):
    rows = []
    ratios = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if quick:
            p = tmp / "bench_small.toml"
            p.write_text(QUICK_SPEC)
            cases = [("bench_small", p, [dict(jobs=1, threads=1), dict(jobs=2, threads=1)])]
        else:
            cases = [("single_disc", find_shipped_spec("single_disc"),
                      [dict(jobs=1, threads=1), dict(jobs=2, threads=1), dict(jobs=1, threads=2)]),
                     ("four_disc", find_shipped_spec("four_disc"), [dict(jobs=2, threads=1)])]
        _build(cases[0][1], tmp / "warm.h5", jobs=1, threads=1)  # compile / fill the numba cache
        for name, path, configs in cases:
            base = None
            for cfg in configs:
                res = _build(path, tmp / f"{name}.h5", **cfg)
                base = base or res["wall"]
                label = f"{cfg['jobs']} job{'s' if cfg['jobs'] > 1 else ''} x {cfg['threads']} thread{'s' if cfg['threads'] > 1 else ''}"
                rows.append([name, label, f"{res['n_poses']:,}", f"{res['wall']:.1f} s",
                             f"{res['n_poses'] / res['wall']:,.0f}", f"{base / res['wall']:.2f}",
                             f"{res['rss_self_mb']:.0f} / {res['rss_worker_mb']:.0f} MB"])
                ratios[(name, cfg["jobs"], cfg["threads"])] = base / res["wall"]
    return {
        "section": "build",
        "title": "table build (`wrenchtab build`, whole runs including compile-cache load and file assembly)",
        "rows": rows,
        "header": ["table", "workers", "poses", "wall time", "poses/s", "speed-up vs 1 x 1",
                   "peak RSS main / largest worker"],
        "notes": "Chunk size 256 poses; the numba cache is warm (a first run on a new machine adds "
                 "~20 s of compilation). Peak RSS: the build process's own high-water mark (VmHWM) and "
                 "the largest worker's (ru_maxrss, which counts what a worker inherits at start).",
        "ratio": ratios,
    }

"""The memory floor of the C decoupler on a coil table: how long the table reads alone take.

The exported decoupler of ``tables/halbach.h5`` (36 slots, 64 corners per slot, float32) is
compiled twice from the same source: as shipped, and with a hook that records, for every call,
the offset of every corner it reads (6 values each). A driver then times, in one process and
interleaved rounds of one pass each over the poses: the full ``wt_decouple`` call, and a replay of exactly those reads with the
arithmetic of the corner sums (a weight times each value, added, as the decoupler does, into
eight sets of six accumulators, one per position corner of a chunk) and nothing else -- no activation, taps,
rotations, pseudoinverse or clearance test. The replay is the floor of any decoupler that reads
this table layout: an implementation can remove the other work but not these reads. A third pass
first prefetches every line a call reads, then replays: how much more overlap of the misses
could give.

Pose sets: the thesis-like motion of ``bench_decouple`` (500 mm/s ramps, a 75 deg/s yaw turn),
random poses over the floor, and one pose repeated (everything in the caches).
"""
from pathlib import Path
import shutil
import subprocess
import tempfile

import numpy as np

from wrenchtab.export.c_export import TABLE_FILE, export_c
from wrenchtab.runtime.table import load

from .bench_decouple import random_poses, thesis_trajectory
from .tables import tiny_coil_table


REPO = Path(__file__).resolve().parent.parent

HOOK = r"""
long long *wt_trace_at = 0; long wt_trace_n = 0, wt_trace_cap = 0; int wt_tracing = 0;
const char *wt_trace_base = 0;
static void wt_trace1(const void *v, int size)
{
    if (wt_tracing && wt_trace_n < wt_trace_cap)
        wt_trace_at[wt_trace_n++] = ((const char *)v - wt_trace_base) / size;
}
const void *wt_data_of(const wt_table *t) { return t->k64 != NULL ? (const void *)t->k64 : (const void *)t->k32; }
int wt_value_bytes(const wt_table *t) { return t->k64 != NULL ? 8 : 4; }
"""

DRIVER = r"""
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "wrenchtab.h"
extern long long *wt_trace_at; extern long wt_trace_n, wt_trace_cap; extern int wt_tracing;
extern const char *wt_trace_base;
const void *wt_data_of(const wt_table *t);
int wt_value_bytes(const wt_table *t);
static double now_ns(void) { struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts); return ts.tv_sec * 1e9 + ts.tv_nsec; }

#define REPLAY(T) static double replay_##T(const T *k, const long long *o, long n) { \
    double a[8][6] = {{0}}, r = 0; long q; int j, l; \
    for (q = 0; q < n; q++) { const T *v = k + o[q]; double *x = a[q & 7]; \
        for (l = 0; l < 6; l++) x[l] = x[l] + 0.125 * v[l]; } \
    for (j = 0; j < 8; j++) for (l = 0; l < 6; l++) r += a[j][l]; return r; }
REPLAY(float)
REPLAY(double)
#define PREFETCH(T) static void prefetch_##T(const T *k, const long long *o, long n) { \
    long q; for (q = 0; q < n; q++) __builtin_prefetch(k + o[q]); }
PREFETCH(float)
PREFETCH(double)

int main(int argc, char **argv)
{
    wt_table *t = NULL;
    FILE *f;
    long n, i, total = 0, bytes;
    double *poses, *out, sink = 0;
    int coils[64], vb, rounds = atoi(argv[4]), r;
    double K[6 * 64], Kp[6 * 64];
    long *start, *count;
    const char *data;
    if (wt_load(argv[1], &t) != 0)
        return 3;
    f = fopen(argv[2], "rb");
    fseek(f, 0, SEEK_END); n = ftell(f) / 48; fseek(f, 0, SEEK_SET);
    poses = malloc(n * 48);
    if (fread(poses, 48, n, f) != (size_t)n) return 4;
    fclose(f);
    data = (const char *)wt_data_of(t);
    vb = wt_value_bytes(t);
    wt_trace_base = data;
    wt_trace_cap = n * 64 * 64 + 1;
    wt_trace_at = malloc(wt_trace_cap * sizeof(long long));
    start = malloc(n * sizeof(long)); count = malloc(n * sizeof(long));
    for (i = 0; i < n; i++) {
        start[i] = wt_trace_n; wt_tracing = 1;
        wt_decouple(t, poses + 6 * i, coils, K, Kp);
        wt_tracing = 0; count[i] = wt_trace_n - start[i]; total += count[i];
    }
    out = malloc(3 * n * rounds * sizeof(double));
    for (r = 0; r < rounds; r++) { /* three passes over the poses, each from its own cache history */
        for (i = 0; i < n; i++) {
            double t0 = now_ns();
            wt_decouple(t, poses + 6 * i, coils, K, Kp);
            out[(r * n + i) * 3] = now_ns() - t0;
        }
        for (i = 0; i < n; i++) {
            double t0 = now_ns();
            sink += vb == 4 ? replay_float((const float *)data, wt_trace_at + start[i], count[i])
                            : replay_double((const double *)data, wt_trace_at + start[i], count[i]);
            out[(r * n + i) * 3 + 1] = now_ns() - t0;
        }
        for (i = 0; i < n; i++) {
            double t0 = now_ns();
            if (vb == 4) {
                prefetch_float((const float *)data, wt_trace_at + start[i], count[i]);
                sink += replay_float((const float *)data, wt_trace_at + start[i], count[i]);
            } else {
                prefetch_double((const double *)data, wt_trace_at + start[i], count[i]);
                sink += replay_double((const double *)data, wt_trace_at + start[i], count[i]);
            }
            out[(r * n + i) * 3 + 2] = now_ns() - t0;
        }
    }
    f = fopen(argv[3], "wb");
    fwrite(out, sizeof(double), 3 * n * rounds, f);
    fclose(f);
    fprintf(stderr, "reads per call %.1f (sink %g)\n", (double)total / n, sink);
    return 0;
}
"""


def _instrumented(src_dir):
    s = (Path(src_dir) / "wrenchtab.c").read_text()
    anchor, read = "#define CHUNK_SUM(NAME, T)", "const T *v = v0 + qb[p];"
    if anchor not in s or s.count(read) != 1:
        raise SystemExit("bench_c_floor: the chunk sums of wrenchtab.c are not where it expects them")
    s = s.replace(anchor, HOOK + anchor, 1).replace(read, read + " wt_trace1(v, (int)sizeof(T));", 1)
    (Path(src_dir) / "wrenchtab.c").write_text(s)


def run(quick=False):
    if shutil.which("gcc") is None:
        return {"title": "C decoupler memory floor", "header": ["-"], "rows": [["no gcc on this machine"]]}
    path = REPO / "tables" / "halbach.h5"
    if quick:
        tbl, what = tiny_coil_table(), "tiny coil table (--quick)"
    elif path.exists():
        tbl, what = load(path), "tables/halbach.h5"
    else:
        raise SystemExit(f"{path} is missing: build it first with `wrenchtab build --mover halbach`")
    n = 500 if quick else 5000
    rounds = 2 if quick else 5
    rng = np.random.default_rng(5)
    sets = {"thesis motion": thesis_trajectory(tbl, n), "random": random_poses(tbl, n, rng)}
    sets["one pose repeated"] = np.repeat(sets["thesis motion"][n // 2][None], n, axis=0)
    rows = []
    with tempfile.TemporaryDirectory(prefix="wrenchtab-floor-") as tmp:
        d = Path(tmp)
        export_c(tbl.path, d / "c", table=tbl)
        _instrumented(d / "c")
        (d / "floor.c").write_text(DRIVER)
        exe = d / "floor"
        subprocess.run(["gcc", "-std=c99", "-O3", "-D_POSIX_C_SOURCE=200112L", "-o", str(exe), str(d / "floor.c"),
                        str(d / "c" / "wrenchtab.c"), "-I", str(d / "c"), "-lm"], check=True)
        data_bytes = int(tbl.packed.coeffs.nbytes)
        for name, P in sets.items():
            pin, pout = d / "poses.f64", d / "ns.f64"
            np.ascontiguousarray(P, dtype="<f8").tofile(pin)
            r = subprocess.run([str(exe), str(d / "c" / TABLE_FILE), str(pin), str(pout), str(rounds), str(data_bytes)],
                               check=True, capture_output=True, text=True)
            reads = r.stderr.split("reads per call ")[1].split()[0]
            ns = np.fromfile(pout, dtype="<f8").reshape(rounds, len(P), 3) / 1e3
            full, rep, pre = ns[..., 0], ns[..., 1], ns[..., 2]
            med = lambda a: np.median(np.median(a, axis=1))  # noqa: E731  median of the rounds' medians
            p99 = lambda a: np.median(np.percentile(a, 99, axis=1))  # noqa: E731
            rows.append([name, reads, f"{med(full):.2f} / {p99(full):.2f}", f"{med(rep):.2f} / {p99(rep):.2f}",
                         f"{med(pre):.2f} / {p99(pre):.2f}",
                         f"{med(rep) / med(full):.2f}"])
    notes = (f"{what}: {tbl.n_coils} slots, {tbl.packed.layout.n_corners} corners per slot, "
             f"{tbl.packed.coeffs.dtype} ({tbl.packed.coeffs.nbytes / 2 ** 20:.0f} MiB of coefficients). "
             f"us per call, median / p99 (the median over {rounds} interleaved rounds of each round's median "
             "and p99); 'reads': corners of 6 values read per call. gcc -std=c99 -O3 (no -march), one process, "
             "each round three passes over the poses (full calls, replay, prefetch + replay), so each sees the cache history of its own pass; the loader asks for 2 MiB pages (madvise), as a controller on Linux would get.")
    return {"title": "C decoupler memory floor: the coil table's reads alone, against the full call",
            "header": ["poses", "reads per call", "wt_decouple (us)", "reads replayed (us)",
                       "all prefetched first, then replayed (us)", "replay / full"],
            "rows": rows, "notes": notes}

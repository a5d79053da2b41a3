"""The single-precision C decoupler (``-DWT_SINGLE``: float arithmetic, pose and outputs) against
the double build, on the same float32 export of a table.

Error: K and K+ of the single build against the double build's over valid random poses of the
table's whole range (``analysis.verify.sample_poses``), per pose the largest difference over
the matrix relative to the matrix's largest entry, median / p99 / max; statuses and coils must
agree. Latency: each build's ``wt_decouple`` on the same poses (the thesis-like motion for a coil
table, the 1 kHz trajectory for an array table, and random poses), gcc -std=c99 -O3 without
-march, interleaved rounds.
"""
from pathlib import Path
import shutil
import subprocess
import tempfile

import numpy as np

from wrenchtab.analysis.verify import sample_poses
from wrenchtab.export.c_export import TABLE_FILE, _CSRC, export_c, run_check_tool
from wrenchtab.runtime.table import load

from .bench_decouple import random_poses, thesis_trajectory, trajectory
from .tables import get_table


REPO = Path(__file__).resolve().parent.parent
FLAGS = ("-std=c99", "-O3", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-D_POSIX_C_SOURCE=199309L")


def _compile(export_dir, single, work):
    exe = Path(work) / ("wt_check_single" if single else "wt_check_double")
    subprocess.run(["gcc", *FLAGS, *(["-DWT_SINGLE"] if single else []), "-o", str(exe), str(_CSRC / "wt_check.c"),
                    str(Path(export_dir) / "wrenchtab.c"), "-I", str(export_dir), "-lm"], check=True,
                   capture_output=True, text=True)
    return exe


def _bench(exe, binary, poses, work):
    pin, pout = Path(work) / "poses.f64", Path(work) / "ns.f64"
    np.ascontiguousarray(poses, dtype="<f8").tofile(pin)
    subprocess.run([str(exe), "bench", str(binary), str(pin), str(pout), "1"], check=True)
    return np.fromfile(pout, dtype="<f8") / 1e3


def _rel(a, b):
    return np.abs(a - b).max(axis=(1, 2)) / np.abs(b).max(axis=(1, 2))


def compare(tbl, work, n_err=2000, n_time=5000, rounds=3, seed=0):
    """Export ``tbl`` as float32 into ``work``, build both precisions; the error and latency rows."""
    d = Path(work) / "c"
    export_c(tbl.path, d, dtype="float32", table=tbl, force=True)
    dbl, sgl = _compile(d, False, work), _compile(d, True, work)
    P = sample_poses(tbl, n_err, seed=seed)
    a = run_check_tool(dbl, d / TABLE_FILE, P)
    b = run_check_tool(sgl, d / TABLE_FILE, P)
    ok = (a["status"] == 0) & (b["status"] == 0)
    rows = [r for r in range(6)]
    err = {"poses": int(len(P)), "both_ok": int(ok.sum()),
           "status_mismatch": int((a["status"] != b["status"]).sum()),
           "coil_mismatch": int((a["coils"][ok] != b["coils"][ok]).any(axis=1).sum()),
           "K": _rel(b["K"][ok], a["K"][ok]), "K_pinv": _rel(b["K_pinv"][ok][:, :, rows], a["K_pinv"][ok][:, :, rows])}
    rng = np.random.default_rng(seed)
    sets = {"motion": thesis_trajectory(tbl, n_time) if tbl.kind == "coil" else trajectory(tbl, n_time),
            "random": random_poses(tbl, n_time, rng)}
    lat = {}
    for _ in range(rounds):
        for name, poses in sets.items():
            for label, exe in (("double", dbl), ("single", sgl)):
                ns = _bench(exe, d / TABLE_FILE, poses, work)
                lat.setdefault((name, label), []).append((np.median(ns), np.percentile(ns, 99)))
    return err, {k: (float(np.median([m for m, _ in v])), float(np.median([p for _, p in v]))) for k, v in lat.items()}


def run(quick=False):
    if shutil.which("gcc") is None:
        return {"title": "single-precision C decoupler", "header": ["-"], "rows": [["no gcc on this machine"]]}
    tables = [("four_disc",) + get_table("four_disc", quick)]
    hb = REPO / "tables" / "halbach.h5"
    if not quick and hb.exists():
        tables.append(("halbach", load(hb), "tables/halbach.h5"))
    rows, notes = [], []
    for name, tbl, what in tables:
        with tempfile.TemporaryDirectory(prefix="wrenchtab-single-") as work:
            err, lat = compare(tbl, work, n_err=300 if quick else 2000, n_time=1000 if quick else 5000,
                               rounds=2 if quick else 3)
        st = lambda e: f"{np.median(e):.1e} / {np.percentile(e, 99):.1e} / {e.max():.1e}"  # noqa: E731
        rows.append([name, f"{err['both_ok']} of {err['poses']}", str(err["status_mismatch"]), str(err["coil_mismatch"]),
                     st(err["K"]), st(err["K_pinv"]),
                     f"{lat[('motion', 'double')][0]:.2f} / {lat[('motion', 'single')][0]:.2f}",
                     f"{lat[('motion', 'double')][1]:.2f} / {lat[('motion', 'single')][1]:.2f}",
                     f"{lat[('random', 'double')][0]:.2f} / {lat[('random', 'single')][0]:.2f}",
                     f"{lat[('motion', 'single')][0] / lat[('motion', 'double')][0]:.2f}"])
        notes.append(f"{name}: {what}, exported as float32 ({tbl.n_coils} coils)")
    notes.append("Errors: single build against double build, relative to each matrix's largest entry, median / p99 / "
                 "max over the poses both serve; latency in us, double / single, the median over rounds of each "
                 "round's median (and p99). Both builds compile with -Wdouble-promotion -Werror: no double "
                 "arithmetic in the single build.")
    return {"title": "single-precision C decoupler (-DWT_SINGLE) against the double build, same float32 table",
            "header": ["table", "poses served", "status mismatches", "coil mismatches", "K rel. diff",
                       "K+ rel. diff", "motion median (us)", "motion p99 (us)", "random median (us)",
                       "single / double (motion median)"],
            "rows": rows, "notes": "\n".join(notes)}

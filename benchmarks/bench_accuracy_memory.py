"""Accuracy at equal memory: the K error of built tables against their memory, per scheme.

For each disc mover: the paper's grid (linear, tables/<mover>_paper.toml), *rebalanced linear* grids (the
planner restricted to linear axes) and *planned* grids (the planner with linear and cubic axes,
within the lookup-latency budget) at a few memory budgets. Every grid is built, and its K error
is measured as ``wrenchtab verify`` does (random valid poses over the whole workspace, the direct
model as reference), next to the planner's prediction and the lookup latency (``Table.decouple``
on a 1 kHz trajectory). The PNG chart (error against memory, log-log, one curve per scheme) is
written to docs/img/accuracy_memory.png.
"""
import json
from pathlib import Path
import tempfile
import time

import numpy as np

from wrenchtab.analysis import planner as PL
from wrenchtab.analysis.verify import evaluate
from wrenchtab.runtime.table import load
from wrenchtab.tables.builder import build
from wrenchtab.tables.spec import find_shipped_spec, load_spec, spec_from_dict

from .bench_decouple import _per_call, trajectory


REPO = Path(__file__).resolve().parent.parent
BUDGETS_MIB = {"four_disc": (20, 60, 163), "single_disc": (2, 6, 17)}
LATENCY_US = 16.0  # kernel p99 budget the planned grids respect


def _quick_template(mover):
    """A small template for --quick: the paper's ranges with coarse quadrature."""
    spec = load_spec(find_shipped_spec(mover))
    d = json.loads(spec.canonical())
    d["model"]["quadrature_order"] = [2, 2, 2]
    return spec_from_dict(d, "quick template")


def _measure_table(path, samples, seed):
    tbl = load(path)
    poses, m, _ = evaluate(tbl, samples=samples, seed=seed)
    traj = trajectory(tbl, 3000)
    ok = tbl.decouple_many(traj)["status"] == 0
    _per_call(tbl.decouple, traj[ok][:300])
    lat = _per_call(tbl.decouple, traj[ok])
    err = m["error"]
    return tbl, {"median": float(np.median(err)), "p95": float(np.percentile(err, 95)), "max": float(err.max()),
                 "hover_N": float(np.median(m["hover_force_error_N"])),
                 "lat_median": float(np.median(lat)), "lat_p99": float(np.percentile(lat, 99)),
                 "memory": int(tbl.packed.coefficients.nbytes)}


def run(quick=False):
    rows = []
    series = {}
    tmp = Path(tempfile.mkdtemp(prefix="wrenchtab-accmem-"))
    samples_plan = 40 if quick else 200
    samples_verify = 150 if quick else 2000
    for mover in ("four_disc", "single_disc"):
        template = _quick_template(mover) if quick else load_spec(find_shipped_spec(f"{mover}_paper"))
        t0 = time.perf_counter()
        m = PL.measure(template, samples=samples_plan, seed=3)
        t_measure = time.perf_counter() - t0
        max_corners, _ = PL.corner_limit(template, LATENCY_US)
        budgets = [b / 16 for b in BUDGETS_MIB[mover][:2]] if quick else BUDGETS_MIB[mover]
        entries = [("paper grid", template, None)]
        for scheme, orders in (("rebalanced linear", ("linear",)), ("planned linear + cubic", ("linear", "cubic"))):
            for b in budgets:
                cands = PL.search(m, memory_bytes=int(b * 2 ** 20), max_corners=max_corners, orders=orders)
                if cands:
                    c = cands[0]
                    spec = spec_from_dict(PL.spec_dict(template, c, f"{mover}_{len(entries)}"), "planned")
                    entries.append((scheme, spec, c))
        for scheme, spec, cand in entries:
            out = tmp / f"{spec.name}.h5"
            if scheme == "paper grid" and not quick and (REPO / "tables" / f"{mover}_paper.h5").exists():
                out = REPO / "tables" / f"{mover}_paper.h5"
            else:
                build(spec, out, jobs=1 if quick else 2)
            tbl, r = _measure_table(out, samples_verify, seed=4)
            series.setdefault((mover, scheme), []).append((r["memory"] / 2 ** 20, r["median"], r["p95"], r["max"]))
            pred = f"{cand.median:.2e} / {cand.max:.2e}" if cand is not None else "-"
            grid = " ".join(f"{a}[{len(v)}{'c' if o == 'cubic' else ''}]" for (a, v), o in
                            zip(tbl.axes.items(), tbl.interpolation))
            rows.append([mover, scheme, grid, str(tbl.packed.coeffs.dtype), f"{r['memory'] / 2 ** 20:.1f}",
                         f"{r['median']:.2e}", f"{r['p95']:.2e}", f"{r['max']:.2e}", pred, f"{r['hover_N']:.4f}",
                         f"{r['lat_median']:.2f} / {r['lat_p99']:.2f}"])
        rows.append([mover, f"(planner measurement {t_measure:.0f} s, {samples_plan} poses; corner limit "
                     f"{max_corners} for a {LATENCY_US:g} us kernel p99)", "", "", "", "", "", "", "", "", ""])
    chart = _chart(series, quick)
    return {
        "section": "accuracy-memory",
        "title": "accuracy at equal memory: K error of built tables against their memory",
        "rows": rows,
        "header": ["mover", "scheme", "grid (c = cubic)", "storage", "MiB", "K err median", "p95", "max",
                   "predicted median / max", "hover force err N (median)", "decouple us (median / p99)"],
        "notes": (f"K error: ||K_table - K_direct||_F / ||K_direct||_F over {samples_verify} random valid poses of "
                  "the whole workspace (as `wrenchtab verify`). Rebalanced linear: the planner restricted to "
                  "linear axes; planned: linear and cubic axes within the latency budget; both at the memory "
                  "budgets " + ", ".join(f"{m}: {BUDGETS_MIB[m]} MiB" for m in BUDGETS_MIB)
                  + (" (divided by 16 with --quick)" if quick else "") + f". Chart: {chart}"),
    }


def _chart(series, quick):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), dpi=110)
    for ax, mover in zip(axes, ("four_disc", "single_disc")):
        for (mv, scheme), pts in sorted(series.items()):
            if mv != mover:
                continue
            pts = sorted(pts)
            mem = [p[0] for p in pts]
            ax.plot(mem, [p[1] for p in pts], "o-", label=f"{scheme} (median)")
            ax.plot(mem, [p[3] for p in pts], "x:", color=ax.lines[-1].get_color(), label=f"{scheme} (max)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("table memory (MiB)")
        ax.set_ylabel("relative K error over the workspace")
        ax.set_title(mover, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    out = (Path(tempfile.mkdtemp()) if quick else REPO / "docs" / "img") / "accuracy_memory.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return str(out.relative_to(REPO)) if not quick else str(out)

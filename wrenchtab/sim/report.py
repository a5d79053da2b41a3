"""What a closed-loop run did: tracking errors, currents, saturation, loss; CSV log and PNG plots."""
import csv
import math
from pathlib import Path

import numpy as np

from .controller import AXES


_UNIT = ("m", "m", "m", "rad", "rad", "rad")
MAX_INTERVALS = 20


def _runs(mask):
    """[(first, last)] index pairs of the runs of True in ``mask``."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def summarize(res, settings, amplifier_limit, axes_on):
    """The run's summary dict (JSON-ready, SI): ``settings`` plus what the records show."""
    out = dict(settings)
    n = len(res.t)
    out["simulated_s"] = float(n / settings["control_rate_Hz"])
    err = res.error
    track = {}
    for k, a in enumerate(AXES):
        if not axes_on[k]:
            continue
        e = err[:, k]
        track[a] = {"rms": float(np.sqrt(np.mean(e * e))) if n else None,
                    "max": float(np.max(np.abs(e))) if n else None, "units": _UNIT[k]}
    out["tracking_error"] = track
    free = {}
    for k, a in enumerate(AXES):
        if not axes_on[k] and n:
            free[a] = {"range": [float(res.actual[:, k].min()), float(res.actual[:, k].max())], "units": _UNIT[k],
                       "note": "not controlled (the mover has no wrench row for it)"}
    out["free_axes"] = free
    cur = res.currents
    active = res.commands != 0
    if n and cur.size:
        peak = np.unravel_index(int(np.argmax(np.abs(cur))), cur.shape)
        n_active = np.maximum(active.sum(axis=1), 1)
        out["currents"] = {
            "peak_A": float(abs(cur[peak])), "peak_coil": int(res.coils[peak[1]]), "peak_time_s": float(res.t[peak[0]]),
            "rms_A": float(np.sqrt(np.mean((cur * cur).sum(axis=1) / n_active))),
            "max_coil_rms_A": float(np.sqrt(np.mean(cur * cur, axis=0)).max()),
            "amplifier_limit_A": amplifier_limit, "coils_used": res.coils.tolist(),
            "note": "rms_A: over time and the active coils of each cycle"}
    else:
        out["currents"] = {"peak_A": 0.0, "rms_A": 0.0, "amplifier_limit_A": amplifier_limit, "coils_used": []}
    sat = res.status != "ok"
    runs = _runs(sat)
    dt = 1.0 / settings["control_rate_Hz"]
    out["saturation"] = {
        "cycles": int(sat.sum()), "events": len(runs),
        "first_time_s": float(res.t[runs[0][0]]) if runs else None,
        "by_status": {s: int(np.sum(res.status == s)) for s in ("saturated", "clipped", "infeasible")},
        "intervals_s": [[float(res.t[a]), float(res.t[b] + dt)] for a, b in runs[:MAX_INTERVALS]],
        "note": "a cycle saturates when the allocation puts a coil at the controller's current limit "
                "('saturated': the wrench is still met; 'clipped'/'infeasible': it is not)"}
    out["table_edge"] = {"clamped_cycles": int(res.clamped.sum()), "first": settings.get("table_edge_first")}
    out.pop("table_edge_first", None)
    return out


def write_csv(res, path):
    """One row per control cycle: t, reference, actual, measured pose, error, wrench command,
    allocation status, clamp flag, then each used coil's current and command (SI in the names)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    names = [f"{a}_{u}" for a, u in zip(AXES, _UNIT)]
    header = (["t_s"] + [f"ref_{c}" for c in names] + [f"act_{c}" for c in names]
              + [f"meas_{c}" for c in names] + [f"err_{c}" for c in names]
              + ["Fx_N", "Fy_N", "Fz_N", "Tx_Nm", "Ty_Nm", "Tz_Nm", "status", "clamped"]
              + [f"i{c}_A" for c in res.coils] + [f"cmd{c}_A" for c in res.coils])
    err = res.error
    with open(p, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for k in range(len(res.t)):
            w.writerow([f"{res.t[k]:.6f}"] + [f"{v:.9g}" for v in res.reference[k]]
                       + [f"{v:.9g}" for v in res.actual[k]] + [f"{v:.9g}" for v in res.measured[k]]
                       + [f"{v:.9g}" for v in err[k]] + [f"{v:.9g}" for v in res.wrench[k]]
                       + [res.status[k], int(res.clamped[k])]
                       + [f"{v:.9g}" for v in res.currents[k]] + [f"{v:.9g}" for v in res.commands[k]])
    return str(p)


def write_plots(res, outdir):
    """Three PNGs in ``outdir``: <name>_tracking.png (reference vs actual per axis),
    <name>_errors.png (tracking errors) and <name>_currents.png (coil currents)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    s = res.summary
    name = s["experiment"]
    title = f"{name}: {s['mover']}, " + (f"table {Path(s['table']).name}" if s["decoupling"] == "table"
                                          else "exact decoupling") + f", {s['allocation']}"
    scale = np.array([1e3, 1e3, 1e3, 180 / math.pi, 180 / math.pi, 180 / math.pi])
    units = ("mm", "mm", "mm", "deg", "deg", "deg")
    lost = s["lost"]
    files = []
    for kind in ("tracking", "errors"):
        fig, axs = plt.subplots(6, 1, figsize=(9, 12), sharex=True)
        for k, ax in enumerate(axs):
            if kind == "tracking":
                ax.plot(res.t, res.reference[:, k] * scale[k], "k--", lw=1, label="reference")
                ax.plot(res.t, res.actual[:, k] * scale[k], "C0", lw=1, label="actual")
            else:
                ax.plot(res.t, res.error[:, k] * scale[k], "C3", lw=1)
            ax.set_ylabel(f"{AXES[k]} ({units[k]})" if kind == "tracking" else f"{AXES[k]} err ({units[k]})")
            if lost:
                ax.axvline(lost["time_s"], color="r", lw=1)
            ax.grid(alpha=0.3)
        axs[0].set_title(title + (f"\nlost at {lost['time_s']:.3f} s" if lost else ""))
        if kind == "tracking":
            axs[0].legend(loc="upper right", fontsize=8)
        axs[-1].set_xlabel("t (s)")
        fig.tight_layout()
        f = out / f"{name}_{kind}.png"
        fig.savefig(f, dpi=90)
        plt.close(fig)
        files.append(str(f))
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for j, c in enumerate(res.coils):
        ax.plot(res.t, res.currents[:, j], lw=0.8)
    lim = s["currents"]["amplifier_limit_A"]
    ax.axhline(lim, color="k", ls=":", lw=1)
    ax.axhline(-lim, color="k", ls=":", lw=1)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("coil current (A)")
    ax.set_title(title + f": {len(res.coils)} coils, peak {s['currents']['peak_A']:.2f} A")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    f = out / f"{name}_currents.png"
    fig.savefig(f, dpi=90)
    plt.close(fig)
    files.append(str(f))
    return files

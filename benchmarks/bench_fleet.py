"""Several Halbach movers on the MagFloor: reach, mover-mover force, the smallest clearance, and the
fleet decoupler's latency.

1. Reach: the direct model's columns of the coils just beyond the 406.4 mm activation square,
   relative to the strongest column inside, at a mover centred on a coil and between coils.
2. Mover-mover wrench (``wrenchtab.physics.interaction``) of two movers side by side in x at the
   thesis' 6.5 mm height against the edge clearance: edges aligned, and the second turned 90 deg.
3. The smallest clearance, two ways:
   - current: the two movers hover (m g each) and the coils must also cancel their attraction;
     ``Fleet.allocate(..., limit=10 A, method="optimal")`` says whether currents within the thesis'
     10 A amplifiers exist (the clearance where they stop existing);
   - stability: the attraction's stiffness k = |dF/dgap| acts on the movers' relative motion as a
     negative stiffness 2 k; the linear model (``wrenchtab.sim.linear``, thesis gains, 7 ms delay,
     the sheet's damping) with S_xx + 2 k is stable up to a critical k (bisection on the growth of
     its step response), which gives the clearance (the coils do not feed the attraction forward).
4. ``Fleet.decouple_into`` latency for 1, 2 and 4 movers (the first two sharing coils), and 4 with
   the interaction table's feed-forward, medians of interleaved rounds, against one mover's
   ``Table.decouple(pose, out=d)`` in the same run.
5. The interaction table (tables/halbach_interaction.h5, ``wrenchtab build-interaction``) against
   the exact wrench at random relative poses.
"""
import math
from pathlib import Path
import sys
import time

import numpy as np

from wrenchtab.physics.interaction import interaction_wrench
from wrenchtab.physics.mover import STANDARD_GRAVITY
from wrenchtab.physics.presets import get_mover, get_stator
from wrenchtab.physics.wrench_model import wrench_matrix

REPO = Path(__file__).resolve().parent.parent
IMG = REPO / "docs" / "img" / "fleet_clearance.png"
Z = 0.0127 + 0.0065
GAPS = (0.005, 0.010, 0.015, 0.020, 0.025, 0.030, 0.035, 0.040, 0.050, 0.060, 0.075, 0.100, 0.150)
LIMIT = 10.0   # A, the thesis' amplifiers


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


def reach_rows():
    mv, st = get_mover("halbach"), get_stator("magfloor")
    c = st.coil_centers()
    rows = []
    for label, pose in (("mover centred on a coil", [0.0381, 0.0381, Z, 0, 0, 0]),
                        ("mover between coils", [0.0, 0.0, Z, 0, 0, 0])):
        d = np.max(np.abs(c[:, :2] - pose[:2]), axis=1)
        coils = np.flatnonzero(d < 0.32)     # the field maps reach 0.37 m
        K = wrench_matrix(mv, st, pose, coils=coils)
        f, t = np.linalg.norm(K[:3], axis=0), np.linalg.norm(K[3:], axis=0)
        inside = d[coils] <= 0.2032
        for ring in sorted(set(np.round(d[coils][~inside], 4).tolist())):
            m = np.isclose(d[coils], ring)
            rows.append([label, f"{ring * 1e3:.1f}", f"{100 * f[m].max() / f[inside].max():.2f} %",
                         f"{100 * t[m].max() / t[inside].max():.2f} %", str(int(m.sum()))])
    return rows


def attraction(mv, gap, turn):
    x0, x1, _, _ = mv.xy_bounds()
    return interaction_wrench(mv, [0, 0, Z, 0, 0, 0], mv, [x1 - x0 + gap, 0, Z, 0, 0, turn])


def current_limited(table, mv, gaps, force):
    """Per gap: (the optimal allocation's status, its peak current A, the min-norm peak A)."""
    from wrenchtab import Fleet
    fleet = Fleet([table, table], clearance=0.0)
    x0, x1, _, _ = mv.xy_bounds()
    out = []
    for g, F in zip(gaps, force):
        half = 0.5 * (x1 - x0 + g)
        poses = np.array([[0.0381 - half, 0.0381, Z, 0, 0, 0], [0.0381 + half, 0.0381, Z, 0, 0, 0]])
        d = fleet.decouple(poses)
        w = np.zeros((2, 6))
        w[:, 2] = mv.mass * STANDARD_GRAVITY
        w[0, 0], w[1, 0] = F, -F         # cancel the attraction: mover 1 is pulled by -F (toward 0)
        free = d.currents(w)
        cur, allocs = d.allocate(w, LIMIT, "optimal")
        out.append((allocs[0].status if len(d.groups) == 1 else "/".join(a.status for a in allocs),
                    float(np.abs(cur).max()), float(np.abs(free).max()), len(d.groups) == 1))
    return out


def critical_stiffness(table):
    """The relative-mode negative stiffness (N/m) at which the thesis' x loop loses stability."""
    from wrenchtab.sim import Amplifier
    from wrenchtab.sim.controller import derivative_time_constant_for, resolve_gains
    from wrenchtab.sim.experiments import MAGFLOOR_SHEET, THESIS_DELAY
    from wrenchtab.sim.linear import closed_loop_step, linearize
    lin = linearize("halbach", [0, 0, Z, 0, 0, 0], table=table, amplifier=Amplifier(LIMIT), delay=THESIS_DELAY,
                    damping=MAGFLOOR_SHEET.damping)
    g = resolve_gains("thesis", table.mover, table.stator)
    T_d = derivative_time_constant_for(table.stator)
    step = np.array([1e-4, 0, 0, 0, 0, 0])

    def stable(k):
        S = lin.stiffness.copy()
        S[0, 0] += k
        t, y = closed_loop_step(lin.replace(stiffness=S), g, step, duration=3.0, derivative_time_constant=T_d)
        tail = np.abs(y[t > 2.5, 0] - step[0]).max()
        return tail < 0.5 * step[0] and np.all(np.isfinite(y))
    lo, hi = 0.0, 2e5
    if not stable(lo):
        return 0.0
    for _ in range(24):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


INTERACTION = REPO / "tables" / "halbach_interaction.h5"
FLEET_TABLE = REPO / "tables" / "halbach_fleet.h5"     # halbach.h5 widened to a 288 mm reach (docs/fleet.md, Reach)


def fleet_table():
    """The coil table the fleet flies with: tables/halbach_fleet.h5 when built, else tables/halbach.h5."""
    return FLEET_TABLE if FLEET_TABLE.exists() else REPO / "tables" / "halbach.h5"


def interaction_table_rows(path, n=40, seed=4):
    """The interaction table against the exact face-charge integral (order 6) at random relative
    poses of two Halbach movers: level at one height, and with heights 1 mm and tilts 1 deg apart."""
    from wrenchtab.runtime.interaction import InteractionTable
    from wrenchtab.tables.interaction import centre_distance
    it = InteractionTable.load(path)
    mv = it.source
    rng = np.random.default_rng(seed)
    rows = []
    for label, off in (("level, one height", False), ("heights +-1 mm, roll/pitch +-1 deg", True)):
        rel, ab, big = [], [], []
        for _ in range(n):
            c, th, psi, ys = rng.uniform(0.01, 0.15), *rng.uniform(-math.pi, math.pi, 3)
            r = centre_distance(mv, mv, c, th - ys, psi)
            sp = np.array([0.0, 0.0, Z, 0.0, 0.0, ys])
            tp = np.array([r * math.cos(th), r * math.sin(th), Z, 0.0, 0.0, ys + psi])
            if off:
                sp[2:5] += [rng.uniform(-5e-4, 5e-4), *rng.uniform(-0.5, 0.5, 2) * math.pi / 180]
                tp[2:5] += [rng.uniform(-5e-4, 5e-4), *rng.uniform(-0.5, 0.5, 2) * math.pi / 180]
            ref = interaction_wrench(mv, sp, mv, tp, order=6)
            e = np.abs(it.wrench(sp, tp) - ref)
            rel.append(e[:3].max() / np.abs(ref[:3]).max())
            ab.append(e[:3].max())
            big.append(np.abs(ref[:3]).max())
        rows.append([label, str(n), f"{np.median(rel):.2e}", f"{np.percentile(rel, 95):.2e}", f"{max(rel):.2e}",
                     f"{np.median(ab):.3f}", f"{max(ab):.3f}", f"{np.median(big):.1f}"])
    return rows


def pass_poses(dx, clearance):
    """(2, 6) fleet-pass's two movers level at Z, the second ``dx`` m ahead of the first in x, their
    lines ``clearance`` m apart edge to edge about the midline MID."""
    from wrenchtab.sim.fleet import HALBACH_SIDE, MID
    dy = 0.5 * (HALBACH_SIDE + clearance)
    return np.array([[-dx / 2, MID + dy, Z, 0.0, 0.0, 0.0], [dx / 2, MID - dy, Z, 0.0, 0.0, 0.0]])


def pass_profile_rows(path, clearance=0.05, offsets=np.linspace(-0.6, 0.6, 13)):
    """The interaction table against the exact wrench (order 4, the plant's) along fleet-pass: the
    second mover ``offsets`` (m) ahead of the first in x, the lines ``clearance`` apart; the wrench
    on the second mover (Fx, Fy N; Tz N m)."""
    from wrenchtab.runtime.interaction import InteractionTable
    it = InteractionTable.load(path)
    mv = it.source
    rows = []
    for dx in offsets:
        a, b = pass_poses(dx, clearance)
        ex = interaction_wrench(mv, a, mv, b, order=4)
        tb = it.wrench(a, b)
        rows.append([f"{dx * 1e3:.0f}"] + [f"{v:.3f}" for v in (ex[0], tb[0], ex[1], tb[1])]
                    + [f"{v:.4f}" for v in (ex[5], tb[5])])
    return rows


PASS_ERROR_HEADER = ["table", "relative positions", "max error Fx N", "max error Fy N", "max error Tz N m",
                     "rms error Fy N", "rms error Tz N m"]


def pass_error_rows(paths, clearance=0.05, span=0.45, step=0.002):
    """Interaction tables against the exact wrench (order 4, the plant's) along fleet-pass at
    ``step`` m of relative x over +-``span`` m (the lines ``clearance`` m apart, edges parallel): the
    largest and rms errors of the wrench on the second mover, one row per table in ``paths``."""
    from wrenchtab.runtime.interaction import InteractionTable
    its = [InteractionTable.load(p) for p in paths]
    mv = its[0].source
    offsets = np.linspace(-span, span, int(round(2 * span / step)) + 1)
    err = np.zeros((len(its), len(offsets), 6))
    for k, dx in enumerate(offsets):
        a, b = pass_poses(dx, clearance)
        ex = interaction_wrench(mv, a, mv, b, order=4)
        for j, it in enumerate(its):
            err[j, k] = it.wrench(a, b) - ex
    rows = []
    for p, e in zip(paths, err):
        big, rms = np.abs(e).max(axis=0), np.sqrt((e ** 2).mean(axis=0))
        rows.append([str(Path(p).name), str(len(offsets)), f"{big[0]:.4f}", f"{big[1]:.4f}", f"{big[5]:.5f}",
                     f"{rms[1]:.4f}", f"{rms[5]:.5f}"])
    return rows


def allocation_cost_rows(table, clearances=(0.05, 0.04, 0.03, 0.02), offsets=(0.0, 0.2), lateral=10.0):
    """What the two naive allocations miss, open loop: two level movers side by side (``clearances``
    m edge to edge, the midline on a coil row as in fleet-pass; the second ``offsets`` m along x),
    each asking for its weight and ``lateral`` N away from the other; the currents of each allocation
    (no limit) pushed through the joint system's K (each mover's wrench of every coil within its
    table's reach): the largest force (N) and torque (N m) error on either mover and the largest
    current (A)."""
    from wrenchtab import Fleet
    from wrenchtab.sim.fleet import HALBACH_SIDE, MID, naive_allocation
    fleet = Fleet([table, table], clearance=0.0)
    centers = table.stator.coil_centers()
    rows_c = table.controlled_rows
    mg = table.mover.mass * STANDARD_GRAVITY
    out = []
    for c in clearances:
        for dx in offsets:
            d = 0.5 * (HALBACH_SIDE + c)
            P = np.array([[-dx / 2, MID + d, Z, 0, 0, 0], [dx / 2, MID - d, Z, 0, 0, 0]])
            w = np.array([[0, lateral, mg, 0, 0, 0], [0, -lateral, mg, 0, 0, 0]], dtype=float)
            fd = fleet.decouple(P)
            own = [table.decouple(p) for p in P]
            shared = len(set(own[0].coils.tolist()) & set(own[1].coils.tolist()) - {-1})
            row = [f"{c * 1e3:g}", f"{dx * 1e3:g}", f"{shared}"]
            for a in ("joint", "separate", "exclusive"):
                i = np.zeros(table.stator.n_coils)
                if a == "joint":
                    i[fd.coils] = fd.currents(w, interaction=False)
                else:
                    naive_allocation(a, own, centers, P, w, rows_c, 1e6, "pinv", i)
                got = (fd.K @ i[fd.coils]).reshape(2, 6)
                e = got - w
                row += [f"{np.abs(e[:, :3]).max():.3f}", f"{np.abs(e[:, 3:]).max():.4f}", f"{np.abs(i).max():.2f}"]
            out.append(row)
    return out


FEEDFORWARD_MISS_HEADER = ["K taken mm behind", "poses", "max Tz asked N m", "max Tz missed N m",
                           "max Tx, Ty missed N m", "max force missed N"]


def feedforward_miss_rows(table, interaction, lates=(0.0, 0.0021), offsets=np.arange(-0.4, 0.4001, 0.005),
                          clearance=0.05):
    """Open loop along fleet-pass (the second mover ``offsets`` m ahead in x, ``clearance`` m apart):
    the joint currents for each mover's weight with the interaction table's wrench at the true poses fed
    forward, the movers decoupled at poses ``late`` m behind on their lines (mover 0 travels +x, mover
    1 -x; 2.1 mm: the camera's 7 ms at 300 mm/s), and what the plant's model (the field maps of every
    coil within ``PLANT_REACH`` of the first mover, in its frame) makes of them on the first mover at
    its true pose, against what was asked. One row per ``late``: the largest misses over ``offsets``."""
    from wrenchtab import Fleet
    from wrenchtab.physics.wrench_model import WrenchModel
    from wrenchtab.sim.fleet import PLANT_REACH, coils_within
    fl = Fleet([table, table], clearance=0.005, interaction=interaction)
    wm = WrenchModel(table.mover, table.stator, progress=False)
    centers = table.stator.coil_centers()
    mg = table.mover.mass * STANDARD_GRAVITY
    w = np.array([[0, 0, mg, 0, 0, 0]] * 2, dtype=float)
    rows = []
    for late in lates:
        miss = []
        for dx in offsets:
            P = pass_poses(dx, clearance)
            ff = fl.interaction(P, model="table")
            d = fl.decouple(P + np.array([[-late, 0, 0, 0, 0, 0], [late, 0, 0, 0, 0, 0]]))
            i = np.zeros(table.stator.n_coils)
            i[d.coils] = d.currents(w, interaction=ff)
            asked = (w - ff)[0]
            near = np.flatnonzero(coils_within(centers, P[0], PLANT_REACH))
            near = near[i[near] != 0]
            got = wm.wrench_matrix(P[0], coils=near) @ i[near]
            miss.append(np.concatenate([[abs(asked[5])], np.abs(got - asked)]))
        m = np.max(miss, axis=0)
        rows.append([f"{late * 1e3:.1f}", str(len(offsets)), f"{m[0]:.3f}", f"{m[6]:.4f}", f"{max(m[4], m[5]):.4f}",
                     f"{m[1:4].max():.3f}"])
    return rows


ALLOCATION_COST_HEADER = ["clearance mm", "offset in x mm", "shared coils"] + [
    f"{a}: {q}" for a in ("joint", "separate", "exclusive") for q in ("max force error N", "max torque error N m",
                                                                       "peak A")]


def latency_rows(table, rounds, interaction=None):
    from wrenchtab import Fleet
    x0, x1, _, _ = table.mover.xy_bounds()
    half = 0.5 * (x1 - x0 + 0.03)
    pair = [[0.0381 - half, 0.0381, Z, 0, 0, 0.01], [0.0381 + half, 0.0381, Z, 0, 0, -0.01]]
    far = [[-0.75, -0.5, Z, 0, 0, 0.3], [0.75, 0.5, Z, 0, 0, -0.2]]
    cases = {"Fleet.decouple_into, 1 mover": [pair[0]], "... 2 movers sharing coils": pair,
             "... 4 movers (2 sharing, 2 apart)": pair + far}
    fleets = {k: Fleet([table] * len(v), clearance=0.0) for k, v in cases.items()}
    if interaction is not None:     # the same 4 movers with the interaction table's feed-forward
        k = "... 4 movers, with the interaction table"
        cases[k] = pair + far
        fleets[k] = Fleet([table] * 4, clearance=0.02, interaction=interaction)
    poses = {k: np.array(v) for k, v in cases.items()}
    one = np.array(pair[0])
    base_name = "Table.decouple(pose, out=d), one mover"
    times = {k: [] for k in [base_name] + list(cases)}
    for k in cases:
        fleets[k].decouple_into(poses[k])
    d = table.decouple(one)
    for _ in range(rounds):   # interleaved: every case once per round
        t0 = time.perf_counter()
        for _ in range(20):
            table.decouple(one, out=d)
        times[base_name].append((time.perf_counter() - t0) / 20)
        for k in cases:
            f, p = fleets[k], poses[k]
            t0 = time.perf_counter()
            for _ in range(20):
                f.decouple_into(p)
            times[k].append((time.perf_counter() - t0) / 20)
    base = np.median(times[base_name])
    return [[k, f"{np.median(v) * 1e6:.1f}", f"{np.median(v) / base:.2f}"] for k, v in times.items()]


def _plot(gaps, f0, f90, g_current, g_stable):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    gm = np.asarray(gaps) * 1e3
    ax.semilogy(gm, np.abs(f0), "o-", label="edges aligned: attraction")
    ax.semilogy(gm, np.abs(f90), "s--", label="second mover turned 90 deg: repulsion")
    ax.axhline(6.6 * STANDARD_GRAVITY, color="grey", lw=0.8, ls=":", label="the mover's weight")
    if g_current is not None:
        ax.axvline(g_current * 1e3, color="C3", lw=1, label=f"current limit (10 A): {g_current * 1e3:.0f} mm")
    if g_stable is not None:
        ax.axvline(g_stable * 1e3, color="C2", lw=1, label=f"lateral stability: {g_stable * 1e3:.0f} mm")
    ax.set_xlabel("edge clearance between the magnet arrays (mm)")
    ax.set_ylabel("|Fx| between the movers (N)")
    ax.set_title("Two Halbach movers side by side at 6.5 mm (MagFloor)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    IMG.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(IMG, dpi=110)
    plt.close(fig)


def _crossing(gaps, values, threshold):
    """Smallest gap above which ``values`` (decreasing with gap) stay below ``threshold``, by
    log-linear interpolation between the bracketing gaps."""
    v = np.asarray(values, dtype=float)
    above = np.flatnonzero(v > threshold)
    if not above.size:
        return gaps[0]
    i = above[-1]
    if i + 1 >= len(gaps):
        return None
    a, b = math.log(v[i]), math.log(v[i + 1])
    return gaps[i] + (gaps[i + 1] - gaps[i]) * (a - math.log(threshold)) / (a - b)


def run(quick=False):
    from .common import table as md
    mv = get_mover("halbach")
    hb = REPO / "tables" / "halbach.h5"
    gaps = GAPS[::4] if quick else GAPS
    _log("fleet: mover-mover wrench ...")
    w0 = np.array([attraction(mv, g, 0.0) for g in gaps])
    w90 = np.array([attraction(mv, g, math.pi / 2) for g in gaps])
    f0 = -w0[:, 0]          # > 0: the second mover is pulled toward the first
    eps = 5e-4
    k0 = np.array([(attraction(mv, g - eps, 0.0)[0] - attraction(mv, g + eps, 0.0)[0]) / (2 * eps) for g in gaps])
    k0 = -k0                # |dF/dgap| of the attraction (N/m)
    rows = [[f"{g * 1e3:g}", f"{f:.2f}", f"{-w[0]:.2f}", f"{k:.0f}", f"{t[4]:.3f}"]
            for g, f, w, k, t in zip(gaps, f0, w90, k0, w0)]
    notes = ""
    g_cur = g_stab = None
    if not quick and hb.exists():
        from wrenchtab.runtime.table import load
        table = load(hb)
        _log("fleet: current limit ...")
        cur = current_limited(table, mv, gaps, f0)
        for r, (status, peak, free, joint) in zip(rows, cur):
            r += [status + ("" if joint else " (apart)"), f"{peak:.2f}", f"{free:.2f}"]
        met = [all(part in ("ok", "saturated") for part in c[0].split("/")) for c in cur]
        bad = [g for g, m in zip(gaps, met) if not m]
        g_cur = max(bad) if bad else None
        _log("fleet: critical stiffness ...")
        k_crit = critical_stiffness(table)
        g_stab = _crossing(list(gaps), 2 * k0, k_crit)
        _log("fleet: latency ...")
        lat = latency_rows(table, 31, INTERACTION if INTERACTION.exists() else None)
        notes += (f"Smallest clearance: no currents within 10 A hold both movers at and below {g_cur * 1e3:g} mm "
                  "of clearance" if g_cur is not None else "Within 10 A at every clearance listed")
        notes += (f"; the relative lateral mode loses stability when 2 |dF/dgap| exceeds {k_crit:.0f} N/m (the thesis' "
                  f"x loop, kp = 9000 N/m, 7 ms), i.e. below {g_stab * 1e3:.1f} mm of clearance (log-linear between "
                  "the listed gaps). "
                  if g_stab is not None else "; no stability limit found. ")
        _log("fleet: what the naive allocations miss ...")
        notes += ("\n\nWhat the allocations miss, open loop (two level movers side by side, each asking for its "
                  "weight and 10 N away from the other; the currents, unlimited, through the joint system's K):\n\n"
                  + md(allocation_cost_rows(table), ALLOCATION_COST_HEADER))
        if INTERACTION.exists():
            _log("fleet: the fed-forward wrench through a late K ...")
            notes += ("\n\nThe fed-forward wrench through K taken at the true poses and at poses 7 ms late (open "
                      "loop along fleet-pass at 5 mm steps of relative x, each mover asking for its weight; the "
                      f"wrench of {INTERACTION.relative_to(REPO)} fed forward):\n\n"
                      + md(feedforward_miss_rows(table, INTERACTION), FEEDFORWARD_MISS_HEADER))
        notes += "\n\nReach (coils beyond the activation square, direct model):\n\n" + md(
            reach_rows(), ["pose", "coil ring (max |x|, |y| from the mover, mm)", "max |F| / strongest inside",
                           "max |T| / strongest inside", "coils"])
        notes += ("\n\nLatency (tables/halbach.h5; medians of 31 interleaved rounds of 20 calls, us; the fleet's "
                  "allocation-free path, one table for every mover):\n\n" + md(lat, ["case", "median us", "/ one mover"]))
        if INTERACTION.exists():
            _log("fleet: interaction table against the exact wrench ...")
            notes += ("\n\nInteraction table (`wrenchtab build-interaction --mover halbach --out "
                      f"{INTERACTION.relative_to(REPO)}`, its defaults) against the exact wrench, random relative "
                      "poses at 10-150 mm clearance, any bearing and relative yaw; force error relative to the pair's "
                      "largest force component, and in N:\n\n" + md(
                          interaction_table_rows(INTERACTION),
                          ["poses", "pairs", "median rel", "95th pct rel", "max rel", "median N", "max N",
                           "median largest |F| N"]))
            notes += ("\n\nAlong fleet-pass (50 mm apart, edges parallel; the exact wrench at 2 mm steps of "
                      "relative x):\n\n" + md(pass_error_rows([INTERACTION]), PASS_ERROR_HEADER))
        _plot(gaps, f0, -w90[:, 0], g_cur, g_stab)
        notes += f"\n\nPlot: `{IMG.relative_to(REPO)}`."
    header = ["clearance mm", "Fx aligned N (attraction > 0)", "Fx turned 90 deg N", "|dF/dgap| aligned N/m",
              "Ty aligned N m"]
    if len(rows[0]) > len(header):
        header += ["10 A allocation (optimal)", "its peak A", "min-norm peak A"]
    return {"title": "fleet: two Halbach movers side by side -- force, clearance limit, reach, latency",
            "header": header, "rows": rows, "notes": notes}


def _alone(traj, table):
    """The same mover flying the same trajectory alone (thesis plant and the fleet's controller: its
    decoupling at the poses predicted over the camera delay)."""
    from wrenchtab.sim import simulate
    from wrenchtab.sim.experiments import THESIS_DAMPING, THESIS_DELAY
    from wrenchtab.sim.plant import Amplifier
    r = simulate(trajectory=traj, mover="halbach", table=str(table), gains="thesis", delay=THESIS_DELAY,
                 noise="magfloor-cameras", damping=THESIS_DAMPING, amplifier=Amplifier(10.0), current_limit=9.0,
                 decouple_at="predicted", progress=False)
    e = r.summary["tracking_error"]
    return r, max(e["x"]["max"], e["y"]["max"]), e["z"]["max"], e["yaw"]["max"]


ROWS_KEPT = REPO / "out" / "fleet-loop"     # finished rows per commit: an interrupted run resumes


def _kept_rows():
    """(path, {(experiment, allocation, setup): row}) of the rows this commit has flown (a clean tree
    only: with uncommitted edits nothing is kept)."""
    import json
    from .common import commit
    c = commit()
    if c == "unknown" or c.endswith("+changes"):
        return None, {}
    path = ROWS_KEPT / f"{c}.jsonl"
    rows = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                rows[tuple(r["key"])] = r["row"]
    return path, rows


def loop_rows(experiments=("fleet-pass", "fleet-swap", "fleet-four"), allocations=("joint", "separate", "exclusive"),
              interaction=None):
    """The closed-loop table: each experiment under each allocation, and its first mover alone. Each
    finished row is kept under ``ROWS_KEPT`` for the commit (each run takes tens of minutes here), and
    a row the commit has already flown is taken from there."""
    from wrenchtab.sim.fleet import FLEET_EXPERIMENTS, simulate_fleet
    hb = REPO / "tables" / "halbach.h5"

    def alone(name):
        exp = FLEET_EXPERIMENTS[name]
        r, exy, ez, eyaw = _alone(exp.build(exp.clearance)[0], hb)
        return [name, "mover 0 alone", "lost at %.3f s" % r.lost["time_s"] if r.lost else "no",
                f"{exy * 1e3:.3f}", f"{ez * 1e3:.3f}", f"{math.degrees(eyaw):.4f}",
                f"{r.summary['currents']['peak_A']:.2f}",
                f"{100 * r.summary['saturation']['cycles'] / max(1, len(r.t)):.1f}",
                f"{r.summary['wall_time_s']:.0f}"]

    ft = fleet_table()
    rows = []
    for name in experiments:
        rows.append(_fly(name, "mover 0 alone", lambda: alone(name), None))
        for a in allocations:
            rows.append(_fly(name, a, lambda: _row(name, a, simulate_fleet(name, ft, allocation=a,
                                                                           interaction=interaction, progress=False)),
                             (interaction, ft.name)))
    return rows


def _fly(name, label, run, setup):
    """The row (name, label) flown with ``setup`` (what it was flown with: tables, or None): kept from
    this commit's earlier run, or ``run()`` and kept."""
    import json
    path, kept = _kept_rows()
    key = (name, label, str(setup))
    if key in kept:
        _log(f"fleet-loop: {name}, {label}: kept from {path.relative_to(REPO)}")
        return kept[key]
    _log(f"fleet-loop: {name}, {label} ...")
    row = run()
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a") as fh:
            fh.write(json.dumps({"key": list(key), "row": row}) + "\n")
    return row


def _row(label, allocation, f):
    s = f.summary
    ms = s["movers"]
    lost = "no"
    if s["lost"]:
        who = f"mover {s['lost']['mover']}" if s["lost"]["mover"] is not None else "the controller refused the poses"
        lost = f"{who} at {s['lost']['time_s']:.3f} s"
    return [label, allocation, lost,
            " / ".join(f"{max(m['tracking_error']['x']['max'], m['tracking_error']['y']['max']) * 1e3:.3f}" for m in ms),
            " / ".join(f"{m['tracking_error']['z']['max'] * 1e3:.3f}" for m in ms),
            " / ".join(f"{math.degrees(m['tracking_error']['yaw']['max']):.4f}" for m in ms),
            " / ".join(f"{m['peak_current_A']:.2f}" for m in ms),
            " / ".join(f"{100 * m['saturated_fraction']:.1f}" for m in ms),
            f"{s['wall_time_s']:.0f}"]


def limit_rows(interaction, clearances=(0.045, 0.030), duration=1.5):
    """Two movers hovering side by side (the midline on a coil row) each side of the stability limit,
    the attraction not fed forward (the plant feels it, exact), then the closer one with the
    interaction table's feed-forward."""
    from wrenchtab.sim.fleet import HALBACH_SIDE, MID, simulate_fleet
    from wrenchtab.sim.experiments import HALBACH_Z
    from wrenchtab.sim.trajectory import TrajectoryBuilder
    hb = REPO / "tables" / "halbach.h5"
    rows = []
    for c, ff in [(c, False) for c in clearances] + [(clearances[-1], True)]:
        d = 0.5 * (HALBACH_SIDE + c)
        trajs = [TrajectoryBuilder([0.0, MID + sgn * d, HALBACH_Z, 0, 0, 0]).hold(duration).build("side by side")
                 for sgn in (1.0, -1.0)]
        label = f"side by side, {c * 1e3:g} mm, {duration:g} s hover" + (", attraction fed forward" if ff
                                                                         else ", not fed forward")
        rows.append(_fly(label, "joint", lambda: _row(label, "joint", simulate_fleet(
            None, hb, trajectories=trajs, interaction=interaction if ff else None, progress=False)), interaction))
    return rows


LOOP_HEADER = ["experiment", "allocation", "lost", "max xy error mm (per mover)", "max z error mm", "max yaw error deg",
               "peak current A", "saturated cycles %", "wall s"]


def run_loop(quick=False):
    """fleet-loop: the three fleet experiments under the three allocations (``fleet_table()`` for the
    fleet, tables/halbach.h5 for the mover alone and, when built, tables/halbach_interaction.h5 for the
    feed-forward)."""
    hb = REPO / "tables" / "halbach.h5"
    title = "fleet-loop: several Halbach movers in closed loop, three allocations"
    if quick or not hb.exists():
        return {"title": title, "header": ["note"], "rows": [["skipped: needs tables/halbach.h5 and a full run"]]}
    inter = INTERACTION if INTERACTION.exists() else None
    rows = (limit_rows(inter) if inter is not None else []) + loop_rows(interaction=inter)
    return {"title": title, "header": LOOP_HEADER, "rows": rows,
            "notes": (f"The fleet decoupled by {fleet_table().relative_to(REPO)}. "
                      "Thesis plant and gains (7 ms delay, MagFloor cameras, the cover sheet's damping, 10 A "
                      "amplifiers, 9 A controller limit, pinv allocation); 50 mm closest clearance; the plant's "
                      "mover-mover wrench from the exact fields (order 3) every period, the controller's "
                      + ("from tables/halbach_interaction.h5 at the movers' poses predicted over the camera "
                         "delay, fed forward" if inter else "not fed forward")
                      + ". 'alone': the experiment's first mover on its own trajectory without the others.")}

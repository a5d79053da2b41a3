"""Run the benchmark suite: ``python -m benchmarks [--quick] [--write] [SECTION ...]``.

Every section times wrenchtab against a baseline side by side in the same process and prints
medians and ratios. ``--quick`` is small enough for CI (so no section rots); ``--write``
records the run in benchmarks/RESULTS.md.
"""
import argparse
import datetime
from pathlib import Path
import sys

from . import (bench_accuracy, bench_accuracy_memory, bench_allocation, bench_build, bench_c_floor, bench_c_single, bench_calibration,
               bench_closed_loop, bench_coil_table, bench_decouple, bench_faults, bench_fit, bench_fleet, bench_linear, bench_resolution,
               bench_tolerances, bench_twin, bench_wrench)
from .common import commit, machine, table


SECTIONS = {"wrench": bench_wrench.run, "build": bench_build.run, "decouple": bench_decouple.run,
            "accuracy": bench_accuracy.run, "resolution": bench_resolution.run,
            "calibration": bench_calibration.run, "allocation": bench_allocation.run,
            "closed-loop": bench_closed_loop.run, "accuracy-memory": bench_accuracy_memory.run,
            "coil-vs-array": bench_coil_table.run, "faults": bench_faults.run,
            "c-floor": bench_c_floor.run, "c-single": bench_c_single.run, "linear": bench_linear.run,
            "twin": bench_twin.run, "fleet": bench_fleet.run, "fleet-loop": bench_fleet.run_loop,
            "tolerances": bench_tolerances.run, "calibrate": bench_fit.run,
            "calibrate-halbach": bench_fit.run_halbach,
            "calibrate-halbach-flight": bench_fit.run_halbach_flight, "calibrate-parameters": bench_fit.run_parameters}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.splitlines()[0])
    ap.add_argument("sections", nargs="*", choices=[[]] + sorted(SECTIONS), metavar="SECTION",
                    help=f"sections to run (default: all): {', '.join(sorted(SECTIONS))}")
    ap.add_argument("--quick", action="store_true", help="small sizes, for CI")
    ap.add_argument("--write", action="store_true", help="append the results to benchmarks/RESULTS.md")
    args = ap.parse_args(argv)
    names = args.sections or sorted(SECTIONS)
    stamp = datetime.datetime.now(datetime.timezone.utc).astimezone().isoformat(timespec="seconds")
    cmd = "python -m benchmarks " + " ".join(sys.argv[1:] if argv is None else argv)
    path = Path(__file__).with_name("RESULTS.md")

    def record(lines):  # each section is recorded as soon as it is done
        if args.write:
            head = path.read_text() if path.exists() else "# Benchmark results\n\n"
            path.write_text(head.rstrip() + "\n\n" + "\n".join(lines) + "\n")

    record([f"## {stamp} · commit {commit()}", "", f"- machine: {machine()}", f"- command: `{cmd.strip()}`"])
    for name in names:
        res = SECTIONS[name](quick=args.quick)
        block = [f"### {res['title']}", "", table(res["rows"], res["header"]), ""]
        if res.get("notes"):
            block += [res["notes"], ""]
        print("\n".join(block), flush=True)
        record(block)
    return 0


if __name__ == "__main__":
    sys.exit(main())

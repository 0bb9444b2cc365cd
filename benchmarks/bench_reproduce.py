"""The main job, ``eidmrc reproduce f18``, timed by phase from one run, medians over repeats.

Usage::

    python benchmarks/bench_reproduce.py               # 3 full runs (60 s horizon, dt = 1e-4)
    python benchmarks/bench_reproduce.py --quick       # the 20 s, dt = 1e-3 smoke version
    python benchmarks/bench_reproduce.py --compare     # also serial runs (parallel=False)
    python benchmarks/bench_reproduce.py --repeats 5 --json out.json

Each repeat is a fresh interpreter (``sys.executable``) that imports the command
line and the reproduction (phase ``import``: what ``eidmrc reproduce`` pays
before it starts), then runs ``reproduce_f18`` into a temporary folder, as
``eidmrc reproduce f18 --force`` does (all three gain sets). The other phases are the
reproduction's own clock, ``summary["wall_time_s"]``, summed over the gain
sets and measured in the process that ran them: ``design`` (the LMI and Riccati
designs with their verification, python-control and cvxpy imports included),
``sdo`` (the SDO baseline simulation, with the compiled kernel's loading),
``simulations`` (with and without EID per gain set), ``figures`` (drawing and
saving the 18 PNGs), ``spectrum`` (delay spectrum and delay-independent check),
``margins`` (those the designs did not already compute); ``run`` is the
reproduction's wall time (``wall_time_s["total"]``). By default (``parallel=True``)
the designs, margins and figures run in a forked helper process and its children
while the main process simulates, so the phases overlap and add up to more than
``run``; ``--compare`` alternates serial runs (``parallel=False``, the phases add up)
and prints the ratio of the totals. ``total`` is the interpreter's wall time from
start to exit, ``cpu`` the user + system time of the run and of every process it
forked: equal CPU with a smaller total is work that overlapped.

Printed: the median of every phase over the repeats, its share of the total,
and the 1-minute load average before each repeat (on a loaded machine compare
shares and ratios, not times). Set ``OPENBLAS_NUM_THREADS=1`` on a shared
machine (see benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

PHASES = ("import", "design", "sdo", "simulations", "figures", "spectrum", "margins", "run")

_RUN = """
import json, sys, time
t0 = time.perf_counter()
import eidmrc_toolbox.cli
from eidmrc_toolbox.reproduce import reproduce_f18
t1 = time.perf_counter()
quick, parallel = sys.argv[2] == "quick", sys.argv[3] == "parallel"
summary = reproduce_f18(sys.argv[1], quick=quick, parallel=parallel)
t2 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "run": t2 - t1, "phases": summary["wall_time_s"]}))
"""


def one_run(quick: bool, parallel: bool) -> dict[str, float]:
    """The phase times of one reproduction in a fresh interpreter (seconds)."""
    with tempfile.TemporaryDirectory() as out:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        done = subprocess.run(
            [
                sys.executable,
                "-c",
                _RUN,
                out,
                "quick" if quick else "full",
                "parallel" if parallel else "serial",
            ],
            capture_output=True,
            text=True,
            check=True,
            cwd=out,
        )
        total = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    data = json.loads(done.stdout.strip().splitlines()[-1])
    times = {"import": data["import"], **data["phases"]}
    times["run"] = times.pop("total")  # the reproduction's own wall time
    times["total"] = total
    # user + system time of the run and of every process it forked (helper, figures)
    times["cpu"] = sum(getattr(after, f) - getattr(before, f) for f in ("ru_utime", "ru_stime"))
    return times


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="20 s horizon, dt = 1e-3")
    parser.add_argument("--repeats", type=int, default=3, help="fresh runs (default 3)")
    parser.add_argument(
        "--compare",
        action="store_true",
        help="alternate parallel and serial runs (parallel=False; default: parallel only)",
    )
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args(argv)
    variants = {"parallel": True, "serial": False}
    if not args.compare:
        variants.pop("serial")
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in variants}
    loads = []
    for _ in range(args.repeats):
        loads.append(os.getloadavg()[0])
        for name, parallel in variants.items():
            runs[name].append(one_run(args.quick, parallel))
    mode = "quick (20 s, dt = 1e-3)" if args.quick else "full (60 s, dt = 1e-4)"
    print(
        f"eidmrc reproduce f18, {mode}: medians of {args.repeats} fresh runs, "
        f"load {', '.join(f'{x:.1f}' for x in loads)}, "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}"
    )
    medians = {
        name: {p: statistics.median(r.get(p, 0.0) for r in rs) for p in (*PHASES, "total", "cpu")}
        for name, rs in runs.items()
    }
    print(f"  {'phase':<12}" + "".join(f"{name:>24}" for name in medians))
    for phase in (*PHASES, "total", "cpu"):
        cells = [
            f"{m[phase]:8.2f} s ({100 * m[phase] / m['total']:4.1f} %)" for m in medians.values()
        ]
        print(f"  {phase:<12}" + "".join(f"{c:>24}" for c in cells))
    if args.compare:
        ratio = medians["serial"]["total"] / medians["parallel"]["total"]
        print(f"  total serial / parallel: {ratio:.2f}x")
    result = {"mode": mode, "loads": loads, "runs": runs, "medians": medians}
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()

"""Speed of the LMI designer: F-18 design, re-solves of the compiled problem, scaling, sweeps.

Usage::

    python benchmarks/bench_design.py            # full (about 10 minutes: Clarabel at n = 24)
    python benchmarks/bench_design.py --quick    # sizes 2, 4, 8 only, fewer repeats
    python benchmarks/bench_design.py --only-scaling --sizes 16,24,32 --solvers auto \
        --repeats-scaling 3                      # the design-size targets

1. ``design_eid_mrc`` on F-18 (exact, feasibility; then min_gain with a decay
   rate; then the paper formulation): build / solve / verify wall times,
   medians over repeats. Target: total under 150 ms for the default design.
2. Re-solves of one compiled (DPP) problem over cutoff scales: median wall time
   per solve against the solver's own ``solver_stats.solve_time``. Target: 1.5x.
3. Scaling on random state-tracking plants with ``m = n`` (so rank(B1) = n),
   ``q = n``, full-rank ``AS``, ``ne = m``, ``k = n``: the reduced main LMI is
   ``7n x 7n`` (N = 4n, plus delayed xm, n noise rows, Q row). Each case runs
   in a fresh process (peak RSS from ``ru_maxrss``, minus the process's RSS after
   imports), ``--repeats-scaling`` times (medians). Targets: verified designs
   n = 16 under 2 s, n = 24 under 10 s, n = 32 under 30 s, peak memory under
   2 GB. ``solver="auto"`` (the default) picks by the main LMI's size
   (:mod:`eidmrc_toolbox.design.solver_choice`); "CLARABEL" and "SCS" force
   one solver. Clarabel (interior point) grows about as n^6 (n = 24: over
   2 min and 2.8 GB), so it is skipped above ``--clarabel-max`` (default 16).
   SCS's looser solutions are still safe: the verification recomputes the LMI
   from the closed loop of the returned gains without the solver (column "LMI
   eig", must be <= -margin/2), and a design that fails it is reported
   "failed", never "verified". The margins at the plant input
   (``report_margins``) are not part of verification and are switched off here.
4. A 50-point cutoff sweep (``sweep_cutoff``) and a ``select_cutoff`` on F-18.

Runs with ``OPENBLAS_NUM_THREADS=1`` unless set otherwise (see below).
"""

from __future__ import annotations

import os

# Small dense LAPACK calls (the verification's eigenvalue problems) are fastest on
# one thread, and on a shared machine a multi-threaded OpenBLAS spinning against
# other processes can make them 10-100 times slower. Set before numpy loads; an
# explicit user setting wins. (Clarabel's own threads are not affected.)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time

import numpy as np

from eidmrc_toolbox import MRC, EIDFilter, StochasticPlant
from eidmrc_toolbox.design.cutoff import select_cutoff, sweep_cutoff
from eidmrc_toolbox.design.designer import design_eid_mrc
from eidmrc_toolbox.design.options import DesignOptions
from eidmrc_toolbox.design.problem import build_problem
from eidmrc_toolbox.examples import f18


def random_plant(n: int, seed: int):
    """A random state-tracking problem meeting the structural condition (m = n)."""
    rng = np.random.default_rng(seed)
    plant = StochasticPlant(
        A=rng.normal(size=(n, n)) / np.sqrt(n) - 0.5 * np.eye(n),
        B1=rng.normal(size=(n, n)),
        C=rng.normal(size=(n, n)),
        AS=0.1 * rng.normal(size=(n, n)) / np.sqrt(n),
    )
    mrc = MRC(2.0, rng.uniform(1.0, 10.0, n))
    eid = EIDFilter.first_order(rng.uniform(20.0, 50.0, n))
    return plant, mrc, eid


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def child(n: int, solver: str) -> None:
    """One scaling case in this (fresh) process; prints a JSON line."""
    base = rss_mb()
    plant, mrc, eid = random_plant(n, seed=n)
    t0 = time.perf_counter()
    res = design_eid_mrc(
        plant, mrc, eid, solver=solver, raise_on_failure=False, report_margins=False
    )
    wall = time.perf_counter() - t0
    t = res.timings
    print(
        json.dumps(
            {
                "n": n,
                "solver": solver,
                "used": "+".join(a.solver for a in res.attempts),
                "status": res.status,
                "wall": wall,
                "lmi": res.solver.lmi_dimension,
                "nv": res.solver.num_variables,
                "build": t.build,
                "solve": t.solve,
                "solver_time": res.solver.solve_time,
                "iters": res.solver.num_iters,
                "verify": t.verify,
                "total": t.total,
                "rss": rss_mb(),
                "rss_base": base,
                "lmi_max_eig": res.verification.lmi_max_eig,
            }
        )
    )


def median_timings(fn, repeats: int) -> dict:
    rows = [fn() for _ in range(repeats)]
    keys = ("build", "solve", "verify", "total", "solver")
    return {k: statistics.median(r[k] for r in rows) for k in keys} | {"status": rows[-1]["status"]}


def f18_designs(repeats: int) -> None:
    ex = f18()
    cases = [
        ("exact, feasibility (default)", {}),
        ("exact, min_gain, decay 0.01", dict(objective="min_gain", decay_rate=0.01)),
        (
            "paper (as printed), svd",
            dict(
                ex.paper_parameters.as_kwargs(),
                formulation="paper",
                structure="svd",
                raise_on_failure=False,
            ),
        ),
    ]
    design_eid_mrc(ex.plant, ex.mrc, ex.eid)  # warm imports and caches
    print(f"\n1. F-18 design (medians of {repeats}; ms)")
    print(
        f"{'case':32s} {'build':>7s} {'solve':>7s} {'(solver)':>9s} {'verify':>7s} "
        f"{'total':>7s}  status"
    )
    for name, kw in cases:

        def run(kw=kw):
            r = design_eid_mrc(ex.plant, ex.mrc, ex.eid, **kw)
            t = r.timings
            return dict(
                build=t.build,
                solve=t.solve,
                verify=t.verify,
                total=t.total,
                solver=r.solver.solve_time,
                status=r.status,
            )

        m = median_timings(run, repeats)
        print(
            f"{name:32s} {1e3 * m['build']:7.1f} {1e3 * m['solve']:7.1f} "
            f"{1e3 * m['solver']:9.1f} {1e3 * m['verify']:7.1f} {1e3 * m['total']:7.1f}  "
            f"{m['status']}"
        )
    print("   target: default design total < 150 ms (min_gain is a bisection of ~12 solves)")


def resolve_ratio(count: int) -> None:
    ex = f18()
    opts = DesignOptions(gain_bound=100.0, decay_rate=1e-3)
    t0 = time.perf_counter()
    lmi = build_problem(ex.plant, ex.mrc, ex.eid, opts, parametric=True)
    lmi.solve()  # compiles
    first = time.perf_counter() - t0
    walls, solver = [], []
    for s in np.geomspace(0.01, 0.4, count):
        lmi.set_parameters(wm_scale=float(s))
        t1 = time.perf_counter()
        lmi.solve()
        walls.append(time.perf_counter() - t1)
        solver.append(lmi.problem.solver_stats.solve_time)
    ratio = np.array(walls) / np.array(solver)
    print(
        f"\n2. Re-solves of one compiled F-18 problem ({count} cutoff scales, DPP: "
        f"{lmi.problem.is_dpp()})"
    )
    print(
        f"   build + first solve {1e3 * first:.1f} ms; per re-solve: wall "
        f"{1e3 * np.median(walls):.2f} ms, solver {1e3 * np.median(solver):.2f} ms, "
        f"median ratio {np.median(ratio):.2f} (target <= 1.5)"
    )


def _child_run(n: int, solver: str) -> dict | str:
    out = subprocess.run(
        [sys.executable, __file__, "--child", str(n), solver],
        capture_output=True,
        text=True,
        check=False,
    )
    try:
        return json.loads(out.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        return f"failed: {out.stderr.strip().splitlines()[-1:]}"


def scaling(sizes, solvers, repeats: int, clarabel_max: int) -> None:
    print(
        f"\n3. Scaling, random plants, state tracking, m = q = ne = k = n (fresh process "
        f"each, medians of {repeats}; load {os.getloadavg()[0]:.1f})"
    )
    print(
        f"{'n':>3s} {'solver':>8s} {'used':>12s} {'LMI':>5s} {'vars':>6s} {'build':>7s} "
        f"{'solve':>8s} {'(solver)':>9s} {'iters':>5s} {'verify':>7s} {'total':>8s} "
        f"{'peak RSS':>9s} {'(+)':>7s} {'LMI eig':>9s} {'vs CLARABEL':>11s}  status"
    )
    solvers = sorted(solvers, key=lambda name: name != "CLARABEL")  # the baseline first
    for n in sizes:
        clarabel_total = None
        for solver in solvers:
            if solver == "CLARABEL" and n > clarabel_max:
                print(f"{n:3d} {solver:>8s}  skipped (n > --clarabel-max {clarabel_max})")
                continue
            runs = [_child_run(n, solver) for _ in range(repeats)]
            good = [r for r in runs if isinstance(r, dict)]
            if not good:
                print(f"{n:3d} {solver:>8s}  {runs[-1]}")
                continue
            r = dict(good[-1])
            for key in ("build", "solve", "solver_time", "verify", "total", "rss"):
                r[key] = statistics.median(g[key] for g in good)
            r["rss_base"] = statistics.median(g["rss_base"] for g in good)
            if solver == "CLARABEL":
                clarabel_total = r["total"]
            ratio = "" if clarabel_total is None else f"{clarabel_total / r['total']:.1f}x"
            print(
                f"{n:3d} {solver:>8s} {r['used']:>12s} {r['lmi']:5d} {r['nv']:6d} "
                f"{r['build']:7.3f} {r['solve']:8.3f} {r['solver_time']:9.3f} {r['iters']:5d} "
                f"{r['verify']:7.3f} {r['total']:8.3f} {r['rss']:7.0f}MB "
                f"{r['rss'] - r['rss_base']:5.0f}MB {r['lmi_max_eig']:9.2g} {ratio:>11s}  "
                f"{r['status']}",
                flush=True,
            )
    print(
        "   seconds; targets (verified): n = 16 total < 2 s, n = 24 < 10 s, n = 32 < 30 s, "
        "peak RSS < 2 GB;\n   (+) = RSS above the process after imports; 'vs CLARABEL' = "
        "Clarabel's total / this row's (same n)"
    )
    print(
        "   'LMI eig' is the solver-free recomputation from the returned gains (<= -margin/2 "
        "= -5e-7 needed);\n   a design that fails verification is reported 'failed', never "
        "'verified'."
    )


def sweeps(points: int) -> None:
    ex = f18()
    kw = dict(gain_bound=100.0, decay_rate=1e-3)
    t0 = time.perf_counter()
    sw = sweep_cutoff(ex.plant, ex.mrc, ex.eid, np.geomspace(0.01, 1.0, points), **kw)
    total = time.perf_counter() - t0
    t1 = time.perf_counter()
    sel = select_cutoff(ex.plant, ex.mrc, ex.eid, **kw)
    t_sel = time.perf_counter() - t1
    print(
        f"\n4. F-18 cutoff sweep, {points} scales in [0.01, 1], gain_bound = 100, decay_rate = 1e-3"
    )
    print(
        f"   total {total:.2f} s ({1e3 * total / points:.1f} ms/point incl. the compile); "
        f"per point: wall {1e3 * np.median(sw.wall_times):.1f} ms (solve + closed-loop LMI "
        f"check), solver {1e3 * np.nanmedian(sw.solve_times):.1f} ms; "
        f"{int(sw.feasible.sum())} feasible"
    )
    print(
        f"   select_cutoff: s = {sel.scale:.4f} (bracket {sel.bracket[0]:.4f}-"
        f"{sel.bracket[1]:.4f}) in {len(sel.history)} solves, {t_sel:.2f} s with the "
        f"final verification; status {sel.design.status}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes and few repeats")
    ap.add_argument("--solvers", default="auto,CLARABEL,SCS")
    ap.add_argument("--repeats-scaling", type=int, default=1, help="fresh processes per case")
    ap.add_argument("--clarabel-max", type=int, default=16, help="largest n run with CLARABEL")
    ap.add_argument("--only-scaling", action="store_true", help="skip parts 1, 2 and 4")
    ap.add_argument("--sizes", default=None, help="comma-separated n for the scaling table")
    ap.add_argument("--child", nargs=2, metavar=("N", "SOLVER"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(int(args.child[0]), args.child[1])
        return
    sizes = (
        ([2, 4, 8] if args.quick else [2, 4, 8, 12, 16, 24, 32])
        if args.sizes is None
        else [int(s) for s in args.sizes.split(",")]
    )
    if not args.only_scaling:
        f18_designs(3 if args.quick else 15)
        resolve_ratio(10 if args.quick else 40)
        sweeps(50)
    scaling(sizes, args.solvers.split(","), args.repeats_scaling, args.clarabel_max)


if __name__ == "__main__":
    main()

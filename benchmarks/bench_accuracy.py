"""Noise statistics and wall time vs dt for each integration method on the F-18 loop.

Usage::

    python benchmarks/bench_accuracy.py            # 2000 paths (a few minutes)
    python benchmarks/bench_accuracy.py --quick    # 300 paths, coarse steps only

Before the delay line fills (t < P = 2 s) the loop with the paper's gains is a
finite linear SDE, whose mean and covariance follow linear ODEs exactly
(tests/moment_reference.py). For each method and dt: the worst relative error
of Var(x_i) at t = 0.5 and 1.0 s over the two states, its z-score (Monte
Carlo standard error of a variance, ``Var sqrt(2 / (n - 1))``), and the wall
time per path and simulated second. Euler-Maruyama is unstable above
dt = 3.6e-5 on this loop, so it runs at small steps only.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import time
import warnings
from pathlib import Path

import numpy as np

from eidmrc_toolbox import StepSizeWarning
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.simulate import eid_mrc_system, simulate

_spec = importlib.util.spec_from_file_location(
    "moment_reference", Path(__file__).parents[1] / "tests" / "moment_reference.py"
)
moment_reference = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(moment_reference)

TIMES = (0.5, 1.0)
STEPS = {
    "exponential": (1e-4, 5e-4, 1e-3, 5e-3),
    "exponential-euler": (1e-4, 5e-4, 1e-3, 5e-3),
    "euler": (5e-6, 1e-5, 2e-5),
}


def rows(n_paths: int, quick: bool) -> list[dict]:
    ex = f18()
    n = ex.plant.n
    _, cov = moment_reference.exact_moments(eid_mrc_system(ex, ex.paper_gains), TIMES)
    exact_var = np.array([np.diag(C[:n, :n]) for C in cov])  # (times, n)
    out = []
    for method, dts in STEPS.items():
        for dt in dts[1:] if quick else dts:
            t0 = time.perf_counter()
            with warnings.catch_warnings():  # Euler-Maruyama past half its limit, on purpose
                warnings.simplefilter("ignore", StepSizeWarning)
                res = simulate(
                    ex,
                    ex.paper_gains,
                    dt=dt,
                    t_final=max(TIMES),
                    n_paths=n_paths,
                    seed=11,
                    method=method,
                    record_every=round(0.05 / dt),
                )
            wall = time.perf_counter() - t0
            idx = [int(np.argmin(np.abs(res.t - t))) for t in TIMES]
            var = res.x[idx].var(axis=1, ddof=1)
            rel = var / exact_var - 1
            z = rel / np.sqrt(2 / (n_paths - 1))
            worst = np.unravel_index(np.argmax(np.abs(rel)), rel.shape)
            out.append(
                {
                    "method": method,
                    "dt": dt,
                    "var_rel_error": float(rel[worst]),
                    "z": float(z[worst]),
                    "s_per_path_sim_s": wall / (n_paths * max(TIMES)),
                }
            )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="300 paths, coarse steps only")
    parser.add_argument("--paths", type=int, default=None, help="Monte Carlo paths")
    args = parser.parse_args()
    n_paths = args.paths or (300 if args.quick else 2000)
    print(f"F-18 loop, paper gains, {n_paths} paths; load average {os.getloadavg()[0]:.1f}")
    print(
        f"{'method':>18} {'dt':>7} {'worst Var(x) error':>19} {'z':>7} {'wall ms/path/sim s':>19}"
    )
    for r in rows(n_paths, args.quick):
        print(
            f"{r['method']:>18} {r['dt']:>7.0e} {100 * r['var_rel_error']:>18.1f}% "
            f"{r['z']:>7.1f} {1e3 * r['s_per_path_sim_s']:>19.3f}"
        )


if __name__ == "__main__":
    main()

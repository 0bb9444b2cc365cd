"""1000-path ensembles: this checkout against another one, in the same process, runs alternating.

The other checkout's ``eidmrc_toolbox`` is copied into a temporary folder as
``eidmrc_other`` (the package imports itself relatively), so both run in one
process on the same machine state; each batch alternates them and reports
medians, best runs, the median of the per-pair ratios (``paired``: other /
this, above 1 when this checkout is faster) and the CPU time per run. The
timed call is ``simulate(ex, ex.paper_gains, t_final=0.5, n_paths=1000,
seed=1, record_every=100, chunk_size=1000, engine="numba")`` (5e6
path-steps); ``--threads`` sets ``OMP_NUM_THREADS``, which the compiled
engine's thread count honours.

Usage (from the repository root, the fast extra installed)::

    python benchmarks/bench_ensemble_ab.py --other /path/to/other/checkout --threads 2 --rounds 16
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--other", required=True, help="another checkout (its eidmrc_toolbox/)")
    parser.add_argument("--threads", default="2", help="OMP_NUM_THREADS for both")
    parser.add_argument("--rounds", type=int, default=16, help="runs of each")
    args = parser.parse_args()
    os.environ["OMP_NUM_THREADS"] = args.threads
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copytree(
            os.path.join(args.other, "eidmrc_toolbox"), os.path.join(tmp, "eidmrc_other")
        )
        sys.path.insert(0, tmp)
        from eidmrc_other.examples import f18 as f18_other
        from eidmrc_other.simulate import simulate as simulate_other

        from eidmrc_toolbox.examples import f18
        from eidmrc_toolbox.simulate import simulate

        kw = dict(
            t_final=0.5, n_paths=1000, seed=1, record_every=100, chunk_size=1000, engine="numba"
        )
        ea, eb = f18_other(), f18()

        def other():
            simulate_other(ea, ea.paper_gains, **kw)

        def this():
            simulate(eb, eb.paper_gains, **kw)

        other()
        this()
        wall: dict = {"other": [], "this": []}
        cpu: dict = {"other": [], "this": []}
        for r in range(args.rounds):
            order = (("other", other), ("this", this))
            for name, run in order if r % 2 == 0 else order[::-1]:
                c0, t0 = time.process_time(), time.perf_counter()
                run()
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(time.process_time() - c0)
    steps = kw["n_paths"] * round(kw["t_final"] / 1e-4)
    a, b = np.array(wall["other"]), np.array(wall["this"])
    print(
        json.dumps(
            dict(
                threads=args.threads,
                other_path_steps_per_s=steps / float(np.median(a)),
                this_path_steps_per_s=steps / float(np.median(b)),
                other_best=steps / float(a.min()),
                this_best=steps / float(b.min()),
                paired=float(np.median(a / b)),
                cpu_other_s=float(np.median(cpu["other"])),
                cpu_this_s=float(np.median(cpu["this"])),
                load=os.getloadavg()[0],
            )
        )
    )


if __name__ == "__main__":
    main()

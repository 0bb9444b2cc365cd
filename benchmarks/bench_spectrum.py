"""Wall time of the delay spectrum: the targeted method against the dense one, same process.

Usage::

    python benchmarks/bench_spectrum.py            # 5 repeats of each
    python benchmarks/bench_spectrum.py --quick    # 1 repeat (a smoke run)
    python benchmarks/bench_spectrum.py --json out.json

Loops (the F-18 example):

- ``designed``: the default design, ``design_eid_mrc(ex.plant, ex.mrc, ex.eid,
  **ex.paper_parameters.as_kwargs())``, ``closed_loop(...)``, ``delay_spectrum(cl)``
  (``count=10``); its rightmost chain lies near 474 rad/s.
- ``designed, as reproduced``: the same gains in the loop ``eidmrc reproduce f18``
  analyses (``tracking=ex.tracking, hf="linear"``, ``count=4``, ``max_nodes=1200``).
- ``paper``: the paper's printed gains (rightmost ``-1.0495 +- 0.0059j``).

For each: the median wall time over the repeats of ``method="targeted"`` (default)
and ``method="dense"`` (the previous algorithm), their ratio, whether both
converged, and the largest difference between their roots; and the targeted method
once more without the one-BLAS-thread block of ``eidmrc_toolbox._blas`` (as before it
existed: it matters when OpenBLAS runs its default threads, i.e. without
``OPENBLAS_NUM_THREADS=1``). The 1-minute load average is printed with the figures: on
a loaded machine compare the ratio, not the times (see benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import time

import numpy as np

from eidmrc_toolbox import closed_loop
from eidmrc_toolbox.design import design_eid_mrc
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.spectrum import delay_spectrum


def loops():
    """The loops and the keyword arguments of their spectrum calls."""
    ex = f18()
    gains = design_eid_mrc(ex.plant, ex.mrc, ex.eid, **ex.paper_parameters.as_kwargs()).gains
    reproduced = closed_loop(ex.plant, ex.mrc, ex.eid, gains, tracking=ex.tracking, hf="linear")
    return {
        "designed": (closed_loop(ex.plant, ex.mrc, ex.eid, gains), {}),
        "designed, as reproduced": (reproduced, {"count": 4, "max_nodes": 1200}),
        "paper": (closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains), {}),
    }


def timed(cl, kwargs, method: str, repeats: int):
    times, sp = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        sp = delay_spectrum(cl, method=method, **kwargs)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), sp


def timed_without_thread_limit(cl, kwargs, repeats: int):
    """``method="targeted"`` with ``single_blas_thread`` replaced by a no-op (the former code)."""
    spectrum = sys.modules["eidmrc_toolbox.spectrum"]
    limit = spectrum.single_blas_thread
    spectrum.single_blas_thread = contextlib.nullcontext
    try:
        return timed(cl, kwargs, "targeted", repeats)
    finally:
        spectrum.single_blas_thread = limit


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one repeat of each")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    rows = {}
    for name, (cl, kwargs) in loops().items():
        delay_spectrum(cl, **kwargs)  # warm-up: imports, caches
        load = os.getloadavg()[0]
        new, sp_new = timed(cl, kwargs, "targeted", repeats)
        unlimited, _ = timed_without_thread_limit(cl, kwargs, repeats)
        old, sp_old = timed(cl, kwargs, "dense", repeats)
        diff = float(np.max(np.abs(sp_new.roots - sp_old.roots)))
        rows[name] = {
            "targeted_s": new,
            "targeted_without_thread_limit_s": unlimited,
            "dense_s": old,
            "ratio": old / new,
            "load": load,
            "converged": [sp_new.converged, sp_old.converged],
            "nodes": [sp_new.nodes, sp_old.nodes],
            "max_root_difference": diff,
            "rightmost": [sp_new.roots[0].real, abs(sp_new.roots[0].imag)],
        }
        print(
            f"{name:24s} targeted {new:7.3f} s  (no thread limit {unlimited:7.3f} s)  "
            f"dense {old:7.3f} s  ratio {old / new:6.1f}  "
            f"converged {sp_new.converged}/{sp_old.converged}  nodes {sp_new.nodes}/"
            f"{sp_old.nodes}  roots differ {diff:.1e}  rightmost {sp_new.roots[0]:.6g}  "
            f"load {load:.2f}",
            flush=True,
        )
    info = {
        "repeats": repeats,
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        "rows": rows,
    }
    print(f"medians of {repeats}; OPENBLAS_NUM_THREADS={info['OPENBLAS_NUM_THREADS']}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(info, fh, indent=2)
    return info


if __name__ == "__main__":
    main()

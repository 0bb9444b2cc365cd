"""Wall time of ``loop_shape`` (margins at the plant input): today's code against a reference.

Usage::

    python benchmarks/bench_margins.py                 # 5 repeats (new), 3 (reference)
    python benchmarks/bench_margins.py --quick         # 1 repeat of each
    python benchmarks/bench_margins.py --reference none   # new code only
    python benchmarks/bench_margins.py --json out.json

Loops (the F-18 example, ``tracking=ex.tracking`` as ``eidmrc reproduce f18`` uses):

- ``paper``: the paper's printed gains;
- ``lmi``: ``design_eid_mrc(..., **ex.paper_parameters.as_kwargs())``;
- ``riccati``: ``design_eid_mrc(..., synthesis="riccati")``.

``eidmrc reproduce f18`` calls ``loop_shape`` five times: once per gain set for its
summary and once more inside the designer (``verification.input_margins``) for the
two designed sets; the "five calls" line adds those up.

The reference is ``eidmrc_toolbox/loop_response.py`` as of a git commit (default
``7d54c34``, before the batched searches), loaded from ``git show`` into this process
beside today's module, so both run on the same machine state. For each loop: the
medians, their ratio, and the largest relative difference over the numbers of
``LoopShape.margins()`` (a peak's frequency is not among them: on a flat peak it is
ill-determined). The 1-minute load average is printed with the figures, and the CPU
time of the new code (with one BLAS thread, close to its wall time on a quiet machine).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from eidmrc_toolbox.design import design_eid_mrc
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.loop_response import loop_shape

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_COMMIT = "7d54c34"


def reference_loop_shape(commit: str):
    """``loop_shape`` of ``eidmrc_toolbox/loop_response.py`` at ``commit`` (via git show)."""
    source = subprocess.run(
        ["git", "show", f"{commit}:eidmrc_toolbox/loop_response.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    name = "eidmrc_toolbox._loop_response_reference"
    module = importlib.util.module_from_spec(importlib.util.spec_from_loader(name, loader=None))
    module.__package__ = "eidmrc_toolbox"
    sys.modules[name] = module  # dataclasses look their module up
    exec(compile(source, f"{commit}:eidmrc_toolbox/loop_response.py", "exec"), module.__dict__)
    return module.loop_shape


def loops():
    """Name -> (plant, mrc, eid, gains, tracking) of the three F-18 loops."""
    ex = f18()
    common = {"tracking": ex.tracking}
    lmi = design_eid_mrc(
        ex.plant, ex.mrc, ex.eid, **common, **ex.paper_parameters.as_kwargs()
    ).gains
    riccati = design_eid_mrc(ex.plant, ex.mrc, ex.eid, **common, synthesis="riccati").gains
    return {
        name: (ex.plant, ex.mrc, ex.eid, gains, ex.tracking)
        for name, gains in (("paper", ex.paper_gains), ("lmi", lmi), ("riccati", riccati))
    }


def timed(func, loop, repeats: int):
    """Median wall time, median CPU time of this process, and the last ``margins()``."""
    plant, mrc, eid, gains, tracking = loop
    times, cpu, margins = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        margins = func(plant, mrc, eid, gains, tracking=tracking).margins()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(times), statistics.median(cpu), margins


def numbers(margins: dict) -> np.ndarray:
    """The finite numbers of a ``margins()`` mapping, in a fixed order."""
    out = []
    for key, value in sorted(margins.items()):
        if key == "disk_margin_frequency":
            continue  # where a flat peak lies: ill-determined
        if key == "channels":
            out += [numbers(c) for c in value]
        else:
            out.append(np.atleast_1d(np.asarray(value, dtype=float)))
    flat = np.concatenate(out) if out else np.zeros(0)
    return flat


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one repeat of each")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--reference", default=REFERENCE_COMMIT, help="git commit of the reference, or 'none'"
    )
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args(argv)
    repeats = 1 if args.quick else args.repeats
    old_func = None if args.reference == "none" else reference_loop_shape(args.reference)
    rows = {}
    for name, loop in loops().items():
        timed(loop_shape, loop, 1)  # warm-up: imports, caches
        load = os.getloadavg()[0]
        new, new_cpu, m_new = timed(loop_shape, loop, repeats)
        row = {"new_s": new, "new_cpu_s": new_cpu, "load": load}
        line = f"{name:8s} new {new:6.3f} s (cpu {new_cpu:5.3f} s)"
        if old_func is not None:
            old, _, m_old = timed(old_func, loop, max(1, min(repeats, 3)))
            a, b = numbers(m_new), numbers(m_old)
            both = np.isfinite(a) & np.isfinite(b)
            same_inf = bool(np.array_equal(np.isfinite(a), np.isfinite(b)))
            diff = float(np.max(np.abs(a[both] - b[both]) / np.maximum(np.abs(b[both]), 1e-300)))
            row.update(
                old_s=old, ratio=old / new, max_rel_difference=diff, same_infinities=same_inf
            )
            line += f"  reference {old:6.3f} s  ratio {old / new:5.1f}  margins differ {diff:.1e}"
        rows[name] = row
        print(f"{line}  load {load:.2f}", flush=True)

    def five(key):  # paper + 2 lmi + 2 riccati
        return rows["paper"][key] + 2 * (rows["lmi"][key] + rows["riccati"][key])

    print(
        f"five calls of eidmrc reproduce f18: {five('new_s'):.3f} s (cpu {five('new_cpu_s'):.3f} s)"
    )
    info = {
        "repeats": repeats,
        "reference": args.reference,
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
        "five_calls_s": five("new_s"),
        "five_calls_cpu_s": five("new_cpu_s"),
        "rows": rows,
    }
    print(f"medians of {repeats}; OPENBLAS_NUM_THREADS={info['OPENBLAS_NUM_THREADS']}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(info, fh, indent=2)
    return info


if __name__ == "__main__":
    main()

"""Block engines on the paper's F-18 loop: speed of few-path runs and agreement of the states.

Usage::

    python benchmarks/bench_engines.py               # full (about a minute on a quiet machine)
    python benchmarks/bench_engines.py --quick       # a short smoke run
    python benchmarks/bench_engines.py --no-design   # skip the LMI design (no cvxpy solve)

1. Wall time of ``simulate(ex, ex.paper_gains, seed=1)`` (one path, 60 s,
   dt = 1e-4, 600k steps, default recording) with each NumPy engine
   (``"loop"``, ``"scan"``; ``"numba"`` too when it imports), medians over
   repeats measured in one process, and the ratio to the loop engine. Also the
   time spent inside the engine itself (the rest is the per-block work of
   ``integrate_blocks`` and the recording, shared by every engine).
2. Paths per chunk: engine time for 1 .. 16 paths on 6 s, loop against scan
   (where the ``"auto"`` rule's cap comes from).
3. Agreement: every state of every step, scan against loop, over 60 s with
   noise: the paper's gains, the designed gains (fast modes at |λ| ~ 5e4) and
   the paper's loop with its drift shifted by +1.2 (a growing mode). Reported:
   ``max |Δz| / max |z|`` and, for growth, ``max_n |Δz_n| / max_{n' <= n} |z_n'|``.

Prints medians, ratios and the 1-minute load average.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time

import numpy as np

from eidmrc_toolbox.engines import ENGINES, select_engine
from eidmrc_toolbox.errors import InputError
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.integrators import discretise, integrate_blocks
from eidmrc_toolbox.simulate import eid_mrc_system, simulate


def load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


class _Timed:
    """An engine's block function that adds up the time spent in it."""

    def __init__(self, engine: str, n_paths: int):
        self.advance = select_engine(engine, n_paths)
        self.seconds = 0.0

    def __call__(self, *args) -> None:
        t0 = time.perf_counter()
        self.advance(*args)
        self.seconds += time.perf_counter() - t0


def time_simulation(ex, engine: str, t_final: float, n_paths: int = 1) -> tuple[float, float]:
    """(wall time, time inside the engine) of one ``simulate`` call."""
    import eidmrc_toolbox.integrators as integrators

    timed = _Timed(engine, n_paths)
    original = integrators.select_engine
    setattr(integrators, "select_engine", lambda name, paths, threads=None: timed)  # noqa: B010
    try:
        t0 = time.perf_counter()
        simulate(ex, ex.paper_gains, seed=1, t_final=t_final, n_paths=n_paths)
        return time.perf_counter() - t0, timed.seconds
    finally:
        setattr(integrators, "select_engine", original)  # noqa: B010


def single_path(ex, engines: list[str], t_final: float, repeats: int) -> None:
    print(f"\n1. simulate(ex, ex.paper_gains, seed=1), 1 path, {t_final:g} s, dt = 1e-4")
    walls: dict[str, list[float]] = {e: [] for e in engines}
    inner: dict[str, list[float]] = {e: [] for e in engines}
    for engine in engines:  # warm-up (numba compiles, caches fill)
        time_simulation(ex, engine, min(t_final, 2.5))
    for _ in range(repeats):  # interleaved: load changes hit every engine alike
        for engine in engines:
            wall, engine_time = time_simulation(ex, engine, t_final)
            walls[engine].append(wall)
            inner[engine].append(engine_time)
    base = statistics.median(walls["loop"])
    base_inner = statistics.median(inner["loop"])
    for engine in engines:
        w, e = statistics.median(walls[engine]), statistics.median(inner[engine])
        print(
            f"   {engine:6s} {w:7.3f} s (engine {e:6.3f} s, rest {w - e:6.3f} s)   "
            f"loop / {engine}: {base / w:5.2f}x overall, {base_inner / e:5.2f}x engine"
        )
    print(f"   medians of {repeats}, {load()}")


def paths_sweep(ex, t_final: float, counts: list[int]) -> None:
    print(f"\n2. engine time for n paths, {t_final:g} s (loop / scan)")
    for n in counts:
        times = {e: time_simulation(ex, e, t_final, n)[1] for e in ("loop", "scan")}
        print(
            f"   {n:3d} paths: loop {times['loop']:6.3f} s, scan {times['scan']:6.3f} s, "
            f"ratio {times['loop'] / times['scan']:5.2f}"
        )
    print(f"   {load()}")


def all_states(system, disc, n_steps: int, engine: str) -> np.ndarray:
    """States (n_steps + 1, N) of one path (seed 1) with ``engine``."""
    out = np.empty((n_steps + 1, system.order))
    seeds = np.random.SeedSequence(1).spawn(1)
    for n0, Z, _ in integrate_blocks(system, disc, n_steps, seeds, engine=engine):
        out[n0 : n0 + Z.shape[0]] = Z[:, :, 0]
    return out


def agreement(system, t_final: float, dt: float = 1e-4) -> tuple[float, float, float]:
    """``max|Δz| / max|z|``, ``max_n |Δz_n| / max_{n'<=n} |z_n'|`` (scan against loop), growth.

    Growth: the largest state of the last second over that of the first.
    """
    disc = discretise(system, dt, "exponential")
    n = round(t_final / dt)
    ref = all_states(system, disc, n, "loop")
    new = all_states(system, disc, n, "scan")
    diff = np.abs(new - ref).max(axis=1)
    size = np.maximum.accumulate(np.abs(ref).max(axis=1))
    second = round(1.0 / dt)
    growth = np.abs(ref[-second:]).max() / np.abs(ref[:second]).max()
    return float(diff.max() / size[-1]), float((diff / size).max()), float(growth)


def agreement_table(ex, t_final: float, design: bool) -> None:
    print(f"\n3. states, scan against loop, 1 path, noise on, {t_final:g} s, dt = 1e-4")
    loops = {"paper's gains": eid_mrc_system(ex, ex.paper_gains)}
    if design:
        from eidmrc_toolbox.design.designer import design_eid_mrc

        res = design_eid_mrc(
            ex.plant, ex.mrc, ex.eid, tracking=ex.tracking, **ex.paper_parameters.as_kwargs()
        )
        loops["designed gains"] = eid_mrc_system(ex, res.gains)
    paper = loops["paper's gains"]
    # the rightmost root is near -1.05: a shift of 1.2 makes it grow (x 2e4 in 60 s)
    loops["paper's gains, M + 1.2 I (growing)"] = dataclasses.replace(
        paper, M=paper.M + 1.2 * np.eye(paper.order)
    )
    for name, system in loops.items():
        fastest = np.abs(np.linalg.eigvals(system.M)).max()
        overall, running, growth = agreement(system, t_final)
        print(
            f"   {name:38s} |λ|max {fastest:8.3g}, growth {growth:8.3g}: "
            f"max|Δz|/max|z| {overall:.1e}, max |Δz_n|/max_(n'<=n)|z_n'| {running:.1e}"
        )
    print(f"   {load()}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short horizons, one repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-design", action="store_true", help="skip the designed gains")
    parser.add_argument("--sections", default="1,2,3", help="which of the sections to run")
    args = parser.parse_args()
    ex = f18()
    t_final = 6.0 if args.quick else 60.0
    repeats = 1 if args.quick else args.repeats
    engines: list[str] = [e for e in ("loop", "scan", "numba") if e in ENGINES]
    if "numba" in engines:
        try:
            select_engine("numba", 1)
        except InputError:  # numba not installed: report the NumPy engines
            engines.remove("numba")
    sections = set(args.sections.split(","))
    if "1" in sections:
        single_path(ex, engines, t_final, repeats)
    if "2" in sections:
        paths_sweep(ex, 2.5 if args.quick else 6.0, [1, 2, 4, 8, 16])
    if "3" in sections:
        agreement_table(ex, t_final, design=not args.no_design)


if __name__ == "__main__":
    main()

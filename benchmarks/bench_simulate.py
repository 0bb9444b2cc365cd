"""Throughput and memory of the time-domain simulator on the paper's F-18 loop.

Usage::

    python benchmarks/bench_simulate.py            # full (several minutes)
    python benchmarks/bench_simulate.py --quick    # a short smoke run

1. Path-steps per second of ``simulate`` (default exponential method, and the
   one-normal ``"exponential-euler"`` for comparison) with
   1, 100 and 1000 paths against a plain NumPy Euler-Maruyama loop written
   below (the same loop, signal by signal, one Python iteration per step,
   vectorised over paths), both at the same dt. The F-18 loop with the paper's
   gains has an eigenvalue near -5.5e4, so Euler-Maruyama is only stable for
   dt < 3.6e-5: both run at dt = 2e-5 here, on a horizon shorter than the MRC
   period (the baseline then keeps a short delay buffer; ours skips the empty
   pre-history).
2. Wall time per simulated second of one path at each method's usable step:
   exponential at dt = 1e-4 (delay line active) against Euler-Maruyama at 2e-5.
3. Wall time and peak memory (ru_maxrss; tracemalloc in a second run, since
   tracing slows allocations) of ``simulate_ensemble`` for 1000 paths x 60 s
   at dt = 1e-4, each in a fresh process.

4. Engines (``engine="loop"``: one BLAS call per step; ``"numba"``: the
   compiled kernel of the ``fast`` extra): one path x 60 s at dt = 1e-4 (the
   paper's run, ``simulate(ex, ex.paper_gains, seed=1)``), first call in a
   fresh process (the kernel loaded from numba's cache, or compiled) and warm;
   and path-steps per second at 1000 paths (one chunk): the loop engine, the
   compiled one on one thread (``OMP_NUM_THREADS=1``) and on its default
   threads; with the noise rank ``r`` (normals per step and path) and the
   cost of drawing them alone (both samplers of :mod:`eidmrc_toolbox.normals`,
   and NumPy's ``Generator.standard_normal`` for comparison).

Reported: medians over repeats and the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
import tracemalloc
import warnings

import numpy as np

from eidmrc_toolbox import StepSizeWarning
from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.simulate import simulate, simulate_ensemble


def baseline_euler_maruyama(ex, gains, n_paths: int, n_steps: int, dt: float, seed: int):
    """The loop (1), (7)-(11) and the MRC, Euler-Maruyama, written plainly with NumPy."""
    p, e = ex.plant, ex.eid
    A, B1, B2, C, AS = p.A, p.B1, p.B2, p.C, p.AS
    Ko, Km, L = gains.Ko, gains.Km, gains.L
    Ae, Be, Ce, wm = e.Ae, e.Be, e.Ce, ex.mrc.wm
    EL = p.B1_pinv @ L @ C
    rng = np.random.default_rng(seed)
    D = round(ex.mrc.period / dt)
    hist = np.zeros((min(D, n_steps + 1), n_paths, wm.shape[0]))  # xm(t - P), empty at start
    x = np.tile(ex.x0, (n_paths, 1))
    xo = np.tile(ex.xo0, (n_paths, 1))
    xe = np.zeros((n_paths, Ae.shape[0]))
    v = np.zeros((n_paths, wm.shape[0]))
    t = np.arange(n_steps + 1) * dt
    r, wd = ex.reference(t), ex.disturbance(t)  # signals evaluated once, vectorised
    sqdt = np.sqrt(dt)
    for i in range(n_steps):
        xm = r[i] - x + v
        xmd = hist[i - D] if i >= D else np.zeros_like(xm)
        hist[i % hist.shape[0]] = xm
        ue = xm @ Km.T + xo @ Ko.T
        ye = xe @ Ce.T
        u = ue - ye
        w_hat = (x - xo) @ EL.T + ue - u
        dx = x @ A.T + u @ B1.T + wd[i] @ B2.T + p.drift_nonlinearity(t[i], x)
        dxo = xo @ A.T + (x - xo) @ (L @ C).T + ue @ B1.T
        dxe = xe @ Ae.T + w_hat @ Be.T
        dv = (xmd - v) @ wm.T
        dw = rng.standard_normal(n_paths) * sqdt
        x = x + dx * dt + (x @ AS.T) * dw[:, None]
        xo = xo + dxo * dt
        xe = xe + dxe * dt
        v = v + dv * dt
    return x


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def throughput(quick: bool) -> list[dict]:
    dt = 2e-5
    n_steps = 2000 if quick else 10000
    repeats = 1 if quick else 3
    ex = f18()
    gains = ex.paper_gains
    rows = []
    for n_paths in (1, 100, 1000):

        def run(method, n=n_paths):
            simulate(
                ex,
                gains,
                dt=dt,
                t_final=n_steps * dt,
                n_paths=n,
                seed=1,
                method=method,
                record_every=n_steps // 10,
                chunk_size=1000,
            )

        ours = _median_time(lambda: run("exponential"), repeats)
        one_normal = _median_time(lambda: run("exponential-euler"), repeats)
        base = _median_time(
            lambda n=n_paths: baseline_euler_maruyama(ex, gains, n, n_steps, dt, 1), repeats
        )
        ours_rate, base_rate = n_paths * n_steps / ours, n_paths * n_steps / base
        rows.append(
            {
                "n_paths": n_paths,
                "steps": n_steps,
                "ours_path_steps_per_s": ours_rate,
                "exponential_euler_path_steps_per_s": n_paths * n_steps / one_normal,
                "baseline_path_steps_per_s": base_rate,
                "ratio": ours_rate / base_rate,
            }
        )
    return rows


def wall_per_simulated_second(quick: bool) -> dict:
    ex = f18()
    horizon = 2.5 if quick else 6.0  # beyond P = 2 s, so the delay line works
    exp = _median_time(
        lambda: simulate(ex, ex.paper_gains, dt=1e-4, t_final=horizon, seed=1, record_every=100),
        1 if quick else 3,
    )
    em_steps = 2000 if quick else 20000
    with warnings.catch_warnings():  # dt = 2e-5 is past half the stability limit, on purpose
        warnings.simplefilter("ignore", StepSizeWarning)
        em = _median_time(
            lambda: simulate(
                ex,
                ex.paper_gains,
                dt=2e-5,
                t_final=em_steps * 2e-5,
                seed=1,
                method="euler",
                record_every=100,
            ),
            1,
        )
    exp_rate, em_rate = exp / horizon, em / (em_steps * 2e-5)
    return {
        "exponential_dt": 1e-4,
        "euler_dt": 2e-5,
        "exponential_s_per_sim_s": exp_rate,
        "euler_s_per_sim_s": em_rate,
        "ratio": em_rate / exp_rate,
    }


def ensemble_per_simulated_second(quick: bool) -> list[dict]:
    """1000 paths on [0, 0.2) s: the default at dt = 1e-4 against the plain loop.

    The plain Euler-Maruyama loop runs at its largest stable step, 2e-5 (whose
    variance error is +19 %, see bench_accuracy.py), and at 5e-6, where its
    variance error (+2.8 %) matches the default's at 1e-4 (-2.7 %).
    """
    ex = f18()
    gains = ex.paper_gains
    n_paths, horizon = (200, 0.05) if quick else (1000, 0.2)
    repeats = 1 if quick else 3
    ours = _median_time(
        lambda: simulate(
            ex,
            gains,
            dt=1e-4,
            t_final=horizon,
            n_paths=n_paths,
            seed=1,
            record_every=100,
            chunk_size=n_paths,
        ),
        repeats,
    )
    rows = []
    for base_dt in (2e-5, 5e-6):
        steps = round(horizon / base_dt)
        base = _median_time(
            lambda s=steps, d=base_dt: baseline_euler_maruyama(ex, gains, n_paths, s, d, 1),
            repeats,
        )
        rows.append(
            {
                "n_paths": n_paths,
                "baseline_dt": base_dt,
                "ours_s": ours,
                "base_s": base,
                "ratio": base / ours,
            }
        )
    return rows


def engine_first_call_child(engine: str) -> None:
    """Time the first 60 s single-path run in this fresh process (compile or cache load)."""
    ex = f18()
    t0 = time.perf_counter()
    simulate(ex, ex.paper_gains, seed=1, engine=engine)
    print(json.dumps({"engine": engine, "first_s": time.perf_counter() - t0}))


def engines(quick: bool) -> dict:
    """Section 4: loop vs numba, one path x 60 s and 1000 paths (see the module docstring)."""
    from eidmrc_toolbox.engines import _compiled_engine, path_threads
    from eidmrc_toolbox.integrators import discretise
    from eidmrc_toolbox.normals import PathNormals
    from eidmrc_toolbox.seeding import PathSeeds
    from eidmrc_toolbox.simulate import eid_mrc_system

    if _compiled_engine() is None:
        return {"missing": "numba is not installed (pip install -e '.[fast]')"}
    ex = f18()
    repeats = 1 if quick else 3
    t_single = 6.0 if quick else 60.0
    out: dict = {"single_t_final": t_single}
    for engine in ("loop", "numba"):
        first = subprocess.run(
            [sys.executable, __file__, "--first-call-child", engine],
            check=True,
            capture_output=True,
            text=True,
        )
        out[f"first_{engine}_s"] = json.loads(first.stdout.strip().splitlines()[-1])["first_s"]
        out[f"single_{engine}_s"] = _median_time(
            lambda e=engine: simulate(ex, ex.paper_gains, seed=1, t_final=t_single, engine=e),
            repeats,
        )
    n_paths, horizon = (200, 0.05) if quick else (1000, 0.5)
    steps = round(horizon / 1e-4)
    threads = path_threads(n_paths)
    for label, engine, limit in (
        ("loop", "loop", None),
        ("numba_1_thread", "numba", "1"),
        ("numba", "numba", None),
    ):
        saved = os.environ.get("OMP_NUM_THREADS")
        if limit is not None:
            os.environ["OMP_NUM_THREADS"] = limit  # path_threads honours it
        try:
            wall = _median_time(
                lambda e=engine: simulate(
                    ex,
                    ex.paper_gains,
                    t_final=horizon,
                    n_paths=n_paths,
                    seed=1,
                    record_every=100,
                    chunk_size=n_paths,
                    engine=e,
                ),
                repeats,
            )
        finally:
            if limit is not None:
                if saved is None:
                    del os.environ["OMP_NUM_THREADS"]
                else:
                    os.environ["OMP_NUM_THREADS"] = saved
        out[f"ensemble_{label}_path_steps_per_s"] = n_paths * steps / wall
    disc = discretise(eid_mrc_system(ex, ex.paper_gains), 1e-4, "exponential")
    rank = disc.noise_rank
    seeds = PathSeeds(1, (), 0, n_paths)
    eta = np.empty((49, rank, n_paths))
    blocks = max(1, steps // 49)
    per_path_step = blocks * 49 * n_paths / 1e9
    for label, compiled in (("numpy", False), ("compiled", True)):
        noise = PathNormals(seeds, rank, compiled=compiled)
        t = _median_time(lambda n=noise: [n.take(eta) for _ in range(blocks)], repeats)
        out[f"normals_{label}_ns_per_path_step"] = t / per_path_step
    gens = [np.random.default_rng(s) for s in seeds]
    row = np.empty(49 * rank)
    t = _median_time(
        lambda: [[g.standard_normal(out=row) for g in gens] for _ in range(blocks)], repeats
    )
    out.update(
        n_paths=n_paths,
        rank=rank,
        threads=threads,
        normals_generator_ns_per_path_step=t / per_path_step,
    )
    return out


def memory_child(n_paths: int, t_final: float, dt: float, traced: bool) -> None:
    """One ensemble run in this (fresh) process; prints JSON with time and memory."""
    ex = f18()
    if traced:
        tracemalloc.start()
    t0 = time.perf_counter()
    windows = [(10, 15), (35, 45), (55, 60)] if t_final >= 60 else [(1, 2), (3, 4), (5, 6)]
    st = simulate_ensemble(
        ex, ex.paper_gains, dt=dt, t_final=t_final, n_paths=n_paths, seed=7, windows=windows
    )
    wall = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1] / 2**20 if traced else None
    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        json.dumps(
            {
                "n_paths": n_paths,
                "t_final": t_final,
                "dt": dt,
                "wall_s": wall,
                "path_steps_per_s": n_paths * round(t_final / dt) / wall,
                "tracemalloc_peak_MB": peak,
                "ru_maxrss_MB": rss_kb / 1024,
                "rms_e_mean": [row["rms_mean"] for row in st.window_table()],
            }
        )
    )


def memory(quick: bool) -> tuple[dict, dict]:
    """(untraced run: wall time and ru_maxrss, traced run: tracemalloc peak), fresh processes.

    tracemalloc slows every allocation, so the timing comes from the untraced run.
    """
    n_paths, t_final = (100, 6.0) if quick else (1000, 60.0)
    runs = []
    for traced in ("0", "1"):
        out = subprocess.run(
            [
                sys.executable,
                __file__,
                "--memory-child",
                str(n_paths),
                str(t_final),
                "1e-4",
                traced,
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    return runs[0], runs[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short smoke run")
    parser.add_argument(
        "--memory-child", nargs=4, metavar=("PATHS", "T", "DT", "TRACED"), help=argparse.SUPPRESS
    )
    parser.add_argument("--first-call-child", metavar="ENGINE", help=argparse.SUPPRESS)
    parser.add_argument("--engines-only", action="store_true", help="section 4 only")
    args = parser.parse_args()
    if args.first_call_child:
        engine_first_call_child(args.first_call_child)
        return
    if args.engines_only:
        print(f"load average {os.getloadavg()[0]:.1f}")
        _print_engines(engines(args.quick))
        return
    if args.memory_child:
        n, t, dt, traced = args.memory_child
        memory_child(int(n), float(t), float(dt), traced == "1")
        return
    print(f"load average {os.getloadavg()[0]:.1f} (2 cores shared: compare ratios, not rates)")
    print("1. throughput at dt = 2e-5 (medians), ours vs plain NumPy Euler-Maruyama")
    print(
        f"{'paths':>6} {'exponential':>12} {'exp-euler':>10} {'baseline':>10} {'ratio':>6} "
        f"{'exp-euler ratio':>16}"
    )
    for row in throughput(args.quick):
        print(
            f"{row['n_paths']:>6} {row['ours_path_steps_per_s']:>12.3e} "
            f"{row['exponential_euler_path_steps_per_s']:>10.3e} "
            f"{row['baseline_path_steps_per_s']:>10.3e} {row['ratio']:>6.1f} "
            f"{row['exponential_euler_path_steps_per_s'] / row['baseline_path_steps_per_s']:>16.1f}"
        )
    w = wall_per_simulated_second(args.quick)
    print("2. one path, wall seconds per simulated second at each method's usable dt")
    print(
        f"   exponential dt=1e-4: {w['exponential_s_per_sim_s']:.3f}   "
        f"euler dt=2e-5: {w['euler_s_per_sim_s']:.3f}   ratio {w['ratio']:.1f}"
    )
    print("2b. ensembles, wall time per simulated second: exponential dt=1e-4 vs plain loop")
    for row in ensemble_per_simulated_second(args.quick):
        print(
            f"   {row['n_paths']} paths: exponential {row['ours_s']:.3f} s, plain "
            f"Euler-Maruyama dt={row['baseline_dt']:g} {row['base_s']:.3f} s, "
            f"ratio {row['ratio']:.1f}"
        )
    m, traced = memory(args.quick)
    print(
        f"3. simulate_ensemble {m['n_paths']} paths x {m['t_final']:g} s at dt = {m['dt']:g}: "
        f"{m['wall_s']:.1f} s wall, {m['path_steps_per_s']:.3e} path-steps/s, "
        f"ru_maxrss {m['ru_maxrss_MB']:.0f} MB; traced run: tracemalloc peak "
        f"{traced['tracemalloc_peak_MB']:.0f} MB, ru_maxrss {traced['ru_maxrss_MB']:.0f} MB"
    )
    print(f"   mean RMS of e per window: {np.round(m['rms_e_mean'], 4).tolist()}")
    print(f"load average {os.getloadavg()[0]:.1f}")
    _print_engines(engines(args.quick))


def _print_engines(e: dict) -> None:
    if "missing" in e:
        print(f"4. engines: {e['missing']}")
        return
    print(f"4. engines, one path x {e['single_t_final']:g} s at dt = 1e-4 (medians; first call")
    print("   of 60 s in a fresh process, numba's kernel loaded from its cache or compiled)")
    for engine in ("loop", "numba"):
        first, warm = e[f"first_{engine}_s"], e[f"single_{engine}_s"]
        print(f"   {engine:>5}: first {first:.3f} s, warm {warm:.3f} s")
    print(f"   ratio loop / numba (warm): {e['single_loop_s'] / e['single_numba_s']:.1f}")
    print(
        f"   {e['n_paths']} paths (path-steps/s): loop {e['ensemble_loop_path_steps_per_s']:.3e}, "
        f"numba on 1 thread {e['ensemble_numba_1_thread_path_steps_per_s']:.3e}, numba on "
        f"{e['threads']} threads {e['ensemble_numba_path_steps_per_s']:.3e}"
    )
    ns = {k: e[f"normals_{k}_ns_per_path_step"] for k in ("numpy", "compiled", "generator")}
    print(
        f"   noise rank r = {e['rank']}; drawing the normals alone, ns per path-step: "
        f"NumPy sampler {ns['numpy']:.1f}, compiled {ns['compiled']:.1f}, "
        f"numpy Generator.standard_normal {ns['generator']:.1f}"
    )


if __name__ == "__main__":
    main()

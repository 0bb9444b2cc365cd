"""Scaling of the studies layer: serial vs a local Dask cluster of 1 and 2 worker processes.

Measures, on this machine:

* ensemble throughput (path-steps/s) of ``run_ensemble`` and the equality of the
  Dask result with the serial one (bit for bit), for ``--paths`` paths;
* peak RSS per worker for two block sizes and two path counts (memory is set by
  the block size, not by the number of paths);
* robustness-study throughput (samples/s) for ``--samples`` samples, equal to serial;
* cutoff-sweep throughput (points/s), one compiled problem per block;
* the overhead per task (a no-op task's round trip).

Run ``python benchmarks/bench_studies.py`` (several minutes) or ``--quick``.
The machine may be shared: the load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import time

import numpy as np

from eidmrc_toolbox.examples import f18
from eidmrc_toolbox.studies import (
    PlantUncertainty,
    cutoff_sweep,
    open_runner,
    robustness_study,
    run_ensemble,
)


def _noop(shared, item):
    return item


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def _same(a, b) -> bool:
    return all(
        np.array_equal(v, getattr(b, g)[k])
        for g in ("mean", "std", "rms", "peak")
        for k, v in getattr(a, g).items()
    )


def _cluster(n: int):
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
    )
    return cluster, Client(cluster)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--paths", type=int, default=10_000)
    ap.add_argument("--samples", type=int, default=1000)
    ap.add_argument("--t-final", type=float, default=4.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--workers", default="1,2", help="Dask cluster sizes (default: 1,2)")
    args = ap.parse_args()
    if args.quick:
        args.paths, args.samples, args.t_final = 1000, 40, 2.0
    ex = f18(t_final=args.t_final)
    steps = round(args.t_final / args.dt)
    ens_kw = dict(
        dt=args.dt, n_paths=args.paths, seed=1, windows=[(1.0, args.t_final)], block_size=250
    )
    unc = PlantUncertainty(A=0.02, AS=0.5, period=0.05, disturbance=0.3)
    rob_kw = dict(n_samples=args.samples, seed=2, windows=[(1.0, args.t_final)], block_size=25)
    scales = list(np.geomspace(0.01, 1.0, 16))
    sweep_kw = dict(gain_bound=100.0, decay_rate=1e-3)
    report: dict = {
        "load_before": _load(),
        "paths": args.paths,
        "samples": args.samples,
        "steps": steps,
    }

    t = time.perf_counter()
    serial = run_ensemble(ex, ex.paper_gains, **ens_kw)
    report["ensemble_serial_s"] = time.perf_counter() - t
    t = time.perf_counter()
    rob_serial = robustness_study(ex, ex.paper_gains, unc, **rob_kw)
    report["robustness_serial_s"] = time.perf_counter() - t
    t = time.perf_counter()
    sweep_serial = cutoff_sweep(ex.plant, ex.mrc, ex.eid, scales, n_blocks=1, **sweep_kw)
    report["sweep_serial_s"] = time.perf_counter() - t
    report["serial_peak_rss_mb"] = _peak_rss_mb()

    sizes = [int(w) for w in args.workers.split(",")]
    for n in sizes:
        cluster, client = _cluster(n)
        try:
            client.run(lambda: __import__("eidmrc_toolbox.studies"))  # imports off the clock
            row: dict = {"load": _load()}
            with open_runner(client) as runner:
                ts = []
                for _ in range(3):
                    t = time.perf_counter()
                    runner.run(_noop, None, list(range(200)))
                    ts.append((time.perf_counter() - t) / 200)
                row["overhead_per_task_ms"] = 1e3 * statistics.median(ts)
            t = time.perf_counter()
            dask = run_ensemble(ex, ex.paper_gains, executor=client, **ens_kw)
            row["ensemble_s"] = time.perf_counter() - t
            row["ensemble_equal_serial"] = _same(serial, dask)
            row["worker_peak_rss_mb"] = max(client.run(_peak_rss_mb).values())
            t = time.perf_counter()
            rob = robustness_study(ex, ex.paper_gains, unc, executor=client, **rob_kw)
            row["robustness_s"] = time.perf_counter() - t
            row["robustness_equal_serial"] = bool(
                np.array_equal(rob.rms, rob_serial.rms)
                and np.array_equal(rob.status, rob_serial.status)
            )
            t = time.perf_counter()
            sw = cutoff_sweep(
                ex.plant, ex.mrc, ex.eid, scales, n_blocks=n, executor=client, **sweep_kw
            )
            row["sweep_s"] = time.perf_counter() - t
            row["sweep_equal_serial_feasibility"] = [p.feasible for p in sw] == [
                p.feasible for p in sweep_serial
            ]
            report[f"dask_{n}"] = row
        finally:
            client.close()
            cluster.close()

    # memory per worker: fresh 1-worker clusters, two block sizes x two path counts
    mem = {}
    for block in (100, 500):
        for paths in (max(1000, args.paths // 5), args.paths):
            cluster, client = _cluster(1)
            try:
                run_ensemble(
                    ex,
                    ex.paper_gains,
                    executor=client,
                    **(ens_kw | {"n_paths": paths, "block_size": block}),
                )
                mem[f"block {block}, {paths} paths"] = max(client.run(_peak_rss_mb).values())
            finally:
                client.close()
                cluster.close()
    report["worker_peak_rss_mb"] = mem
    report["load_after"] = _load()

    ps = args.paths * steps
    print(json.dumps(report, indent=2))
    print(f"\nload before/after: {report['load_before']} / {report['load_after']}")
    print(
        "| run | ensemble path-steps/s | robustness samples/s | sweep points/s | "
        "overhead/task | equal to serial |"
    )
    print("|---|---|---|---|---|---|")
    print(
        f"| serial | {ps / report['ensemble_serial_s']:.3g} | "
        f"{args.samples / report['robustness_serial_s']:.3g} | "
        f"{len(scales) / report['sweep_serial_s']:.3g} | - | - |"
    )
    for n in sizes:
        r = report[f"dask_{n}"]
        print(
            f"| Dask, {n} worker(s) | {ps / r['ensemble_s']:.3g} | "
            f"{args.samples / r['robustness_s']:.3g} | {len(scales) / r['sweep_s']:.3g} | "
            f"{r['overhead_per_task_ms']:.2f} ms | ensemble {r['ensemble_equal_serial']}, "
            f"robustness {r['robustness_equal_serial']} |"
        )
    for k, v in mem.items():
        print(f"worker peak RSS, {k}: {v:.0f} MB")


if __name__ == "__main__":
    main()

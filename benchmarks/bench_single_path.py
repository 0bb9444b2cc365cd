"""One path x 60 s of the F-18 loop at dt = 1e-4, warm: this checkout against another.

Usage::

    python benchmarks/bench_single_path.py                      # this checkout only
    python benchmarks/bench_single_path.py --against ../main    # interleaved with another

The run is the paper's, ``simulate(ex, ex.paper_gains, seed=1)`` on ``f18(t_final=60)``
(600 000 steps, the delay line active from 2 s on). Each round starts a fresh process per
checkout (the other checkout's package first on ``PYTHONPATH``, the same interpreter and
installed dependencies), runs once to warm up (numba's kernels loaded from the cache) and
then ``--repeats`` times, and prints the median wall and process (CPU) time with the
1-minute load average. The checkouts alternate round by round, so on a machine shared with
other work compare the ratio within a round, and medians over rounds.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def child(engine: str, repeats: int) -> None:
    """Time the warm runs in this process; print one JSON line."""
    import eidmrc_toolbox
    from eidmrc_toolbox.examples import f18
    from eidmrc_toolbox.simulate import simulate

    ex = f18(t_final=60.0)
    simulate(ex, ex.paper_gains, seed=1, engine=engine)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        simulate(ex, ex.paper_gains, seed=1, engine=engine)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    print(
        json.dumps(
            {
                "package": str(Path(eidmrc_toolbox.__file__).parent.parent),
                "wall": statistics.median(wall),
                "cpu": statistics.median(cpu),
                "load": os.getloadavg()[0],
            }
        )
    )


def run(checkout: Path, engine: str, repeats: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(checkout))
    out = subprocess.run(
        [sys.executable, __file__, "--child", engine, "--repeats", str(repeats)],
        check=True,
        capture_output=True,
        text=True,
        env=env,
        cwd=checkout,
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    if Path(result["package"]).resolve() != checkout.resolve():
        raise SystemExit(f"{checkout}: imported eidmrc_toolbox from {result['package']}")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", type=Path, help="another checkout to interleave with")
    parser.add_argument("--engine", default="numba", help="block engine (default numba)")
    parser.add_argument("--repeats", type=int, default=7, help="warm runs per process")
    parser.add_argument("--rounds", type=int, default=3, help="fresh processes per checkout")
    parser.add_argument("--child", metavar="ENGINE", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child, args.repeats)
        return
    checkouts = {"this": ROOT}
    if args.against is not None:
        checkouts["other"] = args.against.resolve()
    print(f"one path x 60 s, dt = 1e-4, engine={args.engine}, medians of {args.repeats} warm runs")
    walls: dict[str, list[float]] = {k: [] for k in checkouts}
    cpus: dict[str, list[float]] = {k: [] for k in checkouts}
    for r in range(args.rounds):
        row = []
        for name, path in checkouts.items():
            res = run(path, args.engine, args.repeats)
            walls[name].append(res["wall"])
            cpus[name].append(res["cpu"])
            row.append(f"{name} {res['wall']:.3f} s (cpu {res['cpu']:.3f} s)")
        ratio = ""
        if "other" in checkouts:
            ratio = f", this / other {walls['this'][-1] / walls['other'][-1]:.2f}"
        print(f"  round {r + 1}: " + ", ".join(row) + f"{ratio}, load {os.getloadavg()[0]:.2f}")
    for name, path in checkouts.items():
        print(
            f"{name} ({path}): wall {statistics.median(walls[name]):.3f} s "
            f"[{min(walls[name]):.3f}-{max(walls[name]):.3f}], "
            f"cpu {statistics.median(cpus[name]):.3f} s over {args.rounds} rounds"
        )


if __name__ == "__main__":
    main()

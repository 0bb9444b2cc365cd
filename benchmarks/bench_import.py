"""Start-up time: ``import eidmrc_toolbox`` and the ``eidmrc`` command line, fresh processes.

Usage::

    python benchmarks/bench_import.py              # 7 fresh processes per case
    python benchmarks/bench_import.py --repeats 3  # fewer
    python benchmarks/bench_import.py --baseline /path/to/old/.venv/bin/python
    python benchmarks/bench_import.py --json out.json

Each case runs in a new interpreter (``sys.executable``), so nothing is cached in
memory; the file-system cache is warmed by one unmeasured run. Cases:

- ``python -c pass``: the interpreter alone (the floor every case pays);
- ``import eidmrc_toolbox``: the package, names resolved on first use;
- ``eager names (before)``: the package plus every name the package imported
  eagerly before its names became lazy (everything but the design layer), i.e.
  what ``import eidmrc_toolbox`` cost before;
- ``eidmrc --help``, ``eidmrc --version``, ``eidmrc reproduce --help``: the
  command line's ``main`` (as the console script calls it);
- ``import control``: python-control alone, for scale.

For each: the median wall time and which of the heavy modules (python-control,
cvxpy, matplotlib, scipy.signal, dask, numba) ended up loaded; with
``--baseline PYTHON`` the same for another interpreter (e.g. the venv of a
checkout before a change), interleaved in the same run, and the ratio. Then the
top offenders of ``-X importtime`` for ``import eidmrc_toolbox`` and ``eidmrc
--help`` (self times summed per top-level package). The 1-minute load average
is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HEAVY = ("control", "cvxpy", "matplotlib", "scipy.signal", "dask", "numba")
# run outside any checkout: `python -c` puts the working folder first on sys.path
_NEUTRAL = tempfile.gettempdir()
_REPORT = f"import sys; print(','.join(m for m in {HEAVY!r} if m in sys.modules))"


def _eager_names() -> str:
    """Code resolving every name the package imported eagerly before (not the design's)."""
    return (
        "import eidmrc_toolbox as e\n"
        "for module, names in getattr(e, '_SUBMODULES', {}).items():\n"
        "    if not module.startswith('design.'):\n"
        "        [getattr(e, n) for n in names]\n"
    )


def _cli(*argv: str) -> str:
    return (
        "import contextlib, io\n"
        "from eidmrc_toolbox.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        f"    main({list(argv)!r})\n"
    )


CASES = {
    "python -c pass": "pass",
    "import eidmrc_toolbox": "import eidmrc_toolbox",
    "eager names (before)": _eager_names(),
    "eidmrc --help": _cli("--help"),
    "eidmrc --version": _cli("--version"),
    "eidmrc reproduce --help": _cli("reproduce", "--help"),
    "import control": "import control",
}


def run_once(python: str, code: str) -> tuple[float, str]:
    """Wall time of one fresh interpreter running ``code``, and the heavy modules it loaded."""
    t0 = time.perf_counter()
    done = subprocess.run(
        [python, "-c", f"{code}\n{_REPORT}"],
        capture_output=True,
        text=True,
        check=True,
        cwd=_NEUTRAL,
    )
    elapsed = time.perf_counter() - t0
    return elapsed, done.stdout.rstrip("\n").rsplit("\n", 1)[-1]


def import_offenders(python: str, code: str, top: int) -> list[tuple[str, float]]:
    """The ``top`` packages by import time of ``code`` (``-X importtime`` self times summed
    per top-level package, ms)."""
    done = subprocess.run(
        [python, "-X", "importtime", "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=_NEUTRAL,
    )
    totals: dict[str, float] = {}
    # lines "import time: self | cumulative | name", the name indented 2 spaces per level
    for line in done.stderr.splitlines():
        parts = line.removeprefix("import time:").split("|")
        if len(parts) != 3 or not parts[0].strip().isdigit():
            continue
        package = parts[2].strip().split(".")[0]
        totals[package] = totals.get(package, 0.0) + int(parts[0]) / 1000
    return sorted(totals.items(), key=lambda r: -r[1])[:top]


def measure(python: str, repeats: int) -> dict[str, dict]:
    rows = {}
    for name, code in CASES.items():
        times, loaded = [], ""
        for _ in range(repeats):
            elapsed, loaded = run_once(python, code)
            times.append(elapsed)
        rows[name] = {"median_s": statistics.median(times), "heavy_loaded": loaded}
    return rows


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="fresh processes per case")
    parser.add_argument("--top", type=int, default=8, help="importtime offenders shown")
    parser.add_argument(
        "--baseline",
        metavar="PYTHON",
        help="also measure this interpreter (e.g. an older checkout's venv) in the same run",
    )
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args(argv)
    pythons = {"now": sys.executable}
    if args.baseline:
        pythons["baseline"] = args.baseline
    for python in pythons.values():  # warm the file-system cache
        for code in CASES.values():
            run_once(python, code)
    load = os.getloadavg()[0]
    rows = {label: measure(python, args.repeats) for label, python in pythons.items()}
    print(f"load {load:.1f}; medians of {args.repeats} fresh processes; {pythons}")
    head = f"{'case':<26} {'now':>8}  heavy modules loaded"
    if args.baseline:
        head += f"{'':<22} {'baseline':>8} {'ratio':>6}  heavy modules loaded"
    print(head)
    for name in CASES:
        now = rows["now"][name]
        line = f"{name:<26} {now['median_s']:7.3f}s  {now['heavy_loaded'] or '-':<40}"
        if args.baseline:
            old = rows["baseline"][name]
            line += (
                f" {old['median_s']:7.3f}s {old['median_s'] / now['median_s']:5.1f}x"
                f"  {old['heavy_loaded'] or '-'}"
            )
        print(line)
    offenders = {}
    for label, python in pythons.items():
        for name in ("import eidmrc_toolbox", "eidmrc --help"):
            key = f"{label}: {name}"
            offenders[key] = import_offenders(python, CASES[name], args.top)
            text = ", ".join(f"{pkg} {ms:.0f}" for pkg, ms in offenders[key])
            print(f"-X importtime ms per package, {key}: {text}")
    result = {"load": load, "repeats": args.repeats, "cases": rows, "offenders": offenders}
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()

"""``eidmrc ensemble`` and ``eidmrc study``: long runs on one machine or a Dask cluster.

Hooked into :mod:`eidmrc_toolbox.cli` by :func:`add_subcommands`. Both commands
write into ``--out``: the checkpoint folder ``blocks/`` (resume an interrupted
run with ``--resume``), ``summary.json`` and, for a robustness study, a plot.
``--workers N`` starts a local Dask cluster of ``N`` worker processes for the
run; ``--scheduler ADDRESS`` uses a running cluster; neither runs serially.

A study file is TOML::

    [study]
    kind = "robustness"        # or "ensemble"
    example = "f18"            # or scenario = "f18.toml" (relative to this file)
    gains = "paper"            # or a gains JSON file (from `eidmrc design`)
    seed = 1
    n_samples = 200            # ensemble: n_paths
    block_size = 25
    windows = [[10.0, 15.0], [35.0, 45.0]]
    t_final = 20.0
    dt = 1e-3

    [uncertainty]              # robustness only: PlantUncertainty fields
    actuator = 0.01
    A = 0.05
    period = 0.01
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import InputError

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = ["add_subcommands"]

_STUDY_KEYS = {
    "kind",
    "example",
    "scenario",
    "gains",
    "seed",
    "n_samples",
    "n_paths",
    "block_size",
    "windows",
    "t_final",
    "dt",
    "eid",
    "paths_per_sample",
    "noise",
    "method",
}


def _executor_args(p: argparse.ArgumentParser) -> None:
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=int, help="start a local Dask cluster of N processes (default: serial)"
    )
    where.add_argument(
        "--scheduler", metavar="ADDRESS", help="Dask scheduler tcp://host:8786 (default: none)"
    )
    p.add_argument(
        "--out", required=True, type=Path, help="output folder, also the checkpoint (required)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out (default: refuse a used folder)",
    )


def add_subcommands(sub) -> None:
    """Add ``ensemble`` and ``study`` to the ``eidmrc`` subparsers.

    Parameters
    ----------
    sub : argparse subparsers action
        From ``parser.add_subparsers()``; each command sets ``handler``.
    """
    ens = sub.add_parser("ensemble", help="Monte Carlo statistics in resumable blocks of paths")
    ens.add_argument("scenario", nargs="?", help="scenario TOML file (default: --example)")
    ens.add_argument("--example", choices=["f18"], help="use a built-in example")
    ens.add_argument(
        "--gains", required=True, help="gains JSON or 'paper' with --example (required)"
    )
    ens.add_argument("--paths", type=int, default=1000, help="paths (default: 1000)")
    ens.add_argument("--block-size", type=int, default=250, help="paths per task (default: 250)")
    ens.add_argument("--dt", type=float, default=1e-4, help="time step (default: 1e-4)")
    ens.add_argument(
        "--t-final", type=float, default=None, help="horizon (default: the scenario's)"
    )
    ens.add_argument("--seed", type=int, default=0, help="root seed (default: 0)")
    ens.add_argument("--no-eid", action="store_true", help="u = ue (default: with EID)")
    ens.add_argument(
        "--windows",
        default="",
        help="RMS windows 'a,b;c,d' in s, e.g. '10,15;35,45' (default: none)",
    )
    _executor_args(ens)
    ens.set_defaults(handler=_cmd_ensemble)

    st = sub.add_parser("study", help="run a TOML-described study (robustness or ensemble)")
    st.add_argument(
        "file", type=Path, help="study TOML file, see eidmrc_toolbox.study_cli (required)"
    )
    _executor_args(st)
    st.set_defaults(handler=_cmd_study)


@contextlib.contextmanager
def _executor(args) -> Iterator[Any]:
    if args.scheduler:
        yield args.scheduler
        return
    if args.workers is None:
        yield None
        return
    if args.workers < 1:
        raise InputError(f"--workers must be at least 1; got {args.workers}", argument="workers")
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        raise InputError(
            "--workers needs dask.distributed: pip install 'eidmrc-toolbox[dask]'",
            argument="workers",
        ) from exc
    with (
        LocalCluster(
            n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def _windows(text: str) -> list[tuple[float, float]]:
    try:
        return [
            (float(a), float(b)) for a, b in (w.split(",") for w in text.split(";") if w.strip())
        ]
    except ValueError as exc:
        raise InputError(
            f"--windows must look like '10,15;35,45'; got {text!r}", argument="windows"
        ) from exc


def _progress(fraction: float) -> None:
    print(f"\r{100 * fraction:5.1f} %", end="\n" if fraction >= 1 else "", flush=True)


def _write_summary(out: Path, data: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "summary.json.tmp"
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    tmp.replace(out / "summary.json")


def _ensemble(scenario, gains, executor, out: Path, resume: bool, **kw) -> dict:
    import numpy as np

    from .studies.ensembles import run_ensemble

    st = run_ensemble(
        scenario,
        gains,
        executor=executor,
        checkpoint=out / "blocks",
        resume=resume,
        progress=_progress,
        **kw,
    )
    np.savez_compressed(
        out / "statistics.npz",
        t=st.t,
        **{f"mean_{k}": v for k, v in st.mean.items()},
        **{f"std_{k}": v for k, v in st.std.items()},
    )
    return {
        "kind": "ensemble",
        "n_paths": st.n_paths,
        "seed_entropy": str(st.seed_entropy),
        "dt": st.dt,
        "windows": window_rows(st) if st.windows else [],
    }


def window_rows(st) -> list[dict]:
    """The ensemble's window table of ``e`` (JSON-friendly)."""
    return st.window_table("e")


def _cmd_ensemble(args) -> int:
    from .cli import _load, _read_gains

    cfg, example = _load(args)
    gains = _read_gains(args.gains, example)
    with _executor(args) as executor:
        summary = _ensemble(
            cfg.scenario,
            gains,
            executor,
            args.out,
            args.resume,
            eid=not args.no_eid,
            t_final=args.t_final,
            dt=args.dt,
            n_paths=args.paths,
            seed=args.seed,
            windows=_windows(args.windows),
            block_size=args.block_size,
        )
    _write_summary(args.out, summary)
    print(f"wrote blocks/, statistics.npz and summary.json to {args.out}")
    return 0


def _read_study(path: Path) -> dict:
    from .config import ConfigError

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"cannot read study file {path}: {exc}", argument="file") from exc
    unknown = set(data) - {"study", "uncertainty"}
    study = data.get("study")
    if unknown or not isinstance(study, dict):
        raise ConfigError(
            f"{path}: needs a [study] table (and optionally [uncertainty]); "
            f"unknown tables {sorted(unknown)}",
            argument="file",
        )
    bad = set(study) - _STUDY_KEYS
    if bad:
        raise ConfigError(
            f"{path}: unknown [study] keys {sorted(bad)}; allowed {sorted(_STUDY_KEYS)}",
            argument="file",
        )
    if study.get("kind") not in ("robustness", "ensemble"):
        raise ConfigError(
            f"{path}: [study] kind must be 'robustness' or 'ensemble'", argument="kind"
        )
    return data


def _cmd_study(args) -> int:
    from .cli import _read_gains
    from .config import ConfigError, load_config

    data = _read_study(args.file)
    study: dict = dict(data["study"])
    kind = study.pop("kind")
    if ("example" in study) == ("scenario" in study):
        raise ConfigError("[study] needs exactly one of example or scenario", argument="scenario")
    example = None
    scenario: Scenario
    if "example" in study:
        if study.pop("example") != "f18":
            raise ConfigError("[study] example must be 'f18'", argument="example")
        from .examples import f18

        example = f18()
        scenario = example
    else:
        scenario = load_config(args.file.parent / study.pop("scenario")).scenario
    gains = _read_gains(str(study.pop("gains", "paper")), example)
    windows = [tuple(w) for w in study.pop("windows", [])]
    with _executor(args) as executor:
        if kind == "ensemble":
            if "uncertainty" in data:
                raise ConfigError("an ensemble study takes no [uncertainty]", argument="file")
            summary = _ensemble(
                scenario, gains, executor, args.out, args.resume, windows=windows, **study
            )
        else:
            summary = _robustness(
                scenario, gains, data.get("uncertainty", {}), windows, executor, args, study
            )
    _write_summary(args.out, summary)
    print(f"wrote summary.json and blocks/ to {args.out}")
    return 0


def _robustness(scenario, gains, uncertainty: dict, windows, executor, args, study) -> dict:
    import matplotlib

    from .config import ConfigError

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plots.robustness import plot_robustness
    from .studies.robustness import PlantUncertainty, robustness_study

    try:
        u = PlantUncertainty(**uncertainty)
    except TypeError as exc:
        raise ConfigError(f"[uncertainty]: {exc}", argument="uncertainty") from exc
    res = robustness_study(
        scenario,
        gains,
        u,
        windows=windows,
        executor=executor,
        checkpoint=args.out / "blocks",
        resume=args.resume,
        progress=_progress,
        **study,
    )
    cplt = plot_robustness(res)
    cplt.figure.savefig(args.out / "robustness.png", dpi=110)  # fitted by plot_robustness
    plt.close(cplt.figure)
    return {"kind": "robustness", **res.summary()}

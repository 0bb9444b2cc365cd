"""``eidmrc ensemble`` and ``eidmrc study``: long runs on one machine or a Dask cluster.

Hooked into :mod:`eidmrc_toolbox.cli` by :func:`add_subcommands`. Both commands
write into ``--out``: the checkpoint folder ``blocks/`` (resume an interrupted
run with ``--resume``), ``summary.json``, ``statistics.npz`` (ensemble) or
``robustness.png`` (robustness study), each file written to a temporary name
and renamed. An existing ``--out`` is refused, unless ``--resume`` is given and
it holds a run (``blocks/manifest.json``; the same run, or the checkpoint
refuses it) or ``--force`` is given: the new run is then made in a temporary
folder beside it, which replaces the old one only once complete (an
interrupted ``--force`` run leaves the old result untouched). A new ``--out``
is filled in place, so an interrupted run can be resumed. A study without
``seed`` draws fresh entropy; ``--resume`` reuses the one recorded in its
manifest. ``--workers N`` starts a local Dask cluster of ``N`` worker processes
for the run; ``--scheduler ADDRESS`` uses a running cluster; neither runs
serially.

A study file is TOML::

    [study]
    kind = "robustness"        # or "ensemble"
    example = "f18"            # or scenario = "f18.toml"
    gains = "paper"            # (example only) or a gains JSON file (from `eidmrc design`)
    seed = 1                   # default: fresh entropy, recorded (reused by --resume)
    n_samples = 200            # robustness: samples (and paths_per_sample); ensemble: n_paths
    block_size = 25
    windows = [[10.0, 15.0], [35.0, 45.0]]
    t_final = 20.0
    dt = 1e-3

    [uncertainty]              # robustness only: PlantUncertainty fields
    actuator = 0.01
    A = 0.05
    period = 0.01

Relative file names (``scenario``, ``gains``) are relative to the study file's
folder, not the current one. Keys are checked per kind: ``kind`` and
``example`` or ``scenario``, then ``gains``, ``seed``, ``block_size``,
``windows``, ``t_final``, ``dt``, ``eid``, ``noise``, ``method``; an ensemble
adds ``n_paths``, a robustness study ``n_samples`` and ``paths_per_sample``
and the ``[uncertainty]`` keys ``A``, ``B1``, ``AS``, ``actuator``, ``period``,
``disturbance``, ``distribution``. Anything else, or a value of the wrong
type, is an error naming the key (exit status 2).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ._files import atomic_file
from .errors import InputError

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = ["add_subcommands"]

_COMMON_KEYS = {
    "kind",
    "example",
    "scenario",
    "gains",
    "seed",
    "block_size",
    "windows",
    "t_final",
    "dt",
    "eid",
    "noise",
    "method",
}
_STUDY_KEYS = {
    "ensemble": _COMMON_KEYS | {"n_paths"},
    "robustness": _COMMON_KEYS | {"n_samples", "paths_per_sample"},
}
_UNCERTAINTY_KEYS = ("A", "B1", "AS", "actuator", "period", "disturbance", "distribution")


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
    again = p.add_mutually_exclusive_group()
    again.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out (default: refuse a used folder)",
    )
    again.add_argument(
        "--force",
        action="store_true",
        help="replace an existing --out once the new run is complete (default: refuse)",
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
    from ._json import json_ready
    from .cli import _write_file_atomic

    # strict JSON: a non-finite float is "inf" / "nan", as everywhere in the toolbox
    _write_file_atomic(
        out / "summary.json", json.dumps(json_ready(data), indent=2, allow_nan=False) + "\n"
    )


@contextlib.contextmanager
def _output_folder(args) -> Iterator[Path]:
    """The folder a study writes into: ``--out`` itself, or a stage that replaces it (--force)."""
    from .cli import _check_target, _staged_folder

    out: Path = args.out
    if out.exists() and out.is_dir() and args.resume:
        if not (out / "blocks" / "manifest.json").is_file():
            raise InputError(
                f"--out {out} holds no run to resume (no blocks/manifest.json); --resume "
                "continues an interrupted run in its own folder",
                argument="out",
            )
        yield out
        return
    if out.exists() and args.force:
        with _staged_folder(out, force=True) as stage:  # replaces out only on success
            yield stage
        return
    if out.exists() and out.is_dir():
        raise InputError(
            f"--out {out} already exists; use --resume to continue the run in it or --force "
            "to replace it",
            argument="out",
        )
    _check_target(out, folder=True, force=False)  # a file, or a file among its parents
    yield out  # new: filled in place, so that an interrupted run can be resumed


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
    with atomic_file(out / "statistics.npz") as f:
        np.savez_compressed(
            f,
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
    windows = _windows(args.windows)
    with _output_folder(args) as out, _executor(args) as executor:
        summary = _ensemble(
            cfg.scenario,
            gains,
            executor,
            out,
            args.resume,
            eid=not args.no_eid,
            t_final=args.t_final,
            dt=args.dt,
            n_paths=args.paths,
            seed=args.seed,
            windows=windows,
            block_size=args.block_size,
        )
        _write_summary(out, summary)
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
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"cannot read study file {path}: {exc}", argument="file") from exc
    unknown = set(data) - {"study", "uncertainty"}
    study = data.get("study")
    if unknown or not isinstance(study, dict):
        raise ConfigError(
            f"{path}: needs a [study] table (and optionally [uncertainty]); "
            f"unknown tables {sorted(unknown)}",
            argument="file",
        )
    kind = study.get("kind")
    if kind not in _STUDY_KEYS:
        raise ConfigError(
            f"{path}: [study] kind must be 'robustness' or 'ensemble'; got {kind!r}",
            argument="kind",
        )
    bad = set(study) - _STUDY_KEYS[kind]
    if bad:
        raise ConfigError(
            f"{path}: unknown [study] keys {sorted(bad)} for kind = {kind!r}; allowed "
            f"{sorted(_STUDY_KEYS[kind])}",
            argument=sorted(bad)[0],
        )
    for key in ("example", "scenario", "gains"):
        if key in study and not isinstance(study[key], str):
            raise ConfigError(
                f"{path}: [study] {key} must be a string; got {study[key]!r}", argument=key
            )
    if "uncertainty" in data:
        unc = data["uncertainty"]
        if kind == "ensemble":
            raise ConfigError(f"{path}: an ensemble study takes no [uncertainty]", argument="file")
        if not isinstance(unc, dict):
            raise ConfigError(
                f"{path}: uncertainty must be a table [uncertainty]; got {unc!r}",
                argument="uncertainty",
            )
        bad = set(unc) - set(_UNCERTAINTY_KEYS)
        if bad:
            raise ConfigError(
                f"{path}: unknown [uncertainty] keys {sorted(bad)}; allowed "
                f"{list(_UNCERTAINTY_KEYS)}",
                argument="uncertainty",
            )
    return data


def _recorded_seed(out: Path):
    """The entropy in ``out``'s manifest, as a seed (``None`` if there is none)."""
    from .studies.checkpoint import read_manifest

    if not (out / "blocks" / "manifest.json").is_file():
        return None
    entropy = read_manifest(out / "blocks").get("seed_entropy")
    try:
        return int(entropy)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None


def _cmd_study(args) -> int:
    from .cli import _read_gains
    from .config import ConfigError, load_config

    data = _read_study(args.file)
    study: dict = dict(data["study"])
    kind = study.pop("kind")
    if ("example" in study) == ("scenario" in study):
        raise ConfigError("[study] needs exactly one of example or scenario", argument="scenario")
    here = args.file.parent  # file names in the study are relative to it
    example = None
    scenario: Scenario
    if "example" in study:
        if study.pop("example") != "f18":
            raise ConfigError("[study] example must be 'f18'", argument="example")
        from .examples import f18

        example = f18()
        scenario = example
    else:
        scenario = load_config(here / study.pop("scenario")).scenario
    spec = study.pop("gains", "paper")
    if spec == "paper" and example is None:
        raise ConfigError(
            "[study] gains = 'paper' needs example = 'f18'; with a scenario file give a gains "
            "JSON file",
            argument="gains",
        )
    gains = _read_gains(spec if spec == "paper" else str(here / spec), example)
    windows = study.pop("windows", [])
    if args.resume and "seed" not in study:  # a seedless run drew fresh entropy: reuse it
        seed = _recorded_seed(args.out)
        if seed is not None:
            study["seed"] = seed
    uncertainty = None
    if kind == "robustness":
        from .studies.robustness import PlantUncertainty

        uncertainty = PlantUncertainty(**data.get("uncertainty", {}))  # keys checked
    with _output_folder(args) as out, _executor(args) as executor:
        if kind == "ensemble":
            summary = _ensemble(
                scenario, gains, executor, out, args.resume, windows=windows, **study
            )
        else:
            summary = _robustness(
                scenario, gains, uncertainty, windows, executor, out, args.resume, study
            )
        _write_summary(out, summary)
    print(f"wrote summary.json and blocks/ to {args.out}")
    return 0


def _robustness(scenario, gains, uncertainty, windows, executor, out: Path, resume, study) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plots.robustness import plot_robustness
    from .studies.robustness import robustness_study

    res = robustness_study(
        scenario,
        gains,
        uncertainty,
        windows=windows,
        executor=executor,
        checkpoint=out / "blocks",
        resume=resume,
        progress=_progress,
        **study,
    )
    cplt = plot_robustness(res)
    with atomic_file(out / "robustness.png") as f:
        cplt.figure.savefig(f, format="png", dpi=110)  # fitted by plot_robustness
    plt.close(cplt.figure)
    return {"kind": "robustness", **res.summary()}

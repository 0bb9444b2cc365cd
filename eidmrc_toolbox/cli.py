"""The ``eidmrc`` command line: reproduce, design, simulate, check, example-config.

Exit status: 0 on success, 2 for bad input (arguments, scenario and gains files,
output paths), 3 when a design is infeasible or fails verification, 1 for
anything else, 130 when interrupted. Errors are one line on stderr, never a
traceback (``--traceback`` shows it for an unexpected error).

Outputs are written atomically and only after success: a file goes to a
temporary file beside it that is then renamed over the target; a folder is
filled as a temporary folder beside it that then takes its place. A failed or
interrupted command leaves the earlier result untouched, and an existing
result is replaced only with ``--force``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from . import __version__
from ._files import write_atomic
from .errors import EidMrcError, InfeasibleDesignError, InputError, VerificationError

if TYPE_CHECKING:
    from .config import ScenarioConfig
    from .gains import Gains

__all__ = ["build_parser", "main"]

EXIT_OK, EXIT_ERROR, EXIT_INPUT, EXIT_DESIGN, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

# The parser is built from these copies, and the commands import the toolbox (and
# numpy) inside, so that `eidmrc --help` loads neither python-control nor cvxpy nor
# matplotlib (tests/test_cli.py checks that the copies match the originals).
REPRODUCE_GAIN_SETS = ["all", "both", "paper", "design", "margin"]  # reproduce.GAIN_SETS
SIMULATION_METHODS = ["exponential", "exponential-euler", "euler"]  # integrators.METHODS


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors name the command and exit with status 2."""

    def error(self, message: str) -> NoReturn:
        self.print_usage(sys.stderr)
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message}\n")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number; got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer; got {text}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer; got {text}")
    return value


def _common(p: argparse.ArgumentParser, *, output: bool = True) -> None:
    p.add_argument("--quiet", "-q", action="store_true", help="print only errors (default: off)")
    if output:
        p.add_argument(
            "--force",
            action="store_true",
            help="replace an existing output (default: refuse to overwrite)",
        )


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scenario",
        nargs="?",
        help="scenario TOML file (see `eidmrc example-config`); default: none, give --example",
    )
    p.add_argument(
        "--example",
        choices=["f18"],
        help="use a built-in example instead of a file (default: none)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``eidmrc`` (exposed for documentation and tests).

    Returns
    -------
    argparse.ArgumentParser
        With the sub-commands ``reproduce``, ``design``, ``simulate``,
        ``check`` and ``example-config``; usage errors exit with status 2.
    """
    parser = _Parser(
        prog="eidmrc",
        description="EID-based modified repetitive control toolbox.",
        epilog="Exit status: 0 success, 2 bad input, 3 infeasible design, 1 other error.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument(
        "--traceback",
        action="store_true",
        help="show the Python traceback of an unexpected error (default: one line)",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    rep = sub.add_parser("reproduce", help="reproduce the paper's figures and summary")
    rep.add_argument("example", choices=["f18"], help="the example to reproduce")
    rep.add_argument("--out", required=True, type=Path, help="output folder (required)")
    rep.add_argument(
        "--gains",
        choices=REPRODUCE_GAIN_SETS,
        default="all",
        help="gain sets to run: paper, design (LMI), margin (Riccati), both (paper and design) "
        "or all three (default: all)",
    )
    rep.add_argument(
        "--quick", action="store_true", help="20 s horizon, dt = 1e-3 (default: the paper's 60 s)"
    )
    rep.add_argument(
        "--dt", type=_positive_float, default=None, help="integration step in s (default: 1e-4)"
    )
    rep.add_argument("--seed", type=_seed, default=2019, help="root seed (default: 2019)")
    _common(rep)

    des = sub.add_parser("design", help="design Ko, Km, L (Theorem 3.1) and write them as JSON")
    _scenario_arg(des)
    des.add_argument("--out", type=Path, help="gains JSON file (default: print to stdout)")
    des.add_argument(
        "--formulation",
        choices=["exact", "paper"],
        help="LMI formulation (default: the file's [design] table, else exact)",
    )
    des.add_argument(
        "--objective",
        help="design objective, see design_eid_mrc (default: the file's, else feasibility)",
    )
    des.add_argument(
        "--solver", help="cvxpy solver name or auto (default: the file's, else auto: by size)"
    )
    _common(des)

    sim = sub.add_parser("simulate", help="simulate the loop; write arrays, summary and plots")
    _scenario_arg(sim)
    sim.add_argument(
        "--gains",
        required=True,
        help="gains JSON (from `eidmrc design`) or 'paper' for the example's (required)",
    )
    sim.add_argument("--out", required=True, type=Path, help="output folder (required)")
    sim.add_argument(
        "--no-eid", action="store_true", help="u = ue, no EID compensation (default: with EID)"
    )
    sim.add_argument(
        "--dt", type=_positive_float, default=1e-4, help="integration step in s (default: 1e-4)"
    )
    sim.add_argument(
        "--paths", type=_positive_int, default=1, help="Monte Carlo paths (default: 1)"
    )
    sim.add_argument(
        "--seed", type=_seed, default=None, help="root seed (default: fresh entropy, recorded)"
    )
    sim.add_argument(
        "--t-final",
        type=_positive_float,
        default=None,
        help="horizon in s (default: the scenario's t_final)",
    )
    sim.add_argument(
        "--method",
        choices=SIMULATION_METHODS,
        default="exponential",
        help="integration method (default: exponential, exact noise statistics at any step)",
    )
    _common(sim)

    chk = sub.add_parser("check", help="frequency-domain checks (and stability, given gains)")
    _scenario_arg(chk)
    chk.add_argument("--out", required=True, type=Path, help="output folder (required)")
    chk.add_argument(
        "--gains",
        help="gains JSON or 'paper': adds the delay-spectrum analysis (default: none)",
    )
    chk.add_argument(
        "--quick", action="store_true", help="coarser frequency grids (default: 2000 points)"
    )
    _common(chk)

    ex = sub.add_parser("example-config", help="print a built-in example as a scenario TOML")
    ex.add_argument("example", choices=["f18"], help="the example to print")

    from .study_cli import add_subcommands  # ensemble, study (E12)

    add_subcommands(sub)
    return parser


# ------------------------------------------------------------------ outputs --
def _check_target(path: Path, *, folder: bool, force: bool) -> Path:
    """Refuse an output path that cannot be written or would replace a result without --force."""
    name = "--out"
    parent = path.parent
    for ancestor in (parent, *parent.parents):
        if ancestor.exists():
            if not ancestor.is_dir():
                raise InputError(
                    f"{name} {path}: {ancestor} is a file, not a folder", argument="out"
                )
            break
    if path.exists():
        if folder and not path.is_dir():
            raise InputError(
                f"{name} {path} is an existing file; an output folder is needed", argument="out"
            )
        if not folder and path.is_dir():
            raise InputError(
                f"{name} {path} is a folder; a JSON file name is needed", argument="out"
            )
        if not force:
            raise InputError(
                f"{name} {path} already exists; use --force to replace it", argument="out"
            )
        if folder and _holds_cwd(path):
            raise InputError(
                f"{name} {path} is the current folder or one of its parents; it cannot be "
                "replaced while in use: choose another output folder",
                argument="out",
            )
    return path


def _holds_cwd(path: Path) -> bool:
    """Whether ``path`` is the current folder or one of its ancestors."""
    try:
        here, target = Path.cwd().resolve(), path.resolve()
    except OSError:  # the current folder was deleted
        return False
    return target == here or target in here.parents


@contextlib.contextmanager
def _staged_folder(path: Path, *, force: bool) -> Iterator[Path]:
    """A temporary folder beside ``path`` that replaces it only if the block succeeds."""
    _check_target(path, folder=True, force=force)
    path.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent))
    try:
        yield stage
        if path.exists():  # only with --force (checked above)
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            os.replace(path, old / path.name)
            os.replace(stage, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(stage, path)
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)


def _write_file_atomic(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to a temporary file beside ``path``, then rename it over ``path``."""
    write_atomic(path, text.encode("utf-8"))


def _json_text(data: dict) -> str:
    return json.dumps(data, indent=2) + "\n"


class _Out:
    """Where a command prints progress: stdout, or nowhere with --quiet."""

    def __init__(self, quiet: bool):
        self.quiet = quiet

    def __call__(self, line: str) -> None:
        if not self.quiet:
            print(line, flush=True)


# ----------------------------------------------------------------- commands --
def _load(args) -> tuple[ScenarioConfig, Any]:
    """The scenario of a command: a file, or a built-in example (with its extras)."""
    from .config import ScenarioConfig, load_config

    if (args.scenario is None) == (args.example is None):
        raise InputError("give either a scenario file or --example f18", argument="scenario")
    if args.example:
        from .examples import f18

        ex = f18()
        return ScenarioConfig(ex, ex.paper_parameters.as_kwargs()), ex
    return load_config(args.scenario), None


def _read_gains(spec: str, example) -> Gains:
    from .config import load_gains

    if spec == "paper":
        if example is None:
            raise InputError("--gains paper needs --example", argument="gains")
        return example.paper_gains
    return load_gains(spec)


def _cmd_reproduce(args) -> int:
    # files only, drawn in forked processes: the Agg backend, without importing matplotlib here
    if "matplotlib" in sys.modules:
        import matplotlib

        matplotlib.use("Agg")
    else:
        os.environ["MPLBACKEND"] = "Agg"
    from .reproduce import reproduce_f18

    out = _Out(args.quiet)
    with _staged_folder(args.out, force=args.force) as stage:
        summary = reproduce_f18(
            stage,
            gains=args.gains,
            quick=args.quick,
            dt=args.dt,
            seed=args.seed,
            progress=out,
        )
    for label, gs in summary["gain_sets"].items():
        for mode in ("with_eid", "without_eid"):
            rows = gs["tracking_error"][mode]
            text = ", ".join(
                f"[{r['window'][0]:g}, {r['window'][1]:g}]: "
                + "/".join(f"{v:.3g}" for v in r["rms"])
                for r in rows
            )
            out(f"{label:>6} {mode:<11} RMS e  {text}")
    out(f"wrote {args.out / 'summary.json'} and figures under {args.out}")
    return EXIT_OK


def _cmd_design(args) -> int:
    from .design.designer import design_eid_mrc

    if args.out is not None:
        _check_target(args.out, folder=False, force=args.force)
    cfg, _ = _load(args)
    kwargs = dict(cfg.design)
    for key in ("formulation", "objective", "solver"):
        if getattr(args, key) is not None:
            kwargs[key] = getattr(args, key)
    sc = cfg.scenario
    res = design_eid_mrc(sc.plant, sc.mrc, sc.eid, tracking=sc.tracking, **kwargs)
    if not res.success:  # only reachable with raise_on_failure = false in the file
        # Nothing is written: an earlier good gains file must survive a failed design.
        sys.stderr.write(_json_text({"design": res.summary()}))
        print(f"eidmrc: design failed: status {res.status}; nothing written", file=sys.stderr)
        return EXIT_DESIGN
    text = _json_text({"gains": res.gains.as_dict(), "design": res.summary()})
    if args.out is None:
        sys.stdout.write(text)
    else:
        _write_file_atomic(args.out, text)
        _Out(args.quiet)(f"wrote {args.out}")
    return EXIT_OK


def _cmd_simulate(args) -> int:
    import matplotlib.pyplot as plt
    import numpy as np

    from .plots.time import plot_control, plot_tracking, plot_tracking_error
    from .reproduce import window_summary
    from .simulate import simulate

    _check_target(args.out, folder=True, force=args.force)
    cfg, example = _load(args)
    gains = _read_gains(args.gains, example)
    res = simulate(
        cfg.scenario,
        gains,
        eid=not args.no_eid,
        t_final=args.t_final,
        dt=args.dt,
        n_paths=args.paths,
        seed=args.seed,
        method=args.method,
    )
    with _staged_folder(args.out, force=args.force) as stage:
        arrays: dict[str, Any] = {name: res.signal(name) for name in res.fields}
        np.savez_compressed(stage / "simulation.npz", t=res.t, **arrays)
        t_end = float(res.t[-1])
        windows = [(a, a + (t_end / 6)) for a in np.linspace(0, t_end, 7)[:-1]]
        summary = {
            "eid": res.eid,
            "dt": res.dt,
            "method": res.method,
            "paths": res.n_paths,
            "seed_entropy": res.seed_entropy,
            "tracking_error": window_summary(res, windows),
        }
        (stage / "summary.json").write_text(_json_text(summary), encoding="utf-8")
        for name, fn in (
            ("tracking", plot_tracking),
            ("tracking_error", plot_tracking_error),
            ("control", plot_control),
        ):
            fig = fn(res).figure
            fig.savefig(stage / f"{name}.png", dpi=110)  # laid out by the figure's engine
            plt.close(fig)
    _Out(args.quiet)(f"wrote simulation.npz, summary.json and plots to {args.out}")
    return EXIT_OK


def _cmd_check(args) -> int:
    from .frequency_report import summary_text, write_frequency_report

    _check_target(args.out, folder=True, force=args.force)
    cfg, example = _load(args)
    gains = None if args.gains is None else _read_gains(args.gains, example)  # fail early
    out = _Out(args.quiet)
    kw = {"points": 400} if args.quick else {}
    with _staged_folder(args.out, force=args.force) as stage:
        out(summary_text(write_frequency_report(cfg.scenario, stage, **kw)))
        if gains is not None:
            from .closed_loop import closed_loop
            from .spectrum import delay_independent_check, delay_spectrum

            sc = cfg.scenario
            cl = closed_loop(sc.plant, sc.mrc, sc.eid, gains, tracking=sc.tracking)
            spec = delay_spectrum(cl, strict=False)
            di = delay_independent_check(cl)
            stability = {
                "spectral_abscissa": float(spec.abscissa),
                "converged": bool(spec.converged),
                "rightmost_roots": [[float(z.real), float(z.imag)] for z in spec.roots[:6]],
                "stable_for_all_delays": bool(di.stable_for_all_delays),
                "delay_independent_peak": float(di.peak),
            }
            (stage / "stability.json").write_text(_json_text(stability), encoding="utf-8")
            out(
                f"spectral abscissa {spec.abscissa:.6g}; stable for all delays: "
                f"{di.stable_for_all_delays}"
            )
    out(f"wrote frequency checks to {args.out}")
    return EXIT_OK


def _cmd_example_config(args) -> int:
    from .config import scenario_to_toml
    from .examples import f18

    ex = f18()
    sys.stdout.write(scenario_to_toml(ex, ex.paper_parameters.as_kwargs()))
    return EXIT_OK


_COMMANDS = {
    "reproduce": _cmd_reproduce,
    "design": _cmd_design,
    "simulate": _cmd_simulate,
    "check": _cmd_check,
    "example-config": _cmd_example_config,
}


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``eidmrc`` console script.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status (see the module docstring).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (2), --help and --version (0)
        return exc.code if isinstance(exc.code, int) else EXIT_INPUT
    try:
        handler = _COMMANDS.get(args.command) or args.handler  # studies set a handler
        return handler(args)
    except (InfeasibleDesignError, VerificationError) as exc:
        print(f"eidmrc: design failed: {_one_line(exc)}", file=sys.stderr)
        return EXIT_DESIGN
    except InputError as exc:  # config.ConfigError too
        print(f"eidmrc: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:  # the file system: permissions, full disk, a vanished folder
        where = f" {exc.filename}" if exc.filename else ""
        reason = exc.strerror or _one_line(exc)
        print(f"eidmrc: error:{where}: {reason}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("eidmrc: interrupted; earlier results are untouched", file=sys.stderr)
        return EXIT_INTERRUPTED
    except EidMrcError as exc:
        print(f"eidmrc: {type(exc).__name__}: {_one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except Exception as exc:
        if args.traceback:
            raise
        print(
            f"eidmrc: internal error: {type(exc).__name__}: {_one_line(exc)} "
            "(rerun with --traceback and report it)",
            file=sys.stderr,
        )
        return EXIT_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

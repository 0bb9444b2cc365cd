"""The ``eidmrc`` command line: reproduce, design, simulate, check, example-config.

Exit status: 0 on success, 2 for bad input (arguments, scenario files),
3 when a design is infeasible or fails verification, 1 for anything else.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .config import ConfigError, ScenarioConfig, load_config, scenario_to_toml
from .errors import EidMrcError, InfeasibleDesignError, InputError, VerificationError
from .gains import Gains
from .integrators import METHODS

__all__ = ["build_parser", "main"]

EXIT_OK, EXIT_ERROR, EXIT_INPUT, EXIT_DESIGN = 0, 1, 2, 3


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", help="scenario TOML file (see `eidmrc example-config`)")
    p.add_argument("--example", choices=["f18"], help="use a built-in example instead of a file")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``eidmrc`` (exposed for documentation and tests)."""
    parser = argparse.ArgumentParser(
        prog="eidmrc", description="EID-based modified repetitive control toolbox."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    rep = sub.add_parser("reproduce", help="reproduce the paper's figures and summary")
    rep.add_argument("example", choices=["f18"])
    rep.add_argument("--out", required=True, type=Path, help="output folder")
    rep.add_argument("--gains", choices=["both", "paper", "design"], default="both")
    rep.add_argument("--quick", action="store_true", help="20 s horizon, dt = 1e-3")
    rep.add_argument("--dt", type=float, default=None)
    rep.add_argument("--seed", type=int, default=2019)

    des = sub.add_parser("design", help="design Ko, Km, L (Theorem 3.1) and write them as JSON")
    _scenario_arg(des)
    des.add_argument("--out", type=Path, help="gains JSON file (default: print)")
    des.add_argument("--formulation", choices=["exact", "paper"])
    des.add_argument("--objective", help="design objective (see design_eid_mrc)")
    des.add_argument("--solver", help="cvxpy solver name (default CLARABEL)")

    sim = sub.add_parser("simulate", help="simulate the loop; write arrays, summary and plots")
    _scenario_arg(sim)
    sim.add_argument(
        "--gains",
        required=True,
        help="gains JSON (from `eidmrc design`) or 'paper' for the example's",
    )
    sim.add_argument("--out", required=True, type=Path)
    sim.add_argument("--no-eid", action="store_true", help="u = ue (no EID compensation)")
    sim.add_argument("--dt", type=float, default=1e-4)
    sim.add_argument("--paths", type=int, default=1)
    sim.add_argument("--seed", type=int, default=None)
    sim.add_argument("--t-final", type=float, default=None)
    sim.add_argument("--method", choices=list(METHODS), default="exponential")

    chk = sub.add_parser("check", help="frequency-domain checks (and stability, given gains)")
    _scenario_arg(chk)
    chk.add_argument("--out", required=True, type=Path)
    chk.add_argument("--gains", help="gains JSON or 'paper': adds the delay-spectrum analysis")
    chk.add_argument("--quick", action="store_true", help="coarser frequency grids")

    ex = sub.add_parser("example-config", help="print a built-in example as a scenario TOML")
    ex.add_argument("example", choices=["f18"])
    return parser


def _load(args) -> tuple[ScenarioConfig, Any]:
    """The scenario of a command: a file, or a built-in example (with its extras)."""
    if (args.scenario is None) == (args.example is None):
        raise InputError("give either a scenario file or --example f18", argument="scenario")
    if args.example:
        from .examples import f18

        ex = f18()
        return ScenarioConfig(ex, ex.paper_parameters.as_kwargs()), ex
    return load_config(args.scenario), None


def _read_gains(spec: str, example) -> Gains:
    if spec == "paper":
        if example is None:
            raise InputError("--gains paper needs --example", argument="gains")
        return example.paper_gains
    path = Path(spec)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read gains JSON {path}: {exc}", argument="gains") from exc
    data = data.get("gains", data) if isinstance(data, dict) else data
    if not isinstance(data, dict) or not {"Ko", "Km", "L"} <= set(data):
        raise ConfigError(f"{path} must hold Ko, Km and L", argument="gains")
    return Gains(Ko=data["Ko"], Km=data["Km"], L=data["L"])


def _write_json(path: Path | None, data: dict) -> None:
    text = json.dumps(data, indent=2) + "\n"
    if path is None:
        sys.stdout.write(text)
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        print(f"wrote {path}")


def _cmd_reproduce(args) -> int:
    from .reproduce import reproduce_f18

    if args.dt is not None and args.dt <= 0:
        raise InputError(f"--dt must be positive; got {args.dt}", argument="dt")
    summary = reproduce_f18(
        args.out,
        gains=args.gains,
        quick=args.quick,
        dt=args.dt,
        seed=args.seed,
        progress=lambda line: print(line, flush=True),
    )
    for label, gs in summary["gain_sets"].items():
        for mode in ("with_eid", "without_eid"):
            rows = gs["tracking_error"][mode]
            text = ", ".join(
                f"[{r['window'][0]:g}, {r['window'][1]:g}]: "
                + "/".join(f"{v:.3g}" for v in r["rms"])
                for r in rows
            )
            print(f"{label:>6} {mode:<11} RMS e  {text}")
    print(f"wrote {args.out / 'summary.json'} and figures under {args.out}")
    return EXIT_OK


def _cmd_design(args) -> int:
    from .design.designer import design_eid_mrc

    cfg, _ = _load(args)
    kwargs = dict(cfg.design)
    for key in ("formulation", "objective", "solver"):
        if getattr(args, key) is not None:
            kwargs[key] = getattr(args, key)
    sc = cfg.scenario
    res = design_eid_mrc(sc.plant, sc.mrc, sc.eid, tracking=sc.tracking, **kwargs)
    if not res.success:  # only reachable with raise_on_failure = false in the file
        _write_json(args.out, {"design": res.summary()})
        print(f"eidmrc: design failed: status {res.status}", file=sys.stderr)
        return EXIT_DESIGN
    _write_json(args.out, {"gains": res.gains.as_dict(), "design": res.summary()})
    return EXIT_OK


def _cmd_simulate(args) -> int:
    import matplotlib.pyplot as plt

    from .plots.time import plot_control, plot_tracking, plot_tracking_error
    from .reproduce import window_summary
    from .simulate import simulate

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
    args.out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        args.out / "simulation.npz", **{name: res.signal(name) for name in res.fields}, t=res.t
    )
    t_end = float(res.t[-1])
    windows = [(a, a + (t_end / 6)) for a in np.linspace(0, t_end, 7)[:-1]]
    _write_json(
        args.out / "summary.json",
        {
            "eid": res.eid,
            "dt": res.dt,
            "method": res.method,
            "paths": res.n_paths,
            "seed_entropy": res.seed_entropy,
            "tracking_error": window_summary(res, windows),
        },
    )
    for name, fn in (
        ("tracking", plot_tracking),
        ("tracking_error", plot_tracking_error),
        ("control", plot_control),
    ):
        fig = fn(res).figure
        fig.savefig(args.out / f"{name}.png", dpi=110, bbox_inches="tight")
        plt.close(fig)
    print(f"wrote simulation.npz, summary.json and plots to {args.out}")
    return EXIT_OK


def _cmd_check(args) -> int:
    from .frequency_report import write_frequency_report

    cfg, example = _load(args)
    kw = {"points": 400} if args.quick else {}
    summary = write_frequency_report(cfg.scenario, args.out, **kw)
    if args.gains:
        from .closed_loop import closed_loop
        from .spectrum import delay_independent_check, delay_spectrum

        sc = cfg.scenario
        cl = closed_loop(
            sc.plant, sc.mrc, sc.eid, _read_gains(args.gains, example), tracking=sc.tracking
        )
        spec = delay_spectrum(cl, strict=False)
        di = delay_independent_check(cl)
        summary = {
            "frequency": summary,
            "stability": {
                "spectral_abscissa": float(spec.abscissa),
                "converged": bool(spec.converged),
                "rightmost_roots": [[float(z.real), float(z.imag)] for z in spec.roots[:6]],
                "stable_for_all_delays": bool(di.stable_for_all_delays),
                "delay_independent_peak": float(di.peak),
            },
        }
        _write_json(args.out / "stability.json", summary["stability"])
        print(
            f"spectral abscissa {spec.abscissa:.6g}; stable for all delays: "
            f"{di.stable_for_all_delays}"
        )
    print(f"wrote frequency checks to {args.out}")
    return EXIT_OK


def _cmd_example_config(args) -> int:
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


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``eidmrc`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _COMMANDS[args.command](args)
    except (InfeasibleDesignError, VerificationError) as exc:
        print(f"eidmrc: design failed: {exc}", file=sys.stderr)
        return EXIT_DESIGN
    except InputError as exc:
        print(f"eidmrc: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except EidMrcError as exc:
        print(f"eidmrc: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

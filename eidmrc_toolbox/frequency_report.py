"""Frequency-domain report of a scenario: Bode and trade-off PNGs plus a JSON summary.

Run as ``python -m eidmrc_toolbox.frequency_report --out DIR [--quick]`` for the
paper's F-18 scenario, or call :func:`write_frequency_report` with any
:class:`~eidmrc_toolbox.scenario.Scenario`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import control
import matplotlib.pyplot as plt
import numpy as np

from .eid import eid_estimator
from .errors import InputError
from .examples.f18 import F18Scenario, f18
from .frequency import cutoff_tradeoff, harmonic_precision
from .mrc import MAX_PADE_ORDER, PADE_TOL, pade_order, pade_validity
from .plots.frequency import (
    plot_cutoff_tradeoff,
    plot_eid_filter,
    plot_internal_model,
    plot_lowpass,
)
from .scenario import Scenario

__all__ = ["main", "summary_text", "write_frequency_report"]

FILES = {
    "mrc_bode": "mrc_bode.png",
    "eid_filter_bode": "eid_filter_bode.png",
    "internal_model_bode": "internal_model_bode.png",
    "cutoff_tradeoff": "cutoff_tradeoff.png",
    "summary": "frequency_report.json",
}
#: Cutoffs of the trade-off table, as multiples of the scenario's largest cutoff.
TRADEOFF_SCALES = (0.1, 0.25, 0.5, 1.0, 2.0)


def write_frequency_report(
    scenario: Scenario | None = None,
    out_dir: str | Path = ".",
    *,
    omega=None,
    points: int = 2000,
    harmonics: int = 5,
    tol: float = 0.05,
    L=None,
) -> dict:
    """Write the frequency-domain figures of ``scenario`` and return their numbers.

    Parameters
    ----------
    scenario : Scenario, optional
        Default: the paper's F-18 scenario (:func:`~eidmrc_toolbox.examples.f18`).
    out_dir : str or Path
        Directory for the PNGs and ``frequency_report.json`` (created if missing).
    omega : array_like, optional
        One frequency grid (rad/s) for every Bode plot; default: each plot's own
        (the internal model up to ``min(10 max cutoff, 20 w0)``, harmonics included).
    points : int
        Log-spaced points of the internal model's default grid (fewer = faster).
    harmonics : int
        Number of harmonics in the precision and trade-off tables.
    tol : float
        Bandwidth tolerance, ``|Mrc| >= 1 - tol``.
    L : array_like (n, q), optional
        Observer gain for the DC gain of the estimation loop (plant + EID
        estimator, ``wd -> w_hat``); default the F-18 scenario's paper gain,
        omitted for other scenarios without ``L``.

    Returns
    -------
    dict
        JSON-serialisable: ``bandwidth``, ``harmonic_precision``,
        ``cutoff_tradeoff``, ``pade`` (validity per order, order needed for the
        cutoff or ``None``), ``dc_gain`` (``Mrc``, ``Fe`` and, with ``L``, the
        estimation loop's ``wd -> w_hat`` with its state-effect error
        ``||B1 W - B2|| / ||B2||``) and ``files`` (paths of what was written).
    """
    scenario = f18() if scenario is None else scenario
    if not isinstance(scenario, Scenario):
        raise InputError(
            f"scenario must be a Scenario; got {type(scenario).__name__}", argument="scenario"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mrc, eid = scenario.mrc, scenario.eid
    if L is None and isinstance(scenario, F18Scenario):
        L = scenario.paper_gains.L

    cutoff = mrc.cutoff_max
    try:
        needed = pade_order(cutoff, mrc.period)
    except InputError:
        needed = None
    order = MAX_PADE_ORDER if needed is None else needed
    if omega is None:
        upper = min(10.0 * cutoff, 20.0 * mrc.fundamental)
        im_omega = mrc.frequency_grid(points=points, upper=upper)
    else:
        im_omega = omega
    channel_cutoffs = np.abs(np.linalg.eigvals(mrc.wm))
    cutoffs = np.unique(np.concatenate([channel_cutoffs, cutoff * np.array(TRADEOFF_SCALES)]))
    table = cutoff_tradeoff(mrc.period, cutoffs, harmonics=harmonics, tol=tol)

    figures = {
        "mrc_bode": plot_lowpass(mrc, omega, tol=tol).figure,
        "eid_filter_bode": plot_eid_filter(eid, omega).figure,
        "internal_model_bode": plot_internal_model(mrc, im_omega, order=order).figure,
        "cutoff_tradeoff": plot_cutoff_tradeoff(table).figure,
    }
    files = {}
    for key, fig in figures.items():
        path = out / FILES[key]
        fig.savefig(path, dpi=110)
        plt.close(fig)  # the plots are pyplot figures (inline in notebooks)
        files[key] = str(path)
    files["summary"] = str(out / FILES["summary"])

    summary = {
        "scenario": scenario.name,
        "period": mrc.period,
        "fundamental": mrc.fundamental,
        "wm": mrc.wm.tolist(),
        "bandwidth": {"tol": tol, "omega": mrc.bandwidth(tol).tolist()},
        "harmonic_precision": harmonic_precision(mrc, harmonics).as_dict(),
        "cutoff_tradeoff": table.as_dict(),
        "pade": {
            "tol": PADE_TOL,
            "validity": [
                {"order": n, "omega_max": pade_validity(n, mrc.period)}
                for n in range(1, MAX_PADE_ORDER + 1)
            ],
            "cutoff": cutoff,
            "cutoff_wP": cutoff * mrc.period,
            "order_needed_for_cutoff": needed,
            "order_plotted": order,
        },
        "dc_gain": _dc_gains(scenario, L),
        "files": files,
    }
    (out / FILES["summary"]).write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return summary


def _dc_gains(scenario: Scenario, L) -> dict:
    mrc, eid, plant = scenario.mrc, scenario.eid, scenario.plant
    gains = {
        "Mrc": mrc.lowpass().dcgain().tolist(),
        "Fe": np.asarray(eid.dc_gain).tolist(),
    }
    if L is not None:
        est = eid_estimator(plant, eid, L)
        loop = control.interconnect(
            [plant.to_statespace(), est],
            inputs=[f"wd[{i}]" for i in range(plant.p)],
            outputs=[f"w_hat[{i}]" for i in range(plant.m)],
            check_unused=False,
        )
        dc = np.asarray(loop.dcgain()).reshape(plant.m, plant.p)
        gains["estimation_loop_wd_to_w_hat"] = dc.tolist()
        gains["estimation_loop_stable"] = bool(np.all(np.linalg.eigvals(loop.A).real < 0))
        # An *equivalent* input disturbance must reproduce the disturbance's effect on the
        # state, B1 w_hat = B2 d, not d itself (a weak direction of B1 may be ignored).
        gains["estimation_loop_state_effect_error"] = float(
            np.linalg.norm(plant.B1 @ dc - plant.B2, 2) / np.linalg.norm(plant.B2, 2)
        )
    return gains


def summary_text(summary: dict) -> str:
    """A short human-readable digest of :func:`write_frequency_report`'s summary.

    Parameters
    ----------
    summary : dict
        What :func:`write_frequency_report` returned.

    Returns
    -------
    str
    """
    pade = summary["pade"]
    needed = pade["order_needed_for_cutoff"]
    lines = [
        f"{summary['scenario']}: P = {summary['period']:g} s, w0 = {summary['fundamental']:.4g} "
        f"rad/s",
        "band |Mrc| >= {:g}: {} rad/s".format(
            1 - summary["bandwidth"]["tol"],
            ", ".join(f"{w:.4g}" for w in summary["bandwidth"]["omega"]),
        ),
        "Padé (tol {:g}) valid to: {}".format(
            pade["tol"],
            ", ".join(f"N={v['order']}: {v['omega_max']:.3g}" for v in pade["validity"]),
        ),
        f"cutoff {pade['cutoff']:g} rad/s (w P = {pade['cutoff_wP']:g} rad): "
        + (
            f"no Padé order <= {MAX_PADE_ORDER} covers it; use the exact delay"
            if needed is None
            else f"Padé order {needed} covers it"
        ),
        "DC gains: " + json.dumps(summary["dc_gain"]),
        "files: " + ", ".join(summary["files"].values()),
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m eidmrc_toolbox.frequency_report --out DIR [--quick]``, through the CLI.

    The same as ``eidmrc check --example f18 --out DIR [--quick]``: the command line is
    :mod:`eidmrc_toolbox.cli`; this entry point only keeps the old spelling working.

    Parameters
    ----------
    argv : list of str, optional
        Arguments after the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The CLI's exit status.
    """
    from .cli import main as cli_main

    args = sys.argv[1:] if argv is None else list(argv)
    return cli_main(["check", "--example", "f18", *args])


if __name__ == "__main__":
    sys.exit(main())

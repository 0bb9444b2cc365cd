"""Plots of a robustness Monte Carlo study (:mod:`eidmrc_toolbox.studies.robustness`).

:func:`plot_robustness` returns a python-control ``ControlPlot`` whose figure
is made by pyplot (so it shows in a notebook); close it with
``plt.close(cplt.figure)`` when drawing many.
"""

from __future__ import annotations

from collections.abc import Mapping

import control
import numpy as np

from ..errors import InputError
from ..studies.robustness import RobustnessResult

__all__ = ["plot_robustness"]


def _as_mapping(results) -> dict[str, RobustnessResult]:
    if isinstance(results, RobustnessResult):
        return {"design": results}
    if (
        isinstance(results, Mapping)
        and results
        and all(isinstance(r, RobustnessResult) for r in results.values())
    ):
        return {str(k): v for k, v in results.items()}
    raise InputError(
        "results must be a RobustnessResult or a mapping label -> RobustnessResult",
        argument="results",
    )


def plot_robustness(results, *, title: str | None = None) -> control.ControlPlot:
    """Cost distribution and stability of one or several robustness studies.

    Left: empirical CDF of the tracking cost (max window RMS of ``e``) over the
    samples; unstable samples never enter, so each curve ends at that study's
    probability of stability (dotted line), with the nominal cost marked.
    Right: probability of stability with its 95 % Wilson interval.

    Parameters
    ----------
    results : RobustnessResult or mapping of str -> RobustnessResult
        E.g. ``{"paper gains": r1, "toolbox design": r2}``.
    title : str, optional

    Returns
    -------
    control.ControlPlot
        ``lines`` is a (1, 2) object array of line lists, ``axes`` (1, 2).

    Raises
    ------
    InputError
        ``results`` of the wrong type.
    """
    import matplotlib.pyplot as plt

    items = _as_mapping(results)
    fig, axs = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [2, 1]})
    axes = np.array([axs])
    lines = np.empty((1, 2), dtype=object)
    lines[0, 0], lines[0, 1] = [], []
    for j, (label, res) in enumerate(items.items()):
        color = f"C{j}"
        finite = np.sort(res.cost[np.isfinite(res.cost)])
        frac = np.arange(1, finite.size + 1) / res.n_samples
        (ln,) = axs[0].step(finite, frac, where="post", color=color, label=label)
        lines[0, 0].append(ln)
        axs[0].axhline(res.probability_stable, color=color, linestyle=":", linewidth=1)
        nominal = res.nominal.get("cost")
        if nominal is not None and np.isfinite(nominal):
            axs[0].axvline(nominal, color=color, linestyle="--", linewidth=1)
        lo, hi = res.stability_interval()
        p = res.probability_stable
        bars = axs[1].errorbar([j], [p], yerr=[[p - lo], [hi - p]], fmt="o", color=color, capsize=4)
        lines[0, 1].append(bars.lines[0])
    axs[0].set_xlabel("tracking cost: max window RMS of e")
    axs[0].set_ylabel("fraction of samples (stable, cost <= x)")
    if any(
        np.isfinite(r.cost).any() and (r.cost[np.isfinite(r.cost)] > 0).all()
        for r in items.values()
    ):
        axs[0].set_xscale("log")
    axs[0].grid(True, which="both", alpha=0.3)
    legend = axs[0].legend(loc="lower right")
    axs[1].set_xticks(range(len(items)), list(items), rotation=15)
    axs[1].set_ylim(-0.05, 1.05)
    axs[1].set_ylabel("P(stable), 95 % interval")
    axs[1].grid(True, alpha=0.3)
    fig.suptitle(title or f"Robustness: {next(iter(items.values())).n_samples} samples")
    fig.tight_layout()
    return control.ControlPlot(lines, axes, fig, legend=legend)

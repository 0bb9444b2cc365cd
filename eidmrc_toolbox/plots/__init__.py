"""Plots: frequency responses, loop shaping and time responses.

Every plot returns a python-control ``ControlPlot`` (``.figure``, ``.axes``,
``.lines``) drawn on a new pyplot figure, so Jupyter shows it inline, or on the
axes passed as ``ax=``; all take ``label=``, ``title=`` and line keywords.
Scripts that only save files close the figure: ``plt.close(cplt.figure)``.
"""

from .frequency import plot_cutoff_tradeoff, plot_eid_filter, plot_internal_model, plot_lowpass
from .loopshape import (
    plot_harmonic_tracking,
    plot_loop_gains,
    plot_loop_response,
    plot_sensitivities,
)
from .time import (
    plot_control,
    plot_disturbance_estimates,
    plot_ensemble,
    plot_estimate_comparison,
    plot_tracking,
    plot_tracking_error,
)

__all__ = [
    "plot_control",
    "plot_cutoff_tradeoff",
    "plot_disturbance_estimates",
    "plot_eid_filter",
    "plot_ensemble",
    "plot_estimate_comparison",
    "plot_harmonic_tracking",
    "plot_internal_model",
    "plot_loop_gains",
    "plot_loop_response",
    "plot_lowpass",
    "plot_sensitivities",
    "plot_tracking",
    "plot_tracking_error",
]

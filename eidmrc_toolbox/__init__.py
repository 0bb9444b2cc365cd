"""eidmrc_toolbox: EID-based modified repetitive control for nonlinear stochastic systems.

Implements "EID-based modified repetitive control for nonlinear stochastic
systems with aperiodic disturbances" (F-18 example) on python-control and cvxpy:

* specifications: :class:`StochasticPlant`, :class:`MRC`, :class:`EIDFilter`,
  :class:`Gains`, :class:`Scenario`, signals;
* frequency domain: ``MRC.lowpass/delay/internal_model/bandwidth``,
  :func:`harmonic_precision`, :func:`cutoff_tradeoff`, :func:`eid_estimator`;
* design (:mod:`eidmrc_toolbox.design`): :func:`design_eid_mrc` (Theorem 3.1),
  :func:`verify` (numpy only), :class:`DesignOptions`, :func:`select_cutoff`;
* analysis: :func:`closed_loop`, :func:`delay_spectrum`,
  :func:`delay_independent_check`, :func:`loop_response`, :func:`loop_shape`;
* simulation: :func:`simulate`, :func:`simulate_ensemble`, :func:`simulate_sdo`;
* plots in :mod:`eidmrc_toolbox.plots`, the F-18 scenario in
  :mod:`eidmrc_toolbox.examples`, the ``eidmrc`` command line.

The designer needs cvxpy, whose import takes about a second; its names are
imported on first use.
"""

from __future__ import annotations

import importlib

from .closed_loop import ClosedLoop, augmented_matrices, closed_loop
from .eid import EIDFilter, eid_estimator
from .ensemble import EnsembleStatistics
from .errors import (
    ConvergenceError,
    DimensionError,
    EidMrcError,
    InfeasibleDesignError,
    InputError,
    PadeRangeWarning,
    StepSizeWarning,
    VerificationError,
)
from .frequency import CutoffTradeoff, HarmonicPrecision, cutoff_tradeoff, harmonic_precision
from .gains import DesignParameters, Gains
from .loop_response import harmonic_tracking, loop_response, loop_shape
from .mrc import MRC, pade_order, pade_validity
from .plant import LinearStateCoupling, StochasticPlant
from .results import SimulationResult
from .scenario import Scenario
from .sdo import SDOParameters, SDOResult, simulate_sdo
from .signals import Constant, Ramp, Signal, Sinusoid, Stack, Zero
from .simulate import simulate, simulate_ensemble
from .spectrum import DelaySpectrum, delay_independent_check, delay_spectrum, spectral_abscissa

__version__ = "0.2.0"  # the only place the version is written (pyproject reads it)

# name -> module, imported on first attribute access (PEP 562)
_LAZY = {
    "design_eid_mrc": "design.designer",
    "DesignOptions": "design.options",
    "DesignResult": "design.designer",
    "Certificate": "design.certificate",
    "verify": "design.verification",
    "VerificationReport": "design.verification",
    "LoopStability": "design.verification",
    "select_cutoff": "design.cutoff",
    "sweep_cutoff": "design.cutoff",
    "CutoffSelection": "design.cutoff",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "MRC",
    "Certificate",
    "ClosedLoop",
    "Constant",
    "ConvergenceError",
    "CutoffSelection",
    "CutoffTradeoff",
    "DelaySpectrum",
    "DesignOptions",
    "DesignParameters",
    "DesignResult",
    "DimensionError",
    "EIDFilter",
    "EidMrcError",
    "EnsembleStatistics",
    "Gains",
    "HarmonicPrecision",
    "InfeasibleDesignError",
    "InputError",
    "LinearStateCoupling",
    "LoopStability",
    "PadeRangeWarning",
    "Ramp",
    "SDOParameters",
    "SDOResult",
    "Scenario",
    "Signal",
    "SimulationResult",
    "Sinusoid",
    "Stack",
    "StepSizeWarning",
    "StochasticPlant",
    "VerificationError",
    "VerificationReport",
    "Zero",
    "augmented_matrices",
    "closed_loop",
    "cutoff_tradeoff",
    "delay_independent_check",
    "delay_spectrum",
    "design_eid_mrc",
    "eid_estimator",
    "harmonic_precision",
    "harmonic_tracking",
    "loop_response",
    "loop_shape",
    "pade_order",
    "pade_validity",
    "select_cutoff",
    "simulate",
    "simulate_ensemble",
    "simulate_sdo",
    "spectral_abscissa",
    "sweep_cutoff",
    "verify",
]

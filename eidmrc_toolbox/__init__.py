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

Every name but the errors is imported on first use (PEP 562), so that
``import eidmrc_toolbox`` and the ``eidmrc`` command line start without
python-control, scipy.signal, cvxpy or matplotlib (about 2 s of imports).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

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

if TYPE_CHECKING:  # what the lazy table below resolves to, for mypy and IDEs
    from .closed_loop import ClosedLoop, augmented_matrices, closed_loop
    from .design.certificate import Certificate
    from .design.cutoff import CutoffSelection, select_cutoff, sweep_cutoff
    from .design.designer import DesignResult, design_eid_mrc
    from .design.options import DesignOptions
    from .design.verification import LoopStability, VerificationReport, verify
    from .eid import EIDFilter, eid_estimator
    from .ensemble import EnsembleStatistics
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

# submodule -> its public names, imported on first attribute access (PEP 562)
_SUBMODULES = {
    "closed_loop": ("ClosedLoop", "augmented_matrices", "closed_loop"),
    "design.certificate": ("Certificate",),
    "design.cutoff": ("CutoffSelection", "select_cutoff", "sweep_cutoff"),
    "design.designer": ("DesignResult", "design_eid_mrc"),
    "design.options": ("DesignOptions",),
    "design.verification": ("LoopStability", "VerificationReport", "verify"),
    "eid": ("EIDFilter", "eid_estimator"),
    "ensemble": ("EnsembleStatistics",),
    "frequency": ("CutoffTradeoff", "HarmonicPrecision", "cutoff_tradeoff", "harmonic_precision"),
    "gains": ("DesignParameters", "Gains"),
    "loop_response": ("harmonic_tracking", "loop_response", "loop_shape"),
    "mrc": ("MRC", "pade_order", "pade_validity"),
    "plant": ("LinearStateCoupling", "StochasticPlant"),
    "results": ("SimulationResult",),
    "scenario": ("Scenario",),
    "sdo": ("SDOParameters", "SDOResult", "simulate_sdo"),
    "signals": ("Constant", "Ramp", "Signal", "Sinusoid", "Stack", "Zero"),
    "simulate": ("simulate", "simulate_ensemble"),
    "spectrum": ("DelaySpectrum", "delay_independent_check", "delay_spectrum", "spectral_abscissa"),
}
_LAZY = {name: module for module, names in _SUBMODULES.items() for name in names}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: The documented subpackages, listed by ``dir()`` beside the public names.
_SUBPACKAGES = ("design", "examples", "plots", "studies")


def __dir__() -> list[str]:
    """The public names and subpackages (not this module's own imports or helpers)."""
    return sorted({*__all__, *_SUBPACKAGES, "__version__"})


class _Package(types.ModuleType):
    """The package module, keeping its public functions over same-named submodules.

    Importing a submodule binds it as an attribute of the package, so without
    this guard ``eidmrc_toolbox.simulate`` would turn from the function into the
    module ``eidmrc_toolbox.simulate`` once anything imported that module
    (likewise ``closed_loop`` and ``loop_response``).
    """

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _LAZY and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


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

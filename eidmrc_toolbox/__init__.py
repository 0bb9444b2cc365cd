"""eidmrc_toolbox: EID-based modified repetitive control for nonlinear stochastic systems.

Implements "EID-based modified repetitive control for nonlinear stochastic
systems with aperiodic disturbances" (F-18 example) on top of python-control
and cvxpy.
"""

from __future__ import annotations

from .closed_loop import ClosedLoop, augmented_matrices, closed_loop
from .eid import EIDFilter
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
from .gains import DesignParameters, Gains
from .mrc import MRC
from .plant import LinearStateCoupling, StochasticPlant
from .scenario import Scenario
from .sdo import SDOParameters
from .signals import Constant, Ramp, Signal, Sinusoid, Stack, Zero

__version__ = "0.1.0"

__all__ = [
    "MRC",
    "ClosedLoop",
    "Constant",
    "ConvergenceError",
    "DesignParameters",
    "DimensionError",
    "EIDFilter",
    "EidMrcError",
    "Gains",
    "InfeasibleDesignError",
    "InputError",
    "LinearStateCoupling",
    "PadeRangeWarning",
    "Ramp",
    "SDOParameters",
    "Scenario",
    "Signal",
    "Sinusoid",
    "Stack",
    "StepSizeWarning",
    "StochasticPlant",
    "VerificationError",
    "Zero",
    "augmented_matrices",
    "closed_loop",
]

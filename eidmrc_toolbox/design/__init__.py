"""The design layer: gains from the LMIs of Theorem 3.1, and proof that they are right.

One job per module, data flowing one way (options -> problem -> certificate -> verify):

* :mod:`.options`: :class:`DesignOptions`, the one validated list of options;
* :mod:`.structure`: :func:`check_structure`, problems no gains can solve (and
  :func:`~.structure.check_plant_modes`, the stabilisability and detectability they need);
* :mod:`.riccati`: :func:`riccati_gains`, LQR state gain and a fast or Kalman observer;
* :mod:`.affine`: matrices affine in the decision vector, for cvxpy;
* :mod:`.problem`: the Theorem 3.1 LMIs as a cvxpy problem (derivation there);
* :mod:`.solver_choice`: the ``solver="auto"`` rule (Clarabel small, SCS large) and the
  record of each solve;
* :mod:`.certificate`: the plain :class:`Certificate`, its completion and JSON;
* :mod:`.matrices`: the same LMIs rebuilt in numpy from a closed loop;
* :mod:`.verification`: :func:`verify` in numpy only (no cvxpy), usable on a saved certificate;
* :mod:`.mean_square`: the mean-square analysis LMI for fixed gains;
* :mod:`.designer`: :func:`design_eid_mrc`, :class:`Designer`, :class:`DesignResult`;
* :mod:`.cutoff`: :func:`select_cutoff`, :func:`sweep_cutoff` on the designer's public API;
* :mod:`.tuning`: :func:`tune_margins`, the verified Riccati design with the largest disk
  margin under a bandwidth cap, and the trade-off table it explored.

Names are imported on first use, so ``from eidmrc_toolbox.design import verify``
does not import cvxpy.
"""

from __future__ import annotations

import importlib
from typing import Any

# name -> submodule, imported on first attribute access (PEP 562)
_LAZY = {
    "AnalysisCertificate": "certificate",
    "Certificate": "certificate",
    "CutoffPoint": "cutoff",
    "CutoffSelection": "cutoff",
    "CutoffSweep": "cutoff",
    "DesignLMI": "problem",
    "DesignOptions": "options",
    "DesignResult": "designer",
    "Designer": "designer",
    "LoopStability": "verification",
    "OBJECTIVES": "options",
    "SolveAttempt": "designer",
    "SolverInfo": "designer",
    "choose_solver": "solver_choice",
    "Timings": "designer",
    "VerificationReport": "verification",
    "check_structure": "structure",
    "TuningPoint": "tuning",
    "TuningResult": "tuning",
    "tune_margins": "tuning",
    "design_eid_mrc": "designer",
    "design_riccati": "designer",
    "input_margins": "verification",
    "riccati_gains": "riccati",
    "RiccatiDesign": "riccati",
    "verify_gains": "verification",
    "mean_square_lmi": "mean_square",
    "sdp_solvers": "problem",
    "select_cutoff": "cutoff",
    "sweep_cutoff": "cutoff",
    "verify": "verification",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        module = importlib.import_module(f".{_LAZY[name]}", __name__)
        value = getattr(module, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))

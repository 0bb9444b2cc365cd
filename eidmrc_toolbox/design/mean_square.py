"""The mean-square analysis LMI: a certificate of (19) with full ``Pb``, ``Qb`` for fixed gains.

Used by the designer for the ``paper`` formulation, whose own LMI does not
imply mean-square stability; the certificate it finds is checked in numpy by
:func:`~eidmrc_toolbox.design.verification.verify`.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np

from ..closed_loop import ClosedLoop
from ..errors import InputError
from .certificate import AnalysisCertificate
from .matrices import mean_square_blocks
from .options import DesignOptions
from .problem import ACCEPTED_STATUSES

__all__ = ["mean_square_analysis", "mean_square_lmi"]


def mean_square_lmi(
    cl: ClosedLoop, *, margin: float = 1e-6, decay_rate: float = 0.0
) -> tuple[cp.Problem, cp.Variable, cp.Variable]:
    """A certificate of (19) with *full* ``Pb`` and ``Qb`` for fixed gains (analysis).

    ``[[Pb A + A' Pb + E Qm E' + AS' Pb AS, Pb E wm], [*, -Qm]] <= -margin I``
    and ``Pb >= I``, linear in ``(Pb, Qm)`` because the gains are fixed; only the
    ``xm`` part ``Qm`` of ``Qb`` matters (reduction 1 of the module notes, with
    ``Qm`` the Schur complement of a full ``Qb``). Feasible iff the functional
    (19) with some full ``Pb``, ``Qb`` proves mean-square stability.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop with fixed gains.
    margin : float
        The strict LMI is imposed as ``<= -margin I`` (units of ``Pb >= I``).
    decay_rate : float
        ``alpha >= 0``: uses ``Ahat + alpha I`` and ``e^{alpha P} Bhat``, so a
        solution also proves ``E|psi|^2`` decays like ``e^{-2 alpha t}``.

    Returns
    -------
    problem : cvxpy.Problem
        A feasibility problem (objective zero), not yet solved.
    Pb : cvxpy.Variable
        Symmetric (N, N) variable.
    Qm : cvxpy.Variable
        Symmetric (k, k) variable.

    Examples
    --------
    The paper's printed gains:

    >>> from eidmrc_toolbox import closed_loop
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> prob, Pb, Qm = mean_square_lmi(closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains))
    >>> prob.solve(solver="CLARABEL") is not None
    True
    >>> prob.status
    'optimal'
    """
    A, Bd, E = mean_square_blocks(cl, decay_rate)
    N, k = E.shape
    P = cp.Variable((N, N), symmetric=True, name="Pb")
    Q = cp.Variable((k, k), symmetric=True, name="Qm")
    top = P @ A + A.T @ P + E @ Q @ E.T + cl.As.T @ P @ cl.As
    off = P @ Bd
    M = cp.bmat([[top, off], [off.T, -Q]])
    cons = [-0.5 * (M + M.T) - margin * np.eye(N + k) >> 0, P - np.eye(N) >> 0]
    return cp.Problem(cp.Minimize(0), cons), P, Q


def mean_square_analysis(cl: ClosedLoop, options: DesignOptions) -> AnalysisCertificate:
    """Solve :func:`mean_square_lmi` for ``cl`` with the options' solver.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop with fixed gains.
    options : DesignOptions
        ``margin``, ``decay_rate``, ``solver``, ``solver_options``.

    Returns
    -------
    AnalysisCertificate
        With ``P_bar``, ``Q_m`` when the solver found a certificate, else only
        the status (``"solver_error"`` for a solver failure).

    Raises
    ------
    InputError
        The solver refuses ``solver_options``.
    """
    prob, P, Q = mean_square_lmi(cl, margin=options.margin, decay_rate=options.decay_rate)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            prob.solve(solver=options.solver, **(options.solver_options or {}))
    except cp.error.SolverError:
        return AnalysisCertificate(status="solver_error")
    except (TypeError, ValueError, OverflowError) as exc:
        if not options.solver_options:
            raise
        raise InputError(
            f"solver_options {options.solver_options} rejected by {options.solver}: {exc}",
            argument="solver_options",
        ) from exc
    if prob.status not in ACCEPTED_STATUSES:
        return AnalysisCertificate(status=str(prob.status))
    return AnalysisCertificate(
        status=str(prob.status), P_bar=np.asarray(P.value), Q_m=np.asarray(Q.value)
    )

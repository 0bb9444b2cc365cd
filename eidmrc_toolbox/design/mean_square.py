"""The mean-square analysis LMI: a certificate of (19) with full ``Pb``, ``Qb`` for fixed gains.

Used by the designer for the ``paper`` formulation, whose own LMI does not
imply mean-square stability, and for the Riccati synthesis, which has no
certificate of its own; the certificate it finds is checked in numpy by
:func:`~eidmrc_toolbox.design.verification.verify`.

High-gain loops (observer poles at 1e5 rad/s next to MRC states near 1 rad/s)
make the LMI badly scaled and interior-point solvers can fail on it. A state
scaling ``x = T z`` with diagonal ``T`` is a similarity: ``T^{-1} Ahat T``,
``T^{-1} AShat T`` and ``T^{-1} Bhat T`` describe the same loop, with the same
(mean-square) stability, and a certificate ``(Pz, Qz)`` of the scaled loop is
``(T^{-1} Pz T^{-1}, T_m^{-1} Qz T_m^{-1})`` for the original one (a congruence of
the LMI by ``diag(T^{-1}, T_m^{-1})``). :func:`balancing_scaling` chooses ``T``
by balancing the row and column norms of ``|Ahat| + |AShat| + |Bhat|``
(``scipy.linalg.matrix_balance``, powers of two, so the scaling is exact).
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np
import scipy.linalg as sla

from ..closed_loop import ClosedLoop
from ..errors import InputError
from .certificate import AnalysisCertificate
from .matrices import mean_square_blocks, mean_square_matrix
from .options import DesignOptions
from .problem import ACCEPTED_STATUSES
from .solver_choice import AUTO, choose_solver, solver_settings

__all__ = ["balancing_scaling", "mean_square_analysis", "mean_square_lmi"]


def balancing_scaling(cl: ClosedLoop) -> np.ndarray:
    """Diagonal state scaling ``t`` (``T = diag(t)``) that balances the loop's matrices.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop.

    Returns
    -------
    numpy.ndarray
        Positive powers of two, shape (N,): ``T^{-1} M T`` has balanced row and
        column norms for ``M = |Ahat| + |AShat| + |Bhat|``.

    Examples
    --------
    >>> from eidmrc_toolbox import closed_loop
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> t = balancing_scaling(closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains))
    >>> bool(np.all(t > 0)), bool(np.all(np.log2(t) == np.round(np.log2(t))))
    (True, True)
    """
    M = np.abs(cl.A) + np.abs(cl.As) + np.abs(cl.Ad)
    _, (scale, _) = sla.matrix_balance(M, permute=False, separate=True)
    return np.asarray(scale, dtype=float)


def mean_square_lmi(
    cl: ClosedLoop,
    *,
    margin: float = 1e-6,
    decay_rate: float = 0.0,
    scaling: np.ndarray | None = None,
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
    scaling : array_like (N,), optional
        Positive ``t``: pose the LMI for the loop in ``z = T^{-1} x``
        (``T = diag(t)``, module notes). The variables are then ``Pz``, ``Qz``;
        ``T^{-1} Pz T^{-1}`` and ``T_m^{-1} Qz T_m^{-1}`` certify the original loop.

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
    As = cl.As
    N, k = E.shape
    if scaling is not None:
        t = np.asarray(scaling, dtype=float).reshape(-1)
        if t.shape != (N,) or not np.all(np.isfinite(t) & (t > 0)):
            raise InputError(
                f"scaling must hold {N} positive finite numbers; got shape {t.shape}",
                argument="scaling",
            )
        tm = t[cl.partition["xm"]]
        A = A * t[None, :] / t[:, None]
        As = As * t[None, :] / t[:, None]
        Bd = Bd * tm[None, :] / t[:, None]
    P = cp.Variable((N, N), symmetric=True, name="Pb")
    Q = cp.Variable((k, k), symmetric=True, name="Qm")
    top = P @ A + A.T @ P + E @ Q @ E.T + As.T @ P @ As
    off = P @ Bd
    M = cp.bmat([[top, off], [off.T, -Q]])
    cons = [-0.5 * (M + M.T) - margin * np.eye(N + k) >> 0, P - np.eye(N) >> 0]
    return cp.Problem(cp.Minimize(0), cons), P, Q


def mean_square_analysis(
    cl: ClosedLoop, options: DesignOptions, *, solver: str | None = None
) -> AnalysisCertificate:
    """Solve :func:`mean_square_lmi` for ``cl`` with the options' solver.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop with fixed gains.
    options : DesignOptions
        ``margin``, ``decay_rate``, ``solver``, ``solver_options``.
    solver : str, optional
        The solver to use instead of ``options.solver`` (a design's re-solve);
        ``"auto"`` is resolved by this LMI's size
        (:func:`~eidmrc_toolbox.design.solver_choice.choose_solver`).

    Returns
    -------
    AnalysisCertificate
        With ``P_bar``, ``Q_m`` (original coordinates) when the solver found a
        certificate that holds in numpy, else only the status
        (``"solver_error"`` for a solver failure). The LMI is posed as is
        first; if that gives no certificate, again in the balanced coordinates
        of :func:`balancing_scaling` (status then ends in ``"(balanced)"``).

    Raises
    ------
    InputError
        The solver refuses ``solver_options``.
    """
    name = options.solver if solver is None else solver
    first = _solve_analysis(cl, options, None, name)
    if first.P_bar is not None:
        return first
    t = balancing_scaling(cl)
    if np.all(t == 1.0):
        return first
    second = _solve_analysis(cl, options, t, name)
    if second.P_bar is not None:
        return second
    return first


def _holds(cl: ClosedLoop, P: np.ndarray, Q: np.ndarray, decay_rate: float) -> bool:
    """The certificate in numpy, diagonally scaled (Sylvester: same inertia)."""
    M = mean_square_matrix(cl, P, Q, decay_rate=decay_rate)
    d = np.abs(np.diag(M))
    s = 1.0 / np.sqrt(np.where(d > 0, d, 1.0))
    return bool(
        np.linalg.eigvalsh(s[:, None] * M * s[None, :])[-1] < 0
        and np.linalg.eigvalsh(P)[0] > 0
        and np.linalg.eigvalsh(Q)[0] > 0
    )


def _solve_analysis(
    cl: ClosedLoop, options: DesignOptions, t: np.ndarray | None, solver: str
) -> AnalysisCertificate:
    prob, P, Q = mean_square_lmi(
        cl, margin=options.margin, decay_rate=options.decay_rate, scaling=t
    )
    k = cl.partition["xm"].stop - cl.partition["xm"].start
    if solver == AUTO:  # the design's size rule, on this LMI's size
        solver = choose_solver(cl.order + k)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            prob.solve(solver=solver, **solver_settings(solver, options.solver_options))
    except cp.error.SolverError:
        return AnalysisCertificate(status="solver_error")
    except (TypeError, ValueError, OverflowError) as exc:
        if not options.solver_options:
            raise
        raise InputError(
            f"solver_options {options.solver_options} rejected by {solver}: {exc}",
            argument="solver_options",
        ) from exc
    tag = "" if t is None else " (balanced)"
    if prob.status not in ACCEPTED_STATUSES or P.value is None or Q.value is None:
        return AnalysisCertificate(status=str(prob.status) + tag)
    Pv, Qv = np.asarray(P.value), np.asarray(Q.value)
    if t is not None:
        tm = t[cl.partition["xm"]]
        Pv = Pv / t[:, None] / t[None, :]
        Qv = Qv / tm[:, None] / tm[None, :]
    Pv, Qv = 0.5 * (Pv + Pv.T), 0.5 * (Qv + Qv.T)
    if not _holds(cl, Pv, Qv, options.decay_rate):
        return AnalysisCertificate(status=f"{prob.status}{tag}, but fails in numpy")
    return AnalysisCertificate(status=str(prob.status) + tag, P_bar=Pv, Q_m=Qv)

"""Which SDP solver a design uses: the ``solver="auto"`` rule, in one place.

The rule is by the size of the main LMI (its dimension ``D``; the random
state-tracking plants of ``benchmarks/bench_design.py`` have ``D = 7 n``):

* ``D <= AUTO_CLARABEL_MAX_DIMENSION``: **Clarabel** (interior point). It is
  accurate on small, badly scaled problems (the F-18 certificate spans six
  decades, where SCS stalls) and fast there (F-18, ``D = 13``: 8 ms).
* larger: **SCS** (first order, a dependency of cvxpy, so always installed).
  Clarabel's time and memory grow about as ``D^6`` (its LDL refactorisations
  of the decomposed PSD blocks). ``benchmarks/bench_design.py`` (random
  plants, load 4.6 on 2 cores, design totals Clarabel / SCS): n = 6: 0.51 /
  0.32 s, n = 8 (``D = 56``): 0.53 / 0.31 s, n = 10: 1.26 / 0.56 s, n = 12:
  2.61 / 0.84 s; at n = 16 (load 6.5) 23.1 / 3.7 s and 634 / 330 MB; n = 24
  took Clarabel 135 s and 2.8 GB on a quiet machine. Clarabel is kept while
  it costs about half a second; every SCS result passed the (unchanged)
  verification.

With ``solver="auto"`` a result the verification refuses, or a solve that
fails, is re-solved once with the other solver (:func:`solver_plan`); an
explicit solver name is used alone (a Clarabel re-solve of a large problem
costs what is quoted above: minutes and gigabytes from n = 24 on). Each solve
is recorded as a :class:`~eidmrc_toolbox.design.SolveAttempt` in the
:class:`~eidmrc_toolbox.design.DesignResult`.

SCS runs with :data:`SCS_SETTINGS` unless ``solver_options`` say otherwise:
with ``eps = 1e-5`` its solutions of the random n = 16 ... 32 problems pass the
verification by a wide margin (reduced LMI eigenvalue -0.7 or lower where
``-margin / 2 = -5e-7`` is needed). ``max_iters`` caps a stalled solve (these
problems converge in 125-150 iterations) so that the re-solve comes in time.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "AUTO",
    "AUTO_CLARABEL_MAX_DIMENSION",
    "SCS_SETTINGS",
    "choose_solver",
    "solver_plan",
    "solver_settings",
]

#: The option value that lets :func:`choose_solver` decide.
AUTO = "auto"
#: Largest main-LMI dimension for which ``"auto"`` picks Clarabel (n = 8 of the benchmark).
AUTO_CLARABEL_MAX_DIMENSION = 56
#: The toolbox's SCS settings (``solver_options`` override them key by key).
SCS_SETTINGS: dict[str, Any] = {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iters": 5_000}

_SMALL, _LARGE = "CLARABEL", "SCS"


def choose_solver(lmi_dimension: int) -> str:
    """The solver ``"auto"`` picks for a main LMI of this dimension.

    Parameters
    ----------
    lmi_dimension : int
        Rows of the (reduced) main LMI.

    Returns
    -------
    str
        ``"CLARABEL"`` up to :data:`AUTO_CLARABEL_MAX_DIMENSION`, else ``"SCS"``.

    Examples
    --------
    >>> choose_solver(13), choose_solver(7 * 16)
    ('CLARABEL', 'SCS')
    """
    return _SMALL if int(lmi_dimension) <= AUTO_CLARABEL_MAX_DIMENSION else _LARGE


def solver_plan(solver: str, lmi_dimension: int) -> tuple[str, ...]:
    """The solvers to try, in order: the chosen one, then (``"auto"`` only) the other.

    Parameters
    ----------
    solver : str
        ``"auto"`` or an explicit (upper-case) solver name.
    lmi_dimension : int
        Rows of the main LMI.

    Returns
    -------
    tuple of str

    Examples
    --------
    >>> solver_plan("auto", 13), solver_plan("auto", 200), solver_plan("SCS", 13)
    (('CLARABEL', 'SCS'), ('SCS', 'CLARABEL'), ('SCS',))
    """
    if solver != AUTO:
        return (solver,)
    first = choose_solver(lmi_dimension)
    return (first, _LARGE if first == _SMALL else _SMALL)


def solver_settings(solver: str, user_options: dict[str, Any] | None) -> dict[str, Any]:
    """Keyword arguments for ``cvxpy.Problem.solve`` with ``solver``.

    Parameters
    ----------
    solver : str
        The concrete solver.
    user_options : dict or None
        The user's ``solver_options`` for this solver (override the defaults).

    Returns
    -------
    dict
    """
    base = dict(SCS_SETTINGS) if solver == _LARGE else {}
    return {**base, **(user_options or {})}

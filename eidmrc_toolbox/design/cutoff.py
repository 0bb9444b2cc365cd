"""Cutoff selection: the largest MRC cutoff ``s wm`` for which a verified design exists.

A larger cutoff of ``Mrc(s) = wm (sI + wm)^{-1}`` tracks more harmonics of the
reference, but the ``xm`` row of ``Ahat`` couples to the plant through ``wm``,
so certified designs need larger gains (or lose feasibility under a gain cap
or a decay rate). :func:`select_cutoff` bisects on the scale ``s`` of
``wm -> s wm``. The LMI problem is compiled once: ``s`` enters linearly as a
cvxpy Parameter multiplying variables, which is DPP (``problem.is_dpp()``), so
every bisection step is a re-solve without recompilation.

Without a gain cap or a decay rate the exact LMIs stay feasible for every cutoff
(with ever larger gains), and the search returns the top of the range; the
useful questions are "the largest cutoff with gains below ``gain_bound``" and
"the largest cutoff with decay rate ``decay_rate``".
"""

from __future__ import annotations

import numbers
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..eid import EIDFilter
from ..errors import InfeasibleDesignError, InputError, VerificationError
from ..mrc import MRC
from ..plant import StochasticPlant
from .designer import Designer, DesignResult
from .options import DesignOptions, relative_tolerance

__all__ = [
    "CutoffPoint",
    "CutoffSelection",
    "CutoffSweep",
    "cutoff_scales",
    "select_cutoff",
    "sweep_cutoff",
]


@dataclass(frozen=True)
class CutoffPoint:
    """One solve of the cutoff search.

    Attributes
    ----------
    scale : float
        ``s`` in ``wm -> s wm``.
    feasible : bool
        The solver found a certificate and the LMI rebuilt from the closed loop
        of its gains holds (``<= -margin / 2``).
    status : str
        cvxpy status.
    solve_time : float or None
        Solver-reported time (s).
    wall_time : float
        Wall-clock time of the re-solve (parameter update + solve + the check).
    gain_norms : tuple of float or None
        ``(||Ko||, ||Km||, ||L||)`` of a feasible point.
    """

    scale: float
    feasible: bool
    status: str
    solve_time: float | None
    wall_time: float
    gain_norms: tuple | None = None


@dataclass(frozen=True, eq=False)
class CutoffSelection:
    """Result of :func:`select_cutoff`.

    Attributes
    ----------
    scale : float
        The selected scale ``s``.
    mrc : MRC
        ``mrc.with_cutoff_scale(scale)``.
    design : DesignResult
        The verified design at that cutoff.
    bracket : (float, float or None)
        Largest feasible and smallest infeasible scale found (``None`` when the
        top of the range is feasible).
    history : tuple of CutoffPoint
        Every solve, in order.
    """

    scale: float
    mrc: MRC
    design: DesignResult
    bracket: tuple
    history: tuple


@dataclass(frozen=True, eq=False)
class CutoffSweep:
    """Result of :func:`sweep_cutoff`: feasibility and gains over a grid of scales.

    Attributes
    ----------
    points : tuple of CutoffPoint
        One per scale, in the order given.
    """

    points: tuple

    @property
    def scales(self) -> np.ndarray:
        return np.array([p.scale for p in self.points])

    @property
    def feasible(self) -> np.ndarray:
        return np.array([p.feasible for p in self.points])

    @property
    def solve_times(self) -> np.ndarray:
        return np.array([np.nan if p.solve_time is None else p.solve_time for p in self.points])

    @property
    def wall_times(self) -> np.ndarray:
        return np.array([p.wall_time for p in self.points])


def _evaluate(designer: Designer, scale: float) -> CutoffPoint:
    t0 = time.perf_counter()
    try:
        outcome = designer.solve(cutoff_scale=scale)
    except InputError as exc:
        if exc.argument != "cutoff_scale":
            raise
        raise InputError(str(exc), argument="scales") from None
    feasible, norms = False, None
    if outcome.accepted:
        feasible, gains = designer.screen()
        norms = tuple(float(np.linalg.norm(K, 2)) for K in (gains.Ko, gains.Km, gains.L))
    return CutoffPoint(
        scale=float(scale),
        feasible=feasible,
        status=outcome.status,
        solve_time=outcome.solve_time,
        wall_time=time.perf_counter() - t0,
        gain_norms=norms,
    )


def _scales(scales: Any) -> np.ndarray:
    """Finite real numbers as a flat float array (strings and bools are refused)."""
    bad = InputError(f"scales must be finite real numbers; got {scales!r}", argument="scales")
    if isinstance(scales, (str, bytes)):
        raise bad
    try:
        obj = np.asarray(scales, dtype=object)
    except (TypeError, ValueError):
        raise bad from None
    if not all(
        isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in obj.flat
    ):
        raise bad
    arr = obj.astype(float)
    if arr.ndim > 1 or not np.all(np.isfinite(arr)):
        raise bad
    return arr.reshape(-1)


def cutoff_scales(mrc: MRC, scales: Any) -> np.ndarray:
    """A grid of cutoff scales: positive finite numbers that keep ``s wm`` finite.

    Parameters
    ----------
    mrc : MRC
        The MRC whose cutoff ``wm`` the scales multiply.
    scales : sequence of float
        The scales (a flat sequence; strings, bools and 2-D arrays are refused).

    Returns
    -------
    numpy.ndarray
        The scales as a flat float array.

    Raises
    ------
    InputError
        Empty, non-positive, non-finite or non-numeric scales, or one that
        overflows the cutoff (``argument="scales"``).
    """
    grid = _scales(scales)
    if grid.size == 0 or np.any(grid <= 0):
        raise InputError(f"scales must be positive and finite; got {scales!r}", argument="scales")
    _check_cutoffs(mrc, grid)
    return grid


def _check_cutoffs(mrc: MRC, grid: np.ndarray) -> None:
    """Every ``s wm`` of the grid must be finite (huge scales overflow the LMI data)."""
    if not isinstance(mrc, MRC):
        return  # Designer names the wrong type
    top = float(np.max(np.abs(mrc.wm)))
    with np.errstate(over="ignore"):
        bad = [float(s) for s in grid if not np.isfinite(s * top)]
    if bad:
        raise InputError(
            f"scales must keep the MRC cutoff finite (largest |wm| entry {top:g}); got {bad[0]:g}",
            argument="scales",
        )


def _prepare(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    options: DesignOptions | None,
    design_kw: dict[str, Any],
) -> Designer:
    opts = DesignOptions.resolve(options, design_kw)  # as design_eid_mrc
    if opts.objective != "feasibility":
        raise InputError(
            "the cutoff search solves feasibility problems; pass objective='feasibility' "
            "(and a gain_bound or decay_rate to make the cutoff matter)",
            argument="objective",
        )
    return Designer(plant, mrc, eid, opts, parametric=True)


def sweep_cutoff(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    scales: Any,
    options: DesignOptions | None = None,
    **design_kw: Any,
) -> CutoffSweep:
    """Feasibility of the design LMIs on a grid of cutoff scales (one compiled problem).

    Parameters
    ----------
    plant : StochasticPlant
        The plant.
    mrc : MRC
        Gives the shape of ``wm``; its cutoff is scaled.
    eid : EIDFilter
        The EID filter.
    scales : array_like of float
        Positive scales ``s`` (``wm -> s wm``).
    options : DesignOptions, optional
        Design options (``objective="feasibility"``); ``design_kw`` override them.
    **design_kw
        Fields of :class:`~eidmrc_toolbox.design.options.DesignOptions`.

    Returns
    -------
    CutoffSweep

    Raises
    ------
    InputError
        ``scales`` not a flat sequence of positive finite real numbers (bools
        refused), a scale that makes the cutoff or the LMI data overflow,
        ``options`` not a :class:`DesignOptions` (as in :func:`design_eid_mrc`),
        or an objective other than feasibility.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> sw = sweep_cutoff(ex.plant, ex.mrc, ex.eid, [0.01, 1.0], gain_bound=100.0,
    ...                   decay_rate=1e-3)
    >>> sw.feasible.tolist()
    [True, False]
    """
    grid = cutoff_scales(mrc, scales)
    designer = _prepare(plant, mrc, eid, options, design_kw)
    return CutoffSweep(points=tuple(_evaluate(designer, s) for s in grid))


def select_cutoff(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    *,
    scales: tuple[float, float] = (0.01, 1.0),
    tol: float = 0.02,
    options: DesignOptions | None = None,
    **design_kw: Any,
) -> CutoffSelection:
    """Largest cutoff scale in ``scales`` at which the design is feasible and verified.

    Bisection in ``log s`` until the bracket's ratio is below ``1 + tol``,
    assuming feasibility is monotone in ``s`` (true when the cap or decay rate
    binds harder as ``wm`` grows; :attr:`CutoffSelection.history` shows every
    point). The design at the selected scale is then verified in full
    (:func:`~eidmrc_toolbox.design.verification.verify`); if it fails, the next
    feasible scale below it is tried.

    Parameters
    ----------
    plant : StochasticPlant
        The plant.
    mrc : MRC
        Gives the shape of ``wm``; its cutoff is scaled.
    eid : EIDFilter
        The EID filter.
    scales : (float, float)
        Search range ``(lo, hi)``, ``0 < lo < hi``.
    tol : float
        Relative width of the final bracket (at least
        :data:`~eidmrc_toolbox.design.options.RELATIVE_TOLERANCE_FLOOR`).
    options : DesignOptions, optional
        Design options (``objective="feasibility"``); ``design_kw`` override them.
    **design_kw
        Fields of :class:`~eidmrc_toolbox.design.options.DesignOptions`;
        typically ``gain_bound`` and/or ``decay_rate``.

    Returns
    -------
    CutoffSelection

    Raises
    ------
    InputError
        ``scales`` not ``(lo, hi)`` with ``0 < lo < hi`` finite and the cutoff
        finite at ``hi``, a bad ``tol``, ``options`` not a :class:`DesignOptions`,
        or an objective other than feasibility.
    InfeasibleDesignError
        Already the smallest scale is infeasible.
    VerificationError
        No feasible scale passes the full verification.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> sel = select_cutoff(ex.plant, ex.mrc, ex.eid, gain_bound=100.0, decay_rate=1e-3)
    >>> sel.design.success, bool(0.01 < sel.scale < 1.0)
    (True, True)
    """
    grid = _scales(scales)
    if grid.size != 2 or not 0 < grid[0] < grid[1]:
        raise InputError(
            f"scales must be (lo, hi) with 0 < lo < hi; got {scales!r}", argument="scales"
        )
    _check_cutoffs(mrc, grid)
    lo, hi = float(grid[0]), float(grid[1])
    tol = relative_tolerance("tol", tol)
    t0 = time.perf_counter()
    designer = _prepare(plant, mrc, eid, options, design_kw)
    history = []

    def probe(s: float) -> bool:
        point = _evaluate(designer, s)
        history.append(point)
        return point.feasible

    if probe(hi):
        good, bad = hi, None
    elif not probe(lo):
        raise InfeasibleDesignError(
            f"no verified design even at the smallest cutoff scale {lo:g} "
            f"(status {history[-1].status}).",
            status=history[-1].status,
            hint="lower scales[0], raise gain_bound or lower decay_rate",
        )
    else:
        good, bad = lo, hi
        while bad / good > 1.0 + tol:
            mid = float(np.sqrt(good * bad))
            if probe(mid):
                good = mid
            else:
                bad = mid
    candidates = sorted({p.scale for p in history if p.feasible and p.scale <= good}, reverse=True)
    failures = []
    for s in candidates:
        outcome = designer.solve(cutoff_scale=s)
        if not outcome.accepted:
            failures.append(f"s={s:g}: {outcome.status}")
            continue
        try:  # timings: build = compile, solve = the whole search
            design = designer.finish(solve_time=time.perf_counter() - t0 - designer.build_time)
        except VerificationError as exc:
            failures.append(f"s={s:g}: {exc}")
            continue
        if design.status == "failed":
            assert design.verification is not None
            failures.append(f"s={s:g}: " + "; ".join(design.verification.reasons))
            continue
        return CutoffSelection(
            scale=s,
            mrc=designer.current_mrc,
            design=design,
            bracket=(s, bad),
            history=tuple(history),
        )
    raise VerificationError("no feasible cutoff scale passed verification: " + " | ".join(failures))

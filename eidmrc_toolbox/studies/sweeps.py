"""Sweeps over an executor: any parameter, and the MRC cutoff with the gains kept.

Points are split into contiguous blocks, one task per block, so whatever is
expensive to set up — a compiled cvxpy problem — is built once per block on
the worker and reused for every point of it (DPP re-solves), and only the small
per-point results travel back. By default there are as many blocks as workers.
Results come back in point order; for a fixed number of blocks they are the
same on every executor.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Mapping, Sequence, Set
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..design import Designer, DesignOptions
from ..design.cutoff import cutoff_scales
from ..eid import EIDFilter
from ..errors import InputError
from ..gains import Gains
from ..mrc import MRC
from ..plant import StochasticPlant
from .executors import open_runner

__all__ = ["CutoffSweepPoint", "cutoff_sweep", "parameter_sweep"]


def _blocks(values: Sequence, n_blocks: int) -> list[list]:
    """``values`` in ``n_blocks`` contiguous, nearly equal blocks (no empty ones)."""
    edges = np.linspace(0, len(values), min(n_blocks, len(values)) + 1).round().astype(int)
    return [list(values[a:b]) for a, b in itertools.pairwise(edges)]


@dataclass(frozen=True, eq=False)
class _SweepJob:
    evaluate: Callable
    setup: Callable | None
    context: Any


def _sweep_block(job: _SweepJob, values: list) -> list:
    state = job.context if job.setup is None else job.setup(job.context)
    return [job.evaluate(state, v) for v in values]


def _n_blocks(n_blocks, runner_workers: int) -> int:
    if n_blocks is None:
        return runner_workers
    if isinstance(n_blocks, bool) or not isinstance(n_blocks, (int, np.integer)) or n_blocks < 1:
        raise InputError(f"n_blocks must be a positive int; got {n_blocks!r}", argument="n_blocks")
    return int(n_blocks)


def parameter_sweep(
    evaluate: Callable[[Any, Any], Any],
    values: Sequence,
    *,
    setup: Callable[[Any], Any] | None = None,
    context: Any = None,
    executor=None,
    n_blocks: int | None = None,
) -> list:
    """``[evaluate(state, v) for v in values]``, block by block on ``executor``.

    Parameters
    ----------
    evaluate : callable(state, value)
        Module-level function (picklable) evaluating one point.
    values : sequence
        The points.
    setup : callable(context) -> state, optional
        Runs once per block on the worker (e.g. compiles a problem); without
        it ``state = context``.
    context : object
        Sent once per worker on Dask.
    executor : None, Executor, dask.distributed.Client or str
    n_blocks : int, optional
        Tasks; default the number of workers.

    Returns
    -------
    list
        One result per value, in order.

    Raises
    ------
    InputError
        Non-callable ``evaluate``/``setup``, ``values`` empty or not a sequence,
        bad ``n_blocks``.
    TaskError
        ``evaluate`` or ``setup`` raised a non-toolbox exception (also on the
        serial path; toolbox errors pass unchanged), see
        :mod:`~eidmrc_toolbox.studies.executors`.

    Examples
    --------
    >>> parameter_sweep(pow, [1, 2, 3], context=2)
    [2, 4, 8]
    """
    if not callable(evaluate) or (setup is not None and not callable(setup)):
        raise InputError("evaluate (and setup) must be callables", argument="evaluate")
    if (
        isinstance(values, (str, bytes, Mapping, Set))
        or not isinstance(values, (Sequence, np.ndarray))
        or (isinstance(values, np.ndarray) and values.ndim == 0)
        or len(values) == 0
    ):
        raise InputError(
            "values must be a non-empty sequence (list, tuple or array; a generator: "
            f"list(...) it first); got {values!r}",
            argument="values",
        )
    job = _SweepJob(evaluate=evaluate, setup=setup, context=context)
    with open_runner(executor) as runner:
        blocks = _blocks(list(values), _n_blocks(n_blocks, runner.workers))
        out = runner.run(_sweep_block, job, blocks)
    return [r for block in out for r in block]


@dataclass(frozen=True, eq=False)
class CutoffSweepPoint:
    """One cutoff scale of :func:`cutoff_sweep`.

    Attributes
    ----------
    scale : float
        ``s`` in ``wm -> s wm``.
    feasible : bool
        Solver certificate found and the LMI rebuilt from the loop holds
        (:meth:`~eidmrc_toolbox.design.Designer.screen`).
    status : str
        Solver status.
    gains : Gains or None
        The gains of a solved point (kept, unlike ``sweep_cutoff``).
    gain_norms : tuple of float or None
        ``(||Ko||, ||Km||, ||L||)``.
    wall_time : float
        Seconds on the worker (re-solve + screen).
    """

    scale: float
    feasible: bool
    status: str
    gains: Gains | None
    gain_norms: tuple | None
    wall_time: float


def _cutoff_setup(context) -> Designer:
    plant, mrc, eid, options = context
    return Designer(plant, mrc, eid, options, parametric=True)


def _cutoff_point(designer: Designer, scale: float) -> CutoffSweepPoint:
    t0 = time.perf_counter()
    outcome = designer.solve(cutoff_scale=scale)
    feasible, gains, norms = False, None, None
    if outcome.accepted:
        feasible, gains = designer.screen()
        norms = tuple(float(np.linalg.norm(K, 2)) for K in (gains.Ko, gains.Km, gains.L))
    return CutoffSweepPoint(
        scale=float(scale),
        feasible=bool(feasible),
        status=str(outcome.status),
        gains=gains,
        gain_norms=norms,
        wall_time=time.perf_counter() - t0,
    )


def cutoff_sweep(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    scales,
    *,
    options: DesignOptions | None = None,
    executor=None,
    n_blocks: int | None = None,
    **design_kw,
) -> list[CutoffSweepPoint]:
    """Feasibility and gains of the design on a grid of cutoff scales, on ``executor``.

    Like :func:`~eidmrc_toolbox.design.sweep_cutoff` (one compiled, DPP
    problem per block, re-solved for each scale), but the blocks run in
    parallel and each point keeps its gains.

    Parameters
    ----------
    plant, mrc, eid : specifications
    scales : sequence of float
        Positive cutoff scales.
    options : DesignOptions, optional
        ``objective="feasibility"``; ``design_kw`` override its fields.
    executor : None, Executor, dask.distributed.Client or str
    n_blocks : int, optional
        Compiled problems (tasks); default the number of workers.
    **design_kw
        Fields of :class:`~eidmrc_toolbox.design.DesignOptions`.

    Returns
    -------
    list of CutoffSweepPoint

    Raises
    ------
    InputError
        Non-positive scales, an objective other than feasibility, bad options.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> pts = cutoff_sweep(ex.plant, ex.mrc, ex.eid, [0.01, 1.0], gain_bound=100.0,
    ...                    decay_rate=1e-3)
    >>> [p.feasible for p in pts], pts[0].gains.Ko.shape
    ([True, False], (2, 2))
    """
    grid = cutoff_scales(mrc, scales)  # as sweep_cutoff: no strings, bools, 2-D, overflow
    opts = DesignOptions.resolve(options, design_kw)
    if opts.objective != "feasibility":
        raise InputError(
            "a cutoff sweep solves feasibility problems; pass objective='feasibility' "
            "(and a gain_bound or decay_rate to make the cutoff matter)",
            argument="objective",
        )
    return parameter_sweep(
        _cutoff_point,
        [float(s) for s in grid],
        setup=_cutoff_setup,
        context=(plant, mrc, eid, opts),
        executor=executor,
        n_blocks=n_blocks,
    )

"""Monte Carlo ensembles of the EID-MRC loop in blocks of paths, on any executor, resumable.

:func:`run_ensemble` is :func:`~eidmrc_toolbox.simulate.simulate_ensemble` for
runs too long for one process or one sitting. Each task integrates one block
of ``block_size`` paths and reduces it where it ran to partial statistics
(mean and centred second moment per recorded time, per-path window RMS and
peak), so the data per task back to the client is ``O(T x dim)`` plus
``O(block_size x windows x dim)``, never the paths, and a worker's memory is
bounded by the block size. The blocks are merged in path order by Chan's
pairwise update (exact up to rounding, and the same rounding on every
executor), so the statistics equal those of ``simulate_ensemble(...,
chunk_size=block_size)`` bit for bit, serial or distributed, fresh or resumed.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from ..ensemble import (
    EnsembleStatistics,
    RunOptions,
    _run_chunk,
    check_windows,
    make_job,
    merge_statistics,
    run_options,
)
from ..errors import InputError
from ..gains import Gains
from ..integrators import LinearDelaySDE, discretise
from ..scenario import Scenario
from ..simulate import eid_mrc_system
from .checkpoint import CheckpointFolder, fingerprint
from .executors import open_runner

__all__ = ["DEFAULT_BLOCK_SIZE", "block_bounds", "run_ensemble", "system_statistics"]

DEFAULT_BLOCK_SIZE = 250


def block_bounds(n: int, block_size: int) -> list[tuple[int, int]]:
    """``[(0, b), (b, 2b), ...]`` covering ``range(n)`` in blocks of ``block_size``.

    Parameters
    ----------
    n : int
        Number of items.
    block_size : int
        Items per block (the last block may be shorter).

    Returns
    -------
    list of (int, int)
        Half-open index ranges.
    """
    return [(a, min(a + block_size, n)) for a in range(0, n, block_size)]


def _ensemble_block(job, bounds: tuple[int, int]) -> dict:
    """One task: integrate paths ``bounds[0] .. bounds[1]-1`` and reduce them."""
    return _run_chunk(job, *bounds)


def system_statistics(
    system: LinearDelaySDE,
    opts: RunOptions,
    *,
    windows=(),
    window_fields=("e",),
    fields=(),
) -> EnsembleStatistics:
    """Streaming statistics of any :class:`~eidmrc_toolbox.integrators.LinearDelaySDE`, here.

    Parameters
    ----------
    system : LinearDelaySDE
        E.g. :func:`~eidmrc_toolbox.simulate.eid_mrc_system` or a perturbed loop.
    opts : RunOptions
        From :func:`~eidmrc_toolbox.ensemble.run_options` (``executor`` ignored).
    windows, window_fields, fields
        As for :func:`run_ensemble`.

    Returns
    -------
    EnsembleStatistics
    """
    wins = check_windows(windows, opts)
    disc = discretise(system, opts.dt, opts.method, noise=opts.noise)
    job = make_job(system, disc, opts, moments=fields, windows=wins, window_fields=window_fields)
    blocks = [_run_chunk(job, a, b) for a, b in block_bounds(opts.n_paths, opts.chunk_size)]
    return merge_statistics(
        blocks,
        opts,
        moments=tuple(fields),
        quantile_fields=(),
        quantile_levels=(),
        windows=wins,
        window_fields=tuple(window_fields),
    )


def _names(name: str, group, allowed) -> tuple[str, ...]:
    if (
        isinstance(group, str)
        or not isinstance(group, (Sequence, np.ndarray))
        or any(not isinstance(f, str) or f not in allowed for f in group)
    ):
        raise InputError(
            f"{name} must be a sequence of names among {tuple(allowed)}; got {group!r}",
            argument=name,
        )
    return tuple(group)


def run_ensemble(
    scenario: Scenario,
    gains: Gains,
    *,
    eid: bool = True,
    t_final: float | None = None,
    dt: float = 1e-4,
    n_paths: int = 1000,
    seed=None,
    method: str = "exponential",
    record_every: int | None = None,
    noise: bool = True,
    engine: str = "auto",
    windows=(),
    fields=("x", "e", "u"),
    window_fields=("e",),
    block_size: int = DEFAULT_BLOCK_SIZE,
    executor=None,
    checkpoint=None,
    resume: bool = False,
    progress=None,
) -> EnsembleStatistics:
    """Streaming Monte Carlo statistics of the EID-MRC loop, block by block.

    Parameters
    ----------
    scenario, gains, eid, t_final, dt, seed, method, record_every, noise, engine, windows
        As for :func:`~eidmrc_toolbox.simulate.simulate_ensemble`. Path ``i``
        draws its noise from ``SeedSequence(entropy, spawn_key=(i,))`` whatever
        the block size or executor.
    n_paths : int
        Number of paths.
    fields, window_fields : sequence of str
        Signals whose mean/std (``fields``) and per-path window RMS/peak
        (``window_fields``) are kept. No per-time quantiles: those would ship
        every recorded path back (use ``simulate_ensemble`` for them).
    block_size : int
        Paths per task; memory per worker grows with it (the delay line holds
        ``P/dt x block_size x k`` floats).
    executor : None, concurrent.futures.Executor, dask.distributed.Client or str
        Where the blocks run (see :mod:`eidmrc_toolbox.studies.executors`).
    checkpoint : str or Path, optional
        Results folder: finished blocks are written there as they arrive.
    resume : bool
        Continue the run already in ``checkpoint`` (same options and seed).
    progress : callable(fraction), optional
        Called in this process after each block.

    Returns
    -------
    EnsembleStatistics
        ``quantiles`` is empty.

    Raises
    ------
    InputError, DimensionError
        Invalid arguments, or a checkpoint folder holding a different run.
    ConvergenceError
        The loop diverged.
    WorkerLostError
        Workers died beyond the retries (finished blocks are in ``checkpoint``).

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18(t_final=0.5)
    >>> st = run_ensemble(ex, ex.paper_gains, dt=1e-3, n_paths=6, block_size=4, seed=3,
    ...                   windows=[(0.2, 0.5)])
    >>> st.n_paths, st.rms["e"].shape
    (6, (1, 6, 2))
    """
    if not isinstance(scenario, Scenario):
        raise InputError(
            f"scenario must be a Scenario; got {type(scenario).__name__}", argument="scenario"
        )
    if (
        isinstance(block_size, bool)
        or not isinstance(block_size, (int, np.integer))
        or block_size < 1
    ):
        raise InputError(
            f"block_size must be a positive int; got {block_size!r}", argument="block_size"
        )
    block_size = int(block_size)
    system = eid_mrc_system(scenario, gains, eid=eid)
    opts = run_options(
        t_final=scenario.t_final if t_final is None else t_final,
        dt=dt,
        method=method,
        n_paths=n_paths,
        seed=seed,
        record_every=record_every,
        chunk_size=block_size,
        noise=noise,
        engine=engine,
    )
    fields = _names("fields", fields, system.outputs)
    window_fields = _names("window_fields", window_fields, system.outputs)
    if progress is not None and not callable(progress):
        raise InputError("progress must be a callable(fraction) or None", argument="progress")
    wins = check_windows(windows, opts)
    disc = discretise(system, opts.dt, opts.method, noise=opts.noise)
    job = make_job(system, disc, opts, moments=fields, windows=wins, window_fields=window_fields)
    bounds = block_bounds(opts.n_paths, opts.chunk_size)
    blocks = _run_blocks(
        _ensemble_block,
        job,
        bounds,
        executor=executor,
        checkpoint=checkpoint,
        resume=resume,
        progress=progress,
        manifest={
            "kind": "ensemble",
            "seed_entropy": str(opts.seed_entropy),
            "spawn_key": list(opts.seed.spawn_key),
            "options": {
                **opts.run_info(),
                "spawn_key": list(opts.seed.spawn_key),
                "seed_entropy": str(opts.seed_entropy),
                "n_paths": opts.n_paths,
                "block_size": opts.chunk_size,
                "eid": bool(eid),
                "fields": list(fields),
                "window_fields": list(window_fields),
                "windows": [list(w) for w in wins],
            },
            "fingerprint": fingerprint(
                system,
                opts.dt,
                opts.method,
                opts.noise,
                opts.n_steps,
                opts.record_every,
                str(opts.seed_entropy),
                tuple(opts.seed.spawn_key),
                bounds,
                fields,
                wins,
                window_fields,
            ),
        },
    )
    return merge_statistics(
        blocks,
        opts,
        moments=fields,
        quantile_fields=(),
        quantile_levels=(),
        windows=wins,
        window_fields=window_fields,
        eid=bool(eid),
    )


def _run_blocks(fn, shared, items, *, executor, checkpoint, resume, progress, manifest) -> list:
    """Run ``fn(shared, item)`` per block, reusing and writing a checkpoint folder.

    Everything is validated, and the executor connected, before the folder is
    created: a bad argument or an unreachable scheduler leaves nothing behind.
    """
    if not isinstance(resume, bool):
        raise InputError(f"resume must be a bool; got {resume!r}", argument="resume")
    if checkpoint is not None and (
        isinstance(checkpoint, bool) or not isinstance(checkpoint, (str, os.PathLike))
    ):
        raise InputError(
            f"checkpoint must be a folder name (str or Path) or None; got {checkpoint!r}",
            argument="checkpoint",
        )
    if resume and checkpoint is None:
        raise InputError("resume=True needs a checkpoint folder", argument="resume")
    if progress is not None and not callable(progress):
        raise InputError("progress must be a callable(fraction) or None", argument="progress")
    results: dict[int, object] = {}
    with open_runner(executor) as runner:
        store = None
        if checkpoint is not None:
            store = CheckpointFolder(checkpoint, manifest, len(items), resume=resume)
            results = {i: store.load(i) for i in store.finished()}
        todo = [i for i in range(len(items)) if i not in results]

        def arrived(j: int, result) -> None:
            results[todo[j]] = result
            if store is not None:
                store.save(todo[j], result)
            if progress is not None:
                progress(len(results) / len(items))

        runner.run(fn, shared, [items[i] for i in todo], on_result=arrived)
    return [results[i] for i in range(len(items))]

"""Monte Carlo machinery: seeding, chunks of paths, executors, streaming statistics.

Paths are integrated in chunks of ``chunk_size`` paths, vectorised within a
chunk. Path ``i`` draws its Wiener increments from a generator seeded with
``SeedSequence(entropy, spawn_key=(i,))``, so a given seed produces the same
paths whatever the chunk size, the executor or the number of workers (and a
run with fewer paths reproduces the first paths of a larger one). Chunks are
assembled in path order, so results are also bitwise identical across
executors for a fixed ``chunk_size``.

Any :class:`concurrent.futures.Executor` can run the chunks: a
``ProcessPoolExecutor`` (scenario signals and nonlinearities must then be
picklable, as the toolbox's own are), a ``ThreadPoolExecutor``, or a Dask
``Client.get_executor()``.
"""

from __future__ import annotations

import html
import math
import pickle
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validation import as_positive_scalar, as_real_scalar
from .divergence import check_block
from .engines import check_engine
from .errors import InputError
from .integrators import METHODS, Discretisation, LinearDelaySDE, integrate_blocks
from .seeding import PathSeeds
from .workload import check_step_count, check_workload, simulation_workload

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "EnsembleStatistics",
    "RunOptions",
    "StderrProgress",
    "run_options",
]

DEFAULT_CHUNK_SIZE = 500
_DEFAULT_RECORDED = 6000  # recorded samples when record_every is not given


# ---------------------------------------------------------------- options --
@dataclass(frozen=True)
class RunOptions:
    """Validated run options shared by every simulation entry point.

    Build them with :func:`run_options`, which checks every value; the
    constructor itself does not validate.

    Parameters
    ----------
    dt : float
        Integration step (s), positive and at most ``t_final``.
    t_final : float
        Horizon (s), positive.
    n_steps : int
        Number of integration steps, ``ceil(t_final / dt)`` (see :func:`run_options`).
    method : {"exponential", "exponential-euler", "euler"}
        Integration method (:mod:`eidmrc_toolbox.integrators`).
    n_paths : int
        Number of Monte Carlo paths, at least 1.
    seed : numpy.random.SeedSequence
        Root seed; path ``i`` draws from ``SeedSequence(entropy, spawn_key=(i,))``.
    record_every : int
        Keep every ``record_every``-th step.
    chunk_size : int
        Paths integrated together per chunk, at least 1.
    noise : bool
        Keep the diffusion term (``False``: deterministic run).
    engine : str
        Block engine (:data:`~eidmrc_toolbox.engines.ENGINES`); ``"auto"``
        picks the fastest available. Engines agree to rounding.
    executor : concurrent.futures.Executor, optional
        Runs the chunks; ``None`` runs them serially. Not compared.
    progress : callable, optional
        ``progress(fraction)`` called with the fraction of the run done; ``None`` for none.
    """

    dt: float
    t_final: float
    n_steps: int
    method: str
    n_paths: int
    seed: np.random.SeedSequence
    record_every: int
    chunk_size: int
    noise: bool
    engine: str = "auto"
    executor: Executor | None = field(default=None, compare=False)
    progress: Callable[[float], None] | None = field(default=None, compare=False)

    def run_info(self) -> dict:
        """The :class:`~eidmrc_toolbox.results.RunInfo` fields of a run with these options."""
        return dict(
            dt=self.dt,
            method=self.method,
            record_every=self.record_every,
            n_steps=self.n_steps,
            seed_entropy=self.seed_entropy,
            spawn_key=tuple(self.seed.spawn_key),
            noise=self.noise,
        )

    @property
    def seed_entropy(self) -> int | Sequence[int]:
        """Entropy of the root seed: ``SeedSequence(seed_entropy)`` reproduces the run."""
        entropy = self.seed.entropy
        assert entropy is not None  # a SeedSequence draws fresh entropy when given None
        return entropy

    @property
    def n_recorded(self) -> int:
        """Number of recorded time points."""
        return self.n_steps // self.record_every + 1

    @property
    def recorded_times(self) -> np.ndarray:
        """Recorded times ``j dt`` for ``j = 0, record_every, 2 record_every, ...``."""
        return np.arange(self.n_recorded) * self.record_every * self.dt


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name} must be a positive integer; got {value!r}", argument=name)
    return int(value)


def _seed_sequence(seed) -> np.random.SeedSequence:
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if seed is None or (
        isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0
    ):
        return np.random.SeedSequence(None if seed is None else int(seed))
    raise InputError(
        f"seed must be None, a non-negative int or a numpy SeedSequence; got {seed!r}",
        argument="seed",
    )


def _step_count(t_final: float, dt: float) -> int:
    ratio = t_final / dt
    nearest = round(ratio)
    if math.isclose(ratio, nearest, rel_tol=1e-9, abs_tol=1e-9):
        return max(1, int(nearest))
    return math.ceil(ratio)


def _progress_callback(progress, total: int | None = None) -> Callable[[float], None] | None:
    if progress is None or progress is False:
        return None
    if progress is True:
        return StderrProgress(total=total)
    if callable(progress):
        return progress
    raise InputError(
        f"progress must be None, a bool or a callable(fraction); got {type(progress).__name__}",
        argument="progress",
    )


def run_options(
    *,
    dt,
    t_final,
    method: str = "exponential",
    n_paths=1,
    seed=None,
    record_every=None,
    chunk_size=DEFAULT_CHUNK_SIZE,
    noise: bool = True,
    engine: str = "auto",
    executor=None,
    progress=None,
) -> RunOptions:
    """Validate the common keyword arguments of the simulation functions.

    Parameters
    ----------
    dt : float
        Integration step (s), positive and at most ``t_final``.
    t_final : float
        Horizon (s), positive. The run has ``ceil(t_final / dt)`` steps
        (``t_final / dt`` rounded when it is an integer up to rounding).
    method : {"exponential", "exponential-euler", "euler"}
        Integration method (:mod:`eidmrc_toolbox.integrators`).
    n_paths : int
        Number of Monte Carlo paths, at least 1.
    seed : int, numpy.random.SeedSequence or None
        Root seed; a non-negative int or ``None`` (fresh entropy) becomes a
        :class:`numpy.random.SeedSequence`.
    record_every : int, optional
        Keep every ``record_every``-th step, at most the number of steps;
        default about 6000 recorded samples.
    chunk_size : int
        Paths integrated together per chunk, at least 1.
    noise : bool
        Keep the diffusion term (``False``: deterministic run).
    engine : str
        Block engine, one of :data:`~eidmrc_toolbox.engines.ENGINES`
        (``"auto"``: the fastest available).
    executor : concurrent.futures.Executor, optional
        Runs the chunks; ``None`` runs them serially.
    progress : bool or callable, optional
        ``callable(fraction)``, ``True`` for a :class:`StderrProgress` bar, or
        ``None``/``False`` for none.

    Returns
    -------
    RunOptions
        The validated options with the step count ``n_steps`` and the root
        seed as a :class:`numpy.random.SeedSequence`.

    Raises
    ------
    InputError
        A non-positive or non-finite ``dt``/``t_final``, ``dt > t_final``, an
        unknown method or engine, non-integer counts, a bad seed, an ``executor`` that
        is not a :class:`concurrent.futures.Executor`, a bad ``progress``.
    """
    dt = as_positive_scalar("dt", dt)
    t_final = as_positive_scalar("t_final", t_final)
    if dt > t_final:
        raise InputError(f"dt = {dt:g} exceeds t_final = {t_final:g}", argument="dt")
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}; got {method!r}", argument="method")
    n_paths = _positive_int("n_paths", n_paths)
    check_step_count(t_final, dt)  # before counting: t_final / dt may overflow
    n_steps = _step_count(t_final, dt)
    if record_every is None:
        record_every = max(1, n_steps // _DEFAULT_RECORDED)
    record_every = _positive_int("record_every", record_every)
    if record_every > n_steps:
        raise InputError(
            f"record_every = {record_every} exceeds the {n_steps} steps of the run",
            argument="record_every",
        )
    if executor is not None and not isinstance(executor, Executor):
        raise InputError(
            f"executor must be a concurrent.futures.Executor (e.g. ProcessPoolExecutor or a "
            f"Dask Client.get_executor()); got {type(executor).__name__}",
            argument="executor",
        )
    if not isinstance(noise, (bool, np.bool_)):
        raise InputError(f"noise must be a bool; got {noise!r}", argument="noise")
    return RunOptions(
        dt=dt,
        t_final=t_final,
        n_steps=n_steps,
        method=method,
        n_paths=n_paths,
        seed=_seed_sequence(seed),
        record_every=record_every,
        chunk_size=_positive_int("chunk_size", chunk_size),
        noise=bool(noise),
        engine=check_engine(engine),
        executor=executor,
        progress=_progress_callback(progress, n_paths),
    )


class StderrProgress:
    """A dependency-free progress bar with rate and ETA on standard error (``progress=True``).

    On a terminal the line is redrawn in place (at most every ``interval``
    seconds). Elsewhere (a Jupyter notebook, a log file) it writes one line per
    quarter of the work, so a notebook cell keeps at most four lines instead of
    hundreds of outputs.

    Parameters
    ----------
    width : int
        Characters of the bar.
    stream : file-like, optional
        Default ``sys.stderr`` at each call.
    total : int, optional
        Units of work in the whole run (the number of paths), for the rate.
    unit : str
        Name of the unit in the rate ("paths").
    interactive : bool, optional
        Redraw in place; default ``stream.isatty()``.
    clock : callable, optional
        Seconds as a float (default ``time.perf_counter``); for tests.
    interval : float
        Minimum seconds between redraws on a terminal.
    """

    def __init__(
        self,
        width: int = 40,
        stream=None,
        *,
        total: int | None = None,
        unit: str = "paths",
        interactive: bool | None = None,
        clock: Callable[[], float] | None = None,
        interval: float = 0.2,
    ):
        self.width = width
        self.stream = stream
        self.total = total
        self.unit = unit
        self.interactive = interactive
        self.interval = interval
        self._clock = clock or time.perf_counter
        self._start = self._clock()
        self._shown = -1.0
        self._drawn_at = -math.inf
        self._quarter = 0

    def __call__(self, fraction: float) -> None:
        fraction = min(max(float(fraction), 0.0), 1.0)
        now = self._clock()
        if fraction < self._shown:  # a new run with the same bar
            self._start, self._shown, self._drawn_at, self._quarter = now, -1.0, -math.inf, 0
        stream = self.stream or sys.stderr
        interactive = self.interactive
        if interactive is None:
            interactive = bool(getattr(stream, "isatty", lambda: False)())
        if interactive:
            if fraction == self._shown or (now - self._drawn_at < self.interval and fraction < 1):
                return
        else:  # one line per quarter of the work
            quarter = int(4 * fraction)
            if quarter <= self._quarter:
                return
            self._quarter = quarter
        self._shown, self._drawn_at = fraction, now
        line = f"[{'#' * int(self.width * fraction):<{self.width}}] {100 * fraction:3.0f}%"
        line += self._timing(fraction, now - self._start)
        if interactive:
            stream.write("\r" + line + ("\n" if fraction == 1.0 else ""))
        else:
            stream.write(line + "\n")
        stream.flush()

    def _timing(self, fraction: float, elapsed: float) -> str:
        if fraction <= 0.0 or elapsed <= 0.0:
            return ""
        rate = f"{fraction * self.total / elapsed:.3g} {self.unit}/s, " if self.total else ""
        if fraction == 1.0:
            return f" {rate}{elapsed:.1f} s"
        return f" {rate}{elapsed:.1f} s elapsed, ETA {elapsed * (1 - fraction) / fraction:.1f} s"


# --------------------------------------------------------------- chunks --
@dataclass(frozen=True, eq=False)
class _Job:
    """Everything one chunk needs (picklable for process pools)."""

    system: LinearDelaySDE
    disc: Discretisation
    n_steps: int
    record_every: int
    entropy: int | Sequence[int]
    spawn_key: tuple
    pool_size: int
    record: tuple  # fields kept per path at recorded times
    moments: tuple  # fields whose mean / M2 over the chunk's paths are kept
    windows: tuple  # ((start, stop), ...) for full-resolution window statistics
    window_fields: tuple
    engine: str = "auto"


def _path_seeds(job: _Job, start: int, stop: int) -> PathSeeds:
    return PathSeeds(job.entropy, tuple(job.spawn_key), start, stop, job.pool_size)


def _output(job: _Job, name: str, Z: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Output ``name`` for states ``Z`` (b, N, paths) and inputs ``g`` -> (b, dim, paths)."""
    Oz, Og = job.system.outputs[name]
    out = np.matmul(Oz, Z)
    out += (g @ Og.T)[:, :, None]
    return out


def _run_chunk(job: _Job, start: int, stop: int, on_block=None) -> dict:
    """Integrate paths ``start .. stop-1``; return recorded arrays and partial statistics."""
    n_paths, dt, every = stop - start, job.disc.dt, job.record_every
    n_rec = job.n_steps // every + 1
    dims = {k: job.system.outputs[k][0].shape[0] for k in job.system.outputs}
    rec = {k: np.empty((n_rec, n_paths, dims[k])) for k in job.record}
    mean = {k: np.empty((n_rec, dims[k])) for k in job.moments}
    m2 = {k: np.empty((n_rec, dims[k])) for k in job.moments}
    nw = len(job.windows)
    sumsq = {k: np.zeros((nw, dims[k], n_paths)) for k in job.window_fields}
    peak = {k: np.zeros((nw, dims[k], n_paths)) for k in job.window_fields}
    count = np.zeros(nw, dtype=np.int64)
    seeds = _path_seeds(job, start, stop)
    blocks = integrate_blocks(
        job.system, job.disc, job.n_steps, seeds, engine=job.engine, on_block=on_block
    )
    for n0, Z, g in blocks:
        check_block(Z, n0, dt, start)  # once per block: growth and NaN persist
        first = 0 if n0 == 0 else 1  # each step once: Z[0] is the previous block's last
        # recorded steps of the block: every ``every``-th, a strided slice of it
        r0, r1 = -(-(n0 + first) // every), (n0 + Z.shape[0] - 1) // every + 1
        if r1 > r0:
            rows = slice(r0 * every - n0, (r1 - 1) * every - n0 + 1, every)
            Zr, gr = Z[rows], g[rows]
            for k in job.record:
                rec[k][r0:r1] = _output(job, k, Zr, gr).transpose(0, 2, 1)
            for k in job.moments:
                o = _output(job, k, Zr, gr)
                mu = o.mean(axis=2)
                mean[k][r0:r1] = mu
                m2[k][r0:r1] = ((o - mu[:, :, None]) ** 2).sum(axis=2)
        if not nw:
            continue
        t = (n0 + np.arange(first, Z.shape[0])) * dt
        for w, (a, b) in enumerate(job.windows):
            i0, i1 = np.searchsorted(t, a, "left"), np.searchsorted(t, b, "left")
            if i1 <= i0:
                continue
            count[w] += i1 - i0
            sl = slice(first + i0, first + i1)  # t is sorted: the window is one slice
            for k in job.window_fields:
                o = _output(job, k, Z[sl], g[sl])
                sumsq[k][w] += np.einsum("bdp,bdp->dp", o, o)
                np.maximum(peak[k][w], np.abs(o).max(axis=0), out=peak[k][w])
    return {
        "record": rec,
        "mean": mean,
        "m2": m2,
        "count": count,
        "n": n_paths,
        "sumsq": {k: v.transpose(0, 2, 1) for k, v in sumsq.items()},
        "peak": {k: v.transpose(0, 2, 1) for k, v in peak.items()},
    }


def _bounds(n_paths: int, chunk_size: int) -> list[tuple[int, int]]:
    return [(a, min(a + chunk_size, n_paths)) for a in range(0, n_paths, chunk_size)]


def run_chunks(job: _Job, opts: RunOptions) -> list[dict]:
    """Run every chunk of ``opts.n_paths`` paths, serially or on ``opts.executor``, in order."""
    bounds = _bounds(opts.n_paths, opts.chunk_size)
    progress, total = opts.progress, len(bounds) * job.n_steps
    if opts.executor is None:
        out = []
        for c, (a, b) in enumerate(bounds):
            hook = (
                None
                if progress is None
                else (lambda steps, c=c: progress((c * job.n_steps + steps) / total))
            )
            out.append(_run_chunk(job, a, b, hook))
        return out
    if isinstance(opts.executor, ProcessPoolExecutor):
        try:
            pickle.dumps(job)
        except (pickle.PicklingError, AttributeError, TypeError) as exc:
            raise InputError(
                "a process pool needs a picklable scenario: use the toolbox's Signal classes "
                f"and a module-level nonlinearity (not a lambda) ({exc})",
                argument="executor",
            ) from exc
    futures = [opts.executor.submit(_run_chunk, job, a, b) for a, b in bounds]
    if progress is not None:
        for done, _ in enumerate(as_completed(futures), start=1):
            progress(done / len(futures))
    return [f.result() for f in futures]


def make_job(
    system: LinearDelaySDE,
    disc: Discretisation,
    opts: RunOptions,
    *,
    record=(),
    moments=(),
    windows=(),
    window_fields=(),
) -> _Job:
    """Bundle a system, its discretisation and the options into a chunk job.

    Raises
    ------
    InputError
        The run would need more memory than the machine has, or more than a
        week (:func:`~eidmrc_toolbox.workload.check_workload`).
    """

    def dims(names) -> int:
        return sum(system.outputs[k][0].shape[0] for k in names)

    check_workload(
        simulation_workload(system, disc, opts, record_dims=dims(record), moment_dims=dims(moments))
    )
    return _Job(
        system=system,
        disc=disc,
        n_steps=opts.n_steps,
        record_every=opts.record_every,
        entropy=opts.seed_entropy,
        spawn_key=tuple(opts.seed.spawn_key),
        pool_size=opts.seed.pool_size,
        record=tuple(record),
        moments=tuple(moments),
        windows=tuple(windows),
        window_fields=tuple(window_fields),
        engine=opts.engine,
    )


def concatenate_records(chunks: list[dict], names) -> dict[str, Any]:
    """Recorded per-path arrays of all chunks, joined along the path axis."""
    return {k: np.concatenate([c["record"][k] for c in chunks], axis=1) for k in names}


def _first_step_at_or_after(a: float, dt: float) -> int:
    """Smallest ``j >= 0`` with ``j * dt >= a`` in floating point (as the chunks compute ``t``)."""
    if a <= 0:
        return 0
    j = math.ceil(a / dt)
    while j > 0 and (j - 1) * dt >= a:
        j -= 1
    while j * dt < a:
        j += 1
    return j


def check_windows(windows, opts: RunOptions) -> tuple[tuple[float, float], ...]:
    """Validate ``[(start, stop), ...]`` against the run's grid; returns float pairs.

    Each window needs ``start < stop`` and at least one grid time ``j dt``
    (``j = 0 .. n_steps``) in ``[start, stop)``; beyond that it is clipped to
    the grid (the statistics use the steps inside).
    """
    if isinstance(windows, (str, bytes)) or not isinstance(windows, (Sequence, np.ndarray)):
        raise InputError(
            f"windows must be a sequence of (start, stop) pairs; got {windows!r}",
            argument="windows",
        )
    grid_end = opts.n_steps * opts.dt
    out = []
    for w in windows:
        if isinstance(w, (str, bytes)) or not isinstance(w, (Sequence, np.ndarray)) or len(w) != 2:
            raise InputError(f"windows must be (start, stop) pairs; got {w!r}", argument="windows")
        a, b = (as_real_scalar("windows", v, allow_inf=True) for v in w)  # no str, bool, NaN
        if not a < b:
            raise InputError(f"a window needs start < stop; got {w!r}", argument="windows")
        j0 = _first_step_at_or_after(a, opts.dt)
        if j0 > opts.n_steps or not j0 * opts.dt < b:
            raise InputError(
                f"window {w!r} contains no time step of the run (t = 0 .. {grid_end:g} in "
                f"steps of {opts.dt:g})",
                argument="windows",
            )
        out.append((a, b))
    return tuple(out)


# ---------------------------------------------------------- statistics --
@dataclass(frozen=True, eq=False, repr=False)
class EnsembleStatistics:
    """Monte Carlo statistics of a loop, without the paths themselves.

    Attributes
    ----------
    t : ndarray (T,)
        Recorded times.
    n_paths : int
    mean, std : dict of str -> ndarray (T, dim)
        Mean and sample standard deviation (``ddof=1``; 0 for one path) over
        paths at each recorded time.
    quantile_levels : tuple of float
    quantiles : dict of str -> ndarray (len(quantile_levels), T, dim)
        Exact quantiles over paths at each recorded time.
    windows : tuple of (float, float)
        Half-open windows ``[start, stop)``, clipped to the run's grid.
    rms, peak : dict of str -> ndarray (n_windows, n_paths, dim)
        Per path: RMS and peak ``|.|`` over the window at full resolution
        (every integration step, not only the recorded ones).
    window_samples : ndarray (n_windows,)
        Integration steps inside each window.
    dt, method, record_every, seed_entropy, eid : run metadata.
    names : dict of str to tuple of str, optional
        Channel names per signal, as on :class:`~eidmrc_toolbox.results.SimulationResult`.
    units : dict of str to str, optional
        Unit per channel name.
    """

    t: np.ndarray
    n_paths: int
    mean: dict
    std: dict
    quantile_levels: tuple
    quantiles: dict
    windows: tuple
    rms: dict
    peak: dict
    window_samples: np.ndarray
    dt: float
    method: str
    record_every: int
    seed_entropy: object
    eid: bool | None = None
    names: dict | None = None  # channel names per signal and units, as on SimulationResult
    units: dict | None = None

    def __post_init__(self):
        self.t.setflags(write=False)
        self.window_samples.setflags(write=False)
        for group in (self.mean, self.std, self.quantiles, self.rms, self.peak):
            for arr in group.values():
                arr.setflags(write=False)

    def __repr__(self) -> str:
        fields = ", ".join(sorted(set(self.mean) | set(self.quantiles)))
        return (
            f"<EnsembleStatistics {self.n_paths} paths, t = {self.t[0]:g} .. {self.t[-1]:g} s "
            f"({self.t.size} samples), dt={self.dt:g}, method={self.method}, eid={self.eid}; "
            f"signals {fields}; {len(self.windows)} windows>"
        )

    def channel_label(self, name: str, i: int) -> str:
        """Axis label of channel ``i`` of signal ``name``: ``"e_alpha [deg]"`` or ``"e[0]"``."""
        given = (self.names or {}).get(name)
        channel = given[i] if given is not None and i < len(given) else f"{name}[{i}]"
        unit = (self.units or {}).get(channel)
        return f"{channel} [{unit}]" if unit else channel

    def summary(self, name: str = "e") -> str:
        """A printable table of the window statistics of ``name`` (see :meth:`window_table`).

        Parameters
        ----------
        name : str
            A signal with window statistics (default ``"e"``).

        Returns
        -------
        str
        """
        lines = [repr(self), f"  {'window':<16} {'RMS mean over paths':<28} {'worst peak':<24}"]
        for row in self.window_table(name) if name in self.rms else []:
            win = "[{:g}, {:g})".format(*row["window"])
            rms = " ".join(f"{v:.4g}" for v in row["rms_mean"])
            peak = " ".join(f"{v:.4g}" for v in row["peak_max"])
            lines.append(f"  {win:<16} {rms:<28} {peak:<24}")
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        return "<pre>" + html.escape(self.summary()) + "</pre>"

    def band(self, name: str = "e", *, kind: str = "std", k: float = 1.0):
        """``(lower, centre, upper)``, each (T, dim): ``mean ± k std`` or outer quantiles/median.

        ``kind="quantile"`` uses the lowest and highest quantile levels and the
        median (``0.5`` must be among ``quantile_levels``). ``k >= 0``.
        """
        k = as_positive_scalar("k", k, allow_zero=True)
        if kind == "std":
            if name not in self.mean:
                raise InputError(f"no moments recorded for {name!r}", argument="name")
            m, s = self.mean[name], self.std[name]
            return m - k * s, m, m + k * s
        if kind == "quantile":
            if name not in self.quantiles:
                raise InputError(f"no quantiles recorded for {name!r}", argument="name")
            levels = list(self.quantile_levels)
            if 0.5 not in levels:
                raise InputError("quantile bands need the level 0.5 (median)", argument="kind")
            q = self.quantiles[name]
            return q[0], q[levels.index(0.5)], q[-1]
        raise InputError(f"kind must be 'std' or 'quantile'; got {kind!r}", argument="kind")

    def window_table(self, name: str = "e") -> list[dict]:
        """Per window: RMS and peak of ``name`` summarised over paths (JSON-friendly lists).

        ``rms_mean``/``rms_std`` are the mean and spread over paths of the
        per-path RMS; ``rms_pooled = sqrt(mean over paths of RMS^2)``;
        ``peak_mean`` and ``peak_max`` summarise the per-path peaks.
        """
        if name not in self.rms:
            raise InputError(f"no window statistics recorded for {name!r}", argument="name")
        rows = []
        ddof = 1 if self.n_paths > 1 else 0
        for w, window in enumerate(self.windows):
            r, p = self.rms[name][w], self.peak[name][w]
            rows.append(
                {
                    "window": list(window),
                    "samples": int(self.window_samples[w]),
                    "rms_mean": r.mean(axis=0).tolist(),
                    "rms_std": r.std(axis=0, ddof=ddof).tolist(),
                    "rms_pooled": np.sqrt((r**2).mean(axis=0)).tolist(),
                    "peak_mean": p.mean(axis=0).tolist(),
                    "peak_max": p.max(axis=0).tolist(),
                }
            )
        return rows


def merge_statistics(
    chunks: list[dict],
    opts: RunOptions,
    *,
    moments,
    quantile_fields,
    quantile_levels,
    windows,
    window_fields,
    eid: bool | None = None,
    names: dict | None = None,
    units: dict | None = None,
) -> EnsembleStatistics:
    """Combine the chunks' partial statistics (Chan's pairwise mean / M2 merge)."""
    mean, std = {}, {}
    for k in moments:
        n, mu, M2 = 0, np.empty(0), np.empty(0)
        for c in chunks:
            nb, mb, M2b = c["n"], c["mean"][k], c["m2"][k]
            if n == 0:
                n, mu, M2 = nb, mb.copy(), M2b.copy()
                continue
            delta = mb - mu
            tot = n + nb
            mu += delta * (nb / tot)
            M2 += M2b + delta**2 * (n * nb / tot)
            n = tot
        mean[k] = mu
        std[k] = np.sqrt(M2 / (n - 1)) if n > 1 else np.zeros_like(mu)
    quantiles = {}
    for k in quantile_fields:
        values = np.concatenate([c["record"][k] for c in chunks], axis=1)
        quantiles[k] = np.quantile(values, quantile_levels, axis=1)
    count = chunks[0]["count"]  # > 0: check_windows refuses windows without a step
    rms = {
        k: np.sqrt(np.concatenate([c["sumsq"][k] for c in chunks], axis=1) / count[:, None, None])
        for k in window_fields
    }
    peak = {k: np.concatenate([c["peak"][k] for c in chunks], axis=1) for k in window_fields}
    return EnsembleStatistics(
        t=opts.recorded_times,
        n_paths=opts.n_paths,
        mean=mean,
        std=std,
        quantile_levels=tuple(float(q) for q in quantile_levels),
        quantiles=quantiles,
        windows=tuple(windows),
        rms=rms,
        peak=peak,
        window_samples=count.copy(),
        dt=opts.dt,
        method=opts.method,
        record_every=opts.record_every,
        seed_entropy=opts.seed_entropy,
        eid=eid,
        names=names,
        units=units,
    )

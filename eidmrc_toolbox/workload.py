"""Workload of a simulation, estimated before it starts: steps, memory, time.

A run with ``dt = 1e-9`` or ``n_paths = 10**7`` should be refused in
milliseconds with the estimate in the message, not after minutes of swapping
or a ``MemoryError``. The estimate counts what the simulator allocates: the
per-path arrays kept at the recorded times (twice: the chunks, then their
concatenation), the per-chunk moments kept until the merge, the delay line's
ring buffer and the step buffers of one chunk. The time is a rough
single-core figure (about ten microseconds of interpreter overhead per step and
chunk plus the ``dgemm`` flops); it is only used against a one-week limit.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .errors import InputError

if TYPE_CHECKING:  # pragma: no cover - types only
    from .ensemble import RunOptions
    from .integrators import Discretisation, LinearDelaySDE

__all__ = [
    "MAX_SECONDS",
    "MAX_STEPS",
    "Workload",
    "available_memory",
    "check_step_count",
    "check_workload",
    "simulation_workload",
]

#: Longest estimated single-core run accepted (one week, in seconds).
MAX_SECONDS = 7 * 24 * 3600.0
#: Most integration steps accepted (beyond 2**53 step indices are no longer exact floats).
MAX_STEPS = float(2**53)
#: Fraction of the available memory a run may plan to use.
MEMORY_FRACTION = 0.8

_STEP_OVERHEAD = 1e-5  # s per step and chunk: the step, its recording and the loop
_FLOPS = 5e8  # sustained flop/s of one core on these small products
_BLOCK_BYTES = 2 * 8 * (1 << 20)  # the step-slot and step-matrix buffers of a chunk
_TYPICAL_DT, _TYPICAL_T_FINAL = 1e-4, 60.0


@dataclass(frozen=True)
class Workload:
    """Estimated cost of a simulation run.

    Attributes
    ----------
    n_steps : float
        Integration steps (a float: it may exceed any integer type).
    n_paths : int
        Monte Carlo paths.
    memory_bytes : float
        Peak memory of the run in one process (bytes).
    seconds : float
        Rough single-core computing time (s).
    cause : str
        The argument that drives the memory: ``"dt"`` when the delay line
        (``P / dt`` rows) dominates, ``"n_paths"`` when the kept paths do.
    """

    n_steps: float
    n_paths: int
    memory_bytes: float
    seconds: float
    cause: str = "n_paths"

    def describe(self) -> str:
        """One line: steps, paths, memory (GiB) and time."""
        return (
            f"{self.n_steps:.3g} steps x {self.n_paths} paths, about "
            f"{self.memory_bytes / 2**30:.3g} GiB and {_duration(self.seconds)}"
        )


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.3g} h"
    return f"{seconds / 86400:.3g} days"


def available_memory() -> int | None:
    """Memory the system can still give a process (bytes), or ``None`` if unknown.

    Reads ``MemAvailable`` from ``/proc/meminfo`` (Linux), else the count of
    available physical pages from ``os.sysconf``.

    Returns
    -------
    int or None
    """
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def check_step_count(t_final: float, dt: float) -> float:
    """Refuse a horizon that needs an absurd number of steps, before counting them.

    Parameters
    ----------
    t_final, dt : float
        Validated positive horizon and step (s).

    Returns
    -------
    float
        ``t_final / dt``.

    Raises
    ------
    InputError
        More than :data:`MAX_STEPS` steps (or an overflow, e.g. ``dt = 1e-300``),
        or more than :data:`MAX_SECONDS` of estimated time even for one path.
        The argument named is the one of ``dt`` and ``t_final`` farther from
        its usual value.
    """
    ratio = t_final / dt
    seconds = ratio * _STEP_OVERHEAD
    if math.isfinite(ratio) and ratio <= MAX_STEPS and seconds <= MAX_SECONDS:
        return ratio
    blame = (
        "dt"
        if abs(math.log10(dt / _TYPICAL_DT)) >= abs(math.log10(t_final / _TYPICAL_T_FINAL))
        else "t_final"
    )
    raise InputError(
        f"t_final / dt = {t_final:g} / {dt:g} = {ratio:.3g} steps: estimated at least "
        f"{_duration(seconds)} of computing (limit {_duration(MAX_SECONDS)}); "
        f"increase dt or shorten t_final",
        argument=blame,
    )


def simulation_workload(
    system: LinearDelaySDE,
    disc: Discretisation,
    opts: RunOptions,
    *,
    record_dims: int,
    moment_dims: int,
) -> Workload:
    """Estimate the cost of integrating ``system`` with ``opts``.

    Parameters
    ----------
    system : LinearDelaySDE
        The loop (its order and delayed-output size matter).
    disc : Discretisation
        Its discretisation (the delay in steps).
    opts : RunOptions
        Steps, paths, chunk size and recording interval.
    record_dims : int
        Total dimension of the signals kept per path at every recorded time.
    moment_dims : int
        Total dimension of the signals whose mean and variance are kept.

    Returns
    -------
    Workload

    Raises
    ------
    InputError
        More than ``2**53`` paths (``argument="n_paths"``).
    """
    n_paths, n_steps = opts.n_paths, float(opts.n_steps)
    if n_paths > MAX_STEPS:  # beyond exact floats: no estimate is needed to refuse
        raise InputError(f"n_paths = {n_paths:.3g} is absurdly large", argument="n_paths")
    chunk = min(opts.chunk_size, n_paths)
    n_chunks = -(-n_paths // chunk)
    n_rec = n_steps // opts.record_every + 1
    kept = 2 * 8.0 * n_rec * n_paths * record_dims  # chunks, then their concatenation
    moments = 2 * 8.0 * n_rec * moment_dims * (n_chunks + 1)  # mean and M2 per chunk
    delay_rows = 0 if system.delay is None or system.Cy is None else system.Cy.shape[0]
    delay_steps = 0.0 if disc.delay_steps is None else float(disc.delay_steps)
    ring = 8.0 * (delay_steps + 2) * delay_rows * chunk
    order = system.order
    slot = order + disc.noise_rows + 1 + 2 * delay_rows  # state, noise products, ones, delayed
    per_step = _STEP_OVERHEAD + 2.0 * order * slot * chunk / _FLOPS
    return Workload(
        n_steps=n_steps,
        n_paths=n_paths,
        memory_bytes=kept + moments + ring + _BLOCK_BYTES,
        seconds=n_steps * n_chunks * per_step,
        cause="dt" if ring > kept + moments else "n_paths",
    )


def check_workload(workload: Workload, *, memory: int | None = None) -> Workload:
    """Raise :class:`InputError` when a run would exceed the machine's memory or a week.

    Parameters
    ----------
    workload : Workload
        The estimate (:func:`simulation_workload`).
    memory : int, optional
        Memory available (bytes); default :func:`available_memory`.

    Returns
    -------
    Workload
        ``workload``, when it fits.

    Raises
    ------
    InputError
        The estimated memory exceeds :data:`MEMORY_FRACTION` of the available
        memory (the argument named is :attr:`Workload.cause`), or the estimated time exceeds
        :data:`MAX_SECONDS` (``argument="n_paths"`` for many paths, else ``"dt"``).
    """
    memory = available_memory() if memory is None else memory
    if memory is not None and workload.memory_bytes > MEMORY_FRACTION * memory:
        raise InputError(
            f"this run needs {workload.describe()}, more than the "
            f"{MEMORY_FRACTION * memory / 2**30:.3g} GiB this machine can give it: use "
            "simulate_ensemble (streaming statistics) instead of simulate, fewer paths, "
            "a larger record_every or a larger dt",
            argument=workload.cause,
        )
    if workload.seconds > MAX_SECONDS:
        raise InputError(
            f"this run needs {workload.describe()} (limit {_duration(MAX_SECONDS)}): use "
            "fewer paths, a larger dt or a shorter t_final",
            argument="n_paths" if workload.n_paths > 1 else "dt",
        )
    return workload

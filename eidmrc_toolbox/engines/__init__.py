"""Block engines: how a block of steps of a linear delay SDE is advanced.

:func:`~eidmrc_toolbox.integrators.integrate_blocks` prepares, for a block of
``b`` steps, everything that does not depend on the current state (step
matrices with the held inputs, delayed outputs, normals) and hands the
recurrence itself to an engine. Every engine computes the same recurrence::

    Z[s+1, :N] = W[s] @ Z[s]        for s = 0 .. b-1,

where ``Z[s]`` (K, paths) is step ``s``'s slot ``[z; z_w η_1; ..; z_w η_r; 1;
delayed values]``: the engine writes the noise products
``Z[s, N:N+nw] = (z[s, cols] η[s, j])_j`` (``nw = rank * width(cols)``,
block ``j`` of ``width(cols)`` rows multiplies normal ``j``) before the
product. Engines differ only in how they evaluate it, so their results agree
to rounding (see each engine's module for its bound).

Engines
-------
``"loop"``
    :mod:`~eidmrc_toolbox.engines.loop`: one BLAS ``dgemm`` per step over all
    paths (NumPy/SciPy only), always available. Best for many paths.
``"scan"``
    :mod:`~eidmrc_toolbox.engines.scan`: the block's affine recurrence as a
    two-level blocked scan, a few Python iterations per block and path
    (NumPy/SciPy only). Best for few paths without numba; it needs the
    columns of ``Φ`` and ``Ψ`` equal in every step.
``"numba"``
    :mod:`~eidmrc_toolbox.engines.compiled`: the whole block as one compiled
    kernel (needs the ``fast`` extra, ``pip install eidmrc_toolbox[fast]``):
    about 14x faster than the loop for one path. Chunks of many paths are
    split over threads (:class:`PathThreads`, :func:`path_threads`); the
    kernel releases the GIL, and given the chunk's compiled sampler each
    thread draws its paths' normals in the call that advances them.
``"auto"``
    The fastest engine available for the run (:func:`select_engine`): the
    compiled one when numba imports; else scan for chunks of up to
    :data:`~eidmrc_toolbox.engines.scan.MAX_PATHS` paths, the loop for wider ones.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from ..normals import PathNormals

__all__ = [
    "ENGINES",
    "MIN_PATHS_PER_THREAD",
    "BlockAdvance",
    "PathThreads",
    "aligned_zeros",
    "check_engine",
    "compiled_available",
    "path_threads",
    "select_engine",
]

#: Fewest paths a thread gets: below this a block's work is shorter than
#: handing it to a thread (measured on F-18: 128 paths x 49 steps take 0.2 ms).
MIN_PATHS_PER_THREAD = 128
_ALIGN = 8  # range bounds are multiples of this: each thread writes whole cache lines
_CACHE_LINE = 64  # bytes

#: ``advance(Z, W, eta, b, N, cols, rank)``; ``eta`` is ``None`` without noise.
BlockAdvance = Callable[[np.ndarray, np.ndarray, "np.ndarray | None", int, int, slice, int], None]

ENGINES = ("auto", "loop", "scan", "numba")


def _compiled_engine() -> Callable[..., None] | None:
    """The numba kernel, or ``None`` when numba is not installed (imported lazily)."""
    try:
        from .compiled import advance_block
    except ImportError:
        return None
    return advance_block


def aligned_zeros(shape: tuple[int, ...]) -> np.ndarray:
    """A C-contiguous float64 array of zeros whose data starts on a 64-byte boundary.

    NumPy aligns large arrays to 16 bytes only, and the compiled kernel's
    256-bit loads then straddle cache lines every other time: on the 2-core
    project machine a block of 1000 paths advanced 1.28x faster from a
    64-byte-aligned slot array (rows of a multiple of 8 paths are then all
    aligned). The values computed do not depend on the alignment.

    Parameters
    ----------
    shape : tuple of int
        Shape of the array.

    Returns
    -------
    numpy.ndarray
        Zeros, a view of a slightly longer buffer.
    """
    n = math.prod(shape)
    buf = np.zeros(n + _CACHE_LINE // 8)
    start = (-buf.ctypes.data % _CACHE_LINE) // 8
    return buf[start : start + n].reshape(shape)


def compiled_available(engine: str) -> bool:
    """Whether ``engine`` resolves to the compiled kernel (numba installed and wanted).

    Parameters
    ----------
    engine : str
        One of :data:`ENGINES`.

    Returns
    -------
    bool
        ``True`` for ``"auto"`` or ``"numba"`` when numba imports.

    Raises
    ------
    InputError
        ``engine`` is not a known engine name.
    """
    return check_engine(engine) in ("auto", "numba") and _compiled_engine() is not None


def path_threads(n_paths: int) -> int:
    """Threads the compiled engine uses for a chunk of ``n_paths`` paths.

    One per usable CPU (``os.sched_getaffinity``), at most ``OMP_NUM_THREADS``
    when that is set (Dask workers and batch schedulers set it to share a
    machine), and at least :data:`MIN_PATHS_PER_THREAD` paths each. The
    threads change no result: every path is computed alone, in the same order.

    Parameters
    ----------
    n_paths : int
        Paths of the chunk.

    Returns
    -------
    int
        At least 1.
    """
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    limit = os.environ.get("OMP_NUM_THREADS", "")
    if limit.isdigit() and int(limit) > 0:
        cpus = min(cpus or 1, int(limit))
    return max(1, min(cpus or 1, n_paths // MIN_PATHS_PER_THREAD))


class PathThreads:
    """Runs ``task(p0, p1)`` over contiguous ranges of a chunk's paths on threads.

    The paths are cut into ``threads`` ranges. The calling thread and a pool
    take the ranges in order, each the next one not yet taken, so a pool
    thread that starts late (other work on its core, a late wake-up) leaves
    its range to the caller instead of holding up the call: the caller waits
    only for the ranges other threads took. (Cutting each range into smaller
    pieces for finer sharing made a 1000-path F-18 run 4.5 % slower on the
    2-core project machine: more hand-overs.) A call returns when all ranges
    are done and re-raises the first error. Close it (or use it as a context
    manager) to stop the pool.

    Parameters
    ----------
    n_paths : int
        Paths of the chunk.
    threads : int
        Number of ranges (and threads, the caller's included); fewer when the
        paths do not fill them (ranges start at multiples of 8 paths).

    Raises
    ------
    InputError
        No paths or no threads.
    """

    def __init__(self, n_paths: int, threads: int):
        if n_paths < 1 or threads < 1:
            raise InputError(
                f"need at least one path and one thread; got {n_paths} paths, {threads} threads",
                argument="threads",
            )
        self.ranges = _cut(0, n_paths, threads)  # non-empty, in order
        self._pool = ThreadPoolExecutor(
            max(1, len(self.ranges) - 1), thread_name_prefix="eidmrc-paths"
        )

    def __call__(self, task: Callable[[int, int], None]) -> None:
        ranges, n = self.ranges, len(self.ranges)
        cond = threading.Condition()
        taken, done, errors = [0], [0], []

        def run() -> None:
            while True:
                with cond:
                    i = taken[0]
                    if i == n:
                        return
                    taken[0] = i + 1
                try:
                    task(*ranges[i])
                except BaseException as exc:  # re-raised in the caller
                    with cond:
                        errors.append(exc)
                finally:
                    with cond:
                        done[0] += 1
                        if done[0] == n:
                            cond.notify_all()

        for _ in self.ranges[1:]:
            self._pool.submit(run)  # a thread that starts late finds nothing left to do
        run()
        with cond:  # the ranges the pool's threads took
            cond.wait_for(lambda: done[0] == n)
        if errors:
            raise errors[0]

    def close(self) -> None:
        """Stop the pool's threads."""
        self._pool.shutdown(wait=True)

    def __enter__(self) -> PathThreads:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _cut(p0: int, p1: int, n: int) -> list[tuple[int, int]]:
    """``[p0, p1)`` in up to ``n`` contiguous non-empty ranges starting at multiples of 8."""
    step = (p1 - p0) / n / _ALIGN
    edges = sorted({min(p1, p0 + round(i * step) * _ALIGN) for i in range(n)} | {p1})
    return list(itertools.pairwise(edges))


def check_engine(engine: str) -> str:
    """Validate an engine name.

    Parameters
    ----------
    engine : str
        One of :data:`ENGINES`.

    Returns
    -------
    str
        ``engine``.

    Raises
    ------
    InputError
        ``engine`` is not a known engine name.
    """
    if engine not in ENGINES:
        raise InputError(f"engine must be one of {ENGINES}; got {engine!r}", argument="engine")
    return engine


def select_engine(
    engine: str,
    n_paths: int,
    threads: PathThreads | None = None,
    normals: PathNormals | None = None,
) -> BlockAdvance:
    """The block-advance function of ``engine`` for a chunk of ``n_paths`` paths.

    Parameters
    ----------
    engine : str
        One of :data:`ENGINES`; ``"auto"`` picks the fastest available.
    n_paths : int
        Paths integrated together.
    threads : PathThreads, optional
        Threads that share the chunk's paths (compiled engine only; the
        NumPy engines ignore it).
    normals : PathNormals, optional
        A compiled sampler from which the compiled engine draws each call's
        normals itself, into the ``eta`` it is given, in the same call per
        thread that advances the paths (compiled engine only: pass it only
        when :func:`compiled_available` is true; the NumPy engines need
        ``eta`` filled).

    Returns
    -------
    callable
        ``advance(Z, W, eta, b, N, cols, rank)`` (see the module docstring).

    Raises
    ------
    InputError
        Unknown engine, or ``"numba"`` without numba installed.
    """
    check_engine(engine)
    if engine in ("auto", "numba"):
        compiled = _compiled_engine()
        if compiled is not None:
            if threads is None and normals is None:
                return compiled
            return functools.partial(compiled, threads=threads, normals=normals)
        if engine == "numba":
            raise InputError(
                "engine='numba' needs numba: install the fast extra "
                "(pip install 'eidmrc_toolbox[fast]') or use engine='auto', 'scan' or 'loop'",
                argument="engine",
            )
    if engine in ("auto", "scan"):
        from . import scan

        if engine == "scan" or n_paths <= scan.MAX_PATHS:
            return scan.advance_block
    from .loop import advance_block

    return advance_block

"""The compiled block engine: the step recurrence as one numba kernel (the ``fast`` extra).

The kernel evaluates the contract of :mod:`eidmrc_toolbox.engines` for any
state dimension, slot size, noise rank and number of paths: per step, the
noise products ``Z[s, cols][c] η[s, j]``, then
``Z[s+1, i] = Σ_k W[s, i, k] Z[s, k]`` summed in the order ``k = 0 .. K-1``
for every path (one path: four rows' sums interleaved, the products written
to the slot; several: vectorised over tiles of paths, four terms per pass,
the products in a tile-sized scratch, so the slot's noise rows stay
unwritten). The whole block runs without returning to Python,
which is what a single path needs (the NumPy loop engine spends about 3 us
of interpreter time per step).

Agreement with the loop engine: both compute the same products; only the
order in which BLAS ``dgemm`` sums the ``K`` terms of a row differs, so a step
differs by a few units in the last place and the differences of a stable loop
do not grow. Measured on the F-18 loop with the paper's gains, one path, 60 s
at ``dt = 1e-4`` (600 000 steps, ramps and delay line active): states differ
by at most 8e-14 of their largest magnitude (x: 6e-15), outputs likewise.
Documented bound, checked by ``tests/test_engine_compiled.py``: ``1e-12``
of the largest magnitude for the plant and observer states, ``1e-10`` for
outputs that are differences of large terms (``w_hat``) and for the EID
filter state, which filters ``w_hat``. Compiled with ``fastmath`` off, so no
reassociation or fused multiply-add changes the arithmetic; the sum order
depends neither on the number of paths nor on the threads, so a path's
states are bitwise the same whichever chunk it is in and whichever thread
advances it.

Chunks of many paths are split into contiguous ranges, one per thread
(:class:`~eidmrc_toolbox.engines.PathThreads`; a range whose thread has not
started yet is taken by one that is free): the kernel releases the GIL,
and each range is a separate call on the same arrays. Given the chunk's
compiled sampler (``normals=``), each thread draws its range's normals for the
block (:mod:`~eidmrc_toolbox.engines.normals_numba`) and advances the range in
the same call, so a block is handed to the threads once, not twice with a
join in between; the normals are the sampler's, bit for bit.

numba is imported only when this module is, which happens when the engine is
first selected (``import eidmrc_toolbox`` does not import it). The kernel is
compiled on first use and cached on disk (``cache=True``), so later processes
load it instead of compiling.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba import njit, uint64

from ..normals import ziggurat_tables
from .normals_numba import _fill

if TYPE_CHECKING:
    from ..normals import PathNormals
    from . import PathThreads

__all__ = ["advance_block"]

_TILE = 128  # paths per tile: a tile of a slot (K x 128 floats) stays in L1/L2


@njit(cache=True, fastmath=False, nogil=True)
def _advance_one(Z, W, eta, b, N, c0, nc, rank):  # pragma: no cover - compiled
    """One path: four rows at a time, each a chain of scalar sums (independent chains overlap)."""
    K = Z.shape[1]
    for s in range(b):
        for j in range(rank):
            e = eta[s, j, 0]
            for c in range(nc):
                Z[s, N + j * nc + c, 0] = Z[s, c0 + c, 0] * e
        i = 0
        while i + 4 <= N:
            z = Z[s, 0, 0]
            a0, a1 = W[s, i, 0] * z, W[s, i + 1, 0] * z
            a2, a3 = W[s, i + 2, 0] * z, W[s, i + 3, 0] * z
            for k in range(1, K):
                z = Z[s, k, 0]
                a0 += W[s, i, k] * z
                a1 += W[s, i + 1, k] * z
                a2 += W[s, i + 2, k] * z
                a3 += W[s, i + 3, k] * z
            Z[s + 1, i, 0], Z[s + 1, i + 1, 0] = a0, a1
            Z[s + 1, i + 2, 0], Z[s + 1, i + 3, 0] = a2, a3
            i += 4
        while i < N:
            a0 = W[s, i, 0] * Z[s, 0, 0]
            for k in range(1, K):
                a0 += W[s, i, k] * Z[s, k, 0]
            Z[s + 1, i, 0] = a0
            i += 1


@njit(cache=True, fastmath=False, nogil=True)
def _advance_many(Z, W, eta, b, N, c0, nc, rank, first, last):  # pragma: no cover - compiled
    """Paths ``first .. last-1``: each output row accumulated over ``k``, vectorised over tiles.

    The sum runs over ``k = 0 .. K-1`` left to right, four terms per pass (the
    rounding of one term at a time, with a quarter of the loads and stores of
    the output row). The noise products go to a tile-sized scratch instead of
    the slot, and the row of ones adds its weight: the slot's memory traffic
    is what a step of many paths waits for.
    """
    K = Z.shape[1]
    nw = rank * nc
    scratch = np.empty((max(nw, 1), _TILE))
    for s in range(b):
        Zs, Zn = Z[s], Z[s + 1]
        for t0 in range(first, last, _TILE):
            # unsigned bounds: the indices need no negative-index wrapping, so the loops vectorise
            p0, p1 = uint64(t0), uint64(min(t0 + _TILE, last))
            width = p1 - p0
            for j in range(rank):
                e = eta[s, j]
                for c in range(nc):
                    zc, sc = Zs[c0 + c], scratch[j * nc + c]
                    for q in range(width):
                        sc[q] = zc[p0 + q] * e[p0 + q]
            for i in range(N):
                acc, w = Zn[i], W[s, i]
                z = Zs[0]
                for p in range(p0, p1):
                    acc[p] = w[0] * z[p]
                _add_rows(acc, w, Zs, 1, N, p0, p1)
                # the noise products, from the scratch tile (its column q is path p0 + q)
                k = 0
                while k + 4 <= nw:
                    w0, w1, w2, w3 = w[N + k], w[N + k + 1], w[N + k + 2], w[N + k + 3]
                    z0, z1, z2, z3 = scratch[k], scratch[k + 1], scratch[k + 2], scratch[k + 3]
                    for q in range(width):
                        p = p0 + q
                        acc[p] = acc[p] + w0 * z0[q] + w1 * z1[q] + w2 * z2[q] + w3 * z3[q]
                    k += 4
                while k < nw:
                    w0, z0 = w[N + k], scratch[k]
                    for q in range(width):
                        acc[p0 + q] += w0 * z0[q]
                    k += 1
                w0 = w[N + nw]  # the row of ones: w0 * 1.0 is w0
                for p in range(p0, p1):
                    acc[p] += w0
                _add_rows(acc, w, Zs, N + nw + 1, K, p0, p1)


@njit(cache=True, fastmath=False, nogil=True, inline="always")
def _add_rows(acc, w, Zs, k0, k1, p0, p1):  # pragma: no cover - compiled
    """``acc[p] += w[k] Zs[k, p]`` for ``k = k0 .. k1-1`` in order, four terms per pass."""
    k = k0
    while k + 4 <= k1:
        w0, w1, w2, w3 = w[k], w[k + 1], w[k + 2], w[k + 3]
        z0, z1, z2, z3 = Zs[k], Zs[k + 1], Zs[k + 2], Zs[k + 3]
        for p in range(p0, p1):
            acc[p] = acc[p] + w0 * z0[p] + w1 * z1[p] + w2 * z2[p] + w3 * z3[p]
        k += 4
    while k < k1:
        w0, z0 = w[k], Zs[k]
        for p in range(p0, p1):
            acc[p] += w0 * z0[p]
        k += 1


@njit(cache=True, fastmath=False, nogil=True)
def _draw_and_advance(
    Z, W, eta, b, N, c0, nc, rank, first, last, state, keys, m0, kt, wt, ft, r
):  # pragma: no cover - compiled
    """Paths ``first .. last-1``: draw their normals for ``b`` steps into ``eta``, then advance.

    One call per thread and block: the sampler's ``_fill`` and the kernel
    without a return to Python (or a join of the threads) in between.
    """
    _fill(state, keys, m0, eta, first, last, kt, wt, ft, r)
    if last - first == 1 and Z.shape[2] == 1:
        _advance_one(Z, W, eta, b, N, c0, nc, rank)
    else:
        _advance_many(Z, W, eta, b, N, c0, nc, rank, first, last)


def advance_block(
    Z: np.ndarray,
    W: np.ndarray,
    eta: np.ndarray | None,
    b: int,
    N: int,
    cols: slice,
    rank: int,
    threads: PathThreads | None = None,
    normals: PathNormals | None = None,
) -> None:
    """Advance ``b`` steps: ``Z[s+1, :N] = W[s] @ Z[s]`` (see :mod:`eidmrc_toolbox.engines`).

    Parameters
    ----------
    Z : numpy.ndarray
        Slots, shape (>= b+1, K, paths), C-contiguous; ``Z[0, :N]`` holds the
        block's initial state and rows ``N+nw:`` of ``Z[:b]`` are filled.
    W : numpy.ndarray
        Step matrices, shape (>= b, N, K).
    eta : numpy.ndarray or None
        Normals, shape (>= b, rank, paths); ``None`` without noise.
    b : int
        Steps to advance.
    N : int
        State dimension.
    cols : slice
        Columns of the state that the noise multiplies.
    rank : int
        Normals per step and path.
    threads : PathThreads, optional
        Threads that share the paths; ``None`` advances them in this thread.
    normals : PathNormals, optional
        A compiled sampler (``compiled=True``): each thread then draws its
        paths' normals for the ``b`` steps into ``eta[:b]`` itself, in the
        same call that advances them (one hand-over to the threads per call
        instead of two). ``None``: ``eta`` is already filled.
    """
    nc = cols.stop - cols.start
    n_paths = Z.shape[2]
    if eta is None or rank * nc == 0:
        eta, rank, normals = _NO_NOISE, 0, None
    c0 = cols.start
    if normals is not None:
        eta = eta[:b]  # the kernel fills every step of it
        state, keys, m0 = normals.reserve(eta)  # checks eta: the kernel does not
        z = ziggurat_tables()

        def task(p0: int, p1: int) -> None:
            _draw_and_advance(
                Z, W, eta, b, N, c0, nc, rank, p0, p1, state, keys, m0, z.k, z.w, z.f, z.r
            )

    elif n_paths == 1:

        def task(p0: int, p1: int) -> None:
            _advance_one(Z, W, eta, b, N, c0, nc, rank)

    else:

        def task(p0: int, p1: int) -> None:
            _advance_many(Z, W, eta, b, N, c0, nc, rank, p0, p1)

    if threads is None or n_paths == 1:
        task(0, n_paths)
    else:
        threads(task)


_NO_NOISE = np.zeros((0, 0, 0))

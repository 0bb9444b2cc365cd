"""The compiled block engine: the step recurrence as one numba kernel (the ``fast`` extra).

The kernel evaluates the contract of :mod:`eidmrc_toolbox.engines` for any
state dimension, slot size, noise rank and number of paths: per step, the
noise products ``Z[s, N + j w + c] = Z[s, cols][c] η[s, j]``, then
``Z[s+1, i] = Σ_k W[s, i, k] Z[s, k]`` summed in the order ``k = 0 .. K-1``
for every path (one path: four rows' sums interleaved; several: vectorised
over tiles of paths). The whole block runs without returning to Python,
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
(:class:`~eidmrc_toolbox.engines.PathThreads`): the kernel releases the GIL,
and each range is a separate call on the same arrays.

numba is imported only when this module is, which happens when the engine is
first selected (``import eidmrc_toolbox`` does not import it). The kernel is
compiled on first use and cached on disk (``cache=True``), so later processes
load it instead of compiling.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numba import njit, uint64

if TYPE_CHECKING:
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
    """Paths ``first .. last-1``: each output row accumulated over ``k``, vectorised over tiles."""
    K = Z.shape[1]
    for s in range(b):
        Zs, Zn = Z[s], Z[s + 1]
        for t0 in range(first, last, _TILE):
            # unsigned bounds: the indices need no negative-index wrapping, so the loops vectorise
            p0, p1 = uint64(t0), uint64(min(t0 + _TILE, last))
            for j in range(rank):
                for c in range(nc):
                    row = N + j * nc + c
                    for p in range(p0, p1):
                        Zs[row, p] = Zs[c0 + c, p] * eta[s, j, p]
            for i in range(N):
                w = W[s, i, 0]
                for p in range(p0, p1):
                    Zn[i, p] = w * Zs[0, p]
                # four terms per pass, added left to right: the rounding of the
                # one-at-a-time sum, with a quarter of the loads and stores of Zn
                k = 1
                while k + 4 <= K:
                    w0, w1, w2, w3 = W[s, i, k], W[s, i, k + 1], W[s, i, k + 2], W[s, i, k + 3]
                    z0, z1, z2, z3 = Zs[k], Zs[k + 1], Zs[k + 2], Zs[k + 3]
                    for p in range(p0, p1):
                        Zn[i, p] = Zn[i, p] + w0 * z0[p] + w1 * z1[p] + w2 * z2[p] + w3 * z3[p]
                    k += 4
                while k < K:
                    w = W[s, i, k]
                    for p in range(p0, p1):
                        Zn[i, p] += w * Zs[k, p]
                    k += 1


def advance_block(
    Z: np.ndarray,
    W: np.ndarray,
    eta: np.ndarray | None,
    b: int,
    N: int,
    cols: slice,
    rank: int,
    threads: PathThreads | None = None,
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
    """
    nc = cols.stop - cols.start
    n_paths = Z.shape[2]
    if eta is None or rank * nc == 0:
        eta, rank = _NO_NOISE, 0
    if n_paths == 1:
        _advance_one(Z, W, eta, b, N, cols.start, nc, rank)
    elif threads is None:
        _advance_many(Z, W, eta, b, N, cols.start, nc, rank, 0, n_paths)
    else:
        threads(lambda p0, p1: _advance_many(Z, W, eta, b, N, cols.start, nc, rank, p0, p1))


_NO_NOISE = np.zeros((0, 0, 0))

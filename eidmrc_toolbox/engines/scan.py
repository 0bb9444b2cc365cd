"""The NumPy scan engine: a block's recurrence in few Python iterations, for few paths.

Within a block every column of the step slot but the state is known in
advance, so the step of :mod:`eidmrc_toolbox.engines` is affine in the state::

    z[s+1] = A_s z[s] + c_s,   A_s = Φ + Σ_j η_j[s] Ψ_j E,   c_s = W[s][:, N+nw:] @ Z[s, N+nw:]

(``E`` selects the noise columns; ``A_s`` and ``c_s`` differ per path). The
block of ``b`` steps is cut into ``m`` segments of ``L`` steps (``L`` about
``sqrt(b / 6)``) and evaluated in three passes, each vectorised over segments
and paths:

1. *Segments* (``L`` iterations): every segment, started from zero, carries
   its transition product and its affine offset ``[T_k | p_k]`` (``N + 1``
   columns per segment and path), one ``dgemm`` of ``[Φ, Ψ]`` per iteration.
2. *Chain* (``m`` iterations): the segment start states
   ``z_{k+1} = T_k z_k + p_k`` (one small batched product each).
3. *Fill* (``L`` iterations): every segment from its start state again,
   writing all states (two ``dgemm`` per iteration).

So a block costs about ``2 L + m`` Python iterations instead of ``b``, and
``N + 2`` times the loop engine's arithmetic, in large products. The engine
relies on the first ``N + nw`` columns of ``W[s]`` (``Φ``, ``Ψ``) being the
same in every step, as :func:`~eidmrc_toolbox.integrators.integrate_blocks`
builds them; everything after them may change per step.

Memory: besides the slots, ``b x paths x (N + rank) x 2`` floats (offsets,
states, normals) and ``m x paths x (N + nw) x (N + 1)`` for the segment
products; the engine works on at most :data:`MAX_PATHS` paths at a time (more
are split into groups, correct but slower than the loop engine), so its
memory stays below a few times that of the block's slots.

Rounding: pass 3 repeats the loop engine's per-step arithmetic inside each
segment; only the segment start states differ, by the rounding of the chained
products (``L`` factors), which a stable loop contracts and an unstable one
amplifies no more than the state itself. Measured against the loop engine on
the F-18 loop over 60 s (600k steps, dt = 1e-4, noise on, fast modes at
``|λ| = 5.5e4``; the paper's and the designed gains): the largest state
difference is below ``1e-12`` of the largest state; with a growing mode the
difference stays below ``1e-12`` of the current state (``tests/test_engine_scan.py``
checks ``1e-11`` on every case).
"""

from __future__ import annotations

import math

import numpy as np

from .loop import _gemm
from .loop import advance_block as _advance_loop

__all__ = ["MAX_PATHS", "MIN_STEPS", "advance_block"]

#: Paths advanced together; larger chunks are split into groups of this size.
MAX_PATHS = 8
#: Blocks shorter than this go to the loop engine (the passes' overhead would dominate).
MIN_STEPS = 64
_SINGLE_THREAD_GEMM = 1 << 18  # OpenBLAS runs a dgemm with m n k below this on one thread


def segment_length(b: int, N: int, R: int, n_paths: int) -> int:
    """Steps per segment for a block of ``b`` steps.

    About ``sqrt(b / 5)``, which balances the ``5 L`` Python calls of passes 1
    and 3 against the ``m = b / L`` of the chain; longer when pass 1's product
    (``N x R`` times ``R x (N + 1) m paths``) would otherwise reach OpenBLAS's
    threading threshold (``m n k = 2^18``): for products this thin its threads
    cost far more than they give (30x slower on a busy two-core machine).

    Parameters
    ----------
    b : int
        Steps in the block.
    N : int
        State dimension.
    R : int
        Rows of a slot that ``[Φ, Ψ]`` multiplies (state and noise products).
    n_paths : int
        Paths advanced together.

    Returns
    -------
    int
        ``L``, between 1 and ``b``.
    """
    L = max(2, round(math.sqrt(b / 5)))
    m_max = max(1, (_SINGLE_THREAD_GEMM - 1) // (N * R * (N + 1) * n_paths))
    return max(1, min(b, max(L, -(-b // m_max))))


def advance_block(
    Z: np.ndarray, W: np.ndarray, eta: np.ndarray | None, b: int, N: int, cols: slice, rank: int
) -> None:
    """Advance ``b`` steps: ``Z[s+1, :N] = W[s] @ Z[s]`` (see :mod:`eidmrc_toolbox.engines`).

    Parameters
    ----------
    Z : numpy.ndarray
        Slots, shape (>= b+1, K, paths); ``Z[0, :N]`` holds the block's initial
        state and rows ``N+nw:`` of ``Z[:b]`` are filled.
    W : numpy.ndarray
        Step matrices, shape (>= b, N, K); columns ``:N+nw`` equal in every step.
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
    """
    if b < MIN_STEPS:
        _advance_loop(Z, W, eta, b, N, cols, rank)
        return
    n_paths = Z.shape[2]
    for lo in range(0, n_paths, MAX_PATHS):
        group = slice(lo, min(lo + MAX_PATHS, n_paths))
        e = None if eta is None else eta[:b, :, group]
        _advance_group(Z[: b + 1, :, group], W, e, b, N, cols, rank)


def _advance_group(
    Z: np.ndarray, W: np.ndarray, eta: np.ndarray | None, b: int, N: int, cols: slice, rank: int
) -> None:
    P = Z.shape[2]
    nc = cols.stop - cols.start
    nw = rank * nc if eta is not None else 0
    R = N + nw  # slot rows the shared matrix [Φ, Ψ] multiplies
    L = segment_length(b, N, R, P)
    m = -(-b // L)  # the last segment is padded with steps of zero input and noise
    PhiPsi = np.ascontiguousarray(W[0, :, :R])

    # c_s of every step; slots S (L, R, m, P): S[i, :N, k] will hold z[k L + i],
    # and holds c[k L + i - 1] until pass 3 adds A z to it
    c = np.zeros((m, L, N, P))
    np.matmul(W[:b, :, R:], Z[:b, R:], out=c.reshape(m * L, N, P)[:b])
    S = np.empty((L, R, m, P))
    S[1:, :N] = c[:, :-1].transpose(1, 2, 0, 3)
    c_last = np.ascontiguousarray(c[:, -1].transpose(1, 0, 2))  # (N, m, P)
    if nw:
        assert eta is not None
        e = np.zeros((m * L, rank, P))
        e[:b] = eta[:b]
        etaL = np.ascontiguousarray(e.reshape(m, L, rank, P).transpose(1, 2, 0, 3))

    # pass 1: [T_k | p_k] of every segment started from [I | 0]
    X = np.zeros((2, R, N + 1, m, P))
    X[0, :N, :N] = np.eye(N)[:, :, None, None]
    for i in range(L):
        cur, nxt = X[i % 2], X[(i + 1) % 2]
        if nw:
            np.multiply(
                cur[None, cols], etaL[i][:, None, None], out=cur[N:].reshape(rank, nc, N + 1, m, P)
            )
        _gemm(cur.reshape(R, -1).T, PhiPsi.T, 0.0, nxt[:N].reshape(N, -1).T)
        nxt[:N, N] += S[i + 1, :N] if i + 1 < L else c_last
    TP = np.ascontiguousarray(X[L % 2, :N].transpose(2, 3, 0, 1))  # (m, P, N, N+1)

    # pass 2: segment start states z_{k+1} = T_k z_k + p_k (homogeneous coordinate)
    starts = np.ones((m + 1, P, N + 1, 1))
    starts[0, :, :N, 0] = Z[0, :N].T
    for k in range(m):
        np.matmul(TP[k], starts[k], out=starts[k + 1, :, :N])

    # pass 3: every state from its segment's start, one dgemm per step of a segment
    S[0, :N] = starts[:m, :, :N, 0].transpose(2, 0, 1)
    for i in range(L - 1):
        cur = S[i]
        if nw:
            np.multiply(cur[None, cols], etaL[i][:, None], out=cur[N:].reshape(rank, nc, m, P))
        _gemm(cur.reshape(R, -1).T, PhiPsi.T, 1.0, S[i + 1, :N].reshape(N, -1).T)
    steps = S[:, :N].transpose(2, 0, 1, 3).reshape(m * L, N, P)  # z[0 .. m L - 1]
    last = min(b, m * L - 1)
    Z[1 : last + 1, :N] = steps[1 : last + 1]
    if b == m * L:
        Z[b, :N] = starts[m, :, :N, 0].T

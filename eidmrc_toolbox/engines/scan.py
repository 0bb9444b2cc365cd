"""The NumPy scan engine: a block's recurrence in few Python iterations, for few paths.

Within a block every column of the step slot but the state is known in
advance, so the step of :mod:`eidmrc_toolbox.engines` is affine in the state::

    z[s+1] = A_s z[s] + c_s,   A_s = Φ + Σ_j η_j[s] Ψ_j E,   c_s = W[s][:, N+nw:] @ Z[s, N+nw:]

(``E`` selects the noise columns). Path by path, the block of ``b`` steps is
cut into ``m`` segments of ``L`` steps (:func:`segment_length`, about
``sqrt(b / 5)``) and evaluated in three passes, each vectorised over the
segments:

1. *Segments* (``L`` iterations): every segment, started from ``[I | 0]``,
   carries its transition product and affine offset ``[T_k | p_k]``
   (``N + 1`` columns per segment and path): one ``dgemm`` of ``[Φ, Ψ]`` per
   iteration, after the noise products of all those columns.
2. *Chain* (``m`` iterations): the segment start states
   ``z_{k+1} = T_k z_k + p_k`` (one small batched product each).
3. *Fill* (``L - 1`` iterations): every segment again from its start state,
   one ``dgemm`` per iteration writing the next state of every segment.

So a block costs about ``2 L + m`` Python iterations instead of ``b``, and
about ``N + 2`` times the loop engine's arithmetic, in larger products. The
engine relies on the first ``N + nw`` columns of ``W[s]`` (``Φ``, ``Ψ``) being
the same in every step, as :func:`~eidmrc_toolbox.integrators.integrate_blocks`
builds them (a test checks it); the columns after them may change per step. It
does not leave the noise products in ``Z[s, N:N+nw]`` (nothing reads them).

Memory: besides the slots, about ``b x (2 N + nw + 2 rank)`` floats (offsets
and states in the passes' layout, normals) and ``3 m x (N + nw) x (N + 1)`` for
the segment products, of one path at a time: at most three times the slots of
one path, whatever the number of paths. The cost grows with the paths (one
pass per path) while the loop engine's barely does: ``"auto"`` uses this engine
for at most :data:`MAX_PATHS` paths per chunk (break-even near 5 on the F-18
loop, ``benchmarks/bench_engines.py``).

Rounding: pass 3 repeats the loop engine's arithmetic inside each segment;
only the segment start states differ, by the rounding of the chained products
(``L`` factors), which a stable loop contracts and a growing one amplifies no
more than the state itself. Measured against the loop engine (every state of
every step, ``benchmarks/bench_engines.py``) on the F-18 loop over 60 s
(600k steps, dt = 1e-4, noise on, fast modes at ``|λ| = 5.5e4``) with the
paper's and the designed gains: the difference stays below ``1e-13`` of the
largest state so far; with a mode growing 2e5-fold (drift ``M + 1.2 I``),
below ``5e-13`` of it. ``tests/test_engine_scan.py``
checks ``1e-11`` on shorter runs of the F-18 loop, a non-square plant with
large noise, a stiff loop (``|λ| dt = 50``) and a growing one, and the exact
step response.
"""

from __future__ import annotations

import math

import numpy as np

from .loop import _gemm
from .loop import advance_block as _advance_loop

__all__ = ["MAX_PATHS", "MIN_STEPS", "advance_block", "segment_length"]

#: Most paths per chunk for which ``"auto"`` picks this engine (measured break-even near 5).
MAX_PATHS = 4
#: Blocks shorter than this go to the loop engine (the passes' overhead would dominate).
MIN_STEPS = 64
_SINGLE_THREAD_GEMM = 1 << 18  # OpenBLAS runs a dgemm with m n k below this on one thread


def segment_length(b: int, N: int, R: int) -> int:
    """Steps per segment for a block of ``b`` steps.

    About ``sqrt(b / 5)``, which balances the ``5 L`` Python calls of passes 1
    and 3 against the ``m = b / L`` of the chain; longer when pass 1's product
    (``N x R`` times ``R x (N + 1) m``) would otherwise reach OpenBLAS's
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

    Returns
    -------
    int
        ``L``, between 1 and ``b``.
    """
    L = max(2, round(math.sqrt(b / 5)))
    m_max = max(1, (_SINGLE_THREAD_GEMM - 1) // (N * R * (N + 1)))
    return max(1, min(b, max(L, -(-b // m_max))))


def advance_block(
    Z: np.ndarray, W: np.ndarray, eta: np.ndarray | None, b: int, N: int, cols: slice, rank: int
) -> None:
    """Advance ``b`` steps: ``Z[s+1, :N] = W[s] @ Z[s]`` (see :mod:`eidmrc_toolbox.engines`).

    One path after the other: a path's states do not depend on the other
    paths of its chunk (bit for bit for the same blocks; the segments follow
    the blocks, so a different blocking changes them by rounding only).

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
    for p in range(Z.shape[2]):
        _advance_path(Z[: b + 1, :, p], W, None if eta is None else eta[:b, :, p], b, N, cols)


def _advance_path(
    Z: np.ndarray, W: np.ndarray, eta: np.ndarray | None, b: int, N: int, cols: slice
) -> None:
    """:func:`advance_block` for one path: ``Z`` (b+1, K), ``eta`` (b, rank) or ``None``."""
    nc = cols.stop - cols.start
    rank = 0 if eta is None else eta.shape[1]
    nw = rank * nc
    R = N + nw  # slot rows the shared matrix [Φ, Ψ] multiplies
    L = segment_length(b, N, R)
    m = -(-b // L)  # the last segment is padded with steps of zero input and noise
    PhiPsi = np.ascontiguousarray(W[0, :, :R])

    # c_s of every step; slots S (L, R, m): S[i, :N, k] will hold z[k L + i],
    # and holds c[k L + i - 1] until pass 3 adds A z to it
    c = np.zeros((m, L, N))
    np.matmul(W[:b, :, R:], Z[:b, R:, None], out=c.reshape(m * L, N, 1)[:b])
    S = np.empty((L, R, m))
    S[1:, :N] = c[:, :-1].transpose(1, 2, 0)
    c_last = np.ascontiguousarray(c[:, -1].T)  # (N, m)
    if eta is not None:
        e = np.zeros((m * L, rank))
        e[:b] = eta
        etaL = np.ascontiguousarray(e.reshape(m, L, rank).transpose(1, 2, 0))  # (L, rank, m)

    # pass 1: [T_k | p_k] of every segment started from [I | 0]
    X = np.zeros((2, R, N + 1, m))
    X[0, :N, :N] = np.eye(N)[:, :, None]
    for i in range(L):
        cur, nxt = X[i % 2], X[(i + 1) % 2]
        if nw:
            np.multiply(
                cur[None, cols], etaL[i][:, None, None], out=cur[N:].reshape(rank, nc, N + 1, m)
            )
        _gemm(cur.reshape(R, -1).T, PhiPsi.T, 0.0, nxt[:N].reshape(N, -1).T)
        nxt[:N, N] += S[i + 1, :N] if i + 1 < L else c_last
    TP = np.ascontiguousarray(X[L % 2, :N].transpose(2, 0, 1))  # (m, N, N+1)

    # pass 2: segment start states z_{k+1} = T_k z_k + p_k (homogeneous coordinate)
    starts = np.ones((m + 1, N + 1))
    starts[0, :N] = Z[0, :N]
    for k in range(m):
        np.dot(TP[k], starts[k], out=starts[k + 1, :N])

    # pass 3: every state from its segment's start, one dgemm per step of a segment
    S[0, :N] = starts[:m, :N].T
    for i in range(L - 1):
        cur = S[i]
        if nw:
            np.multiply(cur[None, cols], etaL[i][:, None], out=cur[N:].reshape(rank, nc, m))
        _gemm(cur.T, PhiPsi.T, 1.0, S[i + 1, :N].T)
    steps = S[:, :N].transpose(2, 0, 1).reshape(m * L, N)  # z[0 .. m L - 1]
    last = min(b, m * L - 1)
    Z[1 : last + 1, :N] = steps[1 : last + 1]
    if b == m * L:
        Z[b, :N] = starts[m, :N]

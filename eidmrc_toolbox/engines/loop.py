"""The NumPy block engine: one BLAS ``dgemm`` per step, vectorised over paths."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg.blas import dgemm

__all__ = ["advance_block"]


def _make_gemm() -> Callable[[np.ndarray, np.ndarray, float, np.ndarray], None]:
    """``gemm(a, b, beta, c)``: ``c[:] = a @ b + beta c`` in place, for F-contiguous arrays.

    SciPy's ``dgemm(overwrite_c=1)`` writes into ``c`` without a temporary;
    should a SciPy build copy ``c`` instead, fall back to numpy.
    """
    probe = np.ones((3, 2))
    dgemm(1.0, np.ones((2, 2), order="F"), np.ones((3, 2)).T, 1.0, probe.T, overwrite_c=1)
    if np.all(probe == 3.0):

        def gemm(a, b, beta, c):
            dgemm(1.0, a, b, beta, c, overwrite_c=1)
    else:  # pragma: no cover - depends on the SciPy build

        def gemm(a, b, beta, c):
            c *= beta
            c += a @ b

    return gemm


_gemm = _make_gemm()


def advance_block(
    Z: np.ndarray, W: np.ndarray, eta: np.ndarray | None, b: int, N: int, cols: slice, rank: int
) -> None:
    """Advance ``b`` steps: ``Z[s+1, :N] = W[s] @ Z[s]`` (see :mod:`eidmrc_toolbox.engines`).

    Two calls per step (a multiply for the noise products and a ``dgemm``
    that writes the next state in place), no allocation.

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
    """
    nc = cols.stop - cols.start
    nw = rank * nc
    for s in range(b):
        z = Z[s]
        if nw:
            assert eta is not None
            np.multiply(z[None, cols], eta[s, :, None], out=z[N : N + nw].reshape(rank, nc, -1))
        _gemm(z.T, W[s].T, 0.0, Z[s + 1, :N].T)

"""Matrices affine in one decision vector, assembled sparsely for cvxpy.

``vec(M) = F x + c`` (column-major ``vec``, ``F`` dense for small problems or
sparse CSR). Block LMIs assembled this way reach cvxpy as one sparse product
per constraint, which compiles in a few milliseconds instead of the ~100 ms of
a tree of ``bmat``/``matmul`` atoms. Used by :mod:`.problem` only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

__all__ = ["Affine", "Space", "bmat", "scalar_eye", "sym_blocks", "symmetrize"]


class Affine:
    """``M(x)`` with ``vec(M) = F @ x + c``.

    Parameters
    ----------
    F : numpy.ndarray or scipy.sparse.csr_array
        ``(rows * cols, nv)`` coefficients (dense for small problems).
    c : numpy.ndarray
        ``(rows * cols,)`` constant part.
    shape : (int, int)
        ``(rows, cols)`` of ``M``.

    Notes
    -----
    ``ndarray @ Affine`` works (``__array_ufunc__ = None`` hands it to
    :meth:`__rmatmul__`).
    """

    __array_ufunc__ = None  # make ``ndarray @ Affine`` call Affine.__rmatmul__

    def __init__(self, F, c: np.ndarray, shape: tuple[int, int]):
        self.F, self.c, self.shape = F, c, shape

    @property
    def nv(self) -> int:
        return self.F.shape[1]

    @property
    def dense(self) -> bool:
        return isinstance(self.F, np.ndarray)

    @staticmethod
    def const(M, nv: int, dense: bool) -> Affine:
        M = np.atleast_2d(np.asarray(M, dtype=float))
        return Affine(_zeros(M.size, nv, dense), M.reshape(-1, order="F"), M.shape)

    def _lift(self, other) -> Affine:
        if isinstance(other, Affine):
            if other.shape != self.shape:
                raise ValueError(f"shapes {self.shape} and {other.shape} differ")
            return other
        M = np.broadcast_to(np.asarray(other, dtype=float), self.shape)
        return Affine.const(M, self.nv, self.dense)

    def __add__(self, other) -> Affine:
        other = self._lift(other)
        return Affine(self.F + other.F, self.c + other.c, self.shape)

    __radd__ = __add__

    def __neg__(self) -> Affine:
        return Affine(-self.F, -self.c, self.shape)

    def __sub__(self, other) -> Affine:
        return self + (-self._lift(other))

    def __rsub__(self, other) -> Affine:
        return self._lift(other) - self

    def __mul__(self, a: float) -> Affine:
        return Affine(self.F * float(a), self.c * float(a), self.shape)

    __rmul__ = __mul__

    def __rmatmul__(self, L) -> Affine:  # L @ self: vec(L M) = (I kron L) vec(M)
        L = np.atleast_2d(np.asarray(L, dtype=float))
        r, c = self.shape
        shape = (L.shape[0], c)
        const = (L @ self.c.reshape(self.shape, order="F")).reshape(-1, order="F")
        if self.dense:
            F3 = np.tensordot(L, self.F.reshape((r, c, -1), order="F"), axes=(1, 0))
            return Affine(F3.reshape((shape[0] * c, -1), order="F"), const, shape)
        K = sp.kron(sp.eye_array(c), sp.csr_array(L), format="csr")
        return Affine(K @ self.F, const, shape)

    def __matmul__(self, R) -> Affine:  # self @ R: vec(M R) = (R' kron I) vec(M)
        R = np.atleast_2d(np.asarray(R, dtype=float))
        r, c = self.shape
        shape = (r, R.shape[1])
        const = (self.c.reshape(self.shape, order="F") @ R).reshape(-1, order="F")
        if self.dense:
            F3 = np.tensordot(self.F.reshape((r, c, -1), order="F"), R, axes=(1, 0))
            return Affine(
                F3.transpose(0, 2, 1).reshape((r * shape[1], -1), order="F"), const, shape
            )
        K = sp.kron(sp.csr_array(R.T), sp.eye_array(r), format="csr")
        return Affine(K @ self.F, const, shape)

    @property
    def T(self) -> Affine:
        r, c = self.shape
        perm = _transpose_perm(r, c)
        return Affine(self.F[perm], self.c[perm], (c, r))

    def value(self, x: np.ndarray) -> np.ndarray:
        return (self.F @ x + self.c).reshape(self.shape, order="F")

    def expression(self, x: cp.Expression) -> cp.Expression:
        F = sp.csr_array(self.F) if self.dense else self.F
        return cp.reshape(F @ x + self.c, self.shape, order="F")


def _zeros(rows: int, nv: int, dense: bool):
    return np.zeros((rows, nv)) if dense else sp.csr_array((rows, nv))


def _transpose_perm(r: int, c: int) -> np.ndarray:
    """``vec(M')[i] = vec(M)[perm[i]]`` for an r x c matrix M."""
    return np.arange(r * c).reshape((r, c), order="F").reshape(-1, order="C")


def bmat(
    blocks: Sequence[Sequence], rows: Sequence[int], cols: Sequence[int], nv: int, dense: bool
) -> Affine:
    """Block matrix from ``Affine`` / ndarray / ``None`` (zero) blocks of the given sizes.

    Parameters
    ----------
    blocks : sequence of sequences
        Rows of blocks: ``Affine``, array-like or ``None`` (zero).
    rows, cols : sequence of int
        Block row heights and column widths.
    nv : int
        Length of the decision vector.
    dense : bool
        Dense or sparse coefficients.

    Returns
    -------
    Affine
    """
    R, C = sum(rows), sum(cols)
    r_off, c_off = np.cumsum([0, *rows]), np.cumsum([0, *cols])
    const = np.zeros(R * C)
    F: Any = np.zeros((R * C, nv)) if dense else None
    Fr: list[np.ndarray] = []
    Fc: list[np.ndarray] = []
    Fv: list[np.ndarray] = []
    for bi, line in enumerate(blocks):
        for bj, blk in enumerate(line):
            if blk is None:
                continue
            blk = blk if isinstance(blk, Affine) else Affine.const(blk, nv, dense)
            br, bc = rows[bi], cols[bj]
            if blk.shape != (br, bc):
                raise ValueError(f"block ({bi}, {bj}) has shape {blk.shape}, expected {(br, bc)}")
            t = np.arange(br * bc)
            where = (r_off[bi] + t % br) + (c_off[bj] + t // br) * R
            const[where] += blk.c
            if dense:
                F[where] += blk.F
            else:
                coo = blk.F.tocoo()
                Fr.append(where[coo.row])
                Fc.append(coo.col)
                Fv.append(coo.data)
    if not dense:
        F = (
            sp.csr_array(
                (np.concatenate(Fv), (np.concatenate(Fr), np.concatenate(Fc))), shape=(R * C, nv)
            )
            if Fr
            else sp.csr_array((R * C, nv))
        )
    return Affine(F, const, (R, C))


def symmetrize(M: Affine) -> Affine:
    """``(M + M') / 2``, bitwise symmetric (so the solver sees an exactly symmetric LMI).

    Parameters
    ----------
    M : Affine
        A square affine matrix.

    Returns
    -------
    Affine
    """
    perm = _transpose_perm(*M.shape)
    F = 0.5 * (M.F + M.F[perm])
    if not M.dense:
        F.eliminate_zeros()
    return Affine(F, 0.5 * (M.c + M.c[perm]), M.shape)


def sym_blocks(upper: dict, sizes: Sequence[int], nv: int, dense: bool) -> Affine:
    """Symmetric block matrix from its diagonal and upper blocks ``{(i, j): block}``.

    Parameters
    ----------
    upper : dict of (int, int) -> Affine or array_like
        Blocks with ``i <= j``; the lower ones are their transposes.
    sizes : sequence of int
        Block sizes.
    nv : int
        Length of the decision vector.
    dense : bool
        Dense or sparse coefficients.

    Returns
    -------
    Affine
    """
    k = len(sizes)
    grid = [[None] * k for _ in range(k)]
    for (i, j), blk in upper.items():
        blk = blk if isinstance(blk, Affine) else Affine.const(blk, nv, dense)
        grid[i][j] = blk
        if i != j:
            grid[j][i] = blk.T
    return symmetrize(bmat(grid, sizes, sizes, nv, dense))


class Space:
    """Named matrix variables packed into one vector (symmetric ones by their lower triangle)."""

    def __init__(self):
        self.size = 0
        self.dense = True
        self.layout: dict[str, tuple[str, tuple[int, int], int]] = {}

    def _add(self, name: str, kind: str, shape: tuple[int, int], length: int) -> None:
        self.layout[name] = (kind, shape, self.size)
        self.size += length

    def symmetric(self, name: str, n: int) -> str:
        self._add(name, "sym", (n, n), n * (n + 1) // 2)
        return name

    def full(self, name: str, r: int, c: int) -> str:
        self._add(name, "full", (r, c), r * c)
        return name

    def aff(self, name: str) -> Affine:
        """The variable as an affine matrix in the (final) vector of ``self.size`` entries."""
        kind, (r, c), off = self.layout[name]
        rows = np.arange(r * c)
        cols = off + (rows if kind == "full" else _tril_index(r).reshape(-1, order="F"))
        if self.dense:
            F = np.zeros((r * c, self.size))
            F[rows, cols] = 1.0
        else:
            F = sp.csr_array((np.ones(rows.size), (rows, cols)), shape=(r * c, self.size))
        return Affine(F, np.zeros(r * c), (r, c))

    def value(self, name: str, x: np.ndarray) -> np.ndarray:
        kind, (r, c), off = self.layout[name]
        if kind == "full":
            return x[off : off + r * c].reshape((r, c), order="F").copy()
        return x[off + _tril_index(r)]


def _tril_index(n: int) -> np.ndarray:
    """``idx[i, j]``: position of entry (max, min) of a symmetric matrix in its packed
    column-major lower triangle."""
    pos = np.zeros((n, n), dtype=int)
    k = 0
    for j in range(n):
        for i in range(j, n):
            pos[i, j] = pos[j, i] = k
            k += 1
    return pos


def scalar_eye(t: Affine, size: int) -> Affine:
    """``t I_size`` for a 1 x 1 affine ``t``.

    Parameters
    ----------
    t : Affine
        A 1 x 1 affine scalar.
    size : int
        Size of the identity.

    Returns
    -------
    Affine
    """
    e = np.eye(size).reshape(-1, order="F")
    if t.dense:
        F = np.outer(e, t.F[0])
    else:
        F = sp.csr_array(sp.csr_array(e.reshape(-1, 1)) @ t.F)
    return Affine(F, e * t.c[0], (size, size))

r"""The design LMIs of Theorem 3.1, derived from the functional (19), as a cvxpy problem.

Derivation (the ``exact`` formulation)
--------------------------------------
The closed loop (14) is ``d psi = [Ahat psi + Bhat psi(t-P)] dt + AShat psi dw``
with ``psi = [xo; xd; xe; xm]`` (``N = 2n + ne + k``). For
``V = psi' Pb psi + int_{t-P}^t psi' Qb psi ds`` (19) the Itô generator (21) is
``eta' Omega eta`` with ``eta = [psi; psi(t-P)]`` and::

    Omega = [[Pb Ahat + Ahat' Pb + Qb + AShat' Pb AShat,  Pb Bhat],
             [*,                                         -Qb    ]]

A Schur complement on ``AShat' Pb AShat`` (23), the congruence
``diag(X~, Y~, I)`` with ``X~ = Pb^{-1}``, ``Y~ = Qb^{-1}``, and one more Schur
complement that keeps ``X~ Qb X~ = X~ Y~^{-1} X~`` exactly give::

    [[Ahat X~ + X~ Ahat',  Bhat Y~,  X~ AShat',  X~ ],
     [*,                   -Y~,      0,          0  ],
     [*,                   *,        -X~,        0  ],     < 0            (E)
     [*,                   *,        *,          -Y~]]

``X~ = diag(sigma X1, rho X~2, X3, gamma X4)`` and ``Y~ = diag(Y1, Y2, Y3, Y4)``
are block diagonal, as in the paper. ``Mhat = Ahat X~`` has the blocks
(``T`` is the tracking matrix, ``e = r - T x``: ``I`` or ``C``; ``B1+`` the
left inverse of ``B1``)::

    Mhat[xo, :] = [sigma (A X1 + B1 W1),  rho W2 C,  0,  gamma B1 W3]
    Mhat[xd, :] = [0,  rho (A X~2 - W2 C),  -B1 Ce X3,  0]
    Mhat[xe, :] = [0,  rho Be B1+ W2 C,  (Ae + Be Ce) X3,  0]
    Mhat[xm, :] = [-sigma ((wm T + T A) X1 + T B1 W1),  -rho (wm T + T A) X~2,
                   T B1 Ce X3,  -gamma (wm X4 + T B1 W3)]

using ``W1 = Ko X1``, ``W3 = Km X4`` and ``L C X~2 = L X2 C = W2 C`` (which is
what the structure constraint (16) ``C X~2 = X2 C`` is for, ``W2 = L X2``).
``Ahat X~ + X~ Ahat' = Mhat + Mhat'``; its blocks are the paper's
``Xi(1,1) ... Xi(4,4)`` with three typos fixed (NOTES.md): ``B`` is ``B1`` in
``Xi(1,1)``, ``-gamma^2 wm X4`` is ``-gamma (wm X4 + X4 wm')`` in ``Xi(4,4)`` and
``Y4`` is ``Y~4`` in ``Xi(4,8)``. Two more order slips, not in NOTES.md:
``Xi(1,4)`` has ``-sigma X1 wm'`` (printed ``-sigma wm X1'``) and ``Xi(2,4)``
``-rho X~2 wm'`` (printed ``-rho wm X~2``); they agree only when ``wm``
commutes with ``X1`` and ``X~2`` (``wm = w I``), not for ``diag(250, 100)``.

Output tracking (``e = r - C x``, ``k = q``) changes only ``T = C``: the ``xm``
row of ``Ahat`` is ``[-(wm C + C A + C B1 Ko), -(wm C + C A), C B1 Ce,
-wm - C B1 Km]`` and that of ``AShat`` is ``-[C AS, C AS, 0, 0]``
(:mod:`eidmrc_toolbox.closed_loop`), which is what the blocks above say with
``T = C``; the derivation is otherwise unchanged.

Lossless reductions (what is actually solved)
---------------------------------------------
1. ``Bhat = blockdiag(0, 0, 0, wm)``, so the delayed rows of ``xo, xd, xe``
   carry only ``-Y1, -Y2, -Y3``; ``AShat`` has non-zero rows only at ``xd``
   and ``xm``, so the ``-X~`` rows of ``xo`` and ``xe`` are decoupled too.
   Dropping them loses nothing.
2. ``Y1, Y2, Y3`` then appear only in ``diag(X~i Yi^{-1} X~i)``; if the rest
   is ``<= -delta I``, ``Yi = (2 / delta) X~i^2`` satisfies (E). So only
   ``Y4`` is a variable (:func:`complete_certificate` builds the others).
3. Noise: ``AShat = G Hs`` with ``G = [0; I; 0; -T]`` and
   ``Hs = [AS, AS, 0, 0]``. Factor ``AS = Fl Fr'`` (rank ``r``, from its SVD),
   then ``X~ AShat' X~^{-1} AShat X~ = R Gam R'`` with ``R = [sigma X1 Fr;
   rho X~2 Fr; 0; 0]``, ``Gam = J' Pi^{-1} J``, ``J = [Fl; -T Fl]``,
   ``Pi = blockdiag(rho X~2, gamma X4)``. A variable ``G4`` (r x r) with
   ``[[Pi, J G4], [G4 J', G4]] >= 0`` (equivalently ``G4 <= Gam^{-1}``) and the
   block row ``[R', 0, -G4]`` in the main LMI is exact (``G4 = Gam^{-1}``
   attains it): the noise costs ``r`` rows instead of ``n + k``.

The main LMI on ``[psi; xm(t-P); noise (r); Q row (k)]`` is::

    [[Mhat + Mhat' + 2 alpha X~,  E wmd Y4,  R,    gamma E X4],
     [*,                          -Y4,       0,    0         ],
     [*,                          *,         -G4,  0         ],   <= -margin I
     [*,                          *,         *,    -Y4       ]]

(``E`` selects the ``xm`` rows; ``alpha >= 0`` is an optional decay rate: the
loop ``psi e^{alpha t}`` has ``Ahat + alpha I`` and ``e^{alpha P} Bhat``, so
``wmd = e^{alpha P} wm``, and every root then has ``Re s <= -alpha``.)

The ``paper`` formulation is Theorem 3.1 as printed: the same blocks without
the ``X~ Qb X~`` term (no Q row), plus (15) ``Z~ <= eps X~`` with ``Z~ > 0``
and, by default, the relaxation ``[[-beta I, C X~2 - X2 C], [*, -I]] < 0`` of
(16). As printed, ``Z~`` appears nowhere else, so (15) constrains nothing.
Without ``X~ Qb X~`` the LMI does not bound the Lyapunov derivative of (19)
(``Y~`` can be made small, which makes ``Qb`` large), so it is a necessary-style
condition only; :mod:`~eidmrc_toolbox.design` checks its gains independently.

Structural limit of the exact formulation
-----------------------------------------
If ``v' T B1 = 0`` for some ``v != 0`` the exact LMI is infeasible. Proof: the
principal block on (``xm``, delayed ``xm``, its Q row) of (E) is
``[[Phi44, wm Y4, gamma X4], [*, -Y4, 0], [*, 0, -Y4]]`` with
``Phi44 = -gamma (wm X4 + X4 wm') - gamma (T B1 W3 + W3' B1' T')``. Its Schur
complement evaluated at ``v`` is, with ``a = Y4^{1/2} wm' v`` and
``b = gamma Y4^{-1/2} X4 v`` (the ``W3`` terms vanish by ``v' T B1 = 0``),
``-2 a'b + |a|^2 + |b|^2 = |a - b|^2 >= 0``, so the block is not negative
definite. Hence state tracking needs ``rank(B1) = n`` and output tracking
``rank(C B1) = q``. (A full ``Y~`` does not help: ``(Y~^{-1})_44 >= Y~44^{-1}``.)
The paper formulation drops the ``|b|^2`` term and escapes the argument.

Scaling, normalisation and gain bounds
--------------------------------------
``sigma, rho, gamma`` multiply free positive definite blocks, so they do not
change the feasible set: with ``S1 = sigma X1``, ``S2 = rho X~2``,
``S4 = gamma X4``, ``V1 = sigma W1``, ``V2 = rho W2``, ``V3 = gamma W3`` every
block above loses its factors (``Xi(4,4) = -(wm S4 + S4 wm') - (T B1 V3 + ...)``)
and the gains are ``Ko = V1 S1^{-1}``, ``Km = V3 S4^{-1}``, ``L = V2 (rho X2)^{-1}``.
The solver works in these scaled blocks (with ``gamma = 1e-6`` the unscaled
``X4`` would be of order 1e6 and Clarabel would stall); ``sigma, rho, gamma``
only enter the beta relaxation (written in the unscaled ``X~2``, ``X2``) and
the reported ``X_i, W_i``.

All LMIs are homogeneous, so the scale is fixed by ``X~ >= I`` blockwise
(``S1, S2, X3, S4 >= I``); ``margin`` is measured in these units.

Gain caps ``||Ko||_2 <= c_o``, ``||Km||_2 <= c_m``, ``||L||_2 <= c_L`` use a
scalar variable per gain: ``S1 >= t1 I`` and ``||V1|| <= c_o t1`` give
``||Ko|| <= ||V1|| ||S1^{-1}|| <= c_o``; likewise ``S4 >= t4 I``,
``||V3|| <= c_m t4``; for the SVD structure ``S21 >= t2 I`` and
``||V2 U S|| <= c_L s_min(C) t2`` (because ``L = V2 U S S21^{-1} S^{-1} U'``);
for the relaxed structure ``(R2 + R2') / 2 >= t2 I`` (so ``s_min(R2) >= t2``,
``R2 = rho X2``) and ``||V2|| <= c_L t2``. These are sufficient conditions:
a certificate whose ``X~`` blocks are far from multiples of ``I`` may exist
with smaller gains than the caps admit. The caps are a cvxpy Parameter
(times a variable: DPP), so bisection on them re-solves without recompiling.

Structure ``C X~2 = X2 C``
--------------------------
``svd`` (exact): ``C = U [S 0] V'``, ``X~2 = V blockdiag(X21, X22) V'`` and
``X2 = U S X21 S^{-1} U'``; any ``q <= n`` with ``C`` of full row rank.
``relaxed``: ``X~2`` and ``X2`` free with the paper's beta LMI; then
``L = W2 X2^{-1}`` does not make ``L C X~2 = W2 C`` exactly and only the
rebuilt closed loop can tell whether the gains work.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from .closed_loop import ClosedLoop
from .eid import EIDFilter
from .errors import InputError
from .gains import Gains
from .mrc import MRC
from .plant import StochasticPlant
from .scenario import check_loop_dimensions, tracking_matrix

__all__ = [
    "FORMULATIONS",
    "STRUCTURES",
    "DesignLMI",
    "complete_certificate",
    "lmi_matrix",
    "mean_square_lmi",
    "mean_square_matrix",
    "reduced_indices",
]

FORMULATIONS = ("exact", "paper")
STRUCTURES = ("svd", "relaxed")


# ---------------------------------------------------------------------------
# A small algebra of matrices affine in one decision vector x, stored as
# vec(M) = F x + c (column-major vec, F sparse). Block LMIs assembled this way
# reach cvxpy as one sparse product per constraint, which compiles in a few
# milliseconds instead of the ~100 ms of a tree of bmat/matmul atoms.


class _Aff:
    """``M(x)`` with ``vec(M) = F @ x + c``; ``F`` dense (small problems) or sparse CSR."""

    __array_ufunc__ = None  # make ``ndarray @ _Aff`` call _Aff.__rmatmul__

    def __init__(self, F, c: np.ndarray, shape: tuple[int, int]):
        self.F, self.c, self.shape = F, c, shape

    @property
    def nv(self) -> int:
        return self.F.shape[1]

    @property
    def dense(self) -> bool:
        return isinstance(self.F, np.ndarray)

    @staticmethod
    def const(M, nv: int, dense: bool) -> _Aff:
        M = np.atleast_2d(np.asarray(M, dtype=float))
        return _Aff(_zeros(M.size, nv, dense), M.reshape(-1, order="F"), M.shape)

    def _lift(self, other) -> _Aff:
        if isinstance(other, _Aff):
            if other.shape != self.shape:
                raise ValueError(f"shapes {self.shape} and {other.shape} differ")
            return other
        M = np.broadcast_to(np.asarray(other, dtype=float), self.shape)
        return _Aff.const(M, self.nv, self.dense)

    def __add__(self, other) -> _Aff:
        other = self._lift(other)
        return _Aff(self.F + other.F, self.c + other.c, self.shape)

    __radd__ = __add__

    def __neg__(self) -> _Aff:
        return _Aff(-self.F, -self.c, self.shape)

    def __sub__(self, other) -> _Aff:
        return self + (-self._lift(other))

    def __rsub__(self, other) -> _Aff:
        return self._lift(other) - self

    def __mul__(self, a: float) -> _Aff:
        return _Aff(self.F * float(a), self.c * float(a), self.shape)

    __rmul__ = __mul__

    def __rmatmul__(self, L) -> _Aff:  # L @ self: vec(L M) = (I kron L) vec(M)
        L = np.atleast_2d(np.asarray(L, dtype=float))
        r, c = self.shape
        shape = (L.shape[0], c)
        const = (L @ self.c.reshape(self.shape, order="F")).reshape(-1, order="F")
        if self.dense:
            F3 = np.tensordot(L, self.F.reshape((r, c, -1), order="F"), axes=(1, 0))
            return _Aff(F3.reshape((shape[0] * c, -1), order="F"), const, shape)
        K = sp.kron(sp.eye_array(c), sp.csr_array(L), format="csr")
        return _Aff(K @ self.F, const, shape)

    def __matmul__(self, R) -> _Aff:  # self @ R: vec(M R) = (R' kron I) vec(M)
        R = np.atleast_2d(np.asarray(R, dtype=float))
        r, c = self.shape
        shape = (r, R.shape[1])
        const = (self.c.reshape(self.shape, order="F") @ R).reshape(-1, order="F")
        if self.dense:
            F3 = np.tensordot(self.F.reshape((r, c, -1), order="F"), R, axes=(1, 0))
            return _Aff(F3.transpose(0, 2, 1).reshape((r * shape[1], -1), order="F"), const, shape)
        K = sp.kron(sp.csr_array(R.T), sp.eye_array(r), format="csr")
        return _Aff(K @ self.F, const, shape)

    @property
    def T(self) -> _Aff:
        r, c = self.shape
        perm = _transpose_perm(r, c)
        return _Aff(self.F[perm], self.c[perm], (c, r))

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


def _bmat(
    blocks: Sequence[Sequence], rows: Sequence[int], cols: Sequence[int], nv: int, dense: bool
) -> _Aff:
    """Block matrix from ``_Aff`` / ndarray / ``None`` (zero) blocks of the given sizes."""
    R, C = sum(rows), sum(cols)
    r_off, c_off = np.cumsum([0, *rows]), np.cumsum([0, *cols])
    const = np.zeros(R * C)
    F = np.zeros((R * C, nv)) if dense else None
    Fr, Fc, Fv = [], [], []
    for bi, line in enumerate(blocks):
        for bj, blk in enumerate(line):
            if blk is None:
                continue
            blk = blk if isinstance(blk, _Aff) else _Aff.const(blk, nv, dense)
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
    return _Aff(F, const, (R, C))


def _symmetric(M: _Aff) -> _Aff:
    """``(M + M') / 2``, bitwise symmetric (so the solver sees an exactly symmetric LMI)."""
    perm = _transpose_perm(*M.shape)
    F = 0.5 * (M.F + M.F[perm])
    if not M.dense:
        F.eliminate_zeros()
    return _Aff(F, 0.5 * (M.c + M.c[perm]), M.shape)


def _sym_blocks(upper: dict, sizes: Sequence[int], nv: int, dense: bool) -> _Aff:
    """Symmetric block matrix from its diagonal and upper blocks ``{(i, j): block}``."""
    k = len(sizes)
    grid = [[None] * k for _ in range(k)]
    for (i, j), blk in upper.items():
        blk = blk if isinstance(blk, _Aff) else _Aff.const(blk, nv, dense)
        grid[i][j] = blk
        if i != j:
            grid[j][i] = blk.T
    return _symmetric(_bmat(grid, sizes, sizes, nv, dense))


class _Space:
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

    def aff(self, name: str) -> _Aff:
        """The variable as an affine matrix in the (final) vector of ``self.size`` entries."""
        kind, (r, c), off = self.layout[name]
        rows = np.arange(r * c)
        cols = off + (rows if kind == "full" else _tril_index(r).reshape(-1, order="F"))
        if self.dense:
            F = np.zeros((r * c, self.size))
            F[rows, cols] = 1.0
        else:
            F = sp.csr_array((np.ones(rows.size), (rows, cols)), shape=(r * c, self.size))
        return _Aff(F, np.zeros(r * c), (r, c))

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


# ---------------------------------------------------------------------------
# Problem data


@dataclass(frozen=True, eq=False)
class _Data:
    A: np.ndarray
    B1: np.ndarray
    C: np.ndarray
    AS: np.ndarray
    T: np.ndarray
    B1p: np.ndarray
    wm: np.ndarray
    Ae: np.ndarray
    Be: np.ndarray
    Ce: np.ndarray
    P: float
    sigma: float
    rho: float
    gamma: float
    U: np.ndarray  # C = U [S 0] V'
    S: np.ndarray
    V: np.ndarray
    Fl: np.ndarray  # AS = Fl Fr'
    Fr: np.ndarray

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B1.shape[1]

    @property
    def q(self) -> int:
        return self.C.shape[0]

    @property
    def k(self) -> int:
        return self.wm.shape[0]

    @property
    def ne(self) -> int:
        return self.Ae.shape[0]

    @property
    def r(self) -> int:
        return self.Fl.shape[1]

    @property
    def N(self) -> int:
        return 2 * self.n + self.ne + self.k


def _data(plant, mrc, eid, tracking, sigma, rho, gamma) -> _Data:
    check_loop_dimensions(plant, mrc, eid, tracking)
    U, S, Vt = np.linalg.svd(plant.C)
    Ua, Sa, Vat = np.linalg.svd(plant.AS)
    r = int(np.sum(Sa > max(plant.AS.shape) * np.finfo(float).eps * Sa[0])) if Sa[0] > 0 else 0
    return _Data(
        A=plant.A,
        B1=plant.B1,
        C=plant.C,
        AS=plant.AS,
        T=tracking_matrix(plant, tracking),
        B1p=plant.B1_pinv,
        wm=mrc.wm,
        Ae=eid.Ae,
        Be=eid.Be,
        Ce=eid.Ce,
        P=mrc.period,
        sigma=sigma,
        rho=rho,
        gamma=gamma,
        U=U,
        S=S,
        V=Vt.T,
        Fl=Ua[:, :r],
        Fr=Vat[:r].T * Sa[:r],
    )


_DENSE_LIMIT = 4_000_000


class _Vars:
    """The decision variables as affine matrices, in the scaled blocks of ``X~``.

    The solver works with ``S1 = sigma X1``, ``S2 = rho X~2``, ``S3 = X3``,
    ``S4 = gamma X4``, ``V1 = sigma W1``, ``V2 = rho W2``, ``V3 = gamma W3`` (and
    ``R2 = rho X2`` for the relaxed structure): every LMI of the exact
    formulation is written in these alone, so ``sigma, rho, gamma`` cannot
    distort the numerics (with ``gamma = 1e-6`` the unscaled ``X4`` would be of
    order 1e6). The paper's variables are recovered by :meth:`public`.
    """

    def __init__(self, d: _Data, formulation: str, structure: str, bounds: bool):
        s = _Space()
        n, q = d.n, d.q
        for name, dim in (("S1", n), ("S3", d.ne), ("S4", d.k), ("Y4", d.k)):
            s.symmetric(name, dim)
        for name, r, c in (("V1", d.m, n), ("V2", n, q), ("V3", d.m, d.k)):
            s.full(name, r, c)
        if structure == "svd":
            s.symmetric("S21", q)
            if n > q:
                s.symmetric("S22", n - q)
        else:
            s.symmetric("S2", n)
            s.full("R2", q, q)
        if d.r:
            s.symmetric("G4", d.r)
        if formulation == "paper":
            for i, dim in enumerate((n, n, d.ne, d.k), start=1):
                s.symmetric(f"Z{i}", dim)
        if bounds:
            for key in ("cKo", "cKm", "cL"):
                s.full(key, 1, 1)
        # dense coefficients while the main LMI's (D^2 x nv) array stays small
        D = d.N + 2 * d.k + d.r
        s.dense = D * D * s.size <= _DENSE_LIMIT
        self.space, self.structure, self.d, self.dense = s, structure, d, s.dense
        self.m = {key: s.aff(key) for key in s.layout}
        if structure == "svd":
            blocks = [[self.m["S21"]]]
            if n > q:
                blocks = [[self.m["S21"], None], [None, self.m["S22"]]]
            sizes = [q] + ([n - q] if n > q else [])
            self.m["S2"] = d.V @ _bmat(blocks, sizes, sizes, s.size, s.dense) @ d.V.T

    def __getitem__(self, key: str) -> _Aff:
        return self.m[key]

    def R2_value(self, x: np.ndarray) -> np.ndarray:
        """``rho X2`` (q x q) with ``C (rho X~2) = (rho X2) C``: ``U S S21 S^{-1} U'`` (SVD)."""
        if self.structure == "relaxed":
            return self.space.value("R2", x)
        d = self.d
        return d.U @ np.diag(d.S) @ self.space.value("S21", x) @ np.diag(1.0 / d.S) @ d.U.T

    def public(self, name: str, x: np.ndarray) -> np.ndarray:
        """A variable of Theorem 3.1 (``X1``, ``Xt2`` = ``X~2``, ``X2``, ``X3``, ``X4``,
        ``W1``, ``W2``, ``W3``, ``Y4``, ``G4``, ``Z1..Z4``, ``X21``, ``X22``)."""
        d = self.d
        scaled = {
            "X1": ("S1", d.sigma),
            "Xt2": ("S2", d.rho),
            "X21": ("S21", d.rho),
            "X22": ("S22", d.rho),
            "X3": ("S3", 1.0),
            "X4": ("S4", d.gamma),
            "W1": ("V1", d.sigma),
            "W2": ("V2", d.rho),
            "W3": ("V3", d.gamma),
        }
        if name == "X2":
            return self.R2_value(x) / d.rho
        if name in scaled:
            key, factor = scaled[name]
            if key not in self.m:
                raise InputError(f"{name} is not a variable of this problem", argument="name")
            return self.m[key].value(x) / factor
        if name in self.space.layout:
            return self.space.value(name, x)
        raise InputError(f"unknown variable {name!r}", argument="name")

    def public_names(self) -> list[str]:
        names = ["X1", "Xt2", "X2", "X3", "X4", "W1", "W2", "W3", "Y4"]
        names += [k for k in ("X21", "X22") if ("S" + k[1:]) in self.m]
        return names + [k for k in self.space.layout if k[0] in "GZ"]


def _mhat(d: _Data, v: _Vars, wm: np.ndarray) -> _Aff:
    """``Mhat = Ahat X~`` linearised (module docstring), for a drift cutoff matrix ``wm``.

    In the scaled blocks (``sigma X1 -> S1``, ``sigma W1 -> V1``, ...) the
    factors ``sigma, rho, gamma`` of the docstring's blocks are absorbed.
    """
    A, B1, C, T, Ce = d.A, d.B1, d.C, d.T, d.Ce
    S1, S2, S3, S4, V1, V2, V3 = (v[k] for k in ("S1", "S2", "S3", "S4", "V1", "V2", "V3"))
    V2C = V2 @ C
    wT_TA = wm @ T + T @ A
    blocks = [
        [A @ S1 + B1 @ V1, V2C, None, B1 @ V3],
        [None, A @ S2 - V2C, -(B1 @ Ce) @ S3, None],
        [None, (d.Be @ d.B1p) @ V2C, (d.Ae + d.Be @ Ce) @ S3, None],
        [
            -(wT_TA @ S1 + (T @ B1) @ V1),
            -(wT_TA @ S2),
            (T @ B1 @ Ce) @ S3,
            -(wm @ S4 + (T @ B1) @ V3),
        ],
    ]
    sizes = [d.n, d.n, d.ne, d.k]
    return _bmat(blocks, sizes, sizes, v.space.size, v.dense)


def _xtilde(d: _Data, v: _Vars) -> _Aff:
    sizes = [d.n, d.n, d.ne, d.k]
    diag = [v["S1"], v["S2"], v["S3"], v["S4"]]
    grid = [[diag[i] if i == j else None for j in range(4)] for i in range(4)]
    return _bmat(grid, sizes, sizes, v.space.size, v.dense)


def _main_lmi(
    d: _Data, v: _Vars, formulation: str, wm: np.ndarray, wm_delay: np.ndarray, alpha: float
) -> tuple[_Aff, _Aff]:
    """The reduced main LMI (module docstring) and its leading block ``Ahat X~ + X~ Ahat'``."""
    nv, N, k = v.space.size, d.N, d.k
    M = _mhat(d, v, wm)
    lyap = _symmetric(M + M.T + (2.0 * alpha) * _xtilde(d, v))
    E = np.zeros((N, k))
    E[N - k :] = np.eye(k)
    sizes = [N, k]
    upper = {(0, 0): lyap, (0, 1): E @ (wm_delay @ v["Y4"]), (1, 1): -v["Y4"]}
    if d.r:
        R = _bmat(
            [[v["S1"] @ d.Fr], [v["S2"] @ d.Fr], [None], [None]],
            [d.n, d.n, d.ne, k],
            [d.r],
            nv,
            v.dense,
        )
        upper[(0, 2)] = R
        upper[(2, 2)] = -v["G4"]
        sizes.append(d.r)
    if formulation == "exact":
        i = len(sizes)
        upper[(0, i)] = E @ v["S4"]
        upper[(i, i)] = -v["Y4"]
        sizes.append(k)
    return _sym_blocks(upper, sizes, nv, v.dense), lyap


def _noise_side(d: _Data, v: _Vars) -> _Aff:
    """``[[Pi, J G4], [G4 J', G4]] >= 0``: exactly ``G4 <= (J' Pi^{-1} J)^{-1}``."""
    J1, J2 = d.Fl, -d.T @ d.Fl
    G4 = v["G4"]
    upper = {(0, 0): v["S2"], (1, 1): v["S4"], (2, 2): G4, (0, 2): J1 @ G4, (1, 2): J2 @ G4}
    return _sym_blocks(upper, [d.n, d.k, d.r], v.space.size, v.dense)


def _scalar_eye(t: _Aff, size: int) -> _Aff:
    """``t I_size`` for a 1 x 1 affine ``t``."""
    e = np.eye(size).reshape(-1, order="F")
    if t.dense:
        F = np.outer(e, t.F[0])
    else:
        F = sp.csr_array(sp.csr_array(e.reshape(-1, 1)) @ t.F)
    return _Aff(F, e * t.c[0], (size, size))


# ---------------------------------------------------------------------------
# The problem


class DesignLMI:
    """The design LMIs as one cvxpy problem; compile once, solve for several cutoffs.

    Parameters
    ----------
    plant, mrc, eid : specifications
    tracking : {"state", "output"}
    sigma, rho, gamma : float
        Weights of ``X~ = diag(sigma X1, rho X~2, X3, gamma X4)``.
    eps, beta : float
        The paper's (15) bound and (16) relaxation (``formulation="paper"`` and
        ``structure="relaxed"`` only).
    formulation : {"exact", "paper"}
    structure : {"svd", "relaxed"}
    gain_bound : float or (float, float, float), optional
        Caps on ``(||Ko||_2, ||Km||_2, ||L||_2)`` (module docstring); a cvxpy
        Parameter, changed by :meth:`set_gain_cap` without recompiling.
    margin : float
        The strict LMIs are imposed as ``<= -margin I`` (units of ``X~ >= I``).
    decay_rate : float
        ``alpha >= 0``; the certificate then proves ``Re s <= -alpha``.
    parametric : bool
        Make the cutoff scale ``s`` (``wm -> s wm``) and ``decay_rate`` cvxpy
        Parameters, so that :meth:`solve` with new values reuses the
        compiled problem (DPP).

    Notes
    -----
    The class holds cvxpy objects and is not thread safe; build one per thread.
    """

    def __init__(
        self,
        plant: StochasticPlant,
        mrc: MRC,
        eid: EIDFilter,
        *,
        tracking: str = "state",
        sigma: float = 1.0,
        rho: float = 1.0,
        gamma: float = 1.0,
        eps: float = 1e-4,
        beta: float = 1e-3,
        formulation: str = "exact",
        structure: str = "svd",
        gain_bound=None,
        margin: float = 1e-6,
        decay_rate: float = 0.0,
        parametric: bool = False,
    ):
        for name, value, allowed in (
            ("formulation", formulation, FORMULATIONS),
            ("structure", structure, STRUCTURES),
        ):
            if value not in allowed:
                raise InputError(f"{name} must be one of {allowed}; got {value!r}", argument=name)
        d = _data(plant, mrc, eid, tracking, sigma, rho, gamma)
        self.data, self.formulation, self.structure = d, formulation, structure
        self.margin, self.parametric = float(margin), bool(parametric)
        bounded = gain_bound is not None
        v = _Vars(d, formulation, structure, bounded)
        self.vars = v
        nv = v.space.size
        self.x = cp.Variable(nv, name="x")
        x = self.x
        # main LMI, affine in (s, s e^{alpha P}, alpha): assembled at the corners
        zero = np.zeros_like(d.wm)
        base, lyap0 = _main_lmi(d, v, formulation, zero, zero, 0.0)
        self._lyap_parts = [lyap0]
        if parametric:
            self.wm_scale = cp.Parameter(nonneg=True, value=1.0, name="wm_scale")
            self.delay_gain = cp.Parameter(nonneg=True, value=1.0, name="delay_gain")
            self.decay = cp.Parameter(nonneg=True, value=float(decay_rate), name="decay")
            self._decay_value = float(decay_rate)
            drift, lyap_w = _main_lmi(d, v, formulation, d.wm, zero, 0.0)
            delay, _ = _main_lmi(d, v, formulation, zero, d.wm, 0.0)
            decay, lyap_a = _main_lmi(d, v, formulation, zero, zero, 1.0)
            parts = [
                (None, base),
                (self.wm_scale, drift - base),
                (self.delay_gain, delay - base),
                (self.decay, decay - base),
            ]
            self._lyap_parts = [
                (None, lyap0),
                (self.wm_scale, lyap_w - lyap0),
                (self.decay, lyap_a - lyap0),
            ]
            self._set(1.0, float(decay_rate))
        else:
            a = float(decay_rate)
            main, lyap = _main_lmi(d, v, formulation, d.wm, np.exp(a * d.P) * d.wm, a)
            parts = [(None, main)]
            self._lyap_parts = [(None, lyap)]
            self.wm_scale = self.delay_gain = self.decay = None
            self._decay_value = a
        self.main_lmi_dim = base.shape[0]
        main_expr = _combine(parts, x)
        self.main_expression = main_expr
        cons = [-main_expr - margin * np.eye(base.shape[0]) >> 0]
        self._numeric_main = parts
        # the auxiliary LMIs, each ">= 0", go to cvxpy as one block-diagonal constraint
        # (the solver splits it again; cvxpy's per-constraint overhead is paid once)
        aux = []
        xt_blocks = [v["S1"], v["S2"], v["S3"], v["S4"]]
        norm = [v["S1"], v["S3"], v["S4"]]  # normalisation X~ >= I (blockwise)
        if structure == "svd":
            norm += [v["S21"]] + ([v["S22"]] if d.n > d.q else [])
        else:
            norm += [v["S2"]]
        aux += [[(None, blk - np.eye(blk.shape[0]))] for blk in norm]
        if d.r:
            aux.append([(None, _noise_side(d, v))])
        if structure == "relaxed":
            # (16) in the unscaled X~2 = S2 / rho, X2 = R2 / rho
            mis = (1.0 / d.rho) * (d.C @ v["S2"] - v["R2"] @ d.C)
            relax = _sym_blocks(
                {(0, 0): -beta * np.eye(d.q), (0, 1): mis, (1, 1): -np.eye(d.n)},
                [d.q, d.n],
                nv,
                v.dense,
            )
            aux.append([(None, -relax - margin * np.eye(d.q + d.n))])
        if formulation == "paper":  # (15) as printed: Z~ > 0, Z~ <= eps X~
            for i, blk in enumerate(xt_blocks, start=1):
                Z = v[f"Z{i}"]
                aux.append([(None, eps * blk - Z)])
                aux.append([(None, Z - eps * margin * np.eye(Z.shape[0]))])
        self.gain_cap = None
        if bounded:
            self.gain_cap = cp.Parameter(3, nonneg=True, value=_caps(gain_bound), name="gain_cap")
            aux += self._gain_blocks(xt_blocks)
        cons.append(_block_diagonal(aux, x, self.gain_cap, v.dense) >> 0)
        self.constraints = cons
        self.problem = cp.Problem(cp.Minimize(0), cons)

    def _gain_blocks(self, xt_blocks) -> list:
        """``||Ko|| <= cap0``, ``||Km|| <= cap1``, ``||L|| <= cap2`` (module docstring).

        Each cap multiplies a variable lower bound ``c`` of a block of ``X~`` in
        ``||V|| <= cap c`` (parameter times variable: DPP).
        """
        d, v = self.data, self.vars
        c = [v["cKo"], v["cKm"], v["cL"]]
        if self.structure == "svd":
            X2_low = v["S21"]
            W2_eff = v["V2"] @ (d.U @ np.diag(d.S))
            c_eff = float(d.S.min()) * c[2]
        else:
            X2_low = 0.5 * (v["R2"] + v["R2"].T)
            W2_eff, c_eff = v["V2"], c[2]
        out = []
        lows = [(xt_blocks[0], c[0]), (xt_blocks[3], c[1]), (X2_low, c[2])]
        for Xb, ci in lows:
            out.append([(None, Xb - _scalar_eye(ci, Xb.shape[0]))])
        norms = [(v["V1"], c[0]), (v["V3"], c[1]), (W2_eff, c_eff)]
        for i, (Wb, ci) in enumerate(norms):
            r, cc = Wb.shape
            off = _sym_blocks({(0, 1): Wb.T}, [cc, r], Wb.nv, v.dense)
            out.append([(None, off), (i, _scalar_eye(ci, r + cc))])
        return out

    # -- parameters --------------------------------------------------------
    def _set(self, wm_scale: float, decay_rate: float) -> None:
        self.wm_scale.value = float(wm_scale)
        self.delay_gain.value = float(wm_scale) * float(np.exp(decay_rate * self.data.P))
        self.decay.value = float(decay_rate)
        self._decay_value = float(decay_rate)

    def set_gain_cap(self, caps) -> None:
        """New caps on ``(||Ko||, ||Km||, ||L||)`` (a problem built with gain bounds)."""
        if self.gain_cap is None:
            raise InputError("the problem has no gain bounds", argument="gain_bound")
        self.gain_cap.value = _caps(caps)

    def set_parameters(self, *, wm_scale: float = 1.0, decay_rate: float | None = None) -> None:
        """New cutoff scale (``wm -> wm_scale * wm``) and decay rate, for a parametric problem."""
        if not self.parametric:
            raise InputError(
                "set_parameters needs DesignLMI(..., parametric=True)", argument="parametric"
            )
        self._set(wm_scale, self._decay_value if decay_rate is None else decay_rate)

    @property
    def wm(self) -> np.ndarray:
        """The cutoff matrix the problem currently encodes."""
        scale = 1.0 if self.wm_scale is None else float(self.wm_scale.value)
        return scale * self.data.wm

    @property
    def decay_rate(self) -> float:
        return self._decay_value

    # -- solving -------------------------------------------------------------
    def solve(self, solver: str = "CLARABEL", **options) -> str:
        """Solve; returns the cvxpy status (exceptions of the solver propagate).

        cvxpy's "may be inaccurate" warning is silenced: the status says so and
        the caller decides (:func:`~eidmrc_toolbox.design.design_eid_mrc` never
        returns an inaccurate solve unverified).
        """
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            self.problem.solve(solver=solver, **options)
        return self.problem.status

    @property
    def num_variables(self) -> int:
        return self.vars.space.size

    def value(self, name: str) -> np.ndarray:
        """A variable of Theorem 3.1 at the solution (``X1``, ``Xt2`` = ``X~2``, ``X2``,
        ``X3``, ``X4``, ``W1``, ``W2``, ``W3``, ``Y4``, ``G4``, ...)."""
        return self.vars.public(name, self._x_value())

    def variable_names(self) -> list[str]:
        """Names accepted by :meth:`value`."""
        return self.vars.public_names()

    def _x_value(self) -> np.ndarray:
        if self.x.value is None:
            raise InputError("the problem has not been solved", argument="problem")
        return np.asarray(self.x.value, dtype=float)

    def gains(self) -> Gains:
        """``Ko = W1 X1^{-1}``, ``Km = W3 X4^{-1}``, ``L = W2 X2^{-1}`` (18).

        Computed from the scaled blocks (``Ko = V1 S1^{-1}``, ...), which is the
        same thing without the round trip through ``sigma, rho, gamma``.
        """
        x, v = self._x_value(), self.vars
        S1, S4, V1, V3, V2 = (v[k].value(x) for k in ("S1", "S4", "V1", "V3", "V2"))
        Ko = np.linalg.solve(S1, V1.T).T
        Km = np.linalg.solve(S4, V3.T).T
        L = np.linalg.solve(v.R2_value(x).T, V2.T).T
        return Gains(Ko=Ko, Km=Km, L=L)

    def x_tilde(self) -> np.ndarray:
        """``X~ = diag(sigma X1, rho X~2, X3, gamma X4)`` at the solution."""
        return _xtilde(self.data, self.vars).value(self._x_value())

    def lyapunov_block(self) -> np.ndarray:
        """Solver-side value of ``Ahat X~ + X~ Ahat'`` (plus ``2 alpha X~``)."""
        return _evaluate(self._lyap_parts, self._x_value())

    def lyapunov_expression(self) -> cp.Expression:
        """The cvxpy expression of ``Ahat X~ + X~ Ahat'`` (plus ``2 alpha X~``)."""
        return _combine(self._lyap_parts, self.x)

    def main_lmi_value(self) -> np.ndarray:
        """Solver-side value of the reduced main LMI (should be ``<= -margin I``)."""
        return _evaluate(self._numeric_main, self._x_value())


def _block_diagonal(
    blocks: list, x: cp.Variable, cap: cp.Parameter | None, dense: bool
) -> cp.Expression:
    """``blockdiag`` of blocks given as parts ``[(None | cap index, _Aff), ...]``."""
    sizes = [parts[0][1].shape[0] for parts in blocks]
    keys = sorted(
        {key for parts in blocks for key, _ in parts}, key=lambda k: -1 if k is None else k
    )
    nv = blocks[0][0][1].nv
    expr = None
    for key in keys:
        grid = [[None] * len(blocks) for _ in blocks]
        for i, parts in enumerate(blocks):
            for k, aff in parts:
                if k == key:
                    grid[i][i] = aff
        term = _bmat(grid, sizes, sizes, nv, dense).expression(x)
        term = term if key is None else cap[key] * term
        expr = term if expr is None else expr + term
    return expr


def _caps(caps) -> np.ndarray:
    out = np.broadcast_to(np.asarray(caps, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(out)) or np.any(out <= 0):
        raise InputError(
            f"gain bounds must be positive and finite; got {caps}", argument="gain_bound"
        )
    return out


def _combine(parts, x) -> cp.Expression:
    expr = None
    for param, aff in parts:
        term = aff.expression(x)
        term = term if param is None else param * term
        expr = term if expr is None else expr + term
    return expr


def _evaluate(parts, x) -> np.ndarray:
    out = None
    for param, aff in parts:
        val = aff.value(x) * (1.0 if param is None else float(param.value))
        out = val if out is None else out + val
    return out


# ---------------------------------------------------------------------------
# numpy side: the LMIs from a closed loop (for verification, solver-free)


def lmi_matrix(
    cl: ClosedLoop,
    X_tilde: np.ndarray,
    Y_tilde: np.ndarray,
    *,
    formulation: str = "exact",
    decay_rate: float = 0.0,
) -> np.ndarray:
    """The full LMI (E) (``exact``, 4N square) or the paper's (17) (``paper``, 3N) in numpy.

    Built from the closed-loop matrices alone, so it checks gains and a
    certificate independently of how they were obtained.

    Parameters
    ----------
    cl : ClosedLoop
    X_tilde, Y_tilde : ndarray (N, N)
        ``Pb^{-1}`` and ``Qb^{-1}``.
    formulation : {"exact", "paper"}
    decay_rate : float
        Uses ``Ahat + alpha I`` and ``e^{alpha P} Bhat``.

    Examples
    --------
    >>> import numpy as np
    >>> from eidmrc_toolbox import closed_loop
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> cl = closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    >>> lmi_matrix(cl, np.eye(8), np.eye(8)).shape
    (32, 32)
    """
    if formulation not in FORMULATIONS:
        raise InputError(
            f"formulation must be one of {FORMULATIONS}; got {formulation!r}",
            argument="formulation",
        )
    A = cl.A + decay_rate * np.eye(cl.order)
    Bd = np.exp(decay_rate * cl.delay) * cl.Ad
    X, Y, Z = X_tilde, Y_tilde, np.zeros_like(cl.A)
    rows = [[A @ X + X @ A.T, Bd @ Y, X @ cl.As.T], [None, -Y, Z], [None, None, -X]]
    if formulation == "exact":
        rows = [[*r, c] for r, c in zip(rows, [X, Z, Z], strict=True)]
        rows.append([None, None, None, -Y])
    size = len(rows)
    for i in range(size):
        for j in range(i):
            rows[i][j] = rows[j][i].T
    M = np.block(rows)
    return 0.5 * (M + M.T)


def reduced_indices(cl: ClosedLoop, formulation: str = "exact") -> np.ndarray:
    """Rows of :func:`lmi_matrix` that the lossless reductions keep (module docstring).

    All of ``psi``; the delayed ``xm``; the noise rows of ``xd`` and ``xm``;
    (exact) the Q row of ``xm``. The other rows are decoupled or, for the Q
    rows of ``xo, xd, xe``, handled by :func:`complete_certificate`.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop; its ``partition`` locates ``xd`` and ``xm``.
    formulation : {"exact", "paper"}
        ``"exact"`` also keeps the Q row of ``xm`` (4N-row LMI); any other
        value is treated as the paper's 3N-row LMI.

    Returns
    -------
    numpy.ndarray
        Integer row (and column) indices into :func:`lmi_matrix`, in order.
    """
    N, part = cl.order, cl.partition
    xm = np.arange(part["xm"].start, part["xm"].stop)
    xd = np.arange(part["xd"].start, part["xd"].stop)
    keep = [np.arange(N), N + xm, 2 * N + xd, 2 * N + xm]
    if formulation == "exact":
        keep.append(3 * N + xm)
    return np.concatenate(keep)


def decoupled_residual(cl: ClosedLoop, formulation: str = "exact") -> float:
    """Largest coupling between dropped rows of the delayed and noise blocks and the rest.

    Zero by the structure of ``Bhat`` and ``AShat``; a positive value means the
    reduction does not apply to this closed loop.
    """
    part = cl.partition
    not_xm = np.r_[0 : part["xm"].start]
    not_noise = np.r_[
        np.arange(part["xo"].start, part["xo"].stop), np.arange(part["xe"].start, part["xe"].stop)
    ]
    return float(
        max(
            np.abs(cl.Ad[:, not_xm]).max(initial=0.0),
            np.abs(cl.Ad[not_xm, :]).max(initial=0.0),
            np.abs(cl.As[not_noise, :]).max(initial=0.0),
        )
    )


def complete_certificate(
    cl: ClosedLoop, X_tilde: np.ndarray, Y4: np.ndarray, delta: float
) -> np.ndarray:
    """``Y~ = diag(Y1, Y2, Y3, Y4)`` with ``Yi = (2 / delta) X~i^2`` (reduction 2).

    If the reduced LMI is ``<= -delta I``, (E) holds with this ``Y~`` (its extra
    term ``diag(X~i Yi^{-1} X~i)`` is ``(delta / 2) I``).

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop; its ``partition`` locates ``xm``.
    X_tilde : numpy.ndarray
        ``X~`` (N, N) of the certificate.
    Y4 : numpy.ndarray
        The ``xm`` block of ``Y~`` (k, k), as found by the solver.
    delta : float
        Positive margin of the reduced LMI (``<= -delta I``).

    Returns
    -------
    numpy.ndarray
        The symmetric (N, N) ``Y~``: ``(2 / delta) X~o^2`` on the leading
        ``xo, xd, xe`` block (``X~o`` the leading block of ``X~``), ``Y4`` on
        the ``xm`` block, zero elsewhere.
    """
    Y = np.zeros_like(X_tilde)
    xm = cl.partition["xm"]
    Xo = X_tilde[: xm.start, : xm.start]
    Y[: xm.start, : xm.start] = (2.0 / delta) * (Xo @ Xo)
    Y[xm, xm] = Y4
    return 0.5 * (Y + Y.T)


# ---------------------------------------------------------------------------
# analysis: a mean-square certificate for fixed gains


def _ms_blocks(cl: ClosedLoop, decay_rate: float):
    N = cl.order
    xm = cl.partition["xm"]
    k = xm.stop - xm.start
    E = np.zeros((N, k))
    E[xm] = np.eye(k)
    A = cl.A + decay_rate * np.eye(N)
    Bd = (np.exp(decay_rate * cl.delay) * cl.Ad)[:, xm]
    return A, Bd, E


def mean_square_matrix(
    cl: ClosedLoop, Pb: np.ndarray, Qm: np.ndarray, *, decay_rate: float = 0.0
) -> np.ndarray:
    """``[[Pb A + A' Pb + E Qm E' + AS' Pb AS, Pb Bd], [*, -Qm]]`` in numpy (see below).

    The matrix of :func:`mean_square_lmi` at given values, for checking a
    certificate without a solver.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop: ``A = Ahat``, ``AS = AShat`` and
        ``Bd = Bhat[:, xm]`` (``E`` selects the ``xm`` states).
    Pb : numpy.ndarray
        Full symmetric (N, N) Lyapunov matrix.
    Qm : numpy.ndarray
        Symmetric (k, k) ``xm`` part of ``Qb``.
    decay_rate : float
        ``alpha >= 0``: uses ``Ahat + alpha I`` and ``e^{alpha P} Bhat``.

    Returns
    -------
    numpy.ndarray
        The symmetric (N + k, N + k) matrix; the certificate holds when it is
        negative definite.
    """
    A, Bd, E = _ms_blocks(cl, decay_rate)
    top = Pb @ A + A.T @ Pb + E @ Qm @ E.T + cl.As.T @ Pb @ cl.As
    off = Pb @ Bd
    M = np.block([[top, off], [off.T, -Qm]])
    return 0.5 * (M + M.T)


def mean_square_lmi(
    cl: ClosedLoop, *, margin: float = 1e-6, decay_rate: float = 0.0
) -> tuple[cp.Problem, cp.Variable, cp.Variable]:
    """A certificate of (19) with *full* ``Pb`` and ``Qb`` for fixed gains (analysis).

    ``[[Pb A + A' Pb + E Qm E' + AS' Pb AS, Pb E wm], [*, -Qm]] <= -margin I``
    and ``Pb >= I``, linear in ``(Pb, Qm)`` because the gains are fixed; only the
    ``xm`` part ``Qm`` of ``Qb`` matters (reduction 1 of the module notes, with
    ``Qm`` the Schur complement of a full ``Qb``). Feasible iff the functional
    (19) with some full ``Pb``, ``Qb`` proves mean-square stability.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop with fixed gains.
    margin : float
        The strict LMI is imposed as ``<= -margin I`` (units of ``Pb >= I``).
    decay_rate : float
        ``alpha >= 0``: uses ``Ahat + alpha I`` and ``e^{alpha P} Bhat``, so a
        solution also proves ``E|psi|^2`` decays like ``e^{-2 alpha t}``.

    Returns
    -------
    problem : cvxpy.Problem
        A feasibility problem (objective zero), not yet solved.
    Pb : cvxpy.Variable
        Symmetric (N, N) variable.
    Qm : cvxpy.Variable
        Symmetric (k, k) variable.

    Examples
    --------
    The paper's printed gains:

    >>> from eidmrc_toolbox import closed_loop
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> prob, Pb, Qm = mean_square_lmi(closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains))
    >>> prob.solve(solver="CLARABEL") is not None
    True
    >>> prob.status
    'optimal'
    """
    A, Bd, E = _ms_blocks(cl, decay_rate)
    N, k = E.shape
    P = cp.Variable((N, N), symmetric=True, name="Pb")
    Q = cp.Variable((k, k), symmetric=True, name="Qm")
    top = P @ A + A.T @ P + E @ Q @ E.T + cl.As.T @ P @ cl.As
    off = P @ Bd
    M = cp.bmat([[top, off], [off.T, -Q]])
    cons = [-0.5 * (M + M.T) - margin * np.eye(N + k) >> 0, P - np.eye(N) >> 0]
    return cp.Problem(cp.Minimize(0), cons), P, Q

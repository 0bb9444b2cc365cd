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
``Xi(1,1) ... Xi(4,4)`` with three typos fixed (``docs/paper_notes.md``, part 2,
item 1): ``B`` is ``B1`` in ``Xi(1,1)``, ``-gamma^2 wm X4`` is
``-gamma (wm X4 + X4 wm')`` in ``Xi(4,4)`` and ``Y4`` is ``Y~4`` in ``Xi(4,8)``.
Two more order slips (item 2 there):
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

import functools
import warnings
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..eid import EIDFilter
from ..errors import InfeasibleDesignError, InputError
from ..gains import Gains
from ..mrc import MRC
from ..plant import StochasticPlant
from ..scenario import check_loop_dimensions, tracking_matrix
from .affine import Affine, Space, bmat, scalar_eye, sym_blocks, symmetrize
from .certificate import Certificate, complete_y_tilde, completion_delta
from .options import FORMULATIONS, STRUCTURES, DesignOptions
from .solver_choice import AUTO, choose_solver, solver_plan, solver_settings

__all__ = [
    "ACCEPTED_STATUSES",
    "INACCURATE_STATUSES",
    "DesignLMI",
    "GainSearch",
    "SolveOutcome",
    "build_problem",
    "check_solver",
    "infeasibility_hint",
    "minimise_gain_scale",
    "raise_unless_accepted",
    "sdp_solvers",
    "solve",
    "solver_candidates",
]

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
        s = Space()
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
            blocks: list[list[Affine | None]] = [[self.m["S21"]]]
            if n > q:
                blocks = [[self.m["S21"], None], [None, self.m["S22"]]]
            sizes = [q] + ([n - q] if n > q else [])
            self.m["S2"] = d.V @ bmat(blocks, sizes, sizes, s.size, s.dense) @ d.V.T

    def __getitem__(self, key: str) -> Affine:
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


def _mhat(d: _Data, v: _Vars, wm: np.ndarray) -> Affine:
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
    return bmat(blocks, sizes, sizes, v.space.size, v.dense)


def _xtilde(d: _Data, v: _Vars) -> Affine:
    sizes = [d.n, d.n, d.ne, d.k]
    diag = [v["S1"], v["S2"], v["S3"], v["S4"]]
    grid = [[diag[i] if i == j else None for j in range(4)] for i in range(4)]
    return bmat(grid, sizes, sizes, v.space.size, v.dense)


def _main_lmi(
    d: _Data, v: _Vars, formulation: str, wm: np.ndarray, wm_delay: np.ndarray, alpha: float
) -> tuple[Affine, Affine]:
    """The reduced main LMI (module docstring) and its leading block ``Ahat X~ + X~ Ahat'``."""
    nv, N, k = v.space.size, d.N, d.k
    M = _mhat(d, v, wm)
    lyap = symmetrize(M + M.T + (2.0 * alpha) * _xtilde(d, v))
    E = np.zeros((N, k))
    E[N - k :] = np.eye(k)
    sizes = [N, k]
    upper = {(0, 0): lyap, (0, 1): E @ (wm_delay @ v["Y4"]), (1, 1): -v["Y4"]}
    if d.r:
        R = bmat(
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
    return sym_blocks(upper, sizes, nv, v.dense), lyap


def _noise_side(d: _Data, v: _Vars) -> Affine:
    """``[[Pi, J G4], [G4 J', G4]] >= 0``: exactly ``G4 <= (J' Pi^{-1} J)^{-1}``."""
    J1, J2 = d.Fl, -d.T @ d.Fl
    G4 = v["G4"]
    upper = {(0, 0): v["S2"], (1, 1): v["S4"], (2, 2): G4, (0, 2): J1 @ G4, (1, 2): J2 @ G4}
    return sym_blocks(upper, [d.n, d.k, d.r], v.space.size, v.dense)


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
        # main LMI, affine in (s, s e^{alpha P}, alpha): assembled at the corners
        zero = np.zeros_like(d.wm)
        parts: list[tuple[Any, Affine]]
        self.wm_scale: cp.Parameter | None
        self.delay_gain: cp.Parameter | None
        self.decay: cp.Parameter | None
        if parametric:
            base, lyap0 = _main_lmi(d, v, formulation, zero, zero, 0.0)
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
            self._lyap_parts: list[tuple[Any, Affine]] = [
                (None, lyap0),
                (self.wm_scale, lyap_w - lyap0),
                (self.decay, lyap_a - lyap0),
            ]
            self._set(1.0, float(decay_rate))
        else:
            a = float(decay_rate)
            base, lyap = _main_lmi(d, v, formulation, d.wm, np.exp(a * d.P) * d.wm, a)
            parts = [(None, base)]
            self._lyap_parts = [(None, lyap)]
            self.wm_scale = self.delay_gain = self.decay = None
            self._decay_value = a
        self.main_lmi_dim = base.shape[0]
        self._numeric_main = parts
        aux = []  # the auxiliary LMIs, each ">= 0"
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
            relax = sym_blocks(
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
        self._aux = aux
        #: Solver-reported seconds and iterations of the last :meth:`solve` (``None``: unknown).
        self.solve_time: float | None = None
        self.num_iters: int | None = None

    # -- the cvxpy problem, built on first use (SCS's direct path never needs it) -----
    @functools.cached_property
    def main_expression(self) -> cp.Expression:
        """The main LMI's matrix as a cvxpy expression (``<= -margin I`` is imposed)."""
        return _combine(self._numeric_main, self.x)

    @functools.cached_property
    def constraints(self) -> list[cp.Constraint]:
        """``[main LMI, block diagonal of the auxiliary LMIs]`` as cvxpy constraints."""
        # the auxiliary LMIs, each ">= 0", go to cvxpy as one block-diagonal constraint
        # (Clarabel splits it again; cvxpy's per-constraint overhead is paid once)
        eye = np.eye(self.main_lmi_dim)
        return [
            -self.main_expression - self.margin * eye >> 0,
            _block_diagonal(self._aux, self.x, self.gain_cap, self.vars.dense) >> 0,
        ]

    @functools.cached_property
    def problem(self) -> cp.Problem:
        """The feasibility problem as a cvxpy ``Problem``."""
        return cp.Problem(cp.Minimize(0), self.constraints)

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
        out: list[list[tuple[int | None, Affine]]] = []
        lows = [(xt_blocks[0], c[0]), (xt_blocks[3], c[1]), (X2_low, c[2])]
        for Xb, ci in lows:
            out.append([(None, Xb - scalar_eye(ci, Xb.shape[0]))])
        norms = [(v["V1"], c[0]), (v["V3"], c[1]), (W2_eff, c_eff)]
        for i, (Wb, ci) in enumerate(norms):
            r, cc = Wb.shape
            off = sym_blocks({(0, 1): Wb.T}, [cc, r], Wb.nv, v.dense)
            out.append([(None, off), (i, scalar_eye(ci, r + cc))])
        return out

    # -- parameters --------------------------------------------------------
    def _set(self, wm_scale: float, decay_rate: float) -> None:
        assert self.wm_scale is not None and self.delay_gain is not None
        assert self.decay is not None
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
        scale = 1.0 if self.wm_scale is None else float(np.asarray(self.wm_scale.value))
        return scale * self.data.wm

    @property
    def decay_rate(self) -> float:
        return self._decay_value

    # -- solving -------------------------------------------------------------
    def solve(self, solver: str = "CLARABEL", **options) -> str:
        """Solve; returns the cvxpy status (exceptions of the solver propagate).

        cvxpy's "may be inaccurate" warning is silenced: the status says so and
        the caller decides (:func:`~eidmrc_toolbox.design.design_eid_mrc` never
        returns an inaccurate solve unverified). SCS is called directly on the
        same LMIs (:meth:`_solve_scs`): the affine blocks already are its conic
        data, and cvxpy's compilation would be a fifth of an n = 32 design.
        """
        self.solve_time = self.num_iters = None
        if solver == "SCS":
            return self._solve_scs(**options)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            self.problem.solve(solver=solver, **options)
        stats = self.problem.solver_stats
        self.solve_time, self.num_iters = stats.solve_time, stats.num_iters
        return self.problem.status

    def _solve_scs(self, **settings) -> str:
        """SCS on ``A x + s = b``, ``s`` in one PSD cone per LMI (its ``svec`` format).

        The main LMI is ``-M(x) - margin I >= 0``; each auxiliary block is its
        own cone (cvxpy hands SCS their block diagonal as one dense cone).
        """
        import scs

        cones = [(self._numeric_main, -1.0, self.margin)]
        cones += [(parts, 1.0, 0.0) for parts in self._aux]
        A_blocks, b_blocks, sizes = [], [], []
        for parts, sign, shift in cones:
            F, c, dim = self._numeric(parts)
            rows, scale = _svec_rows(dim)
            G = sp.csr_array(F[rows])
            G.data *= np.repeat(-sign * scale, np.diff(G.indptr))  # A = -svec(sign F)
            A_blocks.append(G)
            b_blocks.append(sign * scale * (c[rows] - sign * shift * np.eye(dim).ravel()[rows]))
            sizes.append(dim)
        data = {
            "A": sp.csc_array(sp.vstack(A_blocks)),
            "b": np.concatenate(b_blocks),
            "c": np.zeros(self.x.size),
        }
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=RuntimeWarning)
            sol = scs.solve(data, {"s": sizes}, **{"verbose": False, **settings})
        info = sol["info"]
        status = _SCS_STATUS.get(int(info["status_val"]), "solver_error")
        self.solve_time = 1e-3 * (float(info["setup_time"]) + float(info["solve_time"]))
        self.num_iters = int(info["iter"])
        ok = status in ("optimal", "optimal_inaccurate") and np.all(np.isfinite(sol["x"]))
        self.x.value = np.asarray(sol["x"], dtype=float) if ok else None
        return status

    def _numeric(self, parts: list[tuple[Any, Affine]]) -> tuple[Any, np.ndarray, int]:
        """``(F, c, dim)`` of a sum of parts at the current parameter values (F sparse)."""
        F: Any = None
        c: Any = None
        for key, aff in parts:
            if key is None:
                w = 1.0
            elif isinstance(key, int):  # an index into the gain caps
                assert self.gain_cap is not None
                w = float(np.asarray(self.gain_cap.value)[key])
            else:
                w = float(np.asarray(key.value))
            Fi = sp.csr_array(aff.F) if aff.dense else aff.F
            F = w * Fi if F is None else F + w * Fi
            c = w * aff.c if c is None else c + w * aff.c
        return sp.csr_array(F), np.asarray(c), parts[0][1].shape[0]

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

    def certificate(self) -> Certificate:
        """The solution as a plain :class:`~eidmrc_toolbox.design.certificate.Certificate`.

        ``Y~`` is completed with the fixed ``delta = margin / 2``
        (:func:`~eidmrc_toolbox.design.certificate.completion_delta`), whatever
        happens to the certificate afterwards.

        Returns
        -------
        Certificate
        """
        blocks = {n: self.value(n) for n in self.variable_names()}
        Xt = self.x_tilde()
        Yt = complete_y_tilde(
            Xt, blocks["Y4"], completion_delta(self.margin), formulation=self.formulation
        )
        return Certificate(
            X_tilde=Xt,
            Y_tilde=Yt,
            formulation=self.formulation,
            margin=self.margin,
            decay_rate=self.decay_rate,
            blocks=blocks,
            solver_lyapunov=self.lyapunov_block(),
            output_matrix=self.data.C.copy(),
        )

    def main_lmi_value(self) -> np.ndarray:
        """Solver-side value of the reduced main LMI (should be ``<= -margin I``)."""
        return _evaluate(self._numeric_main, self._x_value())


#: SCS's ``status_val`` as cvxpy names it (cvxpy's SCS interface maps them the same way).
_SCS_STATUS = {
    1: "optimal",
    2: "optimal_inaccurate",
    -1: "unbounded",
    -6: "unbounded_inaccurate",
    -2: "infeasible",
    -7: "infeasible_inaccurate",
}


def _svec_rows(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``vec(M)`` (column-major) in SCS's ``svec`` order and their scale.

    SCS stores a symmetric matrix by its lower triangle, column by column, the
    off-diagonal entries times ``sqrt(2)``.
    """
    j, i = np.triu_indices(dim)  # i >= j: (i, j) runs down each column of the lower part
    order = np.lexsort((i, j))
    i, j = i[order], j[order]
    return i + j * dim, np.where(i == j, 1.0, np.sqrt(2.0))


def _block_diagonal(
    blocks: list, x: cp.Variable, cap: cp.Parameter | None, dense: bool
) -> cp.Expression:
    """``blockdiag`` of blocks given as parts ``[(None | cap index, Affine), ...]``."""
    sizes = [parts[0][1].shape[0] for parts in blocks]
    keys = sorted(
        {key for parts in blocks for key, _ in parts}, key=lambda k: -1 if k is None else k
    )
    nv = blocks[0][0][1].nv
    expr: Any = None
    for key in keys:
        grid: list[list[Affine | None]] = [[None] * len(blocks) for _ in blocks]
        for i, parts in enumerate(blocks):
            for k, aff in parts:
                if k == key:
                    grid[i][i] = aff
        term = bmat(grid, sizes, sizes, nv, dense).expression(x)
        if key is not None:
            assert cap is not None
            term = cap[key] * term
        expr = term if expr is None else expr + term
    return expr


def _caps(caps) -> np.ndarray:
    out = np.broadcast_to(np.asarray(caps, dtype=float), (3,)).copy()
    if not np.all(np.isfinite(out)) or np.any(out <= 0):
        raise InputError(
            f"gain bounds must be positive and finite; got {caps}", argument="gain_bound"
        )
    return out


def _combine(parts: list[tuple[Any, Affine]], x: cp.Variable) -> cp.Expression:
    expr: Any = None
    for param, aff in parts:
        term = aff.expression(x)
        term = term if param is None else param * term
        expr = term if expr is None else expr + term
    return expr


def _evaluate(parts: list[tuple[Any, Affine]], x: np.ndarray) -> np.ndarray:
    out: Any = None
    for param, aff in parts:
        val = aff.value(x) * (1.0 if param is None else float(np.asarray(param.value)))
        out = val if out is None else out + val
    return out


# ---------------------------------------------------------------------------
# solving

#: cvxpy statuses that hand a solution on to verification (``optimal_inaccurate`` only
#: with ``accept_inaccurate``).
ACCEPTED_STATUSES = ("optimal",)
#: Statuses with a solution that ``accept_inaccurate`` lets verification judge: an
#: inaccurate solve, or one stopped by an iteration or time limit.
INACCURATE_STATUSES = ("optimal_inaccurate", "user_limit")


def sdp_solvers() -> list[str]:
    """Installed cvxpy solvers that accept semidefinite constraints.

    Returns
    -------
    list of str
    """
    from cvxpy.reductions.solvers.defines import SOLVER_MAP_CONIC

    out = []
    for name in cp.installed_solvers():
        cls = SOLVER_MAP_CONIC.get(name)
        if cls is not None and any(
            c.__name__ in ("PSD", "SvecPSD") for c in cls.SUPPORTED_CONSTRAINTS
        ):
            out.append(name)
    return out


def check_solver(options: DesignOptions, installed: list[str] | None = None) -> None:
    """Refuse a solver that is not installed or cannot solve SDPs.

    Parameters
    ----------
    options : DesignOptions
        Its ``solver`` is checked (``"auto"`` needs Clarabel or SCS).
    installed : list of str, optional
        :func:`sdp_solvers`, if already known.

    Raises
    ------
    InputError
        ``argument="solver"``.
    """
    solvers = sdp_solvers() if installed is None else installed
    if options.solver == AUTO and {"CLARABEL", "SCS"} & set(solvers):
        return
    if options.solver not in solvers:
        raise InputError(
            f"solver must be 'auto' or an installed SDP solver, one of {solvers}; "
            f"got {options.solver!r}",
            argument="solver",
        )


def solver_candidates(
    lmi: DesignLMI, options: DesignOptions, installed: list[str] | None = None
) -> tuple[str, ...]:
    """The installed solvers a design tries, in order (:func:`~.solver_choice.solver_plan`).

    Parameters
    ----------
    lmi : DesignLMI
        The problem (its main LMI's size decides ``"auto"``).
    options : DesignOptions
        Its ``solver``: ``"auto"`` or an explicit name (checked by :func:`check_solver`).
    installed : list of str, optional
        :func:`sdp_solvers`, if already known.

    Returns
    -------
    tuple of str
        Never empty for options that passed :func:`check_solver`.
    """
    names = set(sdp_solvers() if installed is None else installed)
    return tuple(s for s in solver_plan(options.solver, lmi.main_lmi_dim) if s in names)


def build_problem(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    options: DesignOptions,
    *,
    parametric: bool = False,
) -> DesignLMI:
    """The :class:`DesignLMI` for ``options`` (not solved).

    Parameters
    ----------
    plant : StochasticPlant
        The plant to design for.
    mrc : MRC
        The modified repetitive controller.
    eid : EIDFilter
        The EID filter.
    options : DesignOptions
        With ``objective="min_gain"`` and no ``gain_bound`` the gain cap is
        built at 1 (the bisection moves it).
    parametric : bool
        Make the cutoff scale and ``decay_rate`` cvxpy Parameters so that the
        compiled problem can be re-solved for several cutoffs.

    Returns
    -------
    DesignLMI
    """
    bounded = options.objective == "min_gain" or options.gain_bound is not None
    return DesignLMI(
        plant,
        mrc,
        eid,
        tracking=options.tracking,
        sigma=options.sigma,
        rho=options.rho,
        gamma=options.gamma,
        eps=options.eps,
        beta=options.beta,
        formulation=options.formulation,
        structure=str(options.structure),
        gain_bound=options.gain_bound or (1.0 if bounded else None),
        margin=options.margin,
        decay_rate=options.decay_rate,
        parametric=parametric,
    )


@dataclass(frozen=True)
class SolveOutcome:
    """One solve of a :class:`DesignLMI`.

    Parameters
    ----------
    status : str
        cvxpy status, or ``"solver_error"``.
    accepted : bool
        Whether the solution goes on to verification: ``status`` is in
        :data:`ACCEPTED_STATUSES`, or in :data:`INACCURATE_STATUSES` with
        ``accept_inaccurate``.
    solve_time : float or None
        Solver-reported time (s).
    num_iters : int or None
        Solver-reported iterations.
    """

    status: str
    accepted: bool
    solve_time: float | None = None
    num_iters: int | None = None


def solve(
    lmi: DesignLMI,
    options: DesignOptions,
    *,
    solver: str | None = None,
    solver_options: dict[str, Any] | None = None,
) -> SolveOutcome:
    """Solve once with ``solver`` (default: ``options.solver``, ``"auto"`` resolved by size).

    Parameters
    ----------
    lmi : DesignLMI
        The problem (its parameters already set).
    options : DesignOptions
        Solver, solver options and ``accept_inaccurate``.
    solver : str, optional
        The concrete solver (:func:`~eidmrc_toolbox.design.solver_choice.choose_solver`
        of the main LMI's size when ``None`` and ``options.solver == "auto"``).
    solver_options : dict, optional
        The user's options for this solver (default ``options.solver_options``),
        on top of :func:`~eidmrc_toolbox.design.solver_choice.solver_settings`.

    Returns
    -------
    SolveOutcome
        Solver failures are the status ``"solver_error"``.

    Raises
    ------
    InputError
        The solver refuses ``solver_options`` (a ``TypeError``, ``ValueError``
        or ``OverflowError`` while there are solver options).
    """
    name = solver or options.solver
    if name == AUTO:
        name = choose_solver(lmi.main_lmi_dim)
    user = options.solver_options if solver_options is None else solver_options
    try:
        status = lmi.solve(name, **solver_settings(name, user))
    except cp.error.SolverError:
        status = "solver_error"
    except (TypeError, ValueError, OverflowError) as exc:
        if not user:
            raise
        raise InputError(
            f"solver_options {user} rejected by {name}: {exc}",
            argument="solver_options",
        ) from exc
    solved = status != "solver_error"
    accepted = status in ACCEPTED_STATUSES or (
        status in INACCURATE_STATUSES and options.accept_inaccurate
    )
    return SolveOutcome(
        status=status,
        accepted=bool(accepted),
        solve_time=lmi.solve_time if solved else None,
        num_iters=lmi.num_iters if solved else None,
    )


def infeasibility_hint(options: DesignOptions) -> str:
    """What to change when the LMIs are infeasible.

    Parameters
    ----------
    options : DesignOptions
        The options of the failed design.

    Returns
    -------
    str
    """
    tips = ["lower the MRC cutoff (mrc.with_cutoff_scale(s) with s < 1, or select_cutoff)"]
    if options.decay_rate > 0:
        tips.insert(0, f"lower decay_rate (now {options.decay_rate:g})")
    if options.gain_bound is not None:
        tips.insert(0, f"raise gain_bound (now {options.gain_bound})")
    if options.structure == "relaxed":
        tips.append("use structure='svd' (exact C X~2 = X2 C) or a larger beta")
    if options.formulation == "paper":
        tips.append("try formulation='exact'")
    return "; ".join(tips)


def raise_unless_accepted(outcome: SolveOutcome, options: DesignOptions, where: str = "") -> None:
    """Raise :class:`InfeasibleDesignError` for a solve that must not give gains.

    Parameters
    ----------
    outcome : SolveOutcome
        The solve.
    options : DesignOptions
        For the hint.
    where : str
        Appended to the message (e.g. ``" at the smallest gain bound found"``).

    Raises
    ------
    InfeasibleDesignError
        Unless ``outcome.accepted``; its ``status`` is the solver's.
    """
    status = outcome.status
    if outcome.accepted:
        return
    if status.startswith("infeasible"):
        msg = f"the design LMIs are infeasible ({status}){where}."
        hint = infeasibility_hint(options)
    elif status.startswith("unbounded"):
        msg = f"the solver reports the design problem unbounded ({status}){where}."
        hint = "this should not happen for these LMIs: try another solver or check the data"
    elif status == "optimal_inaccurate":
        msg = f"the solver returned an inaccurate solution{where}."
        hint = (
            "tighten or change solver_options, try another solver, or pass "
            "accept_inaccurate=True to let verification decide"
        )
    else:
        msg = f"the solver failed ({status}){where}."
        hint = "try another solver (sdp_solvers()) or a larger margin; " + infeasibility_hint(
            options
        )
    raise InfeasibleDesignError(msg, status=status, hint=hint)


@dataclass(frozen=True)
class GainSearch:
    """Result of :func:`minimise_gain_scale`.

    Parameters
    ----------
    scale : float
        The smallest ``kappa`` found (caps ``kappa * gain_weights``).
    solves : int
        Solver calls made.
    outcome : SolveOutcome
        The final solve at ``scale`` (the problem holds its solution).
    """

    scale: float
    solves: int
    outcome: SolveOutcome


def minimise_gain_scale(
    lmi: DesignLMI,
    options: DesignOptions,
    *,
    solver: str | None = None,
    solver_options: dict[str, Any] | None = None,
) -> GainSearch:
    """Smallest ``kappa`` (within ``min_gain_rtol``) with caps ``kappa * w`` feasible.

    Feasibility is monotone in ``kappa``; a decade search brackets it, then a
    bisection in ``log kappa`` narrows the bracket. The problem is compiled once
    (the caps are a cvxpy Parameter).

    Parameters
    ----------
    lmi : DesignLMI
        Built with gain bounds.
    options : DesignOptions
        ``gain_weights``, ``gain_bound`` (start), ``min_gain_rtol``, solver.
    solver, solver_options : optional
        As for :func:`solve`.

    Returns
    -------
    GainSearch

    Raises
    ------
    InfeasibleDesignError
        No cap up to 1e14 times the start is feasible, or the final solve fails.
    """
    w = np.asarray(options.gain_weights)
    hi = 1.0 if options.gain_bound is None else float(np.max(np.asarray(options.gain_bound) / w))
    solves = 0
    lo: float | None = None
    best: float | None = None

    def feasible(kappa: float) -> bool:
        nonlocal solves
        lmi.set_gain_cap(kappa * w)
        solves += 1
        outcome = solve(lmi, options, solver=solver, solver_options=solver_options)
        return outcome.status in ACCEPTED_STATUSES

    # bracket
    if feasible(hi):
        best = hi
        for _ in range(12):
            trial = best / 10.0
            if not feasible(trial):
                lo = trial
                break
            best = trial
        else:
            lo = best / 10.0
    else:
        lo = hi
        for _ in range(14):
            trial = lo * 10.0
            if feasible(trial):
                best = trial
                break
            lo = trial
        if best is None:
            raise InfeasibleDesignError(
                f"no gains with ||Ko||, ||Km||, ||L|| below {lo:.3g} * gain_weights satisfy "
                "the LMIs.",
                status="infeasible",
                hint=infeasibility_hint(options),
            )
    assert lo is not None
    while best / lo > 1.0 + options.min_gain_rtol:
        mid = float(np.sqrt(lo * best))
        if feasible(mid):
            best = mid
        else:
            lo = mid
    lmi.set_gain_cap(best * w)
    outcome = solve(lmi, options, solver=solver, solver_options=solver_options)
    solves += 1
    raise_unless_accepted(outcome, options, " at the smallest gain bound found")
    return GainSearch(scale=best, solves=solves, outcome=outcome)

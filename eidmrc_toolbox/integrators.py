"""Time stepping of linear stochastic delay systems with held inputs.

Every loop the toolbox simulates (the EID-MRC loop, the SDO baseline) is a
:class:`LinearDelaySDE`::

    dz = [M z + Bg g(t) + Bd y(t - P) + Bh h(t, z[:nh])] dt + S z dw
    y  = Cy z + Dy g(t)

with ``g`` known inputs (reference and disturbance), ``y`` a delayed output
(the MRC's ``xm``), ``h`` an optional nonlinearity and ``w`` one scalar Wiener
process per path (Itô).

Methods (``dt = Δ``, ``t_n = n Δ``, ``Φ = e^{MΔ}``):

``"exponential"`` (default): stochastic exponential step
    ``z[n+1] = Φ z[n] + J[n] S z[n] + G0 g(t_n+) + G1 g(t_{n+1}-) + D0 y_d[n] + D1 y_d[n+1]
    + H0 h(t_n, z[n])`` with the stochastic convolution
    ``J[n] = ∫_{t_n}^{t_{n+1}} e^{M(t_{n+1}-s)} dw(s)``, an N x N Gaussian
    matrix sampled exactly, jointly with ``ΔW[n]``. The noise coefficient is
    frozen at ``S z[n]`` over the step; everything else about the linear part
    is exact. So a stiff mode (``|λ| Δ >> 1``) receives its correct variance
    ``≈ 1 / (2|λ|)`` per unit noise instead of the ``Δ e^{-2|λ|Δ}`` of
    injecting the noise at the start of the step; additive noise (``S z``
    constant over the step) is sampled exactly at any step; with
    multiplicative noise the method has strong order 1/2 and weak order 1
    (the frozen coefficient), and the mean of a linear SDE is exact.

    *Sampling* ``J``. Only the columns ``R`` of ``J`` that ``S`` reaches (its
    non-zero rows) matter. ``X(u) = [vec J(u)[:, R]; W(u)]`` solves the linear
    SDE ``dX = A X du + β dW`` with ``A = diag(I ⊗ M, 0)``,
    ``β = [vec I[:, R]; 1]``, ``X(0) = 0``, so ``X(Δ)`` is Gaussian with mean 0
    and covariance ``Q = ∫_0^Δ e^{Au} β β' e^{A'u} du``. ``Q`` is computed
    without cancellation for any stiffness: Van Loan's block exponential on a
    step ``h = Δ / 2^k`` with ``||A|| h <= 1/4`` (no large exponentials), then
    ``k`` doublings ``Q(2h) = Q(h) + e^{Ah} Q(h) e^{A'h}`` (sums of positive
    semidefinite terms). No eigenvectors of ``M`` are used, so complex pairs,
    Jordan blocks and ill-conditioned eigenvectors need no special care. The
    symmetric eigendecomposition ``Q = V Λ V'`` (real and backward stable) is
    truncated to the ``r`` eigenvalues above ``1e-13 λ_max`` (the rest is
    rounding: the entries of ``J`` span at most ``N + 1`` functions of ``u``,
    numerically far fewer), and ``X = V_r Λ_r^{1/2} η`` with ``r``
    independent standard normals ``η`` per step and path. Hence
    ``J S z = Σ_j Ψ_j z η_j`` with fixed matrices ``Ψ_j`` and
    ``ΔW = f' η`` (``Discretisation.wiener_weights``). ``r = 4`` for the F-18
    loop at Δ = 1e-4: four normals per step instead of one. Drawn with
    NumPy's ``Generator`` they were the dominant cost of a step; the
    samplers of :mod:`eidmrc_toolbox.normals` draw them in about 3 ns each
    (compiled). A coarser truncation was
    measured and not taken: what matters is the variance each entry of
    ``X`` loses, and with ``r = 3`` some entry of ``J`` loses 1.1e-4 of its
    variance at Δ = 1e-4 (``r = 4``: 3.7e-9; ``r = 2``: 7.6e-2), an error
    that about 1e7 paths could already resolve (relative standard error of
    a variance ``sqrt(2/n)``), although it is only 7e-9 of the trace.
``"exponential-euler"``
    ``z[n+1] = Φ (z[n] + S z[n] ΔW[n]) + ...``, the noise injected at the
    start of the step and then damped by ``Φ`` (one normal per step). Its
    variance is badly low for ``|λ| Δ >~ 0.1`` (23 % too low on the F-18
    loop at Δ = 1e-4); kept for comparison.
``"euler"`` (reference)
    Euler-Maruyama, ``z[n+1] = z[n] + Δ (M z[n] + Bg g(t_n+) + Bd y_d[n] + Bh h) + S z[n] ΔW[n]``:
    deterministic order 1, strong order 1/2, weak order 1. Mean-square stable
    on the linear drift only if ``|1 + Δ λ| < 1`` for every eigenvalue ``λ`` of
    ``M`` with negative real part (``Δ |λ| < 2`` for real ``λ``); a larger step
    is refused.

Inputs: the exponential methods hold ``g`` first-order over each step
between its one-sided limits ``g(t_n+)`` and ``g(t_{n+1}-)``
(:func:`~eidmrc_toolbox.signals.evaluate_limit`), so the deterministic part
is exact for piecewise-linear inputs whose jumps lie on the grid (the F-18
ramps) and second-order accurate for smooth ones; a jump between grid points
is smeared over its step (first order locally). ``h`` is frozen over a step
(first order; a :class:`~eidmrc_toolbox.plant.LinearStateCoupling` is folded
into ``M`` instead, see :func:`linear_coupling_matrix`).

Delay line: ``y(s) = 0`` for ``s < 0`` (the delay line starts empty) and
``y(0) = Cy z0 + Dy g(0)``; a first-order hold that ends exactly at ``s = 0``
uses the left limit 0. ``P / Δ`` need not be an integer: between grid points
``y`` is interpolated linearly (second order), and the step that contains
``t = P`` is split there: zero delayed input before ``P``, a hold from
``y(0)`` to ``y(t_{n+1} - P)`` after (``Discretisation.D0_start``,
``D1_start``). The delayed output is held between its grid values (a jump of
``Dy g`` itself is not treated one-sidedly), and a transient faster than
``Δ`` in it (the echo, one period later, of a stiff initial transient) is
first-order accurate locally. At least two steps per delay (``P / Δ >= 2``)
are required.

Random numbers: path ``i``'s normals are a fixed function of its seed
``SeedSequence(entropy, spawn_key=(i,))`` and their index
(:mod:`eidmrc_toolbox.normals`), so a path's noise depends neither on how
paths are chunked, nor on the engine, nor on which worker or thread
integrates them.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ._blas import single_blas_thread
from ._validation import frozen_array
from .engines import (
    PathThreads,
    aligned_zeros,
    compiled_available,
    path_threads,
    select_engine,
)
from .errors import DimensionError, InputError, StepSizeWarning
from .normals import PathNormals
from .plant import LinearStateCoupling
from .seeding import PathSeeds
from .signals import Signal, evaluate

__all__ = [
    "METHODS",
    "Discretisation",
    "LinearDelaySDE",
    "convolution_covariance",
    "discretise",
    "euler_stable_step",
    "integrate_blocks",
    "linear_coupling_matrix",
]

METHODS = ("exponential", "exponential-euler", "euler")
_BLOCK_ELEMENTS = 1 << 20  # 8 MB of float64 per block of step slots (cache-sized)
_STEP_MATRIX_ELEMENTS = 1 << 17  # 1 MB of step matrices per block: read every step, keep in L2
_INPUT_STEPS = 4096  # steps of inputs evaluated together (blocks of many paths are short)
_INTEGER_TOL = 1e-9
_RANK_TOL = 1e-13  # eigenvalues of the noise covariance below this x the largest are rounding
_DOUBLING_NORM = 0.25  # ||A|| h at which Van Loan's exponential starts the doublings


def linear_coupling_matrix(nonlinearity, n: int) -> np.ndarray | None:
    """The matrix ``H`` with ``Hf(t, x) = H x`` when ``Hf`` is known to be linear.

    Only :class:`~eidmrc_toolbox.plant.LinearStateCoupling` is recognised
    (``H = gain * direction e_source'``); any other callable returns ``None``
    and is integrated explicitly.

    Parameters
    ----------
    nonlinearity : callable or None
        The plant nonlinearity ``Hf(t, x)`` (``plant.nonlinearity``).
    n : int
        Number of plant states; a coupling whose ``direction`` does not have
        ``n`` entries is not recognised.

    Returns
    -------
    numpy.ndarray or None
        ``H`` of shape (n, n), or ``None`` when ``Hf`` is not a recognised
        linear coupling (including ``nonlinearity=None``).
    """
    if isinstance(nonlinearity, LinearStateCoupling) and nonlinearity.direction.size == n:
        return nonlinearity.matrix(n)
    return None


@dataclass(frozen=True, eq=False)
class LinearDelaySDE:
    """``dz = [M z + Bg g + Bd y(t-P) + Bh h(t, z[:nh])] dt + S z dw``, ``y = Cy z + Dy g``.

    Parameters
    ----------
    M, S : ndarray (N, N)
        Linear drift and diffusion (scalar Wiener process).
    Bg : ndarray (N, ng)
        Input matrix of the known inputs ``g(t) = inputs(t)``.
    inputs : Signal
        ``g(t)`` of dimension ``ng``.
    z0 : ndarray (N,)
        Initial state (the same for every path).
    outputs : dict of str -> (ndarray (d, N), ndarray (d, ng))
        Recordable linear outputs ``o = Oz z + Og g``.
    delay : float or None
        ``P``; ``None`` for a system without delay line.
    Bd, Cy, Dy : ndarray
        Delayed-output input matrix (N, kd) and output maps (kd, N), (kd, ng).
    nonlinearity : callable or None
        ``h(t, x)`` with ``x`` the first ``nh`` states as a batch (paths, nh);
        returns (paths, nh).
    Bh : ndarray (N, nh) or None
        Where ``h`` enters.
    """

    M: np.ndarray
    S: np.ndarray
    Bg: np.ndarray
    inputs: Signal
    z0: np.ndarray
    outputs: dict
    delay: float | None = None
    Bd: np.ndarray | None = None
    Cy: np.ndarray | None = None
    Dy: np.ndarray | None = None
    nonlinearity: Callable | None = None
    Bh: np.ndarray | None = None

    @property
    def order(self) -> int:
        """State dimension ``N``."""
        return self.M.shape[0]


@dataclass(frozen=True, eq=False)
class Discretisation:
    """One-step matrices of a :class:`LinearDelaySDE` for a step ``dt`` and a method.

    ``z[n+1] = Phi z[n] + Σ_j Psi_j (z[n, w] η_j[n]) + G0 g(t_n+) + G1 g(t_{n+1}-)
    + D0 y_d[n] + D1 y_d[n+1] + H0 h[n]`` where ``w = noise_cols`` are the
    columns of ``S`` that are not zero, ``η[n]`` holds ``noise_rank``
    independent standard normals per path and ``Psi = [Psi_1, ..., Psi_r]``
    (column block ``j`` multiplies ``z[n, w] η_j``). The Wiener increment of
    the step is ``ΔW = wiener_weights' η``. ``D0_start``, ``D1_start`` replace
    ``D0``, ``D1`` in the step that contains ``t = P`` when ``P / dt`` is not an
    integer (``None`` otherwise).

    Built by :func:`discretise`; the arrays are read-only.

    Parameters
    ----------
    dt : float
        Step size ``Δ``.
    method : {"exponential", "exponential-euler", "euler"}
        The method the matrices implement.
    Phi : ndarray (N, N)
        State transition of one step (``e^{MΔ}``; ``I + Δ M`` for Euler-Maruyama).
    Psi : ndarray (N, noise_rank * w)
        Noise map, ``noise_rank`` column blocks of ``w`` columns each, ``w``
        the width of ``noise_cols`` (no columns without noise).
    noise_cols : slice
        The contiguous range of columns of ``S`` from its first to its last
        non-zero column (empty without noise).
    noise_rank : int
        Number of standard normals drawn per step and path (0 without noise).
    wiener_weights : ndarray (noise_rank,)
        ``f`` with ``ΔW = f' η``; ``[sqrt(Δ)]`` for the one-normal methods.
    G0, G1 : ndarray (N, ng)
        First-order-hold weights of the known inputs at ``t_n+`` and ``t_{n+1}-``.
    D0, D1 : ndarray (N, kd) or None
        Hold weights of the delayed output at ``t_n`` and ``t_{n+1}``; ``None``
        without a delay line.
    H0 : ndarray (N, nh) or None
        Weight of the nonlinearity frozen over the step; ``None`` without one.
    delay_steps : float or None
        ``P / Δ``, the delay in steps; ``None`` without a delay line.
    D0_start, D1_start : ndarray (N, kd) or None
        ``D0``, ``D1`` of the step split at ``t = P`` (see above).
    """

    dt: float
    method: str
    Phi: np.ndarray
    Psi: np.ndarray
    noise_cols: slice
    noise_rank: int
    wiener_weights: np.ndarray
    G0: np.ndarray
    G1: np.ndarray
    D0: np.ndarray | None
    D1: np.ndarray | None
    H0: np.ndarray | None
    delay_steps: float | None
    D0_start: np.ndarray | None = None
    D1_start: np.ndarray | None = None

    @property
    def noise_rows(self) -> int:
        """Rows of noise products in a step slot: ``noise_rank`` x the noise columns."""
        return self.noise_rank * (self.noise_cols.stop - self.noise_cols.start)

    @property
    def max_block(self) -> int | None:
        """Most steps whose delayed inputs are all known at a block's start."""
        if self.delay_steps is None:
            return None
        D = self.delay_steps
        Dc = math.ceil(D - _INTEGER_TOL)
        return Dc - 1 if abs(D - round(D)) > _INTEGER_TOL * D else Dc


def euler_stable_step(M: np.ndarray) -> float:
    """Largest ``dt`` with ``|1 + dt λ| < 1`` for every eigenvalue ``λ`` of ``M`` with Re < 0.

    Eigenvalues with non-negative real part are ignored (growth there is the
    system's, not the method's).

    Parameters
    ----------
    M : numpy.ndarray
        Square drift matrix (N, N).

    Returns
    -------
    float
        ``min(-2 Re λ / |λ|^2)`` over the eigenvalues with ``Re λ < 0``; ``inf``
        when there are none.
    """
    lam = np.linalg.eigvals(M)
    lam = lam[lam.real < 0]
    if lam.size == 0:
        return math.inf
    return float(np.min(-2.0 * lam.real / np.abs(lam) ** 2))


def _phi_integrals(M: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Φ = e^{MΔ}``, ``Γ0 = ∫0^Δ e^{M(Δ-s)} ds``, ``Γ1 = ∫0^Δ e^{M(Δ-s)} s ds`` (Van Loan)."""
    N = M.shape[0]
    X = np.zeros((3 * N, 3 * N))
    X[:N, :N] = M
    X[:N, N : 2 * N] = np.eye(N)
    X[N : 2 * N, 2 * N :] = np.eye(N)
    with single_blas_thread():  # small products: OpenBLAS's threads cost 100x under load
        E = scipy.linalg.expm(X * dt)
    return E[:N, :N], E[:N, N : 2 * N], E[:N, 2 * N :]


def convolution_covariance(M: np.ndarray, columns, dt: float) -> np.ndarray:
    """Covariance of ``X = [vec J[:, columns]; ΔW]``, ``J = ∫_0^dt e^{M(dt-s)} dw(s)``.

    ``J`` is the stochastic convolution of one step (scalar Wiener process
    ``w``); ``vec`` stacks the selected columns of ``J`` one below the other.
    Computed as ``Q = ∫_0^dt e^{Au} β β' e^{A'u} du`` with ``A = diag(I ⊗ M, 0)``
    and ``β = [vec I[:, columns]; 1]``: Van Loan's block exponential on a step
    ``h = dt / 2^k`` with ``||A|| h <= 1/4``, then ``k`` doublings
    ``Q(2h) = Q(h) + e^{Ah} Q(h) e^{A'h}``, so no large exponential (and no
    cancellation) occurs however stiff ``M`` is.

    Parameters
    ----------
    M : numpy.ndarray
        Drift matrix (N, N).
    columns : sequence of int
        Columns ``R`` of ``J`` to include (the rows that the diffusion reaches).
    dt : float
        Step length, positive.

    Returns
    -------
    numpy.ndarray
        Symmetric positive semidefinite ``Q`` of shape
        (N len(R) + 1, N len(R) + 1); the last row and column belong to ``ΔW``.
    """
    N = M.shape[0]
    R = [int(c) for c in columns]
    nr = len(R)
    d = N * nr + 1
    A = np.zeros((d, d))
    A[: N * nr, : N * nr] = np.kron(np.eye(nr), M)
    beta = np.zeros(d)
    beta[[j * N + c for j, c in enumerate(R)]] = 1.0
    beta[-1] = 1.0
    norm = float(np.linalg.norm(M, 1)) * dt
    k = max(0, math.ceil(math.log2(norm / _DOUBLING_NORM))) if norm > _DOUBLING_NORM else 0
    h = dt / 2**k
    X = np.zeros((2 * d, 2 * d))
    X[:d, :d] = -A
    X[:d, d:] = np.outer(beta, beta)
    X[d:, d:] = A.T
    with single_blas_thread():  # small products: OpenBLAS's threads cost 100x under load
        E = scipy.linalg.expm(X * h)
        expA = E[d:, d:].T  # e^{A h}
        Q = expA @ E[:d, d:]
        for _ in range(k):
            Q = Q + expA @ Q @ expA.T
            expA = expA @ expA
    return (Q + Q.T) / 2


def _convolution_factor(M: np.ndarray, S: np.ndarray, cols: slice, dt: float):
    """``Psi = [Psi_1 .. Psi_r]``, ``J S z = Σ_j Psi_j z[cols] η_j``; ``f`` with ``ΔW = f'η``."""
    N = M.shape[0]
    R = np.flatnonzero(np.any(S != 0, axis=1))
    Q = convolution_covariance(M, R, dt)
    lam, V = np.linalg.eigh(Q)
    keep = lam > _RANK_TOL * lam[-1]
    F = V[:, keep][:, ::-1] * np.sqrt(lam[keep][::-1])  # largest first
    S_R = S[R][:, cols]
    blocks = [F[: N * R.size, j].reshape(R.size, N).T @ S_R for j in range(F.shape[1])]
    return np.hstack(blocks), F[-1].copy()


def _noise_columns(S: np.ndarray) -> slice:
    cols = np.flatnonzero(np.any(S != 0, axis=0))
    if cols.size == 0:
        return slice(0, 0)
    return slice(int(cols[0]), int(cols[-1]) + 1)


def discretise(
    system: LinearDelaySDE, dt: float, method: str, *, noise: bool = True
) -> Discretisation:
    """Step matrices of ``system`` for step ``dt`` (see the module docstring).

    Parameters
    ----------
    system : LinearDelaySDE
        The system to discretise.
    dt : float
        Step size ``Δ`` (positive; validated by the callers).
    method : {"exponential", "exponential-euler", "euler"}
        Stochastic exponential step (exact stochastic convolution), exponential
        step with the noise injected at the start of the step, or
        Euler-Maruyama (see the module docstring).
    noise : bool
        Keep the diffusion term; with ``False`` the step has no noise columns
        (``Psi`` is empty) and paths are deterministic.

    Returns
    -------
    Discretisation
        ``Phi``, the noise map ``Psi`` (``noise_rank`` column blocks), the
        hold matrices ``G0, G1`` (inputs),
        ``D0, D1`` (delayed output; ``None`` without delay) and ``H0``
        (nonlinearity; ``None`` without one), plus ``P / dt``.

    Raises
    ------
    InputError
        Unknown ``method``; fewer than two steps per delay; an Euler-Maruyama
        step beyond the stability limit of the linear drift.

    Warns
    -----
    StepSizeWarning
        Euler-Maruyama with ``dt |λ| > 1`` for a real eigenvalue (oscillatory,
        inaccurate although stable); fewer than 20 steps per delay.
    """
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}; got {method!r}", argument="method")
    M, N = system.M, system.order
    delay_steps = None
    if system.delay is not None:
        delay_steps = system.delay / dt
        if delay_steps < 2 - _INTEGER_TOL:
            raise InputError(
                f"dt = {dt:g} is too large for the delay P = {system.delay:g}: need at "
                f"least two steps per delay (dt <= {system.delay / 2:g})",
                argument="dt",
            )
        if delay_steps < 20:
            warnings.warn(
                f"dt = {dt:g} resolves the delay P = {system.delay:g} with only "
                f"{delay_steps:.1f} steps; the repetitive signal is coarsely sampled",
                StepSizeWarning,
                stacklevel=3,
            )
    if method == "euler":
        limit = euler_stable_step(M)
        if dt >= limit:
            raise InputError(
                f"dt = {dt:g} is beyond the Euler-Maruyama stability limit {limit:.4g} of "
                f"the loop's linear drift (fastest eigenvalue "
                f"{_fastest(M):.4g}); use dt < {limit:.4g} or method='exponential'",
                argument="dt",
            )
        if dt > limit / 2:
            warnings.warn(
                f"dt = {dt:g} is more than half the Euler-Maruyama stability limit "
                f"{limit:.4g}: the fast modes oscillate and the result is inaccurate",
                StepSizeWarning,
                stacklevel=3,
            )
        Phi = np.eye(N) + dt * M
        Gam0, Gam1 = dt * np.eye(N), np.zeros((N, N))
    else:
        Phi, Gam0, Gam1 = _phi_integrals(M, dt)
    cols = _noise_columns(system.S) if noise else slice(0, 0)
    if method == "exponential" and cols.stop > cols.start:
        Psi, weights = _convolution_factor(M, system.S, cols, dt)
    else:  # one normal per step: ΔW = sqrt(dt) η
        Psi = math.sqrt(dt) * (system.S if method == "euler" else Phi @ system.S)[:, cols]
        weights = np.array([math.sqrt(dt)])
    first, second = Gam0 - Gam1 / dt, Gam1 / dt  # FOH weights of the values at t_n, t_n+1
    D0 = D1 = D0_start = D1_start = None
    if system.delay is not None:
        assert delay_steps is not None and system.Bd is not None
        D0, D1 = first @ system.Bd, second @ system.Bd
        if method != "euler" and abs(delay_steps - round(delay_steps)) > _INTEGER_TOL * delay_steps:
            # the step containing t = P: no delayed input before P, a hold of
            # y from y(0) to y(t_n+1 - P) over the remaining h = t_n+1 - P
            h = (math.floor(delay_steps) + 1 - delay_steps) * dt
            _, Gam0h, Gam1h = _phi_integrals(M, h)
            D0_start = frozen_array((Gam0h - Gam1h / h) @ system.Bd)
            D1_start = frozen_array(Gam1h / h @ system.Bd)
    H0 = None
    if system.nonlinearity is not None:
        assert system.Bh is not None
        H0 = Gam0 @ system.Bh
    return Discretisation(
        dt=float(dt),
        method=method,
        Phi=frozen_array(Phi),
        Psi=frozen_array(Psi),
        noise_cols=cols,
        noise_rank=0 if cols.stop == cols.start else weights.size,
        wiener_weights=frozen_array(weights),
        G0=frozen_array(first @ system.Bg),
        G1=frozen_array(second @ system.Bg),
        D0=None if D0 is None else frozen_array(D0),
        D1=None if D1 is None else frozen_array(D1),
        H0=None if H0 is None else frozen_array(H0),
        delay_steps=delay_steps,
        D0_start=D0_start,
        D1_start=D1_start,
    )


def _fastest(M: np.ndarray) -> complex:
    lam = np.linalg.eigvals(M)
    fast = lam[np.argmax(np.abs(lam))]
    return fast.real if fast.imag == 0 else fast


class _DelayLine:
    """Ring buffer of the delayed output ``y`` for a chunk of paths, shape (L, kd, paths)."""

    def __init__(self, system: LinearDelaySDE, disc: Discretisation, n_paths: int, n_steps: int):
        D = disc.delay_steps
        assert D is not None and system.Cy is not None and system.Dy is not None
        self.D: float = D
        self.integer = abs(D - round(D)) <= _INTEGER_TOL * D
        self.Dc = round(D) if self.integer else math.ceil(D)
        self.frac = 0.0 if self.integer else self.Dc - D
        self.Cy, self.CyT, self.DyT = system.Cy, system.Cy.T, system.Dy.T
        self.kd = system.Cy.shape[0]
        self.use_end = bool(np.any(disc.D1 != 0))  # Euler holds y_d[n] only
        # the step t_n < P < t_n+1 starts its (split) hold at y(0), see D0_start
        split = not self.integer and disc.D0_start is not None and self.use_end
        self.start_step = math.floor(D) if split else None
        # Until step D the delayed output is the empty pre-history: no buffer needed.
        self.active = n_steps >= D - _INTEGER_TOL
        self.L = self.Dc + 1
        self.ring = np.zeros((self.L if self.active else 0, self.kd, n_paths))
        self._vals = self._later = np.empty((0, self.kd, n_paths))  # fill's scratch
        self._direct = np.empty((0, self.kd))  # write's scratch

    @property
    def rows(self) -> int:
        """Slot rows taken by the held delayed values (``y_d[n]`` and maybe ``y_d[n+1]``)."""
        return self.kd * (2 if self.use_end else 1)

    def write(self, first: int, Z: np.ndarray, g: np.ndarray) -> None:
        """Store ``y`` for global steps ``first, first+1, ...`` from states ``Z`` (b, N, paths)."""
        if not self.active:
            return
        if self._direct.shape[0] < min(Z.shape[0], self.L):
            self._direct = np.empty((min(Z.shape[0], self.L), self.kd))  # reused: Dy g
        start, done = first % self.L, 0
        while done < Z.shape[0]:  # at most two contiguous pieces of the ring
            k = min(Z.shape[0] - done, self.L - start)
            piece = self.ring[start : start + k]
            if piece.shape[2] == 1:  # one 2-D product instead of k tiny ones
                _rows_times(Z[done : done + k, :, 0], self.CyT, piece[:, :, 0])
            else:
                np.matmul(self.Cy, Z[done : done + k], out=piece)
            piece += _rows_times(g[done : done + k], self.DyT, self._direct[:k])[:, :, None]
            start, done = 0, done + k

    def fill(self, n0: int, b: int, slots: np.ndarray) -> None:
        """Write ``y_d[n]`` (and ``y_d[n+1]``) for steps ``n0 .. n0+b-1`` into ``slots``.

        Rows stay as they are (zero from the start) while the block sees only the
        empty pre-history. The values ``y(t_j - P)``, ``j = n0 .. n0+b``, are
        gathered once into a contiguous scratch (slices of the ring, no index
        arrays), and with ``use_end`` both held values of every slot are copied
        from it in one pass, through a view whose row ``n`` is ``[y_d[n]; y_d[n+1]]``.
        """
        if not self.active:
            return
        v0 = self._first_defined(n0, b + 1)  # y(s) = 0 for s < 0: steps before v0
        if v0 > b:
            return
        if self._vals.shape[0] < b + 1:  # scratch for the longest block, reused
            self._vals = np.empty((b + 1, *self.ring.shape[1:]))
            self._later = np.empty_like(self._vals) if self.frac else self._later
        vals = self._vals[: b + 1]
        vals[:v0] = 0.0
        self._gather(n0 + v0 - self.Dc, vals[v0:])
        if self.frac:  # (1 - frac) y[i] + frac y[i + 1], as vals * (1 - frac) + frac * later
            vals[v0:] *= 1.0 - self.frac
            later = self._later[v0 : b + 1]
            self._gather(n0 + v0 - self.Dc + 1, later)
            later *= self.frac
            vals[v0:] += later
        kd = self.kd
        if self.use_end:
            # vals is C-contiguous, so with its own strides and twice the rows
            # (b, 2 kd, paths) the view's row n is vals[n] followed by vals[n + 1]
            pairs = np.lib.stride_tricks.as_strided(
                vals, shape=(b, 2 * kd, vals.shape[2]), strides=vals.strides, writeable=False
            )
            _copy_rows(slots, pairs)
        else:
            _copy_rows(slots, vals[:-1])
        if self.start_step is not None and n0 <= self.start_step < n0 + b:
            slots[self.start_step - n0, :kd] = self.ring[0]  # y(0), step 0 is still held
        if self.use_end and self.integer:
            # the hold that ends at s = 0 uses the left limit y(0-) = 0
            for j in range(round(self.D) - 1, round(self.D) + 2):
                if n0 < j <= n0 + b and abs(j - self.D) <= _INTEGER_TOL * self.D:
                    slots[j - n0 - 1, kd:] = 0.0

    def _first_defined(self, n0: int, count: int) -> int:
        """Smallest ``k < count`` with ``y(t_{n0+k} - P)`` defined (``count`` if none).

        The test of the step grid, ``j - D >= -tol D``, in the same double arithmetic;
        it holds from ``floor(D)`` or ``floor(D) + 1`` on.
        """
        k = max(0, math.floor(self.D) - 1 - n0)
        while k < count and (n0 + k) - self.D < -_INTEGER_TOL * self.D:
            k += 1
        return min(k, count)

    def _gather(self, first: int, out: np.ndarray) -> None:
        """``out[k] = ring[(first + k) mod L]``: at most two slices (``len(out) <= L``)."""
        start, done = first % self.L, 0
        while done < out.shape[0]:
            k = min(out.shape[0] - done, self.L - start)
            out[done : done + k] = self.ring[start : start + k]
            start, done = 0, done + k


def _copy_rows(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[...] = src`` for arrays (b, ...) of equal shape, row by row as raw bytes.

    A slot's rows are a short run between long strides, and NumPy's strided copy
    pays per run: when every row of both arrays is one contiguous run, each row is
    copied as one element of a ``b``-long byte-record view (2.5x faster for the
    20000 x 4 delayed values of one path). The bytes, hence the values, are the same.
    """
    if dst.shape[0] and dst[0].flags.c_contiguous and src[0].flags.c_contiguous:
        flat_dst = dst.reshape(dst.shape[0], -1)  # a view: the rows are contiguous
        if np.may_share_memory(flat_dst, dst):  # not a copy
            record = np.dtype((np.void, flat_dst.shape[1] * flat_dst.itemsize))
            flat_dst.view(record)[...] = src.reshape(src.shape[0], -1).view(record)
            return
    dst[...] = src


def _rows_times(a: np.ndarray, m: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out[:] = a @ m`` for a tall ``a`` (rows, k) and a small ``m`` (k, d), one BLAS thread.

    OpenBLAS splits one large product over threads, and on a busy machine
    waiting for the second thread cost 100x the arithmetic (20 ms instead of
    0.2 ms for 20 000 x 8 x 8).
    """
    with single_blas_thread():
        return np.matmul(a, m, out=out)


class _HeldInputs:
    """The inputs ``g(t_n)`` and the held-input terms ``c_n`` of the steps, by stretches.

    ``c_n = G0 g(t_n+) + G1 g(t_{n+1}-)``: the first-order hold between the
    one-sided limits. Evaluated for :data:`_INPUT_STEPS` steps (or a block, if
    longer) at a time, so a block of few steps (many paths) does not pay the
    signals' Python overhead on its own. ``g`` is computed elementwise, the same
    whatever the stretch; so is ``c`` row by row, except in a stretch of one step
    (BLAS rounds a one-row product its own way). The signal writes its channels
    into preallocated arrays (``Signal._evaluate_into`` / ``_limits_into``), ``g``
    itself receives ``g(t_n+)`` and is corrected at the jumps only.
    """

    def __init__(self, system: LinearDelaySDE, disc: Discretisation, n_steps: int, block: int):
        self.signal, self.dt, self.n_steps = system.inputs, disc.dt, n_steps
        self.G0T, self.G1T = disc.G0.T, disc.G1.T
        self.length = max(block, _INPUT_STEPS)
        self.jumps = self.signal._has_jumps()  # else g(t-) = g(t+) = g(t): one evaluation
        # buffers of the first (longest) stretch, reused by the later ones (a fresh
        # megabyte costs its page faults every stretch): c, its second product, g(t-)
        self._c = self._second = self._left = np.empty((0, 0))
        self.start, self.stop = 0, -1  # the cached steps [start, stop)

    def block(self, n0: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(t, g, c)`` of steps ``n0 .. n0+b``: ``t``, ``g`` at b+1 points, ``c`` at b.

        ``c`` is a view of a reused buffer, valid until the next call.
        """
        if not (self.start <= n0 and n0 + b <= self.stop):
            self._evaluate(n0, min(self.length, self.n_steps - n0))
        k = n0 - self.start
        return self.t[k : k + b + 1], self.g[k : k + b + 1], self.c[k : k + b]

    def _evaluate(self, n0: int, length: int) -> None:
        t = np.arange(n0, n0 + length + 1) * self.dt
        ng, d = self.G0T.shape
        if self._c.shape[0] < length:
            self._c, self._second = np.empty((length, d)), np.empty((length, d))
            self._left = np.empty((length + 1, ng)) if self.jumps else self._left
        g = np.empty((length + 1, ng))  # g(t+) until the jumps are corrected below
        # a stretch without jumps (most of a long run, e.g. between a Ramp's ends)
        # needs one evaluation: g(t-) = g(t+) = g(t) there
        jumps = self.jumps and self.signal._may_jump_within(t)
        if jumps:
            left = self._left[: length + 1]
            self.signal._limits_into(t, left, g)
        else:
            self.signal._evaluate_into(t, g)
            left = g
        # the same two products (same rows) as ever: BLAS rounds a one-row product
        # differently, so the split into stretches is kept as it is
        self.c = _rows_times(g[:-1], self.G0T, self._c[:length])
        self.c += _rows_times(left[1:], self.G1T, self._second[:length])
        if jumps:
            _values_from_limits(self.signal, t, left, g)
        self.t, self.g, self.start, self.stop = t, g, n0, n0 + length


def _values_from_limits(
    signal: Signal, t: np.ndarray, left: np.ndarray, right: np.ndarray
) -> np.ndarray:
    """``g(t)`` from its one-sided limits, in place of ``right``: equal to both except where
    the signal jumps.

    Evaluates ``g`` itself only at the (few) jump times, a third of the cost
    of evaluating it everywhere. Returns ``right``, now holding ``g(t)``.
    """
    differ = np.flatnonzero(np.not_equal(left, right).reshape(-1))
    if differ.size:
        jumps = np.unique(differ // right.shape[1])
        right[jumps] = evaluate(signal, t[jumps])
    return right


def _check_nonlinearity_output(h: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    h = np.asarray(h, dtype=float)
    if h.shape != shape:
        raise DimensionError(
            f"the plant nonlinearity must return shape {shape} for a batch of {shape[0]} "
            f"states; got {h.shape} (write it with x[..., i] indexing)",
            argument="nonlinearity",
        )
    return h


def integrate_blocks(
    system: LinearDelaySDE,
    disc: Discretisation,
    n_steps: int,
    seeds: Sequence[np.random.SeedSequence] | PathSeeds,
    *,
    engine: str = "auto",
    on_block: Callable[[int], None] | None = None,
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Integrate one chunk of paths, yielding blocks of consecutive states.

    Yields ``(n0, Z, g)`` with ``Z`` of shape (b+1, N, paths) holding the states
    at global steps ``n0 .. n0+b`` (``Z[0]`` is the block's initial state) and
    ``g`` (b+1, ng) the inputs there. ``Z`` is reused: consume it before the
    next iteration. ``on_block(steps_done)`` is called after each block.

    Layout: each step's slot holds ``[z; z_w η_1; ..; z_w η_r; 1; y_d[n]; y_d[n+1]]`` (paths
    contiguous), so one ``dgemm`` with the step matrix ``[Φ, Ψ, c_n, D0, D1]``
    advances every path, noise, held inputs and delayed outputs included,
    writing the next slot's state in place. What does not depend on the
    current state (inputs, delayed outputs, normals) is filled in
    for a whole block at once; the recurrence itself is left to a block
    engine (:mod:`eidmrc_toolbox.engines`). The compiled engine draws the
    normals itself, each thread its paths' in the call that advances them
    (one hand-over to the threads per block). With an explicit nonlinearity
    the NumPy loop engine advances one step at a time between its calls.

    Parameters
    ----------
    system : LinearDelaySDE
        The system to integrate (initial state ``system.z0`` for every path).
    disc : Discretisation
        Its step matrices from :func:`discretise`.
    n_steps : int
        Number of steps from ``t = 0``.
    seeds : sequence of numpy.random.SeedSequence, or PathSeeds
        One seed per path of the chunk; path ``i``'s normals are
        :mod:`eidmrc_toolbox.normals`' function of ``seeds[i]``.
        ``len(seeds)`` is the number of paths; a
        :class:`~eidmrc_toolbox.seeding.PathSeeds` range is hashed at once.
    engine : str
        Block engine (:data:`~eidmrc_toolbox.engines.ENGINES`); ``"auto"``
        picks the fastest available one.
    on_block : callable, optional
        ``on_block(steps_done)``, called after each block (progress reports).

    Yields
    ------
    n0 : int
        Global step index of the block's first state.
    Z : numpy.ndarray
        States at steps ``n0 .. n0+b``, shape (b+1, N, paths); a view of a
        buffer that the next iteration overwrites.
    g : numpy.ndarray
        Inputs ``g(t)`` at those steps, shape (b+1, ng).

    Raises
    ------
    DimensionError
        The nonlinearity returns an array of the wrong shape for a batch of
        states.
    """
    n_paths, N = len(seeds), system.order
    delay = _DelayLine(system, disc, n_paths, n_steps) if system.delay is not None else None
    nd = 0 if delay is None else delay.rows
    K = N + disc.noise_rows + 1 + nd  # slots: state, noise products, a row of ones, delayed values
    block = _BLOCK_ELEMENTS // max(1, n_paths * K)
    block = max(1, min(n_steps, max(16, block), disc.max_block or n_steps))
    # the step matrices of a sub-block are read every step: keep them cache-sized
    sub = max(1, min(block, _STEP_MATRIX_ELEMENTS // (N * K)))
    compiled = compiled_available(engine)
    # a Python nonlinearity steps the loop engine one step at a time: no threads
    n_threads = path_threads(n_paths) if compiled and system.nonlinearity is None else 1
    threads = PathThreads(n_paths, n_threads) if n_threads > 1 else None
    try:
        yield from _advance_blocks(
            system, disc, n_steps, seeds, engine, on_block, compiled, threads, block, sub, delay
        )
    finally:
        if threads is not None:
            threads.close()


def _advance_blocks(
    system: LinearDelaySDE,
    disc: Discretisation,
    n_steps: int,
    seeds: Sequence[np.random.SeedSequence] | PathSeeds,
    engine: str,
    on_block: Callable[[int], None] | None,
    compiled: bool,
    threads: PathThreads | None,
    block: int,
    sub: int,
    delay: _DelayLine | None,
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """The block loop of :func:`integrate_blocks` (which owns the threads)."""
    n_paths, N = len(seeds), system.order
    cols, rank, nw = disc.noise_cols, disc.noise_rank, disc.noise_rows
    K = N + nw + 1 + (0 if delay is None else delay.rows)
    Z = aligned_zeros((block + 1, K, n_paths))  # cache-line rows: the kernel's loads
    Z[:, N + nw] = 1.0
    Z[0, :N] = system.z0[:, None]
    # W[s].T = [Φ Ψ c_s D0 D1]' as F-ordered (K, N) matrices; only c_s changes per step
    W = np.empty((sub, N, K))
    W[:, :, :N] = disc.Phi
    W[:, :, N : N + nw] = disc.Psi
    start_step: int | None = None
    start_hold = delay_hold = np.empty((N, 0))
    if delay is not None:
        assert disc.D0 is not None and disc.D1 is not None
        delay_hold = np.hstack([disc.D0, disc.D1] if delay.use_end else [disc.D0])
        W[:, :, N + nw + 1 :] = delay_hold
        delay.write(0, Z[:1, :N], evaluate(system.inputs, [0.0]))
        if delay.start_step is not None:
            assert disc.D0_start is not None and disc.D1_start is not None
            start_step = delay.start_step
            start_hold = np.hstack([disc.D0_start, disc.D1_start])
    eta: np.ndarray | None = None
    noise: PathNormals | None = None
    if nw:
        noise = PathNormals(seeds, rank, compiled=compiled, threads=threads)
        eta = aligned_zeros((block, rank, n_paths))
    inputs = _HeldInputs(system, disc, n_steps, block)
    nl = system.nonlinearity
    # the compiled engine draws each thread's normals in the call that advances its paths
    in_kernel = compiled and nl is None and noise is not None
    if nl is not None:
        assert system.Bh is not None and disc.H0 is not None
        nh = system.Bh.shape[1]
        H0 = disc.H0
        hbuf = np.empty((N, n_paths))
        advance = select_engine("loop", n_paths)  # h(t, z) is Python: step by step
    else:
        advance = select_engine(engine, n_paths, threads, noise if in_kernel else None)
    for n0 in range(0, n_steps, block):
        b = min(block, n_steps - n0)
        t, g, held = inputs.block(n0, b)
        if delay is not None:
            delay.fill(n0, b, Z[:b, N + nw + 1 :])
        if noise is not None and eta is not None and not in_kernel:
            noise.take(eta[:b])
        for a in range(0, b, sub):
            m = min(sub, b - a)
            W[:m, :, N + nw] = held[a : a + m]
            s_split = -1 if start_step is None else start_step - n0 - a
            if 0 <= s_split < m:
                W[s_split, :, N + nw + 1 :] = start_hold
            eta_a = None if eta is None else eta[a : a + m] if in_kernel else eta[a:]
            if nl is None:
                advance(Z[a:], W, eta_a, m, N, cols, rank)
            else:
                for s in range(a, a + m):
                    e_s = None if eta is None else eta[s : s + 1]
                    advance(Z[s : s + 2], W[s - a : s - a + 1], e_s, 1, N, cols, rank)
                    h = _check_nonlinearity_output(nl(t[s], Z[s, :nh].T), (n_paths, nh))
                    np.matmul(H0, h.T, out=hbuf)
                    Z[s + 1, :N] += hbuf
            if 0 <= s_split < m:
                W[s_split, :, N + nw + 1 :] = delay_hold
        yield n0, Z[: b + 1, :N], g
        if delay is not None:
            delay.write(n0 + 1, Z[1 : b + 1, :N], g[1:])
        # the next block starts from this one's last state; the slot's other rows
        # are rewritten per step (noise products, delayed values) or constant (ones)
        Z[0, :N] = Z[b, :N]
        if on_block is not None:
            on_block(n0 + b)

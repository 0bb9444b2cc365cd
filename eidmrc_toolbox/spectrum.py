"""Characteristic roots of the delay closed loop ``psi' = A psi + Ad psi(t - tau)``.

The roots are the zeros of ``det D(s)``, ``D(s) = sI - A - Ad e^{-s tau}``, of
which a retarded system has finitely many in any right half-plane.

Method (Breda, Maset and Vermiglio's spectral discretisation of the
infinitesimal generator, reduced to the delayed subspace):

1. Factor ``Ad = U V'`` with ``r = rank(Ad)`` columns (the MRC delays only
   ``xm``, so ``r = k``). Only ``z = V' psi`` needs a history, so the
   generator acts on ``(psi(t), z(t + theta))``, ``theta`` in ``[-tau, 0)``.
2. Collocate ``z`` at the ``M`` Chebyshev nodes ``theta_j = tau (cos(j pi/M) - 1)/2``,
   ``j = 1..M`` (``z(0) = V' psi``); the eigenvalues of the resulting
   ``(N + r M)``-square matrix approximate the roots. An eigenfunction is
   ``e^{s theta}``: Chebyshev interpolation on an interval of length ``tau``
   resolves it once ``M`` exceeds ``|Im s| tau / 2`` (the wavenumber) by a
   margin, so ``M = ceil(1.15 |Im s| tau / 2) + 24`` nodes are used for a
   frequency window ``|Im s| <= W``.
3. The window ``W`` comes from a frequency bound. Since
   ``det D = det(sI - A) det(I - G(s) e^{-s tau})`` with ``G(s) = V' (sI - A)^{-1} U``,
   a root needs ``phi(s) = rho(G(s)) e^{-tau Re s} >= 1``. ``log phi`` is
   subharmonic where ``G`` is analytic (Vesentini), so on
   ``{Re s > c, |Im s| > W}`` (with ``W`` above the eigenvalues of ``A`` right
   of ``c``) it is bounded by its values on the line ``Re s = c`` and the rays
   ``Im s = +-W``. Both are sampled (200 points per decade plus the eigenvalue
   frequencies of ``A``, up to ``||A|| + ||U|| ||V|| e^{-c tau}``, beyond which
   ``phi < 1`` holds analytically); ``W`` is the smallest frequency that passes,
   for ``c`` just left of the ``count``-th root found. ``M`` grows until its
   window covers ``W``.
4. The roots are computed at ``M`` and at a larger ``M2``; the two must agree
   (``max_change``) and each is then refined by Newton's method on ``det D``
   (step ``1 / trace(D(s)^{-1} D'(s))``, ``D' = I + tau Ad e^{-s tau}``).

That is ``method="dense"``: one eigenproblem of size ``N + rM`` for the whole
window, costly when a chain lies far out (``M`` in the hundreds). The default
``method="targeted"`` looks only where roots can be:

5. For a cut ``c`` (the predicted real part of the ``count``-th root, from
   ``c + log(phi(c + jw)) / tau`` along the line), the frequencies where
   ``phi(c + jw) >= 1`` and those of eigenvalues of ``A`` right of ``c`` form
   candidate intervals; each is widened until ``phi < 1`` on the rays
   ``Im s = a`` and ``Im s = b``, ``Re s >= c``. The half-strips between the
   intervals are then root-free by the subharmonic argument of step 3.
6. The intervals are covered by touching bands of at most 64 nodes. A band
   centred at ``w0`` collocates ``y(theta) = e^{-j w0 theta} z(theta)``, whose
   eigenfunctions ``e^{(s - j w0) theta}`` vary slowly near ``s = j w0``, so a
   band of half-width ``h`` needs ``nodes_for_frequency(h)`` nodes wherever it
   lies. Each band is solved at ``M`` and ``M2`` (step 4); if fewer than
   ``count`` roots lie right of ``c``, ``c`` is lowered and the search repeated.

What is certified: the reported roots are zeros of ``det D`` to the reported
backward errors, and the two discretisations agree; that no root with
``Re s >= cut`` lies outside ``|Im s| <= frequency_bound`` (outside the
bands, for the targeted method) rests on the grid evaluations of steps 3 and
5 (a numerical, not an interval-arithmetic, certificate).
:func:`delay_independent_check` is the cheap alternative: a frequency sweep
that certifies stability for every delay.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg as sla

from ._blas import single_blas_thread
from ._validation import as_matrix, as_positive_scalar, as_real_array, frozen_array
from .errors import ConvergenceError, InputError

__all__ = [
    "DelayIndependentResult",
    "DelaySpectrum",
    "delay_independent_check",
    "delay_independent_check_matrices",
    "delay_spectrum",
    "delay_spectrum_matrices",
    "nodes_for_frequency",
    "spectral_abscissa",
]

_MIN_NODES = 16
_NODE_FACTOR = 1.15
_NODE_MARGIN = 24
_BAND_NODES = 64  # nodes of the widest band of the targeted method
_METHODS = ("targeted", "dense")
_GRID_CAP = 1e4  # the line grid stops at ||A|| + _GRID_CAP * window(max_nodes)


class _Estimate(NamedTuple):
    """Raw collocation roots and what certifies them, before Newton refinement."""

    raw: np.ndarray  # the count rightmost, pairs completed
    everything: np.ndarray  # all accepted eigenvalues (for the Newton gaps)
    nodes: int
    nodes2: int
    change: np.ndarray  # per raw root, relative change at the second discretisation
    cut: float
    bound: float
    window: float
    problems: list[str]


_AXIS_TOL = 1e-10  # relative distance from the axis below which a root counts as on it
_EIG_TOL = 1e3 * np.finfo(float).eps  # eigenvalue accuracy relative to ||M||_F (_hurwitz)
_REPR_ROOTS = 4  # roots spelled out in a repr


@dataclass(frozen=True, eq=False)
class DelaySpectrum:
    """Rightmost characteristic roots of a linear system with one state delay.

    Attributes
    ----------
    roots : ndarray of complex
        Roots sorted by real part (descending); conjugates adjacent, the one
        with positive imaginary part first. ``count`` of them, plus one when
        needed to complete a conjugate pair.
    abscissa : float
        ``max Re(roots)``, the spectral abscissa (the system is exponentially
        stable iff it is negative).
    nodes : int
        Chebyshev nodes ``M`` of the reported discretisation (the largest band's
        for the targeted method).
    converged : bool
        Whether the two discretisations agree to ``tol``, every Newton
        refinement converged and the frequency window covers ``frequency_bound``.
    max_change : float
        Largest ``|s_M - s_M2| / max(1, |s_M|)`` over the reported roots
        between the discretisations with ``M`` and ``M2`` nodes.
    backward_errors : ndarray of float
        ``sigma_min(D(s)) / (|s| + ||A|| + ||Ad|| |e^{-s tau}|)`` at each root,
        the normwise backward error of the nonlinear eigenvalue problem.
    sigma_min : ndarray of float
        Smallest singular value of ``D(s)`` at each root.
    cut : float
        Real part down to which the search was certified (at or below the
        ``count``-th root's); roots with ``Re s >= cut`` are all inside the window.
    frequency_bound : float
        No root with ``Re s >= cut`` has ``|Im s|`` above this (see module notes).
    window : float
        Largest ``|Im s|`` the ``M``-node discretisation resolves.
    delay : float
        The delay ``tau``.
    rank : int
        Rank of ``Ad`` (size of the delayed subspace).
    """

    roots: np.ndarray
    abscissa: float
    nodes: int
    converged: bool
    max_change: float
    backward_errors: np.ndarray
    sigma_min: np.ndarray
    cut: float
    frequency_bound: float
    window: float
    delay: float
    rank: int

    @property
    def is_stable(self) -> bool:
        """``abscissa < -axis_tolerance``: a root on the axis is not stable.

        The roots are accurate to about 1e-13 of their size (backward errors
        ~1e-15), so a rightmost root at ``-4e-17`` (``x' = -20 x + 20 x(t - 2)``,
        a root at exactly 0) is marginal stability, which is not stability.
        """
        return bool(self.abscissa < -self.axis_tolerance)

    @property
    def axis_tolerance(self) -> float:
        """``1e-10 max(1, |λ_rightmost|)``: how far left of a line a root must lie to be left of it.

        Used for the axis (:attr:`is_stable`) and for a decay-rate bound
        ``abscissa < -α`` (:func:`~eidmrc_toolbox.design.verify`).
        """
        scale = max(1.0, float(np.abs(self.roots[0]))) if self.roots.size else 1.0
        return _AXIS_TOL * scale

    def __repr__(self) -> str:
        shown = ", ".join(f"{z:.4g}" for z in self.roots[:_REPR_ROOTS])
        more = ", ..." if self.roots.size > _REPR_ROOTS else ""
        state = "stable" if self.is_stable else "not stable"
        return (
            f"<DelaySpectrum abscissa {self.abscissa:.6g} ({state}), converged={self.converged}, "
            f"delay {self.delay:g} s, rank {self.rank}, nodes {self.nodes}, "
            f"max change {self.max_change:.3g}, max backward error "
            f"{(self.backward_errors.max() if self.backward_errors.size else 0.0):.3g}; "
            f"{self.roots.size} roots: {shown}{more}>"
        )


@dataclass(frozen=True, eq=False)
class DelayIndependentResult:
    """Outcome of the delay-independent (small-gain) stability test.

    Attributes
    ----------
    A_hurwitz : bool
        All eigenvalues of ``A`` in the open left half-plane, by more than their
        accuracy (``1e3 eps ||A||_F``).
    A_plus_Ad_hurwitz : bool
        The delay-free system ``A + Ad`` is Hurwitz (the test at ``w = 0``).
    peak : float
        ``sup_{w > 0} rho((jwI - A)^{-1} Ad)`` on the grid, locally refined.
    peak_frequency : float
        Where the peak occurs (rad/s); ``0`` when the supremum is the limit
        ``w -> 0``.
    rho_at_zero : float
        ``rho(-A^{-1} Ad)``.
    stable_for_all_delays : bool
        ``A_hurwitz and A_plus_Ad_hurwitz and peak < 1``.
    omega : ndarray
        The frequency grid used.
    rho : ndarray
        ``rho((jwI - A)^{-1} Ad)`` on ``omega``.
    """

    A_hurwitz: bool
    A_plus_Ad_hurwitz: bool
    peak: float
    peak_frequency: float
    rho_at_zero: float
    stable_for_all_delays: bool
    omega: np.ndarray
    rho: np.ndarray

    def __repr__(self) -> str:
        grid = f"{self.omega[0]:.4g} .. {self.omega[-1]:.4g}" if self.omega.size else "empty"
        return (
            f"<DelayIndependentResult stable_for_all_delays={self.stable_for_all_delays}, "
            f"A_hurwitz={self.A_hurwitz}, A_plus_Ad_hurwitz={self.A_plus_Ad_hurwitz}, "
            f"peak {self.peak:.4g} at {self.peak_frequency:.4g} rad/s, "
            f"rho_at_zero {self.rho_at_zero:.4g}; {self.omega.size} frequencies {grid} rad/s>"
        )


# ---------------------------------------------------------------------------
# input checking


def _delay_matrices(cl) -> tuple[np.ndarray, np.ndarray, float]:
    try:
        A, Ad, tau = cl.A, cl.Ad, cl.delay
    except AttributeError as exc:
        raise InputError(
            f"cl must be a ClosedLoop (with .A, .Ad, .delay); got {type(cl).__name__}",
            argument="cl",
        ) from exc
    return A, Ad, tau


def _check_system(A, Ad, tau) -> tuple[np.ndarray, np.ndarray, float]:
    A = as_matrix("A", A, square=True)
    Ad = as_matrix("Ad", Ad, shape=A.shape)
    return A, Ad, as_positive_scalar("tau", tau)


def _positive_int(name: str, value, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(f"{name} must be an integer >= {minimum}; got {value!r}", argument=name)
    return int(value)


# ---------------------------------------------------------------------------
# discretisation


def nodes_for_frequency(omega: float, tau: float) -> int:
    """Chebyshev nodes ``M`` that resolve roots with ``|Im s| <= omega`` for delay ``tau``.

    ``M = ceil(1.15 omega tau / 2) + 24`` (at least 16): the eigenfunction
    ``e^{s theta}`` on ``[-tau, 0]`` has wavenumber ``omega tau / 2`` on the
    reference interval, and Chebyshev interpolation converges geometrically
    once the degree exceeds it.

    Parameters
    ----------
    omega : float
        Largest ``|Im s|`` (rad/s) to resolve; zero allowed.
    tau : float
        The delay (s), positive.

    Returns
    -------
    int
        Number of Chebyshev nodes, at least 16.

    Raises
    ------
    InputError
        Negative or non-finite ``omega``, non-positive or non-finite ``tau``.

    Examples
    --------
    >>> nodes_for_frequency(100.0, 2.0)
    139
    """
    omega = as_positive_scalar("omega", omega, allow_zero=True)
    tau = as_positive_scalar("tau", tau)
    return max(_MIN_NODES, int(np.ceil(_NODE_FACTOR * omega * tau / 2)) + _NODE_MARGIN)


def _window(nodes: int, tau: float) -> float:
    """Inverse of :func:`nodes_for_frequency`: the frequency ``nodes`` resolve."""
    return max(0.0, (nodes - _NODE_MARGIN) * 2.0 / (_NODE_FACTOR * tau))


def _chebyshev(M: int) -> np.ndarray:
    """Chebyshev differentiation matrix on the nodes ``cos(j pi / M)`` (Trefethen)."""
    x = np.cos(np.pi * np.arange(M + 1) / M)
    c = np.r_[2.0, np.ones(M - 1), 2.0] * (-1.0) ** np.arange(M + 1)
    dx = x[:, None] - x[None, :]
    D = np.outer(c, 1.0 / c) / (dx + np.eye(M + 1))
    return D - np.diag(D.sum(axis=1))


def _factor(Ad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Ad = U V'`` with ``rank(Ad)`` columns."""
    U, S, Vt = np.linalg.svd(Ad)
    if S[0] == 0:
        return U[:, :0], Vt[:0].T
    r = int(np.sum(S > max(Ad.shape) * np.finfo(float).eps * S[0]))
    return U[:, :r] * S[:r], Vt[:r].T


def _generator_eigenvalues(A, U, V, tau, M) -> np.ndarray:
    N, r = A.shape[0], U.shape[1]
    D = _chebyshev(M) * (2.0 / tau)
    G = np.zeros((N + r * M, N + r * M))
    G[:N, :N] = A
    G[:N, N + r * (M - 1) :] = U  # z at theta_M = -tau
    G[N:, :N] = np.kron(D[1:, :1], V.T)
    G[N:, N:] = np.kron(D[1:, 1:], np.eye(r))
    return sla.eigvals(G, overwrite_a=True, check_finite=False)


# ---------------------------------------------------------------------------
# frequency bound


def _frequency_grid(A: np.ndarray, top: float, tau: float, per_decade: int = 200) -> np.ndarray:
    low = min(1e-3, 0.1 / tau)
    top = max(top, 10 * low)
    decades = np.log10(top / low)
    grid = np.geomspace(low, top, int(np.ceil(per_decade * decades)) + 2)
    poles = np.abs(np.linalg.eigvals(A).imag)
    return np.unique(np.r_[0.0, grid, poles[poles <= top]])


def _radius(A, U, V, s) -> np.ndarray:
    """``rho(V' (sI - A)^{-1} U)`` for an array of complex ``s`` (batched)."""
    N = A.shape[0]
    out = np.empty(s.size)
    for start in range(0, s.size, 512):
        z = s[start : start + 512]
        S = z[:, None, None] * np.eye(N) - A
        try:
            X = np.linalg.solve(S, np.broadcast_to(U, (z.size, *U.shape)))
        except np.linalg.LinAlgError:  # some s on an eigenvalue of A: point by point
            out[start : start + z.size] = [_radius_at(Si, U, V) for Si in S]
            continue
        out[start : start + z.size] = _largest_modulus(V.T @ X)
    return out


def _phi(radius: np.ndarray, sigma, tau: float) -> np.ndarray:
    """``phi = rho(G(s)) e^{-Re s tau}``: ``inf`` where the factor overflows, 0 where ``rho`` is."""
    with np.errstate(over="ignore", invalid="ignore"):
        phi = radius * np.exp(-np.asarray(sigma) * tau)
    return np.where(radius == 0, 0.0, phi)  # not 0 * inf = nan


def _largest_modulus(G: np.ndarray) -> np.ndarray:
    """Spectral radii of a stack of ``r x r`` matrices (closed forms for ``r <= 2``)."""
    if G.shape[-1] == 1:
        return np.abs(G[:, 0, 0])
    if G.shape[-1] == 2:  # t +- q: the larger modulus has no cancellation
        t = 0.5 * (G[:, 0, 0] + G[:, 1, 1])
        q = np.sqrt(t * t - (G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] * G[:, 1, 0]))
        return np.maximum(np.abs(t + q), np.abs(t - q))
    return np.abs(np.linalg.eigvals(G)).max(axis=1)


def _radius_at(S: np.ndarray, U: np.ndarray, V: np.ndarray) -> float:
    try:
        return float(np.abs(np.linalg.eigvals(V.T @ np.linalg.solve(S, U))).max())
    except np.linalg.LinAlgError:
        return np.inf  # a pole of G


def _frequency_bound(A, U, V, tau, c) -> float:
    """``W`` such that no root with ``Re s >= c`` has ``|Im s| > W`` (grid certificate).

    A root needs ``phi(s) = rho(G(s)) e^{-Re s tau} >= 1``. ``log phi`` is
    subharmonic where ``G`` is analytic (Vesentini), so on the region
    ``{Re s > c, |Im s| > W}`` (free of eigenvalues of ``A`` by the choice of
    ``W``) it is below its supremum on the boundary: the line ``Re s = c`` and
    the rays ``Im s = +-W`` (``phi -> 0`` at infinity). Both are checked on grids.
    """
    normA = np.linalg.norm(A, 2)
    uv = np.linalg.norm(U, 2) * np.linalg.norm(V, 2)
    eigA = np.linalg.eigvals(A)
    inside = eigA[eigA.real >= c]
    bound = float(np.abs(inside.imag).max()) if inside.size else 0.0
    # the line Re s = c; past `top`, rho <= ||G|| <= uv / (w - ||A||) < e^{c tau}
    with np.errstate(over="ignore"):
        top = normA + uv * np.exp(-c * tau)
    if not np.isfinite(top):  # e^{-c tau} overflows (a long delay): no finite bound
        return np.inf
    omega = _frequency_grid(A, top, tau)
    fails = omega[_phi(_radius(A, U, V, c + 1j * omega), c, tau) >= 1]
    if fails.size:
        bound = max(bound, 1.012 * fails.max())  # one grid step (<= 1.2 %) beyond
    # the rays Im s = W, Re s >= c (the conjugate ray is its mirror image)
    offsets = np.r_[0.0, np.geomspace(1e-3 / tau, max(normA + uv, 10.0), 400)]
    for _ in range(60):
        sigma = c + offsets
        phi = _phi(_radius(A, U, V, sigma + 1j * bound), sigma, tau)
        if np.all(phi < 1):
            return float(bound)
        bound = max(1.1 * bound, bound + 1.0 / tau)
    return float(bound)


# ---------------------------------------------------------------------------
# Newton refinement


def _characteristic(A, Ad, tau, s):
    # without a delayed term e^{-s tau} may overflow (a root far left) and 0 * inf is nan
    E = Ad * np.exp(-s * tau) if Ad.any() else np.zeros_like(A)
    return s * np.eye(A.shape[0]) - A - E, np.eye(A.shape[0]) + tau * E


def _newton(A, Ad, tau, s0, radius) -> tuple[complex, bool]:
    """Newton on ``det D``; ``False`` when it leaves the disc ``|s - s0| <= radius``."""
    s, previous = complex(s0), np.inf
    for _ in range(40):
        Dm, dD = _characteristic(A, Ad, tau, s)
        try:
            tr = np.trace(np.linalg.solve(Dm, dD))
        except np.linalg.LinAlgError:
            return s, True  # exactly singular: s is a root
        if tr == 0 or not np.isfinite(tr):
            return complex(s0), False
        step = 1.0 / tr
        s -= step
        if abs(s - s0) > radius:
            return complex(s0), False
        scale = max(1.0, abs(s))
        if abs(step) <= 4 * np.finfo(float).eps * scale:
            return s, True
        # steps that stop shrinking at a tiny size are rounding in an ill-conditioned D(s)
        if abs(step) >= 0.5 * previous and abs(step) <= 1e-7 * scale:
            return s, True
        previous = abs(step)
    return s, abs(step) <= 1e-10 * max(1.0, abs(s))


def _residuals(A, Ad, tau, roots):
    nA, nAd = np.linalg.norm(A, 2), np.linalg.norm(Ad, 2)
    smin = np.array(
        [np.linalg.svd(_characteristic(A, Ad, tau, s)[0], compute_uv=False)[-1] for s in roots]
    )
    scale = np.abs(roots) + nA + (nAd * np.exp(-roots.real * tau) if nAd else 0.0)
    return smin / scale, smin


# ---------------------------------------------------------------------------
# public API


def _sort_roots(z: np.ndarray) -> np.ndarray:
    return z[np.lexsort((-z.imag, np.abs(z.imag), -z.real))]


def _select(ev: np.ndarray, window: float, count: int) -> np.ndarray:
    """The ``count`` rightmost eigenvalues inside the window, pairs completed."""
    ev = _sort_roots(ev[np.abs(ev.imag) <= window])
    take = min(count, ev.size)
    if 0 < take < ev.size and abs(ev[take - 1].imag) > 0 and ev[take].imag == -ev[take - 1].imag:
        take += 1
    return ev[:take]


def _refine(A, Ad, tau, raw: np.ndarray, everything: np.ndarray) -> tuple[np.ndarray, bool]:
    """Newton-refine the upper-half-plane roots, mirror their conjugates."""
    out, ok_all = [], True
    for s in raw:
        if s.imag < 0 and np.any(np.isclose(raw, s.conjugate(), rtol=0, atol=1e-12 * (1 + abs(s)))):
            continue
        others = everything[np.abs(everything - s) > 0]
        gap = np.min(np.abs(others - s)) if others.size else 1.0
        z, ok = _newton(A, Ad, tau, s, radius=0.3 * gap)
        ok_all &= ok
        if s.imag == 0:
            z = complex(z.real, 0.0)
        out.append(z)
        if s.imag > 0:
            out.append(z.conjugate())
    return _sort_roots(np.array(out, dtype=complex))[: raw.size], ok_all


# ---------------------------------------------------------------------------
# the dense method: one collocation for the whole window


def _dense(A, U, V, tau, count, nodes, max_nodes) -> _Estimate:
    """Today's method: grow one collocation until its window covers the frequency bound."""
    problems = []
    if nodes is None:
        # start from what an unstable root could need and room for count / 2 harmonics
        start = max(_frequency_bound(A, U, V, tau, 0.0), np.pi * count / tau)
        M = min(nodes_for_frequency(start, tau), max_nodes)
    else:
        M = nodes
    for _ in range(16):
        window = _window(M, tau)
        ev = _generator_eigenvalues(A, U, V, tau, M)
        raw = _select(ev, window if nodes is None else np.inf, count)
        if raw.size < count and nodes is None and M < max_nodes:
            M = min(2 * M, max_nodes)  # too few roots in the window: widen it
            continue
        cut = raw[-1].real - 1e-4 * max(1.0, abs(raw[-1].real)) if raw.size else 0.0
        bound = _frequency_bound(A, U, V, tau, cut)
        if not np.isfinite(bound):  # no number of nodes certifies the window
            break
        need = nodes_for_frequency(bound, tau)
        if nodes is not None or need <= M or M == max_nodes:
            break
        M = min(need, 2 * M, max_nodes)  # grow geometrically: the cut rises as M grows
    if raw.size < count:
        problems.append(
            f"only {raw.size} of count={count} roots lie in the window |Im s| <= "
            f"{_window(M, tau):.4g} of {M} nodes (max_nodes={max_nodes})"
        )
    elif bound > _window(M, tau):
        problems.append(
            f"{M} nodes resolve |Im s| <= {_window(M, tau):.4g} but roots with "
            f"Re s >= {cut:.4g} may reach |Im s| = {bound:.4g}"
            + (f" (max_nodes={max_nodes})" if M == max_nodes else "")
        )
    M2 = M + max(8, M // 4)
    ev2 = _generator_eigenvalues(A, U, V, tau, M2)
    change = np.array([np.min(np.abs(ev2 - s)) / max(1.0, abs(s)) for s in raw])
    return _Estimate(raw, ev, M, M2, change, cut, bound, _window(M, tau), problems)


# ---------------------------------------------------------------------------
# the targeted method: demodulated collocations on the candidate bands


def _band_eigenvalues(A, U, V, tau, M, center) -> np.ndarray:
    """Collocation eigenvalues demodulated at ``center``, right near ``Im s = center``.

    With ``z(theta) = e^{j center theta} y(theta)`` an eigenfunction becomes
    ``y = e^{(s - j center) theta}``, slowly varying for ``s`` near ``j center``:
    ``dy/dt = dy/dtheta + j center y``, ``y(0) = V' psi``, and the delayed term is
    ``U e^{-j center tau} y(-tau)``. A band of half-width ``h`` thus needs
    ``nodes_for_frequency(h)`` nodes wherever it lies (``center = 0`` is the
    plain collocation).
    """
    if center == 0:
        return _generator_eigenvalues(A, U, V, tau, M)
    N, r = A.shape[0], U.shape[1]
    D = _chebyshev(M) * (2.0 / tau)
    G = np.zeros((N + r * M, N + r * M), dtype=complex)
    G[:N, :N] = A
    G[:N, N + r * (M - 1) :] = U * np.exp(-1j * center * tau)  # z(-tau) = e^{-j c tau} y(-tau)
    G[N:, :N] = np.kron(D[1:, :1], V.T)
    G[N:, N:] = np.kron(D[1:, 1:] + 1j * center * np.eye(M), np.eye(r))
    return sla.eigvals(G, overwrite_a=True, check_finite=False)


def _line(A, U, V, tau, c, cap, reach, per_decade=200) -> tuple[np.ndarray, np.ndarray, bool]:
    """``phi(c + jw)`` on a grid up to where ``phi < 1`` holds analytically, and to ``reach``.

    The grid stops at ``||A|| + cap`` when that frequency is higher; the flag says so.
    """
    normA = np.linalg.norm(A, 2)
    uv = np.linalg.norm(U, 2) * np.linalg.norm(V, 2)
    # past `top`, rho <= ||G|| <= uv / (w - ||A||) < e^{c tau}
    top = normA + uv * np.exp(min(-c * tau, 700.0))
    cap += normA
    omega = _frequency_grid(A, min(max(top, reach), cap), tau, per_decade)
    return omega, _phi(_radius(A, U, V, c + 1j * omega), c, tau), bool(top > cap)


def _ray_clear(A, U, V, tau, c, w) -> bool:
    """``phi < 1`` on the ray ``Im s = w``, ``Re s >= c`` (sampled)."""
    reach = max(np.linalg.norm(A, 2) + np.linalg.norm(U, 2) * np.linalg.norm(V, 2), 10.0)
    sigma = c + np.r_[0.0, np.geomspace(1e-3 / tau, reach, 400)]
    return bool(np.all(_phi(_radius(A, U, V, sigma + 1j * w), sigma, tau) < 1))


def _candidate_intervals(A, U, V, tau, c, omega, phi) -> list[list[float]]:
    """Intervals ``[a, b]`` of ``Im s >= 0`` that hold every root with ``Re s >= c``.

    A root needs ``phi >= 1``, and ``log phi`` is subharmonic where ``G`` is
    analytic (Vesentini): on a half-strip ``{Re s > c, b < Im s < a'}`` free of
    eigenvalues of ``A`` it stays below its supremum on the boundary, the
    segment of the line ``Re s = c`` and the rays at both ends (``phi -> 0`` as
    ``Re s -> inf``). The intervals are the runs of the line grid where
    ``phi >= 1`` and the eigenvalues of ``A`` right of ``c``, each widened to
    the grid neighbours and on until ``phi < 1`` on the rays at its ends; the
    half-strips between them are root-free. An interval reaching ``Im s = 0``
    starts at 0 (its mirror image is covered by conjugation).
    """
    eigA = np.linalg.eigvals(A)
    marks = phi >= 1
    poles = np.searchsorted(omega, np.abs(eigA.imag[eigA.real >= c]))
    marks[poles.clip(0, omega.size - 1)] = True
    edges = np.flatnonzero(np.diff(np.r_[0, marks.astype(int), 0]))
    intervals: list[list[float]] = []
    for i, j in zip(edges[::2], edges[1::2] - 1, strict=True):
        a, b = omega[max(i - 1, 0)], omega[min(j + 1, omega.size - 1)]
        for _ in range(100):
            if a > 0 and not _ray_clear(A, U, V, tau, c, a):
                a = max(0.0, min(a / 1.1, a - 1.0 / tau))
            elif not _ray_clear(A, U, V, tau, c, b):
                b = max(1.1 * b, b + 1.0 / tau)
            else:
                break
        while intervals and a <= intervals[-1][1]:  # widening may reach earlier intervals
            a, b = min(a, intervals[-1][0]), max(b, intervals.pop()[1])
        intervals.append([a, b])
    if intervals and intervals[0][0] <= omega[1]:
        intervals[0][0] = 0.0
    return intervals


def _bands(intervals, tau) -> list[tuple[float, float, int]]:
    """Cover the intervals with touching bands ``(center, half_width, nodes)``.

    At most ``_BAND_NODES`` nodes a band: the cost of a band grows as the cube
    of its size while its cover grows linearly. A band at 0 is real and covers
    ``[-h, h]``.
    """
    widest = _window(_BAND_NODES, tau)
    out = []
    for a, b in intervals:
        if a == 0:
            h = min(b, widest)
            out.append((0.0, h, nodes_for_frequency(h, tau)))
            a = h
        if b > a:
            n = int(np.ceil((b - a) / (2 * widest)))
            h = (b - a) / (2 * n)
            out.extend((a + (2 * i + 1) * h, h, nodes_for_frequency(h, tau)) for i in range(n))
    return out


def _band_roots(A, U, V, tau, bands) -> list[np.ndarray]:
    """Per band, its eigenvalues with ``Im s >= 0`` inside its cover.

    Touching bands both keep an eigenvalue within ``pad`` of their common edge,
    and the copy from the upper band is dropped: no root falls between them.
    """
    out: list[np.ndarray] = []
    previous_top = -1.0
    for center, h, M in bands:
        ev = _band_eigenvalues(A, U, V, tau, M, center)
        lo = max(center - h, 0.0)
        pad = 1e-6 * (1.0 + center + h)
        keep = ev[(ev.imag >= (lo - pad if lo > 0 else 0.0)) & (ev.imag <= center + h + pad)]
        if out and abs(lo - previous_top) <= pad and out[-1].size and keep.size:
            gap = np.abs(keep[:, None] - out[-1][None, :]).min(axis=1)
            keep = keep[~((keep.imag <= lo + pad) & (gap <= pad))]
        out.append(keep)
        previous_top = center + h
    return out


def _mirror(upper: np.ndarray) -> np.ndarray:
    return np.r_[upper, upper[upper.imag > 0].conj()]


def _predicted_cut(omega, phi, c, tau, modes, count) -> float:
    """Where the ``count``-th rightmost root should lie, from ``phi`` on ``Re s = c``.

    Near frequency ``w`` the chain of roots of ``rho(G) e^{-s tau} = 1`` has
    ``Re s`` about ``c + log(phi(c + jw)) / tau`` and ``tau / (2 pi)`` roots per
    rad/s in each half-plane (one chain counted: an underestimate of the
    density, so a low guess); the ``modes`` count one each.
    """
    with np.errstate(divide="ignore"):
        sigma = c + np.log(phi) / tau
    weight = 2 * np.diff(omega, append=omega[-1]) * tau / (2 * np.pi)
    sigma, weight = np.r_[sigma, modes.real], np.r_[weight, np.ones(modes.size)]
    sigma, weight = sigma[np.isfinite(sigma)], weight[np.isfinite(sigma)]  # poles on the line
    order = np.argsort(-sigma)
    k = int(np.searchsorted(np.cumsum(weight[order]), count))
    return float(sigma[order[min(k, order.size - 1)]])


def _targeted(A, U, V, tau, count, max_nodes) -> _Estimate:
    """Roots right of a cut ``c``: bands only where the line ``Re s = c`` allows them.

    ``c`` starts at the predicted real part of the ``count``-th root and is
    lowered (from the prediction on the last line) until ``count`` roots lie
    right of it; every root with ``Re s >= c`` is then found, the count
    rightmost of them are reported.
    """
    limit = _window(max_nodes, tau)
    # modes blind to the delay are eigenvalues of A + Ad (and all roots are, as tau -> 0)
    modes = np.linalg.eigvals(A + U @ V.T)
    # the prediction wants the line out to where count roots of one chain can lie
    reach = np.linalg.norm(A, 2) + 2 * np.pi * count / tau
    omega, phi, _ = _line(A, U, V, tau, 0.0, _GRID_CAP * limit, reach, per_decade=40)
    c = _predicted_cut(omega, phi, 0.0, tau, modes, count)
    step = 1e-4 * (1.0 + abs(c))  # as the dense method's margin below the count-th root
    for _ in range(40):
        c -= step
        omega, phi, open_end = _line(A, U, V, tau, c, _GRID_CAP * limit, 0.0)
        intervals = _candidate_intervals(A, U, V, tau, c, omega, phi)
        bound = intervals[-1][1] if intervals else 0.0
        if open_end:
            bound = np.inf
        clipped = bound > limit
        if clipped:  # beyond max_nodes: the caller falls back to the dense method
            return _Estimate(
                np.zeros(0, complex),
                np.zeros(0, complex),
                0,
                0,
                np.zeros(0),
                c,
                bound,
                limit,
                [
                    f"roots with Re s >= {c:.4g} may reach |Im s| = {bound:.4g}, beyond the "
                    f"window {limit:.4g} of max_nodes={max_nodes} nodes"
                ],
            )
        bands = _bands(intervals, tau)
        per_band = _band_roots(A, U, V, tau, bands)
        upper = np.concatenate(per_band) if per_band else np.zeros(0, complex)
        if np.count_nonzero(_mirror(upper).real >= c) >= count:
            break
        # the bands' roots left of c are roots too: the count-th of them bounds the
        # count-th root from below; else go by the prediction on this line
        pool = -np.sort(-_mirror(upper).real)
        guess = pool[count - 1] if pool.size >= count else -np.inf
        guess = max(guess, _predicted_cut(omega, phi, c, tau, modes, count))
        step = max(c - guess + 1e-3 * (1.0 + abs(guess)), 2 * step, 0.05 * (1.0 + abs(c)))
    everything = _mirror(upper)
    raw = _select(everything[everything.real >= c], np.inf, count)
    problems = []
    if raw.size < count:
        problems.append(
            f"only {raw.size} of count={count} roots with Re s >= {c:.4g} lie in "
            f"|Im s| <= {limit:.4g}, the window of max_nodes={max_nodes} nodes"
        )
    # the second discretisation, band by band: M2 = M + max(8, M // 4)
    change = np.zeros(raw.size)
    M = max((m for _, _, m in bands), default=0)
    for (center, _, m), found in zip(bands, per_band, strict=True):
        mine = [i for i, s in enumerate(raw) if np.any(found == s) or np.any(found == s.conj())]
        if mine:
            ev2 = _band_eigenvalues(A, U, V, tau, m + max(8, m // 4), center)
            for i in mine:
                s = raw[i] if center == 0 or raw[i].imag >= 0 else raw[i].conjugate()
                change[i] = np.min(np.abs(ev2 - s)) / max(1.0, abs(s))
    window = max((c0 + h for c0, h, _ in bands), default=0.0)
    return _Estimate(raw, everything, M, M + max(8, M // 4), change, c, bound, window, problems)


def delay_spectrum_matrices(
    A,
    Ad,
    tau: float,
    *,
    count: int = 10,
    nodes: int | None = None,
    tol: float = 1e-6,
    strict: bool = True,
    max_nodes: int = 1200,
    method: str = "targeted",
) -> DelaySpectrum:
    """Rightmost roots of ``det(sI - A - Ad e^{-s tau}) = 0`` (see the module notes).

    Parameters
    ----------
    A, Ad : array_like, shape (N, N)
        Matrices on ``psi(t)`` and ``psi(t - tau)``.
    tau : float
        The delay, positive.
    count : int
        How many rightmost roots to report (one more to complete a conjugate pair).
    nodes : int, optional
        Force one dense discretisation with ``M`` Chebyshev nodes (at least 2)
        for the whole spectrum; by default the nodes are chosen from the
        frequency bound by :func:`nodes_for_frequency`.
    tol : float
        Agreement required between the discretisations with ``M`` and
        ``M2 = M + max(8, M // 4)`` nodes (relative to ``max(1, |s|)``).
    strict : bool
        Raise :class:`ConvergenceError` when not converged (else return
        ``converged=False``).
    max_nodes : int
        Largest ``M`` the automatic choice may use; for the targeted method,
        roots are sought up to the window of ``max_nodes`` nodes.
    method : {"targeted", "dense"}
        Bands only where roots can lie (default), or one collocation for the
        whole window (see the module notes; both certify the same way). When
        roots may lie beyond the window of ``max_nodes`` nodes, the targeted
        method hands over to the dense one, whose estimate within that window
        is returned (unconverged).

    Returns
    -------
    DelaySpectrum

    Raises
    ------
    InputError, DimensionError
        Bad matrices, delay, ``count``, ``nodes``, ``tol``, ``strict`` (not a
        bool), ``max_nodes`` or ``method``.
    ConvergenceError
        ``strict`` and the discretisations disagree, Newton fails, or the
        window needs more than ``max_nodes`` nodes.

    Examples
    --------
    ``x' = -x(t - 1)``: the rightmost roots are ``W_0(-1)`` and its conjugate.

    >>> sp = delay_spectrum_matrices([[0.0]], [[-1.0]], 1.0, count=2)
    >>> np.round(sp.roots, 6)
    array([-0.318132+1.337236j, -0.318132-1.337236j])
    """
    A, Ad, tau = _check_system(A, Ad, tau)
    count = _positive_int("count", count)
    tol = as_positive_scalar("tol", tol)
    if not isinstance(strict, (bool, np.bool_)):
        raise InputError(f"strict must be a bool; got {strict!r}", argument="strict")
    max_nodes = _positive_int("max_nodes", max_nodes, minimum=2)
    if nodes is not None:
        nodes = _positive_int("nodes", nodes, minimum=2)
    if method not in _METHODS:
        raise InputError(f"method must be one of {_METHODS}; got {method!r}", argument="method")
    U, V = _factor(Ad)
    if U.shape[1] == 0:  # no delayed term: an ordinary eigenvalue problem
        roots = _select(np.linalg.eigvals(A), np.inf, count)
        be, smin = _residuals(A, Ad, tau, roots)
        return _result(roots, 0, True, 0.0, be, smin, -np.inf, 0.0, np.inf, tau, 0)

    with single_blas_thread():  # OpenBLAS's threads slow these eigenproblems down (_blas)
        if method == "dense" or nodes is not None:
            est = _dense(A, U, V, tau, count, nodes, max_nodes)
        else:
            est = _targeted(A, U, V, tau, count, max_nodes)
            if est.problems:  # roots beyond the window of max_nodes: the dense estimate in it
                est = _dense(A, U, V, tau, count, None, max_nodes)
    problems = list(est.problems)
    max_change = float(est.change.max()) if est.change.size else 0.0
    if max_change > tol:
        problems.append(
            f"roots changed by {max_change:.3g} (> tol={tol:g}) between {est.nodes} and "
            f"{est.nodes2} nodes"
        )
    roots, newton_ok = _refine(A, Ad, tau, est.raw, est.everything)
    if not newton_ok:
        problems.append("Newton refinement did not converge for every root")
    be, smin = _residuals(A, Ad, tau, roots)
    converged = not problems
    if strict and not converged:
        raise ConvergenceError(
            "delay spectrum not converged: "
            + "; ".join(problems)
            + ". Pass more nodes (or strict=False to inspect the estimate)."
        )
    return _result(
        roots,
        est.nodes,
        converged,
        max_change,
        be,
        smin,
        est.cut,
        est.bound,
        est.window,
        tau,
        U.shape[1],
    )


def _frozen_complex(z: np.ndarray) -> np.ndarray:
    out = np.array(z, dtype=complex, copy=True)
    out.setflags(write=False)
    return out


def _result(roots, M, converged, max_change, be, smin, cut, bound, window, tau, rank):
    return DelaySpectrum(
        roots=_frozen_complex(roots),
        abscissa=float(roots.real.max()) if roots.size else -np.inf,
        nodes=int(M),
        converged=bool(converged),
        max_change=float(max_change),
        backward_errors=frozen_array(be),
        sigma_min=frozen_array(smin),
        cut=float(cut),
        frequency_bound=float(bound),
        window=float(window),
        delay=float(tau),
        rank=int(rank),
    )


def delay_spectrum(
    cl,
    *,
    count: int = 10,
    nodes: int | None = None,
    tol: float = 1e-6,
    strict: bool = True,
    max_nodes: int = 1200,
    method: str = "targeted",
) -> DelaySpectrum:
    """Rightmost characteristic roots of a :class:`~eidmrc_toolbox.closed_loop.ClosedLoop`.

    The roots of ``det(sI - cl.A - cl.Ad e^{-s cl.delay}) = 0``; see
    :func:`delay_spectrum_matrices` for the parameters and the module notes for
    the method and what is certified.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop (anything with ``.A``, ``.Ad`` and ``.delay``).
    count : int
        How many rightmost roots to report (one more to complete a conjugate pair).
    nodes : int, optional
        Force the number of Chebyshev nodes (at least 2); default automatic.
    tol : float
        Agreement required between two discretisations (relative).
    strict : bool
        Raise :class:`ConvergenceError` when not converged (else return
        ``converged=False``).
    max_nodes : int
        Largest number of nodes the automatic choice may use.
    method : {"targeted", "dense"}
        Bands where roots can lie (default) or one collocation for the window.

    Returns
    -------
    DelaySpectrum

    Raises
    ------
    InputError, DimensionError
        ``cl`` lacks ``.A``, ``.Ad`` or ``.delay``, or bad keyword values (as for
        :func:`delay_spectrum_matrices`).
    ConvergenceError
        ``strict`` and the spectrum did not converge.

    Examples
    --------
    >>> from eidmrc_toolbox import closed_loop
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> sp = delay_spectrum(closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains), count=4)
    >>> bool(sp.converged), round(sp.abscissa, 4)
    (True, -1.0495)
    """
    A, Ad, tau = _delay_matrices(cl)
    return delay_spectrum_matrices(
        A,
        Ad,
        tau,
        count=count,
        nodes=nodes,
        tol=tol,
        strict=strict,
        max_nodes=max_nodes,
        method=method,
    )


def spectral_abscissa(
    cl,
    *,
    count: int = 10,
    nodes: int | None = None,
    tol: float = 1e-6,
    strict: bool = True,
    max_nodes: int = 1200,
    method: str = "targeted",
) -> float:
    """``max Re s`` over the characteristic roots of ``cl``: ``delay_spectrum(cl, ...).abscissa``.

    Parameters
    ----------
    cl : ClosedLoop
    count, nodes, tol, strict, max_nodes, method
        As for :func:`delay_spectrum_matrices`.

    Returns
    -------
    float
        Negative iff the loop is exponentially stable.

    Examples
    --------
    >>> from eidmrc_toolbox import closed_loop
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> round(spectral_abscissa(closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)), 4)
    -1.0495
    """
    return delay_spectrum(
        cl,
        count=count,
        nodes=nodes,
        tol=tol,
        strict=strict,
        max_nodes=max_nodes,
        method=method,
    ).abscissa


# ---------------------------------------------------------------------------
# delay-independent test


def delay_independent_check_matrices(A, Ad, omega=None) -> DelayIndependentResult:
    """Delay-independent stability of plain matrices (see :func:`delay_independent_check`).

    Parameters
    ----------
    A : array_like, shape (N, N)
        Matrix on ``psi(t)``.
    Ad : array_like, shape (N, N)
        Matrix on ``psi(t - tau)``.
    omega : array_like, optional
        Frequencies (rad/s) where ``rho((jwI - A)^{-1} Ad)`` is evaluated; their
        absolute values are sorted and deduplicated and non-positive ones
        dropped. Default: a logarithmic grid (200 per decade) from 1e-3 rad/s
        to ten times the largest ``|eig(A)|`` (at least 10 rad/s), plus the
        imaginary parts of the eigenvalues of ``A``.

    Returns
    -------
    DelayIndependentResult
        ``stable_for_all_delays`` is true iff ``A`` and ``A + Ad`` are Hurwitz
        (every eigenvalue left of the axis by more than ``1e3 eps ||M||_F``,
        their accuracy: a mode at 0 computed as ``-1e-15`` is not stable) and
        the peak of ``rho`` (refined around the grid maximum) is below one.

    Raises
    ------
    InputError
        Non-numeric or non-finite matrices, or an empty, non-numeric or
        non-finite ``omega``.
    DimensionError
        ``A`` not square, or ``Ad`` not of the shape of ``A``.
    """
    A = as_matrix("A", A, square=True)
    Ad = as_matrix("Ad", Ad, shape=A.shape)
    eigA, hurwitz = _hurwitz(A)
    hurwitz_0 = _hurwitz(A + Ad)[1]
    U, V = _factor(Ad)
    if omega is None:
        omega = _frequency_grid(A, 10 * max(np.abs(eigA).max(), 1.0), 1.0)[1:]
    else:
        omega = np.unique(np.abs(as_real_array("omega", omega).reshape(-1)))  # no str, bool
        if omega.size == 0 or not np.all(np.isfinite(omega)):
            raise InputError("omega must be a non-empty finite grid", argument="omega")
        omega = omega[omega > 0] if np.any(omega > 0) else omega
    if not hurwitz or U.shape[1] == 0:
        rho = np.zeros(omega.size) if hurwitz else np.full(omega.size, np.nan)
        peak, where, rho0 = (0.0, 0.0, 0.0) if hurwitz else (np.inf, np.nan, np.nan)
        return DelayIndependentResult(
            hurwitz,
            hurwitz_0,
            peak,
            where,
            rho0,
            bool(hurwitz and hurwitz_0),
            frozen_array(omega),
            frozen_array(rho),
        )
    rho = _rho(A, U, V, omega)
    rho0 = float(_rho(A, U, V, np.zeros(1))[0])
    i = int(np.argmax(rho))
    peak, where = _refine_peak(A, U, V, omega, i)
    if rho0 >= peak:  # supremum as w -> 0+
        peak, where = rho0, 0.0
    return DelayIndependentResult(
        A_hurwitz=hurwitz,
        A_plus_Ad_hurwitz=hurwitz_0,
        peak=float(peak),
        peak_frequency=float(where),
        rho_at_zero=rho0,
        stable_for_all_delays=bool(hurwitz and hurwitz_0 and peak < 1),
        omega=frozen_array(omega),
        rho=frozen_array(rho),
    )


def _hurwitz(M: np.ndarray) -> tuple[np.ndarray, bool]:
    """Eigenvalues of ``M`` and whether all lie left of the axis by more than their accuracy.

    Computed eigenvalues are accurate to about ``eps ||M||`` (times their
    condition): a mode at 0 comes out at ``-1e-15`` and is not stable.
    The margin is ``1e3 eps ||M||_F`` (:data:`_EIG_TOL`): eigenvalues of condition
    up to 1e3 are resolved, a slow but clearly stable mode (``-1e-6`` of a matrix
    of norm 1e5) still counts.
    """
    eig = np.linalg.eigvals(M)
    tol = _EIG_TOL * float(np.linalg.norm(M))
    return eig, bool(np.all(eig.real < -tol))


def _rho(A, U, V, omega):
    """``rho((jwI - A)^{-1} Ad) = rho(V' (jwI - A)^{-1} U)`` (the nonzero eigenvalues agree)."""
    return _radius(A, U, V, 1j * np.asarray(omega, dtype=float))


def _refine_peak(A, U, V, omega, i):
    """Golden-section search for the maximum of rho between the grid neighbours of ``i``."""
    from scipy.optimize import minimize_scalar

    lo = omega[max(i - 1, 0)]
    hi = omega[min(i + 1, omega.size - 1)]
    best = (float(_rho(A, U, V, omega[i : i + 1])[0]), float(omega[i]))
    if hi > lo:
        res = minimize_scalar(
            lambda w: -_rho(A, U, V, np.array([w]))[0],
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-10 * hi},
        )
        if -res.fun > best[0]:
            best = (float(-res.fun), float(res.x))
    return best


def delay_independent_check(cl, omega=None) -> DelayIndependentResult:
    """Certify stability for **every** delay ``tau >= 0`` (cheap; no root finding).

    Theory (Chen, Gu and Nett 1995; Gu, Kharitonov and Chen 2003, ch. 2):
    ``psi' = A psi + Ad psi(t - tau)`` is stable for every ``tau >= 0`` iff
    ``A`` is Hurwitz, ``A + Ad`` is Hurwitz (``tau = 0``) and
    ``rho((jwI - A)^{-1} Ad) < 1`` for all ``w > 0``: the roots move
    continuously with ``tau``, start at the eigenvalues of ``A + Ad`` and can
    only cross the axis at ``s = jw`` with ``e^{jw tau}`` an eigenvalue of
    ``(jwI - A)^{-1} Ad``, impossible when its spectral radius is below one.

    For the MRC loop ``Ad = blockdiag(0, 0, 0, wm)`` and the nonzero eigenvalues
    are those of ``G(jw) = [(jwI - A)^{-1}]_{xm,xm} wm``, the loop gain around
    the delay line with the delay line cut. The test is then the classical
    small-gain condition of modified repetitive control (stability for any
    period ``P``). At ``w = 0``, ``Mrc(0) = I``: with no feedback from ``xm``
    (``Km = 0``) ``G(0) = I``, ``rho = 1`` and ``A + Ad`` is singular (a root at
    ``s = 0`` for every ``P``); feedback lowers ``rho(G(0)) = rho(-A^{-1} Ad)``
    below one. A good internal model wants ``G(jw)`` near ``I`` over the band, so
    the test becomes marginal there; ``peak_frequency == 0`` flags a supremum
    attained as ``w -> 0+``. The delay-independent Lyapunov-Krasovskii
    functional (19) of the paper (constant ``Q``) certifies exactly this kind
    of stability, so a design that satisfies Theorem 3.1 must pass this test.

    Parameters
    ----------
    cl : ClosedLoop
    omega : array_like, optional
        Frequencies (rad/s); default a logarithmic grid (200 per decade) up to
        ten times the largest ``|eig(A)|`` plus the eigenvalues' imaginary parts,
        with a bounded local search around the grid maximum.

    Returns
    -------
    DelayIndependentResult

    Examples
    --------
    ``x' = -2 x + x(t - tau)`` is stable for every delay (``|1/(jw + 2)| < 1``):

    >>> r = delay_independent_check_matrices([[-2.0]], [[1.0]])
    >>> r.stable_for_all_delays, round(r.peak, 6), r.peak_frequency
    (True, 0.5, 0.0)
    """
    A, Ad, _ = _delay_matrices(cl)
    return delay_independent_check_matrices(A, Ad, omega)

"""Stability intervals in the delay of ``x' = A x + Ad x(t - tau)``.

A characteristic root ``s`` of ``det(sI - A - Ad e^{-s tau}) = 0`` can reach the
imaginary axis only at ``s = jw`` with ``z = e^{-jw tau}`` on the unit circle
and ``jw`` an eigenvalue of ``A + z Ad``. Its conjugate equation
``-jw`` in ``eig(A + Ad / z)`` holds too, so the Kronecker sum
``(A + z Ad) (+) (A + Ad / z)`` is singular; multiplied by ``z`` this is the
quadratic eigenvalue problem (Chen, Gu and Nett 1995; Gu, Kharitonov and Chen
2003, sec. 2.4)::

    [ z^2 (Ad (x) I) + z (A (x) I + I (x) A) + I (x) Ad ] v = 0,

whose unimodular eigenvalues ``z`` give every crossing frequency ``w`` (the
imaginary eigenvalues of ``A + z Ad``) and phase ``theta = w tau`` mod ``2 pi``.
Every candidate is polished by Newton's method on ``Re lambda(theta) = 0``
(``lambda`` the eigenvalue of ``A + e^{-j theta} Ad`` near the axis), so the
reported frequencies are exact to rounding. A frequency ``w`` is crossed at
the delays ``tau_k = (theta + 2 pi k) / w``; the direction of each crossing is
the sign of ``Re ds/dtau`` from first-order eigenvalue perturbation.

The number of roots in the open right half-plane is that of ``A + Ad`` at
``tau = 0+`` (a retarded system: the infinitely many other roots arrive from
``Re s = -inf``) and changes by ``2 * direction`` at each crossing, which gives
the stability intervals, non-monotone cases included (stability switches).
The count is checked never to go negative, which would mean a missed crossing.

The quadratic problem has size ``2 N^2``: it is meant for loops of up to a few
tens of states (the F-18 EID-MRC loop has ``N = 8``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ._blas import single_blas_thread
from ._validation import as_matrix, as_positive_scalar, frozen_array
from .errors import ConvergenceError, InputError

__all__ = [
    "DelayCrossing",
    "DelayMargins",
    "delay_margins",
    "delay_margins_matrices",
    "period_margin",
]

_MAX_ORDER = 40
_UNIT_TOL = 1e-2  # loose: candidates are polished, duplicates merged


@dataclass(frozen=True, eq=False)
class DelayCrossing:
    """One imaginary-axis crossing frequency and the delays at which it is crossed.

    Attributes
    ----------
    frequency : float
        ``w > 0`` (rad/s): the root pair ``+-jw`` is on the axis at ``delays``.
    phase : float
        ``theta = w tau`` mod ``2 pi``, in ``[0, 2 pi)``.
    delays : ndarray (K,)
        ``tau_k = (theta + 2 pi k) / w`` up to the ``tau_max`` of the analysis.
    directions : ndarray of int (K,)
        ``+1``: the pair moves into the right half-plane as ``tau`` grows;
        ``-1``: back into the left half-plane.
    """

    frequency: float
    phase: float
    delays: np.ndarray
    directions: np.ndarray


@dataclass(frozen=True, eq=False)
class DelayMargins:
    """Where in ``tau`` the delay system is exponentially stable.

    Attributes
    ----------
    stable_intervals : tuple of (float, float)
        Open intervals of ``tau`` in ``[0, tau_max]`` on which every root has
        ``Re s < 0`` (the last one may end at ``inf`` when no crossing is left).
    crossings : tuple of DelayCrossing
        Sorted by frequency.
    breakpoints : ndarray (B,)
        Sorted delays of all crossings up to ``tau_max``.
    unstable_counts : ndarray of int (B + 1,)
        Roots in the open right half-plane on ``[0, b_0)``, ``(b_0, b_1)``, ...
    unstable_at_zero : int
        Unstable eigenvalues of ``A + Ad`` (``tau = 0``).
    tau_max : float
        How far in ``tau`` the crossings were followed.
    delay_independent : bool
        Stable at ``tau = 0`` with no crossing frequency at all: stable for
        every ``tau >= 0``.
    zero_root : bool
        ``A + Ad`` is singular: ``s = 0`` is a root for every ``tau``.
    """

    stable_intervals: tuple
    crossings: tuple
    breakpoints: np.ndarray
    unstable_counts: np.ndarray
    unstable_at_zero: int
    tau_max: float
    delay_independent: bool
    zero_root: bool

    def is_stable(self, tau: float) -> bool:
        """Whether ``tau`` lies in one of the stable intervals (not on a crossing).

        Parameters
        ----------
        tau : float
            A delay in ``[0, tau_max]``.

        Returns
        -------
        bool

        Raises
        ------
        InputError
            ``tau`` negative, not finite, or beyond ``tau_max``.
        """
        return self.interval_containing(tau) is not None

    def interval_containing(self, tau: float) -> tuple[float, float] | None:
        """The stable interval around ``tau``, or ``None`` when ``tau`` is unstable.

        Parameters
        ----------
        tau : float
            A delay in ``[0, tau_max]``.

        Returns
        -------
        (float, float) or None

        Raises
        ------
        InputError
            ``tau`` negative, not finite, or beyond ``tau_max``.
        """
        try:
            t = float(tau)
        except (TypeError, ValueError) as exc:
            raise InputError(f"tau must be a number; got {tau!r}", argument="tau") from exc
        if not (np.isfinite(t) and 0 <= t <= self.tau_max):
            raise InputError(
                f"tau must be in [0, tau_max={self.tau_max:.6g}]; got {tau!r}", argument="tau"
            )
        for lo, hi in self.stable_intervals:
            if lo < t < hi or (t == 0 and lo == 0):
                return (lo, hi)
        return None

    @property
    def delay_margin(self) -> float:
        """End of the first stable interval when the system is stable at ``tau = 0``.

        ``inf`` for delay-independent stability, ``0`` when unstable at ``tau = 0``.
        """
        if self.unstable_at_zero or self.zero_root:
            return 0.0
        return float(self.stable_intervals[0][1]) if self.stable_intervals else 0.0

    def to_text(self) -> str:
        """The crossings and the stability intervals as a short table."""
        lines = [f"Delay margins (tau <= {self.tau_max:.6g}):"]
        for c in self.crossings:
            d = ", ".join(
                f"{t:.6g}{'+' if s > 0 else '-'}"
                for t, s in zip(c.delays[:6], c.directions[:6], strict=True)
            )
            more = " ..." if c.delays.size > 6 else ""
            lines.append(f"  w = {c.frequency:.6g} rad/s: tau = {d}{more}")
        if not self.crossings:
            lines.append("  no imaginary-axis crossing at any delay")
        spans = ", ".join(f"({lo:.6g}, {hi:.6g})" for lo, hi in self.stable_intervals)
        lines.append(f"  stable on: {spans or 'nowhere'}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.to_text()


def _eig_near_axis(M: np.ndarray) -> tuple[complex, np.ndarray, np.ndarray]:
    """Eigenvalue of ``M`` closest to the imaginary axis with its right and left vectors."""
    lam, W, V = sla.eig(M, left=True, right=True)
    i = int(np.argmin(np.abs(lam.real)))
    return complex(lam[i]), V[:, i], W[:, i]


def _polish(A: np.ndarray, Ad: np.ndarray, theta: float) -> tuple[float, float] | None:
    """Newton on ``Re lambda(theta) = 0``; returns ``(w, theta)`` or ``None``."""
    scale = np.linalg.norm(A, 1) + np.linalg.norm(Ad, 1)
    for _ in range(60):
        z = np.exp(-1j * theta)
        lam, v, u = _eig_near_axis(A + z * Ad)
        if abs(lam.real) <= 1e-13 * max(scale, 1.0):
            return lam.imag, theta
        dlam = (u.conj() @ (-1j * z * Ad) @ v) / (u.conj() @ v)
        if dlam.real == 0 or not np.isfinite(dlam):
            return None
        step = lam.real / dlam.real
        theta -= float(np.clip(step, -0.5, 0.5))
        if abs(step) < 1e-15 * max(1.0, abs(theta)):
            return lam.imag, theta
    return None


def _candidates(A: np.ndarray, Ad: np.ndarray) -> np.ndarray:
    """Unimodular eigenvalues ``z`` of the quadratic (Kronecker) eigenvalue problem."""
    N = A.shape[0]
    eye = np.eye(N)
    M2 = np.kron(Ad, eye)
    M1 = np.kron(A, eye) + np.kron(eye, A)
    M0 = np.kron(eye, Ad)
    Z, ID = np.zeros((N * N, N * N)), np.eye(N * N)
    left = np.block([[Z, ID], [-M0, -M1]])
    right = np.block([[ID, Z], [Z, M2]])
    z = sla.eigvals(left, right)
    z = z[np.isfinite(z)]
    return z[np.abs(np.abs(z) - 1) < _UNIT_TOL]


def _crossing_frequencies(A: np.ndarray, Ad: np.ndarray) -> list[tuple[float, float]]:
    """Polished ``(w, theta)`` pairs with ``w > 0``, ``theta`` in ``[0, 2 pi)``, merged."""
    found: list[tuple[float, float]] = []
    for z in _candidates(A, Ad):
        z = z / abs(z)
        lam = np.linalg.eigvals(A + z * Ad)
        if np.min(np.abs(lam.real)) > 1e-2 * max(1.0, np.abs(lam).max()):
            continue  # no eigenvalue near the axis: a spurious unimodular z
        got = _polish(A, Ad, float(-np.angle(z)))
        if got is None:
            continue
        w, theta = got
        if w < 0:  # the conjugate crossing: (w, theta) -> (-w, -theta)
            w, theta = -w, -theta
        if w <= 1e-12 * max(1.0, float(np.linalg.norm(A, 2))):
            continue  # s = 0 does not depend on tau; reported as zero_root
        theta = float(np.remainder(theta, 2 * np.pi))
        if not any(abs(w - f) <= 1e-8 * w and _same_phase(theta, t) for f, t in found):
            found.append((float(w), theta))
    return sorted(found)


def _same_phase(a: float, b: float) -> bool:
    d = abs(a - b) % (2 * np.pi)
    return min(d, 2 * np.pi - d) < 1e-6


def _direction(A: np.ndarray, Ad: np.ndarray, w: float, tau: float) -> int:
    """Sign of ``Re ds/dtau`` of the root at ``s = jw`` for delay ``tau``."""
    s = 1j * w
    E = Ad * np.exp(-s * tau)
    _, v, u = _eig_near_axis(A + E)
    # the zero eigenvalue mu of sI - A - E: ds/dtau = -(dmu/dtau) / (dmu/ds)
    dmu_dtau = u.conj() @ (s * E) @ v
    dmu_ds = u.conj() @ v + tau * (u.conj() @ E @ v)
    return 1 if (-dmu_dtau / dmu_ds).real > 0 else -1


def delay_margins_matrices(A, Ad, tau_max: float | None = None) -> DelayMargins:
    """Stability intervals in ``tau`` of ``x' = A x + Ad x(t - tau)`` (see the module notes).

    Parameters
    ----------
    A, Ad : array_like, shape (N, N)
        Matrices on ``x(t)`` and ``x(t - tau)`` (``N <= 40``).
    tau_max : float, optional
        How far to follow the crossings. Default: three times the largest
        first-crossing delay plus two periods ``2 pi / w`` of the slowest
        crossing frequency (``1`` when there is no crossing).

    Returns
    -------
    DelayMargins

    Raises
    ------
    InputError, DimensionError
        Bad matrices, ``N > 40`` or a non-positive ``tau_max``.
    ConvergenceError
        The count of unstable roots would become negative (a crossing missed).

    Examples
    --------
    ``x' = -x(t - tau)`` is stable for ``tau < pi / 2``:

    >>> dm = delay_margins_matrices([[0.0]], [[-1.0]], tau_max=3.0)
    >>> round(dm.delay_margin, 12) == round(np.pi / 2, 12), dm.stable_intervals[0][0]
    (True, 0.0)
    """
    A = as_matrix("A", A, square=True)
    Ad = as_matrix("Ad", Ad, shape=A.shape)
    if A.shape[0] > _MAX_ORDER:
        raise InputError(
            f"A has order {A.shape[0]}; the Kronecker method is limited to {_MAX_ORDER}",
            argument="A",
        )
    if tau_max is not None:
        tau_max = as_positive_scalar("tau_max", tau_max)
    # one similarity for every z: balancing |A| + |Ad| keeps eig(A + z Ad)
    _, T = sla.matrix_balance(np.abs(A) + np.abs(Ad), permute=False, separate=True)
    d = T[0]
    A_b, Ad_b = A * d[None, :] / d[:, None], Ad * d[None, :] / d[:, None]
    lam0 = np.linalg.eigvals(A + Ad)
    zero_root = bool(np.min(np.abs(lam0)) <= 1e-10 * max(1.0, np.abs(lam0).max()))
    unstable0 = int(np.sum(lam0.real > 0))
    with single_blas_thread():  # a dense eigenproblem of order 2 N^2 (see _blas)
        pairs = _crossing_frequencies(A_b, Ad_b)
    if tau_max is None:
        tau_max = (
            3 * max(t / w for w, t in pairs) + 4 * np.pi / min(w for w, _ in pairs)
            if pairs
            else 1.0
        )
    crossings = []
    events: list[tuple[float, int]] = []
    for w, theta in pairs:
        delays = (theta + 2 * np.pi * np.arange(int((tau_max * w - theta) // (2 * np.pi)) + 1)) / w
        delays = delays[(delays > 0) & (delays <= tau_max)]
        dirs = np.array([_direction(A_b, Ad_b, w, t) for t in delays], dtype=int)
        crossings.append(DelayCrossing(w, theta, frozen_array(delays), _frozen_int(dirs)))
        events += [(float(t), 2 * int(s)) for t, s in zip(delays, dirs, strict=True)]
    events.sort()
    counts = [unstable0]
    for _, change in events:
        counts.append(counts[-1] + change)
    if min(counts) < 0:
        raise ConvergenceError(
            "the count of unstable roots became negative: a crossing was missed "
            "(ill-conditioned matrices?)"
        )
    breaks = np.array([t for t, _ in events], dtype=float)
    # past tau_max the next crossing (always destabilising from a stable count) ends the span
    beyond = min(
        ((t + 2 * np.pi * (1 + (tau_max * w - t) // (2 * np.pi))) / w for w, t in pairs),
        default=np.inf,
    )
    edges = np.r_[0.0, breaks, beyond]
    intervals: list[tuple[float, float]] = []
    for c, lo, hi in zip(counts, edges[:-1], edges[1:], strict=True):
        if c == 0 and not zero_root and hi > lo:
            if intervals and intervals[-1][1] == lo:  # a crossing pair at one delay
                lo = intervals.pop()[0]
            intervals.append((float(lo), float(hi)))
    return DelayMargins(
        stable_intervals=tuple(intervals),
        crossings=tuple(crossings),
        breakpoints=frozen_array(breaks),
        unstable_counts=_frozen_int(np.array(counts, dtype=int)),
        unstable_at_zero=unstable0,
        tau_max=float(tau_max),
        delay_independent=bool(not pairs and unstable0 == 0 and not zero_root),
        zero_root=zero_root,
    )


def _frozen_int(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=int, copy=True)
    out.setflags(write=False)
    return out


def delay_margins(cl, tau_max: float | None = None) -> DelayMargins:
    """Stability intervals in the delay of a :class:`~eidmrc_toolbox.closed_loop.ClosedLoop`.

    Parameters
    ----------
    cl : ClosedLoop
        Its ``A``, ``Ad`` (the delay ``cl.delay`` itself is not used).
    tau_max : float, optional
        As in :func:`delay_margins_matrices`.

    Returns
    -------
    DelayMargins

    Raises
    ------
    InputError
        ``cl`` without ``A`` and ``Ad`` matrices, or a bad ``tau_max``.
    """
    try:
        A, Ad = cl.A, cl.Ad
    except AttributeError as exc:
        raise InputError(
            f"cl must be a ClosedLoop (with .A, .Ad); got {type(cl).__name__}", argument="cl"
        ) from exc
    return delay_margins_matrices(A, Ad, tau_max)


@dataclass(frozen=True)
class PeriodMargin:
    """How far the MRC period ``P`` can move before the loop loses stability.

    Attributes
    ----------
    period : float
        The nominal ``P``.
    lower, upper : float
        The stable interval of ``P`` around the nominal one (``upper`` may be ``inf``).
    stable : bool
        Whether the nominal period is stable at all (else ``lower = upper = P``).
    """

    period: float
    lower: float
    upper: float
    stable: bool

    @property
    def relative(self) -> tuple[float, float]:
        """``(lower / P - 1, upper / P - 1)``: the tolerated relative change."""
        return (self.lower / self.period - 1.0, self.upper / self.period - 1.0)


def period_margin(cl, tau_max: float | None = None) -> PeriodMargin:
    """The interval of periods ``P`` around ``cl.delay`` on which the EID-MRC loop is stable.

    The augmented matrices (14) do not depend on ``P`` (only the delay does), so
    this is the stable interval of :func:`delay_margins` containing ``P``.

    Parameters
    ----------
    cl : ClosedLoop
    tau_max : float, optional
        Default ``4 P`` or the default of :func:`delay_margins_matrices`,
        whichever is larger.

    Returns
    -------
    PeriodMargin

    Raises
    ------
    InputError
        ``cl`` is not a closed loop, or a bad ``tau_max``.
    """
    try:
        P = float(cl.delay)
    except AttributeError as exc:
        raise InputError(
            f"cl must be a ClosedLoop (with .delay); got {type(cl).__name__}", argument="cl"
        ) from exc
    dm = delay_margins(cl, tau_max)
    if tau_max is None and dm.tau_max < 4 * P:
        dm = delay_margins(cl, 4 * P)
    span = dm.interval_containing(min(P, dm.tau_max))
    if span is None:
        return PeriodMargin(P, P, P, False)
    hi = np.inf if span[1] >= dm.tau_max and span[1] == np.inf else span[1]
    return PeriodMargin(P, span[0], float(hi), True)

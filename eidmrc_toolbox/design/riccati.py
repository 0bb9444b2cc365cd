"""Riccati-based gains for the EID-MRC structure ``u = Ko xo + Km xm - ye``.

The Lyapunov-Krasovskii LMIs certify stability but tie the gains to nothing
else, and the solver often lands on very non-normal ``(Ko - Km) B1`` with input
disk margins near 0.002. This synthesis keeps the structure and the EID filter
and picks the gains from two Riccati equations:

* State gain: ``K = lqr(A + decay I, B1, Q, R)`` (python-control convention,
  ``A - B1 K`` Hurwitz, faster than ``-decay``). With ``xm ~ e = r - T x`` the
  law is ``u = Km r - (Km T - Ko) x``, so ``Ko = Km T - K`` makes the state
  feedback exactly the LQR one. ``Km = K`` for state tracking (``u = K e``, LQR
  on the tracking error); for output tracking ``Km`` is the DC inverse
  ``(T (B1 K - A)^{-1} B1)^+``, so ``r -> T x`` has unit static gain.
  At the plant input the loop then inherits the LQR return difference, hence
  its margins, wherever the observer and the MRC are faster or slower.
* Observer gain: ``"fast"`` places ``A - L C = -wo I`` (``L = (A + wo I) C^+``,
  square invertible ``C`` only); ``"kalman"`` solves the filter Riccati
  equation with process noise ``B1 B1' * q + I * 1e-6 ||B1||^2`` and unit
  measurement noise, which recovers the state loop as ``q`` grows (LTR).

Defaults derived from the plant (documented so a user can reproduce them):
``Q = T' T`` normalised to unit norm plus ``1e-6 I`` (weight on the tracked
quantity, every mode observable in the cost), ``R = r0 I`` with
``r0 = (sigma_min(B1) / wc)^2`` and ``wc = bandwidth`` (default four times the
largest MRC cutoff): the weakest input direction closes near ``wc``, the
strongest near ``cond(B1) wc``. A scalar ``R`` keeps the LQR guarantees at the
plant input (``sigma_max(S) <= 1`` for the state loop: gain margin
``[1/2, inf)``, 60 degrees of phase in every channel); the observer and the MRC
erode them only where they are slower than the state loop.
``wo = observer_speed`` (default ``1000 wc`` for ``"fast"``, ``wc^2`` for
``"kalman"``). On F-18 the defaults give an input disk margin of about 1.2
with a smaller tracking error than the LMI design (``tests/test_riccati.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._validation import as_matrix, as_positive_scalar
from ..eid import EIDFilter
from ..errors import InfeasibleDesignError, InputError
from ..gains import Gains
from ..mrc import MRC
from ..plant import StochasticPlant
from ..scenario import check_loop_dimensions, tracking_matrix
from .options import OBSERVERS
from .structure import check_plant_modes

if TYPE_CHECKING:
    pass

__all__ = ["RiccatiDesign", "riccati_gains"]


@dataclass(frozen=True, eq=False)
class RiccatiDesign:
    """Gains of the Riccati synthesis and the weights that produced them.

    Attributes
    ----------
    gains : Gains
    K : ndarray (m, n)
        The LQR state gain (``A - B1 K`` Hurwitz).
    Q, R : ndarray
        State and input weights used.
    bandwidth : float
        ``wc`` (rad/s) used for the default ``R``.
    observer : str
    observer_speed : float
        ``wo`` for ``"fast"``; the Kalman weight ``q`` for ``"kalman"``.
    decay_rate : float
    state_poles : ndarray
        Eigenvalues of ``A - B1 K``.
    observer_poles : ndarray
        Eigenvalues of ``A - L C``.
    """

    gains: Gains
    K: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    bandwidth: float
    observer: str
    observer_speed: float
    decay_rate: float
    state_poles: np.ndarray
    observer_poles: np.ndarray


def _weight(name: str, value, size: int) -> np.ndarray:
    M = as_matrix(name, value, shape=(size, size))
    if not np.allclose(M, M.T, rtol=1e-12, atol=0):
        raise InputError(f"{name} must be symmetric", argument=name)
    return np.asarray(M)


def riccati_gains(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    *,
    tracking: str = "state",
    bandwidth: float | None = None,
    state_weight=None,
    input_weight=None,
    observer: str = "fast",
    observer_speed: float | None = None,
    decay_rate: float = 0.0,
) -> RiccatiDesign:
    """``Ko``, ``Km``, ``L`` from an LQR state gain and a fast or Kalman observer.

    See the module notes for the structure and the defaults.

    Parameters
    ----------
    plant, mrc, eid
        The loop's specification (``mrc`` with ``n`` channels for state
        tracking, ``q`` for output tracking).
    tracking : {"state", "output"}
    bandwidth : float, optional
        ``wc`` (rad/s) for the default input weight; default four times the
        largest magnitude of an eigenvalue of ``mrc.wm``.
    state_weight : array_like (n, n), optional
        ``Q`` (symmetric positive semidefinite).
    input_weight : array_like (m, m), optional
        ``R`` (symmetric positive definite).
    observer : {"fast", "kalman"}
    observer_speed : float, optional
        ``wo`` (rad/s) of ``"fast"`` (default ``1000 wc``) or the process-noise
        weight ``q`` of ``"kalman"`` (default ``wc^2``).
    decay_rate : float
        Shift ``A`` by ``decay_rate I`` in the LQR so every state pole has
        ``Re <= -decay_rate``.

    Returns
    -------
    RiccatiDesign

    Raises
    ------
    InputError, DimensionError
        Bad specifications or weights, or ``observer="fast"`` with a ``C`` that
        is not square invertible.
    InfeasibleDesignError
        ``(A, B1)`` not stabilisable beyond ``-decay_rate`` or ``(C, A)`` not
        detectable (``status="structural"``, the modes named), or a Riccati
        equation without a stabilising solution (``status="riccati"``).

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> des = riccati_gains(ex.plant, ex.mrc, ex.eid)
    >>> bool(np.all(des.state_poles.real < 0)), des.observer
    (True, 'fast')
    """
    import control

    for key, value, cls in (
        ("plant", plant, StochasticPlant),
        ("mrc", mrc, MRC),
        ("eid", eid, EIDFilter),
    ):
        if not isinstance(value, cls):
            raise InputError(
                f"{key} must be a {cls.__name__}; got {type(value).__name__}", argument=key
            )
    T = tracking_matrix(plant, tracking)
    check_loop_dimensions(plant, mrc, eid, tracking)
    if observer not in OBSERVERS:
        raise InputError(
            f"observer must be one of {OBSERVERS}; got {observer!r}", argument="observer"
        )
    A, B1, C = (np.asarray(M, dtype=float) for M in (plant.A, plant.B1, plant.C))
    n, m, q = plant.n, plant.m, plant.q
    wc = (
        4.0 * float(np.abs(np.linalg.eigvals(mrc.wm)).max())
        if bandwidth is None
        else as_positive_scalar("bandwidth", bandwidth)
    )
    alpha = float(decay_rate)
    if not (np.isfinite(alpha) and alpha >= 0):
        raise InputError(f"decay_rate must be >= 0; got {decay_rate!r}", argument="decay_rate")
    if state_weight is None:
        Q = T.T @ T / np.linalg.norm(T.T @ T, 2) + 1e-6 * np.eye(n)
    else:
        Q = _weight("state_weight", state_weight, n)
    if input_weight is None:
        R = (np.linalg.svd(B1, compute_uv=False)[-1] / wc) ** 2 * np.eye(m)
    else:
        R = _weight("input_weight", input_weight, m)
    # lqr of A + alpha I needs (A, B1) stabilisable beyond -alpha, lqe (C, A) detectable
    check_plant_modes(plant, decay_rate=alpha, observer_decay_rate=0.0)
    try:
        K, _, _ = control.lqr(A + alpha * np.eye(n), B1, Q, R)
    except Exception as exc:  # slycot/scipy raise several types for a failed Riccati
        raise InfeasibleDesignError(
            f"the LQR Riccati equation has no stabilising solution ({exc})",
            status="riccati",
            hint="check state_weight and input_weight",
        ) from exc
    K = np.asarray(K, dtype=float)
    if tracking == "state":
        Km = K
    else:
        Km = np.linalg.pinv(T @ np.linalg.solve(B1 @ K - A, B1))
    Ko = Km @ T - K
    if observer == "fast":
        if q != n or np.linalg.matrix_rank(C) < n:
            raise InputError(
                "observer='fast' needs a square invertible C; use observer='kalman'",
                argument="observer",
            )
        wo = (
            1000.0 * wc
            if observer_speed is None
            else as_positive_scalar("observer_speed", observer_speed)
        )
        L = (A + wo * np.eye(n)) @ np.linalg.inv(C)
    else:
        wo = (
            wc**2
            if observer_speed is None
            else as_positive_scalar("observer_speed", observer_speed)
        )
        W = wo * B1 @ B1.T + 1e-6 * np.linalg.norm(B1, 2) ** 2 * np.eye(n)
        W = 0.5 * (W + W.T)  # exactly symmetric for the solver's check
        try:
            L, _, _ = control.lqe(A, np.eye(n), C, W, np.eye(q))
        except Exception as exc:
            raise InfeasibleDesignError(
                f"the filter Riccati equation has no stabilising solution ({exc})",
                status="riccati",
                hint="try observer='fast' (with a square invertible C) or another observer_speed",
            ) from exc
        L = np.asarray(L, dtype=float)
    return RiccatiDesign(
        gains=Gains(Ko, Km, L),
        K=K,
        Q=Q,
        R=R,
        bandwidth=wc,
        observer=observer,
        observer_speed=float(wo),
        decay_rate=alpha,
        state_poles=np.linalg.eigvals(A - B1 @ K),
        observer_poles=np.linalg.eigvals(A - L @ C),
    )

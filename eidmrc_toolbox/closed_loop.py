"""The augmented closed loop (13)-(14) as a linear stochastic delay system.

With ``psi = [xo; xd; xe; xm]`` (``xd = x - xo``) and ``r = wd = Hf = 0``::

    d psi = [Ahat psi + Bhat psi(t - P)] dt + AShat psi dw

Derivation, for a tracking matrix ``T`` (``e = r - T x``; ``T = I`` is the
paper's state tracking, ``T = C`` output tracking) and the MRC realisation
``xm = e + v``, ``dv = [-wm v + wm xm(t - P)] dt``::

    dx  = [A x + B1 Ko xo + B1 Km xm - B1 Ce xe] dt + AS x dw
    dxo = [A xo + L C xd + B1 Ko xo + B1 Km xm] dt
    dxd = [(A - L C) xd - B1 Ce xe] dt + AS (xo + xd) dw
    dxe = [(Ae + Be Ce) xe + Be B1+ L C xd] dt
    dxm = -T dx + [-wm xm - wm T x + wm xm(t - P)] dt

which gives the block matrices below; for ``T = I`` they are ``docs/paper_notes.md``'s
corrected reading of the paper's garbled (14).

Like the paper, (14) takes ``Hf = 0``: the nonlinearity is part of the lumped
disturbance the EID compensates. When ``Hf(t, x) = H x`` is linear (a
:class:`~eidmrc_toolbox.plant.LinearStateCoupling`), ``hf="linear"`` builds the
loop that is really simulated: the plant drifts with ``A + H`` while the
observer keeps its model ``A``, so ``H`` enters the ``xd`` row (``H`` on ``xo``
and ``xd``) and the ``xm`` row (``-T H`` on both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import frozen_array
from .eid import EIDFilter
from .errors import InputError
from .gains import Gains
from .mrc import MRC
from .plant import StochasticPlant, as_plant
from .scenario import check_loop_dimensions, tracking_matrix

__all__ = ["ClosedLoop", "augmented_matrices", "closed_loop"]


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """Matrices of the augmented delay system (14).

    Attributes
    ----------
    A : ndarray (N, N)
        ``Ahat``, the drift on ``psi(t)``.
    Ad : ndarray (N, N)
        ``Bhat``, the drift on ``psi(t - P)``.
    As : ndarray (N, N)
        ``AShat``, the diffusion on ``psi(t)`` (scalar Wiener process).
    delay : float
        The period ``P``.
    partition : dict of str -> slice
        Where ``xo``, ``xd``, ``xe``, ``xm`` sit in ``psi``.
    tracking : {"state", "output"}
        The tracking mode the loop was built for.
    """

    A: np.ndarray
    Ad: np.ndarray
    As: np.ndarray
    delay: float
    partition: dict
    tracking: str = "state"

    @property
    def order(self) -> int:
        """Dimension ``N = 2n + ne + k`` of ``psi``."""
        return self.A.shape[0]

    @property
    def state_labels(self) -> list[str]:
        """python-control style labels ``xo[0]``, ..., ``xm[k-1]``."""
        return [
            f"{name}[{i}]" for name, sl in self.partition.items() for i in range(sl.stop - sl.start)
        ]


HF_MODES = ("ignore", "linear")


def _check_specs(plant, mrc, eid, gains, hf) -> None:
    for name, value, cls in (
        ("plant", plant, StochasticPlant),
        ("mrc", mrc, MRC),
        ("eid", eid, EIDFilter),
        ("gains", gains, Gains),
    ):
        if not isinstance(value, cls):
            raise InputError(
                f"{name} must be a {cls.__name__}; got {type(value).__name__}", argument=name
            )
    if hf not in HF_MODES:
        raise InputError(f"hf must be one of {HF_MODES}; got {hf!r}", argument="hf")
    if hf == "linear" and plant.nonlinearity is not None and plant.linear_nonlinearity is None:
        raise InputError(
            "hf='linear' needs a linear nonlinearity (a LinearStateCoupling); this plant's "
            "Hf is a general callable, which (14) cannot represent",
            argument="hf",
        )


def augmented_matrices(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    gains: Gains,
    tracking: str = "state",
    hf: str = "ignore",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The matrices of the augmented delay system (14) as plain arrays.

    Parameters
    ----------
    plant, mrc, eid, gains, tracking
        As for :func:`closed_loop`.
    hf : {"ignore", "linear"}
        ``"ignore"``: ``Hf = 0`` (the paper's (14)); ``"linear"``: include a
        linear ``Hf = H x`` (see the module docstring).

    Returns
    -------
    Ahat, Bhat, AShat : ndarray (N, N)
        Drift on ``psi(t)``, drift on ``psi(t - P)``, diffusion.

    Raises
    ------
    InputError
        Arguments of the wrong type, or ``hf="linear"`` with a general ``Hf``.
    DimensionError
        Non-conformable specifications or gains.
    """
    _check_specs(plant, mrc, eid, gains, hf)
    T = tracking_matrix(plant, tracking)
    check_loop_dimensions(plant, mrc, eid, tracking)
    n, q, k, ne = plant.n, plant.q, T.shape[0], eid.order
    gains.check_dimensions(n=n, m=plant.m, q=q, k=k)
    A, B1, C, AS = plant.A, plant.B1, plant.C, plant.AS
    Ko, Km, L = gains.Ko, gains.Km, gains.L
    wm, Ae, Be, Ce = mrc.wm, eid.Ae, eid.Be, eid.Ce
    H = plant.linear_nonlinearity if hf == "linear" else None
    H = np.zeros((n, n)) if H is None else H
    LC = L @ C
    zne, znk = np.zeros((n, ne)), np.zeros((n, k))
    Ahat = np.block(
        [
            [A + B1 @ Ko, LC, zne, B1 @ Km],
            [H, A + H - LC, -B1 @ Ce, znk],
            [np.zeros((ne, n)), Be @ plant.B1_pinv @ LC, Ae + Be @ Ce, np.zeros((ne, k))],
            [
                -(wm @ T + T @ (A + H) + T @ B1 @ Ko),
                -(wm @ T + T @ (A + H)),
                T @ B1 @ Ce,
                -wm - T @ B1 @ Km,
            ],
        ]
    )
    N = Ahat.shape[0]
    Bhat = np.zeros((N, N))
    Bhat[N - k :, N - k :] = wm
    AShat = np.zeros((N, N))
    AShat[n : 2 * n, : 2 * n] = np.hstack([AS, AS])
    AShat[N - k :, : 2 * n] = -np.hstack([T @ AS, T @ AS])
    return Ahat, Bhat, AShat


def closed_loop(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    gains: Gains,
    *,
    tracking: str = "state",
    hf: str = "ignore",
) -> ClosedLoop:
    """Build the augmented closed loop (14) for given gains, any dimensions.

    Parameters
    ----------
    plant, mrc, eid : specifications
        The MRC has ``n`` channels for state tracking, ``q`` for output tracking.
    gains : Gains
        ``Ko`` (m x n), ``Km`` (m x k), ``L`` (n x q).
    tracking : {"state", "output"}
    hf : {"ignore", "linear"}
        ``"ignore"`` (default) is the paper's (14) with ``Hf = 0``, the loop
        Theorem 3.1 certifies; ``"linear"`` includes a linear ``Hf = H x``, the
        loop the simulator integrates.

    Returns
    -------
    ClosedLoop

    Raises
    ------
    InputError
        Arguments of the wrong type, or ``hf="linear"`` with a general ``Hf``.
    DimensionError
        Gains or specifications of non-conformable sizes.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> cl = closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    >>> cl.order
    8
    """
    plant = as_plant(plant)  # a control.StateSpace is converted here
    Ahat, Bhat, AShat = augmented_matrices(plant, mrc, eid, gains, tracking, hf)
    n, ne, k = plant.n, eid.order, mrc.channels
    bounds = np.cumsum([0, n, n, ne, k])
    names = ("xo", "xd", "xe", "xm")
    partition = {
        nm: slice(int(a), int(b)) for nm, a, b in zip(names, bounds[:-1], bounds[1:], strict=True)
    }
    return ClosedLoop(
        A=frozen_array(Ahat),
        Ad=frozen_array(Bhat),
        As=frozen_array(AShat),
        delay=mrc.period,
        partition=partition,
        tracking=tracking,
    )

"""A complete EID-MRC problem: plant, MRC, EID filter, signals and initial state."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._validation import as_positive_scalar, as_vector
from .eid import EIDFilter
from .errors import DimensionError, InputError
from .mrc import MRC
from .plant import StochasticPlant
from .signals import Signal, as_signal

__all__ = ["TRACKING_MODES", "Scenario", "tracking_matrix"]

TRACKING_MODES = ("state", "output")


def tracking_matrix(plant: StochasticPlant, tracking: str) -> np.ndarray:
    """``T`` with ``e = r - T x``: the identity for state tracking, ``C`` for output tracking.

    Parameters
    ----------
    plant : StochasticPlant
        The plant (``n`` states, output matrix ``C``).
    tracking : {"state", "output"}
        What the reference is compared with.

    Returns
    -------
    numpy.ndarray
        ``I_n`` (n, n) for ``"state"``, a copy of ``C`` (q, n) for ``"output"``.

    Raises
    ------
    InputError
        ``tracking`` is neither ``"state"`` nor ``"output"``.
    """
    if tracking == "state":
        return np.eye(plant.n)
    if tracking == "output":
        return np.array(plant.C)
    raise InputError(
        f"tracking must be one of {TRACKING_MODES}; got {tracking!r}", argument="tracking"
    )


def check_loop_dimensions(plant: StochasticPlant, mrc: MRC, eid: EIDFilter, tracking: str) -> None:
    """Raise :class:`DimensionError` unless plant, MRC and filter fit one loop."""
    k = tracking_matrix(plant, tracking).shape[0]
    if mrc.channels != k:
        what = "n (state tracking)" if tracking == "state" else "q (output tracking)"
        raise DimensionError(
            f"the MRC must have {what} = {k} channels; got {mrc.channels}", argument="mrc"
        )
    if eid.m != plant.m:
        raise DimensionError(
            f"the EID filter must have m = {plant.m} channels (the plant's inputs); got {eid.m}",
            argument="eid",
        )


@dataclass(frozen=True, eq=False, kw_only=True)
class Scenario:
    """Everything a simulation of the EID-MRC loop needs, except the gains.

    Parameters
    ----------
    plant : StochasticPlant
    mrc : MRC
        ``n`` channels for state tracking, ``q`` for output tracking.
    eid : EIDFilter
        ``m`` channels.
    reference : Signal, callable, vector or None
        ``r(t)`` of dimension ``n`` (state tracking) or ``q`` (output tracking).
    disturbance : Signal, callable, vector or None
        ``wd(t)`` of dimension ``p``.
    x0 : array_like (n,)
        Initial plant state.
    xo0 : array_like (n,), optional
        Initial observer state; defaults to ``x0``.
    t_final : float
        Horizon (s).
    tracking : {"state", "output"}
        ``e = r - x`` (the paper) or ``e = r - y``.
    name : str
        A label (must be a string).
    """

    plant: StochasticPlant
    mrc: MRC
    eid: EIDFilter
    reference: Signal | None = None
    disturbance: Signal | None = None
    x0: np.ndarray | None = None
    xo0: np.ndarray | None = None
    t_final: float = 10.0
    tracking: str = "state"
    name: str = field(default="scenario")

    def __post_init__(self):
        for key, cls in (("plant", StochasticPlant), ("mrc", MRC), ("eid", EIDFilter)):
            if not isinstance(getattr(self, key), cls):
                raise InputError(
                    f"{key} must be a {cls.__name__}; got {type(getattr(self, key)).__name__}",
                    argument=key,
                )
        if not isinstance(self.name, str):
            raise InputError(f"name must be a str; got {type(self.name).__name__}", argument="name")
        plant = self.plant
        check_loop_dimensions(plant, self.mrc, self.eid, self.tracking)
        k = self.mrc.wm.shape[0]
        x0 = np.zeros(plant.n) if self.x0 is None else as_vector("x0", self.x0, size=plant.n)
        xo0 = x0 if self.xo0 is None else as_vector("xo0", self.xo0, size=plant.n)
        object.__setattr__(self, "reference", as_signal("reference", self.reference, k))
        object.__setattr__(self, "disturbance", as_signal("disturbance", self.disturbance, plant.p))
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "xo0", xo0)
        object.__setattr__(self, "t_final", as_positive_scalar("t_final", self.t_final))

    @property
    def T(self) -> np.ndarray:
        """Tracking matrix: ``e = r - T x``."""
        return tracking_matrix(self.plant, self.tracking)

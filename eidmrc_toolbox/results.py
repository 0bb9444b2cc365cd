"""Recorded simulation results: arrays shaped (time, path, channel) and their summaries."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .errors import InputError

__all__ = ["RunInfo", "SimulationResult", "TimeSeriesResult"]


class TimeSeriesResult:
    """Helpers shared by recorded results (``t`` plus arrays of shape (T, paths, dim)).

    Windows are half-open, ``[start, stop)``, on the recorded samples; pass
    ``stop=np.inf`` to include the last sample. A window reaching beyond the
    recorded times uses the samples inside it; one holding no sample raises
    :class:`~eidmrc_toolbox.errors.InputError` (argument ``window``). (For
    full-resolution window statistics of large ensembles use
    :func:`~eidmrc_toolbox.simulate.simulate_ensemble`.)
    """

    fields: ClassVar[tuple[str, ...]] = ()
    t: np.ndarray

    def __post_init__(self):
        # results are immutable like the specifications: freeze the arrays too
        for name in ("t", *self.fields):
            getattr(self, name).setflags(write=False)

    def signal(self, name: str) -> np.ndarray:
        """The recorded array ``name`` (T, paths, dim)."""
        if name not in self.fields:
            raise InputError(f"name must be one of {self.fields}; got {name!r}", argument="name")
        return getattr(self, name)

    @property
    def n_paths(self) -> int:
        """Number of simulated paths."""
        return self.signal(self.fields[0]).shape[1]

    def window_mask(self, window=None) -> np.ndarray:
        """Boolean mask (T,) of the recorded times in ``[start, stop)`` (all when ``None``)."""
        if window is None:
            return np.ones(self.t.size, dtype=bool)
        try:
            a, b = (float(v) for v in window)
        except (TypeError, ValueError) as exc:
            raise InputError(
                f"window must be (start, stop); got {window!r}", argument="window"
            ) from exc
        if not a < b:
            raise InputError(f"window needs start < stop; got {window!r}", argument="window")
        mask = (self.t >= a) & (self.t < b)
        if not mask.any():
            raise InputError(
                f"window {window!r} contains no recorded sample (recorded t in "
                f"[{self.t[0]:g}, {self.t[-1]:g}])",
                argument="window",
            )
        return mask

    def mean(self, name: str = "e") -> np.ndarray:
        """Mean over paths, (T, dim)."""
        return self.signal(name).mean(axis=1)

    def std(self, name: str = "e") -> np.ndarray:
        """Sample standard deviation over paths (``ddof=1``; zeros for one path), (T, dim)."""
        x = self.signal(name)
        return x.std(axis=1, ddof=1) if x.shape[1] > 1 else np.zeros(x[:, 0].shape)

    def quantile(self, q, name: str = "e") -> np.ndarray:
        """Quantiles over paths, shape ``np.shape(q) + (T, dim)``."""
        return np.quantile(self.signal(name), q, axis=1)

    def rms(self, window=None, name: str = "e") -> np.ndarray:
        """Per-path RMS over time within ``window``, (paths, dim)."""
        x = self.signal(name)[self.window_mask(window)]
        return np.sqrt((x**2).mean(axis=0))

    def peak(self, window=None, name: str = "e") -> np.ndarray:
        """Per-path peak ``|.|`` within ``window``, (paths, dim)."""
        return np.abs(self.signal(name)[self.window_mask(window)]).max(axis=0)


@dataclass(frozen=True, eq=False, kw_only=True)
class RunInfo:
    """How a recorded run was made (shared by the EID-MRC and SDO results).

    Attributes
    ----------
    dt, method, record_every, n_steps : grid and integration method.
    seed_entropy, spawn_key : ``SeedSequence(seed_entropy, spawn_key=spawn_key)``
        reproduces the run.
    noise : whether the diffusion ``AS x dw`` was simulated.
    """

    dt: float
    method: str
    record_every: int
    n_steps: int
    seed_entropy: object
    spawn_key: tuple
    noise: bool


@dataclass(frozen=True, eq=False)
class SimulationResult(TimeSeriesResult, RunInfo):
    """Recorded EID-MRC loop; arrays are (time, path, channel).

    Attributes
    ----------
    t : ndarray (T,)
        Recorded times ``j dt``, ``j = 0, record_every, ...``.
    x : plant state (n).
    x_hat : observer state ``xo`` (7) (n).
    xe : EID filter state (10) (ne).
    xm : MRC output ``xm = e + v`` (k).
    u : control (11) (m); ``u = ue`` when ``eid=False``.
    w_hat : EID estimate (9) (m).
    ye : filtered estimate ``Ce xe`` (m); not fed back when ``eid=False``.
    e : tracking error ``r - T x`` (k).
    r : reference (k), wd : disturbance (p), d_eq : ``B1+ B2 wd`` (m), the part of
        the equivalent input disturbance due to ``wd`` (what ``w_hat`` estimates,
        apart from ``Hf`` and noise). These three are the same for every path
        (read-only broadcast views).
    dt, method, record_every, n_steps : grid and method.
    seed_entropy, spawn_key : ``SeedSequence(seed_entropy, spawn_key=spawn_key)``
        reproduces the run.
    eid, tracking, noise : loop options.
    """

    fields: ClassVar[tuple[str, ...]] = (
        "x",
        "x_hat",
        "xe",
        "xm",
        "u",
        "w_hat",
        "ye",
        "e",
        "r",
        "wd",
        "d_eq",
    )

    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    xe: np.ndarray
    xm: np.ndarray
    u: np.ndarray
    w_hat: np.ndarray
    ye: np.ndarray
    e: np.ndarray
    r: np.ndarray
    wd: np.ndarray
    d_eq: np.ndarray
    eid: bool
    tracking: str

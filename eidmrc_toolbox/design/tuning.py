"""``tune_margins``: the verified Riccati design with the largest disk margin under a bandwidth cap.

A grid search over the Riccati synthesis' knobs (the bandwidth ``wc`` of the
input weight, the observer speed ``wo`` and the decay rate): every point is
designed and verified by :func:`~eidmrc_toolbox.design.designer.design_eid_mrc`
(``synthesis="riccati"``), its margins come from the verification report, and
the returned design is the verified one with the largest input disk margin
whose complementary-sensitivity bandwidth is at most ``bandwidth_cap``. The
whole table it explored is returned, so the trade-off can be read off.

The MRC cutoff and the EID filter are part of the specification here and not
tuned (scale the MRC with :meth:`~eidmrc_toolbox.mrc.MRC.with_cutoff_scale` and
call again to include them).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..eid import EIDFilter
from ..errors import InputError, VerificationError
from ..mrc import MRC
from ..plant import StochasticPlant
from ..scenario import check_loop_dimensions
from .designer import DesignResult, design_eid_mrc
from .options import DesignOptions

__all__ = ["TuningPoint", "TuningResult", "tune_margins"]


@dataclass(frozen=True)
class TuningPoint:
    """One explored point of :func:`tune_margins`.

    Attributes
    ----------
    bandwidth : float
        ``wc`` (rad/s) of the input weight.
    observer_speed : float or None
        ``wo`` (``None``: the plant-derived default).
    decay_rate : float
    status : str
        ``"verified"``, ``"failed"`` or ``"error"`` (no Riccati solution).
    disk_margin : float
        Input disk margin (NaN without a design).
    bandwidth_T : float
        Bandwidth of ``T`` at the plant input (rad/s; NaN without a design).
    input_delay_margin : float
        Common input delay margin (s; NaN without a design).
    within_cap : bool
        Verified and ``bandwidth_T <= bandwidth_cap``.
    """

    bandwidth: float
    observer_speed: float | None
    decay_rate: float
    status: str
    disk_margin: float
    bandwidth_T: float
    input_delay_margin: float
    within_cap: bool


@dataclass(frozen=True, eq=False)
class TuningResult:
    """What :func:`tune_margins` explored and the design it chose.

    Attributes
    ----------
    best : DesignResult or None
        The verified design with the largest disk margin within the cap
        (``None`` when no point meets the cap).
    points : tuple of TuningPoint
        Every explored point, in the order explored.
    bandwidth_cap : float
        The cap on ``bandwidth_T`` (rad/s).
    """

    best: DesignResult | None
    points: tuple[TuningPoint, ...]
    bandwidth_cap: float

    def table(self) -> list[dict[str, Any]]:
        """The explored points as rows (JSON-ready apart from NaN).

        Returns
        -------
        list of dict
        """
        return [dict(p.__dict__) for p in self.points]

    def __repr__(self) -> str:
        ok = sum(p.within_cap for p in self.points)
        best = (
            "none within the cap"
            if self.best is None or self.best.margins is None
            else f"disk_margin={self.best.margins['disk_margin']:.3g}"
        )
        return (
            f"TuningResult({len(self.points)} points, {ok} within bandwidth_cap="
            f"{self.bandwidth_cap:.3g}, best: {best})"
        )


def _values(name: str, value: Any, allow_none: bool = False) -> tuple[Any, ...]:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) == 0:
        raise InputError(f"{name} must be a non-empty sequence; got {value!r}", argument=name)
    out: list[Any] = []
    for v in value:
        if v is None and allow_none:
            out.append(None)
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise InputError(f"{name} must hold numbers; got {v!r}", argument=name)
        f = float(v)
        if not math.isfinite(f) or f < 0 or (f == 0 and name != "decay_rates"):
            raise InputError(f"{name} must hold positive finite numbers; got {v!r}", argument=name)
        out.append(f)
    return tuple(out)


def tune_margins(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    *,
    bandwidth_cap: float = math.inf,
    bandwidths: Sequence[float] | None = None,
    observer_speeds: Sequence[float | None] = (None,),
    decay_rates: Sequence[float] = (0.0,),
    options: DesignOptions | None = None,
) -> TuningResult:
    """Maximise the verified input disk margin of the Riccati design under a bandwidth cap.

    Parameters
    ----------
    plant : StochasticPlant
        The plant.
    mrc : MRC
        The MRC.
    eid : EIDFilter
        The EID filter.
    bandwidth_cap : float
        Largest acceptable complementary-sensitivity bandwidth at the plant
        input (rad/s); default no cap.
    bandwidths : sequence of float, optional
        ``wc`` values (rad/s); default ``wc0 x (0.25, 0.5, 1, 2)`` with ``wc0``
        four times the largest MRC cutoff.
    observer_speeds : sequence of float or None
        ``wo`` values (``None``: the default ``1000 wc`` / ``wc^2``).
    decay_rates : sequence of float
        Decay rates of the LQR (``>= 0``).
    options : DesignOptions, optional
        Other design options (``tracking``, ``observer``, ``solver``, ...);
        ``synthesis``, ``bandwidth``, ``observer_speed``, ``decay_rate``,
        ``report_margins`` and ``raise_on_failure`` are set per point.

    Returns
    -------
    TuningResult

    Raises
    ------
    InputError
        A bad grid or cap, or bad options.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> res = tune_margins(ex.plant, ex.mrc, ex.eid, bandwidths=[1000.0])
    >>> res.best.success, len(res.table())
    (True, 1)
    """
    cap = float(bandwidth_cap) if isinstance(bandwidth_cap, (int, float)) else math.nan
    if isinstance(bandwidth_cap, bool) or not cap > 0:
        raise InputError(
            f"bandwidth_cap must be a positive number; got {bandwidth_cap!r}",
            argument="bandwidth_cap",
        )
    for key, obj, kind in (
        ("plant", plant, StochasticPlant),
        ("mrc", mrc, MRC),
        ("eid", eid, EIDFilter),
    ):
        if not isinstance(obj, kind):
            raise InputError(
                f"{key} must be a {kind.__name__}; got {type(obj).__name__}", argument=key
            )
    base = DesignOptions() if options is None else options
    if not isinstance(base, DesignOptions):
        raise InputError(
            f"options must be a DesignOptions; got {type(base).__name__}", argument="options"
        )
    if bandwidths is None:
        wc0 = 4.0 * float(np.abs(np.linalg.eigvals(mrc.wm)).max())
        bandwidths = [wc0 * f for f in (0.25, 0.5, 1.0, 2.0)]
    check_loop_dimensions(plant, mrc, eid, base.tracking)
    wcs = _values("bandwidths", bandwidths)
    wos = _values("observer_speeds", observer_speeds, allow_none=True)
    alphas = _values("decay_rates", decay_rates)
    points: list[TuningPoint] = []
    best: DesignResult | None = None
    best_disk = -math.inf
    nan = math.nan
    for alpha in alphas:
        for wc in wcs:
            for wo in wos:
                opts = base.replace(
                    synthesis="riccati",
                    bandwidth=wc,
                    observer_speed=wo,
                    decay_rate=alpha,
                    report_margins=True,
                    verify=True,
                    raise_on_failure=False,
                )
                try:
                    res = design_eid_mrc(plant, mrc, eid, opts)
                except (InputError, VerificationError):
                    points.append(TuningPoint(wc, wo, alpha, "error", nan, nan, nan, False))
                    continue
                mg = res.margins or {}
                disk = float(mg.get("disk_margin", nan))
                bw = float(mg.get("bandwidth_T", nan))
                ok = res.success and bw <= cap
                points.append(
                    TuningPoint(
                        wc,
                        wo,
                        alpha,
                        res.status,
                        disk,
                        bw,
                        float(mg.get("input_delay_margin_s", nan)),
                        bool(ok),
                    )
                )
                if ok and disk > best_disk:
                    best, best_disk = res, disk
    return TuningResult(best=best, points=tuple(points), bandwidth_cap=cap)

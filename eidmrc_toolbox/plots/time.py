"""Time-response plots of simulated loops (the paper's Figs. 2-7) and Monte Carlo bands.

Every function draws on a new pyplot figure (shown inline in Jupyter) or on the
axes given as ``ax=``, takes ``label=`` (legend labels), ``title=`` (``False``
for none) and matplotlib line keywords, and returns a ``control.ControlPlot``
(``.figure``, ``.axes``, ``.lines``). Axes are labelled with the signals' names
and units carried by the results.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import control
import numpy as np

from .._validation import as_positive_scalar
from ..ensemble import EnsembleStatistics
from ..errors import InputError
from ..results import SimulationResult, TimeSeriesResult
from ..sdo import SDOResult
from ._figure import finish, labels_for, line_array, new_axes

__all__ = [
    "plot_control",
    "plot_disturbance_estimates",
    "plot_ensemble",
    "plot_estimate_comparison",
    "plot_tracking",
    "plot_tracking_error",
]

_TIME = "Time (s)"


def _label(result: SimulationResult) -> str:
    return "With EID" if result.eid else "Without EID"


def _as_mapping(results) -> dict[str, SimulationResult]:
    """A result, a sequence of results or a mapping label -> result, as an ordered dict."""
    if isinstance(results, SimulationResult):
        results = [results]
    if isinstance(results, Mapping):
        items = dict(results)
    elif isinstance(results, Sequence) and not isinstance(results, str):
        items = {}
        for res in results:
            label = _label(res) if isinstance(res, SimulationResult) else repr(res)
            items[label if label not in items else f"{label} ({len(items)})"] = res
    else:
        items = {}
    if not items or not all(isinstance(r, SimulationResult) for r in items.values()):
        raise InputError(
            "results must be a SimulationResult, a sequence of them or a mapping "
            "label -> SimulationResult",
            argument="results",
        )
    return items


def _check_path(result: TimeSeriesResult, path: int) -> int:
    if (
        isinstance(path, bool)
        or not isinstance(path, (int, np.integer))
        or not (0 <= path < result.n_paths)
    ):
        raise InputError(
            f"path must be an integer in [0, {result.n_paths}); got {path!r}", argument="path"
        )
    return int(path)


def _check_channels(channels, k: int) -> list[int]:
    if channels is None:
        return list(range(k))
    try:
        shown = [int(c) for c in channels]
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"channels must be a sequence of ints; got {channels!r}", argument="channels"
        ) from exc
    if (
        not shown
        or any(not 0 <= c < k for c in shown)
        or any(c != orig for c, orig in zip(shown, channels, strict=True))
    ):
        raise InputError(
            f"channels must be non-empty indices in [0, {k}); got {channels!r}", argument="channels"
        )
    return shown


def _grid(rows: int, cols: int = 1, *, ax=None, height: float = 2.2) -> np.ndarray:
    axes = new_axes(rows, cols, ax=ax, figsize=(5.0 * cols, height * rows + 0.6))
    for a in axes[-1]:
        a.set_xlabel(_TIME)
    return axes


def plot_tracking(
    results, *, path: int = 0, channels=None, ax=None, label=None, title=None, **kwargs
) -> control.ControlPlot:
    """Tracked signal ``T x = r - e`` against the reference, per channel (Figs. 2-3).

    Parameters
    ----------
    results : SimulationResult, sequence or mapping label -> SimulationResult
        One column per result (e.g. with and without EID), one row per
        reference channel.
    path : int
        Which Monte Carlo path to show.
    channels : sequence of int, optional
        Reference channels to show (default: all), e.g. ``[0]`` for the
        paper's Fig. 2 and ``[1]`` for Fig. 3.
    ax : array of matplotlib Axes, optional
        ``len(channels) x len(results)`` axes to draw on; default a new figure.
    label : str or sequence of str, optional
        Column titles, one per result (default the mapping keys or "With EID" /
        "Without EID").
    title : str or False, optional
        Figure title; default none.
    **kwargs
        Line properties of the tracked signal (e.g. ``linewidth``).

    Returns
    -------
    control.ControlPlot
        ``axes[row, result]``, one row per shown channel; ``lines[row, result]``
        holds the lines ``tracked`` (the tracked state or output, named as in
        the plant) and ``reference``.
    """
    items = _as_mapping(results)
    first = next(iter(items.values()))
    k = first.r.shape[2]
    shown = _check_channels(channels, k)
    columns = labels_for(label, list(items))
    axes = _grid(len(shown), len(items), ax=ax)
    for col, (heading, res) in enumerate(zip(columns, items.values(), strict=True)):
        p = _check_path(res, path)
        tracked = _tracked_names(res)
        for row, i in enumerate(shown):
            a = axes[row, col]
            a.plot(
                res.t, res.r[:, p, i] - res.e[:, p, i], label=tracked[i], gid="tracked", **kwargs
            )
            a.plot(res.t, res.r[:, p, i], "--", label=res.channel_names("r")[i], gid="reference")
            unit = (res.units or {}).get(res.channel_names("e")[i])
            a.set_ylabel(f"{tracked[i]} [{unit}]" if unit else tracked[i])
            a.legend(loc="upper right", fontsize="small")
        axes[0, col].set_title(heading)
    return finish(axes, line_array(axes), title, None)


def _tracked_names(res: SimulationResult) -> list[str]:
    # "e_alpha" -> "alpha"; unnamed results track x[i] or y[i]
    names = res.channel_names("e")
    if all(n.startswith("e_") for n in names):
        return [n.removeprefix("e_") for n in names]
    sym = "x" if res.tracking == "state" else "y"
    return [f"{sym}[{i}]" for i in range(len(names))]


def _overlay(results, name: str, path: int, ax, label, title, kwargs) -> control.ControlPlot:
    """One axes per channel of signal ``name``, one line per result."""
    items = _as_mapping(results)
    first = next(iter(items.values()))
    dim = first.signal(name).shape[2]
    axes = _grid(dim, ax=ax)
    curves = labels_for(label, list(items))
    for curve, res in zip(curves, items.values(), strict=True):
        p = _check_path(res, path)
        for i in range(dim):
            axes[i, 0].plot(res.t, res.signal(name)[:, p, i], label=curve, **kwargs)
    for i in range(dim):
        axes[i, 0].set_ylabel(first.channel_label(name, i))
        axes[i, 0].legend(loc="upper right", fontsize="small")
    return finish(axes, line_array(axes), title, None)


def plot_tracking_error(
    results, *, path: int = 0, ax=None, label=None, title=None, **kwargs
) -> control.ControlPlot:
    """Tracking error ``e = r - T x`` per channel, one line per result (Fig. 5).

    Parameters
    ----------
    results : SimulationResult, sequence or mapping label -> SimulationResult
        One line per result in every axes. A mapping's keys are the legend
        labels; otherwise results are labelled "With EID" / "Without EID".
    path : int
        Which Monte Carlo path to show (the same index in every result).
    ax : array of matplotlib Axes, optional
        One axes per channel; default a new figure.
    label : str or sequence of str, optional
        Legend label per result (overrides the mapping keys / defaults).
    title : str or False, optional
        Figure title; default none.
    **kwargs
        Line properties (e.g. ``linewidth``, ``alpha``).

    Returns
    -------
    control.ControlPlot
        One axes per tracking channel (``axes[i, 0]`` shows ``e[i]``, labelled
        with its name and unit).

    Raises
    ------
    InputError
        ``results`` is not a result, a sequence or a mapping of results, or
        ``path`` is not a path index of every result.
    """
    return _overlay(results, "e", path, ax, label, title, kwargs)


def plot_control(
    results, *, path: int = 0, ax=None, label=None, title=None, **kwargs
) -> control.ControlPlot:
    """Control signals ``u`` per input, one line per result (Fig. 6).

    Parameters
    ----------
    results : SimulationResult, sequence or mapping label -> SimulationResult
        One line per result in every axes. A mapping's keys are the legend
        labels; otherwise results are labelled "With EID" / "Without EID".
    path : int
        Which Monte Carlo path to show (the same index in every result).
    ax : array of matplotlib Axes, optional
        One axes per channel; default a new figure.
    label : str or sequence of str, optional
        Legend label per result (overrides the mapping keys / defaults).
    title : str or False, optional
        Figure title; default none.
    **kwargs
        Line properties (e.g. ``linewidth``, ``alpha``).

    Returns
    -------
    control.ControlPlot
        One axes per plant input (``axes[i, 0]`` shows ``u[i]``, labelled with
        the input's name and unit).

    Raises
    ------
    InputError
        ``results`` is not a result, a sequence or a mapping of results, or
        ``path`` is not a path index of every result.
    """
    return _overlay(results, "u", path, ax, label, title, kwargs)


def plot_disturbance_estimates(
    result: SimulationResult,
    *,
    path: int = 0,
    estimates: Sequence[str] = ("w_hat", "ye"),
    ax=None,
    title=None,
    **kwargs,
) -> control.ControlPlot:
    """Equivalent input disturbance ``d_eq = B1+ B2 wd`` and its EID estimates (Fig. 4).

    Parameters
    ----------
    result : SimulationResult
    path : int
    estimates : sequence of {"w_hat", "ye"}
        The raw estimate (9) and/or the filtered one fed back (10).
    ax : array of matplotlib Axes, optional
        One axes per input channel; default a new figure.
    title : str or False, optional
        Figure title; default none.
    **kwargs
        Line properties of the estimates.

    Returns
    -------
    control.ControlPlot
        One axes per input channel (ylabel: the input's name and unit) with
        the lines ``d_eq_<input>`` and one per estimate.

    Raises
    ------
    InputError
        Not a result, unknown estimates or a bad ``path``.
    """
    if not isinstance(result, SimulationResult):
        raise InputError("result must be a SimulationResult", argument="result")
    if isinstance(estimates, str) or not isinstance(estimates, (Sequence, np.ndarray)):
        bad = [estimates]
    else:
        bad = [e for e in estimates if e not in ("w_hat", "ye")]
    if bad or not len(estimates):
        raise InputError(
            f"estimates must be a non-empty sequence of 'w_hat', 'ye'; got {estimates!r}",
            argument="estimates",
        )
    p = _check_path(result, path)
    m = result.d_eq.shape[2]
    axes = _grid(m, ax=ax)
    for i in range(m):
        a = axes[i, 0]
        a.plot(result.t, result.d_eq[:, p, i], "k--", label=result.channel_names("d_eq")[i])
        for name in estimates:
            a.plot(
                result.t,
                result.signal(name)[:, p, i],
                label=result.channel_names(name)[i],
                **kwargs,
            )
        a.set_ylabel(result.channel_label("u", i))
        a.legend(loc="upper right", fontsize="small")
    return finish(axes, line_array(axes), title, None)


def plot_estimate_comparison(
    eid_result: SimulationResult,
    sdo_result: SDOResult,
    *,
    path: int = 0,
    eid_estimate: str = "ye",
    ax=None,
    label=None,
    title=None,
    **kwargs,
) -> control.ControlPlot:
    """EID against SDO disturbance estimates, per input channel (Fig. 7).

    Each axes holds ``d_eq`` (dashed), the EID estimate (``ye`` or ``w_hat``)
    and the SDO's ``d_hat``.

    Parameters
    ----------
    eid_result : SimulationResult
        Simulation of the EID-MRC loop (provides ``d_eq`` and the estimate).
    sdo_result : SDOResult
        Simulation of the SDO baseline (provides ``d_hat``), with the same
        number of input channels.
    path : int
        Which Monte Carlo path to show (the same index in both results).
    eid_estimate : {"ye", "w_hat"}
        The filtered estimate fed back (10) or the raw estimate (9).
    ax : array of matplotlib Axes, optional
        One axes per input channel; default a new figure.
    label : sequence of two str, optional
        Legend labels of the two estimates; default ``("EID", "SDO")``.
    title : str or False, optional
        Figure title; default none.
    **kwargs
        Line properties of the two estimates.

    Returns
    -------
    control.ControlPlot
        One axes per input channel, with the lines ``d_eq_<input>``, ``EID`` and
        ``SDO``.

    Raises
    ------
    InputError
        Wrong result types, an unknown ``eid_estimate``, a ``path`` outside
        either result, or results with different numbers of input channels.
    """
    if not isinstance(eid_result, SimulationResult):
        raise InputError("eid_result must be a SimulationResult", argument="eid_result")
    if not isinstance(sdo_result, SDOResult):
        raise InputError("sdo_result must be an SDOResult", argument="sdo_result")
    if eid_estimate not in ("ye", "w_hat"):
        raise InputError(
            f"eid_estimate must be 'ye' or 'w_hat'; got {eid_estimate!r}", argument="eid_estimate"
        )
    p, q = _check_path(eid_result, path), _check_path(sdo_result, path)
    m = eid_result.d_eq.shape[2]
    if sdo_result.d_hat.shape[2] != m:
        raise InputError(
            "the two results have different numbers of input channels", argument="sdo_result"
        )
    eid_label, sdo_label = labels_for(label, ["EID", "SDO"])
    axes = _grid(m, ax=ax)
    for i in range(m):
        a = axes[i, 0]
        a.plot(
            eid_result.t, eid_result.d_eq[:, p, i], "k--", label=eid_result.channel_names("d_eq")[i]
        )
        a.plot(eid_result.t, eid_result.signal(eid_estimate)[:, p, i], label=eid_label, **kwargs)
        a.plot(sdo_result.t, sdo_result.d_hat[:, q, i], label=sdo_label, **kwargs)
        a.set_ylabel(eid_result.channel_label("u", i))
        a.legend(loc="upper right", fontsize="small")
    return finish(axes, line_array(axes), title, None)


def plot_ensemble(
    source,
    name: str = "e",
    *,
    kind: str = "std",
    k: float = 1.0,
    ax=None,
    label=None,
    title=None,
    **kwargs,
) -> control.ControlPlot:
    """Monte Carlo band per channel: mean ± k std, or outer quantiles around the median.

    Parameters
    ----------
    source : EnsembleStatistics or a recorded result with several paths
    name : str
        Signal, e.g. ``"e"``, ``"x"``, ``"u"``.
    kind : {"std", "quantile"}
        ``"quantile"`` uses the statistics' lowest/highest levels and median
        (5 %, 50 %, 95 % for a recorded result).
    k : float
        Width of the ``"std"`` band in standard deviations.
    ax : array of matplotlib Axes, optional
        One axes per channel; default a new figure.
    label : str, optional
        Legend label of the centre line; default "mean" or "median".
    title : str or False, optional
        Figure title; default the number of paths.
    **kwargs
        Line properties of the centre line.

    Returns
    -------
    control.ControlPlot
        Per channel one line (mean or median) and one filled band.

    Raises
    ------
    InputError
        Unknown source, signal or ``kind``.
    """
    k = as_positive_scalar("k", k, allow_zero=True)
    if isinstance(source, EnsembleStatistics):
        lower, centre, upper = source.band(name, kind=kind, k=k)
        t, n_paths = source.t, source.n_paths
        ylabels = [source.channel_label(name, i) for i in range(centre.shape[1])]
    elif isinstance(source, TimeSeriesResult):
        if kind == "std":
            centre, s = source.mean(name), source.std(name)
            lower, upper = centre - k * s, centre + k * s
        elif kind == "quantile":
            lower, centre, upper = source.quantile([0.05, 0.5, 0.95], name)
        else:
            raise InputError(f"kind must be 'std' or 'quantile'; got {kind!r}", argument="kind")
        t, n_paths = source.t, source.n_paths
        ylabels = [source.channel_label(name, i) for i in range(centre.shape[1])]
    else:
        raise InputError(
            "source must be EnsembleStatistics or a simulation result", argument="source"
        )
    (what,) = labels_for(label, ["mean" if kind == "std" else "median"])
    band = f"± {k:g} std" if kind == "std" else "quantile band"
    axes = _grid(centre.shape[1], ax=ax)
    for i in range(centre.shape[1]):
        a = axes[i, 0]
        a.fill_between(t, lower[:, i], upper[:, i], alpha=0.3, label=band)
        a.plot(t, centre[:, i], label=what, **kwargs)
        a.set_ylabel(ylabels[i])
        a.legend(loc="upper right", fontsize="small")
    return finish(axes, line_array(axes), title, f"{n_paths} paths")

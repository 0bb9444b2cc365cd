"""Loop-shaping plots of the exact-delay EID-MRC loop.

Every plot returns a python-control ``ControlPlot``, draws on a new pyplot
figure (shown inline in Jupyter) or on the axes given as ``ax=``, and takes
``label=``, ``title=`` (``False`` for none) and matplotlib line keywords.

Note: ``control.singular_values_plot`` given an FRD plots ``|frdata|`` as if it
were already a singular-value response, so the responses are passed through
``control.singular_values_response`` first.
"""

from __future__ import annotations

import control
import numpy as np

from ..errors import InputError
from ..loop_response import HarmonicTracking, LoopResponse, LoopShape
from ._figure import check_type, finish, labels_for, new_axes

__all__ = [
    "plot_harmonic_tracking",
    "plot_loop_gains",
    "plot_loop_response",
    "plot_sensitivities",
]


def _axes(rows: int, ax) -> np.ndarray:
    return new_axes(rows, 1, ax=ax, figsize=(6.4, 4.8), constrained=False)


_check = check_type


def plot_sensitivities(
    shape: LoopShape, *, ax=None, label=None, title=None, **kwargs
) -> control.ControlPlot:
    """Singular values of ``S`` and ``T`` at the plant input, peaks marked.

    Parameters
    ----------
    shape : LoopShape
        From :func:`~eidmrc_toolbox.loop_response.loop_shape`.
    ax : matplotlib Axes, optional
        Axes to draw on; default a new pyplot figure.
    label : sequence of two str, optional
        Curve labels; default ``("S", "T")``.
    title : str or False, optional
        Figure title; default with the disk margin.
    **kwargs
        Passed to ``control.singular_values_plot``.

    Returns
    -------
    control.ControlPlot
        ``lines[0]`` are the singular values of ``S`` (one line each), ``lines[1]``
        those of ``T``; the peaks are drawn as markers with the disk margin in the title.
    """
    _check("shape", shape, LoopShape)
    resp = control.singular_values_response([shape.S, shape.T])
    curves = labels_for(label, ["S", "T"])
    cplt = control.singular_values_plot(resp, ax=_axes(1, ax), label=curves, title=False, **kwargs)
    a = cplt.axes[0, 0]
    a.plot(
        [shape.peak_S_frequency],
        [shape.peak_S],
        "v",
        color="C0",
        label=f"max sigma(S) = {shape.peak_S:.3g}",
    )
    a.plot(
        [shape.peak_T_frequency],
        [shape.peak_T],
        "^",
        color="C1",
        label=f"max sigma(T) = {shape.peak_T:.3g}",
    )
    a.legend(loc="best", fontsize="small")
    return finish(
        cplt.axes,
        cplt.lines,
        title,
        f"Plant-input sensitivities (disk margin {shape.disk_margin:.3g}, "
        f"{shape.disk_phase_margin:.3g} deg)",
    )


def plot_loop_gains(
    shape: LoopShape, channels=None, *, ax=None, label=None, title=None, **kwargs
) -> control.ControlPlot:
    """Bode plot of the loop-at-a-time gains ``L_i`` (channel ``i`` open, others closed).

    Gain and phase crossovers of the reported margins are marked on the magnitude plot.

    Parameters
    ----------
    shape : LoopShape
    channels : sequence of int, optional
        Which input channels; default all.
    ax : array of two matplotlib Axes, optional
        Magnitude and phase axes; default a new pyplot figure.
    label : str or sequence of str, optional
        Curve labels, one per channel; default ``L0``, ``L1``, ...
    title : str or False, optional
        Figure title.
    **kwargs
        Passed to ``control.bode_plot``.

    Returns
    -------
    control.ControlPlot
        ``lines[0, 0][j]`` is ``|L_i|`` of the ``j``-th requested channel.
    """
    _check("shape", shape, LoopShape)
    chans = range(shape.L.ninputs) if channels is None else list(channels)
    loops = [shape.loop_at_a_time(i) for i in chans]
    curves = labels_for(label, [f"L{i}" for i in chans])
    cplt = control.bode_plot(loops, label=curves, ax=_axes(2, ax), title=False, **kwargs)
    mag = cplt.axes[0, 0]
    for j, i in enumerate(chans):
        ch = shape.channels[i]
        color = cplt.lines[0, 0][j].get_color()
        if np.isfinite(ch.gain_crossover):
            mag.plot(
                [ch.gain_crossover],
                [1.0],
                "o",
                color=color,
                label=f"L{i}: PM {ch.phase_margin:.3g} deg",
            )
        if np.isfinite(ch.phase_crossover):
            mag.plot(
                [ch.phase_crossover],
                [1.0 / ch.gain_margin],
                "s",
                color=color,
                label=f"L{i}: GM {ch.gain_margin:.4g}",
            )
    mag.legend(loc="best", fontsize="small")
    return finish(
        cplt.axes, cplt.lines, title, "Loop gain at the plant input, one channel at a time"
    )


def plot_loop_response(
    response: LoopResponse,
    harmonics: int = 10,
    *,
    ax=None,
    label=None,
    title=None,
    **kwargs,
) -> control.ControlPlot:
    """Singular values of ``r -> e`` and ``wd -> e``, the first harmonics marked.

    Parameters
    ----------
    response : LoopResponse
        From :func:`~eidmrc_toolbox.loop_response.loop_response`.
    harmonics : int
        Number of harmonics ``h 2 pi / P`` drawn as dotted vertical lines.
    ax : matplotlib Axes, optional
        Axes to draw on; default a new pyplot figure.
    label : sequence of two str, optional
        Curve labels; default ``("r -> e", "wd -> e")``.
    title : str or False, optional
        Figure title; default a description of the loop.
    **kwargs
        Passed to ``control.singular_values_plot``.

    Returns
    -------
    control.ControlPlot
        ``lines[0]``: ``sigma(r -> e)``; ``lines[1]``: ``sigma(wd -> e)``.
    """
    _check("response", response, LoopResponse)
    if (
        isinstance(harmonics, bool)
        or not isinstance(harmonics, (int, np.integer))
        or (harmonics < 0)
    ):
        raise InputError(
            f"harmonics must be a non-negative integer; got {harmonics!r}", argument="harmonics"
        )
    resp = control.singular_values_response([response.r_to_e, response.wd_to_e])
    curves = labels_for(label, ["r -> e", "wd -> e"])
    cplt = control.singular_values_plot(resp, ax=_axes(1, ax), label=curves, title=False, **kwargs)
    a = cplt.axes[0, 0]
    w0 = 2 * np.pi / response.period
    for h in range(1, harmonics + 1):
        a.axvline(h * w0, color="0.7", linestyle=":", linewidth=0.8)
    mode = "with EID" if response.with_eid else "without EID"
    return finish(
        cplt.axes,
        cplt.lines,
        title,
        f"Closed loop, exact delay ({response.tracking} tracking, {mode})",
    )


def plot_harmonic_tracking(
    *tables: HarmonicTracking, labels=None, ax=None, title=None, **kwargs
) -> control.ControlPlot:
    """Bar chart of ``|S_re,ii|`` per channel and ``||S_wde||`` at each harmonic.

    Parameters
    ----------
    *tables : HarmonicTracking
        One or more (e.g. with and without EID) on the same harmonics.
    labels : sequence of str, optional
        One per table; default "with EID" / "without EID".
    ax : array of two matplotlib Axes, optional
        Axes to draw on; default a new pyplot figure.
    title : str or False, optional
        Figure title; default with the fundamental frequency.
    **kwargs
        Bar properties (e.g. ``alpha``).

    Returns
    -------
    control.ControlPlot
        ``axes[0, 0]``: tracking error per channel (log scale); ``axes[0, 1]``:
        disturbance gain. Bars are grouped by harmonic, in the order table,
        channel; ``lines[0, j]`` holds the bar containers of axes ``j``.
    """
    if not tables:
        raise InputError("give at least one HarmonicTracking", argument="tables")
    for t in tables:
        _check("tables", t, HarmonicTracking)
    first = tables[0]
    if any(
        not np.array_equal(t.harmonics, first.harmonics)
        or not np.allclose(t.omega, first.omega, rtol=1e-12, atol=0.0)
        or t.S_re.shape != first.S_re.shape
        for t in tables
    ):
        raise InputError(
            "all tables must cover the same harmonics of the same period, for as many channels",
            argument="tables",
        )
    if labels is None:
        labels = ["with EID" if t.with_eid else "without EID" for t in tables]
    else:
        labels = labels_for(labels, [""] * len(tables), "labels")  # a string is one label
    h = tables[0].harmonics
    k = tables[0].S_re.shape[1]
    axes = new_axes(1, 2, ax=ax, figsize=(10, 4), sharex=False)
    ax_e, ax_d = axes[0]
    bars: list[list] = [[], []]
    groups = len(tables) * k
    width = 0.8 / groups
    for ti, (t, lab) in enumerate(zip(tables, labels, strict=True)):
        for c in range(k):
            offset = (ti * k + c - (groups - 1) / 2) * width
            bars[0].append(
                ax_e.bar(h + offset, t.channel_error[:, c], width, label=f"{lab}, e[{c}]", **kwargs)
            )
        bars[1].append(
            ax_d.bar(
                h + (ti - (len(tables) - 1) / 2) * 0.8 / len(tables),
                t.disturbance_norm,
                0.8 / len(tables),
                label=lab,
                **kwargs,
            )
        )
    for ax, name in ((ax_e, "|S_re,ii(j h w0)|"), (ax_d, "||S_wd->e(j h w0)||")):
        ax.set_yscale("log")
        ax.set_xticks(h)
        ax.set_xlabel("harmonic h")
        ax.set_ylabel(name)
        ax.legend(fontsize="small")
    lines = np.empty((1, 2), dtype=object)
    lines[0, 0], lines[0, 1] = bars
    return finish(
        axes,
        lines,
        title,
        f"Tracking and disturbance rejection at the harmonics of "
        f"w0 = {tables[0].omega[0] / h[0]:.4g} rad/s",
    )

"""Frequency-domain plots: Bode of ``Mrc``, ``Fe`` and the internal model; cutoff trade-off.

Every plot returns a python-control ``ControlPlot`` (``.figure``, ``.axes``,
``.lines``), draws on a new pyplot figure (shown inline in Jupyter) or on the
axes given as ``ax=``, and takes ``label=``, ``title=`` (``False`` for none) and
matplotlib line keywords. Decoupled blocks (diagonal responses) are drawn as
overlaid per-channel curves in one magnitude/phase pair; coupled ones as
python-control's MIMO grid.
"""

from __future__ import annotations

import warnings

import control
import numpy as np

from ..eid import EIDFilter
from ..errors import PadeRangeWarning
from ..frequency import CutoffTradeoff
from ..mrc import DEFAULT_PADE_ORDER, MRC, PADE_TOL, as_omega, pade_validity
from ._figure import check_type, finish, labels_for, line_array, new_axes

__all__ = ["plot_cutoff_tradeoff", "plot_eid_filter", "plot_internal_model", "plot_lowpass"]


def plot_lowpass(
    mrc: MRC, omega=None, *, tol: float = 0.05, ax=None, label=None, title=None, **kwargs
) -> control.ControlPlot:
    """Bode plot of ``Mrc(s) = wm (sI + wm)^{-1}`` with each channel's band marked.

    Parameters
    ----------
    mrc : MRC
    omega : array_like, optional
        Frequencies (rad/s); default 500 log-spaced points two decades around the cutoffs.
    tol : float
        Tolerance of the band ``|Mrc| >= 1 - tol`` (:meth:`MRC.bandwidth`), drawn
        as dotted vertical lines (diagonal ``wm`` only).
    ax : array of matplotlib Axes, optional
        Axes to draw on (2 x 1 for diagonal ``wm``, ``2k x k`` otherwise).
    label : str or sequence of str, optional
        Curve labels, one per channel.
    title : str or False, optional
        Figure title; default a description of the block.
    **kwargs
        Passed to ``control.bode_plot`` (line properties).

    Returns
    -------
    control.ControlPlot
        ``lines[0, 0][i]`` is the magnitude of channel ``i``, ``lines[1, 0][i]`` its
        phase (deg) when ``wm`` is diagonal; a ``2k x k`` grid otherwise.
    """
    check_type("mrc", mrc, MRC)
    w = _default_omega(mrc, omega)
    data = mrc.lowpass_response(w)
    labels = [f"Mrc[{i}], wm = {mrc.wm[i, i]:.4g}" for i in range(mrc.channels)]
    cplt = _bode(data, w, "Mrc", labels, mrc.lowpass(), ax, label, kwargs)
    if mrc.is_diagonal:
        for line, bw in zip(cplt.lines[0, 0], mrc.bandwidth(tol), strict=True):
            for a in cplt.axes[:, 0]:
                a.axvline(bw, color=line.get_color(), linestyle=":", linewidth=1)
    band = f" (dotted: |Mrc| >= {1 - tol:g})" if mrc.is_diagonal else ""
    return finish(cplt.axes, cplt.lines, title, f"Mrc(s) = wm (sI + wm)^-1{band}")


def plot_eid_filter(
    eid: EIDFilter, omega=None, *, ax=None, label=None, title=None, **kwargs
) -> control.ControlPlot:
    """Bode plot of the EID filter ``Fe(s) = Ce (sI - Ae)^{-1} Be``.

    Parameters
    ----------
    eid : EIDFilter
    omega : array_like, optional
        Frequencies (rad/s); default 500 points two decades around ``|eig(Ae)|``.
    ax : array of matplotlib Axes, optional
        Axes to draw on (2 x 1 for a diagonal ``Fe``, ``2m x m`` otherwise).
    label : str or sequence of str, optional
        Curve labels, one per channel.
    title : str or False, optional
        Figure title; default "EID filter Fe(s)".
    **kwargs
        Passed to ``control.bode_plot`` (line properties).

    Returns
    -------
    control.ControlPlot
        Per-channel overlay when ``Fe`` is diagonal, MIMO grid otherwise.
    """
    check_type("eid", eid, EIDFilter)
    if omega is None:
        poles = np.abs(np.linalg.eigvals(eid.Ae))
        w = np.geomspace(poles.min() / 100.0, poles.max() * 100.0, 500)
    else:
        w = as_omega(omega)
    sys = eid.system()
    data = control.frequency_response(sys, w).frdata
    labels = [f"Fe[{i}]" for i in range(eid.m)]
    cplt = _bode(data, w, "Fe", labels, sys, ax, label, kwargs)
    return finish(cplt.axes, cplt.lines, title, "EID filter Fe(s)")


def plot_internal_model(
    mrc: MRC,
    omega=None,
    *,
    order: int | None = DEFAULT_PADE_ORDER,
    tol: float = PADE_TOL,
    ax=None,
    title=None,
    **kwargs,
) -> control.ControlPlot:
    """Bode plot of the internal model ``1/(1 - Mrc e^{-sP})``: exact, and Padé overlaid.

    One curve per channel (the diagonal entries ``(i, i)`` for a non-diagonal
    ``wm``): the exact response solid, the Padé one dashed in the same colour,
    and the Padé validity frequency (:func:`~eidmrc_toolbox.mrc.pade_validity`)
    as a black dash-dotted vertical line. The Padé curve is drawn even where it
    is invalid (that is the point of the plot), so no ``PadeRangeWarning`` is
    raised here.

    Parameters
    ----------
    mrc : MRC
    omega : array_like, optional
        Frequencies (rad/s); default :meth:`MRC.frequency_grid` (includes the harmonics).
    order : int or None
        Padé order; ``None`` draws the exact model only.
    tol : float
        Padé tolerance for the validity marker.
    ax : array of matplotlib Axes, optional
        2 x 1 axes (magnitude, phase) to draw on.
    title : str or False, optional
        Figure title; default a description of the model.
    **kwargs
        Passed to ``control.bode_plot`` (line properties).

    Returns
    -------
    control.ControlPlot
        ``lines[0, 0]`` holds, per channel, the exact then (if drawn) the Padé magnitude.
    """
    check_type("mrc", mrc, MRC)
    w = mrc.frequency_grid() if omega is None else as_omega(omega)
    exact = mrc.internal_model("exact", w).frdata
    systems, labels = [], []
    pade = None
    if order is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PadeRangeWarning)
            pade = mrc.internal_model("pade", order=order, tol=tol)(1j * w)
    for i in range(mrc.channels):
        systems.append(_siso(exact[i, i], w, f"exact[{i}]"))
        labels.append(f"exact, channel {i}")
        if pade is not None:
            systems.append(_siso(pade[i, i], w, f"pade[{i}]"))
            labels.append(f"Padé {order}, channel {i}")
    axes = new_axes(2, 1, ax=ax, figsize=(6.4, 4.8), constrained=False)
    cplt = control.bode_plot(systems, label=labels, title=False, ax=axes, **kwargs)
    if pade is not None and order is not None:
        _style_pairs(cplt)
        valid = pade_validity(order, mrc.period, tol)
        for a in cplt.axes[:, 0]:
            a.axvline(valid, color="k", linestyle="-.", linewidth=1)
        cplt.axes[0, 0].annotate(
            f"Padé {order} valid to {valid:.3g} rad/s",
            xy=(valid, 0.95),
            xycoords=("data", "axes fraction"),
            ha="left",
            va="top",
            fontsize=8,
        )
    return finish(
        cplt.axes,
        cplt.lines,
        title,
        f"Internal model 1/(1 - Mrc(s) e^(-sP)), P = {mrc.period:g} s",
    )


def plot_cutoff_tradeoff(
    table: CutoffTradeoff, *, ax=None, label=None, title=None, **kwargs
) -> control.ControlPlot:
    """Harmonic attenuation and phase lag versus harmonic number, one curve per cutoff.

    Parameters
    ----------
    table : CutoffTradeoff
        From :func:`~eidmrc_toolbox.frequency.cutoff_tradeoff`.
    ax : array of two matplotlib Axes, optional
        Axes to draw on; default a new figure.
    label : sequence of str, optional
        Curve labels, one per cutoff.
    title : str or False, optional
        Figure title; default a description of the trade-off.
    **kwargs
        Line properties.

    Returns
    -------
    control.ControlPlot
        ``axes[0, 0]``: ``|1 - Mrc(j h w0)|`` (log scale); ``axes[0, 1]``: phase
        lag (deg). Legend entries give each cutoff's band ``w_c`` and delay
        phase ``w_c P``.
    """
    check_type("table", table, CutoffTradeoff)
    axes = new_axes(1, 2, ax=ax, figsize=(10, 4), sharex=False)
    ax_att, ax_lag = axes[0]
    default = [
        f"wm = {c:.4g} (w_c = {bw:.3g} rad/s, w_c P = {ph:.3g} rad)"
        for c, bw, ph in zip(table.cutoffs, table.bandwidth, table.delay_phase_in_band, strict=True)
    ]
    for curve, att, lag in zip(
        labels_for(label, default), table.attenuation, table.phase_lag, strict=True
    ):
        style = {"marker": "o", **kwargs}
        ax_att.semilogy(table.harmonics, att, label=curve, **style)
        ax_lag.plot(table.harmonics, np.degrees(lag), label=curve, **style)
    ax_att.set(
        xlabel="harmonic number h",
        ylabel="|1 - Mrc(j h w0)|",
        title="Distance from a pure period-P generator",
    )
    ax_lag.set(xlabel="harmonic number h", ylabel="phase lag of Mrc [deg]", title="Phase lag")
    for ax in (ax_att, ax_lag):
        ax.set_xticks(table.harmonics)
        ax.grid(True, which="both", alpha=0.3)
    ax_att.legend(fontsize=7)
    default_title = (
        f"MRC cutoff trade-off, P = {table.period:g} s: precision vs band |Mrc| >= "
        f"{1 - table.tol:g}"
    )
    return finish(axes, line_array(axes), title, default_title)


# helpers ------------------------------------------------------------------------------
def _bode(
    data: np.ndarray, w: np.ndarray, name: str, labels, sys, ax, label, kwargs
) -> control.ControlPlot:
    # Diagonal responses: overlay the k SISO channels; coupled: the full MIMO grid.
    k = data.shape[0]
    off = data[~np.eye(k, dtype=bool)]
    if data.shape[0] == data.shape[1] and np.all(off == 0):
        systems = [_siso(data[i, i], w, f"{name}[{i}]") for i in range(k)]
        axes = _bode_axes(2, 1, ax)
        curves = labels_for(label, labels)
        return control.bode_plot(systems, label=curves, title=False, ax=axes, **kwargs)
    frd = control.frd(data, w, inputs=sys.input_labels, outputs=sys.output_labels, name=name)
    (curve,) = labels_for(label, [name])
    return control.bode_plot(frd, label=curve, title=False, ax=_bode_axes(2 * k, k, ax), **kwargs)


def _bode_axes(rows: int, cols: int, ax) -> np.ndarray:
    size = (6.4 + 2.0 * (cols - 1), 4.8 + 1.6 * (rows - 2))
    return new_axes(rows, cols, ax=ax, figsize=size, constrained=False)


def _siso(values: np.ndarray, w: np.ndarray, name: str) -> control.FrequencyResponseData:
    return control.frd(values[None, None, :], w, name=name)


def _style_pairs(cplt: control.ControlPlot) -> None:
    # Lines come in (exact, Padé) pairs per channel: same colour, Padé dashed.
    for row in range(cplt.lines.shape[0]):
        lines = cplt.lines[row, 0]
        for exact, pade in zip(lines[0::2], lines[1::2], strict=True):
            pade.set_color(exact.get_color())
            pade.set_linestyle("--")
    cplt.axes[0, 0].legend(fontsize=7)


def _default_omega(mrc: MRC, omega) -> np.ndarray:
    if omega is not None:
        return as_omega(omega)
    cut = np.abs(np.linalg.eigvals(mrc.wm))
    return np.geomspace(cut.min() / 100.0, cut.max() * 100.0, 500)

"""Figure, axes, title and return-value helpers shared by every plot function.

Figures are created through pyplot (as python-control's plots are), so that
Jupyter's inline backend shows them; callers that only save files close them
with ``matplotlib.pyplot.close(cplt.figure)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from ..errors import InputError

__all__ = ["check_type", "finish", "labels_for", "new_axes"]


def new_axes(
    rows: int,
    cols: int = 1,
    *,
    ax=None,
    figsize: tuple[float, float] | None = None,
    sharex: bool = True,
    constrained: bool = True,
) -> np.ndarray:
    """A ``rows x cols`` array of Axes: the caller's ``ax`` (checked) or a new pyplot figure."""
    if ax is None:
        fig = plt.figure(figsize=figsize, layout="constrained" if constrained else None)
        return fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    axes = np.asarray(ax, dtype=object)
    if axes.size != rows * cols or not all(isinstance(a, Axes) for a in axes.flat):
        raise InputError(
            f"ax must be {rows * cols} matplotlib Axes (a {rows} x {cols} array) for this "
            f"plot; got {ax!r}",
            argument="ax",
        )
    return axes.reshape(rows, cols)


def labels_for(label, default: Sequence[str], argument: str = "label") -> list[str]:
    """``label`` (a string or one string per curve) or the default curve labels."""
    if label is None:
        return list(default)
    given = [label] if isinstance(label, str) else list(label)
    if len(given) != len(default) or not all(isinstance(g, str) for g in given):
        raise InputError(
            f"{argument} must be a string or {len(default)} strings (one per curve); got {label!r}",
            argument=argument,
        )
    return given


def finish(
    axes: np.ndarray, lines: np.ndarray, title, default_title: str | None
) -> control.ControlPlot:
    """Set the figure title (``title=False`` none, ``None`` the default) and wrap the result."""
    fig = axes.flat[0].figure
    text = default_title if title is None else title
    if text is not False and text is not None:
        if not isinstance(text, str):
            raise InputError(f"title must be a string or False; got {title!r}", argument="title")
        fig.suptitle(text)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    legends = np.array([[a.get_legend() for a in row] for row in axes], dtype=object)
    return control.ControlPlot(lines, axes, fig, legend=legends)


def line_array(axes: np.ndarray) -> np.ndarray:
    """An object array shaped like ``axes`` holding each axes' list of lines."""
    out = np.empty(axes.shape, dtype=object)
    for idx, a in np.ndenumerate(axes):
        out[idx] = list(a.get_lines())
    return out


def check_type(name: str, value, cls) -> None:
    """Raise :class:`InputError` naming ``name`` unless ``value`` is a ``cls``."""
    if not isinstance(value, cls):
        raise InputError(
            f"{name} must be a {cls.__name__}; got {type(value).__name__}", argument=name
        )

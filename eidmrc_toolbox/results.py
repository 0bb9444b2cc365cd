"""Recorded simulation results: arrays shaped (time, path, channel) and their summaries."""

from __future__ import annotations

import html
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from .errors import InputError

if TYPE_CHECKING:
    import control

    from .plant import StochasticPlant

__all__ = ["RunInfo", "SimulationResult", "TimeSeriesResult", "loop_signal_names"]


def loop_signal_names(
    plant: StochasticPlant, tracking: str
) -> tuple[dict[str, tuple[str, ...]], dict[str, str]]:
    """Channel names of the recorded EID-MRC signals, and their units, from the plant's names.

    ``x`` and ``u`` are the plant's states and inputs; ``x_hat`` adds ``_hat``;
    ``e`` and ``r`` are ``e_`` / ``r_`` plus the tracked signal (a state for
    ``tracking="state"``, an output otherwise); ``w_hat``, ``ye``, ``d_eq`` are
    per input channel; ``wd`` the disturbances. Each keeps its signal's unit.

    Parameters
    ----------
    plant : StochasticPlant
    tracking : {"state", "output"}

    Returns
    -------
    names : dict of str to tuple of str
    units : dict of str to str
        Unit per channel name (channels without a unit are left out).
    """
    tracked = plant.states if tracking == "state" else plant.outputs
    derived = {
        "x": ("", plant.states, ""),
        "x_hat": ("", plant.states, "_hat"),
        "e": ("e_", tracked, ""),
        "r": ("r_", tracked, ""),
        "u": ("", plant.inputs, ""),
        "w_hat": ("w_hat_", plant.inputs, ""),
        "ye": ("ye_", plant.inputs, ""),
        "d_eq": ("d_eq_", plant.inputs, ""),
        "wd": ("", plant.disturbances, ""),
    }
    plant_units = plant.units or {}
    names: dict[str, tuple[str, ...]] = {}
    units: dict[str, str] = {}
    for signal, (pre, base, post) in derived.items():
        names[signal] = tuple(f"{pre}{b}{post}" for b in base)
        units.update({f"{pre}{b}{post}": plant_units[b] for b in base if b in plant_units})
    return names, units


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
    names: Mapping[str, tuple[str, ...]] | None
    units: Mapping[str, str] | None

    def __post_init__(self):
        # results are immutable like the specifications: freeze the arrays too
        for name in ("t", *self.fields):
            getattr(self, name).setflags(write=False)

    def channel_names(self, name: str) -> list[str]:
        """Names of the channels of signal ``name`` (``e[0]``, ... when unnamed)."""
        dim = self.signal(name).shape[2]
        given = (self.names or {}).get(name)
        if given is not None and len(given) == dim:
            return list(given)
        return [f"{name}[{i}]" for i in range(dim)]

    def channel_label(self, name: str, i: int) -> str:
        """Axis label of channel ``i`` of signal ``name``, with its unit: ``"alpha [deg]"``."""
        channel = self.channel_names(name)[i]
        unit = (self.units or {}).get(channel)
        return f"{channel} [{unit}]" if unit else channel

    def to_time_response(self, path: int = 0, signals=None) -> control.TimeResponseData:
        """One path as a ``control.TimeResponseData`` that ``control.time_response_plot`` draws.

        Parameters
        ----------
        path : int
            Which Monte Carlo path.
        signals : sequence of str, optional
            Recorded signals to put in the outputs (default: the states ``x``, the
            error ``e`` and the control ``u`` when recorded). Inputs are the
            reference ``r`` and the disturbance ``wd`` when recorded.

        Returns
        -------
        control.TimeResponseData
            ``time`` is :attr:`t`; ``outputs`` (rows named by
            :meth:`channel_names`), ``inputs`` likewise, ``states`` the plant state.

        Raises
        ------
        InputError
            ``path`` is not a path index or ``signals`` names an unrecorded signal.
        """
        import control

        p = _path_index(path, self.n_paths)
        chosen = [s for s in ("x", "e", "u") if s in self.fields] if signals is None else signals
        if isinstance(chosen, str) or not chosen or any(s not in self.fields for s in chosen):
            raise InputError(
                f"signals must be a non-empty sequence of {self.fields}; got {signals!r}",
                argument="signals",
            )
        drives = [s for s in ("r", "wd") if s in self.fields]

        def stack(names):
            return np.vstack([self.signal(s)[:, p, :].T for s in names])

        def labels(names):
            return [c for s in names for c in self.channel_names(s)]

        return control.TimeResponseData(
            self.t,
            stack(chosen),
            stack(["x"]),
            stack(drives),
            output_labels=labels(chosen),
            state_labels=labels(["x"]),
            input_labels=labels(drives),
            title=f"{type(self).__name__}, path {p}",
            plot_inputs=False,
        )

    # readable summaries -----------------------------------------------------
    def _overview(self) -> list[tuple[str, str]]:
        rows = [
            ("paths", str(self.n_paths)),
            ("time", f"{self.t[0]:g} .. {self.t[-1]:g} s, {self.t.size} samples"),
        ]
        for key in ("dt", "method", "noise", "eid", "tracking"):
            if hasattr(self, key):
                rows.append((key, f"{getattr(self, key)}"))
        return rows

    def _channel_rows(self) -> list[tuple[str, str, str, str]]:
        rows: list[tuple[str, str, str, str]] = []
        for name in ("e", "u"):
            if name not in self.fields:
                continue
            rms = self.rms(stop_window(self.t), name).mean(axis=0)
            peak = self.peak(stop_window(self.t), name).max(axis=0)
            for i in range(rms.size):
                rows.append((name, self.channel_label(name, i), f"{rms[i]:.4g}", f"{peak[i]:.4g}"))
        return rows

    def summary(self) -> str:
        """A printable table: run metadata, then RMS (mean over paths) and peak of ``e`` and ``u``.

        Returns
        -------
        str
        """
        head = [f"{type(self).__name__}"] + [f"  {k:<9} {v}" for k, v in self._overview()]
        rows = self._channel_rows()
        width = max([len(r[1]) for r in rows] + [7])
        head.append(f"  {'channel':<{width}}  {'rms':>10}  {'peak':>10}")
        head += [f"  {c:<{width}}  {r:>10}  {p:>10}" for _, c, r, p in rows]
        return "\n".join(head)

    def __repr__(self) -> str:
        shapes = ", ".join(f"{n}{self.signal(n).shape[1:]}" for n in self.fields[:4])
        meta = ", ".join(f"{k}={v}" for k, v in self._overview())
        return f"<{type(self).__name__} {meta}; (path, dim): {shapes}, ...>"

    def _repr_html_(self) -> str:
        meta = "".join(
            f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
            for k, v in self._overview()
        )
        chans = "".join(
            f"<tr><td>{html.escape(c)}</td><td>{r}</td><td>{p}</td></tr>"
            for _, c, r, p in self._channel_rows()
        )
        return (
            f"<b>{type(self).__name__}</b><table>{meta}</table>"
            f"<table><tr><th>channel</th><th>RMS (mean over paths)</th><th>peak</th></tr>"
            f"{chans}</table>"
        )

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


def stop_window(t: np.ndarray) -> tuple[float, float]:
    """The window ``[t[0], inf)`` holding every recorded sample."""
    return (float(t[0]), np.inf)


def _path_index(path, n_paths: int) -> int:
    if isinstance(path, bool) or not isinstance(path, (int, np.integer)) or not 0 <= path < n_paths:
        raise InputError(
            f"path must be an integer in [0, {n_paths}); got {path!r}", argument="path"
        )
    return int(path)


@dataclass(frozen=True, eq=False, kw_only=True)
class RunInfo:
    """How a recorded run was made (shared by the EID-MRC and SDO results).

    Attributes
    ----------
    names : dict of str to tuple of str, optional
        Channel names per recorded signal (from the plant's signal names,
        :func:`loop_signal_names`); ``None`` gives indexed names ``e[0]``, ...
    units : dict of str to str, optional
        Unit per channel name; ``None`` for none.
    dt : float
        Integration step (s).
    method : str
        Integration method (:mod:`eidmrc_toolbox.integrators`).
    record_every : int
        Every ``record_every``-th step is recorded.
    n_steps : int
        Number of integration steps.
    seed_entropy : int or sequence of int
        With ``spawn_key``, ``SeedSequence(seed_entropy, spawn_key=spawn_key)``
        reproduces the run.
    spawn_key : tuple of int
        Spawn key of the run's root seed.
    noise : bool
        Whether the diffusion ``AS x dw`` was simulated.
    """

    names: Mapping[str, tuple[str, ...]] | None = field(default=None, repr=False)
    units: Mapping[str, str] | None = field(default=None, repr=False)
    dt: float
    method: str
    record_every: int
    n_steps: int
    seed_entropy: object
    spawn_key: tuple
    noise: bool


@dataclass(frozen=True, eq=False, repr=False)
class SimulationResult(TimeSeriesResult, RunInfo):
    """Recorded EID-MRC loop; arrays are (time, path, channel).

    The recorded arrays are read-only; ``r``, ``wd`` and ``d_eq`` are the
    same for every path (broadcast views).

    Attributes
    ----------
    t : ndarray (T,)
        Recorded times ``j dt``, ``j = 0, record_every, ...``.
    x : ndarray (T, paths, n)
        Plant state.
    x_hat : ndarray (T, paths, n)
        Observer state ``xo``, eq. (7).
    xe : ndarray (T, paths, ne)
        EID filter state, eq. (10).
    xm : ndarray (T, paths, k)
        MRC output ``xm = e + v``.
    u : ndarray (T, paths, m)
        Control, eq. (11); ``u = ue`` when ``eid=False``.
    w_hat : ndarray (T, paths, m)
        EID estimate, eq. (9).
    ye : ndarray (T, paths, m)
        Filtered estimate ``Ce xe``; not fed back when ``eid=False``.
    e : ndarray (T, paths, k)
        Tracking error ``r - T x``.
    r : ndarray (T, paths, k)
        Reference.
    wd : ndarray (T, paths, p)
        Disturbance.
    d_eq : ndarray (T, paths, m)
        ``B1+ B2 wd``, the part of the equivalent input disturbance due to
        ``wd`` (what ``w_hat`` estimates, apart from ``Hf`` and noise).
    eid : bool
        Whether the EID estimate was fed back.
    tracking : {"state", "output"}
        Tracked signal, ``e = r - x`` or ``e = r - y``.
    names : dict of str to tuple of str, optional
        Channel names per recorded signal (from the plant's signal names,
        :func:`loop_signal_names`); ``None`` gives indexed names ``e[0]``, ...
    units : dict of str to str, optional
        Unit per channel name; ``None`` for none.
    dt : float
        Integration step (s).
    method : str
        Integration method (:mod:`eidmrc_toolbox.integrators`).
    record_every : int
        Every ``record_every``-th step is recorded.
    n_steps : int
        Number of integration steps.
    seed_entropy : int or sequence of int
        With ``spawn_key``, ``SeedSequence(seed_entropy, spawn_key=spawn_key)``
        reproduces the run.
    spawn_key : tuple of int
        Spawn key of the run's root seed.
    noise : bool
        Whether the diffusion ``AS x dw`` was simulated.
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

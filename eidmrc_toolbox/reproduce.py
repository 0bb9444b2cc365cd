"""Reproduce the paper's F-18 results (Figs. 2-7) and a JSON summary.

``reproduce_f18(out_dir)`` designs the gains with :func:`design_eid_mrc` (and/or
uses the paper's), simulates the loop with and without EID and the SDO
baseline on the same Wiener paths, writes the figures as PNG and returns (and
writes) a summary: RMS and peak tracking errors per window, estimation errors
of EID and SDO, and the stability figures of each gain set. Each thing is
computed once: a designed gain set's margins come from its verification.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np

from .closed_loop import closed_loop
from .errors import InputError
from .examples import f18
from .gains import Gains
from .loop_response import loop_shape
from .plots.time import (
    plot_control,
    plot_disturbance_estimates,
    plot_estimate_comparison,
    plot_tracking,
    plot_tracking_error,
)
from .results import TimeSeriesResult
from .sdo import simulate_sdo
from .simulate import simulate
from .spectrum import delay_independent_check, delay_spectrum

__all__ = ["GAIN_SETS", "WINDOWS", "reproduce_f18", "window_summary"]

#: Windows of the summary: before the disturbance, late in it, after it.
WINDOWS = ((10.0, 15.0), (35.0, 45.0), (55.0, 60.0))
GAIN_SETS = ("all", "both", "paper", "design", "margin")
# which gain sets each choice of ``gains`` runs
_SELECTED = {
    "all": ("paper", "design", "margin"),
    "both": ("paper", "design"),
    "paper": ("paper",),
    "design": ("design",),
    "margin": ("margin",),
}
#: The PNG files of each gain set's folder and their titles (the paper's Figs. 2-7).
FIGURES = {
    "fig2_tracking_r1.png": "Fig. 2: tracking of r1 (angle of attack)",
    "fig3_tracking_r2.png": "Fig. 3: tracking of r2 (pitch rate)",
    "fig4_disturbance_estimates.png": "Fig. 4: disturbances and EID estimates",
    "fig5_tracking_error.png": "Fig. 5: tracking error",
    "fig6_control.png": "Fig. 6: control signals",
    "fig7_eid_vs_sdo.png": "Fig. 7: EID vs SDO disturbance estimates",
}
#: The estimation-error window: while the ramp disturbances act (15 < t <= 45).
ESTIMATION_WINDOW = (16.0, 45.0)


def window_summary(result: TimeSeriesResult, windows, name: str = "e") -> list[dict[str, Any]]:
    """RMS and peak of ``name`` per window and channel (path-averaged RMS, worst-path peak).

    Windows that start at or after the final recorded time are skipped. A
    window that ends at or after the final recorded time is closed there (it
    includes the last sample); the others are ``[start, stop)``.

    Parameters
    ----------
    result : TimeSeriesResult
        A recorded simulation (any number of paths).
    windows : iterable of (float, float)
        ``(start, stop)`` time windows in seconds.
    name : str
        The recorded signal to summarise, e.g. ``"e"`` or ``"u"``.

    Returns
    -------
    list of dict
        One dict per window kept: ``"window"`` ``[start, min(stop, t_end)]``,
        ``"rms"`` the RMS over time and paths per channel, ``"peak"`` the
        largest ``|.|`` over time and paths per channel (lists of float).

    Raises
    ------
    InputError
        Unknown ``name``, a window with ``start >= stop``, or a window before
        the final time that contains no recorded sample.
    """
    rows = []
    t_end = float(result.t[-1])
    for a, b in windows:
        if a >= t_end:
            continue
        stop = np.inf if b >= t_end else b
        rms = np.sqrt(np.mean(result.rms((a, stop), name) ** 2, axis=0))
        peak = result.peak((a, stop), name).max(axis=0)
        rows.append({"window": [a, min(b, t_end)], "rms": rms.tolist(), "peak": peak.tolist()})
    return rows


def _estimation_error(result, estimate: str, window, B1=None) -> list[float]:
    """RMS of ``estimate - d_eq`` per input channel, or of ``B1 (estimate - d_eq)`` per state.

    An *equivalent* input disturbance need only have the disturbance's effect on
    the state: with an ill-conditioned ``B1`` two very different input signals can
    have nearly the same ``B1 w``, so the state-effect error is the fair measure.
    """
    mask = result.window_mask(window)
    err = result.signal(estimate)[mask] - result.d_eq[mask]
    if B1 is not None:
        err = err @ np.asarray(B1).T
    return np.sqrt(np.mean(err**2, axis=(0, 1))).tolist()


def _stability(ex, gains: Gains, max_nodes: int) -> dict[str, Any]:
    # hf="linear": the loop as simulated, with Hf = 0.1 x1 in the plant's drift
    cl = closed_loop(ex.plant, ex.mrc, ex.eid, gains, tracking=ex.tracking, hf="linear")
    spec = delay_spectrum(cl, count=4, strict=False, max_nodes=max_nodes)
    di = delay_independent_check(cl)
    return {
        "spectral_abscissa": float(spec.abscissa),
        "rightmost_roots": [[float(z.real), float(z.imag)] for z in spec.roots[:4]],
        "spectrum_converged": bool(spec.converged),
        "stable_for_all_delays": bool(di.stable_for_all_delays),
        "delay_independent_peak": float(di.peak),
        "fastest_mode": float(np.min(np.linalg.eigvals(cl.A).real)),
    }


def _margins(ex, gains: Gains) -> dict[str, Any]:
    # at the plant input, exact delay, on the loop's own grid (loop_shape)
    return loop_shape(ex.plant, ex.mrc, ex.eid, gains, tracking=ex.tracking).margins()


def _design(
    ex, design_kwargs: dict[str, Any], synthesis: str = "lmi"
) -> tuple[Gains, dict[str, Any], dict[str, Any] | None]:
    """The gains, the design's digest and the margins its verification computed (or None)."""
    from .design.designer import design_eid_mrc  # the designer pulls in cvxpy: import on use

    if synthesis == "lmi":
        kwargs = {**ex.paper_parameters.as_kwargs(), **design_kwargs}
    else:  # the margin-aware synthesis has no LMI parameters
        kwargs = {"synthesis": synthesis}
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, tracking=ex.tracking, **kwargs)
    info = {"parameters": {k: v for k, v in kwargs.items() if _jsonable(v)}}
    info.update(res.summary() if hasattr(res, "summary") else {})
    # the verification's margins are input_margins(), i.e. _margins() on the same loop
    margins = None if res.verification is None else res.verification.margins
    return res.gains, info, margins


def _jsonable(v) -> bool:
    try:
        json.dumps(v)
    except TypeError:
        return False
    return True


class _PhaseClock:
    """Wall time per phase of the reproduction, summed over the gain sets."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] = self.seconds.get(phase, 0.0) + time.perf_counter() - t0


def _save(cplt, path: Path, title: str) -> None:
    fig = cplt.figure
    fig.suptitle(title)
    # the figure's constrained layout already fits labels, legends and the title:
    # bbox_inches="tight" would lay it out again (twice) for the same picture
    fig.savefig(path, dpi=110)
    plt.close(fig)  # the plots are pyplot figures (inline in notebooks)


def _figures(folder: Path, runs: dict[str, Any], with_eid, sdo) -> None:
    """The paper's Figs. 2-7 of one gain set, as the PNG files :data:`FIGURES` in ``folder``."""
    plots = {
        "fig2_tracking_r1.png": lambda: plot_tracking(runs, channels=[0]),
        "fig3_tracking_r2.png": lambda: plot_tracking(runs, channels=[1]),
        "fig4_disturbance_estimates.png": lambda: plot_disturbance_estimates(with_eid),
        "fig5_tracking_error.png": lambda: plot_tracking_error(runs),
        "fig6_control.png": lambda: plot_control(runs),
        "fig7_eid_vs_sdo.png": lambda: plot_estimate_comparison(with_eid, sdo),
    }
    for name, title in FIGURES.items():
        _save(plots[name](), folder / name, title)


class _Background:
    """Run callables in forked child processes and wait for them all at the end.

    The figures take a third of the reproduction's time, in one thread of
    matplotlib: a forked child draws them from the parent's results (inherited,
    not copied) while the parent simulates and analyses the next gain set. Where
    ``os.fork`` is missing, or this process runs other threads (a fork copies
    their locks), a callable runs at once in this process. A child that fails is
    re-run here, so its error is raised in this process; an interrupted parent
    ends its children.
    """

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self._children: list[tuple[int, Callable[[], None]]] = []

    def __enter__(self) -> _Background:
        return self

    def run(self, task: Callable[[], None]) -> None:
        if not (self.enabled and hasattr(os, "fork")) or threading.active_count() > 1:
            task()
            return
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the child: run the task, never return into the caller
            code = 1
            try:
                task()
                code = 0
            except BaseException:
                traceback.print_exc()
            finally:
                os._exit(code)
        self._children.append((pid, task))

    def wait(self) -> None:
        """Wait for every child; re-run here the task of any that failed."""
        while self._children:
            pid, task = self._children.pop(0)
            _, status = os.waitpid(pid, 0)
            if os.waitstatus_to_exitcode(status) != 0:
                task()

    def __exit__(self, exc_type, exc, tb) -> None:
        for pid, _ in self._children:  # only left on an error or interrupt
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
            with contextlib.suppress(ChildProcessError):
                os.waitpid(pid, 0)
        self._children.clear()


def reproduce_f18(
    out_dir: str | Path,
    *,
    gains: str = "all",
    quick: bool = False,
    dt: float | None = None,
    seed: int = 2019,
    design_kwargs: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
    parallel_figures: bool = True,
) -> dict[str, Any]:
    """Run the F-18 reproduction and write figures and ``summary.json`` to ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        Created if missing. Per gain set a folder (``paper/``, ``design/``, ``margin/``) with
        ``fig2_tracking_r1.png`` ... ``fig7_eid_vs_sdo.png``.
    gains : {"all", "both", "paper", "design", "margin"}
        Which gain sets to run: the paper's printed gains (``"paper"``), the
        toolbox's LMI design (``"design"``), the margin-aware Riccati design
        (``"margin"``, ``synthesis="riccati"``); ``"both"`` is paper and design,
        ``"all"`` (default) the three side by side.
    quick : bool
        A 20 s horizon with ``dt = 1e-3`` (the disturbance starts at 15 s),
        for smoke tests; the full run is 60 s.
    dt : float, optional
        Integration step (default ``1e-4``, ``1e-3`` in quick mode). The
        default exponential integrator is stable at any step.
    seed : int
        Root seed; every run (with and without EID, SDO) sees the same Wiener path.
    design_kwargs : dict, optional
        Extra keyword arguments of :func:`design_eid_mrc` for the LMI design
        (the paper's sigma, rho, gamma, eps, beta are the defaults).
    progress : callable(str), optional
        Receives one line per stage.
    parallel_figures : bool
        Draw each gain set's figures in a forked child process while this one
        goes on with the next set (default), where ``os.fork`` exists and no
        other thread runs; ``False`` draws them here, one after the other. The
        files are the same.

    Returns
    -------
    dict
        The summary that is also written to ``out_dir/summary.json``; its
        ``"wall_time_s"`` gives the seconds per phase (``design``, ``sdo``,
        ``simulations``, ``figures``, ``spectrum``, ``margins``), summed over
        the gain sets (``benchmarks/bench_reproduce.py`` reads it); with
        ``parallel_figures`` the figures' time is only what this process spent
        starting and waiting for them.

    Raises
    ------
    InputError
        Unknown ``gains`` value.
    InfeasibleDesignError, VerificationError
        When a toolbox design fails (only if ``gains`` includes ``"design"`` or
        ``"margin"``).
    """
    if gains not in GAIN_SETS:
        raise InputError(f"gains must be one of {GAIN_SETS}; got {gains!r}", argument="gains")
    say = progress or (lambda line: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_final = 20.0 if quick else 60.0
    dt = (1e-3 if quick else 1e-4) if dt is None else dt
    ex = f18(t_final=t_final)
    clock = _PhaseClock()
    common: dict[str, Any] = {"dt": dt, "seed": seed, "n_paths": 1}
    est_window, B1 = _clip(ESTIMATION_WINDOW, t_final), ex.plant.B1
    say(f"simulating the SDO baseline ({t_final:g} s, dt = {dt:g})")
    with clock("sdo"):
        sdo = simulate_sdo(ex, ex.sdo, **common)
    summary: dict[str, Any] = {
        "scenario": ex.name,
        "t_final": t_final,
        "dt": dt,
        "seed": seed,
        "windows": [list(w) for w in WINDOWS if w[0] < t_final],
        "sdo": {
            "estimation_rms": _estimation_error(sdo, "d_hat", est_window),
            "state_effect_rms": _estimation_error(sdo, "d_hat", est_window, B1),
        },
        "gain_sets": {},
    }
    syntheses = {
        "design": ("lmi", "Theorem 3.1, exact formulation"),
        "margin": ("riccati", "margin-aware Riccati synthesis"),
    }
    # The paper's set first: its figures are drawn (in the background where possible)
    # while the designs run.
    with _Background(parallel_figures) as background:
        for label in _SELECTED[gains]:
            margins: dict[str, Any] | None = None
            info: dict[str, Any]
            if label == "paper":
                g, info = ex.paper_gains, {"source": "printed in Section IV of the paper"}
            else:
                synthesis, what = syntheses[label]
                say(f"designing gains ({what})")
                t0 = time.perf_counter()
                with clock("design"):
                    g, info, margins = _design(ex, dict(design_kwargs or {}), synthesis)
                info["source"] = f"design_eid_mrc(synthesis={synthesis!r})"
                info["wall_time_s"] = time.perf_counter() - t0
            folder = out / label
            folder.mkdir(exist_ok=True)
            say(f"[{label}] simulating with and without EID")
            with clock("simulations"):
                with_eid = simulate(ex, g, eid=True, **common)
                without = simulate(ex, g, eid=False, **common)
            runs = {"With EID": with_eid, "Without EID": without}
            with clock("figures"):
                background.run(functools.partial(_figures, folder, runs, with_eid, sdo))
            say(f"[{label}] stability analysis and margins")
            with clock("spectrum"):
                stability = _stability(ex, g, max_nodes=200 if quick else 1200)
            with clock("margins"):
                margins = margins or _margins(ex, g)
            summary["gain_sets"][label] = {
                **info,
                "gains": g.as_dict(),
                "stability": stability,
                "margins": margins,
                "tracking_error": {
                    "with_eid": window_summary(with_eid, WINDOWS),
                    "without_eid": window_summary(without, WINDOWS),
                },
                "estimation_rms": {
                    "eid_ye": _estimation_error(with_eid, "ye", est_window),
                    "eid_w_hat": _estimation_error(with_eid, "w_hat", est_window),
                },
                "state_effect_rms": {
                    "eid_ye": _estimation_error(with_eid, "ye", est_window, B1),
                    "eid_w_hat": _estimation_error(with_eid, "w_hat", est_window, B1),
                },
                "figures": [f"{label}/{name}" for name in FIGURES],
            }
        with clock("figures"):
            background.wait()
    summary["wall_time_s"] = dict(clock.seconds)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary


def _clip(window, t_final):
    a, b = window
    return (a, min(b, t_final))

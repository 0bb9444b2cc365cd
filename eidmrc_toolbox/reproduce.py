"""Reproduce the paper's F-18 results (Figs. 2-7) and a JSON summary.

``reproduce_f18(out_dir)`` designs the gains with :func:`design_eid_mrc` (and/or
uses the paper's), simulates the loop with and without EID and the SDO
baseline on the same Wiener paths, writes the figures as PNG and returns (and
writes) a summary: RMS and peak tracking errors per window, estimation errors
of EID and SDO, and the stability figures of each gain set. Each thing is
computed once: a designed gain set's margins come from its verification.

The numeric path (simulations, SDO, delay spectra) needs neither python-control
nor cvxpy nor matplotlib, and this process never imports them: the designs, the
margins and the figures run in one forked helper process (:class:`_Helper`)
that imports them while this one simulates, the figures in children of the
helper, side by side.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import pickle
import select
import shutil
import signal
import struct
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .closed_loop import closed_loop
from .errors import EidMrcError, InputError
from .examples import f18
from .gains import Gains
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
    # at the plant input, exact delay, on the loop's own grid (loop_shape builds the loop
    # with python-control: imported on use)
    from .loop_response import loop_shape

    return loop_shape(ex.plant, ex.mrc, ex.eid, gains, tracking=ex.tracking).margins()


def _design(
    ex, design_kwargs: dict[str, Any], synthesis: str = "lmi"
) -> tuple[Gains, dict[str, Any], dict[str, Any] | None]:
    """The gains, the design's digest and the margins its verification computed (or None)."""
    from .design.designer import design_eid_mrc  # the designer pulls in cvxpy: import on use

    t0 = time.perf_counter()
    if synthesis == "lmi":
        kwargs = {**ex.paper_parameters.as_kwargs(), **design_kwargs}
    else:  # the margin-aware synthesis has no LMI parameters
        kwargs = {"synthesis": synthesis}
    res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, tracking=ex.tracking, **kwargs)
    info: dict[str, Any] = {"parameters": {k: v for k, v in kwargs.items() if _jsonable(v)}}
    info.update(res.summary() if hasattr(res, "summary") else {})
    info["source"] = f"design_eid_mrc(synthesis={synthesis!r})"
    info["wall_time_s"] = time.perf_counter() - t0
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

    def add(self, phase: str, seconds: float) -> None:
        self.seconds[phase] = self.seconds.get(phase, 0.0) + seconds

    @contextlib.contextmanager
    def __call__(self, phase: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.add(phase, time.perf_counter() - t0)


_DPI = 110


def _save(cplt, path: Path, title: str) -> None:
    import matplotlib.pyplot as plt

    fig = cplt.figure
    fig.suptitle(title)
    # savefig of a figure with a layout engine lays it out in an unrendered draw, then
    # draws it again; laid out here at the same dpi and detached, one draw remains (the
    # same pixels). bbox_inches="tight" would lay it out once more.
    fig.set_dpi(_DPI)
    fig.get_layout_engine().execute(fig)
    fig.set_layout_engine(None)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)  # the plots are pyplot figures (inline in notebooks)


def _figures(folder: Path, runs: dict[str, Any], with_eid, sdo, names=tuple(FIGURES)) -> None:
    """Figs. 2-7 of one gain set (``names``, of :data:`FIGURES`) as PNG files in ``folder``."""
    from .plots.time import (
        plot_control,
        plot_disturbance_estimates,
        plot_estimate_comparison,
        plot_tracking,
        plot_tracking_error,
    )

    plots = {
        "fig2_tracking_r1.png": lambda: plot_tracking(runs, channels=[0]),
        "fig3_tracking_r2.png": lambda: plot_tracking(runs, channels=[1]),
        "fig4_disturbance_estimates.png": lambda: plot_disturbance_estimates(with_eid),
        "fig5_tracking_error.png": lambda: plot_tracking_error(runs),
        "fig6_control.png": lambda: plot_control(runs),
        "fig7_eid_vs_sdo.png": lambda: plot_estimate_comparison(with_eid, sdo),
    }
    for name in names:
        _save(plots[name](), folder / name, FIGURES[name])


#: What the helper imports first (the figures' children inherit it; the designs need it too).
_HELPER_IMPORTS = ("matplotlib.pyplot", "eidmrc_toolbox.plots.time")
#: A gain set's figures in two children: the last set's do not finish on one core alone.
_FIGURE_BATCHES = (tuple(FIGURES)[:3], tuple(FIGURES)[3:])
#: The priority the ``fork`` tasks give up (``os.nice``): they fill the cores' idle time
#: and never slow down the simulations and designs that the next steps wait for.
_CHILD_NICE = 10


class _RemoteTraceback(Exception):
    """The traceback of an error raised in a child process (the ``__cause__`` raised here)."""

    def __str__(self) -> str:
        return "\n" + str(self.args[0])


_ID = struct.Struct("<i")  # a task number on a pipe: 4 bytes, written and read whole


class _Helper:
    """Run tasks in a forked helper process, their results back here; or here, in turn.

    The helper imports ``imports`` first, then forks a second server, the
    forker, and both wait for tasks. ``submit`` hands a task (a picklable
    function and its arguments) to the helper, which runs its tasks in the order
    given, or with ``fork=True`` to the forker, which runs each in a child of its
    own, forked at once and at a lower priority: several such tasks (the figures)
    run side by side, on whatever core the helper and this process leave idle,
    and inherit the imports. python-control, cvxpy and matplotlib are imported
    once, there, while this process goes on simulating.

    Tasks and results are pickled into files of a private temporary folder; the
    pipes carry only task numbers (4 bytes: no side ever blocks on a full pipe).
    ``result(n)`` waits for task ``n`` and returns its value, or raises its error
    from a :class:`_RemoteTraceback` of the child's traceback (which the child
    also prints unless it is one of the toolbox's own errors, reported as they
    are); a helper or child that dies without a result is a ``RuntimeError``
    with its exit status. Each task's seconds (where it ran) go to ``clock``.

    Where ``os.fork`` is missing, this process runs other threads (a fork copies
    their locks) or ``enabled`` is false, ``submit`` runs the task here at once.
    Leaving the ``with`` block on an error or interrupt ends the helper and its
    children (one process group) and removes the folder.
    """

    def __init__(
        self, clock: _PhaseClock, enabled: bool = True, imports: tuple[str, ...] = ()
    ) -> None:
        self.clock = clock
        self.forked = enabled and hasattr(os, "fork") and threading.active_count() == 1
        self._count = 0
        self._phases: dict[int, str] = {}
        self._values: dict[int, Any] = {}  # finished tasks' values (serial: all of them)
        self._arrived: set[int] = set()
        self._pid: int | None = None
        self._ended = ""  # how the helper ended, once reaped
        if not self.forked:
            return
        self._folder = tempfile.mkdtemp(prefix="eidmrc-reproduce-")
        run_r, run_w = os.pipe()
        fork_r, fork_w = os.pipe()
        self._done_r, done_w = os.pipe()
        self._tasks = {False: run_w, True: fork_w}  # fork -> the pipe to its server
        pid = _fork()
        if pid == 0:  # the helper: serve the tasks, never return into the caller
            code = 1
            try:
                os.setpgid(0, 0)
                for fd in (run_w, fork_w, self._done_r):
                    os.close(fd)
                _helper(self._folder, run_r, fork_r, done_w, imports)
                code = 0
            except BaseException:
                traceback.print_exc()
            finally:
                os._exit(code)
        with contextlib.suppress(OSError):  # also in the child: no race with killpg
            os.setpgid(pid, pid)
        for fd in (run_r, fork_r, done_w):
            os.close(fd)
        self._pid = pid

    def __enter__(self) -> _Helper:
        return self

    def submit(self, phase: str, fn: Callable, *args, fork: bool = False) -> int:
        """Start ``fn(*args)`` (timed as ``phase``); returns its number for :meth:`result`."""
        n, self._count = self._count, self._count + 1
        self._phases[n] = phase
        if not self.forked:
            with self.clock(phase):
                self._values[n] = fn(*args)
            return n
        with open(os.path.join(self._folder, f"{n}.task"), "wb") as f:
            pickle.dump((fn, args), f, protocol=pickle.HIGHEST_PROTOCOL)
        os.write(self._tasks[fork], _ID.pack(n))
        return n

    def result(self, n: int) -> Any:
        """The value of task ``n`` once it has finished (its error raised here)."""
        if n in self._values:
            return self._values[n]
        while n not in self._arrived:
            if select.select([self._done_r], [], [], 0.25)[0]:
                data = os.read(self._done_r, _ID.size)
                if data:
                    self._arrived.add(_ID.unpack(data)[0])
                    continue
                ended = self._reap()  # every writer gone: the helper has ended
            else:  # nothing yet: has the helper ended (its forker may be left)?
                ended = self._reap(wait=False)
            if ended is not None:
                raise RuntimeError(
                    f"the reproduction's helper process ended {ended or 'with exit status 0'} "
                    f"before task {n} had a result"
                )
        with open(os.path.join(self._folder, f"{n}.result"), "rb") as f:
            ok, value, seconds = pickle.load(f)
        self.clock.add(self._phases[n], seconds)
        if ok:
            self._values[n] = value
            return value
        error, text = value
        if error is None:
            raise RuntimeError(f"a task of the reproduction failed in a child process:\n{text}")
        raise error from _RemoteTraceback(text)

    def finish(self) -> None:
        """Wait for every task (raising the first error) and for the helper to end."""
        if not self.forked or self._pid is None:
            return
        self._close_tasks()  # no more tasks: the servers wait for their children and end
        for n in range(self._count):
            self.result(n)
        status = self._reap()
        if status:
            raise RuntimeError(f"the reproduction's helper process ended {status}")

    def _reap(self, wait: bool = True) -> str | None:
        """How the helper ended ('' for exit status 0), reaped; None while it runs (``wait=False``).

        What it leaves of its process group (the forker and its children) is ended.
        """
        if self._pid is not None:
            pid, status = os.waitpid(self._pid, 0 if wait else os.WNOHANG)
            if pid == 0:
                return None
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pid, signal.SIGTERM)
            code = os.waitstatus_to_exitcode(status)
            self._pid, self._ended = None, "" if code == 0 else f"with exit status {code}"
        return self._ended

    def _close_tasks(self) -> None:
        for fork, fd in list(self._tasks.items()):
            os.close(fd)
            del self._tasks[fork]

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self.forked:
            return
        if self._pid is not None:  # only left on an error or interrupt
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self._pid, signal.SIGTERM)
            with contextlib.suppress(ChildProcessError):
                os.waitpid(self._pid, 0)
            self._pid = None
        self._close_tasks()
        os.close(self._done_r)
        shutil.rmtree(self._folder, ignore_errors=True)


def _fork() -> int:
    sys.stdout.flush()
    sys.stderr.flush()
    return os.fork()


def _ended(pid: int) -> str:
    """Wait for a child; '' if it exited with status 0, else how it ended."""
    _, status = os.waitpid(pid, 0)
    code = os.waitstatus_to_exitcode(status)
    return "" if code == 0 else f"with exit status {code}"


def _helper(folder: str, run: int, fork: int, done: int, imports: tuple[str, ...]) -> None:
    """The helper: the imports, then the forker (a child), then its own tasks."""
    for module in imports:
        importlib.import_module(module)
    pid = _fork()
    if pid == 0:  # the forker
        code = 1
        try:
            os.close(run)
            _serve(folder, fork, done, fork=True)
            code = 0
        except BaseException:
            traceback.print_exc()
        finally:
            os._exit(code)
    os.close(fork)
    _serve(folder, run, done, fork=False)
    status = _ended(pid)
    if status:  # its tasks' results may be missing: end so that the caller stops waiting
        raise RuntimeError(f"the reproduction's forker process ended {status}")


def _serve(folder: str, tasks: int, done: int, fork: bool) -> None:
    """Run each task as it arrives, here or (``fork``) in a child; then wait for the children."""
    children: dict[int, int] = {}
    while data := os.read(tasks, _ID.size):
        (n,) = _ID.unpack(data)
        with open(os.path.join(folder, f"{n}.task"), "rb") as f:
            fn, args = pickle.load(f)
        if not fork or threading.active_count() > 1:  # a fork copies other threads' locks
            _run(folder, n, fn, args, done)
            continue
        pid = _fork()
        if pid == 0:  # one task, at a lower priority
            code = 1
            try:
                os.close(tasks)
                os.nice(_CHILD_NICE)
                _run(folder, n, fn, args, done)
                code = 0
            finally:
                os._exit(code)
        children[pid] = n
    for pid, n in children.items():
        status = _ended(pid)
        if not os.path.exists(os.path.join(folder, f"{n}.result")):  # died without one
            reason = f"the child process of task {n} ended {status}"
            _write_result(folder, n, (False, (None, reason), 0.0), done)


def _run(folder: str, n: int, fn: Callable, args: tuple, done: int) -> None:
    """Run one task and write its outcome: (True, value, seconds) or (False, (error, text), s)."""
    t0 = time.perf_counter()
    try:
        outcome = (True, fn(*args), 0.0)
    except BaseException as exc:
        text = traceback.format_exc()
        if not isinstance(exc, EidMrcError):  # an unexpected error: show where it happened
            sys.stderr.write(text)
            sys.stderr.flush()
        outcome = (False, (exc, text), 0.0)
    outcome = (*outcome[:2], time.perf_counter() - t0)
    try:
        _write_result(folder, n, outcome, done)
    except Exception:  # an error (or value) that does not pickle: its text still does
        text = traceback.format_exc() if outcome[0] else outcome[1][1]
        _write_result(folder, n, (False, (None, text), outcome[2]), done)


def _write_result(folder: str, n: int, outcome: tuple, done: int) -> None:
    path = os.path.join(folder, f"{n}.result")
    with open(path + ".part", "wb") as f:
        pickle.dump(outcome, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(path + ".part", path)  # whole before its number is announced
    os.write(done, _ID.pack(n))


def reproduce_f18(
    out_dir: str | Path,
    *,
    gains: str = "all",
    quick: bool = False,
    dt: float | None = None,
    seed: int = 2019,
    design_kwargs: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
    parallel: bool = True,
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
    parallel : bool
        Run the designs, the margins and the figures in a forked helper process
        (the figures in its children) while this one simulates (default), where
        ``os.fork`` exists and no other thread runs; ``False`` runs everything
        here, one thing after the other. The summary's numbers and the files
        are the same.

    Returns
    -------
    dict
        The summary that is also written to ``out_dir/summary.json``; its
        ``"wall_time_s"`` gives the seconds per phase (``design``, ``sdo``,
        ``simulations``, ``figures``, ``spectrum``, ``margins``), summed over
        the gain sets and measured in the process that ran the phase (in
        parallel they overlap), and ``total``, the reproduction's wall time
        (``benchmarks/bench_reproduce.py`` reads them).

    Raises
    ------
    InputError
        Unknown ``gains`` value.
    InfeasibleDesignError, VerificationError
        When a toolbox design fails (only if ``gains`` includes ``"design"`` or
        ``"margin"``).
    RuntimeError
        A helper process ended without a result (the error says how it ended).
    """
    t_start = time.perf_counter()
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
    syntheses = {
        "design": ("lmi", "Theorem 3.1, exact formulation"),
        "margin": ("riccati", "margin-aware Riccati synthesis"),
    }
    selected = _SELECTED[gains]
    with _Helper(clock, parallel, imports=_HELPER_IMPORTS) as helper:
        # first what the helper does while this process simulates: the designs (in
        # the order they are needed), then the paper gains' margins
        designs = {}
        for label in selected:
            if label != "paper":
                synthesis, what = syntheses[label]
                say(f"designing gains ({what})")
                designs[label] = helper.submit(
                    "design", _design, ex, dict(design_kwargs or {}), synthesis
                )
        margin_tasks = {}
        if "paper" in selected:
            margin_tasks["paper"] = helper.submit("margins", _margins, ex, ex.paper_gains)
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
        margins: dict[str, Any] = {}
        for label in selected:  # the paper's set first: it needs no design
            info: dict[str, Any]
            if label == "paper":
                g, info = ex.paper_gains, {"source": "printed in Section IV of the paper"}
            else:
                g, info, margins[label] = helper.result(designs[label])
            folder = out / label
            folder.mkdir(exist_ok=True)
            say(f"[{label}] simulating with and without EID")
            with clock("simulations"):
                with_eid = simulate(ex, g, eid=True, **common)
                without = simulate(ex, g, eid=False, **common)
            runs = {"With EID": with_eid, "Without EID": without}
            for names in _FIGURE_BATCHES:
                helper.submit(
                    "figures",
                    _figures,
                    folder,
                    runs,
                    with_eid,
                    sdo,
                    names,
                    fork=True,
                )
            say(f"[{label}] stability analysis and margins")
            with clock("spectrum"):
                stability = _stability(ex, g, max_nodes=200 if quick else 1200)
            if margins.get(label) is None and label not in margin_tasks:
                margin_tasks[label] = helper.submit("margins", _margins, ex, g)
            summary["gain_sets"][label] = {
                **info,
                "gains": g.as_dict(),
                "stability": stability,
                "margins": None,  # below, once the helper has them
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
        for label, n in margin_tasks.items():
            margins[label] = helper.result(n)
        for label in selected:
            summary["gain_sets"][label]["margins"] = margins[label]
        helper.finish()  # the figures are drawn
    summary["wall_time_s"] = {**clock.seconds, "total": time.perf_counter() - t_start}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary


def _clip(window, t_final):
    a, b = window
    return (a, min(b, t_final))

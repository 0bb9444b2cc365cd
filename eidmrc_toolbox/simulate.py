"""Time-domain simulation of the EID-based MRC loop (paper eqs. (1), (7)-(11)).

The loop, signal by signal (``s = 1`` with EID, ``s = 0`` without)::

    dx  = [A x + B1 u + B2 wd + Hf(t, x)] dt + AS x dw     plant (1)
    dxo = [A xo + L C (x - xo) + B1 ue] dt                  observer (7)
    ue  = Km xm + Ko xo                                     (8)
    w_hat = B1+ L C (x - xo) + ue - u                       EID estimate (9)
    dxe = [Ae xe + Be w_hat] dt,  ye = Ce xe                filter (10)
    u   = ue - s ye                                         control (11)
    xm  = e + v,  dv = [-wm v + wm xm(t - P)] dt            MRC, e = r - T x

``T = I`` (state tracking, the paper) or ``T = C`` (output tracking). The
MRC is realised without differentiating ``e``; its delay line starts empty,
``xm(s) = 0`` for ``s < 0``. Without EID the filter still runs (on ``w_hat``)
so that ``w_hat`` and ``ye`` can be displayed, but ``ye`` is not fed back.

The state ``z = [x, xo, xe, v]`` obeys a linear delay SDE driven by ``g = [r, wd]``
and the delayed ``xm``; :mod:`eidmrc_toolbox.integrators` integrates it (see
there for the methods, their order and step-size rules). A
:class:`~eidmrc_toolbox.plant.LinearStateCoupling` ``Hf`` (the F-18 case) is
folded into the linear drift exactly; other nonlinearities are explicit.
"""

from __future__ import annotations

import numpy as np

from ._validation import as_real_array
from .divergence import checked_nonlinearity
from .ensemble import (
    DEFAULT_CHUNK_SIZE,
    EnsembleStatistics,
    check_windows,
    concatenate_records,
    make_job,
    merge_statistics,
    run_chunks,
    run_options,
)
from .errors import InputError
from .gains import Gains
from .integrators import LinearDelaySDE, discretise, linear_coupling_matrix
from .results import SimulationResult, loop_signal_names
from .scenario import Scenario
from .signals import Stack, _checked_signal, evaluate

__all__ = ["eid_mrc_system", "simulate", "simulate_ensemble"]

_PATH_FIELDS = ("x", "x_hat", "xe", "xm", "u", "w_hat", "ye", "e")


def _check_scenario(scenario) -> Scenario:
    if not isinstance(scenario, Scenario):
        raise InputError(
            f"scenario must be a Scenario; got {type(scenario).__name__}", argument="scenario"
        )
    return scenario


def input_signal(scenario: Scenario) -> Stack:
    """``g(t) = [r(t), wd(t)]``, the known inputs of every simulated loop.

    A user's own :class:`~eidmrc_toolbox.signals.Signal` class has its values
    checked (shape, finiteness) at every evaluation, naming the field.
    """
    ref, dist = scenario.reference, scenario.disturbance
    assert ref is not None and dist is not None  # Scenario made them signals
    return Stack((_checked_signal("reference", ref), _checked_signal("disturbance", dist)))


def eid_mrc_system(scenario: Scenario, gains: Gains, *, eid: bool = True) -> LinearDelaySDE:
    """The EID-MRC loop of ``scenario`` as a :class:`~eidmrc_toolbox.integrators.LinearDelaySDE`.

    Parameters
    ----------
    scenario : Scenario
    gains : Gains
        ``Ko`` (m x n), ``Km`` (m x k), ``L`` (n x q).
    eid : bool
        Subtract ``ye`` from the control (the paper's loop) or not.

    Returns
    -------
    LinearDelaySDE
        State ``z = [x, xo, xe, v]``, inputs ``g = [r, wd]``, delayed output
        ``xm``, outputs ``x, x_hat, xe, xm, u, w_hat, ye, e``.

    Raises
    ------
    InputError, DimensionError
        Not a scenario / gains, or gains of the wrong shapes.
    """
    sc = _check_scenario(scenario)
    if not isinstance(gains, Gains):
        raise InputError(f"gains must be a Gains; got {type(gains).__name__}", argument="gains")
    if not isinstance(eid, (bool, np.bool_)):
        raise InputError(f"eid must be a bool; got {eid!r}", argument="eid")
    plant, T = sc.plant, sc.T
    n, m, q, p, k, ne = plant.n, plant.m, plant.q, plant.p, T.shape[0], sc.eid.order
    gains.check_dimensions(n=n, m=m, q=q, k=k)
    A, B1, B2, C, AS = plant.A, plant.B1, plant.B2, plant.C, plant.AS
    Ko, Km, L = gains.Ko, gains.Km, gains.L
    Ae, Be, Ce, wm = sc.eid.Ae, sc.eid.Be, sc.eid.Ce, sc.mrc.wm
    s = 1.0 if eid else 0.0
    EL = plant.B1_pinv @ L @ C  # w_hat = EL (x - xo) + s ye
    Hlin = linear_coupling_matrix(plant.nonlinearity, n)
    Ahf = A if Hlin is None else A + Hlin
    Z = np.zeros
    N = 2 * n + ne + k
    # the rows of ue = Km (r - T x + v) + Ko xo in terms of z and g
    ue_z = np.hstack([-Km @ T, Ko, Z((m, ne)), Km])
    ue_g = np.hstack([Km, Z((m, p))])
    u_z = ue_z - s * np.hstack([Z((m, 2 * n)), Ce, Z((m, k))])
    M = np.vstack(
        [
            np.hstack([Ahf, Z((n, n)), Z((n, ne)), Z((n, k))]) + B1 @ u_z,
            np.hstack([L @ C, A - L @ C, Z((n, ne)), Z((n, k))]) + B1 @ ue_z,
            np.hstack([Be @ EL, -Be @ EL, Ae + s * Be @ Ce, Z((ne, k))]),
            np.hstack([Z((k, 2 * n + ne)), -wm]),
        ]
    )
    Bg = np.vstack([B1 @ ue_g + np.hstack([Z((n, k)), B2]), B1 @ ue_g, Z((ne + k, k + p))])
    S = Z((N, N))
    S[:n, :n] = AS
    Bd = np.vstack([Z((2 * n + ne, k)), wm])
    Cy = np.hstack([-T, Z((k, n + ne)), np.eye(k)])
    Dy = np.hstack([np.eye(k), Z((k, p))])
    I_n = np.eye(n)
    outputs = {
        "x": (np.hstack([I_n, Z((n, N - n))]), Z((n, k + p))),
        "x_hat": (np.hstack([Z((n, n)), I_n, Z((n, ne + k))]), Z((n, k + p))),
        "xe": (np.hstack([Z((ne, 2 * n)), np.eye(ne), Z((ne, k))]), Z((ne, k + p))),
        "xm": (Cy, Dy),
        "u": (u_z, ue_g),
        "w_hat": (np.hstack([EL, -EL, s * Ce, Z((m, k))]), Z((m, k + p))),
        "ye": (np.hstack([Z((m, 2 * n)), Ce, Z((m, k))]), Z((m, k + p))),
        "e": (np.hstack([-T, Z((k, N - n))]), np.hstack([np.eye(k), Z((k, p))])),
    }
    nonlinear = plant.nonlinearity is not None and Hlin is None
    return LinearDelaySDE(
        M=M,
        S=S,
        Bg=Bg,
        inputs=input_signal(sc),
        z0=np.concatenate([sc.x0, sc.xo0, np.zeros(ne + k)]),
        outputs=outputs,
        delay=sc.mrc.period,
        Bd=Bd,
        Cy=Cy,
        Dy=Dy,
        nonlinearity=checked_nonlinearity(plant.nonlinearity) if nonlinear else None,
        Bh=np.vstack([I_n, Z((N - n, n))]) if nonlinear else None,
    )


def deterministic_signals(scenario: Scenario, t: np.ndarray, n_paths: int) -> dict:
    """``r``, ``wd`` and ``d_eq = B1+ B2 wd`` at times ``t`` as read-only (T, paths, dim) views."""
    g = evaluate(input_signal(scenario), t)
    k = scenario.T.shape[0]  # the reference has one channel per tracked signal
    r, wd = g[:, :k], g[:, k:]
    d_eq = wd @ (scenario.plant.B1_pinv @ scenario.plant.B2).T
    return {
        name: np.broadcast_to(a[:, None, :], (a.shape[0], n_paths, a.shape[1]))
        for name, a in (("r", r), ("wd", wd), ("d_eq", d_eq))
    }


def _prepare(scenario, gains, eid, t_final, opts_kwargs):
    sc = _check_scenario(scenario)
    system = eid_mrc_system(sc, gains, eid=eid)
    opts = run_options(t_final=sc.t_final if t_final is None else t_final, **opts_kwargs)
    disc = discretise(system, opts.dt, opts.method, noise=opts.noise)
    return sc, system, opts, disc


def simulate(
    scenario: Scenario,
    gains: Gains,
    *,
    eid: bool = True,
    t_final: float | None = None,
    dt: float = 1e-4,
    n_paths: int = 1,
    seed=None,
    method: str = "exponential",
    record_every: int | None = None,
    noise: bool = True,
    engine: str = "auto",
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    executor=None,
    progress=None,
) -> SimulationResult:
    """Simulate the EID-MRC loop of ``scenario`` with ``gains``; every path is kept.

    Parameters
    ----------
    scenario : Scenario
        Plant, MRC, EID filter, reference, disturbance, initial states, horizon
        and tracking mode.
    gains : Gains
        E.g. ``f18().paper_gains`` or the output of the LMI design.
    eid : bool
        ``True``: ``u = ue - ye`` (the paper); ``False``: ``u = ue``.
    t_final : float, optional
        Horizon; defaults to ``scenario.t_final``. The grid is ``j dt``,
        ``j = 0 .. ceil(t_final / dt)``.
    dt : float
        Integration step. The exponential methods have no stiffness limit but
        need ``P / dt >= 2``; ``"euler"`` refuses steps beyond its stability limit.
    n_paths : int
        Monte Carlo paths, integrated together (vectorised).
    seed : int, numpy.random.SeedSequence or None
        Root seed; path ``i`` uses ``SeedSequence(entropy, spawn_key=(i,))``.
    method : {"exponential", "exponential-euler", "euler"}
        See :mod:`eidmrc_toolbox.integrators`: the default samples the
        stochastic convolution exactly (right noise statistics at any step);
        ``"exponential-euler"`` is faster but loses the variance of stiff
        modes; ``"euler"`` is Euler-Maruyama.
    record_every : int, optional
        Keep every ``record_every``-th step (default: about 6000 samples).
    noise : bool
        ``False`` drops the diffusion ``AS x dw`` (deterministic run).
    engine : str
        Block engine (:data:`~eidmrc_toolbox.engines.ENGINES`): ``"auto"``
        (default) picks the fastest available; engines agree to rounding.
    chunk_size : int
        Paths per chunk (memory: the delay line holds ``P/dt x chunk x k`` floats).
        Results do not depend on it, up to BLAS rounding.
    executor : concurrent.futures.Executor, optional
        Runs the chunks (e.g. ``ProcessPoolExecutor``); results are identical
        to a serial run.
    progress : bool or callable, optional
        ``callable(fraction)``, or ``True`` for a bar on stderr.

    Returns
    -------
    SimulationResult

    Raises
    ------
    InputError, DimensionError
        Invalid arguments (named in the error), including an unstable
        Euler-Maruyama step.
    ConvergenceError
        The state became non-finite: the loop is unstable (check
        :func:`~eidmrc_toolbox.spectrum.delay_spectrum` of the closed loop) or
        the step is too large for an explicit nonlinearity. Checked once per
        block of steps, so a diverging run stops early instead of returning NaN.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18(t_final=1.0)
    >>> res = simulate(ex, ex.paper_gains, dt=1e-3, seed=1)
    >>> res.x.shape, float(res.t[-1])
    ((1001, 1, 2), 1.0)
    """
    sc, system, opts, disc = _prepare(
        scenario,
        gains,
        eid,
        t_final,
        dict(
            dt=dt,
            method=method,
            n_paths=n_paths,
            seed=seed,
            record_every=record_every,
            chunk_size=chunk_size,
            noise=noise,
            engine=engine,
            executor=executor,
            progress=progress,
        ),
    )
    chunks = run_chunks(make_job(system, disc, opts, record=_PATH_FIELDS), opts)
    recorded = concatenate_records(chunks, _PATH_FIELDS)
    recorded.update(deterministic_signals(sc, opts.recorded_times, opts.n_paths))
    names, units = loop_signal_names(sc.plant, sc.tracking)
    return SimulationResult(
        t=opts.recorded_times,
        names=names,
        units=units,
        **recorded,
        **opts.run_info(),
        eid=bool(eid),
        tracking=sc.tracking,
    )


def _quantile_levels(value) -> np.ndarray:
    message = f"quantile_levels must be increasing values in [0, 1]; got {value!r}"
    if value is None:
        raise InputError(message, argument="quantile_levels")
    levels = as_real_array("quantile_levels", value).reshape(-1)  # no str, bool, complex
    if (
        levels.size == 0
        or not np.all(np.isfinite(levels))
        or np.any((levels < 0) | (levels > 1))
        or np.any(np.diff(levels) <= 0)
    ):
        raise InputError(message, argument="quantile_levels")
    return levels


def simulate_ensemble(
    scenario: Scenario,
    gains: Gains,
    *,
    eid: bool = True,
    t_final: float | None = None,
    dt: float = 1e-4,
    n_paths: int = 100,
    seed=None,
    method: str = "exponential",
    record_every: int | None = None,
    noise: bool = True,
    engine: str = "auto",
    windows=(),
    fields=("x", "e", "u", "w_hat", "ye"),
    quantile_fields=("e",),
    quantile_levels=(0.05, 0.5, 0.95),
    window_fields=("e",),
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    executor=None,
    progress=None,
) -> EnsembleStatistics:
    """Monte Carlo statistics of the EID-MRC loop without keeping the paths.

    Mean and standard deviation of ``fields`` are merged chunk by chunk
    (streaming); quantiles of ``quantile_fields`` are exact over all paths at
    each recorded time (those recorded values are gathered, ``T x n_paths x dim``
    floats each, then dropped); window RMS and peak of ``window_fields`` are
    computed per path at full resolution (every step in ``[start, stop)``).
    Memory stays bounded by the chunk size and the recorded grid, not by the
    number of steps.

    Parameters
    ----------
    scenario, gains, eid, t_final, dt, n_paths, seed, method, record_every, noise, engine,
    chunk_size, executor, progress
        As for :func:`simulate`.
    windows : sequence of (start, stop)
        Half-open time windows ``[start, stop)`` for RMS / peak statistics, e.g.
        ``[(10, 15), (35, 45), (55, 60)]``. A window reaching beyond the run is
        clipped to the integration grid ``0, dt, ..., n_steps dt`` (``stop=np.inf``
        runs to the end; ``window_samples`` counts the steps used); a window
        holding no step of the grid is an error.
    fields, quantile_fields, window_fields : sequence of str
        Signals among ``x, x_hat, xe, xm, u, w_hat, ye, e``.
    quantile_levels : sequence of float in [0, 1]

    Returns
    -------
    EnsembleStatistics

    Raises
    ------
    InputError, DimensionError
        Invalid arguments (named in the error), as for :func:`simulate`, and
        windows outside the run or quantile levels outside ``[0, 1]``.
    ConvergenceError
        The loop diverged (the state became non-finite), as for :func:`simulate`.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18(t_final=0.5)
    >>> st = simulate_ensemble(ex, ex.paper_gains, dt=1e-3, n_paths=8, seed=3,
    ...                        windows=[(0.2, 0.5)])
    >>> st.mean["e"].shape, st.rms["e"].shape
    ((501, 2), (1, 8, 2))
    """
    for name, group in (
        ("fields", fields),
        ("quantile_fields", quantile_fields),
        ("window_fields", window_fields),
    ):
        bad = (
            [group]
            if isinstance(group, str) or not isinstance(group, (list, tuple))
            else [f for f in group if f not in _PATH_FIELDS]
        )
        if bad:
            raise InputError(
                f"{name} must be a sequence of names among {_PATH_FIELDS}; got {group!r}",
                argument=name,
            )
    levels = _quantile_levels(quantile_levels)
    _sc, system, opts, disc = _prepare(
        scenario,
        gains,
        eid,
        t_final,
        dict(
            dt=dt,
            method=method,
            n_paths=n_paths,
            seed=seed,
            record_every=record_every,
            chunk_size=chunk_size,
            noise=noise,
            engine=engine,
            executor=executor,
            progress=progress,
        ),
    )
    wins = check_windows(windows, opts)
    job = make_job(
        system,
        disc,
        opts,
        record=tuple(quantile_fields),
        moments=tuple(fields),
        windows=wins,
        window_fields=tuple(window_fields),
    )
    chunks = run_chunks(job, opts)
    names, units = loop_signal_names(_sc.plant, _sc.tracking)
    return merge_statistics(
        chunks,
        opts,
        moments=tuple(fields),
        quantile_fields=tuple(quantile_fields),
        quantile_levels=levels,
        windows=wins,
        window_fields=tuple(window_fields),
        eid=bool(eid),
        names=names,
        units=units,
    )

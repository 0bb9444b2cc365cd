"""Peer benchmark: the F-18 loop's SDE in this toolbox, diffrax and torchsde, at equal accuracy.

Usage::

    python benchmarks/bench_peers.py --help
    python benchmarks/bench_peers.py                     # full ladder (35-40 min at load 7)
    python benchmarks/bench_peers.py --quick             # a short smoke run
    python benchmarks/bench_peers.py --out peers.json    # also write every run as JSON

The peers are benchmark-only dependencies, kept out of the project's
environment (see ``benchmarks/requirements-peers.txt``)::

    python3 -m venv /work/peers-venv
    /work/peers-venv/bin/pip install -e . -r benchmarks/requirements-peers.txt
    /work/peers-venv/bin/python benchmarks/bench_peers.py

A library that is not installed is skipped with a note.

The problem. Before ``t = P`` (2 s) the MRC delay line of the paper's F-18 loop
(``simulate.eid_mrc_system(ex, ex.paper_gains)``) is empty, so on ``[0, 1.98]``
the loop is exactly the 8-state linear Itô SDE ``dz = (M z + Bg g(t)) dt +
S z dW`` with a scalar Wiener process and ``g = [r, wd]``. Every library
integrates that same SDE, from the same ``z0``, with the same input functions
(sinusoids; the disturbance is still zero), checked against the toolbox's
signals. ``M`` has an eigenvalue near -5.5e4, so explicit schemes need
``dt < 3.6e-5``.

The truth. Mean ``m`` and second moment ``X = E[z z']`` obey the linear moment
ODEs ``m' = M m + Bg g`` and ``X' = M X + X M' + S X S' + Bg g m' + m g' Bg'``;
with the sinusoidal inputs written as a linear oscillator they close into one
linear ODE, solved in closed form with ``expm`` (:func:`exact_moments`;
``--check-reference`` compares Radau at rtol 1e-10: 7e-6). The figure of merit is
the worst relative error of the sample variance of ``x`` (the two plant states)
at ``t = 0.5, 1, 1.98`` over the paths pooled from the timed repeats, with its
Monte Carlo standard error ``sqrt((m4 - s^4) / n) / var`` (``m4`` the sample
fourth central moment).

"Equal accuracy". A run meets the target when every one of the six variance
errors is below ``--tol`` (10 %) with 95 % confidence, ``|error| + 2 SE <= tol``
(``meets_target``): sampling noise counts against the run, so with 3000 pooled
paths (SE about 2.5 %) a pass means a measured error within about 5 %. Each
solver walks the step ladder from the largest ``dt`` down and stops at its first
passing step (its fastest); its cost at equal accuracy is the wall time per path
and simulated second there. The ratio is best peer / toolbox. A solver also
leaves the ladder when its next cell is projected beyond ``--max-seconds``, and a
peer when it can no longer beat the best peer found so far. When some peer never
passes, :func:`peer_cost_bound` bounds the best peer's cost from below.

Timing. 1000 paths, medians of 3 repeats, solvers interleaved step by step
(each cell's repeats back to back); diffrax runs ``jit(vmap(diffeqsolve))``
with float64 on the CPU, compiled ahead of time (compile time reported apart);
torchsde runs batched in float64.
Each figure carries the 1-minute load average (``os.getloadavg``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from importlib import metadata

import numpy as np

PEERS_REQUIREMENTS = "benchmarks/requirements-peers.txt"
TIMES = (0.5, 1.0, 1.98)
LADDER = (2e-2, 1e-2, 5e-3, 2e-3, 1e-3, 5e-4, 2e-4, 1e-4, 5e-5, 2e-5, 1e-5, 5e-6)
QUICK_LADDER = (1e-2, 1e-3, 1e-4, 2e-5)


@dataclasses.dataclass(frozen=True)
class Channel:
    """One scalar input channel ``g_i(t)`` in a form every library can evaluate."""

    kind: str  # "sin": a sin(w t + ph) + c; "ramp": (a t + c) on start < t <= stop
    a: float
    w: float = 0.0
    ph: float = 0.0
    c: float = 0.0
    start: float = -math.inf
    stop: float = math.inf

    def __call__(self, t, xp):
        """The channel at time ``t`` with array module ``xp`` (numpy, jax.numpy or torch)."""
        if self.kind == "sin":
            return self.a * xp.sin(self.w * t + self.ph) + self.c
        on = (t > self.start) & (t <= self.stop)
        return xp.where(on, self.a * t + self.c, 0.0 * t)


@dataclasses.dataclass(frozen=True, eq=False)
class PeerProblem:
    """``dz = (M z + Bg g(t)) dt + S z dW`` on ``[0, t_final]`` and its exact moments."""

    M: np.ndarray
    S: np.ndarray
    Bg: np.ndarray
    z0: np.ndarray
    channels: tuple[Channel, ...]
    times: tuple[float, ...]
    n_plant: int
    mean: np.ndarray  # (len(times), N)
    cov: np.ndarray  # (len(times), N, N)
    reference_error: float | None  # closed form against Radau (x variances), if checked

    @property
    def t_final(self) -> float:
        """The last evaluation time (the end of every run)."""
        return self.times[-1]

    @property
    def x_var(self) -> np.ndarray:
        """Exact variances of the plant states at ``times``, (len(times), n)."""
        n = self.n_plant
        return np.stack([np.diag(c[:n, :n]) for c in self.cov])


def _channels(signal) -> list[Channel]:
    """The scalar channels of a toolbox signal (Stack of Sinusoid / Ramp / Constant)."""
    from eidmrc_toolbox.signals import Constant, Ramp, Sinusoid, Stack

    if isinstance(signal, Stack):
        return [c for s in signal.channels for c in _channels(s)]
    if isinstance(signal, Sinusoid):
        return [Channel("sin", signal.amplitude, signal.omega, signal.phase, signal.offset)]
    if isinstance(signal, Constant):
        return [Channel("sin", 0.0, c=signal.value)]
    if isinstance(signal, Ramp):
        return [
            Channel("ramp", signal.slope, c=signal.offset, start=signal.start, stop=signal.stop)
        ]
    raise TypeError(f"no peer form for a {type(signal).__name__} input; extend _channels")


def _oscillator(
    channels: tuple[Channel, ...], t_final: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``g(t) = G u(t)``, ``u' = A u``, ``u(0) = u0`` with ``u = [1, sin w t, cos w t, ...]``.

    Exact for sinusoids and constants; a ramp must still be off on ``[0, t_final]``.
    """
    omegas = sorted({ch.w for ch in channels if ch.kind == "sin" and ch.w != 0.0})
    q = 1 + 2 * len(omegas)
    A = np.zeros((q, q))
    u0 = np.zeros(q)
    u0[0] = 1.0
    for i, w in enumerate(omegas):
        s, c = 1 + 2 * i, 2 + 2 * i
        A[s, c], A[c, s] = w, -w  # (sin w t)' = w cos w t, (cos w t)' = -w sin w t
        u0[c] = 1.0
    G = np.zeros((len(channels), q))
    for row, ch in zip(G, channels, strict=True):
        if ch.kind == "ramp":
            if ch.start < t_final:
                raise NotImplementedError(
                    "a ramp that starts before t_final has no exact moments here"
                )
            continue
        row[0] = ch.c
        if ch.w == 0.0:
            row[0] += ch.a * math.sin(ch.ph)
        else:
            i = omegas.index(ch.w)
            row[1 + 2 * i] += ch.a * math.cos(
                ch.ph
            )  # a sin(w t + ph) = a cos ph sin + a sin ph cos
            row[2 + 2 * i] += ch.a * math.sin(ch.ph)
    return A, G, u0


def exact_moments(M, S, Bg, z0, channels, times) -> tuple[np.ndarray, np.ndarray]:
    """Mean (T, N) and covariance (T, N, N) of ``z`` at ``times``, in closed form.

    With ``g = G u``, ``u' = A u`` (:func:`_oscillator`) and ``F = Bg G``, the
    moments close into one linear ODE for ``[u, U = u u', m, P = m u', X = E z z']``::

        U' = A U + U A',   m' = M m + F u,   P' = M P + P A' + F U,
        X' = M X + X M' + S X S' + F P' + P F',

    so ``Y(t) = expm(L t) Y(0)`` (row-major ``vec``, ``vec(A X B) = (A kron B') vec X``).
    """
    import scipy.linalg

    A, G, u0 = _oscillator(channels, max(times))
    F = Bg @ G
    N, q = M.shape[0], A.shape[0]
    In, Iq = np.eye(N), np.eye(q)
    sizes = (q, q * q, N, N * q, N * N)
    offsets = np.cumsum((0, *sizes))
    blk = {name: slice(offsets[i], offsets[i + 1]) for i, name in enumerate("uUmPX")}
    L = np.zeros((offsets[-1], offsets[-1]))
    L[blk["u"], blk["u"]] = A
    L[blk["U"], blk["U"]] = np.kron(A, Iq) + np.kron(Iq, A)
    L[blk["m"], blk["m"]] = M
    L[blk["m"], blk["u"]] = F
    L[blk["P"], blk["P"]] = np.kron(M, Iq) + np.kron(In, A)
    L[blk["P"], blk["U"]] = np.kron(F, Iq)
    L[blk["X"], blk["X"]] = np.kron(M, In) + np.kron(In, M) + np.kron(S, S)
    PFt = np.kron(In, F)  # vec(P F') from vec(P); vec(F P') is its row permutation
    swap = np.arange(N * N).reshape(N, N).T.ravel()
    L[blk["X"], blk["P"]] = PFt + PFt[swap]
    Y0 = np.concatenate(
        [u0, np.outer(u0, u0).ravel(), z0, np.outer(z0, u0).ravel(), np.outer(z0, z0).ravel()]
    )
    Y = np.stack([scipy.linalg.expm(L * t) @ Y0 for t in times])
    mean = Y[:, blk["m"]]
    second = Y[:, blk["X"]].reshape(-1, N, N)
    return mean, second - np.einsum("ti,tj->tij", mean, mean)


def radau_moments(M, S, Bg, z0, inputs, times, rtol: float) -> np.ndarray:
    """The covariance from the moment ODEs solved by Radau (an independent check)."""
    from scipy.integrate import solve_ivp

    N = M.shape[0]
    eye = np.eye(N)
    jac = np.zeros((N + N * N, N + N * N))
    jac[:N, :N] = M
    jac[N:, N:] = np.kron(M, eye) + np.kron(eye, M) + np.kron(S, S)

    def rhs(t, y):
        m, X = y[:N], y[N:].reshape(N, N)
        f = Bg @ inputs(t)
        dX = M @ X + X @ M.T + S @ X @ S.T + np.outer(f, m) + np.outer(m, f)
        return np.concatenate([M @ m + f, dX.ravel()])

    y0 = np.concatenate([z0, np.outer(z0, z0).ravel()])
    sol = solve_ivp(
        rhs, (0.0, max(times)), y0, method="Radau", t_eval=times, rtol=rtol, atol=1e-16, jac=jac
    )
    if not sol.success:
        raise RuntimeError(f"moment ODE failed: {sol.message}")
    mean = sol.y[:N].T
    return sol.y[N:].T.reshape(-1, N, N) - np.einsum("ti,tj->tij", mean, mean)


def f18_problem(times=TIMES, *, check_reference: bool = False) -> PeerProblem:
    """The F-18 loop with the paper's gains before its delay line fills, and its truth.

    ``check_reference`` also solves the moment ODEs with Radau (rtol 1e-10, about a
    minute) and records the largest relative difference of the x variances.
    """
    from eidmrc_toolbox.examples import f18
    from eidmrc_toolbox.signals import evaluate
    from eidmrc_toolbox.simulate import eid_mrc_system

    ex = f18(t_final=max(times))
    system = eid_mrc_system(ex, ex.paper_gains)
    if system.nonlinearity is not None:
        raise RuntimeError("the F-18 coupling should be folded into M (LinearStateCoupling)")
    if system.delay is None or max(times) >= system.delay:
        raise RuntimeError("the evaluation times must end before the delay line fills")
    channels = tuple(_channels(system.inputs))
    grid = np.linspace(0.0, max(times), 1001)
    ours = np.stack([ch(grid, np) for ch in channels], axis=1)
    if not np.allclose(ours, evaluate(system.inputs, grid), rtol=0, atol=1e-13):
        raise RuntimeError("the peer form of the inputs differs from the toolbox's signals")
    M, S, Bg, z0 = (np.array(a) for a in (system.M, system.S, system.Bg, system.z0))
    mean, cov = exact_moments(M, S, Bg, z0, channels, list(times))
    n = ex.plant.n
    var = np.stack([np.diag(c[:n, :n]) for c in cov])
    check = None
    if check_reference:
        radau = radau_moments(M, S, Bg, z0, system.inputs, list(times), rtol=1e-10)
        check = float(np.max(np.abs(np.stack([np.diag(c[:n, :n]) for c in radau]) / var - 1)))
    return PeerProblem(
        M=M,
        S=S,
        Bg=Bg,
        z0=z0,
        channels=channels,
        times=tuple(times),
        n_plant=n,
        mean=mean,
        cov=cov,
        reference_error=check,
    )


# ---------------------------------------------------------------- accuracy


def variance_errors(problem: PeerProblem, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative errors of the sample variances of ``x`` (T, paths, n) and their standard errors."""
    n_paths = x.shape[1]
    dev = x - x.mean(axis=1, keepdims=True)
    var = (dev**2).sum(axis=1) / (n_paths - 1)
    m4 = (dev**4).mean(axis=1)
    se = np.sqrt(np.maximum(m4 - var**2, 0.0) / n_paths)
    truth = problem.x_var
    return var / truth - 1.0, se / truth


def meets_target(err: np.ndarray, se: np.ndarray, tol: float) -> bool:
    """Every variance error below ``tol`` with 95 % confidence: ``|err| + 2 SE <= tol``.

    The Monte Carlo error counts against the run, so an error of ``tol`` cannot
    hide behind sampling noise of the same size (with 3000 pooled paths the
    standard error is about 2.5 %, so ``tol = 10 %`` asks for ``|err| <~ 5 %``).
    """
    return bool(np.all(np.isfinite(err)) and np.all(np.abs(err) + 2 * se <= tol))


# ---------------------------------------------------------------- runners
# A runner is run(dt, n_paths, seed) -> x samples (len(times), n_paths, n); it may
# raise or return non-finite values when the scheme is unstable at dt.

Runner = Callable[[float, int, int], np.ndarray]


@dataclasses.dataclass
class Solver:
    """One library's scheme under test."""

    library: str
    name: str
    run: Runner
    prepare: Callable[[float, int], float] | None = None  # compile for (dt, paths); seconds
    note: str = ""


def _steps(problem: PeerProblem, dt: float) -> list[int]:
    steps = [round(t / dt) for t in problem.times]
    if any(abs(k * dt - t) > 1e-9 * t for k, t in zip(steps, problem.times, strict=True)):
        raise ValueError(f"dt = {dt:g} does not divide the evaluation times {problem.times}")
    return steps


def toolbox_solvers(problem: PeerProblem) -> list[Solver]:
    """``simulate`` with the default exponential method and with Euler-Maruyama (engine auto)."""
    from eidmrc_toolbox import StepSizeWarning
    from eidmrc_toolbox.examples import f18
    from eidmrc_toolbox.simulate import simulate

    ex = f18(t_final=problem.t_final)

    def runner(method: str) -> Runner:
        def run(dt: float, n_paths: int, seed: int) -> np.ndarray:
            steps = _steps(problem, dt)
            every = math.gcd(*steps)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", StepSizeWarning)
                res = simulate(
                    ex,
                    ex.paper_gains,
                    t_final=problem.t_final,
                    dt=dt,
                    n_paths=n_paths,
                    seed=seed,
                    method=method,
                    record_every=every,
                )
            return np.asarray(res.x[[k // every for k in steps]])

        return run

    return [
        Solver("toolbox", "exponential", runner("exponential")),
        Solver("toolbox", "euler", runner("euler"), note="refuses dt beyond its stability limit"),
    ]


def diffrax_solvers(problem: PeerProblem) -> list[Solver]:
    """diffrax on jax CPU, float64, ``jit(vmap(diffeqsolve))`` over paths, constant steps."""
    import jax  # type: ignore[import-not-found]

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_platforms", "cpu")
    import diffrax  # type: ignore[import-not-found]
    import jax.numpy as jnp  # type: ignore[import-not-found]

    M, S, Bg = (jnp.asarray(a) for a in (problem.M, problem.S, problem.Bg))
    # The Stratonovich form of the same SDE: drift M - S^2 / 2 (scalar noise, linear S)
    M_strat = jnp.asarray(problem.M - problem.S @ problem.S / 2)
    # A fully implicit step y1 = y0 + f(y1) dt + g(y1) dW converges to the backward-Itô
    # solution, i.e. Itô with drift f + g'g: give it M - S^2 to land on our Itô SDE.
    M_backward = jnp.asarray(problem.M - problem.S @ problem.S)
    z0 = jnp.asarray(problem.z0)
    ts = jnp.asarray(problem.times)
    n = problem.n_plant

    def g(t):
        return jnp.stack([ch(t, jnp) for ch in problem.channels])

    def diffusion(t, y, args):
        return (S @ y)[:, None]

    def make(solver, drift_matrix, levy_area=None) -> tuple[Runner, Callable[[float, int], float]]:
        def drift(t, y, args):
            return drift_matrix @ y + Bg @ g(t)

        def one(key, dt, n_steps):
            kwargs = {} if levy_area is None else {"levy_area": levy_area}
            bm = diffrax.UnsafeBrownianPath(shape=(1,), key=key, **kwargs)
            terms = diffrax.MultiTerm(diffrax.ODETerm(drift), diffrax.ControlTerm(diffusion, bm))
            sol = diffrax.diffeqsolve(
                terms,
                solver,
                t0=0.0,
                t1=problem.t_final,
                dt0=dt,
                y0=z0,
                saveat=diffrax.SaveAt(ts=ts),
                stepsize_controller=diffrax.ConstantStepSize(),
                max_steps=n_steps + 8,
                adjoint=diffrax.ForwardMode(),  # UnsafeBrownianPath needs it
                throw=False,
            )
            return sol.ys[:, :n]

        compiled: dict = {}

        def keys(n_paths: int, seed: int):
            return jax.random.split(jax.random.PRNGKey(seed), n_paths)

        def prepare(dt: float, n_paths: int) -> float:
            """Compile ahead of time (not timed with the runs)."""
            start = time.perf_counter()
            n_steps = round(problem.t_final / dt)
            batched = jax.vmap(lambda k: one(k, dt, n_steps))
            compiled.clear()  # one compiled size at a time (memory)
            compiled[dt, n_paths] = jax.jit(batched).lower(keys(n_paths, 0)).compile()
            return time.perf_counter() - start

        def run(dt: float, n_paths: int, seed: int) -> np.ndarray:
            if (dt, n_paths) not in compiled:
                prepare(dt, n_paths)
            ys = compiled[dt, n_paths](keys(n_paths, seed)).block_until_ready()
            return np.asarray(ys).transpose(1, 0, 2)

        return run, prepare

    out = []
    specs = [
        ("Euler", diffrax.Euler(), M, None, "Itô"),
        ("ItoMilstein", diffrax.ItoMilstein(), M, None, "Itô"),
        ("Heun", diffrax.Heun(), M_strat, None, "Stratonovich form, drift M - S^2/2"),
        (
            "SPaRK",
            diffrax.SPaRK(),
            M_strat,
            diffrax.SpaceTimeLevyArea,
            "Stratonovich form, space-time Lévy area",
        ),
        (
            "ImplicitEuler",
            diffrax.ImplicitEuler(root_finder=diffrax.VeryChord(rtol=1e-10, atol=1e-12)),
            M_backward,
            None,
            "drift and diffusion implicit: backward-Itô form, drift M - S^2",
        ),
    ]
    for name, solver, drift_matrix, levy, note in specs:
        run, prepare = make(solver, drift_matrix, levy)
        out.append(Solver("diffrax", name, run, prepare, note))
    return out


def torchsde_solvers(problem: PeerProblem) -> list[Solver]:
    """torchsde ``sdeint``, float64, paths as the batch, scalar Itô noise, fixed steps."""
    import torch  # type: ignore[import-not-found]
    import torchsde  # type: ignore[import-not-found]

    M, S, Bg = (torch.tensor(a, dtype=torch.float64) for a in (problem.M, problem.S, problem.Bg))
    z0 = torch.tensor(problem.z0, dtype=torch.float64)
    ts = torch.tensor((0.0, *problem.times), dtype=torch.float64)
    n = problem.n_plant

    class LoopSDE(torch.nn.Module):
        noise_type = "scalar"
        sde_type = "ito"

        def f(self, t, y):
            gt = torch.stack([ch(t, torch) for ch in problem.channels])
            return y @ M.T + Bg @ gt

        def g(self, t, y):
            return (y @ S.T)[:, :, None]

    sde = LoopSDE()

    def runner(method: str, levy: str) -> Runner:
        def run(dt: float, n_paths: int, seed: int) -> np.ndarray:
            y0 = z0.expand(n_paths, -1).clone()
            bm = torchsde.BrownianInterval(
                t0=0.0,
                t1=problem.t_final,
                size=(n_paths, 1),
                dtype=torch.float64,
                entropy=seed,
                dt=dt,  # its step hint (avoids a deep interval tree)
                levy_area_approximation=levy,
            )
            with torch.no_grad():
                ys = torchsde.sdeint(sde, y0, ts, method=method, dt=dt, bm=bm)
            return ys[1:, :, :n].numpy()

        return run

    return [
        Solver("torchsde", "euler", runner("euler", "none")),
        Solver("torchsde", "milstein", runner("milstein", "none"), note="gdg via autograd"),
        Solver("torchsde", "srk", runner("srk", "space-time")),
    ]


# ---------------------------------------------------------------- ladder


def library_versions() -> dict:
    """Versions of the libraries involved (``None`` when not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in (
        "eidmrc_toolbox",
        "numpy",
        "scipy",
        "jax",
        "jaxlib",
        "diffrax",
        "torch",
        "torchsde",
    ):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def available_solvers(problem: PeerProblem, libraries) -> tuple[list[Solver], list[str]]:
    """The solvers of the requested libraries that are installed, and notes on the others."""
    makers = {"toolbox": toolbox_solvers, "diffrax": diffrax_solvers, "torchsde": torchsde_solvers}
    solvers, notes = [], []
    for lib in libraries:
        try:
            solvers += makers[lib](problem)
        except ImportError as exc:
            notes.append(
                f"{lib} skipped ({exc.name or exc} not installed): "
                f"pip install -r {PEERS_REQUIREMENTS}"
            )
    return solvers, notes


def _blew_up(problem: PeerProblem, x: np.ndarray) -> bool:
    """Non-finite samples, or deviations beyond 1e6 standard deviations: an unstable scheme."""
    with np.errstate(all="ignore"):
        dev = np.abs(x - problem.mean[:, None, : problem.n_plant])
        return not np.all(dev < 1e6 * np.sqrt(problem.x_var)[:, None, :])


def run_cell(
    solver: Solver, problem: PeerProblem, dt: float, n_paths: int, repeats: int, tol: float
):
    """Median time of ``repeats`` runs of ``solver`` at ``dt`` and the pooled accuracy."""
    n_steps = round(problem.t_final / dt)
    row = {"library": solver.library, "solver": solver.name, "dt": dt, "n_paths": n_paths}
    row["steps"] = n_steps
    try:
        if solver.prepare is not None:
            row["compile_s"] = solver.prepare(dt, n_paths)
        walls, loads, samples = [], [], []
        for r in range(repeats):
            loads.append(os.getloadavg()[0])
            start = time.perf_counter()
            x = solver.run(dt, n_paths, 1000 + r)
            walls.append(time.perf_counter() - start)
            samples.append(x)
            if _blew_up(problem, x):
                break  # unstable at this step: one run says so
    except Exception as exc:  # an unstable or refused step is a result, not a crash
        row.update(status="failed", error=f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}")
        return row
    x = np.concatenate(samples, axis=1)
    wall = statistics.median(walls)
    row.update(
        wall_s=wall,
        walls_s=walls,
        load=statistics.median(loads),
        path_steps_per_s=n_paths * n_steps / wall,
        us_per_path_second=1e6 * wall / (n_paths * problem.t_final),
        accuracy_paths=x.shape[1],
    )
    if _blew_up(problem, x):
        row.update(status="unstable", worst_var_error=math.inf)
        return row
    err, se = variance_errors(problem, x)
    worst = np.unravel_index(np.argmax(np.abs(err)), err.shape)
    row.update(
        status="ok" if meets_target(err, se, tol) else "inaccurate",
        worst_var_error=float(err[worst]),
        worst_var_se=float(se[worst]),
        worst_z=float(err[worst] / se[worst]),
        var_errors=err.tolist(),
        var_se=se.tolist(),
    )
    return row


def run_ladder(solvers, problem, ladder, n_paths, repeats, tol, max_seconds, log=print):
    """Walk ``ladder`` (largest step first); a solver leaves once it meets the target.

    A solver also leaves when its next run would take longer than ``max_seconds``
    (projected from its last rate), or (peers only) when it could no longer beat
    the best cost at equal accuracy found so far among the peers.
    """
    rows, active = [], list(solvers)
    rate: dict[tuple[str, str], float] = {}
    best_peer = math.inf
    for dt in ladder:
        for solver in list(active):
            key = (solver.library, solver.name)
            projected = repeats * n_paths * round(problem.t_final / dt) / rate.get(key, math.inf)
            cost = 1e6 * projected / repeats / (n_paths * problem.t_final)
            if projected > max_seconds or (solver.library != "toolbox" and cost > best_peer):
                why = "time budget" if projected > max_seconds else "slower than the best peer"
                log(f"  {solver.library}/{solver.name}: stops before dt = {dt:g} ({why})")
                active.remove(solver)
                continue
            row = run_cell(solver, problem, dt, n_paths, repeats, tol)
            rows.append(row)
            log(format_row(row))
            if "path_steps_per_s" in row:
                rate[key] = row["path_steps_per_s"]
            if row["status"] == "ok":
                active.remove(solver)
                if solver.library != "toolbox":
                    best_peer = min(best_peer, row["us_per_path_second"])
    return rows


def format_row(row) -> str:
    """One line of the run table."""
    head = f"  {row['library']:9s} {row['solver']:14s} dt={row['dt']:<7g}"
    if row["status"] == "failed":
        return f"{head} failed: {row['error']}"
    err = row.get("worst_var_error", math.nan)
    se = row.get("worst_var_se", math.nan)
    return (
        f"{head} {row['wall_s']:8.3f} s  {row['path_steps_per_s']:9.3g} path-steps/s  "
        f"{row['us_per_path_second']:9.3g} us/(path s)  var err {100 * err:+7.2f} % "
        f"(SE {100 * se:.2f} %)  {row['status']}  load {row['load']:.1f}"
    )


def equal_accuracy(rows) -> dict:
    """Each solver's fastest passing run, the best peer and the toolbox / best-peer ratio."""
    best: dict = {}
    for row in rows:
        if row["status"] != "ok":
            continue
        key = f"{row['library']}/{row['solver']}"
        if key not in best or row["us_per_path_second"] < best[key]["us_per_path_second"]:
            best[key] = row
    peers = {k: v for k, v in best.items() if not k.startswith("toolbox/")}
    ours = {k: v for k, v in best.items() if k.startswith("toolbox/")}
    out: dict = {"fastest_passing": {k: _summary(v) for k, v in best.items()}}
    if ours:
        our_key = min(ours, key=lambda k: ours[k]["us_per_path_second"])
        out["best_toolbox"] = our_key
        ours_cost = ours[our_key]["us_per_path_second"]
        if peers:
            peer_key = min(peers, key=lambda k: peers[k]["us_per_path_second"])
            out.update(
                best_peer=peer_key, speedup=peers[peer_key]["us_per_path_second"] / ours_cost
            )
        bound = peer_cost_bound(rows)
        if bound is not None:
            out.update(peer_bound=bound, speedup_bound=bound["us_per_path_second"] / ours_cost)
    return out


def peer_cost_bound(rows) -> dict | None:
    """A lower bound on the best peer's cost at equal accuracy when some peer never passed.

    A peer that did not meet the target needs a step below the smallest one it was
    timed at, and a smaller constant step costs at least as much per simulated
    second: its cost there bounds its cost at equal accuracy from below. The
    bound is the least of these over the peers that never passed, and of the
    passing peers' actual costs.
    """
    passed: dict[str, float] = {}
    last: dict[str, dict] = {}
    for row in rows:
        if row["library"] == "toolbox" or "us_per_path_second" not in row:
            continue
        key = f"{row['library']}/{row['solver']}"
        if row["status"] == "ok":
            passed[key] = min(passed.get(key, math.inf), row["us_per_path_second"])
        elif key not in last or row["dt"] < last[key]["dt"]:
            last[key] = row
    if all(k in passed for k in last):
        return None
    costs = {k: v["us_per_path_second"] for k, v in last.items() if k not in passed}
    costs.update(passed)
    key = min(costs, key=costs.__getitem__)
    dt = last[key]["dt"] if key in last and key not in passed else None
    return {"solver": key, "us_per_path_second": costs[key], "dt": dt}


def _summary(row) -> dict:
    keys = ("dt", "wall_s", "path_steps_per_s", "us_per_path_second", "worst_var_error")
    return {k: row[k] for k in (*keys, "worst_var_se", "load")}


def main(argv=None) -> int:
    """Command-line entry point (``--help`` works without the peers installed)."""
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=(
            f"Peers (benchmark-only): pip install -r {PEERS_REQUIREMENTS} into a separate "
            "virtual environment together with the toolbox (pip install -e .); never into "
            "the project's environment. Missing libraries are skipped."
        ),
    )
    parser.add_argument("--quick", action="store_true", help="short ladder, 200 paths, 1 repeat")
    parser.add_argument("--paths", type=int, default=1000, help="paths per timed run (1000)")
    parser.add_argument(
        "--repeats", type=int, default=3, help="timed runs per cell (3); pooled for accuracy"
    )
    parser.add_argument(
        "--tol", type=float, default=0.10, help="variance error bound at 95 %% confidence (0.10)"
    )
    parser.add_argument(
        "--libraries",
        default="toolbox,diffrax,torchsde",
        help="comma-separated subset of toolbox,diffrax,torchsde",
    )
    parser.add_argument(
        "--solvers",
        help="comma-separated library/solver names to keep, e.g. toolbox/exponential,diffrax/Euler",
    )
    parser.add_argument("--dt", type=float, nargs="+", help="step ladder (default: 2e-2 .. 5e-6)")
    parser.add_argument(
        "--max-seconds",
        type=float,
        default=240.0,
        help="skip a cell projected to take longer (240)",
    )
    parser.add_argument(
        "--check-reference",
        action="store_true",
        help="also solve the moment ODEs with Radau and print the difference (about a minute)",
    )
    parser.add_argument("--out", help="write the runs and the summary as JSON to this file")
    args = parser.parse_args(argv)
    libraries = [s.strip() for s in args.libraries.split(",") if s.strip()]
    unknown = set(libraries) - {"toolbox", "diffrax", "torchsde"}
    if unknown:
        parser.error(
            f"--libraries: unknown {sorted(unknown)}; choose among toolbox,diffrax,torchsde"
        )
    paths, repeats = (200, 1) if args.quick else (args.paths, args.repeats)
    ladder = sorted(args.dt or (QUICK_LADDER if args.quick else LADDER), reverse=True)

    problem = f18_problem(check_reference=args.check_reference)
    print(
        f"F-18 loop on [0, {problem.t_final}] (delay line empty): N = {problem.M.shape[0]}, "
        f"fastest eigenvalue {np.min(np.linalg.eigvals(problem.M).real):.4g}"
    )
    print(f"exact x variances at t = {problem.times} (closed form):")
    print(np.array2string(problem.x_var, precision=6))
    if problem.reference_error is not None:
        print(f"  Radau (rtol 1e-10) differs from the closed form by {problem.reference_error:.1e}")
    solvers, notes = available_solvers(problem, libraries)
    if args.solvers:
        keep = {k.strip() for k in args.solvers.split(",")}
        solvers = [s for s in solvers if f"{s.library}/{s.name}" in keep]
    for note in notes:
        print(note)
    print(
        f"{paths} paths, {repeats} repeat(s), target |var error| + 2 SE <= {100 * args.tol:g} %, "
        f"load {os.getloadavg()[0]:.1f}"
    )
    rows = run_ladder(solvers, problem, ladder, paths, repeats, args.tol, args.max_seconds)
    summary = equal_accuracy(rows)
    print("\nFastest step meeting the target (time per path and simulated second):")
    for key, s in summary["fastest_passing"].items():
        print(
            f"  {key:24s} dt={s['dt']:<7g} {s['us_per_path_second']:9.3g} us  "
            f"{s['path_steps_per_s']:9.3g} path-steps/s  "
            f"var err {100 * s['worst_var_error']:+.2f} % (SE {100 * s['worst_var_se']:.2f} %)  "
            f"load {s['load']:.1f}"
        )
    if "speedup_bound" in summary:
        b = summary["peer_bound"]
        print(
            f"Not every peer met the target: the best peer's cost at equal accuracy is at least "
            f"{b['us_per_path_second']:.3g} us ({b['solver']} at dt = {b['dt']}), so "
            f"{summary['best_toolbox']} is at least {summary['speedup_bound']:.3g}x faster"
        )
    if "speedup" in summary:
        print(
            f"{summary['best_toolbox']} is {summary['speedup']:.3g}x faster than the best peer "
            f"{summary['best_peer']} at equal accuracy (target: 10x)"
        )
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(
                {
                    "problem": {
                        "times": problem.times,
                        "x_var": problem.x_var.tolist(),
                        "reference_error": problem.reference_error,
                    },
                    "settings": {
                        "paths": paths,
                        "repeats": repeats,
                        "tol": args.tol,
                        "ladder": ladder,
                    },
                    "versions": library_versions(),
                    "notes": notes + [f"{s.library}/{s.name}: {s.note}" for s in solvers if s.note],
                    "runs": rows,
                    "summary": summary,
                },
                fh,
                indent=1,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

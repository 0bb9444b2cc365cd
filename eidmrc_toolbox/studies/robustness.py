"""Robustness Monte Carlo: how a design holds up when the plant is not the one designed for.

Each sample perturbs the scenario relatively — entries of ``A``, ``B1`` and
``AS``, the actuator gains (columns of ``B1``), the MRC delay-line length
``P`` and the disturbance amplitudes, optionally picking one of several
disturbance scenarios — and evaluates, for fixed gains,

* **stability** of the delay loop (14): the spectral abscissa of the perturbed
  closed loop (:func:`~eidmrc_toolbox.spectrum.delay_spectrum`) and the
  delay-independent small-gain test
  (:func:`~eidmrc_toolbox.spectrum.delay_independent_check`);
* **tracking performance** of the stable samples: RMS and peak of ``e`` over
  the given windows, from a simulation of the perturbed loop (unstable samples
  are not simulated; their cost is ``inf``).

Sample ``i`` is reproducible on its own: its perturbation is drawn from
``SeedSequence(entropy, spawn_key=(*key, i, 0))`` and its noise from
``(*key, i, 1)`` — the children of ``root.spawn(n)[i]`` — so it does not
depend on the number of samples, the block size or the executor.

A perturbed ``P`` is the delay-line length of the controller (e.g. a clock
error): the loop's delay changes, the reference is not re-timed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._json import json_ready
from .._validation import as_positive_scalar, frozen_array
from ..ensemble import check_windows, run_options
from ..errors import ConvergenceError, InputError
from ..gains import Gains
from ..integrators import LinearDelaySDE
from ..mrc import MRC
from ..plant import StochasticPlant
from ..scenario import Scenario
from ..signals import Signal
from ..simulate import eid_mrc_system
from ..spectrum import delay_independent_check_matrices, delay_spectrum_matrices
from .checkpoint import fingerprint
from .ensembles import _run_blocks, block_bounds, system_statistics

__all__ = [
    "PlantUncertainty",
    "RobustnessResult",
    "ScaledSignal",
    "mismatched_system",
    "perturbed_scenario",
    "robustness_study",
    "sample_perturbation",
]

STATUS = ("stable", "unstable", "diverged")
_DISTRIBUTIONS = ("uniform", "normal")


@dataclass(frozen=True)
class ScaledSignal(Signal):
    """``scale * signal(t)`` channel by channel (a perturbed disturbance).

    Parameters
    ----------
    signal : Signal
        The nominal signal.
    scale : array_like (dim,)
        Finite factors, one per channel.
    dim : int
        Set from ``signal``; any value given is replaced.
    """

    signal: Signal
    scale: np.ndarray
    dim: int = 0

    def __post_init__(self):
        if not isinstance(self.signal, Signal):
            raise InputError("signal must be a Signal", argument="signal")
        scale = np.asarray(self.scale, dtype=float).reshape(-1)
        if scale.size != self.signal.dim or not np.all(np.isfinite(scale)):
            raise InputError(
                f"scale must hold {self.signal.dim} finite values; got {self.scale!r}",
                argument="scale",
            )
        object.__setattr__(self, "scale", frozen_array(scale))
        object.__setattr__(self, "dim", self.signal.dim)

    def _evaluate(self, t):
        return self.signal._evaluate(t) * self.scale

    # the nominal signal's jumps stay jumps (a scaled Ramp is not smeared over a step)
    def _evaluate_left(self, t):
        return self.signal._evaluate_left(t) * self.scale

    def _evaluate_right(self, t):
        return self.signal._evaluate_right(t) * self.scale

    def _evaluate_limits(self, t):
        left, right = self.signal._evaluate_limits(t)
        return left * self.scale, right * self.scale

    def _has_jumps(self) -> bool:
        return self.signal._has_jumps()

    def _may_jump_within(self, t) -> bool:
        return self.signal._may_jump_within(t)


_BOUNDED = ("actuator", "period", "disturbance")  # a change of -100 % zeroes or flips them


def _relative(name: str, value, distribution: str, *, below_one: bool) -> float:
    v = as_positive_scalar(name, value, allow_zero=True)
    if below_one and v >= 1:
        spread = "half-width" if distribution == "uniform" else "standard deviation"
        raise InputError(
            f"{name} ({distribution} {spread}) must be below 1 (a relative change of -100 % "
            f"zeroes or flips it); got {v:g}",
            argument=name,
        )
    return v


@dataclass(frozen=True)
class PlantUncertainty:
    """Relative uncertainty of the scenario, sampled by :func:`robustness_study`.

    Each entry ``X_ij`` becomes ``X_ij (1 + delta_ij)`` with independent
    ``delta_ij`` uniform on ``[-r, r]`` (``distribution="uniform"``) or
    normal with standard deviation ``r`` (``"normal"``); zero entries stay zero.
    ``actuator``, ``period`` and ``disturbance``, which a change of -100 % would
    zero or flip (a negative delay, a reversed actuator), need ``r < 1`` with
    either distribution, and their normal deltas are truncated to
    ``(-1, 1)``: a draw outside is redrawn (from the sample's own stream, so
    still reproducible), i.e. they follow the normal conditioned on
    ``|delta| < 1``. ``A``, ``B1`` and ``AS`` entries take any ``r``.

    Parameters
    ----------
    A, B1, AS : float
        Relative uncertainty of every entry of the matrix.
    actuator : float
        Relative gain error of each actuator: column ``j`` of ``B1`` scaled by
        ``1 + delta_j`` (on top of ``B1``).
    period : float
        Relative error of the MRC delay-line length ``P``.
    disturbance : float
        Relative amplitude error of each disturbance channel.
    disturbances : tuple of Signal
        Alternative disturbance scenarios ``wd(t)``; each sample picks one
        uniformly (then scales it). Empty: the scenario's own.
    distribution : {"uniform", "normal"}

    Raises
    ------
    InputError
        Negative or non-finite values, ``actuator``/``period``/``disturbance``
        of 1 or more, disturbances that are not Signals.

    Examples
    --------
    >>> PlantUncertainty(actuator=0.02, period=0.01).actuator
    0.02
    """

    A: float = 0.0
    B1: float = 0.0
    AS: float = 0.0
    actuator: float = 0.0
    period: float = 0.0
    disturbance: float = 0.0
    disturbances: tuple = ()
    distribution: str = "uniform"

    def __post_init__(self):
        if self.distribution not in _DISTRIBUTIONS:
            raise InputError(
                f"distribution must be one of {_DISTRIBUTIONS}; got {self.distribution!r}",
                argument="distribution",
            )
        for name in ("A", "B1", "AS"):
            object.__setattr__(
                self, name, _relative(name, getattr(self, name), self.distribution, below_one=False)
            )
        for name in _BOUNDED:
            object.__setattr__(
                self, name, _relative(name, getattr(self, name), self.distribution, below_one=True)
            )
        if isinstance(self.disturbances, (str, Signal)):
            raise InputError("disturbances must be a tuple of Signals", argument="disturbances")
        alts = tuple(self.disturbances)
        if not all(isinstance(s, Signal) for s in alts):
            raise InputError("disturbances must be a tuple of Signals", argument="disturbances")
        object.__setattr__(self, "disturbances", alts)


def _draw(
    rng: np.random.Generator, r: float, shape, distribution: str, *, bounded: bool = False
) -> np.ndarray:
    if distribution == "uniform":
        return rng.uniform(-r, r, size=shape)
    out = rng.normal(0.0, r, size=shape)
    if bounded:  # truncated to (-1, 1); r < 1, so each redraw succeeds with p > 0.68
        bad = np.abs(out) >= 1.0
        while np.any(bad):
            out[bad] = rng.normal(0.0, r, size=int(bad.sum()))
            bad = np.abs(out) >= 1.0
    return out


def sample_perturbation(
    uncertainty: PlantUncertainty, scenario: Scenario, seed: np.random.SeedSequence
) -> dict[str, np.ndarray]:
    """The relative perturbation of one sample (every key drawn, zero-width ones are 0).

    Parameters
    ----------
    uncertainty : PlantUncertainty
    scenario : Scenario
        Gives the shapes.
    seed : numpy.random.SeedSequence
        The sample's perturbation seed.

    Returns
    -------
    dict
        ``A`` (n, n), ``B1`` (n, m), ``AS`` (n, n), ``actuator`` (m,),
        ``period`` (1,), ``disturbance`` (p,) relative changes ``delta`` and
        ``choice`` (1,), the index of the disturbance scenario (-1: the
        scenario's own). ``actuator``, ``period`` and ``disturbance`` lie in
        ``(-1, 1)`` (see :class:`PlantUncertainty`).
    """
    u, plant = uncertainty, scenario.plant
    rng = np.random.Generator(np.random.PCG64(seed))
    d = u.distribution
    n, m, p = plant.n, plant.m, plant.p
    out = {
        "A": _draw(rng, u.A, (n, n), d),
        "B1": _draw(rng, u.B1, (n, m), d),
        "AS": _draw(rng, u.AS, (n, n), d),
        "actuator": _draw(rng, u.actuator, (m,), d, bounded=True),
        "period": _draw(rng, u.period, (1,), d, bounded=True),
        "disturbance": _draw(rng, u.disturbance, (p,), d, bounded=True),
    }
    choice = int(rng.integers(len(u.disturbances))) if u.disturbances else -1
    out["choice"] = np.array([choice])
    return out


def perturbed_scenario(
    scenario: Scenario, uncertainty: PlantUncertainty, delta: dict[str, np.ndarray]
) -> Scenario:
    """``scenario`` with the relative changes ``delta`` (from :func:`sample_perturbation`).

    Parameters
    ----------
    scenario : Scenario
    uncertainty : PlantUncertainty
        Gives the alternative disturbances ``delta["choice"]`` refers to.
    delta : dict
        Relative changes per key.

    Returns
    -------
    Scenario
        Same type as ``scenario`` (``dataclasses.replace``); ``B2`` and ``C``
        unchanged.

    Raises
    ------
    InputError, DimensionError
        The perturbed plant is invalid (e.g. ``B1`` lost rank, ``P <= 0``).
    """
    plant = scenario.plant
    assert plant.AS is not None and plant.B2 is not None  # filled in by StochasticPlant
    B1 = plant.B1 * (1.0 + delta["B1"]) * (1.0 + delta["actuator"])[None, :]
    new_plant = StochasticPlant(
        A=plant.A * (1.0 + delta["A"]),
        B1=B1,
        C=plant.C,
        B2=plant.B2,
        AS=plant.AS * (1.0 + delta["AS"]),
        nonlinearity=plant.nonlinearity,
        name=plant.name,
    )
    mrc = MRC(
        period=scenario.mrc.period * (1.0 + float(delta["period"][0])), cutoff=scenario.mrc.wm
    )
    choice = int(delta["choice"][0])
    base = scenario.disturbance if choice < 0 else uncertainty.disturbances[choice]
    assert isinstance(base, Signal)  # Scenario turns it into one
    disturbance = ScaledSignal(base, 1.0 + delta["disturbance"])
    return dataclasses.replace(scenario, plant=new_plant, mrc=mrc, disturbance=disturbance)


@dataclass(frozen=True, eq=False)
class _StudyJob:
    """What every robustness task needs (picklable)."""

    scenario: Scenario
    gains: Gains
    uncertainty: PlantUncertainty
    eid: bool
    entropy: Any
    spawn_key: tuple
    simulate: dict  # keyword arguments of simulate_ensemble
    windows: tuple
    simulate_stable: bool
    spectrum: str
    max_nodes: int


def _sample_seeds(job: _StudyJob, i: int) -> tuple[np.random.SeedSequence, ...]:
    return tuple(
        np.random.SeedSequence(job.entropy, spawn_key=(*job.spawn_key, i, j)) for j in (0, 1)
    )


def mismatched_system(
    scenario: Scenario,
    gains: Gains,
    uncertainty: PlantUncertainty,
    delta: dict[str, np.ndarray],
    *,
    eid: bool = True,
) -> LinearDelaySDE:
    """The loop of a perturbed plant under the controller designed for the nominal one.

    The plant rows of the simulator's state equation (``dx = ...``, the first
    ``n`` rows, and the diffusion) come from the perturbed plant; the
    observer, the EID estimator and filter keep the nominal ``A``, ``B1``
    (their model); the MRC's delay line ``P`` and the disturbance are the
    perturbed ones (they belong to the loop as run).

    Parameters
    ----------
    scenario, gains : the nominal loop
    uncertainty, delta : see :func:`perturbed_scenario`
    eid : bool

    Returns
    -------
    LinearDelaySDE
        Its delay system is ``dz/dt = M z + Bd Cy z(t - P)`` (+ inputs).
    """
    true = perturbed_scenario(scenario, uncertainty, delta)
    model = dataclasses.replace(scenario, mrc=true.mrc, disturbance=true.disturbance)
    plant_sys = eid_mrc_system(true, gains, eid=eid)
    loop = eid_mrc_system(model, gains, eid=eid)
    n = scenario.plant.n
    M, Bg = loop.M.copy(), loop.Bg.copy()
    M[:n], Bg[:n] = plant_sys.M[:n], plant_sys.Bg[:n]
    return dataclasses.replace(loop, M=M, Bg=Bg, S=plant_sys.S)


def _evaluate(
    job: _StudyJob, delta: dict, noise_seed
) -> tuple[float, bool, bool, int, np.ndarray, np.ndarray]:
    """Stability and performance of one perturbed loop."""
    system = mismatched_system(job.scenario, job.gains, job.uncertainty, delta, eid=job.eid)
    assert system.Bd is not None and system.Cy is not None and system.delay is not None
    Ad = system.Bd @ system.Cy
    independent = bool(delay_independent_check_matrices(system.M, Ad).stable_for_all_delays)
    abscissa, converged, left_of_axis = math.nan, True, False
    if job.spectrum == "all" or not independent:
        sp = delay_spectrum_matrices(
            system.M, Ad, system.delay, count=2, strict=False, max_nodes=job.max_nodes
        )
        abscissa, converged, left_of_axis = float(sp.abscissa), bool(sp.converged), sp.is_stable
    k, nw = int(job.scenario.mrc.channels or 1), len(job.windows)
    rms, peak = np.full((nw, k), np.inf), np.full((nw, k), np.inf)
    if not (independent or left_of_axis):
        return abscissa, converged, independent, 1, rms, peak
    if job.simulate_stable and nw:
        opts = run_options(seed=noise_seed, **job.simulate)
        try:
            st = system_statistics(system, opts, windows=job.windows, window_fields=("e",))
        except ConvergenceError:
            return abscissa, converged, independent, 2, rms, peak
        rms = np.sqrt((st.rms["e"] ** 2).mean(axis=1))  # pooled over the sample's paths
        peak = st.peak["e"].max(axis=1)
    return abscissa, converged, independent, 0, rms, peak


def _robustness_block(job: _StudyJob, bounds: tuple[int, int]) -> dict:
    """One task: samples ``bounds[0] .. bounds[1]-1``, reduced to a few arrays each."""
    rows: dict[str, list] = {}
    for i in range(*bounds):
        pert_seed, noise_seed = _sample_seeds(job, i)
        delta = sample_perturbation(job.uncertainty, job.scenario, pert_seed)
        abscissa, converged, independent, status, rms, peak = _evaluate(job, delta, noise_seed)
        values = {
            **{f"delta_{k}": v for k, v in delta.items()},
            "abscissa": abscissa,
            "converged": converged,
            "delay_independent": independent,
            "status": status,
            "rms": rms,
            "peak": peak,
        }
        for key, v in values.items():
            rows.setdefault(key, []).append(v)
    return {key: np.array(v) for key, v in rows.items()}


@dataclass(frozen=True, eq=False)
class RobustnessResult:
    """Outcome of :func:`robustness_study`.

    Attributes
    ----------
    n_samples : int
    abscissa : ndarray (S,)
        Spectral abscissa of each perturbed delay loop (stable iff below 0 by
        more than the spectrum's accuracy:
        :attr:`~eidmrc_toolbox.spectrum.DelaySpectrum.is_stable`);
        ``nan`` where it was not computed (``spectrum="uncertified"`` and the
        sample certified stable for every delay).
    converged : ndarray of bool (S,)
        Whether the spectrum computation converged for the sample.
    delay_independent : ndarray of bool (S,)
        Whether the small-gain test certifies stability for every delay.
    status : ndarray of str (S,)
        ``"stable"``, ``"unstable"`` or ``"diverged"`` (stable roots, but the
        simulation with the nonlinearity blew up).
    rms, peak : ndarray (S, n_windows, k)
        Per sample and window: RMS (pooled over the sample's noise paths) and
        peak ``|e|``; ``inf`` for samples that are not stable.
    cost : ndarray (S,)
        ``max`` of ``rms`` over windows and channels (``inf`` if not stable).
    windows : tuple of (float, float)
    delta : dict of str -> ndarray (S, ...)
        The sampled relative changes (see :func:`sample_perturbation`).
    nominal : dict
        The unperturbed loop: ``abscissa``, ``rms`` (n_windows, k), ``cost``.
    uncertainty : PlantUncertainty
    seed_entropy : int or sequence of int
        ``SeedSequence(seed_entropy)`` reproduces the study.
    """

    n_samples: int
    abscissa: np.ndarray
    converged: np.ndarray
    delay_independent: np.ndarray
    status: np.ndarray
    rms: np.ndarray
    peak: np.ndarray
    cost: np.ndarray
    windows: tuple
    delta: dict
    nominal: dict
    uncertainty: PlantUncertainty
    seed_entropy: object = field(default=None)

    @property
    def stable(self) -> np.ndarray:
        """``status == "stable"``."""
        return self.status == "stable"

    @property
    def probability_stable(self) -> float:
        """Fraction of stable samples."""
        return float(self.stable.mean())

    def stability_interval(self, confidence: float = 0.95) -> tuple[float, float]:
        """Wilson score interval for the probability of stability.

        Parameters
        ----------
        confidence : float
            In ``(0, 1)``.

        Returns
        -------
        (float, float)
        """
        from scipy.stats import norm

        if not 0 < confidence < 1:
            raise InputError(
                f"confidence must be in (0, 1); got {confidence!r}", argument="confidence"
            )
        n, p = self.n_samples, self.probability_stable
        z = float(norm.ppf(0.5 + confidence / 2))
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return max(0.0, centre - half), min(1.0, centre + half)

    def cost_quantiles(self, levels=(0.5, 0.9, 0.99)) -> np.ndarray:
        """Quantiles of ``cost`` over all samples (unstable ones count as ``inf``).

        Parameters
        ----------
        levels : sequence of float in [0, 1]

        Returns
        -------
        ndarray
            Sample values (``method="inverted_cdf"``: no interpolation, so an
            ``inf`` quantile means that more than ``1 - level`` of the samples
            are not stable).
        """
        q = np.asarray(levels, dtype=float)
        if q.ndim != 1 or not np.all((q >= 0) & (q <= 1)):
            raise InputError(f"levels must be values in [0, 1]; got {levels!r}", argument="levels")
        return np.quantile(self.cost, q, method="inverted_cdf")

    def worst(self, count: int = 5) -> list[dict]:
        """The ``count`` worst samples: highest cost, ties broken by the abscissa.

        Parameters
        ----------
        count : int

        Returns
        -------
        list of dict
            ``index``, ``status``, ``abscissa``, ``cost`` and the sample's
            ``delta`` (lists, JSON-friendly).
        """
        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise InputError(f"count must be a positive int; got {count!r}", argument="count")
        order = np.lexsort((-np.nan_to_num(self.abscissa, nan=-np.inf), -self.cost))[: int(count)]
        return [
            {
                "index": int(i),
                "status": str(self.status[i]),
                "abscissa": float(self.abscissa[i]),
                "cost": float(self.cost[i]),
                "delta": {k: v[i].tolist() for k, v in self.delta.items()},
            }
            for i in order
        ]

    def summary(self, levels=(0.5, 0.9, 0.99)) -> dict:
        """JSON-ready digest: probability of stability, interval, cost quantiles, worst five.

        Strict JSON (``json.dumps(..., allow_nan=False)`` works): a non-finite
        float (the ``inf`` cost of an unstable sample, a ``nan`` abscissa not
        computed) is the string ``"inf"`` or ``"nan"``, as in
        :meth:`~eidmrc_toolbox.design.DesignResult.summary`.
        """
        lo, hi = self.stability_interval()
        return json_ready(
            {
                "n_samples": self.n_samples,
                "probability_stable": self.probability_stable,
                "stability_interval_95": [lo, hi],
                "delay_independent_fraction": float(self.delay_independent.mean()),
                "cost_quantiles": dict(
                    zip([str(x) for x in levels], self.cost_quantiles(levels).tolist(), strict=True)
                ),
                "nominal": {k: np.asarray(v).tolist() for k, v in self.nominal.items()},
                "worst": self.worst(min(5, self.n_samples)),
                "seed_entropy": str(self.seed_entropy),
            }
        )

    def __repr__(self) -> str:
        lo, hi = self.stability_interval()
        med = self.cost_quantiles((0.5,))[0]
        return (
            f"RobustnessResult({self.n_samples} samples, P(stable) = "
            f"{self.probability_stable:.3f} [{lo:.3f}, {hi:.3f}], median cost {med:.4g})"
        )


def robustness_study(
    scenario: Scenario,
    gains: Gains,
    uncertainty: PlantUncertainty,
    *,
    n_samples: int = 200,
    seed=None,
    eid: bool = True,
    windows=(),
    t_final: float | None = None,
    dt: float = 1e-3,
    paths_per_sample: int = 1,
    method: str = "exponential",
    noise: bool = True,
    engine: str = "auto",
    simulate_stable: bool = True,
    spectrum: str = "uncertified",
    max_nodes: int = 300,
    block_size: int = 25,
    executor=None,
    checkpoint=None,
    resume: bool = False,
    progress=None,
) -> RobustnessResult:
    """Probability of stability and tracking performance of ``gains`` under plant uncertainty.

    Parameters
    ----------
    scenario : Scenario
        The nominal loop.
    gains : Gains
        Fixed controller (e.g. the paper's, or a ``design_eid_mrc`` result's).
    uncertainty : PlantUncertainty
    n_samples : int
        Monte Carlo samples of the plant.
    seed : int, numpy.random.SeedSequence or None
        Root seed (see the module notes for the per-sample seeds).
    eid : bool
        Loop with or without EID compensation.
    windows : sequence of (start, stop)
        Windows of the RMS/peak tracking error; empty: stability only.
    t_final, dt, method, noise, engine : as for :func:`~eidmrc_toolbox.simulate.simulate_ensemble`
        Simulation of each stable sample (``t_final`` defaults to the scenario's).
    paths_per_sample : int
        Noise paths per sample.
    simulate_stable : bool
        ``False``: stability only, even with windows.
    spectrum : {"uncertified", "all"}
        Compute the rightmost roots only for samples the delay-independent
        (small-gain) test does not certify — a certified sample is stable for
        every delay and its ``abscissa`` is ``nan`` — or for every sample
        (slower: perturbed loops can need hundreds of Chebyshev nodes).
    max_nodes : int
        Cap on the spectral discretisation; a sample that needs more is
        reported with ``converged=False``.
    block_size : int
        Samples per task.
    executor, checkpoint, resume, progress
        As for :func:`~eidmrc_toolbox.studies.ensembles.run_ensemble`.

    Returns
    -------
    RobustnessResult

    Raises
    ------
    InputError, DimensionError
        Invalid arguments, a perturbation that makes the plant invalid, or a
        checkpoint folder holding a different study.
    WorkerLostError
        Workers died beyond the retries.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> res = robustness_study(ex, ex.paper_gains, PlantUncertainty(period=0.05),
    ...                        n_samples=4, seed=1)
    >>> res.probability_stable
    1.0
    """
    if not isinstance(scenario, Scenario):
        raise InputError(
            f"scenario must be a Scenario; got {type(scenario).__name__}", argument="scenario"
        )
    if not isinstance(gains, Gains):
        raise InputError(f"gains must be a Gains; got {type(gains).__name__}", argument="gains")
    if not isinstance(uncertainty, PlantUncertainty):
        raise InputError(
            f"uncertainty must be a PlantUncertainty; got {type(uncertainty).__name__}",
            argument="uncertainty",
        )
    if spectrum not in ("uncertified", "all"):
        raise InputError(
            f"spectrum must be 'uncertified' or 'all'; got {spectrum!r}", argument="spectrum"
        )
    if (
        isinstance(max_nodes, bool)
        or not isinstance(max_nodes, (int, np.integer))
        or max_nodes < 32
    ):
        raise InputError(f"max_nodes must be an int >= 32; got {max_nodes!r}", argument="max_nodes")
    for name, flag in (("eid", eid), ("simulate_stable", simulate_stable)):
        if not isinstance(flag, (bool, np.bool_)):
            raise InputError(f"{name} must be a bool; got {flag!r}", argument=name)
    for name, value in (
        ("n_samples", n_samples),
        ("block_size", block_size),
        ("paths_per_sample", paths_per_sample),
    ):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise InputError(f"{name} must be a positive int; got {value!r}", argument=name)
    t_final = scenario.t_final if t_final is None else t_final
    opts = run_options(
        dt=dt,
        t_final=t_final,
        method=method,
        n_paths=n_samples,
        seed=seed,
        chunk_size=block_size,
        noise=noise,
        engine=engine,
    )
    wins = check_windows(windows, opts)
    job = _StudyJob(
        scenario=scenario,
        gains=gains,
        uncertainty=uncertainty,
        eid=bool(eid),
        entropy=opts.seed.entropy,
        spawn_key=tuple(opts.seed.spawn_key),
        simulate=dict(
            t_final=t_final,
            dt=opts.dt,
            method=method,
            noise=opts.noise,
            engine=opts.engine,
            n_paths=int(paths_per_sample),
            record_every=opts.n_steps,
            chunk_size=int(paths_per_sample),
        ),
        windows=wins,
        simulate_stable=bool(simulate_stable),
        spectrum=spectrum,
        max_nodes=int(max_nodes),
    )
    bounds = block_bounds(opts.n_paths, opts.chunk_size)
    blocks = _run_blocks(
        _robustness_block,
        job,
        bounds,
        executor=executor,
        checkpoint=checkpoint,
        resume=resume,
        progress=progress,
        manifest={
            "kind": "robustness",
            "seed_entropy": str(opts.seed_entropy),
            "options": {
                "n_samples": opts.n_paths,
                "block_size": opts.chunk_size,
                "windows": [list(w) for w in wins],
                **job.simulate,
                "uncertainty": repr(uncertainty),
            },
            "fingerprint": fingerprint(job, bounds),
        },
    )
    data = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    nominal_delta = {k: np.zeros_like(v[0]) for k, v in data.items() if k.startswith("delta_")}
    nominal_delta = {k.removeprefix("delta_"): v for k, v in nominal_delta.items()}
    nominal_delta["choice"] = np.array([-1])
    nom = _evaluate(job, nominal_delta, _sample_seeds(job, 0)[1])  # sample 0's noise: paired
    cost = data["rms"].max(axis=(1, 2)) if wins else np.where(data["status"] == 0, 0.0, np.inf)
    return RobustnessResult(
        n_samples=opts.n_paths,
        abscissa=data["abscissa"],
        converged=data["converged"].astype(bool),
        delay_independent=data["delay_independent"].astype(bool),
        status=np.array(STATUS)[data["status"]],
        rms=data["rms"],
        peak=data["peak"],
        cost=cost,
        windows=wins,
        delta={k.removeprefix("delta_"): v for k, v in data.items() if k.startswith("delta_")},
        nominal={
            "abscissa": nom[0],
            "rms": nom[4],
            "cost": float(nom[4].max()) if wins else (0.0 if nom[3] == 0 else math.inf),
        },
        uncertainty=uncertainty,
        seed_entropy=opts.seed_entropy,
    )

"""``design_eid_mrc``: gains from the LMIs of Theorem 3.1, verified without the solver.

The LMIs and their derivation are in :mod:`eidmrc_toolbox.lmi`. This module
checks that the problem can be feasible at all, solves it, extracts the gains
(18), and verifies them independently: it rebuilds the closed loop (14) from the
gains with :func:`~eidmrc_toolbox.closed_loop.closed_loop`, recomputes the
formulation's LMI in numpy with the solver's certificate, and computes the
delay spectrum. A design that fails verification is never returned as a
success.

Like the paper, the LMIs take ``Hf = 0`` (the nonlinearity is part of the
lumped disturbance). When the plant's ``Hf`` is linear, verification also checks
the loop as simulated, ``closed_loop(..., hf="linear")``, and fails if it is
unstable; a general ``Hf`` is only noted (:func:`design_eid_mrc`, Notes).

What each formulation guarantees
--------------------------------
``exact``
    The certificate ``(X~, Y~)`` makes the Lyapunov-Krasovskii functional (19)
    decrease: the loop is mean-square asymptotically stable (and, for its
    deterministic part, stable for every delay, with ``Re s <= -decay_rate``).
    Verification recomputes exactly this LMI from the rebuilt loop.
``paper``
    Theorem 3.1 as printed (typos fixed). Its LMI lacks ``X~ Qb X~`` and so
    proves nothing by itself; (15) as printed constrains nothing. The
    verification therefore also asks an *analysis* LMI (gains fixed, full
    ``Pb`` and ``Qb``, :func:`~eidmrc_toolbox.lmi.mean_square_lmi`) for a
    mean-square certificate and requires a stable delay spectrum. With the
    beta relaxation of (16) the extracted ``L = W2 X2^{-1}`` does not satisfy
    ``L C X~2 = W2 C`` exactly; the recomputed LMI uses the true loop and shows
    whether that matters.

The scalars ``sigma``, ``rho``, ``gamma`` only rescale the blocks of ``X~``
(``X~ = diag(sigma X1, rho X~2, X3, gamma X4)`` with free ``X_i``): they do not
change which gains are feasible, only where the solver lands (and the size of
the beta relaxation, which is written in ``X~2 = (rho X~2) / rho``).
"""

from __future__ import annotations

import dataclasses
import inspect
import numbers
import time
import warnings
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

from ._validation import as_positive_scalar
from .closed_loop import ClosedLoop, closed_loop
from .eid import EIDFilter
from .errors import ConvergenceError, InfeasibleDesignError, InputError, VerificationError
from .gains import Gains
from .lmi import (
    FORMULATIONS,
    STRUCTURES,
    DesignLMI,
    complete_certificate,
    decoupled_residual,
    lmi_matrix,
    mean_square_lmi,
    mean_square_matrix,
    reduced_indices,
)
from .mrc import MRC
from .plant import StochasticPlant
from .scenario import TRACKING_MODES, tracking_matrix
from .spectrum import delay_independent_check_matrices, delay_spectrum

__all__ = [
    "OBJECTIVES",
    "Certificate",
    "DesignResult",
    "LoopStability",
    "SolverInfo",
    "Timings",
    "VerificationReport",
    "build_design_lmi",
    "check_structure",
    "design_eid_mrc",
    "design_options",
    "finish_design",
    "sdp_solvers",
    "verify_design",
]

OBJECTIVES = ("feasibility", "min_gain")
_OK = ("optimal",)
_AUTO_SPECTRUM = 400  # largest generator size N + k M that spectrum="auto" computes


# ---------------------------------------------------------------------------
# results


@dataclass(frozen=True)
class SolverInfo:
    """What the solver reported.

    Attributes
    ----------
    solver : str
    status : str
        cvxpy status of the returned solve (``"optimal"``).
    solve_time : float
        Solver-reported time of the returned solve (s), ``problem.solver_stats.solve_time``.
    num_iters : int or None
    lmi_dimension : int
        Size of the (reduced) main LMI.
    num_variables : int
        Scalar decision variables.
    num_solves : int
        Solves performed (more than one for ``objective="min_gain"``).
    gain_scale : float or None
        ``min_gain``: the factor ``kappa`` of the caps ``kappa * gain_weights``
        at the returned design.
    """

    solver: str
    status: str
    solve_time: float | None
    num_iters: int | None
    lmi_dimension: int
    num_variables: int
    num_solves: int = 1
    gain_scale: float | None = None


@dataclass(frozen=True)
class Timings:
    """Wall-clock seconds of the three stages."""

    build: float
    solve: float
    verify: float

    @property
    def total(self) -> float:
        return self.build + self.solve + self.verify


@dataclass(frozen=True, eq=False)
class Certificate:
    """The solver's certificate.

    Attributes
    ----------
    X_tilde, Y_tilde : ndarray (N, N)
        ``X~ = Pb^{-1}`` and ``Y~ = Qb^{-1}`` (block diagonal). ``Y1..Y3`` are
        completed as in :func:`~eidmrc_toolbox.lmi.complete_certificate`
        (``exact``) or set to ``X~i`` (``paper``, where they are free).
    blocks : dict of str -> ndarray
        The decision variables (``X1``, ``Xt2`` = ``X~2``, ``X2``, ``X3``, ``X4``,
        ``Y4``, ``W1``, ``W2``, ``W3``, ``G4`` when there is noise, ...).
    """

    X_tilde: np.ndarray
    Y_tilde: np.ndarray
    blocks: dict = field(default_factory=dict)

    @property
    def P_bar(self) -> np.ndarray:
        """``Pb = X~^{-1}`` of the functional (19)."""
        return np.linalg.inv(self.X_tilde)

    @property
    def Q_bar(self) -> np.ndarray:
        """``Qb = Y~^{-1}`` of the functional (19)."""
        return np.linalg.inv(self.Y_tilde)


@dataclass(frozen=True)
class LoopStability:
    """Deterministic stability evidence for one delay loop (see :func:`verify_design`).

    Attributes
    ----------
    spectral_abscissa : float or None
        Rightmost root at the actual period when the spectrum converged, else ``None``.
    spectral_abscissa_estimate : float or None
        Rightmost root of the computed discretisation, converged or not
        (``None`` when the spectrum was skipped).
    spectrum_converged : bool
    delay_independent : bool
        Stable for every delay (:func:`~eidmrc_toolbox.spectrum.delay_independent_check`
        on the loop shifted by ``shift``).
    delay_independent_peak : float
    shift : float
        The decay rate the delay-independent check was shifted by.
    """

    spectral_abscissa: float | None
    spectral_abscissa_estimate: float | None
    spectrum_converged: bool
    delay_independent: bool
    delay_independent_peak: float
    shift: float = 0.0


@dataclass(frozen=True)
class VerificationReport:
    """Solver-independent checks of a design (see :func:`verify_design`).

    Attributes
    ----------
    passed : bool
    reasons : tuple of str
        Why it failed (empty when it passed).
    notes : tuple of str
        Informative remarks.
    formulation : str
    lmi_max_eig : float
        Largest eigenvalue of the formulation's LMI, rebuilt in numpy from the
        closed loop of the extracted gains (the rows the lossless reductions
        keep; must be ``<= -margin / 2``).
    exact_lmi_max_eig : float
        The same for the exact LMI (E) with this certificate (for ``paper`` a
        measure of what its certificate misses).
    margin : float
    certificate_min_eig : float
        Smallest eigenvalue over ``X1, X~2, X3, X4, Y4`` (must be positive).
    derivation_residual : float
        ``||(Ahat X~ + X~ Ahat')_numpy - (solver block)|| / ||.||``: zero up to
        rounding when ``L C X~2 = W2 C`` holds (SVD structure).
    structure_residual : float
        ``||C X~2 - X2 C|| / ||C X~2||``.
    decoupled_residual : float
        Coupling of the rows the reductions drop (zero by structure).
    spectral_abscissa : float or None
        Rightmost root of the delay loop at the actual period, only when the
        spectrum converged (``None`` when it was not computed or did not
        converge within ``spectrum_max_nodes``).
    spectral_abscissa_estimate : float or None
        The rightmost root of the discretisation that was computed, converged
        or not (``None`` when the spectrum was skipped). Unconverged, it can
        miss roots at high frequency and is *not* an upper bound.
    spectrum_converged : bool
    delay_independent : bool
        :func:`~eidmrc_toolbox.spectrum.delay_independent_check` on the loop
        shifted by ``decay_rate`` (stable for every delay, ``Re s < -decay_rate``).
    delay_independent_peak : float
    mean_square_certified : bool
    mean_square_source : str
        ``"design certificate"``, ``"analysis LMI"`` or ``"none"``.
    decay_rate : float
    hf_model : {"none", "linear", "general"}
        The plant's nonlinearity: none, a linear ``Hf = H x``
        (:class:`~eidmrc_toolbox.plant.LinearStateCoupling`, checked in
        ``hf_loop``), or a general callable (not checked: the certificate
        assumes ``Hf = 0``, noted in ``notes``).
    hf_loop : LoopStability or None
        Stability of the loop as simulated with the linear ``Hf``
        (``closed_loop(..., hf="linear")``); ``None`` unless ``hf_model="linear"``.
    """

    passed: bool
    reasons: tuple
    notes: tuple
    formulation: str
    lmi_max_eig: float
    exact_lmi_max_eig: float
    margin: float
    certificate_min_eig: float
    derivation_residual: float
    structure_residual: float
    decoupled_residual: float
    spectral_abscissa: float | None
    spectral_abscissa_estimate: float | None
    spectrum_converged: bool
    delay_independent: bool
    delay_independent_peak: float
    mean_square_certified: bool
    mean_square_source: str
    decay_rate: float
    hf_model: str = "none"
    hf_loop: LoopStability | None = None


@dataclass(frozen=True, eq=False)
class DesignResult:
    """A design: gains, certificate, solver statistics, timings and verification.

    Attributes
    ----------
    gains : Gains
    closed_loop : ClosedLoop
        Rebuilt from ``gains``.
    certificate : Certificate
    verification : VerificationReport or None
        ``None`` when ``verify=False``.
    solver : SolverInfo
    timings : Timings
    status : {"verified", "unverified", "failed"}
        ``"failed"`` only with ``raise_on_failure=False``.
    options : dict
        The design options used (formulation, structure, objective, scalars, ...).
    """

    gains: Gains
    closed_loop: ClosedLoop
    certificate: Certificate
    verification: VerificationReport | None
    solver: SolverInfo
    timings: Timings
    status: str
    options: dict

    @property
    def Ko(self) -> np.ndarray:
        return self.gains.Ko

    @property
    def Km(self) -> np.ndarray:
        return self.gains.Km

    @property
    def L(self) -> np.ndarray:
        return self.gains.L

    @property
    def success(self) -> bool:
        """``True`` only for a verified design."""
        return self.status == "verified"

    def summary(self) -> dict:
        """JSON-ready digest: status, gains, gain norms, solver, timings, verification.

        Strict JSON (``json.dumps(..., allow_nan=False)`` works): non-finite
        numbers, e.g. the delay-independent peak of a loop whose ``A`` is not
        Hurwitz, become the strings ``"inf"``, ``"-inf"``, ``"nan"``. The
        verification's ``spectral_abscissa`` is ``None`` unless the spectrum
        converged; ``spectral_abscissa_estimate`` holds the computed value.
        """
        out = {
            "status": self.status,
            "gains": self.gains.as_dict(),
            "gain_norms": {
                k: float(np.linalg.norm(getattr(self, k), 2)) for k in ("Ko", "Km", "L")
            },
            "options": dict(self.options),
            "solver": dataclasses.asdict(self.solver),
            "timings": {**dataclasses.asdict(self.timings), "total": self.timings.total},
        }
        if self.verification is not None:
            out["verification"] = dataclasses.asdict(self.verification)
        return _json_ready(out)


def _json_ready(value):
    """Tuples to lists, non-finite floats to strings, recursively."""
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return str(value)
    return value


# ---------------------------------------------------------------------------
# checks before solving


def sdp_solvers() -> list[str]:
    """Installed cvxpy solvers that accept semidefinite constraints."""
    from cvxpy.reductions.solvers.defines import SOLVER_MAP_CONIC

    out = []
    for name in cp.installed_solvers():
        cls = SOLVER_MAP_CONIC.get(name)
        if cls is not None and any(
            c.__name__ in ("PSD", "SvecPSD") for c in cls.SUPPORTED_CONSTRAINTS
        ):
            out.append(name)
    return out


def _uncontrollable_modes(A, B, threshold: float) -> np.ndarray:
    """Eigenvalues with ``Re >= threshold`` that fail the PBH rank test for ``(A, B)``."""
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        if lam.real < threshold:
            continue
        M = np.hstack([lam * np.eye(n) - A, B])
        s = np.linalg.svd(M, compute_uv=False)
        if s[-1] <= 1e-9 * max(1.0, s[0]):
            bad.append(lam)
    return np.array(bad)


def check_structure(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    *,
    tracking: str = "state",
    formulation: str = "exact",
    decay_rate: float = 0.0,
) -> None:
    """Raise :class:`InfeasibleDesignError` (``status="structural"``) for a hopeless problem.

    Parameters
    ----------
    plant : StochasticPlant
        The plant ``(A, B1, C, ...)``.
    mrc : MRC
        The modified repetitive controller. Not inspected by these checks: the
        ``k`` of the rank check is the row count of the tracking matrix
        (``mrc.channels`` in a loop whose dimensions fit).
    eid : EIDFilter
        The EID filter; ``Ae + Be Ce`` must be Hurwitz.
    tracking : {"state", "output"}
        Tracking mode, which selects ``T`` (identity or ``C``).
    formulation : {"exact", "paper"}
        The rank condition on ``T B1`` is checked for ``"exact"`` only.
    decay_rate : float
        ``alpha >= 0``: modes with ``Re >= -alpha`` must be stabilisable,
        detectable, and the EID loop must decay faster than ``e^{-alpha t}``.

    Returns
    -------
    None

    Raises
    ------
    InfeasibleDesignError
        With ``status="structural"`` and a ``hint``, when one of the checks
        below fails.
    InputError
        ``tracking`` is not ``"state"`` or ``"output"``.

    Notes
    -----
    Checks, each necessary for the LMIs to be feasible:

    * ``Ae + Be Ce`` is Hurwitz with all real parts below ``-decay_rate``: its
      block of ``Ahat X~ + X~ Ahat'`` involves no gain.
    * ``(A, B1)`` stabilisable and ``(C, A)`` detectable (modes with
      ``Re >= -decay_rate``): ``A + B1 Ko`` and ``A - L C`` are diagonal blocks.
    * exact formulation: ``rank(T B1) = k`` (``rank(B1) = n`` for state
      tracking, ``rank(C B1) = q`` for output tracking); see the proof in
      :mod:`eidmrc_toolbox.lmi`.

    Examples
    --------
    A single input cannot serve two MRC channels in state tracking:

    >>> from eidmrc_toolbox import MRC, EIDFilter, StochasticPlant
    >>> plant = StochasticPlant(A=[[0.0, 1.0], [-1.0, -1.0]], B1=[[0.0], [1.0]],
    ...                         C=[[1.0, 0.0]])
    >>> eid = EIDFilter.first_order(20.0)
    >>> try:
    ...     check_structure(plant, MRC(1.0, 5.0, channels=2), eid)
    ... except InfeasibleDesignError as err:
    ...     print(err.status)
    structural
    """
    T = tracking_matrix(plant, tracking)
    Aeff = eid.Ae + eid.Be @ eid.Ce
    worst = float(np.linalg.eigvals(Aeff).real.max())
    if worst >= -decay_rate:
        raise InfeasibleDesignError(
            f"the EID loop matrix Ae + Be Ce has an eigenvalue with real part {worst:.4g}; "
            f"the LMI needs all below -decay_rate = {-decay_rate:.4g} (that block has no gain).",
            status="structural",
            hint="use a filter that decays inside the EID loop (e.g. "
            "EIDFilter.first_order(cutoff, leak=1.0): Ae + Be Ce = -leak I, so leak must "
            "exceed decay_rate) or lower decay_rate",
        )
    bad = _uncontrollable_modes(plant.A, plant.B1, -decay_rate)
    if bad.size:
        raise InfeasibleDesignError(
            f"(A, B1) has uncontrollable modes {np.round(bad, 6).tolist()} with real part "
            f">= {-decay_rate:.4g}; no Ko can move them.",
            status="structural",
            hint="the plant must be stabilisable (lower decay_rate)",
        )
    bad = _uncontrollable_modes(plant.A.T, plant.C.T, -decay_rate)
    if bad.size:
        raise InfeasibleDesignError(
            f"(C, A) has unobservable modes {np.round(bad, 6).tolist()} with real part "
            f">= {-decay_rate:.4g}; no observer gain L can move them.",
            status="structural",
            hint="the plant must be detectable (lower decay_rate)",
        )
    if formulation == "exact":
        TB = T @ plant.B1
        rank = int(np.linalg.matrix_rank(TB))
        if rank < T.shape[0]:
            what = "B1" if tracking == "state" else "C B1"
            raise InfeasibleDesignError(
                f"{what} has rank {rank} < {T.shape[0]} (the number of MRC channels): some "
                f"v != 0 has v' {what} = 0, and then the block of the exact LMI on xm, its "
                "delayed copy and its Q row cannot be negative definite (proof in "
                "eidmrc_toolbox.lmi): the delay-independent functional (19) cannot certify "
                "this loop.",
                status="structural",
                hint="state tracking needs rank(B1) = n and output tracking rank(C B1) = q "
                "(relative degree one); track fewer channels (tracking='output' with a "
                "suitable C) or add inputs",
            )


def _real_numbers(value) -> np.ndarray | None:
    """``value`` as a float array if it is a real number or an array of them, else ``None``.

    Strings, bools and other objects that numpy would silently convert are refused.
    """
    if isinstance(value, (str, bytes)):
        return None
    try:
        obj = np.asarray(value, dtype=object)
    except (TypeError, ValueError):
        return None
    if not all(
        isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in obj.flat
    ):
        return None
    return obj.astype(float)


def _positive_triple(name: str, value, sizes: tuple) -> tuple[float, float, float]:
    """Positive finite numbers, as many as one of ``sizes``; broadcast to three."""
    arr = _real_numbers(value)
    if arr is None or arr.ndim > 1 or arr.size not in sizes:
        count = " or ".join(str(k) for k in sizes)
        raise InputError(f"{name} must be {count} positive number(s); got {value!r}", argument=name)
    arr = np.broadcast_to(arr.reshape(-1), (3,))
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(f"{name} must be positive and finite; got {value!r}", argument=name)
    return tuple(float(b) for b in arr)


def _flag(name: str, value) -> bool:
    """A real bool (``numpy.bool_`` too): ``"no"`` or ``0`` must not pass as a flag."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be True or False; got {value!r}", argument=name)
    return bool(value)


def _validate(plant, mrc, eid, kw) -> dict:
    for key, cls in (("plant", StochasticPlant), ("mrc", MRC), ("eid", EIDFilter)):
        obj = {"plant": plant, "mrc": mrc, "eid": eid}[key]
        if not isinstance(obj, cls):
            raise InputError(
                f"{key} must be a {cls.__name__}; got {type(obj).__name__}", argument=key
            )
    out = dict(kw)
    for key in ("sigma", "rho", "gamma", "eps", "beta", "margin"):
        out[key] = as_positive_scalar(key, kw[key])
    out["decay_rate"] = as_positive_scalar("decay_rate", kw["decay_rate"], allow_zero=True)
    for key, allowed in (
        ("tracking", TRACKING_MODES),
        ("formulation", FORMULATIONS),
        ("objective", OBJECTIVES),
    ):
        if not isinstance(kw[key], str) or kw[key] not in allowed:
            raise InputError(f"{key} must be one of {allowed}; got {kw[key]!r}", argument=key)
    if kw["structure"] is None:
        out["structure"] = "svd" if kw["formulation"] == "exact" else "relaxed"
    elif not isinstance(kw["structure"], str) or kw["structure"] not in STRUCTURES:
        raise InputError(
            f"structure must be one of {STRUCTURES} or None; got {kw['structure']!r}",
            argument="structure",
        )
    solvers = sdp_solvers()
    if not isinstance(kw["solver"], str) or kw["solver"].upper() not in solvers:
        raise InputError(
            f"solver must be an installed SDP solver, one of {solvers}; got {kw['solver']!r}",
            argument="solver",
        )
    out["solver"] = kw["solver"].upper()
    opts = kw["solver_options"]
    if opts is not None and not isinstance(opts, dict):
        raise InputError(
            f"solver_options must be a dict; got {type(opts).__name__}", argument="solver_options"
        )
    opts = dict(opts or {})
    bad = [k for k in opts if not isinstance(k, str) or k == "solver"]
    if bad:
        raise InputError(
            f"solver_options keys must be option names other than 'solver' "
            f"(pass solver= itself); got {bad[0]!r}",
            argument="solver_options",
        )
    out["solver_options"] = opts
    out["gain_weights"] = _positive_triple("gain_weights", kw["gain_weights"], sizes=(3,))
    if kw["gain_bound"] is not None:
        out["gain_bound"] = _positive_triple("gain_bound", kw["gain_bound"], sizes=(1, 3))
    out["min_gain_rtol"] = as_positive_scalar("min_gain_rtol", kw["min_gain_rtol"])
    return out


# ---------------------------------------------------------------------------
# solving


def _hint(opts: dict) -> str:
    tips = ["lower the MRC cutoff (mrc.with_cutoff_scale(s) with s < 1, or select_cutoff)"]
    if opts["decay_rate"] > 0:
        tips.insert(0, f"lower decay_rate (now {opts['decay_rate']:g})")
    if opts.get("gain_bound") is not None:
        tips.insert(0, f"raise gain_bound (now {opts['gain_bound']})")
    if opts["structure"] == "relaxed":
        tips.append("use structure='svd' (exact C X~2 = X2 C) or a larger beta")
    if opts["formulation"] == "paper":
        tips.append("try formulation='exact'")
    return "; ".join(tips)


def _solve(lmi: DesignLMI, opts: dict) -> str:
    """Solve once; return the cvxpy status (solver failures become ``"solver_error"``)."""
    try:
        return lmi.solve(opts["solver"], **opts["solver_options"])
    except cp.error.SolverError:
        return "solver_error"
    except TypeError as exc:
        raise _options_error(exc, opts) from exc


def _options_error(exc: TypeError, opts: dict) -> Exception:
    """A solver's ``TypeError`` is the user's ``solver_options`` unless there were none."""
    if not opts["solver_options"]:
        return exc
    return InputError(
        f"solver_options {opts['solver_options']} rejected by {opts['solver']}: {exc}",
        argument="solver_options",
    )


def _raise_for(status: str, opts: dict, where: str = "") -> None:
    if status in _OK or (status == "optimal_inaccurate" and opts["accept_inaccurate"]):
        return
    if status.startswith("infeasible"):
        msg = f"the design LMIs are infeasible ({status}){where}."
        hint = _hint(opts)
    elif status.startswith("unbounded"):
        msg = f"the solver reports the design problem unbounded ({status}){where}."
        hint = "this should not happen for these LMIs: try another solver or check the data"
    elif status == "optimal_inaccurate":
        msg = f"the solver returned an inaccurate solution{where}."
        hint = (
            "tighten or change solver_options, try another solver, or pass "
            "accept_inaccurate=True to let verification decide"
        )
    else:
        msg = f"the solver failed ({status}){where}."
        hint = "try another solver (sdp_solvers()) or a larger margin; " + _hint(opts)
    raise InfeasibleDesignError(msg, status=status, hint=hint)


def _min_gain(lmi: DesignLMI, opts: dict) -> tuple[float, int]:
    """Smallest ``kappa`` (within ``min_gain_rtol``) with caps ``kappa * w`` feasible.

    Feasibility is monotone in ``kappa``; a decade search brackets it, then a
    bisection in ``log kappa`` narrows the bracket. The problem is compiled once
    (the caps are a cvxpy Parameter).
    """
    w = np.asarray(opts["gain_weights"])
    if opts.get("gain_bound") is not None:
        hi = float(np.max(np.asarray(opts["gain_bound"]) / w))
    else:
        hi = 1.0
    solves, lo, best = 0, None, None

    def feasible(kappa: float) -> bool:
        nonlocal solves
        lmi.set_gain_cap(kappa * w)
        solves += 1
        return _solve(lmi, opts) in _OK

    # bracket
    if feasible(hi):
        best = hi
        for _ in range(12):
            trial = best / 10.0
            if not feasible(trial):
                lo = trial
                break
            best = trial
        else:
            lo = best / 10.0
    else:
        lo = hi
        for _ in range(14):
            trial = lo * 10.0
            if feasible(trial):
                best = trial
                break
            lo = trial
        if best is None:
            raise InfeasibleDesignError(
                f"no gains with ||Ko||, ||Km||, ||L|| below {lo:.3g} * gain_weights satisfy "
                "the LMIs.",
                status="infeasible",
                hint=_hint(opts),
            )
    while best / lo > 1.0 + opts["min_gain_rtol"]:
        mid = float(np.sqrt(lo * best))
        if feasible(mid):
            best = mid
        else:
            lo = mid
    lmi.set_gain_cap(best * w)
    status = _solve(lmi, opts)
    solves += 1
    _raise_for(status, opts, " at the smallest gain bound found")
    return best, solves


# ---------------------------------------------------------------------------
# verification


def _certificate(lmi: DesignLMI, cl: ClosedLoop, formulation: str, delta: float) -> Certificate:
    blocks = {n: lmi.value(n) for n in lmi.variable_names()}
    Xt = lmi.x_tilde()
    if formulation == "exact":
        Yt = complete_certificate(cl, Xt, blocks["Y4"], max(delta, lmi.margin))
    else:
        Yt = Xt.copy()
        xm = cl.partition["xm"]
        Yt[xm, xm] = blocks["Y4"]
    return Certificate(X_tilde=Xt, Y_tilde=Yt, blocks=blocks)


def _reduced_max_eig(cl, Xt, Y4, formulation, decay_rate) -> float:
    Y = np.eye(cl.order)
    xm = cl.partition["xm"]
    Y[xm, xm] = Y4
    M = lmi_matrix(cl, Xt, Y, formulation=formulation, decay_rate=decay_rate)
    idx = reduced_indices(cl, formulation)
    return float(np.linalg.eigvalsh(M[np.ix_(idx, idx)])[-1])


def _mean_square_analysis(cl: ClosedLoop, opts: dict) -> tuple[bool, str]:
    prob, P, Q = mean_square_lmi(cl, margin=opts["margin"], decay_rate=opts["decay_rate"])
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate")
            prob.solve(solver=opts["solver"], **opts["solver_options"])
    except cp.error.SolverError:
        return False, "analysis LMI: solver error"
    except TypeError as exc:
        raise _options_error(exc, opts) from exc
    if prob.status not in _OK:
        return False, f"analysis LMI for the fixed gains: {prob.status}"
    Pv, Qv = 0.5 * (P.value + P.value.T), 0.5 * (Q.value + Q.value.T)
    lam = np.linalg.eigvalsh(mean_square_matrix(cl, Pv, Qv, decay_rate=opts["decay_rate"]))[-1]
    ok = lam < 0 and np.linalg.eigvalsh(Pv)[0] > 0 and np.linalg.eigvalsh(Qv)[0] > 0
    return bool(ok), f"analysis LMI (gains fixed, full Pb, Qb): max eigenvalue {lam:.3g}"


def _loop_stability(
    cl: ClosedLoop, shift: float, opts: dict, *, spectrum_unless_certified: bool = False
) -> tuple[LoopStability, str]:
    """Delay-independent check of ``cl`` shifted by ``shift`` and (by ``opts``) its spectrum.

    With ``spectrum_unless_certified`` the spectrum is only computed (under
    ``spectrum="auto"``) when the delay-independent check does not already
    prove stability. Returns the evidence and a note on the spectrum ("" when
    it converged).
    """
    di = delay_independent_check_matrices(
        cl.A + shift * np.eye(cl.order), np.exp(shift * cl.delay) * cl.Ad
    )
    estimate, converged, note = None, False, ""
    nodes = opts["spectrum_max_nodes"]
    size = cl.order + (cl.order - cl.partition["xm"].start) * nodes
    certified = spectrum_unless_certified and bool(di.stable_for_all_delays)
    if opts["spectrum"] == "auto" and certified:
        note = "delay spectrum not needed: the delay-independent check proves stability"
    elif opts["spectrum"] is True or (opts["spectrum"] == "auto" and size <= _AUTO_SPECTRUM):
        try:
            sp = delay_spectrum(cl, count=2, strict=False, max_nodes=nodes)
            estimate, converged = float(sp.abscissa), bool(sp.converged)
        except ConvergenceError as exc:  # pragma: no cover - strict=False does not raise
            note = f"delay spectrum failed: {exc}"
        if estimate is not None and not converged:
            note = (
                f"delay spectrum not converged within spectrum_max_nodes={nodes} "
                f"(estimate {estimate:.4g}, not a bound)"
            )
    elif opts["spectrum"] is False:
        note = "delay spectrum skipped (spectrum=False)"
    else:
        note = f"delay spectrum skipped (spectrum='auto' and a loop of generator size {size})"
    evidence = LoopStability(
        spectral_abscissa=estimate if converged else None,
        spectral_abscissa_estimate=estimate,
        spectrum_converged=converged,
        delay_independent=bool(di.stable_for_all_delays),
        delay_independent_peak=float(di.peak),
        shift=float(shift),
    )
    return evidence, note


def _hf_checks(hf_loop: ClosedLoop, alpha: float, opts: dict) -> tuple[LoopStability, list, list]:
    """Stability of the loop with the linear ``Hf`` (not covered by the certificate)."""
    # Only stability is asked of this loop, so a delay-independent proof is enough (and
    # saves a second spectrum); with a decay rate the spectrum is still wanted for the note.
    ev, note = _loop_stability(hf_loop, 0.0, opts, spectrum_unless_certified=alpha == 0)
    reasons, notes = [], []
    what = (
        "the loop as simulated, with the plant's linear Hf = H x "
        "(closed_loop(..., hf='linear'); the certificate assumes Hf = 0)"
    )
    if ev.spectrum_converged:
        if not ev.spectral_abscissa < 0:
            reasons.append(f"{what} is unstable: spectral abscissa {ev.spectral_abscissa:.4g}")
        elif not ev.spectral_abscissa < -alpha:
            notes.append(
                f"decay_rate {alpha:g} is certified for Hf = 0 only; with the linear "
                f"Hf the spectral abscissa is {ev.spectral_abscissa:.4g}"
            )
    else:
        decides = (
            ""
            if note.startswith("delay spectrum not needed")
            else ("; the delay-independent check decides")
        )
        notes.append(f"with the linear Hf: {note}{decides}")
        if not ev.delay_independent:
            reasons.append(
                f"no stability evidence for {what}: the delay spectrum did not "
                f"converge and the delay-independent check fails (peak "
                f"{ev.delay_independent_peak:.4g})"
            )
    return ev, reasons, notes


def verify_design(
    lmi: DesignLMI,
    cl: ClosedLoop,
    opts: dict,
    *,
    hf_loop: ClosedLoop | None = None,
    general_hf: bool = False,
) -> tuple[VerificationReport, Certificate]:
    """Check a solved :class:`~eidmrc_toolbox.lmi.DesignLMI` without trusting the solver.

    1. Rebuild the formulation's LMI in numpy from ``cl`` (the loop of the
       extracted gains) and the certificate; its largest eigenvalue on the rows
       kept by the lossless reductions must be ``<= -margin / 2`` (half the
       margin may be lost to solver tolerance), and the dropped rows must be
       decoupled.
    2. ``X1, X~2, X3, X4, Y4`` positive definite.
    3. Delay-independent check of the loop shifted by ``decay_rate`` and the
       rightmost roots at the actual period: the abscissa must be below
       ``-decay_rate`` (if the spectrum does not converge within
       ``spectrum_max_nodes`` the delay-independent check decides, and the
       report keeps the unconverged value only as ``spectral_abscissa_estimate``).
    4. Mean-square stability: the design certificate itself (``exact``) or an
       analysis LMI for the fixed gains (``paper``).
    5. With ``hf_loop`` (the loop with a linear ``Hf``, which the certificate
       does not cover): the same deterministic checks, requiring stability
       (``Re s < 0``; the decay rate is certified for ``Hf = 0`` only).

    Parameters
    ----------
    lmi : DesignLMI
        Solved.
    cl : ClosedLoop
        The loop (14) (``Hf = 0``) of ``lmi.gains()``.
    opts : dict
        Validated options (:func:`design_options`).
    hf_loop : ClosedLoop, optional
        ``closed_loop(..., hf="linear")`` of the same gains, when the plant's
        ``Hf`` is linear.
    general_hf : bool
        The plant has a general (non-linear) ``Hf``: only noted.

    Returns
    -------
    (VerificationReport, Certificate)
    """
    formulation, alpha, margin = lmi.formulation, lmi.decay_rate, lmi.margin
    reasons, notes = [], []
    Xt = lmi.x_tilde()
    Y4 = lmi.value("Y4")
    lam = _reduced_max_eig(cl, Xt, Y4, formulation, alpha)
    lam_exact = lam if formulation == "exact" else _reduced_max_eig(cl, Xt, Y4, "exact", alpha)
    cert = _certificate(lmi, cl, formulation, -lam)
    if lam > -0.5 * margin:
        reasons.append(
            f"the {formulation} LMI rebuilt from the closed loop has max eigenvalue "
            f"{lam:.3g} > -margin/2 = {-0.5 * margin:.3g}"
        )
    dec = decoupled_residual(cl)
    if dec > 0:
        reasons.append(f"rows dropped by the reductions are coupled ({dec:.3g})")
    blocks = [cert.blocks[k] for k in ("X1", "Xt2", "X3", "X4", "Y4")]
    cmin = float(min(np.linalg.eigvalsh(0.5 * (B + B.T))[0] for B in blocks))
    if cmin <= 0:
        reasons.append(f"certificate not positive definite (min eigenvalue {cmin:.3g})")
    lyap_np = cl.A @ Xt + Xt @ cl.A.T + 2.0 * alpha * Xt
    lyap_solver = lmi.lyapunov_block()
    deriv = float(np.linalg.norm(lyap_np - lyap_solver) / max(np.linalg.norm(lyap_np), 1e-300))
    d = lmi.data
    CX = d.C @ cert.blocks["Xt2"]
    struct = float(np.linalg.norm(CX - cert.blocks["X2"] @ d.C) / max(np.linalg.norm(CX), 1e-300))
    if struct > 1e-8:
        notes.append(
            f"C X~2 = X2 C holds only to {struct:.2g} (relative): L C X~2 != W2 C, "
            f"the solver's Lyapunov block differs from the true one by {deriv:.2g}"
        )
    # deterministic stability of the certified loop (14)
    ev, note = _loop_stability(cl, alpha, opts)
    if ev.spectrum_converged:
        if not ev.spectral_abscissa < -alpha:
            reasons.append(
                f"spectral abscissa {ev.spectral_abscissa:.4g} is not below "
                f"-decay_rate = {-alpha:.4g}"
            )
    else:
        notes.append(f"{note}; the delay-independent check decides")
        if not ev.delay_independent:
            reasons.append(
                "no stability evidence: the delay spectrum did not converge and the "
                "delay-independent check fails"
            )
    if formulation == "exact" and not ev.delay_independent and lam <= -0.5 * margin:
        reasons.append(
            f"the LK certificate implies stability for every delay, but the "
            f"delay-independent check fails (peak {ev.delay_independent_peak:.6g}): "
            "numerically marginal design"
        )
    # mean-square stability
    if formulation == "exact":
        ms_ok, ms_src = lam <= -0.5 * margin and cmin > 0, "design certificate"
    else:
        notes.append(
            f"the paper's LMI lacks X~ Qb X~; with its certificate the exact LMI has "
            f"max eigenvalue {lam_exact:.3g}"
        )
        ms_ok, msg = _mean_square_analysis(cl, opts)
        ms_src = "analysis LMI" if ms_ok else "none"
        notes.append(msg)
        if not ms_ok:
            reasons.append(
                "mean-square stability not certified: the paper's LMI does not imply "
                "it and the analysis LMI for the fixed gains found no certificate"
            )
    # the plant's nonlinearity, which (14) and the certificate take as Hf = 0
    hf_model, hf_ev = "none", None
    if hf_loop is not None:
        hf_model = "linear"
        hf_ev, hf_reasons, hf_notes = _hf_checks(hf_loop, alpha, opts)
        reasons += hf_reasons
        notes += hf_notes
    elif general_hf:
        hf_model = "general"
        notes.append(
            "the plant's Hf is a general callable: the certificate (and every check "
            "here) assumes Hf = 0, the paper's lumped-disturbance assumption; "
            "simulate to see its effect"
        )
    report = VerificationReport(
        passed=not reasons,
        reasons=tuple(reasons),
        notes=tuple(notes),
        formulation=formulation,
        lmi_max_eig=lam,
        exact_lmi_max_eig=lam_exact,
        margin=margin,
        certificate_min_eig=cmin,
        derivation_residual=deriv,
        structure_residual=struct,
        decoupled_residual=dec,
        spectral_abscissa=ev.spectral_abscissa,
        spectral_abscissa_estimate=ev.spectral_abscissa_estimate,
        spectrum_converged=ev.spectrum_converged,
        delay_independent=ev.delay_independent,
        delay_independent_peak=ev.delay_independent_peak,
        mean_square_certified=bool(ms_ok),
        mean_square_source=ms_src,
        decay_rate=alpha,
        hf_model=hf_model,
        hf_loop=hf_ev,
    )
    return report, cert


# ---------------------------------------------------------------------------
# the designer


def design_eid_mrc(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    *,
    sigma: float = 1.0,
    rho: float = 1.0,
    gamma: float = 1.0,
    eps: float = 1e-4,
    beta: float = 1e-3,
    tracking: str = "state",
    formulation: str = "exact",
    structure: str | None = None,
    objective: str = "feasibility",
    gain_bound=None,
    gain_weights=(1.0, 1.0, 1.0),
    decay_rate: float = 0.0,
    margin: float = 1e-6,
    solver: str = "CLARABEL",
    solver_options: dict | None = None,
    verify: bool = True,
    raise_on_failure: bool = True,
    accept_inaccurate: bool = False,
    spectrum: bool | str = "auto",
    spectrum_max_nodes: int = 48,
    min_gain_rtol: float = 0.05,
) -> DesignResult:
    """Design ``Ko``, ``Km``, ``L`` from the LMIs of Theorem 3.1 and verify them.

    Parameters
    ----------
    plant, mrc, eid : specifications
        The MRC has ``n`` channels (state tracking) or ``q`` (output tracking).
    sigma, rho, gamma : float
        Block weights of ``X~ = diag(sigma X1, rho X~2, X3, gamma X4)`` (paper:
        1, 1, 1e-6). They do not change the feasible gains (module notes).
    eps, beta : float
        (15) ``Z~ <= eps X~`` and the relaxation ``||C X~2 - X2 C||^2 < beta`` of
        (16); used by ``formulation="paper"`` / ``structure="relaxed"``.
    tracking : {"state", "output"}
    formulation : {"exact", "paper"}
        ``exact``: (E) of :mod:`eidmrc_toolbox.lmi`, which certifies
        mean-square stability. ``paper``: Theorem 3.1 as printed.
    structure : {"svd", "relaxed"}, optional
        How ``C X~2 = X2 C`` is imposed: exactly by the SVD parametrisation or by
        the paper's beta LMI. Default ``svd`` for ``exact``, ``relaxed`` for
        ``paper``.
    objective : {"feasibility", "min_gain"}
        ``feasibility``: any solution (gains wherever the solver lands, often
        1e4-1e6). ``min_gain``: the smallest ``kappa`` (to ``min_gain_rtol``,
        by bisection on a compiled problem) such that a certificate exists
        with ``||Ko||_2 <= kappa w0``, ``||Km||_2 <= kappa w1``,
        ``||L||_2 <= kappa w2`` (``w = gain_weights``). The bounds are
        sufficient conditions (``||K|| <= ||W~|| / lambda_min(X~_block)``);
        with ``decay_rate = 0`` the smallest gains leave the ``xm`` roots near
        ``s = 0``, so combine ``min_gain`` with a ``decay_rate``.
    gain_bound : float or (float, float, float), optional
        Caps on ``(||Ko||_2, ||Km||_2, ||L||_2)`` (feasibility); for ``min_gain``
        the start of the search.
    gain_weights : (float, float, float)
    decay_rate : float
        ``alpha >= 0``: certify ``Re s <= -alpha`` (and ``E|psi|^2`` decaying
        like ``e^{-2 alpha t}``). The ``xm`` chain near the imaginary axis and
        the fixed EID modes (``Ae + Be Ce``) limit it.
    margin : float
        Strict LMIs are imposed as ``<= -margin I`` in the units of the
        normalisation ``X~ >= I``; the default 1e-6 is 100 times Clarabel's
        feasibility tolerance.
    solver : str
        Any installed SDP solver (:func:`sdp_solvers`), default ``"CLARABEL"``
        (interior point: accurate, the choice for F-18-sized problems, whose
        certificates span many decades). For ``n >= ~12`` states use
        ``"SCS"``: Clarabel's time and memory grow steeply with the LMI size
        (``benchmarks/bench_design.py``: n = 16 about 9 s; n = 24 over 2 min
        and 2.8 GB, where SCS takes about 12 s). SCS is a first-order method
        and less accurate, but that does not weaken the result: the
        verification recomputes the LMI from the closed loop of the returned
        gains without the solver, so a too-loose solution fails verification
        instead of being returned.
    solver_options : dict, optional
        Passed to ``cvxpy.Problem.solve`` (e.g. ``{"max_iters": 20000}`` for
        SCS). Options the solver rejects raise :class:`InputError`.
    verify : bool
        Run :func:`verify_design` (default). With ``False`` the result has
        ``status="unverified"``. This and the other flags must be real bools.
    raise_on_failure : bool
        Raise :class:`VerificationError` when verification fails (default); with
        ``False`` return ``status="failed"``.
    accept_inaccurate : bool
        Treat ``optimal_inaccurate`` as a candidate for verification instead of
        raising.
    spectrum : bool or "auto"
        Compute the rightmost roots at the actual period during verification.
        ``"auto"`` (default) does so while the discretised generator stays
        small (``N + k spectrum_max_nodes <= 400``: F-18-sized loops); for larger
        loops the spectrum costs seconds to minutes and the delay-independent
        check, implied by the exact certificate, decides alone.
    spectrum_max_nodes : int
        Node budget of the spectrum (loops with very large gains need more;
        when it does not converge the delay-independent check decides).
    min_gain_rtol : float
        Relative width of the final ``kappa`` bracket of ``min_gain``.

    Returns
    -------
    DesignResult

    Raises
    ------
    InputError
        Bad parameters (non-positive scalars, unknown names, unknown solver,
        non-bool flags, solver options the solver rejects).
    InfeasibleDesignError
        Structural impossibility (``status="structural"``), or an infeasible,
        unbounded, inaccurate or failed solve; the error's ``hint`` says what to change.
    VerificationError
        The extracted gains fail the independent verification.

    Notes
    -----
    **The nonlinearity Hf.** Like Theorem 3.1, the design certifies the loop
    (14) with ``Hf = 0``: the paper treats ``Hf`` as part of the lumped
    disturbance the EID estimates. Nothing in the certificate bounds its
    effect, so verification adds what it can:

    * a linear ``Hf = H x`` (``plant.nonlinearity`` a
      :class:`~eidmrc_toolbox.plant.LinearStateCoupling`): the loop that is
      actually simulated, ``closed_loop(..., hf="linear")`` (plant drift
      ``A + H``, observer model ``A``), must be stable too, by the same
      spectrum rule (``spectrum``) and delay-independent check; otherwise
      verification fails with a reason that says so. The result is in
      ``verification.hf_loop``. ``decay_rate`` is certified for ``Hf = 0``
      only; a slower loop with ``Hf`` is noted, not failed.
    * a general callable ``Hf``: not checked; ``verification.notes`` says that
      the certificate assumes ``Hf = 0`` (simulate to see the effect).

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> res = design_eid_mrc(ex.plant, ex.mrc, ex.eid)
    >>> res.success, res.verification.mean_square_certified
    (True, True)
    >>> bool(res.verification.lmi_max_eig < 0)
    True

    The F-18 plant's ``Hf = 0.1 x1`` is linear, so the loop with it was checked:

    >>> res.verification.hf_model, res.verification.hf_loop.delay_independent
    ('linear', True)
    """
    opts = design_options(
        plant, mrc, eid, **{k: v for k, v in locals().items() if k not in ("plant", "mrc", "eid")}
    )
    t0 = time.perf_counter()
    lmi = build_design_lmi(plant, mrc, eid, opts)
    t1 = time.perf_counter()
    kappa, solves = None, 1
    if opts["objective"] == "min_gain":
        kappa, solves = _min_gain(lmi, opts)
    else:
        _raise_for(_solve(lmi, opts), opts)
    t2 = time.perf_counter()
    return finish_design(lmi, plant, mrc, eid, opts, (t0, t1, t2), kappa=kappa, solves=solves)


def design_options(plant: StochasticPlant, mrc: MRC, eid: EIDFilter, **kwargs) -> dict:
    """Validated options of :func:`design_eid_mrc` (its defaults for missing keys).

    Also runs :func:`check_structure`. Unknown keys are an :class:`InputError`.

    Parameters
    ----------
    plant : StochasticPlant
        The plant to design for.
    mrc : MRC
        The modified repetitive controller.
    eid : EIDFilter
        The EID filter.
    **kwargs
        Keyword-only options of :func:`design_eid_mrc` (``sigma``, ``tracking``,
        ``objective``, ``solver``, ...); see there for their meaning.

    Returns
    -------
    dict
        Every option of :func:`design_eid_mrc`, validated and normalised
        (scalars as float, ``solver`` upper case, ``structure`` resolved from
        ``formulation`` when ``None``, ``gain_weights``/``gain_bound`` as
        triples, flags as bool).

    Raises
    ------
    InputError
        Unknown option names, wrong types for ``plant``/``mrc``/``eid``, or an
        invalid option value (non-positive scalar, unknown mode, uninstalled
        solver, non-bool flag, bad ``spectrum`` or ``spectrum_max_nodes``).
    InfeasibleDesignError
        :func:`check_structure` finds a structural impossibility.
    """
    sig = inspect.signature(design_eid_mrc).parameters
    defaults = {k: p.default for k, p in sig.items() if p.kind is p.KEYWORD_ONLY}
    unknown = sorted(set(kwargs) - set(defaults))
    if unknown:
        raise InputError(
            f"unknown design option(s) {unknown}; allowed: {sorted(defaults)}", argument=unknown[0]
        )
    kw = {**defaults, **kwargs}
    opts = _validate(plant, mrc, eid, kw)
    for key in ("verify", "raise_on_failure", "accept_inaccurate"):
        opts[key] = _flag(key, kw[key])
    spectrum = kw["spectrum"]
    if not (isinstance(spectrum, str) and spectrum == "auto"):
        try:
            spectrum = _flag("spectrum", spectrum)
        except InputError:
            raise InputError(
                f"spectrum must be True, False or 'auto'; got {spectrum!r}", argument="spectrum"
            ) from None
    opts["spectrum"] = spectrum
    nodes = kw["spectrum_max_nodes"]
    if isinstance(nodes, bool) or not isinstance(nodes, (int, np.integer)) or nodes < 2:
        raise InputError(
            f"spectrum_max_nodes must be an integer >= 2; got {nodes!r}",
            argument="spectrum_max_nodes",
        )
    opts["spectrum_max_nodes"] = int(nodes)
    check_structure(
        plant,
        mrc,
        eid,
        tracking=opts["tracking"],
        formulation=opts["formulation"],
        decay_rate=opts["decay_rate"],
    )
    return opts


def build_design_lmi(
    plant: StochasticPlant, mrc: MRC, eid: EIDFilter, opts: dict, *, parametric: bool = False
) -> DesignLMI:
    """The :class:`~eidmrc_toolbox.lmi.DesignLMI` for validated ``opts``.

    Parameters
    ----------
    plant : StochasticPlant
        The plant to design for.
    mrc : MRC
        The modified repetitive controller.
    eid : EIDFilter
        The EID filter.
    opts : dict
        Options validated by :func:`design_options`. With ``objective="min_gain"``
        and no ``gain_bound`` the gain cap is built at 1 (the bisection moves it).
    parametric : bool
        Make the cutoff scale and ``decay_rate`` cvxpy Parameters so that the
        compiled problem can be re-solved for several cutoffs
        (see :class:`~eidmrc_toolbox.lmi.DesignLMI`).

    Returns
    -------
    DesignLMI
        The unsolved cvxpy problem.
    """
    bounded = opts["objective"] == "min_gain" or opts["gain_bound"] is not None
    return DesignLMI(
        plant,
        mrc,
        eid,
        tracking=opts["tracking"],
        sigma=opts["sigma"],
        rho=opts["rho"],
        gamma=opts["gamma"],
        eps=opts["eps"],
        beta=opts["beta"],
        formulation=opts["formulation"],
        structure=opts["structure"],
        gain_bound=opts["gain_bound"] or (1.0 if bounded else None),
        margin=opts["margin"],
        decay_rate=opts["decay_rate"],
        parametric=parametric,
    )


def finish_design(
    lmi: DesignLMI,
    plant,
    mrc,
    eid,
    opts: dict,
    clock,
    *,
    kappa: float | None = None,
    solves: int = 1,
) -> DesignResult:
    """Gains, verification and result of a solved problem (shared with the cutoff search).

    Parameters
    ----------
    lmi : DesignLMI
        The problem, already solved.
    plant : StochasticPlant
        The plant it was built for.
    mrc : MRC
        The MRC it was built for (with the cutoff that was solved for).
    eid : EIDFilter
        The EID filter it was built for.
    opts : dict
        Options validated by :func:`design_options`.
    clock : tuple of float
        ``(t0, t1, t2)`` from :func:`time.perf_counter`: start of the build,
        end of the build and end of the solve; they give ``Timings``.
    kappa : float, optional
        The gain scale found by ``objective="min_gain"`` (stored in
        ``SolverInfo.gain_scale``).
    solves : int
        Number of solver calls that led to this result.

    Returns
    -------
    DesignResult
        Gains, closed loop, certificate, verification report (``None`` when
        ``opts["verify"]`` is false), solver information and timings.

    Raises
    ------
    VerificationError
        Verification failed and ``opts["raise_on_failure"]`` is true.
    """
    t0, t1, t2 = clock
    gains = lmi.gains()
    cl = closed_loop(plant, mrc, eid, gains, tracking=opts["tracking"])
    report = None
    if opts["verify"]:
        hf_loop = None
        if plant.linear_nonlinearity is not None:
            hf_loop = closed_loop(plant, mrc, eid, gains, tracking=opts["tracking"], hf="linear")
        general = plant.nonlinearity is not None and hf_loop is None
        report, cert = verify_design(lmi, cl, opts, hf_loop=hf_loop, general_hf=general)
    else:
        cert = _certificate(lmi, cl, lmi.formulation, lmi.margin)
    t3 = time.perf_counter()
    stats = lmi.problem.solver_stats
    info = SolverInfo(
        solver=opts["solver"],
        status=lmi.problem.status,
        solve_time=None if stats is None else stats.solve_time,
        num_iters=None if stats is None else stats.num_iters,
        lmi_dimension=lmi.main_lmi_dim,
        num_variables=lmi.num_variables,
        num_solves=solves,
        gain_scale=kappa,
    )
    status = "unverified" if report is None else ("verified" if report.passed else "failed")
    keep = (
        "sigma",
        "rho",
        "gamma",
        "eps",
        "beta",
        "tracking",
        "formulation",
        "structure",
        "objective",
        "gain_bound",
        "gain_weights",
        "decay_rate",
        "margin",
        "solver",
    )
    result = DesignResult(
        gains=gains,
        closed_loop=cl,
        certificate=cert,
        verification=report,
        solver=info,
        timings=Timings(build=t1 - t0, solve=t2 - t1, verify=t3 - t2),
        status=status,
        options={k: opts[k] for k in keep},
    )
    if status == "failed" and opts["raise_on_failure"]:
        raise VerificationError(
            "the designed gains failed verification: "
            + "; ".join(report.reasons)
            + ". (raise_on_failure=False returns the failed result for inspection.)"
        )
    return result

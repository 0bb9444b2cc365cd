"""``design_eid_mrc``: gains from the LMIs of Theorem 3.1, verified without the solver.

A call goes down the layers of :mod:`eidmrc_toolbox.design` and never back:
:class:`~eidmrc_toolbox.design.options.DesignOptions` validates the options,
:func:`~eidmrc_toolbox.design.structure.check_structure` refuses hopeless
problems, :mod:`~eidmrc_toolbox.design.problem` builds and solves the LMIs
(derivation there) and hands back the gains (18) and a plain
:class:`~eidmrc_toolbox.design.certificate.Certificate`;
:func:`~eidmrc_toolbox.design.verification.verify` then checks them in numpy on the
closed loop (14) rebuilt from the gains with
:func:`~eidmrc_toolbox.closed_loop.closed_loop`, with the delay spectrum. A
design that fails verification is never returned as a success.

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
    ``Pb`` and ``Qb``, :func:`~eidmrc_toolbox.design.mean_square.mean_square_lmi`) for a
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
import html
import json
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._json import from_json_ready, json_ready
from .._validation import as_positive_scalar
from ..closed_loop import ClosedLoop, closed_loop
from ..eid import EIDFilter
from ..errors import InfeasibleDesignError, InputError, VerificationError
from ..gains import Gains
from ..mrc import MRC
from ..plant import StochasticPlant, as_plant
from .certificate import AnalysisCertificate, Certificate
from .mean_square import mean_square_analysis
from .options import DesignOptions
from .problem import (
    DesignLMI,
    SolveOutcome,
    build_problem,
    check_solver,
    minimise_gain_scale,
    raise_unless_accepted,
    sdp_solvers,
    solve,
    solver_candidates,
)
from .riccati import riccati_gains
from .structure import check_structure
from .verification import (
    LoopStability,
    VerificationReport,
    _certificate_shape,
    _check_analysis_fits,
    input_margins,
    reduced_lmi_max_eig,
    verify,
    verify_gains,
)

__all__ = [
    "OBJECTIVES",
    "DesignResult",
    "Designer",
    "SolveAttempt",
    "SolverInfo",
    "Timings",
    "design_eid_mrc",
    "design_riccati",
]

from .options import OBJECTIVES

RESULT_FORMAT = "eidmrc-design/1"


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
class SolveAttempt:
    """One solver run of a design and what became of it.

    Attributes
    ----------
    solver : str
        The solver used.
    status : str
        Its cvxpy status (``"solver_error"`` when it raised).
    time : float
        Wall-clock seconds of the solve(s) of this attempt.
    verified : bool or None
        ``True``/``False``: the verification accepted / refused the gains;
        ``None``: not verified (the solve gave no usable solution, or
        ``verify=False``).
    reason : str
        Why the attempt was not kept (the verifier's reasons or the solver's
        failure); empty for the kept attempt.
    """

    solver: str
    status: str
    time: float
    verified: bool | None
    reason: str = ""


@dataclass(frozen=True)
class Timings:
    """Wall-clock seconds of the three stages.

    Attributes
    ----------
    build : float
        Validation, structural checks and building the problem.
    solve : float
        The solve(s).
    verify : float
        Extracting the gains and the certificate, and verification.
    """

    build: float
    solve: float
    verify: float

    @property
    def total(self) -> float:
        """Sum of the three stages (s)."""
        return self.build + self.solve + self.verify


@dataclass(frozen=True, eq=False)
class DesignResult:
    """A design: gains, certificate, solver statistics, timings and verification.

    Attributes
    ----------
    gains : Gains
    closed_loop : ClosedLoop
        Rebuilt from ``gains``.
    certificate : Certificate or AnalysisCertificate
        The design LMI's certificate (``synthesis="lmi"``) or the mean-square
        analysis certificate of the fixed gains (``synthesis="riccati"``).
    verification : VerificationReport or None
        ``None`` when ``verify=False``.
    solver : SolverInfo
    timings : Timings
    status : {"verified", "unverified", "failed"}
        ``"failed"`` only with ``raise_on_failure=False``.
    options : DesignOptions
        The design options used (``solver`` as given, e.g. ``"auto"``;
        ``solver.solver`` is the one that produced the gains).
    attempts : tuple of SolveAttempt
        Every solver run, in order, the returned one last: with
        ``solver="auto"`` a refused or failed first solve and its reason come
        before the re-solve (:mod:`~eidmrc_toolbox.design.solver_choice`).
        Empty for results read from files written before attempts were recorded.
    """

    gains: Gains
    closed_loop: ClosedLoop
    certificate: Certificate | AnalysisCertificate
    verification: VerificationReport | None
    solver: SolverInfo
    timings: Timings
    status: str
    options: DesignOptions
    attempts: tuple[SolveAttempt, ...] = ()

    @property
    def Ko(self) -> np.ndarray:
        """The observer-state feedback gain."""
        return self.gains.Ko

    @property
    def Km(self) -> np.ndarray:
        """The MRC gain."""
        return self.gains.Km

    @property
    def L(self) -> np.ndarray:
        """The observer gain."""
        return self.gains.L

    @property
    def success(self) -> bool:
        """``True`` only for a verified design."""
        return self.status == "verified"

    def gain_norms(self) -> dict[str, float]:
        """Spectral norms of ``Ko``, ``Km``, ``L``.

        Returns
        -------
        dict of str -> float
        """
        return {k: float(np.linalg.norm(getattr(self, k), 2)) for k in ("Ko", "Km", "L")}

    @property
    def margins(self) -> dict[str, Any] | None:
        """The verification report's margins at the plant input (``None`` if not computed)."""
        return None if self.verification is None else self.verification.margins

    def summary(self) -> dict[str, Any]:
        """JSON-ready digest: status, gains, gain norms, options, solver, timings, verification.

        Strict JSON (``json.dumps(..., allow_nan=False)`` works): non-finite
        numbers, e.g. the delay-independent peak of a loop whose ``A`` is not
        Hurwitz, become the strings ``"inf"``, ``"-inf"``, ``"nan"``. The
        verification's ``spectral_abscissa`` is ``None`` unless the spectrum
        converged; ``spectral_abscissa_estimate`` holds the computed value.

        Returns
        -------
        dict
        """
        out: dict[str, Any] = {
            "status": self.status,
            "gains": self.gains.as_dict(),
            "gain_norms": self.gain_norms(),
            "options": self.options.to_dict(),
            "solver": dataclasses.asdict(self.solver),
            "timings": {**dataclasses.asdict(self.timings), "total": self.timings.total},
            "attempts": [dataclasses.asdict(a) for a in self.attempts],
        }
        if self.verification is not None:
            out["verification"] = dataclasses.asdict(self.verification)
        return json_ready(out)

    def __repr__(self) -> str:
        norms = ", ".join(f"||{k}||={v:.4g}" for k, v in self.gain_norms().items())
        ver = self.verification
        if ver is None:
            checks = "not run"
        elif self.options.synthesis == "lmi":
            checks = f"lmi_max_eig={ver.lmi_max_eig:.3g}, reasons={len(ver.reasons)}"
        else:
            checks = f"mean_square={ver.mean_square_certified}, reasons={len(ver.reasons)}"
        if ver is not None and ver.margins is not None:
            checks += f", disk_margin={ver.margins['disk_margin']:.3g}"
        how = (
            f"formulation={self.options.formulation!r}, objective={self.options.objective!r}"
            if self.options.synthesis == "lmi"
            else f"synthesis='riccati', observer={self.options.observer!r}"
        )
        tried = "" if len(self.attempts) < 2 else f" after {len(self.attempts) - 1} refused"
        return (
            f"DesignResult(status={self.status!r}, {norms}, {how}, "
            f"solver={self.solver.solver!r} ({self.solver.status}{tried}), "
            f"verification: {checks})"
        )

    def _repr_html_(self) -> str:
        rows = [("status", self.status)]
        rows += [(f"||{k}||<sub>2</sub>", f"{v:.6g}") for k, v in self.gain_norms().items()]
        rows += [
            (
                "synthesis / formulation",
                f"{self.options.synthesis} / {self.options.formulation}",
            ),
            ("objective", self.options.objective),
            (
                "solver",
                f"{self.solver.solver} ({self.solver.status}, {self.solver.num_solves} solve(s))",
            ),
            ("time (s)", f"{self.timings.total:.3g}"),
        ]
        rows += [
            (
                f"attempt {i}",
                html.escape(
                    f"{a.solver}: {a.status}, {a.time:.3g} s, "
                    + ("verified" if a.verified else a.reason or "not verified")
                ),
            )
            for i, a in enumerate(self.attempts, start=1)
            if len(self.attempts) > 1
        ]
        ver = self.verification
        if ver is None:
            rows.append(("verification", "not run"))
        else:
            rows += [
                ("verification", "passed" if ver.passed else "FAILED"),
                (
                    "LMI max eigenvalue",
                    f"{ver.lmi_max_eig:.4g} (need &le; {-0.5 * ver.margin:.3g})",
                ),
                ("full LMI (scaled)", f"{ver.full_lmi_max_eig:.4g} (need &lt; 0)"),
                ("certificate min eigenvalue", f"{ver.certificate_min_eig:.4g}"),
                ("spectral abscissa", str(ver.spectral_abscissa)),
                ("delay independent", str(ver.delay_independent)),
                ("mean-square", f"{ver.mean_square_certified} ({ver.mean_square_source})"),
            ]
            if ver.margins is not None:
                mg = ver.margins
                rows += [
                    (
                        "input disk margin",
                        f"{mg['disk_margin']:.4g} at {mg['disk_margin_frequency']:.4g} rad/s",
                    ),
                    ("input delay margin (s)", f"{mg['input_delay_margin_s']:.4g}"),
                    ("bandwidth of T (rad/s)", f"{mg['bandwidth_T']:.4g}"),
                ]
            rows += [("reason", html.escape(r)) for r in ver.reasons]
        body = "".join(
            f"<tr><th style='text-align:left'>{k}</th><td style='text-align:left'>{v}</td></tr>"
            for k, v in rows
        )
        return f"<table><caption>DesignResult</caption>{body}</table>"

    def to_json(self) -> str:
        """The design as JSON: gains, options, certificate, verification, solver, timings.

        Returns
        -------
        str
            Strict JSON; :meth:`from_json` reads it back.
        """
        data = self.summary()
        data["format"] = RESULT_FORMAT
        data["certificate"] = self.certificate.to_dict()
        data["tracking"] = self.closed_loop.tracking
        return json.dumps(data, allow_nan=False)

    @classmethod
    def from_json(cls, text: str, plant: StochasticPlant, mrc: MRC, eid: EIDFilter) -> DesignResult:
        """Read :meth:`to_json`'s output, rebuild the closed loop and verify it again.

        The closed loop is rebuilt from the specifications given, which are
        what the certificate must hold for: a design saved as ``"verified"`` or
        ``"failed"`` is verified again on that loop (:func:`verify` or
        :func:`verify_gains`, in numpy, with the saved options; for
        ``formulation="paper"`` the mean-square analysis LMI is solved again,
        as the design did), and the fresh report replaces the saved one. The
        status follows the fresh report, so a file loaded with another plant,
        MRC or EID filter than it was designed for, or whose gains or
        certificate were edited, is never ``"verified"``. The margins at the
        plant input are not recomputed: the saved ones are kept when the fresh
        figures (LMI eigenvalues, delay-independent peak, spectral abscissa)
        equal the saved ones to ``1e-6`` (relative), else they are dropped
        (``None``) with a note. A design saved ``"unverified"`` stays so
        (``verify=False``); its certificate must still fit the loop.

        Parameters
        ----------
        text : str
            The JSON text.
        plant : StochasticPlant
            The plant the design was made for.
        mrc : MRC
            The MRC (with the cutoff designed for).
        eid : EIDFilter
            The EID filter.

        Returns
        -------
        DesignResult

        Raises
        ------
        InputError
            Not a design written by :meth:`to_json` (not JSON, another format,
            a missing or malformed section, unknown keys, non-numeric gains), or
            a certificate that does not fit the loop of ``plant``, ``mrc``, ``eid``.
        VerificationError
            The design was saved as verified but does not verify for the loop
            rebuilt from ``plant``, ``mrc``, ``eid`` (with the saved
            ``raise_on_failure=False`` the result is returned with status
            ``"failed"`` instead).
        """
        try:
            data = json.loads(text)
        except (TypeError, ValueError, RecursionError) as exc:
            raise InputError(f"not JSON: {exc}", argument="text") from None
        if not isinstance(data, Mapping) or data.get("format") != RESULT_FORMAT:
            raise InputError(
                f"not a design result (expected 'format': {RESULT_FORMAT!r})", argument="text"
            )
        raw_gains = _section(data, "gains")
        _keys("gains", raw_gains, required=("Ko", "Km", "L"))
        gains = Gains(**raw_gains)
        raw_options = _section(data, "options")
        options = DesignOptions.from_mapping(
            {k: tuple(v) if isinstance(v, list) else v for k, v in raw_options.items()}
        )
        raw_cert = _section(data, "certificate")
        cert: Certificate | AnalysisCertificate = (
            AnalysisCertificate.from_dict(raw_cert)
            if raw_cert.get("kind") == "analysis"
            else Certificate.from_dict(raw_cert)
        )
        status = data.get("status")
        if status not in ("verified", "unverified", "failed"):
            raise InputError(
                f"design status must be 'verified', 'unverified' or 'failed'; got {status!r}",
                argument="status",
            )
        saved = _saved_report(data.get("verification"))
        if (saved is None) != (status == "unverified"):
            raise InputError(
                f"a design with status {status!r} must "
                + ("not " if status == "unverified" else "")
                + "carry a verification report",
                argument="verification",
            )
        timings = dict(_section(data, "timings"))
        timings.pop("total", None)
        _keys("timings", timings, required=_field_names(Timings))
        raw_solver = _section(data, "solver")
        _keys("solver", raw_solver, required=_field_names(SolverInfo, required=True))
        attempts_in = data.get("attempts", [])
        if not isinstance(attempts_in, list):
            raise InputError(
                f"design attempts must be a list; got {type(attempts_in).__name__}",
                argument="attempts",
            )
        attempts = []
        for a in attempts_in:
            if not isinstance(a, Mapping):
                raise InputError("each design attempt must be a mapping", argument="attempts")
            _keys("attempts", a, required=_field_names(SolveAttempt, required=True))
            attempts.append(SolveAttempt(**a))
        plant = as_plant(plant)
        cl = closed_loop(plant, mrc, eid, gains, tracking=options.tracking)
        kind = "analysis" if options.synthesis == "riccati" else "design"
        expected = AnalysisCertificate if options.synthesis == "riccati" else Certificate
        if not isinstance(cert, expected):
            raise InputError(
                f"synthesis={options.synthesis!r} needs a {kind} certificate; the file "
                f"holds a {type(cert).__name__}",
                argument="certificate",
            )
        solver = SolverInfo(**raw_solver)
        report = None
        if saved is not None:
            report = _reverify(plant, mrc, eid, gains, cl, cert, options, solver.solver, saved)
            status = "verified" if report.passed else "failed"
        else:
            _check_fits(cl, cert)
        result = cls(
            gains=gains,
            closed_loop=cl,
            certificate=cert,
            verification=report,
            solver=solver,
            timings=Timings(**timings),
            status=status,
            options=options,
            attempts=tuple(attempts),
        )
        if saved is not None and saved.passed and not result.success:
            assert report is not None
            if options.raise_on_failure:
                raise VerificationError(
                    "the saved design was verified, but it does not verify for the loop "
                    "rebuilt from the plant, MRC and EID filter given (were they the ones "
                    "it was designed for, and is the file unedited?): " + "; ".join(report.reasons)
                )
        return result


def _section(data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    """``data[key]``, which must be a mapping (an InputError naming ``key`` otherwise)."""
    if key not in data:
        raise InputError(f"the design file has no {key!r} section", argument=key)
    value = data[key]
    if not isinstance(value, Mapping):
        raise InputError(
            f"the design file's {key!r} must be a mapping; got {type(value).__name__}",
            argument=key,
        )
    return value


def _field_names(kind: type, *, required: bool = False) -> tuple[str, ...]:
    """The dataclass's field names (only those without a default with ``required``)."""
    return tuple(
        f.name
        for f in dataclasses.fields(kind)
        if not required
        or (f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)
    )


def _keys(
    what: str,
    values: Mapping[str, Any],
    *,
    required: tuple[str, ...],
    allowed: tuple[str, ...] | None = None,
) -> None:
    """Refuse missing and unknown keys of a section, naming them."""
    kinds = {
        "gains": ("Ko", "Km", "L"),
        "timings": _field_names(Timings),
        "solver": _field_names(SolverInfo),
        "attempts": _field_names(SolveAttempt),
        "verification": _field_names(VerificationReport),
    }
    allowed = kinds.get(what, tuple(values)) if allowed is None else allowed
    missing = [k for k in required if k not in values]
    unknown = sorted(str(k) for k in values if k not in allowed)
    if missing or unknown:
        parts = ([f"missing {missing}"] if missing else []) + (
            [f"unknown {unknown}"] if unknown else []
        )
        raise InputError(
            f"the design file's {what!r} has " + " and ".join(parts) + f" keys; expected "
            f"{list(allowed)}",
            argument=what,
        )


def _saved_report(raw: Any) -> VerificationReport | None:
    """The verification report stored in a design file (``None`` when absent)."""
    if raw is None:
        return None
    if not isinstance(raw, Mapping):
        raise InputError(
            f"the design file's 'verification' must be a mapping; got {type(raw).__name__}",
            argument="verification",
        )
    ver = dict(from_json_ready(dict(raw)))
    _keys("verification", ver, required=_field_names(VerificationReport, required=True))
    hf = ver.pop("hf_loop", None)
    if hf is not None:
        if not isinstance(hf, Mapping):
            raise InputError("the saved hf_loop must be a mapping", argument="verification")
        _keys(
            "verification",
            hf,
            required=_field_names(LoopStability, required=True),
            allowed=_field_names(LoopStability),
        )
    margins = ver.get("margins")
    if margins is not None and not isinstance(margins, Mapping):
        raise InputError("the saved margins must be a mapping", argument="verification")
    for key in ("reasons", "notes"):
        if not isinstance(ver[key], list) or not all(isinstance(r, str) for r in ver[key]):
            raise InputError(f"the saved {key} must be a list of strings", argument="verification")
        ver[key] = tuple(ver[key])
    if not isinstance(ver["passed"], bool):
        raise InputError("the saved 'passed' must be a bool", argument="verification")
    for key in _FIGURES:
        value = ver[key]
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
            raise InputError(
                f"the saved {key} must be a number; got {value!r}", argument="verification"
            )
    return VerificationReport(**ver, hf_loop=None if hf is None else LoopStability(**hf))


def _check_fits(cl: ClosedLoop, cert: Certificate | AnalysisCertificate) -> None:
    """The certificate fits the loop (shapes, finite entries), for an unverified design."""
    if isinstance(cert, Certificate):
        _certificate_shape(cl, cert)
    else:
        _check_analysis_fits(cl, cert)


# the numbers of a report that depend on the loop, compared between a saved and a fresh report
_FIGURES = (
    "lmi_max_eig",
    "exact_lmi_max_eig",
    "full_lmi_max_eig",
    "delay_independent_peak",
    "spectral_abscissa_estimate",
)


def _figures(report: VerificationReport) -> np.ndarray:
    """:data:`_FIGURES` of ``report`` as floats (``None`` as NaN)."""
    values = (getattr(report, key) for key in _FIGURES)
    return np.array([np.nan if v is None else float(v) for v in values])


def _reverify(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    gains: Gains,
    cl: ClosedLoop,
    cert: Certificate | AnalysisCertificate,
    opts: DesignOptions,
    solver: str,
    saved: VerificationReport,
) -> VerificationReport:
    """Verify a loaded design on its rebuilt loop; keep the saved margins if the loop matches."""
    hf_loop = None
    if plant.linear_nonlinearity is not None:
        hf_loop = closed_loop(plant, mrc, eid, gains, tracking=opts.tracking, hf="linear")
    general = plant.nonlinearity is not None and hf_loop is None
    if isinstance(cert, AnalysisCertificate):
        report = verify_gains(cl, cert, opts, hf_loop=hf_loop, general_hf=general)
    else:
        _certificate_shape(cl, cert)
        analysis = None
        if opts.formulation == "paper":
            analysis = mean_square_analysis(
                cl, opts, solver=solver if solver in sdp_solvers() else None
            )
        report = verify(cl, cert, opts, hf_loop=hf_loop, general_hf=general, analysis=analysis)
    if saved.margins is None:
        return report
    with np.errstate(invalid="ignore"):
        same = bool(
            np.allclose(_figures(report), _figures(saved), rtol=1e-6, atol=0.0, equal_nan=True)
        )
    if same:
        return dataclasses.replace(report, margins=saved.margins)
    note = (
        "the saved margins were dropped: the loop rebuilt from the plant, MRC and EID "
        "filter given is not the one they were computed for (input_margins recomputes them)"
    )
    return dataclasses.replace(report, notes=(*report.notes, note))


def _raise_if_failed(result: DesignResult, what: str) -> None:
    """Raise ``VerificationError`` for a failed result unless ``raise_on_failure=False``."""
    if result.status == "failed" and result.options.raise_on_failure:
        assert result.verification is not None
        raise VerificationError(
            f"{what} failed verification: "
            + "; ".join(result.verification.reasons)
            + ". (raise_on_failure=False returns the failed result for inspection.)"
        )


# ---------------------------------------------------------------------------
# the designer


class Designer:
    """One design problem, compiled once: solve (for several cutoffs), screen, finish.

    :func:`design_eid_mrc` is ``Designer(...).design()``; the cutoff search
    (:mod:`eidmrc_toolbox.design.cutoff`) uses the same public steps.

    Parameters
    ----------
    plant : StochasticPlant
        The plant.
    mrc : MRC
        The MRC (its cutoff is the scale-1 cutoff of a parametric problem).
    eid : EIDFilter
        The EID filter.
    options : DesignOptions
        Validated options.
    parametric : bool
        Compile the cutoff scale as a cvxpy Parameter (:meth:`solve` with
        ``cutoff_scale``).

    Raises
    ------
    InputError
        Wrong specification types or an unusable solver.
    InfeasibleDesignError
        :func:`~eidmrc_toolbox.design.structure.check_structure` refuses the problem.
    """

    def __init__(
        self,
        plant: StochasticPlant,
        mrc: MRC,
        eid: EIDFilter,
        options: DesignOptions,
        *,
        parametric: bool = False,
    ) -> None:
        for key, obj, kind in (
            ("plant", plant, StochasticPlant),
            ("mrc", mrc, MRC),
            ("eid", eid, EIDFilter),
            ("options", options, DesignOptions),
        ):
            if not isinstance(obj, kind):
                raise InputError(
                    f"{key} must be a {kind.__name__}; got {type(obj).__name__}", argument=key
                )
        if options.synthesis != "lmi":
            raise InputError(
                f"Designer compiles the LMI problem; for synthesis={options.synthesis!r} "
                "call design_eid_mrc or design_riccati",
                argument="options",
            )
        check_structure(
            plant,
            mrc,
            eid,
            tracking=options.tracking,
            formulation=options.formulation,
            decay_rate=options.decay_rate,
        )
        installed = sdp_solvers()
        check_solver(options, installed)
        self.plant, self.mrc, self.eid, self.options = plant, mrc, eid, options
        t0 = time.perf_counter()
        self.problem: DesignLMI = build_problem(plant, mrc, eid, options, parametric=parametric)
        self.build_time = time.perf_counter() - t0
        #: The solvers :meth:`design` tries, in order (:func:`solver_candidates`).
        self.plan: tuple[str, ...] = solver_candidates(self.problem, options, installed)
        #: The solver of the next :meth:`solve` (the plan's first).
        self.solver: str = self.plan[0]
        self.cutoff_scale = 1.0
        self._outcome: SolveOutcome | None = None

    def _solver_options(self) -> dict[str, Any] | None:
        """The user's ``solver_options``: for the chosen solver only (with ``"auto"``)."""
        return self.options.solver_options if self.solver == self.plan[0] else {}

    def solve(self, *, cutoff_scale: float | None = None) -> SolveOutcome:
        """Solve the problem (at ``wm -> cutoff_scale wm`` for a parametric one).

        Parameters
        ----------
        cutoff_scale : float, optional
            Only for ``parametric=True``; a positive finite number for which
            ``mrc.with_cutoff_scale(cutoff_scale)`` exists.

        Returns
        -------
        SolveOutcome

        Raises
        ------
        InputError
            ``cutoff_scale`` is not positive and finite, makes the cutoff or
            the LMI data overflow, or is given to a non-parametric problem.
        """
        if cutoff_scale is not None:
            if not self.problem.parametric:
                raise InputError(
                    "cutoff_scale needs a parametric Designer (parametric=True)",
                    argument="cutoff_scale",
                )
            scale = as_positive_scalar("cutoff_scale", cutoff_scale)
            try:
                self.mrc.with_cutoff_scale(scale)  # the scaled cutoff must be finite
            except InputError:
                raise InputError(
                    f"cutoff_scale {scale:g} makes the MRC cutoff overflow "
                    f"(largest |wm| entry {float(np.max(np.abs(self.mrc.wm))):g})",
                    argument="cutoff_scale",
                ) from None
            self.problem.set_parameters(wm_scale=scale)
            self.cutoff_scale = scale
        try:
            self._outcome = solve(
                self.problem,
                self.options,
                solver=self.solver,
                solver_options=self._solver_options(),
            )
        except ValueError as exc:
            if isinstance(exc, InputError) or "NaN or Inf" not in str(exc):
                raise
            raise InputError(
                f"the LMI data overflow at cutoff_scale {self.cutoff_scale:g} (cvxpy: {exc})",
                argument="cutoff_scale",
            ) from None
        return self._outcome

    @property
    def current_mrc(self) -> MRC:
        """The MRC at the current cutoff scale."""
        if self.cutoff_scale == 1.0:
            return self.mrc
        return self.mrc.with_cutoff_scale(self.cutoff_scale)

    def screen(self) -> tuple[bool, Gains]:
        """Quick check of the current solution: the reduced LMI rebuilt from the loop.

        The first check of :func:`~eidmrc_toolbox.design.verification.verify`
        (``<= -margin / 2``), without the spectrum.

        Returns
        -------
        passed : bool
        gains : Gains
        """
        gains = self.problem.gains()
        cl = closed_loop(
            self.plant, self.current_mrc, self.eid, gains, tracking=self.options.tracking
        )
        lam = reduced_lmi_max_eig(cl, self.problem.certificate())
        return bool(lam <= -0.5 * self.options.margin), gains

    def finish(
        self,
        *,
        solve_time: float = 0.0,
        gain_scale: float | None = None,
        solves: int = 1,
    ) -> DesignResult:
        """Gains, certificate, verification and result of the current solution.

        Parameters
        ----------
        solve_time : float
            Wall-clock seconds of the solve(s), for ``Timings``.
        gain_scale : float, optional
            The ``kappa`` found by ``objective="min_gain"``.
        solves : int
            Solver calls that led to this result.

        Returns
        -------
        DesignResult

        Raises
        ------
        VerificationError
            Verification failed and ``raise_on_failure`` is true.
        """
        result = self._finish(solve_time=solve_time, gain_scale=gain_scale, solves=solves)
        _raise_if_failed(result, "the designed gains")
        return result

    def _finish(
        self,
        *,
        solve_time: float,
        gain_scale: float | None,
        solves: int,
        margins_if_failed: bool = True,
        attempts: tuple[SolveAttempt, ...] = (),
    ) -> DesignResult:
        """:meth:`finish` without raising; margins of refused gains only if asked."""
        opts, plant, mrc = self.options, self.plant, self.current_mrc
        outcome = self._outcome
        if outcome is None:
            raise InputError("solve the problem before finishing it", argument="designer")
        t2 = time.perf_counter()
        # everything the problem layer gives, before handing on to verification
        gains = self.problem.gains()
        cert = self.problem.certificate()
        info = SolverInfo(
            solver=self.solver,
            status=outcome.status,
            solve_time=outcome.solve_time,
            num_iters=outcome.num_iters,
            lmi_dimension=self.problem.main_lmi_dim,
            num_variables=self.problem.num_variables,
            num_solves=solves,
            gain_scale=gain_scale,
        )
        cl = closed_loop(plant, mrc, self.eid, gains, tracking=opts.tracking)
        report = None
        if opts.verify:
            hf_loop = None
            if plant.linear_nonlinearity is not None:
                hf_loop = closed_loop(
                    plant, mrc, self.eid, gains, tracking=opts.tracking, hf="linear"
                )
            general = plant.nonlinearity is not None and hf_loop is None
            analysis = (
                mean_square_analysis(cl, opts, solver=self.solver)
                if opts.formulation == "paper"
                else None
            )
            report = verify(cl, cert, opts, hf_loop=hf_loop, general_hf=general, analysis=analysis)
            if opts.report_margins and (report.passed or margins_if_failed):
                margins = input_margins(plant, mrc, self.eid, gains, tracking=opts.tracking)
                report = dataclasses.replace(report, margins=margins)
        t3 = time.perf_counter()
        status = "unverified" if report is None else ("verified" if report.passed else "failed")
        result = DesignResult(
            gains=gains,
            closed_loop=cl,
            certificate=cert,
            verification=report,
            solver=info,
            timings=Timings(build=self.build_time, solve=solve_time, verify=t3 - t2),
            status=status,
            options=opts,
            attempts=attempts,
        )
        return result

    def _solve_objective(self) -> tuple[float | None, int]:
        """Solve for the options' objective with :attr:`solver`; ``(kappa, solves)``."""
        if self.options.objective == "min_gain":
            search = minimise_gain_scale(
                self.problem,
                self.options,
                solver=self.solver,
                solver_options=self._solver_options(),
            )
            self._outcome = search.outcome
            return search.scale, search.solves
        raise_unless_accepted(self.solve(), self.options)
        return None, 1

    def design(self) -> DesignResult:
        """Solve for the options' objective, then finish (verify); re-solve once if refused.

        The solvers of :attr:`plan` are tried in order (one for an explicit
        solver name; with ``"auto"`` the size rule's choice, then the other):
        the next one runs when verification refuses the gains or the solve
        fails (any status but ``"optimal"`` or an infeasibility verdict). Every
        run is recorded in ``DesignResult.attempts``.

        Returns
        -------
        DesignResult

        Raises
        ------
        InfeasibleDesignError
            The LMIs are infeasible, or no solver gave a usable solution.
        VerificationError
            Verification refused the last solver's gains and ``raise_on_failure`` is true.
        """
        attempts: list[SolveAttempt] = []
        refused: DesignResult | None = None
        for i, name in enumerate(self.plan):
            last = i == len(self.plan) - 1
            self.solver = name
            t1 = time.perf_counter()
            try:
                kappa, solves = self._solve_objective()
            except InfeasibleDesignError as exc:
                attempts.append(
                    SolveAttempt(name, exc.status, time.perf_counter() - t1, None, str(exc))
                )
                if exc.status == "infeasible" or (last and refused is None):
                    raise _with_attempts(exc, attempts) from None
                if last:  # the re-solve gave nothing: the refused gains are the answer
                    assert refused is not None
                    return self._conclude(refused, attempts)
                continue
            solve_time = time.perf_counter() - t1
            result = self._finish(
                solve_time=solve_time, gain_scale=kappa, solves=solves, margins_if_failed=False
            )
            ver = result.verification
            attempts.append(
                SolveAttempt(
                    name,
                    result.solver.status,
                    solve_time,
                    None if ver is None else bool(ver.passed),
                    "; ".join(ver.reasons) if ver is not None else "",
                )
            )
            if result.status != "failed" or last:
                return self._conclude(result, attempts)
            refused = result
        raise AssertionError("unreachable: the plan is never empty")  # pragma: no cover

    def _conclude(self, result: DesignResult, attempts: list[SolveAttempt]) -> DesignResult:
        """The returned result: the attempts recorded, margins added, raised if failed."""
        ver = result.verification
        if ver is not None and ver.margins is None and self.options.report_margins:
            margins = input_margins(
                self.plant,
                self.current_mrc,
                self.eid,
                result.gains,
                tracking=self.options.tracking,
            )
            result = dataclasses.replace(
                result, verification=dataclasses.replace(ver, margins=margins)
            )
        result = dataclasses.replace(result, attempts=tuple(attempts))
        _raise_if_failed(result, "the designed gains")
        return result


def _with_attempts(
    exc: InfeasibleDesignError, attempts: list[SolveAttempt]
) -> InfeasibleDesignError:
    """``exc``, its message listing the earlier attempts when there were any."""
    if len(attempts) < 2:
        return exc
    before = "; ".join(f"{a.solver}: {a.reason or a.status}" for a in attempts[:-1])
    return InfeasibleDesignError(
        f"{exc} (re-solve after: {before})", status=exc.status, hint=exc.hint
    )


def design_eid_mrc(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    options: DesignOptions | None = None,
    **kwargs: Any,
) -> DesignResult:
    """Design ``Ko``, ``Km``, ``L`` from the LMIs of Theorem 3.1 and verify them.

    Parameters
    ----------
    plant : StochasticPlant
        The plant.
    mrc : MRC
        The MRC, with ``n`` channels (state tracking) or ``q`` (output tracking).
    eid : EIDFilter
        The EID filter.
    options : DesignOptions, optional
        All options at once (the same object the TOML ``[design]`` table and
        the JSON results use); keyword arguments override its fields.
    **kwargs
        Any field of :class:`~eidmrc_toolbox.design.options.DesignOptions`,
        listed under Other Parameters.

    Other Parameters
    ----------------
    sigma, rho, gamma : float
        Block weights of ``X~ = diag(sigma X1, rho X~2, X3, gamma X4)`` (paper:
        1, 1, 1e-6). They do not change the feasible gains (module notes).
    eps, beta : float
        (15) ``Z~ <= eps X~`` and the relaxation ``||C X~2 - X2 C||^2 < beta`` of
        (16); used by ``formulation="paper"`` / ``structure="relaxed"``.
    tracking : {"state", "output"}
    formulation : {"exact", "paper"}
        ``exact``: (E) of :mod:`eidmrc_toolbox.design.problem`, which certifies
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
        ``"auto"`` (default) or any installed SDP solver (:func:`sdp_solvers`).
        ``"auto"`` picks by the size of the main LMI
        (:func:`~eidmrc_toolbox.design.solver_choice.choose_solver`, with the
        measurements behind the threshold): Clarabel (interior point,
        accurate, the choice for F-18-sized problems whose certificates span
        many decades) up to dimension
        :data:`~eidmrc_toolbox.design.solver_choice.AUTO_CLARABEL_MAX_DIMENSION`,
        SCS (first order) above, where Clarabel's time and memory grow about
        as ``D^6``. When verification refuses the gains or the solve fails, it
        re-solves once with the other solver; ``attempts`` of the result
        records every run. SCS's lower accuracy does not weaken the result:
        the verification recomputes the LMI from the closed loop of the
        returned gains without the solver, so a too-loose solution fails
        verification instead of being returned. An explicit name is used
        alone.
    solver_options : dict, optional
        Passed to ``cvxpy.Problem.solve`` (e.g. ``{"max_iters": 20000}`` for
        SCS, on top of :data:`~eidmrc_toolbox.design.solver_choice.SCS_SETTINGS`);
        with ``"auto"`` they go to the first solver only. Options the solver
        rejects raise :class:`InputError`.
    verify : bool
        Run :func:`~eidmrc_toolbox.design.verification.verify` (default). With
        ``False`` the result has ``status="unverified"``. This and the other
        flags must be real bools.
    raise_on_failure : bool
        Raise :class:`VerificationError` when verification fails (default); with
        ``False`` return ``status="failed"``.
    accept_inaccurate : bool
        Treat ``optimal_inaccurate`` (or a solve stopped by an iteration limit,
        ``user_limit``) as a candidate for verification instead of raising.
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
    synthesis : {"lmi", "riccati"}
        ``lmi`` (default): the LMIs above. ``riccati``: :func:`design_riccati`
        (LQR state gain, fast or Kalman observer), verified by a mean-square
        analysis certificate; it reaches input disk margins near 1 where LMI
        designs land near 0.002.
    bandwidth : float, optional
        ``riccati``: ``wc`` (rad/s) of the default input weight
        ``R = (sigma_min(B1) / wc)^2 I`` (default four times the largest MRC cutoff).
    observer : {"fast", "kalman"}
        ``riccati``: ``A - L C = -wo I`` (square invertible ``C``) or a Kalman filter.
    observer_speed : float, optional
        ``riccati``: ``wo`` (default ``1000 wc``) or the Kalman weight (default ``wc^2``).
    report_margins : bool
        Put the margins at the plant input (disk, per channel, input delay,
        bandwidth of ``T``; ``loop_shape(...).margins()``) into the
        verification report (default; about a second for F-18).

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
    plant = as_plant(plant)  # a control.StateSpace is converted here
    opts = DesignOptions.resolve(options, kwargs)
    if opts.synthesis == "riccati":
        return _design_riccati(plant, mrc, eid, opts)
    return Designer(plant, mrc, eid, opts).design()


def design_riccati(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    options: DesignOptions | None = None,
    **kwargs: Any,
) -> DesignResult:
    """Riccati gains (LQR state gain, fast or Kalman observer), verified like an LMI design.

    ``design_eid_mrc(..., synthesis="riccati")``. The gains come from
    :func:`~eidmrc_toolbox.design.riccati.riccati_gains` (``bandwidth``,
    ``observer``, ``observer_speed``, ``decay_rate`` of the options; weights
    derived from the plant, documented there). The Riccati equations give no
    Lyapunov-Krasovskii certificate, so verification
    (:func:`~eidmrc_toolbox.design.verification.verify_gains`) asks the
    mean-square analysis LMI for one (posed in balanced coordinates when the
    raw loop is too badly scaled for the solver) and checks it in numpy, next
    to the delay-independent check and the delay spectrum.

    Parameters
    ----------
    plant : StochasticPlant
        The plant.
    mrc : MRC
        The MRC.
    eid : EIDFilter
        The EID filter.
    options : DesignOptions, optional
        All options at once; ``synthesis`` is set to ``"riccati"``.
    **kwargs
        Fields of :class:`~eidmrc_toolbox.design.options.DesignOptions`.

    Returns
    -------
    DesignResult
        ``certificate`` is the
        :class:`~eidmrc_toolbox.design.certificate.AnalysisCertificate`.

    Raises
    ------
    InputError
        Bad options or specifications, or a Riccati equation without a
        stabilising solution.
    VerificationError
        Verification fails and ``raise_on_failure`` is true.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> res = design_riccati(ex.plant, ex.mrc, ex.eid)
    >>> res.success, res.verification.mean_square_certified
    (True, True)
    >>> bool(res.margins["disk_margin"] >= 1.0)
    True
    """
    plant = as_plant(plant)
    opts = DesignOptions.resolve(options, {**kwargs, "synthesis": "riccati"})
    return _design_riccati(plant, mrc, eid, opts)


def _design_riccati(
    plant: StochasticPlant, mrc: MRC, eid: EIDFilter, opts: DesignOptions
) -> DesignResult:
    t0 = time.perf_counter()
    des = riccati_gains(
        plant,
        mrc,
        eid,
        tracking=opts.tracking,
        bandwidth=opts.bandwidth,
        observer=opts.observer,
        observer_speed=opts.observer_speed,
        decay_rate=opts.decay_rate,
    )
    gains = des.gains
    cl = closed_loop(plant, mrc, eid, gains, tracking=opts.tracking)
    t1 = time.perf_counter()
    analysis = mean_square_analysis(cl, opts)
    t2 = time.perf_counter()
    report = None
    if opts.verify:
        hf_loop = None
        if plant.linear_nonlinearity is not None:
            hf_loop = closed_loop(plant, mrc, eid, gains, tracking=opts.tracking, hf="linear")
        general = plant.nonlinearity is not None and hf_loop is None
        margins = (
            input_margins(plant, mrc, eid, gains, tracking=opts.tracking)
            if opts.report_margins
            else None
        )
        report = verify_gains(
            cl, analysis, opts, hf_loop=hf_loop, general_hf=general, margins=margins
        )
    t3 = time.perf_counter()
    N = cl.order
    k = cl.partition["xm"].stop - cl.partition["xm"].start
    status = "unverified" if report is None else ("verified" if report.passed else "failed")
    result = DesignResult(
        gains=gains,
        closed_loop=cl,
        certificate=analysis,
        verification=report,
        solver=SolverInfo(
            solver=opts.solver,
            status=analysis.status,
            solve_time=t2 - t1,
            num_iters=None,
            lmi_dimension=N + k,
            num_variables=N * (N + 1) // 2 + k * (k + 1) // 2,
        ),
        timings=Timings(build=t1 - t0, solve=t2 - t1, verify=t3 - t2),
        status=status,
        options=opts,
    )
    _raise_if_failed(result, "the Riccati gains")
    return result

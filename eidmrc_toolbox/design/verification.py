"""Verification of a design in numpy: no solver, no cvxpy, usable on a saved certificate.

:func:`verify` takes the closed loop (14) rebuilt from the gains
(:func:`~eidmrc_toolbox.closed_loop.closed_loop`) and a plain
:class:`~eidmrc_toolbox.design.certificate.Certificate`, rebuilds the LMIs from
the closed-loop matrices alone and checks them, then checks deterministic
stability with the delay spectrum and the delay-independent test. It never
imports cvxpy: a certificate loaded from a JSON file can be checked on a
machine without a solver.

:func:`verify_gains` checks gains that come without a design certificate (the
Riccati synthesis): delay-independent stability, the delay spectrum and a
mean-square analysis certificate, all in numpy. :func:`input_margins` adds the
margins at the plant input (:func:`~eidmrc_toolbox.loop_response.loop_shape`,
python-control, on a grid chosen from the loop) to either report.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..closed_loop import ClosedLoop
from ..eid import EIDFilter
from ..errors import ConvergenceError, InputError
from ..gains import Gains
from ..mrc import MRC
from ..plant import StochasticPlant
from ..spectrum import delay_independent_check_matrices, delay_spectrum
from .certificate import AnalysisCertificate, Certificate, certificate_scalars
from .matrices import decoupled_residual, lmi_matrix, mean_square_matrix, reduced_indices
from .options import FORMULATIONS, DesignOptions

__all__ = [
    "LoopStability",
    "VerificationReport",
    "full_lmi_max_eig",
    "input_margins",
    "reduced_lmi_max_eig",
    "verify",
    "verify_gains",
]

_AUTO_SPECTRUM = 400  # largest generator size N + k M that spectrum="auto" computes


# ---------------------------------------------------------------------------
# reports


@dataclass(frozen=True)
class LoopStability:
    """Deterministic stability evidence for one delay loop (see :func:`verify`).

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
    axis_tolerance : float
        The spectrum's accuracy
        (:attr:`~eidmrc_toolbox.spectrum.DelaySpectrum.axis_tolerance`): the
        abscissa counts as below ``-α`` only when it is below ``-α`` minus this,
        so a root on the axis is not called stable (0 when there is no spectrum).
    """

    spectral_abscissa: float | None
    spectral_abscissa_estimate: float | None
    spectrum_converged: bool
    delay_independent: bool
    delay_independent_peak: float
    shift: float = 0.0
    axis_tolerance: float = 0.0

    def spectrum_below(self, bound: float) -> bool:
        """The converged abscissa lies below ``bound`` by more than :attr:`axis_tolerance`."""
        return self.spectral_abscissa is not None and bool(
            self.spectral_abscissa < bound - self.axis_tolerance
        )


@dataclass(frozen=True)
class VerificationReport:
    """Solver-independent checks of a design (see :func:`verify`).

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
    full_lmi_max_eig : float
        Largest eigenvalue of the full LMI with every completed ``Y~`` block,
        diagonally scaled (:func:`full_lmi_max_eig`; must be negative).
    margin : float
    certificate_min_eig : float
        Smallest eigenvalue of ``X~``, ``Y~`` and ``Y4`` (must be positive).
    derivation_residual : float
        ``||(Ahat X~ + X~ Ahat')_numpy - (solver block)|| / ||.||``: zero up to
        rounding when ``L C X~2 = W2 C`` holds (SVD structure); NaN when the
        certificate does not carry the solver's block.
    structure_residual : float
        ``||C X~2 - X2 C|| / ||C X~2||`` (NaN without ``C`` or the blocks).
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
    margins : dict or None
        Margins at the plant input (:func:`input_margins`: disk margin and its
        frequency, per-channel gain / phase / delay margins, the common input
        delay margin, the bandwidth of ``T``); ``None`` when not computed.
    """

    passed: bool
    reasons: tuple[str, ...]
    notes: tuple[str, ...]
    formulation: str
    lmi_max_eig: float
    exact_lmi_max_eig: float
    full_lmi_max_eig: float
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
    margins: dict[str, Any] | None = None


# ---------------------------------------------------------------------------
# checks


def _loop_stability(
    cl: ClosedLoop, shift: float, opts: DesignOptions, *, spectrum_unless_certified: bool = False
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
    estimate, converged, note, tolerance = None, False, "", 0.0
    nodes = opts.spectrum_max_nodes
    size = cl.order + (cl.order - cl.partition["xm"].start) * nodes
    certified = spectrum_unless_certified and bool(di.stable_for_all_delays)
    if opts.spectrum == "auto" and certified:
        note = "delay spectrum not needed: the delay-independent check proves stability"
    elif opts.spectrum is True or (opts.spectrum == "auto" and size <= _AUTO_SPECTRUM):
        try:
            sp = delay_spectrum(cl, count=2, strict=False, max_nodes=nodes)
            estimate, converged = float(sp.abscissa), bool(sp.converged)
            tolerance = sp.axis_tolerance
        except ConvergenceError as exc:  # pragma: no cover - strict=False does not raise
            note = f"delay spectrum failed: {exc}"
        if estimate is not None and not converged:
            note = (
                f"delay spectrum not converged within spectrum_max_nodes={nodes} "
                f"(estimate {estimate:.4g}, not a bound)"
            )
    elif opts.spectrum is False:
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
        axis_tolerance=tolerance,
    )
    return evidence, note


def _hf_checks(
    hf_loop: ClosedLoop, alpha: float, opts: DesignOptions
) -> tuple[LoopStability, list[str], list[str]]:
    """Stability of the loop with the linear ``Hf`` (not covered by the certificate)."""
    # Only stability is asked of this loop, so a delay-independent proof is enough (and
    # saves a second spectrum); with a decay rate the spectrum is still wanted for the note.
    ev, note = _loop_stability(hf_loop, 0.0, opts, spectrum_unless_certified=alpha == 0)
    reasons: list[str] = []
    notes: list[str] = []
    what = (
        "the loop as simulated, with the plant's linear Hf = H x "
        "(closed_loop(..., hf='linear'); the certificate assumes Hf = 0)"
    )
    if ev.spectrum_converged:
        assert ev.spectral_abscissa is not None
        if not ev.spectrum_below(0.0):
            reasons.append(f"{what} is unstable: spectral abscissa {ev.spectral_abscissa:.4g}")
        elif not ev.spectrum_below(-alpha):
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


def reduced_lmi_max_eig(cl: ClosedLoop, certificate: Certificate) -> float:
    """Largest eigenvalue of the certificate's LMI on the rows the reductions keep.

    The formulation's LMI (:func:`lmi_matrix`) rebuilt from the closed loop,
    restricted to :func:`reduced_indices`; ``Y1..Y3`` do not enter these rows.
    The solver imposed ``<= -margin I`` there.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop of the gains.
    certificate : Certificate
        Its ``X_tilde``, ``Y_tilde``, ``formulation`` and ``decay_rate`` are used.

    Returns
    -------
    float
    """
    M = lmi_matrix(
        cl,
        certificate.X_tilde,
        certificate.Y_tilde,
        formulation=certificate.formulation,
        decay_rate=certificate.decay_rate,
    )
    idx = reduced_indices(cl, certificate.formulation)
    return float(np.linalg.eigvalsh(M[np.ix_(idx, idx)])[-1])


def full_lmi_max_eig(cl: ClosedLoop, certificate: Certificate) -> float:
    """Largest eigenvalue of the *full* LMI with every ``Y~`` block, diagonally scaled.

    The completed ``Y~`` blocks are ``(2 / delta) X~i^2``, many decades larger
    than the rest, so the LMI is first scaled by the congruence ``D M D`` with
    ``D = diag(|M_ii|^{-1/2})``; by Sylvester's law of inertia the scaled
    matrix is negative definite exactly when the LMI is, and its eigenvalues
    are of order one, so rounding cannot flip the sign of a clear result.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop of the gains.
    certificate : Certificate
        The certificate with its completed ``Y_tilde``.

    Returns
    -------
    float
        Negative iff the full LMI holds (strictly).
    """
    M = lmi_matrix(
        cl,
        certificate.X_tilde,
        certificate.Y_tilde,
        formulation=certificate.formulation,
        decay_rate=certificate.decay_rate,
    )
    d = np.abs(np.diag(M))
    scale = 1.0 / np.sqrt(np.where(d > 0, d, 1.0))
    return float(np.linalg.eigvalsh(scale[:, None] * M * scale[None, :])[-1])


def _check_loop(name: str, cl: Any) -> ClosedLoop:
    if not isinstance(cl, ClosedLoop):
        raise InputError(
            f"{name} must be a ClosedLoop (eidmrc_toolbox.closed_loop(plant, mrc, eid, "
            f"gains)); got {type(cl).__name__}",
            argument=name,
        )
    return cl


def _finite_matrix(what: str, value: Any, shape: tuple[int, int], argument: str) -> np.ndarray:
    """``value`` as a float array of ``shape`` with finite entries, else an InputError."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != shape:
        got = "not an array of numbers" if arr is None else f"shape {arr.shape}"
        raise InputError(
            f"{what} must be {shape} for this closed loop; got {got}", argument=argument
        )
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must have finite entries (no NaN or inf)", argument=argument)
    return arr


def _type_hint(value: Any, other: type, other_hint: str, reader: str) -> str:
    """What to say of a wrong-typed certificate: the other kind's checker, or its reader."""
    if isinstance(value, other):
        return f" ({other_hint})"
    if isinstance(value, Mapping):
        return f" ({reader}.from_dict reads a mapping)"
    return ""


def _certificate_shape(cl: ClosedLoop, certificate: Certificate) -> None:
    """The certificate fits ``cl``: its type, shapes, finite entries and scalars."""
    if not isinstance(certificate, Certificate):
        hint = _type_hint(
            certificate,
            AnalysisCertificate,
            "an AnalysisCertificate is checked by verify_gains",
            "Certificate",
        )
        raise InputError(
            f"certificate must be a Certificate; got {type(certificate).__name__}{hint}",
            argument="certificate",
        )
    N = cl.order
    k = cl.partition["xm"].stop - cl.partition["xm"].start
    for name in ("X_tilde", "Y_tilde"):
        _finite_matrix(f"certificate {name}", getattr(certificate, name), (N, N), "certificate")
    if "Y4" not in certificate.blocks:
        raise InputError(
            f"certificate blocks must hold Y4 of shape ({k}, {k})", argument="certificate"
        )
    _finite_matrix("certificate block Y4", certificate.blocks["Y4"], (k, k), "certificate")
    if certificate.formulation not in FORMULATIONS:
        raise InputError(
            f"certificate formulation must be one of {FORMULATIONS}; "
            f"got {certificate.formulation!r}",
            argument="certificate",
        )
    try:
        certificate_scalars(certificate.margin, certificate.decay_rate)
    except InputError as exc:
        raise InputError(f"certificate {exc}", argument="certificate") from None


def _check_analysis_fits(cl: ClosedLoop, analysis: Any) -> None:
    """``analysis`` is None or an AnalysisCertificate whose matrices fit ``cl``."""
    if analysis is None:
        return
    if not isinstance(analysis, AnalysisCertificate):
        hint = _type_hint(
            analysis,
            Certificate,
            "a design Certificate is checked by verify",
            "AnalysisCertificate",
        )
        raise InputError(
            f"analysis must be an AnalysisCertificate or None; got {type(analysis).__name__}{hint}",
            argument="analysis",
        )
    N = cl.order
    k = cl.partition["xm"].stop - cl.partition["xm"].start
    if analysis.P_bar is not None:
        _finite_matrix("analysis P_bar", analysis.P_bar, (N, N), "analysis")
    if analysis.Q_m is not None:
        _finite_matrix("analysis Q_m", analysis.Q_m, (k, k), "analysis")


def _check_hf_loop(cl: ClosedLoop, hf_loop: Any) -> ClosedLoop | None:
    """``hf_loop`` is None or ``closed_loop(..., hf="linear")`` of the same gains as ``cl``.

    The two loops differ only where a linear ``Hf = H x`` enters (14): ``H`` on
    ``xo`` and ``xd`` in the ``xd`` row, ``-T H`` on both in the ``xm`` row
    (``-H`` for state tracking). Everything else (the gains' rows, the delayed
    and diffusion terms, the delay, the partition) must be equal.
    """
    if hf_loop is None:
        return None
    hl = _check_loop("hf_loop", hf_loop)
    what = "hf_loop must be closed_loop(..., hf='linear') of the same plant, MRC, EID and gains"
    if (
        hl.order != cl.order
        or hl.partition != cl.partition
        or hl.tracking != cl.tracking
        or hl.delay != cl.delay
    ):
        raise InputError(
            f"{what}: its order, partition, tracking or delay differ from closed_loop's",
            argument="hf_loop",
        )
    scale = max(float(np.max(np.abs(cl.A), initial=0.0)), 1.0)
    tol = 1e-9 * scale
    xo, xd, xm = cl.partition["xo"], cl.partition["xd"], cl.partition["xm"]
    n = xo.stop - xo.start
    D = hl.A - cl.A
    mask = np.ones_like(D, dtype=bool)
    mask[xd, : 2 * n] = False
    mask[xm, : 2 * n] = False
    same = (
        np.allclose(hl.Ad, cl.Ad, rtol=0.0, atol=tol)
        and np.allclose(hl.As, cl.As, rtol=0.0, atol=tol)
        and bool(np.all(np.abs(D[mask]) <= tol))
    )
    H, TH = D[xd, xo], D[xm, xo]
    shaped = bool(
        np.allclose(D[xd, xd], H, rtol=0.0, atol=tol)
        and np.allclose(D[xm, xd], TH, rtol=0.0, atol=tol)
        and (cl.tracking != "state" or np.allclose(TH, -H, rtol=0.0, atol=tol))
    )
    if not (same and shaped):
        raise InputError(
            f"{what}: its matrices differ from closed_loop's beyond the Hf terms "
            "(another loop's gains or specifications?)",
            argument="hf_loop",
        )
    return hl


def _check_flags(general_hf: Any, margins: Any) -> None:
    if not isinstance(general_hf, (bool, np.bool_)):
        raise InputError(
            f"general_hf must be a bool; got {type(general_hf).__name__}", argument="general_hf"
        )
    if margins is not None and not isinstance(margins, Mapping):
        raise InputError(
            f"margins must be a mapping (input_margins' dict) or None; got "
            f"{type(margins).__name__}",
            argument="margins",
        )


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(float(np.linalg.norm(a)), 1e-300))


def verify(
    closed_loop: ClosedLoop,
    certificate: Certificate,
    options: DesignOptions | None = None,
    *,
    hf_loop: ClosedLoop | None = None,
    general_hf: bool = False,
    analysis: AnalysisCertificate | None = None,
    margins: dict[str, Any] | None = None,
) -> VerificationReport:
    """Check gains (through their closed loop) and a certificate without any solver.

    1. Rebuild the formulation's LMI in numpy from ``closed_loop`` and the
       certificate; its largest eigenvalue on the rows kept by the lossless
       reductions must be ``<= -margin / 2`` (half the margin may be lost to
       solver tolerance), the dropped rows must be decoupled, and the *full*
       LMI with every completed ``Y~`` block must be negative definite.
    2. ``X~`` and ``Y~`` positive definite.
    3. Delay-independent check of the loop shifted by ``decay_rate`` and the
       rightmost roots at the actual period: the abscissa must be below
       ``-decay_rate`` (if the spectrum does not converge within
       ``spectrum_max_nodes`` the delay-independent check decides). For the
       exact formulation a failing delay-independent check next to a passing
       LMI is a numerically marginal design and fails.
    4. Mean-square stability: the design certificate itself (``exact``) or,
       for ``paper``, the ``analysis`` certificate checked in numpy
       (:func:`mean_square_matrix`).
    5. With ``hf_loop`` (the loop with a linear ``Hf``, which the certificate
       does not cover): the same deterministic checks, requiring stability.

    Parameters
    ----------
    closed_loop : ClosedLoop
        The loop (14) (``Hf = 0``) of the gains to check.
    certificate : Certificate
        From the solver or :meth:`Certificate.load`; its formulation, margin
        and decay rate say what it claims.
    options : DesignOptions, optional
        ``spectrum`` and ``spectrum_max_nodes`` (defaults otherwise).
    hf_loop : ClosedLoop, optional
        ``closed_loop(..., hf="linear")`` of the same gains, when the plant's
        ``Hf`` is linear; checked to equal ``closed_loop`` except where ``Hf``
        enters (14), so another loop's evidence is refused.
    general_hf : bool
        The plant has a general (non-linear) ``Hf``: only noted.
    analysis : AnalysisCertificate, optional
        A mean-square certificate for the fixed gains (needed by ``paper``).
    margins : dict, optional
        :func:`input_margins` of the gains, stored in the report as is.

    Returns
    -------
    VerificationReport

    Raises
    ------
    InputError
        An argument of the wrong type; a certificate that does not fit the
        closed loop (shapes, non-finite entries, unknown formulation, a margin
        that is not positive or a negative decay rate); an ``analysis`` whose
        matrices do not fit it; an ``hf_loop`` that is not the linear-``Hf``
        loop of the same gains and specifications (it differs from
        ``closed_loop`` beyond the ``Hf`` terms).

    Examples
    --------
    >>> from eidmrc_toolbox import closed_loop
    >>> from eidmrc_toolbox.design import design_eid_mrc
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> res = design_eid_mrc(ex.plant, ex.mrc, ex.eid, verify=False)
    >>> verify(res.closed_loop, res.certificate).passed
    True
    """
    opts = DesignOptions() if options is None else options
    if not isinstance(opts, DesignOptions):
        raise InputError(
            f"options must be a DesignOptions; got {type(opts).__name__}", argument="options"
        )
    cl, cert = _check_loop("closed_loop", closed_loop), certificate
    _certificate_shape(cl, cert)
    _check_analysis_fits(cl, analysis)
    hf_loop = _check_hf_loop(cl, hf_loop)
    _check_flags(general_hf, margins)
    formulation, alpha, margin = cert.formulation, cert.decay_rate, cert.margin
    reasons: list[str] = []
    notes: list[str] = []
    lam = reduced_lmi_max_eig(cl, cert)
    if formulation == "exact":
        lam_exact = lam
    else:
        lam_exact = reduced_lmi_max_eig(
            cl, Certificate(cert.X_tilde, cert.Y_tilde, "exact", margin, alpha, cert.blocks)
        )
    if lam > -0.5 * margin:
        reasons.append(
            f"the {formulation} LMI rebuilt from the closed loop has max eigenvalue "
            f"{lam:.3g} > -margin/2 = {-0.5 * margin:.3g}"
        )
    full = full_lmi_max_eig(cl, cert)
    if not full < 0:
        reasons.append(
            f"the full {formulation} LMI with the completed Y~ is not negative definite "
            f"(scaled max eigenvalue {full:.3g})"
        )
    dec = decoupled_residual(cl)
    if dec > 0:
        reasons.append(f"rows dropped by the reductions are coupled ({dec:.3g})")
    cmin = float(
        min(
            np.linalg.eigvalsh(0.5 * (B + B.T))[0]
            for B in (cert.X_tilde, cert.Y_tilde, cert.blocks["Y4"])
        )
    )
    if not cmin > 0:
        reasons.append(f"certificate not positive definite (min eigenvalue {cmin:.3g})")
    Xt = cert.X_tilde
    lyap_np = cl.A @ Xt + Xt @ cl.A.T + 2.0 * alpha * Xt
    deriv = float("nan")
    if cert.solver_lyapunov is not None:
        deriv = _relative(lyap_np, cert.solver_lyapunov)
    struct = float("nan")
    if cert.output_matrix is not None and {"Xt2", "X2"} <= set(cert.blocks):
        C = cert.output_matrix
        struct = _relative(C @ cert.blocks["Xt2"], cert.blocks["X2"] @ C)
        if struct > 1e-8:
            notes.append(
                f"C X~2 = X2 C holds only to {struct:.2g} (relative): L C X~2 != W2 C, "
                f"the solver's Lyapunov block differs from the true one by {deriv:.2g}"
            )
    # deterministic stability of the certified loop (14)
    ev, note = _loop_stability(cl, alpha, opts)
    if ev.spectrum_converged:
        assert ev.spectral_abscissa is not None
        if not ev.spectrum_below(-alpha):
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
        ms_ok, ms_src = bool(lam <= -0.5 * margin and cmin > 0 and full < 0), "design certificate"
    else:
        notes.append(
            f"the paper's LMI lacks X~ Qb X~; with its certificate the exact LMI has "
            f"max eigenvalue {lam_exact:.3g}"
        )
        ms_ok, msg = _check_analysis(cl, analysis, alpha)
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
    return _report(
        reasons,
        notes,
        ev,
        hf_model,
        hf_ev,
        margins,
        formulation=formulation,
        lmi_max_eig=lam,
        exact_lmi_max_eig=lam_exact,
        full_lmi_max_eig=full,
        margin=margin,
        certificate_min_eig=cmin,
        derivation_residual=deriv,
        structure_residual=struct,
        decoupled_residual=dec,
        mean_square_certified=bool(ms_ok),
        mean_square_source=ms_src,
        decay_rate=alpha,
    )


def _report(
    reasons: list[str],
    notes: list[str],
    ev: LoopStability,
    hf_model: str,
    hf_loop: LoopStability | None,
    margins: Mapping[str, Any] | None,
    **figures: Any,
) -> VerificationReport:
    """A report: the verdict of ``reasons``, the stability evidence ``ev``, ``figures``."""
    return VerificationReport(
        passed=not reasons,
        reasons=tuple(reasons),
        notes=tuple(notes),
        spectral_abscissa=ev.spectral_abscissa,
        spectral_abscissa_estimate=ev.spectral_abscissa_estimate,
        spectrum_converged=ev.spectrum_converged,
        delay_independent=ev.delay_independent,
        delay_independent_peak=ev.delay_independent_peak,
        hf_model=hf_model,
        hf_loop=hf_loop,
        margins=None if margins is None else dict(margins),
        **figures,
    )


def _hf_part(
    hf_loop: ClosedLoop | None, general_hf: bool, alpha: float, opts: DesignOptions
) -> tuple[str, LoopStability | None, list[str], list[str]]:
    if hf_loop is not None:
        ev, reasons, notes = _hf_checks(hf_loop, alpha, opts)
        return "linear", ev, reasons, notes
    if general_hf:
        return (
            "general",
            None,
            [],
            [
                "the plant's Hf is a general callable: every check here assumes Hf = 0; "
                "simulate to see its effect"
            ],
        )
    return "none", None, [], []


def verify_gains(
    closed_loop: ClosedLoop,
    analysis: AnalysisCertificate | None,
    options: DesignOptions | None = None,
    *,
    hf_loop: ClosedLoop | None = None,
    general_hf: bool = False,
    margins: dict[str, Any] | None = None,
    synthesis: str = "riccati",
) -> VerificationReport:
    """Check gains that have no design certificate (e.g. the Riccati synthesis), in numpy.

    1. Delay-independent check of the loop shifted by ``decay_rate`` (must
       pass: a mean-square certificate of (19) implies it) and, by
       ``options.spectrum``, the rightmost roots at the actual period (below
       ``-decay_rate`` when converged).
    2. Mean-square stability: the ``analysis`` certificate
       (:func:`~eidmrc_toolbox.design.mean_square.mean_square_analysis`)
       rebuilt in numpy (:func:`mean_square_matrix`, diagonally scaled) must
       be negative definite with ``Pb``, ``Qm`` positive definite.
    3. With ``hf_loop``: the loop with the linear ``Hf`` must be stable.

    The design-LMI fields of the report (``lmi_max_eig``, ``full_lmi_max_eig``,
    ``exact_lmi_max_eig``, residuals) are NaN; ``certificate_min_eig`` is the
    smallest eigenvalue of ``Pb`` and ``Qm``.

    Parameters
    ----------
    closed_loop : ClosedLoop
        The loop (14) (``Hf = 0``) of the gains.
    analysis : AnalysisCertificate or None
        The mean-square certificate for the fixed gains.
    options : DesignOptions, optional
        ``decay_rate``, ``margin``, ``spectrum``, ``spectrum_max_nodes``.
    hf_loop : ClosedLoop, optional
        ``closed_loop(..., hf="linear")`` of the same gains (checked as in :func:`verify`).
    general_hf : bool
        The plant has a general ``Hf``: only noted.
    margins : dict, optional
        :func:`input_margins` of the gains, stored as is.
    synthesis : str
        Recorded as the report's ``formulation``.

    Returns
    -------
    VerificationReport

    Raises
    ------
    InputError
        An argument of the wrong type (e.g. a design :class:`Certificate` as
        ``analysis``), an ``analysis`` whose ``P_bar`` / ``Q_m`` are not
        ``(N, N)`` / ``(k, k)`` with finite entries, or an ``hf_loop`` of other gains.

    Examples
    --------
    >>> from eidmrc_toolbox import closed_loop
    >>> from eidmrc_toolbox.design.mean_square import mean_square_analysis
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> cl = closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    >>> verify_gains(cl, mean_square_analysis(cl, DesignOptions())).mean_square_certified
    True
    """
    opts = DesignOptions() if options is None else options
    if not isinstance(opts, DesignOptions):
        raise InputError(
            f"options must be a DesignOptions; got {type(opts).__name__}", argument="options"
        )
    cl, alpha = _check_loop("closed_loop", closed_loop), opts.decay_rate
    _check_analysis_fits(cl, analysis)
    hf_loop = _check_hf_loop(cl, hf_loop)
    _check_flags(general_hf, margins)
    if not isinstance(synthesis, str):
        raise InputError(
            f"synthesis must be a string; got {type(synthesis).__name__}", argument="synthesis"
        )
    reasons: list[str] = []
    notes: list[str] = []
    ev, note = _loop_stability(cl, alpha, opts)
    if not ev.delay_independent:
        reasons.append(
            f"the delay-independent check fails (peak {ev.delay_independent_peak:.6g}), "
            "so no mean-square certificate of (19) can exist"
        )
    if ev.spectrum_converged:
        assert ev.spectral_abscissa is not None
        if not ev.spectrum_below(-alpha):
            reasons.append(
                f"spectral abscissa {ev.spectral_abscissa:.4g} is not below "
                f"-decay_rate = {-alpha:.4g}"
            )
    else:
        notes.append(f"{note}; the delay-independent check decides")
    ms_ok, msg = _check_analysis(cl, analysis, alpha)
    notes.append(msg)
    if not ms_ok:
        reasons.append("mean-square stability not certified by the analysis LMI")
    cmin = float("nan")
    if analysis is not None and analysis.P_bar is not None and analysis.Q_m is not None:
        cmin = float(
            min(np.linalg.eigvalsh(analysis.P_bar)[0], np.linalg.eigvalsh(analysis.Q_m)[0])
        )
    hf_model, hf_ev, hf_reasons, hf_notes = _hf_part(hf_loop, general_hf, alpha, opts)
    reasons += hf_reasons
    notes += hf_notes
    nan = float("nan")
    return _report(
        reasons,
        notes,
        ev,
        hf_model,
        hf_ev,
        margins,
        formulation=str(synthesis),
        lmi_max_eig=nan,
        exact_lmi_max_eig=nan,
        full_lmi_max_eig=nan,
        margin=opts.margin,
        certificate_min_eig=cmin,
        derivation_residual=nan,
        structure_residual=nan,
        decoupled_residual=nan,
        mean_square_certified=bool(ms_ok),
        mean_square_source="analysis LMI" if ms_ok else "none",
        decay_rate=alpha,
    )


def input_margins(
    plant: StochasticPlant, mrc: MRC, eid: EIDFilter, gains: Gains, *, tracking: str = "state"
) -> dict[str, Any]:
    """Margins at the plant input, the loop broken there with the exact delay.

    :meth:`~eidmrc_toolbox.loop_response.LoopShape.margins` of
    :func:`~eidmrc_toolbox.loop_response.loop_shape` on its default grid,
    which reaches past the fastest closed-loop mode.

    Parameters
    ----------
    plant : StochasticPlant
        The plant.
    mrc : MRC
        The MRC.
    eid : EIDFilter
        The EID filter.
    gains : Gains
        The gains.
    tracking : {"state", "output"}
        Tracking mode.

    Returns
    -------
    dict
        ``disk_margin``, ``disk_margin_frequency``, ``disk_gain_margin``,
        ``disk_phase_margin_deg``, ``input_delay_margin_s``, ``bandwidth_T``,
        ``peak_S``, ``peak_T`` and ``channels`` (gain, phase and delay margin each).
    """
    from ..loop_response import loop_shape  # python-control, not needed by verify()

    return loop_shape(plant, mrc, eid, gains, tracking=tracking).margins()


def _check_analysis(
    cl: ClosedLoop, analysis: AnalysisCertificate | None, alpha: float
) -> tuple[bool, str]:
    """The analysis certificate, checked in numpy."""
    if analysis is None:
        return False, "analysis LMI: no analysis certificate was given"
    if analysis.P_bar is None or analysis.Q_m is None:
        return False, f"analysis LMI for the fixed gains: {analysis.status}"
    Pv = 0.5 * (analysis.P_bar + analysis.P_bar.T)
    Qv = 0.5 * (analysis.Q_m + analysis.Q_m.T)
    M = mean_square_matrix(cl, Pv, Qv, decay_rate=alpha)
    # diagonally scaled congruence: same inertia (Sylvester), eigenvalues of order one
    d = np.abs(np.diag(M))
    s = 1.0 / np.sqrt(np.where(d > 0, d, 1.0))
    lam = float(np.linalg.eigvalsh(s[:, None] * M * s[None, :])[-1])
    ok = lam < 0 and np.linalg.eigvalsh(Pv)[0] > 0 and np.linalg.eigvalsh(Qv)[0] > 0
    return bool(ok), (
        f"analysis LMI (gains fixed, full Pb, Qb; {analysis.status}): "
        f"scaled max eigenvalue {lam:.3g}"
    )

"""Closed-loop frequency response of the EID-MRC loop with the exact delay ``e^{-jwP}``.

The loop is built from its signal equations (docs/paper_notes.md, "The loop, in signals"),
with ``r`` and ``wd`` as inputs and the noise and ``Hf`` left out::

    x  = (sI - A)^{-1} (B1 u + B2 wd),          y = C x,   e = r - T x
    xm = e + v,   v = Mrc(s) xmd,   xmd = e^{-sP} xm     (Xm = E / (I - Mrc e^{-sP}))
    observer and EID estimator (7), (9), (10):  xo, ye   (eid_estimator)
    ue = Km xm + Ko xo,   u = ue - ye   (u = ue without EID)

Everything but the delay line is LTI: :func:`cut_loop` returns it as a
``control.StateSpace`` (python-control ``interconnect`` of the blocks) with the
delay cut, inputs ``xmd[i]`` and outputs ``xm[i]``. At each frequency the cut is
closed exactly, ``xmd = e^{-jwP} xm`` (a linear fractional transformation), so
no Padé approximation enters anywhere: the delay's phase ``wP`` reaches
hundreds of radians at the MRC cutoffs.

``T = I`` (state tracking, ``k = n`` MRC channels) or ``T = C`` (output
tracking, ``k = q``). Loop shaping (:func:`loop_shape`) breaks the loop at the
plant input: the plant is driven by ``up`` while the controller (observer, EID
estimator, MRC, gains) still sees its own ``u``.
"""

from __future__ import annotations

import html
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._validation import as_real_scalar, as_vector, frozen_array
from .eid import EIDFilter, eid_estimator
from .errors import InputError
from .frequency import _harmonic_numbers
from .gains import Gains
from .mrc import MRC, as_omega
from .plant import StochasticPlant, as_plant, signal_names
from .scenario import check_loop_dimensions, tracking_matrix

if TYPE_CHECKING:
    import control

__all__ = [
    "ChannelMargins",
    "HarmonicTracking",
    "LoopResponse",
    "LoopShape",
    "cut_loop",
    "harmonic_tracking",
    "input_gain_loop",
    "loop_response",
    "loop_shape",
    "loop_shape_grid",
]


# ---------------------------------------------------------------------------
# the LTI loop with the delay line cut


def _static(D: np.ndarray, inputs: list[str], outputs: list[str], name: str):
    import control

    D = np.atleast_2d(np.asarray(D, dtype=float))
    return control.ss(
        np.zeros((0, 0)),
        np.zeros((0, D.shape[1])),
        np.zeros((D.shape[0], 0)),
        D,
        inputs=inputs,
        outputs=outputs,
        name=name,
    )


def _check(plant, mrc, eid, gains, tracking) -> int:
    for key, value, cls in (
        ("plant", plant, StochasticPlant),
        ("mrc", mrc, MRC),
        ("eid", eid, EIDFilter),
        ("gains", gains, Gains),
    ):
        if not isinstance(value, cls):
            raise InputError(
                f"{key} must be a {cls.__name__}; got {type(value).__name__}", argument=key
            )
    T = tracking_matrix(plant, tracking)
    check_loop_dimensions(plant, mrc, eid, tracking)
    gains.check_dimensions(n=plant.n, m=plant.m, q=plant.q, k=T.shape[0])
    return T.shape[0]


def cut_loop(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    gains: Gains,
    *,
    tracking: str = "state",
    with_eid: bool = True,
    break_at_input: bool = False,
) -> control.StateSpace:
    """The EID-MRC loop as an LTI system with the MRC's delay line cut.

    Parameters
    ----------
    plant, mrc, eid, gains
        The loop's specification (``k = n`` MRC channels for state tracking,
        ``q`` for output tracking).
    tracking : {"state", "output"}
    with_eid : bool
        ``False`` drops the EID compensation (``u = ue``); the observer then
        runs on ``ue`` alone.
    break_at_input : bool
        Drive the plant by a separate input ``up[i]`` instead of ``u[i]`` (for
        loop shaping at the plant input).

    Returns
    -------
    control.StateSpace
        Inputs ``xmd[0..k-1]`` (the delayed ``xm``), ``r[0..k-1]``, ``wd[0..p-1]``
        (and ``up[0..m-1]`` when broken); outputs ``xm[0..k-1]``, ``e[0..k-1]``,
        ``u[0..m-1]``. Closing ``xmd = e^{-sP} xm`` gives the loop.

    Raises
    ------
    InputError, DimensionError
        Specifications of the wrong types or sizes, an unknown ``tracking``,
        or flags that are not bools (numpy bools are accepted).

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> sys = cut_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    >>> sys.ninputs, sys.noutputs, sys.nstates
    (6, 6, 8)
    """
    import control

    k = _check(plant, mrc, eid, gains, tracking)
    for key, flag in (("with_eid", with_eid), ("break_at_input", break_at_input)):
        if not isinstance(flag, (bool, np.bool_)):
            raise InputError(f"{key} must be a bool; got {flag!r}", argument=key)
    n, m, p, q = plant.n, plant.m, plant.p, plant.q
    T = tracking_matrix(plant, tracking)
    drive = "up" if break_at_input else "u"
    B2 = np.asarray(plant.B2, dtype=float)  # never None after validation
    plant_sys = control.ss(
        plant.A,
        np.hstack([plant.B1, B2]),
        np.vstack([plant.C, np.eye(n)]),
        np.zeros((q + n, m + p)),
        inputs=signal_names(drive, m) + signal_names("wd", p),
        outputs=signal_names("y", q) + signal_names("x", n),
        name="plant",
    )
    error = _static(
        np.hstack([np.eye(k), -T]),
        signal_names("r", k) + signal_names("x", n),
        signal_names("e", k),
        "error",
    )
    junction = control.summing_junction(inputs=["e", "v"], output="xm", dimension=k, name="xm")
    blocks = [plant_sys, error, mrc.lowpass(), junction]
    law = np.hstack([gains.Km, gains.Ko])
    law_in = signal_names("xm", k) + signal_names("xo", n)
    if with_eid:
        blocks.append(eid_estimator(plant, eid, gains.L))
        law, law_in = np.hstack([law, -np.eye(m)]), law_in + signal_names("ye", m)
    else:
        LC = gains.L @ plant.C
        blocks.append(
            control.ss(
                plant.A - LC,
                np.hstack([plant.B1, gains.L]),
                np.eye(n),
                np.zeros((n, m + q)),
                inputs=signal_names("u", m) + signal_names("y", q),
                outputs=signal_names("xo", n),
                name="observer",
            )
        )
    blocks.append(_static(law, law_in, signal_names("u", m), "control_law"))
    inputs = signal_names("xmd", k) + signal_names("r", k) + signal_names("wd", p)
    if break_at_input:
        inputs += signal_names("up", m)
    return control.interconnect(
        blocks,
        inputs=inputs,
        outputs=signal_names("xm", k) + signal_names("e", k) + signal_names("u", m),
        check_unused=False,
        name="eidmrc_cut",
    )


def input_gain_loop(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    gains: Gains,
    input_gain,
    *,
    tracking: str = "state",
    with_eid: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """``(A, Ad)`` of ``psi' = A psi + Ad psi(t - P)`` with the plant driven by ``diag(k) u``.

    An actuator whose gain on input channel ``i`` is ``k_i`` instead of one; the
    delay system (with the exact delay) can then be checked by
    :func:`~eidmrc_toolbox.spectrum.delay_spectrum_matrices`,
    :func:`~eidmrc_toolbox.spectrum.delay_independent_check_matrices` or
    :func:`~eidmrc_toolbox.delay_margin.delay_margins_matrices`.

    Parameters
    ----------
    plant, mrc, eid, gains, tracking, with_eid
        As in :func:`cut_loop`.
    input_gain : array_like (m,)
        Positive or negative finite factors ``k_i``.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``A`` and ``Ad`` (states of the interconnection; ``Ad`` has rank ``k``).

    Raises
    ------
    InputError, DimensionError
        Bad specifications or ``input_gain`` not ``m`` finite numbers.
    """
    import control

    k = _check(plant, mrc, eid, gains, tracking)
    kappa = as_vector("input_gain", input_gain, size=plant.m)
    sys = cut_loop(
        plant, mrc, eid, gains, tracking=tracking, with_eid=with_eid, break_at_input=True
    )
    m = plant.m
    actuator = _static(np.diag(kappa), signal_names("u", m), signal_names("up", m), "actuator")
    loop = control.interconnect(
        [sys, actuator],
        inputs=signal_names("xmd", k),
        outputs=signal_names("xm", k),
        check_unused=False,
    )
    # xm = e + v has no direct term from xmd, so closing xmd = xm(t - P) is a state delay
    return np.asarray(loop.A, dtype=float), np.asarray(loop.B @ loop.C, dtype=float)


_CHUNK = 256  # frequencies per batched LU solve (larger batches run slower, out of cache)


@dataclass(frozen=True, eq=False)
class _Resolvent:
    """``C (sI - A)^{-1} B + D`` at many ``s`` at once (batched LU solves).

    Built once per system with only the rows and columns a caller needs. LU
    with pivoting, not a Schur basis: these loops mix scales by many orders of
    magnitude, and a unitary change of basis costs them digits (measured: 3e-10
    against 4e-14 relative error at low frequency for a Riccati design).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    @classmethod
    def of(cls, sys: control.StateSpace, outputs=slice(None), inputs=slice(None)) -> _Resolvent:
        """The resolvent of ``sys`` restricted to the given output rows and input columns."""
        return cls(
            np.asarray(sys.A, dtype=float),
            np.asarray(sys.B, dtype=float)[:, inputs],
            np.asarray(sys.C, dtype=float)[outputs, :],
            np.asarray(sys.D, dtype=float)[outputs][:, inputs],
        )

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """``(N, outputs, inputs)`` at the ``N`` points ``s``."""
        s = np.asarray(s, dtype=complex).reshape(-1)
        out = np.empty((s.size, *self.D.shape), dtype=complex)
        eye = np.eye(self.A.shape[0])
        for start in range(0, s.size, _CHUNK):
            z = s[start : start + _CHUNK]
            X = np.linalg.solve(
                z[:, None, None] * eye - self.A, np.broadcast_to(self.B, (z.size, *self.B.shape))
            )
            out[start : start + z.size] = self.C @ X + self.D
        return out


def _close_delay(G: _Resolvent, k: int, period: float, s: np.ndarray) -> np.ndarray:
    """Exact closure ``xmd = e^{-sP} xm``: (N, outputs - k, inputs - k) from the cut system.

    ``G`` has the outputs ``xm`` first and the inputs ``xmd`` first.
    """
    H = G(s)
    G11, G12 = H[:, :k, :k], H[:, :k, k:]
    G21, G22 = H[:, k:, :k], H[:, k:, k:]
    d = np.exp(-s * period)[:, None, None]
    try:
        xm = np.linalg.solve(np.eye(k) - G11 * d, G12)
    except np.linalg.LinAlgError as exc:
        raise InputError(
            "a frequency hits a characteristic root of the loop (I - G e^{-jwP} singular)",
            argument="omega",
        ) from exc
    return G22 + (G21 * d) @ xm


def _singular_values(M: np.ndarray) -> np.ndarray:
    """Singular values (N, min(a, b)) of a stack of matrices, descending.

    Closed form for ``2 x 2`` (the eigenvalues of the Hermitian ``M^H M`` without
    cancellation under the square root, the smaller one as ``|det M| / s1``),
    LAPACK otherwise: the loops' margins evaluate tens of thousands of them.
    """
    if M.shape[1:] != (2, 2):
        return np.linalg.svd(M, compute_uv=False)
    scale = np.abs(M).max(axis=(1, 2))
    scale = np.where(scale > 0, scale, 1.0)
    a, b = M[:, 0, 0] / scale, M[:, 0, 1] / scale
    c, d = M[:, 1, 0] / scale, M[:, 1, 1] / scale
    p = a.real**2 + a.imag**2 + c.real**2 + c.imag**2
    q = b.real**2 + b.imag**2 + d.real**2 + d.imag**2
    cross = np.abs(a.conj() * b + c.conj() * d)
    s1 = np.sqrt(0.5 * (p + q) + np.hypot(0.5 * (p - q), cross))
    det = np.abs(a * d - b * c)
    s2 = np.divide(det, s1, out=np.zeros_like(s1), where=s1 > 0)
    return np.stack([s1, np.minimum(s2, s1)], axis=1) * scale[:, None]


def _eigenvalues(M: np.ndarray) -> np.ndarray:
    """Eigenvalues (N, m) of a stack of square matrices; closed form for ``2 x 2``.

    ``t +- q`` with ``q = sqrt(((a - d)/2)^2 + bc)``: the larger in modulus has no
    cancellation, the other is ``det / larger``.
    """
    if M.shape[1:] != (2, 2):
        return np.linalg.eigvals(M)
    scale = np.abs(M).max(axis=(1, 2))
    scale = np.where(scale > 0, scale, 1.0)
    a, b = M[:, 0, 0] / scale, M[:, 0, 1] / scale
    c, d = M[:, 1, 0] / scale, M[:, 1, 1] / scale
    t = 0.5 * (a + d)
    q = np.sqrt((0.5 * (a - d)) ** 2 + b * c)
    big = np.where(np.abs(t + q) >= np.abs(t - q), t + q, t - q)
    small = np.divide(a * d - b * c, big, out=np.zeros_like(big), where=big != 0)
    return np.stack([big, small], axis=1) * scale[:, None]


# ---------------------------------------------------------------------------
# closed-loop responses


@dataclass(frozen=True, eq=False)
class LoopResponse:
    """Closed-loop frequency responses of the EID-MRC loop (exact delay).

    Attributes
    ----------
    omega : ndarray (N,)
        Frequencies (rad/s).
    r_to_e, r_to_u, wd_to_e, wd_to_u : control.FrequencyResponseData
        From the reference ``r[i]`` / disturbance ``wd[i]`` to the tracking error
        ``e[i]`` / control ``u[i]``. ``r_to_e`` is the tracking sensitivity.
    period : float
        MRC period ``P``.
    tracking : str
    with_eid : bool
    """

    omega: np.ndarray
    r_to_e: control.FrequencyResponseData
    r_to_u: control.FrequencyResponseData
    wd_to_e: control.FrequencyResponseData
    wd_to_u: control.FrequencyResponseData
    period: float
    tracking: str
    with_eid: bool

    def __repr__(self) -> str:
        peaks = ", ".join(
            f"{name} {_sigma_max(getattr(self, name)).max():.4g}"
            for name in ("r_to_e", "r_to_u", "wd_to_e", "wd_to_u")
        )
        mode = "with EID" if self.with_eid else "without EID"
        return (
            f"<LoopResponse {self.omega.size} frequencies {_range(self.omega)} rad/s, "
            f"P = {self.period:g} s, {self.tracking} tracking, {mode}; "
            f"peak sigma_max: {peaks}>"
        )

    @property
    def frd(self) -> control.FrequencyResponseData:
        """All four as one FRD: inputs ``r[i]``, ``wd[i]``; outputs ``e[i]``, ``u[i]``."""
        import control

        top = np.concatenate([self.r_to_e.frdata, self.wd_to_e.frdata], axis=1)
        bottom = np.concatenate([self.r_to_u.frdata, self.wd_to_u.frdata], axis=1)
        return control.frd(
            np.concatenate([top, bottom], axis=0),
            self.omega,
            inputs=self.r_to_e.input_labels + self.wd_to_e.input_labels,
            outputs=self.r_to_e.output_labels + self.r_to_u.output_labels,
            name="eidmrc_loop",
        )


_REPR_CHANNELS = 4  # channels spelled out in a repr


def _sigma_max(frd: control.FrequencyResponseData) -> np.ndarray:
    """Largest singular value of an FRD at each of its frequencies."""
    return np.linalg.norm(np.moveaxis(frd.frdata, -1, 0), 2, axis=(1, 2))


def _range(w: np.ndarray) -> str:
    """``"lo .. hi"`` of a frequency grid, for reprs."""
    return f"{w[0]:.4g} .. {w[-1]:.4g}" if w.size else "empty"


def _frd(data: np.ndarray, omega, inputs, outputs, name):
    import control

    return control.frd(np.moveaxis(data, 0, -1), omega, inputs=inputs, outputs=outputs, name=name)


def loop_response(
    plant: StochasticPlant | control.StateSpace,
    mrc: MRC,
    eid: EIDFilter,
    gains: Gains,
    omega=None,
    *,
    tracking: str = "state",
    with_eid: bool = True,
) -> LoopResponse:
    """Frequency responses from ``r`` and ``wd`` to ``e`` and ``u``, exact delay.

    Parameters
    ----------
    plant, mrc, eid, gains
        The loop. ``plant`` may also be a ``control.StateSpace``, converted by
        :func:`~eidmrc_toolbox.plant.as_plant` (no noise, ``B2 = B1``, ``Hf = 0``).
    omega : array_like, optional
        Positive increasing frequencies (rad/s); default :meth:`MRC.frequency_grid`
        (log-spaced plus every harmonic).
    tracking : {"state", "output"}
    with_eid : bool
        Include the EID compensation (``u = ue - ye``) or not (``u = ue``).

    Returns
    -------
    LoopResponse

    Raises
    ------
    InputError, DimensionError
        Bad specifications, gains of the wrong sizes or a bad ``omega``.

    Examples
    --------
    The paper's loop tracks the fundamental ``w0 = pi`` rad/s to about 0.1 %:

    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> resp = loop_response(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=[np.pi])
    >>> resp.r_to_e.input_labels, resp.r_to_e.output_labels
    (['r[0]', 'r[1]'], ['e[0]', 'e[1]'])
    >>> bool(np.abs(resp.r_to_e.frdata).max() < 2e-3)
    True
    """
    plant = as_plant(plant)  # a control.StateSpace is converted here
    k = _check(plant, mrc, eid, gains, tracking)
    w = mrc.frequency_grid() if omega is None else as_omega(omega)
    sys = cut_loop(plant, mrc, eid, gains, tracking=tracking, with_eid=with_eid)
    H = _close_delay(_Resolvent.of(sys), k, mrc.period, 1j * w)  # outputs [e, u], inputs [r, wd]
    m, p = plant.m, plant.p
    r_in, wd_in = signal_names("r", k), signal_names("wd", p)
    e_out, u_out = signal_names("e", k), signal_names("u", m)
    return LoopResponse(
        omega=frozen_array(w),
        r_to_e=_frd(H[:, :k, :k], w, r_in, e_out, "r_to_e"),
        r_to_u=_frd(H[:, k:, :k], w, r_in, u_out, "r_to_u"),
        wd_to_e=_frd(H[:, :k, k:], w, wd_in, e_out, "wd_to_e"),
        wd_to_u=_frd(H[:, k:, k:], w, wd_in, u_out, "wd_to_u"),
        period=mrc.period,
        tracking=tracking,
        with_eid=bool(with_eid),
    )


# ---------------------------------------------------------------------------
# harmonics and the disturbance at low frequency


@dataclass(frozen=True, eq=False)
class HarmonicTracking:
    """Tracking and disturbance rejection at the harmonics ``h w0`` of the period.

    Attributes
    ----------
    harmonics : ndarray of int (H,)
    omega : ndarray (H,)
        ``h w0 = 2 pi h / P`` (rad/s).
    S_re : ndarray complex (H, k, k)
        ``r -> e`` at each harmonic (exact: ``e^{-j h w0 P} = 1``).
    S_wde : ndarray complex (H, k, p)
        ``wd -> e`` at each harmonic.
    dc_gain : ndarray (k, p)
        ``wd -> e`` as ``w -> 0`` (zero when the internal model's pole at
        ``s = 0`` is in the loop).
    ramp_gain : ndarray (k, p)
        ``lim_{s->0} G_{wd->e}(s) / s``: a ramp ``wd = a t`` leaves the
        steady error ``ramp_gain @ a`` (when ``dc_gain`` is zero).
    tracking : str
    with_eid : bool
    """

    harmonics: np.ndarray
    omega: np.ndarray
    S_re: np.ndarray
    S_wde: np.ndarray
    dc_gain: np.ndarray
    ramp_gain: np.ndarray
    tracking: str
    with_eid: bool

    @property
    def channel_error(self) -> np.ndarray:
        """``|S_re,ii(j h w0)|`` (H, k): error per unit reference on channel ``i``."""
        return np.abs(np.diagonal(self.S_re, axis1=1, axis2=2))

    @property
    def error_norm(self) -> np.ndarray:
        """``sigma_max(S_re(j h w0))`` (H,): worst error over reference directions."""
        return np.linalg.norm(self.S_re, ord=2, axis=(1, 2))

    @property
    def disturbance_norm(self) -> np.ndarray:
        """``sigma_max(S_wde(j h w0))`` (H,)."""
        return np.linalg.norm(self.S_wde, ord=2, axis=(1, 2))

    def to_text(self) -> str:
        """A fixed-width table, one row per harmonic."""
        k = self.S_re.shape[1]
        head = (
            f"{'h':>3} {'omega':>9} "
            + " ".join(f"{'|S_re,' + str(i) + '|':>11}" for i in range(k))
            + f" {'||S_re||':>10} {'||S_wde||':>10}"
        )
        rows = [
            f"{h:>3d} {w:>9.4g} "
            + " ".join(f"{c:>11.3e}" for c in ch)
            + f" {nr:>10.3e} {nd:>10.3e}"
            for h, w, ch, nr, nd in zip(
                self.harmonics,
                self.omega,
                self.channel_error,
                self.error_norm,
                self.disturbance_norm,
                strict=True,
            )
        ]
        mode = "with EID" if self.with_eid else "without EID"
        ramp = np.array2string(self.ramp_gain, precision=4)
        return "\n".join(
            [
                f"Harmonic tracking ({self.tracking} tracking, {mode})",
                head,
                "-" * len(head),
                *rows,
                f"ramp gain lim G_wd->e(s)/s:\n{ramp}",
            ]
        )

    def __str__(self) -> str:
        return self.to_text()

    def __repr__(self) -> str:
        mode = "with EID" if self.with_eid else "without EID"
        worst = int(np.argmax(self.error_norm)) if self.harmonics.size else None
        err = (
            f"max ||S_re|| {self.error_norm[worst]:.4g} at h = {self.harmonics[worst]}, "
            f"max ||S_wde|| {self.disturbance_norm.max():.4g}; "
            if worst is not None
            else ""
        )
        return (
            f"<HarmonicTracking {self.harmonics.size} harmonics, {self.tracking} tracking, "
            f"{mode}; {err}max |ramp gain| {np.abs(self.ramp_gain).max():.4g}>"
        )

    def _repr_html_(self) -> str:
        return "<pre>" + html.escape(self.to_text()) + "</pre>"


_MAX_EPSILON = 1e-3  # harmonic_tracking's epsilon, as a fraction of w0


def harmonic_tracking(
    plant: StochasticPlant | control.StateSpace,
    mrc: MRC,
    eid: EIDFilter,
    gains: Gains,
    harmonics=5,
    *,
    tracking: str = "state",
    with_eid: bool = True,
    epsilon: float | None = None,
) -> HarmonicTracking:
    """How well the loop tracks each harmonic of the period and rejects slow disturbances.

    Parameters
    ----------
    plant, mrc, eid, gains, tracking, with_eid
        As in :func:`loop_response`.
    harmonics : int or sequence of int
        A count ``H`` (harmonics ``1..H``) or explicit harmonic numbers.
    epsilon : float, optional
        Frequency used for the ``w -> 0`` limits (default ``1e-6 w0``); at most
        ``1e-3 w0``.

    Returns
    -------
    HarmonicTracking

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> ht = harmonic_tracking(ex.plant, ex.mrc, ex.eid, ex.paper_gains, harmonics=2)
    >>> ht.channel_error.shape
    (2, 2)
    """
    plant = as_plant(plant)  # a control.StateSpace is converted here
    k = _check(plant, mrc, eid, gains, tracking)
    h = _harmonic_numbers(harmonics)
    eps = 1e-6 * mrc.fundamental if epsilon is None else as_real_scalar("epsilon", epsilon)
    most = _MAX_EPSILON * mrc.fundamental  # the w -> 0 limits need w far below w0
    if not 0 < eps <= most:
        raise InputError(
            f"epsilon must be positive and at most {_MAX_EPSILON:g} w0 = {most:.4g} rad/s "
            f"(it stands for w -> 0); got {epsilon!r}",
            argument="epsilon",
        )
    sys = cut_loop(plant, mrc, eid, gains, tracking=tracking, with_eid=with_eid)
    w = mrc.fundamental * h
    H = _close_delay(_Resolvent.of(sys), k, mrc.period, 1j * np.r_[w, eps])
    low = H[-1, :k, k:]
    return HarmonicTracking(
        harmonics=h,
        omega=frozen_array(w),
        S_re=_frozen(H[:-1, :k, :k]),
        S_wde=_frozen(H[:-1, :k, k:]),
        dc_gain=frozen_array(np.abs(low)),
        ramp_gain=frozen_array((low / (1j * eps)).real),
        tracking=tracking,
        with_eid=bool(with_eid),
    )


def _frozen(a: np.ndarray) -> np.ndarray:
    out = np.array(a, copy=True)
    out.setflags(write=False)
    return out


# ---------------------------------------------------------------------------
# loop shaping at the plant input


@dataclass(frozen=True)
class ChannelMargins:
    """Classical margins of one input channel, the other channels closed.

    Conventions of ``control.stability_margins``; the loop ``L_i`` is channel
    ``i``'s loop gain with the other channels closed. Crossings are located on
    the grid and refined on the exact loop (no interpolation), so they are
    exact for every crossing the grid brackets.

    Attributes
    ----------
    channel : int
        Index ``i`` of the input channel.
    gain_margin : float
        ``1/|L_i|`` at the phase crossover closest to 1 (in log); ``inf``
        without a phase crossover.
    phase_margin : float
        Phase margin (deg), the smallest in magnitude over the gain
        crossovers; ``inf`` without a gain crossover.
    stability_margin : float
        The smallest ``|1 + L_i|`` on the grid (refined).
    phase_crossover : float
        Frequency (rad/s) of ``gain_margin``; ``nan`` without a phase crossover.
    gain_crossover : float
        Frequency (rad/s) of ``phase_margin``; ``nan`` without a gain crossover.
    stability_margin_frequency : float
        Frequency (rad/s) of ``stability_margin``.
    phase_crossings : int
        Number of phase crossovers (``angle L_i = 180 deg``) found.
    gain_crossings : int
        Number of gain crossovers (``|L_i| = 1``) found.
    delay_margin : float, optional
        The smallest delay (s) in this channel alone that puts a root on the
        axis: ``min ((angle L_i - 180 deg) mod 360 deg) / w`` over the gain
        crossovers (``inf`` without one).
    """

    channel: int
    gain_margin: float
    phase_margin: float
    stability_margin: float
    phase_crossover: float
    gain_crossover: float
    stability_margin_frequency: float
    phase_crossings: int
    gain_crossings: int
    delay_margin: float = np.inf


@dataclass(frozen=True, eq=False)
class LoopShape:
    """Loop gain, sensitivities and margins at the plant input (exact delay).

    Attributes
    ----------
    omega : ndarray (N,)
    L : control.FrequencyResponseData
        Loop gain broken at the plant input, ``u = -L up`` (m x m).
    S, T : control.FrequencyResponseData
        ``(I + L)^{-1}`` and ``L (I + L)^{-1}``.
    sigma_S, sigma_T : ndarray (N, m)
        Singular values of ``S`` and ``T``, descending.
    peak_S, peak_T : float
        ``max sigma_max`` (the grid's local maxima refined on the exact loop).
    peak_S_frequency, peak_T_frequency : float
    disk_margin : float
        ``alpha = 2 / max sigma_max(S - T)``: the loop tolerates every input
        perturbation ``(I + D/2)(I - D/2)^{-1}`` with ``||D|| < alpha`` (balanced
        disk margin for fully coupled complex ``D``; a lower bound on the
        multiloop one). For one channel it is the usual disk margin.
    disk_margin_frequency : float
        Where ``sigma_max(S - T)`` peaks (rad/s).
    disk_gain_margin : tuple of float
        Gain range ``((2 - alpha)/(2 + alpha), (2 + alpha)/(2 - alpha))`` it guarantees.
    disk_phase_margin : float
        ``2 atan(alpha / 2)`` in degrees.
    channels : tuple of ChannelMargins
        Loop-at-a-time margins (with each channel's own delay margin).
    input_delay_margin : float
        The smallest delay ``tau`` (s) common to every input channel
        (``u -> e^{-s tau} u``) that puts a root on the imaginary axis: where an
        eigenvalue of ``L(jw)`` has modulus one, ``((arg lambda - pi) mod 2 pi) / w``;
        ``inf`` when no eigenvalue locus crosses the unit circle.
    input_delay_frequency : float
        The crossing frequency of that root (rad/s; ``nan`` without one).
    bandwidth_T : float
        Complementary-sensitivity bandwidth: the highest frequency where
        ``sigma_max(T)`` is at least ``1/sqrt(2)`` (0 when it never is).
    """

    omega: np.ndarray
    L: control.FrequencyResponseData
    S: control.FrequencyResponseData
    T: control.FrequencyResponseData
    sigma_S: np.ndarray
    sigma_T: np.ndarray
    peak_S: float
    peak_S_frequency: float
    peak_T: float
    peak_T_frequency: float
    disk_margin: float
    disk_gain_margin: tuple
    disk_phase_margin: float
    channels: tuple
    disk_margin_frequency: float = np.nan
    input_delay_margin: float = np.inf
    input_delay_frequency: float = np.nan
    bandwidth_T: float = 0.0

    # readable summaries -----------------------------------------------------
    def _overview(self) -> list[tuple[str, str]]:
        lo, hi = self.disk_gain_margin
        return [
            ("grid", f"{self.omega.size} frequencies, {_range(self.omega)} rad/s"),
            (
                "disk margin",
                f"{self.disk_margin:.4g} at {self.disk_margin_frequency:.4g} rad/s "
                f"(gain {lo:.4g} .. {hi:.4g}, phase +-{self.disk_phase_margin:.4g} deg)",
            ),
            ("peak |S|", f"{self.peak_S:.4g} at {self.peak_S_frequency:.4g} rad/s"),
            ("peak |T|", f"{self.peak_T:.4g} at {self.peak_T_frequency:.4g} rad/s"),
            (
                "input delay margin",
                f"{self.input_delay_margin:.4g} s at {self.input_delay_frequency:.4g} rad/s",
            ),
            ("T bandwidth", f"{self.bandwidth_T:.4g} rad/s"),
        ]

    def _channel_rows(self) -> list[tuple[str, ...]]:
        return [
            (
                str(c.channel),
                f"{c.gain_margin:.4g}",
                f"{c.phase_crossover:.4g}",
                f"{c.phase_margin:.4g}",
                f"{c.gain_crossover:.4g}",
                f"{c.delay_margin:.4g}",
            )
            for c in self.channels
        ]

    _CHANNEL_HEAD = (
        "channel",
        "gain margin",
        "at (rad/s)",
        "phase margin (deg)",
        "at (rad/s)",
        "delay margin (s)",
    )

    def summary(self) -> str:
        """A printable table: grid, disk margin, peaks, delay margin, then per-channel margins.

        Returns
        -------
        str
        """
        lines = ["LoopShape"] + [f"  {k:<18} {v}" for k, v in self._overview()]
        rows = [self._CHANNEL_HEAD, *self._channel_rows()]
        widths = [max(len(r[j]) for r in rows) for j in range(len(self._CHANNEL_HEAD))]
        lines += [
            "  " + "  ".join(f"{v:>{w}}" for v, w in zip(r, widths, strict=True)) for r in rows
        ]
        return "\n".join(lines)

    def __repr__(self) -> str:
        chans = "; ".join(
            f"{c.channel}: GM {c.gain_margin:.4g}, PM {c.phase_margin:.4g} deg, "
            f"DM {c.delay_margin:.4g} s"
            for c in self.channels[:_REPR_CHANNELS]
        )
        more = ", ..." if len(self.channels) > _REPR_CHANNELS else ""
        return (
            f"<LoopShape {len(self.channels)} inputs, {self.omega.size} frequencies "
            f"{_range(self.omega)} rad/s; disk margin {self.disk_margin:.4g} at "
            f"{self.disk_margin_frequency:.4g} rad/s; peak |S| {self.peak_S:.4g} at "
            f"{self.peak_S_frequency:.4g} rad/s; input delay margin "
            f"{self.input_delay_margin:.4g} s; T bandwidth {self.bandwidth_T:.4g} rad/s; "
            f"channels {chans}{more}>"
        )

    def _repr_html_(self) -> str:
        meta = "".join(
            f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>"
            for k, v in self._overview()
        )
        head = "".join(f"<th>{html.escape(h)}</th>" for h in self._CHANNEL_HEAD)
        chans = "".join(
            "<tr>" + "".join(f"<td>{html.escape(v)}</td>" for v in r) + "</tr>"
            for r in self._channel_rows()
        )
        return f"<b>LoopShape</b><table>{meta}</table><table><tr>{head}</tr>{chans}</table>"

    def margins(self) -> dict:
        """The margins as one flat, JSON-ready mapping (for reports and summaries).

        Returns
        -------
        dict
            ``disk_margin``, ``disk_gain_margin``, ``disk_phase_margin_deg``,
            ``input_delay_margin_s``, ``bandwidth_T``, ``peak_S``, ``peak_T`` and
            per channel ``gain_margin``, ``phase_margin_deg``, ``delay_margin_s``.
        """
        return {
            "disk_margin": self.disk_margin,
            "disk_margin_frequency": self.disk_margin_frequency,
            "disk_gain_margin": list(self.disk_gain_margin),
            "disk_phase_margin_deg": self.disk_phase_margin,
            "input_delay_margin_s": self.input_delay_margin,
            "bandwidth_T": self.bandwidth_T,
            "peak_S": self.peak_S,
            "peak_T": self.peak_T,
            "channels": [
                {
                    "channel": c.channel,
                    "gain_margin": c.gain_margin,
                    "phase_margin_deg": c.phase_margin,
                    "delay_margin_s": c.delay_margin,
                }
                for c in self.channels
            ],
        }

    def loop_at_a_time(self, channel: int) -> control.FrequencyResponseData:
        """``L_i``: channel ``i`` broken, the other input channels closed (SISO FRD).

        Parameters
        ----------
        channel : int
            Input channel ``0..m-1``.

        Returns
        -------
        control.FrequencyResponseData

        Raises
        ------
        InputError
            ``channel`` out of range or not an integer.
        """
        import control

        m = self.L.ninputs
        if (
            isinstance(channel, bool)
            or not isinstance(channel, (int, np.integer))
            or not (0 <= channel < m)
        ):
            raise InputError(f"channel must be in 0..{m - 1}; got {channel!r}", argument="channel")
        data = _single_loop(-np.moveaxis(self.L.frdata, -1, 0), int(channel))
        return control.frd(
            data,
            self.omega,
            inputs=[f"up[{channel}]"],
            outputs=[f"u[{channel}]"],
            name=f"L{channel}",
        )


def _single_loop(H: np.ndarray, i: int) -> np.ndarray:
    """``L_i`` (N,) from ``u = H up`` (N, m, m): channel ``i`` open, the others closed."""
    m = H.shape[1]
    o = [j for j in range(m) if j != i]
    Hii = H[:, i, i]
    if o:
        Hoo, Hoi, Hio = H[:, o][:, :, o], H[:, o][:, :, [i]], H[:, [i]][:, :, o]
        Hii = Hii + (Hio @ np.linalg.solve(np.eye(len(o)) - Hoo, Hoi))[:, 0, 0]
    return -Hii


def _single_loops(H: np.ndarray) -> np.ndarray:
    """Every channel's ``L_i`` (N, m) from ``u = H up`` (N, m, m)."""
    return np.stack([_single_loop(H, i) for i in range(H.shape[1])], axis=1)


_ROOT_RTOL = 1e-12  # relative step at which the crossing searches stop


def _crossings(
    f, a: np.ndarray, b: np.ndarray, fa: np.ndarray, fb: np.ndarray, width: float
) -> np.ndarray:
    """Roots of ``f`` in the brackets ``[a, b]`` (signs of ``fa``, ``fb`` differ), all at once.

    ``f(x, index)`` evaluates at points ``x`` of the brackets ``index``. Brackets
    wider than ``width`` are bisected first: there a wiggling loop can cross
    more than once, and bisection picks the crossing (``width`` is the scale on
    which the loop wiggles, a fraction of the MRC's harmonic spacing). Then the
    Illinois variant of regula falsi (which keeps a bracket) converges
    superlinearly to rounding, in a few calls instead of some forty halvings.
    """
    a, b, fa, fb = (np.array(v, dtype=float) for v in (a, b, fa, fb))
    for _ in range(64):
        mid = 0.5 * (a + b)
        index = np.flatnonzero((np.abs(b - a) > width) & (mid > a) & (mid < b) & (fa != 0))
        if index.size == 0:
            break
        fm = f(mid[index], index)
        left = np.sign(fm) == np.sign(fa[index])
        a[index[left]], fa[index[left]] = mid[index[left]], fm[left]
        b[index[~left]], fb[index[~left]] = mid[index[~left]], fm[~left]
    x = np.where(fa == 0, a, np.where(fb == 0, b, 0.5 * (a + b)))
    active = (fa != 0) & (fb != 0)
    for _ in range(100):
        index = np.flatnonzero(active)
        if index.size == 0:
            break
        A, B, FA, FB = a[index], b[index], fa[index], fb[index]
        with np.errstate(divide="ignore", invalid="ignore"):
            X = B - FB * (B - A) / (FB - FA)
        lo, hi = np.minimum(A, B), np.maximum(A, B)
        # a secant point that rounds onto an end: the root is that end, to rounding
        at_end = ~((X > lo) & (X < hi)) & ~np.isnan(X)
        x[index[at_end]] = np.where(np.abs(FA) <= np.abs(FB), A, B)[at_end]
        active[index[at_end]] = False
        keep = ~at_end
        index, A, B, FA, FB = index[keep], A[keep], B[keep], FA[keep], FB[keep]
        X = np.where(np.isnan(X[keep]), 0.5 * (A + B), X[keep])
        if index.size == 0:
            break
        FX = f(X, index)
        flip = np.sign(FX) != np.sign(FB)  # the root lies between B and X: B becomes A
        a[index], fa[index] = np.where(flip, B, A), np.where(flip, FB, 0.5 * FA)
        # done: on the root, the bracket at rounding, or a secant step below _ROOT_RTOL
        # (superlinear convergence: the error is far smaller; beyond it the loop's
        # rounding noise decides the signs and the steps would only wander)
        step = np.abs(X - x[index])
        b[index], fb[index], x[index] = X, FX, X
        done = (FX == 0) | (np.abs(X - a[index]) <= 4 * np.finfo(float).eps * np.abs(X))
        done |= step <= _ROOT_RTOL * np.abs(X)
        active[index[done]] = False
    return x


def _phase_to_minus_one(L: np.ndarray) -> np.ndarray:
    """Phase lag (rad, in ``[0, 2 pi)``) that turns ``L`` into the negative real axis."""
    return np.remainder(np.angle(L) - np.pi, 2 * np.pi)


def _channel_margins(
    loops, w: np.ndarray, L: np.ndarray, width: float
) -> tuple[ChannelMargins, ...]:
    """Margins of every ``L_i`` (``loops(x)`` evaluates them exactly), grid crossings refined.

    The phase and gain crossings of all channels are refined together (one
    evaluation of the loop per step).
    """
    from scipy.optimize import minimize_scalar

    mag = np.abs(L) - 1
    phase = (np.sign(L.imag[:-1]) != np.sign(L.imag[1:])) & (L.real[:-1] < 0)
    gain_brackets = np.sign(mag[:-1]) != np.sign(mag[1:])
    j, chan = (
        np.r_[p, g] for p, g in zip(np.nonzero(phase), np.nonzero(gain_brackets), strict=True)
    )
    gain = np.arange(j.size) >= np.count_nonzero(phase)

    def value(Lx, index):
        return np.where(gain[index], np.abs(Lx) - 1, Lx.imag)

    def f(x, index):
        return value(loops(x)[np.arange(x.size), chan[index]], index)

    every = np.arange(j.size)
    fa, fb = value(L[j, chan], every), value(L[j + 1, chan], every)
    roots = _crossings(f, w[j], w[j + 1], fa, fb, width)
    at_roots = loops(roots)[every, chan] if j.size else np.zeros(0, complex)
    out = []
    for i in range(L.shape[1]):
        mine = (chan == i) & ~gain
        wpc, Lpc = roots[mine], at_roots[mine]
        keep = Lpc.real < 0
        wpc, Lpc = wpc[keep], Lpc[keep]
        wgc, Lgc = roots[(chan == i) & gain], at_roots[(chan == i) & gain]
        with np.errstate(divide="ignore"):
            gm_all = 1.0 / np.abs(Lpc)
        pm_all = np.remainder(np.angle(Lgc, deg=True), 360.0) - 180.0
        delay = float(np.min(_phase_to_minus_one(Lgc) / wgc)) if wgc.size else np.inf
        Li = L[:, i]
        near = int(np.argmin(np.abs(1 + Li)))
        lo, hi = w[max(near - 1, 0)], w[min(near + 1, w.size - 1)]
        wsm, sm = w[near], float(np.abs(1 + Li[near]))
        if hi > lo:
            res = minimize_scalar(
                lambda x, i=i: np.abs(1 + loops(np.array([x]))[0, i]),
                bounds=(lo, hi),
                method="bounded",
                options={"xatol": 1e-12 * hi},
            )
            if res.fun < sm:
                wsm, sm = float(res.x), float(res.fun)
        g = int(np.argmin(np.abs(np.log(gm_all)))) if gm_all.size else None
        q = int(np.argmin(np.abs(pm_all))) if pm_all.size else None
        out.append(
            ChannelMargins(
                channel=i,
                gain_margin=float(gm_all[g]) if g is not None else np.inf,
                phase_margin=float(pm_all[q]) if q is not None else np.inf,
                stability_margin=sm,
                phase_crossover=float(wpc[g]) if g is not None else np.nan,
                gain_crossover=float(wgc[q]) if q is not None else np.nan,
                stability_margin_frequency=float(wsm),
                phase_crossings=int(wpc.size),
                gain_crossings=int(wgc.size),
                delay_margin=delay,
            )
        )
    return tuple(out)


_PEAK_XTOL = 1e-9  # relative frequency tolerance of the peak searches


def _local_maxima(v: np.ndarray) -> np.ndarray:
    """Grid indices to refine: the local maxima of ``v``, both ends and the largest value."""
    interior = np.where((v[1:-1] >= v[:-2]) & (v[1:-1] >= v[2:]))[0] + 1
    return np.unique(np.r_[interior, 0, v.size - 1, np.argmax(v)]).astype(int)


def _refine_peaks(f, w: np.ndarray, values: np.ndarray, local: list[np.ndarray]):
    """Maxima of the curves ``values[c]`` from their grid points ``local[c]`` (all at once).

    The MRC's resonances sit just below the harmonics and are far narrower than
    any grid, but their tails make the nearest grid point a local maximum: each
    such point is refined between its neighbours (``f(x, curve)`` evaluates the
    curves at the points) by Brent's method (parabolic steps, golden-section
    steps when they do not shrink the bracket), vectorised and started at the
    grid point, to ``_PEAK_XTOL``.

    Returns
    -------
    peaks : list of (float, float)
        Each curve's maximum and where it is.
    upper : ndarray (C, N - 1)
        On each grid interval, the largest value found there (grid ends and
        refined maxima of the brackets that cover it): the supremum of the
        curve there, under the premise above (a hidden peak makes a grid point
        a local maximum).
    """
    index = np.concatenate(local)
    curve = np.repeat(np.arange(len(local)), [i.size for i in local])
    a = w[np.maximum(index - 1, 0)]
    b = w[np.minimum(index + 1, w.size - 1)]
    x, fx = _brent_min(lambda u, i: -f(u, curve[i]), a, b, w[index], -values[curve, index])
    upper = np.maximum(values[:, :-1], values[:, 1:])
    for side in (index - 1, index):  # a bracket covers the intervals on both sides of its point
        ok = (side >= 0) & (side < w.size - 1)
        np.maximum.at(upper, (curve[ok], side[ok]), -fx[ok])
    peaks = []
    for k in range(len(local)):
        i = int(np.argmin(np.where(curve == k, fx, np.inf)))
        peaks.append((float(-fx[i]), float(x[i])))
    return peaks, upper


def _brent_min(g, a: np.ndarray, b: np.ndarray, x: np.ndarray, gx: np.ndarray):
    """Brent's minimisation of ``g`` on the brackets ``[a, b]`` from ``x`` (with ``g(x) = gx``).

    All brackets at once: ``g(u, index)`` evaluates at points ``u`` of the
    brackets ``index`` still running (Numerical Recipes' ``brent``, vectorised).
    Returns the final ``x`` and ``g(x)``.
    """
    cgold = 0.5 * (3 - np.sqrt(5))
    a, b, x, fx = (np.array(v, dtype=float) for v in (a, b, x, gx))
    v, w, fv, fw = x.copy(), x.copy(), fx.copy(), fx.copy()
    d, e = np.zeros_like(x), np.zeros_like(x)
    active = np.ones(x.size, dtype=bool)
    for _ in range(200):
        xm = 0.5 * (a + b)
        tol1 = _PEAK_XTOL * np.abs(x) + 1e-300
        active &= np.abs(x - xm) > 2 * tol1 - 0.5 * (b - a)
        i = np.flatnonzero(active)
        if i.size == 0:
            break
        A, B, X, XM, T1 = a[i], b[i], x[i], xm[i], tol1[i]
        V, W, FX, FV, FW, D, E = v[i], w[i], fx[i], fv[i], fw[i], d[i], e[i]
        r = (X - W) * (FX - FV)
        q = (X - V) * (FX - FW)
        p = (X - V) * q - (X - W) * r
        q = 2 * (q - r)
        p = np.where(q > 0, -p, p)
        q = np.abs(q)
        with np.errstate(divide="ignore", invalid="ignore"):
            parabolic = (
                (np.abs(E) > T1)
                & (np.abs(p) < np.abs(0.5 * q * E))
                & (p > q * (A - X))
                & (p < q * (B - X))
            )
            step = np.where(parabolic, p / np.where(q == 0, 1.0, q), 0.0)
        U = X + step
        step = np.where(
            parabolic & ((U - A < 2 * T1) | (B - U < 2 * T1)), np.copysign(T1, XM - X), step
        )
        golden_e = np.where(X >= XM, A - X, B - X)
        E = np.where(parabolic, D, golden_e)
        D = np.where(parabolic, step, cgold * golden_e)
        U = np.where(np.abs(D) >= T1, X + D, X + np.copysign(T1, D))
        FU = g(U, i)
        better = FU <= FX
        a[i] = np.where(better, np.where(U >= X, X, A), np.where(U < X, U, A))
        b[i] = np.where(better, np.where(U >= X, B, X), np.where(U < X, B, U))
        shift_w = ~better & ((FU <= FW) | (W == X))
        shift_v = ~better & ~shift_w & ((FU <= FV) | (V == X) | (V == W))
        v[i] = np.where(better | shift_w, W, np.where(shift_v, U, V))
        fv[i] = np.where(better | shift_w, FW, np.where(shift_v, FU, FV))
        w[i] = np.where(better, X, np.where(shift_w, U, W))
        fw[i] = np.where(better, FX, np.where(shift_w, FU, FW))
        x[i], fx[i] = np.where(better, U, X), np.where(better, FU, FX)
        d[i], e[i] = D, E
    return x, fx


def loop_shape_grid(
    mrc: MRC,
    points_per_harmonic: int = 64,
    upper: float | None = None,
    *,
    modes=None,
    points_per_decade: int = 200,
) -> np.ndarray:
    """Default ``omega`` of :func:`loop_shape`: chosen from the MRC and the loop's own modes.

    Three parts, merged:

    * :meth:`MRC.frequency_grid` (log-spaced plus every harmonic);
    * a linear grid of spacing ``w0 / points_per_harmonic`` up to ``upper``
      (default twice the largest MRC cutoff): the loop gain wiggles at every
      harmonic, and crossings between grid points further apart than a wiggle
      are missed;
    * when the closed-loop ``modes`` are given, a log grid of
      ``points_per_decade`` from the grid's bottom to ten times the fastest mode
      (high-gain loops peak far above the MRC cutoffs), plus the frequency
      ``|lambda|`` and ``|Im lambda|`` of each mode with a cluster of points
      ``|lambda| (1 +- k zeta)`` around it (``zeta`` its damping), where a
      resonance can hide.

    Parameters
    ----------
    mrc : MRC
        The repetitive controller; its fundamental ``w0 = 2 pi / P``, cutoffs
        and :meth:`MRC.frequency_grid` set the grid.
    points_per_harmonic : int
        Linear grid points per harmonic spacing ``w0``.
    upper : float, optional
        Top of the linear grid (rad/s); default twice the largest magnitude of
        an eigenvalue of ``mrc.wm``.
    modes : array_like of complex, optional
        Eigenvalues of the loop (e.g. of the delay-cut loop and of ``A + Ad``).
    points_per_decade : int
        Density of the log grid that reaches past the fastest mode.

    Returns
    -------
    numpy.ndarray
        Sorted unique positive frequencies (rad/s).

    Examples
    --------
    >>> g = loop_shape_grid(MRC(2.0, 10.0), points_per_harmonic=4)
    >>> bool(np.all(np.diff(g) > 0)), bool(np.max(np.diff(g[g <= 20.0])) <= np.pi / 4 + 1e-12)
    (True, True)
    >>> bool(loop_shape_grid(MRC(2.0, 10.0), modes=[-1e5]).max() >= 1e6)
    True
    """
    top = 2.0 * float(np.abs(np.linalg.eigvals(mrc.wm)).max()) if upper is None else upper
    count = int(np.ceil(top * points_per_harmonic / mrc.fundamental))
    fine = np.arange(1, count + 1) * (mrc.fundamental / points_per_harmonic)
    base = mrc.frequency_grid()
    parts = [base, fine]
    if modes is not None:
        lam = np.asarray(modes, dtype=complex).reshape(-1)
        lam = lam[np.isfinite(lam) & (np.abs(lam) > 0)]
        if lam.size:
            fastest = float(np.abs(lam).max())
            high = max(10.0 * fastest, float(base[-1]))
            decades = np.log10(high / base[0])
            parts.append(np.geomspace(base[0], high, int(np.ceil(decades * points_per_decade)) + 1))
            mag = np.abs(lam)
            zeta = np.clip(-lam.real / mag, 1e-6, 1.0)
            offsets = np.r_[-np.geomspace(1, 1e-3, 12), 0.0, np.geomspace(1e-3, 1, 12)]
            cluster = mag[:, None] * (1 + 0.5 * zeta[:, None] * offsets[None, :])
            parts += [cluster.ravel(), np.abs(lam.imag)]
    grid = np.unique(np.concatenate(parts))
    return grid[grid > 0]


def _loop_modes(broken: control.StateSpace, k: int, p: int, m: int) -> np.ndarray:
    """Frequencies where the loop at the plant input can still change (as complex 'modes').

    The eigenvalues of the closed loop with the delay line cut and at ``P = 0``
    (``A``, ``A + Ad`` of :func:`input_gain_loop` with unit gains, closed here
    from ``broken`` itself), those of the loop broken at the input, and the
    high-frequency crossover ``||C_u B_up||`` of ``L(s) ~ C_u B_up / s``: a
    high-gain loop crosses over far above its fastest closed-loop mode.
    """
    A, B, C, D = (np.asarray(M, dtype=float) for M in (broken.A, broken.B, broken.C, broken.D))
    n = A.shape[0]
    xmd, up = slice(0, k), slice(2 * k + p, 2 * k + p + m)
    xm, u = slice(0, k), slice(2 * k, 2 * k + m)
    # up = u: u = Kx x + Kd xmd; then xmd = xm(t - P) (xm has no direct term from xmd)
    K = np.linalg.solve(np.eye(m) - D[u, up], np.hstack([C[u], D[u, xmd]]))
    closed = A + B[:, up] @ K[:, :n]
    delayed = (B[:, xmd] + B[:, up] @ K[:, n:]) @ (C[xm] + D[xm, up] @ K[:, :n])
    crossover = float(np.linalg.norm(C[u] @ B[:, up], 2))
    return np.r_[
        np.linalg.eigvals(closed),
        np.linalg.eigvals(closed + delayed),
        np.linalg.eigvals(A),
        -crossover,
    ]


def _outside(H: np.ndarray) -> np.ndarray:
    """Eigenvalues of ``L = -H`` outside the unit circle, at each frequency (N,)."""
    return np.sum(np.abs(_eigenvalues(-H)) > 1, axis=-1)


_DELAY_SCREEN = 20  # halvings of every bracket before the ones that cannot win are dropped


def _crossing_delays(input_loop, x: np.ndarray) -> np.ndarray:
    """Delay ``((arg lambda - pi) mod 2 pi) / x`` of the eigenvalue of ``L(jx)`` nearest |1|."""
    lam = _eigenvalues(-input_loop(x))
    lam = lam[np.arange(x.size), np.argmin(np.abs(np.abs(lam) - 1), axis=1)]
    return _phase_to_minus_one(lam) / x


def _input_delay_margin(input_loop, w: np.ndarray, H: np.ndarray) -> tuple[float, float]:
    """Uniform input delay that puts a root on the axis, from the eigenvalue loci of ``L``.

    The number of eigenvalues of ``L(jw)`` outside the unit circle changes where a
    locus crosses it; each change is bracketed on the grid and bisected on that
    count (ordering of the eigenvalues plays no part), all brackets at once,
    each until its midpoint is one of its ends. After ``_DELAY_SCREEN`` halvings
    (a bracket a millionth of its grid interval) the delay at each midpoint is
    known to far better than 0.1 %: brackets more than 0.1 % above the smallest
    are dropped, unless their phase is within 1e-3 of the wrap at ``2 pi`` (where
    the delay could jump to near zero).
    """
    count = _outside(H)
    j = np.flatnonzero(count[:-1] != count[1:])
    if j.size == 0:
        return np.inf, np.nan
    a, b, ca = w[j], w[j + 1], count[j]
    for step in range(60):
        if step == _DELAY_SCREEN:
            mid = 0.5 * (a + b)
            tau = _crossing_delays(input_loop, mid)
            keep = (tau <= 1.001 * tau.min()) | (tau * mid >= 2 * np.pi - 1e-3)
            a, b, ca = a[keep], b[keep], ca[keep]
        mid = 0.5 * (a + b)
        open_ = np.flatnonzero((mid > a) & (mid < b))
        if open_.size == 0:
            break
        same = _outside(input_loop(mid[open_])) == ca[open_]
        a[open_[same]] = mid[open_[same]]
        b[open_[~same]] = mid[open_[~same]]
    x = 0.5 * (a + b)
    tau = _crossing_delays(input_loop, x)
    i = int(np.argmin(tau))
    return float(tau[i]), float(x[i])


def _bandwidth(f, w: np.ndarray, sT: np.ndarray, width: float) -> float:
    """Highest frequency with ``sigma_max(T) >= 1/sqrt(2)``, refined in the grid bracket."""
    level = 1 / np.sqrt(2)
    above = np.where(sT >= level)[0]
    if above.size == 0:
        return 0.0
    j = int(above[-1])
    if j == w.size - 1:
        return float(w[-1])
    a, b = np.array([w[j]]), np.array([w[j + 1]])
    fa, fb = np.array([sT[j] - level]), np.array([sT[j + 1] - level])
    return float(_crossings(lambda x, _: f(x) - level, a, b, fa, fb, width)[0])


def _sensitivity_peaks(sigma, w: np.ndarray, grid: np.ndarray) -> list[tuple[float, float]]:
    """Peaks of ``sigma_max`` of ``S``, ``T`` and ``S - T`` (curves 0, 1, 2 of ``grid``).

    ``S - T`` first; since ``S = (I + (S - T)) / 2`` and ``T = (I - (S - T)) / 2``,
    ``sigma(S)`` and ``sigma(T)`` stay below ``(1 + sigma(S - T)) / 2`` and reach
    ``(peak(S - T) - 1) / 2``: the brackets of ``S`` and ``T`` whose bound is
    below what the curve already reaches cannot hold its peak and are not searched
    (for a sharp peak, nearly all of them).
    """
    local = [_local_maxima(v) for v in grid]
    (peak_ST,), upper = _refine_peaks(
        lambda x, _: sigma(x, np.full(x.size, 2)), w, grid[2:], local[2:]
    )
    bound = (1 + upper[0]) / 2  # per grid interval
    kept = []
    for c in (0, 1):
        reached = max(grid[c].max(), (peak_ST[0] - 1) / 2)
        i = local[c]
        covering = np.maximum(bound[np.maximum(i - 1, 0)], bound[np.minimum(i, w.size - 2)])
        kept.append(i[covering * (1 + 1e-9) >= reached])
    (peak_S, peak_T), _ = _refine_peaks(sigma, w, grid[:2], kept)
    return [peak_S, peak_T, peak_ST]


def loop_shape(
    plant: StochasticPlant | control.StateSpace,
    mrc: MRC,
    eid: EIDFilter,
    gains: Gains,
    omega=None,
    *,
    tracking: str = "state",
    with_eid: bool = True,
) -> LoopShape:
    """Loop gain at the plant input, ``S``, ``T`` and margins, with the exact delay.

    Margins are meaningful only for a stable loop (check
    :func:`~eidmrc_toolbox.spectrum.delay_spectrum` first). Crossings and peaks
    are found on ``omega`` and refined on the exact loop. The default grid
    (:func:`loop_shape_grid` with the loop's own modes) reaches ten times past
    the fastest closed-loop mode and the high-frequency crossover of ``L``, and
    clusters points at every mode, so the peak of high-gain loops (far above
    the MRC cutoffs) is on it.

    Parameters
    ----------
    plant, mrc, eid, gains, tracking, with_eid
        As in :func:`loop_response`.
    omega : array_like, optional
        Positive increasing frequencies (rad/s), at least two; default
        :func:`loop_shape_grid` with ``modes`` the eigenvalues of the loop.

    Returns
    -------
    LoopShape

    Raises
    ------
    InputError, DimensionError
        Bad specifications, gains or ``omega``.

    Examples
    --------
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> ls = loop_shape(ex.plant, ex.mrc, ex.eid, ex.paper_gains, omega=np.geomspace(1, 1e3, 50))
    >>> ls.L.input_labels, len(ls.channels)
    (['up[0]', 'up[1]'], 2)
    """
    plant = as_plant(plant)  # a control.StateSpace is converted here
    k = _check(plant, mrc, eid, gains, tracking)
    m, p = plant.m, plant.p
    sys = cut_loop(
        plant, mrc, eid, gains, tracking=tracking, with_eid=with_eid, break_at_input=True
    )
    w = loop_shape_grid(mrc, modes=_loop_modes(sys, k, p, m)) if omega is None else as_omega(omega)
    if w.size < 2:  # crossings and peaks are bracketed between grid points
        raise InputError(
            f"omega must hold at least 2 frequencies for margins; got {w.size}", argument="omega"
        )
    # only xm and u out, xmd and up in: u = H up once the delay line is closed
    G = _Resolvent.of(sys, np.r_[0:k, 2 * k : 2 * k + m], np.r_[0:k, 2 * k + p : 2 * k + p + m])
    eye = np.eye(m)

    def input_loop(x):  # u = H up at frequencies x
        return _close_delay(G, k, mrc.period, 1j * np.asarray(x, dtype=float).reshape(-1))

    def sigma(x, curve):  # sigma_max of S, T or S - T (curve 0, 1, 2) at each x
        points, back = np.unique(x, return_inverse=True)  # the curves' searches share points
        S = np.linalg.inv(eye - input_loop(points))[back.reshape(-1)]
        c = np.asarray(curve)[:, None, None]
        return _singular_values(np.where(c == 0, S, np.where(c == 1, eye - S, 2 * S - eye)))[:, 0]

    H = input_loop(w)
    S = np.linalg.inv(eye - H)  # I + L with L = -H
    T = eye - S
    sS, sT = _singular_values(S), _singular_values(T)
    grid = np.stack([sS[:, 0], sT[:, 0], _singular_values(S - T)[:, 0]])
    peak_S, peak_T, peak_ST = _sensitivity_peaks(sigma, w, grid)
    alpha = 2.0 / peak_ST[0]
    up, u = signal_names("up", m), signal_names("u", m)
    gm = ((2 - alpha) / (2 + alpha), (2 + alpha) / (2 - alpha)) if alpha < 2 else (0.0, np.inf)
    wiggle = mrc.fundamental / 64  # the loop's wiggles are a harmonic spacing apart
    channels = _channel_margins(lambda x: _single_loops(input_loop(x)), w, _single_loops(H), wiggle)
    delay, delay_w = _input_delay_margin(input_loop, w, H)
    return LoopShape(
        omega=frozen_array(w),
        L=_frd(-H, w, up, u, "L"),
        S=_frd(S, w, up, up, "S"),
        T=_frd(T, w, up, u, "T"),
        sigma_S=frozen_array(sS),
        sigma_T=frozen_array(sT),
        peak_S=peak_S[0],
        peak_S_frequency=peak_S[1],
        peak_T=peak_T[0],
        peak_T_frequency=peak_T[1],
        disk_margin=float(alpha),
        disk_gain_margin=(float(gm[0]), float(gm[1])),
        disk_phase_margin=float(np.degrees(2 * np.arctan(alpha / 2))),
        channels=channels,
        disk_margin_frequency=peak_ST[1],
        input_delay_margin=delay,
        input_delay_frequency=delay_w,
        bandwidth_T=_bandwidth(lambda x: sigma(x, np.ones(x.size, int)), w, sT[:, 0], wiggle),
    )

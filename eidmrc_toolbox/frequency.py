"""Harmonic precision of the MRC and the cutoff trade-off of the paper's introduction.

At a harmonic ``w_h = h w0`` (``w0 = 2 pi / P``) the delay is exactly one,
``e^{-j w_h P} = 1``, so the internal model's loop ``Mrc(jw) e^{-jwP}`` differs
from a pure period-``P`` generator (loop gain exactly 1, infinite gain of
``1/(1 - loop)``) only through the low-pass. For a channel with cutoff ``wm``:

* attenuation ``|1 - Mrc(j w_h)| = w_h / |j w_h + wm|`` — zero for an ideal
  repetitive controller; the residual tracking error at ``w_h`` scales with it;
* gain of the internal model at the harmonic
  ``|1 / (1 - Mrc(j w_h))| = |j w_h + wm| / w_h`` (the inverse);
* phase lag of ``Mrc`` at the harmonic, ``atan(w_h / wm)``. It detunes the
  generator: the internal model's resonances sit where ``w P + lag(w) = 2 pi h``,
  i.e. about ``lag / P`` below the harmonics.

A higher cutoff tracks more harmonics precisely (smaller attenuation and lag)
but widens the band ``|Mrc(jw)| ~ 1`` in which the repetitive loop keeps gain
near one, and with it the delay phase ``w_c P`` the stabilising feedback has to
handle there (and that any LTI approximation of the delay has to represent):
the robustness side of the trade-off. :func:`cutoff_tradeoff` tabulates both.

For a non-diagonal ``wm = V diag(lambda_i) V^{-1}`` the internal model decouples
exactly in the modal coordinates ``V^{-1} xm`` (the delay is a scalar times
``I``), so "channels" are the modes ``lambda_i``: the formulas above with
``wm -> lambda_i``. In the original coordinates gains differ by at most ``cond(V)``.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

import numpy as np

from ._validation import as_positive_scalar, as_real_array, as_vector, frozen_array
from .errors import InputError
from .mrc import MRC, _open_unit

__all__ = ["CutoffTradeoff", "HarmonicPrecision", "cutoff_tradeoff", "harmonic_precision"]


@dataclass(frozen=True, eq=False)
class HarmonicPrecision:
    """How close an MRC is to a pure period-``P`` generator at each harmonic.

    Attributes
    ----------
    period : float
        ``P`` (s).
    harmonics : ndarray of int (H,)
        Harmonic numbers ``h``.
    omega : ndarray (H,)
        ``h w0`` (rad/s).
    cutoffs : ndarray (k,)
        Channel cutoffs ``diag(wm)``, or the modes (eigenvalues, possibly complex)
        of a non-diagonal ``wm``.
    attenuation : ndarray (H, k)
        ``|1 - Mrc_i(j h w0)|``.
    gain : ndarray (H, k)
        ``|1 / (1 - Mrc_i(j h w0) e^{-j h w0 P})| = 1 / attenuation``.
    phase_lag : ndarray (H, k)
        ``-arg Mrc_i(j h w0)`` (rad).
    modal : bool
        Whether the channels are modes of a non-diagonal ``wm``.
    """

    period: float
    harmonics: np.ndarray
    omega: np.ndarray
    cutoffs: np.ndarray
    attenuation: np.ndarray
    gain: np.ndarray
    phase_lag: np.ndarray
    modal: bool = False

    def to_text(self) -> str:
        """A fixed-width table: one row per harmonic, (attenuation, gain, lag) per channel."""
        label = "mode" if self.modal else "ch"
        head = f"{'h':>3} {'omega':>9}" + "".join(
            f" | {label + str(i) + ' |1-Mrc|':>14} {'gain':>9} {'lag deg':>8}"
            for i in range(self.cutoffs.size)
        )
        rows = [
            f"{h:>3d} {w:>9.4g}"
            + "".join(
                f" | {a:>14.3e} {g:>9.4g} {np.degrees(p):>8.3f}"
                for a, g, p in zip(att, gain, lag, strict=True)
            )
            for h, w, att, gain, lag in zip(
                self.harmonics,
                self.omega,
                self.attenuation,
                self.gain,
                self.phase_lag,
                strict=True,
            )
        ]
        title = f"Harmonic precision, P = {self.period:g} s, cutoffs {_fmt_cutoffs(self.cutoffs)}"
        return "\n".join([title, head, "-" * len(head), *rows])

    def __str__(self) -> str:
        return self.to_text()

    def __repr__(self) -> str:
        worst = f"; max |1 - Mrc| {self.attenuation.max():.4g}" if self.attenuation.size else ""
        more = "..." if self.cutoffs.size > _REPR_ITEMS else ""
        return (
            f"<HarmonicPrecision P = {self.period:g} s, {'modes' if self.modal else 'cutoffs'} "
            f"{_fmt_cutoffs(self.cutoffs[:_REPR_ITEMS])}{more}, "
            f"{_fmt_harmonics(self.harmonics)}{worst}>"
        )

    def _repr_html_(self) -> str:
        return "<pre>" + html.escape(self.to_text()) + "</pre>"

    def as_dict(self) -> dict:
        """JSON-serialisable nested lists (phase lag in rad)."""
        return {
            "period": self.period,
            "harmonics": self.harmonics.tolist(),
            "omega": self.omega.tolist(),
            "cutoffs": _cutoffs_json(self.cutoffs),
            "modal": self.modal,
            "attenuation": self.attenuation.tolist(),
            "gain": self.gain.tolist(),
            "phase_lag": self.phase_lag.tolist(),
        }


@dataclass(frozen=True, eq=False)
class CutoffTradeoff:
    """Precision versus robustness of a single-channel MRC over a set of cutoffs.

    Attributes
    ----------
    period, tol : float
        ``P`` (s) and the bandwidth tolerance (``|Mrc| >= 1 - tol``).
    cutoffs : ndarray (C,)
        Cutoffs ``wm`` (rad/s).
    harmonics : ndarray of int (H,)
    omega : ndarray (H,)
        ``h w0`` (rad/s).
    bandwidth : ndarray (C,)
        ``w_c = wm sqrt(1/(1 - tol)^2 - 1)`` (:meth:`MRC.bandwidth`).
    harmonics_in_band : ndarray of int (C,)
        Number of harmonics ``h w0 <= w_c``.
    delay_phase_in_band : ndarray (C,)
        ``w_c P`` (rad): delay phase inside the band where ``|Mrc| ~ 1``.
    attenuation, gain, phase_lag : ndarray (C, H)
        As in :class:`HarmonicPrecision` (phase lag in rad).
    """

    period: float
    tol: float
    cutoffs: np.ndarray
    harmonics: np.ndarray
    omega: np.ndarray
    bandwidth: np.ndarray
    harmonics_in_band: np.ndarray
    delay_phase_in_band: np.ndarray
    attenuation: np.ndarray
    gain: np.ndarray
    phase_lag: np.ndarray

    def to_text(self) -> str:
        """Two fixed-width tables: band and attenuation per cutoff, then phase lag."""
        hs = "".join(f" {'h=' + str(h):>9}" for h in self.harmonics)
        head = f"{'wm':>9} {'w_c':>9} {'#h<=w_c':>8} {'w_c*P':>9} |{hs}"
        lag_head = f"{'wm':>9} |{hs}"
        lines = [
            f"Cutoff trade-off, P = {self.period:g} s (w0 = {2 * np.pi / self.period:.4g} rad/s), "
            f"band w_c: |Mrc| >= {1 - self.tol:g}; attenuation |1 - Mrc(j h w0)|",
            head,
            "-" * len(head),
        ]
        for c, bw, nh, ph, att in zip(
            self.cutoffs,
            self.bandwidth,
            self.harmonics_in_band,
            self.delay_phase_in_band,
            self.attenuation,
            strict=True,
        ):
            atts = "".join(f" {a:>9.3e}" for a in att)
            lines.append(f"{c:>9.4g} {bw:>9.4g} {nh:>8d} {ph:>9.4g} |{atts}")
        lines += ["", "Phase lag of Mrc at the harmonics (deg)", lag_head, "-" * len(lag_head)]
        for c, lag in zip(self.cutoffs, self.phase_lag, strict=True):
            lines.append(f"{c:>9.4g} |" + "".join(f" {np.degrees(p):>9.3f}" for p in lag))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.to_text()

    def __repr__(self) -> str:
        cut = f"{self.cutoffs.min():.4g} .. {self.cutoffs.max():.4g}" if self.cutoffs.size else "-"
        return (
            f"<CutoffTradeoff P = {self.period:g} s, tol = {self.tol:g}, "
            f"{self.cutoffs.size} cutoffs {cut} rad/s, {_fmt_harmonics(self.harmonics)}>"
        )

    def _repr_html_(self) -> str:
        return "<pre>" + html.escape(self.to_text()) + "</pre>"

    def as_dict(self) -> dict:
        """JSON-serialisable nested lists (phase lag in rad)."""
        return {
            key: (val.tolist() if isinstance(val, np.ndarray) else val)
            for key, val in self.__dict__.items()
        }


def harmonic_precision(mrc: MRC, harmonics=5) -> HarmonicPrecision:
    """Attenuation, internal-model gain and phase lag of ``mrc`` at its harmonics.

    Parameters
    ----------
    mrc : MRC
    harmonics : int or sequence of int
        A count ``H`` (harmonics ``1..H``) or explicit positive harmonic numbers.

    Returns
    -------
    HarmonicPrecision

    Raises
    ------
    InputError
        ``mrc`` is not an :class:`MRC`, bad ``harmonics``, or a non-diagonal
        ``wm`` that is not diagonalisable (no modal channels).

    Examples
    --------
    >>> hp = harmonic_precision(MRC(2.0, [250.0, 100.0]), harmonics=2)
    >>> np.round(hp.attenuation, 4)  # pi h / |j pi h + wm|
    array([[0.0126, 0.0314],
           [0.0251, 0.0627]])
    """
    if not isinstance(mrc, MRC):
        raise InputError(f"mrc must be an MRC; got {type(mrc).__name__}", argument="mrc")
    h = _harmonic_numbers(harmonics)
    modes = np.diag(mrc.wm).astype(complex) if mrc.is_diagonal else _modes(mrc.wm)
    w = mrc.fundamental * h
    att, lag = _per_channel(w, modes)
    return HarmonicPrecision(
        period=mrc.period,
        harmonics=_frozen_int(h),
        omega=frozen_array(w),
        cutoffs=_frozen_modes(modes),
        attenuation=frozen_array(att),
        gain=frozen_array(1.0 / att),
        phase_lag=frozen_array(lag),
        modal=not mrc.is_diagonal,
    )


def cutoff_tradeoff(period: float, cutoffs, harmonics=5, tol: float = 0.05) -> CutoffTradeoff:
    """The precision/robustness trade-off of the MRC cutoff (paper, Section I).

    Parameters
    ----------
    period : float
        ``P`` (s).
    cutoffs : array_like (C,)
        Positive cutoffs ``wm`` (rad/s) to compare.
    harmonics : int or sequence of int
        As in :func:`harmonic_precision`.
    tol : float
        Bandwidth tolerance, ``0 < tol < 1``.

    Returns
    -------
    CutoffTradeoff
        Printable (``print(table)``) and JSON-ready (``table.as_dict()``).

    Examples
    --------
    >>> t = cutoff_tradeoff(2.0, [10.0, 100.0], harmonics=1)
    >>> np.round(t.bandwidth, 3), t.harmonics_in_band.tolist()
    (array([ 3.287, 32.868]), [1, 10])
    """
    period = as_positive_scalar("period", period)
    wm = as_vector("cutoffs", cutoffs)
    if wm.size == 0 or np.any(wm <= 0):
        raise InputError(f"cutoffs must be non-empty and positive; got {wm}", argument="cutoffs")
    tol = _open_unit("tol", tol)
    h = _harmonic_numbers(harmonics)
    bandwidth = np.array([MRC(period, c).bandwidth(tol)[0] for c in wm])
    w0 = 2.0 * np.pi / period
    att, lag = _per_channel(w0 * h, wm.astype(complex))
    return CutoffTradeoff(
        period=period,
        tol=tol,
        cutoffs=wm,
        harmonics=_frozen_int(h),
        omega=frozen_array(w0 * h),
        bandwidth=frozen_array(bandwidth),
        harmonics_in_band=_frozen_int(np.floor(bandwidth / w0)),
        delay_phase_in_band=frozen_array(bandwidth * period),
        attenuation=frozen_array(att.T),
        gain=frozen_array(1.0 / att.T),
        phase_lag=frozen_array(lag.T),
    )


def _per_channel(w: np.ndarray, modes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # (H, k): |1 - lam/(jw + lam)| = |jw / (jw + lam)| and -arg(lam / (jw + lam)).
    s = 1j * w[:, None] + modes[None, :]
    return np.abs(1j * w[:, None] / s), np.angle(s) - np.angle(modes)[None, :]


def _modes(wm: np.ndarray) -> np.ndarray:
    lam, V = np.linalg.eig(wm)
    if np.linalg.cond(V) > 1.0 / np.sqrt(np.finfo(float).eps):
        raise InputError(
            "a non-diagonal wm must be diagonalisable for per-mode harmonic precision "
            f"(eigenvector matrix condition number {np.linalg.cond(V):.2e})",
            argument="mrc",
        )
    return lam[np.lexsort((lam.imag, lam.real))]


def _harmonic_numbers(harmonics) -> np.ndarray:
    if isinstance(harmonics, (int, np.integer)) and not isinstance(harmonics, bool):
        if harmonics < 1:
            raise InputError(
                f"harmonics must be a positive count or harmonic numbers; got {harmonics}",
                argument="harmonics",
            )
        return np.arange(1, int(harmonics) + 1)
    h = as_real_array("harmonics", harmonics)  # no strings, bools, NaN or inf
    if (
        h.ndim != 1
        or h.size == 0
        or np.any(h < 1)
        or np.any(h > _MAX_HARMONIC)
        or np.any(h != np.round(h))
    ):
        raise InputError(
            f"harmonics must be positive integers up to 2**53 (1 = fundamental); got {harmonics!r}",
            argument="harmonics",
        )
    return h.astype(int)


_MAX_HARMONIC = 2.0**53  # integers beyond are not exact in float (and overflow int64 soon after)


def _frozen_int(a) -> np.ndarray:
    out = np.asarray(a).astype(int)
    out.setflags(write=False)
    return out


def _frozen_modes(modes: np.ndarray) -> np.ndarray:
    out = modes.real.copy() if np.all(modes.imag == 0) else modes.copy()
    out.setflags(write=False)
    return out


_REPR_ITEMS = 6  # cutoffs spelled out in a repr


def _fmt_harmonics(h: np.ndarray) -> str:
    """``"5 harmonics 1 .. 5"`` for reprs."""
    return f"{h.size} harmonics {h.min()} .. {h.max()}" if h.size else "no harmonics"


def _fmt_cutoffs(c: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in c) + "]"


def _cutoffs_json(c: np.ndarray) -> list:
    return c.tolist() if np.isrealobj(c) else [[v.real, v.imag] for v in c]

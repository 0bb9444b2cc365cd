"""The modified repetitive controller (MRC): specification and LTI/frequency models.

``Xm(s) = E(s) / (1 - Mrc(s) e^{-sP})`` with the low-pass
``Mrc(s) = wm (sI + wm)^{-1}``, eqs. (3)-(4) of the paper. A realisation that
needs no derivative of ``e``: ``xm = e + v``, ``dv/dt = -wm v + wm xm(t - P)``.

Signal names follow that realisation, so the blocks connect by name::

    e[i] --(+)--> xm[i] --[delay e^{-sP}]--> xmd[i] --[Mrc(s)]--> v[i] --+
            ^                                                            |
            +------------------------------------------------------------+

The delay line can only be an LTI system through a Padé approximation. The
``[N/N]`` Padé approximant ``R_N(s)`` of ``e^{-sP}`` is all-pass
(``|R_N(jw)| = 1``), so its complex error ``|R_N(jw) - e^{-jwP}|`` equals
``2 |sin(phase error / 2)|``. It is accurate only for ``w P <= c(N, tol)``; the
leading term of the Padé remainder, ``(N!)^2 / ((2N)! (2N+1)!) (wP)^{2N+1}``,
gives the conservative rule ``c(N, tol) ~ (tol (2N)! (2N+1)! / (N!)^2)^{1/(2N+1)}``
and :func:`pade_validity` computes ``c`` exactly (first crossing of ``tol``).
For ``tol = 0.01`` ``c = 0.50, 1.53, 2.81, 4.24, 5.76, 7.34, ..., 17.5`` for
``N = 1, 2, ..., 12``: roughly ``c ~ 1.5 N - 1``. Above ``N = 12`` the balanced
realisation's eigenvalue condition number exceeds ~1e6 and grows tenfold per
order, so orders above :data:`MAX_PADE_ORDER` are refused. With the paper's
``P = 2 s`` and cutoffs of 100-250 rad/s (``wP`` = 200-500 rad) no usable
order can follow the delay: frequency work uses the exact ``exp(-j w P)``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, cast

import numpy as np
import numpy.typing as npt
import scipy.linalg

from ._validation import (
    as_matrix,
    as_positive_scalar,
    as_real_array,
    as_vector,
    check_hurwitz,
    frozen_array,
)
from .errors import DimensionError, InputError, PadeRangeWarning
from .plant import signal_names

if TYPE_CHECKING:
    import control

__all__ = [
    "DEFAULT_PADE_ORDER",
    "MAX_PADE_ORDER",
    "MRC",
    "PADE_TOL",
    "as_omega",
    "pade_order",
    "pade_validity",
]

#: Highest Padé order the toolbox realises (see the module docstring).
MAX_PADE_ORDER = 12
#: Default Padé order for :meth:`MRC.delay` and :meth:`MRC.internal_model`.
DEFAULT_PADE_ORDER = 6
#: Default tolerance on the complex error ``|R_N(jw) - e^{-jwP}|`` (about 0.57 deg of phase).
PADE_TOL = 0.01


@dataclass(frozen=True, eq=False)
class MRC:
    """Modified repetitive controller with period ``P`` and cutoff matrix ``wm``.

    Parameters
    ----------
    period : float
        Period ``P`` of the reference (seconds), the length of the delay line.
    cutoff : float, array_like (k,) or array_like (k, k)
        Cutoff of the low-pass ``Mrc(s)``: a positive scalar (same for every
        channel), a vector of per-channel cutoffs (``wm = diag(cutoff)``) or a
        full ``k x k`` matrix ``wm`` whose eigenvalues have positive real parts.
    channels : int, optional
        Number of channels ``k``; required only when ``cutoff`` is a scalar and
        more than one channel is wanted. ``k = n`` for state tracking, ``q`` for
        output tracking.

    Raises
    ------
    InputError
        Non-positive or non-finite period or cutoff, or a cutoff matrix that is
        not stable as a low-pass (an eigenvalue with non-positive real part).
    DimensionError
        ``channels`` inconsistent with the size of ``cutoff``.

    Examples
    --------
    >>> mrc = MRC(period=2.0, cutoff=[250.0, 100.0])
    >>> mrc.channels
    2
    >>> np.round(mrc.bandwidth(tol=0.05), 2)
    array([82.17, 32.87])
    """

    period: float
    cutoff: npt.ArrayLike
    # normalised to the number of channels in __post_init__ (None: from the cutoff)
    channels: int = None  # type: ignore[assignment]

    def __post_init__(self):
        period = as_positive_scalar("period", self.period)
        raw = as_real_array("cutoff", self.cutoff)
        if raw.ndim == 0:
            k = 1 if self.channels is None else _positive_int("channels", self.channels)
            wm = np.eye(k) * as_positive_scalar("cutoff", raw)
        elif raw.ndim == 1:
            if raw.size == 0 or np.any(raw <= 0):
                raise InputError(
                    f"cutoff entries must be positive and finite; got {raw}",
                    argument="cutoff",
                )
            wm = np.diag(raw)
        else:
            wm = np.array(as_matrix("cutoff", raw, square=True))
            check_hurwitz(
                "cutoff", wm, sign=+1, what="Mrc(s) = wm (sI + wm)^-1 must be a stable low-pass"
            )
        if self.channels is not None and _positive_int("channels", self.channels) != wm.shape[0]:
            raise DimensionError(
                f"channels={self.channels} does not match the cutoff of size {wm.shape[0]}",
                argument="channels",
            )
        object.__setattr__(self, "period", period)
        object.__setattr__(self, "cutoff", frozen_array(wm))
        object.__setattr__(self, "channels", wm.shape[0])

    @classmethod
    def from_lowpass(cls, period: float, lowpass: control.StateSpace) -> MRC:
        """The MRC whose low-pass is the given system: ``lowpass = wm (sI + wm)^-1``.

        Any minimal ``k``-state realisation ``(A, B, C, 0)`` of that transfer
        matrix has ``C`` invertible, ``wm = C B`` and ``A = -B C`` (it is
        ``T^-1 (-wm) T, T^-1 wm, T``); these are checked.

        Parameters
        ----------
        period : float
            The delay ``P`` (s).
        lowpass : control.StateSpace
            ``k`` states, ``k`` inputs and outputs, ``D = 0``, continuous time.

        Returns
        -------
        MRC

        Raises
        ------
        InputError
            ``lowpass`` is not such a first-order low-pass with unit DC gain.

        Examples
        --------
        >>> import control
        >>> mrc = MRC.from_lowpass(2.0, control.ss([[-5.0]], [[5.0]], [[1.0]], 0))
        >>> float(mrc.wm[0, 0])
        5.0
        """
        from .eid import _check_lti

        _check_lti("lowpass", lowpass)
        A, B, C = (np.asarray(M, dtype=float) for M in (lowpass.A, lowpass.B, lowpass.C))
        k = A.shape[0]
        square = B.shape == (k, k) and C.shape == (k, k)
        if not square or np.linalg.matrix_rank(C) < k:
            raise InputError(
                f"lowpass must have as many states as inputs and outputs and an invertible C "
                f"(a minimal realisation of wm (sI + wm)^-1); got {k} states, "
                f"{lowpass.ninputs} inputs, {lowpass.noutputs} outputs",
                argument="lowpass",
            )
        scale = max(np.linalg.norm(A), np.linalg.norm(B @ C))
        if np.linalg.norm(A + B @ C) > 1e-9 * scale:
            raise InputError(
                "lowpass is not of the form wm (sI + wm)^-1 (unit DC gain, first order): "
                "A + B C must vanish",
                argument="lowpass",
            )
        return cls(period=period, cutoff=C @ B)

    @property
    def wm(self) -> np.ndarray:
        """The cutoff matrix ``wm`` (k x k)."""
        return cast(np.ndarray, self.cutoff)

    @property
    def is_diagonal(self) -> bool:
        """Whether ``wm`` is diagonal (channels decoupled)."""
        return bool(np.all(self.wm == np.diag(np.diag(self.wm))))

    @property
    def fundamental(self) -> float:
        """Fundamental angular frequency ``w0 = 2 pi / P`` (rad/s)."""
        return 2.0 * np.pi / self.period

    @property
    def cutoff_max(self) -> float:
        """Largest cutoff ``max |eig(wm)|`` (rad/s): where ``Mrc`` starts to roll off."""
        return float(np.max(np.abs(np.linalg.eigvals(self.wm))))

    def harmonics(self, count: int) -> np.ndarray:
        """Angular frequencies ``k w0`` of the first ``count`` harmonics, k = 1..count."""
        return self.fundamental * np.arange(1, _positive_int("count", count) + 1)

    def with_cutoff_scale(self, scale: float) -> MRC:
        """A copy with ``wm`` multiplied by a positive ``scale`` (for cutoff sweeps)."""
        factor = as_positive_scalar("scale", scale)
        with np.errstate(over="ignore"):  # an overflow is refused below, by name
            wm = self.wm * factor
        if not np.all(np.isfinite(wm)):
            raise InputError(
                f"scale {factor:g} overflows the cutoff (largest |wm| entry "
                f"{float(np.abs(self.wm).max()):g})",
                argument="scale",
            )
        return MRC(self.period, wm)

    # frequency grids and responses ----------------------------------------------------
    def frequency_grid(self, points: int = 2000, upper: float | None = None) -> np.ndarray:
        """A default ``omega`` for frequency responses of this MRC (rad/s, increasing).

        ``points`` log-spaced frequencies from ``min(w0, min |eig wm|) / 10`` to
        ``upper`` (default ``10 max |eig wm|``), merged with the harmonics
        ``h w0`` in that range (at most ``points`` of them), so that the internal
        model's gain at every harmonic is on the grid. Its resonances sit just
        below the harmonics and are far narrower than any grid (width about
        ``(1 - |Mrc|) / P``); their height is not what a plot on this grid shows.

        Parameters
        ----------
        points : int
            Number of log-spaced points (>= 2).
        upper : float, optional
            Highest frequency (rad/s).

        Returns
        -------
        ndarray (N,)
        """
        if _positive_int("points", points) < 2:
            raise InputError(f"points must be at least 2; got {points}", argument="points")
        cut = np.abs(np.linalg.eigvals(self.wm))
        lower = min(self.fundamental, float(cut.min())) / 10.0
        top = 10.0 * float(cut.max()) if upper is None else as_positive_scalar("upper", upper)
        if top <= lower:
            raise InputError(
                f"upper must exceed the grid's lower end {lower:.3g} rad/s; got {top}",
                argument="upper",
            )
        count = min(points, int(np.floor(top / self.fundamental)))
        harmonics = self.fundamental * np.arange(1, count + 1)
        grid = np.geomspace(lower, top, points)
        return np.unique(np.concatenate([grid, harmonics[harmonics >= lower]]))

    def lowpass_response(self, omega) -> np.ndarray:
        """``Mrc(jw) = wm (jwI + wm)^{-1}`` as an array of shape (k, k, N).

        The layout is python-control's ``frdata`` (outputs, inputs, frequency).
        """
        w = as_omega(omega)
        return np.moveaxis(self._lowpass_stack(w), 0, -1)

    def _lowpass_stack(self, w: np.ndarray) -> np.ndarray:
        # (N, k, k); wm and (jwI + wm)^-1 commute, so M = (jwI + wm)^-1 wm.
        k = self.channels
        if self.is_diagonal:
            d = np.diag(self.wm)
            out = np.zeros((w.size, k, k), dtype=np.complex128)
            out[:, np.arange(k), np.arange(k)] = d / (1j * w[:, None] + d)
            return out
        shifted = 1j * w[:, None, None] * np.eye(k) + self.wm
        return np.linalg.solve(shifted, np.broadcast_to(self.wm, shifted.shape).astype(complex))

    # LTI blocks ---------------------------------------------------------------------
    def lowpass(self) -> control.StateSpace:
        """``Mrc(s) = wm (sI + wm)^{-1}`` as a ``control.StateSpace``.

        Inputs ``xmd[i]`` (the delayed ``xm``), outputs and states ``v[i]``:
        ``dv/dt = -wm v + wm xmd``, the paper's realisation of the delay line's filter.

        Examples
        --------
        >>> sys = MRC(2.0, [250.0, 100.0]).lowpass()
        >>> sys.input_labels, sys.output_labels
        (['xmd[0]', 'xmd[1]'], ['v[0]', 'v[1]'])
        >>> np.diag(sys.dcgain())
        array([1., 1.])
        """
        import control

        k = self.channels
        return control.ss(
            -self.wm,
            self.wm,
            np.eye(k),
            np.zeros((k, k)),
            inputs=signal_names("xmd", k),
            outputs=signal_names("v", k),
            states=signal_names("v", k),
            name="Mrc",
        )

    def delay(
        self,
        method: str = "pade",
        order: int = DEFAULT_PADE_ORDER,
        *,
        omega=None,
        tol: float = PADE_TOL,
        strict: bool = False,
    ) -> control.StateSpace | control.FrequencyResponseData:
        """The delay line ``e^{-sP} I_k``: Padé state space or exact frequency response.

        Parameters
        ----------
        method : {"pade", "exact"}
            ``"pade"``: a ``control.StateSpace`` with one ``[order/order]`` Padé
            approximant per channel (balanced realisation). ``"exact"``: a
            ``control.FrequencyResponseData`` of ``exp(-j w P) I`` on ``omega``.
        order : int
            Padé order ``N``, ``1 <= N <=`` :data:`MAX_PADE_ORDER`.
        omega : array_like or float, optional
            For ``"pade"``: the frequencies (or the highest frequency) the
            approximation must represent; default :attr:`cutoff_max`, where
            ``Mrc`` still passes the delayed signal. For ``"exact"``: the
            frequency grid; default :meth:`frequency_grid`.
        tol : float
            Admissible complex error ``|R_N(jw) - e^{-jwP}|``, ``0 < tol < 1``.
        strict : bool
            Raise instead of warn when ``order`` cannot cover ``omega``.
            ``order``, ``tol`` and ``strict`` are checked for either method.

        Returns
        -------
        control.StateSpace or control.FrequencyResponseData
            Inputs ``xm[i]``, outputs ``xmd[i]``.

        Raises
        ------
        InputError
            Unknown method, bad order/tol/omega; with ``strict=True`` also when
            the Padé validity frequency (:func:`pade_validity`) is below ``max(omega)``.

        Warns
        -----
        PadeRangeWarning
            The approximation cannot follow the delay up to ``max(omega)``.

        Examples
        --------
        >>> d = MRC(0.1, 5.0).delay(order=4)
        >>> d.nstates, d.input_labels, d.output_labels
        (4, ['xm[0]'], ['xmd[0]'])
        """
        import control

        k = self.channels
        method = _choice("method", method, ("pade", "exact"))
        if method == "exact":
            _pade_args(order, tol, strict)
            w = self.frequency_grid() if omega is None else as_omega(omega)
            data = np.exp(-1j * w * self.period)[None, None, :] * np.eye(k)[:, :, None]
            return control.frd(
                data, w, inputs=signal_names("xm", k), outputs=signal_names("xmd", k), name="delay"
            )
        self._check_pade_range(order, omega, tol, strict)
        return self._pade_delay(int(order))

    def internal_model(
        self,
        method: str = "exact",
        omega=None,
        *,
        order: int = DEFAULT_PADE_ORDER,
        tol: float = PADE_TOL,
        strict: bool = False,
    ) -> control.FrequencyResponseData | control.StateSpace:
        """The internal model ``Xm(s)/E(s) = (I - Mrc(s) e^{-sP})^{-1}`` (k x k).

        Parameters
        ----------
        method : {"exact", "pade"}
            ``"exact"`` (default, for frequency work): a
            ``control.FrequencyResponseData`` of ``(I - Mrc(jw) e^{-jwP})^{-1}``
            on ``omega`` with the exact delay. ``"pade"``: a ``control.StateSpace``
            built by ``control.interconnect`` as the positive-feedback loop
            ``xm = e + Mrc(s) R_N(s) xm`` (signal names in the module docstring).
        omega : array_like or float, optional
            ``"exact"``: frequencies (rad/s, positive, increasing; the model has a
            pole at ``w = 0``), default :meth:`frequency_grid`. ``"pade"``: the
            frequencies the approximation must represent, as in :meth:`delay`.
        order, tol, strict
            Padé order, tolerance and strictness, as in :meth:`delay`; checked
            for either method.

        Returns
        -------
        control.FrequencyResponseData or control.StateSpace
            Inputs ``e[i]``, outputs ``xm[i]``.

        Examples
        --------
        At a harmonic ``e^{-jwP} = 1``, so the gain is ``|jw + wm| / w``:

        >>> mrc = MRC(2.0, 250.0)
        >>> w0 = mrc.fundamental
        >>> g = mrc.internal_model(omega=[w0])
        >>> bool(np.isclose(abs(g.frdata[0, 0, 0]), abs(1j * w0 + 250.0) / w0))
        True
        """
        import control

        k = self.channels
        method = _choice("method", method, ("exact", "pade"))
        if method == "pade":
            self._check_pade_range(order, omega, tol, strict)
            junction = control.summing_junction(
                inputs=["e", "v"], output="xm", dimension=k, name="sum"
            )
            return control.interconnect(
                [self._pade_delay(int(order)), self.lowpass(), junction],
                inputs=signal_names("e", k),
                outputs=signal_names("xm", k),
                name="internal_model",
            )
        _pade_args(order, tol, strict)
        w = self.frequency_grid() if omega is None else as_omega(omega)
        loop = self._lowpass_stack(w) * np.exp(-1j * w * self.period)[:, None, None]
        eye = np.eye(k)
        try:
            stack = np.linalg.solve(eye - loop, np.broadcast_to(eye, loop.shape).astype(complex))
        except np.linalg.LinAlgError as exc:
            raise InputError(
                "omega contains a pole of the internal model (I - Mrc e^{-jwP} singular)",
                argument="omega",
            ) from exc
        return control.frd(
            np.moveaxis(stack, 0, -1),
            w,
            inputs=signal_names("e", k),
            outputs=signal_names("xm", k),
            name="internal_model",
        )

    def bandwidth(self, tol: float = 0.05) -> np.ndarray:
        """Band ``[0, w_c]`` over which ``|Mrc(jw)| >= 1 - tol`` (the paper's ``|Mrc| ~ 1``).

        Parameters
        ----------
        tol : float
            Admissible drop of ``|Mrc|`` below 1, ``1e-12 <= tol < 1``.

        Returns
        -------
        ndarray (k,)
            Diagonal ``wm``: per channel, in channel order, the closed form
            ``w_c = wm_i sqrt(1/(1 - tol)^2 - 1)``. Full ``wm``: for each
            singular value ``s_1 >= ... >= s_k`` of ``Mrc(jw)``, the first
            frequency where it drops below ``1 - tol`` (found on a 1024-point
            geometric grid up to the bound ``||wm|| (1 + 1/(1 - tol))``, then
            refined with Brent's method); the last entry, from the smallest
            singular value, is the band in which every direction passes.
        """
        drop = _open_unit("tol", tol)
        if drop < _MIN_DROP:  # 1 - tol rounds to (nearly) 1: the band would come out 0
            raise InputError(
                f"tol must be at least {_MIN_DROP:g}: a smaller drop of |Mrc| below 1 is not "
                f"resolved in floating point; got {tol!r}",
                argument="tol",
            )
        level = 1.0 - drop
        if self.is_diagonal:
            return frozen_array(np.diag(self.wm) * np.sqrt(1.0 / level**2 - 1.0))

        def singular(w: float) -> np.ndarray:
            return np.linalg.svd(self._lowpass_stack(np.array([w]))[0], compute_uv=False)

        # ||Mrc(jw)|| <= ||wm|| / (w - ||wm||), below 1 - tol beyond this bound.
        top = 1.01 * np.linalg.norm(self.wm, 2) * (1.0 + 1.0 / level)
        grid = np.concatenate([[0.0], np.geomspace(top * 1e-9, top, 1024)])
        sv = np.linalg.svd(self._lowpass_stack(grid), compute_uv=False)
        from scipy.optimize import brentq  # on use: 0.2 s of imports the simulator never needs

        out = []
        for i in range(self.channels):
            j = int(np.argmax(sv[:, i] < level))  # sv = 1 at w = 0, so j >= 1
            out.append(
                brentq(lambda w, i=i: singular(w)[i] - level, grid[j - 1], grid[j], xtol=1e-12)
            )
        return frozen_array(np.array(out))

    def _pade_delay(self, order: int) -> control.StateSpace:
        import control

        A, B, C, D = _unit_pade_realisation(order)
        k, eye = self.channels, np.eye(self.channels)
        return control.ss(
            np.kron(eye, A) / self.period,  # R_N(sP): time-scaled unit-delay realisation
            np.kron(eye, B) / self.period,
            np.kron(eye, C),
            D * eye,
            inputs=signal_names("xm", k),
            outputs=signal_names("xmd", k),
            states=[f"delay{i}[{j}]" for i in range(k) for j in range(order)],
            name="delay",
        )

    def _check_pade_range(self, order, omega, tol, strict) -> None:
        order, tol, strict = _pade_args(order, tol, strict)
        if omega is None:
            needed, source = self.cutoff_max, "the MRC cutoff max|eig(wm)|"
        else:
            needed, source = float(np.max(as_omega(omega, allow_scalar=True))), "max(omega)"
        valid = pade_validity(order, self.period, tol)
        if needed <= valid:
            return
        try:
            better = f"order {pade_order(needed, self.period, tol)} would"
        except InputError:
            better = f"no order <= {MAX_PADE_ORDER} can; use the exact delay (method='exact')"
        message = (
            f"a Padé approximation of order {order} follows e^(-sP) (P = {self.period:g} s) "
            f"within {tol:g} only up to {valid:.4g} rad/s, but {source} is {needed:.4g} rad/s "
            f"(w P = {needed * self.period:.4g} rad); {better}"
        )
        if strict:
            raise InputError(message, argument="order")
        warnings.warn(message, PadeRangeWarning, stacklevel=3)  # the caller of delay()


# Padé helpers -------------------------------------------------------------------------
def pade_validity(order: int, delay: float, tol: float = PADE_TOL) -> float:
    """Highest frequency up to which the Padé approximant follows ``e^{-s delay}``.

    Parameters
    ----------
    order : int
        Padé order ``N`` (``[N/N]`` approximant), ``1 <= N <=`` :data:`MAX_PADE_ORDER`.
    delay : float
        The delay ``P`` (s).
    tol : float
        Admissible complex error ``|R_N(jw) - e^{-jwP}|`` (``0 < tol < 1``); since
        ``|R_N(jw)| = 1`` it is a phase error of ``2 arcsin(tol / 2)``.

    Returns
    -------
    float
        ``c(N, tol) / P`` (rad/s): the error stays within ``tol`` on ``[0, c/P]``.

    Examples
    --------
    >>> round(pade_validity(6, 2.0), 3)
    3.668
    """
    return _unit_validity(_pade_order_arg(order), _open_unit("tol", tol)) / as_positive_scalar(
        "delay", delay
    )


def pade_order(omega_max: float, delay: float, tol: float = PADE_TOL) -> int:
    """Smallest Padé order that follows ``e^{-s delay}`` within ``tol`` up to ``omega_max``.

    Parameters
    ----------
    omega_max : float
        Highest frequency (rad/s, positive) that must be followed.
    delay : float
        The delay (s, positive).
    tol : float
        Largest absolute error ``|R_N(jw) - e^{-jw delay}|`` allowed on
        ``[0, omega_max]``, in ``(0, 1)``; default :data:`PADE_TOL`.

    Returns
    -------
    int
        The order, between 1 and :data:`MAX_PADE_ORDER`.

    Raises
    ------
    InputError
        Non-positive or non-finite ``omega_max`` or ``delay``, ``tol`` outside
        ``(0, 1)``, or no order up to :data:`MAX_PADE_ORDER` is enough
        (``argument="omega_max"``).

    Examples
    --------
    >>> pade_order(1.0, 2.0)  # w P = 2 rad: order 2 reaches 1.53 rad, order 3 2.81
    3
    """
    w = as_positive_scalar("omega_max", omega_max)
    tol = _open_unit("tol", tol)
    delay = as_positive_scalar("delay", delay)
    for order in range(1, MAX_PADE_ORDER + 1):
        if _unit_validity(order, tol) >= w * delay:
            return order
    raise InputError(
        f"no Padé order <= {MAX_PADE_ORDER} follows a delay of {delay:g} s within {tol:g} up to "
        f"{w:.4g} rad/s (w P = {w * delay:.4g} rad; order 12 reaches "
        f"{_unit_validity(MAX_PADE_ORDER, tol):.3g} rad)",
        argument="omega_max",
    )


def _unit_pade_error(order: int, x: np.ndarray) -> np.ndarray:
    # R_N(s) = (-1)^N prod (s + r_i) / (s - r_i) over the denominator roots: no large
    # coefficients are evaluated, so this is accurate for every order we allow.
    import control

    roots = np.roots(control.pade(1.0, order)[1])
    s = 1j * np.asarray(x, dtype=float)[..., None]
    approx = (-1.0) ** order * np.prod((s + roots) / (s - roots), axis=-1)
    return np.abs(approx - np.exp(-1j * np.asarray(x, dtype=float)))


@lru_cache(maxsize=256)
def _unit_validity(order: int, tol: float) -> float:
    # The phase of R_N saturates at N pi, so the error reaches 2 > tol before (N + 1) pi.
    x = np.linspace(0.0, (order + 1) * np.pi, 64 * (order + 1))
    j = int(np.argmax(_unit_pade_error(order, x) > tol))
    from scipy.optimize import brentq

    return float(brentq(lambda t: _unit_pade_error(order, t) - tol, x[j - 1], x[j], xtol=1e-12))


@lru_cache(maxsize=MAX_PADE_ORDER)
def _unit_pade_realisation(order: int) -> tuple[np.ndarray, ...]:
    # Companion form of the unit-delay Padé, diagonally balanced: an exact similarity
    # (powers of 2) that keeps the eigenvalue condition number ~4e5 at order 12
    # instead of ~1e16.
    import control

    sys = control.ss(control.tf(*control.pade(1.0, order)))
    A, scale = scipy.linalg.matrix_balance(np.asarray(sys.A), permute=False)
    t = np.diag(scale)
    return A, np.asarray(sys.B) / t[:, None], np.asarray(sys.C) * t[None, :], np.asarray(sys.D)


# argument checks ----------------------------------------------------------------------
def as_omega(value, name: str = "omega", *, allow_scalar: bool = False) -> np.ndarray:
    """Validate a frequency grid: finite, positive, strictly increasing (rad/s).

    ``allow_scalar`` accepts a single frequency (a range's upper end).

    Parameters
    ----------
    value : array_like
        The frequencies (rad/s).
    name : str
        Argument name used in error messages.
    allow_scalar : bool
        Accept a scalar (returned as a one-entry grid).

    Returns
    -------
    numpy.ndarray
        Read-only 1-D float array of the frequencies.

    Raises
    ------
    InputError
        ``value`` is ``None``, a scalar (unless ``allow_scalar``), empty,
        non-numeric or non-finite, has non-positive entries or is not strictly
        increasing.
    DimensionError
        ``value`` is not a vector.
    """
    if value is None:
        raise InputError(f"{name} must be given", argument=name)
    arr = as_real_array(name, value)  # first: a ragged list gets a named error here
    if arr.ndim == 0 and not allow_scalar:
        raise InputError(
            f"{name} must be a 1-D array of frequencies; got a scalar {value!r}", argument=name
        )
    w = as_vector(name, arr)
    if w.size == 0 or np.any(w <= 0):
        raise InputError(
            f"{name} must be non-empty with positive frequencies (rad/s); got {w}",
            argument=name,
        )
    if np.any(np.diff(w) <= 0):
        raise InputError(f"{name} must be strictly increasing", argument=name)
    return w


def _pade_order_arg(order) -> int:
    order = _positive_int("order", order)
    if order > MAX_PADE_ORDER:
        raise InputError(
            f"Padé order {order} exceeds {MAX_PADE_ORDER}: its realisation is numerically "
            f"ill-conditioned (eigenvalue condition number > 1e6). Use the exact delay for "
            f"frequency responses, or a lower order over a lower frequency range",
            argument="order",
        )
    return order


def _pade_args(order, tol, strict) -> tuple[int, float, bool]:
    """Validate the Padé keywords (also for ``method="exact"``, where they are unused)."""
    if not isinstance(strict, (bool, np.bool_)):
        raise InputError(f"strict must be a bool; got {strict!r}", argument="strict")
    return _pade_order_arg(order), _open_unit("tol", tol), bool(strict)


_MIN_DROP = 1e-12  # MRC.bandwidth's smallest tol: the singular values carry ~1e-16 rounding


def _open_unit(name: str, value) -> float:
    x = as_positive_scalar(name, value)
    if x >= 1.0:
        raise InputError(f"{name} must lie in (0, 1); got {x}", argument=name)
    return x


def _choice(name: str, value, options: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in options:
        raise InputError(f"{name} must be one of {options}; got {value!r}", argument=name)
    return value


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name} must be a positive integer; got {value!r}", argument=name)
    return int(value)

"""The modified repetitive controller (MRC): specification.

``Xm(s) = E(s) / (1 - Mrc(s) e^{-sP})`` with the low-pass
``Mrc(s) = wm (sI + wm)^{-1}``, eqs. (3)-(4) of the paper. A realisation that
needs no derivative of ``e``: ``xm = e + v``, ``dv/dt = -wm v + wm xm(t - P)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import as_matrix, as_positive_scalar, frozen_array
from .errors import DimensionError, InputError

__all__ = ["MRC"]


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
    """

    period: float
    cutoff: float | np.ndarray
    channels: int | None = None

    def __post_init__(self):
        period = as_positive_scalar("period", self.period)
        raw = np.asarray(self.cutoff, dtype=float) if _is_numeric(self.cutoff) else None
        if raw is None:
            raise InputError(
                f"cutoff must be a positive number, a vector or a square matrix; "
                f"got {type(self.cutoff).__name__}",
                argument="cutoff",
            )
        if raw.ndim == 0:
            k = 1 if self.channels is None else _positive_int("channels", self.channels)
            wm = np.eye(k) * as_positive_scalar("cutoff", raw)
        elif raw.ndim == 1:
            if raw.size == 0 or not np.all(np.isfinite(raw)) or np.any(raw <= 0):
                raise InputError(
                    f"cutoff entries must be positive and finite; got {raw}",
                    argument="cutoff",
                )
            wm = np.diag(raw)
        else:
            wm = np.array(as_matrix("cutoff", raw, square=True))
            eig = np.linalg.eigvals(wm)
            if np.any(eig.real <= 0):
                raise InputError(
                    "a cutoff matrix wm must have eigenvalues with positive real parts "
                    f"(so that Mrc(s) = wm (sI + wm)^-1 is a stable low-pass); got {eig}",
                    argument="cutoff",
                )
        if self.channels is not None and _positive_int("channels", self.channels) != wm.shape[0]:
            raise DimensionError(
                f"channels={self.channels} does not match the cutoff of size {wm.shape[0]}",
                argument="channels",
            )
        object.__setattr__(self, "period", period)
        object.__setattr__(self, "cutoff", frozen_array(wm))
        object.__setattr__(self, "channels", wm.shape[0])

    @property
    def wm(self) -> np.ndarray:
        """The cutoff matrix ``wm`` (k x k)."""
        return self.cutoff

    @property
    def is_diagonal(self) -> bool:
        """Whether ``wm`` is diagonal (channels decoupled)."""
        return bool(np.all(self.wm == np.diag(np.diag(self.wm))))

    @property
    def fundamental(self) -> float:
        """Fundamental angular frequency ``w0 = 2 pi / P`` (rad/s)."""
        return 2.0 * np.pi / self.period

    def harmonics(self, count: int) -> np.ndarray:
        """Angular frequencies ``k w0`` of the first ``count`` harmonics, k = 1..count."""
        return self.fundamental * np.arange(1, _positive_int("count", count) + 1)

    def with_cutoff_scale(self, scale: float) -> MRC:
        """A copy with ``wm`` multiplied by a positive ``scale`` (for cutoff sweeps)."""
        return MRC(self.period, self.wm * as_positive_scalar("scale", scale))


def _is_numeric(value) -> bool:
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


def _positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name} must be a positive integer; got {value!r}", argument=name)
    return int(value)

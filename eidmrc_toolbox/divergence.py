"""Divergence detection for every simulation path.

A diverging loop must end in a :class:`~eidmrc_toolbox.errors.ConvergenceError`
naming the time and the path, never in huge, inf or NaN statistics. A state
beyond :data:`DIVERGENCE_BOUND` counts as diverged: no physical loop reaches
it, and its squares (``1e200``) still add up to finite window statistics,
whereas ``6e207`` squared is already ``inf``. A user's nonlinearity that
returns NaN or inf is named as the cause instead of the loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import ConvergenceError

__all__ = [
    "DIVERGENCE_BOUND",
    "CheckedNonlinearity",
    "check_block",
    "checked_nonlinearity",
    "diverged",
]

#: Largest state magnitude a simulation accepts.
DIVERGENCE_BOUND = 1e100


def check_block(Z: np.ndarray, n0: int, dt: float, first_path: int = 0) -> None:
    """Raise :class:`ConvergenceError` if the last state of a block is out of bounds.

    Parameters
    ----------
    Z : numpy.ndarray
        States of a block, shape (b+1, N, paths), at global steps ``n0 .. n0+b``.
    n0 : int
        Global step of ``Z[0]``.
    dt : float
        Step (s).
    first_path : int
        Global index of the chunk's first path.

    Raises
    ------
    ConvergenceError
        Some state of the last step is NaN, inf or beyond :data:`DIVERGENCE_BOUND`
        (checking the last step is enough: growth and NaN persist).
    """
    if not (np.abs(Z[-1]) <= DIVERGENCE_BOUND).all():  # NaN compares False
        raise diverged(Z, n0, dt, first_path)


def diverged(Z: np.ndarray, n0: int, dt: float, first_path: int = 0) -> ConvergenceError:
    """The error for the first out-of-bounds step and path of the block ``Z``.

    Parameters
    ----------
    Z : numpy.ndarray
        States, shape (b+1, N, paths); some entry is out of bounds.
    n0 : int
        Global step of ``Z[0]``.
    dt : float
        Step (s).
    first_path : int
        Global index of the chunk's first path.

    Returns
    -------
    ConvergenceError
    """
    bad = ~(np.abs(Z) <= DIVERGENCE_BOUND)  # (b+1, N, paths)
    s = int(np.argmax(bad.any(axis=(1, 2))))
    path = int(np.argmax(bad[s].any(axis=0)))
    what = "NaN or inf" if not np.isfinite(Z[s][:, path]).all() else f"beyond {DIVERGENCE_BOUND:g}"
    return ConvergenceError(
        f"the simulated loop diverged: the state of path {first_path + path} is {what} at "
        f"t = {(n0 + s) * dt:.6g} s. The loop is unstable (check "
        "delay_spectrum(closed_loop(...)) for the gains) or dt is too large for the method "
        "or an explicit nonlinearity."
    )


@dataclass(frozen=True)
class CheckedNonlinearity:
    """A user's ``Hf(t, x)`` whose values are checked: NaN or inf is named as its fault.

    Parameters
    ----------
    func : callable
        ``Hf(t, x) -> array``; ``x`` is a batch of shape (paths, n).
    """

    func: Callable

    def __call__(self, t, x):
        """Evaluate ``func(t, x)``; raise :class:`ConvergenceError` on non-finite values."""
        h = self.func(t, x)
        arr = np.asarray(h)
        if arr.dtype.kind not in "fc" or np.isfinite(arr).all():
            return h  # shape and type errors are reported by the integrator
        where = ""
        if arr.ndim >= 1 and np.ndim(x) == 2 and arr.shape[0] == np.shape(x)[0]:
            row = int(np.argmax(~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1)))
            where = f" for the state x = {np.asarray(x)[row].tolist()} (row {row} of the batch)"
        raise ConvergenceError(
            f"the plant nonlinearity returned NaN or inf at t = {float(t):.6g} s{where}; "
            "the loop's state was finite there: the nonlinearity is at fault, not the loop"
        )


def checked_nonlinearity(func: Callable | None) -> CheckedNonlinearity | None:
    """``func`` wrapped in a :class:`CheckedNonlinearity`; ``None`` stays ``None``.

    Parameters
    ----------
    func : callable or None
        A plant's ``Hf(t, x)``.

    Returns
    -------
    CheckedNonlinearity or None
    """
    return None if func is None else CheckedNonlinearity(func)

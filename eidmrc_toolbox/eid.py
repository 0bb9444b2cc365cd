"""The EID low-pass filter ``Fe(s)``, eq. (10): specification.

``dxe = [Ae xe + Be w_hat] dt``, ``ye = Ce xe``; ``w_hat`` is the
equivalent-input-disturbance estimate (9), ``ye`` is subtracted from the
control (11).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import as_matrix, as_vector, frozen_array
from .errors import InputError

__all__ = ["EIDFilter"]


@dataclass(frozen=True, eq=False)
class EIDFilter:
    """The EID filter ``Fe(s) = Ce (sI - Ae)^{-1} Be``.

    Parameters
    ----------
    Ae : array_like, shape (ne, ne)
        Filter state matrix; must be Hurwitz.
    Be : array_like, shape (ne, m)
        Filter input matrix (``w_hat`` has the plant's input dimension m).
    Ce : array_like, shape (m, ne)
        Filter output matrix.

    Raises
    ------
    InputError
        Non-finite entries or an ``Ae`` that is not Hurwitz.
    DimensionError
        Non-conformable shapes.

    Examples
    --------
    The paper's filter, ``Fe(s) = diag(100/(s+101), 50/(s+51))``:

    >>> f = EIDFilter(Ae=np.diag([-101.0, -51.0]), Be=np.diag([100.0, 50.0]), Ce=np.eye(2))
    >>> np.round(np.diag(f.dc_gain), 4)
    array([0.9901, 0.9804])
    """

    Ae: np.ndarray
    Be: np.ndarray
    Ce: np.ndarray

    def __post_init__(self):
        Ae = as_matrix("Ae", self.Ae, square=True)
        ne = Ae.shape[0]
        Be = as_matrix("Be", self.Be, shape=(ne, None))
        Ce = as_matrix("Ce", self.Ce, shape=(Be.shape[1], ne))
        eig = np.linalg.eigvals(Ae)
        if np.any(eig.real >= 0):
            raise InputError(
                f"Ae must be Hurwitz (all eigenvalues with negative real part) for a "
                f"stable EID filter; got eigenvalues {eig}",
                argument="Ae",
            )
        for key, val in (("Ae", Ae), ("Be", Be), ("Ce", Ce)):
            object.__setattr__(self, key, val)

    @classmethod
    def first_order(cls, cutoff, gain=1.0) -> EIDFilter:
        """A first-order low-pass per channel: ``Fe_i(s) = gain_i wc_i / (s + wc_i)``.

        Parameters
        ----------
        cutoff : float or array_like (m,)
            Cutoff frequencies ``wc_i`` (rad/s), positive.
        gain : float or array_like (m,)
            DC gains; default 1.

        Returns
        -------
        EIDFilter
            With ``Ae = -diag(wc)``, ``Be = diag(gain * wc)``, ``Ce = I``.
        """
        wc = as_vector("cutoff", cutoff)
        if np.any(wc <= 0):
            raise InputError(f"cutoff entries must be positive; got {wc}", argument="cutoff")
        g = np.broadcast_to(as_vector("gain", gain), wc.shape) if np.ndim(gain) == 0 else (
            as_vector("gain", gain, size=wc.size)
        )
        return cls(Ae=-np.diag(wc), Be=np.diag(g * wc), Ce=np.eye(wc.size))

    @property
    def order(self) -> int:
        """Number of filter states ``ne``."""
        return self.Ae.shape[0]

    @property
    def m(self) -> int:
        """Number of channels (the plant's input dimension)."""
        return self.Be.shape[1]

    @property
    def dc_gain(self) -> np.ndarray:
        """``Fe(0) = -Ce Ae^{-1} Be`` (m x m)."""
        return frozen_array(-self.Ce @ np.linalg.solve(self.Ae, self.Be))

    @property
    def effective_A(self) -> np.ndarray:
        """``Ae + Be Ce``: the filter's state matrix inside the EID loop.

        Substituting (9) and (11), ``w_hat`` contains ``ye`` itself, so the
        filter state obeys ``dxe = [(Ae + Be Ce) xe + Be B1+ L C (x - xo)] dt``.
        """
        return frozen_array(self.Ae + self.Be @ self.Ce)

"""Controller gains and the design parameters of Theorem 3.1."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import as_matrix, as_positive_scalar
from .errors import DimensionError

__all__ = ["DesignParameters", "Gains"]


@dataclass(frozen=True, eq=False)
class Gains:
    """Gains of the EID-based MRC loop.

    Parameters
    ----------
    Ko : array_like, shape (m, n)
        Feedback gain on the observer state, ``ue = Km xm + Ko xo`` (8).
    Km : array_like, shape (m, k)
        Feedback gain on the MRC state (k = n for state tracking, q for output
        tracking).
    L : array_like, shape (n, q)
        Observer gain (7).
    """

    Ko: np.ndarray
    Km: np.ndarray
    L: np.ndarray

    def __post_init__(self):
        Ko = as_matrix("Ko", self.Ko)
        Km = as_matrix("Km", self.Km)
        L = as_matrix("L", self.L)
        m, n = Ko.shape
        # Ko fixes m and n, but a mismatch may be Ko's fault: name both shapes.
        if Km.shape[0] != m:
            raise DimensionError(
                f"Ko (m x n) and Km (m x k) must have the same number of rows m; got Ko of "
                f"shape {Ko.shape} and Km of shape {Km.shape}",
                argument="Km",
            )
        if L.shape[0] != n:
            raise DimensionError(
                f"L (n x q) must have as many rows as Ko (m x n) has columns; got Ko of "
                f"shape {Ko.shape} and L of shape {L.shape}",
                argument="L",
            )
        for key, val in (("Ko", Ko), ("Km", Km), ("L", L)):
            object.__setattr__(self, key, val)

    def check_dimensions(self, n: int, m: int, q: int, k: int) -> None:
        """Raise :class:`DimensionError` unless the gains fit a loop of these sizes."""
        want = {"Ko": (m, n), "Km": (m, k), "L": (n, q)}
        for key, shape in want.items():
            got = getattr(self, key).shape
            if got != shape:
                raise DimensionError(
                    f"gains.{key} must have shape {shape} for this loop; got {got}",
                    argument=key,
                )

    def as_dict(self) -> dict[str, list[list[float]]]:
        """Nested lists, for JSON."""
        return {k: getattr(self, k).tolist() for k in ("Ko", "Km", "L")}


@dataclass(frozen=True)
class DesignParameters:
    """The positive scalars of Theorem 3.1.

    Parameters
    ----------
    sigma, rho, gamma : float
        Weights of the Lyapunov matrix ``X~ = diag(sigma X1, rho X2, X3, gamma X4)``.
    eps : float
        Bound ``Q <= eps P`` of (15) (used by the paper's formulation).
    beta : float
        Tolerance of the relaxed equality ``C X~2 ≈ X2 C`` of (16).
    """

    sigma: float = 1.0
    rho: float = 1.0
    gamma: float = 1.0
    eps: float = 1e-4
    beta: float = 1e-3

    def __post_init__(self):
        for key in ("sigma", "rho", "gamma", "eps", "beta"):
            object.__setattr__(self, key, as_positive_scalar(key, getattr(self, key)))

    def as_kwargs(self) -> dict[str, float]:
        """Keyword arguments for :func:`design_eid_mrc`."""
        return {k: getattr(self, k) for k in ("sigma", "rho", "gamma", "eps", "beta")}

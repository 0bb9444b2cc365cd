"""The stochastic-disturbance-observer (SDO) baseline of the paper's comparison.

Only the parameter specification lives here for now; the controller and its
simulation build on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validation import as_matrix, as_positive_scalar

__all__ = ["SDOParameters"]


@dataclass(frozen=True, eq=False)
class SDOParameters:
    """Parameters of the SDO-based controller (ref. [13] of the paper).

    The disturbance is modelled by an exogenous system ``d = V xi``,
    ``dxi = G xi dt + H2 xi dw`` (noise optional), estimated by an observer
    with gain ``L`` and rejected beside a state feedback ``K``.

    Parameters
    ----------
    K : array_like (m, n)
        State-feedback gain.
    L : array_like (r, n)
        Disturbance-observer gain.
    G, H2 : array_like (r, r)
        Disturbance model drift and diffusion.
    V : array_like (p, r)
        Disturbance output map ``d = V xi``.
    H1 : array_like
        The paper's ``H1`` (a weighting of ref. [13]'s performance output).
    gamma, lam : float
        The scalars ``gamma`` and ``lambda`` of ref. [13]'s LMI.
    """

    K: np.ndarray
    L: np.ndarray
    G: np.ndarray
    H2: np.ndarray
    V: np.ndarray
    H1: np.ndarray
    gamma: float = 10.0
    lam: float = 1.0

    def __post_init__(self):
        for key in ("K", "L", "G", "H2", "V", "H1"):
            object.__setattr__(self, key, as_matrix(key, getattr(self, key)))
        object.__setattr__(self, "gamma", as_positive_scalar("gamma", self.gamma))
        object.__setattr__(self, "lam", as_positive_scalar("lam", self.lam))

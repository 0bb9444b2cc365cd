"""The LMIs of the design rebuilt in numpy from a closed loop (no solver).

Built from the closed-loop matrices of :func:`~eidmrc_toolbox.closed_loop.closed_loop`
alone, so they check gains and a certificate independently of how they were
obtained. Used by :mod:`.verification` and (for its blocks) :mod:`.mean_square`.
"""

from __future__ import annotations

import numpy as np

from ..closed_loop import ClosedLoop
from ..errors import InputError
from .options import FORMULATIONS

__all__ = [
    "decoupled_residual",
    "lmi_matrix",
    "mean_square_blocks",
    "mean_square_matrix",
    "reduced_indices",
]


def lmi_matrix(
    cl: ClosedLoop,
    X_tilde: np.ndarray,
    Y_tilde: np.ndarray,
    *,
    formulation: str = "exact",
    decay_rate: float = 0.0,
) -> np.ndarray:
    """The full LMI (E) (``exact``, 4N square) or the paper's (17) (``paper``, 3N) in numpy.

    Built from the closed-loop matrices alone, so it checks gains and a
    certificate independently of how they were obtained.

    Parameters
    ----------
    cl : ClosedLoop
    X_tilde, Y_tilde : ndarray (N, N)
        ``Pb^{-1}`` and ``Qb^{-1}``.
    formulation : {"exact", "paper"}
    decay_rate : float
        Uses ``Ahat + alpha I`` and ``e^{alpha P} Bhat``.

    Examples
    --------
    >>> import numpy as np
    >>> from eidmrc_toolbox import closed_loop
    >>> from eidmrc_toolbox.examples import f18
    >>> ex = f18()
    >>> cl = closed_loop(ex.plant, ex.mrc, ex.eid, ex.paper_gains)
    >>> lmi_matrix(cl, np.eye(8), np.eye(8)).shape
    (32, 32)
    """
    if formulation not in FORMULATIONS:
        raise InputError(
            f"formulation must be one of {FORMULATIONS}; got {formulation!r}",
            argument="formulation",
        )
    A = cl.A + decay_rate * np.eye(cl.order)
    Bd = np.exp(decay_rate * cl.delay) * cl.Ad
    X, Y, Z = X_tilde, Y_tilde, np.zeros_like(cl.A)
    rows = [[A @ X + X @ A.T, Bd @ Y, X @ cl.As.T], [None, -Y, Z], [None, None, -X]]
    if formulation == "exact":
        rows = [[*r, c] for r, c in zip(rows, [X, Z, Z], strict=True)]
        rows.append([None, None, None, -Y])
    size = len(rows)
    for i in range(size):
        for j in range(i):
            rows[i][j] = rows[j][i].T
    M = np.block(rows)
    return 0.5 * (M + M.T)


def reduced_indices(cl: ClosedLoop, formulation: str = "exact") -> np.ndarray:
    """Rows of :func:`lmi_matrix` that the lossless reductions keep (module docstring).

    All of ``psi``; the delayed ``xm``; the noise rows of ``xd`` and ``xm``;
    (exact) the Q row of ``xm``. The other rows are decoupled or, for the Q
    rows of ``xo, xd, xe``, handled by :func:`~eidmrc_toolbox.design.certificate.complete_y_tilde`.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop; its ``partition`` locates ``xd`` and ``xm``.
    formulation : {"exact", "paper"}
        ``"exact"`` also keeps the Q row of ``xm`` (4N-row LMI); any other
        value is treated as the paper's 3N-row LMI.

    Returns
    -------
    numpy.ndarray
        Integer row (and column) indices into :func:`lmi_matrix`, in order.
    """
    N, part = cl.order, cl.partition
    xm = np.arange(part["xm"].start, part["xm"].stop)
    xd = np.arange(part["xd"].start, part["xd"].stop)
    keep = [np.arange(N), N + xm, 2 * N + xd, 2 * N + xm]
    if formulation == "exact":
        keep.append(3 * N + xm)
    return np.concatenate(keep)


def decoupled_residual(cl: ClosedLoop, formulation: str = "exact") -> float:
    """Largest coupling between dropped rows of the delayed and noise blocks and the rest.

    Zero by the structure of ``Bhat`` and ``AShat``; a positive value means the
    reduction does not apply to this closed loop.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop.
    formulation : {"exact", "paper"}
        Both keep the same delayed and noise rows.

    Returns
    -------
    float
    """
    part = cl.partition
    not_xm = np.r_[0 : part["xm"].start]
    not_noise = np.r_[
        np.arange(part["xo"].start, part["xo"].stop), np.arange(part["xe"].start, part["xe"].stop)
    ]
    return float(
        max(
            np.abs(cl.Ad[:, not_xm]).max(initial=0.0),
            np.abs(cl.Ad[not_xm, :]).max(initial=0.0),
            np.abs(cl.As[not_noise, :]).max(initial=0.0),
        )
    )


def mean_square_blocks(
    cl: ClosedLoop, decay_rate: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(Ahat + alpha I, e^{alpha P} Bhat[:, xm], E)`` of the mean-square LMI.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop.
    decay_rate : float
        ``alpha >= 0``.

    Returns
    -------
    A, Bd, E : numpy.ndarray
        ``E`` (N, k) selects the ``xm`` states.
    """
    N = cl.order
    xm = cl.partition["xm"]
    k = xm.stop - xm.start
    E = np.zeros((N, k))
    E[xm] = np.eye(k)
    A = cl.A + decay_rate * np.eye(N)
    Bd = (np.exp(decay_rate * cl.delay) * cl.Ad)[:, xm]
    return A, Bd, E


def mean_square_matrix(
    cl: ClosedLoop, Pb: np.ndarray, Qm: np.ndarray, *, decay_rate: float = 0.0
) -> np.ndarray:
    """``[[Pb A + A' Pb + E Qm E' + AS' Pb AS, Pb Bd], [*, -Qm]]`` in numpy (see below).

    The matrix of :func:`mean_square_lmi` at given values, for checking a
    certificate without a solver.

    Parameters
    ----------
    cl : ClosedLoop
        The closed loop: ``A = Ahat``, ``AS = AShat`` and
        ``Bd = Bhat[:, xm]`` (``E`` selects the ``xm`` states).
    Pb : numpy.ndarray
        Full symmetric (N, N) Lyapunov matrix.
    Qm : numpy.ndarray
        Symmetric (k, k) ``xm`` part of ``Qb``.
    decay_rate : float
        ``alpha >= 0``: uses ``Ahat + alpha I`` and ``e^{alpha P} Bhat``.

    Returns
    -------
    numpy.ndarray
        The symmetric (N + k, N + k) matrix; the certificate holds when it is
        negative definite.
    """
    A, Bd, E = mean_square_blocks(cl, decay_rate)
    top = Pb @ A + A.T @ Pb + E @ Qm @ E.T + cl.As.T @ Pb @ cl.As
    off = Pb @ Bd
    M = np.block([[top, off], [off.T, -Qm]])
    return 0.5 * (M + M.T)

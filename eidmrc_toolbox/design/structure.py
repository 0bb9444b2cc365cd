"""Structural checks: a design problem that no gains can solve is refused before solving."""

from __future__ import annotations

import numpy as np

from ..eid import EIDFilter
from ..errors import InfeasibleDesignError
from ..mrc import MRC
from ..plant import StochasticPlant
from ..scenario import tracking_matrix

__all__ = ["check_plant_modes", "check_structure"]


def _uncontrollable_modes(A: np.ndarray, B: np.ndarray, threshold: float) -> np.ndarray:
    """Eigenvalues with ``Re >= threshold`` that fail the PBH rank test for ``(A, B)``.

    Each distinct eigenvalue is listed as many times as ``[lambda I - A, B]``
    loses rank (its geometric, not algebraic, multiplicity of uncontrollability):
    a double integrator with one uncontrollable chain lists ``0`` once.
    """
    n = A.shape[0]
    scale = max(1.0, float(np.abs(A).max()))
    distinct: list[complex] = []
    for lam in np.linalg.eigvals(A):
        if all(abs(lam - d) > 1e-6 * scale for d in distinct):
            distinct.append(complex(lam))
    bad = []
    for lam in distinct:
        if lam.real < threshold:
            continue
        M = np.hstack([lam * np.eye(n) - A, B])
        s = np.linalg.svd(M, compute_uv=False)
        bad += [lam] * int(np.sum(s <= 1e-9 * max(1.0, s[0])))
    return np.array(bad)


def check_plant_modes(
    plant: StochasticPlant, *, decay_rate: float = 0.0, observer_decay_rate: float = 0.0
) -> None:
    """Raise :class:`InfeasibleDesignError` unless gains can move the plant's slow modes.

    ``(A, B1)`` must be stabilisable beyond ``-decay_rate`` (no uncontrollable
    mode with ``Re >= -decay_rate``: no ``Ko`` moves it) and ``(C, A)``
    detectable beyond ``-observer_decay_rate`` (no observer gain ``L`` moves
    an unobservable mode). Used by :func:`check_structure` and by the Riccati
    synthesis, whose LQR and filter equations have no stabilising solution otherwise.

    Parameters
    ----------
    plant : StochasticPlant
    decay_rate, observer_decay_rate : float
        The decay rates the state feedback and the observer must reach.

    Raises
    ------
    InfeasibleDesignError
        ``status="structural"``, the modes in the message.
    """
    # detectability of (C, A) is stabilisability of the dual pair (A', C')
    for A, B, pair, modes, gain, needed, rate in (
        (plant.A, plant.B1, "(A, B1)", "uncontrollable", "Ko", "stabilisable", decay_rate),
        (
            plant.A.T,
            plant.C.T,
            "(C, A)",
            "unobservable",
            "observer gain L",
            "detectable",
            observer_decay_rate,
        ),
    ):
        bad = _uncontrollable_modes(A, B, -rate)
        if bad.size:
            raise InfeasibleDesignError(
                f"{pair} has {modes} modes {np.round(bad, 6).tolist()} with real part "
                f">= {-rate + 0.0:.4g}; no {gain} can move them.",
                status="structural",
                hint=f"the plant must be {needed}" + (" (lower decay_rate)" if rate > 0 else ""),
            )


def _kernel_compression(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``V2' A V2``: ``A`` compressed onto ``ker C`` (``V2`` an orthonormal basis of it)."""
    _, sv, Vt = np.linalg.svd(C)
    rank = int(np.sum(sv > 1e-12 * max(1.0, sv[0]))) if sv.size else 0
    V2 = Vt[rank:].T
    return V2.T @ A @ V2


def check_structure(
    plant: StochasticPlant,
    mrc: MRC,
    eid: EIDFilter,
    *,
    tracking: str = "state",
    formulation: str = "exact",
    decay_rate: float = 0.0,
) -> None:
    """Raise :class:`InfeasibleDesignError` (``status="structural"``) for a hopeless problem.

    Parameters
    ----------
    plant : StochasticPlant
        The plant ``(A, B1, C, ...)``.
    mrc : MRC
        The modified repetitive controller. Not inspected by these checks: the
        ``k`` of the rank check is the row count of the tracking matrix
        (``mrc.channels`` in a loop whose dimensions fit).
    eid : EIDFilter
        The EID filter; ``Ae + Be Ce`` must be Hurwitz.
    tracking : {"state", "output"}
        Tracking mode, which selects ``T`` (identity or ``C``).
    formulation : {"exact", "paper"}
        The rank condition on ``T B1`` is checked for ``"exact"`` only.
    decay_rate : float
        ``alpha >= 0``: modes with ``Re >= -alpha`` must be stabilisable,
        detectable, and the EID loop must decay faster than ``e^{-alpha t}``.

    Returns
    -------
    None

    Raises
    ------
    InfeasibleDesignError
        With ``status="structural"`` and a ``hint``, when one of the checks
        below fails.
    InputError
        ``tracking`` is not ``"state"`` or ``"output"``.

    Notes
    -----
    Checks, each necessary for the LMIs to be feasible:

    * ``Ae + Be Ce`` is Hurwitz with all real parts below ``-decay_rate``: its
      block of ``Ahat X~ + X~ Ahat'`` involves no gain.
    * ``(A, B1)`` stabilisable and ``(C, A)`` detectable (modes with
      ``Re >= -decay_rate``): ``A + B1 Ko`` and ``A - L C`` are diagonal blocks.
    * exact formulation: ``V2' A V2`` Hurwitz with real parts below
      ``-decay_rate``, ``V2`` an orthonormal basis of ``ker C``. Under
      ``C X~2 = X2 C`` (``X~2 = V blockdiag(X21, X22) V'``) the observer term
      ``L C X~2`` vanishes on ``ker C``, so the principal block of
      ``Ahat X~ + X~ Ahat'`` on those directions is
      ``rho (V2' A V2 X22 + X22 V2' A' V2)`` (plus ``2 alpha`` and the positive
      ``X~ Q X~`` terms), which no gain, cutoff or EID leak touches. An
      integrator in an unmeasured direction (a double integrator measured in
      position, vehicle steering) fails it.
    * exact formulation: ``rank(T B1) = k`` (``rank(B1) = n`` for state
      tracking, ``rank(C B1) = q`` for output tracking); see the proof in
      :mod:`eidmrc_toolbox.design.problem`.

    Modes are listed by geometric multiplicity (once per missing rank of the
    PBH matrix).

    Examples
    --------
    A single input cannot serve two MRC channels in state tracking:

    >>> from eidmrc_toolbox import MRC, EIDFilter, StochasticPlant
    >>> plant = StochasticPlant(A=[[0.0, 1.0], [-1.0, -1.0]], B1=[[0.0], [1.0]],
    ...                         C=[[1.0, 0.0]])
    >>> eid = EIDFilter.first_order(20.0)
    >>> try:
    ...     check_structure(plant, MRC(1.0, 5.0, channels=2), eid)
    ... except InfeasibleDesignError as err:
    ...     print(err.status)
    structural
    """
    T = tracking_matrix(plant, tracking)
    Aeff = eid.Ae + eid.Be @ eid.Ce
    worst = float(np.linalg.eigvals(Aeff).real.max())
    if worst >= -decay_rate:
        raise InfeasibleDesignError(
            f"the EID loop matrix Ae + Be Ce has an eigenvalue with real part {worst:.4g}; "
            f"the LMI needs all below -decay_rate = {-decay_rate + 0.0:.4g} "
            "(that block has no gain).",
            status="structural",
            hint="use a filter that decays inside the EID loop (e.g. "
            "EIDFilter.first_order(cutoff, leak=1.0): Ae + Be Ce = -leak I, so leak must "
            "exceed decay_rate) or lower decay_rate",
        )
    check_plant_modes(plant, decay_rate=decay_rate, observer_decay_rate=decay_rate)
    if formulation == "exact" and plant.q < plant.n:
        eig = np.linalg.eigvals(_kernel_compression(plant.A, plant.C))
        worst = float(eig.real.max())
        if worst >= -decay_rate:
            stable_anyway = worst < 0
            raise InfeasibleDesignError(
                f"A compressed onto ker C (V2' A V2, the state directions C does not measure) "
                f"has eigenvalues {np.round(eig, 6).tolist()}, real part up to {worst:.4g}; "
                f"under C X~2 = X2 C the LMI block on ker C is rho (V2' A V2 X22 + X22 "
                f"V2' A' V2) and needs them below -decay_rate = {-decay_rate + 0.0:.4g}. It "
                "depends on A and C only: no gain, MRC cutoff or EID leak changes it.",
                status="structural",
                hint=(
                    f"lower decay_rate below {-worst:.4g}"
                    if stable_anyway
                    else "measure the unmeasured integrating direction (add an output so that "
                    "A compressed onto ker C is Hurwitz), or use a synthesis that does not "
                    "need the certificate's C X~2 = X2 C structure; lowering the MRC cutoff "
                    "or changing the EID filter cannot help"
                ),
            )
    if formulation == "exact":
        TB = T @ plant.B1
        rank = int(np.linalg.matrix_rank(TB))
        if rank < T.shape[0]:
            what = "B1" if tracking == "state" else "C B1"
            raise InfeasibleDesignError(
                f"{what} has rank {rank} < {T.shape[0]} (the number of MRC channels): some "
                f"v != 0 has v' {what} = 0, and then the block of the exact LMI on xm, its "
                "delayed copy and its Q row cannot be negative definite (proof in "
                "eidmrc_toolbox.design.problem): the delay-independent functional (19) "
                "cannot certify this loop.",
                status="structural",
                hint="state tracking needs rank(B1) = n and output tracking rank(C B1) = q "
                "(relative degree one); track fewer channels (tracking='output' with a "
                "suitable C) or add inputs",
            )

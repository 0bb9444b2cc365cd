"""The certificate ``(X~, Y~)`` of Theorem 3.1 as plain arrays, its completion and JSON.

A :class:`Certificate` is what the solver hands to the verification: numbers
only, no cvxpy object, so a saved certificate can be checked anywhere
(:func:`~eidmrc_toolbox.design.verification.verify`).

Completion of ``Y~`` (reduction 2 of :mod:`eidmrc_toolbox.design.problem`)
--------------------------------------------------------------------------
Only ``Y4`` (the ``xm`` block) is a decision variable. ``Y1, Y2, Y3`` appear in
(E) only through ``diag(X~i Yi^{-1} X~i)``; if the reduced LMI is
``<= -delta I`` then ``Yi = (2 / delta) X~i^2`` makes that term
``(delta / 2) I`` and (E) holds. The delta is fixed and documented, never a
by-product of a check: ``delta = margin / 2``, the threshold at which the
verification accepts the reduced LMI (the solver imposes ``<= -margin I``; half
the margin may be lost to solver tolerance). A certificate the verification
accepts is therefore complete with this ``Y~``, and the certificate is the
same whether or not verification ran.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import as_positive_scalar
from ..errors import InputError

__all__ = [
    "CERTIFICATE_FORMAT",
    "AnalysisCertificate",
    "Certificate",
    "certificate_scalars",
    "complete_y_tilde",
    "completion_delta",
]

CERTIFICATE_FORMAT = "eidmrc-certificate/1"


def completion_delta(margin: float) -> float:
    """The fixed ``delta`` of the completion of ``Y~``: ``margin / 2`` (module notes).

    Parameters
    ----------
    margin : float
        The margin the strict LMIs were imposed with.

    Returns
    -------
    float
    """
    return 0.5 * float(margin)


def complete_y_tilde(
    X_tilde: np.ndarray, Y4: np.ndarray, delta: float, *, formulation: str = "exact"
) -> np.ndarray:
    """``Y~ = diag(Y1, Y2, Y3, Y4)`` from ``X~`` and the solver's ``Y4``.

    Parameters
    ----------
    X_tilde : numpy.ndarray
        ``X~`` (N, N); ``xm`` is its trailing block of the size of ``Y4``.
    Y4 : numpy.ndarray
        The ``xm`` block of ``Y~`` (k, k).
    delta : float
        Positive margin of the reduced LMI (``<= -delta I``).
    formulation : {"exact", "paper"}
        ``exact``: ``Yi = (2 / delta) X~i^2`` on the leading block (module
        notes). ``paper``: there ``Y1..Y3`` are decoupled and free; they are set
        to the leading block of ``X~``.

    Returns
    -------
    numpy.ndarray
        The symmetric (N, N) ``Y~``.
    """
    X = np.asarray(X_tilde, dtype=float)
    Y4 = np.asarray(Y4, dtype=float)
    lead = X.shape[0] - Y4.shape[0]
    Xo = X[:lead, :lead]
    Y = np.zeros_like(X)
    Y[:lead, :lead] = (2.0 / delta) * (Xo @ Xo) if formulation == "exact" else Xo
    Y[lead:, lead:] = Y4
    return 0.5 * (Y + Y.T)


def _array(name: str, value: Any) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        arr = np.full((), np.nan)
    if arr.ndim != 2 or not np.all(np.isfinite(arr)):
        raise InputError(f"certificate {name} must be a finite 2-D array of numbers", argument=name)
    return arr


def certificate_scalars(margin: Any, decay_rate: Any) -> tuple[float, float]:
    """A certificate's ``margin`` (finite, positive) and ``decay_rate`` (finite, >= 0).

    Parameters
    ----------
    margin, decay_rate : float
        As stored in a :class:`Certificate`.

    Returns
    -------
    (float, float)

    Raises
    ------
    InputError
        Not real numbers (strings and bools are refused), not finite, or out of range.
    """
    return (
        as_positive_scalar("margin", margin),
        as_positive_scalar("decay_rate", decay_rate, allow_zero=True),
    )


@dataclass(frozen=True, eq=False)
class Certificate:
    """The solver's certificate, as plain arrays.

    Parameters
    ----------
    X_tilde : numpy.ndarray
        ``X~ = Pb^{-1}`` (N, N), block diagonal.
    Y_tilde : numpy.ndarray
        ``Y~ = Qb^{-1}`` (N, N), completed by :func:`complete_y_tilde` with
        ``delta = completion_delta(margin)``.
    formulation : {"exact", "paper"}
        The LMI the certificate is for.
    margin : float
        The margin the strict LMIs were imposed with.
    decay_rate : float
        The decay rate ``alpha`` the LMI was written for.
    blocks : dict of str -> numpy.ndarray
        The decision variables (``X1``, ``Xt2`` = ``X~2``, ``X2``, ``X3``,
        ``X4``, ``Y4``, ``W1``, ``W2``, ``W3``, ``G4`` when there is noise, ...).
    solver_lyapunov : numpy.ndarray or None
        The solver's own value of ``Ahat X~ + X~ Ahat' + 2 alpha X~`` (for the
        derivation residual of the verification), when known.
    output_matrix : numpy.ndarray or None
        The plant's ``C``, to which the structure ``C X~2 = X2 C`` refers.
    """

    X_tilde: np.ndarray
    Y_tilde: np.ndarray
    formulation: str = "exact"
    margin: float = 1e-6
    decay_rate: float = 0.0
    blocks: dict[str, np.ndarray] = field(default_factory=dict)
    solver_lyapunov: np.ndarray | None = None
    output_matrix: np.ndarray | None = None

    @property
    def delta(self) -> float:
        """The completion's ``delta`` (``margin / 2``)."""
        return completion_delta(self.margin)

    @property
    def P_bar(self) -> np.ndarray:
        """``Pb = X~^{-1}`` of the functional (19)."""
        return np.linalg.inv(self.X_tilde)

    @property
    def Q_bar(self) -> np.ndarray:
        """``Qb = Y~^{-1}`` of the functional (19)."""
        return np.linalg.inv(self.Y_tilde)

    @property
    def Y4(self) -> np.ndarray:
        """The ``xm`` block of ``Y~``."""
        return self.blocks["Y4"]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping (arrays as nested lists).

        Returns
        -------
        dict
        """
        out: dict[str, Any] = {
            "format": CERTIFICATE_FORMAT,
            "formulation": self.formulation,
            "margin": self.margin,
            "decay_rate": self.decay_rate,
            "X_tilde": self.X_tilde.tolist(),
            "Y_tilde": self.Y_tilde.tolist(),
            "blocks": {k: np.asarray(v).tolist() for k, v in self.blocks.items()},
        }
        for key in ("solver_lyapunov", "output_matrix"):
            value = getattr(self, key)
            out[key] = None if value is None else np.asarray(value).tolist()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Certificate:
        """A certificate from :meth:`to_dict`'s mapping.

        Parameters
        ----------
        data : mapping
            As written by :meth:`to_dict`.

        Returns
        -------
        Certificate

        Raises
        ------
        InputError
            Not a certificate mapping, malformed or non-finite arrays, an unknown
            formulation, a ``margin`` that is not a positive finite number or a
            ``decay_rate`` that is not a non-negative one.
        """
        if not isinstance(data, Mapping) or data.get("format") != CERTIFICATE_FORMAT:
            raise InputError(
                f"not a certificate (expected 'format': {CERTIFICATE_FORMAT!r})",
                argument="certificate",
            )
        blocks_in = data.get("blocks", {})
        if not isinstance(blocks_in, Mapping):
            raise InputError("certificate blocks must be a mapping", argument="blocks")
        blocks = {str(k): _array(f"block {k}", v) for k, v in blocks_in.items()}
        if "Y4" not in blocks:
            raise InputError("certificate blocks must contain Y4", argument="blocks")
        optional = {
            key: None if data.get(key) is None else _array(key, data[key])
            for key in ("solver_lyapunov", "output_matrix")
        }
        formulation = data.get("formulation", "exact")
        if formulation not in ("exact", "paper"):
            raise InputError(
                f"certificate formulation must be 'exact' or 'paper'; got {formulation!r}",
                argument="formulation",
            )
        margin, decay_rate = certificate_scalars(
            data.get("margin", 1e-6), data.get("decay_rate", 0.0)
        )
        return cls(
            X_tilde=_array("X_tilde", data.get("X_tilde")),
            Y_tilde=_array("Y_tilde", data.get("Y_tilde")),
            formulation=formulation,
            margin=margin,
            decay_rate=decay_rate,
            blocks=blocks,
            **optional,
        )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the certificate as JSON.

        Parameters
        ----------
        path : str or path-like
            The file to write.
        """
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(self.to_dict(), fh, allow_nan=False)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Certificate:
        """Read a certificate written by :meth:`save`.

        Parameters
        ----------
        path : str or path-like
            The JSON file.

        Returns
        -------
        Certificate
        """
        with open(path, encoding="utf-8") as fh:
            return cls.from_dict(json.load(fh))


@dataclass(frozen=True, eq=False)
class AnalysisCertificate:
    """A mean-square certificate of (19) with full ``Pb``, ``Qb`` for fixed gains.

    What :func:`~eidmrc_toolbox.design.mean_square.mean_square_analysis` finds
    and :func:`~eidmrc_toolbox.design.verification.verify` checks in numpy.

    Parameters
    ----------
    status : str
        The solver's status (``"optimal"`` when it found one).
    P_bar : numpy.ndarray or None
        Symmetric (N, N) ``Pb``; ``None`` when the solver found none.
    Q_m : numpy.ndarray or None
        Symmetric (k, k) ``xm`` part of ``Qb``.
    """

    status: str
    P_bar: np.ndarray | None = None
    Q_m: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (matrices as nested lists, ``None`` kept).

        Returns
        -------
        dict
        """
        return {
            "kind": "analysis",
            "status": self.status,
            "P_bar": None if self.P_bar is None else np.asarray(self.P_bar).tolist(),
            "Q_m": None if self.Q_m is None else np.asarray(self.Q_m).tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AnalysisCertificate:
        """Inverse of :meth:`to_dict`.

        Parameters
        ----------
        data : mapping
            As written by :meth:`to_dict`.

        Returns
        -------
        AnalysisCertificate

        Raises
        ------
        InputError
            Not an analysis certificate, or malformed arrays.
        """
        if not isinstance(data, Mapping) or data.get("kind") != "analysis":
            raise InputError("not an analysis certificate", argument="data")
        P, Q = data.get("P_bar"), data.get("Q_m")
        status = data.get("status", "")
        if not isinstance(status, str):
            raise InputError(
                f"analysis certificate status must be a string; got {status!r}",
                argument="status",
            )
        return cls(
            status=status,
            P_bar=None if P is None else _array("P_bar", P),
            Q_m=None if Q is None else _array("Q_m", Q),
        )

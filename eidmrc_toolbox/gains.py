"""Controller gains and the design parameters of Theorem 3.1."""

from __future__ import annotations

import html
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._validation import as_matrix, as_positive_scalar
from .errors import DimensionError, InputError

_KEYS = ("Ko", "Km", "L")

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
        return {k: getattr(self, k).tolist() for k in _KEYS}

    def to_json(self, path: str | os.PathLike | None = None) -> str:
        """The gains as JSON, ``{"gains": {"Ko": ..., "Km": ..., "L": ...}}`` (the CLI's layout).

        Floats are written with full precision (``repr``), so :meth:`from_json`
        gives back the same matrices bit for bit.

        Parameters
        ----------
        path : str or path-like, optional
            Also write the text to this file.

        Returns
        -------
        str
        """
        text = json.dumps({"gains": self.as_dict()}, indent=2) + "\n"
        if path is not None:
            Path(path).write_text(text, encoding="utf-8")
        return text

    @classmethod
    def from_json(cls, source: str | os.PathLike | Mapping[str, Any]) -> Gains:
        """Gains from JSON: what :meth:`to_json` and ``eidmrc design --out FILE`` write.

        Parameters
        ----------
        source : path-like, str or mapping
            A file (a ``pathlib.Path``, or a string naming an existing file), JSON
            text, or the parsed mapping. The gains are read from its ``"gains"``
            entry when present (the CLI also stores the design summary beside
            them), else from the top level.

        Returns
        -------
        Gains

        Raises
        ------
        InputError
            Unreadable file or text, or no ``Ko``, ``Km``, ``L`` (``argument="source"``).

        Examples
        --------
        >>> g = Gains(Ko=[[1.0, 2.0]], Km=[[3.0]], L=[[0.5], [0.25]])
        >>> Gains.from_json(g.to_json()).Km
        array([[3.]])
        """
        data = _json_source(source)
        if isinstance(data, Mapping) and isinstance(data.get("gains"), Mapping):
            data = data["gains"]
        if not isinstance(data, Mapping) or any(k not in data for k in _KEYS):
            raise InputError(
                "source must hold the gains Ko, Km and L (at the top level or under "
                f'"gains"); got keys {sorted(data) if isinstance(data, Mapping) else data!r}',
                argument="source",
            )
        return cls(**{k: data[k] for k in _KEYS})

    def __repr__(self) -> str:
        norms = ", ".join(
            f"{k}{getattr(self, k).shape} ||.||={np.linalg.norm(getattr(self, k), 2):.4g}"
            for k in _KEYS
        )
        return f"Gains({norms})"

    def _repr_html_(self) -> str:
        rows = "".join(
            f"<tr><th>{k}</th><td>{getattr(self, k).shape}</td><td><pre>"
            f"{html.escape(np.array2string(getattr(self, k), precision=4))}</pre></td></tr>"
            for k in _KEYS
        )
        return f"<b>Gains</b><table><tr><th></th><th>shape</th><th>value</th></tr>{rows}</table>"


def _json_source(source) -> Any:
    if isinstance(source, Mapping):
        return source
    if isinstance(source, os.PathLike) or (
        isinstance(source, str) and not source.lstrip().startswith(("{", "["))
    ):
        path = Path(source)
        try:
            exists = path.exists()
        except OSError:  # e.g. a text too long to be a file name
            exists = False
        if isinstance(source, str) and not exists:
            shown = source if len(source) <= 80 else f"{source[:60]}..."
            raise InputError(
                f"source {shown!r} is neither JSON text nor an existing file", argument="source"
            )
        try:
            source = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:  # a folder, no permission, not UTF-8
            raise InputError(f"cannot read gains file {path}: {exc}", argument="source") from exc
    if not isinstance(source, str):
        raise InputError(
            f"source must be a path, JSON text or a mapping; got {type(source).__name__}",
            argument="source",
        )
    try:
        return json.loads(source)
    except json.JSONDecodeError as exc:
        raise InputError(f"source is not valid JSON: {exc}", argument="source") from exc
    except RecursionError as exc:
        raise InputError("source is JSON nested too deeply to read", argument="source") from exc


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

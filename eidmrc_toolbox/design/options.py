"""``DesignOptions``: the one validated list of the designer's options.

The keyword arguments of :func:`~eidmrc_toolbox.design.design_eid_mrc`, the
``[design]`` table of a TOML configuration (:data:`eidmrc_toolbox.config.DESIGN_KEYS`
is derived from the fields here) and the ``options`` of a saved
:class:`~eidmrc_toolbox.design.DesignResult` are all this one frozen dataclass.
It imports neither cvxpy nor the solver layer: whether ``solver`` is installed
is checked where the problem is solved (:func:`~eidmrc_toolbox.design.problem.check_solver`).
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import as_positive_scalar
from ..errors import InputError
from ..scenario import TRACKING_MODES
from .solver_choice import AUTO

__all__ = [
    "FORMULATIONS",
    "MAX_SPECTRUM_NODES",
    "OBJECTIVES",
    "OBSERVERS",
    "RELATIVE_TOLERANCE_FLOOR",
    "STRUCTURES",
    "SYNTHESES",
    "DesignOptions",
    "relative_tolerance",
]

FORMULATIONS = ("exact", "paper")
STRUCTURES = ("svd", "relaxed")
OBJECTIVES = ("feasibility", "min_gain")
SYNTHESES = ("lmi", "riccati")
OBSERVERS = ("fast", "kalman")
#: Smallest relative bracket width a bisection may ask for: the solvers decide feasibility
#: to about 1e-8, and below ~1e-15 the ratio ``1 + tol`` rounds to 1 and a search never ends.
RELATIVE_TOLERANCE_FLOOR = 1e-9
#: Largest node budget of the delay spectrum: the generator has ``N + k nodes`` rows and is
#: solved densely, so 2048 nodes of a two-channel loop is already a 4,000-row eigenproblem.
MAX_SPECTRUM_NODES = 2048


def relative_tolerance(name: str, value: Any) -> float:
    """A positive relative tolerance no smaller than :data:`RELATIVE_TOLERANCE_FLOOR`.

    Parameters
    ----------
    name : str
        The argument's name, for the error message.
    value : float
        The tolerance.

    Returns
    -------
    float

    Raises
    ------
    InputError
        Not a positive finite number, or below the floor.
    """
    tol = as_positive_scalar(name, value)
    if tol < RELATIVE_TOLERANCE_FLOOR:
        raise InputError(
            f"{name} must be at least {RELATIVE_TOLERANCE_FLOOR:g} (a bisection cannot resolve "
            f"a relative width below the solver's accuracy, and below ~1e-15 it never ends); "
            f"got {value!r}",
            argument=name,
        )
    return tol


def _real_numbers(value: Any) -> np.ndarray | None:
    """``value`` as a float array if it is a real number or an array of them, else ``None``.

    Strings, bools and other objects that numpy would silently convert are refused.
    """
    if isinstance(value, (str, bytes)):
        return None
    try:
        obj = np.asarray(value, dtype=object)
    except (TypeError, ValueError):
        return None
    if not all(
        isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in obj.flat
    ):
        return None
    return obj.astype(float)


def _positive_triple(name: str, value: Any, sizes: tuple[int, ...]) -> tuple[float, float, float]:
    """Positive finite numbers, as many as one of ``sizes``; broadcast to three."""
    arr = _real_numbers(value)
    if arr is None or arr.ndim > 1 or arr.size not in sizes:
        count = " or ".join(str(k) for k in sizes)
        raise InputError(f"{name} must be {count} positive number(s); got {value!r}", argument=name)
    arr = np.broadcast_to(arr.reshape(-1), (3,))
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(f"{name} must be positive and finite; got {value!r}", argument=name)
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _flag(name: str, value: Any) -> bool:
    """A real bool (``numpy.bool_`` too): ``"no"`` or ``0`` must not pass as a flag."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name} must be True or False; got {value!r}", argument=name)
    return bool(value)


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise InputError(f"{name} must be one of {allowed}; got {value!r}", argument=name)
    return value


@dataclass(frozen=True)
class DesignOptions:
    """Validated options of :func:`~eidmrc_toolbox.design.design_eid_mrc`.

    Every field is validated and normalised on construction (scalars as float,
    ``solver`` upper case or ``"auto"``, ``structure`` resolved from ``formulation`` when
    ``None``, ``gain_weights``/``gain_bound`` as triples, flags as bool); bad
    values raise :class:`~eidmrc_toolbox.errors.InputError` naming the field.
    The meaning of each option is documented at
    :func:`~eidmrc_toolbox.design.design_eid_mrc`.

    Parameters
    ----------
    sigma, rho, gamma : float
        Block weights of ``X~ = diag(sigma X1, rho X~2, X3, gamma X4)``.
    eps, beta : float
        The paper's (15) bound and (16) relaxation.
    tracking : {"state", "output"}
        Tracking mode.
    formulation : {"exact", "paper"}
        Which LMI is solved.
    structure : {"svd", "relaxed"} or None
        How ``C X~2 = X2 C`` is imposed (``None``: ``svd`` for ``exact``,
        ``relaxed`` for ``paper``).
    objective : {"feasibility", "min_gain"}
        What the solver is asked for.
    gain_bound : float or (float, float, float) or None
        Caps on the gain norms.
    gain_weights : (float, float, float)
        Weights of the caps for ``min_gain``.
    decay_rate : float
        Certified decay rate ``alpha >= 0``.
    margin : float
        Strict LMIs are imposed as ``<= -margin I``.
    solver : str
        ``"auto"`` (the size rule of :mod:`~eidmrc_toolbox.design.solver_choice`,
        with one re-solve by the other solver) or a cvxpy SDP solver name.
    solver_options : dict or None
        Passed to ``cvxpy.Problem.solve`` (with ``"auto"``: to the first solver only).
    verify : bool
        Run the verification.
    raise_on_failure : bool
        Raise when verification fails.
    accept_inaccurate : bool
        Let verification decide on an ``optimal_inaccurate`` solve.
    spectrum : bool or "auto"
        Compute the delay spectrum during verification.
    spectrum_max_nodes : int
        Node budget of the spectrum, ``2 <= nodes <= MAX_SPECTRUM_NODES``.
    min_gain_rtol : float
        Relative width of the final ``kappa`` bracket of ``min_gain``
        (at least :data:`RELATIVE_TOLERANCE_FLOOR`).
    synthesis : {"lmi", "riccati"}
        ``lmi``: the Theorem 3.1 LMIs; ``riccati``: LQR state gain and a fast
        or Kalman observer (:mod:`eidmrc_toolbox.design.riccati`), verified by a
        mean-square analysis certificate.
    bandwidth : float or None
        ``riccati``: ``wc`` (rad/s) of the default input weight (``None``:
        four times the largest MRC cutoff).
    observer : {"fast", "kalman"}
        ``riccati``: the observer design.
    observer_speed : float or None
        ``riccati``: ``wo`` of ``"fast"`` or the Kalman weight ``q`` (``None``:
        the plant-derived default).
    report_margins : bool
        Compute the margins at the plant input (:func:`loop_shape`) into the
        verification report.

    Examples
    --------
    >>> DesignOptions(formulation="paper").structure
    'relaxed'
    >>> try:
    ...     DesignOptions(min_gain_rtol=1e-17)
    ... except ValueError as err:
    ...     print(err.argument)
    min_gain_rtol
    """

    sigma: float = 1.0
    rho: float = 1.0
    gamma: float = 1.0
    eps: float = 1e-4
    beta: float = 1e-3
    tracking: str = "state"
    formulation: str = "exact"
    structure: str | None = None
    objective: str = "feasibility"
    gain_bound: float | tuple[float, float, float] | None = None
    gain_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    decay_rate: float = 0.0
    margin: float = 1e-6
    solver: str = AUTO
    solver_options: dict[str, Any] | None = field(default=None, hash=False)
    verify: bool = True
    raise_on_failure: bool = True
    accept_inaccurate: bool = False
    spectrum: bool | str = "auto"
    spectrum_max_nodes: int = 48
    min_gain_rtol: float = 0.05
    synthesis: str = "lmi"
    bandwidth: float | None = None
    observer: str = "fast"
    observer_speed: float | None = None
    report_margins: bool = True

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        for key in ("sigma", "rho", "gamma", "eps", "beta", "margin"):
            put(key, as_positive_scalar(key, getattr(self, key)))
        put("decay_rate", as_positive_scalar("decay_rate", self.decay_rate, allow_zero=True))
        _choice("tracking", self.tracking, TRACKING_MODES)
        _choice("formulation", self.formulation, FORMULATIONS)
        _choice("objective", self.objective, OBJECTIVES)
        if self.structure is None:
            put("structure", "svd" if self.formulation == "exact" else "relaxed")
        elif not isinstance(self.structure, str) or self.structure not in STRUCTURES:
            raise InputError(
                f"structure must be one of {STRUCTURES} or None; got {self.structure!r}",
                argument="structure",
            )
        if not isinstance(self.solver, str) or not self.solver.strip():
            raise InputError(
                f"solver must be the name of an SDP solver; got {self.solver!r}",
                argument="solver",
            )
        put("solver", AUTO if self.solver.lower() == AUTO else self.solver.upper())
        put("solver_options", _solver_options(self.solver_options))
        put("gain_weights", _positive_triple("gain_weights", self.gain_weights, sizes=(3,)))
        if self.gain_bound is not None:
            put("gain_bound", _positive_triple("gain_bound", self.gain_bound, sizes=(1, 3)))
        _choice("synthesis", self.synthesis, SYNTHESES)
        _choice("observer", self.observer, OBSERVERS)
        for key in ("bandwidth", "observer_speed"):
            if getattr(self, key) is not None:
                put(key, as_positive_scalar(key, getattr(self, key)))
        for key in ("verify", "raise_on_failure", "accept_inaccurate", "report_margins"):
            put(key, _flag(key, getattr(self, key)))
        if not (isinstance(self.spectrum, str) and self.spectrum == "auto"):
            try:
                put("spectrum", _flag("spectrum", self.spectrum))
            except InputError:
                raise InputError(
                    f"spectrum must be True, False or 'auto'; got {self.spectrum!r}",
                    argument="spectrum",
                ) from None
        nodes = self.spectrum_max_nodes
        if (
            isinstance(nodes, bool)
            or not isinstance(nodes, (int, np.integer))
            or not 2 <= nodes <= MAX_SPECTRUM_NODES
        ):
            raise InputError(
                f"spectrum_max_nodes must be an integer from 2 to {MAX_SPECTRUM_NODES}; "
                f"got {nodes!r}",
                argument="spectrum_max_nodes",
            )
        put("spectrum_max_nodes", int(nodes))
        put("min_gain_rtol", relative_tolerance("min_gain_rtol", self.min_gain_rtol))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of all options, in declaration order.

        Returns
        -------
        tuple of str
        """
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> DesignOptions:
        """Options from a mapping (a TOML table, JSON, ``**kwargs``); unknown keys are refused.

        Parameters
        ----------
        values : mapping of str -> object
            Option names and values; missing options take their defaults.

        Returns
        -------
        DesignOptions

        Raises
        ------
        InputError
            An unknown option name or an invalid value.
        """
        if not isinstance(values, Mapping):
            raise InputError(
                f"design options must be a mapping; got {type(values).__name__}",
                argument="options",
            )
        allowed = cls.field_names()
        unknown = sorted(str(k) for k in values if k not in allowed)
        if unknown:
            raise InputError(
                f"unknown design option(s) {unknown}; allowed: {sorted(allowed)}",
                argument=unknown[0],
            )
        return cls(**dict(values))

    @classmethod
    def resolve(cls, options: DesignOptions | None, overrides: Mapping[str, Any]) -> DesignOptions:
        """``options`` (a :class:`DesignOptions`, or ``None`` for the defaults) with ``overrides``.

        What :func:`~eidmrc_toolbox.design.design_eid_mrc` and the cutoff tools
        do with their ``options=`` and keyword arguments.

        Parameters
        ----------
        options : DesignOptions or None
            The base options (``None``: the defaults).
        overrides : mapping of str -> object
            Option names and values replacing the base's.

        Returns
        -------
        DesignOptions

        Raises
        ------
        InputError
            ``options`` of another type (a dict: pass its items as keywords, or
            use :meth:`from_mapping`), or a bad override.
        """
        if options is None:
            return cls.from_mapping(overrides)
        if not isinstance(options, DesignOptions):
            raise InputError(
                f"options must be a DesignOptions; got {type(options).__name__}",
                argument="options",
            )
        return options.replace(**overrides) if overrides else options

    def replace(self, **changes: Any) -> DesignOptions:
        """A copy with some options changed (validated again).

        Parameters
        ----------
        **changes
            Option names and new values.

        Returns
        -------
        DesignOptions
        """
        return DesignOptions.from_mapping({**self.to_dict(), **changes})

    def to_dict(self) -> dict[str, Any]:
        """All options as plain JSON-ready values (triples as lists).

        Returns
        -------
        dict
        """
        out: dict[str, Any] = {}
        for name in self.field_names():
            value = getattr(self, name)
            if isinstance(value, tuple):
                value = list(value)
            elif isinstance(value, dict):
                value = dict(value)
            out[name] = value
        return out


def _solver_options(value: Any) -> dict[str, Any]:
    if value is not None and not isinstance(value, Mapping):
        raise InputError(
            f"solver_options must be a dict; got {type(value).__name__}", argument="solver_options"
        )
    opts = dict(value or {})
    bad = [k for k in opts if not isinstance(k, str) or k == "solver"]
    if bad:
        raise InputError(
            f"solver_options keys must be option names other than 'solver' "
            f"(pass solver= itself); got {bad[0]!r}",
            argument="solver_options",
        )
    return opts

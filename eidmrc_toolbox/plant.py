"""The nonlinear stochastic plant of the paper, eq. (1).

``dx = [A x + B1 u + B2 wd + Hf(t, x)] dt + AS x dw``,  ``y = C x``,
with ``w`` a scalar Wiener process (Itô interpretation).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ._validation import (
    as_matrix,
    as_real_scalar,
    as_vector,
    check_callable,
    check_full_rank,
    frozen_array,
    left_pseudo_inverse,
)
from .errors import InputError

if TYPE_CHECKING:
    import control

__all__ = ["LinearStateCoupling", "StochasticPlant", "as_plant", "signal_names"]


def signal_names(prefix: str, count: int) -> list[str]:
    """python-control style indexed signal names: ``prefix[0]``, ``prefix[1]``, ...

    Parameters
    ----------
    prefix : str
        Signal name without index (``"u"``, ``"y"``, ...).
    count : int
        Number of names; zero or a negative count gives an empty list.

    Returns
    -------
    list of str

    Examples
    --------
    >>> signal_names("u", 2)
    ['u[0]', 'u[1]']
    """
    return [f"{prefix}[{i}]" for i in range(count)]


@dataclass(frozen=True, eq=False)
class LinearStateCoupling:
    """A nonlinearity term of the form ``Hf(t, x) = gain * x[source] * direction``.

    The paper's F-18 example writes ``Hf(t, x) = 0.1 x1(t)`` without saying which
    state equations the term enters; ``direction`` makes that explicit. It is a
    picklable callable (unlike a lambda), so scenarios that use it can be sent
    to process pools.

    Parameters
    ----------
    gain : float
        Scalar factor (0.1 in the paper).
    source : int
        Index of the state that drives the term (0 for ``x1``).
    direction : array_like, shape (n,)
        Vector the term is added along.
    """

    gain: float
    source: int
    direction: np.ndarray

    def __post_init__(self):
        direction = as_vector("direction", self.direction)
        source = self.source
        if (
            isinstance(source, bool)
            or not isinstance(source, (int, np.integer))
            or not (0 <= source < direction.size)
        ):
            raise InputError(
                f"source must be an integer index of a state (0 <= source < {direction.size}); "
                f"got {source!r}",
                argument="source",
            )
        object.__setattr__(self, "gain", as_real_scalar("gain", self.gain))
        object.__setattr__(self, "source", int(self.source))
        object.__setattr__(self, "direction", frozen_array(direction))

    def matrix(self, n: int) -> np.ndarray:
        """``H`` (n x n) with ``Hf(t, x) = H x``."""
        if n != self.direction.size:
            raise InputError(
                f"this coupling acts on {self.direction.size} states, not {n}", argument="n"
            )
        H = np.zeros((n, n))
        H[:, self.source] = self.gain * self.direction
        return H

    def __call__(self, t, x):
        """Evaluate ``Hf(t, x)``; ``x`` may be a batch of shape ``(..., n)``."""
        x = np.asarray(x, dtype=float)
        return self.gain * x[..., self.source, None] * self.direction


@dataclass(frozen=True, eq=False)
class StochasticPlant:
    """Specification of the stochastic plant (1).

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    B1 : array_like, shape (n, m)
        Control input matrix; must have full column rank (``B1+`` must exist).
    C : array_like, shape (q, n)
        Output matrix; must have full row rank.
    B2 : array_like, shape (n, p), optional
        Disturbance input matrix; defaults to ``B1``.
    AS : array_like, shape (n, n), optional
        Diffusion matrix of the multiplicative noise ``AS x dw``; defaults to zeros.
    nonlinearity : callable, optional
        ``Hf(t, x) -> ndarray`` of shape (n,). The simulator calls it with a batch
        ``x`` of shape ``(n_paths, n)`` and expects shape ``(n_paths, n)`` back;
        write it with ``x[..., i]`` indexing. ``None`` means ``Hf = 0``.
    name : str
        System name used for the python-control system.
    states, inputs, outputs, disturbances : sequence of str, optional
        Signal names, as python-control's ``states=``, ``inputs=``, ``outputs=``
        (the control inputs ``u``, measured outputs ``y`` and disturbance inputs
        ``wd``); default ``x[i]``, ``u[i]``, ``y[i]``, ``wd[i]``.
    units : mapping of str to str, optional
        Unit of each named signal (any subset), e.g. ``{"alpha": "deg"}``; used
        by :meth:`label` for axes, tables and summaries.

    Raises
    ------
    InputError, DimensionError
        Non-finite entries, non-conformable shapes, ``B1`` not of full column
        rank, ``C`` not of full row rank, names of the wrong count or repeated,
        or units of unknown signals.

    Examples
    --------
    >>> plant = StochasticPlant(A=[[-1.0]], B1=[[1.0]], C=[[1.0]])
    >>> plant.n, plant.m, plant.q, plant.p
    (1, 1, 1, 1)
    """

    A: np.ndarray
    B1: np.ndarray
    C: np.ndarray
    # B2, AS and the names are normalised in __post_init__ (None: the documented defaults)
    B2: np.ndarray = None  # type: ignore[assignment]
    AS: np.ndarray = None  # type: ignore[assignment]
    nonlinearity: Callable | None = field(default=None)
    name: str = "plant"
    states: Sequence[str] = None  # type: ignore[assignment]
    inputs: Sequence[str] = None  # type: ignore[assignment]
    outputs: Sequence[str] = None  # type: ignore[assignment]
    disturbances: Sequence[str] = None  # type: ignore[assignment]
    units: Mapping[str, str] = None  # type: ignore[assignment]

    def __post_init__(self):
        A = as_matrix("A", self.A, square=True)
        n = A.shape[0]
        B1 = as_matrix("B1", self.B1, shape=(n, None))
        C = as_matrix("C", self.C, shape=(None, n))
        B2 = B1 if self.B2 is None else as_matrix("B2", self.B2, shape=(n, None))
        AS = (
            frozen_array(np.zeros((n, n)))
            if self.AS is None
            else as_matrix("AS", self.AS, shape=(n, n))
        )
        check_full_rank("B1", B1, "column")  # B1+ must exist and be accurate
        check_full_rank("C", C, "row")  # no redundant outputs
        if self.nonlinearity is not None:
            check_callable("nonlinearity", self.nonlinearity, "(t, x)")
        if not isinstance(self.name, str):
            raise InputError("name must be a string", argument="name")
        for key, val in (("A", A), ("B1", B1), ("C", C), ("B2", B2), ("AS", AS)):
            object.__setattr__(self, key, val)
        counts = {"states": n, "inputs": B1.shape[1], "outputs": C.shape[0]}
        counts["disturbances"] = B2.shape[1]
        prefixes = {"states": "x", "inputs": "u", "outputs": "y", "disturbances": "wd"}
        names: list[str] = []
        for key, count in counts.items():
            given = _names(key, getattr(self, key), count, prefixes[key])
            object.__setattr__(self, key, given)
            names += given
        if len(set(names)) != len(names):
            raise InputError(
                f"signal names must be unique across states, inputs, outputs and "
                f"disturbances; got {names}",
                argument="states",
            )
        object.__setattr__(self, "units", _units(self.units, names))

    # dimensions -------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Number of control inputs."""
        return self.B1.shape[1]

    @property
    def q(self) -> int:
        """Number of measured outputs."""
        return self.C.shape[0]

    @property
    def p(self) -> int:
        """Number of disturbance inputs."""
        return self.B2.shape[1]

    # derived matrices -----------------------------------------------------
    @property
    def B1_pinv(self) -> np.ndarray:
        """``B1+ = (B1' B1)^{-1} B1'``, the left inverse used by the EID estimate (9).

        Computed from the SVD ``B1 = U S V'`` as ``V S^-1 U'``, which never forms
        ``B1' B1`` (squared condition number, overflow beyond entries of 1e154).
        """
        return left_pseudo_inverse("B1", self.B1)

    @property
    def is_controllable(self) -> bool:
        """Whether ``(A, B1)`` is controllable (rank test on the controllability matrix)."""
        import control

        return _full_rank(control.ctrb(self.A, self.B1))

    @property
    def is_observable(self) -> bool:
        """Whether ``(C, A)`` is observable."""
        import control

        return _full_rank(control.obsv(self.A, self.C))

    @property
    def linear_nonlinearity(self) -> np.ndarray | None:
        """``H`` when ``Hf(t, x) = H x`` is known to be linear (a :class:`LinearStateCoupling`).

        ``None`` for no nonlinearity or a general callable.
        """
        if isinstance(self.nonlinearity, LinearStateCoupling):
            return frozen_array(self.nonlinearity.matrix(self.n))
        return None

    def drift_nonlinearity(self, t: float, x: np.ndarray) -> np.ndarray:
        """Evaluate ``Hf(t, x)``, returning zeros when the plant has none."""
        if self.nonlinearity is None:
            return np.zeros_like(np.asarray(x, dtype=float))
        return np.asarray(self.nonlinearity(t, x), dtype=float)

    def label(self, signal: str) -> str:
        """Axis or table label of a named signal: ``"alpha [deg]"``, or the bare name.

        Parameters
        ----------
        signal : str
            One of :attr:`states`, :attr:`inputs`, :attr:`outputs`, :attr:`disturbances`.

        Returns
        -------
        str
        """
        unit = (self.units or {}).get(signal)
        return f"{signal} [{unit}]" if unit else signal

    def to_statespace(self) -> control.StateSpace:
        """The linear part as a ``control.StateSpace``.

        Inputs are :attr:`inputs` then :attr:`disturbances`; outputs
        :attr:`outputs`; states :attr:`states`. The noise and ``Hf`` are not part of it.
        """
        import control

        return control.ss(
            self.A,
            np.hstack([self.B1, self.B2]),
            self.C,
            np.zeros((self.q, self.m + self.p)),
            inputs=[*self.inputs, *self.disturbances],
            outputs=list(self.outputs),
            states=list(self.states),
            name=self.name,
        )

    @classmethod
    def from_ss(
        cls,
        sys: control.StateSpace,
        *,
        AS=None,
        B2=None,
        nonlinearity: Callable | None = None,
        units: Mapping[str, str] | None = None,
        disturbances: Sequence[str] | None = None,
    ) -> StochasticPlant:
        """The plant (1) with the linear part of a continuous-time ``control.StateSpace``.

        ``sys`` gives ``A``, ``B1`` (all its inputs are control inputs), ``C`` and
        the signal names (states, inputs, outputs) and its name. Its ``D`` must be
        zero: the plant (1) has no feedthrough.

        Parameters
        ----------
        sys : control.StateSpace
            Continuous-time (``sys.dt == 0``) system.
        AS : array_like, shape (n, n), optional
            Diffusion matrix; default zeros.
        B2 : array_like, shape (n, p), optional
            Disturbance input matrix; default ``B1``.
        nonlinearity : callable, optional
            ``Hf(t, x)``.
        units : mapping of str to str, optional
            Units of the named signals.
        disturbances : sequence of str, optional
            Names of the disturbance inputs; default ``wd[i]``.

        Returns
        -------
        StochasticPlant

        Raises
        ------
        InputError
            ``sys`` not a continuous-time ``StateSpace``, or ``D`` not zero.

        Examples
        --------
        >>> import control
        >>> sys = control.ss([[-1.0]], [[1.0]], [[2.0]], 0, states=["v"], inputs=["F"],
        ...                  outputs=["speed"], name="cart")
        >>> plant = StochasticPlant.from_ss(sys, units={"F": "N"})
        >>> plant.states, plant.inputs, plant.outputs, plant.label("F")
        (('v',), ('F',), ('speed',), 'F [N]')
        """
        import control

        if not isinstance(sys, control.StateSpace):
            raise InputError(
                f"sys must be a control.StateSpace; got {type(sys).__name__}", argument="sys"
            )
        if not control.isctime(sys, strict=True):
            raise InputError(
                f"sys must be continuous-time (dt = 0); got dt = {sys.dt}", argument="sys"
            )
        if np.any(np.asarray(sys.D) != 0):
            raise InputError(
                "sys must have D = 0: the plant (1) has no direct feedthrough from u to y; "
                f"got D = {np.asarray(sys.D).tolist()}",
                argument="sys",
            )
        optional: dict[str, Any] = {"disturbances": disturbances, "units": units}
        return cls(
            A=sys.A,
            B1=sys.B,
            C=sys.C,
            B2=B2,
            AS=AS,
            nonlinearity=nonlinearity,
            name=sys.name,
            states=sys.state_labels,
            inputs=sys.input_labels,
            outputs=sys.output_labels,
            **optional,
        )


def as_plant(plant: Any, argument: str = "plant") -> StochasticPlant:
    """A :class:`StochasticPlant` as is, or one made from a ``control.StateSpace``.

    The entry-point conversion of functions that take a plant: a python-control
    system becomes ``StochasticPlant.from_ss(plant)`` (no noise, ``B2 = B1``,
    ``Hf = 0``).

    Parameters
    ----------
    plant : StochasticPlant or control.StateSpace
    argument : str
        Name reported in the error.

    Returns
    -------
    StochasticPlant

    Raises
    ------
    InputError
        Anything else, or a system that :meth:`StochasticPlant.from_ss` refuses.
    """
    if isinstance(plant, StochasticPlant):
        return plant
    import control  # imported on use: the numeric path never needs it

    if isinstance(plant, control.StateSpace):
        try:
            return StochasticPlant.from_ss(plant)
        except InputError as exc:
            raise InputError(str(exc), argument=argument) from exc
    raise InputError(
        f"{argument} must be a StochasticPlant or a control.StateSpace; got {type(plant).__name__}",
        argument=argument,
    )


def _names(key: str, value, count: int, prefix: str) -> tuple[str, ...]:
    if value is None:
        return tuple(signal_names(prefix, count))
    if isinstance(value, str):
        value = [value]
    names = tuple(value) if isinstance(value, Sequence) else None
    if names is None or len(names) != count or not all(isinstance(v, str) and v for v in names):
        raise InputError(
            f"{key} must be a sequence of {count} non-empty strings; got {value!r}", argument=key
        )
    return names


def _units(value, names: list[str]) -> dict[str, str]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise InputError(
            f"units must be a mapping signal name -> unit; got {value!r}", argument="units"
        )
    unknown = [k for k in value if k not in names]
    if unknown or not all(isinstance(u, str) for u in value.values()):
        raise InputError(
            f"units must map signal names among {names} to strings; got {dict(value)!r}",
            argument="units",
        )
    return dict(value)


def _full_rank(M: np.ndarray) -> bool:
    # An SVD-based rank with a scale-aware tolerance: ctrb/obsv matrices mix
    # powers of A, so an absolute tolerance would be meaningless.
    s = np.linalg.svd(M, compute_uv=False)
    return bool(s[-1] > max(M.shape) * np.finfo(float).eps * s[0]) if s.size else False

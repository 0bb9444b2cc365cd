"""References and disturbances as picklable callables of time.

Every signal ``s`` has a dimension ``s.dim`` and evaluates at a scalar time to
an array of shape ``(dim,)`` or at an array of times of shape ``(N,)`` to an
array of shape ``(N, dim)``; a non-numeric or non-finite time raises
:class:`~eidmrc_toolbox.errors.InputError` (argument ``t``). They are frozen
dataclasses (not lambdas), so scenarios can be pickled to process pools and
compared by value. The scalar channels :class:`Constant`, :class:`Sinusoid`
and :class:`Ramp` have ``dim = 1`` (any other ``dim`` is an error); stack
them with :class:`Stack` for vector signals.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ._validation import as_real_array, as_real_scalar, check_callable
from .errors import DimensionError, InputError

__all__ = [
    "Constant",
    "Ramp",
    "Signal",
    "Sinusoid",
    "Stack",
    "Zero",
    "as_signal",
    "evaluate",
    "evaluate_limit",
    "evaluate_limits",
]


class Signal:
    """Base class: a vector signal of time. Subclasses define ``_evaluate``.

    A subclass may also define the one-sided limits ``_evaluate_left`` (``g(t-)``)
    and ``_evaluate_right`` (``g(t+)``) where it jumps, and, to spare the
    simulator a copy, ``_evaluate_into`` / ``_limits_into``, which write the
    same values into given arrays (the built-in signals do).
    """

    dim: int

    def __call__(self, t):
        t_arr = _times(t)
        out = self._evaluate(np.atleast_1d(t_arr))
        return out[0] if t_arr.ndim == 0 else out

    def _evaluate(self, t: np.ndarray) -> np.ndarray:  # (N,) -> (N, dim)
        raise NotImplementedError

    def _evaluate_left(self, t: np.ndarray) -> np.ndarray:  # g(t-); continuous by default
        return self._evaluate(t)

    def _evaluate_right(self, t: np.ndarray) -> np.ndarray:  # g(t+)
        return self._evaluate(t)

    def _has_jumps(self) -> bool:
        """Whether ``g(t-)`` and ``g(t+)`` may differ (the class defines either limit itself)."""
        cls = type(self)
        return not (
            cls._evaluate_left is Signal._evaluate_left
            and cls._evaluate_right is Signal._evaluate_right
            and cls._evaluate_limits is Signal._evaluate_limits
        )

    def _may_jump_within(self, t: np.ndarray) -> bool:
        """Whether ``g(t-)`` and ``g(t+)`` may differ at some of the times ``t``.

        ``False`` promises that ``_evaluate`` gives both limits at every ``t``.
        """
        return self._has_jumps()

    def _evaluate_limits(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(g(t-), g(t+))``; one evaluation for a signal without jumps."""
        cls = type(self)
        if (
            cls._evaluate_left is Signal._evaluate_left
            and cls._evaluate_right is Signal._evaluate_right
        ):
            values = self._evaluate(t)
            return values, values
        return self._evaluate_left(t), self._evaluate_right(t)

    def _evaluate_into(self, t: np.ndarray, out: np.ndarray) -> None:
        """Write ``g(t)`` into ``out`` (N, dim), which may be a view with strided rows.

        The values are those of ``_evaluate``, bit for bit.
        """
        out[...] = self._evaluate(t)

    def _limits_into(self, t: np.ndarray, left: np.ndarray, right: np.ndarray) -> None:
        """Write ``g(t-)`` into ``left`` and ``g(t+)`` into ``right`` (N, dim views).

        The values are those of ``_evaluate_limits``, bit for bit.
        """
        if self._has_jumps():
            lo, hi = self._evaluate_limits(t)
            left[...] = lo
            right[...] = hi
        else:
            self._evaluate_into(t, right)
            left[...] = right


def _times(t) -> np.ndarray:
    """``t`` as a float array of finite times, else :class:`InputError` naming ``t``."""
    if isinstance(t, np.ndarray) and t.dtype == float:  # the simulator's hot path
        if not np.all(np.isfinite(t)):
            raise InputError("t must have finite entries (no NaN or inf)", argument="t")
        return t
    return as_real_array("t", t)


def _scalar_dim(dim) -> int:
    """The ``dim`` of a scalar channel: only 1 is allowed (use :class:`Stack` for vectors)."""
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim != 1:
        raise InputError(
            f"dim of a scalar signal must be 1; got {dim!r} (stack channels with Stack)",
            argument="dim",
        )
    return 1


def _finite(name, value) -> float:
    return as_real_scalar(name, value)


_VALUE_METHODS = ("_evaluate", "_evaluate_left", "_evaluate_right", "_evaluate_limits")


def _own_values(signal: Signal, cls: type) -> bool:
    """Whether ``signal`` takes all its values from ``cls``'s own methods.

    A built-in class's shortcuts (``_evaluate_into``, ``_limits_into``,
    ``_may_jump_within``) compute what its value methods do; a subclass that
    overrides one of those gets the generic paths of :class:`Signal` instead,
    which call its methods as before.
    """
    kind = type(signal)
    return kind is cls or all(getattr(kind, m) is getattr(cls, m) for m in _VALUE_METHODS)


@dataclass(frozen=True)
class Zero(Signal):
    """The zero signal of dimension ``dim``.

    Parameters
    ----------
    dim : int, optional
        Number of channels, a positive integer (default 1).
    """

    dim: int = 1

    def __post_init__(self):
        dim = self.dim
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
            raise InputError(f"dim must be a positive integer; got {self.dim!r}", argument="dim")

    def _evaluate(self, t):
        return np.zeros((t.size, self.dim))

    def _evaluate_into(self, t, out):
        if not _own_values(self, Zero):
            return Signal._evaluate_into(self, t, out)
        out[...] = 0.0


@dataclass(frozen=True)
class Constant(Signal):
    """A scalar constant ``value`` (dimension 1).

    Parameters
    ----------
    value : float, optional
        The constant, a finite real number (default 0).
    dim : int, optional
        Must be 1 (the default); stack scalar channels with :class:`Stack`.
    """

    value: float = 0.0
    dim: int = 1

    def __post_init__(self):
        object.__setattr__(self, "value", _finite("value", self.value))
        object.__setattr__(self, "dim", _scalar_dim(self.dim))

    def _evaluate(self, t):
        return np.full((t.size, 1), self.value)

    def _evaluate_into(self, t, out):
        if not _own_values(self, Constant):
            return Signal._evaluate_into(self, t, out)
        out[...] = self.value


@dataclass(frozen=True)
class Sinusoid(Signal):
    """``amplitude * sin(omega t + phase) + offset`` (dimension 1).

    ``0.5 sin(pi t)`` is ``Sinusoid(0.5, np.pi)``; ``2 cos(pi t)`` is
    ``Sinusoid(2, np.pi, phase=np.pi / 2)``.

    Parameters
    ----------
    amplitude : float
        Amplitude of the sine.
    omega : float
        Angular frequency in rad/s (0 gives the constant ``amplitude sin(phase) + offset``).
    phase : float, optional
        Phase in rad at ``t = 0`` (default 0).
    offset : float, optional
        Constant added to the sine (default 0).
    dim : int, optional
        Must be 1 (the default); stack scalar channels with :class:`Stack`.

    All numbers must be finite reals.
    """

    amplitude: float
    omega: float
    phase: float = 0.0
    offset: float = 0.0
    dim: int = 1

    def __post_init__(self):
        for key in ("amplitude", "omega", "phase", "offset"):
            object.__setattr__(self, key, _finite(key, getattr(self, key)))
        object.__setattr__(self, "dim", _scalar_dim(self.dim))

    @property
    def period(self) -> float:
        """``2 pi / |omega|`` (inf for a constant)."""
        return np.inf if self.omega == 0 else 2 * np.pi / abs(self.omega)

    def _evaluate(self, t):
        out = np.empty((t.size, 1))
        self._sine_into(t, out)
        return out

    def _evaluate_into(self, t, out):
        if not _own_values(self, Sinusoid):
            return Signal._evaluate_into(self, t, out)
        self._sine_into(t, out)

    def _sine_into(self, t, out):
        # amplitude sin(omega t + phase) + offset, in this order of operations, with one
        # contiguous temporary (np.sin on it as on any contiguous array)
        phase = np.multiply(t, self.omega)
        phase += self.phase
        np.sin(phase, out=phase)
        phase *= self.amplitude
        np.add(phase, self.offset, out=out[:, 0])


@dataclass(frozen=True)
class Ramp(Signal):
    """``slope * t + offset`` on the window ``start < t <= stop``, zero elsewhere.

    The paper's ``d1(t) = 2.9 t`` for ``15 < t <= 45`` is ``Ramp(2.9, 15, 45)``.
    ``start=-inf`` / ``stop=inf`` give an unbounded ramp; ``slope=0`` a pulse.

    Parameters
    ----------
    slope : float
        Rate of change per second, finite.
    start : float, optional
        Open left end of the window (default ``-inf``); at ``t = start`` the
        value is still 0.
    stop : float, optional
        Closed right end of the window (default ``inf``); must exceed ``start``.
    offset : float, optional
        Value of the line at ``t = 0`` (default 0), finite.
    dim : int, optional
        Must be 1 (the default); stack scalar channels with :class:`Stack`.
    """

    slope: float
    start: float = -np.inf
    stop: float = np.inf
    offset: float = 0.0
    dim: int = 1

    def __post_init__(self):
        object.__setattr__(self, "slope", _finite("slope", self.slope))
        object.__setattr__(self, "offset", _finite("offset", self.offset))
        start = as_real_scalar("start", self.start, allow_inf=True)
        stop = as_real_scalar("stop", self.stop, allow_inf=True)
        if not start < stop:
            raise InputError(f"need start < stop; got start={start}, stop={stop}", argument="stop")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "stop", stop)
        object.__setattr__(self, "dim", _scalar_dim(self.dim))

    def _evaluate(self, t):  # also the left limit g(t-): on (start, stop]
        out = np.empty((t.size, 1))
        self._one_limit_into(t, out[:, 0], left=True)
        return out

    def _evaluate_right(self, t):  # g(t+): on [start, stop)
        out = np.empty((t.size, 1))
        self._one_limit_into(t, out[:, 0], left=False)
        return out

    def _evaluate_limits(self, t):
        if not _own_values(self, Ramp):
            return Signal._evaluate_limits(self, t)
        left, right = np.empty((t.size, 1)), np.empty((t.size, 1))
        self._both_into(t, left, right)
        return left, right

    def _evaluate_into(self, t, out):
        if not _own_values(self, Ramp):
            return Signal._evaluate_into(self, t, out)
        self._one_limit_into(t, out[:, 0], left=True)

    def _limits_into(self, t, left, right):
        if not _own_values(self, Ramp):
            return Signal._limits_into(self, t, left, right)
        self._both_into(t, left, right)

    def _may_jump_within(self, t):
        if not _own_values(self, Ramp):
            return Signal._may_jump_within(self, t)
        return self._side(t) == "both"

    def _both_into(self, t, left, right) -> None:
        side = self._side(t)
        if side == "outside":
            left[...] = 0.0
            right[...] = 0.0
            return
        line = self._line(t)  # shared by both limits
        if side == "inside":
            left[:, 0] = line
            right[:, 0] = line
            return
        self._window_into(t, line, left[:, 0], left=True)
        self._window_into(t, line, right[:, 0], left=False)

    def _one_limit_into(self, t, out, *, left: bool) -> None:
        side = self._side(t)
        if side == "outside":
            out[...] = 0.0
        elif side == "inside":
            out[...] = self._line(t)
        else:
            self._window_into(t, self._line(t), out, left=left)

    def _side(self, t) -> str:
        """``"outside"``: every ``t`` outside ``[start, stop]`` (both limits 0);
        ``"inside"``: every ``t`` inside ``(start, stop)`` (both limits on the line);
        else ``"both"``. Most stretches of a long run lie on one side of the ends."""
        if not t.size:
            return "both"
        lo, hi = t.min(), t.max()
        if hi < self.start or lo > self.stop:
            return "outside"
        if self.start < lo and hi < self.stop:
            return "inside"
        return "both"

    def _line(self, t):
        line = np.multiply(t, self.slope)
        line += self.offset
        return line

    def _window_into(self, t, line, out, *, left: bool) -> None:
        """``out = line`` inside the window, ``+0.0`` outside (as ``np.where(on, line, 0.0)``)."""
        if left:
            on = np.greater(t, self.start)
            on &= np.less_equal(t, self.stop)
        else:
            on = np.greater_equal(t, self.start)
            on &= np.less(t, self.stop)
        out[...] = 0.0
        np.copyto(out, line, where=on)


@dataclass(frozen=True)
class Stack(Signal):
    """Channels stacked into one vector signal: ``Stack([s1, s2])(t) = [s1(t), s2(t)]``.

    Parameters
    ----------
    channels : sequence of Signal
        The signals to stack, in order; at least one. Stored as a tuple.
    dim : int, optional
        Ignored on input and set to the sum of the channels' dimensions.
    """

    channels: tuple
    dim: int = 0

    def __post_init__(self):
        if isinstance(self.channels, (str, bytes)) or not isinstance(
            self.channels, (Sequence, np.ndarray)
        ):
            raise InputError(
                f"channels must be a sequence of Signals, e.g. Stack([s1, s2]); "
                f"got {type(self.channels).__name__}",
                argument="channels",
            )
        chans = tuple(self.channels)
        if not chans:
            raise InputError("channels must not be empty", argument="channels")
        for i, c in enumerate(chans):
            if not isinstance(c, Signal):
                raise InputError(
                    f"channels[{i}] must be a Signal; got {type(c).__name__}",
                    argument="channels",
                )
        object.__setattr__(self, "channels", chans)
        object.__setattr__(self, "dim", sum(c.dim for c in chans))

    # Each channel writes its own columns of one preallocated array (no stacking of pieces).

    def _columns(self) -> Iterator[tuple[Signal, slice]]:
        a = 0
        for c in self.channels:
            yield c, slice(a, a + c.dim)
            a += c.dim

    def _evaluate(self, t):
        out = np.empty((t.size, self.dim))
        self._channels_into(t, out)
        return out

    def _evaluate_left(self, t):
        out = np.empty((t.size, self.dim))
        for c, cols in self._columns():
            out[:, cols] = c._evaluate_left(t)
        return out

    def _evaluate_right(self, t):
        out = np.empty((t.size, self.dim))
        for c, cols in self._columns():
            out[:, cols] = c._evaluate_right(t)
        return out

    def _has_jumps(self) -> bool:
        if not _own_values(self, Stack):
            return Signal._has_jumps(self)
        return any(c._has_jumps() for c in self.channels)

    def _may_jump_within(self, t):
        if not _own_values(self, Stack):
            return Signal._may_jump_within(self, t)
        return any(c._may_jump_within(t) for c in self.channels)

    def _evaluate_limits(self, t):  # the channels' limits, also in a subclass (as before)
        if not any(c._has_jumps() for c in self.channels):
            values = np.empty((t.size, self.dim))
            self._channels_into(t, values)
            return values, values
        left, right = np.empty((t.size, self.dim)), np.empty((t.size, self.dim))
        self._channel_limits_into(t, left, right)
        return left, right

    def _evaluate_into(self, t, out):
        if not _own_values(self, Stack):
            return Signal._evaluate_into(self, t, out)
        self._channels_into(t, out)

    def _limits_into(self, t, left, right):
        if not _own_values(self, Stack):
            return Signal._limits_into(self, t, left, right)
        self._channel_limits_into(t, left, right)

    def _channels_into(self, t, out) -> None:
        for c, cols in self._columns():
            c._evaluate_into(t, out[:, cols])

    def _channel_limits_into(self, t, left, right) -> None:
        for c, cols in self._columns():
            c._limits_into(t, left[:, cols], right[:, cols])


@dataclass(frozen=True, eq=False)
class _Callable(Signal):
    """Adapter for a user callable ``f(t) -> (dim,)``; evaluated point by point.

    ``name`` is the argument the callable was given as (e.g. ``"reference"``);
    errors about its values name it.
    """

    func: Callable[[float], object]
    dim: int
    name: str = "signal"

    def _evaluate(self, t):
        out = np.empty((t.size, self.dim))
        for i, ti in enumerate(t):
            raw = self.func(float(ti))
            try:
                val = as_real_array(self.name, raw).reshape(-1)
            except InputError as exc:
                raise InputError(
                    f"{self.name}(t) must return real finite numbers; at t={ti} it returned "
                    f"{raw!r} ({exc})",
                    argument=self.name,
                ) from exc
            if val.size != self.dim:
                raise DimensionError(
                    f"{self.name}(t) returned {val.size} values at t={ti}; expected {self.dim}",
                    argument=self.name,
                )
            out[i] = val
        return out


@dataclass(frozen=True)
class _Checked(Signal):
    """A user's :class:`Signal` subclass, its values checked at every evaluation.

    Shape ``(N, dim)`` and finiteness, as for a plain callable: a wrong value is
    an error naming ``name``, not a numpy error deep in the simulator or a
    divergence blamed on the loop. The values themselves are the subclass's.
    """

    inner: Signal
    dim: int
    name: str = "signal"

    def _checked(self, values, t: np.ndarray, method: str) -> np.ndarray:
        what = f"{self.name} ({type(self.inner).__name__}.{method})"
        try:
            arr = as_real_array(self.name, values)
        except InputError as exc:
            raise InputError(
                f"{what} must return real finite numbers ({exc})", argument=self.name
            ) from exc
        if arr.shape != (t.size, self.dim):
            raise DimensionError(
                f"{what} returned shape {arr.shape} for {t.size} times; expected "
                f"({t.size}, {self.dim})",
                argument=self.name,
            )
        return arr

    def _evaluate(self, t):
        return self._checked(self.inner._evaluate(t), t, "_evaluate")

    def _evaluate_left(self, t):
        return self._checked(self.inner._evaluate_left(t), t, "_evaluate_left")

    def _evaluate_right(self, t):
        return self._checked(self.inner._evaluate_right(t), t, "_evaluate_right")

    def _evaluate_limits(self, t):
        left, right = self.inner._evaluate_limits(t)
        return (
            self._checked(left, t, "_evaluate_limits"),
            self._checked(right, t, "_evaluate_limits"),
        )

    def _has_jumps(self) -> bool:
        return self.inner._has_jumps()

    def _may_jump_within(self, t: np.ndarray) -> bool:
        return self.inner._may_jump_within(t)


def _checked_signal(name: str, sig: Signal) -> Signal:
    """``sig`` with every signal not defined by this toolbox wrapped in :class:`_Checked`.

    What the simulator evaluates (:func:`~eidmrc_toolbox.simulate.input_signal`):
    the values are the same, but a wrong shape or a NaN names ``name``.
    """
    if type(sig) is Stack:
        channels = tuple(_checked_signal(name, c) for c in sig.channels)
        changed = any(a is not b for a, b in zip(channels, sig.channels, strict=True))
        return Stack(channels) if changed else sig
    if type(sig).__module__.startswith("eidmrc_toolbox."):
        return sig
    dim = getattr(sig, "dim", None)
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
        raise InputError(
            f"{name} ({type(sig).__name__}) must have a positive integer dim; got {dim!r}",
            argument=name,
        )
    return _Checked(sig, int(dim), name)


def as_signal(name: str, value, dim: int) -> Signal:
    """Turn ``value`` into a :class:`Signal` of dimension ``dim``.

    Accepts a :class:`Signal`, ``None`` or ``0`` (zero), a constant vector, a
    sequence of per-channel signals, or a callable ``f(t) -> (dim,)``.

    A callable (and a user's own :class:`Signal` subclass, also inside a
    :class:`Stack`, when the simulator evaluates it) is checked at ``t = 0``
    and at every later evaluation: a
    value of the wrong size raises :class:`DimensionError`, a non-numeric or
    non-finite one :class:`InputError`, both naming ``name``. A callable must
    take one argument, ``t``.

    Parameters
    ----------
    name : str
        Argument name used in error messages (e.g. ``"reference"``).
    value : Signal, None, 0, array_like, sequence of Signal or callable
        The signal. A constant vector becomes a :class:`Stack` of
        :class:`Constant` channels; a sequence of signals becomes a
        :class:`Stack`.
    dim : int
        Required dimension of the signal.

    Returns
    -------
    Signal
        ``Zero(dim)`` for ``None`` or ``0``, ``value`` itself for a
        :class:`Signal`, otherwise a new signal wrapping ``value``.

    Raises
    ------
    DimensionError
        The signal's dimension is not ``dim``.
    InputError
        ``value`` is none of the accepted kinds, or a callable returns
        non-finite values.
    """
    if value is None or (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, bool)
        and value == 0
    ):
        return Zero(dim)
    if isinstance(value, Signal):
        sig = value  # kept as given (its type, its equality); the simulator checks its values
        _checked_signal(name, value)(0.0)  # fail early, as for a callable
    elif callable(value):
        sig = _Callable(check_callable(name, value, "(t)"), dim, name)
        sig(0.0)  # fail early (size, finiteness) with a message naming the argument
    elif isinstance(value, Sequence) and value and all(isinstance(v, Signal) for v in value):
        sig = Stack(tuple(value))
        _checked_signal(name, sig)(0.0)
    else:
        try:
            vec = as_real_array(name, value).reshape(-1)
        except InputError as exc:
            raise InputError(
                f"{name} must be a Signal, a callable of t, or a constant vector of real "
                f"numbers ({exc})",
                argument=name,
            ) from exc
        sig = Stack(tuple(Constant(v) for v in vec))
    if sig.dim != dim:
        raise DimensionError(f"{name} must have dimension {dim}; got {sig.dim}", argument=name)
    return sig


def evaluate(signal: Signal, timepts) -> np.ndarray:
    """Evaluate ``signal`` on ``timepts`` (shape (N,)) -> array (N, dim).

    Parameters
    ----------
    signal : Signal
        The signal to evaluate.
    timepts : array_like
        Times (s); a scalar or any array is flattened to (N,).

    Returns
    -------
    numpy.ndarray
        Values of shape (N, dim), one row per time, even for a single time.

    Raises
    ------
    InputError
        ``timepts`` is non-numeric or not finite (``argument="t"``).
    """
    t = _times(timepts).reshape(-1)
    return signal._evaluate(t)


def evaluate_limits(signal: Signal, timepts) -> tuple[np.ndarray, np.ndarray]:
    """Both one-sided limits ``(g(t-), g(t+))`` on ``timepts``, each channel evaluated once
    where it has no jumps.

    Parameters
    ----------
    signal : Signal
        The signal to evaluate.
    timepts : array_like
        Times (s), flattened to (N,).

    Returns
    -------
    left, right : numpy.ndarray
        Values of shape (N, dim) (the same array when the signal has no jumps: read only).

    Raises
    ------
    InputError
        ``timepts`` is not finite.
    """
    return signal._evaluate_limits(_times(timepts).reshape(-1))


def evaluate_limit(signal: Signal, timepts, side: str) -> np.ndarray:
    """One-sided limits ``g(t-)`` (``side="left"``) or ``g(t+)`` (``"right"``) on ``timepts``.

    They differ from :func:`evaluate` only where a signal jumps (the ends of a
    :class:`Ramp`); signals given as plain callables are taken as continuous.

    Parameters
    ----------
    signal : Signal
        The signal to evaluate.
    timepts : array_like
        Times (s), flattened to (N,).
    side : {"left", "right"}
        Which limit.

    Returns
    -------
    numpy.ndarray
        Values of shape (N, dim).

    Raises
    ------
    InputError
        ``side`` is not ``"left"`` or ``"right"``, or ``timepts`` is not finite.
    """
    if side not in ("left", "right"):
        raise InputError(f"side must be 'left' or 'right'; got {side!r}", argument="side")
    t = _times(timepts).reshape(-1)
    return signal._evaluate_left(t) if side == "left" else signal._evaluate_right(t)

"""Argument checking shared by the specification classes and every entry point.

Each helper converts an argument to a float ndarray (or a float) and raises a
typed :class:`~eidmrc_toolbox.errors.InputError` naming the argument when it
does not fit, so no user ever sees a bare numpy traceback or, worse, a value
that numpy coerced silently: bools, strings (numeric ones too), complex
numbers, datetimes, masked and object arrays are refused, not converted.

Rank and invertibility tests are SVD-based and condition-aware: a matrix whose
condition number exceeds :data:`MAX_CONDITION` is refused with that number in
the message, because its inverse or pseudo-inverse has lost more than half of
the digits of double precision.
"""

from __future__ import annotations

import datetime
import inspect
import numbers
from collections.abc import Callable
from typing import Any

import numpy as np

from .errors import DimensionError, InputError

__all__ = [
    "MAX_CONDITION",
    "as_matrix",
    "as_positive_scalar",
    "as_real_array",
    "as_real_scalar",
    "as_vector",
    "check_callable",
    "check_full_rank",
    "check_hurwitz",
    "condition_number",
    "frozen_array",
    "left_pseudo_inverse",
]

#: Largest condition number accepted for a matrix that is inverted or pseudo-inverted:
#: ``1 / sqrt(eps)``, beyond which the inverse keeps fewer than 8 correct digits.
MAX_CONDITION = 1.0 / np.sqrt(np.finfo(float).eps)

_REAL_KINDS = frozenset("fiu")  # float, signed and unsigned integer dtypes
_KIND_NAMES = {
    "b": "bool",
    "c": "complex",
    "M": "datetime64",
    "m": "timedelta64",
    "U": "string",
    "S": "bytes",
    "O": "object",
    "V": "structured",
}


def frozen_array(a: np.ndarray) -> np.ndarray:
    """Return a read-only float copy of ``a`` (specifications are immutable).

    Parameters
    ----------
    a : numpy.ndarray
        Array of real numbers (already validated).

    Returns
    -------
    numpy.ndarray
        A float copy with the write flag cleared.
    """
    out = np.array(a, dtype=float, copy=True)
    out.setflags(write=False)
    return out


def _refuse(name: str, what: str) -> InputError:
    return InputError(f"{name} must be real finite numbers; got {what}", argument=name)


def _refused_type(value: Any) -> str | None:
    """Why a scalar or container ``value`` is not a real number, or ``None``."""
    if value is None:
        return "None"
    if isinstance(value, (bool, np.bool_)):
        return "a bool"
    if isinstance(value, (str, bytes)):
        return f"a string {value!r}" if len(value) < 40 else "a string"
    if isinstance(value, (complex, np.complexfloating)):
        return f"a complex number {value!r}"
    if isinstance(value, (datetime.date, datetime.timedelta, np.datetime64, np.timedelta64)):
        return f"a {type(value).__name__}"
    if isinstance(value, np.ma.MaskedArray):
        return "a masked array (fill or drop the masked entries first)"
    if isinstance(value, dict):
        return "a dict"
    return None


def _real_array(name: str, value: Any) -> np.ndarray:
    """``value`` as a float array of real numbers (NaN and inf still possible)."""
    why = _refused_type(value)
    if why is not None:
        raise _refuse(name, why)
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, RecursionError, OverflowError) as exc:
        raise InputError(
            f"{name} must be a rectangular array of real numbers; numpy could not read it "
            f"(ragged, nested too deeply or not numbers: {type(exc).__name__})",
            argument=name,
        ) from exc
    kind = arr.dtype.kind
    if kind == "O":
        return _object_to_float(name, arr)
    if kind in _REAL_KINDS and isinstance(value, (list, tuple)) and _holds_bool(value):
        raise _refuse(name, "a bool entry")  # numpy turns [True, 2.0] into [1.0, 2.0]
    if kind not in _REAL_KINDS:
        raise _refuse(name, f"{_KIND_NAMES.get(kind, str(arr.dtype))} entries")
    return arr.astype(float, copy=False)


def _holds_bool(value: list | tuple) -> bool:
    stack: list[Any] = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, (list, tuple)):
            stack.extend(item)
        elif isinstance(item, (bool, np.bool_)):
            return True
    return False


def as_real_array(name: str, value: Any) -> np.ndarray:
    """Convert ``value`` to a float ndarray of real finite numbers, any shape.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    value : array_like
        Nested sequences or an array of real numbers (Python or numpy ints
        and floats).

    Returns
    -------
    numpy.ndarray
        A float array (a new one unless ``value`` already was a float array).

    Raises
    ------
    InputError
        ``None``, bools, strings (numeric ones too), complex numbers,
        datetimes, masked or object arrays, ragged or too deeply nested
        sequences, integers too large for a float, NaN or inf.
    """
    arr = _real_array(name, value)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must have finite entries (no NaN or inf)", argument=name)
    return arr


def _object_to_float(name: str, arr: np.ndarray) -> np.ndarray:
    # Object arrays come from ragged input, huge Python ints or foreign objects; only
    # plain real numbers are converted, one by one, so nothing is coerced by accident.
    out = np.empty(arr.shape, dtype=float)
    for index, item in np.ndenumerate(arr):
        why = _refused_type(item)
        if why is not None or not isinstance(item, numbers.Real):
            raise _refuse(name, why or f"an entry of type {type(item).__name__}")
        try:
            out[index] = float(item)
        except OverflowError as exc:
            raise InputError(
                f"{name} has an entry too large for a float (|x| > 1.8e308)", argument=name
            ) from exc
    return out


def as_real_scalar(name: str, value: Any, *, allow_inf: bool = False) -> float:
    """Validate a real number and return it as a Python float.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    value : float
        A Python or numpy real number, or a 0-d array of one (not a list).
    allow_inf : bool
        Accept ``inf`` and ``-inf`` (e.g. an unbounded window).

    Returns
    -------
    float

    Raises
    ------
    InputError
        Not a real number (see :func:`as_real_array`), NaN, or an infinity
        when ``allow_inf`` is false.
    """
    arr = _real_array(name, value)
    if arr.ndim != 0:
        raise InputError(
            f"{name} must be a single real number; got an array of shape {arr.shape}",
            argument=name,
        )
    x = float(arr)
    if np.isnan(x) or (np.isinf(x) and not allow_inf):
        raise InputError(f"{name} must be finite; got {x}", argument=name)
    return x


def as_matrix(
    name: str,
    value: Any,
    *,
    shape: tuple[int | None, int | None] | None = None,
    square: bool = False,
) -> np.ndarray:
    """Validate a 2-D real matrix and return it as a read-only float array.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    value : array_like
        The matrix. A scalar is accepted as a 1 x 1 matrix.
    shape : tuple of (int or None), optional
        Expected ``(rows, cols)``; ``None`` leaves a dimension free.
    square : bool
        Require a square matrix.

    Returns
    -------
    numpy.ndarray
        Read-only float copy of ``value``.

    Raises
    ------
    InputError
        Entries that are not real finite numbers (see :func:`as_real_array`).
    DimensionError
        Wrong number of dimensions or wrong shape.
    """
    arr = as_real_array(name, value)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise DimensionError(
            f"{name} must be a 2-D matrix; got an array with {arr.ndim} dimensions "
            f"and shape {arr.shape}",
            argument=name,
        )
    if arr.size == 0:
        raise DimensionError(f"{name} must not be empty; got shape {arr.shape}", argument=name)
    if square and arr.shape[0] != arr.shape[1]:
        raise DimensionError(f"{name} must be square; got shape {arr.shape}", argument=name)
    if shape is not None:
        for axis, (want, got) in enumerate(zip(shape, arr.shape, strict=False)):
            if want is not None and want != got:
                expected = tuple("*" if s is None else s for s in shape)
                raise DimensionError(
                    f"{name} must have shape {expected}; got {arr.shape} "
                    f"(dimension {axis} is {got}, expected {want})",
                    argument=name,
                )
    return frozen_array(arr)


def as_vector(name: str, value: Any, *, size: int | None = None) -> np.ndarray:
    """Validate a 1-D real vector and return it as a read-only float array.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    value : array_like
        The vector. A scalar counts as a vector of size 1, and a 2-D row or
        column matrix is flattened.
    size : int, optional
        Required number of entries; ``None`` accepts any size.

    Returns
    -------
    numpy.ndarray
        Read-only float copy of ``value`` with shape ``(size,)``.

    Raises
    ------
    InputError
        Entries that are not real finite numbers (see :func:`as_real_array`).
    DimensionError
        ``value`` is not a vector or does not have ``size`` entries.
    """
    arr = as_real_array(name, value)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim != 1:
        raise DimensionError(f"{name} must be a vector; got shape {arr.shape}", argument=name)
    if size is not None and arr.size != size:
        raise DimensionError(f"{name} must have {size} entries; got {arr.size}", argument=name)
    return frozen_array(arr)


def as_positive_scalar(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Validate a finite real scalar that is positive (or non-negative).

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    value : float
        A real number (see :func:`as_real_scalar`); strings, bools and
        complex numbers are refused.
    allow_zero : bool
        Accept zero as well (non-negative instead of strictly positive).

    Returns
    -------
    float
        ``value`` converted to a Python float.

    Raises
    ------
    InputError
        ``value`` is not a real number, not finite, negative, or zero when
        ``allow_zero`` is false.
    """
    x = as_real_scalar(name, value)
    if x < 0 or (x == 0 and not allow_zero):
        bound = "non-negative" if allow_zero else "positive"
        raise InputError(f"{name} must be {bound}; got {x}", argument=name)
    return x


def check_callable(name: str, value: Any, call: str | None = None) -> Callable:
    """Raise :class:`InputError` unless ``value`` is callable (as ``call``, if given).

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    value : object
        The object to check.
    call : str, optional
        How it is called, e.g. ``"(t, x)"``: its signature, where Python can
        read one, must accept that many positional arguments.

    Returns
    -------
    callable
        ``value`` itself, unchanged.

    Raises
    ------
    InputError
        ``value`` is not callable, or its signature cannot take ``call``.
    """
    if not callable(value):
        raise InputError(f"{name} must be callable; got {type(value).__name__}", argument=name)
    if call is not None:
        n_args = len([a for a in call.strip("()").split(",") if a.strip()])
        try:
            signature = inspect.signature(value)
        except (TypeError, ValueError):  # builtins and some extension types have none
            return value
        try:
            signature.bind(*([None] * n_args))
        except TypeError as exc:
            raise InputError(
                f"{name} is called as {name}{call}, but its signature is {signature} ({exc})",
                argument=name,
            ) from exc
    return value


def condition_number(M: np.ndarray) -> float:
    """2-norm condition number ``s_max / s_min`` of ``M`` from its singular values.

    Parameters
    ----------
    M : numpy.ndarray
        A real matrix (any shape); ``s_min`` is its ``min(M.shape)``-th singular value.

    Returns
    -------
    float
        ``inf`` when the smallest singular value is zero.
    """
    s = np.linalg.svd(np.asarray(M, dtype=float), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def left_pseudo_inverse(
    name: str, M: np.ndarray, *, max_condition: float = MAX_CONDITION
) -> np.ndarray:
    """``M+ = V S^-1 U'`` of a matrix with full column rank, from its SVD.

    The SVD never forms ``M' M``, whose condition number is the square of
    ``M``'s and which overflows for entries beyond ``1e154``.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    M : numpy.ndarray
        Real matrix of shape (rows, cols) with ``rows >= cols``.
    max_condition : float
        Largest accepted condition number ``s_max / s_min``.

    Returns
    -------
    numpy.ndarray
        Read-only (cols, rows) left inverse: ``M+ M = I``.

    Raises
    ------
    InputError
        ``M`` does not have full column rank numerically: its condition
        number (in the message) exceeds ``max_condition``.
    """
    check_full_rank(name, M, "column", max_condition=max_condition)
    U, s, Vt = np.linalg.svd(M, full_matrices=False)
    return frozen_array((Vt.T / s) @ U.T)


def check_full_rank(
    name: str, M: np.ndarray, kind: str, *, max_condition: float = MAX_CONDITION
) -> None:
    """Raise :class:`InputError` unless ``M`` has full column (or row) rank, numerically.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    M : numpy.ndarray
        Real matrix.
    kind : {"column", "row"}
        Which rank is required.
    max_condition : float
        Largest accepted condition number ``s_max / s_min``.

    Raises
    ------
    InputError
        Too few rows (columns), a condition number above ``max_condition``, or
        singular values so small that their reciprocals overflow.
    """
    rows, cols = M.shape
    need = cols if kind == "column" else rows
    if (rows if kind == "column" else cols) < need:
        raise InputError(
            f"{name} must have full {kind} rank {need}; its shape {M.shape} cannot",
            argument=name,
        )
    sv = np.linalg.svd(np.asarray(M, dtype=float), compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    if not cond <= max_condition:
        raise InputError(
            f"{name} must have full {kind} rank {need}; it is numerically rank deficient "
            f"(condition number {cond:.3g} > {max_condition:.3g})",
            argument=name,
        )
    with np.errstate(over="ignore"):
        finite_inverse = bool(np.isfinite(1.0 / sv[-1]))
    if not finite_inverse:  # e.g. subnormal entries: well conditioned, but M+ overflows
        raise InputError(
            f"{name} must have full {kind} rank {need}; its smallest singular value "
            f"{sv[-1]:.3g} has no finite reciprocal (rescale its units)",
            argument=name,
        )


def check_hurwitz(name: str, M: np.ndarray, *, what: str, sign: int = -1) -> np.ndarray:
    """Eigenvalues of ``M``; raise unless all lie clearly in the open left (or right) half-plane.

    "Clearly" means a real part below ``-sqrt(eps) ||M||`` (``sign=-1``) or above
    ``+sqrt(eps) ||M||`` (``sign=+1``), and a condition number within
    :data:`MAX_CONDITION`: a computed eigenvalue of ``1e-17`` of a singular
    matrix is rounding noise, not a stable mode.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    M : numpy.ndarray
        Real square matrix.
    what : str
        Why the condition is needed, for the message.
    sign : {-1, +1}
        ``-1``: Hurwitz (negative real parts); ``+1``: positive real parts.

    Returns
    -------
    numpy.ndarray
        The eigenvalues.

    Raises
    ------
    InputError
        An eigenvalue on the wrong side or within the margin, or ``M`` nearly
        singular.
    """
    eig = np.linalg.eigvals(M)
    margin = np.sqrt(np.finfo(float).eps) * np.linalg.norm(M, 2)
    side = "negative" if sign < 0 else "positive"
    if not np.all(sign * eig.real > margin):
        raise InputError(
            f"{name} must have eigenvalues with {side} real parts ({what}); got {eig} "
            f"(real parts within {margin:.3g} of zero count as marginal)",
            argument=name,
        )
    cond = condition_number(M)
    if not cond <= MAX_CONDITION:
        raise InputError(
            f"{name} is nearly singular (condition number {cond:.3g} > {MAX_CONDITION:.3g}); "
            f"{what}",
            argument=name,
        )
    return eig

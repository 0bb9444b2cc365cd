"""Argument checking shared by the specification classes.

Each helper converts an argument to a float ndarray and raises a typed
:class:`~eidmrc_toolbox.errors.InputError` naming the argument when it does not
fit, so no user ever sees a bare numpy traceback for a wrong shape.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .errors import DimensionError, InputError

__all__ = [
    "as_matrix",
    "as_positive_scalar",
    "as_vector",
    "check_callable",
    "frozen_array",
]


def frozen_array(a: np.ndarray) -> np.ndarray:
    """Return a read-only float copy of ``a`` (specifications are immutable)."""
    out = np.array(a, dtype=float, copy=True)
    out.setflags(write=False)
    return out


def _to_float_array(name: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"{name} must be numeric array-like; got {type(value).__name__}",
            argument=name,
        ) from exc
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must have finite entries (no NaN or inf)", argument=name)
    return arr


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

    Raises
    ------
    InputError
        Non-numeric or non-finite entries.
    DimensionError
        Wrong number of dimensions or wrong shape.
    """
    arr = _to_float_array(name, value)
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
        Non-numeric or non-finite entries.
    DimensionError
        ``value`` is not a vector or does not have ``size`` entries.
    """
    arr = _to_float_array(name, value)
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
        The scalar; anything ``float()`` accepts except a bool.
    allow_zero : bool
        Accept zero as well (non-negative instead of strictly positive).

    Returns
    -------
    float
        ``value`` converted to a Python float.

    Raises
    ------
    InputError
        ``value`` is a bool, not convertible to float, not finite, negative,
        or zero when ``allow_zero`` is false.
    """
    if isinstance(value, bool):
        raise InputError(f"{name} must be a real number; got a bool", argument=name)
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"{name} must be a real number; got {type(value).__name__}", argument=name
        ) from exc
    if not np.isfinite(x):
        raise InputError(f"{name} must be finite; got {x}", argument=name)
    if x < 0 or (x == 0 and not allow_zero):
        bound = "non-negative" if allow_zero else "positive"
        raise InputError(f"{name} must be {bound}; got {x}", argument=name)
    return x


def check_callable(name: str, value: Any) -> Callable:
    """Raise :class:`InputError` unless ``value`` is callable.

    Parameters
    ----------
    name : str
        Argument name used in error messages.
    value : object
        The object to check.

    Returns
    -------
    callable
        ``value`` itself, unchanged.

    Raises
    ------
    InputError
        ``value`` is not callable.
    """
    if not callable(value):
        raise InputError(f"{name} must be callable; got {type(value).__name__}", argument=name)
    return value

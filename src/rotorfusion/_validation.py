"""Input checks at the public boundary.

Each helper converts its argument to a float array and raises a ``TypeError`` (wrong kind of
data) or ``ValueError`` (wrong shape or value) whose message names the argument, states what was
expected and what was received. They never use ``assert``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.floating[Any]]


def as_float_array(x: Any, name: str, *, dtype: Any = np.float64) -> FloatArray:
    """Convert ``x`` to a float array, rejecting strings, objects, booleans and complex values."""
    if isinstance(x, (str, bytes)):
        raise TypeError(f"{name} must be a numeric array, got {type(x).__name__}")
    try:
        arr = np.asarray(x)
    except (ValueError, TypeError) as exc:  # ragged nested lists
        raise ValueError(f"{name} could not be read as a rectangular numeric array: {exc}") from exc
    if arr.dtype.kind not in "fiu":
        raise TypeError(
            f"{name} must hold real numbers (float or int), got an array of dtype {arr.dtype}"
        )
    return np.asarray(arr, dtype=dtype)


def check_last_axis(x: Any, name: str, size: int, *, dtype: Any = np.float64) -> FloatArray:
    """Return ``x`` as a float array of shape ``(..., size)``."""
    arr = as_float_array(x, name, dtype=dtype)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got shape {arr.shape}")
    return arr


def check_vectors(x: Any, name: str, *, dtype: Any = np.float64) -> FloatArray:
    """Return ``x`` as a float array of 3-vectors, shape ``(..., 3)``."""
    return check_last_axis(x, name, 3, dtype=dtype)


def check_quaternions(q: Any, name: str, *, dtype: Any = np.float64) -> FloatArray:
    """Return ``q`` as a float array of scalar-first quaternions, shape ``(..., 4)``."""
    return check_last_axis(q, name, 4, dtype=dtype)


def check_samples(
    x: Any, name: str, n: int | None = None, *, dtype: Any = np.float64
) -> FloatArray:
    """Return ``x`` as a ``(N, 3)`` sample array, optionally with exactly ``n`` rows."""
    arr = check_vectors(x, name, dtype=dtype)
    if arr.ndim != 2:
        raise ValueError(f"{name} must have shape (N, 3), got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} must have {n} rows like gyr, got {arr.shape[0]}")
    return arr


def check_positive_finite(x: Any, name: str) -> float:
    """Return ``x`` as a positive finite float."""
    try:
        value = float(x)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a number, got {type(x).__name__}") from exc
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return value


def check_timestamps(t: Any, name: str, n: int) -> FloatArray:
    """Return ``t`` as a strictly increasing, finite ``(n,)`` array of seconds."""
    arr = as_float_array(t, name)
    if arr.ndim != 1:
        raise ValueError(f"{name} must have shape (N,), got shape {arr.shape}")
    if arr.shape[0] != n:
        raise ValueError(f"{name} must have {n} entries like gyr, got {arr.shape[0]}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"{name} must be finite; {name}[{bad[0]}] is {arr[bad[0]]}")
    if n > 1:
        bad = np.flatnonzero(arr[1:] <= arr[:-1])  # no np.diff: it overflows for huge spans
        if bad.size:
            i = int(bad[0]) + 1
            raise ValueError(
                f"{name} must be strictly increasing; {name}[{i}] = {arr[i]!r} does not exceed "
                f"{name}[{i - 1}] = {arr[i - 1]!r}"
            )
    return arr

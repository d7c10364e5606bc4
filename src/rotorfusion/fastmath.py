"""Fast approximations of Section 2.4: inverse square root and the rotation angle (eq. 19).

Both replace non-linear library calls by a few multiply–adds, as an MCU without an FPU needs.

Measured maximum relative errors of :func:`inv_sqrt` over float32 normal numbers (checked by the
test suite on a dense grid):

========================  ==============  ===============
method                    newton_steps=1  newton_steps=2
========================  ==============  ===============
``"quake"`` (0x5F3759DF)  1.752e-3        4.6e-6
``"moroz"`` (0x5F1FFFF9)  6.502e-4        6.34e-7
========================  ==============  ===============

For ``"moroz"`` the first step is Walczyk & Moroz's modified Newton step and later steps are
ordinary Newton steps.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _scalar, _scaling
from ._jit import kernel
from ._validation import FloatArray, as_float_array, check_quaternions

__all__ = ["BETA", "inv_sqrt", "rotation_angle", "rotation_axis"]

#: The paper's β of eq. (19).
BETA = 0.351

#: Below this norm of the vector part, relative to ``|q|``, the axis of :func:`rotation_axis` is
#: undefined.
AXIS_EPS = 1e-9
#: Axis returned near the identity.
DEFAULT_AXIS = (0.0, 0.0, 1.0)


@kernel
def _inv_sqrt_loop(x, method, newton_steps, out):  # type: ignore[no-untyped-def]
    for i in range(x.shape[0]):
        xi = x[i]
        if method == _scalar.ISQRT_QUAKE:
            y = _scalar.fast_inv_sqrt_quake(xi)
        else:
            y = _scalar.fast_inv_sqrt_moroz(xi)
        for _ in range(newton_steps - 1):
            y = y * (1.5 - 0.5 * xi * y * y)
        out[i] = y


def inv_sqrt(x: Any, *, newton_steps: int = 1, method: str = "quake") -> FloatArray:
    """Fast inverse square root ``1/sqrt(x)`` by the float32 bit trick, element-wise.

    Parameters
    ----------
    x : array_like
        Positive values, any shape. The initial guess is read from the float32 bit pattern, so
        values outside float32's normal range (about 1.2e-38 to 3.4e38) are not supported; zero,
        negative and non-finite values give meaningless results, as the bit trick does.
    newton_steps : int, default 1
        Newton–Raphson refinements (at least 1).
    method : {"quake", "moroz"}
        ``"quake"``: magic constant 0x5F3759DF and Newton's step; ``"moroz"``: Walczyk & Moroz
        (2021) magic 0x5F1FFFF9 and modified first step. Errors are tabulated in the module doc.

    Returns
    -------
    ndarray of float64, same shape as ``x``

    Examples
    --------
    >>> float(inv_sqrt(4.0)[()])
    0.49915357479239103
    """
    if method not in ("quake", "moroz"):
        raise ValueError(f"method must be 'quake' or 'moroz', got {method!r}")
    if not isinstance(newton_steps, (int, np.integer)) or isinstance(newton_steps, bool):
        raise TypeError(f"newton_steps must be an int, got {type(newton_steps).__name__}")
    if newton_steps < 1:
        raise ValueError(f"newton_steps must be at least 1, got {newton_steps}")
    arr = as_float_array(x, "x")
    flat = np.ascontiguousarray(arr.reshape(-1))
    out = np.empty_like(flat)
    _inv_sqrt_loop(flat, _scalar.ISQRT_METHODS[method], int(newton_steps), out)
    return out.reshape(arr.shape)


def rotation_angle(w: Any, *, beta: float = BETA) -> FloatArray:
    """Rotation angle ``θ ≈ 2 arccos(w)`` in ``[0, 2π]`` by the paper's eq. (19).

    ``θ ≈ (π − β w) sqrt(1 − w)`` for ``w ≥ 0`` and ``2π − (π + β w) sqrt(1 + w)`` otherwise. With
    β = 0.351 the largest error over ``w ∈ [−1, 1]`` is about 0.49° (the paper: below 0.5°); it is
    exact at w = −1, 0 and 1. ``|w| > 1`` (rounding) is clamped to ±1 instead of giving NaN.

    Parameters
    ----------
    w : array_like
        Scalar part of unit quaternions, any shape. For a stateful rotor ``w`` may be negative, and
        the angle then exceeds π (the rotor's continuous angle in ``[0, 2π]``).
    beta : float
        The residual-correction coefficient.

    Returns
    -------
    ndarray, same shape as ``w``, radians
    """
    w = np.clip(as_float_array(w, "w"), -1.0, 1.0)
    pos = (np.pi - beta * w) * np.sqrt(1.0 - w)
    neg = 2.0 * np.pi - (np.pi + beta * w) * np.sqrt(1.0 + w)
    return np.where(w >= 0.0, pos, neg)


def rotation_axis(q: Any) -> FloatArray:
    """Unit rotation axis ``v / |v|`` of quaternions (eq. 18), shape ``(..., 3)``.

    Computed from the vector part alone (not ``1/sqrt(1 − w²)``, which loses all precision near the
    identity). Where ``|v| <= AXIS_EPS |q|`` (also for a zero ``q``) the axis is undefined and
    :data:`DEFAULT_AXIS` is returned; a ``q`` with NaN or inf gives NaN. The axis follows the sign
    of ``q``: ``q`` and ``-q`` give opposite axes (and angles θ and 2π − θ from
    :func:`rotation_angle`), which describe the same rotation; ``c q`` gives the axis of ``q`` for
    any finite ``c > 0``, of any magnitude.
    """
    q = _scaling.scaled(check_quaternions(q, "q"))  # exact powers of two: |v| cannot overflow
    v = q[..., 1:]
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    safe = n > AXIS_EPS * np.linalg.norm(q, axis=-1, keepdims=True)
    axis = np.where(safe, _scaling.unit(v), np.asarray(DEFAULT_AXIS))
    axis[~np.isfinite(q).all(axis=-1)] = np.nan
    return axis

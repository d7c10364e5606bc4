"""Scale-safe norms: vectors brought to unit magnitude by a power of two before they are squared.

``np.linalg.norm`` squares the components, so it overflows for components above ~1e154 and
underflows below ~1e-154 (and loses digits into the subnormals from ~1e-162 on). Dividing a
vector by the power of two ``2**e`` nearest its largest component first brings every finite,
non-zero vector to a largest component in ``[1, 2)``; a power of two is exact, so for vectors of
ordinary magnitude the results are bit-identical to the unscaled formulas. (Scaling into ``[1, 2)``
rather than ``[0.5, 1)`` leaves unit vectors as they are: their subnormal components keep their
last bit.)

These helpers serve the public numpy functions. The compiled filter kernel keeps its unscaled
normalisations: it sees sensor-range values, where they are exact, and the scaling would cost
time on its critical path.
"""

from __future__ import annotations

import numpy as np

from ._validation import FloatArray


def _largest(v: FloatArray) -> FloatArray:
    """``max |v_i|`` along the last axis, shape ``(...)``; NaN if a component is NaN."""
    a = np.abs(v)
    m = a[..., 0]
    for i in range(1, v.shape[-1]):  # column by column: much faster than np.max on a short axis
        m = np.maximum(m, a[..., i])
    return m


def _sqrt_sum_squares(v: FloatArray) -> FloatArray:
    """``sqrt(v_0² + v_1² + ...)`` along the last axis, summed in order as ``np.linalg.norm`` does."""
    total = v[..., 0] * v[..., 0]
    for i in range(1, v.shape[-1]):
        total = total + v[..., i] * v[..., i]
    return np.sqrt(total)


def exponent(v: FloatArray) -> np.ndarray:
    """``e`` with ``max|v| * 2**-e`` in ``[1, 2)``, shape ``(...)``; 0 for non-finite rows."""
    largest = _largest(v)
    return np.where(np.isfinite(largest), np.frexp(largest)[1] - 1, 0)


def scaled(v: FloatArray) -> FloatArray:
    """``v * 2**-e`` along the last axis (same direction, largest component in ``[1, 2)``).

    Zero rows stay zero and rows with NaN or infinity keep them.
    """
    return np.ldexp(v, -exponent(v)[..., None])


#: Sums of squares in ``[SUM_SQUARES_LOW, SUM_SQUARES_HIGH]`` need no scaling: none of the
#: squares overflowed, and a square lost to underflow (below 2**-1022) is below 2**-75 of the sum.
SUM_SQUARES_LOW = 2.0 ** -950
SUM_SQUARES_HIGH = float(np.finfo(np.float64).max)


def _sum_squares(v: FloatArray) -> tuple[FloatArray, np.ndarray]:
    """``sqrt(Σ v_i²)`` as it comes, and where it must be recomputed from the scaled ``v``."""
    with np.errstate(over="ignore", invalid="ignore"):
        total = v[..., 0] * v[..., 0]
        for i in range(1, v.shape[-1]):
            total = total + v[..., i] * v[..., i]
    extreme = ~((total >= SUM_SQUARES_LOW) & (total <= SUM_SQUARES_HIGH))  # NaN too
    return np.asarray(np.sqrt(total)), extreme  # an array even for one vector: rows are assigned


def norm(v: FloatArray) -> FloatArray:
    """Euclidean norm along the last axis, shape ``(...)``, without overflow or underflow.

    Accurate to rounding for every finite input; inf only where the norm itself exceeds the
    float64 range (components near 1e308). Rows of ordinary magnitude are not scaled (the
    same bits as ``np.linalg.norm``).
    """
    n, extreme = _sum_squares(v)
    if extreme.any():
        x = v[extreme]
        e = exponent(x)
        with np.errstate(over="ignore", invalid="ignore"):
            n[extreme] = np.ldexp(_sqrt_sum_squares(np.ldexp(x, -e[..., None])), e)
    return n[()]


def unit(v: FloatArray) -> FloatArray:
    """``v / |v|`` along the last axis for any finite non-zero ``v``; NaN for zero or non-finite rows.

    Rows of ordinary magnitude are not scaled (the same bits as ``v / np.linalg.norm(v)``).
    """
    n, extreme = _sum_squares(v)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = v / n[..., None]
    if extreme.any():
        s = scaled(v[extreme])
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # non-finite rows
            ns = _sqrt_sum_squares(s)
            us = s / ns[..., None]
        us[~np.isfinite(ns) | (ns == 0.0)] = np.nan
        out[extreme] = us
    return out

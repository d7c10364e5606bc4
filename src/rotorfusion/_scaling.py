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


def exponent(v: FloatArray) -> np.ndarray:
    """``e`` with ``max|v| * 2**-e`` in ``[1, 2)``, shape ``(..., 1)``; -1 for zero or non-finite rows."""
    return np.frexp(np.max(np.abs(v), axis=-1, keepdims=True))[1] - 1


def scaled(v: FloatArray) -> FloatArray:
    """``v * 2**-e`` along the last axis (same direction, largest component in ``[1, 2)``).

    Zero rows stay zero and rows with NaN or infinity keep them.
    """
    return np.ldexp(v, -exponent(v))


def norm(v: FloatArray) -> FloatArray:
    """Euclidean norm along the last axis, shape ``(...)``, without overflow or underflow.

    Accurate to rounding for every finite input; inf only where the norm itself exceeds the
    float64 range (components near 1e308).
    """
    e = exponent(v)
    with np.errstate(over="ignore"):
        return np.ldexp(np.linalg.norm(np.ldexp(v, -e), axis=-1), e[..., 0])


def unit(v: FloatArray) -> FloatArray:
    """``v / |v|`` along the last axis for any finite non-zero ``v``; NaN for zero or non-finite rows."""
    s = scaled(v)
    n = np.linalg.norm(s, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = s / n
    out[~np.isfinite(n[..., 0]) | (n[..., 0] == 0.0)] = np.nan
    return out

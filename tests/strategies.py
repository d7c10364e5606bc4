"""Hypothesis strategies shared by the tests: quaternions and vectors in batches of many shapes."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

#: Leading shapes every batch strategy draws from.
BATCH_SHAPES = ((), (1,), (4,), (2, 3))

_unit_interval = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False, width=64)


def _lift_short(q: np.ndarray, min_norm: float) -> np.ndarray:
    """Shift quaternions shorter than ``min_norm`` by (1, 0, 0, 0): their norm becomes > 0.9."""
    short = np.linalg.norm(q, axis=-1, keepdims=True) < min_norm
    return np.where(short, q + np.array([1.0, 0.0, 0.0, 0.0]), q)


def batch_shapes() -> st.SearchStrategy[tuple[int, ...]]:
    return st.sampled_from(BATCH_SHAPES)


def quaternion_arrays(shape: tuple[int, ...], *, min_norm: float = 0.1,
                      unit: bool = True) -> st.SearchStrategy[np.ndarray]:
    """Quaternions ``shape + (4,)`` with components in [-1, 1] and norm >= ``min_norm``.

    Draws shorter than ``min_norm`` (Hypothesis likes zeros) are shifted away from the origin
    rather than filtered out. With ``unit`` they are normalised (unit quaternions, both signs of
    w); otherwise they are returned as drawn, with norms between ``min_norm`` and about 2.
    """
    raw = hnp.arrays(np.float64, (*shape, 4), elements=_unit_interval).map(
        lambda q: _lift_short(q, min_norm)
    )
    if not unit:
        return raw
    return raw.map(lambda q: q / np.linalg.norm(q, axis=-1, keepdims=True))


def vector_arrays(shape: tuple[int, ...], *, scale: float = 10.0) -> st.SearchStrategy[np.ndarray]:
    """Vectors ``shape + (3,)`` with components in [-scale, scale]."""
    return hnp.arrays(np.float64, (*shape, 3), elements=_unit_interval).map(lambda v: scale * v)


_KINDS = {
    "unit": lambda shape: quaternion_arrays(shape),
    "raw": lambda shape: quaternion_arrays(shape, unit=False),
    "vector": lambda shape: vector_arrays(shape),
}


@st.composite
def batches(draw: st.DrawFn, *kinds: str) -> tuple[np.ndarray, ...]:
    """Arrays sharing one leading shape, one per kind.

    Kinds: ``"unit"`` (unit quaternions), ``"raw"`` (quaternions of norm 0.1 to 2) and
    ``"vector"`` (3-vectors). ``batches("unit", "vector")`` draws ``(q, v)``.
    """
    shape = draw(batch_shapes())
    return tuple(draw(_KINDS[kind](shape)) for kind in kinds)


def magnitudes(low: float = -300.0, high: float = 300.0) -> st.SearchStrategy[float]:
    """Positive scale factors ``10**k``, ``k`` uniform in ``[low, high]`` (log-uniform magnitudes)."""
    return st.floats(low, high, allow_nan=False, width=64).map(lambda k: float(10.0 ** k))


#: Any float64, including NaN, ±inf, subnormals and huge values: for bad-input fuzzing.
any_float = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True, width=64)


def wild_arrays(shape: tuple[int, ...]) -> st.SearchStrategy[np.ndarray]:
    """Float arrays of ``shape`` mixing ordinary values with NaN, inf, subnormals and huge ones."""
    ordinary = st.floats(-50.0, 50.0, allow_nan=False, width=64)
    return hnp.arrays(np.float64, shape, elements=st.one_of(ordinary, any_float))

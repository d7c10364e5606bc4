"""Shared argument handling of the vector-observation methods."""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import quaternion as quat
from .._validation import FloatArray, check_vectors
from ..conventions import Frame, frame_rotation


def prepare(acc: Any, mag: Any, frame: Any) -> tuple[FloatArray, FloatArray, tuple[int, ...],
                                                      FloatArray]:
    """Validate, broadcast and flatten ``acc`` and ``mag`` to ``(M, 3)``; the NWU→frame rotor."""
    a = check_vectors(acc, "acc")
    m = check_vectors(mag, "mag")
    try:
        shape = np.broadcast_shapes(a.shape, m.shape)
    except ValueError:
        raise ValueError(
            f"acc and mag must have broadcastable shapes, got {a.shape} and {m.shape}"
        ) from None
    a = np.ascontiguousarray(np.broadcast_to(a, shape).reshape(-1, 3))
    m = np.ascontiguousarray(np.broadcast_to(m, shape).reshape(-1, 3))
    return a, m, shape[:-1], frame_rotation(Frame.NWU, Frame.parse(frame))


def finish(q_nwu: FloatArray, shape: tuple[int, ...], frame_q: FloatArray) -> FloatArray:
    """Rotate NWU results into the requested frame and restore the leading shape."""
    if not np.array_equal(frame_q, [1.0, 0.0, 0.0, 0.0]):
        q_nwu = quat.multiply(frame_q, q_nwu)
    return q_nwu.reshape((*shape, 4))

"""Inclination from the accelerometer alone, for 6-axis sensors."""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import quaternion as quat
from .._validation import FloatArray, check_vectors
from ..conventions import Frame

__all__ = ["tilt"]


def tilt(acc: Any, *, frame: Any = "ENU") -> FloatArray:
    """Orientation with the measured inclination and zero heading (ZYX yaw = 0).

    Parameters
    ----------
    acc : array_like, shape (..., 3)
        Specific force in the sensor frame (reads +g along up at rest); any unit and any finite
        magnitude.
    frame : Frame or str, default "ENU"
        Earth frame of the result; the yaw of :func:`rotorfusion.quaternion.euler_from_quaternion`
        in that frame is zero.

    Returns
    -------
    ndarray, shape (..., 4)
        ``quaternion_from_euler([roll, pitch, 0])``; NaN where ``acc`` is zero or non-finite.
    """
    a = check_vectors(acc, "acc")
    f = Frame.parse(frame)
    # The earth z axis in sensor coordinates is (-sin p, sin r cos p, cos r cos p) for ZYX angles;
    # the accelerometer measures +up, which is +z in ENU/NWU and -z in NED.
    g = -a if f is Frame.NED else a
    roll = np.arctan2(g[..., 1], g[..., 2])
    pitch = np.arctan2(-g[..., 0], np.hypot(g[..., 1], g[..., 2]))
    q = quat.quaternion_from_euler(np.stack([roll, pitch, np.zeros_like(roll)], axis=-1))
    # the angles need no norm; a norm would overflow or underflow at extreme magnitudes
    q[~(np.isfinite(g).all(axis=-1) & (g != 0.0).any(axis=-1))] = np.nan
    return q

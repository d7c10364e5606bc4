"""Factored quaternion algorithm (Yun, Bachmann & McGhee 2008), one of the paper's comparisons.

The orientation is factored into elevation (pitch), roll and azimuth quaternions, each built
from half-angle formulas: ``q = q_azimuth ⊗ q_elevation ⊗ q_roll`` (ZYX). Each half-angle sine takes
the sign of its full-angle sine, so the result jumps to the other hemisphere when the azimuth
crosses ±180° (the discontinuity of the paper's Fig. 8).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _scaling
from .. import quaternion as quat
from .._validation import FloatArray
from ._common import finish, prepare

__all__ = ["fqa"]


def _half_angle(c: FloatArray, s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """cos(θ/2), sin(θ/2) from cos θ and sin θ, with sign(sin θ) and sign(0) = +1."""
    c = np.clip(c, -1.0, 1.0)
    return np.sqrt(0.5 * (1.0 + c)), np.where(s < 0.0, -1.0, 1.0) * np.sqrt(0.5 * (1.0 - c))


def fqa(acc: Any, mag: Any, *, frame: Any = "ENU") -> FloatArray:
    """Sensor-to-earth orientation by the factored quaternion algorithm.

    Parameters
    ----------
    acc, mag : array_like, shape (..., 3)
        Specific force (+g up at rest) and magnetic field in the sensor frame; any units and any
        finite magnitudes.
    frame : Frame or str, default "ENU"
        Earth frame of the result (computed in NWU and rotated).

    Returns
    -------
    ndarray, shape (..., 4)
        NaN where a vector is zero or non-finite, where the horizontal magnetic field vanishes
        (acc parallel to mag), and at pitch exactly ±90°, where roll is 0/0.
    """
    a, m, shape, frame_q = prepare(acc, mag, frame)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = _scaling.unit(a)  # any finite non-zero magnitude
        m = _scaling.unit(m)
        sin_p = -a[:, 0]  # elevation: the accelerometer reads (-sin p, sin r cos p, cos r cos p)
        cos_p = np.sqrt(np.clip(1.0 - sin_p * sin_p, 0.0, 1.0))
        sin_r = a[:, 1] / cos_p
        cos_r = a[:, 2] / cos_p
        ce, se = _half_angle(cos_p, sin_p)
        cr, sr = _half_angle(cos_r, sin_r)
        zero = np.zeros_like(ce)
        q_e = np.stack([ce, zero, se, zero], axis=-1)
        q_r = np.stack([cr, sr, zero, zero], axis=-1)
        q_tilt = quat.multiply(q_e, q_r)
        m_level = quat.rotate(q_tilt, m)  # the field with the tilt removed: Rz(-yaw) (N, 0, D)
        h = np.hypot(m_level[:, 0], m_level[:, 1])
        cos_y = m_level[:, 0] / h
        sin_y = -m_level[:, 1] / h
        ca, sa = _half_angle(cos_y, sin_y)
        q_a = np.stack([ca, zero, zero, sa], axis=-1)
        q = quat.multiply(q_a, q_tilt)
    bad = ~np.isfinite(q).all(axis=-1) | ~(h > 1e-6) | (cos_p == 0.0)
    q[bad] = np.nan
    return finish(q, shape, frame_q)

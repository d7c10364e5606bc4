"""Super-fast attitude from accelerometer and magnetometer (Wu et al. 2018), with its singularity.

SAAM writes the quaternion in closed form from the normalised readings ``a`` and ``m``
(``m_D = a·m``, ``m_N = sqrt(1 − m_D²)``). That closed form equals ``−4 m_N x q``, where
``q = (w, x, y, z)`` is the true sensor-to-NWU rotor, so its four components all vanish wherever
``x``, the north component of the rotor, is zero. That is a whole surface of attitudes: those
reached from "level, x axis north" by a rotation about any axis perpendicular to north. It holds
the sensor level and right way up (``a = (0, 0, 1)`` with specific force, as here and in the
paper's simulation) at every heading — the paper's "(0, 0, 0, 0) near axis (0, 0, 1)" — and
also, e.g., the sensor's x axis pointing north at any pitch. There the result is 0/0 and this
function returns NaN; near it the precision degrades like ``eps / (4 m_N |x|)``. It is not
patched into another method.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _scaling
from .._validation import FloatArray
from ._common import finish, prepare

__all__ = ["SINGULAR_EPS", "saam"]

#: Where the unnormalised SAAM quaternion is shorter than this (unit inputs), it is 0/0: NaN.
SINGULAR_EPS = 1e-8


def saam(acc: Any, mag: Any, *, frame: Any = "ENU") -> FloatArray:
    """Sensor-to-earth orientation by SAAM.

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
        NaN where a vector is zero or non-finite and at SAAM's singularity, where the
        unnormalised quaternion is shorter than :data:`SINGULAR_EPS` (the rotor's north
        component is zero, e.g. the sensor's z axis up; see the module docstring).
    """
    a, m, shape, frame_q = prepare(acc, mag, frame)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = _scaling.unit(a)  # any finite non-zero magnitude
        m = _scaling.unit(m)
        ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
        mx, my, mz = m[:, 0], m[:, 1], m[:, 2]
        m_d = ax * mx + ay * my + az * mz
        m_n = np.sqrt(np.clip(1.0 - m_d * m_d, 0.0, 1.0))
        q = np.stack(
            [
                -ay * (m_n + mx) + ax * my,
                (az - 1.0) * (m_n + mx) + ax * (m_d - mz),
                (az - 1.0) * my + ay * (m_d - mz),
                az * m_d - ax * m_n - mz,
            ],
            axis=-1,
        )
        norm = np.linalg.norm(q, axis=-1, keepdims=True)
        q = q / norm
    q[~(norm[:, 0] > SINGULAR_EPS)] = np.nan
    return finish(q, shape, frame_q)

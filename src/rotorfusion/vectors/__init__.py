"""Attitude from vector observations: accelerometer (and magnetometer) to a quaternion.

All functions take ``acc (..., 3)`` and ``mag (..., 3)`` in the sensor frame, the keyword
``frame`` (default ENU), and return sensor-to-earth quaternions ``(..., 4)``. The accelerometer
reads specific force (+g along up at rest). Degenerate samples give NaN, never an exception.

* :func:`dcm` — the paper's method (TRIAD + DCM rotor, eqs. 5–10), no singular axis.
* :func:`fqa` — factored quaternion algorithm (Yun et al. 2008).
* :func:`saam` — super-fast attitude (Wu et al. 2018), singular with the sensor's z axis up.
* :func:`tilt` — inclination only (heading zero), for 6-axis sensors.
"""

from .dcm import dcm
from .fqa import fqa
from .saam import saam
from .tilt import tilt

__all__ = ["dcm", "fqa", "saam", "tilt"]

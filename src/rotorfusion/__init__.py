"""rotorfusion: orientation from IMU/MARG sensors with the stateful rotor.

Conventions (see :mod:`rotorfusion.conventions`): scalar-first Hamilton quaternions,
sensor-to-earth orientations, ENU by default; gyroscope rad/s, accelerometer m/s²,
magnetometer µT, time s.
"""

from . import (
    batch,
    conventions,
    fastmath,
    io,
    metrics,
    perturb,
    quaternion,
    simulate,
    stateful,
    vectors,
)
from .conventions import Frame
from .filters import FilterParams, FusionResult, RotorFilter, fuse

__version__ = "0.1.0"

__all__ = [
    "FilterParams",
    "Frame",
    "FusionResult",
    "RotorFilter",
    "batch",
    "conventions",
    "fastmath",
    "fuse",
    "io",
    "metrics",
    "perturb",
    "quaternion",
    "simulate",
    "stateful",
    "vectors",
]

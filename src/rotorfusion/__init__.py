"""rotorfusion: orientation from IMU/MARG sensors with the stateful rotor.

Conventions (see :mod:`rotorfusion.conventions`): scalar-first Hamilton quaternions,
sensor-to-earth orientations, ENU by default; gyroscope rad/s, accelerometer m/s²,
magnetometer µT, time s.

The filter (``fuse``, ``RotorFilter``, ``FilterParams``) is imported with the package; the other
submodules (``rf.io``, ``rf.batch``, ``rf.metrics``, …) on first access, so that a script that
only filters does not pay for the file readers and the batch runner at start-up.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from . import conventions, quaternion, stateful, vectors
from .conventions import Frame
from .filters import FilterParams, FusionResult, RotorFilter, fuse

if TYPE_CHECKING:
    from . import batch, fastmath, io, metrics, perturb, simulate

__version__ = "0.1.0"

#: submodules imported on first attribute access (``rf.io``), not with the package
_LAZY = frozenset({"batch", "fastmath", "io", "metrics", "perturb", "simulate"})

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


def __getattr__(name: str) -> Any:
    """``rf.io`` and the other lazy submodules: imported here on first access."""
    if name in _LAZY:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | _LAZY)

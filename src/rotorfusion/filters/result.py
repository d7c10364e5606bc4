"""The result of a batch run: :class:`FusionResult` (orientations, flags and diagnostics)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validation import FloatArray
from ..conventions import Frame
from . import kernel as K

__all__ = ["FusionResult"]


@dataclass(frozen=True)
class FusionResult:
    """Output of :func:`fuse`.

    For a stack of S sensors (``gyr`` of shape (S, N, 3)) every array has a leading axis S and
    ``len()`` is S.

    Attributes
    ----------
    quat : ndarray (N, 4)
        Sensor-to-earth orientation in ``frame`` at every sample; NaN before the first valid
        measurement. float64, or float32 with ``fuse(..., dtype=np.float32)`` (as ``bias``
        and ``gate``).
    flags : ndarray (N,) uint8
        Per-sample diagnostics, a bit set of ``rotorfusion.filters.kernel.FLAG_*``: gyro invalid
        (state held), acc invalid (no correction), mag invalid (inclination-only correction),
        initialised at this sample, not yet initialised.
    frame : Frame
        Earth frame of ``quat``.
    bias : ndarray (N, 3)
        Gyro bias estimate after each sample, rad/s, sensor frame (zero unless estimated).
    gate : ndarray (N, 2)
        Inclination and heading gates after each sample, in [0, 1]: the fraction of the nominal
        correction applied (1 when gating is off or with a single blend). The separate
        corrections run once per ``kernel.CORRECTION_PERIOD`` (0.02 s); in between, the gates
        are those of their last run, and 0 for the heading where a sample has no usable field.
    mag_offset : ndarray (3,) or None
        The online hard-iron estimate at the end of the recording, µT, sensor frame (``mag``
        minus this is what the heading used), zeros while it was not applied
        (``FilterParams.hard_iron_tau``); (S, 3) for S sensors.
    """

    quat: FloatArray
    flags: np.ndarray
    frame: Frame
    bias: FloatArray
    gate: FloatArray
    mag_offset: FloatArray | None = None

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: the sample's sensors were all usable and the filter was initialised."""
        return (self.flags & K.FLAGS_INVALID) == 0

    def __len__(self) -> int:
        return int(self.quat.shape[0])


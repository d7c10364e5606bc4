"""The :class:`Recording`: one sensor's samples, as the CLI, the benchmarks and the evaluation pass them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validation import (
    FloatArray,
    check_positive_finite,
    check_quaternions,
    check_samples,
    check_timestamps,
)

__all__ = ["Recording"]


@dataclass(frozen=True)
class Recording:
    """Samples of one IMU/MARG sensor, with an optional reference orientation.

    Attributes
    ----------
    gyr : ndarray (N, 3)
        Body-frame angular rate, rad/s.
    acc : ndarray (N, 3)
        Specific force in the sensor frame, m/s² (+g along up at rest).
    mag : ndarray (N, 3) or None
        Magnetic field in the sensor frame, µT; None for a 6-axis recording.
    rate : float or None
        Sampling rate, Hz (exactly one of ``rate`` and ``timestamps`` is set).
    timestamps : ndarray (N,) or None
        Sample times, s, strictly increasing.
    ref_quat : ndarray (N, 4) or None
        Reference orientation (sensor-to-earth, ENU unless ``frame`` says otherwise),
        NaN rows where the reference was lost.
    movement : ndarray (N,) bool or None
        Samples that count in the error metric (BROAD's ``movement``).
    name : str
        A label (e.g. the trial name).
    frame : str
        Earth frame of ``ref_quat``.
    meta : dict
        Anything else the source file said (description, units, …).
    """

    gyr: FloatArray
    acc: FloatArray
    mag: FloatArray | None = None
    rate: float | None = None
    timestamps: FloatArray | None = None
    ref_quat: FloatArray | None = None
    movement: np.ndarray | None = None
    name: str = ""
    frame: str = "ENU"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        gyr = check_samples(self.gyr, "gyr")
        n = gyr.shape[0]
        object.__setattr__(self, "gyr", gyr)
        object.__setattr__(self, "acc", check_samples(self.acc, "acc", n))
        if self.mag is not None:
            object.__setattr__(self, "mag", check_samples(self.mag, "mag", n))
        if (self.rate is None) == (self.timestamps is None):
            raise ValueError("a Recording needs exactly one of rate (Hz) and timestamps (s)")
        if self.rate is not None:
            object.__setattr__(self, "rate", check_positive_finite(self.rate, "rate"))
        else:
            object.__setattr__(self, "timestamps",
                               check_timestamps(self.timestamps, "timestamps", n))
        if self.ref_quat is not None:
            ref = check_quaternions(self.ref_quat, "ref_quat")
            if ref.shape != (n, 4):
                raise ValueError(f"ref_quat must have shape ({n}, 4), got shape {ref.shape}")
            object.__setattr__(self, "ref_quat", ref)
        if self.movement is not None:
            mov = np.asarray(self.movement)
            if mov.shape != (n,):
                raise ValueError(f"movement must have shape ({n},), got shape {mov.shape}")
            object.__setattr__(self, "movement", mov.astype(bool))

    def __len__(self) -> int:
        return int(self.gyr.shape[0])

    @property
    def time(self) -> FloatArray:
        """Sample times (N,), s: ``timestamps``, or ``arange(N) / rate``."""
        if self.timestamps is not None:
            return self.timestamps
        assert self.rate is not None  # guaranteed by __post_init__
        return np.arange(len(self)) / self.rate

    @property
    def duration(self) -> float:
        """Time from the first to the last sample, s."""
        t = self.time
        return float(t[-1] - t[0]) if len(t) else 0.0

    def fuse_kwargs(self) -> dict[str, Any]:
        """``rate=`` or ``timestamps=`` for :func:`rotorfusion.fuse`."""
        if self.rate is not None:
            return {"rate": self.rate}
        return {"timestamps": self.timestamps}

    def slice(self, start: int | None = None, stop: int | None = None) -> Recording:
        """The samples ``start:stop`` as a new Recording."""
        s = slice(start, stop)

        def cut(x: Any) -> Any:
            return None if x is None else x[s]

        return Recording(gyr=self.gyr[s], acc=self.acc[s], mag=cut(self.mag), rate=self.rate,
                         timestamps=cut(self.timestamps), ref_quat=cut(self.ref_quat),
                         movement=cut(self.movement), name=self.name, frame=self.frame,
                         meta=dict(self.meta))

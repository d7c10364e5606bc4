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

__all__ = ["FLAG_HELD", "Recording", "fuse_recording"]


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
        Sample times, s, strictly increasing over the rows that are not ``held``.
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
    held : ndarray (N,) bool or None
        Rows whose time does not advance past every earlier row's (a repeated or backwards
        timestamp), kept with the time as read: :func:`fuse_recording` answers them with the
        orientation held from the row before, flagged :data:`FLAG_HELD`. None: no such rows.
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
    held: np.ndarray | None = None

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
            held = None
            if self.held is not None:
                held = np.asarray(self.held, dtype=bool)
                if held.shape != (n,):
                    raise ValueError(f"held must have shape ({n},), got shape {held.shape}")
                object.__setattr__(self, "held", held)
            t = np.asarray(self.timestamps, dtype=float)
            if held is not None and held.any():
                if t.shape != (n,):
                    raise ValueError(f"timestamps must have shape ({n},), got shape {t.shape}")
                check_timestamps(t[~held], "timestamps (of the rows not held)", int((~held).sum()))
                object.__setattr__(self, "timestamps", t)
            else:
                object.__setattr__(self, "timestamps", check_timestamps(t, "timestamps", n))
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
        """``rate=`` or ``timestamps=`` for :func:`rotorfusion.fuse` (no rows held; else see
        :func:`fuse_recording`)."""
        if self.held is not None and self.held.any():
            raise ValueError("the recording has held rows (their time does not advance): fuse it "
                             "with rotorfusion.io.fuse_recording")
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
                         meta=dict(self.meta), held=cut(self.held))


#: Output flag of a held row (its time did not advance): the orientation of the row before.
#: Above the filter's own 8 flag bits (``rotorfusion.filters.kernel.FLAG_*``).
FLAG_HELD = 256


def fuse_recording(rec: Recording, **kwargs: Any) -> Any:
    """:func:`rotorfusion.fuse` of a whole recording, one output row per row, held rows held.

    The rows that are not ``held`` are fused as they are; each held row gets the orientation
    of the row before it (NaN before the first fused row) and the flags :data:`FLAG_HELD` and
    ``FLAG_GYR_INVALID`` (the filter's "state held" bit), so ``valid`` is false. Without held
    rows this is ``fuse(rec.gyr, rec.acc, rec.mag, **rec.fuse_kwargs(), **kwargs)``.

    Parameters
    ----------
    rec : Recording
    **kwargs
        Passed to :func:`rotorfusion.fuse` (``params``, ``frame``, ``offline`` …).

    Returns
    -------
    FusionResult
        ``quat (N, 4)`` sensor-to-earth, ``flags (N,)`` (uint16 when rows are held).
    """
    import dataclasses

    from ..filters import fuse
    from ..filters import kernel as K

    held = rec.held
    if held is None or not held.any():
        return fuse(rec.gyr, rec.acc, rec.mag, **rec.fuse_kwargs(), **kwargs)
    keep = np.flatnonzero(~held)
    if keep.size == 0:
        raise ValueError("every row is held: the time never advances")
    t = np.asarray(rec.timestamps)[keep]
    res = fuse(rec.gyr[keep], rec.acc[keep], None if rec.mag is None else rec.mag[keep],
               timestamps=t, **kwargs)
    # each row takes the result of the last fused row at or before it
    src = np.searchsorted(keep, np.arange(len(rec)), side="right") - 1
    before = src < 0
    src = np.maximum(src, 0)
    out: dict[str, Any] = {}
    for f in dataclasses.fields(res):
        v = getattr(res, f.name)
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == keep.size:
            w = v[src]
            if f.name == "flags":
                # a held row: the state was held (the filter's "gyro invalid, state held" bit,
                # which makes it invalid) because its time did not advance
                w = w.astype(np.uint16)
                w[held] = FLAG_HELD | K.FLAG_GYR_INVALID | np.where(before[held], K.FLAG_UNINITIALIZED, 0)
            elif w.dtype.kind == "f":
                w[before] = np.nan
            out[f.name] = w
        else:
            out[f.name] = v
    return dataclasses.replace(res, **out)

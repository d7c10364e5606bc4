"""Perturbations of a recording: the conditions users meet that the developer trials lack.

Every function takes a :class:`rotorfusion.io.Recording` and returns a *new* Recording (the input
is never modified; arrays that change are new arrays), with the reference orientation
``ref_quat`` and the ``movement`` mask kept aligned with the samples. Each appends a short
description of itself to ``meta["perturbations"]`` (a tuple of str), so a result can say what was
done to its input.

======================  =====================================================================
function                what it does
======================  =====================================================================
add_gyro_bias           a constant gyroscope bias (°/s), on all axes or one
start_after_motion      cut the start: the filter begins in the middle of a motion
resample                a lower (or higher) sampling rate, anti-aliased, truth by SLERP
without_mag             the 6-axis recording (no magnetometer)
uncalibrate_mag         an uncalibrated magnetometer: isotropic scale and hard-iron offset
======================  =====================================================================

Used by ``benchmarks/generalise.py``; the simulator's recordings are perturbed the same way through
:meth:`rotorfusion.simulate.SimulatedRecording.to_recording`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from . import quaternion as quat
from ._validation import FloatArray, check_positive_finite
from .io.recording import Recording

__all__ = ["add_gyro_bias", "resample", "start_after_motion", "uncalibrate_mag", "without_mag"]

_AXES = {"x": 0, "y": 1, "z": 2}


def _check_recording(rec: Any) -> Recording:
    if not isinstance(rec, Recording):
        raise TypeError(f"rec must be a rotorfusion.io.Recording, got {type(rec).__name__}")
    return rec


def _with(rec: Recording, note: str, **changes: Any) -> Recording:
    """A copy of ``rec`` with ``changes`` and ``note`` appended to ``meta["perturbations"]``."""
    meta = dict(rec.meta)
    meta["perturbations"] = (*tuple(meta.get("perturbations", ())), note)
    return dataclasses.replace(rec, meta=meta, **changes)


def _finite_vector(x: Any, name: str) -> FloatArray:
    v = np.asarray(x, dtype=float)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ValueError(f"{name} must be 3 finite numbers, got {x!r}")
    return v


def add_gyro_bias(rec: Recording, bias_dps: Any, *, axis: int | str | None = None) -> Recording:
    """Add a constant bias to the gyroscope.

    Parameters
    ----------
    rec : Recording
        The recording; ``gyr`` in rad/s, sensor frame.
    bias_dps : float or array_like (3,)
        The bias, °/s, in the sensor frame: three components, or one number added to the axis
        ``axis`` only.
    axis : {0, 1, 2, "x", "y", "z"}, optional
        The sensor axis of a scalar ``bias_dps``; required with a scalar, refused with a vector.

    Returns
    -------
    Recording
        ``gyr + radians(bias)``; everything else unchanged.

    Raises
    ------
    ValueError
        If the bias is not finite, has the wrong shape, or ``axis`` is missing, unknown or given
        with a vector.

    Examples
    --------
    >>> rec = Recording(gyr=np.zeros((2, 3)), acc=np.ones((2, 3)), rate=100.0)
    >>> np.degrees(add_gyro_bias(rec, 2.0, axis="z").gyr[0]).round(12)
    array([0., 0., 2.])
    """
    rec = _check_recording(rec)
    b = np.asarray(bias_dps, dtype=float)
    if b.ndim == 0:
        if axis is None:
            raise ValueError("a scalar bias_dps needs axis= (0, 1, 2 or 'x', 'y', 'z')")
        if isinstance(axis, str):
            if axis.lower() not in _AXES:
                raise ValueError(f"axis must be 0, 1, 2, 'x', 'y' or 'z', got {axis!r}")
            k = _AXES[axis.lower()]
        elif isinstance(axis, (int, np.integer)) and not isinstance(axis, bool) and 0 <= axis <= 2:
            k = int(axis)
        else:
            raise ValueError(f"axis must be 0, 1, 2, 'x', 'y' or 'z', got {axis!r}")
        if not np.isfinite(b):
            raise ValueError(f"bias_dps must be finite, got {bias_dps!r}")
        vec: FloatArray = np.zeros(3)
        vec[k] = float(b)
    else:
        if axis is not None:
            raise ValueError("axis= is only for a scalar bias_dps; a 3-vector sets all axes")
        vec = _finite_vector(b, "bias_dps")
    return _with(rec, f"gyro bias {tuple(vec.tolist())} deg/s", gyr=rec.gyr + np.radians(vec))


def _motion_start(rec: Recording, threshold_dps: float, window_s: float) -> int | None:
    """Index of the first moving sample (see :func:`start_after_motion`), or None."""
    if rec.movement is not None:
        idx = np.flatnonzero(rec.movement)
        return int(idx[0]) if idx.size else None
    speed = np.linalg.norm(rec.gyr, axis=1)
    dt = 1.0 / rec.rate if rec.rate is not None else float(np.median(np.diff(rec.time)))
    width = max(1, round(window_s / dt))
    csum = np.concatenate([[0.0], np.cumsum(speed)])
    # causal moving average over the last `width` samples (fewer at the start)
    lo = np.maximum(np.arange(1, len(speed) + 1) - width, 0)
    avg = (csum[1:] - csum[lo]) / (np.arange(1, len(speed) + 1) - lo)
    idx = np.flatnonzero(avg > np.radians(threshold_dps))
    return int(idx[0]) if idx.size else None


def start_after_motion(rec: Recording, seconds: float = 10.0, *, threshold_dps: float = 10.0,
                       window_s: float = 0.1) -> Recording:
    """Cut the recording to begin ``seconds`` after the motion began.

    A filter then starts in the middle of a motion instead of from a rest. The first moving
    sample is the first where ``rec.movement`` is True (BROAD's mask); a recording without
    ``movement`` starts moving at the first sample where the causal moving average of ``|gyr|``
    over ``window_s`` seconds exceeds ``threshold_dps``. The result starts at the first sample
    whose time is at least ``seconds`` later.

    Parameters
    ----------
    rec : Recording
        The recording (``rate`` or ``timestamps``).
    seconds : float, default 10.0
        Time from the first moving sample to the new first sample, s (>= 0).
    threshold_dps : float, default 10.0
        Rate threshold of the motion detector without ``movement``, °/s.
    window_s : float, default 0.1
        Averaging window of the motion detector without ``movement``, s.

    Returns
    -------
    Recording
        ``rec.slice(k)``: all arrays (``ref_quat``, ``movement``, ``timestamps`` included) cut at
        the same sample ``k``; timestamps keep their values.

    Raises
    ------
    ValueError
        If ``seconds`` is negative or not finite, if no sample moves, or if fewer than two samples
        would remain.
    """
    rec = _check_recording(rec)
    seconds = float(seconds)
    if not np.isfinite(seconds) or seconds < 0:
        raise ValueError(f"seconds must be finite and >= 0, got {seconds!r}")
    threshold_dps = check_positive_finite(threshold_dps, "threshold_dps")
    window_s = check_positive_finite(window_s, "window_s")
    i0 = _motion_start(rec, threshold_dps, window_s)
    if i0 is None:
        raise ValueError(f"recording {rec.name!r} never moves (no movement sample, or |gyr| never "
                         f"exceeds {threshold_dps} deg/s)")
    t = rec.time
    # a small tolerance so that rounding of arange(N)/rate does not skip a sample
    k = int(np.searchsorted(t, t[i0] + seconds - 1e-9 * max(1.0, abs(t[i0]) + seconds)))
    if len(rec) - k < 2:
        raise ValueError(f"recording {rec.name!r} ends less than {seconds} s after its motion began")
    cut = rec.slice(k)
    return _with(cut, f"start {seconds} s after motion (sample {k})")


def _slerp_onto(ref: FloatArray, pos: FloatArray) -> FloatArray:
    """SLERP of the rows of ``ref`` (N, 4) at fractional indices ``pos`` (M,), NaN-aware."""
    n = ref.shape[0]
    i = np.clip(np.floor(pos).astype(np.int64), 0, n - 1)
    j = np.minimum(i + 1, n - 1)
    frac = np.clip(pos - i, 0.0, 1.0)
    exact = frac <= 1e-12
    q0 = ref[i]
    q1 = np.where(exact[:, None], q0, ref[j])
    # a sample whose neighbours are not both finite has no truth
    bad = np.asarray(~(np.isfinite(q0).all(axis=1) & np.isfinite(q1).all(axis=1)), dtype=bool)
    q0 = np.where(bad[:, None], 1.0, quat.normalize(np.where(bad[:, None], 1.0, q0)))
    q1 = np.where(bad[:, None], 1.0, quat.normalize(np.where(bad[:, None], 1.0, q1)))
    step = quat.multiply(quat.conjugate(q0), q1)
    step *= np.where(step[:, :1] < 0, -1.0, 1.0)  # the short way
    rotvec = quat.rotation_vector_from_quaternion(quat.normalize(step))
    out = quat.multiply(q0, quat.quaternion_from_rotation_vector(frac[:, None] * rotvec))
    out[bad] = np.nan
    return out


def resample(rec: Recording, up: int = 7, down: int = 40) -> Recording:
    """Resample to ``rate * up / down`` Hz: sensors anti-aliased, truth by SLERP.

    ``gyr``, ``acc`` and ``mag`` go through ``scipy.signal.resample_poly(x, up, down, axis=0,
    padtype="line")`` (a polyphase FIR low-pass; the ``"line"`` extension avoids the transients
    of zero padding at both ends). New sample ``k`` is at time ``k * down / (up * rate)`` from the
    first. ``ref_quat`` is interpolated onto the new times by spherical linear interpolation
    between the two neighbouring old samples (NaN where either neighbour is NaN; a new sample
    after the last old one, which ``ceil`` can add, holds the last truth), ``movement`` by the
    nearest old sample. For BROAD's 2000/7 Hz, the default 7/40 gives exactly 50 Hz.

    Parameters
    ----------
    rec : Recording
        A recording with a fixed ``rate`` (timestamped recordings are refused: a polyphase filter
        needs uniform samples).
    up, down : int
        Positive integers, the rational factor of the new rate.

    Returns
    -------
    Recording
        ``rate = rec.rate * up / down`` and ``ceil(N * up / down)`` samples.

    Raises
    ------
    ValueError
        If ``rec`` has timestamps instead of a rate, ``up``/``down`` are not positive integers, or
        fewer than two samples would result.
    ImportError
        If scipy is missing.
    """
    rec = _check_recording(rec)
    for name, v in (("up", up), ("down", down)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    if rec.rate is None:
        raise ValueError("resample needs a recording with a fixed rate, not timestamps")
    try:
        from scipy.signal import resample_poly
    except ImportError as exc:  # pragma: no cover - scipy is installed with the dev extra
        raise ImportError("rotorfusion.perturb.resample needs scipy: pip install scipy") from exc
    n = len(rec)
    m = -(-n * int(up) // int(down))
    if m < 2:
        raise ValueError(f"resampling {n} samples by {up}/{down} leaves fewer than two")

    def poly(x: FloatArray) -> FloatArray:
        y = np.asarray(resample_poly(x, int(up), int(down), axis=0, padtype="line"), dtype=float)
        return y[:m]

    pos = np.arange(m) * (int(down) / int(up))  # fractional old index of each new sample
    ref = None if rec.ref_quat is None else _slerp_onto(rec.ref_quat, pos)
    mov = None
    if rec.movement is not None:
        mov = rec.movement[np.clip(np.rint(pos).astype(np.int64), 0, n - 1)]
    return _with(rec, f"resampled {up}/{down}", gyr=poly(rec.gyr), acc=poly(rec.acc),
                 mag=None if rec.mag is None else poly(rec.mag), rate=rec.rate * up / down,
                 ref_quat=ref, movement=mov)


def without_mag(rec: Recording) -> Recording:
    """The 6-axis copy of ``rec`` (``mag = None``); its heading comes from the gyro alone.

    Examples
    --------
    >>> rec = Recording(gyr=np.zeros((2, 3)), acc=np.ones((2, 3)), mag=np.ones((2, 3)), rate=1.0)
    >>> without_mag(rec).mag is None
    True
    """
    rec = _check_recording(rec)
    return _with(rec, "without magnetometer", mag=None)


def uncalibrate_mag(rec: Recording, scale: float = 1.5,
                    hard_iron_ut: Any = (15.0, -10.0, 8.0)) -> Recording:
    """An uncalibrated magnetometer: ``scale * mag + hard_iron_ut``.

    Parameters
    ----------
    rec : Recording
        A 9-axis recording, ``mag`` in µT, sensor frame.
    scale : float, default 1.5
        Isotropic gain (soft iron without cross-coupling), > 0.
    hard_iron_ut : array_like (3,), default (15, -10, 8)
        Constant offset in the sensor frame, µT (a hard-iron field that turns with the sensor).

    Returns
    -------
    Recording
        The recording with the distorted ``mag``.

    Raises
    ------
    ValueError
        If ``rec`` has no magnetometer, ``scale`` is not positive and finite or the offset is
        not 3 finite numbers.
    """
    rec = _check_recording(rec)
    if rec.mag is None:
        raise ValueError("uncalibrate_mag needs a recording with a magnetometer")
    scale = check_positive_finite(scale, "scale")
    hard = _finite_vector(hard_iron_ut, "hard_iron_ut")
    return _with(rec, f"uncalibrated mag: scale {scale}, hard iron {tuple(hard.tolist())} uT",
                 mag=scale * rec.mag + hard)

"""The batch front end: :func:`fuse` over one recording or a stack of sensors.

It checks the arguments, derives the time steps and the initial state
(:mod:`.coefficients`) and hands the arrays to the engine (:func:`.engine.run_pass`,
:func:`.engine.run_stack`), or to the offline smoother (:func:`.offline.smooth`) with
``offline=True``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import FloatArray, as_float_array, check_samples
from ..conventions import Frame
from .coefficients import check_params, initial_state, initial_states, time_steps
from .engine import c_array, run_pass, run_stack
from .offline import smooth
from .params import FilterParams
from .result import FusionResult

__all__ = ["fuse"]


def fuse(
    gyr: Any,
    acc: Any,
    mag: Any = None,
    *,
    rate: float | None = None,
    timestamps: Any = None,
    params: FilterParams | None = None,
    frame: Frame | str = Frame.ENU,
    q0: Any = None,
    offline: bool = False,
    dtype: Any = np.float64,
) -> FusionResult:
    """Estimate the orientation along a whole recording with the stateful rotor filter.

    Parameters
    ----------
    gyr : array_like, shape (N, 3) or (S, N, 3)
        Body-frame angular rate, rad/s. With a leading axis S, the recordings of S independent
        sensors (same N), filtered in parallel, one sensor per thread; every sensor gives
        what it gives alone (the same flags, the numbers to rounding, ~1e-16).
    acc : array_like, shape (N, 3)
        Specific force in the sensor frame (+g up at rest), m/s² (any unit: only its direction
        is used).
    mag : array_like, shape (N, 3), optional
        Magnetic field in the sensor frame, µT (any unit). Without it (6-axis mode) the heading
        comes from the gyroscope alone and only the inclination is corrected; the first
        orientation then has yaw 0 in ``frame`` (sensor x towards east in ENU, north in NED and
        NWU).
        With S sensors, ``acc`` and ``mag`` have the shape of ``gyr``.
    rate : float, optional
        Sampling rate, Hz. Exactly one of ``rate`` and ``timestamps`` must be given.
    timestamps : array_like, shape (N,), optional
        Sample times, s, strictly increasing; the step of sample ``i > 0`` is
        ``t[i] − t[i−1]`` and that of sample 0 is ``t[1] − t[0]``. With S sensors, shape
        (N,) (shared) or (S, N) (one time base per sensor).
    params : FilterParams, optional
        Filter settings; ``FilterParams()`` by default (``FilterParams.offline_default()``
        with ``offline=True``).
    frame : Frame or str, default ENU
        Earth frame of the output (and of ``q0``).
    q0 : array_like, shape (4,), optional
        Initial orientation (sensor-to-earth in ``frame``). By default the filter starts from the
        first valid accelerometer/magnetometer rotor. It is the state *before* sample 0, whose
        gyro reading is integrated from it. With S sensors, shape (4,) (shared) or (S, 4).
    offline : bool, default False
        Non-causal smoothing with the whole recording (see :func:`rotorfusion.filters.offline`):
        a forward pass, a backward pass started from its final state (bias included), and a
        second forward pass started from the backward pass's bias; the two last passes are
        averaged on one hemisphere (stateful rotor). With the earth-frame low-pass on
        (``acc_lp_tau > 0``, the defaults; not :meth:`FilterParams.paper`) the three passes
        run again on the gyro less that bias, with the acc's direction replaced by a
        zero-phase estimate of gravity (the acc averaged in the gyro-only frame over a
        symmetric kernel of standard deviation ``acc_lp_tau``), and the result is turned to
        it; ``flags`` stay those of the passes over the acc as read. Needs a recording, not a
        stream.
    dtype : {np.float64, np.float32}, default float64
        Precision of the whole filter step, as an MCU's single-precision FPU would run it: the
        step is compiled with every constant in that type, the inputs are converted to it and
        the outputs have it (time steps and weights are derived in float64 first). The float32
        orientations stay within 0.05° of the float64 ones (``tests/test_speed_paths.py``, on a
        simulated motion); ``benchmarks/speed.py`` measures the change of the BROAD error and
        the speed.

    Returns
    -------
    FusionResult
        ``quat (N, 4)`` and per-sample ``flags``; one row per input row, in order (with S
        sensors, ``quat (S, N, 4)`` etc.).

    Raises
    ------
    ValueError, TypeError
        For malformed arguments (naming the argument). Bad *samples* (NaN, inf, zero vectors)
        never raise: they are skipped as documented in :class:`FusionResult` and flagged.

    Examples
    --------
    >>> import rotorfusion as rf
    >>> sim = rf.simulate.imu_from_trajectory(rf.simulate.hand_experiment(100.0), 100.0)
    >>> res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=100.0)
    >>> bool(np.degrees(rf.quaternion.angle_between(res.quat, sim.quat)).max() < 1.0)
    True
    """
    params = check_params(FilterParams.offline_default() if offline is True and params is None
                           else params)
    frame = Frame.parse(frame)
    dtype = _check_dtype(dtype)
    if not isinstance(offline, bool):
        raise TypeError(f"offline must be a bool, got {type(offline).__name__}")
    if (rate is None) == (timestamps is None):
        raise ValueError("give exactly one of rate (Hz) and timestamps (s)")
    g = as_float_array(gyr, "gyr", dtype=dtype)
    if g.ndim == 3:
        return _fuse_sensors(g, acc, mag, rate, timestamps, params, frame, q0, offline)
    g = check_samples(g, "gyr", dtype=dtype)
    n = g.shape[0]
    a = check_samples(acc, "acc", n, dtype=dtype)
    m = check_samples(mag, "mag", n, dtype=dtype) if mag is not None else None
    dt = time_steps(rate, timestamps, n, "timestamps")
    st = initial_state(q0, frame)
    if offline:
        return _as_dtype(smooth(g, a, m, dt, params, frame, st), dtype)
    return run_pass(g, a, m, dt, params, frame, st)


def _check_dtype(dtype: Any) -> np.dtype:
    try:
        dt = np.dtype(dtype)
    except TypeError as exc:
        raise TypeError(f"dtype must be np.float64 or np.float32, got {dtype!r}") from exc
    if dt not in (np.dtype(np.float64), np.dtype(np.float32)):
        raise ValueError(f"dtype must be np.float64 or np.float32, got {dt}")
    return dt


def _as_dtype(res: FusionResult, dtype: np.dtype) -> FusionResult:
    if res.quat.dtype == dtype:
        return res
    return FusionResult(quat=res.quat.astype(dtype), flags=res.flags, frame=res.frame,
                        bias=res.bias.astype(dtype), gate=res.gate.astype(dtype),
                        mag_offset=res.mag_offset)


def _check_stack(x: Any, name: str, shape: tuple[int, ...], dtype: np.dtype) -> FloatArray:
    arr = as_float_array(x, name, dtype=dtype)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape} like gyr (S sensors, N samples, 3), "
                         f"got shape {arr.shape}")
    return c_array(arr, dtype)


def _fuse_sensors(g: FloatArray, acc: Any, mag: Any, rate: Any, timestamps: Any,
                  params: FilterParams, frame: Frame, q0: Any, offline: bool) -> FusionResult:
    """:func:`fuse` for a stack of S sensors, ``g`` of shape (S, N, 3)."""
    dtype = g.dtype
    if g.shape[2] != 3:
        raise ValueError(f"gyr must have shape (N, 3) or (S, N, 3), got shape {g.shape}")
    ns, n = g.shape[0], g.shape[1]
    g = c_array(g, dtype)
    a = _check_stack(acc, "acc", g.shape, dtype)
    m = None if mag is None else _check_stack(mag, "mag", g.shape, dtype)
    if timestamps is not None and np.ndim(timestamps) == 2:
        t = as_float_array(timestamps, "timestamps")
        if t.shape != (ns, n):
            raise ValueError(f"timestamps must have shape ({n},) or ({ns}, {n}) for gyr of shape "
                             f"{g.shape}, got shape {t.shape}")
        dt = np.stack([time_steps(None, t[i], n, f"timestamps[{i}]") for i in range(ns)])
    else:
        dt = time_steps(rate, timestamps, n, "timestamps")[None, :]
    st = initial_states(q0, frame, ns)
    if offline:
        parts = [smooth(g[i], a[i], None if m is None else m[i], dt[i % dt.shape[0]], params,
                        frame, st[i]) for i in range(ns)]
        return _as_dtype(FusionResult(quat=np.stack([r.quat for r in parts]),
                                      flags=np.stack([r.flags for r in parts]), frame=frame,
                                      bias=np.stack([r.bias for r in parts]),
                                      gate=np.stack([r.gate for r in parts]),
                                      mag_offset=np.stack([np.zeros(3) if r.mag_offset is None
                                                           else r.mag_offset for r in parts])),
                         dtype)
    return run_stack(g, a, m, dt, params, frame, st)

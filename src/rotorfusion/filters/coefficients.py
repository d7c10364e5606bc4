"""What the kernel is given, derived once from the settings, the frame and the clock.

:func:`coefficients` turns :class:`~rotorfusion.filters.params.FilterParams` and the output frame
into the kernel's coefficient vector (``kernel.C_*`` entries: rates as 1/τ, angles in rad,
switches as 0/1); :func:`measurement_weight` gives the blend weights ``1 − exp(−dt/τ)`` of the
measured rotors for each time step; :func:`time_steps` the steps, s, from a rate or
timestamps; :func:`initial_state` the state vector (``kernel.S_*``) before the first sample.
Nothing here runs the filter: the engine (:mod:`rotorfusion.filters.engine`) takes these arrays.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import Any

import numpy as np

from .. import quaternion as quat
from .._scalar import ISQRT_METHODS
from .._validation import FloatArray, check_positive_finite, check_quaternions, check_timestamps
from ..conventions import Frame, change_frame, frame_rotation
from . import kernel as K
from .params import GYRO_ROTORS, FilterParams

__all__ = ["check_params", "coefficients", "initial_state", "initial_states", "mag_offset_of",
           "measurement_weight", "time_steps", "yaw_zero_rotor"]


def check_params(params: Any) -> FilterParams:
    """``params``, or ``FilterParams()`` for None; ``TypeError`` for anything else."""
    if params is None:
        return FilterParams()
    if not isinstance(params, FilterParams):
        raise TypeError(f"params must be a FilterParams, got {type(params).__name__}")
    return params


def coefficients(params: FilterParams, frame: Frame, has_mag: bool) -> np.ndarray:
    """The kernel's coefficient vector, derived once from the parameters (``C_*`` indices).

    A fresh copy of a remembered vector: deriving it (the frame rotation above all) costs about
    as much as filtering five thousand samples, which short recordings would feel.

    Parameters
    ----------
    params : FilterParams
        The settings (units as documented there).
    frame : Frame
        Earth frame of the output: its rotation from the kernel's NWU is stored.
    has_mag : bool
        Whether the samples have a magnetometer (9-axis) or not (6-axis).

    Returns
    -------
    ndarray (kernel.NCOEF,) float64
        A writeable copy.
    """
    return _coefficients_cached(params, frame, has_mag).copy()


@functools.lru_cache(maxsize=64)
def _coefficients_cached(params: FilterParams, frame: Frame, has_mag: bool) -> np.ndarray:
    """:func:`coefficients`, remembered (read-only: callers take a copy)."""
    cf = np.zeros(K.NCOEF)
    cf[K.C_ISQRT] = ISQRT_METHODS[params.inv_sqrt]
    cf[K.C_ROTOR] = GYRO_ROTORS[params.gyro_rotor]
    cf[K.C_STATEFUL] = 1.0 if params.stateful else 0.0
    cf[K.C_HAS_MAG] = 1.0 if has_mag else 0.0
    cf[K.C_FW:K.C_FZ + 1] = frame_rotation(Frame.NWU, frame)
    cf[K.C_SPLIT] = 0.0 if params.tau_heading is None else 1.0
    cf[K.C_REST] = 1.0 if params.rest_bias else 0.0
    cf[K.C_REST_LP] = 1.0 / params.rest_filter_tau
    cf[K.C_REST_GYR2] = np.radians(params.rest_gyr_dps) ** 2
    cf[K.C_REST_ACC2] = params.rest_acc**2
    cf[K.C_REST_MIN_T] = params.rest_min_s
    cf[K.C_BIAS_REST] = 1.0 / params.bias_tau_rest
    cf[K.C_BIAS_KI] = 1.0 / params.bias_tau_motion**2
    cf[K.C_BIAS_CLIP] = np.radians(params.bias_clip_dps)
    # the gates take 1 / tolerance (a product per gate instead of a test and a division)
    cf[K.C_ACC_ITOL] = 0.0 if params.acc_tol == 0 else 1.0 / params.acc_tol
    cf[K.C_MAG_ITOL] = 0.0 if params.mag_norm_tol == 0 else 1.0 / params.mag_norm_tol
    cf[K.C_DIP_ITOL] = 0.0 if params.dip_tol == 0 else 1.0 / params.dip_tol
    cf[K.C_MAG_REF_LP] = 1.0 / params.mag_ref_tau
    cf[K.C_MAG_REJ_T] = params.mag_reject_s
    cf[K.C_ACC_LP] = 0.0 if params.acc_lp_tau == 0 else 1.0 / params.acc_lp_tau
    cf[K.C_GAP] = params.gap_s
    cf[K.C_GYR_RANGE] = np.radians(params.gyr_range_dps)
    cf[K.C_ACC_RANGE] = params.acc_range
    cf[K.C_SCALED] = float(math.isfinite(params.gyr_range_dps) or math.isfinite(params.acc_range))
    cf[K.C_FRAME] = K.frame_code(cf[K.C_FW:K.C_FZ + 1])
    # yaw 0 of the output frame before any heading is known (6-axis start): the DCM rotor with
    # sensor x as north, turned about the vertical to where the output frame's yaw 0 points
    cf[K.C_YAW_W], cf[K.C_YAW_Z] = yaw_zero_rotor(frame)
    # the bias in motion is learned through the inclination correction (time constant tau)
    cf[K.C_BIAS_LP] = 1.0 / params.tau
    cf[K.C_HARD] = 0.0 if params.hard_iron_tau is None else 1.0 / params.hard_iron_tau
    cf.flags.writeable = False
    return cf


def yaw_zero_rotor(frame: Frame) -> tuple[float, float]:
    """(w, z) of the NWU rotation about up that turns "sensor x to north" into yaw 0 of
    ``frame`` (ENU: x to east, a turn by −90°; NED and NWU: x to north already)."""
    if frame == Frame.ENU:
        return math.sqrt(0.5), -math.sqrt(0.5)
    return 1.0, 0.0


def _weight(tau: float, dt: np.ndarray) -> np.ndarray:
    """``1 − exp(−dt/τ)`` computed as ``-expm1(-dt/τ)``: exact even when α ≈ 1."""
    return np.zeros_like(dt) if math.isinf(tau) else -np.expm1(-dt / tau)


def measurement_weight(params: FilterParams, dt: np.ndarray) -> np.ndarray:
    """``(k, kh)`` rows, one per entry of ``dt`` (s): the weights of the measured rotors, the
    inclination's and the heading's (``1 − α`` with ``α = exp(−dt/τ)``, eq. 16); shape
    ``(*dt.shape, 2)``."""
    if params.alpha is not None:
        k = np.full_like(dt, 1.0 - params.alpha)
    else:
        k = _weight(params.tau, dt)
    kh = k if params.tau_heading is None else _weight(params.tau_heading, dt)
    return np.ascontiguousarray(np.stack([k, kh], axis=-1))


def initial_state(q0: Any, frame: Frame) -> np.ndarray:
    """The state vector (``kernel.NSTATE``,) before sample 0: the identity, not initialised
    (the first valid measurement initialises it), or ``q0`` (4,), sensor-to-earth in
    ``frame``, normalised and marked initialised. ``ValueError`` for a malformed ``q0``."""
    st = np.zeros(K.NSTATE)
    st[K.S_QW] = 1.0
    if q0 is not None:
        q = check_quaternions(q0, "q0")
        if q.shape != (4,):
            raise ValueError(f"q0 must have shape (4,), got shape {q.shape}")
        if not np.isfinite(q).all() or not np.linalg.norm(q) > 0:
            raise ValueError(f"q0 must be a finite non-zero quaternion, got {q}")
        st[K.S_QW:K.S_QZ + 1] = change_frame(quat.normalize(q), frame, Frame.NWU)
        st[K.S_INIT] = 1.0
    return st


def initial_states(q0: Any, frame: Frame, ns: int) -> np.ndarray:
    """(S, NSTATE) initial states: from no ``q0``, one ``q0`` (4,) or one per sensor (S, 4)."""
    if q0 is not None and np.ndim(q0) == 2:
        q = check_quaternions(q0, "q0")
        if q.shape != (ns, 4):
            raise ValueError(f"q0 must have shape (4,) or ({ns}, 4), got shape {q.shape}")
        return np.stack([initial_state(q[i], frame) for i in range(ns)])
    return np.tile(initial_state(q0, frame), (ns, 1))


def time_steps(rate: Any, timestamps: Any, n: int, name: str) -> np.ndarray:
    """The kernel's ``dt``: one entry for a rate, else one per sample (float64, s)."""
    if rate is not None:
        hz = check_positive_finite(rate, "rate")
        if hz < 1.0:  # a step given as the rate (rate=0.01 for 100 Hz) makes every step a gap
            warnings.warn(f"rate={hz:g} Hz is below 1 Hz: rate is in Hz, not the time step in s "
                          f"(for steps of {hz:g} s pass rate={1.0 / hz:g})", UserWarning, stacklevel=3)
        return np.array([1.0 / hz])
    t = check_timestamps(timestamps, name, n)
    if n == 1:
        raise ValueError(f"{name} needs at least 2 samples to define a time step")
    dt = np.empty(n)
    if n:
        dt[1:] = np.diff(t)
        dt[0] = dt[1] if n > 1 else 0.0
    return dt


def mag_offset_of(st: np.ndarray) -> FloatArray:
    """The applied hard-iron estimate of a state vector (or (S, NSTATE) states), µT."""
    h = st[..., K.S_HX:K.S_HZ + 1] * st[..., K.S_HS, None]
    return np.where(st[..., K.S_HOK, None] != 0, h, 0.0).astype(np.float64)

"""The stateful rotor complementary filter: streaming (:class:`RotorFilter`) and batch (:func:`fuse`).

Per sample, with body rate ω (rad/s), specific force a, field m and time step dt:

1. gyro rotor ``q_ω`` from ``ω dt`` (eqs. 11–12);
2. prediction ``p = q ⊗ q_ω`` (the right product for body-frame rates; eq. (14) as printed,
   ``q_ω ⊗ q``, is wrong for a sensor-to-earth state);
3. measured rotor ``s = dcm(a, m)`` made stateful against ``p`` (eqs. 3–4, 5–10);
4. ``q = normalize(α p + (1 − α) s)`` (eq. 16) with ``α = exp(−dt/τ)``.

Both entry points run the same compiled step (:mod:`rotorfusion.filters.kernel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import quaternion as quat
from .._scalar import ISQRT_METHODS
from .._validation import (
    FloatArray,
    check_positive_finite,
    check_quaternions,
    check_samples,
    check_timestamps,
    check_vectors,
)
from ..conventions import Frame, change_frame, frame_rotation
from . import kernel as K
from .params import GYRO_ROTORS, FilterParams

__all__ = ["FusionResult", "RotorFilter", "fuse"]


@dataclass(frozen=True)
class FusionResult:
    """Output of :func:`fuse`.

    Attributes
    ----------
    quat : ndarray (N, 4)
        Sensor-to-earth orientation in ``frame`` at every sample; NaN before the first valid
        measurement.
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
        correction applied (1 when gating is off or with a single blend).
    """

    quat: FloatArray
    flags: np.ndarray
    frame: Frame
    bias: FloatArray
    gate: FloatArray

    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: the sample's sensors were all usable and the filter was initialised."""
        return (self.flags & K.FLAGS_INVALID) == 0

    def __len__(self) -> int:
        return int(self.quat.shape[0])


def _coefficients(params: FilterParams, frame: Frame, has_mag: bool) -> np.ndarray:
    """The kernel's coefficient vector, derived once from the parameters (``C_*`` indices)."""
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
    cf[K.C_ACC_TOL] = params.acc_tol
    cf[K.C_MAG_TOL] = params.mag_norm_tol
    cf[K.C_DIP_TOL] = params.dip_tol
    cf[K.C_MAG_REF_LP] = 1.0 / params.mag_ref_tau
    cf[K.C_MAG_REJ_T] = params.mag_reject_s
    cf[K.C_ACC_LP] = 0.0 if params.acc_lp_tau == 0 else 1.0 / params.acc_lp_tau
    cf[K.C_GAP] = params.gap_s
    cf[K.C_GYR_RANGE] = np.radians(params.gyr_range_dps)
    cf[K.C_ACC_RANGE] = params.acc_range
    return cf


def _weight(tau: float, dt: np.ndarray) -> np.ndarray:
    """``1 − exp(−dt/τ)`` computed as ``-expm1(-dt/τ)``: exact even when α ≈ 1."""
    return np.zeros_like(dt) if math.isinf(tau) else -np.expm1(-dt / tau)


def _measurement_weight(params: FilterParams, dt: np.ndarray) -> np.ndarray:
    """``(k, kh)`` rows, one per entry of ``dt``: the weights of the measured rotors."""
    if params.alpha is not None:
        k = np.full_like(dt, 1.0 - params.alpha)
    else:
        k = _weight(params.tau, dt)
    kh = k if params.tau_heading is None else _weight(params.tau_heading, dt)
    return np.ascontiguousarray(np.stack([k, kh], axis=-1))


def _initial_state(q0: Any, frame: Frame) -> np.ndarray:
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


def _check_params(params: Any) -> FilterParams:
    if params is None:
        return FilterParams()
    if not isinstance(params, FilterParams):
        raise TypeError(f"params must be a FilterParams, got {type(params).__name__}")
    return params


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
) -> FusionResult:
    """Estimate the orientation along a whole recording with the stateful rotor filter.

    Parameters
    ----------
    gyr : array_like, shape (N, 3)
        Body-frame angular rate, rad/s.
    acc : array_like, shape (N, 3)
        Specific force in the sensor frame (+g up at rest), m/s² (any unit: only its direction
        is used).
    mag : array_like, shape (N, 3), optional
        Magnetic field in the sensor frame, µT (any unit). Without it (6-axis mode) the heading
        comes from the gyroscope alone and only the inclination is corrected.
    rate : float, optional
        Sampling rate, Hz. Exactly one of ``rate`` and ``timestamps`` must be given.
    timestamps : array_like, shape (N,), optional
        Sample times, s, strictly increasing; the step of sample ``i > 0`` is
        ``t[i] − t[i−1]`` and that of sample 0 is ``t[1] − t[0]``.
    params : FilterParams, optional
        Filter settings; ``FilterParams()`` by default (``FilterParams.offline_default()``
        with ``offline=True``).
    frame : Frame or str, default ENU
        Earth frame of the output (and of ``q0``).
    q0 : array_like, shape (4,), optional
        Initial orientation (sensor-to-earth in ``frame``). By default the filter starts from the
        first valid accelerometer/magnetometer rotor. It is the state *before* sample 0, whose
        gyro reading is integrated from it.
    offline : bool, default False
        Non-causal smoothing with the whole recording (see :func:`rotorfusion.filters.offline`):
        a forward pass, a backward pass started from its final state (bias included), and a
        second forward pass started from the backward pass's bias; the two last passes are
        averaged on one hemisphere (stateful rotor). Needs a recording, not a stream.

    Returns
    -------
    FusionResult
        ``quat (N, 4)`` and per-sample ``flags``; one row per input row, in order.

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
    params = _check_params(FilterParams.offline_default() if offline is True and params is None
                           else params)
    frame = Frame.parse(frame)
    g = check_samples(gyr, "gyr")
    n = g.shape[0]
    a = check_samples(acc, "acc", n)
    m = check_samples(mag, "mag", n) if mag is not None else None
    if (rate is None) == (timestamps is None):
        raise ValueError("give exactly one of rate (Hz) and timestamps (s)")
    if rate is not None:
        dt = np.array([1.0 / check_positive_finite(rate, "rate")])
    else:
        t = check_timestamps(timestamps, "timestamps", n)
        if n == 1:
            raise ValueError("timestamps needs at least 2 samples to define a time step")
        dt = np.empty(n)
        if n:
            dt[1:] = np.diff(t)
            dt[0] = dt[1] if n > 1 else 0.0
    if not isinstance(offline, bool):
        raise TypeError(f"offline must be a bool, got {type(offline).__name__}")
    st = _initial_state(q0, frame)
    if offline:
        from .offline import smooth

        return smooth(g, a, m, dt, params, frame, st)
    return run_pass(g, a, m, dt, params, frame, st)


def run_pass(g: FloatArray, a: FloatArray, m: FloatArray | None, dt: np.ndarray,
             params: FilterParams, frame: Frame, st: np.ndarray) -> FusionResult:
    """One causal pass of the compiled filter over validated arrays; ``st`` is updated in place."""
    n = g.shape[0]
    k = _measurement_weight(params, dt)
    cf = _coefficients(params, frame, m is not None)
    out_q = np.empty((n, 4))
    out_flags = np.empty(n, dtype=np.uint8)
    out_bias = np.empty((n, 3))
    out_gate = np.empty((n, 2))
    mm = np.zeros((1, 3)) if m is None else np.ascontiguousarray(m)
    K.run(np.ascontiguousarray(g), np.ascontiguousarray(a), mm, dt, k, cf, st, out_q,
          out_flags, out_bias, out_gate)
    return FusionResult(quat=out_q, flags=out_flags, frame=frame, bias=out_bias, gate=out_gate)


class RotorFilter:
    """The stateful rotor filter, one sample at a time (for live streams).

    Parameters
    ----------
    params : FilterParams, optional
        Filter settings; ``FilterParams()`` by default.
    rate : float, optional
        Sampling rate, Hz; then ``update`` may omit ``dt``.
    frame : Frame or str, default ENU
        Earth frame of the output and of ``q0``.
    q0 : array_like (4,), optional
        Initial orientation; by default the first valid measurement initialises the filter.

    Examples
    --------
    >>> f = RotorFilter(rate=100.0)
    >>> q = f.update([0.0, 0.0, 0.1], [0.0, 0.0, 9.81], [0.0, 20.0, -40.0])
    >>> q.round(6)
    array([1., 0., 0., 0.])
    """

    def __init__(self, params: FilterParams | None = None, *, rate: float | None = None,
                 frame: Frame | str = Frame.ENU, q0: Any = None) -> None:
        self._params = _check_params(params)
        self._frame = Frame.parse(frame)
        self._dt = None if rate is None else 1.0 / check_positive_finite(rate, "rate")
        self._st = _initial_state(q0, self._frame)
        self._cf = {has: _coefficients(self._params, self._frame, has) for has in (True, False)}
        self._k_cache: tuple[float, np.ndarray] | None = None
        self._out = np.empty((1, 4))
        self._flags = np.zeros(1, dtype=np.uint8)
        self._nomag = np.zeros((1, 3))
        self._nodiag = np.zeros((0, 3))
        self._nogate = np.zeros((0, 2))

    @property
    def params(self) -> FilterParams:
        """The filter settings."""
        return self._params

    @property
    def frame(self) -> Frame:
        """Earth frame of the output."""
        return self._frame

    @property
    def quat(self) -> FloatArray:
        """Current orientation (4,), sensor-to-earth in :attr:`frame`; NaN before initialisation."""
        if self._st[K.S_INIT] == 0.0:
            return np.full(4, np.nan)
        return change_frame(self._st[:4], Frame.NWU, self._frame)

    @property
    def valid(self) -> bool:
        """Whether the last update's sensors were all usable (as ``FusionResult.valid``)."""
        return (int(self._flags[0]) & K.FLAGS_INVALID) == 0

    @property
    def flags(self) -> int:
        """Flags of the last update (``rotorfusion.filters.kernel.FLAG_*``)."""
        return int(self._flags[0])

    def _weight(self, dt: float) -> np.ndarray:
        if self._k_cache is None or self._k_cache[0] != dt:
            self._k_cache = (dt, _measurement_weight(self._params, np.array([dt])))
        return self._k_cache[1]

    def update(self, gyr: Any, acc: Any, mag: Any = None, dt: float | None = None) -> FloatArray:
        """Process one sample and return the new orientation (4,).

        Parameters
        ----------
        gyr, acc, mag : array_like (3,)
            One sample, units as in :func:`fuse`; ``mag`` may be omitted (6-axis).
        dt : float, optional
            Time since the previous sample, s; defaults to ``1/rate``.

        Returns
        -------
        ndarray (4,)
            Sensor-to-earth orientation in :attr:`frame` (a new array).
        """
        if dt is None:
            if self._dt is None:
                raise ValueError("dt is required when the filter was created without rate")
            dt = self._dt
        else:
            dt = check_positive_finite(dt, "dt")
        g = check_vectors(gyr, "gyr").reshape(1, 3)
        a = check_vectors(acc, "acc").reshape(1, 3)
        if g.size != 3 or a.size != 3:
            raise ValueError("gyr and acc must each be one sample of shape (3,)")
        if mag is None:
            m, cf = self._nomag, self._cf[False]
        else:
            m = check_vectors(mag, "mag").reshape(1, 3)
            if m.size != 3:
                raise ValueError("mag must be one sample of shape (3,)")
            cf = self._cf[True]
        K.run(g, a, m, np.array([dt]), self._weight(dt), cf, self._st, self._out, self._flags,
              self._nodiag, self._nogate)
        return self._out[0].copy()

    @property
    def state(self) -> dict[str, Any]:
        """The filter's state as a plain, JSON-serialisable dict (floats round-trip exactly)."""
        return {
            "version": 1,
            "quat_nwu": [float(v) for v in self._st[K.S_QW:K.S_QZ + 1]],
            "gyr_bias": [float(v) for v in self._st[K.S_BX:K.S_BZ + 1]],
            "initialized": bool(self._st[K.S_INIT] != 0.0),
            "internal": [float(v) for v in self._st],
            "params": self._params.to_dict(),
            "frame": self._frame.value,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state from :attr:`state`; on any error the filter is left unchanged.

        The parameters and frame stored in the dict must match this filter's.
        """
        if not isinstance(state, dict):
            raise TypeError(f"state must be a dict, got {type(state).__name__}")
        missing = sorted({"version", "quat_nwu", "gyr_bias", "initialized"} - set(state))
        if missing:
            raise ValueError(f"state is missing the key(s) {missing}")
        if state["version"] != 1:
            raise ValueError(f"state version {state['version']!r} is not supported (expected 1)")
        q = np.asarray(state["quat_nwu"], dtype=float)
        b = np.asarray(state["gyr_bias"], dtype=float)
        if q.shape != (4,) or not np.isfinite(q).all():
            raise ValueError(f"state['quat_nwu'] must be 4 finite numbers, got {state['quat_nwu']!r}")
        if b.shape != (3,) or not np.isfinite(b).all():
            raise ValueError(f"state['gyr_bias'] must be 3 finite numbers, got {state['gyr_bias']!r}")
        if not isinstance(state["initialized"], bool):
            raise ValueError("state['initialized'] must be a bool")
        if "params" in state and FilterParams.from_dict(state["params"]) != self._params:
            raise ValueError("state was saved by a filter with other params")
        if "frame" in state and Frame.parse(state["frame"], "state['frame']") != self._frame:
            raise ValueError(f"state was saved in frame {state['frame']}, this filter uses "
                             f"{self._frame.value}")
        st = np.zeros(K.NSTATE)
        if "internal" in state:
            internal = np.asarray(state["internal"], dtype=float)
            if internal.shape != (K.NSTATE,) or not np.isfinite(internal).all():
                raise ValueError(f"state['internal'] must be {K.NSTATE} finite numbers")
            st[:] = internal
        st[K.S_QW:K.S_QZ + 1] = q
        st[K.S_BX:K.S_BZ + 1] = b
        st[K.S_INIT] = 1.0 if state["initialized"] else 0.0
        self._st = st

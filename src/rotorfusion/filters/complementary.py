"""The stateful rotor complementary filter: streaming (:class:`RotorFilter`) and batch (:func:`fuse`).

Per sample, with body rate ω (rad/s), specific force a, field m and time step dt:

1. gyro rotor ``q_ω`` from ``ω dt`` (eqs. 11–12);
2. prediction ``p = q ⊗ q_ω`` (the right product for body-frame rates; eq. (14) as printed,
   ``q_ω ⊗ q``, is wrong for a sensor-to-earth state);
3. measured rotor ``s = dcm(a, m)`` made stateful against ``p`` (eqs. 3–4, 5–10);
4. ``q = normalize(α p + (1 − α) s)`` (eq. 16) with ``α = exp(−dt/τ)``.

Both entry points run the same compiled step (:mod:`rotorfusion.filters.kernel`): :func:`fuse`
its batch loop over one recording or, in parallel, over a stack of sensors, and
:meth:`RotorFilter.update` the same loop over one sample.
"""

from __future__ import annotations

import functools
import math
import types
import warnings
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from .. import quaternion as quat
from .._jit import specialize, specialize_cfunc
from .._scalar import ISQRT_METHODS
from .._validation import (
    FloatArray,
    as_float_array,
    check_positive_finite,
    check_quaternions,
    check_samples,
    check_timestamps,
    check_vectors,
)
from ..conventions import Frame, change_frame, frame_rotation
from . import engine as E
from . import kernel as K
from .params import GYRO_ROTORS, FilterParams

_fastupdate: types.ModuleType | None
try:  # the C fast path of RotorFilter.update, an optional extension (see setup.py)
    from .. import _fastupdate
except ImportError:  # pragma: no cover - built wherever a C compiler was found
    _fastupdate = None

__all__ = ["FusionResult", "RotorFilter", "fuse"]

#: Layout of :attr:`RotorFilter.state` ("internal" holds ``kernel.NSTATE`` entries); versions 1
#: and 2 (before the gyro-aided hard-iron fit) are still read: orientation, bias and
#: initialisation only.
STATE_VERSION = 3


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
        correction applied (1 when gating is off or with a single blend).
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


def _coefficients(params: FilterParams, frame: Frame, has_mag: bool) -> np.ndarray:
    """The kernel's coefficient vector, derived once from the parameters (``C_*`` indices).

    A fresh copy of a remembered vector: deriving it (the frame rotation above all) costs about
    as much as filtering five thousand samples, which short recordings would feel.
    """
    return _coefficients_cached(params, frame, has_mag).copy()


@functools.lru_cache(maxsize=64)
def _coefficients_cached(params: FilterParams, frame: Frame, has_mag: bool) -> np.ndarray:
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
    cf[K.C_FRAME] = K.frame_code(cf[K.C_FW:K.C_FZ + 1])
    # yaw 0 of the output frame before any heading is known (6-axis start): the DCM rotor with
    # sensor x as north, turned about the vertical to where the output frame's yaw 0 points
    cf[K.C_YAW_W], cf[K.C_YAW_Z] = _yaw_zero_rotor(frame)
    # the corrections remember about tau + acc_lp_tau: turning a radian in that time, the
    # residual across the rotation axis is too late to learn the bias from
    cf[K.C_BIAS_RATE] = 2.0 / (params.tau + params.acc_lp_tau)
    cf[K.C_HARD] = 0.0 if params.hard_iron_tau is None else 1.0 / params.hard_iron_tau
    cf.flags.writeable = False
    return cf


def _yaw_zero_rotor(frame: Frame) -> tuple[float, float]:
    """(w, z) of the NWU rotation about up that turns "sensor x to north" into yaw 0 of
    ``frame`` (ENU: x to east, a turn by −90°; NED and NWU: x to north already)."""
    if frame == Frame.ENU:
        return math.sqrt(0.5), -math.sqrt(0.5)
    return 1.0, 0.0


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


def _initial_states(q0: Any, frame: Frame, ns: int) -> np.ndarray:
    """(S, NSTATE) initial states: from no ``q0``, one ``q0`` (4,) or one per sensor (S, 4)."""
    if q0 is not None and np.ndim(q0) == 2:
        q = check_quaternions(q0, "q0")
        if q.shape != (ns, 4):
            raise ValueError(f"q0 must have shape (4,) or ({ns}, 4), got shape {q.shape}")
        return np.stack([_initial_state(q[i], frame) for i in range(ns)])
    return np.tile(_initial_state(q0, frame), (ns, 1))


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
        averaged on one hemisphere (stateful rotor). Needs a recording, not a stream.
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
    params = _check_params(FilterParams.offline_default() if offline is True and params is None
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
    dt = _time_steps(rate, timestamps, n, "timestamps")
    st = _initial_state(q0, frame)
    if offline:
        from .offline import smooth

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


def _time_steps(rate: Any, timestamps: Any, n: int, name: str) -> np.ndarray:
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


def _as_dtype(res: FusionResult, dtype: np.dtype) -> FusionResult:
    if res.quat.dtype == dtype:
        return res
    return FusionResult(quat=res.quat.astype(dtype), flags=res.flags, frame=res.frame,
                        bias=res.bias.astype(dtype), gate=res.gate.astype(dtype),
                        mag_offset=res.mag_offset)


@functools.cache
def _preset_specs() -> frozenset[int]:
    """The switches (``kernel.SPEC``) of the presets: these get builds of their own."""
    presets = (FilterParams(), FilterParams.paper(), FilterParams.offline_default())
    return frozenset(K.spec_of(_coefficients(p, Frame.ENU, True)) for p in presets)


def _spec_constants(cf: np.ndarray) -> dict[str, int]:
    """``{"SPEC": switches}`` for a preset's switches, else ``{}`` (the generic build).

    A build for one combination of switches drops the code of every feature it does not
    use: 10–15 % faster (``benchmarks/results/speed_notes.md``), for a compilation of a few
    seconds per combination (cached on disk). The presets' combinations get one; any other
    runs the generic build, which reads the switches from ``cf`` and serves them all.
    """
    spec = K.spec_of(cf)
    return {"SPEC": spec} if spec in _preset_specs() else {}


def _batch_kernel(fn: Any, dtype: np.dtype, cf: np.ndarray) -> Any:
    """``fn`` compiled for ``dtype`` and, for a preset's switches, for those switches."""
    return specialize(fn, dtype, _spec_constants(cf))


def run_pass(g: FloatArray, a: FloatArray, m: FloatArray | None, dt: np.ndarray,
             params: FilterParams, frame: Frame, st: np.ndarray) -> FusionResult:
    """One causal pass of the compiled filter over validated arrays; ``st`` is updated in place.

    The step runs in the precision of ``g`` (float64 or float32); ``dt`` and ``st`` may be
    float64 either way.
    """
    dtype = g.dtype
    n = g.shape[0]
    k = _measurement_weight(params, dt).astype(dtype, copy=False)
    cf = _coefficients(params, frame, m is not None).astype(dtype, copy=False)
    out_q = np.empty((n, 4), dtype=dtype)
    out_flags = np.empty(n, dtype=np.uint8)
    out_bias = np.empty((n, 3), dtype=dtype)
    out_gate = np.empty((n, 2), dtype=dtype)
    mm = np.zeros((1, 3), dtype=dtype) if m is None else _c_array(m, dtype)
    s = st if st.dtype == dtype else st.astype(dtype)
    # the C engine where it was built (filters/engine.py), else the numba build
    run = E.run if E.engine is not None else _batch_kernel(K.run, dtype, cf)
    run(_c_array(g, dtype), _c_array(a, dtype), mm,
        dt.astype(dtype, copy=False), k, cf, s, out_q, out_flags, out_bias, out_gate)
    if s is not st:
        st[:] = s
    return FusionResult(quat=out_q, flags=out_flags, frame=frame, bias=out_bias, gate=out_gate,
                        mag_offset=mag_offset_of(st))


def mag_offset_of(st: np.ndarray) -> FloatArray:
    """The applied hard-iron estimate of a state vector (or (S, NSTATE) states), µT."""
    h = st[..., K.S_HX:K.S_HZ + 1] * st[..., K.S_HS, None]
    return np.where(st[..., K.S_HOK, None] != 0, h, 0.0).astype(np.float64)


def _c_array(x: Any, dtype: Any) -> FloatArray:
    """``x`` as a C-contiguous, aligned array of ``dtype`` (a copy only where needed): arrays
    rebuilt from pickles or shared buffers (e.g. on a Dask worker) may be unaligned, which the
    compiled loops do not take."""
    return np.require(x, dtype=dtype, requirements=["C_CONTIGUOUS", "ALIGNED"])


def _check_stack(x: Any, name: str, shape: tuple[int, ...], dtype: np.dtype) -> FloatArray:
    arr = as_float_array(x, name, dtype=dtype)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape} like gyr (S sensors, N samples, 3), "
                         f"got shape {arr.shape}")
    return _c_array(arr, dtype)


def _fuse_sensors(g: FloatArray, acc: Any, mag: Any, rate: Any, timestamps: Any,
                  params: FilterParams, frame: Frame, q0: Any, offline: bool) -> FusionResult:
    """:func:`fuse` for a stack of S sensors, ``g`` of shape (S, N, 3)."""
    dtype = g.dtype
    if g.shape[2] != 3:
        raise ValueError(f"gyr must have shape (N, 3) or (S, N, 3), got shape {g.shape}")
    ns, n = g.shape[0], g.shape[1]
    g = _c_array(g, dtype)
    a = _check_stack(acc, "acc", g.shape, dtype)
    m = None if mag is None else _check_stack(mag, "mag", g.shape, dtype)
    if timestamps is not None and np.ndim(timestamps) == 2:
        t = as_float_array(timestamps, "timestamps")
        if t.shape != (ns, n):
            raise ValueError(f"timestamps must have shape ({n},) or ({ns}, {n}) for gyr of shape "
                             f"{g.shape}, got shape {t.shape}")
        dt = np.stack([_time_steps(None, t[i], n, f"timestamps[{i}]") for i in range(ns)])
    else:
        dt = _time_steps(rate, timestamps, n, "timestamps")[None, :]
    st = _initial_states(q0, frame, ns)
    if offline:
        from .offline import smooth

        parts = [smooth(g[i], a[i], None if m is None else m[i], dt[i % dt.shape[0]], params,
                        frame, st[i]) for i in range(ns)]
        return _as_dtype(FusionResult(quat=np.stack([r.quat for r in parts]),
                                      flags=np.stack([r.flags for r in parts]), frame=frame,
                                      bias=np.stack([r.bias for r in parts]),
                                      gate=np.stack([r.gate for r in parts]),
                                      mag_offset=np.stack([np.zeros(3) if r.mag_offset is None
                                                           else r.mag_offset for r in parts])),
                         dtype)
    k = _measurement_weight(params, dt).astype(dtype, copy=False)
    cf = _coefficients(params, frame, m is not None).astype(dtype, copy=False)
    out_q = np.empty((ns, n, 4), dtype=dtype)
    out_flags = np.empty((ns, n), dtype=np.uint8)
    out_bias = np.empty((ns, n, 3), dtype=dtype)
    out_gate = np.empty((ns, n, 2), dtype=dtype)
    mm = np.zeros((1, 1, 3), dtype=dtype) if m is None else m
    sts = st.astype(dtype)
    if E.engine is not None:  # the C engine, one sensor per thread (the GIL released)
        E.run_many(g, a, mm, dt.astype(dtype), k, cf, sts, out_q, out_flags, out_bias, out_gate)
    else:
        with numba.parallel_chunksize(1):  # threads take sensors one by one
            _batch_kernel(K.run_many, dtype, cf)(g, a, mm, dt.astype(dtype), k, cf, sts,
                                                 out_q, out_flags, out_bias, out_gate)
    return FusionResult(quat=out_q, flags=out_flags, frame=frame, bias=out_bias, gate=out_gate,
                        mag_offset=mag_offset_of(sts))


def _update_kernel(constants: dict[str, int]) -> Any:
    """The per-sample kernel (the build of the step that the batch loop uses for the same
    ``constants``, see :func:`_spec_constants`), compiled or loaded for its one signature.

    Further compilation is disabled, so that any other argument type (a list, float32, a
    non-contiguous view) raises ``TypeError`` at once and ``update`` converts it instead.
    """
    fn = specialize(K.update_sample, np.float64, constants)
    if not fn.signatures:
        vec = numba.types.float64[::1]
        fn.compile((vec, vec, vec, vec))
        fn.disable_compile()
    return fn


def _update_address(constants: dict[str, int]) -> int:
    """Address of the per-sample step as a C callback (``update_raw``'s signature): the C
    engine's where it was built, else numba's compiled with the same ``constants`` as the
    batch loop's build (:func:`_spec_constants`)."""
    if E.engine is not None:
        return E.engine.update_raw_address(constants.get("SPEC", -1))
    return int(specialize_cfunc(K.update_raw, K.UPDATE_RAW_SIGNATURE,
                                {"SPEC": K.SPEC, **constants}).address)


def _row_views(buf: np.ndarray) -> list[FloatArray]:
    """The BLOCK output rows of a buffer, each an array of its own handed out once."""
    return list(buf[K.NBUF:].reshape(K.BLOCK, 4))


def _one_sample(x: Any, name: str) -> FloatArray:
    shape = np.shape(x) if isinstance(x, (np.ndarray, list, tuple)) else None
    if shape is not None and shape not in ((3,), (1, 3)):
        raise ValueError(f"{name} must be one sample of shape (3,), got shape {shape}")
    v = np.array(check_vectors(x, name), dtype=np.float64)  # a fresh, writeable C copy
    if v.size != 3:
        raise ValueError(f"{name} must be one sample of shape (3,), got shape {v.shape}")
    return v.reshape(3)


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
        # one buffer holds all the kernel reads and writes (kernel.B_* layout): the state, the
        # coefficients, dt and its weights, the flags, and the rows update() returns
        self._buf = np.zeros(K.NBUF + 4 * K.BLOCK)
        self._buf[K.B_STATE:K.B_STATE + K.NSTATE] = _initial_state(q0, self._frame)
        self._buf[K.B_CF_MAG:K.B_CF_MAG + K.NCOEF] = _coefficients(self._params, self._frame, True)
        self._buf[K.B_CF_NOMAG:K.B_CF_NOMAG + K.NCOEF] = _coefficients(self._params,
                                                                       self._frame, False)
        self._rows = _row_views(self._buf)
        self._dt_set = math.nan  # the dt whose weights are in the buffer
        self._nomag = np.empty(0)
        self._spec = _spec_constants(self._buf[K.B_CF_MAG:K.B_CF_MAG + K.NCOEF])
        if self._dt is not None:
            self._set_dt(self._dt)
        # update() hands each sample to the C fast path when it is built (rotorfusion._fastupdate:
        # float64 (3,) vectors, no dt argument, straight to the compiled step); anything else
        # takes _update_python, which converts and checks, sets the time step and calls the C
        # step (without the extension: the same step through numba's dispatcher)
        self._fast: Any = self._update_python
        self._c: Any = None
        self._c_step: Any = None
        if _fastupdate is not None:
            self._c = self._fast = _fastupdate.Updater(
                _update_address(self._spec), self._buf, self._rows, self._update_python,
                self._new_block, K.B_DT, K.B_NOMAG,
                math.nan if self._dt is None else self._buf[K.B_DT], K.UPDATE_FULL,
                self._buf.shape[0])
            self._c_step = self._c.step

    @property
    def params(self) -> FilterParams:
        """The filter settings."""
        return self._params

    @property
    def frame(self) -> Frame:
        """Earth frame of the output."""
        return self._frame

    @property
    def _st(self) -> np.ndarray:
        return self._buf[K.B_STATE:K.B_STATE + K.NSTATE]

    @property
    def quat(self) -> FloatArray:
        """Current orientation (4,), sensor-to-earth in :attr:`frame`; NaN before initialisation."""
        if self._st[K.S_INIT] == 0.0:
            return np.full(4, np.nan)
        return change_frame(self._st[:4], Frame.NWU, self._frame)

    @property
    def valid(self) -> bool:
        """Whether the last update's sensors were all usable (as ``FusionResult.valid``)."""
        return (self.flags & K.FLAGS_INVALID) == 0

    @property
    def flags(self) -> int:
        """Flags of the last update (``rotorfusion.filters.kernel.FLAG_*``)."""
        return int(self._buf[K.B_FLAGS:K.B_FLAGS + 1].view(np.uint8)[0])

    def _set_dt(self, dt: Any) -> None:
        value = check_positive_finite(dt, "dt")
        self._buf[K.B_DT] = value
        self._buf[K.B_K:K.B_K + 2] = _measurement_weight(self._params, np.array([value]))[0]
        self._dt_set = value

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
            Sensor-to-earth orientation in :attr:`frame`: an array of its own, never written
            again (a row of a block of results that later calls do not reuse).

        Notes
        -----
        Float64 arrays of 3 contiguous entries (e.g. rows of an (N, 3) array) go straight to the
        compiled step; anything else (lists, float32, views with strides) is converted first.
        The results are those of :func:`fuse` over the same samples, to rounding: both run
        the same build of the step, compiled once into the batch loop and once for one
        sample, and LLVM may fuse a multiply–add differently in the two (differences of a
        few 1e-16). A stream resumed from :attr:`state` equals the unbroken stream to the bit.
        """
        return self._fast(gyr, acc, mag, dt)  # type: ignore[no-any-return]

    def _update_python(self, gyr: Any, acc: Any, mag: Any = None,
                       dt: float | None = None) -> FloatArray:
        """:meth:`update` for every call the C fast path does not take (another ``dt``, lists,
        float32, strided views, wrong shapes): set the time step, convert and check, then run
        the C step; without the extension, the same step through numba's dispatcher."""
        if dt is None:
            if self._dt_set != self._dt:  # no rate, or the last sample had another dt
                if self._dt is None:
                    raise ValueError("dt is required when the filter was created without rate")
                self._set_dt(self._dt)
        elif dt != self._dt_set:
            self._set_dt(dt)
        if self._c_step is not None:  # the C step, on what it takes (nothing else compiled)
            try:
                return self._c_step(gyr, acc, mag)  # type: ignore[no-any-return]
            except TypeError:  # not float64 contiguous vectors: convert, checking each one
                g, a = _one_sample(gyr, "gyr"), _one_sample(acc, "acc")
                m = None if mag is None else _one_sample(mag, "mag")
                return self._c_step(g, a, m)  # type: ignore[no-any-return]
        try:
            row = self._kernel(self._buf, gyr, acc, self._nomag if mag is None else mag)
        except TypeError:  # not float64 contiguous vectors: convert, checking each argument
            gyr, acc = _one_sample(gyr, "gyr"), _one_sample(acc, "acc")
            mag = None if mag is None else _one_sample(mag, "mag")
            row = self._kernel(self._buf, gyr, acc, self._nomag if mag is None else mag)
        if row < 0:
            row = self._retry(row, gyr, acc, mag)
        return self._rows[row]

    @functools.cached_property
    def _kernel(self) -> Any:
        """The numba per-sample kernel, loaded on first use (only without the C extension)."""
        return _update_kernel(self._spec)

    def _new_block(self) -> None:
        """A new buffer for the next BLOCK results; the rows handed out stay with the old one."""
        buf = np.empty_like(self._buf)
        buf[:K.NBUF] = self._buf[:K.NBUF]
        buf[K.B_ROW] = 0.0
        self._buf, self._rows = buf, _row_views(buf)
        if self._c is not None:
            self._c.bind(buf, self._rows)

    def _retry(self, code: int, gyr: Any, acc: Any, mag: Any) -> int:
        """The rare outcomes of the kernel: a full buffer (take a new one) or a wrong length."""
        if code == K.UPDATE_FULL:
            self._new_block()
            code = self._kernel(self._buf, gyr, acc, self._nomag if mag is None else mag)
            if code >= 0:
                return int(code)
        name, x = (("gyr", gyr), ("acc", acc), ("mag", mag))[-code - 1]
        raise ValueError(f"{name} must be one sample of shape (3,), got shape {np.shape(x)}")

    @property
    def state(self) -> dict[str, Any]:
        """The filter's state as a plain, JSON-serialisable dict (floats round-trip exactly)."""
        return {
            "version": STATE_VERSION,
            "quat_nwu": [float(v) for v in self._st[K.S_QW:K.S_QZ + 1]],
            "gyr_bias": [float(v) for v in self._st[K.S_BX:K.S_BZ + 1]],
            "initialized": bool(self._st[K.S_INIT] != 0.0),
            "mag_offset_ut": [float(v) for v in mag_offset_of(self._st)],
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
        if state["version"] not in (1, 2, STATE_VERSION):
            raise ValueError(f"state version {state['version']!r} is not supported "
                             f"(expected 1 to {STATE_VERSION})")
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
        # an older state (another layout of the internal entries) keeps its orientation and bias;
        # the rest of the filter learns anew
        if "internal" in state and state["version"] == STATE_VERSION:
            internal = np.asarray(state["internal"], dtype=float)
            if internal.shape != (K.NSTATE,) or not np.isfinite(internal).all():
                raise ValueError(f"state['internal'] must be {K.NSTATE} finite numbers")
            st[:] = internal
        st[K.S_QW:K.S_QZ + 1] = q
        st[K.S_BX:K.S_BZ + 1] = b
        st[K.S_INIT] = 1.0 if state["initialized"] else 0.0
        self._buf[K.B_STATE:K.B_STATE + K.NSTATE] = st

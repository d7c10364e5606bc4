"""Offline (non-causal) smoothing: forward, backward and forward again, on one hemisphere,
then the same passes again with a zero-phase estimate of gravity in place of the accelerometer.

1. A causal forward pass over the recording; its final state carries a converged gyro bias.
2. A backward pass over the time-reversed recording (gyro negated, so the bias is negated too),
   started from that final state: it knows the bias from the first sample on.
3. A second forward pass started from the backward pass's bias and orientation at sample 0.
4. The estimate is the normalised weighted mean of passes 2 and 3, the backward rotor first
   made stateful against the forward one (eqs. 3–4) so that the mean never mixes hemispheres.
   As in a two-filter smoother each pass is weighted by the other's heading variance
   (:func:`heading_variance`, from the pass's own heading gates and gain: it grows by the
   gyro's drift every sample and shrinks as the pass corrects its heading), so that where a
   pass has gone long without a usable field (a magnet near the sensor, seconds of hard
   acceleration) in its own direction of time, the other counts more. (BROAD developer trials:
   1.99° → 1.85° mean total RMSE; the backward pass alone was 2–3× worse than the forward one
   on the fast-translation and magnet trials.) With one blended correction
   (``tau_heading=None``, the paper's filter) both passes correct alike every sample and the
   mean is the plain one.

With the earth-frame low-pass on (``FilterParams.acc_lp_tau > 0``, the defaults), steps 1–4 run
twice. The filter's low-pass is causal and lives in the frame of its own prediction, so seconds
of hard linear acceleration pull it, and the mean of a forward and a backward pull does not
cancel. The second round uses a zero-phase estimate of gravity instead (as vqf's offline mode
does in its gyro-integrated frame):

5. The frame of the gyroscope alone, ``G(t)``: the gyro, less the bias of steps 1–4, integrated
   from the identity (:func:`gyro_frame`; restarted where the filter restarts, at gaps).
6. The acc turned into it, ``G a G*``, averaged by a symmetric (zero-phase) kernel of standard
   deviation ``acc_lp_tau`` and turned back: ``γ = G* LP(G a G*) G``
   (:func:`gravity_in_sensor`). With ``G = E T`` (``T`` the true attitude, ``E`` the error of
   the gyro's integral, which grows with the bias error only, slowly against the kernel)
   ``γ ≈ T* E* E g T``: gravity in the sensor frame. The linear accelerations, whose integral
   is a bounded velocity, average out over the whole kernel, before and after each sample; a
   linear drift of ``E`` passes exactly (the kernel is symmetric).
7. Steps 1–4 again, with the gyro less that bias (no bias integral in motion if the first round
   saw a rest: the bias was then measured there; without any rest it came from motion alone,
   and the second round goes on learning it, as the first did; the rest detector still runs,
   learning the gravity norm of the gates and any bias left at rest) and each usable acc
   replaced by ``γ`` scaled to the reading's norm: the kernel's tests on ``|acc|``
   (plausibility, the heading's acceleration gate, rest) see what they saw, only the direction
   that sets the inclination is new.
8. The result turned about an earth-horizontal axis until ``γ`` points up (no twist, the
   heading kept): the passes' own low-pass of ``γ`` would only add lag. Where ``γ`` is not
   defined (no usable acc within the kernel's reach) step 7's orientation stays.

The flags are those of step 3's forward pass over the real acc; gate and mag_offset those of
step 7; bias the bias of steps 1–4 plus what step 7 learned at rest. ``FilterParams.paper()``
has ``acc_lp_tau = 0``: no low-pass whose zero-phase counterpart this would be, so there
``offline=True`` stops after step 4, as before.

What it costs (``benchmarks/generalise.py``, defaults, against the passes alone): under 8-s
10-g bursts 0.60° → 0.06° (offlineVQF 0.03°), 3-s bursts 0.13° → 0.06° (0.04°), and less on
the simulated magnet and no-rest bias; on the BROAD developer trials level or a little worse
(plain 1.980° → 1.988°, uncalibrated magnetometer 16.42° → 16.50°): the gyro-only frame also
carries the gyro's own fast errors (at 150–180 °/s in the fast-translation trial the
inclination is 0.45° → 0.55°, as offlineVQF's 0.56°). About 3× the time of steps 1–4.

Every pass is the same compiled step as the online filter.
"""

from __future__ import annotations

import math

import numpy as np

from .. import quaternion as quat
from .._validation import FloatArray
from ..conventions import Frame, frame_rotation
from ..stateful import stateful_sign
from . import kernel as K
from .coefficients import initial_state, measurement_weight
from .engine import run_pass
from .params import FilterParams
from .result import FusionResult

__all__ = ["gravity_in_sensor", "gyro_frame", "heading_variance", "smooth"]

_SIGNED = [K.S_BX, K.S_BY, K.S_BZ, K.S_GLX, K.S_GLY, K.S_GLZ]  # state entries odd in the gyro

#: The zero-phase kernel: this many boxes of one width (a quadratic B-spline, close to a
#: Gaussian, non-negative, so a weighted mean that skips unusable rows stays a mean)
_BOXES = 3
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _reverse_state(st: np.ndarray) -> np.ndarray:
    out = st.copy()
    out[_SIGNED] = -out[_SIGNED]
    return out


def smooth(g: FloatArray, a: FloatArray, m: FloatArray | None, dt: np.ndarray,
           params: FilterParams, frame: Frame, st0: np.ndarray) -> FusionResult:
    """Offline estimate of validated arrays; see the module docstring.

    ``g``, ``a``, ``m`` (N, 3) as :func:`rotorfusion.fuse` checked them (``m`` None for
    6-axis), ``dt`` (1,) or (N,), s, ``st0`` the state before sample 0 (not changed). Returns
    the :class:`FusionResult` of :func:`rotorfusion.fuse` with ``offline=True``: ``quat`` in
    ``frame``, the flags of the forward pass over the real acc, the bias and gates averaged over
    the last two passes.
    """
    first = _passes(g, a, m, dt, params, frame, st0)
    if not params.acc_lp_tau > 0.0 or g.shape[0] < 2:
        return first
    grav, usable = gravity_in_sensor(gyro_frame(g, a, first.bias, dt, params, frame), a, dt,
                                     params)
    feed = np.array(a, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        ng = np.sqrt(np.einsum("ij,ij->i", grav, grav))
        scale = np.sqrt(np.einsum("ij,ij->i", feed, feed)) / ng
    rows = usable & np.isfinite(scale)
    feed[rows] = grav[rows] * scale[rows, None]  # the direction of gravity, the norm read
    gc = (g - first.bias).astype(g.dtype, copy=False)
    # a bias measured at rest is kept; one the first round learned in motion alone is learned on
    rested = bool((first.flags & K.FLAG_REST).any())
    out = _passes(gc, feed.astype(a.dtype, copy=False), m, dt,
                  params.replace(bias_tau_motion=math.inf) if rested else params, frame, st0)
    q = _to_up(out.quat, grav, frame).astype(out.quat.dtype, copy=False)
    return FusionResult(quat=q, flags=first.flags, frame=frame,
                        bias=(first.bias + out.bias).astype(out.bias.dtype, copy=False),
                        gate=out.gate, mag_offset=out.mag_offset)


def _passes(g: FloatArray, a: FloatArray, m: FloatArray | None, dt: np.ndarray,
            params: FilterParams, frame: Frame, st0: np.ndarray) -> FusionResult:
    """Steps 1–4 of the module docstring."""
    n = g.shape[0]
    if n < 2:
        return run_pass(g, a, m, dt, params, frame, st0.copy())
    st = st0.copy()
    first = run_pass(g, a, m, dt, params, frame, st)  # pass 1: its final state is used
    # pass 2 (backward): reversed sample j is original sample i = n-1-j; it integrates the rate
    # of the interval (i, i+1] backwards, -g[i+1] over dt[i+1]
    stb = _reverse_state(st)
    gb = np.empty_like(g)
    gb[1:] = -g[:0:-1]
    gb[0] = stb[K.S_BX:K.S_BZ + 1]  # no motion at the first reversed sample
    dtb = dt if dt.shape[0] == 1 else np.concatenate([dt[-1:], dt[:0:-1]])
    back = run_pass(gb, a[::-1], None if m is None else m[::-1], dtb, params, frame, stb)
    # pass 3 (forward again) from the backward pass's view of sample 0
    st2 = _reverse_state(stb)
    fwd = run_pass(g, a, m, dt, params, frame, st2)
    qb = back.quat[::-1]
    if params.tau_heading is None:  # one blended correction (eq. 16), no heading gate: the
        q = quat.normalize(fwd.quat + stateful_sign(qb, fwd.quat))  # passes correct alike
    else:
        # each pass weighted by the other's heading variance (a two-filter smoother): the pass
        # that corrected its heading more recently, in its own direction of time, counts more.
        # Each pass starts with the variance of the state it starts from
        kh = np.broadcast_to(measurement_weight(params, dt)[..., 1], (n,))
        var_1 = heading_variance(first.gate[:, 1], kh)
        var_b = heading_variance(back.gate[:, 1],
                                 np.broadcast_to(measurement_weight(params, dtb)[..., 1], (n,)),
                                 p0=var_1[-1])
        var_f = heading_variance(fwd.gate[:, 1], kh, p0=var_b[-1])
        w = var_b[::-1] / (var_f + var_b[::-1])
        q = quat.normalize(w[:, None] * fwd.quat
                           + (1.0 - w)[:, None] * stateful_sign(qb, fwd.quat))
    bias = 0.5 * (fwd.bias - back.bias[::-1])
    gate = 0.5 * (fwd.gate + back.gate[::-1])
    return FusionResult(quat=q, flags=fwd.flags, frame=frame, bias=bias, gate=gate,
                        mag_offset=fwd.mag_offset)


def heading_variance(gate: np.ndarray, kh: np.ndarray, p0: float = 0.0,
                     block: int = 1024) -> np.ndarray:
    """The variance of a pass's heading error, (N,), in units of what one sample of drift adds.

    ``gate`` (N,) the pass's heading gate (:attr:`FusionResult.gate` ``[:, 1]``, NaN counts as
    0), ``kh`` (N,) its heading weight per sample (:func:`measurement_weight`): the filter moves
    its heading a fraction ``kh · gate`` of the way to the magnetometer's each sample, and the
    gyro's drift adds the same variance every sample, so from ``p0`` before the first sample
    (the variance of the state the pass starts from) ``P ← (1 − kh · gate)² P + 1``. (The kernel
    corrects the heading once per ``kernel.CORRECTION_PERIOD``, with the weight
    ``1 − Π(1 − kh)`` of the samples since, and reports the gate of that run for each of them:
    for a gate that holds over the period, the same product per sample.) A pass
    that has not corrected its heading for a while has a large ``P``; the unit cancels in the
    weights of :func:`smooth` (``block``: see below). Solved block by block in
    closed form, ``P_i = a_i ⋯ a_s P_(s−1) + Σ_k a_i ⋯ a_(k+1)``, from the cumulative sums of
    ``log a`` (``a`` no smaller than ``exp(−0.5)``, i.e. a correction of at most 22 % per
    sample, so that the sums stay in range over a block).
    """
    g = np.nan_to_num(np.asarray(gate, dtype=np.float64), nan=0.0)
    la = np.maximum(2.0 * np.log1p(-np.clip(kh * g, 0.0, 0.5)), -0.5)
    out = np.empty(g.shape[0])
    p = float(p0)
    for s in range(0, g.shape[0], block):
        cl = np.cumsum(la[s:s + block])  # log a_s ⋯ a_i, from 0 down to at least −0.5·block
        out[s:s + block] = np.exp(cl) * (p + np.cumsum(np.exp(-cl)))
        p = float(out[min(s + block, g.shape[0]) - 1])
    return out


def gyro_frame(g: FloatArray, a: FloatArray, bias: np.ndarray, dt: np.ndarray,
               params: FilterParams, frame: Frame) -> FloatArray:
    """The attitude the gyroscope alone integrates, (N, 4), from the identity before sample 0.

    ``g`` (N, 3) rad/s less ``bias`` (N, 3) or (3,), rad/s, integrated by the kernel's own
    gyro rotor (``params.gyro_rotor``) with no correction (``tau = inf``). Where the filter
    would restart (a step beyond ``params.gap_s``) it restarts too, from the next valid ``a``
    (so the frame is only continuous between gaps); a gyro sample the kernel does not take
    holds it. Its earth frame is arbitrary: only its changes are used.
    """
    gp = FilterParams(tau=math.inf, tau_heading=None, rest_bias=False, bias_tau_motion=math.inf,
                      acc_tol=0.0, mag_norm_tol=0.0, dip_tol=0.0, acc_lp_tau=0.0,
                      hard_iron_tau=None, gap_s=params.gap_s, gyro_rotor=params.gyro_rotor,
                      gyr_range_dps=params.gyr_range_dps, acc_range=params.acc_range)
    st = initial_state(np.array([1.0, 0.0, 0.0, 0.0]), frame)
    return run_pass((g - bias).astype(g.dtype, copy=False), a, None, dt, gp, frame, st).quat


def gravity_in_sensor(q: FloatArray, a: FloatArray, dt: np.ndarray,
                      params: FilterParams) -> tuple[FloatArray, np.ndarray]:
    """Zero-phase low-pass of the acc in the frame ``q``, back in the sensor frame.

    ``LP(q a q*)`` turned back by ``q*``: the mean over a symmetric kernel in time of standard
    deviation ``params.acc_lp_tau`` (the spread of the kernel's causal low-pass, an exponential
    of that time constant, without its lag): three boxes of width ``2 acc_lp_tau`` on the time
    axis (from ``dt``, so variable steps are weighted by time), each a difference of cumulative
    sums. The mean is taken over the usable rows only — a finite, non-zero, unsaturated acc
    (``params.acc_range``) of at most ``kernel.FEED_PLAUSIBLE`` times the median norm (what the
    kernel's low-pass averages) and a finite ``q`` — and never across a gap (a step beyond
    ``params.gap_s``); at the ends of the recording and beside a gap it is the mean of what
    there is.

    Returns
    -------
    gravity : ndarray (N, 3), float64
        The low-passed acc in the sensor frame, m/s² (the acc's unit); also at rows that were
        not usable themselves (the mean of their neighbours); NaN where the kernel held no
        usable row or ``q`` is not finite.
    usable : ndarray (N,) bool
        The rows that entered the mean.
    """
    n = a.shape[0]
    a64 = np.asarray(a, dtype=np.float64)
    q64 = np.asarray(q, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        na = np.sqrt(np.einsum("ij,ij->i", a64, a64))
        frame_ok = np.asarray(np.isfinite(q64).all(axis=1))
        ok = np.asarray(np.isfinite(na) & (na > 0.0) & frame_ok
                        & (np.abs(a64) < params.acc_range).all(axis=1))
    if not ok.any():
        return np.full((n, 3), np.nan), ok
    ok &= na < K.FEED_PLAUSIBLE * float(np.median(na[ok]))
    steps = np.broadcast_to(np.asarray(dt, dtype=np.float64), (n,))
    width = 2.0 * params.acc_lp_tau  # three boxes of width w: a kernel of variance 3 w²/12
    gap = steps > params.gap_s
    gap[0] = False
    # time, with each gap widened beyond the kernel's reach
    t = np.concatenate([[0.0], np.cumsum(steps[1:])]) + (2 * _BOXES * width) * np.cumsum(gap)
    # each box spans t ± w/2, its ends widened by far less than a step so that the rounding of
    # the summed steps cannot take a sample at one end and drop its mirror at the other
    half = 0.5 * width + 1e-9 * width
    lo = np.searchsorted(t, t - half, side="left")
    hi = np.searchsorted(t, t + half, side="right")
    # the acc in the frame q and the count of usable rows, side by side: one sum per box
    qs = np.where(frame_ok[:, None], q64, _IDENTITY)
    x = np.zeros((n, 4))
    x[:, :3] = quat.rotate(qs, np.where(ok[:, None], a64, 0.0))
    x[:, 3] = ok
    for _ in range(_BOXES):
        x = _box_sum(x, lo, hi)
    # (a row with usable rows in reach counts at least 1: no division by rounding noise)
    have = frame_ok & (x[:, 3] > 0.5)
    mean = x[:, :3] / np.where(have, x[:, 3], 1.0)[:, None]
    gravity = quat.rotate(quat.conjugate(qs), mean)
    gravity[~have] = np.nan
    return gravity, ok


def _to_up(q: FloatArray, v: np.ndarray, frame: Frame) -> FloatArray:
    """``q`` (sensor to ``frame``) turned about an earth-horizontal axis, the shortest arc, until
    the sensor-frame vector ``v`` points up in ``frame`` (no twist: the heading stays); rows
    where ``v`` or ``q`` is not finite or ``v`` is zero are returned as they are."""
    q64 = np.asarray(q, dtype=np.float64)
    up = quat.rotate(frame_rotation(Frame.NWU, frame), np.array([0.0, 0.0, 1.0]))  # NED: −z
    with np.errstate(invalid="ignore"):
        rows = np.isfinite(v).all(axis=1) & np.isfinite(q64).all(axis=1)
    u = quat.rotate(np.where(rows[:, None], q64, _IDENTITY), np.where(rows[:, None], v, 0.0))
    nu = np.sqrt(np.einsum("ij,ij->i", u, u))
    # (|u| + u·up, u × up): the rotor from u to up (unnormalised); u = −up (half a turn) does
    # not occur here: the estimate and the low-pass are never that far apart
    r = np.concatenate([(nu + u @ up)[:, None], np.cross(u, up)], axis=1)
    rows &= r[:, 0] > 1e-6 * nu
    turned = quat.normalize(quat.multiply(np.where(rows[:, None], r, _IDENTITY), q64))
    return np.where(rows[:, None], turned, q64)


def _box_sum(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Sums of ``x`` (N, k) over the rows ``lo[i]:hi[i]``, for every ``i``."""
    c = np.zeros((x.shape[0] + 1, x.shape[1]))
    np.cumsum(x, axis=0, out=c[1:])
    return c[hi] - c[lo]

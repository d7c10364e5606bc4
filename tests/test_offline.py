"""Offline smoothing (``fuse(..., offline=True)``): the zero-phase gravity round.

Truth from :mod:`rotorfusion.simulate` (known orientation), closed forms for the low-pass.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import rotorfusion as rf
from rotorfusion import simulate as sim
from rotorfusion.conventions import Frame
from rotorfusion.filters import kernel as K
from rotorfusion.filters import offline
from rotorfusion.filters.coefficients import initial_state

RATE = 100.0


def _bursts(seed: int, *, burst_s: float = 8.0, freq_hz: float = 1.5, duration: float = 90.0,
            peak_g: float = 10.0) -> sim.SimulatedImu:
    """As ``benchmarks/generalise.py`` builds its burst conditions (MPU-9250 noise and bias)."""
    sc = sim.translation_bursts(duration, RATE, peak_g=peak_g, burst_s=burst_s, rest_s=3.0,
                                freq_hz=freq_hz, max_rate_dps=60.0, seed=seed)
    return sc.simulate(noise=sim.SensorNoise.mpu9250(RATE), seed=seed)


def _incl_deg(q: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return rf.metrics.sample_errors(q, truth).inclination_deg


@pytest.mark.parametrize("seed", [0, 1])
def test_offline_inclination_under_8_s_10_g_bursts(seed):
    """8-s bursts of 10 g at 1.5 Hz pull the causal earth-frame low-pass (the forward-backward
    mean of the passes alone: ~0.55° RMS); the zero-phase gravity removes them (~0.015°)."""
    s = _bursts(seed)
    for mag in (s.mag, None):
        res = rf.fuse(s.gyr, s.acc, mag, rate=RATE, offline=True)
        e = rf.metrics.rmse(res.quat, s.quat)
        assert e.inclination_deg < 0.1, (mag is None, e)
        assert np.percentile(_incl_deg(res.quat, s.quat), 99) < 0.2
        if mag is not None:
            assert e.total_deg < 0.2, e


def test_offline_inclination_under_3_s_10_g_bursts():
    s = _bursts(1, burst_s=3.0, freq_hz=3.0, duration=60.0)
    res = rf.fuse(s.gyr, s.acc, s.mag, rate=RATE, offline=True)
    assert rf.metrics.rmse(res.quat, s.quat).inclination_deg < 0.06  # passes alone: ~0.1°


def test_offline_flags_are_those_of_the_passes_over_the_real_acc():
    s = _bursts(0)
    params = rf.FilterParams.offline_default()
    res = rf.fuse(s.gyr, s.acc, s.mag, rate=RATE, offline=True)
    first = offline._passes(s.gyr, s.acc, s.mag, np.array([1.0 / RATE]), params, rf.Frame.ENU,
                            initial_state(None, rf.Frame.ENU))
    np.testing.assert_array_equal(res.flags, first.flags)
    assert res.quat.shape == (len(s.gyr), 4)
    assert res.bias.shape == (len(s.gyr), 3)
    assert np.allclose(np.linalg.norm(res.quat, axis=1), 1.0, atol=1e-12)
    # the bias is the passes' (the simulated offset, (0.5, -0.3, 0.4) deg/s)
    assert np.degrees(np.abs(res.bias[-1] - np.radians([0.5, -0.3, 0.4]))).max() < 0.1


def test_offline_paper_preset_is_the_passes_alone():
    """Without the filter's earth-frame low-pass (acc_lp_tau = 0, the paper) there is no
    zero-phase counterpart to run: offline stays forward-backward-forward."""
    s = _bursts(0, duration=30.0)
    params = rf.FilterParams.paper()
    res = rf.fuse(s.gyr, s.acc, s.mag, rate=RATE, offline=True, params=params)
    first = offline._passes(s.gyr, s.acc, s.mag, np.array([1.0 / RATE]), params, rf.Frame.ENU,
                            initial_state(None, rf.Frame.ENU))
    np.testing.assert_array_equal(res.quat, first.quat)
    np.testing.assert_array_equal(res.flags, first.flags)


def test_offline_nan_acc_rows_and_a_gap_do_not_poison():
    """Bad acc rows are left out of the zero-phase mean (their neighbours' mean stands in) and
    the mean never reaches across a gap. (A hole *inside* a 10-g burst would bias the mean of
    what remains of that burst, as it biases the filter's own low-pass: the data to average
    the acceleration out is missing. Here the long hole is in a rest, single rows in bursts.)"""
    s = _bursts(2)
    n = len(s.gyr)
    t = np.arange(n) / RATE
    gap_at = 4500  # a 3-s dropout (beyond gap_s = 1 s), in a rest (44-47 s)
    t[gap_at:] += 3.0
    acc = s.acc.copy()
    acc[2300:2350] = np.nan  # half a second of NaN rows, in a rest (22-25 s)
    acc[1800] = np.nan  # single bad rows in a burst
    acc[1900] = np.inf
    acc[1901] = 0.0
    acc[5000:5003, 1] = np.nan
    res = rf.fuse(s.gyr, acc, s.mag, timestamps=t, offline=True)
    clean = rf.fuse(s.gyr, s.acc, s.mag, timestamps=t, offline=True)
    assert res.quat.shape == (n, 4)
    assert np.isfinite(res.quat).all()
    assert np.isfinite(res.bias).all()
    assert res.flags[gap_at] & K.FLAG_GAP
    for rows in (slice(2300, 2350), slice(1800, 1801), slice(1900, 1902), slice(5000, 5003)):
        assert (res.flags[rows] & K.FLAG_ACC_INVALID).all()
    for r in (res, clean):
        e = _incl_deg(r.quat, s.quat)
        assert e.max() < 0.3
        assert np.sqrt(np.mean(e ** 2)) < 0.1
    d = np.degrees(rf.quaternion.angle_between(res.quat, clean.quat))
    assert d.max() < 0.3
    assert np.sqrt(np.mean(d ** 2)) < 0.05


def test_offline_six_axis_with_variable_steps_and_saturation():
    """6-axis, jittered time steps, and an accelerometer range of 10 g that the peaks of the
    10-g bursts (plus gravity) reach: those rows are flagged, give no correction and are left
    out of the zero-phase mean, which then holds the rest of their burst (0.61 deg RMS here,
    the passes alone 0.83 deg; with no saturation 0.013 against 0.56)."""
    s = _bursts(1)
    n = len(s.gyr)
    rng = np.random.default_rng(3)
    steps = (1.0 + rng.uniform(-0.2, 0.2, n)) / RATE
    t = np.concatenate([[0.0], np.cumsum(steps[1:])])
    full_scale = 10.0 * 9.81
    acc = np.clip(s.acc, -full_scale, full_scale)
    params = rf.FilterParams.offline_default(acc_range=full_scale)
    fixed = rf.fuse(s.gyr, acc, None, rate=RATE, offline=True, params=params)
    assert (fixed.flags & K.FLAG_SATURATED).any()
    assert rf.metrics.rmse(fixed.quat, s.quat).inclination_deg < 0.7
    # the same rotation per sample over the jittered steps: the rate scaled by 1/step
    jittered = rf.fuse(s.gyr * (1.0 / RATE / steps)[:, None], s.acc, None, timestamps=t,
                       offline=True)
    assert jittered.quat.shape == (n, 4)
    assert np.isfinite(jittered.quat).all()
    assert rf.metrics.rmse(jittered.quat, s.quat).inclination_deg < 0.1


def test_offline_float32_and_a_stack_of_sensors_run_the_same_round():
    s = _bursts(0, duration=40.0)
    one = rf.fuse(s.gyr, s.acc, s.mag, rate=RATE, offline=True)
    f32 = rf.fuse(s.gyr, s.acc, s.mag, rate=RATE, offline=True, dtype=np.float32)
    assert f32.quat.dtype == np.float32
    assert np.degrees(rf.quaternion.angle_between(f32.quat.astype(float), one.quat)).max() < 0.05
    stack = rf.fuse(np.stack([s.gyr, s.gyr]), np.stack([s.acc, s.acc]),
                    np.stack([s.mag, s.mag]), rate=RATE, offline=True)
    np.testing.assert_array_equal(stack.quat[1], one.quat)


def test_gravity_in_sensor_removes_an_oscillation_and_keeps_a_linear_drift():
    """Closed forms: in a fixed frame gravity plus a 1.5-Hz 10-g oscillation comes back as
    gravity; in a frame drifting at a constant rate (as an uncorrected bias turns the gyro's
    integral) the symmetric kernel keeps the direction of gravity exact away from the ends."""
    n = 6000
    t = np.arange(n) / RATE
    params = rf.FilterParams.offline_default()
    dt = np.array([1.0 / RATE])
    g = np.array([0.0, 0.0, 9.81])
    lin = 98.1 * np.sin(2 * np.pi * 1.5 * t)[:, None] * np.array([0.6, 0.0, 0.8])
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    grav, used = offline.gravity_in_sensor(q, g + lin, dt, params)
    assert used.all()
    inner = slice(1000, n - 1000)  # beyond the kernel's reach (3 boxes of 6 s: +-9 s)
    assert np.abs(grav[inner] - g).max() < 0.03  # 0.2 deg of 98 m/s^2 at the box's sidelobes
    # a sensor still, the frame turning at 0.5 deg/s about x: gravity in that frame turns
    # linearly in angle, and the symmetric kernel's mean of it points where the frame is now
    ang = np.radians(0.5) * t
    qd = np.stack([np.cos(ang / 2), np.sin(ang / 2), 0 * ang, 0 * ang], axis=1)
    grav, _ = offline.gravity_in_sensor(qd, np.tile(g, (n, 1)), dt, params)
    cos = grav[inner] @ g / (np.linalg.norm(grav[inner], axis=1) * 9.81)
    assert np.degrees(np.arccos(np.minimum(cos, 1.0))).max() < 1e-5  # the direction exact
    # (its norm shrinks by the mean of cos over the kernel, 1 - (0.5 deg/s * 3 s)^2 / 2)
    np.testing.assert_allclose(np.linalg.norm(grav[inner], axis=1),
                               9.81 * (1.0 - np.radians(1.5) ** 2 / 2), rtol=2e-6)


def test_gravity_in_sensor_skips_unusable_rows_and_gaps():
    n = 3000
    params = rf.FilterParams.offline_default()
    a = np.tile([0.0, 0.0, 9.81], (n, 1))
    a[1500:1520] = np.nan
    a[100] = 0.0
    a[200] = [1e308, 0.0, 0.0]  # beyond FEED_PLAUSIBLE
    a[2000:2200] = [0.0, 9.81, 0.0]  # a different "gravity" after the gap below
    a[2200:] = [0.0, 9.81, 0.0]
    dt = np.full(n, 1.0 / RATE)
    dt[2000] = 2.0  # a gap: the kernel must not reach across it
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    grav, used = offline.gravity_in_sensor(q, a, dt, params)
    assert not used[1500:1520].any()
    assert not used[100]
    assert not used[200]
    assert used[:100].all()
    assert used[2000:].all()
    assert np.isfinite(grav).all()  # defined at the unusable rows too, from their neighbours
    np.testing.assert_allclose(grav[:2000], np.tile([0.0, 0.0, 9.81], (2000, 1)), atol=1e-9)
    np.testing.assert_allclose(grav[2000:], np.tile([0.0, 9.81, 0.0], (n - 2000, 1)), atol=1e-9)
    # no usable row at all: nothing defined
    grav, used = offline.gravity_in_sensor(q, np.full((n, 3), np.nan), dt, params)
    assert not used.any()
    assert np.isnan(grav).all()


@pytest.mark.parametrize(("frame", "up"), [("ENU", 1.0), ("NWU", 1.0), ("NED", -1.0)])
def test_to_up_turns_only_the_inclination(frame, up):
    rng = np.random.default_rng(5)
    q = rf.quaternion.normalize(rng.normal(size=(200, 4)))
    v = rng.normal(size=(200, 3))
    out = offline._to_up(q, v, Frame.parse(frame))
    turned = rf.quaternion.rotate(out, v / np.linalg.norm(v, axis=1, keepdims=True))
    np.testing.assert_allclose(turned, np.tile([0.0, 0.0, up], (200, 1)), atol=1e-12)
    # the rotor applied is about a horizontal axis: its earth-frame z component is zero
    r = rf.quaternion.multiply(out, rf.quaternion.conjugate(q))
    np.testing.assert_allclose(r[:, 3], 0.0, atol=1e-12)
    v[3] = np.nan
    np.testing.assert_array_equal(offline._to_up(q, v, Frame.parse(frame))[3], q[3])
    assert math.isclose(float(np.linalg.norm(out[0])), 1.0, rel_tol=1e-12)


@pytest.mark.parametrize("frame", ["NED", "NWU"])
def test_offline_result_is_the_same_orientation_in_every_earth_frame(frame):
    """The zero-phase round's last turn points gravity up in the output frame (NED's up is −z):
    once re-expressed in ENU, the orientation must not depend on the frame asked for."""
    s = _bursts(0, duration=40.0)
    enu = rf.fuse(s.gyr, s.acc, s.mag, rate=RATE, offline=True)
    other = rf.fuse(s.gyr, s.acc, s.mag, rate=RATE, offline=True, frame=frame)
    back = rf.conventions.change_frame(other.quat, frame, "ENU")
    assert np.degrees(rf.quaternion.angle_between(back, enu.quat)).max() < 1e-9


def _variance_by_recursion(gate: np.ndarray, kh: np.ndarray, p0: float) -> np.ndarray:
    out, p = np.empty(len(gate)), p0
    for i, (g, k) in enumerate(zip(np.nan_to_num(gate), kh, strict=True)):
        p = (1.0 - k * g) ** 2 * p + 1.0
        out[i] = p
    return out


@pytest.mark.parametrize("block", [1, 7, 1024])
def test_heading_variance_is_the_recursion_in_closed_form(block):
    rng = np.random.default_rng(2)
    n = 3000
    gate = rng.uniform(0.0, 1.0, n) * (rng.uniform(size=n) > 0.4)
    gate[::97] = np.nan  # no heading rotor: no correction
    kh = rng.uniform(1e-4, 0.05, n)
    out = offline.heading_variance(gate, kh, p0=12.5, block=block)
    np.testing.assert_allclose(out, _variance_by_recursion(gate, kh, 12.5), rtol=1e-12)


def test_heading_variance_grows_without_corrections_and_settles_with_them():
    n = 5000
    closed = offline.heading_variance(np.zeros(n), np.full(n, 0.01), p0=3.0)
    np.testing.assert_allclose(closed, 3.0 + np.arange(1, n + 1), rtol=1e-12)
    open_ = offline.heading_variance(np.ones(n), np.full(n, 0.01), p0=1e6)
    assert abs(open_[-1] - 1.0 / (1.0 - 0.99**2)) < 1e-9 * open_[-1]  # forgets p0, settles


@pytest.mark.parametrize("seed", [5, 6])
def test_offline_learns_a_bias_on_when_the_recording_never_rests(seed):
    # with no rest the first round's bias comes from motion alone; the second round (gravity
    # from the zero-phase mean) used to drop the bias integral, keeping that estimate's error
    # (0.4-1.7 °/s per axis, 3.0-3.7° RMS here); it goes on learning it now
    rate = 100.0
    q = sim.random_motion(300.0, rate, max_rate_dps=100.0, seed=100 + seed)
    bias = np.radians([3.0, -4.0, 5.0])
    s = sim.imu_from_trajectory(q, rate, noise=sim.SensorNoise.mpu9250(rate, bias_dps=np.degrees(bias)),
                                seed=seed)
    res = rf.fuse(s.gyr, s.acc, s.mag, rate=rate, offline=True)
    assert not (res.flags & K.FLAG_REST).any()
    e = rf.metrics.sample_errors(res.quat, s.quat).total_deg[int(10 * rate):]
    assert np.sqrt(np.mean(e**2)) < 2.0
    assert np.degrees(np.abs(res.bias[-1] - bias)).max() < 0.5


def test_one_blended_correction_takes_the_plain_mean_of_the_passes():
    # with tau_heading=None (the paper's one blend) the kernel reports no heading gate, and both
    # passes correct their heading alike every sample: no pass is weighted over the other
    s = _bursts(0, duration=30.0)
    params = rf.FilterParams.paper()
    dt, frame = np.array([1.0 / RATE]), rf.Frame.ENU
    st = initial_state(None, frame)
    offline.run_pass(s.gyr, s.acc, s.mag, dt, params, frame, st)
    stb = offline._reverse_state(st)
    gb = np.empty_like(s.gyr)
    gb[1:], gb[0] = -s.gyr[:0:-1], stb[K.S_BX:K.S_BZ + 1]
    back = offline.run_pass(gb, s.acc[::-1], s.mag[::-1], dt, params, frame, stb)
    fwd = offline.run_pass(s.gyr, s.acc, s.mag, dt, params, frame, offline._reverse_state(stb))
    qb = back.quat[::-1] * np.sign(np.sum(back.quat[::-1] * fwd.quat, axis=1))[:, None]
    mean = (fwd.quat + qb) / np.linalg.norm(fwd.quat + qb, axis=1)[:, None]
    res = rf.fuse(s.gyr, s.acc, s.mag, rate=RATE, offline=True, params=params)
    np.testing.assert_allclose(res.quat, mean, atol=1e-12)

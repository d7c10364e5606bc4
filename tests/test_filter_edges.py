"""Every documented rule of the filter at its edge: just inside and just outside.

The sensor data and the truth are built here with scipy (``helpers``), and the expected numbers
from closed forms, never from rotorfusion itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import FIELD, GRAVITY, angle_deg, simulate_acc_mag
from scipy.spatial.transform import Rotation

import rotorfusion as rf
from rotorfusion.filters import kernel as K

#: The paper's single blend, accurate rotor and square root, no extensions.
PLAIN = rf.FilterParams.paper(gyro_rotor="exact", inv_sqrt="exact", tau=1.0)


def still(n: int, rotation: Rotation | None = None, frame: str = "ENU"):
    """``n`` samples of a sensor held still at ``rotation`` (identity: sensor axes = ENU)."""
    r = Rotation.identity() if rotation is None else rotation
    acc, mag = simulate_acc_mag(Rotation.concatenate([r] * n), frame)
    return np.zeros((n, 3)), acc, mag, r.as_quat(scalar_first=True)


def heading_error(theta_deg: float) -> np.ndarray:
    """Sensor-to-ENU orientation of a sensor whose axes are ENU but seen turned about up."""
    return Rotation.from_rotvec([0.0, 0.0, math.radians(theta_deg)]).as_quat(scalar_first=True)


def blend_closed_form(theta0: float, k: float, n: int) -> np.ndarray:
    """Angles after each of ``n`` blends ``normalize((1 − k) e + k·1)`` of an error rotor ``e``
    about a fixed axis with the identity: ``θ' = 2 atan2((1 − k) sin(θ/2), (1 − k) cos(θ/2) + k)``."""
    out, th = np.empty(n), theta0
    for i in range(n):
        th = 2.0 * math.atan2((1.0 - k) * math.sin(th / 2), (1.0 - k) * math.cos(th / 2) + k)
        out[i] = th
    return np.degrees(out)


# --- the gyro's and the accelerometer's full scale ------------------------------------------


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_gyr_range_component_at_full_scale_is_saturated_just_below_is_not(axis, sign):
    full = np.radians(250.0)  # the coefficient the filter derives from gyr_range_dps
    g, a, m, _ = still(4)
    g[1, axis] = sign * full
    g[2, axis] = sign * np.nextafter(full, 0.0)
    params = rf.FilterParams(gyr_range_dps=250.0)
    res = rf.fuse(g, a, m, rate=100.0, params=params)
    assert res.flags[1] & K.FLAG_SATURATED
    assert not res.flags[2] & K.FLAG_SATURATED
    assert not res.flags[3] & K.FLAG_SATURATED
    # integrated as read: the same orientation as with a full scale no reading reaches (a
    # finite one, so that the same build runs: without any, the presets' own build does, which
    # fuses multiply-adds and equals the generic build to 1e-12, not to the bit; _engine_spec.h)
    free = rf.fuse(g, a, m, rate=100.0, params=params.replace(gyr_range_dps=1e30))
    assert not (free.flags & K.FLAG_SATURATED).any()
    np.testing.assert_array_equal(res.quat, free.quat)
    assert res.valid.tolist() == [True, False, True, True]


def test_readings_whose_norm_but_no_component_reaches_the_full_scale_are_not_saturated():
    """The filter first tests |v|² < full scale² (one test for the usual sample); a reading
    whose norm is beyond the full scale while every component is below it must then pass the
    component-wise check: not flagged, integrated and corrected as usual."""
    g, a, m, _ = still(6)
    full_g, full_a = np.radians(250.0), 16.0
    g[2:4] = 0.9 * full_g * np.array([1.0, -1.0, 1.0])  # |g| = 1.56 full scale
    a[2:4] = 0.9 * full_a * np.array([-1.0, 1.0, 1.0])  # |a| = 24.9 m/s²: plausible, 1.56 full scale
    params = rf.FilterParams(gyr_range_dps=250.0, acc_range=full_a)
    res = rf.fuse(g, a, m, rate=100.0, params=params)
    assert not (res.flags & (K.FLAG_SATURATED | K.FLAG_ACC_INVALID | K.FLAG_GYR_INVALID)).any()
    free = rf.fuse(g, a, m, rate=100.0, params=params.replace(gyr_range_dps=1e30, acc_range=1e30))
    np.testing.assert_array_equal(res.quat, free.quat)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_below_scale_never_passes_a_component_at_or_beyond_the_full_scale(dtype):
    """The one-test check is sufficient in the float and the double build: whenever it passes,
    every component is below the full scale — also for components one ulp either side of it,
    where the rounded squares decide."""
    rng = np.random.default_rng(3)
    below = K.below_scale.py_func
    passed = 0
    for _ in range(4000):
        s = dtype(10.0 ** rng.uniform(-3, 4))
        near = [np.nextafter(s, dtype(0)), s, np.nextafter(s, dtype(np.inf))]
        x = near[rng.integers(3)] * dtype(rng.choice([-1.0, 1.0]))
        y, z = (dtype(v) for v in s * rng.uniform(-1, 1, 2) * rng.choice([0.0, 1e-4, 0.5], 2))
        comps = [x, y, z]
        rng.shuffle(comps)
        ok = below(comps[0], comps[1], comps[2], s)
        assert not ok or max(abs(c) for c in comps) < s, (comps, s)
        passed += bool(ok)
    assert passed > 100  # the nextafter-below cases with small others do pass


def test_a_non_finite_gyro_component_beside_a_saturated_one_is_invalid_not_saturated():
    """The one-test path must keep the order of the checks: a non-finite gyro holds the state
    and is flagged invalid, whatever its other components read."""
    g, a, m, _ = still(4)
    g[2] = [np.nan, np.radians(300.0), 0.0]
    res = rf.fuse(g, a, m, rate=100.0, params=rf.FilterParams(gyr_range_dps=250.0))
    assert res.flags[2] & K.FLAG_GYR_INVALID
    assert not res.flags[2] & K.FLAG_SATURATED
    np.testing.assert_array_equal(res.quat[2], res.quat[1])  # held


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_acc_range_component_at_full_scale_gives_no_correction(axis):
    full = 16.0
    g, a, m, _ = still(4)
    a[1, axis] = -full
    a[2, axis] = np.nextafter(full, 0.0)
    res = rf.fuse(g, a, m, rate=100.0, params=PLAIN.replace(acc_range=full), q0=heading_error(10.0))
    assert res.flags[1] & K.FLAG_SATURATED
    assert res.flags[1] & K.FLAG_ACC_INVALID
    assert not res.flags[2] & (K.FLAG_SATURATED | K.FLAG_ACC_INVALID)
    # no correction at sample 1: the heading error of sample 0 is kept exactly
    e = angle_deg(res.quat, np.tile([1.0, 0, 0, 0], (4, 1)))
    assert e[1] == pytest.approx(e[0], abs=1e-12)
    assert e[0] < 10.0 - 0.05  # where a correction is applied, it is seen


# --- the 1/8 … 8 plausibility band of |acc| and |mag| ---------------------------------------


@pytest.mark.parametrize("params", [PLAIN, rf.FilterParams()], ids=["plain", "default"])
@pytest.mark.parametrize(("scale", "plausible"), [(7.9, True), (8.1, False),
                                                  (1 / 7.9, True), (1 / 8.1, False)])
def test_acc_norm_plausibility_band_edges(params, scale, plausible):
    g, a, m, _ = still(6)
    a[3] *= scale
    res = rf.fuse(g, a, m, rate=100.0, params=params)
    assert bool(res.flags[3] & K.FLAG_ACC_INVALID) is not plausible
    assert not res.flags[[1, 2, 4, 5]].any() & K.FLAG_ACC_INVALID


@pytest.mark.parametrize("params", [PLAIN, rf.FilterParams(mag_norm_tol=0.0)],
                         ids=["plain", "default"])
@pytest.mark.parametrize(("scale", "plausible"), [(7.9, True), (8.1, False),
                                                  (1 / 7.9, True), (1 / 8.1, False)])
def test_mag_norm_plausibility_band_edges(params, scale, plausible):
    g, a, m, _ = still(6)
    m[3] *= scale
    res = rf.fuse(g, a, m, rate=100.0, params=params)
    assert bool(res.flags[3] & K.FLAG_MAG_INVALID) is not plausible
    assert not res.flags[[1, 2, 4, 5]].any() & K.FLAG_MAG_INVALID


def test_implausible_acc_sample_leaves_the_prediction_untouched():
    """Outside the band there is no correction: the heading error of the sample before stays."""
    g, a, m, _ = still(3)
    a[1] *= 8.1
    res = rf.fuse(g, a, m, rate=100.0, params=PLAIN, q0=heading_error(10.0))
    e = angle_deg(res.quat, np.tile([1.0, 0, 0, 0], (3, 1)))
    assert e[1] == pytest.approx(e[0], abs=1e-12)
    assert e[0] < 10.0 - 0.05
    assert e[2] < e[1] - 0.05


# --- the weight law 1 − exp(−dt/τ), where dt/τ is not small -----------------------------------


@pytest.mark.parametrize("tau", [0.5, 2.0])
def test_weight_law_single_blend_at_10hz_matches_closed_form(tau):
    rate, n = 10.0, 20
    g, a, m, _ = still(n)
    res = rf.fuse(g, a, m, rate=rate, params=PLAIN.replace(tau=tau), q0=heading_error(20.0))
    k = 1.0 - math.exp(-1.0 / (rate * tau))  # dt/τ = 0.2 would be 10 % larger at τ = 0.5
    expected = blend_closed_form(math.radians(20.0), k, n)
    np.testing.assert_allclose(angle_deg(res.quat, np.tile([1.0, 0, 0, 0], (n, 1))), expected,
                               rtol=0, atol=1e-9)


def test_weight_law_heading_correction_at_10hz_matches_closed_form():
    rate, n = 10.0, 20
    g, a, m, _ = still(n)
    params = rf.FilterParams(tau=2.0, tau_heading=0.5, bias_tau_motion=math.inf)
    res = rf.fuse(g, a, m, rate=rate, params=params, q0=heading_error(20.0))
    expected = blend_closed_form(math.radians(20.0), 1.0 - math.exp(-0.2), n)
    np.testing.assert_allclose(angle_deg(res.quat, np.tile([1.0, 0, 0, 0], (n, 1))), expected,
                               rtol=0, atol=1e-9)


def test_weight_law_inclination_correction_at_10hz_matches_closed_form():
    """A tilt error about north (sensor y): the inclination rotor is the truth itself."""
    rate, n = 10.0, 20
    g, a, _, _ = still(n)
    q0 = Rotation.from_rotvec([0.0, math.radians(20.0), 0.0]).as_quat(scalar_first=True)
    params = rf.FilterParams(tau=0.5, tau_heading=4.0, acc_lp_tau=0.0, bias_tau_motion=math.inf)
    res = rf.fuse(g, a, rate=rate, params=params, q0=q0)
    expected = blend_closed_form(math.radians(20.0), 1.0 - math.exp(-0.2), n)
    np.testing.assert_allclose(angle_deg(res.quat, np.tile([1.0, 0, 0, 0], (n, 1))), expected,
                               rtol=0, atol=1e-9)


def test_weight_law_streaming_update_with_its_own_dt():
    g, a, m, _ = still(10)
    f = rf.RotorFilter(PLAIN.replace(tau=0.5), q0=heading_error(20.0))
    out = np.array([f.update(g[i], a[i], m[i], dt=0.1 if i % 2 else 0.3).copy() for i in range(10)])
    th, expected = math.radians(20.0), []
    for i in range(10):
        k = 1.0 - math.exp(-(0.1 if i % 2 else 0.3) / 0.5)
        th = math.radians(blend_closed_form(th, k, 1)[0])
        expected.append(math.degrees(th))
    np.testing.assert_allclose(angle_deg(out, np.tile([1.0, 0, 0, 0], (10, 1))), expected,
                               rtol=0, atol=1e-9)


# --- rest detection and the bias clip -------------------------------------------------------


def rest_run(offset_dps, params, seconds=8.0, rate=100.0, axis=2):
    n = int(seconds * rate)
    g, a, m, q = still(n)
    g[:, axis] = math.radians(offset_dps)
    return rf.fuse(g, a, m, rate=rate, params=params), q


@pytest.mark.parametrize(("offset_dps", "rests"), [(4.9, True), (5.1, False)])
def test_rest_needs_the_lowpassed_rate_within_bias_clip_dps(offset_dps, rests):
    res, _ = rest_run(offset_dps, rf.FilterParams(bias_tau_motion=math.inf), seconds=16.0)
    assert bool((res.flags & K.FLAG_REST).any()) is rests
    if rests:  # and then the bias estimate converges to the offset
        np.testing.assert_allclose(np.degrees(res.bias[-1]), [0.0, 0.0, offset_dps], atol=1e-3)
    else:
        assert not res.bias.any()


@pytest.mark.parametrize(("clip", "rests"), [(3.1, True), (2.9, False)])
def test_rest_with_a_smaller_bias_clip(clip, rests):
    res, _ = rest_run(3.0, rf.FilterParams(bias_clip_dps=clip))
    assert bool((res.flags & K.FLAG_REST).any()) is rests


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize(("amplitude", "rests"), [(0.9, True), (1.1, False)])
def test_rest_gyr_dps_threshold_on_the_deviation(amplitude, rests, axis):
    """A gyro alternating ±A about 0 deviates by ~A from its low-pass: rest only below 2 °/s."""
    n = 800
    g, a, m, _ = still(n)
    g[:, axis] = np.radians(2.0 * amplitude) * np.where(np.arange(n) % 2, 1.0, -1.0)
    res = rf.fuse(g, a, m, rate=100.0, params=rf.FilterParams())
    assert bool((res.flags & K.FLAG_REST).any()) is rests


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize(("amplitude", "rests"), [(0.9, True), (1.1, False)])
def test_rest_acc_threshold_on_the_deviation(amplitude, rests, axis):
    n = 800
    g, a, m, _ = still(n)
    a[:, axis] += 0.5 * amplitude * np.where(np.arange(n) % 2, 1.0, -1.0)
    res = rf.fuse(g, a, m, rate=100.0, params=rf.FilterParams())
    assert bool((res.flags & K.FLAG_REST).any()) is rests


def test_rest_declared_after_rest_min_s_of_stillness():
    """The low-passes start at the first sample, so constant readings are still from sample 0
    and rest is declared once ``rest_min_s`` of them have been seen."""
    n = 600
    g, a, m, _ = still(n)
    res = rf.fuse(g, a, m, rate=100.0, params=rf.FilterParams(rest_min_s=2.0))
    first_rest = int(np.flatnonzero(res.flags & K.FLAG_REST)[0])
    assert first_rest in (199, 200)  # 2 s of 0.01 s steps (rounding of the sum)
    assert (res.flags[first_rest:] & K.FLAG_REST).all()


def test_bias_clip_limits_the_motion_bias_estimate():
    from helpers import scipy_motion
    bias = np.radians([3.0, -2.0, 1.0])
    rec = scipy_motion(60.0, 100.0, seed=4, max_rate_dps=60.0, gyr_bias=tuple(bias))
    kw = {"tau": 1.0, "rest_bias": False, "bias_tau_motion": 5.0}
    clipped = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate,
                      params=rf.FilterParams(bias_clip_dps=1.0, **kw))
    largest = np.degrees(np.abs(clipped.bias)).max(axis=1)  # (the clip holds each axis)
    assert largest.max() <= 1.0 * (1 + 1e-12)
    assert largest[-1000:].min() > 0.99  # pushed against the clip, never past it
    free = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate,
                   params=rf.FilterParams(bias_clip_dps=10.0, **kw))
    assert np.degrees(np.linalg.norm(free.bias[-1])) > 2.0  # the clip, not the data, held it


def test_bias_tau_rest_sets_the_convergence_of_the_rest_bias():
    """At rest the estimate follows the gyro low-pass (k = dt/0.5 s, starting at the first
    sample): with the weight 1/(samples of rest so far) until that is below dt/τ_b, then dt/τ_b
    (the mean of a short rest, then a first-order recursion). The offset steps from 1 to
    1.5 °/s after 10 s (less than the rest threshold, so the rest goes on): written out."""
    rate, n, tau_b, rest_min = 100.0, 2000, 2.0, 1.5
    g, a, m, _ = still(n)
    offset = np.where(np.arange(n) < 1000, 1.0, 1.5)
    g[:, 2] = np.radians(offset)
    res = rf.fuse(g, a, m, rate=rate,
                  params=rf.FilterParams(bias_tau_rest=tau_b, bias_tau_motion=math.inf,
                                         rest_min_s=rest_min))
    rest = np.flatnonzero(res.flags & K.FLAG_REST)
    i0 = int(rest[0])
    assert (np.diff(rest) == 1).all()
    assert rest[-1] == n - 1
    dt, k = 1.0 / rate, 1.0 / (rate * 0.5)
    lowpass, lp = np.empty(n), offset[0]
    for i in range(n):
        lp += (k if i else 1.0) * (offset[i] - lp)
        lowpass[i] = lp
    expected, b = np.zeros(n), 0.0
    for i in range(i0, n):
        tr = (i + 1) * dt - rest_min + dt  # the rest so far, counted from the declaration
        kb = dt / tr if tr / tau_b < 1.0 else dt / tau_b
        b += kb * (lowpass[i] - b)
        expected[i] = b
    np.testing.assert_allclose(np.degrees(res.bias[:, 2]), expected, rtol=1e-9, atol=1e-12)
    assert expected[999] == pytest.approx(1.0, abs=1e-9)  # the mean of a constant offset


# --- a NaN sample never poisons the state -----------------------------------------------------

#: where the bad sample is: the first sample, the first after a 3 s gap, during rest
WHERE = {"first": 0, "after_gap": 300, "rest": 700}
GAP_AT = 300


def nan_case(component, axis, where, value=np.nan):
    rate, n = 100.0, 1400
    rotation = Rotation.from_rotvec([0.3, -0.2, 1.0])
    g, a, m, q = still(n, rotation)
    g[:] = np.radians([0.5, -0.4, 0.3])  # a gyro offset the rest-bias estimate must find
    t = np.arange(n) / rate
    t[GAP_AT:] += 3.0
    {"gyr": g, "acc": a, "mag": m}[component][WHERE[where], axis] = value
    return g, a, m, t, q


@pytest.mark.parametrize("with_q0", [False, True], ids=["no_q0", "q0"])
@pytest.mark.parametrize("where", list(WHERE))
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("component", ["gyr", "acc", "mag"])
def test_nan_component_never_poisons_fuse(component, axis, where, with_q0):
    g, a, m, t, q = nan_case(component, axis, where)
    i = WHERE[where]
    q0 = q if with_q0 else None
    res = rf.fuse(g, a, m, timestamps=t, q0=q0)
    bad = {"gyr": K.FLAG_GYR_INVALID, "acc": K.FLAG_ACC_INVALID, "mag": K.FLAG_MAG_INVALID}
    assert res.flags[i] & bad[component]
    assert np.isfinite(res.quat[i + 1:]).all()
    assert np.isfinite(res.bias).all()
    assert np.isfinite(res.gate).all()
    assert np.isfinite(res.mag_offset).all()
    # rest is still detected afterwards and the bias estimate finds the offset
    assert (res.flags[i + 1:] & K.FLAG_REST).any()
    np.testing.assert_allclose(np.degrees(res.bias[-1]), [0.5, -0.4, 0.3], atol=2e-3)
    assert angle_deg(res.quat[-1], q) < 0.1  # 0.05° here (the default's convergence in 14 s)


@pytest.mark.parametrize("with_q0", [False, True], ids=["no_q0", "q0"])
@pytest.mark.parametrize("where", list(WHERE))
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("component", ["gyr", "acc", "mag"])
@pytest.mark.parametrize("value", [np.nan, np.inf], ids=["nan", "inf"])
def test_nan_component_never_poisons_update(component, axis, where, with_q0, value):
    g, a, m, t, q = nan_case(component, axis, where, value)
    f = rf.RotorFilter(q0=q if with_q0 else None)
    dts = np.diff(t, prepend=t[0] - 0.01)
    out = np.array([f.update(g[i], a[i], m[i], dt=dts[i]) for i in range(len(t))])
    internal = np.asarray(f.state["internal"])
    assert np.isfinite(internal).all()
    assert np.isfinite(out[WHERE[where] + 1:]).all()
    np.testing.assert_allclose(np.degrees(f.state["gyr_bias"]), [0.5, -0.4, 0.3], atol=2e-3)
    batch = rf.fuse(g, a, m, timestamps=t, q0=q if with_q0 else None)
    np.testing.assert_allclose(out[WHERE[where] + 1:], batch.quat[WHERE[where] + 1:], rtol=0,
                               atol=1e-12)


@pytest.mark.parametrize("component", ["gyr", "acc"])
def test_gap_followed_by_an_invalid_sample_still_reinitialises(component):
    """The sensor turned 1 rad during a dropout; the first sample after it is unusable: the
    filter must start again from the next valid one, not carry the old orientation on."""
    n, rate = 400, 100.0
    angle = np.where(np.arange(n) < 200, 0.0, 1.0)
    truth = Rotation.from_rotvec(np.outer(angle, [0.0, 0.0, 1.0]))
    acc, mag = simulate_acc_mag(truth, "ENU")
    g = np.zeros((n, 3))
    t = np.arange(n) / rate
    t[200:] += 5.0
    (g if component == "gyr" else acc)[200, 2] = np.nan
    res = rf.fuse(g, acc, mag, timestamps=t)
    assert res.flags[200] & K.FLAG_GAP
    e = angle_deg(res.quat[201:], truth.as_quat(scalar_first=True)[201:])
    assert e.max() < 1e-6


def test_field_and_gravity_of_the_helpers_are_what_the_band_tests_assume():
    _g, a, m, _ = still(2)
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), GRAVITY)
    np.testing.assert_allclose(np.linalg.norm(m, axis=1), FIELD)


@pytest.mark.parametrize(("excess", "expected"), [(1.0, 0.5), (1.5, 0.25), (3.0, 0.25), (6.0, 0.25),
                                                  (-1.0, 0.5), (-1.5, 0.25), (-3.0, 0.25)])
def test_heading_gate_falls_linearly_with_the_acceleration_to_its_floor(excess, expected):
    """| |acc| − g | of ``excess`` m/s² against acc_tol = 2: the heading weight is
    1 − excess/2, never below a quarter (HEADING_ACC_FLOOR), so long accelerations still
    correct the heading."""
    g, a, m, _ = still(600)
    a[300:] *= (GRAVITY + excess) / GRAVITY
    res = rf.fuse(g, a, m, rate=100.0, params=rf.FilterParams(acc_tol=2.0))
    np.testing.assert_allclose(res.gate[1:300, 1], 1.0, rtol=0, atol=1e-12)  # 0: initialised
    # until the constant acceleration looks like rest and becomes the gravity reference
    assert not (res.flags[300:450] & K.FLAG_REST).any()
    np.testing.assert_allclose(res.gate[300:450, 1], expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize(("step", "gap"), [(1.0, False), (1.0 + 2.0**-7, True), (0.5, False)])
def test_gap_s_edge_a_step_longer_than_gap_s_reinitialises(step, gap):
    g, a, m, _ = still(20)
    t = np.arange(20) / 128.0  # binary fractions: every step is exact
    t[10:] += step - 1.0 / 128.0
    res = rf.fuse(g, a, m, timestamps=t, params=rf.FilterParams(gap_s=1.0))
    assert bool(res.flags[10] & K.FLAG_GAP) is gap
    assert bool(res.flags[10] & K.FLAG_INITIALIZED) is gap
    assert not (res.flags[np.arange(20) != 10] & K.FLAG_GAP).any()
    f = rf.RotorFilter(rf.FilterParams(gap_s=1.0))
    f.update(g[0], a[0], m[0], dt=1.0 / 128.0)
    f.update(g[1], a[1], m[1], dt=step)
    assert bool(f.flags & K.FLAG_GAP) is gap


def test_magnetic_reference_does_not_follow_a_disturbance():
    """A field 1.3 times stronger for 10 s closes the heading gate (mag_norm_tol = 0.1); the
    reference stays where it was, so the gate is fully open again as soon as the field is back
    (the heading reads the mean field of each correction period, 0.02 s: the first period that
    holds only the field that is back opens it)."""
    g, a, m, _ = still(3000)
    m[1000:2000] *= 1.3
    res = rf.fuse(g, a, m, rate=100.0, params=rf.FilterParams(mag_norm_tol=0.1, dip_tol=0.1))
    period = round(K.CORRECTION_PERIOD * 100.0)
    np.testing.assert_allclose(res.gate[1000 + period:2000, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(res.gate[2000 + 2 * period:, 1], 1.0, atol=1e-9)


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


@pytest.mark.parametrize("isqrt", ["exact", "quake"])
def test_heading_arc_gives_the_triad_rotor_of_the_predicted_up_and_the_field(isqrt):
    """``d ⊗ p`` from the field's horizontal part seen from ``p`` is TRIAD's rotor of p's up and
    the field (what the heading correction used before), for any heading error up to a half
    turn, and ``d`` has ``w ≥ 0``: stateful against ``p`` without a test."""
    from rotorfusion import _scalar
    from rotorfusion.vectors.dcm import triad_rotor

    code = {"exact": _scalar.ISQRT_EXACT, "quake": _scalar.ISQRT_QUAKE}[isqrt]
    tol = 1e-12 if isqrt == "exact" else 5e-3  # (the bit trick's 1.8e-3, before Newton)
    rng = np.random.default_rng(5)
    p_rot = Rotation.random(300, random_state=6)
    for i, rot in enumerate(p_rot):
        x, y, z, w = rot.as_quat()
        p = np.array([w, x, y, z])
        m = rng.normal(size=3) * 40.0
        if i % 50 == 0:  # the field pointing (almost) south of p's north: near a half turn
            m = -rot.inv().apply([1.0, 0.0, 0.0]) * 30.0 + rot.inv().apply([0, 1e-7, 20.0])
        north, west, up = (rot.inv().apply(e) for e in np.eye(3))  # p's rows, sensor coordinates
        dw, dz, ok = K.heading_arc.py_func(north @ m, west @ m, m @ m, code)
        assert ok
        assert dw >= 0.0
        s = _qmul([dw, 0.0, 0.0, dz], p)
        t = np.array(triad_rotor.py_func(*up, *m, True, code)[:4])
        assert abs(abs(s @ t) - 1.0) < tol, (i, s, t)
    # a field along p's up has no heading: rejected as TRIAD rejects it
    assert not K.heading_arc.py_func(0.0, 0.0, 2500.0, _scalar.ISQRT_EXACT)[2]


# -- the corrections' period (kernel.CORRECTION_PERIOD) ----------------------------------------


def _still_from(q0: np.ndarray, rate: float, seconds: float):
    n = round(seconds * rate)
    gyr, acc, mag, _ = still(n)
    f = rf.RotorFilter(rate=rate, q0=q0)
    out = np.array([f.update(gyr[i], acc[i], mag[i]) for i in range(n)])
    return np.arange(1, n + 1) / rate, out


@pytest.mark.parametrize("rate", [2000 / 7, 100.0, 50.0])
def test_heading_converges_with_its_time_constant_at_every_rate(rate):
    """The corrections run once per 0.02 s with the weight of every sample since their last run
    (1 − Π(1 − k)), so a heading offset of a still sensor decays as exp(−t / tau_heading) at 286,
    100 and 50 Hz alike (a run with one sample's weight would decay ~6× slower at 286 Hz)."""
    tau_h = rf.FilterParams().tau_heading
    t, out = _still_from(heading_error(30.0), rate, 8.0)
    yaw = np.degrees(Rotation.from_quat(out, scalar_first=True).as_rotvec()[:, 2])
    for s in (1.0, 2.0, 4.0, 8.0):
        i = int(np.searchsorted(t, s - 1e-9))
        want = 30.0 * math.exp(-t[i] / tau_h)
        assert yaw[i] == pytest.approx(want, rel=0.015, abs=0.02), (rate, s)


def test_tilt_response_does_not_depend_on_the_rate():
    """A 10° tilt offset of a still sensor: the inclination loop (with the acc's earth-frame
    low-pass, second order) gives the same response at 286 Hz, where the corrections run every
    sixth sample, as at 50 Hz, where they run every sample."""
    q0 = Rotation.from_euler("x", 10, degrees=True).as_quat(scalar_first=True)
    curves = []
    for rate in (2000 / 7, 50.0):
        t, out = _still_from(q0, rate, 20.0)
        up = Rotation.from_quat(out, scalar_first=True).apply([0.0, 0.0, 1.0])
        tilt = np.degrees(np.arccos(np.clip(up[:, 2], -1.0, 1.0)))
        curves.append(np.interp(np.arange(0.5, 20.0, 0.25), t, tilt))
    assert curves[0][0] > 9.0  # it does converge
    assert curves[0][-1] < 1.0
    np.testing.assert_allclose(curves[0], curves[1], atol=0.08)


def test_each_sample_without_a_field_is_flagged_between_the_corrections():
    """The heading is corrected once per 0.02 s, but every sample's flags and heading gate say
    whether that sample had a usable field: a NaN field at any phase of the period is flagged and
    gated to 0, and changes nothing else."""
    rate = 2000 / 7
    n = round((rf.FilterParams().tau_heading + 2.0) * rate)  # past the start-ups (every sample)
    window = range(n - 12, n)  # two periods, every phase
    gyr, acc, mag, _ = still(n)
    ref = rf.fuse(gyr, acc, mag, rate=rate)
    f = rf.RotorFilter(rate=rate)  # which samples of the window the corrections skip
    skipped = []
    for i in range(n):
        f.update(gyr[i], acc[i], mag[i])
        if i in window:
            skipped.append(f.state["internal"][K.S_CDT] > 0.0)
    assert 8 <= sum(skipped) <= 10  # (five or six samples a period, one of them a run)
    for i in window:
        m = mag.copy()
        m[i] = np.nan
        res = rf.fuse(gyr, acc, m, rate=rate)
        assert res.flags[i] & K.FLAG_MAG_INVALID, i
        assert res.gate[i, 1] == 0.0, i
        others = np.arange(n) != i
        assert not (res.flags[others] & K.FLAG_MAG_INVALID).any(), i
        assert angle_deg(res.quat, ref.quat).max() < 1e-3, i


def test_heading_noise_is_that_of_a_correction_every_sample():
    """The heading corrections run once per 0.02 s but read the mean of every field since their
    last run (summed in the frame of the prediction), so a still sensor's heading noise is that
    of a first-order filter fed every sample: ``σ_h·√(k/(2 − k))`` with ``σ_h = σ / |horizontal
    field|`` per sample and ``k = 1 − exp(−dt/τ_heading)``. (One sample per run would give
    √6 ≈ 2.4 times that at 286 Hz.)"""
    rate, sigma = 2000 / 7, 0.05  # µT per axis: small, so that the gates stay near 1
    gyr, acc, mag, _ = still(int(300 * rate))
    mag = mag + np.random.default_rng(3).normal(0.0, sigma, mag.shape)
    res = rf.fuse(gyr, acc, mag, rate=rate)
    yaw = Rotation.from_quat(res.quat[int(60 * rate):], scalar_first=True).as_rotvec()[:, 2]
    tau_h = rf.FilterParams().tau_heading
    k = 1.0 - math.exp(-1.0 / (rate * tau_h))
    horizontal = FIELD * math.cos(math.radians(60.0))  # (helpers' dip)
    want = sigma / horizontal * math.sqrt(k / (2.0 - k))
    assert np.std(yaw) == pytest.approx(want, rel=0.25)


@pytest.mark.parametrize(("rate", "between_runs"), [(2000 / 7, True), (50.0, False)])
def test_hard_iron_reading_falls_between_two_runs_of_the_corrections(rate, between_runs):
    """The hard-iron fit reads a field once per 0.1 s. At 286 Hz, once the start-up is over, the
    reading falls in a sample between two runs of the corrections (so that no update does both:
    the worst case of an update on a microcontroller); at 50 Hz, where the corrections run in
    every sample, it falls in the run 0.02 s later."""
    from rotorfusion import simulate as sim
    from rotorfusion.conventions import Frame
    from rotorfusion.filters import coefficients as CO
    from rotorfusion.filters.engine import engine

    if engine is None:
        pytest.skip("the C engine was not built here")
    s = sim.imu_from_trajectory(sim.hand_experiment(rate), rate)
    params = rf.FilterParams()
    cf = CO.coefficients(params, Frame.ENU, True)
    dt = np.full(len(s.gyr), 1.0 / rate)
    k = CO.measurement_weight(params, dt)
    st = CO.initial_state(None, Frame.ENU)
    reads, in_run = [], []
    for i in range(len(dt)):
        before = st[K.S_HDT]
        engine.step(st, cf, s.gyr[i], s.acc[i], s.mag[i], dt[i], k[i, 0], k[i, 1])
        if before > 0.0 and st[K.S_HDT] == 0.0:
            reads.append(i)
            in_run.append(st[K.S_CDT] == 0.0)
    late = np.array(reads) > 6.0 * rate  # (past the heading's start-up, which runs every sample)
    assert late.sum() > 20
    assert not np.array(in_run)[late].any() if between_runs else np.array(in_run)[late].all()
    spacing = np.diff(np.array(reads)[late]) / rate
    assert spacing.min() >= K.HARD_IRON_PERIOD - 0.5 / rate
    assert spacing.max() <= K.HARD_IRON_PERIOD + K.CORRECTION_PERIOD + 1.5 / rate

"""The stateful rotor filter against simulated motions with known truth."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from helpers import angle_deg

import rotorfusion as rf
from rotorfusion import quaternion as quat
from rotorfusion import simulate as sim
from rotorfusion._jit import rebuild
from rotorfusion.filters import kernel as K
from rotorfusion.filters.stream import STATE_VERSION

FRAMES = ["ENU", "NED", "NWU"]


def err_deg(q_est, q_true):
    """The angle between the orientations, by scipy (NaN rows stay NaN)."""
    q_est, q_true = np.broadcast_arrays(np.asarray(q_est, float), np.asarray(q_true, float))
    flat_e, flat_t = q_est.reshape(-1, 4), q_true.reshape(-1, 4)
    out = np.full(len(flat_e), np.nan)
    ok = np.isfinite(flat_e).all(axis=1) & np.isfinite(flat_t).all(axis=1)
    if ok.any():
        out[ok] = angle_deg(flat_e[ok], flat_t[ok])
    return out.reshape(q_est.shape[:-1])


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def motion(duration=30.0, rate=100.0, seed=3, noise=None, frame="ENU", max_rate_dps=200.0):
    q = sim.random_motion(duration, rate, seed=seed, max_rate_dps=max_rate_dps)
    return sim.imu_from_trajectory(q, rate, noise=noise, frame=frame, seed=seed)


def q_before(rec):
    """The orientation one step before sample 0, so that fuse(q0=...) starts exactly on truth."""
    back = quat.quaternion_from_rotation_vector(-rec.gyr[0] / rec.rate)
    return quat.multiply(rec.quat[0], back)


#: The paper's single blend with the accurate rotor and square root: the base of the tests
#: that switch one extension on at a time.
PLAIN = rf.FilterParams.paper(gyro_rotor="third", inv_sqrt="exact", tau=1.0)
EXTENDED = rf.FilterParams(tau=1.0, tau_heading=8.0, rest_bias=True, mag_norm_tol=0.1,
                           dip_tol=0.1, acc_lp_tau=3.0, bias_tau_motion=100.0, acc_tol=3.0)
PARAMS = {
    "default": rf.FilterParams(),
    "paper": rf.FilterParams.paper(tau=2.0),
    "plain": PLAIN,
    "extended": EXTENDED,
}


# --- the step against known truth -----------------------------------------------------------


def test_fuse_noise_free_3d_motion_follows_truth():
    rec = motion()
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate)
    e = err_deg(res.quat, rec.quat)
    assert res.valid.all()
    assert rms(e) < 0.01
    assert e.max() < 0.05


@pytest.mark.parametrize("name", ["default", "paper", "plain", "extended"])
def test_fuse_realistic_noise_3d_motion_error_bounded(name):
    rec = motion(duration=60.0, noise=sim.SensorNoise.mpu9250(100.0, bias_dps=(0.0, 0.0, 0.0)))
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=PARAMS[name])
    e = err_deg(res.quat, rec.quat)[100:]
    assert rms(e) < 1.0, rms(e)


def test_pure_integration_right_product_matches_truth():
    rec = motion(duration=20.0)
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, q0=q_before(rec),
                  params=PLAIN.replace(tau=math.inf, gyro_rotor="exact"))
    assert err_deg(res.quat, rec.quat).max() < 1e-6


def test_left_product_of_eq14_fails_on_changing_axes():
    """Eq. (14) as printed, q_ω ⊗ q, drifts away on a motion about changing axes."""
    rec = motion(duration=20.0)
    dt = 1.0 / rec.rate
    q = q_before(rec)
    left = np.empty_like(rec.quat)
    for i in range(len(rec.gyr)):
        q = quat.multiply(quat.quaternion_from_rotation_vector(rec.gyr[i] * dt), q)
        left[i] = q
    right = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, q0=q_before(rec),
                    params=PLAIN.replace(tau=math.inf, gyro_rotor="exact")).quat
    assert err_deg(left, rec.quat).max() > 30.0
    assert err_deg(right, rec.quat).max() < 1e-6


def test_left_product_passes_single_axis_test():
    """Why single-axis tests cannot catch the wrong product: a fixed axis commutes."""
    angles = np.radians(np.linspace(0, 360, 401))
    q = sim.rotation_about([0.0, 0.0, 1.0], angles)
    rec = sim.imu_from_trajectory(q, 100.0)
    a = quat.multiply(q[0], quat.quaternion_from_rotation_vector(rec.gyr[5] / 100.0))
    b = quat.multiply(quat.quaternion_from_rotation_vector(rec.gyr[5] / 100.0), q[0])
    assert np.allclose(a, b)


@pytest.mark.parametrize(("order", "drift_dps", "tol"),
                         [("first", 5.7, 0.3), ("third", 0.12, 0.02), ("exact", 0.0, 1e-6)])
def test_gyro_rotor_order_drift_at_10hz_360dps(order, drift_dps, tol):
    rate, seconds = 10.0, 10.0
    t = np.arange(int(rate * seconds) + 1) / rate
    axis = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
    q = sim.rotation_about(axis, np.radians(360.0) * t)
    rec = sim.imu_from_trajectory(q, rate)
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rate, q0=q_before(rec),
                  params=PLAIN.replace(tau=math.inf, gyro_rotor=order))
    drift = err_deg(res.quat[-1], rec.quat[-1]) / seconds
    assert abs(drift - drift_dps) <= tol, drift


def test_paper_hand_experiment_stateful_follows_stateless_fails():
    rate = 10.0
    rec = sim.imu_from_trajectory(sim.hand_experiment(rate), rate,
                                  noise=sim.SensorNoise.mpu9250(rate, bias_dps=(0.0, 0.0, 0.0)))
    good = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rate,
                   params=rf.FilterParams.paper(alpha=0.9)).quat
    bad = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rate,
                  params=rf.FilterParams.paper(alpha=0.9, stateful=False)).quat
    e_good, e_bad = err_deg(good, rec.quat), err_deg(bad, rec.quat)
    assert rms(e_good) < 1.5
    assert e_bad.max() > 90.0
    assert rms(e_bad) > 10.0


def test_tau_is_time_constant_of_the_correction():
    """A 10° heading error decays like exp(-t/τ) (small-angle), whatever the rate."""
    for rate in (50.0, 400.0):
        n = int(rate * 4) + 1
        q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        rec = sim.imu_from_trajectory(q, rate)
        q0 = quat.quaternion_from_axis_angle([0.0, 0.0, 1.0], np.radians(10.0))
        res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rate, q0=q0,
                      params=PLAIN.replace(tau=2.0))
        e = err_deg(res.quat, rec.quat)
        i = int(rate * 2.0) - 1  # after 2 s = one time constant
        assert e[i] == pytest.approx(10.0 * math.exp(-1.0), rel=0.02)


def test_alpha_overrides_tau_per_sample():
    n = 11
    rec = sim.imu_from_trajectory(np.tile([1.0, 0, 0, 0], (n, 1)), 10.0)
    q0 = quat.quaternion_from_axis_angle([0.0, 0.0, 1.0], np.radians(1.0))
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=10.0, q0=q0,
                  params=rf.FilterParams.paper(alpha=0.5, inv_sqrt="exact"))
    e = err_deg(res.quat, rec.quat)
    assert e[0] == pytest.approx(0.5, rel=1e-3)  # half-way (small angle) after one step
    assert e[1] == pytest.approx(0.25, rel=1e-3)


def test_six_axis_mode_keeps_heading_and_corrects_inclination():
    rec = motion(duration=30.0)
    q0 = quat.multiply(quat.quaternion_from_axis_angle([1.0, 0.0, 0.0], np.radians(5.0)),
                       q_before(rec))
    res = rf.fuse(rec.gyr, rec.acc, rate=rec.rate, q0=q0,
                  params=PLAIN.replace(gyro_rotor="exact"))
    e = quat.multiply(res.quat, quat.conjugate(rec.quat))
    heading = np.degrees(2 * np.arctan(np.abs(e[:, 3] / e[:, 0])))
    incl = np.degrees(2 * np.arccos(np.clip(np.sqrt(e[:, 0] ** 2 + e[:, 3] ** 2), 0, 1)))
    assert incl[-100:].max() < 0.05  # the 5° tilt error is corrected
    assert incl[0] > 4.0
    assert heading.max() < 5.5  # heading is never pulled towards zero


@pytest.mark.parametrize("frame", FRAMES)
def test_fuse_frames_differ_by_fixed_rotation(frame):
    rec = motion(duration=10.0, noise=sim.SensorNoise.mpu9250(100.0))
    enu = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=EXTENDED).quat
    other = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=EXTENDED, frame=frame).quat
    expected = rf.conventions.change_frame(enu, "ENU", frame)
    assert np.abs(other - expected).max() < 1e-12


@pytest.mark.parametrize("frame", FRAMES)
def test_fuse_follows_truth_in_every_frame(frame):
    rec = motion(duration=10.0, frame=frame)
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, frame=frame)
    assert err_deg(res.quat, rec.quat).max() < 0.05


# --- batch, stream, resume ----------------------------------------------------------------


@pytest.mark.parametrize("name", ["default", "paper", "extended"])
@pytest.mark.parametrize("with_mag", [True, False])
def test_fuse_equals_loop_of_update(name, with_mag):
    rec = motion(duration=5.0, noise=sim.SensorNoise.mpu9250(100.0))
    mag = rec.mag if with_mag else None
    batch = rf.fuse(rec.gyr, rec.acc, mag, rate=rec.rate, params=PARAMS[name], frame="NED")
    f = rf.RotorFilter(PARAMS[name], rate=rec.rate, frame="NED")
    loop = np.array([f.update(g, a, None if mag is None else m)
                     for g, a, m in zip(rec.gyr, rec.acc, rec.mag, strict=True)])
    assert np.abs(loop - batch.quat).max() < 1e-12


def test_split_and_resume_equals_unbroken_through_json():
    rec = motion(duration=8.0, noise=sim.SensorNoise.mpu9250(100.0))
    full = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=EXTENDED).quat
    f = rf.RotorFilter(EXTENDED, rate=rec.rate)
    first = [f.update(g, a, m) for g, a, m in zip(rec.gyr[:400], rec.acc[:400], rec.mag[:400],
                                                  strict=True)]
    saved = json.loads(json.dumps(f.state))
    g2 = rf.RotorFilter(EXTENDED, rate=rec.rate)
    g2.set_state(saved)
    second = [g2.update(g, a, m) for g, a, m in zip(rec.gyr[400:], rec.acc[400:], rec.mag[400:],
                                                    strict=True)]
    unbroken = rf.RotorFilter(EXTENDED, rate=rec.rate)
    stream = [unbroken.update(g, a, m) for g, a, m in zip(rec.gyr, rec.acc, rec.mag, strict=True)]
    assert np.array_equal(np.array(first + second), np.array(stream))  # to the bit
    # the batch loop is another compiled copy of the step: equal to rounding
    assert np.abs(np.array(first + second) - full).max() < 1e-12


def test_timestamps_uniform_equal_rate():
    rec = motion(duration=5.0)
    a = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=EXTENDED).quat
    b = rf.fuse(rec.gyr, rec.acc, rec.mag, timestamps=np.arange(len(rec.gyr)) / rec.rate,
                params=EXTENDED).quat
    assert np.abs(a - b).max() < 1e-12


def test_variable_dt_follows_truth():
    fine = motion(duration=20.0, rate=1000.0)
    rng = np.random.default_rng(4)
    idx = np.cumsum(rng.integers(5, 15, size=2000))
    idx = idx[idx < len(fine.gyr)]
    t = idx / 1000.0
    q = fine.quat[idx]
    # body rate over each irregular interval, as a real gyro averaged over it would give
    step = quat.multiply(quat.conjugate(q[:-1]), q[1:])
    gyr = np.vstack([np.zeros((1, 3)), quat.rotation_vector_from_quaternion(step)
                     / np.diff(t)[:, None]])
    res = rf.fuse(gyr, fine.acc[idx], fine.mag[idx], timestamps=t,
                  params=PLAIN.replace(gyro_rotor="exact"))
    assert err_deg(res.quat, q).max() < 0.05


def test_pure_python_step_equals_compiled():
    rec = motion(duration=1.0, noise=sim.SensorNoise.mpu9250(100.0))
    n = len(rec.gyr)
    for params in PARAMS.values():
        outs = []
        for runner in (K.run, rebuild(K.run)):
            res = rf.fuse(rec.gyr[:1], rec.acc[:1], rec.mag[:1], rate=100.0, params=params)
            del res
            from rotorfusion.filters.coefficients import coefficients as _coefficients
            from rotorfusion.filters.coefficients import measurement_weight as _measurement_weight
            cf = _coefficients(params, rf.Frame.ENU, True)
            k = _measurement_weight(params, np.array([0.01]))
            st = np.zeros(K.NSTATE)
            q = np.empty((n, 4))
            fl = np.empty(n, np.uint8)
            b = np.empty((n, 3))
            gt = np.empty((n, 2))
            runner(rec.gyr, rec.acc, rec.mag, np.array([0.01]), k, cf, st, q, fl, b, gt)
            outs.append(q)
        assert np.abs(outs[0] - outs[1]).max() < 1e-12


# --- bad samples ---------------------------------------------------------------------------


def test_nan_gyro_holds_state_and_is_flagged():
    rec = motion(duration=3.0)
    g = rec.gyr.copy()
    g[100, 1] = np.nan
    res = rf.fuse(g, rec.acc, rec.mag, rate=rec.rate, params=EXTENDED)
    assert np.array_equal(res.quat[100], res.quat[99])
    assert res.flags[100] & K.FLAG_GYR_INVALID
    assert not res.valid[100]
    assert np.isfinite(res.quat).all()
    assert res.valid[101:].all()


@pytest.mark.parametrize("bad", [np.nan, np.inf, 0.0])
def test_bad_acc_skips_correction_without_poisoning(bad):
    rec = motion(duration=3.0)
    a = rec.acc.copy()
    a[50:60] = bad
    res = rf.fuse(rec.gyr, a, rec.mag, rate=rec.rate, params=EXTENDED)
    assert np.isfinite(res.quat).all()
    assert (res.flags[50:60] & K.FLAG_ACC_INVALID).all()
    assert err_deg(res.quat, rec.quat).max() < 0.1


def test_bad_mag_falls_back_to_inclination_only():
    rec = motion(duration=3.0)
    m = rec.mag.copy()
    m[20:40] = np.nan
    m[60] = 0.0
    m[70] = rec.acc[70]  # parallel to acc
    res = rf.fuse(rec.gyr, rec.acc, m, rate=rec.rate)
    assert np.isfinite(res.quat).all()
    for i in (25, 60, 70):
        assert res.flags[i] & K.FLAG_MAG_INVALID
    assert err_deg(res.quat, rec.quat).max() < 0.1


def test_output_nan_until_first_valid_measurement():
    rec = motion(duration=1.0)
    a = rec.acc.copy()
    a[:5] = np.nan
    res = rf.fuse(rec.gyr, a, rec.mag, rate=rec.rate)
    assert np.isnan(res.quat[:5]).all()
    assert (res.flags[:5] & K.FLAG_UNINITIALIZED).all()
    assert res.flags[5] & K.FLAG_INITIALIZED
    assert err_deg(res.quat[5], rec.quat[5]) < 1e-6


# --- beyond the paper ------------------------------------------------------------------


def rest_then_motion(bias_dps=(1.0, -0.8, 0.6), rest_s=5.0, seed=5):
    rate = 100.0
    n_rest = int(rest_s * rate)
    moving = sim.random_motion(40.0, rate, seed=seed, max_rate_dps=120.0)
    still = np.tile(moving[0], (n_rest, 1))
    q = np.vstack([still, moving, np.tile(moving[-1], (n_rest, 1))])
    noise = sim.SensorNoise.mpu9250(rate, bias_dps=bias_dps)
    return sim.imu_from_trajectory(q, rate, noise=noise, seed=seed), np.radians(bias_dps)


def test_rest_bias_estimation_converges():
    rec, bias = rest_then_motion(rest_s=10.0)
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate,
                  params=PLAIN.replace(rest_bias=True))
    rest = (res.flags & K.FLAG_REST) != 0
    assert rest[300:1000].all()
    assert not rest[1200:4500].any()
    assert np.degrees(np.abs(res.bias[999] - bias)).max() < 0.05
    plain = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate,
                    params=PLAIN.replace(tau=math.inf), q0=rec.quat[0])
    fixed = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate,
                    params=PLAIN.replace(tau=math.inf, rest_bias=True), q0=rec.quat[0])
    # with pure integration, removing the bias found at rest cuts the drift by far
    assert err_deg(fixed.quat, rec.quat)[-1] < 0.2 * err_deg(plain.quat, rec.quat)[-1]


def test_motion_bias_estimation_without_rest():
    rate = 100.0
    q = sim.random_motion(120.0, rate, seed=6, max_rate_dps=100.0)
    bias = np.radians([0.8, -0.5, 0.6])
    rec = sim.imu_from_trajectory(q, rate, noise=sim.SensorNoise(gyr_bias=tuple(bias)))
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rate,
                  params=PLAIN.replace(tau_heading=4.0, bias_tau_motion=5.0))
    assert np.degrees(np.abs(res.bias[-1000:] - bias)).max() < 0.1


def test_magnetic_disturbance_gated_out_of_heading():
    rate = 100.0
    q = sim.random_motion(60.0, rate, seed=7, max_rate_dps=60.0)
    rec = sim.imu_from_trajectory(q, rate)
    mag = rec.mag.copy()
    mag[2000:3000] += np.array([30.0, -20.0, 10.0])  # a magnet near the sensor for 10 s
    plain = PLAIN.replace(tau_heading=4.0)
    gated = plain.replace(mag_norm_tol=0.1, dip_tol=0.1)
    e_plain = err_deg(rf.fuse(rec.gyr, rec.acc, mag, rate=rate, params=plain).quat, rec.quat)
    res = rf.fuse(rec.gyr, rec.acc, mag, rate=rate, params=gated)
    e_gated = err_deg(res.quat, rec.quat)
    assert e_plain[2000:3000].max() > 10.0
    assert e_gated.max() < 0.5
    assert (res.gate[2050:2950, 1] < 0.5).mean() > 0.9  # the heading gate closed
    assert (res.gate[1000:1900, 1] > 0.9).all()


def test_earth_frame_acc_lowpass_rejects_linear_acceleration():
    rate = 100.0
    q = sim.random_motion(60.0, rate, seed=8, max_rate_dps=90.0)
    t = np.arange(len(q)) / rate
    lin = 3.0 * np.stack([np.sin(2 * np.pi * 0.7 * t), np.cos(2 * np.pi * 0.5 * t),
                          np.sin(2 * np.pi * 1.1 * t)], axis=1)  # ±3 m/s², earth frame
    rec = sim.imu_from_trajectory(q, rate, lin_acc=lin)
    base = PLAIN.replace(tau_heading=8.0)
    e0 = err_deg(rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rate, params=base).quat, rec.quat)
    e1 = err_deg(rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rate,
                         params=base.replace(acc_lp_tau=3.0)).quat, rec.quat)
    assert rms(e1[3000:]) < 0.5 * rms(e0[3000:])  # after the start-up transient


def test_offline_beats_online_without_initial_rest():
    rate = 100.0
    q = sim.random_motion(90.0, rate, seed=9, max_rate_dps=100.0)
    n_rest = 500
    q = np.vstack([q, np.tile(q[-1], (n_rest, 1))])  # rest only at the end
    rec = sim.imu_from_trajectory(q, rate, noise=sim.SensorNoise.mpu9250(rate, bias_dps=(1.0, -1.0, 0.5)))
    online = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rate, params=EXTENDED)
    offline = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rate, params=EXTENDED, offline=True)
    e_on, e_off = err_deg(online.quat, rec.quat), err_deg(offline.quat, rec.quat)
    assert rms(e_off) < 0.8 * rms(e_on)
    assert offline.quat.shape == rec.quat.shape
    assert np.allclose(np.linalg.norm(offline.quat, axis=1), 1.0)


def test_paper_preset_switches_extensions_off():
    p = rf.FilterParams.paper()
    assert p.gyro_rotor == "first"
    assert p.inv_sqrt == "quake"
    assert p.stateful
    assert p.tau_heading is None
    assert not p.rest_bias
    assert p.acc_tol == 0
    assert p.acc_lp_tau == 0
    assert math.isinf(p.bias_tau_motion)
    q = rf.FilterParams.paper(alpha=0.9, stateful=False)
    assert q.alpha == 0.9
    assert not q.stateful


# --- argument checks -----------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"tau": 0.0}, "tau"), ({"tau": -1.0}, "tau"), ({"alpha": 1.5}, "alpha"),
    ({"gyro_rotor": "second"}, "gyro_rotor"), ({"inv_sqrt": "fast"}, "inv_sqrt"),
    ({"acc_tol": -1.0}, "acc_tol"), ({"tau_heading": 0.0}, "tau_heading"),
])
def test_params_reject_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        rf.FilterParams(**kwargs)


def test_params_reject_bad_types():
    with pytest.raises(TypeError, match="stateful"):
        rf.FilterParams(stateful=1)
    with pytest.raises(TypeError, match="tau"):
        rf.FilterParams(tau="1")


def test_params_dict_round_trip():
    p = EXTENDED.replace(tau=math.inf)
    assert rf.FilterParams.from_dict(json.loads(json.dumps(p.to_dict()))) == p
    with pytest.raises(ValueError, match="unknown"):
        rf.FilterParams.from_dict({"taux": 1.0})


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"rate": None}, "exactly one"),
    ({"rate": 0.0}, "rate"),
    ({"rate": float("nan")}, "rate"),
    ({"rate": 100.0, "timestamps": np.arange(10.0)}, "exactly one"),
    ({"rate": None, "timestamps": np.array([0.0, 1.0, 1.0, 2, 3, 4, 5, 6, 7, 8])}, r"timestamps\[2\]"),
    ({"rate": None, "timestamps": np.arange(9.0)}, "timestamps"),
])
def test_fuse_rejects_bad_time_arguments(kwargs, match):
    g = np.zeros((10, 3))
    a = np.tile([0.0, 0.0, 9.81], (10, 1))
    with pytest.raises(ValueError, match=match):
        rf.fuse(g, a, **kwargs)


def test_fuse_rejects_bad_shapes_naming_argument():
    g = np.zeros((10, 3))
    with pytest.raises(ValueError, match="acc"):
        rf.fuse(g, np.zeros((9, 3)), rate=10.0)
    with pytest.raises(ValueError, match="mag"):
        rf.fuse(g, np.zeros((10, 3)), np.zeros((10, 2)), rate=10.0)
    with pytest.raises(ValueError, match="gyr"):
        rf.fuse(np.zeros(3), np.zeros(3), rate=10.0)
    with pytest.raises(TypeError, match="gyr"):
        rf.fuse(np.zeros((10, 3), dtype=complex), np.zeros((10, 3)), rate=10.0)
    with pytest.raises(TypeError, match="params"):
        rf.fuse(g, np.zeros((10, 3)), rate=10.0, params={"tau": 1})


def test_rotor_filter_argument_errors():
    f = rf.RotorFilter()
    with pytest.raises(ValueError, match="dt"):
        f.update([0, 0, 0], [0, 0, 9.81])
    with pytest.raises(ValueError, match="dt"):
        f.update([0, 0, 0], [0, 0, 9.81], dt=-0.1)
    with pytest.raises(ValueError, match="gyr"):
        f.update([0, 0], [0, 0, 9.81], dt=0.1)
    assert np.isnan(f.quat).all()


@pytest.mark.parametrize("bad", [
    {"version": 1},
    {"version": STATE_VERSION + 1, "quat_nwu": [1, 0, 0, 0], "gyr_bias": [0, 0, 0], "initialized": True},
    {"version": 1, "quat_nwu": [1, 0, 0], "gyr_bias": [0, 0, 0], "initialized": True},
    {"version": 1, "quat_nwu": [1, 0, 0, float("nan")], "gyr_bias": [0, 0, 0], "initialized": True},
    {"version": 1, "quat_nwu": [1, 0, 0, 0], "gyr_bias": [0, 0, 0], "initialized": "yes"},
    "not a dict",
])
def test_set_state_rejects_malformed_and_leaves_filter_unchanged(bad):
    f = rf.RotorFilter(rate=100.0)
    f.update([0.1, 0.0, 0.0], [0.0, 0.0, 9.81], [0.0, 20.0, -40.0])
    before = json.dumps(f.state)
    with pytest.raises((ValueError, TypeError)):
        f.set_state(bad)
    assert json.dumps(f.state) == before


def test_offline_without_params_uses_offline_default():
    rec = motion(duration=5.0, noise=sim.SensorNoise.mpu9250(100.0))
    a = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, offline=True).quat
    b = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, offline=True,
                params=rf.FilterParams.offline_default()).quat
    c = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, offline=True,
                params=rf.FilterParams()).quat
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_rebuild_reaches_kernels_called_through_a_module():
    """``_scalar.qmul`` inside a kernel is rebuilt too: counting numbers flow through it."""
    calls = []

    def spy_sqrt(x):
        calls.append(x)
        return np.sqrt(x)

    fake_np = type("FakeNp", (), {})()
    for name in ("isfinite", "cos", "sin", "float32", "int32", "nan"):
        setattr(fake_np, name, getattr(np, name))
    fake_np.sqrt = spy_sqrt
    pure = rebuild(K.step, {"np": fake_np})
    from rotorfusion.filters.coefficients import coefficients as _coefficients
    cf = _coefficients(rf.FilterParams(), rf.Frame.ENU, True)
    st = np.zeros(K.NSTATE)
    pure(st, cf, 0.1, 0.0, 0.0, 0.0, 0.0, 9.81, 0.0, 20.0, -40.0, 0.01, 0.1, 0.1)
    before = len(calls)
    pure(st, cf, 0.1, 0.0, 0.0, 0.0, 0.0, 9.81, 0.0, 20.0, -40.0, 0.01, 0.1, 0.1)
    # the exact inverse square roots of dcm_nwu (called through _scalar.inv_sqrt) are seen
    assert len(calls) - before >= 4


# --- robustness of the step ------------------------------------------------------------------


def test_gap_in_timestamps_reinitialises_instead_of_integrating():
    rec = motion(duration=10.0)
    t = np.arange(len(rec.gyr)) / rec.rate
    t[500:] += 3.0  # a 3 s dropout: the sensor turned while nothing was logged
    q_true = rec.quat.copy()
    turn = quat.quaternion_from_axis_angle([0.0, 0.0, 1.0], np.radians(40.0))
    q_true[500:] = quat.multiply(turn, q_true[500:])
    acc = quat.rotate(quat.conjugate(q_true), np.broadcast_to([0, 0, 9.81], (len(t), 3)))
    mag = quat.rotate(quat.conjugate(q_true), np.broadcast_to(sim.earth_field(), (len(t), 3)))
    res = rf.fuse(rec.gyr, acc, mag, timestamps=t, params=rf.FilterParams(gap_s=1.0))
    assert res.flags[500] & K.FLAG_GAP
    assert res.flags[500] & K.FLAG_INITIALIZED
    assert (res.flags[501:] & K.FLAG_GAP == 0).all()
    assert err_deg(res.quat[500:], q_true[500:]).max() < 0.5
    off = rf.fuse(rec.gyr, acc, mag, timestamps=t, params=rf.FilterParams(gap_s=math.inf))
    assert err_deg(off.quat[500:600], q_true[500:600]).max() > 5.0  # integrated across the gap


def test_gap_in_streaming_update_reinitialises():
    f = rf.RotorFilter(rf.FilterParams(gap_s=0.5), rate=100.0)
    f.update([0.0, 0.0, 0.0], [0.0, 0.0, 9.81], [0.0, 20.0, -40.0])
    f.update([0.0, 0.0, 0.0], [0.0, 0.0, 9.81], [0.0, 20.0, -40.0], dt=2.0)
    assert f.flags & K.FLAG_GAP


def test_saturated_samples_are_flagged():
    rec = motion(duration=2.0, max_rate_dps=300.0)
    params = rf.FilterParams(gyr_range_dps=250.0, acc_range=12.0)
    acc = rec.acc.copy()
    acc[40] = [0.0, 0.0, 12.0]
    res = rf.fuse(rec.gyr, acc, rec.mag, rate=rec.rate, params=params)
    sat_gyr = (np.abs(rec.gyr) >= np.radians(250.0)).any(axis=1)
    assert sat_gyr.any()
    assert (res.flags[sat_gyr] & K.FLAG_SATURATED).all()
    assert res.flags[40] & K.FLAG_SATURATED
    assert res.flags[40] & K.FLAG_ACC_INVALID
    assert not res.valid[40]


@pytest.mark.parametrize("scale", [0.01, 50.0])
def test_implausible_acc_norm_gives_no_correction(scale):
    """Free fall (|acc| ≪ g) and shocks (|acc| ≫ g) are not gravity."""
    rec = motion(duration=3.0)
    acc = rec.acc.copy()
    acc[100:110] *= scale
    res = rf.fuse(rec.gyr, acc, rec.mag, rate=rec.rate)
    assert (res.flags[100:110] & K.FLAG_ACC_INVALID).all()
    assert err_deg(res.quat, rec.quat).max() < 0.1


def test_glitched_first_sample_cannot_lock_out_corrections():
    rec = motion(duration=10.0)
    acc = rec.acc.copy()
    acc[0] *= 1e6
    res = rf.fuse(rec.gyr, acc, rec.mag, rate=rec.rate)
    assert err_deg(res.quat[-100:], rec.quat[-100:]).max() < 0.5


def test_huge_gyro_sample_holds_the_state():
    rec = motion(duration=2.0)
    g = rec.gyr.copy()
    g[50] = 1e30
    res = rf.fuse(g, rec.acc, rec.mag, rate=rec.rate)
    assert res.flags[50] & K.FLAG_GYR_INVALID
    assert np.array_equal(res.quat[50], res.quat[49])
    assert np.isfinite(res.quat).all()


def test_initial_orientation_on_positive_hemisphere():
    for seed in range(5):
        rec = motion(duration=0.1, seed=seed)
        f = rf.RotorFilter(rate=rec.rate, frame="NWU")
        assert f.update(rec.gyr[0], rec.acc[0], rec.mag[0])[0] >= 0.0


def test_paper_preset_fast_renormalisation_keeps_unit_norm():
    rec = motion(duration=30.0, noise=sim.SensorNoise.mpu9250(100.0))
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=rf.FilterParams.paper())
    # one Newton step from 1, not the bit trick's 1.8e-3 bias: |q| stays 1 to ~1e-6
    assert np.abs(np.linalg.norm(res.quat, axis=1) - 1.0).max() < 1e-5


def test_rotor_filter_valid_matches_fusion_result():
    rec = motion(duration=1.0)
    a = rec.acc.copy()
    a[10] = np.nan
    res = rf.fuse(rec.gyr, a, rec.mag, rate=rec.rate)
    f = rf.RotorFilter(rate=rec.rate)
    valid = []
    for g, ai, m in zip(rec.gyr, a, rec.mag, strict=True):
        f.update(g, ai, m)
        valid.append(f.valid)
    assert np.array_equal(np.array(valid), res.valid)


@pytest.mark.parametrize("name", ["default", "paper", "extended"])
def test_fuse_equals_update_on_bad_samples(name):
    """Batch and stream take the same paths through the bad-sample branches (the same flags,
    NaN at the same samples, the same numbers to rounding)."""
    rec = motion(duration=3.0, noise=sim.SensorNoise.mpu9250(100.0))
    g, a, m = rec.gyr.copy(), rec.acc.copy(), rec.mag.copy()
    a[:3] = np.nan  # start before any valid sample
    g[20] = np.nan
    a[40] = 0.0
    a[41] *= 30.0  # a shock
    m[60] = np.nan
    m[61] = 0.0
    m[62] = a[62]  # parallel to acc
    m[63] *= 20.0  # implausible field
    batch = rf.fuse(g, a, m, rate=rec.rate, params=PARAMS[name])
    f = rf.RotorFilter(PARAMS[name], rate=rec.rate)
    rows, flags = [], []
    for gi, ai, mi in zip(g, a, m, strict=True):
        rows.append(f.update(gi, ai, mi))
        flags.append(f.flags)
    rows = np.array(rows)
    assert np.array_equal(np.isnan(rows), np.isnan(batch.quat))
    assert np.nanmax(np.abs(rows - batch.quat)) < 1e-12
    assert np.array_equal(np.array(flags), batch.flags)


@pytest.mark.parametrize(("version", "n_internal"), [(1, 25), (5, 85), (6, 89)])
def test_older_state_keeps_orientation_and_bias(version, n_internal):
    f = rf.RotorFilter(rate=100.0)
    q_nwu, bias = [0.6, 0.0, 0.8, 0.0], [0.01, -0.02, 0.005]
    old = {"version": version, "quat_nwu": q_nwu, "gyr_bias": bias, "initialized": True,
           "internal": [0.5] * n_internal}  # the old layout (its length): not used
    f.set_state(old)
    assert f.state["version"] == STATE_VERSION
    assert len(f.state["internal"]) == K.NSTATE
    np.testing.assert_array_equal(f.state["quat_nwu"], q_nwu)
    np.testing.assert_array_equal(f.state["gyr_bias"], bias)


def test_unaligned_inputs_are_taken():
    # arrays rebuilt from shared buffers (a Dask worker, a memory map at an odd offset) can be
    # unaligned; fuse copies them where needed and gives what the aligned copies give
    n = 2000
    rng = np.random.default_rng(3)
    data = np.concatenate([rng.normal(0, 0.3, (n, 3)), rng.normal(0, 0.2, (n, 3)) + np.array([0, 0, 9.81]),
                           rng.normal(0, 0.5, (n, 3)) + np.array([0, 20, -40])], axis=1)
    raw = bytearray(data.nbytes + 1)
    odd = np.frombuffer(memoryview(raw)[1:], dtype=np.float64).reshape(n, 9)
    odd[:] = data
    assert not odd.flags.aligned
    res = rf.fuse(odd[:, :3], odd[:, 3:6], odd[:, 6:], rate=100.0)
    ref = rf.fuse(data[:, :3].copy(), data[:, 3:6].copy(), data[:, 6:].copy(), rate=100.0)
    np.testing.assert_array_equal(res.quat, ref.quat)
    np.testing.assert_array_equal(res.flags, ref.flags)

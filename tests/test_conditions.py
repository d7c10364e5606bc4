"""The filter under the conditions users meet (issue 13), on simulations with known truth.

Each test is a failure the earlier defaults had: a gyro whose offset is near or beyond the old
rest threshold, seconds of 10 g linear acceleration, a start in the middle of a movement, an
uncalibrated magnetometer, and the 6-axis start. Truth comes from the simulated trajectory.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import rotorfusion as rf
from rotorfusion import metrics
from rotorfusion import quaternion as quat
from rotorfusion import simulate as S
from rotorfusion.filters import kernel as K

RATE = 100.0


def _errors(q_est: np.ndarray, q_true: np.ndarray) -> metrics.SampleErrors:
    return metrics.sample_errors(q_est, q_true)


def _still_then_moving(seconds_still: float, seconds_moving: float, seed: int) -> np.ndarray:
    """A still start (as BROAD's trials have) followed by random motion about changing axes."""
    motion = S.random_motion(seconds_moving, RATE, max_rate_dps=120.0, seed=seed)
    still = np.tile(motion[0], (int(seconds_still * RATE), 1))
    return np.concatenate([still, motion])


@pytest.mark.parametrize("bias_dps", [(0.0, 0.0, 2.0), (3.0, -2.0, 2.5), (-4.5, 0.0, 1.0)])
def test_biased_gyro_rests_and_bias_is_learned(bias_dps: tuple[float, float, float]) -> None:
    # the old detector thresholded the raw low-passed rate at 2 °/s: a gyro whose own offset is
    # that large never rested, its bias was never learned and the heading drifted
    q = _still_then_moving(8.0, 60.0, seed=11)
    sim = S.imu_from_trajectory(q, RATE, noise=S.SensorNoise.mpu9250(RATE, bias_dps=bias_dps),
                                seed=2)
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
    assert (res.flags[: int(8 * RATE)] & K.FLAG_REST).any()
    learned = np.degrees(res.bias[int(7.5 * RATE)])
    np.testing.assert_allclose(learned, bias_dps, atol=0.05)
    e = _errors(res.quat, sim.quat)
    moving = slice(int(30 * RATE), None)  # once the corrections have settled after the rest
    assert np.sqrt(np.mean(e.total_deg[moving] ** 2)) < 0.3


def test_bias_beyond_clip_is_clipped_not_learned_wrong() -> None:
    q = _still_then_moving(8.0, 5.0, seed=1)
    sim = S.imu_from_trajectory(q, RATE, noise=S.SensorNoise(gyr_bias=tuple(np.radians([0, 0, 7.0]))))
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
    # 7 °/s is beyond the plausible offset range (bias_clip_dps = 5): not rest, and the
    # estimate (here from the residuals in motion) never exceeds the range
    assert not (res.flags & K.FLAG_REST).any()
    assert np.degrees(np.abs(res.bias)).max() <= 5.0 + 1e-9
    assert np.degrees(res.bias[-1, 2]) > 0.0  # what it learned points the right way


def test_still_gyro_rests_with_an_offset_within_range_on_every_axis() -> None:
    # (4, 4, 0) °/s, norm 5.7 °/s: the rest detector compared the norm of the low-passed rate
    # with bias_clip_dps and never declared rest; it now compares each axis
    q = _still_then_moving(8.0, 10.0, seed=11)
    sim = S.imu_from_trajectory(q, RATE, noise=S.SensorNoise.mpu9250(RATE, bias_dps=(4, 4, 0)),
                                seed=2)
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
    assert (res.flags[: int(8 * RATE)] & K.FLAG_REST).any()
    np.testing.assert_allclose(np.degrees(res.bias[int(7.5 * RATE)]), (4, 4, 0), atol=0.05)


def test_ten_g_bursts_do_not_tilt_the_estimate() -> None:
    # seconds of back-and-forth translation peaking at 10 g: the old defaults tilted by 12°
    # (the low-pass saw only the readings below 8 g, so its mean was no longer gravity)
    sc = S.translation_bursts(120.0, RATE, peak_g=10.0, seed=1)
    assert np.linalg.norm(sc.lin_acc, axis=1).max() == pytest.approx(10 * 9.81, rel=1e-6)
    sim = sc.simulate(noise=S.SensorNoise.mpu9250(RATE), seed=4)
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
    e = _errors(res.quat, sim.quat)
    assert e.inclination_deg.max() < 2.5
    assert np.sqrt(np.mean(e.total_deg**2)) < 1.0


def test_mid_motion_start_converges() -> None:
    # started inside a burst of 5 g translation: the first orientation comes from accelerated
    # samples; the corrections start as the mean of the first samples and the magnetic
    # reference is the first steady field, so the error is small once the start-up is over
    sc = S.translation_bursts(90.0, RATE, peak_g=5.0, rest_s=1.0, burst_s=6.0, seed=3)
    sim = sc.simulate(noise=S.SensorNoise.mpu9250(RATE), seed=5)
    i0 = int(np.argmax(sc.movement)) + int(2.0 * RATE)  # two seconds into the first burst
    res = rf.fuse(sim.gyr[i0:], sim.acc[i0:], sim.mag[i0:], rate=RATE)
    e = _errors(res.quat, sim.quat[i0:])
    late = slice(int(15 * RATE), None)
    # the filter started at rest before the burst does about as well (3.5° under 5 g bursts)
    assert np.sqrt(np.mean(e.total_deg[late] ** 2)) < 6.0
    assert np.abs(e.heading_deg[late]).max() < 8.0


def test_mid_motion_start_inclination_and_heading_converge_within_seconds() -> None:
    # started a second into a 5 g burst: the start-up inclination is the mean of the acc seen in
    # the frame the gyro follows (as vqf's), and the start-up heading the mean of the fields the
    # magnetic gates accept, whatever the acc gate says. Before, both started as weighted means
    # whose corrections the earth-frame low-pass then asked for again (a loop that settles in
    # ~10 s), and the heading's start-up mean was skipped while |acc| was far from g:
    # inclination 8.1° and heading 6.6° RMS over seconds 2–5 (now 2.2° and 2.4°)
    incl, head = [], []
    for seed in (3, 4, 5, 6):
        sc = S.translation_bursts(40.0, RATE, peak_g=5.0, rest_s=1.0, burst_s=6.0, seed=seed)
        sim = sc.simulate(noise=S.SensorNoise.mpu9250(RATE), seed=seed + 2)
        i0 = int(np.argmax(sc.movement)) + int(1.0 * RATE)
        res = rf.fuse(sim.gyr[i0:], sim.acc[i0:], sim.mag[i0:], rate=RATE)
        e = _errors(res.quat, sim.quat[i0:])
        window = slice(int(2 * RATE), int(5 * RATE))
        incl.append(np.sqrt(np.mean(e.inclination_deg[window] ** 2)))
        head.append(np.sqrt(np.mean(e.heading_deg[window] ** 2)))
    assert np.mean(incl) < 3.5, incl
    assert np.mean(head) < 4.0, head


@pytest.mark.parametrize("acc_lp_tau", [3.0, 5.0])
def test_inclination_answers_a_tilted_reading_as_the_two_time_constants_say(acc_lp_tau) -> None:
    # a still, level sensor whose acc turns by 5° (the gyro sees nothing): the estimate's tilt e
    # follows the loop of the earth-frame low-pass l (time constant acc_lp_tau, fed with the
    # reading seen from the estimate) and the correction towards it (tau):
    # e' = l/tau, l' = (theta − e − l)/acc_lp_tau. (The low-pass once ran at the correction's
    # weight whenever that was larger, so any acc_lp_tau above tau acted as tau.)
    from scipy.linalg import expm

    n0, n1, theta = int(5 * RATE), int(10 * RATE), 5.0
    acc = np.tile([0.0, 0.0, 9.81], (n0 + n1, 1))
    acc[n0:] = 9.81 * np.array([0.0, np.sin(np.radians(theta)), np.cos(np.radians(theta))])
    params = rf.FilterParams(acc_lp_tau=acc_lp_tau, rest_bias=False, bias_tau_motion=np.inf)
    res = rf.fuse(np.zeros_like(acc), acc, rate=RATE, params=params)
    z = Rotation.from_quat(res.quat, scalar_first=True).apply([0.0, 0.0, 1.0])
    tilt = np.degrees(np.arccos(np.clip(z[:, 2], -1.0, 1.0)))
    a = np.array([[0.0, 1.0 / params.tau], [-1.0 / acc_lp_tau, -1.0 / acc_lp_tau]])
    b = np.array([0.0, theta / acc_lp_tau])
    for t in (1.0, 2.0, 4.0, 8.0):
        e = np.linalg.solve(a, (expm(a * t) - np.eye(2)) @ b)[0]
        assert tilt[n0 + int(t * RATE)] == pytest.approx(e, rel=0.03, abs=0.02), t


def test_inclination_corrections_do_not_turn_the_heading() -> None:
    # noise-free 6-axis, 8-s bursts of 10 g at 1.5 Hz: only the inclination corrections act, and
    # a correction about an earth-horizontal axis must leave the heading alone. The low-pass
    # swings by ±20° in such bursts; the TRIAD rotor towards it (p's north as second vector)
    # twisted by the square of that tilt, and the fraction pulled each sample summed to ±1.4° of
    # heading in 90 s. The shortest-arc rotor (swing_rotor) has no twist: ±0.01°
    sc = S.translation_bursts(90.0, RATE, peak_g=10.0, burst_s=8.0, rest_s=3.0, freq_hz=1.5,
                              max_rate_dps=60.0, seed=0)
    sim = sc.simulate(noise=None, seed=0)
    params = rf.FilterParams(rest_bias=False, bias_tau_motion=np.inf)
    res = rf.fuse(sim.gyr, sim.acc, rate=RATE, params=params)
    e = metrics.error_quaternion(res.quat, sim.quat)
    e *= np.sign(e[:, :1])
    heading = np.degrees(2.0 * np.arctan2(e[:, 3], e[:, 0]))  # signed, about the vertical
    after_start = heading[int(3 * RATE):] - heading[int(3 * RATE)]
    assert np.abs(after_start).max() < 0.05, np.abs(after_start).max()


def test_long_bursts_leave_no_tilt_in_the_rests_after_them() -> None:
    # 8-s bursts of 10 g at 1.5 Hz along slanted axes (seeds unlike the benchmark's): the
    # corrections swing the prediction by about a degree at the burst's frequency, in phase with
    # the acceleration. A low-pass fed with the acc as that swinging p rotates it, and a tilt read
    # as the direction of the low-pass (whose horizontal and vertical parts swing together),
    # both turned that product into a mean tilt that the bursts left in the low-pass: 0.7–0.9°
    # RMS of inclination error in the 3-s rests after them, 1.4° at most, and 0.9° total. Now
    # the low-pass is averaged in the frame the gyro follows with the corrections' integral
    # action kept apart (driven by the turn of gravity only) and the tilt read as the horizontal
    # part over g: 0.03–0.05° in the rests, 0.3–0.4° total
    for seed in (5, 6, 7):
        sc = S.translation_bursts(90.0, RATE, peak_g=10.0, burst_s=8.0, rest_s=3.0, freq_hz=1.5,
                                  max_rate_dps=60.0, seed=seed)
        sim = sc.simulate(noise=S.SensorNoise.mpu9250(RATE), seed=seed)
        res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
        e = _errors(res.quat, sim.quat)
        rests = ~sc.movement
        rests[: int(4 * RATE)] = False  # the rests after a burst
        assert np.sqrt(np.mean(e.inclination_deg[rests] ** 2)) < 0.2, seed
        assert e.inclination_deg[rests].max() < 0.3, seed
        assert np.sqrt(np.mean(e.total_deg**2)) < 0.5, seed


#: The uncalibrated magnetometer of the hard-iron tests: 1.5 × field + this offset, µT.
HARD_IRON_UT = np.array([15.0, -10.0, 8.0])


def _uncalibrated(q: np.ndarray, seed: int) -> tuple[S.SimulatedRecording, np.ndarray]:
    """A simulation along ``q`` (MPU-9250 noise, no gyro bias) and its magnetometer scaled by 1.5
    with the offset ``HARD_IRON_UT``."""
    sim = S.imu_from_trajectory(q, RATE, noise=S.SensorNoise.mpu9250(RATE, bias_dps=(0, 0, 0)),
                                seed=seed)
    return sim, 1.5 * sim.mag + HARD_IRON_UT


def test_hard_iron_is_found_and_reported() -> None:
    q = S.random_motion(240.0, RATE, max_rate_dps=90.0, seed=7)
    sim, mag = _uncalibrated(q, seed=3)
    offset = HARD_IRON_UT
    res = rf.fuse(sim.gyr, sim.acc, mag, rate=RATE)
    np.testing.assert_allclose(res.mag_offset, offset, atol=1.0)
    e = _errors(res.quat, sim.quat)
    last = slice(len(q) // 2, None)
    assert np.sqrt(np.mean(e.total_deg[last] ** 2)) < 1.5
    # without the estimate the distorted field turns the heading
    off = rf.fuse(sim.gyr, sim.acc, mag, rate=RATE, params=rf.FilterParams(hard_iron_tau=None))
    e_off = _errors(off.quat, sim.quat)
    assert np.sqrt(np.mean(e_off.total_deg[last] ** 2)) > 3 * np.sqrt(np.mean(e.total_deg[last] ** 2))
    assert np.all(off.mag_offset == 0.0)


def test_hard_iron_found_soon_after_a_still_start() -> None:
    # a still start (nothing tells a hard iron from the earth field), then motion: the fit of
    # m = Gᵀ M + h (G the gyro-only attitude) learns h from any turn, where the sphere fit it
    # replaced needed turns about several axes for tens of seconds (on this motion: 4.0° mean
    # RMS with the sphere fit, 1.6° now)
    errs = []
    for seed in (1, 2, 3):
        sim, mag = _uncalibrated(_still_then_moving(10.0, 120.0, seed=seed), seed=seed)
        res = rf.fuse(sim.gyr, sim.acc, mag, rate=RATE)
        np.testing.assert_allclose(res.mag_offset, HARD_IRON_UT, atol=1.0)
        e = _errors(res.quat, sim.quat).total_deg[int(10 * RATE):]
        errs.append(np.sqrt(np.mean(e**2)))
    assert np.mean(errs) < 3.0


def test_hard_iron_applied_while_turning_about_one_axis() -> None:
    # 40 s of turns about the vertical only (the sensor tilted 20°), then motion about every
    # axis: turns about one axis fix h across it, and h along it (hidden, taken up by the field
    # M of the fit) does not turn the field's horizontal part while the sensor turns about that
    # axis, so the estimate is applied then (before: only once every direction was fixed, here
    # not before the motion about every axis); it is complete once that motion fixes the rest
    t = np.arange(int(50 * RATE)) / RATE
    yaw = S.rotation_about([0.0, 0.0, 1.0],
                           np.where(t < 10.0, 0.0, np.radians(40.0) * (t - 10.0)
                                    + 0.6 * np.sin(0.7 * (t - 10.0))))
    q = quat.multiply(yaw, np.broadcast_to(S.rotation_about([1.0, 0.0, 0.0], np.radians(20.0)),
                                           yaw.shape))
    q = np.concatenate([q, S.random_motion(60.0, RATE, max_rate_dps=90.0, seed=4, q0=q[-1])[1:]])
    sim, mag = _uncalibrated(q, seed=5)
    res = rf.fuse(sim.gyr, sim.acc, mag, rate=RATE)
    e = _errors(res.quat, sim.quat).total_deg
    turning = slice(int(25 * RATE), int(50 * RATE))  # still about the vertical only
    assert np.sqrt(np.mean(e[turning] ** 2)) < 1.0
    np.testing.assert_allclose(res.mag_offset, HARD_IRON_UT, atol=1.0)
    assert np.sqrt(np.mean(e[int(70 * RATE):] ** 2)) < 1.0
    # the hidden component is not the one found: across the axis h is right before the motion
    part = rf.fuse(sim.gyr[: len(t)], sim.acc[: len(t)], mag[: len(t)], rate=RATE).mag_offset
    axis = quat.rotate(quat.conjugate(q[len(t) - 1]), np.array([0.0, 0.0, 1.0]))  # in the sensor
    across = (part - HARD_IRON_UT) - np.dot(part - HARD_IRON_UT, axis) * axis
    assert np.linalg.norm(across) < 1.0


def test_hard_iron_kept_across_a_gap() -> None:
    # after a gap the gyro frame of the fit no longer matches its field M: M is learned again,
    # h is kept, and the estimate stays applied
    q = S.random_motion(150.0, RATE, max_rate_dps=90.0, seed=7)
    sim, mag = _uncalibrated(q, seed=3)
    t = np.arange(len(q)) / RATE
    t[len(q) // 2:] += 3.0  # a 3-s dropout (gap_s is 1 s): the filter starts again there
    res = rf.fuse(sim.gyr, sim.acc, mag, timestamps=t)
    assert res.flags[len(q) // 2] & K.FLAG_GAP
    np.testing.assert_allclose(res.mag_offset, HARD_IRON_UT, atol=1.0)
    e = _errors(res.quat, sim.quat).total_deg[len(q) // 2 + int(10 * RATE):]
    assert np.sqrt(np.mean(e**2)) < 1.5


def test_hard_iron_not_applied_to_a_calibrated_field() -> None:
    q = S.random_motion(120.0, RATE, max_rate_dps=90.0, seed=8)
    sim = S.imu_from_trajectory(q, RATE, noise=S.SensorNoise.mpu9250(RATE), seed=1)
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
    assert np.abs(res.mag_offset).max() < 1.0  # zero, or a tiny estimate of nothing


def test_hard_iron_in_stream_state_round_trips() -> None:
    q = S.random_motion(120.0, RATE, max_rate_dps=90.0, seed=7)
    sim = S.imu_from_trajectory(q, RATE, seed=3)
    mag = sim.mag + np.array([20.0, 5.0, -12.0])
    f = rf.RotorFilter(rate=RATE)
    for i in range(len(q)):
        f.update(sim.gyr[i], sim.acc[i], mag[i])
    batch = rf.fuse(sim.gyr, sim.acc, mag, rate=RATE)
    np.testing.assert_allclose(f.state["mag_offset_ut"], batch.mag_offset, atol=1e-9)
    np.testing.assert_allclose(batch.mag_offset, [20.0, 5.0, -12.0], atol=1.0)


@pytest.mark.parametrize("frame", ["ENU", "NED", "NWU"])
def test_six_axis_starts_at_yaw_zero(frame: str) -> None:
    tilt = Rotation.from_euler("ZYX", [0.0, -20.0, 10.0], degrees=True)  # yaw 0, tilted
    g = {"ENU": [0, 0, 1], "NED": [0, 0, -1], "NWU": [0, 0, 1]}[frame]
    acc = tilt.inv().apply(np.array(g, float) * 9.81)  # specific force, sensor frame
    res = rf.fuse(np.zeros((5, 3)), np.tile(acc, (5, 1)), rate=RATE, frame=frame)
    yaw = Rotation.from_quat(res.quat[-1], scalar_first=True).as_euler("ZYX", degrees=True)[0]
    assert yaw == pytest.approx(0.0, abs=1e-6)
    incl = np.degrees(rf.quaternion.angle_between(res.quat[-1], tilt.as_quat(scalar_first=True)))
    assert incl == pytest.approx(0.0, abs=1e-6)


def test_time_constants_in_seconds_rate_independent() -> None:
    # the same motion at 50 Hz and 200 Hz: the corrections are defined in seconds, so the two
    # estimates agree closely (both against the truth and with each other)
    out = {}
    for rate in (50.0, 200.0):
        q = S.random_motion(60.0, rate, max_rate_dps=60.0, seed=5)
        sim = S.imu_from_trajectory(q, rate, noise=S.SensorNoise.mpu9250(rate), seed=2)
        res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=rate)
        out[rate] = np.sqrt(np.mean(_errors(res.quat, sim.quat).total_deg ** 2))
    # (the residual error is that of the simulated gyro offset, which no rest reveals here)
    assert out[50.0] < 3.5
    assert out[200.0] < 3.5
    assert abs(out[50.0] - out[200.0]) < 0.1


@pytest.mark.parametrize("bias_dps", [(2.0, -3.0, 1.5), (3.0, -4.0, 5.0)])
def test_bias_learned_in_motion_without_rest(bias_dps: tuple[float, float, float]) -> None:
    # continuous motion, never still: the offset is learned from the corrections' residuals.
    # (3, −4, 5) °/s: every axis within the ±5 °/s a datasheet allows, the norm 7.1 °/s; a clip
    # of the norm held the estimate at 5 °/s (2.1 °/s left for ever), the clip is per axis
    q = S.random_motion(1200.0, RATE, max_rate_dps=90.0, seed=3)
    sim = S.imu_from_trajectory(q, RATE, noise=S.SensorNoise.mpu9250(RATE, bias_dps=bias_dps),
                                seed=1)
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
    assert not (res.flags & K.FLAG_REST).any()
    np.testing.assert_allclose(np.degrees(res.bias[-1]), bias_dps, atol=0.3)
    e = _errors(res.quat, sim.quat)
    last = slice(-len(q) // 5, None)
    assert np.sqrt(np.mean(e.total_deg[last] ** 2)) < 1.5
    off = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE,
                  params=rf.FilterParams(bias_tau_motion=float("inf")))
    assert np.sqrt(np.mean(_errors(off.quat, sim.quat).total_deg[last] ** 2)) > 8.0


def test_bias_in_motion_does_not_walk_away_over_an_hour() -> None:
    rate = 50.0
    q = S.random_motion(3600.0, rate, max_rate_dps=90.0, seed=9)
    sim = S.imu_from_trajectory(q, rate, noise=S.SensorNoise.mpu9250(rate), seed=1)
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=rate)
    truth = np.radians([0.5, -0.3, 0.4])  # SensorNoise.mpu9250's residual offset
    n = len(q)
    assert np.degrees(np.abs(res.bias[n // 2:] - truth)).max() < 0.05  # after half an hour
    e = _errors(res.quat, sim.quat).total_deg
    second, last = e[n // 3: n // 2], e[-n // 6:]
    assert np.sqrt(np.mean(last**2)) < 1.2 * np.sqrt(np.mean(second**2))
    assert np.sqrt(np.mean(last**2)) < 0.2


def test_bias_in_motion_converges_within_two_minutes() -> None:
    # never still: the fixed integral gain and the along-the-axis rule took ~6 min per e-fold
    # (0.39 °/s of the 0.7 °/s offset left after 2 min); the regression on the low-passed
    # rotation with the gain of a running mean learns it in about a minute
    q = S.random_motion(180.0, RATE, max_rate_dps=100.0, seed=21)
    sim = S.imu_from_trajectory(q, RATE, noise=S.SensorNoise.mpu9250(RATE), seed=3)
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
    assert not (res.flags & K.FLAG_REST).any()
    truth = np.radians([0.5, -0.3, 0.4])  # SensorNoise.mpu9250's residual offset
    assert np.degrees(np.abs(res.bias[int(120 * RATE)] - truth)).max() < 0.12
    e = _errors(res.quat, sim.quat).total_deg[int(60 * RATE):]
    assert np.sqrt(np.mean(e**2)) < 0.6


def _shaken(n: int, amp: float, seed: int) -> np.ndarray:
    """A shaking of the sensor, m/s² (n, 3) in the earth frame: three tones (4–9 Hz) per axis,
    ``amp`` rms per axis, that never stop (a vehicle, a handheld tool)."""
    t = np.arange(n) / RATE
    rng = np.random.default_rng(seed)
    lin = np.zeros((len(t), 3))
    for axis in range(3):
        for f in (4.1, 6.7, 9.3):
            lin[:, axis] += np.sin(2 * np.pi * f * t + rng.uniform(0.0, 2 * np.pi))
    return lin * (amp / np.sqrt(1.5))


@pytest.mark.parametrize("seed", [3, 4])
def test_bias_in_motion_is_learned_while_vibration_keeps_the_gates_low(seed: int) -> None:
    # never still, and shaken by 1 m/s² rms per axis: the gates on the residuals stay partly
    # closed. A running mean that counted every second at full weight learned at the gates'
    # rate (0.51 and 0.60 °/s of the offset left after 2 min, 2.3° and 3.2° rms after the
    # first minute); counting the seconds by the largest gate learns it as without shaking
    # (0.18 and 0.28 °/s, 1.05° and 1.08°)
    q = S.random_motion(180.0, RATE, max_rate_dps=90.0, seed=seed)
    bias_dps = (1.5, -1.0, 1.0)
    sim = S.imu_from_trajectory(q, RATE, noise=S.SensorNoise.mpu9250(RATE, bias_dps=bias_dps),
                                lin_acc=_shaken(len(q), 1.0, seed), seed=1)
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
    assert not (res.flags & K.FLAG_REST).any()
    left = np.degrees(np.linalg.norm(res.bias[int(120 * RATE)] - np.radians(bias_dps)))
    assert left < 0.4
    e = _errors(res.quat, sim.quat).total_deg[int(60 * RATE):]
    assert np.sqrt(np.mean(e**2)) < 1.6


def test_short_still_start_gives_the_bias_before_the_first_burst() -> None:
    # 3 s still, then 10 g bursts: the rest detector's low-passes started at zero and missed the
    # first rest, and a rest shorter than bias_tau_rest learned only part of the offset
    sc = S.translation_bursts(60.0, RATE, peak_g=10.0, seed=5)
    sim = sc.simulate(noise=S.SensorNoise.mpu9250(RATE), seed=15)
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
    i0 = int(np.argmax(sc.movement))
    truth = np.radians([0.5, -0.3, 0.4])
    assert np.degrees(np.abs(res.bias[i0 - 1] - truth)).max() < 0.05
    assert np.sqrt(np.mean(_errors(res.quat, sim.quat).total_deg ** 2)) < 0.45


def test_steady_rotation_about_one_axis_learns_the_bias_across_it() -> None:
    # 90 °/s about a fixed axis for 20 min: the along-the-axis rule never learned the offset
    # across the axis (0.64 °/s left for ever); the regressor learns it without circling away
    rate = 50.0
    t = np.arange(int(1200 * rate)) / rate
    axis = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    q = rf.quaternion.multiply(rf.quaternion.quaternion_from_euler([0.3, -0.2, 1.0]),
                               rf.quaternion.quaternion_from_axis_angle(axis, np.radians(90.0) * t))
    sim = S.imu_from_trajectory(q, rate, noise=S.SensorNoise.mpu9250(rate), seed=4)
    res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=rate)
    err = np.degrees(np.linalg.norm(res.bias - np.radians([0.5, -0.3, 0.4]), axis=1))
    n = len(t)
    assert err[-1] < 0.4
    assert err[n // 2:].max() < err[n // 4]  # shrinking, not circling
    e = _errors(res.quat, sim.quat).total_deg
    assert np.sqrt(np.mean(e[n // 2:] ** 2)) < 0.3


def test_magnet_pass_does_not_corrupt_the_bias() -> None:
    # a field the heading gate half trusts fed the bias at full weight; with gh² it moves the
    # heading a little but not the bias
    out = []
    for seed in (0, 1, 2, 3):
        sc = S.magnet_pass(60.0, RATE, seed=seed)
        sim = sc.simulate(noise=S.SensorNoise.mpu9250(RATE), seed=seed)
        res = rf.fuse(sim.gyr, sim.acc, sim.mag, rate=RATE)
        start = int(np.flatnonzero(sc.movement)[0])
        out.append(np.sqrt(np.mean(_errors(res.quat, sim.quat).total_deg[start:] ** 2)))
    assert np.mean(out) < 3.0

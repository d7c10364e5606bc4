"""Simulated scenarios (translation bursts, magnet pass, biases) against their physical definitions.

The readings are checked with scipy's Rotation, not with the simulator's own quaternion code.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import GRAVITY
from scipy.spatial.transform import Rotation

import rotorfusion as rf
from rotorfusion import simulate as sim
from rotorfusion.io import Recording

RATE = 100.0


def _to_sensor(q: np.ndarray, v_earth: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(q, scalar_first=True).inv().apply(v_earth)


def test_translation_bursts_acc_is_gravity_plus_lin_acc_in_the_sensor_frame():
    sc = sim.translation_bursts(30.0, RATE, peak_g=10.0, seed=1)
    rec = sc.simulate()
    assert sc.lin_acc is not None
    spec = sc.lin_acc + np.array([0.0, 0.0, GRAVITY])
    np.testing.assert_allclose(rec.acc, _to_sensor(sc.quat, spec), rtol=0, atol=1e-10)
    # acc minus the linear acceleration is gravity, rotated into the sensor frame
    np.testing.assert_allclose(rec.acc - _to_sensor(sc.quat, sc.lin_acc),
                               _to_sensor(sc.quat, np.tile([0.0, 0.0, GRAVITY], (len(rec.acc), 1))),
                               rtol=0, atol=1e-10)


def test_translation_bursts_peak_velocity_and_rests():
    duration, rest, burst = 40.0, 3.0, 3.0
    sc = sim.translation_bursts(duration, RATE, peak_g=10.0, burst_s=burst, rest_s=rest, seed=2)
    assert sc.lin_acc is not None
    assert sc.position is not None
    assert sc.movement is not None
    n_bursts = int((duration - rest) // (burst + rest))
    t = np.arange(len(sc.quat)) / RATE
    norm = np.linalg.norm(sc.lin_acc, axis=1)
    vel = np.cumsum(sc.lin_acc, axis=0) / RATE
    for k in range(n_bursts):
        t0 = rest + k * (burst + rest)
        inside = (t > t0) & (t < t0 + burst)
        assert norm[inside].max() == pytest.approx(10.0 * GRAVITY, rel=1e-12)
        after = (t >= t0 + burst) & (t < t0 + burst + rest)
        # velocity (the running integral of lin_acc) and position back to zero after each burst
        assert np.abs(vel[after]).max() < 1e-9
        assert np.abs(sc.position[after]).max() < 1e-12
        # (the second difference at the burst's last sample still sees its neighbour before)
        assert np.abs(sc.lin_acc[after & (t > t0 + burst + 1.5 / RATE)]).max() < 1e-9
    # bounded position: about A = peak / (2π f)² ≈ 0.28 m at 3 Hz
    assert np.abs(sc.position).max() < 0.3
    # the sensor is still during the rests and turns during the bursts
    gyr = sc.simulate().gyr
    assert np.abs(gyr[~sc.movement][1:]).max() < 1e-12
    assert np.degrees(np.linalg.norm(gyr[sc.movement], axis=1)).max() > 20.0


def test_translation_bursts_refuses():
    with pytest.raises(ValueError, match="no burst"):
        sim.translation_bursts(5.0, RATE, burst_s=3.0, rest_s=3.0)
    with pytest.raises(ValueError, match="peak_g"):
        sim.translation_bursts(30.0, RATE, peak_g=0.0)


def test_magnet_pass_adds_the_dipole_in_the_earth_frame():
    sc = sim.magnet_pass(40.0, RATE, peak_ut=50.0, pass_s=10.0, seed=3)
    rec = sc.simulate(field_ut=48.0, dip_deg=60.0)
    assert sc.mag_disturbance is not None
    assert sc.movement is not None
    dip = np.radians(60.0)
    earth = 48.0 * np.array([0.0, np.cos(dip), -np.sin(dip)])
    np.testing.assert_allclose(rec.mag, _to_sensor(sc.quat, earth + sc.mag_disturbance),
                               rtol=0, atol=1e-10)
    size = np.linalg.norm(sc.mag_disturbance, axis=1)
    assert size.max() == pytest.approx(50.0, rel=1e-12)
    t = np.arange(len(size)) / RATE
    # large at the closest approach, ~1/r³ fading: a tenth of the peak at ±pass_s/2, tiny far off
    assert size[np.argmin(np.abs(t - 20.0))] == pytest.approx(50.0, rel=0.01)
    assert 0.05 < size[np.argmin(np.abs(t - 25.0))] / 50.0 < 0.15
    assert size[t < 5.0].max() < 0.5
    # the total field changes in magnitude and direction by a large fraction of the earth field
    total = earth + sc.mag_disturbance
    cosang = total @ earth / (np.linalg.norm(total, axis=1) * 48.0)
    assert np.degrees(np.arccos(np.clip(cosang, -1, 1))).max() > 30.0
    assert np.abs(np.linalg.norm(total, axis=1) - 48.0).max() > 0.3 * 48.0
    assert sc.movement.sum() == pytest.approx(10.0 * RATE, abs=2)
    # the sensor rotates all along
    assert np.degrees(np.linalg.norm(rec.gyr, axis=1)).mean() > 10.0


def test_magnet_pass_refuses():
    with pytest.raises(ValueError, match="centre_s"):
        sim.magnet_pass(10.0, RATE, centre_s=20.0)


def test_dipole_field_on_and_off_axis():
    m = np.array([0.0, 0.0, 2.0])
    np.testing.assert_allclose(sim.dipole_field([0.0, 0.0, 1.0], m), [0.0, 0.0, 4.0])
    np.testing.assert_allclose(sim.dipole_field([2.0, 0.0, 0.0], m), [0.0, 0.0, -0.25])


def test_constant_gyro_bias_up_to_5_dps_is_added_exactly():
    q = sim.random_motion(10.0, RATE, seed=4)
    bias = np.radians([3.0, -4.0, 5.0])
    clean = sim.imu_from_trajectory(q, RATE)
    biased = sim.imu_from_trajectory(q, RATE, noise=sim.SensorNoise(gyr_bias=tuple(bias)))
    np.testing.assert_allclose(biased.gyr - clean.gyr, np.broadcast_to(bias, clean.gyr.shape),
                               rtol=0, atol=1e-14)
    np.testing.assert_array_equal(biased.acc, clean.acc)


def test_random_motion_never_rests():
    q = sim.random_motion(600.0, RATE, max_rate_dps=100.0, seed=5)
    speed = np.degrees(np.linalg.norm(sim.imu_from_trajectory(q, RATE).gyr, axis=1))
    # over every 2-s window the sensor turns (no rest for a rest detector to find)
    windows = speed[: len(speed) // 200 * 200].reshape(-1, 200)
    assert windows.max(axis=1).min() > 5.0


def test_to_recording_and_uncalibrated_mag():
    s = sim.magnet_pass(20.0, RATE, seed=6).simulate(noise=sim.SensorNoise(mag_std=0.1))
    rec = s.to_recording(name="pass")
    assert isinstance(rec, Recording)
    assert (rec.rate, rec.frame, rec.name) == (RATE, "ENU", "pass")
    assert rec.movement is None
    np.testing.assert_array_equal(rec.ref_quat, s.quat)
    np.testing.assert_array_equal(rec.mag, s.mag)
    un = rf.perturb.uncalibrate_mag(rec, 1.5, (15.0, -10.0, 8.0))
    np.testing.assert_allclose(un.mag, 1.5 * s.mag + [15.0, -10.0, 8.0], rtol=0, atol=1e-13)
    mov = np.ones(len(rec), dtype=bool)
    assert s.to_recording(movement=mov).movement is not None
    ned = sim.imu_from_trajectory(s.quat, RATE, frame="NED").to_recording()
    assert ned.frame == "NED"

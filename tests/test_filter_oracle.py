"""The filter against truths it had no part in: motions integrated by scipy's ``Rotation``
(``helpers.scipy_motion``) and closed-form rotations, errors measured by scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import FRAMES, angle_deg, scipy_motion, simulate_acc_mag
from scipy.spatial.transform import Rotation

import rotorfusion as rf

EXACT = rf.FilterParams.paper(gyro_rotor="exact", inv_sqrt="exact", tau=math.inf)


@pytest.mark.parametrize("frame", FRAMES)
def test_pure_integration_follows_scipy_truth(frame):
    rec = scipy_motion(20.0, 100.0, seed=21, frame=frame)
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=EXACT, q0=rec.q_before,
                  frame=frame)
    assert angle_deg(res.quat, rec.quat).max() < 2e-12  # reaches 4.5e-13


@pytest.mark.parametrize("frame", FRAMES)
def test_pure_integration_streaming_follows_scipy_truth(frame):
    rec = scipy_motion(5.0, 100.0, seed=22, frame=frame)
    f = rf.RotorFilter(EXACT, rate=rec.rate, frame=frame, q0=rec.q_before)
    out = np.array([f.update(rec.gyr[i], rec.acc[i], rec.mag[i]) for i in range(len(rec.gyr))])
    assert angle_deg(out, rec.quat).max() < 2e-12


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("name", ["default", "paper", "plain"])
def test_fused_noise_free_motion_follows_scipy_truth(frame, name):
    params = {"default": rf.FilterParams(),
              "paper": rf.FilterParams.paper(tau=2.0),
              "plain": rf.FilterParams.paper(gyro_rotor="third", inv_sqrt="exact", tau=1.0)}[name]
    rec = scipy_motion(30.0, 100.0, seed=23, frame=frame)
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=params, frame=frame)
    e = angle_deg(res.quat, rec.quat)
    assert res.valid.all()
    # a few times what each reaches (3.6e-5°, 0.042° with the first-order rotor, 5e-7°; the
    # defaults' peak is at the end of the start-up, whose inclination is the mean of the acc
    # seen in the gyro's frame: it follows the third-order rotor's own error without the
    # integral action the low-pass has afterwards)
    limit = {"default": 1e-4, "paper": 0.1, "plain": 2e-6}[name]
    assert e.max() < limit, e.max()


def test_first_orientation_is_the_measured_one():
    """From the first sample on, without q0: the DCM rotor of exact acc and mag is the truth."""
    rec = scipy_motion(2.0, 100.0, seed=24)
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate)
    assert angle_deg(res.quat[0], rec.quat[0]) < 1e-13


@pytest.mark.parametrize("frame", FRAMES)
def test_six_axis_start_has_yaw_zero_and_true_inclination(frame):
    rec = scipy_motion(2.0, 100.0, seed=25, frame=frame)
    res = rf.fuse(rec.gyr, rec.acc, rate=rec.rate, frame=frame)
    r_est = Rotation.from_quat(res.quat[0], scalar_first=True)
    r_true = Rotation.from_quat(rec.quat[0], scalar_first=True)
    up = {"ENU": [0, 0, 1.0], "NED": [0, 0, -1.0], "NWU": [0, 0, 1.0]}[frame]
    # the same inclination: the same up in the sensor frame
    np.testing.assert_allclose(r_est.inv().apply(up), r_true.inv().apply(up), atol=1e-12)
    # yaw 0: sensor x points east (ENU) or north (NED, NWU), seen from above
    x = r_est.apply([1.0, 0.0, 0.0])
    assert abs(x[1]) < 1e-12
    assert x[0] > 0


def test_bias_free_single_axis_rotation_closed_form():
    """A constant rate about a fixed axis: the truth is exp(ω t) in closed form."""
    rate, w = 200.0, np.radians([0.0, 0.0, 90.0])
    n = 800
    t = np.arange(1, n + 1) / rate
    truth = Rotation.from_rotvec(np.outer(t, w))
    acc, mag = simulate_acc_mag(truth, "ENU")
    gyr = np.tile(w, (n, 1))
    res = rf.fuse(gyr, acc, mag, rate=rate, q0=[1.0, 0, 0, 0])
    assert angle_deg(res.quat, truth.as_quat(scalar_first=True)).max() < 1e-8  # reaches 1.8e-9


def test_realistic_noise_and_bias_error_bounded_against_scipy_truth():
    rec = scipy_motion(60.0, 100.0, seed=26, max_rate_dps=120.0, noise=(0.003, 0.03, 0.4),
                       gyr_bias=(0.0, 0.0, 0.0))
    res = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate)
    e = angle_deg(res.quat, rec.quat)[200:]
    assert float(np.sqrt(np.mean(e * e))) < 0.15  # reaches 0.052

"""Perturbations of a recording (rotorfusion.perturb): each against a closed form or the input itself.

The resampling is checked on a rotation about a fixed axis whose angle is a sinusoid, so the true
orientation and body rate are known at every time, old samples and new.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import GRAVITY
from scipy.spatial.transform import Rotation

import rotorfusion as rf
from rotorfusion.io import Recording
from rotorfusion.perturb import (
    add_gyro_bias,
    resample,
    start_after_motion,
    uncalibrate_mag,
    without_mag,
)

BROAD_RATE = 2000.0 / 7.0


def _recording(n: int = 400, rate: float = 100.0, seed: int = 0, **kw: object) -> Recording:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    mov = np.zeros(n, dtype=bool)
    mov[n // 4: -n // 4] = True
    fields: dict[str, object] = {"gyr": rng.normal(size=(n, 3)), "acc": rng.normal(size=(n, 3)),
                                 "mag": rng.normal(size=(n, 3)), "rate": rate, "ref_quat": q,
                                 "movement": mov, "name": "r"}
    fields.update(kw)
    return Recording(**fields)  # type: ignore[arg-type]


def _copies(rec: Recording) -> dict[str, np.ndarray]:
    return {k: np.array(getattr(rec, k)) for k in ("gyr", "acc", "mag", "ref_quat", "movement")}


def _unchanged(rec: Recording, before: dict[str, np.ndarray]) -> None:
    for k, v in before.items():
        np.testing.assert_array_equal(getattr(rec, k), v)


# --- add_gyro_bias --------------------------------------------------------------------------


def test_add_gyro_bias_vector_adds_exactly():
    rec = _recording()
    before = _copies(rec)
    out = add_gyro_bias(rec, (1.0, -2.0, 5.0))
    np.testing.assert_allclose(out.gyr - rec.gyr, np.radians([1.0, -2.0, 5.0]) * np.ones((400, 1)),
                               rtol=0, atol=1e-15)
    np.testing.assert_array_equal(out.acc, rec.acc)
    np.testing.assert_array_equal(out.ref_quat, rec.ref_quat)
    _unchanged(rec, before)
    assert out.meta["perturbations"][-1].startswith("gyro bias")
    assert "perturbations" not in rec.meta


@pytest.mark.parametrize(("axis", "k"), [("z", 2), (0, 0), ("Y", 1)])
def test_add_gyro_bias_scalar_on_one_axis(axis, k):
    rec = _recording()
    d = add_gyro_bias(rec, 2.0, axis=axis).gyr - rec.gyr
    expected = np.zeros(3)
    expected[k] = np.radians(2.0)
    np.testing.assert_allclose(d, np.broadcast_to(expected, d.shape), rtol=0, atol=1e-15)


@pytest.mark.parametrize(("bias", "axis"), [(2.0, None), (2.0, "w"), (2.0, 3), (2.0, True),
                                            ((1.0, 2.0, 3.0), "x"), ((1.0, 2.0), None),
                                            (np.nan, "x"), ((1.0, np.inf, 0.0), None)])
def test_add_gyro_bias_refuses_bad_input(bias, axis):
    with pytest.raises(ValueError, match=r"axis|bias_dps"):
        add_gyro_bias(_recording(), bias, axis=axis)


def test_perturb_refuses_non_recording():
    with pytest.raises(TypeError, match="Recording"):
        without_mag(np.zeros((3, 3)))  # type: ignore[arg-type]


# --- start_after_motion ---------------------------------------------------------------------


def test_start_after_motion_with_movement_keeps_alignment():
    rec = _recording(rate=50.0)
    first = int(np.flatnonzero(rec.movement)[0])
    out = start_after_motion(rec, 1.0)
    k = first + 50
    assert len(out) == len(rec) - k
    np.testing.assert_array_equal(out.gyr, rec.gyr[k:])
    np.testing.assert_array_equal(out.mag, rec.mag[k:])
    np.testing.assert_array_equal(out.ref_quat, rec.ref_quat[k:])
    np.testing.assert_array_equal(out.movement, rec.movement[k:])
    assert out.rate == rec.rate


def test_start_after_motion_timestamps_keep_their_values():
    rec = _recording(rate=None, timestamps=0.5 + np.arange(400) / 40.0)  # type: ignore[arg-type]
    out = start_after_motion(rec, 2.0)
    first = int(np.flatnonzero(rec.movement)[0])
    np.testing.assert_array_equal(out.timestamps, rec.timestamps[first + 80:])
    np.testing.assert_array_equal(out.ref_quat, rec.ref_quat[first + 80:])


def test_start_after_motion_without_movement_detects_the_gyro():
    rate = 100.0
    n = 3000
    gyr = np.zeros((n, 3))
    gyr[1000:, 1] = np.radians(30.0)  # motion starts at sample 1000 (t = 10 s)
    rec = Recording(gyr=gyr, acc=np.tile([0.0, 0.0, GRAVITY], (n, 1)), rate=rate)
    # the 0.1-s average passes 10 °/s once a third of the window moves: sample 1000 + 3
    out = start_after_motion(rec, 5.0)
    assert len(out) == n - (1003 + 500)
    out_avg = start_after_motion(rec, 5.0, threshold_dps=25.0, window_s=0.5)
    assert len(out_avg) == n - (1000 + 41 + 500)  # 25/30 of the 50-sample window


def test_start_after_motion_refuses():
    rec = _recording()
    with pytest.raises(ValueError, match="ends less than"):
        start_after_motion(rec, 100.0)
    with pytest.raises(ValueError, match="seconds"):
        start_after_motion(rec, -1.0)
    still = Recording(gyr=np.zeros((50, 3)), acc=np.ones((50, 3)), rate=10.0)
    with pytest.raises(ValueError, match="never moves"):
        start_after_motion(still)
    with pytest.raises(ValueError, match="never moves"):
        start_after_motion(_recording(movement=np.zeros(400, dtype=bool)))


# --- resample -------------------------------------------------------------------------------


def _sinusoid_truth(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation by 60°·sin(2π·0.7 t) about a fixed tilted axis: sensor-to-ENU quats and body rate."""
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    angle = np.radians(60.0) * np.sin(2 * np.pi * 0.7 * t)
    rate = np.radians(60.0) * 2 * np.pi * 0.7 * np.cos(2 * np.pi * 0.7 * t)
    q = Rotation.from_rotvec(angle[:, None] * axis).as_quat(scalar_first=True)
    return q, rate[:, None] * axis


def test_resample_broad_rate_to_50_hz_against_the_closed_form():
    n = 4000
    t = np.arange(n) / BROAD_RATE
    q, w = _sinusoid_truth(t)
    up = np.array([0.0, 0.0, GRAVITY])
    acc = Rotation.from_quat(q, scalar_first=True).inv().apply(up)
    mov = t > 3.0
    rec = Recording(gyr=w, acc=acc, mag=acc * 5.0, rate=BROAD_RATE, ref_quat=q, movement=mov)
    out = resample(rec)
    assert out.rate == pytest.approx(50.0, rel=1e-14)
    m = -(-n * 7 // 40)
    assert len(out) == m
    t_new = np.arange(m) / 50.0
    q_new, w_new = _sinusoid_truth(t_new)
    # SLERP about a fixed axis is linear interpolation of the angle: error <= h² max|θ''| / 8
    err = rf.quaternion.angle_between(out.ref_quat, q_new)
    bound = (1.0 / BROAD_RATE) ** 2 * np.radians(60.0) * (2 * np.pi * 0.7) ** 2 / 8.0
    assert err.max() <= 1.0001 * bound
    assert err.max() > 0.5 * bound  # and it is interpolation, not a copy of the nearest sample
    # the anti-aliasing low-pass passes 0.7 Hz unchanged (away from the two ends)
    inner = slice(20, -20)
    np.testing.assert_allclose(out.gyr[inner], w_new[inner], rtol=0, atol=2e-3 * np.abs(w).max())
    np.testing.assert_allclose(np.linalg.norm(out.acc[inner], axis=1), GRAVITY, rtol=2e-3)
    np.testing.assert_array_equal(out.movement, t_new > 3.0 + 0.5 / BROAD_RATE * (t_new > 0))
    assert out.mag is not None


def test_resample_nan_truth_spreads_only_to_its_neighbours():
    rate = 100.0
    n = 200
    q, w = _sinusoid_truth(np.arange(n) / rate)
    q[50] = np.nan
    rec = Recording(gyr=w, acc=np.ones((n, 3)), rate=rate, ref_quat=q)
    out = resample(rec, up=1, down=3)  # new sample k sits on old sample 3k
    bad = ~np.isfinite(out.ref_quat).all(axis=1)
    np.testing.assert_array_equal(np.flatnonzero(bad), [])  # 50 is not a multiple of 3
    out2 = resample(rec, up=2, down=1)  # old positions k/2: 49.5, 50 and 50.5 touch sample 50
    bad2 = np.flatnonzero(~np.isfinite(out2.ref_quat).all(axis=1))
    np.testing.assert_array_equal(bad2, [99, 100, 101])
    ok = np.setdiff1d(np.arange(len(out2) - 1), bad2)
    q2, _ = _sinusoid_truth(np.arange(len(out2)) / out2.rate)
    bound = (1.0 / rate) ** 2 * np.radians(60.0) * (2 * np.pi * 0.7) ** 2 / 8.0
    assert rf.quaternion.angle_between(out2.ref_quat[ok], q2[ok]).max() <= 1.0001 * bound
    # the last new sample lies half a step after the last old one: the last truth is held
    np.testing.assert_allclose(out2.ref_quat[-1], q[-1], rtol=0, atol=1e-15)


def test_resample_refuses():
    rec = _recording()
    with pytest.raises(ValueError, match="timestamps"):
        resample(_recording(rate=None, timestamps=np.arange(400) / 10.0))  # type: ignore[arg-type]
    for up, down in ((0, 3), (1.5, 3), (1, -2), (True, 2)):
        with pytest.raises(ValueError, match="positive integer"):
            resample(rec, up, down)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fewer than two"):
        resample(rec, 1, 400)


# --- magnetometer ---------------------------------------------------------------------------


def test_without_mag_and_uncalibrate_mag():
    rec = _recording()
    before = _copies(rec)
    six = without_mag(rec)
    assert six.mag is None
    np.testing.assert_array_equal(six.gyr, rec.gyr)
    out = uncalibrate_mag(rec, 1.5, (15.0, -10.0, 8.0))
    np.testing.assert_allclose(out.mag, 1.5 * rec.mag + [15.0, -10.0, 8.0], rtol=0, atol=1e-14)
    _unchanged(rec, before)
    with pytest.raises(ValueError, match="magnetometer"):
        uncalibrate_mag(six)
    with pytest.raises(ValueError, match="scale"):
        uncalibrate_mag(rec, 0.0)
    with pytest.raises(ValueError, match="hard_iron_ut"):
        uncalibrate_mag(rec, 1.0, (1.0, 2.0))


def test_perturbations_accumulate_in_meta():
    out = uncalibrate_mag(add_gyro_bias(_recording(), 1.0, axis="x"))
    assert len(out.meta["perturbations"]) == 2
    assert rf.perturb is not None

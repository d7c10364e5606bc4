"""BROAD error metrics on constructed errors of known angles (truth from scipy's Rotation)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rotorfusion import metrics

N = 200


def _random_refs(seed: int, n: int = N) -> Rotation:
    return Rotation.random(n, random_state=seed)


def _quat(r: Rotation) -> np.ndarray:
    return r.as_quat(scalar_first=True)


def _horizontal_axes(rng: np.random.Generator, n: int) -> np.ndarray:
    phi = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=-1)


def test_sample_errors_pure_heading_error() -> None:
    rng = np.random.default_rng(1)
    heading = rng.uniform(-170, 170, N)
    ref = _random_refs(1)
    est = Rotation.from_rotvec(np.radians(heading)[:, None] * [0, 0, 1]) * ref  # earth-frame error
    e = metrics.sample_errors(_quat(est), _quat(ref))
    np.testing.assert_allclose(e.heading_deg, np.abs(heading), atol=1e-9)
    np.testing.assert_allclose(e.inclination_deg, 0.0, atol=1e-5)
    np.testing.assert_allclose(e.total_deg, np.abs(heading), atol=1e-9)


def test_sample_errors_pure_inclination_error() -> None:
    rng = np.random.default_rng(2)
    tilt = rng.uniform(0, 170, N)
    ref = _random_refs(2)
    est = Rotation.from_rotvec(np.radians(tilt)[:, None] * _horizontal_axes(rng, N)) * ref
    e = metrics.sample_errors(_quat(est), _quat(ref))
    np.testing.assert_allclose(e.inclination_deg, tilt, atol=1e-6)
    np.testing.assert_allclose(e.heading_deg, 0.0, atol=1e-9)
    np.testing.assert_allclose(e.total_deg, tilt, atol=1e-6)


@pytest.mark.parametrize("heading_first", [True, False])
def test_sample_errors_combined_heading_and_inclination(heading_first: bool) -> None:
    rng = np.random.default_rng(3)
    heading = rng.uniform(-120, 120, N)
    tilt = rng.uniform(0, 60, N)
    rz = Rotation.from_rotvec(np.radians(heading)[:, None] * [0, 0, 1])
    rh = Rotation.from_rotvec(np.radians(tilt)[:, None] * _horizontal_axes(rng, N))
    err = rz * rh if heading_first else rh * rz
    ref = _random_refs(3)
    e = metrics.sample_errors(_quat(err * ref), _quat(ref))
    np.testing.assert_allclose(e.heading_deg, np.abs(heading), atol=1e-7)
    np.testing.assert_allclose(e.inclination_deg, tilt, atol=1e-6)
    np.testing.assert_allclose(e.total_deg, np.degrees(err.magnitude()), atol=1e-6)


def test_sample_errors_body_frame_rotation_is_measured_in_earth_frame() -> None:
    # The sensor lies on its side (sensor z horizontal): a rotation about the sensor's z axis is
    # an inclination error in the earth frame, not a heading error.
    ref = Rotation.from_euler("x", np.full((N, 1), 90.0), degrees=True)
    angle = np.linspace(1, 60, N)
    est = ref * Rotation.from_rotvec(np.radians(angle)[:, None] * [0, 0, 1])
    e = metrics.sample_errors(_quat(est), _quat(ref))
    np.testing.assert_allclose(e.inclination_deg, angle, atol=1e-6)
    np.testing.assert_allclose(e.heading_deg, 0.0, atol=1e-9)


def test_sample_errors_sign_invariance() -> None:
    rng = np.random.default_rng(4)
    ref = _random_refs(4)
    est = Rotation.from_rotvec(rng.normal(scale=0.5, size=(N, 3))) * ref
    q_est, q_ref = _quat(est), _quat(ref)
    base = metrics.sample_errors(q_est, q_ref)
    flip = np.where(rng.random(N) < 0.5, -1.0, 1.0)[:, None]
    for a, b in [(-q_est, q_ref), (q_est, -q_ref), (flip * q_est, q_ref), (-q_est, flip * q_ref)]:
        e = metrics.sample_errors(a, b)
        np.testing.assert_allclose(e.total_deg, base.total_deg, atol=1e-9)
        np.testing.assert_allclose(e.heading_deg, base.heading_deg, atol=1e-9)
        np.testing.assert_allclose(e.inclination_deg, base.inclination_deg, atol=1e-9)


def test_sample_errors_normalises_inputs() -> None:
    ref = _random_refs(5)
    est = Rotation.from_rotvec(np.tile([0.0, 0.0, np.radians(7.0)], (N, 1))) * ref
    e = metrics.sample_errors(3.0 * _quat(est), 0.25 * _quat(ref))
    np.testing.assert_allclose(e.heading_deg, 7.0, atol=1e-9)


def test_error_quaternion_is_earth_frame_error() -> None:
    ref = _random_refs(6)
    err = Rotation.random(N, random_state=7)
    e = metrics.error_quaternion(_quat(err * ref), _quat(ref))
    expected = _quat(err)
    sign = np.where(np.sum(e * expected, axis=1) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(sign * e, expected, atol=1e-12)


def test_sample_errors_nan_reference_gives_nan() -> None:
    ref = _quat(_random_refs(8, 5))
    ref[2] = np.nan
    e = metrics.sample_errors(ref, ref)
    assert np.isnan(e.total_deg[2])
    assert np.isnan(e.heading_deg[2])
    assert np.isnan(e.inclination_deg[2])
    assert np.isfinite(np.delete(e.total_deg, 2)).all()


def test_rmse_known_values() -> None:
    angles = np.array([3.0, 4.0, 0.0, 12.0])
    ref = Rotation.identity(4)
    est = Rotation.from_rotvec(np.radians(angles)[:, None] * [0, 0, 1])
    r = metrics.rmse(_quat(est), _quat(ref))
    assert r.n_samples == 4
    assert r.heading_deg == pytest.approx(np.sqrt(np.mean(angles**2)), abs=1e-9)
    assert r.total_deg == pytest.approx(np.sqrt(np.mean(angles**2)), abs=1e-9)
    assert r.inclination_deg == pytest.approx(0.0, abs=1e-5)


def test_rmse_skips_nan_reference() -> None:
    angles = np.array([2.0, 50.0, 6.0, 80.0])
    q_ref = _quat(Rotation.identity(4))
    q_est = _quat(Rotation.from_rotvec(np.radians(angles)[:, None] * [1, 0, 0]))
    q_ref[[1, 3]] = np.nan
    r = metrics.rmse(q_est, q_ref)
    assert r.n_samples == 2
    assert r.inclination_deg == pytest.approx(np.sqrt((4.0 + 36.0) / 2), abs=1e-6)


def test_rmse_movement_mask() -> None:
    angles = np.array([2.0, 50.0, 6.0, 80.0])
    q_ref = _quat(Rotation.identity(4))
    q_est = _quat(Rotation.from_rotvec(np.radians(angles)[:, None] * [0, 0, 1]))
    r = metrics.rmse(q_est, q_ref, movement=np.array([True, False, True, False]))
    assert r.n_samples == 2
    assert r.total_deg == pytest.approx(np.sqrt((4.0 + 36.0) / 2), abs=1e-9)


def test_rmse_nan_estimate_is_not_hidden() -> None:
    q_ref = _quat(Rotation.identity(3))
    q_est = q_ref.copy()
    q_est[1] = np.nan
    assert np.isnan(metrics.rmse(q_est, q_ref).total_deg)
    r = metrics.rmse(q_est, q_ref, movement=np.array([True, False, True]))
    assert r.total_deg == pytest.approx(0.0, abs=1e-6)


def test_rmse_no_sample_counted_is_nan() -> None:
    q = _quat(Rotation.identity(3))
    r = metrics.rmse(q, q, movement=np.zeros(3, dtype=bool))
    assert r.n_samples == 0
    assert np.isnan(r.total_deg)
    assert np.isnan(r.heading_deg)
    assert np.isnan(r.inclination_deg)


def test_rmse_bad_input() -> None:
    q = _quat(Rotation.identity(3))
    with pytest.raises(ValueError, match="q_est and q_ref"):
        metrics.rmse(q, q[:2])
    with pytest.raises(ValueError, match="q_est"):
        metrics.rmse(q[:, :3], q)
    with pytest.raises(TypeError, match="movement"):
        metrics.rmse(q, q, movement=np.ones(3))
    with pytest.raises(ValueError, match="movement"):
        metrics.rmse(q, q, movement=np.ones(2, dtype=bool))
    with pytest.raises(TypeError, match="q_ref"):
        metrics.rmse(q, "abc")


def test_mean_rmse_is_plain_mean() -> None:
    a = metrics.ErrorRmse(1.0, 2.0, 3.0, 10)
    b = metrics.ErrorRmse(3.0, 4.0, 5.0, 30)
    m = metrics.mean_rmse([a, b])
    assert (m.total_deg, m.heading_deg, m.inclination_deg, m.n_samples) == (2.0, 3.0, 4.0, 40)
    with pytest.raises(ValueError, match="at least one"):
        metrics.mean_rmse([])
    with pytest.raises(TypeError, match="ErrorRmse"):
        metrics.mean_rmse([1.0])


def test_error_rmse_to_dict_round_trip() -> None:
    r = metrics.ErrorRmse(1.5, 0.5, 1.0, 7)
    assert metrics.ErrorRmse(**r.to_dict()) == r

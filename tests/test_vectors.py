"""Attitude from vector observations against simulated sensors with known scipy rotations."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import (
    FRAMES,
    GRAVITY,
    assert_same_rotation,
    direction,
    enu_to_frame,
    from_scipy,
    sign_aligned,
    simulate_acc_mag,
)
from scipy.spatial.transform import Rotation

import rotorfusion as rf
from rotorfusion import quaternion as quat
from rotorfusion.vectors import dcm, fqa, saam, tilt

METHODS = [dcm, fqa, saam]
N = 500
#: Largest relative error of one fast inverse square root (fastmath module table, 1 step).
FAST_ISQRT_ERR = {"quake": 1.753e-3, "moroz": 6.51e-4}


def _random_case(frame: str, n: int = N, seed: int = 0):
    """Random attitudes relative to ``frame``, random dips, and the simulated readings."""
    rng = np.random.default_rng([seed, *map(ord, frame)])
    rotations = Rotation.random(n, rng=rng)
    dip = rng.uniform(-80.0, 80.0, n)
    acc, mag = simulate_acc_mag(rotations, frame, dip)
    return rotations, acc, mag


def _north_component_nwu(rotations: Rotation, frame: str) -> np.ndarray:
    """x of the sensor-to-NWU rotor; SAAM's closed form is proportional to it."""
    nwu_from_frame = Rotation.from_matrix(enu_to_frame("NWU") @ enu_to_frame(frame).T)
    return (nwu_from_frame * rotations).as_quat(scalar_first=True)[:, 1]


# ---------------------------------------------------------------- accuracy on random attitudes


@pytest.mark.parametrize("frame", FRAMES)
def test_dcm_matches_scipy_rotations(frame):
    rotations, acc, mag = _random_case(frame)
    q = dcm(acc, mag, frame=frame)
    assert q.shape == (N, 4)
    assert_same_rotation(q, from_scipy(rotations, (N,)), 1e-14)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-15 * 4)


@pytest.mark.parametrize("frame", FRAMES)
def test_fqa_matches_scipy_rotations(frame):
    rotations, acc, mag = _random_case(frame)
    assert_same_rotation(fqa(acc, mag, frame=frame), from_scipy(rotations, (N,)), 1e-11)


@pytest.mark.parametrize("frame", FRAMES)
def test_saam_matches_scipy_rotations_away_from_its_singular_surface(frame):
    rotations, acc, mag = _random_case(frame)
    q = saam(acc, mag, frame=frame)
    x = _north_component_nwu(rotations, frame)
    far = np.abs(x) > 0.01
    assert far.sum() > 0.95 * N
    assert_same_rotation(q[far], from_scipy(rotations, (N,))[far], 1e-11)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("method", METHODS, ids=lambda f: f.__name__)
def test_methods_are_invariant_to_units_and_frame_changes(method, frame):
    _, acc, mag = _random_case(frame, n=60, seed=1)
    q = method(acc, mag, frame=frame)
    ok = np.isfinite(q).all(axis=1)
    assert ok.sum() >= 55
    np.testing.assert_allclose(method(1e-3 * acc, 1e4 * mag, frame=frame)[ok], q[ok],
                               rtol=0, atol=1e-12)
    for other in FRAMES:
        expected = rf.conventions.change_frame(q[ok], frame, other)
        assert_same_rotation(method(acc, mag, frame=other)[ok], expected, 1e-12)


def test_dcm_has_no_singular_attitude_on_the_24_cube_rotations():
    # right angles make D_k ties and zeros: every branch of eq. (9), and SAAM's and FQA's
    # singular attitudes, are among them
    rotations = Rotation.create_group("O")
    for frame in FRAMES:
        acc, mag = simulate_acc_mag(rotations, frame, 0.0)
        assert_same_rotation(dcm(acc, mag, frame=frame), from_scipy(rotations, (24,)), 1e-15 * 4)
        acc, mag = simulate_acc_mag(rotations, frame, 60.0)
        assert_same_rotation(dcm(acc, mag, frame=frame), from_scipy(rotations, (24,)), 1e-15 * 4)


def test_fqa_is_nan_exactly_at_pitch_90_on_the_cube_rotations():
    rotations = Rotation.create_group("O")
    acc, mag = simulate_acc_mag(rotations, "NWU", 60.0)
    q = fqa(acc, mag, frame="NWU")
    vertical_x = np.abs(acc[:, 0]) > 0.5 * GRAVITY  # sensor x axis along the vertical
    assert vertical_x.sum() == 8
    assert np.isnan(q[vertical_x]).all()
    assert_same_rotation(q[~vertical_x], from_scipy(rotations, (24,))[~vertical_x], 1e-15 * 4)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("method", ["quake", "moroz"])
def test_dcm_fast_inverse_sqrt_within_its_error(method, frame):
    rotations, acc, mag = _random_case(frame, seed=2)
    truth = from_scipy(rotations, (N,))
    q = dcm(acc, mag, frame=frame, inv_sqrt=method)
    eps = FAST_ISQRT_ERR[method]
    err = np.abs(sign_aligned(q, truth) - truth).max()
    # three normalisations, each off by at most eps: the rotor is off by a few eps, no more
    assert err < 3 * eps
    assert err > 0.3 * eps  # and the approximation is really in use
    assert np.abs(np.linalg.norm(q, axis=1) - 1.0).max() < 3 * eps
    assert quat.angle_between(q, truth).max() < 3 * eps


def test_dcm_rejects_an_unknown_inverse_sqrt():
    with pytest.raises(ValueError, match=r"^inv_sqrt must be one of"):
        dcm([0, 0, 1.0], [1.0, 0, 0], inv_sqrt="fast")


# ---------------------------------------------------------------- SAAM's singularity


@pytest.mark.parametrize("frame", FRAMES)
def test_saam_is_nan_level_and_right_way_up_at_every_heading(frame):
    heading = np.linspace(-np.pi, np.pi, 13)
    dip = np.linspace(-70.0, 70.0, 13)
    # level, z up: a rotation about up, relative to NWU
    q_nwu = np.stack([np.cos(heading / 2), 0 * heading, 0 * heading, np.sin(heading / 2)], 1)
    rotations = Rotation.from_matrix(enu_to_frame(frame) @ enu_to_frame("NWU").T) * \
        Rotation.from_quat(q_nwu, scalar_first=True)
    acc, mag = simulate_acc_mag(rotations, frame, dip)
    np.testing.assert_allclose(acc, np.tile([0.0, 0.0, GRAVITY], (13, 1)), atol=1e-14)
    assert np.isnan(saam(acc, mag, frame=frame)).all()
    # the other methods are fine there
    assert_same_rotation(dcm(acc, mag, frame=frame), from_scipy(rotations, (13,)), 1e-15 * 4)
    assert_same_rotation(fqa(acc, mag, frame=frame), from_scipy(rotations, (13,)), 1e-14)


def test_saam_is_singular_where_the_north_component_of_the_rotor_vanishes():
    # the documented singular surface: rotations from "level, x north" about axes ⊥ north
    rng = np.random.default_rng(30)
    axis = np.column_stack([np.zeros(40), rng.normal(size=(40, 2))])
    angle = rng.uniform(-np.pi, np.pi, 40)
    rotations = Rotation.from_rotvec(axis / np.linalg.norm(axis, axis=1, keepdims=True)
                                     * angle[:, None])
    acc, mag = simulate_acc_mag(rotations, "NWU", 50.0)
    assert np.isnan(saam(acc, mag, frame="NWU")).all()
    assert_same_rotation(dcm(acc, mag, frame="NWU"), from_scipy(rotations, (40,)), 1e-14)
    # upside down (a = (0, 0, -1)) with x north is off that surface: SAAM is right there
    flipped = Rotation.from_rotvec([[np.pi, 0.0, 0.0]])
    acc, mag = simulate_acc_mag(flipped, "NWU", 50.0)
    np.testing.assert_allclose(acc / GRAVITY, [[0.0, 0.0, -1.0]], atol=1e-15)
    assert_same_rotation(saam(acc, mag, frame="NWU"), from_scipy(flipped, (1,)), 1e-15 * 4)


def test_saam_near_its_singularity_is_finite_and_close():
    tilt_rad = np.array([1e-2, 1e-4, 1e-6])
    rotations = Rotation.from_rotvec(np.column_stack([tilt_rad, 0 * tilt_rad, 0 * tilt_rad]))
    acc, mag = simulate_acc_mag(rotations, "NWU", 60.0)
    q = saam(acc, mag, frame="NWU")
    assert_same_rotation(q, from_scipy(rotations, (3,)), 1e-8)


# ---------------------------------------------------------------- degenerate samples


GOOD_ACC = np.array([1.0, -2.0, 9.5])
GOOD_MAG = np.array([20.0, 5.0, -40.0])
DEGENERATE = {
    "zero acc": ([0.0, 0.0, 0.0], GOOD_MAG),
    "zero mag": (GOOD_ACC, [0.0, 0.0, 0.0]),
    "nan acc": ([np.nan, 0.0, 9.8], GOOD_MAG),
    "nan mag": (GOOD_ACC, [20.0, np.nan, -40.0]),
    "inf acc": ([np.inf, 0.0, 9.8], GOOD_MAG),
    "inf mag": (GOOD_ACC, [-np.inf, -np.inf, 1.0]),
    "acc parallel mag": (GOOD_ACC, 4.0 * GOOD_ACC),
    "acc antiparallel mag": (GOOD_ACC, -0.5 * GOOD_ACC),
}


@pytest.mark.parametrize("case", list(DEGENERATE))
@pytest.mark.parametrize("method", METHODS, ids=lambda f: f.__name__)
@pytest.mark.parametrize("frame", FRAMES)
def test_degenerate_samples_give_nan_and_leave_the_batch_intact(frame, method, case):
    rotations, acc, mag = _random_case(frame, n=9, seed=3)
    bad_acc, bad_mag = DEGENERATE[case]
    acc[[2, 5]] = bad_acc
    mag[[2, 5]] = bad_mag
    q = method(acc, mag, frame=frame)  # must not raise (and must not warn)
    assert np.isnan(q[[2, 5]]).all()
    good = np.setdiff1d(np.arange(9), [2, 5])
    expected = from_scipy(rotations, (9,))[good]
    x = _north_component_nwu(rotations, frame)[good]
    assert np.abs(x).min() > 1e-3  # no sample near SAAM's singular surface
    assert_same_rotation(q[good], expected, 1e-11)


@pytest.mark.parametrize("frame", FRAMES)
def test_tilt_degenerate_samples_give_nan(frame):
    acc = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 9.8], [np.nan, 1.0, 9.0], [0.0, np.inf, 1.0],
                    [3.0, -2.0, 8.0]])
    q = tilt(acc, frame=frame)
    assert np.isnan(q[[0, 2, 3]]).all()
    assert np.isfinite(q[[1, 4]]).all()


# ---------------------------------------------------------------- tilt


@pytest.mark.parametrize("frame", FRAMES)
def test_tilt_gives_the_inclination_with_zero_yaw(frame):
    rotations, acc, _ = _random_case(frame, seed=4)
    acc *= np.random.default_rng(5).uniform(0.2, 5.0, size=(N, 1))  # any unit
    q = tilt(acc, frame=frame)
    assert q.shape == (N, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-15 * 4)
    # it maps the measured specific force onto up, in that frame
    up = np.linalg.norm(acc, axis=1, keepdims=True) * direction(frame, "up")
    np.testing.assert_allclose(quat.rotate(q, acc), up, rtol=0, atol=1e-13)
    # zero ZYX yaw in that frame, and the true roll and pitch
    euler = quat.euler_from_quaternion(q)
    # the rounding of q itself moves yaw by ~eps / cos(pitch) (1.4e-14 at pitch -89.65°)
    np.testing.assert_allclose(euler[:, 2] * np.cos(euler[:, 1]), 0.0, rtol=0, atol=1e-15)
    true_yaw_pitch_roll = rotations.as_euler("ZYX")
    np.testing.assert_allclose(euler[:, 1], true_yaw_pitch_roll[:, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(euler[:, 0], true_yaw_pitch_roll[:, 2], rtol=0, atol=1e-12)
    # the truth differs from it by a rotation about up only
    diff = quat.multiply(from_scipy(rotations, (N,)), quat.conjugate(q))
    np.testing.assert_allclose(quat.rotate(diff, direction(frame, "up")),
                               np.tile(direction(frame, "up"), (N, 1)), rtol=0, atol=1e-13)


@pytest.mark.parametrize("frame", FRAMES)
def test_tilt_level_is_identity_and_broadcasts(frame):
    up_reading = np.array([0.0, 0.0, GRAVITY])  # level, right way up: sensor z along up
    q = tilt(up_reading, frame=frame)
    assert q.shape == (4,)
    np.testing.assert_allclose(quat.rotate(q, [0.0, 0.0, 1.0]), direction(frame, "up"),
                               atol=1e-15)
    rng = np.random.default_rng(6)
    acc = rng.normal(size=(2, 3, 3))
    out = tilt(acc, frame=frame)
    assert out.shape == (2, 3, 4)
    np.testing.assert_array_equal(out[1, 2], tilt(acc[1, 2], frame=frame))


# ---------------------------------------------------------------- shapes and arguments


@pytest.mark.parametrize("method", METHODS, ids=lambda f: f.__name__)
def test_one_acc_broadcasts_over_many_mag(method):
    rng = np.random.default_rng(7)
    acc = np.array([0.5, -1.0, 9.7])
    mag = rng.normal(size=(6, 3)) * 30.0
    q = method(acc, mag, frame="NED")
    assert q.shape == (6, 4)
    expected = method(np.tile(acc, (6, 1)), mag, frame="NED")
    np.testing.assert_array_equal(q, expected)
    np.testing.assert_array_equal(method(mag, acc), method(mag, np.tile(acc, (6, 1))))
    out = method(rng.normal(size=(2, 1, 3)), mag[:5], frame="NWU")
    assert out.shape == (2, 5, 4)
    assert method(acc, mag[0]).shape == (4,)


@pytest.mark.parametrize("method", METHODS, ids=lambda f: f.__name__)
def test_frame_given_by_name_or_member(method):
    _, acc, mag = _random_case("NED", n=5, seed=8)
    np.testing.assert_array_equal(method(acc, mag, frame="ned"),
                                  method(acc, mag, frame=rf.Frame.NED))
    np.testing.assert_array_equal(method(acc, mag), method(acc, mag, frame="ENU"))
    with pytest.raises(ValueError, match=r"^frame must be one of"):
        method(acc, mag, frame="XYZ")


@pytest.mark.parametrize("method", METHODS, ids=lambda f: f.__name__)
@pytest.mark.parametrize(
    ("acc", "mag", "name"),
    [
        (np.zeros((4, 2)), np.zeros((4, 3)), "acc"),
        (np.zeros(4), np.zeros(3), "acc"),
        (np.zeros((4, 3)), np.zeros((4, 4)), "mag"),
        (np.zeros(3), 1.0, "mag"),
    ],
)
def test_malformed_shapes_raise_value_error_naming_the_argument(method, acc, mag, name):
    with pytest.raises(ValueError, match=rf"^{name} must have shape \(\.\.\., 3\)"):
        method(acc, mag)


@pytest.mark.parametrize("method", METHODS, ids=lambda f: f.__name__)
def test_shapes_that_do_not_broadcast_and_bad_dtypes_raise(method):
    with pytest.raises(ValueError, match=r"^acc and mag must have broadcastable shapes"):
        method(np.ones((3, 3)), np.ones((4, 3)))
    with pytest.raises(TypeError, match=r"^acc "):
        method("up", np.ones(3))
    with pytest.raises(TypeError, match=r"^mag "):
        method(np.ones(3), np.ones(3, dtype=complex))


def test_tilt_malformed_shapes_raise():
    with pytest.raises(ValueError, match=r"^acc must have shape \(\.\.\., 3\)"):
        tilt(np.zeros(2))
    with pytest.raises(ValueError, match=r"^frame must be one of"):
        tilt(np.ones(3), frame="down")

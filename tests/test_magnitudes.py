"""Issue 17: the scale-invariant functions hold their promises for every finite non-zero input.

Each function gets a Hypothesis property over magnitudes from 1e-300 to 1e300 (the truth is
scipy's ``Rotation`` at unit scale, or a closed form), and fixed cases for subnormal inputs
(5e-324), mixed magnitudes (1e300 beside 1e-300) and the undefined results (NaN, as documented).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from helpers import assert_same_rotation, from_scipy, simulate_acc_mag, to_scipy
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from strategies import magnitudes, quaternion_arrays

import rotorfusion as rf
from rotorfusion import quaternion as quat
from rotorfusion.vectors import dcm, fqa, saam, tilt

PROPERTY = settings(max_examples=40, deadline=None)
SUB = 5e-324  # the smallest subnormal
N = 6


def _flush_tiny(q: np.ndarray) -> np.ndarray:
    """Components below 1e-6 set to zero (renormalised): ``s * q`` then stays normal for all s."""
    q = np.where(np.abs(q) < 1e-6, 0.0, q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


#: Unit quaternions (N, 4), both signs of w, with components 0 or >= 1e-6 in magnitude.
UNIT = quaternion_arrays((N,)).map(_flush_tiny)


# ---------------------------------------------------------------- quaternion.py


@PROPERTY
@given(q=UNIT, s=magnitudes())
def test_normalize_is_scale_invariant_at_every_magnitude(q, s):
    np.testing.assert_allclose(quat.normalize(s * q), q, rtol=0, atol=4e-16)
    np.testing.assert_allclose(quat.normalize(-s * q), -q, rtol=0, atol=4e-16)


def test_normalize_subnormal_and_mixed_magnitudes():
    q = np.array([
        [SUB, 0.0, 0.0, 0.0],
        [0.0, -SUB, 0.0, 3 * SUB],  # (0, -1, 0, 3) with 1 ulp of rounding in each
        [1.0, SUB, 0.0, 0.0],  # unit already: the subnormal component is kept
        [1e300, 1e-300, 0.0, 0.0],
        [1e-300, 0.0, -1e300, SUB],
        [1e308, 1e308, -1e308, 1e308],
    ])
    expected = np.array([
        [1.0, 0.0, 0.0, 0.0],
        [0.0, -1.0, 0.0, 3.0] / np.sqrt(10.0),
        [1.0, SUB, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, 0.0],
        [0.5, 0.5, -0.5, 0.5],
    ])
    out = quat.normalize(q)
    np.testing.assert_allclose(out, expected, rtol=0, atol=2e-16)
    assert out[2, 1] == SUB


def test_normalize_zero_and_non_finite_stay_nan():
    q = np.array([[0.0, 0.0, 0.0, 0.0], [np.inf, 1.0, 0.0, 0.0], [np.nan, 1e-300, 0.0, 0.0],
                  [1.79e308, -np.inf, 0.0, 0.0]])
    assert np.isnan(quat.normalize(q)).all()
    assert np.isnan(quat.matrix_from_quaternion(q)).all()
    assert np.isnan(quat.euler_from_quaternion(q)).all()
    assert np.isnan(quat.rotation_vector_from_quaternion(q)).all()


def test_matrix_from_quaternion_issue_example():
    expected = np.array([[-2.0, -14, 5], [-10, 5, 10], [-11, -2, -10]]) / 15
    for s in (1e-300, 1e-200, 1e-160, 1.0, 1e154, 1e200, 1e300):
        np.testing.assert_allclose(quat.matrix_from_quaternion(np.array([2.0, -3, 4, 1]) * s),
                                   expected, rtol=0, atol=4e-16)


@PROPERTY
@given(q=UNIT, s=magnitudes())
def test_matrix_from_quaternion_matches_scipy_at_every_magnitude(q, s):
    expected = to_scipy(q).as_matrix()
    out = quat.matrix_from_quaternion(s * q)
    np.testing.assert_allclose(out, expected, rtol=0, atol=2e-15)
    np.testing.assert_allclose(out @ np.swapaxes(out, -1, -2), np.broadcast_to(np.eye(3), out.shape),
                               rtol=0, atol=3e-15)  # orthogonal, as documented


def test_matrix_from_quaternion_subnormal_quaternion():
    np.testing.assert_array_equal(quat.matrix_from_quaternion([0.0, SUB, 0.0, 0.0]),
                                  np.diag([1.0, -1.0, -1.0]))  # half turn about x


def test_quaternion_from_matrix_keeps_tiny_rotations():
    # a rotation by 2e-300 rad about x: the rotation matrix's off-diagonal terms are ±2e-300
    R = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -2e-300], [0.0, 2e-300, 1.0]])
    np.testing.assert_array_equal(quat.quaternion_from_matrix(R), [1.0, 1e-300, 0.0, 0.0])
    np.testing.assert_array_equal(quat.rotation_vector_from_quaternion(quat.quaternion_from_matrix(R)),
                                  [2e-300, 0.0, 0.0])


@PROPERTY
@given(q=UNIT, s=magnitudes())
def test_rotation_vector_and_axis_angle_match_scipy_at_every_magnitude(q, s):
    expected = to_scipy(q).as_rotvec()  # scipy at unit scale (it gives 0 at 1e200)
    out = quat.rotation_vector_from_quaternion(s * q)
    turn = np.abs(q[:, 0]) < 1e-9  # a half turn: r and -r are the same rotation
    np.testing.assert_allclose(out[~turn], expected[~turn], rtol=0, atol=4e-15)
    np.testing.assert_allclose(np.abs(out[turn]), np.abs(expected[turn]), rtol=0, atol=4e-15)
    axis, angle = quat.axis_angle_from_quaternion(s * q)
    np.testing.assert_allclose(angle, np.linalg.norm(expected, axis=-1), rtol=0, atol=4e-15)
    np.testing.assert_allclose(np.linalg.norm(axis, axis=-1), 1.0, rtol=0, atol=4e-16)


@PROPERTY
@given(exponent=st.floats(-307.0, -8.0), axis=st.sampled_from([0, 1, 2]),
       s=magnitudes(-150.0, 150.0))
def test_rotation_vector_of_tiny_rotations_matches_scipy(exponent, axis, s):
    theta = 10.0 ** exponent
    assume(s * theta > 1e-300)  # the scaled input itself stays a normal number
    q = np.zeros(4)
    q[0], q[1 + axis] = 1.0, 0.5 * theta  # cos(θ/2) rounds to 1 below 1e-8 rad
    expected = Rotation.from_quat(q, scalar_first=True).as_rotvec()
    assert expected[axis] > 0.0  # scipy keeps it
    np.testing.assert_allclose(quat.rotation_vector_from_quaternion(q), expected, rtol=1e-15, atol=0)
    np.testing.assert_allclose(quat.rotation_vector_from_quaternion(s * q), expected,
                               rtol=4e-16, atol=0)
    np.testing.assert_allclose(quat.angle_between(q, [1.0, 0, 0, 0]), theta, rtol=4e-16, atol=0)


def test_rotation_vector_of_subnormal_rotations():
    np.testing.assert_array_equal(quat.rotation_vector_from_quaternion([1.0, SUB, 0.0, 0.0]),
                                  [2 * SUB, 0.0, 0.0])
    np.testing.assert_array_equal(quat.rotation_vector_from_quaternion([-1.0, 0.0, 0.0, SUB]),
                                  [0.0, 0.0, -2 * SUB])  # q ~ -q: the w >= 0 rotor
    axis, angle = quat.axis_angle_from_quaternion([1.0, 0.0, SUB, 0.0])
    np.testing.assert_array_equal(axis, [0.0, 1.0, 0.0])
    assert angle == 2 * SUB
    # the identity itself keeps the documented default axis
    axis, angle = quat.axis_angle_from_quaternion([1e-300, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(axis, quat.DEFAULT_AXIS)
    assert angle == 0.0


@PROPERTY
@given(p=UNIT, q=UNIT, s=magnitudes(), t=magnitudes())
def test_angle_between_matches_scipy_at_every_magnitude(p, q, s, t):
    expected = (to_scipy(p) * to_scipy(q).inv()).magnitude()
    np.testing.assert_allclose(quat.angle_between(s * p, t * q), expected, rtol=0, atol=1e-14)


@PROPERTY
@given(q=UNIT, s=magnitudes())
def test_euler_from_quaternion_matches_scipy_at_every_magnitude(q, s):
    euler = quat.euler_from_quaternion(s * q)
    assert np.all(np.abs(euler) <= np.pi)
    assert_same_rotation(quat.quaternion_from_euler(euler), q, 2e-15)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's gimbal-lock warning
        expected = to_scipy(q).as_euler("ZYX")[:, ::-1]
    far = np.abs(expected[:, 1]) < np.radians(89.0)  # roll and yaw alone are defined there
    diff = np.abs(euler[far] - expected[far])
    np.testing.assert_allclose(np.minimum(diff, 2 * np.pi - diff), 0.0, rtol=0, atol=1e-13)


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_euler_round_trip_at_gimbal_lock_is_exact_to_rounding(pitch):
    rng = np.random.default_rng(17)
    yaw_pitch_roll = np.stack([rng.uniform(-3, 3, 200), np.full(200, pitch),
                               rng.uniform(-3, 3, 200)], -1)
    q = Rotation.from_euler("ZYX", yaw_pitch_roll).as_quat(scalar_first=True)
    euler = quat.euler_from_quaternion(q)
    np.testing.assert_allclose(euler[:, 1], pitch, rtol=0, atol=1e-15)  # was 2e-8 by arcsin
    np.testing.assert_array_equal(euler[:, 0], 0.0)
    # scipy's own round trip stays near 4e-14°; so does this one (it was 1.2e-6°)
    err = np.degrees(quat.angle_between(quat.quaternion_from_euler(euler), q))
    assert err.max() < 1e-13


def test_euler_round_trip_next_to_gimbal_lock():
    # 1e-15 to 1e-5 rad from ±90°: roll and yaw alone are ill-conditioned, their combination
    # and the rotation are not
    rng = np.random.default_rng(18)
    pitch = np.where(rng.random(400) < 0.5, 1.0, -1.0) * (np.pi / 2 - 10 ** rng.uniform(-15, -5, 400))
    yaw_pitch_roll = np.stack([rng.uniform(-3, 3, 400), pitch, rng.uniform(-3, 3, 400)], -1)
    q = Rotation.from_euler("ZYX", yaw_pitch_roll).as_quat(scalar_first=True)
    euler = quat.euler_from_quaternion(q)
    # within the 1e-12 rad band roll is set to 0, which moves the rotation by <= 1e-12 |roll|
    assert quat.angle_between(quat.quaternion_from_euler(euler), q).max() < 4e-12


@PROPERTY
@given(axis=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
    lambda a: np.linalg.norm(a) > 0.1), angle=st.floats(-7.0, 7.0), s=magnitudes())
def test_quaternion_from_axis_angle_matches_scipy_at_every_magnitude(axis, angle, s):
    axis = np.asarray(axis)
    expected = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_quat(scalar_first=True)
    out = quat.quaternion_from_axis_angle(s * axis, angle)
    assert_same_rotation(out, expected, 1e-15)
    np.testing.assert_allclose(out[0], np.cos(angle / 2), rtol=0, atol=0)  # eq. (1): sign kept


def test_quaternion_from_axis_angle_subnormal_and_zero_axis():
    np.testing.assert_allclose(quat.quaternion_from_axis_angle([0.0, 0.0, SUB], 1.0),
                               [np.cos(0.5), 0.0, 0.0, np.sin(0.5)], rtol=0, atol=1e-16)
    np.testing.assert_array_equal(quat.quaternion_from_axis_angle([0.0, 0.0, 0.0], 1.0),
                                  [np.cos(0.5), 0.0, 0.0, 0.0])  # documented: the identity


def test_quaternion_from_rotation_vector_huge_and_tiny_closed_form():
    # one non-zero component: |r| is exact, so cos and sin of the (huge) half angle are known
    r = np.array([[1e300, 0.0, 0.0], [0.0, 0.0, -1.7e308], [1e-300, 0.0, 0.0], [SUB, 0.0, 0.0]])
    half = np.array([5e299, 0.85e308, 5e-301, 0.0])
    n = np.array([[1.0, 0, 0], [0, 0, -1], [1, 0, 0], [1, 0, 0]])
    expected = np.concatenate([np.cos(half)[:, None], n * np.sin(half)[:, None]], axis=1)
    expected[2, 1] = 5e-301  # below 1e-6 rad the series r/2 is the closed form
    np.testing.assert_allclose(quat.quaternion_from_rotation_vector(r), expected, rtol=0, atol=2e-16)
    # |r| beyond the float64 range (2.1e308) and 1e200 magnitudes: a unit rotor about r
    r = np.array([[1.5e308, 1.5e308, 0.0], [0.0, -3e200, 4e200]])
    out = quat.quaternion_from_rotation_vector(r)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, rtol=0, atol=4e-16)
    np.testing.assert_allclose(np.cross(out[:, 1:], r / 1e200), 0.0, rtol=0, atol=1e-7)


# ---------------------------------------------------------------- vectors/


def _readings(q: np.ndarray) -> tuple[Rotation, np.ndarray, np.ndarray]:
    rotations = to_scipy(q)
    acc, mag = simulate_acc_mag(rotations, "NWU")
    return rotations, acc, mag


@PROPERTY
@given(q=UNIT, s=magnitudes(), t=magnitudes())
def test_dcm_matches_scipy_at_every_magnitude(q, s, t):
    rotations, acc, mag = _readings(q)
    assert_same_rotation(dcm(s * acc, t * mag, frame="NWU"), from_scipy(rotations, (N,)), 2e-15)
    # the fast inverse square roots too, to their documented precision
    for method in ("quake", "moroz"):
        out = dcm(s * acc, t * mag, frame="NWU", inv_sqrt=method)
        assert np.degrees(quat.angle_between(out, q)).max() < 0.3


@PROPERTY
@given(q=UNIT, k=st.integers(-900, 900), j=st.integers(-900, 900),
       method=st.sampled_from(["exact", "quake", "moroz"]))
def test_dcm_scaled_by_powers_of_two_gives_the_same_bits(q, k, j, method):
    _, acc, mag = _readings(q)
    a, m = np.ldexp(acc, k), np.ldexp(mag, j)
    assume(np.all((np.abs(a) >= 2.3e-308) | (acc == 0)) and np.all((np.abs(m) >= 2.3e-308) | (mag == 0)))
    np.testing.assert_array_equal(dcm(a, m, inv_sqrt=method), dcm(acc, mag, inv_sqrt=method))


@PROPERTY
@given(q=UNIT, s=magnitudes(), t=magnitudes())
def test_fqa_and_saam_are_scale_invariant_at_every_magnitude(q, s, t):
    rotations, acc, mag = _readings(q)
    truth = from_scipy(rotations, (N,))
    pitch = quat.euler_from_quaternion(q)[:, 1]
    ok = np.abs(pitch) < np.radians(80.0)  # FQA's roll is 0/0 at ±90°
    # FQA's half-angle formulas sqrt((1 − cos θ)/2) lose half the digits near θ = 0, at any scale
    assert_same_rotation(fqa(s * acc, t * mag, frame="NWU")[ok], truth[ok], 3e-8)
    ok = np.abs(q[:, 1]) > 0.05  # away from SAAM's singular surface (x = 0, see saam.py)
    assert_same_rotation(saam(s * acc, t * mag, frame="NWU")[ok], truth[ok], 1e-12)


@PROPERTY
@given(q=UNIT, s=magnitudes())
def test_tilt_is_scale_invariant_at_every_magnitude(q, s):
    _, acc, _ = _readings(q)
    np.testing.assert_allclose(tilt(s * acc), tilt(acc), rtol=0, atol=1e-15)


def test_vector_methods_subnormal_and_mixed_magnitudes():
    level = np.array([1.0, 0.0, 0.0, 0.0])
    acc, mag = np.array([0.0, 0.0, SUB]), np.array([2 * SUB, 0.0, -4 * SUB])  # level, x north
    for method in (dcm, fqa):
        assert_same_rotation(method(acc, mag, frame="NWU"), level, 1e-16)
    assert_same_rotation(tilt(acc, frame="NWU"), level, 0.0)
    # SAAM away from its singular surface: integers of subnormals are exact
    np.testing.assert_array_equal(saam([2 * SUB, SUB, 2 * SUB], [4 * SUB, -2 * SUB, 2 * SUB]),
                                  saam([2.0, 1.0, 2.0], [4.0, -2.0, 2.0]))
    # mixed: 1e-300 beside 1e300 in a reading changes nothing
    acc, mag = np.array([1e-300, 0.0, 1e300]), np.array([1e300, 1e-300, -1e300])
    for method in (dcm, fqa):
        assert_same_rotation(method(acc, mag, frame="NWU"), level, 1e-16)
    # acc of 1e300 with mag of 1e-300 (the parallel test multiplies the two)
    np.testing.assert_array_equal(dcm([0.0, 0.0, 1e300], [1e-300, 0.0, -1e-300]),
                                  dcm([0.0, 0.0, 1.0], [1.0, 0.0, -1.0]))


@pytest.mark.parametrize("method", [dcm, fqa, saam], ids=lambda f: f.__name__)
@pytest.mark.parametrize("s", [SUB, 1e-300, 1.0, 1e300])
def test_vector_methods_zero_and_parallel_stay_nan_at_every_magnitude(method, s):
    acc = s * np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 2.0, 2.0]])
    mag = s * np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -3.0], [2.0, 4.0, 4.0]])
    assert np.isnan(method(acc, mag)).all()  # zero acc or mag; mag parallel to acc
    assert np.isnan(tilt(acc[1])).all()


@pytest.mark.parametrize("s", [1e-300, 1e300])
def test_saam_is_right_not_137_degrees_off_at_extreme_magnitudes(s):
    # the issue: a finite quaternion 137° wrong at |v| >= 1e154
    rotations, acc, mag = _readings(np.array([[0.5, 0.5, 0.5, 0.5], [0.1, 0.7, -0.7, 0.1]]))
    out = saam(s * acc, s * mag, frame="NWU")
    assert_same_rotation(out, from_scipy(rotations, (2,)), 1e-14)


# ---------------------------------------------------------------- fastmath.py, stateful.py


@PROPERTY
@given(q=UNIT, s=magnitudes())
def test_rotation_axis_is_scale_invariant_at_every_magnitude(q, s):
    np.testing.assert_allclose(rf.fastmath.rotation_axis(s * q), rf.fastmath.rotation_axis(q),
                               rtol=0, atol=4e-16)


def test_rotation_axis_threshold_is_relative_and_non_finite_is_nan():
    default = np.asarray(rf.fastmath.DEFAULT_AXIS)
    q = np.array([[1e-300, 1e-310, 0.0, 0.0], [1e-300, 0.0, 1e-305, 0.0], [np.nan, 1.0, 0.0, 0.0],
                  [0.0, 0.0, 0.0, 0.0]])
    axis = rf.fastmath.rotation_axis(q)
    np.testing.assert_array_equal(axis[[0, 3]], [default, default])  # |v| <= 1e-9 |q|
    np.testing.assert_allclose(axis[1], [0.0, 1.0, 0.0], rtol=0, atol=0)
    assert np.isnan(axis[2]).all()


@PROPERTY
@given(q=UNIT, r=UNIT, s=magnitudes(), t=magnitudes())
def test_stateful_sign_is_scale_invariant_at_every_magnitude(q, r, s, t):
    dot = np.sum(q * r, axis=-1, keepdims=True)
    assume(np.all(np.abs(dot) > 1e-12))
    np.testing.assert_array_equal(rf.stateful.stateful_sign(s * q, t * r),
                                  np.where(dot < 0, -(s * q), s * q))


@PROPERTY
@given(q=UNIT, scales=st.lists(magnitudes(), min_size=N, max_size=N))
def test_make_stateful_is_scale_invariant_at_every_magnitude(q, scales):
    assume(np.all(np.abs(np.sum(q[1:] * q[:-1], axis=1)) > 1e-12))
    scaled = q * np.asarray(scales)[:, None]
    flipped = np.any(rf.stateful.make_stateful(q) != q, axis=1, keepdims=True)
    np.testing.assert_array_equal(rf.stateful.make_stateful(scaled),
                                  np.where(flipped, -scaled, scaled))

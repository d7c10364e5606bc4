"""rotorfusion.quaternion against scipy's Rotation, closed forms and algebraic laws."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import assert_same_rotation, from_scipy, random_quaternions, to_scipy
from hypothesis import given, settings
from scipy.spatial.transform import Rotation
from strategies import batches

import rotorfusion as rf
from rotorfusion import quaternion as quat

SHAPES = [(), (7,), (3, 5)]
TOL = 1e-12
LAWS = settings(max_examples=60, deadline=None)


def _rng(shape: tuple[int, ...], salt: int = 0) -> np.random.Generator:
    return np.random.default_rng([len(shape), *shape, salt])


def _random_vectors(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.uniform(-10.0, 10.0, size=(*shape, 3))


def _random_euler(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Roll, pitch, yaw (rad) inside the principal ranges, away from gimbal lock."""
    roll = rng.uniform(-np.pi, np.pi, shape)
    pitch = rng.uniform(-0.49 * np.pi, 0.49 * np.pi, shape)
    yaw = rng.uniform(-np.pi, np.pi, shape)
    return np.stack([roll, pitch, yaw], axis=-1)


# ---------------------------------------------------------------- products and conjugates


@pytest.mark.parametrize("shape", SHAPES)
def test_multiply_matches_scipy_composition(shape):
    rng = _rng(shape)
    p = random_quaternions(rng, shape)
    q = random_quaternions(rng, shape)
    expected = from_scipy(to_scipy(p) * to_scipy(q), shape)  # scipy: q first, then p
    out = quat.multiply(p, q)
    assert out.shape == (*shape, 4)
    assert_same_rotation(out, expected, TOL)


def test_multiply_unit_basis_closed_form():
    one, i, j, k = np.eye(4)
    table = [
        (i, j, k), (j, k, i), (k, i, j),
        (j, i, -k), (k, j, -i), (i, k, -j),
        (i, i, -one), (j, j, -one), (k, k, -one), (one, k, k),
    ]
    for a, b, expected in table:
        np.testing.assert_array_equal(quat.multiply(a, b), expected)


def test_multiply_broadcasts_leading_axes():
    rng = np.random.default_rng(1)
    p = random_quaternions(rng, (3, 1))
    q = random_quaternions(rng, (5,))
    out = quat.multiply(p, q)
    assert out.shape == (3, 5, 4)
    for a in range(3):
        for b in range(5):
            np.testing.assert_allclose(out[a, b], quat.multiply(p[a, 0], q[b]), atol=0, rtol=0)
    expected = from_scipy(to_scipy(np.repeat(p, 5, axis=1)) * to_scipy(np.tile(q, (3, 1, 1))),
                          (3, 5))
    assert_same_rotation(out, expected, TOL)


def test_multiply_is_not_scaled_by_sign():
    rng = np.random.default_rng(2)
    p, q = random_quaternions(rng, (2, 10))
    np.testing.assert_allclose(quat.multiply(-p, q), -quat.multiply(p, q), rtol=0, atol=TOL)


@pytest.mark.parametrize("shape", SHAPES)
def test_conjugate_matches_scipy_inverse(shape):
    q = random_quaternions(_rng(shape), shape)
    original = q.copy()
    out = quat.conjugate(q)
    np.testing.assert_array_equal(q, original)  # the input is not modified
    np.testing.assert_array_equal(out[..., 0], q[..., 0])
    np.testing.assert_array_equal(out[..., 1:], -q[..., 1:])
    assert_same_rotation(out, from_scipy(to_scipy(q).inv(), shape), TOL)


# ---------------------------------------------------------------- normalize


@pytest.mark.parametrize("shape", SHAPES)
def test_normalize_gives_unit_quaternion_in_same_direction(shape):
    rng = _rng(shape)
    q = random_quaternions(rng, shape)
    scale = rng.uniform(1e-3, 1e3, size=(*shape, 1))
    out = quat.normalize(scale * q)
    np.testing.assert_allclose(out, q, rtol=0, atol=TOL)  # the sign is kept as well
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, rtol=0, atol=TOL)


def test_normalize_zero_and_non_finite_give_nan():
    q = np.array([
        [0.0, 0.0, 0.0, 0.0],
        [np.inf, 0.0, 0.0, 0.0],
        [np.nan, 1.0, 0.0, 0.0],
        [0.0, 3.0, 0.0, 4.0],
    ])
    out = quat.normalize(q)
    assert np.isnan(out[:3]).all()
    np.testing.assert_allclose(out[3], [0.0, 0.6, 0.0, 0.8], rtol=0, atol=TOL)
    assert np.isnan(quat.normalize(np.zeros(4))).all()


# ---------------------------------------------------------------- rotate and matrices


@pytest.mark.parametrize("shape", SHAPES)
def test_rotate_matches_scipy_apply(shape):
    rng = _rng(shape)
    q = random_quaternions(rng, shape)
    v = _random_vectors(rng, shape)
    expected = to_scipy(q).apply(v.reshape(-1, 3)).reshape(v.shape)
    out = quat.rotate(q, v)
    assert out.shape == (*shape, 3)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12 * 10)
    np.testing.assert_allclose(quat.rotate(-q, v), out, rtol=0, atol=1e-12 * 10)


def test_rotate_broadcasts_one_rotation_over_many_vectors():
    rng = np.random.default_rng(3)
    q = random_quaternions(rng, ())
    v = _random_vectors(rng, (4, 6))
    out = quat.rotate(q, v)
    assert out.shape == (4, 6, 3)
    np.testing.assert_allclose(out, to_scipy(q).apply(v.reshape(-1, 3)).reshape(4, 6, 3),
                               rtol=0, atol=1e-11)


def test_rotate_by_conjugate_inverts():
    rng = np.random.default_rng(4)
    q = random_quaternions(rng, (20,))
    v = _random_vectors(rng, (20,))
    np.testing.assert_allclose(quat.rotate(quat.conjugate(q), quat.rotate(q, v)), v,
                               rtol=0, atol=1e-11)


def test_rotate_quarter_turn_about_z_closed_form():
    q = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]  # +90° about z, right-handed
    np.testing.assert_allclose(quat.rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=TOL)
    np.testing.assert_allclose(quat.rotate(q, [0.0, 1.0, 0.0]), [-1.0, 0.0, 0.0], atol=TOL)


@pytest.mark.parametrize("shape", SHAPES)
def test_matrix_from_quaternion_matches_scipy(shape):
    rng = _rng(shape)
    q = random_quaternions(rng, shape)
    out = quat.matrix_from_quaternion(q)
    assert out.shape == (*shape, 3, 3)
    expected = to_scipy(q).as_matrix().reshape((*shape, 3, 3))
    np.testing.assert_allclose(out, expected, rtol=0, atol=TOL)
    v = _random_vectors(rng, shape)
    np.testing.assert_allclose(np.einsum("...ij,...j->...i", out, v), quat.rotate(q, v),
                               rtol=0, atol=1e-11)


def test_matrix_from_quaternion_normalizes_its_input():
    q = random_quaternions(np.random.default_rng(5), (8,))
    np.testing.assert_allclose(quat.matrix_from_quaternion(3.5 * q),
                               quat.matrix_from_quaternion(q), rtol=0, atol=TOL)


@pytest.mark.parametrize("shape", SHAPES)
def test_quaternion_from_matrix_matches_scipy(shape):
    q = random_quaternions(_rng(shape), shape)
    matrix = to_scipy(q).as_matrix().reshape((*shape, 3, 3))
    out = quat.quaternion_from_matrix(matrix)
    assert out.shape == (*shape, 4)
    assert np.all(out[..., 0] >= 0.0)
    assert_same_rotation(out, q, TOL)


def test_quaternion_from_matrix_every_branch():
    # Identity and half turns about each axis select each of Shepperd's four cases; the
    # near-half-turns about oblique axes exercise them away from exact zeros.
    rng = np.random.default_rng(6)
    axes = np.vstack([np.eye(3), rng.normal(size=(30, 3))])
    angles = np.concatenate([np.full(3, np.pi), rng.uniform(np.pi - 0.3, np.pi, 30)])
    rotations = Rotation.from_rotvec(axes / np.linalg.norm(axes, axis=1, keepdims=True)
                                     * angles[:, None])
    rotations = Rotation.concatenate([Rotation.identity(1), rotations])
    out = quat.quaternion_from_matrix(rotations.as_matrix())
    assert_same_rotation(out, rotations.as_quat(scalar_first=True), TOL)


# ---------------------------------------------------------------- axis-angle, rotation vector


@pytest.mark.parametrize("shape", SHAPES)
def test_quaternion_from_axis_angle_matches_scipy_and_closed_form(shape):
    rng = _rng(shape)
    axis = rng.normal(size=(*shape, 3)) * rng.uniform(0.1, 10.0, size=(*shape, 1))
    angle = rng.uniform(-2 * np.pi, 2 * np.pi, size=shape)
    out = quat.quaternion_from_axis_angle(axis, angle)
    assert out.shape == (*shape, 4)
    n = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    closed = np.concatenate([np.cos(angle / 2)[..., None], n * np.sin(angle / 2)[..., None]], -1)
    np.testing.assert_allclose(out, closed, rtol=0, atol=TOL)  # exact sign, eq. (1)
    expected = from_scipy(Rotation.from_rotvec((n * angle[..., None]).reshape(-1, 3)), shape)
    assert_same_rotation(out, expected, TOL)


def test_quaternion_from_axis_angle_full_turn_is_minus_identity_and_zero_axis_identity():
    np.testing.assert_allclose(quat.quaternion_from_axis_angle([1.0, 2.0, 3.0], 2 * np.pi),
                               [-1.0, 0.0, 0.0, 0.0], atol=TOL)
    np.testing.assert_array_equal(quat.quaternion_from_axis_angle([0.0, 0.0, 0.0], 1.0),
                                  [np.cos(0.5), 0.0, 0.0, 0.0])


@pytest.mark.parametrize("shape", SHAPES)
def test_axis_angle_from_quaternion_matches_scipy_rotvec(shape):
    q = random_quaternions(_rng(shape), shape)
    axis, angle = quat.axis_angle_from_quaternion(q)
    assert axis.shape == (*shape, 3)
    assert angle.shape == shape
    rotvec = to_scipy(q).as_rotvec().reshape((*shape, 3))
    np.testing.assert_allclose(angle, np.linalg.norm(rotvec, axis=-1), rtol=0, atol=TOL)
    np.testing.assert_allclose(axis * angle[..., None], rotvec, rtol=0, atol=TOL)
    axis_neg, angle_neg = quat.axis_angle_from_quaternion(-q)  # same attitude, same answer
    np.testing.assert_allclose(axis_neg, axis, rtol=0, atol=TOL)
    np.testing.assert_allclose(angle_neg, angle, rtol=0, atol=TOL)


def test_axis_angle_from_quaternion_identity_gives_default_axis():
    axis, angle = quat.axis_angle_from_quaternion([[1.0, 0, 0, 0], [-2.0, 0, 0, 0]])
    np.testing.assert_array_equal(axis, [quat.DEFAULT_AXIS, quat.DEFAULT_AXIS])
    np.testing.assert_array_equal(angle, [0.0, 0.0])


@pytest.mark.parametrize("shape", SHAPES)
def test_rotation_vector_round_trip_and_scipy(shape):
    rng = _rng(shape)
    rotvec = rng.normal(size=(*shape, 3))
    rotvec *= (rng.uniform(0.0, np.pi, size=shape) / np.linalg.norm(rotvec, axis=-1))[..., None]
    q = quat.quaternion_from_rotation_vector(rotvec)
    expected = from_scipy(Rotation.from_rotvec(rotvec.reshape(-1, 3)), shape)
    assert_same_rotation(q, expected, TOL)
    np.testing.assert_allclose(quat.rotation_vector_from_quaternion(q), rotvec,
                               rtol=0, atol=1e-11)


def test_rotation_vector_is_accurate_near_identity():
    rotvec = np.array([[1e-9, -2e-9, 3e-9], [1e-5, 0.0, 0.0], [0.0, 0.0, 0.0]])
    q = quat.quaternion_from_rotation_vector(rotvec)
    expected = Rotation.from_rotvec(rotvec).as_quat(scalar_first=True)
    np.testing.assert_allclose(q, expected, rtol=1e-14, atol=1e-20)
    np.testing.assert_allclose(quat.rotation_vector_from_quaternion(q), rotvec,
                               rtol=1e-9, atol=1e-20)


@pytest.mark.parametrize("shape", SHAPES)
def test_angle_between_matches_scipy_and_ignores_sign(shape):
    rng = _rng(shape)
    p = random_quaternions(rng, shape)
    q = random_quaternions(rng, shape)
    expected = (to_scipy(p) * to_scipy(q).inv()).magnitude().reshape(shape)
    out = quat.angle_between(p, q)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-11)
    np.testing.assert_allclose(quat.angle_between(-p, q), out, rtol=0, atol=1e-11)
    np.testing.assert_allclose(quat.angle_between(p, p), 0.0, rtol=0, atol=1e-7)


# ---------------------------------------------------------------- Euler angles


@pytest.mark.parametrize("shape", SHAPES)
def test_euler_from_quaternion_matches_scipy_zyx(shape):
    q = random_quaternions(_rng(shape), shape)
    out = quat.euler_from_quaternion(q)
    assert out.shape == (*shape, 3)
    yaw_pitch_roll = to_scipy(q).as_euler("ZYX").reshape((*shape, 3))
    np.testing.assert_allclose(out, yaw_pitch_roll[..., ::-1], rtol=0, atol=1e-10)


@pytest.mark.parametrize("shape", SHAPES)
def test_quaternion_from_euler_matches_scipy_zyx(shape):
    euler = _random_euler(_rng(shape), shape)
    out = quat.quaternion_from_euler(euler)
    assert out.shape == (*shape, 4)
    expected = from_scipy(Rotation.from_euler("ZYX", euler[..., ::-1].reshape(-1, 3)), shape)
    assert_same_rotation(out, expected, TOL)


def test_quaternion_from_euler_is_yaw_pitch_roll_product():
    roll, pitch, yaw = 0.3, -0.7, 2.1
    qx = quat.quaternion_from_axis_angle([1.0, 0, 0], roll)
    qy = quat.quaternion_from_axis_angle([0, 1.0, 0], pitch)
    qz = quat.quaternion_from_axis_angle([0, 0, 1.0], yaw)
    expected = quat.multiply(qz, quat.multiply(qy, qx))
    np.testing.assert_allclose(quat.quaternion_from_euler([roll, pitch, yaw]), expected,
                               rtol=0, atol=TOL)


@pytest.mark.parametrize("shape", SHAPES)
def test_euler_round_trips(shape):
    rng = _rng(shape)
    euler = _random_euler(rng, shape)
    np.testing.assert_allclose(quat.euler_from_quaternion(quat.quaternion_from_euler(euler)),
                               euler, rtol=0, atol=1e-10)
    q = random_quaternions(rng, shape)
    assert_same_rotation(quat.quaternion_from_euler(quat.euler_from_quaternion(q)), q, 1e-10)


def test_euler_degrees_flag():
    rng = np.random.default_rng(7)
    q = random_quaternions(rng, (9,))
    np.testing.assert_allclose(quat.euler_from_quaternion(q, degrees=True),
                               np.degrees(quat.euler_from_quaternion(q)), rtol=1e-15, atol=0)
    euler_deg = np.degrees(_random_euler(rng, (9,)))
    np.testing.assert_allclose(quat.quaternion_from_euler(euler_deg, degrees=True),
                               quat.quaternion_from_euler(np.radians(euler_deg)),
                               rtol=0, atol=TOL)
    expected = Rotation.from_euler("ZYX", euler_deg[:, ::-1], degrees=True)
    assert_same_rotation(quat.quaternion_from_euler(euler_deg, degrees=True),
                         expected.as_quat(scalar_first=True), TOL)


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_euler_at_gimbal_lock_keeps_the_rotation(pitch):
    yaw = np.linspace(-3.0, 3.0, 7)
    roll = np.linspace(2.5, -2.0, 7)
    q = Rotation.from_euler("ZYX", np.stack([yaw, np.full(7, pitch), roll], -1))
    q = q.as_quat(scalar_first=True)
    euler = quat.euler_from_quaternion(q)
    np.testing.assert_allclose(euler[:, 1], pitch, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(euler[:, 0], 0.0)  # documented: roll set to 0
    assert np.all(np.abs(euler[:, 2]) <= np.pi)
    np.testing.assert_allclose(quat.angle_between(quat.quaternion_from_euler(euler), q), 0.0,
                               rtol=0, atol=1e-7)


def test_identity_shapes():
    np.testing.assert_array_equal(quat.identity(), [1.0, 0.0, 0.0, 0.0])
    ident = quat.identity((3, 2))
    assert ident.shape == (3, 2, 4)
    np.testing.assert_array_equal(ident[..., 0], 1.0)
    np.testing.assert_array_equal(ident[..., 1:], 0.0)


def test_public_names_are_exported():
    for name in quat.__all__:
        assert callable(getattr(quat, name)), name
    assert rf.quaternion is quat


# ---------------------------------------------------------------- bad input


Q = [1.0, 0.0, 0.0, 0.0]
V = [1.0, 2.0, 3.0]


@pytest.mark.parametrize(
    ("func", "args", "name"),
    [
        (quat.multiply, (np.zeros(3), Q), "p"),
        (quat.multiply, (Q, np.zeros((2, 3))), "q"),
        (quat.conjugate, (np.zeros((4, 3)),), "q"),
        (quat.normalize, (1.0,), "q"),
        (quat.rotate, (np.zeros(3), V), "q"),
        (quat.rotate, (Q, np.zeros(4)), "v"),
        (quat.matrix_from_quaternion, (np.zeros(5),), "q"),
        (quat.quaternion_from_matrix, (np.eye(4),), "matrix"),
        (quat.quaternion_from_matrix, (np.zeros(9),), "matrix"),
        (quat.quaternion_from_axis_angle, (np.zeros(2), 1.0), "axis"),
        (quat.axis_angle_from_quaternion, (np.zeros(3),), "q"),
        (quat.quaternion_from_rotation_vector, (np.zeros(4),), "rotvec"),
        (quat.rotation_vector_from_quaternion, (np.zeros(2),), "q"),
        (quat.angle_between, (Q, np.zeros(3)), "q"),
        (quat.euler_from_quaternion, (np.zeros(3),), "q"),
        (quat.quaternion_from_euler, (np.zeros(4),), "euler"),
        (quat.multiply, ([[1.0, 0, 0, 0], [1.0, 0]], Q), "p"),  # ragged
    ],
)
def test_bad_shapes_raise_value_error_naming_argument(func, args, name):
    with pytest.raises(ValueError, match=rf"^{name} "):
        func(*args)


@pytest.mark.parametrize(
    ("func", "args", "name"),
    [
        (quat.multiply, ("1000", Q), "p"),
        (quat.normalize, (np.ones(4, dtype=bool),), "q"),
        (quat.conjugate, (np.ones(4, dtype=complex),), "q"),
        (quat.rotate, (Q, np.array(["a", "b", "c"])), "v"),
        (quat.quaternion_from_axis_angle, (V, "pi"), "angle"),
        (quat.quaternion_from_euler, (np.array([None, None, None]),), "euler"),
    ],
)
def test_bad_dtypes_raise_type_error_naming_argument(func, args, name):
    with pytest.raises(TypeError, match=rf"^{name} "):
        func(*args)


def test_shapes_that_do_not_broadcast_raise_value_error():
    with pytest.raises(ValueError, match="broadcast"):
        quat.multiply(np.tile(Q, (3, 1)), np.tile(Q, (4, 1)))


# ---------------------------------------------------------------- algebraic laws (Hypothesis)


@LAWS
@given(batches("unit", "unit", "unit"))
def test_law_multiply_is_associative(pqr):
    p, q, r = pqr
    np.testing.assert_allclose(quat.multiply(quat.multiply(p, q), r),
                               quat.multiply(p, quat.multiply(q, r)), rtol=0, atol=1e-15 * 8)


@LAWS
@given(batches("raw"))
def test_law_product_with_conjugate_is_squared_norm(q):
    (q,) = q
    expected = np.zeros_like(q)
    expected[..., 0] = np.sum(q * q, axis=-1)
    np.testing.assert_allclose(quat.multiply(q, quat.conjugate(q)), expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(quat.multiply(quat.conjugate(q), q), expected, rtol=0, atol=1e-15)


@LAWS
@given(batches("unit"))
def test_law_unit_quaternion_times_conjugate_is_identity(q):
    (q,) = q
    out = quat.multiply(q, quat.conjugate(q))
    np.testing.assert_allclose(out, quat.identity(q.shape[:-1]), rtol=0, atol=1e-15 * 4)


@LAWS
@given(batches("raw", "raw"))
def test_law_norm_is_multiplicative(pq):
    p, q = pq
    np.testing.assert_allclose(np.linalg.norm(quat.multiply(p, q), axis=-1),
                               np.linalg.norm(p, axis=-1) * np.linalg.norm(q, axis=-1),
                               rtol=1e-14, atol=0)


@LAWS
@given(batches("raw", "raw"))
def test_law_conjugate_reverses_products(pq):
    p, q = pq
    np.testing.assert_allclose(quat.conjugate(quat.multiply(p, q)),
                               quat.multiply(quat.conjugate(q), quat.conjugate(p)),
                               rtol=0, atol=1e-15)


@LAWS
@given(batches("unit", "vector", "vector"))
def test_law_rotate_preserves_norms_dot_and_cross_products(quv):
    q, u, v = quv
    ru, rv = quat.rotate(q, u), quat.rotate(q, v)
    np.testing.assert_allclose(np.linalg.norm(rv, axis=-1), np.linalg.norm(v, axis=-1),
                               rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(np.sum(ru * rv, axis=-1), np.sum(u * v, axis=-1),
                               rtol=0, atol=1e-12)
    # a rotation, not a reflection: cross products rotate along
    np.testing.assert_allclose(quat.rotate(q, np.cross(u, v)), np.cross(ru, rv),
                               rtol=0, atol=1e-11)


@LAWS
@given(batches("unit", "unit", "vector"))
def test_law_rotate_by_product_is_composition(pqv):
    p, q, v = pqv
    np.testing.assert_allclose(quat.rotate(quat.multiply(p, q), v),
                               quat.rotate(p, quat.rotate(q, v)), rtol=0, atol=1e-13)


@LAWS
@given(batches("unit"))
def test_law_matrix_round_trip(q):
    (q,) = q
    back = quat.quaternion_from_matrix(quat.matrix_from_quaternion(q))
    assert_same_rotation(back, q, 1e-15 * 4)

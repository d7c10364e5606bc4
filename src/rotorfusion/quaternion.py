"""Quaternion algebra: pure functions that broadcast over leading axes.

Conventions (see :mod:`rotorfusion.conventions`): quaternions are scalar-first ``(w, x, y, z)``,
multiplied with the Hamilton product; an orientation ``q`` maps sensor-frame vectors to the earth
frame, ``v_earth = q ⊗ v_sensor ⊗ q*``. All functions accept arrays of shape ``(..., 4)`` (and
``(..., 3)`` for vectors) and broadcast the leading axes like numpy does.

The component formulas of the product and of the rotation are written once, in scalar form, in
:mod:`rotorfusion._scalar`; these functions apply them to whole arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _scalar, _scaling
from ._jit import rebuild
from ._validation import FloatArray, as_float_array, check_quaternions, check_vectors

__all__ = [
    "angle_between",
    "axis_angle_from_quaternion",
    "conjugate",
    "euler_from_quaternion",
    "identity",
    "matrix_from_quaternion",
    "multiply",
    "normalize",
    "quaternion_from_axis_angle",
    "quaternion_from_euler",
    "quaternion_from_matrix",
    "quaternion_from_rotation_vector",
    "rotate",
    "rotation_vector_from_quaternion",
]

# The scalar formulas, uncompiled, so that they run on whole arrays.
_qmul = rebuild(_scalar.qmul)
_qrotate = rebuild(_scalar.qrotate)

#: Axis returned for a rotation by (numerically) zero angle, where the axis is undefined.
DEFAULT_AXIS = (0.0, 0.0, 1.0)
#: Distance of pitch from ±90° (rad) below which :func:`euler_from_quaternion` treats it as gimbal
#: lock: the rounding of an exactly locked quaternion moves pitch by ~1e-16 rad; inside the band the
#: canonical roll = 0 moves the rotation by at most this times |roll| (≤ 3e-12 rad).
_GIMBAL_EPS = 1e-12


def _components(q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    return q[..., 0], q[..., 1], q[..., 2], q[..., 3]


def identity(shape: tuple[int, ...] = ()) -> FloatArray:
    """The identity rotation ``(1, 0, 0, 0)``, repeated to ``shape + (4,)``."""
    q = np.zeros((*shape, 4))
    q[..., 0] = 1.0
    return q


def multiply(p: Any, q: Any) -> FloatArray:
    """Hamilton product ``p ⊗ q``.

    Parameters
    ----------
    p, q : array_like, shape (..., 4)
        Scalar-first quaternions; leading axes broadcast.

    Returns
    -------
    ndarray, shape (..., 4)
        The product. For orientations, ``multiply(q_a, q_b)`` applies ``q_b`` first, then ``q_a``.

    Examples
    --------
    >>> multiply([0, 1, 0, 0], [0, 0, 1, 0])   # i * j = k
    array([0., 0., 0., 1.])
    """
    p = check_quaternions(p, "p")
    q = check_quaternions(q, "q")
    return np.stack(_qmul(*_components(p), *_components(q)), axis=-1)


def conjugate(q: Any) -> FloatArray:
    """Conjugate ``(w, -x, -y, -z)``; for a unit quaternion this is the inverse rotation."""
    q = check_quaternions(q, "q")
    out = -q
    out[..., 0] = q[..., 0]
    return out


def normalize(q: Any) -> FloatArray:
    """Scale quaternions to unit norm, shape ``(..., 4)``; a zero or non-finite one becomes NaN.

    Every finite non-zero quaternion, from the subnormals to ~1e308 and with components of mixed
    magnitudes, is normalised to rounding: it is divided by a power of two near its largest
    component before the norm squares it (exact, so ordinary inputs give the same bits as
    ``q / np.linalg.norm(q)``).

    Examples
    --------
    >>> normalize([0.0, 3e200, 0.0, 4e200])
    array([0. , 0.6, 0. , 0.8])
    """
    return _scaling.unit(check_quaternions(q, "q"))


def rotate(q: Any, v: Any) -> FloatArray:
    """Rotate vectors: ``q ⊗ (0, v) ⊗ q*``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Unit quaternions (not normalised here). For an orientation this maps a sensor-frame
        vector to the earth frame; ``rotate(conjugate(q), v)`` maps earth to sensor.
    v : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3)
    """
    q = check_quaternions(q, "q")
    v = check_vectors(v, "v")
    return np.stack(_qrotate(*_components(q), v[..., 0], v[..., 1], v[..., 2]), axis=-1)


def matrix_from_quaternion(q: Any) -> FloatArray:
    """Rotation matrices ``R`` with ``R @ v == rotate(q, v)``, shape ``(..., 3, 3)``.

    ``q`` is normalised first (by :func:`normalize`), so any finite non-zero quaternion, of any
    magnitude, gives an orthogonal matrix; a zero or non-finite one gives NaN.

    Examples
    --------
    >>> (15 * matrix_from_quaternion(np.array([2.0, -3, 4, 1]) * 1e200)).round(12)
    array([[ -2., -14.,   5.],
           [-10.,   5.,  10.],
           [-11.,  -2., -10.]])
    """
    w, x, y, z = _components(normalize(q))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quaternion_from_matrix(matrix: Any) -> FloatArray:
    """Unit quaternions from rotation matrices ``(..., 3, 3)``, with ``w >= 0``.

    Uses the largest of ``1 + trace`` and ``1 + 2 R_ii - trace`` (Shepperd's method), so it is
    accurate for every rotation. The matrix is assumed orthogonal (it is not re-orthogonalised).
    """
    R = as_float_array(matrix, "matrix")
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise ValueError(f"matrix must have shape (..., 3, 3), got shape {R.shape}")
    r = [[R[..., i, j] for j in range(3)] for i in range(3)]
    trace = r[0][0] + r[1][1] + r[2][2]
    d = np.stack([1 + trace, 1 + 2 * r[0][0] - trace, 1 + 2 * r[1][1] - trace,
                  1 + 2 * r[2][2] - trace], axis=-1)
    cols = np.stack(
        [
            np.stack([d[..., 0], r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]], -1),
            np.stack([r[2][1] - r[1][2], d[..., 1], r[0][1] + r[1][0], r[0][2] + r[2][0]], -1),
            np.stack([r[0][2] - r[2][0], r[0][1] + r[1][0], d[..., 2], r[1][2] + r[2][1]], -1),
            np.stack([r[1][0] - r[0][1], r[0][2] + r[2][0], r[1][2] + r[2][1], d[..., 3]], -1),
        ],
        axis=-2,
    )
    k = np.argmax(d, axis=-1)
    q = normalize(np.take_along_axis(cols, k[..., None, None], axis=-2)[..., 0, :])
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def quaternion_from_axis_angle(axis: Any, angle: Any) -> FloatArray:
    """Rotation by ``angle`` (rad, right-handed) about ``axis``, shape ``(..., 4)``.

    Parameters
    ----------
    axis : array_like, shape (..., 3)
        Rotation axis, normalised here (any finite magnitude); a zero axis gives the identity.
    angle : array_like, shape (...)
        Angle in radians; any real value (2π is ``-identity``, as eq. (1) of the paper gives).
    """
    axis = check_vectors(axis, "axis")
    angle = as_float_array(angle, "angle")
    n = _scaling.unit(axis)
    n[(axis == 0.0).all(axis=-1)] = 0.0
    half = 0.5 * angle[..., None]
    return np.concatenate([np.cos(half), n * np.sin(half)], axis=-1)


def axis_angle_from_quaternion(q: Any) -> tuple[FloatArray, FloatArray]:
    """Axis ``(..., 3)`` and angle ``(...)`` in ``[0, π]`` of unit quaternions.

    ``q`` and ``-q`` give the same result, and so does ``c q`` for any ``c != 0``. Where the angle
    is zero the axis is undefined and :data:`DEFAULT_AXIS` is returned. Angles down to the
    subnormals keep their value (the norm of the vector part is taken without squaring it to
    zero); a zero or non-finite ``q`` gives NaN.
    """
    q = normalize(q)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    v = q[..., 1:]
    s = _scaling.norm(v)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    axis = np.where(s[..., None] > 0, _scaling.unit(v), np.asarray(DEFAULT_AXIS))
    return axis, angle


def quaternion_from_rotation_vector(rotvec: Any) -> FloatArray:
    """Exponential map: rotation by ``|r|`` rad about ``r/|r|``, shape ``(..., 4)``.

    Any finite ``r``: ``|r|`` is taken without overflow or underflow (also beyond ~1e154 rad,
    and its half even where ``|r|`` itself exceeds the float64 range).
    """
    r = check_vectors(rotvec, "rotvec")
    e = _scaling.exponent(r)
    r_scaled = np.ldexp(r, -e[..., None])  # |r| = 2**e |r_scaled|, exactly
    norm_scaled = np.linalg.norm(r_scaled, axis=-1)
    half = np.ldexp(norm_scaled, e - 1)
    large = half > 0.5e-6
    # r sin(half)/|r|, and near zero its Taylor series r (1/2 − |r|²/48), exact at the identity
    with np.errstate(invalid="ignore", divide="ignore"):
        k_scaled = np.sin(half) / norm_scaled
    small_half = np.where(large, 0.0, half)
    vec = np.where(large[..., None], r_scaled * k_scaled[..., None],
                   r * (0.5 - small_half * small_half / 12.0)[..., None])
    return np.concatenate([np.cos(half)[..., None], vec], axis=-1)


def rotation_vector_from_quaternion(q: Any) -> FloatArray:
    """Logarithmic map: rotation vector ``angle * axis``, shape ``(..., 3)``.

    The angle is in radians, in ``[0, π]``.
    """
    axis, angle = axis_angle_from_quaternion(q)
    return axis * angle[..., None]


def angle_between(p: Any, q: Any) -> FloatArray:
    """Angle in radians, in ``[0, π]``, of the rotation that takes orientation ``q`` to ``p``.

    Insensitive to the sign and the norm of either quaternion (``q``, ``-q`` and ``c q`` are the
    same attitude, any finite ``c != 0``); a zero or non-finite one gives NaN.
    """
    p = normalize(p)
    q = normalize(q)
    w, x, y, z = _qmul(*_components(p), q[..., 0], -q[..., 1], -q[..., 2], -q[..., 3])
    return 2.0 * np.arctan2(_scaling.norm(np.stack([x, y, z], axis=-1)), np.abs(w))


def euler_from_quaternion(q: Any, *, degrees: bool = False) -> FloatArray:
    """Roll, pitch, yaw (intrinsic z-y'-x'', aerospace "ZYX"), shape ``(..., 3)``.

    ``q = qz(yaw) ⊗ qy(pitch) ⊗ qx(roll)``, the same as scipy's
    ``Rotation.from_euler("ZYX", [yaw, pitch, roll])``. Roll and yaw in ``[-π, π]``, pitch in
    ``[-π/2, π/2]``. At pitch ±90° (gimbal lock) roll and yaw are not separable: there roll is
    0 and yaw holds their combination (``yaw − roll`` at +90°, ``yaw + roll`` at −90°); this
    holds within ``_GIMBAL_EPS`` (1e-12 rad) of ±90°.

    All three angles come from half-angle ``arctan2`` forms (Bernardes & Viollet 2022, as in
    scipy), which stay accurate to rounding everywhere, at and next to gimbal lock included;
    ``q`` may have any finite non-zero norm. A zero or non-finite ``q`` gives NaN.
    """
    w, x, y, z = _components(normalize(q))
    # q = qz(yaw) qy(pitch) qx(roll) is, up to the norm, (a, b, c, d) = (w − y, x + z, w + y,
    # z − x) = √2 (cos h cos s, cos h sin s, sin h cos d, sin h sin d) with h = pitch/2 + π/4,
    # s = (yaw + roll)/2 and d = (yaw − roll)/2.
    a, b, c, d = w - y, x + z, w + y, z - x
    ab, cd = np.hypot(a, b), np.hypot(c, d)
    half_sum = np.arctan2(b, a)
    half_diff = np.arctan2(d, c)
    pitch = 2.0 * np.arctan2(cd, ab) - 0.5 * np.pi
    # At gimbal lock one of the two half angles is rounding noise and only yaw ∓ roll is
    # defined: keep it in yaw, with roll = 0.
    up = 0.5 * np.pi - pitch < _GIMBAL_EPS
    down = pitch + 0.5 * np.pi < _GIMBAL_EPS
    roll = np.where(up | down, 0.0, half_sum - half_diff)
    yaw = np.where(up, 2.0 * half_diff, np.where(down, 2.0 * half_sum, half_sum + half_diff))
    roll = _wrap_pi(roll)
    yaw = _wrap_pi(yaw)
    out = np.stack([roll, pitch, yaw], axis=-1)
    return np.degrees(out) if degrees else out


def _wrap_pi(angle: FloatArray) -> FloatArray:
    """Angles in ``(-2π, 2π]`` (sums of two half angles) moved into ``[-π, π]``."""
    return np.where(angle > np.pi, angle - 2.0 * np.pi,
                    np.where(angle < -np.pi, angle + 2.0 * np.pi, angle))


def quaternion_from_euler(euler: Any, *, degrees: bool = False) -> FloatArray:
    """Inverse of :func:`euler_from_quaternion`: ``(..., 3)`` roll, pitch, yaw → ``(..., 4)``."""
    e = check_vectors(euler, "euler")
    if degrees:
        e = np.radians(e)
    h = 0.5 * e
    cr, sr = np.cos(h[..., 0]), np.sin(h[..., 0])
    cp, sp = np.cos(h[..., 1]), np.sin(h[..., 1])
    cy, sy = np.cos(h[..., 2]), np.sin(h[..., 2])
    return np.stack(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ],
        axis=-1,
    )

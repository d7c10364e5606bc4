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

from . import _scalar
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
#: ``1 − |sin pitch|`` below which :func:`euler_from_quaternion` treats pitch as ±90°.
_GIMBAL_EPS = 1e-15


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
    """Scale quaternions to unit norm, shape ``(..., 4)``; a zero or non-finite one becomes NaN."""
    q = check_quaternions(q, "q")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = q / norm
    out[~np.isfinite(norm[..., 0]) | (norm[..., 0] == 0.0)] = np.nan
    return out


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

    ``q`` is normalised first, so any non-zero quaternion gives an orthogonal matrix.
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
        Rotation axis, normalised here; a zero axis gives the identity.
    angle : array_like, shape (...)
        Angle in radians; any real value (2π is ``-identity``, as eq. (1) of the paper gives).
    """
    axis = check_vectors(axis, "axis")
    angle = as_float_array(angle, "angle")
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.where(norm > 0, axis / np.where(norm > 0, norm, 1.0), 0.0)
    half = 0.5 * angle[..., None]
    return np.concatenate([np.cos(half), n * np.sin(half)], axis=-1)


def axis_angle_from_quaternion(q: Any) -> tuple[FloatArray, FloatArray]:
    """Axis ``(..., 3)`` and angle ``(...)`` in ``[0, π]`` of unit quaternions.

    ``q`` and ``-q`` give the same result. Where the angle is zero the axis is undefined and
    :data:`DEFAULT_AXIS` is returned.
    """
    q = normalize(q)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = np.where(s[..., None] > 0, v / np.where(s > 0, s, 1.0)[..., None],
                        np.asarray(DEFAULT_AXIS))
    return axis, angle


def quaternion_from_rotation_vector(rotvec: Any) -> FloatArray:
    """Exponential map: rotation by ``|r|`` rad about ``r/|r|``, shape ``(..., 4)``."""
    r = check_vectors(rotvec, "rotvec")
    angle = np.linalg.norm(r, axis=-1)
    half = 0.5 * angle
    # sin(half)/angle, with its Taylor series near zero to stay exact at the identity
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(angle > 1e-6, np.sin(half) / np.where(angle > 0, angle, 1.0),
                     0.5 - angle * angle / 48.0)
    return np.concatenate([np.cos(half)[..., None], r * k[..., None]], axis=-1)


def rotation_vector_from_quaternion(q: Any) -> FloatArray:
    """Logarithmic map: rotation vector ``angle * axis``, shape ``(..., 3)``.

    The angle is in radians, in ``[0, π]``.
    """
    axis, angle = axis_angle_from_quaternion(q)
    return axis * angle[..., None]


def angle_between(p: Any, q: Any) -> FloatArray:
    """Angle in radians, in ``[0, π]``, of the rotation that takes orientation ``q`` to ``p``.

    Insensitive to the sign of either quaternion (``q`` and ``-q`` are the same attitude).
    """
    p = normalize(p)
    q = normalize(q)
    w, x, y, z = _qmul(*_components(p), q[..., 0], -q[..., 1], -q[..., 2], -q[..., 3])
    return 2.0 * np.arctan2(np.sqrt(x * x + y * y + z * z), np.abs(w))


def euler_from_quaternion(q: Any, *, degrees: bool = False) -> FloatArray:
    """Roll, pitch, yaw (intrinsic z-y'-x'', aerospace "ZYX"), shape ``(..., 3)``.

    ``q = qz(yaw) ⊗ qy(pitch) ⊗ qx(roll)``, the same as scipy's
    ``Rotation.from_euler("ZYX", [yaw, pitch, roll])``. Roll and yaw in ``[-π, π]``, pitch in
    ``[-π/2, π/2]``. At pitch ±90° (gimbal lock) roll and yaw are not separable: there roll is
    0 and yaw holds their combination (``yaw − roll`` at +90°, ``yaw + roll`` at −90°).
    """
    w, x, y, z = _components(normalize(q))
    sin_pitch = np.clip(2 * (w * y - z * x), -1.0, 1.0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(sin_pitch)
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    # At gimbal lock both arguments of each arctan2 above are rounding noise; only
    # yaw ∓ roll is defined there: keep it in yaw, with roll = 0.
    s = np.where(sin_pitch < 0, -1.0, 1.0)
    lock = 1.0 - np.abs(sin_pitch) < _GIMBAL_EPS
    locked_yaw = 2 * np.arctan2(z - s * x, w + s * y)
    locked_yaw = np.arctan2(np.sin(locked_yaw), np.cos(locked_yaw))
    roll = np.where(lock, 0.0, roll)
    yaw = np.where(lock, locked_yaw, yaw)
    out = np.stack([roll, pitch, yaw], axis=-1)
    return np.degrees(out) if degrees else out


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

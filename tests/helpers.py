"""Independent truths shared by the tests: the frame table, scipy bridges, simulated sensors.

Nothing here calls rotorfusion, so the tests compare the library against these definitions and
against scipy, never against itself.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

FRAMES = ("ENU", "NED", "NWU")

#: The coordinates of the directions east, north and up in each earth frame, written out from
#: the frames' names (x, y, z axes): ENU = east, north, up; NED = north, east, down;
#: NWU = north, west, up.
DIRECTIONS = {
    "ENU": {"east": (1.0, 0.0, 0.0), "north": (0.0, 1.0, 0.0), "up": (0.0, 0.0, 1.0)},
    "NED": {"east": (0.0, 1.0, 0.0), "north": (1.0, 0.0, 0.0), "up": (0.0, 0.0, -1.0)},
    "NWU": {"east": (0.0, -1.0, 0.0), "north": (1.0, 0.0, 0.0), "up": (0.0, 0.0, 1.0)},
}

GRAVITY = 9.81  # m/s²
FIELD = 48.0  # µT


def direction(frame: str, name: str) -> np.ndarray:
    """The unit vector ``name`` ('east', 'north' or 'up') in ``frame`` coordinates."""
    return np.array(DIRECTIONS[frame][name])


def enu_to_frame(frame: str) -> np.ndarray:
    """Matrix ``C`` with ``v_frame = C @ v_enu``; its columns are east, north, up in ``frame``."""
    return np.stack([direction(frame, d) for d in ("east", "north", "up")], axis=-1)


def random_quaternions(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Uniformly distributed unit quaternions of shape ``shape + (4,)``, both signs of w."""
    q = rng.normal(size=(*shape, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def to_scipy(q: np.ndarray) -> Rotation:
    """A flat scipy ``Rotation`` from scalar-first quaternions of any leading shape."""
    return Rotation.from_quat(np.reshape(q, (-1, 4)), scalar_first=True)


def from_scipy(r: Rotation, shape: tuple[int, ...] = ()) -> np.ndarray:
    """Scalar-first quaternions ``shape + (4,)`` from a scipy ``Rotation``."""
    return r.as_quat(scalar_first=True).reshape((*shape, 4))


def sign_aligned(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``q`` with each quaternion's sign flipped to agree with ``reference`` (q ~ -q)."""
    dot = np.sum(np.asarray(q) * np.asarray(reference), axis=-1, keepdims=True)
    return np.where(dot < 0, -q, q)


def assert_same_rotation(q: np.ndarray, expected: np.ndarray, atol: float) -> None:
    """Assert that quaternions are equal up to sign, element by element, within ``atol``."""
    q = np.asarray(q, dtype=float)
    expected = np.asarray(expected, dtype=float)
    assert q.shape == expected.shape, (q.shape, expected.shape)
    assert np.isfinite(q).all(), "unexpected NaN or inf"
    np.testing.assert_allclose(sign_aligned(q, expected), expected, rtol=0, atol=atol)


def simulate_acc_mag(
    rotations: Rotation, frame: str, dip_deg: float | np.ndarray = 60.0
) -> tuple[np.ndarray, np.ndarray]:
    """Accelerometer and magnetometer readings of a sensor with sensor-to-earth ``rotations``.

    The accelerometer reads specific force, ``+g`` along up; the field points north and dips
    down by ``dip_deg``. Both are expressed in ``frame`` and brought into the sensor frame by the
    inverse rotation: ``acc = R⁻¹ (g up)``, ``mag = R⁻¹ B (cos dip north − sin dip up)``.
    """
    up = direction(frame, "up")
    north = direction(frame, "north")
    dip = np.radians(np.asarray(dip_deg, dtype=float))[..., None]
    field = FIELD * (np.cos(dip) * north - np.sin(dip) * up)
    inv = rotations.inv()
    acc = inv.apply(GRAVITY * up)
    mag = inv.apply(np.array(np.broadcast_to(field, (len(rotations), 3))))
    return acc, mag

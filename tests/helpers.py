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


class Motion:
    """Sensor readings of a motion whose truth scipy integrated (no rotorfusion involved).

    ``quat[i]`` is the sensor-to-``frame`` orientation at sample ``i``, ``q_before`` the one a
    step before sample 0, and ``gyr[i]`` the constant body rate that turns ``quat[i − 1]`` into
    ``quat[i]`` in ``1/rate`` s: exact for a filter with the exact gyro rotor.
    """

    def __init__(self, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray, quat: np.ndarray,
                 q_before: np.ndarray, rate: float) -> None:
        self.gyr, self.acc, self.mag, self.quat = gyr, acc, mag, quat
        self.q_before, self.rate = q_before, rate


def scipy_motion(duration: float, rate: float, *, seed: int, max_rate_dps: float = 200.0,
                 frame: str = "ENU", noise: tuple[float, float, float] | None = None,
                 gyr_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Motion:
    """A random smooth rotation about changing axes, integrated step by step with scipy.

    The body rate is a sum of random sinusoids (0.05–1 Hz per axis) scaled to
    ``max_rate_dps``; ``R_i = R_{i−1} · exp(ω_i / rate)``. ``noise`` is the white-noise standard
    deviation of (gyr rad/s, acc m/s², mag µT); ``gyr_bias`` (rad/s) is added to every gyro
    reading.
    """
    rng = np.random.default_rng(seed)
    n = round(duration * rate)
    t = np.arange(n) / rate
    freq = rng.uniform(0.05, 1.0, size=(3, 3))
    phase = rng.uniform(0.0, 2 * np.pi, size=(3, 3))
    amp = rng.uniform(0.3, 1.0, size=(3, 3))
    w = np.stack([np.sum(amp[a, :, None] * np.sin(2 * np.pi * freq[a, :, None] * t + phase[a, :, None]),
                         axis=0) for a in range(3)], axis=1)
    w *= np.radians(max_rate_dps) / np.abs(w).max()
    r = Rotation.from_quat(rng.normal(size=4))
    before = r
    steps = Rotation.from_rotvec(w / rate)
    quats = np.empty((n, 4))
    for i in range(n):
        r = r * steps[i]
        quats[i] = r.as_quat(scalar_first=True)
    to_frame = Rotation.from_matrix(enu_to_frame(frame))
    truth = to_frame * Rotation.from_quat(quats, scalar_first=True)
    acc, mag = simulate_acc_mag(truth, frame)
    gyr = w + np.asarray(gyr_bias)
    if noise is not None:
        gyr = gyr + rng.normal(scale=noise[0], size=gyr.shape)
        acc = acc + rng.normal(scale=noise[1], size=acc.shape)
        mag = mag + rng.normal(scale=noise[2], size=mag.shape)
    return Motion(gyr, acc, mag, truth.as_quat(scalar_first=True),
                  (to_frame * before).as_quat(scalar_first=True), rate)


def angle_deg(q: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Angle between sensor-to-earth orientations, degrees, by scipy."""
    return np.degrees((to_scipy(q).inv() * to_scipy(truth)).magnitude())

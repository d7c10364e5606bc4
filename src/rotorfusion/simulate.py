"""A motion simulator: known orientation trajectories turned into IMU/MARG readings.

Used by the tests, the benchmarks, the demo and the reproduction of the paper. A trajectory is a
sequence of sensor-to-earth quaternions ``(N, 4)`` sampled at a fixed rate; :func:`imu_from_trajectory`
turns it into body-frame gyroscope rates, specific force and magnetic field, with optional
white noise, constant gyro bias and linear acceleration, so that every filter can be checked
against the exact truth.

The gyroscope sample ``i`` is the constant body rate that carries ``quat[i-1]`` to ``quat[i]`` in
one step: ``quat[i] = quat[i-1] ⊗ exp(gyr[i] dt)``. A filter that integrates ``gyr[i]`` over the
interval ending at sample ``i`` (as :class:`rotorfusion.RotorFilter` does) therefore reproduces
the truth exactly with the exponential map and noise-free data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _scalar
from . import quaternion as quat
from ._jit import kernel
from ._validation import FloatArray, check_positive_finite, check_quaternions
from .conventions import Frame

__all__ = [
    "SensorNoise",
    "SimulatedRecording",
    "axis_sweep",
    "hand_experiment",
    "imu_from_trajectory",
    "random_motion",
    "rotation_about",
]

GRAVITY = 9.81
"""Standard gravity used by the simulator, m/s²."""


@dataclass(frozen=True)
class SensorNoise:
    """Sensor errors of a simulated IMU; all zero by default (ideal sensors).

    Attributes
    ----------
    gyr_std : float
        Standard deviation of white gyroscope noise per sample, rad/s.
    acc_std : float
        Standard deviation of white accelerometer noise per sample, m/s².
    mag_std : float
        Standard deviation of white magnetometer noise per sample, µT.
    gyr_bias : tuple of 3 floats
        Constant gyroscope bias, rad/s, in the sensor frame.
    """

    gyr_std: float = 0.0
    acc_std: float = 0.0
    mag_std: float = 0.0
    gyr_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def mpu9250(cls, rate: float, *, bias_dps: tuple[float, float, float] = (0.5, -0.3, 0.4)
                ) -> SensorNoise:
        """Noise of an InvenSense MPU-9250 sampled at ``rate`` Hz with a bandwidth of rate/2.

        Datasheet densities: gyroscope 0.01 °/s/√Hz, accelerometer 300 µg/√Hz; magnetometer
        resolution 0.6 µT (taken as 0.6 µT noise). ``bias_dps`` is a residual gyro offset after
        the datasheet calibration, °/s (the datasheet allows up to ±5 °/s before calibration).
        """
        bw = 0.5 * check_positive_finite(rate, "rate")
        return cls(
            gyr_std=np.radians(0.01) * np.sqrt(bw),
            acc_std=300e-6 * GRAVITY * np.sqrt(bw),
            mag_std=0.6,
            gyr_bias=tuple(float(b) for b in np.radians(bias_dps)),  # type: ignore[arg-type]
        )


@dataclass(frozen=True)
class SimulatedRecording:
    """Readings of a simulated sensor, with the true orientation.

    Attributes
    ----------
    gyr : ndarray (N, 3)
        Body-frame angular rate, rad/s.
    acc : ndarray (N, 3)
        Specific force in the sensor frame, m/s² (+g along up at rest).
    mag : ndarray (N, 3)
        Magnetic field in the sensor frame, µT.
    quat : ndarray (N, 4)
        True sensor-to-earth orientation in ``frame``.
    rate : float
        Sampling rate, Hz.
    frame : Frame
        Earth frame of ``quat``.
    """

    gyr: FloatArray
    acc: FloatArray
    mag: FloatArray
    quat: FloatArray
    rate: float
    frame: Frame = Frame.ENU
    timestamps: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def dt(self) -> float:
        """Sampling interval, s."""
        return 1.0 / self.rate


def earth_field(frame: Frame | str = Frame.ENU, *, field_ut: float = 50.0,
                dip_deg: float = 60.0) -> FloatArray:
    """Earth magnetic field vector (3,) in ``frame``: ``field_ut`` µT, dipping ``dip_deg`` down."""
    f = Frame.parse(frame)
    dip = np.radians(dip_deg)
    return field_ut * (np.cos(dip) * f.north - np.sin(dip) * f.up)


def imu_from_trajectory(
    quats: Any,
    rate: float,
    *,
    frame: Frame | str = Frame.ENU,
    noise: SensorNoise | None = None,
    gravity: float = GRAVITY,
    field_ut: float = 50.0,
    dip_deg: float = 60.0,
    lin_acc: Any = None,
    seed: int | None = 0,
) -> SimulatedRecording:
    """Simulate gyroscope, accelerometer and magnetometer readings along a trajectory.

    Parameters
    ----------
    quats : array_like, shape (N, 4)
        True sensor-to-earth orientations in ``frame`` at ``rate`` Hz (N >= 2).
    rate : float
        Sampling rate, Hz.
    frame : Frame or str
        Earth frame of ``quats``.
    noise : SensorNoise, optional
        Sensor errors; ideal sensors when omitted.
    gravity : float
        Magnitude of gravity, m/s².
    field_ut, dip_deg : float
        Magnitude (µT) and dip angle (degrees below the horizon) of the earth field.
    lin_acc : array_like, shape (N, 3), optional
        Linear acceleration of the sensor in the earth frame, m/s², added to the specific force.
    seed : int, optional
        Seed of the noise generator.

    Returns
    -------
    SimulatedRecording
    """
    q = quat.normalize(check_quaternions(quats, "quats"))
    if q.ndim != 2 or q.shape[0] < 2:
        raise ValueError(f"quats must have shape (N, 4) with N >= 2, got shape {q.shape}")
    rate = check_positive_finite(rate, "rate")
    f = Frame.parse(frame)
    noise = noise or SensorNoise()
    n = q.shape[0]
    dt = 1.0 / rate
    # body rate over the interval ending at each sample: q[i] = q[i-1] ⊗ exp(gyr[i] dt)
    step = quat.multiply(quat.conjugate(q[:-1]), q[1:])
    step *= np.where(step[:, :1] < 0, -1.0, 1.0)
    gyr = np.empty((n, 3))
    gyr[1:] = quat.rotation_vector_from_quaternion(step) / dt
    gyr[0] = gyr[1]
    spec = np.broadcast_to(gravity * f.up, (n, 3)).copy()
    if lin_acc is not None:
        la = np.asarray(lin_acc, dtype=float)
        if la.shape != (n, 3):
            raise ValueError(f"lin_acc must have shape ({n}, 3), got shape {la.shape}")
        spec += la
    q_inv = quat.conjugate(q)
    acc = quat.rotate(q_inv, spec)
    mag = quat.rotate(q_inv, np.broadcast_to(earth_field(f, field_ut=field_ut, dip_deg=dip_deg),
                                             (n, 3)))
    rng = np.random.default_rng(seed)
    gyr = gyr + np.asarray(noise.gyr_bias) + noise.gyr_std * rng.standard_normal((n, 3))
    acc = acc + noise.acc_std * rng.standard_normal((n, 3))
    mag = mag + noise.mag_std * rng.standard_normal((n, 3))
    return SimulatedRecording(gyr=gyr, acc=acc, mag=mag, quat=q, rate=rate, frame=f,
                              timestamps=np.arange(n) * dt)


def rotation_about(axis: Any, angles: Any) -> FloatArray:
    """Rotors ``(N, 4)`` by ``angles`` (rad, (N,)) about one fixed ``axis`` (3,), eq. (1)."""
    angles = np.asarray(angles, dtype=float)
    return quat.quaternion_from_axis_angle(np.broadcast_to(np.asarray(axis, float),
                                                           (*angles.shape, 3)), angles)


def axis_sweep(n: int = 1441) -> tuple[FloatArray, FloatArray]:
    """The paper's Section 3.1 sweep: angles (N,) in degrees and rotors (N, 4).

    θ runs from −360° to 360°; the axis is ∝ (1, 2, 3) up to −120°, (0, 0, 1) from +120°, and in
    between it is blended continuously (normalised linear interpolation). The rotors are
    ``(cos θ/2, n sin θ/2)``, eq. (1), continuous in sign (w is negative for |θ| > 180°).
    """
    theta = np.linspace(-360.0, 360.0, n)
    n0 = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    n1 = np.array([0.0, 0.0, 1.0])
    s = np.clip((theta + 120.0) / 240.0, 0.0, 1.0)[:, None]
    axis = (1.0 - s) * n0 + s * n1
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return theta, quat.quaternion_from_axis_angle(axis, np.radians(theta))


def _smooth_profile(t: FloatArray, duration: float) -> FloatArray:
    """0 → 1 over ``duration`` with zero rate at both ends (a raised cosine)."""
    u = np.clip(t / duration, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * u))


def hand_experiment(rate: float = 10.0, *, seconds_per_turn: float = 4.0,
                    rest_s: float = 2.0) -> FloatArray:
    """The paper's Section 3.2 motion: 360° about y, then 360° about z, by hand.

    Rest for ``rest_s``, one turn about y in ``seconds_per_turn``, rest, one turn about z, rest.
    Returns sensor-to-earth orientations ``(N, 4)`` at ``rate`` Hz, starting at the identity.
    """
    rate = check_positive_finite(rate, "rate")
    total = 3 * rest_s + 2 * seconds_per_turn
    t = np.arange(round(total * rate) + 1) / rate
    a1 = 2 * np.pi * _smooth_profile(t - rest_s, seconds_per_turn)
    a2 = 2 * np.pi * _smooth_profile(t - 2 * rest_s - seconds_per_turn, seconds_per_turn)
    qy = rotation_about([0.0, 1.0, 0.0], a1)
    qz = rotation_about([0.0, 0.0, 1.0], a2)
    return quat.multiply(qz, qy)


def random_motion(duration: float, rate: float, *, max_rate_dps: float = 200.0,
                  seed: int = 0, q0: Any = None) -> FloatArray:
    """A smooth random 3D motion about changing axes, ``(N, 4)`` sensor-to-earth.

    The body rate on each axis is a sum of five sinusoids with random frequencies (0.05–1 Hz) and
    phases, scaled so that each axis peaks near ``max_rate_dps``; it is integrated with the
    exact exponential map. The axis of rotation changes all the time, so products that commute
    only for a fixed axis (the paper's eq. (14) as printed) fail on it.
    """
    duration = check_positive_finite(duration, "duration")
    rate = check_positive_finite(rate, "rate")
    rng = np.random.default_rng(seed)
    n = round(duration * rate) + 1
    t = np.arange(n) / rate
    freq = rng.uniform(0.05, 1.0, size=(3, 5))
    phase = rng.uniform(0, 2 * np.pi, size=(3, 5))
    amp = rng.uniform(0.3, 1.0, size=(3, 5))
    w = np.einsum("ak,akn->na", amp, np.sin(2 * np.pi * freq[..., None] * t + phase[..., None]))
    w *= np.radians(max_rate_dps) / np.abs(w).max(axis=0)
    steps = quat.quaternion_from_rotation_vector(w[1:] / rate)
    out = np.empty((n, 4))
    out[0] = quat.normalize(q0) if q0 is not None else quat.quaternion_from_euler(
        rng.uniform(-1, 1, 3) * np.array([np.pi, np.pi / 2, np.pi]))
    _chain(steps, out)
    return quat.normalize(out)


@kernel
def _chain(steps, out):  # type: ignore[no-untyped-def]
    """out[i] = out[i-1] ⊗ steps[i-1], renormalised: body-frame increments in sequence."""
    for i in range(1, out.shape[0]):
        w, x, y, z = _scalar.qmul(out[i - 1, 0], out[i - 1, 1], out[i - 1, 2], out[i - 1, 3],
                                  steps[i - 1, 0], steps[i - 1, 1], steps[i - 1, 2],
                                  steps[i - 1, 3])
        k = 1.0 / np.sqrt(w * w + x * x + y * y + z * z)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = w * k, x * k, y * k, z * k

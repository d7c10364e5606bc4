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

Scenarios of the conditions users meet, each a :class:`Scenario` (trajectory, linear
acceleration and magnetic disturbance in the earth frame, known truth) that
:meth:`Scenario.simulate` turns into readings: :func:`translation_bursts` (fast back-and-forth
translation) and :func:`magnet_pass` (a magnet passing by). Hours of motion without rest come from
:func:`random_motion` (1 h at 100 Hz is 360 001 samples, about 60 MB of temporaries). A constant gyro
bias is ``SensorNoise(gyr_bias=np.radians(bias_dps))``; an uncalibrated magnetometer (scale and hard
iron) is :func:`rotorfusion.perturb.uncalibrate_mag` applied to
:meth:`SimulatedRecording.to_recording`.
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
from .io.recording import Recording

__all__ = [
    "Scenario",
    "SensorNoise",
    "SimulatedRecording",
    "axis_sweep",
    "dipole_field",
    "hand_experiment",
    "imu_from_trajectory",
    "magnet_pass",
    "random_motion",
    "rotation_about",
    "translation_bursts",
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

    def to_recording(self, *, movement: Any = None, name: str = "simulated") -> Recording:
        """This simulation as a :class:`rotorfusion.io.Recording` (``ref_quat`` = the truth).

        Parameters
        ----------
        movement : array_like (N,) of bool, optional
            Samples that count in the error metric; all of them when omitted (``None``).
        name : str
            The recording's label.

        Returns
        -------
        Recording
            ``gyr, acc, mag`` as simulated, ``rate``, ``ref_quat = quat``, ``frame`` the name of
            :attr:`frame`; the perturbations of :mod:`rotorfusion.perturb` apply to it.
        """
        return Recording(gyr=self.gyr, acc=self.acc, mag=self.mag, rate=self.rate,
                         ref_quat=self.quat, movement=movement, name=name,
                         frame=Frame.parse(self.frame).value)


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
    mag_disturbance: Any = None,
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
    mag_disturbance : array_like, shape (N, 3), optional
        Magnetic field in the earth frame, µT, added to the earth field (a magnet, a steel
        structure): the sensor measures the sum, rotated into its frame.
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
    field_earth = np.broadcast_to(earth_field(f, field_ut=field_ut, dip_deg=dip_deg), (n, 3))
    if mag_disturbance is not None:
        md = np.asarray(mag_disturbance, dtype=float)
        if md.shape != (n, 3):
            raise ValueError(f"mag_disturbance must have shape ({n}, 3), got shape {md.shape}")
        field_earth = field_earth + md
    q_inv = quat.conjugate(q)
    acc = quat.rotate(q_inv, spec)
    mag = quat.rotate(q_inv, field_earth)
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

    The motion never rests, whatever ``duration``: hours of it test a filter that can only
    estimate its gyro bias in motion (1 h at 100 Hz is 360 001 samples; the sinusoids are
    evaluated at once, about 15 doubles per sample of temporaries).
    """
    duration = check_positive_finite(duration, "duration")
    rate = check_positive_finite(rate, "rate")
    rng = np.random.default_rng(seed)
    n = round(duration * rate) + 1
    w = _random_body_rate(np.arange(n) / rate, max_rate_dps, rng)
    return _integrate(w, rate, q0, rng)


def _random_body_rate(t: FloatArray, max_rate_dps: float, rng: np.random.Generator) -> FloatArray:
    """Body rate (N, 3), rad/s: five random sinusoids per axis, each axis peaking at the maximum."""
    freq = rng.uniform(0.05, 1.0, size=(3, 5))
    phase = rng.uniform(0, 2 * np.pi, size=(3, 5))
    amp = rng.uniform(0.3, 1.0, size=(3, 5))
    w = np.einsum("ak,akn->na", amp, np.sin(2 * np.pi * freq[..., None] * t + phase[..., None]))
    w *= np.radians(max_rate_dps) / np.abs(w).max(axis=0)
    return w


def _integrate(w: FloatArray, rate: float, q0: Any, rng: np.random.Generator) -> FloatArray:
    """Orientations (N, 4) from body rates (N, 3): ``q[i] = q[i-1] ⊗ exp(w[i] dt)``."""
    n = w.shape[0]
    steps = quat.quaternion_from_rotation_vector(w[1:] / rate)
    out = np.empty((n, 4))
    out[0] = quat.normalize(q0) if q0 is not None else quat.quaternion_from_euler(
        rng.uniform(-1, 1, 3) * np.array([np.pi, np.pi / 2, np.pi]))
    _chain(steps, out)
    return quat.normalize(out)


@dataclass(frozen=True)
class Scenario:
    """A simulated situation with known truth: a trajectory and what disturbs the sensor.

    Attributes
    ----------
    quat : ndarray (N, 4)
        True sensor-to-ENU orientations at ``rate`` Hz.
    rate : float
        Sampling rate, Hz.
    lin_acc : ndarray (N, 3) or None
        Linear acceleration of the sensor in the earth frame (ENU), m/s².
    position : ndarray (N, 3) or None
        The position whose second difference is ``lin_acc``, m (ENU).
    mag_disturbance : ndarray (N, 3) or None
        Magnetic field added to the earth field, in the earth frame (ENU), µT.
    movement : ndarray (N,) bool
        Samples inside the disturbing episodes (bursts, the pass).
    """

    quat: FloatArray
    rate: float
    lin_acc: FloatArray | None = None
    position: FloatArray | None = None
    mag_disturbance: FloatArray | None = None
    movement: np.ndarray | None = None

    def simulate(self, *, noise: SensorNoise | None = None, seed: int | None = 0,
                 **kwargs: Any) -> SimulatedRecording:
        """The readings of this scenario: :func:`imu_from_trajectory` with its disturbances.

        ``kwargs`` go to :func:`imu_from_trajectory` (``gravity``, ``field_ut``, ``dip_deg``).
        """
        return imu_from_trajectory(self.quat, self.rate, frame=Frame.ENU, noise=noise,
                                   lin_acc=self.lin_acc, mag_disturbance=self.mag_disturbance,
                                   seed=seed, **kwargs)


def _window(t: FloatArray, start: float, length: float) -> FloatArray:
    """``sin²(π (t − start) / length)`` inside ``[start, start + length]``, 0 outside."""
    u = (t - start) / length
    return np.where((u > 0) & (u < 1), np.sin(np.pi * np.clip(u, 0.0, 1.0)) ** 2, 0.0)


def translation_bursts(duration: float = 60.0, rate: float = 100.0, *, peak_g: float = 10.0,
                       burst_s: float = 3.0, rest_s: float = 3.0, freq_hz: float = 3.0,
                       max_rate_dps: float = 60.0, seed: int = 0) -> Scenario:
    """Bursts of fast back-and-forth translation with moderate rotation, rests between them.

    The timeline is: rest ``rest_s``, then bursts of ``burst_s`` separated by rests of
    ``rest_s``, as many as fit before a final rest. In each burst the sensor oscillates along
    a random earth-frame direction, position ``A · sin²(π u) · sin(2π f (t − t_k))`` with
    ``u = (t − t_k)/burst_s``, so position, velocity and acceleration are zero at both ends of
    the burst; ``A`` is chosen so that the largest ``|lin_acc|`` of the burst is exactly
    ``peak_g`` · 9.81 m/s². ``lin_acc`` is the discrete second difference of that bounded
    position, so its running sum (the velocity) returns to zero exactly after every burst. At
    ``freq_hz`` = 3 Hz, 10 g needs an amplitude of about 0.3 m. The sensor also rotates during
    each burst (random rates peaking near ``max_rate_dps``, under the same window) and is
    still during the rests.

    Parameters
    ----------
    duration : float
        Length, s.
    rate : float
        Sampling rate, Hz.
    peak_g : float, default 10.0
        Largest linear acceleration of each burst, in units of 9.81 m/s².
    burst_s, rest_s : float
        Length of a burst and of a rest, s.
    freq_hz : float, default 3.0
        Frequency of the oscillation, Hz.
    max_rate_dps : float, default 60.0
        Peak body rate of the rotation, °/s.
    seed : int
        Seed of the directions, rotation and starting attitude.

    Returns
    -------
    Scenario
        With ``lin_acc`` and ``position`` (ENU), ``movement`` True inside the bursts.

    Raises
    ------
    ValueError
        If a number is not positive and finite, or not one burst fits in ``duration``.

    Examples
    --------
    >>> sc = translation_bursts(20.0, 100.0, peak_g=5.0)
    >>> round(float(np.linalg.norm(sc.lin_acc, axis=1).max() / GRAVITY), 6)
    5.0
    """
    duration = check_positive_finite(duration, "duration")
    rate = check_positive_finite(rate, "rate")
    peak = check_positive_finite(peak_g, "peak_g") * GRAVITY
    burst_s = check_positive_finite(burst_s, "burst_s")
    rest_s = check_positive_finite(rest_s, "rest_s")
    freq_hz = check_positive_finite(freq_hz, "freq_hz")
    check_positive_finite(max_rate_dps, "max_rate_dps")
    n_bursts = int((duration - rest_s) // (burst_s + rest_s))
    if n_bursts < 1:
        raise ValueError(f"no burst of {burst_s} s with rests of {rest_s} s fits in {duration} s")
    rng = np.random.default_rng(seed)
    n = round(duration * rate) + 1
    t = np.arange(n) / rate
    pos = np.zeros((n, 3))
    envelope = np.zeros(n)
    for k in range(n_bursts):
        t0 = rest_s + k * (burst_s + rest_s)
        h = _window(t, t0, burst_s)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        p = h * np.sin(2 * np.pi * freq_hz * (t - t0))
        a = np.zeros(n)
        a[1:-1] = (p[2:] - 2 * p[1:-1] + p[:-2]) * rate * rate
        pos += (peak / np.abs(a).max()) * p[:, None] * d
        envelope += h
    lin_acc = np.zeros((n, 3))
    lin_acc[1:-1] = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) * rate * rate
    w = _random_body_rate(t, max_rate_dps, rng) * envelope[:, None]
    q = _integrate(w, rate, None, rng)
    return Scenario(quat=q, rate=rate, lin_acc=lin_acc, position=pos, movement=envelope > 0)


def dipole_field(r: Any, moment: Any) -> FloatArray:
    """Field of a magnetic dipole, ``(3 (m·r̂) r̂ − m) / |r|³``, shape (..., 3).

    Units are the caller's: with ``moment`` in µT·m³ (``μ0 m / 4π``) and ``r`` in m, µT.
    """
    r = np.asarray(r, dtype=float)
    m = np.asarray(moment, dtype=float)
    dist = np.linalg.norm(r, axis=-1, keepdims=True)
    rhat = r / dist
    return (3.0 * np.sum(m * rhat, axis=-1, keepdims=True) * rhat - m) / dist**3


def magnet_pass(duration: float = 60.0, rate: float = 100.0, *, peak_ut: float = 50.0,
                pass_s: float = 10.0, centre_s: float | None = None, max_rate_dps: float = 90.0,
                seed: int = 0) -> Scenario:
    """A magnet passing by a rotating sensor: a dipole field added in the earth frame.

    The sensor moves (in the simulation's geometry; its motion is not in ``lin_acc``) along a
    straight line past a fixed magnetic dipole of random direction, closest at ``centre_s``
    (the middle by default) at distance ``r0``; it covers ``4 r0`` in ``pass_s`` seconds, so at
    ``centre_s ± pass_s/2`` the distance is ``√5 r0`` and the disturbance about a tenth of its
    peak, and it grows and fades as ``1/r³``. The moment is scaled so that the largest field
    at the sensor is exactly ``peak_ut``; the field also turns as the magnet goes by. The sensor
    rotates all along (:func:`random_motion`, peaking near ``max_rate_dps``).

    Parameters
    ----------
    duration : float
        Length, s.
    rate : float
        Sampling rate, Hz.
    peak_ut : float, default 50.0
        Largest magnitude of the disturbance, µT (the default is about the earth field).
    pass_s : float, default 10.0
        Duration of the pass, s; ``movement`` marks ``centre_s ± pass_s/2``.
    centre_s : float, optional
        Time of the closest approach, s; ``duration / 2`` by default.
    max_rate_dps : float, default 90.0
        Peak body rate, °/s.
    seed : int
        Seed of the rotation and of the dipole's direction.

    Returns
    -------
    Scenario
        With ``mag_disturbance`` (ENU, µT).

    Raises
    ------
    ValueError
        If a number is not positive and finite or ``centre_s`` lies outside the recording.

    Examples
    --------
    >>> sc = magnet_pass(30.0, 50.0, peak_ut=40.0)
    >>> round(float(np.linalg.norm(sc.mag_disturbance, axis=1).max()), 6)
    40.0
    """
    duration = check_positive_finite(duration, "duration")
    rate = check_positive_finite(rate, "rate")
    peak_ut = check_positive_finite(peak_ut, "peak_ut")
    pass_s = check_positive_finite(pass_s, "pass_s")
    centre = 0.5 * duration if centre_s is None else float(centre_s)
    if not 0.0 <= centre <= duration:
        raise ValueError(f"centre_s must lie in [0, {duration}], got {centre_s!r}")
    q = random_motion(duration, rate, max_rate_dps=max_rate_dps, seed=seed)
    rng = np.random.default_rng([seed, 1])
    moment = rng.normal(size=3)
    moment /= np.linalg.norm(moment)
    along = np.cross(moment, rng.normal(size=3))
    along /= np.linalg.norm(along)
    side = np.cross(along, rng.normal(size=3))
    side /= np.linalg.norm(side)
    t = np.arange(q.shape[0]) / rate
    r = side + ((t - centre) / (pass_s / 4.0))[:, None] * along  # in units of r0
    field = dipole_field(r, moment)
    field *= peak_ut / np.linalg.norm(field, axis=1).max()
    return Scenario(quat=q, rate=rate, mag_disturbance=field,
                    movement=np.abs(t - centre) <= 0.5 * pass_s)


@kernel
def _chain(steps, out):  # type: ignore[no-untyped-def]
    """out[i] = out[i-1] ⊗ steps[i-1], renormalised: body-frame increments in sequence."""
    for i in range(1, out.shape[0]):
        w, x, y, z = _scalar.qmul(out[i - 1, 0], out[i - 1, 1], out[i - 1, 2], out[i - 1, 3],
                                  steps[i - 1, 0], steps[i - 1, 1], steps[i - 1, 2],
                                  steps[i - 1, 3])
        k = 1.0 / np.sqrt(w * w + x * x + y * y + z * z)
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = w * k, x * k, y * k, z * k

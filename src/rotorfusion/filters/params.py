"""Settings of the stateful rotor complementary filter: public, frozen, with units."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from .._scalar import ISQRT_METHODS

__all__ = ["GYRO_ROTORS", "FilterParams"]

#: Gyro rotor forms (eqs. 11–12): name → kernel code.
GYRO_ROTORS = {"first": 1, "third": 3, "exact": 0}


def _check_number(name: str, value: Any, *, positive: bool) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    if math.isnan(value) or (value <= 0 if positive else value < 0):
        raise ValueError(f"{name} must be {'positive' if positive else 'non-negative'}, got {value!r}")


#: The extensions beyond the paper, switched off: what :meth:`FilterParams.paper` sets.
_EXTENSIONS_OFF: dict[str, Any] = {
    "tau_heading": None, "rest_bias": False, "bias_tau_motion": math.inf, "acc_tol": 0.0,
    "mag_norm_tol": 0.0, "dip_tol": 0.0, "acc_lp_tau": 0.0, "gap_s": math.inf,
    "hard_iron_tau": None,
}


@dataclass(frozen=True)
class FilterParams:
    """Parameters of :class:`rotorfusion.RotorFilter` and :func:`rotorfusion.fuse`.

    The defaults are set from physics and sensor datasheets where one applies (bias range,
    plausible field changes, the acceleration gate) and otherwise from the ten BROAD developer
    trials, checked leave-one-out and leave-one-group-out and under perturbations of those trials
    (gyro bias, a start in mid-motion, 50 Hz, no magnetometer, an uncalibrated magnetometer) in
    ``benchmarks/generalise.py``. :meth:`paper` gives the paper's method without extensions.

    Attributes
    ----------
    tau : float, default 2.0
        Time constant of the complementary filter, s. Each sample blends the gyro prediction
        and the accelerometer/magnetometer rotor with ``α = exp(−dt/τ)`` (eq. 16), so the
        measurement corrects errors over about ``τ`` seconds whatever the sampling rate.
        ``math.inf`` is pure gyro integration.
    alpha : float or None, default None
        The paper's fixed blending factor α in ``[0, 1]``, used as it is at every sample
        (independent of dt). When given it replaces ``tau``.
    stateful : bool, default True
        Make the measured rotor stateful against the prediction (eqs. 3–4, Fig. 5). ``False``
        reproduces the paper's failing stateless filter (Fig. 12, left) and exists only for that
        comparison.
    gyro_rotor : {"third", "first", "exact"}, default "third"
        The rotor built from ``ω dt``: ``"first"`` is the paper's eq. (12),
        ``(1 − θ²/8, ω dt/2)``; ``"third"`` adds the cubic term of the sine,
        ``(1 − θ²/8, (ω dt/2)(1 − θ²/24))`` with ``θ = |ω| dt``, still multiply–add only;
        ``"exact"`` is the exponential map (cos and sin).
    inv_sqrt : {"exact", "quake", "moroz"}, default "exact"
        Inverse square root of the normalisations: ``1/sqrt`` or the fast bit-level
        approximations of :mod:`rotorfusion.fastmath` (relative error ≤ 1.8e-3 / 6.5e-4).

    Extensions beyond the paper (off in :meth:`paper`):

    tau_heading : float or None, default 4.0
        Time constant of the heading correction, s. ``None``: one blend of the full
        accelerometer/magnetometer rotor (eq. 16). A number: separate corrections, the
        inclination rotor (the prediction turned about a horizontal axis, the shortest arc
        that makes the acc point up) with ``tau`` and the heading
        rotor ``dcm(up of the prediction, mag)`` with ``tau_heading``, both stateful against the
        prediction. Needed for the gates below to act on heading and inclination separately.
    rest_bias : bool, default True
        Estimate the gyro bias while the sensor is at rest.
    rest_gyr_dps : float, default 2.0
        Rest threshold on the gyro, °/s: the deviation of the rate from its low-pass must stay
        below it (the noise of a still gyro). The low-passed rate itself must stay within
        ``bias_clip_dps`` on every axis: a gyro whose own offset is up to that large still
        rests, a steady rotation faster than any plausible bias does not.
    rest_acc : float, default 0.5
        Rest threshold on the accelerometer's deviation from its low-pass, m/s².
    rest_min_s : float, default 1.5
        Time still before rest is declared, s.
    rest_filter_tau : float, default 0.5
        Time constant of the rest detector's low-pass filters, s.
    bias_tau_rest : float, default 1.0
        Time constant of the bias update at rest, s. A rest shorter than this gives the mean
        rate of the rest so far (a short still start before a motion already gives the bias).
    bias_tau_motion : float, default 15.0
        Bias estimation in motion, s: an integral of the correction residuals whose gain settles
        at ``1/bias_tau_motion²``; ``inf`` turns it off. The inclination's part is the tilt
        error of the raw acc against the prediction (used where the raw acc agrees with its
        earth-frame low-pass within ``acc_tol``, i.e. without a linear acceleration), the
        heading's part the gated magnetic residual: errors of *now* (an integral of the
        low-passed acc's residual walked away over hours of rotation). The earth-frame error
        answers a bias through the rotation, ``θ ≈ τ Φ δb`` with ``Φ`` the sensor-to-earth
        rotation low-passed over ``tau``, so the residual is fed back as the regression's
        gradient ``Φᵀ θ``: in phase with the bias whatever the rotation (the part across a fast
        rotation about one axis averages out of ``Φ`` instead of making the estimate circle
        away). The gain is that of a running mean over the time observed, ``1/(tau · T)``,
        from ``1/(4 tau²)`` (the loop critically damped) down to ``1/bias_tau_motion²``, with
        ``T`` the time weighted by the largest gate on the residuals (while vibration or a
        lasting acceleration keeps the gates low, the mean does not count the seconds it
        hardly saw); a rest settles it there at once. Converges in about a minute of motion
        without rest; over hours of continuous rotation the estimate stays at the simulated
        offset.
    bias_clip_dps : float, default 5.0
        Largest bias the estimate may take on each axis, °/s: the zero-rate offset consumer
        MEMS gyroscopes are specified to (±3–5 °/s, per axis; a bound on the vector's norm
        would refuse an offset of (3, −4, 5) °/s, which every axis allows).
    acc_tol : float, default 2.0
        Acceleration gate, m/s²: as ``| |acc| − g |`` grows to ``acc_tol`` the heading
        correction's weight falls linearly to a quarter (never to zero, so that long
        accelerations cannot leave the heading uncorrected), since the predicted up is then less
        certain and a tilt error δ turns the magnetic heading by about δ·tan(dip). ``g`` is the
        mean specific force of the first seconds, then learned at rest. With the earth-frame
        low-pass (``acc_lp_tau``) the inclination needs no gate: every reading is averaged there.
        Without it, the inclination correction's weight falls to zero instead. 0 disables it.
    mag_norm_tol : float, default 0.1
        Heading gate on ``|mag|`` relative to its reference (a fraction, e.g. 0.1); 0 disables.
        The first reference is the first field that stays this steady for 5 s while it is
        trusted (``kernel.MAG_FIRST_S``); after that the reference follows slow changes.
    dip_tol : float, default 0.1
        Heading gate on the sine of the dip angle (``up·m̂``, with the predicted up, which a
        linear acceleration does not move) against its reference; 0 disables.
    mag_ref_tau : float, default 10.0
        Time constant with which the magnetic reference (norm and dip) follows the field while
        the heading gate is open, s.
    mag_reject_s : float, default 60.0
        After the magnetometer has been rejected this long while the field stayed steady, the
        steady field becomes the new reference (a lasting change, not a passing disturbance)
        and the heading converges to it as at start-up, s.
    acc_lp_tau : float, default 3.0
        Time constant of a low-pass filter applied to the accelerometer in the earth frame
        (rotated by the prediction), s, before it forms the inclination rotor. Linear
        accelerations average out there (their integral is a bounded velocity), so this rejects
        them with a second-order roll-off together with ``tau``. Every reading up to 32 g (in
        units of the gravity reference) is averaged, also the implausible ones: the mean of a
        linear acceleration vanishes only over all of it. The low-pass acts as one left in the
        earth frame of the prediction (it holds a tilt the correction removed and asks for it
        again: the integral action that cancels a gyro bias's drift, ζ = √(τ/τ_acc)/2), but is
        kept as the acc averaged in the frame the gyro follows plus the memory of the
        corrections, which only the turn they give gravity feeds; and the inclination is read
        as the tilt whose sine is its horizontal part over ``g``. Both are the same to first
        order; to second order each turned an acceleration of seconds at 10 g into a mean tilt
        of degrees (the prediction, swung by the corrections in phase with the acceleration,
        rotating it; the vertical part scaling the horizontal one). 0 disables it. Needs
        ``tau_heading``. Offline (``fuse(..., offline=True)``) it is also the standard
        deviation, s, of the zero-phase mean of the acc in the gyro-only frame that replaces the
        acc's direction in a second round of the passes (:mod:`rotorfusion.filters.offline`); 0
        skips that round.
    hard_iron_tau : float or None, default 300.0
        Memory of the online hard-iron estimate, s. A hard iron ``h`` is fixed in the sensor and
        the earth field in a frame the gyro follows, so every reading is ``mag = Gᵀ M + h``
        with ``G`` the attitude the bias-corrected gyro alone integrates: a recursive
        least-squares fit of ``(h, M)`` (an isotropic scale only changes ``|M|``) that any turn
        informs. Applied once the fit is determined, the sensor has turned a full turn and the
        corrected norm is clearly steadier than the raw one; the magnetic reference is then
        learned anew.
        ``FusionResult.mag_offset`` and ``RotorFilter.state`` report it. ``None`` disables it.

    Robustness (not part of the method; :meth:`paper` keeps ``gap_s`` off so that the paper's
    filter is reproduced exactly):

    gap_s : float, default 1.0
        A time step longer than this (a dropout, a paused logger) re-initialises the
        orientation from the next valid measurement instead of integrating the gyro across the
        gap; the bias estimate is kept. Flagged ``FLAG_GAP``. ``inf`` disables it.
    gyr_range_dps : float, default inf
        Gyroscope full scale, °/s. A sample with a component at or beyond it is flagged
        ``FLAG_SATURATED`` (and integrated as read, the best estimate there is).
    acc_range : float, default inf
        Accelerometer full scale, m/s². A saturated sample is flagged and gives no correction.

    Whatever the settings, a gyro sample that would rotate more than 2 rad in one step holds the
    state (``FLAG_GYR_INVALID``), and an acc (mag) sample whose norm is outside 1/8…8 times the
    reference norm gives no inclination (heading) correction — such values are glitches, free
    fall or shocks, not gravity or the earth field.
    """

    tau: float = 2.0
    alpha: float | None = None
    stateful: bool = True
    gyro_rotor: str = "third"
    inv_sqrt: str = "exact"
    # ---- extensions beyond the paper (all off in FilterParams.paper()) ----
    tau_heading: float | None = 4.0
    rest_bias: bool = True
    rest_gyr_dps: float = 2.0
    rest_acc: float = 0.5
    rest_min_s: float = 1.5
    rest_filter_tau: float = 0.5
    bias_tau_rest: float = 1.0
    bias_tau_motion: float = 15.0
    bias_clip_dps: float = 5.0
    acc_tol: float = 2.0
    mag_norm_tol: float = 0.1
    dip_tol: float = 0.1
    mag_ref_tau: float = 10.0
    mag_reject_s: float = 60.0
    acc_lp_tau: float = 3.0
    hard_iron_tau: float | None = 300.0
    gap_s: float = 1.0
    gyr_range_dps: float = math.inf
    acc_range: float = math.inf

    def __post_init__(self) -> None:
        if isinstance(self.tau, bool) or not isinstance(self.tau, (int, float)):
            raise TypeError(f"tau must be a number of seconds, got {type(self.tau).__name__}")
        if math.isnan(self.tau) or self.tau <= 0:
            raise ValueError(f"tau must be positive (s), got {self.tau!r}")
        if self.alpha is not None:
            if isinstance(self.alpha, bool) or not isinstance(self.alpha, (int, float)):
                raise TypeError(f"alpha must be a number or None, got {type(self.alpha).__name__}")
            if not 0.0 <= self.alpha <= 1.0:
                raise ValueError(f"alpha must be in [0, 1], got {self.alpha!r}")
        if not isinstance(self.stateful, bool):
            raise TypeError(f"stateful must be a bool, got {type(self.stateful).__name__}")
        if self.gyro_rotor not in GYRO_ROTORS:
            raise ValueError(
                f"gyro_rotor must be one of {sorted(GYRO_ROTORS)}, got {self.gyro_rotor!r}"
            )
        for name in ("rest_gyr_dps", "rest_acc", "rest_min_s", "rest_filter_tau", "bias_tau_rest",
                     "bias_tau_motion", "bias_clip_dps", "mag_ref_tau", "mag_reject_s", "gap_s",
                     "gyr_range_dps", "acc_range"):
            _check_number(name, getattr(self, name), positive=True)
        for name in ("acc_tol", "mag_norm_tol", "dip_tol", "acc_lp_tau"):
            _check_number(name, getattr(self, name), positive=False)
        if self.tau_heading is not None:
            _check_number("tau_heading", self.tau_heading, positive=True)
        if self.hard_iron_tau is not None:
            _check_number("hard_iron_tau", self.hard_iron_tau, positive=True)
        if not isinstance(self.rest_bias, bool):
            raise TypeError(f"rest_bias must be a bool, got {type(self.rest_bias).__name__}")
        if self.inv_sqrt not in ISQRT_METHODS:
            raise ValueError(f"inv_sqrt must be one of {sorted(ISQRT_METHODS)}, got {self.inv_sqrt!r}")

    @classmethod
    def paper(cls, **overrides: Any) -> FilterParams:
        """The paper's configuration: first-order rotor, fast inverse square root, no extensions.

        Any field can be overridden, e.g. ``FilterParams.paper(alpha=0.9, stateful=False)``.
        """
        fields: dict[str, Any] = {"gyro_rotor": "first", "inv_sqrt": "quake", "stateful": True}
        fields.update(_EXTENSIONS_OFF)
        fields.update(overrides)
        return cls(**fields)

    @classmethod
    def offline_default(cls, **overrides: Any) -> FilterParams:
        """The configuration tuned for ``fuse(..., offline=True)`` on the BROAD subset.

        The smoother averages a forward and a backward pass, so it affords longer time
        constants than the causal filter. ``fuse(offline=True)`` uses it when ``params`` is
        omitted; ``benchmarks/tuning.py`` records its grid search.
        """
        fields: dict[str, Any] = {"tau": 2.0, "tau_heading": 8.0, "acc_lp_tau": 3.0,
                                  "mag_norm_tol": 0.1, "dip_tol": 0.1}
        fields.update(overrides)
        return cls(**fields)

    def replace(self, **changes: Any) -> FilterParams:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-serialisable dict (``inf`` as the string "inf")."""
        out = dataclasses.asdict(self)
        return {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in out.items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FilterParams:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        if not isinstance(data, dict):
            raise TypeError(f"params must be a dict, got {type(data).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown filter parameter(s) {unknown}; known: {sorted(names)}")
        values: dict[str, Any] = {k: (math.inf if v == "inf" else v) for k, v in data.items()}
        return cls(**values)

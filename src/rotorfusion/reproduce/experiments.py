"""The paper's experiments, recomputed with the library: each function returns arrays and numbers.

Every function here is deterministic (seeded) and returns a frozen result whose ``metrics``
dict holds plain floats, ints and strings only; the report prints those numbers and nothing
else. Conventions: scalar-first quaternions, sensor-to-earth, ENU, angles in degrees in the
metrics unless a name says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _jit, _scalar, fastmath, simulate, vectors
from .. import quaternion as quat
from .._validation import FloatArray, check_quaternions
from ..filters import FilterParams, fuse
from ..stateful import make_stateful

__all__ = [
    "ALPHA_GRID",
    "fast_arccos",
    "gyro_update_order",
    "hand_run",
    "largest_step",
    "nan_ranges",
    "rotor_continuity",
    "section31_sweep",
    "sign_jumps",
]

#: The rotation axis of the paper's Figs. 1, 3 and 4, ∝ (1, 2, 3).
AXIS_123 = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
#: Candidate α of the complementary filter (the paper searched α experimentally).
ALPHA_GRID = (0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.93, 0.95, 0.97, 0.99)


# ------------------------------------------------------------------------------- measures

def _finite_rows(q: FloatArray) -> FloatArray:
    q = check_quaternions(q, "q")
    if q.ndim != 2:
        raise ValueError(f"q must have shape (N, 4), got shape {q.shape}")
    return q[np.isfinite(q).all(axis=1)]


def sign_jumps(q: Any) -> int:
    """Number of double-cover jumps: consecutive finite samples whose dot product is negative.

    Parameters
    ----------
    q : array_like, shape (N, 4)
        A time series of quaternions; NaN rows are skipped (the next finite row is compared with
        the last finite one).

    Returns
    -------
    int
        How often the series switches hemisphere, i.e. ``q_i · q_{i-1} < 0``.
    """
    f = _finite_rows(q)
    return int(np.count_nonzero(np.sum(f[1:] * f[:-1], axis=1) < 0.0))


def largest_step(q: Any) -> float:
    """Largest Euclidean distance ``|q_i − q_{i−1}|`` between consecutive finite samples.

    Parameters
    ----------
    q : array_like, shape (N, 4)
        A time series of quaternions; NaN rows are skipped.

    Returns
    -------
    float
        0 for fewer than two finite rows. A double-cover jump gives about 2.
    """
    f = _finite_rows(q)
    if f.shape[0] < 2:
        return 0.0
    return float(np.max(np.linalg.norm(np.diff(f, axis=0), axis=1)))


def nan_ranges(x: Any, mask: Any) -> list[tuple[float, float]]:
    """The ranges ``[(x_first, x_last), …]`` of the runs of consecutive ``True`` in ``mask``.

    Parameters
    ----------
    x : array_like, shape (N,)
        The abscissa (e.g. the sweep angle, degrees).
    mask : array_like of bool, shape (N,)

    Returns
    -------
    list of (float, float)
        First and last ``x`` of each run, in order.

    Raises
    ------
    ValueError
        If ``x`` and ``mask`` are not 1-D of the same shape.
    """
    x = np.asarray(x, dtype=float)
    m = np.asarray(mask, dtype=bool)
    if x.shape != m.shape or x.ndim != 1:
        raise ValueError(f"x and mask must be 1-D of the same shape, got {x.shape} and {m.shape}")
    edges = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return [(float(x[s]), float(x[e])) for s, e in zip(starts, ends, strict=True)]


def _signed_match(q: FloatArray, ref: FloatArray) -> tuple[float, int]:
    """``min_s max_i |q_i − s ref_i|`` over one global sign ``s``, and that sign."""
    ok = np.isfinite(q).all(axis=1)
    errs = {s: float(np.max(np.abs(q[ok] - s * ref[ok]))) for s in (1, -1)}
    best = min(errs, key=errs.__getitem__)
    return errs[best], best


def _check_count(n: Any, name: str, minimum: int) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(n).__name__}")
    if n < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {n}")
    return int(n)


def _deg(x: Any) -> Any:
    return np.degrees(x)


def _rms(x: FloatArray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x)))


# ----------------------------------------------------------------------- Figs. 1, 3 and 4

@dataclass(frozen=True)
class RotorContinuity:
    """Figs. 1, 3, 4: rotors about n ∝ (1, 2, 3) for θ ∈ [−2π, 2π].

    ``continuous`` is eq. (1) itself; ``canonical`` the same rotations with ``w >= 0``, as a
    rotor computed from a rotation matrix (DCM) has; ``close``/``far`` the stateful rotor of
    the canonical series started from ``q̂_0 = ±q_1``.
    """

    theta: FloatArray
    continuous: FloatArray
    canonical: FloatArray
    close: FloatArray
    far: FloatArray
    metrics: dict[str, Any]


def rotor_continuity(n: int = 1441) -> RotorContinuity:
    """Compute Figs. 1, 3 and 4 with ``n`` angles θ from −2π to 2π about n ∝ (1, 2, 3).

    Parameters
    ----------
    n : int, >= 3
        Number of angles (1441: steps of 0.5°).

    Returns
    -------
    RotorContinuity
        Arrays ``(n, 4)`` and ``metrics``: sign jumps and largest neighbour step of each series,
        the angles (degrees) of the w ≥ 0 form's jumps, how far the stateful rotors are from
        eq. (1) and from each other.
    """
    n = _check_count(n, "n", 3)
    theta = np.linspace(-2 * np.pi, 2 * np.pi, n)
    continuous = simulate.rotation_about(AXIS_123, theta)
    canonical = quat.quaternion_from_matrix(quat.matrix_from_quaternion(continuous))
    close = make_stateful(canonical, initial=canonical[0])
    far = make_stateful(canonical, initial=-canonical[0])
    jump_at = np.flatnonzero(np.sum(canonical[1:] * canonical[:-1], axis=1) < 0.0)
    close_err, close_sign = _signed_match(close, continuous)
    m = {
        "n": n,
        "continuous_jumps": sign_jumps(continuous),
        "continuous_largest_step": largest_step(continuous),
        "canonical_jumps": sign_jumps(canonical),
        "canonical_largest_step": largest_step(canonical),
        "canonical_jump_theta_deg": [float(_deg(0.5 * (theta[i] + theta[i + 1]))) for i in jump_at],
        "close_jumps": sign_jumps(close),
        "far_jumps": sign_jumps(far),
        "close_largest_step": largest_step(close),
        "far_largest_step": largest_step(far),
        "far_plus_close_max": float(np.max(np.abs(far + close))),
        "close_vs_eq1_max": close_err,
        "close_vs_eq1_sign": close_sign,
        "close_ends_distance": float(np.linalg.norm(close[-1] - close[0])),
    }
    return RotorContinuity(theta, continuous, canonical, close, far, m)


# ----------------------------------------------------------------------------------- Fig. 6

@dataclass(frozen=True)
class FastArccos:
    """Fig. 6: eq. (19) against ``2 arccos(w)`` on a grid of ``w``, with the best β."""

    w: FloatArray
    exact: FloatArray
    approx: FloatArray
    approx_best: FloatArray
    metrics: dict[str, Any]


def _max_error(w: FloatArray, exact: FloatArray, beta: float) -> float:
    return float(np.max(np.abs(fastmath.rotation_angle(w, beta=beta) - exact)))


def _golden_min(f: Any, lo: float, hi: float, tol: float = 1e-9) -> float:
    """Minimiser of a unimodal ``f`` on ``[lo, hi]`` (golden-section search)."""
    g = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


def fast_arccos(n: int = 20001, beta: float = fastmath.BETA) -> FastArccos:
    """Compute Fig. 6 on ``n`` values of ``w ∈ [−1, 1]``; find the β minimising the max error.

    For each ``w`` the error of eq. (19) is affine in β, so the maximum error is convex in β and
    a golden-section search finds its minimum.

    Parameters
    ----------
    n : int, >= 3
        Number of ``w`` values, evenly spaced.
    beta : float
        The β to evaluate (the paper's 0.351 by default).

    Returns
    -------
    FastArccos
        The grid, both angles (rad) and ``metrics``: the max error (degrees) and where, the
        minimax β and its max error.
    """
    n = _check_count(n, "n", 3)
    w = np.linspace(-1.0, 1.0, n)
    exact = 2.0 * np.arccos(w)
    approx = fastmath.rotation_angle(w, beta=beta)
    err = approx - exact
    i = int(np.argmax(np.abs(err)))
    best = _golden_min(lambda b: _max_error(w, exact, b), 0.0, 1.0)
    approx_best = fastmath.rotation_angle(w, beta=best)
    m = {
        "n": n,
        "beta": float(beta),
        "max_error_deg": float(_deg(np.abs(err[i]))),
        "max_error_at_w": float(w[i]),
        "beta_best": float(best),
        "max_error_best_deg": float(_deg(_max_error(w, exact, best))),
    }
    return FastArccos(w, exact, approx, approx_best, m)


# ------------------------------------------------------------------------------ Figs. 7–9

@dataclass(frozen=True)
class Sweep:
    """Figs. 7–9: the Section 3.1 sweep through DCM, FQA and SAAM, stateless and stateful.

    ``stateless[name]``/``stateful[name]`` are ``(N, 4)``; ``saam_flipped`` is SAAM fed the
    accelerometer with the opposite sign convention (gravity, −up, instead of specific force).
    ``saam_families`` holds SAAM over every heading ``heading_deg`` with the sensor level
    (``upright_*``) and upside-down (``upside_down_*``), under both conventions
    (``*_specific_force``, ``*_gravity``): where SAAM becomes 0/0 under each.
    """

    theta_deg: FloatArray
    truth: FloatArray
    stateless: dict[str, FloatArray]
    stateful: dict[str, FloatArray]
    saam_flipped: FloatArray
    heading_deg: FloatArray
    saam_families: dict[str, FloatArray]
    metrics: dict[str, Any] = field(default_factory=dict)


METHODS = {"dcm": vectors.dcm, "fqa": vectors.fqa, "saam": vectors.saam}


def _nan_summary(x: FloatArray, q: FloatArray) -> dict[str, Any]:
    bad = ~np.isfinite(q).all(axis=1)
    return {"nan_count": int(bad.sum()), "nan_ranges_deg": nan_ranges(x, bad)}


def section31_sweep(n: int = 1441, n_heading: int = 361) -> Sweep:
    """Compute Figs. 7–9 on the Section 3.1 sweep, and where SAAM is singular under each sign.

    Parameters
    ----------
    n : int, >= 3
        Samples of :func:`rotorfusion.simulate.axis_sweep` (θ from −360° to 360°).
    n_heading : int, >= 3
        Headings from −180° to 180° of the level and upside-down SAAM check.

    Returns
    -------
    Sweep
        The rotors of every method (sensor-to-ENU) and ``metrics``: per method the sign jumps,
        the largest neighbour step, the max error to the truth (degrees), the 0/0 samples and
        their θ ranges; for SAAM the same under the gravity (−up) convention.
    """
    n = _check_count(n, "n", 3)
    n_heading = _check_count(n_heading, "n_heading", 3)
    theta, truth = simulate.axis_sweep(n)
    rec = simulate.imu_from_trajectory(truth, 100.0)  # rate only matters for gyr (unused)
    stateless = {name: f(rec.acc, rec.mag) for name, f in METHODS.items()}
    stateful = {name: make_stateful(q, initial=IDENTITY) for name, q in stateless.items()}
    flipped = vectors.saam(-rec.acc, rec.mag)
    m: dict[str, Any] = {"n": n}
    for name in METHODS:
        for kind, q in (("stateless", stateless[name]), ("stateful", stateful[name])):
            ok = np.isfinite(q).all(axis=1)
            m[f"{name}_{kind}_jumps"] = sign_jumps(q)
            m[f"{name}_{kind}_largest_step"] = largest_step(q)
            m[f"{name}_{kind}_max_error_deg"] = float(_deg(np.max(
                quat.angle_between(q[ok], truth[ok])))) if ok.any() else float("nan")
        m[f"{name}_stateful_vs_truth_max"], m[f"{name}_stateful_vs_truth_sign"] = _signed_match(
            stateful[name], truth)
        m.update({f"{name}_{k}": v for k, v in _nan_summary(theta, stateless[name]).items()})
    m["dcm_fqa_max_difference"] = float(np.nanmax(np.abs(stateless["dcm"] - stateless["fqa"])))
    m["dcm_fqa_stateful_max_difference"] = float(np.nanmax(np.abs(stateful["dcm"] - stateful["fqa"])))
    m.update({f"saam_flipped_{k}": v for k, v in _nan_summary(theta, flipped).items()})
    # where the sensor's z axis points up (+up convention) or down (−up) along the sweep
    z_up = quat.rotate(truth, [0.0, 0.0, 1.0])[:, 2]
    m["sweep_min_z_up"] = float(np.min(z_up))
    sing = ~np.isfinite(stateless["saam"]).all(axis=1)
    m["saam_singular_min_z_up"] = float(np.min(z_up[sing])) if sing.any() else float("nan")
    # sensor level (z up) and upside-down (z down), every heading, under both conventions
    heading = np.linspace(-180.0, 180.0, n_heading)
    families = {}
    for family, base in (("upright", IDENTITY), ("upside_down", np.array([0.0, 1.0, 0.0, 0.0]))):
        qf = quat.multiply(simulate.rotation_about([0.0, 0.0, 1.0], np.radians(heading)), base)
        rf_ = simulate.imu_from_trajectory(qf, 100.0)
        for conv, sign in (("specific_force", 1.0), ("gravity", -1.0)):
            q = vectors.saam(sign * rf_.acc, rf_.mag)
            families[f"{family}_{conv}"] = q
            bad = ~np.isfinite(q).all(axis=1)
            m[f"saam_{family}_{conv}_nan_count"] = int(bad.sum())
            m[f"saam_{family}_{conv}_nan_ranges_deg"] = nan_ranges(heading, bad)
            x_axis = quat.rotate(qf[bad], [1.0, 0.0, 0.0])  # ENU
            m[f"saam_{family}_{conv}_nan_x_azimuth_deg"] = [
                float(np.degrees(np.arctan2(x[0], x[1])) % 360.0) for x in x_axis[:3]]
            ok = ~bad
            m[f"saam_{family}_{conv}_max_error_deg"] = float(_deg(np.max(
                quat.angle_between(q[ok], qf[ok])))) if ok.any() else float("nan")
    m["heading_n"] = n_heading
    return Sweep(theta, truth, stateless, stateful, flipped, heading, families, m)


# ----------------------------------------------------------------------------- Figs. 11–13

@dataclass(frozen=True)
class HandRun:
    """Figs. 11–13: the hand experiment, simulated, through every estimate of the paper.

    ``series`` maps a name (``q_rs``, ``q_rs_stateful``, ``gyro``, ``cf_stateless``,
    ``cf_stateful``) to ``(N, 4)`` sensor-to-ENU quaternions; ``search`` lists ``(α, RMSE°)`` of
    the α search on the tuning recording.
    """

    time: FloatArray
    truth: FloatArray
    gyr: FloatArray
    acc: FloatArray
    mag: FloatArray
    series: dict[str, FloatArray]
    search: list[tuple[float, float]]
    metrics: dict[str, Any]


def _orientation_rmse(q: FloatArray, truth: FloatArray) -> float:
    return _rms(_deg(quat.angle_between(q, truth)))


def hand_run(rate: float = 10.0, *, alphas: tuple[float, ...] = ALPHA_GRID,
                    seed: int = 0, tune_seed: int = 1) -> HandRun:
    """Simulate Section 3.2 (MPU9250-like noise and bias) and run the paper's estimates on it.

    α is chosen on a second recording (noise seed ``tune_seed``) as the grid value with the
    smallest orientation RMSE of the stateful filter, then used on the recording ``seed``.

    Parameters
    ----------
    rate : float
        Sampling rate, Hz (the paper: 10 Hz).
    alphas : tuple of float
        Candidate α, each in [0, 1].
    seed, tune_seed : int
        Noise seeds of the evaluated and of the tuning recording.

    Returns
    -------
    HandRun
        The simulated data (rad/s, m/s², µT), the truth and every estimate (sensor-to-ENU), the
        search and ``metrics``: per estimate the RMSE and max error (degrees) of the angle of
        eq. (19) (on w as output and on the exactly normalised w), of the orientation, the
        largest deviation of the norm from 1, and the sign jumps.
    """
    if not alphas:
        raise ValueError("alphas must hold at least one α")
    truth = simulate.hand_experiment(rate)
    noise = simulate.SensorNoise.mpu9250(rate)
    tune = simulate.imu_from_trajectory(truth, rate, noise=noise, seed=tune_seed)
    search = []
    for a in alphas:
        res = fuse(tune.gyr, tune.acc, tune.mag, rate=rate, params=FilterParams.paper(alpha=a))
        search.append((float(a), _orientation_rmse(res.quat, truth)))
    alpha = min(search, key=lambda r: r[1])[0]
    rec = simulate.imu_from_trajectory(truth, rate, noise=noise, seed=seed)
    q_rs = vectors.dcm(rec.acc, rec.mag)
    series = {
        "q_rs": q_rs,
        "q_rs_stateful": make_stateful(q_rs, initial=IDENTITY),
        "gyro": fuse(rec.gyr, rec.acc, rec.mag, rate=rate,
                     params=FilterParams.paper(alpha=1.0)).quat,
        "cf_stateless": fuse(rec.gyr, rec.acc, rec.mag, rate=rate,
                             params=FilterParams.paper(alpha=alpha, stateful=False)).quat,
        "cf_stateful": fuse(rec.gyr, rec.acc, rec.mag, rate=rate,
                            params=FilterParams.paper(alpha=alpha)).quat,
    }
    true_angle = _deg(2.0 * np.arccos(np.clip(truth[:, 0], -1.0, 1.0)))
    m: dict[str, Any] = {"rate": float(rate), "n": int(truth.shape[0]), "alpha": float(alpha),
                         "seed": seed, "tune_seed": tune_seed}
    for name, q in series.items():
        # eq. (19) on w as the filter outputs it, and on w of the exactly normalised rotor
        norm = np.linalg.norm(q, axis=1)
        angle_err = _deg(fastmath.rotation_angle(q[:, 0])) - true_angle
        unit_err = _deg(fastmath.rotation_angle(q[:, 0] / norm)) - true_angle
        orient = _deg(quat.angle_between(q, truth))
        m[f"{name}_norm_max_deviation"] = float(np.nanmax(np.abs(norm - 1.0)))
        m[f"{name}_angle_rmse_deg"] = _rms(angle_err)
        m[f"{name}_angle_max_deg"] = float(np.nanmax(np.abs(angle_err)))
        m[f"{name}_unit_angle_rmse_deg"] = _rms(unit_err)
        m[f"{name}_unit_angle_max_deg"] = float(np.nanmax(np.abs(unit_err)))
        m[f"{name}_orientation_rmse_deg"] = _rms(orient)
        m[f"{name}_orientation_max_deg"] = float(np.nanmax(orient))
        m[f"{name}_jumps"] = sign_jumps(q)
    return HandRun(rec.timestamps, truth, rec.gyr, rec.acc, rec.mag, series, search, m)


# --------------------------------------------------------------- the gyro-update correction

@dataclass(frozen=True)
class GyroOrder:
    """Pure gyro integration with eq. (14) as printed (``q_ω ⊗ q``) and with ``q ⊗ q_ω``."""

    time: FloatArray
    error_left_deg: FloatArray
    error_right_deg: FloatArray
    error_library_deg: FloatArray
    metrics: dict[str, Any]


_qmul_py = _jit.rebuild(_scalar.qmul)


def integrate(q0: Any, gyr: Any, dt: float, *, left: bool) -> FloatArray:
    """Integrate body rates with exact rotors, ``q_i = q_{i−1} ⊗ r_i`` or ``r_i ⊗ q_{i−1}``.

    Parameters
    ----------
    q0 : array_like (4,)
        Orientation before the first rate sample.
    gyr : array_like (N, 3)
        Body-frame rates, rad/s; sample ``i`` acts over the interval ending at step ``i``.
    dt : float
        Time step, s.
    left : bool
        True: eq. (14) as printed, the rotor on the left (right for earth-frame rates only);
        False: the rotor on the right, correct for body-frame gyroscope rates.

    Returns
    -------
    ndarray (N + 1, 4)
        ``q0`` followed by the integrated orientations.
    """
    rotors = quat.quaternion_from_rotation_vector(np.asarray(gyr, dtype=float) * dt)
    out = np.empty((rotors.shape[0] + 1, 4))
    out[0] = quat.normalize(q0)
    q = tuple(out[0])
    for i, r in enumerate(rotors, start=1):
        q = _qmul_py(*r, *q) if left else _qmul_py(*q, *r)
        out[i] = q
    return out


def _first_time(t: FloatArray, mask: FloatArray) -> float:
    return float(t[np.argmax(mask)]) if mask.any() else float("nan")


def gyro_update_order(duration: float = 60.0, rate: float = 100.0, seed: int = 0) -> GyroOrder:
    """Integration error of the two product orders on ``random_motion`` (changing axes).

    The library's own filter (``FilterParams.paper(alpha=1.0)``: pure integration with the
    first-order rotor) is computed beside them. The same comparison on the hand experiment
    shows why the paper's test could not tell the orders apart: each of its turns keeps one axis
    and starts from the identity attitude (the first ends after a full 360°), so there every
    rotor commutes with the state.

    Parameters
    ----------
    duration : float
        Length of the random motion, s.
    rate : float
        Sampling rate, Hz.
    seed : int
        Seed of :func:`rotorfusion.simulate.random_motion`.

    Returns
    -------
    GyroOrder
        Orientation errors over time (degrees) and ``metrics``: max and final errors, when the
        left product first exceeds 1° and 10° (s), the hand-experiment errors.
    """
    truth = simulate.random_motion(duration, rate, seed=seed)
    rec = simulate.imu_from_trajectory(truth, rate)
    dt = 1.0 / rate
    left = integrate(truth[0], rec.gyr[1:], dt, left=True)
    right = integrate(truth[0], rec.gyr[1:], dt, left=False)
    lib = np.vstack([truth[:1], fuse(rec.gyr[1:], rec.acc[1:], rec.mag[1:], rate=rate, q0=truth[0],
                                     params=FilterParams.paper(alpha=1.0)).quat])
    e_left = _deg(quat.angle_between(left, truth))
    e_right = _deg(quat.angle_between(right, truth))
    e_lib = _deg(quat.angle_between(lib, truth))
    hand = simulate.hand_experiment(rate)
    hrec = simulate.imu_from_trajectory(hand, rate)
    h_left = _deg(quat.angle_between(integrate(hand[0], hrec.gyr[1:], dt, left=True), hand))
    h_right = _deg(quat.angle_between(integrate(hand[0], hrec.gyr[1:], dt, left=False), hand))
    m = {
        "duration_s": float(duration), "rate": float(rate), "seed": seed,
        "left_max_deg": float(e_left.max()), "left_final_deg": float(e_left[-1]),
        "right_max_deg": float(e_right.max()), "right_final_deg": float(e_right[-1]),
        "library_max_deg": float(e_lib.max()),
        "left_time_to_1deg_s": _first_time(rec.timestamps, e_left > 1.0),
        "left_time_to_10deg_s": _first_time(rec.timestamps, e_left > 10.0),
        "hand_left_max_deg": float(h_left.max()), "hand_right_max_deg": float(h_right.max()),
    }
    return GyroOrder(rec.timestamps, e_left, e_right, e_lib, m)

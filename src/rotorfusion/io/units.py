"""Units and clocks found from the data, so that a wrong unit never gives a quiet wrong answer.

A recording's numbers say their units more reliably than a missing column suffix:

* accelerometer: the median ``|acc|`` is ≈ 1 in g, ≈ 1000 in mg, ≈ 9.81 in m/s²;
* magnetometer: the earth field is 25–65 µT, 0.25–0.65 G, 250–650 mG, 25,000–65,000 nT;
* time: the median step must give a sampling rate between 1 Hz and 10 kHz;
* gyroscope (and the time again): the rotation the gyro integrates over a short window must
  turn the measured gravity (and field) direction as the accelerometer (magnetometer) sees it
  turn. Read in the wrong unit it turns 57.3× too far (deg/s as rad/s) or 57.3× too little; a
  time in ms read as s integrates 1000× too far.

:func:`detect_units` applies these checks. A unit given by the user always wins; a unit stated
by a column name is kept unless the data clearly contradict it (then :class:`UnitError`); an
unstated unit is taken from the data when the evidence is clear (with a note that says so) and
refused with :class:`UnitError`, naming the option to pass, when it is not.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .columns import ACC_UNITS, GYR_UNITS, MAG_UNITS, TIME_UNITS

__all__ = ["MAX_RATE_HZ", "MIN_RATE_HZ", "UnitError", "UnitReport", "acc_unit_from_norm",
           "detect_units", "gyro_mismatch", "mag_unit_from_norm", "time_units_from_steps"]

#: Plausible sampling rates, Hz: a time unit whose median step falls outside is not the unit.
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 10_000.0

# median |acc| of each unit: about g, within a factor 2 (free fall and shocks are rare)
_ACC_BANDS = {"m/s2": (4.9, 19.6), "g": (0.5, 2.0), "mg": (500.0, 2000.0)}
# median |mag|: the earth field (25–65 µT) within a factor 2, bands that do not overlap
_MAG_BANDS = {"uT": (12.0, 100.0), "G": (0.12, 1.0), "mG": (120.0, 1000.0), "nT": (12_000.0, 100_000.0)}
_SAMPLE_ROWS = 50_000  # rows used for the medians (evenly spread: a median to ~0.5 %)
_WINDOW = 25  # samples per window of the gyro check
_MAX_WINDOWS = 3000
_MOVE_DEG = 2.0  # a window counts when a direction turns (or should turn) this far
_MIN_WINDOWS = 5


class UnitError(ValueError):
    """The units (or the clock) of a recording cannot be told from its data: pass them.

    The message names the option (``--gyr-unit`` on the command line, ``gyr_unit=`` in Python).
    """


@dataclass(frozen=True)
class UnitReport:
    """The units found for a recording, and what was noticed on the way.

    Attributes
    ----------
    units : dict
        ``{"gyr": ..., "acc": ..., "mag": ..., "time": ...}``: keys of ``GYR_UNITS``,
        ``ACC_UNITS``, ``MAG_UNITS`` (None without a magnetometer, or when its norm fits no
        unit and it is used as read) and ``TIME_UNITS`` (None without a time column).
    notes : tuple of str
        One line per unit taken from the data that converts something, e.g. ``gyro looks like
        deg/s (…); converting — pass --gyr-unit to silence``.
    """

    units: dict[str, str | None]
    notes: tuple[str, ...]


def _rows(n: int) -> np.ndarray:
    return np.linspace(0, n - 1, min(n, _SAMPLE_ROWS)).astype(np.int64) if n else np.zeros(0, np.int64)


def _median_norm(v: np.ndarray) -> float:
    sub = np.asarray(v, dtype=float)[_rows(len(v))]
    with np.errstate(over="ignore", invalid="ignore"):
        norms = np.sqrt(np.sum(sub * sub, axis=1))
    norms = norms[np.isfinite(norms)]
    return float(np.median(norms)) if norms.size else math.nan


def _fmt(x: float) -> str:
    return f"{x:.3g}" if math.isfinite(x) else str(x)


def acc_unit_from_norm(median_norm: float) -> str | None:
    """The accelerometer unit whose gravity fits a median ``|acc|``, or None.

    >>> acc_unit_from_norm(9.7), acc_unit_from_norm(1.02), acc_unit_from_norm(0.2)
    ('m/s2', 'g', None)
    """
    return next((u for u, (lo, hi) in _ACC_BANDS.items() if lo <= median_norm <= hi), None)


def mag_unit_from_norm(median_norm: float) -> str | None:
    """The magnetometer unit whose earth field (25–65 µT) fits a median ``|mag|``, or None.

    >>> mag_unit_from_norm(48.0), mag_unit_from_norm(0.48), mag_unit_from_norm(48_000.0)
    ('uT', 'G', 'nT')
    """
    return next((u for u, (lo, hi) in _MAG_BANDS.items() if lo <= median_norm <= hi), None)


def time_units_from_steps(t: np.ndarray) -> tuple[float, list[str]]:
    """The median positive step of a time column as read and the units it is plausible in.

    A unit is plausible when the median step gives a sampling rate in
    [:data:`MIN_RATE_HZ`, :data:`MAX_RATE_HZ`].

    >>> time_units_from_steps(np.arange(5) * 1e7)
    (10000000.0, ['ns'])
    """
    t = np.asarray(t, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        steps = np.diff(t[np.isfinite(t)])
    steps = steps[steps > 0]
    if not steps.size:
        return math.nan, []
    with np.errstate(over="ignore"):  # (the mean of two steps near the float range: inf)
        med = float(np.median(steps))
    # a step that underflows to 0 s in a unit (a subnormal step read as ns): an infinite rate
    return med, [u for u, f in TIME_UNITS.items()
                 if med * f > 0 and MIN_RATE_HZ <= 1.0 / (med * f) <= MAX_RATE_HZ]


def _unit_rows(v: np.ndarray, med: float) -> tuple[np.ndarray, np.ndarray]:
    """Directions of the rows ``v`` and whether each is usable (finite, norm near ``med``)."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        n = np.sqrt(np.sum(v * v, axis=-1))
        ok = np.isfinite(n) & (np.abs(n - med) < 0.15 * med)
        return v / np.where(ok, n, 1.0)[..., None], ok


def _rotate(v: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Rodrigues: ``v`` turned by the rotation vectors ``phi`` (rows)."""
    with np.errstate(over="ignore", invalid="ignore"):
        angle = np.linalg.norm(phi, axis=-1, keepdims=True)
        k = np.divide(phi, angle, out=np.zeros_like(phi), where=angle > 0)
        c, s = np.cos(angle), np.sin(angle)
        return v * c + np.cross(k, v) * s + k * np.sum(k * v, axis=-1, keepdims=True) * (1 - c)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def gyro_mismatch(gyr: Any, refs: list[Any], dt: Any, factor: float,
                  medians: list[float] | None = None) -> tuple[float, int]:
    """How badly the gyro, scaled by ``factor``, explains the turning of reference directions.

    Over windows of 25 samples, the rotation the gyro integrates (``Σ factor·ω·dt``, body
    frame) predicts where an earth-fixed direction seen at the window's start (gravity from the
    accelerometer, the field from the magnetometer) is seen at its end: turned by the inverse
    rotation. The score is the median over the windows where the direction turns (or is
    predicted to turn) more than 2° of the angle between prediction and measurement divided by
    that turn: ≈ 0.1–0.3 in the right unit, ≈ 1 or more in a wrong one.

    Parameters
    ----------
    gyr : array_like (N, 3)
        Angular rate as read (any unit).
    refs : list of array_like (N, 3)
        Accelerometer and/or magnetometer readings (any unit; only directions are used).
    dt : array_like (N,)
        Step of each sample as read (``dt[i] = t[i] − t[i−1]``), any unit.
    factor : float
        The unit hypothesis: ``gyr * dt * factor`` must be in rad.
    medians : list of float, optional
        The median norms of ``refs``, when known (they are the same for every hypothesis).

    Returns
    -------
    score : float
        NaN when no window counts.
    windows : int
        How many windows counted.
    """
    g = np.asarray(gyr, dtype=float)
    d = np.asarray(dt, dtype=float)
    n = len(g)
    w = max(2, min(_WINDOW, n // 8))  # (shorter windows for a short recording)
    if n < 2 * w:
        return math.nan, 0
    stride = max(w, (n - w) // _MAX_WINDOWS)
    starts = np.arange(0, n - w, stride)
    idx = starts[:, None] + np.arange(1, w + 1)
    with np.errstate(over="ignore", invalid="ignore"):
        phi = np.sum(g[idx] * d[idx][..., None], axis=1) * factor
    phi_ok = np.all(np.isfinite(phi), axis=1)
    # more than two turns in a window: not a rotation the directions could follow (a wrong unit)
    wild = phi_ok & (np.linalg.norm(np.where(phi_ok[:, None], phi, 0.0), axis=1) > 4 * math.pi)
    ratios = []
    for i, ref in enumerate(refs):
        r = np.asarray(ref, dtype=float)
        med = _median_norm(r) if medians is None else medians[i]
        (a, ok_a), (b, ok_b) = _unit_rows(r[starts], med), _unit_rows(r[starts + w], med)
        use = ok_a & ok_b & phi_ok
        pred = _rotate(a, -phi)
        moved, predicted = _angle(a, b), _angle(a, pred)
        scale = np.maximum(moved, predicted)
        use &= (scale > math.radians(_MOVE_DEG)) | wild
        ratios.append(np.where(wild, 10.0, _angle(pred, b) / np.where(scale > 0, scale, 1.0))[use])
    r = np.concatenate(ratios) if ratios else np.zeros(0)
    return (float(np.median(r)) if r.size else math.nan), int(r.size)


def _flag(q: str) -> str:
    return f"--{q}-unit (Python: {q}_unit=)"


def detect_units(
    gyr: Any,
    acc: Any,
    mag: Any,
    time: Any,
    *,
    rate: float | None = None,
    given: dict[str, str | None] | None = None,
    stated: dict[str, str] | None = None,
) -> UnitReport:
    """Units of a recording's columns, from the user, the column names and the data.

    Parameters
    ----------
    gyr, acc : array_like (N, 3)
        The readings as in the file (unconverted).
    mag : array_like (N, 3) or None
        The magnetometer as in the file.
    time : array_like (N,) or None
        The time column as in the file; None when ``rate`` is given.
    rate : float, optional
        Sampling rate, Hz, when the rows are not timed.
    given : dict, optional
        Units the user gave (``{"gyr": "deg/s", ...}``; None entries are not given): used as
        they are.
    stated : dict, optional
        Units the column names state (``gyr_x_dps``): kept unless the data contradict them.

    Returns
    -------
    UnitReport

    Raises
    ------
    UnitError
        A unit the data cannot settle (a median ``|acc|`` that is no unit's gravity, a rotating
        gyro whose unit the directions do not tell, a time step that fits several units or
        none) or a stated unit the data contradict; the message names the option to pass.

    Examples
    --------
    >>> import rotorfusion as rf
    >>> sim = rf.simulate.imu_from_trajectory(rf.simulate.hand_experiment(100.0), 100.0)
    >>> rep = detect_units(np.degrees(sim.gyr), sim.acc / 9.80665, sim.mag, None, rate=100.0)
    >>> rep.units["gyr"], rep.units["acc"], rep.units["mag"]
    ('deg/s', 'g', 'uT')
    """
    given = {k: v for k, v in (given or {}).items() if v is not None}
    stated = dict(stated or {})
    units: dict[str, str | None] = {}
    notes: list[str] = []
    g = np.asarray(gyr, dtype=float)
    a = np.asarray(acc, dtype=float)
    m = None if mag is None else np.asarray(mag, dtype=float)

    # accelerometer: by the norm of gravity
    med_a = _median_norm(a)
    found_a = acc_unit_from_norm(med_a)
    if "acc" in given:
        units["acc"] = given["acc"]
    elif "acc" in stated:
        if found_a is not None and found_a != stated["acc"]:
            raise UnitError(f"acc: the column names say {stated['acc']}, but the median |acc| is "
                            f"{_fmt(med_a)}, gravity in {found_a}; pass {_flag('acc')}")
        units["acc"] = stated["acc"]
    elif found_a is None:
        raise UnitError(f"acc: the median |acc| is {_fmt(med_a)}, which is gravity in none of "
                        f"{', '.join(_ACC_BANDS)} (≈9.81, ≈1, ≈1000): gravity removed (linear "
                        f"acceleration), or raw counts? pass {_flag('acc')}")
    else:
        units["acc"] = found_a
        if found_a != "m/s2":
            notes.append(f"accelerometer looks like {found_a} (median |acc| {_fmt(med_a)}); "
                         f"converting — pass --acc-unit to silence")

    # magnetometer: by the norm of the earth field; a norm that fits no unit is used as read
    med_m: float | None = None
    if m is None:
        units["mag"] = None
    elif "mag" in given:
        units["mag"] = given["mag"]
    elif "mag" in stated:
        units["mag"] = stated["mag"]
    else:
        med_m = _median_norm(m)
        found_m = mag_unit_from_norm(med_m)
        units["mag"] = found_m
        if found_m is None:
            notes.append(f"magnetometer: the median |mag| is {_fmt(med_m)}, the earth field in "
                         f"none of µT, G, mG, nT; used as read (its direction is what counts) — "
                         f"pass --mag-unit to convert")
        elif found_m != "uT":
            notes.append(f"magnetometer looks like {found_m} (median |mag| {_fmt(med_m)}); "
                         f"converting — pass --mag-unit to silence")

    # time candidates, by the median step
    t_units: list[str | None]
    if time is None:
        t_units = [None]
        t_raw = None
    else:
        t_raw = np.asarray(time, dtype=float)
        med_t, plausible = time_units_from_steps(t_raw)
        if "time" in given:
            t_units = [given["time"]]
        elif "time" in stated:
            if plausible and stated["time"] not in plausible:
                raise UnitError(f"time: the column name says {stated['time']}, but the median step "
                                f"{_fmt(med_t)} {stated['time']} gives "
                                f"{_fmt(1 / (med_t * TIME_UNITS[stated['time']]))} Hz; in "
                                f"{' or '.join(plausible)} it is a plausible rate; pass "
                                f"{_flag('time')} or --rate")
            t_units = [stated["time"]]
        elif not plausible:
            raise UnitError(f"time: the median step {_fmt(med_t)} gives no sampling rate between "
                            f"{MIN_RATE_HZ:g} Hz and {MAX_RATE_HZ:g} Hz in s, ms, us or ns; pass "
                            f"{_flag('time')} or --rate")
        else:
            t_units = list(plausible)

    # gyroscope (and an ambiguous time): by the turning of gravity and the field
    g_units: list[str] = [str(given["gyr"])] if "gyr" in given else list(GYR_UNITS)
    if len(g_units) * len(t_units) > 1:
        if t_raw is None:
            dt = np.full(len(g), 1.0 / float(rate)) if rate else np.zeros(len(g))
        else:
            with np.errstate(invalid="ignore", over="ignore"):
                dt = np.diff(t_raw, prepend=np.nan)
            dt = np.where(np.isfinite(dt) & (dt > 0), dt, 0.0)
        refs = [a] + ([m] if m is not None else [])
        if m is not None and med_m is None:
            med_m = _median_norm(m)
        medians = [med_a] + ([med_m] if m is not None and med_m is not None else [])
        scores = {}
        for gu, tu in itertools.product(g_units, t_units):
            f = GYR_UNITS[gu] * (TIME_UNITS[tu] if tu is not None else 1.0)
            scores[(gu, tu)] = gyro_mismatch(g, refs, dt, f, medians)
        ranked = sorted((s, k) for k, (s, n) in scores.items() if n >= _MIN_WINDOWS and math.isfinite(s))
        best = ranked[0] if ranked else None
        clear = (best is not None and best[0] < 0.5
                 and all(s > max(0.7, 2.5 * best[0]) for s, k in ranked[1:]))
        if clear:
            gu, tu = best[1]  # type: ignore[index]
            if "gyr" in stated and gu != stated["gyr"]:
                raise UnitError(f"gyr: the column names say {stated['gyr']}, but the gyroscope "
                                f"turns the measured gravity/field directions as {gu} would "
                                f"(mismatch {best[0]:.2f} against "  # type: ignore[index]
                                f"{scores[(stated['gyr'], tu)][0]:.2f}); pass {_flag('gyr')}")
            others = ", ".join(f"{_fmt(s)} as {k[0]}" + (f" with {k[1]}" if len(t_units) > 1 else "")
                               for s, k in ranked[1:])
            if gu != "rad/s" and "gyr" not in stated and "gyr" not in given:
                notes.append(f"gyro looks like {gu} (it turns the measured gravity/field "
                             f"directions with a mismatch of {best[0]:.2f}, against {others}); "  # type: ignore[index]
                             f"converting — pass --gyr-unit to silence")
            if tu is not None and len(t_units) > 1:
                fits = ", ".join(map(str, t_units))
                notes.append(f"time looks like {tu} (the median step fits {fits}; the "
                             f"gyro/acc consistency picks {tu}); converting — pass --time-unit to "
                             f"silence")
            units["gyr"], units["time"] = gu, tu
        else:
            # too still to tell? then every reading integrates to nearly nothing
            f_max = max(GYR_UNITS[u] for u in g_units) * max(
                TIME_UNITS[u] if u is not None else 1.0 for u in t_units)
            rows = _rows(len(g))
            with np.errstate(invalid="ignore", over="ignore"):
                turn = np.linalg.norm(g[rows], axis=1) * dt[rows] * f_max * min(_WINDOW, len(g))
            turn = turn[np.isfinite(turn)]
            still = bool(turn.size) and float(np.quantile(turn, 0.95)) < math.radians(_MOVE_DEG)
            if len(t_units) > 1 and not (still and "gyr" in given):
                raise UnitError(f"time: the median step fits {', '.join(map(str, t_units))} (a rate "
                                f"between {MIN_RATE_HZ:g} Hz and {MAX_RATE_HZ:g} Hz in each) and the "
                                f"gyroscope does not tell which; pass {_flag('time')} or --rate")
            if still or "gyr" in stated or "gyr" in given:
                units["gyr"] = given.get("gyr", stated.get("gyr", "rad/s"))
                if still and "gyr" not in stated and "gyr" not in given:
                    notes.append("gyro: too little rotation to tell rad/s from deg/s; taken as "
                                 "rad/s — pass --gyr-unit to silence")
            else:
                detail = ("the gravity/field directions do not turn measurably" if best is None else
                          "neither unit explains how the gravity/field directions turn ("
                          + ", ".join(f"{_fmt(s)} as {k[0]}" for s, k in ranked) + ")")
                raise UnitError(f"gyr: cannot tell rad/s from deg/s: the gyroscope turns, but "
                                f"{detail}; pass {_flag('gyr')}")
            units["time"] = t_units[0]
    else:
        units["gyr"], units["time"] = g_units[0], t_units[0]
        if t_units[0] not in (None, "s") and "time" not in given and "time" not in stated:
            med_t = time_units_from_steps(t_raw)[0]  # type: ignore[arg-type]
            notes.append(f"time looks like {t_units[0]} (median step {_fmt(med_t)}: "
                         f"{_fmt(1 / (med_t * TIME_UNITS[t_units[0]]))} Hz); converting — pass "
                         f"--time-unit to silence")
    if units["time"] is not None and "time" not in given and "time" not in stated \
            and len(t_units) == 1 and t_units[0] != "s" and not any(n.startswith("time") for n in notes):
        med_t = time_units_from_steps(t_raw)[0]  # type: ignore[arg-type]
        notes.append(f"time looks like {units['time']} (median step {_fmt(med_t)}: "
                     f"{_fmt(1 / (med_t * TIME_UNITS[units['time']]))} Hz); converting — pass "
                     f"--time-unit to silence")
    for q, table in (("gyr", GYR_UNITS), ("acc", ACC_UNITS), ("mag", MAG_UNITS), ("time", TIME_UNITS)):
        u = units.get(q)
        if u is not None and u not in table:
            raise ValueError(f"{q}_unit must be one of {', '.join(table)}, got {u!r}")
    return UnitReport(units=units, notes=tuple(notes))

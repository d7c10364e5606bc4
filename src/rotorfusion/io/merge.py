"""Several files, one recording: per-sensor exports (phyphox, Sensor Logger) on one clock.

Phone apps write one file per sensor, each on its own clock and rate: phyphox ``Gyroscope.csv``
with ``"Time (s)","Gyroscope x (rad/s)",…``, ``Accelerometer.csv`` (``Acceleration x (m/s^2)``,
gravity included), ``Magnetometer.csv`` (``Magnetic field x (µT)``); Sensor Logger
``Gyroscope.csv``, ``TotalAcceleration.csv`` (gravity included), ``Accelerometer.csv`` (user
acceleration, gravity removed), ``Gravity.csv``, ``Magnetometer.csv``, with columns ``time``
(epoch ns), ``seconds_elapsed`` and ``z, y, x``. :func:`read_sensor_files` recognises each file's
sensor from its name or columns, and resamples the accelerometer and magnetometer onto the
gyroscope's clock by linear interpolation (gyroscope rows outside their span get NaN, which the
filter flags).
"""

from __future__ import annotations

import io
import os
import re
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .columns import _VECTOR_RE, MAG_UNITS, _normalise
from .csv import CsvError, _convert_chunk, _Source, held_rows
from .recording import Recording
from .text import choose_encoding, open_binary
from .units import UnitError, acc_unit_from_norm, detect_units, time_units_from_steps

__all__ = ["read_sensor_files", "sensor_of"]

_NAME_SENSORS = (
    ("uncalibrated", None),  # raw, before calibration: not used
    ("totalacceleration", "acc_total"), ("total_acceleration", "acc_total"),
    ("linearacceleration", "acc_linear"), ("linear_acceleration", "acc_linear"),
    ("gravity", "gravity"),
    ("gyro", "gyr"),
    ("accel", "acc"), ("acceleration", "acc"),
    ("magnet", "mag"), ("compass", "mag"),
)
_TIME_NAMES = ("time", "time_s", "timestamp", "t")


def sensor_of(name: str, columns: Sequence[str]) -> str | None:
    """The sensor of a per-sensor file, from its file name, else its column names.

    Returns ``"gyr"``, ``"acc"`` (gravity included, or not known), ``"acc_total"``,
    ``"acc_linear"`` (gravity removed), ``"gravity"``, ``"mag"`` or None (not a sensor used).

    >>> sensor_of("TotalAcceleration.csv", ["time", "seconds_elapsed", "z", "y", "x"])
    'acc_total'
    >>> sensor_of("data.csv", ["Time (s)", *(f"Gyroscope {a} (rad/s)" for a in "xyz")])
    'gyr'
    """
    stem = re.sub(r"[^a-z_]", "", Path(name).name.lower().split(".")[0].replace(" ", "_"))
    flat = stem.replace("_", "")
    for key, sensor in _NAME_SENSORS:
        if key.replace("_", "") in flat:
            return sensor
    norm = [_normalise(c) for c in columns]
    for q in ("gyr", "acc", "mag"):
        if sum(bool(_VECTOR_RE[q].match(n)) for n in norm) == 3:
            return q
    return None


def _axes(names: Sequence[str], quantity: str) -> tuple[tuple[int, int, int], str | None]:
    """The x, y, z columns (bare ``x,y,z`` in any order, or named) and the unit a name states."""
    norm = [_normalise(n) for n in names]
    bare = {a: [i for i, n in enumerate(norm) if n == a or (n.startswith(a + "_") and len(n) < 12
                and not _VECTOR_RE["gyr"].match(n))] for a in "xyz"}
    if all(len(v) == 1 for v in bare.values()):
        suffix = {norm[bare[a][0]][2:] for a in "xyz"} - {""}
        return (bare["x"][0], bare["y"][0], bare["z"][0]), (suffix.pop() if len(suffix) == 1 else None)
    q = "acc" if quantity in ("acc_total", "acc_linear", "gravity") else quantity
    found: dict[str, list[int]] = {a: [] for a in "xyz"}
    sfx: set[str] = set()
    for i, n in enumerate(norm):
        m = _VECTOR_RE[q].match(n)
        if m:
            found[m.group(1)].append(i)
            sfx.add(m.group(2) or "")
    if not all(len(v) == 1 for v in found.values()):
        raise ValueError(f"cannot find the x, y, z columns among {', '.join(map(repr, names))}")
    return (found["x"][0], found["y"][0], found["z"][0]), (sfx.pop() if len(sfx) == 1 else None)


def _read_table(name: str, blob: bytes | None, path: Path | None) -> tuple[list[str], np.ndarray]:
    """All columns of a small per-sensor CSV as floats (non-numeric columns as NaN)."""
    source: Any = io.BytesIO(blob) if blob is not None else path
    with open_binary(source) as (head, binary, _):
        encoding, bad = choose_encoding(head)
        if bad is not None:
            raise CsvError(name, bad, "is not UTF-8 text")
        src = _Source(io.TextIOWrapper(binary, encoding=encoding, newline=""), name, encoding)
        src.start(None, None)
        import csv

        d = src.layout.delimiter
        rows = [r for r in csv.reader(src.rows, delimiter=d, skipinitialspace=d == " ")
                if r and any(x.strip() for x in r)]
    n = len(src.names)
    if rows and len(rows[-1]) != n:
        rows = rows[:-1]  # a cut last line
    if not rows:
        raise CsvError(name, None, "no data rows")
    bad_rows = [i for i, r in enumerate(rows) if len(r) != n]
    if bad_rows:
        raise CsvError(name, None, f"row {bad_rows[0] + 1} has {len(rows[bad_rows[0]])} fields, but the "
                       f"header has {n}")
    numeric = []
    for j in range(n):
        try:
            float((rows[0][j].strip() or "nan").replace(",", ".") if src.layout.decimal == "," else
                  rows[0][j].strip() or "nan")
            numeric.append(j)
        except ValueError:
            pass
    data = np.full((len(rows), n), np.nan)
    data[:, numeric] = _convert_chunk(rows, list(range(1, len(rows) + 1)), numeric, src.names, name,
                                      src.layout.decimal)
    return src.names, data


def _time_column(names: Sequence[str]) -> int:
    norm = [_normalise(n) for n in names]
    for want in _TIME_NAMES:
        if want in norm:
            return norm.index(want)
    hits = [i for i, n in enumerate(norm) if n.startswith("time")]
    if hits:
        return hits[0]
    raise ValueError(f"no time column among {', '.join(map(repr, names))}")


def _members(source: Path | Sequence[Path]) -> list[tuple[str, bytes | None, Path | None]]:
    if isinstance(source, (str, os.PathLike)):
        p = Path(source)
        if p.is_dir():
            return [(str(f), None, f) for f in sorted(p.iterdir()) if f.is_file()
                    and f.suffix.lower() in (".csv", ".tsv", ".txt", ".gz")]
        if zipfile.is_zipfile(p):
            with zipfile.ZipFile(p) as z:
                return [(f"{p}:{m}", z.read(m), None) for m in sorted(z.namelist())
                        if not m.endswith("/") and m.lower().endswith((".csv", ".tsv", ".txt"))
                        and not Path(m).name.startswith(".")]
        raise ValueError(f"{p}: not a folder or a .zip of per-sensor files")
    return [(str(p), None, Path(p)) for p in source]


def read_sensor_files(
    source: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    *,
    no_mag: bool = False,
    gyr_unit: str | None = None,
    acc_unit: str | None = None,
    mag_unit: str | None = None,
    time_unit: str | None = None,
    **unused: Any,
) -> Recording:
    """One recording from per-sensor files: given one by one, a folder, or a ``.zip``.

    Parameters
    ----------
    source : path, or sequence of paths
        ``Gyroscope.csv``, an accelerometer file and optionally a magnetometer file; or a folder
        or ``.zip`` holding them (other files, e.g. ``Orientation.csv``, ``Location.csv``, are
        ignored). Needs a gyroscope and a gravity-including accelerometer (Sensor Logger:
        ``TotalAcceleration``, or ``Accelerometer`` + ``Gravity``).
    no_mag : bool, default False
        Ignore the magnetometer.
    gyr_unit, acc_unit, mag_unit, time_unit : str, optional
        As in :func:`rotorfusion.io.csv.read_csv`; by default from the names, else the data.
    **unused
        Column options of the single-file readers, which do not apply here (refused when set).

    Returns
    -------
    Recording
        On the gyroscope's clock: ``timestamps`` s, ``gyr`` rad/s, ``acc`` m/s² and ``mag`` µT
        interpolated linearly (NaN outside their time span); ``meta["files"]`` names the file of
        each sensor, ``meta["notes"]`` what was found.

    Raises
    ------
    ValueError
        No gyroscope or accelerometer file, a file that cannot be read, or units that the data
        cannot settle (:class:`~rotorfusion.io.units.UnitError`).
    """
    given = {k: v for k, v in unused.items() if v is not None and k not in ("progress", "frame")}
    if given:
        raise ValueError(f"the option(s) {', '.join(sorted(given))} do not apply to per-sensor files "
                         "(each file's columns are found by its sensor)")
    members = _members(source)  # type: ignore[arg-type]
    found: dict[str, tuple[str, np.ndarray, np.ndarray, str | None, str | None]] = {}
    ignored: list[str] = []
    for name, blob, path in members:
        names, data = _read_table(name, blob, path)
        sensor = sensor_of(name, names)
        if sensor is None or (sensor == "mag" and no_mag):
            ignored.append(Path(name.split(":")[-1]).name)
            continue
        if sensor in found:
            raise ValueError(f"two {sensor} files: {found[sensor][0]} and {name}")
        tc = _time_column(names)
        t_norm = _normalise(names[tc])
        t_stated = {"time_s": "s", "time_ms": "ms", "seconds_elapsed": "s"}.get(t_norm)
        idx, unit_sfx = _axes(names, sensor)
        found[sensor] = (name, data[:, tc], data[:, list(idx)], unit_sfx, t_stated)
    if "gyr" not in found:
        raise ValueError("no gyroscope file among " + ", ".join(n for n, _, _ in members))
    notes: list[str] = []
    if ignored:
        notes.append(f"ignored (not a sensor used): {', '.join(ignored)}")
    # the accelerometer with gravity
    acc_key: str | None = next((k for k in ("acc_total", "acc") if k in found), None)
    if acc_key == "acc" and "acc_total" not in found:
        med = float(np.nanmedian(np.linalg.norm(found["acc"][2], axis=1)))
        if acc_unit_from_norm(med) is None and acc_unit is None:
            if "gravity" in found:
                acc_key = "acc+gravity"
            else:
                raise UnitError(f"{found['acc'][0]}: the median |acc| is {med:.3g}: acceleration with "
                                "gravity removed (Sensor Logger's Accelerometer); add TotalAcceleration.csv "
                                "or Gravity.csv")
    if acc_key is None:
        raise ValueError("no accelerometer file with gravity (Accelerometer.csv, TotalAcceleration.csv) "
                         "among " + ", ".join(n for n, _, _ in members))
    # one clock: the gyroscope's; its unit from the names, the user, or its steps
    g_name, tg, g_raw, g_sfx, t_stated = found["gyr"]
    t_unit = time_unit or t_stated
    if t_unit is None:
        med, plausible = time_units_from_steps(tg)
        if len(plausible) != 1:
            raise UnitError(f"{g_name}: the time step {med:.6g} fits {' or '.join(plausible) or 'no unit'} "
                            "(1 Hz–10 kHz); pass --time-unit")
        t_unit = plausible[0]
        if t_unit != "s":
            notes.append(f"time looks like {t_unit} (median gyroscope step {med:.6g}); converting — pass "
                         "--time-unit to silence")
    from .columns import TIME_UNITS

    scale = TIME_UNITS[t_unit]
    t0 = float(np.nanmin(tg))

    def on_gyro_clock(key: str) -> np.ndarray:
        _, t, v, _, _ = found[key]
        order = np.argsort(t, kind="stable")
        t, v = (t[order] - t0) * scale, v[order]
        keep = np.concatenate(([True], np.diff(t) > 0)) & np.isfinite(t)
        t, v = t[keep], v[keep]
        tq = (tg - t0) * scale
        return np.column_stack([np.interp(tq, t, v[:, j], left=np.nan, right=np.nan) for j in range(3)])

    if acc_key == "acc+gravity":
        acc = on_gyro_clock("acc") + on_gyro_clock("gravity")
        acc_files = [found["acc"][0], found["gravity"][0]]
        notes.append("acceleration = Accelerometer + Gravity (Sensor Logger's user acceleration has "
                     "gravity removed)")
    else:
        acc = on_gyro_clock(acc_key)
        acc_files = [found[acc_key][0]]
    mag = on_gyro_clock("mag") if "mag" in found and not no_mag else None
    t_s = (tg - t0) * scale
    held = held_rows(t_s)
    a_sfx = found[acc_key.split("+")[0]][3] or ""
    stated = {k: v for k, v in (("gyr", {"rad_s": "rad/s", "deg_s": "deg/s"}.get(g_sfx or "")),
                                ("acc", {"m_s_2": "m/s2", "m_s2": "m/s2", "g": "g"}.get(a_sfx)))
              if v is not None}
    units = detect_units(g_raw, acc, mag, None if held.any() and (~held).sum() < 2 else
                         np.where(held, np.nan, t_s),
                         given={"gyr": gyr_unit, "acc": acc_unit, "mag": mag_unit, "time": "s"},
                         stated=stated)
    notes.extend(units.notes)
    from .columns import ACC_UNITS, GYR_UNITS

    u = units.units
    g = g_raw * GYR_UNITS[u["gyr"]]  # type: ignore[index]
    a = acc * ACC_UNITS[u["acc"]]  # type: ignore[index]
    m = None if mag is None else (mag if u["mag"] is None else mag * MAG_UNITS[u["mag"]])
    if held.any():
        notes.append(f"{int(held.sum())} gyroscope rows whose time does not advance: held (flagged)")
    files = {"gyr": g_name, "acc": acc_files, "mag": found["mag"][0] if mag is not None else None}
    return Recording(gyr=g, acc=a, mag=m, timestamps=t_s + t0 * scale, held=held if held.any() else None,
                     name=Path(str(source) if isinstance(source, (str, os.PathLike)) else g_name).stem,
                     meta={"source": str(source), "format": "per-sensor files", "files": files,
                           "units": {**u, "time": t_unit}, "notes": notes,
                           "lines": np.arange(1, len(g) + 1)})

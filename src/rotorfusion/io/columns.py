"""Column detection: which column of a header is which quantity, and the units its name states.

:func:`find_columns` is shared by :func:`rotorfusion.io.read_csv`, the multi-file reader and
the ``rotorfusion stream`` command; :func:`resolve_units` applies the units given or stated by
the names (the units found from the data are :mod:`rotorfusion.io.units`).

Column names are matched case-insensitively after every run of characters other than letters and
digits is turned into ``_`` (``"Gyro X (deg/s)"`` → ``gyro_x_deg_s``):

=========  ===========================================================================
quantity   names (``<axis>`` is x, y or z; an optional unit suffix may follow: ``_dps``)
=========  ===========================================================================
gyr        ``gyr_<axis>``, ``gyro_<axis>``, ``gyroscope_<axis>``, ``g<axis>``
acc        ``acc_<axis>``, ``accel_<axis>``, ``accelerometer_<axis>``, ``a<axis>``
mag        ``mag_<axis>``, ``magn_<axis>``, ``magnetometer_<axis>``, ``m<axis>``
time       ``time``, ``timestamp``, ``t`` (e.g. ``time_ms``)
reference  ``ref_qw`` … ``ref_qz`` (also ``ref_w``, ``opt_quat_w``, ``gt_qw``): a reference
           orientation, sensor-to-earth, scalar first
movement   ``movement``: 1/0 or true/false, the rows that count in an error metric
=========  ===========================================================================

The underscore between the name and the axis is optional (``gyrx``). A unit suffix the reader
knows sets the unit unless it is given explicitly: ``rad_s``, ``dps``/``deg_s`` (gyr), ``m_s2``,
``g``, ``mg`` (acc), ``ut``, ``nt``, ``gauss``, ``mg`` (mag), ``s``, ``ms``, ``us``, ``ns`` (time).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = [
    "ACC_UNITS",
    "GYR_UNITS",
    "MAG_UNITS",
    "STANDARD_GRAVITY",
    "TIME_UNITS",
    "Columns",
    "find_columns",
    "resolve_units",
]

STANDARD_GRAVITY = 9.80665

#: Gyroscope units → factor to rad/s.
GYR_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180.0}
#: Accelerometer units → factor to m/s².
ACC_UNITS = {"m/s2": 1.0, "g": STANDARD_GRAVITY, "mg": STANDARD_GRAVITY / 1000.0}
#: Magnetometer units → factor to µT.
MAG_UNITS = {"uT": 1.0, "nT": 1e-3, "G": 100.0, "mG": 0.1}
#: Time units → factor to s.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}

_AXES = "xyz"
_PREFIXES = {
    "gyr": "gyroscope|gyro|gyr|g",
    "acc": "accelerometer|acceleration|accel|acc|a",
    "mag": "magnetometer|magnetic_field|magn|mag|m",
}
_LOOKED_FOR = {
    "gyr": "gyr_x, gyro_x, gx",
    "acc": "acc_x, accel_x, ax",
    "mag": "mag_x, magn_x, mx",
    "time": "time, timestamp, t",
}
_VECTOR_RE = {k: re.compile(rf"^(?:{p})_?([xyz])(?:_(.*))?$") for k, p in _PREFIXES.items()}
_TIME_RE = re.compile(r"^(?:timestamp|time|t)(?:_(.*))?$")
_REF_RE = re.compile(r"^(?:ref|reference|opt|truth|gt)_?(?:quat|q)?_?([wxyz])$")
_MOVEMENT_RE = re.compile(r"^(?:movement|moving)$")

# unit suffixes (normalised spelling) → unit
_SUFFIX_UNITS = {
    "gyr": {"rad_s": "rad/s", "rads": "rad/s", "radps": "rad/s", "rad_per_s": "rad/s",
            "dps": "deg/s", "deg_s": "deg/s", "degs": "deg/s", "degps": "deg/s",
            "deg_per_s": "deg/s"},
    "acc": {"m_s2": "m/s2", "m_s_2": "m/s2", "ms2": "m/s2", "mps2": "m/s2", "m_s": "m/s2",
            "g": "g", "mg": "mg"},
    "mag": {"ut": "uT", "u_t": "uT", "microtesla": "uT", "nt": "nT", "nanotesla": "nT",
            "gauss": "G", "mg": "mG", "milligauss": "mG"},
    "time": {"s": "s", "sec": "s", "seconds": "s", "ms": "ms", "msec": "ms", "millis": "ms",
             "us": "us", "usec": "us", "micros": "us", "ns": "ns", "nsec": "ns", "nanos": "ns"},
}
_TRUE = {"1", "1.0", "true", "t", "yes", "y"}
_FALSE = {"0", "0.0", "false", "f", "no", "n"}

def _normalise(name: str) -> str:
    name = name.strip().lower().replace("µ", "u").replace("μ", "u")
    return re.sub(r"[^0-9a-z]+", "_", name).strip("_")


@dataclass(frozen=True)
class Columns:
    """Where each quantity is in a header: 0-based column indices.

    Attributes
    ----------
    names : tuple of str
        The header's column names, as written.
    gyr, acc : tuple of 3 int
        Columns of the x, y, z components.
    mag : tuple of 3 int or None
        None when the file has no magnetometer (6-axis).
    time : int or None
        The time column, if any.
    ref : tuple of 4 int or None
        Reference quaternion columns w, x, y, z.
    movement : int or None
        The movement mask column.
    suffix_units : dict
        Units that the chosen columns' name suffixes state, by quantity (``"gyr"``, ``"acc"``,
        ``"time"``), e.g. ``{"gyr": "deg/s"}`` for ``gyr_x_dps``.
    """

    names: tuple[str, ...]
    gyr: tuple[int, int, int]
    acc: tuple[int, int, int]
    mag: tuple[int, int, int] | None
    time: int | None
    ref: tuple[int, int, int, int] | None
    movement: int | None
    suffix_units: dict[str, str]


def _listing(names: Sequence[str]) -> str:
    return ", ".join(repr(n) for n in names) if names else "(none)"


def _explicit(names: Sequence[str], wanted: str | Sequence[str], what: str, count: int) -> tuple[int, ...]:
    items = [s.strip() for s in wanted.split(",")] if isinstance(wanted, str) else [str(s).strip()
                                                                                   for s in wanted]
    if len(items) != count:
        raise ValueError(f"{what} needs {count} column name{'s' if count > 1 else ''}, got "
                         f"{len(items)}: {_listing(items)}")
    folded = [n.strip().casefold() for n in names]
    out = []
    for item in items:
        hits = [i for i, n in enumerate(folded) if n == item.casefold()]
        if not hits and item.isdigit():  # a 0-based column index (a headerless file)
            if int(item) >= len(names):
                raise ValueError(f"{what}: column index {item} is past the last column "
                                 f"({len(names) - 1}; indices count from 0)")
            hits = [int(item)]
        if not hits:
            raise ValueError(f"{what}: no column named {item!r}; the columns are {_listing(names)}")
        if len(hits) > 1:
            raise ValueError(f"{what}: the header has {len(hits)} columns named {item!r}")
        out.append(hits[0])
    return tuple(out)


def _suffix_unit(quantity: str, suffixes: Iterable[str | None]) -> str | None:
    table = _SUFFIX_UNITS.get(quantity, {})
    units = {table.get(s or "") for s in suffixes}
    if len(units) == 1:
        return units.pop()
    return None  # no suffix, or axes that disagree: fall back to the explicit/default unit


def _detect_vector(names: Sequence[str], norm: Sequence[str], quantity: str,
                   required: bool) -> tuple[tuple[int, int, int] | None, str | None]:
    found: dict[str, list[tuple[int, str | None]]] = {a: [] for a in _AXES}
    for i, n in enumerate(norm):
        m = _VECTOR_RE[quantity].match(n)
        if m:
            found[m.group(1)].append((i, m.group(2)))
    if not any(found.values()):
        if required:
            raise ValueError(f"no {quantity} columns (looked for names like {_LOOKED_FOR[quantity]}, "
                             f"any case, with or without a unit suffix); the columns are "
                             f"{_listing(names)}")
        return None, None
    for axis, hits in found.items():
        if not hits:
            raise ValueError(f"no {quantity} {axis} column, though {quantity} columns exist; "
                             f"the columns are {_listing(names)}")
        if len(hits) > 1:
            raise ValueError(f"several columns could be {quantity} {axis}: "
                             f"{_listing([names[i] for i, _ in hits])}; name the three columns "
                             f"explicitly ({quantity}=..., --{quantity} on the command line)")
    idx = tuple(found[a][0][0] for a in _AXES)
    return idx, _suffix_unit(quantity, (found[a][0][1] for a in _AXES))  # type: ignore[return-value]


def find_columns(
    names: Sequence[str],
    *,
    gyr: str | Sequence[str] | None = None,
    acc: str | Sequence[str] | None = None,
    mag: str | Sequence[str] | None = None,
    time: str | None = None,
    ref: str | Sequence[str] | None = None,
    no_mag: bool = False,
) -> Columns:
    """Find the sensor, time and reference columns of a header.

    Parameters
    ----------
    names : sequence of str
        The header's column names.
    gyr, acc, mag : str or sequence of 3 str, optional
        Explicit column names of the x, y, z components (a comma-separated string or a
        sequence), matched case-insensitively; otherwise found by the names in the module
        documentation.
    time : str, optional
        Explicit name of the time column.
    ref : str or sequence of 4 str, optional
        Explicit names of the reference quaternion columns w, x, y, z.
    no_mag : bool, default False
        Ignore any magnetometer columns (6-axis mode).

    Returns
    -------
    Columns

    Raises
    ------
    ValueError
        Missing gyr or acc columns (the message lists the columns that exist), an incomplete
        triple, several candidates for one axis, or an explicit name that is not in the header.

    Examples
    --------
    >>> c = find_columns(["Time (ms)", "gx_dps", "gy_dps", "gz_dps", "ax", "ay", "az"])
    >>> c.gyr, c.mag, c.time, c.suffix_units
    ((1, 2, 3), None, 0, {'gyr': 'deg/s', 'time': 'ms'})
    """
    names = tuple(str(n) for n in names)
    norm = [_normalise(n) for n in names]
    units: dict[str, str] = {}
    out: dict[str, Any] = {}
    for quantity, wanted in (("gyr", gyr), ("acc", acc), ("mag", mag)):
        if quantity == "mag" and no_mag:
            if mag is not None:
                raise ValueError("give either mag columns or no_mag, not both")
            out["mag"] = None
            continue
        idx: tuple[int, ...] | None
        if wanted is not None:
            idx = _explicit(names, wanted, quantity, 3)
            matches = [_VECTOR_RE[quantity].match(norm[i]) for i in idx]
            unit = _suffix_unit(quantity, (x.group(2) if x else None for x in matches))
        else:
            idx, unit = _detect_vector(names, norm, quantity, required=quantity != "mag")
        out[quantity] = idx
        if unit is not None:
            units[quantity] = unit
    if time is not None:
        t_idx: int | None = _explicit(names, time, "time", 1)[0]
        tm = _TIME_RE.match(norm[t_idx])  # type: ignore[index]
        t_suffixes = [tm.group(1) if tm else None]
    else:
        hits = [(i, tm.group(1)) for i, n in enumerate(norm) if (tm := _TIME_RE.match(n))]
        if len(hits) > 1:
            raise ValueError(f"several columns could be the time: {_listing([names[i] for i, _ in hits])}; "
                             "name it explicitly (time=..., --time on the command line)")
        t_idx = hits[0][0] if hits else None
        t_suffixes = [hits[0][1]] if hits else []
    t_unit = _suffix_unit("time", t_suffixes) if t_suffixes else None
    if t_unit is not None:
        units["time"] = t_unit
    if ref is not None:
        ref_idx: tuple[int, ...] | None = _explicit(names, ref, "ref", 4)
    else:
        found: dict[str, list[int]] = {c: [] for c in "wxyz"}
        for i, n in enumerate(norm):
            if rm := _REF_RE.match(n):
                found[rm.group(1)].append(i)
        complete = all(len(v) == 1 for v in found.values())
        if any(found.values()) and not complete:
            raise ValueError(f"the reference quaternion columns are incomplete or ambiguous: "
                             f"{_listing([names[i] for v in found.values() for i in v])}; "
                             "name the four columns explicitly (ref=..., --ref)")
        ref_idx = tuple(found[c][0] for c in "wxyz") if complete else None
    mov = [i for i, n in enumerate(norm) if _MOVEMENT_RE.match(n)]
    used = [*out["gyr"], *out["acc"], *(out["mag"] or ()), *(() if t_idx is None else (t_idx,)),
            *(ref_idx or ())]
    dup = sorted({names[i] for i in used if used.count(i) > 1})
    if dup:
        raise ValueError(f"column(s) {_listing(dup)} are mapped to more than one quantity")
    return Columns(names=names, gyr=out["gyr"], acc=out["acc"], mag=out["mag"], time=t_idx,
                   ref=ref_idx, movement=mov[0] if len(mov) == 1 else None,  # type: ignore[arg-type]
                   suffix_units=units)


def _unit(kind: str, given: str | None, suggested: str | None, table: Mapping[str, float]) -> str:
    unit = given if given is not None else (suggested if suggested is not None else next(iter(table)))
    if unit not in table:
        raise ValueError(f"{kind} must be one of {', '.join(table)}, got {unit!r}")
    return unit


def resolve_units(columns: Columns, *, gyr_unit: str | None = None, acc_unit: str | None = None,
                  time_unit: str | None = None, mag_unit: str | None = None) -> dict[str, str]:
    """The units to use: explicit ones first, then those of the column names, then SI.

    This is what a live stream can know before its samples arrive; the file readers also look
    at the data (:func:`rotorfusion.io.units.detect_units`).

    Returns
    -------
    dict
        ``{"gyr": ..., "acc": ..., "mag": ..., "time": ...}`` with keys of :data:`GYR_UNITS`,
        :data:`ACC_UNITS`, :data:`MAG_UNITS` and :data:`TIME_UNITS`.

    Raises
    ------
    ValueError
        For a unit that is not one of those.
    """
    s = columns.suffix_units
    return {
        "gyr": _unit("gyr_unit", gyr_unit, s.get("gyr"), GYR_UNITS),
        "acc": _unit("acc_unit", acc_unit, s.get("acc"), ACC_UNITS),
        "mag": _unit("mag_unit", mag_unit, s.get("mag"), MAG_UNITS),
        "time": _unit("time_unit", time_unit, s.get("time"), TIME_UNITS),
    }

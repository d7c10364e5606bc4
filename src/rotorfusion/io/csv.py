"""CSV recordings: sensor columns found by name, units converted, errors with line numbers.

:func:`read_csv` turns a CSV with a header row (a phone app's, a logger's, a serial dump's) into a
:class:`~rotorfusion.io.Recording` in the library's units; :func:`write_csv` writes a table of
columns atomically. :func:`find_columns` is the column detection they share with the
``rotorfusion stream`` command.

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
``g`` (acc), ``s``, ``ms``, ``us``, ``ns`` (time).
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..conventions import Frame
from ._atomic import atomic_output
from .recording import Recording

__all__ = [
    "ACC_UNITS",
    "GYR_UNITS",
    "TIME_UNITS",
    "Columns",
    "CsvError",
    "find_columns",
    "guess_delimiter",
    "parse_float",
    "read_csv",
    "resolve_units",
    "write_csv",
]

#: Standard gravity, m/s² (for accelerometers in g).
STANDARD_GRAVITY = 9.80665

#: Gyroscope units → factor to rad/s.
GYR_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180.0}
#: Accelerometer units → factor to m/s².
ACC_UNITS = {"m/s2": 1.0, "g": STANDARD_GRAVITY}
#: Time units → factor to s.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}

_DELIMITERS = ",;\t| "
_CHUNK_ROWS = 65536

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
            "g": "g"},
    "time": {"s": "s", "sec": "s", "seconds": "s", "ms": "ms", "msec": "ms", "millis": "ms",
             "us": "us", "usec": "us", "micros": "us", "ns": "ns", "nsec": "ns", "nanos": "ns"},
}
_TRUE = {"1", "1.0", "true", "t", "yes", "y"}
_FALSE = {"0", "0.0", "false", "f", "no", "n"}


class CsvError(ValueError):
    """A CSV file that cannot be read: the message names the file, the line and what is wrong.

    Attributes
    ----------
    path : str
        The file (``"<stdin>"`` for a stream).
    line : int or None
        1-based line number in the file, when the problem is on one line.
    """

    def __init__(self, path: str | os.PathLike[str], line: int | None, what: str) -> None:
        self.path = str(path)
        self.line = line
        where = f"{self.path}, line {line}" if line is not None else self.path
        super().__init__(f"{where}: {what}")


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


def guess_delimiter(lines: Sequence[str]) -> str:
    """The field delimiter of CSV text: one of ``, ; TAB | space``.

    Uses :class:`csv.Sniffer` on the lines (header first) and checks that the header and the
    first data line split into the same number (> 1) of fields; otherwise tries each delimiter
    in that order. When none agrees (a ragged first data line), the first that splits the header
    alone into several fields is taken, so that the reader can report that line.

    Raises
    ------
    ValueError
        When no delimiter splits the header into more than one field.
    """
    candidates = list(_DELIMITERS)
    try:
        sniffed = csv.Sniffer().sniff("\n".join(lines), delimiters=_DELIMITERS).delimiter
        candidates.insert(0, sniffed)
    except csv.Error:
        pass
    def fields(line: str, d: str) -> int:
        try:
            return len(next(csv.reader([line], delimiter=d, skipinitialspace=d == " ")))
        except csv.Error:  # e.g. a lone carriage return inside the line: d does not fit
            return 0

    probe = [ln for ln in lines[:2] if ln.strip()]
    for d in candidates:
        counts = {fields(ln, d) for ln in probe}
        if len(counts) == 1 and counts.pop() > 1:
            return d
    # No delimiter splits the first data line like the header (that line is ragged): go by the
    # header alone, in the fixed order, and let the reader report the line.
    for d in _DELIMITERS:
        if probe and fields(probe[0], d) > 1:
            return d
    raise ValueError("could not find the field delimiter (tried , ; tab | space): the header has "
                     "a single column")


def _unit(kind: str, given: str | None, suggested: str | None, table: Mapping[str, float]) -> str:
    unit = given if given is not None else (suggested if suggested is not None else next(iter(table)))
    if unit not in table:
        raise ValueError(f"{kind} must be one of {', '.join(table)}, got {unit!r}")
    return unit


def resolve_units(columns: Columns, *, gyr_unit: str | None = None, acc_unit: str | None = None,
                  time_unit: str | None = None) -> dict[str, str]:
    """The units to use: explicit ones first, then those of the column names, then SI.

    Returns
    -------
    dict
        ``{"gyr": ..., "acc": ..., "time": ...}`` with keys of :data:`GYR_UNITS`,
        :data:`ACC_UNITS` and :data:`TIME_UNITS`.

    Raises
    ------
    ValueError
        For a unit that is not one of those.
    """
    s = columns.suffix_units
    return {
        "gyr": _unit("gyr_unit", gyr_unit, s.get("gyr"), GYR_UNITS),
        "acc": _unit("acc_unit", acc_unit, s.get("acc"), ACC_UNITS),
        "time": _unit("time_unit", time_unit, s.get("time"), TIME_UNITS),
    }


def parse_float(text: str) -> float:
    """One CSV field as a float; an empty field is NaN (a missing sample)."""
    text = text.strip()
    return float(text) if text else math.nan


def _first_undecodable(path: str | os.PathLike[str]) -> tuple[int, int] | None:
    """The 1-based line and the value of the first byte that is not UTF-8, or None.

    Lines are counted as the csv module counts them: LF, CRLF or a lone CR ends one.
    """
    line = 1
    with open(path, "rb") as f:
        for raw in f:  # binary lines end at LF only; lone CRs inside them are line ends too
            try:
                raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                return line + raw[:exc.start].replace(b"\r\n", b"\n").count(b"\r"), raw[exc.start]
            line += raw.replace(b"\r\n", b"\n").count(b"\r") + raw.endswith(b"\n")
    return None  # the file changed while it was read


def _convert_chunk(rows: list[list[str]], lines: list[int], picks: Sequence[int], names: Sequence[str],
                   path: str) -> np.ndarray:
    n = len(rows)
    out = np.empty((n, len(picks)))
    cols = list(zip(*rows, strict=True))
    for j, c in enumerate(picks):
        try:
            out[:, j] = np.fromiter(map(float, cols[c]), float, count=n)
        except ValueError:  # empty fields are NaN; anything else is an error on its line
            for r, text in enumerate(cols[c]):
                try:
                    out[r, j] = parse_float(text)
                except ValueError:
                    raise CsvError(path, lines[r], f"column {names[c]!r}: {text!r} is not a number") from None
    return out


def _parse_movement(texts: list[str], lines: np.ndarray, path: str, name: str) -> np.ndarray:
    out = np.empty(len(texts), dtype=bool)
    for i, s in enumerate(texts):
        v = s.strip().lower()
        if v in _TRUE:
            out[i] = True
        elif v in _FALSE or not v:
            out[i] = False
        else:
            raise CsvError(path, int(lines[i]), f"column {name!r}: {s!r} is not 1/0 or true/false")
    return out


def _check_time(t: np.ndarray, lines: np.ndarray, path: str, name: str) -> None:
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise CsvError(path, int(lines[bad[0]]), f"the time ({name!r}) is not a finite number")
    steps = np.flatnonzero(t[1:] <= t[:-1])  # not np.diff: it overflows for huge finite times
    if steps.size:
        i = int(steps[0]) + 1
        raise CsvError(path, int(lines[i]), f"the time ({name!r}) does not increase: {t[i]!r} after "
                       f"{t[i - 1]!r} on line {int(lines[i - 1])} (data row {i + 1})")


def _read_header(f: IO[str], path: str, delimiter: str | None) -> tuple[list[str], str, int, list[str]]:
    line_no = 0
    header = None
    for raw in f:
        line_no += 1
        if raw.strip() and not raw.lstrip().startswith("#"):
            header = raw
            break
    if header is None:
        raise CsvError(path, None, "is empty (no header row)")
    sample = list(itertools.islice(f, 20))
    if delimiter is None:
        try:
            delimiter = guess_delimiter([header.rstrip("\r\n"), *(s.rstrip("\r\n") for s in sample)])
        except ValueError as exc:
            raise CsvError(path, line_no, str(exc)) from None
    try:
        names = next(csv.reader([header], delimiter=delimiter, skipinitialspace=delimiter == " "))
    except csv.Error as exc:
        raise CsvError(path, line_no, str(exc)) from None
    return names, delimiter, line_no, sample


def read_csv(
    path: str | os.PathLike[str],
    *,
    gyr: str | Sequence[str] | None = None,
    acc: str | Sequence[str] | None = None,
    mag: str | Sequence[str] | None = None,
    time: str | None = None,
    ref: str | Sequence[str] | None = None,
    no_mag: bool = False,
    gyr_unit: str | None = None,
    acc_unit: str | None = None,
    time_unit: str | None = None,
    rate: float | None = None,
    frame: Frame | str = Frame.ENU,
    delimiter: str | None = None,
    progress: Callable[[int], object] | None = None,
) -> Recording:
    """Read a CSV recording with a header row.

    The delimiter is found by :func:`guess_delimiter` unless given; blank lines and lines before
    the header that start with ``#`` are skipped; an empty sensor field is a missing sample
    (NaN, which the filter skips and flags). The file is only read.

    Parameters
    ----------
    path : str or path-like
        The CSV file (UTF-8, optionally with a byte-order mark).
    gyr, acc, mag, time, ref, no_mag
        Column choices, as in :func:`find_columns`.
    gyr_unit : {"rad/s", "deg/s"}, optional
        Unit of the gyroscope columns; default: the one their names state, else rad/s.
    acc_unit : {"m/s2", "g"}, optional
        Unit of the accelerometer columns; default: from the names, else m/s².
    time_unit : {"s", "ms", "us", "ns"}, optional
        Unit of the time column; default: from its name, else s.
    rate : float, optional
        Sampling rate, Hz. When given, the time column is not read and the samples are taken
        as equally spaced. Without it the file needs a time column (variable steps are fine).
    frame : Frame or str, default ENU
        Earth frame of the reference quaternion columns, if any.
    delimiter : str, optional
        The field delimiter; guessed by default.
    progress : callable, optional
        Called with the number of rows just read, every few tens of thousands of rows.

    Returns
    -------
    Recording
        ``gyr`` rad/s, ``acc`` m/s², ``mag`` as in the file (µT expected; only its direction is
        used), ``timestamps`` s or ``rate``; ``ref_quat`` and ``movement`` when present; ``meta``
        holds ``"columns"`` (quantity → column names), ``"units"`` and ``"lines"`` (the file
        line of every row, (N,) int).

    Raises
    ------
    FileNotFoundError, OSError
        When the file cannot be opened.
    CsvError
        Unreadable content, with the line: not UTF-8 text, a row whose number of fields differs
        from the header's, a field that is not a number, a time that is not finite or does not
        increase, no data rows.
    ValueError
        Missing or ambiguous columns (listing the columns that exist), a bad unit, or both
        ``time`` and ``rate``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "imu.csv"
    >>> _ = p.write_text("t_ms;gx;gy;gz;ax;ay;az\\n0;0;0;0;0;0;1\\n10;0;0;0;0;0;1\\n")
    >>> rec = read_csv(p, acc_unit="g")
    >>> rec.timestamps.tolist(), rec.acc[0].tolist(), rec.mag
    ([0.0, 0.01], [0.0, 0.0, 9.80665], None)
    """
    src = str(path)
    if time is not None and rate is not None:
        raise ValueError("give either a time column or a rate, not both")
    with open(path, encoding="utf-8-sig", newline="") as f:
        line_no = 0
        header_line = 0
        reader = None
        try:
            names, delim, header_line, sample = _read_header(f, src, delimiter)
            columns = find_columns(names, gyr=gyr, acc=acc, mag=mag, time=time, ref=ref,
                                   no_mag=no_mag)
            units = resolve_units(columns, gyr_unit=gyr_unit, acc_unit=acc_unit, time_unit=time_unit)
            if columns.time is None and rate is None:
                raise ValueError(f"no time column (looked for names like {_LOOKED_FOR['time']}, "
                                 f"with or without a unit suffix) and no rate; the columns are "
                                 f"{_listing(names)}; name the time column (time=..., --time) or "
                                 "give the rate (rate=..., --rate)")
            read_time = rate is None
            picks = [*columns.gyr, *columns.acc, *(columns.mag or ()),
                     *((columns.time,) if read_time else ()), *(columns.ref or ())]
            ncols = len(names)
            reader = csv.reader(itertools.chain(sample, f), delimiter=delim,
                                skipinitialspace=delim == " ")
            blocks: list[np.ndarray] = []
            all_lines: list[int] = []
            movement: list[str] = []
            rows: list[list[str]] = []
            lines: list[int] = []
            for row in reader:
                line_no = header_line + reader.line_num
                if not row or (len(row) == 1 and not row[0].strip()):
                    continue  # a blank line is not a row
                if len(row) != ncols:
                    raise CsvError(src, line_no, f"{len(row)} fields, but the header has {ncols}")
                rows.append(row)
                lines.append(line_no)
                if len(rows) == _CHUNK_ROWS:
                    blocks.append(_convert_chunk(rows, lines, picks, names, src))
                    if columns.movement is not None:
                        movement.extend(r[columns.movement] for r in rows)
                    all_lines.extend(lines)
                    if progress is not None:
                        progress(len(rows))
                    rows, lines = [], []
            if rows:
                blocks.append(_convert_chunk(rows, lines, picks, names, src))
                if columns.movement is not None:
                    movement.extend(r[columns.movement] for r in rows)
                all_lines.extend(lines)
                if progress is not None:
                    progress(len(rows))
        except UnicodeDecodeError:
            # the text layer decodes ahead of the rows: find the line of the first bad byte
            found = _first_undecodable(path)
            at, what = (None, "") if found is None else (found[0], f" (byte 0x{found[1]:02x})")
            raise CsvError(src, at, f"is not UTF-8 text{what}") from None
        except csv.Error as exc:
            at = header_line + reader.line_num if reader is not None else line_no + 1
            raise CsvError(src, at, str(exc)) from None
    if not blocks:
        raise CsvError(src, header_line, "no data rows after the header")
    data = np.concatenate(blocks)
    line_arr = np.asarray(all_lines, dtype=np.int64)
    k = 0

    def take(width: int) -> np.ndarray:
        nonlocal k
        block = data[:, k:k + width]
        k += width
        return block

    with np.errstate(over="ignore"):  # a finite reading too large for the unit becomes inf
        g = take(3) * GYR_UNITS[units["gyr"]]
        a = take(3) * ACC_UNITS[units["acc"]]
    m = take(3) if columns.mag is not None else None
    timestamps = None
    if read_time and columns.time is not None:  # (no time column and no rate was refused above)
        timestamps = take(1)[:, 0] * TIME_UNITS[units["time"]]
        _check_time(timestamps, line_arr, src, names[columns.time])
        if len(timestamps) < 2:
            raise CsvError(src, int(line_arr[0]), "a single data row: the time step is undefined "
                           "(give the rate)")
    q_ref = take(4) if columns.ref is not None else None
    mov = (_parse_movement(movement, line_arr, src, names[columns.movement])
           if columns.movement is not None else None)

    def cols(idx: Sequence[int] | None) -> list[str] | None:
        return None if idx is None else [names[i] for i in idx]

    meta = {
        "source": src,
        "format": "csv",
        "delimiter": delim,
        "columns": {"gyr": cols(columns.gyr), "acc": cols(columns.acc), "mag": cols(columns.mag),
                    "time": names[columns.time] if read_time and columns.time is not None else None,
                    "ref": cols(columns.ref),
                    "movement": names[columns.movement] if columns.movement is not None else None},
        "units": {"gyr": units["gyr"], "acc": units["acc"],
                  "time": units["time"] if read_time else None},
        "lines": line_arr,
    }
    # (Recording checks the times again with np.diff, which would warn of an overflow for
    # increasing times that span more than the float range; the check above has passed them.)
    with np.errstate(over="ignore"):
        return Recording(gyr=g, acc=a, mag=m, rate=rate, timestamps=timestamps, ref_quat=q_ref,
                         movement=mov, name=Path(path).stem, frame=Frame.parse(frame).value,
                         meta=meta)


def _column_format(values: np.ndarray) -> str:
    return "%d" if values.dtype.kind in "biu" else "%r"


def write_csv(
    path: str | os.PathLike[str],
    columns: Mapping[str, Any],
    *,
    formats: Mapping[str, str] | None = None,
    delimiter: str = ",",
    progress: Callable[[int], object] | None = None,
) -> None:
    """Write a table of equally long columns to a CSV file with a header, atomically.

    The rows go to a temporary file in the same folder, which replaces ``path`` only once it is
    complete: a failure (a bad value, a full disk, Ctrl-C) leaves no partial file, and an
    existing ``path`` untouched.

    Parameters
    ----------
    path : str or path-like
        The output file.
    columns : mapping of str to array_like (N,)
        Column name → values, in output order. Floats are written as the shortest text that
        reads back to the same number (``nan`` for NaN); integers and booleans as integers
        (``1``/``0``).
    formats : mapping of str to str, optional
        printf-style formats for some columns, e.g. ``{"qw": "%.9f"}``.
    delimiter : str, default ","
    progress : callable, optional
        Called with the number of rows just written, every few tens of thousands of rows.

    Raises
    ------
    ValueError
        Columns of different lengths or not 1-D, names that are empty or contain the
        delimiter, a format for a column that does not exist.
    OSError
        When the folder is missing or not writable (no file is created).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "out.csv"
    >>> write_csv(p, {"time": [0.0, 0.5], "valid": [True, False]})
    >>> p.read_text()
    'time,valid\\n0.0,1\\n0.5,0\\n'
    """
    if not isinstance(columns, Mapping) or not columns:
        raise ValueError("columns must be a non-empty mapping of name to values")
    arrays = {}
    for name, values in columns.items():
        if not isinstance(name, str) or not name or delimiter in name or "\n" in name:
            raise ValueError(f"column names must be non-empty strings without {delimiter!r} or "
                             f"newlines, got {name!r}")
        arr = np.asarray(values)
        if arr.ndim != 1:
            raise ValueError(f"column {name!r} must be 1-D, got shape {arr.shape}")
        if arr.dtype.kind not in "biuf":
            raise ValueError(f"column {name!r} must hold numbers, got dtype {arr.dtype}")
        arrays[name] = arr.astype(np.int64) if arr.dtype.kind == "b" else arr
    lengths = {name: len(a) for name, a in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"columns must have equal lengths, got {lengths}")
    formats = dict(formats or {})
    unknown = sorted(set(formats) - set(arrays))
    if unknown:
        raise ValueError(f"formats given for unknown column(s) {unknown}")
    row_format = delimiter.join(formats.get(n, _column_format(a)) for n, a in arrays.items()) + "\n"
    n = next(iter(lengths.values()))
    with atomic_output(path, "w", encoding="utf-8", newline="") as f:
        f.write(delimiter.join(arrays) + "\n")
        for start in range(0, n, _CHUNK_ROWS):
            stop = min(start + _CHUNK_ROWS, n)
            chunk = [a[start:stop].tolist() for a in arrays.values()]
            f.write("".join(row_format % row for row in zip(*chunk, strict=True)))
            if progress is not None:
                progress(stop - start)

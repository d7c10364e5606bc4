"""CSV recordings: parsing, with the layout, columns and units found by the detection modules.

:func:`read_csv` turns a CSV (a phone app's, a logger's, a spreadsheet's, a serial dump's; plain,
gzip, bz2 or xz; a file, a pipe or stdin) into a :class:`~rotorfusion.io.Recording` in the
library's units; :func:`write_csv` writes a table of columns atomically. The detection lives
beside it: :mod:`rotorfusion.io.text` (source, encoding, delimiter, decimal mark, header),
:mod:`rotorfusion.io.columns` (which column is which, the units names state) and
:mod:`rotorfusion.io.units` (units and clocks from the data).

Which names are recognised, and the unit suffixes they may carry, is listed once, in
:mod:`rotorfusion.io.columns`. Units neither given nor stated are found from the data
(:func:`rotorfusion.io.units.detect_units`).
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..conventions import Frame
from ._atomic import atomic_output
from .columns import (
    _FALSE,
    _LOOKED_FOR,
    _TRUE,
    ACC_UNITS,
    GYR_UNITS,
    MAG_UNITS,
    STANDARD_GRAVITY,
    TIME_UNITS,
    Columns,
    _listing,
    find_columns,
    resolve_units,
)
from .fast import parse_numbers
from .recording import Recording
from .text import (
    Layout,
    choose_encoding,
    first_undecodable,
    guess_delimiter,
    open_binary,
    sniff_layout,
    source_name,
)
from .units import UnitError, detect_units

__all__ = [
    "ACC_UNITS",
    "GYR_UNITS",
    "MAG_UNITS",
    "STANDARD_GRAVITY",
    "TIME_UNITS",
    "Columns",
    "CsvError",
    "UnitError",
    "find_columns",
    "guess_delimiter",
    "parse_float",
    "read_csv",
    "resolve_units",
    "write_csv",
]

_CHUNK_ROWS = 65536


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


def parse_float(text: str, decimal: str = ".") -> float:
    """One CSV field as a float; an empty field is NaN (a missing sample).

    With ``decimal=","`` the field may be written with a decimal comma (``-0,25``).
    """
    text = text.strip()
    if decimal == ",":
        text = text.replace(",", ".")
    return float(text) if text else math.nan


def _convert_chunk(rows: list[list[str]], lines: list[int], picks: Sequence[int], names: Sequence[str],
                   path: str, decimal: str) -> np.ndarray:
    n = len(rows)
    out = np.empty((n, len(picks)))
    cols = list(zip(*rows, strict=True))
    for j, c in enumerate(picks):
        texts: Any = cols[c]
        if decimal == ",":
            texts = [x.replace(",", ".") for x in texts]
        try:
            out[:, j] = np.fromiter(map(float, texts), float, count=n)
        except ValueError:  # empty fields are NaN; anything else is an error on its line
            for r, text in enumerate(texts):
                try:
                    out[r, j] = parse_float(text)
                except ValueError:
                    raise CsvError(path, lines[r], f"column {names[c]!r}: {cols[c][r]!r} is not a "
                                   "number") from None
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


def _fmt_number(x: float) -> str:
    """A float as plain text (``30`` or ``0.25``, never ``np.float64(30.0)``)."""
    return f"{float(x):.15g}"


def held_rows(t: np.ndarray) -> np.ndarray:
    """Rows whose time is not finite or does not exceed every earlier finite time: (N,) bool.

    >>> held_rows(np.array([0.0, 1.0, 1.0, 0.5, 2.0])).tolist()
    [False, False, True, True, False]
    >>> held_rows(np.array([0.0, np.inf, 1.0, np.nan, -np.inf, 2.0])).tolist()
    [False, True, False, True, True, False]
    """
    t = np.asarray(t, dtype=float)
    if len(t) and np.isfinite(t[0]) and np.isfinite(t[-1]) and bool(np.all(t[1:] > t[:-1])):
        return np.zeros(len(t), dtype=bool)  # (the usual case, in one pass: strictly increasing)
    finite = np.where(np.isfinite(t), t, -np.inf)
    before = np.concatenate(([-np.inf], np.maximum.accumulate(finite)[:-1]))
    with np.errstate(invalid="ignore"):
        return ~(np.isfinite(t) & (t > before))  # (+inf exceeds every time but is not one)


def _held_note(t: np.ndarray, held: np.ndarray, lines: np.ndarray, name: str) -> str:
    i = int(np.flatnonzero(held)[0])
    if i == 0 or not math.isfinite(t[i]):
        what = "is not a finite number"
    else:
        prev = int(np.flatnonzero(~held[:i])[-1])
        what = (f"does not advance: {_fmt_number(t[i])} after {_fmt_number(t[prev])} on line "
                f"{int(lines[prev])}")
    count = int(held.sum())
    return (f"line {int(lines[i])}: the time ({name!r}) {what}; {count} row{'s' if count > 1 else ''} "
            "like it held (the orientation of the row before, flagged) — pass --rate to take the "
            "rows as equally spaced instead")


class _Source:
    """The text of a CSV source after its header, with the layout and the header's names."""

    def __init__(self, stream: IO[str], src: str, encoding: str) -> None:
        self.stream, self.src, self.encoding = stream, src, encoding

    def start(self, delimiter: str | None, decimal: str | None) -> None:
        f = self.stream
        line_no = 0
        first = None
        for raw in f:
            line_no += 1
            if raw.strip() and not raw.lstrip().startswith("#"):
                first = raw
                break
        if first is None:
            raise CsvError(self.src, None, "is empty (no header row)")
        sample = list(itertools.islice(f, 20))
        try:
            layout = sniff_layout([first.rstrip("\r\n"), *(s.rstrip("\r\n") for s in sample)],
                                  delimiter=delimiter, decimal=decimal)
        except ValueError as exc:
            raise CsvError(self.src, line_no, str(exc)) from None
        d = layout.delimiter
        try:
            fields = next(csv.reader([first], delimiter=d, skipinitialspace=d == " "))
        except csv.Error as exc:
            raise CsvError(self.src, line_no, str(exc)) from None
        self.layout: Layout = layout
        if layout.header:
            self.names = fields
            self.first_line = line_no  # the header's line
            self.rows: Iterator[str] = itertools.chain(sample, f)
        else:
            self.names = [str(i) for i in range(len(fields))]
            self.first_line = line_no - 1  # (the first row is data: line numbers count from it)
            self.rows = itertools.chain([first], sample, f)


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
    mag_unit: str | None = None,
    time_unit: str | None = None,
    rate: float | None = None,
    frame: Frame | str = Frame.ENU,
    delimiter: str | None = None,
    decimal: str | None = None,
    progress: Callable[[int], object] | None = None,
) -> Recording:
    """Read a CSV recording; units and clocks not given are found from the data.

    The source may be a file, ``"-"`` (stdin) or a pipe (``/dev/fd/N``), plain or compressed
    (gzip, bz2, xz: found by content, not by name), UTF-8 (optionally with a byte-order mark) or
    with a Windows-1252/Latin-1 header (``µ`` saved by a spreadsheet). The delimiter and the
    decimal mark (``0,25`` with ``;``) are found unless given; lines before the header that start
    with ``#`` and blank lines are skipped. A first line of numbers means no header: the columns
    are then named by their 0-based index (``gyr="3,4,5"``). An empty sensor field is a missing
    sample (NaN, which the filter skips and flags). The source is only read.

    Damaged files keep their good rows: a last line cut short (fewer fields than the header, or
    a number cut mid-way) is dropped with a note naming the line; a row whose time is repeated,
    goes backwards or is not a number is kept and marked ``held`` (see
    :func:`rotorfusion.io.fuse_recording`), with a note.

    Parameters
    ----------
    path : str or path-like
        The CSV source.
    gyr, acc, mag, time, ref, no_mag
        Column choices, as in :func:`rotorfusion.io.columns.find_columns`: names, or 0-based
        indices (``"3,4,5"``).
    gyr_unit : {"rad/s", "deg/s"}, optional
    acc_unit : {"m/s2", "g", "mg"}, optional
    mag_unit : {"uT", "nT", "G", "mG"}, optional
    time_unit : {"s", "ms", "us", "ns"}, optional
        Units of the columns. A unit given here is used as it is. Otherwise the unit a column's
        name states (``gx_dps``) is used unless the data contradict it, and a unit neither given
        nor stated is found from the data (:func:`rotorfusion.io.units.detect_units`); when the
        data cannot tell, :class:`~rotorfusion.io.units.UnitError` names the option to pass.
    rate : float, optional
        Sampling rate, Hz. When given, the time column is not read and the samples are taken
        as equally spaced. Without it the file needs a time column (variable steps are fine).
    frame : Frame or str, default ENU
        Earth frame of the reference quaternion columns, if any.
    delimiter : str, optional
        The field delimiter; guessed by default.
    decimal : {".", ","}, optional
        The decimal mark; guessed by default.
    progress : callable, optional
        Called with the number of rows just read, every few tens of thousands of rows.

    Returns
    -------
    Recording
        ``gyr`` rad/s, ``acc`` m/s², ``mag`` µT (as read when its norm fits no unit),
        ``timestamps`` s or ``rate``; ``ref_quat``, ``movement`` and ``held`` when present;
        ``meta`` holds ``"columns"`` (quantity → column names), ``"units"`` (as read),
        ``"notes"`` (what was found or dropped, one line each) and ``"lines"`` (the source line
        of every row, (N,) int).

    Raises
    ------
    FileNotFoundError, OSError
        When the source cannot be opened.
    CsvError
        Unreadable content, with the line: bytes that are not text, a row (other than the last)
        whose number of fields differs from the header's, a field that is not a number, no
        data rows.
    UnitError
        A unit the data cannot settle, naming the option to pass.
    ValueError
        Missing or ambiguous columns (listing the columns that exist), a bad unit, or both
        ``time`` and ``rate``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "imu.csv"
    >>> _ = p.write_text("t_ms;gx;gy;gz;ax;ay;az\\n0;0;0;0;0;0;1\\n10;0;0;0;0;0;1\\n")
    >>> rec = read_csv(p, acc_unit="g", gyr_unit="rad/s")
    >>> rec.timestamps.tolist(), rec.acc[0].tolist(), rec.mag
    ([0.0, 0.01], [0.0, 0.0, 9.80665], None)
    """
    src = source_name(path)
    if time is not None and rate is not None:
        raise ValueError("give either a time column or a rate, not both")
    notes: list[str] = []
    with open_binary(path) as (head, binary, compression):
        encoding, bad_line = choose_encoding(head)
        if bad_line is not None:
            found = first_undecodable(head, partial=True)
            raise CsvError(src, bad_line, f"is not UTF-8 text (byte 0x{found[1]:02x})"  # type: ignore[index]
                           if found else "is not UTF-8 text")
        if encoding != "utf-8-sig":
            notes.append(f"the header is not UTF-8; read as {encoding}")
        import io as _io

        text = _io.TextIOWrapper(binary, encoding=encoding, newline="")  # type: ignore[arg-type]
        source = _Source(text, src, encoding)
        reader = None
        line_no = 0
        try:
            source.start(delimiter, decimal)
            names, layout = source.names, source.layout
            if not layout.header and not all(w is not None for w in (gyr, acc)):
                raise CsvError(src, source.first_line + 1, (
                    f"no header row (the first line holds {len(names)} numbers): give the "
                    f"columns by 0-based index, e.g. --gyr 3,4,5 --acc 0,1,2 [--mag 6,7,8] and "
                    f"--time 9 or --rate (gyr=, acc=, mag=, time= in Python)"))
            columns = find_columns(names, gyr=gyr, acc=acc, mag=mag, time=time, ref=ref,
                                   no_mag=no_mag)
            resolve_units(columns, gyr_unit=gyr_unit, acc_unit=acc_unit, time_unit=time_unit,
                          mag_unit=mag_unit)  # (checks the given units' spelling)
            if columns.time is None and rate is None:
                raise ValueError(f"no time column (looked for names like {_LOOKED_FOR['time']}, "
                                 f"with or without a unit suffix) and no rate; the columns are "
                                 f"{_listing(names)}; name the time column (time=..., --time) or "
                                 "give the rate (rate=..., --rate)")
            read_time = rate is None
            picks = [*columns.gyr, *columns.acc, *(columns.mag or ()),
                     *((columns.time,) if read_time else ()), *(columns.ref or ())]
            ncols = len(names)
            delim, dec = layout.delimiter, layout.decimal
            # a plain file goes through the compiled parser; damage, pipes, compression: below
            widths = _widths(columns, read_time)
            fast = (parse_numbers(path, lines_before=source.first_line, ncols=ncols, picks=picks,
                                  widths=widths,
                                  text_columns=() if columns.movement is None else (columns.movement,),
                                  delimiter=delim, decimal=dec)
                    if compression is None and encoding == "utf-8-sig" and str(path) != "-"
                    and isinstance(path, (str, os.PathLike)) else None)
            reader = csv.reader(source.rows if fast is None else iter(()), delimiter=delim,
                                skipinitialspace=delim == " ")
            base = source.first_line
            blocks: list[np.ndarray] = []
            all_lines: list[int] = []
            movement: list[str] = []
            rows: list[list[str]] = []
            lines: list[int] = []
            ragged: tuple[int, int] | None = None  # (line, fields) of a row that may be the cut last one
            for row in reader:
                line_no = base + reader.line_num
                if not row or (len(row) == 1 and not row[0].strip()):
                    continue  # a blank line is not a row
                if ragged is not None:  # a ragged row that is not the last: an error
                    raise CsvError(src, ragged[0], f"{ragged[1]} fields, but the header has {ncols}")
                if len(row) != ncols:
                    ragged = (line_no, len(row))
                    continue
                rows.append(row)
                lines.append(line_no)
                if len(rows) == _CHUNK_ROWS:
                    blocks.append(_convert_chunk(rows, lines, picks, names, src, dec))
                    if columns.movement is not None:
                        movement.extend(r[columns.movement] for r in rows)
                    all_lines.extend(lines)
                    if progress is not None:
                        progress(len(rows))
                    rows, lines = [], []
            if ragged is not None:
                if not rows and not blocks:
                    raise CsvError(src, ragged[0], f"{ragged[1]} fields, but the header has {ncols}")
                notes.append(f"line {ragged[0]}: the last line has {ragged[1]} fields, but the header "
                             f"has {ncols}: cut short (logger unplugged?); dropped")
            if rows:
                try:
                    blocks.append(_convert_chunk(rows, lines, picks, names, src, dec))
                except CsvError as exc:
                    if ragged is not None or exc.line != lines[-1] or len(rows) + sum(map(len, blocks)) < 2:
                        raise
                    notes.append(f"line {exc.line}: the last line does not parse "
                                 f"({str(exc).split(': ', 2)[-1]}): cut short?; dropped")
                    rows, lines = rows[:-1], lines[:-1]
                    blocks.append(_convert_chunk(rows, lines, picks, names, src, dec))
                if columns.movement is not None:
                    movement.extend(r[columns.movement] for r in rows)
                all_lines.extend(lines)
                if progress is not None:
                    progress(len(rows))
            if fast is not None:
                parts: Any = fast[0]
                all_lines = fast[1]  # type: ignore[assignment]
                if columns.movement is not None:
                    movement = fast[2][columns.movement]
                if progress is not None:
                    progress(len(fast[0]))
        except UnicodeDecodeError:
            # the text layer decodes ahead of the rows: find the line of the first bad byte
            found = _first_undecodable_file(path) if str(path) != "-" and compression is None else None
            at, what = (None, "") if found is None else (found[0], f" (byte 0x{found[1]:02x})")
            raise CsvError(src, at, f"is not UTF-8 text{what}") from None
        except csv.Error as exc:
            at = source.first_line + reader.line_num if reader is not None else line_no + 1
            raise CsvError(src, at, str(exc)) from None
        except (OSError, EOFError) as exc:
            if compression is None:
                raise
            raise CsvError(src, None, f"the {compression} data are damaged ({exc})") from None
    if fast is None and (not blocks or not sum(len(b) for b in blocks)):
        raise CsvError(src, source.first_line, "no data rows after the header")
    line_arr = np.asarray(all_lines, dtype=np.int64)
    mov = (_parse_movement(movement, line_arr, src, names[columns.movement])
           if columns.movement is not None else None)
    meta = {"source": src, "format": "csv", "compression": compression, "encoding": source.encoding,
            "delimiter": layout.delimiter, "decimal": layout.decimal, "header": layout.header}
    if fast is None:
        data = np.concatenate(blocks)
        blocks.clear()  # (the chunks are copied: free them before the conversions)
        parts = split_groups(data, widths)
        del data
    return build_recording(parts, line_arr, names, columns, mov, src=src,
                           rate=rate, frame=frame, notes=notes, meta=meta,
                           given={"gyr": gyr_unit, "acc": acc_unit, "mag": mag_unit,
                                  "time": time_unit})


def build_recording(data: np.ndarray | Sequence[np.ndarray], line_arr: np.ndarray,
                    names: Sequence[str], columns: Columns, mov: np.ndarray | None, *, src: str,
                    rate: float | None, frame: Frame | str, notes: list[str], meta: dict[str, Any],
                    given: Mapping[str, str | None],
                    on_units: Callable[[Mapping[str, str | None]], object] | None = None) -> Recording:
    """A Recording from a parsed table: held rows marked, units found, converted to SI.

    ``data`` holds, in this order, the gyr, acc, (mag), (time, unless ``rate``), (ref) columns
    of ``columns`` as read: one (N, k) table (left as it is), or one C-contiguous array per
    quantity ((N, 3), (N, 1) for the time, (N, 4)), which are converted in place and become the
    Recording's arrays (no copies). ``line_arr`` is the source line (or row number) of each row.
    ``on_units``, if given, is called with the units found, before any array is converted.
    The readers of CSV, Parquet and NPZ share it.
    """
    read_time = rate is None
    if isinstance(data, np.ndarray):  # one table: views of it (the conversions below copy)
        groups, owned = list(_split_views(data, _widths(columns, read_time))), False
    else:  # one array per quantity, the caller's to change: converted in place
        groups, owned = list(data), True
    g_raw, a_raw = groups.pop(0), groups.pop(0)
    m_raw = groups.pop(0) if columns.mag is not None else None
    t_raw = groups.pop(0)[:, 0] if read_time else None
    q_ref = groups.pop(0) if columns.ref is not None else None
    held = None
    if t_raw is not None:
        if len(t_raw) < 2:
            raise CsvError(src, int(line_arr[0]), "a single data row: the time step is undefined "
                           "(give the rate)")
        held = held_rows(t_raw)
        if (~held).sum() < 2:
            raise CsvError(src, int(line_arr[0]), f"the time ({names[columns.time]!r}) never "  # type: ignore[index]
                           "advances: give the rate (--rate)")
        if held.any():
            notes.append(_held_note(t_raw, held, line_arr, names[columns.time]))  # type: ignore[index]
        else:
            held = None
    report = detect_units(g_raw, a_raw, m_raw, None if t_raw is None else
                          (t_raw if held is None else np.where(held, np.nan, t_raw)),
                          rate=rate, given=dict(given), stated=columns.suffix_units)
    units = report.units
    notes.extend(report.notes)
    if on_units is not None:
        on_units(units)
    with np.errstate(over="ignore", invalid="ignore"):  # a finite reading too large becomes inf
        g = _scaled(g_raw, GYR_UNITS[units["gyr"]], owned)  # type: ignore[index]
        a = _scaled(a_raw, ACC_UNITS[units["acc"]], owned)  # type: ignore[index]
        m = None if m_raw is None else (m_raw if units["mag"] is None else
                                        _scaled(m_raw, MAG_UNITS[units["mag"]], owned))
        timestamps = None if t_raw is None else _scaled(t_raw, TIME_UNITS[units["time"]], owned)  # type: ignore[index]

    def cols(idx: Sequence[int] | None) -> list[str] | None:
        return None if idx is None else [names[i] for i in idx]

    meta = {
        **meta,
        "columns": {"gyr": cols(columns.gyr), "acc": cols(columns.acc), "mag": cols(columns.mag),
                    "time": names[columns.time] if read_time and columns.time is not None else None,
                    "ref": cols(columns.ref),
                    "movement": names[columns.movement] if columns.movement is not None else None},
        "units": {"gyr": units["gyr"], "acc": units["acc"], "mag": units["mag"],
                  "time": units["time"] if read_time else None},
        "notes": notes,
        "lines": line_arr,
    }
    base = Path(src).name
    name = "stdin" if src == "<stdin>" else re.sub(r"(\.(csv|tsv|txt|parquet|pq))?(\.(gz|bz2|xz))?$",
                                                   "", base, flags=re.I)
    # (Recording checks the times again with np.diff, which would warn of an overflow for
    # increasing times that span more than the float range; the check above has passed them.)
    with np.errstate(over="ignore"):
        return Recording(gyr=g, acc=a, mag=m, rate=rate, timestamps=timestamps, ref_quat=q_ref,
                         movement=mov, name=name, frame=Frame.parse(frame).value, meta=meta,
                         held=held)


def _widths(columns: Columns, read_time: bool) -> list[int]:
    """Columns per quantity in the order the readers pick them: gyr, acc, (mag), (time), (ref)."""
    return [3, 3, *((3,) if columns.mag is not None else ()), *((1,) if read_time else ()),
            *((4,) if columns.ref is not None else ())]


def _split_views(data: np.ndarray, widths: Sequence[int]) -> Iterator[np.ndarray]:
    k = 0
    for w in widths:
        yield data[:, k:k + w]
        k += w


def split_groups(data: np.ndarray, widths: Sequence[int]) -> list[np.ndarray]:
    """An (N, sum(widths)) table as one C-contiguous array per group of columns (copies)."""
    return [np.ascontiguousarray(v) for v in _split_views(data, widths)]


def _scaled(x: np.ndarray, factor: float, owned: bool) -> np.ndarray:
    """``x * factor``: ``x`` itself for a factor of 1, changed in place when ``owned``."""
    if factor == 1.0:
        return x if owned else x.copy()
    if owned and x.flags.c_contiguous:
        np.multiply(x, factor, out=x)
        return x
    return x * factor


def _first_undecodable_file(path: str | os.PathLike[str]) -> tuple[int, int] | None:
    """The 1-based line and the value of the first byte of a file that is not UTF-8, or None."""
    line = 1
    with open(path, "rb") as f:
        for raw in f:  # binary lines end at LF only; lone CRs inside them are line ends too
            found = first_undecodable(raw)
            if found is not None:
                return line + found[0] - 1, found[1]
            line += raw.replace(b"\r\n", b"\n").count(b"\r") + raw.endswith(b"\n")
    return None  # the file changed while it was read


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

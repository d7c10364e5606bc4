"""Hypothesis fuzzing of the CSV reader: only its documented errors, and exact round trips.

:func:`rotorfusion.io.read_csv` documents two kinds of failure: :class:`~rotorfusion.io.CsvError`
(unreadable content, with the line when one line is to blame) and a plain ``ValueError`` (missing
or ambiguous columns, bad options). Anything else escaping it, or any warning (pytest turns them
into errors), is a bug. Files built row by row are checked against a model of the rules written
here (an empty field is NaN, a field is a number when ``float`` takes it, times must be finite and
increase): the file reads back exactly when no row breaks a rule, and otherwise the error names a
line that does.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rotorfusion.io import CsvError, Recording, read_csv, write_csv
from rotorfusion.io.csv import find_columns
from rotorfusion.io.units import UnitError

FUZZ = settings(max_examples=250, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

SENSORS = [f"{s}_{a}" for s in ("gyr", "acc", "mag") for a in "xyz"]
HEADER = ",".join(["time", *SENSORS])
VALID = (HEADER + "\n" + "\n".join(f"{0.01 * i!r},0.1,-0.2,0.3,0.0,0.5,9.8,20.0,-3.0,-40.0"
                                     for i in range(6)) + "\n").encode()

#: Any float64: NaN, ±inf, subnormals, ±0, the largest finite values.
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True, width=64)

#: Field texts that ``float`` reads (or that are empty, hence NaN) ...
GOOD_TOKENS = ["", " ", "nan", "NaN", "-nan", "inf", "-Infinity", "1e999", "-0", "5e-324",
               "1.7976931348623157e308", " 2.5 ", "1_000", "\u0661\u0662"]  # (Arabic-Indic 12)
#: ... and texts it does not.
BAD_TOKENS = ["abc", "0x10", "1.2.3", "--1", "\x00", "\u00bd", "1e", "nan nan", "++2", "i"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz_csv")


def physical_lines(data: bytes) -> int:
    """Lines as the csv module counts them (LF, CRLF or a lone CR end one)."""
    return data.replace(b"\r\n", b"\n").count(b"\n") + data.replace(b"\r\n", b"").count(b"\r") + 1


def read_or_refuse(path: Path, **kwargs: object) -> Recording | ValueError:
    """``read_csv``'s result or its documented error; fails the test on anything else."""
    try:
        return read_csv(path, **kwargs)
    except ValueError as exc:  # anything else propagates and fails the test
        error = exc
    if isinstance(error, CsvError):
        assert str(error).startswith(str(path))
        if error.line is None:  # only a file without a header row (or damaged compressed data)
            assert str(error).endswith("is empty (no header row)") or "data are damaged" in str(error), error
        else:
            assert 1 <= error.line <= physical_lines(path.read_bytes()), error
    else:
        # a column or unit error (e.g. not a UnicodeDecodeError leaking out)
        assert type(error) in (ValueError, UnitError), repr(error)
    return error


# --- arbitrary bytes --------------------------------------------------------------------------

def _overwrite(base: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    b = bytearray(base)
    for pos, value in edits:
        b[pos % len(b)] = value
    return bytes(b if cut is None else b[:cut])


ARBITRARY_BYTES = st.one_of(
    st.binary(max_size=2000),
    st.text(max_size=400).map(lambda s: s.encode("utf-8", "surrogatepass")),
    st.binary(max_size=400).map(lambda tail: HEADER.encode() + b"\n" + tail),
    st.builds(_overwrite, st.just(VALID),
              st.lists(st.tuples(st.integers(0, len(VALID) - 1), st.integers(0, 255)), max_size=6),
              st.none() | st.integers(0, len(VALID))),
)


@FUZZ
@given(data=ARBITRARY_BYTES, rate=st.sampled_from([None, 100.0]))
def test_read_csv_arbitrary_bytes_only_documented_errors(folder: Path, data: bytes,
                                                         rate: float | None) -> None:
    path = folder / "bytes.csv"
    path.write_bytes(data)
    out = read_or_refuse(path, rate=rate)
    if isinstance(out, Recording):
        n = len(out)
        assert n >= 1
        assert out.gyr.shape == (n, 3)
        assert out.meta["lines"].shape == (n,)
        assert np.all(np.diff(out.meta["lines"]) > 0)  # rows in file order, none twice
    assert path.read_bytes() == data  # only read


# --- files built row by row, against a model of the rules -------------------------------------

def _value(token: str) -> float | None:
    """The number a field holds by the documented rule, or None if it is not one."""
    try:
        return float(token.strip() or "nan")
    except ValueError:
        return None


@st.composite
def row_files(draw: st.DrawFn) -> dict:
    """A header, then rows whose fields are good numbers, odd spellings or junk, some rows with
    the wrong number of fields, blank lines between; with the line number of every row."""
    delimiter = draw(st.sampled_from([",", ";", "\t", "|"]))
    names = ["time", *SENSORS[:draw(st.sampled_from([6, 9]))]]
    ncols = len(names)
    n = draw(st.integers(0, 12))
    lines = [f"# logger {draw(st.integers(0, 99))}", delimiter.join(names)]
    rows = []  # (file line, fields)
    t = draw(st.floats(-1e6, 1e6))
    for _ in range(n):
        if draw(st.integers(0, 9)) == 0:
            lines.append("")  # a blank line is not a row
        t += draw(st.sampled_from([0.01, 0.01, 0.01, 0.0, -0.5]))  # mostly increasing
        count = draw(st.sampled_from([ncols] * 12 + [ncols - 1, ncols + 1, 1]))
        fields = [repr(t) if j == 0 else repr(draw(st.floats(-100, 100))) for j in range(count)]
        for j in range(count):
            roll = draw(st.integers(0, 19))
            if roll == 0:
                fields[j] = draw(st.sampled_from(BAD_TOKENS))
            elif roll == 1:
                fields[j] = draw(st.sampled_from(GOOD_TOKENS))
            elif roll == 2:
                fields[j] = repr(draw(ANY_FLOAT))
        lines.append(delimiter.join(fields))
        if len(fields) > 1 or fields[0].strip():  # (a lone blank field is a blank line)
            rows.append((len(lines), fields))
    return {"text": "\n".join(lines) + "\n", "rows": rows, "ncols": ncols,
            "rate": draw(st.sampled_from([None, None, 50.0]))}


def _model(f: dict) -> tuple[set[int], list, bool]:
    """The documented rules applied to the rows: (lines that make the file fail, rows kept,
    whether the last row was dropped). A row with the wrong field count or a field that is not
    a number fails the file, unless it is the last row (cut short: dropped); a time that is not
    finite or does not exceed every earlier time is a held row, kept."""
    rows = list(f["rows"])
    dropped = False

    def breaks(fields: list[str]) -> bool:
        if len(fields) != f["ncols"]:
            return True
        values = [_value(x) for x in fields]
        if f["rate"] is not None:
            values = values[1:]  # the time column is not read
        return any(v is None for v in values)

    if len(rows) >= 2 and breaks(rows[-1][1]) and not any(breaks(x) for _, x in rows[:-1]):
        rows, dropped = rows[:-1], True
    bad = {line for line, fields in rows if breaks(fields)}
    return bad, rows, dropped


@FUZZ
@given(f=row_files())
def test_read_csv_reads_good_rows_exactly_and_names_a_bad_line(folder: Path, f: dict) -> None:
    path = folder / "rows.csv"
    path.write_text(f["text"], encoding="utf-8")
    # (the units are given: the rows are random numbers, the rules of the rows are tested here)
    out = read_or_refuse(path, rate=f["rate"], gyr_unit="rad/s", acc_unit="m/s2", mag_unit="uT",
                         time_unit=None if f["rate"] else "s")
    bad, rows, dropped = _model(f)
    if bad:
        assert isinstance(out, CsvError), "a file with a bad row was read"
        assert out.line in bad, (out, sorted(bad))
        return
    if not rows:
        assert isinstance(out, CsvError)
        assert "no data rows" in str(out) or "fields, but the header" in str(out)
        return
    values = np.array([[math.nan if j == 0 and f["rate"] else _value(x)
                        for j, x in enumerate(fields)] for _, fields in rows])
    if f["rate"] is None:
        t = values[:, 0]
        before = np.concatenate(([-np.inf], np.maximum.accumulate(np.where(np.isfinite(t), t, -np.inf))[:-1]))
        advancing = np.isfinite(t) & (t > before)  # (+inf exceeds every time but is held)
        if len(rows) == 1 or advancing.sum() < 2:
            assert isinstance(out, CsvError), out
            assert "single data row" in str(out) or "never advances" in str(out)
            assert out.line == rows[0][0]
            return
    assert isinstance(out, Recording), out
    assert len(out) == len(rows)
    assert any("dropped" in n for n in out.meta["notes"]) == dropped
    np.testing.assert_array_equal(out.meta["lines"], [line for line, _ in rows])
    np.testing.assert_array_equal(out.gyr, values[:, 1:4])
    np.testing.assert_array_equal(out.acc, values[:, 4:7])
    if f["ncols"] == 10:
        np.testing.assert_array_equal(out.mag, values[:, 7:10])
    else:
        assert out.mag is None
    if f["rate"] is None:
        np.testing.assert_array_equal(out.timestamps, values[:, 0])
        held = np.zeros(len(rows), bool) if out.held is None else out.held
        np.testing.assert_array_equal(held, ~advancing)


# --- the writer's files read back exactly -----------------------------------------------------

def _same_floats(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal, NaN where NaN, and the same sign of zero (the text carries no NaN payload)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    finite_or_inf = ~np.isnan(a)
    return (a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
            and np.array_equal(np.signbit(a[finite_or_inf]), np.signbit(b[finite_or_inf])))


@st.composite
def wild_recordings(draw: st.DrawFn) -> dict:
    n = draw(st.integers(2, 25))
    column = st.lists(ANY_FLOAT, min_size=n, max_size=n)
    cols: dict[str, object] = {}
    times = draw(st.lists(st.floats(allow_nan=False, allow_infinity=False, allow_subnormal=True),
                          min_size=n, max_size=n, unique=True))
    cols["t"] = sorted(times)
    sensors = SENSORS if draw(st.booleans()) else SENSORS[:6]
    for name in sensors:
        cols[name] = draw(column)
    if draw(st.booleans()):
        for c in "wxyz":
            cols[f"ref_q{c}"] = draw(column)
    if draw(st.booleans()):
        cols["movement"] = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    names = list(cols)
    order = draw(st.permutations(names))  # columns are found by name, in any order
    return {"columns": {k: np.asarray(cols[k]) for k in order},
            "delimiter": draw(st.sampled_from([",", ";", "\t", "|", " "])),
            "gyr_unit": draw(st.sampled_from(["rad/s", "deg/s"])),
            "acc_unit": draw(st.sampled_from(["m/s2", "g"]))}


@FUZZ
@given(r=wild_recordings())
def test_write_csv_then_read_csv_round_trips_wild_floats_exactly(folder: Path, r: dict) -> None:
    path = folder / "written.csv"
    cols = r["columns"]
    write_csv(path, cols, delimiter=r["delimiter"])
    rec = read_csv(path, gyr_unit=r["gyr_unit"], acc_unit=r["acc_unit"], mag_unit="uT", time_unit="s")
    assert rec.meta["delimiter"] == r["delimiter"]

    def stack(prefix: str, axes: str) -> np.ndarray:
        return np.column_stack([cols[f"{prefix}{a}"] for a in axes])

    g_scale = math.pi / 180.0 if r["gyr_unit"] == "deg/s" else 1.0
    a_scale = 9.80665 if r["acc_unit"] == "g" else 1.0
    with np.errstate(over="ignore"):  # huge readings in g or deg/s are inf in SI: as expected
        assert _same_floats(rec.gyr, stack("gyr_", "xyz") * g_scale)
        assert _same_floats(rec.acc, stack("acc_", "xyz") * a_scale)
    if "mag_x" in cols:
        assert _same_floats(rec.mag, stack("mag_", "xyz"))
    else:
        assert rec.mag is None
    assert _same_floats(rec.timestamps, cols["t"])
    if "ref_qw" in cols:
        assert _same_floats(rec.ref_quat, stack("ref_q", "wxyz"))
    else:
        assert rec.ref_quat is None
    if "movement" in cols:
        np.testing.assert_array_equal(rec.movement, cols["movement"])
    else:
        assert rec.movement is None


# --- column detection -------------------------------------------------------------------------

@FUZZ
@given(names=st.lists(st.one_of(st.text(max_size=12), st.sampled_from(["time", *SENSORS, "t",
                                                                         "gx", "ax", "ref_qw"])),
                      max_size=14))
def test_find_columns_arbitrary_header_gives_indices_or_value_error(names: list[str]) -> None:
    try:
        c = find_columns(names)
    except ValueError as exc:
        error = exc
    else:
        error = None
    if error is not None:
        assert type(error) is ValueError, repr(error)
        return
    used = [*c.gyr, *c.acc, *(c.mag or ()), *(() if c.time is None else (c.time,)), *(c.ref or ())]
    assert len(set(used)) == len(used)  # no column serves two quantities
    assert all(0 <= i < len(names) for i in used)


# --- what the fuzzing found, pinned --------------------------------------------------------------

def test_read_csv_ragged_first_row_is_named_not_the_delimiter(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    path.write_text("# logger\ntime,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z\n0.0,1,2,3\n0.1,1,2,3,4,5,6\n")
    with pytest.raises(CsvError, match="line 3: 4 fields, but the header has 7") as info:
        read_csv(path)
    assert info.value.line == 3


def test_read_csv_undecodable_byte_names_its_line(tmp_path: Path) -> None:
    path = tmp_path / "u.csv"
    # CR, CRLF and LF line ends, as the csv module counts them: the bad byte is on line 4
    path.write_bytes(b"t,gx,gy,gz,ax,ay,az\r0,1,2,3,4,5,6\r\n1,1,2,3,4,5,6\n2,1,\xff,3,4,5,6\n")
    with pytest.raises(CsvError, match=r"line 4: is not UTF-8 text \(byte 0xff\)") as info:
        read_csv(path)
    assert info.value.line == 4


def test_read_csv_huge_readings_become_inf_without_warning(tmp_path: Path) -> None:
    # (pytest turns warnings into errors: an overflow warning would fail here)
    path = tmp_path / "h.csv"
    path.write_text("t,gx,gy,gz,ax,ay,az\n-1.5e308,1e308,0,0,1.7e308,0,1\n1.5e308,0,0,0,0,0,-1e308\n")
    rec = read_csv(path, acc_unit="g", gyr_unit="deg/s", time_unit="s")
    np.testing.assert_array_equal(rec.timestamps, [-1.5e308, 1.5e308])  # increasing: accepted
    np.testing.assert_array_equal(rec.acc[:, 0], [math.inf, 0.0])
    np.testing.assert_array_equal(rec.acc[:, 2], [9.80665, -math.inf])
    assert rec.gyr[0, 0] == 1e308 * (math.pi / 180.0)

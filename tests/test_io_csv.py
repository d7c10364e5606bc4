"""The CSV reader and writer: column detection, units, errors with line numbers, atomic output.

Files are written here by hand (``repr`` of every number), so the reader is checked against the
numbers that went in, not against the writer.
"""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from rotorfusion.io import CsvError, Recording, read_csv, write_csv
from rotorfusion.io._atomic import atomic_output
from rotorfusion.io.csv import find_columns, guess_delimiter, resolve_units

AXES = ("x", "y", "z")


def write_text_csv(path: Path, header: list[str], rows: np.ndarray, *, delimiter: str = ",",
                   before: str = "") -> Path:
    lines = [delimiter.join(header)] + [delimiter.join(repr(float(v)) for v in row) for row in rows]
    path.write_text(before + "\n".join(lines) + "\n", encoding="utf-8")
    return path


def sample_data(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "time": np.cumsum(rng.uniform(0.005, 0.015, n)),
        "gyr": rng.normal(0.0, 1e-3, (n, 3)),  # still: the unit check has nothing to contradict
        "acc": rng.normal(0.0, 1.0, (n, 3)) + np.array([0.0, 0.0, 9.81]),
        "mag": rng.normal(0.0, 5.0, (n, 3)) + np.array([0.0, 20.0, -40.0]),
    }


def table(d: dict[str, np.ndarray], *parts: str) -> np.ndarray:
    cols = [d[p][:, None] if d[p].ndim == 1 else d[p] for p in parts]
    return np.hstack(cols)


@pytest.mark.parametrize(
    ("time_name", "pattern"),
    [("time", "gyr_{a},acc_{a},mag_{a}"), ("timestamp", "gyro_{a},accel_{a},magn_{a}"),
     ("t", "g{a},a{a},m{a}"), ("Time", "Gyr_{A},ACC_{A},Mag_{A}"),
     ("time (s)", "Gyroscope {A} (rad/s),Accelerometer {A} (m/s^2),Magnetometer {A} (uT)"),
     ("TIME_S", "gyr{a},acc{a}_m_s2,mag{a}_uT")],
)
def test_read_csv_detects_common_names(tmp_path: Path, time_name: str, pattern: str) -> None:
    d = sample_data(40)
    header = [time_name] + [p.format(a=ax, A=ax.upper()) for p in pattern.split(",") for ax in AXES]
    path = write_text_csv(tmp_path / "imu.csv", header, table(d, "time", "gyr", "acc", "mag"))
    rec = read_csv(path)
    assert isinstance(rec, Recording)
    np.testing.assert_array_equal(rec.timestamps, d["time"])
    np.testing.assert_array_equal(rec.gyr, d["gyr"])
    np.testing.assert_array_equal(rec.acc, d["acc"])
    np.testing.assert_array_equal(rec.mag, d["mag"])
    assert rec.rate is None
    assert rec.name == "imu"


def test_read_csv_column_order_does_not_matter(tmp_path: Path) -> None:
    d = sample_data(10)
    header = ["mz", "ay", "gx", "t", "my", "gz", "ax", "mx", "gy", "az"]
    src = {"mz": d["mag"][:, 2], "ay": d["acc"][:, 1], "gx": d["gyr"][:, 0], "t": d["time"],
           "my": d["mag"][:, 1], "gz": d["gyr"][:, 2], "ax": d["acc"][:, 0], "mx": d["mag"][:, 0],
           "gy": d["gyr"][:, 1], "az": d["acc"][:, 2]}
    rows = np.stack([src[h] for h in header], axis=1)
    rec = read_csv(write_text_csv(tmp_path / "x.csv", header, rows))
    np.testing.assert_array_equal(rec.gyr, d["gyr"])
    np.testing.assert_array_equal(rec.acc, d["acc"])
    np.testing.assert_array_equal(rec.mag, d["mag"])


@pytest.mark.parametrize("delimiter", [",", ";", "\t", "|", " "])
def test_read_csv_sniffs_delimiter(tmp_path: Path, delimiter: str) -> None:
    d = sample_data(15, seed=1)
    header = ["t", "gx", "gy", "gz", "ax", "ay", "az"]
    path = write_text_csv(tmp_path / "d.csv", header, table(d, "time", "gyr", "acc"),
                          delimiter=delimiter)
    rec = read_csv(path)
    assert rec.meta["delimiter"] == delimiter
    np.testing.assert_array_equal(rec.gyr, d["gyr"])
    np.testing.assert_array_equal(rec.acc, d["acc"])
    assert rec.mag is None


def test_read_csv_unit_suffixes_convert(tmp_path: Path) -> None:
    d = sample_data(20, seed=2)
    header = ["time_ms"] + [f"g{a}_dps" for a in AXES] + [f"acc_{a}_g" for a in AXES]
    d["time"] *= 1000.0
    d["acc"] /= 9.80665
    rows = table(d, "time", "gyr", "acc")
    rec = read_csv(write_text_csv(tmp_path / "u.csv", header, rows))
    assert rec.meta["units"] == {"gyr": "deg/s", "acc": "g", "mag": None, "time": "ms"}
    np.testing.assert_allclose(rec.gyr, np.radians(d["gyr"]), rtol=1e-15)
    np.testing.assert_allclose(rec.acc, d["acc"] * 9.80665, rtol=1e-15)
    np.testing.assert_allclose(rec.timestamps, d["time"] / 1000.0, rtol=1e-15)


def test_read_csv_explicit_units_override_suffixes(tmp_path: Path) -> None:
    d = sample_data(20, seed=3)
    header = ["t_us"] + [f"gyr_{a}_dps" for a in AXES] + [f"a{a}" for a in AXES]
    rows = table(d, "time", "gyr", "acc")
    rec = read_csv(write_text_csv(tmp_path / "u.csv", header, rows), gyr_unit="rad/s",
                   acc_unit="g", time_unit="s")
    np.testing.assert_array_equal(rec.gyr, d["gyr"])
    np.testing.assert_allclose(rec.acc, d["acc"] * 9.80665, rtol=1e-15)
    np.testing.assert_array_equal(rec.timestamps, d["time"])
    # without the explicit unit the name's "us" is contradicted by the data (10 ms steps as µs
    # would be 100 kHz): refused, naming the option, never read as µs
    with pytest.raises(ValueError, match=r"column name says us.*--time-unit"):
        read_csv(tmp_path / "u.csv", gyr_unit="rad/s")


def test_read_csv_explicit_mapping(tmp_path: Path) -> None:
    d = sample_data(12, seed=4)
    header = ["clock", "w1", "w2", "w3", "f1", "f2", "f3", "b1", "b2", "b3"]
    path = write_text_csv(tmp_path / "m.csv", header, table(d, "time", "gyr", "acc", "mag"))
    with pytest.raises(ValueError, match="no gyr columns") as info:
        read_csv(path)
    assert "'w1'" in str(info.value)
    assert "'clock'" in str(info.value)
    rec = read_csv(path, gyr="W1, w2,w3", acc=["f1", "f2", "f3"], mag="b1,b2,b3", time="CLOCK")
    np.testing.assert_array_equal(rec.gyr, d["gyr"])
    np.testing.assert_array_equal(rec.acc, d["acc"])
    np.testing.assert_array_equal(rec.mag, d["mag"])
    np.testing.assert_array_equal(rec.timestamps, d["time"])
    with pytest.raises(ValueError, match="no column named 'w4'"):
        read_csv(path, gyr="w1,w2,w4", acc="f1,f2,f3", time="clock")
    with pytest.raises(ValueError, match="needs 3 column names"):
        read_csv(path, gyr="w1,w2", acc="f1,f2,f3", time="clock")


def test_read_csv_rate_instead_of_time(tmp_path: Path) -> None:
    d = sample_data(8, seed=5)
    header = ["gx", "gy", "gz", "ax", "ay", "az"]
    path = write_text_csv(tmp_path / "r.csv", header, table(d, "gyr", "acc"))
    with pytest.raises(ValueError, match="no time column") as info:
        read_csv(path)
    assert "'gx'" in str(info.value)
    rec = read_csv(path, rate=100.0)
    assert rec.rate == 100.0
    assert rec.timestamps is None
    np.testing.assert_allclose(rec.time, np.arange(8) / 100.0, rtol=0, atol=0)
    with pytest.raises(ValueError, match="either a time column or a rate"):
        read_csv(path, time="gx", rate=100.0)


def test_read_csv_no_mag_ignores_magnetometer(tmp_path: Path) -> None:
    d = sample_data(8, seed=6)
    header = ["t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"]
    path = write_text_csv(tmp_path / "n.csv", header, table(d, "time", "gyr", "acc", "mag"))
    assert read_csv(path, no_mag=True).mag is None


def test_read_csv_reference_and_movement(tmp_path: Path) -> None:
    d = sample_data(6, seed=7)
    ref = np.array([[1.0, 0, 0, 0], [math.nan] * 4, [0.5, 0.5, 0.5, 0.5]] * 2)
    move = ["0", "1", "true", "False", "", "yes"]
    header = "t,gx,gy,gz,ax,ay,az,ref_qw,ref_qx,ref_qy,ref_qz,movement"
    lines = [header] + [",".join([*(repr(float(v)) for v in table(d, "time", "gyr", "acc")[i]),
                                  *(repr(float(v)) for v in ref[i]), move[i]]) for i in range(6)]
    path = tmp_path / "ref.csv"
    path.write_text("\n".join(lines) + "\n")
    rec = read_csv(path, frame="NED")
    np.testing.assert_array_equal(rec.ref_quat, ref)
    np.testing.assert_array_equal(rec.movement, [False, True, True, False, False, True])
    assert rec.frame == "NED"


def test_read_csv_empty_field_is_nan(tmp_path: Path) -> None:
    path = tmp_path / "e.csv"
    path.write_text("t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,6\n0.01,1,,3,4,5,6\n0.02, nan ,2,3,4,5,6\n")
    rec = read_csv(path, gyr_unit="rad/s")
    expected = np.array([[1.0, 2, 3], [1, math.nan, 3], [math.nan, 2, 3]])
    np.testing.assert_array_equal(rec.gyr, expected)


def test_read_csv_skips_comments_blank_lines_and_bom(tmp_path: Path) -> None:
    path = tmp_path / "c.csv"
    path.write_text("\ufeff# logger v1\n# 100 Hz\nt;gx;gy;gz;ax;ay;az\n0;1;2;3;4;5;6\n\n0.01;1;2;3;4;5;6\n",
                    encoding="utf-8")
    rec = read_csv(path, gyr_unit="rad/s")
    assert len(rec) == 2
    np.testing.assert_array_equal(rec.meta["lines"], [4, 6])


def test_read_csv_ragged_row_names_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,6\n\n1,1,2,3,4,5\n2,1,2,3,4,5,6\n")
    with pytest.raises(CsvError, match="line 4: 6 fields, but the header has 7") as info:
        read_csv(path)
    assert info.value.line == 4


def test_read_csv_bad_number_late_in_file_names_line(tmp_path: Path) -> None:
    # more rows than one conversion chunk, with a comment and a blank line shifting line numbers
    n = 70_000
    rows = ["0.0,0.0,0.0,0.0,0.0,9.8"] * n
    rows[n - 3] = "0.0,0.0,0.0,oops,0.0,9.8"
    path = tmp_path / "late.csv"
    path.write_text("# comment\ngx,gy,gz,ax,ay,az\n\n" + "\n".join(rows) + "\n")
    with pytest.raises(CsvError) as info:
        read_csv(path, rate=100.0)
    assert info.value.line == 3 + (n - 3) + 1
    assert "column 'ax': 'oops' is not a number" in str(info.value)


def test_read_csv_repeated_or_backwards_time_is_held_not_refused(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,9.8\n0.01,0,0,0,0,0,9.8\n0.01,0,0,0,0,0,9.8\n"
                    "0.005,0,0,0,0,0,9.8\n,0,0,0,0,0,9.8\n0.02,0,0,0,0,0,9.8\n")
    rec = read_csv(path)
    assert rec.held.tolist() == [False, False, True, True, True, False]
    np.testing.assert_array_equal(rec.timestamps[[0, 1, 5]], [0.0, 0.01, 0.02])
    note = next(n for n in rec.meta["notes"] if "held" in n)
    assert note.startswith("line 4: the time ('t') does not advance: 0.01 after 0.01 on line 3")
    assert "3 rows like it held" in note
    assert "--rate" in note
    assert "np." not in note


def test_read_csv_infinite_time_is_held_like_nan(tmp_path: Path) -> None:
    # (+inf exceeds every earlier time, yet is no time: it was passed on, and Recording refused it
    # without a line)
    path = tmp_path / "t.csv"
    path.write_text("t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,9.8\n0.01,0,0,0,0,0,9.8\ninf,0,0,0,0,0,9.8\n"
                    "0.02,0,0,0,0,0,9.8\n-inf,0,0,0,0,0,9.8\n0.03,0,0,0,0,0,9.8\n")
    rec = read_csv(path)
    assert rec.held.tolist() == [False, False, True, False, True, False]
    note = next(n for n in rec.meta["notes"] if "held" in n)
    assert note.startswith("line 4: the time ('t') is not a finite number")
    path.write_text("t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,9.8\ninf,0,0,0,0,0,9.8\n")
    with pytest.raises(CsvError, match=r"line 2: the time .* never advances"):
        read_csv(path)


@pytest.mark.parametrize(
    ("content", "match"),
    [(b"", "empty"), (b"\n\n# only a comment\n", "empty"),
     (b"t,gx,gy,gz,ax,ay,az\n", "no data rows"),
     (b"t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,6\n", "single data row"),
     (b"t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,6\n\xff\xfe\x00garbage\n", "not UTF-8"),
     (b"t,gx,gy,gz,ax,ay,az\n0,1,2,3,4,5,6\n1,1\x00,2,3,4,5,6\n2,1,2,3,4,5,6\n", "line 3"),
     (b"onlyonecolumn\n1\n2\n", "delimiter")],
)
def test_read_csv_unreadable_content_raises(tmp_path: Path, content: bytes, match: str) -> None:
    path = tmp_path / "x.csv"
    path.write_bytes(content)
    with pytest.raises(CsvError, match=match):
        read_csv(path)


def test_read_csv_ambiguous_columns_raise(tmp_path: Path) -> None:
    path = tmp_path / "a.csv"
    path.write_text("t,gx,gy,gz,gyr_x,ax,ay,az\n0,1,2,3,4,5,6,7\n1,1,2,3,4,5,6,7\n")
    with pytest.raises(ValueError, match="several columns could be gyr x: 'gx', 'gyr_x'"):
        read_csv(path)
    path.write_text("t,gx,gy,ax,ay,az\n0,1,2,3,4,5\n1,1,2,3,4,5\n")
    with pytest.raises(ValueError, match="no gyr z column"):
        read_csv(path)


def test_read_csv_missing_file_raises(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        read_csv(tmp_path / "nope.csv")


def test_read_csv_leaves_file_unchanged(tmp_path: Path) -> None:
    d = sample_data(30, seed=8)
    path = write_text_csv(tmp_path / "k.csv", ["t", "gx", "gy", "gz", "ax", "ay", "az"],
                          table(d, "time", "gyr", "acc"))
    before, mtime = path.read_bytes(), path.stat().st_mtime_ns
    read_csv(path)
    assert path.read_bytes() == before
    assert path.stat().st_mtime_ns == mtime
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.csv"]


def test_find_columns_reports_suffix_units() -> None:
    c = find_columns(["Time (ms)", "gx_dps", "gy_dps", "gz_dps", "ax", "ay", "az", "ref_w", "ref_x",
                      "ref_y", "ref_z"])
    assert (c.gyr, c.acc, c.mag, c.time, c.ref) == ((1, 2, 3), (4, 5, 6), None, 0, (7, 8, 9, 10))
    assert c.suffix_units == {"gyr": "deg/s", "time": "ms"}
    units = resolve_units(c, acc_unit="g")
    assert units == {"gyr": "deg/s", "acc": "g", "mag": "uT", "time": "ms"}
    with pytest.raises(ValueError, match="gyr_unit must be one of"):
        resolve_units(c, gyr_unit="rpm")


def test_find_columns_refuses_one_column_for_two_quantities() -> None:
    with pytest.raises(ValueError, match="more than one quantity"):
        find_columns(["t", "gx", "gy", "gz", "ax", "ay", "az"], acc="gx,ay,az")


def test_guess_delimiter_prefers_consistent_split() -> None:
    assert guess_delimiter(["time;gx;gy", "0,5;1,2;3,4"]) == ";"  # decimal commas
    assert guess_delimiter(["a\tb\tc"]) == "\t"
    with pytest.raises(ValueError, match="single column"):
        guess_delimiter(["abc", "1"])


def test_write_csv_round_trips_exactly(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    x = rng.normal(size=50) * 10.0 ** rng.integers(-300, 300, 50)
    x[[3, 7]] = [math.nan, math.inf]
    flags = rng.integers(0, 2, 50).astype(bool)
    path = tmp_path / "o.csv"
    write_csv(path, {"x": x, "ok": flags, "i": np.arange(50)})
    lines = path.read_text().splitlines()
    assert lines[0] == "x,ok,i"
    back = np.array([float(ln.split(",")[0]) for ln in lines[1:]])
    np.testing.assert_array_equal(back, x)
    assert [ln.split(",")[1] for ln in lines[1:]] == [str(int(f)) for f in flags]
    assert [ln.split(",")[2] for ln in lines[1:]] == [str(i) for i in range(50)]


def test_write_csv_formats_and_reads_back(tmp_path: Path) -> None:
    d = sample_data(25, seed=10)
    cols = {"t": d["time"], **{f"g{a}": d["gyr"][:, i] for i, a in enumerate(AXES)},
            **{f"a{a}": d["acc"][:, i] for i, a in enumerate(AXES)}}
    path = tmp_path / "f.csv"
    write_csv(path, cols, formats={"gx": "%.3f"})
    rec = read_csv(path)
    np.testing.assert_allclose(rec.gyr[:, 0], d["gyr"][:, 0], rtol=0, atol=5e-4)
    np.testing.assert_array_equal(rec.gyr[:, 1:], d["gyr"][:, 1:])
    np.testing.assert_array_equal(rec.acc, d["acc"])


def test_write_csv_failure_leaves_no_partial_file(tmp_path: Path) -> None:
    path = tmp_path / "out.csv"
    path.write_text("previous content\n")
    calls = []

    def fail_on_second_chunk(n: int) -> None:
        calls.append(n)
        if len(calls) == 2:
            raise RuntimeError("disk full (simulated)")

    with pytest.raises(RuntimeError, match="simulated"):
        write_csv(path, {"x": np.arange(200_000, dtype=float)}, progress=fail_on_second_chunk)
    assert path.read_text() == "previous content\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]
    def interrupted_write() -> None:
        with atomic_output(tmp_path / "new.csv") as f:
            f.write("half a row")
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        interrupted_write()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_write_csv_missing_folder_raises(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        write_csv(tmp_path / "no" / "such" / "dir.csv", {"x": [1.0]})
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("columns", "match"),
    [({}, "non-empty"), ({"a": [1.0, 2.0], "b": [1.0]}, "equal lengths"),
     ({"a,b": [1.0]}, "without ','"), ({"a": [[1.0, 2.0]]}, "must be 1-D"),
     ({"a": ["x"]}, "must hold numbers")],
)
def test_write_csv_rejects_bad_columns(tmp_path: Path, columns: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        write_csv(tmp_path / "x.csv", columns)
    assert not (tmp_path / "x.csv").exists()


def test_atomic_output_gives_default_permissions(tmp_path: Path) -> None:
    mask = os.umask(0o022)
    os.umask(mask)
    with atomic_output(tmp_path / "p.csv") as f:
        f.write("x\n")
    assert stat.S_IMODE((tmp_path / "p.csv").stat().st_mode) == 0o666 & ~mask


def test_subnormal_time_steps_are_refused_as_a_unit_error_not_a_crash(tmp_path):
    """Steps of 5e-324 (found by Hypothesis) underflow to 0 s when read as ns: no sampling rate
    fits any time unit, which must be said as such (it was a ZeroDivisionError)."""
    from rotorfusion.io.units import UnitError

    n = 20
    lines = ["time,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z"]
    lines += [f"{float(i * 5e-324)!r},0,0,0,0,0,9.81" for i in range(n)]
    path = tmp_path / "sub.csv"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(UnitError, match=r"time.*no sampling rate"):
        read_csv(path)

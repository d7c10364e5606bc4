"""Streamed reading and writing (:mod:`rotorfusion.io.stream`, :mod:`rotorfusion.io.csvtext`,
the NPZ/HDF5/Parquet sources of :mod:`rotorfusion.chunked`): the same bytes as one pass."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from test_chunked import simulated  # the chunked tests' simulated recording (time, gyr, acc, mag)

from rotorfusion import cli
from rotorfusion.chunked import estimated_rows, process_chunked
from rotorfusion.io.csvtext import format_rows
from rotorfusion.io.stream import Gather, chunks, npz_members, read_npz_member, read_npz_rows
from rotorfusion.pipeline import RunOptions, process_file

pa = pytest.importorskip("pyarrow")
pc = pytest.importorskip("pyarrow.csv")
pq = pytest.importorskip("pyarrow.parquet")

RATE = 100.0


def pyarrow_text(cols: dict[str, np.ndarray], decimals: dict[str, int]) -> bytes:
    with np.errstate(over="ignore", invalid="ignore"):
        table = {k: (np.round(v, decimals[k]) if k in decimals else
                     v.astype(np.uint8) if v.dtype.kind == "b" else v) for k, v in cols.items()}
    buf = io.BytesIO()
    pc.write_csv(pa.table(table), buf, write_options=pc.WriteOptions(include_header=False,
                                                                      quoting_style="none"))
    return buf.getvalue()


@pytest.mark.parametrize("decimals", [None, 0, 2, 4, 6, 8, 9])
def test_csvtext_is_pyarrows_text_byte_for_byte(decimals: int | None) -> None:
    rng = np.random.default_rng(decimals or 11)
    x = rng.standard_normal(20_000) * 10.0 ** rng.integers(-10, 10, 20_000)
    edges = [0.0, -0.0, 1.0, -1.0, 0.5, 1e-6, 9.99e-7, -1e-9, 5e-7, 99_999_999.5, 1e8, 1e9, 1.7e9 + 0.25,
             123456.789, np.nan, np.inf, -np.inf, 0.1 + 0.2, -180.0, 179.9999995, 1e300, 5e-324]
    x = np.concatenate([x, edges, np.round(x, 3)])
    dec = {} if decimals is None else {"x": decimals}
    assert format_rows({"x": x}, decimals=dec) == pyarrow_text({"x": x}, dec)


def test_csvtext_orientation_table_with_times_flags_and_nan_rows() -> None:
    rng = np.random.default_rng(3)
    n = 5000
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:40] = np.nan
    flags = rng.integers(0, 300, n).astype(np.uint16)
    for t in (np.arange(n) / RATE, 5.0 + np.cumsum(rng.uniform(0.8, 1.2, n)) / RATE,
              np.arange(n) / 300.0):
        cols = {"time": t, "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3],
                "roll": rng.uniform(-180, 180, n), "valid": flags < 3, "flags": flags}
        dec = {"qw": 9, "qx": 9, "qy": 9, "qz": 9, "roll": 6}
        assert format_rows(cols, decimals=dec) == pyarrow_text(cols, dec)
    big = rng.integers(-10**15, 10**15, 100)
    assert format_rows({"i": big}) == pyarrow_text({"i": big}, {})


def test_chunks_of_any_batches_are_the_rows_in_order() -> None:
    rng = np.random.default_rng(0)
    data = rng.standard_normal((1000, 7))
    cuts = np.sort(rng.choice(np.arange(1, 1000), 30, replace=False))
    batches = [[b[:, j] for j in range(7)] for b in np.split(data, cuts)]
    for rows in (1, 7, 64, 999, 1000, 5000):
        got = [[p.copy() for p in parts] for parts in chunks(iter(batches), [3, 3, 1], rows)]
        assert all(len(g[0]) == rows for g in got[:-1])
        np.testing.assert_array_equal(np.concatenate([np.hstack(g) for g in got]), data)
    whole = Gather([3, 4], 10)  # (grows past its first estimate)
    for b in batches:
        whole.add(b)
    np.testing.assert_array_equal(np.hstack(whole.arrays()), data)
    assert all(a.flags.c_contiguous for a in whole.arrays())


def test_npz_members_are_read_in_place_like_np_load(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    arrays = {"gyr": rng.standard_normal((101, 3)), "acc": np.asfortranarray(rng.standard_normal((101, 3))),
              "time": np.arange(101, dtype=np.float32), "rate": np.array(100.0), "frame": np.array("NED"),
              "flags": np.arange(101, dtype=">u2")}
    np.savez(tmp_path / "a.npz", **arrays)  # type: ignore[arg-type]
    members = npz_members(tmp_path / "a.npz")
    assert members is not None
    assert set(members) == set(arrays)
    with open(tmp_path / "a.npz", "rb") as f:
        for k, v in arrays.items():
            np.testing.assert_array_equal(read_npz_member(f, members[k]), v)
        np.testing.assert_array_equal(read_npz_rows(f, members["acc"], 17, 60), arrays["acc"][17:60])
        np.testing.assert_array_equal(read_npz_rows(f, members["gyr"], 0, 5), arrays["gyr"][:5])
    np.savez_compressed(tmp_path / "c.npz", **arrays)  # type: ignore[arg-type]
    assert npz_members(tmp_path / "c.npz") is None  # (deflated: read whole by numpy)
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 not a zip")
    assert npz_members(tmp_path / "bad.npz") is None


@pytest.mark.parametrize("case", ["timed_ms", "rate_in_file", "six_axis"])
def test_chunked_npz_equals_whole_npz(tmp_path: Path, case: str) -> None:
    t, g, a, m = simulated(12.0, 5)
    arrays: dict[str, np.ndarray] = {"gyr": np.degrees(g), "acc": a}
    reader: dict[str, object] = {"gyr_unit": "deg/s"}
    if case == "timed_ms":
        arrays["time"] = t * 1e3
        reader["time_unit"] = "ms"
    else:
        arrays["rate"] = np.array(RATE)
    if case != "six_axis":
        arrays["mag"] = m
    src = tmp_path / "in.npz"
    np.savez(src, **arrays)  # type: ignore[arg-type]
    assert estimated_rows(src) == len(g)  # (> STREAM_MIN_ROWS would stream it by default)
    for out in ("whole.csv", "whole.parquet"):
        process_file(src, tmp_path / out, RunOptions(reader=reader, euler=True))
        chunked_out = tmp_path / out.replace("whole", "chunked")
        s = process_chunked(src, chunked_out, RunOptions(reader=reader, euler=True), chunk_rows=257)
        assert chunked_out.read_bytes() == (tmp_path / out).read_bytes()
        assert s.rows == len(g)


def test_chunked_npz_refuses_compressed_and_bad_times(tmp_path: Path) -> None:
    t, g, a, _m = simulated(3.0, 6)
    np.savez_compressed(tmp_path / "c.npz", gyr=g, acc=a, time=t)
    with pytest.raises(ValueError, match="compressed NPZ"):
        process_chunked(tmp_path / "c.npz", tmp_path / "o.csv", RunOptions(), chunk_rows=100)
    t2 = t.copy()
    t2[150] = t2[149]  # a repeated time: read_npz refuses it, so do the chunks (across an edge too)
    np.savez(tmp_path / "r.npz", gyr=g, acc=a, time=t2)
    with pytest.raises(ValueError, match="row 150"):
        process_chunked(tmp_path / "r.npz", tmp_path / "o.csv", RunOptions(), chunk_rows=150)
    assert not (tmp_path / "o.csv").exists()


def test_chunked_broad_hdf5_equals_whole(tmp_path: Path) -> None:
    h5py = pytest.importorskip("h5py")
    _, g, a, m = simulated(8.0, 7)
    n = len(g)
    src = tmp_path / "trial.hdf5"
    with h5py.File(src, "w") as f:
        f["imu_gyr"], f["imu_acc"], f["imu_mag"] = g, a, m
        f["opt_quat"] = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        f["movement"] = np.ones(n, dtype=bool)
        f["opt_pos"] = np.zeros((n, 3))
        f.attrs["sampling_rate"] = RATE
    assert estimated_rows(src) == n
    process_file(src, tmp_path / "whole.csv", RunOptions())
    process_chunked(src, tmp_path / "chunked.csv", RunOptions(), chunk_rows=333)
    assert cli.main(["run", str(src), "-o", str(tmp_path / "cli.csv"), "-q", "--chunk-rows", "500"]) == 0
    assert (tmp_path / "cli.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert (tmp_path / "chunked.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()


def test_chunked_parquet_output_is_byte_identical_to_one_pass(tmp_path: Path) -> None:
    t, g, a, m = simulated(30.0, 8)
    cols = {"time": t, **{f"gyr_{x}": g[:, i] for i, x in enumerate("xyz")},
            **{f"acc_{x}": a[:, i] for i, x in enumerate("xyz")},
            **{f"mag_{x}": m[:, i] for i, x in enumerate("xyz")}}
    src = tmp_path / "in.parquet"
    pq.write_table(pa.table(cols), src, row_group_size=700)
    process_file(src, tmp_path / "whole.parquet", RunOptions())
    for rows in (999, 3000):
        process_chunked(src, tmp_path / "chunked.parquet", RunOptions(), chunk_rows=rows)
        assert (tmp_path / "chunked.parquet").read_bytes() == (tmp_path / "whole.parquet").read_bytes()


def test_fast_csv_reader_gives_the_python_parsers_rows(tmp_path: Path) -> None:
    import gzip

    t, g, a, m = simulated(3.0, 9)
    rows = [",".join(map(repr, np.hstack([t[i], g[i], a[i], m[i]]).tolist())) for i in range(len(t))]
    header = "time,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z"
    empty = list(rows)
    empty[100] = "," * 9  # a row of empty fields is a row (of missing samples)
    blank = list(rows)
    blank[100] = ""  # a blank line is not a row
    for name, lines in (("plain", rows), ("empty", empty), ("blank", blank)):
        text = (header + "\n" + "\n".join(lines) + "\n").encode()
        (tmp_path / f"{name}.csv").write_bytes(text)
        (tmp_path / f"{name}.csv.gz").write_bytes(gzip.compress(text))  # (the Python parser)
        for src in (f"{name}.csv", f"{name}.csv.gz"):
            assert cli.main(["run", str(tmp_path / src), "-o", str(tmp_path / f"{src}.out.csv"),
                             "-q"]) == 0
        fast = (tmp_path / f"{name}.csv.out.csv").read_bytes()
        assert fast == (tmp_path / f"{name}.csv.gz.out.csv").read_bytes()
        assert fast.count(b"\n") == len(lines) + 1 - (name == "blank")
    with pytest.raises(ValueError, match="blank lines"):
        process_chunked(tmp_path / "blank.csv", tmp_path / "c.csv", RunOptions(), chunk_rows=50)


def test_chunked_csv_with_units_found_from_the_data_equals_whole(tmp_path: Path) -> None:
    t, g, a, m = simulated(20.0, 10)
    names = ["t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"]  # (no unit suffixes)
    table = np.column_stack([t * 1e3, np.degrees(g), a / 9.80665, m * 1e-2])  # ms, deg/s, g, G
    src = tmp_path / "in.csv"
    src.write_text(",".join(names) + "\n" + "\n".join(",".join(map(repr, r)) for r in table.tolist())
                   + "\n")
    process_file(src, tmp_path / "whole.csv", RunOptions())
    s = process_chunked(src, tmp_path / "chunked.csv", RunOptions(), chunk_rows=700)
    assert (tmp_path / "chunked.csv").read_bytes() == (tmp_path / "whole.csv").read_bytes()
    assert any("deg/s" in note for note in s.notes)

"""Bad files on the command line: one clear error and nothing touched, or a correct result.

Every error case writes its input into the test's ``tmp_path`` and runs ``rotorfusion run`` in a
subprocess: exit status 2, exactly one line on stderr (no traceback), no output file and no
temporary file left in the folder, the input byte-identical (SHA-256 before and after). The same
cases run once more in-process against an output that already exists, which must survive, with
warnings turned into errors (so a leaked file handle or an overflow warning fails too). Good
files with missing samples, and a 100 MB file, must give one output row per input row, equal to
:func:`rotorfusion.fuse` on the numbers that were written. ``stream`` must survive bytes that are
not text.

The corrupted NPZ and HDF5 sweeps at the end feed the readers truncated and byte-flipped copies of
valid files (seeded): each must be read or refused with a ``ValueError``, never anything else.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import rotorfusion as rf
from rotorfusion import cli
from rotorfusion.io import read_npz
from rotorfusion.simulate import SensorNoise, imu_from_trajectory, random_motion

RATE = 100.0
HEADER = ["time", *(f"{s}_{a}" for s in ("gyr", "acc", "mag") for a in "xyz")]


# --- helpers ----------------------------------------------------------------------------------

def recording(n: int = 40, seed: int = 0) -> dict[str, np.ndarray]:
    """``n`` samples of a noisy simulated MARG sensor, with slightly irregular times (s)."""
    sim = imu_from_trajectory(random_motion(n / RATE + 0.05, RATE, seed=seed), RATE,
                              noise=SensorNoise.mpu9250(RATE), seed=seed)
    rng = np.random.default_rng(seed)
    t = 3.0 + np.cumsum(rng.uniform(0.8, 1.2, n)) / RATE
    return {"time": t, "gyr": sim.gyr[:n], "acc": sim.acc[:n], "mag": sim.mag[:n]}


def table(d: dict[str, np.ndarray]) -> np.ndarray:
    return np.column_stack([d["time"], d["gyr"], d["acc"], d["mag"]])


def csv_lines(d: dict[str, np.ndarray]) -> list[str]:
    """Header and rows, every number as its ``repr`` (reads back exactly)."""
    return [",".join(HEADER), *(",".join(map(repr, row)) for row in table(d).tolist())]


def write_lines(path: Path, lines: list[str]) -> Path:
    path.write_text("\n".join(lines) + "\n")
    return path


def run(*args: str | Path, cwd: Path, stdin: bytes | None = None,
        env: dict[str, str] | None = None, **kwargs: object) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rotorfusion", *map(str, args)], cwd=cwd,
                          input=stdin, capture_output=True, timeout=300,
                          env=None if env is None else {**os.environ, **env}, **kwargs)


def snapshot(folder: Path) -> dict[str, str]:
    """Name → SHA-256 of every file in ``folder``: what a failed run must leave as it was."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def assert_one_line_error(status: int, stderr: str, fragments: list[str]) -> None:
    assert status == 2, stderr
    assert "Traceback" not in stderr, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("rotorfusion: error: "), stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


def read_output(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        names = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}


def quats(out: dict[str, np.ndarray]) -> np.ndarray:
    return np.column_stack([out[k] for k in ("qw", "qx", "qy", "qz")])


def hdf5_trial(n: int = 50, seed: int = 0) -> bytes:
    """A small BROAD-layout HDF5 file, as bytes (no time stamps in it: the bytes are repeatable)."""
    h5py = pytest.importorskip("h5py")
    d = recording(n, seed)
    q = np.random.default_rng(seed).normal(size=(n, 4))
    buf = io.BytesIO()
    with h5py.File(buf, "w", track_order=False) as f:
        for name, arr in (("imu_gyr", d["gyr"]), ("imu_acc", d["acc"]), ("imu_mag", d["mag"]),
                          ("movement", np.ones(n, bool)), ("opt_quat", q)):
            f.create_dataset(name, data=arr, track_times=False)
        f.attrs["sampling_rate"] = RATE
    return buf.getvalue()


def npz_bytes(d: dict[str, np.ndarray], compress: bool) -> bytes:
    buf = io.BytesIO()
    (np.savez_compressed if compress else np.savez)(buf, gyr=d["gyr"], acc=d["acc"],
                                                   mag=d["mag"], time=d["time"])
    return buf.getvalue()


# --- the error cases: each writes its input and returns (input name, fragments of the error) --

def _csv_cut_mid_row(tmp: Path) -> tuple[str, list[str]]:
    lines = csv_lines(recording())
    text = "\n".join(lines[:26]) + "\n"
    row = lines[26]  # data row 26, file line 27: cut two characters into its fourth field
    cut = [i for i, c in enumerate(row) if c == ","][2] + 3
    (tmp / "in.csv").write_text(text + row[:cut])
    return "in.csv", ["in.csv, line 27: 4 fields, but the header has 10"]


def _csv_too_many_fields(tmp: Path) -> tuple[str, list[str]]:
    lines = csv_lines(recording())
    lines[7] += ",0.5"
    write_lines(tmp / "in.csv", lines)
    return "in.csv", ["in.csv, line 8: 11 fields, but the header has 10"]


def _csv_too_few_fields(tmp: Path) -> tuple[str, list[str]]:
    lines = csv_lines(recording())
    lines[12] = lines[12].rsplit(",", 3)[0]
    write_lines(tmp / "in.csv", lines)
    return "in.csv", ["in.csv, line 13: 7 fields, but the header has 10"]


def _csv_binary_garbage(tmp: Path) -> tuple[str, list[str]]:
    (tmp / "in.csv").write_bytes(np.random.default_rng(1).bytes(4096))
    return "in.csv", ["in.csv, line", "is not UTF-8 text"]


def _csv_text_garbage(tmp: Path) -> tuple[str, list[str]]:
    (tmp / "in.csv").write_text("Dear diary,\ntoday the sensor said nothing useful.\n" * 20)
    return "in.csv", ["no gyr columns", "'Dear diary'"]


def _csv_one_column_text(tmp: Path) -> tuple[str, list[str]]:
    (tmp / "in.csv").write_text("hello\nworld\n")
    return "in.csv", ["in.csv, line 1: could not find the field delimiter"]


def _csv_empty(tmp: Path) -> tuple[str, list[str]]:
    (tmp / "in.csv").write_bytes(b"")
    return "in.csv", ["in.csv: is empty (no header row)"]


def _csv_header_only(tmp: Path) -> tuple[str, list[str]]:
    write_lines(tmp / "in.csv", [",".join(HEADER), "", ""])
    return "in.csv", ["in.csv, line 1: no data rows after the header"]


def _csv_nan_time(tmp: Path) -> tuple[str, list[str]]:
    lines = csv_lines(recording())
    lines[5] = "," + lines[5].split(",", 1)[1]  # empty time field
    write_lines(tmp / "in.csv", lines)
    return "in.csv", ["in.csv, line 6: the time ('time') is not a finite number"]


def _csv_time_backwards(tmp: Path) -> tuple[str, list[str]]:
    d = recording()
    d["time"][20] = d["time"][10]  # a clock that jumps back
    write_lines(tmp / "in.csv", csv_lines(d))
    return "in.csv", ["in.csv, line 22: the time ('time') does not increase",
                      f"after {d['time'][19]!r} on line 21"]


def _csv_time_duplicated(tmp: Path) -> tuple[str, list[str]]:
    d = recording()
    d["time"][30] = d["time"][29]
    write_lines(tmp / "in.csv", csv_lines(d))
    return "in.csv", ["in.csv, line 32: the time ('time') does not increase", "on line 31"]


KEPT_CASES: dict[str, Callable[[Path], tuple[str, list[str]]]] = {
    "csv cut mid-row": _csv_cut_mid_row,
    "csv empty time": _csv_nan_time,
    "csv time backwards": _csv_time_backwards,
    "csv time duplicated": _csv_time_duplicated,
}


@pytest.mark.parametrize("case", list(KEPT_CASES))
def test_run_damaged_csv_keeps_good_rows_and_says_which(tmp_path: Path, case: str) -> None:
    # A cut last line is dropped, a bad time is a held (flagged) row: the rest is fused as
    # `fuse` fuses the good rows, and one note names the line.
    name, _ = KEPT_CASES[case](tmp_path)
    proc = run("run", name, "-o", "o.csv", cwd=tmp_path, text=True)
    assert proc.returncode == 0, proc.stderr
    notes = [ln for ln in proc.stderr.splitlines() if "note:" in ln]
    assert len(notes) == 1, proc.stderr
    assert ("dropped" in notes[0]) == (case == "csv cut mid-row")
    assert "np." not in proc.stderr
    out = read_output(tmp_path / "o.csv")
    d = recording()
    t_ok = (out["flags"].astype(np.int64) & 256) == 0
    n = len(out["time"])
    assert n == (25 if case == "csv cut mid-row" else 40)  # (that file ends with its row 26, cut)
    expected = rf.fuse(d["gyr"][:n][t_ok], d["acc"][:n][t_ok], d["mag"][:n][t_ok],
                       timestamps=out["time"][t_ok])
    np.testing.assert_allclose(quats(out)[t_ok], expected.quat, atol=5e-9)
    held = np.flatnonzero(~t_ok)
    assert (out["valid"][held] == 0).all()
    assert held.size == (0 if case == "csv cut mid-row" else 1)
    for i in held:  # a held row repeats the orientation of the row before
        np.testing.assert_array_equal(quats(out)[i], quats(out)[i - 1])


def _npz_cut_in_half(tmp: Path) -> tuple[str, list[str]]:
    b = npz_bytes(recording(), compress=False)
    (tmp / "in.npz").write_bytes(b[:len(b) // 2])
    return "in.npz", ["in.npz: not a readable NPZ file"]


def _npz_compressed_cut_in_half(tmp: Path) -> tuple[str, list[str]]:
    b = npz_bytes(recording(), compress=True)
    (tmp / "in.npz").write_bytes(b[:len(b) // 2])
    return "in.npz", ["in.npz: not a readable NPZ file"]


def _npz_binary_garbage(tmp: Path) -> tuple[str, list[str]]:
    (tmp / "in.npz").write_bytes(np.random.default_rng(2).bytes(4096))
    return "in.npz", ["in.npz: not a readable NPZ file"]


def _npz_zip_signature_garbage(tmp: Path) -> tuple[str, list[str]]:
    (tmp / "in.npz").write_bytes(b"PK\x03\x04" + np.random.default_rng(3).bytes(4096))
    return "in.npz", ["in.npz: not a readable NPZ file"]


def _npz_empty(tmp: Path) -> tuple[str, list[str]]:
    (tmp / "in.npz").write_bytes(b"")
    return "in.npz", ["in.npz: not a readable NPZ file"]


def _npz_no_rows(tmp: Path) -> tuple[str, list[str]]:
    np.savez(tmp / "in.npz", gyr=np.zeros((0, 3)), acc=np.zeros((0, 3)), time=np.zeros(0))
    return "in.npz", ["in.npz: 'gyr' has no rows"]


def _npz_single_sample(tmp: Path) -> tuple[str, list[str]]:
    # 6-axis: its note must not come before the error (one line on stderr)
    np.savez(tmp / "in.npz", gyr=np.zeros((1, 3)), acc=np.array([[0.0, 0.0, 9.81]]),
             time=np.array([0.5]))
    return "in.npz", ["in.npz: timestamps needs at least 2 samples"]


def _npz_time_backwards(tmp: Path) -> tuple[str, list[str]]:
    d = recording()
    d["time"][15] = d["time"][3]
    (tmp / "in.npz").write_bytes(npz_bytes(d, compress=False))
    return "in.npz", ["in.npz: the time does not increase at row 15"]


def _hdf5_cut_in_half(tmp: Path) -> tuple[str, list[str]]:
    b = hdf5_trial()
    (tmp / "in.hdf5").write_bytes(b[:len(b) // 2])
    return "in.hdf5", ["in.hdf5 is not a readable HDF5 file", "truncated file"]


def _hdf5_binary_garbage(tmp: Path) -> tuple[str, list[str]]:
    (tmp / "in.hdf5").write_bytes(np.random.default_rng(4).bytes(4096))
    return "in.hdf5", ["in.hdf5 is not a readable HDF5 file"]


def _hdf5_empty(tmp: Path) -> tuple[str, list[str]]:
    (tmp / "in.hdf5").write_bytes(b"")
    return "in.hdf5", ["in.hdf5 is not a readable HDF5 file"]


def _hdf5_corrupt(signature: bytes) -> Callable[[Path], tuple[str, list[str]]]:
    """The file opens (its superblock is intact), but one of its group structures (found by its
    signature: the symbol table node, the local heap) is overwritten."""
    def make(tmp: Path) -> tuple[str, list[str]]:
        b = hdf5_trial()
        assert b.count(signature) == 1
        (tmp / "in.hdf5").write_bytes(b.replace(signature, b"\xff" * len(signature)))
        return "in.hdf5", ["in.hdf5 is not a readable HDF5 file", "signature"]
    return make


def _hdf5_no_rows(tmp: Path) -> tuple[str, list[str]]:
    h5py = pytest.importorskip("h5py")
    with h5py.File(tmp / "in.hdf5", "w") as f:
        for name in ("imu_gyr", "imu_acc", "imu_mag"):
            f[name] = np.zeros((0, 3))
        f["movement"], f["opt_quat"] = np.zeros(0, bool), np.zeros((0, 4))
        f.attrs["sampling_rate"] = RATE
    return "in.hdf5", ["in.hdf5: the recording has no samples"]


ERROR_CASES: dict[str, Callable[[Path], tuple[str, list[str]]]] = {
    "csv too many fields": _csv_too_many_fields,
    "csv too few fields": _csv_too_few_fields,
    "csv binary garbage": _csv_binary_garbage,
    "csv text garbage": _csv_text_garbage,
    "csv one-column text": _csv_one_column_text,
    "csv empty": _csv_empty,
    "csv header only": _csv_header_only,
    "npz cut in half": _npz_cut_in_half,
    "npz compressed cut in half": _npz_compressed_cut_in_half,
    "npz binary garbage": _npz_binary_garbage,
    "npz zip signature and garbage": _npz_zip_signature_garbage,
    "npz empty": _npz_empty,
    "npz no rows": _npz_no_rows,
    "npz single sample": _npz_single_sample,
    "npz time backwards": _npz_time_backwards,
    "hdf5 cut in half": _hdf5_cut_in_half,
    "hdf5 binary garbage": _hdf5_binary_garbage,
    "hdf5 empty": _hdf5_empty,
    "hdf5 corrupt symbol table": _hdf5_corrupt(b"SNOD"),
    "hdf5 corrupt local heap": _hdf5_corrupt(b"HEAP"),
    "hdf5 no rows": _hdf5_no_rows,
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_run_bad_file_one_line_exit_2_nothing_written(tmp_path: Path, case: str) -> None:
    name, fragments = ERROR_CASES[case](tmp_path)
    before = snapshot(tmp_path)
    proc = run("run", name, cwd=tmp_path, text=True)  # default output name: <stem>_orientation.csv
    assert_one_line_error(proc.returncode, proc.stderr, fragments)
    assert proc.stdout == ""
    assert snapshot(tmp_path) == before  # no output, no temporary file, the input unchanged


@pytest.mark.parametrize("out_name", ["previous.csv", "previous.npz"])
@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_run_bad_file_keeps_existing_output(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            case: str, out_name: str) -> None:
    # in-process (fast; and pytest turns warnings, e.g. a leaked file handle, into errors)
    name, fragments = ERROR_CASES[case](tmp_path)
    (tmp_path / out_name).write_bytes(b"an earlier result\n")
    before = snapshot(tmp_path)
    status = cli.main(["run", str(tmp_path / name), "-o", str(tmp_path / out_name)])
    assert_one_line_error(status, capsys.readouterr().err, fragments)
    assert snapshot(tmp_path) == before


# --- failures while writing -------------------------------------------------------------------

def _limit_file_size(limit: int) -> Callable[[], None]:
    def apply() -> None:
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


@pytest.mark.skipif(os.name != "posix", reason="RLIMIT_FSIZE (a full disk, simulated) needs POSIX")
@pytest.mark.parametrize("out_name", ["o.csv", "o.npz"])
def test_run_disk_full_while_writing_keeps_old_output(tmp_path: Path, out_name: str) -> None:
    # Writes past 1 MiB fail with EFBIG (Python ignores SIGXFSZ), as on a full disk: the output
    # is well under way when it fails. The old output must survive, no temporary file remain.
    n = 40_000
    rng = np.random.default_rng(6)
    d = {"time": np.arange(n) / RATE, "gyr": rng.normal(0.0, 0.5, (n, 3)),
         "acc": rng.normal(0.0, 0.3, (n, 3)) + np.array([0.0, 0.0, 9.81]),
         "mag": rng.normal(0.0, 1.0, (n, 3)) + np.array([0.0, 20.0, -40.0])}
    write_lines(tmp_path / "in.csv", csv_lines(d))
    (tmp_path / out_name).write_bytes(b"an earlier result\n")
    before = snapshot(tmp_path)
    # (noise for a gyro: its unit is given, the data could not tell it)
    proc = run("run", "in.csv", "-o", out_name, "-q", "--gyr-unit", "rad/s", cwd=tmp_path, text=True,
               preexec_fn=_limit_file_size(1 << 20))
    assert_one_line_error(proc.returncode, proc.stderr, [f"cannot write {out_name}", "too large"])
    assert snapshot(tmp_path) == before


# --- good files with bad samples, and a big one ------------------------------------------------

def test_run_nan_and_empty_fields_flag_rows_never_drop_them(tmp_path: Path) -> None:
    d = recording(n=200, seed=7)
    lines = csv_lines(d)
    bad = {  # data row -> (first column, last column + 1, text): empty, nan, inf spellings
        30: (1, 4, ""), 50: (4, 7, "nan"), 70: (7, 10, "NaN"), 90: (1, 4, "inf"),
        110: (4, 7, "-inf"), 130: (1, 10, ""), 150: (2, 3, " "), 170: (8, 9, "-Infinity"),
    }
    values = table(d)
    for row, (lo, hi, text) in bad.items():
        fields = lines[row + 1].split(",")
        fields[lo:hi] = [text] * (hi - lo)
        lines[row + 1] = ",".join(fields)
        values[row, lo:hi] = float(text.strip() or "nan")
    src = write_lines(tmp_path / "gaps.csv", lines)
    before = snapshot(tmp_path)
    proc = run("run", src, "-o", tmp_path / "o.csv", cwd=tmp_path, text=True)
    assert proc.returncode == 0, proc.stderr
    out = read_output(tmp_path / "o.csv")
    assert len(out["time"]) == len(d["time"])
    np.testing.assert_array_equal(out["time"], d["time"])  # every row, in order
    expected = rf.fuse(values[:, 1:4], values[:, 4:7], values[:, 7:10], timestamps=values[:, 0])
    np.testing.assert_allclose(quats(out), expected.quat, rtol=0, atol=5e-10 + 1e-15)
    np.testing.assert_array_equal(out["valid"] == 1, expected.valid)
    assert (out["valid"][list(bad)] == 0).all()
    assert (out["valid"][[r + 1 for r in bad]] == 1).all()  # the next sample is usable again
    np.testing.assert_array_equal(quats(out)[30], quats(out)[29])  # gyro gap: the state is held
    assert np.isfinite(quats(out)).all()
    assert {k: v for k, v in snapshot(tmp_path).items() if k != "o.csv"} == before


def test_run_100_mb_csv_gives_every_row(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    n = 520_000
    x = np.empty((n, 10))
    x[:, 0] = 1e3 + np.arange(n) / 200.0
    x[:, 1:4] = rng.normal(0.0, 0.5, (n, 3))
    x[:, 4:7] = rng.normal(0.0, 0.3, (n, 3)) + np.array([0.0, 0.0, 9.81])
    x[:, 7:10] = rng.normal(0.0, 1.0, (n, 3)) + np.array([0.0, 20.0, -40.0])
    src = tmp_path / "big.csv"
    np.savetxt(src, x, fmt="%.17g", delimiter=",", header=",".join(HEADER), comments="")
    assert src.stat().st_size >= 100e6
    digest = hashlib.sha256(src.read_bytes()).hexdigest()
    start = time.perf_counter()
    proc = run("run", src, "-o", tmp_path / "big_q.csv", "-q", "--gyr-unit", "rad/s", cwd=tmp_path,
               text=True)
    seconds = time.perf_counter() - start
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    out = np.loadtxt(tmp_path / "big_q.csv", delimiter=",", skiprows=1)
    assert out.shape == (n, 7)
    np.testing.assert_array_equal(out[:, 0], x[:, 0])  # %.17g reads back exactly
    expected = rf.fuse(x[:, 1:4], x[:, 4:7], x[:, 7:10], timestamps=x[:, 0])
    # half a unit of the 9th decimal written, and the rounding of this comparison itself
    np.testing.assert_allclose(out[:, 1:5], expected.quat, rtol=0, atol=5e-10 + 1e-15)
    np.testing.assert_array_equal(out[:, 5] == 1, expected.valid)
    np.testing.assert_array_equal(out[:, 6], expected.flags)
    assert hashlib.sha256(src.read_bytes()).hexdigest() == digest
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.csv", "big_q.csv"]
    print(f"rotorfusion run on {src.stat().st_size / 1e6:.1f} MB ({n} rows): {seconds:.1f} s")


# --- stream -----------------------------------------------------------------------------------

STRICT_UTF8 = {"PYTHONIOENCODING": "utf-8:strict"}  # stdin as in an ordinary UTF-8 locale


def test_stream_bad_rows_are_held_not_fatal(tmp_path: Path) -> None:
    d = recording(n=30, seed=9)
    d["time"][22] = d["time"][21]  # data row 22: the clock stalls
    lines = [ln.encode() for ln in csv_lines(d)]
    lines[8] = lines[8].replace(b",", b",\xff\xfe", 1)  # data row 7: not UTF-8
    lines[15] = lines[15][:len(lines[15]) // 2] + b"\r" + lines[15][len(lines[15]) // 2:]
    data = b"\n".join(lines) + b"\n" + lines[-1][:9]  # and a last row cut short
    proc = run("stream", cwd=tmp_path, stdin=data, env=STRICT_UTF8)
    err = proc.stderr.decode()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    warned = [ln for ln in err.splitlines() if "warning" in ln]
    assert [ln.split(":")[2].strip() for ln in warned] == [
        "stdin, line 9", "stdin, line 16", "stdin, line 24", "stdin, line 32"]
    assert "does not increase" in warned[2]
    (tmp_path / "s.csv").write_bytes(proc.stdout)
    out = read_output(tmp_path / "s.csv")
    assert len(out["qw"]) == len(d["time"]) + 1  # one row out per row in, the cut one too
    held = [7, 14, 22, 30]
    assert (out["valid"][held] == 0).all()
    for i in held:
        np.testing.assert_array_equal(quats(out)[i], quats(out)[i - 1])
    good = np.setdiff1d(np.arange(len(d["time"])), held)
    np.testing.assert_array_equal(out["time"][good], d["time"][good])


def test_stream_binary_garbage_header_exit_2(tmp_path: Path) -> None:
    proc = run("stream", cwd=tmp_path, stdin=np.random.default_rng(10).bytes(4096), env=STRICT_UTF8)
    assert_one_line_error(proc.returncode, proc.stderr.decode(), ["stdin, line 1"])
    assert proc.stdout == b""


# --- malformed NPZ and HDF5 layouts, read directly --------------------------------------------

def _npz_arrays(**changes: object) -> dict[str, object]:
    a: dict[str, object] = {"gyr": np.zeros((3, 3)), "acc": np.ones((3, 3)), "time": np.arange(3.0)}
    a.update(changes)
    return {k: v for k, v in a.items() if v is not None}


@pytest.mark.parametrize(("arrays", "match"), [
    (_npz_arrays(gyr=np.array([["a", "b", "c"]] * 3)), r"'gyr' must hold real numbers, got dtype <U1"),
    (_npz_arrays(acc=np.ones((3, 3)) * 1j), r"'acc' must hold real numbers, got dtype complex128"),
    (_npz_arrays(gyr=np.zeros(3)), r"'gyr' must have shape \(N, 3\), got shape \(3,\)"),
    (_npz_arrays(time=np.ones((3, 2))), r"'time' must have shape \(N,\), got shape \(3, 2\)"),
    (_npz_arrays(time=np.array(["0", "1", "2"])), r"'time' must hold real numbers"),
    (_npz_arrays(time=None, rate=np.array([])), r"'rate' must be one number \(Hz\)"),
    (_npz_arrays(time=None, rate=np.array("fast")), r"'rate' must be one number \(Hz\)"),
    (_npz_arrays(movement=np.array(["yes", "no", "yes"])), r"'movement' must hold real numbers"),
    (_npz_arrays(ref_quat=np.ones((3, 3))), r"'ref_quat' must have shape \(N, 4\)"),
])
def test_read_npz_malformed_arrays_named(tmp_path: Path, arrays: dict[str, object], match: str) -> None:
    np.savez(tmp_path / "x.npz", **arrays)
    with pytest.raises(ValueError, match=r"x\.npz: " + match):
        read_npz(tmp_path / "x.npz")


def test_read_npz_huge_values_become_inf_without_warning(tmp_path: Path) -> None:
    # (pytest turns warnings into errors: an overflow warning would fail here)
    t = np.array([-1.5e308, 0.0, 1.5e308])  # increasing, though np.diff would overflow
    np.savez(tmp_path / "h.npz", gyr=np.full((3, 3), 1e308), acc=np.full((3, 3), 1e308), time=t)
    rec = read_npz(tmp_path / "h.npz", gyr_unit="deg/s", acc_unit="g")
    np.testing.assert_array_equal(rec.timestamps, t)
    assert np.isinf(rec.acc).all()
    np.testing.assert_array_equal(rec.gyr, np.full((3, 3), 1e308) * (np.pi / 180.0))


def _broad_file(path: Path, **changes: object) -> Path:
    h5py = pytest.importorskip("h5py")
    parts: dict[str, object] = {"imu_gyr": np.zeros((3, 3)), "imu_acc": np.ones((3, 3)),
                                "imu_mag": np.ones((3, 3)), "movement": np.ones(3, bool),
                                "opt_quat": np.ones((3, 4)), "sampling_rate": RATE}
    parts.update(changes)
    with h5py.File(path, "w") as f:
        for name, value in parts.items():
            if name == "sampling_rate":
                f.attrs[name] = value
            elif isinstance(value, str) and value == "group":
                f.create_group(name)
            else:
                f[name] = value
    return path


@pytest.mark.parametrize(("changes", "match"), [
    ({"imu_gyr": "group"}, r"is not a BROAD trial: \['imu_gyr'\] must be datasets, not groups"),
    ({"sampling_rate": "fast"}, r"'sampling_rate' must be one number \(Hz\)"),
    ({"sampling_rate": np.array([])}, r"'sampling_rate' must be one number \(Hz\)"),
    ({"movement": np.array([b"y", b"n", b"y"])}, r"'movement' must hold booleans or numbers"),
])
def test_load_broad_malformed_layout_named(tmp_path: Path, changes: dict[str, object], match: str) -> None:
    path = _broad_file(tmp_path / "b.hdf5", **changes)
    with pytest.raises(ValueError, match=match):
        rf.io.load_broad(path)


# --- corrupted NPZ and HDF5 files, read directly ----------------------------------------------

def mutations(data: bytes, count: int, seed: int, span: int | None = None) -> list[bytes]:
    """Seeded corrupt copies of ``data``: truncations and 1 to 8 overwritten bytes (within the
    first ``span`` bytes when given: where the metadata is)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        if i % 3 == 0:
            out.append(data[:int(rng.integers(0, len(data)))])
            continue
        b = bytearray(data)
        for pos in rng.integers(0, span or len(data), int(rng.integers(1, 9))):
            b[pos] = int(rng.integers(0, 256))
        out.append(bytes(b))
    return out


@pytest.mark.parametrize("compress", [False, True])
def test_read_npz_corrupt_copies_raise_only_value_error(tmp_path: Path, compress: bool) -> None:
    good = npz_bytes(recording(n=20, seed=11), compress)
    path = tmp_path / "m.npz"
    outcomes = {"read": 0, "refused": 0}
    for data in mutations(good, 150, seed=12):
        path.write_bytes(data)
        try:
            rec = read_npz(path)
        except ValueError as exc:  # anything else propagates and fails the test
            error: ValueError | None = exc
        else:
            error = None
        if error is None:
            assert isinstance(rec, rf.io.Recording)
            outcomes["read"] += 1
        else:
            assert str(error).startswith(str(path)), error
            outcomes["refused"] += 1
    assert outcomes["refused"] >= 50  # the sweep did reach the error paths


_HDF5_SWEEP = """
import json, sys, warnings
warnings.simplefilter("error")
from rotorfusion.io import load_broad
for path in sys.argv[1:]:
    try:
        load_broad(path)
        outcome = "read"
    except ValueError as exc:
        outcome = "refused" if str(exc).startswith(path) else f"unnamed: {exc}"
    except Exception as exc:
        outcome = f"{type(exc).__name__}: {exc}"
    print(json.dumps([path, outcome]), flush=True)
"""


def test_load_broad_corrupt_copies_raise_only_value_error(tmp_path: Path) -> None:
    # in a child process: the HDF5 C library is not written for hostile files, and a crash
    # there must fail this test, not end the test session
    good = hdf5_trial()
    paths = []
    for i, data in enumerate(mutations(good, 120, seed=13, span=2048)):
        paths.append(tmp_path / f"m{i:03d}.hdf5")
        paths[-1].write_bytes(data)
    proc = subprocess.run([sys.executable, "-c", _HDF5_SWEEP, *map(str, paths)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    outcomes = dict(json.loads(line) for line in proc.stdout.splitlines())
    assert len(outcomes) == len(paths)
    other = {Path(p).name: o for p, o in outcomes.items() if o not in ("read", "refused")}
    assert other == {}
    assert sum(o == "refused" for o in outcomes.values()) >= 40


def test_looks_like_deg_s_huge_readings_without_warning() -> None:
    from rotorfusion.run_cli import DEG_S_SUSPECT_SAMPLES, looks_like_deg_s

    g = np.zeros((50, 3))
    g[5:5 + DEG_S_SUSPECT_SAMPLES] = 1e308  # |g| overflows to inf: still "fast", and no warning
    assert looks_like_deg_s(g)
    g[7] = np.nan
    assert not looks_like_deg_s(g)

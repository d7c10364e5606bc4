"""Recordings laid out as phones, apps and loggers write them, against the canonical SI file.

One simulated motion (6,000 rows at 100 Hz, known truth) is written in each layout; each must
give the orientation of the canonical file (SI units, seconds, comma-separated, UTF-8) to
< 0.25° RMS, or — where the units are truly ambiguous — be refused naming the option to pass.
"""

from __future__ import annotations

import bz2
import gzip
import lzma
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rotorfusion as rf
from rotorfusion import cli
from rotorfusion.io import read_recording
from rotorfusion.io.recording import FLAG_HELD, fuse_recording
from rotorfusion.io.units import UnitError

RATE = 100.0
N = 6000
G = 9.80665
T0_NS = 1_700_000_000_000_000_000  # an epoch in ns (Nov 2023)


def _sim() -> dict[str, np.ndarray]:
    motion = rf.simulate.random_motion(N / RATE + 0.05, RATE, max_rate_dps=150.0, seed=3)
    sim = rf.simulate.imu_from_trajectory(motion, RATE, noise=rf.simulate.SensorNoise.mpu9250(RATE),
                                          seed=3)
    rng = np.random.default_rng(3)
    t = 2.0 + np.cumsum(rng.uniform(0.9, 1.1, N)) / RATE
    return {"time": t, "gyr": sim.gyr[:N], "acc": sim.acc[:N], "mag": sim.mag[:N],
            "quat": sim.quat[:N]}


SIM = _sim()
CANON = rf.fuse(SIM["gyr"], SIM["acc"], SIM["mag"], timestamps=SIM["time"])


def rows_text(header: list[str] | None, cols: list[np.ndarray], *, delimiter: str = ",",
              decimal: str = ".") -> str:
    data = np.column_stack(cols)
    lines = [] if header is None else [delimiter.join(header)]
    for row in data.tolist():
        fields = [repr(float(v)) for v in row]
        if decimal == ",":
            fields = [f.replace(".", ",") for f in fields]
        lines.append(delimiter.join(fields))
    return "\n".join(lines) + "\n"


def si_columns(d: dict[str, np.ndarray] = SIM) -> tuple[list[str], list[np.ndarray]]:
    header = ["time", *(f"{s}_{a}" for s in ("gyr", "acc", "mag") for a in "xyz")]
    return header, [d["time"], d["gyr"], d["acc"], d["mag"]]


def rms_to_canon(q: np.ndarray, canon: np.ndarray = CANON.quat) -> float:
    err = np.degrees(rf.quaternion.angle_between(q, canon))
    ok = np.isfinite(err)
    assert ok.mean() > 0.99
    return float(np.sqrt(np.mean(err[ok] ** 2)))


def fused(path: Path | str, **kwargs: object) -> tuple[rf.io.Recording, np.ndarray]:
    rec = read_recording(path, **kwargs)  # type: ignore[arg-type]
    return rec, fuse_recording(rec).quat


def test_formats_canonical_file_is_the_simulated_truth(tmp_path: Path) -> None:
    # the reference of every comparison below follows the simulated motion
    path = tmp_path / "si.csv"
    path.write_text(rows_text(*si_columns()))
    rec, q = fused(path)
    assert rec.meta["notes"] == []
    np.testing.assert_allclose(q, CANON.quat, atol=1e-12)
    err = np.degrees(rf.quaternion.angle_between(q, SIM["quat"]))
    assert np.sqrt(np.nanmean(err[200:] ** 2)) < 3.0


def test_formats_arduino_g_deg_s_rate_matches_si(tmp_path: Path) -> None:
    # ax,ay,az,gx,gy,gz,mx,my,mz in g, °/s, µT, timed by --rate (as the Arduino log)
    path = tmp_path / "arduino.csv"
    path.write_text(rows_text(["ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"],
                              [SIM["acc"] / G, np.degrees(SIM["gyr"]), SIM["mag"]]))
    canon = rf.fuse(SIM["gyr"], SIM["acc"], SIM["mag"], rate=RATE)
    rec, q = fused(path, rate=RATE)
    assert rec.meta["units"]["gyr"] == "deg/s"
    assert rec.meta["units"]["acc"] == "g"
    assert any(n.startswith("gyro looks like deg/s") for n in rec.meta["notes"])
    assert rms_to_canon(q, canon.quat) < 0.25


def test_formats_arduino_through_the_cli_says_what_it_converted(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "arduino.csv"
    path.write_text(rows_text(["ax", "ay", "az", "gx", "gy", "gz", "mx", "my", "mz"],
                              [SIM["acc"] / G, np.degrees(SIM["gyr"]), SIM["mag"]]))
    assert cli.main(["run", str(path), "--rate", "100", "-o", str(tmp_path / "o.csv")]) == 0
    err = capsys.readouterr().err
    notes = [ln for ln in err.splitlines() if "note:" in ln]
    assert len(notes) == 2, err
    assert any("gyro looks like deg/s" in n and "--gyr-unit" in n for n in notes)
    assert any("accelerometer looks like g" in n and "--acc-unit" in n for n in notes)
    out = np.genfromtxt(tmp_path / "o.csv", delimiter=",", names=True)
    q = np.column_stack([out[k] for k in ("qw", "qx", "qy", "qz")])
    canon = rf.fuse(SIM["gyr"], SIM["acc"], SIM["mag"], rate=RATE)
    assert rms_to_canon(q, canon.quat) < 0.25
    # the user's unit wins: told rad/s, it is read as rad/s (and the result is wrong, as asked)
    assert cli.main(["run", str(path), "--rate", "100", "--gyr-unit", "rad/s", "--acc-unit", "g",
                     "-o", str(tmp_path / "o2.csv")]) == 0
    assert "note:" not in capsys.readouterr().err


@pytest.mark.parametrize(("unit", "scale"), [("ns", 1e9), ("ms", 1e3), ("us", 1e6)])
def test_formats_epoch_time_under_time_is_found(tmp_path: Path, unit: str, scale: float) -> None:
    header, cols = si_columns()
    t = np.round(T0_NS / 1e9 * scale + (SIM["time"] - SIM["time"][0]) * scale)
    path = tmp_path / "epoch.csv"
    path.write_text(rows_text(header, [t, *cols[1:]]))
    rec, q = fused(path)
    assert rec.meta["units"]["time"] == unit
    assert any(n.startswith(f"time looks like {unit}") for n in rec.meta["notes"])
    res = fuse_recording(rec)
    assert not (res.flags & rf.filters.kernel.FLAG_GAP).any()  # no step looks like a gap
    assert rms_to_canon(q) < 0.25


@pytest.mark.parametrize("delimiter", [";", "\t"])
def test_formats_decimal_comma_is_found(tmp_path: Path, delimiter: str) -> None:
    path = tmp_path / "europe.csv"
    path.write_text(rows_text(*si_columns(), delimiter=delimiter, decimal=","))
    rec, q = fused(path)
    assert rec.meta["decimal"] == ","
    assert rec.meta["delimiter"] == delimiter
    np.testing.assert_allclose(q, CANON.quat, atol=1e-12)


@pytest.mark.parametrize("kind", ["gzip", "bz2", "xz"])
def test_formats_compressed_by_content(tmp_path: Path, kind: str) -> None:
    text = rows_text(*si_columns()).encode()
    packed = {"gzip": gzip.compress, "bz2": bz2.compress, "xz": lzma.compress}[kind](text)
    path = tmp_path / "log.csv.gz"  # the name says gzip whatever the content: content wins
    path.write_bytes(packed)
    rec, q = fused(path)
    assert rec.meta["compression"] == kind
    assert rec.name == "log"
    np.testing.assert_allclose(q, CANON.quat, atol=1e-12)


def test_formats_stdin_and_pipe(tmp_path: Path) -> None:
    text = rows_text(*si_columns())
    gz = tmp_path / "log.csv.gz"
    gz.write_bytes(gzip.compress(text.encode()))
    proc = subprocess.run([sys.executable, "-m", "rotorfusion", "run", "-", "-o", str(tmp_path / "o.csv")],
                          input=gzip.compress(text.encode()), capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = np.genfromtxt(tmp_path / "o.csv", delimiter=",", names=True)
    q = np.column_stack([out[k] for k in ("qw", "qx", "qy", "qz")])
    np.testing.assert_allclose(q, CANON.quat, atol=5e-9)
    # a pipe without a suffix, as bash's <(zcat …) gives it
    proc = subprocess.run(["bash", "-c", f"{sys.executable} -m rotorfusion run <(zcat {gz}) -o "
                           f"{tmp_path / 'p.csv'} -q"], capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    np.testing.assert_array_equal(np.genfromtxt(tmp_path / "p.csv", delimiter=",", names=True)["qw"],
                                  out["qw"])


def test_formats_latin1_header_is_read(tmp_path: Path) -> None:
    header, cols = si_columns()
    header = [h.replace("mag_x", "mag_x (µT)").replace("mag_y", "mag_y (µT)").replace("mag_z", "mag_z (µT)")
              for h in header]
    path = tmp_path / "excel.csv"
    path.write_bytes(rows_text(header, cols, delimiter=";").encode("cp1252"))
    rec, q = fused(path)
    assert rec.meta["encoding"] == "cp1252"
    assert rec.meta["columns"]["mag"] == ["mag_x (µT)", "mag_y (µT)", "mag_z (µT)"]
    np.testing.assert_allclose(q, CANON.quat, atol=1e-12)


def test_formats_headerless_needs_and_takes_indices(tmp_path: Path) -> None:
    # columns: ax ay az | gx gy gz | mx my mz | t
    path = tmp_path / "serial.txt"
    path.write_text(rows_text(None, [SIM["acc"], SIM["gyr"], SIM["mag"], SIM["time"]], delimiter=" "))
    with pytest.raises(ValueError, match=r"no header row.*0-based index.*--gyr 3,4,5"):
        read_recording(path)
    rec, q = fused(path, gyr="3,4,5", acc="0,1,2", mag="6,7,8", time="9")
    assert rec.meta["header"] is False
    np.testing.assert_allclose(q, CANON.quat, atol=1e-12)


def test_formats_truncated_last_line_keeps_the_rest(tmp_path: Path) -> None:
    text = rows_text(*si_columns())
    cut = text.rstrip("\n")
    cut = cut[:cut.rindex(",") - 3]  # the logger was unplugged inside the last row
    path = tmp_path / "cut.csv"
    path.write_text(cut)
    rec, q = fused(path)
    assert len(rec) == N - 1
    assert any(n.startswith(f"line {N + 1}: the last line") and "dropped" in n for n in rec.meta["notes"])
    canon = rf.fuse(SIM["gyr"][:-1], SIM["acc"][:-1], SIM["mag"][:-1], timestamps=SIM["time"][:-1])
    np.testing.assert_allclose(q, canon.quat, atol=1e-12)


def test_formats_repeated_timestamp_is_held_and_flagged(tmp_path: Path) -> None:
    header, cols = si_columns()
    t = SIM["time"].copy()
    t[3000] = t[2999]
    path = tmp_path / "rep.csv"
    path.write_text(rows_text(header, [t, *cols[1:]]))
    rec = read_recording(path)
    res = fuse_recording(rec)
    assert rec.held is not None
    assert np.flatnonzero(rec.held).tolist() == [3000]
    assert res.flags[3000] & FLAG_HELD
    assert not res.valid[3000]
    np.testing.assert_array_equal(res.quat[3000], res.quat[2999])
    note = next(n for n in rec.meta["notes"] if "held" in n)
    assert "np." not in note
    assert "--rate" in note
    assert rms_to_canon(res.quat) < 0.25


def test_formats_gravity_removed_is_refused_naming_the_flag(tmp_path: Path) -> None:
    header, cols = si_columns()
    path = tmp_path / "linear.csv"
    # what a phone's "linear acceleration" sensor gives: the specific force minus gravity
    lin = SIM["acc"] - rf.quaternion.rotate(rf.quaternion.conjugate(SIM["quat"]),
                                            np.array([0.0, 0.0, rf.simulate.GRAVITY]))
    path.write_text(rows_text(header, [cols[0], cols[1], lin, cols[3]]))
    with pytest.raises(UnitError, match=r"--acc-unit"):
        read_recording(path)
    proc = cli.main(["run", str(path), "-o", str(tmp_path / "o.csv")])
    assert proc == 2
    assert not (tmp_path / "o.csv").exists()


def test_formats_ambiguous_clock_exits_2_naming_the_flag(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    # a still sensor timed in whole units of 1: 1 Hz in s or 1 kHz in ms; nothing tells which
    n = 200
    header = ["t", "gx", "gy", "gz", "ax", "ay", "az"]
    cols = [np.arange(n, dtype=float), np.zeros((n, 3)), np.tile([0.0, 0.0, G], (n, 1))]
    path = tmp_path / "still.csv"
    path.write_text(rows_text(header, cols))
    assert cli.main(["run", str(path), "-o", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert "--time-unit" in err
    assert err.count("\n") == 1
    assert cli.main(["run", str(path), "-o", str(tmp_path / "o.csv"), "--time-unit", "ms", "-q"]) == 0


def test_formats_rate_is_positive_and_warned_below_1_hz() -> None:
    with pytest.warns(UserWarning, match=r"rate=0\.01 Hz.*below 1 Hz"):
        rf.fuse(SIM["gyr"][:10], SIM["acc"][:10], SIM["mag"][:10], rate=0.01)
    assert math.isfinite(RATE)


def test_unwritable_numba_cache_compiles_in_memory_with_one_warning(tmp_path: Path) -> None:
    # numba finds no place for its cache (IPython's locator only, outside IPython): as with a
    # read-only package folder and HOME. Import and fuse still work, with a single warning
    # when a kernel is first compiled (fuse on the C engine compiles nothing).
    pytest.importorskip("numba", reason="numba (the jit extra) is not installed")
    code = ("import warnings, numpy as np\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    import rotorfusion as rf\n"
            "    from rotorfusion.filters import engine as E\n"
            "    E.engine = None  # the numba kernels\n"
            "    q = rf.fuse(np.zeros((5, 3)), np.tile([0, 0, 9.8], (5, 1)), rate=100.0).quat\n"
            "    d = rf.vectors.dcm(np.tile([0, 0, 9.8], (5, 1)), np.tile([20, 0, -40], (5, 1)))\n"
            "print(len([x for x in w if 'cannot cache' in str(x.message)]), bool(np.isfinite(q).all()))\n")
    env = {"NUMBA_CACHE_LOCATOR_CLASSES": "numba.core.caching.IPythonCacheLocator", "PATH": "/usr/bin:/bin",
           "HOME": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, env=env,
                          cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["1", "True"]
    assert "Traceback" not in proc.stderr


# --- per-sensor files (phyphox, Sensor Logger) ------------------------------------------------

def _at(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The simulated readings at other times (a sensor on its own clock), by interpolation."""
    return np.column_stack([np.interp(t, SIM["time"], v[:, j]) for j in range(3)])


def _sensor_logger(folder: Path, *, total: bool = True) -> None:
    """Sensor Logger's export: epoch-ns ``time``, ``seconds_elapsed``, columns ``z, y, x``; the
    accelerometer on its own clock (3 ms later), the magnetometer at half the rate."""
    folder.mkdir()
    start = SIM["time"][0]

    def write(name: str, t: np.ndarray, v: np.ndarray) -> None:
        ns = np.round(T0_NS + (t - start) * 1e9)
        (folder / name).write_text(rows_text(["time", "seconds_elapsed", "z", "y", "x"],
                                             [ns, t - start, v[:, 2], v[:, 1], v[:, 0]]))

    write("Gyroscope.csv", SIM["time"], SIM["gyr"])
    ta = SIM["time"][:-1] + 0.003
    gravity = _at(ta, SIM["acc"])  # (the simulated motion has no linear acceleration)
    rng = np.random.default_rng(5)
    user = rng.normal(0.0, 0.2, (len(ta), 3))
    if total:
        write("TotalAcceleration.csv", ta, gravity)
    write("Accelerometer.csv", ta, user)  # gravity removed, as the app documents it
    write("Gravity.csv", ta, gravity - user)
    tm = SIM["time"][::2] + 0.001
    write("Magnetometer.csv", tm, _at(tm, SIM["mag"]))
    (folder / "Metadata.csv").write_text("device,platform\nphone,android\n")


def test_formats_sensor_logger_folder_and_zip_match_si(tmp_path: Path) -> None:
    import zipfile

    _sensor_logger(tmp_path / "rec")
    rec, q = fused(tmp_path / "rec")
    assert rec.meta["files"]["acc"] == [str(tmp_path / "rec" / "TotalAcceleration.csv")]
    assert rec.meta["units"]["time"] == "ns"
    assert rms_to_canon(q) < 0.25
    with zipfile.ZipFile(tmp_path / "rec.zip", "w") as z:
        for f in sorted((tmp_path / "rec").iterdir()):
            z.write(f, f"rec/{f.name}")
    _rec_zip, q_zip = fused(tmp_path / "rec.zip")
    np.testing.assert_array_equal(q_zip, q)


def test_formats_sensor_logger_user_acceleration_plus_gravity(tmp_path: Path) -> None:
    _sensor_logger(tmp_path / "rec", total=False)
    rec, q = fused(tmp_path / "rec")
    assert any("Accelerometer + Gravity" in n for n in rec.meta["notes"])
    assert rms_to_canon(q) < 0.25
    (tmp_path / "rec" / "Gravity.csv").unlink()
    with pytest.raises(UnitError, match="gravity removed"):
        read_recording(tmp_path / "rec")


def test_formats_phyphox_files_through_the_cli(tmp_path: Path) -> None:
    folder = tmp_path / "phyphox"
    folder.mkdir()
    t = SIM["time"] - SIM["time"][0]
    (folder / "Gyroscope.csv").write_text(rows_text(
        ["Time (s)", *(f"Gyroscope {a} (rad/s)" for a in "xyz")], [t, SIM["gyr"]]))
    ta = t[:-1] + 0.002
    (folder / "Accelerometer.csv").write_text(rows_text(
        ["Time (s)", *(f"Acceleration {a} (m/s^2)" for a in "xyz")],
        [ta, _at(ta + SIM["time"][0], SIM["acc"])]))
    tm = t[::2]
    (folder / "Magnetometer.csv").write_text(rows_text(
        ["Time (s)", *(f"Magnetic field {a} (µT)" for a in "xyz")],
        [tm, _at(tm + SIM["time"][0], SIM["mag"])]))
    files = [str(folder / n) for n in ("Gyroscope.csv", "Accelerometer.csv", "Magnetometer.csv")]
    assert cli.main(["run", *files, "-o", str(tmp_path / "o.csv"), "-q"]) == 0
    out = np.genfromtxt(tmp_path / "o.csv", delimiter=",", names=True)
    q = np.column_stack([out[k] for k in ("qw", "qx", "qy", "qz")])
    assert len(q) == N
    assert rms_to_canon(q) < 0.25
    assert cli.main(["run", *files]) == 2  # several files: the output must be named


# --- the command's own fixes -------------------------------------------------------------------

def test_stream_equals_run_on_the_same_rows(tmp_path: Path) -> None:
    n = 1500  # (timed rows with irregular steps: the first row's step is the one to the second)
    path = tmp_path / "in.csv"
    header, cols = si_columns()
    path.write_text(rows_text(header, [c[:n] for c in cols]))
    proc = subprocess.run([sys.executable, "-m", "rotorfusion", "stream", "-q"], input=path.read_text(),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert cli.main(["run", str(path), "-o", str(tmp_path / "run.csv"), "-q"]) == 0
    streamed = np.genfromtxt(proc.stdout.splitlines(), delimiter=",", names=True)
    ran = np.genfromtxt(tmp_path / "run.csv", delimiter=",", names=True)
    for k in ("time", "qw", "qx", "qy", "qz", "valid", "flags"):
        np.testing.assert_allclose(streamed[k], ran[k], rtol=0, atol=2e-9)


def test_stream_help_lists_only_stream_options() -> None:
    proc = subprocess.run([sys.executable, "-m", "rotorfusion", "stream", "--help"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0
    assert "--offline" not in proc.stdout
    assert "--plot" not in proc.stdout
    assert "--ref" not in proc.stdout
    assert "--gyr-unit" in proc.stdout


def test_run_sigterm_leaves_no_temporary_file(tmp_path: Path) -> None:
    import signal
    import time

    rng = np.random.default_rng(11)
    n = 400_000
    x = np.column_stack([np.arange(n) / 200.0, rng.normal(0, 0.5, (n, 3)),
                         rng.normal(0, 0.3, (n, 3)) + np.array([0, 0, 9.81]),
                         rng.normal(0, 1, (n, 3)) + np.array([0, 20, -40])])
    np.savetxt(tmp_path / "big.csv", x, fmt="%.6f", delimiter=",", comments="",
               header="time,gx,gy,gz,ax,ay,az,mx,my,mz")
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "rotorfusion", "run", str(tmp_path / "big.csv"), "-o",
                             str(out / "o.csv"), "--gyr-unit", "rad/s", "-q"], stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 240
    while not any(out.iterdir()) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.005)
    assert proc.poll() is None, "the run ended before its output was under way"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "terminated (SIGTERM)" in err
    assert "Traceback" not in err
    assert list(out.iterdir()) == []


def test_formats_parquet_in_and_out(tmp_path: Path) -> None:
    pytest.importorskip("pyarrow")
    import pyarrow as pa
    import pyarrow.parquet as pq

    header, cols = si_columns()
    data = np.column_stack(cols)
    pq.write_table(pa.table({h: data[:, i] for i, h in enumerate(header)}), tmp_path / "rec.parquet")
    rec, q = fused(tmp_path / "rec.parquet")
    np.testing.assert_array_equal(rec.gyr, SIM["gyr"])  # float64 bit for bit
    np.testing.assert_allclose(q, CANON.quat, atol=1e-12)
    assert cli.main(["run", str(tmp_path / "rec.parquet"), "-o", str(tmp_path / "o.parquet"), "-q"]) == 0
    out = pq.read_table(tmp_path / "o.parquet").to_pydict()
    assert list(out) == ["time", "qw", "qx", "qy", "qz", "valid", "flags"]
    np.testing.assert_allclose(np.column_stack([out[k] for k in ("qw", "qx", "qy", "qz")]), CANON.quat,
                               atol=1e-12)
    np.testing.assert_array_equal(out["flags"], CANON.flags)

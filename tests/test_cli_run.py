"""``rotorfusion run`` and ``rotorfusion stream`` end to end, through a subprocess.

Every test writes its own small recording (simulated sensors, numbers written with ``repr``),
runs the command line, reads the output back with numpy and compares it with
:func:`rotorfusion.fuse` on the same data, or checks the one-line error and exit status 2.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import rotorfusion as rf
from rotorfusion import cli, run_cli
from rotorfusion.simulate import SensorNoise, imu_from_trajectory, random_motion

RATE = 100.0
ROOT = Path(__file__).resolve().parents[1]
BROAD_DIR = ROOT.parent / "shared" / "data" / "broad"
SENSORS = ("gyr", "acc", "mag")


def simulated(seconds: float = 3.0, seed: int = 0) -> dict[str, np.ndarray]:
    """A noisy simulated MARG recording with slightly irregular timestamps (s)."""
    sim = imu_from_trajectory(random_motion(seconds, RATE, seed=seed), RATE,
                              noise=SensorNoise.mpu9250(RATE), seed=seed)
    rng = np.random.default_rng(seed)
    n = len(sim.gyr)
    t = 12.5 + np.cumsum(rng.uniform(0.8, 1.2, n)) / RATE
    return {"time": t, "gyr": sim.gyr, "acc": sim.acc, "mag": sim.mag, "quat": sim.quat}


def csv_text(columns: dict[str, np.ndarray], delimiter: str = ",") -> str:
    names = list(columns)
    rows = zip(*(columns[k].tolist() for k in names), strict=True)
    return "\n".join([delimiter.join(names), *(delimiter.join(map(repr, r)) for r in rows)]) + "\n"


def sensor_columns(d: dict[str, np.ndarray], sensors: tuple[str, ...] = SENSORS,
                   time_name: str | None = "time", scale: dict[str, float] | None = None,
                   suffix: str = "") -> dict[str, np.ndarray]:
    scale = scale or {}
    cols = {} if time_name is None else {time_name: d["time"] * scale.get("time", 1.0)}
    for s in sensors:
        for i, a in enumerate("xyz"):
            cols[f"{s}_{a}{suffix}"] = d[s][:, i] * scale.get(s, 1.0)
    return cols


def write_csv_file(path: Path, columns: dict[str, np.ndarray], delimiter: str = ",") -> Path:
    path.write_text(csv_text(columns, delimiter))
    return path


def run(*args: str | Path, stdin: str | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rotorfusion", *map(str, args)], input=stdin,
                          capture_output=True, text=True, timeout=120, cwd=cwd)


def read_table(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        names = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}


def quats(out: dict[str, np.ndarray]) -> np.ndarray:
    return np.stack([out[k] for k in ("qw", "qx", "qy", "qz")], axis=1)


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def assert_clean_error(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("rotorfusion: error: ")
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


# --- run: output against fuse ------------------------------------------------------------------

def test_run_csv_matches_fuse(tmp_path: Path) -> None:
    d = simulated()
    src = write_csv_file(tmp_path / "imu.csv", sensor_columns(d))
    proc = run("run", src, "-o", tmp_path / "out.csv")
    assert proc.returncode == 0, proc.stderr
    assert "6-axis" not in proc.stderr
    assert "warning" not in proc.stderr
    out = read_table(tmp_path / "out.csv")
    assert list(out) == ["time", "qw", "qx", "qy", "qz", "valid", "flags"]
    expected = rf.fuse(d["gyr"], d["acc"], d["mag"], timestamps=d["time"])
    np.testing.assert_array_equal(out["time"], d["time"])
    np.testing.assert_allclose(quats(out), expected.quat, rtol=0, atol=5e-10 + 1e-15)
    np.testing.assert_array_equal(out["valid"] == 1, expected.valid)
    # and the filter is doing its job: the estimate follows the simulated truth
    err = np.degrees(rf.quaternion.angle_between(quats(out), d["quat"]))
    assert np.median(err) < 3.0  # 2.5° on this short, noisy, biased simulation
    assert err.max() < 5.0  # 4.2°


def test_run_default_output_name_and_input_unchanged(tmp_path: Path) -> None:
    d = simulated(seed=1)
    src = write_csv_file(tmp_path / "walk.csv", sensor_columns(d))
    before, mtime = sha256(src), src.stat().st_mtime_ns
    proc = run("run", "walk.csv", "--plot", "walk.png", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.csv", "walk.png",
                                                           "walk_orientation.csv"]
    assert sha256(src) == before
    assert src.stat().st_mtime_ns == mtime
    assert len(read_table(tmp_path / "walk_orientation.csv")["qw"]) == len(d["gyr"])


def test_run_euler_columns_match_scipy(tmp_path: Path) -> None:
    d = simulated(seed=2)
    src = write_csv_file(tmp_path / "e.csv", sensor_columns(d))
    proc = run("run", src, "-o", tmp_path / "o.csv", "--euler")
    assert proc.returncode == 0, proc.stderr
    out = read_table(tmp_path / "o.csv")
    assert list(out) == ["time", "qw", "qx", "qy", "qz", "roll", "pitch", "yaw", "valid", "flags"]
    expected = rf.fuse(d["gyr"], d["acc"], d["mag"], timestamps=d["time"]).quat
    ypr = Rotation.from_quat(expected, scalar_first=True).as_euler("ZYX", degrees=True)
    got = np.stack([out["yaw"], out["pitch"], out["roll"]], axis=1)
    diff = (got - ypr + 180.0) % 360.0 - 180.0  # yaw/roll wrap at ±180°
    np.testing.assert_allclose(diff, 0.0, atol=2e-6)


def test_run_six_axis_mode_said_once(tmp_path: Path) -> None:
    d = simulated(seed=3)
    src = write_csv_file(tmp_path / "six.csv", sensor_columns(d, ("gyr", "acc")))
    proc = run("run", src, "-o", tmp_path / "o.csv")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("6-axis mode") == 1
    expected = rf.fuse(d["gyr"], d["acc"], None, timestamps=d["time"])
    np.testing.assert_allclose(quats(read_table(tmp_path / "o.csv")), expected.quat, atol=5e-10 + 1e-15)
    # --no-mag ignores existing magnetometer columns, and says so
    src9 = write_csv_file(tmp_path / "nine.csv", sensor_columns(d))
    proc = run("run", src9, "-o", tmp_path / "o9.csv", "--no-mag")
    assert proc.stderr.count("6-axis mode (--no-mag)") == 1
    np.testing.assert_allclose(quats(read_table(tmp_path / "o9.csv")), expected.quat, atol=5e-10 + 1e-15)


def test_run_detects_gyro_in_deg_s_converts_and_says_so(tmp_path: Path) -> None:
    d = simulated(seed=4)
    deg = sensor_columns(d, scale={"gyr": 180.0 / math.pi})
    src = write_csv_file(tmp_path / "deg.csv", deg)
    proc = run("run", src, "-o", tmp_path / "a.csv")
    assert proc.returncode == 0, proc.stderr
    notes = [ln for ln in proc.stderr.splitlines() if "note:" in ln]
    assert len(notes) == 1
    assert "gyro looks like deg/s" in notes[0]
    assert "converting" in notes[0]
    assert "--gyr-unit" in notes[0]
    proc = run("run", src, "-o", tmp_path / "b.csv", "--gyr-unit", "deg/s")
    assert proc.returncode == 0
    assert "note:" not in proc.stderr
    assert "warning" not in proc.stderr
    expected = rf.fuse(np.radians(deg_array(deg, "gyr")), d["acc"], d["mag"], timestamps=d["time"])
    np.testing.assert_allclose(quats(read_table(tmp_path / "b.csv")), expected.quat, atol=5e-10 + 1e-15)
    np.testing.assert_allclose(quats(read_table(tmp_path / "a.csv")), expected.quat, atol=5e-10 + 1e-15)


def deg_array(cols: dict[str, np.ndarray], sensor: str) -> np.ndarray:
    return np.stack([cols[f"{sensor}_{a}"] for a in "xyz"], axis=1)


def test_run_units_and_explicit_columns(tmp_path: Path) -> None:
    d = simulated(seed=5)
    cols = {"clock": d["time"] * 1e3}
    for s, names, k in (("gyr", "wx wy wz", 1.0), ("acc", "fx fy fz", 1 / 9.80665), ("mag", "bx by bz", 1)):
        for i, name in enumerate(names.split()):
            cols[name] = d[s][:, i] * k
    src = write_csv_file(tmp_path / "u.csv", cols, delimiter=";")
    proc = run("run", src, "-o", tmp_path / "o.csv", "--gyr", "wx,wy,wz", "--acc", "fx,fy,fz",
               "--mag", "bx,by,bz", "--time", "clock", "--time-unit", "ms", "--acc-unit", "g")
    assert proc.returncode == 0, proc.stderr
    out = read_table(tmp_path / "o.csv")
    acc_si = np.stack([cols[n] for n in ("fx", "fy", "fz")], axis=1) * 9.80665
    expected = rf.fuse(d["gyr"], acc_si, d["mag"], timestamps=cols["clock"] * 1e-3)
    np.testing.assert_allclose(out["time"], d["time"], rtol=1e-15)
    np.testing.assert_allclose(quats(out), expected.quat, atol=5e-10 + 1e-15)


def test_run_rate_frame_preset_tau(tmp_path: Path) -> None:
    d = simulated(seed=6)
    src = write_csv_file(tmp_path / "r.csv", sensor_columns(d, time_name=None))
    proc = run("run", src, "-o", tmp_path / "o.csv", "--rate", "100", "--frame", "ned",
               "--preset", "paper", "--tau", "0.5")
    assert proc.returncode == 0, proc.stderr
    out = read_table(tmp_path / "o.csv")
    expected = rf.fuse(d["gyr"], d["acc"], d["mag"], rate=100.0, frame="NED",
                       params=rf.FilterParams.paper(tau=0.5))
    np.testing.assert_array_equal(out["time"], np.arange(len(d["gyr"])) / 100.0)
    np.testing.assert_allclose(quats(out), expected.quat, atol=5e-10 + 1e-15)
    default = rf.fuse(d["gyr"], d["acc"], d["mag"], rate=100.0, frame="NED")
    assert np.abs(quats(out) - default.quat).max() > 1e-6  # the options did change something


def test_run_npz_in_and_out(tmp_path: Path) -> None:
    d = simulated(seed=7)
    np.savez(tmp_path / "in.npz", gyr=d["gyr"], acc=d["acc"], mag=d["mag"], time=d["time"])
    proc = run("run", tmp_path / "in.npz", "-o", tmp_path / "out.npz", "--euler")
    assert proc.returncode == 0, proc.stderr
    expected = rf.fuse(d["gyr"], d["acc"], d["mag"], timestamps=d["time"])
    with np.load(tmp_path / "out.npz", allow_pickle=False) as f:
        np.testing.assert_array_equal(f["quat"], expected.quat)
        np.testing.assert_array_equal(f["valid"], expected.valid)
        np.testing.assert_array_equal(f["flags"], expected.flags)
        np.testing.assert_array_equal(f["time"], d["time"])
        np.testing.assert_allclose(f["euler_deg"],
                                   rf.quaternion.euler_from_quaternion(expected.quat, degrees=True))
        assert str(f["frame"]) == "ENU"


def test_run_invalid_rows_are_flagged_not_dropped(tmp_path: Path) -> None:
    d = simulated(seed=8)
    d["acc"][40:45] = np.nan
    d["mag"][50] = 0.0
    src = write_csv_file(tmp_path / "gaps.csv", sensor_columns(d))
    text = src.read_text().splitlines()
    text[61] = ",".join(f if i not in (1, 2, 3) else "" for i, f in enumerate(text[61].split(",")))
    src.write_text("\n".join(text) + "\n")  # row 60: empty gyro fields
    d["gyr"][60] = np.nan
    proc = run("run", src, "-o", tmp_path / "o.csv")
    assert proc.returncode == 0, proc.stderr
    out = read_table(tmp_path / "o.csv")
    expected = rf.fuse(d["gyr"], d["acc"], d["mag"], timestamps=d["time"])
    assert len(out["qw"]) == len(d["gyr"])
    np.testing.assert_array_equal(out["valid"] == 1, expected.valid)
    assert not expected.valid[[40, 44, 50, 60]].any()
    assert expected.valid[[39, 45, 51, 61]].all()


def test_run_plot_with_reference_reports_rmse(tmp_path: Path) -> None:
    mpimg = pytest.importorskip("matplotlib.image")
    d = simulated(seed=9)
    cols = sensor_columns(d)
    ref = d["quat"].copy()
    ref[10:20] = np.nan
    cols.update({f"ref_q{c}": ref[:, i] for i, c in enumerate("wxyz")})
    src = write_csv_file(tmp_path / "ref.csv", cols)
    proc = run("run", src, "-o", tmp_path / "o.csv", "--plot", tmp_path / "p.png")
    assert proc.returncode == 0, proc.stderr
    expected = rf.fuse(d["gyr"], d["acc"], d["mag"], timestamps=d["time"]).quat
    err = np.degrees(rf.quaternion.angle_between(expected, ref))
    counted = np.isfinite(err)
    rmse = np.sqrt(np.mean(err[counted] ** 2))
    assert f"RMSE {rmse:.2f}° over {counted.sum()} rows" in proc.stderr
    with_ref = mpimg.imread(tmp_path / "p.png")
    proc = run("run", write_csv_file(tmp_path / "noref.csv", sensor_columns(d)), "-o",
               tmp_path / "o2.csv", "--plot", tmp_path / "p2.png")
    assert proc.returncode == 0
    assert "RMSE" not in proc.stderr
    without = mpimg.imread(tmp_path / "p2.png")
    # four panels (roll, pitch, yaw, error) with a reference, three without, same width
    assert with_ref.shape[1] == without.shape[1]
    assert with_ref.shape[0] * 3 == without.shape[0] * 4


def test_run_offline_uses_fuse_offline_when_available(tmp_path: Path) -> None:
    d = simulated(seed=10)
    src = write_csv_file(tmp_path / "off.csv", sensor_columns(d))
    proc = run("run", src, "-o", tmp_path / "o.csv", "--offline")
    if "offline" in inspect.signature(rf.fuse).parameters:
        assert proc.returncode == 0, proc.stderr
        expected = rf.fuse(d["gyr"], d["acc"], d["mag"], timestamps=d["time"], offline=True)
        np.testing.assert_allclose(quats(read_table(tmp_path / "o.csv")), expected.quat, atol=5e-10 + 1e-15)
    else:
        assert_clean_error(proc, "--offline", "no offline mode")
        assert not (tmp_path / "o.csv").exists()


@pytest.mark.skipif(not (BROAD_DIR / "07_undisturbed_fast_rotation_B.hdf5").is_file(),
                    reason=f"BROAD trial 07 not found in {BROAD_DIR}")
def test_run_broad_trial_matches_fuse(tmp_path: Path) -> None:
    trial = BROAD_DIR / "07_undisturbed_fast_rotation_B.hdf5"
    proc = run("run", trial, "-o", tmp_path / "o.npz", "--plot", tmp_path / "p.png", "-q")
    assert proc.returncode == 0
    assert proc.stderr == ""
    rec = rf.io.load_broad(trial)
    expected = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate)
    with np.load(tmp_path / "o.npz") as f:
        np.testing.assert_array_equal(f["quat"], expected.quat)
        np.testing.assert_allclose(f["time"], np.arange(len(rec)) / rec.rate)
    assert (tmp_path / "p.png").stat().st_size > 0


# --- run: errors --------------------------------------------------------------------------------

def _small(tmp_path: Path, n: int = 10) -> dict[str, np.ndarray]:
    d = simulated(seconds=0.5, seed=11)
    return {k: v[:n] for k, v in d.items()}


def _case_ragged(tmp_path: Path) -> list[str]:
    lines = csv_text(sensor_columns(_small(tmp_path))).splitlines()
    lines[4] = lines[4].rsplit(",", 1)[0]
    (tmp_path / "in.csv").write_text("\n".join(lines) + "\n")
    return ["in.csv"]


def _case_bad_number(tmp_path: Path) -> list[str]:
    lines = csv_text(sensor_columns(_small(tmp_path))).splitlines()
    fields = lines[3].split(",")
    fields[2] = "abc"
    lines[3] = ",".join(fields)
    (tmp_path / "in.csv").write_text("\n".join(lines) + "\n")
    return ["in.csv"]


def _case_binary(tmp_path: Path) -> list[str]:
    (tmp_path / "in.csv").write_bytes(b"time,gyr_x\n" + bytes(range(128, 256)) * 40)
    return ["in.csv"]


def _case_missing_columns(tmp_path: Path) -> list[str]:
    write_csv_file(tmp_path / "in.csv", {"time": np.arange(3.0), "foo": np.ones(3), "bar": np.ones(3)})
    return ["in.csv"]


def _case_length_mismatch(tmp_path: Path) -> list[str]:
    d = _small(tmp_path)
    np.savez(tmp_path / "in.npz", gyr=d["gyr"], acc=d["acc"][:9], time=d["time"])
    return ["in.npz"]


def _case_no_time(tmp_path: Path) -> list[str]:
    write_csv_file(tmp_path / "in.csv", sensor_columns(_small(tmp_path), time_name=None))
    return ["in.csv"]


ERROR_CASES = {
    "file not found": (lambda p: ["missing.csv"], ["missing.csv: no such file"]),
    "ragged row": (_case_ragged, ["in.csv, line 5: 9 fields, but the header has 10"]),
    "bad number": (_case_bad_number, ["in.csv, line 4: column 'gyr_y': 'abc' is not a number"]),
    "binary garbage": (_case_binary, ["not UTF-8"]),
    "missing columns": (_case_missing_columns, ["no gyr columns", "'time', 'foo', 'bar'"]),
    "length mismatch": (_case_length_mismatch, ["'acc' has 9 rows but 'gyr' has 10 rows"]),
    "no time, no rate": (_case_no_time, ["no time column", "--rate"]),
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_run_error_is_one_line_exit_2(tmp_path: Path, case: str) -> None:
    make, fragments = ERROR_CASES[case]
    args = make(tmp_path)
    before = {p.name: sha256(p) for p in tmp_path.iterdir()}
    proc = run("run", *args, cwd=tmp_path)
    assert_clean_error(proc, *fragments)
    assert {p.name: sha256(p) for p in tmp_path.iterdir()} == before  # nothing new, nothing changed


ARGUMENT_ERRORS = {
    "unknown column": (["--gyr", "a,b,c"], ["no column named 'a'", "'gyr_x'"]),
    "output is input": (["-o", "{dir}/in.csv"], ["is the input file"]),
    "bad output suffix": (["-o", "{dir}/out.txt"], ["must end in .csv, .npz or .parquet"]),
    "missing folder": (["-o", "{dir}/no/such/out.csv"], ["does not exist"]),
    "bad plot suffix": (["--plot", "{dir}/p.gif"], ["must end in .png"]),
    "bad tau": (["--tau", "-1"], ["--tau", "tau must be positive"]),
    "bad rate": (["--rate", "0"], ["--rate must be a positive number"]),
    "bad delimiter": (["--delimiter", "ab"], ["--delimiter must be one character"]),
}


@pytest.mark.parametrize("case", list(ARGUMENT_ERRORS))
def test_run_argument_error_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    # the same one-line error path as above, in-process to keep the suite fast
    args, fragments = ARGUMENT_ERRORS[case]
    src = write_csv_file(tmp_path / "in.csv", sensor_columns(_small(tmp_path)))
    before = {p.name: sha256(p) for p in tmp_path.iterdir()}
    status = cli.main(["run", str(src), *(a.format(dir=tmp_path) for a in args)])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1
    assert err.startswith("rotorfusion: error: ")
    for fragment in fragments:
        assert fragment in err
    assert {p.name: sha256(p) for p in tmp_path.iterdir()} == before


def test_run_bad_row_late_keeps_previous_output(tmp_path: Path) -> None:
    d = simulated(seed=12)
    lines = csv_text(sensor_columns(d)).splitlines()
    lines[-2] = lines[-2].replace(",", ";", 1)  # second-to-last row: one field short
    src = tmp_path / "late.csv"
    src.write_text("\n".join(lines) + "\n")
    out = tmp_path / "late_orientation.csv"
    out.write_text("an earlier result\n")
    proc = run("run", src)
    assert_clean_error(proc, f"line {len(lines) - 1}")
    assert out.read_text() == "an earlier result\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["late.csv", "late_orientation.csv"]


def test_run_failed_rename_leaves_no_temporary_file(tmp_path: Path) -> None:
    d = simulated(seed=13)
    src = write_csv_file(tmp_path / "in.csv", sensor_columns(d))
    (tmp_path / "out.csv").mkdir()  # the whole output is written, then the rename fails
    proc = run("run", src, "-o", tmp_path / "out.csv")
    assert_clean_error(proc, "cannot write")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv", "out.csv"]
    assert list((tmp_path / "out.csv").iterdir()) == []


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="needs a non-root POSIX user (root may write into read-only folders)")
def test_run_unwritable_folder_exit_2(tmp_path: Path) -> None:
    src = write_csv_file(tmp_path / "in.csv", sensor_columns(simulated(seed=14)))
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        proc = run("run", src, "-o", locked / "o.csv")
        assert_clean_error(proc, "cannot write")
        assert list(locked.iterdir()) == []
    finally:
        locked.chmod(0o700)


def test_run_progress_bar_above_threshold(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("tqdm")
    src = write_csv_file(tmp_path / "in.csv", sensor_columns(simulated(seed=15)))
    monkeypatch.setattr(run_cli, "PROGRESS_MIN_ROWS", 100)
    # on a log file or a pipe: no bar (it would be \r noise)
    assert cli.main(["run", str(src), "-o", str(tmp_path / "o.csv")]) == 0
    err = capsys.readouterr().err
    assert "reading" not in err
    assert "\r" not in err
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    assert cli.main(["run", str(src), "-o", str(tmp_path / "o.csv")]) == 0
    err = capsys.readouterr().err
    assert "reading" in err
    assert "writing" in err
    assert cli.main(["run", str(src), "-o", str(tmp_path / "o.csv"), "-q"]) == 0
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(run_cli, "PROGRESS_MIN_ROWS", 10_000)
    assert cli.main(["run", str(src), "-o", str(tmp_path / "o.csv")]) == 0
    assert "reading" not in capsys.readouterr().err


def test_looks_like_deg_s_needs_a_sustained_rate() -> None:
    g = np.zeros((100, 3))
    g[50, 0] = 100.0  # a single spike
    assert not run_cli.looks_like_deg_s(g)
    g[20:20 + run_cli.DEG_S_SUSPECT_SAMPLES, 2] = 36.0
    assert run_cli.looks_like_deg_s(g)
    g[25, 2] = np.nan  # a gap breaks the run
    assert not run_cli.looks_like_deg_s(g)


# --- stream -----------------------------------------------------------------------------------

def test_stream_matches_fuse(tmp_path: Path) -> None:
    d = simulated(seconds=0.6, seed=16)
    proc = run("stream", "--euler", stdin=csv_text(sensor_columns(d)))
    assert proc.returncode == 0, proc.stderr
    path = tmp_path / "s.csv"
    path.write_text(proc.stdout)
    out = read_table(path)
    assert list(out) == ["time", "qw", "qx", "qy", "qz", "roll", "pitch", "yaw", "valid", "flags"]
    expected = rf.fuse(d["gyr"], d["acc"], d["mag"], timestamps=d["time"])
    np.testing.assert_array_equal(out["time"], d["time"])
    np.testing.assert_allclose(quats(out), expected.quat, atol=5e-10 + 1e-15)
    np.testing.assert_array_equal(out["valid"] == 1, expected.valid)


def test_stream_units_rate_and_six_axis(tmp_path: Path) -> None:
    d = simulated(seconds=0.3, seed=17)
    cols = sensor_columns(d, ("gyr", "acc"), time_name=None, scale={"gyr": 180 / math.pi},
                          suffix="_dps")
    proc = run("stream", "--rate", "100", "--frame", "NWU", stdin=csv_text(cols, delimiter="\t"))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("6-axis mode") == 1
    assert "warning" not in proc.stderr
    path = tmp_path / "s.csv"
    path.write_text(proc.stdout)
    out = read_table(path)
    gyr = np.radians(np.stack([cols[f"gyr_{a}_dps"] for a in "xyz"], axis=1))
    expected = rf.fuse(gyr, d["acc"], None, rate=100.0, frame="NWU")
    np.testing.assert_allclose(quats(out), expected.quat, atol=5e-10 + 1e-15)
    np.testing.assert_allclose(out["time"], np.arange(len(gyr)) / 100.0, rtol=1e-15)


def test_stream_bad_line_holds_state_and_continues(tmp_path: Path) -> None:
    d = simulated(seconds=0.3, seed=18)
    lines = csv_text(sensor_columns(d)).splitlines()
    lines.insert(6, "garbage line")  # between data rows 5 and 6
    proc = run("stream", stdin="\n".join(lines) + "\n")
    assert proc.returncode == 0
    assert "line 7: 1 fields, but the header has 10" in proc.stderr
    path = tmp_path / "s.csv"
    path.write_text(proc.stdout)
    out = read_table(path)
    assert len(out["qw"]) == len(d["gyr"]) + 1
    assert out["valid"][5] == 0
    assert math.isnan(out["time"][5])
    np.testing.assert_array_equal(quats(out)[5], quats(out)[4])
    expected = rf.fuse(d["gyr"], d["acc"], d["mag"], timestamps=d["time"])
    np.testing.assert_allclose(np.delete(quats(out), 5, axis=0), expected.quat, atol=5e-10 + 1e-15)


def test_stream_header_errors_exit_2() -> None:
    assert_clean_error(run("stream", stdin=""), "no header row")
    assert_clean_error(run("stream", stdin="time,foo,bar\n1,2,3\n"), "line 1", "no gyr columns")
    assert_clean_error(run("stream", stdin="gx,gy,gz,ax,ay,az\n"), "no time column")


def _readline(fd: int, timeout: float) -> str:
    """One line from a pipe, byte by byte: no buffer of ours can hold a line select() misses."""
    out = b""
    while not out.endswith(b"\n"):
        ready, _, _ = select.select([fd], [], [], timeout)
        assert ready, "no output within the timeout: the row was not flushed"
        byte = os.read(fd, 1)
        assert byte, "the stream ended"
        out += byte
    return out.decode()


@pytest.mark.skipif(os.name != "posix", reason="select() on pipes needs POSIX")
def test_stream_flushes_each_row_and_ctrl_c_ends_cleanly() -> None:
    d = simulated(seconds=0.2, seed=19)
    lines = csv_text(sensor_columns(d)).splitlines()
    proc = subprocess.Popen([sys.executable, "-m", "rotorfusion", "stream"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
    try:
        assert proc.stdin is not None
        assert proc.stdout is not None
        proc.stdin.write(lines[0] + "\n" + lines[1] + "\n")
        proc.stdin.flush()
        fd = proc.stdout.fileno()
        assert _readline(fd, 60).startswith("time,qw")
        first = _readline(fd, 60).split(",")
        assert float(first[0]) == d["time"][0]
        proc.stdin.write(lines[2] + "\n")
        proc.stdin.flush()  # the stream stays open: the answer must come anyway
        second = _readline(fd, 60).split(",")
        assert float(second[0]) == d["time"][1]
        time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode in (0, 130)
    assert "Traceback" not in err

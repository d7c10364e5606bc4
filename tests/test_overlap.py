"""A Parquet recording fused while it is read (:mod:`rotorfusion.overlap`): the bytes of the
whole-file path, whatever the first rows' units say, and no output after a failure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rotorfusion import chunked, cli, overlap
from rotorfusion.io import read_recording
from rotorfusion.pipeline import RunOptions
from rotorfusion.simulate import SensorNoise, imu_from_trajectory, random_motion

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

RATE = 100.0
ROWS = 3 * chunked.WRITE_ROWS + 1234  # (the thread starts after the first WRITE_ROWS rows)


@pytest.fixture(scope="module")
def motion() -> tuple[np.ndarray, ...]:
    seconds = ROWS / RATE
    sim = imu_from_trajectory(random_motion(seconds, RATE, seed=5), RATE,
                              noise=SensorNoise.mpu9250(RATE), seed=5)
    t = 3.0 + np.arange(len(sim.gyr)) / RATE
    return t[:ROWS], sim.gyr[:ROWS], sim.acc[:ROWS], sim.mag[:ROWS]


def write(path: Path, t: np.ndarray | None, g: np.ndarray, a: np.ndarray, m: np.ndarray | None,
          suffix: str = "") -> Path:
    """A Parquet recording; ``suffix`` ends the gyroscope's column names (a unit)."""
    cols = {} if t is None else {"time": t}
    for name, v in (("gyr", g), ("acc", a), ("mag", m)):
        if v is not None:
            end = suffix if name == "gyr" else ""
            cols.update({f"{name}_{x}{end}": v[:, i] for i, x in enumerate("xyz")})
    pq.write_table(pa.table(cols), path, row_group_size=100_000)
    return path


@pytest.fixture
def kept(monkeypatch: pytest.MonkeyPatch) -> list[bool]:
    """Whether each overlapped run kept the thread's output (False: no thread, or its output
    dropped; fused after the read)."""
    seen: list[bool] = []
    orig = overlap._Ahead.outcome

    def outcome(self: overlap._Ahead) -> int | None:
        flagged = orig(self)
        seen.append(flagged is not None)
        return flagged

    monkeypatch.setattr(overlap._Ahead, "outcome", outcome)
    return seen


def whole(src: Path, out: Path, options: RunOptions) -> bytes:
    """The output of the whole-file path: read_recording, then fuse_and_write."""
    return whole_run(src, out, options)[0]


def whole_run(src: Path, out: Path, options: RunOptions) -> tuple[bytes, int]:
    r = {k: v for k, v in options.reader.items() if v is not None}
    _, flagged = chunked.fuse_and_write(read_recording(src, **r, frame=options.frame), out, options)
    return out.read_bytes(), flagged


@pytest.mark.parametrize("case", ["timed", "held", "rate", "six_axis", "euler_csv", "deg_s_given",
                                  "deg_s_named", "deg_s_found", "g_found"])
def test_fused_while_read_equals_whole_file_bytes(tmp_path: Path, motion: tuple[np.ndarray, ...],
                                                  case: str, kept: list[bool]) -> None:
    t, g, a, m = (x.copy() for x in motion)
    options = RunOptions(euler=case == "euler_csv")
    suffix = ""
    if case == "held":  # repeated, backwards and non-finite times, some across chunk edges
        k = chunked.WRITE_ROWS
        t[[10, 11, k - 1, k, 2 * k + 5]] = t[[9, 9, k - 50, k - 2, 7]]
        t[[20, k + 1, 3 * k]] = [np.inf, np.nan, -np.inf]
    if case == "rate":
        options = RunOptions(reader={"rate": RATE})
    if case.startswith("deg_s"):  # converted (a factor that is not 1)
        g = np.degrees(g)
        if case == "deg_s_given":
            options = RunOptions(reader={"gyr_unit": "deg/s"})
        if case == "deg_s_named":
            suffix = "_dps"  # (gyr_x_dps …)
    if case == "g_found":
        a = a / 9.80665
    src = write(tmp_path / "in.parquet", None if case == "rate" else t, g, a,
                None if case == "six_axis" else m, suffix=suffix)
    out = tmp_path / ("o.csv" if case == "euler_csv" else "o.parquet")
    rec, rows, flagged = overlap.fuse_while_reading(src, out, options)
    assert rows == ROWS
    expected, expected_flagged = whole_run(src, tmp_path / out.name.replace("o.", "w."), options)
    assert out.read_bytes() == expected
    assert flagged == expected_flagged
    assert (flagged >= 8) if case == "held" else flagged == 0
    # (units found from the data, not SI: the thread's output dropped, fused after the read)
    assert kept == [not case.endswith("_found")]
    if case.startswith("deg_s"):
        assert rec.meta["units"]["gyr"] == "deg/s"
    if case.endswith("_found"):
        assert any(" looks like " in note for note in rec.meta["notes"])
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file


def test_units_the_column_names_state_that_the_data_contradict(
        tmp_path: Path, motion: tuple[np.ndarray, ...]) -> None:
    # gyr_x_dps … of a gyroscope in rad/s: the reader refuses (the thread fused in deg/s)
    t, g, a, m = motion
    src = write(tmp_path / "in.parquet", t, g, a, m, suffix="_dps")
    out = tmp_path / "out" / "o.parquet"
    out.parent.mkdir()
    with pytest.raises(ValueError, match="the column names say deg/s"):
        overlap.fuse_while_reading(src, out, RunOptions())
    assert list(out.parent.iterdir()) == []


def test_a_read_error_leaves_no_output(tmp_path: Path, motion: tuple[np.ndarray, ...],
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from rotorfusion.io import parquet

    t, g, a, m = motion
    src = write(tmp_path / "in.parquet", t, g, a, m)
    orig = parquet._fill

    def failing(*args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        for rows in orig(*args, **kwargs):  # type: ignore[arg-type]
            if rows > 2 * chunked.WRITE_ROWS:  # (the thread has fused a chunk or two)
                raise ValueError(f"{src}: not a readable Parquet file (damaged)")
            yield rows

    monkeypatch.setattr(parquet, "_fill", failing)
    out = tmp_path / "out" / "o.parquet"
    out.parent.mkdir()
    with pytest.raises(ValueError, match="damaged"):
        overlap.fuse_while_reading(src, out, RunOptions())
    assert list(out.parent.iterdir()) == []


def test_units_the_whole_file_cannot_settle_leave_no_output(
        tmp_path: Path, motion: tuple[np.ndarray, ...]) -> None:
    t, g, a, m = (x.copy() for x in motion)
    a[chunked.WRITE_ROWS:] *= 4.0  # |acc| ≈ 39: gravity in no unit (the first rows say m/s²)
    src = write(tmp_path / "in.parquet", t, g, a, m)
    out = tmp_path / "out" / "o.parquet"
    out.parent.mkdir()
    assert cli.main(["run", str(src), "-o", str(out), "-q"]) == 2
    assert list(out.parent.iterdir()) == []


def test_run_and_batch_take_the_overlapped_path(tmp_path: Path, motion: tuple[np.ndarray, ...],
                                                capsys: pytest.CaptureFixture[str]) -> None:
    from rotorfusion.batch import run_many

    t, g, a, m = motion
    src = write(tmp_path / "in.parquet", t, g, np.asarray(a) / 9.80665, m)  # (in g: a note)
    out = tmp_path / "o.parquet"
    assert cli.main(["run", str(src), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "accelerometer looks like g" in err
    assert f"wrote {out}: {ROWS} rows, {ROWS} valid" in err
    assert out.read_bytes() == whole(src, tmp_path / "w.parquet", RunOptions())
    report = run_many([src], tmp_path / "batch", RunOptions(), suffix=".parquet")
    assert report.ok
    assert (tmp_path / "batch" / "in_orientation.parquet").read_bytes() == out.read_bytes()

"""Chunked processing (:mod:`rotorfusion.chunked`): split-and-resume == unbroken, to the bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rotorfusion import cli
from rotorfusion.chunked import process_chunked
from rotorfusion.conventions import Frame
from rotorfusion.filters import FilterParams
from rotorfusion.filters.coefficients import initial_state as _initial_state
from rotorfusion.filters.coefficients import time_steps as _time_steps
from rotorfusion.filters.engine import run_pass
from rotorfusion.filters.kernel import FLAG_GAP, FLAG_GYR_INVALID
from rotorfusion.io.recording import FLAG_HELD
from rotorfusion.pipeline import RunOptions, process_file
from rotorfusion.simulate import SensorNoise, imu_from_trajectory, random_motion

RATE = 100.0


def simulated(seconds: float, seed: int) -> tuple[np.ndarray, ...]:
    sim = imu_from_trajectory(random_motion(seconds, RATE, seed=seed), RATE,
                              noise=SensorNoise.mpu9250(RATE), seed=seed)
    rng = np.random.default_rng(seed)
    t = 5.0 + np.cumsum(rng.uniform(0.8, 1.2, len(sim.gyr))) / RATE
    return t, sim.gyr, sim.acc, sim.mag


@pytest.mark.parametrize("cuts", [(1,), (7, 500, 501), (1000, 2999)])
def test_run_pass_in_chunks_with_one_state_equals_one_pass_bitwise(cuts: tuple[int, ...]) -> None:
    t, g, a, m = simulated(30.0, 1)
    params, frame = FilterParams(), Frame.ENU
    dt = _time_steps(None, t, len(t), "t")
    whole = run_pass(g, a, m, dt, params, frame, _initial_state(None, frame))
    st = _initial_state(None, frame)
    parts = []
    for lo, hi in zip((0, *cuts), (*cuts, len(t)), strict=True):
        parts.append(run_pass(g[lo:hi], a[lo:hi], m[lo:hi], dt[lo:hi], params, frame, st))
    np.testing.assert_array_equal(np.concatenate([p.quat for p in parts]), whole.quat)
    np.testing.assert_array_equal(np.concatenate([p.flags for p in parts]), whole.flags)
    np.testing.assert_array_equal(np.concatenate([p.bias for p in parts]), whole.bias)


def write_csv(path: Path, t: np.ndarray, g: np.ndarray, a: np.ndarray, m: np.ndarray | None) -> Path:
    names = ["time", *(f"gyr_{x}" for x in "xyz"), *(f"acc_{x}" for x in "xyz")]
    cols = [t[:, None], g, a]
    if m is not None:
        names += [f"mag_{x}" for x in "xyz"]
        cols.append(m)
    rows = np.hstack(cols).tolist()
    path.write_text(",".join(names) + "\n" + "\n".join(",".join(map(repr, r)) for r in rows) + "\n")
    return path


@pytest.mark.parametrize("case", ["timed", "held", "rate", "six_axis"])
def test_chunked_file_equals_whole_file(tmp_path: Path, case: str) -> None:
    t, g, a, m = simulated(20.0, 2)
    if case == "held":  # repeated, backwards and non-finite times, some across a chunk edge
        t = t.copy()
        t[[10, 11, 300, 999, 1000]] = t[[9, 9, 200, 998, 500]]
        t[[20, 333, 1500]] = [np.inf, np.nan, -np.inf]
    src = write_csv(tmp_path / "in.csv", t, g, a, None if case == "six_axis" else m)
    reader = {"rate": RATE} if case == "rate" else {}
    for chunk in (2, 333, 1000):
        opts = RunOptions(reader=reader, euler=True, chunk_rows=chunk)
        whole = tmp_path / "whole.csv"
        process_file(src, whole, RunOptions(reader=reader, euler=True))
        s = process_chunked(src, tmp_path / "chunked.csv", opts, chunk_rows=chunk)
        assert (tmp_path / "chunked.csv").read_bytes() == whole.read_bytes()
        assert s.rows == len(t)
    if case == "held":
        assert s.flagged >= 8
        flags = np.loadtxt(whole, delimiter=",", skiprows=1, usecols=-1, dtype=int)
        # a time that is not finite is held like a repeated one (+inf was once taken as a
        # gap: re-initialised, and the row after it had a step of -inf)
        assert (flags[[10, 11, 20, 300, 333, 1500]] & FLAG_HELD).all()
        assert not (flags[[21, 334, 1501]] & (FLAG_HELD | FLAG_GAP | FLAG_GYR_INVALID)).any()


def test_chunked_parquet_in_and_out_equals_whole(tmp_path: Path) -> None:
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    t, g, a, m = simulated(10.0, 3)
    cols = {"time": t, **{f"gyr_{x}": g[:, i] for i, x in enumerate("xyz")},
            **{f"acc_{x}": a[:, i] for i, x in enumerate("xyz")},
            **{f"mag_{x}": m[:, i] for i, x in enumerate("xyz")}}
    src = tmp_path / "in.parquet"
    pq.write_table(pa.table(cols), src)
    process_file(src, tmp_path / "whole.parquet", RunOptions())
    process_chunked(src, tmp_path / "chunked.parquet", RunOptions(), chunk_rows=123)
    w, c = pq.read_table(tmp_path / "whole.parquet"), pq.read_table(tmp_path / "chunked.parquet")
    assert w.schema == c.schema
    assert w.equals(c)


def test_run_chunk_rows_option_and_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t, g, a, m = simulated(5.0, 4)
    src = write_csv(tmp_path / "in.csv", t, g, a, m)
    assert cli.main(["run", str(src), "-o", str(tmp_path / "w.csv"), "-q"]) == 0
    assert cli.main(["run", str(src), "-o", str(tmp_path / "c.csv"), "--chunk-rows", "100"]) == 0
    assert "in chunks of 100 rows" in capsys.readouterr().err
    assert (tmp_path / "c.csv").read_bytes() == (tmp_path / "w.csv").read_bytes()
    assert cli.main(["run", str(src), "-o", str(tmp_path / "c.npz"), "--chunk-rows", "100"]) == 2
    assert cli.main(["run", str(src), "-o", str(tmp_path / "c.csv"), "--chunk-rows", "100",
                     "--offline"]) == 2
    assert "--chunk-rows" in capsys.readouterr().err

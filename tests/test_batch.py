"""``rotorfusion batch`` and :func:`rotorfusion.batch.run_many`: many recordings, resumable, on Dask.

Small simulated recordings (a few with damage the reader refuses) are fused in this process, then
on a 2-worker ``LocalCluster``; every output must be the byte-for-byte output of ``rotorfusion run``
on the same file, every broken file must be reported, a killed worker must lose nothing, and an
interrupted batch resumed must do no input twice and miss none.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import numpy as np
import pytest

import rotorfusion as rf
from rotorfusion import cli
from rotorfusion.batch import MANIFEST_NAME, find_inputs, read_manifest, run_many
from rotorfusion.pipeline import RunOptions
from rotorfusion.simulate import SensorNoise, imu_from_trajectory, random_motion

RATE = 100.0
BROKEN = {
    "b_missing_column.csv": "time,gyr_x,gyr_y\n0,1,2\n0.01,1,2\n",
    "b_text.csv": "time,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z\n0,0,0,0,0,0,9.8\n0.01,x,0,0,0,0,9.8\n"
                  "0.02,0,0,0,0,0,9.8\n",
    "b_not_npz.npz": "this is not a zip file",
}


def write_recording(path: Path, seed: int, seconds: float = 4.0) -> None:
    sim = imu_from_trajectory(random_motion(seconds, RATE, seed=seed), RATE,
                              noise=SensorNoise.mpu9250(RATE), seed=seed)
    t = 3.0 + np.arange(len(sim.gyr)) / RATE
    names = ["time", *(f"{s}_{a}" for s in ("gyr", "acc", "mag") for a in "xyz")]
    rows = np.column_stack([t, sim.gyr, sim.acc, sim.mag])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(",".join(names) + "\n" + "\n".join(",".join(map(repr, r)) for r in rows.tolist()) + "\n")


def make_folder(root: Path, good: int, *, seconds: float = 4.0) -> list[Path]:
    """``good`` recordings in two sub-folders, and the broken ones; the good paths."""
    paths = []
    for i in range(good):
        p = root / ("walk" if i % 2 else "run") / f"p{i:03d}.csv"
        write_recording(p, i, seconds)
        paths.append(p)
    for name, text in BROKEN.items():
        (root / name).write_text(text)
    return paths


def expected_output(src: Path, tmp: Path, *extra: str) -> bytes:
    """What ``rotorfusion run`` writes for ``src``."""
    out = tmp / f"single_{src.parent.name}_{src.stem}.csv"
    assert cli.main(["run", str(src), "-o", str(out), "-q", *extra]) == 0
    return out.read_bytes()


def output_of(out_dir: Path, root: Path, src: Path) -> Path:
    return out_dir / src.relative_to(root).with_name(f"{src.stem}_orientation.csv")


def leftovers(out_dir: Path) -> list[Path]:
    return [p for p in out_dir.rglob(".*") if p.is_file() and ("partial" in p.name or p.suffix == ".tmp")]


# --- in this process ------------------------------------------------------------------------

def test_batch_outputs_equal_run_and_broken_files_reported(tmp_path: Path) -> None:
    root = tmp_path / "in"
    good = make_folder(root, 6)
    out = tmp_path / "out"
    code = cli.main(["batch", str(root), "--out-dir", str(out), "-q"])
    assert code == 1  # some failed
    manifest = {Path(r.input).name: r for r in read_manifest(out / MANIFEST_NAME)}
    assert set(manifest) == {p.name for p in good} | set(BROKEN)
    for p in good:
        r = manifest[p.name]
        assert r.status == "done", r.reason
        assert r.rows == 401
        assert r.flagged == 0
        data = output_of(out, root, p).read_bytes()
        assert data == expected_output(p, tmp_path)
        assert len(data) == r.bytes
    for name in BROKEN:
        assert manifest[name].status == "failed"
        assert manifest[name].reason
    assert "'x' is not a number" in manifest["b_text.csv"].reason
    assert "line 3" in manifest["b_text.csv"].reason
    assert leftovers(out) == []


def test_batch_all_good_exit_0_and_options_passed(tmp_path: Path) -> None:
    root = tmp_path / "in"
    good = make_folder(root, 2)
    for name in BROKEN:
        (root / name).unlink()
    out = tmp_path / "out"
    args = ["--euler", "--frame", "NED", "--tau", "2.0"]
    assert cli.main(["batch", str(root / "*" / "*.csv"), "--out-dir", str(out), "-q", *args]) == 0
    for p in good:  # (a glob: outputs named by the file alone)
        assert (out / f"{p.stem}_orientation.csv").read_bytes() == expected_output(p, tmp_path, *args)


def test_batch_parquet_and_npz_outputs(tmp_path: Path) -> None:
    root = tmp_path / "in"
    good = make_folder(root, 2)
    for fmt in ("parquet", "npz"):
        report = run_many([str(p) for p in good], tmp_path / fmt, suffix=f".{fmt}")
        assert report.ok
        ref = rf.fuse(*(np.loadtxt(good[0], delimiter=",", skiprows=1)[:, k:k + 3] for k in (1, 4, 7)),
                      rate=RATE)
        path = tmp_path / fmt / f"{good[0].stem}_orientation.{fmt}"
        if fmt == "npz":
            with np.load(path) as z:
                q = z["quat"]
        else:
            import pyarrow.parquet as pq

            t = pq.read_table(path)
            q = np.column_stack([t.column(k).to_numpy() for k in ("qw", "qx", "qy", "qz")])
        np.testing.assert_allclose(q, ref.quat, atol=1e-9)


def test_find_inputs_folders_globs_and_output_folder_inside(tmp_path: Path) -> None:
    root = tmp_path / "in"
    make_folder(root, 3)
    (root / "notes.md").write_text("not a recording")
    (root / ".hidden.csv").write_text("x")
    phone = root / "phone"
    phone.mkdir()
    (phone / "Gyroscope.csv").write_text("t,x,y,z\n")
    (phone / "Accelerometer.csv").write_text("t,x,y,z\n")
    out = root / "out"
    out.mkdir()
    (out / "p000_orientation.csv").write_text("an output")
    found = find_inputs([root], exclude=out)
    rel = sorted(str(r) for _, r in found)
    assert rel == sorted(["b_missing_column.csv", "b_not_npz.npz", "b_text.csv", "phone",
                          "run/p000.csv", "run/p002.csv", "walk/p001.csv"])
    assert len(find_inputs([str(root / "**" / "p00*.csv")], exclude=out)) == 3
    with pytest.raises(FileNotFoundError, match="no file matches"):
        find_inputs([str(root / "nothing*.csv")])


def test_same_output_name_twice_is_reported(tmp_path: Path) -> None:
    a, b = tmp_path / "a" / "x.csv", tmp_path / "b" / "x.csv"
    write_recording(a, 1, 1.0)
    write_recording(b, 2, 1.0)
    report = run_many([a, b], tmp_path / "out")
    assert not report.ok
    assert [r.status for r in report.results] == ["failed", "done"]
    assert "output name" in report.results[0].reason


def test_resume_after_interrupt_does_nothing_twice_and_misses_nothing(tmp_path: Path) -> None:
    root = tmp_path / "in"
    good = make_folder(root, 8, seconds=1.0)
    out = tmp_path / "out"
    seen: list[str] = []

    def stop_after_three(r: object) -> None:
        seen.append(r.input)  # type: ignore[attr-defined]
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_many([root], out, on_result=stop_after_three)
    first = {r.input: r.status for r in read_manifest(out / MANIFEST_NAME)}
    assert len(first) == 3  # the manifest holds what finished
    # a task killed between its record and its output, and one killed while writing
    victim = next(p for p in good if str(p.resolve()) not in first)
    (out / "run").mkdir(parents=True, exist_ok=True)
    (out / "run" / ".p999.partial-deadbeef.csv").write_text("half an output")
    report = run_many([root], out)
    statuses = {Path(r.input).name: r.status for r in report.results}
    done_before = {Path(k).name for k, v in first.items() if v == "done"}
    assert {k for k, v in statuses.items() if v == "skipped"} == done_before
    assert {k for k, v in statuses.items() if v == "done"} == {p.name for p in good} - done_before
    assert victim.name in statuses
    assert leftovers(out) == []
    # and once more: everything good is complete, nothing is redone
    again = run_many([root], out)
    assert again.count("done") == 0
    assert again.count("skipped") == len(good)


def test_resume_redoes_an_output_that_is_not_the_recorded_one(tmp_path: Path) -> None:
    src = tmp_path / "a.csv"
    write_recording(src, 3, 1.0)
    out = tmp_path / "out"
    assert run_many([src], out).count("done") == 1
    target = out / "a_orientation.csv"
    good = target.read_bytes()
    target.write_bytes(good[:100])  # damaged after the fact
    assert run_many([src], out).count("done") == 1
    assert target.read_bytes() == good
    assert run_many([src], out).count("skipped") == 1
    # other options: another output, so redone
    assert run_many([src], out, RunOptions(euler=True)).count("done") == 1


# --- on a 2-worker LocalCluster ---------------------------------------------------------------

@pytest.fixture(scope="module")
def client():  # type: ignore[no-untyped-def]
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None)
    c = distributed.Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()


@pytest.mark.slow
def test_cluster_batch_of_50_equals_single_runs(tmp_path: Path, client) -> None:  # type: ignore[no-untyped-def]
    root = tmp_path / "in"
    good = make_folder(root, 50, seconds=2.0)
    local = run_many([root], tmp_path / "local")
    report = run_many([root], tmp_path / "dask", client=client)
    assert not report.ok
    by_name = {Path(r.input).name: r for r in report.results}
    assert {k for k, r in by_name.items() if r.status == "failed"} == set(BROKEN)
    assert all(by_name[p.name].status == "done" for p in good)
    for p in good:
        assert (output_of(tmp_path / "dask", root, p).read_bytes()
                == output_of(tmp_path / "local", root, p).read_bytes())
    assert [(r.input, r.status, r.rows, r.sha256) for r in report.results] == [
        (r.input, r.status, r.rows, r.sha256) for r in local.results]
    for p in good[:2]:
        assert output_of(tmp_path / "dask", root, p).read_bytes() == expected_output(p, tmp_path)


@pytest.mark.slow
def test_cluster_worker_killed_mid_batch_loses_nothing(tmp_path: Path, client) -> None:  # type: ignore[no-untyped-def]
    root = tmp_path / "in"
    good = make_folder(root, 30, seconds=20.0)
    for name in BROKEN:
        (root / name).unlink()
    pids = client.run(os.getpid)
    killed: list[int] = []

    def kill_one(r: object) -> None:
        if not killed:
            pid = next(iter(pids.values()))
            os.kill(pid, signal.SIGKILL)  # a worker process dies while it works
            killed.append(pid)

    report = run_many([root], tmp_path / "out", client=client, on_result=kill_one)
    assert killed
    assert report.ok, [r.reason for r in report.results if not r.ok]
    assert report.count("done") == len(good)
    assert run_many([root], tmp_path / "local").ok
    for p in good:
        assert (output_of(tmp_path / "out", root, p).read_bytes()
                == output_of(tmp_path / "local", root, p).read_bytes())
    assert leftovers(tmp_path / "out") == []
    client.wait_for_workers(2, timeout=30)


@pytest.mark.slow
def test_cli_batch_on_a_scheduler_address_and_resume(tmp_path: Path, client) -> None:  # type: ignore[no-untyped-def]
    root = tmp_path / "in"
    good = make_folder(root, 4, seconds=1.0)
    address = client.scheduler.address
    out = tmp_path / "out"
    assert cli.main(["batch", str(root), "--out-dir", str(out), "--scheduler", address, "-q"]) == 1
    assert cli.main(["batch", str(root), "--out-dir", str(out), "--scheduler", address, "-q"]) == 1
    statuses = {Path(r.input).name: r.status for r in read_manifest(out / MANIFEST_NAME)}
    assert {k for k, v in statuses.items() if v == "skipped"} == {p.name for p in good}


@pytest.mark.slow
def test_evaluate_trials_on_the_cluster_equal_in_process(client) -> None:  # type: ignore[no-untyped-def]
    from rotorfusion.evaluation import evaluate_trials
    from rotorfusion.io import Recording

    recs = []
    for seed in range(3):
        sim = imu_from_trajectory(random_motion(5.0, RATE, seed=seed), RATE, seed=seed)
        recs.append(Recording(gyr=sim.gyr, acc=sim.acc, mag=sim.mag, rate=RATE, ref_quat=sim.quat,
                              name=f"t{seed}"))
    here = evaluate_trials(recs)
    there = evaluate_trials(recs, client=client)
    assert [t.name for t in there.trials] == ["t0", "t1", "t2"]
    assert [t.results for t in there.trials] == [t.results for t in here.trials]


# --- the local process pool (-j N without a cluster) ---------------------------------------

def _dies_once(item: int, marker_dir: str) -> int:
    """Task 3 ends its worker process the first time it runs (as a kill by pid would)."""
    marker = Path(marker_dir) / f"{item}.died"
    if item == 3 and not marker.exists():
        marker.touch()
        os._exit(3)
    return item * 10


def _always_dies(item: int) -> int:
    if item == 1:
        os._exit(3)
    return item * 10


def test_local_pool_runs_again_the_tasks_of_a_dead_worker(tmp_path: Path) -> None:
    from rotorfusion.batch import map_tasks

    got = dict(map_tasks(_dies_once, list(range(8)), str(tmp_path), jobs=2))
    assert got == {i: i * 10 for i in range(8)}  # nothing lost, nothing twice
    assert (tmp_path / "3.died").exists()


def test_local_pool_reports_a_task_that_always_kills_its_worker() -> None:
    from concurrent.futures.process import BrokenProcessPool

    from rotorfusion.batch import map_tasks

    # the others are in the pools it breaks, until each task runs alone: only it is blamed
    got = dict(map_tasks(_always_dies, list(range(6)), jobs=2))
    assert sorted(got) == list(range(6))
    assert isinstance(got[1], BrokenProcessPool)
    assert {i: got[i] for i in (0, 2, 3, 4, 5)} == {0: 0, 2: 20, 3: 30, 4: 40, 5: 50}


def test_clean_partials_removes_what_a_killed_worker_left(tmp_path: Path) -> None:
    # a worker killed while it wrote its output, or the record of it (atomic_output's
    # temporary name), leaves those behind; nothing else is touched
    from rotorfusion.batch import _clean_partials

    rec_dir = tmp_path / ".rotorfusion" / "run"
    rec_dir.mkdir(parents=True)
    stale = [tmp_path / ".p001_orientation.partial-0123456789ab.csv",
             rec_dir / ".p002_orientation.csv.json.f91564a4ffec.tmp"]
    kept = [tmp_path / "p003_orientation.csv", rec_dir / "p003_orientation.csv.json",
            tmp_path / ".hidden.tmp", tmp_path / ".notes.abc.tmp"]
    for p in stale + kept:
        p.write_text("x")
    _clean_partials(tmp_path)
    assert not any(p.exists() for p in stale)
    assert all(p.exists() for p in kept)

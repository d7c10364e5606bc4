"""The BROAD HDF5 loader: round trip of a file written with h5py, clear errors, a real trial."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from sim_broad import BROAD_DIR, simulated_recording, write_broad_file, write_trials_json

from rotorfusion import quaternion as quat
from rotorfusion.io import Recording, find_broad_files, load_broad
from rotorfusion.io.broad import BROAD_DATASETS, main_group

h5py = pytest.importorskip("h5py")


@pytest.fixture(scope="module")
def rec() -> Recording:
    return simulated_recording(duration=3.0, rate=50.0, seed=3)[0]


def test_load_broad_round_trip(tmp_path: Path, rec: Recording) -> None:
    path = write_broad_file(tmp_path / "01_sim.hdf5", rec, nan_rows=slice(10, 20), info="hello")
    out = load_broad(path)
    assert isinstance(out, Recording)
    np.testing.assert_array_equal(out.gyr, rec.gyr)
    np.testing.assert_array_equal(out.acc, rec.acc)
    np.testing.assert_array_equal(out.mag, rec.mag)
    np.testing.assert_array_equal(out.movement, rec.movement)
    assert out.movement.dtype == bool
    assert np.isnan(out.ref_quat[10:20]).all()
    np.testing.assert_array_equal(out.ref_quat[20:], rec.ref_quat[20:])
    assert out.rate == rec.rate
    assert out.timestamps is None
    assert (out.name, out.frame) == ("01_sim", "ENU")
    assert out.meta["info"] == "hello"
    assert "group" not in out.meta  # no trials.json beside the file


def test_load_broad_reads_group_from_trials_json(tmp_path: Path, rec: Recording) -> None:
    write_broad_file(tmp_path / "24_tap.hdf5", rec)
    write_broad_file(tmp_path / "02_rot.hdf5", rec)
    write_trials_json(tmp_path, {"24_tap": ["all_trials", "disturbed", "tapping"],
                                 "02_rot": ["all_trials", "undisturbed", "rotation"]})
    assert load_broad(tmp_path / "24_tap.hdf5").meta["group"] == "tapping"
    r = load_broad(tmp_path / "02_rot.hdf5")
    assert r.meta["group"] == "undisturbed"
    assert r.meta["groups"] == ["all_trials", "undisturbed", "rotation"]
    assert r.meta["description"] == "trial 02_rot"


def test_load_broad_with_position(tmp_path: Path, rec: Recording) -> None:
    path = write_broad_file(tmp_path / "t.hdf5", rec)
    assert load_broad(path, with_position=True).meta["opt_pos"].shape == (len(rec), 3)
    assert "opt_pos" not in load_broad(path).meta


@pytest.mark.parametrize("missing", BROAD_DATASETS)
def test_load_broad_missing_dataset(tmp_path: Path, rec: Recording, missing: str) -> None:
    path = write_broad_file(tmp_path / "t.hdf5", rec, skip=(missing,))
    with pytest.raises(ValueError, match=rf"missing dataset\(s\) \['{missing}'\]"):
        load_broad(path)


def test_load_broad_missing_sampling_rate(tmp_path: Path, rec: Recording) -> None:
    path = write_broad_file(tmp_path / "t.hdf5", rec, skip=("sampling_rate",))
    with pytest.raises(ValueError, match="sampling_rate"):
        load_broad(path)


def test_load_broad_wrong_shape(tmp_path: Path, rec: Recording) -> None:
    path = write_broad_file(tmp_path / "t.hdf5", rec, skip=("imu_mag",))
    with h5py.File(path, "a") as f:
        f.create_dataset("imu_mag", data=np.zeros((len(rec) - 1, 3)))
    with pytest.raises(ValueError, match=r"t\.hdf5: mag must have"):
        load_broad(path)


def test_load_broad_not_hdf5(tmp_path: Path) -> None:
    path = tmp_path / "t.hdf5"
    path.write_text("not an hdf5 file")
    with pytest.raises(ValueError, match="not a readable HDF5 file"):
        load_broad(path)


def test_load_broad_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nope\.hdf5"):
        load_broad(tmp_path / "nope.hdf5")


def test_load_broad_without_h5py_says_how_to_install(tmp_path: Path, rec: Recording,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_broad_file(tmp_path / "t.hdf5", rec)
    monkeypatch.setitem(sys.modules, "h5py", None)  # makes `import h5py` raise ImportError
    with pytest.raises(ImportError, match=r"pip install rotorfusion\[data\]") as info:
        load_broad(path)
    assert isinstance(info.value, ModuleNotFoundError)


def test_find_broad_files_expands_folders(tmp_path: Path, rec: Recording) -> None:
    for name in ("b.hdf5", "a.hdf5", "c.h5"):
        write_broad_file(tmp_path / name, rec)
    (tmp_path / "notes.txt").write_text("x")
    found = find_broad_files([tmp_path, tmp_path / "a.hdf5"])
    assert [p.name for p in found] == ["a.hdf5", "b.hdf5", "c.h5"]


def test_find_broad_files_takes_one_path_alone(tmp_path: Path, rec: Recording) -> None:
    # a str is iterable: it was once read as a list of one-character paths
    for name in ("b.hdf5", "a.hdf5"):
        write_broad_file(tmp_path / name, rec)
    assert [p.name for p in find_broad_files(str(tmp_path))] == ["a.hdf5", "b.hdf5"]
    assert find_broad_files(tmp_path / "a.hdf5") == [tmp_path / "a.hdf5"]


def test_find_broad_files_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"contains no \.hdf5"):
        find_broad_files([tmp_path])
    with pytest.raises(FileNotFoundError, match="missing"):
        find_broad_files([tmp_path / "missing"])
    with pytest.raises(ValueError, match="no trial path"):
        find_broad_files([])


def test_main_group_cases() -> None:
    info = [{"name": "undisturbed", "level": 1, "category": ""},
            {"name": "disturbed", "level": 1, "category": ""},
            {"name": "slow", "level": 2, "category": "speed"},
            {"name": "attached_magnet", "level": 2, "category": "disturbance"}]
    assert main_group(["all_trials", "disturbed", "attached_magnet"], info) == "attached_magnet"
    assert main_group(["all_trials", "undisturbed", "slow"], info) == "undisturbed"
    assert main_group(["undisturbed"]) == "undisturbed"
    assert main_group(["all_trials"], info) == ""


@pytest.mark.broad
def test_load_broad_real_trial() -> None:
    path = BROAD_DIR / "02_undisturbed_slow_rotation_B.hdf5"
    if not path.is_file():
        pytest.skip(f"BROAD trials not found in {BROAD_DIR}")
    rec = load_broad(path)
    assert len(rec) > 40_000
    assert rec.rate == pytest.approx(2000.0 / 7.0, rel=1e-9)  # 285.714… Hz, the BROAD README
    assert rec.meta["group"] == "undisturbed"
    assert 0 < rec.movement.sum() < len(rec)
    ok = np.isfinite(rec.ref_quat).all(axis=1)
    assert 0 < (~ok).sum() < len(rec) // 10
    np.testing.assert_allclose(np.linalg.norm(rec.ref_quat[ok], axis=1), 1.0, atol=1e-6)
    # At rest before the motion, the reference carries the accelerometer to +g up in ENU
    # and the magnetometer's horizontal part to north: the loader keeps the convention.
    rest = np.flatnonzero(ok & ~rec.movement)[:500]
    up = quat.rotate(rec.ref_quat[rest], rec.acc[rest]).mean(axis=0)
    assert np.degrees(np.arccos(up[2] / np.linalg.norm(up))) < 3.0
    assert np.linalg.norm(up) == pytest.approx(9.81, abs=0.3)
    field = quat.rotate(rec.ref_quat[rest], rec.mag[rest]).mean(axis=0)
    assert abs(np.degrees(np.arctan2(field[0], field[1]))) < 5.0  # heading of the field ≈ north

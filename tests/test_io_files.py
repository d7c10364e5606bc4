"""NPZ recordings and the suffix dispatch of ``read_recording`` (CSV, NPZ, BROAD HDF5)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rotorfusion.io import Recording, read_npz, read_recording, write_npz


def arrays(n: int = 30, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return {
        "gyr": rng.normal(size=(n, 3)),
        "acc": rng.normal(size=(n, 3)) + np.array([0.0, 0.0, 9.81]),
        "mag": rng.normal(size=(n, 3)),
        "time": np.cumsum(rng.uniform(0.001, 0.01, n)),
        "ref_quat": q / np.linalg.norm(q, axis=1, keepdims=True),
        "movement": rng.integers(0, 2, n).astype(bool),
    }


def test_read_npz_round_trip(tmp_path: Path) -> None:
    a = arrays()
    np.savez(tmp_path / "r.npz", **a, frame=np.array("NED"))
    rec = read_npz(tmp_path / "r.npz")
    assert isinstance(rec, Recording)
    for key in ("gyr", "acc", "mag", "ref_quat", "movement"):
        np.testing.assert_array_equal(getattr(rec, key), a[key])
    np.testing.assert_array_equal(rec.timestamps, a["time"])
    assert rec.frame == "NED"
    assert rec.name == "r"


def test_read_npz_units_and_rate(tmp_path: Path) -> None:
    a = arrays(seed=1)
    np.savez(tmp_path / "u.npz", gyr=a["gyr"], acc=a["acc"], time=a["time"] * 1e3)
    rec = read_npz(tmp_path / "u.npz", gyr_unit="deg/s", acc_unit="g", time_unit="ms")
    np.testing.assert_allclose(rec.gyr, np.radians(a["gyr"]), rtol=1e-15)
    np.testing.assert_allclose(rec.acc, a["acc"] * 9.80665, rtol=1e-15)
    np.testing.assert_allclose(rec.timestamps, a["time"], rtol=1e-15)
    assert rec.mag is None
    rec = read_npz(tmp_path / "u.npz", rate=50.0)
    assert rec.rate == 50.0
    assert rec.timestamps is None


def test_read_npz_accepts_broad_names(tmp_path: Path) -> None:
    a = arrays(seed=2)
    np.savez(tmp_path / "b.npz", imu_gyr=a["gyr"], imu_acc=a["acc"], imu_mag=a["mag"],
             opt_quat=a["ref_quat"], sampling_rate=np.float64(285.7))
    rec = read_npz(tmp_path / "b.npz")
    assert rec.rate == 285.7
    np.testing.assert_array_equal(rec.mag, a["mag"])
    np.testing.assert_array_equal(rec.ref_quat, a["ref_quat"])


@pytest.mark.parametrize(
    ("content", "match"),
    [({"acc": np.ones((3, 3)), "time": np.arange(3.0)}, r"no 'gyr' array; the file holds \['acc', 'time'\]"),
     ({"gyr": np.ones((3, 3)), "acc": np.ones((2, 3)), "time": np.arange(3.0)},
      "'acc' has 2 rows but 'gyr' has 3 rows"),
     ({"gyr": np.ones((3, 3)), "acc": np.ones((3, 3)), "time": np.array([0.0, 1.0, 1.0])},
      r"does not increase at row 2"),
     ({"gyr": np.ones((3, 3)), "acc": np.ones((3, 3)), "time": np.array([0.0, math.nan, 1.0])},
      r"time\[1\] is nan"),
     ({"gyr": np.ones((3, 3)), "acc": np.ones((3, 3))}, "no 'time' array and no 'rate'"),
     ({"gyr": np.ones((3, 3)), "imu_gyr": np.ones((3, 3)), "acc": np.ones((3, 3))}, "keep one")],
)
def test_read_npz_bad_content_raises(tmp_path: Path, content: dict, match: str) -> None:
    np.savez(tmp_path / "bad.npz", **content)
    with pytest.raises(ValueError, match=match):
        read_npz(tmp_path / "bad.npz")


def test_read_npz_not_npz_raises(tmp_path: Path) -> None:
    (tmp_path / "x.npz").write_bytes(b"this is not a zip file")
    with pytest.raises(ValueError, match="not a readable NPZ file"):
        read_npz(tmp_path / "x.npz")
    np.save(tmp_path / "y.npy", np.ones(3))
    (tmp_path / "y.npy").rename(tmp_path / "y.npz")
    with pytest.raises(ValueError, match="single array"):
        read_npz(tmp_path / "y.npz")
    with pytest.raises(FileNotFoundError):
        read_npz(tmp_path / "missing.npz")


def test_write_npz_round_trip_and_atomic(tmp_path: Path) -> None:
    a = arrays(seed=3)
    path = tmp_path / "out.npz"  # numpy would not append a second ".npz"
    write_npz(path, a, compress=True)
    with np.load(path, allow_pickle=False) as f:
        assert sorted(f.files) == sorted(a)
        for k, v in a.items():
            np.testing.assert_array_equal(f[k], v)
    with pytest.raises(ValueError, match="dtype object"):
        write_npz(tmp_path / "o.npz", {"x": np.array([{}, 1], dtype=object)})
    with pytest.raises(ValueError, match="identifiers"):
        write_npz(tmp_path / "o.npz", {"not ok": np.ones(2)})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.npz"]


def test_read_recording_dispatches_by_suffix(tmp_path: Path) -> None:
    a = arrays(n=10, seed=4)
    np.savez(tmp_path / "r.npz", **a)
    lines = ["t,gx,gy,gz,ax,ay,az"] + [
        ",".join(repr(float(v)) for v in (a["time"][i], *a["gyr"][i], *a["acc"][i])) for i in range(10)]
    (tmp_path / "r.csv").write_text("\n".join(lines) + "\n")
    from_npz = read_recording(tmp_path / "r.npz")
    from_csv = read_recording(tmp_path / "r.csv", gyr_unit="rad/s", time_unit="s")
    np.testing.assert_array_equal(from_npz.gyr, from_csv.gyr)
    np.testing.assert_array_equal(from_npz.timestamps, from_csv.timestamps)
    assert from_csv.mag is None
    assert from_npz.mag is not None
    with pytest.raises(ValueError, match=r"the option\(s\) gyr do not apply to NPZ"):
        read_recording(tmp_path / "r.npz", gyr="a,b,c")
    (tmp_path / "r.json").write_text("{}")
    with pytest.raises(ValueError, match=r"unknown file type '\.json'"):
        read_recording(tmp_path / "r.json")
    with pytest.raises(FileNotFoundError):
        read_recording(tmp_path / "nope.csv")


def test_read_recording_reads_broad_hdf5(tmp_path: Path) -> None:
    h5py = pytest.importorskip("h5py")
    a = arrays(n=20, seed=5)
    path = tmp_path / "01_trial.hdf5"
    with h5py.File(path, "w") as f:
        f["imu_gyr"], f["imu_acc"], f["imu_mag"] = a["gyr"], a["acc"], a["mag"]
        f["opt_quat"], f["movement"] = a["ref_quat"], a["movement"]
        f.attrs["sampling_rate"] = 285.0
    rec = read_recording(path)
    assert rec.rate == 285.0
    assert rec.frame == "ENU"
    np.testing.assert_array_equal(rec.gyr, a["gyr"])
    np.testing.assert_array_equal(rec.ref_quat, a["ref_quat"])
    assert read_recording(path, no_mag=True).mag is None
    with pytest.raises(ValueError, match=r"gyr_unit do not apply to BROAD HDF5"):
        read_recording(path, gyr_unit="deg/s")

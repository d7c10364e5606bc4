"""Simulated recordings with known orientation, and BROAD-layout HDF5 files written from them.

Shared by the tests of the BROAD loader, the peers and the evaluation. The truth comes from
``rotorfusion.simulate`` (a trajectory integrated with the exact exponential map); the files are
written with h5py directly, in the layout of the BROAD README, not with rotorfusion's loader.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import rotorfusion as rf
from rotorfusion.io import Recording

#: The BROAD trials beside the repository, when present.
BROAD_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "broad"


def simulated_recording(duration: float = 20.0, rate: float = 100.0, *, seed: int = 0,
                        max_rate_dps: float = 90.0, frame: str = "ENU",
                        noisy: bool = True) -> tuple[Recording, np.ndarray]:
    """A random motion at ``rate`` Hz: the Recording (with ``ref_quat`` = truth) and the truth.

    The first and last 2 s are at rest (like BROAD's trials) and are not in ``movement``.
    """
    n_rest = int(2 * rate)
    motion = rf.simulate.random_motion(duration, rate, max_rate_dps=max_rate_dps, seed=seed)
    quats = np.concatenate([np.repeat(motion[:1], n_rest, axis=0), motion,
                            np.repeat(motion[-1:], n_rest, axis=0)])
    if frame != "ENU":
        quats = rf.conventions.change_frame(quats, "ENU", frame)
    noise = rf.simulate.SensorNoise(gyr_std=0.002, acc_std=0.02, mag_std=0.3) if noisy else None
    sim = rf.simulate.imu_from_trajectory(quats, rate, frame=frame, noise=noise, seed=seed)
    movement = np.zeros(len(quats), dtype=bool)
    movement[n_rest:-n_rest] = True
    rec = Recording(gyr=sim.gyr, acc=sim.acc, mag=sim.mag, rate=rate, ref_quat=sim.quat,
                    movement=movement, name=f"sim_{seed}", frame=frame)
    return rec, sim.quat


def write_broad_file(path: Path, rec: Recording, *, skip: tuple[str, ...] = (),
                     nan_rows: slice | None = None, info: str = "simulated trial") -> Path:
    """Write ``rec`` as a BROAD trial: datasets imu_*, movement, opt_quat, opt_pos, attrs."""
    import h5py

    ref = np.array(rec.ref_quat, dtype=float)
    if nan_rows is not None:
        ref[nan_rows] = np.nan
    data = {"imu_gyr": rec.gyr, "imu_acc": rec.acc, "imu_mag": rec.mag, "movement": rec.movement,
            "opt_quat": ref, "opt_pos": np.zeros((len(rec), 3))}
    with h5py.File(path, "w") as f:
        for name, value in data.items():
            if name not in skip:
                f.create_dataset(name, data=value)
        if "sampling_rate" not in skip:
            f.attrs["sampling_rate"] = float(rec.rate)
        f.attrs["info"] = info
    return path


def write_trials_json(folder: Path, groups: dict[str, list[str]]) -> Path:
    """A minimal BROAD trials.json: trial name → its groups."""
    info = [{"name": "all_trials", "level": 0, "category": ""},
            {"name": "undisturbed", "level": 1, "category": ""},
            {"name": "disturbed", "level": 1, "category": ""},
            {"name": "rotation", "level": 2, "category": "motion"},
            {"name": "tapping", "level": 2, "category": "disturbance"}]
    data = {"groups": info,
            "trials": {k: {"description": f"trial {k}", "groups": v} for k, v in groups.items()}}
    path = folder / "trials.json"
    path.write_text(json.dumps(data), encoding="utf-8")
    return path

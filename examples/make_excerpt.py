"""Cut the bundled demo recording out of a BROAD trial.

    python examples/make_excerpt.py [--broad DIR]

Reads ``07_undisturbed_fast_rotation_B.hdf5`` from the BROAD folder (default
``../shared/data/broad`` beside the repository), keeps the samples from START_S to STOP_S and
writes ``examples/broad_07_fast_rotation_excerpt.csv``: time (s, from the trial's start), the
gyroscope (rad/s), accelerometer (m/s²) and magnetometer (µT), the optical reference quaternion
(sensor-to-ENU, scalar first, ``nan`` where the optical system lost the marker) and BROAD's
``movement`` mask. Values are rounded to SIGNIFICANT digits to keep the file small (far below
the sensors' resolution). See examples/ATTRIBUTION.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import h5py
import numpy as np

from rotorfusion.io import write_csv

TRIAL = "07_undisturbed_fast_rotation_B"
START_S = 18.0  # 8.5 s at rest, then fast rotations (BROAD's movement phase starts at 26.5 s)
STOP_S = 54.0
SIGNIFICANT = 7

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "examples" / "broad_07_fast_rotation_excerpt.csv"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--broad", type=Path, default=ROOT.parent / "shared" / "data" / "broad",
                        help="folder with the BROAD HDF5 trials")
    parser.add_argument("-o", "--output", type=Path, default=OUT)
    args = parser.parse_args()
    with h5py.File(args.broad / f"{TRIAL}.hdf5", "r") as f:
        rate = float(f.attrs["sampling_rate"])
        start, stop = round(START_S * rate), round(STOP_S * rate)
        gyr, acc, mag = (f[k][start:stop] for k in ("imu_gyr", "imu_acc", "imu_mag"))
        ref, movement = f["opt_quat"][start:stop], f["movement"][start:stop]
    time = np.arange(start, stop) / rate
    columns = {"time_s": time}
    for name, unit, data in (("gyr", "rad_s", gyr), ("acc", "m_s2", acc), ("mag", "uT", mag)):
        for i, axis in enumerate("xyz"):
            columns[f"{name}_{axis}_{unit}"] = data[:, i]
    for i, c in enumerate("wxyz"):
        columns[f"ref_q{c}"] = ref[:, i]
    columns["movement"] = movement.astype(bool)
    formats = {k: f"%.{SIGNIFICANT}g" for k in columns if k not in ("time_s", "movement")}
    formats["time_s"] = "%.6f"
    write_csv(args.output, columns, formats=formats)
    print(f"wrote {args.output}: samples {start}:{stop} of {TRIAL} ({stop - start} rows, "
          f"{(stop - start) / rate:.1f} s at {rate:.3f} Hz), {args.output.stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()

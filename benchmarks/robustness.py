"""Long-run robustness: 10⁷ samples of a static and of a continuously rotating sensor.

Writes ``benchmarks/results/robustness.md`` and ``.json``. Run: ``python benchmarks/robustness.py
[--samples N]``. The sensor is simulated at 100 Hz (10⁷ samples ≈ 27.8 hours) with the noise
of an MPU-9250 and a constant gyro bias; the truth is known exactly.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

import rotorfusion as rf
from rotorfusion import quaternion as quat
from rotorfusion import simulate as sim

RESULTS = Path(__file__).resolve().parent / "results"
RATE = 100.0


def static_truth(n: int) -> np.ndarray:
    """A tilted, constant orientation (N, 4)."""
    q0 = quat.quaternion_from_euler([np.radians(20.0), np.radians(-10.0), np.radians(130.0)])
    return np.broadcast_to(q0, (n, 4))


def rotating_truth(n: int, rate_dps: float = 90.0) -> np.ndarray:
    """Constant rotation about a tilted body axis, in closed form (N, 4)."""
    t = np.arange(n) / RATE
    axis = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    q0 = quat.quaternion_from_euler([0.3, -0.2, 1.0])
    spin = quat.quaternion_from_axis_angle(axis, np.radians(rate_dps) * t)
    return quat.multiply(q0, spin)


def sensors(truth: np.ndarray, noise: sim.SensorNoise, seed: int) -> tuple[np.ndarray, ...]:
    """gyr, acc, mag for a trajectory, in chunks to bound the temporaries."""
    n = truth.shape[0]
    gyr, acc, mag = (np.empty((n, 3)) for _ in range(3))
    chunk = 1_000_000
    for start in range(0, n, chunk):
        stop = min(n, start + chunk + 1)
        rec = sim.imu_from_trajectory(np.ascontiguousarray(truth[start:stop]), RATE, noise=noise,
                                      seed=seed + start)
        m = stop - start if stop == n else stop - start - 1
        gyr[start:start + m] = rec.gyr[:m]
        acc[start:start + m] = rec.acc[:m]
        mag[start:start + m] = rec.mag[:m]
        if start == 0:
            gyr[0] = rec.gyr[1]
    return gyr, acc, mag


def run_case(name: str, truth: np.ndarray, params: rf.FilterParams) -> dict[str, float]:
    noise = sim.SensorNoise.mpu9250(RATE, bias_dps=(0.5, -0.3, 0.4))
    gyr, acc, mag = sensors(truth, noise, seed=11)
    t0 = time.perf_counter()
    res = rf.fuse(gyr, acc, mag, rate=RATE, params=params)
    seconds = time.perf_counter() - t0
    norm_dev = float(np.abs(np.linalg.norm(res.quat, axis=1) - 1.0).max())
    err = np.degrees(quat.angle_between(res.quat, truth))
    n = len(err)
    last = err[-n // 10:]
    first = err[n // 10: n // 5]
    return {
        "case": name, "samples": n, "hours": n / RATE / 3600.0, "fuse_seconds": seconds,
        "max_norm_deviation": norm_dev, "error_rms_deg": float(np.sqrt(np.mean(err**2))),
        "error_p99_deg": float(np.percentile(err, 99)), "error_max_deg": float(err.max()),
        "error_rms_second_tenth_deg": float(np.sqrt(np.mean(first**2))),
        "error_rms_last_tenth_deg": float(np.sqrt(np.mean(last**2))),
        "valid_fraction": float(res.valid.mean()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", type=int, default=10_000_000)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    n = args.samples
    rows = []
    for label, params in (("default", rf.FilterParams()), ("paper", rf.FilterParams.paper())):
        rows.append({**run_case("static", static_truth(n), params), "params": label})
        rows.append({**run_case("rotating 90°/s", rotating_truth(n), params), "params": label})
        print(rows[-2], rows[-1], sep="\n", file=sys.stderr)
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"date": time.strftime("%Y-%m-%d"), "python": platform.python_version(),
            "numpy": np.__version__, "rotorfusion": rf.__version__, "rate_hz": RATE,
            "command": "python benchmarks/robustness.py --samples " + str(n)}
    (args.out / "robustness.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    lines = [
        "# Long runs", "",
        f"`{meta['command']}` — {n:,} samples at {RATE:g} Hz ({n / RATE / 3600:.1f} h) of a simulated "
        "MPU-9250 (datasheet noise, gyro bias (0.5, −0.3, 0.4) °/s), truth known exactly. "
        f"Date {meta['date']}, Python {meta['python']}, numpy {meta['numpy']}.", "",
        "| params | motion | max \\|\\|q\\|−1\\| | RMS error ° | p99 ° | max ° | RMS 2nd tenth ° "
        "| RMS last tenth ° | fuse s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['params']} | {r['case']} | {r['max_norm_deviation']:.1e} | "
                     f"{r['error_rms_deg']:.3f} | {r['error_p99_deg']:.3f} | {r['error_max_deg']:.3f}"
                     f" | {r['error_rms_second_tenth_deg']:.3f} | {r['error_rms_last_tenth_deg']:.3f}"
                     f" | {r['fuse_seconds']:.2f} |")
    lines += ["", "Does the error grow? The RMS error of the last tenth of each run against that of "
              "the second tenth (the first tenth holds the start-up):", ""]
    for r in rows:
        ratio = r["error_rms_last_tenth_deg"] / r["error_rms_second_tenth_deg"]
        verdict = ("no growth beyond the noise" if ratio < 1.2
                   else "**it grows: the estimate drifts**")
        lines.append(f"* {r['params']}, {r['case']}: last/second tenth = {ratio:.2f} — {verdict}")
    worst = max(r["max_norm_deviation"] for r in rows if r["params"] == "paper")
    lines += ["", "The paper's preset renormalises with one Newton step from 1 (fast mode, "
              f"multiply–add only): |q| stays within {worst:.1e} of 1; the default "
              "(exact 1/√) within rounding error. The residual error of the paper's preset "
              "at rest is the uncorrected gyro bias times τ.", ""]
    (args.out / "robustness.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())

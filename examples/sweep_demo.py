"""The stateful rotor at work: the sweep of the paper's Section 3.1 (Fig. 7).

A sensor turns by θ from −360° to 360° about the fixed axis n ∝ (1, 2, 3). Its accelerometer
and magnetometer readings are simulated from the known orientation, the attitude is recomputed
from them at every sample (DCM, FQA, SAAM), and the raw rotors are compared with the same
rotors after :func:`rotorfusion.stateful.make_stateful`.

A sign jump is a step between neighbouring samples of more than 1 (a hemisphere change gives
about 2; a smooth step is about ``2 sin(dθ/4)``); NaN samples are left out of the steps.
Run with ``python examples/sweep_demo.py``.
"""

from __future__ import annotations

import numpy as np

import rotorfusion as rf
from rotorfusion import quaternion as quat

STEP_DEG = 0.5
AXIS = np.array([1.0, 2.0, 3.0])
GRAVITY = 9.81  # m/s²
FIELD_ENU = 48.0 * np.array([0.0, np.cos(np.radians(60.0)), -np.sin(np.radians(60.0))])  # µT


def simulate(theta: np.ndarray, frame: rf.Frame = rf.Frame.ENU) -> tuple[np.ndarray, ...]:
    """True sensor-to-ENU rotors for the sweep and the readings they produce."""
    truth = quat.quaternion_from_axis_angle(AXIS, theta)  # eq. (1), continuous in θ
    to_sensor = quat.conjugate(truth)
    acc = quat.rotate(to_sensor, GRAVITY * frame.up)  # specific force: +g along up
    mag = quat.rotate(to_sensor, FIELD_ENU)
    return truth, acc, mag


def jumps_and_largest_step(q: np.ndarray) -> tuple[int, float]:
    """Sign jumps and the largest step between neighbouring samples (NaN samples dropped)."""
    q = q[np.isfinite(q).all(axis=1)]
    steps = np.linalg.norm(np.diff(q, axis=0), axis=1)
    return int(np.sum(steps > 1.0)), float(steps.max())


def main() -> None:
    theta = np.radians(np.arange(-360.0, 360.0 + STEP_DEG / 2, STEP_DEG))
    truth, acc, mag = simulate(theta)
    smooth_step = 2 * np.sin(np.radians(STEP_DEG) / 4)
    print(f"sweep: θ from -360° to 360° in steps of {STEP_DEG}° about n ∝ (1, 2, 3), "
          f"{theta.size} samples")
    print(f"a smooth rotor moves by 2 sin(dθ/4) = {smooth_step:.5f} per step\n")
    print(f"{'method':<8} {'rotor':<9} {'NaN':>4} {'sign jumps':>11} {'largest step':>13} "
          f"{'max error':>10}")
    for name, method in (("dcm", rf.vectors.dcm), ("fqa", rf.vectors.fqa),
                         ("saam", rf.vectors.saam)):
        raw = method(acc, mag, frame="ENU")
        for label, q in (("raw", raw), ("stateful", rf.stateful.make_stateful(raw))):
            jumps, largest = jumps_and_largest_step(q)
            nan = int(np.isnan(q).any(axis=1).sum())
            error = np.degrees(np.nanmax(quat.angle_between(q, truth)))
            print(f"{name:<8} {label:<9} {nan:>4} {jumps:>11} {largest:>13.5f} "
                  f"{error:>9.1e}°")
    print("\nThe stateful rotors move by one smooth step per sample (two across a NaN sample);")
    print("the raw ones jump between q and -q. SAAM is NaN where it is 0/0: here at θ = 0 and")
    print("±360°, where the sensor is level.")


if __name__ == "__main__":
    main()

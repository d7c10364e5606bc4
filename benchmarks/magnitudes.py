"""Issue 17: largest error of the scale-invariant functions over input magnitudes 1e-300..1e300.

Writes ``benchmarks/results/magnitudes.md``. Run: ``python benchmarks/magnitudes.py``. Every
function gets its input times ``10**k`` (k = -300, -296, ..., 300) and is compared with scipy's
``Rotation`` at unit scale (or with the function's own unit-scale result where scipy has no
such function); ``inf`` means a NaN or inf came out. Fixed cases add subnormal inputs (5e-324),
mixed magnitudes, tiny rotations and the Euler round trip at and next to gimbal lock.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

import rotorfusion as rf
from rotorfusion import quaternion as quat

RESULTS = Path(__file__).resolve().parent / "results"
SCALES = 10.0 ** np.arange(-300, 301, 4)
SUB = 5e-324


def _err(a: np.ndarray, b: np.ndarray) -> float:
    d = np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))
    return float(np.max(np.where(np.isnan(d), np.inf, d)))


def _rot_err(a: np.ndarray, b: np.ndarray) -> float:
    return _err(quat.angle_between(a, b), 0.0)


def measure() -> dict[str, float]:
    """The largest error of each function over the sweep, and of the fixed cases."""
    res: dict[str, float] = {}

    def record(name: str, e: float) -> None:
        res[name] = max(res.get(name, 0.0), e)

    rng = np.random.default_rng(17)
    n = 40
    q = Rotation.random(n, random_state=1).as_quat(scalar_first=True)
    p = Rotation.random(n, random_state=2).as_quat(scalar_first=True)
    rq, rp = Rotation.from_quat(q, scalar_first=True), Rotation.from_quat(p, scalar_first=True)
    ref_m, ref_rv, ref_eu = rq.as_matrix(), rq.as_rotvec(), rq.as_euler("ZYX")[:, ::-1]
    ref_ab = (rp * rq.inv()).magnitude()
    axis, ang = rng.normal(size=(n, 3)), rng.uniform(-3, 3, n)
    ref_aa = Rotation.from_rotvec(axis / np.linalg.norm(axis, axis=1, keepdims=True) * ang[:, None])
    ref_aa_q = ref_aa.as_quat(scalar_first=True)
    sim = rf.simulate.imu_from_trajectory(rf.simulate.random_motion(1.0, 50.0, seed=4), 50.0)
    acc, mag = sim.acc, sim.mag
    methods = {"dcm": rf.vectors.dcm, "fqa": rf.vectors.fqa, "saam": rf.vectors.saam}
    vec_ref = {name: f(acc, mag) for name, f in methods.items()}
    ref_tilt = rf.vectors.tilt(acc)
    ref_axis = rf.fastmath.rotation_axis(q)
    ref_sign = rf.stateful.stateful_sign(q, p)
    for s in SCALES:
        record("normalize", _err(quat.normalize(s * q), q))
        record("matrix_from_quaternion", _err(quat.matrix_from_quaternion(s * q), ref_m))
        record("rotation_vector_from_quaternion", _err(quat.rotation_vector_from_quaternion(s * q), ref_rv))
        record("axis_angle_from_quaternion (angle)",
               _err(quat.axis_angle_from_quaternion(s * q)[1], np.linalg.norm(ref_rv, axis=1)))
        record("euler_from_quaternion", _err(quat.euler_from_quaternion(s * q), ref_eu))
        for t in (s, 1.0):
            record("angle_between", _err(quat.angle_between(s * p, t * q), ref_ab))
        record("quaternion_from_axis_angle", _err(quat.quaternion_from_axis_angle(s * axis, ang), ref_aa_q))
        record("fastmath.rotation_axis", _err(rf.fastmath.rotation_axis(s * q), ref_axis))
        record("stateful.stateful_sign (sign flips)",
               _err(rf.stateful.stateful_sign(s * q, s * p)[:, 0] / s, ref_sign[:, 0]))
        for t in (s, 1.0, 1.0 / s):
            for name, f in methods.items():
                record(f"vectors.{name} (rad)", _rot_err(f(s * acc, t * mag), vec_ref[name]))
            record("vectors.dcm inv_sqrt=quake vs exact (rad)",
                   _rot_err(rf.vectors.dcm(s * acc, t * mag, inv_sqrt="quake"), vec_ref["dcm"]))
        record("vectors.tilt (rad)", _rot_err(rf.vectors.tilt(s * acc), ref_tilt))
    for k in range(10, 307, 2):  # rotations by 1e-k rad: relative error
        th = 10.0 ** -k
        qq = np.array([1.0, th / 2, 0.0, 0.0])
        record("rotation vector of 1e-10..1e-306 rad (rel.)",
               abs(float(quat.rotation_vector_from_quaternion(qq)[0]) - th) / th)
        record("angle_between of 1e-10..1e-306 rad (rel.)",
               abs(float(quat.angle_between(qq, [1.0, 0, 0, 0])) - th) / th)
    eul = np.stack([rng.uniform(-3, 3, 200), np.where(rng.random(200) < 0.5, 1.0, -1.0) * np.pi / 2,
                    rng.uniform(-3, 3, 200)], -1)
    for name, offset in (("at", 0.0), ("1e-15..1e-5 rad from", 1.0)):
        e = eul.copy()
        e[:, 1] -= offset * np.sign(e[:, 1]) * 10.0 ** rng.uniform(-15, -5, 200)
        ql = Rotation.from_euler("ZYX", e[:, ::-1]).as_quat(scalar_first=True)
        back = quat.quaternion_from_euler(quat.euler_from_quaternion(ql))
        record(f"Euler round trip {name} gimbal lock (deg)", float(np.degrees(_rot_err(back, ql))))
    mixed = np.array([[1e300, 1e-300, 0, 0], [1e-300, 0, -1e300, SUB]])
    record("normalize, mixed 1e300 / 1e-300", _err(quat.normalize(mixed), [[1, 0, 0, 0], [0, 0, -1, 0]]))
    record("normalize, subnormal", _err(quat.normalize([[SUB, 0, 0, 0], [1, SUB, 0, 0]]),
                                        [[1, 0, 0, 0], [1, SUB, 0, 0]]))
    record("rotation_vector_from_quaternion, subnormal",
           _err(quat.rotation_vector_from_quaternion([1, SUB, 0, 0]), [2 * SUB, 0, 0]))
    record("matrix_from_quaternion, subnormal",
           _err(quat.matrix_from_quaternion([0, SUB, 0, 0]), np.diag([1.0, -1, -1])))
    level = np.array([1.0, 0, 0, 0])
    for name in ("dcm", "fqa"):
        record(f"vectors.{name}, subnormal (rad)",
               _rot_err(methods[name]([0, 0, SUB], [2 * SUB, 0, -4 * SUB], frame="NWU"), level))
    record("vectors.tilt, subnormal (rad)", _rot_err(rf.vectors.tilt([0, 0, SUB]), level))
    return res


def main() -> None:
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        res = measure()
    lines = ["# Errors over input magnitudes 1e-300..1e300 (issue 17)", "",
             "Written by `python benchmarks/magnitudes.py`; `inf`: a NaN or inf came out.", "",
             "| function | largest error |", "|---|---|"]
    lines += [f"| {k} | {v:.3g} |" for k, v in res.items()]
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "magnitudes.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()

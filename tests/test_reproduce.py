"""`rotorfusion reproduce`: the counting numbers, the measures, and the report against the code.

The command runs once (quick sizes) into a temporary folder; the tests then check that every
figure and the report exist, that the report holds exactly the claim rows the code builds from
``results.json``, that those numbers are what the experiment functions return, and recompute a
few of them independently (scipy rotations, the closed form of eq. (19), the Hamilton product).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from helpers import simulate_acc_mag
from scipy.spatial.transform import Rotation

import rotorfusion as rf
from rotorfusion import _scalar, cli
from rotorfusion.filters import kernel as K
from rotorfusion.reproduce import SIZES, compute
from rotorfusion.reproduce import experiments as E
from rotorfusion.reproduce import opcount as oc
from rotorfusion.reproduce import tables as T
from rotorfusion.reproduce.figures import FIGURE_FILES
from rotorfusion.reproduce.report import claims

pytest.importorskip("matplotlib")

QUICK = SIZES["quick"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reproduction")
    assert cli.main(["reproduce", "--quick", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def results(run_dir: Path) -> dict:
    return json.loads((run_dir / "results.json").read_text(encoding="utf-8"))


# ------------------------------------------------------------------------- counting numbers

def test_counting_known_expression_counts_and_value() -> None:
    c = oc.OpCounter()
    x, y, z = oc.Counting(3.0, c), oc.Counting(4.0, c), oc.Counting(-2.0, c)
    r = (x * y + z) / (x - 1.0) - 2.0 * -z
    assert float(r) == pytest.approx((3.0 * 4.0 - 2.0) / (3.0 - 1.0) - 2.0 * 2.0)
    assert dict(c.total) == {"mul": 2, "add": 3, "div": 1, "neg": 1}
    if x > y or abs(z) >= 2.0:  # x > y is False (1 cmp, 1 branch), then abs, cmp, branch
        pass
    assert c.total["cmp"] == 2
    assert c.total["branch"] == 2
    assert c.total["abs"] == 1


def test_counting_constants_only_are_not_counted() -> None:
    c = oc.OpCounter()
    x = oc.Counting(2.0, c)
    k = 1.0 - 0.25  # constants: folded by a compiler, not counted
    _ = k * x
    assert dict(c.total) == {"mul": 1}


def test_counting_qmul_is_the_hamilton_product() -> None:
    rng = np.random.default_rng(3)
    p, q = rng.normal(size=(2, 4))
    p, q = p / np.linalg.norm(p), q / np.linalg.norm(q)
    c = oc.OpCounter()
    out = oc.counting_kernel(_scalar.qmul, c)(*[oc.Counting(v, c) for v in (*p, *q)])
    got = np.array([float(v) for v in out])
    ref = (Rotation.from_quat(p, scalar_first=True) * Rotation.from_quat(q, scalar_first=True)
           ).as_quat(scalar_first=True)
    assert np.allclose(got * np.sign(got[0] * ref[0]), ref, atol=1e-12)
    assert dict(c.total) == {"mul": 16, "add": 12}  # 4 × 4 products, 4 × 3 sums


def test_counting_fast_inv_sqrt_counts_integer_ops_apart() -> None:
    c = oc.OpCounter()
    fn = oc.counting_kernel(_scalar.inv_sqrt, c)
    y = fn(oc.Counting(2.0, c), _scalar.ISQRT_QUAKE)
    assert float(y) == pytest.approx(float(rf.fastmath.inv_sqrt(2.0)), rel=1e-12)
    # y (1.5 − 0.5 x y²): 4 ×, 1 −; the bit trick: one integer − and one shift
    assert dict(c.total) == {"mul": 4, "add": 1, "int_add": 1, "int_shift": 1}
    c.reset()
    fn(oc.Counting(2.0, c), _scalar.ISQRT_EXACT)
    assert dict(c.total) == {"sqrt": 1, "div": 1}


def test_counting_dcm_rotor_follows_the_data_path() -> None:
    dcm_mod = __import__("rotorfusion.vectors.dcm", fromlist=["dcm_rotor"])
    for axis in ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]):
        for angle in (0.3, 2.6):
            q = rf.quaternion.quaternion_from_axis_angle(axis, angle)
            R = rf.quaternion.matrix_from_quaternion(q)
            c = oc.OpCounter()
            out = oc.counting_kernel(dcm_mod.dcm_rotor, c)(*[oc.Counting(v, c) for v in
                                                             R.reshape(-1)], 0)
            ref = dcm_mod.dcm_rotor(*R.reshape(-1), 0)
            assert [float(v) for v in out] == pytest.approx(list(ref), abs=1e-12)
            assert c.total["cmp"] == c.total["branch"] >= 3  # argmax by comparisons


def test_counting_numpy_unknown_function_raises() -> None:
    ns = oc._CountingNumpy(oc.OpCounter())
    with pytest.raises(AttributeError, match=r"np\.arctan2"):
        _ = ns.arctan2


def test_counting_rejects_a_plain_function() -> None:
    with pytest.raises(TypeError, match="fn must be a compiled"):
        oc.counting_kernel(lambda x: x, oc.OpCounter())
    with pytest.raises(TypeError, match="counter"):
        oc.Counting(1.0, None)  # type: ignore[arg-type]


def test_count_step_is_the_compiled_step_and_parts_add_up() -> None:
    t = T.operation_tables()
    assert t["step_max_state_difference"] < 1e-12
    total = {k: sum(p.get(k, 0) for name, p in t["breakdown"].items()
                    if name != "output conversion") for k in oc.CATEGORIES}
    assert {k: v for k, v in total.items() if v} == t["table2"]["step"]
    # eq. (16): α p + (1 − α) s on four components is 8 ×, 4 +, beside the 16/12 product
    blend = {k: t["table2"]["complementary"].get(k, 0) - t["table2"]["product"].get(k, 0)
             for k in ("mul", "add")}
    assert blend == {"mul": 8, "add": 4}
    assert t["table2"]["product"] == {"mul": 16, "add": 12}
    # the paper's configuration: the coefficient array took the paper's path (no extensions)
    assert t["config"] == rf.FilterParams.paper().to_dict()
    assert t["step_flags"] & K.FLAGS_INVALID == 0


# --------------------------------------------------------------------------------- measures

def test_sign_jumps_counts_hemisphere_switches_across_nan() -> None:
    q = np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0], [np.nan] * 4, [1.0, 0, 0, 0],
                  [0.9, 0.1, 0, 0]])
    assert E.sign_jumps(q) == 2
    assert E.largest_step(q) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="q must have shape"):
        E.sign_jumps(np.zeros(4))


def test_nan_ranges_runs() -> None:
    x = np.arange(6.0)
    assert E.nan_ranges(x, [True, True, False, True, False, False]) == [(0.0, 1.0), (3.0, 3.0)]
    assert E.nan_ranges(x, np.zeros(6, bool)) == []
    with pytest.raises(ValueError, match="same shape"):
        E.nan_ranges(x, [True])


def test_integrate_right_product_matches_scipy_and_left_differs() -> None:
    rng = np.random.default_rng(7)
    gyr = rng.normal(size=(50, 3))
    dt = 0.01
    q0 = np.array([0.8, 0.2, -0.4, 0.4]) / np.linalg.norm([0.8, 0.2, -0.4, 0.4])
    ref = Rotation.from_quat(q0, scalar_first=True)
    for g in gyr:
        ref = ref * Rotation.from_rotvec(g * dt)  # body-frame increment on the right
    right = E.integrate(q0, gyr, dt, left=False)
    left = E.integrate(q0, gyr, dt, left=True)
    assert rf.quaternion.angle_between(right[-1], ref.as_quat(scalar_first=True)) < 1e-12
    assert rf.quaternion.angle_between(left[-1], right[-1]) > 1e-3
    # one axis, from the identity (the paper's hand test): the rotors commute with the state
    fixed = np.tile([0.3, -0.1, 0.2], (50, 1))
    ident = [1.0, 0.0, 0.0, 0.0]
    assert np.allclose(E.integrate(ident, fixed, dt, left=True),
                       E.integrate(ident, fixed, dt, left=False), atol=1e-14)
    assert not np.allclose(E.integrate(q0, fixed, dt, left=True),  # but not from any start
                           E.integrate(q0, fixed, dt, left=False), atol=1e-3)


# ------------------------------------------------------------------------ the command

R, P, D, N = "reproduced", "partly reproduced", "differs", "not in the paper"
#: the verdict of every claim of the quick run, in report order, by where it is in the paper
VERDICTS = {
    "Fig. 1": [R], "Fig. 3": [R], "Fig. 4": [R], "Fig. 6": [R, R], "Fig. 7": [R], "Fig. 8": [R],
    "Figs. 7–8": [P], "Fig. 9": [R, R, N], "§3.2": [N], "Fig. 12 (left)": [R],
    "Fig. 12 (right)": [R], "Fig. 13": [R, R, R], "Table 1": [D, D], "§2.3.1": [D],
    "Table 2": [D, P], "§4.2": [R], "Tables 1–2": [D], "eq. (14)": [D],
}

def test_reproduce_writes_every_figure_and_the_report(run_dir: Path, results: dict) -> None:
    report = (run_dir / "report.md").read_text(encoding="utf-8")
    for name in FIGURE_FILES.values():
        data = (run_dir / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert f"]({name})" in report
    assert results["figures"] == FIGURE_FILES
    assert results["quick"] is True


def test_reproduce_report_rows_are_the_claims_of_the_results(run_dir: Path, results: dict) -> None:
    report = (run_dir / "report.md").read_text(encoding="utf-8")
    rows = claims(results)
    assert len(rows) >= 20
    for c in rows:
        assert c.row() in report
    # each claim's verdict, pinned: a change of any of them is a finding to look at, not noise
    verdicts: dict[str, list[str]] = {}
    for c in rows:
        verdicts.setdefault(c.where, []).append(c.verdict)
    assert verdicts == VERDICTS
    # the figure and table numbers the brief lists are all among the claims
    wheres = {c.where for c in rows}
    assert {"Fig. 1", "Fig. 3", "Fig. 4", "Fig. 6", "Fig. 7", "Fig. 8", "Fig. 9",
            "Fig. 12 (left)", "Fig. 13", "Table 1", "Table 2", "eq. (14)"} <= wheres


def test_reproduce_numbers_are_what_the_functions_return(results: dict) -> None:
    _, fresh = compute(quick=True)
    for key in ("rotors", "arccos", "sweep", "hand", "gyro_order", "opcount",
                "hand_alpha_search"):
        assert fresh[key] == results[key], key


def test_reproduce_numbers_recomputed_independently(results: dict) -> None:
    # eq. (19) from its closed form on the same grid
    w = np.linspace(-1.0, 1.0, QUICK["arccos_n"])
    b = 0.351
    approx = np.where(w >= 0, (np.pi - b * w) * np.sqrt(1 - w),
                      2 * np.pi - (np.pi + b * w) * np.sqrt(1 + w))
    err = np.degrees(np.max(np.abs(approx - 2 * np.arccos(w))))
    assert results["arccos"]["max_error_deg"] == pytest.approx(err, rel=1e-12)
    assert results["arccos"]["max_error_deg"] < 0.5
    # the sweep's DCM: sign flips of consecutive rotors, data simulated with scipy
    _, truth = rf.simulate.axis_sweep(QUICK["sweep_n"])
    acc, mag = simulate_acc_mag(Rotation.from_quat(truth, scalar_first=True), "ENU")
    q = rf.vectors.dcm(acc, mag)
    flips = int(np.sum(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0))
    assert results["sweep"]["dcm_stateless_jumps"] == flips > 0
    assert results["sweep"]["dcm_stateful_jumps"] == 0
    # SAAM's singular samples are where the sensor's z axis points up
    z_up = Rotation.from_quat(truth, scalar_first=True).apply([0.0, 0.0, 1.0])[:, 2]
    assert results["sweep"]["saam_nan_count"] == int(np.sum(z_up > 1 - 1e-12))
    # the stateful filter on the simulated hand experiment, error by scipy
    h = results["hand"]
    truth = rf.simulate.hand_experiment(h["rate"])
    rec = rf.simulate.imu_from_trajectory(truth, h["rate"], noise=rf.simulate.SensorNoise.mpu9250(
        h["rate"]), seed=h["seed"])
    est = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=h["rate"],
                  params=rf.FilterParams.paper(alpha=h["alpha"])).quat
    e = (Rotation.from_quat(est, scalar_first=True).inv()
         * Rotation.from_quat(truth, scalar_first=True)).magnitude()
    assert h["cf_stateful_orientation_rmse_deg"] == pytest.approx(
        math.degrees(np.sqrt(np.mean(e * e))), rel=1e-9)
    assert h["alpha"] == min(results["hand_alpha_search"], key=lambda r: r[1])[0]


def test_reproduce_rotor_and_gyro_order_recomputed_independently(results: dict) -> None:
    # Fig. 1: eq. (1) from its closed form, read with w >= 0, flips twice (at ±180°)
    theta = np.linspace(-2 * np.pi, 2 * np.pi, QUICK["rotor_n"])
    axis = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    q = np.concatenate([np.cos(theta / 2)[:, None], np.sin(theta / 2)[:, None] * axis], axis=1)
    canonical = q * np.where(q[:, :1] < 0, -1.0, 1.0)
    flips = np.flatnonzero(np.sum(canonical[1:] * canonical[:-1], axis=1) < 0)
    r = results["rotors"]
    assert r["canonical_jumps"] == len(flips) == 2
    assert np.allclose(np.abs(r["canonical_jump_theta_deg"]), 180.0, atol=720 / (QUICK["rotor_n"] - 1))
    assert r["close_jumps"] == r["far_jumps"] == 0
    # eq. (14) as printed, integrated with scipy: the rotor composed on the left
    g = results["gyro_order"]
    truth = rf.simulate.random_motion(g["duration_s"], g["rate"], seed=g["seed"])
    rec = rf.simulate.imu_from_trajectory(truth, g["rate"])
    est = Rotation.from_quat(truth[0], scalar_first=True)
    worst = 0.0
    for i in range(1, len(truth)):
        est = Rotation.from_rotvec(rec.gyr[i] / g["rate"]) * est
        worst = max(worst, (est.inv() * Rotation.from_quat(truth[i], scalar_first=True)).magnitude())
    assert g["left_max_deg"] == pytest.approx(math.degrees(worst), rel=1e-9)
    assert g["right_max_deg"] < 1e-9


def test_fast_arccos_best_beta_is_the_grid_minimum() -> None:
    a = E.fast_arccos(2001)
    w = a.w
    betas = np.linspace(0.34, 0.36, 2001)
    worst = [np.max(np.abs(np.where(w >= 0, (np.pi - b * w) * np.sqrt(1 - w),
                                    2 * np.pi - (np.pi + b * w) * np.sqrt(1 + w))
                           - 2 * np.arccos(w))) for b in betas]
    assert a.metrics["beta_best"] == pytest.approx(betas[int(np.argmin(worst))], abs=2e-5)
    assert math.radians(a.metrics["max_error_best_deg"]) <= min(worst) + 1e-12


def test_experiments_reject_bad_sizes() -> None:
    with pytest.raises(ValueError, match="n must be at least 3"):
        E.rotor_continuity(2)
    with pytest.raises(TypeError, match="n must be an int"):
        E.fast_arccos(100.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_heading"):
        E.section31_sweep(241, 1)
    with pytest.raises(ValueError, match="alphas"):
        E.hand_run(alphas=())


def test_reproduce_cli_rejects_a_file_as_out(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    assert cli.main(["reproduce", "--quick", "--out", str(f)]) == 2
    assert "is a file" in capsys.readouterr().err

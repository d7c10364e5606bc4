"""The fixed-point paper preset (csrc/fixed/rotorfusion_q.c) against the float64 paper preset.

Both get the same int16 counts (the float build their values times the LSB). The fixed build
follows the float one's arithmetic, its fast inverse square root included, so the two agree
to about 1e-5 degrees (docs/fixed-point.md); the issue's target is 0.1 degrees (mean).
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import rotorfusion as rf
from rotorfusion import simulate

ROOT = Path(__file__).resolve().parents[1]
BROAD = ROOT.parent / "shared" / "data" / "broad" / "02_undisturbed_slow_rotation_B.hdf5"
TARGET_DEG = 0.1  # the target (mean)
#: the two follow the same arithmetic: measured max 1.1e-5 deg on BROAD (all ten trials);
#: ten times that means they disagree somewhere (a changed magic constant of the fast
#: inverse square root, 0x5F375A86, gives 7e-5)
CLOSE_DEG = 1e-4


def _tool() -> Any:
    spec = importlib.util.spec_from_file_location("mcu_fixed_tool", ROOT / "tools" / "mcu_fixed.py")
    assert spec is not None
    assert spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["mcu_fixed_tool"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path]:
    tool = _tool()
    why = tool.host_missing()
    if why:
        pytest.skip(f"the fixed-point build is compiled for the host: {why}")
    return tool, tool.build_host(tmp_path_factory.mktemp("rfq"))


def _both(fx: tuple[Any, Path], g: np.ndarray, a: np.ndarray, m: np.ndarray | None,
          rate: float, *, timestamps: Any = None, frame: str = "ENU",
          **params: Any) -> tuple[np.ndarray, np.ndarray, Any, np.ndarray]:
    """flags and quaternions of the fixed build, the float64 result, the angle between."""
    tool, exe = fx
    dt_us = None
    if timestamps is not None:
        t = np.asarray(timestamps)
        dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
        dt_us = np.rint(dt * 1e6).astype(np.int64)
    kw = {k: params[k] for k in ("tau", "alpha", "stateful", "gap_s", "gyr_range_dps",
                                 "acc_range") if k in params}
    flags, q = tool.run_host(exe, g, a, m, rate, dt_us=dt_us, frame=frame, **kw)
    ref = tool.float_reference(g, a, m, None if timestamps is not None else rate,
                               timestamps=timestamps, frame=frame, **params)
    return flags, q, ref, tool.angle_deg(q, ref.quat)


def _simulated(seconds: float = 30.0, rate: float = 100.0, seed: int = 3) -> Any:
    quat = simulate.random_motion(seconds, rate, max_rate_dps=200.0, seed=seed)
    return simulate.imu_from_trajectory(quat, rate, noise=simulate.SensorNoise.mpu9250(rate),
                                        seed=seed)


def _counts(fx: tuple[Any, Path], sim: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return fx[0].quantise_recording(sim.gyr, sim.acc, sim.mag)


def _same_validity(q: np.ndarray, ref: Any) -> None:
    np.testing.assert_array_equal(np.isnan(q[:, 0]), np.isnan(np.asarray(ref.quat)[:, 0]))


def test_simulated_motion_follows_the_float64_paper_preset(fx):
    sim = _simulated()
    g, a, m = _counts(fx, sim)
    flags, q, ref, ang = _both(fx, g, a, m, sim.rate)
    np.testing.assert_array_equal(flags, ref.flags)
    assert np.nanmean(ang) <= TARGET_DEG
    assert np.nanmax(ang) <= CLOSE_DEG
    err_fixed = rf.metrics.rmse(q, sim.quat).total_deg
    err_float = rf.metrics.rmse(ref.quat, sim.quat).total_deg
    assert abs(err_fixed - err_float) < 1e-3


@pytest.mark.skipif(not BROAD.exists(), reason=f"{BROAD} is missing")
def test_a_broad_trial_follows_the_float64_paper_preset(fx):
    rec = rf.io.load_broad(BROAD)
    g, a, m = fx[0].quantise_recording(rec.gyr, rec.acc, rec.mag)
    flags, q, ref, ang = _both(fx, g, a, m, rec.rate)
    np.testing.assert_array_equal(flags, ref.flags)
    assert np.nanmean(ang) <= TARGET_DEG
    assert np.nanmax(ang) <= CLOSE_DEG
    fixed = rf.metrics.rmse(q, rec.ref_quat, rec.movement).total_deg
    float64 = rf.metrics.rmse(ref.quat, rec.ref_quat, rec.movement).total_deg
    assert abs(fixed - float64) < 1e-3


def test_bad_samples_are_handled_as_the_float_build_handles_them(fx):
    # 100.3 Hz: 2 s (the reference reset) is not a whole number of steps, where the float
    # build's sum of dt and the fixed build's whole microseconds could differ by a sample
    sim = _simulated(seconds=10.0, rate=100.3)
    g, a, m = _counts(fx, sim)
    a[:5] = 0                      # zero acc before the start: not initialised
    m[5:8] = 0                     # zero mag at the start: a 6-axis start (yaw 0)
    a[100:110] = 0                 # zero acc
    m[200:210] = 0                 # zero mag: the predicted north keeps the heading
    m[300:310] = 3 * a[300:310]    # mag parallel to acc
    a[400:410] *= 12               # acc norm beyond 8x its reference: refused
    m[500:510] //= 10              # mag norm under 1/8 of its reference: refused
    a[600:900] *= 10               # refused for over 2 s: the reference is taken again
    flags, q, ref, ang = _both(fx, g, a, m, sim.rate)
    np.testing.assert_array_equal(flags, ref.flags)
    _same_validity(q, ref)
    bits = np.bitwise_or.reduce(flags)
    for bit in (2, 4, 8, 16):  # acc invalid, mag invalid, initialised, not initialised
        assert bits & bit
    assert np.nanmax(ang) <= CLOSE_DEG


def test_gaps_as_the_float_build_integrates_them(fx):
    # a steady turn about z at 90 deg/s with two gaps: 0.5 s (integrated in one step) and
    # 1.5 s (2.4 rad: refused as a gyro sample, as the float build refuses it)
    rate, n = 100.0, 900
    t = np.arange(n) / rate
    t[300:] += 0.5
    t[600:] += 1.5
    angle = np.radians(90.0) * t
    quat = np.stack([np.cos(angle / 2), 0 * t, 0 * t, np.sin(angle / 2)], 1)
    sim = simulate.imu_from_trajectory(np.stack([quat[0], quat[1]]), rate)  # the field, g
    acc = np.tile(sim.acc[0], (n, 1))
    mag_e = simulate.earth_field()
    mag = rf.quaternion.rotate(rf.quaternion.conjugate(quat), mag_e)
    gyr = np.tile([0.0, 0.0, np.radians(90.0)], (n, 1))
    g, a, m = fx[0].quantise_recording(gyr, acc, mag)
    for gap_s in (math.inf, 1.0):
        flags, _, ref, ang = _both(fx, g, a, m, rate, timestamps=t, gap_s=gap_s)
        np.testing.assert_array_equal(flags, ref.flags)
        assert np.nanmax(ang) <= CLOSE_DEG
        if gap_s == math.inf:  # the paper preset: no gap test, the 2.4-rad step refused
            assert flags[600] == 1
            assert flags[300] == 0
    assert flags[600] & 64  # gap_s = 1: flagged and started again
    assert flags[600] & 8
    assert not flags[300] & 64


def test_six_axis_frames_weights_and_ranges(fx):
    sim = _simulated(seconds=10.0, seed=5)
    g, a, m = _counts(fx, sim)
    # without the stateful rotor the blend mixes q and -q where the DCM rotor's branch
    # changes, and a tie the two builds break differently moves the result more (measured
    # 2.6e-4 deg): the target only there
    cases: list[tuple[np.ndarray | None, str, dict[str, Any], float]] = [
        (None, "ENU", {}, CLOSE_DEG),
        (m, "NED", {"alpha": 0.98}, CLOSE_DEG),
        (m, "ENU", {"alpha": 0.98, "stateful": False}, TARGET_DEG),
        (m, "NWU", {"tau": 0.5}, CLOSE_DEG),
        (m, "ENU", {"gyr_range_dps": 150.0, "acc_range": 12.0}, CLOSE_DEG),
    ]
    for mag, frame, params, tol in cases:
        flags, _, ref, ang = _both(fx, g, a, mag, sim.rate, frame=frame, **params)
        np.testing.assert_array_equal(flags, ref.flags, err_msg=f"{frame} {params}")
        assert np.nanmax(ang) <= tol, (frame, params)
    assert np.bitwise_or.reduce(flags) & 128  # saturation was flagged


def test_configurations_other_than_the_paper_preset_are_refused(fx, tmp_path):
    src = tmp_path / "refuse.c"
    src.write_text("""
#include "rotorfusion_q.h"
int main(void)
{
    rf_params p;
    rfq_scales sc = {1e-3, 5e-3, 0.15};
    rfq_coef cf;
    int bad, good;
    rf_params_default(&p);
    bad = rfq_coefficients(&p, &sc, 100.0, RF_FRAME_ENU, 1, &cf);
    rf_params_paper(&p);
    good = rfq_coefficients(&p, &sc, 100.0, RF_FRAME_ENU, 1, &cf);
    return bad == -1 && good == 0 ? 0 : 1;
}
""")
    exe = tmp_path / "refuse"
    subprocess.run(["gcc", "-std=c99", f"-I{ROOT / 'csrc'}", f"-I{ROOT / 'csrc' / 'fixed'}", src,
                    ROOT / "csrc" / "fixed" / "rotorfusion_q.c", ROOT / "csrc" / "rotorfusion.c",
                    "-lm", "-o", exe], check=True, capture_output=True)
    assert subprocess.run([exe], check=False).returncode == 0


def test_the_cortex_m3_build_equals_the_host_build_to_the_bit(tmp_path):
    tool = _tool()
    why = tool.arm_missing()
    if why:
        pytest.skip(f"the MCU run needs the ARM toolchain and QEMU: {why}")
    m_ = tool.M
    rec = rf.io.load_broad(m_.BROAD)
    sl = slice(m_.START, m_.START + 120)
    g, a, m = tool.quantise_recording(rec.gyr[sl], rec.acc[sl], rec.mag[sl])
    tool.write_data(tmp_path / "data.h", g, a, m, rec.rate, m_.START)
    f = dict(src=[ROOT / "mcu" / "adapters" / "rfq.c", ROOT / "csrc" / "fixed" / "rotorfusion_q.c",
                  ROOT / "csrc" / "rotorfusion.c"],
             inc=[ROOT / "csrc", ROOT / "csrc" / "fixed"],
             defs=["-DHARNESS_FIXED", *tool.SCALE_DEFS], cxx=False)
    elf = m_.build_arm("rfq_test", f, tmp_path, tmp_path, tool.M3_FLAGS)
    chip, _ = m_.qemu_output(elf, tool.QEMU_M3)
    host = m_.build_host("rfq_test", f, tmp_path, tmp_path, ROOT / "mcu" / "harness.c")
    assert chip == m_._run([host]).stdout.splitlines()
    assert len(chip) == 120

"""Every unit suffix the CSV reader documents, spelled as loggers write them, read through the
public :func:`rotorfusion.io.read_csv`: the values must come out in rad/s, m/s² and s."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rotorfusion.io import read_csv

DEG = math.pi / 180.0
STANDARD_GRAVITY = 9.80665

#: (column name with ``{a}`` for the axis, factor to rad/s)
GYR_SPELLINGS = [
    ("Gyro {A} (deg/s)", DEG), ("gyro_{a}_deg_s", DEG), ("g{a}_dps", DEG), ("gyr{a}_dps", DEG),
    ("gyr_{a}_degs", DEG), ("gyroscope_{a}_degps", DEG), ("Gyro {A} [deg per s]", DEG),
    ("GYR_{A}_DPS", DEG),
    ("Gyro {A} (rad/s)", 1.0), ("gyro_{a}_rad_s", 1.0), ("g{a}_rads", 1.0),
    ("gyr_{a}_radps", 1.0), ("gyroscope_{a}_rad_per_s", 1.0), ("gyr_{a}", 1.0), ("g{a}", 1.0),
]
#: (column name, factor to m/s²)
ACC_SPELLINGS = [
    ("Acc {A} (m/s^2)", 1.0), ("acc_{a}_m_s2", 1.0), ("accel_{a}_ms2", 1.0), ("a{a}_mps2", 1.0),
    ("Accel {A} (m/s²)", 1.0), ("accelerometer_{a}_m_s_2", 1.0), ("acc_{a}", 1.0),
    ("Acc {A} (g)", STANDARD_GRAVITY), ("a{a}_g", STANDARD_GRAVITY),
    ("Accelerometer {A} [G]", STANDARD_GRAVITY),
]
#: (column name, factor to s)
TIME_SPELLINGS = [
    ("time", 1.0), ("Time (s)", 1.0), ("t_sec", 1.0), ("timestamp_seconds", 1.0),
    ("Time (ms)", 1e-3), ("t_ms", 1e-3), ("time_msec", 1e-3), ("timestamp_millis", 1e-3),
    ("time_us", 1e-6), ("Time (µs)", 1e-6), ("t_usec", 1e-6), ("timestamp_micros", 1e-6),
    ("time_ns", 1e-9), ("t_nsec", 1e-9), ("Timestamp (nanos)", 1e-9),
]

#: What the sensor measures, in SI: a still sensor (a tiny rate, gravity), sampled at 100 Hz, so
#: that the reader's checks of the units against the data (issue 14) agree with every suffix and
#: only the suffix decides the factor.
GYR_SI = np.array([0.002, -0.001, 0.0005])
ACC_SI = np.array([0.3, -0.2, 9.79])
ROWS = 200
T_SI = np.arange(ROWS) * 0.01


def write(path: Path, time: str, gyr: str, acc: str, *, tf: float = 1.0, gf: float = 1.0,
          af: float = 1.0) -> Path:
    """A file whose columns hold the SI values divided by the factors of their units."""
    names = [time] + [gyr.format(a=a, A=a.upper()) for a in "xyz"] + [
        acc.format(a=a, A=a.upper()) for a in "xyz"]
    lines = [",".join(names)]
    for i in range(ROWS):
        lines.append(",".join(repr(float(v)) for v in (T_SI[i] / tf, *(GYR_SI / gf),
                                                       *(ACC_SI / af))))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize(("name", "factor"), GYR_SPELLINGS, ids=[s for s, _ in GYR_SPELLINGS])
def test_gyr_suffix_sets_the_unit(tmp_path, name, factor):
    rec = read_csv(write(tmp_path / "imu.csv", "time", name, "acc_{a}", gf=factor))
    np.testing.assert_allclose(rec.gyr, np.tile(GYR_SI, (ROWS, 1)), rtol=1e-12)


@pytest.mark.parametrize(("name", "factor"), ACC_SPELLINGS, ids=[s for s, _ in ACC_SPELLINGS])
def test_acc_suffix_sets_the_unit(tmp_path, name, factor):
    rec = read_csv(write(tmp_path / "imu.csv", "time", "gyr_{a}", name, af=factor))
    np.testing.assert_allclose(rec.acc, np.tile(ACC_SI, (ROWS, 1)), rtol=1e-12)


@pytest.mark.parametrize(("name", "factor"), TIME_SPELLINGS, ids=[s for s, _ in TIME_SPELLINGS])
def test_time_suffix_sets_the_unit(tmp_path, name, factor):
    rec = read_csv(write(tmp_path / "imu.csv", name, "gyr_{a}", "acc_{a}", tf=factor))
    np.testing.assert_allclose(rec.timestamps, T_SI, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(("given", "factor"), [("rad/s", 1.0), ("deg/s", DEG)])
def test_explicit_gyr_unit_overrides_the_suffix(tmp_path, given, factor):
    for suffix in ("Gyro {A} (deg/s)", "gyr_{a}_rad_s"):
        rec = read_csv(write(tmp_path / "imu.csv", "time", suffix, "acc_{a}", gf=factor),
                       gyr_unit=given)
        np.testing.assert_allclose(rec.gyr[0], GYR_SI, rtol=1e-12)


@pytest.mark.parametrize(("given", "factor"), [("m/s2", 1.0), ("g", STANDARD_GRAVITY)])
def test_explicit_acc_unit_overrides_the_suffix(tmp_path, given, factor):
    for suffix in ("acc_{a}_g", "acc_{a}_m_s2"):
        rec = read_csv(write(tmp_path / "imu.csv", "time", "gyr_{a}", suffix, af=factor),
                       acc_unit=given)
        np.testing.assert_allclose(rec.acc[0], ACC_SI, rtol=1e-12)


@pytest.mark.parametrize(("given", "factor"), [("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9)])
def test_explicit_time_unit_overrides_the_suffix(tmp_path, given, factor):
    rec = read_csv(write(tmp_path / "imu.csv", "time_ms", "gyr_{a}", "acc_{a}", tf=factor),
                   time_unit=given)
    np.testing.assert_allclose(rec.timestamps, T_SI, rtol=1e-12, atol=1e-15)


def test_axes_whose_suffixes_disagree_fall_back_to_the_default(tmp_path):
    # gx in deg/s but gy in rad/s, ax in g but ay without: no unit for the sensor, so the
    # default (rad/s, m/s²) — values that are plausible as such, so the data do not object
    p = write(tmp_path / "imu.csv", "time", "g{a}_dps", "a{a}_g")
    text = p.read_text(encoding="utf-8").splitlines()
    text[0] = "time,gx_dps,gy_rad_s,gz_dps,ax_g,ay,az_g"
    p.write_text("\n".join(text) + "\n", encoding="utf-8")
    rec = read_csv(p)
    np.testing.assert_allclose(rec.gyr[0], GYR_SI, rtol=1e-12)
    np.testing.assert_allclose(rec.acc[0], ACC_SI, rtol=1e-12)

"""The fast paths of the filter give the results of the plain ones.

Per-sample kernel against the batch loop, sensor stacks against single sensors, float32 against
float64, compiled kernels against their pure-Python copies. No timing here: the speed itself is
measured by ``benchmarks/speed.py``.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import rotorfusion as rf
from rotorfusion import _jit
from rotorfusion import simulate as sim
from rotorfusion.filters import kernel as K
from rotorfusion.filters.complementary import _coefficients, _measurement_weight

PARAMS = {
    "default": rf.FilterParams(),
    "paper": rf.FilterParams.paper(tau=2.0),
    "single_blend": rf.FilterParams(tau_heading=None, acc_lp_tau=0.0),
}


def motion(seed, duration=6.0, rate=100.0):
    q = sim.random_motion(duration, rate, seed=seed, max_rate_dps=150.0)
    return sim.imu_from_trajectory(q, rate, noise=sim.SensorNoise.mpu9250(rate), seed=seed)


def err_deg(a, b):
    return np.degrees(rf.quaternion.angle_between(a, b))


# --- RotorFilter.update: the per-sample kernel -----------------------------------------------


@pytest.mark.parametrize("name", sorted(PARAMS))
@pytest.mark.parametrize("with_mag", [True, False])
def test_update_loop_equals_fuse_to_the_bit(name, with_mag):
    rec = motion(1, duration=4.0)  # 400 samples: more than one block of output rows
    mag = rec.mag if with_mag else None
    batch = rf.fuse(rec.gyr, rec.acc, mag, rate=rec.rate, params=PARAMS[name], frame="NED")
    f = rf.RotorFilter(PARAMS[name], rate=rec.rate, frame="NED")
    loop = [f.update(g, a, None if mag is None else m)
            for g, a, m in zip(rec.gyr, rec.acc, rec.mag, strict=True)]
    assert np.array_equal(np.array(loop), batch.quat)
    assert f.flags == batch.flags[-1]


def test_update_results_are_never_overwritten():
    rec = motion(2, duration=6.0)
    f = rf.RotorFilter(rate=rec.rate)
    kept = [f.update(g, a, m) for g, a, m in zip(rec.gyr, rec.acc, rec.mag, strict=True)]
    copies = [q.copy() for q in kept]  # taken after all updates, past K.BLOCK rows
    assert len(kept) > 2 * K.BLOCK
    assert all(np.array_equal(q, c) for q, c in zip(kept, copies, strict=True))
    assert len({q.__array_interface__["data"][0] for q in kept}) == len(kept)


def test_update_converts_lists_float32_and_strided_views():
    rec = motion(3, duration=1.0)
    acc32 = rec.acc.astype(np.float32)  # float32 inputs, and the same values in float64
    ref = rf.RotorFilter(rate=rec.rate)
    expected = [ref.update(g, a, m) for g, a, m in zip(rec.gyr, acc32.astype(np.float64),
                                                       rec.mag, strict=True)]
    f = rf.RotorFilter(rate=rec.rate)
    wide = np.zeros((len(rec.gyr), 6))
    wide[:, ::2] = rec.mag  # a strided view per row
    got = [f.update(g.tolist(), a, wide[i, ::2])
           for i, (g, a) in enumerate(zip(rec.gyr, acc32, strict=True))]
    assert np.array_equal(np.array(got), np.array(expected))


@pytest.mark.parametrize(("args", "name"), [
    ((np.zeros(4), [0.0, 0.0, 9.81], [20.0, 0.0, -40.0]), "gyr"),
    ((np.zeros(3), np.zeros(2), [20.0, 0.0, -40.0]), "acc"),
    ((np.zeros(3), [0.0, 0.0, 9.81], np.zeros(5)), "mag"),
    (([0.0, 0.0], [0.0, 0.0, 9.81], None), "gyr"),
])
def test_update_bad_shapes_raise_naming_argument_and_leave_state(args, name):
    f = rf.RotorFilter(rate=100.0)
    f.update([0.0, 0.0, 0.1], [0.0, 0.0, 9.81], [20.0, 0.0, -40.0])
    before = f.state
    with pytest.raises(ValueError, match=name):
        f.update(*args)
    assert f.state == before


# --- sensor stacks --------------------------------------------------------------------------


def stack(n_sensors=3, duration=5.0):
    recs = [motion(10 + s, duration=duration) for s in range(n_sensors)]
    return recs, [np.stack([getattr(r, k) for r in recs]) for k in ("gyr", "acc", "mag")]


@pytest.mark.parametrize("name", ["default", "paper"])
def test_fuse_sensor_stack_equals_each_sensor_alone(name):
    recs, (g, a, m) = stack()
    res = rf.fuse(g, a, m, rate=recs[0].rate, params=PARAMS[name])
    assert res.quat.shape == (3, len(recs[0].gyr), 4)
    assert res.flags.shape == (3, len(recs[0].gyr))
    assert res.bias.shape == (3, len(recs[0].gyr), 3)
    assert res.gate.shape == (3, len(recs[0].gyr), 2)
    assert len(res) == 3
    for s, rec in enumerate(recs):
        one = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=PARAMS[name])
        for field in ("quat", "flags", "bias", "gate"):
            assert np.array_equal(getattr(res, field)[s], getattr(one, field)), field
        assert err_deg(res.quat[s], rec.quat)[100:].max() < 5.0  # and it follows the truth


def test_fuse_sensor_stack_per_sensor_timestamps():
    _, (g, a, m) = stack(duration=3.0)
    rng = np.random.default_rng(5)
    n = g.shape[1]
    t = np.cumsum(rng.uniform(0.008, 0.012, size=(3, n)), axis=1)  # three time bases
    res = rf.fuse(g, a, m, timestamps=t)
    shared = rf.fuse(g, a, m, timestamps=t[1])
    for s in range(3):
        alone = rf.fuse(g[s], a[s], m[s], timestamps=t[s]).quat
        assert np.array_equal(res.quat[s], alone)
        assert np.array_equal(shared.quat[s], rf.fuse(g[s], a[s], m[s], timestamps=t[1]).quat)
    assert not np.array_equal(res.quat[0], shared.quat[0])


def test_fuse_sensor_stack_six_axis_q0_per_sensor_and_offline():
    recs, (g, a, _) = stack(n_sensors=2, duration=3.0)
    q0 = np.stack([r.quat[0] for r in recs])
    res = rf.fuse(g, a, rate=recs[0].rate, q0=q0)
    off = rf.fuse(g, a, rate=recs[0].rate, offline=True)
    for s, rec in enumerate(recs):
        assert np.array_equal(res.quat[s], rf.fuse(rec.gyr, rec.acc, rate=rec.rate,
                                                   q0=q0[s]).quat)
        assert np.array_equal(off.quat[s], rf.fuse(rec.gyr, rec.acc, rate=rec.rate,
                                                   offline=True).quat)


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"acc": np.zeros((2, 9, 3))}, "acc"),
    ({"mag": np.zeros((3, 10, 2))}, "mag"),
    ({"gyr": np.zeros((3, 10, 4))}, "gyr"),
    ({"timestamps": np.arange(9.0), "rate": None}, "timestamps"),
    ({"timestamps": np.tile(np.arange(10.0), (2, 1)), "rate": None}, "timestamps"),
    ({"q0": np.tile([1.0, 0, 0, 0], (2, 1))}, "q0"),
])
def test_fuse_sensor_stack_bad_shapes_raise_naming_argument(kwargs, name):
    args = {"gyr": np.zeros((3, 10, 3)), "acc": np.tile([0.0, 0.0, 9.81], (3, 10, 1)),
            "mag": np.tile([20.0, 0.0, -40.0], (3, 10, 1)), "rate": 100.0}
    args.update(kwargs)
    if args["rate"] is None:
        del args["rate"]
    with pytest.raises(ValueError, match=name):
        rf.fuse(args.pop("gyr"), args.pop("acc"), args.pop("mag"), **args)


# --- float32 --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["default", "paper"])
def test_float32_within_tolerance_of_float64_on_simulated_motion(name):
    rec = motion(7, duration=30.0)
    r64 = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=PARAMS[name])
    r32 = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=PARAMS[name],
                  dtype=np.float32)
    assert r32.quat.dtype == r32.bias.dtype == r32.gate.dtype == np.float32
    diff = err_deg(r32.quat.astype(np.float64), r64.quat)
    assert diff.max() < 0.05  # the tolerance stated by fuse's docstring
    assert diff.max() > 0.0  # it really ran in another precision
    # the same accuracy against the truth
    e64, e32 = err_deg(r64.quat, rec.quat)[100:], err_deg(r32.quat.astype(float), rec.quat)[100:]
    assert abs(np.sqrt(np.mean(e32**2)) - np.sqrt(np.mean(e64**2))) < 0.01


def test_float32_step_has_no_double_arithmetic():
    run32 = _jit._compile_tree(K.run, _jit._constant_overrides({}, np.float32), {},
                               dtype=np.float32)  # an uncached build, so its IR can be read
    n = 5
    f32 = np.float32
    cf = _coefficients(rf.FilterParams(), rf.Frame.ENU, True).astype(f32)
    k = _measurement_weight(rf.FilterParams(), np.array([0.01])).astype(f32)
    acc = np.tile(np.array([0.0, 0.0, 9.81], f32), (n, 1))
    mag = np.tile(np.array([20.0, 0.0, -40.0], f32), (n, 1))
    run32(np.zeros((n, 3), f32), acc, mag, np.full(1, 0.01, f32), k, cf,
          np.zeros(K.NSTATE, f32), np.empty((n, 4), f32), np.empty(n, np.uint8),
          np.empty((n, 3), f32), np.empty((n, 2), f32))
    ir = "\n".join(run32.inspect_llvm().values())
    assert re.search(r"\bf(add|sub|mul|div)\b[^=\n]*\bfloat\b", ir)
    assert not re.search(r"\bf(add|sub|mul|div|cmp [a-z]+)\b[^=\n]*\bdouble\b", ir)
    assert "fpext" not in ir


def test_fuse_dtype_rejects_other_types():
    with pytest.raises(ValueError, match="dtype"):
        rf.fuse(np.zeros((3, 3)), np.ones((3, 3)), rate=100.0, dtype=np.int32)
    with pytest.raises(TypeError, match="dtype"):
        rf.fuse(np.zeros((3, 3)), np.ones((3, 3)), rate=100.0, dtype="not a dtype")


# --- compiled kernels against their pure-Python copies ----------------------------------------


def test_update_kernel_equals_its_pure_python_copy():
    rec = motion(4, duration=0.5)
    bufs = []
    for kernel in (K.update_sample, _jit.rebuild(K.update_sample)):
        f = rf.RotorFilter(rate=rec.rate)
        f.update(rec.gyr[0], rec.acc[0], rec.mag[0])
        buf = f._buf.copy()
        for g, a, m in zip(rec.gyr[1:], rec.acc[1:], rec.mag[1:], strict=True):
            assert kernel(buf, g, a, m) >= 0
        bufs.append(buf)
    np.testing.assert_allclose(bufs[0], bufs[1], rtol=0.0, atol=1e-12)  # inf entries too


def test_run_many_equals_its_pure_python_copy():
    _, (g, a, m) = stack(n_sensors=2, duration=0.3)
    params = rf.FilterParams()
    cf = _coefficients(params, rf.Frame.ENU, True)
    k = _measurement_weight(params, np.array([[0.01]]))
    outs = []
    for kernel in (K.run_many, _jit.rebuild(K.run_many)):
        st = np.zeros((2, K.NSTATE))
        q = np.empty((*g.shape[:2], 4))
        kernel(g, a, m, np.array([[0.01]]), k, cf, st, q, np.empty(g.shape[:2], np.uint8),
               np.empty(g.shape), np.empty((*g.shape[:2], 2)))
        outs.append(q)
    assert np.abs(outs[0] - outs[1]).max() < 1e-12

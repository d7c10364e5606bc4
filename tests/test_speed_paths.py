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
from rotorfusion.filters import engine as EN
from rotorfusion.filters import kernel as K
from rotorfusion.filters import stream as ST
from rotorfusion.filters.coefficients import coefficients as _coefficients
from rotorfusion.filters.coefficients import measurement_weight as _measurement_weight

PARAMS = {
    "default": rf.FilterParams(),
    "paper": rf.FilterParams.paper(tau=2.0),
    "single_blend": rf.FilterParams(tau_heading=None, acc_lp_tau=0.0),
}

#: the tests that compare with numba's builds (the jit extra)
needs_numba = pytest.mark.skipif(not _jit.numba_installed(),
                                 reason="compares with numba's builds; numba (the jit extra) is missing")


def motion(seed, duration=6.0, rate=100.0):
    q = sim.random_motion(duration, rate, seed=seed, max_rate_dps=150.0)
    return sim.imu_from_trajectory(q, rate, noise=sim.SensorNoise.mpu9250(rate), seed=seed)


def same(x, y):
    """Equal to rounding: the stack's loop (prange) is another compiled copy of the step, and
    LLVM may fuse a multiply-add differently there (differences of a few 1e-16)."""
    x, y = np.asarray(x), np.asarray(y)
    if x.dtype.kind != "f":
        return np.array_equal(x, y)
    return (x.shape == y.shape and np.array_equal(np.isnan(x), np.isnan(y))
            and bool(np.all(np.abs(np.nan_to_num(x - y)) < 1e-12)))


def err_deg(a, b):
    return np.degrees(rf.quaternion.angle_between(a, b))


# --- RotorFilter.update: the per-sample kernel -----------------------------------------------


@pytest.mark.parametrize("name", sorted(PARAMS))
@pytest.mark.parametrize("with_mag", [True, False])
def test_update_loop_equals_fuse(name, with_mag):
    rec = motion(1, duration=4.0)  # 400 samples: more than one block of output rows
    mag = rec.mag if with_mag else None
    batch = rf.fuse(rec.gyr, rec.acc, mag, rate=rec.rate, params=PARAMS[name], frame="NED")
    f = rf.RotorFilter(PARAMS[name], rate=rec.rate, frame="NED")
    loop = [f.update(g, a, None if mag is None else m)
            for g, a, m in zip(rec.gyr, rec.acc, rec.mag, strict=True)]
    # two compiled copies of one step (LLVM may fuse a multiply-add differently): to rounding
    assert np.abs(np.array(loop) - batch.quat).max() < 1e-12
    assert f.flags == batch.flags[-1]


def _python_path(f):
    """The same filter forced onto the numba path (the one taken without the C extension)."""
    f._fast = f._update_python
    f._c_step = None
    return f


def test_update_takes_the_c_fast_path():

    assert ST._fastupdate is not None, "the C extension rotorfusion._fastupdate was not built"
    assert isinstance(rf.RotorFilter(rate=100.0)._fast, ST._fastupdate.Updater)


@needs_numba
@pytest.mark.parametrize("name", sorted(PARAMS))
def test_c_fast_path_equals_the_numba_path(name):
    """Every kind of call, fast or not, through the C path (the C engine's step) and through
    numba's dispatcher: the same flags, the numbers to rounding (numba fuses multiply-adds;
    the float32 cast of the fast inverse square root amplifies that a little)."""
    rec = motion(9, duration=7.0)  # 700 samples: the C path takes new blocks of rows itself
    g, a, m = rec.gyr.copy(), rec.acc.copy(), rec.mag.copy()
    g[30], a[31], m[32] = np.nan, 0.0, np.nan
    wide = np.zeros((len(g), 6))
    wide[:, ::2] = m
    filters = [rf.RotorFilter(PARAMS[name], rate=rec.rate),
               _python_path(rf.RotorFilter(PARAMS[name], rate=rec.rate))]
    outs = []
    for f in filters:
        rows, flags = [], []
        for i in range(len(g)):
            kind = i % 7
            if kind == 1:
                q = f.update(g[i].tolist(), a[i], m[i])  # a list: converted
            elif kind == 2:
                q = f.update(g[i], a[i])  # 6-axis
            elif kind == 3:
                q = f.update(g[i], a[i], wide[i, ::2])  # a strided view
            elif kind == 4:
                q = f.update(g[i], a[i], m[i], dt=0.013)  # another time step
            elif kind == 5:
                q = f.update(g[i], a[i].astype(np.float32), m[i])
            else:
                q = f.update(g[i], a[i], m[i])
            rows.append(q)
            flags.append(f.flags)
        outs.append((np.array(rows), flags, rows))
    (q0, f0, rows0), (q1, f1, _) = outs
    assert "_kernel" not in vars(filters[0])  # the C path never needed numba's per-sample kernel
    tol = 1e-12 if PARAMS[name].inv_sqrt == "exact" else 1e-5
    assert np.array_equal(np.isnan(q0), np.isnan(q1))
    assert np.nanmax(np.abs(q0 - q1)) < tol
    assert f0 == f1
    assert len({q.__array_interface__["data"][0] for q in rows0}) == len(rows0)


def test_c_fast_path_errors_name_the_argument():
    f = rf.RotorFilter(rate=100.0)
    f.update(np.zeros(3), np.array([0.0, 0.0, 9.81]), np.array([20.0, 0.0, -40.0]))
    before = f.state
    with pytest.raises(ValueError, match="gyr must be one sample of shape"):
        f.update(np.zeros(4), np.array([0.0, 0.0, 9.81]), np.array([20.0, 0.0, -40.0]))
    with pytest.raises(ValueError, match="mag must be one sample of shape"):
        f.update(np.zeros(3), np.array([0.0, 0.0, 9.81]), np.zeros((2, 3)))
    assert f.state == before  # nothing half-done
    assert f.update(np.zeros(3), np.array([0.0, 0.0, 9.81]),
                    np.array([20.0, 0.0, -40.0])).shape == (4,)


def test_filters_with_the_c_fast_path_are_garbage_collected():
    import gc
    import weakref

    f = rf.RotorFilter(rate=100.0)
    f.update(np.zeros(3), np.array([0.0, 0.0, 9.81]), np.array([20.0, 0.0, -40.0]))
    ref = weakref.ref(f)
    del f
    gc.collect()
    assert ref() is None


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
            assert same(getattr(res, field)[s], getattr(one, field)), field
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
        assert same(res.quat[s], alone)
        assert same(shared.quat[s], rf.fuse(g[s], a[s], m[s], timestamps=t[1]).quat)
    assert not np.array_equal(res.quat[0], shared.quat[0])


def test_fuse_sensor_stack_six_axis_q0_per_sensor_and_offline():
    recs, (g, a, _) = stack(n_sensors=2, duration=3.0)
    q0 = np.stack([r.quat[0] for r in recs])
    res = rf.fuse(g, a, rate=recs[0].rate, q0=q0)
    off = rf.fuse(g, a, rate=recs[0].rate, offline=True)
    for s, rec in enumerate(recs):
        assert same(res.quat[s], rf.fuse(rec.gyr, rec.acc, rate=rec.rate, q0=q0[s]).quat)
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


@needs_numba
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


@needs_numba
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


@needs_numba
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


# --- builds specialised for one configuration (kernel.SPEC) -----------------------------------

SPEC_CASES = {
    "default": rf.FilterParams(),
    "paper": rf.FilterParams.paper(tau=2.0),
    "paper_moroz_third_stateless": rf.FilterParams.paper(inv_sqrt="moroz", gyro_rotor="third",
                                                         stateful=False),
    "exact_rotor_motion_bias": rf.FilterParams(gyro_rotor="exact", bias_tau_motion=50.0,
                                               acc_lp_tau=0.0, rest_bias=False),
    "single_blend_quake": rf.FilterParams(tau_heading=None, inv_sqrt="quake"),
}


def _bad_samples(rec):
    g, a, m = rec.gyr.copy(), rec.acc.copy(), rec.mag.copy()
    a[:3] = np.nan
    g[20] = np.nan
    a[41] *= 30.0
    m[60] = np.nan
    m[62] = a[62]
    return g, a, m


@needs_numba
@pytest.mark.parametrize("name", sorted(SPEC_CASES))
@pytest.mark.parametrize("frame", ["ENU", "NED", "NWU"])
def test_specialised_batch_loop_equals_the_generic_one(name, frame):
    """The build for one configuration (switches as constants) computes what the generic build
    computes from the coefficients: the same flags, the same numbers to rounding."""
    params = SPEC_CASES[name]
    g, a, m = _bad_samples(motion(7, duration=3.0))
    n = len(g)
    cf = _coefficients(params, rf.Frame.parse(frame), True)
    k = _measurement_weight(params, np.array([0.01]))
    spec = K.spec_of(cf)
    outs = []
    for kernel in (K.run, _jit.specialize(K.run, np.float64, {"SPEC": spec})):
        q, flags, bias = np.empty((n, 4)), np.empty(n, np.uint8), np.empty((n, 3))
        kernel(g, a, m, np.array([0.01]), k, cf, np.zeros(K.NSTATE), q, flags, bias,
               np.empty((n, 2)))
        outs.append((q, flags, bias))
    (q0, f0, b0), (q1, f1, b1) = outs
    assert np.array_equal(f0, f1)
    assert np.array_equal(np.isnan(q0), np.isnan(q1))
    assert np.nanmax(np.abs(q0 - q1)) < 1e-12
    assert np.abs(b0 - b1).max() < 1e-12
    # without the C engine, fuse runs that build for a preset's switches, the generic one for
    # any other; with it, the C step (the same to rounding, tests/test_engine.py)
    res = rf.fuse(g, a, m, rate=100.0, params=params, frame=frame)
    used = q1 if spec in EN._preset_specs() else q0
    assert (spec in EN._preset_specs()) == (name in ("default", "paper"))
    assert np.array_equal(res.flags, f1)
    tol = 0.0 if EN.engine is None else 1e-12 if params.inv_sqrt == "exact" else 1e-5
    assert np.nanmax(np.abs(res.quat - used)) <= tol


def test_spec_of_reads_every_switch_from_the_coefficients():
    enu = _coefficients(rf.FilterParams.paper(inv_sqrt="moroz", gyro_rotor="third"),
                        rf.Frame.ENU, True)
    spec = K.spec_of(enu)
    assert spec & K.SPEC_ISQRT == 2
    assert (spec >> K.SPEC_ROTOR_SHIFT) & 3 == K.ROTOR_THIRD
    assert spec & K.SPEC_STATEFUL
    assert not spec & (K.SPEC_SPLIT | K.SPEC_REST | K.SPEC_BIAS_KI)
    full = K.spec_of(_coefficients(rf.FilterParams(bias_tau_motion=30.0), rf.Frame.NED, False))
    for bit in (K.SPEC_SPLIT, K.SPEC_REST, K.SPEC_BIAS_KI, K.SPEC_ACC_LP):
        assert full & bit
    assert K.spec_of(_coefficients(rf.FilterParams(), rf.Frame.NWU, False)) == K.spec_of(
        _coefficients(rf.FilterParams(tau=7.0), rf.Frame.ENU, True))  # only the switches count


@pytest.mark.parametrize(("frame", "code"), [("NWU", K.FRAME_W), ("ENU", K.FRAME_WZ),
                                             ("NED", K.FRAME_X)])
def test_frame_code_and_the_short_output_product(frame, code):
    """The output product that keeps only the rotor's non-zero terms is the full product."""
    cf = _coefficients(rf.FilterParams(), rf.Frame.parse(frame), True)
    assert cf[K.C_FRAME] == code
    rng = np.random.default_rng(5)
    st = np.zeros(K.NSTATE)
    out = np.empty((2, 4))
    for _ in range(20):
        st[:4] = rf.quaternion.normalize(rng.normal(size=4))
        K.write_output(st, cf, 0, out, 0)
        generic = cf.copy()
        generic[K.C_FRAME] = K.FRAME_ANY
        K.write_output(st, generic, 0, out, 1)
        assert np.abs(out[0] - out[1]).max() < 1e-15
        assert np.abs(out[0] - rf.quaternion.multiply(cf[K.C_FW:K.C_FZ + 1], st[:4])).max() < 1e-15
    odd = np.array([0.5, 0.5, 0.5, 0.5])
    assert K.frame_code(odd) == K.FRAME_ANY


def test_coefficients_are_a_fresh_copy_each_time():
    a = _coefficients(rf.FilterParams(), rf.Frame.ENU, True)
    a[:] = -1.0
    b = _coefficients(rf.FilterParams(), rf.Frame.ENU, True)
    assert b[K.C_HAS_MAG] == 1.0
    assert b[K.C_ISQRT] == 0.0


def test_c_updater_refuses_a_buffer_it_could_overrun():
    f = rf.RotorFilter(rate=100.0)
    short = np.zeros(f._buf.shape[0] - 1)
    with pytest.raises(ValueError, match="size"):
        f._c.bind(short, f._rows)
    with pytest.raises(TypeError, match="float64"):
        f._c.bind(f._buf.astype(np.float32), f._rows)
    with pytest.raises(TypeError, match="list"):
        f._c.bind(f._buf, tuple(f._rows))
    with pytest.raises(TypeError, match="3 arguments"):
        f._c.step(np.zeros(3), np.zeros(3))
    with pytest.raises(TypeError, match="float64 vectors"):
        f._c.step(np.zeros(3), np.zeros(4), None)

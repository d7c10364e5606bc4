"""The C engine (the generated step, rotorfusion._engine) against the Python oracle (the
pure-Python twin of the kernel, to the bit) and against the numba kernels."""

from __future__ import annotations

import platform
import re
import shutil
import subprocess

import numpy as np
import pytest

import rotorfusion as rf
from rotorfusion import _jit
from rotorfusion import simulate as sim
from rotorfusion.conventions import Frame
from rotorfusion.filters import coefficients as CO
from rotorfusion.filters import kernel as K
from rotorfusion.filters.engine import engine

pytestmark = pytest.mark.skipif(engine is None, reason="the C engine was not built")

TWIN_RUN = _jit.rebuild(K.run)
TWIN_STEP = _jit.rebuild(K.step)

#: the tests that compare with numba's builds (the jit extra)
needs_numba = pytest.mark.skipif(not _jit.numba_installed(),
                                 reason="compares with numba's builds; numba (the jit extra) is missing")

PARAMS = {
    "default": rf.FilterParams(),
    "paper": rf.FilterParams.paper(),
    "offline": rf.FilterParams.offline_default(),
    "exact_moroz_stateless": rf.FilterParams(alpha=0.97, gyro_rotor="exact", inv_sqrt="moroz",
                                             stateful=False),
    "single_blend_ki": rf.FilterParams(tau_heading=None, bias_tau_motion=20.0, acc_lp_tau=0.0,
                                       hard_iron_tau=None, gyr_range_dps=300.0, acc_range=40.0,
                                       gap_s=0.05),
    "split_no_lp_gates": rf.FilterParams(acc_lp_tau=0.0, bias_tau_motion=15.0, rest_min_s=0.2,
                                         hard_iron_tau=5.0),
}


def _bad_samples(n: int, seed: int) -> tuple[np.ndarray, ...]:
    """Random motion with every kind of bad sample: NaN/inf per component, zero vectors, gyro
    over 2 rad per step, saturation, implausible norms, gaps, rest stretches."""
    rng = np.random.default_rng(seed)
    g = rng.normal(0.0, 0.8, (n, 3))
    a = np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 1.5, (n, 3))
    m = np.array([20.0, 0.0, -40.0]) + rng.normal(0.0, 4.0, (n, 3))
    g[n // 3:n // 3 + n // 6] = rng.normal(0.0, 0.002, (n // 6, 3))  # at rest
    a[n // 3:n // 3 + n // 6] = np.array([0.1, -0.2, 9.8])
    m[n // 3:n // 3 + n // 6] = np.array([18.0, 3.0, -41.0])
    dt = np.full(n, 0.01)
    kinds = rng.integers(0, 14, n)
    for i in np.flatnonzero(rng.random(n) < 0.25):
        kind, c = kinds[i], rng.integers(0, 3)
        if kind == 0:
            g[i, c] = np.nan
        elif kind == 1:
            a[i, c] = np.nan
        elif kind == 2:
            m[i, c] = np.inf
        elif kind == 3:
            a[i] = 0.0
        elif kind == 4:
            m[i] = 0.0
        elif kind == 5:
            g[i] = 500.0  # over 2 rad in one step
        elif kind == 6:
            g[i, c] = 7.0  # beyond a 300 °/s range
        elif kind == 7:
            a[i, c] = 45.0  # beyond a 40 m/s² range
        elif kind == 8:
            a[i] *= 20.0  # implausible acc norm
        elif kind == 9:
            m[i] *= 0.05  # implausible mag norm
        elif kind == 10:
            dt[i] = 2.0  # a gap
        elif kind == 11:
            m[i] = a[i] * 3.0  # mag parallel to acc
        elif kind == 12:
            a[i, c] = -np.inf
        else:
            m[i] *= 1.5  # a disturbed field
    return g, a, m, dt


def _run(fn, g, a, m, dt, params, frame, dtype=np.float64):  # type: ignore[no-untyped-def]
    n = g.shape[0]
    k = CO.measurement_weight(params, dt).astype(dtype)
    cf = CO.coefficients(params, frame, m is not None).astype(dtype)
    st = CO.initial_state(None, frame).astype(dtype)
    outs = (np.empty((n, 4), dtype), np.empty(n, np.uint8), np.empty((n, 3), dtype),
            np.empty((n, 2), dtype))
    mm = np.zeros((1, 3), dtype) if m is None else m.astype(dtype)
    fn(g.astype(dtype), a.astype(dtype), mm, dt.astype(dtype), k, cf, st, *outs)
    return (*outs, st)


def _generic(*args):  # type: ignore[no-untyped-def]
    """The generic C build (switches read from cf), whatever the switches."""
    engine.run(*args, True)


@pytest.mark.parametrize("name", list(PARAMS))
@pytest.mark.parametrize("frame", list(Frame))
@pytest.mark.parametrize("six_axis", [False, True])
def test_c_engine_equals_the_python_oracle_on_bad_samples(name, frame, six_axis):
    """To the bit: the C step is the twin's arithmetic in the same order, with no fused
    multiply-add; every flag and every state entry too."""
    g, a, m, dt = _bad_samples(600, seed=len(name) + 7 * six_axis)
    m = None if six_axis else m
    c = _run(_generic, g, a, m, dt, PARAMS[name], frame)
    py = _run(TWIN_RUN, g, a, m, dt, PARAMS[name], frame)
    for x, y in zip(c, py, strict=True):
        np.testing.assert_array_equal(x, y)
    flags = np.bitwise_or.reduce(c[1])
    assert flags & K.FLAG_GYR_INVALID
    assert flags & K.FLAG_ACC_INVALID


@needs_numba
@pytest.mark.parametrize("name", list(PARAMS))
@pytest.mark.parametrize("frame", list(Frame))
def test_c_engine_equals_numba_on_bad_samples(name, frame):
    """Within 1e-12 of the numba kernels with identical flags (numba fuses multiply-adds);
    with a fast inverse square root (float32 bit tricks) the rounding differences are
    amplified a little by the float32 cast of its argument."""
    g, a, m, dt = _bad_samples(600, seed=3)
    c = _run(engine.run, g, a, m, dt, PARAMS[name], frame)
    nb = _run(K.run, g, a, m, dt, PARAMS[name], frame)
    np.testing.assert_array_equal(c[1], nb[1])
    tol = 1e-12 if PARAMS[name].inv_sqrt == "exact" else 1e-5
    np.testing.assert_allclose(c[0], nb[0], atol=tol, rtol=0)
    np.testing.assert_allclose(c[4], nb[4], atol=tol, rtol=tol)


def test_c_engine_flags_cover_every_bad_sample_branch():
    g, a, m, dt = _bad_samples(3000, seed=11)
    flags = np.bitwise_or.reduce(_run(engine.run, g, a, m, dt, PARAMS["single_blend_ki"],
                                      Frame.ENU)[1])
    for f in (K.FLAG_GYR_INVALID, K.FLAG_ACC_INVALID, K.FLAG_MAG_INVALID, K.FLAG_INITIALIZED,
              K.FLAG_REST, K.FLAG_GAP, K.FLAG_SATURATED):
        assert flags & f, f


@pytest.mark.parametrize("name", ["default", "paper"])
def test_c_step_equals_the_oracle_step_sample_by_sample(name):
    g, a, m, dt = _bad_samples(300, seed=5)
    params = PARAMS[name]
    cf = CO.coefficients(params, Frame.NED, True)
    k = CO.measurement_weight(params, dt)
    st_c, st_py = CO.initial_state(None, Frame.NED), CO.initial_state(None, Frame.NED)
    for i in range(g.shape[0]):
        fc = engine.step(st_c, cf, g[i], a[i], m[i], dt[i], k[i, 0], k[i, 1])
        fp = TWIN_STEP(st_py, cf, *g[i], *a[i], *m[i], dt[i], k[i, 0], k[i, 1])
        assert fc == fp
        np.testing.assert_array_equal(st_c, st_py)


@pytest.mark.parametrize(("params", "tol"), [(rf.FilterParams(), 0.01),
                                             (rf.FilterParams.paper(), 0.1)])
def test_c_engine_float32_close_to_float64(params, tol):
    """The defaults within 0.01°; the paper preset's fast inverse square root (a float32 bit
    trick in both builds) wanders further, as in the numba float32 build (~0.085° here)."""
    s = sim.imu_from_trajectory(sim.hand_experiment(100.0), 100.0)
    dt = np.array([0.01])
    q64 = _run(engine.run, s.gyr, s.acc, s.mag, dt, params, Frame.ENU)[0]
    q32 = _run(engine.run, s.gyr, s.acc, s.mag, dt, params, Frame.ENU, np.float32)[0]
    err = np.degrees(rf.quaternion.angle_between(q32.astype(np.float64), q64))
    assert np.nanmax(err) < tol


# double-precision arithmetic and conversions (x86-64 mnemonics, SSE and AVX forms)
_DOUBLE_OP = re.compile(r"\bv?(?:(?:add|sub|mul|div|sqrt|min|max|u?comi|cmp\w*)sd|f\w*sd|"
                        r"cvt\w*sd\w*)\b")


def test_c_float32_loops_have_no_double_arithmetic():
    """The float32 builds are float32 throughout: the disassembly of every float32 loop and
    step (each target clone) has no double-precision instruction (no promotion through a
    double literal, sqrt for sqrtf, a conversion in the loop)."""
    objdump = shutil.which("objdump")
    if objdump is None or platform.machine() != "x86_64":
        pytest.skip("needs objdump on x86-64")
    from rotorfusion import _engine

    text = subprocess.run([objdump, "-d", "--no-show-raw-insn", _engine.__file__],
                          capture_output=True, text=True, check=True).stdout
    funcs = dict(re.findall(r"^[0-9a-f]+ <((?:rf_run32|rf_step_raw32)[^>@]*)>:\n(.*?)\n\n", text,
                            re.M | re.S))
    assert any(f.startswith("rf_run32_default") for f in funcs), sorted(funcs)
    assert "rf_run32" in funcs
    assert "rf_step_raw32" in funcs
    funcs = {k: v for k, v in funcs.items() if not k.endswith(".resolver")}  # target_clones
    for name, body in funcs.items():
        assert re.search(r"\bv?(?:add|mul)ss\b", body), name
        found = sorted({m.group(0) for m in _DOUBLE_OP.finditer(body)})
        assert not found, (name, found)


def test_c_engine_checks_its_arguments():
    g = np.zeros((5, 3))
    args = [g, g, g, np.array([0.01]), np.zeros((1, 2)), np.zeros(K.NCOEF), np.zeros(K.NSTATE),
            np.empty((5, 4)), np.empty(5, np.uint8), np.empty((5, 3)), np.empty((5, 2))]
    engine.run(*args)
    bad = list(args)
    bad[1] = np.zeros((4, 3))
    with pytest.raises(ValueError, match="acc"):
        engine.run(*bad)
    bad = list(args)
    bad[7] = np.empty((5, 4), np.float32)
    with pytest.raises(TypeError, match="out_q"):
        engine.run(*bad)
    bad = list(args)
    bad[0] = np.zeros((5, 6))[:, ::2]
    with pytest.raises(TypeError, match="gyr"):
        engine.run(*bad)
    with pytest.raises(TypeError):
        engine.run(*args[:5])


@pytest.mark.parametrize("name", ["default", "paper", "offline"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("six_axis", [False, True])
def test_specialised_builds_equal_the_generic_build(name, dtype, six_axis):
    """The builds for the presets' switches (RF_SPEC: compile-time switches, the dead code
    dropped; fused multiply-adds and x86-64-v4/v3 clones, _engine_spec.h) give
    what the generic build gives: the same flags, every output and state within 1e-12
    (float32: 1e-5, a few units of its last place)."""
    params = PARAMS[name]
    cf = CO.coefficients(params, Frame.NED, True)
    spec, built = engine.spec(cf)
    assert spec == K.spec_of(cf)
    assert built
    assert spec in engine.SPECS
    assert engine.update_raw_address(spec) != engine.update_raw_address()
    g, a, m, dt = _bad_samples(800, seed=13)
    m = None if six_axis else m
    spec_out = _run(engine.run, g, a, m, dt, params, Frame.NED, dtype)
    gen_out = _run(_generic, g, a, m, dt, params, Frame.NED, dtype)
    np.testing.assert_array_equal(spec_out[1], gen_out[1])
    tol = 1e-12 if dtype == np.float64 else 1e-5
    for x, y in zip(spec_out, gen_out, strict=True):
        np.testing.assert_allclose(x, y, atol=tol, rtol=0)


def test_other_switches_run_the_generic_build():
    cf = CO.coefficients(PARAMS["exact_moroz_stateless"], Frame.ENU, True)
    spec, built = engine.spec(cf)
    assert spec == K.spec_of(cf)
    assert not built
    assert engine.update_raw_address(spec) == engine.update_raw_address()


def test_rotorfilter_update_uses_the_specialised_step():
    """RotorFilter.update of a preset runs the build for its switches, and gives what fuse gives."""
    s = sim.imu_from_trajectory(sim.hand_experiment(100.0), 100.0)
    for params in (rf.FilterParams(), rf.FilterParams.paper()):
        f = rf.RotorFilter(params, rate=100.0)
        q = np.array([f.update(s.gyr[i], s.acc[i], s.mag[i]).copy() for i in range(400)])
        ref = rf.fuse(s.gyr[:400], s.acc[:400], s.mag[:400], rate=100.0, params=params).quat
        np.testing.assert_allclose(q, ref, atol=1e-12, rtol=0)

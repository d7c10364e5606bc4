"""The C library (csrc/) is generated from the Python kernel and must stay what it gives."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rotorfusion as rf
from rotorfusion.conventions import Frame
from rotorfusion.filters import coefficients as CO
from rotorfusion.filters import kernel as K
from rotorfusion.filters.engine import C_FRAMES, c_params, engine

ROOT = Path(__file__).resolve().parents[1]


def _gen_c():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("gen_c", ROOT / "tools" / "gen_c.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["gen_c"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_generated_c_is_current():
    """csrc/ is what tools/gen_c.py makes of the current kernel: after a kernel edit, run
    `make csrc` (or `.venv/bin/python tools/gen_c.py`) and commit csrc/."""
    files = _gen_c().generate()
    for name, text in files.items():
        committed = (ROOT / "csrc" / name).read_text()
        assert committed == text, (f"csrc/{name} is stale: the Python kernel changed. "
                                   "Regenerate with `make csrc` and commit csrc/.")


def test_generated_constants_equal_the_kernel():
    header = (ROOT / "csrc" / "rotorfusion.h").read_text()
    for name in [n for n in vars(K) if n.startswith(("S_", "C_", "FLAG_")) and n != "S_"]:
        value = getattr(K, name)
        if isinstance(value, int) and not isinstance(value, bool):
            assert f"RF_{name} = {value}," in header, name
    assert f"#define RF_NSTATE {K.NSTATE} " in header
    assert f"#define RF_NCOEF {K.NCOEF} " in header
    assert engine is not None
    assert engine.NSTATE == K.NSTATE
    assert engine.NCOEF == K.NCOEF


def test_generator_rejects_python_outside_the_subset():
    gen = _gen_c()
    tr = gen.Translator()
    tr.infer()
    import ast

    f = tr.funcs["gate"]
    with pytest.raises(gen.GenError, match="cannot translate"):
        tr.stmt(f, ast.parse("for i in range(3):\n    pass").body[0], 1)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc on this machine")
@pytest.mark.parametrize("define", ["", "-DRF_DOUBLE"])
@pytest.mark.parametrize("spec", ["", "-DRF_SPEC=RF_SPEC_PAPER", "-DRF_SPEC=RF_SPEC_DEFAULT"])
def test_generated_c_compiles_without_warnings(tmp_path, define, spec):
    """C99, pedantic, no implicit double promotion, in the float and the double build, generic
    and for the presets' switches."""
    cmd = ["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Wdouble-promotion",
           "-Wconversion", "-Wshadow", "-Werror", "-c", str(ROOT / "csrc" / "rotorfusion.c"),
           "-o", str(tmp_path / "rf.o")] + [d for d in (define, spec) if d]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    nm = subprocess.run(["nm", "-u", str(tmp_path / "rf.o")], capture_output=True, text=True,
                        check=False).stdout.split()
    # no malloc, no globals; of libm only sqrt, cos and sin (the exact gyro rotor)
    assert set(nm) <= {"U", "sqrt", "sqrtf", "cos", "cosf", "sin", "sinf",
                       "sincos", "sincosf", "memcpy"}, nm
    data = subprocess.run(["size", "-A", str(tmp_path / "rf.o")], capture_output=True,
                          text=True, check=False).stdout
    assert not any(line.startswith((".data", ".bss")) and int(line.split()[1]) > 0
                   for line in data.splitlines()), data


PARAM_SETS = [
    rf.FilterParams(),
    rf.FilterParams.paper(),
    rf.FilterParams.offline_default(),
    rf.FilterParams(alpha=0.97, gyro_rotor="exact", inv_sqrt="moroz", stateful=False),
    rf.FilterParams(tau_heading=None, bias_tau_motion=30.0, gyr_range_dps=2000.0,
                    acc_range=80.0, acc_lp_tau=0.0, hard_iron_tau=None, gap_s=0.25),
]


@pytest.mark.parametrize("params", PARAM_SETS)
@pytest.mark.parametrize("frame", list(Frame))
@pytest.mark.parametrize("has_mag", [True, False])
def test_c_coefficients_equal_the_python_derivation(params, frame, has_mag):
    py = CO.coefficients(params, frame, has_mag)
    c64 = engine.coefficients(c_params(params), C_FRAMES[frame], has_mag, False)
    np.testing.assert_allclose(c64, py, rtol=2e-16, atol=0)
    c32 = engine.coefficients(c_params(params), C_FRAMES[frame], has_mag, True)
    np.testing.assert_array_equal(c32, c64.astype(np.float32))


@pytest.mark.parametrize("params", PARAM_SETS)
@pytest.mark.parametrize("dt", [1e-4, 1 / 286, 0.01, 0.5, 3.0, 700.0])
def test_c_weights_equal_the_python_weights(params, dt):
    k, kh = CO.measurement_weight(params, np.array([dt]))[0]
    ck, ckh = engine.weights(c_params(params), dt)
    np.testing.assert_allclose([ck, ckh], [k, kh], rtol=4e-16, atol=0)


def test_preset_specs_equal_the_kernel():
    """RF_SPEC_* of the header are kernel.spec_of of the presets, and rf_spec is spec_of."""
    header = (ROOT / "csrc" / "rotorfusion.h").read_text()
    presets = {"DEFAULT": rf.FilterParams(), "PAPER": rf.FilterParams.paper(),
               "OFFLINE": rf.FilterParams.offline_default()}
    for name, params in presets.items():
        cf = CO.coefficients(params, Frame.ENU, True)
        assert f"#define RF_SPEC_{name} {K.spec_of(cf)} " in header
    for params in PARAM_SETS:
        for has_mag in (True, False):
            cf = CO.coefficients(params, Frame.NED, has_mag)
            assert engine.spec(cf)[0] == K.spec_of(cf)
            assert engine.spec(cf.astype(np.float32))[0] == K.spec_of(cf)
    for index, bit in K.SPEC_SWITCHES.items():
        name = next(n for n, v in vars(K).items() if n.startswith("C_") and v == index)
        assert f"#define RF_SPEC_{name[2:]} {bit} " in header

"""Hypothesis fuzzing with arbitrary floats: only documented errors, no NaN leaking into a state."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from strategies import wild_arrays

import rotorfusion as rf
from rotorfusion.filters import kernel as K

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(data=st.data())
def test_quaternion_functions_never_crash_on_wild_floats(data):
    shape = data.draw(st.sampled_from([(4,), (3, 4), (2, 2, 4)]))
    q = data.draw(wild_arrays(shape))
    p = data.draw(wild_arrays(shape))
    with np.errstate(all="ignore"):
        for f in (rf.quaternion.normalize, rf.quaternion.conjugate, rf.quaternion.euler_from_quaternion,
                  rf.quaternion.matrix_from_quaternion, rf.quaternion.rotation_vector_from_quaternion,
                  rf.fastmath.rotation_axis):
            out = f(q)
            assert out.shape[:-1] == q.shape[:-1] or out.shape[:-2] == q.shape[:-1]
        assert rf.quaternion.multiply(p, q).shape == shape
        assert rf.quaternion.angle_between(p, q).shape == shape[:-1]
        assert rf.fastmath.rotation_angle(q[..., 0]).shape == shape[:-1]


@FUZZ
@given(data=st.data())
def test_vector_methods_give_unit_or_nan_never_raise(data):
    n = data.draw(st.integers(1, 6))
    acc = data.draw(wild_arrays((n, 3)))
    mag = data.draw(wild_arrays((n, 3)))
    for method in (rf.vectors.dcm, rf.vectors.fqa, rf.vectors.saam):
        with np.errstate(all="ignore"):
            q = method(acc, mag)
        assert q.shape == (n, 4)
        ok = np.isfinite(q).all(axis=1)
        assert (np.isnan(q[~ok])).all()  # a sample is either all NaN or a unit quaternion
        assert np.allclose(np.linalg.norm(q[ok], axis=1), 1.0, atol=1e-6)
    with np.errstate(all="ignore"):
        t = rf.vectors.tilt(acc)
    assert t.shape == (n, 4)


@FUZZ
@given(data=st.data())
def test_make_stateful_never_raises_and_keeps_finite_samples(data):
    n = data.draw(st.integers(1, 8))
    q = data.draw(wild_arrays((n, 4)))
    out = rf.stateful.make_stateful(q)
    finite = np.isfinite(q).all(axis=1)
    assert np.array_equal(np.abs(out[finite]), np.abs(q[finite]))
    assert np.isnan(out[~finite]).all()


def _reference_motion(n):
    sim = rf.simulate.imu_from_trajectory(rf.simulate.random_motion(n / 100.0, 100.0, seed=1),
                                          100.0)
    return sim.gyr[:n], sim.acc[:n], sim.mag[:n]


@FUZZ
@given(data=st.data(), preset=st.sampled_from(["default", "paper"]),
       offline=st.booleans())
def test_fuse_bad_samples_never_raise_nor_poison_the_state(data, preset, offline):
    n = 60
    gyr, acc, mag = (x.copy() for x in _reference_motion(n))
    rows = data.draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=8))
    for arr in (gyr, acc, mag):
        for i in rows:
            if data.draw(st.booleans()):
                arr[i] = data.draw(wild_arrays((3,)))
    params = rf.FilterParams() if preset == "default" else rf.FilterParams.paper()
    res = rf.fuse(gyr, acc, mag, rate=100.0, params=params, offline=offline)
    assert res.quat.shape == (n, 4)
    first = np.flatnonzero((res.flags & K.FLAG_UNINITIALIZED) == 0)
    if first.size:
        q = res.quat[first[0]:]
        assert np.isfinite(q).all()
        # exact 1/sqrt: unit to rounding; the paper's fast one: its one Newton step from 1
        # (1.5e-3 at the edge of its range) or the bit trick after a glitch (1.8e-3)
        tol = 1e-12 if preset == "default" else 2e-3
        assert np.abs(np.linalg.norm(q, axis=1) - 1.0).max() < tol
        assert np.isfinite(res.bias).all()


@FUZZ
@given(gyr=wild_arrays((3,)), acc=wild_arrays((3,)), mag=wild_arrays((3,)))
def test_rotor_filter_update_never_poisons_the_state(gyr, acc, mag):
    f = rf.RotorFilter(rate=100.0)
    g0, a0, m0 = _reference_motion(3)
    f.update(g0[0], a0[0], m0[0])
    f.update(gyr, acc, mag)
    q = f.update(g0[2], a0[2], m0[2])
    assert np.isfinite(q).all()
    assert np.isfinite(np.asarray(f.state["internal"])).all()


@pytest.mark.parametrize("bad", [np.zeros((5, 2)), np.zeros((5,)), np.zeros((5, 3, 1)), "abc",
                                 np.array([["a", "b", "c"]] * 5)])
def test_fuse_rejects_malformed_input_with_documented_errors(bad):
    good = np.tile([0.0, 0.0, 9.81], (5, 1))
    with pytest.raises((ValueError, TypeError), match="gyr"):
        rf.fuse(bad, good, rate=10.0)


@FUZZ
@given(arr=hnp.arrays(np.float64, st.tuples(st.integers(0, 3), st.integers(0, 4))))
def test_fuse_any_shape_is_accepted_or_rejected_clearly(arr):
    if arr.ndim == 2 and arr.shape[1] == 3:
        res = rf.fuse(arr, arr, rate=10.0)
        assert res.quat.shape == (arr.shape[0], 4)
        # every row is a unit quaternion or, where no orientation exists yet, NaN (flagged)
        nan = np.isnan(res.quat).any(axis=1)
        assert np.isnan(res.quat[nan]).all()
        np.testing.assert_array_equal(nan, (res.flags & K.FLAG_UNINITIALIZED) != 0)
        np.testing.assert_allclose(np.linalg.norm(res.quat[~nan], axis=1), 1.0, rtol=0, atol=1e-12)
    else:
        with pytest.raises(ValueError, match="gyr"):
            rf.fuse(arr, arr, rate=10.0)

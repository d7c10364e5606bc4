"""The stateful rotor (eqs. 3–4) on closed forms and on the paper's Section 3.1 sweep."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import FRAMES, random_quaternions, simulate_acc_mag
from scipy.spatial.transform import Rotation

import rotorfusion as rf
from rotorfusion.stateful import make_stateful, stateful_sign

AXIS = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
STEP_DEG = 0.5


def _sweep(frame: str = "ENU", step_deg: float = STEP_DEG):
    """θ from −360° to 360° about n ∝ (1, 2, 3): true rotors (eq. 1) and raw DCM rotors."""
    theta = np.radians(np.arange(-360.0, 360.0 + step_deg / 2, step_deg))
    truth = np.concatenate([np.cos(theta / 2)[:, None], np.sin(theta / 2)[:, None] * AXIS], 1)
    rotations = Rotation.from_quat(truth, scalar_first=True)
    acc, mag = simulate_acc_mag(rotations, frame)
    return theta, truth, rf.vectors.dcm(acc, mag, frame=frame)


def _steps(q: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(q, axis=0), axis=1)


# ---------------------------------------------------------------- stateful_sign


def test_stateful_sign_keeps_or_flips_by_dot_product():
    ref = np.array([0.5, 0.5, 0.5, 0.5])
    q = np.array([0.9, -0.1, 0.3, 0.3])
    np.testing.assert_array_equal(stateful_sign(q, ref), q)
    np.testing.assert_array_equal(stateful_sign(-q, ref), q)
    np.testing.assert_array_equal(stateful_sign([-1.0, 0, 0, 0], [1.0, 0, 0, 0]),
                                  [1.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("q", "ref"),
    [
        ([0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
        ([0.0, -1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
        ([0.75, 0.5, 0.25, 0.0], [0.5, -0.75, 0.0, 0.5]),  # 0.375 - 0.375 == 0 exactly
        ([-0.5, 0.5, -0.5, 0.5], [0.5, 0.5, 0.5, 0.5]),
        ([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]),
    ],
)
def test_stateful_sign_of_zero_is_plus_one(q, ref):
    # dyadic components: every product is exact, so J == 0 however it is summed
    assert np.dot(q, ref) == 0.0
    np.testing.assert_array_equal(stateful_sign(q, ref), q)  # sign(0) = +1: q kept
    np.testing.assert_array_equal(make_stateful([q], initial=ref), [q])


def test_stateful_sign_broadcasts_and_matches_a_loop():
    rng = np.random.default_rng(20)
    q = random_quaternions(rng, (3, 1))
    ref = random_quaternions(rng, (5,))
    out = stateful_sign(q, ref)
    assert out.shape == (3, 5, 4)
    for i in range(3):
        for j in range(5):
            expected = q[i, 0] if np.dot(q[i, 0], ref[j]) >= 0 else -q[i, 0]
            np.testing.assert_array_equal(out[i, j], expected)
    assert np.all(np.sum(out * ref, axis=-1) >= 0.0)
    assert stateful_sign(q[0, 0], ref).shape == (5, 4)


def test_stateful_sign_with_nan_leaves_q_unchanged():
    q = np.array([[-1.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 0.0]])
    out = stateful_sign(q, [np.nan, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(out[0], q[0])
    assert np.isnan(out[1, 0])


# ---------------------------------------------------------------- make_stateful on the sweep


@pytest.mark.parametrize("frame", FRAMES)
def test_make_stateful_removes_the_sign_jumps_of_dcm(frame):
    _, truth, raw = _sweep(frame)
    out = make_stateful(raw)
    step = np.radians(STEP_DEG)
    exact_step = 2 * np.sin(step / 4)  # |q(θ + dθ) − q(θ)| for the rotor of eq. (1)
    raw_jumps = int(np.sum(_steps(raw) > 1.0))
    assert raw_jumps > 0  # the stateless DCM jumps between hemispheres (Fig. 7, left)
    assert _steps(raw).max() > 1.0
    assert int(np.sum(_steps(out) > 1.0)) == 0
    np.testing.assert_allclose(_steps(out).max(), exact_step, rtol=1e-9)
    assert _steps(out).max() < step
    # every output is ±raw (same attitude), and one global sign maps it to the continuous rotor
    same = np.all(np.isclose(out, raw, rtol=0, atol=1e-15), axis=1)
    flipped = np.all(np.isclose(out, -raw, rtol=0, atol=1e-15), axis=1)
    assert np.all(same | flipped)
    assert flipped.any()
    # the simulated sensor has orientation ``truth`` relative to ``frame``, whichever it is
    sign = np.sign(np.dot(out[0], truth[0]))
    np.testing.assert_allclose(out, sign * truth, rtol=0, atol=1e-12)


def test_make_stateful_initial_far_from_first_sample_inverts_the_whole_sequence():
    _, truth, raw = _sweep()
    near = make_stateful(raw, initial=[1.0, 0.0, 0.0, 0.0])
    far = make_stateful(raw, initial=[-1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(far, -near)
    np.testing.assert_array_equal(make_stateful(raw, initial=raw[0]), make_stateful(raw))
    # the paper's Fig. 3 vs Fig. 4: both continuous
    assert _steps(far).max() < np.radians(STEP_DEG)
    # θ = −360° is q = (−1, 0, 0, 0); the raw DCM returns (1, 0, 0, 0), so with the initial
    # state (1, 0, 0, 0) the whole sequence is the negated continuous rotor
    np.testing.assert_allclose(near, -truth, rtol=0, atol=1e-12)


def test_make_stateful_first_sample_keeps_its_sign_by_default():
    rng = np.random.default_rng(21)
    q = random_quaternions(rng, (30,))
    out = make_stateful(q)
    np.testing.assert_array_equal(out[0], q[0])
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) >= 0.0)
    assert np.all(np.isclose(out, q, atol=0, rtol=0).all(1) | np.isclose(out, -q, atol=0,
                                                                          rtol=0).all(1))


def test_make_stateful_each_sample_is_compared_with_the_previous_output():
    # closed form of eqs. (3)–(4): alternating signs of a slow rotation become one sign
    theta = np.linspace(0.0, 1.0, 11)
    q = np.stack([np.cos(theta / 2), np.sin(theta / 2), 0 * theta, 0 * theta], 1)
    signs = np.array([1, -1, -1, 1, -1, 1, 1, -1, 1, -1, -1])[:, None]
    np.testing.assert_array_equal(make_stateful(signs * q), q)
    np.testing.assert_array_equal(make_stateful(signs * q, initial=-q[0]), -q)


def test_make_stateful_zero_dot_keeps_the_sample():
    q = np.array([[1.0, 0, 0, 0], [0.0, 1.0, 0, 0], [0.0, 0.0, 0.0, -1.0]])
    np.testing.assert_array_equal(make_stateful(q), q)


def test_make_stateful_nan_samples_stay_nan_and_do_not_change_the_state():
    _, _, raw = _sweep(step_deg=5.0)
    holed = raw.copy()
    holes = [0, 7, 8, 9, 40, 41, len(raw) - 1]
    holed[holes] = np.nan
    holed[20, 2] = np.inf
    holes.append(20)
    out = make_stateful(holed)
    assert np.isnan(out[holes]).all()
    keep = np.setdiff1d(np.arange(len(raw)), holes)
    assert np.isfinite(out[keep]).all()
    np.testing.assert_array_equal(out[keep], make_stateful(holed[keep]))
    # the default initial state is the first finite sample
    np.testing.assert_array_equal(out[keep[0]], holed[keep[0]])


def test_make_stateful_all_nan_and_empty_sequences():
    assert np.isnan(make_stateful(np.full((3, 4), np.nan))).all()
    assert make_stateful(np.zeros((0, 4))).shape == (0, 4)


def test_make_stateful_does_not_modify_its_input():
    _, _, raw = _sweep(step_deg=10.0)
    copy = raw.copy()
    make_stateful(raw)
    np.testing.assert_array_equal(raw, copy)


@pytest.mark.parametrize(
    ("quats", "initial", "name"),
    [
        (np.zeros(4), None, "quats"),
        (np.zeros((5, 3)), None, "quats"),
        (np.zeros((2, 5, 4)), None, "quats"),
        (np.zeros((5, 4)), np.zeros((1, 4)), "initial"),
        (np.zeros((5, 4)), np.zeros(3), "initial"),
        (np.zeros((5, 4)), [np.nan, 0.0, 0.0, 0.0], "initial"),
    ],
)
def test_make_stateful_bad_shapes_raise_value_error(quats, initial, name):
    with pytest.raises(ValueError, match=rf"^{name} must"):
        make_stateful(quats, initial=initial)


def test_stateful_bad_arguments_raise():
    with pytest.raises(ValueError, match=r"^reference must have shape"):
        stateful_sign([1.0, 0, 0, 0], [1.0, 0, 0])
    with pytest.raises(ValueError, match=r"^q must have shape"):
        stateful_sign(np.zeros((2, 3)), [1.0, 0, 0, 0])
    with pytest.raises(ValueError, match="broadcast"):
        stateful_sign(np.zeros((2, 4)), np.zeros((3, 4)))
    with pytest.raises(TypeError, match=r"^quats "):
        make_stateful("quats")

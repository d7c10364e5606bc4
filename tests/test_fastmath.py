"""Fast inverse square root and the angle of eq. (19) against their closed forms."""

from __future__ import annotations

import functools
import re

import numpy as np
import pytest
from helpers import random_quaternions, to_scipy

from rotorfusion import fastmath
from rotorfusion.fastmath import inv_sqrt, rotation_angle, rotation_axis

_TABLE_ROW = re.compile(r'``"(\w+)"``\s+\(0x[0-9A-Fa-f]+\)\s+([0-9.e+-]+)\s+([0-9.e+-]+)')


def _documented_errors() -> dict[tuple[str, int], str]:
    """The max relative errors tabulated in the module docstring, as printed."""
    rows = _TABLE_ROW.findall(fastmath.__doc__ or "")
    return {(m, steps): value for m, one, two in rows for steps, value in ((1, one), (2, two))}


@functools.lru_cache(maxsize=2)
def _float32_grid(n: int = 2_000_001) -> np.ndarray:
    """A dense geometric grid over the float32 normal numbers, as float32 values."""
    info = np.finfo(np.float32)
    return np.geomspace(float(info.tiny), float(info.max), n).astype(np.float32).astype(float)


def _max_relative_error(method: str, steps: int, x: np.ndarray) -> float:
    return float(np.max(np.abs(inv_sqrt(x, method=method, newton_steps=steps) * np.sqrt(x) - 1)))


def test_documented_error_table_is_complete():
    assert set(_documented_errors()) == {("quake", 1), ("quake", 2), ("moroz", 1), ("moroz", 2)}


@pytest.mark.parametrize(("method", "steps"),
                         [("quake", 1), ("quake", 2), ("moroz", 1), ("moroz", 2)])
def test_inv_sqrt_max_relative_error_matches_the_documented_table(method, steps):
    printed = _documented_errors()[(method, steps)]
    documented = float(printed)
    # within one unit of the last printed digit: the table is right to the digits it shows
    mantissa, exponent = printed.split("e")
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    unit = 10.0 ** (int(exponent) - decimals)
    err = _max_relative_error(method, steps, _float32_grid())
    assert err <= documented + unit
    assert err >= documented - unit


def test_inv_sqrt_errors_order_and_known_values():
    x = _float32_grid()
    quake1, moroz1 = _max_relative_error("quake", 1, x), _max_relative_error("moroz", 1, x)
    quake2, moroz2 = _max_relative_error("quake", 2, x), _max_relative_error("moroz", 2, x)
    assert 1.75e-3 < quake1 < 1.753e-3
    assert 6.50e-4 < moroz1 < 6.503e-4
    assert moroz2 < quake2 < 1e-2 * quake1
    assert moroz2 < 1e-2 * moroz1
    assert _max_relative_error("quake", 3, x) < 1e-10


def test_inv_sqrt_error_is_the_same_in_every_octave_pair():
    # the bit trick halves the guess when x quadruples: every float32 of [1, 4) gives the
    # error of the whole range, exhaustively
    bits = np.arange(np.float32(1.0).view(np.int32), np.float32(4.0).view(np.int32),
                     dtype=np.int32)
    x = bits.view(np.float32).astype(float)
    for method in ("quake", "moroz"):
        grid = _max_relative_error(method, 1, _float32_grid())
        exhaustive = _max_relative_error(method, 1, x)
        assert grid <= exhaustive
        np.testing.assert_allclose(grid, exhaustive, rtol=1e-6)
        np.testing.assert_allclose(inv_sqrt(4.0 * x[::1000], method=method),
                                   0.5 * inv_sqrt(x[::1000], method=method), rtol=1e-15)


def test_inv_sqrt_quake_known_value_and_shapes():
    # 4.0 has bits 0x40800000: guess bits 0x5F3759DF - 0x20400000, one Newton step
    guess = np.array([0x5F3759DF - (0x40800000 >> 1)], dtype=np.int32).view(np.float32)[0]
    expected = float(guess) * (1.5 - 0.5 * 4.0 * float(guess) ** 2)
    assert float(inv_sqrt(4.0)) == pytest.approx(expected, rel=1e-15)
    assert inv_sqrt(4.0).shape == ()
    x = np.random.default_rng(40).uniform(0.1, 100.0, size=(3, 5))
    out = inv_sqrt(x, method="moroz", newton_steps=2)
    assert out.shape == (3, 5)
    assert out.dtype == np.float64
    np.testing.assert_allclose(out, 1 / np.sqrt(x), rtol=6.4e-7)


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"method": "newton"}, ValueError, r"^method must be 'quake' or 'moroz'"),
        ({"newton_steps": 0}, ValueError, r"^newton_steps must be at least 1"),
        ({"newton_steps": 1.0}, TypeError, r"^newton_steps must be an int"),
        ({"newton_steps": True}, TypeError, r"^newton_steps must be an int"),
    ],
)
def test_inv_sqrt_bad_arguments_raise(kwargs, error, pattern):
    with pytest.raises(error, match=pattern):
        inv_sqrt(2.0, **kwargs)


def test_inv_sqrt_bad_input_raises_naming_x():
    with pytest.raises(TypeError, match=r"^x must be a numeric array"):
        inv_sqrt("2.0")
    with pytest.raises(TypeError, match=r"^x must hold real numbers"):
        inv_sqrt(np.array([1 + 1j]))


# ---------------------------------------------------------------- rotation_angle, eq. (19)


def test_rotation_angle_max_error_is_just_below_half_a_degree():
    w = np.linspace(-1.0, 1.0, 2_000_001)
    err = np.degrees(np.abs(rotation_angle(w) - 2 * np.arccos(w)))
    assert err.max() < 0.5  # the paper's claim
    assert err.max() > 0.48  # about 0.492°: the approximation with β = 0.351
    np.testing.assert_allclose(err.max(), 0.492, atol=5e-4)
    # symmetric: the branches for w < 0 and w >= 0 mirror each other
    np.testing.assert_allclose(err, err[::-1], rtol=0, atol=1e-9)


def test_rotation_angle_is_exact_at_minus_one_zero_and_one():
    np.testing.assert_allclose(rotation_angle([-1.0, 0.0, 1.0]), [2 * np.pi, np.pi, 0.0],
                               rtol=0, atol=1e-15)


def test_rotation_angle_clamps_instead_of_nan():
    out = rotation_angle([1.0 + 1e-12, 1.5, -1.0 - 1e-12, -7.0])
    np.testing.assert_array_equal(out, [0.0, 0.0, 2 * np.pi, 2 * np.pi])


def test_rotation_angle_of_the_stateful_rotor_spans_zero_to_two_pi():
    # for θ in [0, 2π] the rotor (eq. 1) has w = cos(θ/2) in [-1, 1]; the angle is θ itself
    theta = np.random.default_rng(41).uniform(0.0, 2 * np.pi, size=(4, 50))
    out = rotation_angle(np.cos(theta / 2))
    assert out.shape == (4, 50)
    assert np.all((out >= 0.0) & (out <= 2 * np.pi))
    assert np.degrees(np.abs(out - theta)).max() < 0.5


def test_rotation_angle_beta_is_the_residual_correction():
    w = np.linspace(-1.0, 1.0, 20_001)
    err_beta = np.abs(rotation_angle(w) - 2 * np.arccos(w)).max()
    err_none = np.abs(rotation_angle(w, beta=0.0) - 2 * np.arccos(w)).max()
    assert fastmath.BETA == 0.351
    assert err_none > 10 * err_beta


def test_rotation_angle_bad_input_raises():
    with pytest.raises(TypeError, match=r"^w must"):
        rotation_angle("0.5")


# ---------------------------------------------------------------- rotation_axis, eq. (18)


def test_rotation_axis_matches_scipy_rotvec_axis():
    q = random_quaternions(np.random.default_rng(42), (200,))
    rotvec = to_scipy(q).as_rotvec()  # scipy's angle is in [0, π]: the w >= 0 rotor
    expected = rotvec / np.linalg.norm(rotvec, axis=1, keepdims=True)
    sign = np.where(q[:, :1] < 0, -1.0, 1.0)
    axis = rotation_axis(q)
    np.testing.assert_allclose(sign * axis, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rotation_axis(-q), -axis, rtol=0, atol=0)
    np.testing.assert_allclose(np.linalg.norm(axis, axis=1), 1.0, rtol=0, atol=1e-15)


def test_rotation_axis_is_accurate_near_and_safe_at_the_identity():
    default = np.asarray(fastmath.DEFAULT_AXIS)
    small = 1e-7
    q = np.array([
        [1.0, 0.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0, 0.0],
        [1.0, 1e-12, 0.0, 0.0],
        [np.cos(small / 2), 0.0, np.sin(small / 2), 0.0],
        [0.0, 0.0, 0.0, 0.0],
    ])
    axis = rotation_axis(q)
    assert np.isfinite(axis).all()
    np.testing.assert_array_equal(axis[[0, 1, 2, 4]], np.tile(default, (4, 1)))
    np.testing.assert_allclose(axis[3], [0.0, 1.0, 0.0], rtol=0, atol=1e-15)
    assert rotation_axis(q[0]).shape == (3,)
    assert rotation_axis(np.tile(q[3], (2, 3, 1))).shape == (2, 3, 3)


def test_rotation_axis_bad_input_raises_naming_q():
    with pytest.raises(ValueError, match=r"^q must have shape \(\.\.\., 4\)"):
        rotation_axis([0.0, 0.0, 1.0])
    with pytest.raises(TypeError, match=r"^q "):
        rotation_axis("axis")

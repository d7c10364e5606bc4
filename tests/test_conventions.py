"""Frames and frame changes against the axis definitions written out in tests/helpers.py."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from helpers import FRAMES, assert_same_rotation, direction, enu_to_frame, random_quaternions

import rotorfusion as rf
from rotorfusion import quaternion as quat
from rotorfusion.conventions import Frame, change_frame, frame_rotation

PAIRS = list(itertools.product(FRAMES, FRAMES))
TOL = 1e-15 * 4


@pytest.mark.parametrize("name", ["ENU", "enu", "Ned", "nWu"])
def test_frame_parse_accepts_names_case_insensitively(name):
    frame = Frame.parse(name)
    assert frame is Frame[name.upper()]
    assert Frame.parse(frame) is frame
    assert rf.Frame is Frame


def test_frame_parse_rejects_unknown_name_naming_the_argument():
    with pytest.raises(ValueError, match=r"^frame must be one of ENU, NED, NWU, got 'XYZ'"):
        Frame.parse("XYZ")
    with pytest.raises(ValueError, match=r"^to_frame "):
        Frame.parse("north-east-down", "to_frame")


@pytest.mark.parametrize("value", [3, None, 1.5, ["ENU"]])
def test_frame_parse_rejects_non_strings_with_type_error(value):
    with pytest.raises(TypeError, match=r"^frame must be a Frame"):
        Frame.parse(value)


@pytest.mark.parametrize("frame", FRAMES)
def test_frame_up_and_north_match_axis_definitions(frame):
    np.testing.assert_array_equal(Frame(frame).up, direction(frame, "up"))
    np.testing.assert_array_equal(Frame(frame).north, direction(frame, "north"))


@pytest.mark.parametrize(("from_frame", "to_frame"), PAIRS)
def test_frame_rotation_maps_each_direction_to_its_coordinates_in_the_other_frame(
    from_frame, to_frame
):
    r = frame_rotation(from_frame, to_frame)
    assert r.shape == (4,)
    np.testing.assert_allclose(np.linalg.norm(r), 1.0, rtol=0, atol=TOL)
    for name in ("east", "north", "up"):
        np.testing.assert_allclose(quat.rotate(r, direction(from_frame, name)),
                                   direction(to_frame, name), rtol=0, atol=TOL)


def test_frame_rotation_examples_written_out():
    # north in ENU is (0, 1, 0); in NED it is the x axis; up in ENU is down's opposite in NED
    r = frame_rotation(Frame.ENU, Frame.NED)
    np.testing.assert_allclose(quat.rotate(r, [0.0, 1.0, 0.0]), [1.0, 0.0, 0.0], atol=TOL)
    np.testing.assert_allclose(quat.rotate(r, [0.0, 0.0, 1.0]), [0.0, 0.0, -1.0], atol=TOL)
    # east in NWU is minus west, (0, -1, 0)
    r = frame_rotation("ENU", "NWU")
    np.testing.assert_allclose(quat.rotate(r, [1.0, 0.0, 0.0]), [0.0, -1.0, 0.0], atol=TOL)


@pytest.mark.parametrize("frame", FRAMES)
def test_frame_rotation_to_itself_is_identity(frame):
    assert_same_rotation(frame_rotation(frame, frame), [1.0, 0.0, 0.0, 0.0], TOL)


@pytest.mark.parametrize(("from_frame", "to_frame"), PAIRS)
def test_frame_rotation_back_is_the_inverse(from_frame, to_frame):
    assert_same_rotation(frame_rotation(to_frame, from_frame),
                         quat.conjugate(frame_rotation(from_frame, to_frame)), TOL)


@pytest.mark.parametrize(("a", "b", "c"), list(itertools.product(FRAMES, repeat=3)))
def test_frame_rotation_composes(a, b, c):
    composed = quat.multiply(frame_rotation(b, c), frame_rotation(a, b))
    assert_same_rotation(composed, frame_rotation(a, c), TOL)


def test_enu_to_ned_to_nwu_equals_enu_to_nwu():
    via_ned = quat.multiply(frame_rotation("NED", "NWU"), frame_rotation("ENU", "NED"))
    assert_same_rotation(via_ned, frame_rotation("ENU", "NWU"), TOL)
    # coordinates ENU -> NWU: a quarter turn by -90° about z takes east (1, 0, 0) to (0, -1, 0)
    assert_same_rotation(frame_rotation("ENU", "NWU"),
                         [np.cos(np.pi / 4), 0.0, 0.0, -np.sin(np.pi / 4)], TOL)


@pytest.mark.parametrize(("from_frame", "to_frame"), PAIRS)
def test_change_frame_re_expresses_rotated_vectors(from_frame, to_frame):
    rng = np.random.default_rng(list(map(ord, from_frame + to_frame)))
    q = random_quaternions(rng, (50,))
    v_sensor = rng.normal(size=(50, 3))
    v_from = quat.rotate(q, v_sensor)  # earth coordinates in from_frame
    # independent re-expression: through ENU with the written-out axis table
    v_to = v_from @ (enu_to_frame(to_frame) @ enu_to_frame(from_frame).T).T
    q_to = change_frame(q, from_frame, to_frame)
    assert q_to.shape == (50, 4)
    np.testing.assert_allclose(quat.rotate(q_to, v_sensor), v_to, rtol=0, atol=1e-14 * 10)


@pytest.mark.parametrize(("from_frame", "to_frame"), PAIRS)
def test_change_frame_round_trip_and_broadcasting(from_frame, to_frame):
    q = random_quaternions(np.random.default_rng(11), (3, 5))
    out = change_frame(q, from_frame, to_frame)
    assert out.shape == (3, 5, 4)
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, rtol=0, atol=TOL)
    back = change_frame(out, Frame(to_frame), Frame(from_frame))
    assert_same_rotation(back, q, 1e-15 * 8)


def test_change_frame_level_sensor_pointing_east():
    # Level sensor, x east, y north, z up: the identity in ENU. In NED its x axis is east
    # (0, 1, 0), its z axis is up (0, 0, -1); in NWU its x axis is east (0, -1, 0).
    ned = change_frame([1.0, 0.0, 0.0, 0.0], "ENU", "NED")
    np.testing.assert_allclose(quat.rotate(ned, [1.0, 0, 0]), [0.0, 1.0, 0.0], atol=TOL)
    np.testing.assert_allclose(quat.rotate(ned, [0, 0, 1.0]), [0.0, 0.0, -1.0], atol=TOL)
    nwu = change_frame([1.0, 0.0, 0.0, 0.0], "ENU", "NWU")
    np.testing.assert_allclose(quat.rotate(nwu, [1.0, 0, 0]), [0.0, -1.0, 0.0], atol=TOL)


def test_change_frame_bad_arguments_raise():
    with pytest.raises(ValueError, match=r"^q must have shape \(\.\.\., 4\)"):
        change_frame(np.zeros(3), "ENU", "NED")
    with pytest.raises(ValueError, match=r"^from_frame "):
        change_frame([1.0, 0, 0, 0], "ESD", "NED")
    with pytest.raises(ValueError, match=r"^to_frame "):
        frame_rotation("ENU", "up")
    with pytest.raises(TypeError, match=r"^to_frame "):
        frame_rotation("ENU", 0)

"""The conventions of rotorfusion, stated once.

* Quaternions are scalar-first ``(w, x, y, z)`` and multiply with the Hamilton product.
* An orientation ``q`` is **sensor-to-earth**: ``v_earth = q ⊗ v_sensor ⊗ q*``
  (:func:`rotorfusion.quaternion.rotate`).
* The earth frame is named by :class:`Frame`: ``ENU`` (x east, y north, z up; the default),
  ``NED`` (x north, y east, z down) or ``NWU`` (x north, y west, z up).
* Units: gyroscope rad/s, accelerometer m/s² (specific force: it reads about +9.81 m/s² along
  *up* at rest), magnetometer µT, time s. Where only directions matter any consistent unit works.
* Arrays are ``(..., 3)`` for vectors and ``(..., 4)`` for quaternions, float64 unless said.

These match BROAD, vqf and imufusion, so results compare without hidden conversions.
"""

from __future__ import annotations

import enum
from typing import Any

import numpy as np

from . import quaternion as quat
from ._validation import FloatArray, check_quaternions

__all__ = ["Frame", "change_frame", "frame_rotation"]


class Frame(str, enum.Enum):
    """Earth frames, named by the directions of their x, y and z axes."""

    ENU = "ENU"
    NED = "NED"
    NWU = "NWU"

    @classmethod
    def parse(cls, value: Any, name: str = "frame") -> Frame:
        """A :class:`Frame` from a member or its name (case-insensitive)."""
        if isinstance(value, Frame):
            return value
        if isinstance(value, str):
            try:
                return cls(value.upper())
            except ValueError:
                pass
            raise ValueError(f"{name} must be one of ENU, NED, NWU, got {value!r}")
        raise TypeError(f"{name} must be a Frame or its name, got {type(value).__name__}")

    @property
    def up(self) -> FloatArray:
        """The unit vector pointing up, in this frame's coordinates."""
        return _AXES_IN_ENU[self] @ np.array([0.0, 0.0, 1.0])

    @property
    def north(self) -> FloatArray:
        """The unit vector pointing (magnetic) north, in this frame's coordinates."""
        return _AXES_IN_ENU[self] @ np.array([0.0, 1.0, 0.0])


# Row i: the ENU coordinates of the frame's i-th axis.
_AXES_IN_ENU = {
    Frame.ENU: np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
    Frame.NED: np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
    Frame.NWU: np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
}


def frame_rotation(from_frame: Frame | str, to_frame: Frame | str) -> FloatArray:
    """The fixed quaternion ``r`` (4,) with ``v_to = r ⊗ v_from ⊗ r*`` for earth vectors.

    An orientation re-expressed in another earth frame is ``r ⊗ q``; see :func:`change_frame`.
    """
    a = Frame.parse(from_frame, "from_frame")
    b = Frame.parse(to_frame, "to_frame")
    matrix = _AXES_IN_ENU[b] @ _AXES_IN_ENU[a].T
    return quat.quaternion_from_matrix(matrix)


def change_frame(q: Any, from_frame: Frame | str, to_frame: Frame | str) -> FloatArray:
    """Re-express sensor-to-earth orientations ``q`` (..., 4) from one earth frame in another.

    Examples
    --------
    >>> change_frame([1.0, 0.0, 0.0, 0.0], "ENU", "NED").round(4)   # level, x east
    array([0.    , 0.7071, 0.7071, 0.    ])
    """
    q = check_quaternions(q, "q")
    return quat.multiply(frame_rotation(from_frame, to_frame), q)

"""Settings of the stateful rotor complementary filter: public, frozen, with units."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from .._scalar import ISQRT_METHODS

__all__ = ["GYRO_ROTORS", "FilterParams"]

#: Gyro rotor forms (eqs. 11–12): name → kernel code.
GYRO_ROTORS = {"first": 1, "third": 3, "exact": 0}


@dataclass(frozen=True)
class FilterParams:
    """Parameters of :class:`rotorfusion.RotorFilter` and :func:`rotorfusion.fuse`.

    Attributes
    ----------
    tau : float, default 1.0
        Time constant of the complementary filter, s. Each sample blends the gyro prediction
        and the accelerometer/magnetometer rotor with ``α = exp(−dt/τ)`` (eq. 16), so the
        measurement corrects errors over about ``τ`` seconds whatever the sampling rate.
        ``math.inf`` is pure gyro integration.
    alpha : float or None, default None
        The paper's fixed blending factor α in ``[0, 1]``, used as it is at every sample
        (independent of dt). When given it replaces ``tau``.
    stateful : bool, default True
        Make the measured rotor stateful against the prediction (eqs. 3–4, Fig. 5). ``False``
        reproduces the paper's failing stateless filter (Fig. 12, left) and exists only for that
        comparison.
    gyro_rotor : {"third", "first", "exact"}, default "third"
        The rotor built from ``ω dt``: ``"first"`` is the paper's eq. (12),
        ``(1 − θ²/8, ω dt/2)``; ``"third"`` adds the cubic term of the sine,
        ``(1 − θ²/8, (ω dt/2)(1 − θ²/24))`` with ``θ = |ω| dt``, still multiply–add only;
        ``"exact"`` is the exponential map (cos and sin).
    inv_sqrt : {"exact", "quake", "moroz"}, default "exact"
        Inverse square root of the normalisations: ``1/sqrt`` or the fast bit-level
        approximations of :mod:`rotorfusion.fastmath` (relative error ≤ 1.8e-3 / 6.5e-4).
    """

    tau: float = 1.0
    alpha: float | None = None
    stateful: bool = True
    gyro_rotor: str = "third"
    inv_sqrt: str = "exact"

    def __post_init__(self) -> None:
        if isinstance(self.tau, bool) or not isinstance(self.tau, (int, float)):
            raise TypeError(f"tau must be a number of seconds, got {type(self.tau).__name__}")
        if math.isnan(self.tau) or self.tau <= 0:
            raise ValueError(f"tau must be positive (s), got {self.tau!r}")
        if self.alpha is not None:
            if isinstance(self.alpha, bool) or not isinstance(self.alpha, (int, float)):
                raise TypeError(f"alpha must be a number or None, got {type(self.alpha).__name__}")
            if not 0.0 <= self.alpha <= 1.0:
                raise ValueError(f"alpha must be in [0, 1], got {self.alpha!r}")
        if not isinstance(self.stateful, bool):
            raise TypeError(f"stateful must be a bool, got {type(self.stateful).__name__}")
        if self.gyro_rotor not in GYRO_ROTORS:
            raise ValueError(
                f"gyro_rotor must be one of {sorted(GYRO_ROTORS)}, got {self.gyro_rotor!r}"
            )
        if self.inv_sqrt not in ISQRT_METHODS:
            raise ValueError(f"inv_sqrt must be one of {sorted(ISQRT_METHODS)}, got {self.inv_sqrt!r}")

    @classmethod
    def paper(cls, **overrides: Any) -> FilterParams:
        """The paper's configuration: first-order rotor, fast inverse square root, no extensions.

        Any field can be overridden, e.g. ``FilterParams.paper(alpha=0.9, stateful=False)``.
        """
        fields = {"gyro_rotor": "first", "inv_sqrt": "quake", "stateful": True}
        fields.update(overrides)
        return cls(**fields)

    def replace(self, **changes: Any) -> FilterParams:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-serialisable dict (``inf`` as the string "inf")."""
        out = dataclasses.asdict(self)
        return {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in out.items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FilterParams:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        if not isinstance(data, dict):
            raise TypeError(f"params must be a dict, got {type(data).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown filter parameter(s) {unknown}; known: {sorted(names)}")
        values = {k: (math.inf if v == "inf" else v) for k, v in data.items()}
        return cls(**values)

"""Orientation filters built on the stateful rotor.

The stateful rotor complementary filter, per sample, with body rate ω (rad/s), specific force a,
field m and time step dt:

1. gyro rotor ``q_ω`` from ``ω dt`` (eqs. 11–12);
2. prediction ``p = q ⊗ q_ω`` (the right product for body-frame rates; eq. (14) as printed,
   ``q_ω ⊗ q``, is wrong for a sensor-to-earth state);
3. measured rotor ``s = dcm(a, m)`` made stateful against ``p`` (eqs. 3–4, 5–10);
4. ``q = normalize(α p + (1 − α) s)`` (eq. 16) with ``α = exp(−dt/τ)``.

The step is written once (:mod:`.kernel`). The modules follow the flow, each importing only
those before it:

* :mod:`.params` — :class:`FilterParams`, the settings with their units;
* :mod:`.coefficients` — the kernel's coefficient vector, weights, time steps and initial state,
  derived from the settings;
* :mod:`.engine` — runs the step: the C engine, else numba, else the pure-Python twin;
* :mod:`.result` — :class:`FusionResult`;
* the front ends: :mod:`.offline` (forward–backward smoothing), :mod:`.batch` (:func:`fuse`,
  one recording or a stack of sensors), :mod:`.stream` (:class:`RotorFilter`, one sample at a
  time).
"""

from .batch import fuse
from .params import FilterParams
from .result import FusionResult
from .stream import RotorFilter

__all__ = ["FilterParams", "FusionResult", "RotorFilter", "fuse"]

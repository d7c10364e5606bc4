"""Former home of the filter's front ends, now a re-export of the names used elsewhere.

The filter lives one concern per file, the imports pointing one way: :mod:`.params` →
:mod:`.coefficients` → :mod:`.engine` → the front ends :mod:`.offline`, :mod:`.batch`
(:func:`fuse`) and :mod:`.stream` (:class:`RotorFilter`); :mod:`.result` holds
:class:`FusionResult`. The underscored names are the old private names that ``tools/gen_c.py``,
``chunked.py``, ``reproduce/tables.py`` and the tests still import from here; new code imports
from the modules above. Nothing imports this module inside :mod:`rotorfusion.filters`.
"""

from __future__ import annotations

from . import engine as E
from .batch import fuse
from .coefficients import coefficients as _coefficients
from .coefficients import initial_state as _initial_state
from .coefficients import mag_offset_of
from .coefficients import measurement_weight as _measurement_weight
from .coefficients import time_steps as _time_steps
from .coefficients import yaw_zero_rotor as _yaw_zero_rotor
from .engine import _preset_specs, run_pass
from .result import FusionResult
from .stream import STATE_VERSION, RotorFilter, _fastupdate

__all__ = [
    "STATE_VERSION",
    "E",
    "FusionResult",
    "RotorFilter",
    "_coefficients",
    "_fastupdate",
    "_initial_state",
    "_measurement_weight",
    "_preset_specs",
    "_time_steps",
    "_yaw_zero_rotor",
    "fuse",
    "mag_offset_of",
    "run_pass",
]

"""The C engine of the filter: the generated C step (``csrc/rotorfusion.c``, made from
:mod:`rotorfusion.filters.kernel` by ``tools/gen_c.py``) as the CPython extension
``rotorfusion._engine``, with the numba kernels as the fallback where it was not built.

:func:`run` is ``kernel.run`` (one recording) and :func:`run_many` its stack of sensors on
Python threads (the C loop releases the GIL); both take the arguments of the numba kernels.
"""

from __future__ import annotations

import dataclasses
import os
import types
import warnings
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from .._scalar import ISQRT_METHODS
from ..conventions import Frame
from .params import GYRO_ROTORS, FilterParams

engine: types.ModuleType | None
try:  # built at install wherever a C compiler was found (setup.py, optional=True)
    from .. import _engine

    engine = _engine
except ImportError:  # pragma: no cover - exercised only without a compiler
    engine = None
    warnings.warn("rotorfusion: the C engine (rotorfusion._engine) was not built; running the "
                  "numba kernels instead (the same results, a compilation at first use)",
                  RuntimeWarning, stacklevel=2)

#: rf_frame of the C API
C_FRAMES = {Frame.ENU: 0, Frame.NED: 1, Frame.NWU: 2}


def c_params(params: FilterParams) -> tuple[float, ...]:
    """The fields of ``params`` as the C ``rf_params`` (in order): None as -1, the names of
    the gyro rotor and inverse square root as their codes, booleans as 0/1."""
    out = []
    for fl in dataclasses.fields(FilterParams):
        v = getattr(params, fl.name)
        if v is None:
            v = -1.0
        elif fl.name == "gyro_rotor":
            v = GYRO_ROTORS[v]
        elif fl.name == "inv_sqrt":
            v = ISQRT_METHODS[v]
        out.append(float(v))
    return tuple(out)


def run(*args: Any) -> None:
    """``kernel.run`` in C (float64 or float32, from the arrays' dtype)."""
    engine.run(*args)  # type: ignore[union-attr]


_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=os.cpu_count() or 1,
                                   thread_name_prefix="rotorfusion")
    return _POOL


def run_many(gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray, dt: np.ndarray, k: np.ndarray,
             cf: np.ndarray, st: np.ndarray, out_q: np.ndarray, out_flags: np.ndarray,
             out_bias: np.ndarray, out_gate: np.ndarray) -> None:
    """``kernel.run_many`` in C: one sensor per task on a thread pool, the GIL released in the
    C loop, so the sensors run in parallel (each gives exactly what it gives alone)."""
    ns = gyr.shape[0]
    step_mag = 1 if mag.shape[0] > 1 else 0
    step_dt = 1 if dt.shape[0] > 1 else 0
    step_k = 1 if k.shape[0] > 1 else 0

    def one(s: int) -> None:
        engine.run(gyr[s], acc[s], mag[s * step_mag], dt[s * step_dt],  # type: ignore[union-attr]
                   k[s * step_k], cf, st[s], out_q[s], out_flags[s], out_bias[s], out_gate[s])

    if ns == 1:
        one(0)
        return
    for f in [_pool().submit(one, s) for s in range(ns)]:
        f.result()

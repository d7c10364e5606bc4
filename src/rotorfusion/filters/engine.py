"""The engine: runs the kernel's step over samples, in C where it was built.

The C engine is the generated C step (``csrc/rotorfusion.c``, made from
:mod:`rotorfusion.filters.kernel` by ``tools/gen_c.py``) as the CPython extension
``rotorfusion._engine``. Where it was not built, the same kernels run through numba (the
``jit`` extra), and where numba is missing too, as their pure-Python twin (``_jit.rebuild``):
the same results, slowly, with one warning at import.

The front ends (:mod:`.batch`, :mod:`.stream`, :mod:`.offline`) call only this module to run
the filter: :func:`run_pass` (one recording), :func:`run_stack` (S sensors, in parallel),
:func:`update_kernel` / :func:`update_address` (one sample of ``RotorFilter.update``). The
choice is made at each call from :data:`engine` (``None`` forces the fallbacks, as the
benchmarks do).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import types
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import _jit
from .._scalar import ISQRT_METHODS
from .._validation import FloatArray
from ..conventions import Frame
from . import kernel as K
from .coefficients import coefficients, mag_offset_of, measurement_weight
from .params import GYRO_ROTORS, FilterParams
from .result import FusionResult

if TYPE_CHECKING:
    from concurrent.futures import ThreadPoolExecutor

__all__ = ["C_FRAMES", "c_array", "c_params", "engine", "run_pass", "run_stack", "update_address",
           "update_kernel"]

engine: types.ModuleType | None
try:  # built at install wherever a C compiler was found (setup.py, optional=True)
    from .. import _engine

    engine = _engine
except ImportError:  # pragma: no cover - exercised only without a compiler
    engine = None
    if _jit.numba_installed():
        warnings.warn("rotorfusion: the C engine (rotorfusion._engine) was not built; running the "
                      "numba kernels instead (the same results, a compilation at first use)",
                      RuntimeWarning, stacklevel=2)
    else:
        _jit.warn_python_fallback(
            "neither the C engine (rotorfusion._engine, built at install where a C compiler is "
            "found) nor numba is available: the filter runs as pure Python, the same results "
            "but several hundred times slower (about 0.1 ms per sample); reinstall with a C "
            f"compiler, or {_jit.INSTALL_HINT}",
            stacklevel=2)

if engine is not None and (engine.NSTATE != K.NSTATE or engine.NCOEF != K.NCOEF):
    # an extension built from an older kernel (e.g. an edited checkout not reinstalled): its
    # state layout is not this kernel's, and running it would write past the state arrays
    warnings.warn(f"rotorfusion: the C engine was built for a state of {engine.NSTATE} entries "
                  f"and {engine.NCOEF} coefficients, this kernel has {K.NSTATE} and {K.NCOEF} "
                  "(a stale build: reinstall, e.g. `make install`); running the kernels "
                  "without it", RuntimeWarning, stacklevel=2)
    engine = None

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


def c_array(x: Any, dtype: Any) -> FloatArray:
    """``x`` as a C-contiguous, aligned array of ``dtype`` (a copy only where needed): arrays
    rebuilt from pickles or shared buffers (e.g. on a Dask worker) may be unaligned, which the
    compiled loops do not take."""
    return np.require(x, dtype=dtype, requirements=["C_CONTIGUOUS", "ALIGNED"])


# --- the C engine -----------------------------------------------------------------------------

def run(*args: Any) -> None:
    """``kernel.run`` in C (float64 or float32, from the arrays' dtype)."""
    engine.run(*args)  # type: ignore[union-attr]


_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:  # (concurrent.futures imported here: 10 ms of start-up otherwise)
        from concurrent.futures import ThreadPoolExecutor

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


# --- the fallbacks: numba's builds, or the pure-Python twin ----------------------------------

@functools.cache
def _preset_specs() -> frozenset[int]:
    """The switches (``kernel.SPEC``) of the presets: these get builds of their own."""
    presets = (FilterParams(), FilterParams.paper(), FilterParams.offline_default())
    return frozenset(K.spec_of(coefficients(p, Frame.ENU, True)) for p in presets)


def spec_constants(cf: np.ndarray) -> dict[str, int]:
    """``{"SPEC": switches}`` for a preset's switches, else ``{}`` (the generic build).

    A build for one combination of switches drops the code of every feature it does not
    use: 10–15 % faster (``benchmarks/results/speed_notes.md``), for a compilation of a few
    seconds per combination (cached on disk). The presets' combinations get one; any other
    runs the generic build, which reads the switches from ``cf`` and serves them all.
    """
    spec = K.spec_of(cf)
    return {"SPEC": spec} if spec in _preset_specs() else {}


def batch_kernel(fn: Any, dtype: np.dtype, cf: np.ndarray) -> Any:
    """``fn`` (a batch kernel) compiled by numba for ``dtype`` and, for a preset's switches,
    for those switches; its pure-Python twin where numba is not installed."""
    if not _jit.numba_installed():
        return _jit.python_twin(fn)
    return _jit.specialize(fn, dtype, spec_constants(cf))


def run_pass(g: FloatArray, a: FloatArray, m: FloatArray | None, dt: np.ndarray,
             params: FilterParams, frame: Frame, st: np.ndarray) -> FusionResult:
    """One causal pass of the filter over validated arrays; ``st`` is updated in place.

    ``g``, ``a``, ``m`` (N, 3) as in :func:`rotorfusion.fuse` (``m`` None for 6-axis);
    ``dt`` (1,) or (N,), s; ``st`` (``kernel.NSTATE``,) the state before sample 0. The step
    runs in the precision of ``g`` (float64 or float32); ``dt`` and ``st`` may be float64
    either way.
    """
    dtype = g.dtype
    n = g.shape[0]
    k = measurement_weight(params, dt).astype(dtype, copy=False)
    cf = coefficients(params, frame, m is not None).astype(dtype, copy=False)
    out_q = np.empty((n, 4), dtype=dtype)
    out_flags = np.empty(n, dtype=np.uint8)
    out_bias = np.empty((n, 3), dtype=dtype)
    out_gate = np.empty((n, 2), dtype=dtype)
    mm = np.zeros((1, 3), dtype=dtype) if m is None else c_array(m, dtype)
    s = st if st.dtype == dtype else st.astype(dtype)
    # the C engine where it was built, else the numba build (or the pure-Python twin)
    step_all = run if engine is not None else batch_kernel(K.run, dtype, cf)
    step_all(c_array(g, dtype), c_array(a, dtype), mm,
             dt.astype(dtype, copy=False), k, cf, s, out_q, out_flags, out_bias, out_gate)
    if s is not st:
        st[:] = s
    return FusionResult(quat=out_q, flags=out_flags, frame=frame, bias=out_bias, gate=out_gate,
                        mag_offset=mag_offset_of(st))


def run_stack(g: FloatArray, a: FloatArray, m: FloatArray | None, dt: np.ndarray,
              params: FilterParams, frame: Frame, st: np.ndarray) -> FusionResult:
    """:func:`run_pass` for S sensors at once, in parallel (one sensor per thread).

    ``g``, ``a``, ``m`` (S, N, 3) C-contiguous of one float dtype (``m`` None for 6-axis);
    ``dt`` (S or 1, N or 1), s; ``st`` (S, NSTATE) float64, updated in place. Every sensor
    gives what it gives alone (the same flags, the numbers to rounding).
    """
    dtype = g.dtype
    ns, n = g.shape[0], g.shape[1]
    k = measurement_weight(params, dt).astype(dtype, copy=False)
    cf = coefficients(params, frame, m is not None).astype(dtype, copy=False)
    out_q = np.empty((ns, n, 4), dtype=dtype)
    out_flags = np.empty((ns, n), dtype=np.uint8)
    out_bias = np.empty((ns, n, 3), dtype=dtype)
    out_gate = np.empty((ns, n, 2), dtype=dtype)
    mm = np.zeros((1, 1, 3), dtype=dtype) if m is None else m
    sts = st.astype(dtype)
    args = (g, a, mm, dt.astype(dtype), k, cf, sts, out_q, out_flags, out_bias, out_gate)
    if engine is not None:  # the C engine, one sensor per thread (the GIL released)
        run_many(*args)
    elif _jit.numba_installed():
        with _jit.require_numba("numba's parallel loop").parallel_chunksize(1):
            batch_kernel(K.run_many, dtype, cf)(*args)  # threads take sensors one by one
    else:
        batch_kernel(K.run_many, dtype, cf)(*args)
    return FusionResult(quat=out_q, flags=out_flags, frame=frame, bias=out_bias, gate=out_gate,
                        mag_offset=mag_offset_of(sts))


def update_kernel(constants: dict[str, int]) -> Any:
    """The per-sample kernel ``kernel.update_sample`` (the build of the step that the batch
    loop uses for the same ``constants``, see :func:`spec_constants`), compiled or loaded for
    its one signature; without numba, its pure-Python twin behind the same type check.

    Further compilation is disabled, so that any other argument type (a list, float32, a
    non-contiguous view) raises ``TypeError`` at once and ``update`` converts it instead.
    """
    if not _jit.numba_installed():
        return _python_update
    nb = _jit.require_numba("the per-sample kernel")
    fn = _jit.specialize(K.update_sample, np.float64, constants)
    if not fn.signatures:
        vec = nb.types.float64[::1]
        fn.compile((vec, vec, vec, vec))
        fn.disable_compile()
    return fn


def _python_update(buf: np.ndarray, gyr: Any, acc: Any, mag: Any) -> int:
    """``kernel.update_sample``'s pure-Python twin, taking what its numba build takes
    (1-D float64 contiguous arrays; ``TypeError`` otherwise)."""
    for x in (gyr, acc, mag):
        if not (isinstance(x, np.ndarray) and x.dtype == np.float64 and x.ndim == 1
                and x.flags.c_contiguous):
            raise TypeError("the per-sample kernel takes 1-D float64 contiguous arrays")
    return int(_jit.python_twin(K.update_sample)(buf, gyr, acc, mag))


def update_address(constants: dict[str, int]) -> int | None:
    """Address of the per-sample step as a C callback (``update_raw``'s signature) for the C
    fast path of ``RotorFilter.update``: the C engine's where it was built, else numba's
    compiled with the same ``constants`` as the batch loop's build (:func:`spec_constants`);
    None without either."""
    if engine is not None:
        return int(engine.update_raw_address(constants.get("SPEC", -1)))
    if not _jit.numba_installed():
        return None
    return int(_jit.specialize_cfunc(K.update_raw, K.UPDATE_RAW_SIGNATURE,
                                     {"SPEC": K.SPEC, **constants}).address)

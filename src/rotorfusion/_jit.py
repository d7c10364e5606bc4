"""One source for every step: compiled with numba, or rebuilt as plain Python.

Kernel functions are written once, in scalar form, with their numeric constants taken from
module-level names (``HALF``, ``ONE``, … in :mod:`rotorfusion._scalar`). :func:`kernel` compiles
such a function with numba. :func:`rebuild` makes a new, uncompiled copy of it, and of every
kernel it calls, with some global names replaced. That one mechanism gives

* the pure-Python step (``rebuild(f)``), which runs the same code on floats or numpy arrays;
* the single-precision build (``specialize(f, np.float32)``), where the constants become float32
  so that numba keeps the whole step in single precision;
* the operation counts of the paper's Tables 1–2, obtained by running the library's own step on a
  counting number type (:mod:`rotorfusion.reproduce.opcount`).
"""

from __future__ import annotations

import types
import warnings
from collections.abc import Callable
from typing import Any, TypeGuard

import numba
import numpy as np
from numba.core import cgutils
from numba.core import types as nbtypes
from numba.extending import intrinsic

# Fast-math flags that are safe here: contraction to FMA, reciprocal and approximate functions.
# 'nnan' and 'ninf' are left out on purpose: the step tests samples for NaN and inf, and those
# flags would let LLVM delete the tests. 'reassoc' is left out too: it lets LLVM regroup sums
# and products differently where the step is compiled into the batch loop and where it is
# compiled for one sample (RotorFilter.update), in every sum and product; without it the two
# differ only where 'contract' fuses a multiply–add in one copy and not in the other (~1e-16),
# and the batch loop is as fast (benchmarks/results/speed_notes.md).
FASTMATH = {"nsz", "arcp", "contract", "afn"}

_CACHE = [True]  # compile to numba's on-disk cache while it has a writable place


def _no_cache(exc: Exception) -> None:
    """Compile in memory from now on, with one warning (not a traceback on import)."""
    if _CACHE[0]:
        _CACHE[0] = False
        warnings.warn(f"rotorfusion: numba cannot cache the compiled kernels ({exc}); compiling in "
                      "memory (slower start); set NUMBA_CACHE_DIR to a writable folder to cache "
                      "them", RuntimeWarning, stacklevel=3)


_PYTHON_TWIN: dict[int, Callable[..., Any]] = {}
_KERNELS: dict[int, Any] = {}


def kernel(fn: Callable[..., Any] | None = None, *, python: Callable[..., Any] | None = None,
           parallel: bool = False, inline: bool = True) -> Any:
    """Compile ``fn`` with ``numba.njit`` (cached, no GIL, safe fast-math).

    ``inline=True`` (the default) asks LLVM to inline the function into every caller (numba's
    ``forceinline``): the step and all it calls then compile into one loop body, without calls,
    argument spills, reference counting of array arguments or per-call status checks. Entry
    points, the loops called from Python, pass ``inline=False``.

    ``error_model="numpy"``: a division by zero gives inf/NaN as in numpy instead of raising,
    so a degenerate sample can never abort a batch.

    ``python`` gives the plain-Python implementation to use when the kernel is rebuilt (only
    needed for numba intrinsics, which have no Python body).
    """

    def wrap(f: Callable[..., Any]) -> Any:
        options: dict[str, Any] = {"nogil": True, "fastmath": FASTMATH, "parallel": parallel,
                                   "error_model": "numpy", "forceinline": inline}
        try:
            compiled = numba.njit(cache=_CACHE[0], **options)(f)
        except RuntimeError as exc:  # no writable place for the cache (read-only install, HOME)
            if "cannot cache" not in str(exc):
                raise
            _no_cache(exc)
            compiled = numba.njit(cache=False, **options)(f)
        _KERNELS[id(compiled)] = compiled
        if python is not None:
            _PYTHON_TWIN[id(compiled)] = python
        return compiled

    return wrap(fn) if fn is not None else wrap


def register_python_twin(compiled: Any, python: Callable[..., Any]) -> None:
    """Declare the plain-Python implementation of a compiled object without a Python body."""
    _PYTHON_TWIN[id(compiled)] = python


def _is_kernel(obj: Any) -> bool:
    return isinstance(obj, numba.core.registry.CPUDispatcher) or id(obj) in _PYTHON_TWIN


def _module_copy(module: types.ModuleType, transform: Callable[[Any], Any],
                 memo: dict[int, Any], dtype: Any = None) -> types.ModuleType:
    """A copy of one of our modules whose kernels are replaced by ``transform(kernel)``.

    Kernels reach each other as globals (``qmul``) or through a module (``_scalar.qmul``); the
    copy makes the second form follow the rebuild too. With ``dtype``, the module's float
    constants (``_scalar.F32_MAX``) become ``dtype`` as well.
    """
    key = -id(module)
    if key not in memo:
        clone = types.ModuleType(module.__name__, module.__doc__)
        clone.__dict__.update(module.__dict__)
        memo[key] = clone
        for attr, value in module.__dict__.items():
            if _is_kernel(value):
                clone.__dict__[attr] = transform(value)
            elif dtype is not None and isinstance(value, float):
                clone.__dict__[attr] = dtype(value)
    return memo[key]


def _ours(value: Any) -> TypeGuard[types.ModuleType]:
    return isinstance(value, types.ModuleType) and value.__name__.startswith("rotorfusion")


def rebuild(fn: Any, overrides: dict[str, Any] | None = None,
            _memo: dict[int, Any] | None = None) -> Callable[..., Any]:
    """Uncompiled copy of kernel ``fn`` and of every kernel it calls, with globals replaced.

    Parameters
    ----------
    fn : numba dispatcher or function
        A function compiled with :func:`kernel`.
    overrides : dict, optional
        Global names to replace in ``fn`` and in every kernel it reaches (e.g. ``{"sqrt": f}``).

    Returns
    -------
    callable
        A plain Python function with the same code.
    """
    overrides = overrides or {}
    memo = {} if _memo is None else _memo
    if id(fn) in memo:
        return memo[id(fn)]
    if id(fn) in _PYTHON_TWIN:
        twin = _PYTHON_TWIN[id(fn)]
        memo[id(fn)] = twin
        return twin
    py = fn.py_func if hasattr(fn, "py_func") else fn
    new_globals: dict[str, Any] = dict(py.__globals__)
    clone = types.FunctionType(py.__code__, new_globals, py.__name__, py.__defaults__,
                               py.__closure__)
    clone.__kwdefaults__ = py.__kwdefaults__
    memo[id(fn)] = clone
    for name in py.__code__.co_names:
        value = new_globals.get(name)
        if name in overrides:
            new_globals[name] = overrides[name]
        elif _is_kernel(value):
            new_globals[name] = rebuild(value, overrides, memo)
        elif _ours(value):
            new_globals[name] = _module_copy(value, lambda k: rebuild(k, overrides, memo), memo)
    return clone


def _constant_overrides(module_globals: dict[str, Any], dtype: Any) -> dict[str, Any]:
    from . import _scalar

    return {name: dtype(value) for name, value in _scalar.CONSTANTS.items()}


def specialize(fn: Any, dtype: Any, constants: dict[str, int] | None = None) -> Any:
    """``fn`` compiled with every kernel constant of type ``dtype`` (e.g. ``np.float32``).

    Every float the kernels use becomes a ``dtype``: the ``_scalar`` constants, any other float
    global (thresholds such as ``PLAUSIBLE``) and the float literals of the code itself
    (``0.0``, ``1e-4``), so that numba keeps the whole step in that precision. ``constants``
    replaces integer globals of the whole tree as well (``{"SPEC": 53}``: the kernels'
    structural switches as compile-time constants, see ``filters.kernel.SPEC``). The copy of
    ``fn`` is cached on disk like the kernels, under its name with the dtype and the constants
    appended (numba's cache key does not see globals, so each build needs a name of its own).
    """
    constants = dict(constants or {})
    typ = np.dtype(dtype).type
    if typ is np.float64 and not constants:
        return fn
    key = (id(fn), np.dtype(dtype).str, tuple(sorted(constants.items())))
    cache = _SPECIALIZED
    if key not in cache:
        overrides: dict[str, Any] = {} if typ is np.float64 else _constant_overrides({}, typ)
        overrides.update(constants)
        suffix = "__".join([f"{name}_{value}" for name, value in sorted(constants.items())]
                           + ([] if typ is np.float64 else [np.dtype(dtype).name]))
        cache[key] = _compile_tree(fn, overrides, dtype=None if typ is np.float64 else typ,
                                   suffix=suffix)
    return cache[key]


def specialize_cfunc(fn: Any, signature: Any, constants: dict[str, int]) -> Any:
    """``fn`` compiled as a C callback (``numba.cfunc``) of ``signature``, with the integer
    globals ``constants`` replaced in the whole tree as in :func:`specialize`; cached on disk.
    Its ``address`` is a C function pointer."""
    key = (id(fn), "cfunc", tuple(sorted(constants.items())))
    if key not in _SPECIALIZED:
        suffix = "__".join(f"{name}_{value}" for name, value in sorted(constants.items()))
        _SPECIALIZED[key] = _compile_tree(
            fn, dict(constants), suffix=f"cfunc__{suffix}",
            root_compiler=lambda f: _cfunc(f, signature))
    return _SPECIALIZED[key]


_SPECIALIZED: dict[tuple[Any, ...], Any] = {}


def _cfunc(f: Callable[..., Any], signature: Any) -> Any:
    """``numba.cfunc``, cached on disk while the cache has a writable place."""
    try:
        return numba.cfunc(signature, cache=_CACHE[0], fastmath=FASTMATH, error_model="numpy")(f)
    except RuntimeError as exc:
        if "cannot cache" not in str(exc):
            raise
        _no_cache(exc)
        return numba.cfunc(signature, cache=False, fastmath=FASTMATH, error_model="numpy")(f)


def _cast_floats(consts: tuple[Any, ...], dtype: Any) -> tuple[Any, ...]:
    """The constants of a code object with every float (also inside tuples) as ``dtype``."""
    return tuple(dtype(c) if isinstance(c, float) else
                 _cast_floats(c, dtype) if isinstance(c, tuple) else c for c in consts)


def _compile_tree(fn: Any, overrides: dict[str, Any], _memo: dict[int, Any] | None = None, *,
                  dtype: Any = None, suffix: str = "",
                  root_compiler: Callable[[Any], Any] | None = None) -> Any:
    """Compile a copy of kernel ``fn`` and of every kernel it reaches, with globals replaced.

    With ``dtype``, float globals and float literals become ``dtype`` too. With ``suffix``
    (or ``dtype``) the copy of ``fn`` itself (not of the kernels it inlines) is cached on disk
    under its name with ``__<suffix>`` (or ``__<dtype>``) appended. ``root_compiler`` compiles
    that copy instead of ``numba.njit`` (e.g. as a ``numba.cfunc``).
    """
    root = _memo is None
    memo = {} if _memo is None else _memo
    if id(fn) in memo:
        return memo[id(fn)]
    if id(fn) in _PYTHON_TWIN and not hasattr(fn, "py_func"):
        return fn
    if not hasattr(fn, "py_func"):  # an intrinsic: usable as it is
        return fn
    py = fn.py_func
    code = py.__code__
    if dtype is not None:
        code = code.replace(co_consts=_cast_floats(code.co_consts, dtype))
    new_globals: dict[str, Any] = dict(py.__globals__)
    clone = types.FunctionType(code, new_globals, py.__name__, py.__defaults__, py.__closure__)
    for name in code.co_names:
        value = new_globals.get(name)
        if name in overrides:
            new_globals[name] = overrides[name]
        elif dtype is not None and isinstance(value, float):
            new_globals[name] = dtype(value)
        elif isinstance(value, numba.core.registry.CPUDispatcher):
            new_globals[name] = _compile_tree(value, overrides, memo, dtype=dtype)
        elif _ours(value):
            new_globals[name] = _module_copy(
                value, lambda k: _compile_tree(k, overrides, memo, dtype=dtype), memo, dtype)
    if root and dtype is not None and not suffix:
        suffix = np.dtype(dtype).name
    cache = root and bool(suffix) and _CACHE[0]
    if cache:  # a cache entry of its own, apart from the generic float64 kernel's
        clone.__qualname__ = f"{py.__qualname__}__{suffix}"
    if root and root_compiler is not None:
        compiled = root_compiler(clone)
    else:
        options: dict[str, Any] = {"nogil": True, "fastmath": FASTMATH, "error_model": "numpy",
                                   "parallel": fn.targetoptions.get("parallel", False),
                                   "forceinline": fn.targetoptions.get("forceinline", False)}
        try:
            compiled = numba.njit(cache=cache, **options)(clone)
        except RuntimeError as exc:  # (no writable place for the cache)
            if "cannot cache" not in str(exc):
                raise
            _no_cache(exc)
            compiled = numba.njit(cache=False, **options)(clone)
    memo[id(fn)] = compiled
    return compiled


@intrinsic
def stack_copy(typingctx, arr, n):  # type: ignore[no-untyped-def]
    """A copy of ``arr[:n]`` on the caller's stack (``n`` a compile-time constant).

    The batch loop keeps the filter state and the coefficients in such copies: LLVM then knows
    that no store to an output array can change them, splits them into scalars and keeps them
    in registers from sample to sample instead of reloading them after every store. The copy
    lives until the calling function returns, so it must not be returned. Plain Python:
    ``np.array(arr[:n])``.
    """
    if not isinstance(n, nbtypes.IntegerLiteral) or not isinstance(arr, nbtypes.Array):
        return None
    size = int(n.literal_value)
    rettype = nbtypes.Array(arr.dtype, 1, "C")

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        from numba.np.arrayobj import make_array, populate_array

        src = make_array(sig.args[0])(context, builder, args[0])
        elem = context.get_value_type(arr.dtype)
        data = cgutils.alloca_once(builder, elem, size=size)
        for i in range(size):
            idx = [context.get_constant(nbtypes.intp, i)]
            builder.store(builder.load(builder.gep(src.data, idx)), builder.gep(data, idx))
        out = make_array(rettype)(context, builder)
        itemsize = context.get_constant(nbtypes.intp, context.get_abi_sizeof(elem))
        populate_array(out, data=data, shape=[context.get_constant(nbtypes.intp, size)],
                       strides=[itemsize], itemsize=itemsize, meminfo=None)
        return out._getvalue()

    return rettype(arr, n), codegen


def _stack_copy_py(arr: Any, n: int) -> Any:
    return np.array(arr[:n])


register_python_twin(stack_copy, _stack_copy_py)

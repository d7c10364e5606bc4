"""One source for every step: compiled with numba on first use, or rebuilt as plain Python.

Kernel functions are written once, in scalar form, with their numeric constants taken from
module-level names (``HALF``, ``ONE``, … in :mod:`rotorfusion._scalar`). :func:`kernel` wraps
such a function in a :class:`Kernel`: it keeps the Python function (``.py_func``, which
``tools/gen_c.py`` translates to C and :func:`rebuild` copies) and compiles it with numba only
when it is first called. numba is optional (the ``jit`` extra) and is not imported before that
first call: ``import rotorfusion`` and a ``fuse`` on the C engine never load it. Where numba is
not installed, a called kernel runs as its pure-Python twin, with one warning per process.

:func:`rebuild` makes a new, uncompiled copy of a kernel, and of every kernel it calls, with some
global names replaced. That one mechanism gives

* the pure-Python step (``rebuild(f)``), which runs the same code on floats or numpy arrays;
* the single-precision build (``specialize(f, np.float32)``), where the constants become float32
  so that numba keeps the whole step in single precision;
* the operation counts of the paper's Tables 1–2, obtained by running the library's own step on a
  counting number type (:mod:`rotorfusion.reproduce.opcount`).
"""

from __future__ import annotations

import functools
import importlib.util
import sys
import types
import warnings
from collections.abc import Callable
from typing import Any, TypeGuard

import numpy as np

# Fast-math flags that are safe here: contraction to FMA, reciprocal and approximate functions.
# 'nnan' and 'ninf' are left out on purpose: the step tests samples for NaN and inf, and those
# flags would let LLVM delete the tests. 'reassoc' is left out too: it lets LLVM regroup sums
# and products differently where the step is compiled into the batch loop and where it is
# compiled for one sample (RotorFilter.update), in every sum and product; without it the two
# differ only where 'contract' fuses a multiply–add in one copy and not in the other (~1e-16),
# and the batch loop is as fast (benchmarks/results/speed_notes.md).
FASTMATH = {"nsz", "arcp", "contract", "afn"}

#: What to install for the compiled kernels (the message of every "no numba" warning and error).
INSTALL_HINT = "pip install 'rotorfusion[jit]'"

_CACHE = [True]  # compile to numba's on-disk cache while it has a writable place


def _no_cache(exc: Exception) -> None:
    """Compile in memory from now on, with one warning (not a traceback)."""
    if _CACHE[0]:
        _CACHE[0] = False
        warnings.warn(f"rotorfusion: numba cannot cache the compiled kernels ({exc}); compiling in "
                      "memory (slower start); set NUMBA_CACHE_DIR to a writable folder to cache "
                      "them", RuntimeWarning, stacklevel=3)


# --- numba, imported on first need --------------------------------------------------------------

_NUMBA: list[Any] = []  # [the numba module, or None where it cannot be imported], once looked up
_NUMBA_ERROR: list[str] = []


def numba_module() -> types.ModuleType | None:
    """The numba module, imported on the first call; None where it is not installed (or fails
    to import: the reason is kept for the warning)."""
    if not _NUMBA:
        try:
            import numba as nb
        except ImportError as exc:
            _NUMBA_ERROR.append(str(exc))
            _NUMBA.append(None)
        else:
            _NUMBA.append(nb)
    return _NUMBA[0]  # type: ignore[no-any-return]


def numba_installed() -> bool:
    """Whether numba can be imported, without importing it (a look at the import path)."""
    if _NUMBA:
        return _NUMBA[0] is not None
    if "numba" in sys.modules:
        return sys.modules["numba"] is not None
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):
        return False


def require_numba(what: str) -> types.ModuleType:
    """The numba module, or ``ImportError`` naming ``what`` needed it and what to install."""
    nb = numba_module()
    if nb is None:
        reason = f" ({_NUMBA_ERROR[0]})" if _NUMBA_ERROR else ""
        raise ImportError(f"rotorfusion: {what} needs numba, which cannot be imported{reason}; "
                          f"{INSTALL_HINT}")
    return nb


_WARNED: list[str] = []


def warn_python_fallback(what: str, stacklevel: int = 3) -> None:
    """One warning per process that compiled code is missing and ``what`` runs as pure Python.

    Every place that falls back (the filter engine without the C extension, a kernel called
    without numba) goes through here, so a process sees this warning once, whichever comes
    first.
    """
    if not _WARNED:
        _WARNED.append(what)
        warnings.warn(f"rotorfusion: {what}", RuntimeWarning, stacklevel=stacklevel)


class _LazyNumba:
    """Stands for the ``numba`` module in kernel source (``numba.prange``, ``numba.carray``,
    ``numba.types``) without importing it.

    A kernel compiled by numba sees the real module in its place (:func:`_compile_tree`
    swaps it in). In plain Python ``numba.prange`` is ``range``; other attributes, read before
    numba is imported (``numba.types.int64(...)`` at a module's top level), are recorded as a
    :class:`Deferred` expression, evaluated on the real module by :func:`resolve`.
    """

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        if name == "prange":
            return range
        if _NUMBA and _NUMBA[0] is not None:
            return getattr(_NUMBA[0], name)
        return Deferred(((".", name),))

    def __repr__(self) -> str:
        return "<numba, imported on first use (rotorfusion._jit)>"


class Deferred:
    """An expression on the ``numba`` module (attributes, calls, subscripts), recorded before
    numba is imported and evaluated by :func:`resolve`."""

    def __init__(self, ops: tuple[tuple[Any, ...], ...]) -> None:
        self._ops = ops

    def __getattr__(self, name: str) -> Deferred:
        if name.startswith("__"):
            raise AttributeError(name)
        return Deferred((*self._ops, (".", name)))

    def __call__(self, *args: Any, **kwargs: Any) -> Deferred:
        return Deferred((*self._ops, ("()", args, kwargs)))

    def __getitem__(self, key: Any) -> Deferred:
        return Deferred((*self._ops, ("[]", key)))

    def __repr__(self) -> str:
        return f"<numba expression {self._ops!r}, evaluated on first use>"


def resolve(value: Any) -> Any:
    """``value`` with every :class:`Deferred` in it (also in tuples) evaluated on numba."""
    if isinstance(value, tuple):
        return tuple(resolve(v) for v in value)
    if not isinstance(value, Deferred):
        return value
    obj: Any = require_numba("a compiled kernel")
    for op in value._ops:
        if op[0] == ".":
            obj = getattr(obj, op[1])
        elif op[0] == "()":
            obj = obj(*resolve(op[1]), **{k: resolve(v) for k, v in op[2].items()})
        else:
            obj = obj[resolve(op[1])]
    return obj


#: ``numba`` for kernel modules: ``from .._jit import numba`` (see :class:`_LazyNumba`).
numba: Any = _LazyNumba()


# --- kernels ---------------------------------------------------------------------------------------

_PYTHON_TWIN: dict[int, Callable[..., Any]] = {}


class Kernel:
    """A kernel function: its Python body for the generator and the twin, compiled on first call.

    ``py_func`` is the function as written (read by ``tools/gen_c.py``, :func:`rebuild` and the
    operation counts). Calling the kernel compiles it with numba the first time (or loads it
    from numba's on-disk cache), together with every kernel it reaches, and calls the compiled
    code from then on; without numba it calls the pure-Python twin (``rebuild(kernel)``).
    :meth:`dispatcher` gives the numba dispatcher itself.
    """

    __name__: str  # those of the function (functools.update_wrapper)
    __qualname__: str

    def __init__(self, fn: Callable[..., Any], *, parallel: bool, inline: bool) -> None:
        functools.update_wrapper(self, fn)
        self.py_func = fn
        self.targetoptions = {"parallel": parallel, "forceinline": inline}
        self._call: Callable[..., Any] | None = None
        self._dispatcher: Any = None

    def __call__(self, *args: Any) -> Any:
        call = self._call
        if call is None:
            if numba_module() is not None:
                call = self.dispatcher()
            else:
                reason = f" ({_NUMBA_ERROR[0]})" if _NUMBA_ERROR else ""
                warn_python_fallback(f"numba cannot be imported{reason}: {self.__name__} and "
                                     "any other compiled kernel run as pure Python, correct but "
                                     f"slow; {INSTALL_HINT}")
                call = python_twin(self)
            self._call = call
        return call(*args)

    def dispatcher(self) -> Any:
        """The numba dispatcher of this kernel (cached on disk), created on the first call."""
        if self._dispatcher is None:
            self._dispatcher = _compile_tree(self, {}, _GENERIC, cache_all=True)
        return self._dispatcher

    def __repr__(self) -> str:
        return f"<rotorfusion kernel {self.__module__}.{self.__qualname__}>"

    def __reduce__(self) -> tuple[Any, ...]:  # pickled by name, as functions are
        return (_kernel_named, (self.__module__, self.__qualname__))


def _kernel_named(module: str, qualname: str) -> Any:
    import importlib

    return getattr(importlib.import_module(module), qualname)


_GENERIC: dict[int, Any] = {}  # the float64 builds without overrides, one per kernel and module


def kernel(fn: Callable[..., Any] | None = None, *, python: Callable[..., Any] | None = None,
           parallel: bool = False, inline: bool = True) -> Any:
    """Make ``fn`` a :class:`Kernel`: compiled with ``numba.njit`` (cached, no GIL, safe
    fast-math) on its first call.

    ``inline=True`` (the default) asks LLVM to inline the function into every caller (numba's
    ``forceinline``): the step and all it calls then compile into one loop body, without calls,
    argument spills, reference counting of array arguments or per-call status checks. Entry
    points, the loops called from Python, pass ``inline=False``.

    ``error_model="numpy"``: a division by zero gives inf/NaN as in numpy instead of raising,
    so a degenerate sample can never abort a batch.

    ``python`` gives the plain-Python implementation to use when the kernel is rebuilt (only
    needed for code with no Python body of its own).
    """

    def wrap(f: Callable[..., Any]) -> Kernel:
        k = Kernel(f, parallel=parallel, inline=inline)
        if python is not None:
            _PYTHON_TWIN[id(k)] = python
        return k

    return wrap(fn) if fn is not None else wrap


class Intrinsic:
    """A numba intrinsic defined lazily: ``define`` (numba's ``@intrinsic`` typing function,
    importing what it needs of numba inside) is handed to ``numba.extending.intrinsic`` when a
    kernel that uses it is compiled; called from Python, it runs ``python``.

    It has no ``py_func``: ``tools/gen_c.py`` knows the intrinsics by name, and :func:`rebuild`
    replaces them by ``python``.
    """

    __name__: str  # the typing function's (functools.update_wrapper)

    def __init__(self, define: Callable[..., Any], python: Callable[..., Any]) -> None:
        functools.update_wrapper(self, define)
        self._define = define
        self.python = python
        self._compiled: Any = None
        _PYTHON_TWIN[id(self)] = python

    def __call__(self, *args: Any) -> Any:
        return self.python(*args)

    def compiled(self) -> Any:
        """The numba intrinsic (numba imported here)."""
        if self._compiled is None:
            nb = require_numba(f"the intrinsic {self.__name__}")
            self._compiled = nb.extending.intrinsic(self._define)
        return self._compiled


def intrinsic(*, python: Callable[..., Any]) -> Callable[[Callable[..., Any]], Intrinsic]:
    """Decorator: ``define`` as a lazily created numba intrinsic whose Python twin is ``python``."""
    return lambda define: Intrinsic(define, python)


def register_python_twin(compiled: Any, python: Callable[..., Any]) -> None:
    """Declare the plain-Python implementation of a kernel object without a Python body."""
    _PYTHON_TWIN[id(compiled)] = python


def _is_kernel(obj: Any) -> bool:
    return isinstance(obj, (Kernel, Intrinsic)) or id(obj) in _PYTHON_TWIN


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
    fn : Kernel or function
        A function made a kernel by :func:`kernel`.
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
        return memo[id(fn)]  # type: ignore[no-any-return]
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


@functools.cache
def python_twin(fn: Any) -> Callable[..., Any]:
    """``rebuild(fn)`` run as the compiled kernel runs: without numpy's floating-point
    warnings (a NaN or inf sample is the kernel's to flag, not numpy's to warn about; the
    compiled code never warns). What runs where numba is missing."""
    twin = rebuild(fn)

    @functools.wraps(twin)
    def quiet(*args: Any) -> Any:
        with np.errstate(all="ignore"):
            return twin(*args)

    return quiet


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
    Returns a numba dispatcher (float64 without constants: ``fn``'s own); needs numba
    (``ImportError`` with what to install otherwise).
    """
    constants = dict(constants or {})
    typ = np.dtype(dtype).type
    if typ is np.float64 and not constants:
        require_numba("a compiled kernel")
        return fn.dispatcher()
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
    """``fn`` compiled as a C callback (``numba.cfunc``) of ``signature`` (a numba signature,
    or one written before numba was imported: :class:`Deferred`), with the integer globals
    ``constants`` replaced in the whole tree as in :func:`specialize`; cached on disk. Its
    ``address`` is a C function pointer. Needs numba."""
    key = (id(fn), "cfunc", tuple(sorted(constants.items())))
    if key not in _SPECIALIZED:
        signature = resolve(signature)
        suffix = "__".join(f"{name}_{value}" for name, value in sorted(constants.items()))
        _SPECIALIZED[key] = _compile_tree(
            fn, dict(constants), suffix=f"cfunc__{suffix}",
            root_compiler=lambda f: _cfunc(f, signature))
    return _SPECIALIZED[key]


_SPECIALIZED: dict[tuple[Any, ...], Any] = {}


def _cfunc(f: Callable[..., Any], signature: Any) -> Any:
    """``numba.cfunc``, cached on disk while the cache has a writable place."""
    nb = require_numba("a compiled C callback")
    try:
        return nb.cfunc(signature, cache=_CACHE[0], fastmath=FASTMATH, error_model="numpy")(f)
    except RuntimeError as exc:
        if "cannot cache" not in str(exc):
            raise
        _no_cache(exc)
        return nb.cfunc(signature, cache=False, fastmath=FASTMATH, error_model="numpy")(f)


def _cast_floats(consts: tuple[Any, ...], dtype: Any) -> tuple[Any, ...]:
    """The constants of a code object with every float (also inside tuples) as ``dtype``."""
    return tuple(dtype(c) if isinstance(c, float) else
                 _cast_floats(c, dtype) if isinstance(c, tuple) else c for c in consts)


def _compile_tree(fn: Any, overrides: dict[str, Any], _memo: dict[int, Any] | None = None, *,
                  dtype: Any = None, suffix: str = "",
                  root_compiler: Callable[[Any], Any] | None = None,
                  cache_all: bool = False) -> Any:
    """Compile a copy of kernel ``fn`` and of every kernel it reaches, with globals replaced.

    With ``dtype``, float globals and float literals become ``dtype`` too. With ``suffix``
    (or ``dtype``) the copy of ``fn`` itself (not of the kernels it inlines) is cached on disk
    under its name with ``__<suffix>`` (or ``__<dtype>``) appended. ``root_compiler`` compiles
    that copy instead of ``numba.njit`` (e.g. as a ``numba.cfunc``). ``cache_all`` (the
    generic build of :meth:`Kernel.dispatcher`) caches every kernel under its own name and
    takes the callees' generic builds. The ``numba`` stand-in of kernel modules
    (:data:`numba`) and the lazy intrinsics become the real ones here.
    """
    nb = require_numba("a compiled kernel")
    root = _memo is None
    memo = {} if _memo is None else _memo
    if id(fn) in memo:
        return memo[id(fn)]
    if isinstance(fn, Intrinsic):
        return fn.compiled()
    if not hasattr(fn, "py_func"):  # compiled already, or a registered twin's stand-in
        return fn
    py = fn.py_func
    code = py.__code__
    if dtype is not None:
        code = code.replace(co_consts=_cast_floats(code.co_consts, dtype))
    new_globals: dict[str, Any] = dict(py.__globals__)
    clone = types.FunctionType(code, new_globals, py.__name__, py.__defaults__, py.__closure__)

    def sub(value: Any) -> Any:
        if isinstance(value, Kernel) and cache_all:
            return value.dispatcher()
        return _compile_tree(value, overrides, memo, dtype=dtype, cache_all=cache_all)

    for name in code.co_names:
        value = new_globals.get(name)
        if name in overrides:
            new_globals[name] = overrides[name]
        elif dtype is not None and isinstance(value, float):
            new_globals[name] = dtype(value)
        elif isinstance(value, _LazyNumba):
            new_globals[name] = nb
        elif isinstance(value, (Kernel, Intrinsic)):
            new_globals[name] = sub(value)
        elif _ours(value):
            new_globals[name] = _module_copy(value, sub, memo, dtype)
    if root and dtype is not None and not suffix:
        suffix = np.dtype(dtype).name
    cache = (cache_all or (root and bool(suffix))) and _CACHE[0]
    if root and suffix and cache:  # a cache entry of its own, apart from the generic build's
        clone.__qualname__ = f"{py.__qualname__}__{suffix}"
    if root and root_compiler is not None:
        compiled = root_compiler(clone)
    else:
        options: dict[str, Any] = {"nogil": True, "fastmath": FASTMATH, "error_model": "numpy",
                                   "parallel": fn.targetoptions.get("parallel", False),
                                   "forceinline": fn.targetoptions.get("forceinline", False)}
        try:
            compiled = nb.njit(cache=cache, **options)(clone)
        except RuntimeError as exc:  # (no writable place for the cache)
            if "cannot cache" not in str(exc):
                raise
            _no_cache(exc)
            compiled = nb.njit(cache=False, **options)(clone)
    memo[id(fn)] = compiled
    return compiled


def _stack_copy_py(arr: Any, n: int) -> Any:
    return np.array(arr[:n])


@intrinsic(python=_stack_copy_py)
def stack_copy(typingctx, arr, n):  # type: ignore[no-untyped-def]
    """A copy of ``arr[:n]`` on the caller's stack (``n`` a compile-time constant).

    The batch loop keeps the filter state and the coefficients in such copies: LLVM then knows
    that no store to an output array can change them, splits them into scalars and keeps them
    in registers from sample to sample instead of reloading them after every store. The copy
    lives until the calling function returns, so it must not be returned. Plain Python:
    ``np.array(arr[:n])``.
    """
    from numba.core import cgutils
    from numba.core import types as nbtypes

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

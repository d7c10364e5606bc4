"""Operation counts of the paper's Tables 1–2, measured on the library's own kernels.

Nothing here is counted by hand. :func:`counting_kernel` rebuilds a compiled kernel (and every
kernel it reaches) as plain Python with :func:`rotorfusion._jit.rebuild`, replacing ``np``, the
bit-reinterpretation intrinsics of the fast inverse square root and every module that the
kernels reach through an attribute (``_scalar.qmul``) by counting stand-ins. The kernel is then
called with :class:`Counting` numbers: each carries its real float value, so every branch goes
the way it goes on real data, and records each operation applied to it in an
:class:`OpCounter` — in total, per kernel function and per source line.

What is counted (the keys of :data:`CATEGORIES`):

* ``add`` (``+`` and ``−``), ``mul``, ``div``, ``sqrt``, ``cos``, ``sin``: floating-point
  arithmetic on a value derived from the inputs or the state;
* ``cmp``: an ordered or equality comparison of such a value; ``branch``: a truth test of one
  (an ``if``, ``not``, or one operand of ``and``/``or``);
* ``neg`` (sign change), ``abs``, ``isfinite``: cheap operations the paper does not list;
* ``int_add``, ``int_shift``: the integer subtraction and shift of the fast inverse square root
  (the paper counts the subtraction with the additions; here it is kept apart).

Operations whose operands are all constants (settings, the time step, the blending weight)
are not counted: a compiler folds them. Branches on the settings (the coefficient array of the
filter) are not counted either: they choose the configuration, not the data path.
"""

from __future__ import annotations

import ast
import inspect
import math
import re
import sys
import textwrap
import types
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _jit, _scalar

__all__ = [
    "CATEGORIES",
    "Counting",
    "CountingBool",
    "CountingInt",
    "OpCounter",
    "counting_kernel",
    "source_sections",
]

#: Counted operation categories, in display order, with their table headings.
CATEGORIES = {
    "add": "+", "mul": "×", "div": "/", "sqrt": "√", "cos": "cos", "sin": "sin", "cmp": "cmp",
    "branch": "branch", "neg": "neg", "abs": "abs", "isfinite": "isfinite", "int_add": "int +",
    "int_shift": "int >>",
}

_THIS_MODULE = __name__


@dataclass
class OpCounter:
    """Operation tallies: in total, per kernel function, per source line.

    Attributes
    ----------
    total : Counter
        Category → count.
    by_function : dict
        Function name → Counter of the operations written in that function's body.
    by_line : dict
        ``(function name, line number)`` → Counter, for the function the operation is written in.
    by_root_line : dict
        Line number of the outermost :attr:`root` frame → Counter, including the operations of the
        kernels called from that line (e.g. all of ``qmul`` on the line that calls it).
    root : code object or None
        The code of the kernel whose lines :attr:`by_root_line` refers to.
    """

    total: Counter = field(default_factory=Counter)
    by_function: dict[str, Counter] = field(default_factory=dict)
    by_line: dict[tuple[str, int], Counter] = field(default_factory=dict)
    by_root_line: dict[int, Counter] = field(default_factory=dict)
    root: types.CodeType | None = None

    def record(self, category: str) -> None:
        """Count one operation of ``category``, attributed to the kernel frame that performed it."""
        if category not in CATEGORIES:
            raise ValueError(f"unknown operation category {category!r}")
        self.total[category] += 1
        frame: types.FrameType | None = sys._getframe(1)
        while frame is not None and frame.f_globals.get("__name__") == _THIS_MODULE:
            frame = frame.f_back
        if frame is None:  # pragma: no cover - always called from kernel code
            return
        code = frame.f_code
        self.by_function.setdefault(code.co_name, Counter())[category] += 1
        self.by_line.setdefault((code.co_name, frame.f_lineno), Counter())[category] += 1
        outer: types.FrameType | None = frame
        while outer is not None and outer.f_code is not self.root:
            outer = outer.f_back
        if outer is not None:
            self.by_root_line.setdefault(outer.f_lineno, Counter())[category] += 1

    def reset(self) -> None:
        """Forget every count (keeps :attr:`root`)."""
        self.total.clear()
        self.by_function.clear()
        self.by_line.clear()
        self.by_root_line.clear()


def value_of(x: Any) -> Any:
    """The float (or int) value of a counting number, or ``x`` itself."""
    return x.value if isinstance(x, (Counting, CountingInt)) else x


class CountingBool:
    """The result of comparing a :class:`Counting`; each truth test counts one ``branch``."""

    __slots__ = ("counter", "value")

    def __init__(self, value: bool, counter: OpCounter) -> None:
        self.value = bool(value)
        self.counter = counter

    def __bool__(self) -> bool:
        self.counter.record("branch")
        return self.value

    def __repr__(self) -> str:
        return f"CountingBool({self.value})"


class Counting:
    """A real number that counts the operations applied to it.

    Parameters
    ----------
    value : float
        The number's value; every result carries the exact float64 result of the operation.
    counter : OpCounter
        Where the operations are recorded.

    Examples
    --------
    >>> c = OpCounter()
    >>> x, y = Counting(3.0, c), Counting(4.0, c)
    >>> float(x * x + y * y)
    25.0
    >>> dict(c.total)
    {'mul': 2, 'add': 1}
    """

    __slots__ = ("counter", "value")
    __hash__ = None  # type: ignore[assignment]  # compares by value, like a float, but mutable counts

    def __init__(self, value: float, counter: OpCounter) -> None:
        if not isinstance(counter, OpCounter):
            raise TypeError(f"counter must be an OpCounter, got {type(counter).__name__}")
        self.value = float(value)
        self.counter = counter

    def _new(self, category: str, value: float) -> Counting:
        self.counter.record(category)
        return Counting(value, self.counter)

    def __add__(self, other: Any) -> Counting:
        return self._new("add", self.value + value_of(other))

    def __radd__(self, other: Any) -> Counting:
        return self._new("add", value_of(other) + self.value)

    def __sub__(self, other: Any) -> Counting:
        return self._new("add", self.value - value_of(other))

    def __rsub__(self, other: Any) -> Counting:
        return self._new("add", value_of(other) - self.value)

    def __mul__(self, other: Any) -> Counting:
        return self._new("mul", self.value * value_of(other))

    def __rmul__(self, other: Any) -> Counting:
        return self._new("mul", value_of(other) * self.value)

    def __truediv__(self, other: Any) -> Counting:
        return self._new("div", self.value / value_of(other))

    def __rtruediv__(self, other: Any) -> Counting:
        return self._new("div", value_of(other) / self.value)

    def __neg__(self) -> Counting:
        return self._new("neg", -self.value)

    def __pos__(self) -> Counting:
        return self

    def __abs__(self) -> Counting:
        return self._new("abs", abs(self.value))

    def _cmp(self, result: bool) -> CountingBool:
        self.counter.record("cmp")
        return CountingBool(result, self.counter)

    def __lt__(self, other: Any) -> CountingBool:
        return self._cmp(self.value < value_of(other))

    def __le__(self, other: Any) -> CountingBool:
        return self._cmp(self.value <= value_of(other))

    def __gt__(self, other: Any) -> CountingBool:
        return self._cmp(self.value > value_of(other))

    def __ge__(self, other: Any) -> CountingBool:
        return self._cmp(self.value >= value_of(other))

    def __eq__(self, other: Any) -> CountingBool:  # type: ignore[override]
        return self._cmp(self.value == value_of(other))

    def __ne__(self, other: Any) -> CountingBool:  # type: ignore[override]
        return self._cmp(self.value != value_of(other))

    def __bool__(self) -> bool:  # an implicit comparison with zero
        self.counter.record("branch")
        return self.value != 0.0

    def __float__(self) -> float:
        return self.value

    def __repr__(self) -> str:
        return f"Counting({self.value!r})"


class CountingInt:
    """The int32 bit pattern inside the fast inverse square root: counts shifts and subtractions."""

    __slots__ = ("counter", "value")

    def __init__(self, value: int, counter: OpCounter) -> None:
        self.value = int(value)
        self.counter = counter

    def _new(self, category: str, value: int) -> CountingInt:
        self.counter.record(category)
        return CountingInt(value, self.counter)

    def __rshift__(self, n: Any) -> CountingInt:
        return self._new("int_shift", self.value >> int(value_of(n)))

    def __sub__(self, other: Any) -> CountingInt:
        return self._new("int_add", self.value - int(value_of(other)))

    def __rsub__(self, other: Any) -> CountingInt:
        return self._new("int_add", int(value_of(other)) - self.value)

    def __int__(self) -> int:
        return self.value

    def __repr__(self) -> str:
        return f"CountingInt({self.value})"


class _CountingNumpy:
    """The ``np`` seen by a counting kernel: only the functions kernels use, each counted."""

    nan = math.nan
    inf = math.inf

    def __init__(self, counter: OpCounter) -> None:
        self._counter = counter

    def _unary(self, category: str, fn: Callable[[float], float], x: Any) -> Any:
        if isinstance(x, Counting):
            self._counter.record(category)
            return Counting(fn(x.value), self._counter)
        return fn(float(x))

    def sqrt(self, x: Any) -> Any:
        return self._unary("sqrt", math.sqrt, x)

    def cos(self, x: Any) -> Any:
        return self._unary("cos", math.cos, x)

    def sin(self, x: Any) -> Any:
        return self._unary("sin", math.sin, x)

    def isfinite(self, x: Any) -> Any:
        if isinstance(x, Counting):
            self._counter.record("isfinite")
            return CountingBool(math.isfinite(x.value), self._counter)
        return math.isfinite(float(x))

    def float32(self, x: Any) -> Any:
        # a conversion, not arithmetic: free on a single-precision MCU, so not counted
        rounded = float(np.float32(value_of(x)))
        return Counting(rounded, self._counter) if isinstance(x, Counting) else rounded

    def int32(self, i: Any) -> Any:
        return i if isinstance(i, CountingInt) else int(np.int32(i))

    def __getattr__(self, name: str) -> Any:
        raise AttributeError(
            f"a kernel uses np.{name}, which the counting namespace of "
            f"rotorfusion.reproduce.opcount does not provide; add it to _CountingNumpy"
        )


class _KernelNamespace:
    """A module as seen by a counting kernel: its kernels rebuilt with the counting overrides."""

    def __init__(self, module: types.ModuleType, overrides: dict[str, Any]) -> None:
        self._module = module
        self._overrides = overrides
        self._cache: dict[str, Any] = {}

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        if name not in self._cache:
            obj = getattr(self._module, name)
            self._cache[name] = (_jit.rebuild(obj, self._overrides) if _jit._is_kernel(obj)
                                 else obj)
        return self._cache[name]


def _reachable_py_functions(fn: Any, seen: dict[int, Any] | None = None) -> list[Any]:
    """The Python bodies of ``fn`` and of every kernel it reaches by name or module attribute."""
    seen = {} if seen is None else seen
    py = getattr(fn, "py_func", fn)
    if id(py) in seen or not hasattr(py, "__code__"):
        return list(seen.values())
    seen[id(py)] = py
    for name in py.__code__.co_names:
        obj = py.__globals__.get(name)
        if isinstance(obj, types.ModuleType):
            for attr in py.__code__.co_names:
                sub = getattr(obj, attr, None)
                if sub is not None and _jit._is_kernel(sub):
                    _reachable_py_functions(sub, seen)
        elif obj is not None and _jit._is_kernel(obj):
            _reachable_py_functions(obj, seen)
    return list(seen.values())


def counting_kernel(fn: Any, counter: OpCounter) -> Callable[..., Any]:
    """Pure-Python copy of kernel ``fn`` that counts the operations on :class:`Counting` numbers.

    Parameters
    ----------
    fn : numba dispatcher
        A kernel compiled with :func:`rotorfusion._jit.kernel` (e.g. the filter ``step``).
    counter : OpCounter
        Receives the counts; its :attr:`OpCounter.root` is set to ``fn``'s code, so that
        :attr:`OpCounter.by_root_line` refers to ``fn``'s source lines.

    Returns
    -------
    callable
        The same code with ``np``, ``_f32_bits``/``_bits_f32`` and every module reached through
        an attribute replaced by counting stand-ins.

    Raises
    ------
    TypeError
        If ``fn`` is not a kernel.
    """
    if not _jit._is_kernel(fn) or not hasattr(fn, "py_func"):
        raise TypeError(f"fn must be a compiled rotorfusion kernel, got {type(fn).__name__}")

    def f32_bits(x: Any) -> Any:
        bits = _scalar._f32_bits_py(value_of(x))
        return CountingInt(int(bits), counter) if isinstance(x, Counting) else bits

    def bits_f32(i: Any) -> Any:
        value = _scalar._bits_f32_py(value_of(i))
        return Counting(value, counter) if isinstance(i, CountingInt) else value

    overrides: dict[str, Any] = {"np": _CountingNumpy(counter), "_f32_bits": f32_bits,
                                 "_bits_f32": bits_f32}
    for py in _reachable_py_functions(fn):
        for name in py.__code__.co_names:
            obj = py.__globals__.get(name)
            if isinstance(obj, types.ModuleType) and name != "np":
                if name in overrides and overrides[name]._module is not obj:
                    raise ValueError(f"the name {name!r} refers to two modules in the kernels")
                overrides.setdefault(name, _KernelNamespace(obj, overrides))
    counter.root = fn.py_func.__code__
    return _jit.rebuild(fn, overrides)


@dataclass(frozen=True)
class SourceLine:
    """One source line of a kernel: its number in the file, text and section title."""

    lineno: int
    text: str
    section: str


def source_sections(fn: Any) -> list[SourceLine]:
    """The lines of kernel ``fn``, each with the numbered comment (``# 1. …``) it falls under.

    Lines before the first numbered comment belong to the section ``"(start)"``.
    """
    py = getattr(fn, "py_func", fn)
    lines, start = inspect.getsourcelines(py)
    section = "(start)"
    out = []
    for offset, text in enumerate(lines):
        m = re.match(r"\s*#\s*(\d+\..*)$", text)
        if m:
            section = m.group(1).strip()
        out.append(SourceLine(start + offset, text.rstrip("\n"), section))
    return out


def blend_lines(fn: Any, targets: Iterable[str], sources: Iterable[str]) -> set[int]:
    """Line numbers of the assignments in ``fn`` to a name in ``targets`` from a name in ``sources``.

    Finds the lines of eq. (16) in the filter step: ``qw = a * qw + k * sw`` and so on.
    """
    py = getattr(fn, "py_func", fn)
    lines, start = inspect.getsourcelines(py)
    tree = ast.parse(textwrap.dedent("".join(lines)))
    targets, sources = set(targets), set(sources)
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.BinOp):
            names = {t.id for t in node.targets if isinstance(t, ast.Name)}
            used = {n.id for n in ast.walk(node.value) if isinstance(n, ast.Name)}
            if names & targets and used & sources:
                found.add(start + node.lineno - 1)
    return found


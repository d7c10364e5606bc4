"""Generate the C99 filter library (``csrc/rotorfusion.h``, ``csrc/rotorfusion.c``) from the
scalar Python kernel, the one source of the step.

Run from the repository root after any edit of the kernel (``make csrc`` does the same)::

    .venv/bin/python tools/gen_c.py            # write csrc/
    .venv/bin/python tools/gen_c.py --check    # exit 1 if csrc/ is not what the kernel gives

The translator reads the source of :func:`rotorfusion.filters.kernel.step` (and of
``write_output``), follows every kernel function they call (in ``kernel.py``, ``_scalar.py``,
``vectors/dcm.py``, ``stateful.py``) and writes each as a ``static`` C function. It knows the
subset of Python the kernels are written in: assignments (also chained and tuple ones),
``+= -= *= |=``, ``if/elif/else``, ``return`` of a value or a tuple, comparisons (also
chained), ``and/or/not``, arithmetic, conditional expressions, ``abs``, ``int``,
``np.sqrt/isfinite/cos/sin/float32/int32``, ``np.nan/np.inf``, indexing of the state ``st`` and
coefficients ``cf`` (and of the 2-D output ``out_q``), module constants and calls between kernel
functions. Anything else stops the generator with the line it cannot translate, so a kernel
edit outside that subset is noticed at once (``tests/test_cgen.py``).

Types are inferred: ``st`` is the state (``RF_REAL *``), ``cf`` the coefficients
(``const RF_REAL *``); every other variable is a bool, an int, the float32 of the fast inverse
square root, or ``RF_REAL``, from the expressions assigned to it and, for parameters, from the
arguments of every call (iterated to a fixed point). A function that returns a tuple writes its
results through out-parameters ``r0, r1, ...``. ``switch(cf, C_X)``, ``isqrt_of(cf)`` and
``rotor_of(cf)`` become the macros ``RF_SWITCH_*``, ``RF_ISQRT_OF``, ``RF_ROTOR_OF``
(:func:`_switches`, from ``kernel.SPEC_*``): reads of the coefficients in the generic build (as
``SPEC`` -1), compile-time constants when ``RF_SPEC`` is defined to a ``kernel.spec_of`` value
(``RF_SPEC_DEFAULT``, ``RF_SPEC_PAPER``, ``RF_SPEC_OFFLINE`` for the presets), so that the
compiler drops the code of every switched-off feature, as numba's ``SPEC`` builds do.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import math
import sys
import textwrap
import types
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import numpy as np  # noqa: E402

from rotorfusion import _scalar  # noqa: E402
from rotorfusion.conventions import Frame, frame_rotation  # noqa: E402
from rotorfusion.filters import kernel as K  # noqa: E402
from rotorfusion.filters.coefficients import yaw_zero_rotor as _yaw_zero_rotor  # noqa: E402

CSRC = ROOT / "csrc"
TEMPLATES = Path(__file__).resolve().parent / "c_templates"
ENTRY_POINTS = ("step", "write_output")

# types, in the order of their join (a variable given a bool and an int is an int, ...)
BOOL, INT, I32, F32, REAL = "bool", "int", "i32", "f32", "real"
_RANK = {BOOL: 0, INT: 1, I32: 2, F32: 3, REAL: 4}
C_TYPE = {BOOL: "int", INT: "int", I32: "int32_t", F32: "float", REAL: "RF_REAL"}
#: parameters typed by their name: the state, the coefficients, the output rows
POINTERS = {"st": "RF_REAL *RF_RESTRICT ", "cf": "const RF_REAL *RF_RESTRICT ",
            "out_q": "RF_REAL *RF_RESTRICT "}
#: width of the rows of a 2-D array parameter (``out_q[i, j]``)
ROW_WIDTH = {"out_q": 4}
#: kernel calls that become the switch macros (rf_switches(): a read of the coefficients in
#: the generic build, a compile-time constant with RF_SPEC)
SWITCH_READS = {"isqrt_of": "RF_ISQRT_OF(cf)", "rotor_of": "RF_ROTOR_OF(cf)"}
NUMPY_FUNCS = {"sqrt": "RF_SQRT", "cos": "RF_COS", "sin": "RF_SIN", "isfinite": "isfinite"}
INTRINSICS = {"_f32_bits": ("rf_f32_bits", I32), "_bits_f32": ("rf_bits_f32", F32)}


def _join(a: Any, b: Any) -> Any:
    if a is None:
        return b
    if b is None:
        return a
    if isinstance(a, tuple) or isinstance(b, tuple):
        if not (isinstance(a, tuple) and isinstance(b, tuple) and len(a) == len(b)):
            raise TypeError(f"inconsistent tuple types {a} and {b}")
        return tuple(_join(x, y) for x, y in zip(a, b, strict=True))
    return a if _RANK[a] >= _RANK[b] else b


class GenError(Exception):
    pass


class Func:
    """One kernel function: its AST, globals, and inferred types."""

    def __init__(self, name: str, py: types.FunctionType) -> None:
        self.name = name
        self.py = py
        self.globals = py.__globals__
        src = textwrap.dedent(inspect.getsource(py))
        self.tree: ast.FunctionDef = ast.parse(src).body[0]  # type: ignore[assignment]
        self.file = inspect.getsourcefile(py)
        self.line0 = py.__code__.co_firstlineno
        self.params = [a.arg for a in self.tree.args.args]
        self.ptypes: dict[str, Any] = {p: None for p in self.params}
        self.ltypes: dict[str, Any] = {}
        self.ret: Any = None
        self.void = True

    def where(self, node: ast.AST) -> str:
        rel = Path(self.file).resolve().relative_to(ROOT) if self.file else "?"
        return f"{rel}:{self.line0 + getattr(node, 'lineno', 1) - 1} ({self.name})"


class Translator:
    def __init__(self) -> None:
        self.funcs: dict[str, Func] = {}
        self.order: list[str] = []
        self.consts: dict[str, Any] = {}  # C name -> Python value
        for entry in ENTRY_POINTS:
            self._collect(getattr(K, entry).py_func)

    # ---- discovery -------------------------------------------------------------------------
    def _resolve(self, f: Func, node: ast.AST) -> Any:
        """The Python object a Name or module Attribute refers to (not a local)."""
        if isinstance(node, ast.Name):
            if node.id in f.globals:
                return f.globals[node.id]
            import builtins

            return getattr(builtins, node.id, None)
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            mod = f.globals.get(node.value.id)
            if isinstance(mod, types.ModuleType):
                return getattr(mod, node.attr, None)
        return None

    def _collect(self, py: types.FunctionType) -> str:
        name = py.__name__
        if name in self.funcs:
            if self.funcs[name].py is not py:
                raise GenError(f"two kernel functions are called {name}")
            return name
        f = Func(name, py)
        self.funcs[name] = f
        for node in ast.walk(f.tree):
            if isinstance(node, ast.Call):
                obj = self._resolve(f, node.func)
                fname = getattr(obj, "__name__", None)
                if hasattr(obj, "py_func") and fname not in SWITCH_READS and fname != "switch":
                    self._collect(obj.py_func)
        self.order.append(name)  # callees first
        return name

    # ---- type inference ----------------------------------------------------------------------
    def infer(self) -> None:
        entry = self.funcs["step"]
        for p in entry.params:
            entry.ptypes[p] = REAL
        entry.ptypes["st"] = "ptr"
        entry.ptypes["cf"] = "ptr"
        wo = self.funcs["write_output"]
        for p in wo.params:
            wo.ptypes[p] = "ptr"
        wo.ptypes["flags"] = INT
        wo.ptypes["i"] = INT
        for _ in range(20):
            before = repr([(f.ptypes, f.ltypes, f.ret) for f in self.funcs.values()])
            for name in self.order:
                self._infer_func(self.funcs[name])
            if repr([(f.ptypes, f.ltypes, f.ret) for f in self.funcs.values()]) == before:
                break
        else:
            raise GenError("type inference did not converge")
        for f in self.funcs.values():
            for p in f.params:
                if f.ptypes[p] is None and p not in POINTERS:
                    raise GenError(f"no call gives a type to parameter {p} of {f.name}")

    def _type_of_var(self, f: Func, name: str) -> Any:
        if name in f.ptypes:
            return f.ptypes[name]
        return f.ltypes.get(name)

    def _infer_func(self, f: Func) -> None:
        for stmt in f.tree.body:
            self._infer_stmt(f, stmt)

    def _assign_type(self, f: Func, target: ast.AST, typ: Any) -> None:
        if isinstance(target, ast.Name):
            if target.id == "_":
                return
            if target.id in f.ptypes:
                f.ptypes[target.id] = _join(f.ptypes[target.id], typ) if typ != "ptr" else "ptr"
            else:
                f.ltypes[target.id] = _join(f.ltypes.get(target.id), typ)
        elif isinstance(target, ast.Tuple):
            if typ is None:
                return
            if not isinstance(typ, tuple) or len(typ) != len(target.elts):
                raise GenError(f"{f.where(target)}: cannot unpack {typ}")
            for t, ty in zip(target.elts, typ, strict=True):
                self._assign_type(f, t, ty)

    def _infer_stmt(self, f: Func, s: ast.stmt) -> None:
        if isinstance(s, ast.Assign):
            typ = self._expr_type(f, s.value)
            for t in s.targets:
                self._assign_type(f, t, typ)
        elif isinstance(s, ast.AugAssign):
            typ = self._expr_type(f, s.value)
            if isinstance(s.target, ast.Name):
                self._assign_type(f, s.target, typ)
        elif isinstance(s, ast.If):
            self._expr_type(f, s.test)
            for b in s.body + s.orelse:
                self._infer_stmt(f, b)
        elif isinstance(s, ast.Return):
            if s.value is not None:
                f.void = False
                f.ret = _join(f.ret, self._expr_type(f, s.value))
        elif isinstance(s, ast.Expr):
            self._expr_type(f, s.value)

    def _expr_type(self, f: Func, e: ast.expr) -> Any:
        if isinstance(e, ast.Constant):
            if isinstance(e.value, bool):
                return BOOL
            if isinstance(e.value, int):
                return INT
            if isinstance(e.value, float):
                return REAL
            return None
        if isinstance(e, ast.Name):
            t = self._type_of_var(f, e.id)
            if t is not None or e.id in f.ptypes or e.id in f.ltypes:
                return t
            return self._const_type(f, e)
        if isinstance(e, ast.Attribute):
            return self._const_type(f, e)
        if isinstance(e, ast.Tuple):
            return tuple(self._expr_type(f, x) for x in e.elts)
        if isinstance(e, ast.BinOp):
            a, b = self._expr_type(f, e.left), self._expr_type(f, e.right)
            if isinstance(e.op, (ast.BitAnd, ast.BitOr, ast.RShift, ast.LShift)):
                return I32 if I32 in (a, b) else INT
            t = _join(a, b)
            if isinstance(e.op, ast.Div) and t is not None and _RANK[t] < _RANK[F32]:
                return REAL
            return t
        if isinstance(e, ast.UnaryOp):
            t = self._expr_type(f, e.operand)
            return BOOL if isinstance(e.op, ast.Not) else t
        if isinstance(e, (ast.BoolOp, ast.Compare)):
            for x in (e.values if isinstance(e, ast.BoolOp) else [e.left, *e.comparators]):
                self._expr_type(f, x)
            return BOOL
        if isinstance(e, ast.IfExp):
            self._expr_type(f, e.test)
            return _join(self._expr_type(f, e.body), self._expr_type(f, e.orelse))
        if isinstance(e, ast.Subscript):
            return REAL
        if isinstance(e, ast.Call):
            return self._call_type(f, e)
        raise GenError(f"{f.where(e)}: cannot translate {ast.unparse(e)!r}")

    def _const_type(self, f: Func, e: ast.expr) -> Any:
        v = self._resolve(f, e)
        if v is np.nan or v is np.inf:
            return REAL
        if isinstance(v, bool):
            return BOOL
        if isinstance(v, int):
            return INT
        if isinstance(v, float):
            return REAL
        raise GenError(f"{f.where(e)}: unknown name {ast.unparse(e)!r}")

    def _call_type(self, f: Func, e: ast.Call) -> Any:
        args = [self._expr_type(f, a) for a in e.args]
        if e.keywords:
            raise GenError(f"{f.where(e)}: keyword arguments are not translated")
        obj = self._resolve(f, e.func)
        fname = getattr(obj, "__name__", None)
        if obj is abs:
            return args[0]
        if obj is int:
            return INT
        if obj is np.float32:
            return F32
        if obj is np.int32:
            return I32
        if isinstance(e.func, ast.Attribute) and obj is getattr(np, e.func.attr, None) \
                and e.func.attr in NUMPY_FUNCS:
            return BOOL if e.func.attr == "isfinite" else REAL
        if fname in INTRINSICS:
            return INTRINSICS[fname][1]
        if fname == "switch":
            return BOOL
        if fname in SWITCH_READS:
            return INT
        if fname in self.funcs:
            callee = self.funcs[fname]
            if len(args) != len(callee.params):
                raise GenError(f"{f.where(e)}: {fname} takes {len(callee.params)} arguments")
            for p, t in zip(callee.params, args, strict=True):
                if p in POINTERS:
                    continue
                callee.ptypes[p] = _join(callee.ptypes[p], t)
            return callee.ret
        raise GenError(f"{f.where(e)}: cannot translate the call {ast.unparse(e)!r}")

    # ---- emission ----------------------------------------------------------------------------
    def cname(self, name: str) -> str:
        return f"rf_k_{name}"

    def const(self, f: Func, e: ast.expr) -> str:
        v = self._resolve(f, e)
        name = e.id if isinstance(e, ast.Name) else e.attr  # type: ignore[union-attr]
        if v is np.nan:
            return "RF_NAN"
        if v is np.inf:
            return "RF_INF"
        if isinstance(v, bool):
            return "1" if v else "0"
        cn = f"RF_{name}"
        if cn in self.consts and self.consts[cn] != v:
            raise GenError(f"{f.where(e)}: the constant {name} has two values")
        self.consts[cn] = v
        return cn

    def expr(self, f: Func, e: ast.expr) -> str:
        if isinstance(e, ast.Constant):
            if isinstance(e.value, bool):
                return "1" if e.value else "0"
            if isinstance(e.value, int):
                return str(e.value)
            if isinstance(e.value, float):
                return float_literal(e.value)
        if isinstance(e, ast.Name):
            if e.id in f.ptypes or e.id in f.ltypes:
                return "rf_unused" if e.id == "_" else e.id
            return self.const(f, e)
        if isinstance(e, ast.Attribute):
            return self.const(f, e)
        if isinstance(e, ast.BinOp):
            ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.BitAnd: "&",
                   ast.BitOr: "|", ast.RShift: ">>", ast.LShift: "<<"}
            op = ops.get(type(e.op))
            if op is None:
                raise GenError(f"{f.where(e)}: operator of {ast.unparse(e)!r}")
            if op == "/" and self._is_sqrt(f, e.right) \
                    and self._expr_type(f, e.left) in (REAL, None):
                # x / sqrt(y): RF_DIV_SQRT / RF_RSQRT (the template: that quotient, unless a
                # build defines its own, e.g. the C engine's float32 preset builds)
                y = self.expr(f, e.right.args[0])  # type: ignore[attr-defined]
                if isinstance(e.left, ast.Name) and self.expr(f, e.left) == "RF_ONE":
                    return f"RF_RSQRT({y})"
                return f"RF_DIV_SQRT({self.expr(f, e.left)}, {y})"
            a, b = self._operand(f, e.left, e.right), self._operand(f, e.right, e.left)
            if op == "/" and _RANK[self._expr_type(f, e.left) or REAL] < _RANK[F32] \
                    and _RANK[self._expr_type(f, e.right) or REAL] < _RANK[F32]:
                a = f"(RF_REAL){a}"
            return f"({a} {op} {b})"
        if isinstance(e, ast.UnaryOp):
            x = self.expr(f, e.operand)
            if isinstance(e.op, ast.Not):
                return f"(!{x})"
            if isinstance(e.op, ast.USub):
                return f"(-{x})"
            raise GenError(f"{f.where(e)}: unary operator of {ast.unparse(e)!r}")
        if isinstance(e, ast.BoolOp):
            op = " && " if isinstance(e.op, ast.And) else " || "
            return "(" + op.join(self.expr(f, v) for v in e.values) + ")"
        if isinstance(e, ast.Compare):
            ops = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==",
                   ast.NotEq: "!="}
            parts = []
            left = e.left
            for op, right in zip(e.ops, e.comparators, strict=True):
                if type(op) not in ops:
                    raise GenError(f"{f.where(e)}: comparison of {ast.unparse(e)!r}")
                parts.append(f"{self._operand(f, left, right)} {ops[type(op)]} "
                             f"{self._operand(f, right, left)}")
                left = right
            return "(" + " && ".join(parts) + ")" if len(parts) > 1 else f"({parts[0]})"
        if isinstance(e, ast.IfExp):
            return f"({self.expr(f, e.test)} ? {self.expr(f, e.body)} : {self.expr(f, e.orelse)})"
        if isinstance(e, ast.Subscript):
            return self.subscript(f, e)
        if isinstance(e, ast.Call):
            return self.call(f, e, outs=None)
        raise GenError(f"{f.where(e)}: cannot translate {ast.unparse(e)!r}")

    def _is_sqrt(self, f: Func, e: ast.expr) -> bool:
        """Whether ``e`` is ``np.sqrt(y)`` of an ``RF_REAL`` ``y``."""
        return (isinstance(e, ast.Call) and isinstance(e.func, ast.Attribute)
                and e.func.attr == "sqrt" and len(e.args) == 1
                and self._resolve(f, e.func) is np.sqrt
                and self._expr_type(f, e.args[0]) in (REAL, None))

    def _operand(self, f: Func, e: ast.expr, other: ast.expr) -> str:
        """An operand, with an explicit cast where a float32 meets an RF_REAL (no silent
        promotion, ``-Wdouble-promotion`` clean)."""
        s = self.expr(f, e)
        if self._expr_type(f, e) == F32 and self._expr_type(f, other) == REAL:
            return f"(RF_REAL){s}"
        return s

    def subscript(self, f: Func, e: ast.Subscript) -> str:
        if not isinstance(e.value, ast.Name) or e.value.id not in POINTERS:
            raise GenError(f"{f.where(e)}: only st[...], cf[...], out_q[i, j] are indexed")
        base = e.value.id
        if isinstance(e.slice, ast.Tuple):
            i, j = e.slice.elts
            return f"{base}[({self.expr(f, i)}) * {ROW_WIDTH[base]} + {self.expr(f, j)}]"
        if isinstance(e.slice, ast.Slice):
            raise GenError(f"{f.where(e)}: slices are not translated")
        return f"{base}[{self.expr(f, e.slice)}]"

    def call(self, f: Func, e: ast.Call, outs: list[str] | None) -> str:
        obj = self._resolve(f, e.func)
        fname = getattr(obj, "__name__", None)
        args = [self.expr(f, a) for a in e.args]
        if obj is abs:
            t = self._expr_type(f, e.args[0])
            return f"RF_FABS({args[0]})" if t in (REAL, F32) else f"abs({args[0]})"
        if obj is int:
            return f"((int){args[0]})"
        if obj is np.float32:
            return f"((float){args[0]})"
        if obj is np.int32:
            return f"((int32_t){args[0]})"
        if isinstance(e.func, ast.Attribute) and e.func.attr in NUMPY_FUNCS \
                and obj is getattr(np, e.func.attr, None):
            return f"{NUMPY_FUNCS[e.func.attr]}({args[0]})"
        if fname in INTRINSICS:
            return f"{INTRINSICS[fname][0]}({args[0]})"
        if fname == "switch":
            index = self._resolve(f, e.args[1])
            if index not in K.SPEC_SWITCHES:
                raise GenError(f"{f.where(e)}: switch() of a coefficient that is not in "
                               "kernel.SPEC_SWITCHES")
            return f"RF_SWITCH_{_coef_name(index)}(cf)"
        if fname in SWITCH_READS:
            return SWITCH_READS[fname]
        callee = self.funcs[fname]  # type: ignore[index]
        if isinstance(callee.ret, tuple):
            if outs is None:
                raise GenError(f"{f.where(e)}: a tuple result must be unpacked")
            args += outs
        return f"{self.cname(fname)}({', '.join(args)})"  # type: ignore[arg-type]

    def _ctype(self, t: Any) -> str:
        return C_TYPE[t]

    def signature(self, f: Func) -> str:
        params = []
        for p in f.params:
            if p in POINTERS:
                params.append(f"{POINTERS[p]}{p}")
            else:
                params.append(f"{self._ctype(f.ptypes[p])} {p}")
        if isinstance(f.ret, tuple):
            params += [f"{self._ctype(t)} *rf_out{i}" for i, t in enumerate(f.ret)]
            ret = "void"
        else:
            ret = "void" if f.ret is None else self._ctype(f.ret)
        return f"static RF_INLINE {ret} {self.cname(f.name)}({', '.join(params)})"

    def function(self, f: Func) -> str:
        out = [f"/* {f.where(f.tree).rsplit(' ', 1)[0]}: {self._doc(f)} */", self.signature(f), "{"]
        decls = [f"    {self._ctype(t)} {n} = 0;" for n, t in f.ltypes.items()
                 if n != "_" and t is not None]
        if "_" in f.ltypes or any(isinstance(n, ast.Name) and n.id == "_"
                                  for n in ast.walk(f.tree)):
            decls += ["    RF_REAL rf_unused = 0;", "    (void)rf_unused;"]
        out += decls
        body = [s for s in f.tree.body if not (isinstance(s, ast.Expr)
                                               and isinstance(s.value, ast.Constant))]
        for s in body:
            out += self.stmt(f, s, 1)
        out.append("}")
        return "\n".join(out)

    def _doc(self, f: Func) -> str:
        doc = ast.get_docstring(f.tree) or ""
        first = doc.strip().split("\n\n")[0].replace("\n", " ")
        return " ".join(first.split()).replace("*/", "* /")

    def _target(self, f: Func, t: ast.expr) -> str:
        if isinstance(t, ast.Name):
            return "rf_unused" if t.id == "_" else t.id
        if isinstance(t, ast.Subscript):
            return self.subscript(f, t)
        raise GenError(f"{f.where(t)}: cannot assign to {ast.unparse(t)!r}")

    def _key(self, t: ast.expr) -> str:
        return t.id if isinstance(t, ast.Name) else ast.unparse(t.value)  # type: ignore[attr-defined]

    def stmt(self, f: Func, s: ast.stmt, depth: int) -> list[str]:
        ind = "    " * depth
        if isinstance(s, ast.Assign):
            if len(s.targets) == 1 and isinstance(s.targets[0], ast.Tuple):
                return self._tuple_assign(f, s.targets[0].elts, s.value, ind)
            if isinstance(s.value, ast.Call) and isinstance(self._expr_type(f, s.value), tuple):
                raise GenError(f"{f.where(s)}: a tuple result must be unpacked")
            chain = " = ".join(self._target(f, t) for t in s.targets)
            return [f"{ind}{chain} = {self.expr(f, s.value)};"]
        if isinstance(s, ast.AugAssign):
            ops = {ast.Add: "+=", ast.Sub: "-=", ast.Mult: "*=", ast.BitOr: "|="}
            if type(s.op) not in ops:
                raise GenError(f"{f.where(s)}: augmented operator of {ast.unparse(s)!r}")
            return [f"{ind}{self._target(f, s.target)} {ops[type(s.op)]} {self.expr(f, s.value)};"]
        if isinstance(s, ast.If):
            lines = [f"{ind}if {self._cond(f, s.test)} {{"]
            for b in s.body:
                lines += self.stmt(f, b, depth + 1)
            orelse = s.orelse
            while len(orelse) == 1 and isinstance(orelse[0], ast.If):
                lines.append(f"{ind}}} else if {self._cond(f, orelse[0].test)} {{")
                for b in orelse[0].body:
                    lines += self.stmt(f, b, depth + 1)
                orelse = orelse[0].orelse
            if orelse:
                lines.append(f"{ind}}} else {{")
                for b in orelse:
                    lines += self.stmt(f, b, depth + 1)
            lines.append(f"{ind}}}")
            return lines
        if isinstance(s, ast.Return):
            if s.value is None:
                return [f"{ind}return;"]
            if isinstance(f.ret, tuple):
                return self._tuple_return(f, s.value, ind)
            return [f"{ind}return {self.expr(f, s.value)};"]
        if isinstance(s, ast.Expr) and isinstance(s.value, ast.Call):
            return [f"{ind}{self.call(f, s.value, outs=None)};"]
        if isinstance(s, ast.Pass):
            return [f"{ind};"]
        raise GenError(f"{f.where(s)}: cannot translate the statement {ast.unparse(s)!r}")

    def _cond(self, f: Func, e: ast.expr) -> str:
        c = self.expr(f, e)
        return c if c.startswith("(") and _balanced(c) else f"({c})"

    def _tuple_assign(self, f: Func, targets: list[ast.expr], value: ast.expr, ind: str) -> list[str]:
        if isinstance(value, ast.Call):
            outs = [f"&{self._target(f, t)}" for t in targets]
            return [f"{ind}{self.call(f, value, outs)};"]
        if not isinstance(value, ast.Tuple) or len(value.elts) != len(targets):
            raise GenError(f"{f.where(value)}: cannot unpack {ast.unparse(value)!r}")
        # parallel assignment: temporaries when a later value reads an earlier target
        keys = [self._key(t) for t in targets]
        reads = [{n.id for n in ast.walk(v) if isinstance(n, ast.Name)} for v in value.elts]
        clash = any(keys[i] in reads[j] for i in range(len(keys)) for j in range(i + 1, len(keys)))
        if not clash:
            return [f"{ind}{self._target(f, t)} = {self.expr(f, v)};"
                    for t, v in zip(targets, value.elts, strict=True)]
        lines = [f"{ind}{{"]
        for i, v in enumerate(value.elts):
            lines.append(f"{ind}    const {self._ctype(self._expr_type(f, v))} rf_t{i} = {self.expr(f, v)};")
        for i, t in enumerate(targets):
            lines.append(f"{ind}    {self._target(f, t)} = rf_t{i};")
        lines.append(f"{ind}}}")
        return lines

    def _tuple_return(self, f: Func, value: ast.expr, ind: str) -> list[str]:
        n = len(f.ret)
        if isinstance(value, ast.Call):
            return [f"{ind}{self.call(f, value, [f'rf_out{i}' for i in range(n)])};", f"{ind}return;"]
        if not isinstance(value, ast.Tuple) or len(value.elts) != n:
            raise GenError(f"{f.where(value)}: cannot return {ast.unparse(value)!r}")
        simple = all(isinstance(v, (ast.Name, ast.Constant)) or
                     (isinstance(v, ast.BinOp) and not any(isinstance(x, ast.Subscript)
                                                           for x in ast.walk(v)))
                     for v in value.elts) and "st" not in f.params
        if simple:  # no out-pointer can alias what the values read
            lines = [f"{ind}*rf_out{i} = {self.expr(f, v)};" for i, v in enumerate(value.elts)]
        else:
            lines = [f"{ind}{{"]
            for i, v in enumerate(value.elts):
                lines.append(f"{ind}    const {self._ctype(f.ret[i])} rf_t{i} = {self.expr(f, v)};")
            lines += [f"{ind}    *rf_out{i} = rf_t{i};" for i in range(n)]
            lines.append(f"{ind}}}")
        return [*lines, f"{ind}return;"]


def _balanced(c: str) -> bool:
    """Whether the outer parentheses of ``c`` enclose all of it."""
    depth = 0
    for i, ch in enumerate(c):
        depth += ch == "("
        depth -= ch == ")"
        if depth == 0 and i < len(c) - 1:
            return False
    return True


def float_literal(v: float) -> str:
    if math.isinf(v):
        return "RF_INF" if v > 0 else "(-RF_INF)"
    if math.isnan(v):
        return "RF_NAN"
    r = repr(float(v))
    if "e" not in r and "." not in r:
        r += ".0"
    return f"RF_R({r})"


def _constant_define(name: str, v: Any) -> str:
    if isinstance(v, float):
        return f"#define {name} {float_literal(v)}"
    return f"#define {name} {int(v)}"


def _enum(prefix: str, names: list[tuple[str, int]], comment: str) -> str:
    lines = [f"/* {comment} */", "enum {"]
    lines += [f"    RF_{n} = {v}," for n, v in names]
    lines.append("};")
    return "\n".join(lines)


def _module_ints(prefix: str) -> list[tuple[str, int]]:
    return sorted(((n, v) for n, v in vars(K).items() if n.startswith(prefix)
                   and isinstance(v, int) and not isinstance(v, bool)), key=lambda x: (x[1], x[0]))


def _frames_table() -> str:
    rows = []
    for fr in (Frame.ENU, Frame.NED, Frame.NWU):
        rot = np.asarray(frame_rotation(Frame.NWU, fr), dtype=float)
        yw, yz = _yaw_zero_rotor(fr)
        code = K.frame_code(rot)
        vals = ", ".join(float_literal(float(x)) for x in (*rot, yw, yz))
        rows.append(f"    {{ {vals}, {code} }}, /* RF_FRAME_{fr.name}: NWU to {fr.name} rotor, "
                    f"yaw-0 rotor, C_FRAME */")
    return "\n".join(rows)


def _params_value(name: str, v: Any) -> str:

    if v is None:
        return "-1.0"
    if isinstance(v, bool):
        return "1" if v else "0"
    if name == "gyro_rotor":
        return f"RF_ROTOR_{v.upper()}"
    if name == "inv_sqrt":
        return f"RF_ISQRT_{v.upper()}"
    if isinstance(v, (int, float)):
        return "INFINITY" if math.isinf(v) else repr(float(v))
    raise GenError(f"FilterParams.{name}: cannot write {v!r} in C")


def _params() -> tuple[str, str]:
    """The rf_params struct (the FilterParams fields) and its two constructors."""
    import dataclasses

    from rotorfusion.filters.params import FilterParams

    fields, lines = [], []
    default, paper = FilterParams(), FilterParams.paper()
    for fl in dataclasses.fields(FilterParams):
        v = getattr(default, fl.name)
        ctype = "int" if isinstance(v, (bool, str)) else "double"
        note = {"gyro_rotor": "RF_ROTOR_*", "inv_sqrt": "RF_ISQRT_*"}.get(fl.name, "")
        if "None" in str(fl.type):
            note = "negative: None"
        fields.append(f"    {ctype} {fl.name};" + (f" /* {note} */" if note else ""))
    for fname, obj in (("rf_params_default", default), ("rf_params_paper", paper),
                       ("rf_params_offline", FilterParams.offline_default())):
        lines.append(f"RF_API void {fname}(rf_params *params)\n{{")
        for fl in dataclasses.fields(FilterParams):
            lines.append(f"    params->{fl.name} = {_params_value(fl.name, getattr(obj, fl.name))};")
        lines.append("}\n")
    xmacro = ["/* the fields as an X-macro: X(type, name) for each, in order */",
              "#define RF_PARAMS_FIELDS(X) \\"]
    xmacro += [f"    X({'int' if isinstance(getattr(default, fl.name), (bool, str)) else 'double'}, "
               f"{fl.name}) \\" for fl in dataclasses.fields(FilterParams)]
    xmacro.append("")
    return "\n".join(fields), "\n".join(lines), "\n".join(xmacro)


def _coef_name(index: int) -> str:
    """``STATEFUL`` for ``kernel.C_STATEFUL``'s value, ..."""
    names = [n for n, v in vars(K).items() if n.startswith("C_") and v == index
             and isinstance(v, int)]
    if len(names) != 1:
        raise GenError(f"no single kernel.C_* name for coefficient {index}: {names}")
    return names[0][2:]


def preset_specs() -> dict[str, int]:
    """``kernel.spec_of`` of the presets' coefficients (their switches; the frame and the
    magnetometer do not change them)."""
    from rotorfusion.conventions import Frame as Fr
    from rotorfusion.filters.coefficients import coefficients as _coefficients
    from rotorfusion.filters.params import FilterParams

    presets = {"DEFAULT": FilterParams(), "PAPER": FilterParams.paper(),
               "OFFLINE": FilterParams.offline_default()}
    return {n: K.spec_of(_coefficients(p, Fr.ENU, True)) for n, p in presets.items()}


def _switches() -> str:
    """The switch macros of the kernels (``kernel.isqrt_of``, ``rotor_of``, ``switch``) and the
    presets' RF_SPEC values, from kernel.SPEC_*."""
    specs = preset_specs()
    lines = ["/* The structural switches of a configuration as the bits of one integer "
             "(kernel.SPEC_*;",
             " * rf_spec() gives those of a coefficient vector). Compile with -DRF_SPEC=<value> (e.g.",
             " * -DRF_SPEC=RF_SPEC_PAPER) for a build of the step for that one combination: the switches",
             " * are then compile-time constants and the code of every feature switched off disappears.",
             " * Such a build must only be given coefficients with rf_spec(coef) == RF_SPEC. */",
             f"#define RF_SPEC_ISQRT {K.SPEC_ISQRT} /* bits of the inverse square root (RF_ISQRT_*) */",
             f"#define RF_SPEC_ROTOR_SHIFT {K.SPEC_ROTOR_SHIFT} "
             "/* shift of the gyro rotor's bits (RF_ROTOR_*) */"]
    for index, bit in K.SPEC_SWITCHES.items():
        lines.append(f"#define RF_SPEC_{_coef_name(index)} {bit} /* RF_C_{_coef_name(index)} not 0 */")
    for name, v in specs.items():
        what = {"DEFAULT": "FilterParams()", "PAPER": "FilterParams.paper()",
                "OFFLINE": "FilterParams.offline_default()"}[name]
        lines.append(f"#define RF_SPEC_{name} {v} /* the switches of {what} */")
    return "\n".join(lines)


def _switch_macros() -> str:
    """The private switch macros of rotorfusion.c: constants with RF_SPEC, else reads of cf."""
    on = ["#define RF_ISQRT_OF(cf) ((int)((RF_SPEC) & RF_SPEC_ISQRT))",
          "#define RF_ROTOR_OF(cf) ((int)(((RF_SPEC) >> RF_SPEC_ROTOR_SHIFT) & 3))"]
    off = ["#define RF_ISQRT_OF(cf) ((int)(cf)[RF_C_ISQRT])",
           "#define RF_ROTOR_OF(cf) ((int)(cf)[RF_C_ROTOR])"]
    for index in K.SPEC_SWITCHES:
        n = _coef_name(index)
        on.append(f"#define RF_SWITCH_{n}(cf) (((RF_SPEC) & RF_SPEC_{n}) != 0)")
        off.append(f"#define RF_SWITCH_{n}(cf) ((cf)[RF_C_{n}] != 0)")
    return "\n".join(["#if defined(RF_SPEC) && (RF_SPEC) >= 0", *on, "#else", *off, "#endif"])


def _spec_function() -> str:
    """rf_spec(): kernel.spec_of in C."""
    body = ["RF_API int rf_spec(const rf_coef *coef)", "{",
            "    int spec = (int)coef->c[RF_C_ISQRT] | ((int)coef->c[RF_C_ROTOR] << RF_SPEC_ROTOR_SHIFT);"]
    for index in K.SPEC_SWITCHES:
        n = _coef_name(index)
        body.append(f"    spec |= coef->c[RF_C_{n}] != RF_R(0.0) ? RF_SPEC_{n} : 0;")
    body += ["    return spec;", "}"]
    return "\n".join(body)


def generate() -> dict[str, str]:
    """The text of ``rotorfusion.h`` and ``rotorfusion.c`` from the current kernel."""
    tr = Translator()
    tr.infer()
    bodies = "\n\n".join(tr.function(tr.funcs[n]) for n in tr.order)
    private = {n: v for n, v in tr.consts.items()
               if not any(n.startswith(f"RF_{p}") for p in ("S_", "C_", "FLAG_", "NSTATE", "NCOEF"))}
    consts = "\n".join(_constant_define(n, v) for n, v in sorted(private.items()))
    public = "\n\n".join([
        f"#define RF_NSTATE {K.NSTATE} /* entries of the state */\n"
        f"#define RF_NCOEF {K.NCOEF} /* entries of the coefficients */",
        _enum("S_", [(n, v) for n, v in _module_ints("S_") if n != "S_"],
              "state entries (rf_state.s[RF_S_*]), as filters/kernel.py S_*"),
        _enum("C_", _module_ints("C_"), "coefficient entries (rf_coef.c[RF_C_*]), as kernel.py C_*"),
        _enum("FLAG_", _module_ints("FLAG_"), "per-sample flags returned by rf_step, as kernel.py"),
        "\n".join([f"#define RF_FLAGS_INVALID {K.FLAGS_INVALID}",
                   f"#define RF_ROTOR_FIRST {K.ROTOR_FIRST}",
                   f"#define RF_ROTOR_THIRD {K.ROTOR_THIRD}",
                   f"#define RF_ROTOR_EXACT {K.ROTOR_EXACT}",
                   f"#define RF_ISQRT_EXACT {_scalar.ISQRT_EXACT}",
                   f"#define RF_ISQRT_QUAKE {_scalar.ISQRT_QUAKE}",
                   f"#define RF_ISQRT_MOROZ {_scalar.ISQRT_MOROZ}"]),
        "/* layout of the Python streaming filter's buffer (rotorfusion.RotorFilter), kernel.py B_* */\n"
        + "\n".join(f"#define RF_{n} {getattr(K, n)}" for n in
                    ("B_STATE", "B_CF_MAG", "B_CF_NOMAG", "B_DT", "B_K", "B_NOMAG", "B_FLAGS",
                     "B_ROW", "NBUF", "BLOCK", "UPDATE_FULL")),
        _switches(),
    ])
    header = (TEMPLATES / "rotorfusion.h.in").read_text()
    source = (TEMPLATES / "rotorfusion.c.in").read_text()
    banner = ("/* GENERATED by tools/gen_c.py from src/rotorfusion/filters/kernel.py and the kernels "
              "it calls.\n * Do not edit: edit the Python kernel (or tools/c_templates/) and run "
              "`make csrc`. */\n")
    fields, ctors, xmacro = _params()
    header = (banner + header.replace("@PUBLIC_CONSTANTS@", public)
              .replace("@PARAMS_FIELDS@", fields).replace("@PARAMS_XMACRO@", xmacro)
              .replace("@STATE_F@", str(4 * K.NSTATE)).replace("@COEF_F@", str(4 * K.NCOEF))
              .replace("@STATE_D@", str(8 * K.NSTATE)).replace("@COEF_D@", str(8 * K.NCOEF)))
    source = (banner + source.replace("@PRIVATE_CONSTANTS@", consts)
              .replace("@KERNEL_FUNCTIONS@", bodies).replace("@FRAMES@", _frames_table())
              .replace("@PARAMS_FUNCTIONS@", ctors).replace("@SWITCH_MACROS@", _switch_macros())
              .replace("@SPEC_FUNCTION@", _spec_function()))
    return {"rotorfusion.h": header, "rotorfusion.c": source}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="only compare with csrc/")
    ap.add_argument("--out", type=Path, default=CSRC)
    args = ap.parse_args(argv)
    files = generate()
    stale = [n for n, text in files.items()
             if not (args.out / n).exists() or (args.out / n).read_text() != text]
    if args.check:
        for n in stale:
            print(f"{args.out / n} differs from what tools/gen_c.py generates: run `make csrc`")
        return 1 if stale else 0
    args.out.mkdir(parents=True, exist_ok=True)
    for n, text in files.items():
        (args.out / n).write_text(text)
    print(f"wrote {', '.join(str(args.out / n) for n in files)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

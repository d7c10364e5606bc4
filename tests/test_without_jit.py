"""numba is optional: the package imports and runs without it, and without the C engine.

Each check that removes numba or the C extensions runs in a fresh interpreter, where
``sys.modules[name] = None`` makes ``import name`` fail as on a machine without it.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rotorfusion as rf
from rotorfusion import _jit

FILTERS = Path(rf.__file__).parent / "filters"

# the arrays a child process computes, written to an npz; the parent computes them again
RUN = """
import json, sys, warnings
for name in {blocked!r}:
    sys.modules[name] = None
import numpy as np
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    import rotorfusion as rf
    from tests_inputs import inputs
    out = inputs(rf)
    out["numba_loaded"] = np.array(sys.modules.get("numba") is not None)
np.savez({path!r}, **out)
print(json.dumps([f"{{w.category.__name__}}: {{w.message}}" for w in caught]))
"""

INPUTS = '''
import numpy as np


def inputs(rf):
    """Short runs through every front end and every kernel called from Python."""
    rng = np.random.default_rng(7)
    n = 400
    g = rng.normal(0.0, 0.5, (n, 3))
    a = rng.normal(0.0, 0.5, (n, 3)) + [0.0, 0.0, 9.81]
    m = rng.normal(0.0, 1.0, (n, 3)) + [20.0, 0.0, -40.0]
    g[50, 1] = np.nan
    a[60] = 0.0
    m[70] = np.inf
    generic = rf.FilterParams(acc_lp_tau=0.0, bias_tau_motion=15.0, rest_min_s=0.2,
                              hard_iron_tau=5.0)
    out = {}
    for name, params in (("default", rf.FilterParams()), ("generic", generic)):
        res = rf.fuse(g, a, m, rate=100.0, params=params)
        out[name + "_quat"], out[name + "_flags"], out[name + "_bias"] = res.quat, res.flags, res.bias
    out["six_axis"] = rf.fuse(g, a, None, rate=100.0).quat
    out["offline"] = rf.fuse(g, a, m, rate=100.0, offline=True).quat
    out["float32"] = rf.fuse(g, a, m, rate=100.0, dtype=np.float32).quat
    out["stack"] = rf.fuse(np.stack([g, g[::-1]]), np.stack([a, a]), np.stack([m, m]),
                           rate=100.0).quat
    f = rf.RotorFilter(rate=100.0)
    out["update"] = np.array([f.update(x, list(y), z) for x, y, z in zip(g, a, m)])
    out["dcm"] = rf.vectors.dcm(a, m)
    out["stateful"] = rf.stateful.make_stateful(out["dcm"])
    out["inv_sqrt"] = rf.fastmath.inv_sqrt(np.linspace(0.1, 10.0, 7))
    return out
'''


def _child(tmp_path: Path, blocked: tuple[str, ...]) -> tuple[dict[str, np.ndarray], list[str]]:
    (tmp_path / "tests_inputs.py").write_text(INPUTS)
    path = tmp_path / "out.npz"
    code = RUN.format(blocked=blocked, path=str(path))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    with np.load(path) as data:
        return dict(data), json.loads(proc.stdout)


def _here(tmp_path: Path) -> dict[str, np.ndarray]:
    sys.path.insert(0, str(tmp_path))
    try:
        import tests_inputs
    finally:
        sys.path.remove(str(tmp_path))
    return tests_inputs.inputs(rf)  # type: ignore[no-any-return]


@pytest.mark.skipif(rf.filters.engine.engine is None, reason="the C engine was not built")
def test_without_numba_and_c_engine_fuse_equals_the_c_engine_with_one_warning(tmp_path):
    """Neither numba nor the C extensions: every front end runs as the pure-Python twin, with
    one warning, and gives the C engine's results (to the bit where the C engine runs its
    generic build, to rounding where its preset build fuses multiply-adds)."""
    py, warned = _child(tmp_path, ("numba", "rotorfusion._engine", "rotorfusion._fastupdate"))
    assert len(warned) == 1, warned
    assert warned[0].startswith("RuntimeWarning: rotorfusion: neither the C engine")
    assert "rotorfusion[jit]" in warned[0]
    assert not py.pop("numba_loaded")
    c = _here(tmp_path)
    assert sorted(c) == sorted(py)
    for name in ("generic_quat", "generic_flags", "generic_bias", "default_flags"):
        np.testing.assert_array_equal(py[name], c[name], err_msg=name)
    for name in ("default_quat", "default_bias", "six_axis", "offline", "stack", "update"):
        np.testing.assert_allclose(py[name], c[name], rtol=0, atol=1e-12, err_msg=name)
    # float32: the twin keeps float32 arrays but its Python-float constants are float64
    np.testing.assert_allclose(py["float32"], c["float32"], rtol=0, atol=1e-5)
    for name in ("dcm", "stateful", "inv_sqrt"):
        np.testing.assert_allclose(py[name], c[name], rtol=0, atol=1e-15, err_msg=name)
    assert np.isfinite(py["default_quat"][-1]).all()


@pytest.mark.skipif(rf.filters.engine.engine is None, reason="the C engine was not built")
def test_without_numba_the_c_engine_runs_everything_with_one_warning(tmp_path):
    """numba missing, the C engine built: ``fuse`` and ``update`` on C, bit for bit; the other
    kernels (vectors.dcm, make_stateful, fastmath) as Python, with one warning in all."""
    py, warned = _child(tmp_path, ("numba",))
    assert len(warned) == 1, warned
    assert "numba cannot be imported" in warned[0]
    assert "rotorfusion[jit]" in warned[0]
    assert not py.pop("numba_loaded")
    c = _here(tmp_path)
    for name in ("default_quat", "generic_quat", "six_axis", "offline", "float32", "stack",
                 "update", "default_flags"):
        np.testing.assert_array_equal(py[name], c[name], err_msg=name)
    for name in ("dcm", "stateful", "inv_sqrt"):
        np.testing.assert_allclose(py[name], c[name], rtol=0, atol=1e-15, err_msg=name)


def test_import_and_first_fuse_do_not_import_numba():
    code = ("import sys, numpy as np, rotorfusion as rf\n"
            "rf.fuse(np.zeros((5, 3)), np.tile([0.0, 0.0, 9.8], (5, 1)), rate=100.0)\n"
            "rf.RotorFilter(rate=100.0).update([0.0, 0.0, 0.1], [0.0, 0.0, 9.8])\n"
            "print(int(rf.filters.engine.engine is not None), int('numba' in sys.modules))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, check=True)
    with_c, numba_loaded = proc.stdout.split()
    if with_c == "1":  # with the C engine nothing needs numba
        assert numba_loaded == "0"


def test_compiled_builds_without_numba_raise_naming_the_extra():
    code = ("import sys; sys.modules['numba'] = None\n"
            "import numpy as np\n"
            "from rotorfusion import _jit\n"
            "from rotorfusion.filters import kernel as K\n"
            "try:\n"
            "    _jit.specialize(K.run, np.float32)\n"
            "except ImportError as exc:\n"
            "    print(exc)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=600, check=True)
    assert "needs numba" in proc.stdout
    assert "pip install 'rotorfusion[jit]'" in proc.stdout


def test_kernels_keep_their_python_source():
    """The generator and the twin read ``py_func``; calling a kernel compiles it lazily."""
    from rotorfusion.filters import kernel as K

    assert isinstance(K.step, _jit.Kernel)
    assert K.step.py_func.__name__ == "step"
    assert K.step.__doc__ == K.step.py_func.__doc__
    assert not hasattr(rf._scalar._f32_bits, "py_func")  # an intrinsic: known by name to gen_c
    twin = _jit.rebuild(K.run_many)
    assert twin.__globals__["numba"].prange is range  # the stand-in, in plain Python


def _imports_within_filters(path: Path) -> set[str]:
    """The modules of rotorfusion.filters that ``path`` imports (relative imports only)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module is None:
                out.update(alias.name for alias in node.names)
            else:
                out.add(node.module.split(".")[0])
    return out


def test_filters_import_graph_has_no_cycles():
    """params → coefficients → engine → front ends: every import points one way."""
    modules = {p.stem for p in FILTERS.glob("*.py")} - {"__init__"}
    assert {"params", "coefficients", "engine", "batch", "stream", "offline"} <= modules
    graph = {m: _imports_within_filters(FILTERS / f"{m}.py") & modules for m in modules}
    for front in ("batch", "stream", "offline"):
        assert "engine" in graph[front], front
    assert not graph["params"] & {"coefficients", "engine", "batch", "stream", "offline"}
    state: dict[str, int] = {}  # 1 on the path, 2 done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for dep in sorted(graph[m]):
            assert state.get(dep) != 1, f"import cycle: {' -> '.join([*path, m, dep])}"
            if dep not in state:
                visit(dep, [*path, m])
        state[m] = 2

    for m in sorted(modules):
        if m not in state:
            visit(m, [])
    assert graph["params"] <= {"kernel"}
    for front_end in ("batch", "stream", "offline"):
        assert "engine" in graph[front_end]
    assert not graph["engine"] & {"batch", "stream", "offline"}

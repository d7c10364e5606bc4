"""Start-up: a fresh process to the first ``fuse`` result, and what ``import rotorfusion`` loads.

For each source tree measured (this checkout, and optionally a baseline checkout given with
``--baseline SRC``, e.g. an export of ``main``'s ``src/`` with the built extensions copied in),
it starts ``--repeats`` fresh interpreters, alternating between the trees so that both see the
same load, each of which imports rotorfusion and runs ``fuse`` on 1,000 simulated samples
(9-axis, default parameters). It reports the medians of

* the whole process (interpreter start to exit, as a shell would see it), and
* inside the process, from before ``import rotorfusion`` to the first result;

whether numba was imported; and the largest cumulative entries of ``python -X importtime -c
"import rotorfusion"`` (median over the runs). The machine is shared: quote medians.

    python benchmarks/startup.py                       # writes benchmarks/results/startup.md
    python benchmarks/startup.py --baseline /tmp/main/src --repeats 9
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results" / "startup.md"

FIRST_FUSE = """
import time
t0 = time.perf_counter()
import numpy as np
import rotorfusion as rf
rng = np.random.default_rng(0)
n = 1000
g = rng.normal(0.0, 0.3, (n, 3))
a = rng.normal(0.0, 0.3, (n, 3)) + [0.0, 0.0, 9.81]
m = rng.normal(0.0, 0.3, (n, 3)) + [20.0, 0.0, -40.0]
q = rf.fuse(g, a, m, rate=100.0).quat
t1 = time.perf_counter()
import sys
print(t1 - t0, int("numba" in sys.modules), q.shape[0])
"""


#: ``fuse`` per sample on the pure-Python twin: neither the C engine nor numba importable.
PYTHON_FALLBACK = """
import sys
for name in ("numba", "rotorfusion._engine", "rotorfusion._fastupdate"):
    sys.modules[name] = None
import time, warnings
warnings.simplefilter("ignore")
import numpy as np
import rotorfusion as rf
rng = np.random.default_rng(0)
n = 2000
g = rng.normal(0.0, 0.3, (n, 3))
a = rng.normal(0.0, 0.3, (n, 3)) + [0.0, 0.0, 9.81]
m = rng.normal(0.0, 0.3, (n, 3)) + [20.0, 0.0, -40.0]
rf.fuse(g[:10], a[:10], m[:10], rate=100.0)
t0 = time.perf_counter()
rf.fuse(g, a, m, rate=100.0)
print((time.perf_counter() - t0) / n)
"""


def _env(src: str | None) -> dict[str, str]:
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = src
    return env


def _first_fuse(src: str | None) -> tuple[float, float, bool]:
    """(process wall time, in-process import-to-result time, numba imported) of one run."""
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", FIRST_FUSE], capture_output=True, text=True,
                         check=True, env=_env(src), cwd="/")
    wall = time.perf_counter() - t
    inner, numba, rows = out.stdout.split()
    assert int(rows) == 1000
    return wall, float(inner), numba == "1"


def _importtime(src: str | None) -> dict[str, int]:
    """Cumulative µs per module of one ``python -X importtime -c "import rotorfusion"``."""
    out = subprocess.run([sys.executable, "-X", "importtime", "-c", "import rotorfusion"],
                         capture_output=True, text=True, check=True, env=_env(src), cwd="/")
    cum: dict[str, int] = {}
    for line in out.stderr.splitlines():
        if not line.startswith("import time:") or "cumulative" in line:
            continue
        _self_us, cum_us, name = line[len("import time:"):].split("|")
        cum[name.strip()] = int(cum_us)
    return cum


def python_fallback_us(src: str | None, repeats: int = 3) -> float:
    """Median µs per sample of ``fuse`` (defaults, 9-axis) on the pure-Python twin."""
    times = [float(subprocess.run([sys.executable, "-c", PYTHON_FALLBACK], capture_output=True,
                                  text=True, check=True, env=_env(src), cwd="/").stdout)
             for _ in range(repeats)]
    return statistics.median(times) * 1e6


def measure(trees: dict[str, str | None], repeats: int) -> dict[str, dict[str, object]]:
    runs: dict[str, list[tuple[float, float, bool]]] = defaultdict(list)
    imports: dict[str, list[dict[str, int]]] = defaultdict(list)
    for _ in range(repeats):
        for label, src in trees.items():  # interleaved: both trees see the same load
            runs[label].append(_first_fuse(src))
            imports[label].append(_importtime(src))
    out: dict[str, dict[str, object]] = {}
    for label in trees:
        names = set().union(*imports[label])
        med = {n: statistics.median(d.get(n, 0) for d in imports[label]) for n in names}
        out[label] = {
            "wall": statistics.median(r[0] for r in runs[label]),
            "wall_all": [r[0] for r in runs[label]],
            "inner": statistics.median(r[1] for r in runs[label]),
            "numba": any(r[2] for r in runs[label]),
            "imports": med,
        }
    return out


def _top(imports: dict[str, float], k: int) -> list[tuple[str, float]]:
    """The ``k`` largest cumulative entries, not counting rotorfusion's own nesting twice:
    third-party top-level packages and rotorfusion's modules."""
    rows = [(n, v) for n, v in imports.items() if "." not in n or n.startswith("rotorfusion")]
    return sorted(rows, key=lambda r: -r[1])[:k]


def report(res: dict[str, dict[str, object]], repeats: int, cmd: str, fallback_us: float) -> str:
    lines = ["# Start-up: a fresh process to the first `fuse`", "",
             f"`{cmd}` on {platform.node() or 'this machine'} ({os.cpu_count()} CPUs, shared), "
             f"Python {platform.python_version()}; median of {repeats} fresh processes per tree, "
             "the trees alternating. `fuse` of 1,000 simulated 9-axis samples, default "
             "parameters, C engine.", "",
             "| tree | process wall, s | import → first result, s | numba imported |",
             "|---|---:|---:|---|"]
    for label, r in res.items():
        lines.append(f"| {label} | {r['wall']:.3f} | {r['inner']:.3f} | "
                     f"{'yes' if r['numba'] else 'no'} |")
    lines += ["", "All process wall times, s: " + "; ".join(
        f"{label}: " + ", ".join(f"{x:.2f}" for x in r["wall_all"])  # type: ignore[attr-defined]
        for label, r in res.items()), "",
        "Where neither the C engine nor numba can be imported (both blocked in the process), "
        f"`fuse` runs the kernel's pure-Python twin: **{fallback_us:.0f} µs per sample** "
        "(defaults, 9-axis, 2,000 samples, median of 3 processes; this checkout).", ""]
    for label, r in res.items():
        imports = r["imports"]
        lines += [f"## `python -X importtime -c \"import rotorfusion\"`, {label}: largest "
                  "cumulative entries (median ms)", "", "| module | ms |", "|---|---:|"]
        lines += [f"| {n} | {v / 1000:.1f} |" for n, v in _top(imports, 12)]  # type: ignore[arg-type]
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--baseline", help="a src/ folder to measure beside this checkout")
    ap.add_argument("--baseline-label", default="baseline")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()
    trees: dict[str, str | None] = {}
    if args.baseline:
        trees[args.baseline_label] = str(Path(args.baseline).resolve())
    trees["this checkout"] = str(ROOT / "src")
    res = measure(trees, args.repeats)
    cmd = "python benchmarks/startup.py " + " ".join(sys.argv[1:])
    text = report(res, args.repeats, cmd.strip(), python_fallback_us(trees["this checkout"]))
    args.out.write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()

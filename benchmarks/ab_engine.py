"""A/B of ``fuse``'s speed: this checkout's build against another build of the package.

Run from the repository root::

    .venv/bin/python benchmarks/ab_engine.py OTHER [--pairs 7] [--broad DIR]

``OTHER`` is a folder holding another build's ``rotorfusion`` package, e.g. an older commit's
wheel unpacked::

    git worktree add /tmp/old REV
    .venv/bin/pip wheel --no-deps -w /tmp/wheel /tmp/old
    python -m zipfile -e /tmp/wheel/rotorfusion-*.whl /tmp/other

Each pair runs two fresh processes in turn, ``OTHER`` first (imported first on ``PYTHONPATH``)
and then this checkout, and each process times ``fuse`` on BROAD trial
``02_undisturbed_slow_rotation_B`` for the defaults, the paper preset and float32: the minimum of
15 calls after a warm-up, ns per sample, with glibc's mmap threshold raised as in
``speed.py`` so that both builds reuse heap memory. Separate processes, so compare within a
pair; the machine's load moves whole pairs. Prints one line per process and the range per build.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BROAD_DIR = ROOT.parent / "shared" / "data" / "broad"
TRIAL = "02_undisturbed_slow_rotation_B.hdf5"
CASES = ("default", "paper", "float32")

CHILD = f"""
import ctypes, sys, time
import numpy as np
try:
    libc = ctypes.CDLL("libc.so.6"); libc.mallopt(-1, 1 << 30); libc.mallopt(-3, 32 << 20)
except OSError:
    pass
import rotorfusion as rf
from rotorfusion.io.broad import load_broad
rec = load_broad(sys.argv[1])
out = [rf.__file__]
for name in {CASES!r}:
    p = rf.FilterParams.paper(tau=2.0) if name == "paper" else rf.FilterParams()
    dt = np.float32 if name == "float32" else np.float64
    g, a, m = (x.astype(dt) for x in (rec.gyr, rec.acc, rec.mag))
    kw = {{"dtype": np.float32}} if name == "float32" else {{}}
    rf.fuse(g, a, m, rate=rec.rate, params=p, **kw)
    best = float("inf")
    for _ in range(15):
        t0 = time.perf_counter()
        rf.fuse(g, a, m, rate=rec.rate, params=p, **kw)
        best = min(best, time.perf_counter() - t0)
    out.append(f"{{best / len(g) * 1e9:.1f}}")
print(" ".join(out))
"""


def run(path: Path | None, trial: Path) -> tuple[str, list[float]]:
    env = dict(os.environ)
    if path is not None:
        env["PYTHONPATH"] = str(path) + os.pathsep + env.get("PYTHONPATH", "")
    line = subprocess.run([sys.executable, "-c", CHILD, str(trial)], env=env, check=True,
                          capture_output=True, text=True).stdout.split()
    return line[0], [float(v) for v in line[1:]]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("other", type=Path, help="a folder holding another build's rotorfusion")
    ap.add_argument("--pairs", type=int, default=7)
    ap.add_argument("--broad", type=Path, default=BROAD_DIR)
    args = ap.parse_args(argv)
    if not (args.other / "rotorfusion" / "__init__.py").is_file():
        ap.error(f"{args.other} holds no rotorfusion package")
    trial = args.broad / TRIAL
    if not trial.is_file():
        print(f"BROAD trial not found: {trial}", file=sys.stderr)
        return 1
    seen: dict[str, list[list[float]]] = {"other": [], "this": []}
    for _ in range(args.pairs):
        for name, path in (("other", args.other), ("this", None)):
            where, ns = run(path, trial)
            if name == "other" and not where.startswith(str(args.other.resolve())):
                print(f"the other build was not imported (got {where})", file=sys.stderr)
                return 1
            seen[name].append(ns)
            print(f"{name:5s} " + "  ".join(f"{c} {v:7.1f}" for c, v in zip(CASES, ns, strict=True)))
    for name, rows in seen.items():
        print(f"{name:5s} range: " + "  ".join(
            f"{c} {min(r[i] for r in rows):.1f}–{max(r[i] for r in rows):.1f}"
            for i, c in enumerate(CASES)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

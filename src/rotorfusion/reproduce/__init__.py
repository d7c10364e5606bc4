"""``rotorfusion reproduce``: regenerate the paper's results, claim by claim.

:func:`run` recomputes every experiment of Kusaka & Tanaka (2022) that the library covers
(:mod:`~rotorfusion.reproduce.experiments`), measures the operation counts of Tables 1–2 on the
library's own kernels (:mod:`~rotorfusion.reproduce.tables`), draws the figures
(:mod:`~rotorfusion.reproduce.figures`, needs matplotlib) and writes ``report.md``
(:mod:`~rotorfusion.reproduce.report`) and ``results.json`` into one folder.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any, TypedDict

__all__ = ["SIZES", "add_parser", "compute", "run"]

class _Size(TypedDict):
    rotor_n: int
    arccos_n: int
    sweep_n: int
    heading_n: int
    gyro_duration_s: float


#: Problem sizes: the full run, and the quick one of the tests.
SIZES: dict[str, _Size] = {
    "full": {"rotor_n": 1441, "arccos_n": 20001, "sweep_n": 1441, "heading_n": 361,
             "gyro_duration_s": 60.0},
    "quick": {"rotor_n": 181, "arccos_n": 2001, "sweep_n": 241, "heading_n": 73,
              "gyro_duration_s": 5.0},
}


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if hasattr(x, "item"):  # numpy scalars
        return _jsonable(x.item())
    return x


def compute(quick: bool = False) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run every experiment; return ``(objects, results)``.

    ``objects`` holds the experiment results with their arrays (for the figures); ``results``
    the JSON-serialisable numbers (for the report), as they are written to ``results.json``.
    """
    from . import experiments as E
    from .tables import operation_tables

    size = SIZES["quick" if quick else "full"]
    objects: dict[str, Any] = {
        "rotors": E.rotor_continuity(size["rotor_n"]),
        "arccos": E.fast_arccos(size["arccos_n"]),
        "sweep": E.section31_sweep(size["sweep_n"], size["heading_n"]),
        "hand": E.hand_run(),
        "gyro_order": E.gyro_update_order(size["gyro_duration_s"]),
    }
    results = {name: obj.metrics for name, obj in objects.items()}
    results["hand_alpha_search"] = objects["hand"].search
    results["opcount"] = operation_tables()
    results["quick"] = bool(quick)
    results["sizes"] = size
    return objects, json.loads(json.dumps(_jsonable(results)))


def run(out: str | Path, *, quick: bool = False, command: str | None = None) -> dict[str, Any]:
    """Regenerate the paper's results into the folder ``out``.

    Parameters
    ----------
    out : str or Path
        Output folder (created if needed): the PNG figures, ``report.md`` and ``results.json``.
    quick : bool
        Smaller sweeps and a shorter random motion (for tests); the same experiments.
    command : str, optional
        The command line to print in the report.

    Returns
    -------
    dict
        The results written to ``results.json``, with ``figures`` (key → file name) and
        ``elapsed_s`` (wall time of the run, s).

    Raises
    ------
    ImportError
        If matplotlib is not installed.
    ValueError
        If ``out`` exists and is not a folder.
    """
    import matplotlib  # noqa: F401  (fail early, before the work)

    from .. import __version__
    from .figures import draw_all
    from .report import render

    start = time.perf_counter()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out must be a folder, but {out} is a file")
    out.mkdir(parents=True, exist_ok=True)
    objects, results = compute(quick)
    names = draw_all(objects, out)
    from .figures import FIGURE_FILES

    figures = {k: v for k, v in FIGURE_FILES.items() if v in names}
    results["figures"] = figures
    results["version"] = __version__
    results["command"] = command or f"rotorfusion reproduce --out {out}{' --quick' if quick else ''}"
    results["elapsed_s"] = time.perf_counter() - start
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    (out / "report.md").write_text(render(results, figures), encoding="utf-8")
    return results


def _main(args: argparse.Namespace) -> int:
    from ..errors import CliError

    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise CliError("reproduce needs matplotlib: pip install 'rotorfusion[plot]'") from None
    try:
        res = run(args.out, quick=args.quick)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    print(f"wrote report.md, results.json and {len(res['figures'])} figures to {args.out} "
          f"in {res['elapsed_s']:.1f} s")
    return 0


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``rotorfusion reproduce [--out DIR] [--quick]``."""
    p = subparsers.add_parser(
        "reproduce", help="regenerate the paper's figures and tables, with a report",
        description="Regenerate the results of Kusaka & Tanaka (2022) claim by claim: PNG "
                    "figures, report.md (paper value, measured value, verdict) and results.json.")
    p.add_argument("--out", default="reproduction", metavar="DIR",
                   help="output folder (default: reproduction)")
    p.add_argument("--quick", action="store_true",
                   help="smaller problem sizes (seconds; for tests)")
    p.set_defaults(func=_main)
    return p

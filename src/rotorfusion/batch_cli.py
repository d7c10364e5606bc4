"""The ``rotorfusion batch`` command: many recordings into a folder of orientations and a manifest.

``batch INPUTS… --out-dir DIR`` takes files, folders and glob patterns (every format ``run``
reads) and the options of ``run``; see :func:`rotorfusion.batch.run_many`. Exit status 0 when every
input is done (now or in an earlier run), 1 when some failed (the manifest says why), 2 for a
usage error.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from .errors import CliError

__all__ = ["add_parser"]


def add_parser(subparsers: Any) -> None:
    """Add the ``batch`` sub-command to the ``rotorfusion`` parser."""
    from .run_cli import _add_common

    p = subparsers.add_parser(
        "batch", help="orientations of many recordings (files, folders, globs), resumable, on Dask",
        description="Fuse many recordings into OUT-DIR (names mirrored, + _orientation), with a "
                    "manifest.csv of every input's status. Complete outputs of an earlier run "
                    "are skipped; a bad file is reported and never stops the others.")
    p.add_argument("inputs", metavar="INPUT", nargs="+",
                   help="recording files, folders of them (searched recursively; a folder with "
                        "Gyroscope.csv is one per-sensor recording) or glob patterns ('logs/*.csv')")
    p.add_argument("--out-dir", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--format", choices=("csv", "parquet", "npz"), default="csv",
                   help="output format (default csv)")
    p.add_argument("-j", "--jobs", type=int, default=1, metavar="N",
                   help="worker processes on this machine (a process pool; default 1: this "
                        "process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on an existing dask.distributed cluster, e.g. tcp://HOST:8786")
    p.add_argument("--force", action="store_true", help="redo outputs that are already complete")
    _add_common(p, with_ref=True, offline=True)
    p.add_argument("--offline", action="store_true",
                   help="non-causal processing of each whole recording (fuse(offline=True))")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(func=_batch)


def options_from_args(args: argparse.Namespace) -> Any:
    """The :class:`~rotorfusion.pipeline.RunOptions` of parsed ``run``/``batch`` arguments."""
    from .pipeline import RunOptions
    from .run_cli import _params, _reader_options

    return RunOptions(reader=_reader_options(args), params=_params(args, offline=args.offline),
                      frame=args.frame, offline=args.offline, euler=args.euler)


def _batch(args: argparse.Namespace) -> int:
    from .batch import run_many

    if args.jobs < 1:
        raise CliError(f"--jobs must be at least 1, got {args.jobs}")
    if args.scheduler is not None:
        import importlib.util

        if importlib.util.find_spec("distributed") is None:
            raise CliError("--scheduler needs Dask: pip install 'rotorfusion[batch]'")
    options = options_from_args(args)
    try:
        report = run_many(args.inputs, args.out_dir, options, suffix=f".{args.format}",
                          jobs=args.jobs, scheduler=args.scheduler, force=args.force,
                          progress=not args.quiet)
    except FileNotFoundError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"{args.out_dir}: {exc.strerror or exc}") from None
    if not args.quiet:
        done, skipped, failed = (report.count(s) for s in ("done", "skipped", "failed"))
        rate = report.rows / report.seconds if report.seconds > 0 else 0.0
        print(f"rotorfusion: {len(report.results)} inputs: {done} done, {skipped} already complete, "
              f"{failed} failed; {report.rows:,} rows in {report.seconds:.1f} s "
              f"({rate:,.0f} rows/s); manifest {report.manifest}", file=sys.stderr)
        for r in report.results:
            if r.status == "failed":
                print(f"rotorfusion: failed: {r.input}: {r.reason}", file=sys.stderr)
    return 0 if report.ok else 1

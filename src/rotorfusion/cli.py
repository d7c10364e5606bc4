"""The ``rotorfusion`` command line.

Each sub-command lives in its own module, which provides ``add_parser(subparsers)``; the parser
it adds sets ``func``, called with the parsed arguments and returning the exit status. Only the
module of the command that runs is imported (``rotorfusion run`` does not load the evaluation and
the peer filters); ``--help`` and a mistyped command import them all. Errors
that the user can fix are :class:`~rotorfusion.errors.CliError` (a leaf module, so the
sub-commands import it without importing this one): one clear line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
from collections.abc import Sequence
from types import ModuleType

from .errors import CliError

__all__ = ["CliError", "main", "script"]


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser with every sub-command, or with ``command``'s module's only."""
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="rotorfusion",
        description="Orientation from IMU/MARG recordings with the stateful rotor filter.",
    )
    parser.add_argument("--version", action="version", version=f"rotorfusion {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    names = dict.fromkeys(_COMMANDS.values()) if command is None else (_COMMANDS[command],)
    for name in names:
        _command_module(name).add_parser(sub)
    return parser


#: sub-command → the module that adds it (``add_parser(subparsers)``), in the order of --help
_COMMANDS = {"evaluate": "evaluation", "run": "run_cli", "stream": "run_cli", "batch": "batch_cli",
             "reproduce": "reproduce"}


def _command_module(name: str) -> ModuleType:
    return importlib.import_module(f".{name}", __package__)


class _Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised where the program is, so that it unwinds as after Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum: int, frame: object) -> None:
    raise _Terminated(signum)


def _catch_termination() -> dict[int, object]:
    """Make SIGTERM and SIGHUP unwind like SIGINT (temporary files removed); the old handlers."""
    old: dict[int, object] = {}
    for name in ("SIGTERM", "SIGHUP"):
        signum = getattr(signal, name, None)
        if signum is None:  # (no SIGHUP on Windows)
            continue
        try:
            old[signum] = signal.signal(signum, _raise_terminated)
        except ValueError:  # not the main thread (main() called from a thread): leave them
            pass
    return old


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rotorfusion`` script; returns the exit status.

    SIGINT (Ctrl-C), SIGTERM and SIGHUP end a command the same way: whatever it was writing is
    removed (outputs are written to a temporary file and renamed only when complete), one line
    on stderr, exit status 128 + the signal number (130 for Ctrl-C).
    """
    return _call(_parse(argv))


def script() -> int:
    """The ``rotorfusion`` console script and ``python -m rotorfusion``: :func:`main` on the
    process's arguments, and for a command that leaves nothing behind (``run``: its output is
    complete and renamed, no worker runs) the process then ends at once, the standard streams
    flushed, without tearing the interpreter down: that took 30–50 ms here (pyarrow's and
    numpy's libraries), a tenth of a run of a 1 M-row Parquet file."""
    args = _parse(None)
    status = _call(args)
    if getattr(args, "exit_at_once", False):
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):  # (a closed or broken stream: nothing to lose)
                stream.flush()
        os._exit(status)
    return status


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    argv = sys.argv[1:] if argv is None else list(argv)
    # (the top-level parser has options only before the command: the first word names it)
    parser = build_parser(argv[0] if argv and argv[0] in _COMMANDS else None)
    return parser.parse_args(argv)


def _call(args: argparse.Namespace) -> int:
    old = _catch_termination()
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"rotorfusion: error: {exc}", file=sys.stderr)
        return 2
    except _Terminated as exc:
        print(f"rotorfusion: terminated ({signal.Signals(exc.signum).name})", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        print("rotorfusion: interrupted", file=sys.stderr)
        return 130
    finally:
        for signum, handler in old.items():
            signal.signal(signum, handler)  # type: ignore[arg-type]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(script())

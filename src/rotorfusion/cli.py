"""The ``rotorfusion`` command line.

Each sub-command lives in its own module, which provides ``add_parser(subparsers)``; the parser
it adds sets ``func``, called with the parsed arguments and returning the exit status. Errors
that the user can fix are :class:`~rotorfusion.errors.CliError` (a leaf module, so the
sub-commands import it without importing this one): one clear line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence

from . import batch_cli, evaluation, reproduce, run_cli
from .errors import CliError

__all__ = ["CliError", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every sub-command."""
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="rotorfusion",
        description="Orientation from IMU/MARG recordings with the stateful rotor filter.",
    )
    parser.add_argument("--version", action="version", version=f"rotorfusion {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    # One line per sub-command module (keep in this order in --help).
    for module in _COMMAND_MODULES:
        module.add_parser(sub)
    return parser


_COMMAND_MODULES = (evaluation, run_cli, batch_cli, reproduce)  # each: add_parser(subparsers)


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
    parser = build_parser()
    args = parser.parse_args(argv)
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
    sys.exit(main())

"""The ``rotorfusion`` command line.

Each sub-command lives in its own module, which provides ``add_parser(subparsers)``; the parser
it adds sets ``func``, called with the parsed arguments and returning the exit status. Errors
that the user can fix are :class:`CliError`: one clear line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

__all__ = ["CliError", "main"]


class CliError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""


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


_COMMAND_MODULES: list = []  # filled below; each module: add_parser(subparsers)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rotorfusion`` script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"rotorfusion: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rotorfusion: interrupted", file=sys.stderr)
        return 130


from . import evaluation  # noqa: E402  (the `evaluate` sub-command; it imports CliError)

_COMMAND_MODULES.append(evaluation)
from . import run_cli  # noqa: E402  (the `run` and `stream` sub-commands; it imports CliError)

_COMMAND_MODULES.append(run_cli)
from . import reproduce  # noqa: E402  (the `reproduce` sub-command)

_COMMAND_MODULES.append(reproduce)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

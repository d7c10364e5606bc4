"""The error the command line reports as one line: a leaf module that every sub-command imports.

:mod:`rotorfusion.cli` wires the sub-commands together and imports their modules; they import
:class:`CliError` from here, not from ``cli``, so there is no import circle.
"""

from __future__ import annotations

__all__ = ["CliError"]


class CliError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""

"""``python -m rotorfusion`` runs the command line."""

import sys

from .cli import script

sys.exit(script())

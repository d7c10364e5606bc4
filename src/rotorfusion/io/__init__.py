"""Reading and writing recordings: the :class:`Recording` type and its file formats."""

from .broad import find_broad_files, load_broad
from .recording import Recording

__all__ = ["Recording", "find_broad_files", "load_broad"]

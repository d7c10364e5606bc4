"""Reading and writing recordings: the :class:`Recording` type and its file formats."""

from .recording import Recording

__all__ = ["Recording"]

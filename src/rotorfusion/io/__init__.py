"""Reading and writing recordings: the :class:`Recording` type and its file formats."""

from .broad import find_broad_files, load_broad
from .csv import CsvError, read_csv, write_csv
from .files import read_recording
from .npz import read_npz, write_npz
from .recording import Recording

__all__ = [
    "CsvError",
    "Recording",
    "find_broad_files",
    "load_broad",
    "read_csv",
    "read_npz",
    "read_recording",
    "write_csv",
    "write_npz",
]

"""Recordings as a stream of row batches, gathered into arrays built once or into fixed chunks.

The readers of plain CSV (pyarrow's streaming parser), Parquet (row batches), NPZ (the members'
bytes read by row range, without loading the file) and HDF5 (dataset slices) all give batches:
lists of 1-D float64 columns in the order of the picked columns. :class:`Gather` copies them
once into one C-contiguous array per quantity (gyr (N, 3), acc (N, 3), …), the layout the filter
takes, with no intermediate table; :func:`chunks` fills fixed buffers of ``rows`` rows and yields
them one after the other (the same buffers each time), so that a recording of any length is read
in the memory of one chunk.
"""

from __future__ import annotations

import os
import struct
import zipfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Gather", "NpzMember", "chunks", "npz_members", "read_npz_member", "read_npz_rows",
           "release_memory"]

#: Bytes per block of pyarrow's streaming CSV parser (its batches; several are in flight).
CSV_BLOCK_BYTES = 1 << 20


class Gather:
    """Columns of batches copied into one array per group of columns, grown as needed.

    Parameters
    ----------
    widths : sequence of int
        Columns per group, in the order of a batch's columns (3 for gyr, 1 for time …).
    capacity : int
        Rows to reserve at first (memory that is never written costs no RAM: an estimate that
        is too large is harmless, one too small makes a copy when it is exceeded).
    """

    def __init__(self, widths: Sequence[int], capacity: int) -> None:
        self.widths = list(widths)
        self.n = 0
        self._arrays = [np.empty((max(capacity, 1), w)) for w in self.widths]

    def _grow(self, need: int) -> None:
        cap = max(need, 2 * len(self._arrays[0]))
        bigger = []
        for a in self._arrays:
            b = np.empty((cap, a.shape[1]))
            b[:self.n] = a[:self.n]
            bigger.append(b)
        self._arrays = bigger

    def add(self, columns: Sequence[np.ndarray], start: int = 0, stop: int | None = None) -> int:
        """Append rows ``start:stop`` of a batch (its columns); returns the rows appended."""
        k = (len(columns[0]) if stop is None else stop) - start
        if self.n + k > len(self._arrays[0]):
            self._grow(self.n + k)
        j = 0
        for a, w in zip(self._arrays, self.widths, strict=True):
            for c in range(w):
                a[self.n:self.n + k, c] = columns[j][start:start + k]
                j += 1
        self.n += k
        return k

    def arrays(self) -> list[np.ndarray]:
        """The groups' arrays, (N, width) each, C-contiguous (views of the buffers)."""
        return [a[:self.n] for a in self._arrays]


def chunks(batches: Iterator[Sequence[np.ndarray]], widths: Sequence[int], rows: int,
           ) -> Iterator[list[np.ndarray]]:
    """The rows of ``batches`` in chunks of exactly ``rows`` (the last may be shorter).

    Each chunk is a list of (k, width) arrays, one per group, views of buffers that are
    reused: a chunk is valid until the next one is asked for.
    """
    buf = Gather(widths, rows)
    for cols in batches:
        have = len(cols[0]) if len(cols) else 0
        pos = 0
        while pos < have:
            take = min(rows - buf.n, have - pos)
            buf.add(cols, pos, pos + take)
            pos += take
            if buf.n == rows:
                yield buf.arrays()
                buf.n = 0
    if buf.n:
        yield buf.arrays()


def release_memory() -> None:
    """Give memory freed by pyarrow's pool and by ``malloc`` back to the system.

    Both keep freed memory for reuse: after a large read (the parser's blocks freed once the
    numbers are copied) it would otherwise stay in the process's resident size while the
    filter's outputs are allocated beside it.
    """
    import sys

    if "pyarrow" in sys.modules:
        import pyarrow as pa

        pa.default_memory_pool().release_unused()
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None).malloc_trim(0)
        except (OSError, AttributeError):  # not glibc (musl): nothing to trim
            pass


# --- NPZ members read by row range ------------------------------------------------------------

@dataclass(frozen=True)
class NpzMember:
    """Where an uncompressed array of an NPZ file lies: ``offset`` of its first byte in the
    file, its ``dtype``, ``shape`` and whether it is in Fortran order."""

    offset: int
    dtype: np.dtype
    shape: tuple[int, ...]
    fortran: bool


def npz_members(path: str | os.PathLike[str]) -> dict[str, NpzMember] | None:
    """The arrays of an NPZ file that can be read in place (stored, not deflated), by name.

    None when the file is not a zip or holds a compressed (``savez_compressed``) or
    object-dtype member: it is then read whole by :func:`numpy.load`.
    """
    from numpy.lib import format as npformat

    out: dict[str, NpzMember] = {}
    try:
        with zipfile.ZipFile(path) as zf, open(path, "rb") as f:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    continue
                if info.compress_type != zipfile.ZIP_STORED:
                    return None
                # the local header: 30 bytes, then the name and an extra field of their own lengths
                f.seek(info.header_offset)
                local = f.read(30)
                if len(local) < 30 or local[:4] != b"PK\x03\x04":
                    return None
                name_len, extra_len = struct.unpack("<HH", local[26:30])
                start = info.header_offset + 30 + name_len + extra_len
                f.seek(start)
                version = npformat.read_magic(f)
                if version == (1, 0):
                    shape, fortran, dtype = npformat.read_array_header_1_0(f)
                elif version == (2, 0):
                    shape, fortran, dtype = npformat.read_array_header_2_0(f)
                else:
                    return None
                if dtype.hasobject:
                    return None
                out[info.filename[:-4]] = NpzMember(f.tell(), dtype, tuple(shape), bool(fortran))
    # (a damaged file makes zipfile and numpy's header reader raise many kinds of exception:
    # all mean "not readable in place"; numpy.load then says what is wrong)
    except Exception:
        return None
    return out


def read_npz_rows(f: Any, member: NpzMember, start: int, stop: int) -> np.ndarray:
    """Rows ``start:stop`` of an NPZ member from the open file ``f`` (a copy, not a mapping: the
    pages read do not stay in the process's memory)."""
    shape = member.shape
    k = stop - start
    if len(shape) == 0:
        f.seek(member.offset)
        return np.fromfile(f, dtype=member.dtype, count=1).reshape(())
    inner = int(np.prod(shape[1:], dtype=np.int64))
    item = member.dtype.itemsize
    if member.fortran and inner > 1:
        cols = []
        for c in range(inner):
            f.seek(member.offset + (c * shape[0] + start) * item)
            cols.append(np.fromfile(f, dtype=member.dtype, count=k))
        return np.stack(cols, axis=1).reshape((k, *shape[1:]))
    f.seek(member.offset + start * inner * item)
    return np.fromfile(f, dtype=member.dtype, count=k * inner).reshape((k, *shape[1:]))


def read_npz_member(f: Any, member: NpzMember) -> np.ndarray:
    """A whole NPZ member from the open file ``f``, read from its offset (no zip layer).

    Raises
    ------
    ValueError
        When the file ends before the member does (a truncated file).
    """
    count = int(np.prod(member.shape, dtype=np.int64))
    f.seek(member.offset)
    arr = np.fromfile(f, dtype=member.dtype, count=count)
    if arr.size != count:
        raise ValueError(f"the file ends inside an array ({arr.size} of {count} values)")
    return arr.reshape(member.shape, order="F" if member.fortran else "C")

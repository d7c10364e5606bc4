"""Compiled CSV reading through pyarrow, and CSV writing, for files at the speed of the filter.

:func:`rotorfusion.io.csv.read_csv` finds the layout, the columns and the units itself, then asks
:func:`parse_numbers` to turn the data rows into numbers with pyarrow's streaming C++ parser,
batch by batch straight into one array per quantity (:class:`rotorfusion.io.stream.Gather`).
That parser is used only where its answer is certain to be the one the Python parser would give:
a regular, uncompressed, ASCII file with no quote characters after the header, no blank lines,
every row with the header's number of fields and every picked field a number. The bytes are
checked as pyarrow reads them (:class:`NotPlain`), blank lines are looked for only when a row
comes back empty. Anything else (a damaged last line, a stray byte, a pipe, a compressed file)
returns None, and the Python parser reads the file and reports the damage line by line as
before. Both parsers round a decimal text to the nearest float64 (pyarrow uses fast_float,
Python ``float``), so the numbers are the same bit for bit.

:func:`write_columns_csv` and :class:`CsvWriter` write a table as the text of pyarrow's CSV
writer (:mod:`rotorfusion.io.csvtext`): floats as the shortest text that reads back to the same
number (after rounding to ``decimals`` where asked), integers as integers. pyarrow is optional
(``pip install rotorfusion[parquet]``); :func:`available` tells.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._atomic import atomic_output
from .stream import CSV_BLOCK_BYTES, Gather, release_memory

__all__ = ["WRITE_CHUNK_ROWS", "CsvWriter", "NotPlain", "available", "csv_batches", "parse_numbers",
           "plain_csv_offset", "write_columns_csv"]

#: Rows formatted at a time (bounds the text buffer: ~2.5 MB, ~12 MB of temporaries).
WRITE_CHUNK_ROWS = 1 << 15
_SCAN_BYTES = 1 << 24


def available() -> bool:
    """Whether pyarrow (and so the compiled CSV path and Parquet) can be used."""
    try:
        import pyarrow.csv  # noqa: F401
    except ModuleNotFoundError:
        return False
    return True


def _data_offset(path: str | os.PathLike[str], lines_before: int) -> int | None:
    """The byte offset after the first ``lines_before`` lines (LF, CRLF or CR each end one).

    None when those lines hold a quote character (a quoted field may span lines there, which
    the count by line ends would get wrong) or the file ends first.
    """
    offset = 0
    with open(path, "rb") as f:
        buf = f.read(1 << 16)
        for _ in range(lines_before):
            cut = [i for i in (buf.find(b"\n", offset), buf.find(b"\r", offset)) if i >= 0]
            if not cut:
                return None
            end = min(cut)
            if b'"' in buf[offset:end]:
                return None
            offset = end + 2 if buf[end:end + 2] == b"\r\n" else end + 1
    return offset


def _plain_ascii_rows(path: str | os.PathLike[str], offset: int, *, blank_lines: bool = True) -> bool:
    """Whether the bytes from ``offset`` are ASCII text without quote characters or blank lines.

    (Bytes that are not ASCII may not be UTF-8, which the Python parser reports with their line;
    a quote may hide a line end inside a field; pyarrow reads a blank line as a row of empty
    fields, where the Python parser skips it. Ragged rows make pyarrow fail, so need no scan.)
    ``blank_lines=False`` skips the search for blank lines, the slowest of the three: the
    readers look for them only when pyarrow gives a row of nothing but empty fields
    (:func:`has_blank_lines`).
    """
    prev = b"\n"  # the data start on a fresh line
    with open(path, "rb") as f:
        f.seek(offset)
        while chunk := f.read(_SCAN_BYTES):
            if not chunk.isascii() or b'"' in chunk:
                return False
            if blank_lines and _blank_line(prev, chunk):
                return False
            prev = chunk[-1:]
    return True


def _blank_line(prev: bytes, chunk: bytes) -> bool:
    # a line end right after a line end is a blank line, except the LF of a CR LF
    return (b"\n\n" in chunk or b"\n\r" in chunk or b"\r\r" in chunk
            or prev + chunk[:1] in (b"\n\n", b"\n\r", b"\r\r"))


def has_blank_lines(path: str | os.PathLike[str], offset: int) -> bool:
    """Whether the text from ``offset`` has a blank line (which pyarrow reads as a row)."""
    prev = b"\n"
    with open(path, "rb") as f:
        f.seek(offset)
        while chunk := f.read(_SCAN_BYTES):
            if _blank_line(prev, chunk):
                return True
            prev = chunk[-1:]
    return False


def empty_rows(arrays: Sequence[np.ndarray]) -> bool:
    """Whether some row is NaN in every column of ``arrays`` (what a blank line gives)."""
    first = arrays[0][:, 0]
    rows = np.flatnonzero(np.isnan(first))
    if not rows.size:
        return False
    return bool(np.all([np.isnan(a[rows]).all(axis=1) for a in arrays], axis=0).any())


def plain_csv_offset(path: str | os.PathLike[str], lines_before: int, delimiter: str, *,
                     scan: bool = True) -> int | None:
    """The byte offset of the first data row of a file pyarrow may parse, or None.

    None for anything but a regular file of plain ASCII rows without quotes
    (:func:`_plain_ascii_rows`; blank lines are for the caller to rule out, see
    :func:`empty_rows`) with a one-character delimiter other than a space. ``scan=False``
    leaves the rows to be checked as they are read (:func:`csv_batches` does it).
    """
    if not available() or delimiter == " " or len(delimiter) != 1:
        return None
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return None
        offset = _data_offset(path, lines_before)
        if offset is None or (scan and not _plain_ascii_rows(path, offset, blank_lines=False)):
            return None
    except OSError:
        return None
    return offset


class NotPlain(ValueError):
    """The rows of a CSV file hold bytes that are not ASCII, or a quote character."""


class _PlainReader:
    """A binary file whose reads fail (:class:`NotPlain`) on bytes that are not plain ASCII or
    on a quote character: the check of :func:`_plain_ascii_rows` done on the bytes pyarrow
    reads anyway, instead of in a pass of its own."""

    def __init__(self, path: str | os.PathLike[str], offset: int) -> None:
        self._f = open(path, "rb")  # (closed by close())
        self._f.seek(offset)
        self.closed = False

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        if not data.isascii() or b'"' in data:
            raise NotPlain("not plain ASCII rows without quotes")
        return data

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return False

    def writable(self) -> bool:
        return False

    def tell(self) -> int:
        return self._f.tell()

    def close(self) -> None:
        self._f.close()
        self.closed = True


def csv_batches(path: str | os.PathLike[str], offset: int, *, ncols: int, picks: Sequence[int],
                text_columns: Sequence[int] = (), delimiter: str, decimal: str,
                block_size: int = CSV_BLOCK_BYTES) -> Iterator[tuple[list[np.ndarray], dict[int, Any]]]:
    """Batches of the picked columns of a plain CSV file from ``offset``, with pyarrow's
    streaming parser: ``(columns, texts)``, the picked columns as float64 (an empty field is
    NaN) and ``texts`` the text columns (pyarrow arrays). The bytes are checked to be plain
    ASCII without quotes as they are read.

    Raises
    ------
    NotPlain
        Bytes that are not ASCII, or a quote character.
    pyarrow.ArrowInvalid
        A row that does not parse (ragged, a field that is not a number), when its block is read.
    """
    import pyarrow as pa
    import pyarrow.csv as pc

    names = [f"c{i}" for i in range(ncols)]
    types = {names[c]: pa.float64() for c in picks}
    types.update({names[c]: pa.string() for c in text_columns})
    include = list(dict.fromkeys([names[c] for c in (*picks, *text_columns)]))
    raw = _PlainReader(path, offset)
    try:
        with pa.PythonFile(raw, mode="r") as f:
            try:
                reader = pc.open_csv(
                    f, read_options=pc.ReadOptions(column_names=names, block_size=block_size),
                    parse_options=pc.ParseOptions(delimiter=delimiter, quote_char=False,
                                                  ignore_empty_lines=False),
                    convert_options=pc.ConvertOptions(
                        column_types=types, include_columns=include, null_values=[""],
                        strings_can_be_null=False, quoted_strings_can_be_null=False,
                        decimal_point=decimal))
                for batch in reader:
                    cols = [batch.column(names[c]).to_numpy(zero_copy_only=False) for c in picks]
                    yield cols, {c: batch.column(names[c]) for c in text_columns}
            except pa.ArrowException as exc:
                if "not plain ASCII" in str(exc):  # (our NotPlain, raised through pyarrow)
                    raise NotPlain(str(exc)) from None
                raise
    finally:
        raw.close()


def parse_numbers(path: str | os.PathLike[str], *, lines_before: int, ncols: int, picks: Sequence[int],
                  widths: Sequence[int] | None = None, text_columns: Sequence[int] = (),
                  delimiter: str, decimal: str,
                  ) -> tuple[list[np.ndarray], np.ndarray, dict[int, list[str]]] | None:
    """The picked columns of a plain CSV file as numbers, with pyarrow; None where it cannot.

    Parameters
    ----------
    path : path-like
        A regular, uncompressed file (anything else: None).
    lines_before : int
        Lines before the first data row (comments, blank lines, the header).
    ncols : int
        Fields of every row (the header's).
    picks : sequence of int
        0-based columns to read as float64, in the order of the result's columns.
    widths : sequence of int, optional
        Consecutive picks that form one array (3 for gyr …); default: one array of all.
    text_columns : sequence of int
        Columns to return as text (the ``movement`` column).
    delimiter, decimal : str
        The layout found by :func:`rotorfusion.io.text.sniff_layout`.

    Returns
    -------
    (arrays, lines, texts) or None
        ``arrays`` one C-contiguous (N, width) float64 array per group (an empty field is NaN),
        built once from the parser's batches; ``lines`` the 1-based line of every row, ``texts``
        column → its fields; None when the file is not plain or a row does not parse (the
        caller then reads it with the Python parser, which says why).
    """
    offset = plain_csv_offset(path, lines_before, delimiter, scan=False)
    if offset is None:
        return None
    import pyarrow as pa

    widths = [len(picks)] if widths is None else list(widths)
    size = os.path.getsize(path) - offset
    with open(path, "rb") as f:
        f.seek(offset)
        head = f.read(1 << 16)
    per_row = max(1, len(head) // max(head.count(b"\n"), 1))
    # (a generous estimate: the pages never written cost no memory)
    gather = Gather(widths, int(size / per_row * 1.25) + 1024)
    texts: dict[int, list[str]] = {c: [] for c in text_columns}
    try:
        for cols, text in csv_batches(path, offset, ncols=ncols, picks=picks,
                                      text_columns=text_columns, delimiter=delimiter,
                                      decimal=decimal):
            gather.add(cols)
            for c, arr in text.items():
                texts[c].extend(arr.to_pylist())
    except (NotPlain, pa.ArrowInvalid, pa.ArrowNotImplementedError, OSError):
        # not ASCII, a quote, a ragged or damaged row, a field that is not a number: the Python
        # parser says which
        return None
    n = gather.n
    if n == 0:
        return None
    arrays = gather.arrays()
    if empty_rows(arrays) and has_blank_lines(path, offset):
        return None  # the Python parser skips blank lines
    release_memory()
    return arrays, np.arange(lines_before + 1, lines_before + 1 + n, dtype=np.int64), texts


def write_columns_csv(path: str | os.PathLike[str], columns: Mapping[str, Any], *,
                      decimals: Mapping[str, int] | None = None,
                      progress: Callable[[int], object] | None = None) -> None:
    """Write equally long 1-D columns to a CSV file with pyarrow's writer, atomically.

    Parameters
    ----------
    path : path-like
        The output; written to a temporary file beside it and renamed when complete.
    columns : mapping of str to array_like (N,)
        Name → values, in output order. Floats are written as the shortest text that reads
        back to the same float64 (``nan`` for NaN), booleans as ``1``/``0``.
    decimals : mapping of str to int, optional
        Round these float columns to so many decimals first (``np.round``): the text is then at
        most that long after the point, as ``%.9f`` would be, without its trailing zeros.
    progress : callable, optional
        Called with the number of rows just written.

    Raises
    ------
    ModuleNotFoundError
        Without pyarrow.
    ValueError
        Columns of different lengths, not 1-D, or names with a comma.
    """
    decimals = dict(decimals or {})
    arrays: dict[str, np.ndarray] = {}
    for name, values in columns.items():
        if not name or "," in name or "\n" in name:
            raise ValueError(f"column names must be non-empty without ',' or newlines, got {name!r}")
        arr = np.asarray(values)
        if arr.ndim != 1:
            raise ValueError(f"column {name!r} must be 1-D, got shape {arr.shape}")
        arrays[name] = arr.astype(np.uint8) if arr.dtype.kind == "b" else arr
    if len({len(a) for a in arrays.values()}) > 1:
        raise ValueError(f"columns must have equal lengths, got { {k: len(a) for k, a in arrays.items()} }")
    n = len(next(iter(arrays.values())))
    with atomic_output(path, "wb") as f:
        writer = CsvWriter(f, list(arrays), decimals=decimals)
        for start in range(0, n, WRITE_CHUNK_ROWS):
            stop = min(start + WRITE_CHUNK_ROWS, n)
            writer.write({k: a[start:stop] for k, a in arrays.items()})
            if progress is not None:
                progress(stop - start)


class CsvWriter:
    """Rows of numeric columns appended as CSV text to an open binary file, header first.

    The text is :func:`rotorfusion.io.csvtext.format_rows`'s (pyarrow's writer's bytes).
    """

    def __init__(self, f: Any, names: Sequence[str], *, decimals: Mapping[str, int] | None = None
                 ) -> None:
        self.f, self.names = f, list(names)
        self.decimals = dict(decimals or {})
        f.write((",".join(self.names) + "\n").encode())

    def write(self, columns: Mapping[str, np.ndarray]) -> None:
        """Append the rows of ``columns`` (the header's names, in its order)."""
        from .csvtext import format_rows

        n = len(next(iter(columns.values())))
        for start in range(0, n, WRITE_CHUNK_ROWS):
            self.f.write(format_rows({k: columns[k][start:start + WRITE_CHUNK_ROWS]
                                      for k in self.names}, decimals=self.decimals))


def suffix_of(path: str | os.PathLike[str]) -> str:
    """The lower-case last suffix of a path (``.csv``)."""
    return Path(path).suffix.lower()

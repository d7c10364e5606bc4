"""Compiled CSV reading and writing through pyarrow, for files at the speed of the filter.

:func:`rotorfusion.io.csv.read_csv` finds the layout, the columns and the units itself, then asks
:func:`parse_numbers` to turn the data rows into numbers with pyarrow's multithreaded C++ parser.
That parser is used only where its answer is certain to be the one the Python parser would give:
a regular, uncompressed, ASCII file with no quote characters after the header, no blank lines,
every row with the header's number of fields and every picked field a number. Anything else (a
damaged last line, a stray byte, a pipe, a compressed file) returns None, and the Python parser
reads the file and reports the damage line by line as before. Both parsers round a decimal text
to the nearest float64 (pyarrow uses fast_float, Python ``float``), so the numbers are the same
bit for bit.

:func:`write_columns_csv` writes a table with pyarrow's CSV writer: floats as the shortest text that
reads back to the same number (after rounding to ``decimals`` where asked), integers as integers.
pyarrow is optional (``pip install rotorfusion[parquet]``); :func:`available` tells.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._atomic import atomic_output

__all__ = ["WRITE_CHUNK_ROWS", "available", "parse_numbers", "write_columns_csv"]

#: Rows formatted per call of pyarrow's CSV writer (bounds the text buffer it builds).
WRITE_CHUNK_ROWS = 1 << 20
_SCAN_BYTES = 1 << 24
_QUOTE, _CR, _LF = 0x22, 0x0D, 0x0A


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


def _plain_ascii_rows(path: str | os.PathLike[str], offset: int) -> bool:
    """Whether the bytes from ``offset`` are ASCII text without quote characters or blank lines.

    (Bytes that are not ASCII may not be UTF-8, which the Python parser reports with their line;
    a quote may hide a line end inside a field; pyarrow reads a blank line as a row of empty
    fields, where the Python parser skips it. Ragged rows make pyarrow fail, so need no scan.)
    """
    prev = _LF  # the data start on a fresh line
    with open(path, "rb") as f:
        f.seek(offset)
        while chunk := f.read(_SCAN_BYTES):
            b = np.frombuffer(chunk, dtype=np.uint8)
            if b.max(initial=0) >= 0x80 or (b == _QUOTE).any():
                return False
            before = np.concatenate(([prev], b[:-1]))
            # a line end right after a line end is a blank line, except the LF of a CR LF
            blank = (((b == _LF) & (before == _LF)) | ((b == _CR) & ((before == _LF) | (before == _CR))))
            if blank.any():
                return False
            prev = int(b[-1])
    return True


def parse_numbers(path: str | os.PathLike[str], *, lines_before: int, ncols: int, picks: Sequence[int],
                  text_columns: Sequence[int] = (), delimiter: str, decimal: str,
                  ) -> tuple[np.ndarray, np.ndarray, dict[int, list[str]]] | None:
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
    text_columns : sequence of int
        Columns to return as text (the ``movement`` column).
    delimiter, decimal : str
        The layout found by :func:`rotorfusion.io.text.sniff_layout`.

    Returns
    -------
    (data, lines, texts) or None
        ``data`` (N, len(picks)) float64 (an empty field is NaN), ``lines`` the 1-based line
        of every row, ``texts`` column → its fields; None when the file is not plain or a row
        does not parse (the caller then reads it with the Python parser, which says why).
    """
    if not available() or delimiter == " " or len(delimiter) != 1:
        return None
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return None
        offset = _data_offset(path, lines_before)
        if offset is None or not _plain_ascii_rows(path, offset):
            return None
    except OSError:
        return None
    import pyarrow as pa
    import pyarrow.csv as pc

    names = [f"c{i}" for i in range(ncols)]
    types = {names[c]: pa.float64() for c in picks}
    types.update({names[c]: pa.string() for c in text_columns})
    include = list(dict.fromkeys([names[c] for c in (*picks, *text_columns)]))
    try:
        with pa.OSFile(str(path), "rb") as f:
            f.seek(offset)
            table = pc.read_csv(
                f,
                read_options=pc.ReadOptions(column_names=names, block_size=1 << 24),
                parse_options=pc.ParseOptions(delimiter=delimiter, quote_char=False,
                                              ignore_empty_lines=False),
                convert_options=pc.ConvertOptions(
                    column_types=types, include_columns=include, null_values=[""],
                    strings_can_be_null=False, quoted_strings_can_be_null=False,
                    decimal_point=decimal))
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, OSError):
        return None  # a ragged or damaged row, a field that is not a number: the Python parser says which
    n = table.num_rows
    if n == 0:
        return None
    data = np.empty((n, len(picks)))
    for j, c in enumerate(picks):
        data[:, j] = table.column(names[c]).to_numpy()
    texts = {c: table.column(names[c]).to_pylist() for c in text_columns}
    del table
    return data, np.arange(lines_before + 1, lines_before + 1 + n, dtype=np.int64), texts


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
    import pyarrow as pa
    import pyarrow.csv as pc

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
    options = pc.WriteOptions(include_header=False, quoting_style="none")
    with atomic_output(path, "wb") as f:
        f.write((",".join(arrays) + "\n").encode())
        for start in range(0, n, WRITE_CHUNK_ROWS):
            stop = min(start + WRITE_CHUNK_ROWS, n)
            part = {}
            for name, a in arrays.items():
                v = a[start:stop]
                part[name] = np.round(v, decimals[name]) if name in decimals else np.ascontiguousarray(v)
            pc.write_csv(pa.table(part), f, write_options=options)
            if progress is not None:
                progress(stop - start)


def suffix_of(path: str | os.PathLike[str]) -> str:
    """The lower-case last suffix of a path (``.csv``)."""
    return Path(path).suffix.lower()

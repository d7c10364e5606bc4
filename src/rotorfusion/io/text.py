"""Text-level detection: the source (file, stdin, pipe, compressed), its encoding, the field
delimiter, the decimal mark, a header or none.

Nothing here turns text into numbers; :mod:`rotorfusion.io.csv` parses with what is found here.
"""

from __future__ import annotations

import bz2
import csv
import gzip
import io
import lzma
import os
import re
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import IO, Any

__all__ = ["Layout", "choose_encoding", "first_undecodable", "guess_delimiter", "open_binary",
           "sniff_layout", "source_name"]

_DELIMITERS = ",;\t| "


def guess_delimiter(lines: Sequence[str]) -> str:
    """The field delimiter of CSV text: one of ``, ; TAB | space``.

    Uses :class:`csv.Sniffer` on the lines (header first) and checks that the header and the
    first data line split into the same number (> 1) of fields; otherwise tries each delimiter
    in that order. When none agrees (a ragged first data line), the first that splits the header
    alone into several fields is taken, so that the reader can report that line.

    Raises
    ------
    ValueError
        When no delimiter splits the header into more than one field.
    """
    candidates = list(_DELIMITERS)
    try:
        sniffed = csv.Sniffer().sniff("\n".join(lines), delimiters=_DELIMITERS).delimiter
        candidates.insert(0, sniffed)
    except csv.Error:
        pass
    def fields(line: str, d: str) -> int:
        try:
            return len(next(csv.reader([line], delimiter=d, skipinitialspace=d == " ")))
        except csv.Error:  # e.g. a lone carriage return inside the line: d does not fit
            return 0

    probe = [ln for ln in lines[:2] if ln.strip()]
    for d in candidates:
        counts = {fields(ln, d) for ln in probe}
        if len(counts) == 1 and counts.pop() > 1:
            return d
    # No delimiter splits the first data line like the header (that line is ragged): go by the
    # header alone, in the fixed order, and let the reader report the line.
    for d in _DELIMITERS:
        if probe and fields(probe[0], d) > 1:
            return d
    raise ValueError("could not find the field delimiter (tried , ; tab | space): the header has "
                     "a single column")


# --- a header or none, and the decimal mark ---------------------------------------------------

_NUMBER_RE = re.compile(r"^\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*$")
_COMMA_NUMBER_RE = re.compile(r"^\s*[+-]?\d*,\d+(?:[eE][+-]?\d+)?\s*$")
_SPECIAL = {"nan", "inf", "+inf", "-inf", "infinity", "+infinity", "-infinity", ""}


def _is_number(field: str, decimal: str) -> bool:
    if field.strip().lower() in _SPECIAL:
        return True
    if _NUMBER_RE.match(field):
        return "." not in field or decimal == "."
    return decimal == "," and bool(_COMMA_NUMBER_RE.match(field))


def _split(line: str, d: str) -> list[str]:
    try:
        return next(csv.reader([line], delimiter=d, skipinitialspace=d == " "))
    except (csv.Error, StopIteration):
        return []


@dataclass(frozen=True)
class Layout:
    """How a CSV text is laid out.

    Attributes
    ----------
    delimiter : str
        The field delimiter.
    decimal : {".", ","}
        The decimal mark of the numbers.
    header : bool
        Whether the first line (after comments and blank lines) names the columns; False when
        it holds only numbers (a headerless log: columns are then named by 0-based index).
    """

    delimiter: str
    decimal: str
    header: bool


def sniff_layout(lines: Sequence[str], *, delimiter: str | None = None,
                 decimal: str | None = None) -> Layout:
    """The delimiter, decimal mark and header of CSV text, from its first lines.

    A first line made only of numbers (under some delimiter) means no header. The decimal mark
    is ``,`` when the delimiter is not a comma and the data fields are written like ``0,25``
    (a spreadsheet's export in much of Europe), and none like ``0.25``.

    Parameters
    ----------
    lines : sequence of str
        The first line (header or not) and a few more, without line ends.
    delimiter, decimal : str, optional
        Given by the user: not guessed then.

    Returns
    -------
    Layout

    Raises
    ------
    ValueError
        When no delimiter splits the first line into several fields, or ``decimal`` is not
        ``.`` or ``,``.

    Examples
    --------
    >>> sniff_layout(["t;gx;gy", "0,01;0,5;1,25"])
    Layout(delimiter=';', decimal=',', header=True)
    >>> sniff_layout(["0.01 0.5 1.25", "0.02 0.5 1.5"])
    Layout(delimiter=' ', decimal='.', header=False)
    """
    if decimal is not None and decimal not in (".", ","):
        raise ValueError(f"the decimal mark must be '.' or ',', got {decimal!r}")
    probe = [ln for ln in lines if ln.strip()]
    if not probe:
        raise ValueError("no lines to read the layout from")
    first = probe[0]
    # headerless: some delimiter splits every probe line into the same number (> 1) of numbers
    if delimiter is None:
        for d in (";", "\t", "|", ",", " "):
            for dec in ((decimal,) if decimal else ((".", ",") if d != "," else (".",))):
                split = [_split(ln, d) for ln in probe[:5]]
                if (len({len(f) for f in split}) == 1 and len(split[0]) > 1
                        and all(_is_number(x, dec) for f in split for x in f)):
                    return Layout(d, dec, header=False)
        delimiter = guess_delimiter(probe[:21])
    fields0 = _split(first, delimiter)
    header = not all(_is_number(x, decimal or ",") for x in fields0) or len(fields0) < 2
    if decimal is None:
        data = [x for ln in probe[1 if header else 0:21] for x in _split(ln, delimiter)]
        commas = delimiter != "," and any(_COMMA_NUMBER_RE.match(x) for x in data)
        dots = any("." in x and _NUMBER_RE.match(x) for x in data)
        decimal = "," if commas and not dots else "."
    return Layout(delimiter, decimal, header)


# --- sources: files, stdin, pipes, compressed -------------------------------------------------

_MAGIC = ((b"\x1f\x8b", "gzip"), (b"BZh", "bz2"), (b"\xfd7zXZ\x00", "xz"))
_HEAD_BYTES = 1 << 16


class _Prepended(io.RawIOBase):
    """A non-seekable stream with the bytes already read from it put back in front."""

    def __init__(self, head: bytes, rest: IO[bytes]) -> None:
        self._head = memoryview(head)
        self._rest = rest

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        if self._head.nbytes:
            n = min(len(b), self._head.nbytes)
            b[:n] = self._head[:n]
            self._head = self._head[n:]
            return n
        data = self._rest.read(len(b))
        b[:len(data)] = data
        return len(data)


def _read_head(stream: IO[bytes], seek: bool = True) -> tuple[bytes, IO[bytes]]:
    """The first bytes of ``stream`` and a stream that still starts at the beginning.

    ``seek=False`` for a decompressing stream: it says it can seek, but over a pipe it cannot.
    """
    start = stream.tell() if seek and stream.seekable() else None
    parts, size = [], 0
    while size < _HEAD_BYTES:
        chunk = stream.read(_HEAD_BYTES - size)
        if not chunk:
            break
        parts.append(chunk)
        size += len(chunk)
    head = b"".join(parts)
    if start is not None:
        try:
            stream.seek(start)
            return head, stream
        except (OSError, ValueError):
            pass
    return head, io.BufferedReader(_Prepended(head, stream), buffer_size=1 << 20)  # type: ignore[arg-type]


def source_name(source: str | os.PathLike[str]) -> str:
    """The name errors use for a source: ``"<stdin>"`` for ``-``, else the path as given."""
    return "<stdin>" if str(source) == "-" else str(source)


@contextmanager
def open_binary(source: str | os.PathLike[str] | IO[bytes]) -> Iterator[tuple[bytes, IO[bytes], str | None]]:
    """Open a file, ``-`` (stdin), a pipe (``/dev/fd/N``) or an open binary file, decompressed
    by its content.

    Yields
    ------
    head : bytes
        The first (up to 64 KiB) bytes of the decompressed content.
    stream : binary file
        The whole decompressed content, from its first byte.
    compression : {"gzip", "bz2", "xz"} or None
    """
    if hasattr(source, "read"):  # an open binary file (a .zip member read into memory)
        raw: IO[bytes] = source  # type: ignore[assignment]
        close = False
    elif str(source) == "-":
        raw = sys.stdin.buffer
        close = False
    else:
        raw = open(source, "rb")
        close = True
    try:
        head, stream = _read_head(raw)
        kind = next((k for magic, k in _MAGIC if head.startswith(magic)), None)
        if kind is not None:
            inner: IO[bytes] = (gzip.GzipFile(fileobj=stream, mode="rb") if kind == "gzip" else  # type: ignore[assignment]
                                bz2.BZ2File(stream, mode="rb") if kind == "bz2" else
                                lzma.LZMAFile(stream, mode="rb"))
            try:
                head, stream = _read_head(inner, seek=False)
            except (OSError, EOFError, lzma.LZMAError) as exc:
                raise ValueError(f"{source_name(source)}: not a readable {kind} file ({exc})") from None  # type: ignore[arg-type]
        yield head, stream, kind
    finally:
        if close:
            raw.close()


def first_undecodable(data: bytes, *, partial: bool = False) -> tuple[int, int] | None:
    """The 1-based line and the value of the first byte of ``data`` that is not UTF-8, or None.

    Lines are counted as the csv module counts them: LF, CRLF or a lone CR ends one. With
    ``partial`` (``data`` is the first part of a longer text) a multi-byte character cut by the
    end of ``data`` does not count.
    """
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        if partial and exc.reason == "unexpected end of data":
            return None
        before = data[:exc.start].replace(b"\r\n", b"\n")
        return 1 + before.count(b"\n") + before.count(b"\r"), data[exc.start]
    return None


def choose_encoding(head: bytes) -> tuple[str, int | None]:
    """``("utf-8-sig", None)``, or a Windows/Latin-1 code page when only the header needs it.

    A header saved by a spreadsheet in Windows-1252 (``µ`` as the byte 0xb5) is read as
    ``cp1252`` (``latin-1`` if it holds bytes cp1252 leaves undefined), returned with the line
    of the byte. Bytes that are not UTF-8 after the header are an error of the reader.
    """
    found = first_undecodable(head, partial=len(head) >= _HEAD_BYTES)
    if found is None:
        return "utf-8-sig", None
    line, _ = found
    text = head.decode("latin-1")
    lines = re.split(r"\r\n|\r|\n", text)
    content = [i + 1 for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    header_line = content[0] if content else 1
    if line > header_line:
        return "utf-8-sig", line  # the data are not UTF-8: the reader reports that line
    header = lines[header_line - 1] if content else ""
    for encoding in ("cp1252", "latin-1"):
        try:
            text = head.decode(encoding)
        except UnicodeDecodeError:
            continue
        header = re.split(r"\r\n|\r|\n", text)[header_line - 1]
        # a header of names, not bytes that happen to decode: no control characters
        if not any((ord(c) < 0x20 and c != "\t") or 0x7f <= ord(c) < 0xa0 for c in header):
            return encoding, None
    return "utf-8-sig", line

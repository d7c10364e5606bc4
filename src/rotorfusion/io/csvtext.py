"""CSV text of numeric columns, formatted with numpy: the bytes pyarrow's CSV writer writes, faster.

The orientation outputs are a few float columns (time, quaternions, angles) and two small integer
columns (valid, flags). pyarrow's writer formats each float as the shortest text that reads back
to it, at ~100 ns a number, single-threaded: for a million rows that is most of a ``run``. Here
every column becomes a byte matrix (one row per row, a fixed width, unused bytes 0), the matrices
are joined with the delimiters, and the zero bytes are dropped: a handful of vectorised passes.

The text is the same as pyarrow's, byte for byte (``tests/test_io_csvtext.py`` checks it on
random and edge values):

* a float rounded to ``d`` decimals (``np.round``) is the nearest double to ``K / 10**d`` for the
  integer ``K = rint(x * 10**d)``, and its shortest round-tripping text is ``K / 10**d`` in decimal
  without trailing zeros (``-0`` for a negative zero), as long as it is written in positional
  notation (pyarrow's writer does so from 1e-6 to beyond 1e9) and ``K`` is far below 2**53;
* a column without ``decimals`` is formatted the same way when it equals its own rounding to some
  ``d`` ≤ 9 (times such as ``i / 100``), else by pyarrow;
* NaN and ±inf are ``nan``, ``inf``, ``-inf``; values outside that range go through pyarrow's own
  formatter (``pyarrow.compute.cast`` to string, the function the writer uses), value by value;
* integers (and booleans, as 0/1) in decimal.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["format_rows"]

_ZERO = 48
_MAX_FIXED = 1e8  # below this pyarrow writes positional notation (from 1e-6; to beyond 1e9)
_MIN_FIXED = 1e-6
_MAX_K = 1e15  # K / 10**d is then far from the precision of a double (2**53 ≈ 9e15)


def _table(strip_lead: bool, strip_trail: bool) -> np.ndarray:
    """(10000,) uint32: the 4 ASCII digits of 0 … 9999 in memory order, with leading or
    trailing zeros as 0 bytes (``0`` keeps its last digit when leading zeros are stripped)."""
    v = np.arange(10_000)[:, None]
    place = 10 ** np.arange(3, -1, -1)[None, :]  # 1000, 100, 10, 1
    out = (_ZERO + (v // place) % 10).astype(np.uint8)
    if strip_lead:  # digits before the first that is not 0 (the last digit always stays)
        out[(v < place) & (place > 1)] = 0
    if strip_trail:  # digits from which on all are 0
        out[v % (place * 10) == 0] = 0
    return np.ascontiguousarray(out).view(np.uint32)[:, 0].copy()


_FULL, _LEAD, _TRAIL = _table(False, False), _table(True, False), _table(False, True)


def _byte_mask(keep_last: int) -> np.uint32:
    """A mask of the last ``keep_last`` bytes of a word in memory order."""
    b = np.zeros(4, dtype=np.uint8)
    b[4 - keep_last:] = 0xFF
    return b.view(np.uint32)[0]


_MASK = {w: _byte_mask(w) for w in range(5)}


def _groups(d: int) -> list[int]:
    """Digit groups of ``d`` fraction digits, of at most 4, the first the shortest: 9 → [1, 4, 4]."""
    out = [4] * (d // 4)
    if d % 4:
        out.insert(0, d % 4)
    return out


def _pyarrow_matrix(values: np.ndarray) -> np.ndarray:
    """pyarrow's text of every value as an (n, width) byte matrix, left-aligned."""
    import pyarrow as pa
    import pyarrow.compute as pc

    s = pc.cast(pa.array(values), pa.large_string())
    _, offsets_buf, data_buf = s.buffers()
    offsets = np.frombuffer(offsets_buf, dtype=np.int64)[s.offset:s.offset + len(s) + 1]
    data = np.frombuffer(data_buf, dtype=np.uint8)[offsets[0]:offsets[-1]]
    lengths = np.diff(offsets)
    width = int(lengths.max(initial=1))
    m = np.zeros((len(values), width), dtype=np.uint8)
    flat = np.arange(len(data), dtype=np.int64)
    flat += np.repeat(np.arange(len(values), dtype=np.int64) * width - (offsets[:-1] - offsets[0]),
                      lengths)
    m.reshape(-1)[flat] = data
    return m


def _byte(c: str, at: int = 0) -> np.uint32:
    """A word holding the character ``c`` at byte ``at`` (memory order), zeros elsewhere."""
    b = np.zeros(4, dtype=np.uint8)
    b[at] = ord(c)
    return b.view(np.uint32)[0]


def _float_words(x: np.ndarray, d: int | None, prefix: str) -> np.ndarray:
    """The text of a float column (rounded to ``d`` decimals, or shortest when None), ``prefix``
    (a delimiter, or nothing) before it: (n, k) uint32 words of bytes, unused bytes 0."""
    x = np.asarray(x, dtype=np.float64)
    if d is None:
        d = _exact_decimals(x)
        if d is None:  # no short decimal form: pyarrow formats it
            return _text_words(_pyarrow_matrix(x), prefix)
        r = x
    else:
        with np.errstate(over="ignore", invalid="ignore"):  # (huge values: kept as they are)
            r = np.round(x, d)
    n = len(r)
    scale = 10.0 ** d
    with np.errstate(invalid="ignore", over="ignore"):
        a = np.abs(r)
        fixed = (a < _MAX_FIXED) & ((a >= _MIN_FIXED) | (a == 0)) & (a * scale < _MAX_K)
        k = np.rint(np.where(fixed, a, 0.0) * scale).astype(np.int64)
    ip, fp = np.divmod(k, 10 ** d)
    words: list[Any] = []
    # [prefix, sign, two last integer digits]; the higher digits (if any) in words between
    sign = np.where(np.signbit(r), _byte("-", 1), np.uint32(0))
    pre = _byte(prefix, 0) if prefix else np.uint32(0)
    hi, lo = np.divmod(ip, 100)
    if hi.any():
        words.append(sign | pre)
        top, mid = np.divmod(hi, 10_000)
        if top.any():
            words += [np.where(top > 0, _LEAD[top], 0),
                      np.where(top > 0, _FULL[mid], np.where(mid > 0, _LEAD[mid], 0))]
        else:
            words.append(np.where(mid > 0, _LEAD[mid], 0))
        words.append(np.where(hi > 0, _FULL[lo] & _MASK[2], _LEAD[lo]))
    else:
        words.append(_LEAD[lo] | sign | pre)  # (lo < 100: bytes 0 and 1 of _LEAD[lo] are 0)
    if d:
        groups = _groups(d)
        vals: list[np.ndarray] = []
        rest = fp
        for w in reversed(groups):
            rest, g = np.divmod(rest, 10 ** w)
            vals.insert(0, g)
        # the last group that is not zero loses its trailing zeros; the groups after it are not
        # written, nor the point of a whole number
        frac: list[np.ndarray] = []
        later = np.zeros(n, dtype=bool)
        for w, g in zip(reversed(groups), reversed(vals), strict=True):
            frac.insert(0, np.where(later, _FULL[g] & _MASK[w], _TRAIL[g] & _MASK[w]))
            later |= g != 0
        point = np.where(fp != 0, _byte("."), np.uint32(0))
        if groups[0] < 4:  # byte 0 of the first group's word is free
            frac[0] |= point
        else:
            frac.insert(0, point)
        words += frac
    out = np.empty((n, len(words)), dtype=np.uint32)
    for j, w in enumerate(words):
        out[:, j] = w
    if not fixed.all():  # NaN, ±inf, very small or large values: pyarrow's text
        rows = np.flatnonzero(~fixed)
        texts = _text_words(_pyarrow_matrix(r[rows]), prefix)
        if texts.shape[1] > out.shape[1]:
            out = np.concatenate([out, np.zeros((n, texts.shape[1] - out.shape[1]), np.uint32)],
                                 axis=1)
        out[rows] = 0
        out[rows, :texts.shape[1]] = texts
    return out


def _text_words(m: np.ndarray, prefix: str = "", suffix: str = "") -> np.ndarray:
    """An (n, w) byte matrix with ``prefix`` and ``suffix`` bytes as (n, k) uint32 words."""
    n = len(m)
    pre = np.frombuffer(prefix.encode(), dtype=np.uint8)
    suf = np.frombuffer(suffix.encode(), dtype=np.uint8)
    width = len(pre) + m.shape[1] + len(suf)
    k = -(-width // 4)
    out = np.zeros((n, 4 * k), dtype=np.uint8)
    out[:, :len(pre)] = pre
    out[:, len(pre):len(pre) + m.shape[1]] = m
    out[:, len(pre) + m.shape[1]:width] = suf
    return out.view(np.uint32)


def _exact_decimals(x: np.ndarray) -> int | None:
    """The least ``d`` ≤ 9 with ``round(x, d) == x`` everywhere (non-finite values aside), or None."""
    finite = x[np.isfinite(x)]
    probe = finite[:: max(1, len(finite) // 1000)]
    with np.errstate(over="ignore", invalid="ignore"):
        for d in range(10):
            if np.array_equal(np.round(probe, d), probe) and np.array_equal(np.round(finite, d),
                                                                            finite):
                return d
    return None


def _int_words(v: np.ndarray, prefix: str, suffix: str) -> np.ndarray:
    v = np.asarray(v)
    if v.dtype.kind == "b":
        v = v.astype(np.uint8)
    lo, hi = (int(v.min()), int(v.max())) if len(v) else (0, 0)
    if lo >= 0 and hi < 1 << 16:  # flags, valid: a table of the texts of 0 … max
        texts = [str(i).encode() for i in range(hi + 1)]
        lut = np.zeros((hi + 1, max(map(len, texts))), dtype=np.uint8)
        for i, t in enumerate(texts):
            lut[i, :len(t)] = np.frombuffer(t, dtype=np.uint8)
        return _text_words(lut, prefix, suffix)[v.astype(np.intp)]
    return _text_words(_pyarrow_matrix(v), prefix, suffix)


def format_rows(columns: Mapping[str, np.ndarray], *, decimals: Mapping[str, int] | None = None,
                delimiter: str = ",") -> bytes:
    """The CSV text (no header) of equally long 1-D numeric columns, one line per row.

    Parameters
    ----------
    columns : mapping of str to ndarray (N,)
        Floats, integers or booleans.
    decimals : mapping of str to int, optional
        Float columns to round to so many decimals first.
    delimiter : str, default ","

    Returns
    -------
    bytes
        ``N`` lines ending in ``\\n``: what ``pyarrow.csv.write_csv`` (no header, no quoting)
        writes for the same (rounded) columns.
    """
    decimals = dict(decimals or {})
    names = list(columns)
    if not names:
        return b""
    parts: list[np.ndarray] = []
    for i, name in enumerate(names):
        v = np.asarray(columns[name])
        prefix = delimiter if i else ""
        if v.dtype.kind == "f":
            parts.append(_float_words(v, decimals.get(name), prefix))
            if i == len(names) - 1:
                parts.append(np.full((len(v), 1), _byte("\n"), dtype=np.uint32))
        else:
            parts.append(_int_words(v, prefix, "\n" if i == len(names) - 1 else ""))
    m = np.concatenate(parts, axis=1).view(np.uint8).reshape(-1)
    return np.compress(m != 0, m).tobytes()

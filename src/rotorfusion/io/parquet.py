"""Parquet recordings and outputs (optional: ``pip install rotorfusion[parquet]``, pyarrow).

Columns are found by name as in a CSV (:func:`rotorfusion.io.columns.find_columns`) and units as
in :func:`rotorfusion.io.csv.read_csv` (given, stated by the names, or found from the data).
Parquet keeps float64 bit for bit and reads a large recording many times faster than CSV text.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from ..conventions import Frame
from ._atomic import atomic_output
from .columns import Columns, find_columns
from .recording import Recording
from .stream import release_memory

__all__ = ["BATCH_ROWS", "ParquetInput", "dictionary_columns", "open_parquet", "read_parquet",
           "write_parquet"]

#: Rows decoded at a time by :func:`read_parquet`.
BATCH_ROWS = 1 << 16


def _pyarrow() -> Any:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ModuleNotFoundError as exc:
        raise ModuleNotFoundError("Parquet needs pyarrow: pip install 'rotorfusion[parquet]'",
                                  name="pyarrow") from exc
    return pa, pq


def read_parquet(
    path: str | os.PathLike[str],
    *,
    gyr: str | Sequence[str] | None = None,
    acc: str | Sequence[str] | None = None,
    mag: str | Sequence[str] | None = None,
    time: str | None = None,
    ref: str | Sequence[str] | None = None,
    no_mag: bool = False,
    gyr_unit: str | None = None,
    acc_unit: str | None = None,
    mag_unit: str | None = None,
    time_unit: str | None = None,
    rate: float | None = None,
    frame: Frame | str = Frame.ENU,
    progress: Any = None,
) -> Recording:
    """Read a Parquet recording: one row per sample, columns named as in a CSV.

    Parameters
    ----------
    path : str or path-like
    gyr, acc, mag, time, ref, no_mag, gyr_unit, acc_unit, mag_unit, time_unit, rate, frame
        As in :func:`rotorfusion.io.csv.read_csv`.
    progress : callable, optional
        Called once with the number of rows read.

    Returns
    -------
    Recording
        In rad/s, m/s², µT, s (``meta["lines"]`` holds the 1-based row numbers).

    Raises
    ------
    ModuleNotFoundError
        Without pyarrow.
    ValueError
        An unreadable file, missing or non-numeric columns, units the data cannot settle.
    """
    return open_parquet(path, gyr=gyr, acc=acc, mag=mag, time=time, ref=ref, no_mag=no_mag,
                        gyr_unit=gyr_unit, acc_unit=acc_unit, mag_unit=mag_unit,
                        time_unit=time_unit, rate=rate, frame=frame).read(progress=progress)


@dataclasses.dataclass
class ParquetInput:
    """A Parquet recording opened and its columns found, not yet read (:func:`open_parquet`).

    ``groups`` are the column indices of each array :meth:`read` fills, in the order of
    :func:`rotorfusion.io.csv.build_recording`: gyr, acc, (mag), (time, unless ``rate``), (ref).
    """

    pf: Any
    src: str
    names: list[str]
    columns: Columns
    groups: list[list[int]]
    rows: int
    rate: float | None
    frame: Frame | str
    given: dict[str, str | None]

    def read(self, *, progress: Any = None,
             on_rows: Callable[[list[np.ndarray], int], object] | None = None,
             on_units: Callable[[Mapping[str, str | None]], object] | None = None) -> Recording:
        """Read every row: the Recording of :func:`read_parquet`.

        Parameters
        ----------
        progress : callable, optional
            Called once with the number of rows read.
        on_rows : callable, optional
            Called as ``on_rows(parts, rows)`` each time more rows are in: ``parts`` are the
            arrays being filled as read (one per group, unconverted), of which the first
            ``rows`` rows are complete and do not change until ``on_units`` is called; for work
            that overlaps the read (:mod:`rotorfusion.overlap`).
        on_units : callable, optional
            Called with the units found from the whole recording, before ``parts`` are
            converted to SI units in place (they become the Recording's arrays).
        """
        from .csv import build_recording

        n, src = self.rows, self.src
        parts = [np.empty((n, len(g))) for g in self.groups]
        mov = None
        try:
            for done in _fill(self.pf, self.names, self.groups, parts, src):
                if on_rows is not None:
                    on_rows(parts, done)
            if self.columns.movement is not None:
                mov = np.asarray(_read_table(self.pf, [self.names[self.columns.movement]], src)
                                 .column(0).to_numpy(zero_copy_only=False)).astype(bool)
        finally:
            self.pf.close()
        if progress is not None:
            progress(n)
        release_memory()
        return build_recording(parts, np.arange(1, n + 1), self.names, self.columns, mov, src=src,
                               rate=self.rate, frame=self.frame, notes=[],
                               meta={"source": src, "format": "parquet"}, given=self.given,
                               on_units=on_units)


def open_parquet(
    path: str | os.PathLike[str],
    *,
    gyr: str | Sequence[str] | None = None,
    acc: str | Sequence[str] | None = None,
    mag: str | Sequence[str] | None = None,
    time: str | None = None,
    ref: str | Sequence[str] | None = None,
    no_mag: bool = False,
    gyr_unit: str | None = None,
    acc_unit: str | None = None,
    mag_unit: str | None = None,
    time_unit: str | None = None,
    rate: float | None = None,
    frame: Frame | str = Frame.ENU,
) -> ParquetInput:
    """Open a Parquet recording and find its columns (:func:`read_parquet` in two steps: this,
    then :meth:`ParquetInput.read`). The arguments and errors are those of :func:`read_parquet`.
    """
    from .csv import CsvError

    _, pq = _pyarrow()
    src = str(path)
    if time is not None and rate is not None:
        raise ValueError("give either a time column or a rate, not both")
    try:
        # (read through a 1 MB buffer, not pre-buffered: pre-buffering holds the bytes of a whole
        # row group, as large as the arrays, beside them)
        pf = pq.ParquetFile(path, pre_buffer=False, buffer_size=1 << 20)
        names = [str(n) for n in pf.schema_arrow.names]
    except Exception as exc:  # pyarrow raises its own ArrowInvalid, OSError …
        raise ValueError(f"{src}: not a readable Parquet file ({exc})") from None
    try:
        columns = find_columns(names, gyr=gyr, acc=acc, mag=mag, time=time, ref=ref, no_mag=no_mag)
        if columns.time is None and rate is None:
            raise ValueError(f"{src}: no time column and no rate; name the time column (time=..., "
                             "--time) or give the rate (rate=..., --rate)")
        n = pf.metadata.num_rows
        if n == 0:
            raise CsvError(src, None, "no data rows")
    except BaseException:
        pf.close()
        raise
    groups = [columns.gyr, columns.acc, *((columns.mag,) if columns.mag is not None else ()),
              *(((columns.time,),) if rate is None else ()),
              *((columns.ref,) if columns.ref is not None else ())]
    return ParquetInput(pf, src, names, columns, [list(g) for g in groups], n, rate, frame,
                        {"gyr": gyr_unit, "acc": acc_unit, "mag": mag_unit, "time": time_unit})


def _read_table(pf: Any, names: list[str], src: str) -> Any:
    try:
        return pf.read(columns=names)
    except Exception as exc:  # pyarrow's own errors: a damaged file
        raise ValueError(f"{src}: not a readable Parquet file ({exc})") from None


def _fill(pf: Any, names: list[str], groups: list[list[int]], parts: list[np.ndarray],
          src: str) -> Iterator[int]:
    """Fill ``parts`` (one (N, len(group)) float64 array per group of column indices) batch by
    batch, every needed column decoded at once (in parallel by pyarrow); yields the rows done."""
    n = len(parts[0])
    wanted = list(dict.fromkeys(names[c] for g in groups for c in g))
    at = {name: i for i, name in enumerate(wanted)}
    rows = 0
    try:
        for batch in pf.iter_batches(batch_size=BATCH_ROWS, columns=wanted, use_threads=True):
            k = batch.num_rows
            if rows + k > n:
                raise _Refused(f"{src}: not a readable Parquet file (its metadata says {n} rows, "
                               "its columns hold more)")
            for out, idx in zip(parts, groups, strict=True):
                for j, c in enumerate(idx):
                    col = batch.column(at[names[c]])
                    try:
                        out[rows:rows + k, j] = col.to_numpy(zero_copy_only=False)
                    except (TypeError, ValueError, ArithmeticError):
                        raise _Refused(f"{src}: column {names[c]!r} does not hold numbers "
                                       f"({col.type})") from None
            rows += k
            yield rows
    except _Refused as exc:
        raise ValueError(str(exc)) from None
    except Exception as exc:  # pyarrow's own errors: a damaged file
        raise ValueError(f"{src}: not a readable Parquet file ({exc})") from None
    if rows != n:
        raise ValueError(f"{src}: not a readable Parquet file (its metadata says {n} rows, its "
                         f"columns hold {rows})")


class _Refused(Exception):
    """What the batch loop finds wrong itself (raised out of it as a ValueError, its message
    as it is)."""


def dictionary_columns(schema: Any) -> list[str]:
    """The columns of a pyarrow ``schema`` worth dictionary encoding: all but the floats.

    Floats (times, quaternions, angles) hardly ever repeat: pyarrow would build a dictionary of
    each column chunk's first megabyte of values only to fall back to plain encoding, which costs
    more time than the filter (benchmarks/results/io.md) and makes the file larger.
    """
    import pyarrow.types as pt

    return [f.name for f in schema if not pt.is_floating(f.type)]


def write_parquet(path: str | os.PathLike[str], columns: Mapping[str, Any], *,
                  row_group_size: int | None = None) -> None:
    """Write equally long 1-D columns to a Parquet file, atomically (as :func:`write_csv`).

    Parameters
    ----------
    path : str or path-like
    columns : mapping of str to array_like (N,)
        Floats stay float64, booleans stay booleans, integers int64. Only the columns that are
        not floats are dictionary encoded (:func:`dictionary_columns`).
    row_group_size : int, optional
        Rows per row group (pyarrow's default: about a million).

    Raises
    ------
    ModuleNotFoundError
        Without pyarrow.
    ValueError
        Columns of different lengths or not 1-D.
    """
    pa, pq = _pyarrow()
    arrays = {}
    for name, values in columns.items():
        arr = np.asarray(values)
        if arr.ndim != 1:
            raise ValueError(f"column {name!r} must be 1-D, got shape {arr.shape}")
        arrays[name] = arr
    if len({len(a) for a in arrays.values()}) > 1:
        raise ValueError(f"columns must have equal lengths, got { {k: len(a) for k, a in arrays.items()} }")
    table = pa.table(arrays)
    with atomic_output(path, "wb") as f:
        pq.write_table(table, f, row_group_size=row_group_size,
                       use_dictionary=dictionary_columns(table.schema))

"""Parquet recordings and outputs (optional: ``pip install rotorfusion[parquet]``, pyarrow).

Columns are found by name as in a CSV (:func:`rotorfusion.io.columns.find_columns`) and units as
in :func:`rotorfusion.io.csv.read_csv` (given, stated by the names, or found from the data).
Parquet keeps float64 bit for bit and reads a large recording many times faster than CSV text.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..conventions import Frame
from ._atomic import atomic_output
from .columns import find_columns
from .recording import Recording
from .stream import release_memory

__all__ = ["dictionary_columns", "read_parquet", "write_parquet"]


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
    from .csv import CsvError, build_recording

    _, pq = _pyarrow()
    src = str(path)
    if time is not None and rate is not None:
        raise ValueError("give either a time column or a rate, not both")
    try:
        pf = pq.ParquetFile(path)
        names = [str(n) for n in pf.schema_arrow.names]
    except Exception as exc:  # pyarrow raises its own ArrowInvalid, OSError …
        raise ValueError(f"{src}: not a readable Parquet file ({exc})") from None
    columns = find_columns(names, gyr=gyr, acc=acc, mag=mag, time=time, ref=ref, no_mag=no_mag)
    if columns.time is None and rate is None:
        raise ValueError(f"{src}: no time column and no rate; name the time column (time=..., --time) "
                         "or give the rate (rate=..., --rate)")
    n = pf.metadata.num_rows
    if n == 0:
        raise CsvError(src, None, "no data rows")
    groups = [columns.gyr, columns.acc, *((columns.mag,) if columns.mag is not None else ()),
              *(((columns.time,),) if rate is None else ()),
              *((columns.ref,) if columns.ref is not None else ())]
    # every needed column in one read (pyarrow decodes them in parallel), then each quantity
    # copied into its own array, each column freed once copied
    parts = _read_groups(pf, names, [list(g) for g in groups], n, src)
    mov = None
    if columns.movement is not None:
        mov = np.asarray(_read_table(pf, [names[columns.movement]], src).column(0)
                         .to_numpy(zero_copy_only=False)).astype(bool)
    if progress is not None:
        progress(n)
    release_memory()
    return build_recording(parts, np.arange(1, n + 1), names, columns, mov, src=src, rate=rate,
                           frame=frame, notes=[], meta={"source": src, "format": "parquet"},
                           given={"gyr": gyr_unit, "acc": acc_unit, "mag": mag_unit,
                                  "time": time_unit})


def _read_table(pf: Any, names: list[str], src: str) -> Any:
    try:
        return pf.read(columns=names)
    except Exception as exc:  # pyarrow's own errors: a damaged file
        raise ValueError(f"{src}: not a readable Parquet file ({exc})") from None


def _read_groups(pf: Any, names: list[str], groups: list[list[int]], n: int,
                 src: str) -> list[np.ndarray]:
    """The column groups ``groups`` of a Parquet file, each as one C-contiguous (n, len(group))
    float64 array."""
    wanted = list(dict.fromkeys(names[c] for g in groups for c in g))
    table = _read_table(pf, wanted, src)
    if table.num_rows != n:
        raise ValueError(f"{src}: not a readable Parquet file (its metadata says {n} rows, its "
                         f"columns hold {table.num_rows})")
    cols = {name: table.column(i) for i, name in enumerate(wanted)}
    del table
    left = {name: sum(names[c] == name for g in groups for c in g) for name in wanted}
    parts = []
    for idx in groups:
        out = np.empty((n, len(idx)))
        for j, c in enumerate(idx):
            col = cols[names[c]]
            try:
                at = 0
                for chunk in col.chunks:
                    k = len(chunk)
                    out[at:at + k, j] = chunk.to_numpy(zero_copy_only=False)
                    at += k
            except (TypeError, ValueError, ArithmeticError):
                raise ValueError(f"{src}: column {names[c]!r} does not hold numbers ({col.type})") from None
            left[names[c]] -= 1
            if not left[names[c]]:
                del cols[names[c]], col  # (its memory back to pyarrow's pool)
        parts.append(out)
    return parts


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

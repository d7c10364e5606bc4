"""One recording in, one orientation file out: the steps ``run`` and ``batch`` share.

:func:`orientation_columns` turns a fusion result into the output table, :func:`write_orientation`
writes it as CSV, NPZ or Parquet (atomically), and :func:`process_file` does read → fuse → write
for one file with :class:`RunOptions`, returning a :class:`RunSummary`. ``rotorfusion run`` and
:func:`rotorfusion.batch.run_many` call the same functions, so a batch output is the ``run``
output of the same file, byte for byte.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["OUTPUT_SUFFIXES", "RunOptions", "RunSummary", "orientation_columns", "process_file",
           "write_orientation"]

OUTPUT_SUFFIXES = (".csv", ".npz", ".parquet")
#: Decimals of the CSV output's quaternion and Euler columns (``%.9f``, ``%.6f`` of old).
QUAT_DECIMALS, EULER_DECIMALS = 9, 6


@dataclass(frozen=True)
class RunOptions:
    """What ``rotorfusion run`` is told besides the input and output: picklable, for workers.

    Attributes
    ----------
    reader : mapping
        Keyword arguments of :func:`rotorfusion.io.read_recording` (columns, units, ``rate``,
        ``delimiter``, ``decimal``, ``no_mag``); None values are the reader's defaults.
    params : FilterParams or None
        None: :func:`rotorfusion.fuse`'s default for the mode.
    frame : str
        Earth frame of the output (ENU, NED, NWU).
    offline : bool
        Non-causal processing (``fuse(offline=True)``).
    euler : bool
        Add roll, pitch, yaw (degrees).
    chunk_rows : int or None
        Read, fuse and write a CSV or Parquet input this many rows at a time
        (:mod:`rotorfusion.chunked`); None: only inputs of more than ``STREAM_MIN_ROWS`` rows.
    """

    reader: Mapping[str, Any] = field(default_factory=dict)
    params: Any = None
    frame: str = "ENU"
    offline: bool = False
    euler: bool = False
    chunk_rows: int | None = None

    def key(self) -> str:
        """A text that changes whenever the output would (the resume check compares it)."""
        reader = {k: v for k, v in sorted(self.reader.items()) if v is not None and v is not False}
        params = None if self.params is None else self.params.to_dict()
        return repr((reader, params, self.frame.upper(), self.offline, self.euler))


@dataclass(frozen=True)
class RunSummary:
    """What one processed file gave: ``rows`` in and out, ``flagged`` (not ``valid``) rows,
    the reader's ``notes``, ``seconds`` taken."""

    rows: int
    flagged: int
    notes: tuple[str, ...] = ()
    seconds: float = 0.0


def orientation_columns(t: np.ndarray, result: Any, *, euler: bool = False) -> dict[str, np.ndarray]:
    """The output table of a fusion result: time, qw…qz, (roll, pitch, yaw), valid, flags."""
    from .quaternion import euler_from_quaternion

    q = result.quat
    table: dict[str, np.ndarray] = {"time": t, "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3]}
    if euler:
        with np.errstate(invalid="ignore"):
            eul = euler_from_quaternion(q, degrees=True)
        table.update(roll=eul[:, 0], pitch=eul[:, 1], yaw=eul[:, 2])
    table["valid"] = result.valid
    table["flags"] = result.flags
    return table


def write_orientation(out: str | os.PathLike[str], table: Mapping[str, np.ndarray], *, frame: str,
                      progress: Callable[[int], object] | None = None) -> None:
    """Write an :func:`orientation_columns` table by the suffix of ``out``, atomically.

    ``.csv``: quaternions rounded to 9 decimals and angles to 6, the time as the shortest text
    that reads back to it (pyarrow's writer when installed, else the Python one with ``%.9f``);
    ``.parquet``: every column as is; ``.npz``: ``time``, ``quat`` (N, 4), ``valid``, ``flags``,
    ``frame`` and, with angles, ``euler_deg`` (N, 3).
    """
    from .io import fast
    from .io.csv import write_csv
    from .io.npz import write_npz

    suffix = Path(out).suffix.lower()
    has_euler = "roll" in table
    if suffix == ".parquet":
        from .chunked import PARQUET_ROW_GROUP
        from .io.parquet import write_parquet

        # (uint16 flags whether or not rows were held, row groups of a fixed size: the bytes of
        # a chunked output)
        write_parquet(out, {**table, "flags": np.asarray(table["flags"]).astype(np.uint16)},
                      row_group_size=PARQUET_ROW_GROUP)
    elif suffix == ".npz":
        arrays: dict[str, Any] = {"time": table["time"],
                                  "quat": np.column_stack([table[k] for k in ("qw", "qx", "qy", "qz")]),
                                  "valid": table["valid"], "flags": table["flags"],
                                  "frame": np.array(frame)}
        if has_euler:
            arrays["euler_deg"] = np.column_stack([table[k] for k in ("roll", "pitch", "yaw")])
        write_npz(out, arrays)
    elif fast.available():
        decimals = {k: QUAT_DECIMALS for k in ("qw", "qx", "qy", "qz")}
        decimals.update({k: EULER_DECIMALS for k in ("roll", "pitch", "yaw") if has_euler})
        fast.write_columns_csv(out, table, decimals=decimals, progress=progress)
    else:
        formats = {k: f"%.{QUAT_DECIMALS}f" for k in ("qw", "qx", "qy", "qz")}
        formats.update({k: f"%.{EULER_DECIMALS}f" for k in ("roll", "pitch", "yaw") if has_euler})
        write_csv(out, table, formats=formats, progress=progress)


def process_file(src: Any, out: str | os.PathLike[str], options: RunOptions) -> RunSummary:
    """Read a recording, fuse it and write its orientations to ``out`` (atomically).

    A large input (or ``options.chunk_rows``) is streamed in chunks (:mod:`rotorfusion.chunked`);
    otherwise it is read whole, and a ``.csv`` or ``.parquet`` output is fused and written
    131,072 rows at a time (:func:`rotorfusion.chunked.fuse_and_write`: the same bytes), for a
    Parquet input while the file is still being read (:mod:`rotorfusion.overlap`).

    Parameters
    ----------
    src : path-like or sequence of path-like
        Anything :func:`rotorfusion.io.read_recording` reads.
    out : path-like
        ``.csv``, ``.npz`` or ``.parquet``.
    options : RunOptions

    Returns
    -------
    RunSummary

    Raises
    ------
    ValueError, OSError, ModuleNotFoundError
        What reading, fusing or writing raise (a damaged file, units the data cannot settle).
    """
    from . import chunked, overlap
    from .io import read_recording
    from .io.recording import fuse_recording

    if chunked.wants_chunks(src, out, options):
        return chunked.process_chunked(src, out, options,
                                       chunk_rows=options.chunk_rows or chunked.CHUNK_ROWS)
    t0 = time.perf_counter()
    if overlap.can_overlap(src, out, options):  # (a Parquet file: fused while it is read)
        try:
            rec, rows, flagged = overlap.fuse_while_reading(src, out, options)
        except overlap.FuseError as exc:
            raise exc.error from None
        return RunSummary(rows=len(rec) if rows is None else rows, flagged=flagged,
                          notes=tuple(rec.meta.get("notes", ())), seconds=time.perf_counter() - t0)
    rec = read_recording(src, **{k: v for k, v in options.reader.items() if v is not None},
                         frame=options.frame)
    if len(rec) == 0:
        raise ValueError(f"{src}: the recording has no samples")
    if not options.offline and Path(out).suffix.lower() in (".csv", ".parquet"):
        # fused and written a chunk at a time: the same bytes, without the filter's outputs
        # for the whole recording in memory
        rows, flagged = chunked.fuse_and_write(rec, out, options)
        return RunSummary(rows=rows, flagged=flagged, notes=tuple(rec.meta.get("notes", ())),
                          seconds=time.perf_counter() - t0)
    kwargs: dict[str, Any] = {"offline": True} if options.offline else {}
    result = fuse_recording(rec, params=options.params, frame=options.frame, **kwargs)
    table = orientation_columns(rec.time, result, euler=options.euler)
    write_orientation(out, table, frame=options.frame)
    return RunSummary(rows=len(rec), flagged=int((~result.valid).sum()),
                      notes=tuple(rec.meta.get("notes", ())), seconds=time.perf_counter() - t0)

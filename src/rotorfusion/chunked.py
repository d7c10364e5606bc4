"""Recordings larger than memory: read, fuse and write in chunks, the filter state carried across.

:func:`process_chunked` gives the output of :func:`rotorfusion.pipeline.process_file` (the same
rows, the same numbers bit for bit: the compiled filter's state vector is carried from chunk to
chunk, and ``run_pass`` on consecutive chunks with one state array equals one pass) while holding
only one chunk of input and output at a time, in buffers that are reused: the memory does not
grow with the length of the recording. Units not given nor stated by the column names are found
from the first chunk instead of the whole file.

Plain CSV files (pyarrow's streaming parser, fixed 1 MB blocks), Parquet files (row batches),
NPZ files with uncompressed members (each member's bytes read by row range) and BROAD HDF5
files (dataset slices) can be streamed; :func:`can_stream` tells. The outputs are written as
they come: CSV text appended, Parquet row groups of :data:`PARQUET_ROW_GROUP` rows through one
``ParquetWriter`` (so a chunked Parquet output is byte for byte the one-pass output too).
Offline (non-causal) processing needs the whole recording and is refused.

:class:`ChunkFuser` (the filter over consecutive chunks, held rows held) and :class:`OutputWriter`
are also what the one-pass path uses to fuse and write a recording already in memory, chunk by
chunk, so that the filter's outputs never exist for the whole recording at once.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from .pipeline import RunOptions, RunSummary, orientation_columns

__all__ = ["CHUNK_ROWS", "PARQUET_ROW_GROUP", "STREAM_MIN_ROWS", "ChunkFuser", "OutputWriter",
           "can_stream", "estimated_rows", "process_chunked", "wants_chunks"]

#: Rows per chunk by default (≈ 20 MB of a 10-column input; a chunk costs ~4× that in flight).
CHUNK_ROWS = 250_000
#: ``run`` and ``batch`` stream inputs estimated to hold more rows than this.
STREAM_MIN_ROWS = 20_000_000
#: Rows per row group of a Parquet output (one-pass and chunked alike).
PARQUET_ROW_GROUP = 1 << 18
#: Rows fused and written at a time by :func:`fuse_and_write` (a recording read whole).
WRITE_ROWS = 1 << 17
#: Threads that format CSV text (at most 2: the filter and the reader want a core too).
WRITE_THREADS = max(1, min(2, os.cpu_count() or 1))


def _kind(path: Path) -> str | None:
    s = path.suffix.lower()
    if s in (".parquet", ".pq"):
        return "parquet"
    if s in (".csv", ".tsv", ".txt"):
        return "csv"
    if s == ".npz":
        return "npz"
    if s in (".hdf5", ".h5"):
        return "hdf5"
    return None


def can_stream(src: Any) -> bool:
    """Whether ``src`` is one CSV, Parquet, NPZ or BROAD HDF5 file (what :func:`process_chunked`
    reads; a CSV file must also be plain, an NPZ file uncompressed, which it checks itself)."""
    if not isinstance(src, (str, os.PathLike)) or str(src) == "-":
        return False
    p = Path(src)
    return p.is_file() and _kind(p) is not None


def estimated_rows(src: Any) -> int:
    """Rows of a CSV (from its size and first lines), Parquet (its metadata), NPZ (its ``gyr``
    header) or HDF5 file (the ``imu_gyr`` dataset); 0 otherwise."""
    if not can_stream(src):
        return 0
    p = Path(src)
    kind = _kind(p)
    try:
        if kind == "parquet":
            import pyarrow.parquet as pq

            return int(pq.ParquetFile(p).metadata.num_rows)
        if kind == "npz":
            from .io.stream import npz_members

            members = npz_members(p) or {}
            gyr = members.get("gyr") or members.get("imu_gyr")
            return int(gyr.shape[0]) if gyr is not None and gyr.shape else 0
        if kind == "hdf5":
            from .io.broad import _import_h5py

            with _import_h5py().File(p, "r") as f:
                return int(f["imu_gyr"].shape[0]) if "imu_gyr" in f else 0
    except Exception:  # unreadable, or h5py missing: the reader will say why
        return 0
    with open(p, "rb") as f:
        head = f.read(1 << 16)
    if not head:
        return 0
    return int(os.path.getsize(p) * max(head.count(b"\n"), 1) / len(head))


def wants_chunks(src: Any, out: Any, options: RunOptions) -> bool:
    """Whether ``src`` is to be processed in chunks: asked (``options.chunk_rows``), or a file
    that can be streamed with more than :data:`STREAM_MIN_ROWS` rows, with an output that can be
    appended (CSV, Parquet) and not offline."""
    if options.offline or Path(out).suffix.lower() not in (".csv", ".parquet") or not can_stream(src):
        return False
    return options.chunk_rows is not None or estimated_rows(src) > STREAM_MIN_ROWS


# --- sources: batches of raw numbers ------------------------------------------------------------

@dataclasses.dataclass
class _Source:
    """A recording as batches: ``batches`` yields lists of 1-D columns (gyr x y z, acc …, mag …,
    time), ``widths`` groups them; ``scales`` (None: found from the first chunk by
    ``build_recording`` with ``names``/``columns``/``lines_before``/``fmt``), ``rate``,
    ``strict`` (a time that does not increase is an error, not a held row) and ``frame``."""

    batches: Iterator[Sequence[np.ndarray]]
    widths: list[int]
    rate: float | None
    names: Sequence[str] = ()
    columns: Any = None
    lines_before: int = 0
    fmt: str = ""
    scales: dict[str, float | None] | None = None
    strict: bool = False
    frame: str | None = None
    close: Callable[[], None] | None = None


def _widths(has_mag: bool, timed: bool) -> list[int]:
    return [3, 3, *((3,) if has_mag else ()), *((1,) if timed else ())]


def _table_columns(names: Sequence[str], r: Any, src: str) -> tuple[Any, list[int]]:
    from .io.columns import find_columns

    columns = find_columns(names, gyr=r.get("gyr"), acc=r.get("acc"), mag=r.get("mag"),
                           time=r.get("time"), ref=r.get("ref"), no_mag=bool(r.get("no_mag")))
    if columns.time is None and r.get("rate") is None:
        raise ValueError(f"{src}: no time column and no rate; name the time column or give the rate")
    # (the reference and movement columns do not enter the output: not read)
    columns = dataclasses.replace(columns, ref=None, movement=None)
    picks = [*columns.gyr, *columns.acc, *(columns.mag or ()),
             *((columns.time,) if r.get("rate") is None else ())]
    return columns, picks


def _csv_source(path: Path, options: RunOptions, chunk_rows: int) -> _Source:
    import io as _io

    import pyarrow as pa

    from .io import fast
    from .io.columns import resolve_units
    from .io.csv import _Source as CsvText
    from .io.text import choose_encoding, open_binary

    r = options.reader
    src = str(path)
    with open_binary(path) as (head, binary, compression):
        encoding, bad = choose_encoding(head)
        if compression is not None or encoding != "utf-8-sig" or bad is not None:
            raise ValueError(f"{src}: only plain UTF-8 CSV files are read in chunks; this one is "
                             f"{compression or encoding}")
        text = CsvText(_io.TextIOWrapper(binary, encoding=encoding, newline=""), src, encoding)  # type: ignore[arg-type]
        text.start(r.get("delimiter"), r.get("decimal"))
    names, layout = text.names, text.layout
    columns, picks = _table_columns(names, r, src)
    resolve_units(columns, gyr_unit=r.get("gyr_unit"), acc_unit=r.get("acc_unit"),
                  time_unit=r.get("time_unit"), mag_unit=r.get("mag_unit"))
    offset = fast.plain_csv_offset(path, text.first_line, layout.delimiter, scan=False)
    if offset is None:
        raise ValueError(f"{src}: not a plain CSV file (space-delimited, quoted, not ASCII or with "
                         "blank lines): read it whole")

    def gen() -> Iterator[Sequence[np.ndarray]]:
        checked = False
        try:
            for cols, _ in fast.csv_batches(path, offset, ncols=len(names), picks=picks,
                                            delimiter=layout.delimiter, decimal=layout.decimal):
                if not checked and len(cols[0]) and fast.empty_rows([c[:, None] for c in cols]):
                    if fast.has_blank_lines(path, offset):
                        raise ValueError(f"{src}: not a plain CSV file (it has blank lines): "
                                         "read it whole")
                    checked = True  # (no blank line anywhere: rows of empty fields are rows)
                yield cols
        except fast.NotPlain:
            raise ValueError(f"{src}: not a plain CSV file (quoted or not ASCII): read it "
                             "whole") from None
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
            raise ValueError(f"{src}: a row does not parse ({exc}); read the file whole "
                             "(without chunks) to find and handle it") from None

    return _Source(gen(), _widths(columns.mag is not None, r.get("rate") is None), r.get("rate"),
                   names, columns, text.first_line, "csv")


def _parquet_source(path: Path, options: RunOptions, chunk_rows: int) -> _Source:
    import pyarrow.parquet as pq

    r = options.reader
    src = str(path)
    for k in ("delimiter", "decimal"):
        if r.get(k) is not None:
            raise ValueError(f"{path.name}: the option {k} does not apply to Parquet files")
    try:
        # (read through a 1 MB buffer, not pre-buffered: with pre-buffering, pyarrow's memory
        # grows by a row group's worth with every row group read)
        pf = pq.ParquetFile(path, pre_buffer=False, buffer_size=1 << 20)
    except Exception as exc:  # pyarrow's own errors
        raise ValueError(f"{src}: not a readable Parquet file ({exc})") from None
    names = [str(n) for n in pf.schema_arrow.names]
    columns, picks = _table_columns(names, r, src)
    wanted = list(dict.fromkeys(names[c] for c in picks))

    def gen() -> Iterator[Sequence[np.ndarray]]:
        for batch in pf.iter_batches(batch_size=min(chunk_rows, 1 << 16), columns=wanted):
            cols = []
            for c in picks:
                col = batch.column(names[c])
                try:
                    cols.append(np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64))
                except (TypeError, ValueError):
                    raise ValueError(f"{src}: column {names[c]!r} does not hold numbers "
                                     f"({col.type})") from None
            yield cols
        pf.close()

    return _Source(gen(), _widths(columns.mag is not None, r.get("rate") is None), r.get("rate"),
                   names, columns, 0, "parquet", close=pf.close)


def _npz_source(path: Path, options: RunOptions, chunk_rows: int) -> _Source:
    from .io.columns import ACC_UNITS, GYR_UNITS, TIME_UNITS
    from .io.npz import _ALIASES, _unit
    from .io.stream import npz_members, read_npz_rows

    r = options.reader
    src = str(path)
    bad = [k for k in ("gyr", "acc", "mag", "time", "ref", "mag_unit", "delimiter", "decimal")
           if r.get(k) is not None]
    if bad:
        raise ValueError(f"{path.name}: the option(s) {', '.join(bad)} do not apply to NPZ files")
    members = npz_members(path)
    if members is None:
        raise ValueError(f"{src}: a compressed NPZ file cannot be read in chunks: read it whole")

    def get(key: str) -> Any:
        hits = [k for k in _ALIASES[key] if k in members]
        if len(hits) > 1:
            raise ValueError(f"{src}: both {hits[0]!r} and {hits[1]!r} are present; keep one")
        return members[hits[0]] if hits else None

    gyr, acc = get("gyr"), get("acc")
    if gyr is None or acc is None:
        raise ValueError(f"{src}: no 'gyr' or 'acc' array; read it whole to see what it holds")
    mag = None if r.get("no_mag") else get("mag")
    t, rate_m, frame_m = get("time"), get("rate"), get("frame")
    n = gyr.shape[0] if gyr.shape else 0
    for name, m, width in (("gyr", gyr, 3), ("acc", acc, 3), ("mag", mag, 3), ("time", t, None)):
        if m is None:
            continue
        if m.dtype.kind not in "biuf" or len(m.shape) != (1 if width is None else 2) or (
                width is not None and m.shape[1] != width):
            raise ValueError(f"{src}: {name!r} is not a ({'N' if width is None else f'N, {width}'}) "
                             "array of numbers; read the file whole for the details")
        if m.shape[0] != n:
            raise ValueError(f"{src}: {name!r} has {m.shape[0]} rows but 'gyr' has {n} rows")
    rate = r.get("rate")
    f = open(path, "rb")
    if rate is None and t is None:
        if rate_m is None:
            f.close()
            raise ValueError(f"{src}: no 'time' array and no 'rate'; give the rate")
        rate = float(read_npz_rows(f, rate_m, 0, 1).reshape(-1)[0])
    frame = None
    if frame_m is not None:
        frame = str(np.load(path, allow_pickle=False)["frame"])
    timed = rate is None
    parts = [gyr, acc, *((mag,) if mag is not None else ()), *((t,) if timed else ())]

    def gen() -> Iterator[Sequence[np.ndarray]]:
        try:
            for lo in range(0, n, chunk_rows):
                hi = min(n, lo + chunk_rows)
                cols: list[np.ndarray] = []
                for m in parts:
                    block = read_npz_rows(f, m, lo, hi).astype(np.float64, copy=False)
                    cols.extend([block] if block.ndim == 1 else [block[:, j] for j in range(block.shape[1])])
                yield cols
        finally:
            f.close()

    scales = {"gyr": _unit("gyr_unit", r.get("gyr_unit"), GYR_UNITS),
              "acc": _unit("acc_unit", r.get("acc_unit"), ACC_UNITS), "mag": None,
              "time": _unit("time_unit", r.get("time_unit"), TIME_UNITS) if timed else None}
    return _Source(gen(), _widths(mag is not None, timed), rate, scales=scales, strict=True,
                   frame=frame, close=f.close)


def _hdf5_source(path: Path, options: RunOptions, chunk_rows: int) -> _Source:
    from .io.broad import _import_h5py

    bad = [k for k, v in options.reader.items() if v is not None and v is not False and k != "no_mag"]
    if bad:
        raise ValueError(f"{path.name}: the option(s) {', '.join(bad)} do not apply to BROAD HDF5 files")
    h5py = _import_h5py()
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{path} is not a readable HDF5 file: {exc}") from exc
    try:
        sets = [f[k] for k in ("imu_gyr", "imu_acc", *(() if options.reader.get("no_mag") else
                                                       ("imu_mag",)))]
        rate = float(np.asarray(f.attrs["sampling_rate"]).reshape(-1)[0])
    except (KeyError, TypeError, ValueError, OSError) as exc:
        f.close()
        raise ValueError(f"{path} is not a BROAD trial ({exc}): read it whole for the details") from None
    n = sets[0].shape[0]
    if any(d.ndim != 2 or d.shape != (n, 3) for d in sets):
        f.close()
        raise ValueError(f"{path}: the imu datasets must have shape (N, 3) each")

    def gen() -> Iterator[Sequence[np.ndarray]]:
        try:
            for lo in range(0, n, chunk_rows):
                hi = min(n, lo + chunk_rows)
                cols: list[np.ndarray] = []
                for d in sets:
                    block = np.asarray(d[lo:hi], dtype=np.float64)
                    cols.extend(block[:, j] for j in range(3))
                yield cols
        finally:
            f.close()

    return _Source(gen(), _widths(len(sets) == 3, False), rate,
                   scales={"gyr": 1.0, "acc": 1.0, "mag": None, "time": None}, frame=None,
                   close=f.close)


# --- the filter over chunks ---------------------------------------------------------------------

class ChunkFuser:
    """The filter run over consecutive chunks of one recording, its state carried.

    Each call takes the next rows (SI units) and gives their output rows: what one pass of
    :func:`rotorfusion.io.fuse_recording` over the whole recording gives for them, bit for bit
    (rows whose time does not advance past every earlier one are held: the orientation of the
    row before, flagged :data:`~rotorfusion.io.recording.FLAG_HELD`).

    Parameters
    ----------
    params : FilterParams or None
    frame : str
    rate : float or None
        Sampling rate, Hz; None: the chunks bring the times.
    src : str
        For messages.
    strict : bool, default False
        A time that does not increase is an error (NPZ) instead of a held row.
    """

    def __init__(self, params: Any, frame: str, rate: float | None, src: str,
                 strict: bool = False) -> None:
        from .conventions import Frame
        from .filters import FilterParams
        from .filters.coefficients import initial_state as _initial_state
        from .filters.coefficients import time_steps as _time_steps

        self.params = params if params is not None else FilterParams()
        self.frame = Frame.parse(frame)
        self.rate, self.src, self.strict = rate, src, strict
        self.dt_rate = None if rate is None else _time_steps(rate, None, 0, "timestamps")
        self.st = _initial_state(None, self.frame)
        self.rows = 0
        self.t_max = -np.inf  # the latest time so far (rows not past it are held)
        self.t_last: float | None = None  # the time of the last row fused
        self.q_last = np.full(4, np.nan)
        self.started = False  # whether a row has been fused (held rows before it are uninitialised)

    def __call__(self, g: np.ndarray, a: np.ndarray, m: np.ndarray | None, t: np.ndarray | None,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(time (n,), quat (n, 4), flags (n,) uint16)`` of the next ``n`` rows."""
        from .filters import kernel as K
        from .filters.engine import run_pass
        from .io.recording import FLAG_HELD

        n = len(g)
        if t is not None:
            if self.strict:
                self._check_increasing(t)
            if n and t[0] > self.t_max and np.isfinite(t[-1]) and bool(np.all(t[1:] > t[:-1])):
                held = np.zeros(n, dtype=bool)  # (the usual case, in one pass: increasing)
                self.t_max = float(t[-1])
            else:
                finite = np.where(np.isfinite(t), t, -np.inf)
                before = np.concatenate(([self.t_max], np.maximum.accumulate(finite)[:-1]))
                before = np.maximum(before, self.t_max)
                with np.errstate(invalid="ignore"):
                    held = ~(np.isfinite(t) & (t > before))  # (+inf is not a time)
                self.t_max = max(self.t_max, float(finite.max()))
            keep = ~held
            tk = t[keep] if held.any() else t
            dt = np.empty(tk.size)
            if tk.size:
                if self.t_last is None:
                    if tk.size < 2:
                        raise ValueError(f"{self.src}: the first chunk has fewer than 2 rows whose "
                                         "time advances; give the rate")
                    dt[1:] = np.diff(tk)
                    dt[0] = dt[1]
                else:
                    dt[0] = tk[0] - self.t_last
                    dt[1:] = np.diff(tk)
                self.t_last = float(tk[-1])
            time_col = t
        else:
            held = np.zeros(n, dtype=bool)
            keep = ~held
            dt = self.dt_rate  # type: ignore[assignment]
            time_col = (self.rows + np.arange(n)) / self.rate  # type: ignore[operator]  # (= np.arange(N) / rate)
        c = np.ascontiguousarray
        if held.any():
            res = run_pass(c(g[keep]), c(a[keep]), None if m is None else c(m[keep]), dt,
                           self.params, self.frame, self.st) if keep.any() else None
            q: np.ndarray = np.empty((n, 4))
            flags = np.empty(n, dtype=np.uint16)
            idx = np.flatnonzero(keep)
            src_i = np.searchsorted(idx, np.arange(n), side="right") - 1
            if res is not None:
                q[keep] = res.quat
                flags[keep] = res.flags
            first = src_i < 0
            prev_row = idx[np.maximum(src_i, 0)] if idx.size else np.zeros(n, dtype=np.intp)
            q[~keep] = np.where(first[~keep, None], self.q_last, q[prev_row][~keep])
            flags[~keep] = FLAG_HELD | K.FLAG_GYR_INVALID | np.where(
                first[~keep] & (not self.started), K.FLAG_UNINITIALIZED, 0)
        else:
            res = run_pass(c(g), c(a), None if m is None else c(m), dt, self.params, self.frame,
                           self.st)
            q, flags = res.quat, res.flags
        self.started = self.started or bool(keep.any())
        if n:
            self.q_last = q[-1].copy()
        self.rows += n
        return time_col, q, flags

    def _check_increasing(self, t: np.ndarray) -> None:
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            raise ValueError(f"{self.src}: time[{self.rows + bad[0]}] is {t[bad[0]]}, not a "
                             "finite number")
        prev = np.concatenate(([self.t_max], t[:-1]))
        steps = np.flatnonzero(t <= prev)
        if steps.size:
            i = int(steps[0])
            raise ValueError(f"{self.src}: the time does not increase at row {self.rows + i}: "
                             f"time[{self.rows + i}] = {t[i]!r} after time[{self.rows + i - 1}] = "
                             f"{prev[i]!r}")


class OutputWriter:
    """Orientation tables appended to a ``.csv`` or ``.parquet`` output, written atomically.

    CSV: the text of :func:`rotorfusion.pipeline.write_orientation` (quaternions rounded to 9
    decimals, angles to 6), formatted by worker threads while the next chunk is fused. Parquet:
    row groups of exactly :data:`PARQUET_ROW_GROUP` rows, whatever the chunks, through one
    ``ParquetWriter``. Use as a context manager: the output appears (renamed) only when the block
    completes.
    """

    def __init__(self, out: str | os.PathLike[str], *, euler: bool) -> None:
        self.out = Path(out)
        self.euler = euler
        self.parquet = self.out.suffix.lower() == ".parquet"
        self._pending: list[Any] = []  # Parquet: tables not yet in a row group
        self._have = 0
        self._texts: list[Any] = []  # futures of CSV text blocks or Parquet row groups, in order
        self._pq: Any = None
        self._csv: Any = None
        self._pool: ThreadPoolExecutor | None = None
        self._decimals: dict[str, int] = {}

    def __enter__(self) -> OutputWriter:
        from contextlib import ExitStack

        from .io._atomic import atomic_output

        self._stack = ExitStack()
        self.f = self._stack.enter_context(atomic_output(self.out, "wb"))
        return self

    def write(self, time_col: np.ndarray, q: np.ndarray, flags: np.ndarray) -> None:
        """Append rows (the time is copied: the caller may reuse its buffer)."""
        from .filters import kernel as K

        valid = (flags & K.FLAGS_INVALID) == 0
        table = orientation_columns(np.array(time_col, dtype=np.float64),
                                    _Result(q, valid, flags), euler=self.euler)
        if self.parquet:
            self._write_parquet(table)
        else:
            self._write_csv(table)

    def _write_csv(self, table: dict[str, np.ndarray]) -> None:
        from .io.csvtext import format_rows
        from .io.fast import WRITE_CHUNK_ROWS
        from .pipeline import EULER_DECIMALS, QUAT_DECIMALS

        if self._pool is None:
            dec = {k: QUAT_DECIMALS for k in ("qw", "qx", "qy", "qz")}
            dec.update({k: EULER_DECIMALS for k in ("roll", "pitch", "yaw")})
            self._decimals = dec
            self.f.write((",".join(table) + "\n").encode())
            # blocks of text formatted by worker threads (numpy lets go of the GIL) while the
            # next chunk is fused; written in order
            self._pool = ThreadPoolExecutor(WRITE_THREADS, thread_name_prefix="rotorfusion-write")
        n = len(table["time"])
        for lo in range(0, n, WRITE_CHUNK_ROWS):
            block = {k: v[lo:lo + WRITE_CHUNK_ROWS] for k, v in table.items()}
            self._texts.append(self._pool.submit(format_rows, block, decimals=self._decimals))
            while len(self._texts) > 2 * WRITE_THREADS:
                self.f.write(self._texts.pop(0).result())

    def _wait(self) -> None:
        while self._texts:
            done = self._texts.pop(0).result()
            if done is not None:  # (CSV text; a Parquet row group is written by its task)
                self.f.write(done)

    def _write_parquet(self, table: dict[str, np.ndarray]) -> None:
        import pyarrow as pa

        t = pa.table({k: (np.asarray(v).astype(np.uint16) if k == "flags" else v)
                      for k, v in table.items()})
        self._pending.append(t)
        self._have += t.num_rows
        while self._have >= PARQUET_ROW_GROUP:
            self._flush_group(PARQUET_ROW_GROUP)

    def _flush_group(self, rows: int) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        from .io.parquet import dictionary_columns

        whole = pa.concat_tables(self._pending)
        group, rest = whole.slice(0, rows), whole.slice(rows)
        if self._pq is None:
            self._pq = pq.ParquetWriter(self.f, group.schema,
                                        use_dictionary=dictionary_columns(group.schema))
            # (row groups encoded and written by a worker thread while the next rows are fused)
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="rotorfusion-write")
        self._wait()  # one row group in flight, in order
        self._texts.append(self._pool.submit(self._write_group, group.combine_chunks(), rows))  # type: ignore[union-attr]
        self._pending = [rest] if rest.num_rows else []
        self._have -= rows

    def _write_group(self, group: Any, rows: int) -> None:
        """One row group encoded and written (on the writer's thread), and sent on to the disk
        at once: the fsync before the rename then waits for the last one only."""
        self._pq.write_table(group, row_group_size=rows)
        self.f.flush()
        getattr(os, "fdatasync", os.fsync)(self.f.fileno())  # (no fdatasync on macOS, Windows)

    def __exit__(self, *exc: Any) -> None:
        import sys

        try:
            if exc[0] is None:
                self._wait()  # (a failed write of the worker raises here)
                if self.parquet:
                    if self._have:
                        self._flush_group(self._have)
                    self._wait()
                    if self._pq is not None:
                        self._pq.close()
        except BaseException:
            exc = sys.exc_info()
            raise
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
            if exc[0] is not None and self._pq is not None and self._pq.is_open:
                with contextlib.suppress(Exception):  # (into the file about to be removed)
                    self._pq.close()
            # the temporary file is renamed only when everything above succeeded
            self._stack.__exit__(*exc)


@dataclasses.dataclass(frozen=True)
class _Result:
    quat: np.ndarray
    valid: np.ndarray
    flags: np.ndarray


def fuse_and_write(rec: Any, out: str | os.PathLike[str], options: RunOptions, *,
                   chunk_rows: int = WRITE_ROWS,
                   progress: Callable[[int], object] | None = None) -> tuple[int, int]:
    """Fuse a :class:`~rotorfusion.io.Recording` in memory and write its orientations to a
    ``.csv`` or ``.parquet`` output, ``chunk_rows`` rows at a time (the filter's outputs exist for
    one chunk only). The output is that of ``fuse_recording`` + ``write_orientation``, byte for
    byte. Returns ``(rows, flagged)``."""
    fuser = ChunkFuser(options.params, options.frame, rec.rate, str(rec.meta.get("source", rec.name)))
    n = len(rec)
    if rec.timestamps is not None:
        held = rec.held
        if (held is None or not held.any()) and n == 1:
            raise ValueError("timestamps needs at least 2 samples to define a time step")
    flagged = 0
    with OutputWriter(out, euler=options.euler) as writer:
        for lo in range(0, n, chunk_rows):
            hi = min(n, lo + chunk_rows)
            t = None if rec.timestamps is None else rec.timestamps[lo:hi]
            time_col, q, flags = fuser(rec.gyr[lo:hi], rec.acc[lo:hi],
                                       None if rec.mag is None else rec.mag[lo:hi], t)
            writer.write(time_col, q, flags)
            flagged += int(np.count_nonzero(flags & _invalid_bits()))
            if progress is not None:
                progress(hi - lo)
    return n, flagged


def _invalid_bits() -> int:
    from .filters import kernel as K

    return int(K.FLAGS_INVALID)


def _open_source(path: Path, options: RunOptions, chunk_rows: int) -> _Source:
    kind = _kind(path)
    opener = {"csv": _csv_source, "parquet": _parquet_source, "npz": _npz_source,
              "hdf5": _hdf5_source}.get(kind or "")
    if opener is None:
        raise ValueError(f"{path.name}: only CSV, Parquet, NPZ and BROAD HDF5 files are read in chunks")
    return opener(path, options, chunk_rows)


def process_chunked(src: str | os.PathLike[str], out: str | os.PathLike[str], options: RunOptions, *,
                    chunk_rows: int = CHUNK_ROWS,
                    progress: Callable[[int], object] | None = None) -> RunSummary:
    """Read, fuse and write a recording ``chunk_rows`` rows at a time, in bounded memory.

    Parameters
    ----------
    src : path-like
        A plain CSV file, a Parquet file, an NPZ file with uncompressed members or a BROAD HDF5
        file (:func:`can_stream`).
    out : path-like
        ``.csv`` or ``.parquet`` (written atomically).
    options : RunOptions
        As for :func:`rotorfusion.pipeline.process_file`; ``offline`` is refused.
    chunk_rows : int, default CHUNK_ROWS
    progress : callable, optional
        Called with the rows of each chunk done.

    Returns
    -------
    RunSummary
        Its notes include the units found from the first chunk.

    Raises
    ------
    ValueError
        Offline mode, an output that is not CSV or Parquet, a row that does not parse, a
        compressed NPZ file, the reader's errors of the first chunk.
    """
    from .io.columns import ACC_UNITS, GYR_UNITS, MAG_UNITS, TIME_UNITS
    from .io.csv import build_recording
    from .io.stream import chunks

    t0 = time.perf_counter()
    path, outp = Path(src), Path(out)
    if options.offline:
        raise ValueError("offline processing needs the whole recording; it cannot run in chunks")
    if outp.suffix.lower() not in (".csv", ".parquet"):
        raise ValueError(f"output {outp.name!r}: chunks are written to .csv or .parquet only")
    if chunk_rows < 2:
        raise ValueError(f"chunk_rows must be at least 2, got {chunk_rows}")
    source = _open_source(path, options, chunk_rows)
    r = options.reader
    rate = source.rate
    frame = options.frame
    fuser = ChunkFuser(options.params, frame, rate, str(path), strict=source.strict)
    flagged = 0
    notes: list[str] = []
    scale = source.scales
    has_mag = len(source.widths) > 2 and source.widths[2] == 3
    try:
        with OutputWriter(outp, euler=options.euler) as writer:
            for parts in chunks(source.batches, source.widths, chunk_rows):
                n = len(parts[0])
                if scale is None:  # the first chunk: units found as the whole-file reader would
                    # (copies: build_recording converts the arrays it is given in place)
                    rec = build_recording([p.copy() for p in parts],
                                          np.arange(source.lines_before + 1,
                                                           source.lines_before + 1 + n),
                                          source.names, source.columns, None, src=str(path),
                                          rate=rate, frame=frame, notes=[],
                                          meta={"source": str(path), "format": source.fmt},
                                          given={"gyr": r.get("gyr_unit"), "acc": r.get("acc_unit"),
                                                 "mag": r.get("mag_unit"), "time": r.get("time_unit")})
                    units = rec.meta["units"]
                    notes.extend(rec.meta["notes"])
                    scale = {"gyr": GYR_UNITS[units["gyr"]], "acc": ACC_UNITS[units["acc"]],
                             "mag": None if units["mag"] is None else MAG_UNITS[units["mag"]],
                             "time": None if rate is not None else TIME_UNITS[units["time"]]}
                    del rec
                # (in place: the chunk buffers are ours, refilled for the next chunk)
                with np.errstate(over="ignore", invalid="ignore"):
                    g, a = _scale(parts[0], scale["gyr"]), _scale(parts[1], scale["acc"])
                    m = _scale(parts[2], scale["mag"]) if has_mag else None
                    t = None if rate is not None else _scale(parts[-1], scale["time"])[:, 0]
                time_col, q, flags = fuser(g, a, m, t)
                writer.write(time_col, q, flags)
                flagged += int(np.count_nonzero(flags & _invalid_bits()))
                if progress is not None:
                    progress(n)
            if fuser.rows == 0:
                raise ValueError(f"{src}: no data rows")
    finally:
        if source.close is not None:
            source.close()
    notes.append(f"read and fused in chunks of {chunk_rows:,} rows" +
                 ("; units from the first chunk" if source.scales is None else ""))
    return RunSummary(rows=fuser.rows, flagged=flagged, notes=tuple(notes),
                      seconds=time.perf_counter() - t0)


def _scale(x: np.ndarray, factor: float | None) -> np.ndarray:
    if factor is not None and factor != 1.0:
        np.multiply(x, factor, out=x)
    return x

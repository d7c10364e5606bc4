"""Recordings larger than memory: read, fuse and write in chunks, the filter state carried across.

:func:`process_chunked` gives the output of :func:`rotorfusion.pipeline.process_file` (the same
rows, the same numbers bit for bit: the compiled filter's state vector is carried from chunk to
chunk, and ``run_pass`` on consecutive chunks with one state array equals one pass) while holding
only one chunk of input and output at a time. Units not given nor stated by the column names
are found from the first chunk (a million rows: hours of data) instead of the whole file.

Plain CSV files (pyarrow's streaming reader) and Parquet files (row batches) can be streamed;
:func:`can_stream` tells. Offline (non-causal) processing needs the whole recording and is refused.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from .pipeline import RunOptions, RunSummary, orientation_columns

__all__ = ["CHUNK_ROWS", "STREAM_MIN_ROWS", "can_stream", "estimated_rows", "process_chunked",
           "wants_chunks"]

#: Rows per chunk by default (≈ 20 MB of a 10-column input; a chunk costs ~5× that in flight).
CHUNK_ROWS = 250_000
#: ``run`` and ``batch`` stream inputs estimated to hold more rows than this.
STREAM_MIN_ROWS = 20_000_000


def _kind(path: Path) -> str | None:
    s = path.suffix.lower()
    if s in (".parquet", ".pq"):
        return "parquet"
    if s in (".csv", ".tsv", ".txt"):
        return "csv"
    return None


def can_stream(src: Any) -> bool:
    """Whether ``src`` is one plain CSV or Parquet file (what :func:`process_chunked` reads)."""
    if not isinstance(src, (str, os.PathLike)) or str(src) == "-":
        return False
    p = Path(src)
    return p.is_file() and _kind(p) is not None


def estimated_rows(src: Any) -> int:
    """Rows of a CSV (from its size and first lines) or Parquet file (its metadata); 0 otherwise."""
    if not can_stream(src):
        return 0
    p = Path(src)
    if _kind(p) == "parquet":
        try:
            import pyarrow.parquet as pq

            return int(pq.ParquetFile(p).metadata.num_rows)
        except Exception:  # unreadable: the reader will say why
            return 0
    with open(p, "rb") as f:
        head = f.read(1 << 16)
    if not head:
        return 0
    return int(os.path.getsize(p) * max(head.count(b"\n"), 1) / len(head))


def wants_chunks(src: Any, out: Any, options: RunOptions) -> bool:
    """Whether ``src`` is to be processed in chunks: asked (``options.chunk_rows``), or a CSV or
    Parquet file of more than :data:`STREAM_MIN_ROWS` rows, with an output that can be appended
    (CSV, Parquet) and not offline."""
    if options.offline or Path(out).suffix.lower() not in (".csv", ".parquet") or not can_stream(src):
        return False
    return options.chunk_rows is not None or estimated_rows(src) > STREAM_MIN_ROWS


# --- chunks of raw numbers ----------------------------------------------------------------------

def _csv_chunks(path: Path, options: RunOptions, chunk_rows: int) -> tuple[Any, Iterator[Any]]:
    import io as _io

    import pyarrow as pa
    import pyarrow.csv as pc

    from .io import fast
    from .io.columns import find_columns, resolve_units
    from .io.csv import _Source
    from .io.text import choose_encoding, open_binary

    r = options.reader
    src = str(path)
    with open_binary(path) as (head, binary, compression):
        encoding, bad = choose_encoding(head)
        if compression is not None or encoding != "utf-8-sig" or bad is not None:
            raise ValueError(f"{src}: only plain UTF-8 CSV files are read in chunks; this one is "
                             f"{compression or encoding}")
        source = _Source(_io.TextIOWrapper(binary, encoding=encoding, newline=""), src, encoding)  # type: ignore[arg-type]
        source.start(r.get("delimiter"), r.get("decimal"))
    names, layout = source.names, source.layout
    columns = find_columns(names, gyr=r.get("gyr"), acc=r.get("acc"), mag=r.get("mag"),
                           time=r.get("time"), ref=r.get("ref"), no_mag=bool(r.get("no_mag")))
    resolve_units(columns, gyr_unit=r.get("gyr_unit"), acc_unit=r.get("acc_unit"),
                  time_unit=r.get("time_unit"), mag_unit=r.get("mag_unit"))
    picks = _picks(columns, r.get("rate"), src)
    offset = fast._data_offset(path, source.first_line)
    if layout.delimiter == " " or offset is None or not fast._plain_ascii_rows(path, offset):
        raise ValueError(f"{src}: not a plain CSV file (space-delimited, quoted, not ASCII or with "
                         "blank lines): read it whole")
    cols = [f"c{i}" for i in range(len(names))]
    types = {cols[c]: pa.float64() for c in picks}
    text = () if columns.movement is None else (columns.movement,)
    types.update({cols[c]: pa.string() for c in text})
    bytes_per_row = max(64, len(head) // max(head.count(b"\n"), 1))

    def gen() -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
        with pa.OSFile(str(path), "rb") as f:
            f.seek(offset)
            # (small blocks: the reader keeps several in flight; _rechunk makes the chunks)
            block = max(1 << 16, min(chunk_rows * bytes_per_row, 1 << 23))
            reader = pc.open_csv(
                f, read_options=pc.ReadOptions(column_names=cols, block_size=block),
                parse_options=pc.ParseOptions(delimiter=layout.delimiter, quote_char=False,
                                              ignore_empty_lines=False),
                convert_options=pc.ConvertOptions(
                    column_types=types, include_columns=list(dict.fromkeys(
                        [cols[c] for c in (*picks, *text)])), null_values=[""],
                    strings_can_be_null=False, decimal_point=layout.decimal))
            try:
                for batch in reader:
                    yield _numbers(batch, [cols[c] for c in picks],
                                   None if not text else cols[text[0]])
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
                raise ValueError(f"{src}: a row does not parse ({exc}); read the file whole "
                                 "(without chunks) to find and handle it") from None

    return (names, columns, source.first_line, "csv"), gen()


def _picks(columns: Any, rate: Any, src: str) -> list[int]:
    if columns.time is None and rate is None:
        raise ValueError(f"{src}: no time column and no rate; name the time column or give the rate")
    return [*columns.gyr, *columns.acc, *(columns.mag or ()),
            *((columns.time,) if rate is None else ()), *(columns.ref or ())]


def _numbers(batch: Any, picks: list[str], movement: str | None) -> tuple[np.ndarray, np.ndarray | None]:
    data = np.empty((batch.num_rows, len(picks)))
    for j, name in enumerate(picks):
        data[:, j] = batch.column(name).to_numpy(zero_copy_only=False)
    mov = None
    if movement is not None:
        mov = np.asarray(batch.column(movement).to_pylist(), dtype=object)
    return data, mov


def _parquet_chunks(path: Path, options: RunOptions, chunk_rows: int) -> tuple[Any, Iterator[Any]]:
    import pyarrow.parquet as pq

    from .io.columns import find_columns

    r = options.reader
    src = str(path)
    for k in ("delimiter", "decimal"):
        if r.get(k) is not None:
            raise ValueError(f"{path.name}: the option {k} does not apply to Parquet files")
    try:
        pf = pq.ParquetFile(path)
    except Exception as exc:  # pyarrow's own errors
        raise ValueError(f"{src}: not a readable Parquet file ({exc})") from None
    names = [str(n) for n in pf.schema_arrow.names]
    columns = find_columns(names, gyr=r.get("gyr"), acc=r.get("acc"), mag=r.get("mag"),
                           time=r.get("time"), ref=r.get("ref"), no_mag=bool(r.get("no_mag")))
    picks = _picks(columns, r.get("rate"), src)
    wanted = list(dict.fromkeys([names[c] for c in picks] + (
        [] if columns.movement is None else [names[columns.movement]])))

    def gen() -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
        for batch in pf.iter_batches(batch_size=chunk_rows, columns=wanted):
            data, _ = _numbers(batch, [names[c] for c in picks], None)
            mov = None
            if columns.movement is not None:
                mov = batch.column(names[columns.movement]).to_numpy(zero_copy_only=False).astype(bool)
            yield data, mov

    return (names, columns, 0, "parquet"), gen()


def _rechunk(chunks: Iterator[tuple[np.ndarray, np.ndarray | None]], rows: int,
             ) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """The same rows in chunks of exactly ``rows`` (the last may be shorter): readers' batches
    follow byte blocks or row groups."""
    parts: list[tuple[np.ndarray, np.ndarray | None]] = []
    have = 0
    for data, mov in chunks:
        parts.append((data, mov))
        have += len(data)
        while have >= rows:
            data = np.concatenate([p[0] for p in parts]) if len(parts) > 1 else parts[0][0]
            movs = [p[1] for p in parts]
            mov = None if movs[0] is None else np.concatenate(movs)  # type: ignore[arg-type]
            yield data[:rows], None if mov is None else mov[:rows]
            parts = [(data[rows:], None if mov is None else mov[rows:])]
            have -= rows
    if have:
        data = np.concatenate([p[0] for p in parts])
        movs = [p[1] for p in parts]
        yield data, None if movs[0] is None else np.concatenate(movs)  # type: ignore[arg-type]


# --- the filter over chunks -------------------------------------------------------------------

class _Writer:
    """Appends output tables to a CSV (pyarrow) or Parquet file written beside ``out``."""

    def __init__(self, out: Path, stack: Any) -> None:
        from .io._atomic import atomic_output

        self.out = out
        self.f = stack.enter_context(atomic_output(out, "wb"))
        self.pq_writer: Any = None
        self.header = False

    def write(self, table: dict[str, np.ndarray]) -> None:
        import pyarrow as pa

        from .pipeline import EULER_DECIMALS, QUAT_DECIMALS

        if self.out.suffix.lower() == ".parquet":
            import pyarrow.parquet as pq

            t = pa.table({k: (v.astype(np.uint16) if k == "flags" else v) for k, v in table.items()})
            if self.pq_writer is None:
                self.pq_writer = pq.ParquetWriter(self.f, t.schema)
            self.pq_writer.write_table(t)
            return
        import pyarrow.csv as pc

        if not self.header:
            self.f.write((",".join(table) + "\n").encode())
            self.header = True
        dec = {k: QUAT_DECIMALS for k in ("qw", "qx", "qy", "qz")}
        dec.update({k: EULER_DECIMALS for k in ("roll", "pitch", "yaw")})
        part = {k: (np.round(v, dec[k]) if k in dec else
                    (v.astype(np.uint8) if v.dtype.kind == "b" else np.ascontiguousarray(v)))
                for k, v in table.items()}
        pc.write_csv(pa.table(part), self.f, write_options=pc.WriteOptions(
            include_header=False, quoting_style="none"))

    def close(self) -> None:
        if self.pq_writer is not None:
            self.pq_writer.close()


def process_chunked(src: str | os.PathLike[str], out: str | os.PathLike[str], options: RunOptions, *,
                    chunk_rows: int = CHUNK_ROWS,
                    progress: Callable[[int], object] | None = None) -> RunSummary:
    """Read, fuse and write a CSV or Parquet recording ``chunk_rows`` rows at a time.

    Parameters
    ----------
    src : path-like
        A plain CSV file or a Parquet file (:func:`can_stream`).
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
        Offline mode, an output that is not CSV or Parquet, a row that does not parse, the
        reader's errors of the first chunk.
    """
    from contextlib import ExitStack

    from .conventions import Frame
    from .filters import FilterParams
    from .filters import kernel as K
    from .filters.complementary import _initial_state, run_pass
    from .io.columns import ACC_UNITS, GYR_UNITS, MAG_UNITS, TIME_UNITS
    from .io.csv import build_recording
    from .io.recording import FLAG_HELD

    t0 = time.perf_counter()
    path, outp = Path(src), Path(out)
    if options.offline:
        raise ValueError("offline processing needs the whole recording; it cannot run in chunks")
    if outp.suffix.lower() not in (".csv", ".parquet"):
        raise ValueError(f"output {outp.name!r}: chunks are written to .csv or .parquet only")
    if chunk_rows < 2:
        raise ValueError(f"chunk_rows must be at least 2, got {chunk_rows}")
    kind = _kind(path)
    (names, columns, lines_before, fmt), chunks = (
        _csv_chunks if kind == "csv" else _parquet_chunks)(path, options, chunk_rows)
    r = options.reader
    rate = r.get("rate")
    frame = Frame.parse(options.frame)
    params = options.params if options.params is not None else FilterParams()
    st = _initial_state(None, frame)
    rows = flagged = 0
    notes: list[str] = []
    scale: dict[str, float | None] = {}
    t_max = -np.inf  # the latest time so far (rows not past it are held)
    t_last: float | None = None  # the time of the last row fused
    q_last = np.full(4, np.nan)
    started = False  # whether a row has been fused (held rows before it are uninitialised)
    with ExitStack() as stack:
        writer = _Writer(outp, stack)
        for data, _mov in _rechunk(chunks, chunk_rows):
            n = len(data)
            if n == 0:
                continue
            if not scale:  # the first chunk: units found as the whole-file reader would
                rec = build_recording(data, np.arange(lines_before + 1, lines_before + 1 + n), names,
                                      columns, None, src=str(path), rate=rate, frame=options.frame,
                                      notes=[], meta={"source": str(path), "format": fmt},
                                      given={"gyr": r.get("gyr_unit"), "acc": r.get("acc_unit"),
                                             "mag": r.get("mag_unit"), "time": r.get("time_unit")})
                units = rec.meta["units"]
                notes.extend(rec.meta["notes"])
                scale = {"gyr": GYR_UNITS[units["gyr"]], "acc": ACC_UNITS[units["acc"]],
                         "mag": None if units["mag"] is None else MAG_UNITS[units["mag"]],
                         "time": None if rate is not None else TIME_UNITS[units["time"]]}
                del rec
            with np.errstate(over="ignore", invalid="ignore"):
                g = data[:, 0:3] * scale["gyr"]  # type: ignore[operator]
                a = data[:, 3:6] * scale["acc"]  # type: ignore[operator]
                k = 6
                m = None
                if columns.mag is not None:
                    m = data[:, 6:9] if scale["mag"] is None else data[:, 6:9] * scale["mag"]
                    k = 9
                t = None if rate is not None else data[:, k] * scale["time"]  # type: ignore[operator]
            if t is not None:
                finite = np.where(np.isfinite(t), t, -np.inf)
                before = np.concatenate(([t_max], np.maximum.accumulate(finite)[:-1]))
                before = np.maximum(before, t_max)
                with np.errstate(invalid="ignore"):
                    held = ~(t > before)
                t_max = max(t_max, float(finite.max()))
                keep = ~held
                tk = t[keep]
                dt = np.empty(tk.size)
                if tk.size:
                    if t_last is None:
                        if tk.size < 2:
                            raise ValueError(f"{src}: the first chunk has fewer than 2 rows whose "
                                             "time advances; give the rate")
                        dt[1:] = np.diff(tk)
                        dt[0] = dt[1]
                    else:
                        dt[0] = tk[0] - t_last
                        dt[1:] = np.diff(tk)
                    t_last = float(tk[-1])
                time_col = t
            else:
                held = np.zeros(n, dtype=bool)
                keep = ~held
                dt = np.array([1.0 / rate])  # type: ignore[operator]
                time_col = (rows + np.arange(n)) / rate  # type: ignore[operator]  # (= np.arange(N) / rate)
            if held.any():
                res = run_pass(np.ascontiguousarray(g[keep]), np.ascontiguousarray(a[keep]),
                               None if m is None else np.ascontiguousarray(m[keep]), dt, params,
                               frame, st) if keep.any() else None
                q: np.ndarray = np.empty((n, 4))
                flags = np.empty(n, dtype=np.uint16)
                idx = np.flatnonzero(keep)
                src_i = np.searchsorted(idx, np.arange(n), side="right") - 1
                if res is not None:
                    q[keep] = res.quat
                    flags[keep] = res.flags
                first = src_i < 0
                prev_row = idx[np.maximum(src_i, 0)] if idx.size else np.zeros(n, dtype=np.intp)
                q[~keep] = np.where(first[~keep, None], q_last, q[prev_row][~keep])
                flags[~keep] = FLAG_HELD | K.FLAG_GYR_INVALID | np.where(
                    first[~keep] & (not started), K.FLAG_UNINITIALIZED, 0)
            else:
                res = run_pass(np.ascontiguousarray(g), np.ascontiguousarray(a),
                               None if m is None else np.ascontiguousarray(m), dt, params, frame, st)
                q, flags = res.quat, res.flags
            started = started or bool(keep.any())
            q_last = q[-1].copy()
            valid = (flags & K.FLAGS_INVALID) == 0

            writer.write(orientation_columns(time_col, SimpleNamespace(quat=q, valid=valid, flags=flags),
                                             euler=options.euler))
            rows += n
            flagged += int((~valid).sum())
            if progress is not None:
                progress(n)
            del data, g, a, m, t
        writer.close()
        if rows == 0:
            raise ValueError(f"{src}: no data rows")
    notes.append(f"read and fused in chunks of {chunk_rows:,} rows; units from the first chunk")
    return RunSummary(rows=rows, flagged=flagged, notes=tuple(notes), seconds=time.perf_counter() - t0)

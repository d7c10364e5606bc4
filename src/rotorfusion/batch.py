"""Many recordings: :func:`run_many` fuses a list of files or folders into a folder of outputs.

Every input is processed as ``rotorfusion run`` would (:func:`rotorfusion.pipeline.process_file`),
in this process, in ``jobs`` local processes, or on a ``dask.distributed`` cluster. The outputs
mirror the inputs' names under ``out_dir`` (``walk/p01.csv`` → ``OUT/walk/p01_orientation.csv``).

Resumable and safe to interrupt or to kill:

* an output appears only complete: it is written to a hidden temporary file beside it, and renamed
  to its name once finished;
* just before the rename, a *record* ``OUT/.rotorfusion/<output>.json`` is written (atomically)
  holding the output's size and modification time, its SHA-256, rows and flagged rows, the
  options and the input's size and modification time. An output is *complete* when it exists and
  matches its record; a rerun skips complete outputs, redoes everything else. A task killed
  anywhere leaves either no output or a complete one, and running it twice writes the same bytes
  (Dask retries the tasks of a worker that died);
* one bad file never stops the others: its reason goes to the manifest.

``OUT/manifest.csv`` lists every input with ``status`` (``done``, ``skipped``: complete from an
earlier run, ``failed``), ``reason``, ``rows``, ``flagged``, ``seconds``, ``bytes`` and ``sha256``
of the output. It is rewritten (atomically) as results arrive, and at the end.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import io
import json
import os
import re
import sys
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import suppress
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from .io._atomic import atomic_output
from .io.files import COMPRESSION_SUFFIXES, CSV_SUFFIXES, HDF5_SUFFIXES, NPZ_SUFFIXES, PARQUET_SUFFIXES
from .pipeline import OUTPUT_SUFFIXES, RunOptions, process_file

__all__ = ["MANIFEST_NAME", "RECORD_DIR", "BatchItem", "BatchReport", "FileResult", "find_inputs",
           "map_tasks", "plan", "process_item", "read_manifest", "run_many"]

MANIFEST_NAME = "manifest.csv"
#: Folder under the output folder that holds the records of complete outputs.
RECORD_DIR = ".rotorfusion"
MANIFEST_FIELDS = ("input", "output", "status", "reason", "rows", "flagged", "seconds", "bytes", "sha256")
_RECORDING_SUFFIXES = (*CSV_SUFFIXES, *NPZ_SUFFIXES, *PARQUET_SUFFIXES, *HDF5_SUFFIXES, ".zip")
_PARTIAL = ".partial-"
_MANIFEST_EVERY_S = 1.0


@dataclass(frozen=True)
class BatchItem:
    """One input and where its output goes (absolute paths, as text: picklable everywhere)."""

    input: str
    output: str
    record: str


@dataclass(frozen=True)
class FileResult:
    """One line of the manifest."""

    input: str
    output: str
    status: str  # done, skipped, failed
    reason: str = ""
    rows: int = 0
    flagged: int = 0
    seconds: float = 0.0
    bytes: int = 0
    sha256: str = ""

    @property
    def ok(self) -> bool:
        return self.status in ("done", "skipped")


@dataclass(frozen=True)
class BatchReport:
    """The results of :func:`run_many`, in input order, and the manifest's path."""

    results: tuple[FileResult, ...]
    manifest: Path
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        """Whether every input is done (now or before)."""
        return all(r.ok for r in self.results)

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.results)

    @property
    def rows(self) -> int:
        """Rows of the inputs done in this run."""
        return sum(r.rows for r in self.results if r.status == "done")


# --- finding the inputs ---------------------------------------------------------------------

def _is_recording_file(p: Path) -> bool:
    name = p.name.lower()
    for c in COMPRESSION_SUFFIXES:
        if name.endswith(c):
            name = name[:-len(c)]
    return not p.name.startswith(".") and name.endswith(_RECORDING_SUFFIXES)


def _is_sensor_folder(d: Path) -> bool:
    """A folder of per-sensor files (phyphox, Sensor Logger): one recording, not many."""
    from .io.merge import sensor_of

    return any(f.is_file() and _is_recording_file(f) and sensor_of(f.name, []) == "gyr"
               for f in d.iterdir())


def find_inputs(inputs: Iterable[str | os.PathLike[str]], *,
                exclude: str | os.PathLike[str] | None = None) -> list[tuple[Path, Path]]:
    """The recordings named by files, folders and glob patterns, with the names of their outputs.

    A folder holding a gyroscope file (``Gyroscope.csv``) is one recording of per-sensor files;
    another folder is searched (recursively) for recording files (``.csv``, ``.csv.gz`` …,
    ``.npz``, ``.parquet``, ``.hdf5``, ``.zip``; hidden files skipped). A pattern (``*.csv``,
    ``logs/**/*.parquet``) that is not an existing path is expanded.

    Parameters
    ----------
    inputs : iterable of path-like
    exclude : path-like, optional
        A folder not to search (the output folder, when it lies inside an input folder).

    Returns
    -------
    list of (input, relative) pairs
        ``relative`` is the input's path below the folder it was found in (its name for a file
        given directly), from which the output is named.

    Raises
    ------
    FileNotFoundError
        An input that does not exist and matches nothing.
    """
    skip = Path(exclude).resolve() if exclude is not None else None
    found: list[tuple[Path, Path]] = []

    def walk(root: Path, d: Path) -> None:
        for p in sorted(d.iterdir()):
            if p.name.startswith(".") or (skip is not None and p.resolve() == skip):
                continue
            if p.is_dir():
                if _is_sensor_folder(p):
                    found.append((p, p.relative_to(root)))
                else:
                    walk(root, p)
            elif _is_recording_file(p):
                found.append((p, p.relative_to(root)))

    for item in inputs:
        p = Path(item)
        if p.is_dir():
            if _is_sensor_folder(p):
                found.append((p, Path(p.name)))
            else:
                walk(p, p)
        elif p.exists():
            found.append((p, Path(p.name)))
        else:
            hits = sorted(glob.glob(str(item), recursive=True))
            if not hits:
                raise FileNotFoundError(f"{item}: no such file, and no file matches it")
            for h in hits:
                hp = Path(h)
                if skip is not None and (hp.resolve() == skip or skip in hp.resolve().parents):
                    continue
                if hp.is_dir():
                    walk(hp, hp)
                elif _is_recording_file(hp):
                    found.append((hp, Path(hp.name)))
    return found


def _output_name(relative: Path, suffix: str) -> Path:
    base = relative.name
    lower = base.lower()
    for c in COMPRESSION_SUFFIXES:
        if lower.endswith(c):
            base, lower = base[:-len(c)], lower[:-len(c)]
    for s in _RECORDING_SUFFIXES:
        if lower.endswith(s):
            base = base[:-len(s)]
            break
    return relative.with_name(f"{base}_orientation{suffix}")


def plan(inputs: Iterable[str | os.PathLike[str]], out_dir: str | os.PathLike[str], *,
         suffix: str = ".csv") -> tuple[list[BatchItem], list[FileResult]]:
    """The work of a batch: one :class:`BatchItem` per input, and the inputs refused at once
    (two inputs whose outputs would have the same name)."""
    if suffix not in OUTPUT_SUFFIXES:
        raise ValueError(f"suffix must be one of {', '.join(OUTPUT_SUFFIXES)}, got {suffix!r}")
    out = Path(out_dir).resolve()
    items: list[BatchItem] = []
    refused: list[FileResult] = []
    seen: dict[Path, str] = {}
    for path, rel in find_inputs(inputs, exclude=out):
        name = _output_name(rel, suffix)
        target = out / name
        src = str(path.resolve())
        if target in seen:
            if seen[target] != src:
                refused.append(FileResult(src, str(target), "failed",
                                          f"its output name is that of {seen[target]}"))
            continue
        seen[target] = src
        items.append(BatchItem(src, str(target), str(out / RECORD_DIR / f"{name}.json")))
    return items, refused


# --- one task -------------------------------------------------------------------------------

def _sha256(path: str | os.PathLike[str]) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 22):
            h.update(chunk)
    return h.hexdigest()


def _input_stamp(path: str) -> list[int]:
    st = os.stat(path)
    return [st.st_size, st.st_mtime_ns]


def _complete(item: BatchItem, key: str) -> FileResult | None:
    """The result recorded for a complete output of ``item``, or None."""
    try:
        st = os.stat(item.output)
        with open(item.record, encoding="utf-8") as f:
            rec = json.load(f)
        stamp = _input_stamp(item.input)
    except (OSError, ValueError):
        return None
    if (rec.get("bytes"), rec.get("mtime_ns"), rec.get("options"), rec.get("input_stamp")) != (
            st.st_size, st.st_mtime_ns, key, stamp):
        return None
    return FileResult(item.input, item.output, "skipped", "complete output from an earlier run",
                      rows=int(rec["rows"]), flagged=int(rec["flagged"]), seconds=float(rec["seconds"]),
                      bytes=st.st_size, sha256=str(rec["sha256"]))


def process_item(item: BatchItem, options: RunOptions) -> FileResult:
    """Fuse one input into its output, atomically, and record it; never raises for a bad file.

    Idempotent: run twice (a retried task), it writes the same output and record again.
    """
    out = Path(item.output)
    t0 = time.perf_counter()
    tmp = out.with_name(f".{out.stem}{_PARTIAL}{uuid.uuid4().hex[:12]}{out.suffix}")
    try:
        stamp = _input_stamp(item.input)
        out.parent.mkdir(parents=True, exist_ok=True)
        summary = process_file(item.input, tmp, options)
        st = os.stat(tmp)
        digest = _sha256(tmp)
        seconds = time.perf_counter() - t0
        record = {"input": item.input, "output": item.output, "rows": summary.rows,
                  "flagged": summary.flagged, "seconds": round(seconds, 6), "bytes": st.st_size,
                  "mtime_ns": st.st_mtime_ns, "sha256": digest, "options": options.key(),
                  "input_stamp": stamp, "notes": list(summary.notes)}
        Path(item.record).parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(item.record, "w", encoding="utf-8") as f:
            json.dump(record, f)
        os.replace(tmp, out)  # the output appears complete, after its record
    except Exception as exc:  # one bad file never stops the others: its reason is reported
        with suppress(OSError):
            os.unlink(tmp)
        reason = " ".join(str(exc).split()) or type(exc).__name__
        return FileResult(item.input, item.output, "failed", reason,
                          seconds=time.perf_counter() - t0)
    return FileResult(item.input, item.output, "done", rows=summary.rows, flagged=summary.flagged,
                      seconds=seconds, bytes=st.st_size, sha256=digest)


# --- running many tasks ---------------------------------------------------------------------

def _dask_executor(client: Any, scheduler: str | None) -> tuple[Any, Callable[[], None]]:
    """The Dask client to submit to, and its closer: ``client`` as given, or one connected to
    ``scheduler``."""
    if client is not None:
        return client, lambda: None
    from distributed import Client

    c = Client(scheduler)
    return c, c.close


#: After this many pools broke under a batch's tasks (a worker process died), the tasks still to
#: run each get a pool of their own, so that the one that kills its worker is found and only it
#: is reported.
LOCAL_SHARED_ROUNDS = 2


def _local_tasks(fn: Callable[..., Any], items: Sequence[Any], args: tuple[Any, ...],
                 jobs: int) -> Iterator[tuple[int, Any]]:
    """``fn(item, *args)`` on a pool of ``jobs`` worker processes (spawned), as each finishes.

    Plain processes, not a Dask ``LocalCluster``: on one machine Dask's scheduler, nannies and
    worker threads cost more than they bring (a 20-file batch took 13.5 s on 2 Dask workers, 8.5 s
    in one process, 5.8 s on this pool). A worker that dies breaks the pool and takes the tasks
    still in it along: those are run again in a new pool; if that breaks too
    (``LOCAL_SHARED_ROUNDS``), each remaining task runs in a pool of its own, and a task whose
    own pool breaks is reported with the ``BrokenProcessPool`` error. Nothing is lost, and no
    task is blamed for another's death."""
    import multiprocessing
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = multiprocessing.get_context("spawn")
    pending = list(range(len(items)))
    rounds = 0
    while pending:
        rounds += 1
        solo = rounds > LOCAL_SHARED_ROUNDS
        again: list[int] = []
        for group in ([[i] for i in pending] if solo else [pending]):
            pool = ProcessPoolExecutor(min(jobs, len(group)), mp_context=ctx)
            futures: dict[Future[Any], int] = {}
            try:
                for i in group:
                    futures[pool.submit(fn, items[i], *args)] = i
                for fut in as_completed(futures):
                    i = futures[fut]
                    try:
                        res = fut.result()
                    except BrokenProcessPool as exc:
                        if not solo:
                            again.append(i)
                            continue
                        res = exc
                    except Exception as exc:
                        res = exc
                    yield i, res
            finally:
                for fut in futures:
                    fut.cancel()
                pool.shutdown(wait=True, cancel_futures=True)
        pending = sorted(again)


def map_tasks(fn: Callable[..., Any], items: Sequence[Any], *args: Any, jobs: int = 1,
              client: Any = None, scheduler: str | None = None) -> Iterator[tuple[int, Any]]:
    """``fn(item, *args)`` for every item, yielding ``(index, result)`` as each finishes.

    In this process when ``jobs == 1`` and no cluster is named; else on ``client`` (a
    ``dask.distributed.Client``), on the cluster at ``scheduler`` (``tcp://host:8786``), or on a
    pool of ``jobs`` worker processes (:func:`_local_tasks`). A task whose worker died is run
    again (by Dask on another worker, or in a new pool); if it cannot be run at all the
    exception is yielded as its result. Stopping the iteration (Ctrl-C) cancels what is left.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    if client is None and scheduler is None and jobs == 1:
        for i, item in enumerate(items):
            yield i, fn(item, *args)
        return
    if not items:
        return
    if client is None and scheduler is None:
        yield from _local_tasks(fn, items, args, jobs)
        return
    from distributed import as_completed

    ex, close = _dask_executor(client, scheduler)
    futures: list[Any] = []
    try:
        futures = [ex.submit(fn, item, *args, pure=False) for item in items]
        index = {f.key: i for i, f in enumerate(futures)}
        for fut in as_completed(futures):
            try:
                res = fut.result()
            except Exception as exc:  # a task that killed its workers (KilledWorker) …
                res = exc
            yield index[fut.key], res
            fut.release()
    finally:
        for fut in futures:
            fut.cancel()
        close()


def _write_manifest(path: Path, results: Iterable[FileResult | None]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(MANIFEST_FIELDS)
    for r in results:
        if r is not None:
            d = asdict(r)
            d["seconds"] = f"{r.seconds:.6f}"
            w.writerow([d[k] for k in MANIFEST_FIELDS])
    with atomic_output(path, "w", encoding="utf-8", newline="") as f:
        f.write(buf.getvalue())


#: The temporary name ``io._atomic.atomic_output`` gives a file before its rename.
_ATOMIC_TMP = re.compile(r"^\..+\.[0-9a-f]{12}\.tmp$")


def _clean_partials(out_dir: Path) -> None:
    """Remove the temporary files of tasks that were killed (none is running now): partial
    outputs, and the atomic writer's temporary files (a record or manifest being written when
    its worker died)."""
    for p in out_dir.rglob(".*"):
        if p.is_file() and (_PARTIAL in p.name or _ATOMIC_TMP.match(p.name)):
            with suppress(OSError):
                p.unlink()


def run_many(
    paths: Sequence[str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    options: RunOptions | None = None,
    *,
    suffix: str = ".csv",
    jobs: int = 1,
    client: Any = None,
    scheduler: str | None = None,
    force: bool = False,
    progress: bool = False,
    on_result: Callable[[FileResult], object] | None = None,
) -> BatchReport:
    """Fuse many recordings into ``out_dir``: resumable, one bad file never stops the others.

    Parameters
    ----------
    paths : iterable of path-like
        Files, folders (searched recursively) and glob patterns, as :func:`find_inputs`.
    out_dir : path-like
        The output folder (created); outputs mirror the inputs' names with ``_orientation``.
    options : RunOptions, optional
        Columns, units, filter parameters, frame, offline, Euler angles: those of ``run``.
    suffix : {".csv", ".parquet", ".npz"}, default ".csv"
        Output format.
    jobs : int, default 1
        Local worker processes (a process pool; Dask is used only with ``client`` or
        ``scheduler``); 1 runs in this process.
    client : dask.distributed.Client, optional
        Run on this client's cluster.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``).
    force : bool, default False
        Redo complete outputs too.
    progress : bool, default False
        A progress bar over files (and rows) on stderr, when it is a terminal and tqdm installed.
    on_result : callable, optional
        Called in this process with each :class:`FileResult` as it arrives.

    Returns
    -------
    BatchReport
        ``ok`` tells whether every input is done; ``manifest`` is ``out_dir/manifest.csv``.

    Examples
    --------
    >>> import rotorfusion as rf
    >>> report = rf.batch.run_many(["recordings/"], "orientations/", jobs=2)  # doctest: +SKIP
    >>> report.ok, report.count("failed")  # doctest: +SKIP
    (True, 0)
    """
    t_start = time.perf_counter()
    options = options or RunOptions()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    items, refused = plan(paths, out, suffix=suffix)
    if not items and not refused:
        raise FileNotFoundError(f"no recording found in {', '.join(map(str, paths))}")
    key = options.key()
    results: list[FileResult | None] = [None] * len(items)
    todo: list[int] = []
    for i, item in enumerate(items):
        done = None if force else _complete(item, key)
        if done is None:
            todo.append(i)
        else:
            results[i] = done
    manifest = out / MANIFEST_NAME
    bar = _bar(len(items), progress)
    last_write = 0.0

    def arrived(r: FileResult) -> None:
        nonlocal last_write
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{r.rows:,} rows" if r.status == "done" else r.status, refresh=False)
        if on_result is not None:
            on_result(r)
        now = time.perf_counter()
        if now - last_write > _MANIFEST_EVERY_S:
            _write_manifest(manifest, [*refused, *results])
            last_write = now

    try:
        for r in results:
            if r is not None:
                arrived(r)
        for i, res in map_tasks(process_item, [items[i] for i in todo], options, jobs=jobs,
                                client=client, scheduler=scheduler):
            item = items[todo[i]]
            if not isinstance(res, FileResult):  # the task itself could not run (KilledWorker …)
                res = FileResult(item.input, item.output, "failed",
                                 f"the task failed: {type(res).__name__}: {res}")
            results[todo[i]] = res
            arrived(res)
    finally:
        if bar is not None:
            bar.close()
        _write_manifest(manifest, [*refused, *results])
    _clean_partials(out)
    final = tuple(r for r in (*refused, *results) if r is not None)
    return BatchReport(results=final, manifest=manifest, seconds=time.perf_counter() - t_start)


def _bar(total: int, enabled: bool) -> Any:
    if not enabled or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        return None
    try:
        from tqdm import tqdm
    except ModuleNotFoundError:
        return None
    return tqdm(total=total, desc="batch", unit="file", file=sys.stderr)


def read_manifest(path: str | os.PathLike[str]) -> list[FileResult]:
    """The lines of a manifest written by :func:`run_many`."""
    with open(path, encoding="utf-8", newline="") as f:
        return [replace(FileResult(row["input"], row["output"], row["status"]), reason=row["reason"],
                        rows=int(row["rows"]), flagged=int(row["flagged"]),
                        seconds=float(row["seconds"]), bytes=int(row["bytes"]), sha256=row["sha256"])
                for row in csv.DictReader(f)]

"""A Parquet recording fused while it is still being read.

Read whole, a recording is read to its last row and its units are found from all of it before
the filter, the slowest step, starts (:func:`rotorfusion.pipeline.process_file`). Here the filter
runs on a thread of its own (the C engine lets go of the GIL) from the first rows on, in the
units the options or the column names give, else SI (rad/s, m/s², µT, s), while the main thread
reads the rest and finds the units of the whole recording as the reader always does. When those
convert the readings as the filter did (nearly always), its output is kept: the output of
:func:`rotorfusion.chunked.fuse_and_write` on the recording read whole, byte for byte, since it is
made by the same :class:`~rotorfusion.chunked.ChunkFuser` over the same chunks of the same
numbers. When they do not (a gyroscope found to be in deg/s, say), it is dropped unseen (the
output is written to a temporary file) and the recording is fused after the read, as without
this module. The notes, the held rows and the errors are the whole-file reader's.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .pipeline import RunOptions

__all__ = ["FuseError", "can_overlap", "fuse_while_reading"]


class FuseError(Exception):
    """Fusing or writing failed (``error``: what was raised, a ValueError or an OSError), as
    against reading: the callers report the two differently."""

    def __init__(self, error: BaseException) -> None:
        super().__init__(str(error))
        self.error = error


def can_overlap(src: Any, out: str | os.PathLike[str], options: RunOptions) -> bool:
    """Whether :func:`fuse_while_reading` takes ``src`` into ``out``: one Parquet file, a ``.csv``
    or ``.parquet`` output, not offline (the caller has ruled out chunks)."""
    from .io.files import PARQUET_SUFFIXES

    if options.offline or not isinstance(src, (str, os.PathLike)) or str(src) == "-":
        return False
    p = Path(src)
    return (p.suffix.lower() in PARQUET_SUFFIXES and Path(out).suffix.lower() in (".csv", ".parquet")
            and p.is_file())


def fuse_while_reading(src: str | os.PathLike[str], out: str | os.PathLike[str],
                       options: RunOptions, *, progress: Callable[[int], object] | None = None,
                       reference: bool = True) -> tuple[Any, int | None, int]:
    """Read a Parquet recording, fuse it and write its orientations to ``out``, the filter
    running while the file is read: what ``read_recording`` + ``fuse_and_write`` give.

    Parameters
    ----------
    src, out, options
        As for :func:`rotorfusion.pipeline.process_file` (:func:`can_overlap` true).
    progress : callable, optional
        Called with the rows of each chunk fused.
    reference : bool, default True
        False: a recording with reference columns is only read, not fused (rows None), for a
        caller that fuses it itself to compare the orientations with the reference.

    Returns
    -------
    (Recording, rows, flagged)
        The recording as read (its notes, units), the rows written and how many are not valid.

    Raises
    ------
    FuseError
        Fusing or writing failed (its ``error``: the ValueError or OSError of
        :func:`rotorfusion.chunked.fuse_and_write`).
    ValueError, OSError, ModuleNotFoundError
        What reading raises (:func:`rotorfusion.io.read_recording`).
    """
    from . import chunked
    from .io.files import parquet_arguments
    from .io.parquet import open_parquet

    p = Path(src)
    given = dict(options.reader)
    no_mag = bool(given.pop("no_mag", False))
    pq_input = open_parquet(p, **parquet_arguments(p, given, no_mag=no_mag, frame=options.frame))
    has_ref = pq_input.columns.ref is not None
    ahead = _Ahead(pq_input, out, options, progress)
    try:
        # (with a reference: read whole, then fused as before)
        rec = pq_input.read(on_rows=None if has_ref else ahead.rows_read,
                            on_units=None if has_ref else ahead.units_found)
    except BaseException:
        ahead.drop()
        raise
    flagged = ahead.outcome()
    if flagged is not None:
        return rec, len(rec), flagged
    if has_ref and not reference:
        return rec, None, 0
    try:
        rows, flagged = chunked.fuse_and_write(rec, out, options, progress=progress)
    except (ValueError, OSError) as exc:
        raise FuseError(exc) from exc
    return rec, rows, flagged


class _Dropped(Exception):
    """The filter's thread was told to stop: its output is removed."""


class _Ahead:
    """The filter's thread, which fuses and writes the rows read so far in the units the
    options or the column names give (else SI), and what the main thread tells it.

    The thread starts with the first rows read (if more are to come); it reads ``parts`` up to
    the rows read and never writes them. Before the arrays are converted in place,
    ``units_found`` tells it whether it fuses the numbers the reader gives (else it stops); its
    output is renamed into place only once the whole file is read (``outcome``), and removed
    after a read error (``drop``).
    """

    def __init__(self, pq_input: Any, out: str | os.PathLike[str], options: RunOptions,
                 progress: Callable[[int], object] | None) -> None:
        self.input, self.out, self.options, self.progress = pq_input, out, options, progress
        stated = pq_input.columns.suffix_units
        #: the conversion factors the thread fuses with: gyr, acc, mag, time
        self.factors = _factors({q: pq_input.given.get(q) or stated.get(q)
                                 for q in ("gyr", "acc", "mag", "time")}, pq_input.rate)
        self.cond = threading.Condition()
        # told by the main thread
        self.read = 0  # rows read
        self.right: bool | None = None  # whether those factors are the reader's
        self.commit: bool | None = None  # whether the thread's output is kept (None: not known yet)
        # told by the thread
        self.fused = False  # every row fused
        self.ended = False
        self.flagged = 0
        self.error: BaseException | None = None
        self.thread: threading.Thread | None = None

    # --- the main thread ----------------------------------------------------------------------

    def rows_read(self, parts: list[np.ndarray], rows: int) -> None:
        """The reader's ``on_rows``: more rows in; the thread started with the first."""
        with self.cond:
            self.read = rows
            self.cond.notify_all()
        if self.thread is None and rows < len(parts[0]):
            self.thread = threading.Thread(target=self._run, args=(parts,), daemon=True,
                                           name="rotorfusion-fuse")
            self.thread.start()

    def units_found(self, units: Mapping[str, str | None]) -> None:
        """The reader's ``on_units``: the whole recording's units, before its arrays are
        converted in place. After this the thread reads them no more: it has stopped (other
        factors), or it reads arrays that stay as they are (factors of 1), or it has read them."""
        thread = self.thread
        if thread is None:
            return
        right = _factors(units, self.input.rate) == self.factors
        with self.cond:
            if right and any(f != 1.0 for f in self.factors):
                self.cond.wait_for(lambda: self.fused or self.ended)
            self.right = right
            self.cond.notify_all()
            if not right:
                self.cond.wait_for(lambda: self.ended)

    def outcome(self) -> int | None:
        """After the whole file is read: the thread's output kept and complete, its flagged
        rows; None: nothing was kept (fuse the recording anew)."""
        if self.thread is None:
            return None
        with self.cond:
            self.commit = bool(self.right)
            self.cond.notify_all()
        self.thread.join()
        if not self.right:
            return None
        if self.error is not None:
            raise FuseError(self.error) from self.error
        return self.flagged

    def drop(self) -> None:
        """After a read error (or Ctrl-C): the thread stopped, its output removed."""
        if self.thread is not None:
            with self.cond:
                self.commit = False
                self.cond.notify_all()
            self.thread.join()

    # --- the filter's thread -----------------------------------------------------------------

    def _run(self, parts: list[np.ndarray]) -> None:
        try:
            self._fuse(parts)
        except _Dropped:
            pass
        except BaseException as exc:  # (reported by outcome, once the whole file is read)
            self.error = exc
        finally:
            with self.cond:
                self.ended = True
                self.cond.notify_all()

    def _stopped(self) -> bool:
        return self.commit is False or self.right is False

    def _fuse(self, parts: list[np.ndarray]) -> None:
        from .chunked import WRITE_ROWS, ChunkFuser, OutputWriter, _invalid_bits

        pq_input, options, factors = self.input, self.options, self.factors
        n = len(parts[0])
        has_mag = pq_input.columns.mag is not None
        time_at = (2 + has_mag) if pq_input.rate is None else None
        fuser = ChunkFuser(options.params, options.frame, pq_input.rate, pq_input.src)
        with OutputWriter(self.out, euler=options.euler) as writer:
            for lo in range(0, n, WRITE_ROWS):
                hi = min(n, lo + WRITE_ROWS)
                with self.cond:
                    self.cond.wait_for(lambda: self.read >= hi or self._stopped())  # noqa: B023
                    if self._stopped():
                        raise _Dropped
                with np.errstate(over="ignore", invalid="ignore"):  # (as the reader converts)
                    g = _scaled(parts[0][lo:hi], factors[0])
                    a = _scaled(parts[1][lo:hi], factors[1])
                    m = _scaled(parts[2][lo:hi], factors[2]) if has_mag else None
                    t = None if time_at is None else _scaled(parts[time_at][lo:hi, 0], factors[3])
                time_col, q, flags = fuser(g, a, m, t)
                writer.write(time_col, q, flags)
                self.flagged += int(np.count_nonzero(flags & _invalid_bits()))
                if self.progress is not None:
                    self.progress(hi - lo)
            with self.cond:
                self.fused = True
                self.cond.notify_all()
                self.cond.wait_for(lambda: self.commit is not None or self._stopped())
                if not self.commit:
                    raise _Dropped


def _factors(units: Mapping[str, str | None], rate: float | None) -> tuple[float, ...]:
    """The reader's conversion factors of ``units``: gyr, acc, mag, time (1 for None: used as
    read, or an SI unit not given; the time's 1 when the rows are not timed)."""
    from .io.columns import ACC_UNITS, GYR_UNITS, MAG_UNITS, TIME_UNITS

    def f(table: Mapping[str, float], unit: str | None) -> float:
        return 1.0 if unit is None else float(table[unit])

    return (f(GYR_UNITS, units.get("gyr")), f(ACC_UNITS, units.get("acc")),
            f(MAG_UNITS, units.get("mag")), 1.0 if rate is not None else f(TIME_UNITS, units.get("time")))


def _scaled(x: np.ndarray, factor: float) -> np.ndarray:
    """``x`` in SI units, as the reader converts it (``x * factor``; ``x`` itself for 1)."""
    return x if factor == 1.0 else x * factor

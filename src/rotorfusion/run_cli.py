"""The ``rotorfusion run`` and ``rotorfusion stream`` commands: a recording in, orientations out.

``run INPUT`` reads a CSV (also compressed, or ``-`` for stdin), NPZ, Parquet or BROAD HDF5
recording, or several per-sensor files (a folder, a ``.zip``) merged onto the gyroscope's clock
(:func:`rotorfusion.io.read_recording`), fuses it and writes one row per input row, in order:
``time`` (s), ``qw, qx, qy, qz`` (sensor-to-earth, scalar first), with ``--euler`` ``roll, pitch,
yaw`` (degrees, z-y'-x''), ``valid`` (1 when the row's sensors were usable and the filter
initialised, :attr:`rotorfusion.FusionResult.valid`) and ``flags`` (the bit set of
``rotorfusion.filters.kernel.FLAG_*`` and :data:`rotorfusion.io.recording.FLAG_HELD`; see
docs/bad_data.md). Invalid rows are flagged, never dropped. Units and clocks that are neither
given nor stated by the column names are found from the data, with one ``note:`` line each. The output and
the plot are written to a temporary file and renamed, so a failure never leaves a partial file;
the input is only read.

``stream`` does the same row by row from stdin to stdout (with :class:`rotorfusion.RotorFilter`,
the state carried from row to row), flushing every row, for live pipelines. A line that cannot
be read there is reported on stderr and answered with the held orientation and ``valid`` 0, so a
glitch on a serial line does not end the stream.
"""

from __future__ import annotations

import argparse
import csv
import inspect
import math
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from .errors import CliError

__all__ = ["DEG_S_SUSPECT_RAD_S", "DEG_S_SUSPECT_SAMPLES", "PROGRESS_MIN_ROWS", "add_parser",
           "looks_like_deg_s"]

#: Inputs with more rows than this get a progress bar on stderr (unless ``-q``).
PROGRESS_MIN_ROWS = 1_000_000
#: A gyroscope whose rate stays above this (rad/s; ≈ 2000 °/s, the usual MEMS full scale) …
DEG_S_SUSPECT_RAD_S = 35.0
#: … for at least this many consecutive samples is probably in deg/s.
DEG_S_SUSPECT_SAMPLES = 10

_QUAT_FORMAT = "%.9f"
_EULER_FORMAT = "%.6f"
_OUTPUT_SUFFIXES = (".csv", ".npz", ".parquet")
_PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def _warn(msg: str) -> None:
    print(f"rotorfusion: warning: {msg}", file=sys.stderr)


def _note(msg: str, quiet: bool) -> None:
    if not quiet:
        print(f"rotorfusion: {msg}", file=sys.stderr)


def _found(msg: str, quiet: bool) -> None:
    """A unit, clock or damage the reader found and acted on: ``rotorfusion: note: …``."""
    _note(f"note: {msg}", quiet)


def looks_like_deg_s(gyr: Any) -> bool:
    """Whether a gyroscope said to be in rad/s is probably in deg/s.

    True when ``|gyr|`` exceeds :data:`DEG_S_SUSPECT_RAD_S` for at least
    :data:`DEG_S_SUSPECT_SAMPLES` consecutive samples: faster than the full scale of common
    MEMS gyroscopes (2000 °/s ≈ 34.9 rad/s), but an ordinary rate in deg/s. Single spikes do not
    count.

    Parameters
    ----------
    gyr : array_like (N, 3)
        Angular rate as read, taken to be rad/s; NaN rows break a run.

    Returns
    -------
    bool
    """
    g = np.asarray(gyr, dtype=float)
    if g.size and max(float(g.max()), -float(g.min())) <= DEG_S_SUSPECT_RAD_S / 1.8:
        return False  # (|g|² ≤ 3 (35 / 1.8)² < 35²: no row is over; NaN fails the test above)
    with np.errstate(invalid="ignore", over="ignore"):  # NaN rows; huge readings give inf
        # (|g|² against the square: one pass, no temporaries; a square that overflows is inf, over)
        over = np.einsum("...i,...i->...", g, g) > DEG_S_SUSPECT_RAD_S ** 2
    edges = np.diff(np.concatenate(([0], over.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return bool(starts.size and (stops - starts).max() >= DEG_S_SUSPECT_SAMPLES)


def _recording_notes(rec: Any, args: argparse.Namespace) -> None:
    """The notes of a recording that was fused: what reading it found, a 6-axis run, a gyro
    that looks like deg/s read as rad/s."""
    for found in rec.meta.get("notes", ()):
        _found(found, args.quiet)
    if rec.mag is None:
        _note(_six_axis_note(args.no_mag), args.quiet)
    gyr_unit = rec.meta.get("units", {}).get("gyr", "rad/s")
    if gyr_unit == "rad/s" and looks_like_deg_s(rec.gyr):
        _warn(_deg_s_warning())


def _deg_s_warning(unit_flag: str = "--gyr-unit deg/s") -> str:
    return (f"the gyroscope reads above {DEG_S_SUSPECT_RAD_S:g} rad/s for "
            f"{DEG_S_SUSPECT_SAMPLES}+ consecutive samples, which looks like deg/s; if it is, pass "
            f"{unit_flag}")


def _six_axis_note(no_mag: bool) -> str:
    why = "--no-mag" if no_mag else "no magnetometer columns"
    return (f"6-axis mode ({why}): the inclination is corrected by the accelerometer, the heading "
            "comes from the gyroscope alone and drifts")


# --- arguments ------------------------------------------------------------------------------

def _add_common(p: argparse.ArgumentParser, *, with_ref: bool, offline: bool) -> None:
    cols = p.add_argument_group("columns (CSV; found by name when not given)")
    cols.add_argument("--gyr", metavar="COLS",
                      help="gyroscope x,y,z columns, comma-separated: names, or 0-based indices "
                           "(--gyr 3,4,5; needed for a file without a header row)")
    cols.add_argument("--acc", metavar="COLS", help="accelerometer x,y,z columns (names or indices)")
    cols.add_argument("--mag", metavar="COLS", help="magnetometer x,y,z columns (names or indices)")
    cols.add_argument("--time", metavar="COL", help="time column (name or 0-based index)")
    if with_ref:
        cols.add_argument("--ref", metavar="COLS",
                          help="reference quaternion w,x,y,z column names (in the --frame frame)")
    cols.add_argument("--no-mag", action="store_true", help="ignore the magnetometer (6-axis mode)")
    cols.add_argument("--delimiter", metavar="CHAR",
                      help="field delimiter: one character, or tab, space (default: guessed)")
    cols.add_argument("--decimal", choices=(".", ","),
                      help="decimal mark (default: guessed; ',' for 0,25 with ; as delimiter)")
    units = p.add_argument_group(
        "units" + (" (default: from the column names, else rad/s, m/s2, uT, s)" if not offline
                   else " (default: from the column names, else found from the data; a unit "
                        "that cannot be told exits 2 naming the option)"))
    units.add_argument("--gyr-unit", choices=("rad/s", "deg/s"), help="gyroscope unit")
    units.add_argument("--acc-unit", choices=("m/s2", "g", "mg"), help="accelerometer unit")
    units.add_argument("--mag-unit", choices=("uT", "nT", "G", "mG"), help="magnetometer unit")
    units.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), help="time unit")
    units.add_argument("--rate", type=float, metavar="HZ",
                       help="sampling rate; the time column is then ignored")
    filt = p.add_argument_group("filter")
    filt.add_argument("--frame", choices=("ENU", "NED", "NWU"), type=str.upper, default="ENU",
                      help="earth frame of the output (default ENU)")
    filt.add_argument("--preset", choices=("default", "paper"), default="default",
                      help=("the library's default parameters (for --offline: its offline "
                            "default) or FilterParams.paper() (default: default)") if offline else
                      "the library's default parameters or FilterParams.paper() (default: default)")
    filt.add_argument("--tau", type=float, metavar="S", help="time constant of the filter, s")
    out = p.add_argument_group("output")
    out.add_argument("--euler", action="store_true", help="add roll, pitch, yaw columns (degrees)")


def add_parser(subparsers: Any) -> None:
    """Add the ``run`` and ``stream`` sub-commands to the ``rotorfusion`` parser."""
    run = subparsers.add_parser(
        "run", help="orientation of a recording (CSV, NPZ, Parquet, BROAD HDF5, per-sensor files)",
        description="Fuse a recording and write one orientation row per input row.")
    run.add_argument("input", metavar="INPUT", nargs="+",
                     help="recording: .csv (also .gz/.bz2/.xz, or - for stdin), .npz, .parquet, "
                          ".hdf5/.h5 (BROAD); or several per-sensor files (Gyroscope.csv "
                          "Accelerometer.csv Magnetometer.csv), a folder or a .zip of them "
                          "(phyphox, Sensor Logger), merged onto the gyroscope's clock")
    run.add_argument("-o", "--output", metavar="OUT",
                     help="output .csv, .npz or .parquet (default: INPUT's name + "
                          "_orientation.csv; needed for stdin and several files)")
    _add_common(run, with_ref=True, offline=True)
    run.add_argument("--offline", action="store_true",
                     help="non-causal processing of the whole recording (fuse(offline=True))")
    run.add_argument("--plot", metavar="FILE", help="also draw roll/pitch/yaw to FILE (.png/.pdf/.svg)")
    run.add_argument("--chunk-rows", type=int, metavar="N",
                     help="read, fuse and write a CSV, Parquet, uncompressed NPZ or BROAD HDF5 "
                          "file N rows at a time, in memory that does not grow with the length "
                          "(the default for files of more than 20 million rows; units from the "
                          "first chunk)")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no notes")
    run.set_defaults(func=_run, exit_at_once=True)  # (see cli.script)
    stream = subparsers.add_parser(
        "stream", help="orientation of CSV rows from stdin, one row out per row in",
        description="Read CSV rows (header first) from stdin and write one orientation row per "
                    "row to stdout, flushed, with the filter state carried across rows.")
    _add_common(stream, with_ref=False, offline=False)
    stream.add_argument("-q", "--quiet", action="store_true", help="no notes on stderr")
    stream.set_defaults(func=_stream)


def _params(args: argparse.Namespace, offline: bool = False) -> Any:
    """The FilterParams of ``--preset`` and ``--tau``; None (fuse's own default) without them."""
    from .filters import FilterParams

    if args.preset == "default" and args.tau is None:
        return None  # fuse picks its default, which may differ between online and offline
    if args.preset == "paper":
        params = FilterParams.paper()
    elif offline and hasattr(FilterParams, "offline_default"):
        params = FilterParams.offline_default()
    else:
        params = FilterParams()
    try:
        return params if args.tau is None else params.replace(tau=args.tau)
    except (TypeError, ValueError) as exc:
        raise CliError(f"--tau: {exc}") from None


_DELIMITER_NAMES = {"tab": "\t", "\\t": "\t", "space": " ", "comma": ",", "semicolon": ";"}


def _reader_options(args: argparse.Namespace) -> dict[str, Any]:
    if args.delimiter is not None:
        args.delimiter = _DELIMITER_NAMES.get(args.delimiter.lower(), args.delimiter)
        if len(args.delimiter) != 1:
            raise CliError(f"--delimiter must be one character (or tab, space), got {args.delimiter!r}")
    if args.rate is not None and not (math.isfinite(args.rate) and args.rate > 0):
        raise CliError(f"--rate must be a positive number of Hz, got {args.rate!r}")
    return {"gyr": args.gyr, "acc": args.acc, "mag": args.mag, "time": args.time,
            "ref": getattr(args, "ref", None),
            "no_mag": args.no_mag, "gyr_unit": args.gyr_unit, "acc_unit": args.acc_unit,
            "mag_unit": args.mag_unit, "time_unit": args.time_unit, "rate": args.rate,
            "delimiter": args.delimiter, "decimal": args.decimal}


# --- progress -------------------------------------------------------------------------------

@contextmanager
def _progress(total: int, desc: str, enabled: bool) -> Iterator[Callable[[int], object] | None]:
    """A tqdm bar on stderr when enabled, stderr is a terminal and tqdm is installed.

    Yields its update function, or None. (On a log file or a pipe a bar is ``\\r`` noise.)
    """
    if not enabled or not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        yield None
        return
    try:
        from tqdm import tqdm
    except ModuleNotFoundError:  # the bar is a nicety: without tqdm, run silently
        yield None
        return
    bar = tqdm(total=total, desc=desc, unit="rows", unit_scale=True, file=sys.stderr, leave=False)
    try:
        yield bar.update
    finally:
        bar.close()


def _count_lines(path: Path) -> int:
    n = 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            n += chunk.count(b"\n")
    return n


# --- run --------------------------------------------------------------------------------------

def _paths(args: argparse.Namespace) -> tuple[Any, Path, Path | None]:
    inputs = list(args.input)
    if inputs.count("-") and len(inputs) > 1:
        raise CliError("'-' (stdin) must be the only input")
    for name in inputs:
        if name != "-" and not Path(name).exists():
            raise CliError(f"{name}: no such file")
    if inputs == ["-"] and not args.output:
        raise CliError("reading stdin ('-'): give the output file with -o")
    if len(inputs) > 1 and not args.output:
        raise CliError("several input files: give the output file with -o")
    first = Path(inputs[0])
    base = first.name
    for suffix in (".gz", ".bz2", ".xz", ".csv", ".tsv", ".txt", ".npz", ".parquet", ".hdf5", ".h5",
                   ".zip"):
        if base.lower().endswith(suffix):
            base = base[:-len(suffix)]
    out = Path(args.output) if args.output else first.with_name(f"{base}_orientation.csv")
    if out.suffix.lower() not in _OUTPUT_SUFFIXES:
        raise CliError(f"output {out.name!r}: must end in .csv, .npz or .parquet")
    plot = Path(args.plot) if args.plot else None
    if plot is not None and plot.suffix.lower() not in _PLOT_SUFFIXES:
        raise CliError(f"--plot {plot.name!r}: must end in {', '.join(_PLOT_SUFFIXES)}")
    for name in inputs:
        if name == "-":
            continue
        for p, what in ((out, "output"), (plot, "--plot")):
            if p is not None and p.resolve() == Path(name).resolve():
                raise CliError(f"{what} {p} is the input file; choose another name")
    if plot is not None and plot.resolve() == out.resolve():
        raise CliError("--plot and the output are the same file")
    for p in (out, plot):
        if p is not None and not p.parent.is_dir():
            raise CliError(f"cannot write {p}: the folder {p.parent} does not exist")
    src: Any = inputs[0] if len(inputs) == 1 else [Path(x) for x in inputs]
    if isinstance(src, str) and src != "-":
        src = Path(src)
    return src, out, plot


def _fuse(rec: Any, params: Any, frame: str, offline: bool) -> Any:
    import rotorfusion

    from .io.recording import fuse_recording

    kwargs: dict[str, Any] = {}
    if offline:
        if "offline" not in inspect.signature(rotorfusion.fuse).parameters:
            raise CliError("--offline: this version of rotorfusion.fuse has no offline mode")
        kwargs["offline"] = True
    try:
        return fuse_recording(rec, params=params, frame=frame, **kwargs)
    except ValueError as exc:
        raise CliError(f"{rec.meta.get('source', rec.name)}: {exc}") from None


def _reference_error(rec: Any, q: np.ndarray, frame: str) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The reference in ``frame`` and the total error (deg) on the rows that count, else NaN."""
    if rec.ref_quat is None:
        return None, None
    from .conventions import change_frame
    from .quaternion import angle_between

    with np.errstate(invalid="ignore"):
        ref = change_frame(rec.ref_quat, rec.frame, frame)
        err = np.degrees(angle_between(q, ref))
    counted = np.isfinite(err)
    if rec.movement is not None:
        counted &= rec.movement
    return ref, np.where(counted, err, np.nan)


def _run(args: argparse.Namespace) -> int:
    from .io import read_recording
    from .pipeline import orientation_columns, write_orientation

    src, out, plot = _paths(args)
    if plot is not None:
        import importlib.util

        if importlib.util.find_spec("matplotlib") is None:
            raise CliError("--plot needs matplotlib: pip install rotorfusion[plot]")
    from . import chunked, overlap
    from .pipeline import RunOptions

    params = _params(args, offline=args.offline)
    options = _reader_options(args)
    if _chunked(args, src, out, plot, options):
        return 0
    opts = RunOptions(reader=options, params=params, frame=args.frame, offline=args.offline,
                      euler=args.euler)
    is_csv = isinstance(src, Path) and src.suffix.lower() in (".csv", ".tsv", ".txt")
    bar_ok = not args.quiet and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    lines = _count_lines(src) if bar_ok and is_csv else 0
    rec = None
    try:
        if plot is None and overlap.can_overlap(src, out, opts):
            # (a Parquet file, fused while it is read; with a reference only read)
            n = chunked.estimated_rows(src)
            with _progress(n, "writing", bar_ok and n > PROGRESS_MIN_ROWS) as update:
                rec, written, flagged = overlap.fuse_while_reading(src, out, opts, progress=update,
                                                                   reference=False)
            if written is not None:
                _recording_notes(rec, args)
                _note(f"wrote {out}: {written} rows, {written - flagged} valid", args.quiet)
                return 0
        else:
            with _progress(lines, "reading", bar_ok and lines > PROGRESS_MIN_ROWS) as update:
                rec = read_recording(src, **options, frame=args.frame, progress=update)
    except overlap.FuseError as exc:
        _fuse_failed(exc.error, rec_source=str(src), out=out)
    except FileNotFoundError:
        raise CliError(f"{src}: no such file") from None
    except (ModuleNotFoundError, ValueError) as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot read {src}: {exc.strerror or exc}") from None
    assert rec is not None
    if len(rec) == 0:
        raise CliError(f"{src}: the recording has no samples")
    if plot is None and rec.ref_quat is None and not args.offline and \
            out.suffix.lower() in (".csv", ".parquet"):
        return _fuse_and_write(args, rec, out, params, bar_ok)
    result = _fuse(rec, params, args.frame, args.offline)
    # (notes only once the fusion has worked: a failed run says one line, its error)
    _recording_notes(rec, args)
    q = result.quat
    valid = result.valid
    t = rec.time
    table = orientation_columns(t, result, euler=args.euler)
    n = len(rec)
    try:
        with _progress(n, "writing", bar_ok and n > PROGRESS_MIN_ROWS and out.suffix.lower() == ".csv"
                       ) as update:
            write_orientation(out, table, frame=args.frame, progress=update)
    except OSError as exc:
        raise CliError(f"cannot write {out}: {exc.strerror or exc}") from None
    ref, err = _reference_error(rec, q, args.frame)
    _note(f"wrote {out}: {n} rows, {int(valid.sum())} valid", args.quiet)
    label = "total error"
    if err is not None and np.isfinite(err).any():
        counted = np.isfinite(err)
        rows = "movement rows" if rec.movement is not None else "rows"
        rmse = float(np.sqrt(np.mean(err[counted] ** 2)))
        label = f"total error, RMSE {rmse:.2f}° over the {rows} with a reference"
        _note(f"total error against the reference: RMSE {rmse:.2f}° over {int(counted.sum())} "
              f"{rows}", args.quiet)
    if plot is not None:
        from .plot import plot_orientation

        try:
            plot_orientation(plot, t, q, ref_quat=ref, error_deg=err, error_label=label,
                             title=f"{rec.name} ({args.frame})")
        except OSError as exc:
            raise CliError(f"cannot write {plot}: {exc.strerror or exc}") from None
        _note(f"wrote {plot}", args.quiet)
    return 0


def _fuse_and_write(args: argparse.Namespace, rec: Any, out: Path, params: Any, bar_ok: bool) -> int:
    """Fuse a recording read whole and write it a chunk at a time (no orientations are kept
    for a plot or a reference): the output of ``fuse`` + ``write_orientation``, in less memory."""
    from . import chunked
    from .pipeline import RunOptions

    opts = RunOptions(params=params, frame=args.frame, euler=args.euler)
    n = len(rec)
    try:
        with _progress(n, "writing", bar_ok and n > PROGRESS_MIN_ROWS) as update:
            rows, flagged = chunked.fuse_and_write(rec, out, opts, progress=update)
    except (ValueError, OSError) as exc:
        _fuse_failed(exc, rec_source=str(rec.meta.get("source", rec.name)), out=out)
    _recording_notes(rec, args)
    _note(f"wrote {out}: {rows} rows, {rows - flagged} valid", args.quiet)
    return 0


def _fuse_failed(exc: BaseException, *, rec_source: str, out: Path) -> NoReturn:
    """The error of fusing (a ValueError) or of writing the output (an OSError)."""
    if isinstance(exc, OSError):
        raise CliError(f"cannot write {out}: {exc.strerror or exc}") from None
    raise CliError(f"{rec_source}: {exc}") from None


def _chunked(args: argparse.Namespace, src: Any, out: Path, plot: Path | None,
             options: dict[str, Any]) -> bool:
    """Run a large (or ``--chunk-rows``) CSV/Parquet input in chunks; whether it was."""
    from . import chunked
    from .pipeline import RunOptions

    if args.chunk_rows is not None and args.chunk_rows < 2:
        raise CliError(f"--chunk-rows must be at least 2, got {args.chunk_rows}")
    opts = RunOptions(reader=options, params=_params(args, offline=args.offline), frame=args.frame,
                      offline=args.offline, euler=args.euler, chunk_rows=args.chunk_rows)
    if plot is not None or not chunked.wants_chunks(src, out, opts):
        if args.chunk_rows is not None:
            raise CliError("--chunk-rows: only a CSV, Parquet, NPZ or HDF5 file into a .csv or "
                           ".parquet output, without --offline or --plot, can be processed in chunks")
        return False
    bar_ok = not args.quiet and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    try:
        with _progress(chunked.estimated_rows(src), "fusing", bar_ok) as update:
            summary = chunked.process_chunked(src, out, opts, progress=update,
                                              chunk_rows=args.chunk_rows or chunked.CHUNK_ROWS)
    except (ModuleNotFoundError, ValueError) as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"{src}: {exc.strerror or exc}") from None
    for found in summary.notes:
        _found(found, args.quiet)
    _note(f"wrote {out}: {summary.rows} rows, {summary.rows - summary.flagged} valid", args.quiet)
    return True


# --- stream -----------------------------------------------------------------------------------

class _StreamRows:
    """Turns the text lines of a stream into samples, remembering the time of the last good row."""

    def __init__(self, names: list[str], cols: Any, units: dict[str, str], delimiter: str,
                 rate: float | None, decimal: str = ".") -> None:
        from .io.csv import ACC_UNITS, GYR_UNITS, TIME_UNITS

        self.names, self.cols, self.delimiter, self.rate = names, cols, delimiter, rate
        self.decimal = decimal
        self.g_scale, self.a_scale = GYR_UNITS[units["gyr"]], ACC_UNITS[units["acc"]]
        self.t_scale = TIME_UNITS[units["time"]]
        self.picks = [*cols.gyr, *cols.acc, *(cols.mag or ())]
        self.t_prev: float | None = None
        self.index = 0

    def parse(self, raw: str) -> tuple[float, list[float] | None, str | None]:
        """``(time s, [gyr, acc, mag] in SI, None)`` or ``(time or NaN, None, what is wrong)``."""
        from .io.csv import parse_float

        index, self.index = self.index, self.index + 1
        t = math.nan if self.rate is None else index / self.rate
        try:
            fields = next(csv.reader([raw], delimiter=self.delimiter,
                                     skipinitialspace=self.delimiter == " "))
        except csv.Error as exc:  # a lone carriage return, an over-long field
            return t, None, f"unreadable row ({exc})"
        if len(fields) != len(self.names):
            return t, None, f"{len(fields)} fields, but the header has {len(self.names)}"
        tc = self.cols.time if self.rate is None else None
        needed = [*(() if tc is None else (tc,)), *self.picks]
        if self.decimal == ",":
            fields = [f.replace(",", ".") for f in fields]
        bad = next((i for i in needed if not _is_number(fields[i])), None)
        if tc is not None and bad != tc:
            t = parse_float(fields[tc]) * self.t_scale
        if bad is not None:
            return t, None, f"column {self.names[bad]!r}: {fields[bad]!r} is not a number"
        if tc is not None:
            if not math.isfinite(t):
                return t, None, f"the time ({self.names[tc]!r}) is not a finite number"
            if self.t_prev is not None and t <= self.t_prev:
                return t, None, (f"the time ({self.names[tc]!r}) does not increase: {t!r} after "
                                 f"{self.t_prev!r}")
        v = [parse_float(fields[i]) for i in self.picks]
        scaled = ([x * self.g_scale for x in v[0:3]] + [x * self.a_scale for x in v[3:6]] + v[6:])
        return t, scaled, None

    def step(self, t: float) -> float:
        """The time step to the good row at ``t`` (and remember ``t``)."""
        if self.rate is not None:
            return 1.0 / self.rate
        # NaN for the first row: its step is the one to the next row (the caller waits for it)
        dt = math.nan if self.t_prev is None else t - self.t_prev
        self.t_prev = t
        return dt


def _stream_header(inp: Any, args: argparse.Namespace, delimiter: str | None) -> tuple[int, _StreamRows]:
    from .io.csv import find_columns, guess_delimiter, resolve_units

    line_no = 0
    for raw in inp:
        line_no += 1
        if raw.strip() and not raw.lstrip().startswith("#"):
            break
    else:
        raise CliError("stdin: no header row")
    try:
        delim = delimiter or guess_delimiter([raw.rstrip("\r\n")])
        names = next(csv.reader([raw], delimiter=delim, skipinitialspace=delim == " "))
        cols = find_columns(names, gyr=args.gyr, acc=args.acc, mag=args.mag, time=args.time,
                            no_mag=args.no_mag)
        units = resolve_units(cols, gyr_unit=args.gyr_unit, acc_unit=args.acc_unit,
                              time_unit=args.time_unit)
    except (ValueError, csv.Error) as exc:
        raise CliError(f"stdin, line {line_no}: {exc}") from None
    if cols.time is None and args.rate is None:
        raise CliError(f"stdin, line {line_no}: no time column (looked for time, timestamp, t) and "
                       f"no --rate; the columns are {', '.join(map(repr, names))}")
    return line_no, _StreamRows(names, cols, units, delim, args.rate, args.decimal or ".")


def _stream(args: argparse.Namespace) -> int:
    from .filters import RotorFilter
    from .filters.kernel import FLAG_GYR_INVALID, FLAG_UNINITIALIZED, FLAGS_INVALID
    from .io.recording import FLAG_HELD
    from .quaternion import euler_from_quaternion

    options = _reader_options(args)
    params = _params(args)
    inp, out = sys.stdin, sys.stdout
    if hasattr(inp, "reconfigure"):
        # bytes that are not text (a serial glitch) become U+FFFD: that row is reported and
        # held like any unreadable row, instead of a UnicodeDecodeError ending the stream
        inp.reconfigure(errors="replace")
    line_no, rows = _stream_header(inp, args, options["delimiter"])
    has_mag = rows.cols.mag is not None
    if not has_mag:
        _note(_six_axis_note(args.no_mag), args.quiet)
    filt = RotorFilter(params, frame=args.frame)
    euler = ["roll", "pitch", "yaw"] if args.euler else []
    row_format = ",".join(["%r", *[_QUAT_FORMAT] * 4, *[_EULER_FORMAT] * len(euler), "%d", "%d"]) + "\n"
    over_run = 0
    warned_deg = rows.g_scale != 1.0  # deg/s was given or stated by the names
    held_flags = FLAG_HELD | FLAG_GYR_INVALID | FLAG_UNINITIALIZED

    def emit(t: float, q: np.ndarray, flags: int) -> None:
        row: list[Any] = [float(t), *q.tolist()]
        if euler:
            with np.errstate(invalid="ignore"):
                row.extend(euler_from_quaternion(q, degrees=True).tolist())
        row.extend((int((flags & FLAGS_INVALID) == 0), flags))
        out.write(row_format % tuple(row))

    def held(t: float) -> None:
        emit(t, filt.quat, held_flags if filt.flags & FLAG_UNINITIALIZED or np.isnan(filt.quat[0])
             else FLAG_HELD | FLAG_GYR_INVALID)

    # With timed rows, the step of the first good row is the one to the second (as `fuse`
    # takes it). That row is answered at once (it initialises the state from its measurement,
    # whatever the step); when the second good row arrives, the first is run again from the
    # saved state with the right step, so what follows equals `run` on the same rows.
    first: tuple[dict[str, Any], list[float]] | None = None

    def update(v: list[float], dt: float) -> None:
        filt.update(v[0:3], v[3:6], v[6:9] if has_mag else None, dt=dt)

    try:
        out.write(",".join(["time", "qw", "qx", "qy", "qz", *euler, "valid", "flags"]) + "\n")
        out.flush()
        for raw in inp:
            line_no += 1
            if not raw.strip():
                continue
            t, v, problem = rows.parse(raw)
            if v is None:
                _warn(f"stdin, line {line_no}: {problem}; the orientation is held, valid = 0")
                held(t)
            else:
                if not warned_deg:
                    over_run = over_run + 1 if math.hypot(*v[0:3]) > DEG_S_SUSPECT_RAD_S else 0
                    if over_run >= DEG_S_SUSPECT_SAMPLES:
                        _warn(_deg_s_warning())
                        warned_deg = True
                dt = rows.step(t)
                if math.isnan(dt):  # the first good timed row: provisional step
                    first = (filt.state, v)
                    dt = 1.0
                elif first is not None:
                    filt.set_state(first[0])
                    update(first[1], dt)
                    first = None
                update(v, dt)
                emit(t, filt.quat, filt.flags)
            out.flush()
    except BrokenPipeError:
        # the reader went away (`| head`): stop quietly, and keep Python from complaining
        # about the unflushable stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), out.fileno())
    return 0


def _is_number(text: str) -> bool:
    try:
        float(text.strip() or "nan")
    except ValueError:
        return False
    return True

"""One entry point for every recording format: :func:`read_recording` picks the reader.

By suffix (``.csv``, ``.csv.gz`` …, ``.npz``, ``.hdf5``, ``.parquet``); ``-`` (stdin) and a pipe
without a suffix (``<(zcat log.csv.gz)``) are CSV text; several files, a folder or a ``.zip`` are
one recording of per-sensor files (:func:`rotorfusion.io.merge.read_sensor_files`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..conventions import Frame
from .csv import read_csv
from .npz import read_npz
from .recording import Recording

__all__ = ["COMPRESSION_SUFFIXES", "CSV_SUFFIXES", "HDF5_SUFFIXES", "NPZ_SUFFIXES", "PARQUET_SUFFIXES",
           "parquet_arguments", "read_recording"]

CSV_SUFFIXES = (".csv", ".tsv", ".txt")
COMPRESSION_SUFFIXES = (".gz", ".bz2", ".xz")
PARQUET_SUFFIXES = (".parquet", ".pq")
NPZ_SUFFIXES = (".npz",)
HDF5_SUFFIXES = (".hdf5", ".h5")


def read_recording(
    path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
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
    frame: Frame | str | None = None,
    delimiter: str | None = None,
    decimal: str | None = None,
    progress: Callable[[int], object] | None = None,
) -> Recording:
    """Read a recording from a CSV, NPZ, Parquet or BROAD HDF5 file, or from per-sensor files.

    ``.csv``, ``.tsv``, ``.txt`` (also ``.gz``, ``.bz2``, ``.xz``; compression is found by
    content), ``-`` (stdin) and a pipe: :func:`rotorfusion.io.csv.read_csv` (all options apply).
    ``.parquet``: :func:`rotorfusion.io.parquet.read_parquet` (needs pyarrow; column and unit
    options apply). Several paths, a folder or a ``.zip``: the per-sensor files of one recording
    (phyphox, Sensor Logger), merged onto the gyroscope's clock by
    :func:`rotorfusion.io.merge.read_sensor_files`.
    ``.npz``: :func:`rotorfusion.io.npz.read_npz` (units, ``rate``, ``no_mag``, ``frame``).
    ``.hdf5``, ``.h5``: :func:`rotorfusion.io.load_broad` (SI units, ENU reference; only
    ``no_mag`` applies).

    Parameters
    ----------
    path : str or path-like
        The recording.
    gyr, acc, mag, time, ref, no_mag, gyr_unit, acc_unit, mag_unit, time_unit, rate, delimiter, \
decimal, progress
        As in :func:`rotorfusion.io.csv.read_csv`.
    frame : Frame or str, optional
        Earth frame of the reference quaternions when the file does not state it (a CSV; an
        NPZ without a ``frame`` array); default ENU. The BROAD reference is always ENU.

    Returns
    -------
    Recording
        In rad/s, m/s², µT, s.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        An unknown suffix, an option that does not apply to the format (named), or the
        reader's own errors.
    """
    given = {"gyr": gyr, "acc": acc, "mag": mag, "time": time, "ref": ref,
             "gyr_unit": gyr_unit, "acc_unit": acc_unit, "mag_unit": mag_unit,
             "time_unit": time_unit, "rate": rate, "delimiter": delimiter, "decimal": decimal}
    csv_options = {k: v for k, v in given.items()}
    if not isinstance(path, (str, os.PathLike)):
        paths = [Path(x) for x in path]
        if len(paths) != 1:
            from .merge import read_sensor_files

            return read_sensor_files(paths, no_mag=no_mag, **{  # type: ignore[arg-type]
                k: v for k, v in csv_options.items() if k not in ("ref",)})
        path = paths[0]
    if str(path) == "-":
        return read_csv("-", no_mag=no_mag, frame=Frame.ENU if frame is None else frame,
                        progress=progress, **csv_options)  # type: ignore[arg-type]
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"no such file: {p}")
    suffixes = [x.lower() for x in p.suffixes]
    if suffixes and suffixes[-1] in COMPRESSION_SUFFIXES:
        suffixes = suffixes[:-1]
    suffix = suffixes[-1] if suffixes else ""
    if p.is_dir() or suffix == ".zip":
        from .merge import read_sensor_files

        return read_sensor_files(p, no_mag=no_mag, **{  # type: ignore[arg-type]
            k: v for k, v in csv_options.items() if k not in ("ref",)})
    if not p.is_file() and suffix:
        raise FileNotFoundError(f"not a file: {p}")

    def refuse(allowed: Sequence[str], kind: str) -> None:
        bad = [k for k, v in given.items() if v is not None and k not in allowed]
        if bad:
            raise ValueError(f"{p.name}: the option(s) {', '.join(bad)} do not apply to {kind} files")

    if suffix in CSV_SUFFIXES or not p.is_file():  # (a pipe: /dev/fd/N, a FIFO)
        return read_csv(p, no_mag=no_mag, frame=Frame.ENU if frame is None else frame,
                        progress=progress, **csv_options)  # type: ignore[arg-type]
    if suffix in PARQUET_SUFFIXES:
        from .parquet import read_parquet

        return read_parquet(p, **parquet_arguments(p, given, no_mag=no_mag, frame=frame))
    if suffix in NPZ_SUFFIXES:
        refuse(("gyr_unit", "acc_unit", "time_unit", "rate"), "NPZ")
        return read_npz(p, gyr_unit=gyr_unit, acc_unit=acc_unit, time_unit=time_unit, rate=rate,
                        no_mag=no_mag, frame=frame)
    if suffix in HDF5_SUFFIXES:
        refuse((), "BROAD HDF5")
        from .broad import load_broad  # h5py is an optional extra

        rec = load_broad(p)
        if no_mag:
            rec = Recording(gyr=rec.gyr, acc=rec.acc, mag=None, rate=rec.rate,
                            timestamps=rec.timestamps, ref_quat=rec.ref_quat,
                            movement=rec.movement, name=rec.name, frame=rec.frame, meta=rec.meta)
        return rec
    known = ", ".join((*CSV_SUFFIXES, *NPZ_SUFFIXES, *PARQUET_SUFFIXES, *HDF5_SUFFIXES, ".zip"))
    raise ValueError(f"{p.name}: unknown file type {suffix or '(no suffix)'!r}; expected one of {known}")


def parquet_arguments(p: Path, given: Mapping[str, Any], *, no_mag: bool = False,
                      frame: Frame | str | None = None) -> dict[str, Any]:
    """The keyword arguments of :func:`~rotorfusion.io.parquet.read_parquet` (and
    ``open_parquet``) for :func:`read_recording`'s options ``given`` (None: not given);
    ValueError naming the options that do not apply to a Parquet file."""
    bad = [k for k, v in given.items() if v is not None and k not in _PARQUET_OPTIONS]
    if bad:
        raise ValueError(f"{p.name}: the option(s) {', '.join(bad)} do not apply to Parquet files")
    return {**{k: given.get(k) for k in _PARQUET_OPTIONS}, "no_mag": no_mag,
            "frame": Frame.ENU if frame is None else frame}


_PARQUET_OPTIONS = ("gyr", "acc", "mag", "time", "ref", "gyr_unit", "acc_unit", "mag_unit", "time_unit",
                    "rate")

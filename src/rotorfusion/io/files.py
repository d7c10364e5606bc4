"""One entry point for every recording format: :func:`read_recording` picks the reader by suffix."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

from ..conventions import Frame
from .csv import read_csv
from .npz import read_npz
from .recording import Recording

__all__ = ["CSV_SUFFIXES", "HDF5_SUFFIXES", "NPZ_SUFFIXES", "read_recording"]

CSV_SUFFIXES = (".csv", ".tsv", ".txt")
NPZ_SUFFIXES = (".npz",)
HDF5_SUFFIXES = (".hdf5", ".h5")


def read_recording(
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
    time_unit: str | None = None,
    rate: float | None = None,
    frame: Frame | str | None = None,
    delimiter: str | None = None,
    progress: Callable[[int], object] | None = None,
) -> Recording:
    """Read a recording from a CSV, NPZ or BROAD HDF5 file, chosen by the file's suffix.

    ``.csv``, ``.tsv``, ``.txt``: :func:`rotorfusion.io.csv.read_csv` (all options apply).
    ``.npz``: :func:`rotorfusion.io.npz.read_npz` (units, ``rate``, ``no_mag``, ``frame``).
    ``.hdf5``, ``.h5``: :func:`rotorfusion.io.load_broad` (SI units, ENU reference; only
    ``no_mag`` applies).

    Parameters
    ----------
    path : str or path-like
        The recording.
    gyr, acc, mag, time, ref, no_mag, gyr_unit, acc_unit, time_unit, rate, delimiter, progress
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
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such file: {p}")
    suffix = p.suffix.lower()
    given = {"gyr": gyr, "acc": acc, "mag": mag, "time": time, "ref": ref,
             "gyr_unit": gyr_unit, "acc_unit": acc_unit, "time_unit": time_unit, "rate": rate,
             "delimiter": delimiter}

    def refuse(allowed: Sequence[str], kind: str) -> None:
        bad = [k for k, v in given.items() if v is not None and k not in allowed]
        if bad:
            raise ValueError(f"{p.name}: the option(s) {', '.join(bad)} do not apply to {kind} files")

    if suffix in CSV_SUFFIXES:
        return read_csv(p, gyr=gyr, acc=acc, mag=mag, time=time, ref=ref, no_mag=no_mag,
                        gyr_unit=gyr_unit, acc_unit=acc_unit, time_unit=time_unit, rate=rate,
                        frame=Frame.ENU if frame is None else frame, delimiter=delimiter,
                        progress=progress)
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
    known = ", ".join((*CSV_SUFFIXES, *NPZ_SUFFIXES, *HDF5_SUFFIXES))
    raise ValueError(f"{p.name}: unknown file type {suffix or '(no suffix)'!r}; expected one of {known}")

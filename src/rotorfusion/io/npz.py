"""NPZ recordings (numpy's zipped arrays): reading a Recording, writing arrays atomically.

A recording NPZ holds the arrays ``gyr`` (N, 3), ``acc`` (N, 3) and optionally ``mag`` (N, 3),
``time`` (N,) (or ``timestamps``), ``rate`` (a scalar, Hz), ``ref_quat`` (N, 4), ``movement``
(N,) and ``frame`` (a string). The BROAD names ``imu_gyr``, ``imu_acc``, ``imu_mag``,
``opt_quat`` and ``sampling_rate`` are accepted too.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..conventions import Frame
from ._atomic import atomic_output
from .columns import ACC_UNITS, GYR_UNITS, TIME_UNITS
from .recording import Recording

__all__ = ["read_npz", "write_npz"]

_ALIASES = {
    "gyr": ("gyr", "imu_gyr"),
    "acc": ("acc", "imu_acc"),
    "mag": ("mag", "imu_mag"),
    "time": ("time", "timestamps"),
    "rate": ("rate", "sampling_rate"),
    "ref_quat": ("ref_quat", "opt_quat"),
    "movement": ("movement",),
    "frame": ("frame",),
}


def _get(data: Mapping[str, np.ndarray], key: str, path: str) -> np.ndarray | None:
    hits = [k for k in _ALIASES[key] if k in data]
    if len(hits) > 1:
        raise ValueError(f"{path}: both {hits[0]!r} and {hits[1]!r} are present; keep one")
    return data[hits[0]] if hits else None


def _load_arrays(path: str | os.PathLike[str], src: str) -> dict[str, np.ndarray]:
    """Every array of the NPZ file, or a ValueError saying it is not a readable NPZ file.

    Uncompressed members (``np.savez``) are read straight from their offsets in the file, one
    copy each (:mod:`rotorfusion.io.stream`); compressed ones through :func:`numpy.load`.
    """
    from .stream import npz_members, read_npz_member

    members = npz_members(path)
    if members:
        try:
            with open(path, "rb") as fh:
                return {k: read_npz_member(fh, m) for k, m in members.items()}
        except Exception:  # (damaged: numpy's reader below says what is wrong)
            pass
    # The file is opened here, not by np.load: numpy leaves its own handle open when the zip
    # directory turns out to be broken (a truncated file).
    with open(path, "rb") as fh:
        try:
            loaded = np.load(fh, allow_pickle=False)
            if not hasattr(loaded, "files"):  # a .npy file: one array, no names
                raise ValueError("it holds a single array, not named arrays")
            with loaded as npz:
                return {k: npz[k] for k in npz.files}
        # Everything in this block parses the file's bytes, and a corrupt file makes zipfile,
        # zlib and numpy's format reader raise many kinds of exception (BadZipFile, EOFError,
        # zlib.error, NotImplementedError for an unknown compression, ...): all mean "unreadable".
        except Exception as exc:
            raise ValueError(f"{src}: not a readable NPZ file ({exc})") from None


def _numeric(arr: np.ndarray, name: str, src: str, *, ndim: int, width: int | None = None) -> np.ndarray:
    """``arr`` as float64 if it holds real numbers (or booleans) of the expected shape."""
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{src}: {name!r} must hold real numbers, got dtype {arr.dtype}")
    if arr.ndim != ndim or (width is not None and arr.shape[-1] != width):
        want = "(N,)" if ndim == 1 else f"(N, {width})"
        raise ValueError(f"{src}: {name!r} must have shape {want}, got shape {arr.shape}")
    return np.asarray(arr, dtype=float)


def _unit(kind: str, given: str | None, table: Mapping[str, float]) -> float:
    unit = next(iter(table)) if given is None else given
    if unit not in table:
        raise ValueError(f"{kind} must be one of {', '.join(table)}, got {unit!r}")
    return table[unit]


def read_npz(
    path: str | os.PathLike[str],
    *,
    gyr_unit: str | None = None,
    acc_unit: str | None = None,
    time_unit: str | None = None,
    rate: float | None = None,
    no_mag: bool = False,
    frame: Frame | str | None = None,
) -> Recording:
    """Read a recording from an NPZ file (layout in the module documentation).

    Parameters
    ----------
    path : str or path-like
        The ``.npz`` file; it is opened without pickle support, so it cannot run code.
    gyr_unit : {"rad/s", "deg/s"}, optional
        Unit of ``gyr``; default rad/s.
    acc_unit : {"m/s2", "g"}, optional
        Unit of ``acc``; default m/s².
    time_unit : {"s", "ms", "us", "ns"}, optional
        Unit of ``time``; default s.
    rate : float, optional
        Sampling rate, Hz; replaces the file's ``time`` and ``rate``.
    no_mag : bool, default False
        Ignore ``mag`` (6-axis mode).
    frame : Frame or str, optional
        Earth frame of ``ref_quat`` when the file has no ``frame`` array; default ENU.

    Returns
    -------
    Recording
        In rad/s, m/s², s; ``meta["units"]`` records the units converted from.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        Not a readable NPZ file (not a zip, truncated, corrupt: the message says what numpy or
        zipfile found), ``gyr`` or ``acc`` missing (listing the arrays present), an array that
        does not hold real numbers or has the wrong shape (named), arrays of different lengths, a
        time that is not finite or does not increase (naming the row), a ``rate`` that is not one
        positive number, no samples, no time and no rate.
    """
    src = str(path)
    if not Path(path).is_file():
        raise FileNotFoundError(f"no such file: {src}")
    data = _load_arrays(path, src)
    gyr, acc = _get(data, "gyr", src), _get(data, "acc", src)
    if gyr is None or acc is None:
        missing = [k for k, v in (("gyr", gyr), ("acc", acc)) if v is None]
        raise ValueError(f"{src}: no {' or '.join(map(repr, missing))} array; the file holds "
                         f"{sorted(data) or '(nothing)'}")
    gyr = _numeric(gyr, "gyr", src, ndim=2, width=3)
    acc = _numeric(acc, "acc", src, ndim=2, width=3)
    mag = None if no_mag else _get(data, "mag", src)
    mag = None if mag is None else _numeric(mag, "mag", src, ndim=2, width=3)
    t = _get(data, "time", src)
    t = None if t is None else _numeric(t, "time", src, ndim=1)
    file_rate = _get(data, "rate", src)
    ref = _get(data, "ref_quat", src)
    ref = None if ref is None else _numeric(ref, "ref_quat", src, ndim=2, width=4)
    mov = _get(data, "movement", src)
    mov = None if mov is None else _numeric(mov, "movement", src, ndim=1)
    stored_frame = _get(data, "frame", src)
    n = len(gyr)
    if n == 0:
        raise ValueError(f"{src}: 'gyr' has no rows (no samples)")
    for name, arr in (("acc", acc), ("mag", mag), ("time", t), ("ref_quat", ref), ("movement", mov)):
        if arr is not None and len(arr) != n:
            raise ValueError(f"{src}: {name!r} has {len(arr)} rows but 'gyr' has {n} rows")
    if rate is None and t is None:
        if file_rate is None:
            raise ValueError(f"{src}: no 'time' array and no 'rate'; give the rate")
        if file_rate.dtype.kind not in "iuf" or file_rate.size != 1:
            raise ValueError(f"{src}: 'rate' must be one number (Hz), got dtype {file_rate.dtype} "
                             f"and shape {file_rate.shape}")
        rate = float(file_rate.reshape(-1)[0])
    timestamps = None
    if rate is None and t is not None:
        t_scale = _unit("time_unit", time_unit, TIME_UNITS)
        timestamps = t if t_scale == 1.0 else t * t_scale
        bad = np.flatnonzero(~np.isfinite(timestamps))
        if bad.size:
            raise ValueError(f"{src}: time[{bad[0]}] is {timestamps[bad[0]]}, not a finite number")
        # not np.diff, which overflows (and warns) for finite times near ±1e308
        steps = np.flatnonzero(timestamps[1:] <= timestamps[:-1])
        if steps.size:
            i = int(steps[0]) + 1
            raise ValueError(f"{src}: the time does not increase at row {i}: time[{i}] = "
                             f"{timestamps[i]!r} after time[{i - 1}] = {timestamps[i - 1]!r}")
    g_scale = _unit("gyr_unit", gyr_unit, GYR_UNITS)
    a_scale = _unit("acc_unit", acc_unit, ACC_UNITS)
    if stored_frame is not None:
        frame = str(stored_frame)
    elif frame is None:
        frame = Frame.ENU
    meta = {"source": src, "format": "npz",
            "units": {"gyr": gyr_unit or "rad/s", "acc": acc_unit or "m/s2",
                      "time": (time_unit or "s") if timestamps is not None else None}}
    try:
        # over="ignore": a finite reading too large for the unit becomes inf (the filter skips
        # it); Recording's own check of the times uses np.diff, see above
        with np.errstate(over="ignore"):
            return Recording(gyr=gyr if g_scale == 1.0 else gyr * g_scale,
                             acc=acc if a_scale == 1.0 else acc * a_scale, mag=mag, rate=rate,
                             timestamps=timestamps, ref_quat=ref, movement=mov,
                             name=Path(path).stem, frame=Frame.parse(frame).value, meta=meta)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{src}: {exc}") from None


def write_npz(path: str | os.PathLike[str], arrays: Mapping[str, Any], *, compress: bool = False) -> None:
    """Write named arrays to an NPZ file, atomically (temporary file, then rename).

    Parameters
    ----------
    path : str or path-like
        The output file; written as given (numpy's habit of appending ``.npz`` does not apply).
    arrays : mapping of str to array_like
        Name → array; object arrays are refused (they would need pickle to read back).
    compress : bool, default False
        Use zip deflate compression.

    Raises
    ------
    ValueError
        An empty mapping, a bad name, or an object array.
    OSError
        When the folder is missing or not writable (no file is created).
    """
    if not isinstance(arrays, Mapping) or not arrays:
        raise ValueError("arrays must be a non-empty mapping of name to array")
    out = {}
    for name, value in arrays.items():
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"array names must be identifiers, got {name!r}")
        arr = np.asarray(value)
        if arr.dtype.kind == "O":
            raise ValueError(f"array {name!r} has dtype object, which NPZ cannot store without pickle")
        out[name] = arr
    with atomic_output(path, "wb") as f:
        if compress:
            np.savez_compressed(f, **out)  # type: ignore[arg-type]
        else:
            np.savez(f, **out)  # type: ignore[arg-type]

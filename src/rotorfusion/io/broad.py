"""The BROAD benchmark's HDF5 trials (Laidig, Caruso, Cereatti & Seel, Data 2021, 6(7):72).

A trial file holds ``imu_gyr`` (N, 3) rad/s, ``imu_acc`` (N, 3) m/s², ``imu_mag`` (N, 3) µT,
``movement`` (N,) bool, ``opt_quat`` (N, 4) (sensor-to-ENU, NaN rows where the optical reference
was lost) and the attribute ``sampling_rate`` (Hz); optionally ``opt_pos`` and the attribute
``info``. The benchmark's ``trials.json`` (descriptions and groups), when it lies beside the file,
adds the trial's description and groups to :attr:`Recording.meta`.

Reading needs ``h5py``, the ``data`` extra: ``pip install rotorfusion[data]``.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .recording import Recording

__all__ = ["BROAD_DATASETS", "find_broad_files", "load_broad", "main_group", "read_trials_json"]

#: Datasets every BROAD trial file must contain.
BROAD_DATASETS = ("imu_gyr", "imu_acc", "imu_mag", "movement", "opt_quat")

_INSTALL_HINT = "reading BROAD HDF5 files needs h5py: pip install rotorfusion[data]"


def _import_h5py() -> Any:
    try:
        import h5py
    except ImportError as exc:
        raise ModuleNotFoundError(_INSTALL_HINT, name="h5py") from exc
    return h5py


@functools.lru_cache(maxsize=16)
def _trials_json_cached(path: str, mtime_ns: int) -> dict[str, Any]:
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    if not isinstance(data, dict) or not isinstance(data.get("trials"), dict):
        raise ValueError(f"{path} is not a BROAD trials.json (no 'trials' object)")
    return data


def read_trials_json(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The BROAD ``trials.json`` as a dict (``groups`` list and ``trials`` mapping), cached.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If it is not valid JSON with a ``trials`` object.
    """
    p = Path(path)
    try:
        return _trials_json_cached(str(p.resolve()), p.stat().st_mtime_ns)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p} is not valid JSON: {exc}") from exc


def main_group(trial_groups: Iterable[str], group_info: Iterable[dict[str, Any]] = ()) -> str:
    """The one group that characterises a trial: its disturbance if it has one, else its level-1 group.

    Parameters
    ----------
    trial_groups : iterable of str
        The trial's groups from ``trials.json``, e.g. ``["all_trials", "disturbed", "tapping"]``.
    group_info : iterable of dict
        The ``groups`` list of ``trials.json`` (``name``, ``level``, ``category``).

    Returns
    -------
    str
        E.g. ``"undisturbed"``, ``"tapping"``, ``"vibration"``, ``"stationary_magnet"``,
        ``"attached_magnet"``; ``""`` if nothing fits.

    Examples
    --------
    >>> info = [{"name": "disturbed", "level": 1, "category": ""},
    ...         {"name": "tapping", "level": 2, "category": "disturbance"}]
    >>> main_group(["all_trials", "disturbed", "tapping"], info)
    'tapping'
    """
    names = list(trial_groups)
    info = {g["name"]: g for g in group_info if isinstance(g, dict) and "name" in g}
    for name in names:
        if info.get(name, {}).get("category") == "disturbance":
            return name
    for name in names:
        if info.get(name, {}).get("level") == 1:
            return name
    for name in ("undisturbed", "disturbed"):
        if name in names:
            return name
    return ""


def _trial_meta(path: Path) -> dict[str, Any]:
    beside = path.parent / "trials.json"
    if not beside.is_file():
        return {}
    data = read_trials_json(beside)
    entry = data["trials"].get(path.stem)
    if not isinstance(entry, dict):
        return {}
    groups = [str(g) for g in entry.get("groups", [])]
    return {"description": str(entry.get("description", "")), "groups": groups,
            "group": main_group(groups, data.get("groups", []))}


class _NotBroad(Exception):
    """A readable HDF5 file that is not in the BROAD layout (internal)."""


def load_broad(path: str | os.PathLike[str], *, with_position: bool = False) -> Recording:
    """Read one BROAD trial (HDF5) into a :class:`Recording`.

    Parameters
    ----------
    path : str or path-like
        A ``<trial>.hdf5`` file in the BROAD layout.
    with_position : bool, default False
        Also store the optical marker position ``opt_pos`` (N, 3), m, in ``meta["opt_pos"]``.

    Returns
    -------
    Recording
        ``gyr`` rad/s, ``acc`` m/s², ``mag`` µT (all (N, 3), sensor frame), ``rate`` Hz,
        ``ref_quat`` (N, 4) sensor-to-ENU with NaN rows, ``movement`` (N,) bool, ``name`` the file
        stem, ``frame`` "ENU". ``meta`` holds ``path``, ``info`` (the file's description
        attribute) and, when ``trials.json`` lies beside the file, ``description``, ``groups``
        and ``group`` (see :func:`main_group`).

    Raises
    ------
    ModuleNotFoundError
        If h5py is missing (the message says ``pip install rotorfusion[data]``).
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        If the file is not HDF5 or is truncated or corrupt, lacks a dataset of
        :data:`BROAD_DATASETS` or the attribute ``sampling_rate`` (or it is not one number), or
        holds arrays of the wrong shape or kind.

    Examples
    --------
    >>> rec = load_broad("02_undisturbed_slow_rotation_B.hdf5")   # doctest: +SKIP
    >>> rec.rate, rec.gyr.shape                                   # doctest: +SKIP
    (285.7142857142857, (53240, 3))
    """
    h5py = _import_h5py()
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such BROAD trial file: {p}")
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise ValueError(f"{p} is not a readable HDF5 file: {exc}") from exc
    with f:
        # A file whose metadata is corrupt opens, then fails on the first access, with the
        # HDF5 error translated to KeyError, RuntimeError, OSError, TypeError or ValueError.
        try:
            missing = [name for name in BROAD_DATASETS if name not in f]
            if missing:
                raise _NotBroad(f"missing dataset(s) {missing} (expected {list(BROAD_DATASETS)})")
            groups = [name for name in BROAD_DATASETS if not isinstance(f[name], h5py.Dataset)]
            if groups:
                raise _NotBroad(f"{groups} must be datasets, not groups")
            if "sampling_rate" not in f.attrs:
                raise _NotBroad("missing attribute 'sampling_rate'")
            data = {name: f[name][()] for name in BROAD_DATASETS}
            rate_attr = np.asarray(f.attrs["sampling_rate"])
            info = f.attrs.get("info", "")
            pos = f["opt_pos"][()] if with_position and "opt_pos" in f else None
        except _NotBroad as exc:
            raise ValueError(f"{p} is not a BROAD trial: {exc}") from None
        except (KeyError, RuntimeError, OSError, TypeError, ValueError) as exc:
            raise ValueError(f"{p} is not a readable HDF5 file: {exc}") from exc
    if rate_attr.dtype.kind not in "iuf" or rate_attr.size != 1:
        raise ValueError(f"{p}: the attribute 'sampling_rate' must be one number (Hz), got dtype "
                         f"{rate_attr.dtype} and shape {rate_attr.shape}")
    rate = float(rate_attr.reshape(-1)[0])
    if isinstance(info, bytes):
        info = info.decode("utf-8", errors="replace")
    meta: dict[str, Any] = {"path": str(p), "info": str(info)}
    meta.update(_trial_meta(p))
    if pos is not None:
        meta["opt_pos"] = np.asarray(pos, dtype=float)
    movement = np.asarray(data["movement"])
    if movement.dtype.kind not in "biuf":
        raise ValueError(f"{p}: 'movement' must hold booleans or numbers, got dtype {movement.dtype}")
    if movement.ndim == 2 and 1 in movement.shape:  # MATLAB-style column vector
        movement = movement.reshape(-1)
    try:
        return Recording(gyr=data["imu_gyr"], acc=data["imu_acc"], mag=data["imu_mag"], rate=rate,
                         ref_quat=data["opt_quat"], movement=movement.astype(bool), name=p.stem,
                         frame="ENU", meta=meta)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{p}: {exc}") from exc


def find_broad_files(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Expand files and folders into the list of ``.hdf5`` trial files.

    Parameters
    ----------
    paths : str or path-like, or an iterable of them
        Files (taken as they are) and folders (their ``*.hdf5`` and ``*.h5`` files, sorted by
        name, not recursive); one path alone is one path (not the characters of a string).

    Returns
    -------
    list of Path
        In the order given, folders expanded, duplicates removed.

    Raises
    ------
    FileNotFoundError
        If a path does not exist.
    ValueError
        If a folder contains no trial file, or no path was given.
    """
    out: list[Path] = []
    seen: set[Path] = set()
    if isinstance(paths, (str, bytes, os.PathLike)):
        paths = [paths]  # type: ignore[list-item]
    given = [Path(os.fsdecode(p)) for p in paths]
    if not given:
        raise ValueError("no trial path given")
    for p in given:
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in (".hdf5", ".h5") and q.is_file())
            if not found:
                raise ValueError(f"folder {p} contains no .hdf5 trial file")
        elif p.exists():
            found = [p]
        else:
            raise FileNotFoundError(f"no such file or folder: {p}")
        for q in found:
            key = q.resolve()
            if key not in seen:
                seen.add(key)
                out.append(q)
    return out

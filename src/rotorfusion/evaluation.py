"""Accuracy on recordings with a reference orientation: the ``evaluate`` sub-command and its API.

:func:`evaluate_recording` fuses one :class:`~rotorfusion.io.Recording` and scores it with the
BROAD metrics (:mod:`rotorfusion.metrics`); :func:`evaluate_trials` does it over many trials (files,
folders of BROAD ``.hdf5`` trials, or preloaded Recordings), for one or several parameter sets and,
optionally, the peer filters of :mod:`rotorfusion.peers` on the same data in the same process.

Command line::

    rotorfusion evaluate PATH... [--params FILE | --preset {paper,default}] [--tau S]
                         [--peers] [--peer NAME] [--offline] [--json OUT] [--plot DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import metrics
from . import peers as peer_mod
from .errors import CliError
from .filters import FilterParams, fuse
from .io import Recording
from .io.broad import find_broad_files, load_broad
from .plot import plot_trial  # (drawn beside the other plots; kept here for old imports)

__all__ = [
    "OURS",
    "Evaluation",
    "TrialEvaluation",
    "add_parser",
    "estimate",
    "evaluate_recording",
    "evaluate_trials",
    "format_table",
    "plot_trial",
]

#: Label of our filter in tables when a single parameter set is evaluated.
OURS = "rotorfusion"


def _check_recording(rec: Any) -> Recording:
    if not isinstance(rec, Recording):
        raise TypeError(f"recording must be a Recording, got {type(rec).__name__}")
    if rec.ref_quat is None:
        raise ValueError(f"recording {rec.name or '(unnamed)'} has no reference orientation (ref_quat)")
    return rec


def estimate(rec: Recording, params: FilterParams | None = None, *, offline: bool = False) -> np.ndarray:
    """Our filter's orientation along a recording, (N, 4) sensor-to-earth in ``rec.frame``.

    Parameters
    ----------
    rec : Recording
        The samples (``mag`` may be None: 6-axis).
    params : FilterParams, optional
        ``FilterParams()`` by default.
    offline : bool, default False
        Use the acausal (forward–backward) mode of :func:`rotorfusion.fuse`.
    """
    if not isinstance(rec, Recording):
        raise TypeError(f"recording must be a Recording, got {type(rec).__name__}")
    kwargs: dict[str, Any] = dict(rec.fuse_kwargs())
    if offline:
        kwargs["offline"] = True
    return fuse(rec.gyr, rec.acc, rec.mag, params=params, frame=rec.frame, **kwargs).quat


def evaluate_recording(rec: Recording, params: FilterParams | None = None, *,
                       offline: bool = False) -> metrics.ErrorRmse:
    """BROAD RMSEs (degrees) of our filter on one recording with a reference orientation.

    Parameters
    ----------
    rec : Recording
        Needs ``ref_quat``; the RMSE counts the samples of ``movement`` (all if None) whose
        reference is finite.
    params : FilterParams, optional
        ``FilterParams()`` by default.
    offline : bool, default False
        Use the acausal mode of :func:`rotorfusion.fuse`.

    Returns
    -------
    ErrorRmse
        Total, heading and inclination RMSE, degrees.

    Raises
    ------
    TypeError, ValueError
        If ``rec`` is not a Recording or has no reference.

    Examples
    --------
    >>> import rotorfusion as rf
    >>> sim = rf.simulate.imu_from_trajectory(rf.simulate.hand_experiment(100.0), 100.0)
    >>> rec = Recording(gyr=sim.gyr, acc=sim.acc, mag=sim.mag, rate=100.0, ref_quat=sim.quat)
    >>> bool(evaluate_recording(rec).total_deg < 1.0)
    True
    """
    rec = _check_recording(rec)
    q = estimate(rec, params, offline=offline)
    return metrics.rmse(q, rec.ref_quat, rec.movement)


@dataclass(frozen=True)
class TrialEvaluation:
    """The scores of every method on one trial.

    Attributes
    ----------
    name : str
        Trial name.
    group : str
        Its group from ``trials.json`` (e.g. ``"undisturbed"``, ``"tapping"``), ``""`` if unknown.
    n_samples : int
        Samples in the trial.
    results : dict of str to ErrorRmse
        Method label → RMSEs, degrees, in table order.
    errors : dict of str to SampleErrors, optional
        Method label → per-sample errors (only with ``keep_errors=True``).
    time : ndarray (N,), optional
        Sample times, s (only with ``keep_errors=True``).
    movement : ndarray (N,) bool, optional
        The samples that count (only with ``keep_errors=True``).
    seconds : dict of str to float
        Method label → wall time of its run on this trial, s.
    """

    name: str
    group: str
    n_samples: int
    results: dict[str, metrics.ErrorRmse]
    errors: dict[str, metrics.SampleErrors] | None = None
    time: np.ndarray | None = None
    movement: np.ndarray | None = None
    seconds: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Evaluation:
    """Scores of every method on every trial, with the means.

    Attributes
    ----------
    trials : tuple of TrialEvaluation
        In input order.
    methods : tuple of str
        Method labels in table order: our parameter sets, then the peers that ran.
    params : dict of str to FilterParams
        Our parameter sets by label (the methods given as callables are not listed).
    unavailable : dict of str to str
        Requested peers that could not run → why.
    """

    trials: tuple[TrialEvaluation, ...]
    methods: tuple[str, ...]
    params: dict[str, FilterParams]
    unavailable: dict[str, str] = field(default_factory=dict)

    def mean(self, method: str) -> metrics.ErrorRmse:
        """Plain mean over the trials of ``method``'s per-trial RMSEs (BROAD's average)."""
        if method not in self.methods:
            raise ValueError(f"unknown method {method!r}; evaluated: {list(self.methods)}")
        return metrics.mean_rmse(t.results[method] for t in self.trials)

    def group_means(self) -> dict[str, dict[str, metrics.ErrorRmse]]:
        """Group → method → mean RMSE over the trials of that group (groups in first-seen order)."""
        groups: dict[str, list[TrialEvaluation]] = {}
        for t in self.trials:
            groups.setdefault(t.group or "(none)", []).append(t)
        return {g: {m: metrics.mean_rmse(t.results[m] for t in ts) for m in self.methods}
                for g, ts in groups.items()}

    def to_dict(self) -> dict[str, Any]:
        """Everything as a JSON-serialisable dict (NaN as None)."""
        def clean(d: dict[str, Any]) -> dict[str, Any]:
            return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}

        return {
            "version": 1,
            "methods": list(self.methods),
            "params": {k: p.to_dict() for k, p in self.params.items()},
            "unavailable_peers": dict(self.unavailable),
            "trials": [{"name": t.name, "group": t.group, "n_samples": t.n_samples,
                        "results": {m: clean(r.to_dict()) for m, r in t.results.items()},
                        "seconds": dict(t.seconds)} for t in self.trials],
            "mean": {m: clean(self.mean(m).to_dict()) for m in self.methods},
            "group_mean": {g: {m: clean(r.to_dict()) for m, r in per.items()}
                           for g, per in self.group_means().items()},
        }


def _param_sets(params: Any, label: str) -> dict[str, FilterParams | Callable[[Recording], Any]]:
    if params is None:
        return {label: FilterParams()}
    if isinstance(params, FilterParams):
        return {label: params}
    if isinstance(params, Mapping):
        out: dict[str, FilterParams | Callable[[Recording], Any]] = {}
        for k, p in params.items():
            if not isinstance(k, str) or not (isinstance(p, FilterParams) or callable(p)):
                raise TypeError("params must map str labels to FilterParams or to callables "
                                "recording -> (N, 4) quaternions")
            out[k] = p
        if not out:
            raise ValueError("params is an empty mapping")
        return out
    raise TypeError(f"params must be a FilterParams or a mapping of them, got {type(params).__name__}")


def _peer_list(peers: Any) -> list[peer_mod.Peer]:
    if peers is False or peers is None:
        return []
    if peers is True:
        return peer_mod.select_peers()
    if isinstance(peers, str):
        return peer_mod.select_peers([peers])
    return peer_mod.select_peers(list(peers))


def _items(trials: Any) -> list[Recording | Path]:
    if isinstance(trials, (Recording, str, Path)):
        trials = [trials]
    items: list[Recording | Path] = []
    paths: list[Any] = []

    def flush() -> None:
        if paths:
            items.extend(find_broad_files(paths))
            paths.clear()

    for t in trials:
        if isinstance(t, Recording):
            flush()
            items.append(t)
        elif isinstance(t, (str, Path)):
            paths.append(t)
        else:
            raise TypeError(f"trials must be paths or Recordings, got {type(t).__name__}")
    flush()
    if not items:
        raise ValueError("no trial to evaluate")
    return items


def _progress(items: Iterable[Any], enabled: bool, total: int | None = None) -> Any:
    if not enabled:
        return items
    try:
        from tqdm import tqdm
    except ImportError:  # the progress extra is optional
        return items
    return tqdm(items, desc="evaluate", unit="trial", file=sys.stderr, disable=None, total=total)


def _evaluate_item(item: Recording | Path, sets: Mapping[str, Any], runnable: list[peer_mod.Peer],
                   offline: bool, keep_errors: bool) -> TrialEvaluation:
    """One trial of :func:`evaluate_trials` (a task of the batch engine)."""
    rec = _check_recording(item if isinstance(item, Recording) else load_broad(item))
    quats: dict[str, np.ndarray] = {}
    seconds: dict[str, float] = {}
    for name, p in sets.items():
        t0 = time.perf_counter()
        quats[name] = estimate(rec, p, offline=offline) if isinstance(p, FilterParams) else p(rec)
        seconds[name] = time.perf_counter() - t0
    for peer in runnable:
        t0 = time.perf_counter()
        quats[peer.name] = peer_mod.run_peer(peer, rec)
        seconds[peer.name] = time.perf_counter() - t0
    errors = {m: metrics.sample_errors(q, rec.ref_quat) for m, q in quats.items()}
    results = {m: metrics.rmse_of(e, rec.ref_quat, rec.movement) for m, e in errors.items()}
    return TrialEvaluation(
        name=rec.name, group=str(rec.meta.get("group", "")), n_samples=len(rec), results=results,
        errors=errors if keep_errors else None, time=rec.time if keep_errors else None,
        movement=rec.movement if keep_errors else None, seconds=seconds)


def evaluate_trials(trials: Any,
                    params: FilterParams | Mapping[str, FilterParams | Callable[[Recording], Any]]
                    | None = None, *,
                    peers: bool | str | Iterable[str] = False, offline: bool = False,
                    keep_errors: bool = False, progress: bool = False,
                    label: str = OURS, jobs: int = 1, client: Any = None,
                    scheduler: str | None = None) -> Evaluation:
    """Score our filter (and optionally the peers) on many trials with BROAD's metrics.

    Parameters
    ----------
    trials : path, Recording, or iterable of them
        BROAD ``.hdf5`` files, folders of them, or preloaded Recordings (with ``ref_quat``).
        Paths are loaded one at a time; pass Recordings to reuse loaded data across calls.
    params : FilterParams or mapping of str to (FilterParams or callable), optional
        One parameter set (labelled ``label``) or several, each a row in the tables.
        ``FilterParams()`` by default. A mapping value may also be any callable
        ``recording -> (N, 4)`` sensor-to-earth quaternions in ``recording.frame`` (an offline
        variant, an ablation, another filter), scored the same way.
    peers : bool, str or iterable of str, default False
        ``True`` runs every peer of :data:`rotorfusion.peers.PEERS`; names select some. Peers
        whose package is missing are skipped and listed in :attr:`Evaluation.unavailable`.
    offline : bool, default False
        Run our filter in its acausal mode.
    keep_errors : bool, default False
        Keep the per-sample errors (for plots).
    progress : bool, default False
        Show a tqdm progress bar over trials on stderr (if tqdm is installed and stderr is a
        terminal).
    label : str, default "rotorfusion"
        Label of our filter when ``params`` is a single set.
    jobs, client, scheduler
        Where the trials run, as in :func:`rotorfusion.batch.map_tasks`: this process by
        default, ``jobs`` local workers, or a Dask cluster (parameter sets must then be
        picklable). The trials keep their order.

    Returns
    -------
    Evaluation

    Raises
    ------
    FileNotFoundError, ValueError, TypeError
        For missing paths, folders without trials, trials without reference, bad arguments.
    ModuleNotFoundError
        If a path must be read and h5py is missing.
    """
    sets = _param_sets(params, label)
    chosen = _peer_list(peers)
    runnable = [p for p in chosen if p.available]
    unavailable = peer_mod.unavailable_peers([p.name for p in chosen])
    methods = (*sets, *(p.name for p in runnable))
    labels = (*sets, *(p.name for p in chosen))  # unique whether or not a peer is installed
    if len(set(labels)) != len(labels):
        raise ValueError(f"method labels must be unique, got {list(labels)}")
    from .batch import map_tasks

    items = _items(trials)
    done: list[TrialEvaluation | None] = [None] * len(items)
    # through the batch engine: in this process (jobs=1), local workers or a Dask cluster
    results = map_tasks(_evaluate_item, items, sets, runnable, offline, keep_errors, jobs=jobs,
                        client=client, scheduler=scheduler)
    for i, res in _progress(results, progress, len(items)):  # type: ignore[misc]
        if isinstance(res, BaseException):
            raise res
        done[i] = res
    out = [t for t in done if t is not None]
    fixed = {k: p for k, p in sets.items() if isinstance(p, FilterParams)}
    return Evaluation(trials=tuple(out), methods=methods, params=fixed, unavailable=unavailable)


def format_table(ev: Evaluation) -> str:
    """A plain-text table: one row per trial and method, then the mean over trials per method.

    Columns: trial, group, method, total / heading / inclination RMSE in degrees.
    """
    if not isinstance(ev, Evaluation):
        raise TypeError(f"ev must be an Evaluation, got {type(ev).__name__}")
    w_trial = max([len("trial"), *(len(t.name) for t in ev.trials), len(f"mean ({len(ev.trials)} trials)")])
    w_group = max([len("group"), *(len(t.group) for t in ev.trials)])
    w_method = max([len("method"), *(len(m) for m in ev.methods)])
    head = (f"{'trial':<{w_trial}}  {'group':<{w_group}}  {'method':<{w_method}}  "
            f"{'total°':>8}  {'heading°':>8}  {'incl.°':>8}")
    lines = [head, "-" * len(head)]

    def row(trial: str, group: str, method: str, r: metrics.ErrorRmse) -> str:
        return (f"{trial:<{w_trial}}  {group:<{w_group}}  {method:<{w_method}}  "
                f"{r.total_deg:8.3f}  {r.heading_deg:8.3f}  {r.inclination_deg:8.3f}")

    for t in ev.trials:
        for i, m in enumerate(ev.methods):
            lines.append(row(t.name if i == 0 else "", t.group if i == 0 else "", m, t.results[m]))
    lines.append("-" * len(head))
    for i, m in enumerate(ev.methods):
        lines.append(row(f"mean ({len(ev.trials)} trials)" if i == 0 else "", "", m, ev.mean(m)))
    for name, why in ev.unavailable.items():
        lines.append(f"note: peer {name} skipped: {why}")
    return "\n".join(lines)


# ---------------------------------------------------------------- command line


def _read_params_file(path: str) -> FilterParams:
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except OSError as exc:
        raise CliError(f"cannot read --params file {path}: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise CliError(f"--params file {path} is not valid JSON: {exc}") from exc
    if isinstance(data, dict) and isinstance(data.get("params"), dict):
        data = data["params"]
    try:
        return FilterParams.from_dict(data)
    except (TypeError, ValueError) as exc:
        raise CliError(f"--params file {path}: {exc}") from exc


def _params_from_args(args: argparse.Namespace) -> tuple[str, FilterParams]:
    if args.params is not None:
        label, params = OURS, _read_params_file(args.params)
    elif args.preset == "paper":
        label, params = f"{OURS} (paper)", FilterParams.paper()
    else:
        label, params = OURS, FilterParams()
    if args.tau is not None:
        try:
            params = params.replace(tau=args.tau)
        except (TypeError, ValueError) as exc:
            raise CliError(f"--tau: {exc}") from exc
    return label, params


def _run(args: argparse.Namespace) -> int:
    label, params = _params_from_args(args)
    peers: bool | list[str] = list(args.peer) if args.peer else bool(args.peers)
    try:
        ev = evaluate_trials(args.paths, {label: params}, peers=peers, offline=args.offline,
                             keep_errors=args.plot is not None, progress=not args.no_progress,
                             jobs=args.jobs, scheduler=args.scheduler)
    except ModuleNotFoundError as exc:
        raise CliError(str(exc)) from exc
    except (FileNotFoundError, ValueError, TypeError) as exc:
        raise CliError(str(exc)) from exc
    print(format_table(ev))
    if args.json is not None:
        try:
            Path(args.json).write_text(json.dumps(ev.to_dict(), indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            raise CliError(f"cannot write --json {args.json}: {exc.strerror or exc}") from exc
    if args.plot is not None:
        for t in ev.trials:
            try:
                plot_trial(t, Path(args.plot) / f"{t.name}.png")
            except ModuleNotFoundError as exc:
                raise CliError(str(exc)) from exc
            except OSError as exc:
                raise CliError(f"cannot write plots to {args.plot}: {exc.strerror or exc}") from exc
    return 0


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``evaluate`` sub-command to an argparse sub-parser collection."""
    p = subparsers.add_parser(
        "evaluate", help="accuracy on recordings with reference orientation (BROAD trials)",
        description="Run the filter on BROAD-layout .hdf5 trials (files or folders) and print the "
                    "total, heading and inclination RMSE (degrees) per trial and their mean.")
    p.add_argument("paths", nargs="+", metavar="PATH", help="a .hdf5 trial or a folder of them")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--params", metavar="FILE",
                       help="JSON file of FilterParams fields (or an object with a 'params' key)")
    which.add_argument("--preset", choices=("paper", "default"), default="default",
                       help="FilterParams.paper() or FilterParams() (default)")
    p.add_argument("--tau", type=_positive_float, metavar="S", help="override the time constant τ, s")
    p.add_argument("--offline", action="store_true", help="use the filter's acausal (offline) mode")
    p.add_argument("--peers", action="store_true",
                   help="also run " + ", ".join(x.name for x in peer_mod.PEERS) + " on the same data")
    p.add_argument("--peer", action="append", metavar="NAME",
                   choices=[x.name for x in peer_mod.PEERS], help="run only this peer (repeatable)")
    p.add_argument("--json", metavar="OUT", help="write all results as JSON to OUT")
    p.add_argument("--plot", metavar="DIR", help="write a PNG of the errors over time per trial to DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("-j", "--jobs", type=int, default=1, metavar="N",
                   help="run the trials in N local worker processes (as rotorfusion batch)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the trials on a Dask cluster")
    p.set_defaults(func=_run)
    return p

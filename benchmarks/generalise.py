"""Accuracy where nobody tuned: conditions × methods, in-sample, leave-one-out, leave-one-group-out.

Run from the repository root::

    .venv/bin/python benchmarks/generalise.py [--quick] [--broad DIR] [--out benchmarks/results]

It writes ``generalise.md`` and ``generalise.json`` into ``--out`` and prints the main table.

*Conditions* (:data:`BROAD_CONDITIONS`, :data:`SIM_CONDITIONS`): the ten BROAD developer trials
as recorded and perturbed by :mod:`rotorfusion.perturb` (gyro bias, a start in mid-motion, 50 Hz,
6-axis, an uncalibrated magnetometer), and seeded simulations with known truth
(:mod:`rotorfusion.simulate`: 10 g translation bursts, a magnet passing by, a 5 °/s bias in
continuous motion, one hour of motion without rest).

*Methods*: ours online ``rf.fuse(params=...)``, ours offline ``rf.fuse(offline=True, ...)``, vqf
online and offline (``rotorfusion.peers``; 6D without a magnetometer). Without the ``vqf``
package the vqf columns are left out, with a note.

*Generalisation*: :data:`GRID` (online) and :data:`OFFLINE_GRID` (offline) list candidate values
of a few ``FilterParams`` fields around the defaults. Every (grid point, case) is evaluated once;
the folds are read from that matrix. A fold picks the grid point with the lowest mean error over
its training trials and all BROAD conditions (each condition's own metric: the inclination for
6-axis, else the total), and that point scores the held-out trial(s) under every condition.
Leave-one-out (LOO): ten folds of one trial; leave-one-group-out (LOGO): four folds of a trial
group (rotation, translation, tapping+vibration, magnets). A BROAD condition's LOO (LOGO) figure
is the mean over trials, each scored with the point of the fold that held it out; a simulated
condition's is the mean over folds of its score with the fold's point. The folds are run a
second time with every BROAD condition weighted alike (each condition's errors divided by their
mean over the grid and the training trials, :func:`folds` with ``balanced=True``), reported in
their own section: the plain mean is dominated by the conditions with the largest errors.
``--quick`` evaluates the defaults only (no folds).

The fields of ``FilterParams`` are referenced only through the grids; a grid field that
``FilterParams`` no longer has is dropped with a note.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import rotorfusion as rf
from rotorfusion import peers, perturb
from rotorfusion import simulate as sim
from rotorfusion.io import Recording
from rotorfusion.io.broad import find_broad_files, load_broad
from rotorfusion.metrics import rmse

ROOT = Path(__file__).resolve().parents[1]
BROAD_DIR = ROOT.parent / "shared" / "data" / "broad"
RESULTS = ROOT / "benchmarks" / "results"

#: Parameters of "ours online" (the grid's centre).
PARAMS_ONLINE = rf.FilterParams()
#: Parameters of "ours offline" (the offline grid's centre).
PARAMS_OFFLINE = rf.FilterParams.offline_default()

#: Online grid: ``FilterParams`` field → candidate values; the centre should be the default.
GRID: dict[str, Sequence[Any]] = {"tau": (1.0, 2.0, 4.0), "tau_heading": (2.0, 4.0, 8.0)}
#: Offline grid, around ``FilterParams.offline_default()``.
OFFLINE_GRID: dict[str, Sequence[Any]] = {"tau": (1.0, 2.0, 4.0), "tau_heading": (4.0, 8.0, 16.0)}

#: Trial groups of the folds of leave-one-group-out.
GROUPS = ("rotation", "translation", "tapping+vibration", "magnets")
#: Fallback when a trial has no groups in its meta: BROAD trial number → group.
GROUP_BY_NUMBER = {"02": "rotation", "05": "rotation", "07": "rotation", "10": "translation",
                   "15": "translation", "24": "tapping+vibration", "27": "tapping+vibration",
                   "30": "magnets", "32": "magnets", "34": "magnets"}

METHODS = ("ours_online", "ours_offline", "vqf_online", "vqf_offline")
METRICS = ("total_deg", "heading_deg", "inclination_deg")

SIM_RATE = 100.0
SIM_SEEDS = (0, 1, 2)


# ----------------------------------------------------------------------------- conditions


@dataclass(frozen=True)
class Condition:
    """A condition: its name, what it is, and how its recordings are made."""

    name: str
    definition: str
    metric: str = "total_deg"
    broad: bool = True
    #: BROAD: perturbation of a trial. Simulations: ``make()`` yields the cases.
    perturb: Callable[[Recording], Recording] | None = None
    make: Callable[[], Iterator[Case]] | None = None


@dataclass(frozen=True)
class Case:
    """One recording under one condition, and the masks it is scored on.

    ``segments`` maps a name to a boolean mask (N,); ``"all"`` (the score) is always there.
    """

    condition: str
    trial: str
    group: str
    rec: Recording
    segments: dict[str, np.ndarray] = field(default_factory=dict)


def _mask(n: int, start: int = 0, stop: int | None = None) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    m[start:stop] = True
    return m


def _sim_bursts(condition: str = "10 g bursts", duration: float = 60.0, burst_s: float = 3.0,
                freq_hz: float = 3.0, tag: str = "bursts") -> Iterator[Case]:
    """Translation bursts of 10 g (3-s rests, rotation ≤ 60 °/s), one case per seed."""
    for seed in SIM_SEEDS:
        sc = sim.translation_bursts(duration, SIM_RATE, peak_g=10.0, burst_s=burst_s, rest_s=3.0,
                                    freq_hz=freq_hz, max_rate_dps=60.0, seed=seed)
        s = sc.simulate(noise=sim.SensorNoise.mpu9250(SIM_RATE), seed=seed)
        yield Case(condition, f"seed {seed}", "sim", s.to_recording(name=f"{tag}_{seed}"))


def _sim_long_bursts() -> Iterator[Case]:
    return _sim_bursts("8-s 10 g bursts", 90.0, burst_s=8.0, freq_hz=1.5, tag="long_bursts")


def _sim_magnet() -> Iterator[Case]:
    for seed in SIM_SEEDS:
        sc = sim.magnet_pass(60.0, SIM_RATE, peak_ut=50.0, pass_s=10.0, max_rate_dps=90.0,
                             seed=seed)
        s = sc.simulate(noise=sim.SensorNoise.mpu9250(SIM_RATE), seed=seed)
        n = len(s.quat)
        start = int(np.flatnonzero(sc.movement)[0]) if sc.movement is not None else 0
        yield Case("magnet pass", f"seed {seed}", "sim",
                   s.to_recording(movement=_mask(n, start), name=f"magnet_{seed}"))


def _sim_bias() -> Iterator[Case]:
    for seed in SIM_SEEDS:
        q = sim.random_motion(300.0, SIM_RATE, max_rate_dps=100.0, seed=100 + seed)
        noise = sim.SensorNoise.mpu9250(SIM_RATE, bias_dps=(3.0, -4.0, 5.0))
        s = sim.imu_from_trajectory(q, SIM_RATE, noise=noise, seed=seed)
        n = len(q)
        yield Case("bias 5 dps no rest", f"seed {seed}", "sim",
                   s.to_recording(movement=_mask(n, int(10 * SIM_RATE)), name=f"bias_{seed}"))


def _sim_hour(hours: float = 1.0) -> Iterator[Case]:
    q = sim.random_motion(hours * 3600.0, SIM_RATE, max_rate_dps=100.0, seed=200)
    s = sim.imu_from_trajectory(q, SIM_RATE, noise=sim.SensorNoise.mpu9250(SIM_RATE), seed=7)
    del q
    n = len(s.quat)
    minute = int(60 * SIM_RATE)
    tenth = max(1, min(10 * minute, n // 6))
    segments = {"early": _mask(n, minute, minute + tenth), "late": _mask(n, n - tenth)}
    yield Case("1 h motion without rest", "seed 200", "sim",
               s.to_recording(movement=_mask(n, minute), name="hour"), segments)


BROAD_CONDITIONS: tuple[Condition, ...] = (
    Condition("plain", "the trial as recorded", perturb=lambda r: r),
    Condition("bias+2dps z", "+2 °/s gyro bias on the sensor z axis (perturb.add_gyro_bias)",
              perturb=lambda r: perturb.add_gyro_bias(r, 2.0, axis="z")),
    Condition("bias+2dps x", "+2 °/s gyro bias on the sensor x axis",
              perturb=lambda r: perturb.add_gyro_bias(r, 2.0, axis="x")),
    Condition("mid-motion start", "the recording starts 10 s after the first movement sample "
              "(perturb.start_after_motion(rec, 10))",
              perturb=lambda r: perturb.start_after_motion(r, 10.0)),
    Condition("50 Hz", "resampled 2000/7 Hz → 50 Hz (perturb.resample(rec, 7, 40): polyphase "
              "anti-aliasing FIR; truth by SLERP, movement by nearest sample)",
              perturb=lambda r: perturb.resample(r, 7, 40)),
    Condition("6-axis", "no magnetometer (perturb.without_mag); metric: inclination RMSE; vqf "
              "is its 6D estimate", metric="inclination_deg", perturb=perturb.without_mag),
    Condition("uncalibrated mag", "mag → 1.5·mag + (15, −10, 8) µT (perturb.uncalibrate_mag)",
              perturb=lambda r: perturb.uncalibrate_mag(r, 1.5, (15.0, -10.0, 8.0))),
)

SIM_CONDITIONS: tuple[Condition, ...] = (
    Condition("10 g bursts", f"simulate.translation_bursts(60 s, {SIM_RATE:g} Hz, peak 10 g, bursts "
              "of 3 s at 3 Hz along random directions, 3-s rests, rotation ≤ 60 °/s during "
              f"bursts), MPU-9250 noise and bias (0.5, −0.3, 0.4) °/s; seeds {SIM_SEEDS}; all "
              "samples scored", broad=False, make=_sim_bursts),
    Condition("8-s 10 g bursts", f"simulate.translation_bursts(90 s, {SIM_RATE:g} Hz, peak 10 g, "
              "bursts of 8 s at 1.5 Hz along random directions, 3-s rests, rotation ≤ 60 °/s "
              f"during bursts), MPU-9250 noise and bias (0.5, −0.3, 0.4) °/s; seeds {SIM_SEEDS}; "
              "all samples scored (longer, slower swings than the 3-s bursts: more of the linear "
              "acceleration passes the low-pass)", broad=False, make=_sim_long_bursts),
    Condition("magnet pass", f"simulate.magnet_pass(60 s, {SIM_RATE:g} Hz, a dipole passing in "
              "10 s, peak 50 µT at 30 s, ~earth field), random rotation ≤ 90 °/s throughout, "
              f"MPU-9250 noise; seeds {SIM_SEEDS}; scored from the start of the pass (25 s) to "
              "the end", broad=False, make=_sim_magnet),
    Condition("bias 5 dps no rest", f"simulate.random_motion(300 s, {SIM_RATE:g} Hz, ≤ 100 °/s, "
              "never at rest), MPU-9250 noise with gyro bias (3, −4, 5) °/s; seeds "
              f"{tuple(100 + s for s in SIM_SEEDS)}; scored after the first 10 s",
              broad=False, make=_sim_bias),
    Condition("1 h motion without rest", f"simulate.random_motion(1 h, {SIM_RATE:g} Hz, ≤ 100 °/s, "
              "never at rest), MPU-9250 noise and bias (0.5, −0.3, 0.4) °/s; scored after the "
              "first minute; early = minutes 1–11, late = the last 10 minutes",
              broad=False, make=_sim_hour),
)


def trial_group(rec: Recording) -> str:
    """The LOGO group of a BROAD trial: from its ``meta["groups"]``, else its number."""
    groups = set(rec.meta.get("groups", ()))
    main = str(rec.meta.get("group", ""))
    if "rotation" in groups:
        return "rotation"
    if "translation" in groups:
        return "translation"
    if main in ("tapping", "vibration"):
        return "tapping+vibration"
    if "magnet" in main:
        return "magnets"
    return GROUP_BY_NUMBER.get(rec.name[:2], "other")


def broad_cases(trials: Sequence[Recording],
                conditions: Sequence[Condition] = BROAD_CONDITIONS) -> Iterator[Case]:
    """Every (trial, condition) case, built one at a time (a perturbed copy lives only while scored)."""
    for rec in trials:
        for cond in conditions:
            assert cond.perturb is not None
            yield Case(cond.name, rec.name, trial_group(rec), cond.perturb(rec))


def sim_cases(conditions: Sequence[Condition] = SIM_CONDITIONS) -> Iterator[Case]:
    """Every simulated case."""
    for cond in conditions:
        assert cond.make is not None
        yield from cond.make()


# ------------------------------------------------------------------------------ the grid


def grid_points(grid: dict[str, Sequence[Any]], base: rf.FilterParams,
                notes: list[str] | None = None) -> tuple[list[dict[str, Any]], int]:
    """The grid's points (dicts of fields) and the index of the one nearest ``base``.

    Fields that ``FilterParams`` lacks are dropped (and noted). The returned index is the point
    equal to ``base`` on every grid field when there is one (the centre), else the first
    point whose fields are closest in log scale.
    """
    names = {f.name for f in dataclasses.fields(rf.FilterParams)}
    keep = {}
    for k, v in grid.items():
        if k in names:
            keep[k] = tuple(v)
        elif notes is not None:
            notes.append(f"grid field {k!r} is not a FilterParams field: dropped")
    keys = list(keep)
    points = [dict(zip(keys, vals, strict=True)) for vals in itertools.product(*keep.values())]

    def distance(p: dict[str, Any]) -> float:
        d = 0.0
        for k, v in p.items():
            b = getattr(base, k)
            if v == b:
                continue
            try:
                d += abs(math.log(float(v) / float(b)))
            except (TypeError, ValueError, ZeroDivisionError):
                d += 1e9
        return d

    centre = min(range(len(points)), key=lambda i: distance(points[i]))
    if notes is not None and distance(points[centre]) > 0:
        notes.append(f"the grid {keep} does not contain the default {base.to_dict()}: the "
                     f"in-sample row uses the nearest point {points[centre]}")
    return points, centre


# ------------------------------------------------------------------------------ the matrix


def _scores(q_est: np.ndarray, case: Case) -> dict[str, list[float]]:
    rec = case.rec
    out = {}
    masks = {"all": rec.movement, **case.segments}
    for seg, mask in masks.items():
        r = rmse(q_est, rec.ref_quat, mask)
        out[seg] = [r.total_deg, r.heading_deg, r.inclination_deg]
    return out


def vqf_available() -> bool:
    """Whether the ``vqf`` package can run (the peers' own check)."""
    return all(p.available for p in peers.select_peers(["vqf", "offlineVQF"]))


@dataclass
class Matrix:
    """Errors of every method, grid point and case.

    ``results[method][case][point][segment] = [total, heading, inclination]`` degrees; the
    peers have one point. ``cases`` hold (condition, trial, group) only.
    """

    points: dict[str, list[dict[str, Any]]]
    centre: dict[str, int]
    cases: list[tuple[str, str, str]] = field(default_factory=list)
    results: dict[str, list[list[dict[str, list[float]]]]] = field(default_factory=dict)
    seconds: float = 0.0

    def value(self, method: str, case: int, point: int | None = None, segment: str = "all",
              metric: str = "total_deg") -> float:
        """One error, degrees; ``point`` None is the method's default (centre)."""
        if method not in self.results:
            return math.nan
        per_point = self.results[method][case]
        p = 0 if len(per_point) == 1 else (self.centre[method] if point is None else point)
        return per_point[p][segment][METRICS.index(metric)]

    def indices(self, condition: str) -> list[int]:
        return [i for i, c in enumerate(self.cases) if c[0] == condition]


def run_matrix(cases: Iterable[Case], points: dict[str, list[dict[str, Any]]],
               centre: dict[str, int], *, with_vqf: bool = True, threads: int = 2,
               progress: bool = False) -> Matrix:
    """Score every case with ours online/offline at every point and with vqf (if available).

    Parameters
    ----------
    cases : iterable of Case
        Consumed one at a time.
    points : dict
        ``{"ours_online": [...], "ours_offline": [...]}``: grid points (``FilterParams`` fields)
        applied to :data:`PARAMS_ONLINE` / :data:`PARAMS_OFFLINE`.
    centre : dict
        Index of each mode's default point.
    with_vqf : bool
        Run the vqf peers.
    threads : int
        Worker threads (the kernel and vqf drop the GIL or are short).
    """
    mx = Matrix(points=points, centre=centre)
    methods = ["ours_online", "ours_offline"] + (["vqf_online", "vqf_offline"] if with_vqf else [])
    for m in methods:
        mx.results[m] = []
    t0 = time.perf_counter()

    def ours(case: Case, offline: bool, point: dict[str, Any]) -> dict[str, list[float]]:
        base = PARAMS_OFFLINE if offline else PARAMS_ONLINE
        rec = case.rec
        res = rf.fuse(rec.gyr, rec.acc, rec.mag, params=base.replace(**point), offline=offline,
                      **rec.fuse_kwargs())
        return _scores(res.quat, case)

    def peer(case: Case, fn: Callable[..., np.ndarray]) -> dict[str, list[float]]:
        rec = case.rec
        if rec.rate is None:
            raise ValueError("the vqf peers need a fixed rate")
        return _scores(fn(rec.gyr, rec.acc, rec.mag, rate=rec.rate), case)

    with ThreadPoolExecutor(max_workers=threads) as pool:
        for k, case in enumerate(cases):
            jobs: dict[str, list[Any]] = {
                "ours_online": [pool.submit(ours, case, False, p) for p in points["ours_online"]],
                "ours_offline": [pool.submit(ours, case, True, p) for p in points["ours_offline"]],
            }
            if with_vqf:
                jobs["vqf_online"] = [pool.submit(peer, case, peers.vqf_online)]
                jobs["vqf_offline"] = [pool.submit(peer, case, peers.vqf_offline)]
            for m in methods:
                mx.results[m].append([j.result() for j in jobs[m]])
            mx.cases.append((case.condition, case.trial, case.group))
            if progress and sys.stderr.isatty():
                print(f"\r  case {k + 1}: {case.condition} / {case.trial}" + " " * 20, end="",
                      file=sys.stderr, flush=True)
    if progress and sys.stderr.isatty():
        print(file=sys.stderr)
    mx.seconds = time.perf_counter() - t0
    return mx


# ------------------------------------------------------------------------------- the folds


def _broad_table(mx: Matrix, method: str, conditions: Sequence[Condition]
                 ) -> tuple[np.ndarray, list[str], list[str]]:
    """(points, conditions, trials) of each condition's own metric for the BROAD cases."""
    trials = sorted({c[1] for c in mx.cases if c[0] == conditions[0].name})
    n_p = len(mx.results[method][0])
    table = np.full((n_p, len(conditions), len(trials)), np.nan)
    for i, (cond, trial, _group) in enumerate(mx.cases):
        for j, c in enumerate(conditions):
            if c.name == cond and trial in trials:
                for p in range(n_p):
                    table[p, j, trials.index(trial)] = mx.value(method, i, p, metric=c.metric)
    return table, [c.name for c in conditions], trials


def folds(mx: Matrix, method: str, conditions: Sequence[Condition] = BROAD_CONDITIONS, *,
          balanced: bool = False) -> dict[str, list[dict[str, Any]]]:
    """LOO and LOGO folds of one of our modes: held-out trials and the point each fold picked.

    The criterion of a point on a set of trials is the mean over them and over all BROAD
    conditions of each condition's metric (a NaN, a failed run, counts as infinitely bad).
    ``balanced``: each condition's errors are first divided by their mean over every point and
    the training trials (the finite ones), so that every condition weighs alike whatever its
    scale of error (the uncalibrated magnetometer's 15–25° otherwise outweigh the rest).
    """
    conds = [c for c in conditions if c.broad and c.name in {k[0] for k in mx.cases}]
    if not conds:
        return {"loo": [], "logo": []}
    table, _, trials = _broad_table(mx, method, conds)
    crit = np.where(np.isfinite(table), table, np.inf)
    group = {t: g for (_c, t, g) in mx.cases if t in trials}

    def pick(train: np.ndarray) -> int:
        c = crit[:, :, train]
        if balanced:
            finite = np.where(np.isfinite(c), c, np.nan)
            scale = np.nanmean(finite, axis=(0, 2), keepdims=True)
            c = c / np.where(scale > 0, scale, 1.0)
        return int(np.argmin(c.mean(axis=(1, 2))))

    out: dict[str, list[dict[str, Any]]] = {"loo": [], "logo": []}
    for i, t in enumerate(trials):
        train = np.array([j != i for j in range(len(trials))])
        out["loo"].append({"held_out": [t], "point": pick(train)})
    for g in GROUPS:
        held = np.array([group[t] == g for t in trials])
        if held.any() and (~held).any():
            out["logo"].append({"held_out": [t for t, h in zip(trials, held, strict=True) if h],
                                "group": g, "point": pick(~held)})
    return out


def fold_score(mx: Matrix, method: str, fold_list: list[dict[str, Any]], cond: Condition,
               metric: str | None = None, segment: str = "all") -> float:
    """A condition's mean error when each fold's point scores it (see the module docstring)."""
    metric = metric or cond.metric
    idx = mx.indices(cond.name)
    if not fold_list or not idx:
        return math.nan
    if cond.broad:
        vals = []
        for f in fold_list:
            for i in idx:
                if mx.cases[i][1] in f["held_out"]:
                    vals.append(mx.value(method, i, f["point"], segment, metric))
        return float(np.mean(vals)) if vals else math.nan
    return float(np.mean([np.mean([mx.value(method, i, f["point"], segment, metric) for i in idx])
                          for f in fold_list]))


# ------------------------------------------------------------------------------ the summary


def summarise(mx: Matrix, conditions: Sequence[Condition], *, with_folds: bool = True
              ) -> dict[str, Any]:
    """Per condition: mean errors of each method (defaults), wins against vqf, LOO and LOGO."""
    modes = ("ours_online", "ours_offline")
    fl = {m: folds(mx, m, conditions) for m in modes} if with_folds else {}
    fb = {m: folds(mx, m, conditions, balanced=True) for m in modes} if with_folds else {}
    rows = []
    for cond in conditions:
        idx = mx.indices(cond.name)
        if not idx:
            continue
        row: dict[str, Any] = {"condition": cond.name, "metric": cond.metric, "n": len(idx),
                               "broad": cond.broad, "mean": {}, "won": {}, "loo": {}, "logo": {},
                               "loo_balanced": {}, "logo_balanced": {}, "per_case": {}}
        for m in mx.results:
            row["mean"][m] = {k: float(np.mean([mx.value(m, i, metric=k) for i in idx]))
                              for k in METRICS}
            row["per_case"][m] = {mx.cases[i][1]: mx.value(m, i, metric=cond.metric) for i in idx}
        for mode in ("online", "offline"):
            ours, vqf = f"ours_{mode}", f"vqf_{mode}"
            if vqf in mx.results:
                row["won"][mode] = int(sum(mx.value(ours, i, metric=cond.metric)
                                           < mx.value(vqf, i, metric=cond.metric) for i in idx))
            if with_folds:
                row["loo"][mode] = fold_score(mx, ours, fl[ours]["loo"], cond)
                row["logo"][mode] = fold_score(mx, ours, fl[ours]["logo"], cond)
                row["loo_balanced"][mode] = fold_score(mx, ours, fb[ours]["loo"], cond)
                row["logo_balanced"][mode] = fold_score(mx, ours, fb[ours]["logo"], cond)
        segs = [s for s in mx.results["ours_online"][idx[0]][0] if s != "all"]
        if segs:
            row["segments"] = {m: {s: float(np.mean([mx.value(m, i, segment=s) for i in idx]))
                                   for s in segs} for m in mx.results}
        rows.append(row)
    def info(f: dict[str, dict[str, list[dict[str, Any]]]]) -> dict[str, Any]:
        return {m: {k: [{**x, "point": mx.points[m][x["point"]]} for x in v]
                    for k, v in f[m].items()} for m in f}

    return {"rows": rows, "folds": info(fl), "folds_balanced": info(fb)}


def _f(x: Any, digits: int = 2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def main_table(summary: dict[str, Any], with_vqf: bool, with_folds: bool) -> list[str]:
    """The main table as markdown lines: each condition's own metric, mean over its cases."""
    head = ["condition", "metric", "n"]
    for mode in ("online", "offline"):
        head += [f"ours {mode}"] + ([f"vqf {mode}", "won"] if with_vqf else [])
        head += [f"LOO {mode}", f"LOGO {mode}"] if with_folds else []
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in summary["rows"]:
        k = r["metric"]
        cells = [r["condition"], k.replace("_deg", ""), str(r["n"])]
        for mode in ("online", "offline"):
            cells.append(_f(r["mean"][f"ours_{mode}"][k]))
            if with_vqf:
                cells += [_f(r["mean"][f"vqf_{mode}"][k]), f"{r['won'][mode]}/{r['n']}"]
            if with_folds:
                cells += [_f(r["loo"][mode]), _f(r["logo"][mode])]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def detail_table(summary: dict[str, Any], methods: Sequence[str]) -> list[str]:
    """Total / heading / inclination of each method with its defaults."""
    head = ["condition"] + [m.replace("_", " ") + " T / H / I" for m in methods]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in summary["rows"]:
        cells = [r["condition"]] + [" / ".join(_f(r["mean"][m][k]) for k in METRICS) for m in methods]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def per_trial_table(summary: dict[str, Any], method: str, peer: str | None) -> list[str]:
    """Each BROAD trial under each BROAD condition: ours (vqf), the condition's metric."""
    rows = [r for r in summary["rows"] if r["broad"]]
    if not rows:
        return []
    trials = list(rows[0]["per_case"][method])
    head = ["trial"] + [r["condition"] for r in rows]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for t in trials:
        cells = [t]
        for r in rows:
            ours = r["per_case"][method].get(t, math.nan)
            cell = _f(ours)
            if peer is not None:
                cell += f" ({_f(r['per_case'][peer].get(t, math.nan))})"
            cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def uncalibrated_refs(summary: dict[str, Any]) -> dict[str, float] | None:
    """Ours on the uncalibrated mag against vqf on the calibrated (plain) data, total RMSE."""
    by = {r["condition"]: r for r in summary["rows"]}
    if "uncalibrated mag" not in by or "plain" not in by or "vqf_online" not in by["plain"]["mean"]:
        return None
    out = {}
    for mode in ("online", "offline"):
        ours = by["uncalibrated mag"]["mean"][f"ours_{mode}"]["total_deg"]
        ref = by["plain"]["mean"][f"vqf_{mode}"]["total_deg"]
        out[f"ours_{mode}_uncal"] = ours
        out[f"vqf_{mode}_cal"] = ref
        out[f"vqf_{mode}_uncal"] = by["uncalibrated mag"]["mean"][f"vqf_{mode}"]["total_deg"]
        out[f"ratio_{mode}"] = ours / ref
    return out


# ------------------------------------------------------------------------------ the report


def render_markdown(summary: dict[str, Any], mx: Matrix, info: dict[str, Any], *, command: str,
                    conditions: Sequence[Condition], with_vqf: bool, with_folds: bool,
                    notes: Sequence[str], data_dir: str) -> str:
    methods = [m for m in METHODS if m in mx.results]
    out = ["# Generalisation: conditions users meet, and parameters not tuned on the trial", "",
           f"Generated by `{command}` on {info.get('date_utc')} UTC (commit "
           f"`{(info.get('git_commit') or 'unknown')[:12]}`), in {mx.seconds:.0f} s of scoring.", "",
           f"Machine: {info.get('cpu')} ({info.get('cpu_count')} CPUs), {info.get('platform')}, "
           f"Python {info.get('python')}.", "",
           "Packages: " + ", ".join(f"{k} {v}" for k, v in info.get("packages", {}).items() if v)
           + ".", "",
           f"Data: the BROAD trials of `{data_dir}` (Laidig et al., Data 2021, 6(7):72) and "
           "seeded simulations. Metric: BROAD's RMSE in degrees over the scored samples "
           "(`movement`, NaN reference skipped), plain mean over the cases of a condition. "
           "Methods: ours online `rf.fuse(params=PARAMS_ONLINE)` (`FilterParams()`), ours offline "
           "`rf.fuse(offline=True, params=PARAMS_OFFLINE)` (`FilterParams.offline_default()`), "
           "vqf online (`VQF.updateBatch`) and offline (`offlineVQF`) with their defaults; "
           "without a magnetometer vqf is its 6D estimate.", ""]
    if not with_vqf:
        out += ["**vqf is not installed: its columns are left out** "
                "(`pip install -e .[bench]`).", ""]
    for n in notes:
        out += [f"Note: {n}", ""]
    out += ["## Conditions", ""]
    out += [f"- **{c.name}**: {c.definition}." for c in conditions]
    out += ["", "## Main table", "",
            "Each condition's metric (total RMSE; inclination RMSE for 6-axis), degrees, mean over "
            "its cases (10 BROAD trials, or the simulation seeds). *ours* = defaults (in-sample: "
            "the defaults were tuned on these trials); *won* = cases where ours < vqf of the same "
            "mode. "]
    if with_folds:
        out[-1] += ("*LOO* / *LOGO* = our filter with the grid point chosen without the held-out "
                    "trial / group (see below).")
    out += ["", *main_table(summary, with_vqf, with_folds)]
    out += ["", "## Total / heading / inclination", "", "Mean RMSE, degrees, defaults.", ""]
    out += detail_table(summary, methods)
    refs = uncalibrated_refs(summary)
    if refs is not None:
        out += ["", "## Uncalibrated magnetometer against vqf on calibrated data", "",
                "The target: our error with mag → 1.5·mag + (15, −10, 8) µT against vqf's on the "
                "same trials calibrated (the plain condition); mean total RMSE, degrees.", "",
                "| mode | ours (uncalibrated) | vqf (calibrated) | vqf (uncalibrated) | ours(uncal) / "
                "vqf(cal) |", "|---|---|---|---|---|"]
        for mode in ("online", "offline"):
            out.append(f"| {mode} | {_f(refs[f'ours_{mode}_uncal'])} | {_f(refs[f'vqf_{mode}_cal'])} "
                       f"| {_f(refs[f'vqf_{mode}_uncal'])} | {_f(refs[f'ratio_{mode}'], 3)} |")
    seg_rows = [r for r in summary["rows"] if "segments" in r]
    if seg_rows:
        out += ["", "## Early against late error (no walk-away)", "",
                "Total RMSE, degrees, of the early and late windows defined above.", "",
                "| condition | " + " | ".join(f"{m.replace('_', ' ')} early / late" for m in methods)
                + " |", "|---|" + "---|" * len(methods)]
        for r in seg_rows:
            out.append(f"| {r['condition']} | " + " | ".join(
                f"{_f(r['segments'][m]['early'])} / {_f(r['segments'][m]['late'])}" for m in methods)
                + " |")
    for mode in ("online", "offline"):
        lines = per_trial_table(summary, f"ours_{mode}", f"vqf_{mode}" if with_vqf else None)
        if lines:
            note = f" (vqf {mode} in brackets)" if with_vqf else ""
            out += ["", f"## Per trial, {mode}", "",
                    f"Ours with defaults{note}, each condition's metric, degrees.", "", *lines]
    if with_folds:
        out += ["", "## Folds", "",
                f"Online grid `{json.dumps(GRID)}` around `FilterParams()`; offline grid "
                f"`{json.dumps(OFFLINE_GRID)}` around `FilterParams.offline_default()`. Each fold "
                "picks the point with the lowest mean error over its training trials and all "
                "BROAD conditions (each condition's metric); every (point, case) was evaluated "
                "once and the folds read from that matrix.", "",
                "| mode | fold | held out | point |", "|---|---|---|---|"]
        for m, fk in summary["folds"].items():
            for kind, fl in fk.items():
                for f in fl:
                    label = f.get("group", f["held_out"][0][:2])
                    held = ", ".join(t[:2] for t in f["held_out"])
                    out.append(f"| {m.replace('ours_', '')} | {kind.upper()} {label} | {held} | "
                               f"`{json.dumps(f['point'])}` |")
        out += ["", *balanced_section(summary)]
    return "\n".join(out) + "\n"


def balanced_section(summary: dict[str, Any]) -> list[str]:
    """The folds again, with every BROAD condition weighted alike (``folds(balanced=True)``)."""
    fb = summary.get("folds_balanced") or {}
    if not fb:
        return []
    out = ["## Folds with every condition weighted alike", "",
           "The same folds, choosing by the mean over the BROAD conditions of each condition's "
           "errors divided by their mean over every grid point and the fold's training trials: "
           "each condition weighs alike, where the criterion above is dominated by the "
           "uncalibrated magnetometer's errors of 15–25°. Held-out means, degrees, of every "
           "condition (the simulations scored with each fold's point, as above; the in-sample "
           "defaults and the criterion above in brackets).", "",
           "| condition | online LOO | online LOGO | offline LOO | offline LOGO |",
           "|---|---|---|---|---|"]
    for r in summary["rows"]:
        if not r.get("loo_balanced"):
            continue
        cells = []
        for mode in ("online", "offline"):
            ins = r["mean"][f"ours_{mode}"][r["metric"]]
            for kind in ("loo", "logo"):
                cells.append(f"{_f(r[f'{kind}_balanced'][mode])} ({_f(ins)} / "
                             f"{_f(r[kind][mode])})")
        out.append(f"| {r['condition']} | " + " | ".join(cells) + " |")
    out += ["", "Points chosen:", ""]
    for m, fk in fb.items():
        chosen: dict[str, int] = {}
        for fl in fk.values():
            for f in fl:
                key = json.dumps(f["point"])
                chosen[key] = chosen.get(key, 0) + 1
        ranked = sorted(chosen.items(), key=lambda kv: -kv[1])
        others = [f"{kind.upper()} {f.get('group', f['held_out'][0][:2])}"
                  for kind, fl in fk.items() for f in fl if json.dumps(f["point"]) != ranked[0][0]]
        out.append(f"- {m.replace('ours_', '')}: " + "; ".join(f"`{k}` {v}×" for k, v in ranked)
                   + (f" (chosen by: {', '.join(others)})" if others else ""))
    return out


def machine_info() -> dict[str, Any]:
    """Date, machine and versions, as ``benchmarks/broad.py`` records them."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from broad import machine_info as info  # benchmarks/broad.py, beside this script

    return info()


def load_trials(folder: Path) -> list[Recording]:
    """Every BROAD trial in ``folder``, sorted by name."""
    return [load_broad(p) for p in find_broad_files([folder])]


def run(trials: Sequence[Recording], *, quick: bool = False, with_vqf: bool | None = None,
        broad_conditions: Sequence[Condition] = BROAD_CONDITIONS,
        sim_conditions: Sequence[Condition] = SIM_CONDITIONS, threads: int = 2,
        progress: bool = False, extra_cases: Iterable[Case] = ()) -> tuple[Matrix, dict[str, Any],
                                                                          list[str]]:
    """The whole evaluation: the matrix, its summary and the notes (dropped grid fields...)."""
    notes: list[str] = []
    if with_vqf is None:
        with_vqf = vqf_available()
    if quick:
        points = {"ours_online": [{}], "ours_offline": [{}]}
        centre = {"ours_online": 0, "ours_offline": 0}
    else:
        on, c_on = grid_points(GRID, PARAMS_ONLINE, notes)
        off, c_off = grid_points(OFFLINE_GRID, PARAMS_OFFLINE, notes)
        points = {"ours_online": on, "ours_offline": off}
        centre = {"ours_online": c_on, "ours_offline": c_off}
    cases = itertools.chain(broad_cases(trials, broad_conditions), sim_cases(sim_conditions),
                            extra_cases)
    mx = run_matrix(cases, points, centre, with_vqf=with_vqf, threads=threads, progress=progress)
    conds = [*broad_conditions, *sim_conditions]
    extra = sorted({c[0] for c in mx.cases} - {c.name for c in conds})
    conds += [Condition(name, "extra cases", broad=False) for name in extra]
    summary = summarise(mx, conds, with_folds=not quick and bool(trials))
    return mx, summary, notes


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--quick", action="store_true", help="defaults only, no grid and no folds")
    ap.add_argument("--broad", type=Path, default=BROAD_DIR, help="folder of BROAD trials")
    ap.add_argument("--out", type=Path, default=RESULTS, help="folder of generalise.md/.json")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    trials = load_trials(args.broad)
    with_vqf = vqf_available()
    mx, summary, notes = run(trials, quick=args.quick, with_vqf=with_vqf, threads=args.threads,
                             progress=True)
    command = "python benchmarks/generalise.py" + (" --quick" if args.quick else "")
    if args.broad != BROAD_DIR:
        command += f" --broad {args.broad}"
    info = machine_info()
    conds = [*BROAD_CONDITIONS, *SIM_CONDITIONS]
    md = render_markdown(summary, mx, info, command=command, conditions=conds, with_vqf=with_vqf,
                         with_folds=not args.quick, notes=notes, data_dir=str(args.broad))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "generalise.md").write_text(md, encoding="utf-8")
    payload = {"command": command, "machine": info, "seconds": time.perf_counter() - t0,
               "conditions": {c.name: c.definition for c in conds},
               "grid": {"online": GRID, "offline": OFFLINE_GRID} if not args.quick else None,
               "params": {"online": PARAMS_ONLINE.to_dict(), "offline": PARAMS_OFFLINE.to_dict()},
               "points": mx.points, "centre": mx.centre, "cases": mx.cases, "notes": notes,
               "summary": summary, "results": mx.results}
    (args.out / "generalise.json").write_text(json.dumps(payload, indent=1, default=str),
                                              encoding="utf-8")
    print("\n".join(main_table(summary, with_vqf, not args.quick)))
    refs = uncalibrated_refs(summary)
    if refs is not None:
        print(f"uncalibrated mag: ours/vqf(cal) online {refs['ratio_online']:.3f}, "
              f"offline {refs['ratio_offline']:.3f}")
    print(f"wrote {args.out / 'generalise.md'} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Tuning of the filter on the BROAD trials: grid search, leave-one-out and ablation.

One parameter set for all trials (the BROAD paper's rule). The grid covers only a few
physically meaningful parameters (time constants in seconds and one relative tolerance);
all other values stay at their documented defaults. Every (parameter set, trial) pair is
evaluated once; the in-sample choice and the leave-one-out choices (tune on nine trials,
test on the tenth) are both read from that one matrix.

Used by ``benchmarks/broad.py``; runnable on its own:
``python benchmarks/tuning.py [BROAD_DIR]``.
"""

from __future__ import annotations

import itertools
import json
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import rotorfusion as rf
from rotorfusion.io import Recording
from rotorfusion.io.broad import find_broad_files, load_broad
from rotorfusion.metrics import ErrorRmse, mean_rmse, rmse

ROOT = Path(__file__).resolve().parents[1]
BROAD_DIR = ROOT.parent / "shared" / "data" / "broad"

#: The tuned grid. ``mag_tol`` sets both heading gates (relative |mag| and dip sine) at once.
GRID: dict[str, Sequence[float]] = {
    "tau": (1.0, 2.0, 4.0),
    "tau_heading": (2.0, 4.0, 8.0),
    "acc_lp_tau": (0.75, 1.5, 3.0, 6.0),
    "mag_tol": (0.05, 0.1, 0.2, 0.4),
}

#: The offline smoother's grid: the same parameters, longer time constants.
OFFLINE_GRID: dict[str, Sequence[float]] = {
    "tau": (2.0, 4.0, 8.0),
    "tau_heading": (4.0, 8.0, 16.0),
    "acc_lp_tau": (1.5, 3.0),
    "mag_tol": (0.1, 0.2),
}

#: Fixed parts of the tuned configuration (the rest are FilterParams defaults).
BASE: dict[str, Any] = {"rest_bias": True}

#: Candidates for the time constant of the bias estimation in motion, s: too weak on BROAD to
#: rank them there alone, so they are also scored on 5.6 hours of simulated continuous rotation
#: without rest, early and late in the run (see :func:`motion_bias_check`).
BIAS_TAU_MOTION = (float("inf"), 100.0, 50.0, 30.0, 15.0)


def params_from(point: dict[str, float], **extra: Any) -> rf.FilterParams:
    """FilterParams for one grid point."""
    fields = dict(BASE)
    for name, value in point.items():
        if name == "mag_tol":
            fields["mag_norm_tol"] = value
            fields["dip_tol"] = value
        else:
            fields[name] = value
    fields.update(extra)
    return rf.FilterParams(**fields)


def load_trials(folder: Path = BROAD_DIR) -> list[Recording]:
    """All BROAD trials in ``folder``, sorted by name."""
    return [load_broad(p) for p in find_broad_files([folder])]


def evaluate(params: rf.FilterParams, trials: Sequence[Recording], *, offline: bool = False,
             threads: int = 2) -> list[ErrorRmse]:
    """Per-trial BROAD errors of ``fuse(params)``; trials run in threads (the kernel drops the GIL)."""

    def one(rec: Recording) -> ErrorRmse:
        res = rf.fuse(rec.gyr, rec.acc, rec.mag, params=params, offline=offline,
                      **rec.fuse_kwargs())
        return rmse(res.quat, rec.ref_quat, rec.movement)

    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(one, trials))


@dataclass(frozen=True)
class GridResult:
    """Total RMSE (degrees) of every grid point on every trial."""

    points: list[dict[str, float]]
    trial_names: list[str]
    total: np.ndarray  # (n_points, n_trials)
    seconds: float

    def best(self, use: np.ndarray | None = None) -> int:
        """Index of the point with the lowest mean total RMSE over the trials ``use``."""
        cols = self.total if use is None else self.total[:, use]
        return int(np.argmin(cols.mean(axis=1)))

    def leave_one_out(self) -> list[dict[str, Any]]:
        """For each trial: the point tuned on the others and its error on the trial."""
        out = []
        n = len(self.trial_names)
        for i in range(n):
            use = np.arange(n) != i
            b = self.best(use)
            out.append({"trial": self.trial_names[i], "point": self.points[b],
                        "total_deg": float(self.total[b, i]),
                        "in_sample_total_deg": float(self.total[self.best(), i])})
        return out


def grid_search(trials: Sequence[Recording], grid: dict[str, Sequence[float]] = GRID, *,
                offline: bool = False, progress: bool = True) -> GridResult:
    """Evaluate every combination of ``grid`` on every trial."""
    names = list(grid)
    points = [dict(zip(names, values, strict=True))
              for values in itertools.product(*(grid[k] for k in names))]
    t0 = time.perf_counter()
    total = np.empty((len(points), len(trials)))
    for j, point in enumerate(points):
        total[j] = [r.total_deg for r in evaluate(params_from(point), trials, offline=offline)]
        if progress and sys.stderr.isatty():
            print(f"\r  grid {j + 1}/{len(points)}", end="", file=sys.stderr, flush=True)
    if progress and sys.stderr.isatty():
        print(file=sys.stderr)
    return GridResult(points=points, trial_names=[t.name for t in trials], total=total,
                      seconds=time.perf_counter() - t0)


#: Ablation: each extension switched off on its own, from the tuned configuration.
ABLATIONS: dict[str, dict[str, Any]] = {
    "no rest bias estimation": {"rest_bias": False},
    "no earth-frame acc low-pass": {"acc_lp_tau": 0.0},
    "no magnetic gating": {"mag_norm_tol": 0.0, "dip_tol": 0.0},
    "single blend (no split, no gates, no low-pass)": {
        "tau_heading": None, "acc_lp_tau": 0.0, "mag_norm_tol": 0.0, "dip_tol": 0.0},
    "+ motion bias estimation (bias_tau_motion=100 s)": {"bias_tau_motion": 100.0},
    "+ acc gate (acc_tol=2 m/s²)": {"acc_tol": 2.0},
}


def ablation(trials: Sequence[Recording], tuned: rf.FilterParams) -> dict[str, ErrorRmse]:
    """Mean errors of the tuned filter with each extension switched off (or one added)."""
    rows = {"tuned": mean_rmse(evaluate(tuned, trials))}
    for name, change in ABLATIONS.items():
        rows[name] = mean_rmse(evaluate(tuned.replace(**change), trials))
    return rows


def motion_bias_check(trials: Sequence[Recording], tuned: rf.FilterParams,
                      samples: int = 2_000_000) -> list[dict[str, float]]:
    """Each :data:`BIAS_TAU_MOTION` on BROAD and on simulated continuous rotation (90 °/s)."""
    from robustness import rotating_truth, run_case

    rows = []
    for tau_b in BIAS_TAU_MOTION:
        p = tuned.replace(bias_tau_motion=tau_b)
        sim_row = run_case("rotating", rotating_truth(samples), p)
        rows.append({"bias_tau_motion": tau_b,
                     "broad_total_deg": mean_rmse(evaluate(p, trials)).total_deg,
                     "rotation_rms_second_tenth_deg": sim_row["error_rms_second_tenth_deg"],
                     "rotation_rms_last_tenth_deg": sim_row["error_rms_last_tenth_deg"]})
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    folder = Path(args[0]) if args else BROAD_DIR
    trials = load_trials(folder)
    grid = grid_search(trials)
    b = grid.best()
    print("best point:", grid.points[b], "mean total", grid.total[b].mean().round(3))
    loo = grid.leave_one_out()
    print("leave-one-out mean total:", np.mean([r["total_deg"] for r in loo]).round(3))
    for r in loo:
        print(f"  {r['trial']:45s} {r['total_deg']:6.2f} (in-sample {r['in_sample_total_deg']:.2f})"
              f" {r['point']}")
    tuned = params_from(grid.points[b])
    for name, row in ablation(trials, tuned).items():
        print(f"  {name:50s} {row.total_deg:6.2f} {row.heading_deg:6.2f} {row.inclination_deg:6.2f}")
    for row in motion_bias_check(trials, tuned):
        print("  bias_tau_motion", row)
    print(json.dumps({"seconds": grid.seconds}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Accuracy on the BROAD trials: our filter as published and as default, beside vqf, imufusion, ahrs.

Run from the repository root::

    .venv/bin/python benchmarks/broad.py [BROAD_DIR]

It writes ``benchmarks/results/broad.md`` and ``broad.json``. Sections, each a function so that
more rows can be added later (tuning of new parameters, leave-one-out, ablations):

(a) :func:`cross_check` — our metric code against the published BROAD case study (Madgwick,
    β = 0.12). Two Madgwick implementations run: ``ahrs``' (the equations of Madgwick's report)
    and :func:`madgwick_broad`, a numba transcription in float32 of the algorithm as the C code
    used by BROAD's case study computes it, whose magnetometer model is half the measured field
    (``_2bx = sqrt(hx² + hy²)`` where ``hx, hy`` are already the full field). Only the latter can
    reproduce the published figures; both are reported.
(b) :func:`tau_search` — ``FilterParams.paper(tau=τ)`` (first-order rotor, fast inverse square
    root, no extensions) on a τ grid; the τ with the lowest mean total RMSE over the trials is
    the published filter's row. Nothing else is tuned.
(c) ``FilterParams()`` (the library default) and ``FilterParams.offline_default()`` with
    ``fuse(offline=True)``.
(d) the peers of :mod:`rotorfusion.peers`, in the same process on the same data.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numba
import numpy as np
import tuning  # benchmarks/tuning.py, beside this script

import rotorfusion as rf
from rotorfusion import evaluation, metrics, peers, vectors
from rotorfusion.conventions import change_frame
from rotorfusion.io import Recording
from rotorfusion.io.broad import find_broad_files, load_broad

ROOT = Path(__file__).resolve().parents[1]
BROAD_DIR = ROOT.parent / "shared" / "data" / "broad"
RESULTS = ROOT / "benchmarks" / "results"

#: τ grid (s) for the paper's filter.
TAU_GRID = (0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0, 7.5, 10.0, 20.0, 50.0)

#: Published per-trial RMSEs (total, heading, inclination; degrees) of Madgwick with β = 0.12,
#: the BROAD case study's shared parameter ("tagp_parameters"), from the file
#: example_code/out/results_madgwick_average_rmse.json of github.com/dlaidig/broad
#: (commit afbaa4d75c4cd7c8ca76b8145b1812312d87fb7f). Inputs to compare against, not results.
PUBLISHED_MADGWICK = {
    "02_undisturbed_slow_rotation_B": (1.4968208029725296, 1.2637374170489573, 0.8021668950285171),
    "05_undisturbed_slow_rotation_with_breaks_B": (1.7858627911654175, 1.632848954589384,
                                                   0.7232921656490349),
    "07_undisturbed_fast_rotation_B": (4.996321474071987, 4.326588111600188, 2.4993232473704006),
    "10_undisturbed_slow_translation_A": (3.5688761461645475, 1.7066180628217769, 3.134492688253801),
    "15_undisturbed_fast_translation_A": (12.304310102899514, 11.40864677671004, 4.621700450859573),
    "24_disturbed_tapping_A": (1.76842896572884, 1.2425175833551663, 1.258392621656577),
    "27_disturbed_phone_vibration_B": (10.616953840056569, 10.50121570289738, 1.5654621938376652),
    "30_disturbed_stationary_magnet_C": (5.565958136647938, 1.8065212771441777, 5.264757250256438),
    "32_disturbed_attached_magnet_1cm": (15.762033356947285, 14.963540329632599, 4.971220055073343),
    "34_disturbed_attached_magnet_3cm": (5.373848924432412, 4.253103621374474, 3.2853645006029994),
}
PUBLISHED_BETA = 0.12

PACKAGES = ("numpy", "numba", "scipy", "h5py", "vqf", "imufusion", "ahrs", "matplotlib", "tqdm")


# ------------------------------------------------------------------------------------- data


def load_trials(folder: Path = BROAD_DIR) -> list[Recording]:
    """Every BROAD trial in ``folder``, sorted by name."""
    return [load_broad(p) for p in find_broad_files([folder])]


# ---------------------------------------------------------- (a) Madgwick as BROAD's C code


def _madgwick_kernel(dtype: Any) -> Callable[..., None]:
    """A compiled Madgwick MARG loop whose arithmetic is all in ``dtype``."""
    F = dtype
    half, one, two = F(0.5), F(1.0), F(2.0)

    @numba.njit(cache=False)
    def run(gyr, acc, mag, q0, beta, dt, field_scale, out):  # type: ignore[no-untyped-def]
        w, x, y, z = F(q0[0]), F(q0[1]), F(q0[2]), F(q0[3])
        beta, dt, s = F(beta), F(dt), F(field_scale)
        for i in range(gyr.shape[0]):
            gx, gy, gz = F(gyr[i, 0]), F(gyr[i, 1]), F(gyr[i, 2])
            ax, ay, az = F(acc[i, 0]), F(acc[i, 1]), F(acc[i, 2])
            mx, my, mz = F(mag[i, 0]), F(mag[i, 1]), F(mag[i, 2])
            # rate of change from the gyro, ½ q ⊗ (0, ω)
            dw = half * (-x * gx - y * gy - z * gz)
            dx = half * (w * gx + y * gz - z * gy)
            dy = half * (w * gy - x * gz + z * gx)
            dz = half * (w * gz + x * gy - y * gx)
            na = ax * ax + ay * ay + az * az
            nm = mx * mx + my * my + mz * mz
            if na > 0 and nm > 0:
                r = one / np.sqrt(na)
                ax, ay, az = ax * r, ay * r, az * r
                r = one / np.sqrt(nm)
                mx, my, mz = mx * r, my * r, mz * r
                # measured field in the earth frame, h = R(q) m; reference b = s·(|h_xy|, 0, h_z)
                hx = two * (mx * (half - y * y - z * z) + my * (x * y - w * z) + mz * (x * z + w * y))
                hy = two * (mx * (x * y + w * z) + my * (half - x * x - z * z) + mz * (y * z - w * x))
                hz = two * (mx * (x * z - w * y) + my * (y * z + w * x) + mz * (half - x * x - y * y))
                b1 = s * np.sqrt(hx * hx + hy * hy)
                b3 = s * hz
                # residuals of the models R(q)ᵀ·up − a and R(q)ᵀ·b − m
                fa1 = two * (x * z - w * y) - ax
                fa2 = two * (y * z + w * x) - ay
                fa3 = two * (half - x * x - y * y) - az
                fm1 = two * (b1 * (half - y * y - z * z) + b3 * (x * z - w * y)) - mx
                fm2 = two * (b1 * (x * y - w * z) + b3 * (y * z + w * x)) - my
                fm3 = two * (b1 * (x * z + w * y) + b3 * (half - x * x - y * y)) - mz
                # gradient Jᵀ f of ½|f|²
                sw = two * (-y * fa1 + x * fa2) + two * (
                    -b3 * y * fm1 + (-b1 * z + b3 * x) * fm2 + b1 * y * fm3)
                sx = two * (z * fa1 + w * fa2 - two * x * fa3) + two * (
                    b3 * z * fm1 + (b1 * y + b3 * w) * fm2 + (b1 * z - two * b3 * x) * fm3)
                sy = two * (-w * fa1 + z * fa2 - two * y * fa3) + two * (
                    (-two * b1 * y - b3 * w) * fm1 + (b1 * x + b3 * z) * fm2
                    + (b1 * w - two * b3 * y) * fm3)
                sz = two * (x * fa1 + y * fa2) + two * (
                    (-two * b1 * z + b3 * x) * fm1 + (-b1 * w + b3 * y) * fm2 + b1 * x * fm3)
                ns = sw * sw + sx * sx + sy * sy + sz * sz
                if ns > 0:
                    r = beta / np.sqrt(ns)
                    dw, dx, dy, dz = dw - r * sw, dx - r * sx, dy - r * sy, dz - r * sz
            w, x, y, z = w + dw * dt, x + dx * dt, y + dy * dt, z + dz * dt
            r = one / np.sqrt(w * w + x * x + y * y + z * z)
            w, x, y, z = w * r, x * r, y * r, z * r
            out[i, 0], out[i, 1], out[i, 2], out[i, 3] = w, x, y, z

    return run


_KERNELS: dict[Any, Callable[..., None]] = {}


def madgwick_broad(rec: Recording, beta: float = PUBLISHED_BETA, *, field_scale: float = 0.5,
                   dtype: Any = np.float32) -> np.ndarray:
    """Madgwick's MARG filter as BROAD's case study ran it; sensor-to-ENU quaternions (N, 4).

    Started from the first acc/mag sample in NWU (Madgwick's frame), then updated with every
    sample; ``field_scale=0.5`` is the C code's magnetometer model, ``1.0`` the report's (and
    ``ahrs``'); ``dtype=np.float32`` the C code's arithmetic.
    """
    if rec.rate is None:
        raise ValueError("madgwick_broad needs a recording with a fixed rate")
    kernel = _KERNELS.setdefault(np.dtype(dtype), _madgwick_kernel(np.dtype(dtype).type))
    q0 = np.asarray(vectors.dcm(rec.acc[0], rec.mag[0], frame="NWU"), dtype=float).reshape(4)
    out = np.empty((len(rec), 4))
    kernel(np.ascontiguousarray(rec.gyr), np.ascontiguousarray(rec.acc),
           np.ascontiguousarray(rec.mag), q0, beta, 1.0 / rec.rate, field_scale, out)
    return change_frame(out, "NWU", "ENU")


def cross_check(trials: Sequence[Recording], ahrs_madgwick: dict[str, metrics.ErrorRmse] | None = None
                ) -> list[dict[str, Any]]:
    """Published vs measured Madgwick (β = 0.12) RMSEs on the trials that have a published value.

    ``ahrs_madgwick`` (trial → RMSE) reuses the peers' run of ``ahrs``' Madgwick if given.
    """
    rows = []
    for rec in trials:
        if rec.name not in PUBLISHED_MADGWICK:
            continue
        c_code = metrics.rmse(madgwick_broad(rec), rec.ref_quat, rec.movement)
        if ahrs_madgwick is not None and rec.name in ahrs_madgwick:
            ahrs = ahrs_madgwick[rec.name]
        elif peers.select_peers(["madgwick"])[0].available:
            ahrs = metrics.rmse(peers.run_peer("madgwick", rec), rec.ref_quat, rec.movement)
        else:
            ahrs = None
        rows.append({"trial": rec.name, "published": PUBLISHED_MADGWICK[rec.name],
                     "c_code_float32": (c_code.total_deg, c_code.heading_deg, c_code.inclination_deg),
                     "ahrs": None if ahrs is None else (ahrs.total_deg, ahrs.heading_deg,
                                                        ahrs.inclination_deg)})
    return rows


# -------------------------------------------------------------------- (b) the paper's τ


def tau_search(trials: Sequence[Recording], grid: Sequence[float] = TAU_GRID,
               **paper_overrides: Any) -> dict[str, Any]:
    """Mean RMSEs of ``FilterParams.paper(tau=τ)`` over the trials for every τ of ``grid``."""
    rows = []
    for tau in grid:
        p = rf.FilterParams.paper(tau=float(tau), **paper_overrides)
        m = metrics.mean_rmse(evaluation.evaluate_recording(rec, p) for rec in trials)
        rows.append({"tau": float(tau), "total_deg": m.total_deg, "heading_deg": m.heading_deg,
                     "inclination_deg": m.inclination_deg})
    best = min(range(len(rows)), key=lambda i: rows[i]["total_deg"])
    return {"grid": rows, "best_tau": rows[best]["tau"], "best_index": best,
            "at_edge": best in (0, len(rows) - 1)}


# ------------------------------------------------------------------ (c), (d) method rows


def our_methods(best_tau: float) -> dict[str, Any]:
    """Our rows: label → FilterParams or callable recording → quaternions."""
    offline = rf.FilterParams.offline_default()
    return {
        f"rotorfusion paper (τ={best_tau:g} s)": rf.FilterParams.paper(tau=best_tau),
        "rotorfusion default": rf.FilterParams(),
        "rotorfusion default offline": lambda rec: evaluation.estimate(rec, offline, offline=True),
    }


def method_descriptions(best_tau: float) -> dict[str, str]:
    """What each row runs, in words."""
    out = {
        f"rotorfusion paper (τ={best_tau:g} s)":
            "FilterParams.paper(tau=τ*): first-order rotor, quake inverse sqrt, no extensions",
        "rotorfusion default": "FilterParams() (library defaults), causal",
        "rotorfusion default offline": "FilterParams.offline_default(), fuse(offline=True)",
    }
    out.update({p.name: p.settings for p in peers.PEERS})
    return out


def warm_up(rec: Recording, methods: dict[str, Any]) -> None:
    """Compile the kernels once so that the timings below are run times."""
    short = rec.slice(0, 1000)
    evaluation.evaluate_trials([short], methods)


def run_methods(trials: Sequence[Recording], methods: dict[str, Any], *,
                with_peers: bool = True) -> evaluation.Evaluation:
    """Every method on every trial (one Evaluation, table order: ours, then the peers)."""
    return evaluation.evaluate_trials(list(trials), methods, peers=with_peers, progress=True)


# ---------------------------------------------------------------------------- reporting


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             check=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def machine_info() -> dict[str, Any]:
    """Platform, CPU, Python and package versions, date (UTC) and git commit."""
    versions: dict[str, str | None] = {"rotorfusion": rf.__version__}
    for name in PACKAGES:
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    return {"platform": platform.platform(), "cpu": _cpu_model(), "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "packages": versions,
            "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
            "git_commit": _git_commit()}


def _f(x: float | None, digits: int = 2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _us_per_sample(ev: evaluation.Evaluation, method: str) -> float:
    seconds = sum(t.seconds.get(method, 0.0) for t in ev.trials)
    samples = sum(t.n_samples for t in ev.trials)
    return 1e6 * seconds / samples


def md_header(results: dict[str, Any], ev: evaluation.Evaluation) -> list[str]:
    """Title, command, machine, packages, data."""
    info = results["machine"]
    return ["# BROAD benchmark", "",
            f"Generated by `{results['command']}` on {info['date_utc']} UTC "
            f"(commit `{(info['git_commit'] or 'unknown')[:12]}`).", "",
            f"Machine: {info['cpu']} ({info['cpu_count']} CPUs), {info['platform']}, "
            f"Python {info['python']}.", "",
            "Packages: " + ", ".join(f"{k} {v}" for k, v in info["packages"].items() if v) + ".", "",
            f"Data: {len(ev.trials)} trials of BROAD (Laidig et al., Data 2021, 6(7):72, CC-BY-4.0) "
            f"from `{results['data_dir']}`. Metric: BROAD's total / heading / inclination RMSE in "
            "degrees over `movement`, NaN reference skipped, plain mean over trials. "
            "One parameter set for all trials."]


def md_means(results: dict[str, Any], ev: evaluation.Evaluation) -> list[str]:
    """The main table: mean RMSEs and run time of every method, and what they show."""
    desc = results["descriptions"]
    lines = [f"## Mean over the {len(ev.trials)} trials", "",
             "| method | settings | total ° | heading ° | inclination ° | µs/sample |",
             "|---|---|---:|---:|---:|---:|"]
    for m in ev.methods:
        r = ev.mean(m)
        lines.append(f"| {m} | {desc.get(m, '')} | {_f(r.total_deg)} | {_f(r.heading_deg)} | "
                     f"{_f(r.inclination_deg)} | {_f(_us_per_sample(ev, m))} |")
    for name, why in ev.unavailable.items():
        lines += ["", f"Peer {name} not run: {why}."]
    ours = ev.mean(results["paper_label"]).total_deg
    compare = [m for m in ("vqf", "offlineVQF") if m in ev.methods]
    if compare:
        lines += ["", f"The paper's filter (best τ = {results['tau_search']['best_tau']:g} s) has a mean "
                      f"total RMSE of {ours:.2f}°: "
                      + ", ".join(f"{ours / ev.mean(m).total_deg:.1f}× that of {m} "
                                  f"({ev.mean(m).total_deg:.2f}°)" for m in compare)
                      + ". It estimates no gyro bias and rejects no disturbance."]
    lines += ["", "The library defaults (`FilterParams()`, `FilterParams.offline_default()`) were "
              "developed on these same trials: those rows are in-sample (see the leave-one-out "
              "below and `benchmarks/generalise.py` for held-out and perturbed figures). The "
              "peers run with their own defaults or BROAD's shared gains; only τ of the paper's "
              "filter is tuned here.",
              "", "µs/sample: wall time of the method on all trials / samples (after one warm-up "
              "run; ahrs and imufusion are fed one sample per Python call)."]
    return lines


def md_groups(results: dict[str, Any], ev: evaluation.Evaluation) -> list[str]:
    """Mean total RMSE per BROAD group (from trials.json)."""
    groups = ev.group_means()
    counts = {g: sum(1 for t in ev.trials if (t.group or "(none)") == g) for g in groups}
    lines = ["## Mean total RMSE (°) per group", "",
             "| group | trials | " + " | ".join(ev.methods) + " |",
             "|---|---:|" + "---:|" * len(ev.methods)]
    for g, per in groups.items():
        lines.append(f"| {g} | {counts[g]} | " + " | ".join(_f(per[m].total_deg) for m in ev.methods) + " |")
    return lines


def md_trials(results: dict[str, Any], ev: evaluation.Evaluation) -> list[str]:
    """Total RMSE of every method on every trial."""
    lines = ["## Total RMSE (°) per trial", "",
             "| trial | group | " + " | ".join(ev.methods) + " |",
             "|---|---|" + "---:|" * len(ev.methods)]
    for t in ev.trials:
        lines.append(f"| {t.name} | {t.group} | "
                     + " | ".join(_f(t.results[m].total_deg) for m in ev.methods) + " |")
    return lines


def md_tau(results: dict[str, Any], ev: evaluation.Evaluation) -> list[str]:
    """The τ grid of the paper's filter."""
    ts = results["tau_search"]
    lines = ["## τ of the paper's filter (grid search, mean over the trials)", "",
             "| τ (s) | total ° | heading ° | inclination ° |", "|---:|---:|---:|---:|"]
    for i, row in enumerate(ts["grid"]):
        mark = " **(best)**" if i == ts["best_index"] else ""
        lines.append(f"| {row['tau']:g}{mark} | {_f(row['total_deg'])} | {_f(row['heading_deg'])} | "
                     f"{_f(row['inclination_deg'])} |")
    if ts["at_edge"]:
        lines += ["", "The best τ is at the edge of the grid: widen TAU_GRID."]
    return lines


def md_cross_check(results: dict[str, Any], ev: evaluation.Evaluation) -> list[str]:
    """Published vs measured Madgwick RMSEs."""
    lines = ["## Metric cross-check: Madgwick β = 0.12 against the published BROAD values", "",
             "Published: BROAD case study, `example_code/out/results_madgwick_average_rmse.json` "
             "(github.com/dlaidig/broad). *C code* is `madgwick_broad` in this script (a float32 "
             "numba transcription of the algorithm as BROAD's C code computes it, including its "
             "half-length magnetometer reference); *ahrs* is the ahrs package's Madgwick "
             "(the report's equations). Both start from the first acc/mag sample and update with "
             "every sample, as BROAD's runner does, and are scored by `rotorfusion.metrics`.", "",
             "| trial | published total / heading / incl. | C code | Δ max | ahrs | Δ max |",
             "|---|---|---|---:|---|---:|"]
    for row in results["cross_check"]:
        pub = row["published"]
        cells = []
        for key in ("c_code_float32", "ahrs"):
            v = row[key]
            if v is None:
                cells += ["n/a", "n/a"]
            else:
                cells += [" / ".join(_f(x, 3) for x in v),
                          _f(max(abs(a - b) for a, b in zip(v, pub, strict=True)), 4)]
        lines.append(f"| {row['trial']} | {' / '.join(_f(x, 3) for x in pub)} | " + " | ".join(cells) + " |")
    cc = results["cross_check_summary"]
    if cc:
        lines += ["", f"Largest difference from the published values: {_f(cc['c_code_max_abs_deg'], 4)}° "
                      f"(C code), {_f(cc['ahrs_max_abs_deg'], 4)}° (ahrs)."]
    return lines


# ------------------------------------------------------------- tuning of the extensions


def tuning_study(trials: Sequence[Recording]) -> dict[str, Any]:
    """Grid search (online and offline), leave-one-out, ablation and the motion-bias check."""
    online = tuning.grid_search(trials, tuning.GRID)
    offline = tuning.grid_search(trials, tuning.OFFLINE_GRID, offline=True)
    best_on, best_off = online.best(), offline.best()
    tuned = tuning.params_from(online.points[best_on])
    tuned_off = tuning.params_from(offline.points[best_off])
    abl = tuning.ablation(trials, tuned)
    return {
        "grid": {k: list(v) for k, v in tuning.GRID.items()},
        "offline_grid": {k: list(v) for k, v in tuning.OFFLINE_GRID.items()},
        "base": {k: v for k, v in tuning.BASE.items()},
        "online_best": online.points[best_on],
        "online_best_total_deg": float(online.total[best_on].mean()),
        "online_best_is_default": tuned == rf.FilterParams(),
        "online_loo": online.leave_one_out(),
        "offline_best": offline.points[best_off],
        "offline_best_total_deg": float(offline.total[best_off].mean()),
        "offline_best_is_default": tuned_off == rf.FilterParams.offline_default(),
        "offline_loo": offline.leave_one_out(),
        "n_points": len(online.points), "n_offline_points": len(offline.points),
        "seconds": online.seconds + offline.seconds,
        "ablation": {k: v.to_dict() for k, v in abl.items()},
        "motion_bias": tuning.motion_bias_check(trials, tuned),
    }


def _loo_mean(rows: list[dict[str, Any]]) -> float:
    return float(np.mean([r["total_deg"] for r in rows]))


def md_tuning(results: dict[str, Any], ev: evaluation.Evaluation) -> list[str]:
    t = results.get("tuning")
    if not t:
        return []
    vqf = ev.mean("vqf").total_deg if "vqf" in ev.methods else None
    ovqf = ev.mean("offlineVQF").total_deg if "offlineVQF" in ev.methods else None
    grid = ", ".join(f"{k} ∈ {{{', '.join(f'{x:g}' for x in v)}}}" for k, v in t["grid"].items())
    ogrid = ", ".join(f"{k} ∈ {{{', '.join(f'{x:g}' for x in v)}}}"
                      for k, v in t["offline_grid"].items())
    lines = [
        "## Tuning of the extensions (grid search and leave-one-out)", "",
        f"Online grid ({t['n_points']} points): {grid}; fixed: {t['base']}; `mag_tol` sets both "
        "heading gates (relative |mag| and dip sine). "
        f"Offline grid ({t['n_offline_points']} points): {ogrid}. "
        f"Both grids took {t['seconds']:.0f} s (`benchmarks/tuning.py`).", "",
        "| mode | best point | in-sample mean total ° | leave-one-out mean total ° | peer ° | "
        "best == library default |",
        "|---|---|---:|---:|---:|---|",
        f"| online | {t['online_best']} | {t['online_best_total_deg']:.2f} | "
        f"{_loo_mean(t['online_loo']):.2f} | vqf {_f(vqf)} | {t['online_best_is_default']} |",
        f"| offline | {t['offline_best']} | {t['offline_best_total_deg']:.2f} | "
        f"{_loo_mean(t['offline_loo']):.2f} | offlineVQF {_f(ovqf)} | "
        f"{t['offline_best_is_default']} |", "",
        "Leave-one-out: for each trial the grid point is chosen on the other nine and scored on "
        "the tenth; the mean of those ten scores estimates the error on a trial not used for "
        "tuning.", "",
        "| trial | online LOO ° | online in-sample ° | offline LOO ° | offline in-sample ° |",
        "|---|---:|---:|---:|---:|",
    ]
    for a, b in zip(t["online_loo"], t["offline_loo"], strict=True):
        lines.append(f"| {a['trial']} | {a['total_deg']:.2f} | {a['in_sample_total_deg']:.2f} | "
                     f"{b['total_deg']:.2f} | {b['in_sample_total_deg']:.2f} |")
    lines += ["", "### Ablation (online, each change on its own from the tuned configuration)", "",
              "| configuration | total ° | heading ° | inclination ° |", "|---|---:|---:|---:|"]
    for name, row in t["ablation"].items():
        lines.append(f"| {name} | {row['total_deg']:.2f} | {row['heading_deg']:.2f} | "
                     f"{row['inclination_deg']:.2f} |")
    lines += ["", "### Bias estimation in motion", "",
              "Too weak on BROAD to rank alone (the trials rest often), so each candidate is also "
              "scored on 5.6 hours of simulated continuous rotation at 90 °/s with no rest "
              "(MPU-9250 noise, gyro bias (0.5, −0.3, 0.4) °/s): RMS error in the second and in "
              "the last tenth of the run. An error that grows from the one to the other is an "
              "estimate walking away.", "",
              "| bias_tau_motion s | BROAD mean total ° | rotation RMS, 2nd tenth ° | "
              "rotation RMS, last tenth ° |", "|---:|---:|---:|---:|"]
    for row in t["motion_bias"]:
        lines.append(f"| {row['bias_tau_motion']:g} | {row['broad_total_deg']:.3f} | "
                     f"{row['rotation_rms_second_tenth_deg']:.3f} | "
                     f"{row['rotation_rms_last_tenth_deg']:.3f} |")
    return lines


def plot_totals(ev: evaluation.Evaluation, out: Path) -> None:
    """Bar chart of the total RMSE per trial for our filter and the peers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [m for m in ("rotorfusion default", "rotorfusion default offline", "vqf",
                           "offlineVQF", "madgwick") if m in ev.methods]
    names = [t.name.split("_", 1)[0] + " " + t.name.split("_", 2)[-1][:18] for t in ev.trials]
    x = np.arange(len(ev.trials))
    width = 0.8 / len(methods)
    fig, ax = plt.subplots(figsize=(11, 4.2))
    for i, m in enumerate(methods):
        vals = [t.results[m].total_deg for t in ev.trials]
        ax.bar(x + (i - (len(methods) - 1) / 2) * width, vals, width,
               label=f"{m} (mean {ev.mean(m).total_deg:.2f}°)")
    ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("total RMSE (°)")
    ax.set_title("BROAD developer subset: total orientation error per trial")
    ax.legend(fontsize=8)
    ax.set_ylim(0, None)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


#: The report's sections in order; each ``section(results, ev) -> lines``. Add new ones here.
MD_SECTIONS: list[Callable[[dict[str, Any], evaluation.Evaluation], list[str]]] = [
    md_header, md_means, md_groups, md_trials, md_tuning, md_tau, md_cross_check]


def markdown(results: dict[str, Any], ev: evaluation.Evaluation) -> str:
    """The report ``broad.md`` from the results dict (every figure computed above)."""
    return "\n\n".join("\n".join(section(results, ev)) for section in MD_SECTIONS) + "\n"


def summarise_cross_check(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Largest absolute differences (degrees) between measured and published values."""
    if not rows:
        return {}

    def worst(key: str) -> float | None:
        vals = [abs(a - b) for r in rows if r[key] is not None
                for a, b in zip(r[key], r["published"], strict=True)]
        return max(vals) if vals else None

    return {"c_code_max_abs_deg": worst("c_code_float32"), "ahrs_max_abs_deg": worst("ahrs")}


def write_results(results: dict[str, Any], ev: evaluation.Evaluation, out_dir: Path = RESULTS) -> None:
    """Write ``broad.json`` (everything) and ``broad.md`` (the report) to ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    data = dict(results)
    data["evaluation"] = ev.to_dict()
    data["us_per_sample"] = {m: _us_per_sample(ev, m) for m in ev.methods}
    (out_dir / "broad.json").write_text(json.dumps(data, indent=2, default=_json_default) + "\n",
                                        encoding="utf-8")
    (out_dir / "broad.md").write_text(markdown(results, ev), encoding="utf-8")


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


# ---------------------------------------------------------------------------------- main


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    folder = Path(args[0]) if args else BROAD_DIR
    if not folder.is_dir():
        print(f"BROAD trials not found in {folder}", file=sys.stderr)
        return 1
    t0 = time.perf_counter()
    trials = load_trials(folder)
    print(f"loaded {len(trials)} trials in {time.perf_counter() - t0:.1f} s", file=sys.stderr)

    ts = tau_search(trials)
    print(f"(b) best τ of the paper's filter: {ts['best_tau']:g} s", file=sys.stderr)
    methods = our_methods(ts["best_tau"])
    warm_up(trials[0], methods)
    ev = run_methods(trials, methods)
    ahrs_rmse = {t.name: t.results["madgwick"] for t in ev.trials if "madgwick" in t.results}
    cc = cross_check(trials, ahrs_rmse)

    study = tuning_study(trials)
    plot_totals(ev, RESULTS / "broad_totals.png")

    results = {
        "tuning": study,
        "command": "python benchmarks/broad.py" + (f" {args[0]}" if args else ""),
        "data_dir": str(folder.resolve().relative_to(ROOT.parent)) if folder.resolve().is_relative_to(
            ROOT.parent) else str(folder),
        "machine": machine_info(),
        "descriptions": method_descriptions(ts["best_tau"]),
        "paper_label": next(iter(methods)),
        "tau_search": ts,
        "cross_check": cc,
        "cross_check_summary": summarise_cross_check(cc),
        "seconds_total": time.perf_counter() - t0,
    }
    write_results(results, ev)
    print(evaluation.format_table(ev))
    print(f"wrote {RESULTS / 'broad.md'} and broad.json in {results['seconds_total']:.0f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

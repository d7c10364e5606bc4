"""Speed of the stateful rotor filter beside vqf, imufusion and ahrs, measured in one run.

Run from the repository root::

    .venv/bin/python benchmarks/speed.py [--repeats R] [--no-cold] [BROAD_DIR]

It writes ``benchmarks/results/speed.md`` and ``speed.json``. Every figure is measured here, on
one BROAD trial (``02_undisturbed_slow_rotation_B``, 286 Hz), in the same process for every
method, after a warm-up call (compilation) and then ``R`` rounds in which every method runs once
in turn, so that a change of the machine's load touches all methods alike. Each row reports the
median over the rounds and the min–max spread, in ns per sample; ratios are of medians. The
sensor stack (parallel, both cores) is timed in a block of its own, alternating with the
single-sensor call after a second of sustained parallel work: on this virtual machine an idle
second core takes a while to come back to full speed, which would otherwise penalise a
parallel call made between single-threaded ones. The target compares it with the single-sensor
median of the main rounds (one sensor after the other, each on an otherwise idle machine, as a
user without stacks would run them); the single-sensor call of the parallel block, slowed by the
busy second core, is reported beside it. ``OMP_WAIT_POLICY=PASSIVE`` (unless set) keeps numba's
idle OpenMP workers from spinning on the core that the next measurement shares.

Besides the throughput table:

* start-up: ``import rotorfusion`` and a first ``fuse`` in fresh processes, with numba's cache
  warm (the usual case) and cold (an empty ``NUMBA_CACHE_DIR``: compilation included);
* memory: a 10-million-sample ``fuse`` in a fresh process under ``/usr/bin/time -v`` (peak
  resident set) and ``tracemalloc`` (Python allocations during the call), against the bytes of
  its input and output arrays;
* float32: the mean BROAD error over the ten trials with ``fuse(dtype=np.float32)`` against
  float64 (``rotorfusion.metrics``).

The machine has other users: the medians are what to compare, the spread shows the noise.

Memory: glibc hands out arrays above its mmap threshold as fresh mappings, which page-fault in
the timed loop, and whether a method's output arrays are fresh or reused heap memory then
depends on which method ran before it (measured: the C engine's float32 case 172 ns/sample in
reused memory, 201 in fresh; numba's 164 and 192). So that every method is timed alike,
:func:`same_memory_for_all` raises the mmap and trim thresholds at the start (glibc only;
elsewhere the report says it could not): all of them then reuse the heap, as in a loop over
recordings.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before numba's OpenMP runtime starts

import argparse
import json
import math
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from broad import BROAD_DIR, RESULTS, _json_default, load_trials, machine_info  # beside this script

import rotorfusion as rf
from rotorfusion import metrics, peers
from rotorfusion.io import Recording

TRIAL = "02_undisturbed_slow_rotation_B"
#: Samples of the per-sample Python loops (ours, imufusion, vqf) and of the slow ahrs Madgwick.
LOOP_SAMPLES = 10_000
MADGWICK_SAMPLES = 400
#: Sensors of the multi-sensor case.
SENSORS = 8
#: Samples of the memory measurement.
MEMORY_SAMPLES = 10_000_000

#: Targets of issue 7: (measured value, description, comparison, threshold).
TARGETS = [
    ("default_vs_vqf", "fuse, FilterParams(), vs VQF.updateBatch", ">=", 8.0),
    ("paper_vs_vqf", "fuse, FilterParams.paper(tau=2), vs VQF.updateBatch", ">=", 12.0),
    ("update_vs_imufusion", "RotorFilter.update loop vs imufusion Ahrs loop", ">=", 1.5),
    ("multi_vs_single", f"fuse of {SENSORS} sensors: throughput vs one sensor", ">=", 1.6),
    ("float32_vs_float64", "fuse, float32 time / float64 time", "<=", 1.0),
    ("float32_rmse_change_deg", "float32 change of the mean BROAD total RMSE, °", "<", 0.05),
    ("startup_warm_s", "import rotorfusion + first fuse, warm cache, s", "<", 1.5),
    ("memory_ratio", "peak memory of a 10M-sample fuse / (input + output bytes)", "<=", 2.0),
    # issue 15: the C engine no slower than the numba kernels it replaced (time ratios)
    ("c_vs_numba_default", "C engine / numba: fuse, FilterParams() (time)", "<=", 1.0),
    ("c_vs_numba_float32", "C engine / numba: fuse, float32 (time)", "<=", 1.0),
    ("c_vs_numba_update", "C engine / numba callback: RotorFilter.update loop (time)", "<=", 1.0),
    ("c_vs_numba_multi", f"C engine / numba: fuse of {SENSORS} sensors (time)", "<=", 1.0),
]


# ------------------------------------------------------------------------------ throughput


def timed_cases(rec: Recording) -> dict[str, tuple[Callable[[], Any], int, str]]:
    """name → (call, samples per call, description) for every timed method."""
    from ahrs.filters import Madgwick
    from imufusion import Ahrs
    from vqf import VQF, BasicVQF, offlineVQF

    g, a, m = (np.ascontiguousarray(x, dtype=np.float64) for x in (rec.gyr, rec.acc, rec.mag))
    rate = float(rec.rate)
    n, ts = len(g), 1.0 / rate
    g32, a32, m32 = (x.astype(np.float32) for x in (g, a, m))
    stack = [np.ascontiguousarray(np.broadcast_to(x, (SENSORS, *x.shape))) for x in (g, a, m)]
    nl = LOOP_SAMPLES
    gl, al, ml = g[:nl].copy(), a[:nl].copy(), m[:nl].copy()
    gl_dps, al_g = np.degrees(gl), al / peers.STANDARD_GRAVITY  # imufusion's units, made before
    default, paper = rf.FilterParams(), rf.FilterParams.paper(tau=2.0)
    from rotorfusion.filters import engine as E

    def numba(fn: Callable[[], Any]) -> Callable[[], Any]:
        """``fn`` as it runs without the C engine (rotorfusion._engine): on the numba kernels."""
        def call() -> Any:
            saved, E.engine = E.engine, None
            try:
                return fn()
            finally:
                E.engine = saved
        return call

    def update_loop() -> list[Any]:
        f = rf.RotorFilter(default, rate=rate)
        return [f.update(x, y, z) for x, y, z in zip(gl, al, ml, strict=True)]

    def update_loop_numba() -> list[Any]:
        f = rf.RotorFilter(default, rate=rate)
        f._fast, f._c_step = f._update_python, None  # without the C extension: numba's path
        return [f.update(x, y, z) for x, y, z in zip(gl, al, ml, strict=True)]

    def imufusion_loop() -> list[Any]:
        ahrs = Ahrs()
        ahrs.set_sample_period(ts)
        out = []
        for x, y, z in zip(gl_dps, al_g, ml, strict=True):
            ahrs.update(x, y, z)
            out.append(ahrs.get_quaternion())
        return out

    def vqf_loop() -> list[Any]:
        v = VQF(ts)
        out = []
        for x, y, z in zip(gl, al, ml, strict=True):
            v.update(x, y, z)
            out.append(v.getQuat9D())
        return out

    nmw = MADGWICK_SAMPLES
    q_start = np.asarray(rf.vectors.dcm(a[0], m[0], frame="NWU"), dtype=float)  # as peers

    def madgwick_loop() -> list[Any]:
        f = Madgwick(frequency=rate, gain=peers.MADGWICK_BETA)
        q, out = q_start, []
        for x, y, z in zip(g[:nmw], a[:nmw], m[:nmw], strict=True):
            q = f.updateMARG(q, x, y, z)
            out.append(q)
        return out

    return {
        "ours_default": (lambda: rf.fuse(g, a, m, rate=rate, params=default), n,
                         "rotorfusion fuse, FilterParams() (float64)"),
        "ours_paper": (lambda: rf.fuse(g, a, m, rate=rate, params=paper), n,
                       "rotorfusion fuse, FilterParams.paper(tau=2.0)"),
        "ours_offline": (lambda: rf.fuse(g, a, m, rate=rate, offline=True), n,
                         "rotorfusion fuse(offline=True), FilterParams.offline_default()"),
        "ours_float32": (lambda: rf.fuse(g32, a32, m32, rate=rate, params=default,
                                         dtype=np.float32), n,
                         "rotorfusion fuse, FilterParams(), dtype=np.float32 (float32 arrays)"),
        "ours_paper_float32": (lambda: rf.fuse(g32, a32, m32, rate=rate, params=paper,
                                               dtype=np.float32), n,
                               "rotorfusion fuse, FilterParams.paper(tau=2.0), float32"),
        "ours_multi": (lambda: rf.fuse(*stack, rate=rate, params=default), SENSORS * n,
                       f"rotorfusion fuse of ({SENSORS}, N, 3) stacks, FilterParams(): time per "
                       f"sensor-sample (own block, see above)"),
        "ours_update_loop": (update_loop, nl,
                             "rotorfusion RotorFilter.update, Python loop over (3,) rows"),
        "ours_default_numba": (numba(lambda: rf.fuse(g, a, m, rate=rate, params=default)), n,
                               "rotorfusion fuse, FilterParams(), numba kernels (no C engine)"),
        "ours_paper_numba": (numba(lambda: rf.fuse(g, a, m, rate=rate, params=paper)), n,
                             "rotorfusion fuse, FilterParams.paper(tau=2.0), numba kernels"),
        "ours_float32_numba": (numba(lambda: rf.fuse(g32, a32, m32, rate=rate, params=default,
                                                     dtype=np.float32)), n,
                               "rotorfusion fuse, FilterParams(), float32, numba kernels"),
        "ours_multi_numba": (numba(lambda: rf.fuse(*stack, rate=rate, params=default)),
                             SENSORS * n, f"rotorfusion fuse of ({SENSORS}, N, 3) stacks, "
                             "numba's parallel kernel (own block)"),
        "ours_update_loop_numba_cfunc": (numba(update_loop), nl,
                                         "rotorfusion RotorFilter.update, numba's step as the "
                                         "C callback (no C engine), same loop"),
        "ours_update_loop_numba": (update_loop_numba, nl,
                                   "rotorfusion RotorFilter.update without the C extension "
                                   "(numba's dispatcher), same loop"),
        "vqf_batch": (lambda: VQF(ts).updateBatch(g, a, m), n, "vqf VQF(Ts).updateBatch"),
        "vqf_offline": (lambda: offlineVQF(g, a, m, ts), n, "vqf offlineVQF"),
        "vqf_basic_batch": (lambda: BasicVQF(ts).updateBatch(g, a, m), n,
                            "vqf BasicVQF(Ts).updateBatch"),
        "vqf_update_loop": (vqf_loop, nl, "vqf VQF.update + getQuat9D, Python loop"),
        "imufusion_loop": (imufusion_loop, nl,
                           "imufusion Ahrs.update + get_quaternion, Python loop"),
        "ahrs_madgwick": (madgwick_loop, nmw,
                          f"ahrs Madgwick.updateMARG, Python loop ({nmw} samples)"),
    }


def measure(cases: dict[str, tuple[Callable[[], Any], int, str]], repeats: int,
            sustain_s: float = 0.0) -> dict[str, dict[str, Any]]:
    """Warm every case up, then time ``repeats`` rounds of all cases in turn (ns/sample).

    ``sustain_s``: before the rounds, run the cases in turn for that long (a busy machine).
    """
    for call, _, _ in cases.values():
        call()
    t_end = time.perf_counter() + sustain_s
    while time.perf_counter() < t_end:
        for call, _, _ in cases.values():
            call()
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, (call, samples, _) in cases.items():
            t0 = time.perf_counter()
            call()
            times[name].append((time.perf_counter() - t0) / samples * 1e9)
    return {name: {"description": cases[name][2], "samples": cases[name][1],
                   "ns_per_sample": times[name], "median": float(np.median(times[name])),
                   "min": float(np.min(times[name])), "max": float(np.max(times[name]))}
            for name in cases}


def measure_all(cases: dict[str, tuple[Callable[[], Any], int, str]], repeats: int
                ) -> dict[str, dict[str, Any]]:
    """All cases round-robin, except the sensor stack: timed against one sensor, sustained."""
    parallel = {"ours_multi", "ours_multi_numba"}
    out = measure({k: v for k, v in cases.items() if k not in parallel}, repeats)
    pair = measure({"ours_default": cases["ours_default"], "ours_multi": cases["ours_multi"],
                    "ours_multi_numba": cases["ours_multi_numba"]}, repeats, sustain_s=1.0)
    out["ours_multi"] = pair["ours_multi"]
    out["ours_multi_numba"] = pair["ours_multi_numba"]
    out["ours_default_beside_multi"] = dict(
        pair["ours_default"], description="rotorfusion fuse, FilterParams(), timed beside the "
        "sensor stack")
    return out


# --------------------------------------------------------------------------------- start-up

_STARTUP = textwrap.dedent("""
    import json, time
    t0 = time.perf_counter()
    import numpy as np
    import rotorfusion as rf
    t1 = time.perf_counter()
    rng = np.random.default_rng(0)
    n = 1000
    gyr = rng.normal(0.0, 0.1, (n, 3))
    acc = rng.normal(0.0, 0.1, (n, 3)) + [0.0, 0.0, 9.81]
    mag = rng.normal(0.0, 0.5, (n, 3)) + [20.0, 0.0, -40.0]
    rf.fuse(gyr, acc, mag, rate=100.0)
    t2 = time.perf_counter()
    rf.RotorFilter(rate=100.0).update(gyr[0], acc[0], mag[0])
    t3 = time.perf_counter()
    print(json.dumps({"import_s": t1 - t0, "import_and_fuse_s": t2 - t0,
                      "first_update_s": t3 - t2}))
""")


def _python(code: str, env: dict[str, str] | None = None, timeout: float = 900.0
            ) -> tuple[dict[str, Any], float]:
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=timeout, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1]), time.perf_counter() - t0


def startup(repeats: int, cold_repeats: int) -> dict[str, Any]:
    """Fresh-process start-up with a warm and with a cold numba cache, s (medians)."""
    _python(_STARTUP)  # fills the cache if it is not yet
    warm = [_python(_STARTUP) for _ in range(repeats)]
    out: dict[str, Any] = {
        "warm_import_s": float(np.median([r["import_s"] for r, _ in warm])),
        "warm_import_and_fuse_s": [r["import_and_fuse_s"] for r, _ in warm],
        "warm_process_s": [p for _, p in warm],
        "warm_first_update_s": float(np.median([r["first_update_s"] for r, _ in warm])),
    }
    cold = []
    for _ in range(cold_repeats):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(_python(_STARTUP, env=dict(os.environ, NUMBA_CACHE_DIR=cache)))
    out["cold_import_and_fuse_s"] = [r["import_and_fuse_s"] for r, _ in cold]
    out["cold_first_update_s"] = (float(np.median([r["first_update_s"] for r, _ in cold]))
                                  if cold else None)
    out["warm_median_s"] = float(np.median(out["warm_import_and_fuse_s"]))
    out["cold_median_s"] = (float(np.median(out["cold_import_and_fuse_s"])) if cold
                            else None)
    return out


# ----------------------------------------------------------------------------------- memory

_MEMORY = textwrap.dedent("""
    import json, resource, sys, tracemalloc
    import numpy as np
    import rotorfusion as rf
    n = int(sys.argv[1])
    rng = np.random.default_rng(0)
    small = rng.normal(size=(100, 3))
    rf.fuse(small, small + [0, 0, 9.81], small + [20, 0, -40], rate=100.0)  # load the kernels
    def rss():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize()
    rss0 = rss()
    # inputs built in place: no temporaries of their size
    gyr = rng.normal(0.0, 0.1, (n, 3))
    acc = rng.normal(0.0, 0.1, (n, 3)); acc[:, 2] += 9.81
    mag = rng.normal(0.0, 0.5, (n, 3)); mag[:, 0] += 20.0; mag[:, 2] -= 40.0
    rss1 = rss()
    tracemalloc.start()
    t0 = __import__("time").perf_counter()
    res = rf.fuse(gyr, acc, mag, rate=100.0)
    seconds = __import__("time").perf_counter() - t0
    current, peak = tracemalloc.get_traced_memory()
    blocks = len(tracemalloc.take_snapshot().traces)
    tracemalloc.stop()
    out_bytes = res.quat.nbytes + res.flags.nbytes + res.bias.nbytes + res.gate.nbytes
    print(json.dumps({"samples": n, "input_bytes": gyr.nbytes + acc.nbytes + mag.nbytes,
                      "output_bytes": out_bytes, "rss_before_inputs": rss0,
                      "rss_after_inputs": rss1,
                      "max_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
                      "tracemalloc_peak": peak, "tracemalloc_blocks_alive": blocks,
                      "fuse_seconds": seconds}))
""")


def memory(n: int = MEMORY_SAMPLES) -> dict[str, Any]:
    """Peak memory of an n-sample ``fuse`` in a fresh process (``/usr/bin/time -v``, rusage)."""
    cmd = [sys.executable, "-c", _MEMORY, str(n)]
    timer = Path("/usr/bin/time")
    if timer.is_file():
        cmd = [str(timer), "-v", *cmd]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=900)
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    for line in proc.stderr.splitlines():
        if "Maximum resident set size" in line:
            res["time_v_max_rss"] = int(line.split(":")[1]) * 1024
    arrays = res["input_bytes"] + res["output_bytes"]
    # what the call needs beyond the interpreter and the loaded kernels: the peak resident set
    # above the level before the inputs were made
    res["fuse_peak_bytes"] = res["max_rss"] - res["rss_before_inputs"]
    res["arrays_bytes"] = arrays
    res["ratio"] = res["fuse_peak_bytes"] / arrays
    res["tracemalloc_ratio"] = (res["input_bytes"] + res["tracemalloc_peak"]) / arrays
    return res


# ---------------------------------------------------------------------------------- float32


def float32_accuracy(trials: Sequence[Recording]) -> dict[str, Any]:
    """Mean BROAD RMSE over ``trials`` with the step in float32 and in float64, per preset."""
    out: dict[str, Any] = {}
    for label, params in (("default", rf.FilterParams()),
                          ("paper", rf.FilterParams.paper(tau=2.0))):
        per: dict[str, list[metrics.ErrorRmse]] = {"float64": [], "float32": []}
        worst = 0.0
        for rec in trials:
            q = {}
            for name, dtype in (("float64", np.float64), ("float32", np.float32)):
                arrays = [x.astype(dtype) for x in (rec.gyr, rec.acc, rec.mag)]
                q[name] = rf.fuse(*arrays, params=params, dtype=dtype, **rec.fuse_kwargs()).quat
                per[name].append(metrics.rmse(q[name].astype(np.float64), rec.ref_quat,
                                              rec.movement))
            diff = np.degrees(rf.quaternion.angle_between(q["float32"].astype(np.float64),
                                                          q["float64"]))
            worst = max(worst, float(np.nanmax(diff)))
        m64, m32 = metrics.mean_rmse(per["float64"]), metrics.mean_rmse(per["float32"])
        out[label] = {"float64_total_deg": m64.total_deg, "float32_total_deg": m32.total_deg,
                      "change_deg": abs(m32.total_deg - m64.total_deg),
                      "per_trial_float64": [r.total_deg for r in per["float64"]],
                      "per_trial_float32": [r.total_deg for r in per["float32"]],
                      "max_sample_difference_deg": worst}
    return out


# ---------------------------------------------------------------------------------- summary


def ratios(t: dict[str, dict[str, Any]]) -> dict[str, float]:
    med = {k: v["median"] for k, v in t.items()}
    return {
        "default_vs_vqf": med["vqf_batch"] / med["ours_default"],
        "paper_vs_vqf": med["vqf_batch"] / med["ours_paper"],
        "offline_vs_offlinevqf": med["vqf_offline"] / med["ours_offline"],
        "update_vs_imufusion": med["imufusion_loop"] / med["ours_update_loop"],
        "update_vs_vqf_loop": med["vqf_update_loop"] / med["ours_update_loop"],
        "update_numba_vs_imufusion": med["imufusion_loop"] / med["ours_update_loop_numba"],
        "multi_vs_single": med["ours_default"] / med["ours_multi"],
        "multi_vs_single_beside": med["ours_default_beside_multi"] / med["ours_multi"],
        "float32_vs_float64": med["ours_float32"] / med["ours_default"],
        "paper_float32_vs_float64": med["ours_paper_float32"] / med["ours_paper"],
        "default_vs_basicvqf": med["vqf_basic_batch"] / med["ours_default"],
        "default_vs_madgwick": med["ahrs_madgwick"] / med["ours_default"],
        "c_vs_numba_default": med["ours_default"] / med["ours_default_numba"],
        "c_vs_numba_paper": med["ours_paper"] / med["ours_paper_numba"],
        "c_vs_numba_float32": med["ours_float32"] / med["ours_float32_numba"],
        "c_vs_numba_update": med["ours_update_loop"] / med["ours_update_loop_numba_cfunc"],
        "c_vs_numba_multi": med["ours_multi"] / med["ours_multi_numba"],
    }


def targets(values: dict[str, float]) -> list[dict[str, Any]]:
    ops: dict[str, Callable[[float, float], bool]] = {
        ">=": lambda x, y: x >= y, "<=": lambda x, y: x <= y, "<": lambda x, y: x < y}
    return [{"key": key, "target": text, "value": values.get(key), "op": op, "threshold": thr,
             "met": (values.get(key) is not None and not math.isnan(values[key])
                     and ops[op](values[key], thr))}
            for key, text, op, thr in TARGETS]


def _fmt(x: float | None, digits: int = 1) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:,.{digits}f}"


def markdown(res: dict[str, Any]) -> str:
    info, t, r = res["machine"], res["throughput"], res["ratios"]
    vqf = t["vqf_batch"]["median"]
    lines = [
        "# Speed", "",
        f"`{res['command']}` — {info['date_utc']} UTC, commit `{info['git_commit']}`. "
        f"{info['cpu']} ({info['cpu_count']} CPUs), {info['platform']}, Python {info['python']}, "
        + ", ".join(f"{k} {v}" for k, v in info["packages"].items() if v) + ".", "",
        f"Trial `{res['trial']}` ({res['trial_samples']} samples at "
        f"{res['trial_rate']:.1f} Hz). {res['repeats']} rounds after a warm-up; every method "
        "runs once per round, in turn. Median and min–max over the rounds, ns per sample; the "
        "last column divides vqf's `updateBatch` median by the row's median. Load average "
        f"at the start and end: {res['load_start']} / {res['load_end']}. Memory: "
        f"{res.get('allocator', 'not recorded')}.", "",
        "| method | ns/sample (median) | min – max | vs `VQF.updateBatch` |",
        "|---|---:|---:|---:|",
    ]
    for row in t.values():
        lines.append(f"| {row['description']} | {_fmt(row['median'])} | {_fmt(row['min'])} – "
                     f"{_fmt(row['max'])} | {vqf / row['median']:.2f}× |")
    lines += ["", "Ratios (of medians): "
              + "; ".join(f"{k} {v:.2f}" for k, v in r.items()) + ".", "", "## Targets", "",
              "| target | measured | required | met |", "|---|---:|---:|:---:|"]
    for tg in res["targets"]:
        lines.append(f"| {tg['target']} | {_fmt(tg['value'], 3)} | {tg['op']} {tg['threshold']:g} "
                     f"| {'yes' if tg['met'] else '**no**'} |")
    s, mem, f32 = res["startup"], res["memory"], res["float32"]
    lines += ["", "## Start-up", "",
              f"`import rotorfusion` and a first `fuse` (1000 samples) in a fresh process: "
              f"{_fmt(s['warm_median_s'], 2)} s with numba's cache warm (median of "
              f"{len(s['warm_import_and_fuse_s'])}; the import alone {_fmt(s['warm_import_s'], 2)} s),"
              f" {_fmt(s['cold_median_s'], 1)} s with an empty cache (compilation of the kernels "
              f"a default `fuse` needs; median of {len(s['cold_import_and_fuse_s'])}). "
              f"A first `RotorFilter.update` after that: {_fmt(s['warm_first_update_s'], 2)} s "
              f"warm, {_fmt(s['cold_first_update_s'], 1)} s cold (its own build of the step, "
              "a C callback).", "",
              "## Memory", "",
              f"A {mem['samples']:,}-sample `fuse` (float64, with magnetometer) in a fresh process: "
              f"inputs {mem['input_bytes'] / 1e6:,.0f} MB, outputs (quat, flags, bias, gate) "
              f"{mem['output_bytes'] / 1e6:,.0f} MB. Peak resident set above the level before "
              f"the inputs were made: {mem['fuse_peak_bytes'] / 1e6:,.0f} MB = "
              f"{mem['ratio']:.2f}× input + output"
              + (f" (`/usr/bin/time -v`: {mem['time_v_max_rss'] / 1e6:,.0f} MB for the whole "
                 "process)" if "time_v_max_rss" in mem else "")
              + f". Python allocations during the call (tracemalloc): peak "
              f"{mem['tracemalloc_peak'] / 1e6:,.0f} MB, {mem['tracemalloc_blocks_alive']} blocks "
              f"alive afterwards — no per-sample Python objects. The call took "
              f"{mem['fuse_seconds']:.2f} s.", "",
              "## float32", "",
              "Mean total RMSE over the ten BROAD trials (rotorfusion.metrics), the whole step in "
              "float32 (`fuse(..., dtype=np.float32)`, float32 inputs) against float64:", "",
              "| preset | float64 ° | float32 ° | change ° | largest sample difference ° |",
              "|---|---:|---:|---:|---:|"]
    for label, row in f32.items():
        lines.append(f"| {label} | {row['float64_total_deg']:.4f} | {row['float32_total_deg']:.4f}"
                     f" | {row['change_deg']:.5f} | {row['max_sample_difference_deg']:.4f} |")
    lines.append("")
    return "\n".join(lines)


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def same_memory_for_all() -> str:
    """Let freed arrays stay in the heap for every method (see the module docstring); returns
    what was done, for the report."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        # M_TRIM_THRESHOLD (-1), M_MMAP_THRESHOLD (-3): 32 MiB is the largest mmap threshold
        # glibc takes; the trial's arrays are far below it
        ok = libc.mallopt(-1, 1 << 30) == 1 and libc.mallopt(-3, 32 << 20) == 1
    except (OSError, AttributeError):
        ok = False
    return ("glibc's mmap threshold 32 MiB and trim threshold 1 GiB: every method's arrays come "
            "from reused heap memory" if ok else "the allocator's thresholds could not be set "
            "(not glibc): methods may differ in page faults of fresh output arrays")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("broad_dir", nargs="?", type=Path, default=BROAD_DIR)
    ap.add_argument("--repeats", type=int, default=9, help="timed rounds (default 9, at least 5)")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-cache start-up runs")
    args = ap.parse_args(argv)
    if args.repeats < 5:
        ap.error("--repeats must be at least 5")
    if not args.broad_dir.is_dir():
        print(f"BROAD trials not found in {args.broad_dir}", file=sys.stderr)
        return 1
    t_start, load_start = time.perf_counter(), _load()
    memory_note = same_memory_for_all()
    trials = load_trials(args.broad_dir)
    rec = next(t for t in trials if t.name == TRIAL)
    thr = measure_all(timed_cases(rec), args.repeats)
    print("throughput done", file=sys.stderr)
    start = startup(repeats=5, cold_repeats=0 if args.no_cold else 3)
    print("start-up done", file=sys.stderr)
    mem = memory()
    print("memory done", file=sys.stderr)
    f32 = float32_accuracy(trials)
    r = ratios(thr)
    values = dict(r, float32_rmse_change_deg=f32["default"]["change_deg"],
                  startup_warm_s=start["warm_median_s"], memory_ratio=mem["ratio"])
    res = {
        "command": "python benchmarks/speed.py" + (f" --repeats {args.repeats}"
                                                    if args.repeats != 9 else ""),
        "machine": machine_info(), "trial": rec.name, "trial_samples": len(rec.gyr),
        "trial_rate": float(rec.rate), "repeats": args.repeats, "load_start": load_start,
        "load_end": _load(), "throughput": thr, "ratios": r, "startup": start, "memory": mem,
        "float32": f32, "targets": targets(values), "allocator": memory_note,
        "seconds_total": time.perf_counter() - t_start,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "speed.json").write_text(json.dumps(res, indent=2, default=_json_default) + "\n",
                                        encoding="utf-8")
    text = markdown(res)
    (RESULTS / "speed.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

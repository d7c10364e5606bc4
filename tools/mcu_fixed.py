"""``make mcu-fixed``: the fixed-point paper preset (``csrc/fixed/``) on an emulated Cortex-M3.

Run from the repository root (needs ``gcc``; for the chip ``arm-none-eabi-gcc``, newlib and
``qemu-system-arm``)::

    .venv/bin/python tools/mcu_fixed.py [--quick] [--no-write]

1. Accuracy (host): every BROAD developer trial quantised as an int16 IMU would give it
   (:data:`GYR_FS_DPS`, :data:`ACC_FS_G`, :data:`MAG_FS_UT` full scale), filtered by the
   fixed-point build (``mcu/host_fixed.c``) and by ``rotorfusion.fuse(...,
   params=FilterParams.paper())`` in float64 on the same counts times their LSB; the angle
   between the two per sample (mean, max) and both BROAD RMSEs against the optical reference.
2. The chip: ``mcu/harness.c`` (``-DHARNESS_FIXED``) + ``mcu/adapters/rfq.c`` built for QEMU's
   ``mps2-an385`` (Cortex-M3, ``-mfloat-abi=soft``), run on the excerpt of BROAD trial 02 that
   ``tools/mcu.py`` uses, every output word compared with the host build of the same sources
   (integers: must be identical), the instructions of each update counted in the steady state
   as ``tools/mcu.py`` counts them (:func:`mcu.qemu_count`), flash/RAM/stack against the
   harness without a filter. The same sources built with ``-mcpu=cortex-m0plus`` (sizes; and,
   run on QEMU's ``microbit``, a Cortex-M0 with the M0+'s instruction set, the instruction
   counts).

Writes ``benchmarks/results/mcu_fixed.md`` and ``mcu_fixed.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import mcu as M

ROOT = M.ROOT
FIXED = ROOT / "csrc" / "fixed"
BUILD = ROOT / "build" / "mcu_fixed"
#: the full scales assumed (an int16 IMU: ICM-20948-like; BROAD's gyro data lie on the
#: +-2000 deg/s lattice, 2000/32768 deg/s per count, as they are)
GYR_FS_DPS = 2000.0
ACC_FS_G = 16.0
MAG_FS_UT = 4900.0
G = 9.80665
GYR_LSB = GYR_FS_DPS / 32768.0 * math.pi / 180.0  # rad/s per count
ACC_LSB = ACC_FS_G * G / 32768.0  # m/s^2 per count
MAG_LSB = MAG_FS_UT / 32768.0  # uT per count
SCALE_DEFS = [f"-DRFQ_GYR_FS_DPS={GYR_FS_DPS!r}", f"-DRFQ_ACC_FS_G={ACC_FS_G!r}",
              f"-DRFQ_MAG_FS_UT={MAG_FS_UT!r}"]
M3_FLAGS = ["-mcpu=cortex-m3", "-mthumb", "-mfloat-abi=soft", *M.COMMON]
M0_FLAGS = ["-mcpu=cortex-m0plus", "-mthumb", "-mfloat-abi=soft", *M.COMMON]
QEMU_M3 = ["qemu-system-arm", "-M", "mps2-an385", "-cpu", "cortex-m3", *M.QEMU[5:]]
QEMU_M0 = ["qemu-system-arm", "-M", "microbit", *M.QEMU[5:]]
HOST_CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Wconversion",
               "-Wdouble-promotion", "-Werror"]
FRAMES = {"ENU": 0, "NED": 1, "NWU": 2}
#: the step's functions (the rest of rotorfusion_q.c is set-up: rfq_coefficients & co.)
STEP_FUNCTIONS = ("rfq_step_dt", "rfq_step", "rfq_output", "rfq_init", "triad", "gt_product",
                  "dcm_rotor", "isqrt_quake", "qmul")


def host_missing() -> str | None:
    return None if shutil.which("gcc") else "gcc is not installed"


def arm_missing() -> str | None:
    for tool in ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "qemu-system-arm",
                 "gcc"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed"
    if not M.BROAD.exists():
        return f"{M.BROAD} is missing"
    return None


def build_host(out: Path) -> Path:
    """The host program ``mcu/host_fixed.c`` (warnings are errors in the fixed-point file)."""
    out.mkdir(parents=True, exist_ok=True)
    inc = [f"-I{ROOT / 'csrc'}", f"-I{FIXED}"]
    objs = []
    for src, strict in ((ROOT / "mcu" / "host_fixed.c", True), (FIXED / "rotorfusion_q.c", True),
                        (ROOT / "csrc" / "rotorfusion.c", False)):
        obj = out / f"hostfixed_{src.stem}.o"
        M._run(["gcc", *(HOST_CFLAGS if strict else ["-std=c99", "-O2"]), *inc, "-c", src,
                "-o", obj])
        objs.append(obj)
    exe = out / "host_fixed"
    M._run(["gcc", *objs, "-lm", "-o", exe])
    return exe


def quantise(x: Any, lsb: float) -> np.ndarray:
    """Counts of an int16 sensor with this LSB: rounded, clipped to [-32768, 32767]."""
    return np.clip(np.rint(np.asarray(x, np.float64) / lsb), -32768, 32767).astype(np.int32)


def quantise_recording(gyr: Any, acc: Any, mag: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return quantise(gyr, GYR_LSB), quantise(acc, ACC_LSB), quantise(mag, MAG_LSB)


def run_host(exe: Path, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None, rate: float, *,
             dt_us: Any = None, frame: str = "ENU", tau: float = 2.0, alpha: float | None = None,
             stateful: bool = True, gap_s: float = math.inf, gyr_range_dps: float = math.inf,
             acc_range: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """The fixed-point build over counts ``gyr``, ``acc``, ``mag`` (N, 3) (``mag`` None:
    6-axis); ``dt_us`` (N,) per-sample steps in us (0: the nominal one). Returns the flags (N,)
    and the quaternions (N, 4) as float64 (NaN before initialisation)."""
    n = len(gyr)
    has_mag = mag is not None
    rows = np.zeros((n, 10), np.int32)
    rows[:, 0] = 0 if dt_us is None else np.asarray(dt_us, np.int64)
    rows[:, 1:4], rows[:, 4:7] = gyr, acc
    if mag is not None:
        rows[:, 7:10] = mag
    head = np.array([n, int(has_mag), FRAMES[frame], int(stateful)], np.int32).tobytes()
    par = np.array([rate, GYR_LSB, ACC_LSB, MAG_LSB, tau, -1.0 if alpha is None else alpha,
                    gap_s, gyr_range_dps, acc_range], np.float64).tobytes()
    res = subprocess.run([str(exe)], input=head + par + rows.tobytes(), capture_output=True,
                         check=False)
    if res.returncode != 0:
        raise RuntimeError(f"{exe} exited with {res.returncode}: {res.stderr[-500:]!r}")
    out = np.frombuffer(res.stdout, np.int32).reshape(n, 5)
    q = out[:, 1:].astype(np.float64) / 2.0**30
    q[(out[:, 0] & 16) != 0] = np.nan  # RF_FLAG_UNINITIALIZED
    return out[:, 0].copy(), q


def float_reference(gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None, rate: float | None,
                    *, timestamps: Any = None, frame: str = "ENU", **params: Any) -> Any:
    """``rotorfusion.fuse`` float64, paper preset (``params`` override it), on the counts
    times their LSB: the same inputs as the fixed-point build's."""
    import rotorfusion as rf

    p = rf.FilterParams.paper(**params)
    return rf.fuse(gyr * GYR_LSB, acc * ACC_LSB, None if mag is None else mag * MAG_LSB,
                   rate=rate, timestamps=timestamps, params=p, frame=frame)


def angle_deg(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle (deg) between orientations, per row (NaN where either is NaN)."""
    d = np.abs(np.sum(q1 * q2, axis=-1)) / (np.linalg.norm(q1, axis=-1)
                                            * np.linalg.norm(q2, axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(d, -1.0, 1.0)))


def accuracy(exe: Path, trials: list[Any]) -> dict[str, Any]:
    """Per trial: fixed vs float64 on the same quantised inputs, and both against the reference."""
    import rotorfusion as rf
    from rotorfusion import metrics

    out: dict[str, Any] = {}
    for rec in trials:
        g, a, m = quantise_recording(rec.gyr, rec.acc, rec.mag)
        flags, qf = run_host(exe, g, a, m, rec.rate)
        ref = float_reference(g, a, m, rec.rate)
        if not np.array_equal(flags, np.asarray(ref.flags)):
            raise RuntimeError(f"{rec.name}: the flags differ from the float build's")
        ang = angle_deg(qf, ref.quat)
        unq = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=rf.FilterParams.paper())

        def total(q: np.ndarray, rec: Any = rec) -> float:
            return float(metrics.rmse(q, rec.ref_quat, rec.movement).total_deg)

        out[rec.name] = {"samples": len(rec.gyr), "diff_mean_deg": float(np.nanmean(ang)),
                         "diff_max_deg": float(np.nanmax(ang)),
                         "diff_p99_deg": float(np.nanpercentile(ang, 99)),
                         "rmse_fixed_deg": total(qf), "rmse_float64_deg": total(ref.quat),
                         "rmse_float64_unquantised_deg": total(unq.quat),
                         "clipped_acc_samples": int(np.any(np.abs(a) >= 32767, axis=1).sum()),
                         "group": rec.meta.get("group", "")}
        print(rec.name, json.dumps(out[rec.name]))
    return out


def write_data(path: Path, gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray, rate: float,
               start: int) -> None:
    """The excerpt as int32 count arrays (the harness with -DHARNESS_FIXED)."""
    def arr(name: str, x: np.ndarray) -> str:
        rows = ",\n".join("    {" + ", ".join(str(int(v)) for v in r) + "}" for r in x)
        return f"static const int32_t {name}[NSAMPLES][3] = {{\n{rows}\n}};\n"

    n = len(gyr)
    path.write_text(f"/* BROAD trial 02, samples {start}..{start + n - 1}, int16 counts "
                    "(generated by tools/mcu_fixed.py) */\n"
                    f"#define NSAMPLES {n}\n#define RATE {float(rate)!r}f\n"
                    + arr("GYR", gyr) + arr("ACC", acc) + arr("MAG", mag))


def _function_sizes(elf: Path) -> dict[str, int]:
    sizes: dict[str, int] = {}
    for line in M._run(["arm-none-eabi-nm", "-S", "--size-sort", elf]).stdout.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tTwW":
            sizes[parts[3]] = int(parts[1], 16)
    return sizes


def chip(quick: bool) -> dict[str, Any]:
    """Build, run (bit for bit against the host), trace and size the Cortex-M3 (and M0+) build."""
    from rotorfusion.io.broad import load_broad

    rec = load_broad(M.BROAD)
    n_trace = M.STEADY_FROM + M.COUNTED
    sl = slice(M.START, M.START + n_trace)
    g, a, m = quantise_recording(rec.gyr[sl], rec.acc[sl], rec.mag[sl])
    data = BUILD / "data"
    obj = BUILD / "obj"
    for d in (data, obj):
        d.mkdir(parents=True, exist_ok=True)
    write_data(data / "data.h", g, a, m, rec.rate, M.START)
    inc = [ROOT / "csrc", FIXED]
    src = [ROOT / "mcu" / "adapters" / "rfq.c", FIXED / "rotorfusion_q.c", ROOT / "csrc" / "rotorfusion.c"]
    f = dict(src=src, inc=inc, defs=["-DHARNESS_FIXED", *SCALE_DEFS], cxx=False)
    none = dict(src=[ROOT / "mcu" / "adapters" / "none_fixed.c"], inc=[],
                defs=["-DHARNESS_FIXED"], cxx=False)
    out: dict[str, Any] = {"flags_m3": " ".join(M3_FLAGS), "flags_m0plus": " ".join(M0_FLAGS),
                           "excerpt": [M.START, n_trace], "steady": [M.STEADY_FROM, M.COUNTED],
                           "startup": [M.STARTUP_FROM, M.COUNTED], "rate_hz": float(rec.rate)}
    steady = range(M.STEADY_FROM, n_trace)
    for core, flags, qemu, link in (("m3", M3_FLAGS, QEMU_M3, None),
                                    ("m0plus", M0_FLAGS, QEMU_M0, ROOT / "mcu" / "link_microbit.ld")):
        elf = _build(f"rfq_{core}", f, data, obj, flags, link)
        base_elf = _build(f"none_{core}", none, data, obj, flags, link)
        base = M.size(base_elf)
        sz = M.size(elf)
        fsz = _function_sizes(elf)
        r: dict[str, Any] = {
            "flash_bytes": sz["text"] + sz["data"] - base["text"] - base["data"],
            "ram_bytes": sz["data"] + sz["bss"] - base["data"] - base["bss"],
            "step_code_bytes": sum(v for k, v in fsz.items() if k.split(".")[0] in STEP_FUNCTIONS),
            "functions": {k: v for k, v in fsz.items()
                          if k.split(".")[0] in STEP_FUNCTIONS or k.startswith("rfq_")
                          or k.startswith("__aeabi") or k.startswith("__")},
        }
        try:
            lines, stack = M.qemu_output(elf, qemu)
            _, base_stack = M.qemu_output(base_elf, qemu)
        except RuntimeError as exc:
            r["run"] = f"not run: {str(exc).splitlines()[0][:200]}"
            out[core] = r
            continue
        host = M.build_host(f"rfq_{core}", f, data, obj, ROOT / "mcu" / "harness.c")
        host_lines = M._run([host]).stdout.splitlines()
        same = sum(x == y for x, y in zip(lines, host_lines, strict=False))
        r.update({"samples": len(lines), "bit_equal_samples": same,
                  "bit_equal": same == len(lines) == len(host_lines) == n_trace,
                  "stack_bytes": stack - base_stack, "run": qemu[2]})
        if not quick or core == "m3":
            counts, pcs = M.qemu_count(elf, steady, qemu)
            r["instructions"] = M._stats(counts[M.STEADY_FROM:])
            r["instructions_startup"] = M._stats(counts[M.STARTUP_FROM:M.STARTUP_FROM + M.COUNTED])
            r["per_function"] = M.per_function(elf, pcs, len(steady))
            if core == "m3" and not quick:
                parts = dict(f, defs=[*f["defs"], "-DRFQ_INLINE=__attribute__((noinline))"])
                pelf = _build("rfq_m3_parts", parts, data, obj, flags, link)
                _, ppcs = M.qemu_count(pelf, steady, qemu)
                r["per_function_noinline"] = M.per_function(pelf, ppcs, len(steady))
        out[core] = r
        print(core, json.dumps({k: v for k, v in r.items() if k != "functions"}))
    # for comparison: the float paper preset (csrc/rotorfusion.c, -DRF_SPEC=RF_SPEC_PAPER) on
    # the same Cortex-M3, in software floating point
    fdata = BUILD / "data_float"
    fdata.mkdir(exist_ok=True)
    M.write_data(fdata / "data.h", rec, M.START, n_trace)
    ff = dict(src=[ROOT / "mcu" / "adapters" / "rf.c", ROOT / "csrc" / "rotorfusion.c"],
              inc=[ROOT / "csrc"], defs=["-DRF_PAPER", "-DRF_SPEC=RF_SPEC_PAPER"], cxx=False)
    fnone = dict(src=[ROOT / "mcu" / "adapters" / "none.c"], inc=[], defs=[], cxx=False)
    elf = M.build_arm("rf_paper_m3_soft", ff, fdata, obj, M3_FLAGS)
    base = M.size(M.build_arm("none_m3_soft", fnone, fdata, obj, M3_FLAGS))
    sz = M.size(elf)
    counts, _ = M.qemu_count(elf, (), QEMU_M3)
    out["m3_float_soft"] = {"flash_bytes": sz["text"] + sz["data"] - base["text"] - base["data"],
                            "ram_bytes": sz["data"] + sz["bss"] - base["data"] - base["bss"],
                            "instructions": M._stats(counts[M.STEADY_FROM:])}
    print("m3_float_soft", json.dumps(out["m3_float_soft"]))
    return out


def _build(name: str, f: dict[str, Any], data: Path, obj: Path, flags: list[str],
           link: Path | None) -> Path:
    if link is None:
        return M.build_arm(name, f, data, obj, flags)
    # the same as mcu.build_arm, with another linker script (the micro:bit's 16 kB of RAM)
    objs = []
    for src in [ROOT / "mcu" / "harness.c", ROOT / "mcu" / "startup.c", *f["src"]]:
        o = obj / f"{name}_{src.stem}.o"
        M._run(["arm-none-eabi-gcc", *flags, "-std=c99", *f["defs"], f"-I{data}",
                *[f"-I{i}" for i in f["inc"]], "-c", src, "-o", o])
        objs.append(o)
    elf = obj / f"{name}.elf"
    M._run(["arm-none-eabi-gcc", *flags, "-nostartfiles", "--specs=nano.specs", "-T", link,
            "-Wl,--gc-sections", *objs, "-lm", "-o", elf])
    return elf


def _float_comparison() -> str:
    """The float builds' figures on the Cortex-M4F, read from ``make mcu``'s mcu.json."""
    try:
        fl = json.loads((M.RESULTS / "mcu.json").read_text())["filters"]
        paper = fl["rotorfusion_paper"]["instructions"]["mean"]
        fusion = fl["fusion"]["instructions"]["mean"]
    except (OSError, KeyError, ValueError):
        return "(`make mcu` has not written `benchmarks/results/mcu.json`: no float figures.)"
    return ("For comparison (`benchmarks/results/mcu.md`, Cortex-M4F with its FPU, steady state): "
            f"the float paper preset {paper:,.0f} instructions per update "
            f"(`-DRF_SPEC=RF_SPEC_PAPER`), Fusion {fusion:,.0f}.")


def markdown(res: dict[str, Any]) -> str:
    acc, m3 = res["accuracy"], res["chip"].get("m3", {})
    m0 = res["chip"].get("m0plus", {})
    rows = list(acc.items())
    worst_mean = max(r["diff_mean_deg"] for _, r in rows)
    s0, n = res["chip"]["steady"]
    lines = [
        "# rotorfusion's fixed-point paper preset on a Cortex-M3 (QEMU mps2-an385)",
        "",
        "Written by `make mcu-fixed` (`tools/mcu_fixed.py`). The build: `csrc/fixed/"
        "rotorfusion_q.c` (int32/int64 only; `FilterParams.paper()` and nothing else; "
        "[docs/fixed-point.md](../../docs/fixed-point.md)). Inputs: raw int16 counts of an IMU "
        f"at ±{GYR_FS_DPS:g} °/s, ±{ACC_FS_G:g} g, ±{MAG_FS_UT:g} µT (BROAD's data quantised "
        "to those: rounded, clipped); output Q1.30.",
        "",
        "## Accuracy: fixed point against float64 on the same inputs (host builds, all samples)",
        "",
        "Float64: `rotorfusion.fuse(counts × LSB, params=FilterParams.paper())`. Difference: "
        "the angle between the two orientations, per sample. RMSE: BROAD's total error against "
        "the optical reference (`rotorfusion.metrics.rmse`, movement samples). The flags of "
        "every sample are equal to the float build's in every trial.",
        "",
        "| trial | samples | difference mean, ° | 99th percentile, ° | max, ° | RMSE fixed, ° | "
        "RMSE float64, ° | RMSE float64, unquantised inputs, ° |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in rows:
        lines.append(f"| {name} | {r['samples']:,} | {r['diff_mean_deg']:.2e} | "
                     f"{r['diff_p99_deg']:.2e} | {r['diff_max_deg']:.2e} | "
                     f"{r['rmse_fixed_deg']:.3f} | {r['rmse_float64_deg']:.3f} | "
                     f"{r['rmse_float64_unquantised_deg']:.3f} |")
    mean = {k: float(np.mean([r[k] for _, r in rows]))
            for k in ("rmse_fixed_deg", "rmse_float64_deg", "rmse_float64_unquantised_deg")}
    lines += [f"| **mean of {len(rows)}** | | | | | **{mean['rmse_fixed_deg']:.3f}** | "
              f"**{mean['rmse_float64_deg']:.3f}** | {mean['rmse_float64_unquantised_deg']:.3f} |",
              "", f"Target (issue 15): mean difference ≤ 0.1° per trial — "
              f"{'met' if worst_mean <= 0.1 else '**not met**'} (largest per-trial mean "
              f"{worst_mean:.2e}°).", ""]
    lines += ["## On the chip", "",
              f"Cortex-M3: `arm-none-eabi-gcc {res['chip']['flags_m3']} -std=c99`, newlib-nano, "
              "`--gc-sections`, QEMU `mps2-an385`. Instructions per update counted as `make mcu` "
              f"counts them (QEMU `-singlestep` trace, `filt_update` = `rfq_step` and the "
              f"adapter's call), the steady state: updates {s0:,}–{s0 + n - 1:,} of the excerpt of "
              f"BROAD trial 02 from sample {res['chip']['excerpt'][0]:,}. Flash/RAM: the firmware "
              "minus the same harness without a filter (so the set-up's software double "
              "arithmetic of `rfq_coefficients` is included); step code: the functions the step "
              "runs.", "",
              "| build | instructions / update, steady (mean, min–max) | start-up updates "
              f"{res['chip']['startup'][0]}–{res['chip']['startup'][0] + n - 1} | flash, B | "
              "step code, B | RAM static + stack, B | bit-equal to host |",
              "|---|---|---|---:|---:|---|---|"]
    for label, r in (("Cortex-M3, fixed point (paper preset)", m3),
                     ("Cortex-M0+ build, fixed point (run on QEMU `microbit`, a Cortex-M0)", m0)):
        if not r:
            continue
        ins = r.get("instructions")
        up = r.get("instructions_startup")
        txt = f"{ins['mean']:,.0f} ({ins['min']:,}–{ins['max']:,})" if ins else "–"
        utxt = f"{up['mean']:,.0f} ({up['min']:,}–{up['max']:,})" if up else "–"
        bits = ("yes" if r.get("bit_equal") else
                f"no ({r.get('bit_equal_samples')}/{r.get('samples')})") if "samples" in r \
            else r.get("run", "–")
        stack = r.get("stack_bytes")
        lines.append(f"| {label} | {txt} | {utxt} | {r['flash_bytes']:,} | "
                     f"{r['step_code_bytes']:,} | {r['ram_bytes']:,} + "
                     f"{'–' if stack is None else f'{stack:,}'} | {bits} |")
    soft = res["chip"].get("m3_float_soft")
    if soft:
        ins = soft["instructions"]
        lines.append(f"| Cortex-M3, the float paper preset (`csrc/rotorfusion.c`, "
                     f"`-DRF_SPEC=RF_SPEC_PAPER`) in software floating point | {ins['mean']:,.0f} "
                     f"({ins['min']:,}–{ins['max']:,}) | – | {soft['flash_bytes']:,} | – | "
                     f"{soft['ram_bytes']:,} + – | – |")
    lines += ["", _float_comparison(), ""]
    for label, key in (("not inlined", "per_function_noinline"), ("inlined", "per_function")):
        parts = m3.get(key)
        if parts:
            total = (f", `-DRFQ_INLINE=__attribute__((noinline))`: each helper counted with its "
                     f"call and return, total {sum(parts.values()):,.0f}"
                     if key.endswith("noinline") else "")
            lines += [f"Cortex-M3, instructions per steady-state update by function ({label}"
                      f"{total}):",
                      "", "| function | instructions / update |", "|---|---:|"]
            lines += [f"| `{k}` | {v:,.1f} |" for k, v in parts.items()]
            lines.append("")
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="no per-function trace, no M0 trace")
    ap.add_argument("--no-write", action="store_true", help="print, do not write results")
    ap.add_argument("--no-chip", action="store_true", help="the host accuracy only")
    args = ap.parse_args(argv)
    why = host_missing()
    if why:
        print(f"skipped: {why}")
        return 2
    sys.path.insert(0, str(ROOT / "src"))
    from rotorfusion.io.broad import load_broad

    trials = [load_broad(p) for p in sorted(M.BROAD_DIR.glob("*.hdf5"))]
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_host(Path(tmp))
        res: dict[str, Any] = {"scales": {"gyr_fs_dps": GYR_FS_DPS, "acc_fs_g": ACC_FS_G,
                                          "mag_fs_ut": MAG_FS_UT},
                               "accuracy": accuracy(exe, trials)}
    why = arm_missing()
    if args.no_chip or why:
        print(f"chip skipped: {why or '--no-chip'}")
        res["chip"] = {"steady": [M.STEADY_FROM, M.COUNTED], "excerpt": [M.START, 0],
                       "startup": [M.STARTUP_FROM, M.COUNTED], "flags_m3": " ".join(M3_FLAGS)}
    else:
        res["chip"] = chip(args.quick)
    if not args.no_write:
        M.RESULTS.mkdir(parents=True, exist_ok=True)
        (M.RESULTS / "mcu_fixed.json").write_text(json.dumps(res, indent=1) + "\n")
        (M.RESULTS / "mcu_fixed.md").write_text(markdown(res))
    ok = all(r["diff_mean_deg"] <= 0.1 for r in res["accuracy"].values())
    ok = ok and all(c.get("bit_equal", True) for k, c in res["chip"].items()
                    if isinstance(c, dict) and "samples" in c)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

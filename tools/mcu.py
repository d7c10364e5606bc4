"""``make mcu``: the generated C filter on an emulated Cortex-M4F, beside Fusion and vqf.

Run from the repository root (needs ``arm-none-eabi-gcc``, newlib and ``qemu-system-arm``;
Debian: ``gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm``)::

    .venv/bin/python tools/mcu.py [--samples N] [--quick] [--no-write]

For each filter (rotorfusion's defaults and paper preset from csrc/, Fusion's
``FusionAhrsUpdate`` from the imufusion 1.3.3 sdist, vqf's ``VQF::update`` and
``BasicVQF::update`` from the installed vqf package, VQF_SINGLE_PRECISION) it

1. extracts the peer's sources into ``build/mcu/`` (nothing of theirs is committed);
2. builds ``mcu/harness.c`` + the filter's adapter with the same compiler and flags
   (:data:`ARM_FLAGS`) for QEMU's ``mps2-an386`` board, runs it with semihosting on an excerpt
   of BROAD trial 02 embedded as a C array, and compares every output float with the host
   build of the same sources (:data:`HOST_FLAGS`) to the bit;
3. counts the instructions of each update exactly: a second run with ``-singlestep -d
   exec,nochain`` logs one line per executed instruction, and the lines between the markers
   ``marker_begin``/``marker_end`` around ``filt_update`` are counted (the update call itself,
   the adapter's call and return included: a few instructions);
4. measures flash and RAM with ``arm-none-eabi-size`` against the harness without a filter
   (text+data, data+bss), and the stack depth by painting the stack;
5. runs the host build over the whole trial and scores it with :mod:`rotorfusion.metrics`.

It writes ``benchmarks/results/mcu.md`` and ``mcu.json``.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
BUILD = ROOT / "build" / "mcu"
MCU = ROOT / "mcu"
BROAD_DIR = ROOT.parent / "shared" / "data" / "broad"
BROAD = BROAD_DIR / "02_undisturbed_slow_rotation_B.hdf5"
FUSION_TAR = ROOT.parent / "shared" / "peers" / "imufusion-1.3.3.tar.gz"
RESULTS = ROOT / "benchmarks" / "results"

COMMON = ["-O2", "-ffp-contract=off", "-fno-math-errno", "-DNDEBUG", "-ffunction-sections",
          "-fdata-sections"]
ARM_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", *COMMON]
HOST_FLAGS = [*COMMON]
QEMU = ["qemu-system-arm", "-M", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor",
        "none", "-serial", "none", "-semihosting-config", "enable=on,target=native"]
#: the excerpt: from this sample of trial 02 (in motion), and the samples traced
START = 20_000
TRACE_SAMPLES = 40
TRACE_FROM = 10  # counted from this traced sample on (the first ones initialise)


def tools_missing() -> str | None:
    """Why the MCU comparison cannot run here, or None."""
    for tool in ("arm-none-eabi-gcc", "arm-none-eabi-g++", "arm-none-eabi-size",
                 "qemu-system-arm", "gcc", "g++"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed"
    if not BROAD.exists():
        return f"{BROAD} is missing"
    return None


def _vqf_dir() -> Path | None:
    try:
        import vqf
    except ImportError:
        return None
    d = Path(vqf.__file__).parent / "cpp"
    return d if (d / "vqf.cpp").exists() else None


def filters(quick: bool) -> dict[str, dict[str, Any]]:
    """name -> sources, defines, compiler, description, output frame."""
    fusion = BUILD / "peers" / "Fusion"
    rf_src = [MCU / "adapters" / "rf.c", ROOT / "csrc" / "rotorfusion.c"]
    out: dict[str, dict[str, Any]] = {
        "rotorfusion_paper": dict(src=rf_src, inc=[ROOT / "csrc"],
                                  defs=["-DRF_PAPER", "-DRF_SPEC=RF_SPEC_PAPER"], cxx=False,
                                  frame="ENU", what="rotorfusion FilterParams.paper(tau=2), float, "
                                  "`-DRF_SPEC=RF_SPEC_PAPER`"),
        "rotorfusion_default": dict(src=rf_src, inc=[ROOT / "csrc"],
                                    defs=["-DRF_SPEC=RF_SPEC_DEFAULT"], cxx=False, frame="ENU",
                                    what="rotorfusion FilterParams(), float, "
                                    "`-DRF_SPEC=RF_SPEC_DEFAULT`"),
        "rotorfusion_paper_generic": dict(src=rf_src, inc=[ROOT / "csrc"], defs=["-DRF_PAPER"],
                                          cxx=False, frame="ENU",
                                          what="rotorfusion FilterParams.paper(tau=2), float, "
                                          "generic build"),
        "rotorfusion_default_generic": dict(src=rf_src, inc=[ROOT / "csrc"], defs=[], cxx=False,
                                            frame="ENU",
                                            what="rotorfusion FilterParams(), float, generic build"),
    }
    if FUSION_TAR.exists():
        out["fusion"] = dict(src=[MCU / "adapters" / "fusion.c",
                                  *[fusion / f"{n}.c" for n in ("FusionAhrs", "FusionCompass",
                                                                "FusionBias", "FusionConvention")]],
                             inc=[fusion], defs=[], cxx=False, frame="NWU",
                             what="Fusion 1.3.3 FusionAhrsUpdate, defaults")
    vq = BUILD / "peers" / "vqf"
    if _vqf_dir() is not None and not quick:
        out["basicvqf"] = dict(src=[MCU / "adapters" / "vqf_adapter.cpp", vq / "basicvqf.cpp"], inc=[vq],
                               defs=["-DBASIC", "-DVQF_SINGLE_PRECISION"], cxx=True, frame="ENU",
                               what="vqf BasicVQF::update, defaults, single precision")
        out["vqf"] = dict(src=[MCU / "adapters" / "vqf_adapter.cpp", vq / "vqf.cpp"], inc=[vq],
                          defs=["-DVQF_SINGLE_PRECISION"], cxx=True, frame="ENU",
                          what="vqf VQF::update, defaults, single precision")
    return out


def extract_peers() -> None:
    dest = BUILD / "peers"
    dest.mkdir(parents=True, exist_ok=True)
    if FUSION_TAR.exists() and not (dest / "Fusion").exists():
        with tarfile.open(FUSION_TAR) as tar:
            members = [m for m in tar.getmembers() if "/Fusion/" in m.name and m.isfile()]
            for m in members:
                m.name = "Fusion/" + Path(m.name).name
                tar.extract(m, dest, filter="data")
    vd = _vqf_dir()
    if vd is not None:
        (dest / "vqf").mkdir(exist_ok=True)
        for f in vd.glob("*.[ch]pp"):
            shutil.copy(f, dest / "vqf" / f.name)


def write_data(path: Path, rec: Any, start: int, n: int) -> None:
    def arr(name: str, x: np.ndarray) -> str:
        rows = ",\n".join("    {" + ", ".join(f"{float(v)!r}f" for v in r.astype(np.float32)) + "}"
                          for r in x)
        return f"static const float {name}[NSAMPLES][3] = {{\n{rows}\n}};\n"

    sl = slice(start, start + n)
    text = (f"/* BROAD trial 02, samples {start}..{start + n - 1} (generated by tools/mcu.py) */\n"
            f"#define NSAMPLES {n}\n#define RATE {float(rec.rate)!r}f\n"
            + arr("GYR", rec.gyr[sl]) + arr("ACC", rec.acc[sl]) + arr("MAG", rec.mag[sl]))
    path.write_text(text)


def _run(cmd: list[str], **kw: Any) -> subprocess.CompletedProcess[str]:
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, check=False, **kw)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed:\n{res.stderr[-3000:]}")
    return res


def build_arm(name: str, f: dict[str, Any], data_dir: Path, out: Path) -> Path:
    cc = "arm-none-eabi-g++" if f["cxx"] else "arm-none-eabi-gcc"
    objs = []
    for src in [MCU / "harness.c", MCU / "startup.c", *f["src"]]:
        is_cxx = src.suffix == ".cpp"
        comp = "arm-none-eabi-g++" if is_cxx else "arm-none-eabi-gcc"
        std = ["-std=c++11", "-fno-exceptions", "-fno-rtti"] if is_cxx else ["-std=c99"]
        obj = out / f"{name}_{src.stem}.o"
        _run([comp, *ARM_FLAGS, *std, *f["defs"], f"-I{data_dir}",
              *[f"-I{i}" for i in f["inc"]], "-c", src, "-o", obj])
        objs.append(obj)
    elf = out / f"{name}.elf"
    _run([cc, *ARM_FLAGS, "-nostartfiles", "--specs=nano.specs", "-T", MCU / "link.ld",
          "-Wl,--gc-sections", *objs, "-lm", "-o", elf])
    return elf


def build_host(name: str, f: dict[str, Any], data_dir: Path, out: Path, main: Path) -> Path:
    objs = []
    for src in [main, *f["src"]]:
        is_cxx = src.suffix == ".cpp"
        comp = "g++" if is_cxx else "gcc"
        std = ["-std=c++11"] if is_cxx else ["-std=c99"]
        obj = out / f"host_{main.stem}_{name}_{src.stem}.o"
        _run([comp, *HOST_FLAGS, *std, "-DHOST", *f["defs"], f"-I{data_dir}",
              *[f"-I{i}" for i in f["inc"]], "-c", src, "-o", obj])
        objs.append(obj)
    exe = out / f"host_{main.stem}_{name}"
    _run(["g++" if f["cxx"] else "gcc", *objs, "-lm", "-o", exe])
    return exe


def size(elf: Path) -> dict[str, int]:
    text, data, bss = map(int, _run(["arm-none-eabi-size", elf]).stdout.splitlines()[1].split()[:3])
    return {"text": text, "data": data, "bss": bss}


def symbol(elf: Path, name: str) -> int:
    for line in _run(["arm-none-eabi-nm", elf]).stdout.splitlines():
        parts = line.split()
        if parts[-1] == name:
            return int(parts[0], 16) & ~1
    raise RuntimeError(f"{name} not in {elf}")


def qemu_output(elf: Path) -> tuple[list[str], int]:
    res = _run([*QEMU, "-kernel", elf], timeout=600)
    lines = (res.stdout + res.stderr).splitlines()  # semihosting writes to QEMU's stderr
    stack = int(next(x for x in lines if x.startswith("stack ")).split()[1], 16)
    return [x for x in lines if re.fullmatch(r"([0-9a-f]{8} ){3}[0-9a-f]{8}", x)], stack


def functions(elf: Path) -> tuple[list[int], list[str]]:
    """Start addresses (sorted) and names of the ELF's functions."""
    rows = []
    for line in _run(["arm-none-eabi-nm", "-n", elf]).stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1] in "tTwW":
            rows.append((int(parts[0], 16) & ~1, parts[2]))
    rows.sort()
    return [a for a, _ in rows], [n for _, n in rows]


def qemu_count(elf: Path, trace: Path, skip: int = 0) -> tuple[list[int], dict[str, float]]:
    """Instructions between marker_begin and marker_end, per update (exact: -singlestep), and
    the mean instructions per update in each function (from the ``skip``-th update on)."""
    import bisect

    _run([*QEMU, "-kernel", elf, "-singlestep", "-d", "exec,nochain", "-D", trace], timeout=600)
    begin, end = symbol(elf, "marker_begin"), symbol(elf, "marker_end")
    addrs, names = functions(elf)
    counts, start = [], None
    per: dict[str, int] = {}
    window: dict[str, int] = {}
    pat = re.compile(r"Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/")
    with open(trace) as fh:
        for i, line in enumerate(ln for ln in fh if ln.startswith("Trace")):
            m = pat.match(line)
            if m is None:
                continue
            pc = int(m.group(1), 16)
            if pc == begin:
                start = i
                window = {}
            elif pc == end and start is not None:
                counts.append(i - start - 1)  # marker_begin's one instruction (bx lr) excluded
                start = None
                if len(counts) > skip:
                    for k, v in window.items():
                        per[k] = per.get(k, 0) + v
            elif start is not None:
                name = names[bisect.bisect_right(addrs, pc) - 1] if addrs and pc >= addrs[0] else "?"
                window[name] = window.get(name, 0) + 1
    trace.unlink()
    n = max(len(counts) - skip, 1)
    return counts, {k: v / n for k, v in sorted(per.items(), key=lambda kv: -kv[1])}


def accuracy(exe: Path, rec: Any, frame: str) -> dict[str, float]:
    from rotorfusion import metrics
    from rotorfusion.conventions import Frame, change_frame

    n = rec.gyr.shape[0]
    payload = (np.array([n], np.int32).tobytes() + np.float32(rec.rate).tobytes()
               + np.ascontiguousarray(np.stack([rec.gyr, rec.acc, rec.mag], 1),
                                      dtype=np.float32).tobytes())
    res = subprocess.run([str(exe)], input=payload, capture_output=True, check=True)
    q = np.frombuffer(res.stdout, dtype=np.float32).reshape(n, 4).astype(np.float64)
    q = change_frame(q, Frame.parse(frame), Frame.ENU)
    r = metrics.rmse(q, rec.ref_quat, rec.movement)
    return {k: float(v) for k, v in r.to_dict().items() if isinstance(v, (int, float))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=300, help="samples of the excerpt")
    ap.add_argument("--quick", action="store_true", help="rotorfusion and Fusion only")
    ap.add_argument("--no-write", action="store_true", help="print, do not write results")
    args = ap.parse_args(argv)
    why = tools_missing()
    if why:
        print(f"skipped: {why}")
        return 2
    from rotorfusion.io.broad import load_broad

    rec = load_broad(BROAD)
    trials = [load_broad(p) for p in sorted(BROAD_DIR.glob("*.hdf5"))]
    groups = list(dict.fromkeys(t.meta.get("group", "") for t in trials))
    BUILD.mkdir(parents=True, exist_ok=True)
    extract_peers()
    (BUILD / "run").mkdir(exist_ok=True)
    (BUILD / "trace").mkdir(exist_ok=True)
    write_data(BUILD / "run" / "data.h", rec, START, args.samples)
    write_data(BUILD / "trace" / "data.h", rec, START, TRACE_SAMPLES)
    out = BUILD / "obj"
    out.mkdir(exist_ok=True)
    none = dict(src=[MCU / "adapters" / "none.c"], inc=[], defs=[], cxx=False)
    base = size(build_arm("none", none, BUILD / "run", out))
    _, base_stack = qemu_output(build_arm("none", none, BUILD / "run", out))
    results: dict[str, Any] = {"flags": " ".join(ARM_FLAGS), "host_flags": " ".join(HOST_FLAGS),
                               "excerpt": [START, args.samples], "trials": len(trials),
                               "group_trials": {g: sum(t.meta.get("group") == g for t in trials)
                                                for g in groups},
                               "filters": {}}
    for name, f in filters(args.quick).items():
        elf = build_arm(name, f, BUILD / "run", out)
        mcu_lines, stack = qemu_output(elf)
        host = build_host(name, f, BUILD / "run", out, MCU / "harness.c")
        host_lines = _run([host]).stdout.splitlines()
        same = sum(a == b for a, b in zip(mcu_lines, host_lines, strict=False))
        counts, per_function = qemu_count(build_arm(name + "_trace", f, BUILD / "trace", out),
                                          BUILD / f"{name}.trace", skip=TRACE_FROM)
        counts = counts[TRACE_FROM:]
        # where the instructions go: the same build with the kernel functions not inlined
        # (each then costs its call and return too), per function and update
        parts = None
        if name.startswith("rotorfusion") and not args.quick:
            g = dict(f, defs=[*f["defs"], "-DRF_INLINE=__attribute__((noinline))"])
            parts = qemu_count(build_arm(name + "_parts", g, BUILD / "trace", out),
                               BUILD / f"{name}_parts.trace", skip=TRACE_FROM)[1]
        sz = size(elf)
        host_stream = build_host(name, f, BUILD / "run", out, MCU / "host_stream.c")
        acc = {t.name: accuracy(host_stream, t, f["frame"]) for t in trials}
        results["filters"][name] = {
            "what": f["what"], "samples": len(mcu_lines), "bit_equal_samples": same,
            "bit_equal": same == len(mcu_lines) == len(host_lines) == args.samples,
            "instructions": {"mean": float(np.mean(counts)), "min": int(min(counts)),
                             "max": int(max(counts)), "updates": len(counts)},
            "flash_bytes": sz["text"] + sz["data"] - base["text"] - base["data"],
            "ram_bytes": sz["data"] + sz["bss"] - base["data"] - base["bss"],
            "stack_bytes": stack - base_stack, "per_function": per_function,
            "per_function_noinline": parts, "broad_host": acc,
            "broad_mean": _mean(acc.values()),
            "broad_groups": {g: _mean(acc[t.name] for t in trials if t.meta.get("group") == g)
                             for g in groups},
        }
        print(name, json.dumps(results["filters"][name]))
    if not args.no_write:
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "mcu.json").write_text(json.dumps(results, indent=1) + "\n")
        (RESULTS / "mcu.md").write_text(markdown(results))
    return 0 if all(r["bit_equal"] for n, r in results["filters"].items()
                    if n.startswith("rotorfusion")) else 1


def _targets(fl: dict[str, Any], fusion: float | None) -> list[str]:
    """The instruction targets (issue 15): the paper preset under Fusion, the defaults at most
    twice Fusion, with where the instructions go when they are missed."""
    if not fusion or "rotorfusion_paper" not in fl or "rotorfusion_default" not in fl:
        return []
    paper, default = (fl[n]["instructions"]["mean"] for n in ("rotorfusion_paper",
                                                              "rotorfusion_default"))
    gp, gd = (fl.get(n, {}).get("instructions", {}).get("mean") for n in
              ("rotorfusion_paper_generic", "rotorfusion_default_generic"))

    def top(name: str, k: int) -> str:
        parts = fl[name].get("per_function_noinline") or {}
        rows = [(n, v) for n, v in parts.items() if n.startswith("rf_k_")][:k]
        return ", ".join(f"`{n.split('.')[0][5:]}` {v:,.0f}" for n, v in rows)

    lines = ["", "## Targets", "",
             "| target | measured | required | met |", "|---|---:|---:|:---:|",
             f"| paper preset (RF_SPEC build), instructions / update | {paper:,.0f} | < {fusion:,.0f} "
             f"(Fusion) | {'yes' if paper < fusion else '**no**'} |",
             f"| defaults (RF_SPEC build), instructions / update | {default:,.0f} | <= "
             f"{2 * fusion:,.0f} (2× Fusion) | {'yes' if default <= 2 * fusion else '**no**'} |", ""]
    if gp and gd:
        lines.append(f"The builds for the presets' switches execute {gp - paper:,.0f} (paper) and "
                     f"{gd - default:,.0f} (defaults) instructions per update fewer than the generic "
                     f"build ({gp:,.0f} and {gd:,.0f}), and need about half its flash.")
    if paper >= fusion or default > 2 * fusion:
        lines += ["",
                  "Not met: what is left is the kernel's arithmetic, not switch reads. By function "
                  "(not-inlined build, below; each figure includes its call overhead): paper "
                  f"preset {top('rotorfusion_paper', 5)}; defaults {top('rotorfusion_default', 6)}. "
                  "In the paper preset the step itself (validity checks of every sample — gap, "
                  "finite and in-range gyro and acc, acc and mag norms against their references "
                  "— the gyro rotor, the prediction, the blend and the renormalisation) and the "
                  "measured rotor (`triad_rotor`/`dcm_rotor`: two cross products and two "
                  "normalisations with the fast inverse square root) together exceed Fusion's "
                  "whole update; in the defaults the extensions alone (the split inclination/"
                  "heading corrections with their gates and start-up weights, the online "
                  "hard-iron fit, rest detection and the bias integral) are more than 2× "
                  "Fusion. Reaching the targets needs a cheaper kernel (fewer per-sample "
                  "checks in the paper preset, or a preset without the hard-iron fit), a "
                  "change of `filters/kernel.py`, not of the generator."]
    return lines


def _mean(results: Any) -> dict[str, float]:
    """Plain mean over trials of each RMSE (BROAD's average, as evaluation.Evaluation.mean)."""
    rows = list(results)
    keys = ("total_deg", "heading_deg", "inclination_deg")
    return {k: float(np.mean([r[k] for r in rows])) for k in keys}


def _bits(r: dict[str, Any]) -> str:
    return "yes" if r["bit_equal"] else f"no ({r['bit_equal_samples']}/{r['samples']})"


def markdown(res: dict[str, Any]) -> str:
    fl = res["filters"]
    fusion = fl.get("fusion", {}).get("instructions", {}).get("mean")
    lines = [
        "# rotorfusion on a Cortex-M4F (QEMU mps2-an386), beside Fusion and vqf",
        "",
        "Written by `make mcu` (`tools/mcu.py`). Every filter is built from its own sources with "
        "the same compiler and flags:",
        "",
        f"`arm-none-eabi-gcc {res['flags']}` (C: `-std=c99`; C++: `-std=c++11 -fno-exceptions "
        "-fno-rtti`), newlib-nano, `--gc-sections`. rotorfusion is built for its preset's "
        "switches (`-DRF_SPEC=RF_SPEC_PAPER` / `RF_SPEC_DEFAULT`: the switches are compile-time "
        "constants, the code of every feature the preset switches off is gone) and, for "
        "comparison, generic (the switches read from the coefficients: any configuration).",
        "",
        f"Instructions: executed per update (`filt_update`: the filter's update call and the "
        f"adapter's few instructions around it), counted exactly in QEMU's `-singlestep -d "
        f"exec,nochain` trace over {TRACE_SAMPLES - TRACE_FROM} updates of BROAD trial 02 from "
        f"sample {res['excerpt'][0] + TRACE_FROM} (after {TRACE_FROM} start-up updates). Flash: "
        "text+data of the firmware minus that of the same harness without a filter (libm and "
        "libgcc routines the filter pulls in included). RAM: its data+bss (the filter objects, "
        "static) and the stack depth beyond the harness's own (painted stack). Accuracy: the "
        f"host build (gcc, float, the same sources and flags but the CPU ones) over each of the "
        f"{res['trials']} BROAD developer trials in `/work/shared/data/broad/`, RMSE in degrees "
        "(`rotorfusion.metrics.rmse`), the plain mean over the trials (BROAD's average). "
        "`bit-equal`: every output float of the "
        f"{res['excerpt'][1]}-sample excerpt on the emulated chip equals the host build's.",
        "",
        f"| filter | instructions / update (mean, min–max) | vs Fusion | flash, B | RAM static + "
        f"stack, B | BROAD mean total RMSE ({res['trials']} trials), ° | heading / inclination, ° "
        "| bit-equal to host |",
        "|---|---|---:|---|---|---|---|---|",
    ]
    for r in fl.values():
        ins, acc = r["instructions"], r["broad_mean"]
        ratio = f"{ins['mean'] / fusion:.2f}×" if fusion else "–"
        lines.append(
            f"| {r['what']} | {ins['mean']:,.0f} ({ins['min']:,}–{ins['max']:,}) | {ratio} | "
            f"{r['flash_bytes']:,} | {r['ram_bytes']:,} + {r['stack_bytes']:,} | "
            f"{acc['total_deg']:.2f} | {acc['heading_deg']:.2f} / {acc['inclination_deg']:.2f} | "
            f"{_bits(r)} |")
    lines += _targets(fl, fusion)
    names = list(fl)
    groups = list(next(iter(fl.values()))["broad_groups"]) if fl else []
    lines += ["", "## Mean total RMSE (°) per BROAD group (host builds)", "",
              "| group | trials | " + " | ".join(fl[n]["what"].split(",")[0] + (
                  " (generic)" if n.endswith("_generic") else "") for n in names) + " |",
              "|---|---:|" + "---:|" * len(names)]
    for g in groups:
        lines.append(f"| {g} | {res['group_trials'][g]} | " + " | ".join(
            f"{fl[n]['broad_groups'][g]['total_deg']:.2f}" for n in names) + " |")
    lines += ["", "## Total RMSE (°) per trial (host builds)", "",
              "| trial | " + " | ".join(n for n in names) + " |", "|---|" + "---:|" * len(names)]
    for t in next(iter(fl.values()))["broad_host"] if fl else []:
        lines.append(f"| {t} | " + " | ".join(f"{fl[n]['broad_host'][t]['total_deg']:.2f}"
                                             for n in names) + " |")
    lines += ["", "## Where the instructions go", "",
              "Mean instructions per update in each function of the traced build (the kernel "
              "functions are inlined into `rf_step`; what remains apart are libm/libgcc routines "
              "and the adapter), and, in the second table, of the same build compiled "
              "with `-DRF_INLINE=__attribute__((noinline))` so that each kernel function of "
              "`csrc/rotorfusion.c` (`rf_k_*`, named after `kernel.py`'s functions) is counted "
              "on its own (its call, return and argument passing included: that build executes "
              "more instructions in all).", ""]
    for n, r in fl.items():
        if not n.startswith("rotorfusion") or n.endswith("_generic"):
            continue
        lines += [f"**{r['what']}**", "", "| function | instructions / update |", "|---|---:|"]
        lines += [f"| `{k}` | {v:,.1f} |" for k, v in r["per_function"].items()]
        if r.get("per_function_noinline"):
            parts = r["per_function_noinline"]
            lines += ["", f"not inlined (total {sum(parts.values()):,.0f}):", "",
                      "| function | instructions / update |", "|---|---:|"]
            lines += [f"| `{k}` | {v:,.1f} |" for k, v in parts.items()]
        lines.append("")
    return "\n".join(lines).rstrip("\n") + "\n"


if __name__ == "__main__":
    raise SystemExit(main())

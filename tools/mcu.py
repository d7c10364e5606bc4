"""``make mcu``: the generated C filter on an emulated Cortex-M4F, beside Fusion and vqf.

Run from the repository root (needs ``arm-none-eabi-gcc``, newlib and ``qemu-system-arm``;
Debian: ``gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm``)::

    .venv/bin/python tools/mcu.py [--samples N] [--steady-from N] [--quick] [--no-write]

For each filter (rotorfusion's defaults and paper preset from csrc/, Fusion's
``FusionAhrsUpdate`` from the imufusion 1.3.3 sdist, vqf's ``VQF::update`` and
``BasicVQF::update`` from the installed vqf package, VQF_SINGLE_PRECISION) it

1. extracts the peer's sources into ``build/mcu/`` (nothing of theirs is committed);
2. builds ``mcu/harness.c`` + the filter's adapter with the same compiler and flags
   (:data:`ARM_FLAGS`) for QEMU's ``mps2-an386`` board, runs it with semihosting on an excerpt
   of BROAD trial 02 embedded as a C array (by default the traced one, below), and compares
   every output float with the host build of the same sources (:data:`HOST_FLAGS`) to the bit;
3. counts the instructions of each update exactly: a second run with ``-singlestep -d
   exec,nochain`` logs one line per executed instruction into a named pipe, which
   :class:`TraceCounter` counts as QEMU writes it (nothing is stored: the log of vqf's 1,786
   updates is ~40 M lines, GBs), the lines between the markers ``marker_begin``/``marker_end``
   around ``filt_update`` (the update call itself, the adapter's call and return included: a
   few instructions). The figure reported is the *steady state*: the :data:`COUNTED` updates
   from update :data:`STEADY_FROM` on (5.25–6.25 s after a fresh start, for every filter alike: by
   then rotorfusion's defaults have ended their inclination and heading start-up means, at 2 s
   and 4 s, and taken their first magnetic reference, at 5 s; Fusion its 3-s initialisation
   ramp; vqf the averaged start of its low-pass filters, 3 s, and its first magnetic
   reference, 5 s). The :data:`COUNTED` start-up updates from :data:`STARTUP_FROM` on are
   reported apart, and the mean of every second of the run. The traces run two at a time
   beside the rest (vqf's takes about a minute);
4. measures flash and RAM with ``arm-none-eabi-size`` against the harness without a filter
   (text+data, data+bss), and the stack depth by painting the stack;
5. runs the host build over the whole trial and scores it with :mod:`rotorfusion.metrics`.

It writes ``benchmarks/results/mcu.md`` and ``mcu.json``.
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import fcntl
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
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
#: the excerpt: from this sample of trial 02 (in motion)
START = 20_000
#: the updates counted: COUNTED of them from update STEADY_FROM of the excerpt on (285.7 Hz:
#: 5.25 s after a fresh start, past every filter's start-up code), and, apart, the start-up
#: ones from STARTUP_FROM on. One second of updates, so that every periodic part of a filter
#: (rotorfusion's corrections at 50 Hz and hard-iron fit at 10 Hz) runs in them as often as
#: it does over a recording
STEADY_FROM = 1_500
STARTUP_FROM = 10
COUNTED = 286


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


def build_arm(name: str, f: dict[str, Any], data_dir: Path, out: Path,
              flags: list[str] | None = None) -> Path:
    """The harness + ``f``'s sources for the chip, with ``flags`` (default :data:`ARM_FLAGS`)."""
    flags = ARM_FLAGS if flags is None else flags
    cc = "arm-none-eabi-g++" if f["cxx"] else "arm-none-eabi-gcc"
    objs = []
    for src in [MCU / "harness.c", MCU / "startup.c", *f["src"]]:
        is_cxx = src.suffix == ".cpp"
        comp = "arm-none-eabi-g++" if is_cxx else "arm-none-eabi-gcc"
        std = ["-std=c++11", "-fno-exceptions", "-fno-rtti"] if is_cxx else ["-std=c99"]
        obj = out / f"{name}_{src.stem}.o"
        _run([comp, *flags, *std, *f["defs"], f"-I{data_dir}",
              *[f"-I{i}" for i in f["inc"]], "-c", src, "-o", obj])
        objs.append(obj)
    elf = out / f"{name}.elf"
    _run([cc, *flags, "-nostartfiles", "--specs=nano.specs", "-T", MCU / "link.ld",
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


def qemu_output(elf: Path, qemu: list[str] | None = None) -> tuple[list[str], int]:
    res = _run([*(QEMU if qemu is None else qemu), "-kernel", elf], timeout=600)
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


class TraceCounter:
    """Instructions per update in a QEMU ``-singlestep -d exec,nochain`` log, fed in chunks.

    Each ``Trace`` line of the log is one executed instruction (``Trace 0: <host> [<cs_base>/
    <pc>/<flags>/<cflags>] <symbol>``), unless the next line is QEMU's ``Stopped execution of TB
    chain before ...``: then that instruction was not executed (QEMU was asked to stop before
    it), and is logged again when it is. The instructions strictly between a ``marker_begin``
    line (its one instruction, ``bx lr``, excluded) and the next ``marker_end`` line are one
    update's. :attr:`counts` gets every update's count; the PCs of the updates whose index is
    in ``attribute`` are tallied in :attr:`pcs` (for the per-function tables). Only those
    windows are parsed line by line: the others are counted with ``bytes.count``, so that a log
    of tens of millions of lines is read as fast as QEMU writes it.
    """

    _BEGIN = b"] marker_begin\n"
    _END = b"] marker_end\n"
    _STOPPED = b"Stopped execution of TB chain before "
    _PC = re.compile(rb"\[[0-9a-f]{8}/([0-9a-f]{8})/")
    _STOPPED_PC = re.compile(rb"Stopped execution of TB chain before \S+ \[([0-9a-f]{8})\]")

    def __init__(self, begin: int, end: int, attribute: Iterable[int] = ()) -> None:
        self.begin, self.end = begin, end
        self.attribute = frozenset(attribute)
        self.counts: list[int] = []
        self.pcs: Counter[int] = Counter()
        self.lines = 0
        self.stopped = 0
        self._tail = b""
        self._open: int | None = None  # instructions of the open window so far; None: none open

    def feed(self, data: bytes) -> None:
        """Count the complete lines of ``self``'s tail + ``data`` but the last one (kept, so
        that every marker line counted is seen with the line after it)."""
        buf = self._tail + data
        last = buf.rfind(b"\n")
        cut = buf.rfind(b"\n", 0, last) + 1 if last >= 0 else 0
        self._tail = buf[cut:]
        if cut:
            self._chunk(buf, cut)

    def close(self) -> None:
        """Count what is left; raise if the log ends inside a line or an update."""
        buf, self._tail = self._tail, b""
        if buf and not buf.endswith(b"\n"):
            raise RuntimeError(f"the trace ends inside a line: {buf[-200:]!r}")
        self._chunk(buf, len(buf))
        if self._open is not None:
            raise RuntimeError("the trace ends inside an update")

    def _chunk(self, buf: bytes, stop: int) -> None:
        lines, stopped = buf.count(b"\n", 0, stop), buf.count(self._STOPPED, 0, stop)
        if buf.count(b"Trace ", 0, stop) + stopped != lines:
            raise RuntimeError("the trace has lines other than QEMU's exec log's")
        self.lines += lines
        self.stopped += stopped
        marks = sorted([(i, True) for i in _find_all(buf, self._BEGIN, stop)]
                       + [(i, False) for i in _find_all(buf, self._END, stop)])
        pos = 0  # where the open window's lines start in buf
        for at, is_begin in marks:
            nxt = at + len(self._BEGIN if is_begin else self._END)
            if buf.startswith(self._STOPPED, nxt):
                continue  # not executed: it comes again
            line = buf.rfind(b"\n", 0, at) + 1
            m = self._PC.search(buf, line, at + 1)
            if m is None or int(m.group(1), 16) != (self.begin if is_begin else self.end):
                raise RuntimeError(f"unexpected marker line {buf[line:nxt]!r}")
            if is_begin:
                if self._open is not None:
                    raise RuntimeError("marker_begin twice without marker_end")
                self._open, pos = 0, nxt
            else:
                if self._open is None:
                    raise RuntimeError("marker_end without marker_begin")
                self._window(buf, pos, line)
                self.counts.append(self._open)
                self._open = None
        if self._open is not None:
            self._window(buf, pos, stop)

    def _window(self, buf: bytes, lo: int, hi: int) -> None:
        assert self._open is not None
        stopped = buf.count(self._STOPPED, lo, hi)
        self._open += buf.count(b"\n", lo, hi) - 2 * stopped  # a Stopped line and its Trace
        if len(self.counts) in self.attribute:
            self.pcs.update(int(pc, 16) for pc in self._PC.findall(buf, lo, hi))
            if stopped:
                self.pcs.subtract(int(pc, 16) for pc in self._STOPPED_PC.findall(buf, lo, hi))


def _find_all(buf: bytes, sub: bytes, stop: int) -> list[int]:
    out, i = [], buf.find(sub, 0, stop)
    while i >= 0:
        out.append(i)
        i = buf.find(sub, i + 1, stop)
    return out


def per_function(elf: Path, pcs: Counter[int], updates: int) -> dict[str, float]:
    """Mean instructions per update in each function of ``elf``, from the tallied PCs."""
    addrs, names = functions(elf)
    per: dict[str, int] = {}
    for pc, n in pcs.items():
        name = names[bisect.bisect_right(addrs, pc) - 1] if addrs and pc >= addrs[0] else "?"
        per[name] = per.get(name, 0) + n
    return {k: v / max(updates, 1) for k, v in sorted(per.items(), key=lambda kv: -kv[1])}


def qemu_count(elf: Path, attribute: Iterable[int] = (),
               qemu: list[str] | None = None) -> tuple[list[int], Counter[int]]:
    """Instructions between marker_begin and marker_end of every update (exact: -singlestep),
    and the PCs executed in the updates listed in ``attribute``.

    QEMU writes its log into a named pipe that is counted as it comes (:class:`TraceCounter`).
    """
    counter = TraceCounter(symbol(elf, "marker_begin"), symbol(elf, "marker_end"), attribute)
    with tempfile.TemporaryDirectory(prefix="mcu-trace-") as tmp:
        fifo, err = Path(tmp) / "trace", Path(tmp) / "stderr"
        os.mkfifo(fifo)
        with open(err, "w") as fh:
            proc = subprocess.Popen([*(QEMU if qemu is None else qemu), "-kernel", str(elf),
                                     "-singlestep", "-d",
                                     "exec,nochain", "-D", str(fifo)],
                                    stdout=subprocess.DEVNULL, stderr=fh)

        def release() -> None:  # if QEMU ends (or is killed) before it opens the pipe
            try:
                proc.wait(timeout=1800)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            with contextlib.suppress(OSError):
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))

        threading.Thread(target=release, daemon=True).start()
        fd = os.open(fifo, os.O_RDONLY)
        try:
            try:  # a larger pipe: fewer, larger reads
                nap = fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, 1 << 20) >= 1 << 20
            except OSError:
                nap = False
            while data := os.read(fd, 1 << 20):
                counter.feed(data)
                if nap and len(data) < 1 << 19:
                    # QEMU writes (and flushes) each line on its own: let the pipe fill for
                    # 2 ms (~100 kB) rather than wake up for every line
                    time.sleep(0.002)
        finally:
            os.close(fd)
        if proc.wait() != 0:
            raise RuntimeError(f"QEMU trace of {elf} failed:\n{err.read_text()[-3000:]}")
    counter.close()
    return counter.counts, counter.pcs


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
    ap.add_argument("--samples", type=int, default=None,
                    help="samples of the excerpt checked bit for bit (default: those traced, "
                    f"--steady-from + {COUNTED})")
    ap.add_argument("--steady-from", type=int, default=STEADY_FROM,
                    help="the steady-state updates counted start at this update of the excerpt "
                    f"(default {STEADY_FROM}; the trace is this + {COUNTED} updates long)")
    ap.add_argument("--quick", action="store_true", help="rotorfusion and Fusion only")
    ap.add_argument("--no-write", action="store_true", help="print, do not write results")
    args = ap.parse_args(argv)
    why = tools_missing()
    if why:
        print(f"skipped: {why}")
        return 2
    results = measure(args.steady_from, args.samples, quick=args.quick)
    if not args.no_write:
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "mcu.json").write_text(json.dumps(results, indent=1) + "\n")
        (RESULTS / "mcu.md").write_text(markdown(results))
    return 0 if all(r["bit_equal"] for n, r in results["filters"].items()
                    if n.startswith("rotorfusion")) else 1


def _stats(counts: list[int]) -> dict[str, Any]:
    return {"mean": float(np.mean(counts)), "min": int(min(counts)), "max": int(max(counts)),
            "updates": len(counts)}


def measure(steady_from: int = STEADY_FROM, samples: int | None = None, *,
            quick: bool = False) -> dict[str, Any]:
    """Build, run, trace and score every filter; the results as ``mcu.json`` holds them."""
    from rotorfusion.io.broad import load_broad

    t0 = time.monotonic()
    n_trace = steady_from + COUNTED
    if steady_from < STARTUP_FROM + COUNTED:
        raise ValueError(f"steady_from must be at least {STARTUP_FROM + COUNTED}")
    samples = n_trace if samples is None else samples
    steady = range(steady_from, n_trace)
    rec = load_broad(BROAD)
    trials = [load_broad(p) for p in sorted(BROAD_DIR.glob("*.hdf5"))]
    groups = list(dict.fromkeys(t.meta.get("group", "") for t in trials))
    BUILD.mkdir(parents=True, exist_ok=True)
    extract_peers()
    (BUILD / "run").mkdir(exist_ok=True)
    (BUILD / "trace").mkdir(exist_ok=True)
    write_data(BUILD / "run" / "data.h", rec, START, samples)
    write_data(BUILD / "trace" / "data.h", rec, START, n_trace)
    out = BUILD / "obj"
    out.mkdir(exist_ok=True)
    none = dict(src=[MCU / "adapters" / "none.c"], inc=[], defs=[], cxx=False)
    base = size(build_arm("none", none, BUILD / "run", out))
    _, base_stack = qemu_output(build_arm("none", none, BUILD / "run", out))
    results: dict[str, Any] = {"flags": " ".join(ARM_FLAGS), "host_flags": " ".join(HOST_FLAGS),
                               "excerpt": [START, samples], "rate_hz": float(rec.rate),
                               "steady": [steady_from, COUNTED],
                               "startup": [STARTUP_FROM, COUNTED], "trials": len(trials),
                               "group_trials": {g: sum(t.meta.get("group") == g for t in trials)
                                                for g in groups},
                               "filters": {}}
    second = round(float(rec.rate))
    todo = filters(quick)
    elfs = {name: build_arm(name, f, BUILD / "run", out) for name, f in todo.items()}
    # the traced builds: the run's (when it is the traced excerpt), and, for rotorfusion, the
    # same with the kernel functions not inlined (each then costs its call and return too),
    # to see where the instructions go, per function and update
    traced = {name: elfs[name] if samples == n_trace
              else build_arm(name + "_trace", f, BUILD / "trace", out) for name, f in todo.items()}
    if not quick:
        for name, f in todo.items():
            if name.startswith("rotorfusion"):
                noinline = dict(f, defs=[*f["defs"], "-DRF_INLINE=__attribute__((noinline))"])
                traced[name + "_parts"] = build_arm(name + "_parts", noinline, BUILD / "trace",
                                                    out)
    # the traces run beside the rest, two at a time, the longest (vqf's, last) first
    with ThreadPoolExecutor(max_workers=2) as pool:
        trace = {k: pool.submit(qemu_count, e, steady) for k, e in reversed(traced.items())}
        for name, f in todo.items():
            t1 = time.monotonic()
            elf = elfs[name]
            mcu_lines, stack = qemu_output(elf)
            host = build_host(name, f, BUILD / "run", out, MCU / "harness.c")
            host_lines = _run([host]).stdout.splitlines()
            same = sum(a == b for a, b in zip(mcu_lines, host_lines, strict=False))
            sz = size(elf)
            host_stream = build_host(name, f, BUILD / "run", out, MCU / "host_stream.c")
            acc = {t.name: accuracy(host_stream, t, f["frame"]) for t in trials}
            counts, pcs = trace[name].result()
            if len(counts) != n_trace:
                raise RuntimeError(f"{name}: {len(counts)} updates traced, not {n_trace}")
            parts = None
            if name + "_parts" in trace:
                parts = per_function(traced[name + "_parts"], trace[name + "_parts"].result()[1],
                                     len(steady))
            results["filters"][name] = {
                "what": f["what"], "samples": len(mcu_lines), "bit_equal_samples": same,
                "bit_equal": same == len(mcu_lines) == len(host_lines) == samples,
                "instructions": _stats(counts[steady_from:]),
                "instructions_startup": _stats(counts[STARTUP_FROM:STARTUP_FROM + COUNTED]),
                # the mean of each second of the trace: where the start-up code stops
                "instructions_by_second": [float(np.mean(counts[i:i + second]))
                                           for i in range(0, n_trace, second)],
                "flash_bytes": sz["text"] + sz["data"] - base["text"] - base["data"],
                "ram_bytes": sz["data"] + sz["bss"] - base["data"] - base["bss"],
                "stack_bytes": stack - base_stack,
                "per_function": per_function(traced[name], pcs, len(steady)),
                "per_function_noinline": parts, "broad_host": acc,
                "broad_mean": _mean(acc.values()),
                "broad_groups": {g: _mean(acc[t.name] for t in trials if t.meta.get("group") == g)
                                 for g in groups},
            }
            print(name, f"{time.monotonic() - t1:.1f} s", json.dumps(results["filters"][name]))
    print(f"total {time.monotonic() - t0:.1f} s")
    return results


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
    if paper < fusion:
        lines += ["",
                  f"The paper preset's update is {fusion - paper:,.0f} instructions under Fusion's "
                  "in the steady state, with every bad-sample check kept: the usual sample passes "
                  "each sensor's checks in one test (a turn under 2 rad in the step implies a "
                  "finite gyro; |acc|, |mag| within 8× of their references imply finite, non-zero "
                  "readings; with a finite full scale |v|² below its square implies every "
                  "component below it), and only a sample that fails goes through them one by "
                  "one, with the same outcome. Fusion's own start-up (its first 3 s) is cheaper "
                  "than its steady state; see the start-up column."]
    ins = fl["rotorfusion_default"]["instructions"]
    lines += ["",
              "The defaults' updates are not all alike. The gyro prediction, the acc's "
              "earth-frame low-pass, rest detection and the sum of the fields run in every update "
              f"({ins['min']:,} instructions at the least); the corrections (both arcs, the gates "
              "and magnetic references, the bias in motion, the hard-iron fit's gyro frame) run "
              "once per 20 ms (`kernel.CORRECTION_PERIOD`), here in every fifth or sixth update, "
              "and the hard-iron fit takes a reading once per 100 ms in an update between two of "
              f"their runs, so that no update does both ({ins['max']:,} instructions at the most). "
              "The mean is over one second of updates, so "
              "each part runs in it as often as over a recording; a firmware's worst case is the "
              "maximum. "
              "During a start-up (the inclination's first 2 s, the heading's first 4 s) the "
              "corrections run in every update: the start-up column."]
    if default > 2 * fusion:
        lines += ["",
                  "Not met (defaults). By function (not-inlined build, below; each figure "
                  f"includes its call overhead): defaults {top('rotorfusion_default', 6)}; paper "
                  f"preset {top('rotorfusion_paper', 5)}. `python tools/mcu_lines.py NAME` (e.g. "
                  "`rotorfusion_default`) gives a build's instructions by source line."]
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
    start, rate = res["excerpt"][0], res["rate_hz"]
    (s0, n), (u0, _) = res["steady"], res["startup"]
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
        "adapter's few instructions around it), counted exactly, one by one, in QEMU's "
        "`-singlestep -d exec,nochain` log of a run over the excerpt of BROAD trial 02 that "
        f"starts at sample {start:,} with a freshly initialised filter (the log is read from a "
        "named pipe as QEMU writes it, and not stored). **The figure is the steady state**: "
        f"the {n} updates {s0:,}–{s0 + n - 1:,} of that run (samples {start + s0:,}–"
        f"{start + s0 + n - 1:,}, {s0 / rate:.2f}–{(s0 + n) / rate:.2f} s after the start at "
        f"{rate:.1f} Hz), counted alike for every filter. By then every filter's start-up code "
        "has run its course: rotorfusion's defaults average the inclination for their first "
        "2 s and the heading for 4 s, and take their first magnetic reference after 5 s; "
        "Fusion ramps its gain down over its first 3 s; vqf averages its low-pass filters' "
        "first 3 s and (`VQF`) takes its first magnetic reference after 5 s. (Still running "
        "then: vqf's floor of 1/N on its magnetic gain, until 9 s — one comparison and one "
        "division per update.) The start-up column counts updates "
        f"{u0}–{u0 + n - 1} (the first {u0} left out: one-off initialisation), where every "
        "filter is still starting; the table *Instructions per update, second by second*, below, "
        "shows where each filter's start-up ends. Flash: "
        "text+data of the firmware minus that of the same harness without a filter (libm and "
        "libgcc routines the filter pulls in included). RAM: its data+bss (the filter objects, "
        "static) and the stack depth beyond the harness's own (painted stack). Accuracy: the "
        f"host build (gcc, float, the same sources and flags but the CPU ones) over each of the "
        f"{res['trials']} BROAD developer trials in `/work/shared/data/broad/`, RMSE in degrees "
        "(`rotorfusion.metrics.rmse`), the plain mean over the trials (BROAD's average). "
        "`bit-equal`: every output float of the "
        f"{res['excerpt'][1]:,}-sample excerpt on the emulated chip equals the host build's.",
        "",
        f"| filter | instructions / update, steady state (updates {s0:,}–{s0 + n - 1:,}: mean, "
        f"min–max) | vs Fusion | start-up (updates {u0}–{u0 + n - 1}: mean, min–max) | flash, B "
        f"| RAM static + stack, B | BROAD mean total RMSE ({res['trials']} trials), ° | "
        "heading / inclination, ° | bit-equal to host |",
        "|---|---|---:|---|---|---|---|---|---|",
    ]
    for r in fl.values():
        ins, up, acc = r["instructions"], r["instructions_startup"], r["broad_mean"]
        ratio = f"{ins['mean'] / fusion:.2f}×" if fusion else "–"
        lines.append(
            f"| {r['what']} | {ins['mean']:,.0f} ({ins['min']:,}–{ins['max']:,}) | {ratio} | "
            f"{up['mean']:,.0f} ({up['min']:,}–{up['max']:,}) | "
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
    by_second = [r["instructions_by_second"] for r in fl.values()]
    if by_second:
        secs = max(map(len, by_second))
        total = s0 + n
        heads = [f"{i}–{min(i + 1, total / rate):.3g} s" for i in range(secs)]
        lines += ["", "## Instructions per update, second by second", "",
                  f"The mean over each second of the traced run ({round(rate)} updates; the "
                  f"last one ends with the steady-state updates, at update {total:,}): where "
                  "each filter's start-up code stops.", "",
                  "| filter | " + " | ".join(heads) + " |", "|---|" + "---:|" * secs]
        for r in fl.values():
            lines.append(f"| {r['what']} | " + " | ".join(
                f"{v:,.0f}" for v in r["instructions_by_second"]) + " |")
    lines += ["", "## Where the instructions go", "",
              f"Mean instructions per steady-state update (updates {s0:,}–{s0 + n - 1:,}) in "
              "each function of the traced build (the kernel "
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

"""The generated C on an emulated Cortex-M4F (QEMU mps2-an386): `make mcu` in short."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _mcu():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("mcu_tool", ROOT / "tools" / "mcu.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["mcu_tool"] = mod
    spec.loader.exec_module(mod)
    return mod


def _line(pc: int, sym: str) -> bytes:
    return b"Trace 0: 0x7f0000000100 [00800400/%08x/00000010/ff000201] %s\n" % (pc, sym.encode())


def _stopped(pc: int) -> bytes:
    return b"Stopped execution of TB chain before 0x7f0000000100 [%08x] f\n" % pc


def test_trace_counter_counts_between_the_markers_in_any_chunking():
    mcu = _mcu()
    rng = np.random.default_rng(7)
    begin, end = 0x40, 0x44
    log, want, pcs = [_line(0x188, "Reset_Handler")], [], {}
    for k in range(12):
        n = int(rng.integers(0, 40))
        log.append(_line(0x200, "main"))
        log.append(_line(begin, "marker_begin"))
        if k == 3:  # QEMU stopped before the marker: it is logged again
            log += [_stopped(begin), _line(begin, "marker_begin")]
        for i in range(n):
            pc = 0x300 + 2 * int(rng.integers(0, 5))
            log.append(_line(pc, "f"))
            if k == 5 and i == 2:  # an instruction not executed, then executed
                log += [_stopped(pc), _line(pc, "f")]
            if k >= 8:
                pcs[pc] = pcs.get(pc, 0) + 1
        log.append(_line(end, "marker_end"))
        if k == 7:
            log += [_stopped(end), _line(end, "marker_end")]
        want.append(n)
    data = b"".join(log)
    for trial in range(20):
        counter = mcu.TraceCounter(begin, end, attribute=range(8, 12))
        cuts = np.sort(rng.integers(0, len(data), size=int(rng.integers(0, 30))))
        for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True):
            counter.feed(data[a:b])
        counter.close()
        assert counter.counts == want, trial
        assert {k: v for k, v in counter.pcs.items() if v} == pcs
        assert counter.stopped == 3


def test_trace_counter_refuses_a_truncated_trace():
    mcu = _mcu()
    counter = mcu.TraceCounter(0x40, 0x44)
    counter.feed(_line(0x40, "marker_begin") + _line(0x300, "f"))
    with pytest.raises(RuntimeError, match="inside an update"):
        counter.close()


@pytest.mark.slow
def test_mcu_float_output_equals_the_host_build_to_the_bit_and_counts_exactly(tmp_path):
    mcu = _mcu()
    why = mcu.tools_missing()
    if why:
        pytest.skip(f"the MCU comparison needs the ARM toolchain and QEMU: {why}")
    # a short trace (the steady-state window right after the start-up one), rotorfusion and
    # Fusion only
    steady_from = mcu.STARTUP_FROM + mcu.COUNTED
    res = mcu.measure(steady_from, 400, quick=True)
    fl = res["filters"]
    assert {"rotorfusion_paper", "rotorfusion_default", "fusion"} <= set(fl)
    for name, r in fl.items():
        assert r["bit_equal"], name
        for key in ("instructions", "instructions_startup"):
            assert r[key]["updates"] == mcu.COUNTED
            assert 100 < r[key]["min"] <= r[key]["mean"] <= r[key]["max"] < 10_000, (name, key)
        per = sum(r["per_function"].values())
        assert per == pytest.approx(r["instructions"]["mean"]), name
    # the paper preset's count varies on these samples only where eq. (9) picks another column
    # of the matrix: z is the rotor's largest component from about the first second on (at
    # most 16 instructions more)
    paper = fl["rotorfusion_paper"]["instructions"]
    assert paper["max"] - paper["min"] <= 16, paper
    # the counts read from the pipe equal those of the same trace written to a file and read
    # line by line
    elf = mcu.BUILD / "obj" / "rotorfusion_default_trace.elf"
    counts, _ = mcu.qemu_count(elf)
    log = tmp_path / "trace.log"
    subprocess.run([*mcu.QEMU, "-kernel", str(elf), "-singlestep", "-d", "exec,nochain", "-D",
                    str(log)], check=True, capture_output=True, timeout=600)
    begin, end = mcu.symbol(elf, "marker_begin"), mcu.symbol(elf, "marker_end")
    pat = re.compile(r"Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/")
    want, start = [], None
    with open(log) as fh:
        for i, line in enumerate(ln for ln in fh if ln.startswith("Trace")):
            pc = int(pat.match(line).group(1), 16)
            if pc == begin:
                start = i
            elif pc == end and start is not None:
                want.append(i - start - 1)
                start = None
    assert len(counts) == steady_from + mcu.COUNTED
    assert counts == want

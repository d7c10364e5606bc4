"""Instructions per update by source line of one `make mcu` build, on the emulated Cortex-M4F.

Usage (after `make mcu` has the toolchain and peers in place)::

    .venv/bin/python tools/mcu_lines.py [rotorfusion_paper | rotorfusion_default | fusion | ...]

Builds the named filter of :func:`mcu.filters` with the same flags plus ``-g``, runs the
steady-state trace of `make mcu` (QEMU ``-singlestep -d exec,nochain``, updates
``STEADY_FROM`` … ``STEADY_FROM + 29``), counts every executed instruction by its address and
maps the addresses to source lines with ``arm-none-eabi-addr2line``. Prints the mean
instructions per update of each line, most first. With ``-O2`` inlining an instruction is
attributed to the line GCC's debug information gives it, so the split between lines of one
expression is approximate; the total is exact.
"""

from __future__ import annotations

import collections
import re
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mcu as M


def main(argv: list[str]) -> int:
    name = argv[0] if argv else "rotorfusion_paper"
    out = M.BUILD / "lines"
    out.mkdir(parents=True, exist_ok=True)
    M.extract_peers()
    from rotorfusion.io.broad import load_broad

    steady = M.STEADY_FROM
    window = 30
    M.write_data(out / "data.h", load_broad(M.BROAD), M.START, steady + window)
    filt = M.filters(False)[name]
    flags = list(M.ARM_FLAGS)
    M.ARM_FLAGS[:] = [*flags, "-g"]
    try:
        elf = M.build_arm(name + "_lines", filt, out, out)
    finally:
        M.ARM_FLAGS[:] = flags
    begin, end = M.symbol(elf, "marker_begin"), M.symbol(elf, "marker_end")
    trace = out / "trace.log"
    subprocess.run([*M.QEMU, "-kernel", str(elf), "-singlestep", "-d", "exec,nochain", "-D",
                    str(trace)], capture_output=True, timeout=1200, check=True)
    pat = re.compile(r"Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/")
    pcs: collections.Counter[int] = collections.Counter()
    inside, updates = False, 0
    with open(trace) as fh:
        for line in fh:
            m = pat.match(line)
            if m is None:
                continue
            pc = int(m.group(1), 16)
            if pc == begin:
                inside, updates = True, updates + 1
            elif pc == end:
                inside = False
            elif inside and steady < updates <= steady + window:
                pcs[pc] += 1
    trace.unlink()
    addrs = sorted(pcs)
    locs = subprocess.run(["arm-none-eabi-addr2line", "-e", str(elf), *map(hex, addrs)],
                          capture_output=True, text=True, check=True).stdout.splitlines()
    per: collections.Counter[str] = collections.Counter()
    for a, loc in zip(addrs, locs, strict=True):
        per[loc.split(" ")[0]] += pcs[a]
    print(f"{name}: {sum(per.values()) / window:.1f} instructions per update "
          f"(updates {steady}–{steady + window - 1})")
    sources: dict[str, list[str]] = {}
    for loc, count in per.most_common():
        path, _, line_no = loc.rpartition(":")
        text = ""
        if path and line_no.isdigit():
            try:
                text = sources.setdefault(path, Path(path).read_text().splitlines())[int(line_no) - 1]
            except (OSError, IndexError):
                text = ""
        print(f"{count / window:7.1f}  {Path(path).name}:{line_no}  {text.strip()[:100]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

"""Instructions per update by source line of one `make mcu` build, on the emulated Cortex-M4F.

Usage (after `make mcu` has the toolchain and peers in place)::

    .venv/bin/python tools/mcu_lines.py [rotorfusion_paper | rotorfusion_default | fusion | ...]

Builds the named filter of :func:`mcu.filters` with the same flags plus ``-g``, runs the
steady-state trace of `make mcu` (:func:`mcu.qemu_count`: QEMU ``-singlestep -d exec,nochain``,
updates ``STEADY_FROM`` … ``STEADY_FROM + COUNTED − 1``), counts every executed instruction by its address and
maps the addresses to source lines with ``arm-none-eabi-addr2line``. Prints the mean
instructions per update of each line, most first. With ``-O2`` inlining an instruction is
attributed to the line GCC's debug information gives it, so the split between lines of one
expression is approximate; the total is exact.
"""

from __future__ import annotations

import collections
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

    steady = range(M.STEADY_FROM, M.STEADY_FROM + M.COUNTED)
    M.write_data(out / "data.h", load_broad(M.BROAD), M.START, steady.stop)
    filt = M.filters(False)[name]
    flags = list(M.ARM_FLAGS)
    M.ARM_FLAGS[:] = [*flags, "-g"]
    try:
        elf = M.build_arm(name + "_lines", filt, out, out)
    finally:
        M.ARM_FLAGS[:] = flags
    _, pcs = M.qemu_count(elf, steady)  # (the trace and its update windows as `make mcu` counts)
    addrs = sorted(pcs)
    locs = subprocess.run(["arm-none-eabi-addr2line", "-e", str(elf), *map(hex, addrs)],
                          capture_output=True, text=True, check=True).stdout.splitlines()
    per: collections.Counter[str] = collections.Counter()
    for a, loc in zip(addrs, locs, strict=True):
        per[loc.split(" ")[0]] += pcs[a]
    window = len(steady)
    print(f"{name}: {sum(per.values()) / window:.1f} instructions per update "
          f"(updates {steady.start}–{steady.stop - 1})")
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

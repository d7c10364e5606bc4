"""Files at the speed of the filter: ``rotorfusion run`` of a 1 M-row CSV and Parquet file, end to
end, beside ``pyarrow.csv.read_csv`` (and ``pandas.read_csv`` when pandas is installed) of the same
file; peak memory; a chunked (bounded-memory) run of a large file; batch throughput, 1 vs 2 workers.

    python benchmarks/io.py [--rows 1000000] [--big-rows 20000000] [--files 40]

Writes benchmarks/results/io.md. Every command runs in a fresh subprocess (so the times include
start-up and, for the peak memory, everything the process held); each time is the best of
``--repeat`` runs.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "io.md"
NAMES = ["time", *(f"{s}_{a}" for s in ("gyr", "acc", "mag") for a in "xyz")]
RATE = 100.0


def make_recording(n: int, seed: int = 1) -> np.ndarray:
    """(n, 10): time, gyr, acc, mag of a simulated random motion (tiled beyond 10⁶ rows)."""
    import rotorfusion as rf

    block = min(n, 1_000_000)
    q = rf.simulate.random_motion(block / RATE, RATE, seed=seed)[:block]
    sim = rf.simulate.imu_from_trajectory(q, RATE, seed=seed)
    one = np.column_stack([np.zeros(block), sim.gyr, sim.acc, sim.mag])
    data = np.tile(one, (-(-n // block), 1))[:n]
    data[:, 0] = np.arange(n) / RATE
    return data


def write_inputs(data: np.ndarray, csv_path: Path, pq_path: Path | None) -> None:
    """A logger-like CSV (2 decimals of time, 6 of the sensors) and, optionally, Parquet."""
    import pyarrow as pa
    import pyarrow.csv as pc
    import pyarrow.parquet as pq

    rounded = np.column_stack([np.round(data[:, 0], 2), np.round(data[:, 1:], 6)])
    with open(csv_path, "wb") as f:
        f.write((",".join(NAMES) + "\n").encode())
        for lo in range(0, len(rounded), 1_000_000):
            part = rounded[lo:lo + 1_000_000]
            pc.write_csv(pa.table({k: part[:, i] for i, k in enumerate(NAMES)}), f,
                         write_options=pc.WriteOptions(include_header=False, quoting_style="none"))
    if pq_path is not None:
        pq.write_table(pa.table({k: rounded[:, i] for i, k in enumerate(NAMES)}), pq_path)


def timed(cmd: list[str], repeat: int) -> tuple[float, float]:
    """(best wall time s, peak RSS MB of the slowest-memory run) of a command in a subprocess."""
    best, peak = float("inf"), 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.run(["/usr/bin/time", "-f", "%M", *cmd], capture_output=True, text=True,
                              check=False)
        dt = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
        best = min(best, dt)
        peak = max(peak, int(proc.stderr.strip().splitlines()[-1]) / 1024)
    return best, peak


def py(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--big-rows", type=int, default=0, help="also run a chunked file this long")
    ap.add_argument("--files", type=int, default=40, help="recordings in the batch throughput runs")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    exe = str(Path(sys.executable).with_name("rotorfusion"))
    work = Path(tempfile.mkdtemp(prefix="rf-io-"))
    lines: list[str] = []
    try:
        n = args.rows
        data = make_recording(n)
        csv_path, pq_path = work / "imu.csv", work / "imu.parquet"
        write_inputs(data, csv_path, pq_path)
        mb = csv_path.stat().st_size / 1e6
        in_mb = n * 10 * 8 / 1e6
        out_mb = n * (5 * 8 + 1 + 2) / 1e6  # time, q (float64), valid, flags
        base_t, base_rss = timed(py("import rotorfusion, pyarrow.csv, pyarrow.parquet; "
                                    "rotorfusion.fuse([[0,0,0]]*2, [[0,0,1]]*2, rate=100.0)"), args.repeat)
        rows_md = []

        def row(what: str, cmd: list[str]) -> tuple[float, float]:
            t, rss = timed(cmd, args.repeat)
            rows_md.append(f"| {what} | {t:.2f} | {rss:.0f} | {rss - base_rss:.0f} |")
            print(rows_md[-1], flush=True)
            return t, rss

        row("`python -c 'import rotorfusion'` + a 2-sample fuse (start-up, baseline)",
            py("import rotorfusion, pyarrow.csv, pyarrow.parquet; "
               "rotorfusion.fuse([[0,0,0]]*2, [[0,0,1]]*2, rate=100.0)"))
        row("`pyarrow.csv.read_csv` of the CSV",
            py(f"import pyarrow.csv as c; c.read_csv({str(csv_path)!r})"))
        try:
            import pandas  # noqa: F401

            row("`pandas.read_csv` of the CSV", py(f"import pandas; pandas.read_csv({str(csv_path)!r})"))
            pandas_note = ""
        except ModuleNotFoundError:
            pandas_note = "pandas is not installed here: no `pandas.read_csv` row.\n"
        t_csv, _ = row("**`rotorfusion run imu.csv -o out.csv`**", [exe, "run", str(csv_path), "-o",
                                                                   str(work / "o.csv"), "-q"])
        row("`rotorfusion run imu.csv -o out.parquet`", [exe, "run", str(csv_path), "-o",
                                                        str(work / "o.parquet"), "-q"])
        t_pq, _ = row("**`rotorfusion run imu.parquet -o out.parquet`**",
                      [exe, "run", str(pq_path), "-o", str(work / "o2.parquet"), "-q"])
        row("`rotorfusion run imu.parquet -o out.csv`", [exe, "run", str(pq_path), "-o",
                                                        str(work / "o2.csv"), "-q"])
        row("`rotorfusion run imu.csv -o out.csv --chunk-rows 100000` (bounded memory)",
            [exe, "run", str(csv_path), "-o", str(work / "o3.csv"), "-q", "--chunk-rows", "100000"])
        same = (work / "o.csv").read_bytes() == (work / "o3.csv").read_bytes()
        lines += [
            "# Files at the speed of the filter",
            "",
            f"Generated by `python benchmarks/io.py --rows {n} --big-rows {args.big_rows} "
            f"--files {args.files}` on {platform.node() or 'this machine'} ({os.cpu_count()} cores, "
            f"shared), Python {platform.python_version()}; best of {args.repeat} runs, each a fresh "
            "process (start-up included).",
            "",
            f"Input: {n:,} rows × 10 columns (time, gyr, acc, mag), CSV {mb:.0f} MB; arrays in memory "
            f"{in_mb:.0f} MB in, {out_mb:.0f} MB out (2× = {2 * (in_mb + out_mb):.0f} MB). "
            f"Peak RSS is the whole process; 'above start-up' subtracts the start-up row "
            f"({base_rss:.0f} MB: Python, numpy, numba, pyarrow).",
            "",
            "| command | seconds | peak RSS MB | above start-up MB |",
            "|---|---:|---:|---:|",
            *rows_md,
            "",
            pandas_note,
            f"Targets: run of the CSV ≤ 1.5 s: **{t_csv:.2f} s**; run of the Parquet file ≤ 0.5 s: "
            f"**{t_pq:.2f} s** (start-up alone {base_t:.2f} s). The chunked CSV output is "
            f"{'byte-identical to' if same else 'DIFFERENT from'} the one-pass output.",
            "",
        ]
        if args.big_rows:
            big = work / "big.csv"
            write_inputs(make_recording(args.big_rows), big, None)
            t_big, rss_big = timed([exe, "run", str(big), "-o", str(work / "big_o.parquet"), "-q"], 1)
            lines += [
                "## A large recording in bounded memory",
                "",
                f"`rotorfusion run big.csv -o big_o.parquet`: {args.big_rows:,} rows "
                f"({big.stat().st_size / 1e9:.1f} GB CSV; inputs over 20 M rows are streamed in chunks "
                f"of 10⁶ rows, the filter state carried): **{t_big:.1f} s** "
                f"({args.big_rows / t_big / 1e6:.2f} M rows/s), peak RSS **{rss_big:.0f} MB** (the "
                f"arrays of one pass would be {args.big_rows * 123 / 1e9:.1f} GB).",
                "",
            ]
            big.unlink()
        # batch throughput
        folder = work / "cohort"
        folder.mkdir()
        per = 360_000  # an hour at 100 Hz
        rec = make_recording(per, seed=2)
        write_inputs(rec, folder / "p000.csv", None)
        for i in range(1, args.files):
            shutil.copy(folder / "p000.csv", folder / f"p{i:03d}.csv")
        bt = []
        for jobs in (1, 2):
            out = work / f"batch{jobs}"
            t, _ = timed([exe, "batch", str(folder), "--out-dir", str(out), "-q", "-j", str(jobs)], 1)
            bt.append(f"| {jobs} | {t:.1f} | {args.files / t:.2f} | {args.files * per / t / 1e6:.2f} |")
            print(bt[-1], flush=True)
            shutil.rmtree(out)
        t2 = float(bt[-1].split("|")[2])
        study_rows = 100 * 7 * 86400 * 100
        lines += [
            "## Batch throughput",
            "",
            f"`rotorfusion batch cohort/ --out-dir OUT -j N`: {args.files} recordings of one hour at "
            f"100 Hz ({per:,} rows, {(folder / 'p000.csv').stat().st_size / 1e6:.0f} MB CSV each), "
            "CSV out; wall time including the start of the Dask LocalCluster for N = 2.",
            "",
            "| workers | seconds | recordings/s | M rows/s |",
            "|---:|---:|---:|---:|",
            *bt,
            "",
            f"A study of 100 participants × 7 days × 100 Hz is 100 × 7 × 86,400 × 100 = "
            f"{study_rows / 1e9:.2f} × 10⁹ rows; at the 2-worker rate here "
            f"({args.files * per / t2 / 1e6:.2f} M rows/s) that is "
            f"{study_rows / (args.files * per / t2) / 3600:.1f} h on this 2-core machine, and about "
            f"1/k of it on a cluster of k such machines (each file is independent).",
            "",
        ]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    RESULTS.write_text("\n".join(lines))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()

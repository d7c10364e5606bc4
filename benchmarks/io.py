"""Files at the speed of the filter: ``rotorfusion run`` of a 1 M-row CSV and Parquet file, end to
end, beside ``pyarrow.csv.read_csv`` (and ``pandas.read_csv`` when pandas is installed) of the same
file; peak memory; a chunked (bounded-memory) run of a large file; batch throughput, 1 vs 2 workers.

    python benchmarks/io.py [--rows 1000000] [--big-rows 20000000] [--files 40]
                            [--flat-rows 1000000,10000000,30000000 [--flat-formats csv,parquet]]

Writes benchmarks/results/io.md. Every command runs in a fresh subprocess (so the times include
start-up and, for the peak memory, everything the process held); each time is the median of
``--repeat`` runs, the commands run in turn.
"""

from __future__ import annotations

import argparse
import compileall
import importlib.util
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


def write_stream(path: Path, n: int) -> None:
    """A long recording written 10⁶ rows at a time (never whole in memory): one simulated million
    rows repeated, the time advancing throughout. CSV or Parquet by the suffix."""
    import pyarrow as pa
    import pyarrow.csv as pc
    import pyarrow.parquet as pq

    block = make_recording(min(n, 1_000_000))
    sensors = np.round(block[:, 1:], 6)
    writer = None
    with open(path, "wb") as f:
        if path.suffix == ".csv":
            f.write((",".join(NAMES) + "\n").encode())
        for lo in range(0, n, len(block)):
            k = min(len(block), n - lo)
            t = np.round((lo + np.arange(k)) / RATE, 2)
            table = pa.table({"time": t, **{NAMES[i + 1]: sensors[:k, i] for i in range(9)}})
            if path.suffix == ".csv":
                pc.write_csv(table, f, write_options=pc.WriteOptions(include_header=False,
                                                                     quoting_style="none"))
            else:
                if writer is None:
                    writer = pq.ParquetWriter(f, table.schema)
                writer.write_table(table)
        if writer is not None:
            writer.close()


def flat_memory(exe: str, work: Path, sizes: list[int], formats: list[str], chunk: int) -> list[str]:
    """Peak RSS of chunked runs of recordings of several lengths: the table rows."""
    rows = []
    for fmt in formats:
        for n in sizes:
            src, out = work / f"flat.{fmt}", work / f"flat_o.{fmt}"
            t0 = time.perf_counter()
            write_stream(src, n)
            made = time.perf_counter() - t0
            size = src.stat().st_size / 1e9
            t, rss = timed([exe, "run", str(src), "-o", str(out), "-q", "--chunk-rows", str(chunk)], 1)
            rows.append(f"| {fmt} → {fmt} | {n:,} | {size:.2f} | {out.stat().st_size / 1e9:.2f} | "
                        f"{t:.1f} | {n / t / 1e6:.2f} | **{rss:.0f}** |")
            print(rows[-1], f"(input written in {made:.0f} s)", flush=True)
            src.unlink()
            out.unlink()
    return rows


def timed(cmd: list[str], repeat: int) -> tuple[float, float]:
    """(median wall time s, peak RSS MB of the largest run) of a command in a subprocess."""
    times, peak = [], 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        proc = subprocess.run(["/usr/bin/time", "-f", "%M", *cmd], capture_output=True, text=True,
                              check=False)
        dt = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
        times.append(dt)
        peak = max(peak, int(proc.stderr.strip().splitlines()[-1]) / 1024)
    return float(np.median(times)), peak


def py(code: str) -> list[str]:
    return [sys.executable, "-c", code]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--big-rows", type=int, default=0, help="also run a chunked file this long")
    ap.add_argument("--files", type=int, default=40, help="recordings in the batch throughput runs")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--flat-rows", default="",
                    help="comma-separated lengths of recordings run in chunks, for the peak memory "
                         "against the length (e.g. 1000000,10000000,30000000)")
    ap.add_argument("--flat-formats", default="csv,parquet", help="formats of --flat-rows")
    ap.add_argument("--flat-chunk", type=int, default=250_000, help="--chunk-rows of those runs")
    ap.add_argument("--flat-parquet-rows", default="",
                    help="further lengths run for Parquet only (e.g. 100000000: 10⁸ rows of CSV "
                         "would be 9.5 GB)")
    ap.add_argument("--skip-batch", action="store_true", help="no batch throughput section")
    args = ap.parse_args()
    exe = str(Path(sys.executable).with_name("rotorfusion"))
    # the package's bytecode first, as an installed package has it: without it (an editable
    # install where Python writes none, e.g. under PYTHONDONTWRITEBYTECODE) every run compiles
    # the package anew, 60 ms here
    compileall.compile_dir(ROOT / "src" / "rotorfusion", quiet=1)
    load_start = os.getloadavg()[0]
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
        startup = py("import rotorfusion, pyarrow.csv, pyarrow.parquet; "
                     "rotorfusion.fuse([[0,0,0]]*2, [[0,0,1]]*2, rate=100.0)")
        commands: list[tuple[str, list[str]]] = [
            ("`python -c 'import rotorfusion'` + a 2-sample fuse (start-up, baseline)", startup),
            ("`pyarrow.csv.read_csv` of the CSV (peer)",
             py(f"import pyarrow.csv as c; c.read_csv({str(csv_path)!r})")),
            ("`pyarrow.parquet.read_table` of the Parquet file (peer)",
             py(f"import pyarrow.parquet as q; q.read_table({str(pq_path)!r})")),
        ]
        pandas_note = "pandas is not installed here: no `pandas.read_csv` row.\n"
        if importlib.util.find_spec("pandas") is not None:
            commands.append(("`pandas.read_csv` of the CSV (peer)",
                             py(f"import pandas; pandas.read_csv({str(csv_path)!r})")))
            pandas_note = ""
        commands += [
            ("**`rotorfusion run imu.csv -o out.csv`**",
             [exe, "run", str(csv_path), "-o", str(work / "o.csv"), "-q"]),
            ("`rotorfusion run imu.csv -o out.parquet`",
             [exe, "run", str(csv_path), "-o", str(work / "o.parquet"), "-q"]),
            ("**`rotorfusion run imu.parquet -o out.parquet`**",
             [exe, "run", str(pq_path), "-o", str(work / "o2.parquet"), "-q"]),
            ("`rotorfusion run imu.parquet -o out.csv`",
             [exe, "run", str(pq_path), "-o", str(work / "o2.csv"), "-q"]),
            ("`rotorfusion run imu.csv -o out.csv --chunk-rows 100000` (bounded memory)",
             [exe, "run", str(csv_path), "-o", str(work / "o3.csv"), "-q", "--chunk-rows", "100000"]),
        ]
        # round robin, so that a change of the machine's load hits every command alike
        times: dict[str, list[float]] = {k: [] for k, _ in commands}
        peaks: dict[str, float] = {k: 0.0 for k, _ in commands}
        for _ in range(args.repeat):
            for what, cmd in commands:
                t, rss = timed(cmd, 1)
                times[what].append(t)
                peaks[what] = max(peaks[what], rss)
        med = {k: float(np.median(v)) for k, v in times.items()}
        base_what = commands[0][0]
        base_t, base_rss = med[base_what], peaks[base_what]
        peer_csv = med["`pyarrow.csv.read_csv` of the CSV (peer)"]
        peer_pq = med["`pyarrow.parquet.read_table` of the Parquet file (peer)"]
        rows_md = []
        for what, _cmd in commands:
            peer = peer_pq if "imu.parquet" in what else peer_csv
            ratio = f"{med[what] / peer:.1f}×" if "rotorfusion run" in what else ""
            rows_md.append(f"| {what} | {med[what]:.2f} | {min(times[what]):.2f}–"
                           f"{max(times[what]):.2f} | {ratio} | {peaks[what]:.0f} | "
                           f"{peaks[what] - base_rss:.0f} |")
            print(rows_md[-1], flush=True)
        t_csv = med["**`rotorfusion run imu.csv -o out.csv`**"]
        t_pq = med["**`rotorfusion run imu.parquet -o out.parquet`**"]
        rss_csv = peaks["**`rotorfusion run imu.csv -o out.csv`**"] - base_rss
        same = (work / "o.csv").read_bytes() == (work / "o3.csv").read_bytes()
        lines += [
            "# Files at the speed of the filter",
            "",
            f"Generated by `python {' '.join(['benchmarks/io.py', *sys.argv[1:]])}` on "
            f"{platform.node() or 'this machine'} ({os.cpu_count()} cores, shared; load average "
            f"{load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end), Python "
            f"{platform.python_version()}; the median of {args.repeat} runs of each command, run in "
            "turn, each a fresh process (start-up included; the package's bytecode compiled "
            "beforehand). The ratio is against the peer reader of the same input in the same runs.",
            "",
            f"Input: {n:,} rows × 10 columns (time, gyr, acc, mag), CSV {mb:.0f} MB; arrays in memory "
            f"{in_mb:.0f} MB in, {out_mb:.0f} MB out (2× = {2 * (in_mb + out_mb):.0f} MB). "
            f"Peak RSS is the whole process; 'above start-up' subtracts the start-up row "
            f"({base_rss:.0f} MB: Python, numpy, the package).",
            "",
            "| command | seconds (median) | range | ÷ peer | peak RSS MB | above start-up MB |",
            "|---|---:|---:|---:|---:|---:|",
            *rows_md,
            "",
            pandas_note,
            f"Targets: run of the CSV ≤ 1.5 s: **{t_csv:.2f} s** ({t_csv - base_t:.2f} s after the "
            f"start-up); run of the Parquet file ≤ 0.5 s: **{t_pq:.2f} s** ({t_pq - base_t:.2f} s "
            f"after the start-up of {base_t:.2f} s); peak memory of the CSV run ≤ 2× the arrays: "
            f"**{rss_csv:.0f} MB** above start-up against {2 * (in_mb + out_mb):.0f} MB. The "
            f"chunked CSV output is {'byte-identical to' if same else 'DIFFERENT from'} the "
            "one-pass output.",
            "",
        ]
        if args.flat_rows:
            sizes = [int(x) for x in args.flat_rows.split(",") if x]
            formats = [x.strip() for x in args.flat_formats.split(",") if x.strip()]
            flat = flat_memory(exe, work, sizes, formats, args.flat_chunk)
            extra = [int(x) for x in args.flat_parquet_rows.split(",") if x]
            if extra:
                flat += flat_memory(exe, work, extra, ["parquet"], args.flat_chunk)
            lines += [
                "## Bounded memory: peak RSS against the length of the recording",
                "",
                f"`rotorfusion run big.X -o big_o.X -q --chunk-rows {args.flat_chunk}` (the default for "
                "inputs over 20 M rows, with chunks of 250,000 rows): read, fused and written a chunk "
                "at a time, the filter state carried (output identical to one pass). One run each, "
                f"start-up included (start-up alone: {base_rss:.0f} MB).",
                "",
                "| run | rows | input GB | output GB | seconds | M rows/s | peak RSS MB |",
                "|---|---:|---:|---:|---:|---:|---:|",
                *flat,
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
        if not args.skip_batch:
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
                "CSV out; wall time including the start of the worker processes for N = 2 (a process "
                "pool; Dask only runs with --scheduler).",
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

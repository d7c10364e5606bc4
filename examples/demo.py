"""The demo: `rotorfusion run` on a real recording, and its accuracy against the reference.

    python examples/demo.py [--update-docs]      (or: make demo)

Runs ``rotorfusion run`` on ``examples/broad_07_fast_rotation_excerpt.csv`` (36 s of BROAD trial
07, fast rotations; see examples/ATTRIBUTION.md), writing ``demo_output/orientation.csv`` and
``demo_output/orientation.png``. It then reads the output and the excerpt's optical reference
back from the files and prints the total orientation error (the angle of ``q_est ⊗ q_ref*``,
BROAD's total error) as an RMSE in degrees over the movement rows with a reference, also saved
to ``demo_output/accuracy.json``. ``--update-docs`` copies the plot to docs/images/demo.png for
the README.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from rotorfusion.quaternion import angle_between

ROOT = Path(__file__).resolve().parents[1]
EXCERPT = ROOT / "examples" / "broad_07_fast_rotation_excerpt.csv"
OUT_DIR = ROOT / "demo_output"
DOCS_IMAGE = ROOT / "docs" / "images" / "demo.png"


def _read_columns(path: Path) -> dict[str, np.ndarray]:
    """A CSV with a header as name → column, with plain numpy (independent of rotorfusion.io)."""
    with open(path, encoding="utf-8") as f:
        names = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(names)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--update-docs", action="store_true",
                        help=f"copy the plot to {DOCS_IMAGE.relative_to(ROOT)}")
    args = parser.parse_args()
    OUT_DIR.mkdir(exist_ok=True)
    out_csv, out_png = OUT_DIR / "orientation.csv", OUT_DIR / "orientation.png"
    cmd = ["rotorfusion", "run", str(EXCERPT.relative_to(ROOT)), "-o", str(out_csv.relative_to(ROOT)),
           "--euler", "--plot", str(out_png.relative_to(ROOT)), "-q"]  # -q: the result is printed once
    print("$", shlex.join(cmd))
    subprocess.run([sys.executable, "-m", "rotorfusion", *cmd[1:]], cwd=ROOT, check=True)

    est, src = _read_columns(out_csv), _read_columns(EXCERPT)
    q = np.stack([est[k] for k in ("qw", "qx", "qy", "qz")], axis=1)
    ref = np.stack([src[k] for k in ("ref_qw", "ref_qx", "ref_qy", "ref_qz")], axis=1)
    if len(q) != len(ref) or not np.array_equal(est["time"], src["time_s"]):
        raise SystemExit("demo: the output rows do not match the input rows")
    err = np.degrees(angle_between(q, ref))
    counted = np.isfinite(err) & (src["movement"] != 0)
    rmse = float(np.sqrt(np.mean(err[counted] ** 2)))
    result = {
        "recording": EXCERPT.name,
        "rows": len(q),
        "valid_rows": int(est["valid"].sum()),
        "counted_rows": int(counted.sum()),
        "total_rmse_deg": rmse,
        "total_max_deg": float(err[counted].max()),
        "command": shlex.join(cmd),
    }
    (OUT_DIR / "accuracy.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"{EXCERPT.name}: {len(q)} rows ({result['valid_rows']} valid) → {out_csv.relative_to(ROOT)}, "
          f"{out_png.relative_to(ROOT)}")
    print(f"accuracy against the optical reference: total error RMSE {rmse:.2f}° "
          f"(max {result['total_max_deg']:.2f}°) over {result['counted_rows']} movement rows")
    if args.update_docs:
        DOCS_IMAGE.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out_png, DOCS_IMAGE)
        print(f"copied the plot to {DOCS_IMAGE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

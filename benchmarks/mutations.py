# ruff: noqa: E501  (a table of source lines: each mutation reads best on one line)
"""Hand-written one-line mutations of the kernel, the CSV reader, the parameters and the metrics,
each run against the tests that should catch it.

Every mutation is a plausible bug (a flipped sign, a wrong comparison, a unit left unconverted, a
copy-paste axis) written as a source replacement that must match exactly once. The tree is copied
once to a scratch folder; each mutant edits one file there, runs ``pytest -x`` on the tests of its
module with a timeout (a timeout counts as caught), and restores the file. numba recompiles only
the kernels of the mutated file (its cache is keyed by file and time stamp).

    python benchmarks/mutations.py                      # the tests of the working tree
    python benchmarks/mutations.py --tests-from main    # the tests of another commit
    python benchmarks/mutations.py --only kernel        # one group

Writes ``benchmarks/results/mutations.md`` (``--out`` to change).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutation:
    group: str
    path: str  # relative to src/rotorfusion
    old: str
    new: str
    what: str


K = "filters/kernel.py"
C = "io/csv.py"
M = "metrics.py"
P = "filters/coefficients.py"  # the coefficients and weights (complementary.py before the split)

MUTATIONS = [
    # --- kernel: the step's documented rules
    Mutation("kernel", K, "np.isfinite(gy) and np.isfinite(gz)", "np.isfinite(gy) and np.isfinite(gy)",
             "gyro finiteness: z axis not checked (copy-paste axis)"),
    Mutation("kernel", K, "if not (np.isfinite(gx) and", "if not (np.isfinite(gy) and",
             "gyro finiteness: x axis not checked"),
    Mutation("kernel", K, "abs(gz) >= cf[C_GYR_RANGE]", "abs(gz) > cf[C_GYR_RANGE]",
             "gyro full scale: > instead of >= on z"),
    Mutation("kernel", K, "if abs(gx) >= cf[C_GYR_RANGE]", "if abs(gx) > cf[C_GYR_RANGE]",
             "gyro full scale: > instead of >= on x"),
    Mutation("kernel", K, "abs(gy) >= cf[C_GYR_RANGE] or abs(gz)", "abs(gx) >= cf[C_GYR_RANGE] or abs(gz)",
             "gyro full scale: y axis not checked"),
    Mutation("kernel", K, "abs(az) >= cf[C_ACC_RANGE]", "abs(az) > cf[C_ACC_RANGE]",
             "acc full scale: > instead of >="),
    Mutation("kernel", K, "acc_ok = g2 < PLAUSIBLE * PLAUSIBLE * na and", "acc_ok = g2 < PLAUSIBLE * na and",
             "acc band: 1/sqrt(8) instead of 1/8 at the low end"),
    Mutation("kernel", K, "and na < PLAUSIBLE * PLAUSIBLE * g2", "and na < PLAUSIBLE * PLAUSIBLE * PLAUSIBLE * g2",
             "acc band: 8^1.5 instead of 8 at the high end"),
    Mutation("kernel", K, "mag_ok = m2 < PLAUSIBLE * PLAUSIBLE * nm and", "mag_ok = m2 < 2.0 * PLAUSIBLE * PLAUSIBLE * nm and",
             "mag band: low end at 1/(8 sqrt 2)"),
    Mutation("kernel", K, "and nm < PLAUSIBLE * PLAUSIBLE * m2", "and nm < PLAUSIBLE * PLAUSIBLE * PLAUSIBLE * m2",
             "mag band: high end at 8^1.5"),
    Mutation("kernel", K, "hz = (gz - st[S_BZ]) * dt * HALF", "hz = (gz + st[S_BZ]) * dt * HALF",
             "bias added instead of subtracted on z"),
    Mutation("kernel", K, "hy = (gy - st[S_BY]) * dt * HALF", "hy = (gy - st[S_BX]) * dt * HALF",
             "bias of x used on y"),
    Mutation("kernel", K, "st[S_BZ] += kb * (st[S_GLZ] - st[S_BZ])", "st[S_BZ] += kb * (st[S_GLY] - st[S_BZ])",
             "rest bias: z from the y low-pass"),
    Mutation("kernel", K, "    st[S_GLZ] += k * (gz - st[S_GLZ])", "    st[S_GLZ] += k * (gy - st[S_GLZ])",
             "rest low-pass: z follows y"),
    Mutation("kernel", K, "    st[S_ALY] += k * (ay - st[S_ALY])", "    st[S_ALY] += k * (ax - st[S_ALY])",
             "rest acc low-pass: y follows x"),
    Mutation("kernel", K, "             < cf[C_BIAS_CLIP] * cf[C_BIAS_CLIP]", "             < TWO * cf[C_BIAS_CLIP] * cf[C_BIAS_CLIP]",
             "rest: low-passed rate allowed up to sqrt 2 x bias clip"),
    Mutation("kernel", K, "dgx * dgx + dgy * dgy + dgz * dgz < cf[C_REST_GYR2]", "dgx * dgx + dgy * dgy < cf[C_REST_GYR2]",
             "rest: gyro deviation z ignored"),
    Mutation("kernel", K, "dax * dax + day * day + daz * daz < cf[C_REST_ACC2]", "dax * dax + day * day + daz * daz < TWO * cf[C_REST_ACC2]",
             "rest: acc threshold sqrt 2 too large"),
    Mutation("kernel", K, "    if k > ONE:\n        k = ONE\n    st[S_GLX]", "    if k > ONE:\n        k = ONE\n    k = k * TWO\n    st[S_GLX]",
             "rest low-pass twice too fast"),
    Mutation("kernel", K, "    if b2 > lim * lim:", "    if b2 > TWO * lim * lim:",
             "bias clip at sqrt 2 x the limit"),
    Mutation("kernel", K, "        k = lim / np.sqrt(b2)", "        k = lim / b2",
             "bias clip: scale by lim/|b|² instead of lim/|b|"),
    Mutation("kernel", K, "st[S_GNORM] += kb * (np.sqrt(ax * ax + ay * ay + az * az) - st[S_GNORM])",
             "st[S_GNORM] += kb * (ax * ax + ay * ay + az * az - st[S_GNORM])",
             "gravity reference learned from |acc|² instead of |acc|"),
    Mutation("kernel", K, "        init = False\n        st[S_INIT] = ZERO", "        init = False\n        st[S_INIT] = st[S_INIT]",
             "gap: not re-initialised when the next sample is unusable"),
    Mutation("kernel", K, "if init and dt > cf[C_GAP]:", "if init and dt > TWO * cf[C_GAP]:",
             "gap threshold doubled"),
    Mutation("kernel", K, "            qz = a * qz + k * sz", "            qz = a * qz + k * sy",
             "single blend: z from y (copy-paste)"),
    Mutation("kernel", K, "            a = ONE - k  # eq. (16)", "            a = ONE + k  # eq. (16)",
             "single blend: α = 1 + k"),
    Mutation("kernel", K, "        if sw < ZERO:  # start on the w >= 0", "        if sw > ZERO:  # start on the w >= 0",
             "initial hemisphere flipped"),
    Mutation("kernel", K, "    if g > HALF:  # undisturbed", "    if g < HALF:  # undisturbed",
             "magnetic reference follows while disturbed"),
    Mutation("kernel", K, "            if ga < HEADING_ACC_FLOOR:", "            if ga < ZERO:",
             "heading gate on acc: no floor"),
    Mutation("kernel", K, "    nxt = n / (n + ONE)", "    nxt = n / (n + TWO)",
             "start-up weights 1/n decay too fast"),
    Mutation("kernel", K, "        return w, hx * s, hy * s, hz * s\n    return w, hx, hy, hz",
             "        return w, hx * s, hy * s, hz\n    return w, hx, hy, hz",
             "third-order rotor: z not scaled"),
    Mutation("kernel", K, "            s = np.sin(n) / n", "            s = np.sin(n)",
             "exact rotor: sin not divided by the angle"),
    Mutation("kernel", K, "        (qx * qz - qw * qy) * TWO,", "        (qx * qz + qw * qy) * TWO,",
             "up_in_sensor: sign of x"),
    Mutation("kernel", K, "        ONE - (qx * qx + qz * qz) * TWO,", "        ONE - (qx * qx + qy * qy) * TWO,",
             "west_in_sensor: wrong diagonal"),
    Mutation("kernel", K, "            st[S_AEY] += ka * (wx * ax + wy * ay + wz * az - st[S_AEY])",
             "            st[S_AEY] += ka * (wx * ax + wy * ay + wz * ay - st[S_AEY])",
             "earth-frame acc low-pass: az read as ay"),
    Mutation("kernel", K, "        st[S_BZ] -= kb * ez\n        clip_bias(st, cf)\n    st[S_GATE_I]",
             "        st[S_BZ] += kb * ez\n        clip_bias(st, cf)\n    st[S_GATE_I]",
             "motion bias (split): z with the wrong sign"),
    Mutation("kernel", K, "    g = ONE - abs(deviation) / tolerance", "    g = ONE - deviation / tolerance",
             "gate: deviation without abs"),
    # --- coefficients and weights
    Mutation("params", P, "return np.zeros_like(dt) if math.isinf(tau) else -np.expm1(-dt / tau)",
             "return np.zeros_like(dt) if math.isinf(tau) else dt / tau",
             "weight law: linear dt/τ instead of 1 − exp(−dt/τ)"),
    Mutation("params", P, "cf[K.C_GYR_RANGE] = np.radians(params.gyr_range_dps)",
             "cf[K.C_GYR_RANGE] = params.gyr_range_dps",
             "gyr_range_dps not converted to rad/s"),
    Mutation("params", P, "cf[K.C_BIAS_CLIP] = np.radians(params.bias_clip_dps)",
             "cf[K.C_BIAS_CLIP] = params.bias_clip_dps",
             "bias_clip_dps not converted to rad/s"),
    Mutation("params", P, "cf[K.C_BIAS_REST] = 1.0 / params.bias_tau_rest", "cf[K.C_BIAS_REST] = 1.0 / params.rest_filter_tau",
             "bias at rest uses the rest filter's time constant"),
    Mutation("params", P, "kh = k if params.tau_heading is None else _weight(params.tau_heading, dt)",
             "kh = k if params.tau_heading is None else _weight(params.tau, dt)",
             "heading weight from tau instead of tau_heading"),
    # --- the CSV reader's units
    Mutation("reader", C, '"dps": "deg/s", "deg_s": "deg/s"', '"dps": "deg/s", "deg_s": "rad/s"',
             "suffix deg_s (Gyro X (deg/s)) read as rad/s"),
    Mutation("reader", C, '"degs": "deg/s", "degps": "deg/s"', '"degs": "deg/s", "degps": "rad/s"',
             "suffix degps read as rad/s"),
    Mutation("reader", C, '"m_s2": "m/s2", "m_s_2": "m/s2"', '"m_s2": "m/s2", "m_s_2": "g"',
             "suffix m_s_2 read as g"),
    Mutation("reader", C, '"g": "g"}', '"g": "m/s2"}', "suffix g not converted"),
    Mutation("reader", C, '"us": "us", "usec": "us"', '"us": "ms", "usec": "us"', "suffix us read as ms"),
    Mutation("reader", C, '"ns": "ns", "nsec": "ns", "nanos": "ns"', '"ns": "ns", "nsec": "ns", "nanos": "us"',
             "suffix nanos read as us"),
    Mutation("reader", C, 'TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}',
             'TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-6}', "ns factor 1e-6"),
    Mutation("reader", C, "g = take(3) * GYR_UNITS[units[\"gyr\"]]", "g = take(3)",
             "gyro unit never converted"),
    # --- the metrics
    Mutation("metrics", M, "heading = 2.0 * np.arctan2(az, aw)", "heading = np.arctan2(az, aw)",
             "heading error half"),
    Mutation("metrics", M, "inclination = 2.0 * np.arctan2(axy, np.hypot(aw, az))",
             "inclination = 2.0 * np.arctan2(axy, aw)", "inclination ignores e_z"),
    Mutation("metrics", M, "    axy = np.hypot(e[:, 1], e[:, 2])", "    axy = np.hypot(e[:, 1], e[:, 1])",
             "inclination: y component read as x"),
    Mutation("metrics", M, "quat.multiply(quat.normalize(est), quat.conjugate(quat.normalize(ref)))",
             "quat.multiply(quat.conjugate(quat.normalize(ref)), quat.normalize(est))",
             "error quaternion in the sensor frame"),
    Mutation("metrics", M, "use = _selection(movement, n) & np.isfinite(ref).all(axis=1)",
             "use = _selection(movement, n)", "NaN reference rows counted"),
    Mutation("metrics", M, "return float(np.sqrt(np.mean(sel * sel)))", "return float(np.mean(np.abs(sel)))",
             "mean absolute error instead of RMSE"),
    Mutation("metrics", M, "n_samples=int(sum(r.n_samples for r in items)))", "n_samples=int(items[0].n_samples))",
             "mean_rmse: n_samples of the first trial only"),
]

#: the tests each group runs (fast, focused ones first: -x stops at the first failure)
TESTS = {
    "kernel": ["tests/test_filter_edges.py", "tests/test_filter_oracle.py", "tests/test_filter.py"],
    "params": ["tests/test_filter_edges.py", "tests/test_filter_oracle.py", "tests/test_filter.py"],
    "reader": ["tests/test_units_suffixes.py", "tests/test_io_csv.py"],
    "metrics": ["tests/test_metrics.py"],
}


def run(args: argparse.Namespace) -> int:
    scratch = Path(tempfile.mkdtemp(prefix="rotorfusion-mut-"))
    try:
        shutil.copytree(ROOT / "src", scratch / "src",
                        ignore=shutil.ignore_patterns("*.egg-info"))  # numba cache kept: keyed by mtime
        if args.tests_from:
            (scratch / "tests").mkdir()
            tar = subprocess.run(["git", "-C", str(ROOT), "archive", args.tests_from, "tests"],
                                 check=True, capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(scratch)], input=tar, check=True)
        else:
            shutil.copytree(ROOT / "tests", scratch / "tests",
                            ignore=shutil.ignore_patterns("__pycache__"))
        shutil.copy(ROOT / "pyproject.toml", scratch / "pyproject.toml")
        env = {"PYTHONPATH": str(scratch / "src"), "PATH": "/usr/bin:/bin", "HOME": str(scratch)}
        chosen = [m for m in MUTATIONS if not args.only or m.group in args.only]
        total = len(chosen)
        first, _, last = (args.slice or ":").partition(":")
        numbers = list(range(1, len(chosen) + 1))[int(first or 0):int(last) if last else None]
        chosen = chosen[int(first or 0):int(last) if last else None]
        rows = []
        caught = 0
        for i, m in zip(numbers, chosen, strict=True):
            target = scratch / "src" / "rotorfusion" / m.path
            original = target.read_text(encoding="utf-8")
            if original.count(m.old) != 1:
                raise SystemExit(f"mutation {m.what!r}: {m.old!r} found {original.count(m.old)} times")
            target.write_text(original.replace(m.old, m.new), encoding="utf-8")
            tests = [t for t in TESTS[m.group] if (scratch / t).exists()]
            start = time.perf_counter()
            try:
                proc = subprocess.run(
                    [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                     "-W", "ignore::pytest.PytestUnknownMarkWarning", *tests],
                    cwd=scratch, env=env, capture_output=True, text=True, timeout=args.timeout)
                killed = proc.returncode != 0
                how = "caught" if killed else "SURVIVED"
                if killed:
                    failed = [ln for ln in proc.stdout.splitlines() if ln.startswith("FAILED")]
                    how += f" ({failed[0].split(' ')[1].split('::')[-1][:60]})" if failed else ""
            except subprocess.TimeoutExpired:
                killed, how = True, "caught (timeout)"
            finally:
                target.write_text(original, encoding="utf-8")
            caught += killed
            secs = time.perf_counter() - start
            rows.append(f"| {i} | {m.group} | `{m.path}` | {m.what} | {how} | {secs:.0f} |")
            print(f"[{i}/{total}] {m.what}: {how} ({secs:.0f} s)", flush=True)
        score = f"{caught}/{len(chosen)} caught ({100 * caught / len(chosen):.0f} %)"
        print(score)
        if args.out:
            out = Path(args.out)
            out.parent.mkdir(parents=True, exist_ok=True)
            head = [f"# Mutation score: {score}", "",
                    f"Tests: {'commit ' + args.tests_from if args.tests_from else 'working tree'}; "
                    f"`python benchmarks/mutations.py{' --tests-from ' + args.tests_from if args.tests_from else ''}`.",
                    "", "| # | group | file | mutation | result | s |", "|---|---|---|---|---|---|"]
            out.write_text("\n".join(head + rows) + "\n", encoding="utf-8")
        return 0 if caught == len(chosen) else 1
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tests-from", help="run the tests of this git revision instead of the working tree")
    ap.add_argument("--only", nargs="*", choices=sorted(TESTS), help="only these groups")
    ap.add_argument("--slice", help="a:b, only mutations a..b-1 (0-based) of the chosen ones: to "
                    "split a run over cores")
    ap.add_argument("--timeout", type=float, default=300.0, help="per mutant, s (counts as caught)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "mutations.md"))
    return run(ap.parse_args())


if __name__ == "__main__":
    raise SystemExit(main())

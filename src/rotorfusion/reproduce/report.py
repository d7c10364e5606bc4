"""``report.md``: every claim of the paper covered, the paper's value, the measured value, a verdict.

The report is a pure function of the results dict that :func:`rotorfusion.reproduce.run`
writes to ``results.json``: every number in it is formatted from that dict, and every verdict
is decided by comparing numbers of that dict (never typed in). :func:`claims` is public so that
a test can rebuild the claim table from ``results.json`` and find it in the report.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

__all__ = ["Claim", "claims", "render"]

REPRODUCED = "reproduced"
DIFFERS = "differs"
PARTLY = "partly reproduced"
NOT_IN_PAPER = "not in the paper"


@dataclass(frozen=True)
class Claim:
    """One row of the claim table."""

    where: str
    claim: str
    paper: str
    measured: str
    verdict: str
    why: str

    def row(self) -> str:
        """The Markdown table row."""
        cells = (self.where, self.claim, self.paper, self.measured, f"**{self.verdict}**",
                 self.why)
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def _g(x: Any, digits: int = 3) -> str:
    if x is None or isinstance(x, str):  # NaN and inf are stored as null / "inf" in JSON
        return "n/a" if x is None else x
    if isinstance(x, (bool, int)):
        return str(int(x))
    return f"{float(x):.{digits}g}"


def _d(x: Any, digits: int = 2) -> str:
    if x is None or isinstance(x, str):
        return _g(x)
    return f"{float(x):.{digits}f}°"


def _ranges(ranges: list[Any]) -> str:
    if not ranges:
        return "none"
    parts = [f"{a:g}°" if a == b else f"[{a:g}°, {b:g}°]" for a, b in ranges]
    return ", ".join(parts)


def _counts(c: dict[str, int], keys: tuple[str, ...]) -> str:
    return "/".join(str(int(c.get(k, 0))) for k in keys)


T1_KEYS = ("add", "mul", "div", "sqrt", "cos")
T2_KEYS = ("add", "mul", "div", "sqrt")


def _line_sum(lines: list[dict[str, Any]], pattern: str, key: str) -> int:
    return sum(int(ln["counts"].get(key, 0)) for ln in lines if re.search(pattern, ln["text"]))


def _rotor_claims(r: dict[str, Any]) -> list[Claim]:
    grid = 720.0 / (r["n"] - 1)
    at = r["canonical_jump_theta_deg"]
    ok1 = (r["canonical_jumps"] == 2 and all(abs(abs(t) - 180.0) <= grid for t in at)
           and r["continuous_jumps"] == 0)
    sign = "+" if r["close_vs_eq1_sign"] > 0 else "−"
    return [
        Claim("Fig. 1", "eq. (1) read as a static rotor (w ≥ 0, as from a DCM) is discontinuous",
              "the vector part flips sign at θ = ±π",
              f"w ≥ 0 form: {r['canonical_jumps']} sign jumps at θ = "
              f"{', '.join(f'{t:.2f}°' for t in at)}, largest step {_g(r['canonical_largest_step'])}; "
              f"eq. (1) over [−2π, 2π]: {r['continuous_jumps']} jumps, largest step "
              f"{_g(r['continuous_largest_step'])}",
              REPRODUCED if ok1 else DIFFERS,
              "the jumps sit at ±180° (within one grid step)" if ok1 else "jumps elsewhere"),
        Claim("Fig. 3", "stateful rotor with q̂₀ close to q₁: continuous, the ends connect",
              "continuous over [−2π, 2π]",
              f"{r['close_jumps']} jumps, largest step {_g(r['close_largest_step'])}; "
              f"|q(2π) − q(−2π)| = {_g(r['close_ends_distance'], 2)}; equals {sign}eq. (1) to "
              f"{_g(r['close_vs_eq1_max'], 2)}",
              REPRODUCED if r["close_jumps"] == 0 and r["close_ends_distance"] < 1e-9 else DIFFERS,
              "the stateful rotor is eq. (1) itself, up to one global sign"),
        Claim("Fig. 4", "stateful rotor with q̂₀ far from q₁: continuous and inverted",
              "continuous, −(Fig. 3)",
              f"{r['far_jumps']} jumps; max |q_far + q_close| = {_g(r['far_plus_close_max'], 2)}",
              REPRODUCED if r["far_jumps"] == 0 and r["far_plus_close_max"] < 1e-12 else DIFFERS,
              "the initial state only chooses the global sign"),
    ]


def _arccos_claims(a: dict[str, Any]) -> list[Claim]:
    close = abs(a["beta_best"] - a["beta"]) < 1e-3
    return [
        Claim("Fig. 6", "eq. (19) with β = 0.351 approximates 2 arccos(w)", "max error < 0.5°",
              f"max error {a['max_error_deg']:.4f}° at w = {a['max_error_at_w']:.4f} "
              f"({a['n']} values of w)",
              REPRODUCED if a["max_error_deg"] < 0.5 else DIFFERS, "exact at w = −1, 0, 1"),
        Claim("Fig. 6", "β = 0.351 is the residual-correction coefficient", "β = 0.351",
              f"minimax β* = {a['beta_best']:.5f}, max error {a['max_error_best_deg']:.4f}°",
              REPRODUCED if close else DIFFERS,
              "0.351 is the minimax β to 3 decimals" if close else "another β is better"),
    ]


def _sweep_claims(s: dict[str, Any]) -> list[Claim]:
    out = []
    for fig, name, label in (("Fig. 7", "dcm", "DCM"), ("Fig. 8", "fqa", "FQA")):
        j0, j1 = s[f"{name}_stateless_jumps"], s[f"{name}_stateful_jumps"]
        out.append(Claim(
            fig, f"stateless {label} q_rs jumps along the sweep, stateful {label} is continuous",
            "discontinuous / continuous",
            f"stateless: {j0} jumps (largest step {_g(s[f'{name}_stateless_largest_step'])}); "
            f"stateful: {j1} jumps (largest step {_g(s[f'{name}_stateful_largest_step'])}); "
            f"max error to the truth {_g(s[f'{name}_stateful_max_error_deg'], 2)}°",
            REPRODUCED if j0 > 0 and j1 == 0 else DIFFERS,
            "initial state (1, 0, 0, 0)"))
    same = s["dcm_fqa_stateful_max_difference"] < 1e-9
    signs = s["dcm_fqa_max_difference"] > 1.0
    out.append(Claim(
        "Figs. 7–8", "DCM and FQA give the same results", "same",
        f"stateless max |q_DCM − q_FQA| = {_g(s['dcm_fqa_max_difference'])}, stateful "
        f"{_g(s['dcm_fqa_stateful_max_difference'], 2)}",
        (PARTLY if signs else REPRODUCED) if same else DIFFERS,
        f"same rotations; the stateless signs jump at different places (DCM "
        f"{s['dcm_stateless_jumps']}, FQA {s['fqa_stateless_jumps']} jumps)" if signs and same
        else "same rotors" if same else "different rotations"))
    n = s["n"]
    sing = s["saam_nan_count"] > 0 and s["saam_singular_min_z_up"] > 1.0 - 1e-9
    out.append(Claim(
        "Fig. 9", "SAAM becomes (0, 0, 0, 0) near the axis (0, 0, 1)", "q_r = (0, 0, 0, 0)",
        f"{s['saam_nan_count']} of {n} samples 0/0 (returned as NaN), at θ = "
        f"{_ranges(s['saam_nan_ranges_deg'])}; at all of them the sensor z axis points up",
        REPRODUCED if sing else DIFFERS,
        "with the accelerometer read as specific force (+up)"))
    out.append(Claim(
        "Fig. 9", "stateful SAAM is continuous where it is defined", "continuous",
        f"stateless {s['saam_stateless_jumps']} jumps, stateful {s['saam_stateful_jumps']}",
        REPRODUCED if s["saam_stateful_jumps"] == 0 else DIFFERS, "NaN samples skipped"))
    hn = s["heading_n"]
    up_sf, dn_sf = s["saam_upright_specific_force_nan_count"], s["saam_upside_down_specific_force_nan_count"]
    up_g, dn_g = s["saam_upright_gravity_nan_count"], s["saam_upside_down_gravity_nan_count"]
    conv = up_sf == hn and dn_g == hn
    out.append(Claim(
        "Fig. 9", "under which accelerometer sign convention SAAM's singularity is at (0, 0, 1)",
        "not stated",
        f"specific force (+up): 0/0 at {up_sf}/{hn} level headings, {dn_sf}/{hn} upside-down "
        f"(x azimuth {_ranges([(v, v) for v in s['saam_upside_down_specific_force_nan_x_azimuth_deg']])}); "
        f"gravity (−up): {up_g}/{hn} level, {dn_g}/{hn} upside-down; sweep with −up: "
        f"{s['saam_flipped_nan_count']} singular",
        NOT_IN_PAPER,
        "the paper's observation fits the specific-force convention; with −up the singular "
        "attitude is upside-down" if conv else "neither convention matches"))
    return out


def _hand_claims(h: dict[str, Any]) -> list[Claim]:
    sl, sf = h["cf_stateless_orientation_rmse_deg"], h["cf_stateful_orientation_rmse_deg"]
    g = h["gyro_unit_angle_rmse_deg"]
    cfu = h["cf_stateful_unit_angle_rmse_deg"]
    raw = h["cf_stateful_angle_rmse_deg"]
    eps = h["cf_stateful_norm_max_deviation"]
    best = min(h["alpha_search"], key=lambda r: r[1])
    return [
        Claim("§3.2", "α of the complementary filter was searched to follow hand motion",
              "searched experimentally (value not given)",
              f"grid {', '.join(_g(a) for a, _ in h['alpha_search'])}: α = {_g(best[0])} "
              f"(orientation RMSE {_d(best[1])} on the tuning recording)",
              NOT_IN_PAPER, f"tuned on noise seed {h['tune_seed']}, evaluated on seed {h['seed']}"),
        Claim("Fig. 12 (left)", "the stateless complementary filter fails", "synthesis failed",
              f"orientation RMSE {_d(sl)} (max {_d(h['cf_stateless_orientation_max_deg'])}) vs "
              f"stateful {_d(sf)} (max {_d(h['cf_stateful_orientation_max_deg'])})",
              REPRODUCED if sl > 10 * sf else DIFFERS, "q_rs and −q_rs are blended"),
        Claim("Fig. 12 (right)", "the stateful q_rs is continuous and follows the gyro rotor",
              "continuous, close to q_rω",
              f"q_rs jumps: stateless {h['q_rs_jumps']}, stateful {h['q_rs_stateful_jumps']}; "
              f"orientation RMSE q_rs {_d(h['q_rs_stateful_orientation_rmse_deg'])}, gyro "
              f"{_d(h['gyro_orientation_rmse_deg'])}",
              REPRODUCED if h["q_rs_stateful_jumps"] == 0 and h["q_rs_jumps"] > 0 else DIFFERS,
              "initial state (1, 0, 0, 0)"),
        Claim("Fig. 13", "the stateful filter's angle tracks the truth after 360° and removes the "
              "gyro integration error", "close to the true angle",
              f"angle RMSE (exactly normalised w): filter {_d(cfu)} (max "
              f"{_d(h['cf_stateful_unit_angle_max_deg'])}), gyro {_d(g)} (max "
              f"{_d(h['gyro_unit_angle_max_deg'])})",
              REPRODUCED if cfu < g else DIFFERS, "gyro bias 0.5/−0.3/0.4 °/s"),
        Claim("Fig. 13", "eq. (19) on the filter output, fast inverse square root throughout",
              "close to the true angle",
              f"angle RMSE {_d(raw)} (max {_d(h['cf_stateful_angle_max_deg'])}); |q| off by up "
              f"to {_g(eps)}",
              REPRODUCED if raw < 2 * cfu else DIFFERS,
              "eq. (19) near θ = 0 turns the norm error of the fast 1/√ into degrees: "
              "renormalise exactly before it" if raw >= 2 * cfu else "norm error harmless"),
        Claim("Fig. 13", "the stateless filter's angle is far from the truth", "far from the truth",
              f"angle RMSE {_d(h['cf_stateless_angle_rmse_deg'])} (max "
              f"{_d(h['cf_stateless_angle_max_deg'])})",
              REPRODUCED if h["cf_stateless_angle_rmse_deg"] > 10 * cfu else DIFFERS, ""),
    ]


def _table_claims(t: dict[str, Any]) -> list[Claim]:
    p1, p2 = t["paper_table1"], t["paper_table2"]
    ex, fa = t["table1"]["dcm_exact"], t["table1"]["dcm_fast"]
    lines = t["dcm_rotor_lines"]
    diag = _line_sum(lines, r"^d\d\s*=", "add")
    out = []
    same_ex = all(ex.get(k, 0) == p1["dcm_exact"][k] for k in T1_KEYS)
    out.append(Claim(
        "Table 1", "q_rs by DCM (eqs. 6–10), exact 1/√", _counts(p1["dcm_exact"], T1_KEYS),
        _counts(ex, T1_KEYS), REPRODUCED if same_ex else DIFFERS,
        f"the four D_i of eq. (7) cost {diag} + (formed independently), the M column "
        f"{ex.get('add', 0) - diag} +; × / √ as printed" if not same_ex else "as printed"))
    d_add, d_mul = fa.get("add", 0) - ex.get("add", 0), fa.get("mul", 0) - ex.get("mul", 0)
    pd_add = p1["dcm_fast"]["add"] - p1["dcm_exact"]["add"]
    pd_mul = p1["dcm_fast"]["mul"] - p1["dcm_exact"]["mul"]
    same_fa = all(fa.get(k, 0) == p1["dcm_fast"][k] for k in T1_KEYS)
    out.append(Claim(
        "Table 1", "q_rs by DCM, fast 1/√ (0x5F3759DF, one Newton step)",
        _counts(p1["dcm_fast"], T1_KEYS),
        f"{_counts(fa, T1_KEYS)} + {fa.get('int_add', 0)} integer − and "
        f"{fa.get('int_shift', 0)} shift",
        REPRODUCED if same_fa else DIFFERS,
        f"the fast 1/√ adds {d_add} +, {d_mul} ×, {fa.get('int_add', 0)} integer −, "
        f"{fa.get('int_shift', 0)} shift to the exact row (paper: +{pd_add} +, +{pd_mul} ×"
        + ("; it counts the integer − as an addition)"
           if (d_add + fa.get("int_add", 0), d_mul) == (pd_add, pd_mul) else ")")
        + "; the rest differs as in the exact row"))
    cmp_range = sorted({c.get("cmp", 0) for c in t["dcm_paths"]["exact"].values()})
    br_range = sorted({c.get("branch", 0) for c in t["dcm_paths"]["exact"].values()})
    out.append(Claim(
        "§2.3.1", "branches of the DCM rotor (argmax of eq. 9)", f"{t['paper_dcm_branches']} branch",
        f"{cmp_range[0]}–{cmp_range[-1]} comparisons, {br_range[0]}–{br_range[-1]} branches over "
        f"the four columns",
        REPRODUCED if br_range == [t["paper_dcm_branches"]] else DIFFERS,
        "argmax by successive comparisons; the paper counts one (multi-way) branch"))
    t2 = t["table2"]
    integ = t2["integration"]
    step_lines = t["step_lines"]
    h_lines = [ln for ln in step_lines if "gyro rotor" in ln["section"].lower()
               and re.search(r"\bdt\b", ln["text"])]
    h_add = sum(ln["counts"].get("add", 0) for ln in h_lines)
    h_mul = sum(ln["counts"].get("mul", 0) for ln in h_lines)
    gr = t2["gyro_rotor"]
    same_int = all(integ.get(k, 0) == p2["integration"][k] for k in T2_KEYS)
    out.append(Claim(
        "Table 2", "fast quaternion integration (eq. 12 rotor from ω)",
        _counts(p2["integration"], T2_KEYS), _counts(integ, T2_KEYS),
        REPRODUCED if same_int else DIFFERS,
        f"h = (ω − b)·dt·½ costs {h_add} + (gyro bias correction) and {h_mul} × (dt and ½ "
        f"applied per axis); the rotor of eq. (12) itself {gr.get('add', 0)} + / "
        f"{gr.get('mul', 0)} ×"))
    cf = t2["complementary"]
    pc = p2["complementary"]
    swapped = cf.get("add", 0) == pc["mul"] and cf.get("mul", 0) == pc["add"]
    same_cf = all(cf.get(k, 0) == pc[k] for k in T2_KEYS)
    out.append(Claim(
        "Table 2", "complementary filter, eq. (16): product q ⊗ q_ω and blend",
        _counts(pc, T2_KEYS), _counts(cf, T2_KEYS),
        REPRODUCED if same_cf else (PARTLY if swapped else DIFFERS),
        "the same numbers with + and × swapped (a product has 16 ×, 12 +; the blend 8 ×, 4 +)"
        if swapped else "see the per-line count"))
    st = t2["step"]
    nonlinear = sum(st.get(k, 0) for k in ("div", "sqrt", "cos", "sin"))
    out.append(Claim(
        "§4.2", "with the fast 1/√ the whole step is multiply–add only", "no /, √, cos",
        f"{_counts(st, ('add', 'mul', 'div', 'sqrt', 'cos', 'sin'))} (+, ×, /, √, cos, sin); "
        f"{st.get('cmp', 0)} comparisons, {st.get('branch', 0)} branches, "
        f"{st.get('isfinite', 0)} finiteness tests",
        REPRODUCED if nonlinear == 0 else DIFFERS,
        "the validity checks add comparisons and branches, not arithmetic"))
    paper_sum = {k: p1["dcm_fast"][k] + p2["integration"][k] + pc[k] for k in ("add", "mul")}
    tot = t2["sample_total"]
    same_tot = (tot.get("add", 0), tot.get("mul", 0)) == (paper_sum["add"], paper_sum["mul"])
    out.append(Claim(
        "Tables 1–2", "one filter sample (paper configuration) in total",
        f"{paper_sum['add']}/{paper_sum['mul']} (sum of the rows)",
        f"{tot.get('add', 0)}/{tot.get('mul', 0)}", REPRODUCED if same_tot else DIFFERS,
        "; ".join(f"{part} {_counts(c, ('add', 'mul'))}" for part, c in t["breakdown"].items())))
    return out


def _gyro_claims(g: dict[str, Any]) -> list[Claim]:
    wrong = g["left_max_deg"] > 1.0 and g["right_max_deg"] < 1e-6
    return [Claim(
        "eq. (14)", "gyro update q_{r,n} = q_{rω,n} q_{r,n−1} (rotor on the left)", "as printed",
        f"random motion, {_g(g['duration_s'])} s at {_g(g['rate'])} Hz: left product max error "
        f"{_d(g['left_max_deg'], 1)} (10° after {_g(g['left_time_to_10deg_s'])} s), right "
        f"product {_g(g['right_max_deg'], 2)}°; hand experiment: left {_g(g['hand_left_max_deg'], 2)}°, "
        f"right {_g(g['hand_right_max_deg'], 2)}°",
        DIFFERS if wrong else REPRODUCED,
        "body-frame rates act on the right (q ⊗ q_ω); the paper's test (one axis per turn, each "
        "from the identity attitude) cannot tell the two apart" if wrong else "both orders agree")]


def claims(res: dict[str, Any]) -> list[Claim]:
    """Every claim of the paper covered, in paper order, from the results dict.

    Parameters
    ----------
    res : dict
        The contents of ``results.json`` (:func:`rotorfusion.reproduce.compute`).

    Returns
    -------
    list of Claim
        Each with the paper's value, the measured value formatted from ``res`` and a verdict
        decided by comparing numbers of ``res``.
    """
    hand = dict(res["hand"], alpha_search=res["hand_alpha_search"])
    return (_rotor_claims(res["rotors"]) + _arccos_claims(res["arccos"])
            + _sweep_claims(res["sweep"]) + _hand_claims(hand) + _table_claims(res["opcount"])
            + _gyro_claims(res["gyro_order"]))


def _cells(row: tuple[Any, ...]) -> str:
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |"


def _table(header: tuple[str, ...], rows: list[tuple[Any, ...]]) -> list[str]:
    return [_cells(header), "|" + "---|" * len(header), *[_cells(r) for r in rows]]


def _step_rows(step_lines: list[dict[str, Any]], categories: Any) -> list[tuple[Any, ...]]:
    rows, last = [], None
    for ln in step_lines:
        section = ln["section"] if ln["section"] != last else ""
        last = ln["section"]
        rows.append((ln["lineno"], section, f"`{ln['text']}`",
                     *[ln["counts"].get(c, 0) for c in categories]))
    return rows


def _img(figs: dict[str, str], key: str, alt: str) -> str:
    return f"![{alt}]({figs[key]})"


def render(res: dict[str, Any], figures: dict[str, str]) -> str:
    """The whole ``report.md`` from the results dict and the figure file names.

    Parameters
    ----------
    res : dict
        The contents of ``results.json``, with ``command``, ``version``, ``elapsed_s``.
    figures : dict
        Figure key → PNG file name, relative to the report.

    Returns
    -------
    str
        Markdown: the claim table, then one section per figure group and the operation counts.
    """
    from .opcount import CATEGORIES

    cl = claims(res)
    verdicts = {v: sum(c.verdict == v for c in cl) for v in (REPRODUCED, PARTLY, DIFFERS,
                                                              NOT_IN_PAPER)}
    t = res["opcount"]
    h = res["hand"]
    s = res["sweep"]
    g = res["gyro_order"]
    lines = [
        "# Reproduction of Kusaka & Tanaka (2022), *Stateful Rotor for Continuity of Quaternion "
        "and Fast Sensor Fusion Algorithm Using 9-Axis Sensors*",
        "",
        f"Generated by `{res['command']}` with rotorfusion {res['version']} in "
        f"{res['elapsed_s']:.1f} s{' (quick sizes)' if res['quick'] else ''}. Every number below is "
        "computed by the run (`results.json` holds them all); the verdicts compare those numbers.",
        "",
        f"**{len(cl)} claims**: " + ", ".join(f"{n} {v}" for v, n in verdicts.items() if n) + ".",
        "",
        "Conventions: scalar-first Hamilton quaternions, sensor-to-earth, ENU; the accelerometer "
        "reads specific force (+g along up at rest). The paper's data is not public: Section 3.2 "
        "is simulated (`rotorfusion.simulate.hand_experiment`, MPU9250-like noise and gyro bias).",
        "",
        "## Claims",
        "",
        "| where | claim | paper | measured | verdict | why |",
        "|---|---|---|---|---|---|",
        *[c.row() for c in cl],
        "",
        "## Figs. 1, 3, 4: the double cover and the stateful rotor",
        "",
        f"Rotors about n ∝ (1, 2, 3), {res['rotors']['n']} angles over [−2π, 2π]. Solid: the rotor "
        "as a rotation-matrix method returns it (w ≥ 0); dashed: eq. (1) itself.",
        "",
        _img(figures, "fig01", "Fig. 1"), _img(figures, "fig03", "Fig. 3"),
        _img(figures, "fig04", "Fig. 4"),
        "",
        "## Fig. 6: fast angle, eq. (19)",
        "",
        _img(figures, "fig06", "Fig. 6"),
        "",
        "## Figs. 7–9: Section 3.1's sweep through DCM, FQA and SAAM",
        "",
        f"θ from −360° to 360° ({s['n']} samples), axis ∝ (1, 2, 3) up to −120°, blended to "
        "(0, 0, 1) at +120° (`rotorfusion.simulate.axis_sweep`); noise-free accelerometer and "
        "magnetometer; stateful conversion from (1, 0, 0, 0).",
        "",
        *_table(("method", "stateless jumps", "stateless largest step", "stateful jumps",
                 "stateful largest step", "0/0 samples", "0/0 at θ"),
                [(m.upper(), s[f"{m}_stateless_jumps"], _g(s[f"{m}_stateless_largest_step"]),
                  s[f"{m}_stateful_jumps"], _g(s[f"{m}_stateful_largest_step"]),
                  s[f"{m}_nan_count"], _ranges(s[f"{m}_nan_ranges_deg"]))
                 for m in ("dcm", "fqa", "saam")]),
        "",
        _img(figures, "fig07", "Fig. 7"), _img(figures, "fig08", "Fig. 8"),
        _img(figures, "fig09", "Fig. 9"),
        "",
        "SAAM's unnormalised quaternion vanishes for every heading when its accelerometer input "
        "is (0, 0, 1), and at one heading when it is (0, 0, −1). Fed specific force (+up) the "
        "first case is the level sensor — the paper's \"(0, 0, 0, 0) near n = (0, 0, 1)\" — fed "
        "gravity (−up) it is the upside-down sensor:",
        "",
        *_table(("attitude", "+up: 0/0 headings", "−up: 0/0 headings"),
                [(fam.replace("_", "-"),
                  f"{s[f'saam_{fam}_specific_force_nan_count']}/{s['heading_n']} "
                  f"({_ranges(s[f'saam_{fam}_specific_force_nan_ranges_deg'])})",
                  f"{s[f'saam_{fam}_gravity_nan_count']}/{s['heading_n']} "
                  f"({_ranges(s[f'saam_{fam}_gravity_nan_ranges_deg'])})")
                 for fam in ("upright", "upside_down")]),
        "",
        _img(figures, "fig09b", "SAAM sign convention"),
        "",
        "## Figs. 11–13: the hand experiment, simulated",
        "",
        f"{h['n']} samples at {_g(h['rate'])} Hz: rest, 360° about y, rest, 360° about z, rest (one "
        "turn in 4 s). The filter is `FilterParams.paper(alpha=α)` (first-order gyro rotor, fast "
        f"inverse square root, stateful); α = {_g(h['alpha'])} from the search below. "
        "Angle = eq. (19) on w against 2 arccos(w) of the truth.",
        "",
        *_table(("α", "orientation RMSE on the tuning recording"),
                [(_g(a), _d(e)) for a, e in res["hand_alpha_search"]]),
        "",
        *_table(("estimate", "sign jumps", "angle RMSE", "angle max", "angle RMSE, unit w",
                 "orientation RMSE", "orientation max", "max deviation of the norm from 1"),
                [(name, h[f"{name}_jumps"], _d(h[f"{name}_angle_rmse_deg"]),
                  _d(h[f"{name}_angle_max_deg"]), _d(h[f"{name}_unit_angle_rmse_deg"]),
                  _d(h[f"{name}_orientation_rmse_deg"]), _d(h[f"{name}_orientation_max_deg"]),
                  _g(h[f"{name}_norm_max_deviation"], 2))
                 for name in ("q_rs", "q_rs_stateful", "gyro", "cf_stateless", "cf_stateful")]),
        "",
        f"The filter's norm deviates from 1 by up to {_g(h['cf_stateful_norm_max_deviation'], 2)}: "
        "the renormalisation uses the fast inverse square root (one Newton step), whose error "
        "near 1 stays in the output. Near θ = 0, eq. (19) turns it into "
        f"{_d(math.degrees(2 * math.acos(1 - h['cf_stateful_norm_max_deviation'])))} "
        "(2 arccos(1 − ε)); the \"unit w\" column divides w by the exact norm first.",
        "",
        _img(figures, "fig11", "Fig. 11"), _img(figures, "fig12", "Fig. 12"),
        _img(figures, "fig13", "Fig. 13"),
        "",
        "## Tables 1 and 2: operation counts of the library's own kernels",
        "",
        "Counted by running the kernels (`rotorfusion.vectors.dcm.dcm_rotor`, `dcm_nwu`, "
        "`rotorfusion.filters.kernel.gyro_rotor`, `step`, `write_output`) rebuilt as Python "
        "(`rotorfusion._jit.rebuild`) on counting numbers (`rotorfusion.reproduce.opcount`); "
        "operations on constants only are not counted, nor branches on the configuration. "
        f"Sample: orientation (roll, pitch, yaw) = {tuple(t['sample']['euler_deg'])}°, gyro "
        f"{tuple(t['sample']['gyr'])} rad/s, dt = {t['sample']['dt']} s, noise-free acc/mag; "
        "configuration `FilterParams.paper()`. The counted step leaves the same state as the "
        f"compiled one (max difference {_g(t['step_max_state_difference'], 2)}). The paper's "
        "SAAM and FQA rows (cited from its ref. [42]) are not measured: the library's SAAM and "
        "FQA are array code for the comparison of Figs. 8–9, not scalar kernels.",
        "",
        *_table(("row", "paper + / × / / / √ / cos", *CATEGORIES.values()),
                [(name, _counts(t["paper_table1"][key], T1_KEYS)
                  if key in t["paper_table1"] else "—",
                  *[t["table1"][key].get(c, 0) for c in CATEGORIES])
                 for key, name in (("dcm_exact", "DCM rotor, exact 1/√ (eqs. 6–10)"),
                                   ("dcm_fast", "DCM rotor, fast 1/√"),
                                   ("dcm_full_exact", "q_rs incl. TRIAD and checks, exact 1/√"),
                                   ("dcm_full_fast", "q_rs incl. TRIAD and checks, fast 1/√"))]),
        "",
        *_table(("row", "paper + / × / / / √", *CATEGORIES.values()),
                [(name, _counts(t["paper_table2"][key], T2_KEYS)
                  if key in t["paper_table2"] else "—",
                  *[t["table2"][key].get(c, 0) for c in CATEGORIES])
                 for key, name in (("gyro_rotor", "gyro rotor, eq. (12)"),
                                   ("integration", "fast quaternion integration (step § 1)"),
                                   ("product", "prediction product q ⊗ q_ω"),
                                   ("complementary", "complementary filter: product + blend"),
                                   ("step", "whole step, paper configuration"),
                                   ("output", "output-frame product"),
                                   ("sample_total", "step + output"),
                                   ("default_step", "step + output, FilterParams() defaults"))]),
        "",
        "One sample of the filter (paper configuration), part by part:",
        "",
        *_table(("part", *CATEGORIES.values()),
                [(part, *[c.get(cat, 0) for cat in CATEGORIES])
                 for part, c in t["breakdown"].items()]),
        "",
        "The four branches of eq. (9) (exact 1/√):",
        "",
        *_table(("largest D_k", *CATEGORIES.values()),
                [(f"D_{k}", *[c.get(cat, 0) for cat in CATEGORIES])
                 for k, c in t["dcm_paths"]["exact"].items()]),
        "",
        "Per line of `step` (paper configuration, with the kernels each line calls):",
        "",
        *_table(("line", "section", "code", *CATEGORIES.values()),
                _step_rows(t["step_lines"], CATEGORIES)),
        "",
        "## The gyro update, eq. (14)",
        "",
        "Pure integration of noise-free body rates with exact rotors, on "
        "`rotorfusion.simulate.random_motion` (axes change all the time): eq. (14) as printed "
        "(q_ω ⊗ q) against q ⊗ q_ω, and the library's filter with α = 1 (paper configuration, "
        "first-order rotor).",
        "",
        *_table(("integration", "max error", "final error"),
                [("q_ω ⊗ q, eq. (14) as printed", _d(g["left_max_deg"]), _d(g["left_final_deg"])),
                 ("q ⊗ q_ω", f"{_g(g['right_max_deg'], 2)}°", f"{_g(g['right_final_deg'], 2)}°"),
                 ("library, α = 1, paper configuration", f"{_g(g['library_max_deg'], 2)}°", "")]),
        "",
        _img(figures, "gyro_update", "gyro update order"),
        "",
    ]
    return "\n".join(lines)

"""Smoke test of benchmarks/generalise.py on tiny simulated recordings (not BROAD), and its fold logic."""

from __future__ import annotations

import importlib
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from sim_broad import simulated_recording

import rotorfusion as rf

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
gen = importlib.import_module("generalise")


def _trials() -> list[rf.io.Recording]:
    """Two tiny 'trials' named like BROAD's, so that their groups come from the number."""
    out = []
    for seed, name in ((0, "02_tiny_rotation"), (1, "10_tiny_translation")):
        rec, _ = simulated_recording(4.0, 50.0, seed=seed)
        out.append(rf.io.Recording(gyr=rec.gyr, acc=rec.acc, mag=rec.mag, rate=rec.rate,
                                   ref_quat=rec.ref_quat, movement=rec.movement, name=name))
    return out


def test_generalise_harness_runs_on_tiny_simulations():
    trials = _trials()
    conds = [c for c in gen.BROAD_CONDITIONS if c.name in ("plain", "6-axis", "bias+2dps z")]
    extra_rec, _ = simulated_recording(3.0, 50.0, seed=2)
    extra = gen.Case("tiny sim", "seed 2", "sim", extra_rec,
                     {"early": np.arange(len(extra_rec)) < 100,
                      "late": np.arange(len(extra_rec)) >= len(extra_rec) - 100})
    mx, summary, notes = gen.run(trials, broad_conditions=conds, sim_conditions=(),
                                 extra_cases=[extra], threads=1)
    n_points = math.prod(len(v) for v in gen.GRID.values())
    assert len(mx.points["ours_online"]) == n_points
    assert len(mx.cases) == len(trials) * len(conds) + 1
    # the centre is the default, so the in-sample row is the plain default filter
    assert mx.points["ours_online"][mx.centre["ours_online"]] == {
        k: getattr(gen.PARAMS_ONLINE, k) for k in gen.GRID}
    rec = trials[0]
    direct = rf.metrics.rmse(rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate).quat,
                             rec.ref_quat, rec.movement)
    i = mx.cases.index(("plain", rec.name, "rotation"))
    assert mx.value("ours_online", i) == pytest.approx(direct.total_deg, rel=1e-12)
    rows = {r["condition"]: r for r in summary["rows"]}
    assert set(rows) == {"plain", "6-axis", "bias+2dps z", "tiny sim"}
    assert rows["6-axis"]["metric"] == "inclination_deg"
    assert len(summary["folds"]["ours_online"]["loo"]) == 2
    assert {f["group"] for f in summary["folds"]["ours_offline"]["logo"]} == {"rotation",
                                                                           "translation"}
    assert len(summary["folds_balanced"]["ours_online"]["logo"]) == 2
    for r in rows.values():
        for m in mx.results:
            assert np.isfinite(r["mean"][m][r["metric"]])
        if r["broad"]:
            assert np.isfinite(r["loo"]["online"])
            assert np.isfinite(r["logo"]["offline"])
    assert set(rows["tiny sim"]["segments"]["ours_online"]) == {"early", "late"}
    md = gen.render_markdown(summary, mx, {"packages": {}}, command="test",
                             conditions=conds, with_vqf="vqf_online" in mx.results,
                             with_folds=True, notes=notes, data_dir="none")
    assert "## Main table" in md
    assert "## Folds with every condition weighted alike" in md
    assert "| plain | total | 2 |" in md


def test_generalise_quick_without_peers():
    mx, summary, _ = gen.run(_trials()[:1], quick=True, with_vqf=False,
                             broad_conditions=gen.BROAD_CONDITIONS[:1], sim_conditions=(), threads=1)
    assert set(mx.results) == {"ours_online", "ours_offline"}
    assert summary["folds"] == {}
    lines = gen.main_table(summary, with_vqf=False, with_folds=False)
    assert "vqf" not in lines[0]


def test_folds_pick_the_best_point_on_the_training_trials():
    # three trials in two groups, two points: point 1 is better on trial a, point 0 on b and c
    mx = gen.Matrix(points={"m": [{"tau": 1.0}, {"tau": 2.0}]}, centre={"m": 0})
    values = {"a": (5.0, 1.0), "b": (1.0, 2.0), "c": (1.0, 1.5)}
    groups = {"a": "rotation", "b": "rotation", "c": "magnets"}
    mx.results["m"] = []
    for t, (v0, v1) in values.items():
        mx.cases.append(("plain", t, groups[t]))
        mx.results["m"].append([{"all": [v, 0.0, 0.0]} for v in (v0, v1)])
    fl = gen.folds(mx, "m", gen.BROAD_CONDITIONS[:1])
    # LOO: without a, point 0 wins (1+1 < 2+1.5); without b: 5+1 > 1+1.5 → 1; without c: 6 > 3 → 1
    assert [f["point"] for f in fl["loo"]] == [0, 1, 1]
    # LOGO: rotation held out → trained on c → point 0; magnets held out → a, b → point 1
    assert {f["group"]: f["point"] for f in fl["logo"]} == {"rotation": 0, "magnets": 1}
    cond = gen.BROAD_CONDITIONS[0]
    assert gen.fold_score(mx, "m", fl["loo"], cond) == pytest.approx((5.0 + 2.0 + 1.5) / 3)
    assert gen.fold_score(mx, "m", fl["logo"], cond) == pytest.approx((5.0 + 1.0 + 1.5) / 3)


def test_balanced_folds_weigh_every_condition_alike():
    # point 1 is twice as bad on the plain trials and 7 % better on the uncalibrated ones: the
    # plain mean (1 + 30 against 2 + 28) picks it, each condition divided by its own mean does
    # not (0.67 + 1.03 against 1.33 + 0.97)
    mx = gen.Matrix(points={"m": [{"tau": 1.0}, {"tau": 2.0}]}, centre={"m": 0})
    mx.results["m"] = []
    conds = [c for c in gen.BROAD_CONDITIONS if c.name in ("plain", "uncalibrated mag")]
    for t, g in (("a", "rotation"), ("b", "magnets"), ("c", "magnets")):
        for cond, (v0, v1) in zip(conds, ((1.0, 2.0), (30.0, 28.0)), strict=True):
            mx.cases.append((cond.name, t, g))
            mx.results["m"].append([{"all": [v, 0.0, 0.0]} for v in (v0, v1)])
    plain = gen.folds(mx, "m", conds)
    balanced = gen.folds(mx, "m", conds, balanced=True)
    assert {f["point"] for k in ("loo", "logo") for f in plain[k]} == {1}
    assert {f["point"] for k in ("loo", "logo") for f in balanced[k]} == {0}
    # a failed run (NaN) still counts as infinitely bad, not as a missing value
    mx.results["m"][0][0]["all"][0] = float("nan")
    assert {f["point"] for f in gen.folds(mx, "m", conds, balanced=True)["logo"]
            if "a" not in f["held_out"]} == {1}


def test_grid_points_drop_unknown_fields_and_find_the_default():
    notes: list[str] = []
    points, centre = gen.grid_points({"tau": (1.0, 2.0, 4.0), "no_such_field": (1, 2)},
                                     rf.FilterParams(), notes)
    assert points == [{"tau": 1.0}, {"tau": 2.0}, {"tau": 4.0}]
    assert centre == 1
    assert any("no_such_field" in n for n in notes)

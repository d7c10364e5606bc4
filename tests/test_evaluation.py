"""The evaluation API: evaluate_recording / evaluate_trials against independent computations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from sim_broad import simulated_recording, write_broad_file, write_trials_json

import rotorfusion as rf
from rotorfusion import evaluation, peers
from rotorfusion.io import Recording


@pytest.fixture(scope="module")
def recs() -> list[Recording]:
    return [simulated_recording(duration=6.0, rate=100.0, seed=s)[0] for s in (21, 22)]


def _rmse_scipy(q: np.ndarray, rec: Recording) -> float:
    use = rec.movement & np.isfinite(rec.ref_quat).all(axis=1)
    ang = (Rotation.from_quat(q[use], scalar_first=True)
           * Rotation.from_quat(rec.ref_quat[use], scalar_first=True).inv()).magnitude()
    return float(np.degrees(np.sqrt(np.mean(ang**2))))


def test_evaluate_recording_matches_independent_rmse(recs: list[Recording]) -> None:
    rec = recs[0]
    params = rf.FilterParams(tau=0.5)
    q = rf.fuse(rec.gyr, rec.acc, rec.mag, rate=rec.rate, params=params).quat
    r = evaluation.evaluate_recording(rec, params)
    assert r.total_deg == pytest.approx(_rmse_scipy(q, rec), rel=1e-9)
    assert r.n_samples == int(rec.movement.sum())
    assert r.total_deg < 2.0  # the filter tracks the simulated motion


def test_evaluate_recording_needs_reference(recs: list[Recording]) -> None:
    rec = recs[0]
    bare = Recording(gyr=rec.gyr, acc=rec.acc, mag=rec.mag, rate=rec.rate, name="bare")
    with pytest.raises(ValueError, match="bare has no reference"):
        evaluation.evaluate_recording(bare)
    with pytest.raises(TypeError, match="Recording"):
        evaluation.evaluate_recording(rec.gyr)


def test_evaluate_trials_several_param_sets_and_means(recs: list[Recording]) -> None:
    sets = {"fast": rf.FilterParams(tau=0.2), "slow": rf.FilterParams(tau=5.0)}
    ev = evaluation.evaluate_trials(recs, sets)
    assert ev.methods == ("fast", "slow")
    assert [t.name for t in ev.trials] == [r.name for r in recs]
    for label, p in sets.items():
        per = [evaluation.evaluate_recording(r, p) for r in recs]
        assert [t.results[label] for t in ev.trials] == per
        assert ev.mean(label).total_deg == pytest.approx(np.mean([x.total_deg for x in per]))
    with pytest.raises(ValueError, match="unknown method"):
        ev.mean("nope")


def test_evaluate_trials_runs_peers_on_same_data(recs: list[Recording]) -> None:
    if not peers.select_peers(["vqf"])[0].available:
        pytest.skip("vqf is not installed")
    ev = evaluation.evaluate_trials(recs[:1], peers=["vqf"])
    assert ev.methods == (evaluation.OURS, "vqf")
    q = peers.run_peer("vqf", recs[0])
    assert ev.trials[0].results["vqf"].total_deg == pytest.approx(_rmse_scipy(q, recs[0]), rel=1e-9)


def test_evaluate_trials_missing_peer_is_listed(recs: list[Recording],
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "imufusion" else real(name, *a))
    ev = evaluation.evaluate_trials(recs[:1], peers=["imufusion"])
    assert ev.methods == (evaluation.OURS,)
    assert "imufusion" in ev.unavailable
    assert "peer imufusion skipped" in evaluation.format_table(ev)


def test_evaluate_trials_from_folder_with_groups(tmp_path: Path, recs: list[Recording]) -> None:
    for name, rec in zip(("a_trial", "b_trial"), recs, strict=True):
        write_broad_file(tmp_path / f"{name}.hdf5", rec, nan_rows=slice(300, 320))
    write_trials_json(tmp_path, {"a_trial": ["all_trials", "undisturbed", "rotation"],
                                 "b_trial": ["all_trials", "disturbed", "tapping"]})
    ev = evaluation.evaluate_trials([tmp_path], keep_errors=True)
    assert [(t.name, t.group) for t in ev.trials] == [("a_trial", "undisturbed"), ("b_trial", "tapping")]
    groups = ev.group_means()
    assert list(groups) == ["undisturbed", "tapping"]
    for group, trial in zip(groups, ev.trials, strict=True):  # one trial per group: mean = value
        assert groups[group][evaluation.OURS].total_deg == trial.results[evaluation.OURS].total_deg
    t = ev.trials[0]
    assert t.errors is not None
    assert np.isnan(t.errors[evaluation.OURS].total_deg[300:320]).all()
    assert t.results[evaluation.OURS].n_samples == int(recs[0].movement.sum()) - 20
    json.dumps(ev.to_dict())  # serialisable


def test_evaluate_trials_bad_arguments(recs: list[Recording]) -> None:
    with pytest.raises(TypeError, match="params"):
        evaluation.evaluate_trials(recs, params={"x": 1.0})
    with pytest.raises(TypeError, match="paths or Recordings"):
        evaluation.evaluate_trials([1.0])
    with pytest.raises(ValueError, match="unknown peer"):
        evaluation.evaluate_trials(recs, peers=["kalman"])
    with pytest.raises(ValueError, match="unique"):
        evaluation.evaluate_trials(recs, {"vqf": rf.FilterParams()}, peers=["vqf"])


def test_format_table_lists_every_trial_and_mean(recs: list[Recording]) -> None:
    ev = evaluation.evaluate_trials(recs)
    text = evaluation.format_table(ev)
    for rec in recs:
        assert rec.name in text
    mean = ev.mean(evaluation.OURS)
    assert "mean (2 trials)" in text
    assert f"{mean.total_deg:8.3f}" in text


def test_plot_trial_writes_png(tmp_path: Path, recs: list[Recording]) -> None:
    pytest.importorskip("matplotlib")
    ev = evaluation.evaluate_trials(recs[:1], keep_errors=True)
    out = evaluation.plot_trial(ev.trials[0], tmp_path / "sub" / "t.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="keep_errors"):
        evaluation.plot_trial(evaluation.evaluate_trials(recs[:1]).trials[0], tmp_path / "x.png")


def test_evaluate_trials_accepts_callable_methods(recs: list[Recording]) -> None:
    ev = evaluation.evaluate_trials(recs, {"truth": lambda rec: rec.ref_quat,
                                           "ours": rf.FilterParams()})
    assert ev.methods == ("truth", "ours")
    assert ev.mean("truth").total_deg == pytest.approx(0.0, abs=1e-5)
    assert list(ev.params) == ["ours"]
    with pytest.raises(ValueError, match="q_est"):
        evaluation.evaluate_trials(recs, {"bad": lambda rec: rec.ref_quat[:-1]})

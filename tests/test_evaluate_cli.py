"""``rotorfusion evaluate`` end to end, in a subprocess, on small BROAD-layout files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from sim_broad import simulated_recording, write_broad_file, write_trials_json

import rotorfusion as rf
from rotorfusion import evaluation, peers
from rotorfusion.io import load_broad

pytest.importorskip("h5py")


def _cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "rotorfusion", "evaluate", *map(str, args)],
                          capture_output=True, text=True, timeout=300, check=False)


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("broad")
    for seed, name in ((31, "01_sim_rotation"), (32, "24_sim_tapping")):
        rec, _ = simulated_recording(duration=5.0, rate=100.0, seed=seed)
        write_broad_file(d / f"{name}.hdf5", rec, nan_rows=slice(250, 260))
    write_trials_json(d, {"01_sim_rotation": ["all_trials", "undisturbed", "rotation"],
                          "24_sim_tapping": ["all_trials", "disturbed", "tapping"]})
    return d


def test_evaluate_cli_table_and_json(folder: Path, tmp_path: Path) -> None:
    out = tmp_path / "res.json"
    proc = _cli(folder, "--preset", "paper", "--tau", "0.7", "--json", out, "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert "01_sim_rotation" in proc.stdout
    assert "tapping" in proc.stdout
    assert "mean (2 trials)" in proc.stdout
    data = json.loads(out.read_text())
    label = "rotorfusion (paper)"
    assert data["methods"] == [label]
    assert data["params"][label] == rf.FilterParams.paper(tau=0.7).to_dict()
    # the numbers are those of the Python API on the same file
    rec = load_broad(folder / "01_sim_rotation.hdf5")
    expected = evaluation.evaluate_recording(rec, rf.FilterParams.paper(tau=0.7))
    got = data["trials"][0]["results"][label]
    assert data["trials"][0]["group"] == "undisturbed"
    assert got["total_deg"] == pytest.approx(expected.total_deg, rel=1e-12)
    assert got["n_samples"] == expected.n_samples
    mean = sum(t["results"][label]["total_deg"] for t in data["trials"]) / 2
    assert data["mean"][label]["total_deg"] == pytest.approx(mean, rel=1e-12)


def test_evaluate_cli_params_file_peer_and_plot(folder: Path, tmp_path: Path) -> None:
    if not peers.select_peers(["vqf"])[0].available:
        pytest.skip("vqf is not installed")
    pytest.importorskip("matplotlib")
    params = tmp_path / "p.json"
    params.write_text(json.dumps({"params": {"tau": 2.0, "gyro_rotor": "exact"}}))
    plots = tmp_path / "plots"
    proc = _cli(folder / "01_sim_rotation.hdf5", "--params", params, "--peer", "vqf",
                "--plot", plots, "--json", tmp_path / "r.json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["methods"] == ["rotorfusion", "vqf"]
    assert data["params"]["rotorfusion"]["tau"] == 2.0
    assert data["trials"][0]["results"]["vqf"]["total_deg"] < 5.0
    assert (plots / "01_sim_rotation.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(("args", "message"), [
    (["missing_dir_xyz"], "no such file or folder"),
    (["{folder}", "--params", "{tmp}/bad.json"], "not valid JSON"),
    (["{folder}", "--params", "{tmp}/unknown.json"], "unknown filter parameter"),
    (["{tmp}/broken.hdf5"], "missing dataset"),
    (["{tmp}"], "contains no .hdf5"),
])
def test_evaluate_cli_errors(folder: Path, tmp_path: Path, args: list[str], message: str) -> None:
    (tmp_path / "bad.json").write_text("{not json")
    (tmp_path / "unknown.json").write_text(json.dumps({"tau": 1.0, "gain": 3}))
    rec, _ = simulated_recording(duration=1.0, rate=50.0, seed=1)
    if "{tmp}/broken.hdf5" in args:
        write_broad_file(tmp_path / "broken.hdf5", rec, skip=("opt_quat",))
    else:
        (tmp_path / "empty").mkdir()
    proc = _cli(*(a.format(folder=folder, tmp=tmp_path) for a in args))
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("rotorfusion: error:")
    assert message in lines[0]


def test_evaluate_cli_rejects_bad_tau(folder: Path) -> None:
    proc = _cli(folder, "--tau", "-1")
    assert proc.returncode == 2
    assert "must be positive" in proc.stderr

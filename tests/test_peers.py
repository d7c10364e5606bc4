"""The peer adapters against simulated truth: each must come out sensor-to-ENU (or the recording's
frame) within a few degrees, which a 90° or 180° convention slip can never pass."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from sim_broad import simulated_recording

from rotorfusion import peers
from rotorfusion.io import Recording

NAMES = [p.name for p in peers.PEERS]


@pytest.fixture(scope="module")
def sim() -> tuple[Recording, np.ndarray]:
    # not 100 Hz: imufusion's default sample rate, which would hide a missing sample period
    return simulated_recording(duration=12.0, rate=250.0, seed=11)


def _angles_deg(q: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.degrees((Rotation.from_quat(q, scalar_first=True).inv()
                       * Rotation.from_quat(truth, scalar_first=True)).magnitude())


def _require(name: str) -> peers.Peer:
    peer = peers.select_peers([name])[0]
    if not peer.available:
        pytest.skip(f"{peer.package} is not installed")
    return peer


@pytest.mark.parametrize("name", NAMES)
def test_peer_matches_truth_in_enu(name: str, sim: tuple[Recording, np.ndarray]) -> None:
    peer = _require(name)
    rec, truth = sim
    q = peers.run_peer(peer, rec)
    assert q.shape == (len(rec), 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    err = _angles_deg(q, truth)
    settled = err[len(err) // 4:]
    assert settled.max() < 5.0, f"{name}: max error {settled.max():.2f}°"
    assert np.median(settled) < 2.0, f"{name}: median error {np.median(settled):.2f}°"


@pytest.mark.parametrize("name", NAMES)
def test_peer_six_axis_inclination(name: str, sim: tuple[Recording, np.ndarray]) -> None:
    peer = _require(name)
    rec, truth = sim
    q = peer.run(rec.gyr, rec.acc, None, rate=rec.rate)
    # without a magnetometer only the inclination is observable: compare the up direction
    up_est = Rotation.from_quat(q, scalar_first=True).inv().apply([0.0, 0.0, 1.0])
    up_true = Rotation.from_quat(truth, scalar_first=True).inv().apply([0.0, 0.0, 1.0])
    tilt = np.degrees(np.arccos(np.clip(np.sum(up_est * up_true, axis=1), -1, 1)))
    assert tilt[len(tilt) // 4:].max() < 5.0


@pytest.mark.parametrize("name", ["vqf", "madgwick"])
def test_run_peer_returns_recording_frame(name: str) -> None:
    _require(name)
    rec, truth = simulated_recording(duration=8.0, rate=100.0, seed=12, frame="NED")
    err = _angles_deg(peers.run_peer(name, rec), truth)
    assert err[len(err) // 4:].max() < 5.0


def test_run_peer_with_timestamps_uses_median_rate() -> None:
    peer = _require("mahony")  # continuous in the rate (vqf's rest timers are not)
    rec, _ = simulated_recording(duration=4.0, rate=100.0, seed=13)
    stamped = Recording(gyr=rec.gyr, acc=rec.acc, mag=rec.mag, timestamps=rec.time + 5.0,
                        ref_quat=rec.ref_quat)
    np.testing.assert_allclose(peers.run_peer(peer, stamped), peers.run_peer(peer, rec), atol=1e-9)


def test_missing_package_is_reported_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "ahrs" else real(name, *a))
    missing = peers.unavailable_peers()
    not_installed = {p.name for p in peers.PEERS if real(p.module) is None}  # bench extra absent
    assert set(missing) == {"madgwick", "mahony"} | not_installed
    assert "pip install ahrs" in missing["madgwick"]
    assert {p.name for p in peers.available_peers()}.isdisjoint(missing)
    rec, _ = simulated_recording(duration=1.0, rate=50.0, seed=1)
    with pytest.raises(ModuleNotFoundError, match="ahrs"):
        peers.run_peer("madgwick", rec)


def test_unknown_peer_name() -> None:
    with pytest.raises(ValueError, match="unknown peer 'kalman'"):
        peers.select_peers(["kalman"])
    assert peers.select_peers(["VQF"])[0].name == "vqf"  # case-insensitive


def test_peer_bad_input() -> None:
    _require("vqf")
    with pytest.raises(ValueError, match="acc"):
        peers.vqf_online(np.zeros((5, 3)), np.zeros((4, 3)), rate=100.0)
    with pytest.raises(ValueError, match="rate"):
        peers.vqf_online(np.zeros((5, 3)), np.ones((5, 3)), rate=-1.0)
    with pytest.raises(TypeError, match="Recording"):
        peers.run_peer("vqf", np.zeros((5, 3)))


def test_peer_version_of_installed_package() -> None:
    peer = _require("vqf")
    version = peers.peer_version(peer)
    assert isinstance(version, str)
    assert version[0].isdigit()

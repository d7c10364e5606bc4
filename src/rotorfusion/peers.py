"""Other orientation filters, run on the same data and converted to our convention.

Each adapter takes ``gyr, acc, mag`` (N, 3) in rad/s, m/s², µT (``mag`` may be None for 6-axis)
and the sampling rate in Hz, and returns sensor-to-earth quaternions (N, 4), scalar-first, in the
**ENU** frame, whatever the peer's own convention:

============  =====================  ===========================================================
name          package                what runs, and the conversion
============  =====================  ===========================================================
vqf           vqf                    ``VQF(1/rate).updateBatch`` (online, defaults); ENU already
offlineVQF    vqf                    ``offlineVQF(..., Ts=1/rate)`` (acausal, defaults); ENU
imufusion     imufusion              ``Ahrs()`` with its defaults, sample period ``1/rate``, fed
                                     deg/s and g, one sample per call; output NWU → ENU
madgwick      ahrs                   ``Madgwick(gain=0.12).updateMARG`` per sample (BROAD's
                                     shared β), started from the first acc/mag sample; NWU → ENU
mahony        ahrs                   ``Mahony(k_P=0.74, k_I=0.0012).updateMARG`` per sample
                                     (BROAD's shared gains), started likewise; ENU already
============  =====================  ===========================================================

The conventions were read from the peers' code and are verified by ``tests/test_peers.py`` on a
simulated motion with known orientation: imufusion 1.3.3 ignores the ``convention`` keyword of
``AhrsSettings`` and outputs NWU; ahrs' Madgwick aligns the horizontal field with the earth x axis
and gravity with +z (NWU) and its batch mode starts from an NED ``ecompass`` attitude that does not
match (so we loop ourselves); ahrs' Mahony aligns the field with +y (ENU). A missing package makes
a peer *unavailable* (:func:`unavailable_peers`), never an import error here.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import vectors
from ._validation import FloatArray, check_positive_finite, check_samples
from .conventions import Frame, change_frame
from .io.recording import Recording

__all__ = [
    "MADGWICK_BETA",
    "MAHONY_KI",
    "MAHONY_KP",
    "PEERS",
    "Peer",
    "available_peers",
    "imufusion_ahrs",
    "madgwick_ahrs",
    "mahony_ahrs",
    "peer_version",
    "run_peer",
    "select_peers",
    "unavailable_peers",
    "vqf_offline",
    "vqf_online",
]

#: Madgwick gain β (rad/s) of the BROAD case study: the best single value over all 39 trials.
MADGWICK_BETA = 0.12
#: Mahony gains of the BROAD case study (proportional 1/s, integral 1/s²).
MAHONY_KP = 0.74
MAHONY_KI = 0.0012

STANDARD_GRAVITY = 9.80665  # m/s², to feed imufusion g


def _inputs(gyr: Any, acc: Any, mag: Any, rate: Any) -> tuple[FloatArray, FloatArray,
                                                            FloatArray | None, float]:
    g = np.ascontiguousarray(check_samples(gyr, "gyr"))
    n = g.shape[0]
    a = np.ascontiguousarray(check_samples(acc, "acc", n))
    m = None if mag is None else np.ascontiguousarray(check_samples(mag, "mag", n))
    return g, a, m, check_positive_finite(rate, "rate")


def vqf_online(gyr: Any, acc: Any, mag: Any = None, *, rate: float) -> FloatArray:
    """vqf's online filter with its default parameters, sensor-to-ENU quaternions (N, 4).

    Parameters
    ----------
    gyr, acc, mag : array_like (N, 3)
        rad/s, m/s², µT (``mag`` None: the 6D estimate).
    rate : float
        Sampling rate, Hz.
    """
    from vqf import VQF

    g, a, m, rate = _inputs(gyr, acc, mag, rate)
    out = VQF(1.0 / rate).updateBatch(g, a, m)
    return np.asarray(out["quat6D" if m is None else "quat9D"], dtype=float)


def vqf_offline(gyr: Any, acc: Any, mag: Any = None, *, rate: float) -> FloatArray:
    """vqf's offline (acausal) filter with its default parameters, sensor-to-ENU (N, 4).

    Parameters as in :func:`vqf_online`.
    """
    from vqf import offlineVQF

    g, a, m, rate = _inputs(gyr, acc, mag, rate)
    out = offlineVQF(g, a, m, 1.0 / rate)
    return np.asarray(out["quat6D" if m is None else "quat9D"], dtype=float)


def imufusion_ahrs(gyr: Any, acc: Any, mag: Any = None, *, rate: float) -> FloatArray:
    """x-io Fusion (``imufusion.Ahrs``) with its default settings, sensor-to-ENU (N, 4).

    The sample period is set to ``1/rate``; gyroscope samples are fed in deg/s and accelerometer
    samples in g (``STANDARD_GRAVITY``), as imufusion expects; the magnetometer in µT (only its
    direction matters). imufusion outputs NWU (its default, and the ``convention`` keyword of
    ``AhrsSettings`` is ignored by version 1.3.3), converted here to ENU.

    Parameters as in :func:`vqf_online`.
    """
    import imufusion

    g, a, m, rate = _inputs(gyr, acc, mag, rate)
    ahrs = imufusion.Ahrs()
    ahrs.set_sample_period(1.0 / rate)
    g_dps = np.degrees(g)
    a_g = a / STANDARD_GRAVITY
    out = np.empty((g.shape[0], 4))
    if m is None:
        for i in range(g.shape[0]):
            ahrs.update_no_magnetometer(g_dps[i], a_g[i])
            out[i] = ahrs.get_quaternion()
    else:
        for i in range(g.shape[0]):
            ahrs.update(g_dps[i], a_g[i], m[i])
            out[i] = ahrs.get_quaternion()
    return change_frame(out, Frame.NWU, Frame.ENU)


def _ahrs_loop(filt: Any, q0: FloatArray, g: FloatArray, a: FloatArray,
               m: FloatArray | None) -> FloatArray:
    # Like BROAD's runner: start from the first measurement, then update with every sample
    # (sample 0 included) and record the state after each update.
    out = np.empty((g.shape[0], 4))
    q = q0
    if m is None:
        for i in range(g.shape[0]):
            q = filt.updateIMU(q, g[i], a[i])
            out[i] = q
    else:
        for i in range(g.shape[0]):
            q = filt.updateMARG(q, g[i], a[i], m[i])
            out[i] = q
    return out


def _start(a: FloatArray, m: FloatArray | None, frame: Frame) -> FloatArray:
    """First attitude from the first sample, in the peer's own earth frame."""
    q = vectors.tilt(a[0], frame=frame) if m is None else vectors.dcm(a[0], m[0], frame=frame)
    q = np.asarray(q, dtype=float).reshape(4)
    if not np.isfinite(q).all():
        return np.array([1.0, 0.0, 0.0, 0.0])
    return q


def madgwick_ahrs(gyr: Any, acc: Any, mag: Any = None, *, rate: float,
                  beta: float = MADGWICK_BETA) -> FloatArray:
    """Madgwick's gradient-descent filter from the ``ahrs`` package, sensor-to-ENU (N, 4).

    ahrs' Madgwick works in NWU (gravity +z, horizontal field +x) with sensor-to-earth
    quaternions; its batch mode would start from an NED attitude, so the samples are fed one by
    one from an NWU start computed from the first acc/mag sample (as BROAD's case study does).

    Parameters
    ----------
    gyr, acc, mag : array_like (N, 3)
        rad/s, m/s², µT (``mag`` None: the IMU variant).
    rate : float
        Sampling rate, Hz.
    beta : float, default 0.12
        Gain β, rad/s (BROAD's best shared value).
    """
    from ahrs.filters import Madgwick

    g, a, m, rate = _inputs(gyr, acc, mag, rate)
    filt = Madgwick(frequency=rate, gain=check_positive_finite(beta, "beta"))
    q = _ahrs_loop(filt, _start(a, m, Frame.NWU), g, a, m)
    return change_frame(q, Frame.NWU, Frame.ENU)


def mahony_ahrs(gyr: Any, acc: Any, mag: Any = None, *, rate: float, k_p: float = MAHONY_KP,
                k_i: float = MAHONY_KI) -> FloatArray:
    """Mahony's explicit complementary filter from the ``ahrs`` package, sensor-to-ENU (N, 4).

    ahrs' Mahony aligns gravity with +z and the horizontal field with +y, i.e. ENU. Its gains
    have the same meaning as in the C code of Mahony's filter used by BROAD (correction ``k_p e + k_i ∫e``
    with ``e`` the cross product of measured and estimated directions).

    Parameters
    ----------
    gyr, acc, mag : array_like (N, 3)
        rad/s, m/s², µT (``mag`` None: the IMU variant).
    rate : float
        Sampling rate, Hz.
    k_p, k_i : float
        Proportional (1/s) and integral (1/s²) gains; BROAD's shared values by default.
    """
    from ahrs.filters import Mahony

    g, a, m, rate = _inputs(gyr, acc, mag, rate)
    if not (np.isfinite(k_p) and k_p > 0):
        raise ValueError(f"k_p must be positive and finite, got {k_p!r}")
    if not (np.isfinite(k_i) and k_i >= 0):
        raise ValueError(f"k_i must be non-negative and finite, got {k_i!r}")
    filt = Mahony(frequency=rate, k_P=float(k_p), k_I=float(k_i))
    return _ahrs_loop(filt, _start(a, m, Frame.ENU), g, a, m)


@dataclass(frozen=True)
class Peer:
    """One comparison filter.

    Attributes
    ----------
    name : str
        Label in tables (``"vqf"``, ``"offlineVQF"``, ``"imufusion"``, ``"madgwick"``, ``"mahony"``).
    package : str
        The distribution that provides it (what ``pip install`` needs).
    module : str
        The module imported to run it.
    settings : str
        The settings used, in words.
    run : callable
        ``run(gyr, acc, mag, *, rate) -> (N, 4)`` sensor-to-ENU quaternions.
    """

    name: str
    package: str
    module: str
    settings: str
    run: Callable[..., FloatArray]

    @property
    def available(self) -> bool:
        """Whether the peer's module can be imported."""
        return importlib.util.find_spec(self.module) is not None


#: Every peer, in table order.
PEERS: tuple[Peer, ...] = (
    Peer("vqf", "vqf", "vqf", "VQF online (updateBatch), defaults", vqf_online),
    Peer("offlineVQF", "vqf", "vqf", "offlineVQF, defaults", vqf_offline),
    Peer("imufusion", "imufusion", "imufusion", "Ahrs defaults (gain 0.5), per sample", imufusion_ahrs),
    Peer("madgwick", "ahrs", "ahrs", f"ahrs Madgwick, beta={MADGWICK_BETA}, per sample", madgwick_ahrs),
    Peer("mahony", "ahrs", "ahrs", f"ahrs Mahony, k_P={MAHONY_KP}, k_I={MAHONY_KI}, per sample",
         mahony_ahrs),
)
_BY_NAME = {p.name.lower(): p for p in PEERS}


def _peer(name: str) -> Peer:
    if not isinstance(name, str):
        raise TypeError(f"peer name must be a str, got {type(name).__name__}")
    try:
        return _BY_NAME[name.lower()]
    except KeyError:
        raise ValueError(f"unknown peer {name!r}; known: {[p.name for p in PEERS]}") from None


def select_peers(names: Iterable[str] | None = None) -> list[Peer]:
    """The peers called ``names`` (case-insensitive), all of :data:`PEERS` by default."""
    return list(PEERS) if names is None else [_peer(n) for n in names]


def available_peers(names: Iterable[str] | None = None) -> list[Peer]:
    """The peers among ``names`` (all by default) whose package is installed."""
    return [p for p in select_peers(names) if p.available]


def unavailable_peers(names: Iterable[str] | None = None) -> dict[str, str]:
    """Peer name → why it cannot run (``"package 'ahrs' is not installed"``), for those missing."""
    return {p.name: f"package {p.package!r} is not installed (pip install {p.package})"
            for p in select_peers(names) if not p.available}


def peer_version(peer: Peer | str) -> str | None:
    """Installed version of the peer's package, or None."""
    p = peer if isinstance(peer, Peer) else _peer(peer)
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(p.package)
    except PackageNotFoundError:
        return None


def run_peer(peer: Peer | str, recording: Recording) -> FloatArray:
    """Run one peer on a :class:`Recording`; sensor-to-earth quaternions (N, 4) in its frame.

    A recording with timestamps is run at the rate ``1 / median(diff(timestamps))`` (the peers
    need a constant sampling rate).

    Raises
    ------
    ModuleNotFoundError
        If the peer's package is missing (check :attr:`Peer.available` first).
    """
    p = peer if isinstance(peer, Peer) else _peer(peer)
    if not isinstance(recording, Recording):
        raise TypeError(f"recording must be a Recording, got {type(recording).__name__}")
    if recording.rate is not None:
        rate = recording.rate
    else:
        rate = 1.0 / float(np.median(np.diff(recording.time)))
    if not p.available:
        raise ModuleNotFoundError(unavailable_peers([p.name])[p.name], name=p.module)
    q = p.run(recording.gyr, recording.acc, recording.mag, rate=rate)
    return q if recording.frame.upper() == "ENU" else change_frame(q, Frame.ENU, recording.frame)

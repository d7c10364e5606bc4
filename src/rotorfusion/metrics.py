"""Orientation error metrics as defined by the BROAD benchmark (Laidig et al., Data 2021, 6(7):72).

The error of an estimate ``q_est`` against a reference ``q_ref`` (both sensor-to-earth, same earth
frame, z axis vertical) is the error quaternion expressed in the *earth* frame,

    e = q_est ⊗ q_ref⁻¹,

so that ``q_est = e ⊗ q_ref``: ``e`` is the rotation of the earth frame that carries the reference
attitude onto the estimate. From its scalar part ``e_w`` and vertical part ``e_z``:

* total error        ``2·arccos(|e_w|)``            (the whole rotation angle of ``e``),
* heading error      ``2·arctan(|e_z / e_w|)``      (the rotation about the vertical),
* inclination error  ``2·arccos(√(e_w² + e_z²))``   (the rotation about a horizontal axis),

with ``e = e_heading ⊗ e_inclination`` (a rotation about the vertical after one about a horizontal
axis). All three are insensitive to the sign of either quaternion. An RMSE is taken over the samples
that count (BROAD's ``movement``), skipping samples whose reference is NaN, in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import quaternion as quat
from ._validation import FloatArray, check_quaternions

__all__ = ["ErrorRmse", "SampleErrors", "error_quaternion", "mean_rmse", "rmse", "rmse_of", "sample_errors"]


@dataclass(frozen=True)
class SampleErrors:
    """Per-sample orientation errors, degrees; NaN where the reference (or estimate) is NaN.

    Attributes
    ----------
    total_deg, heading_deg, inclination_deg : ndarray (N,)
        Total, heading and inclination error of every sample, in ``[0, 180]`` degrees.
    """

    total_deg: FloatArray
    heading_deg: FloatArray
    inclination_deg: FloatArray

    def __len__(self) -> int:
        return int(self.total_deg.shape[0])


@dataclass(frozen=True)
class ErrorRmse:
    """Root-mean-square orientation errors of one estimate against a reference, degrees.

    Attributes
    ----------
    total_deg, heading_deg, inclination_deg : float
        RMSE of the total, heading and inclination error, degrees. NaN when no sample counted,
        or when the estimate is NaN at a counted sample (a filter failure is not hidden).
    n_samples : int
        Number of samples that entered the RMSE (selected and with a finite reference).
    """

    total_deg: float
    heading_deg: float
    inclination_deg: float
    n_samples: int

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-serialisable dict."""
        return {"total_deg": self.total_deg, "heading_deg": self.heading_deg,
                "inclination_deg": self.inclination_deg, "n_samples": self.n_samples}


def _check_pair(q_est: Any, q_ref: Any) -> tuple[FloatArray, FloatArray]:
    est = check_quaternions(q_est, "q_est")
    ref = check_quaternions(q_ref, "q_ref")
    if est.ndim != 2 or ref.shape != est.shape:
        raise ValueError(f"q_est and q_ref must both have shape (N, 4), got {est.shape} and {ref.shape}")
    return est, ref


def error_quaternion(q_est: Any, q_ref: Any) -> FloatArray:
    """Error quaternion in the earth frame, ``e = q_est ⊗ q_ref⁻¹`` (both normalised first).

    Parameters
    ----------
    q_est, q_ref : array_like, shape (N, 4)
        Estimated and reference orientations, sensor-to-earth, scalar-first, same earth frame.

    Returns
    -------
    ndarray, shape (N, 4)
        Unit error quaternions; NaN rows where either input row is NaN or zero.

    Examples
    --------
    >>> ref = np.array([[1.0, 0.0, 0.0, 0.0]])
    >>> est = np.array([[np.cos(0.1), 0.0, 0.0, np.sin(0.1)]])   # 0.2 rad about up
    >>> error_quaternion(est, ref).round(4)
    array([[0.995 , 0.    , 0.    , 0.0998]])
    """
    est, ref = _check_pair(q_est, q_ref)
    return quat.normalize(quat.multiply(quat.normalize(est), quat.conjugate(quat.normalize(ref))))


def sample_errors(q_est: Any, q_ref: Any) -> SampleErrors:
    """Total, heading and inclination error of every sample (BROAD's definitions), degrees.

    Parameters
    ----------
    q_est, q_ref : array_like, shape (N, 4)
        Estimated and reference orientations, sensor-to-earth, same earth frame (ENU, NED or NWU:
        only the vertical axis matters).

    Returns
    -------
    SampleErrors
        Arrays (N,) in degrees; NaN where either quaternion is NaN.

    Examples
    --------
    >>> ref = np.array([[1.0, 0.0, 0.0, 0.0]])
    >>> est = np.array([[np.cos(np.radians(5)), 0.0, 0.0, np.sin(np.radians(5))]])  # 10° heading
    >>> e = sample_errors(est, ref)
    >>> float(e.heading_deg[0].round(6)), float(e.inclination_deg[0].round(6))
    (10.0, 0.0)
    """
    e = error_quaternion(q_est, q_ref)
    aw = np.abs(e[:, 0])
    az = np.abs(e[:, 3])
    axy = np.hypot(e[:, 1], e[:, 2])
    # BROAD's 2 arccos|w| and 2 arccos sqrt(w² + z²), written as the equal arctan2 forms, which
    # keep full precision for small errors (arccos near 1 loses half the digits)
    total = 2.0 * np.arctan2(np.hypot(axy, az), aw)
    # arctan2(|z|, |w|) is arctan(|z/w|) without the division (finite at w = 0)
    heading = 2.0 * np.arctan2(az, aw)
    inclination = 2.0 * np.arctan2(axy, np.hypot(aw, az))
    return SampleErrors(total_deg=np.degrees(total), heading_deg=np.degrees(heading),
                        inclination_deg=np.degrees(inclination))


def _selection(movement: Any, n: int) -> np.ndarray:
    if movement is None:
        return np.ones(n, dtype=bool)
    mov = np.asarray(movement)
    if mov.dtype != bool:
        raise TypeError(f"movement must be a boolean array, got dtype {mov.dtype}")
    if mov.shape != (n,):
        raise ValueError(f"movement must have shape ({n},), got shape {mov.shape}")
    return mov


def rmse_of(errors: SampleErrors, q_ref: Any, movement: Any = None) -> ErrorRmse:
    """RMSE of precomputed :class:`SampleErrors` over ``movement`` and a finite ``q_ref``.

    Use this when the per-sample errors are needed too (plots); otherwise call :func:`rmse`.
    """
    ref = check_quaternions(q_ref, "q_ref")
    n = len(errors)
    if ref.shape != (n, 4):
        raise ValueError(f"q_ref must have shape ({n}, 4), got shape {ref.shape}")
    use = _selection(movement, n) & np.isfinite(ref).all(axis=1)
    count = int(use.sum())

    def one(x: FloatArray) -> float:
        if count == 0:
            return float("nan")
        sel = x[use]
        return float(np.sqrt(np.mean(sel * sel)))

    return ErrorRmse(total_deg=one(errors.total_deg), heading_deg=one(errors.heading_deg),
                     inclination_deg=one(errors.inclination_deg), n_samples=count)


def rmse(q_est: Any, q_ref: Any, movement: Any = None) -> ErrorRmse:
    """BROAD's RMSE of the total, heading and inclination error, degrees.

    Parameters
    ----------
    q_est, q_ref : array_like, shape (N, 4)
        Estimated and reference orientations, sensor-to-earth, same earth frame. Rows of
        ``q_ref`` containing NaN (reference lost) are skipped.
    movement : array_like of bool, shape (N,), optional
        Samples that count (BROAD's ``movement``); all samples by default.

    Returns
    -------
    ErrorRmse
        The three RMSEs in degrees and the number of samples used. An estimate that is NaN at a
        counted sample makes the RMSEs NaN.

    Raises
    ------
    ValueError, TypeError
        If the shapes disagree or ``movement`` is not boolean.

    Examples
    --------
    >>> ref = np.tile([1.0, 0.0, 0.0, 0.0], (4, 1))
    >>> est = np.tile([np.cos(np.radians(1)), np.sin(np.radians(1)), 0.0, 0.0], (4, 1))  # 2° tilt
    >>> r = rmse(est, ref, movement=np.array([True, True, False, True]))
    >>> round(r.inclination_deg, 6), round(r.heading_deg, 6), r.n_samples
    (2.0, 0.0, 3)
    """
    est, ref = _check_pair(q_est, q_ref)
    return rmse_of(sample_errors(est, ref), ref, movement)


def mean_rmse(results: Any) -> ErrorRmse:
    """The plain mean of per-trial RMSEs (BROAD's average over trials).

    Parameters
    ----------
    results : iterable of ErrorRmse
        One per trial.

    Returns
    -------
    ErrorRmse
        Mean total, heading and inclination RMSE, degrees; ``n_samples`` is the sum over trials.

    Raises
    ------
    ValueError
        If ``results`` is empty.
    """
    items = list(results)
    if not items:
        raise ValueError("mean_rmse needs at least one result")
    for r in items:
        if not isinstance(r, ErrorRmse):
            raise TypeError(f"mean_rmse takes ErrorRmse values, got {type(r).__name__}")
    return ErrorRmse(total_deg=float(np.mean([r.total_deg for r in items])),
                     heading_deg=float(np.mean([r.heading_deg for r in items])),
                     inclination_deg=float(np.mean([r.inclination_deg for r in items])),
                     n_samples=int(sum(r.n_samples for r in items)))

"""Plots of an orientation estimate: roll, pitch and yaw over time, with a reference and its error.

Needs matplotlib (the ``plot`` extra). Figures are drawn without pyplot, so nothing here touches
a global backend or opens a window.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from . import quaternion as quat
from .io._atomic import atomic_output

__all__ = ["MAX_POINTS", "plot_orientation", "plot_trial"]

#: Longest line drawn; longer series are shown every k-th sample (the files keep every row).
MAX_POINTS = 20_000

_FORMATS = (".png", ".pdf", ".svg")


def _wrapped(values: np.ndarray, period: float = 360.0) -> np.ndarray:
    """A copy with NaN inserted where an angle wraps, so the line does not cross the plot."""
    out = np.array(values, dtype=float)
    jumps = np.flatnonzero(np.abs(np.diff(out)) > period / 2) + 1
    return np.insert(out, jumps, np.nan)


def _wrapped_time(t: np.ndarray, values: np.ndarray, period: float = 360.0) -> np.ndarray:
    jumps = np.flatnonzero(np.abs(np.diff(values)) > period / 2) + 1
    return np.insert(np.asarray(t, dtype=float), jumps, np.nan)


def plot_orientation(
    path: str | os.PathLike[str],
    time: Any,
    q: Any,
    *,
    ref_quat: Any = None,
    error_deg: Any = None,
    error_label: str = "total error",
    title: str = "",
) -> None:
    """Draw roll, pitch and yaw (degrees) over time, and the reference and its error if given.

    The figure has one panel per angle (estimate solid, reference dashed) and, with
    ``error_deg``, a fourth panel with the error. The file is written atomically.

    Parameters
    ----------
    path : str or path-like
        Output image, ``.png``, ``.pdf`` or ``.svg``.
    time : array_like (N,)
        Sample times, s.
    q : array_like (N, 4)
        Estimated sensor-to-earth orientations, scalar first; NaN rows are gaps.
    ref_quat : array_like (N, 4), optional
        Reference orientations in the same earth frame; NaN rows are gaps.
    error_deg : array_like (N,), optional
        Error per sample, degrees (NaN where it is not counted), e.g.
        ``degrees(angle_between(q, ref_quat))``.
    error_label : str
        Legend of the error curve.
    title : str
        Figure title.

    Raises
    ------
    ValueError
        An unsupported suffix or arrays of different lengths.
    ModuleNotFoundError
        If matplotlib is missing (``pip install rotorfusion[plot]``).
    """
    target = Path(path)
    if target.suffix.lower() not in _FORMATS:
        raise ValueError(f"plot file must end in {', '.join(_FORMATS)}, got {target.name!r}")
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ModuleNotFoundError as exc:  # pragma: no cover - depends on the environment
        raise ModuleNotFoundError("plotting needs matplotlib: pip install rotorfusion[plot]") from exc
    t = np.asarray(time, dtype=float)
    n = t.shape[0]
    est = np.asarray(q, dtype=float)
    if est.shape != (n, 4):
        raise ValueError(f"q must have shape ({n}, 4) like time, got {est.shape}")
    ref = None if ref_quat is None else np.asarray(ref_quat, dtype=float)
    if ref is not None and ref.shape != (n, 4):
        raise ValueError(f"ref_quat must have shape ({n}, 4) like time, got {ref.shape}")
    err = None if error_deg is None else np.asarray(error_deg, dtype=float)
    if err is not None and err.shape != (n,):
        raise ValueError(f"error_deg must have shape ({n},) like time, got {err.shape}")
    step = max(1, -(-n // MAX_POINTS))
    sl = slice(None, None, step)
    with np.errstate(invalid="ignore"):
        e_est = quat.euler_from_quaternion(est[sl], degrees=True)
        e_ref = None if ref is None else quat.euler_from_quaternion(ref[sl], degrees=True)
    ts = t[sl]
    panels = 3 + (err is not None)
    fig = Figure(figsize=(10, 2.2 * panels), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(panels, 1, sharex=True)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax = axes[i]
        ax.plot(_wrapped_time(ts, e_est[:, i]), _wrapped(e_est[:, i]), lw=1.0, color="C0",
                label="estimate")
        if e_ref is not None:
            ax.plot(_wrapped_time(ts, e_ref[:, i]), _wrapped(e_ref[:, i]), lw=1.0, ls="--",
                    color="C1", label="reference")
        ax.set_ylabel(f"{name} (°)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize="small")
    if err is not None:
        ax = axes[3]
        ax.plot(ts, err[sl], lw=1.0, color="C3", label=error_label)
        ax.set_ylabel("error (°)")
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    with atomic_output(target, "wb") as f:
        fig.savefig(f, format=target.suffix.lower().lstrip("."), dpi=110)


def plot_trial(trial: Any, path: str | os.PathLike[str]) -> Path:
    """Write a PNG of every method's total, heading and inclination error over time.

    Parameters
    ----------
    trial : rotorfusion.evaluation.TrialEvaluation
        From :func:`rotorfusion.evaluation.evaluate_trials` with ``keep_errors=True``.
    path : str or Path
        Output file (``.png``).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        If the trial has no per-sample errors.
    ModuleNotFoundError
        If matplotlib is missing (``pip install rotorfusion[plot]``).
    """
    if trial.errors is None or trial.time is None:
        raise ValueError("plot_trial needs per-sample errors: evaluate with keep_errors=True")
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise ModuleNotFoundError("plots need matplotlib: pip install rotorfusion[plot]",
                                  name="matplotlib") from exc
    fig = Figure(figsize=(11, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    t = trial.time
    for ax, attr, title in zip(axes, ("total_deg", "heading_deg", "inclination_deg"),
                               ("total", "heading", "inclination"), strict=True):
        for m, e in trial.errors.items():
            r = getattr(trial.results[m], attr)
            ax.plot(t, getattr(e, attr), lw=0.7, label=f"{m} (RMSE {r:.2f}°)")
        if trial.movement is not None and not trial.movement.all():
            lo, hi = ax.get_ylim()
            ax.fill_between(t, lo, hi, where=~trial.movement, color="0.9", step="mid", lw=0,
                            label="not counted", zorder=0)
            ax.set_ylim(lo, hi)
        ax.set_ylabel(f"{title} error (°)")
        ax.legend(loc="upper right", fontsize="small", ncols=2)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"{trial.name}" + (f" ({trial.group})" if trial.group else ""))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out

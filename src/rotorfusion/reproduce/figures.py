"""The paper's figures, drawn from the results of :mod:`rotorfusion.reproduce.experiments`.

Figures are drawn on ``matplotlib.figure.Figure`` objects and written with the Agg canvas, so
no global pyplot state or display is touched. Each function writes one PNG and returns its
file name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .experiments import FastArccos, GyroOrder, HandRun, RotorContinuity, Sweep

__all__ = ["FIGURE_FILES", "draw_all"]

COMPONENTS = ("w", "x", "y", "z")
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
DPI = 90

#: File names, one per figure, in the order of the paper.
FIGURE_FILES = {
    "fig01": "fig01_rotor_eq1.png",
    "fig03": "fig03_stateful_close.png",
    "fig04": "fig04_stateful_far.png",
    "fig06": "fig06_fast_arccos.png",
    "fig07": "fig07_dcm.png",
    "fig08": "fig08_fqa.png",
    "fig09": "fig09_saam.png",
    "fig09b": "fig09b_saam_sign_convention.png",
    "fig11": "fig11_sensor_data.png",
    "fig12": "fig12_filter_rotors.png",
    "fig13": "fig13_angle.png",
    "gyro_update": "fig_gyro_update_order.png",
}


def _figure(nrows: int = 1, ncols: int = 1, *, size: tuple[float, float] = (8.0, 4.0),
            **kw: Any) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _save(fig: Any, out: Path, key: str) -> str:
    name = FIGURE_FILES[key]
    fig.savefig(out / name, dpi=DPI)
    return name


def _components(ax: Any, x: Any, q: Any, *, style: str = "-", label: str = "",
                lw: float = 1.4) -> None:
    for i, (c, col) in enumerate(zip(COMPONENTS, COLORS, strict=True)):
        ax.plot(x, q[:, i], style, color=col, lw=lw, label=f"{c} {label}".strip())


def rotor_figures(r: RotorContinuity, out: Path) -> list[str]:
    """Figs. 1, 3 and 4: eq. (1) over θ ∈ [−2π, 2π], canonical and stateful."""
    deg = np.degrees(r.theta)
    names = []
    panels = (
        ("fig01", r.canonical, "Fig. 1: eq. (1) with w ≥ 0 (solid) and continuous eq. (1) (dashed)"),
        ("fig03", r.close, "Fig. 3: stateful rotor, q̂₀ = q₁ (close)"),
        ("fig04", r.far, "Fig. 4: stateful rotor, q̂₀ = −q₁ (far)"),
    )
    for key, q, title in panels:
        fig, ax = _figure()
        _components(ax[0, 0], deg, q)
        _components(ax[0, 0], deg, r.continuous, style="--", lw=0.8)
        ax[0, 0].set(title=title, xlabel="θ (deg)", ylabel="rotor element", xlim=(-360, 360))
        ax[0, 0].set_xticks(np.arange(-360, 361, 90))
        ax[0, 0].legend(COMPONENTS, ncol=4, fontsize=8, loc="lower center")
        ax[0, 0].grid(alpha=0.3)
        names.append(_save(fig, out, key))
    return names


def arccos_figure(a: FastArccos, out: Path) -> str:
    """Fig. 6: eq. (19) against 2 arccos(w), and its error for β = 0.351 and the best β."""
    fig, ax = _figure(1, 2, size=(10.0, 3.8))
    ax[0, 0].plot(a.w, np.degrees(a.exact), "k-", lw=2.5, alpha=0.4, label="2 arccos(w)")
    ax[0, 0].plot(a.w, np.degrees(a.approx), "tab:red", lw=1.0,
                  label=f"eq. (19), β = {a.metrics['beta']:g}")
    ax[0, 0].set(xlabel="w", ylabel="θ (deg)", title="Fig. 6: fast angle")
    ax[0, 0].legend(fontsize=8)
    ax[0, 1].plot(a.w, np.degrees(a.approx - a.exact), "tab:red",
                  label=f"β = {a.metrics['beta']:g}")
    ax[0, 1].plot(a.w, np.degrees(a.approx_best - a.exact), "tab:blue", lw=0.8,
                  label=f"β = {a.metrics['beta_best']:.4f} (min max error)")
    ax[0, 1].set(xlabel="w", ylabel="error (deg)", title="approximation error")
    ax[0, 1].legend(fontsize=8)
    for x in ax[0]:
        x.grid(alpha=0.3)
    return _save(fig, out, "fig06")


def sweep_figures(s: Sweep, out: Path) -> list[str]:
    """Figs. 7–9 (stateless left, stateful right) and the SAAM sign-convention figure."""
    names = []
    for key, name, label in (("fig07", "dcm", "DCM"), ("fig08", "fqa", "FQA"),
                             ("fig09", "saam", "SAAM")):
        fig, ax = _figure(1, 2, size=(11.0, 3.8), sharey=True)
        for j, (kind, q) in enumerate((("stateless", s.stateless[name]),
                                       ("stateful", s.stateful[name]))):
            _components(ax[0, j], s.theta_deg, q)
            ax[0, j].set(title=f"{kind} {label}", xlabel="θ (deg)", xlim=(-360, 360))
            ax[0, j].set_xticks(np.arange(-360, 361, 120))
            ax[0, j].grid(alpha=0.3)
        ax[0, 0].set_ylabel("q_rs element")
        ax[0, 0].legend(COMPONENTS, ncol=4, fontsize=8, loc="lower left")
        names.append(_save(fig, out, key))
    fig, ax = _figure(1, 2, size=(11.0, 3.6), sharey=True)
    for j, (family, title) in enumerate((("upright", "sensor level (z up)"),
                                         ("upside_down", "sensor upside-down (z down)"))):
        for k, (conv, label, col) in enumerate((("specific_force", "acc = specific force (+up)",
                                                 "tab:red"),
                                                ("gravity", "acc = gravity (−up)", "tab:blue"))):
            q = s.saam_families[f"{family}_{conv}"]
            bad = ~np.isfinite(q).all(axis=1)
            ax[0, j].plot(s.heading_deg[bad], np.full(bad.sum(), k), "|", color=col, ms=14,
                          label=f"{label}: {int(bad.sum())} singular")
        ax[0, j].set(title=f"SAAM 0/0 over heading, {title}", xlabel="heading (deg)",
                     xlim=(-180, 180), ylim=(-0.8, 1.8))
        ax[0, j].set_yticks([0, 1], ["+up", "−up"])
        ax[0, j].legend(fontsize=8, loc="center")
        ax[0, j].grid(alpha=0.3)
    names.append(_save(fig, out, "fig09b"))
    return names


def hand_figures(h: HandRun, out: Path) -> list[str]:
    """Figs. 11–13: simulated sensor data, the rotors of the filters, the angle of eq. (19)."""
    from .. import fastmath

    names = []
    fig, ax = _figure(3, 1, size=(8.0, 6.5), sharex=True)
    for i, (data, label) in enumerate(((h.gyr, "gyr (rad/s)"), (h.acc, "acc (m/s²)"),
                                       (h.mag, "mag (µT)"))):
        for j, c in enumerate("xyz"):
            ax[i, 0].plot(h.time, data[:, j], color=COLORS[j + 1], label=c)
        ax[i, 0].set_ylabel(label)
        ax[i, 0].grid(alpha=0.3)
    ax[0, 0].legend(ncol=3, fontsize=8)
    ax[0, 0].set_title("Fig. 11: simulated MPU9250-like data, 10 Hz (360° about y, then z)")
    ax[2, 0].set_xlabel("t (s)")
    names.append(_save(fig, out, "fig11"))

    fig, ax = _figure(4, 2, size=(11.0, 8.0), sharex=True, sharey=True)
    for j, (rs, cf, title) in enumerate((("q_rs", "cf_stateless", "stateless"),
                                         ("q_rs_stateful", "cf_stateful", "stateful"))):
        for i, c in enumerate(COMPONENTS):
            a = ax[i, j]
            a.plot(h.time, h.truth[:, i], color="0.6", lw=3, alpha=0.5, label="truth")
            a.plot(h.time, h.series[rs][:, i], ".", color="tab:green", ms=3, label="q_rs")
            a.plot(h.time, h.series["gyro"][:, i], "--", color="tab:orange", label="gyro")
            a.plot(h.time, h.series[cf][:, i], color="tab:blue", label="filter")
            a.set_ylabel(c)
            a.grid(alpha=0.3)
        ax[0, j].set_title(f"Fig. 12: {title} (α = {h.metrics['alpha']:g})")
        ax[3, j].set_xlabel("t (s)")
    ax[0, 0].legend(ncol=4, fontsize=7, loc="lower left")
    names.append(_save(fig, out, "fig12"))

    fig, ax = _figure(2, 1, size=(8.0, 6.0), sharex=True)
    true_angle = np.degrees(2.0 * np.arccos(np.clip(h.truth[:, 0], -1.0, 1.0)))
    ax[0, 0].plot(h.time, true_angle, color="0.6", lw=3, alpha=0.6, label="truth, 2 arccos(w)")
    for name, style, label in (("gyro", "--", "gyro integration"),
                               ("cf_stateless", ":", "stateless filter"),
                               ("cf_stateful", "-", "stateful filter")):
        ang = np.degrees(fastmath.rotation_angle(h.series[name][:, 0]))
        ax[0, 0].plot(h.time, ang, style, label=label)
        ax[1, 0].plot(h.time, ang - true_angle, style, label=label)
    q = h.series["cf_stateful"]
    unit = np.degrees(fastmath.rotation_angle(q[:, 0] / np.linalg.norm(q, axis=1)))
    ax[1, 0].plot(h.time, unit - true_angle, "-", color="k", lw=0.8,
                  label="stateful filter, w of the unit rotor")
    ax[0, 0].set(ylabel="θ by eq. (19) (deg)", title="Fig. 13: fast angle estimation")
    ax[1, 0].set(ylabel="error (deg)", xlabel="t (s)", ylim=(-20, 20))
    for a in ax[:, 0]:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    names.append(_save(fig, out, "fig13"))
    return names


def gyro_order_figure(g: GyroOrder, out: Path) -> str:
    """Integration error of eq. (14) as printed (left product) against the right product."""
    fig, ax = _figure(size=(8.0, 3.8))
    floor = 1e-14
    for err, label, style in ((g.error_left_deg, "q_ω ⊗ q, eq. (14) as printed", "tab:red"),
                              (g.error_right_deg, "q ⊗ q_ω (exact rotor)", "tab:blue"),
                              (g.error_library_deg, "library filter, paper config, α = 1",
                               "tab:green")):
        ax[0, 0].semilogy(g.time, np.maximum(err, floor), color=style, label=label)
    ax[0, 0].set(xlabel="t (s)", ylabel="orientation error (deg)",
                 title="Pure gyro integration on random 3-D motion (changing axes)")
    ax[0, 0].legend(fontsize=8)
    ax[0, 0].grid(alpha=0.3, which="both")
    return _save(fig, out, "gyro_update")


def draw_all(results: dict[str, Any], out: Path) -> list[str]:
    """Write every figure of ``results`` (the experiment objects) into ``out``; the file names."""
    names = rotor_figures(results["rotors"], out)
    names.append(arccos_figure(results["arccos"], out))
    names += sweep_figures(results["sweep"], out)
    names += hand_figures(results["hand"], out)
    names.append(gyro_order_figure(results["gyro_order"], out))
    return names

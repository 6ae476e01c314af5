"""Figures of bench runs (the hardware layer cannot use analysis.figures).

Matplotlib is imported lazily with the Agg backend; functions return a Figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hardware.runlog import RunLog

__all__ = ["plot_response", "plot_runs", "save"]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_runs(logs: Sequence[RunLog], goals_mm: Sequence[tuple[float, float]],
              goal_radius_mm: float, title: str = "") -> Any:
    """Tracked trajectories of executor logs (world frame, mm) with the goals.

    Parameters
    ----------
    logs : sequence of RunLog
        Executor logs (:func:`hardware.runlog.read_log`); frames without tracking are
        gaps.
    goals_mm : sequence of (x, y)
        Waypoints and destination, mm.
    goal_radius_mm : float
        Reach radius, mm (drawn around the destination).
    title : str, optional
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 5))
    for k, run in enumerate(logs):
        x, y = run["x_mm"], run["y_mm"]
        ax.plot(x, y, lw=1.2, label=f"run {k}")
        if x.size:
            ax.plot(x[0], y[0], "ko", ms=4)
    gx, gy = zip(*goals_mm, strict=True)
    ax.plot(gx[:-1], gy[:-1], "s", color="gold", mec="k", label="waypoints")
    ax.add_patch(plt.Circle(goals_mm[-1], goal_radius_mm, color="r", alpha=0.3))
    ax.plot(*goals_mm[-1], "r*", ms=10, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_response(result: Any, truth: Any = None) -> Any:
    """Speed and yaw rate against frequency with their 95 % intervals.

    Parameters
    ----------
    result : hardware.identify_data.Identification
    truth : hybrid.robot.Robot, optional
        A robot whose response is drawn for comparison (the twin's hidden robot).

    Returns
    -------
    matplotlib.figure.Figure
        The chosen frequency of each mode is marked.
    """
    import numpy as np

    plt = _pyplot()
    fig, (ax_v, ax_w) = plt.subplots(2, 1, sharex=True, figsize=(7.0, 5.5))
    hz = np.array([fr.frequency_hz for fr in result.response])
    for ax, key, unit in ((ax_v, "speed", "speed along heading, mm/s"),
                          (ax_w, "yaw", "yaw rate, rad/s (CCW +)")):
        est = [getattr(fr, key) for fr in result.response]
        value = np.array([e.value for e in est])
        half = np.array([e.ci[1] - e.value for e in est])
        ax.errorbar(hz, value, yerr=half, fmt="o", ms=3, capsize=2, label="identified (95 %)")
        if truth is not None:
            fine = np.linspace(hz.min(), hz.max(), 400)
            motions = [truth.motion_at(f) for f in fine]
            ref = [0.0 if m is None else (m.u1 * truth.rmin_mm if key == "speed" else m.u2)
                   for m in motions]
            ax.plot(fine, ref, "-", lw=1, color="0.4", label=f"true ({truth.name})")
        for mode, fr in result.modes.items():
            ax.axvline(fr.frequency_hz, color="C3", lw=0.8, ls="--")
            if ax is ax_v:
                ax.annotate(mode, (fr.frequency_hz, 1.0), xycoords=("data", "axes fraction"),
                            ha="center", va="bottom", color="C3")
        ax.axhline(0.0, color="0.7", lw=0.5)
        ax.set_ylabel(unit)
    ax_v.legend(loc="best", fontsize=8)
    ax_w.set_xlabel("drive frequency, Hz")
    fig.suptitle(f"robot response (R_min {result.rmin.value:.1f} mm, latency "
                 f"{result.latency_frames} frame(s))")
    fig.tight_layout()
    return fig


def save(fig: Any, filename: str | Path) -> Path:
    """Save and close a figure; returns the path."""
    path = Path(filename)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    _pyplot().close(fig)
    return path

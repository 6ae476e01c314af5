"""Figures of bench runs (the hardware layer cannot use analysis.figures).

Matplotlib is imported lazily with the Agg backend; functions return a Figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hardware.runlog import RunLog

__all__ = ["plot_runs", "save"]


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


def save(fig: Any, filename: str | Path) -> Path:
    """Save and close a figure; returns the path."""
    path = Path(filename)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    _pyplot().close(fig)
    return path

"""Figures: every plot of the toolkit lives here, never inside a computation.

Functions take result objects and return a :class:`matplotlib.figure.Figure`; the
caller decides where to save it (:func:`save`).  matplotlib is imported lazily with
the non-interactive Agg backend, so importing this module is cheap.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from hybrid.planner import Path

__all__ = ["plot_critical", "plot_path", "save"]

#: Colour of each mode letter, used by every figure.
MODE_COLOURS = {"R": "tab:red", "S+": "tab:blue", "S-": "tab:green"}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig: Figure, filename: str | FilePath, *, dpi: int = 150) -> FilePath:
    """Save a figure (format from the suffix), create the folder, close it; returns the path."""
    path = FilePath(filename)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    _pyplot().close(fig)
    return path


def _draw_pose(ax: Axes, x: float, y: float, theta: float, colour: str, size: float) -> None:
    ax.annotate(
        "",
        xy=(x + size * math.cos(theta), y + size * math.sin(theta)),
        xytext=(x, y),
        arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 1.5},
    )


def plot_path(path: Path, *, goal: Sequence[float] | None = None, title: str | None = None,
              ax: Axes | None = None) -> Figure:
    """Draw a planned path, each segment in its mode's colour, with start and goal poses.

    Parameters
    ----------
    path : hybrid.planner.Path
        The path, world frame.
    goal : sequence of float, optional
        ``(x, y)`` or ``(x, y, phi)`` of the goal, world units and rad, to mark it.
    title : str, optional
        Axes title; defaults to the word and the length.
    ax : matplotlib.axes.Axes, optional
        Draw into these axes instead of a new figure.
    """
    from hybrid.planner import Path as PathType

    plt = _pyplot()
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 5))
    else:
        fig = ax.figure
    step = max(path.length, path.rmin) / 400.0
    pose = path.start
    for seg in path.segments:
        if seg.length <= 0.0:
            continue
        piece = PathType(path.word, pose, path.rmin, (seg,))
        xy = piece.sample(step)
        ax.plot(xy[:, 0], xy[:, 1], color=MODE_COLOURS[seg.mode.name], lw=2.0,
                label=f"{seg.mode.name}  {seg.length:.3g}")
        pose = piece.end_pose()
    size = 0.6 * path.rmin
    _draw_pose(ax, path.start.x, path.start.y, path.start.theta, "black", size)
    if goal is not None:
        ax.plot(goal[0], goal[1], marker="*", color="gold", ms=14, mec="black", zorder=5)
        if len(goal) > 2:
            _draw_pose(ax, goal[0], goal[1], goal[2], "gray", size)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x (world units)")
    ax.set_ylabel("y (world units)")
    ax.set_title(title or f"{path.word}: length {path.length:.4g}, {path.duration:.4g} s")
    ax.legend(loc="best", fontsize="small", title="segment, length")
    return fig


def plot_critical(alpha: float, d: float, *, resolution: int = 1000) -> Figure:
    """Paper Fig. 3(a)/(b): L_RS+R and L_RS-R against β, with the critical angles."""
    from analysis.landscape import critical_angles
    from hybrid.planner import prescribed_word_lengths

    plt = _pyplot()
    beta = np.linspace(0.0, 2.0 * math.pi, resolution)
    words = prescribed_word_lengths(alpha, beta, d)
    fig, ax = plt.subplots(figsize=(6, 4))
    for word, style in (("RS+R", "-"), ("RS-R", "--")):
        ax.plot(beta, words[word].length, style, label=word)
    for bc in critical_angles(alpha, d):
        ax.axvline(bc, color="gray", lw=0.8)
        ax.text(bc, ax.get_ylim()[1], f" β_c={bc:.3f}", rotation=90, va="top", fontsize=8)
    ax.set_xlabel("goal heading β (rad, planning frame)")
    ax.set_ylabel("normalised length L / R_min")
    ax.set_title(f"α = {alpha:.4f} rad, d = {d:g}")
    ax.legend()
    return fig

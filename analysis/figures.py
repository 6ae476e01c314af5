"""Figures of paths and the planning landscape, and what every figure shares.

Every plot of the toolkit lives in this module or in :mod:`analysis.study_figures`
(the closed-loop studies), never inside a computation.  Functions take result objects
and return a :class:`matplotlib.figure.Figure`; the caller decides where to save it
(:func:`save`).  matplotlib is imported lazily with the non-interactive Agg backend,
so importing this module is cheap.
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

__all__ = [
    "add_caption",
    "plot_critical",
    "plot_free_heading_optimum",
    "plot_increase_map",
    "plot_path",
    "plot_path_grid",
    "plot_threshold_schedules",
    "plot_two_segment_increase",
    "save",
]

#: Colour of each mode letter, used by every figure.
MODE_COLOURS = {"R": "tab:red", "S+": "tab:blue", "S-": "tab:green"}


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the non-interactive Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig: Figure, filename: str | FilePath, *, dpi: int = 150) -> FilePath:
    """Save a figure (format from the suffix), create the folder, close it; returns the path."""
    path = FilePath(filename)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    pyplot().close(fig)
    return path


def draw_pose(ax: Axes, x: float, y: float, theta: float, colour: str, size: float) -> None:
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

    plt = pyplot()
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
    draw_pose(ax, path.start.x, path.start.y, path.start.theta, "black", size)
    if goal is not None:
        ax.plot(goal[0], goal[1], marker="*", color="gold", ms=14, mec="black", zorder=5)
        if len(goal) > 2:
            draw_pose(ax, goal[0], goal[1], goal[2], "gray", size)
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
    from hybrid.words import prescribed_word_lengths

    plt = pyplot()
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


def plot_free_heading_optimum(d_values: Sequence[float], *, n_alpha: int = 180) -> Figure:
    """Paper Fig. 3(k)/(l): L*(α, d) and β*(α, d) against α for several d."""
    from analysis.landscape import free_heading_optimum

    plt = pyplot()
    alpha = np.linspace(0.0, 2.0 * math.pi, n_alpha, endpoint=False)
    fig, (ax_len, ax_beta) = plt.subplots(1, 2, figsize=(10, 4))
    for d in d_values:
        opt = free_heading_optimum(alpha, d)
        ax_len.plot(alpha, opt.length, label=f"d = {d:g}")
        ax_beta.plot(alpha, opt.beta, ".", ms=3, label=f"d = {d:g}")
    ax_len.set_ylabel("L* / R_min")
    ax_beta.set_ylabel("β* (rad, planning frame)")
    return _alpha_panels(fig, (ax_len, ax_beta), "Free-heading optimum over β of min(RS+R, RS-R)")


def plot_two_segment_increase(d_values: Sequence[float], *, n_alpha: int = 360) -> Figure:
    """Paper Fig. 5: extra length of the paper's two-segment rule and of the best word."""
    from analysis.landscape import free_heading_optimum, two_segment_increase

    plt = pyplot()
    alpha = np.linspace(0.0, 2.0 * math.pi, n_alpha, endpoint=False)
    fig, (ax_paper, ax_best) = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for d in d_values:
        opt = free_heading_optimum(alpha, d)
        for ax, rule in ((ax_paper, "paper"), (ax_best, "best")):
            inc = two_segment_increase(alpha, d, rule, optimum=opt)  # type: ignore[arg-type]
            ax.plot(alpha, np.where(np.isfinite(inc), inc, np.nan), label=f"d = {d:g}")
    ax_paper.set_title("paper's rule: RS+ if α < π else RS-")
    ax_best.set_title("best of RS+, RS-, S+R, S-R")
    ax_paper.set_ylabel("L_two-segment - L*  (R_min)")
    return _alpha_panels(fig, (ax_paper, ax_best),
                         "Two-segment path length minus L* (gaps: the word cannot reach the goal)")


def _alpha_panels(fig: Figure, axes: Sequence[Axes], title: str) -> Figure:
    """Label, grid and legend panels drawn against the start heading α; set the title."""
    for ax in axes:
        ax.set_xlabel("start heading α (rad, planning frame)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(title)
    return fig


def add_caption(fig: Figure, text: str, *, width: int = 130) -> Figure:
    """Write the assumptions of a figure below its axes (wrapped to ``width`` characters)."""
    import textwrap

    wrapped = "\n".join(textwrap.fill(p, width) for p in text.split("\n"))
    fig.text(0.01, -0.01, wrapped, ha="left", va="top", fontsize=7.5, color="0.2",
             transform=fig.transFigure)
    return fig


def plot_path_grid(paths: Sequence[Path], *, goals: Sequence[Sequence[float]],
                   titles: Sequence[str], ncols: int = 2, suptitle: str = "") -> Figure:
    """Several planned paths side by side (paper Figs. 2 and 3(c)–(j)).

    Parameters
    ----------
    paths : sequence of hybrid.planner.Path
        The paths, world frame.
    goals : sequence of (x, y[, phi])
        Goal of each path, world units and rad.
    titles : sequence of str
        Axes titles.
    ncols : int, optional
        Panels per row.
    suptitle : str, optional
        Figure title.
    """
    plt = pyplot()
    nrows = math.ceil(len(paths) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.6 * nrows), squeeze=False)
    for ax, path, goal, title in zip(axes.ravel(), paths, goals, titles, strict=False):
        plot_path(path, goal=goal, title=title, ax=ax)
        ax.title.set_fontsize(9)
    for ax in axes.ravel()[len(paths):]:
        ax.set_visible(False)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    return fig


def plot_threshold_schedules(schedules: Sequence[tuple[str, Any]], *,
                             resolution: int = 1001) -> Figure:
    """Paper Fig. 7(b): the threshold v_t against s/s0 for one or more schedules.

    Parameters
    ----------
    schedules : sequence of (label, schedule)
        ``schedule(s_ratio) -> v_t`` in rad (e.g. :class:`hybrid.schedules.PowerSchedule`).
    resolution : int, optional
        Points on s/s0 in [0, 1].
    """
    plt = pyplot()
    r = np.linspace(0.0, 1.0, resolution)
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, (label, schedule) in enumerate(schedules):
        ax.plot(r, schedule(r), color=f"C{i}", lw=2.0 if i == 0 else 1.5, label=label)
    ax.set_xlabel("normalised remaining distance s / s0")
    ax.set_ylabel("threshold v_t (rad)")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    return fig


def plot_increase_map(d_values: Sequence[float], *, n_alpha: int = 360,
                      rule: str = "paper") -> Figure:
    """Paper Fig. 5(a): extra length of the two-segment rule over L*, over (α, d).

    Parameters
    ----------
    d_values : sequence of float
        Normalised distances (increasing), the map's rows.
    n_alpha : int, optional
        α grid points on [0, 2π).
    rule : {"paper", "best"}, optional
        Which two-segment word (see :func:`analysis.landscape.two_segment_increase`).
    """
    from analysis.landscape import two_segment_increase

    plt = pyplot()
    alpha = np.linspace(0.0, 2.0 * math.pi, n_alpha, endpoint=False)
    d = np.asarray(d_values, dtype=float)
    inc = two_segment_increase(alpha[None, :], d[:, None], rule)  # type: ignore[arg-type]
    fig, ax = plt.subplots(figsize=(7, 4))
    mesh = ax.pcolormesh(np.degrees(alpha), d, np.where(np.isfinite(inc), inc, np.nan),
                         shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label="L_two-segment − L*  (R_min)")
    ax.set_xlabel("start heading α (deg, planning frame)")
    ax.set_ylabel("d = distance / R_min")
    ax.set_title(f"rule: {rule} (white: the rule's word cannot reach the goal)", fontsize=9)
    return fig

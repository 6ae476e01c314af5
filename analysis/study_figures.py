"""Figures of the closed-loop studies: simulation, stability, verification, tuning, twin.

Like :mod:`analysis.figures` (whose helpers they share), the functions take result
objects and return a :class:`matplotlib.figure.Figure`; nothing here computes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from analysis.figures import draw_pose, pyplot

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from analysis.certify import Certificate
    from analysis.comparison import Comparison
    from analysis.optimality import OptimalityStudy
    from analysis.stability import StabilityResult
    from analysis.trajectory_domain import TrajectoryDomain
    from analysis.verify import VerificationReport
    from hybrid.results import SimulationResult

__all__ = [
    "plot_before_after",
    "plot_certificate",
    "plot_closed_loop",
    "plot_optimality",
    "plot_reach_rates",
    "plot_trajectory_domains",
    "plot_twin_runs",
    "plot_verification_gap",
]


def _typical_run(result: SimulationResult) -> int | None:
    """Index of the recorded reaching run whose time is closest to the median time."""
    if result.trajectory is None:
        return None
    n = result.trajectory.shape[0]
    reached = np.flatnonzero(result.reached[:n])
    if reached.size == 0:
        return None
    times = result.time_to_reach[reached]
    return int(reached[np.argmin(np.abs(times - np.median(times)))])


def plot_closed_loop(nominal: SimulationResult, campaign: SimulationResult, *,
                     goal: Sequence[float], waypoints: Sequence[Sequence[float]] | None = None,
                     title: str | None = None) -> Figure:
    """Paper Fig. 8: nominal trajectory (red), a typical noisy one (blue) and, in grey,
    the region swept by the recorded runs that reach the goal.

    Parameters
    ----------
    nominal : hybrid.results.SimulationResult
        A noise-free run with a recorded trajectory.
    campaign : hybrid.results.SimulationResult
        The Monte Carlo campaign, with recorded trajectories of its first runs.
    goal : sequence of float
        Goal position, world frame, R_min units.
    waypoints : sequence of (x, y), optional
        Intermediate goals to mark.
    title : str, optional
        Axes title; defaults to the noise, the reach rate and the layout.
    """
    from matplotlib.collections import LineCollection

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 5))
    if campaign.trajectory is not None:
        n = campaign.trajectory.shape[0]
        swept = [t[np.isfinite(t[:, 0]), :2] for t, ok in
                 zip(campaign.trajectory, campaign.reached[:n], strict=True) if ok]
        ax.add_collection(LineCollection(swept, colors="0.75", linewidths=6, alpha=0.5,
                                         capstyle="round", label="runs that reach"))
    typical = _typical_run(campaign)
    if typical is not None and campaign.trajectory is not None:
        t = campaign.trajectory[typical]
        ax.plot(t[:, 0], t[:, 1], color="tab:blue", lw=1.2, label="typical noisy run")
    if nominal.trajectory is not None:
        t = nominal.trajectory[0]
        ax.plot(t[:, 0], t[:, 1], color="tab:red", lw=2.0, label="noise-free")
        start = t[0]
        draw_pose(ax, float(start[0]), float(start[1]), float(start[2]), "black", 0.8)
    for wp in waypoints or ():
        ax.plot(wp[0], wp[1], "o", color="gold", mec="black", ms=8, zorder=5)
    radius = campaign.config["goal_radius"]
    ax.add_patch(plt.Circle((goal[0], goal[1]), radius, fill=False, color="black", lw=1))
    ax.plot(goal[0], goal[1], marker="*", color="gold", ms=14, mec="black", zorder=5)
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x / R_min")
    ax.set_ylabel("y / R_min")
    lo, hi = campaign.reach_rate_ci
    cfg = campaign.config
    ax.set_title(title or f"{cfg['noise']} noise a={cfg['amplitude']:g}, layout {cfg['layout']}: "
                          f"reach {campaign.reach_rate:.3f} [{lo:.3f}, {hi:.3f}], "
                          f"N={campaign.runs}", fontsize=9)
    ax.legend(loc="best", fontsize="small")
    return fig


def plot_verification_gap(report: VerificationReport) -> Figure:
    """Map of the gain of the best sequence over RS+R/RS-R, over (α, β), one panel per d.

    Parameters
    ----------
    report : analysis.verify.VerificationReport
        A verification run; the colour is ``closed - best`` in the report's
        objective (normalised length or s), 0 where the closed form is optimal.
    """
    plt = pyplot()
    ds = sorted({c.d for c in report.prescribed})
    if len(ds) > _MAX_GAP_PANELS:  # a random grid: every case its own d
        return _scattered_gap(report)
    fig, axes = plt.subplots(1, len(ds), figsize=(3.2 * len(ds) + 1.0, 3.4), squeeze=False)
    angles = sorted({c.alpha for c in report.prescribed})
    step = math.degrees(angles[1] - angles[0]) if len(angles) > 1 else 360.0
    extent = (-step / 2, math.degrees(angles[-1]) + step / 2,
              -step / 2, math.degrees(angles[-1]) + step / 2)
    maps = [report.gap_map(d) for d in ds]
    top = max((float(np.nanmax(m)) for m in maps if np.isfinite(m).any()), default=1.0) or 1.0
    image = None
    for ax, d, gap in zip(axes[0], ds, maps, strict=True):
        image = ax.imshow(gap, origin="lower", extent=extent, vmin=0.0, vmax=top,
                          cmap="magma_r", aspect="equal")
        ax.set_title(f"d = {d:g}")
        ax.set_xlabel("β (deg)")
    axes[0][0].set_ylabel("α (deg)")
    unit = "R_min" if report.settings.objective == "length" else "s"
    fig.colorbar(image, ax=axes[0].tolist(), label=f"closed form − best ({unit})", shrink=0.8)
    fig.suptitle(f"Gain of the best mode sequence over min(RS+R, RS−R), "
                 f"objective {report.settings.objective}")
    return fig


#: More distances than this make a scattered grid: one panel of points, not one map per d.
_MAX_GAP_PANELS = 12


def _scattered_gap(report: VerificationReport) -> Figure:
    """The gain over RS+R/RS-R at each random (α, β), coloured, sized by log d."""
    plt = pyplot()
    cases = report.prescribed
    alpha, beta = (np.degrees([getattr(c, k) for c in cases]) for k in ("alpha", "beta"))
    gain = np.array([max(c.improvement, 0.0) for c in cases])
    d = np.array([c.d for c in cases])
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    order = np.argsort(gain)  # the beaten cases on top
    size = 4 + 6 * np.log10(d[order] / d.min())
    image = ax.scatter(beta[order], alpha[order], c=gain[order], s=size, cmap="magma_r",
                       vmin=0.0)
    ax.set_xlabel("β (deg)")
    ax.set_ylabel("α (deg)")
    unit = "R_min" if report.settings.objective == "length" else "s"
    fig.colorbar(image, ax=ax, label=f"closed form − best ({unit})")
    ax.set_title(f"Gain over min(RS+R, RS−R), {len(cases)} random cases "
                 f"(marker size: log d), objective {report.settings.objective}", fontsize=9)
    return fig


def plot_trajectory_domains(domains: Sequence[TrajectoryDomain], *, goal: Sequence[float],
                            goal_radius: float, suptitle: str = "") -> Figure:
    """Paper Figs. 8 and 9(a–b): per noise condition, the domain swept by the reaching
    runs (grey cells), the noise-free trajectory (red) and a typical noisy one (blue).

    Parameters
    ----------
    domains : sequence of analysis.trajectory_domain.TrajectoryDomain
        One panel each.
    goal : sequence of float
        Goal (x, y), world frame, R_min units.
    goal_radius : float
        Reach radius, R_min units.
    suptitle : str, optional
        Figure title.
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, len(domains), figsize=(5.5 * len(domains), 4.5), squeeze=False)
    for ax, dom in zip(axes[0], domains, strict=True):
        nx, ny = dom.occupied.shape
        extent = (dom.origin[0], dom.origin[0] + nx * dom.cell,
                  dom.origin[1], dom.origin[1] + ny * dom.cell)
        ax.imshow(np.where(dom.occupied.T, 0.75, 1.0), origin="lower", extent=extent,
                  cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
        if dom.typical.size:
            ax.plot(dom.typical[:, 0], dom.typical[:, 1], color="tab:blue", lw=1.0,
                    label="typical noisy run")
        ax.plot(dom.nominal[:, 0], dom.nominal[:, 1], color="tab:red", lw=2.0,
                label="noise-free")
        start = dom.nominal[0]
        draw_pose(ax, float(start[0]), float(start[1]), float(start[2]), "black", 0.8)
        ax.add_patch(plt.Circle((goal[0], goal[1]), goal_radius, fill=False, color="black"))
        ax.plot(goal[0], goal[1], marker="*", color="gold", ms=14, mec="black", zorder=5)
        ax.set_title(f"{dom.condition.noise} a={dom.condition.amplitude:g}: domain "
                     f"{dom.area:.1f} R_min² ({dom.recorded_reached}/{dom.recorded} reach)",
                     fontsize=9)
        ax.set_xlabel("x / R_min")
        ax.set_ylabel("y / R_min")
        ax.set_aspect("equal")
        ax.legend(loc="best", fontsize="small")
    if suptitle:
        fig.suptitle(suptitle)
    return fig


def plot_reach_rates(studies: Sequence[StabilityResult], *,
                     labels: Sequence[str] | None = None) -> Figure:
    """Paper Fig. 9(c): reach rate against Gaussian amplitude with 95 % CIs, one line per
    study; uniform-noise rates as separate markers.

    Parameters
    ----------
    studies : sequence of analysis.stability.StabilityResult
        The studies (e.g. one per layout).
    labels : sequence of str, optional
        Legend labels; default the layouts.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    names = labels or [s.layout for s in studies]
    for i, (study, name) in enumerate(zip(studies, names, strict=True)):
        colour = f"C{i}"
        for noise, style in (("gauss", "-o"), ("uniform", "s")):
            rows = sorted((r for r in study.rows if r.noise == noise), key=lambda r: r.amplitude)
            if not rows:
                continue
            amp = np.array([r.amplitude for r in rows])
            rate = np.array([r.reach_rate for r in rows])
            err = np.array([[r.reach_rate - r.ci[0] for r in rows],
                            [r.ci[1] - r.reach_rate for r in rows]])
            ax.errorbar(amp, rate, yerr=err, fmt=style, color=colour, capsize=3,
                        mfc="white" if noise == "uniform" else colour,
                        label=f"{name} ({noise})")
    ax.set_xlabel("noise amplitude a (R_min, rad)")
    ax.set_ylabel("reach rate (95% Wilson CI)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    scen = studies[0].assumptions()
    ax.set_title(f"start {tuple(round(v, 3) for v in scen['start'])}, goal {tuple(scen['goal'])}, "
                 f"radius {scen['goal_radius']:g}, limit {scen['time_limit']:.0f} s, "
                 f"{studies[0].rows[0].runs} runs", fontsize=8)
    return fig


def plot_before_after(comparison: Comparison) -> Figure:
    """Reach rate of each controller for every noise condition and robustness case
    (held-out seeds), with 95 % CIs."""
    plt = pyplot()
    table = comparison.table()
    fig, ax = plt.subplots(figsize=(max(7.0, 0.7 * len(table)), 4.5))
    x = np.arange(len(table))
    width = 0.8 / len(comparison.names)
    for i, name in enumerate(comparison.names):
        rate = np.array([row[name]["reach_rate"] for row in table])
        lo = np.array([row[name]["ci"][0] for row in table])
        hi = np.array([row[name]["ci"][1] for row in table])
        ax.bar(x + (i - (len(comparison.names) - 1) / 2) * width, rate, width,
               yerr=[rate - lo, hi - rate], capsize=2, label=name, color=f"C{i}")
    ax.set_xticks(x, [row["case"] for row in table], rotation=45, ha="right", fontsize=8)
    ax.set_ylabel("reach rate (95% CI)")
    ax.set_ylim(0.0, 1.05)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize="small")
    noise = comparison.robustness_noise
    ax.set_title(f"held-out seeds; robustness cases under {noise.noise} {noise.amplitude:g}",
                 fontsize=9)
    return fig


def plot_twin_runs(runs: Sequence[dict[str, Any]], *, goal_radius_mm: float,
                   deviation: Sequence[int] = (), suptitle: str = "") -> Figure:
    """Twin version of paper Fig. 10: tracked trajectories, and v(t) for chosen runs.

    Parameters
    ----------
    runs : sequence of dict
        One per run: ``"title"`` (with its panel letter), and arrays ``"t"`` (s),
        ``"x_mm"``, ``"y_mm"`` (world frame, mm), ``"v"``, ``"v_t"`` (rad) and
        ``"goals_mm"`` (waypoints then destination).
    goal_radius_mm : float
        Reach radius, mm.
    deviation : sequence of int, optional
        Indices of runs whose deviation angle v(t) gets a panel of its own.
    suptitle : str, optional
        Figure title.
    """
    plt = pyplot()
    n = len(runs) + len(deviation)
    ncols = min(4, n)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.8 * ncols, 3.4 * nrows), squeeze=False)
    flat = axes.ravel()
    letters = "abcdefghijklmnopqrstuvwxyz"
    for k, (ax, run) in enumerate(zip(flat, runs, strict=False)):
        goals = np.asarray(run["goals_mm"], dtype=float).reshape(-1, 2)
        ax.plot(run["x_mm"], run["y_mm"], color="tab:blue", lw=1.2)
        ax.plot(run["x_mm"][0], run["y_mm"][0], "ko", ms=4)
        if len(goals) > 1:
            ax.plot(goals[:-1, 0], goals[:-1, 1], "o", color="gold", mec="k", ms=7)
        ax.add_patch(plt.Circle(tuple(goals[-1]), goal_radius_mm, color="r", alpha=0.3))
        ax.plot(goals[-1, 0], goals[-1, 1], "r*", ms=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.set_title(run.get("title", f"({letters[k]})"), fontsize=9)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
    for j, idx in enumerate(deviation):
        ax = flat[len(runs) + j]
        run = runs[idx]
        ax.plot(run["t"], np.degrees(run["v"]), color="tab:blue", lw=1.0, label="v")
        ax.fill_between(run["t"], -np.degrees(run["v_t"]), np.degrees(run["v_t"]),
                        color="0.8", label="|v| ≤ v_t")
        ax.set_title(f"({letters[8 + j]}) v(t), {run.get('title', '')}", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("deviation angle v (deg)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    for ax in flat[n:]:
        ax.set_visible(False)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    return fig


def plot_optimality(study: OptimalityStudy, *, cap: float = 2.0) -> Figure:
    """Closed-loop time over the optimal time at each start's (v, d): noise-free, and
    under noise if the study has it (colour capped at ``cap``; x: never reached)."""
    panels = [("noise-free", study.ratio)]
    if study.noisy_ratio is not None:
        panels.append((f"{study.config['noise']} {study.config['amplitude']:g}, mean of "
                       f"{study.config['runs_per_start']} runs", study.noisy_ratio))
    fig, axes = pyplot().subplots(1, len(panels), figsize=(6.0 * len(panels), 4.6),
                                  squeeze=False, constrained_layout=True)
    v = np.degrees(study.v)
    for ax, (title, ratio) in zip(axes[0], panels, strict=True):
        ok = np.isfinite(ratio)
        dots = ax.scatter(v[ok], study.d[ok], c=np.minimum(ratio[ok], cap), cmap="viridis",
                          vmin=1.0, vmax=cap, s=14)
        ax.scatter(v[~ok], study.d[~ok], marker="x", color="red", s=18, label="not reached")
        ax.set(xlabel="deviation v = heading - bearing, deg (v < 0: goal on the left)",
               ylabel="start distance d, R_min", xlim=(-180, 180), title=title)
        ax.set_xticks(range(-180, 181, 45))
        if (~ok).any():
            ax.legend(loc="upper right", fontsize=8)
        fig.colorbar(dots, ax=ax, label=f"time / optimal time (capped at {cap:g})")
    fig.suptitle(f"{study.config['controller']} (layout {study.config['layout']}): closed-loop "
                 f"time over the fastest path into the goal disc")
    return fig


def plot_certificate(cert: Certificate) -> Figure:
    """The certified region in (v, r) and in the plane around the goal.

    Left: the grid's cells by status (certified, uncertain, failing) over the deviation v
    (deg, goal to the right for v > 0) and the distance r (R_min).  Right: the same seen
    from the goal, a start at distance r with the goal bearing rotated so that the robot's
    heading is straight up: certified starts are those whose position and heading fall in
    the coloured region.
    """
    from matplotlib.colors import ListedColormap

    plt = pyplot()
    fig = plt.figure(figsize=(11, 4.8))
    left = fig.add_subplot(1, 2, 1)
    colours = ListedColormap(["#2a9d8f", "#e9c46a", "#e76f51", "#264653"])
    v_deg, r = np.degrees(cert.v_edges), cert.r_edges
    left.pcolormesh(v_deg, r, cert.status, cmap=colours, vmin=-0.5, vmax=3.5, shading="flat")
    left.axhline(cert.grid.start_radius, color="k", lw=0.8, ls="--")
    left.set_xlabel("deviation v (deg; > 0: goal to the right)")
    left.set_ylabel("distance r (R_min)")
    left.set_title(f"{cert.controller.name}: certified share {cert.certified_share:.3f} "
                   f"at bound {cert.bound:g}")
    handles = [plt.Rectangle((0, 0), 1, 1, color=colours(i)) for i in range(3)]
    left.legend(handles, ["certified", "uncertain", "failing (witness)"], loc="upper right",
                fontsize=8)
    right = fig.add_subplot(1, 2, 2, projection="polar")
    # The robot heads along +y; v > 0 puts the goal to its right: the robot sits at polar
    # angle pi/2 + pi - v ... seen from the goal, at bearing (pi/2 - v) + pi.
    theta = math.pi / 2.0 - cert.v_edges + math.pi
    right.pcolormesh(theta, r, cert.status, cmap=colours, vmin=-0.5, vmax=3.5, shading="flat")
    right.set_rmax(cert.grid.start_radius)
    right.set_title("starts around the goal (robot heading up)", fontsize=9)
    right.set_xticklabels([])
    fig.tight_layout()
    return fig

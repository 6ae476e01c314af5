"""How far a feedback law is from the fastest path: closed-loop time over the optimal time.

From N random starts — the goal d ∈ [1.5, 15] R_min away, the heading uniform relative to
the goal bearing — the controller drives the sampled closed loop (its goal radius, Δt,
Euler step; the robot of the study) to the goal, and its time to reach is divided by
the time of the fastest path into the same goal disc (:func:`hybrid.disc_goals.time_to_disc`,
the complete time-optimal family at the controller's mode speeds).

* **Noise-free**: one run per start; the ratio ≥ 1 up to the sampling (the closed loop
  stops at the first sample inside the disc: at most one Δt late).
* **Under noise** (``amplitude`` > 0, ``runs`` per start): the mean time of the runs
  that reach, over the optimal time, and the reach rate per start.

By the plant's invariance under rotation and translation the outcome depends only on
the distance d and the deviation v = heading − bearing (rad, (−π, π]; v < 0: the goal is
on the robot's left), so every start is placed at (0, 0, v) with its goal at (d, 0) and
can be replayed with ``softdubins simulate --start 0,0,V --goal D,0``.  Each start's
noise is its own (run ids ``start × runs …``), so the results do not depend on how the
starts are split among workers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from analysis.parallel import Workers, check_workers, mapper
from hybrid.checks import check_int, check_number, none_if_nan
from hybrid.controller import Controller
from hybrid.modes import PAPER_MODES, ModeSet
from hybrid.results import wilson_interval
from hybrid.robot import Robot, nominal_robot
from hybrid.simulate import Campaign, simulate

__all__ = ["DISTANCES", "NEAR", "OptimalityStudy", "regions", "run_optimality", "sample_starts"]

#: Range of the start–goal distance d, R_min.
DISTANCES: Final = (1.5, 15.0)
#: Starts closer than this are "near", R_min.
NEAR: Final = 5.0
#: Starts per work item.
_CHUNK: Final = 25


def sample_starts(starts: int, seed: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(d, v) of ``starts`` random starts: d uniform on :data:`DISTANCES` (R_min), v
    uniform on [−π, π) (rad)."""
    rng = np.random.default_rng([check_int("seed", seed, 0), 15])
    d = rng.uniform(*DISTANCES, check_int("starts", starts, 1))
    return d, rng.uniform(-math.pi, math.pi, starts)


def regions(d: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.str_]:
    """Region of each start: where the goal lies (ahead |v| ≤ 45°, behind |v| ≥ 135°,
    left v < 0, right v > 0 in between) and whether it is near (d < :data:`NEAR`)."""
    a = np.abs(v)
    side = np.where(a <= math.pi / 4, "ahead", np.where(a >= 3 * math.pi / 4, "behind",
                                                          np.where(v < 0, "left", "right")))
    return np.char.add(side, np.where(d < NEAR, " near", " far"))


@dataclass(frozen=True)
class OptimalityStudy:
    """Per-start outcomes of :func:`run_optimality`.

    Attributes
    ----------
    d, v : numpy.ndarray
        Start distance (R_min) and deviation (rad) of each start.
    optimal : numpy.ndarray
        Time of the fastest path into the goal disc, s; for pose goals, to the goal
        point at its heading exactly (:func:`hybrid.disc_goals.time_to_pose`).
    time : numpy.ndarray
        Noise-free closed-loop time to reach, s (NaN: not reached in the time limit).
    noisy_time, noisy_reach : numpy.ndarray or None
        Under noise: mean time of the runs that reach (NaN if none), s, and their share.
    config : dict
        Controller, layout, goal radius, Δt, robot, noise, runs, seed.
    phi : numpy.ndarray or None
        Goal heading of each start, rad, world frame (the goal bearing is 0); None: point
        goals.
    """

    d: NDArray[np.float64]
    v: NDArray[np.float64]
    optimal: NDArray[np.float64]
    time: NDArray[np.float64]
    noisy_time: NDArray[np.float64] | None
    noisy_reach: NDArray[np.float64] | None
    config: dict[str, Any]
    phi: NDArray[np.float64] | None = None

    @property
    def ratio(self) -> NDArray[np.float64]:
        """Noise-free closed-loop time over the optimal time (inf where not reached)."""
        return np.where(np.isfinite(self.time), self.time / self.optimal, np.inf)

    @property
    def noisy_ratio(self) -> NDArray[np.float64] | None:
        """Mean time under noise over the optimal time (inf where no run reached)."""
        if self.noisy_time is None:
            return None
        return np.where(np.isfinite(self.noisy_time), self.noisy_time / self.optimal, np.inf)

    def to_dict(self, worst: int = 10, law: str = "") -> dict[str, Any]:
        """``{"ratio", "reach_rate", "by_region", "worst", "noisy", "config"}`` (JSON-ready):
        ratio statistics over the starts that reach; the ``worst`` starts by ratio
        (unreached first), each with the command that replays it (``law``: the options
        that choose the controller, e.g. ``"--layout rsminus"``)."""
        ratio, reached = self.ratio, np.isfinite(self.time)
        out: dict[str, Any] = {"starts": int(self.d.size), **_summary(ratio),
                               "by_region": {}, "worst": [], "config": self.config}
        tags = regions(self.d, self.v)
        for tag in sorted(set(tags.tolist())):
            sel = tags == tag
            row = _summary(ratio[sel])
            if self.noisy_ratio is not None and self.noisy_reach is not None:
                row["noisy"] = _noisy(self.noisy_ratio[sel], self.noisy_reach[sel])
            out["by_region"][tag] = {"starts": int(sel.sum()), **row}
        for i in np.argsort(-np.where(reached, ratio, np.inf), kind="stable")[:worst]:
            out["worst"].append(self.start_record(int(i), law))
        if self.noisy_ratio is not None and self.noisy_reach is not None:
            out["noisy"] = _noisy(self.noisy_ratio, self.noisy_reach)
        return out

    def start_record(self, i: int, law: str = "") -> dict[str, Any]:
        """Start ``i`` as JSON-ready data, with the command that replays it (``law``: the
        options that choose the controller)."""
        v_deg = math.degrees(float(self.v[i]))
        heading = {} if self.phi is None else {"phi_deg": math.degrees(float(self.phi[i]))}
        goal = f"{float(self.d[i]):.6f},0" + ("" if self.phi is None
                                               else f",{heading['phi_deg']:.6f}")
        return {"d": float(self.d[i]), "v_deg": v_deg, **heading,
                "region": str(regions(self.d, self.v)[i]),
                "optimal_s": float(self.optimal[i]), "time_s": none_if_nan(float(self.time[i])),
                "ratio": float(self.ratio[i]) if np.isfinite(self.ratio[i]) else None,
                "replay": f"softdubins simulate --start 0,0,{v_deg:.6f} --deg --goal {goal} "
                          f"--runs 1{' ' + law if law else ''}"}


def _summary(ratio: NDArray[np.float64]) -> dict[str, Any]:
    """Reach rate (its 95 % Wilson interval) and the median, p90 and max ratio of the
    starts that reach (None if none does)."""
    ok = ratio[np.isfinite(ratio)]
    return {"reach_rate": ok.size / max(ratio.size, 1),
            "reach_rate_ci": list(wilson_interval(int(ok.size), int(ratio.size))),
            "ratio": _quantiles(ok)}


def _quantiles(ok: NDArray[np.float64]) -> dict[str, float | None]:
    """Median, p90 and max of finite ratios (None where there are none)."""
    return {k: float(np.quantile(ok, q)) if ok.size else None
            for k, q in (("median", 0.5), ("p90", 0.9), ("max", 1.0))}


def _noisy(ratio: NDArray[np.float64], reach: NDArray[np.float64]) -> dict[str, Any]:
    """Under noise: the mean per-start reach rate and the mean-time ratio quantiles."""
    return {"mean_reach_rate": float(np.mean(reach)),
            "ratio": _quantiles(ratio[np.isfinite(ratio)])}


def mode_set(controller: Controller) -> ModeSet:
    """The controller's S+, S− and R modes as a :class:`hybrid.modes.ModeSet`; a mode it
    does not drive (``forward`` has no S−) takes the paper's speed: the yardstick is the
    robot's fastest path, whatever the law chooses not to use."""
    return ModeSet(*(controller.modes[m.name].mode if m.name in controller.modes else m
                     for m in PAPER_MODES))


@dataclass(frozen=True)
class _Item:
    """Starts ``first`` … of a study: everything one work item needs."""

    controller: Controller
    robot: Robot
    d: NDArray[np.float64]
    v: NDArray[np.float64]
    first: int
    runs: int
    seed: int
    phi: NDArray[np.float64] | None = None


def _evaluate(item: _Item) -> tuple[NDArray[np.float64], ...]:
    """(optimal, noise-free time, noisy mean time, noisy reach rate) of the item's starts."""
    from hybrid.disc_goals import time_to_disc, time_to_pose

    ctrl, n = item.controller, item.d.size
    starts = np.column_stack([np.zeros((n, 2)), item.v])
    goals = np.column_stack([item.d, np.zeros(n)])
    if item.phi is None:
        optimal = time_to_disc(item.v, item.d, ctrl.goal_radius, modes=mode_set(ctrl))
    else:  # the planning frame's bearing is 0: beta = phi
        optimal = time_to_pose(item.v, item.phi, item.d, modes=mode_set(ctrl))
        goals = np.column_stack([goals, item.phi])
    clean = simulate(ctrl, item.robot.replace(noise="none", amplitude=0.0),
                     Campaign(starts, goals, runs=n, time_limit=_limit(ctrl)))
    if not item.runs:
        return optimal, clean.time_to_reach, np.full(n, np.nan), np.full(n, np.nan)
    k = item.runs
    noisy = simulate(ctrl, item.robot, Campaign(np.repeat(starts, k, axis=0),
                                               np.repeat(goals, k, axis=0), runs=n * k,
                                               seed=item.seed, first_run=item.first * k,
                                               time_limit=_limit(ctrl)))
    t = noisy.time_to_reach.reshape(n, k)
    reached = np.isfinite(t)
    with np.errstate(invalid="ignore"):
        mean = np.where(reached.any(axis=1), np.nansum(t, axis=1) / reached.sum(axis=1), np.nan)
    return optimal, clean.time_to_reach, mean, reached.mean(axis=1)


def _limit(controller: Controller) -> float:
    """One time limit for every start of a study: the default of the farthest possible
    start (d = 15), so that it does not depend on which starts an item holds."""
    from hybrid.simulate import time_limit_for

    return time_limit_for(controller, DISTANCES[1])


def run_optimality(controller: Controller, *, starts: int = 300, seed: int = 0,
                   robot: Robot | None = None, amplitude: float = 0.0, runs: int = 0,
                   pose: bool = False, workers: Workers = 1) -> OptimalityStudy:
    """Closed-loop time over the optimal time from ``starts`` random starts.

    Parameters
    ----------
    controller : Controller
        The law (its goal radius is the goal disc's).
    starts : int, optional
        Random starts (:func:`sample_starts`).
    seed : int, optional
        Seed of the starts and of the noise.
    robot : Robot, optional
        The robot it drives (default: the controller's nominal robot); its noise kind is
        used under noise (Gaussian if it has none).
    amplitude : float, optional
        Noise amplitude of the noisy study (R_min and rad per sample); 0: none.
    runs : int, optional
        Noisy runs per start (0: noise-free only).
    pose : bool, optional
        Goals with a heading, uniform on [−π, π) (the synthesis layout only): reached
        within the controller's heading tolerance; the optimum is the fastest path to
        the exact pose.
    workers : int, Engine or Map, optional
        Where the starts run, :data:`_CHUNK` per work item (:data:`analysis.parallel.Workers`).
    """
    check_workers(workers)
    check_number("amplitude", amplitude, (0.0, math.inf))
    check_int("runs", runs, 0)
    if (amplitude > 0.0) != (runs > 0):
        raise ValueError(f"a noisy study needs both amplitude > 0 and runs > 0, got amplitude "
                         f"{amplitude} and runs {runs}")
    base = nominal_robot(controller) if robot is None else robot
    noisy = base.replace(noise=base.noise if base.noise != "none" else "gauss",
                         amplitude=amplitude) if runs else base
    d, v = sample_starts(starts, seed)
    phi = np.random.default_rng([seed, 16]).uniform(-math.pi, math.pi, starts) if pose else None
    controller.check_goal_heading(phi)
    items = [_Item(controller, noisy, d[i:i + _CHUNK], v[i:i + _CHUNK], i, runs, seed,
                   None if phi is None else phi[i:i + _CHUNK])
             for i in range(0, starts, _CHUNK)]
    with mapper(workers, size=len(items)) as pmap:
        parts = pmap(_evaluate, items)
    optimal, time, mean, reach = (np.concatenate([p[j] for p in parts]) for j in range(4))
    config = {"controller": controller.name, "controller_hash": controller.content_hash,
              "layout": controller.layout.name, "goal_radius": controller.goal_radius,
              "dt": controller.sample_time, "robot": base.record(), "seed": seed,
              "distances": list(DISTANCES), "noise": noisy.noise if runs else "none",
              "amplitude": amplitude, "runs_per_start": runs,
              "time_limit": _limit(controller), "pose": pose,
              **({"heading_tolerance": controller.heading_tolerance} if pose else {})}
    return OptimalityStudy(d, v, optimal, time, mean if runs else None,
                           reach if runs else None, config, phi)

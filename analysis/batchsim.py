"""Several noise campaigns of one controller in one time loop, with optional camera delay.

:func:`hybrid.simulate.simulate` runs one noise condition per call, and its cost is
dominated by the per-step overhead of the Python time loop (about 0.5 ms per step
whether 20 or 600 runs are live).  The tuner scores a candidate on six conditions
with a few hundred runs each, so it stacks them: :func:`simulate_groups` runs G
groups (noise kind, amplitude, seed) × N runs as one (G·N, 3) state through the
same sampled-data loop.  It also implements a camera latency of L frames (the
controller sees the pose of L samples ago, the start pose before that, and
declares DONE on that delayed view, as the bench would), for which
:func:`~hybrid.simulate.simulate` has no hook.

The loop mirrors :func:`hybrid.simulate.simulate` for a single goal without drift:
observe → :meth:`hybrid.controller.Controller.select_codes` (the only copy of the
law) → zero-order hold for Δt (Euler step of eq. 20 or exact arc) → noise
``a·state_noise(key, run, k)`` with the key of :func:`hybrid.simulate.stream_key`
→ kicks.  With L = 0 each group reproduces ``simulate`` with the same seed run by
run (tested), and with L > 0 it shares that campaign's noise (common random numbers).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.controller import Controller
from hybrid.geometry import check_finite
from hybrid.modes import propagate
from hybrid.simulate import Kick, SimulationResult, check_noise, state_noise, stream_key

__all__ = ["NoiseGroup", "noise_table", "simulate_groups"]


@dataclass(frozen=True)
class NoiseGroup:
    """One campaign of a batch: noise kind, amplitude and integer seed.

    Parameters
    ----------
    noise : {"none", "gauss", "uniform"}
        Noise type.
    amplitude : float
        a ≥ 0 (R_min units on x, y; rad on θ).
    seed : int
        Noise seed (as for :func:`hybrid.simulate.simulate`).
    """

    noise: str
    amplitude: float
    seed: int

    def __post_init__(self) -> None:
        a = check_noise(self.noise, self.amplitude)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise ValueError(f"seed must be an integer, got {self.seed!r}")
        object.__setattr__(self, "amplitude", a)


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def noise_table(groups: Sequence[NoiseGroup], runs: int, steps: int) -> NDArray[np.float64]:
    """Every noise value of a batch: array (steps, G·runs, 3), amplitudes applied.

    Row ``k`` holds ``a_g · state_noise(key_g, i, k)`` for run i of group g at index
    ``g·runs + i``: the values :func:`simulate_groups` draws on the fly.  Worth
    computing once when many controllers are scored on the same seeds.

    Parameters
    ----------
    groups : sequence of NoiseGroup
        The campaigns.
    runs : int
        Runs per group.
    steps : int
        Time steps (``ceil(time_limit / dt)``).
    """
    runs = _check_int("runs", runs, 1)
    steps = _check_int("steps", steps, 0)
    keys = [stream_key(g.seed) for g in groups]
    table = np.zeros((steps, len(groups) * runs, 3))
    ids = np.arange(runs)
    for i, (g, key) in enumerate(zip(groups, keys, strict=True)):
        if g.noise == "none" or g.amplitude == 0.0:
            continue
        for k in range(steps):
            table[k, i * runs:(i + 1) * runs] = g.amplitude * state_noise(key, ids, k, g.noise)
    return table


def simulate_groups(controller: Controller, start: ArrayLike, goal: ArrayLike,
                    groups: Sequence[NoiseGroup], *, runs: int, time_limit: float,
                    latency: int = 0, integrator: str = "euler",
                    kicks: Sequence[Kick] = (),
                    table: NDArray[np.float64] | None = None) -> list[SimulationResult]:
    """Run every group's campaign in one loop; one result per group.

    Parameters
    ----------
    controller : Controller
        Law, plant modes, sample time and goal radius.
    start : array_like, (3,) or (G, 3)
        Start pose, world frame, R_min units, rad: one for every group, or one row
        per group (so campaigns from several starts share one loop).
    goal : array_like, (2,)
        Goal position, world frame, R_min units.
    groups : sequence of NoiseGroup
        The campaigns.
    runs : int
        Runs per group.
    time_limit : float
        s, > 0.
    latency : int, optional
        Frames of observation delay, ≥ 0.
    integrator : {"euler", "exact"}, optional
        Plant step.
    kicks : sequence of Kick, optional
        Pose kicks applied to every live run.
    table : numpy.ndarray, optional
        Precomputed :func:`noise_table` of these groups (shape checked).

    Returns
    -------
    list of SimulationResult
        Without trajectories; ``waypoints_reached`` is 1 for reaching runs.
    """
    runs = _check_int("runs", runs, 1)
    latency = _check_int("latency", latency, 0)
    if not groups:
        raise ValueError("groups must not be empty")
    if integrator not in ("euler", "exact"):
        raise ValueError(f"integrator must be 'euler' or 'exact', got {integrator!r}")
    limit = float(check_finite("time_limit", time_limit))
    if limit <= 0.0:
        raise ValueError(f"time_limit must be > 0 s, got {time_limit!r}")
    start_arr = _group_starts(check_finite("start", start), len(groups))
    goal_arr = check_finite("goal", goal).reshape(2)
    loop = _Loop(controller, np.repeat(start_arr, runs, axis=0), goal_arr, len(groups) * runs,
                 latency, integrator)
    keys = [stream_key(g.seed) for g in groups]
    dt = controller.sample_time
    n_steps = math.ceil(limit / dt - 1e-9)
    if table is not None and table.shape != (n_steps, len(groups) * runs, 3):
        raise ValueError(f"table must have shape {(n_steps, len(groups) * runs, 3)}, got "
                         f"{table.shape}")
    kick_steps = [(math.floor(k.time / dt + 1e-9), k) for k in kicks]
    k = 0
    for k in range(n_steps + 1):
        code = loop.decide(k)
        if k == n_steps or not loop.active.any():
            break
        live = np.flatnonzero(loop.active)
        eps = table[k, live] if table is not None else _noise(groups, keys, live, runs, k)
        loop.advance(live, code[live], eps, [kk for s, kk in kick_steps if s == k])
    return [loop.result(g, key, i, runs, k, limit, kicks)
            for i, (g, key) in enumerate(zip(groups, keys, strict=True))]


def _group_starts(start: NDArray[np.float64], n_groups: int) -> NDArray[np.float64]:
    """Start poses as an array (G, 3): one pose broadcast, or one row per group."""
    if start.shape == (3,):
        return np.broadcast_to(start, (n_groups, 3)).copy()
    if start.shape != (n_groups, 3):
        raise ValueError(f"start must have shape (3,) or ({n_groups}, 3), got {start.shape}")
    return start


def _noise(groups: Sequence[NoiseGroup], keys: Sequence[int], live: NDArray[np.intp],
           runs: int, k: int) -> NDArray[np.float64] | None:
    if all(g.noise == "none" or g.amplitude == 0.0 for g in groups):
        return None
    eps = np.zeros((live.size, 3))
    group_of = live // runs
    for i, (g, key) in enumerate(zip(groups, keys, strict=True)):
        if g.noise == "none" or g.amplitude == 0.0:
            continue
        sel = group_of == i
        if sel.any():
            eps[sel] = g.amplitude * state_noise(key, live[sel] - i * runs, k, g.noise)
    return eps


class _Loop:
    """Full-size per-run state with an active mask (internal)."""

    def __init__(self, ctrl: Controller, start: NDArray[np.float64], goal: NDArray[np.float64],
                 n: int, latency: int, integrator: str) -> None:
        self.ctrl = ctrl
        self.goal = goal
        self.start = start
        self.integrator = integrator
        self.pose = np.broadcast_to(start, (n, 3)).copy()
        self.s0 = np.hypot(goal[0] - self.pose[:, 0], goal[1] - self.pose[:, 1])
        self.history = [self.pose.copy() for _ in range(latency)]
        self.active = np.ones(n, dtype=bool)
        self.previous = np.full(n, -1, dtype=np.intp)
        self.last_actuated = np.full(n, -1, dtype=np.intp)
        self.time_to_reach = np.full(n, np.nan)
        self.path_length = np.zeros(n)
        self.switches = np.zeros(n, dtype=np.int64)
        self.u1, self.u2 = ctrl.velocities()

    def decide(self, k: int) -> NDArray[np.intp]:
        """Select modes from the (delayed) poses; record runs that reach at sample k."""
        done = self.ctrl.automaton.done_code
        seen = self.history[0] if self.history else self.pose
        live = np.flatnonzero(self.active)
        obs = self.ctrl.observe(seen[live], self.goal, self.s0[live])
        code = np.full(self.pose.shape[0], done, dtype=np.intp)
        code[live] = self.ctrl.select_codes(obs, self.previous[live])
        finished = self.active & (code == done)
        self.time_to_reach[finished] = k * self.ctrl.sample_time
        self.active &= ~finished
        actuated = self.active & (code < done)
        self.switches += actuated & (self.last_actuated >= 0) & (code != self.last_actuated)
        self.last_actuated = np.where(actuated, code, self.last_actuated)
        self.previous = np.where(self.active, code, self.previous)
        return code

    def advance(self, live: NDArray[np.intp], code: NDArray[np.intp],
                eps: NDArray[np.float64] | None, kicks: Sequence[Kick]) -> None:
        """One zero-order-hold step of the live runs."""
        old = self.pose[live]
        u1, u2 = self.u1[code], self.u2[code]
        dt = self.ctrl.sample_time
        if self.integrator == "exact":
            new = propagate(old, u1, u2, dt)
        else:
            new = np.empty_like(old)
            new[:, 0] = old[:, 0] + u1 * np.cos(old[:, 2]) * dt
            new[:, 1] = old[:, 1] + u1 * np.sin(old[:, 2]) * dt
            new[:, 2] = old[:, 2] + u2 * dt
        if eps is not None:
            new += eps
        for kick in kicks:
            new += np.array([kick.dx, kick.dy, kick.dtheta])
        self.path_length[live] += np.hypot(new[:, 0] - old[:, 0], new[:, 1] - old[:, 1])
        if self.history:
            self.history.append(self.pose.copy())
            self.history.pop(0)
        self.pose[live] = new

    def pose_start(self, index: int) -> list[float]:
        """Start pose of run ``index``."""
        start = self.start if self.start.ndim == 1 else self.start[index]
        return [float(v) for v in start]

    def result(self, group: NoiseGroup, key: int, i: int, runs: int, steps: int, limit: float,
               kicks: Sequence[Kick]) -> SimulationResult:
        """The SimulationResult of group i."""
        sl = slice(i * runs, (i + 1) * runs)
        ttr = self.time_to_reach[sl].copy()
        reached = np.isfinite(ttr)
        ctrl = self.ctrl
        config = {"controller": ctrl.name, "controller_hash": ctrl.content_hash,
                  "layout": ctrl.layout.name, "goal_radius": ctrl.goal_radius,
                  "time_limit": limit, "dt": ctrl.sample_time, "integrator": self.integrator,
                  "noise": group.noise, "amplitude": group.amplitude, "seed": int(group.seed),
                  "noise_key": key, "latency": len(self.history),
                  "start": self.pose_start(i * runs), "goals": [self.goal.tolist()],
                  "kicks": [kk.to_dict() for kk in kicks]}
        return SimulationResult(reached=reached, time_to_reach=ttr,
                                path_length=self.path_length[sl].copy(),
                                switches=self.switches[sl].copy(),
                                waypoints_reached=reached.astype(np.int64),
                                final_pose=self.pose[sl].copy(), steps=steps, config=config)

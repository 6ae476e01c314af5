"""Vectorised sampled-data simulation of the closed loop (paper §IV-C, eq. 20).

At every sample ``t_k = k·Δt`` (Δt = the controller's sample time, 1/15 s for the
paper) each run observes its pose, the controller selects a mode
(:meth:`hybrid.controller.Controller.select_codes`, the only copy of the law), and
the mode's input ``(u1, u2)`` is held for Δt (zero-order hold).  The state update
is either the paper's Euler step (eq. 20)::

    x += u1 cos θ Δt + ε_x,   y += u1 sin θ Δt + ε_y,   θ += u2 Δt + ε_θ

or the exact arc of :func:`hybrid.modes.propagate` plus the same noise.  The noise
ε is ``a·N(0, 1)`` (``"gauss"``) or ``a·U[-1, 1]`` (``"uniform"``), independent per
component, run and step.  Disturbances: pose kicks at given times (the paper's
wind, §V-C) and a constant drift velocity field.

Runs are vectorised: the state is an (N, 3) array and the only Python loop is over
time; finished runs are dropped from the arrays.  The noise is counter-based
(:func:`state_noise`): the value for run i at step k is a pure function of
(seed, i, k), so the same seed gives the same noise to run i of every controller
and of every campaign size (common random numbers), and only live runs cost.

A run *reaches* when the controller selects DONE for the final goal (distance ≤
goal radius at a sample) before the time limit; the simulation stops when every
run has reached or time is up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.automaton import Mission
from hybrid.controller import Controller
from hybrid.geometry import check_finite
from hybrid.modes import propagate

__all__ = [
    "INTEGRATORS",
    "NOISE_KINDS",
    "Kick",
    "SimulationResult",
    "check_noise",
    "default_time_limit",
    "simulate",
    "state_noise",
    "stream_key",
    "wilson_interval",
]

NOISE_KINDS: Final = ("none", "gauss", "uniform")
INTEGRATORS: Final = ("euler", "exact")
#: Two-sided 95 % standard normal quantile.
Z95: Final = 1.959963984540054


@dataclass(frozen=True)
class Kick:
    """An instantaneous pose disturbance (the paper's wind gust).

    Parameters
    ----------
    time : float
        When it acts, s; applied after the step that crosses this time.
    dx, dy : float
        Position jump, world frame, normalised (R_min units).
    dtheta : float
        Heading jump, rad (positive: counter-clockwise).
    """

    time: float
    dx: float = 0.0
    dy: float = 0.0
    dtheta: float = 0.0

    def __post_init__(self) -> None:
        for name in ("time", "dx", "dy", "dtheta"):
            object.__setattr__(self, name, float(check_finite(f"kick.{name}", getattr(self, name))))
        if self.time < 0.0:
            raise ValueError(f"kick.time must be >= 0 s, got {self.time!r}")

    def to_dict(self) -> dict[str, float]:
        """Return ``{"time", "dx", "dy", "dtheta"}``."""
        return {"time": self.time, "dx": self.dx, "dy": self.dy, "dtheta": self.dtheta}


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % for the default z).

    Parameters
    ----------
    successes, n : int
        Number of successes and of trials (n ≥ 1).
    z : float, optional
        Normal quantile.
    """
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need n >= 1 and 0 <= successes <= n, got {successes!r}, {n!r}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At p = 0 or 1 the bound is exactly 0 or 1 (rounding would leave 1 - 1e-16).
    lo = 0.0 if successes == 0 else max(0.0, min(p, centre - half))
    hi = 1.0 if successes == n else min(1.0, max(p, centre + half))
    return lo, hi


def default_time_limit(controller: Controller, start_xy: ArrayLike, mission: Mission) -> float:
    """Default time limit, s: 4 × (mission length / slowest speed + one full slowest turn).

    The mission length is the polyline start → waypoints → goal (R_min units); the
    speeds are the controller's non-zero |u1| and |u2|.  For the paper's modes and
    d = 10 this is 4·(10/0.37 + 2π/0.37) ≈ 176 s, about six times the nominal RS+
    time from (0, 0, π/6).
    """
    speeds = [abs(m.u1) for m in controller.modes.values() if m.u1 != 0.0]
    rates = [abs(m.u2) for m in controller.modes.values() if m.u2 != 0.0]
    if not speeds:
        raise ValueError("the controller has no mode that moves (all u1 = 0)")
    turn = 2.0 * math.pi / min(rates) if rates else 0.0
    return 4.0 * (mission.length(start_xy) / min(speeds) + turn)


@dataclass(frozen=True)
class SimulationResult:
    """Outcome of a Monte Carlo campaign (N runs).

    Attributes
    ----------
    reached : numpy.ndarray of bool, (N,)
        Whether each run reached the final goal within the time limit.
    time_to_reach : numpy.ndarray, (N,)
        Time of the sample at which DONE was selected, s (NaN if not reached).
    path_length : numpy.ndarray, (N,)
        Distance travelled until reaching or the time limit, R_min units (noise included).
    switches : numpy.ndarray of int, (N,)
        Changes between actuated modes (the final switch to DONE not counted).
    waypoints_reached : numpy.ndarray of int, (N,)
        Goals reached, including the final one.
    final_pose : numpy.ndarray, (N, 3)
        Pose when the run stopped, world frame.
    steps : int
        Time steps simulated.
    config : dict
        Everything needed to reproduce the run (controller hash, start, goals,
        noise, amplitude, seed, integrator, dt, time limit, disturbances).
    trajectory : numpy.ndarray or None, (R, T, 3)
        Poses of the first R runs every ``record_every`` steps (NaN after a run stops).
    trajectory_time : numpy.ndarray or None, (T,)
        Sample times of ``trajectory``, s.
    trajectory_modes : numpy.ndarray or None, (R, T)
        Mode names in force at those samples ("" after a run stops).
    """

    reached: NDArray[np.bool_]
    time_to_reach: NDArray[np.float64]
    path_length: NDArray[np.float64]
    switches: NDArray[np.int64]
    waypoints_reached: NDArray[np.int64]
    final_pose: NDArray[np.float64]
    steps: int
    config: dict[str, Any]
    trajectory: NDArray[np.float64] | None = None
    trajectory_time: NDArray[np.float64] | None = None
    trajectory_modes: NDArray[np.str_] | None = None

    @property
    def runs(self) -> int:
        """Number of runs N."""
        return int(self.reached.size)

    @property
    def reach_rate(self) -> float:
        """Fraction of runs that reached the goal."""
        return float(self.reached.mean())

    @property
    def reach_rate_ci(self) -> tuple[float, float]:
        """95 % Wilson interval of the reach rate."""
        return wilson_interval(int(self.reached.sum()), self.runs)

    @property
    def mean_time(self) -> float:
        """Mean time to reach over the runs that reach, s (NaN if none)."""
        return float(np.mean(self.time_to_reach[self.reached])) if self.reached.any() else math.nan

    @property
    def mean_switches(self) -> float:
        """Mean number of mode switches over the runs that reach (NaN if none)."""
        return float(np.mean(self.switches[self.reached])) if self.reached.any() else math.nan

    def to_evidence(self, source: str = "hybrid.simulate") -> dict[str, Any]:
        """An evidence record for a controller file: the reach rate, its 95 % CI, the
        number of runs and every condition of the campaign."""
        cfg = self.config
        conditions: dict[str, Any] = {
            "noise": cfg["noise"], "amplitude": cfg["amplitude"], "integrator": cfg["integrator"],
            "dt": cfg["dt"], "time_limit": cfg["time_limit"], "goal_radius": cfg["goal_radius"],
            "start": cfg["start"], "goal": cfg["goals"][-1], "waypoints": len(cfg["goals"]) - 1,
            "kicks": len(cfg["kicks"]), "drift": cfg["drift"], "layout": cfg["layout"],
        }
        if cfg["seed"] is not None:
            conditions["seed"] = cfg["seed"]
        return {"metric": "reach_rate", "value": self.reach_rate,
                "ci": list(self.reach_rate_ci), "runs": self.runs, "source": source,
                "conditions": conditions}

    def to_dict(self, per_run: bool = False) -> dict[str, Any]:
        """Summary (and, if ``per_run``, the per-run arrays) as JSON-ready data (NaN → None)."""
        out: dict[str, Any] = {
            "runs": self.runs,
            "reach_rate": self.reach_rate,
            "reach_rate_ci": list(self.reach_rate_ci),
            "mean_time": _finite_or_none(self.mean_time),
            "mean_switches": _finite_or_none(self.mean_switches),
            "mean_path_length": _finite_or_none(
                float(np.mean(self.path_length[self.reached])) if self.reached.any() else math.nan),
            "steps": self.steps,
            **self.config,
        }
        if per_run:
            out["per_run"] = {
                "reached": self.reached.tolist(),
                "time_to_reach": [_finite_or_none(x) for x in self.time_to_reach.tolist()],
                "path_length": self.path_length.tolist(),
                "switches": self.switches.tolist(),
                "waypoints_reached": self.waypoints_reached.tolist(),
            }
        return out


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


@dataclass
class _State:
    """Per-run arrays of the runs still going (compacted as runs finish; internal)."""

    ids: NDArray[np.intp]
    pose: NDArray[np.float64]
    index: NDArray[np.intp]
    s0: NDArray[np.float64]
    previous: NDArray[np.intp]
    last_actuated: NDArray[np.intp]
    path_length: NDArray[np.float64]
    switches: NDArray[np.int64]
    waypoints: NDArray[np.int64]

    def keep(self, mask: NDArray[np.bool_]) -> None:
        """Drop the runs where ``mask`` is False."""
        for name in ("ids", "pose", "index", "s0", "previous", "last_actuated", "path_length",
                     "switches", "waypoints"):
            setattr(self, name, getattr(self, name)[mask])


@dataclass
class _Outcome:
    """Full-size per-run results, filled in as runs finish (internal)."""

    time_to_reach: NDArray[np.float64]
    path_length: NDArray[np.float64]
    switches: NDArray[np.int64]
    waypoints: NDArray[np.int64]
    final_pose: NDArray[np.float64]

    def store(self, st: _State, mask: NDArray[np.bool_] | None = None) -> None:
        """Copy the final values of the runs in ``mask`` (all when None)."""
        sel = slice(None) if mask is None else mask
        ids = st.ids[sel]
        self.path_length[ids] = st.path_length[sel]
        self.switches[ids] = st.switches[sel]
        self.waypoints[ids] = st.waypoints[sel]
        self.final_pose[ids] = st.pose[sel]


def _initial_state(start: NDArray[np.float64], runs: int, mission: Mission) -> _State:
    pose = np.broadcast_to(start, (runs, 3)).copy()
    goal = mission.goal_of(np.zeros(runs, dtype=np.intp))
    s0 = np.hypot(goal[..., 0] - pose[:, 0], goal[..., 1] - pose[:, 1])
    return _State(ids=np.arange(runs), pose=pose, index=np.zeros(runs, dtype=np.intp), s0=s0,
                  previous=np.full(runs, -1, dtype=np.intp),
                  last_actuated=np.full(runs, -1, dtype=np.intp),
                  path_length=np.zeros(runs), switches=np.zeros(runs, dtype=np.int64),
                  waypoints=np.zeros(runs, dtype=np.int64))


def _decide(ctrl: Controller, mission: Mission, st: _State
            ) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Select modes for the live runs, moving runs on to their next waypoint.

    Returns the codes and the mask of runs that reached the final goal now.
    """
    done = ctrl.automaton.done_code
    obs = ctrl.observe(st.pose, mission.goal_of(st.index), st.s0)
    code = ctrl.select_codes(obs, st.previous)
    for _ in range(mission.size):  # a pose may sit inside several consecutive goal radii
        moving = (code == done) & ~mission.is_final(st.index)
        if not moving.any():
            break
        st.waypoints += moving
        new_index, new_s0 = mission.advance(st.pose, st.index, moving)
        st.index = new_index
        st.s0 = np.where(moving, new_s0, st.s0)
        st.previous = np.where(moving, -1, st.previous)
        obs = ctrl.observe(st.pose, mission.goal_of(st.index), st.s0)
        code = np.where(moving, ctrl.select_codes(obs, st.previous), code)
    finished = code == done
    st.waypoints += finished
    actuated = code < done
    counted = actuated & (st.last_actuated >= 0) & (code != st.last_actuated)
    st.switches += counted
    st.last_actuated = np.where(actuated, code, st.last_actuated)
    st.previous = code
    return code, finished


_GOLDEN: Final = np.uint64(0x9E3779B97F4A7C15)
_MIX1: Final = np.uint64(0xBF58476D1CE4E5B9)
_MIX2: Final = np.uint64(0x94D049BB133111EB)


def _mix(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """SplitMix64 finaliser (a bijection of uint64, wrapping arithmetic)."""
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


def _uniforms(key: int, ids: NDArray[np.intp], step: int, count: int) -> NDArray[np.float64]:
    """``count`` uniforms in [0, 1) per run: a pure function of (key, run id, step)."""
    base = _mix(np.array([key], dtype=np.uint64) + np.array([step], dtype=np.uint64) * _GOLDEN)
    lanes = np.arange(count, dtype=np.uint64)
    counter = ids.astype(np.uint64)[:, None] * np.uint64(count) + lanes[None, :]
    z = _mix(counter + base)
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def state_noise(key: int, ids: ArrayLike, step: int, kind: str) -> NDArray[np.float64]:
    """Unit-amplitude noise (n, 3) for runs ``ids`` at time step ``step``.

    Counter-based: the value for (key, run id, step) does not depend on how many runs
    there are or which are still going, which gives common random numbers across
    controllers and campaign sizes.  ``"gauss"``: N(0, 1) by Box–Muller;
    ``"uniform"``: U[-1, 1).

    Parameters
    ----------
    key : int
        Stream key in [0, 2**64), derived from the seed.
    ids : array_like of int
        Run indices ≥ 0.
    step : int
        Time step index ≥ 0.
    kind : {"gauss", "uniform"}
        Distribution.
    """
    idx = np.asarray(ids, dtype=np.intp).reshape(-1)
    if kind == "uniform":
        return 2.0 * _uniforms(key, idx, step, 3) - 1.0
    u = _uniforms(key, idx, step, 4)
    radius = np.sqrt(-2.0 * np.log1p(-u[:, :2]))   # 1 - u in (0, 1]
    angle = 2.0 * math.pi * u[:, 2:]
    out = np.empty((idx.size, 3))
    out[:, 0] = radius[:, 0] * np.cos(angle[:, 0])
    out[:, 1] = radius[:, 0] * np.sin(angle[:, 0])
    out[:, 2] = radius[:, 1] * np.cos(angle[:, 1])
    return out


def stream_key(seed: int | np.random.Generator | None) -> int:
    """A 64-bit noise stream key from a seed or Generator (None: fresh entropy)."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return int(rng.integers(0, 2**63, dtype=np.int64)) * 2 + int(rng.integers(0, 2))


def _step(pose: NDArray[np.float64], u1: NDArray[np.float64], u2: NDArray[np.float64],
          dt: float, integrator: str) -> NDArray[np.float64]:
    if integrator == "exact":
        return propagate(pose, u1, u2, dt)
    out = np.empty_like(pose)
    out[:, 0] = pose[:, 0] + u1 * np.cos(pose[:, 2]) * dt
    out[:, 1] = pose[:, 1] + u1 * np.sin(pose[:, 2]) * dt
    out[:, 2] = pose[:, 2] + u2 * dt
    return out


def check_noise(noise: str, amplitude: float) -> float:
    """Validate a noise model of eq. (20); returns the amplitude as a float.

    Parameters
    ----------
    noise : {"none", "gauss", "uniform"}
        Noise kind.
    amplitude : float
        a ≥ 0 (R_min units on x, y; rad on θ).
    """
    if noise not in NOISE_KINDS:
        raise ValueError(f"noise must be one of {NOISE_KINDS}, got {noise!r}")
    a = float(check_finite("amplitude", amplitude))
    if a < 0.0:
        raise ValueError(f"amplitude must be >= 0, got {amplitude!r}")
    return a


def _check_options(noise: str, amplitude: float, integrator: str, runs: int) -> float:
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    if isinstance(runs, bool) or not isinstance(runs, int | np.integer) or runs < 1:
        raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
    return check_noise(noise, amplitude)


def _goals(goal: ArrayLike, waypoints: ArrayLike | None) -> Mission:
    g = check_finite("goal", goal).reshape(-1)
    if g.shape != (2,):
        raise ValueError(f"goal must be (x, y), got {goal!r}")
    wp = np.zeros((0, 2)) if waypoints is None else check_finite("waypoints", waypoints)
    wp = wp.reshape(-1, 2) if wp.size else np.zeros((0, 2))
    return Mission(np.vstack([wp, g[None, :]]))


def simulate(controller: Controller, start: ArrayLike, goal: ArrayLike, *,
             waypoints: ArrayLike | None = None, runs: int = 1,
             noise: Literal["none", "gauss", "uniform"] = "none", amplitude: float = 0.0,
             seed: int | np.random.Generator | None = None,
             integrator: Literal["euler", "exact"] = "euler", time_limit: float | None = None,
             kicks: Sequence[Kick] = (), drift: ArrayLike = (0.0, 0.0),
             record_every: int | None = None, record_runs: int = 0) -> SimulationResult:
    """Monte Carlo of the sampled-data closed loop, vectorised across runs.

    Parameters
    ----------
    controller : Controller
        The feedback law, its sample time Δt and goal radius.
    start : array_like, (3,)
        Start pose ``[x, y, theta]``, world frame, R_min units, rad (same for all runs).
    goal : array_like, (2,)
        Final goal position, world frame, R_min units.
    waypoints : array_like, (K, 2), optional
        Intermediate goals visited first, in order; s0 is reset at each.
    runs : int, optional
        Number of runs N.
    noise : {"none", "gauss", "uniform"}, optional
        Additive state noise per step: ``a·N(0,1)`` or ``a·U[-1,1]`` on x, y, θ.
    amplitude : float, optional
        Noise amplitude a (R_min units for x, y; rad for θ), ≥ 0.
    seed : int or numpy.random.Generator, optional
        Randomness; the same seed gives the same noise to the same run index.
    integrator : {"euler", "exact"}, optional
        Eq. (20) Euler step, or the exact arc (:func:`hybrid.modes.propagate`).
    time_limit : float, optional
        Seconds; default :func:`default_time_limit`.
    kicks : sequence of Kick, optional
        Pose jumps applied to every active run at given times.
    drift : array_like, (2,), optional
        Constant drift velocity added to the position, R_min units per second.
    record_every : int, optional
        Record poses of the first ``record_runs`` runs every this many steps.
    record_runs : int, optional
        How many runs to record (0: none).

    Returns
    -------
    SimulationResult
    """
    a = _check_options(noise, amplitude, integrator, runs)
    start_arr = check_finite("start", start).reshape(-1)
    if start_arr.shape != (3,):
        raise ValueError(f"start must be (x, y, theta), got {start!r}")
    mission = _goals(goal, waypoints)
    drift_arr = check_finite("drift", drift).reshape(-1)
    if drift_arr.shape != (2,):
        raise ValueError(f"drift must be (vx, vy), got {drift!r}")
    limit = default_time_limit(controller, start_arr[:2], mission) if time_limit is None \
        else float(check_finite("time_limit", time_limit))
    if limit <= 0.0:
        raise ValueError(f"time_limit must be > 0 s, got {time_limit!r}")
    dt = controller.sample_time
    n_steps = math.ceil(limit / dt - 1e-9)
    key = stream_key(seed)
    recorder = _Recorder(record_every, min(record_runs, runs), n_steps)
    u1_of, u2_of = controller.velocities()
    st = _initial_state(start_arr, runs, mission)
    out = _Outcome(np.full(runs, np.nan), np.zeros(runs), np.zeros(runs, dtype=np.int64),
                   np.zeros(runs, dtype=np.int64), np.zeros((runs, 3)))
    kick_steps = [(math.floor(k.time / dt + 1e-9), k) for k in kicks]
    k = 0
    for k in range(n_steps + 1):
        code, finished = _decide(controller, mission, st)
        recorder.record(k, k * dt, st.ids, st.pose, code)
        if finished.any():
            out.time_to_reach[st.ids[finished]] = k * dt
            out.store(st, finished)
            st.keep(~finished)
            code = code[~finished]
        if k == n_steps or st.ids.size == 0:
            break
        eps = None if noise == "none" or a == 0.0 else a * state_noise(key, st.ids, k, noise)
        _advance(st, code, u1_of, u2_of, dt, integrator, eps,
                 drift_arr, [kk for step, kk in kick_steps if step == k])
    out.store(st)
    config = {
        "controller": controller.name, "controller_hash": controller.content_hash,
        "layout": controller.layout.name, "goal_radius": controller.goal_radius,
        "time_limit": limit, "dt": dt, "integrator": integrator, "noise": noise,
        "amplitude": a, "seed": seed if isinstance(seed, int) else None, "noise_key": key,
        "start": start_arr.tolist(), "goals": mission.goals.tolist(),
        "kicks": [kk.to_dict() for kk in kicks], "drift": drift_arr.tolist(),
    }
    traj, times, modes = recorder.result(controller.automaton.names)
    return SimulationResult(
        reached=np.isfinite(out.time_to_reach), time_to_reach=out.time_to_reach,
        path_length=out.path_length, switches=out.switches, waypoints_reached=out.waypoints,
        final_pose=out.final_pose, steps=k, config=config, trajectory=traj, trajectory_time=times,
        trajectory_modes=modes)


def _advance(st: _State, code: NDArray[np.intp], u1_of: NDArray[np.float64],
             u2_of: NDArray[np.float64], dt: float, integrator: str,
             eps: NDArray[np.float64] | None, drift: NDArray[np.float64],
             kicks: Sequence[Kick]) -> None:
    """One ZOH step of every live run (in place)."""
    new = _step(st.pose, u1_of[code], u2_of[code], dt, integrator)
    if eps is not None:
        new += eps
    if drift.any():
        new[:, :2] += drift * dt
    for kick in kicks:
        new += np.array([kick.dx, kick.dy, kick.dtheta])
    st.path_length += np.hypot(new[:, 0] - st.pose[:, 0], new[:, 1] - st.pose[:, 1])
    st.pose = new


class _Recorder:
    """Subsampled trajectory store for the first few runs (internal)."""

    def __init__(self, every: int | None, runs: int, n_steps: int) -> None:
        self.on = bool(every) and runs > 0
        self.every = max(int(every or 1), 1)
        size = n_steps // self.every + 2 if self.on else 0
        self.poses = np.full((runs if self.on else 0, size, 3), np.nan)
        self.codes = np.full((runs if self.on else 0, size), -1, dtype=np.intp)
        self.times: list[float] = []

    def record(self, k: int, t: float, ids: NDArray[np.intp], pose: NDArray[np.float64],
               code: NDArray[np.intp]) -> None:
        if not self.on or k % self.every:
            return
        j = len(self.times)
        self.times.append(t)
        mine = ids < self.poses.shape[0]
        self.poses[ids[mine], j] = pose[mine]
        self.codes[ids[mine], j] = code[mine]

    def result(self, names: Sequence[str]) -> tuple[Any, Any, Any]:
        if not self.on:
            return None, None, None
        j = len(self.times)
        table = np.asarray([*names, ""])
        return self.poses[:, :j].copy(), np.asarray(self.times), table[self.codes[:, :j]]

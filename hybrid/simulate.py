"""Monte Carlo of the sampled-data closed loop: a controller on a robot (paper §IV-C, eq. 20).

At every sample ``t_k = k·Δt`` (Δt = the controller's sample time, 1/15 s for the
paper) each run observes its pose and :func:`hybrid.loop.control_step` — the one
closed-loop step, shared with the bench executor — selects a mode.  The *robot*
(:class:`hybrid.robot.Robot`, not the controller) then moves: the motion at the
mode's drive frequency is held for Δt (zero-order hold), by the Euler step of
eq. (20)::

    x += u1 cos θ Δt + ε_x,   y += u1 sin θ Δt + ε_y,   θ += u2 Δt + ε_θ

or by the exact arc, plus the robot's process noise ε (``a·N(0, 1)`` or ``a·U[-1, 1]``
while driven; counter-based, :mod:`hybrid.noise`), drift and kicks.  With a latency of
L samples the robot executes the mode chosen L samples earlier.

Two engines give the same runs: the NumPy loop here, vectorised over runs (the state is
an (N, 3) array, the only Python loop is over time, finished runs are dropped), and the
numba kernel of :mod:`hybrid.kernel`, each run to its end, on every core (the default
when numba is installed).  :func:`simulate_batch` runs several campaigns (their own
start, seed, robot and time limit; one mission) as one batch.

A run *reaches* when the controller selects DONE for the final goal (distance ≤
goal radius at a sample) before its time limit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_choice, check_int, check_number, check_vector
from hybrid.controller import Controller
from hybrid.kernel_run import run_compiled, unsupported
from hybrid.loop import LoopState, Mission, RunGoals, control_step
from hybrid.noise import state_noise, stream_key
from hybrid.plant import step_poses
from hybrid.results import SimulationResult
from hybrid.robot import Robot, nominal_robot

__all__ = ["ENGINES", "MAX_COORDINATE", "MAX_RUNS", "MAX_SAMPLES", "Campaign",
           "default_time_limit", "noise_table", "simulate", "simulate_batch", "time_limit_for"]

#: The engines of :func:`simulate_batch`.
ENGINES = ("auto", "numpy", "compiled")

#: Largest |x|, |y| of a start, goal or waypoint, R_min units: far beyond any bench,
#: and small enough that distances, squares and s/s0 stay exact to ~1e-7 R_min.
MAX_COORDINATE = 1e9

#: Largest |θ| of a start or |φ| of a goal heading, rad: beyond it, float spacing
#: (1.2e-10 rad at 10⁶) starts to blur the angle, and at 1e308 cos and wrapping are noise.
MAX_HEADING = 1e6

#: Most samples a run may take (a time limit of 10⁷ Δt is 7.7 days at 15 Hz).
MAX_SAMPLES = 10**7

#: Most runs of one batch held in memory (about 1.3 GB of per-run state and outcomes);
#: larger campaigns go through :func:`hybrid.stream.simulate_streamed`.
MAX_RUNS = 1 << 24


def default_time_limit(controller: Controller, start_xy: ArrayLike, mission: Mission) -> float:
    """Default time limit, s: 4 × (mission length / slowest speed + one full slowest turn).

    The mission length is the polyline start → waypoints → goal (R_min units); the
    speeds are the controller's non-zero |u1| and |u2|.  For the paper's modes and
    d = 10 this is 4·(10/0.37 + 2π/0.37) ≈ 176 s, about six times the nominal RS+
    time from (0, 0, π/6).
    """
    return time_limit_for(controller, mission.length(start_xy))


def time_limit_for(controller: Controller, length: float) -> float:
    """:func:`default_time_limit` of a mission ``length`` R_min long, s."""
    speeds = [abs(m.u1) for m in controller.modes.values() if m.u1 != 0.0]
    rates = [abs(m.u2) for m in controller.modes.values() if m.u2 != 0.0]
    if not speeds:
        raise ValueError("the controller has no mode that moves (all u1 = 0)")
    turn = 2.0 * math.pi / min(rates) if rates else 0.0
    return 4.0 * (length / min(speeds) + turn)


def _per_run(name: str, value: ArrayLike, width: int, what: str,
             runs: int) -> tuple[float, ...] | NDArray[np.float64]:
    """``value`` as one shared tuple of ``width`` entries, or as a read-only array of one
    row per run (runs, width)."""
    try:
        shape = np.shape(value)
    except ValueError:  # ragged: check_vector names it
        shape = ()
    if len(shape) < 2 or shape[0] == 1:
        return tuple(check_vector(name, value, width, what).tolist())
    if shape != (runs, width):
        raise ValueError(f"{name} must be {what} or one {what} per run, shape ({runs}, {width}),"
                         f" got shape {shape}")
    try:
        rows = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers, got {value!r}") from None
    bad = np.flatnonzero(~np.isfinite(rows).all(axis=1))
    if bad.size:
        raise ValueError(f"{name} must be finite, got {rows[bad[0]].tolist()} in row {bad[0]}")
    rows.setflags(write=False)
    return rows


@dataclass(frozen=True)
class Campaign:
    """What a Monte Carlo asks: from where, to where, how many runs, which noise, how long.

    Parameters
    ----------
    start : array_like, (3,) or (runs, 3)
        Start pose ``[x, y, theta]``, world frame, R_min units (of the controller), rad;
        or one start per run.
    goal : array_like, (2,) or (runs, 2); (3,) or (runs, 3) with a heading
        Destination, world frame, R_min units; or one destination per run (then no
        waypoints).  A third entry is the goal heading φ, rad (world frame): the run
        must arrive within the controller's heading tolerance of it (the synthesis
        layout only).
    runs : int, optional
        Number of runs N ≥ 1.
    seed : int or numpy.random.Generator, optional
        Noise seed; the same seed gives the same noise to the same run index.  None:
        fresh entropy (the key used is in the result's config).
    waypoints : array_like, (K, 2), optional
        Intermediate goals visited first, in order (with one shared destination); a row
        (x, y, heading) must be passed within the heading tolerance too (the synthesis
        layout).
    time_limit : float, optional
        s; default :func:`default_time_limit` (of the longest run's mission).
    record_every : int, optional
        Record the poses and modes of the first ``record_runs`` runs every this many samples.
    record_runs : int, optional
        How many runs to record (0: none).
    first_run : int, optional
        Noise id of the first run (≥ 0): run j draws the noise of run ``first_run + j``
        of the seed, so a campaign streamed in chunks (same seed, each chunk's
        ``first_run`` the runs before it) gives every run the noise it has in the whole
        (in the result's config when not 0).
    """

    start: Sequence[float] | NDArray[np.float64]
    goal: Sequence[float] | NDArray[np.float64]
    runs: int = 1
    seed: int | np.random.Generator | None = None
    waypoints: Sequence[Sequence[float]] | None = None
    time_limit: float | None = None
    record_every: int | None = None
    record_runs: int = 0
    first_run: int = 0
    goal_heading: float | NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        check_int("runs", self.runs, 1)
        object.__setattr__(self, "start", _per_run("start", self.start, 3, "(x, y, theta)",
                                                   self.runs))
        with_heading = np.shape(self.goal)[-1:] == (3,)
        goal = _per_run("goal", self.goal, 3 if with_heading else 2,
                        "(x, y, heading)" if with_heading else "(x, y)", self.runs)
        if self.goal_heading is not None and not with_heading:
            object.__setattr__(self, "goal_heading", check_number(
                "goal_heading", self.goal_heading) if np.ndim(self.goal_heading) == 0
                else np.asarray(_per_run("goal_heading", np.reshape(self.goal_heading, (-1, 1)),
                                         1, "(heading)", self.runs))[:, 0])
        if with_heading and isinstance(goal, tuple):  # kept apart: goal (x, y), goal_heading
            object.__setattr__(self, "goal_heading", goal[2])
            goal = goal[:2]
        elif with_heading and isinstance(goal, np.ndarray):
            headings, goal = goal[:, 2].copy(), goal[:, :2].copy()
            headings.setflags(write=False)
            goal.setflags(write=False)
            object.__setattr__(self, "goal_heading", headings)
        if isinstance(goal, np.ndarray) and self.waypoints is not None and np.size(self.waypoints):
            raise ValueError("waypoints need one shared goal, got one goal per run")
        mission = Mission.of(goal if isinstance(goal, tuple) else (0.0, 0.0), self.waypoints)
        for name, values in (("start", np.asarray(self.start)[..., :2]), ("goal", np.asarray(goal)),
                             ("waypoints", mission.goals[:-1].reshape(-1))):
            if np.any(np.abs(values) > MAX_COORDINATE):
                worst = float(np.asarray(values).reshape(-1)[np.argmax(np.abs(values))])
                raise ValueError(f"{name} coordinates must be within ±{MAX_COORDINATE:.0e} "
                                 f"R_min, got {worst!r}")
        for name, angles in (("start heading", np.asarray(self.start)[..., 2]),
                             ("goal heading", np.asarray(self.goal_heading, dtype=float)),
                             ("waypoint headings", np.nan_to_num(mission.headings[:-1])
                              if mission.headings is not None else np.zeros(0))):
            if np.any(np.abs(angles) > MAX_HEADING):
                worst = float(np.asarray(angles).reshape(-1)[np.argmax(np.abs(angles))])
                raise ValueError(f"{name} must be within ±{MAX_HEADING:.0e} rad, got {worst!r}")
        object.__setattr__(self, "goal", goal)
        passes = ([math.nan] * (mission.size - 1) if mission.headings is None
                  else mission.headings[:-1].tolist())
        object.__setattr__(self, "waypoints", tuple(  # (x, y), or (x, y, heading) with one
            (x, y) if math.isnan(h) else (x, y, h)
            for (x, y), h in zip(mission.goals[:-1].tolist(), passes, strict=True)))
        if self.seed is not None and not isinstance(self.seed, np.random.Generator):
            check_int("seed", self.seed, 0)
        if self.time_limit is not None:
            check_number("time_limit", self.time_limit, (0.0, math.inf), low_open=True)
        if self.record_every is not None:
            check_int("record_every", self.record_every, 1)
        check_int("record_runs", self.record_runs, 0)
        check_int("first_run", self.first_run, 0)

    @property
    def per_run(self) -> bool:
        """Whether the runs have their own starts or goals."""
        return isinstance(self.start, np.ndarray) or isinstance(self.goal, np.ndarray)

    @property
    def starts(self) -> NDArray[np.float64]:
        """The start of every run, (runs, 3)."""
        return np.broadcast_to(np.asarray(self.start, dtype=np.float64), (self.runs, 3))

    @property
    def goals(self) -> NDArray[np.float64] | None:
        """The destination of every run (runs, 2), or None when they share one."""
        return self.goal if isinstance(self.goal, np.ndarray) else None

    @property
    def headings(self) -> NDArray[np.float64]:
        """The goal heading of every run, (runs,), rad (NaN: any heading)."""
        heading = math.nan if self.goal_heading is None else self.goal_heading
        return np.broadcast_to(np.asarray(heading, dtype=np.float64), (self.runs,))

    @property
    def mission(self) -> Mission:
        """The goals: waypoints, then the destination (a shared one)."""
        if isinstance(self.goal, np.ndarray) or isinstance(self.goal_heading, np.ndarray):
            raise ValueError("this campaign has one goal per run, not one mission")
        heading = () if self.goal_heading is None else (float(self.goal_heading),)
        return Mission.of((*self.goal, *heading), self.waypoints)

    def runs_from(self, first: int, size: int) -> Campaign:
        """Runs first … first+size-1 as a campaign of their own: their starts and goals, and
        the noise they have in this one (``first_run``).  Its default time limit is that
        of its own runs: set ``time_limit`` to this campaign's limit to keep it."""
        def rows(value: Any) -> Any:
            return value[first:first + size] if isinstance(value, np.ndarray) else value
        return replace(self, start=rows(self.start), goal=rows(self.goal), runs=size,
                       first_run=self.first_run + first, goal_heading=rows(self.goal_heading))

    def limit(self, controller: Controller) -> float:
        """The time limit, s (the default of :func:`default_time_limit` when unset, for the
        longest mission of the runs)."""
        if self.time_limit is not None:
            return float(self.time_limit)
        if isinstance(self.goal, np.ndarray):
            gap = self.goal - self.starts[:, :2]
            return time_limit_for(controller, float(np.max(np.hypot(gap[:, 0], gap[:, 1]))))
        if isinstance(self.start, np.ndarray):
            lengths = self.mission.lengths(self.start[:, :2])
            return time_limit_for(controller, float(np.max(lengths)))
        return default_time_limit(controller, self.start[:2], self.mission)


def simulate(controller: Controller, robot: Robot | None, campaign: Campaign, *,
             engine: str = "auto") -> SimulationResult:
    """Monte Carlo of ``controller`` closing the loop on ``robot``, all runs at once.

    Parameters
    ----------
    controller : Controller
        The feedback law, its sample time Δt and goal radius.
    robot : Robot or None
        The plant; None: :func:`hybrid.robot.nominal_robot` of the controller.
    campaign : Campaign
        Start, goal(s), runs, seed, time limit, recording.
    engine : {"auto", "numpy", "compiled"}, optional
        As for :func:`simulate_batch`.

    Returns
    -------
    SimulationResult
    """
    return simulate_batch(controller, [(robot, campaign)], engine=engine)[0]


def simulate_batch(controller: Controller, jobs: Sequence[tuple[Robot | None, Campaign]], *,
                   noise: NDArray[np.float64] | None = None, engine: str = "auto"
                   ) -> list[SimulationResult]:
    """Several campaigns of one controller in one time loop (one result each).

    The campaigns may differ in start, runs, seed, robot (motions, noise, latency,
    disturbance) and time limit, but must share their goals.  Each result equals
    that of :func:`simulate` on its own campaign, run by run.

    Parameters
    ----------
    controller : Controller
        The law.
    jobs : sequence of (Robot or None, Campaign)
        The campaigns and the robot of each (None: the controller's nominal robot).
    noise : numpy.ndarray, optional
        :func:`noise_table` of these jobs: the process noise read from a table instead
        of drawn in the loop (worth it when many controllers are scored on the same
        campaigns with the NumPy engine; the results are the same).
    engine : {"auto", "numpy", "compiled"}, optional
        ``"numpy"``: the vectorised loop of this module (the reference).  ``"compiled"``:
        the numba kernel (:mod:`hybrid.kernel`; same outcomes run by run, poses within
        1e-9); RuntimeError if numba is missing, if NumPy's float functions round in a way
        it cannot reproduce here, or for what it lacks: a schedule other than
        PowerSchedule/KnotSchedule, a Controller or Automaton subclass.  ``"auto"``:
        compiled when it can, else NumPy (also while the kernel is compiled in the
        background on its first use; see :mod:`hybrid.kernel_run`).
    """
    check_choice("engine", engine, ENGINES)
    batch = _prepare(controller, jobs)
    if noise is not None:
        shape = (int(batch.limit_steps.max()), int(batch.offset[-1]), 3)
        if noise.shape != shape:
            raise ValueError(f"noise must be the noise_table of these jobs, shape {shape}, got "
                             f"{noise.shape}")
        batch.table = noise
    reason = "" if engine == "numpy" else unsupported(batch, engine)
    if engine == "compiled" and reason:
        raise RuntimeError(f"the compiled engine cannot run this batch: {reason}")
    if engine == "numpy" or reason or not run_compiled(batch, engine):
        batch.loop()
    return [batch.result(g) for g in range(len(batch.campaigns))]


def noise_table(controller: Controller, jobs: Sequence[tuple[Robot | None, Campaign]]
                ) -> NDArray[np.float64]:
    """Every process-noise value :func:`simulate_batch` would draw for ``jobs``.

    Returns an array (steps, N, 3): row k holds the noise of every run at sample k in
    the controller's frame (amplitudes applied), runs in job order.
    """
    run = _prepare(controller, jobs)
    run._live()
    table = np.zeros((int(run.limit_steps.max()), int(run.offset[-1]), 3))
    for k in range(table.shape[0]):
        run._add_noise(table[k], k, None)
    return table


def _prepare(controller: Controller, jobs: Sequence[tuple[Robot | None, Campaign]]) -> _Batch:
    """The checked batch of ``jobs`` (None robots: the controller's nominal one)."""
    if not isinstance(controller, Controller):
        raise TypeError(f"controller must be a Controller, got {type(controller).__name__}")
    if not jobs:
        raise ValueError("jobs must not be empty")
    robots = [nominal_robot(controller) if r is None else r for r, _ in jobs]
    for r in robots:
        if not isinstance(r, Robot):
            raise TypeError(f"robot must be a Robot or None, got {type(r).__name__}")
    campaigns = [c for _, c in jobs]
    for c in campaigns:
        controller.check_goal_heading(c.goal_heading)
        controller.check_goal_heading([w[2] for w in c.waypoints or () if len(w) == 3])
    runs = sum(c.runs for c in campaigns)
    if runs > MAX_RUNS:
        raise ValueError(f"runs must be at most {MAX_RUNS} in one batch (use "
                         f"hybrid.stream.simulate_streamed), got {runs}")
    return _Batch(controller, robots, campaigns, _goals_of(campaigns))


def _goals_of(campaigns: list[Campaign]) -> Mission | RunGoals:
    """The batch's shared mission, or the goal of every run when some campaign has one
    per run (none may have waypoints then)."""
    if all(c.goals is None and not isinstance(c.goal_heading, np.ndarray) for c in campaigns):
        mission = campaigns[0].mission
        for c in campaigns[1:]:
            if not (np.array_equal(c.mission.goals, mission.goals)
                    and np.array_equal(c.mission.heading, mission.heading, equal_nan=True)):
                raise ValueError("campaigns of one batch must share their goals and waypoints "
                                 "(or have one goal per run)")
        return mission
    if any(c.waypoints for c in campaigns):
        raise ValueError("a batch with one goal per run cannot have waypoints")
    headings = np.concatenate([c.headings for c in campaigns])
    return RunGoals(np.concatenate([np.broadcast_to(np.asarray(c.goal, dtype=np.float64),
                                                    (c.runs, 2)) for c in campaigns]),
                    headings if np.isfinite(headings).any() else None)


class _Batch:
    """A batch: its campaigns (groups), their per-run outcomes (filled by either engine)
    and the NumPy time loop over the live runs (internal)."""

    def __init__(self, ctrl: Controller, robots: list[Robot], campaigns: list[Campaign],
                 mission: Mission | RunGoals) -> None:
        self.ctrl, self.robots, self.campaigns, self.mission = ctrl, robots, campaigns, mission
        self.starts = np.concatenate([c.starts for c in campaigns])
        dt = ctrl.sample_time
        sizes = [c.runs for c in campaigns]
        n = sum(sizes)
        self.offset = np.concatenate([[0], np.cumsum(sizes)]).astype(np.intp)
        self.limits = [c.limit(ctrl) for c in campaigns]
        self.limit_steps = np.array([math.ceil(t / dt - 1e-9) for t in self.limits])
        if self.limit_steps.max() > MAX_SAMPLES:
            raise ValueError(f"time_limit must be at most {MAX_SAMPLES:.0e} samples "
                             f"({MAX_SAMPLES * dt:.3g} s), got {max(self.limits):g} s")
        self.keys = [stream_key(c.seed) for c in campaigns]
        freqs = [m.frequency_hz for m in ctrl.modes.values()]
        tables = [r.velocities_for(freqs, ctrl.rmin_mm) for r in robots]
        self.u1 = np.stack([t[0] for t in tables])
        self.u2 = np.stack([t[1] for t in tables])
        self.scale = [r.rmin_mm / ctrl.rmin_mm for r in robots]
        self.lat = np.array([r.latency_frames for r in robots], dtype=np.intp)
        integrators = {r.integrator for r in robots}
        self.integrator = integrators.pop() if len(integrators) == 1 else None
        self.disturbed = [g for g, r in enumerate(robots) if not r.disturbance.none]
        self.kicks = [[(math.floor(k.time / dt + 1e-9), k) for k in r.disturbance.kicks]
                      for r in robots]
        # Noise kind code per group: 0 none, 1 gauss, 2 uniform.
        self.kind_of = [{"gauss": 1, "uniform": 2}.get(r.noise, 0) if r.noisy else 0
                        for r in robots]
        self.kinds = set(self.kind_of) - {0}
        self.rescaled = any(f != 1.0 for f in self.scale)
        self.table: NDArray[np.float64] | None = None
        # Full-size outcomes.
        self.time_to_reach = np.full(n, np.nan)
        self.out_path = np.zeros(n)
        self.out_switches = np.zeros(n, dtype=np.int64)
        self.out_goals = np.zeros(n, dtype=np.int64)
        self.final_pose = np.zeros((n, 3))
        self.steps = 0
        # Sized for the batch's longest run: each records a time at every recorded sample
        # of the batch, also after its own runs ended.
        self.recorders = [_Recorder(c.record_every, min(c.record_runs, c.runs),
                                    int(self.limit_steps.max())) for c in campaigns]
        self.recording = any(rec.on for rec in self.recorders)

    def _live(self) -> None:
        """The per-run arrays of the NumPy loop (compacted as runs finish)."""
        sizes = np.diff(self.offset)
        n = int(self.offset[-1])
        self.ids = np.arange(n)
        self.group = np.repeat(np.arange(len(self.campaigns)), sizes).astype(np.intp)
        self.pose = self.starts.copy()
        self.path = np.zeros(n)
        self.live_mission = self.mission  # the goals of the live runs
        self.state = LoopState.start(self.mission, self.pose)
        self.history = np.zeros((n, int(self.lat.max()) + 1), dtype=np.intp)
        self.kind = np.repeat(np.array(self.kind_of, dtype=np.intp), sizes)
        self.amp = np.repeat(np.array([r.amplitude for r in self.robots]), sizes)
        self.xy_scale = np.repeat(np.array(self.scale), sizes)
        self.key = np.repeat(np.array(self.keys, dtype=np.uint64), sizes)
        # Noise id of each run: its index in its campaign, plus the campaign's first_run.
        first = [c.first_run - int(o) for c, o in zip(self.campaigns, self.offset[:-1],
                                                      strict=True)]
        self.local = np.arange(n) + np.repeat(np.array(first, dtype=np.intp), sizes)

    def loop(self) -> None:
        """The NumPy engine: every run, vectorised, one sample at a time."""
        self._live()
        dt = self.ctrl.sample_time
        n_max = int(self.limit_steps.max())
        first_limit = int(self.limit_steps.min())
        k = 0
        for k in range(n_max + 1):
            decision = control_step(self.ctrl, self.live_mission, self.state, self.pose)
            code = decision.code
            self._record(k, k * dt, code)
            stop = decision.finished
            if k >= first_limit:
                stop = stop | (self.limit_steps[self.group] <= k)
            if stop.any():
                self.time_to_reach[self.ids[decision.finished]] = k * dt
                self._store(stop)
                self._keep(~stop)
                code = code[~stop]
            if self.ids.size == 0:
                break
            self._advance(k, self._executed(k, code), dt)
        self._store(np.ones(self.ids.size, dtype=bool))
        self.steps = k

    def _executed(self, k: int, code: NDArray[np.intp]) -> NDArray[np.intp]:
        """The codes the robots execute at sample k (the command of L samples ago)."""
        if self.history.shape[1] == 1:
            return code
        width = self.history.shape[1]
        self.history[:, k % width] = code
        lat = self.lat[self.group]
        old = self.history[np.arange(code.size), (k - lat) % width]
        return np.where(k >= lat, old, self.ctrl.automaton.done_code)

    def _advance(self, k: int, code: NDArray[np.intp], dt: float) -> None:
        """One zero-order-hold sample of every live run (in place)."""
        group = self.group
        single = len(self.robots) == 1
        u1 = self.u1[0][code] if single else self.u1[group, code]
        u2 = self.u2[0][code] if single else self.u2[group, code]
        if self.integrator is not None:
            new = step_poses(self.pose, u1, u2, dt, self.integrator)
        else:
            new = np.empty_like(self.pose)
            for g, robot in enumerate(self.robots):
                sel = group == g
                new[sel] = step_poses(self.pose[sel], u1[sel], u2[sel], dt, robot.integrator)
        done = self.ctrl.automaton.done_code
        # Runs not driven (SAFE, or a command still in the latency pipeline) get no noise.
        driven = None if code.size == 0 or int(code.max()) < done else code < done
        self._add_noise(new, k, driven)
        for g in self.disturbed:
            self._disturb(new, g, self.robots[g], k, dt)
        self.path += np.hypot(new[:, 0] - self.pose[:, 0], new[:, 1] - self.pose[:, 1])
        self.pose = new

    def _add_noise(self, new: NDArray[np.float64], k: int,
                   driven: NDArray[np.bool_] | None) -> None:
        """Process noise of the driven runs (None: all) in place, one draw per noise kind."""
        if self.table is not None:
            rows = self.table[k]
            if driven is None:
                new += rows[self.ids]
            else:
                new[driven] += rows[self.ids[driven]]
            return
        if len(self.robots) == 1:  # one campaign: scalar key, amplitude and scale
            robot = self.robots[0]
            if robot.noisy:
                sel: slice | NDArray[np.bool_] = slice(None) if driven is None else driven
                eps = robot.amplitude * state_noise(self.keys[0], self.local[sel], k, robot.noise)
                if self.rescaled:
                    eps[:, :2] *= self.scale[0]
                new[sel] += eps
            return
        for kind, code in (("gauss", 1), ("uniform", 2)):
            if code not in self.kinds:
                continue
            sel = self.kind == code if driven is None else driven & (self.kind == code)
            local = self.local[sel]
            if local.size == 0:
                continue
            eps = state_noise(self.key[sel], local, k, kind)
            eps *= self.amp[sel][:, None]
            if self.rescaled:
                eps[:, :2] *= self.xy_scale[sel][:, None]
            new[sel] += eps

    def _disturb(self, new: NDArray[np.float64], g: int, robot: Robot, k: int,
                 dt: float) -> None:
        """Drift and kicks of robot g's runs (in place)."""
        sel = self.group == g
        scale = self.scale[g]
        drift = np.array(robot.disturbance.drift) * scale
        if drift.any():
            new[sel, :2] += drift * dt
        for step, kick in self.kicks[g]:
            if step == k:
                new[sel] += np.array([kick.dx * scale, kick.dy * scale, kick.dtheta])

    def _record(self, k: int, t: float, code: NDArray[np.intp]) -> None:
        if not self.recording:
            return
        for g, rec in enumerate(self.recorders):
            if rec.on:
                sel = self.group == g
                rec.record(k, t, self.ids[sel] - self.offset[g], self.pose[sel], code[sel])

    def _store(self, mask: NDArray[np.bool_]) -> None:
        ids = self.ids[mask]
        self.out_path[ids] = self.path[mask]
        self.out_switches[ids] = self.state.switches[mask]
        self.out_goals[ids] = self.state.goals_reached[mask]
        self.final_pose[ids] = self.pose[mask]

    def _keep(self, mask: NDArray[np.bool_]) -> None:
        for name in ("ids", "group", "pose", "path", "history", "kind", "amp", "xy_scale", "key",
                     "local"):
            setattr(self, name, getattr(self, name)[mask])
        self.state.keep(mask)
        if isinstance(self.live_mission, RunGoals):
            self.live_mission = self.live_mission.keep(mask)

    def result(self, g: int) -> SimulationResult:
        """The result of campaign g."""
        ctrl, robot, camp = self.ctrl, self.robots[g], self.campaigns[g]
        sl = slice(int(self.offset[g]), int(self.offset[g + 1]))
        ttr = self.time_to_reach[sl]  # views: the batch is dropped after its results
        dist = robot.disturbance
        config = {
            "controller": ctrl.name, "controller_hash": ctrl.content_hash,
            "layout": ctrl.layout.name, "goal_radius": ctrl.goal_radius,
            "time_limit": self.limits[g], "dt": ctrl.sample_time,
            "robot": robot.record(),
            "integrator": robot.integrator, "noise": robot.noise, "amplitude": robot.amplitude,
            "latency": robot.latency_frames,
            "seed": camp.seed if isinstance(camp.seed, int) else None, "noise_key": self.keys[g],
            "start": "per run" if isinstance(camp.start, np.ndarray) else list(camp.start),
            "goals": "per run" if camp.goals is not None else self.mission.goals.tolist(),
            "goal_heading": ("per run" if isinstance(camp.goal_heading, np.ndarray)
                             else camp.goal_heading),
            "heading_tolerance": ctrl.heading_tolerance,
            "kicks": [k.to_dict() for k in dist.kicks], "drift": list(dist.drift),
        }
        if camp.first_run:  # only then: the configs of whole campaigns stay as they were
            config["first_run"] = camp.first_run
        traj, times, modes = self.recorders[g].result(ctrl.automaton.names)
        return SimulationResult(
            reached=np.isfinite(ttr), time_to_reach=ttr, path_length=self.out_path[sl],
            switches=self.out_switches[sl], waypoints_reached=self.out_goals[sl],
            final_pose=self.final_pose[sl], steps=self.steps, config=config,
            trajectory=traj, trajectory_time=times, trajectory_modes=modes)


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

"""The closed loop from goal-relative starts under chosen bounded disturbances.

The certificate's own check, independent of its abstraction: the controller's automaton
decides on the true pose at every sample (hysteresis included), the plant's kinematic
step moves it, and a disturbance within the bound is added after every driven sample,
exactly where the robot's process noise enters (:func:`hybrid.plant.step_poses`, then
noise).  The disturbances:

``none``
    Noise-free (the witness of a failing cell).
``random``
    Uniform on [−a, a]³, as the robot's uniform noise.
``guard``
    θ pushed by a toward the nearest guard boundary in v (at the current threshold),
    x and y uniform: the disturbance that makes a guard-set law chatter.
``away``
    x and y pushed by a away from the goal, θ toward the nearest guard boundary.
``against``
    x and y away from the goal, θ against the mode's own turn (R: counter-clockwise)
    and toward the nearest guard boundary when the mode does not turn.
``lateral``
    x and y across the line to the goal and θ, all three turning v toward the nearest
    guard boundary (the most v a sample's disturbance can move).
``drift``
    the same push across the line and on θ, but always in one sense (counter-clockwise
    in even runs, clockwise in odd ones): a constant bias, the disturbance a law with
    one turning mode cannot always correct.
``trap``
    while the mode turns, the turning circle's centre pushed toward the goal (position and
    heading), so that the goal may end up inside the circle a clockwise turn never leaves;
    otherwise v pushed clockwise, as ``drift`` in its odd runs.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Final

import numpy as np
from numpy.typing import NDArray

from hybrid.controller import Controller
from hybrid.geometry import wrap_pi
from hybrid.guards import Layout
from hybrid.plant import step_poses
from hybrid.results import wilson_interval

if TYPE_CHECKING:
    from analysis.certify import Certificate

__all__ = ["DISTURBANCES", "certified_starts", "check_certified", "reaches", "run_relative"]

#: The disturbances :func:`run_relative` knows.
DISTURBANCES: Final = ("none", "random", "guard", "away", "against", "lateral", "drift", "trap")


def _toward_guard(layout: Layout, r: NDArray[np.float64], v: NDArray[np.float64],
                  vt: NDArray[np.float64]) -> NDArray[np.float64]:
    """±1: the direction in v of the nearest guard boundary (at r, in the layout's unit)."""
    t = layout._table
    inside = (r[None, :] >= t["r_lo"]) & ((r[None, :] < t["r_hi"]) | t["r_open"])
    bounds = np.concatenate([t["lo"] + t["lo_vt"] * vt[None, :],
                             t["hi"] + t["hi_vt"] * vt[None, :]])
    gap = wrap_pi(bounds - v[None, :])
    gap = np.where(np.concatenate([inside, inside]) & (gap != 0.0), gap, np.inf)
    nearest = np.take_along_axis(gap, np.argmin(np.abs(gap), axis=0)[None, :], axis=0)[0]
    return np.where(np.isfinite(nearest), np.sign(nearest), 1.0)


def _disturbance(kind: str, bound: float, ctrl: Controller, pose: NDArray[np.float64],
                 goal: NDArray[np.float64], s0: NDArray[np.float64],
                 u1: NDArray[np.float64], u2: NDArray[np.float64], sense: NDArray[np.float64],
                 rng: np.random.Generator) -> NDArray[np.float64]:
    n = pose.shape[0]
    noise = rng.uniform(-bound, bound, size=(n, 3))
    if kind == "random":
        return noise
    dx, dy = goal[:, 0] - pose[:, 0], goal[:, 1] - pose[:, 1]
    if kind == "drift":
        return _turn_v(bound, sense, dx, dy)
    if kind == "trap":
        return _trap(bound, pose, dx, dy, u1, u2)
    assert isinstance(ctrl.layout, Layout)
    v, ratio = wrap_pi(pose[:, 2] - np.arctan2(dy, dx)), np.hypot(dx, dy) / s0
    where = ratio * s0 if ctrl.layout.distance else ratio  # what its cells' r-limits are in
    toward = _toward_guard(ctrl.layout, where, v, ctrl.schedule(ratio))
    noise[:, 2] = bound * toward  # Δv = Δθ: toward the guard
    if kind == "guard":
        return noise
    if kind == "lateral":
        return _turn_v(bound, toward, dx, dy)
    noise[:, :2] = -bound * np.where(goal - pose[:, :2] >= 0.0, 1.0, -1.0)
    if kind == "against":
        noise[:, 2] = np.where(u2 != 0.0, -bound * np.sign(u2), noise[:, 2])
    return noise


def _turn_v(bound: float, sense: NDArray[np.float64], dx: NDArray[np.float64],
            dy: NDArray[np.float64]) -> NDArray[np.float64]:
    """The corner of the noise box that turns v = θ − bearing most in ``sense`` (±1), with
    (dx, dy) = goal − position: Δv = Δθ + (dx·n_y − dy·n_x)/|q|²."""
    return np.stack([-bound * sense * np.where(dy >= 0.0, 1.0, -1.0),
                     bound * sense * np.where(dx >= 0.0, 1.0, -1.0), bound * sense], axis=1)


def _trap(bound: float, pose: NDArray[np.float64], dx: NDArray[np.float64],
          dy: NDArray[np.float64], u1: NDArray[np.float64],
          u2: NDArray[np.float64]) -> NDArray[np.float64]:
    """The corner of the noise box that moves a turning mode's circle centre toward the goal
    (c = p + ρ·(−sin θ, cos θ) for ρ = u1/u2, so ∂c/∂θ = −ρ·(cos θ, sin θ)); v pushed
    clockwise where the mode does not turn."""
    theta = pose[:, 2]
    turning = u2 != 0.0
    rho = np.where(turning, u1 / np.where(turning, u2, 1.0), 0.0)
    cx, cy = -rho * np.sin(theta), rho * np.cos(theta)      # centre − position
    gx, gy = dx - cx, dy - cy                                # goal − centre
    toward = bound * np.stack([np.sign(gx), np.sign(gy),
                               np.sign(-rho * (np.cos(theta) * gx + np.sin(theta) * gy))], 1)
    return np.where(turning[:, None], toward, _turn_v(bound, -np.ones_like(dx), dx, dy))


def run_relative(ctrl: Controller, r: NDArray[np.float64], v: NDArray[np.float64], s0: float,
                 horizon: float, *, bound: float = 0.0, disturbance: str = "none",
                 integrator: str = "euler", seed: int = 0
                 ) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """Closed loop from the starts (r, v) with the goal's reference distance s0.

    Parameters
    ----------
    ctrl : Controller
        The law (a threshold layout for the disturbances that aim at a guard).
    r, v : numpy.ndarray, (N,)
        Start distance to the goal (R_min) and deviation (rad).
    s0 : float
        The schedule's reference distance, R_min.
    horizon : float
        Time allowed, s.
    bound : float, optional
        Disturbance bound a on each of x, y (R_min) and θ (rad) per sample.
    disturbance : str, optional
        One of :data:`DISTURBANCES`.
    integrator : {"euler", "exact"}, optional
        The kinematic step.
    seed : int, optional
        Seed of the random parts of the disturbance.

    Returns
    -------
    (reached, samples)
        Whether each run reached the goal within the horizon, and after how many samples.
    """
    if disturbance not in DISTURBANCES:
        raise ValueError(f"disturbance must be one of {list(DISTURBANCES)}, got {disturbance!r}")
    automaton = ctrl.automaton
    u1_of, u2_of = ctrl.velocities()
    n = r.size
    pose = np.stack([np.zeros(n), np.zeros(n), np.asarray(v, dtype=float)], axis=1)
    goal = np.stack([np.asarray(r, dtype=float), np.zeros(n)], axis=1)
    previous = np.full(n, -1, dtype=np.intp)
    reached = np.zeros(n, dtype=bool)
    samples = np.zeros(n, dtype=np.int64)
    live = np.arange(n)
    rng = np.random.default_rng(seed)
    s0s = np.full(n, float(s0))
    sense = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    for k in range(math.floor(horizon / ctrl.sample_time) + 1):
        obs = ctrl.observe(pose, goal, s0s)
        code = automaton.decide(obs, previous)[0]
        done = code == automaton.done_code
        reached[live[done]] = True
        samples[live[done]] = k
        keep = ~done
        if not keep.any():
            break
        live, pose, goal, s0s, sense = live[keep], pose[keep], goal[keep], s0s[keep], sense[keep]
        code = code[keep]
        u1, u2 = u1_of[code], u2_of[code]
        pose = step_poses(pose, u1, u2, ctrl.sample_time, integrator)
        if bound > 0.0 and disturbance != "none":
            pose += _disturbance(disturbance, bound, ctrl, pose, goal, s0s, u1, u2, sense,
                                 rng)
        previous = code
    return reached, samples


def reaches(ctrl: Controller, r: NDArray[np.float64], v: NDArray[np.float64], s0: float,
            horizon: float, *, integrator: str = "euler") -> NDArray[np.bool_]:
    """Whether the noise-free closed loop from each start (r, v) reaches within the horizon."""
    return run_relative(ctrl, r, v, s0, horizon, integrator=integrator)[0]


def certified_starts(cert: Certificate, count: int, seed: int) -> tuple[NDArray[np.float64],
                                                                        NDArray[np.float64]]:
    """``count`` starts (r R_min, v rad) drawn uniformly from the certified cells of the
    start set (a cell by its share of the start set, then a point inside it)."""
    weights = cert.start_weights() * (cert.status == 0)
    rng = np.random.default_rng(seed)
    if weights.sum() <= 0.0:
        return np.zeros(0), np.zeros(0)
    flat = rng.choice(weights.size, size=count, p=(weights / weights.sum()).ravel())
    rows, cols = np.unravel_index(flat, weights.shape)
    r_edges, v_edges = cert.r_edges, cert.v_edges
    r_hi = np.minimum(r_edges[rows + 1], cert.grid.start_radius)
    r = np.sqrt(rng.uniform(r_edges[rows] ** 2, r_hi**2))       # uniform over the annulus
    v = v_edges[cols + 1] - (v_edges[cols + 1] - v_edges[cols]) * rng.uniform(0, 1, count)
    return r, v


def check_certified(cert: Certificate, count: int, disturbance: str, seed: int = 0
                    ) -> dict[str, Any]:
    """The closed loop from ``count`` certified starts under ``disturbance`` at the
    certificate's bound: ``{"disturbance", "runs", "reached", "reach_rate", "ci",
    "failures"}`` (failures: the starts that did not reach within the horizon)."""
    r, v = certified_starts(cert, count, seed)
    reached, _ = run_relative(cert.controller, r, v, cert.s0, cert.horizon, bound=cert.bound,
                              disturbance=disturbance, integrator=cert.integrator,
                              seed=seed + 1)
    hits = int(reached.sum())
    return {"disturbance": disturbance, "runs": int(r.size), "reached": hits,
            "reach_rate": hits / r.size if r.size else None,
            "ci": list(wilson_interval(hits, r.size)) if r.size else None,
            "failures": [{"r": float(a), "v": float(b)} for a, b in
                         zip(r[~reached], v[~reached], strict=True)][:20]}

"""The robot and its closed loop as python-control input/output systems.

An independent reference for :mod:`hybrid.simulate`: the plant of eq. (16–18) is a
``control.nlsys``, the feedback law is the same :class:`hybrid.controller.Controller`
wrapped as a static ``nlsys``, and ``control.input_output_response`` runs them.

* :func:`plant` — continuous-time plant ẋ = B(θ)u (states x, y, θ; inputs u1, u2).
* :func:`euler_plant` — the paper's discrete-time update eq. (20) with the noise
  ε as three extra inputs (ex, ey, eth).
* :func:`closed_loop` — ``euler_plant`` interconnected with the controller: inputs
  the noise, outputs the pose.  Run one realisation with :func:`run_closed_loop`.
* :func:`run_sampled` — the continuous plant under zero-order hold: at every sample
  the controller picks a mode and ``input_output_response`` integrates the plant
  over one period (solve_ivp, tight tolerances).
"""

from __future__ import annotations

import math
from typing import Any

import control
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.controller import Controller

__all__ = ["closed_loop", "euler_plant", "plant", "run_closed_loop", "run_sampled"]


def _rates(x: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([u[0] * math.cos(x[2]), u[0] * math.sin(x[2]), u[1]])


def plant() -> Any:
    """Continuous-time plant ẋ = u1 cos θ, ẏ = u1 sin θ, θ̇ = u2 (world frame, R_min units)."""
    return control.nlsys(lambda t, x, u, params: _rates(x, u), None, inputs=["u1", "u2"],
                         states=["x", "y", "theta"], outputs=["x", "y", "theta"], name="robot")


def euler_plant(dt: float) -> Any:
    """Discrete-time plant of eq. (20): x⁺ = x + B(θ)u·dt + ε, period ``dt`` s."""
    def update(t: float, x: NDArray[np.float64], u: NDArray[np.float64],
               params: Any) -> NDArray[np.float64]:
        return x + _rates(x, u[:2]) * dt + u[2:5]

    return control.nlsys(update, None, inputs=["u1", "u2", "ex", "ey", "eth"],
                         states=["x", "y", "theta"], outputs=["x", "y", "theta"], dt=dt,
                         name="robot")


def _law(controller: Controller, goal: NDArray[np.float64], s0: float) -> Any:
    u1_of, u2_of = controller.velocities()

    def output(t: float, x: Any, y: NDArray[np.float64], params: Any) -> NDArray[np.float64]:
        code = controller.select_codes(controller.observe(y, goal, s0))
        return np.array([u1_of[int(code)], u2_of[int(code)]])

    return control.nlsys(None, output, inputs=["x", "y", "theta"], outputs=["u1", "u2"],
                         dt=controller.sample_time, name="law")


def closed_loop(controller: Controller, goal: ArrayLike, s0: float) -> Any:
    """The discrete closed loop: Euler plant + static law; inputs ex, ey, eth; outputs pose.

    The law here is memoryless (no hysteresis, no DONE latch): at DONE it outputs
    zero velocity, so compare trajectories only up to the reach time.
    """
    g = np.asarray(goal, dtype=float)
    return control.interconnect([euler_plant(controller.sample_time), _law(controller, g, s0)],
                                inplist=["robot.ex", "robot.ey", "robot.eth"],
                                inputs=["ex", "ey", "eth"], outlist=["robot.x", "robot.y",
                                                                     "robot.theta"],
                                outputs=["x", "y", "theta"], name="closed_loop")


def run_closed_loop(system: Any, start: ArrayLike, noise: NDArray[np.float64],
                    dt: float) -> NDArray[np.float64]:
    """Poses (T+1, 3) of :func:`closed_loop` driven by ``noise`` (T, 3) from ``start``."""
    steps = noise.shape[0]
    timepts = np.arange(steps + 1) * dt
    inputs = np.vstack([noise, np.zeros((1, 3))]).T
    response = control.input_output_response(system, timepts, inputs, np.asarray(start, float))
    return np.asarray(response.states).T


def run_sampled(controller: Controller, start: ArrayLike, goal: ArrayLike, steps: int, *,
                rtol: float = 1e-10, atol: float = 1e-12) -> tuple[NDArray[np.float64],
                                                                    NDArray[np.str_]]:
    """Continuous plant under ZOH for ``steps`` samples; returns poses (steps+1, 3), modes.

    Stops early (poses then end) when the controller selects DONE.
    """
    sys = plant()
    u1_of, u2_of = controller.velocities()
    g = np.asarray(goal, dtype=float)
    x = np.asarray(start, dtype=float)
    s0 = float(np.hypot(*(g - x[:2])))
    dt = controller.sample_time
    poses, modes = [x], []
    previous = None
    for _ in range(steps):
        code = controller.select_codes(controller.observe(x, g, s0), previous)
        modes.append(controller.automaton.names[int(code)])
        if int(code) >= controller.automaton.done_code:
            break
        u = np.array([[u1_of[int(code)]] * 2, [u2_of[int(code)]] * 2])
        response = control.input_output_response(
            sys, [0.0, dt], u, x, solve_ivp_kwargs={"rtol": rtol, "atol": atol})
        x = np.asarray(response.states)[:, -1]
        poses.append(x)
        previous = code
    return np.asarray(poses), np.asarray(modes)

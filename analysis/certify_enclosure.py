"""A sound enclosure of one held sample of a mode, in the goal-relative state (r, v).

Relative to a fixed goal the closed loop depends only on the distance r (R_min units)
and the deviation v = wrap(θ − bearing) (rad, v > 0: goal to the right): put the robot
at the origin with heading v and the goal at (r, 0).  One sample of a mode (u1, u2)
held for dt moves the robot to d(v) = c·(cos(v + δ), sin(v + δ)) (Euler: c = u1·dt,
δ = 0; exact arc: the chord, δ = u2·dt/2) and turns it by ω = u2·dt; the robot's
process noise then adds n = (n_x, n_y, n_θ), |n_i| ≤ a (uniform noise of amplitude a
is bounded so).  With q = (r, 0) − d(v) − (n_x, n_y):

    r' = |q|,      v' = v + ω + n_θ − atan2(q_y, q_x).

**Growth bounds.**  |∂q/∂r| = 1, |∂q/∂v| = |c| ≤ |u1|·dt =: c, |Δq| ≤ a√2 from the
noise (the disc of radius a√2 contains the noise box in every world orientation, so the
bound does not depend on the goal's bearing).  Hence r' moves by at most
E = h_r/2 + c·h_v/2 + a√2 from its value at the nearest sample.  The bearing β of q has
|∂β/∂r| = |q_y|/|q|² ≤ c/q², since q_y = −d_y(v) is at most c, and |∂β/∂v| ≤ c/q, with
q a lower bound of |q| over the box (the parameters move along a segment of the convex
box); the noise moves it by at most a√2/q.  The map is evaluated exactly (in floating
point) at the centres of an m × m subgrid of each box (half-widths h_r/2, h_v/2), so

    r' ∈ [min r'_k − E, max r'_k + E],
    v' ∈ [min v'_k − F, max v'_k + F],   F = h_v/2 + a + (h_r/2)·c/q² + (h_v/2)·c/q + a√2/q,

while q > c (beyond the goal's neighbourhood; otherwise v' is anything).  That is a
rigorous enclosure of every successor, up to floating-point rounding (covered by a 1e-9
slack) and for the stated kinematic model (the modes' velocities exactly, the chosen
integrator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from hybrid.plant import step_poses

__all__ = ["SLACK", "Enclosure", "enclose"]

#: Slack for floating-point rounding of the sampled map, R_min and rad.
SLACK: Final = 1e-9


@dataclass(frozen=True)
class Enclosure:
    """Bounds on one held sample from each box (arrays of shape (N,)).

    Attributes
    ----------
    r_lo, r_hi : numpy.ndarray
        Successor distance bounds, R_min.
    v_lo, v_hi : numpy.ndarray
        Successor deviation bounds, rad, unwrapped (``v_hi − v_lo`` may reach 2π: any v).
    """

    r_lo: NDArray[np.float64]
    r_hi: NDArray[np.float64]
    v_lo: NDArray[np.float64]
    v_hi: NDArray[np.float64]


def _centres(lo: NDArray[np.float64], hi: NDArray[np.float64],
             m: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Subcell centres (N, m) of [lo, hi] and the subcell width (N,)."""
    h = (hi - lo) / m
    return lo[:, None] + (np.arange(m) + 0.5)[None, :] * h[:, None], h


def enclose(r_lo: NDArray[np.float64], r_hi: NDArray[np.float64], v_lo: NDArray[np.float64],
            v_hi: NDArray[np.float64], u1: float, u2: float, dt: float, bound: float, *,
            integrator: str = "euler", samples: int = 6) -> Enclosure:
    """Enclose one sample of the mode (u1, u2) from the boxes [r_lo, r_hi] × [v_lo, v_hi].

    Parameters
    ----------
    r_lo, r_hi : numpy.ndarray, (N,)
        Distance to the goal, R_min units, 0 ≤ r_lo < r_hi.
    v_lo, v_hi : numpy.ndarray, (N,)
        Deviation angle, rad, v_lo < v_hi < v_lo + 2π (unwrapped).
    u1, u2 : float
        The mode's velocity (R_min/s) and yaw rate (rad/s, world frame).
    dt : float
        Sample time, s.
    bound : float
        Noise bound a ≥ 0 on each of x, y (R_min) and θ (rad), per sample.
    integrator : {"euler", "exact"}, optional
        The plant's kinematic step (as :attr:`hybrid.robot.Robot.integrator`).
    samples : int, optional
        Subgrid size m per axis (m² exact evaluations per box).
    """
    m = samples
    rk, hr = _centres(r_lo, r_hi, m)
    vk, hv = _centres(v_lo, v_hi, m)
    n = r_lo.size
    r = np.broadcast_to(rk[:, :, None], (n, m, m)).reshape(-1)
    v = np.broadcast_to(vk[:, None, :], (n, m, m)).reshape(-1)
    pose = np.stack([np.zeros_like(v), np.zeros_like(v), v], axis=1)
    moved = step_poses(pose, np.full(v.size, u1), np.full(v.size, u2), dt, integrator)
    qx, qy = r - moved[:, 0], -moved[:, 1]
    s_next = np.hypot(qx, qy).reshape(n, m * m)
    bearing = np.arctan2(qy, qx).reshape(n, m * m)
    centre = bearing[:, (m * m) // 2][:, None]
    bearing = centre + (np.mod(bearing - centre + math.pi, 2.0 * math.pi) - math.pi)
    turn = (moved[:, 2] - v).reshape(n, m * m)  # ω, exactly u2·dt up to rounding
    dv = turn - bearing
    c = abs(u1) * dt
    noise = bound * math.sqrt(2.0)
    e_clean = hr / 2.0 + c * hv / 2.0          # |Δq| from the box, noise-free
    q_clean = s_next.min(axis=1) - e_clean     # least |q| over the box, noise-free
    q_min = q_clean - noise                    # ... and with the noise
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = q_min > c
        safe_clean, safe = np.where(ok, q_clean, 1.0), np.where(ok, q_min, 1.0)
        # |∂β/∂r| = |q_y|/|q|² ≤ c/|q|² (|q_y| = |d_y(v)| ≤ c), |∂β/∂v| ≤ c/|q|
        e_bearing = np.where(ok, hr / 2.0 * c / safe_clean**2 + c * hv / 2.0 / safe_clean
                             + noise / safe, np.inf)
    e_q = e_clean + noise + SLACK
    e_v = bound + e_bearing + SLACK
    v_next = np.broadcast_to(vk[:, None, :], (n, m, m)).reshape(n, m * m) + dv
    spread = bearing.max(axis=1) - bearing.min(axis=1) + 2.0 * e_bearing
    v_lo_next = v_next.min(axis=1) - hv / 2.0 - e_v
    v_hi_next = v_next.max(axis=1) + hv / 2.0 + e_v
    everywhere = ~(spread < math.pi) | ~(v_hi_next - v_lo_next < 2.0 * math.pi)
    v_lo_next = np.where(everywhere, -math.pi, v_lo_next)
    v_hi_next = np.where(everywhere, math.pi, v_hi_next)
    return Enclosure(s_next.min(axis=1) - e_q, s_next.max(axis=1) + e_q, v_lo_next, v_hi_next)

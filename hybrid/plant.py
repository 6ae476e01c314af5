"""The plant in motion: one zero-order-hold sample of a robot, for N runs or for one.

:func:`step_poses` is the kinematic step (Euler eq. 20 or the exact arc), used by the
simulator for N runs at once.  :class:`Plant` is one robot moving sample by sample
under whatever drive is set on the instrument — the digital twin's robot.  Both add
the robot's process noise from the same counter-based stream
(:func:`hybrid.noise.state_noise`, run index 0 for the plant), its drift and its
kicks, in the same order, so a plant and a one-run simulation of the same robot and
seed move identically.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_number, check_vector
from hybrid.modes import propagate
from hybrid.noise import state_noise, stream_key
from hybrid.robot import Robot

__all__ = ["Plant", "step_poses"]


def step_poses(pose: NDArray[np.float64], u1: NDArray[np.float64], u2: NDArray[np.float64],
               dt: float, integrator: str) -> NDArray[np.float64]:
    """One zero-order-hold sample of the kinematics, without noise (a new array).

    Parameters
    ----------
    pose : numpy.ndarray, (N, 3)
        ``[x, y, theta]``, world frame, R_min units, rad.
    u1, u2 : numpy.ndarray, (N,)
        Velocity (R_min/s) and yaw rate (rad/s) held over the sample.
    dt : float
        Sample time, s.
    integrator : {"euler", "exact"}
        Eq. (20) Euler step or the exact arc.
    """
    if integrator == "exact":
        return propagate(pose, u1, u2, dt)
    out = np.empty_like(pose)
    out[:, 0] = pose[:, 0] + u1 * np.cos(pose[:, 2]) * dt
    out[:, 1] = pose[:, 1] + u1 * np.sin(pose[:, 2]) * dt
    out[:, 2] = pose[:, 2] + u2 * dt
    return out


class Plant:
    """One robot moving sample by sample under the drive set on its instrument.

    Parameters
    ----------
    robot : Robot
        What the robot does (motions by frequency, noise, disturbance, latency).
    start : array_like, (3,)
        Start pose ``[x, y, theta]``, world frame, in the robot's R_min units, rad.
    sample_time : float
        Duration of one :meth:`step`, s.
    seed : int, optional
        Noise seed (as for :class:`hybrid.simulate.Campaign`; the plant is run 0).
    """

    def __init__(self, robot: Robot, start: ArrayLike, sample_time: float,
                 seed: int | None = None) -> None:
        self.robot = robot
        self.pose = check_vector("start", start, 3, "(x, y, theta)")
        self.dt = check_number("sample_time", sample_time, (0.0, math.inf), low_open=True)
        self.key = stream_key(seed)
        self.steps = 0
        # Drive states (output on, frequency) not yet in effect: the latency pipeline.
        self._pending: deque[tuple[bool, float | None]] = deque(
            [(False, None)] * robot.latency_frames)
        self._kicks = [(math.floor(k.time / self.dt + 1e-9), k) for k in robot.disturbance.kicks]

    @property
    def pose_mm(self) -> NDArray[np.float64]:
        """The pose with x, y in mm (θ in rad)."""
        r = self.robot.rmin_mm
        return np.array([self.pose[0] * r, self.pose[1] * r, self.pose[2]])

    def step(self, output_on: bool, frequency_hz: float | None) -> None:
        """Move over one sample under the drive set now (in effect ``latency`` samples on).

        Parameters
        ----------
        output_on : bool
            Whether the generator output is on.
        frequency_hz : float or None
            The frequency set on the generator, Hz.
        """
        self._pending.append((bool(output_on), frequency_hz))
        on, hz = self._pending.popleft()
        robot, k = self.robot, self.steps
        motion = robot.motion_at(hz) if on and hz is not None else None
        u1, u2 = (motion.u1, motion.u2) if motion is not None else (0.0, 0.0)
        new = step_poses(self.pose[None, :], np.array([u1]), np.array([u2]), self.dt,
                         robot.integrator)[0]
        if motion is not None and robot.noisy:
            new += robot.amplitude * state_noise(self.key, [0], k, robot.noise)[0]
        if not robot.disturbance.none:  # as the simulator: nothing added when undisturbed
            new[:2] += np.array(robot.disturbance.drift) * self.dt
        for step, kick in self._kicks:
            if step == k:
                new += np.array([kick.dx, kick.dy, kick.dtheta])
        self.pose = new
        self.steps += 1

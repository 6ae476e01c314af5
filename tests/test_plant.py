"""Tests of hybrid.plant: one robot moving under the drive set on its instrument."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid.controller import paper_controller
from hybrid.plant import Plant
from hybrid.robot import Disturbance, Kick, ResponseRow, Robot, nominal_robot
from hybrid.simulate import Campaign, simulate

CTRL = paper_controller()
DT = 0.5


def _plant(**changes):
    return Plant(nominal_robot(CTRL, integrator="exact", **changes), (0.0, 0.0, 0.0), DT)


def test_moves_only_with_the_output_on_at_a_robot_frequency():
    plant = _plant(disturbance=Disturbance((Kick(1.0, dx=1.0, dtheta=0.5),)))
    plant.step(False, 30.0)
    assert plant.pose.tolist() == [0.0, 0.0, 0.0]
    plant.step(True, 42.0)            # no motion at 42 Hz
    assert plant.pose.tolist() == [0.0, 0.0, 0.0]
    plant.step(True, 30.0)            # S+ for 0.5 s, then the kick of t = 1 s (sample 2)
    assert plant.pose == pytest.approx([0.185 + 1.0, 0.0, 0.5])
    plant.step(True, 50.0)            # right turn: heading decreases
    assert plant.pose[2] == pytest.approx(0.5 - 0.185)
    assert plant.pose_mm[:2] == pytest.approx(plant.pose[:2] * CTRL.rmin_mm)


def test_a_robot_with_a_response_table_moves_at_any_frequency_within_it():
    rows = (ResponseRow(20.0, 10.0, 0.0), ResponseRow(40.0, 30.0, 0.0))
    plant = Plant(Robot({}, 25.0, response=rows, noise="gauss", amplitude=0.1),
                  (0.0, 0.0, 0.0), DT, seed=3)
    plant.step(False, 25.0)  # output off: neither motion nor noise
    plant.step(True, 45.0)   # beyond the table: stands still, no noise either
    assert plant.pose.tolist() == [0.0, 0.0, 0.0]
    quiet = Plant(Robot({}, 25.0, response=rows), (0.0, 0.0, 0.0), DT)
    quiet.step(True, 25.0)   # 15 mm/s for 0.5 s
    assert quiet.pose_mm == pytest.approx([7.5, 0.0, 0.0])


def test_latency_holds_the_drive_back_by_whole_samples():
    plant = _plant(latency_frames=2)
    for _ in range(2):
        plant.step(True, 30.0)
        assert plant.pose.tolist() == [0.0, 0.0, 0.0]
    plant.step(False, None)           # the first S+ sample arrives now
    assert plant.pose[0] == pytest.approx(0.185)


def test_a_plant_follows_the_simulators_run_zero_under_the_same_drive():
    # Drive the plant with the modes the simulator chose: the same poses, bit for bit.
    robot = nominal_robot(CTRL, noise="uniform", amplitude=0.02,
                          disturbance=Disturbance((Kick(2.0, dy=0.3),), (0.01, 0.0)))
    sim = simulate(CTRL, robot, Campaign((0, 0, 0.4), (6, 0), seed=4, record_every=1,
                                         record_runs=1), engine="numpy")  # the reference
    plant = Plant(robot, (0, 0, 0.4), CTRL.sample_time, seed=4)
    freq = {n: m.frequency_hz for n, m in CTRL.modes.items()}
    modes = [m for m in sim.trajectory_modes[0] if m]
    for k, mode in enumerate(modes[:-1]):
        assert np.array_equal(plant.pose, sim.trajectory[0, k])
        plant.step(mode in freq, freq.get(mode))
    assert np.array_equal(plant.pose, sim.final_pose[0])


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="start"):
        Plant(nominal_robot(CTRL), (0.0, 0.0), DT)
    with pytest.raises(ValueError, match="sample_time"):
        Plant(nominal_robot(CTRL), (0.0, 0.0, 0.0), -1.0)
    with pytest.raises(ValueError, match="start"):
        Plant(nominal_robot(CTRL), (0.0, math.nan, 0.0), DT)

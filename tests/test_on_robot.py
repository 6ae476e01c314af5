"""Controllers compared on one robot in physical units (analysis.on_robot, ``compare``)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from analysis.on_robot import compare_on_robot, random_starts_mm
from hybrid.controller import paper_controller
from hybrid.controller_file import save_controller
from hybrid.robot import ResponseRow, Robot, nominal_robot
from hybrid.robot_file import save_robot
from hybrid.simulate import Campaign, simulate

CTRL = paper_controller(layout="rsminus")
ROBOT = nominal_robot(CTRL, noise="gauss", amplitude=0.01)


def test_the_same_controller_twice_gets_the_same_runs():
    res = compare_on_robot([("a", CTRL), ("b", CTRL)], ROBOT, starts=6, runs=4, seed=2)
    assert np.array_equal(res.reached[0], res.reached[1])
    assert np.array_equal(res.time_s[0], res.time_s[1], equal_nan=True)
    assert res.paired_time_ratio() == 1.0


def test_a_start_is_the_simulators_campaign_in_the_controllers_units():
    res = compare_on_robot([("rsminus", CTRL)], ROBOT, starts=3, runs=5, seed=4)
    p = res.starts_mm[2]
    direct = simulate(CTRL, ROBOT, Campaign(start=(p[0] / 30.0, p[1] / 30.0, p[2]),
                                            goal=(0.0, 0.0), runs=5, seed=4 * 1_000_003 + 2,
                                            time_limit=180.0))
    assert np.array_equal(direct.reached, res.reached[0, 2])
    assert np.array_equal(direct.time_to_reach, res.time_s[0, 2], equal_nan=True)


def test_physical_units_make_a_controller_indifferent_to_its_length_unit():
    # The same law in a robot twice as large (R_min 60 mm, speeds doubled in mm/s) from
    # starts twice as far: the same runs, in the same time.
    big_ctrl = CTRL.replace(rmin_mm=60.0)
    small = compare_on_robot([("c", CTRL)], ROBOT.replace(amplitude=0.0), starts=8, runs=1,
                             seed=1)
    big = compare_on_robot([("c", big_ctrl)], nominal_robot(big_ctrl), starts=8, runs=1, seed=1)
    assert np.allclose(big.starts_mm[:, :2], 2 * small.starts_mm[:, :2])
    assert np.array_equal(small.reached, big.reached)
    assert np.allclose(small.time_s, big.time_s, equal_nan=True)


def test_a_controller_whose_frequencies_do_nothing_never_reaches():
    still = Robot({}, 30.0, response=(ResponseRow(60.0, 10.0, 0.0), ResponseRow(80.0, 10.0, 0.0)))
    res = compare_on_robot([("paper", CTRL)], still, starts=3, runs=2, seed=0, time_limit_s=5.0)
    assert res.rows()[0]["reach_rate"] == 0.0 and np.isnan(res.rows()[0]["mean_time_s"])


def test_starts_cover_the_distance_range_and_bad_arguments_are_named():
    starts = random_starts_mm(ROBOT, 500, 3)
    d = np.hypot(starts[:, 0], starts[:, 1]) / ROBOT.rmin_mm
    assert 1.5 <= d.min() < 2.0 and 14.5 < d.max() <= 15.0
    with pytest.raises(ValueError, match="distance_rmin"):
        random_starts_mm(ROBOT, 5, 0, (3.0, 2.0))
    with pytest.raises(ValueError, match="controllers must not be empty"):
        compare_on_robot([], ROBOT)


def test_the_command_prints_the_table_and_the_json(tmp_path):
    ctrl = save_controller(CTRL, tmp_path / "c.toml")
    robot = save_robot(ROBOT, tmp_path / "r.toml")
    run = subprocess.run([sys.executable, "-m", "hybrid", "compare", "paper", str(ctrl),
                          "--robot", str(robot), "--starts", "4", "--runs", "3", "--json"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    data = json.loads(run.stdout)
    assert [r["name"] for r in data["rows"]] == ["paper", "c"]
    assert set(data["paired_time_ratio"]) == {"c/paper"}
    bad = subprocess.run([sys.executable, "-m", "hybrid", "compare", "paper", "--robot",
                          str(robot), "--runs", "0"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--runs must be an integer >= 1" in bad.stderr
    same = subprocess.run([sys.executable, "-m", "hybrid", "compare", "paper", str(ctrl),
                           "--robot", str(robot), "--starts", "2", "--runs", "2",
                           "--goal-radius-mm", "12", "--json"],
                          capture_output=True, text=True, timeout=300)
    assert [r["goal_radius_mm"] for r in json.loads(same.stdout)["rows"]] == \
        pytest.approx([12.0, 12.0])


def test_rows_of_files_with_the_same_name_are_named_by_their_paths(tmp_path):
    a = save_controller(CTRL, tmp_path / "a" / "controller.toml")
    b = save_controller(CTRL, tmp_path / "b" / "controller.toml")
    robot = save_robot(ROBOT, tmp_path / "r.toml")
    run = subprocess.run([sys.executable, "-m", "hybrid", "compare", str(a), str(b), "--robot",
                          str(robot), "--starts", "2", "--runs", "1", "--json"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert [r["name"] for r in json.loads(run.stdout)["rows"]] == [str(a), str(b)]

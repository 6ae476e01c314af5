"""The twin's bench-fault scenarios, run as a user runs them: ``softdubins twin``."""

from __future__ import annotations

import json

import pytest

from hardware.twin_scenarios import FAULT_SCENARIOS, SCENARIOS
from hybrid.cli import main

#: What ends a run safely when the executor does not believe what it sees.
SAFE_STOPS = {"camera_frozen", "frame_geometry", "pose_jump", "motion_implausible",
              "tracking_lost", "check_failed"}


@pytest.mark.parametrize(("name", "reason"), [("frozen", "camera_frozen"),
                                              ("cropped", "frame_geometry")])
def test_a_lying_camera_stops_the_run_with_the_output_off(name, reason, capsys):
    code = main(["twin", "--scenario", name, "--json"])
    reply = json.loads(capsys.readouterr().out)
    assert code == 1  # not reached: an honest failure
    assert reply["reason"] == reason and reply["output_off"] and not reply["reached"]


def test_a_larger_red_object_beside_the_path_does_not_fool_the_tracker(capsys):
    code = main(["twin", "--scenario", "distractor", "--json"])
    reply = json.loads(capsys.readouterr().out)
    assert reply["output_off"]
    if reply["reached"]:  # the feet were paired: the pose was the robot's all along
        assert code == 0 and reply["max_tracking_error_mm"] < 2.0
    else:
        assert reply["reason"] in SAFE_STOPS and code == 1


def test_fault_scenarios_are_apart_from_the_papers():
    # the demo and the paper figures run the paper's scenarios only
    assert not set(SCENARIOS) & set(FAULT_SCENARIOS)
    assert {s.expect for s in SCENARIOS.values()} == {"reach"}
    assert {FAULT_SCENARIOS[n].expect for n in ("frozen", "cropped")} == {"stop"}

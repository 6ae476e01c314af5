"""Sweep the twin's hidden robot, identify it, and compare with the truth.

The robot is unlike the paper's (other bands, speeds and R_min, one frame of latency);
identification sees only the logs of the rendered camera.  The coverage study over 40
seeds is slow-marked; one seed runs by default.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from test_sweep import _sweep

from hardware.identify import identify
from hardware.identify_data import load_logs
from hardware.sweep_plan import SweepSettings
from hybrid.robot import ResponseRow, Robot

#: The hidden robot: S- 10-20 Hz, S+ 30-45 Hz, R 50-65 Hz (radius 25 mm), still elsewhere.
LAB = Robot({}, 25.0, response=tuple(ResponseRow(*row) for row in (
    (5, 0, 0), (10, -6.5, 0), (20, -6.5, 0), (25, 0, 0), (30, 13.0, 0), (45, 13.0, 0),
    (50, 9.0, -0.36), (65, 9.0, -0.36), (70, 0, 0), (95, 0, 0))),
    noise="gauss", amplitude=0.01, latency_frames=1, integrator="exact", name="lab")
#: Standard errors either side of a 99.9 % interval.
Z999 = 3.2905267314919255
#: One frequency inside each band, and one where the robot stands still.
FREQUENCIES = (15.0, 35.0, 55.0, 80.0)
CLASSES = {15.0: "S-", 35.0: "S+", 55.0: "R", 80.0: "none"}


def sweep_and_identify(folder: Path, seed: int, frequencies=FREQUENCIES):
    """Sweep ``LAB`` (in ``folder / "sweep"``) with the default dwell, precision target
    and runs, and identify it from the logs."""
    index, _ = _sweep(folder, frequencies, robot=LAB, seed=seed, image_size=(480, 360),
                      dwell_s=SweepSettings.dwell_s, max_runs=SweepSettings.max_runs)
    assert index.output_off and index.complete
    return identify(load_logs([index.out_dir]))


def _truth(hz: float) -> tuple[float, float]:
    m = LAB.motion_at(hz)
    return m.u1 * LAB.rmin_mm, m.u2


def check_one(res) -> dict[str, bool]:
    """Per quantity: inside its 95 % and its 99.9 % interval, and within 5 %; the other
    properties asserted."""
    assert {fr.frequency_hz: fr.label for fr in res.response} == CLASSES
    assert res.latency_frames == LAB.latency_frames
    assert res.noise.amplitude * res.rmin.value == pytest.approx(
        LAB.amplitude * LAB.rmin_mm, rel=0.2)
    out = {}
    for mode, fr in res.modes.items():
        speed, yaw = _truth(fr.frequency_hz)
        for key, est, true in (("speed", fr.speed, speed), ("yaw", fr.yaw, yaw)):
            lo, hi = est.ci
            out[f"{mode} {key} inside"] = lo <= true <= hi
            out[f"{mode} {key} inside 99.9%"] = abs(est.value - true) <= Z999 * est.se
            if true != 0.0:  # a relative error of a straight mode's zero yaw rate is moot
                out[f"{mode} {key} within 5%"] = abs(est.value - true) <= 0.05 * abs(true)
    return out


def test_one_sweep_of_the_twin_recovers_its_hidden_robot(tmp_path):
    """One seed cannot test a 95 % coverage (with six intervals one misses in a quarter
    of the seeds): it checks within 5 % and the 99.9 % intervals; the slow study below
    measures the coverage."""
    res = sweep_and_identify(tmp_path, seed=0)
    checks = check_one(res)
    assert all(ok for k, ok in checks.items() if not k.endswith(" inside")), checks
    lo, hi = res.rmin.value - Z999 * res.rmin.se, res.rmin.value + Z999 * res.rmin.se
    assert lo <= 9.0 / 0.36 <= hi


@pytest.mark.slow
def test_coverage_of_the_intervals_over_40_seeds(tmp_path):
    seeds = range(40)
    counts: dict[str, int] = {}
    for seed in seeds:
        for key, ok in check_one(sweep_and_identify(tmp_path / f"s{seed}", seed)).items():
            counts[key] = counts.get(key, 0) + ok
    share = {k: v / len(seeds) for k, v in counts.items()}
    print("share of seeds:", share)
    quantities = {k.rsplit(" ", 1)[0] for k in share if k.endswith(" inside")}
    for q in quantities:
        # 95 % intervals: inside in >= 90 % of the seeds (36 of 40)
        assert share[f"{q} inside"] >= 0.9, (q, share)
        # the default sweep (dwell, precision target, runs): within 5 % of the truth in
        # >= 90 % of the seeds
        if f"{q} within 5%" in share:
            assert share[f"{q} within 5%"] >= 0.9, (q, share)

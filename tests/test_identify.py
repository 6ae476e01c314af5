"""Identification from logs: a robot with a known response, logged as the executor logs.

The logs here are written without the twin (a :class:`hybrid.plant.Plant` under a
known drive, Gaussian tracking noise added to its poses), so that the estimator is
checked against an exact truth in milliseconds; ``tests/test_sweep_identify.py`` checks
it on the twin's rendered camera.
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hardware.identify import identify, measure_response
from hardware.identify_data import Z95, IdentifyConfig, load_logs
from hardware.runlog import CsvLog
from hybrid.plant import Plant
from hybrid.robot import ResponseRow, Robot
from hybrid.robot_file import load_robot

DT = 1.0 / 15.0
OFF_FRAMES = 7
BANDS = {"S-": (10.0, 20.0), "S+": (40.0, 55.0), "R": (75.0, 90.0)}


def hidden_robot(noise: str = "gauss", amplitude: float = 0.015, latency: int = 1) -> Robot:
    """Bands S- 10-20 Hz, S+ 40-55 Hz, R 75-90 Hz; still between them and outside."""
    rows = [(5, 0, 0), (10, -7.5, 0), (20, -7.5, 0), (25, 0, 0), (35, 0, 0), (40, 9.0, 0),
            (55, 9.0, 0), (60, 0, 0), (70, 0, 0), (75, 8.0, -0.32), (90, 8.0, -0.32),
            (95, 0, 0)]
    return Robot({}, 25.0, response=tuple(ResponseRow(*r) for r in rows), noise=noise,
                 amplitude=amplitude, latency_frames=latency, name="hidden")


def write_log(path: Path, robot: Robot, hz: float, *, seed: int, dwell_s: float = 20.0,
              tracking_sd: tuple[float, float, float] = (0.05, 0.05, 0.002),
              glitch_at: int | None = None, untracked: tuple[int, ...] = (),
              heading: float | None = None) -> Path:
    """A log as the sweep writes it: OFF, ON at ``hz`` for ``dwell_s``, OFF."""
    rng = np.random.default_rng([seed, 1])
    theta = rng.uniform(-math.pi, math.pi) if heading is None else heading
    plant = Plant(robot, (0.0, 0.0, theta), DT, seed=seed)
    states = [0] * OFF_FRAMES + [1] * round(dwell_s / DT) + [0] * OFF_FRAMES
    log = CsvLog(path, False)
    log.open()
    for k, on in enumerate(states):
        if k:
            plant.step(bool(states[k - 1]), hz)  # the drive set after the previous row
        pose = plant.pose_mm + rng.normal(size=3) * np.array(tracking_sd)
        if k == glitch_at:
            pose[:2] += 25.0
        row = {"frame_id": k, "t": k * DT, "raw_x_mm": pose[0], "raw_y_mm": pose[1],
               "raw_theta": math.remainder(pose[2], math.tau),  # as a tracker: (-π, π]
               "quality": 1, "frequency_hz": hz, "output_on": on, "mode": "SWEEP"}
        if k in untracked:
            row.update(raw_x_mm=None, raw_y_mm=None, raw_theta=None, quality=0)
        log.write(row)
    log.close()
    return path


def sweep_folder(folder: Path, robot: Robot, frequencies, *, seed: int,
                 calibration: str = "sha256:cal-a", **kwargs) -> Path:
    """A folder of logs with the index a sweep writes (``sweep.json``)."""
    folder.mkdir(parents=True, exist_ok=True)
    runs = []
    for i, hz in enumerate(frequencies):
        path = write_log(folder / f"sweep-{hz:07.3f}Hz.csv", robot, float(hz),
                         seed=seed * 1000 + i, **kwargs)
        runs.append({"frequency_hz": float(hz), "log": path.name,
                     "log_sha256": hashlib.sha256(path.read_bytes()).hexdigest()})
    (folder / "sweep.json").write_text(json.dumps(
        {"schema": "softdubins-sweep/1", "runs": runs,
         "calibration": {"path": None, "content_hash": calibration}}))
    return folder


FREQUENCIES = tuple(range(5, 96, 5))


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    robot = hidden_robot()
    folder = sweep_folder(tmp_path_factory.mktemp("sweep"), robot, FREQUENCIES, seed=3)
    return robot, identify(load_logs([folder]))


def _truth(robot: Robot, hz: float) -> tuple[float, float]:
    m = robot.motion_at(hz)
    return (m.u1 * robot.rmin_mm, m.u2) if m is not None else (0.0, 0.0)


def test_the_response_is_recovered_within_its_intervals_and_classified(identified):
    robot, res = identified
    for fr in res.response:
        speed, yaw = _truth(robot, fr.frequency_hz)
        assert abs(fr.speed.value - speed) < 4 * fr.speed.se, fr
        assert abs(fr.yaw.value - yaw) < 4 * fr.yaw.se, fr
        assert abs(fr.slip.value) < 4 * fr.slip.se + 0.1, fr  # Euler arcs slip ~0.09 mm/s
        inside = [m for m, (lo, hi) in BANDS.items() if lo <= fr.frequency_hz <= hi]
        assert fr.label == (inside[0] if inside else "none"), fr


def test_modes_latency_noise_and_rmin(identified):
    robot, res = identified
    # the middle of each band (even bands: the lower middle), not the noisiest fastest
    assert {m: fr.frequency_hz for m, fr in res.modes.items()} == {
        "S-": 15.0, "S+": 45.0, "R": 80.0}
    assert res.latency_frames == 1
    assert res.noise.kind == "gauss" and res.noise.kind_certain
    true_sd_mm = robot.amplitude * robot.rmin_mm
    assert res.noise.amplitude * res.rmin.value == pytest.approx(true_sd_mm, rel=0.2)
    assert res.rmin.ci[0] <= 8.0 / 0.32 <= res.rmin.ci[1]
    assert res.sample_time_s == pytest.approx(DT, rel=1e-3)  # times logged to 10 µs


def test_the_robot_file_carries_modes_response_and_evidence(identified, tmp_path):
    from hybrid.robot_file import save_robot

    _, res = identified
    path = save_robot(res.robot("bench-1"), tmp_path / "robot.toml")
    robot = load_robot(path)
    r = res.rmin.value
    assert robot.rmin_mm == r and robot.latency_frames == 1 and robot.noise == "gauss"
    assert robot.motions["R"].u1 == pytest.approx(abs(robot.motions["R"].u2))  # radius R_min
    assert robot.motions["S+"].u1 * r == pytest.approx(res.modes["S+"].speed.value)
    assert [row.frequency_hz for row in robot.response] == list(map(float, FREQUENCIES))
    logs = robot.evidence["logs"]
    assert len(logs) == len(FREQUENCIES) and all(e["sha256"].startswith("sha256:") for e in logs)
    assert robot.evidence["calibration"] == "sha256:cal-a"


def test_uniform_noise_is_told_from_gauss_and_its_amplitude_recovered(tmp_path):
    robot = hidden_robot(noise="uniform", amplitude=0.02)
    folder = sweep_folder(tmp_path, robot, (15, 45, 80), seed=5, dwell_s=30.0)
    res = identify(load_logs([folder]))
    assert res.noise.kind == "uniform" and res.noise.kind_certain
    assert res.noise.amplitude * res.rmin.value == pytest.approx(0.02 * 25.0, rel=0.2)


@pytest.mark.parametrize("latency", [0, 2, 4])
def test_latency_is_exact(tmp_path, latency):
    folder = sweep_folder(tmp_path, hidden_robot(latency=latency), (15, 45, 80), seed=latency)
    assert identify(load_logs([folder])).latency_frames == latency


def test_one_bad_frame_and_untracked_frames_do_not_move_the_estimates(tmp_path):
    robot = hidden_robot()
    clean = write_log(tmp_path / "clean.csv", robot, 45.0, seed=9)
    bad = write_log(tmp_path / "bad.csv", robot, 45.0, seed=9, glitch_at=OFF_FRAMES + 150,
                    untracked=(OFF_FRAMES + 40, OFF_FRAMES + 41, OFF_FRAMES + 200))
    cfg = IdentifyConfig(min_frames=30)
    a = identify_one(clean, cfg)
    b = identify_one(bad, cfg)
    assert b.increments == a.increments - 4  # 3 untracked rows, 1 dropped glitch
    assert abs(b.speed.value - a.speed.value) < 0.2 * a.speed.se
    assert abs(b.yaw.value - a.yaw.value) < 0.2 * a.yaw.se


@pytest.mark.parametrize("hz, heading", [(15.0, math.pi), (80.0, -math.pi + 0.2)])
def test_headings_across_plus_minus_pi_are_continuous(tmp_path, hz, heading):
    # S- backing up with its heading at ±π; R turning clockwise through -π to +π
    robot = hidden_robot()
    fr = identify_one(write_log(tmp_path / "pi.csv", robot, hz, seed=2, heading=heading),
                      IdentifyConfig())
    speed, yaw = _truth(robot, hz)
    assert fr.increments == round(20.0 / DT)  # no frame dropped
    assert abs(fr.speed.value - speed) < 4 * fr.speed.se
    assert abs(fr.yaw.value - yaw) < 4 * fr.yaw.se


def identify_one(path: Path, cfg: IdentifyConfig):
    """The response at one frequency (through the private pipeline: one log, one mode)."""
    from hardware import identify as ident

    sources = load_logs([path])
    stretches = [st for s in sources for st in ident._stretches(s)]
    by_hz = ident._driven_increments(stretches, 1, cfg)
    (hz,) = by_hz
    return ident._frequency_response(hz, by_hz[hz], cfg)


# ----------------------------------------------------------------------- bad input

def test_runs_of_one_frequency_are_pooled(tmp_path):
    robot = hidden_robot()
    logs = [write_log(tmp_path / f"s-{k}.csv", robot, 15.0, seed=50 + k) for k in range(4)]
    one = measure_response(load_logs(logs[:1]))[15.0]
    four = measure_response(load_logs(logs))[15.0]
    assert four.increments == pytest.approx(4 * one.increments, abs=8)
    assert four.speed.se / one.speed.se == pytest.approx(0.5, rel=0.3)  # 1/sqrt(4)
    assert four.speed.ci[0] <= -7.5 <= four.speed.ci[1] and four.label == "S-"
    assert four.relative_half_width() == pytest.approx(Z95 * four.speed.se / 7.5, rel=0.05)
    folder = sweep_folder(tmp_path / "sweep", robot, FREQUENCIES, seed=4)
    extra = write_log(tmp_path / "again-15Hz.csv", robot, 15.0, seed=99)
    res = identify(load_logs([folder, extra]))
    assert measure_response(load_logs([folder, extra])) == {
        fr.frequency_hz: fr for fr in res.response}
    assert {fr.frequency_hz: fr for fr in res.response}[15.0].logs == (
        "again-15Hz.csv", "sweep-015.000Hz.csv")


def test_logs_of_different_calibrations_are_refused(tmp_path):
    robot = hidden_robot()
    a = sweep_folder(tmp_path / "a", robot, (15,), seed=1)
    b = sweep_folder(tmp_path / "b", robot, (45,), seed=2, calibration="sha256:cal-b")
    with pytest.raises(ValueError, match="2 different calibrations"):
        load_logs([a, b])


def test_a_log_changed_after_the_sweep_is_refused(tmp_path):
    folder = sweep_folder(tmp_path, hidden_robot(), (15,), seed=1)
    log = next(folder.glob("*.csv"))
    with log.open("a") as fh:  # one more row than the sweep recorded
        fh.write(log.read_text().splitlines()[-1] + "\n")
    with pytest.raises(ValueError, match="differs from its sweep index"):
        load_logs([folder])


@pytest.mark.parametrize("case, message", [
    ("short", r"15 Hz \(sweep-015.000Hz.csv\): only 15 tracked increments"),
    ("still", "the robot never moved"),
    ("no_r", "no frequency drives mode R"),
    ("off", "no log has frames with the output ON"),
])
def test_unusable_sweeps_are_refused_with_one_line(tmp_path, case, message):
    robot = hidden_robot()
    folder = {
        "short": lambda: sweep_folder(tmp_path, robot, (15, 45, 80), seed=1, dwell_s=1.0),
        "still": lambda: sweep_folder(tmp_path, robot, (5, 30, 65), seed=1),
        "no_r": lambda: sweep_folder(tmp_path, robot, (15, 45), seed=1),
        "off": lambda: sweep_folder(tmp_path, robot, (15,), seed=1, dwell_s=0.0),
    }[case]()
    with pytest.raises(ValueError, match=message) as info:
        identify(load_logs([folder]))
    assert "\n" not in str(info.value)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hybrid", *args], capture_output=True,
                          text=True, timeout=120)


def test_the_command_writes_the_file_the_plot_and_the_json(tmp_path):
    folder = sweep_folder(tmp_path / "sweep", hidden_robot(), (15, 45, 80), seed=4)
    out, plot = tmp_path / "robot.toml", tmp_path / "response.png"
    run = _cli("identify", str(folder), "--out", str(out), "--plot", str(plot), "--json")
    assert run.returncode == 0, run.stderr
    data = json.loads(run.stdout)
    assert set(data) >= {"rmin_mm", "rmin_mm_ci", "modes", "noise", "latency_frames",
                         "response", "robot_file", "content_hash"}
    assert set(data["modes"]) == {"S+", "S-", "R"}
    assert set(data["modes"]["R"]) >= {"frequency_hz", "u1", "u2", "speed_mm_s",
                                       "speed_mm_s_ci", "yaw_rate_rad_s", "yaw_rate_rad_s_ci"}
    assert load_robot(out).content_hash == data["content_hash"]
    assert plot.stat().st_size > 10_000
    again = _cli("identify", str(folder), "--out", str(out))
    assert again.returncode == 2 and "exists" in again.stderr and "--force" in again.stderr


def test_a_loosely_known_mode_gets_a_note(tmp_path):
    folder = sweep_folder(tmp_path / "short", hidden_robot(), (15, 45, 80), seed=4,
                          dwell_s=3.0)
    run = _cli("identify", str(folder), "--out", str(tmp_path / "r.toml"), "--json")
    modes = json.loads(run.stdout)["modes"]
    assert all(v["half_width"] > 0.05 and v["runs"] == 1 for v in modes.values())
    text = _cli("identify", str(folder), "--out", str(tmp_path / "r.toml"), "--force").stdout
    for mode, v in modes.items():
        assert (f"note: {mode} is known to ±{100 * v['half_width']:.1f} % only (1 run(s) at "
                f"{v['frequency_hz']:g} Hz)") in text
    full = sweep_folder(tmp_path / "full", hidden_robot(), (15, 45, 80), seed=4,
                        dwell_s=80.0)
    assert "note:" not in _cli("identify", str(full), "--out", str(tmp_path / "f.toml")).stdout


def test_bad_logs_get_one_line_and_nothing_is_written(tmp_path):
    folder = sweep_folder(tmp_path / "sweep", hidden_robot(), (15, 45, 80), seed=4)
    log = next(folder.glob("*.csv"))
    torn = tmp_path / "torn.csv"
    torn.write_text(log.read_text() + "12,0.8,1.0\n")
    nan_t = tmp_path / "nan.csv"
    lines = log.read_text().splitlines()
    cells = lines[3].split(",")
    cells[1] = "nan"
    lines[3] = ",".join(cells)
    nan_t.write_text("\n".join(lines) + "\n")
    for given, message in ((torn, "cells, expected"), (nan_t, "without a frame time"),
                           (tmp_path / "missing", "no such log file")):
        out = tmp_path / "robot.toml"
        run = _cli("identify", str(given), "--out", str(out))
        assert run.returncode == 2, run.stderr
        assert message in run.stderr and len(run.stderr.strip().splitlines()) == 1
        assert not out.exists()

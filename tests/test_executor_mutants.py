"""Executor tests written for mutants of hardware/executor.py that the suite let live.

Each test asserts a property of a run (what it logs, what it drives, how it ends), not
the code's shape; tests/benchmarks/mutation.py lists the mutants they kill.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest
from test_executor import CTRL, SHORT, SMALL

from hardware.camera import SyntheticSource
from hardware.executor import Executor
from hardware.executor_config import ExecutorConfig
from hardware.generator import DG822, GeneratorConfig
from hardware.render import RobotRenderer
from hardware.tracker import Tracker
from hardware.twin import run_twin, twin_calibration
from hardware.twin_scenarios import Faults
from hybrid.geometry import wrap_pi

FREQS = tuple(CTRL.modes[m].frequency_hz for m in CTRL.mode_names)
#: A robot sliding along x while its heading turns through +-pi (mm, mm, rad).
ACROSS_PI = [[0.5 * k, 0.0, float(wrap_pi(2.6 + 0.08 * k))] for k in range(24)]


def _dry_run(poses, tmp_path=None, **config):
    """Run the executor (dry) on rendered ``poses``; return the result and the rows."""
    cal = twin_calibration(SHORT, CTRL.rmin_mm, SMALL)
    rows = []
    camera = SyntheticSource(RobotRenderer(cal), poses)
    cfg = ExecutorConfig(goals_mm=((70.0, 0.0),), arm=False, **config)
    log_path = None if tmp_path is None else tmp_path / "run.csv"
    result = Executor(CTRL, camera, DG822(GeneratorConfig(FREQS)), cal, cfg,
                      log_path=log_path, on_frame=rows.append).run()
    return result, rows


def _poses(rows, prefix):
    return np.array([[r[f"{prefix}x_mm"], r[f"{prefix}y_mm"], r[f"{prefix}theta"]]
                     for r in rows])


@pytest.mark.parametrize("alpha", [0.5, 0.3])
def test_the_pose_filter_smooths_and_turns_the_short_way_across_pi(alpha):
    result, rows = _dry_run(ACROSS_PI, filter_alpha=alpha)
    assert result.reason == "camera_stopped" and result.frames == len(ACROSS_PI)
    assert result.log_path is None  # no log was asked for
    latency = [r["latency_ms"] for r in rows]  # frame in hand to command sent, ms
    assert all(0.0 <= ms < 5000.0 for ms in latency), latency
    raw, out = _poses(rows, "raw_"), _poses(rows, "")
    assert np.all(np.isfinite(raw)) and np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[0], raw[0])  # the first pose is taken as it is
    crossed = False
    for k in range(1, len(rows)):
        prev = out[k - 1]
        np.testing.assert_allclose(out[k, :2], prev[:2] + alpha * (raw[k, :2] - prev[:2]),
                                   rtol=0, atol=1e-9)
        step = float(wrap_pi(raw[k, 2] - prev[2]))
        assert abs(step) < 0.5  # the heading's short way, never the long way round
        assert out[k, 2] == pytest.approx(prev[2] + alpha * step, abs=1e-9)
        crossed |= raw[k - 1, 2] > 3.0 and raw[k, 2] < -3.0
    assert crossed, "the headings did not cross +-pi"


def test_without_a_filter_the_pose_used_is_the_tracked_pose_exactly():
    _, rows = _dry_run(ACROSS_PI, filter_alpha=1.0)
    np.testing.assert_array_equal(_poses(rows, ""), _poses(rows, "raw_"))


def test_a_run_that_fails_its_checks_logs_no_frame(tmp_path):
    cal = twin_calibration(SHORT, CTRL.rmin_mm, SMALL)
    camera = SyntheticSource(RobotRenderer(cal), [[0.0, 0.0, 0.0]] * 3)
    not_a_dg822 = DG822(GeneratorConfig(FREQS), "USB0::0x1AB1::0x0643::NOPE::INSTR")
    cfg = ExecutorConfig(goals_mm=((70.0, 0.0),), arm=True)
    res = Executor(CTRL, camera, not_a_dg822, cal, cfg, log_path=tmp_path / "run.csv").run()
    assert res.reason == "check_failed" and "generator" in res.detail
    assert res.frames == 0 and res.output_off and res.time_s == 0.0
    assert res.log_path == str(tmp_path / "run.csv")
    df = pd.read_csv(tmp_path / "run.csv")
    assert len(df) == 1  # the end row only
    end = df.iloc[0]
    assert end["mode"] == "END" and end["frame_id"] == -1 and math.isnan(end["t"])
    assert "check_failed" in end["command"] and end["output_on"] == 0


def _check_with(generator_freqs=FREQS, expected_hash=None):
    """A dry run of three frames with these generator frequencies and expected hash."""
    cal = twin_calibration(SHORT, CTRL.rmin_mm, SMALL)
    camera = SyntheticSource(RobotRenderer(cal), [[0.0, 0.0, 0.0]] * 3)
    cfg = ExecutorConfig(goals_mm=((70.0, 0.0),), arm=False, expected_hash=expected_hash)
    return Executor(CTRL, camera, DG822(GeneratorConfig(generator_freqs)), cal, cfg).run()


def test_the_expected_controller_hash_must_match_exactly():
    assert _check_with(expected_hash=CTRL.content_hash).reason == "camera_stopped"
    for other in ("sha256:" + "0" * 64, "sha256:" + "f" * 64):
        res = _check_with(expected_hash=other)
        assert res.reason == "check_failed" and "controller hash" in res.detail
        assert res.frames == 0 and res.output_off


def test_generator_frequencies_must_be_the_controllers_exactly():
    assert _check_with(tuple(reversed(FREQS))).reason == "camera_stopped"  # any order
    for shifted in ([f + 0.5 for f in FREQS], [round(f * (1 + 1e-6), 6) for f in FREQS],
                    [f * 1.5 for f in FREQS]):
        res = _check_with(tuple(shifted))
        assert res.reason == "check_failed" and "frequencies" in res.detail
        assert res.frames == 0 and res.output_off


def test_an_off_that_fails_at_safe_ends_the_run_as_an_instrument_error_with_the_output_off():
    # Both feet hidden from frame 20: SAFE; its OFF command times out once.
    run = run_twin(CTRL, SHORT, image_size=SMALL,
                   faults=Faults(occlude=(20, 30, "both"), off_fails=1))
    assert run.result.reason == "instrument_error", run.result
    assert run.result.output_off and not run.output_on_after


def test_goals_other_than_xy_pairs_are_refused_naming_them():
    for bad in (((1.0, 2.0, 3.0),), ((1.0,),), (), (((1.0, 2.0), (3.0, 4.0)),)):
        with pytest.raises(ValueError, match="goals_mm"):
            ExecutorConfig(goals_mm=bad)


def test_the_safety_defaults_of_a_run():
    """The limits a run gets when nothing is configured (changing one is a decision)."""
    cfg = ExecutorConfig(goals_mm=((70.0, 0.0),))
    assert (cfg.arm, cfg.max_run_time_s, cfg.lost_timeout_s, cfg.frame_timeout_s,
            cfg.frozen_timeout_s) == (False, 300.0, 1.0, 2.0, 0.5)
    assert (cfg.filter_alpha, cfg.jump_speed_factor, cfg.jump_margin_mm, cfg.jump_margin_rad,
            cfg.motion_window_s, cfg.motion_timeout_s, cfg.motion_fraction) == (
        1.0, 3.0, 10.0, 0.5, 1.0, 3.0, 0.3)
    assert cfg.expected_hash is None and cfg.fsync is False
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.arm = True  # type: ignore[misc]  # a run's settings cannot change under it


@pytest.mark.parametrize("field, value", [
    ("filter_alpha", 0.0), ("filter_alpha", 1.5), ("motion_fraction", 1.5),
    ("motion_fraction", -0.1), ("max_run_time_s", 0.0), ("frame_timeout_s", -1.0)])
def test_settings_out_of_range_are_refused_naming_them(field, value):
    with pytest.raises(ValueError, match=field):
        ExecutorConfig(goals_mm=((70.0, 0.0),), **{field: value})


def test_the_run_ends_at_its_maximum_time_whatever_the_frame_times():
    # 1.03 s is no frame's time (frames at k/15 s): the first frame past it ends the run.
    poses = [[0.0, 0.0, 0.0]] * 40
    result, rows = _dry_run(poses, max_run_time_s=1.03, motion_timeout_s=100.0)
    assert result.reason == "max_time" and result.frames == 17  # t = 16/15 s > 1.03 s
    assert rows[-1]["t"] - rows[0]["t"] > 1.03 >= rows[-2]["t"] - rows[0]["t"]


class _CameraThatCannotOpen(SyntheticSource):
    def _open(self) -> None:
        raise RuntimeError("no camera on the bus")


class _DoubtfulTracker(Tracker):
    """The real tracker, but its detections are never good (a pose, quality False)."""

    def track(self, image):
        det = super().track(image)
        return dataclasses.replace(det, quality=False, reason="ambiguous")


def test_a_camera_or_a_first_frame_that_fails_its_check_ends_the_run_before_driving():
    cal = twin_calibration(SHORT, CTRL.rmin_mm, SMALL)
    cfg = ExecutorConfig(goals_mm=((70.0, 0.0),), arm=True)
    camera = _CameraThatCannotOpen(RobotRenderer(cal), [[0.0, 0.0, 0.0]] * 3)
    res = Executor(CTRL, camera, DG822(GeneratorConfig(FREQS)), cal, cfg).run()
    assert res.reason == "check_failed" and "no camera on the bus" in res.detail
    assert res.output_off and res.frames == 0
    camera = SyntheticSource(RobotRenderer(cal), [[0.0, 0.0, 0.0]] * 3)
    res = Executor(CTRL, camera, DG822(GeneratorConfig(FREQS)), cal, cfg,
                   tracker=_DoubtfulTracker(cal)).run()
    assert res.reason == "check_failed" and "first frame" in res.detail
    assert res.output_off and res.frames == 0


class _DoubtfulAfter(Tracker):
    """The real tracker; from frame ``k`` on its detections keep a pose but lose quality."""

    def __init__(self, calibration, k: int) -> None:
        super().__init__(calibration)
        self.k, self.calls = k, 0

    def track(self, image):
        det = super().track(image)
        self.calls += 1
        return (det if self.calls <= self.k
                else dataclasses.replace(det, quality=False, reason="ambiguous"))


def test_a_pose_of_doubtful_quality_is_not_used_mid_run():
    cal = twin_calibration(SHORT, CTRL.rmin_mm, SMALL)
    rows: list[dict] = []
    camera = SyntheticSource(RobotRenderer(cal), [[0.5 * k, 0.0, 0.0] for k in range(30)])
    cfg = ExecutorConfig(goals_mm=((70.0, 0.0),), arm=False, lost_timeout_s=100.0)
    Executor(CTRL, camera, DG822(GeneratorConfig(FREQS)), cal, cfg,
             tracker=_DoubtfulAfter(cal, 10), on_frame=rows.append).run()
    doubtful = rows[10:]
    assert doubtful and all(r["mode"] == "SAFE" and math.isnan(r["x_mm"]) for r in doubtful)
    assert all(r["mode"] != "SAFE" for r in rows[:10])


def test_the_logged_latency_is_the_clock_time_from_frame_to_command():
    ticks = iter(np.arange(0.0, 1000.0, 0.125))  # every reading of the clock: +125 ms
    cal = twin_calibration(SHORT, CTRL.rmin_mm, SMALL)
    rows: list[dict] = []
    camera = SyntheticSource(RobotRenderer(cal), [[0.0, 0.0, 0.0]] * 6)
    cfg = ExecutorConfig(goals_mm=((70.0, 0.0),), arm=False, frame_timeout_s=1e4)
    Executor(CTRL, camera, DG822(GeneratorConfig(FREQS)), cal, cfg,
             clock=lambda: float(next(ticks)), on_frame=rows.append).run()
    latencies = {round(r["latency_ms"], 6) for r in rows}
    assert latencies and all(ms > 0 and ms % 125.0 == 0 for ms in latencies), latencies

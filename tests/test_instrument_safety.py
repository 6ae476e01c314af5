"""Safety asserted at the instrument, not in the executor's log.

The DG822 is the emulator in its own process; this test process reads its output
state over a second connection while the executor runs, so a SAFE or DONE that does
not really switch the output off, or a watchdog that does not, fails here whatever
the executor writes in its log.
"""

from __future__ import annotations

import threading
import time

import pytest

from hardware.emulator import running_emulator
from hardware.twin import InstrumentProbe, run_twin
from hardware.twin_scenarios import Faults, TwinScenario
from hybrid.controller import paper_controller

CTRL = paper_controller(layout="rsminus")
SHORT = TwinScenario("short", starts=((0.0, 0.0, 0.3),), goals=((2.5, 0.0),),
                     max_run_time_s=30.0)
SMALL = (480, 360)


@pytest.fixture(scope="module")
def instrument():
    with running_emulator() as name:
        yield name


def test_safe_and_done_switch_the_output_off_at_the_instrument(instrument):
    # Both feet hidden for frames 20-24: SAFE, then tracking again, then DONE.
    seen = []
    with InstrumentProbe(instrument) as probe:
        def check(row):
            seen.append((row["mode"], probe.state()[0]))

        run = run_twin(CTRL, SHORT, image_size=SMALL, instrument=instrument, on_frame=check,
                       faults=Faults(occlude=(20, 24, "both")))
        assert not probe.state()[0]
    assert run.result.reason == "done" and run.result.output_off
    modes = [m for m, _ in seen]
    assert "SAFE" in modes and modes[-1] == "DONE"
    for mode, on in seen:
        assert on == (mode not in ("SAFE", "DONE")), (mode, on)


def test_the_watchdog_switches_the_output_off_while_the_camera_hangs(instrument):
    # The executor runs outside the main thread, so the watchdog cannot interrupt the
    # hung read: only its own emergency OFF can switch the output off during the hang.
    faults = Faults(camera_hang_frame=15, hang_s=4.0)
    result = {}

    def run():
        result["run"] = run_twin(CTRL, SHORT, image_size=SMALL, instrument=instrument,
                                 faults=faults, frame_timeout_s=0.5)

    thread = threading.Thread(target=run)
    thread.start()
    with InstrumentProbe(instrument) as probe:
        deadline = time.monotonic() + 20.0
        while not probe.state()[0]:  # the run has armed the output
            assert time.monotonic() < deadline and thread.is_alive()
            time.sleep(0.01)
        while probe.state()[0]:  # ... until something switches it off
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert thread.is_alive(), "the output went OFF only when the run ended"
    thread.join(timeout=30)
    assert result["run"].result.reason == "camera_timeout"
    assert result["run"].result.output_off


def test_an_armed_deploy_is_watched_by_a_guardian_and_ends_off(instrument, tmp_path, capsys):
    import json

    import cv2

    from hardware.bench import Bench, save_bench
    from hardware.calibration import save_calibration, scale_calibration
    from hardware.render import RobotRenderer
    from hybrid.cli import main
    from hybrid.controller_file import save_controller

    cal = scale_calibration(0.5, (320, 240))
    save_calibration(cal, tmp_path / "cal.toml")
    frames = tmp_path / "frames"
    frames.mkdir()
    for k in range(8):  # a robot standing still: the stream ends before anything else
        cv2.imwrite(str(frames / f"f{k:02d}.png"), RobotRenderer(cal).render([60, 60, 0.2], k))
    bench = save_bench(Bench(), tmp_path / "bench.toml")
    code = main(["deploy", "--bench", str(bench), "--arm", "--controller",
                 str(save_controller(CTRL, tmp_path / "c.toml")), "--camera", str(frames),
                 "--calibration", str(tmp_path / "cal.toml"), "--generator", instrument,
                 "--backend", "@py", "--goal", "150,60", "--log", str(tmp_path / "d.csv"),
                 "--json"])
    reply = json.loads(capsys.readouterr().out)
    assert code == 1 and reply["reason"] == "camera_stopped" and reply["armed"]
    assert reply["output_off"] and reply["guardian"]["output_off"]
    record = (tmp_path / "d.guardian.log").read_text().splitlines()
    assert "watching" in record[0] and record[-1].endswith("released")
    with InstrumentProbe(instrument) as probe:
        assert not probe.state()[0]

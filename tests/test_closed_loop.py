"""The simulator and the bench executor run the same closed loop.

One robot, one noise seed, a start with a waypoint: :func:`hybrid.simulate.simulate`
with N = 1, and the :class:`hardware.executor.Executor` on a scripted frame source
whose robot (a :class:`hybrid.plant.Plant` of the same robot and seed) moves by what
is set on the simulated DG822 and whose tracker reports that robot's pose exactly.
Both must choose the same mode at every sample, switch at the same times and end
the same way.  R_min = 32 mm, a power of two, so the mm ↔ R_min conversions of the
bench are exact and the two see bit-identical poses.
"""

from __future__ import annotations

import numpy as np
import pytest

from hardware.camera import FrameSource
from hardware.executor import Executor
from hardware.executor_config import ExecutorConfig
from hardware.generator import DG822, GeneratorConfig
from hardware.runlog import read_log
from hardware.tracker import Detection
from hardware.twin import InstrumentProbe, twin_calibration
from hardware.twin_scenarios import TwinScenario
from hybrid.controller import paper_controller
from hybrid.plant import Plant
from hybrid.robot import nominal_robot
from hybrid.simulate import Campaign, simulate

START = (0.0, 0.0, 2.6)
WAYPOINT = (2.0, 2.5)
GOAL = (5.0, 0.0)
SEED = 21


#: Size of the scripted frames (and of the calibration they are checked against), px.
SIZE = (64, 48)


class _PlantCamera(FrameSource):
    """Frames whose picture is only a frame counter: between frames the plant moves under
    the instrument."""

    def __init__(self, plant: Plant, probe: InstrumentProbe) -> None:
        self.plant, self.probe = plant, probe

    def _open(self) -> None:
        self.k = 0

    def _close(self) -> None:
        pass

    def _read(self):
        if self.k > 0:
            self.plant.step(*self.probe.state())
        stamp = self.k * self.plant.dt
        image = np.zeros((SIZE[1], SIZE[0], 3), dtype=np.uint8)
        image.reshape(-1)[:4] = np.frombuffer(self.k.to_bytes(4, "little"), dtype=np.uint8)
        self.k += 1
        return image, stamp


class _TruthTracker:
    """Reports the plant's pose as a perfect tracker would."""

    def __init__(self, plant: Plant) -> None:
        self.plant = plant

    def track(self, image) -> Detection:
        del image
        return Detection(self.plant.pose_mm, None, None, 40.0, True, "full")


@pytest.mark.parametrize("latency", [0, 2])
def test_executor_and_simulator_choose_the_same_modes(tmp_path, latency):
    ctrl = paper_controller(layout="rsminus", hysteresis=0.05, rmin_mm=32.0)
    robot = nominal_robot(ctrl, noise="gauss", amplitude=0.01, integrator="exact",
                          latency_frames=latency)
    sim = simulate(ctrl, robot, Campaign(START, GOAL, waypoints=[WAYPOINT], seed=SEED,
                                         time_limit=120.0, record_every=1, record_runs=1),
                   engine="numpy")  # the reference: the executor's arithmetic is NumPy's
    assert sim.reached[0] and sim.waypoints_reached[0] == 2

    plant = Plant(robot, START, ctrl.sample_time, seed=SEED)
    r = ctrl.rmin_mm
    scenario = TwinScenario("scripted", (START,), (WAYPOINT, GOAL))
    freqs = tuple(m.frequency_hz for m in ctrl.modes.values())
    config = ExecutorConfig(goals_mm=((WAYPOINT[0] * r, WAYPOINT[1] * r), (GOAL[0] * r, 0.0)),
                            arm=True, max_run_time_s=120.0, frame_timeout_s=30.0)
    with InstrumentProbe() as probe:
        executor = Executor(ctrl, _PlantCamera(plant, probe), DG822(GeneratorConfig(freqs)),
                            twin_calibration(scenario, r, SIZE), config,
                            tracker=_TruthTracker(plant),  # type: ignore[arg-type]
                            log_path=tmp_path / "run.csv")
        result = executor.run()
    assert result.reason == "done" and result.reached and result.output_off

    bench = list(read_log(tmp_path / "run.csv")["mode"])
    simulated = [m for m in sim.trajectory_modes[0] if m]
    assert bench == simulated                                     # every sample's mode
    switches = [k for k in range(1, len(bench)) if bench[k] != bench[k - 1]]
    assert len(switches) > 5 and len(bench) > 200
    assert result.time_s == pytest.approx(sim.time_to_reach[0], abs=1e-9)   # the end
    final = np.array([plant.pose[0], plant.pose[1], plant.pose[2]])
    assert np.array_equal(final, sim.final_pose[0])

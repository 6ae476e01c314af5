"""Frequency sweeps: drive a list of frequencies, one executor run each, and index the logs.

``softdubins sweep`` drives the robot at each frequency of a list for a dwell time and
logs every frame, so that the logs can become a robot file (``identify``).  Each
frequency is one run of :class:`hardware.sweep_executor.SweepExecutor` (the executor's
safety machinery with an open-loop schedule in place of the controller) on a rig
(:class:`BenchRig`, :class:`TwinRig`); :func:`run_sweep` drives them in order and
records them in the index (:mod:`hardware.sweep_index`).

An armed sweep drives a frequency again until :attr:`SweepSettings.precision` is met
(up to :attr:`SweepSettings.max_runs` runs): a slow mode needs more driving than a fast
one for the same relative precision, and cannot get it from one longer run once the
view's edge stops it.

Between frequencies the robot is put back: on the bench by the operator (the caller's
``before`` callback), on the twin (:class:`TwinRig`) at the centre of the view with a
random heading, as an operator would.  The twin's robot moves by
:meth:`hybrid.robot.Robot.motion_at` at whatever the instrument is set to; the pose
at frame k reflects the drive state set after frame k-1.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from hardware.bench import Bench
from hardware.calibration import Calibration, scale_calibration
from hardware.camera import FrameSource, SyntheticSource
from hardware.executor_config import ExecutorConfig
from hardware.generator import DG822, SIM_RESOURCE, sim_backend
from hardware.guardian import start_guardian
from hardware.identify import measure_response
from hardware.identify_data import load_logs
from hardware.render import RenderNoise, RobotRenderer
from hardware.sweep_executor import SweepExecutor
from hardware.sweep_index import SweepIndex, SweepRun
from hardware.sweep_plan import SweepSettings
from hardware.tracker import Tracker
from hardware.twin import InstrumentProbe, instrument_backend
from hybrid.checks import check_number
from hybrid.controller import DEFAULT_SAMPLE_TIME
from hybrid.plant import Plant
from hybrid.robot import Robot

__all__ = ["BenchRig", "TwinRig", "run_sweep", "twin_calibration"]

log = logging.getLogger(__name__)

#: ExecutorConfig needs a goal; a sweep has none and its executor never reads it.
_NO_GOAL: Final = ((0.0, 0.0),)
#: The twin's view: this many of the robot's R_min across, mm per R_min.
_TWIN_VIEW_RMIN: Final = 16.0


@dataclass
class _Rig:
    """What drives one frequency: the executor run, with its guardian when armed.

    Parameters
    ----------
    settings : SweepSettings
    bench : Bench
        Drive signal (amplitude, offset, limit), tracker and executor settings.
    arm : bool
        Drive the output (False: dry runs).
    guardian : bool
        When armed, watch each run with a guardian process (started before the
        executor connects, as ``deploy --arm``).
    on_frame : callable, optional
        ``on_frame(row)`` after every logged frame.
    stop_requested : callable, optional
        Checked once the guardian is up, right before the run: true skips the run.
    """

    settings: SweepSettings
    bench: Bench
    arm: bool = False
    guardian: bool = True
    on_frame: Callable[[dict[str, Any]], None] | None = None
    stop_requested: Callable[[], bool] | None = None

    def __post_init__(self) -> None:
        self.bench.generator_config(self.settings.frequencies_hz)  # every frequency allowed

    def _execute(self, hz: float, camera: FrameSource, generator: DG822,
                 calibration: Calibration, log_path: Path, backend: str,
                 **extra: Any) -> SweepRun | None:
        config = ExecutorConfig(goals_mm=_NO_GOAL, arm=self.arm, **self.bench.executor_settings())
        record = log_path.with_suffix(".guardian.log")
        guardian = (start_guardian(generator.resource_name, backend, record)
                    if self.arm and self.guardian else None)
        guardian_off = True
        try:
            if self.stop_requested is not None and self.stop_requested():
                return None
            executor = SweepExecutor(hz, self.settings, camera, generator, calibration, config,
                                     tracker=Tracker(calibration, self.bench.tracker_config()),
                                     log_path=log_path, on_frame=self.on_frame,
                                     guardian=guardian)
            result = executor.run()
        finally:  # released if OFF was confirmed, else it takes over now
            if guardian is not None:
                guardian_off = guardian.finish(generator.confirmed_off)
        if guardian is not None:
            extra["guardian"] = {"record": record.name, "output_off": guardian_off}
        return SweepRun.from_result(hz, result, **extra)


@dataclass
class BenchRig(_Rig):
    """The real bench (or its simulated DG822): a new camera source per frequency.

    Parameters
    ----------
    calibration : Calibration
    camera : callable
        Returns a new, unopened frame source.
    """

    calibration: Calibration = field(kw_only=True)
    camera: Callable[[], FrameSource] = field(kw_only=True)

    def __call__(self, index: int, hz: float, log_path: Path) -> SweepRun | None:
        """Drive frequency ``hz`` (number ``index`` of the sweep), logging to ``log_path``."""
        del index
        bench = self.bench
        backend = sim_backend() if bench.simulated else bench.backend
        generator = DG822(bench.generator_config((hz,)),
                          SIM_RESOURCE if bench.simulated else bench.resource, backend=backend)
        return self._execute(hz, self.camera(), generator, self.calibration, log_path, backend)


def twin_calibration(robot: Robot, image_size: tuple[int, int] = (960, 720),
                     view_mm: float | None = None) -> Calibration:
    """The twin's top-down camera: ``view_mm`` across (default 16 of the robot's R_min),
    the world origin at the centre of the image."""
    width, height = image_size
    across = _TWIN_VIEW_RMIN * robot.rmin_mm if view_mm is None else view_mm
    return scale_calibration(across / width, image_size, origin_px=(width / 2, height / 2))


@dataclass
class TwinRig(_Rig):
    """The digital twin: before each frequency the robot is put back at the centre of the
    view with a random heading (from ``seed``), as an operator would.

    Parameters
    ----------
    robot : Robot
        What the robot does at each frequency (:meth:`~hybrid.robot.Robot.motion_at`).
    calibration : Calibration, optional
        Default :func:`twin_calibration`.
    sample_time_s : float
        The frame period, s.
    seed : int
        Headings, the robot's process noise (seed + k for frequency k) and image noise.
    instrument : str, optional
        Resource of a running :mod:`hardware.emulator`; the in-process simulated DG822
        by default (no guardian can watch that one: ``guardian`` is then off).
    render_noise : RenderNoise, optional
    """

    robot: Robot = field(kw_only=True)
    calibration: Calibration | None = None
    sample_time_s: float = DEFAULT_SAMPLE_TIME
    seed: int = 0
    instrument: str | None = None
    render_noise: RenderNoise = field(default_factory=RenderNoise)
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.robot, Robot):
            raise TypeError(f"robot must be a Robot, got {type(self.robot).__name__}")
        if self.calibration is None:
            self.calibration = twin_calibration(self.robot)
        check_number("sample_time_s", self.sample_time_s, (1e-4, 10.0))
        self._rng = np.random.default_rng(self.seed)
        if self.instrument is None:
            self.guardian = False

    @property
    def centre_mm(self) -> tuple[float, float]:
        """The centre of the view, world frame, mm."""
        assert self.calibration is not None
        width, height = self.calibration.image_size
        x, y = self.calibration.pixel_to_world([width / 2, height / 2])
        return float(x), float(y)

    def __call__(self, index: int, hz: float, log_path: Path) -> SweepRun | None:
        """Put the robot back, then drive frequency ``hz`` (number ``index``)."""
        assert self.calibration is not None
        robot, cal, dt = self.robot, self.calibration, self.sample_time_s
        x, y = self.centre_mm
        start = (x, y, float(self._rng.uniform(-math.pi, math.pi)))
        plant = Plant(robot, [x / robot.rmin_mm, y / robot.rmin_mm, start[2]], dt,
                      seed=self.seed + index)
        resource, backend = instrument_backend(self.instrument)
        generator = DG822(self.bench.generator_config((hz,)), resource, backend=backend)
        with InstrumentProbe(self.instrument) as probe:
            def pose_at(t: float, k: int) -> NDArray[np.float64]:
                del t
                if k > 0:  # the drive set after frame k-1 moves the robot to frame k
                    on, set_hz = probe.state()
                    plant.step(on, set_hz)
                return plant.pose_mm

            camera = SyntheticSource(RobotRenderer(cal, noise=self.render_noise), pose_at,
                                     dt=dt, seed=self.seed + index)
            return self._execute(hz, camera, generator, cal, log_path, backend, start_mm=start)


def run_sweep(index: SweepIndex, rig: Callable[[int, float, Path], SweepRun | None], *,
              before: Callable[[int, float, int], bool] | None = None,
              after: Callable[[int, SweepRun], bool] | None = None) -> SweepIndex:
    """Drive every frequency of ``index.settings`` in order, each until its estimate
    meets the precision target or for ``max_runs`` runs.

    The index is written first (no runs yet) and after every run.  The sweep stops
    after a run that did not end cleanly (:attr:`SweepRun.clean`), when ``before``
    returns false, when ``after`` returns true, or when the rig skips a run.

    Parameters
    ----------
    index : SweepIndex
        Where the logs go and what is recorded (its folder prepared by
        :func:`prepare_out_dir`).
    rig : callable
        ``rig(n, hz, log_path)`` drives run number n (counted over the whole sweep,
        from 0) at frequency ``hz``: a :class:`BenchRig` or a :class:`TwinRig`.
    before : callable, optional
        ``before(n, hz, run)`` before run number n, the ``run``-th of ``hz`` (the
        operator puts the robot back); false ends the sweep.
    after : callable, optional
        ``after(n, record)`` once run number n is recorded; true ends the sweep.

    Returns
    -------
    SweepIndex
        The same index, with its runs.
    """
    index.write()
    settings = index.settings
    n = 0
    for hz in settings.frequencies_hz:
        for repeat in range(1, settings.max_runs + 1):
            if before is not None and not before(n, hz, repeat):
                log.info("sweep: ended before %g Hz", hz)
                return index
            run = _drive(index, rig, n, hz, repeat)
            if run is None:
                return index
            if (after is not None and after(n, run)) or not run.clean:
                return index
            n += 1
            if run.half_width is None or run.half_width <= settings.precision:
                break
    index.finished = True
    index.write()
    return index


def _drive(index: SweepIndex, rig: Callable[[int, float, Path], SweepRun | None], n: int,
           hz: float, repeat: int) -> SweepRun | None:
    """Run number n, the ``repeat``-th of ``hz``: driven, measured (armed, clean) and
    recorded; None when the rig skipped it."""
    settings = index.settings
    run = rig(n, hz, index.out_dir / settings.log_name(hz, repeat))
    if run is None:
        log.info("sweep: ended before %g Hz was driven", hz)
        return None
    run = replace(run, run=repeat)
    if index.armed and run.clean and settings.precision > 0:
        run = replace(run, half_width=_half_width(index, run))
    index.add(run)
    log.info("sweep: %g Hz run %d %s (%d frames, output %s, half-width %s)", hz, repeat,
             run.reason, run.frames, "OFF" if run.output_off else "NOT CONFIRMED OFF",
             "-" if run.half_width is None else f"{100 * run.half_width:.1f} %")
    return run


def _half_width(index: SweepIndex, run: SweepRun) -> float | None:
    """The relative 95 % half-width of ``run``'s frequency from its runs so far (``run``
    not yet in the index), the noise pooled over every clean run of the sweep as
    :func:`hardware.identify.identify` pools it; None when it does not move or cannot
    be measured."""
    logs = [r.log for r in (*index.runs, run) if r.log and r.clean]
    try:
        response = measure_response(load_logs(index.out_dir / name for name in logs))
        return response[run.frequency_hz].relative_half_width()
    except (OSError, ValueError) as exc:
        log.info("sweep: %g Hz not measured after run %d: %s", run.frequency_hz,
                    run.run, exc)
        return None

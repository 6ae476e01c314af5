"""Digital twin of the bench: simulated robot, rendered camera, simulated DG822.

The robot is a :class:`hybrid.robot.Robot` — the same model the simulator runs,
here moved sample by sample by a :class:`hybrid.plant.Plant` according to what is
set on the *simulated instrument* (read back through a second VISA session on the
pyvisa-sim DG822): with the output ON at a frequency it moves as the robot moves at
that frequency (plus its process noise, drift and kicks, after its latency); with
the output OFF, or at a frequency it does not respond to, it stays put.  A
:class:`~hardware.camera.SyntheticSource` renders it through a calibration, and the
unchanged :class:`~hardware.executor.Executor` closes the loop.  Without a robot
file the twin's robot is :func:`twin_robot`.  The scenarios it rehearses, and the
faults it injects, are in :mod:`hardware.twin_scenarios`.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hardware.calibration import Calibration, scale_calibration
from hardware.camera import SyntheticSource
from hardware.emulator import running_emulator
from hardware.executor import Executor
from hardware.executor_config import ExecutorConfig, RunResult
from hardware.generator import DG822, SIM_RESOURCE, GeneratorConfig, sim_backend
from hardware.guardian import Guardian, start_guardian
from hardware.render import RenderNoise, RobotRenderer, as_discs
from hardware.twin_scenarios import ALL_SCENARIOS, Faults, TwinScenario
from hybrid.controller import Controller
from hybrid.geometry import check_finite
from hybrid.plant import Plant
from hybrid.robot import Disturbance, Kick, Robot, nominal_robot

__all__ = ["InstrumentProbe", "ScenarioResult", "TwinRun", "run_scenario", "run_twin",
           "twin_robot"]


class _FaultySource(SyntheticSource):
    """The synthetic camera with the image faults of :class:`Faults` (frozen, cropped)."""

    def __init__(self, *args: Any, faults: Faults, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.faults = faults
        self._frozen: NDArray[np.uint8] | None = None

    def _read(self) -> tuple[NDArray[np.uint8], float] | None:
        got = super()._read()
        if got is None:
            return None
        image, t = got
        freeze = self.faults.camera_freeze_frame
        if freeze is not None and self._next_id >= freeze:
            if self._frozen is None:
                self._frozen = image
            image = self._frozen
        if self.faults.crop_left_px:
            image = image[:, self.faults.crop_left_px:]
        if self.faults.mirror:
            image = np.ascontiguousarray(image[:, ::-1])
        shift = self.faults.camera_shift
        if shift is not None and self._next_id >= shift[0]:
            image = np.roll(image, (shift[2], shift[1]), axis=(0, 1))
        return image, t


class FaultyResource:
    """Wraps a VISA resource; fails the n-th ``:SOUR1:FREQ`` command once, and OFF
    commands as :attr:`Faults.off_fails` says (``shared`` outlives a reconnect)."""

    def __init__(self, inner: Any, faults: Faults, shared: dict[str, Any]) -> None:
        self._inner = inner
        self._faults = faults
        self._shared = shared
        self._freq_writes = -1  # the set-up's own frequency write is number 0
        self._pending_error = False

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name.startswith("_"):
            object.__setattr__(self, name, value)
        else:
            setattr(self._inner, name, value)

    def write(self, message: str) -> Any:
        from pyvisa import constants, errors

        if message == ":OUTP1 ON":
            self._shared["on"] = True
        timeout = errors.VisaIOError(constants.StatusCode.error_timeout)
        if message == ":OUTP1 OFF" and self._shared["on"] and self._shared["off_fails"] > 0:
            self._shared["off_fails"] -= 1
            raise timeout
        if message.startswith(":SOUR1:FREQ "):
            self._freq_writes += 1
            if self._freq_writes == self._faults.instrument_timeout_on:
                raise timeout
            if self._freq_writes == self._faults.instrument_error_on:
                self._pending_error = True
        return self._inner.write(message)

    def query(self, message: str) -> str:
        if message == ":SYST:ERR?" and self._pending_error:
            self._pending_error = False
            return '-221,"Settings conflict"'
        return str(self._inner.query(message))


class FaultyManager:
    """A resource manager whose resources are :class:`FaultyResource`."""

    def __init__(self, inner: Any, faults: Faults) -> None:
        self._inner = inner
        self._faults = faults
        self._shared: dict[str, Any] = {"on": False, "off_fails": faults.off_fails}

    def open_resource(self, resource_name: str, **kwargs: Any) -> Any:
        return FaultyResource(self._inner.open_resource(resource_name, **kwargs), self._faults,
                              self._shared)


def instrument_backend(instrument: str | None) -> tuple[str, str]:
    """``(resource_name, pyvisa backend)`` of the twin's instrument.

    ``None`` is the in-process simulated DG822 (pyvisa-sim: fast, one process only);
    anything else is the resource of a running :mod:`hardware.emulator`, which every
    process that connects shares (pyvisa-py's ``@py`` backend).
    """
    return (SIM_RESOURCE, sim_backend()) if instrument is None else (instrument, "@py")


#: How long the probe waits for the reply of an interrupted query, ms.
PENDING_REPLY_WAIT_MS = 300


class InstrumentProbe:
    """A second session on the twin's DG822: what is really set on it.

    Parameters
    ----------
    instrument : str, optional
        Resource of a running emulator; the in-process simulated DG822 by default.
    """

    def __init__(self, instrument: str | None = None) -> None:
        self.resource_name, self.backend = instrument_backend(instrument)
        self._res: Any = None
        self._dirty = False

    def __enter__(self) -> InstrumentProbe:
        import pyvisa

        self._res = pyvisa.ResourceManager(self.backend).open_resource(
            self.resource_name, read_termination="\n", write_termination="\n")
        return self

    def __exit__(self, *exc: object) -> None:
        if self._res is not None:
            self._res.close()
            self._res = None

    def state(self) -> tuple[bool, float]:
        """``(output_on, frequency_hz)`` as the instrument reports them."""
        if self._dirty:
            self._dirty = False
            self._drop_pending_reply()
        try:
            on = self._res.query(":OUTP1?").strip().upper() in ("ON", "1")
            hz = float(self._res.query(":SOUR1:FREQ?"))
        except BaseException:
            self._dirty = True
            raise
        return on, hz

    def _drop_pending_reply(self) -> None:
        """Drop the reply of an interrupted query, if it was sent at all.

        A signal may land before the query's write (no reply comes), between its write
        and read (a reply waits) or after its read (nothing waits): wait briefly for a
        reply and drop it, and take a timeout as "there was none".
        """
        import pyvisa

        timeout_ms = self._res.timeout
        self._res.timeout = PENDING_REPLY_WAIT_MS
        try:
            self._res.read()
        except pyvisa.errors.VisaIOError:
            pass
        finally:
            self._res.timeout = timeout_ms


def twin_robot(controller: Controller) -> Robot:
    """The twin's default robot: ``controller``'s nominal robot on exact arcs with
    Gaussian process noise 0.005 (R_min units on x, y; rad on θ; per frame)."""
    return nominal_robot(controller, integrator="exact", noise="gauss", amplitude=0.005,
                         name=f"{controller.name}-twin")


#: A gust of the twin's wind pushes the robot for this long, s: a real gust takes time,
#: and a pose that jumps by a body length within one frame is refused by the executor.
GUST_S = 1.0


def _scenario_robot(robot: Robot, scenario: TwinScenario, unit_mm: float,
                    dt: float) -> Robot:
    """``robot`` with the scenario's wind (given in ``unit_mm`` lengths) added, each
    gust spread evenly over :data:`GUST_S` of samples ``dt`` (s)."""
    if not scenario.winds:
        return robot
    f = unit_mm / robot.rmin_mm
    n = max(1, round(GUST_S / dt))
    winds = tuple(Kick(k.time + i * dt, k.dx * f / n, k.dy * f / n, k.dtheta / n)
                  for k in scenario.winds for i in range(n))
    dist = robot.disturbance
    return robot.replace(disturbance=Disturbance(dist.kicks + winds, dist.drift))


@dataclass(frozen=True)
class TwinRun:
    """One executor run on the twin."""

    result: RunResult
    start: tuple[float, float, float]
    final_true_mm: tuple[float, float, float]
    final_error_mm: float
    max_tracking_error_mm: float
    output_on_after: bool

    def to_dict(self) -> dict[str, Any]:
        """Return the fields as a dictionary."""
        return {"result": self.result.to_dict(), "start": list(self.start),
                "final_true_mm": list(self.final_true_mm),
                "final_error_mm": self.final_error_mm,
                "max_tracking_error_mm": self.max_tracking_error_mm,
                "output_on_after": self.output_on_after}


@dataclass(frozen=True)
class ScenarioResult:
    """All runs of a scenario, and the robot they ran on (``{"path", "content_hash",
    "name"}``)."""

    scenario: str
    runs: tuple[TwinRun, ...]
    robot: dict[str, Any] = field(default_factory=dict)

    @property
    def reached(self) -> bool:
        """Every run reached its destination."""
        return bool(self.runs) and all(r.result.reached for r in self.runs)

    def to_dict(self) -> dict[str, Any]:
        """The summary fields, then the runs."""
        return {
            "scenario": self.scenario,
            "reached": self.reached,
            "time": sum(r.result.time_s for r in self.runs),
            "frames": sum(r.result.frames for r in self.runs),
            "max_tracking_error_mm": max((r.max_tracking_error_mm for r in self.runs),
                                         default=math.nan),
            "reasons": [r.result.reason for r in self.runs],
            "output_on_after": any(r.output_on_after for r in self.runs),
            "robot": dict(self.robot),
            "runs": [r.to_dict() for r in self.runs],
        }


def twin_calibration(scenario: TwinScenario, rmin_mm: float,
                     size: tuple[int, int] = (960, 720)) -> Calibration:
    """A top-down camera whose view holds the scenario's arena."""
    xmin, xmax, ymin, ymax = (b * rmin_mm for b in scenario.bounds())
    scale = max((xmax - xmin) / size[0], (ymax - ymin) / size[1])
    return scale_calibration(scale, size, origin_px=(-xmin / scale, ymax / scale))


def run_twin(controller: Controller, scenario: TwinScenario, start_index: int = 0, *,
             robot: Robot | None = None, seed: int = 0, log_path: str | Path | None = None,
             faults: Faults | None = None, render_noise: RenderNoise | None = None,
             arm: bool = True, lost_timeout_s: float = 1.0, frame_timeout_s: float = 2.0,
             image_size: tuple[int, int] = (960, 720),
             on_frame: Callable[[dict[str, Any]], None] | None = None,
             guardian: Guardian | None = None, instrument: str | None = None) -> TwinRun:
    """Run the unchanged executor on the twin from one start pose of a scenario.

    Parameters
    ----------
    controller : Controller
    scenario : TwinScenario
    start_index : int
        Which of ``scenario.starts``.
    robot : Robot, optional
        The simulated robot (default :func:`twin_robot`); the scenario's wind is added.
    seed : int
        Seeds the robot's process noise and the imaging noise.
    log_path : str or Path, optional
        CSV log of the executor.
    faults : Faults, optional
    render_noise : RenderNoise, optional
    arm : bool
        Arm the (simulated) output.
    lost_timeout_s, frame_timeout_s : float
        Passed to :class:`~hardware.executor_config.ExecutorConfig`.
    image_size : tuple of int
        Synthetic camera resolution ``(width, height)``, px.
    on_frame : callable, optional
        Also called with every logged row.
    guardian : Guardian, optional
        Passed to the executor (heartbeat every frame).
    instrument : str, optional
        Resource of a running :mod:`hardware.emulator` to drive (shared with other
        processes: a guardian, a test); the in-process simulated DG822 by default.
    """
    faults = faults or scenario.faults or Faults()
    r = controller.rmin_mm
    cal = twin_calibration(scenario, r, image_size)
    rng = np.random.default_rng(seed)
    start = check_finite("start", scenario.starts[start_index])
    dt = controller.sample_time
    model = _scenario_robot(twin_robot(controller) if robot is None else robot, scenario, r,
                            dt)
    to_robot = np.array([r / model.rmin_mm, r / model.rmin_mm, 1.0])
    plant = Plant(model, start * to_robot, dt, seed=seed)
    renderer = RobotRenderer(cal, noise=render_noise or RenderNoise(),
                             distractors=as_discs([(x * r, y * r, radius * r, bgr)
                                                   for x, y, radius, bgr in
                                                   scenario.distractors]))
    freqs = tuple(controller.modes[m].frequency_hz for m in controller.mode_names)
    resource_name, backend = instrument_backend(instrument)
    manager: FaultyManager | None = None
    if (faults.instrument_timeout_on is not None or faults.instrument_error_on is not None
            or faults.off_fails):
        import pyvisa

        manager = FaultyManager(pyvisa.ResourceManager(backend), faults)
    generator = DG822(GeneratorConfig(freqs), resource_name, resource_manager=manager,
                      backend=backend)
    errors: list[float] = []
    with InstrumentProbe(instrument) as probe:
        def pose_at(t: float, k: int) -> NDArray[np.float64] | None:
            if faults.camera_stop_frame is not None and k >= faults.camera_stop_frame:
                return None
            if faults.camera_error_frame is not None and k == faults.camera_error_frame:
                raise OSError("simulated camera failure")
            if faults.camera_hang_frame is not None and k == faults.camera_hang_frame:
                time.sleep(faults.hang_s)
            if k > 0:
                on, hz = probe.state()
                stuck = faults.stuck_frame is not None and k >= faults.stuck_frame
                plant.step(on and not stuck, hz)
            return plant.pose_mm

        def occlusion_at(t: float, k: int) -> str | None:
            del t
            if faults.occlude is not None and faults.occlude[0] <= k <= faults.occlude[1]:
                return faults.occlude[2]
            return None

        camera = _FaultySource(renderer, pose_at, dt=dt, seed=rng, occlusion_at=occlusion_at,
                               faults=faults)

        def record(row: dict[str, Any]) -> None:
            truth = camera.truth
            if truth is not None and row["quality"] and not math.isnan(row["raw_x_mm"]):
                errors.append(math.hypot(row["raw_x_mm"] - truth[0], row["raw_y_mm"] - truth[1]))
            if on_frame is not None:
                on_frame(row)

        config = ExecutorConfig(goals_mm=tuple((x * r, y * r) for x, y in scenario.goals),
                                goal_headings=scenario.goal_headings, arm=arm,
                                max_run_time_s=scenario.max_run_time_s,
                                lost_timeout_s=lost_timeout_s, frame_timeout_s=frame_timeout_s)
        executor = Executor(controller, camera, generator, cal, config, log_path=log_path,
                            on_frame=record, guardian=guardian)
        result = executor.run()
        output_on_after, _ = probe.state()
    final = tuple(float(v) for v in plant.pose_mm)
    goal = scenario.goals[-1]
    return TwinRun(result=result, start=tuple(float(v) for v in start),  # type: ignore[arg-type]
                   final_true_mm=final,  # type: ignore[arg-type]
                   final_error_mm=math.hypot(final[0] - goal[0] * r, final[1] - goal[1] * r),
                   max_tracking_error_mm=max(errors, default=math.nan),
                   output_on_after=output_on_after)


def run_scenario(controller: Controller, name: str, *, out_dir: str | Path | None = None,
                 seed: int = 0, emulated: bool = False,
                 on_run_end: Callable[[TwinRun], bool] | None = None,
                 **kwargs: Any) -> ScenarioResult:
    """Run every start pose of a named scenario (stops early on a signal).

    Parameters
    ----------
    controller : Controller
    name : str
        A key of :data:`ALL_SCENARIOS`.
    out_dir : str or Path, optional
        Where the per-run CSV logs go (``<name>_<k>.csv``, and the guardian's record
        ``<name>_<k>.guardian.log``).
    seed : int
        Base seed; run k uses ``seed + k``.
    emulated : bool, optional
        Rehearse the bench as deployed: the DG822 is an :mod:`hardware.emulator`
        process, and each run is watched by a guardian process, as ``deploy --arm``.
    on_run_end : callable, optional
        ``on_run_end(run)`` as soon as a run has ended, before its guardian is
        dismissed; a true return value starts no further run.
    **kwargs
        Passed to :func:`run_twin`.
    """
    if name not in ALL_SCENARIOS:
        raise ValueError(f"scenario must be one of {sorted(ALL_SCENARIOS)}, got {name!r}")
    scenario = ALL_SCENARIOS[name]
    robot = kwargs["robot"] = kwargs.get("robot") or twin_robot(controller)
    runs = []
    with contextlib.ExitStack() as stack:
        if emulated:
            kwargs["instrument"] = stack.enter_context(running_emulator())
        for k in range(len(scenario.starts)):
            path = None if out_dir is None else Path(out_dir) / f"{name}_{k}.csv"
            guardian = None
            if emulated:
                guardian = start_guardian(kwargs["instrument"], "@py",
                                          None if path is None else
                                          path.with_suffix(".guardian.log"))
            run = run_twin(controller, scenario, k, seed=seed + k, log_path=path,
                           guardian=guardian, **kwargs)
            stop = on_run_end is not None and on_run_end(run)
            if guardian is not None:
                guardian.finish(run.result.output_off)
            runs.append(run)
            if stop or run.result.reason in ("SIGINT", "SIGTERM"):
                break
    return ScenarioResult(name, tuple(runs), robot.record())

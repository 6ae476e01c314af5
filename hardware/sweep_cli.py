"""The ``sweep`` command: drive a list of frequencies on the bench or the digital twin,
one logged executor run each, indexed in ``sweep.json`` (see :mod:`hardware.sweep`).

Registered by :func:`hardware.cli.register`; heavy modules are imported when the
command runs.
"""

from __future__ import annotations

import argparse
import functools
import math
import select
import sys
import time
from pathlib import Path
from typing import Any

from hybrid.cli import CommandResult, UsageError, add_command, finishing, signal_received, status

__all__ = ["EXAMPLES", "register"]

EXAMPLES = """
softdubins sweep --twin robot.toml --frequencies 5:95:5 --out sweeps/twin --arm
softdubins sweep --bench bench.toml --camera 0 --calibration cal.toml \\
    --frequencies 10,20,30 --out sweeps/dry
softdubins sweep --bench bench.toml --camera 0 --calibration cal.toml \\
    --frequencies 5:95:5 --dwell 30 --pause 20 --out sweeps/bench --arm --json

Each run is 0.5 s with the output OFF, --dwell s ON at the frequency, 0.5 s OFF (a dry
run without --arm).  An armed sweep drives a frequency again, up to --max-runs runs,
while the speed or yaw rate it moves by is known less precisely than --precision (the
relative half-width of its 95 % interval, from all its runs): a speed's relative error
goes as 1/(speed * sqrt(time driven)), so a slow mode needs more runs.  Before every
run the operator puts the robot back in the middle of the view and presses Enter (or
--pause S waits S seconds); the twin puts it back at the centre itself, with a random
heading.
"""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` sub-command."""
    p = add_command(
        subparsers, "sweep",
        "drive a list of frequencies, one logged run each, on the bench or the digital twin "
        "(a dry run unless --arm)", EXAMPLES, _sweep, runs_hardware=True)
    p.add_argument("--frequencies", required=True, metavar="START:STOP:STEP|F1,F2,...",
                   help="Hz: a range, STOP included (5:95:5), or a list (10,20,30); at most "
                        "200, each > 0 and within the generator's range, none twice")
    p.add_argument("--dwell", type=float, default=20.0, metavar="S",
                   help="time with the output ON in each run, s (default 20)")
    p.add_argument("--precision", type=float, default=0.04, metavar="FRACTION",
                   help="drive a frequency again while its speed or yaw rate has a 95 %% "
                        "interval wider than this fraction either side (default 0.04: "
                        "±4 %%; 0: one run per frequency)")
    p.add_argument("--max-runs", type=int, default=3, metavar="N",
                   help="most runs of one frequency (default 3, at most 20)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for the logs (sweep-<f>Hz.csv, one per frequency) and the "
                        "index sweep.json; a new or empty one unless --force")
    p.add_argument("--force", action="store_true",
                   help="write into a folder that is not empty (logs of the same names are "
                        "overwritten)")
    p.add_argument("--arm", action="store_true",
                   help="drive the output (without it: dry runs, the output never enabled)")
    p.add_argument("--twin", metavar="ROBOT.toml",
                   help="sweep the digital twin with this robot file ('softdubins robot') "
                        "instead of the bench")
    p.add_argument("--seed", type=int, default=0,
                   help="twin: seed of the headings, the motion and the image noise "
                        "(default 0)")
    p.add_argument("--bench", metavar="FILE",
                   help="bench file ('softdubins bench'): generator, drive signal, tracker "
                        "and executor settings (default: bench.toml; with --twin, the "
                        "default settings)")
    p.add_argument("--camera", metavar="SOURCE",
                   help="bench: device index, video file, image folder, URL or "
                        "genicam:FILE.cti")
    p.add_argument("--calibration", metavar="FILE",
                   help="bench: calibration file from 'softdubins calibrate' (default: "
                        "calibration.toml); its image size is the view")
    p.add_argument("--pause", type=float, metavar="S",
                   help="wait S seconds between frequencies instead of asking the operator "
                        "to put the robot back and press Enter")
    p.add_argument("--edge-margin", type=float, default=40.0, metavar="PX",
                   help="stop a frequency early (output OFF) when a tracked foot comes within "
                        "PX pixels of the border of the calibrated image (default 40; 0: "
                        "never)")
    p.add_argument("--max-speed", type=float, default=50.0, metavar="MM_S",
                   help="fastest the robot may move at any frequency, mm/s (default 50): a "
                        "pose that jumps farther (times the bench's jump_speed_factor, plus "
                        "its margins) ends the run; the check that the robot moves as "
                        "controller modes predict does not apply to a sweep")
    p.add_argument("--no-guardian", action="store_true",
                   help="do not start the process that turns the output off if this one is "
                        "killed (kill -9)")


def _number(flag: str, value: float, low: float, high: float, *, low_open: bool = True) -> float:
    inside = (low < value if low_open else low <= value) and value <= high
    if not (math.isfinite(value) and inside):
        bound = ">" if low_open else ">="
        raise UsageError(f"{flag} must be {bound} {low:g} and <= {high:g}, got {value!r}")
    return value


def _settings(args: argparse.Namespace) -> Any:
    from hardware.sweep_plan import SweepSettings, parse_frequencies

    try:
        freqs = parse_frequencies(args.frequencies)
    except ValueError as exc:
        raise UsageError(f"--frequencies {args.frequencies}: {exc}") from None
    if not 1 <= args.max_runs <= 20:
        raise UsageError(f"--max-runs must be 1 to 20, got {args.max_runs}")
    return SweepSettings(freqs, dwell_s=_number("--dwell", args.dwell, 0.0, 3600.0),
                         edge_margin_px=_number("--edge-margin", args.edge_margin, 0.0, 1e4,
                                                low_open=False),
                         max_speed_mm_s=_number("--max-speed", args.max_speed, 0.0, 1e4),
                         precision=_number("--precision", args.precision, 0.0, 1.0,
                                           low_open=False),
                         max_runs=args.max_runs)


def _bench(args: argparse.Namespace, settings: Any) -> Any:
    from hardware.bench import Bench, load_bench

    if args.bench is None and args.twin is not None:
        bench = Bench()
    else:
        path = Path(args.bench or "bench.toml")
        if not path.is_file():
            raise UsageError(f"bench file {str(path)!r} not found (make one with 'softdubins "
                             f"bench --out {path}', then check its generator and amplitude)")
        bench = load_bench(path)
    try:
        bench.generator_config(settings.frequencies_hz)
    except ValueError as exc:
        raise UsageError(f"--frequencies {args.frequencies}: {exc}") from None
    longest = bench.executor_settings().get("max_run_time_s")
    if longest is not None and settings.run_s > longest:
        raise UsageError(f"--dwell {args.dwell:g}: a run lasts {settings.run_s:g} s, longer "
                         f"than the bench's max_run_time_s {longest:g} s")
    return bench


def _check_place(args: argparse.Namespace) -> None:
    """The options of the bench or of the twin, not both."""
    if args.twin is not None:
        for flag, value in (("--camera", args.camera), ("--calibration", args.calibration)):
            if value is not None:
                raise UsageError(f"{flag} is for the bench; --twin renders its own camera")
        return
    if args.camera is None:
        raise UsageError("--camera is needed on the bench (or --twin ROBOT.toml)")
    if args.pause is None and not sys.stdin.isatty():
        raise UsageError("--pause is needed when stdin is not a terminal (no operator can "
                         "press Enter between frequencies)")


def _out_dir(args: argparse.Namespace) -> Path:
    from hardware.sweep_index import prepare_out_dir

    try:
        return prepare_out_dir(args.out, force=args.force)
    except ValueError as exc:
        hint = "" if Path(args.out).is_file() else "; pass --force to write into it"
        raise UsageError(f"--out: {exc}{hint}") from None


def _wait(seconds: float) -> bool:
    """Wait ``seconds`` unless a signal arrives; whether the sweep goes on."""
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0 and signal_received() is None:
        time.sleep(min(0.1, left))
    return signal_received() is None


def _ask_operator(hz: float, run: int) -> bool:
    """Ask the operator to put the robot back; whether the sweep goes on."""
    again = "" if run == 1 else f" again (run {run})"
    status(f"put the robot back in the middle of the view, then press Enter to drive "
           f"{hz:g} Hz{again} (q then Enter ends the sweep)")
    while signal_received() is None:
        if select.select([sys.stdin], [], [], 0.2)[0]:
            line = sys.stdin.readline()
            return bool(line) and line.strip().lower() not in ("q", "quit")
    return False


def _sweep(args: argparse.Namespace) -> CommandResult:
    from hardware.calibration import load_calibration
    from hardware.sweep import run_sweep
    from hardware.sweep_index import SweepIndex, calibration_record

    settings = _settings(args)
    _check_place(args)
    if args.pause is not None:
        _number("--pause", args.pause, 0.0, 3600.0, low_open=False)
    bench = _bench(args, settings)
    robot = calibration = camera = None
    cal_path = None if args.twin is not None else Path(args.calibration or "calibration.toml")
    if cal_path is None:
        from hybrid.robot_file import load_robot

        robot = load_robot(args.twin)
    else:
        from hardware.camera import open_source

        if not cal_path.is_file():
            raise UsageError(f"calibration file {str(cal_path)!r} not found (make one with "
                             "'softdubins calibrate')")
        calibration = load_calibration(cal_path)
        try:
            open_source(args.camera)  # built, not opened: a source of no known kind is refused
        except ValueError as exc:
            raise UsageError(f"--camera: {exc}") from None
        camera = functools.partial(open_source, args.camera)  # a new source per frequency
    out = _out_dir(args)
    ended_by: list[str] = []

    def before(n: int, hz: float, run: int) -> bool:
        if n == 0:
            return signal_received() is None
        if args.pause is not None:
            go = _wait(args.pause)
        elif robot is not None:  # the twin puts its robot back itself
            go = signal_received() is None
        else:
            go = _ask_operator(hz, run)
            if not go and signal_received() is None:
                ended_by.append("operator")
        return go

    def after(n: int, run: Any) -> bool:
        position = settings.frequencies_hz.index(run.frequency_hz) + 1
        status(f"[{position}/{len(settings.frequencies_hz)}] {_run_text(run)}")
        return signal_received() is not None

    def stop_requested() -> bool:
        return signal_received() is not None

    bench_path = args.bench or (None if robot is not None else "bench.toml")
    bench_record = {"path": bench_path, "content_hash": bench.content_hash}
    common = {"armed": args.arm, "bench": bench_record}
    finishing()  # from here on, signals between runs end the sweep without losing it
    if robot is not None:
        from hardware.emulator import running_emulator
        from hardware.sweep import TwinRig

        with running_emulator() as instrument:
            rig = TwinRig(settings, bench, arm=args.arm, guardian=not args.no_guardian,
                          stop_requested=stop_requested, robot=robot, seed=args.seed,
                          instrument=instrument)
            assert rig.calibration is not None
            index = SweepIndex(out, settings, twin=True, robot=robot.record(),
                               calibration=calibration_record(rig.calibration, None),
                               sample_time_s=rig.sample_time_s, seed=args.seed, **common)
            run_sweep(index, rig, before=before, after=after)
    else:
        from hardware.sweep import BenchRig

        assert calibration is not None and camera is not None
        rig_b = BenchRig(settings, bench, arm=args.arm, guardian=not args.no_guardian,
                         stop_requested=stop_requested, calibration=calibration, camera=camera)
        index = SweepIndex(out, settings, twin=False, robot=None,
                           calibration=calibration_record(calibration, cal_path), **common)
        run_sweep(index, rig_b, before=before, after=after)
    return _result(index, signal_received(), bool(ended_by))


def _run_text(run: Any) -> str:
    which = "" if run.run == 1 else f" run {run.run}"
    why = f" ({run.detail})" if run.detail else ""
    width = "" if run.half_width is None else f", ±{100 * run.half_width:.1f} %"
    return (f"{run.frequency_hz:g} Hz{which}: {run.reason}{why}, {run.frames} frames, "
            f"output {'OFF' if run.output_off else 'NOT CONFIRMED OFF'}{width}; {run.log}")


def _result(index: Any, signal_name: str | None, by_operator: bool) -> CommandResult:
    from hardware.deploy_cli import run_exit

    data = index.to_dict()
    data["interrupted"] = signal_name
    runs = index.runs
    where = "twin" if index.twin else "bench"
    driven = len({r.frequency_hz for r in runs})
    head = (f"{'ARMED' if index.armed else 'dry run'} sweep on the {where}: {driven} of "
            f"{len(index.settings.frequencies_hz)} frequencies in {len(runs)} runs"
            f"{' (ended by the operator)' if by_operator else ''}, {index.frames} frames, "
            f"output {'OFF' if index.output_off else 'NOT CONFIRMED OFF'}; index {index.path}")
    text = "\n".join([head, *(f"  {_run_text(r)}" for r in runs)])
    reasons = [r.reason for r in runs] + ([signal_name] if signal_name else [])
    ok = all(r.clean for r in runs) and (index.complete or by_operator)
    return run_exit(data, text, reasons, ok, index.output_off)

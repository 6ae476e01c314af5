"""The executor's commands: ``twin`` (a run on the digital twin), ``runlog`` (its frame
logs), ``deploy`` (a run on the bench) and ``bench`` (the bench file); registered by
:func:`hardware.cli.register`, their handlers import the bench modules when they run."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from hybrid.cli import (
    LAYOUT_CHOICES,
    CommandResult,
    LazyChoices,
    UsageError,
    add_command,
    finishing,
    parse_floats,
    signal_received,
)
from hybrid.robot_cli import add_robot_option, robot_from_args

__all__ = ["register", "run_exit"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Register ``twin``, ``runlog``, ``deploy`` and ``bench``, in this order."""
    for add in (_register_twin, _register_runlog, _register_deploy, _register_bench):
        add(subparsers)


def _register_twin(subparsers: argparse._SubParsersAction) -> None:
    twin = add_command(
        subparsers,
        "twin",
        "run the executor on the digital twin (simulated robot, camera and DG822)",
        """
        softdubins twin --scenario quadrants --json
        softdubins twin --scenario maze --out runs/maze
        softdubins twin --scenario wind --controller tuned.toml --seed 3
        softdubins twin --scenario quadrants --controller tuned.toml --robot slow.toml
        softdubins twin --scenario maze --controller tuned.toml --robot other.toml --any-robot

        A controller tuned for a robot file ('tune --robot') is refused on another robot
        file unless --any-robot.
        """,
        _twin,
        runs_hardware=True,
    )
    twin.add_argument("--scenario", required=True, metavar="NAME",
                      choices=LazyChoices(_scenario_names),
                      help="a scenario: %(choices)s (paper §V: one goal from four headings, "
                           "waypoints, wind gusts; a goal pose for the synthesis layout; "
                           "bench faults: a camera that freezes mid-run, frames cropped 60 "
                           "px, a larger red object beside the path)")
    law = twin.add_mutually_exclusive_group()
    law.add_argument("--controller", metavar="FILE",
                     help="controller file (default: the paper's modes and threshold schedule "
                          "with the 'rsminus' guard layout)")
    law.add_argument("--layout", choices=LAYOUT_CHOICES,
                     help="a layout on the paper's modes instead: %(choices)s")
    twin.add_argument("--out", metavar="DIR", help="write the run logs and a trajectory plot here")
    twin.add_argument("--seed", type=int, default=0, help="seed of the motion and image noise")
    add_robot_option(twin)
    _add_any_robot_option(twin)


def _add_any_robot_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--any-robot", action="store_true",
                        help="run a controller tuned for another robot file than --robot's")


def _scenario_names() -> list[str]:
    from hardware.twin_scenarios import ALL_SCENARIOS

    return list(ALL_SCENARIOS)


def _register_runlog(subparsers: argparse._SubParsersAction) -> None:
    runlog = add_command(
        subparsers,
        "runlog",
        "read executor frame logs (bench or twin): frames, time, goals, modes, columns",
        """
        softdubins runlog out/demo/twin/maze_0.csv
        softdubins runlog out/demo/twin/quadrants_*.csv --columns t,x_mm,y_mm,v --json
        """,
        _runlog,
    )
    runlog.add_argument("logs", nargs="+", metavar="FILE.csv",
                        help="CSV logs written by 'softdubins twin' or 'softdubins deploy'")
    runlog.add_argument("--columns", metavar="NAME,...",
                        help="also give these columns, one value per frame (null: empty cell)")


def _register_deploy(subparsers: argparse._SubParsersAction) -> None:
    dep = add_command(
        subparsers,
        "deploy",
        "run a controller on the real bench (a dry run unless --arm)",
        """
        softdubins deploy --bench bench.toml --controller tuned.toml --camera 0 \
            --calibration cal.toml --goal 300,150
        softdubins deploy --bench bench.toml --controller tuned.toml \
            --camera genicam:/opt/mvs.cti --calibration cal.toml --goal 100,0;300,150 --arm
        softdubins deploy --controller tuned.toml --camera frames --calibration cal.toml \
            --generator sim --goal 100,0 --max-time 30
        softdubins deploy --bench bench.toml --controller tuned.toml --robot bench-robot.toml \
            --camera 0 --calibration cal.toml --goal 300,150 --arm

        A controller tuned for a robot file ('tune --robot') needs that file as --robot
        (the bench robot's), or --any-robot.
        """,
        _deploy,
        runs_hardware=True,
    )
    dep.add_argument("--bench", default="bench.toml", metavar="FILE",
                     help="bench file from 'softdubins bench': generator, drive signal, "
                          "tracker and executor settings (default: bench.toml); the options "
                          "below that it also holds override it only when given")
    dep.add_argument("--controller", required=True, metavar="FILE", help="controller file")
    dep.add_argument("--camera", required=True, metavar="SOURCE",
                     help="device index, video file, image folder, URL or genicam:FILE.cti")
    dep.add_argument("--generator", metavar="RESOURCE",
                     help="VISA resource of the DG822 ('sim' for the simulated instrument); "
                          "default: the bench file's")
    dep.add_argument("--calibration", default="calibration.toml", metavar="FILE",
                     help="calibration file from 'softdubins calibrate' (default: "
                          "calibration.toml)")
    dep.add_argument("--goal", required=True, metavar="X,Y[,PHI][;X,Y[,PHI]...]",
                     help="waypoints then the destination, world mm; PHI: a heading to pass "
                          "or arrive at, rad, world frame (the synthesis layout)")
    dep.add_argument("--arm", action="store_true",
                     help="drive the output (without it: a dry run, output never enabled)")
    dep.add_argument("--amplitude", type=float, help="sine amplitude, Vpp (default: the "
                                                     "bench file's)")
    dep.add_argument("--offset", type=float, help="DC offset, V (default: the bench file's)")
    dep.add_argument("--limit", type=float,
                     help="generator voltage limit, V (default: the bench file's)")
    dep.add_argument("--backend", help="pyvisa backend, '' for the system VISA (default: the "
                                       "bench file's)")
    dep.add_argument("--expected-hash", help="refuse a controller with another content hash")
    dep.add_argument("--robot", metavar="FILE",
                     help="the bench robot's robot file (e.g. from 'softdubins identify'); needed "
                          "when the controller was tuned for a robot file, and must be that "
                          "file")
    _add_any_robot_option(dep)
    dep.add_argument("--max-time", type=float,
                     help="maximum run time, s (default: the bench file's)")
    dep.add_argument("--lost-timeout", type=float,
                     help="end the run when tracking is lost this long, s (default: the "
                          "bench file's)")
    dep.add_argument("--log", metavar="FILE", help="CSV log (default: deploy-<time>.csv)")
    dep.add_argument("--no-guardian", action="store_true",
                     help="do not start the process that turns the output off if this one "
                          "is killed (kill -9)")


def _register_bench(subparsers: argparse._SubParsersAction) -> None:
    bench = add_command(
        subparsers,
        "bench",
        "write a bench file (generator, drive signal, tracker and executor settings) for "
        "'softdubins deploy'",
        """
        softdubins bench --out bench.toml
        softdubins bench --out bench.toml --generator USB0::0x1AB1::0x0643::DG8A123456789::INSTR
        softdubins bench --from bench.toml --out bench.toml --json
        """,
        _bench,
    )
    bench.add_argument("--out", default="bench.toml", metavar="FILE",
                       help="bench file to write (default: bench.toml); an existing file is "
                            "kept unless --force or it is the --from file")
    bench.add_argument("--generator", metavar="RESOURCE",
                       help="VISA resource of the DG822 (default: 'sim', the simulated one, "
                            "or the --from file's)")
    bench.add_argument("--from", dest="source", metavar="FILE",
                       help="start from this bench file, edited by hand: every key is checked "
                            "and the content hash recomputed (the stored one is ignored)")
    bench.add_argument("--force", action="store_true", help="overwrite an existing --out file")


def _bench(args: argparse.Namespace) -> CommandResult:
    from hardware.bench import Bench, bench_from_dict, save_bench
    from hybrid.checks import read_record

    out = Path(args.out)
    same = args.source is not None and out.resolve() == Path(args.source).resolve()
    if out.exists() and not (args.force or same):
        raise UsageError(f"--out {str(out)!r} exists (pass --force to overwrite it)")
    bench = Bench()
    if args.source is not None:
        data = read_record(args.source)
        try:
            bench = bench_from_dict(data, verify_hash=False)
        except ValueError as exc:
            raise ValueError(f"bench file {args.source!r}: {exc}") from None
    if args.generator is not None:
        try:
            bench = bench.replace(resource=args.generator)
        except ValueError as exc:
            raise UsageError(f"--generator: {exc}") from None
    save_bench(bench, out)
    data = {"file": str(out), "content_hash": bench.content_hash, **bench.content()}
    return CommandResult(data, f"wrote {out}: generator {bench.resource}, amplitude "
                               f"{bench.amplitude_vpp:g} Vpp, limit {bench.limit_v:g} V; "
                               f"{bench.content_hash}")


#: Exit codes of runs ended by a signal (128 + signal number).
_SIGNAL_EXIT = {"SIGINT": 130, "SIGTERM": 143}


def run_exit(data: dict[str, Any], text: str, reasons: list[str], reached: bool,
             output_off: bool) -> CommandResult:
    """The result of a bench run: exit 1 with an error line whenever the output is not
    confirmed OFF (whatever else happened), 130/143 for a signal, else 0 if reached."""
    if not output_off:
        return CommandResult(data, text, 1, "the generator output is NOT confirmed OFF: "
                                            "switch the amplifier off by hand")
    for reason in reasons:
        if reason in _SIGNAL_EXIT:
            return CommandResult(data, text, _SIGNAL_EXIT[reason])
    return CommandResult(data, text, 0 if reached else 1)


def _robot_text(name: str, content_hash: str) -> str:
    return f"robot {name!r} ({content_hash})"


def _check_tuned_robot(ctrl: Any, path: str | None, robot: Any, *, any_robot: bool,
                      needed: bool) -> None:
    """Refuse a controller tuned for another robot file than ``robot`` (``--any-robot``
    accepts it).

    Parameters
    ----------
    ctrl : hybrid.controller.Controller
        ``ctrl.robot`` is the robot file it was tuned for (None: anything goes).
    path : str or None
        The controller file, for the message.
    robot : hybrid.robot.Robot or None
        The robot of ``--robot`` (None: not given).
    any_robot : bool
        ``--any-robot``: accept any robot.
    needed : bool
        Whether a controller tuned for a robot file needs ``--robot`` (deploy) or may
        run on its own modes without it (twin).

    Raises
    ------
    UsageError
        Naming both robots (names and content hashes).
    """
    tuned = ctrl.robot
    if tuned is None or any_robot:
        return
    where = f"controller {path!r}" if path else f"controller {ctrl.name!r}"
    wanted = _robot_text(tuned.name, tuned.content_hash)
    if robot is None:
        if needed:
            raise UsageError(f"{where} was tuned for {wanted}: give that robot file with "
                             "--robot, or pass --any-robot")
        return
    if robot.content_hash != tuned.content_hash:
        raise UsageError(f"--robot {robot.source} is {_robot_text(robot.name, robot.content_hash)}"
                         f", but {where} was tuned for {wanted}; pass --any-robot to run it "
                         "anyway")


def _twin(args: argparse.Namespace) -> CommandResult:
    from hardware.executor import load_checked_controller
    from hardware.twin import run_scenario
    from hardware.twin_scenarios import ALL_SCENARIOS
    from hybrid.controller import paper_controller

    ctrl = (paper_controller(layout=args.layout or "rsminus") if args.controller is None
            else load_checked_controller(args.controller))
    robot = robot_from_args(args)
    _check_tuned_robot(ctrl, args.controller, robot, any_robot=args.any_robot, needed=False)
    if ALL_SCENARIOS[args.scenario].goal_headings is not None and ctrl.heading_problem:
        raise UsageError(f"--scenario {args.scenario}: its goal has a heading, which this "
                         f"controller cannot steer to: {ctrl.heading_problem}")
    out = None if args.out is None else Path(args.out)
    def run_ended(run: Any) -> bool:
        finishing()  # a signal from now on waits for the result (and stops the scenario)
        return signal_received() is not None

    result = run_scenario(ctrl, args.scenario, out_dir=out, seed=args.seed, robot=robot,
                          emulated=True, on_run_end=run_ended)
    full = result.to_dict()
    summary = {k: full[k] for k in ("scenario", "reached", "time", "frames",
                                     "max_tracking_error_mm", "robot", "reasons")}
    summary["output_off"] = not full["output_on_after"]
    summary["reason"] = summary["reasons"][-1]  # what ended the scenario's last run
    if out is not None:
        from hardware.figures import plot_runs, save
        from hardware.runlog import read_log

        scenario = ALL_SCENARIOS[args.scenario]
        r = ctrl.rmin_mm
        logs = [run.result.log_path for run in result.runs if run.result.log_path]
        fig = plot_runs([read_log(p) for p in logs], [(x * r, y * r) for x, y in scenario.goals],
                        ctrl.goal_radius * r, title=f"twin: {args.scenario}")
        summary["plot"] = str(save(fig, out / f"{args.scenario}.png"))
    text = (f"{args.scenario}: {'reached' if summary['reached'] else 'NOT reached'} "
            f"({', '.join(summary['reasons'])}); {summary['time']:.1f} s, "
            f"{summary['frames']} frames, max tracking error "
            f"{summary['max_tracking_error_mm']:.3g} mm, output "
            f"{'OFF' if summary['output_off'] else 'ON (!)'}")
    return run_exit(summary, text, summary["reasons"], summary["reached"], summary["output_off"])


def _runlog(args: argparse.Namespace) -> CommandResult:
    import numpy as np

    from hardware.runlog import LOG_COLUMNS, read_log

    wanted = [c.strip() for c in (args.columns or "").split(",") if c.strip()]
    unknown = [c for c in wanted if c not in LOG_COLUMNS]
    if unknown:
        raise UsageError(f"--columns: {', '.join(unknown)} not among {', '.join(LOG_COLUMNS)}")
    entries, lines = [], []
    for path in args.logs:
        log = read_log(path)
        t, modes = log["t"], log["mode"]
        entry: dict[str, Any] = {
            "path": str(path), "frames": log.frames,
            "duration_s": float(t[-1] - t[0]) if log.frames else 0.0,
            "goals_mm": log.goals_mm.tolist(), "last_mode": str(modes[-1]) if log.frames else None,
            "output_on_frames": int(np.nansum(log["output_on"]))}
        if wanted:
            entry["columns"] = {c: [None if isinstance(v, float) and math.isnan(v) else v
                                    for v in log[c].tolist()] for c in wanted}
        entries.append(entry)
        lines.append(f"{path}: {entry['frames']} frames, {entry['duration_s']:.1f} s, "
                     f"{len(entry['goals_mm'])} goal(s), output on in "
                     f"{entry['output_on_frames']} frames, last mode {entry['last_mode']}")
    return CommandResult({"logs": entries}, "\n".join(lines))


def _deploy(args: argparse.Namespace) -> CommandResult:
    import time

    from hardware.calibration import load_calibration
    from hardware.camera import open_source
    from hardware.executor import Executor, load_checked_controller
    from hardware.executor_config import ExecutorConfig
    from hardware.generator import DG822, SIM_RESOURCE, sim_backend
    from hardware.tracker import Tracker

    bench, overridden = _deploy_bench(args)
    ctrl = load_checked_controller(args.controller, args.expected_hash)
    robot = robot_from_args(args)
    _check_tuned_robot(ctrl, args.controller, robot, any_robot=args.any_robot, needed=True)
    goals = [parse_floats(g, name="--goal", counts=(2, 3), angle_index=None)
             for g in args.goal.split(";") if g.strip()]
    if not goals:
        raise UsageError("--goal needs at least one X,Y")
    headings = (tuple(g[2] if len(g) == 3 else math.nan for g in goals)
                if any(len(g) == 3 for g in goals) else None)
    if headings is not None and ctrl.heading_problem:
        raise UsageError(f"--goal: {ctrl.heading_problem}")
    cal_path = Path(args.calibration)
    if not cal_path.is_file():
        raise UsageError(f"calibration file {str(cal_path)!r} not found (make one with "
                         "'softdubins calibrate')")
    calibration = load_calibration(cal_path)
    gen_config = bench.generator_config(tuple(ctrl.modes[m].frequency_hz
                                              for m in ctrl.mode_names))
    backend = sim_backend() if bench.simulated else bench.backend
    generator = DG822(gen_config, SIM_RESOURCE if bench.simulated else bench.resource,
                      backend=backend)
    log_path = Path(args.log or f"deploy-{time.strftime('%Y%m%d-%H%M%S')}.csv")
    config = ExecutorConfig(goals_mm=tuple((g[0], g[1]) for g in goals), goal_headings=headings,
                            arm=args.arm,
                            expected_hash=args.expected_hash, **bench.executor_settings())
    guardian = None
    if args.arm and not args.no_guardian:  # before the executor connects: it must reach
        from hardware.guardian import start_guardian  # the instrument, or nothing is armed

        guardian = start_guardian(generator.resource_name, backend,
                                  log_path.with_suffix(".guardian.log"))
    executor = Executor(ctrl, open_source(args.camera), generator, calibration, config,
                        tracker=Tracker(calibration, bench.tracker_config()),
                        log_path=log_path, guardian=guardian)
    try:
        result = executor.run().to_dict()
        finishing()
    finally:
        if guardian is not None:  # released if OFF was confirmed, else it takes over now
            result_off = guardian.finish(generator.confirmed_off)
    if guardian is not None:
        result["guardian"] = {"record": str(log_path.with_suffix(".guardian.log")),
                              "output_off": result_off}
    result["bench"] = {"path": args.bench, "content_hash": bench.content_hash,
                       "overridden": overridden}
    result["robot"] = {"given": None if robot is None else robot.record(),
                       "tuned_for": None if ctrl.robot is None else ctrl.robot.to_dict(),
                       "any_robot": args.any_robot}
    result["certificate"] = ctrl.certificate_text()
    text = (f"{ctrl.certificate_text()}\n"
            f"{'ARMED' if args.arm else 'dry run'}: {result['reason']}"
            f"{' (' + result['detail'] + ')' if result['detail'] else ''}; "
            f"{result['frames']} frames, {result['time_s']:.1f} s, reached "
            f"{result['reached']}, output {'OFF' if result['output_off'] else 'NOT CONFIRMED OFF'}"
            f"; log {result['log_path']}")
    return run_exit(result, text, [result["reason"]], result["reached"], result["output_off"])


#: deploy options that override a bench file setting, (option, attribute, bench field), in
#: groups checked together (amplitude, offset and limit depend on one another).
_BENCH_FLAGS = ((("--generator", "generator", "resource"), ("--backend", "backend", "backend")),
                (("--amplitude", "amplitude", "amplitude_vpp"), ("--offset", "offset", "offset_v"),
                 ("--limit", "limit", "limit_v")),
                (("--max-time", "max_time", "max_run_time_s"),
                 ("--lost-timeout", "lost_timeout", "lost_timeout_s")))
_EXECUTOR_FLAGS = ("max_run_time_s", "lost_timeout_s")


def _deploy_bench(args: argparse.Namespace) -> tuple[Any, list[str]]:
    """The bench file of ``--bench`` with the options given on the command line applied
    (they override the file); also the names of the overridden settings."""
    from hardware.bench import load_bench

    path = Path(args.bench)
    if not path.is_file():
        raise UsageError(f"bench file {str(path)!r} not found (make one with 'softdubins bench "
                         f"--out {path}', then check its generator and amplitude)")
    bench = load_bench(path)
    overridden = []
    for group in _BENCH_FLAGS:
        given = [(flag, key, getattr(args, attr)) for flag, attr, key in group
                 if getattr(args, attr) is not None]
        if not given:
            continue
        changes: dict[str, Any] = {k: v for _, k, v in given if k not in _EXECUTOR_FLAGS}
        executor = {k: v for _, k, v in given if k in _EXECUTOR_FLAGS}
        try:
            bench = bench.replace(**changes, executor=executor)
        except ValueError as exc:
            flags = " ".join(f"{flag} {value}" for flag, _, value in given)
            raise UsageError(f"{flags}: {exc}") from None
        overridden += [k for _, k, _ in given]
    return bench, overridden

"""Command-line commands of the hardware layer: :func:`register` adds them all (the
executor's from :mod:`hardware.deploy_cli`, the lab's from :mod:`hardware.sweep_cli` and
:mod:`hardware.identify_cli`); ``calibrate`` and ``demo`` are here.  Handlers import
OpenCV and the bench modules when they run, so that ``softdubins`` starts fast;
:func:`register` itself imports nothing heavy.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from hybrid.cli import CommandResult, UsageError, add_command, parse_floats, status

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Register the hardware commands."""
    cal = add_command(
        subparsers,
        "calibrate",
        "make a camera calibration file (pixel -> world mm homography) from reference points",
        """
        softdubins calibrate --image floor.png --out cal.toml \\
            --points "102,1890,0,0;2310,1902,400,0;2298,160,400,320;118,150,0,320"
        softdubins calibrate --image floor.png --points refs.csv --out cal.json \\
            --intrinsics 2400,2400,1224,1024 --dist -0.12,0.05,0,0 --json

        Use six or more references spread over the whole image: each is then checked by
        its leave-one-out error (the map fitted to the others), which is printed; four are
        always fitted exactly and cannot be checked.  Degenerate or mistaken references
        (too close, nearly collinear, twisted, mirrored, implausible scale) are refused.
        """,
        _calibrate,
    )
    cal.add_argument("--image", required=True, help="an image of the floor from the camera")
    cal.add_argument("--points", required=True, metavar="U,V,X,Y;...|FILE.csv",
                     help="at least 4 references (six or more recommended): pixel (u right, "
                          "v down) and world mm (x right, y up), inline or as a CSV file of "
                          "u,v,x,y rows; messages number them from 1 in this order (a CSV "
                          "header line not counted)")
    cal.add_argument("--out", required=True, help="calibration file to write (.toml or .json)")
    cal.add_argument("--intrinsics", metavar="FX,FY,CX,CY",
                     help="pinhole intrinsics for lens undistortion, px")
    cal.add_argument("--dist", metavar="K1,K2,P1,P2[,K3]",
                     help="OpenCV distortion coefficients (with --intrinsics)")
    cal.add_argument("--max-residual", type=float, default=5.0,
                     help="refuse the fit if a reference is off by more than this, mm")
    cal.add_argument("--max-loo", type=float, metavar="MM",
                     help="refuse the fit if a reference is off by more than this from the "
                          "map fitted to the others (leave-one-out), mm (default: twice "
                          "--max-residual)")
    cal.add_argument("--min-separation", type=float, default=5.0, metavar="MM",
                     help="refuse two references closer than this in the world, mm "
                          "(default: 5)")
    cal.add_argument("--mm-per-px", default="0.01,50", metavar="MIN,MAX",
                     help="plausible scale anywhere in the image, mm/px (default: 0.01,50)")
    cal.add_argument("--max-noise-gain", type=float, default=20.0,
                     help="refuse references so poorly spread that an error at them grows "
                          "more than this many times somewhere in the image (default: 20)")
    from hardware import deploy_cli, identify_cli, sweep_cli  # light: their work is lazy

    deploy_cli.register(subparsers)  # twin, runlog, deploy, bench
    _register_demo(subparsers)
    sweep_cli.register(subparsers)
    identify_cli.register(subparsers)


def _register_demo(subparsers: argparse._SubParsersAction) -> None:
    demo = add_command(
        subparsers,
        "demo",
        "the whole workflow in one folder: plan, verify, stability, tune, export, digital "
        "twin, then a new robot on the twin swept, identified and tuned for",
        """
        softdubins demo --out out/demo
        softdubins demo --quick --out /tmp/demo --json
        """,
        _demo,
    )
    demo.add_argument("--out", default="demo", metavar="DIR",
                      help="folder for the report, figures, controller file and logs "
                           "(default: demo); must be new, empty or an earlier demo's")
    demo.add_argument("--quick", action="store_true",
                      help="smaller studies and a four-frequency lab sweep (about 9 min "
                           "on a busy 2-core machine)")


def _demo(args: argparse.Namespace) -> CommandResult:
    import sys

    from hardware.demo import check_out_dir, run_demo

    try:
        check_out_dir(args.out)
    except ValueError as exc:
        raise UsageError(f"--out: {exc}") from None
    status(f"softdubins demo: writing {args.out}{' (quick)' if args.quick else ''}; each step "
           "is a softdubins command, its output in logs/")

    def announce(index: int, total: int, step: Any) -> None:
        if sys.stderr.isatty():
            status(f"[{index}/{total}] {step.name:<15} running ...", end="\r")

    def progress(index: int, total: int, res: Any, elapsed: float) -> None:
        status(f"[{index}/{total}] {res.step.name:<15} {res.status:<16} {res.seconds:7.1f} s   "
               f"(total {elapsed:6.1f} s)" + (f"  {res.error}" if res.error else ""))

    result = run_demo(args.out, quick=args.quick, announce=announce, progress=progress)
    summary = result.to_dict()
    failed = [s["name"] for s in summary["steps"] if s["status"] != "ok"]
    text = (f"{'all steps ok' if not failed else 'FAILED: ' + ', '.join(failed)}; "
            f"{result.seconds:.0f} s; report {result.report_md}")
    data = {k: v for k, v in summary.items() if k != "steps"} | {
        "steps": [{k: s[k] for k in ("name", "status", "seconds", "command")}
                  for s in summary["steps"]]}
    if any(s["exit_code"] == 130 for s in summary["steps"]):
        return CommandResult(data, text, 130)
    return CommandResult(data, text, 0 if result.ok else 1)


def _reference_points(spec: str) -> list[list[float]]:
    path = Path(spec)
    if path.suffix == ".csv":
        if not path.is_file():
            raise UsageError(f"--points file {spec!r} does not exist")
        rows = [line.strip() for line in path.read_text(encoding="utf-8").splitlines()]
        rows = [r for r in rows if r and not r.startswith("#")]
        if rows and not rows[0][0].lstrip("+-").replace(".", "", 1)[:1].isdigit():
            rows = rows[1:]  # a header line
    else:
        rows = [r for r in spec.split(";") if r.strip()]
    points = [parse_floats(r, name="--points", counts=(4,), angle_index=None) for r in rows]
    if len(points) < 4:
        raise UsageError(f"--points needs at least 4 references (six or more recommended), "
                         f"got {len(points)}")
    return points


def _calibrate(args: argparse.Namespace) -> CommandResult:
    import cv2
    import numpy as np

    from hardware.calibration import save_calibration
    from hardware.calibration_checks import CalibrationError, CalibrationLimits
    from hardware.calibration_fit import fit_calibration_report

    points = np.array(_reference_points(args.points))
    image = cv2.imread(args.image, cv2.IMREAD_COLOR)
    if image is None:
        raise OSError(f"cannot read image {args.image!r}")
    size = (int(image.shape[1]), int(image.shape[0]))
    px, world = points[:, :2], points[:, 2:]
    outside = np.flatnonzero(np.any(px < 0, axis=1) | (px[:, 0] >= size[0])
                             | (px[:, 1] >= size[1]))
    if outside.size:
        raise UsageError(f"--points: reference {outside[0] + 1} at pixel "
                         f"({px[outside[0], 0]:g}, {px[outside[0], 1]:g}) lies outside the "
                         f"{size[0]}x{size[1]} image ({outside.size} of {len(px)} do)")
    k = dist = None
    if (args.intrinsics is None) != (args.dist is None):
        raise UsageError("--intrinsics and --dist go together")
    if args.intrinsics is not None:
        fx, fy, cx, cy = parse_floats(args.intrinsics, name="--intrinsics", counts=(4,),
                                      angle_index=None)
        k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        dist = np.array(parse_floats(args.dist, name="--dist", counts=(4, 5, 8),
                                     angle_index=None))
    for flag, value in (("--max-residual", args.max_residual), ("--max-loo", args.max_loo)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise UsageError(f"{flag} must be > 0, got {value!r}")
    if not (math.isfinite(args.max_noise_gain) and args.max_noise_gain >= 1):
        raise UsageError(f"--max-noise-gain must be >= 1, got {args.max_noise_gain!r}")
    if not (math.isfinite(args.min_separation) and args.min_separation >= 0):
        raise UsageError(f"--min-separation must be >= 0, got {args.min_separation!r}")
    low, high = parse_floats(args.mm_per_px, name="--mm-per-px", counts=(2,), angle_index=None)
    if not 0 < low < high:
        raise UsageError(f"--mm-per-px needs 0 < MIN < MAX, got {args.mm_per_px!r}")
    try:
        limits = CalibrationLimits(min_separation_mm=args.min_separation,
                                   mm_per_px_range=(low, high), max_loo_mm=args.max_loo,
                                   max_noise_gain=args.max_noise_gain)
        report = fit_calibration_report(px, world, size, camera_matrix=k, dist_coeffs=dist,
                                        max_residual_mm=args.max_residual, limits=limits)
    except CalibrationError as exc:  # the references are refused: a usage error, exit 2
        raise UsageError(str(exc)) from None
    cal = report.calibration
    out = save_calibration(cal, args.out, reference={"image": str(args.image),
                                                     "points_u_v_x_y": points.tolist()})
    result: dict[str, Any] = {"file": str(out), "image_size": list(size), **report.to_dict(),
                              "mm_per_pixel": cal.mm_per_pixel(), "undistortion": k is not None}
    loo = report.leave_one_out_mm
    checked = (f", max leave-one-out error {result['max_leave_one_out_mm']:.3g} mm (reference "
               f"{int(np.nanargmax(loo)) + 1})" if np.isfinite(loo).any() else "")
    text = (f"wrote {out}: {len(points)} references, max residual "
            f"{result['max_residual_mm']:.3g} mm{checked}, {result['mm_per_pixel']:.4g} mm/px "
            f"at the image centre, noise gain {report.noise_gain:.3g}")
    notes = list(report.warnings)
    if len(points) < 6 and not notes:
        notes.append("six or more references, spread over the image, are recommended")
    text += "".join(f"\nwarning: {note}" for note in notes)
    return CommandResult(result, text)

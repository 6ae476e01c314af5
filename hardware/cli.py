"""Command-line commands of the hardware layer: ``calibrate``.

Handlers import OpenCV and the bench modules when they run, so that ``softdubins``
starts fast; :func:`register` itself imports nothing heavy.
"""

from __future__ import annotations

import argparse
import math
import textwrap
from pathlib import Path
from typing import Any

from hybrid.cli import UsageError, add_json_flag, emit, parse_floats

__all__ = ["register"]


def _add(subparsers: argparse._SubParsersAction, name: str, help_text: str,
         examples: str) -> argparse.ArgumentParser:
    return subparsers.add_parser(
        name,
        help=help_text,
        description=help_text,
        epilog="examples:\n" + textwrap.indent(textwrap.dedent(examples).strip(), "  "),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Register the hardware commands."""
    cal = _add(
        subparsers,
        "calibrate",
        "make a camera calibration file (pixel -> world mm homography) from reference points",
        """
        softdubins calibrate --image floor.png --out cal.toml \\
            --points "102,1890,0,0;2310,1902,400,0;2298,160,400,320;118,150,0,320"
        softdubins calibrate --image floor.png --points refs.csv --out cal.json \\
            --intrinsics 2400,2400,1224,1024 --dist -0.12,0.05,0,0 --json
        """,
    )
    cal.add_argument("--image", required=True, help="an image of the floor from the camera")
    cal.add_argument("--points", required=True, metavar="U,V,X,Y;...|FILE.csv",
                     help="at least 4 references: pixel (u right, v down) and world mm "
                          "(x right, y up), inline or as a CSV file of u,v,x,y rows")
    cal.add_argument("--out", required=True, help="calibration file to write (.toml or .json)")
    cal.add_argument("--intrinsics", metavar="FX,FY,CX,CY",
                     help="pinhole intrinsics for lens undistortion, px")
    cal.add_argument("--dist", metavar="K1,K2,P1,P2[,K3]",
                     help="OpenCV distortion coefficients (with --intrinsics)")
    cal.add_argument("--max-residual", type=float, default=5.0,
                     help="refuse the fit if a reference is off by more than this, mm")
    add_json_flag(cal)
    cal.set_defaults(func=_calibrate)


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
        raise UsageError(f"--points needs at least 4 references, got {len(points)}")
    return points


def _calibrate(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from hardware.calibration import fit_calibration, save_calibration

    points = np.array(_reference_points(args.points))
    image = cv2.imread(args.image, cv2.IMREAD_COLOR)
    if image is None:
        raise OSError(f"cannot read image {args.image!r}")
    size = (int(image.shape[1]), int(image.shape[0]))
    px, world = points[:, :2], points[:, 2:]
    if np.any(px < 0) or np.any(px[:, 0] >= size[0]) or np.any(px[:, 1] >= size[1]):
        raise ValueError(f"reference pixels lie outside the {size[0]}x{size[1]} image")
    k = dist = None
    if (args.intrinsics is None) != (args.dist is None):
        raise UsageError("--intrinsics and --dist go together")
    if args.intrinsics is not None:
        fx, fy, cx, cy = parse_floats(args.intrinsics, name="--intrinsics", counts=(4,),
                                      angle_index=None)
        k = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        dist = np.array(parse_floats(args.dist, name="--dist", counts=(4, 5, 8),
                                     angle_index=None))
    if not (math.isfinite(args.max_residual) and args.max_residual > 0):
        raise UsageError(f"--max-residual must be > 0, got {args.max_residual!r}")
    cal = fit_calibration(px, world, size, camera_matrix=k, dist_coeffs=dist,
                          max_residual_mm=args.max_residual)
    residuals = np.linalg.norm(cal.pixel_to_world(px) - world, axis=-1)
    out = save_calibration(cal, args.out, reference={"image": str(args.image),
                                                     "points_u_v_x_y": points.tolist()})
    result: dict[str, Any] = {
        "file": str(out),
        "image_size": list(size),
        "references": len(points),
        "max_residual_mm": float(residuals.max()),
        "mm_per_pixel": cal.mm_per_pixel(),
        "undistortion": k is not None,
    }
    text = (f"wrote {out}: {len(points)} references, max residual "
            f"{result['max_residual_mm']:.3g} mm, {result['mm_per_pixel']:.4g} mm/px at the "
            f"image centre")
    emit(result, args.json, text)
    return 0

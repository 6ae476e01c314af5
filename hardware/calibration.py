"""Camera calibration: image pixels ↔ world millimetres (paper §IV-A).

The image frame has its origin at the top-left pixel, u to the right and v **down**.
The world frame (DESIGN.md) has x to the right, y **up** and headings counter-
clockwise.  This module is the only place where the two meet: a planar homography
``H`` maps undistorted pixels ``(u, v)`` to world millimetres ``(x, y)``, so every
consumer downstream (tracker, executor, controller) sees the world frame only.

A calibration is fitted from at least four reference points whose pixel and world
coordinates are known (``cv2.findHomography``), optionally after undistorting the
pixels with a pinhole camera matrix and distortion coefficients.  It is saved as a
JSON or TOML file and validated when loaded.

A fit is only as good as its references, and four references are always fitted
exactly, so a small residual proves nothing.  :func:`fit_calibration_report` therefore
refuses (:class:`CalibrationError`, one line naming the references by their 1-based
number) references that are repeated or too close, nearly collinear, poorly spread over
the image, twisted (the map folds: two world points swapped), mirrored (the world x or
y axis flipped, or u and v swapped: a camera looking down, with v down and y up, has a
*negative* Jacobian determinant everywhere in the image), of implausible or strongly
varying scale (world coordinates in metres), or inconsistent with each other
(leave-one-out errors).  Six or more references, spread over the whole image, are
recommended: only then do the leave-one-out errors check every reference.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_number, check_table
from hybrid.geometry import check_finite, check_positive

__all__ = [
    "FORMAT_VERSION",
    "MIN_FLATNESS",
    "Calibration",
    "CalibrationError",
    "CalibrationLimits",
    "CalibrationReport",
    "fit_calibration",
    "fit_calibration_report",
    "load_calibration",
    "noise_gains",
    "normalise_pose",
    "save_calibration",
    "scale_calibration",
]

#: Version written into calibration files; files of another version are refused.
FORMAT_VERSION = 1

_FloatArray = NDArray[np.float64]

_LOG = logging.getLogger(__name__)

#: A reference set is refused as nearly collinear when all but one of its references
#: (three of four) lie within this fraction of their largest separation from the line
#: through the two farthest apart (2 %: 4 mm off a 200 mm line).  A homography needs four
#: references with no three on a line; the quantitative test is ``max_noise_gain``.
MIN_FLATNESS = 0.02


def _matrix(name: str, value: ArrayLike, shape: tuple[int, ...]) -> _FloatArray:
    arr = check_finite(name, value)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


def _numbers(name: str, value: Any) -> _FloatArray:
    """A file's nested list of numbers as a float array (not strings, not booleans, not
    ragged), or a ValueError naming ``name``."""
    def leaves(v: Any) -> Iterator[Any]:
        if isinstance(v, list | tuple):
            for item in v:
                yield from leaves(item)
        else:
            yield v

    for leaf in leaves(value):
        if isinstance(leaf, bool) or not isinstance(leaf, int | float):
            raise ValueError(f"{name} must hold numbers only, got {leaf!r}")
    try:
        arr = np.array(value, dtype=np.float64)
    except ValueError:
        raise ValueError(f"{name} must be a regular array of numbers (rows of equal "
                         f"length), got {value!r}") from None
    return check_finite(name, arr)


def _points(name: str, value: ArrayLike) -> _FloatArray:
    arr = check_finite(name, value)
    if arr.ndim < 1 or arr.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (..., 2), got {arr.shape}")
    return arr


def _apply(h: _FloatArray, points: _FloatArray) -> _FloatArray:
    flat = points.reshape(-1, 2)
    homog = np.column_stack([flat, np.ones(len(flat))]) @ h.T
    if np.any(np.abs(homog[:, 2]) < 1e-12):
        raise ValueError("point maps to infinity (on the horizon line of the homography)")
    return (homog[:, :2] / homog[:, 2:3]).reshape(points.shape)


def _depth(h: _FloatArray, points: _FloatArray) -> _FloatArray:
    """``w = h31 u + h32 v + h33`` at each point: zero on the horizon line of ``h``."""
    return np.asarray(points @ h[2, :2] + h[2, 2], dtype=np.float64)


def _homography_jacobian(h: _FloatArray, points: _FloatArray) -> _FloatArray:
    """``d(x, y)/d(u, v)`` of ``h`` at ``points`` (..., 2): shape (..., 2, 2)."""
    w = _depth(h, points)[..., None]
    xy = _apply(h, points)
    rows = [(h[i, :2] - xy[..., i:i + 1] * h[2, :2]) / w for i in (0, 1)]
    return np.stack(rows, axis=-2)


@dataclass(frozen=True)
class Calibration:
    """A planar pixel → world map.

    Parameters
    ----------
    homography : array_like, shape (3, 3)
        Maps undistorted pixel coordinates (u right, v down, px) to world
        coordinates (x right, y up, mm).  Must be invertible.
    image_size : tuple of int
        ``(width, height)`` of the images it applies to, px.
    camera_matrix : array_like, shape (3, 3), optional
        Pinhole intrinsics for lens undistortion (px).  ``None``: no undistortion.
    dist_coeffs : array_like, shape (k,), optional
        OpenCV distortion coefficients (k in 4, 5, 8, 12, 14), with ``camera_matrix``.
    """

    homography: _FloatArray
    image_size: tuple[int, int]
    camera_matrix: _FloatArray | None = None
    dist_coeffs: _FloatArray | None = None

    # the constructor validates and converts every field in __post_init__

    def __post_init__(self) -> None:
        h = _matrix("homography", self.homography, (3, 3))
        scale = float(np.abs(h).max())
        if scale == 0.0 or abs(np.linalg.det(h / scale)) < 1e-12:  # scaled: no overflow
            raise ValueError("homography must be invertible")
        object.__setattr__(self, "homography", h / h[2, 2] if h[2, 2] != 0 else h)
        size = tuple(self.image_size)
        if len(size) != 2 or not all(isinstance(s, int | np.integer) and s > 0 for s in size):
            raise ValueError(f"image_size must be two positive ints (width, height), got {size!r}")
        object.__setattr__(self, "image_size", (int(size[0]), int(size[1])))
        if (self.camera_matrix is None) != (self.dist_coeffs is None):
            raise ValueError("camera_matrix and dist_coeffs must be given together")
        if self.camera_matrix is not None and self.dist_coeffs is not None:
            object.__setattr__(self, "camera_matrix",
                               _matrix("camera_matrix", self.camera_matrix, (3, 3)))
            dist = check_finite("dist_coeffs", self.dist_coeffs).ravel()
            if dist.size not in (4, 5, 8, 12, 14):
                raise ValueError(f"dist_coeffs must have 4, 5, 8, 12 or 14 values, got {dist.size}")
            object.__setattr__(self, "dist_coeffs", dist)

    @property
    def inverse(self) -> _FloatArray:
        """The world (mm) → undistorted pixel homography."""
        return np.asarray(np.linalg.inv(self.homography), dtype=np.float64)

    def undistort(self, pixels: ArrayLike) -> _FloatArray:
        """Remove lens distortion from pixel coordinates (identity without intrinsics).

        Parameters
        ----------
        pixels : array_like, shape (..., 2)
            Raw image coordinates (u right, v down), px.
        """
        pts = _points("pixels", pixels)
        if self.camera_matrix is None:
            return pts
        import cv2

        flat = pts.reshape(-1, 1, 2).astype(np.float64)
        out = cv2.undistortPoints(flat, self.camera_matrix, self.dist_coeffs, P=self.camera_matrix)
        return np.asarray(out, dtype=np.float64).reshape(pts.shape)

    def pixel_to_world(self, pixels: ArrayLike) -> _FloatArray:
        """Map raw pixel coordinates to world millimetres.

        Parameters
        ----------
        pixels : array_like, shape (..., 2)
            Image coordinates (u right, v down), px.

        Returns
        -------
        numpy.ndarray, shape (..., 2)
            World coordinates (x right, y up), mm.
        """
        return _apply(self.homography, self.undistort(pixels))

    def world_to_pixel(self, world_mm: ArrayLike) -> _FloatArray:
        """Map world millimetres to undistorted pixel coordinates.

        Parameters
        ----------
        world_mm : array_like, shape (..., 2)
            World coordinates (x right, y up), mm.

        Returns
        -------
        numpy.ndarray, shape (..., 2)
            Undistorted image coordinates (u right, v down), px.
        """
        return _apply(self.inverse, _points("world_mm", world_mm))

    def mm_per_pixel(self, pixel: ArrayLike | None = None) -> float:
        """Local scale near a pixel (the image centre by default), mm per px."""
        if pixel is None:
            pixel = (self.image_size[0] / 2.0, self.image_size[1] / 2.0)
        p = _points("pixel", pixel).reshape(2)
        w = self.pixel_to_world(np.array([p, p + np.array([1.0, 0.0]), p + np.array([0.0, 1.0])]))
        return float(math.sqrt(abs(np.linalg.det(np.column_stack([w[1] - w[0], w[2] - w[0]])))))

    def jacobian(self, pixels: ArrayLike) -> _FloatArray:
        """The local linear part of the pixel → world map, ``d(x, y)/d(u, v)``.

        Parameters
        ----------
        pixels : array_like, shape (..., 2)
            Raw image coordinates (u right, v down), px.

        Returns
        -------
        numpy.ndarray, shape (..., 2, 2)
            ``[[dx/du, dx/dv], [dy/du, dy/dv]]``, mm per px (world x right, y up).  With
            intrinsics it includes the undistortion (central differences of ±0.5 px).
        """
        pts = _points("pixels", pixels)
        jac = _homography_jacobian(self.homography, self.undistort(pts))
        if self.camera_matrix is None:
            return jac
        step = 0.5
        cols = [(self.undistort(pts + d) - self.undistort(pts - d)) / (2 * step)
                for d in (np.array([step, 0.0]), np.array([0.0, step]))]
        return np.asarray(jac @ np.stack(cols, axis=-1), dtype=np.float64)

    def jacobian_det(self, pixels: ArrayLike) -> _FloatArray:
        """Determinant of :meth:`jacobian`, mm² per px², shape (...,).

        Negative for a camera looking down at the floor (image v down, world y up); a
        positive value means a mirrored world axis or swapped u and v.
        """
        return np.asarray(np.linalg.det(self.jacobian(pixels)), dtype=np.float64)

    @property
    def orientation_sign(self) -> int:
        """Sign of the Jacobian determinant at the image centre: -1 for a downward camera.

        :func:`fit_calibration` only accepts maps whose horizon line stays outside the
        image, so the sign is the same at every pixel; +1 means a mirrored map (the world
        x or y axis flipped, or u and v swapped).
        """
        centre = np.array([self.image_size[0] / 2.0, self.image_size[1] / 2.0])
        return -1 if float(self.jacobian_det(centre)) < 0 else 1

    def to_dict(self) -> dict[str, Any]:
        """Return the calibration as a JSON/TOML-ready dictionary."""
        out: dict[str, Any] = {
            "format_version": FORMAT_VERSION,
            "kind": "softdubins-calibration",
            "image_size": list(self.image_size),
            "homography": self.homography.tolist(),
        }
        if self.camera_matrix is not None and self.dist_coeffs is not None:
            out["camera_matrix"] = self.camera_matrix.tolist()
            out["dist_coeffs"] = self.dist_coeffs.tolist()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Calibration:
        """Build and validate a calibration from :meth:`to_dict` output.

        Raises
        ------
        ValueError
            Anything that is not a calibration of this format, naming the key.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"calibration data must be a table, got {type(data).__name__}")
        if data.get("kind") != "softdubins-calibration":
            raise ValueError(f"not a calibration file (kind={data.get('kind')!r})")
        if type(data.get("format_version")) is not int \
                or data.get("format_version") != FORMAT_VERSION:
            version = data.get("format_version")
            raise ValueError(f"unsupported calibration format_version {version!r}")
        check_table("calibration", data, ("format_version", "kind", "image_size", "homography",
                                          "camera_matrix", "dist_coeffs", "reference"),
                    required=("image_size", "homography"))
        size = data["image_size"]
        if not isinstance(size, list | tuple) or len(size) != 2 or not all(
                isinstance(s, int) and not isinstance(s, bool) for s in size):
            raise ValueError(f"image_size must be two integers, got {size!r}")
        def optional(key: str) -> _FloatArray | None:
            return None if key not in data else _numbers(key, data[key])

        return cls(
            homography=_numbers("homography", data["homography"]),
            image_size=(int(size[0]), int(size[1])),
            camera_matrix=optional("camera_matrix"),
            dist_coeffs=optional("dist_coeffs"),
        )


class CalibrationError(ValueError):
    """Reference points that cannot give a trustworthy calibration.

    The message is one line naming the problem, the references concerned (numbered from
    1 in the order given) and the offending values.
    """


@dataclass(frozen=True)
class CalibrationLimits:
    """Thresholds of the refusals of :func:`fit_calibration_report`.

    Parameters
    ----------
    min_separation_mm : float, optional
        Two references closer than this in the world are refused, mm.  Default 5 mm: a
        floor mark is placed and measured to about 1 mm, so a closer pair fixes the
        direction between them no better than ±11°; it is almost always a repeated or
        mistyped row.  0 disables the test.
    min_separation_px : float, optional
        The same in the image, px.  Default 5 px, five times the error of marking a
        reference by hand.
    mm_per_px_range : tuple of float, optional
        ``(low, high)``: plausible local scales anywhere in the image, mm per px.  Default
        ``(0.01, 50)``, from a macro lens at 10 µm/px to a 100 m field on 2000 px; world
        coordinates typed in metres give a thousandth of the true scale.
    max_scale_ratio : float, optional
        Largest ratio of the largest to the smallest local scale (singular values of the
        Jacobian) over the image and the references: strong anisotropy or a strongly
        varying scale.  Default 4: a camera looking down is nearly affine, and 4 still
        allows rays some 60° off the vertical.
    max_noise_gain : float, optional
        Largest error of the fitted map anywhere in the image per unit of error at the
        references (first-order propagation through the least-squares fit, see
        :func:`fit_calibration_report`).  Default 20: well-spread references give 2–8,
        four references spanning a fifth of the image width about 26, a fourth reference
        10 mm off a 200 mm line through two others about 90.
    max_loo_mm : float or None, optional
        Largest leave-one-out error, mm (more than four references).  None (default):
        twice ``max_residual_mm``, 10 mm with its default.  A reference is not fitted to
        itself when left out, so its leave-one-out error exceeds its residual; twice the
        residual bound still catches a reference that is off by a finger's width.
    max_loo_gain : float, optional
        A reference is checked by its leave-one-out error only where the other
        references predict it with a noise gain of at most this (default 5).  Beyond it
        the error mostly measures how weakly the others constrain the map there: with
        four corners, the centre and one more point, the map fitted without a corner
        amplifies errors some 40 times at that corner, so the leave-one-out error would
        blame the corner for an error elsewhere, or refuse sound references for
        ordinary noise.  Grids of 3 × 2 or more give 0.4–3.
    """

    min_separation_mm: float = 5.0
    min_separation_px: float = 5.0
    mm_per_px_range: tuple[float, float] = (0.01, 50.0)
    max_scale_ratio: float = 4.0
    max_noise_gain: float = 20.0
    max_loo_mm: float | None = None
    max_loo_gain: float = 5.0

    def __post_init__(self) -> None:
        for name in ("min_separation_mm", "min_separation_px"):
            check_number(name, getattr(self, name), (0.0, math.inf))
        span = self.mm_per_px_range
        if not isinstance(span, Sequence) or len(span) != 2:
            raise ValueError(f"mm_per_px_range must be (low, high) in mm/px, got {span!r}")
        low = check_number("mm_per_px_range[0]", span[0], (0.0, math.inf), low_open=True)
        high = check_number("mm_per_px_range[1]", span[1], (low, math.inf), low_open=True)
        object.__setattr__(self, "mm_per_px_range", (low, high))
        check_number("max_scale_ratio", self.max_scale_ratio, (1.0, math.inf))
        check_number("max_noise_gain", self.max_noise_gain, (1.0, math.inf))
        if self.max_loo_mm is not None:
            check_number("max_loo_mm", self.max_loo_mm, (0.0, math.inf), low_open=True)
        check_number("max_loo_gain", self.max_loo_gain, (1.0, math.inf))


@dataclass(frozen=True)
class CalibrationReport:
    """A fitted calibration and the evidence that it can be trusted.

    Attributes
    ----------
    calibration : Calibration
        The fitted map.
    residuals_mm : numpy.ndarray, shape (n,)
        Distance of each mapped reference from its world position, mm.
    leave_one_out_mm : numpy.ndarray, shape (n,)
        For each reference, the distance between its world position and where the map
        fitted to the *other* references puts it, mm; NaN where it cannot be measured
        (exactly four references, or the others are nearly collinear).
    leave_one_out_gain : numpy.ndarray, shape (n,)
        Noise gain of the map fitted to the others at each reference (NaN where not
        measured): the leave-one-out error checks a reference only where this is at most
        ``max_loo_gain`` (:attr:`checked`).
    noise_gain : float
        Largest error of the map anywhere in the image per unit of error at the
        references (dimensionless).
    warnings : tuple of str
        What could not be checked (also logged).
    """

    calibration: Calibration
    residuals_mm: _FloatArray
    leave_one_out_mm: _FloatArray
    leave_one_out_gain: _FloatArray
    noise_gain: float
    max_loo_gain: float = 5.0
    warnings: tuple[str, ...] = ()

    @property
    def checked(self) -> NDArray[np.bool_]:
        """Which references their leave-one-out error checks, shape (n,)."""
        with np.errstate(invalid="ignore"):
            return np.isfinite(self.leave_one_out_mm) & (self.leave_one_out_gain
                                                          <= self.max_loo_gain)

    @property
    def max_leave_one_out_mm(self) -> float:
        """The largest leave-one-out error of the checked references, mm (NaN: none)."""
        loo = self.leave_one_out_mm[self.checked]
        return float(loo.max()) if loo.size else math.nan

    def to_dict(self) -> dict[str, Any]:
        """The evidence as a JSON-ready dictionary (None for NaN)."""
        def plain(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "references": len(self.residuals_mm),
            "residuals_mm": [float(r) for r in self.residuals_mm],
            "max_residual_mm": float(self.residuals_mm.max()),
            "leave_one_out_mm": [plain(e) for e in self.leave_one_out_mm],
            "leave_one_out_gain": [plain(g) for g in self.leave_one_out_gain],
            "leave_one_out_checked": [bool(c) for c in self.checked],
            "max_leave_one_out_mm": plain(self.max_leave_one_out_mm),
            "noise_gain": plain(self.noise_gain),
            "warnings": list(self.warnings),
        }


def fit_calibration(pixels: ArrayLike, world_mm: ArrayLike, image_size: tuple[int, int], *,
                    camera_matrix: ArrayLike | None = None, dist_coeffs: ArrayLike | None = None,
                    max_residual_mm: float = 5.0,
                    limits: CalibrationLimits | None = None) -> Calibration:
    """Fit the pixel → world homography from reference points, refusing untrustworthy ones.

    The calibration of :func:`fit_calibration_report`, which takes the same arguments and
    also returns the residuals and leave-one-out errors.  Use six or more references,
    spread over the whole image.

    Raises
    ------
    CalibrationError
        Degenerate or mistaken references (see :func:`fit_calibration_report`).
    """
    return fit_calibration_report(pixels, world_mm, image_size, camera_matrix=camera_matrix,
                                  dist_coeffs=dist_coeffs, max_residual_mm=max_residual_mm,
                                  limits=limits).calibration


def fit_calibration_report(pixels: ArrayLike, world_mm: ArrayLike, image_size: tuple[int, int],
                           *, camera_matrix: ArrayLike | None = None,
                           dist_coeffs: ArrayLike | None = None, max_residual_mm: float = 5.0,
                           limits: CalibrationLimits | None = None) -> CalibrationReport:
    """Fit the pixel → world homography (``cv2.findHomography``) and check it.

    Four references are always fitted exactly, so their residual is no evidence; use six
    or more, spread over the whole image: each is then checked by its leave-one-out
    error (fitted on the others).  The checks, in order, each refusing with one line:

    1. at least four references; a plausible overall scale (``mm_per_px_range``: world
       coordinates in metres?);
    2. no two references closer than ``min_separation_mm`` / ``min_separation_px``;
    3. not nearly collinear: no line carries all but one of the references (three of
       four) to within :data:`MIN_FLATNESS` of their extent, in the world or the image;
    4. the map does not fold: all references and the whole image lie on one side of the
       horizon line ``h31 u + h32 v + h33 = 0`` (a twisted quadrilateral, two world
       points swapped, folds it), so the Jacobian determinant has one sign in the image;
    5. that sign is negative, as for a camera looking down with v down and y up (positive:
       a mirrored world axis or swapped u and v);
    6. local scales within ``mm_per_px_range`` and ``max_scale_ratio`` everywhere;
    7. noise gain at most ``max_noise_gain``: the largest standard deviation of the map's
       error anywhere in the image (a 9 × 9 grid, corners included) per unit of
       independent isotropic error at the references, by first-order propagation through
       the least-squares fit.  This is the measure that predicts errors at fresh points:
       the triangle-area test and the smallest singular value of the Hartley-normalised
       design matrix do not change when the references shrink towards the image centre,
       but the error extrapolated to the image corners grows;
    8. residuals at most ``max_residual_mm``;
    9. leave-one-out errors at most ``max_loo_mm`` wherever the other references predict
       the one left out with a noise gain of at most ``max_loo_gain``.

    A refusal of the residual or leave-one-out test also names the reference without
    which the others agree best (six or more references): the likely mistaken one.

    Parameters
    ----------
    pixels : array_like, shape (n, 2)
        Raw image coordinates of the references (u right, v down), px; n ≥ 4.
    world_mm : array_like, shape (n, 2)
        The same references in the world frame (x right, y up), mm.
    image_size : tuple of int
        ``(width, height)``, px.
    camera_matrix, dist_coeffs : array_like, optional
        Lens intrinsics; pixels are undistorted before fitting.
    max_residual_mm : float, optional
        Refuse the fit if any reference is mapped farther than this from its world
        position, mm.
    limits : CalibrationLimits, optional
        The other thresholds (defaults documented there).

    Returns
    -------
    CalibrationReport
        The calibration, residuals, leave-one-out errors and noise gain.  With exactly
        four references a warning is logged (and kept in ``warnings``): the fit is exact
        and cannot be checked.

    Raises
    ------
    CalibrationError
        A refusal above (a ``ValueError``).
    """
    lim = CalibrationLimits() if limits is None else limits
    if not isinstance(lim, CalibrationLimits):
        raise TypeError(f"limits must be a CalibrationLimits, got {type(lim).__name__}")
    px, wd = _reference_arrays(pixels, world_mm)
    max_residual = check_positive("max_residual_mm", max_residual_mm)
    undist = Calibration(np.eye(3), image_size,
                         camera_matrix=None if camera_matrix is None
                         else check_finite("camera_matrix", camera_matrix),
                         dist_coeffs=None if dist_coeffs is None
                         else check_finite("dist_coeffs", dist_coeffs))
    src = undist.undistort(px)
    _check_overall_scale(src, wd, lim)
    _check_separation(px, wd, lim)
    _check_flatness(wd, "world", "mm")
    _check_flatness(src, "image", "px")
    cal = _fit(src, wd, undist)
    h = cal.homography
    grid_px = _image_grid(undist.image_size)
    grid = undist.undistort(grid_px)
    _check_fold(h, src, grid, grid_px)
    _check_orientation(h, src)
    _check_scales(h, np.vstack([grid, src]), np.vstack([grid_px, px]), lim)
    gain = _check_noise_gain(h, src, wd, px, (grid, grid_px), undist.image_size, lim)
    residuals = np.linalg.norm(cal.pixel_to_world(px) - wd, axis=-1)
    worst = int(np.argmax(residuals))
    if residuals[worst] > max_residual:
        raise CalibrationError(
            f"reference {worst + 1} is {residuals[worst]:.3g} mm from its world position "
            f"after the fit (max_residual_mm={max_residual:g}){_suspect(src, wd)}: a "
            "mistaken reference, or uncorrected lens distortion?")
    loo, loo_gain = _leave_one_out(src, wd)
    report = CalibrationReport(cal, residuals, loo, loo_gain, gain, lim.max_loo_gain)
    _check_loo(report, 2.0 * max_residual if lim.max_loo_mm is None else lim.max_loo_mm,
               src, wd)
    warnings = tuple(_warnings(report))
    for text in warnings:
        _LOG.warning(text)
    return dataclasses.replace(report, warnings=warnings)


def _reference_arrays(pixels: ArrayLike, world_mm: ArrayLike) -> tuple[_FloatArray, _FloatArray]:
    px, wd = _points("pixels", pixels), _points("world_mm", world_mm)
    if px.ndim != 2 or px.shape != wd.shape:
        raise ValueError(f"pixels and world_mm must both be (n, 2), got {px.shape} and {wd.shape}")
    if len(px) < 4:
        raise CalibrationError(f"at least 4 reference points are needed, got {len(px)} "
                               "(six or more are recommended)")
    return px, wd


def _refs(indices: Sequence[int] | NDArray[np.intp]) -> str:
    """``"reference 3"``, ``"references 2 and 3"``, ``"references 1, 2 and 4"`` (1-based)."""
    names = [str(int(i) + 1) for i in sorted(indices)]
    if len(names) == 1:
        return f"reference {names[0]}"
    return f"references {', '.join(names[:-1])} and {names[-1]}"


def _check_overall_scale(src: _FloatArray, wd: _FloatArray, lim: CalibrationLimits) -> None:
    spread_px = float(np.sum((src - src.mean(axis=0)) ** 2))
    if spread_px == 0.0:
        return  # all pixels coincide: the separation test names them
    scale = math.sqrt(float(np.sum((wd - wd.mean(axis=0)) ** 2)) / spread_px)
    low, high = lim.mm_per_px_range
    if low <= scale <= high:
        return
    hint = ("world coordinates in metres instead of millimetres?" if scale < low else
            "world coordinates in micrometres, or pixels of a smaller image?")
    raise CalibrationError(
        f"the references give {scale:.3g} mm/px, outside the plausible range [{low:g}, "
        f"{high:g}] mm/px (mm_per_px_range): {hint}")


def _check_separation(px: _FloatArray, wd: _FloatArray, lim: CalibrationLimits) -> None:
    i, j = np.triu_indices(len(px), k=1)
    d_mm = np.linalg.norm(wd[i] - wd[j], axis=-1)
    d_px = np.linalg.norm(px[i] - px[j], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        badness = np.maximum(lim.min_separation_mm / d_mm, lim.min_separation_px / d_px)
    worst = int(np.argmax(np.nan_to_num(badness, nan=0.0, posinf=np.inf)))
    if not badness[worst] > 1.0:
        return
    raise CalibrationError(
        f"{_refs([i[worst], j[worst]])} are too close: {d_mm[worst]:.3g} mm apart in the world, "
        f"{d_px[worst]:.4g} px in the image (min_separation_mm={lim.min_separation_mm:g}, "
        f"min_separation_px={lim.min_separation_px:g}): a repeated or mistyped reference?")


@dataclass(frozen=True)
class _Line:
    """The flattest subset of all references but one: how close it is to a line."""

    ratio: float  # largest distance from the line / length of the line
    members: tuple[int, ...]  # the subset, 0-based
    ends: tuple[int, int]  # the two farthest-apart members, defining the line
    farthest: int  # the member farthest from that line
    distance: float  # its distance from the line


def _flattest(points: _FloatArray) -> _Line:
    """Of the subsets leaving out one point, the one closest to a line (relative)."""
    best: _Line | None = None
    n = len(points)
    for out in range(n):
        members = tuple(k for k in range(n) if k != out)
        sub = points[list(members)]
        dist = np.linalg.norm(sub[:, None, :] - sub[None, :, :], axis=-1)
        a, b = np.unravel_index(int(np.argmax(dist)), dist.shape)
        length = float(dist[a, b])
        if length == 0.0:
            line = _Line(0.0, members, (members[0], members[1]), members[2], 0.0)
        else:
            normal = np.array([sub[a, 1] - sub[b, 1], sub[b, 0] - sub[a, 0]]) / length
            offset = np.abs((sub - sub[a]) @ normal)
            offset[[a, b]] = -1.0  # the farthest of the others, not an end of the line
            k = int(np.argmax(offset))
            ends = (members[int(min(a, b))], members[int(max(a, b))])
            line = _Line(float(offset[k]) / length, members, ends, members[k], float(offset[k]))
        if best is None or line.ratio < best.ratio:
            best = line
    assert best is not None
    return best


def _describe_line(line: _Line, unit: str) -> str:
    if len(line.members) == 3:
        return (f"{_refs([line.farthest])} is {line.distance:.3g} {unit} from the line "
                f"through {_refs(line.ends)}")
    return (f"{_refs(line.members)} lie within {line.distance:.3g} {unit} of the line "
            f"through {_refs(line.ends)}")


def _check_flatness(points: _FloatArray, where: str, unit: str) -> None:
    line = _flattest(points)
    if line.ratio >= MIN_FLATNESS:
        return
    raise CalibrationError(
        f"the references are nearly collinear in the {where}: {_describe_line(line, unit)} "
        f"({line.ratio:.2%} of its length, MIN_FLATNESS={MIN_FLATNESS:.0%}); a homography "
        "needs four references with no three on a line")


def _find_homography(src: _FloatArray, wd: _FloatArray) -> _FloatArray | None:
    """The least-squares homography src → wd (squared distances in the world, mm²).

    ``cv2.findHomography`` (normalised DLT and Levenberg-Marquardt), polished by
    Gauss-Newton: OpenCV's iterations stop early, up to 8 % off the optimum in the
    prediction at a left-out reference.  None where OpenCV finds no homography.
    """
    import cv2

    h, _ = cv2.findHomography(src.astype(np.float64), wd.astype(np.float64), 0)
    if h is None or not np.all(np.isfinite(h)):
        return None
    return _refine(np.asarray(h, dtype=np.float64), src, wd)


def _refine(h: _FloatArray, src: _FloatArray, wd: _FloatArray, steps: int = 20) -> _FloatArray:
    """Gauss-Newton on the world distances, in Hartley-normalised coordinates."""
    tp, tw = _hartley(src), _hartley(wd)
    a, b = _apply(tp, src), _apply(tw, wd)
    hn = tw @ h @ np.linalg.inv(tp)
    hn /= np.linalg.norm(hn)

    def cost(m: _FloatArray) -> float:
        w = _depth(m, a)
        if np.any(w * w[0] <= 0):
            return math.inf  # a step across the horizon of a reference
        return float(np.sum((_apply(m, a) - b) ** 2))

    current = cost(hn)
    for _ in range(steps):
        jac = _parameter_jacobian(hn, a).reshape(-1, 9)
        step = np.linalg.lstsq(jac, (b - _apply(hn, a)).reshape(-1), rcond=None)[0]
        trial = hn + step.reshape(3, 3)
        trial /= np.linalg.norm(trial)
        new = cost(trial)
        if not new < current:
            break
        hn, current = trial, new
        if float(np.linalg.norm(step)) < 1e-12:
            break
    return np.asarray(np.linalg.inv(tw) @ hn @ tp, dtype=np.float64)


def _fit(src: _FloatArray, wd: _FloatArray, undist: Calibration) -> Calibration:
    h = _find_homography(src, wd)
    if h is None:
        raise CalibrationError("cv2.findHomography failed on these reference points")
    try:
        return Calibration(h, undist.image_size, undist.camera_matrix, undist.dist_coeffs)
    except ValueError as exc:
        raise CalibrationError(f"the fitted homography is unusable: {exc}") from None


def _image_grid(image_size: tuple[int, int], count: int = 9) -> _FloatArray:
    """A ``count`` × ``count`` grid of pixels over the image, corners included, px."""
    us = np.linspace(0.0, image_size[0] - 1.0, count)
    vs = np.linspace(0.0, image_size[1] - 1.0, count)
    return np.stack(np.meshgrid(us, vs), axis=-1).reshape(-1, 2)


def _check_fold(h: _FloatArray, src: _FloatArray, grid: _FloatArray,
                grid_px: _FloatArray) -> None:
    w = _depth(h, src)
    ahead = w > 0
    if not (ahead.all() or (~ahead).all()):
        group = np.flatnonzero(ahead if ahead.sum() * 2 < len(w) or (ahead.sum() * 2 == len(w)
                                                                       and not ahead[0])
                               else ~ahead)
        rest = np.setdiff1d(np.arange(len(w)), group)
        raise CalibrationError(
            f"the fitted map folds (a twisted quadrilateral): {_refs(group)} lie on the other "
            f"side of its horizon line from {_refs(rest)}; are two world points swapped, or "
            "listed in another order than their pixels?")
    side = np.sign(w[0])
    beyond = np.flatnonzero(np.sign(_depth(h, grid)) != side)
    if beyond.size:
        u, v = grid_px[beyond[0]]
        raise CalibrationError(
            f"the horizon line of the fitted map crosses the image (beyond it near pixel "
            f"({u:.0f}, {v:.0f})): the map is not one-to-one over the image; are references "
            "mismatched?")


def _check_orientation(h: _FloatArray, src: _FloatArray) -> None:
    det = float(np.linalg.det(_homography_jacobian(h, src[:1]))[0])
    if det < 0:
        return
    raise CalibrationError(
        f"the fitted map is mirrored: its Jacobian determinant is positive ({det:.3g} "
        "mm²/px² at reference 1); is the world x or y axis mirrored, or are u and v swapped? "
        "(a camera looking down, image v down and world y up, gives a negative one)")


def _check_scales(h: _FloatArray, points: _FloatArray, raw: _FloatArray,
                  lim: CalibrationLimits) -> None:
    sv = np.linalg.svd(_homography_jacobian(h, points), compute_uv=False)  # (m, 2)
    local = np.sqrt(sv[:, 0] * sv[:, 1])
    low, high = lim.mm_per_px_range
    k = int(np.argmin(local)) if local.min() < low else int(np.argmax(local))
    if not low <= local[k] <= high:
        raise CalibrationError(
            f"the local scale {local[k]:.3g} mm/px near pixel ({raw[k, 0]:.0f}, "
            f"{raw[k, 1]:.0f}) is outside the plausible range [{low:g}, {high:g}] mm/px "
            "(mm_per_px_range): are references mismatched?")
    big, small = int(np.argmax(sv[:, 0])), int(np.argmin(sv[:, 1]))
    ratio = float(sv[big, 0] / sv[small, 1])
    if ratio > lim.max_scale_ratio:
        raise CalibrationError(
            f"the scale varies from {sv[small, 1]:.3g} mm/px near pixel ({raw[small, 0]:.0f}, "
            f"{raw[small, 1]:.0f}) to {sv[big, 0]:.3g} mm/px near pixel ({raw[big, 0]:.0f}, "
            f"{raw[big, 1]:.0f}), ratio {ratio:.3g} > max_scale_ratio="
            f"{lim.max_scale_ratio:g}: a camera looking down is nearly affine; is a "
            "reference mistaken?")


def _hartley(points: _FloatArray) -> _FloatArray:
    """The similarity moving ``points`` to mean 0 and mean distance √2 (Hartley)."""
    centre = points.mean(axis=0)
    mean_dist = float(np.linalg.norm(points - centre, axis=-1).mean())
    s = math.sqrt(2.0) / mean_dist
    return np.array([[s, 0.0, -s * centre[0]], [0.0, s, -s * centre[1]], [0.0, 0.0, 1.0]])


def _parameter_jacobian(h: _FloatArray, points: _FloatArray) -> _FloatArray:
    """``d(x, y)/d(h11 … h33)`` of the mapped ``points`` (m, 2): shape (m, 2, 9)."""
    p = np.column_stack([points, np.ones(len(points))])
    w = p @ h[2]
    xy = _apply(h, points)
    zero = np.zeros_like(p)
    dx = np.hstack([p, zero, -xy[:, :1] * p]) / w[:, None]
    dy = np.hstack([zero, p, -xy[:, 1:] * p]) / w[:, None]
    return np.stack([dx, dy], axis=1)


def noise_gains(h: _FloatArray, src: _FloatArray, wd: _FloatArray,
                where: _FloatArray) -> _FloatArray:
    """Error of the least-squares homography at ``where`` per unit error at the references.

    First-order propagation: with independent isotropic errors of standard deviation σ
    at the world positions of the references (an error of the pixels counts as that
    error times the local scale), the error of the map fitted to them has, at a pixel
    q, a largest standard deviation of ``gain(q) σ``.  Exactly 1 at a reference of a
    four-point set; infinite for a degenerate set.  Computed in Hartley-normalised
    coordinates; the gain does not depend on them.

    Parameters
    ----------
    h : numpy.ndarray, shape (3, 3)
        The fitted map, undistorted px → world mm.
    src : numpy.ndarray, shape (n, 2)
        Undistorted reference pixels, px.
    wd : numpy.ndarray, shape (n, 2)
        The references' world positions, mm.
    where : numpy.ndarray, shape (m, 2)
        Undistorted pixels at which to evaluate, px.

    Returns
    -------
    numpy.ndarray, shape (m,)
        The gain at each pixel (dimensionless).
    """
    tp, tw = _hartley(src), _hartley(wd)
    hn = tw @ h @ np.linalg.inv(tp)
    design = _parameter_jacobian(hn, _apply(tp, src)).reshape(-1, 9)
    _, sv, vt = np.linalg.svd(design, full_matrices=False)
    if sv[7] <= 1e-10 * sv[0]:
        return np.full(len(where), math.inf)
    basis = vt[:8].T / sv[:8]  # covariance of the 9 entries: basis @ basis.T (times σ²)
    spread = _parameter_jacobian(hn, _apply(tp, where)) @ basis  # (m, 2, 8)
    cov = spread @ spread.transpose(0, 2, 1)
    return np.asarray(np.sqrt(np.linalg.eigvalsh(cov)[:, -1]), dtype=np.float64)


def _check_noise_gain(h: _FloatArray, src: _FloatArray, wd: _FloatArray, px: _FloatArray,
                      grids: tuple[_FloatArray, _FloatArray], image_size: tuple[int, int],
                      lim: CalibrationLimits) -> float:
    """The noise gain over the image (``grids``: undistorted and raw pixels), or refuse."""
    import cv2

    grid, grid_px = grids

    gains = noise_gains(h, src, wd, grid)
    k = int(np.argmax(gains))
    if gains[k] <= lim.max_noise_gain:
        return float(gains[k])
    hull = cv2.convexHull(px.astype(np.float32))
    cover = float(cv2.contourArea(hull)) / (image_size[0] * image_size[1])
    line = _flattest(wd)
    flat = f"; {_describe_line(line, 'mm')}" if line.ratio < 5 * MIN_FLATNESS else ""
    raise CalibrationError(
        f"the references constrain the map poorly: an error of 1 mm at the references moves "
        f"it by about {gains[k]:.3g} mm near pixel ({grid_px[k, 0]:.0f}, {grid_px[k, 1]:.0f}) "
        f"(noise gain > max_noise_gain={lim.max_noise_gain:g}); they cover {cover:.0%} of "
        f"the image{flat}: spread six or more references over the whole image")


def _leave_one_out(src: _FloatArray, wd: _FloatArray) -> tuple[_FloatArray, _FloatArray]:
    """Error at each reference of the map fitted to the others, mm, and that map's noise
    gain there (NaN, NaN: not measurable)."""
    n = len(src)
    loo, gain = np.full(n, math.nan), np.full(n, math.nan)
    if n == 4:
        return loo, gain
    for i in range(n):
        keep = np.arange(n) != i
        if min(_flattest(src[keep]).ratio, _flattest(wd[keep]).ratio) < MIN_FLATNESS:
            continue
        h = _find_homography(src[keep], wd[keep])
        if h is None or abs(float(_depth(h, src[i]))) < 1e-12 * float(np.abs(h).max()):
            loo[i] = gain[i] = math.inf
            continue
        loo[i] = float(np.linalg.norm(_apply(h, src[i]) - wd[i]))
        gain[i] = float(noise_gains(h, src[keep], wd[keep], src[i:i + 1])[0])
    return loo, gain


def _suspect(src: _FloatArray, wd: _FloatArray) -> str:
    """``"; without reference k the others agree within r mm"``: the reference whose
    removal leaves the smallest largest residual ("" below six references)."""
    n = len(src)
    if n < 6:
        return ""
    spread = np.full(n, math.inf)
    for k in range(n):
        keep = np.arange(n) != k
        if min(_flattest(src[keep]).ratio, _flattest(wd[keep]).ratio) < MIN_FLATNESS:
            continue
        h = _find_homography(src[keep], wd[keep])
        if h is not None and np.all(_depth(h, src[keep]) * _depth(h, src[keep][:1]) > 0):
            spread[k] = float(np.linalg.norm(_apply(h, src[keep]) - wd[keep], axis=-1).max())
    k = int(np.argmin(spread))
    if not math.isfinite(spread[k]):
        return ""
    return f"; without reference {k + 1} the others agree within {spread[k]:.3g} mm"


def _check_loo(report: CalibrationReport, max_loo_mm: float, src: _FloatArray,
               wd: _FloatArray) -> None:
    measured = np.where(report.checked, report.leave_one_out_mm, -math.inf)
    worst = int(np.argmax(measured))
    if not measured[worst] > max_loo_mm:
        return
    over = np.flatnonzero(measured > max_loo_mm)
    also = "" if len(over) == 1 else f" ({_refs(over)} exceed it)"
    suspect = _suspect(src, wd) or "; with five references the mistaken one cannot be told"
    raise CalibrationError(
        f"the references disagree: reference {worst + 1} is {measured[worst]:.3g} mm from where "
        f"the others put it (leave-one-out error > max_loo_mm={max_loo_mm:g}){also}{suspect}; "
        "is a reference mistaken?")


def _warnings(report: CalibrationReport) -> list[str]:
    loo, gain = report.leave_one_out_mm, report.leave_one_out_gain
    if len(loo) == 4:
        return ["exactly 4 references: the fit is exact, so neither its residuals nor "
                "leave-one-out errors can reveal a mistaken reference; use six or more, "
                "spread over the image"]
    out = []
    degenerate = np.flatnonzero(np.isnan(loo))
    if degenerate.size:
        out.append(f"{_refs(degenerate)} cannot be checked by leave-one-out: without each, "
                   "the others are nearly collinear")
    weak = np.flatnonzero(~report.checked & ~np.isnan(loo))
    if weak.size:
        gains = ", ".join(f"{g:.3g}" for g in gain[weak])
        out.append(f"{_refs(weak)} cannot be checked by leave-one-out: the others predict "
                   f"{'it' if weak.size == 1 else 'them'} poorly (noise gain {gains} > "
                   f"max_loo_gain={report.max_loo_gain:g})")
    if out:
        out.append("add references where these are, spread over the whole image (a 3 × 3 "
                   "grid checks every one)")
    return out


def scale_calibration(mm_per_px: float, image_size: tuple[int, int],
                      origin_px: tuple[float, float] | None = None) -> Calibration:
    """An ideal top-down camera: uniform scale, world origin at ``origin_px``.

    ``x = (u - u0) * s``, ``y = -(v - v0) * s``: the image v axis points down, the
    world y axis up.

    Parameters
    ----------
    mm_per_px : float
        Scale, mm per px.
    image_size : tuple of int
        ``(width, height)``, px.
    origin_px : tuple of float, optional
        Pixel of the world origin; the bottom-left corner by default.
    """
    s = check_positive("mm_per_px", mm_per_px)
    u0, v0 = (0.0, float(image_size[1])) if origin_px is None else origin_px
    h = np.array([[s, 0.0, -s * u0], [0.0, -s, s * v0], [0.0, 0.0, 1.0]])
    return Calibration(h, image_size)


def normalise_pose(pose_mm: ArrayLike, rmin_mm: float) -> _FloatArray:
    """World pose in mm → the normalised world frame (lengths divided by R_min).

    Parameters
    ----------
    pose_mm : array_like, shape (..., 3)
        ``[x, y, theta]`` with x, y in mm (world frame) and theta in rad (CCW).
    rmin_mm : float
        Minimum turning radius of the robot, mm.
    """
    pose = check_finite("pose_mm", pose_mm)
    if pose.shape[-1:] != (3,):
        raise ValueError(f"pose_mm must have shape (..., 3), got {pose.shape}")
    r = check_positive("rmin_mm", rmin_mm)
    out = pose.copy()
    out[..., :2] /= r
    return out


def save_calibration(calibration: Calibration, path: str | Path,
                     reference: Mapping[str, Any] | None = None) -> Path:
    """Write a calibration to ``.json`` or ``.toml`` (chosen by the suffix).

    Parameters
    ----------
    calibration : Calibration
    path : str or Path
        Output file; suffix ``.json`` or ``.toml``.
    reference : mapping, optional
        Provenance stored alongside (e.g. the reference points), not used on load.
    """
    path = Path(path)
    data = calibration.to_dict()
    if reference is not None:
        data["reference"] = dict(reference)
    if _suffix(path) == ".json":
        path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    else:
        import tomli_w

        path.write_text(tomli_w.dumps(data), encoding="utf-8")
    return path


def _suffix(path: Path) -> str:
    if path.suffix not in (".json", ".toml"):
        raise ValueError(f"calibration file must end in .json or .toml, got {str(path)!r}")
    return path.suffix


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration file written by :func:`save_calibration`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"calibration file {str(path)!r} is not UTF-8 text: {exc}") from None
    suffix = _suffix(path)
    try:
        data = json.loads(text) if suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"calibration file {str(path)!r} is malformed: {exc}") from None
    try:
        return Calibration.from_dict(data)
    except ValueError as exc:
        raise ValueError(f"calibration file {str(path)!r}: {exc}") from None

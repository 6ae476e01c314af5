"""Camera calibration: image pixels ↔ world millimetres (paper §IV-A).

The image frame has its origin at the top-left pixel, u to the right and v **down**.
The world frame (DESIGN.md) has x to the right, y **up** and headings counter-
clockwise.  This module is the only place where the two meet: a planar homography
``H`` maps undistorted pixels ``(u, v)`` to world millimetres ``(x, y)``, so every
consumer downstream (tracker, executor, controller) sees the world frame only.

A calibration is fitted from at least four reference points whose pixel and world
coordinates are known (``cv2.findHomography``), optionally after undistorting the
pixels with a pinhole camera matrix and distortion coefficients (the fit and its
refusals of untrustworthy references: :mod:`hardware.calibration_fit`,
:mod:`hardware.calibration_checks`).  It is saved as a JSON or TOML file and validated
when loaded.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hybrid.checks import check_table
from hybrid.geometry import check_finite, check_positive

__all__ = ["FORMAT_VERSION", "Calibration", "load_calibration", "normalise_pose",
           "save_calibration", "scale_calibration"]

#: Version written into calibration files; files of another version are refused.
FORMAT_VERSION = 1

_FloatArray = NDArray[np.float64]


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
        p = _points("pixel", np.array(self.image_size) / 2.0 if pixel is None else pixel).reshape(2)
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

        :func:`~hardware.calibration_fit.fit_calibration` only accepts maps whose horizon
        line stays outside the image, so the sign is the same at every pixel; +1 means a
        mirrored map (the world x or y axis flipped, or u and v swapped).
        """
        return -1 if float(self.jacobian_det(np.array(self.image_size) / 2.0)) < 0 else 1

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
        version = data.get("format_version")
        if type(version) is not int or version != FORMAT_VERSION:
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

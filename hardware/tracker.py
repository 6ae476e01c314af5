"""Pose of the robot from one image: HSV segmentation of its two feet (paper §IV-A).

For each foot the image is thresholded in HSV (a hue range whose lower bound exceeds
its upper bound wraps through 0, as red markers need), cleaned by a morphological
opening, and split into connected components; the largest component of sufficient
area gives the foot's centroid.  Both centroids are mapped to world millimetres by
the :class:`~hardware.calibration.Calibration`; the pose is their midpoint and the
heading points from the back foot to the front foot (world frame, CCW).

After a good frame the next search is limited to a region of interest around the
last pose; if the robot is not found there, it is looked for in a downscaled copy of
the frame and then in a full-resolution window around what that finds; only if that
fails too is the whole frame searched at full resolution.  Each
result carries a quality flag: both feet found and the foot distance plausible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hardware.calibration import Calibration
from hybrid.checks import check_int, check_number
from hybrid.geometry import check_positive

__all__ = ["Detection", "HSVRange", "Tracker", "TrackerConfig"]


@dataclass(frozen=True)
class HSVRange:
    """An OpenCV HSV box (H in [0, 180), S and V in [0, 255]).

    Parameters
    ----------
    lower, upper : tuple of int
        ``(h, s, v)`` bounds, inclusive.  When ``lower[0] > upper[0]`` the hue range
        wraps through 0 (e.g. red: ``lower=(170, ...)``, ``upper=(10, ...)``).
    """

    lower: tuple[int, int, int]
    upper: tuple[int, int, int]

    def __post_init__(self) -> None:
        for name in ("lower", "upper"):
            value = tuple(getattr(self, name))
            if len(value) != 3 or not all(isinstance(c, int) for c in value):
                raise TypeError(f"{name} must be three ints (h, s, v), got {value!r}")
            h, s, v = value
            if not (0 <= h < 180 and 0 <= s <= 255 and 0 <= v <= 255):
                raise ValueError(f"{name} out of range (h<180, s,v<=255): {value!r}")
        if self.lower[1] > self.upper[1] or self.lower[2] > self.upper[2]:
            raise ValueError(f"S and V lower bounds exceed the upper: {self.lower} {self.upper}")

    @property
    def wraps(self) -> bool:
        """Whether the hue interval wraps through 0."""
        return self.lower[0] > self.upper[0]

    def mask(self, hsv: NDArray[Any]) -> NDArray[Any]:
        """Binary mask (0/255) of the pixels of an HSV image inside the box."""
        import cv2

        lo, hi = np.array(self.lower, np.uint8), np.array(self.upper, np.uint8)
        if not self.wraps:
            return cv2.inRange(hsv, lo, hi)
        hi_a = np.array((179, hi[1], hi[2]), np.uint8)
        lo_b = np.array((0, lo[1], lo[2]), np.uint8)
        return cv2.bitwise_or(cv2.inRange(hsv, lo, hi_a), cv2.inRange(hsv, lo_b, hi))


#: Default marker colours of :class:`~hardware.render.RobotAppearance`.
RED = HSVRange((170, 120, 70), (10, 255, 255))
BLUE = HSVRange((95, 120, 70), (130, 255, 255))


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings.

    Parameters
    ----------
    front, back : HSVRange
        Colour of the front and back foot markers.
    foot_distance_mm : tuple of float
        Plausible ``(min, max)`` distance between the foot centroids, mm.
    min_area_px : int
        Smallest component accepted as a foot, px.
    kernel_px : int
        Side of the square structuring element of the opening, px (1: no opening).
    roi_margin_mm : float
        Half-size of the region of interest around the last pose, mm (≤ 0 disables
        ROI tracking).
    coarse_factor : int
        Before a full-resolution search of the whole frame, look for the robot in a
        copy downscaled by this factor and search a window around it at full
        resolution (1 disables the coarse stage).
    """

    front: HSVRange = RED
    back: HSVRange = BLUE
    foot_distance_mm: tuple[float, float] = (16.0, 32.0)
    min_area_px: int = 12
    kernel_px: int = 3
    roi_margin_mm: float = 40.0
    coarse_factor: int = 4

    def __post_init__(self) -> None:
        lo, hi = self.foot_distance_mm
        check_positive("foot_distance_mm[1]", hi)
        if not 0 <= lo < hi:
            raise ValueError(
                f"foot_distance_mm must be 0 <= min < max, got {self.foot_distance_mm}")
        for name in ("min_area_px", "kernel_px", "coarse_factor"):
            check_int(name, getattr(self, name), 1)
        check_number("roi_margin_mm", self.roi_margin_mm)


@dataclass(frozen=True)
class Detection:
    """The tracker's answer for one frame.

    Attributes
    ----------
    pose_mm : numpy.ndarray or None
        ``[x, y, theta]`` (mm, mm, rad; world frame), ``None`` unless both feet
        were found.
    front_px, back_px : tuple of float or None
        Foot centroids in the image (u right, v down), px.
    foot_distance_mm : float
        Distance between the feet (NaN if one is missing), mm.
    quality : bool
        Both feet found and their distance plausible.
    search : str
        Where the result came from: ``"roi"`` (window around the last pose),
        ``"coarse"`` (window around a downscaled search) or ``"full"`` (whole frame).
    """

    pose_mm: NDArray[np.float64] | None
    front_px: tuple[float, float] | None
    back_px: tuple[float, float] | None
    foot_distance_mm: float
    quality: bool
    search: str

    def to_dict(self) -> dict[str, Any]:
        """Return the fields as plain Python values."""
        return {
            "pose_mm": None if self.pose_mm is None else self.pose_mm.tolist(),
            "front_px": self.front_px,
            "back_px": self.back_px,
            "foot_distance_mm": self.foot_distance_mm,
            "quality": self.quality,
            "search": self.search,
        }


@dataclass
class Tracker:
    """Stateful foot tracker (keeps the last good pose for ROI tracking).

    Parameters
    ----------
    calibration : Calibration
        Pixel → world map.
    config : TrackerConfig, optional
    """

    calibration: Calibration
    config: TrackerConfig = field(default_factory=TrackerConfig)
    _last_px: tuple[float, float] | None = field(default=None, init=False, repr=False)
    _kernel: Any = field(default=None, init=False, repr=False)

    def reset(self) -> None:
        """Forget the last pose (the next frame is searched in full)."""
        self._last_px = None

    def track(self, image: NDArray[Any]) -> Detection:
        """Locate the robot in a BGR image.

        Parameters
        ----------
        image : numpy.ndarray, shape (height, width, 3), uint8
            BGR frame.
        """
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 \
                or image.shape[2] != 3:
            raise TypeError("image must be a (height, width, 3) uint8 BGR array")
        found = None
        if self._last_px is not None:
            found = self._window(image, self._roi(image.shape, self._last_px), "roi")
        if found is None:
            found = self._window(image, self._coarse_roi(image), "coarse")
        if found is None:
            found = self._detect(image, None, "full")
        return self._remember(found)

    def _window(self, image: NDArray[Any], roi: tuple[int, int, int, int] | None,
                search: str) -> Detection | None:
        if roi is None:
            return None
        found = self._detect(image, roi, search)
        return found if found.quality else None

    def _remember(self, det: Detection) -> Detection:
        if det.quality and det.front_px is not None and det.back_px is not None:
            self._last_px = (0.5 * (det.front_px[0] + det.back_px[0]),
                             0.5 * (det.front_px[1] + det.back_px[1]))
        else:
            self._last_px = None
        return det

    def _coarse_roi(self, image: NDArray[Any]) -> tuple[int, int, int, int] | None:
        """A window around the robot found in a downscaled copy of the image."""
        import cv2

        f = self.config.coarse_factor
        if f <= 1:
            return None
        small = cv2.resize(image, None, fx=1.0 / f, fy=1.0 / f, interpolation=cv2.INTER_AREA)
        hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
        min_area = max(1, self.config.min_area_px // (f * f))
        front = self._centroid(self.config.front.mask(hsv), 1, min_area)
        back = self._centroid(self.config.back.mask(hsv), 1, min_area)
        if front is None or back is None:
            return None
        centre = ((front[0] + back[0] + 1.0) * 0.5 * f - 0.5,
                  (front[1] + back[1] + 1.0) * 0.5 * f - 0.5)
        margin = max(self.config.roi_margin_mm, self.config.foot_distance_mm[1])
        return self._roi(image.shape, centre, margin)

    def _roi(self, shape: tuple[int, ...], centre: tuple[float, float] | None,
             margin_mm: float | None = None) -> tuple[int, int, int, int] | None:
        margin = self.config.roi_margin_mm if margin_mm is None else margin_mm
        if centre is None or margin <= 0:
            return None
        half = margin / self.calibration.mm_per_pixel(centre)
        u, v = centre
        h, w = shape[:2]
        x0, x1 = max(0, int(u - half)), min(w, int(u + half) + 1)
        y0, y1 = max(0, int(v - half)), min(h, int(v + half) + 1)
        if x1 - x0 < 4 or y1 - y0 < 4:
            return None
        return x0, y0, x1, y1

    def _detect(self, image: NDArray[Any], roi: tuple[int, int, int, int] | None,
                search: str) -> Detection:
        import cv2

        x0, y0 = (0, 0) if roi is None else roi[:2]
        crop = image if roi is None else image[roi[1]:roi[3], roi[0]:roi[2]]
        hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)
        front: _Blob | None = self._centroid(self.config.front.mask(hsv))
        back: _Blob | None = self._centroid(self.config.back.mask(hsv))
        box = (0, 0, image.shape[1], image.shape[0]) if roi is None else roi
        if _clipped(front, box) or _clipped(back, box):
            front = back = None  # a foot cut by the ROI or image border: biased centroid
        if front is None or back is None:
            shift = lambda p: None if p is None else (p[0] + x0, p[1] + y0)  # noqa: E731
            return Detection(None, shift(front), shift(back), math.nan, False, search)
        fpx = (front[0] + x0, front[1] + y0)
        bpx = (back[0] + x0, back[1] + y0)
        fw, bw = self.calibration.pixel_to_world(np.array([fpx, bpx]))
        diff = fw - bw
        dist = float(math.hypot(diff[0], diff[1]))
        lo, hi = self.config.foot_distance_mm
        mid = 0.5 * (fw + bw)
        pose = np.array([mid[0], mid[1], math.atan2(diff[1], diff[0])])
        return Detection(pose, fpx, bpx, dist, lo <= dist <= hi, search)

    def _centroid(self, mask: NDArray[Any], kernel_px: int | None = None,
                  min_area_px: int | None = None) -> _Blob | None:
        import cv2

        k = self.config.kernel_px if kernel_px is None else kernel_px
        min_area = self.config.min_area_px if min_area_px is None else min_area_px
        if k > 1:
            if self._kernel is None:
                self._kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel)
        bx, by, bw, bh = cv2.boundingRect(mask)  # label only where something was found
        if bw == 0 or bh == 0:
            return None
        sub = mask[by:by + bh, bx:bx + bw]
        n, _, stats, centroids = cv2.connectedComponentsWithStats(sub, connectivity=8)
        if n <= 1:
            return None
        areas = stats[1:, cv2.CC_STAT_AREA]
        best = int(np.argmax(areas))
        if areas[best] < min_area:
            return None
        cu, cv = centroids[best + 1]
        x, y, w, h = (int(stats[best + 1, i]) for i in range(4))
        return float(cu) + bx, float(cv) + by, x + bx, y + by, x + bx + w, y + by + h


#: A foot blob: centroid (u, v) and bounding box (x0, y0, x1, y1), crop pixels.
_Blob = tuple[float, float, int, int, int, int]


def _clipped(blob: _Blob | None, box: tuple[int, int, int, int]) -> bool:
    """Whether a blob touches the border of the searched window (ROI or image)."""
    if blob is None:
        return False
    x0, y0, x1, y1 = box
    bx0, by0, bx1, by1 = blob[2:]
    return bx0 <= 0 or by0 <= 0 or bx1 >= x1 - x0 or by1 >= y1 - y0

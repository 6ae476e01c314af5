"""Pose of the robot from one image: HSV segmentation of its two feet (paper §IV-A).

For each foot the image is thresholded in HSV (a hue range whose lower bound exceeds
its upper bound wraps through 0, as red markers need), cleaned by a morphological
opening, and split into connected components.  The largest components of each colour
(at least ``min_area_px``, at most ``max_candidates``) are the candidate feet; their
centroids are mapped to world millimetres by the :class:`~hardware.calibration.Calibration`
and every red/blue pair is a candidate robot, of which
:func:`~hardware.foot_pairing.choose_pair` picks one (rules there).  The pose of the
chosen pair is its midpoint and the heading points from the back foot to the front foot
(world frame, CCW).

Search
------
After a good frame the next search is limited to a region of interest around the
last pose; if the robot is not found there, it is looked for in a downscaled copy of
the frame (the same pair choice on the downscaled candidates) and then in a
full-resolution window around what that finds; only if that fails too, or the
downscaled choice is not ``"ok"``, is the whole frame searched at full resolution.  A
frame without a good detection thus makes the next one search the whole frame, which
is how the robot is found again after an occlusion.  Each result carries a quality
flag and a reason (:data:`REASONS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hardware.calibration import Calibration
from hardware.foot_pairing import PairChoice, Prediction, choose_pair
from hybrid.checks import check_choice, check_int, check_number
from hybrid.geometry import check_positive

__all__ = ["BLUE", "REASONS", "RED", "Detection", "HSVRange", "Tracker", "TrackerConfig"]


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


#: Default marker colours of :class:`~hardware.render.RobotAppearance`.  Red wraps
#: through 0: OpenCV hue 160..179 and 0..15 (320°..358° and 0°..30°).  Saturated red
#: markers (paints, tapes, LEDs) land anywhere from hue 164 (a bluish red) to 11 (an
#: orange-ish red), so the window reaches 4 hue steps past both; it stops 5 steps short
#: of orange (20, i.e. 40°; yellow is 30) and of magenta/purple (155; pure magenta is
#: 150), which the saturation and value floors alone would not exclude.
RED = HSVRange((160, 120, 70), (15, 255, 255))
BLUE = HSVRange((95, 120, 70), (130, 255, 255))

#: Values of :attr:`Detection.reason`: ``"ok"``, or why quality is False.
REASONS = ("ok", "missing_front", "missing_back", "missing_both", "no_pair_in_range",
           "unequal_feet", "foot_jump", "ambiguous")


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings.

    Parameters
    ----------
    front, back : HSVRange
        Colour of the front and back foot markers.
    foot_distance_mm : tuple of float
        Plausible ``(min, max)`` distance between the foot centroids, mm; its centre
        is the nominal distance.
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
    max_candidates : int
        Largest components of each colour considered as feet (the rest are ignored).
    max_area_ratio : float
        Largest plausible ratio of the two feet's blob areas (≥ 1; ``inf``: no check).
        2 allows a 40 % difference in apparent radius, far more than segmentation noise.
    ambiguity_margin_mm : float
        A pair is chosen only if the runner-up scores at least this much worse
        (prediction error, or distance from the nominal distance), mm.  4 mm is well
        above the tracker's noise (0.1 mm) and the motion of a frame (≤ 3 mm), and below
        the distance at which a red object stops touching a front foot (≥ 5 mm).
    max_step_mm : float
        Farthest a foot moves between two frames, mm: the step radius of the
        prediction is this times the frames since the last good detection.  8 mm is
        a third of the nominal foot distance, over twice the fastest robot's step.
    prediction_frames : int
        Frames after the last good detection for which it serves as the prediction
        (0: no prediction).
    """

    front: HSVRange = RED
    back: HSVRange = BLUE
    foot_distance_mm: tuple[float, float] = (16.0, 32.0)
    min_area_px: int = 12
    kernel_px: int = 3
    roi_margin_mm: float = 40.0
    coarse_factor: int = 4
    max_candidates: int = 8
    max_area_ratio: float = 2.0
    ambiguity_margin_mm: float = 4.0
    max_step_mm: float = 8.0
    prediction_frames: int = 15

    def __post_init__(self) -> None:
        lo, hi = self.foot_distance_mm
        check_positive("foot_distance_mm[1]", hi)
        if not 0 <= lo < hi:
            raise ValueError(
                f"foot_distance_mm must be 0 <= min < max, got {self.foot_distance_mm}")
        for name in ("min_area_px", "kernel_px", "coarse_factor", "max_candidates"):
            check_int(name, getattr(self, name), 1)
        check_int("prediction_frames", self.prediction_frames, 0)
        check_number("roi_margin_mm", self.roi_margin_mm)
        ratio = self.max_area_ratio
        if isinstance(ratio, bool) or not (isinstance(ratio, int | float) and ratio >= 1):
            raise ValueError(f"max_area_ratio must be a number >= 1, got "
                             f"{self.max_area_ratio!r}")
        check_number("ambiguity_margin_mm", self.ambiguity_margin_mm, (0.0, math.inf))
        check_positive("max_step_mm", self.max_step_mm)

    @property
    def nominal_distance_mm(self) -> float:
        """The preferred foot distance: the centre of ``foot_distance_mm``, mm."""
        return 0.5 * (self.foot_distance_mm[0] + self.foot_distance_mm[1])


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
        A plausible, unambiguous pair was found (``reason == "ok"``).
    search : str
        Where the result came from: ``"roi"`` (window around the last pose),
        ``"coarse"`` (window around a downscaled search) or ``"full"`` (whole frame).
    reason : str
        ``"ok"`` when ``quality``, otherwise why not: ``"missing_front"``,
        ``"missing_back"``, ``"missing_both"`` (no candidate of that colour; the pose
        is ``None``); ``"no_pair_in_range"`` (no pair at a plausible distance);
        ``"unequal_feet"`` (pairs at a plausible distance, but none of similar blob
        areas); ``"foot_jump"`` (each plausible pair has one foot where predicted and
        the other too far from it); ``"ambiguous"`` (pairs that cannot be told
        apart).  In these last four cases the pose is the best-scored pair's.
    pairs : int
        Number of plausible candidate pairs (distance in range, similar areas).
    """

    pose_mm: NDArray[np.float64] | None
    front_px: tuple[float, float] | None
    back_px: tuple[float, float] | None
    foot_distance_mm: float
    quality: bool
    search: str
    reason: str = "ok"
    pairs: int = 1

    def __post_init__(self) -> None:
        check_choice("reason", self.reason, REASONS)
        if self.quality != (self.reason == "ok"):
            raise ValueError(f"quality {self.quality} contradicts reason {self.reason!r}")

    def to_dict(self) -> dict[str, Any]:
        """Return the fields as plain Python values."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["pose_mm"] = None if self.pose_mm is None else self.pose_mm.tolist()
        return out


@dataclass
class Tracker:
    """Stateful foot tracker (keeps the last good pose for ROI tracking and prediction).

    Parameters
    ----------
    calibration : Calibration
        Pixel → world map.
    config : TrackerConfig, optional
    """

    calibration: Calibration
    config: TrackerConfig = field(default_factory=TrackerConfig)
    _last_px: tuple[float, float] | None = field(default=None, init=False, repr=False)
    _last_feet: tuple[NDArray[np.float64], NDArray[np.float64]] | None = field(
        default=None, init=False, repr=False)
    _since_good: int = field(default=0, init=False, repr=False)
    _kernel: Any = field(default=None, init=False, repr=False)

    def reset(self) -> None:
        """Forget the last pose (the next frame is searched in full, without prediction)."""
        self._last_px = None
        self._last_feet = None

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
        self._since_good += 1
        predicted = self._predicted()
        found = None
        if self._last_px is not None:
            found = self._window(image, self._roi(image.shape, self._last_px), "roi", predicted)
        if found is None:
            found = self._window(image, self._coarse_roi(image, predicted), "coarse", predicted)
        if found is None:
            found = self._detect(image, None, "full", predicted)
        return self._remember(found)

    def _predicted(self) -> Prediction | None:
        """Constant-pose prediction: the feet of the last good detection, while recent."""
        if self._last_feet is None or self._since_good > self.config.prediction_frames:
            return None
        return Prediction(*self._last_feet, self.config.max_step_mm * self._since_good)

    def _window(self, image: NDArray[Any], roi: tuple[int, int, int, int] | None,
                search: str, predicted: Prediction | None) -> Detection | None:
        if roi is None:
            return None
        found = self._detect(image, roi, search, predicted)
        return found if found.quality else None

    def _remember(self, det: Detection) -> Detection:
        if det.quality and det.front_px is not None and det.back_px is not None \
                and det.pose_mm is not None:
            self._last_px = (0.5 * (det.front_px[0] + det.back_px[0]),
                             0.5 * (det.front_px[1] + det.back_px[1]))
            x, y, theta = det.pose_mm
            half = 0.5 * det.foot_distance_mm * np.array([math.cos(theta), math.sin(theta)])
            self._last_feet = (np.array([x, y]) + half, np.array([x, y]) - half)
            self._since_good = 0
        else:
            self._last_px = None
        return det

    def _coarse_roi(self, image: NDArray[Any],
                    predicted: Prediction | None) -> tuple[int, int, int, int] | None:
        """A window around the robot found in a downscaled copy of the image (``None``
        unless the copy shows a plausible, unambiguous pair)."""
        import cv2

        f = self.config.coarse_factor
        if f <= 1:
            return None
        small = cv2.resize(image, None, fx=1.0 / f, fy=1.0 / f, interpolation=cv2.INTER_AREA)
        hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
        min_area = max(1, self.config.min_area_px // (f * f))
        fronts = self._blobs(self.config.front.mask(hsv), 1, min_area)
        backs = self._blobs(self.config.back.mask(hsv), 1, min_area)
        if not fronts or not backs:
            return None
        px = (np.array([b[:2] for b in fronts + backs]) + 0.5) * f - 0.5  # full-size pixels
        choice, _ = self._choose(px, fronts, backs, predicted)
        if choice.reason != "ok":
            return None
        u, v = 0.5 * (px[choice.front] + px[len(fronts) + choice.back])
        margin = max(self.config.roi_margin_mm, self.config.foot_distance_mm[1])
        return self._roi(image.shape, (float(u), float(v)), margin)

    def _choose(self, px: NDArray[np.float64], fronts: list[_Blob], backs: list[_Blob],
                predicted: Prediction | None) -> tuple[PairChoice, NDArray[np.float64]]:
        """:func:`choose_pair` on blobs whose full-image centroids are ``px`` (fronts,
        then backs); also returns their world positions, mm."""
        world = self.calibration.pixel_to_world(px)
        n = len(fronts)
        areas = ([float(b[6]) for b in fronts], [float(b[6]) for b in backs])
        return choose_pair(world[:n], world[n:], self.config, predicted, areas=areas), world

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
                search: str, predicted: Prediction | None) -> Detection:
        import cv2

        x0, y0 = (0, 0) if roi is None else roi[:2]
        crop = image if roi is None else image[roi[1]:roi[3], roi[0]:roi[2]]
        hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)
        box = (0, 0, image.shape[1], image.shape[0]) if roi is None else roi
        # a foot cut by the ROI or image border has a biased centroid: not a candidate
        fronts = [b for b in self._blobs(self.config.front.mask(hsv)) if not _clipped(b, box)]
        backs = [b for b in self._blobs(self.config.back.mask(hsv)) if not _clipped(b, box)]
        shift = lambda b: (b[0] + x0, b[1] + y0)  # noqa: E731
        if not fronts or not backs:
            reason = ("missing_both" if not fronts and not backs
                      else "missing_front" if not fronts else "missing_back")
            return Detection(None, shift(fronts[0]) if fronts else None,
                             shift(backs[0]) if backs else None, math.nan, False, search,
                             reason, 0)
        px = np.array([shift(b) for b in fronts + backs])
        choice, world = self._choose(px, fronts, backs, predicted)
        fpx, bpx = px[choice.front], px[len(fronts) + choice.back]
        fw, bw = world[choice.front], world[len(fronts) + choice.back]
        diff = fw - bw
        mid = 0.5 * (fw + bw)
        pose = np.array([mid[0], mid[1], math.atan2(diff[1], diff[0])])
        return Detection(pose, (float(fpx[0]), float(fpx[1])), (float(bpx[0]), float(bpx[1])),
                         float(math.hypot(diff[0], diff[1])), choice.reason == "ok", search,
                         choice.reason, choice.pairs)

    def _blobs(self, mask: NDArray[Any], kernel_px: int | None = None,
               min_area_px: int | None = None) -> list[_Blob]:
        """The candidate feet of a mask: its largest components, largest first."""
        import cv2

        k = self.config.kernel_px if kernel_px is None else kernel_px
        min_area = self.config.min_area_px if min_area_px is None else min_area_px
        if k > 1:
            if self._kernel is None:
                self._kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel)
        bx, by, bw, bh = cv2.boundingRect(mask)  # label only where something was found
        if bw == 0 or bh == 0:
            return []
        sub = mask[by:by + bh, bx:bx + bw]
        n, _, stats, centroids = cv2.connectedComponentsWithStats(sub, connectivity=8)
        areas = stats[1:n, cv2.CC_STAT_AREA]
        order = np.argsort(-areas, kind="stable")[:self.config.max_candidates]
        blobs = []
        for c in order[areas[order] >= min_area] + 1:
            x, y, w, h, area = (int(stats[c, i]) for i in range(5))
            blobs.append((float(centroids[c, 0]) + bx, float(centroids[c, 1]) + by,
                          x + bx, y + by, x + bx + w, y + by + h, area))
        return blobs


#: A foot blob: centroid (u, v) and bounding box (x0, y0, x1, y1), crop pixels; area, px.
_Blob = tuple[float, float, int, int, int, int, int]


def _clipped(blob: _Blob, box: tuple[int, int, int, int]) -> bool:
    """Whether a blob touches the border of the searched window (ROI or image)."""
    x0, y0, x1, y1 = box
    bx0, by0, bx1, by1 = blob[2:6]
    return bx0 <= 0 or by0 <= 0 or bx1 >= x1 - x0 or by1 >= y1 - y0

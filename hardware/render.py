"""The synthetic camera: the robot drawn from above through a calibration.

:class:`RobotRenderer` turns a world pose into the BGR image a real camera would see
(foot markers of :class:`RobotAppearance`, imaging defects of :class:`RenderNoise`,
other objects on the floor as :class:`Disc` distractors);
:class:`~hardware.camera.SyntheticSource` streams its frames like any other source.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hardware.calibration import Calibration
from hybrid.checks import check_choice, check_int, check_number
from hybrid.geometry import check_finite, check_positive

__all__ = ["Disc", "RenderNoise", "RobotAppearance", "RobotRenderer", "as_discs", "foot_positions"]

#: A BGR uint8 image (typed loosely: OpenCV returns generic arrays).
Image = NDArray[Any]

#: Which feet an occlusion covers (``None``: none).
OCCLUSIONS = ("front", "back", "both")


@dataclass(frozen=True)
class RobotAppearance:
    """What the robot looks like from above.

    Parameters
    ----------
    foot_spacing_mm : float
        Distance between the centres of the back and front feet, mm.
    foot_radius_mm : float
        Radius of each (disc-shaped) foot marker, mm.
    front_bgr, back_bgr : tuple of int
        Marker colours (BGR); the defaults are red (front) and blue (back).
    floor_bgr : tuple of int
        Floor colour (BGR), of low saturation.
    body_bgr : tuple of int
        Colour of the actuator body between the feet (BGR).
    """

    foot_spacing_mm: float = 24.0
    foot_radius_mm: float = 5.0
    front_bgr: tuple[int, int, int] = (40, 40, 210)
    back_bgr: tuple[int, int, int] = (200, 110, 30)
    floor_bgr: tuple[int, int, int] = (165, 170, 172)
    body_bgr: tuple[int, int, int] = (70, 70, 70)

    def __post_init__(self) -> None:
        check_positive("foot_spacing_mm", self.foot_spacing_mm)
        check_positive("foot_radius_mm", self.foot_radius_mm)
        if 2 * self.foot_radius_mm >= self.foot_spacing_mm:
            raise ValueError("the feet overlap: need 2 * foot_radius_mm < foot_spacing_mm")


@dataclass(frozen=True)
class RenderNoise:
    """Imaging defects of the synthetic camera.

    Parameters
    ----------
    pixel_sigma : float
        Standard deviation of additive per-pixel Gaussian noise, grey levels.
    gain_jitter : float
        Frame-to-frame brightness gain drawn uniformly in ``1 ± gain_jitter``.
    gradient : float
        Relative strength of a fixed illumination gradient across the image.
    blur_sigma_px : float
        Gaussian blur (motion/defocus) standard deviation, px (0: none).
    occlusion : str or None
        ``None``, ``"front"``, ``"back"`` or ``"both"``: cover these feet.
    """

    pixel_sigma: float = 4.0
    gain_jitter: float = 0.08
    gradient: float = 0.15
    blur_sigma_px: float = 0.0
    occlusion: str | None = None

    def __post_init__(self) -> None:
        for name in ("pixel_sigma", "gain_jitter", "gradient", "blur_sigma_px"):
            check_number(name, getattr(self, name), (0.0, math.inf))
        if self.gain_jitter >= 1 or self.gradient >= 1:
            raise ValueError("gain_jitter and gradient must be < 1")
        if self.occlusion is not None:
            check_choice("occlusion", self.occlusion, OCCLUSIONS)


@dataclass(frozen=True)
class Disc:
    """A flat disc lying on the floor (a distractor: anything that is not the robot).

    Parameters
    ----------
    x_mm, y_mm : float
        Centre, world frame, mm.
    radius_mm : float
        Radius, mm (> 0).
    bgr : tuple of int
        Colour (B, G, R), each in [0, 255]; e.g. ``(40, 40, 210)`` is the red of the
        default front foot.
    """

    x_mm: float
    y_mm: float
    radius_mm: float
    bgr: tuple[int, int, int]

    def __post_init__(self) -> None:
        object.__setattr__(self, "x_mm", check_number("x_mm", self.x_mm))
        object.__setattr__(self, "y_mm", check_number("y_mm", self.y_mm))
        object.__setattr__(self, "radius_mm", check_positive("radius_mm", self.radius_mm))
        bgr = tuple(self.bgr) if isinstance(self.bgr, tuple | list) else ()
        if len(bgr) != 3:
            raise ValueError(f"bgr must be three ints (b, g, r), got {self.bgr!r}")
        for name, c in zip("bgr", bgr, strict=True):
            check_int(f"bgr[{name}]", c, 0, 255)
        object.__setattr__(self, "bgr", tuple(int(c) for c in bgr))


#: A distractor given as a :class:`Disc` or as ``(x_mm, y_mm, radius_mm, (b, g, r))``.
DiscLike = Disc | tuple[float, float, float, tuple[int, int, int]]


def as_discs(value: Iterable[DiscLike] | None) -> tuple[Disc, ...]:
    """Distractors as :class:`Disc` objects.

    Parameters
    ----------
    value : iterable or None
        :class:`Disc` objects or ``(x_mm, y_mm, radius_mm, (b, g, r))`` tuples
        (world frame, mm); ``None`` is no distractor.
    """
    if value is None:
        return ()
    if isinstance(value, Disc | str) or not isinstance(value, Iterable):
        raise ValueError(f"distractors must be a list of discs, got {value!r}")
    discs = []
    for k, item in enumerate(value):
        if isinstance(item, Disc):
            discs.append(item)
        elif isinstance(item, tuple | list) and len(item) == 4:
            discs.append(Disc(*item))
        else:
            raise ValueError(f"distractors[{k}] must be a Disc or (x_mm, y_mm, radius_mm, "
                             f"(b, g, r)), got {item!r}")
    return tuple(discs)


def foot_positions(pose_mm: ArrayLike, spacing_mm: float) -> tuple[NDArray[np.float64],
                                                                   NDArray[np.float64]]:
    """Front and back foot centres of a pose (the pose is their midpoint).

    Parameters
    ----------
    pose_mm : array_like, shape (..., 3)
        ``[x, y, theta]``: mm, mm, rad, world frame.
    spacing_mm : float
        Distance between the feet, mm.

    Returns
    -------
    front, back : numpy.ndarray, shape (..., 2)
        World positions, mm.
    """
    pose = check_finite("pose_mm", pose_mm)
    half = 0.5 * check_positive("spacing_mm", spacing_mm)
    offset = half * np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], axis=-1)
    return pose[..., :2] + offset, pose[..., :2] - offset


@dataclass
class RobotRenderer:
    """Draws the robot seen from above through a calibration.

    Parameters
    ----------
    calibration : Calibration
        Pixel ↔ world map; the image size is taken from it.  Lens distortion is
        not simulated (the picture is the undistorted pinhole image).
    appearance : RobotAppearance, optional
    noise : RenderNoise, optional
    noise_seed : int, optional
        Seed of the pixel-noise pool; each frame reads it at an offset drawn from the
        ``rng`` passed to :meth:`render`.
    distractors : sequence, optional
        Objects on the floor drawn in every frame, under the robot: :class:`Disc`
        objects or ``(x_mm, y_mm, radius_mm, (b, g, r))`` tuples (world frame, mm).
        E.g. ``[(120.0, 80.0, 9.0, (40, 40, 210))]`` is a red disc larger than a foot.
        Stored as a tuple of :class:`Disc`; :meth:`render` can override it per frame.
    """

    calibration: Calibration
    appearance: RobotAppearance = field(default_factory=RobotAppearance)
    noise: RenderNoise = field(default_factory=RenderNoise)
    noise_seed: int = 0
    distractors: tuple[Disc, ...] = ()
    _floor: Image | None = field(default=None, init=False, repr=False)
    _pool: tuple[Image, Image] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.distractors = as_discs(self.distractors)

    def _background(self) -> Image:
        if self._floor is None:
            w, h = self.calibration.image_size
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            shade = 1.0 - self.noise.gradient * (0.6 * xx / w + 0.4 * yy / h)
            floor = np.asarray(self.appearance.floor_bgr, np.float32)
            self._floor = np.clip(shade[..., None] * floor, 0, 255).astype(np.uint8)
        return self._floor

    def _noise_pool(self) -> tuple[Image, Image]:
        # Gaussian pixel noise drawn once (from noise_seed) and read at a random offset
        # per frame: fast enough for full-resolution frames, and split into the
        # positive and negative parts so that saturating uint8 adds apply it.
        if self._pool is None:
            w, h = self.calibration.image_size
            gen = np.random.default_rng(self.noise_seed)
            size = w * h * 3 + _POOL_SLACK
            values = np.rint(gen.standard_normal(size, dtype=np.float32) * self.noise.pixel_sigma)
            values = np.clip(values, -255, 255)
            self._pool = (np.maximum(values, 0).astype(np.uint8),
                          np.maximum(-values, 0).astype(np.uint8))
        return self._pool

    def render(self, pose_mm: ArrayLike, rng: np.random.Generator | int | None = None,
               occlusion: str | None = None, *,
               distractors: Iterable[DiscLike] | None = None) -> Image:
        """Render one frame of the robot at a world pose.

        Parameters
        ----------
        pose_mm : array_like, shape (3,)
            ``[x, y, theta]`` in the world frame: mm, mm, rad (CCW).
        rng : numpy.random.Generator or int, optional
            Source of the imaging noise (a seed or a Generator).
        occlusion : str, optional
            Overrides ``noise.occlusion`` for this frame.
        distractors : sequence, optional
            Overrides :attr:`distractors` for this frame (``[]``: none); same form.

        Returns
        -------
        numpy.ndarray, shape (height, width, 3), uint8
            BGR image.
        """
        pose = check_finite("pose_mm", pose_mm)
        if pose.shape != (3,):
            raise ValueError(f"pose_mm must have 3 elements, got shape {pose.shape}")
        discs = as_discs(self.distractors if distractors is None else distractors)
        hidden = self.noise.occlusion if occlusion is None else occlusion
        if hidden is not None:
            check_choice("occlusion", hidden, OCCLUSIONS)
        gen = np.random.default_rng(rng)
        canvas = self._background().copy()
        cal = self.calibration
        for disc in discs:
            centre = cal.world_to_pixel(np.array([disc.x_mm, disc.y_mm]))
            _disc(canvas, centre, disc.radius_mm / cal.mm_per_pixel(centre), disc.bgr)
        self._draw_robot(canvas, pose, hidden)
        return self._degrade(canvas, gen)

    def _draw_robot(self, canvas: Image, pose: NDArray[np.float64], hidden: str | None) -> None:
        """Draw the body and the feet at a world pose, then cover the ``hidden`` feet."""
        import cv2

        app = self.appearance
        front, back = foot_positions(pose, app.foot_spacing_mm)
        cal = self.calibration
        fp, bp = cal.world_to_pixel(front), cal.world_to_pixel(back)
        radius_px = app.foot_radius_mm / cal.mm_per_pixel(0.5 * (fp + bp))
        cv2.line(canvas, _fixed(bp), _fixed(fp), app.body_bgr, max(1, int(radius_px)),
                 cv2.LINE_AA, _SHIFT)
        _disc(canvas, bp, radius_px, app.back_bgr)
        _disc(canvas, fp, radius_px, app.front_bgr)
        for name, centre in (("front", fp), ("back", bp)):
            if hidden in (name, "both"):
                _disc(canvas, centre, 1.6 * radius_px, (60, 60, 60))

    def _degrade(self, canvas: Image, gen: np.random.Generator) -> Image:
        import cv2

        noise = self.noise
        if noise.blur_sigma_px > 0:
            canvas = cv2.GaussianBlur(canvas, (0, 0), noise.blur_sigma_px)
        if noise.gain_jitter > 0:
            gain = 1.0 + gen.uniform(-noise.gain_jitter, noise.gain_jitter)
            canvas = cv2.convertScaleAbs(canvas, alpha=gain)
        if noise.pixel_sigma > 0:
            plus, minus = self._noise_pool()
            start = int(gen.integers(0, _POOL_SLACK))
            n = canvas.size
            canvas = cv2.add(canvas, plus[start:start + n].reshape(canvas.shape))
            canvas = cv2.subtract(canvas, minus[start:start + n].reshape(canvas.shape))
        return np.asarray(canvas, dtype=np.uint8)


#: Number of distinct per-frame offsets into the pixel-noise pool.
_POOL_SLACK = 1 << 16

#: Fractional bits of the sub-pixel coordinates passed to OpenCV's drawing functions.
_SHIFT = 4


def _fixed(p: NDArray[np.float64]) -> tuple[int, int]:
    """A pixel position (u, v) in OpenCV's fixed-point drawing coordinates."""
    scale = 1 << _SHIFT
    return round(p[0] * scale), round(p[1] * scale)


def _disc(canvas: Image, centre_px: NDArray[np.float64], radius_px: float,
          bgr: tuple[int, int, int]) -> None:
    """Draw a filled, anti-aliased disc in place (centre and radius in px)."""
    import cv2

    cv2.circle(canvas, _fixed(centre_px), round(radius_px * (1 << _SHIFT)), bgr, -1,
               cv2.LINE_AA, _SHIFT)

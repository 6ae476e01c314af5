"""Refusals of degenerate, ill-conditioned and mis-oriented calibration references.

Each check raises :class:`CalibrationError` (one line naming the references by their
1-based number); :func:`~hardware.calibration_fit.fit_calibration_report` applies them in
the order it documents, with the thresholds of :class:`CalibrationLimits`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hardware.calibration import _depth, _FloatArray, _homography_jacobian, _points
from hybrid.checks import check_number

__all__ = ["MIN_FLATNESS", "CalibrationError", "CalibrationLimits"]

#: A reference set is refused as nearly collinear when all but one of its references
#: (three of four) lie within this fraction of their largest separation from the line
#: through the two farthest apart (2 %: 4 mm off a 200 mm line).  A homography needs four
#: references with no three on a line; the quantitative test is ``max_noise_gain``.
MIN_FLATNESS = 0.02


class CalibrationError(ValueError):
    """Reference points that cannot give a trustworthy calibration.

    The message is one line naming the problem, the references concerned (numbered from
    1 in the order given) and the offending values.
    """


@dataclass(frozen=True)
class CalibrationLimits:
    """Thresholds of the refusals of :func:`~hardware.calibration_fit.fit_calibration_report`.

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
        references (:func:`~hardware.calibration_fit.noise_gains`).  Default 20:
        well-spread references give 2–8, four references spanning a fifth of the image
        width about 26, a fourth reference 10 mm off a 200 mm line through two others 90.
    max_loo_mm : float or None, optional
        Largest leave-one-out error, mm (more than four references).  None (default):
        twice ``max_residual_mm`` (10 mm): a reference left out is not fitted to itself,
        yet one off by a finger's width is still caught.
    max_loo_gain : float, optional
        A reference is checked by its leave-one-out error only where the other
        references predict it with a noise gain of at most this (default 5); beyond it
        the error mostly measures how weakly the others constrain the map there (four
        corners, the centre and one more point: some 40 at a corner).  Grids of 3 × 2 or
        more give 0.4–3.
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


def _check_noise_gain(gains: _FloatArray, grid_px: _FloatArray, px: _FloatArray,
                      wd: _FloatArray, image_size: tuple[int, int],
                      lim: CalibrationLimits) -> float:
    """The largest of ``gains`` (the noise gains at the raw pixels ``grid_px``), or refuse."""
    import cv2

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


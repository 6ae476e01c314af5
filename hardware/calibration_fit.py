"""Fitting a calibration to reference points, and the evidence that it can be trusted.

The least-squares homography, its noise gain, the leave-one-out errors (each reference
against the map fitted to the others) and :class:`CalibrationReport`.  Six or more
references, spread over the whole image, are recommended: only then do the
leave-one-out errors check every reference.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hardware.calibration import Calibration, _apply, _depth, _FloatArray
from hardware.calibration_checks import (
    MIN_FLATNESS,
    CalibrationError,
    CalibrationLimits,
    _check_flatness,
    _check_fold,
    _check_noise_gain,
    _check_orientation,
    _check_overall_scale,
    _check_scales,
    _check_separation,
    _flattest,
    _reference_arrays,
    _refs,
)
from hybrid.checks import none_if_nan
from hybrid.geometry import check_finite, check_positive

__all__ = ["CalibrationReport", "fit_calibration", "fit_calibration_report", "noise_gains"]

_LOG = logging.getLogger("hardware.calibration")  # the logger name the CLI has always shown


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
        return {
            "references": len(self.residuals_mm),
            "residuals_mm": [float(r) for r in self.residuals_mm],
            "max_residual_mm": float(self.residuals_mm.max()),
            "leave_one_out_mm": [none_if_nan(float(e)) for e in self.leave_one_out_mm],
            "leave_one_out_gain": [none_if_nan(float(g)) for g in self.leave_one_out_gain],
            "leave_one_out_checked": [bool(c) for c in self.checked],
            "max_leave_one_out_mm": none_if_nan(float(self.max_leave_one_out_mm)),
            "noise_gain": none_if_nan(float(self.noise_gain)),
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
       four) to within :data:`~hardware.calibration_checks.MIN_FLATNESS` of their
       extent, in the world or the image;
    4. the map does not fold: all references and the whole image lie on one side of the
       horizon line ``h31 u + h32 v + h33 = 0`` (a twisted quadrilateral, two world
       points swapped, folds it), so the Jacobian determinant has one sign in the image;
    5. that sign is negative, as for a camera looking down with v down and y up (positive:
       a mirrored world axis or swapped u and v);
    6. local scales within ``mm_per_px_range`` and ``max_scale_ratio`` everywhere;
    7. noise gain at most ``max_noise_gain``: the largest standard deviation of the map's
       error anywhere in the image (a 9 × 9 grid, corners included) per unit of
       independent isotropic error at the references (:func:`noise_gains`): unlike
       triangle areas, it grows as the references shrink towards the image centre;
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
    gain = _check_noise_gain(noise_gains(h, src, wd, grid), grid_px, px, wd, undist.image_size,
                             lim)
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


"""Tests of hardware.calibration_fit and hardware.calibration_checks: the refusals of
degenerate and mistaken references (issue finding 3), the noise gain, leave-one-out errors
and the ``calibrate`` command."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_calibration import REF_WORLD, SIZE, W4, _perspective, _pixel_to_world, _project

from hardware.calibration import load_calibration
from hardware.calibration_checks import CalibrationError, CalibrationLimits
from hardware.calibration_fit import fit_calibration, fit_calibration_report, noise_gains


def test_too_few_or_collinear_points_refused():
    _refused(_project(REF_WORLD[:3]), REF_WORLD[:3], "at least 4")
    line = np.array([[0, 0], [1, 1], [2, 2], [3, 3]], float)
    _refused(line * 100 + 20, line * 50, "collinear")


def _refused(pixels: np.ndarray, world: np.ndarray, *patterns: str, **options) -> None:
    """Assert that the fit is refused with one line matching every pattern."""
    with pytest.raises(ValueError) as info:
        fit_calibration(pixels, world, SIZE, **options)
    assert isinstance(info.value, CalibrationError)
    message = str(info.value)
    assert "\n" not in message
    for pattern in patterns:
        assert re.search(pattern, message), (pattern, message)


def test_three_collinear_references_plus_one_refused():
    world = np.array([[0, 0], [100, 0], [200, 0], [100, 150]], float)
    _refused(_project(world), world, "collinear", r"reference 2\b", r"references 1 and 3")


def test_references_collinear_in_the_image_only_refused():
    # A mistyped pixel: reference 4 lands 1 px off the image line through references 1 and 3.
    pixels = _project(W4)
    along = (pixels[2] - pixels[0]) / np.linalg.norm(pixels[2] - pixels[0])
    pixels[3] = (pixels[0] + pixels[2]) / 2 + [-along[1], along[0]]
    _refused(pixels, W4, "collinear in the image", r"reference 4 is 1 px",
             r"references 1 and 3")


def test_two_coincident_references_refused():
    world = np.array([[0, 0], [200, 0], [200, 150], [200, 150]], float)
    _refused(_project(world), world, r"references 3 and 4", r"\b0 mm", "apart")


def test_two_swapped_world_points_refused_as_a_twisted_map():
    _refused(_project(W4), W4[[0, 2, 1, 3]], "twisted|folds", "swapped", "horizon")


def test_mirrored_world_x_refused():
    _refused(_project(REF_WORLD), REF_WORLD * [-1.0, 1.0], "mirrored", "u and v swapped",
             "positive")


def test_swapped_u_and_v_refused():
    _refused(_project(REF_WORLD)[:, ::-1], REF_WORLD, "mirrored", "u and v swapped")


def test_world_in_metres_refused_as_implausible_scale():
    _refused(_project(REF_WORLD), REF_WORLD / 1000.0, "mm/px", "metres", r"0\.01")


def test_two_references_1_6_mm_apart_refused():
    world = np.vstack([REF_WORLD, REF_WORLD[4] + [1.6, 0.0]])
    _refused(_project(world), world, r"references 5 and 7", r"1\.6 mm", "min_separation_mm")


def test_fourth_reference_1_mm_off_a_line_refused():
    world = np.array([[0, 0], [200, 0], [200, 150], [100, 1]], float)
    _refused(_project(world), world, "collinear", r"reference 4 is 1 mm",
             r"references 1 and 2")


def test_one_mistaken_reference_of_six_refused_by_leave_one_out_and_named():
    # Six millimetres off at reference 6: every residual stays under 5 mm, but the map
    # fitted without reference 4 misses it by 11 mm; without reference 6 all others agree.
    world = REF_WORLD.copy()
    world[5] += [6.0, 0.0]
    report = fit_calibration_report(_project(REF_WORLD), world, SIZE,
                                    limits=CalibrationLimits(max_loo_mm=1e3))
    assert report.residuals_mm.max() < 5.0 < 10.0 < report.max_leave_one_out_mm
    _refused(_project(REF_WORLD), world, "leave-one-out", r"reference 4 is 11 mm",
             r"max_loo_mm=10\b", r"without reference 6 the others agree")


def test_a_grossly_mistaken_reference_refused_by_its_residual_and_named():
    world = REF_WORLD.copy()
    world[4] += [30.0, 0.0]
    _refused(_project(REF_WORLD), world, r"reference 5 is \d+(\.\d+)? mm from its world",
             "max_residual_mm=5", r"without reference 5 the others agree within")


def test_references_crowded_in_the_image_centre_refused_by_the_noise_gain():
    # Four references spanning a fifth of the image: every triangle is well shaped and the
    # fit exact, but an error of 1 mm at them becomes about 26 mm at the image corners.
    world = np.array([[50, 40], [150, 40], [150, 110], [50, 110]], float)
    _refused(_project(world), world, "constrain the map poorly", "max_noise_gain=20",
             "six or more")
    report = fit_calibration_report(_project(world), world, SIZE,
                                    limits=CalibrationLimits(max_noise_gain=30.0))
    assert 20.0 < report.noise_gain < 30.0


def test_horizon_crossing_the_image_refused():
    # A map whose horizon line w = 0 runs down the image at u = 600 (the references keep
    # left of it): it is not one-to-one over the image, although it fits them exactly.
    h = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 480.0], [-1.0 / 600.0, 0.0, 1.0]])
    px = np.array([[50, 50], [300, 60], [320, 400], [60, 420], [200, 240], [100, 300]], float)
    _refused(px, _pixel_to_world(h, px), "horizon line", "crosses the image",
             r"pixel \(6[0-3]\d, ")


def test_strongly_varying_scale_refused():
    # Horizon outside the image, but the scale grows fivefold from left to right.
    h = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 480.0], [-1.0 / 800.0, 0.0, 1.0]])
    px = np.array([[50, 50], [300, 60], [600, 400], [60, 420], [200, 240], [500, 300]], float)
    _refused(px, _pixel_to_world(h, px), "scale varies", "max_scale_ratio=4")


def test_four_references_fit_exactly_and_warn(caplog):
    with caplog.at_level("WARNING", logger="hardware.calibration"):
        report = fit_calibration_report(_project(W4), W4, SIZE)
    assert "exact" in caplog.text and "six or more" in caplog.text
    assert report.warnings and "six or more" in report.warnings[0]
    assert np.isnan(report.leave_one_out_mm).all() and not report.checked.any()
    assert report.residuals_mm.max() < 1e-3


def test_limits_are_checked_and_can_be_loosened():
    for bad, name in (({"min_separation_mm": -1.0}, "min_separation_mm"),
                      ({"mm_per_px_range": (5.0, 1.0)}, r"mm_per_px_range\[1\]"),
                      ({"mm_per_px_range": (1.0,)}, "mm_per_px_range"),
                      ({"max_scale_ratio": 0.5}, "max_scale_ratio"),
                      ({"max_noise_gain": float("nan")}, "max_noise_gain"),
                      ({"max_loo_mm": 0.0}, "max_loo_mm")):
        with pytest.raises(ValueError, match=name):
            CalibrationLimits(**bad)
    with pytest.raises(TypeError, match="limits"):
        fit_calibration(_project(W4), W4, SIZE, limits={"max_noise_gain": 30})  # type: ignore
    world = np.vstack([REF_WORLD, REF_WORLD[4] + [1.6, 0.0]])
    loose = CalibrationLimits(min_separation_mm=1.0, min_separation_px=1.0)
    assert fit_calibration(_project(world), world, SIZE, limits=loose).orientation_sign == -1
    # A deliberately tiny world unit is accepted once the limits say so.
    tiny = CalibrationLimits(mm_per_px_range=(1e-4, 1.0), min_separation_mm=1e-3)
    small = fit_calibration(_project(REF_WORLD), REF_WORLD / 1000, SIZE, limits=tiny)
    full = fit_calibration(_project(REF_WORLD), REF_WORLD, SIZE)
    assert small.mm_per_pixel() == pytest.approx(full.mm_per_pixel() / 1000, rel=1e-6)


# --- an independent least-squares homography (numpy only) ----------------------------------


def _similarity_normaliser(points: np.ndarray) -> np.ndarray:
    centre = points.mean(axis=0)
    s = math.sqrt(2.0) / np.linalg.norm(points - centre, axis=1).mean()
    return np.array([[s, 0.0, -s * centre[0]], [0.0, s, -s * centre[1]], [0.0, 0.0, 1.0]])


def _own_homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """src → dst minimising the squared distances in dst: normalised DLT, then Gauss-Newton."""
    ts, td = _similarity_normaliser(src), _similarity_normaliser(dst)
    a = _pixel_to_world(ts, src)
    b = _pixel_to_world(td, dst)
    p, zero = np.column_stack([a, np.ones(len(a))]), np.zeros((len(a), 3))
    rows = np.empty((2 * len(a), 9))
    rows[0::2] = np.hstack([-p, zero, b[:, :1] * p])
    rows[1::2] = np.hstack([zero, -p, b[:, 1:] * p])
    h = np.linalg.svd(rows)[2][-1].reshape(3, 3)
    for _ in range(15):  # Gauss-Newton on the distances in the normalised dst frame
        w = p @ h[2]
        mapped = (p @ h[:2].T) / w[:, None]
        jac = np.zeros((2 * len(a), 9))
        jac[0::2, 0:3] = p / w[:, None]
        jac[0::2, 6:9] = -mapped[:, :1] * p / w[:, None]
        jac[1::2, 3:6] = p / w[:, None]
        jac[1::2, 6:9] = -mapped[:, 1:] * p / w[:, None]
        step = np.linalg.lstsq(jac, (b - mapped).reshape(-1), rcond=None)[0]
        h = h + step.reshape(3, 3)
        h /= np.linalg.norm(h)
        if np.linalg.norm(step) < 1e-13:
            break
    return np.linalg.inv(td) @ h @ ts


def _own_leave_one_out(px: np.ndarray, world: np.ndarray) -> np.ndarray:
    out = []
    for i in range(len(px)):
        keep = np.arange(len(px)) != i
        h = _own_homography(px[keep], world[keep])
        out.append(np.linalg.norm(_pixel_to_world(h, px[i:i + 1])[0] - world[i]))
    return np.array(out)


def test_noise_gain_predicts_the_spread_of_refitted_maps():
    # Monte Carlo: perturb the world references by sigma, refit (independently of cv2), and
    # compare the largest standard deviation of the fitted map with the predicted gain.
    rng = np.random.default_rng(11)
    sigma = 0.01
    for world in (W4, REF_WORLD, np.array([[0, 0], [200, 0], [200, 150], [100, 40]], float)):
        px = _project(world)
        probes = np.array([[0.0, 0.0], [639.0, 479.0], [320.0, 240.0], *px[:1]])
        h_true = np.linalg.inv(_perspective())
        gains = noise_gains(h_true, px, world, probes)
        maps = np.array([_pixel_to_world(_own_homography(px, world + rng.normal(0, sigma,
                                                                             world.shape)),
                                         probes) for _ in range(400)])
        for k in range(len(probes)):
            spread = np.sqrt(np.linalg.eigvalsh(np.cov(maps[:, k].T))[-1]) / sigma
            assert spread == pytest.approx(gains[k], rel=0.15), (world, k)
    assert noise_gains(h_true, _project(W4), W4, _project(W4)) == pytest.approx(1.0, abs=1e-6)


def _downward_camera(scale: float, angle: float, tilt: tuple[float, float],
                     size: tuple[int, int], shift: tuple[float, float]) -> np.ndarray:
    """Pixel → world map of a camera looking down: rotation, scale, a little perspective."""
    w, h = size
    centre = np.array([[1.0, 0.0, -w / 2], [0.0, 1.0, -h / 2], [0.0, 0.0, 1.0]])
    persp = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2 * tilt[0] / w, 2 * tilt[1] / h, 1.0]])
    c, s = math.cos(angle), math.sin(angle)
    similar = np.array([[scale * c, scale * s, shift[0]],   # x = s R (u', -v')
                        [scale * s, -scale * c, shift[1]],
                        [0.0, 0.0, 1.0]])
    return similar @ persp @ centre


def _jittered_grid(shape: tuple[int, int], size: tuple[int, int], seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    fu, fv = np.meshgrid(np.linspace(0.08, 0.92, shape[0]), np.linspace(0.08, 0.92, shape[1]))
    frac = np.column_stack([fu.ravel(), fv.ravel()]) + rng.uniform(-0.03, 0.03,
                                                                     (fu.size, 2))
    return frac * np.array(size, float)


CAMERAS = st.tuples(
    st.floats(0.1, 5.0), st.floats(-math.pi, math.pi),
    st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1)),
    st.sampled_from([(640, 480), (1280, 1024), (2448, 2048)]),
    st.tuples(st.floats(-500.0, 500.0), st.floats(-500.0, 500.0)),
)


@settings(max_examples=30, deadline=None)
@given(CAMERAS, st.sampled_from([(2, 2), (3, 2), (2, 3), (3, 3), (4, 3)]),
       st.integers(0, 2**31 - 1))
def test_well_conditioned_references_of_a_downward_camera_are_accepted(camera, shape, seed):
    scale, angle, tilt, size, shift = camera
    h = _downward_camera(scale, angle, tilt, size, shift)
    px = _jittered_grid(shape, size, seed)
    report = fit_calibration_report(px, _pixel_to_world(h, px), size)
    cal = report.calibration
    assert cal.orientation_sign == -1 and cal.image_size == size
    fresh = np.random.default_rng(seed).uniform([0, 0], size, (200, 2))
    error = np.linalg.norm(cal.pixel_to_world(fresh) - _pixel_to_world(h, fresh), axis=1)
    assert error.max() < 1e-3 * scale  # a thousandth of a pixel
    assert report.noise_gain < 10.0
    assert bool(report.warnings) == (len(px) == 4)
    if len(px) > 4:
        assert report.checked.all() and report.max_leave_one_out_mm < 1e-3 * scale


@settings(max_examples=20, deadline=None)
@given(CAMERAS, st.sampled_from([(3, 2), (2, 3), (3, 3), (4, 3)]), st.integers(0, 2**31 - 1))
def test_leave_one_out_errors_equal_an_independent_computation(camera, shape, seed):
    scale, angle, tilt, size, shift = camera
    h = _downward_camera(scale, angle, tilt, size, shift)
    rng = np.random.default_rng(seed)
    px = _jittered_grid(shape, size, seed) + rng.normal(0.0, 0.1, (shape[0] * shape[1], 2))
    world = _pixel_to_world(h, _jittered_grid(shape, size, seed))
    report = fit_calibration_report(px, world, size)
    np.testing.assert_allclose(report.leave_one_out_mm, _own_leave_one_out(px, world),
                               rtol=1e-6, atol=1e-6 * scale)
    # and the map is as good at fresh points as its noise gain predicts (0.1 px of noise)
    fresh = rng.uniform([0, 0], size, (200, 2))
    error = np.linalg.norm(report.calibration.pixel_to_world(fresh) - _pixel_to_world(h, fresh),
                           axis=1)
    assert error.max() < 6.0 * report.noise_gain * 0.1 * 1.3 * scale


def _spec(world: np.ndarray, pixels: np.ndarray, fmt: str = ".1f") -> str:
    """``--points`` of the calibrate command: ``u,v,x,y;...``, pixels formatted by ``fmt``."""
    return ";".join(f"{u:{fmt}},{v:{fmt}},{x:g},{y:g}"
                    for (u, v), (x, y) in zip(pixels, world, strict=True))


def _cli(tmp_path, capsys, points: str, out: str, *extra: str):
    import cv2

    from hybrid.cli import main

    image = tmp_path / "floor.png"
    if not image.exists():
        cv2.imwrite(str(image), np.zeros((480, 640, 3), np.uint8))
    code = main(["calibrate", "--image", str(image), "--points", points, "--out",
                 str(tmp_path / out), *extra])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_calibrate_writes_a_loadable_file(tmp_path, capsys):
    px = _project(REF_WORLD)
    code, out, _ = _cli(tmp_path, capsys, _spec(REF_WORLD, px, ""), "cal.toml", "--json")
    assert code == 0
    reply = json.loads(out)
    assert reply["references"] == len(REF_WORLD) and reply["max_residual_mm"] < 1e-3
    cal = load_calibration(tmp_path / "cal.toml")
    np.testing.assert_allclose(cal.pixel_to_world(px), REF_WORLD, atol=1e-3)
    csv = tmp_path / "refs.csv"
    csv.write_text("u,v,x,y\n" + _spec(REF_WORLD, px, "").replace(";", "\n"))
    assert _cli(tmp_path, capsys, str(csv), "c.json")[0] == 0
    assert _cli(tmp_path, capsys, "1,2,3,4;5,6,7,8", "cal.toml")[0] == 2


def test_cli_calibrate_refusal_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    code, out, err = _cli(tmp_path, capsys, _spec(REF_WORLD * [-1.0, 1.0], _project(REF_WORLD)),
                          "cal.toml")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("softdubins calibrate: error: the fitted "
                                                   "map is mirrored"), err
    assert "u and v swapped" in err
    assert not (tmp_path / "cal.toml").exists()
    off_image = _project(W4) + np.array([[0, 0], [0, 0], [0, 0], [500, 0]])
    code, _, err = _cli(tmp_path, capsys, _spec(W4, off_image), "cal.toml")
    assert code == 2 and err.startswith("softdubins calibrate: error: --points: reference 4 "
                                        "at pixel (")
    assert not (tmp_path / "cal.toml").exists()


def test_cli_calibrate_reports_leave_one_out_errors_of_six_references(tmp_path, capsys):
    # A 3 x 2 grid of references, pixels typed to 0.1 px: every one is checked.
    world = np.array([[x, y] for y in (0, 150) for x in (0, 100, 200)], float)
    pixels = np.round(_project(world), 1)
    code, out, _ = _cli(tmp_path, capsys, _spec(world, pixels), "cal.json", "--json")
    assert code == 0
    reply = json.loads(out)
    report = fit_calibration_report(pixels, world, SIZE)
    assert len(reply["leave_one_out_mm"]) == 6 and all(reply["leave_one_out_checked"])
    np.testing.assert_allclose(reply["leave_one_out_mm"], report.leave_one_out_mm, rtol=1e-9)
    assert reply["max_leave_one_out_mm"] == pytest.approx(report.leave_one_out_mm.max())
    assert 0.0 < reply["max_leave_one_out_mm"] < 1.0 and reply["warnings"] == []
    np.testing.assert_allclose(reply["residuals_mm"], report.residuals_mm, rtol=1e-9)
    assert load_calibration(tmp_path / "cal.json").orientation_sign == -1
    code, out, _ = _cli(tmp_path, capsys, _spec(world, pixels), "cal.toml")
    assert code == 0 and "max leave-one-out error" in out and "warning" not in out


def test_cli_calibrate_four_references_warn_and_recommend_six(tmp_path, capsys):
    code, out, _ = _cli(tmp_path, capsys, _spec(W4, _project(W4)), "cal.toml")
    assert code == 0 and (tmp_path / "cal.toml").exists()
    assert "warning: exactly 4 references: the fit is exact" in out and "six or more" in out
    code, out, _ = _cli(tmp_path, capsys, _spec(W4, _project(W4)), "cal.json", "--json")
    assert json.loads(out)["leave_one_out_mm"] == [None] * 4
    assert "six or more" in json.loads(out)["warnings"][0]

"""Tests of hardware.calibration: homography fit, y-axis flip, undistortion, files."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware import calibration as calibration_module
from hardware.calibration import (
    Calibration,
    fit_calibration,
    load_calibration,
    normalise_pose,
    save_calibration,
    scale_calibration,
)

SIZE = (640, 480)


def _perspective() -> np.ndarray:
    # An independent camera model: world plane (mm) -> pixels through K [r1 r2 t].
    k = np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]])
    tilt = math.radians(8)
    rx = np.array([[1, 0, 0], [0, math.cos(tilt), -math.sin(tilt)],
                   [0, math.sin(tilt), math.cos(tilt)]])
    flip = np.diag([1.0, -1.0, -1.0])  # camera looks down: image v grows as world y falls
    r = rx @ flip
    t = np.array([-100.0, 80.0, 600.0])
    return k @ np.column_stack([r[:, 0], r[:, 1], t])


def _project(world: np.ndarray) -> np.ndarray:
    h = _perspective()
    hom = np.column_stack([world, np.ones(len(world))]) @ h.T
    return hom[:, :2] / hom[:, 2:3]


REF_WORLD = np.array([[0, 0], [200, 0], [200, 150], [0, 150], [100, 75], [50, 120]], float)


def test_fit_recovers_perspective_map_on_fresh_points():
    cal = fit_calibration(_project(REF_WORLD), REF_WORLD, SIZE)
    rng = np.random.default_rng(3)
    fresh = rng.uniform([0, 0], [200, 150], size=(200, 2))
    np.testing.assert_allclose(cal.pixel_to_world(_project(fresh)), fresh, atol=1e-4)
    np.testing.assert_allclose(cal.world_to_pixel(fresh), _project(fresh), atol=1e-4)


def test_image_down_is_world_down_and_headings_ccw():
    cal = scale_calibration(0.5, SIZE)
    a, b = cal.pixel_to_world(np.array([[100.0, 300.0], [100.0, 200.0]]))
    assert b[1] > a[1]  # moving up the picture (v decreasing) is +y in the world
    assert cal.pixel_to_world(np.array([0.0, 480.0])) == pytest.approx([0.0, 0.0])
    # A point right of and above another: heading 45° CCW in the world frame.
    p, q = cal.pixel_to_world(np.array([[10.0, 10.0], [20.0, 0.0]]))
    assert math.atan2(q[1] - p[1], q[0] - p[0]) == pytest.approx(math.pi / 4)


def test_too_few_or_collinear_points_refused():
    with pytest.raises(ValueError, match="at least 4"):
        fit_calibration(_project(REF_WORLD[:3]), REF_WORLD[:3], SIZE)
    line = np.array([[0, 0], [1, 1], [2, 2], [3, 3]], float)
    with pytest.raises(ValueError, match="collinear"):
        fit_calibration(line * 100 + 20, line * 50, SIZE)


def test_bad_values_refused():
    with pytest.raises(ValueError, match="finite"):
        fit_calibration(np.full((4, 2), np.nan), REF_WORLD[:4], SIZE)
    with pytest.raises(ValueError, match="invertible"):
        Calibration(np.zeros((3, 3)), SIZE)
    with pytest.raises(ValueError, match="image_size"):
        Calibration(np.eye(3), (0, 10))
    with pytest.raises(ValueError, match="rmin_mm"):
        normalise_pose([1.0, 2.0, 0.0], 0.0)


def test_undistortion_corrects_radial_distortion():
    import cv2

    k = np.array([[700.0, 0, 320], [0, 700.0, 240], [0, 0, 1]])
    dist = np.array([-0.25, 0.08, 0.0, 0.0, 0.0])
    ideal = scale_calibration(0.4, SIZE, origin_px=(320, 240))
    world = np.array([[x, y] for x in (-100, -50, 0, 50, 100) for y in (-80, 0, 80)], float)
    undist_px = ideal.world_to_pixel(world)
    # Distort the ideal pixels with OpenCV's forward model (normalised coords -> pixels).
    norm = (undist_px - [320, 240]) / 700.0
    obj = np.column_stack([norm, np.ones(len(norm))]).reshape(-1, 1, 3)
    raw, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), k, dist)
    raw = raw.reshape(-1, 2)
    plain = fit_calibration(raw, world, SIZE, max_residual_mm=50)
    fixed = fit_calibration(raw, world, SIZE, camera_matrix=k, dist_coeffs=dist)
    err_plain = np.abs(plain.pixel_to_world(raw) - world).max()
    err_fixed = np.abs(fixed.pixel_to_world(raw) - world).max()
    assert err_fixed < 1e-3 < err_plain


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_save_load_roundtrip(tmp_path, suffix):
    k = np.array([[700.0, 0, 320], [0, 700.0, 240], [0, 0, 1]])
    cal = fit_calibration(_project(REF_WORLD), REF_WORLD, SIZE, camera_matrix=k,
                          dist_coeffs=np.array([0.01, 0.0, 0.0, 0.0]), max_residual_mm=50)
    path = save_calibration(cal, tmp_path / f"cal{suffix}", reference={"note": "test"})
    back = load_calibration(path)
    np.testing.assert_allclose(back.homography, cal.homography)
    np.testing.assert_allclose(back.camera_matrix, cal.camera_matrix)
    assert back.image_size == SIZE


def test_load_refuses_invalid_files(tmp_path):
    good = scale_calibration(1.0, SIZE).to_dict()
    cases = {
        "kind": {**good, "kind": "something"},
        "version": {**good, "format_version": 99},
        "unknown": {**good, "extra": 1},
        "shape": {**good, "homography": [[1, 0], [0, 1]]},
        "nan": {**good, "homography": [[1, 0, 0], [0, 1, 0], [0, 0, float("nan")]]},
        "size": {**good, "image_size": [640]},
    }
    for name, data in cases.items():
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(data))
        with pytest.raises((ValueError, TypeError)):
            load_calibration(path)
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(ValueError, match="malformed"):
        load_calibration(tmp_path / "broken.json")
    with pytest.raises(ValueError, match=r"json or \.toml"):
        save_calibration(scale_calibration(1.0, SIZE), tmp_path / "cal.yaml")


@settings(max_examples=50, deadline=None)
@given(st.floats(0.05, 5.0), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-7, 7),
       st.floats(1.0, 500.0))
def test_normalise_divides_lengths_only(scale, x, y, theta, rmin):
    del scale
    out = normalise_pose([x, y, theta], rmin)
    assert out[0] * rmin == pytest.approx(x) and out[1] * rmin == pytest.approx(y)
    assert out[2] == theta


@settings(max_examples=50, deadline=None)
@given(st.floats(0.05, 5.0), st.floats(0, 640), st.floats(0, 480))
def test_pixel_world_roundtrip(scale, u, v):
    cal = scale_calibration(scale, SIZE, origin_px=(100.0, 400.0))
    px = np.array([u, v])
    np.testing.assert_allclose(cal.world_to_pixel(cal.pixel_to_world(px)), px, atol=1e-6)
    assert cal.mm_per_pixel(px) == pytest.approx(scale)


def test_cli_calibrate_writes_a_loadable_file(tmp_path, capsys):
    import cv2

    from hybrid.cli import main

    cv2.imwrite(str(tmp_path / "floor.png"), np.zeros((480, 640, 3), np.uint8))
    px = _project(REF_WORLD)
    spec = ";".join(f"{u},{v},{x},{y}" for (u, v), (x, y) in zip(px, REF_WORLD, strict=True))
    out = tmp_path / "cal.toml"
    code = main(["calibrate", "--image", str(tmp_path / "floor.png"), "--points", spec,
                 "--out", str(out), "--json"])
    assert code == 0
    reply = json.loads(capsys.readouterr().out)
    assert reply["references"] == len(REF_WORLD) and reply["max_residual_mm"] < 1e-3
    cal = load_calibration(out)
    np.testing.assert_allclose(cal.pixel_to_world(px), REF_WORLD, atol=1e-3)
    csv = tmp_path / "refs.csv"
    csv.write_text("u,v,x,y\n" + spec.replace(";", "\n"))
    assert main(["calibrate", "--image", str(tmp_path / "floor.png"), "--points", str(csv),
                 "--out", str(tmp_path / "c.json")]) == 0
    assert main(["calibrate", "--image", str(tmp_path / "floor.png"), "--points",
                 "1,2,3,4;5,6,7,8", "--out", str(out)]) == 2


# --- refusals of degenerate and mistaken references (issue finding 3) -----------------------

W4 = REF_WORLD[:4]


def _refused(pixels: np.ndarray, world: np.ndarray, *patterns: str, **options) -> str:
    """Assert that the fit is refused with one line matching every pattern; return it."""
    with pytest.raises(ValueError) as info:
        fit_calibration(pixels, world, SIZE, **options)
    assert isinstance(info.value, calibration_module.CalibrationError)
    message = str(info.value)
    assert "\n" not in message
    for pattern in patterns:
        assert re.search(pattern, message), (pattern, message)
    return message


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
    report = calibration_module.fit_calibration_report(
        _project(REF_WORLD), world, SIZE, limits=calibration_module.CalibrationLimits(
            max_loo_mm=1e3))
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
    limits = calibration_module.CalibrationLimits(max_noise_gain=30.0)
    report = calibration_module.fit_calibration_report(_project(world), world, SIZE,
                                                       limits=limits)
    assert 20.0 < report.noise_gain < 30.0


def _pixel_to_world(h: np.ndarray, px: np.ndarray) -> np.ndarray:
    hom = np.column_stack([px, np.ones(len(px))]) @ h.T
    return hom[:, :2] / hom[:, 2:3]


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
        report = calibration_module.fit_calibration_report(_project(W4), W4, SIZE)
    assert "exact" in caplog.text and "six or more" in caplog.text
    assert report.warnings and "six or more" in report.warnings[0]
    assert np.isnan(report.leave_one_out_mm).all() and not report.checked.any()
    assert report.residuals_mm.max() < 1e-3


def test_limits_are_checked_and_can_be_loosened():
    limits = calibration_module.CalibrationLimits
    for bad, name in (({"min_separation_mm": -1.0}, "min_separation_mm"),
                      ({"mm_per_px_range": (5.0, 1.0)}, r"mm_per_px_range\[1\]"),
                      ({"mm_per_px_range": (1.0,)}, "mm_per_px_range"),
                      ({"max_scale_ratio": 0.5}, "max_scale_ratio"),
                      ({"max_noise_gain": float("nan")}, "max_noise_gain"),
                      ({"max_loo_mm": 0.0}, "max_loo_mm")):
        with pytest.raises(ValueError, match=name):
            limits(**bad)
    with pytest.raises(TypeError, match="limits"):
        fit_calibration(_project(W4), W4, SIZE, limits={"max_noise_gain": 30})  # type: ignore
    world = np.vstack([REF_WORLD, REF_WORLD[4] + [1.6, 0.0]])
    loose = limits(min_separation_mm=1.0, min_separation_px=1.0)
    assert fit_calibration(_project(world), world, SIZE, limits=loose).orientation_sign == -1
    # A deliberately tiny world unit is accepted once the limits say so.
    tiny = limits(mm_per_px_range=(1e-4, 1.0), min_separation_mm=1e-3)
    small = fit_calibration(_project(REF_WORLD), REF_WORLD / 1000, SIZE, limits=tiny)
    full = fit_calibration(_project(REF_WORLD), REF_WORLD, SIZE)
    assert small.mm_per_pixel() == pytest.approx(full.mm_per_pixel() / 1000, rel=1e-6)


def test_orientation_sign_and_jacobian():
    ideal = scale_calibration(0.5, SIZE)
    corners = np.array([[0, 0], [639, 0], [639, 479], [0, 479], [320, 240]], float)
    assert ideal.orientation_sign == -1
    np.testing.assert_allclose(ideal.jacobian_det(corners), -0.25)
    np.testing.assert_allclose(ideal.jacobian(corners[0]), [[0.5, 0.0], [0.0, -0.5]])
    mirrored = Calibration(ideal.homography @ np.diag([-1.0, 1.0, 1.0]), SIZE)
    assert mirrored.orientation_sign == 1 and np.all(mirrored.jacobian_det(corners) > 0)
    # The Jacobian is the derivative of pixel_to_world, lens undistortion included.
    k = np.array([[700.0, 0, 320], [0, 700.0, 240], [0, 0, 1]])
    cal = fit_calibration(_project(REF_WORLD), REF_WORLD, SIZE, camera_matrix=k,
                          dist_coeffs=np.array([-0.2, 0.05, 0.0, 0.0]), max_residual_mm=50)
    assert cal.orientation_sign == -1
    step = 1e-3
    for p in corners:
        numeric = np.column_stack([
            (cal.pixel_to_world(p + d) - cal.pixel_to_world(p - d)) / (2 * step)
            for d in (np.array([step, 0.0]), np.array([0.0, step]))])
        np.testing.assert_allclose(cal.jacobian(p), numeric, rtol=2e-3, atol=1e-6)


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
    one, zero = np.ones(len(a)), np.zeros((len(a), 3))
    p = np.column_stack([a, one])
    rows = np.empty((2 * len(a), 9))
    rows[0::2] = np.hstack([-p, zero, b[:, :1] * p])
    rows[1::2] = np.hstack([zero, -p, b[:, 1:] * p])
    h = np.linalg.svd(rows)[2][-1].reshape(3, 3)
    for _ in range(15):  # Gauss-Newton on the distances in the normalised dst frame
        p = np.column_stack([a, np.ones(len(a))])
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
        gains = calibration_module.noise_gains(h_true, px, world, probes)
        maps = np.array([_pixel_to_world(_own_homography(px, world + rng.normal(0, sigma,
                                                                             world.shape)),
                                         probes) for _ in range(400)])
        for k in range(len(probes)):
            spread = np.sqrt(np.linalg.eigvalsh(np.cov(maps[:, k].T))[-1]) / sigma
            assert spread == pytest.approx(gains[k], rel=0.15), (world, k)
    assert calibration_module.noise_gains(h_true, _project(W4), W4,
                                          _project(W4)) == pytest.approx(1.0, abs=1e-6)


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
    report = calibration_module.fit_calibration_report(px, _pixel_to_world(h, px), size)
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
    report = calibration_module.fit_calibration_report(px, world, size)
    np.testing.assert_allclose(report.leave_one_out_mm, _own_leave_one_out(px, world),
                               rtol=1e-6, atol=1e-6 * scale)
    # and the map is as good at fresh points as its noise gain predicts (0.1 px of noise)
    fresh = rng.uniform([0, 0], size, (200, 2))
    error = np.linalg.norm(report.calibration.pixel_to_world(fresh) - _pixel_to_world(h, fresh),
                           axis=1)
    assert error.max() < 6.0 * report.noise_gain * 0.1 * 1.3 * scale


def _cli(tmp_path, capsys, world: np.ndarray, pixels: np.ndarray, out: str, *extra: str):
    import cv2

    from hybrid.cli import main

    image = tmp_path / "floor.png"
    if not image.exists():
        cv2.imwrite(str(image), np.zeros((480, 640, 3), np.uint8))
    spec = ";".join(f"{u:.1f},{v:.1f},{x:g},{y:g}"
                    for (u, v), (x, y) in zip(pixels, world, strict=True))
    code = main(["calibrate", "--image", str(image), "--points", spec, "--out",
                 str(tmp_path / out), *extra])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_calibrate_refusal_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    code, out, err = _cli(tmp_path, capsys, REF_WORLD * [-1.0, 1.0], _project(REF_WORLD),
                          "cal.toml")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("softdubins calibrate: error: the fitted "
                                                   "map is mirrored"), err
    assert "u and v swapped" in err
    assert not (tmp_path / "cal.toml").exists()
    off_image = _project(W4) + np.array([[0, 0], [0, 0], [0, 0], [500, 0]])
    code, _, err = _cli(tmp_path, capsys, W4, off_image, "cal.toml")
    assert code == 2 and err.startswith("softdubins calibrate: error: --points: reference 4 "
                                        "at pixel (")
    assert not (tmp_path / "cal.toml").exists()


def test_cli_calibrate_reports_leave_one_out_errors_of_six_references(tmp_path, capsys):
    # A 3 x 2 grid of references, pixels typed to 0.1 px: every one is checked.
    world = np.array([[x, y] for y in (0, 150) for x in (0, 100, 200)], float)
    pixels = np.round(_project(world), 1)
    code, out, _ = _cli(tmp_path, capsys, world, pixels, "cal.json", "--json")
    assert code == 0
    reply = json.loads(out)
    report = calibration_module.fit_calibration_report(pixels, world, SIZE)
    assert len(reply["leave_one_out_mm"]) == 6 and all(reply["leave_one_out_checked"])
    np.testing.assert_allclose(reply["leave_one_out_mm"], report.leave_one_out_mm, rtol=1e-9)
    assert reply["max_leave_one_out_mm"] == pytest.approx(report.leave_one_out_mm.max())
    assert 0.0 < reply["max_leave_one_out_mm"] < 1.0 and reply["warnings"] == []
    np.testing.assert_allclose(reply["residuals_mm"], report.residuals_mm, rtol=1e-9)
    assert load_calibration(tmp_path / "cal.json").orientation_sign == -1
    code, out, _ = _cli(tmp_path, capsys, world, pixels, "cal.toml")
    assert code == 0 and "max leave-one-out error" in out and "warning" not in out


def test_cli_calibrate_four_references_warn_and_recommend_six(tmp_path, capsys):
    code, out, _ = _cli(tmp_path, capsys, W4, _project(W4), "cal.toml")
    assert code == 0 and (tmp_path / "cal.toml").exists()
    assert "warning: exactly 4 references: the fit is exact" in out and "six or more" in out
    code, out, _ = _cli(tmp_path, capsys, W4, _project(W4), "cal.json", "--json")
    assert json.loads(out)["leave_one_out_mm"] == [None] * 4
    assert "six or more" in json.loads(out)["warnings"][0]

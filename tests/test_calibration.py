"""Tests of hardware.calibration: the pixel ↔ world map, y-axis flip, undistortion, files
(test_calibration_fit.py shares the camera model and the reference sets defined here)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.calibration import (
    Calibration,
    load_calibration,
    normalise_pose,
    save_calibration,
    scale_calibration,
)
from hardware.calibration_fit import fit_calibration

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


def _pixel_to_world(h: np.ndarray, px: np.ndarray) -> np.ndarray:
    hom = np.column_stack([px, np.ones(len(px))]) @ h.T
    return hom[:, :2] / hom[:, 2:3]


def _project(world: np.ndarray) -> np.ndarray:
    return _pixel_to_world(_perspective(), world)


REF_WORLD = np.array([[0, 0], [200, 0], [200, 150], [0, 150], [100, 75], [50, 120]], float)
W4 = REF_WORLD[:4]
K = np.array([[700.0, 0, 320], [0, 700.0, 240], [0, 0, 1]])  # lens intrinsics, px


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


def test_bad_values_refused():
    with pytest.raises(ValueError, match="finite"):
        fit_calibration(np.full((4, 2), np.nan), W4, SIZE)
    with pytest.raises(ValueError, match="invertible"):
        Calibration(np.zeros((3, 3)), SIZE)
    with pytest.raises(ValueError, match="image_size"):
        Calibration(np.eye(3), (0, 10))
    with pytest.raises(ValueError, match="rmin_mm"):
        normalise_pose([1.0, 2.0, 0.0], 0.0)


def test_undistortion_corrects_radial_distortion():
    import cv2

    dist = np.array([-0.25, 0.08, 0.0, 0.0, 0.0])
    ideal = scale_calibration(0.4, SIZE, origin_px=(320, 240))
    world = np.array([[x, y] for x in (-100, -50, 0, 50, 100) for y in (-80, 0, 80)], float)
    undist_px = ideal.world_to_pixel(world)
    # Distort the ideal pixels with OpenCV's forward model (normalised coords -> pixels).
    norm = (undist_px - [320, 240]) / 700.0
    obj = np.column_stack([norm, np.ones(len(norm))]).reshape(-1, 1, 3)
    raw, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), K, dist)
    raw = raw.reshape(-1, 2)
    plain = fit_calibration(raw, world, SIZE, max_residual_mm=50)
    fixed = fit_calibration(raw, world, SIZE, camera_matrix=K, dist_coeffs=dist)
    err_plain = np.abs(plain.pixel_to_world(raw) - world).max()
    err_fixed = np.abs(fixed.pixel_to_world(raw) - world).max()
    assert err_fixed < 1e-3 < err_plain


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_save_load_roundtrip(tmp_path, suffix):
    cal = fit_calibration(_project(REF_WORLD), REF_WORLD, SIZE, camera_matrix=K,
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
@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-7, 7), st.floats(1.0, 500.0))
def test_normalise_divides_lengths_only(x, y, theta, rmin):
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


def test_orientation_sign_and_jacobian():
    ideal = scale_calibration(0.5, SIZE)
    corners = np.array([[0, 0], [639, 0], [639, 479], [0, 479], [320, 240]], float)
    assert ideal.orientation_sign == -1
    np.testing.assert_allclose(ideal.jacobian_det(corners), -0.25)
    np.testing.assert_allclose(ideal.jacobian(corners[0]), [[0.5, 0.0], [0.0, -0.5]])
    mirrored = Calibration(ideal.homography @ np.diag([-1.0, 1.0, 1.0]), SIZE)
    assert mirrored.orientation_sign == 1 and np.all(mirrored.jacobian_det(corners) > 0)
    # The Jacobian is the derivative of pixel_to_world, lens undistortion included.
    cal = fit_calibration(_project(REF_WORLD), REF_WORLD, SIZE, camera_matrix=K,
                          dist_coeffs=np.array([-0.2, 0.05, 0.0, 0.0]), max_residual_mm=50)
    assert cal.orientation_sign == -1
    step = 1e-3
    for p in corners:
        numeric = np.column_stack([
            (cal.pixel_to_world(p + d) - cal.pixel_to_world(p - d)) / (2 * step)
            for d in (np.array([step, 0.0]), np.array([0.0, step]))])
        np.testing.assert_allclose(cal.jacobian(p), numeric, rtol=2e-3, atol=1e-6)


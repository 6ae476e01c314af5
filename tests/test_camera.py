"""Tests of hardware.camera: frame sources and the synthetic renderer."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest

from hardware.calibration import scale_calibration
from hardware.camera import (
    Frame,
    GenICamSource,
    ImageFolderSource,
    SyntheticSource,
    VideoCaptureSource,
    VideoReplaySource,
    open_source,
)
from hardware.render import RenderNoise, RobotAppearance, RobotRenderer, foot_positions

CAL = scale_calibration(0.5, (320, 240))


def _write_video(path, frames, fps=15.0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps,
                             (frames[0].shape[1], frames[0].shape[0]))
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()


def _frames(n):
    return [np.full((48, 64, 3), 20 * k, np.uint8) for k in range(n)]


def test_constructors_open_nothing(tmp_path):
    missing = tmp_path / "nope"
    # Constructing never touches the device or the file system ...
    sources = [VideoCaptureSource(7), VideoReplaySource(missing / "v.avi"),
               ImageFolderSource(missing), GenICamSource(missing / "x.cti")]
    for src in sources:
        assert not src.is_open
        with pytest.raises(RuntimeError, match="not open"):
            src.read()
    # ... only opening does, and it fails loudly.
    for src in sources[1:3]:
        with pytest.raises(OSError):
            src.open()


def test_image_folder_order_ids_timestamps(tmp_path):
    for k, img in enumerate(_frames(4)):
        cv2.imwrite(str(tmp_path / f"img_{k:03d}.png"), img)
    with ImageFolderSource(tmp_path, fps=10.0) as src:
        frames = list(src)
    assert [f.frame_id for f in frames] == [0, 1, 2, 3]
    assert [f.timestamp for f in frames] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert [int(f.image[0, 0, 0]) for f in frames] == [0, 20, 40, 60]
    assert not src.is_open


def test_video_replay_and_capture(tmp_path):
    path = tmp_path / "clip.avi"
    _write_video(path, _frames(5), fps=5.0)
    with VideoReplaySource(path, fps=5.0) as src:
        frames = list(src)
    assert len(frames) == 5
    assert [f.timestamp for f in frames] == pytest.approx([0, 0.2, 0.4, 0.6, 0.8])
    means = [float(f.image.mean()) for f in frames]
    assert all(b > a for a, b in itertools.pairwise(means))  # order kept
    ticks = iter(range(100))
    with VideoCaptureSource(str(path), clock=lambda: float(next(ticks))) as cap:
        got = list(cap)
    assert [f.timestamp for f in got] == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_genicam_without_harvesters_is_an_import_time_non_issue(tmp_path):
    pytest.importorskip("cv2")
    try:
        import harvesters  # noqa: F401
        pytest.skip("harvesters is installed")
    except ImportError:
        pass
    with pytest.raises(RuntimeError, match="harvesters"):
        GenICamSource(tmp_path / "x.cti").open()


def test_open_source_parses_specs(tmp_path):
    assert isinstance(open_source("0"), VideoCaptureSource)
    assert isinstance(open_source(str(tmp_path)), ImageFolderSource)
    assert isinstance(open_source("genicam:/opt/x.cti"), GenICamSource)
    assert isinstance(open_source("rtsp://cam/stream"), VideoCaptureSource)
    with pytest.raises(ValueError):
        open_source(str(tmp_path / "missing.avi"))


def test_renderer_puts_feet_where_the_calibration_says():
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=0, gain_jitter=0, gradient=0))
    pose = np.array([80.0, 60.0, math.radians(30)])
    img = renderer.render(pose, 0)
    front, back = foot_positions(pose, renderer.appearance.foot_spacing_mm)
    for centre, bgr in ((front, renderer.appearance.front_bgr),
                        (back, renderer.appearance.back_bgr)):
        u, v = CAL.world_to_pixel(centre)
        assert tuple(img[round(v), round(u)]) == bgr
    # the front foot is up-right of the back foot: smaller v, larger u in the image
    fu, fv = CAL.world_to_pixel(front)
    bu, bv = CAL.world_to_pixel(back)
    assert fu > bu and fv < bv


def test_renderer_noise_is_seeded_and_occlusion_hides_feet():
    renderer = RobotRenderer(CAL)
    pose = [80.0, 60.0, 0.0]
    a, b = renderer.render(pose, 5), renderer.render(pose, 5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, renderer.render(pose, 6))
    hidden = renderer.render(pose, 5, occlusion="front")
    u, v = CAL.world_to_pixel(foot_positions(np.array(pose), 24.0)[0])
    assert hidden[int(v), int(u), 2] < 120  # no red left at the front foot
    with pytest.raises(ValueError, match="occlusion"):
        renderer.render(pose, 5, occlusion="left")
    with pytest.raises(ValueError, match="finite"):
        renderer.render([np.nan, 0, 0])


def test_bad_settings_refused():
    with pytest.raises(ValueError):
        RobotAppearance(foot_spacing_mm=10, foot_radius_mm=6)
    with pytest.raises(ValueError):
        RenderNoise(pixel_sigma=-1)
    with pytest.raises(ValueError):
        RenderNoise(occlusion="middle")
    with pytest.raises(TypeError):
        VideoCaptureSource(1.5)  # type: ignore[arg-type]


def test_synthetic_source_stream():
    poses = [[50.0 + k, 60.0, 0.0] for k in range(3)]
    with SyntheticSource(RobotRenderer(CAL), poses, dt=0.5) as src:
        frames = list(src)
        assert np.allclose(src.truth, poses[-1])
    assert [f.timestamp for f in frames] == [0.0, 0.5, 1.0]
    assert all(isinstance(f, Frame) and f.image.shape == (240, 320, 3) for f in frames)
    with SyntheticSource(RobotRenderer(CAL), lambda t, k: [50.0, 60.0, t], max_frames=4) as src:
        assert len(list(src)) == 4

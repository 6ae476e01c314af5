"""Tests of hardware.camera: frame sources and the synthetic renderer."""

from __future__ import annotations

import itertools
import math
import re
import sys
import types
from types import SimpleNamespace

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
from hardware.render import Disc, RenderNoise, RobotAppearance, RobotRenderer, foot_positions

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


# --- GenICam pixel formats (finding 9): a fake harvesters, hand-made Bayer mosaics ---

class _FakeBuffer:
    def __init__(self, data, fmt):
        comp = SimpleNamespace(data=data.reshape(-1), height=data.shape[0], width=data.shape[1],
                               data_format=fmt)
        self.payload = SimpleNamespace(components=[comp])

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class _FakeAcquirer:
    def __init__(self, frames):
        self.frames = list(frames)

    def start(self):
        pass

    def stop(self):
        pass

    def destroy(self):
        pass

    def fetch(self, timeout):
        del timeout
        return _FakeBuffer(*self.frames.pop(0))


def _genicam_frames(monkeypatch, frames):
    """The images a GenICamSource makes of ``(data, pixel_format)`` buffers."""
    acquirer = _FakeAcquirer(frames)

    class Harvester:
        def add_file(self, path):
            pass

        def update(self):
            pass

        def create(self, selector):
            return acquirer

        def reset(self):
            pass

    core = types.ModuleType("harvesters.core")
    core.Harvester = Harvester
    monkeypatch.setitem(sys.modules, "harvesters", types.ModuleType("harvesters"))
    monkeypatch.setitem(sys.modules, "harvesters.core", core)
    with GenICamSource("fake.cti") as src:
        return [src.read().image for _ in frames]


#: Offsets of the R, G (two) and B sites in each 2x2 cell, by GenICam Bayer name.
_SITES = {"RG": ("00", "01", "10", "11"), "GR": ("01", "00", "11", "10"),
          "BG": ("11", "01", "10", "00"), "GB": ("10", "00", "11", "01")}


def _mosaic(bgr, pattern, depth):
    """Sample a BGR uint8 image through a Bayer filter, at ``depth`` bits (the 8-bit
    value with its top bits repeated below, so that scaling back is exact)."""
    r, g1, g2, b = _SITES[pattern]
    out = np.zeros(bgr.shape[:2], np.uint16)
    for site, channel in ((r, 2), (g1, 1), (g2, 1), (b, 0)):
        v = bgr[int(site[0])::2, int(site[1])::2, channel].astype(np.uint16)
        out[int(site[0])::2, int(site[1])::2] = (v << (depth - 8)) | (v >> (16 - depth))
    return out.astype(np.uint8) if depth == 8 else out


def _patches():
    """Six uniform 16 x 16 px colour patches in a row, BGR."""
    colours = [(40, 40, 210), (200, 110, 30), (30, 200, 60), (255, 255, 255), (0, 0, 0),
               (120, 90, 150)]
    img = np.zeros((16, 16 * len(colours), 3), np.uint8)
    for k, c in enumerate(colours):
        img[:, 16 * k:16 * k + 16] = c
    return img, colours


@pytest.mark.parametrize("depth", [8, 12, 16])
@pytest.mark.parametrize("pattern", ["RG", "GR", "BG", "GB"])
def test_genicam_bayer_frames_keep_their_colours(monkeypatch, pattern, depth):
    img, colours = _patches()
    (got,) = _genicam_frames(monkeypatch, [(_mosaic(img, pattern, depth),
                                            f"Bayer{pattern}{depth}")])
    assert got.dtype == np.uint8 and got.shape == img.shape
    for k, c in enumerate(colours):  # patch interiors (edges are interpolated)
        assert np.array_equal(got[4:12, 16 * k + 4:16 * k + 12],
                              np.broadcast_to(np.array(c, np.uint8), (8, 8, 3))), (k, c)


def test_bayer_rg12_frame_of_the_robot_is_tracked(monkeypatch):
    from hardware.tracker import Tracker

    cal = scale_calibration(0.5, (320, 256))
    pose = np.array([80.0, 64.0, 0.7])
    bgr = RobotRenderer(cal, noise=RenderNoise(pixel_sigma=0)).render(pose, 0)
    raw = _mosaic(bgr, "RG", 12)
    assert raw.max() > 255 and raw.max() <= 4095
    (got,) = _genicam_frames(monkeypatch, [(raw, "BayerRG12")])
    det = Tracker(cal).track(got)
    assert det.quality and det.pose_mm == pytest.approx(pose, abs=0.3)


def test_mono_frames_scaled_by_their_bit_depth(monkeypatch):
    mono16 = np.array([[65535, 256, 255, 0]], np.uint16)
    mono12 = np.array([[4095, 16, 15, 2048]], np.uint16)
    mono8 = np.array([[255, 1, 0, 128]], np.uint8)
    got = _genicam_frames(monkeypatch, [(mono16, "Mono16"), (mono12, "Mono12"),
                                        (mono8, "Mono8")])
    for image, want in zip(got, ([255, 1, 0, 0], [255, 1, 0, 128], [255, 1, 0, 128]),
                           strict=True):
        assert image.shape == (1, 4, 3) and image.dtype == np.uint8
        assert image[0, :, 0].tolist() == want
        assert (image == image[:, :, :1]).all()  # grey: B = G = R


def test_rgb8_and_bgr8_channel_order(monkeypatch):
    rgb = np.array([[[200, 100, 10]]], np.uint8)  # R, G, B
    got = _genicam_frames(monkeypatch, [(rgb, "RGB8"), (rgb[:, :, ::-1].copy(), "BGR8")])
    assert got[0][0, 0].tolist() == [10, 100, 200] and got[1][0, 0].tolist() == [10, 100, 200]


@pytest.mark.parametrize("fmt", ["YUV422_8", "Coord3D_C16", "BayerRG12p", "Mono12Packed",
                                 "Mono9", "RGB16"])
def test_unknown_or_packed_formats_refused_naming_the_format(monkeypatch, fmt):
    frame = np.full((4, 6), 300, np.uint16)
    with pytest.raises(ValueError, match=re.escape(repr(fmt))):
        _genicam_frames(monkeypatch, [(frame, fmt)])


def test_to_bgr8_checks_dtype_and_shape():
    from hardware.pixel_format import SUPPORTED_FORMATS, to_bgr8

    assert "BayerRG12" in SUPPORTED_FORMATS and "Mono16" in SUPPORTED_FORMATS
    with pytest.raises(TypeError, match="Mono8 must be uint8"):
        to_bgr8(np.zeros((4, 4), np.uint16), "Mono8")
    with pytest.raises(TypeError, match="BayerRG12 must be uint16"):
        to_bgr8(np.zeros((4, 4), np.uint8), "BayerRG12")
    with pytest.raises(ValueError, match="shape"):
        to_bgr8(np.zeros((4, 4, 3), np.uint8), "Mono8")
    with pytest.raises(ValueError, match="packed"):
        to_bgr8(np.zeros((4, 4), np.uint16), "Mono10p")
    # a 12-bit sample out of range saturates instead of wrapping
    assert to_bgr8(np.array([[8191]], np.uint16), "Mono12")[0, 0].tolist() == [255] * 3


def test_opencv_16_bit_frames_scaled_not_wrapped():
    from hardware.camera import _as_bgr

    got = _as_bgr(np.array([[[256, 512, 65535]]], np.uint16))
    assert got.dtype == np.uint8 and got[0, 0].tolist() == [1, 2, 255]
    assert _as_bgr(np.zeros((2, 2, 4), np.uint8)).shape == (2, 2, 3)
    with pytest.raises(TypeError, match="float32"):
        _as_bgr(np.zeros((2, 2, 3), np.float32))


# --- distractors of the renderer (finding 4) ---

def test_renderer_draws_distractors_in_the_world_frame():
    quiet = RenderNoise(pixel_sigma=0, gain_jitter=0, gradient=0)
    disc = Disc(30.0, 100.0, 6.0, (40, 40, 210))
    renderer = RobotRenderer(CAL, noise=quiet, distractors=[disc, (130.0, 20.0, 4.0, (0, 200, 0))])
    assert renderer.distractors[1] == Disc(130.0, 20.0, 4.0, (0, 200, 0))
    img = renderer.render([80.0, 60.0, 0.0], 0)
    u, v = CAL.world_to_pixel([30.0, 100.0])
    assert tuple(img[round(v), round(u)]) == (40, 40, 210)
    # radius: 6 mm = 12 px at 0.5 mm/px; floor 14 px from the centre
    assert tuple(img[round(v), round(u) + 10]) == (40, 40, 210)
    assert tuple(img[round(v), round(u) + 14]) == renderer.appearance.floor_bgr
    u, v = CAL.world_to_pixel([130.0, 20.0])
    assert tuple(img[round(v), round(u)]) == (0, 200, 0)
    # a per-frame override, and none at all
    bare = renderer.render([80.0, 60.0, 0.0], 0, distractors=[])
    assert np.array_equal(bare, RobotRenderer(CAL, noise=quiet).render([80.0, 60.0, 0.0], 0))
    # the robot is drawn over a distractor beneath it
    under = renderer.render([80.0, 60.0, 0.0], 0, distractors=[(92.0, 60.0, 9.0, (0, 200, 0))])
    u, v = CAL.world_to_pixel(foot_positions(np.array([80.0, 60.0, 0.0]), 24.0)[0])
    assert tuple(under[round(v), round(u)]) == renderer.appearance.front_bgr


def test_synthetic_source_shows_the_renderer_distractors():
    renderer = RobotRenderer(CAL, noise=RenderNoise(pixel_sigma=0, gain_jitter=0, gradient=0),
                             distractors=[(30.0, 100.0, 6.0, (40, 40, 210))])
    with SyntheticSource(renderer, [[80.0, 60.0, 0.0]] * 2) as src:
        frames = list(src)
    u, v = CAL.world_to_pixel([30.0, 100.0])
    assert all(tuple(f.image[round(v), round(u)]) == (40, 40, 210) for f in frames)


@pytest.mark.parametrize("bad", [[(1.0, 2.0, -1.0, (0, 0, 0))], [(1.0, 2.0, 3.0, (0, 0, 300))],
                                 [(1.0, 2.0)], [(np.nan, 2.0, 3.0, (0, 0, 0))],
                                 [(1.0, 2.0, 3.0, "red")], Disc(1.0, 2.0, 3.0, (0, 0, 0))])
def test_bad_distractors_refused(bad):
    with pytest.raises(ValueError):
        RobotRenderer(CAL, distractors=bad)
    with pytest.raises(ValueError):
        RobotRenderer(CAL).render([80.0, 60.0, 0.0], 0, distractors=bad)

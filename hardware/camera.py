"""Frame sources: cameras, files, folders and the synthetic camera.

Every source yields :class:`Frame` objects (a BGR ``uint8`` image, a timestamp in
seconds and a frame id) through one interface, :class:`FrameSource`:

- :class:`VideoCaptureSource` — an OpenCV ``VideoCapture`` (device index, file, URL);
- :class:`VideoReplaySource` — a recorded video, timestamps taken from the file;
- :class:`ImageFolderSource` — a folder of images at a nominal frame rate;
- :class:`GenICamSource` — a GenICam camera (the paper's Daheng MER2-503) through
  ``harvesters``, imported only when the source is opened;
- :class:`SyntheticSource` — frames drawn by :class:`~hardware.render.RobotRenderer`
  from world poses.

Sources are context managers; devices and files are opened in :meth:`FrameSource.open`
(or ``__enter__``), never in constructors.  :meth:`FrameSource.read` returns ``None``
when the stream has ended and raises ``OSError`` when the device fails.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hardware.render import Image, RobotRenderer
from hybrid.geometry import check_finite, check_positive

__all__ = [
    "Frame",
    "FrameSource",
    "GenICamSource",
    "ImageFolderSource",
    "SyntheticSource",
    "VideoCaptureSource",
    "VideoReplaySource",
    "open_source",
]


@dataclass(frozen=True)
class Frame:
    """One camera frame.

    Attributes
    ----------
    image : numpy.ndarray, shape (height, width, 3), uint8
        BGR image; row 0 is the top of the picture (image v axis points down).
    timestamp : float
        Acquisition time, s (monotonic clock, or the file's time base).
    frame_id : int
        Sequence number, starting at 0 for each opened source.
    """

    image: Image
    timestamp: float
    frame_id: int


class FrameSource(ABC):
    """Common interface of all frame sources (a context manager)."""

    _opened: bool = False
    _next_id: int = 0

    def __enter__(self) -> FrameSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[Frame]:
        while (frame := self.read()) is not None:
            yield frame

    @property
    def is_open(self) -> bool:
        """Whether :meth:`open` has been called and :meth:`close` has not."""
        return self._opened

    def open(self) -> None:
        """Acquire the device or file."""
        self._open()
        self._opened = True
        self._next_id = 0

    def close(self) -> None:
        """Release the device or file (idempotent)."""
        if self._opened:
            self._opened = False
            self._close()

    def read(self) -> Frame | None:
        """Return the next frame, or ``None`` at the end of the stream.

        Raises
        ------
        RuntimeError
            If the source is not open.
        OSError
            If the device fails.
        """
        if not self._opened:
            raise RuntimeError(f"{type(self).__name__} is not open: use open() or 'with'")
        got = self._read()
        if got is None:
            return None
        image, stamp = got
        frame = Frame(image, float(stamp), self._next_id)
        self._next_id += 1
        return frame

    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...

    @abstractmethod
    def _read(self) -> tuple[Image, float] | None: ...


class VideoCaptureSource(FrameSource):
    """An OpenCV ``VideoCapture``: a device index, a video file or a stream URL.

    Parameters
    ----------
    source : int or str
        Device index, file path or URL.
    clock : callable, optional
        Timestamp source, s (``time.monotonic`` by default).
    size : tuple of int, optional
        Requested ``(width, height)`` for devices, px.
    """

    def __init__(self, source: int | str, *, clock: Callable[[], float] = time.monotonic,
                 size: tuple[int, int] | None = None) -> None:
        if not isinstance(source, int | str) or isinstance(source, bool):
            raise TypeError(f"source must be an int or a str, got {source!r}")
        self.source = source
        self.clock = clock
        self.size = size
        self._cap: Any = None

    def _open(self) -> None:
        import cv2

        cap = cv2.VideoCapture(self.source)
        if not cap.isOpened():
            cap.release()
            raise OSError(f"cannot open video source {self.source!r}")
        if self.size is not None:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        self._cap = cap

    def _close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _stamp(self) -> float:
        return self.clock()

    def _read(self) -> tuple[Image, float] | None:
        ok, image = self._cap.read()
        if not ok or image is None:
            return None
        return _as_bgr(image), self._stamp()


class VideoReplaySource(VideoCaptureSource):
    """Replay of a recorded video with the file's own time base.

    Parameters
    ----------
    path : str or Path
        Video file.
    fps : float, optional
        Frame rate to assume when the file does not carry timestamps, frames/s.
    realtime : bool, optional
        Pace the frames at their recorded rate (sleeping between them).
    """

    def __init__(self, path: str | Path, *, fps: float | None = None,
                 realtime: bool = False) -> None:
        super().__init__(str(path))
        self.fps = None if fps is None else check_positive("fps", fps)
        self.realtime = realtime
        self._t0: float | None = None

    def _open(self) -> None:
        if not Path(str(self.source)).is_file():
            raise OSError(f"video file {self.source!r} does not exist")
        super()._open()
        self._t0 = None

    def _stamp(self) -> float:
        import cv2

        if self.fps is not None:
            stamp = self._next_id / self.fps
        else:
            stamp = float(self._cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
            if not math.isfinite(stamp) or (stamp <= 0.0 and self._next_id > 0):
                native = float(self._cap.get(cv2.CAP_PROP_FPS)) or 15.0
                stamp = self._next_id / native
        if self.realtime:
            now = time.monotonic()
            if self._t0 is None:
                self._t0 = now - stamp
            delay = self._t0 + stamp - now
            if delay > 0:
                time.sleep(delay)
        return stamp


class ImageFolderSource(FrameSource):
    """The images of a folder, in name order, at a nominal frame rate.

    Parameters
    ----------
    folder : str or Path
        Directory of images.
    pattern : str, optional
        Glob of the files to use.
    fps : float, optional
        Nominal frame rate for the timestamps (frame_id / fps), frames/s.
    """

    def __init__(self, folder: str | Path, *, pattern: str = "*.png", fps: float = 15.0) -> None:
        self.folder = Path(folder)
        self.pattern = pattern
        self.fps = check_positive("fps", fps)
        self._files: list[Path] = []

    def _open(self) -> None:
        if not self.folder.is_dir():
            raise OSError(f"image folder {str(self.folder)!r} does not exist")
        self._files = sorted(self.folder.glob(self.pattern))
        if not self._files:
            raise OSError(f"no {self.pattern!r} images in {str(self.folder)!r}")

    def _close(self) -> None:
        self._files = []

    def _read(self) -> tuple[Image, float] | None:
        import cv2

        if self._next_id >= len(self._files):
            return None
        path = self._files[self._next_id]
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise OSError(f"cannot read image {str(path)!r}")
        return image, self._next_id / self.fps


class GenICamSource(FrameSource):
    """A GenICam camera through ``harvesters`` (optional dependency).

    Parameters
    ----------
    cti_file : str or Path
        The GenTL producer (``.cti``) of the camera vendor.
    serial : str, optional
        Serial number of the camera; the first camera found when omitted.
    timeout_s : float, optional
        Time to wait for one frame, s.
    clock : callable, optional
        Timestamp source, s.
    """

    def __init__(self, cti_file: str | Path, *, serial: str | None = None,
                 timeout_s: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.cti_file = Path(cti_file)
        self.serial = serial
        self.timeout_s = check_positive("timeout_s", timeout_s)
        self.clock = clock
        self._harvester: Any = None
        self._acquirer: Any = None

    def _open(self) -> None:
        try:
            from harvesters.core import Harvester
        except ImportError:
            raise RuntimeError("GenICam cameras need the optional package 'harvesters' "
                               "(pip install harvesters)") from None
        harvester = Harvester()
        harvester.add_file(str(self.cti_file))
        harvester.update()
        selector = {"serial_number": self.serial} if self.serial else 0
        try:
            self._acquirer = harvester.create(selector)
            self._acquirer.start()
        except Exception as exc:
            harvester.reset()
            raise OSError(f"cannot open GenICam camera: {exc}") from exc
        self._harvester = harvester

    def _close(self) -> None:
        if self._acquirer is not None:
            self._acquirer.stop()
            self._acquirer.destroy()
            self._acquirer = None
        if self._harvester is not None:
            self._harvester.reset()
            self._harvester = None

    def _read(self) -> tuple[Image, float] | None:
        """One frame, converted by :func:`~hardware.pixel_format.to_bgr8` (Mono, Bayer,
        RGB8/BGR8 of 8 to 16 bits; any other pixel format raises ``ValueError``)."""
        from hardware.pixel_format import to_bgr8

        with self._acquirer.fetch(timeout=self.timeout_s) as buffer:
            comp = buffer.payload.components[0]
            # copied: the buffer goes back to the camera when the block ends
            data = np.asarray(comp.data).reshape(comp.height, comp.width, -1).copy()
            fmt = str(comp.data_format)
        stamp = self.clock()
        return to_bgr8(data, fmt), stamp


def _as_bgr(image: NDArray[Any]) -> Image:
    """An OpenCV frame as 8-bit BGR: grey is replicated, an alpha channel dropped, and
    16-bit samples are scaled by 1/256 (full-scale 16-bit assumed), not wrapped."""
    import cv2

    if image.dtype == np.uint16:
        image = (image >> np.uint16(8)).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise TypeError(f"camera frame must be uint8 or uint16, got {image.dtype}")
    if image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 1):
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
    if image.ndim != 3 or image.shape[2] not in (3, 4):
        raise ValueError(f"camera frame must have 1, 3 or 4 channels, got shape {image.shape}")
    return np.ascontiguousarray(image[:, :, :3])


class SyntheticSource(FrameSource):
    """Frames rendered from a pose that a callable provides at each frame time.

    Parameters
    ----------
    renderer : RobotRenderer
    pose_at : callable or sequence
        ``pose_at(t, frame_id) -> [x, y, theta]`` (mm, mm, rad, world frame; ``None``
        ends the stream), or a sequence of such poses (the stream ends after the last).
    dt : float, optional
        Frame period, s (timestamps are ``frame_id * dt``).
    seed : int or numpy.random.Generator, optional
        Imaging noise source.
    occlusion_at : callable, optional
        ``occlusion_at(t, frame_id) -> None | "front" | "back" | "both"``.
    max_frames : int, optional
        End the stream after this many frames.
    """

    def __init__(self, renderer: RobotRenderer,
                 pose_at: Callable[[float, int], ArrayLike | None] | Sequence[ArrayLike], *,
                 dt: float = 1.0 / 15.0, seed: np.random.Generator | int | None = 0,
                 occlusion_at: Callable[[float, int], str | None] | None = None,
                 max_frames: int | None = None) -> None:
        self.renderer = renderer
        self.pose_at = pose_at
        self.dt = check_positive("dt", dt)
        self.seed = seed
        self.occlusion_at = occlusion_at
        self.max_frames = max_frames
        self.truth: NDArray[np.float64] | None = None
        self._rng: np.random.Generator | None = None

    def _open(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def _close(self) -> None:
        self._rng = None

    def _read(self) -> tuple[Image, float] | None:
        k = self._next_id
        if self.max_frames is not None and k >= self.max_frames:
            return None
        t = k * self.dt
        if callable(self.pose_at):
            pose = self.pose_at(t, k)
        else:
            if k >= len(self.pose_at):
                return None
            pose = self.pose_at[k]
        if pose is None:
            return None
        self.truth = check_finite("pose", pose).copy()
        occ = self.occlusion_at(t, k) if self.occlusion_at is not None else None
        return self.renderer.render(self.truth, self._rng, occlusion=occ), t


def open_source(spec: str) -> FrameSource:
    """Build (without opening) a frame source from a command-line string.

    ``"0"`` (a device index), ``"genicam:/path/producer.cti"``, a directory of
    images, a video file, or a stream URL.
    """
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"camera source must be a non-empty string, got {spec!r}")
    if spec.isdigit():
        return VideoCaptureSource(int(spec))
    if spec.startswith("genicam:"):
        return GenICamSource(spec.removeprefix("genicam:"))
    path = Path(spec)
    if path.is_dir():
        return ImageFolderSource(path)
    if path.is_file():
        return VideoReplaySource(path)
    if "://" in spec:
        return VideoCaptureSource(spec)
    raise ValueError(f"camera source {spec!r} is not a device index, folder, file or URL")

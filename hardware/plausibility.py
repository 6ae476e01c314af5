"""What the executor checks before it believes a frame or a pose.

A camera, a calibration and a tracker can each be wrong without failing: a frozen
driver keeps delivering one image, a re-set region of interest crops the frame, a
mirrored image or a mistaken calibration turns the robot's clockwise arc into a
counter-clockwise one, a distractor or a swapped foot pair moves the pose by a body
length in one frame.  The checks here turn each of these into a reason to stop:

* :class:`FrameCheck` — the frame has the calibration's size and format, and its
  content changes (a real sensor's noise makes two frames differ; identical content
  for longer than ``frozen_timeout_s`` means a frozen camera);
* :class:`MotionCheck` — a new pose is within reach of the last good one (the
  fastest mode's speed times the time between them, times a factor, plus a margin
  for tracking noise), and the robot moves as the commanded modes predict: over a
  sliding window of ``window_s`` with the output ON, the observed displacement along
  the predicted one and the observed turn along the predicted turn must each be at
  least ``fraction`` of the prediction (the unicycle of :mod:`hybrid.modes`
  integrated along the observed headings).  A disturbance — a gust, a nudge — makes
  a few windows fail and passes; a lie persists: only a failure that lasts longer
  than ``timeout_s`` is refused.  A stuck robot, a wrong frequency ↔ mode map or a
  mirrored view fails this.

Each check returns ``None`` or a :class:`Refusal` (a reason code and a sentence);
the executor ends the run with the output OFF on the first refusal.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hybrid.controller import ModeSpec
from hybrid.geometry import wrap_pi

__all__ = ["FrameCheck", "MotionCheck", "Refusal"]


@dataclass(frozen=True)
class Refusal:
    """Why a frame or a pose is not believed.

    Attributes
    ----------
    reason : str
        A run-end reason: ``"frame_geometry"``, ``"camera_frozen"``, ``"pose_jump"``
        or ``"motion_implausible"``.
    detail : str
        One sentence with the measured values.
    """

    reason: str
    detail: str


@dataclass
class FrameCheck:
    """Frame size, format and freshness against the calibration.

    Parameters
    ----------
    image_size : tuple of int
        ``(width, height)`` of the calibration, px.
    frozen_timeout_s : float
        Longest time the image content may stay identical, s (frame time).
    """

    image_size: tuple[int, int]
    frozen_timeout_s: float
    _last: NDArray[np.uint8] | None = field(default=None, init=False, repr=False)
    _unchanged_since: float = field(default=math.nan, init=False, repr=False)

    def check(self, image: NDArray[np.uint8], timestamp: float,
              frame_id: int) -> Refusal | None:
        """Check one frame (BGR image, frame time in s)."""
        width, height = self.image_size
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape != (height, width, 3):
            return Refusal("frame_geometry",
                           f"frame {frame_id} is {image.shape[1::-1]} px {image.dtype} with "
                           f"{image.shape[2:] or (1,)} channel(s); the calibration is for "
                           f"{width}x{height} px, 3-channel uint8")
        if self._last is not None and np.array_equal(image, self._last):
            if timestamp - self._unchanged_since > self.frozen_timeout_s:
                return Refusal("camera_frozen",
                               f"identical frames since t = {self._unchanged_since:.3f} s")
            return None
        self._last = image.copy()
        self._unchanged_since = timestamp
        return None


@dataclass(frozen=True)
class _Sample:
    t: float
    pose_mm: NDArray[np.float64]
    mode: ModeSpec | None  # the mode driven from this sample on; None: output OFF


@dataclass
class MotionCheck:
    """Pose jumps and motion against what the commanded modes predict.

    Parameters
    ----------
    modes : sequence of ModeSpec
        The controller's drive modes (velocities in R_min units per s and rad/s).
    rmin_mm : float
        R_min, mm (converts the modes' speeds).
    speed_factor : float
        A pose may move at most this many times the fastest mode's speed.
    margin_mm, margin_rad : float
        Tracking noise allowed on top, per frame, mm and rad.
    window_s : float
        Time with the output ON over which motion is compared with the prediction, s.
    timeout_s : float
        Refuse when the comparison keeps failing for longer than this, s.
    fraction : float
        Least share of the predicted displacement (and turn) that must be observed.
    min_motion_mm, min_turn_rad : float
        Predictions smaller than these are not judged (too little signal over noise).
    """

    modes: tuple[ModeSpec, ...]
    rmin_mm: float
    speed_factor: float = 3.0
    margin_mm: float = 10.0
    margin_rad: float = 0.5
    window_s: float = 1.0
    timeout_s: float = 3.0
    fraction: float = 0.3
    min_motion_mm: float = 8.0
    min_turn_rad: float = 0.3
    _history: deque[_Sample] = field(default_factory=deque, init=False, repr=False)
    _failing_since: float = field(default=math.nan, init=False, repr=False)

    def __post_init__(self) -> None:
        self._speed_mm_s = self.rmin_mm * max(abs(m.u1) for m in self.modes)
        self._yaw_rad_s = max(abs(m.u2) for m in self.modes)

    def check(self, t: float, pose_mm: NDArray[np.float64]) -> Refusal | None:
        """Check a good pose before it is used, against the poses and modes before it.

        Parameters
        ----------
        t : float
            Frame time, s.
        pose_mm : ndarray, shape (3,)
            ``[x, y, theta]``, world frame, mm and rad.
        """
        jump = self._jump(t, pose_mm)
        if jump is not None:
            return jump
        self._history.append(_Sample(t, np.array(pose_mm, dtype=float), None))
        failure = self._motion()
        if failure is None:
            self._failing_since = math.nan
            return None
        if math.isnan(self._failing_since):
            self._failing_since = t
        if t - self._failing_since <= self.timeout_s:
            return None
        return Refusal(failure.reason, f"for {t - self._failing_since:.1f} s: "
                                       f"{failure.detail}")

    def command(self, driven: ModeSpec | None) -> None:
        """Record the mode driven from the latest frame on (None: output OFF).

        With the output OFF the motion window starts again; the latest good pose is kept
        as the reference of the jump check.
        """
        if not self._history:
            return
        last = self._history[-1]
        if driven is None:
            self._history.clear()
            self._failing_since = math.nan
        else:
            self._history.pop()
        self._history.append(_Sample(last.t, last.pose_mm, driven))

    def _jump(self, t: float, pose: NDArray[np.float64]) -> Refusal | None:
        if not self._history:
            return None
        last = self._history[-1]
        dt = max(t - last.t, 0.0)
        moved = float(np.hypot(*(pose[:2] - last.pose_mm[:2])))
        turned = abs(float(wrap_pi(pose[2] - last.pose_mm[2])))
        reach = self.speed_factor * self._speed_mm_s * dt + self.margin_mm
        turn_reach = self.speed_factor * self._yaw_rad_s * dt + self.margin_rad
        if moved > reach or turned > turn_reach:
            return Refusal("pose_jump",
                           f"the pose moved {moved:.1f} mm and turned {math.degrees(turned):.0f}"
                           f" deg in {dt:.3f} s; the robot can move {reach:.1f} mm and turn "
                           f"{math.degrees(turn_reach):.0f} deg")
        return None

    def _motion(self) -> Refusal | None:
        hist = self._history
        while len(hist) > 2 and hist[-1].t - hist[1].t >= self.window_s:
            hist.popleft()
        if len(hist) < 2 or hist[-1].t - hist[0].t < self.window_s:
            return None
        samples = list(hist)
        predicted, turn = np.zeros(2), 0.0
        for a, b in itertools.pairwise(samples):
            if a.mode is None:
                return None
            dt = b.t - a.t
            heading = a.pose_mm[2]
            predicted += a.mode.u1 * self.rmin_mm * dt * np.array([math.cos(heading),
                                                                   math.sin(heading)])
            turn += a.mode.u2 * dt
        observed = samples[-1].pose_mm[:2] - samples[0].pose_mm[:2]
        turned = sum(float(wrap_pi(b.pose_mm[2] - a.pose_mm[2]))
                     for a, b in itertools.pairwise(samples))
        span = samples[-1].t - samples[0].t
        size = float(np.hypot(*predicted))
        if size >= self.min_motion_mm:
            share = float(observed @ predicted) / size**2
            if share < self.fraction:
                return Refusal("motion_implausible",
                               f"each {span:.1f} s the robot moved {share:.0%} of the "
                               f"{size:.1f} mm the commanded modes predict "
                               f"(at least {self.fraction:.0%} expected)")
        if abs(turn) >= self.min_turn_rad:
            share = turned / turn
            if share < self.fraction:
                return Refusal("motion_implausible",
                               f"each {span:.1f} s the robot turned "
                               f"{math.degrees(turned):.0f} "
                               f"deg where the commanded modes predict "
                               f"{math.degrees(turn):.0f} deg (a mirrored image or a wrong "
                               f"mode frequency?)")
        return None

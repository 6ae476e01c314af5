"""Identification of a robot from bench logs: what it does at each drive frequency.

From the executor's logs of a frequency sweep (``softdubins sweep``) or of any run,
:func:`identify` estimates per drive frequency the robot's forward speed, lateral slip
and yaw rate with 95 % intervals; classifies each frequency; chooses one frequency per
mode (S+, S-, R); and estimates R_min, the per-frame process noise and the latency.
:meth:`Identification.robot` turns the result into a robot file
(:mod:`hybrid.robot`) with the evidence it rests on.  The logs it reads, its settings and
its result classes are in :mod:`hardware.identify_data`.

The model of a log (what the estimates assume)
-----------------------------------------------
Row k of a log is a tracked pose ``p_k`` (world frame, mm, rad) at frame time ``t_k``
and the drive state set after it.  The drive set after row k moves the robot between
rows ``k + L`` and ``k + L + 1`` (L = latency in frames; L = 0 when the next frame
already shows the motion).  While driven, each increment is the robot's motion plus
process noise ``w`` (independent per frame, per component), and every pose carries a
measurement error ``m`` (independent per frame), so an increment is
``Δp_k = motion·Δt + w_k + m_{k+1} - m_k``: a moving average of order one.  Hence

* the speed along the heading (the sum of the increments projected on the mid-heading
  of each pair of rows, over the time they span) is unbiased, and the variance of that
  sum is ``M·γ0 + 2·P·γ1`` (``γ0, γ1``: lag-0 and lag-1 autocovariances of the
  residual increments, ``M`` increments, ``P`` adjacent pairs) — the interval uses it,
  so measurement noise does not make it too narrow;
* the process variance per frame is ``γ0 + 2·γ1`` (the measurement's share cancels),
  its excess kurtosis is that of the increments divided by ``(σ_w²/γ0)²`` when the
  measurement error is Gaussian; the noise kind is the nearer of ``gauss`` (0) and
  ``uniform`` (-1.2);
* the latency is the L that best separates still from driven increments over all the
  driven stretches together (least squares, each stretch fitted by its mean motion).

A single bad frame (a tracking glitch) is dropped: a pose that departs from the
midpoint of its neighbours by more than :attr:`IdentifyConfig.outlier_sd` robust
standard deviations is removed (the worst first, then its neighbours are checked
again), and the increment across the gap spans two frames.  Rows flagged untracked
(``quality`` 0 or no pose) are never used.

Classes: a frequency *moves* when its speed or its yaw rate differs from zero by more
than ``z_moving`` standard errors and by at least ``min_speed_mm_s`` (or
``min_yaw_rate_rad_s``); it *turns* when its yaw rate does.  ``S+``/``S-``: moves,
does not turn, forward/backward; ``R``: turns clockwise moving forward; ``left``: turns
counter-clockwise (the robot has no left mode: reported, never used); ``other``: turns
clockwise backward; ``none``: does not move.

The chosen frequency of a mode is the middle of the widest band of its class
(:func:`_choose_modes` says why).  A slow mode needs a longer dwell, or more runs, for
the same relative interval (the relative standard error of a speed is about
``σ_w·sqrt(f/T)/v``: process noise per frame, frame rate, time driven, speed), so a sweep
drives a frequency again until :meth:`FrequencyResponse.relative_half_width` meets its
precision target (:class:`hardware.sweep_plan.SweepSettings`); :func:`identify` pools
every run of a frequency.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from hardware.identify_data import (
    Estimate,
    FrequencyResponse,
    Identification,
    IdentifyConfig,
    LogSource,
    NoiseEstimate,
)
from hybrid.geometry import wrap_pi

__all__ = ["identify", "measure_response"]

log = logging.getLogger(__name__)

_KURTOSIS: Final = {"gauss": 0.0, "uniform": -1.2}
_MODES: Final = ("S+", "S-", "R")


@dataclass
class _Stretch:
    """The rows of one log around one stretch driven at one frequency."""

    source: LogSource
    frequency_hz: float
    first_on: int   # row index of the first ON row
    last_on: int    # row index of the last ON row
    t: NDArray[np.float64]
    pose: NDArray[np.float64]   # (n, 3), NaN where untracked
    good: NDArray[np.bool_]


def _stretches(source: LogSource) -> list[_Stretch]:
    lg = source.log
    name = source.path.name
    t, on, hz = lg["t"], lg["output_on"], lg["frequency_hz"]
    if np.any(~np.isfinite(t)):
        raise ValueError(f"{name!r}: rows without a frame time (t is empty or NaN)")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{name!r}: frame times do not increase")
    pose = np.column_stack([lg["raw_x_mm"], lg["raw_y_mm"], lg["raw_theta"]])
    good = (lg["quality"] == 1) & np.all(np.isfinite(pose), axis=1)
    driven = on == 1
    if np.any(driven & ~np.isfinite(hz)):
        raise ValueError(f"{name!r}: rows with the output ON but no frequency")
    out, k, n = [], 0, len(t)
    while k < n:
        if not driven[k]:
            k += 1
            continue
        j = k
        while j + 1 < n and driven[j + 1] and hz[j + 1] == hz[k]:
            j += 1
        out.append(_Stretch(source, float(hz[k]), k, j, t, pose, good.copy()))
        k = j + 1
    return out


def _drop_bad_frames(stretch: _Stretch, lo: int, hi: int, scale: NDArray[np.float64],
                     limit: float) -> int:
    """Drop poses in rows ``lo..hi`` that depart from their neighbours' midpoint; returns
    how many were dropped."""
    good, pose = stretch.good, stretch.pose
    dropped = 0
    while True:
        rows = np.flatnonzero(good[lo:hi + 1]) + lo
        if len(rows) < 3:
            return dropped
        before, after = pose[rows[:-2]], pose[rows[2:]]
        mid = 0.5 * (before + after)
        mid[:, 2] = before[:, 2] + 0.5 * wrap_pi(after[:, 2] - before[:, 2])  # across ±π
        dev = pose[rows[1:-1]] - mid
        dev[:, 2] = wrap_pi(dev[:, 2])
        score = np.max(np.abs(dev) / scale, axis=1)
        worst = int(np.argmax(score))
        if score[worst] <= limit:
            return dropped
        good[rows[worst + 1]] = False
        dropped += 1


@dataclass(frozen=True)
class _Increments:
    """Increments between consecutive good rows of a stretch.

    Attributes
    ----------
    body : ndarray, (m, 3)
        Forward, lateral (mm, on the mid-heading of the pair) and heading change (rad).
    world : ndarray, (m, 3)
        ``Δx, Δy`` (mm), ``Δθ`` (rad).
    mid : ndarray, (m,)
        Mid-heading of each pair, rad.
    dt : ndarray, (m,)
        Time spanned, s.
    unit : ndarray of bool, (m,)
        True for an increment between adjacent rows (no dropped frame between).
    start : ndarray of int, (m,)
        Row index where each increment starts.
    """

    body: NDArray[np.float64]
    world: NDArray[np.float64]
    mid: NDArray[np.float64]
    dt: NDArray[np.float64]
    unit: NDArray[np.bool_]
    start: NDArray[np.int_]


def _increments(stretch: _Stretch, lo: int, hi: int) -> _Increments:
    """The increments between consecutive good rows in ``lo..hi``."""
    rows = np.flatnonzero(stretch.good[lo:hi + 1]) + lo
    a, b = rows[:-1], rows[1:]
    p, t = stretch.pose, stretch.t
    dx, dy = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1]
    dth = wrap_pi(p[b, 2] - p[a, 2])
    mid = p[a, 2] + 0.5 * dth
    c, s = np.cos(mid), np.sin(mid)
    return _Increments(np.column_stack([dx * c + dy * s, -dx * s + dy * c, dth]),
                       np.column_stack([dx, dy, dth]), mid, t[b] - t[a], (b - a) == 1, a)


def _autocov(e: NDArray[np.float64], unit: NDArray[np.bool_]) -> tuple[float, float, int]:
    """``(γ0, γ1, pairs)`` of residual increments ``e`` (adjacent unit increments)."""
    g0 = float(np.mean(e * e)) if len(e) else 0.0
    pair = unit[:-1] & unit[1:]
    g1 = float(np.mean(e[:-1][pair] * e[1:][pair])) if np.any(pair) else 0.0
    return g0, g1, int(np.sum(pair))


def _rate(parts: Sequence[tuple[NDArray[np.float64], NDArray[np.float64],
                                NDArray[np.bool_]]],
          pooled: tuple[float, float] = (0.0, 0.0)) -> Estimate:
    """Rate = Σ increments / Σ time over stretches, with the MA(1) standard error.

    ``pooled`` = ``(σ_w², σ_m²)`` per frame from every moving frequency: the variance of
    the sum is the larger of this frequency's own ``M·γ0 + 2·P·γ1`` and the pooled
    ``M·σ_w² + 2·σ_m²`` per stretch (one frequency's own lag-1 estimate is noisy when the
    tracking noise dominates an increment).
    """
    total = sum(float(np.sum(x)) for x, _, _ in parts)
    time = sum(float(np.sum(dt)) for _, dt, _ in parts)
    rate = total / time
    own = model = 0.0
    for x, dt, unit in parts:
        g0, g1, pairs = _autocov(x - rate * dt, unit)
        own += max(len(x) * g0 + 2.0 * pairs * g1, g0)
        model += len(x) * pooled[0] + 2.0 * pooled[1]
    return Estimate(rate, math.sqrt(max(own, model)) / time)


def _latency(stretches: Sequence[_Stretch], lmax: int) -> int:
    """The latency (frames) that best separates still from driven increments."""
    sse = np.zeros(lmax + 1)
    windows = []
    for st in stretches:
        lo, hi = max(st.first_on - lmax, 0), min(st.last_on + lmax + 1, len(st.t) - 1)
        windows.append((st, _increments(st, lo, hi)))
    pooled = np.concatenate([inc.body[inc.unit] for _, inc in windows])
    # Scale of each component from the differences of increments (robust, motion-free).
    scale = (np.maximum(1.4826 * np.median(np.abs(np.diff(pooled, axis=0)), axis=0)
                        / math.sqrt(2), 1e-9) if len(pooled) > 2 else np.ones(3))
    for lat in range(lmax + 1):
        for st, inc in windows:
            z = inc.body[inc.unit] / scale
            k = inc.start[inc.unit]
            on = (k >= st.first_on + lat) & (k <= st.last_on + lat)
            if np.any(on):
                sse[lat] += float(np.sum((z[on] - z[on].mean(axis=0)) ** 2))
            sse[lat] += float(np.sum(z[~on] ** 2))
    return int(np.argmin(sse))


def _classify(speed: Estimate, yaw: Estimate, cfg: IdentifyConfig) -> str:
    turns = yaw.differs_from_zero(cfg.z_moving, cfg.min_yaw_rate_rad_s)
    moves = turns or speed.differs_from_zero(cfg.z_moving, cfg.min_speed_mm_s)
    if not moves:
        return "none"
    if turns:
        return "left" if yaw.value > 0 else ("R" if speed.value > 0 else "other")
    return "S+" if speed.value > 0 else "S-"


def _choose_modes(response: Sequence[FrequencyResponse]) -> dict[str, FrequencyResponse]:
    """One frequency per mode: the middle of the widest band of its class.

    A band is a run of consecutive swept frequencies of one class.  Its middle is the
    frequency farthest from a change of class, so a drift of the robot's response
    (temperature, wear) is least likely to change what the frequency does; and the choice
    does not depend on the noisy speeds, so the chosen frequency's estimate is not
    biased upward, as "the fastest of several equally fast" would be (ties of width: the
    faster band by its mean; even bands: the lower of the two middles).
    """
    out = {}
    for mode in _MODES:
        bands: list[list[int]] = []
        for i, fr in enumerate(response):
            if fr.label != mode:
                continue
            if bands and bands[-1][-1] == i - 1:
                bands[-1].append(i)
            else:
                bands.append([i])
        if not bands:
            continue

        def rank(band: list[int], mode: str = mode) -> tuple[int, float]:
            pace = [abs(response[i].yaw.value if mode == "R" else response[i].speed.value)
                    for i in band]
            return len(band), float(np.mean(pace))

        band = max(bands, key=rank)
        out[mode] = response[band[(len(band) - 1) // 2]]
    return out


def _noise(parts: Sequence[tuple[NDArray[np.float64], NDArray[np.bool_]]],
           rmin_mm: float) -> NoiseEstimate:
    """Process and measurement noise from residual world increments (unit ones only).

    Per component: ``σ_w² = γ0 + 2γ1``, ``σ_m² = -γ1``; the excess kurtosis of the
    process noise is that of the increments over ``(σ_w²/γ0)²`` (Gaussian tracking
    noise adds no fourth cumulant).  The amplitude pools x, y (in R_min) and θ (rad),
    each weighted by the inverse variance of its ``σ_w²`` estimate (∝ n / γ0²).
    """
    keys, units = ("x", "y", "theta"), (rmin_mm, rmin_mm, 1.0)
    process, measure, kurt, kurt_w, var_n, var_w = {}, {}, [], [], [], []
    for c, key in enumerate(keys):
        cols = [(e[:, c], unit) for e, unit in parts]
        n = sum(len(col) for col, _ in cols)
        stats = [_autocov(col, unit) for col, unit in cols]
        g0 = sum(a * len(col) for (a, _, _), (col, _) in zip(stats, cols, strict=True)) / max(n, 1)
        g1 = sum(b * p for _, b, p in stats) / max(sum(p for *_, p in stats), 1)
        m4 = sum(float(np.sum(col ** 4)) for col, _ in cols) / max(n, 1)
        var_c = max(g0 + 2.0 * g1, 1e-18)
        process[key], measure[key] = math.sqrt(var_c), math.sqrt(max(-g1, 0.0))
        share = var_c / g0 if g0 > 0 else 0.0
        if share > 0.05:
            kurt.append((m4 / g0 ** 2 - 3.0) / share ** 2)
            kurt_w.append(n * share ** 4)  # ∝ 1 / its variance, 24 / (n·share⁴)
        var_n.append(var_c / units[c] ** 2)
        var_w.append(n * (units[c] ** 2 / max(g0, 1e-18)) ** 2)
    excess = float(np.average(kurt, weights=kurt_w)) if kurt else 0.0
    excess_se = math.sqrt(24.0 / sum(kurt_w)) if kurt_w else math.inf
    kind = min(_KURTOSIS, key=lambda k: abs(_KURTOSIS[k] - excess))
    sd = math.sqrt(float(np.average(var_n, weights=var_w))) if sum(var_w) > 0 else 0.0
    return NoiseEstimate(kind, sd * (math.sqrt(3.0) if kind == "uniform" else 1.0),
                         process, measure, excess, excess_se)


def identify(sources: Sequence[LogSource], config: IdentifyConfig | None = None
             ) -> Identification:
    """Identify the robot from its logs (see the module docstring for the method).

    Parameters
    ----------
    sources : sequence of LogSource
        From :func:`load_logs`.
    config : IdentifyConfig, optional

    Returns
    -------
    Identification

    Raises
    ------
    ValueError
        One line: no stretch driven with the output on, too few tracked frames at a
        frequency, a robot that never moved, or a mode (S+, S-, R) that no frequency
        drives.
    """
    cfg = config or IdentifyConfig()
    stretches, lat, by_hz, response = _analyse(sources, cfg)
    if all(fr.label == "none" for fr in response):
        raise ValueError(f"the robot never moved: no frequency of {_hz_list(by_hz)} Hz moved "
                         "it beyond its interval (is the amplifier on, the robot on the "
                         "electrodes?)")
    modes = _choose_modes(response)
    missing = [m for m in _MODES if m not in modes]
    if missing:
        found = ", ".join(f"{fr.frequency_hz:g} Hz {fr.label}" for fr in response)
        raise ValueError(f"no frequency drives mode {', '.join(missing)}: a robot file "
                         f"needs S+, S- and R; found {found}")
    r = modes["R"]
    rmin = r.speed.value / abs(r.yaw.value)  # the radius of the R arc, mm
    rmin_se = rmin * math.hypot(r.speed.se / r.speed.value, r.yaw.se / r.yaw.value)
    dt = float(np.median(np.concatenate([np.diff(st.t) for st in stretches])))
    return Identification(tuple(response), modes, Estimate(rmin, rmin_se),
                          _noise(_residuals(response, by_hz), rmin), lat, dt, tuple(sources))


def measure_response(sources: Sequence[LogSource], config: IdentifyConfig | None = None
                     ) -> dict[float, FrequencyResponse]:
    """Each logged frequency's response, as :func:`identify` estimates it, without
    choosing modes: a sweep uses it to decide whether a frequency needs another run.

    Returns
    -------
    dict of float to FrequencyResponse
        By frequency, Hz.

    Raises
    ------
    ValueError
        One line: no frames with the output ON, or too few tracked frames at a
        frequency.
    """
    response = _analyse(sources, config or IdentifyConfig())[3]
    return {fr.frequency_hz: fr for fr in response}


def _analyse(sources: Sequence[LogSource], cfg: IdentifyConfig
             ) -> tuple[list[_Stretch], int, dict[float, list[tuple[_Stretch, _Increments]]],
                        list[FrequencyResponse]]:
    """The driven stretches, the latency, the increments by frequency and the response."""
    stretches = [st for s in sources for st in _stretches(s)]
    if not stretches:
        raise ValueError("no log has frames with the output ON: nothing to identify (was "
                         "the sweep armed?)")
    lat = _latency(stretches, cfg.max_latency_frames)
    by_hz = _driven_increments(stretches, lat, cfg)
    # Two passes: each frequency's own variance gives the classes; the moving ones give
    # the pooled noise, which then bounds every frequency's variance from below (one
    # frequency's own lag-1 covariance is too noisy to trust alone).
    first = [_frequency_response(hz, by_hz[hz], cfg) for hz in sorted(by_hz)]
    sd = _noise(_residuals(first, by_hz), 1.0)
    pooled = [(float(np.mean([sd.process_sd[k] ** 2 for k in keys])),
               float(np.mean([sd.measurement_sd[k] ** 2 for k in keys])))
              for keys in (("x", "y"), ("x", "y"), ("theta",))]
    response = [_frequency_response(hz, by_hz[hz], cfg, pooled) for hz in sorted(by_hz)]
    return stretches, lat, by_hz, response


def _driven_increments(stretches: Sequence[_Stretch], lat: int, cfg: IdentifyConfig
                       ) -> dict[float, list[tuple[_Stretch, _Increments]]]:
    """Per frequency, the driven increments of each stretch (latency applied, bad frames
    dropped)."""
    by_hz: dict[float, list[tuple[_Stretch, _Increments]]] = {}
    for st in stretches:
        lo, hi = st.first_on + lat, min(st.last_on + lat + 1, len(st.t) - 1)
        rows = np.flatnonzero(st.good[lo:hi + 1]) + lo
        if len(rows) >= 3:
            step = np.diff(st.pose[rows], axis=0)
            step[:, 2] = wrap_pi(step[:, 2])
            scale = np.maximum(1.4826 * np.median(np.abs(step - np.median(step, axis=0)),
                                                  axis=0), 1e-6)
            dropped = _drop_bad_frames(st, lo, hi, scale, cfg.outlier_sd)
            if dropped:
                log.info("%s at %g Hz: %d bad frame(s) dropped", st.source.path.name,
                         st.frequency_hz, dropped)
        by_hz.setdefault(st.frequency_hz, []).append((st, _increments(st, lo, hi)))
    return by_hz


def _residuals(response: Sequence[FrequencyResponse],
               by_hz: Mapping[float, Sequence[tuple[_Stretch, _Increments]]]
               ) -> list[tuple[NDArray[np.float64], NDArray[np.bool_]]]:
    """World residual increments of the frequencies that move the robot."""
    return [_world_residuals(inc, fr) for fr in response if fr.label != "none"
            for _, inc in by_hz[fr.frequency_hz]]


def _hz_list(by_hz: Mapping[float, Any]) -> str:
    return ", ".join(f"{hz:g}" for hz in sorted(by_hz))


def _frequency_response(hz: float, parts: Sequence[tuple[_Stretch, _Increments]],
                        cfg: IdentifyConfig,
                        pooled: Sequence[tuple[float, float]] = ((0.0, 0.0),) * 3
                        ) -> FrequencyResponse:
    count = sum(len(inc.dt) for _, inc in parts)
    if count < cfg.min_frames:
        names = ", ".join(sorted({st.source.path.name for st, _ in parts}))
        raise ValueError(f"{hz:g} Hz ({names}): only {count} tracked increments with the "
                         f"output ON, at least {cfg.min_frames} are needed (sweep it again "
                         "with a longer --dwell)")
    est = [_rate([(inc.body[:, c], inc.dt, inc.unit) for _, inc in parts], pooled[c])
           for c in range(3)]
    return FrequencyResponse(hz, count, est[0], est[1], est[2], _classify(est[0], est[2], cfg),
                             tuple(sorted({st.source.path.name for st, _ in parts})))


def _world_residuals(inc: _Increments, fr: FrequencyResponse
                     ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """World-frame increments minus the frequency's mean motion."""
    c, s = np.cos(inc.mid), np.sin(inc.mid)
    v, w = fr.speed.value * inc.dt, fr.slip.value * inc.dt
    e = inc.world - np.column_stack([v * c - w * s, v * s + w * c, fr.yaw.value * inc.dt])
    return e, inc.unit

"""The compiled engine of :func:`hybrid.simulate.simulate_batch`: can it run, and running it.

:func:`unsupported` says why a batch needs the NumPy engine ("" if it does not): numba
missing, a batch the kernel lacks (an unknown schedule, a Controller or Automaton
subclass), or elementary functions that would not round as
NumPy's do on this machine — checked once per process on fixed probe values, for
NumPy's SVML and for the C library (see :mod:`hybrid.kernel`).  :func:`run_compiled`
packs a batch into the kernel's arrays and fills the batch's per-run outcomes.

**The first use.**  Compiling the kernel takes about 20 s, once: numba caches it.  Until
it is in the cache the "auto" engine does not wait for it: the first call starts
:mod:`hybrid.kernel_prepare` in the background and runs NumPy meanwhile (the same
outcomes); later calls, in this process or others, load the cached kernel in well under
a second.  Set ``SOFTDUBINS_KERNEL_COMPILE=wait`` to compile in the foreground instead.

numba is imported on first use.  Unless ``NUMBA_THREADING_LAYER`` or
``NUMBA_THREADING_LAYER_PRIORITY`` is set, this module sets the latter to "tbb workqueue
omp" (GNU OpenMP aborts a process forked after it ran, and the studies' local pools
fork); calls are serialised (the workqueue layer is not thread-safe).
"""

from __future__ import annotations

import functools
import logging
import math
import os
import sys
import threading
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hybrid.automaton import Automaton
from hybrid.controller import Controller
from hybrid.guards import Layout
from hybrid.kernel_prepare import COMPILE_VARIABLE, from_cache, prepare_in_background
from hybrid.loop import RunGoals
from hybrid.schedules import KnotSchedule, PowerSchedule

if TYPE_CHECKING:
    from hybrid.simulate import _Batch

__all__ = ["EXACT_VARIABLE", "prepared", "run_compiled", "unsupported"]

log = logging.getLogger(__name__)
_LOCK = threading.Lock()

_LAYERS = ("NUMBA_THREADING_LAYER", "NUMBA_THREADING_LAYER_PRIORITY")
if "numba" not in sys.modules and not set(_LAYERS) & set(os.environ):
    os.environ[_LAYERS[1]] = "tbb workqueue omp"  # read when numba is imported
#: Exponents NumPy's ``array ** float`` computes without pow (fast_scalar_power), by code.
_FAST_POWER = {2.0: 1, 0.5: 2, 1.0: 3, 0.0: 4}


@functools.cache
def _kernel() -> ModuleType | str:
    """hybrid.kernel, or why it cannot be used."""
    try:
        import numba
    except ImportError:
        return "numba is not installed"
    config: Any = numba.config
    if not set(_LAYERS) & set(os.environ):  # numba imported first: before it starts threads
        config.THREADING_LAYER_PRIORITY = ["tbb", "workqueue", "omp"]
    from hybrid import kernel
    return kernel


def _within_ulps(got: NDArray[np.float64], expected: NDArray[np.float64], ulps: float) -> bool:
    """Whether ``got`` is ``expected`` to ``ulps`` units in the last place (same NaNs and
    infinities)."""
    finite = np.isfinite(expected)
    if not np.array_equal(got[~finite], expected[~finite], equal_nan=True):
        return False
    error = np.abs(got[finite] - expected[finite])
    return bool(np.all(error <= ulps * np.spacing(np.abs(expected[finite]))))


#: Largest error of libmvec's routines allowed against NumPy's, in ulp (glibc states 4).
MVEC_ULPS = 4.0
#: Set to 1 for a kernel that rounds every operation as the NumPy engine does (no libmvec).
EXACT_VARIABLE = "SOFTDUBINS_EXACT_KERNEL"


@functools.cache
def _flags() -> tuple[bool, bool, bool] | str:
    """(svml, port, vec): whether the kernel must call NumPy's SVML (else the C library)
    and may use its written-out hypot (else the C library's) to round as NumPy does here,
    and whether it uses libmvec instead (faster; within :data:`MVEC_ULPS` of NumPy); or why
    nothing matches.  Decided on fixed probe values, NumPy's results against the kernel's."""
    kernel = _kernel()
    if isinstance(kernel, str):
        return kernel
    import llvmlite.binding as llvm
    from numba.core import config as numba_config

    from hybrid import vecmath

    rng = np.random.default_rng(14)
    n = 4096
    y, x = rng.uniform(-20.0, 20.0, (2, n))
    y[:8], x[:8] = (0.0, -0.0, 1e-300, -3.0, 0.0, 5.0, -1.0, 2.0), (-1.0, -2.0, 1.0, 0.0, 3.0,
                                                                     -1e-300, -1.0, 2.0)
    base = rng.uniform(0.0, 1.0, n)
    base[:3] = (1.0, 0.5, 1e-12)
    expo = np.repeat([math.log(2.0) / math.log(10.0), 0.3, 1.7, 7.25], n // 4)
    with np.errstate(divide="ignore"):
        expected = np.stack([np.arctan2(y, x), base ** expo, np.log1p(-base), np.sin(x),
                             np.cos(x), np.hypot(y, x)])

    def same(use_svml: bool, port: bool, rows: slice) -> bool:
        got = kernel.probe(y, x, base, expo, use_svml, port, False)
        return np.array_equal(got[rows], expected[rows], equal_nan=True)

    config: Any = numba_config  # the target numba compiles for: the host unless set
    features = (config.CPU_FEATURES or "" if config.CPU_NAME
                else llvm.get_host_cpu_features().flatten())
    # SVML takes zmm arguments: AVX-512 in NumPy's dispatch and in numba's target.
    flags = features.split(",")
    avx512 = bool(vecmath.numpy_cpu_features().get("AVX512_SKX")) and "+avx512f" in flags
    calls = [c for c in ([True, False] if vecmath.LINKED and avx512 else [False])
             if same(c, False, slice(0, 5))]
    ports = [p for p in (True, False) if same(False, p, slice(5, 6))]
    svml, port = (calls or [False])[0], (ports or [False])[0]
    vec = (vecmath.MVEC_LINKED and "+avx2" in flags
           and os.environ.get(EXACT_VARIABLE, "0") in ("", "0")
           and _within_ulps(kernel.probe(y, x, base, expo, svml, port, True), expected,
                            MVEC_ULPS))
    if not vec and (not calls or not ports):
        return "NumPy's float64 functions round here as neither SVML nor the C library"
    return svml, port, vec


def _probe_signature() -> tuple[Any, ...]:
    from numba import typeof, types

    return (typeof(np.zeros(8)),) * 4 + (types.boolean,) * 3


def _waits(engine: str) -> bool:
    """Whether ``engine`` compiles the kernel in the foreground when it must."""
    return engine == "compiled" or os.environ.get(COMPILE_VARIABLE) == "wait"


def prepared(engine: str = "auto") -> bool:
    """Whether the compiled engine may run now: always for ``engine="compiled"`` (it
    compiles if it must) or with ``SOFTDUBINS_KERNEL_COMPILE=wait``; for "auto", whether
    the kernel's probe is compiled (else its compilation starts in the background)."""
    if _waits(engine):
        return True
    kernel = _kernel()
    if isinstance(kernel, str) or from_cache(kernel.probe, _probe_signature()):
        return True
    prepare_in_background()
    return False


def unsupported(batch: _Batch, engine: str = "compiled") -> str:
    """Why the compiled engine cannot run ``batch`` (now, for ``engine``); "" when it can."""
    ctrl = batch.ctrl
    if type(ctrl) is not Controller or type(ctrl.automaton) is not Automaton:
        return "it runs the Controller and Automaton classes only, not subclasses"
    if not isinstance(ctrl.layout, Layout):
        return "it knows the threshold layouts' cells, not the synthesis table"
    if ctrl.layout.distance:
        return "it knows cells over s/s0, not over the distance"
    if batch.mission.heading_of(np.zeros(1, dtype=np.intp)) is not None:
        return "it steers to points, not to goal headings"
    if type(ctrl.schedule) not in (PowerSchedule, KnotSchedule):
        return f"it knows PowerSchedule and KnotSchedule, not {type(ctrl.schedule).__name__}"
    if not prepared(engine):
        return "it is being compiled in the background (its first use)"
    flags = _flags()
    return flags if isinstance(flags, str) else ""


def _i64(rows: object) -> NDArray[np.int64]:
    return np.ascontiguousarray(rows, dtype=np.int64)


def _f64(rows: object) -> NDArray[np.float64]:
    return np.ascontiguousarray(rows, dtype=np.float64)


def run_compiled(batch: _Batch, engine: str = "compiled") -> bool:
    """Run every run of ``batch`` in the kernel: fills its outcomes and ``steps``.  For
    ``engine="auto"`` and a kernel not yet compiled, starts its compilation in the
    background and returns False instead (nothing run)."""
    kernel = _kernel()
    assert not isinstance(kernel, str), "check unsupported() first"
    args = _packed(batch)
    if not _waits(engine) and not from_cache(kernel.run_kernel, _types(args)):
        prepare_in_background()
        return False
    with _LOCK:
        batch.steps = int(kernel.run_kernel(*args))
    _fill_recorders(batch, args[-2], args[-1])
    return True


def _recorded(batch: _Batch) -> tuple[NDArray[np.float64], NDArray[np.int64], list[int]]:
    """The kernel's empty recording arrays for ``batch`` (NaN poses, -1 codes; a row per
    recorded run of every group) and the first row of each group."""
    rows = [rec.poses.shape[0] for rec in batch.recorders]
    cols = max([rec.poses.shape[1] for rec in batch.recorders if rec.on], default=1)
    first = [0, *np.cumsum(rows).tolist()]
    return (np.full((first[-1], cols, 3), np.nan), np.full((first[-1], cols), -1, np.int64),
            first[:-1])


def _fill_recorders(batch: _Batch, traj: NDArray[np.float64], codes: NDArray[np.int64]) -> None:
    """Copy the kernel's recording into the batch's recorders, as the NumPy loop fills
    them (a time for every recorded sample up to the batch's last)."""
    row = 0
    for rec in batch.recorders:
        if not rec.on:
            continue
        n, cols = rec.poses.shape[:2]
        rec.poses[:] = traj[row:row + n, :cols]
        rec.codes[:] = codes[row:row + n, :cols]
        rec.times = [k * batch.ctrl.sample_time for k in range(0, batch.steps + 1, rec.every)]
        row += n


def _types(args: tuple[Any, ...]) -> tuple[Any, ...]:
    from numba import typeof

    return tuple(typeof(a) for a in args)


def _packed(batch: _Batch) -> tuple[Any, ...]:
    """The arguments of :func:`hybrid.kernel.run_kernel` for ``batch``."""
    flags = _flags()
    assert not isinstance(flags, str), "check unsupported() first"
    ctrl, aut, sched = batch.ctrl, batch.ctrl.automaton, batch.ctrl.schedule
    dt = ctrl.sample_time
    knots = isinstance(sched, KnotSchedule)
    power = ((sched.far, sched.near, sched.knee, sched.exponent)
             if isinstance(sched, PowerSchedule) else (0.0, 0.0, 1.0, 1.0))
    cf = _f64([dt, ctrl.goal_radius, aut.hysteresis, *power])
    width = int(batch.lat.max()) + 1
    ci = _i64([aut.done_code, aut.safe_code, knots, 0 if knots else _FAST_POWER.get(power[3], 0),
               width, batch.table is not None, flags[0], batch.mission.size, flags[1], flags[2]])
    assert isinstance(ctrl.layout, Layout), "check unsupported() first"
    t = ctrl.layout._table
    cells_f = _f64(np.hstack([t[k] for k in ("lo", "lo_vt", "hi", "hi_vt", "r_lo", "r_hi")]))
    cells_i = _i64(np.hstack([t[k] for k in ("lo_closed", "hi_closed", "r_open")]
                             + [t["guard"][:, None]]))
    xp, fp = (sched.ratios, sched.values) if isinstance(sched, KnotSchedule) else ((0.0,), (0.0,))
    gf: list[list[float]] = []
    gi: list[list[int]] = []
    kick_f: list[list[float]] = []
    kick_k: list[int] = []
    traj, codes, rows = _recorded(batch)
    for g, (robot, camp) in enumerate(zip(batch.robots, batch.campaigns, strict=True)):
        scale = batch.scale[g]
        drift = np.array(robot.disturbance.drift) * scale  # as _Batch._disturb
        on = g in batch.disturbed and bool(drift.any())
        step = drift * dt
        gf.append([robot.amplitude, scale, step[0], step[1]])
        lo = len(kick_k)
        if g in batch.disturbed:
            for k, kick in batch.kicks[g]:
                kick_f.append([kick.dx * scale, kick.dy * scale, kick.dtheta])
                kick_k.append(k)
        rec = batch.recorders[g]
        gi.append([camp.first_run, int(batch.limit_steps[g]), int(batch.lat[g]),
                   robot.integrator == "exact", batch.kind_of[g], on, lo, len(kick_k),
                   rec.every, rec.poses.shape[0], rows[g]])
    table = batch.table if batch.table is not None else np.zeros((1, 1, 3))
    mission = batch.mission
    per_run = isinstance(mission, RunGoals)
    goals = np.zeros((1, 2)) if per_run else mission.goals
    run_goals = mission.goals if per_run else np.zeros((0, 2))
    return (cf, ci, _f64(goals), _f64(run_goals), _f64(batch.starts), cells_f, cells_i,
            _i64(aut._codes), _i64(aut._guard_of_code), _f64(xp), _f64(fp), _i64(batch.offset),
            _f64(gf), _i64(gi), np.array(batch.keys, dtype=np.uint64), _f64(batch.u1),
            _f64(batch.u2), _f64(kick_f).reshape(-1, 3), _i64(kick_k), _f64(table),
            batch.time_to_reach, batch.out_path, batch.out_switches, batch.out_goals,
            batch.final_pose, traj, codes)

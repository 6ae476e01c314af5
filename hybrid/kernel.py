"""The closed loop of :mod:`hybrid.simulate` compiled with numba: same runs, same numbers.

:func:`run_kernel` is the NumPy loop (``hybrid.simulate._Batch.loop``) rewritten for one
run at a time: observe → guards → DONE/SAFE → waypoints → switches → latency → motion →
noise → drift and kicks, every float operation as the NumPy path does it and in its
order, so each run ends with the same outcome and the same pose bits.  Its inputs are
plain arrays packed by :mod:`hybrid.kernel_run`; its outputs are per-run arrays of N
(nothing of size steps × N).  Runs are independent of each other, so the results do
not depend on the number of threads or on how the runs are split among them.

**Rounding like NumPy.**  On an AVX-512 CPU NumPy computes float64 ``arctan2``,
``power`` and ``log1p`` with its bundled SVML, 8 lanes at a time, which rounds
differently from the C library in about 1 input in 10.  The kernel calls the same
routines (:mod:`hybrid.svml`) where :mod:`hybrid.kernel_run` found that NumPy uses
them (``svml`` flag), the C library's otherwise.  So each parallel chunk steps
:data:`LANES` runs side by side (a lane takes the chunk's next run when its run ends);
the loops over the lanes vectorise.  ``hypot`` is glibc's algorithm (≥ 2.35) written
out, used where it was found to round as the C library's (``port`` flag).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from hybrid.vecmath import atan2_4, atan2_8, cos_4, log1p_4, log1p_8, pow_4, pow_8, sin_4

__all__ = ["CHUNK", "LANES", "probe", "run_kernel"]

#: Runs stepped together in one chunk (a multiple of SVML's 8 lanes).
LANES = 16
#: Runs per parallel iteration.
CHUNK = 256
_jit = njit(error_model="numpy")  # x / 0 = inf, as NumPy
# Inlined by numba: functions of arrays shared by the threads (no reference counting).
_inline = njit(error_model="numpy", inline="always")


# Row functions: on rows of a 2-D C-contiguous array ``a`` (indices, not views of it).
@_inline
def _atan2_rows(a, y, x, out, svml, vec):
    n = a.shape[1]
    if svml:
        for i in range(0, n, 8):
            atan2_8(a, y * n + i, a, x * n + i, a, out * n + i)
    elif vec:
        for i in range(0, n, 4):
            atan2_4(a, y * n + i, a, x * n + i, a, out * n + i)
    else:
        for i in range(n):
            a[out, i] = math.atan2(a[y, i], a[x, i])


@_inline
def _pow_rows(a, x, e, out, svml, vec):
    n = a.shape[1]
    if svml:
        for i in range(0, n, 8):
            pow_8(a, x * n + i, a, e * n + i, a, out * n + i)
    elif vec:
        for i in range(0, n, 4):
            pow_4(a, x * n + i, a, e * n + i, a, out * n + i)
    else:
        for i in range(n):
            a[out, i] = a[x, i] ** a[e, i]


@_inline
def _log1p_rows(a, x, out, svml, vec):
    n = a.shape[1]
    if svml:
        for i in range(0, n, 8):
            log1p_8(a, x * n + i, a, out * n + i)
    elif vec:
        for i in range(0, n, 4):
            log1p_4(a, x * n + i, a, out * n + i)
    else:
        for i in range(n):
            a[out, i] = math.log1p(a[x, i])


@_inline
def _sin_cos_rows(a, x, sin_out, cos_out, vec):
    """a[cos_out] = cos(a[x]), and a[sin_out] = sin(a[x]) unless sin_out < 0."""
    n = a.shape[1]
    if vec:
        for i in range(0, n, 4):
            if sin_out >= 0:
                sin_4(a, x * n + i, a, sin_out * n + i)
            cos_4(a, x * n + i, a, cos_out * n + i)
    else:
        for i in range(n):
            if sin_out >= 0:
                a[sin_out, i] = math.sin(a[x, i])
            a[cos_out, i] = math.cos(a[x, i])


_SCALE, _LARGE, _TINY, _EPS54 = 2.0 ** -600, 2.0 ** 511, 2.0 ** -511, 2.0 ** -54


@_jit
def _hypot_kernel(ax, ay):
    h = math.sqrt(ax * ax + ay * ay)
    d1, d2 = h - ay, h - ax
    c = h <= 2.0 * ay  # both branches computed: no misprediction
    t1 = ax * (2.0 * d1 - ax) if c else 2.0 * d2 * (ax - 2.0 * ay)
    t2 = (d1 - 2.0 * (ax - ay)) * d1 if c else (4.0 * d2 - ay) * ay + d2 * d2
    return h - (t1 + t2) / (2.0 * h)


@_jit
def _hypot(x, y, port):
    """math.hypot(x, y); with ``port``, glibc's e_hypot.c (no FMA) written out."""
    if not port or not (math.isfinite(x) and math.isfinite(y)):
        return math.hypot(x, y)
    x, y = abs(x), abs(y)
    ax, ay = max(x, y), min(x, y)
    if ax > _LARGE:
        return ax + ay if ay <= ax * _EPS54 else _hypot_kernel(ax * _SCALE, ay * _SCALE) / _SCALE
    if ay < _TINY:
        return ax + ay if ax >= ay / _EPS54 else _hypot_kernel(ax / _SCALE, ay / _SCALE) * _SCALE
    return ax + ay if ay <= ax * _EPS54 else _hypot_kernel(ax, ay)


@njit(cache=True, error_model="numpy")
def probe(y, x, base, expo, svml, port, vec):
    """atan2(y, x), base**expo, log1p(-base), sin(x), cos(x), hypot(y, x) as the kernel
    computes them (size a multiple of 8), for the check against NumPy."""
    a = np.empty((10, y.size))
    a[0], a[1], a[2], a[3], a[4] = y, x, base, expo, -base
    _atan2_rows(a, 0, 1, 5, svml, vec)
    _pow_rows(a, 2, 3, 6, svml, vec)
    _log1p_rows(a, 4, 7, svml, vec)
    _sin_cos_rows(a, 1, 8, 9, vec)
    out = np.empty((6, y.size))
    out[:5] = a[5:]
    for i in range(y.size):
        out[5, i] = math.sqrt(y[i] * y[i] + x[i] * x[i]) if vec else _hypot(y[i], x[i], port)
    return out


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_TWO_PI = 2.0 * math.pi
_EPS = float(np.finfo(np.float64).eps)  # np.sinc's stand-in for 0

# Controller scalars: cf (float) and ci (int) entries.
DT, RADIUS, HYST, FAR, NEAR, KNEE, EXPO = range(7)
DONE, SAFE, KNOTS, PMODE, WIDTH, TABLE, SVML, NGOALS, PORT, VEC = range(10)
# Group columns: gf (float) and gi (int).
AMP, SCALE, DRIFT_X, DRIFT_Y = range(4)
(FIRST, LIMIT, LAT, EXACT, KIND, DRIFT_ON, KICK_LO, KICK_HI, REC_EVERY, REC_RUNS,
 REC_ROW) = range(11)
# Lane rows, one quantity of all LANES lanes each: lf (float) and li (int); the group's
# values are copied into the lane with its run, so that the loops over lanes vectorise.
(X, Y, T, S0, PATH, S, R, DY, DX, ATAN, BASE, POW, EXP, NX, NY, NT, U0, U1, U2, U3, IX, IY,
 IT, GX, GY, LAMP, LSCALE, LDRIFT_X, LDRIFT_Y, COS_T, SIN_T, ANG0, ANG1, COS0, SIN0,
 COS1, V, VT, NLOG0, NLOG1, LOG0, LOG1, VEL, RATE) = range(44)
(RUN, GRP, K, IDX, PREV, LAST, SW, NGOAL, CODE, SEL, VALID, ZERO, MOVED, NOISY, RARE, LKIND,
 LOCAL, LDRIFT, ANY, WANT, GUARD, HELD, LEXACT) = range(23)


@_jit
def _mix(z):
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@_jit
def _unit(z):
    """A uniform in [0, 1) from 64 random bits (noise._uniforms)."""
    return np.float64(_mix(z) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@_jit
def _np_mod(a, b):
    """np.mod of floats (npy_divmod)."""
    m = a if abs(a) < b else np.fmod(a, b)  # (b > 0) fmod is exact: a itself when |a| < b
    if m != 0.0:
        if (b < 0.0) != (m < 0.0):
            m += b
    else:
        m = math.copysign(0.0, b)
    return m


@_inline
def _interp(x, xp, fp):
    """np.interp(x, xp, fp) for one x (xp strictly increasing)."""
    n = xp.size
    if n == 1:
        return fp[0]
    if math.isnan(x):
        return x
    if x > xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    j = np.searchsorted(xp, x, side="right") - 1
    if j == n - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    res = slope * (x - xp[j]) + fp[j]
    if math.isnan(res):
        res = slope * (x - xp[j + 1]) + fp[j + 1]
        if math.isnan(res) and fp[j] == fp[j + 1]:
            res = fp[j]
    return res


@_inline
def _guards(lf, li, margin, want_row, out_row, cells_f, cells_i):
    """Layout._cell_membership of every lane's (r, v) at its v_t: li[out_row] = the guard
    of the first cell widened by ``margin`` that holds it, among the cells of guard
    li[want_row] (-1: of any guard; -2: of none), else -1.  Cell by cell over the lanes,
    without branches: the lane loop vectorises, and which cell holds a noisy observation
    is unpredictable anyway."""
    n = lf.shape[1]
    for ln in range(n):
        li[out_row, ln] = -1
    for c in range(cells_f.shape[0]):
        lo0, lo1, hi0, hi1 = cells_f[c, 0], cells_f[c, 1], cells_f[c, 2], cells_f[c, 3]
        r_lo, r_hi = cells_f[c, 4], cells_f[c, 5]
        lo_closed, hi_closed = cells_i[c, 0] != 0, cells_i[c, 1] != 0
        r_open, guard = cells_i[c, 2] != 0, cells_i[c, 3]
        for ln in range(n):
            v, vt, r, want = lf[V, ln], lf[VT, ln], lf[R, ln], li[want_row, ln]
            lo = lo0 + lo1 * vt - margin
            hi = hi0 + hi1 * vt + margin
            above = (v > lo) | (lo_closed & (v == lo))
            below = (v < hi) | (hi_closed & (v == hi))
            inside = (r >= r_lo) & ((r < r_hi) | r_open)
            hit = above & below & inside & ((want == -1) | (want == guard))
            li[out_row, ln] = guard if hit & (li[out_row, ln] < 0) else li[out_row, ln]


@_inline
def _hypot_rows(lf, li, a, b, out, port, vec):
    """lf[out] = hypot(lf[a], lf[b]) on every lane: libmvec's (``vec``), or glibc's common
    case vectorised and the rest (or everything, without ``port``) one by one."""
    if vec:  # within 1 ulp of hypot (no overflow: coordinates are bounded by MAX_COORDINATE)
        for ln in range(lf.shape[1]):
            lf[out, ln] = math.sqrt(lf[a, ln] * lf[a, ln] + lf[b, ln] * lf[b, ln])
        return
    for ln in range(lf.shape[1]):
        x, y = abs(lf[a, ln]), abs(lf[b, ln])
        ax, ay = max(x, y), min(x, y)
        lf[out, ln] = _hypot_kernel(ax, ay)
        li[RARE, ln] = not ((ax <= _LARGE) & (ay >= _TINY) & (ay > ax * _EPS54))
    for ln in range(lf.shape[1]):
        if li[RARE, ln] or not port:
            lf[out, ln] = _hypot(lf[a, ln], lf[b, ln], port)


@_inline
def _decide(lf, li, cf, ci, goals, cells_f, cells_i, gcode, gofc, xp, fp):
    """observe + Automaton.decide on the lanes with li[SEL] set: li[CODE]."""
    n = lf.shape[1]
    for ln in range(n):
        lf[DX, ln] = lf[GX, ln] - lf[X, ln]
        lf[DY, ln] = lf[GY, ln] - lf[Y, ln]
    _hypot_rows(lf, li, DX, DY, S, ci[PORT], ci[VEC])
    knee = cf[KNEE]
    for ln in range(n):  # s/s0, validity and np.clip(1 - r, 0, 1), vectorised
        s, s0 = lf[S, ln], lf[S0, ln]
        ok = (math.isfinite(lf[X, ln]) & math.isfinite(lf[Y, ln]) & math.isfinite(lf[T, ln])
              & math.isfinite(s0) & (s0 >= 0.0))
        ratio = s / s0 if s0 > 0.0 else (0.0 if s == 0.0 else math.inf)
        r = ratio if ok else 0.0
        lf[R, ln] = r
        li[VALID, ln] = ok
        li[ZERO, ln] = (lf[DX, ln] == 0.0) & (lf[DY, ln] == 0.0)
        r = 0.0 if r < 0.0 else r
        b = 1.0 - r  # 0.5 where the far value is taken (unused)
        lf[BASE, ln] = 0.5 if r > knee else (0.0 if b < 0.0 else (1.0 if b > 1.0 else b))
    _atan2_rows(lf, DY, DX, ATAN, ci[SVML], ci[VEC])
    pmode = ci[PMODE]
    if ci[KNOTS] == 0 and pmode == 0:
        _pow_rows(lf, BASE, EXP, POW, ci[SVML], ci[VEC])
    for ln in range(n):
        if li[SEL, ln] == 0:
            continue
        pt = lf[T, ln]
        bearing = pt if li[ZERO, ln] else lf[ATAN, ln]
        wrapped = math.pi - _np_mod(math.pi - (pt - bearing), _TWO_PI)
        v = math.pi if wrapped <= -math.pi else wrapped
        ok = li[VALID, ln] != 0
        v = v if ok else 0.0
        r = lf[R, ln]
        rr = 0.0 if r < 0.0 else r
        if ci[KNOTS] != 0:
            vt = _interp(rr, xp, fp)
        elif rr > cf[KNEE]:
            vt = cf[FAR]
        else:
            b = lf[BASE, ln]  # base ** exponent as NumPy's fast_scalar_power takes it
            p = lf[POW, ln] if pmode == 0 else (b * b if pmode == 1 else (
                math.sqrt(b) if pmode == 2 else (b if pmode == 3 else 1.0)))
            vt = cf[NEAR] * p
        lf[V, ln], lf[VT, ln] = v, vt
        prev = li[PREV, ln]
        li[ANY, ln] = -1
        li[WANT, ln] = gofc[prev] if cf[HYST] > 0.0 and prev >= 0 and gofc[prev] >= 0 else -2
    _guards(lf, li, 0.0, ANY, GUARD, cells_f, cells_i)
    if cf[HYST] > 0.0:
        _guards(lf, li, cf[HYST], WANT, HELD, cells_f, cells_i)
    for ln in range(n):
        if li[SEL, ln] == 0:
            continue
        ok = li[VALID, ln] != 0
        index = li[GUARD, ln]
        if cf[HYST] > 0.0 and li[HELD, ln] >= 0:  # hysteresis: the previous guard, widened
            index = li[HELD, ln]
        prev = li[PREV, ln]
        code = gcode[index] if index >= 0 else ci[SAFE]
        if ok and lf[S, ln] <= cf[RADIUS]:
            code = ci[DONE]
        if prev == ci[DONE]:
            code = ci[DONE]
        li[CODE, ln] = code if ok else ci[SAFE]


@_jit
def _start(ln, run, g, lf, li, lkey, gf, gi, keys, offsets, goals, run_goals, starts, port):
    """Put run ``run`` of group g in lane ln, at its first sample (LoopState.start): its
    start, and its goal (run_goals[run] if it has its own, else the mission's first)."""
    li[RUN, ln], li[GRP, ln], li[K, ln], li[IDX, ln] = run, g, 0, 0
    li[PREV, ln], li[LAST, ln], li[SW, ln], li[NGOAL, ln] = -1, -1, 0, 0
    li[LKIND, ln], li[LOCAL, ln] = gi[g, KIND], gi[g, FIRST] + run - offsets[g]
    li[LDRIFT, ln], lkey[ln] = gi[g, DRIFT_ON], keys[g]
    lf[LAMP, ln], lf[LSCALE, ln] = gf[g, AMP], gf[g, SCALE]
    lf[LDRIFT_X, ln], lf[LDRIFT_Y, ln] = gf[g, DRIFT_X], gf[g, DRIFT_Y]
    lf[X, ln], lf[Y, ln], lf[T, ln] = starts[run, 0], starts[run, 1], starts[run, 2]
    own = run_goals.shape[0] != 0
    lf[GX, ln] = run_goals[run, 0] if own else goals[0, 0]
    lf[GY, ln] = run_goals[run, 1] if own else goals[0, 1]
    lf[S0, ln] = _hypot(lf[GX, ln] - lf[X, ln], lf[GY, ln] - lf[Y, ln], port)
    lf[PATH, ln] = 0.0


@_jit
def _exact_move(px, py, pt, a, w, dt):
    """One exact arc (plant.step_poses, modes.propagate) at velocity a, yaw rate w."""
    dtheta = w * dt
    half = 0.5 * dtheta
    z = math.pi * (half / math.pi)
    z = z if z != 0.0 else _EPS
    chord = a * dt * (math.sin(z) / z)
    mean = pt + half
    return px + chord * math.cos(mean), py + chord * math.sin(mean), pt + dtheta


@_jit
def _chunk(first, last, cf, ci, goals, run_goals, starts, cells_f, cells_i, gcode, gofc, xp, fp,
           offsets, gf, gi, keys, u1, u2, kick_f, kick_k, table, ttr, path, switches, reached,
           final, traj, tcodes):
    """Runs first … last-1 to their ends; returns the last sample any of them saw."""
    n = LANES
    lf = np.zeros((44, n))
    li = np.zeros((23, n), dtype=np.int64)
    lkey = np.zeros(n, dtype=np.uint64)
    lf[EXP] = cf[EXPO]
    hist = np.zeros((n, ci[WIDTH]), dtype=np.int64)
    done, width, n_goals, dt, port, vec = ci[DONE], ci[WIDTH], ci[NGOALS], cf[DT], ci[PORT], ci[VEC]
    g_next, nxt, live, steps = 0, first, 0, 0
    for ln in range(n):
        li[RUN, ln] = -1
        if nxt < last:
            while nxt >= offsets[g_next + 1]:
                g_next += 1
            _start(ln, nxt, g_next, lf, li, lkey, gf, gi, keys, offsets, goals, run_goals,
                   starts, port)
            nxt += 1
            live += 1
    while live > 0:
        for ln in range(n):
            li[SEL, ln] = li[RUN, ln] >= 0
        for passed in range(n_goals):  # a pose inside several goal radii passes them all
            _decide(lf, li, cf, ci, goals, cells_f, cells_i, gcode, gofc, xp, fp)
            if passed == n_goals - 1:
                break
            moving = 0
            for ln in range(n):
                li[SEL, ln] = (li[RUN, ln] >= 0 and li[CODE, ln] == done
                               and li[IDX, ln] < n_goals - 1)
                if li[SEL, ln]:
                    moving += 1
                    li[NGOAL, ln] += 1
                    li[IDX, ln] += 1
                    g = li[IDX, ln]
                    lf[GX, ln], lf[GY, ln] = goals[g, 0], goals[g, 1]
                    lf[S0, ln] = _hypot(goals[g, 0] - lf[X, ln], goals[g, 1] - lf[Y, ln], port)
                    li[PREV, ln] = -1
            if moving == 0:
                break
        for ln in range(n if traj.shape[0] else 0):  # the recorded runs (simulate._Recorder)
            run = li[RUN, ln]
            g, k = li[GRP, ln], li[K, ln]
            local = run - offsets[g]
            if run >= 0 and local < gi[g, REC_RUNS] and k % gi[g, REC_EVERY] == 0:
                row, col = gi[g, REC_ROW] + local, k // gi[g, REC_EVERY]
                traj[row, col, 0], traj[row, col, 1] = lf[X, ln], lf[Y, ln]
                traj[row, col, 2], tcodes[row, col] = lf[T, ln], li[CODE, ln]
        noisy = 0
        _sin_cos_rows(lf, T, SIN_T, COS_T, vec)
        for ln in range(n):  # switches, ends (the lane takes the next run), latency, motion
            li[MOVED, ln], li[NOISY, ln] = 0, 0
            run = li[RUN, ln]
            if run < 0:
                continue
            code, g, k = li[CODE, ln], li[GRP, ln], li[K, ln]
            finished = code == done
            li[NGOAL, ln] += finished
            if code < done:
                if li[LAST, ln] >= 0 and code != li[LAST, ln]:
                    li[SW, ln] += 1
                li[LAST, ln] = code
            li[PREV, ln] = code
            if finished or k >= gi[g, LIMIT]:
                if finished:
                    ttr[run] = k * dt
                path[run], switches[run], reached[run] = lf[PATH, ln], li[SW, ln], li[NGOAL, ln]
                final[run, 0], final[run, 1], final[run, 2] = lf[X, ln], lf[Y, ln], lf[T, ln]
                steps = max(steps, k)
                li[RUN, ln] = -1
                live -= 1
                if nxt < last:
                    while nxt >= offsets[g_next + 1]:
                        g_next += 1
                    _start(ln, nxt, g_next, lf, li, lkey, gf, gi, keys, offsets, goals,
                           run_goals, starts, port)
                    nxt += 1
                    live += 1
                continue
            executed = code
            if width > 1:  # the command of L samples ago (DONE before the first)
                hist[ln, k % width] = code
                lat = gi[g, LAT]
                executed = hist[ln, (k - lat) % width] if k >= lat else done
            lf[VEL, ln], lf[RATE, ln] = u1[g, executed], u2[g, executed]
            li[LEXACT, ln] = gi[g, EXACT]
            if li[LEXACT, ln]:
                lf[NX, ln], lf[NY, ln], lf[NT, ln] = _exact_move(
                    lf[X, ln], lf[Y, ln], lf[T, ln], lf[VEL, ln], lf[RATE, ln], dt)
            li[MOVED, ln] = 1
            li[NOISY, ln] = executed < done and (ci[TABLE] != 0 or gi[g, KIND] != 0)
            noisy += li[NOISY, ln]
        for ln in range(n):  # the Euler step (plant.step_poses) of the other lanes, vectorised
            euler = li[LEXACT, ln] == 0
            a, w = lf[VEL, ln], lf[RATE, ln]
            lf[NX, ln] = lf[X, ln] + a * lf[COS_T, ln] * dt if euler else lf[NX, ln]
            lf[NY, ln] = lf[Y, ln] + a * lf[SIN_T, ln] * dt if euler else lf[NY, ln]
            lf[NT, ln] = lf[T, ln] + w * dt if euler else lf[NT, ln]
        if noisy and ci[TABLE] == 0:
            gauss = 0
            for ln in range(lf.shape[1]):  # the uniforms of noise.state_noise, vectorised
                gauss += li[NOISY, ln] & (li[LKIND, ln] != 2)
                base = _mix(lkey[ln] + np.uint64(li[K, ln]) * _GOLDEN)
                count = np.uint64(3) if li[LKIND, ln] == 2 else np.uint64(4)
                at = np.uint64(li[LOCAL, ln]) * count + base
                lf[U0, ln], lf[U1, ln] = _unit(at), _unit(at + np.uint64(1))
                lf[U2, ln], lf[U3, ln] = _unit(at + np.uint64(2)), _unit(at + np.uint64(3))
                lf[NLOG0, ln], lf[NLOG1, ln] = -lf[U0, ln], -lf[U1, ln]
                lf[ANG0, ln], lf[ANG1, ln] = _TWO_PI * lf[U2, ln], _TWO_PI * lf[U3, ln]
            if gauss:  # Box–Muller's
                _log1p_rows(lf, NLOG0, LOG0, ci[SVML], vec)
                _log1p_rows(lf, NLOG1, LOG1, ci[SVML], vec)
                _sin_cos_rows(lf, ANG0, SIN0, COS0, vec)
                _sin_cos_rows(lf, ANG1, -1, COS1, vec)
        for ln in range(n if ci[TABLE] else 0):  # the noise increments: from the table
            k, run = li[K, ln], li[RUN, ln]
            if li[NOISY, ln]:
                lf[IX, ln], lf[IY, ln], lf[IT, ln] = table[k, run, 0], table[k, run, 1], table[
                    k, run, 2]
        for ln in range(0 if ci[TABLE] or not noisy else n):  # or drawn: noise.state_noise
            # × amplitude, scale; both kinds on every lane, then the lane's (vectorised)
            uniform = li[LKIND, ln] == 2
            r0, r1 = math.sqrt(-2.0 * lf[LOG0, ln]), math.sqrt(-2.0 * lf[LOG1, ln])  # Box–Muller
            e0 = 2.0 * lf[U0, ln] - 1.0 if uniform else r0 * lf[COS0, ln]
            e1 = 2.0 * lf[U1, ln] - 1.0 if uniform else r0 * lf[SIN0, ln]
            e2 = 2.0 * lf[U2, ln] - 1.0 if uniform else r1 * lf[COS1, ln]
            amp, scale = lf[LAMP, ln], lf[LSCALE, ln]
            lf[IX, ln], lf[IY, ln], lf[IT, ln] = e0 * amp * scale, e1 * amp * scale, e2 * amp
        for ln in range(lf.shape[1]):  # noise, then drift (vectorised)
            on, drift = li[NOISY, ln] != 0, li[LDRIFT, ln] != 0
            nx = lf[NX, ln] + lf[IX, ln] if on else lf[NX, ln]
            ny = lf[NY, ln] + lf[IY, ln] if on else lf[NY, ln]
            lf[NT, ln] = lf[NT, ln] + lf[IT, ln] if on else lf[NT, ln]
            lf[NX, ln] = nx + lf[LDRIFT_X, ln] if drift else nx
            lf[NY, ln] = ny + lf[LDRIFT_Y, ln] if drift else ny
        for ln in range(n if kick_k.size else 0):  # then kicks
            g, k = li[GRP, ln], li[K, ln]
            for q in range(gi[g, KICK_LO], gi[g, KICK_HI]):
                if li[MOVED, ln] and kick_k[q] == k:
                    lf[NX, ln] += kick_f[q, 0]
                    lf[NY, ln] += kick_f[q, 1]
                    lf[NT, ln] += kick_f[q, 2]
        for ln in range(lf.shape[1]):
            lf[DX, ln], lf[DY, ln] = lf[NX, ln] - lf[X, ln], lf[NY, ln] - lf[Y, ln]
        _hypot_rows(lf, li, DX, DY, S, port, vec)
        for ln in range(lf.shape[1]):  # path length and the new poses of the lanes that moved
            on = li[MOVED, ln] != 0
            lf[PATH, ln] = lf[PATH, ln] + lf[S, ln] if on else lf[PATH, ln]
            lf[X, ln] = lf[NX, ln] if on else lf[X, ln]
            lf[Y, ln] = lf[NY, ln] if on else lf[Y, ln]
            lf[T, ln] = lf[NT, ln] if on else lf[T, ln]
            li[K, ln] = li[K, ln] + 1 if on else li[K, ln]
    return steps


@njit(cache=True, parallel=True, error_model="numpy")
def run_kernel(cf, ci, goals, run_goals, starts, cells_f, cells_i, gcode, gofc, xp, fp, offsets,
               gf, gi, keys, u1, u2, kick_f, kick_k, table, ttr, path, switches, reached, final,
               traj, tcodes):
    """Every run of a packed batch (see :mod:`hybrid.kernel_run`); returns the last
    sample any run saw.  Outputs (per run): ttr (NaN on entry), path, switches,
    goals reached, final pose; and the poses and codes of the recorded runs (traj, tcodes:
    NaN and -1 on entry; one row per recorded run, one column per recorded sample)."""
    n = ttr.size
    chunks = (n + CHUNK - 1) // CHUNK
    steps = np.zeros(chunks, dtype=np.int64)
    for c in prange(chunks):
        steps[c] = _chunk(c * CHUNK, min(n, (c + 1) * CHUNK), cf, ci, goals, run_goals, starts,
                          cells_f, cells_i, gcode, gofc, xp, fp, offsets, gf, gi, keys, u1, u2,
                          kick_f, kick_k, table, ttr, path, switches, reached, final, traj,
                          tcodes)
    return steps.max()

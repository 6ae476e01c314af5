"""The partition check of a guard layout (paper §IV-B).

:func:`check_partition` probes, densely and at every boundary, that the guards of a
:class:`~hybrid.guards.Layout` are mutually exclusive and cover r ∈ [0, ∞), v ∈ (-π, π].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hybrid.guards import Layout
from hybrid.schedules import Schedule

__all__ = ["PartitionError", "check_partition"]


class PartitionError(ValueError):
    """A layout whose guards overlap or leave a gap; ``point`` is (r, v) in (-, rad)."""

    def __init__(self, message: str, point: tuple[float, float], modes: tuple[str, ...]):
        super().__init__(message)
        self.point = point
        self.modes = modes


def _probe_ratios(layout: Layout, schedule: Schedule, n: int, r_max: float) -> NDArray[np.float64]:
    edges = [*schedule.breakpoints(), r_max]
    for guard in layout.guards:
        for cell in guard.cells:
            edges += [e for e in (cell.r_lo, cell.r_hi) if math.isfinite(e)]
    edges_arr = np.asarray([e for e in edges if 0.0 <= e <= r_max])
    near = np.concatenate([edges_arr, np.nextafter(edges_arr, -np.inf),
                           np.nextafter(edges_arr, np.inf), edges_arr * (1 - 1e-9),
                           edges_arr * (1 + 1e-9) + 1e-12])
    grid = np.linspace(0.0, r_max, n)
    return np.unique(np.clip(np.concatenate([grid, near]), 0.0, None))


def _probe_angles(layout: Layout, vt: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Angles to test at each probe ratio: shape (n_ratios, n_angles)."""
    grid = np.broadcast_to(np.linspace(-math.pi, math.pi, n)[1:], (vt.size, n - 1))
    cols = [grid]
    for guard in layout.guards:
        for cell in guard.cells:
            for bound in (cell.lo, cell.hi):
                b = bound.value(vt)[:, None]
                cols += [b, np.nextafter(b, -np.inf), np.nextafter(b, np.inf),
                         b - 1e-9, b + 1e-9]
    return np.concatenate(cols, axis=1)


def check_partition(layout: Layout, schedule: Schedule, *, n_ratio: int = 401,
                    n_angle: int = 2001, r_max: float = 3.0) -> None:
    """Check that a layout's guards are mutually exclusive and cover the domain.

    The domain is r = s/s0 ∈ [0, ∞), v ∈ (-π, π].  Probes: an ``n_ratio`` × ``n_angle``
    grid over [0, r_max] × (-π, π] (r_max raised to 1.5 × the largest finite cell
    limit), the ratio r = ∞, and, at every probe ratio, every cell bound
    evaluated with that ratio's threshold and its floating-point neighbours, and
    ratios at and beside every schedule breakpoint and cell r-limit.  Points outside
    (-π, π] are dropped.

    Raises
    ------
    PartitionError
        With the first offending point (r, v) and the modes holding it (none for a gap).
    """
    limits = [c.r_hi for g in layout.guards for c in g.cells if math.isfinite(c.r_hi)]
    r_max = max([r_max, *(1.5 * x for x in limits)])
    ratios = np.append(_probe_ratios(layout, schedule, n_ratio, r_max), np.inf)
    vt = np.asarray(schedule(ratios), dtype=float)
    angles = _probe_angles(layout, vt, n_angle)
    r = np.broadcast_to(ratios[:, None], angles.shape)
    t = np.broadcast_to(vt[:, None], angles.shape)
    keep = (angles > -math.pi) & (angles <= math.pi)
    r, t, v = r[keep], t[keep], angles[keep]
    member = layout.membership(r, v, t)
    count = member.sum(axis=0)
    bad = np.flatnonzero(count != 1)
    if bad.size:
        i = int(bad[0])
        modes = tuple(m for m, hit in zip(layout.mode_names, member[:, i], strict=True) if hit)
        kind = "overlap" if count[i] > 1 else "gap"
        point = (float(r[i]), float(v[i]))
        raise PartitionError(
            f"layout {layout.name!r} is not a partition: {kind} at s/s0={point[0]:.12g}, "
            f"v={point[1]:.12g} rad (v_t={float(t[i]):.6g}); guards holding it: "
            f"{list(modes) or 'none'}", point, modes)

"""A campaign of any size in bounded memory: runs simulated in chunks, summarised as they end.

:func:`hybrid.simulate.simulate` keeps every run's outcome (a few arrays of N); for
campaigns beyond :data:`hybrid.simulate.MAX_RUNS` that is gigabytes.  Here the
campaign is cut into chunks of ``chunk_runs`` runs, each simulated with
``Campaign.first_run`` set to its offset, so run i sees the same noise as in one
unchunked campaign (common random numbers); only sums are kept.  Memory depends on
the chunk, not on the number of runs.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybrid.checks import check_int, none_if_nan
from hybrid.controller import Controller
from hybrid.results import SimulationResult, wilson_interval
from hybrid.robot import Robot
from hybrid.simulate import Campaign, simulate

__all__ = ["DEFAULT_CHUNK_RUNS", "MAX_STREAMED_RUNS", "CampaignSummary", "simulate_streamed"]

log = logging.getLogger(__name__)

#: Runs per chunk: about 20 MB of per-run state and outcomes.
DEFAULT_CHUNK_RUNS = 1 << 17

#: The largest campaign accepted: 10¹⁰ runs of a few hundred samples is about a day of
#: this machine's two cores; a larger number is a typing mistake, not a study.
MAX_STREAMED_RUNS = 10**10


@dataclass(frozen=True)
class CampaignSummary:
    """What a streamed campaign reports: counts and sums over all its runs.

    Attributes
    ----------
    runs : int
        Number of runs N.
    reached : int
        Runs that reached the goal.
    time_sum : float
        Sum of the times to reach over the runs that reach, s.
    switch_sum : int
        Sum of the mode switches over the runs that reach.
    path_sum : float
        Sum of the path lengths over the runs that reach, R_min units.
    steps : int
        Time steps simulated (the longest chunk's).
    first : SimulationResult
        The first chunk's result (its config describes the campaign; its recorded
        trajectories, if any, are those of the campaign's first runs).
    """

    runs: int
    reached: int
    time_sum: float
    switch_sum: int
    path_sum: float
    steps: int
    first: SimulationResult

    @property
    def reach_rate(self) -> float:
        """Fraction of runs that reached the goal."""
        return self.reached / self.runs

    @property
    def reach_rate_ci(self) -> tuple[float, float]:
        """95 % Wilson interval of the reach rate."""
        return wilson_interval(self.reached, self.runs)

    @property
    def mean_time(self) -> float:
        """Mean time to reach over the runs that reach, s (NaN if none)."""
        return self.time_sum / self.reached if self.reached else math.nan

    @property
    def mean_switches(self) -> float:
        """Mean number of mode switches over the runs that reach (NaN if none)."""
        return self.switch_sum / self.reached if self.reached else math.nan

    @property
    def config(self) -> dict[str, Any]:
        """The campaign's configuration (that of its first chunk)."""
        return self.first.config

    def to_dict(self) -> dict[str, Any]:
        """The summary of :meth:`hybrid.results.SimulationResult.to_dict` (one chunk:
        exactly that)."""
        if self.runs == self.first.runs:
            return self.first.to_dict()
        mean_path = self.path_sum / self.reached if self.reached else math.nan
        return {**self.first.to_dict(), "runs": self.runs, "reach_rate": self.reach_rate,
                "reach_rate_ci": list(self.reach_rate_ci),
                "mean_time": none_if_nan(self.mean_time),
                "mean_switches": none_if_nan(self.mean_switches),
                "mean_path_length": none_if_nan(mean_path), "steps": self.steps}


def simulate_streamed(controller: Controller, robot: Robot | None, campaign: Campaign, *,
                      chunk_runs: int = DEFAULT_CHUNK_RUNS,
                      progress: Callable[[int, int], None] | None = None) -> CampaignSummary:
    """:func:`hybrid.simulate.simulate` of ``campaign`` in chunks; its summary.

    Parameters
    ----------
    controller, robot, campaign
        As for :func:`hybrid.simulate.simulate`; ``campaign.runs`` may be up to
        :data:`MAX_STREAMED_RUNS`, and its ``first_run`` is where the chunks start.
    chunk_runs : int, optional
        Runs per chunk (memory is proportional to it).
    progress : callable, optional
        Called as ``progress(runs_done, runs)`` after each chunk.

    Returns
    -------
    CampaignSummary
        Equal to the summary of the unchunked campaign: the same runs see the same
        noise, so the counts are identical and the means agree to rounding.
    """
    check_int("chunk_runs", chunk_runs, 1)
    if campaign.runs > MAX_STREAMED_RUNS:
        raise ValueError(f"runs must be at most {MAX_STREAMED_RUNS:.0e}, got {campaign.runs}")
    reached = switch_sum = done = steps = 0
    time_sum = path_sum = 0.0
    first: SimulationResult | None = None
    limit = campaign.limit(controller)  # of the whole campaign (the runs' starts may differ)
    while done < campaign.runs:
        size = min(chunk_runs, campaign.runs - done)
        chunk = dataclasses.replace(campaign.runs_from(done, size), time_limit=limit,
                                    record_runs=campaign.record_runs if first is None else 0)
        result = simulate(controller, robot, chunk)
        first = result if first is None else first
        reached += int(result.reached.sum())
        time_sum += float(np.sum(result.time_to_reach[result.reached]))
        switch_sum += int(result.switches[result.reached].sum())
        path_sum += float(np.sum(result.path_length[result.reached]))
        steps = max(steps, result.steps)
        done += size
        log.info("streamed %d of %d runs", done, campaign.runs)
        if progress is not None:
            progress(done, campaign.runs)
    assert first is not None
    return CampaignSummary(campaign.runs, reached, time_sum, switch_sum, path_sum, steps, first)

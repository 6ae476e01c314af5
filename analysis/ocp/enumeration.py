"""Word enumeration: every canonical word solved as a restricted problem.

:func:`canonical_words` lists the words that can be optimal (repeated letters
merged, straights separated by arcs); :func:`enumerate_words` solves each with
:func:`analysis.ocp.restricted.solve_word` and returns the cheapest.
"""

from __future__ import annotations

import math
from itertools import product

from analysis.ocp.nlp import NlpSolver, Transcription
from analysis.ocp.problem import OcpProblem, Solution, format_word
from analysis.ocp.restricted import solve_word
from analysis.ocp.shooting import SHOOTING

__all__ = ["canonical_words", "enumerate_words"]

#: Free heading: words of at most this many segments are solved again with IPOPT when
#: the fast SQP method finds no path (the short words are the candidates of the closed
#: forms; with a prescribed heading the known turn makes the SQP guesses good enough).
_RETRY_SEGMENTS = 3


def canonical_words(max_segments: int, *, min_segments: int = 1) -> list[tuple[str, ...]]:
    """All words that can be optimal, up to ``max_segments`` letters.

    Repeated letters merge and two straights in a row (S+S-, S-S+) are dominated
    by one straight, so straights are separated by R: the words alternate R with
    an optional straight of either sign at each end.

    Parameters
    ----------
    max_segments : int
        Longest word, ≥ 1.
    min_segments : int, optional
        Shortest word.
    """
    if max_segments < 1 or min_segments < 1:
        raise ValueError(f"segment counts must be >= 1, got {min_segments!r}, {max_segments!r}")
    words: list[tuple[str, ...]] = []
    for n in range(min_segments, max_segments + 1):
        for first_is_r in (True, False):
            pattern = ["R" if (k % 2 == 0) == first_is_r else "S" for k in range(n)]
            n_s = pattern.count("S")
            for signs in product(("S+", "S-"), repeat=n_s):
                it = iter(signs)
                words.append(tuple(next(it) if p == "S" else "R" for p in pattern))
    return words


def enumerate_words(
    problem: OcpProblem, *, max_segments: int = 4, starts: int = 4, seed: int = 0,
    transcription: Transcription = SHOOTING, solver: NlpSolver = "sqpmethod",
) -> tuple[Solution | None, dict[str, float]]:
    """Solve every canonical word up to ``max_segments`` as a restricted problem.

    Words with fewer segments than end constraints are skipped: they are the
    longer words with zero-length segments.  Each word is solved with ``solver``
    from ``starts`` guesses per winding (with a free heading, a word of up to
    :data:`_RETRY_SEGMENTS` segments that ``solver`` cannot solve is tried again with
    IPOPT); the cheapest
    word is then re-solved with IPOPT from its own solution (a polish; kept if it is
    not worse).

    Returns
    -------
    (Solution or None, dict)
        The cheapest solution, and the cost of every word (inf when no start
        reached the goal).
    """
    n_constraints = 2 if problem.free_heading else 3
    best: Solution | None = None
    costs: dict[str, float] = {}
    for k, word in enumerate(canonical_words(max_segments, min_segments=n_constraints)):
        sol = solve_word(problem, word, starts=starts, seed=seed + k, transcription=transcription,
                         solver=solver)
        if (sol is None and solver != "ipopt" and problem.free_heading
                and len(word) <= _RETRY_SEGMENTS):
            # The SQP method fails from every start on some short words that do reach the
            # goal (the time-optimal cusp words S-RS+ and S+RS-, free heading: 31 of 32
            # missed on random starts); IPOPT from the same guesses finds them.
            sol = solve_word(problem, word, starts=starts, seed=seed + k,
                             transcription=transcription, solver="ipopt")
        costs[format_word(word)] = math.inf if sol is None else sol.cost
        if sol is not None and (best is None or sol.cost < best.cost):
            best = sol
    if best is not None and solver != "ipopt":
        polished = solve_word(problem, best.word, starts=0, guesses=[best.durations],
                              transcription=transcription)
        if polished is not None and polished.cost <= best.cost + 1e-12 * max(1.0, best.cost):
            best = polished
    return best, costs

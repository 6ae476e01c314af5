"""Numerical optimal mode sequences for the three-mode robot (CasADi / IPOPT, cvxpy / HiGHS).

The problem description (:class:`OcpProblem`: start, goal pose or free heading,
objective, mode set) is kept apart from its transcription (:class:`Shooting`,
exact arcs between multiple-shooting nodes, or :class:`Collocation`, Radau direct
collocation); every transcription solves the same problems and must agree.

Everything is in the normalised planning frame: the start is ``(0, 0, α)``, the
goal ``(d, 0, β)``, R_min = 1, headings in radians (world convention: y up,
counter-clockwise positive, so the R mode turns with negative yaw rate).

**Cost time.**  Both objectives are written as a minimum-time problem.  Mode ``i``
has cost rate ``c_i`` — its path speed ``|u1_i|`` for ``"length"``, 1 for
``"time"`` — and is driven with the *scaled* velocities ``u_i / c_i``; the cost
of a path is then its total scaled duration ("cost time" τ), and a segment of cost
time τ is driven for ``τ / c_i`` real seconds.  The convex combinations of the
scaled velocities are the relaxed (convexified) velocity set *per unit cost*.

**Heading.**  Only R changes the heading, and only clockwise, so a path whose arcs
turn through Φ in total ends at heading ``α - Φ``; reaching β needs
``Φ = mod(α - β, 2π) + 2πk``.  Each integer ``k`` (the winding) is a separate
smooth problem; the solvers enumerate the windings that can be optimal (an arc
of 2π or more contains a removable full loop, so Φ < 2π · number of arcs).

Solvers:

* :func:`solve_word` — the *restricted* problem: a fixed word, segment durations
  optimised from several starting guesses (deterministic and seeded random).
* :func:`solve_relaxed` — step (1) of the switched-system decomposition: the
  convexified problem on a uniform grid with free final time (multi-start).
* :func:`combinatorial_integral_approximation` — step (2): a MILP (cvxpy, HiGHS)
  that rounds the relaxed weights to one mode per interval with a minimum dwell
  time and a maximum number of switches.
* :func:`solve_unrestricted` — step (3) (switching times re-solved for the
  rounded word) together with an exact enumeration of all canonical words up to
  a number of segments (:func:`canonical_words`), and the bounds.

What the numbers prove (see :class:`UnrestrictedResult`): every sequence returned
is a feasible path, checked by integrating it with :func:`hybrid.modes.propagate`,
so its cost is an *upper bound* on the optimum.  The relaxed value is *not* a
certified lower bound: piecewise-constant weights on a grid are a subset of all
relaxed controls, and IPOPT returns local optima, so the computed relaxed value
is at least the true relaxed optimum, which (relaxation theorem) equals the
infimum over mode sequences.  A relaxed value *below* the best sequence therefore
signals a sequence that the enumeration missed; one above it is discretisation
and local optimality.  The only certified lower bound computed here is the
elementary one of :func:`elementary_lower_bound`.

The submodules hold one piece each (problem, transcriptions, NLP builder, solvers, word
enumeration); this package re-exports their public names.
"""

from __future__ import annotations

from analysis.ocp.collocation import Collocation
from analysis.ocp.enumeration import canonical_words, enumerate_words
from analysis.ocp.nlp import Transcription
from analysis.ocp.problem import (
    Objective,
    OcpProblem,
    Solution,
    elementary_lower_bound,
    format_word,
    integrate_word,
)
from analysis.ocp.relaxed import (
    RelaxedSolution,
    combinatorial_integral_approximation,
    solve_relaxed,
)
from analysis.ocp.restricted import solve_word
from analysis.ocp.shooting import Shooting
from analysis.ocp.unrestricted import UnrestrictedResult, solve_unrestricted

__all__ = [
    "Collocation",
    "Objective",
    "OcpProblem",
    "RelaxedSolution",
    "Shooting",
    "Solution",
    "Transcription",
    "UnrestrictedResult",
    "canonical_words",
    "combinatorial_integral_approximation",
    "elementary_lower_bound",
    "enumerate_words",
    "format_word",
    "integrate_word",
    "solve_relaxed",
    "solve_unrestricted",
    "solve_word",
]

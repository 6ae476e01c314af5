"""Tuning of the schedule and layout: objective, common random numbers, export."""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from analysis.comparison import compare
from analysis.evidence import export_controller, tuned_controller
from analysis.parallel import mapper
from analysis.robustness import RobustnessCase
from analysis.stability import PAPER_SCENARIO, NoiseCondition, Scenario
from analysis.tuning import runs_per_start, tune
from analysis.tuning_space import (
    QUADRANT_SCENARIOS,
    TRAINING_SCENARIOS,
    Candidate,
    EvaluationSpec,
    SearchSpace,
    SynthesisSpace,
    evaluate_controller,
    objective_value,
)
from hybrid.cli import main
from hybrid.controller import paper_controller
from hybrid.controller_file import load_controller
from hybrid.schedules import PAPER_SCHEDULE
from hybrid.synthesis import SynthesisLayout

#: A cheap objective: the ends of the paper's noise range.
CONDITIONS = (NoiseCondition("gauss", 0.01), NoiseCondition("gauss", 0.05),
              NoiseCondition("uniform", 0.01))


def _spec(seed: int, runs: int = 16) -> EvaluationSpec:
    return EvaluationSpec.make(seed, runs=runs, conditions=CONDITIONS)


@pytest.fixture(scope="module")
def small_tuning():
    return tune(budget=10, population=5, runs=24, seed=4, conditions=CONDITIONS)


@pytest.fixture(scope="module")
def small_comparison(small_tuning):
    tuned = small_tuning.best.controller
    cases = (RobustnessCase("latency 2", "latency", 2),
             RobustnessCase("speed x0.8", "speed", 0.8))
    return compare([("paper", paper_controller()), ("tuned", tuned)], runs=150,
                   robustness_runs=40, seed=11, cases=cases, conditions=CONDITIONS)


#: The paper's controller.
PAPER = paper_controller()
#: The paper's schedule under the reversing layout of the RS- word.
PAPER_RSMINUS = paper_controller(layout="rsminus")


def _goal_on_left(scenario: Scenario) -> bool:
    """Whether the goal starts to the robot's left (bearing minus heading in (0, pi))."""
    x, y, theta = scenario.start
    gx, gy = scenario.goal
    rel = (math.atan2(gy - y, gx - x) - theta) % (2 * math.pi)
    return 0.0 < rel < math.pi


def test_training_starts_cover_the_goal_on_both_sides():
    assert TRAINING_SCENARIOS[0] == PAPER_SCENARIO
    sides = [_goal_on_left(s) for s in TRAINING_SCENARIOS]
    assert sum(sides) >= 2 and sides.count(False) >= 2
    # one start per quadrant of heading relative to the goal bearing
    quadrants = set()
    for s in QUADRANT_SCENARIOS:
        rel = (s.start[2] - math.atan2(s.goal[1] - s.start[1], s.goal[0] - s.start[0]))
        quadrants.add(int((rel % (2 * math.pi)) // (math.pi / 2)))
    assert quadrants == {0, 1, 2, 3}


def test_paper_layout_cannot_reach_left_goals_and_scores_worse():
    # noise-free: the literal paper law chatters S+/S- from every left-goal start
    quiet = EvaluationSpec.make(0, runs=1, conditions=(NoiseCondition("none", 0.0),))
    paper = evaluate_controller(PAPER, quiet)
    rsminus = evaluate_controller(PAPER_RSMINUS, quiet)
    for scen, p_row, r_row in zip(quiet.scenarios, paper.rows, rsminus.rows, strict=True):
        assert r_row.reached == 1
        if _goal_on_left(scen):
            assert p_row.reached == 0
    # with the training noise the paper layout loses on the reach rate itself
    spec = _spec(5, runs=8)
    assert evaluate_controller(PAPER, spec).reach_rate < \
        evaluate_controller(PAPER_RSMINUS, spec).reach_rate


def test_small_tuning_never_returns_the_paper_layout(small_tuning):
    assert small_tuning.best.candidate.layout != "paper"
    assert small_tuning.best.reach_rate > small_tuning.paper.reach_rate
    other = tune(budget=10, population=5, runs=10, seed=9, conditions=CONDITIONS[:1],
                 space=SearchSpace(layouts=("paper", "rsminus")))
    assert other.best.candidate.layout != "paper"


def test_runs_are_split_across_starts():
    assert runs_per_start(128, 5) == 26 and runs_per_start(4, 5) == 1
    assert runs_per_start(10, 5) == 2
    with pytest.raises(ValueError):
        runs_per_start(0, 5)


def test_spec_campaign_seeds_and_scenario_checks():
    one = EvaluationSpec.make(3, runs=4, scenarios=PAPER_SCENARIO, conditions=CONDITIONS)
    all_ = EvaluationSpec.make(3, runs=4, conditions=CONDITIONS)
    assert all_.campaigns == len(TRAINING_SCENARIOS) * len(CONDITIONS)
    assert len(set(all_.seeds)) == all_.campaigns
    assert all_.seeds[:len(CONDITIONS)] == one.seeds  # the paper start keeps its seeds
    with pytest.raises(ValueError):
        EvaluationSpec.make(0, runs=4, scenarios=(PAPER_SCENARIO, Scenario(goal=(6.0, 0.0))))


def test_the_paper_point_decodes_to_the_paper_controller():
    space = SearchSpace()
    ctrl = space.decode(space.encode(PAPER), name="paper")
    assert ctrl.schedule == PAPER_SCHEDULE
    assert ctrl.layout == PAPER.layout and ctrl.hysteresis == PAPER.hysteresis
    assert ctrl.content() == PAPER.content()
    cand = Candidate.of(PAPER)
    assert cand == Candidate("paper", PAPER_SCHEDULE, 0.0)


@given(st.floats(0.02, 0.8), st.floats(0.02, 0.8), st.floats(0.05, 0.95), st.floats(0.0, 3.0),
       st.floats(0.0, 0.3), st.integers(0, 2))
@settings(max_examples=60, deadline=None)
def test_encode_decode_round_trip(far, near, knee, exponent, hyst, layout):
    space = SearchSpace()
    ctrl = space.decode([far, near, knee, exponent, hyst, layout])
    assert ctrl.layout.name == space.layouts[layout]
    assert space.encode(ctrl) == pytest.approx([far, near, knee, exponent, hyst, layout])
    assert Candidate.of(ctrl).to_dict() == pytest.approx(
        {"layout": space.layouts[layout], "far": far, "near": near, "knee": knee,
         "exponent": exponent, "hysteresis": hyst})


outcome = st.tuples(st.lists(st.integers(0, 50), min_size=3, max_size=3),
                    st.lists(st.floats(1.0, 176.0), min_size=3, max_size=3),
                    st.lists(st.floats(0.0, 500.0), min_size=3, max_size=3))


@given(outcome, outcome)
# equal switch counts whose means differ only by the rounding of the sum (a CI case)
@example(([0, 0, 0], [1.0, 1.0, 1.0], [0.0, 1.9864017835423056, 256.73991983809066]),
         ([0, 0, 0], [1.0, 1.0, 1.0], [0.0, 2.739919838090657, 255.98640178354233]))
@settings(max_examples=200, deadline=None)
def test_objective_is_lexicographic(a, b):
    limit = PAPER_SCENARIO.limit
    ja = objective_value(a[0], 50, a[1], a[2], limit)
    jb = objective_value(b[0], 50, b[1], b[2], limit)
    ka, kb = sum(a[0]), sum(b[0])
    if ka != kb:  # more reaching runs always wins
        assert (ja < jb) == (ka > kb)
    else:
        ta, tb = sum(a[1]) / (3 * limit), sum(b[1]) / (3 * limit)
        if ta + 1e-3 <= tb:  # then the faster one wins, whatever the switches
            assert ja < jb
        if ta == tb:
            sa, sb = sum(a[2]) / 3, sum(b[2]) / 3
            if not math.isclose(sa, sb, rel_tol=1e-9):
                assert (ja < jb) == (sa < sb)


def test_objective_treats_unreached_condition_as_time_limit():
    limit = PAPER_SCENARIO.limit
    j_nan = objective_value([0, 10], 10, [math.nan, 20.0], [math.nan, 3.0], limit)
    j_lim = objective_value([0, 10], 10, [limit, 20.0], [3.0, 3.0], limit)
    assert j_nan == pytest.approx(j_lim)
    with pytest.raises(ValueError):
        objective_value([11], 10, [1.0], [1.0], limit)


def test_identical_candidates_score_identically_and_seeds_matter():
    x = [0.15, 0.3, 0.6, 1.0, 0.05, 1]
    cand, twin = SearchSpace().decode(x), SearchSpace().decode(x)
    a = evaluate_controller(cand, _spec(1))
    b = evaluate_controller(twin, _spec(1))
    c = evaluate_controller(cand, _spec(2))
    assert a.objective == b.objective and a.rows == b.rows
    assert c.objective != a.objective


def test_evaluation_is_pure_across_processes():
    # the controllers themselves travel to the workers (they pickle)
    ctrls = [PAPER, SearchSpace().decode([0.3, 0.25, 0.5, 0.7, 0.1, 2])]
    spec = _spec(3)
    local = [evaluate_controller(c, spec).objective for c in ctrls]
    with mapper(2) as pmap:
        remote = pmap(_objective, [(c, spec) for c in ctrls])
    assert remote == local


def _objective(job):
    ctrl, spec = job
    return evaluate_controller(ctrl, spec).objective


def test_small_budget_tuning_never_loses_to_the_paper_on_training_seeds(small_tuning):
    res = small_tuning
    assert res.evaluations == 10
    assert len(res.history) == 1
    assert res.best.objective <= res.paper.objective
    # the paper's score is exactly its own evaluation on the training seeds (CRN)
    assert res.paper.objective == evaluate_controller(PAPER, res.spec).objective
    assert res.best.objective == evaluate_controller(res.best.controller, res.spec).objective
    assert res.best.controller.name == "tuned"
    assert res.history[-1].best == res.best.candidate


def test_tuned_not_worse_than_paper_on_held_out_seeds(small_tuning, small_comparison):
    cmp = small_comparison
    paper_j, tuned_j = cmp.objectives
    assert tuned_j <= paper_j
    # held-out seeds differ from the training seeds
    assert {r.seed for r in cmp.stability[1].rows}.isdisjoint(small_tuning.spec.seeds)
    table = cmp.table()
    assert [r["case"] for r in table][:5] == ["gauss 0.01", "gauss 0.05", "uniform 0.01",
                                              "latency 2", "speed x0.8"]
    quadrant = [r for r in table if r["group"] == "quadrant"]
    assert len(quadrant) == 4 and "225" in quadrant[2]["case"]
    # the literal paper layout is the one that fails from the left-goal starts
    worst_paper, worst_tuned = cmp.worst_quadrant(0), cmp.worst_quadrant(1)
    assert worst_paper is not None and worst_tuned is not None
    assert worst_paper.reach_rate < worst_tuned.reach_rate


def test_exported_file_loads_unchanged_and_drives_simulate(tmp_path, small_tuning,
                                                           small_comparison):
    ctrl = tuned_controller(small_tuning, small_comparison, source="test")
    best = small_tuning.best.controller
    assert ctrl.name == "tuned" and ctrl.schedule == best.schedule
    assert (ctrl.layout, ctrl.hysteresis, ctrl.modes) == (best.layout, best.hysteresis, best.modes)
    path, digest = export_controller(ctrl, tmp_path / "tuned.toml")
    loaded = load_controller(path)
    assert loaded.to_dict() == ctrl.to_dict()
    assert loaded.content_hash == digest
    metrics = [e["metric"] for e in loaded.evidence]
    assert metrics.count("reach_rate") == 5 + 4
    assert "tuning_objective_train" in metrics and "tuning_objective_held_out" in metrics
    assert metrics[-1].startswith("verification")
    train = loaded.evidence[0]["conditions"]
    assert train["numpy"] and train["scipy"]
    starts = [[float(v) for v in s.split(",")] for s in train["train_starts"].split(";")]
    assert len(starts) == len(TRAINING_SCENARIOS)
    assert [round(s[2]) for s in starts] == [30, 45, 135, 225, 315]
    roles = [e["conditions"].get("role") for e in loaded.evidence if e["metric"] == "reach_rate"]
    assert roles.count("quadrant") == 4
    out = io.StringIO()
    with redirect_stdout(out):
        code = main(["simulate", "--start", "0,0,0.5236", "--goal", "10,0", "--controller",
                     str(path), "--runs", "20", "--json"])
    assert code == 0
    data = json.loads(out.getvalue())
    assert data["runs"] == 20 and data["layout"] == ctrl.layout.name


def test_tampered_export_is_rejected(tmp_path, small_tuning):
    ctrl = tuned_controller(small_tuning)
    path, _ = export_controller(ctrl, tmp_path / "t.toml")
    text = path.read_text()
    assert "goal_radius = 0.25" in text
    text = text.replace("goal_radius = 0.25", "goal_radius = 0.5")
    path.write_text(text)
    with pytest.raises(ValueError):
        load_controller(path)


def test_bad_tuning_arguments():
    with pytest.raises(ValueError):
        tune(budget=3, population=5)
    with pytest.raises(ValueError):
        tune(budget=10, population=4)
    with pytest.raises(ValueError):
        Candidate("sideways", PAPER_SCHEDULE)
    with pytest.raises(ValueError):
        SearchSpace(layouts=("rsminus",)).encode(PAPER)
    with pytest.raises(ValueError):
        SearchSpace().decode([0.1, 0.2, math.nan, 0.3, 0.0, 0])


@pytest.mark.slow
def test_tune_command_end_to_end(tmp_path):
    out = io.StringIO()
    target = tmp_path / "tuned.toml"
    with redirect_stdout(out):
        code = main(["tune", "--budget", "10", "--population", "5", "--runs", "16",
                     "--held-out-runs", "100", "--robustness-runs", "30", "--workers", "2",
                     "--out", str(target), "--report", str(tmp_path / "rep"), "--json",
                     "--quiet"])
    assert code == 0
    data = json.loads(out.getvalue())
    assert load_controller(target).content_hash == data["content_hash"]
    assert {"paper", "tuned"} <= set(data["table"][0])
    assert (tmp_path / "rep" / "before_after.md").exists()


def test_synthesis_tuning_stays_in_its_space_and_beats_the_untuned_law():
    # The population starts with the untuned synthesis, so the winner scores no worse
    # on the same training seeds; its parameters lie in the bounds.
    space = SynthesisSpace(dwell=(0, 3))
    result = tune(budget=10, population=5, runs=10, seed=2, conditions=CONDITIONS, space=space)
    layout = result.best.controller.layout
    assert isinstance(layout, SynthesisLayout)
    assert space.spread[0] <= layout.spread <= space.spread[1]
    assert space.hysteresis[0] <= layout.hysteresis <= space.hysteresis[1]
    assert layout.dwell in range(0, 4)
    untuned = evaluate_controller(space.decode([0.0, 0.0, 0.0]), result.spec)
    assert result.best.objective <= untuned.objective
    assert result.best.candidate.to_dict()["layout"] == "synthesis"
    comparison = compare([("tuned", result.best.controller)], runs=4, robustness_runs=1,
                         seed=3, cases=(), conditions=CONDITIONS)
    assert "heading spread" in tuned_controller(result, comparison).description

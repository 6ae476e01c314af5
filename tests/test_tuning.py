"""Tuning of the schedule and layout: objective, common random numbers, export."""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.parallel import mapper
from analysis.robustness import RobustnessCase
from analysis.stability import PAPER_SCENARIO, NoiseCondition
from analysis.tuning import (
    PAPER_CANDIDATE,
    Candidate,
    EvaluationSpec,
    SearchSpace,
    compare,
    evaluate_candidate,
    export_controller,
    objective_value,
    tune,
    tuned_controller,
)
from hybrid.cli import main
from hybrid.controller import load_controller, paper_controller
from hybrid.guards import PAPER_SCHEDULE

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
    tuned = small_tuning.best.candidate.controller(name="tuned")
    cases = (RobustnessCase("latency 2", "latency", 2),
             RobustnessCase("speed x0.8", "speed", 0.8))
    return compare([("paper", paper_controller()), ("tuned", tuned)], runs=150,
                   robustness_runs=40, seed=11, cases=cases, conditions=CONDITIONS)


def test_paper_candidate_is_the_paper_controller():
    ctrl = PAPER_CANDIDATE.controller()
    paper = paper_controller()
    assert ctrl.schedule == PAPER_SCHEDULE
    assert ctrl.layout == paper.layout and ctrl.hysteresis == paper.hysteresis
    assert ctrl.content() == paper.content()


@given(st.floats(0.02, 0.8), st.floats(0.02, 0.8), st.floats(0.05, 0.95), st.floats(0.0, 3.0),
       st.floats(0.0, 0.3), st.integers(0, 2))
@settings(max_examples=60, deadline=None)
def test_encode_decode_round_trip(far, near, knee, exponent, hyst, layout):
    space = SearchSpace()
    cand = space.decode([far, near, knee, exponent, hyst, layout])
    assert cand.layout == space.layouts[layout]
    assert space.encode(cand) == pytest.approx([far, near, knee, exponent, hyst, layout])


outcome = st.tuples(st.lists(st.integers(0, 50), min_size=3, max_size=3),
                    st.lists(st.floats(1.0, 176.0), min_size=3, max_size=3),
                    st.lists(st.floats(0.0, 500.0), min_size=3, max_size=3))


@given(outcome, outcome)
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
            if sa != sb:
                assert (ja < jb) == (sa < sb)


def test_objective_treats_unreached_condition_as_time_limit():
    limit = PAPER_SCENARIO.limit
    j_nan = objective_value([0, 10], 10, [math.nan, 20.0], [math.nan, 3.0], limit)
    j_lim = objective_value([0, 10], 10, [limit, 20.0], [3.0, 3.0], limit)
    assert j_nan == pytest.approx(j_lim)
    with pytest.raises(ValueError):
        objective_value([11], 10, [1.0], [1.0], limit)


def test_identical_candidates_score_identically_and_seeds_matter():
    cand = Candidate("rsminus", 0.15, 0.3, 0.6, 1.0, 0.05)
    twin = Candidate("rsminus", 0.15, 0.3, 0.6, 1.0, 0.05)
    a = evaluate_candidate(cand, _spec(1))
    b = evaluate_candidate(twin, _spec(1))
    c = evaluate_candidate(cand, _spec(2))
    assert a.objective == b.objective and a.rows == b.rows
    assert c.objective != a.objective


def test_evaluation_is_pure_across_processes():
    cands = [PAPER_CANDIDATE, Candidate("forward", 0.3, 0.25, 0.5, 0.7, 0.1)]
    spec = _spec(3)
    local = [evaluate_candidate(c, spec).objective for c in cands]
    with mapper(2) as pmap:
        remote = pmap(_objective, [(c, spec) for c in cands])
    assert remote == local


def _objective(job):
    cand, spec = job
    return evaluate_candidate(cand, spec).objective


def test_small_budget_tuning_never_loses_to_the_paper_on_training_seeds(small_tuning):
    res = small_tuning
    assert res.evaluations == 10
    assert len(res.history) == 1
    assert res.best.objective <= res.paper.objective
    # the paper's score is exactly its own evaluation on the training seeds (CRN)
    assert res.paper.objective == evaluate_candidate(PAPER_CANDIDATE, res.spec).objective
    assert res.best.objective == evaluate_candidate(res.best.candidate, res.spec).objective


def test_tuned_not_worse_than_paper_on_held_out_seeds(small_tuning, small_comparison):
    cmp = small_comparison
    paper_j, tuned_j = cmp.objectives
    assert tuned_j <= paper_j
    # held-out seeds differ from the training seeds
    assert {r.seed for r in cmp.stability[1].rows}.isdisjoint(small_tuning.spec.seeds)
    table = cmp.table()
    assert [r["case"] for r in table] == ["gauss 0.01", "gauss 0.05", "uniform 0.01",
                                          "latency 2", "speed x0.8"]


def test_exported_file_loads_unchanged_and_drives_simulate(tmp_path, small_tuning,
                                                           small_comparison):
    ctrl = tuned_controller(small_tuning, small_comparison, source="test")
    path, digest = export_controller(ctrl, tmp_path / "tuned.toml")
    loaded = load_controller(path)
    assert loaded.to_dict() == ctrl.to_dict()
    assert loaded.content_hash == digest
    metrics = [e["metric"] for e in loaded.evidence]
    assert metrics.count("reach_rate") == 5
    assert "tuning_objective_train" in metrics and "tuning_objective_held_out" in metrics
    assert metrics[-1].startswith("verification")
    train = loaded.evidence[0]["conditions"]
    assert train["numpy"] and train["scipy"]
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
        Candidate("sideways", 0.1, 0.2, 0.9, 0.3)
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

"""The worst-case certificate: its enclosures hold every sampled successor, its certified
starts reach under every disturbance tried, and its layouts round-trip.

Every random draw has a fixed seed: the same cases on every run.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from cli_checks import assert_one_line_error, run_cli

from analysis.certify import STATUSES, CertifyGrid, certified_layout, certify, synthesize
from analysis.certify_check import DISTURBANCES, certified_starts, run_relative
from analysis.certify_enclosure import enclose
from analysis.certify_modes import mode_pieces
from analysis.certify_plane import enclose_plane, intersect, plane_of_polar, polar_of_plane
from hybrid.controller import paper_controller
from hybrid.controller_file import load_controller, save_controller
from hybrid.plant import step_poses

TAU = 2.0 * math.pi
#: A coarse grid (2,610 cells) for the end-to-end checks.
COARSE = CertifyGrid(start_radius=6.0, dr=0.2, n_v=90)
#: Coarser still, for the synthesis (which certifies several laws per round).
SMALL = CertifyGrid(start_radius=3.0, dr=0.25, n_v=48)
MODES = ((0.37, 0.0), (-0.41, 0.0), (0.37, -0.37))
DT = 1.0 / 15.0


def _in_arc(v, lo, hi):
    return (hi - lo >= TAU) | (np.mod(v - lo, TAU) <= hi - lo + 1e-12)


def _successors(r, v, u1, u2, bound, integrator, rng):
    """The exact sample from (r, v) under noise at the corners and inside the bound box:
    the successor's (r, v) and its goal-frame point P (x ahead, y to the right)."""
    n = r.size
    pose = step_poses(np.stack([np.zeros(n), np.zeros(n), v], axis=1), np.full(n, u1),
                      np.full(n, u2), DT, integrator)
    corners = rng.choice([-1.0, 1.0], size=(n, 3))
    pose += bound * np.where(rng.uniform(size=(n, 1)) < 0.5, corners,
                             rng.uniform(-1.0, 1.0, size=(n, 3)))
    qx, qy = r - pose[:, 0], -pose[:, 1]
    v_next = pose[:, 2] - np.arctan2(qy, qx)
    return np.hypot(qx, qy), v_next


@pytest.mark.parametrize("integrator", ["euler", "exact"])
@pytest.mark.parametrize("bound", [0.0, 0.01])
def test_polar_enclosure_holds_every_sampled_successor(integrator, bound):
    rng = np.random.default_rng(7)
    n = 20_000
    r_lo = rng.uniform(0.05, 8.0, n)
    r_hi = r_lo + rng.uniform(0.0, 0.5, n)
    v_lo = rng.uniform(-math.pi, math.pi, n)
    v_hi = v_lo + rng.uniform(0.0, 0.6, n)
    for u1, u2 in MODES:
        box = enclose(r_lo, r_hi, v_lo, v_hi, u1, u2, DT, bound, integrator=integrator)
        for _ in range(4):
            r, v = rng.uniform(r_lo, r_hi), rng.uniform(v_lo, v_hi)
            r_next, v_next = _successors(r, v, u1, u2, bound, integrator, rng)
            assert np.all((box.r_lo <= r_next) & (r_next <= box.r_hi))
            assert np.all(_in_arc(v_next, box.v_lo, box.v_hi))


@pytest.mark.parametrize("integrator", ["euler", "exact"])
def test_plane_enclosure_holds_every_sampled_successor(integrator):
    rng = np.random.default_rng(8)
    n, bound = 20_000, 0.02
    x_lo, y_lo = rng.uniform(-4.0, 4.0, n), rng.uniform(-4.0, 4.0, n)
    box = np.stack([x_lo, x_lo + rng.uniform(0, 1, n), y_lo, y_lo + rng.uniform(0, 1, n)], 1)
    for u1, u2 in MODES:
        out = enclose_plane(box, u1, u2, DT, bound, integrator=integrator)
        x, y = rng.uniform(box[:, 0], box[:, 1]), rng.uniform(box[:, 2], box[:, 3])
        r, v = np.hypot(x, y), np.arctan2(y, x)
        r_next, v_next = _successors(r, v, u1, u2, bound, integrator, rng)
        px, py = r_next * np.cos(v_next), r_next * np.sin(v_next)
        assert np.all((out[:, 0] <= px) & (px <= out[:, 1]) & (out[:, 2] <= py)
                      & (py <= out[:, 3]))


def test_polar_and_plane_boxes_hold_each_other_and_their_intersection():
    rng = np.random.default_rng(9)
    n = 50_000
    r_lo = rng.uniform(0.0, 5.0, n)
    v_lo = rng.uniform(-8.0, 8.0, n)
    polar = np.stack([r_lo, r_lo + rng.uniform(0, 3, n), v_lo, v_lo + rng.uniform(0, 7, n)], 1)
    x_lo, y_lo = rng.uniform(-5.0, 5.0, n), rng.uniform(-5.0, 5.0, n)
    plane = np.stack([x_lo, x_lo + rng.uniform(0, 3, n), y_lo, y_lo + rng.uniform(0, 3, n)], 1)

    r = rng.uniform(polar[:, 0], polar[:, 1])
    v = rng.uniform(polar[:, 2], np.minimum(polar[:, 3], polar[:, 2] + TAU))
    outer = plane_of_polar(polar)
    x, y = r * np.cos(v), r * np.sin(v)
    assert np.all((outer[:, 0] <= x) & (x <= outer[:, 1]) & (outer[:, 2] <= y)
                  & (y <= outer[:, 3]))

    x, y = rng.uniform(plane[:, 0], plane[:, 1]), rng.uniform(plane[:, 2], plane[:, 3])
    back = polar_of_plane(plane)
    r, v = np.hypot(x, y), np.arctan2(y, x)
    assert np.all((back[:, 0] <= r) & (r <= back[:, 1]) & _in_arc(v, back[:, 2], back[:, 3]))

    both_polar, both_plane = intersect(polar, plane)
    x = rng.uniform(plane[:, 0], plane[:, 1], size=(20, n))
    y = rng.uniform(plane[:, 2], plane[:, 3], size=(20, n))
    r, v = np.hypot(x, y), np.arctan2(y, x)
    in_both = (polar[:, 0] <= r) & (r <= polar[:, 1]) & _in_arc(v, polar[:, 2], polar[:, 3])
    kept = ((both_polar[:, 0] <= r) & (r <= both_polar[:, 1])
            & _in_arc(v, both_polar[:, 2], both_polar[:, 3])
            & (both_plane[:, 0] <= x) & (x <= both_plane[:, 1])
            & (both_plane[:, 2] <= y) & (y <= both_plane[:, 3]))
    assert in_both.sum() > 100_000
    assert np.all(kept | ~in_both)
    # and the intersection is tighter than either form alone somewhere
    assert np.mean(both_polar[:, 1] - both_polar[:, 0] < polar[:, 1] - polar[:, 0] - 1e-6) > 0.1


@pytest.mark.parametrize("layout", ["paper", "rsminus", "forward"])
def test_mode_pieces_hold_the_mode_the_law_takes(layout):
    ctrl = paper_controller(layout=layout)
    rng = np.random.default_rng(10)
    n, s0 = 5_000, 10.0
    r0 = rng.uniform(0.25, 12.0, n)
    r1 = r0 + rng.uniform(0.0, 1.0, n)
    v0 = rng.uniform(-math.pi, math.pi, n)
    v1 = v0 + rng.uniform(0.0, 0.5, n)
    possible, piece = mode_pieces(ctrl.layout, ctrl.schedule, 0.0, s0, r0, r1, v0, v1)
    for _ in range(5):
        r, v = rng.uniform(r0, r1), rng.uniform(v0, v1)
        g = ctrl.layout.classify(r / s0, np.mod(v + math.pi, TAU) - math.pi,
                                 ctrl.schedule(r / s0))
        rows = np.arange(n)
        p = piece[rows, g]
        assert np.all(possible[rows, g])
        assert np.all((p[:, 0] <= r) & (r <= p[:, 1]) & _in_arc(v, p[:, 2], p[:, 3]))


@pytest.fixture(scope="module")
def rsminus_noisy():
    """rsminus on the coarse grid at a bound where a region is certified."""
    return certify(paper_controller(layout="rsminus"), 0.0005, grid=COARSE)


@pytest.mark.parametrize("disturbance", DISTURBANCES[1:])
def test_no_certified_start_fails_under_any_disturbance(rsminus_noisy, disturbance):
    cert = rsminus_noisy
    assert cert.counts()["certified"] > 100
    r, v = certified_starts(cert, 10_000, seed=3)
    reached, samples = run_relative(cert.controller, r, v, cert.s0, cert.horizon,
                                    bound=cert.bound, disturbance=disturbance, seed=4)
    assert reached.all(), (r[~reached][:5], v[~reached][:5])
    rows = np.searchsorted(cert.r_edges, r, side="right") - 1
    cols = np.searchsorted(cert.v_edges, v, side="left") - 1
    assert np.all(samples <= cert.steps[rows, cols])   # within the cell's certified bound


def test_noise_free_reaching_starts_are_certified_at_bound_zero():
    """rsminus at bound 0, default grid: the certified region holds the noise-free
    reaching starts up to the abstraction's resolution (measured: 0.966 of them; 83 % of
    the rest have |v| > 170°, the goal straight behind, where backing up drifts off the
    line and the law turns: the abstraction cannot yet prove those)."""
    cert = certify(paper_controller(layout="rsminus"), 0.0)
    rng = np.random.default_rng(11)
    n = 20_000
    r = np.sqrt(rng.uniform(cert.controller.goal_radius**2 + 1e-9, 12.0**2, n))
    v = rng.uniform(-math.pi, math.pi, n)
    reached, _ = run_relative(cert.controller, r, v, cert.s0, cert.horizon)
    rows = np.searchsorted(cert.r_edges, r, side="right") - 1
    cols = np.searchsorted(cert.v_edges, v, side="left") - 1
    certified = cert.status[rows, cols] == 0
    assert not np.any(certified & ~reached)
    assert certified[reached].mean() >= 0.96
    assert np.all(cert.status[rows[~reached], cols[~reached]] != 0)


def test_paper_law_goal_left_deadlock_is_excluded():
    cert = certify(paper_controller(layout="paper"), 0.0, grid=COARSE)
    rng = np.random.default_rng(12)
    n = 5_000
    r = np.sqrt(rng.uniform(0.3**2, 6.0**2, n))
    v = rng.uniform(-math.pi, math.pi, n)
    reached, _ = run_relative(cert.controller, r, v, cert.s0, cert.horizon)
    rows = np.searchsorted(cert.r_edges, r, side="right") - 1
    cols = np.searchsorted(cert.v_edges, v, side="left") - 1
    goal_left = v < -0.5
    assert (~reached & goal_left).sum() > 0.8 * goal_left.sum()   # the deadlock
    assert np.all(cert.status[rows[~reached], cols[~reached]] != 0)
    assert np.mean(cert.status[rows[~reached], cols[~reached]] == STATUSES.index("failing")) > 0.9


@pytest.fixture(scope="module")
def synthesized():
    return {bound: synthesize(paper_controller(layout="rsminus"), bound, grid=SMALL, rounds=3)
            for bound in (0.0, 0.001)}


@pytest.mark.parametrize("bound", [0.0, 0.001])
def test_synthesis_certifies_at_least_every_layout(synthesized, bound):
    ctrl, cert = synthesized[bound]
    assert ctrl.layout.name in ("certified", "paper", "rsminus", "forward")
    for name in ("paper", "rsminus", "forward"):
        other = certify(paper_controller(layout=name), bound, grid=SMALL)
        assert cert.certified_share >= other.certified_share, name
    again = certify(ctrl, bound, grid=SMALL)
    assert again.region_hash == cert.region_hash
    r, v = certified_starts(cert, 5_000, seed=5)
    for disturbance in ("random", "drift"):
        reached, _ = run_relative(ctrl, r, v, cert.s0, cert.horizon, bound=bound,
                                  disturbance=disturbance, seed=6)
        assert reached.all(), disturbance


def test_certified_layout_round_trips_and_partitions_the_plane(tmp_path):
    rng = np.random.default_rng(13)
    names = ("S+", "S-", "R")
    mode_of = rng.integers(0, 3, size=(SMALL.r_edges(0.25).size - 1, SMALL.n_v))
    law = certified_layout(SMALL, 0.25, mode_of, names)
    ctrl = paper_controller(layout="rsminus").replace(layout=law)
    loaded = load_controller(save_controller(ctrl, tmp_path / "certified.json"))
    assert loaded.layout.distance and loaded.layout.to_dict() == law.to_dict()
    assert loaded.content_hash == ctrl.content_hash
    s = rng.uniform(0.0, 20.0, 50_000)
    v = rng.uniform(-math.pi, math.pi, 50_000)
    member = loaded.layout.membership(s, v, np.zeros_like(s))
    assert np.all(member.sum(axis=0) == 1)     # exactly one guard everywhere
    # and the guard holding each cell's centre is the mode given for that cell
    r_edges, v_edges = SMALL.r_edges(0.25), math.pi * SMALL.v_fractions()
    i, j = rng.integers(1, r_edges.size - 1, 2_000), rng.integers(0, SMALL.n_v, 2_000)
    at = loaded.layout.classify(0.5 * (r_edges[i] + r_edges[i + 1]),
                                0.5 * (v_edges[j] + v_edges[j + 1]), np.zeros(2_000))
    assert [loaded.layout.guards[g].mode for g in at] == [names[m] for m in mode_of[i, j]]


def test_certify_cli_json_and_files(tmp_path, capsys):
    out = tmp_path / "cert"
    code, text, _ = run_cli(["certify", "--layout", "rsminus", "--bound", "0", "--start-radius",
                             "4", "--dr", "0.25", "--n-v", "60", "--check", "200",
                             "--export", str(tmp_path / "c.json"), "--out", str(out),
                             "--json"], capsys)
    assert code == 0
    result = json.loads(text)
    assert {"bound", "certified_share", "start_set", "grid", "cells", "horizon",
            "wall_s"} <= set(result)
    assert set(result["cells"]) == {"certified", "uncertain", "failing"}
    assert all(row["reached"] == row["runs"] for row in result["check"])
    table = pd.read_csv(out / "cells.csv")
    assert {"r_lo", "r_hi", "v_lo", "v_hi", "status"} <= set(table.columns)
    in_start_set = table[table["start_set"]]
    assert (in_start_set["status"] == "certified").sum() == result["cells"]["certified"]
    assert (out / "certificate.png").stat().st_size > 10_000
    exported = load_controller(tmp_path / "c.json")
    record = next(e for e in exported.evidence if e["metric"] == "certified_share")
    assert record["value"] == result["certified_share"]
    assert result["region_hash"] in record["note"]


@pytest.mark.parametrize(("argv", "named"), [
    (["--layout", "rsminus", "--bound", "-0.1"], "bound"),
    (["--layout", "rsminus", "--bound", "nan"], "bound"),
    (["--layout", "rsminus", "--bound", "0", "--dr", "0"], "dr"),
    (["--layout", "rsminus", "--bound", "0", "--s0", "-1"], "s0"),
    (["--layout", "nosuch", "--bound", "0"], "--layout"),
])
def test_certify_bad_input_is_a_one_line_error(argv, named, capsys):
    code, out, err = run_cli(["certify", *argv], capsys)
    assert code == 2 and out == ""
    assert_one_line_error(err, "certify")
    assert named in err


def test_look_ahead_law_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="look-ahead"):
        certify(paper_controller(layout="rsminus").replace(layout="synthesis"), 0.0)


def test_the_exported_certificate_is_named_and_tied_to_its_law(tmp_path, capsys):
    path = tmp_path / "c.json"
    code, text, _ = run_cli(["certify", "--layout", "rsminus", "--bound", "0", "--start-radius",
                             "3", "--dr", "0.25", "--n-v", "36", "--export", str(path),
                             "--json"], capsys)
    assert code == 0
    share = json.loads(text)["certified_share"]
    ctrl = load_controller(path)
    line = ctrl.certificate_text()
    assert f"{share:.4f}" in line and "bounded by 0.0" in line and "NOT VALID" not in line
    assert "NOT VALID" in ctrl.replace(hysteresis=0.1).certificate_text()
    assert paper_controller().certificate_text().startswith("certificate: none")


def test_a_law_with_hysteresis_is_certified_on_cells_and_the_mode_before():
    """The mode before is part of the abstract state: certified starts of rsminus with
    hysteresis reach noise-free within their cells' bounds, and the widened guards cost
    certified share (the law may keep a mode the memoryless law would leave)."""
    ctrl = paper_controller(layout="rsminus")
    grid = CertifyGrid(start_radius=4.0, dr=0.2, n_v=90)
    plain = certify(ctrl, 0.0, grid=grid)
    cert = certify(ctrl.replace(hysteresis=0.05), 0.0, grid=grid)
    assert cert.counts()["certified"] > 50
    assert cert.certified_share <= plain.certified_share
    r, v = certified_starts(cert, 10_000, seed=14)
    reached, samples = run_relative(cert.controller, r, v, cert.s0, cert.horizon)
    rows = np.searchsorted(cert.r_edges, r, side="right") - 1
    cols = np.searchsorted(cert.v_edges, v, side="left") - 1
    assert reached.all() and np.all(samples <= cert.steps[rows, cols])

"""Tests of hybrid.controller: the law's interface, the TOML file and its validation."""

from __future__ import annotations

import contextlib
import copy
import math
import pickle
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybrid.controller import (
    DEFAULT_FREQUENCIES_HZ,
    Controller,
    ModeSpec,
    RobotRecord,
    paper_controller,
)
from hybrid.controller_file import load_controller, save_controller
from hybrid.guards import LAYOUTS
from hybrid.modes import PAPER_MODES
from hybrid.robot import nominal_robot
from hybrid.schedules import PAPER_SCHEDULE, KnotSchedule, PowerSchedule


def test_paper_controller_defaults() -> None:
    ctrl = paper_controller()
    assert ctrl.mode_names == ("S+", "S-", "R")
    for mode in PAPER_MODES:
        spec = ctrl.modes[mode.name]
        assert (spec.u1, spec.u2) == (mode.u1, mode.u2)
        assert ctrl.frequency_of(mode.name) == DEFAULT_FREQUENCIES_HZ[mode.name]
    assert ctrl.sample_time == pytest.approx(1 / 15)
    assert ctrl.layout.name == "paper"
    assert ctrl.schedule == PAPER_SCHEDULE
    assert ctrl.content_hash.startswith("sha256:")


def test_paper_controller_overrides() -> None:
    ctrl = paper_controller(layout="forward", goal_radius=0.5, frequencies={"R": 77.0},
                            hysteresis=0.02)
    assert ctrl.mode_names == ("S+", "R")
    assert ctrl.goal_radius == 0.5 and ctrl.hysteresis == 0.02
    assert ctrl.frequency_of("R") == 77.0
    with pytest.raises(ValueError, match="layout"):
        paper_controller(layout="sideways")


def test_frequency_lookup_is_a_bijection() -> None:
    ctrl = paper_controller()
    robot = nominal_robot(ctrl)
    for name in ctrl.mode_names:
        assert robot.motion_at(ctrl.frequency_of(name)) == robot.motions[name]
    for name in ("DONE", "SAFE", "L"):
        with pytest.raises(ValueError):
            ctrl.frequency_of(name)
    assert robot.motion_at(1234.5) is None


@settings(max_examples=100, deadline=None)
@given(st.floats(-30, 30), st.floats(-30, 30), st.floats(-10, 10), st.floats(0.1, 40),
       st.sampled_from(sorted(LAYOUTS)))
def test_select_returns_known_names_matching_codes(x, y, th, s0, layout) -> None:
    ctrl = paper_controller(layout=layout)
    obs = ctrl.observe([x, y, th], [10.0, 0.0], s0)
    name = ctrl.select(obs)
    assert name.shape == ()
    assert str(name) in (*ctrl.mode_names, "DONE", "SAFE")
    assert str(name) == ctrl.automaton.names[int(ctrl.select_codes(obs))]


def test_select_is_vectorised_and_uses_previous() -> None:
    ctrl = paper_controller(hysteresis=0.05)
    poses = np.zeros((2, 4, 3))
    poses[..., 2] = 0.13        # v = 0.13 > v_t = 0.1, inside v_t + h
    obs = ctrl.observe(poses, [10.0, 0.0], 10.0)
    assert ctrl.select(obs).shape == (2, 4)
    assert set(ctrl.select(obs).ravel()) == {"R"}
    assert set(ctrl.select(obs, previous=np.full((2, 4), "S+")).ravel()) == {"S+"}


def test_threshold_is_the_schedule() -> None:
    ctrl = paper_controller()
    r = np.linspace(0, 1.2, 50)
    assert np.array_equal(ctrl.threshold(r), PAPER_SCHEDULE(r))


# ----------------------------------------------------------------- round trip


def _evidence() -> tuple[dict[str, Any], ...]:
    return ({"metric": "reach_rate", "value": 0.9, "ci": [0.85, 0.95], "runs": 100,
             "source": "test", "conditions": {"noise": "gauss", "amplitude": 0.01,
                                              "start": [0.0, 0.0, 0.5]}},)


def test_round_trip_preserves_everything(tmp_path: Path) -> None:
    ctrl = paper_controller(layout="rsminus", evidence=_evidence(), rmin_mm=42.5)
    path = save_controller(ctrl, tmp_path / "sub" / "ctrl.toml")
    back = load_controller(path)
    assert back.to_dict() == ctrl.to_dict()
    assert back.content_hash == ctrl.content_hash
    assert back.layout == ctrl.layout and back.schedule == ctrl.schedule
    assert tomllib.loads(path.read_text())["content_hash"] == ctrl.content_hash


def test_pickle_keeps_everything() -> None:
    # controllers travel to worker processes as they are
    ctrl = paper_controller(layout="rsminus", evidence=_evidence(), hysteresis=0.05,
                            schedule=KnotSchedule((0.0, 0.5), (0.3, 0.1)))
    back = pickle.loads(pickle.dumps(ctrl))
    assert back.to_dict() == ctrl.to_dict()
    assert back.content_hash == ctrl.content_hash
    assert list(back.modes) == list(ctrl.modes)
    with pytest.raises(TypeError):
        back.modes["S+"] = back.modes["R"]  # type: ignore[index]
    assert copy.deepcopy(ctrl).content_hash == ctrl.content_hash


schedules = st.one_of(
    st.builds(PowerSchedule, st.floats(0, 1.5), st.floats(0, 1.5), st.floats(0.01, 0.99),
              st.floats(0, 10)),
    st.lists(st.floats(0, 1.5), min_size=1, max_size=5).map(
        lambda vs: KnotSchedule(tuple(i / len(vs) for i in range(len(vs))), tuple(vs))),
)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(sorted(LAYOUTS)), schedules, st.floats(0.01, 5), st.floats(0.001, 2),
       st.floats(0.1, 1000), st.floats(0, 1.5), st.floats(1, 900))
def test_round_trip_property(tmp_path: Path, layout, schedule, radius, dt, rmin, h, f) -> None:
    ctrl = paper_controller(layout=layout, schedule=schedule, goal_radius=radius,
                            sample_time=dt, rmin_mm=rmin, hysteresis=h,
                            frequencies={"S+": f, "S-": f + 1.0, "R": f + 2.5})
    path = save_controller(ctrl, tmp_path / "c.toml")
    back = load_controller(path)
    assert back.to_dict() == ctrl.to_dict()


def test_hash_depends_on_content() -> None:
    a = paper_controller()
    assert paper_controller().content_hash == a.content_hash
    assert paper_controller(goal_radius=0.3).content_hash != a.content_hash
    assert paper_controller(layout="rsminus").content_hash != a.content_hash


# ------------------------------------------------------------------ bad files


def _write(tmp_path: Path, data: dict[str, Any], rehash: bool = True) -> Path:
    """Write file data; with ``rehash`` the hash is recomputed so only the mutation is wrong."""
    if rehash:
        from hybrid.checks import content_hash

        content = {k: v for k, v in data.items() if k != "content_hash"}
        with contextlib.suppress(ValueError):   # NaN/inf cannot be hashed; fields come first
            data = {**data, "content_hash": content_hash(content)}
    path = tmp_path / "bad.toml"
    path.write_bytes(tomli_w.dumps(data).encode())
    return path


def _paper_data() -> dict[str, Any]:
    return paper_controller(evidence=_evidence()).to_dict()


MUTATIONS = [
    ("missing sample_time", lambda d: d.pop("sample_time"), "sample_time"),
    ("missing modes", lambda d: d.pop("modes"), "modes"),
    ("unknown top field", lambda d: d.update(speed=3), "speed"),
    ("schema version", lambda d: d.update(schema_version=2), "schema_version"),
    ("string radius", lambda d: d.update(goal_radius="big"), "goal_radius"),
    ("negative radius", lambda d: d.update(goal_radius=-0.1), "goal_radius"),
    ("nan radius", lambda d: d.update(goal_radius=math.nan), "goal_radius"),
    ("zero dt", lambda d: d.update(sample_time=0.0), "sample_time"),
    ("huge rmin", lambda d: d.update(rmin_mm=1e9), "rmin_mm"),
    ("bool rmin", lambda d: d.update(rmin_mm=True), "rmin_mm"),
    ("hysteresis", lambda d: d.update(hysteresis=3.0), "hysteresis"),
    ("empty name", lambda d: d.update(name=""), "name"),
    ("mode table", lambda d: d["modes"].update(R=5), "modes.R"),
    ("mode u1 missing", lambda d: d["modes"]["S+"].pop("u1"), r"modes.S\+.u1"),
    ("mode u2 inf", lambda d: d["modes"]["R"].update(u2=math.inf), "modes.R.u2"),
    ("mode u1 range", lambda d: d["modes"]["R"].update(u1=100.0), "modes.R.u1"),
    ("frequency sign", lambda d: d["modes"]["S-"].update(frequency_hz=-10.0),
     "modes.S-.frequency_hz"),
    ("frequency clash", lambda d: d["modes"]["S-"].update(frequency_hz=30.0), "frequency_hz"),
    ("mode extra key", lambda d: d["modes"]["R"].update(voltage=3000), "modes.R.voltage"),
    ("reserved mode", lambda d: d["modes"].update(DONE={"u1": 0.0, "u2": 0.0,
                                                        "frequency_hz": 1.0}), "reserved"),
    ("schedule kind", lambda d: d["schedule"].update(kind="spline"), "schedule.kind"),
    ("schedule range", lambda d: d["schedule"].update(knee=1.5), "knee"),
    ("layout unknown mode", lambda d: d["layout"]["guards"][0].update(mode="L"), "layout"),
    ("layout not a partition", lambda d: d["layout"]["guards"].pop(), "layout"),
    ("layout bound type", lambda d: d["layout"]["guards"][0]["cells"][0]["lo"].update(pi="x"),
     r"layout.guards\[0\].cells\[0\]"),
    ("evidence metric", lambda d: d["evidence"][0].pop("metric"), r"evidence\[0\].metric"),
    ("evidence ci", lambda d: d["evidence"][0].update(ci=[0.95, 0.99]), r"evidence\[0\].ci"),
    ("evidence runs", lambda d: d["evidence"][0].update(runs=0), r"evidence\[0\].runs"),
    ("evidence field", lambda d: d["evidence"][0].update(colour="red"),
     r"evidence\[0\].colour"),
    ("evidence condition", lambda d: d["evidence"][0]["conditions"].update(x={"a": 1}),
     r"evidence\[0\].conditions.x"),
    ("evidence table", lambda d: d.update(evidence={"a": 1}), "evidence"),
]


@pytest.mark.parametrize("label, mutate, field", MUTATIONS, ids=[m[0] for m in MUTATIONS])
def test_bad_file_is_rejected_naming_the_field(tmp_path: Path, label, mutate, field) -> None:
    data = _paper_data()
    mutate(data)
    with pytest.raises(ValueError, match=field):
        load_controller(_write(tmp_path, data))


def test_tampered_file_is_rejected(tmp_path: Path) -> None:
    path = save_controller(paper_controller(), tmp_path / "c.toml")
    text = path.read_text()
    edited = re.sub(r"goal_radius = [0-9.]+", "goal_radius = 0.3", text)
    assert edited != text
    path.write_text(edited)
    with pytest.raises(ValueError, match="content_hash"):
        load_controller(path)


def test_missing_hash_and_bad_toml(tmp_path: Path) -> None:
    data = _paper_data()
    data.pop("content_hash")
    with pytest.raises(ValueError, match="content_hash"):
        load_controller(_write(tmp_path, data, rehash=False))
    bad = tmp_path / "broken.toml"
    bad.write_text("schema_version = 1\nname = [unclosed\n")
    with pytest.raises(ValueError, match="TOML"):
        load_controller(bad)
    with pytest.raises(OSError):
        load_controller(tmp_path / "absent.toml")


def test_controller_constructor_validates() -> None:
    modes = {"S+": ModeSpec("S+", 0.37, 0.0, 30.0)}
    with pytest.raises(ValueError, match="layout"):
        Controller(modes, LAYOUTS["paper"], PAPER_SCHEDULE)   # S- and R missing
    with pytest.raises(ValueError, match="modes"):
        Controller({"R": ModeSpec("S+", 0.37, 0.0, 30.0)}, LAYOUTS["forward"], PAPER_SCHEDULE)


def test_done_and_safe_have_zero_velocity() -> None:
    ctrl = paper_controller()
    u1, u2 = ctrl.velocities()
    done = ctrl.automaton.done_code
    assert len(u1) == len(u2) == done + 2  # the modes, then DONE and SAFE
    assert u1[done:].tolist() == [0.0, 0.0] and u2[done:].tolist() == [0.0, 0.0]
    assert u1[:done].tolist() == [ctrl.modes[m].u1 for m in ctrl.mode_names]
    assert u2[:done].tolist() == [ctrl.modes[m].u2 for m in ctrl.mode_names]


#: The limits a controller's fields are checked against (as in hybrid.controller.LIMITS).
BOUNDS = {"u1": (-10.0, 10.0), "u2": (-10.0, 10.0), "frequency_hz": (1e-3, 1e5),
          "sample_time": (1e-4, 10.0), "goal_radius": (1e-6, 100.0), "rmin_mm": (1e-3, 1e5)}


def test_every_limit_is_enforced_at_its_bounds() -> None:
    def build(key: str, value: float) -> Any:
        if key in ("u1", "u2", "frequency_hz"):
            spec = {"u1": 0.37, "u2": 0.0, "frequency_hz": 30.0, key: value}
            return ModeSpec("S+", **spec)
        return paper_controller(**{key: value})

    for key, (lo, hi) in BOUNDS.items():
        closed_low = key in ("u1", "u2", "frequency_hz")  # the others are open at 0 or low
        inside = [hi, lo if closed_low else math.nextafter(lo, math.inf), 2 * lo if lo > 0 else 0]
        outside = [math.nextafter(hi, math.inf), math.nextafter(lo, -math.inf)]
        if not closed_low:
            outside.append(lo)
        for value in inside:
            build(key, value)
        for value in outside:
            with pytest.raises(ValueError, match=re.escape(key)):
                build(key, value)


def test_evidence_may_have_an_empty_source_and_note(tmp_path: Path) -> None:
    entry = {"metric": "reach_rate", "value": 0.9, "source": "", "note": ""}
    ctrl = paper_controller(evidence=(entry,))
    assert ctrl.evidence[0]["source"] == "" and ctrl.evidence[0]["note"] == ""
    assert load_controller(save_controller(ctrl, tmp_path / "c.toml")).evidence == ctrl.evidence


def test_the_paper_controllers_are_named_after_their_layout() -> None:
    assert paper_controller().name == "paper"
    for layout in ("forward", "rsminus"):
        assert paper_controller(layout=layout).name == f"paper-{layout}"


def test_validated_modes_and_controllers_cannot_be_changed() -> None:
    import dataclasses

    ctrl = paper_controller()
    spec = ctrl.modes["S+"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.frequency_hz = 99.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        ctrl.goal_radius = 1.0  # type: ignore[misc]



def test_evidence_runs_and_interval_are_checked_naming_them() -> None:
    assert paper_controller(evidence=({"metric": "m", "value": 0.5, "runs": 1},))
    bad_entries = [({"metric": "m", "value": 0.5, "runs": 0}, "evidence[0].runs"),
                   ({"metric": "m", "value": 0.5, "ci": [0.1, 0.5, 0.9]}, "evidence[0].ci"),
                   ({"metric": "m", "value": 0.5, "ci": [0.1]}, "evidence[0].ci"),
                   ({"metric": "m", "value": 0.5, "ci": [0.1, 0.4]}, "evidence[0].ci"),
                   ({"metric": "m", "value": 0.5, "ci": [0.6, 0.9]}, "evidence[0].ci")]
    for entry, field in bad_entries:
        with pytest.raises(ValueError, match=re.escape(field)):
            paper_controller(evidence=(entry,))


def test_the_paper_placeholders_are_those_of_the_module_docstring() -> None:
    ctrl = paper_controller()
    assert ctrl.rmin_mm == 30.0
    assert {n: m.frequency_hz for n, m in ctrl.modes.items()} == {"S+": 30.0, "S-": 10.0,
                                                                   "R": 50.0}


def test_optional_fields_left_out_of_a_file_take_their_defaults() -> None:
    from hybrid.controller_file import controller_from_dict

    data = _paper_data()
    for key in ("hysteresis", "name", "description", "evidence"):
        data.pop(key)
    ctrl = controller_from_dict(data, verify_hash=False)
    assert (ctrl.hysteresis, ctrl.name, ctrl.description, ctrl.evidence) == (
        0.0, "controller", "", ())


@pytest.mark.parametrize("name, u1, u2", [
    ("S+", 0.0, 0.0), ("S+", -0.3, 0.0), ("S-", 0.3, 0.0), ("S-", 0.0, 0.0),
    ("R", 0.3, 0.3), ("R", -0.3, -0.3), ("R", -0.5, -0.3), ("R", 0.0, -0.3), ("R", 0.3, 0.0)])
def test_a_robot_motion_that_does_not_do_what_its_mode_must_is_refused(name, u1, u2):
    from hybrid.robot import Motion, Robot
    from hybrid.robot_modes import modes_from_robot

    motions = {"S+": Motion(30.0, 0.4, 0.0), "S-": Motion(10.0, -0.4, 0.0),
               "R": Motion(50.0, 0.4, -0.4)}
    assert set(modes_from_robot(Robot(motions, 25.0))) == {"S+", "S-", "R"}
    motions[name] = Motion(motions[name].frequency_hz, u1, u2)
    with pytest.raises(ValueError, match=f"no usable mode {re.escape(name)}: it must"):
        modes_from_robot(Robot(motions, 25.0))


@pytest.mark.parametrize("hysteresis", [-0.01, math.pi / 2, math.pi / 2 + 0.01, 2.0])
def test_hysteresis_beyond_a_quarter_turn_is_refused(hysteresis):
    with pytest.raises(ValueError, match=r"^hysteresis must be in \[0, 1\.5708\), got "):
        paper_controller().replace(hysteresis=hysteresis)
    assert paper_controller().replace(hysteresis=1.5).hysteresis == 1.5


@pytest.mark.parametrize("key, name", [("S+", "R"), ("R", "S+"), ("S-", "S+")])
def test_a_mode_filed_under_another_modes_name_is_refused(key, name):
    ctrl = paper_controller()
    modes = dict(ctrl.modes)
    modes[key] = ModeSpec(name, modes[key].u1, modes[key].u2, modes[key].frequency_hz)
    with pytest.raises(ValueError, match="mode"):
        ctrl.replace(modes=modes)


def test_the_robot_record_takes_a_sha256_hash_and_nothing_else():
    good = "sha256:" + "0123456789abcdef" * 4
    assert RobotRecord(good, "bench robot").to_dict() == {"content_hash": good,
                                                         "name": "bench robot"}
    for bad in ("sha256:" + "g" * 64, "md5:" + "0" * 64, good[:-1], good + "0", 7, None):
        with pytest.raises(ValueError, match=r"^robot\.content_hash must be 'sha256:'"):
            RobotRecord(bad, "bench robot")  # type: ignore[arg-type]
    record = RobotRecord(good, "bench robot")
    assert paper_controller(robot=record).robot == record
    with pytest.raises(ValueError, match=r"^robot must be a RobotRecord or None"):
        paper_controller(robot=record.to_dict())

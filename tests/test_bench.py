"""Tests of hardware.bench (the bench file) and of the bench and deploy commands."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
from pathlib import Path

import pandas as pd
import pytest

import hardware.bench as bench_module
from hardware.bench import (
    EXECUTOR_PER_RUN,
    Bench,
    bench_from_dict,
    executor_keys,
    load_bench,
    save_bench,
    tracker_keys,
)
from hardware.executor_config import ExecutorConfig
from hardware.generator import sim_backend
from hardware.tracker import BLUE, RED, HSVRange, TrackerConfig
from hybrid.checks import content_hash, read_record, write_record
from hybrid.cli import main
from hybrid.controller import paper_controller
from hybrid.controller_file import save_controller

CUSTOM = Bench(resource="USB0::0x1AB1::0x0643::DG8A123456789::INSTR", backend="@py",
               amplitude_vpp=3.0, offset_v=-0.5, limit_v=4.0, timeout_s=1.5,
               tracker=TrackerConfig(front=HSVRange((160, 100, 60), (5, 250, 255)), back=BLUE,
                                     foot_distance_mm=(10.0, 40.0), min_area_px=20, kernel_px=5,
                                     roi_margin_mm=-1.0, coarse_factor=1),
               executor={"lost_timeout_s": 0.5, "filter_alpha": 0.7, "fsync": True},
               name="lab-2", description="camera 2 m above the floor")


# ---------------------------------------------------------------------------- the file

@pytest.mark.parametrize("bench", [Bench(), CUSTOM], ids=["default", "custom"])
def test_round_trip_keeps_every_setting_and_the_hash(tmp_path, bench):
    path = save_bench(bench, tmp_path / "sub" / "bench.toml")
    back = load_bench(path)
    assert back == bench and back.content_hash == bench.content_hash
    assert read_record(path)["content_hash"] == bench.content_hash
    assert back.tracker_config() == bench.tracker_config()
    assert back.executor_settings() == dict(bench.executor)
    cfg = back.generator_config((10.0, 30.0))
    assert (cfg.frequencies_hz, cfg.amplitude_vpp, cfg.offset_v, cfg.limit_v, cfg.timeout_s) \
        == ((10.0, 30.0), bench.amplitude_vpp, bench.offset_v, bench.limit_v, bench.timeout_s)


def test_the_settings_map_onto_the_configs_they_are_for():
    tracker = CUSTOM.tracker_config()
    assert tracker.front.lower == (160, 100, 60) and tracker.front.upper == (5, 250, 255)
    assert tracker.front.wraps and not tracker.back.wraps  # h_lo > h_hi wraps through 0
    config = ExecutorConfig(goals_mm=((1.0, 2.0),), **CUSTOM.executor_settings())
    assert (config.lost_timeout_s, config.filter_alpha, config.fsync) == (0.5, 0.7, True)
    assert config.max_run_time_s == ExecutorConfig(goals_mm=((0.0, 0.0),)).max_run_time_s
    default = Bench()
    assert default.tracker_config() == TrackerConfig() and default.simulated
    assert default.tracker_config().front == RED and not CUSTOM.simulated
    assert set(default.executor_settings()) == set(executor_keys())
    assert set(default.content()["tracker"]) == set(tracker_keys())  # 'bench' writes them all


def test_the_keys_are_the_config_fields_but_the_per_run_ones():
    names = [f.name for f in dataclasses.fields(ExecutorConfig)]
    assert list(executor_keys()) == [n for n in names if n not in EXECUTOR_PER_RUN]
    assert set(EXECUTOR_PER_RUN) <= set(names)
    assert list(tracker_keys()) == [f.name for f in dataclasses.fields(TrackerConfig)]


def test_optional_keys_take_the_config_defaults(tmp_path):
    data = CUSTOM.to_dict()
    data["tracker"] = {k: v for k, v in data["tracker"].items()
                       if k in ("front", "back", "foot_distance_mm")}
    data["executor"] = {}
    bench = load_bench(write_record(_rehashed(data), tmp_path / "b.toml"))
    assert bench.executor_settings() == {}
    assert bench.tracker_config() == TrackerConfig(
        front=CUSTOM.tracker_config().front, back=BLUE, foot_distance_mm=(10.0, 40.0))


def test_a_field_added_to_executor_config_becomes_a_bench_setting(tmp_path, monkeypatch):
    # Another ExecutorConfig with one more field (as a future version may have): the bench
    # accepts, checks and stores it without a change to hardware/bench.py.
    @dataclasses.dataclass(frozen=True)
    class Future(ExecutorConfig):
        max_jump_mm: float = 25.0
        windows_s: tuple[float, ...] = (1.0, 2.0)
        note: str | None = None

        def __post_init__(self) -> None:
            super().__post_init__()
            if self.max_jump_mm <= 0:
                raise ValueError(f"max_jump_mm must be > 0, got {self.max_jump_mm!r}")

    monkeypatch.setattr(bench_module, "ExecutorConfig", Future)
    try:
        bench = Bench(executor={"max_jump_mm": 5, "windows_s": [0.5], "note": "n"})
        assert bench.executor_settings()["max_jump_mm"] == 5.0
        assert bench.executor_settings()["windows_s"] == (0.5,)
        assert "max_jump_mm" in Bench().executor_settings()
        assert load_bench(save_bench(bench, tmp_path / "b.toml")) == bench
        with pytest.raises(ValueError, match=r"executor\.max_jump_mm must be a number"):
            Bench(executor={"max_jump_mm": "far"})
        with pytest.raises(ValueError, match=r"^executor: max_jump_mm must be > 0"):
            Bench(executor={"max_jump_mm": -1.0})
        with pytest.raises(ValueError, match=r"executor\.windows_s\[1\] must be a number"):
            Bench(executor={"windows_s": [1.0, "x"]})
    finally:
        monkeypatch.undo()


def _leaves(data, path=()):
    """Every leaf of nested TOML data, as a key path (as tests/test_checks.py walks)."""
    if isinstance(data, dict):
        for key, value in data.items():
            yield from _leaves(value, (*path, key))
    else:
        yield path


def _get(data, path):
    for key in path:
        data = data[key]
    return data


def _edit(data, path, value):
    out = copy.deepcopy(data)
    node = _get(out, path[:-1])
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


_DELETE = object()


def _other_values(value):
    """Different values of the same kind (one of them valid wherever the value is)."""
    if isinstance(value, bool):
        return [not value]
    if isinstance(value, int):
        return [value + 1, value - 1]
    if isinstance(value, float):
        return [value * 1.01 + 0.001, value * 0.99 - 0.001]
    if isinstance(value, str):
        return [value + "x"]
    if isinstance(value, list):
        return [[*value[:-1], v] for v in _other_values(value[-1])]
    raise AssertionError(f"unexpected leaf {value!r}")


def test_every_leaf_is_covered_by_the_content_hash():
    # Each leaf in turn gets another valid value, the stored hash kept: always refused
    # with the hash mismatch (not merely by a range check).
    data = CUSTOM.to_dict()
    leaves = [p for p in _leaves(data) if p != ("content_hash",)]
    assert len(leaves) == 3 + 6 + (len(tracker_keys()) - 2 + 12) + 3
    for path in leaves:
        if path == ("schema_version",):  # every other version is refused by its check
            continue
        edited = [_edit(data, path, v) for v in _other_values(_get(data, path))]
        valid = []
        for e in edited:
            try:
                bench_from_dict(e, verify_hash=False)
                valid.append(e)
            except ValueError:
                pass
        assert valid, path
        for e in valid:
            with pytest.raises(ValueError, match=r"content_hash .* does not match"):
                bench_from_dict(e)


@pytest.mark.parametrize("path", [("generator", "amplitude_vpp"), ("executor", "fsync"),
                                  ("name",)])
def test_a_deleted_key_is_refused(path):
    with pytest.raises(ValueError, match=r"missing|does not match"):
        bench_from_dict(_edit(CUSTOM.to_dict(), path, _DELETE))


def _rehashed(data):
    """The data with the hash of its (possibly invalid) contents, so only the checks act."""
    content = {k: v for k, v in data.items() if k != "content_hash"}
    try:
        return {**content, "content_hash": content_hash(content)}
    except ValueError:  # NaN or infinity: refused before the hash is compared
        return {**content, "content_hash": "sha256:0"}


BAD = [
    (("generator", "amplitude_vpp"), "2", r"generator\.amplitude_vpp must be a number, got '2'"),
    (("generator", "amplitude_vpp"), 12.0, r"generator: the sine \(amplitude_vpp=12.0"),
    (("generator", "amplitude_vpp"), -1.0, r"generator: amplitude_vpp must be > 0"),
    (("generator", "offset_v"), math.nan, r"generator\.offset_v must be finite, got nan"),
    (("generator", "limit_v"), 11.0, r"generator: limit_v must be in \(0, 10\], got 11"),
    (("generator", "timeout_s"), 1e9, r"generator\.timeout_s must be in"),
    (("generator", "resource"), "", r"generator\.resource must be a non-empty string"),
    (("generator", "backend"), 0, r"generator\.backend must be a string, got 0"),
    (("generator", "gain"), 1000.0, r"generator\.gain is not a known field \(allowed: "
                                    r"resource, backend, amplitude_vpp"),
    (("tracker", "front", "h_lo"), 180, r"tracker\.front\.h_lo must be an integer in \[0, 179"),
    (("tracker", "back", "s_lo"), 1.5, r"tracker\.back\.s_lo must be an integer, got 1\.5"),
    (("tracker", "back", "v_lo"), 256, r"tracker\.back\.v_lo must be an integer in \[0, 255"),
    (("tracker", "back", "s_hi"), 10, r"tracker\.back\.s_lo must be <= s_hi, got 120 > 10"),
    (("tracker", "front", "hue"), 3, r"tracker\.front\.hue is not a known field \(allowed: h_lo"),
    (("tracker", "foot_distance_mm"), [32.0, 16.0], r"tracker: foot_distance_mm must be 0 <= "),
    (("tracker", "foot_distance_mm"), [16.0],
     r"tracker\.foot_distance_mm must be an array of 2 values, got \[16\.0\]"),
    (("tracker", "foot_distance_mm"), ["a", 1],
     r"tracker\.foot_distance_mm\[0\] must be a number, got 'a'"),
    (("tracker", "kernel_px"), 0, r"tracker\.kernel_px must be an integer in \[1, 255\], got 0"),
    (("tracker", "min_area_px"), True, r"tracker\.min_area_px must be an integer, got True"),
    (("tracker", "roi_margin_mm"), math.inf, r"tracker\.roi_margin_mm must be finite"),
    (("tracker", "front"), 3, r"tracker\.front must be a table, got 3"),
    (("executor", "filter_alpha"), 0.0, r"executor: filter_alpha must be in \(0, 1\]"),
    (("executor", "lost_timeout_s"), -1.0, r"executor: lost_timeout_s must be > 0"),
    (("executor", "fsync"), "yes", r"executor\.fsync must be true or false, got 'yes'"),
    (("executor", "arm"), True, r"executor\.arm is not a known field \(allowed: max_run_time_s"),
    (("executor", "goals_mm"), [[0, 0]], r"executor\.goals_mm is not a known field"),
    (("executor",), [], r"executor must be a table"),
    (("schema_version",), 2, r"schema_version must be 1, got 2"),
    (("schema_version",), True, r"schema_version must be 1, got True"),
    (("extra",), 1, r"extra is not a known field \(allowed: schema_version, name"),
    (("generator", "limit_v"), _DELETE, r"generator\.limit_v is missing"),
    (("tracker",), _DELETE, r"tracker is missing"),
]


@pytest.mark.parametrize(("path", "value", "match"), BAD, ids=[m for _, _, m in BAD])
def test_bad_values_are_refused_naming_the_file_and_the_key(tmp_path, path, value, match):
    file = write_record(_rehashed(_edit(CUSTOM.to_dict(), path, value)), tmp_path / "b.toml")
    with pytest.raises(ValueError) as info:
        load_bench(file)
    message = str(info.value)
    assert message.startswith(f"bench file {str(file)!r}: ") and "\n" not in message
    assert re.search(match, message), message


def test_bad_values_in_code_are_refused_naming_the_key():
    with pytest.raises(ValueError, match=r"generator\.amplitude_vpp must be a number"):
        Bench(amplitude_vpp="2")
    with pytest.raises(ValueError, match=r"tracker\.kernel_px must be an integer in"):
        Bench(tracker=TrackerConfig(kernel_px=1001))
    with pytest.raises(ValueError, match=r"executor\.expected_hash is not a known field"):
        Bench(executor={"expected_hash": "sha256:0"})
    with pytest.raises(ValueError, match=r"generator: the sine"):
        Bench().replace(amplitude_vpp=12.0)
    assert Bench().replace(executor={"fsync": True}).executor_settings()["fsync"] is True


def test_not_toml_and_missing_files(tmp_path):
    bad = tmp_path / "b.toml"
    bad.write_text("[generator\nresource = 'sim'\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_bench(bad)
    with pytest.raises(OSError):
        load_bench(tmp_path / "missing.toml")


# ---------------------------------------------------------------------------- commands

def _run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def _one_line_error(err, command):
    assert err.count("\n") == 1 and err.startswith(f"softdubins {command}: error: "), err
    assert "Traceback" not in err


def test_bench_command_writes_a_valid_hashed_file(tmp_path, capsys):
    out = tmp_path / "bench.toml"
    code, text, _ = _run(["bench", "--out", str(out)], capsys)
    assert code == 0 and str(out) in text
    assert load_bench(out) == Bench()
    code, _, err = _run(["bench", "--out", str(out), "--generator", "USB0::X::INSTR"], capsys)
    assert code == 2 and "--force" in err
    _one_line_error(err, "bench")
    code, text, _ = _run(["bench", "--out", str(out), "--generator", "USB0::X::INSTR",
                          "--force", "--json"], capsys)
    reply = json.loads(text)
    assert code == 0 and reply["generator"]["resource"] == "USB0::X::INSTR"
    assert reply["content_hash"] == load_bench(out).content_hash
    # a hand-edited file is refused by deploy until 'bench --from' re-hashes it
    out.write_text(out.read_text().replace("amplitude_vpp = 2.0", "amplitude_vpp = 1.5"))
    with pytest.raises(ValueError, match="does not match"):
        load_bench(out)
    assert _run(["bench", "--from", str(out), "--out", str(out)], capsys)[0] == 0
    assert load_bench(out).amplitude_vpp == 1.5
    assert load_bench(out).resource == "USB0::X::INSTR"
    out.write_text(out.read_text().replace("amplitude_vpp = 1.5", "amplitude_vpp = 11.0"))
    code, _, err = _run(["bench", "--from", str(out), "--out", str(out)], capsys)
    assert code == 1 and "exceeds limit_v" in err
    _one_line_error(err, "bench")


@pytest.fixture
def bench_files(tmp_path, rendered_camera):
    """A controller, a calibration and an image folder of six rendered frames (robot at
    x = 60..65 mm, y = 60 mm, heading 0.2 rad)."""
    ctrl = save_controller(paper_controller(layout="rsminus"), tmp_path / "c.toml")
    return tmp_path, ["--controller", str(ctrl), *rendered_camera, "--goal", "150,60", "--json"]


def _deploy(bench, files, capsys, *extra):
    tmp_path, argv = files
    log = tmp_path / f"run{len(list(tmp_path.glob('run*.csv')))}.csv"
    code, out, err = _run(["deploy", "--bench", str(save_bench(bench, tmp_path / "b.toml")),
                           *argv, "--log", str(log), *extra], capsys)
    reply = json.loads(out) if out else None
    frames = pd.read_csv(log) if log.exists() else None
    if frames is not None:
        frames = frames[frames["mode"] != "END"]  # frame rows, not an end-of-run row
    return code, reply, frames, err


def test_deploy_dry_run_reads_the_bench_file(bench_files, capsys):
    # The bench's executor settings: a 0.1 s run ends on max_time before the 6 frames.
    short = Bench().replace(executor={"max_run_time_s": 0.1})
    code, reply, frames, _ = _deploy(short, bench_files, capsys)
    assert code == 1 and reply["reason"] == "max_time" and not reply["armed"]
    assert reply["certificate"].startswith("certificate: none")   # deploy names it
    assert reply["output_off"] and reply["frames"] < 6 and (frames["output_on"] == 0).all()
    assert reply["bench"] == {"path": str(bench_files[0] / "b.toml"),
                              "content_hash": short.content_hash, "overridden": []}
    # The bench's tracker settings: markers swapped, the heading turns by pi.
    swapped = Bench(tracker=TrackerConfig(front=BLUE, back=RED))
    code, reply, frames, _ = _deploy(swapped, bench_files, capsys)
    assert code == 1 and reply["reason"] == "camera_stopped" and reply["frames"] == 6
    assert frames["raw_theta"].to_numpy() == pytest.approx(0.2 - math.pi, abs=0.05)
    # A foot distance nothing can satisfy: the robot is not tracked, nothing is driven.
    far = Bench(tracker=TrackerConfig(foot_distance_mm=(100.0, 200.0)))
    code, reply, _, _ = _deploy(far, bench_files, capsys)
    assert code == 1 and reply["reason"] == "check_failed" and reply["output_off"]
    assert "not tracked" in reply["detail"]


@pytest.mark.filterwarnings("ignore:read string doesn't end:UserWarning")  # no such instrument
def test_deploy_options_override_the_bench_file_only_when_given(bench_files, capsys):
    # The file's resource and backend are used: another simulated DG822 runs, an
    # instrument that is not there is refused (nothing driven) ...
    tcpip = Bench(resource="TCPIP0::dg822.sim::INSTR", backend=sim_backend())
    code, reply, frames, _ = _deploy(tcpip, bench_files, capsys)
    assert code == 1 and reply["reason"] == "camera_stopped" and len(frames) == 6
    elsewhere = tcpip.replace(resource="USB0::0x1AB1::0x0643::DG8A999999999::INSTR",
                              executor={"max_run_time_s": 0.1})
    code, reply, _, _ = _deploy(elsewhere, bench_files, capsys)
    assert code == 1 and reply["reason"] == "check_failed" and reply["output_off"]
    assert reply["detail"].startswith("generator: ")
    # ... unless the options say otherwise, and then only the settings they give.
    code, reply, frames, _ = _deploy(elsewhere, bench_files, capsys, "--generator", "sim",
                                     "--max-time", "300")
    assert code == 1 and reply["reason"] == "camera_stopped" and len(frames) == 6
    assert reply["bench"]["overridden"] == ["resource", "max_run_time_s"]
    assert reply["bench"]["content_hash"] == elsewhere.replace(
        resource="sim", executor={"max_run_time_s": 300.0}).content_hash
    code, reply, _, _ = _deploy(elsewhere, bench_files, capsys, "--generator", "sim")
    assert code == 1 and reply["reason"] == "max_time"
    # amplitude, offset and limit overrides are checked together, naming the options
    code, reply, _, _ = _deploy(Bench(), bench_files, capsys, "--amplitude", "12", "--limit",
                                "10")
    assert code == 1 and reply["reason"] == "camera_stopped"
    code, reply, _, err = _deploy(Bench(), bench_files, capsys, "--amplitude", "12")
    assert code == 2 and reply is None and "exceeds limit_v" in err
    assert "--amplitude 12.0" in err
    _one_line_error(err, "deploy")


def test_deploy_without_a_bench_file_says_how_to_make_one(bench_files, capsys):
    tmp_path, argv = bench_files
    code, _, err = _run(["deploy", "--bench", str(tmp_path / "none.toml"), *argv], capsys)
    assert code == 2 and "softdubins bench --out" in err
    _one_line_error(err, "deploy")
    tampered = save_bench(Bench(), tmp_path / "t.toml")
    tampered.write_text(Path(tampered).read_text().replace("limit_v = 5.0", "limit_v = 9.0"))
    code, _, err = _run(["deploy", "--bench", str(tampered), *argv], capsys)
    assert code == 1 and "does not match" in err and "t.toml" in err
    _one_line_error(err, "deploy")

"""The engines of analysis.parallel: a dask cluster gives the serial result, a killed worker
loses no item, and the --workers / --scheduler / --cluster flags of the study commands."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from typing import Any

import numpy as np
import psutil
import pytest
from cli_checks import run_cli
from distributed import default_client

from analysis.parallel import Engine, mapper
from analysis.stability import PAPER_CONDITIONS, run_stability
from analysis.tuning import tune
from analysis.verify import Grid, run_verification
from hybrid.controller import paper_controller


def _children() -> set[int]:
    """Live child processes, but multiprocessing's own helpers (they outlive a pool)."""
    out = set()
    for p in psutil.Process().children(recursive=True):
        with contextlib.suppress(psutil.Error):
            if p.status() != psutil.STATUS_ZOMBIE and not any(
                    h in " ".join(p.cmdline()) for h in ("resource_tracker", "forkserver")):
                out.add(p.pid)
    return out


def _closed_cluster(before: set[int]) -> None:
    """The cluster's processes are gone within 30 s of its close."""
    deadline = time.monotonic() + 30
    while (left := _children() - before) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not left, f"cluster processes left running: {left}"


@pytest.fixture(scope="module")
def cluster() -> Any:
    """One two-worker dask LocalCluster (``local:2``) shared by the result tests; closed."""
    before = _children()
    with mapper(Engine(cluster=2)) as pmap:
        yield pmap
    _closed_cluster(before)


def _draws(seed: int) -> list[float]:
    return np.random.default_rng(seed).normal(size=3).tolist()


def _slow_draws(seed: int) -> list[float]:
    time.sleep(0.25)
    return _draws(seed)


def test_engine_values_are_checked():
    assert not Engine(3).distributed and Engine(cluster=2).distributed
    assert Engine(scheduler="tcp://[::1]:8786").distributed and Engine(scheduler="host:1")
    for bad in ({"workers": 0}, {"cluster": 0}, {"scheduler": "nowhere"},
                {"workers": 2, "cluster": 2}, {"scheduler": "h:1", "cluster": 1}):
        with pytest.raises(ValueError):
            Engine(**bad)


def test_local_maps_keep_item_order_and_report_progress():
    seen: list[tuple[int, int]] = []
    with mapper(2) as pmap:
        assert pmap.workers == 2
        assert pmap(_draws, range(7), lambda done, total: seen.append((done, total))) == [
            _draws(s) for s in range(7)]
        with mapper(pmap) as same:  # an open map is shared, not reopened
            assert same is pmap
    assert seen == [(k, 7) for k in range(1, 8)]
    with mapper(4, size=1) as pmap:
        assert pmap.workers == 1 and pmap(_draws, []) == []


def test_serial_runs_do_not_import_dask():
    code = ("import sys; from analysis.parallel import mapper\n"
            "with mapper(1) as m: assert m(abs, [-1, 2]) == [1, 2]\n"
            "assert not {'dask', 'distributed'} & set(sys.modules)")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_stability_on_a_local_cluster_is_the_serial_study(cluster):
    ctrl = paper_controller(layout="rsminus")
    args = {"runs": 24, "seed": 5, "record_runs": 4, "conditions": PAPER_CONDITIONS[::2]}
    serial = run_stability(ctrl, workers=1, **args)
    assert run_stability(ctrl, workers=cluster, **args).to_dict() == serial.to_dict()


def test_tuning_on_a_local_cluster_is_the_serial_tuning(cluster):
    args = {"budget": 10, "population": 5, "runs": 5, "seed": 1,
            "conditions": PAPER_CONDITIONS[:1]}
    serial, remote = tune(workers=1, **args), tune(workers=cluster, **args)
    assert remote.workers == 2 and serial.workers == 1
    assert remote.best.to_dict() == serial.best.to_dict()
    assert [h.best_objective for h in remote.history] == [
        h.best_objective for h in serial.history]


def test_verification_on_a_local_cluster_is_the_serial_one(cluster):
    def numbers(report: Any) -> dict[str, Any]:
        return {k: v for k, v in report.to_dict().items() if k not in ("seconds", "processes")}

    grid = Grid("mini", 2, (1.0,))
    remote = run_verification(grid, processes=cluster)
    assert remote.processes == 2
    assert json.dumps(numbers(remote)) == json.dumps(numbers(run_verification(grid,
                                                                              processes=1)))


def test_a_killed_worker_does_not_lose_the_study():
    before = _children()
    items = list(range(16))
    killed: list[int] = []
    with mapper(Engine(cluster=2)) as pmap:
        client = default_client()
        pids = client.run(os.getpid)
        assert set(pids.values()) <= _children() - before  # what _closed_cluster watches

        def kill_one(done: int, total: int) -> None:
            if not killed:  # the first result is in: both workers are busy
                busy = [w for w, keys in client.processing().items() if keys]
                assert busy, "no task in flight"
                killed.append(pids[busy[0]])
                os.kill(killed[0], signal.SIGKILL)

        assert pmap(_slow_draws, items, kill_one) == [_draws(s) for s in items]
        assert killed
        client.wait_for_workers(2, timeout=30)  # the nanny restarted it
        assert killed[0] not in client.run(os.getpid).values()
    _closed_cluster(before)


def test_stability_command_on_a_local_cluster_prints_the_serial_json(capsys):
    argv = ["stability", "--layout", "rsminus", "--runs", "20", "--json"]
    code, serial, _ = run_cli([*argv, "--workers", "1"], capsys)
    assert code == 0
    before = _children()
    code, remote, err = run_cli([*argv, "--cluster", "local:2"], capsys)
    assert code == 0 and err == ""
    assert json.loads(remote) == json.loads(serial)
    _closed_cluster(before)


def test_optimality_command_on_a_local_cluster_prints_the_serial_json(capsys):
    argv = ["optimality", "--layout", "rsminus", "--starts", "30", "--amplitude", "0.02",
            "--runs", "4", "--json"]
    code, serial, _ = run_cli([*argv, "--workers", "1"], capsys)
    assert code == 0
    code, remote, err = run_cli([*argv, "--cluster", "local:2"], capsys)
    assert code == 0 and err == ""
    assert json.loads(remote) == json.loads(serial)


BAD_ENGINES = [["--cluster", "local:0"], ["--cluster", "foo"], ["--cluster", "local:"],
               ["--scheduler", "not an address"], ["--cluster", "local:2", "--workers", "2"],
               ["--scheduler", "tcp://127.0.0.1:8786", "--cluster", "local:2"]]


@pytest.mark.parametrize("command", ["stability", "tune", "verify", "figures", "optimality"])
@pytest.mark.parametrize("flags", BAD_ENGINES, ids=" ".join)
def test_bad_engine_values_are_one_line_usage_errors(command, flags, capsys):
    flags = ["--processes" if f == "--workers" and command == "verify" else f for f in flags]
    code, out, err = run_cli([command, *flags], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith(f"softdubins {command}: error: "), err


def test_an_unreachable_scheduler_is_a_usage_error_naming_it(capsys):
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    start = time.monotonic()
    code, out, err = run_cli(["stability", "--runs", "1", "--scheduler", address], capsys)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and address in err and "does not answer" in err, err
    assert time.monotonic() - start < 30


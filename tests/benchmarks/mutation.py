"""Mutation test of the bench's safety code, in a temporary clone of the repository.

Mutated: the bench loop (``hardware/executor.py``, ``executor_core.py``, ``run_signals.py``),
the guardian (``hardware/guardian.py``), the DG822 driver (``hardware/generator.py``,
``generator_session.py``), the controller file (``hybrid/controller.py``,
``controller_file.py``, ``robot_modes.py``) and the closed-loop step (``hybrid/loop.py``).
A mutant is one small change (an operator, a comparison, a number, an exception type...);
the module's own tests then run on it, ``-x`` and under a time limit.  It is *killed* when a
test fails (a run over the limit counts as killed, reported apart), else *survived*.

Tool: cosmic-ray (8.x), not mutmut (3.x).  cosmic-ray writes each mutant into the source
file and runs an ordinary test command, so the processes a test starts (the guardian, the
DG822's TCP emulator) see the mutant too, and each module gets its own tests.  mutmut 3
picks the tests from calls recorded in the pytest process and forks it per mutant: the
guardian's mutants would be "not covered", and forking the executor's threads is fragile.

Each job tests a ``git clone`` of HEAD (``PYTHONPATH`` points every test process at it;
the working tree is never touched) after checking its tests pass unmutated; processes a
test run leaves behind carry a marker in their environment and are ended by id.  Mutants
in type annotations are equivalent (the modules postpone annotations; about one mutant in
eight) and are not run unless ``--with-annotations``.  A mutant is named
``path:operator:occurrence``, e.g. ``hardware/executor.py:core/AddNot:12``; ``--survivors-out``
writes the survivors' names and ``--mutants-from`` runs them again.

Cost on the shared 2-core machine: 12-21 s of tests per mutant (a survivor of the executor
50-110 s); ``--jobs 2`` ran 140-160 mutants in 26-27 min, all 1,686 would take 3-5 h: use
``--sample`` (95 % Wilson interval), with a fresh ``--seed`` once tests were written for one
sample's survivors.  Survivors no test can kill (a log message's text, a buffer size) are
equivalent: read each, and report the score over the others beside the raw one.

Run (opt-in; only what is committed is tested):
    python tests/benchmarks/mutation.py [--modules hardware/executor.py ...]
        [--sample N --seed S] [--jobs 2] [--mutants ID ...] [--mutants-from FILE]
        [--survivors-out FILE] [--json FILE] [--list]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from queue import Queue
from typing import Any

import attrs
from cosmic_ray.mutating import mutate_and_test
from cosmic_ray.testing import run_tests
from cosmic_ray.work_db import use_db
from cosmic_ray.work_item import TestOutcome, WorkerOutcome, WorkResult
from mutants import SELECTION, Mutant, annotation_spans, choose, enumerate_mutants, in_annotation

from hybrid.checks import check_choice, check_int, check_number
from hybrid.results import wilson_interval

#: Environment variable whose value marks every process of one worker's test runs.
MARKER = "SOFTDUBINS_MUTATION_WORKER"

log = logging.getLogger("mutation")


@dataclass(frozen=True)
class Outcome:
    """What the tests said of one mutant.

    Attributes
    ----------
    mutant : Mutant
        The mutant.
    status : str
        ``"killed"``, ``"timeout"``, ``"survived"``, ``"no-test"`` (the mutation could
        not be applied) or ``"error"`` (the mutation machinery failed).
    seconds : float
        Wall time of the test run, s.
    change : str
        The changed source lines (``-`` old, ``+`` new).
    """

    mutant: Mutant
    status: str
    seconds: float
    change: str


@dataclass(frozen=True)
class Workspace:
    """One clone of the repository, used by one job at a time.

    Attributes
    ----------
    root : pathlib.Path
        The clone's top directory.
    marker : str
        Value of :data:`MARKER` in the environment of its test processes.
    """

    root: Path
    marker: str


def rev_parse(where: Path, arg: str) -> str:
    """``git rev-parse arg`` in the working tree ``where`` (``HEAD``, ``--show-toplevel``)."""
    return subprocess.run(["git", "-C", str(where), "rev-parse", arg],
                          check=True, capture_output=True, text=True).stdout.strip()


def clone_head(repo: Path, dest: Path) -> str:
    """Clone the committed HEAD of ``repo`` into ``dest``; return its commit id."""
    subprocess.run(["git", "clone", "--quiet", str(repo), str(dest)], check=True)
    return rev_parse(dest, "HEAD")


def selected_tests(root: Path, module: str) -> list[str]:
    """The tests of ``module`` present in the clone at ``root``."""
    tests = []
    for entry in SELECTION[module]:
        if (root / entry.split("::")[0]).is_file():
            tests.append(entry)
        else:
            log.warning("%s: %s is not in the clone, skipped", module, entry)
    if not tests:
        raise ValueError(f"no test of {module!r} exists in the clone")
    return tests


def test_command(ws: Workspace, tests: list[str]) -> str:
    """The shell-free command that runs ``tests`` on the clone (cosmic-ray splits it)."""
    return shlex.join([
        "env", "-C", str(ws.root), f"PYTHONPATH={ws.root}", f"{MARKER}={ws.marker}",
        sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
        "-m", "not slow", *tests,
    ])


def end_leftovers(marker: str) -> list[int]:
    """End (SIGKILL) the processes whose environment carries ``MARKER=marker``.

    Returns
    -------
    list of int
        Their process ids.
    """
    needle = f"{MARKER}={marker}".encode()
    ended = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            environ = (entry / "environ").read_bytes()
        except OSError:
            continue
        if needle in environ.split(b"\0"):
            try:
                os.kill(int(entry.name), signal.SIGKILL)
                ended.append(int(entry.name))
            except OSError:
                pass
    return ended


def change_of(diff: str | None) -> str:
    """The removed (``-``) and added (``+``) source lines of a unified diff."""
    lines = [f"{ln[0]} {ln[1:].strip()}" for ln in (diff or "").splitlines()
             if ln.startswith(("-", "+")) and not ln.startswith(("---", "+++"))]
    return "\n".join(lines)


def status_of(result: WorkResult) -> str:
    """``killed``, ``timeout``, ``survived``, ``no-test`` or ``error`` for a result."""
    if result.worker_outcome == WorkerOutcome.NO_TEST:
        return "no-test"
    if result.worker_outcome != WorkerOutcome.NORMAL:
        return "error"
    if result.test_outcome == TestOutcome.KILLED:
        return "timeout" if result.output == "timeout" else "killed"
    if result.test_outcome == TestOutcome.SURVIVED:
        return "survived"
    return "error"


def run_mutant(mutant: Mutant, ws: Workspace, tests: list[str], timeout_s: float,
               original: str) -> tuple[Outcome, WorkResult]:
    """Apply ``mutant`` to the clone ``ws``, run ``tests`` on it, restore the module."""
    path = ws.root / mutant.module
    start = time.perf_counter()
    result = mutate_and_test([attrs.evolve(mutant.spec, module_path=path)],
                             test_command(ws, tests), timeout_s)
    seconds = time.perf_counter() - start
    ended = end_leftovers(ws.marker)
    if ended:
        log.info("%s: ended leftover processes %s", mutant.name, ended)
    if path.read_text(encoding="utf-8") != original:
        raise RuntimeError(f"{path} was not restored after {mutant.name}")
    return Outcome(mutant, status_of(result), seconds, change_of(result.diff)), result


def baseline(ws: Workspace, module: str, tests: list[str], limit_s: float) -> float:
    """Run the tests of ``module`` unmutated; return their wall time, s.

    Raises
    ------
    RuntimeError
        If they fail: every mutant would look killed.
    """
    start = time.perf_counter()
    outcome, output = run_tests(test_command(ws, tests), limit_s)
    seconds = time.perf_counter() - start
    end_leftovers(ws.marker)
    if outcome != TestOutcome.SURVIVED:
        raise RuntimeError(f"the tests of {module} fail without any mutant:\n{output[-4000:]}")
    return seconds


def in_parallel(pool: Queue[Workspace], jobs: int, tasks: list[Any], work: Any,
                done: Any) -> None:
    """Run ``work(task, workspace)`` for each task on ``jobs`` threads, one clone each;
    ``done(task, value)`` is called in this thread as each finishes."""
    def call(task: Any) -> Any:
        ws = pool.get()
        try:
            return work(task, ws)
        finally:
            pool.put(ws)

    with ThreadPoolExecutor(max_workers=jobs) as ex:
        futures = {ex.submit(call, t): t for t in tasks}
        try:
            for fut in as_completed(futures):
                done(futures[fut], fut.result())
        except BaseException:
            ex.shutdown(wait=False, cancel_futures=True)
            raise


def score_line(counts: Counter[str], sampled: bool) -> str:
    """``killed/decided = score`` with a 95 % Wilson interval when ``sampled``."""
    dead = counts["killed"] + counts["timeout"]
    decided = dead + counts["survived"]
    if decided == 0:
        return "no decided mutant"
    text = f"{dead}/{decided} killed = {100 * dead / decided:5.1f} %"
    if sampled:
        lo, hi = wilson_interval(dead, decided)
        text += f"  (95 % Wilson [{100 * lo:.1f}, {100 * hi:.1f}] %)"
    return text


def print_report(outcomes: list[Outcome], totals: dict[str, tuple[int, int]], sampled: bool,
                 wall_s: float) -> None:
    """Scores per module and overall, then the survivors (file:line, the change).

    ``totals`` maps each module to (mutants that count, mutants in annotations).
    """
    print(f"\n{'module':30s} mutants annot.  run  killed timeout survived no-test error"
          "  score")

    def row(name: str, total: int, typed: int, counts: Counter[str]) -> None:
        print(f"{name:30s} {total:7d} {typed:6d} {sum(counts.values()):4d} "
              f"{counts['killed']:7d} {counts['timeout']:7d} {counts['survived']:8d} "
              f"{counts['no-test']:7d} {counts['error']:5d}  {score_line(counts, sampled)}")

    overall: Counter[str] = Counter()
    for module, (total, typed) in totals.items():
        counts = Counter(o.status for o in outcomes if o.mutant.module == module)
        overall.update(counts)
        row(module, total, typed, counts)
    row("overall", sum(t for t, _ in totals.values()), sum(a for _, a in totals.values()), overall)
    run = [o for o in outcomes if o.status in ("killed", "timeout", "survived")]
    mean = sum(o.seconds for o in run) / len(run) if run else float("nan")
    print(f"wall time {wall_s / 60:.1f} min, {mean:.1f} s of tests per mutant on average")
    survivors = sorted((o for o in outcomes if o.status in ("survived", "error")),
                       key=lambda o: (o.mutant.module, o.mutant.line))
    if survivors:
        print(f"\n{len(survivors)} survivors (and errors):")
    for o in survivors:
        tag = "" if o.status == "survived" else " [error]"
        print(f"{o.mutant.module}:{o.mutant.line}  {o.mutant.spec.operator_name}{tag}"
              f"  [{o.mutant.name}]")
        for line in o.change.splitlines():
            print(f"      {line}")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", nargs="+", default=list(SELECTION),
                        help="modules to mutate (default: all)")
    parser.add_argument("--sample", type=int,
                        help="run a seeded random sample of this many mutants")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sample")
    parser.add_argument("--jobs", type=int, default=2, help="clones tested in parallel")
    parser.add_argument("--mutants", nargs="+", metavar="ID",
                        help="run only these mutants (path:operator:occurrence)")
    parser.add_argument("--mutants-from", type=Path, metavar="FILE",
                        help="run only the mutants listed in FILE, one a line")
    parser.add_argument("--timeout-factor", type=float, default=3.0,
                        help="time limit of a mutant: this times the unmutated run")
    parser.add_argument("--min-timeout", type=float, default=60.0,
                        help="time limit of a mutant at least this, s")
    parser.add_argument("--survivors-out", type=Path, help="write the survivors' ids to this file")
    parser.add_argument("--json", type=Path, help="write every outcome here")
    parser.add_argument("--with-annotations", action="store_true",
                        help="also run the mutants inside type annotations")
    parser.add_argument("--list", action="store_true", help="count the mutants per module and stop")
    parser.add_argument("--keep", action="store_true",
                        help="keep the clones and the cosmic-ray sessions")
    parser.add_argument("--repo", type=Path,
                        help="repository to clone (default: the one holding this script)")
    args = parser.parse_args(argv)
    for module in args.modules:
        check_choice("--modules", module, tuple(SELECTION))
    check_int("--jobs", args.jobs, 1)
    if args.sample is not None:
        check_int("--sample", args.sample, 1)
    check_number("--timeout-factor", args.timeout_factor, (1.0, 100.0))
    check_number("--min-timeout", args.min_timeout, (1.0, 3600.0))
    if args.mutants_from is not None:
        lines = args.mutants_from.read_text(encoding="utf-8").splitlines()
        ids = [ln.split("#")[0].strip() for ln in lines]
        args.mutants = (args.mutants or []) + [i for i in ids if i]
    return args


def make_workspaces(repo: Path, tmp: Path, jobs: int) -> tuple[str, list[Workspace]]:
    """``jobs`` clones of HEAD under ``tmp``; return the commit id and the clones."""
    workspaces, commits = [], set()
    for j in range(jobs):
        root = tmp / f"clone{j}"
        commits.add(clone_head(repo, root))
        if root.resolve().is_relative_to(repo.resolve()):
            raise RuntimeError(f"clone {root} lies inside the repository {repo}")
        workspaces.append(Workspace(root, f"{uuid.uuid4().hex}-{j}"))
    if len(commits) != 1:
        raise RuntimeError(f"HEAD moved while cloning: {sorted(commits)}")
    return commits.pop(), workspaces


def main(argv: list[str] | None = None) -> int:
    """Run the mutation test; exit 0 (the score is printed, not judged here)."""
    args = parse_args(argv)
    sys.stdout.reconfigure(line_buffering=True)  # type: ignore[union-attr]
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(message)s")
    repo = args.repo or Path(rev_parse(Path(__file__).resolve().parent, "--show-toplevel"))
    tmp = Path(tempfile.mkdtemp(prefix="softdubins-mutation-"))
    try:
        return run(args, repo, tmp)
    finally:
        if args.keep:
            print(f"clones and cosmic-ray sessions kept in {tmp} (cr-report <session>.sqlite)")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


def run(args: argparse.Namespace, repo: Path, tmp: Path) -> int:
    """Clone, enumerate, choose, check the unmutated tests, run the mutants, report."""
    start = time.perf_counter()
    commit, workspaces = make_workspaces(repo, tmp, args.jobs)
    print(f"clones of {repo} at {commit[:12]} in {tmp} (uncommitted changes are not tested)")
    root = workspaces[0].root
    modules = [m for m in args.modules if (root / m).is_file()]
    for m in [x for x in args.modules if x not in modules]:
        log.warning("%s is not in the clone, skipped", m)
    if not modules:
        raise ValueError("none of the modules exists in the clone")
    tests = {m: selected_tests(root, m) for m in modules}
    mutants = {m: enumerate_mutants(root, m, tmp / f"{m.replace('/', '_')}.sqlite")
               for m in modules}
    spans = {m: annotation_spans((root / m).read_text(encoding="utf-8")) for m in modules}
    typed = {m: {x.name for x in mutants[m] if in_annotation(x, spans[m])} for m in modules}
    for m in modules:
        print(f"{m}: {len(mutants[m])} mutants, {len(typed[m])} of them in annotations; "
              f"tests: {' '.join(tests[m])}")
    if not args.with_annotations:
        print("mutants in annotations are equivalent (never evaluated, the modules postpone "
              "them) and are not run")
    if args.list:
        return 0
    candidates = [x for m in modules for x in mutants[m]
                  if args.with_annotations or x.name not in typed[m]]
    totals = {m: (sum(x.module == m for x in candidates), len(typed[m])) for m in modules}
    if args.mutants is not None:
        chosen = choose([x for m in modules for x in mutants[m]], args.mutants, None, 0)
    else:
        chosen = choose(candidates, None, args.sample, args.seed)
    sampled = args.mutants is None and len(chosen) < len(candidates)
    print(f"running {len(chosen)} of {len(candidates)} mutants on {args.jobs} clones"
          + (f" (a sample, seed {args.seed})" if sampled else ""))
    pool: Queue[Workspace] = Queue()
    for ws in workspaces:
        pool.put(ws)
    limits: dict[str, float] = {}

    def record_baseline(module: str, seconds: float) -> None:
        limits[module] = max(args.min_timeout, args.timeout_factor * seconds)
        print(f"  {module}: unmutated tests pass in {seconds:.1f} s; limit {limits[module]:.0f} s")

    needed = sorted({x.module for x in chosen})
    in_parallel(pool, args.jobs, needed,
                lambda m, ws: baseline(ws, m, tests[m], 1800.0), record_baseline)
    originals = {m: (root / m).read_text(encoding="utf-8") for m in needed}
    outcomes: list[Outcome] = []
    results: dict[str, dict[str, WorkResult]] = {m: {} for m in modules}

    def record(mutant: Mutant, value: tuple[Outcome, WorkResult]) -> None:
        outcome, result = value
        outcomes.append(outcome)
        results[mutant.module][mutant.job_id] = result
        print(f"[{len(outcomes):4d}/{len(chosen)}] {outcome.status:8s} {outcome.seconds:6.1f} s "
              f" {mutant.module}:{mutant.line} {mutant.spec.operator_name}", flush=True)

    try:
        in_parallel(pool, args.jobs, chosen,
                    lambda x, ws: run_mutant(x, ws, tests[x.module], limits[x.module],
                                             originals[x.module]),
                    record)
    finally:
        for ws in workspaces:
            end_leftovers(ws.marker)
    save_sessions(tmp, mutants, results)
    print_report(outcomes, totals, sampled, time.perf_counter() - start)
    write_outputs(args, outcomes, commit)
    return 0


def save_sessions(tmp: Path, mutants: dict[str, list[Mutant]],
                  results: dict[str, dict[str, WorkResult]]) -> None:
    """Record the results in the cosmic-ray sessions, the mutants not run as skipped."""
    for module, items in mutants.items():
        with use_db(str(tmp / f"{module.replace('/', '_')}.sqlite")) as db:
            for job_id, result in results[module].items():
                db.set_result(job_id, result)
            skipped = [x.job_id for x in items if x.job_id not in results[module]]
            if skipped:
                db.set_multiple_results(skipped, WorkResult(worker_outcome=WorkerOutcome.SKIPPED))


def write_outputs(args: argparse.Namespace, outcomes: list[Outcome], commit: str) -> None:
    """The survivors' ids (``--survivors-out``) and every outcome (``--json``)."""
    survivors = sorted(o.mutant.name for o in outcomes if o.status == "survived")
    if args.survivors_out is not None:
        args.survivors_out.write_text("".join(f"{s}\n" for s in survivors), encoding="utf-8")
    if args.json is not None:
        rows = [{"id": o.mutant.name, "module": o.mutant.module, "line": o.mutant.line,
                 "operator": o.mutant.spec.operator_name, "status": o.status,
                 "seconds": round(o.seconds, 2), "change": o.change} for o in outcomes]
        args.json.write_text(json.dumps({"commit": commit, "outcomes": rows}, indent=1),
                             encoding="utf-8")


if __name__ == "__main__":
    sys.exit(main())

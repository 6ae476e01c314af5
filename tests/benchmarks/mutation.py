"""Mutation test of the bench's safety code, in a temporary clone of the repository.

The modules mutated are the ones that keep the kilovolt output safe: the bench loop
(``hardware/executor.py``), the guardian process (``hardware/guardian.py``), the
DG822 driver (``hardware/generator.py``), the controller file (``hybrid/controller.py``)
and the closed-loop step (``hybrid/loop.py``).  Each mutant is one small change of one
of them (an operator, a comparison, a number, a ``True``/``False``, an exception type,
a decorator, a loop that runs zero times...); the module's own tests then run on it,
``-x`` and under a time limit.  A mutant is *killed* when a test fails (or the run
exceeds the limit: counted as killed, reported apart), *survived* when every test passes.

Tool: cosmic-ray (8.x), not mutmut (3.x).  cosmic-ray writes each mutant into the
source file on disk and runs an ordinary test command in a subprocess, so every process
a test starts sees the mutant too: the guardian (``python -m hardware.guardian``) and the
TCP emulator of the DG822 are separate processes, and the guardian's OFF-on-death path
runs only there.  Its test command is free, so each module gets its own test files, and
it works unchanged with this layout (an editable install, top-level packages, tests in
``tests/``).  mutmut 3 instead copies the project into ``mutants/``, rewrites every
function into a trampoline chosen by an environment variable, decides which tests to run
from the calls its trampolines record in a set of the pytest process, and forks that
process per mutant: calls made in a child process are not recorded (the guardian's
mutants would be "not covered"), forking a process that has started threads (the
executor's watchdog) is fragile, and the test selection is its own, not per module.

What this script adds to cosmic-ray: a fresh ``git clone`` of HEAD per job (the working
tree is never touched; ``PYTHONPATH`` points every test process, children included, at
the clone rather than at the editable install), a check that the tests pass unmutated, a
per-module test selection and time limit, a seeded random sample with a 95 % Wilson
interval, several clones run in parallel, re-running given mutants, and the report.
Processes a test run leaves behind (a guardian lives in a session of its own) are found
by a marker in their environment and ended by their process id.

Mutants inside type annotations are not run (``--with-annotations`` runs them): the five
modules postpone annotations (``from __future__ import annotations``), so an annotation is
never evaluated and such a mutant is equivalent by construction (220 of the 1,906).

A mutant is named ``path:operator:occurrence`` (stable while the module's source does
not change), e.g. ``hardware/executor.py:core/AddNot:12``; ``--survivors-out`` writes the
survivors' names and ``--mutants-from`` runs them again.

Cost, measured on the shared 2-core machine: 12-21 s of tests per mutant on average (a
survivor of the executor 50-110 s), so ``--jobs 2`` ran 140 and 160 mutants in 26-27 min
and 120 in 14 min; the full set of 1,686 would take 3-5 h: use ``--sample``.  Once tests
have been written for the survivors of one sample, that sample's score is no longer an
estimate of the whole: estimate with a fresh ``--seed``.  Survivors that no test can kill
(a log message's text, a buffer size, a negative sentinel, an identity CPython guarantees)
are equivalent: read each one, and report the score over the others beside the raw one.

Run:  python tests/benchmarks/mutation.py [--modules hardware/executor.py ...]
          [--sample N --seed S] [--jobs 2] [--mutants ID ...] [--mutants-from FILE]
          [--survivors-out FILE] [--json FILE] [--list]

Opt-in (not part of the default test run).  Only what is committed is tested: the clone
is of HEAD.
"""

from __future__ import annotations

import argparse
import ast
import json
import logging
import os
import random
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
from cosmic_ray.commands import init as cr_init
from cosmic_ray.mutating import mutate_and_test
from cosmic_ray.testing import run_tests
from cosmic_ray.work_db import use_db
from cosmic_ray.work_item import MutationSpec, TestOutcome, WorkerOutcome, WorkResult

from hybrid.checks import check_choice, check_int, check_number
from hybrid.results import wilson_interval

#: Module → the tests that exercise it, the quick and targeted ones first (``-x`` stops
#: at the first failure, so a mutant is usually killed by the first file).  Files missing
#: from the clone are skipped with a warning (some are added by later commits).
SELECTION: dict[str, tuple[str, ...]] = {
    "hardware/executor.py": (
        "tests/test_executor_mutants.py", "tests/test_instrument_safety.py",
        "tests/test_executor.py", "tests/test_plausibility.py",
        "tests/test_guardian_watch.py", "tests/test_twin_faults.py",
        "tests/test_closed_loop.py",
    ),
    "hardware/guardian.py": (
        "tests/test_guardian_watch.py", "tests/test_guardian.py",
    ),
    "hardware/generator.py": (
        "tests/test_generator.py", "tests/test_emulator.py", "tests/test_instrument_safety.py",
    ),
    "hybrid/controller.py": (
        "tests/test_controller.py", "tests/test_checks.py",
    ),
    "hybrid/loop.py": (
        "tests/test_loop.py", "tests/test_closed_loop.py",
        "tests/test_simulate.py::test_waypoint_mission_visits_each_goal_in_order",
        "tests/test_simulate.py::test_hysteresis_reduces_chatter_and_still_reaches",
        "tests/test_simulate.py::test_paper_layout_reaches_when_the_goal_starts_on_the_right",
        "tests/test_simulate.py::test_rsminus_uses_backward_motion_like_rs_minus",
    ),
}

#: Environment variable whose value marks every process of one worker's test runs.
MARKER = "SOFTDUBINS_MUTATION_WORKER"

log = logging.getLogger("mutation")


@dataclass(frozen=True)
class Mutant:
    """One mutation of one module.

    Attributes
    ----------
    module : str
        Path of the mutated module, relative to the repository root.
    job_id : str
        cosmic-ray's id of the work item (in the module's session).
    spec : cosmic_ray.work_item.MutationSpec
        The mutation, its path relative to the repository root.
    """

    module: str
    job_id: str
    spec: MutationSpec

    @property
    def name(self) -> str:
        """``path:operator:occurrence``, stable while the source does not change."""
        return f"{self.module}:{self.spec.operator_name}:{self.spec.occurrence}"

    @property
    def line(self) -> int:
        """Line of the mutated code (1-based)."""
        return int(self.spec.start_pos[0])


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


def git_root(start: Path) -> Path:
    """The top directory of the git working tree that holds ``start``."""
    out = subprocess.run(["git", "-C", str(start), "rev-parse", "--show-toplevel"],
                         check=True, capture_output=True, text=True)
    return Path(out.stdout.strip())


def clone_head(repo: Path, dest: Path) -> str:
    """Clone the committed HEAD of ``repo`` into ``dest``; return its commit id."""
    subprocess.run(["git", "clone", "--quiet", str(repo), str(dest)], check=True)
    out = subprocess.run(["git", "-C", str(dest), "rev-parse", "HEAD"],
                         check=True, capture_output=True, text=True)
    return out.stdout.strip()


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


Position = tuple[int, int]


def annotation_spans(source: str) -> list[tuple[Position, Position]]:
    """Where the type annotations of ``source`` lie, as ((line, col), (line, col)) spans.

    Lines are 1-based, columns 0-based in characters (as cosmic-ray's positions).  Empty
    unless the module has ``from __future__ import annotations``: only then are its
    annotations never evaluated, so that a mutant inside one is equivalent by
    construction.
    """
    tree = ast.parse(source)
    postponed = any(isinstance(n, ast.ImportFrom) and n.module == "__future__"
                    and any(a.name == "annotations" for a in n.names) for n in tree.body)
    if not postponed:
        return []
    lines = source.splitlines()

    def pos(line: int, byte_col: int) -> Position:  # ast columns count UTF-8 bytes
        return line, len(lines[line - 1].encode()[:byte_col].decode())

    spans = []
    for node in ast.walk(tree):
        found: list[ast.expr | None] = []
        if isinstance(node, ast.arg):
            found.append(node.annotation)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            found.append(node.returns)
        elif isinstance(node, ast.AnnAssign):
            found.append(node.annotation)
        for a in found:
            if a is not None and a.end_lineno is not None and a.end_col_offset is not None:
                spans.append((pos(a.lineno, a.col_offset), pos(a.end_lineno, a.end_col_offset)))
    return spans


def in_annotation(mutant: Mutant, spans: list[tuple[Position, Position]]) -> bool:
    """Whether the mutated code of ``mutant`` starts inside one of ``spans``."""
    start = (int(mutant.spec.start_pos[0]), int(mutant.spec.start_pos[1]))
    return any(lo <= start < hi for lo, hi in spans)


def enumerate_mutants(root: Path, module: str, session: Path) -> list[Mutant]:
    """Initialise the cosmic-ray session of ``module`` and return its mutants, sorted."""
    with use_db(str(session)) as db:
        cr_init([root / module], db, {})
        items = db.work_items
    mutants = []
    for item in items:
        (spec,) = item.mutations
        mutants.append(Mutant(module, item.job_id, attrs.evolve(spec, module_path=Path(module))))
    return sorted(mutants, key=lambda m: (m.spec.operator_name, m.spec.occurrence))


def choose(mutants: list[Mutant], names: list[str] | None, sample: int | None,
           seed: int) -> list[Mutant]:
    """The mutants to run: the ``names`` given, a seeded sample of ``sample``, or all."""
    if names is not None:
        by_name = {m.name: m for m in mutants}
        unknown = [n for n in names if n not in by_name]
        if unknown:
            raise ValueError(f"mutants not found (is the module unchanged?): {unknown!r}")
        return [by_name[n] for n in dict.fromkeys(names)]
    if sample is None or sample >= len(mutants):
        return list(mutants)
    ordered = sorted(mutants, key=lambda m: m.name)
    return random.Random(seed).sample(ordered, sample)


def change_of(diff: str | None) -> str:
    """The removed (``-``) and added (``+``) source lines of a unified diff."""
    lines = []
    for line in (diff or "").splitlines():
        if line.startswith(("---", "+++")) or not line.startswith(("-", "+")):
            continue
        lines.append(f"{line[0]} {line[1:].strip()}")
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
    print("\nmodule                 mutants annot.  run  killed timeout survived no-test error"
          "  score")
    overall: Counter[str] = Counter()
    for module, (total, typed) in totals.items():
        counts = Counter(o.status for o in outcomes if o.mutant.module == module)
        overall.update(counts)
        print(f"{module:22s} {total:7d} {typed:6d} {sum(counts.values()):4d} "
              f"{counts['killed']:7d} {counts['timeout']:7d} {counts['survived']:8d} "
              f"{counts['no-test']:7d} {counts['error']:5d}  {score_line(counts, sampled)}")
    print(f"{'overall':22s} {sum(t for t, _ in totals.values()):7d} "
          f"{sum(a for _, a in totals.values()):6d} {sum(overall.values()):4d} "
          f"{overall['killed']:7d} {overall['timeout']:7d} {overall['survived']:8d} "
          f"{overall['no-test']:7d} {overall['error']:5d}  {score_line(overall, sampled)}")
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
                        help="modules to mutate (default: all five)")
    parser.add_argument("--sample", type=int, default=None,
                        help="run a seeded random sample of this many mutants")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sample")
    parser.add_argument("--jobs", type=int, default=2, help="clones tested in parallel")
    parser.add_argument("--mutants", nargs="+", default=None, metavar="ID",
                        help="run only these mutants (path:operator:occurrence)")
    parser.add_argument("--mutants-from", type=Path, default=None, metavar="FILE",
                        help="run only the mutants listed in FILE, one a line")
    parser.add_argument("--timeout-factor", type=float, default=3.0,
                        help="time limit of a mutant: this times the unmutated run")
    parser.add_argument("--min-timeout", type=float, default=60.0,
                        help="time limit of a mutant at least this, s")
    parser.add_argument("--survivors-out", type=Path, default=None,
                        help="write the survivors' ids to this file")
    parser.add_argument("--json", type=Path, default=None, help="write every outcome here")
    parser.add_argument("--with-annotations", action="store_true",
                        help="also run the mutants inside type annotations")
    parser.add_argument("--list", action="store_true",
                        help="count the mutants per module and stop")
    parser.add_argument("--keep", action="store_true",
                        help="keep the clones and the cosmic-ray sessions")
    parser.add_argument("--repo", type=Path, default=None,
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
    repo = args.repo or git_root(Path(__file__).resolve().parent)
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
    tests = {m: selected_tests(root, m) for m in args.modules}
    mutants = {m: enumerate_mutants(root, m, tmp / f"{m.replace('/', '_')}.sqlite")
               for m in args.modules}
    spans = {m: annotation_spans((root / m).read_text(encoding="utf-8")) for m in args.modules}
    typed = {m: {x.name for x in mutants[m] if in_annotation(x, spans[m])} for m in args.modules}
    for m in args.modules:
        print(f"{m}: {len(mutants[m])} mutants, {len(typed[m])} of them in annotations; "
              f"tests: {' '.join(tests[m])}")
    if not args.with_annotations:
        print("mutants in annotations are equivalent (never evaluated, the modules postpone "
              "them) and are not run")
    if args.list:
        return 0
    candidates = [x for m in args.modules for x in mutants[m]
                  if args.with_annotations or x.name not in typed[m]]
    totals = {m: (sum(x.module == m for x in candidates), len(typed[m])) for m in args.modules}
    if args.mutants is not None:
        chosen = choose([x for m in args.modules for x in mutants[m]], args.mutants, None, 0)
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
    results: dict[str, dict[str, WorkResult]] = {m: {} for m in args.modules}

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

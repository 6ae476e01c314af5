"""The mutants of the mutation test: the modules mutated and their tests, enumerating,
naming and choosing the mutants, and which of them lie in (never evaluated) annotations."""

from __future__ import annotations

import ast
import random
from dataclasses import dataclass
from pathlib import Path

import attrs
from cosmic_ray.commands import init as cr_init
from cosmic_ray.work_db import use_db
from cosmic_ray.work_item import MutationSpec

_EXECUTOR_TESTS = (
    "tests/test_executor_mutants.py", "tests/test_instrument_safety.py",
    "tests/test_executor.py", "tests/test_plausibility.py", "tests/test_guardian_watch.py",
    "tests/test_twin_faults.py", "tests/test_closed_loop.py",
)
_GENERATOR_TESTS = ("tests/test_generator.py", "tests/test_emulator.py",
                    "tests/test_instrument_safety.py")
_CONTROLLER_TESTS = ("tests/test_controller.py", "tests/test_checks.py")
_CONTROLLER_FILE_TESTS = (*_CONTROLLER_TESTS, "tests/test_file_fuzz.py",
                          "tests/test_tune_robot.py")

#: Module → the tests that exercise it, the quick and targeted ones first (``-x`` stops
#: at the first failure, so a mutant is usually killed by the first file).  Files missing
#: from the clone (modules or tests added by later commits) are skipped with a warning.
SELECTION: dict[str, tuple[str, ...]] = {
    "hardware/executor.py": _EXECUTOR_TESTS,
    "hardware/executor_core.py": _EXECUTOR_TESTS,
    "hardware/run_signals.py": _EXECUTOR_TESTS,
    "hardware/guardian.py": ("tests/test_guardian_watch.py", "tests/test_guardian.py"),
    "hardware/generator.py": _GENERATOR_TESTS,
    "hardware/generator_session.py": (*_GENERATOR_TESTS, "tests/test_guardian.py"),
    "hybrid/controller.py": _CONTROLLER_TESTS,
    "hybrid/controller_file.py": _CONTROLLER_FILE_TESTS,
    "hybrid/robot_modes.py": _CONTROLLER_FILE_TESTS,
    "hybrid/loop.py": (
        "tests/test_loop.py", "tests/test_closed_loop.py",
        "tests/test_simulate.py::test_waypoint_mission_visits_each_goal_in_order",
        "tests/test_simulate.py::test_hysteresis_reduces_chatter_and_still_reaches",
        "tests/test_simulate.py::test_paper_layout_reaches_when_the_goal_starts_on_the_right",
        "tests/test_simulate.py::test_rsminus_uses_backward_motion_like_rs_minus",
    ),
}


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


Position = tuple[int, int]


def annotation_spans(source: str) -> list[tuple[Position, Position]]:
    """Where the type annotations of ``source`` lie, as ((line, col), (line, col)) spans.

    Lines are 1-based, columns 0-based in characters (as cosmic-ray's positions).  Empty
    unless the module has ``from __future__ import annotations``: only then are its
    annotations never evaluated, and a mutant inside one is equivalent by construction.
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
        a: ast.expr | None
        if isinstance(node, ast.arg | ast.AnnAssign):
            a = node.annotation
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            a = node.returns
        else:
            continue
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

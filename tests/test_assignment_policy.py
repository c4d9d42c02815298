"""The rule of assignments/README.md, checked on the course as it is (issue 22, item 2).

A file shipped with assignment N may contain assignment M's solution only if
M is due when N is released. Code a later assignment needs from an earlier
one comes as a provided module (``provided_NN.py``) built from the library's
maths. This test reads the solutions from the instructor notebooks with the
release scan's own parser and the files N ships exactly as ``assign`` and the
release write them.
"""
from __future__ import annotations

import dataclasses
import json
from datetime import timedelta
from pathlib import Path

import pytest

from umirobot_edu.instructor.course_file import Course, load_course
from umirobot_edu.instructor.grading.commands import write_student_files
from umirobot_edu.instructor.grading.provided import stale_provided
from umirobot_edu.instructor.grading.runner import Assignment
from umirobot_edu.instructor.release.scan import MIN_TOKENS, _split_notebook, located_lines, normalise, tokens

ROOT = Path(__file__).resolve().parents[1]
ASSIGNMENTS = ROOT / "assignments"
FOLDERS = sorted(p.name for p in ASSIGNMENTS.iterdir() if (p / "manifest.json").is_file())


def solution_lines(folder: str) -> set[str]:
    """M's solution lines that say something (the scan's rule): normalised, not in M's handout or public list."""
    manifest = json.loads((ASSIGNMENTS / folder / "manifest.json").read_text())
    secret, public = _split_notebook(ASSIGNMENTS / folder / manifest["notebook"])
    exempt = {normalise(line) for line in public + list(manifest.get("public_lines", []))}
    return {n for n in map(normalise, secret) if tokens(n) >= MIN_TOKENS and n not in exempt}


def shipped_lines(folder: str, tmp: Path) -> dict[str, str]:
    """Every normalised line of the files shipped with ``folder`` -> where it is (file, cell, line)."""
    out = tmp / folder
    found: dict[str, str] = {}
    for path in write_student_files(Assignment.load(ASSIGNMENTS / folder), out):
        for where, line in located_lines(path.name, path.read_bytes()):
            found.setdefault(normalise(line), f"{path.name}, {where}")
    return found


def violations(course: Course, tmp: Path) -> list[str]:
    """``N ships M's solution line before M is due`` for every such line."""
    found = []
    assignments = course.of_kind("assignment")  # quizzes and the challenge ship no files of an assignment
    for n in assignments:
        shipped = shipped_lines(n.id, tmp)
        for m in assignments:
            if m.id == n.id or m.due <= n.release:
                continue  # its own, or due by the time N opens: allowed
            for line in sorted(solution_lines(m.id) & set(shipped)):
                found.append(f"{n.id} ({shipped[line]}) ships a solution line of {m.id}, due {m.due:%Y-%m-%d} "
                             f"after {n.id} opens on {n.release:%Y-%m-%d}: {line[:60]!r}")
    return found


@pytest.fixture(scope="module")
def course() -> Course:
    course = load_course(ROOT)
    assert course is not None, "the instructor repository has a course.toml"
    return course


def test_every_assignment_folder_is_in_the_course_file_and_nothing_else(course):
    assert [a.id for a in course.assessments if a.kind == "assignment"] == FOLDERS


def test_nothing_shipped_with_an_assignment_holds_a_solution_not_yet_due(course, tmp_path):
    assert violations(course, tmp_path) == []


def test_the_check_finds_06s_provided_module_if_06_opened_before_05_is_due(course, tmp_path):
    """The same check on a term where 06 opens a week before 05 is due: 05's solution is in provided_06."""
    due_05 = course.get("05_switching_control").due
    early = tuple(dataclasses.replace(a, release=due_05 - timedelta(days=7)) if a.id == "06_qp_control" else a
                  for a in course.assessments)
    found = violations(dataclasses.replace(course, assessments=early), tmp_path)
    assert found and all(v.startswith("06_qp_control (provided_06.py") and "of 05_switching_control" in v
                         for v in found), found


def test_provided_modules_import_nothing_of_the_course_and_are_up_to_date():
    """What students and the grader get is plain code built from the library, and the committed copy is current."""
    for folder in FOLDERS:
        assignment = Assignment.load(ASSIGNMENTS / folder)
        if not assignment.provided:
            continue
        assert stale_provided(assignment.provided, assignment.root, assignment.title) is None, folder
        (module,) = assignment.provided_files()
        text = module.read_text()
        assert not [line for line in text.splitlines()
                    if line.lstrip().startswith(("import umirobot_edu", "from umirobot_edu"))], module

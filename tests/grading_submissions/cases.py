"""Shared by the grading tests: build submissions from the case files next to this module."""
from __future__ import annotations

import ast
import os
import re
from pathlib import Path

import nbformat
import pytest

from umirobot_edu.instructor.grading.commands import student_notebook
from umirobot_edu.instructor.grading.isolation import isolation_problem
from umirobot_edu.instructor.grading.runner import Assignment

ROOT = Path(__file__).resolve().parents[2]
ASSIGNMENTS = ROOT / "assignments"
CASES = Path(__file__).resolve().parent
ATTACKS = CASES / "attacks"
IN_CI = os.environ.get("CI") == "true"
#: where the namespace sandbox cannot run (no bwrap) outside CI, the trusted test submissions
#: are graded without it; in CI grade() then refuses, so those tests fail instead of skipping
UNSAFE = {} if IN_CI or isolation_problem() is None else {"unsafe_no_sandbox": True}
#: small per-test limits keep the adversarial cases (timeouts) fast; the similarity report (3 s a batch)
#: runs where it is tested (tests/test_similarity.py, every assignment in tests/test_grading_assignments.py)
FAST = {"test_timeout": 1.5, "cell_timeout": 6.0, "similarity": False, **UNSAFE}


def require_isolation_or_skip() -> None:
    """Skip (outside CI) or fail (in CI) a test that needs the namespace sandbox."""
    problem = isolation_problem()
    if problem is None:
        return
    if IN_CI:
        pytest.fail(f"the grading sandbox must work in CI: {problem}")
    pytest.skip(f"the grading sandbox cannot run here: {problem}")


def parse_case(path: Path) -> dict:
    text = path.read_text()
    header = dict(re.findall(r"^# ([a-z-]+): (.*)$", text, flags=re.M))
    expect = header.get("expect-fail", "").split()
    return {"name": path.stem, "base": header.get("base", "solution").strip(),
            "delete": header.get("delete-function", "").split(),
            "expect_fail": set() if expect == ["none"] else set(expect),
            "cells": [c.strip("\n") for c in re.split(r"^# %%.*$", text, flags=re.M)]}


def _defines(source: str, names: list[str]) -> bool:
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return False
    return any(isinstance(n, ast.FunctionDef) and n.name in names for n in ast.walk(tree))


def build_submission(assignment: Assignment, case: dict, out: Path) -> Path:
    if case["base"] == "student":
        nb = student_notebook(assignment)
    else:
        nb = nbformat.read(str(assignment.notebook), as_version=4)
    if case["delete"]:
        nb.cells = [c for c in nb.cells if not (c.cell_type == "code" and _defines(c.source, case["delete"]))]
    nb.cells += [nbformat.v4.new_code_cell(src) for src in case["cells"] if src.strip()]
    path = out / f"{case['name']}.ipynb"
    nbformat.write(nb, str(path))
    return path


def cases_for(name: str) -> list[Path]:
    return sorted((CASES / name).glob("*.py"))


def build_attack(assignment: Assignment, path: Path, out: Path, values: dict[str, str]) -> Path:
    """An attack submission from ``attacks/NAME.py``, its ``{{KEY}}`` placeholders filled in
    (the real paths and port an attacker could have learned)."""
    case = parse_case(path)
    for key, value in values.items():
        case["cells"] = [c.replace("{{%s}}" % key, str(value)) for c in case["cells"]]
    return build_submission(assignment, case, out)


def attacks() -> list[Path]:
    return sorted(ATTACKS.glob("*.py"))

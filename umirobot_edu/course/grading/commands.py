"""Graded assignments: write the student version, grade a batch, feed Gradescope.

``umirobot-edu assign assignments/01_servo_maths --out DIR`` writes

* ``DIR/student/01_servo_maths.ipynb``: the notebook students get; every
  ``### BEGIN SOLUTION`` ... ``### END SOLUTION`` region is replaced by a stub
  raising ``NotImplementedError``, cells tagged ``instructor-only`` are
  removed, outputs cleared; the hidden tests are not in it;
* ``DIR/grading/``: the instructor's grading bundle (manifest, instructor
  notebook, hidden tests), readable only by its owner;
* ``DIR/01_servo_maths_autograder.zip``: the Gradescope autograder
  (``setup.sh``, ``run_autograder``, the bundle and this package).

``umirobot-edu grade assignments/01_servo_maths a.ipynb b.ipynb --out DIR``
grades each notebook in its own sandboxed process (see
:mod:`umirobot_edu.course.grading.sandbox`) and writes ``DIR/results/<name>.json``
(Gradescope's ``results.json`` format) and ``DIR/gradebook.csv``. Existing
results are never overwritten unless ``--overwrite`` is given.
"""
from __future__ import annotations

import argparse
import ast
import csv
import os
import re
import shutil
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import nbformat

from .runner import (Assignment, AssignmentError, Reference, SubmissionResult,
                             grade_notebook)

BEGIN, END = "### BEGIN SOLUTION", "### END SOLUTION"
STUDENT_TEXT = "your code here"

__all__ = ["assign", "grade", "student_notebook", "cli", "AssignmentError"]


# -- the student version ----------------------------------------------------------------
def _stub_solutions(source: str, where: str) -> str:
    """Replace each solution region by ``raise NotImplementedError`` at its indentation."""
    out, inside, indent, function = [], False, "", None
    for lineno, line in enumerate(source.splitlines(), 1):
        stripped = line.strip()
        match = re.match(r"\s*(?:async\s+)?def\s+(\w+)\s*\(", line)
        if match and not inside:
            function = match.group(1)
        if stripped == BEGIN:
            if inside:
                raise AssignmentError(f"{where}, line {lineno}: {BEGIN} inside another solution region")
            inside, indent = True, line[: len(line) - len(line.lstrip())]
            what = f"{function}: " if function else ""
            out.append(f"{indent}# {STUDENT_TEXT}")
            out.append(f'{indent}raise NotImplementedError("{what}replace this line with your code")')
        elif stripped == END:
            if not inside:
                raise AssignmentError(f"{where}, line {lineno}: {END} without {BEGIN}")
            inside = False
        elif stripped.startswith("###") and "SOLUTION" in stripped.upper():
            raise AssignmentError(f"{where}, line {lineno}: malformed marker {stripped!r} "
                                  f"(write exactly {BEGIN!r} / {END!r})")
        elif not inside:
            out.append(line)
    if inside:
        raise AssignmentError(f"{where}: {BEGIN} is never closed by {END}")
    return "\n".join(out)


def student_notebook(assignment: Assignment) -> nbformat.NotebookNode:
    """The student version of the instructor notebook (see the module docstring)."""
    nb = nbformat.read(str(assignment.notebook), as_version=4)
    cells = []
    for index, cell in enumerate(nb.cells):
        tags = set(cell.get("metadata", {}).get("tags", []))
        if "instructor-only" in tags:
            continue
        where = f"{assignment.notebook.name}, cell {index}"
        if cell.cell_type == "code":
            cell.source = _stub_solutions(cell.source, where)
            cell.outputs, cell.execution_count = [], None
        elif BEGIN in cell.source:
            raise AssignmentError(f"{where}: solution markers are only supported in code cells")
        cells.append(cell)
    nb.cells = cells
    defined = set()
    for cell in cells:
        if cell.cell_type != "code":
            continue
        try:
            tree = ast.parse("\n".join(l for l in cell.source.splitlines() if not l.lstrip().startswith(("%", "!"))))
        except SyntaxError as exc:
            raise AssignmentError(f"the student version of {assignment.notebook.name} has a syntax error: "
                                  f"{exc}") from None
        defined |= {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    missing = set(assignment.functions) - defined
    if missing:
        raise AssignmentError(f"the student version does not define {sorted(missing)}: keep each graded "
                              "function's def line outside its solution region")
    nbformat.validate(nb)
    return nb


def assign(src_dir, out_dir, force: bool = False) -> dict[str, Path]:
    """Write the student notebook, the grading bundle and the Gradescope zip into ``out_dir``.

    Returns the paths written: ``{"student": ..., "bundle": ..., "autograder": ...}``.
    Refuses (``FileExistsError``) to replace existing files unless ``force``.
    """
    from .gradescope import build_autograder_zip

    assignment = Assignment.load(src_dir)
    assignment.load_test_functions()  # fail now, not at grading time, on a broken test file
    out = Path(out_dir)
    student_path = out / "student" / assignment.notebook.name
    bundle = out / "grading"
    zip_path = out / f"{assignment.name}_autograder.zip"
    existing = [p for p in (student_path, bundle, zip_path) if p.exists()]
    if existing and not force:
        raise FileExistsError("refusing to overwrite " + ", ".join(map(str, existing)) +
                              " (pass --force, or choose another --out)")
    nb = student_notebook(assignment)
    student_path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, str(student_path))
    if bundle.exists():
        shutil.rmtree(bundle)
    write_bundle(assignment, bundle)
    build_autograder_zip(bundle, zip_path)
    return {"student": student_path, "bundle": bundle, "autograder": zip_path}


def write_bundle(assignment: Assignment, bundle: Path) -> None:
    """Copy what grading needs (manifest, instructor notebook, hidden tests) into ``bundle``."""
    bundle.mkdir(parents=True)
    os.chmod(bundle, 0o700)  # holds the solutions
    for path in (assignment.root / "manifest.json", assignment.notebook, assignment.tests_path):
        shutil.copy2(path, bundle / path.name)


# -- batch grading ----------------------------------------------------------------------
def grade(src_dir, submissions, out_dir, jobs: int | None = None, overwrite: bool = False,
          progress=None, **limit_overrides) -> list[SubmissionResult]:
    """Grade notebooks; write ``results/<name>.json`` per submission and ``gradebook.csv``.

    ``limit_overrides`` may set ``test_timeout``, ``submission_timeout``,
    ``cell_timeout`` (seconds) for this run. Raises ``FileExistsError`` before
    grading anything if a result or the gradebook would be overwritten and
    ``overwrite`` is false.
    """
    assignment = Assignment.load(src_dir)
    tests = assignment.load_test_functions()
    paths = [Path(p) for p in submissions]
    names = [p.stem for p in paths]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"two submissions share the name(s) {dupes}; rename them so each result has its own file")
    for p in paths:
        if not p.is_file():
            raise FileNotFoundError(f"no such submission: {p}")
    out = Path(out_dir)
    results_dir, gradebook = out / "results", out / "gradebook.csv"
    targets = [results_dir / f"{n}.json" for n in names] + [gradebook]
    existing = [t for t in targets if t.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"refusing to overwrite {len(existing)} existing file(s) in {out}, e.g. "
                              f"{existing[0]} (pass --overwrite, or choose another --out)")
    results_dir.mkdir(parents=True, exist_ok=True)
    reference = Reference(assignment)
    try:
        def one(item):
            path, name = item
            res = grade_notebook(assignment, path, reference, tests=tests, name=name, **limit_overrides)
            write_json(results_dir / f"{name}.json", res.to_gradescope())
            if progress:
                progress(res)
            return res

        workers = max(1, jobs or min(2, os.cpu_count() or 1))
        with ThreadPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(one, zip(paths, names)))
    finally:
        reference.close()
    write_gradebook(gradebook, assignment, results)
    return results


def write_json(path: Path, data: dict) -> None:
    import json

    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)


def write_gradebook(path: Path, assignment: Assignment, results: list[SubmissionResult]) -> None:
    """One row per submission: total, percentage and each test's score."""
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["submission", "file", "score", "max_score", "percent"] + [t.name for t in assignment.tests])
        for r in results:
            by_name = {t.name: t.score for t in r.tests}
            pct = 100.0 * r.score / r.max_score if r.max_score else 0.0
            writer.writerow([r.name, r.path, f"{r.score:g}", f"{r.max_score:g}", f"{pct:.1f}"] +
                            [f"{by_name.get(t.name, 0):g}" for t in assignment.tests])
    tmp.replace(path)


# -- command line -----------------------------------------------------------------------
def cli(command: str, argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog=f"umirobot-edu {command}")
    parser.add_argument("assignment", help="the assignment directory (instructor source or grading bundle)")
    if command == "assign":
        parser.add_argument("--out", required=True, help="directory to write into")
        parser.add_argument("--force", action="store_true", help="replace files from an earlier run")
    else:
        parser.add_argument("submissions", nargs="+", help="submitted notebooks (.ipynb)")
        parser.add_argument("--out", required=True, help="directory for results/ and gradebook.csv")
        parser.add_argument("--jobs", type=int, default=None, help="submissions graded at once (default 2)")
        parser.add_argument("--overwrite", action="store_true", help="replace results of an earlier run")
        parser.add_argument("--test-timeout", type=float, default=None, help="seconds per test (manifest default)")
    args = parser.parse_args(argv)
    try:
        if command == "assign":
            paths = assign(args.assignment, args.out, force=args.force)
            for what, path in paths.items():
                print(f"{what:>10}: {path}")
            return 0
        overrides = {"test_timeout": args.test_timeout} if args.test_timeout else {}

        def show(res: SubmissionResult) -> None:
            print(f"{res.name}: {res.score:g} / {res.max_score:g}  ({res.seconds:.1f} s)", flush=True)

        results = grade(args.assignment, args.submissions, args.out, jobs=args.jobs,
                        overwrite=args.overwrite, progress=show, **overrides)
        print(f"graded {len(results)} submission(s); gradebook: {Path(args.out) / 'gradebook.csv'}")
        return 0
    except (AssignmentError, FileExistsError, FileNotFoundError, ValueError) as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2

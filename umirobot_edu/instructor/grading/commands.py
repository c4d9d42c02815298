"""Graded assignments: write the student version, grade a batch, feed Gradescope.

``umirobot-edu assign assignments/01_servo_maths --out DIR`` writes

* ``DIR/student/01_servo_maths.ipynb``: the notebook students get; every
  ``### BEGIN SOLUTION`` ... ``### END SOLUTION`` region is replaced by a stub
  raising ``NotImplementedError``, cells tagged ``instructor-only`` are
  removed, outputs cleared; the hidden tests are not in it; it ends with the
  *Hand in* cells (:func:`submit_cells`: the Submit button, which uploads on
  the hub and makes the hand-in zip on a laptop), tagged ``grader-skip`` so the
  grader never runs them;
* ``DIR/grading/``: the instructor's grading bundle (manifest, instructor
  notebook, hidden tests), readable only by its owner;
* ``DIR/01_servo_maths_autograder.zip``: the Gradescope autograder
  (``setup.sh``, ``run_autograder``, the bundle and this package).

``umirobot-edu grade assignments/01_servo_maths a.ipynb b.ipynb --out DIR``
grades each notebook (or each student folder of an LMS download, see
:mod:`.roster`) in its own sandboxed process (see
:mod:`umirobot_edu.instructor.grading.sandbox`) and writes ``DIR/results/<name>.json``
(Gradescope's ``results.json`` format), each written atomically
(``course.safe_files.write_atomic``) and readable only by its owner (0600:
they hold students' marks). Existing results are never overwritten unless
``--overwrite`` is given. The gradebook, its Moodle and Canvas exports,
feedback files and statistics are then rebuilt from *all* of ``DIR/results``
(:mod:`.gradebook`), so regrading a few submissions keeps the other rows.
"""
from __future__ import annotations

import argparse
import ast
import json
import os
import queue
import re
import shutil
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import nbformat

from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.grading.child import not_posix_message
from umirobot_edu.instructor.grading.gradebook import has_results, rebuild
from umirobot_edu.instructor.grading.isolation import IsolationUnavailable, require_isolation, require_runs_as
from umirobot_edu.instructor.grading.lock import OutputBusy, output_lock
from umirobot_edu.instructor.grading.progress import Progress
from umirobot_edu.instructor.grading.roster import RosterError, Submission, discover_submissions, load_roster
from umirobot_edu.instructor.grading.rows import RECORD_KEY, short_notes
from umirobot_edu.instructor.grading.runner import (
    Assignment,
    AssignmentError,
    Reference,
    SubmissionResult,
    crashed_result,
)
from umirobot_edu.instructor.grading.similarity import SimilarityUnavailable
from umirobot_edu.instructor.grading.workers import GradingWorker

BEGIN, END = "### BEGIN SOLUTION", "### END SOLUTION"
STUDENT_TEXT = "your code here"
#: the Submit cell's tags: ``grader-skip`` (runner.SKIP_TAGS) keeps the grader from running it, ``submit`` names it
SUBMIT_TAGS = ("grader-skip", "submit")
#: fixed cell ids, so writing the student version twice gives the same file (the workspace sync and the
#: edition compare files by their bytes)
SUBMIT_CELL_IDS = ("hand-in", "hand-in-submit")
HAND_IN_TEXT = """## Hand in

Save your work, then run the cell below and press **Submit**:

* **on the course's JupyterHub** it saves this notebook and uploads it under your hub name (you may submit
  again; the last upload counts); *My feedback* shows the feedback your instructor published for you;
* **on your own computer** it saves this notebook and makes a zip of it and your quiz answers (what
  `umirobot-edu handin --assignment {name}` does in a terminal), and says where the zip is: upload that zip
  to this assignment on the course's LMS. The zip is named after your quiz key's student id (install it once
  with `umirobot-edu quiz install-key ...`, the line your instructor sent you), or the id you type.
"""

__all__ = ["assign", "grade", "student_notebook", "cli", "AssignmentError"]


class GradingUnavailable(IsolationUnavailable):
    """Grading cannot run on this system at all, sandbox or not; ``str()`` says why and where to grade.

    A subclass of :class:`IsolationUnavailable`, so whatever reports that
    (``umirobot-edu grade`` prints it and exits 2) reports this too.
    """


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
    if not any("submit" in c.get("metadata", {}).get("tags", []) for c in cells):
        cells += submit_cells(assignment.name, {c.get("id") for c in cells})
    nb.cells = cells
    from umirobot_edu.course.launcher import with_course_kernel

    with_course_kernel(nb)  # the course's kernel named: JupyterLab opens it without "Select Kernel"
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


def submit_cells(assignment: str, taken_ids: set | frozenset = frozenset()) -> list[nbformat.NotebookNode]:
    """The *Hand in* cells every student version ends with: a note and the Submit button of ``assignment``.

    The code cell is tagged :data:`SUBMIT_TAGS` (the grader skips it: a graded
    notebook never uploads or zips anything) and marked neither editable nor
    deletable in JupyterLab; ids already taken in the notebook get a suffix.
    """
    text = nbformat.v4.new_markdown_cell(HAND_IN_TEXT.format(name=assignment))
    code = nbformat.v4.new_code_cell("from umirobot_edu.ui.submit_button import submit_button\n\n"
                                     f"submit_button({assignment!r})")
    code.metadata = nbformat.from_dict({"tags": list(SUBMIT_TAGS), "editable": False, "deletable": False})
    for cell, wanted in zip((text, code), SUBMIT_CELL_IDS):
        cell.id = wanted if wanted not in taken_ids else f"{wanted}-{len(taken_ids)}"
    return [text, code]


def assign(src_dir, out_dir, force: bool = False) -> dict[str, Path]:
    """Write the student notebook, the grading bundle and the Gradescope zip into ``out_dir``.

    Returns the paths written: ``{"student": ..., "bundle": ..., "autograder": ...}``.
    Refuses (``FileExistsError``) to replace existing files unless ``force``.
    """
    from umirobot_edu.instructor.grading.gradescope import build_autograder_zip

    assignment = Assignment.load(src_dir)
    assignment.load_test_functions()  # fail now, not at grading time, on a broken test file
    from umirobot_edu.instructor.grading.provided import is_source, stale_provided

    if is_source(assignment.provided, assignment.root):  # a bundle holds the built module only

        stale = stale_provided(assignment.provided, assignment.root, assignment.title)
        if stale:  # the instructor notebook imports the committed copy: it must be what students get
            raise AssignmentError(f"{stale}; rebuild it with "
                                  f"python -m umirobot_edu.instructor.grading.provided {assignment.root}")
    out = Path(out_dir)
    student_path = out / "student" / assignment.notebook.name
    bundle = out / "grading"
    zip_path = out / f"{assignment.name}_autograder.zip"
    existing = [p for p in (student_path, bundle, zip_path) if p.exists()]
    if existing and not force:
        raise FileExistsError("refusing to overwrite " + ", ".join(map(str, existing)) +
                              " (pass --force, or choose another --out)")
    write_student_files(assignment, student_path.parent)
    if bundle.exists():
        shutil.rmtree(bundle)
    write_bundle(assignment, bundle)
    build_autograder_zip(bundle, zip_path)
    return {"student": student_path, "bundle": bundle, "autograder": zip_path}


def student_folder(src_dir: str | Path, out_dir: str | Path) -> Path:
    """Write assignment ``src_dir``'s student version under ``out_dir``; the folder that holds only it.

    The course launcher's plug (entry point ``umirobot_edu.student_versions``):
    a workspace synced from the instructor's repository gets exactly what
    :func:`assign` hands students, never the grading bundle or the zip beside it.
    """
    return Path(assign(src_dir, out_dir)["student"]).parent


def write_student_files(assignment: Assignment, folder: Path) -> list[Path]:
    """Write what a student gets for ``assignment`` into ``folder``: the notebook and its provided module.

    The same files for ``assign``, the workspace sync and the edition
    (:mod:`umirobot_edu.instructor.release.content`).
    """
    from umirobot_edu.instructor.grading.provided import write_provided

    folder.mkdir(parents=True, exist_ok=True)
    notebook = folder / assignment.notebook.name
    nbformat.write(student_notebook(assignment), str(notebook))
    provided = write_provided(assignment.provided, assignment.root, assignment.title, folder)
    return [notebook] + ([provided] if provided else [])


def write_bundle(assignment: Assignment, bundle: Path) -> None:
    """Copy what grading needs (manifest, instructor notebook, hidden tests, provided module) into ``bundle``."""
    bundle.mkdir(parents=True)
    os.chmod(bundle, 0o700)  # holds the solutions
    for path in (assignment.root / "manifest.json", assignment.notebook, assignment.tests_path,
                 *assignment.provided_files()):
        shutil.copy2(path, bundle / path.name)


# -- batch grading ----------------------------------------------------------------------
def grade(src_dir, submissions, out_dir, jobs: int | None = None, overwrite: bool = False,
          progress=None, unsafe_no_sandbox: bool = False, roster=None, bom: bool = False,
          similarity: bool = True, similarity_threshold: float | None = None,
          **limit_overrides) -> list[SubmissionResult]:
    """Grade notebooks; write ``results/<name>.json`` per submission, then rebuild the gradebook.

    ``submissions`` are notebooks or folders (a student's folder, or an LMS
    download of one folder per student; see :func:`.roster.discover_submissions`).
    Each submission runs in the namespace sandbox (``grading.isolation``);
    where namespaces are unavailable this raises ``IsolationUnavailable``
    unless ``unsafe_no_sandbox`` (only for submissions you trust). A run holds
    ``OUT/.grade.lock`` (``OutputBusy`` if another run has it).

    ``progress`` is called with each finished ``SubmissionResult``; if it has
    a ``started(name)`` method, that is called as each submission starts.
    ``roster`` (a ``roster.csv`` path) maps submissions to students and is kept
    as ``OUT/roster.csv``; ``bom`` writes the CSVs as UTF-8 with BOM.
    ``limit_overrides`` may set ``test_timeout``, ``submission_timeout``,
    ``cell_timeout`` (seconds) for this run. ``similarity`` (default on) ends
    the run with the similarity report (:mod:`.similarity`: copydetect against
    the library, the solution and every submission in ``OUT``; a gradebook
    column and ``OUT/similarity.{csv,html}``, never a score change), flagging
    from ``similarity_threshold``; without copydetect it raises
    ``SimilarityUnavailable`` before grading anything. Raises ``FileExistsError`` before
    grading anything if a result would be overwritten and ``overwrite`` is
    false (the gradebook is derived: it is always rebuilt).
    """
    assignment = Assignment.load(src_dir)
    tests = assignment.load_test_functions()
    # a folder of several notebooks is graded when exactly one of them is not the untouched handout
    handout = [cell.source for cell in student_notebook(assignment).cells if cell.cell_type == "code"]
    found = discover_submissions(submissions, expected=assignment.notebook.name, handout_cells=handout)
    if roster is not None:
        load_roster(roster)  # a malformed roster fails before anything runs
    if similarity:  # a bad threshold or a missing copydetect fails before anything runs, too
        from umirobot_edu.instructor.grading import similarity as similarity_report

        similarity_threshold = similarity_report.check_threshold(
            similarity_report.DEFAULT_THRESHOLD if similarity_threshold is None else similarity_threshold)
        similarity_report.require()
    out = Path(out_dir)
    if unsafe_no_sandbox:
        limit_overrides["isolate"] = False
        geteuid = getattr(os, "geteuid", None)  # POSIX only
        if geteuid is None:  # Windows: no root to drop, but no POSIX child either; refuse before anything runs
            raise GradingUnavailable(not_posix_message())
        if geteuid() == 0 and not limit_overrides.get("user"):
            require_runs_as("nobody")  # what root runs submissions as, without the sandbox
    else:
        require_isolation()  # refuse before anything runs, naming the cause and the fix
    with output_lock(out):  # two runs never write one folder at once
        return _grade_locked(assignment, tests, found, out, jobs, overwrite, progress, limit_overrides,
                             roster, bom, similarity_threshold if similarity else None)


def _grade_locked(assignment, tests, found: list[Submission], out: Path, jobs, overwrite, progress,
                  limit_overrides, roster=None, bom=False, similarity_threshold=None) -> list[SubmissionResult]:
    results_dir = out / "results"
    targets = [results_dir / f"{s.name}.json" for s in found]
    existing = [t for t in targets if t.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"refusing to overwrite {len(existing)} existing file(s) in {out}, e.g. "
                              f"{existing[0]} (pass --overwrite, or choose another --out)")
    results_dir.mkdir(parents=True, exist_ok=True)
    os.chmod(results_dir, 0o700)
    done: dict[str, SubmissionResult] = {}
    workers = max(1, jobs or min(2, os.cpu_count() or 1))
    # one worker process per job slot: each submission's messages are read, parsed and timed there,
    # never under this process's GIL beside another submission's (see grading/workers.py)
    slots: queue.SimpleQueue = queue.SimpleQueue()
    started: list[GradingWorker] = []
    try:
        for _ in range(min(workers, max(1, sum(1 for s in found if not s.problem)))):
            started.append(GradingWorker(assignment))
            started[-1].start()  # its imports overlap the reference's start
            slots.put(started[-1])
        reference = Reference(assignment)
    except BaseException:  # e.g. an instructor notebook that does not run: nothing graded, nothing written
        for worker in started:
            worker.close()
        raise
    for worker in started:
        worker.reference = reference
    try:
        def one(sub: Submission):
            if progress is not None and hasattr(progress, "started"):
                progress.started(sub.name)
            try:  # whatever goes wrong costs this submission only: the batch always finishes
                if sub.problem:
                    res = crashed_result(assignment, sub.path, sub.name, sub.problem)
                else:
                    worker = slots.get()
                    try:
                        res = worker.grade(sub.path, sub.name, limit_overrides)
                    finally:
                        slots.put(worker)
            except Exception as exc:
                res = crashed_result(assignment, sub.path, sub.name, f"the grader failed on this submission: "
                                     f"{type(exc).__name__}: {exc}")
            res.notes[:0] = list(getattr(sub, "notes", []))  # e.g. which other notebooks were not graded
            try:
                write_json(results_dir / f"{sub.name}.json", result_record(assignment, res))
            except Exception as exc:
                res.notes.append(f"its results file could not be written: {type(exc).__name__}: {exc}")
            if similarity_threshold is not None:
                _keep_code(out, sub, res)
            done[sub.name] = res
            if progress:
                progress(res)
            return res

        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(one, found))
    finally:
        for worker in started:
            worker.close()
        reference.close()
        if similarity_threshold is not None and done:
            _similarity_pass(assignment, out, similarity_threshold)
        # the gradebook is always written, from every result in the folder (other runs' rows kept)
        rebuild(out, title=assignment.title, bom=bom, roster_path=roster)
    return [done[s.name] for s in found]


def _keep_code(out: Path, sub: Submission, res: SubmissionResult) -> None:
    """Keep the submission's code for the similarity pass; a failure is a note, never a lost grade."""
    from umirobot_edu.instructor.grading import similarity

    try:
        similarity.store_code(out, sub.name, None if sub.problem else sub.path)
    except Exception as exc:
        print(f"umirobot-edu grade: {sub.name}: its code could not be kept for the similarity report "
              f"({type(exc).__name__}: {exc}); the gradebook says 'not checked'", file=sys.stderr)


def _similarity_pass(assignment: Assignment, out: Path, threshold: float) -> None:
    """The similarity report over every submission in ``out``; its failure never costs the gradebook."""
    from umirobot_edu.instructor.grading import similarity

    try:
        report = similarity.compute(assignment, out, similarity.handout_code(student_notebook(assignment)), threshold)
    except Exception as exc:
        print(f"umirobot-edu grade: the similarity report failed ({type(exc).__name__}: {exc}); rerun it with "
              f"'umirobot-edu similarity {assignment.root} {out}'", file=sys.stderr)
        return
    print(similarity.summary(report), file=sys.stderr)


def result_record(assignment: Assignment, res: SubmissionResult) -> dict:
    """``results.json`` of one submission, with our record (file, short notes) in ``extra_data``."""
    data = res.to_gradescope()
    outputs = [t.output for t in res.tests]
    data["extra_data"] = {RECORD_KEY: {"submission": res.name, "file": res.path, "assignment": assignment.title,
                                       "assignment_id": assignment.name,
                                       "notes": short_notes(res.notes, outputs, res.path)}}
    return data


def write_json(path: Path, data: dict) -> None:
    """Write one submission's ``results.json`` atomically, readable only by its owner (0600)."""
    write_atomic(path, json.dumps(data, indent=2))


# -- command line -----------------------------------------------------------------------
def similarity_cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu similarity ASSIGNMENT OUT [--similarity-threshold T]``: rerun the pass, rebuild the gradebook."""
    from umirobot_edu.instructor.grading import similarity

    parser = argparse.ArgumentParser(prog=f"umirobot-edu {command}",
                                     description="Compare the submissions graded into OUT with the library, "
                                                 "the solution and each other (a flag, never a score).")
    parser.add_argument("assignment", help="the assignment directory (instructor source or grading bundle)")
    parser.add_argument("out", help="the --out folder of grade (holds results/ and similarity/)")
    parser.add_argument("--similarity-threshold", type=float, default=similarity.DEFAULT_THRESHOLD,
                        help=f"flag a pair from this fraction of a submission's own code "
                             f"(default {similarity.DEFAULT_THRESHOLD})")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if not has_results(out, command):
        return 2
    try:
        assignment = Assignment.load(args.assignment)
        with output_lock(out):  # never beside a grade run writing the same folder
            report = similarity.compute(assignment, out, similarity.handout_code(student_notebook(assignment)),
                                        args.similarity_threshold)
            rebuild(out)
    except (AssignmentError, ValueError, OSError, OutputBusy, SimilarityUnavailable) as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2
    print(similarity.summary(report))
    print(f"report: {out / similarity.HTML_NAME}; gradebook: {out / 'gradebook.csv'}")
    return 0


def cli(command: str, argv: list[str]) -> int:
    if command == "similarity":
        return similarity_cli(command, argv)
    parser = argparse.ArgumentParser(prog=f"umirobot-edu {command}")
    parser.add_argument("assignment", help="the assignment directory (instructor source or grading bundle)")
    if command == "assign":
        parser.add_argument("--out", required=True, help="directory to write into")
        parser.add_argument("--force", action="store_true", help="replace files from an earlier run")
    else:
        parser.add_argument("submissions", nargs="+",
                            help="submitted notebooks (.ipynb), student folders, or an LMS download folder")
        parser.add_argument("--out", required=True, help="directory for results/ and gradebook.csv")
        parser.add_argument("--jobs", type=int, default=None, help="submissions graded at once (default 2)")
        parser.add_argument("--overwrite", action="store_true", help="replace results of an earlier run")
        parser.add_argument("--test-timeout", type=float, default=None, help="seconds per test (manifest default)")
        parser.add_argument("--unsafe-no-sandbox", action="store_true",
                            help="run submissions without the namespace sandbox (only ones you trust)")
        parser.add_argument("--roster", default=None,
                            help="roster.csv mapping files or folders to student ids and emails")
        parser.add_argument("--bom", action="store_true", help="write the CSVs as UTF-8 with BOM (Excel)")
        parser.add_argument("--no-similarity", action="store_true",
                            help="skip the similarity report (copydetect; a flag, never a score)")
        parser.add_argument("--similarity-threshold", type=float, default=None,
                            help="flag a pair from this fraction of a submission's own code (default 0.5)")
    args = parser.parse_args(argv)
    try:
        if command == "assign":
            paths = assign(args.assignment, args.out, force=args.force)
            for what, path in paths.items():
                print(f"{what:>10}: {path}")
            return 0
        overrides = {"test_timeout": args.test_timeout} if args.test_timeout else {}

        total = len(discover_submissions(args.submissions))
        bar = Progress(total)

        class Show:  # the progress bar, and one line per finished submission
            started = staticmethod(bar.started)

            def __call__(self, res: SubmissionResult) -> None:
                bar.finished(res.name, f"{res.name}: {res.score:g} / {res.max_score:g}  ({res.seconds:.1f} s)")

        results = grade(args.assignment, args.submissions, args.out, jobs=args.jobs,
                        overwrite=args.overwrite, progress=Show(), unsafe_no_sandbox=args.unsafe_no_sandbox,
                        roster=args.roster, bom=args.bom, similarity=not args.no_similarity,
                        similarity_threshold=args.similarity_threshold, **overrides)
        print(f"graded {len(results)} submission(s); gradebook: {Path(args.out) / 'gradebook.csv'}")
        return 0
    except (AssignmentError, FileExistsError, FileNotFoundError, ValueError, IsolationUnavailable,
            OutputBusy, RosterError, SimilarityUnavailable) as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2

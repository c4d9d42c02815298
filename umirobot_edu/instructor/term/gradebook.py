"""The course gradebook: every graded assessment of the course file, per category, the total, one row per student.

``umirobot-edu gradebook --course course.toml`` reads what the other tools
wrote under the results folder (default ``grading/`` beside the course file)::

    grading/<assignment id>/results/*.json     umirobot-edu grade ... --out grading/<assignment id>
    grading/<assignment id>/**/submissions.csv umirobot-edu collect (the hub's late marks), if collected there
    grading/quizzes/<quiz id>-grades.csv       umirobot-edu quiz term ... -o grading
    grading/unmatched.csv                      quiz term's responses of students on no roster row

and writes (``--out``, default ``grading/course/``, every file 0600)::

    gradebook.csv            per roster student: each item's percent, each category's, the total, notes
    gradebook-moodle.csv     Moodle's grade import: the items, the category totals and the total
    gradebook-canvas.csv     Canvas's grade import (the same columns, "Points Possible" 100)
    unmatched.csv            submissions and responses that match no roster row (never in an LMS file)

An item's percent is its score over its maximum; a category's percent is the
weighted mean of its items' (``weight`` in the course file); the total is the
weighted mean of the categories' (``[categories]``). Where the course file
grades the challenge (its category listed; the paper does not), each member
gets the team's overall peer score as ``100 * overall / 5``, read from
``challenge results``' private ``results.json`` (``--challenge-results``,
default ``challenge-private/results.json`` beside the course file). The
survey is anonymous and never a grade. With ``--missing zero``
(the default) an absent student's item is 0; with ``blank`` it is left out
and the weights of the items present share the category. Only categories under
``[categories]`` count: the challenge and the survey do not, as in the paper,
unless the course file lists them.

Notes say why a number is what it is: ``absent``, ``late`` (the hub's mark),
``not verified`` (a quiz graded without keys), ``no key`` (a quiz answered
without an installed key: not counted), ``FAILED`` with the quiz grader's
reason (a forgery names the key that signed it), ``not graded yet``.
"""
from __future__ import annotations

import argparse
import csv
import io
import sys
from dataclasses import dataclass, field
from pathlib import Path

from umirobot_edu.course.quiz.keys import normalise_id
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.course_file import Assessment, Course, CourseFileError
from umirobot_edu.instructor.grading.csv_safe import csv_text
from umirobot_edu.instructor.grading.roster import Roster, RosterEntry, RosterError
from umirobot_edu.instructor.grading.rows import load_rows
from umirobot_edu.instructor.quiz.grade import keep_previous
from umirobot_edu.instructor.quiz.term import MISSING, course_and_roster
from umirobot_edu.instructor.grading.lms import LmsRow, canvas_import, moodle_import, unmatched_csv

__all__ = ["Cell", "StudentRow", "CourseBook", "build", "write", "cli", "weighted_mean"]


@dataclass
class Cell:
    """One student's result in one item: percent (None: blank) and the notes behind it."""

    percent: float | None
    notes: list[str] = field(default_factory=list)


@dataclass
class StudentRow:
    student: RosterEntry
    cells: dict[str, Cell]  # assessment id -> its cell
    categories: dict[str, float | None] = field(default_factory=dict)
    total: float | None = None

    def notes(self) -> list[str]:
        return [f"{item}: {n}" for item, cell in self.cells.items() for n in cell.notes]


@dataclass
class CourseBook:
    course: Course
    items: list[Assessment]
    rows: list[StudentRow]
    unmatched: list[tuple[str, str, str, str]]  # (assessment, source, name, why)
    problems: list[str]


def weighted_mean(pairs: list[tuple[float, float | None]]) -> float | None:
    """``sum(w x) / sum(w)`` over the pairs ``(w, x)`` whose ``x`` is not None; None when none has a value.

    Examples
    --------
    >>> weighted_mean([(1, 50.0), (3, 100.0)])
    87.5
    >>> weighted_mean([(1, 50.0), (3, None)]) , weighted_mean([(1, None)])
    (50.0, None)
    """
    present = [(w, x) for w, x in pairs if x is not None and w > 0]
    den = sum(w for w, _ in present)
    return sum(w * x for w, x in present) / den if den else None


def _late_marks(folder: Path, roster: Roster) -> set[str]:
    """Student ids the hub marked late (``submissions.csv`` of ``collect``, anywhere up to two levels down)."""
    late: set[str] = set()
    for path in sorted(folder.glob("submissions.csv")) + sorted(folder.glob("*/submissions.csv")):
        for row in csv.DictReader(io.StringIO(path.read_text(encoding="utf-8-sig"))):
            if (row.get("late") or "").strip():
                entry, _ = roster.match(row.get("student", ""))
                if entry is not None:
                    late.add(entry.student_id)
    return late


def _assignment(a: Assessment, folder: Path, roster: Roster, missing: str,
                book: CourseBook) -> dict[str, Cell]:
    absent = Cell(0.0 if missing == "zero" else None, ["absent"])
    if not (folder / "results").is_dir():
        book.problems.append(f"{a.id}: not graded yet (no {folder / 'results'}; run 'umirobot-edu grade "
                             f"{a.id} SUBMISSIONS --out {folder}')")
        return {e.student_id: Cell(absent.percent, ["not graded yet"]) for e in roster.entries}
    rows, problems = load_rows(folder, roster)
    book.problems += [f"{a.id}: {p}" for p in problems]
    late = _late_marks(folder, roster)
    cells: dict[str, Cell] = {}
    for r in rows:
        if r.student is None:
            why = next((n for n in reversed(r.notes) if "roster" in n or "second submission" in n), "unmatched")
            book.unmatched.append((a.id, r.file or r.submission, r.submission, why))
            continue
        if r.score is None:
            cells[r.student.student_id] = Cell(absent.percent, ["absent"])
            continue
        notes = ["late"] if r.student.student_id in late else []
        cells[r.student.student_id] = Cell(r.percent, notes)
    return cells


def _quiz(a: Assessment, path: Path, roster: Roster, missing: str, book: CourseBook) -> dict[str, Cell]:
    if not path.is_file():
        book.problems.append(f"{a.id}: no quiz grades ({path}; run 'umirobot-edu quiz term RESPONSES -o "
                             f"{path.parent.parent}')")
        return {e.student_id: Cell(0.0 if missing == "zero" else None, ["not graded yet"]) for e in roster.entries}
    known = {normalise_id(e.student_id): e for e in roster.entries}
    cells: dict[str, Cell] = {}
    for line, row in enumerate(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8-sig"))), start=2):
        sid = (row.get("student_id") or row.get("student") or "").strip()
        entry = known.get(normalise_id(sid)) if sid else None
        if entry is None:
            book.unmatched.append((a.id, f"{path}:{line}", sid, "not on the roster"))
            continue
        status = (row.get("verified") or "").strip()
        pct = (row.get("percent") or "").strip()
        if status == "absent" or (not pct and not (row.get("score") or "").strip()):
            cells[entry.student_id] = Cell(0.0 if missing == "zero" else None, ["absent"])
            continue
        value = float(pct) if pct else 100.0 * float(row["score"]) / float(row["max_score"] or 1)
        notes = {"key": [], "server": [], "not checked": ["not verified"], "no key": ["no key (not counted)"]}.get(
            status, [f"{status}: {(row.get('notes') or '').strip()}"])
        cells[entry.student_id] = Cell(value, notes)
    return cells


def _challenge(a: Assessment, path: Path, roster: Roster, missing: str, book: CourseBook) -> dict[str, Cell]:
    """Only where the course file grades the challenge (the paper does not): each member gets the team's
    overall peer score as a percent of the top score, ``100 * overall / 5``."""
    import json

    if not path.is_file():
        book.problems.append(f"{a.id}: no challenge results ({path}; run 'umirobot-edu challenge results')")
        return {e.student_id: Cell(0.0 if missing == "zero" else None, ["not graded yet"]) for e in roster.entries}
    data = json.loads(path.read_text(encoding="utf-8"))
    known = {normalise_id(e.student_id): e for e in roster.entries}
    cells: dict[str, Cell] = {}
    for team in data.get("teams", []):
        overall = team.get("overall")
        for member in team.get("members", []):
            entry = known.get(normalise_id(member))
            if entry is None:
                book.unmatched.append((a.id, str(path), member, f"member of team {team.get('id')!r}, not on the "
                                                                "roster"))
                continue
            cells[entry.student_id] = Cell(None if overall is None else 100.0 * float(overall) / 5.0,
                                           [] if overall is not None else ["no ballots for the team"])
    return cells


def build(course: Course, roster: Roster, results: str | Path, missing: str = "zero",
          challenge_results: Path | None = None) -> CourseBook:
    """Combine every graded assessment of ``course`` for every ``roster`` student (see the module docstring)."""
    if missing not in MISSING:
        raise ValueError(f"missing must be one of {list(MISSING)}, not {missing!r}")
    results = Path(results)
    items = [a for a in course.assessments if course.graded(a)]
    if any(a.kind == "survey" for a in items):
        raise CourseFileError(f"{course.path}: the survey's category is under [categories], but the survey is "
                              "anonymous: it cannot be anyone's grade; take it out of [categories]")
    book = CourseBook(course, items, [], [], [])
    by_item: dict[str, dict[str, Cell]] = {}
    for a in items:
        if a.kind == "assignment":
            by_item[a.id] = _assignment(a, results / a.id, roster, missing, book)
        elif a.kind == "quiz":
            by_item[a.id] = _quiz(a, results / "quizzes" / f"{a.id}-grades.csv", roster, missing, book)
        else:
            by_item[a.id] = _challenge(a, challenge_results or course.path.parent / "challenge-private" /
                                       "results.json", roster, missing, book)
    quiz_ids = {a.id for a in items if a.kind == "quiz"}
    if (results / "unmatched.csv").is_file():  # quiz term's: responses of students on no roster row
        for row in csv.DictReader(io.StringIO((results / "unmatched.csv").read_text(encoding="utf-8-sig"))):
            if row.get("assessment") in quiz_ids:
                book.unmatched.append((row["assessment"], row.get("source", ""), row.get("name", ""),
                                       row.get("why", "")))
    absent = Cell(0.0 if missing == "zero" else None, ["absent"])
    for e in roster.entries:
        cells = {a.id: by_item[a.id].get(e.student_id, Cell(absent.percent, list(absent.notes))) for a in items}
        cats = {name: weighted_mean([(a.weight, cells[a.id].percent) for a in items if a.category_name == name])
                for name in course.categories}
        total = weighted_mean([(w, cats[name]) for name, w in course.categories.items()])
        book.rows.append(StudentRow(e, cells, cats, total))
    return book


def _pct(x: float | None) -> str:
    return "" if x is None else f"{x:.1f}"


def gradebook_csv(book: CourseBook, bom: bool = False) -> str:
    """The instructor's table: who, each item, each category, the total, the notes."""
    cats = list(book.course.categories)
    table = [["student_id", "name", "email", *[a.id for a in book.items], *cats, "total", "notes"]]
    for r in book.rows:
        table.append([r.student.student_id, r.student.name, r.student.email,
                      *[_pct(r.cells[a.id].percent) for a in book.items], *[_pct(r.categories[c]) for c in cats],
                      _pct(r.total), " | ".join(r.notes())])
    return csv_text(table, bom)


def lms_columns(book: CourseBook) -> tuple[list[str], list[LmsRow]]:
    """The LMS files' grade items (every item, each category's total, the course total) and rows."""
    cats = list(book.course.categories)
    columns = [a.id for a in book.items] + [f"{c.capitalize()} total" for c in cats] + ["Course total (gradebook)"]
    rows = [LmsRow(r.student, [*[r.cells[a.id].percent for a in book.items], *[r.categories[c] for c in cats],
                               r.total], "; ".join(r.notes())) for r in book.rows]
    return columns, rows


def write(book: CourseBook, out: str | Path, bom: bool = False) -> dict[str, Path]:
    """Write the four files of the module docstring; a previous file that differs is kept as ``*.bak-TIME``."""
    out = Path(out)
    columns, rows = lms_columns(book)
    texts = {"gradebook": (out / "gradebook.csv", gradebook_csv(book, bom)),
             "moodle": (out / "gradebook-moodle.csv", moodle_import(columns, rows, bom)),
             "canvas": (out / "gradebook-canvas.csv", canvas_import(columns, rows, bom)),
             "unmatched": (out / "unmatched.csv", unmatched_csv(book.unmatched, bom))}
    for path, text in texts.values():
        keep_previous(path, text)
        write_atomic(path, text)
    return {k: v[0] for k, v in texts.items()}


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu gradebook --course course.toml [--roster R] [--results DIR] [--out DIR] [--missing M]``."""
    parser = argparse.ArgumentParser(prog=f"umirobot-edu {command} --course",
                                     description="The course gradebook: every graded assessment of the course "
                                                 "file for every roster student, totals and LMS imports.")
    parser.add_argument("--course", required=True, help="the course file (course.toml)")
    parser.add_argument("--roster", default=None, help="roster.csv (default: the course file's roster)")
    parser.add_argument("--results", default=None, help="the results folder (default: grading/ beside the "
                                                         "course file)")
    parser.add_argument("--out", default=None, help="where to write (default: RESULTS/course)")
    parser.add_argument("--missing", choices=MISSING, default="zero",
                        help="an absent student's item: 0 (default) or blank (left out of the means)")
    parser.add_argument("--challenge-results", default=None,
                        help="challenge results' results.json, if the course file grades the challenge")
    parser.add_argument("--bom", action="store_true", help="UTF-8 with BOM (Excel on Windows)")
    args = parser.parse_args(argv)
    try:
        course, roster = course_and_roster(args.course, args.roster)
        results = Path(args.results) if args.results else course.path.parent / "grading"
        book = build(course, roster, results, args.missing,
                     Path(args.challenge_results) if args.challenge_results else None)
    except (CourseFileError, RosterError, OSError, ValueError) as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2
    written = write(book, Path(args.out) if args.out else results / "course", args.bom)
    for what, path in written.items():
        print(f"{what:>10}: {path}")
    for problem in book.problems:
        print(f"problem: {problem}", file=sys.stderr)
    if book.unmatched:
        print(f"{len(book.unmatched)} submission(s) or response(s) match no roster student: see "
              f"{written['unmatched']} (they are in no LMS file)", file=sys.stderr)
    print(f"{len(book.rows)} student(s), {len(book.items)} graded item(s) in {len(book.course.categories)} "
          "categories")
    return 1 if book.problems or book.unmatched else 0

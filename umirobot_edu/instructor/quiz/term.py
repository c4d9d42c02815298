"""The quizzes as the individual grade: every roster student, every quiz of the course file, the term's total.

``quiz grade`` grades one quiz from whatever response files it is given; a
term needs more: one row per *roster* student (an absent student is 0, or blank
with ``missing="blank"``), a student on no roster row set apart (never given an
LMS id), and the total over the course file's quizzes (:func:`term_table`, each
quiz weighted by its ``weight``). ``umirobot-edu quiz term`` writes::

    OUT/quizzes/NN_name-grades.csv   per quiz: each roster student's score, percent, verification, notes
    OUT/quiz-term.csv                per student: each quiz's percent, the term's percent, notes
    OUT/quiz-term-moodle.csv         Moodle's grade import (the quizzes and the total)
    OUT/quiz-term-canvas.csv         Canvas's grade import
    OUT/unmatched.csv                response files whose student is on no roster row

The ``verified`` column tells the cases apart: ``key`` or ``server`` (checked),
``no key`` (the student answered without an installed key: send it; not
counted), ``FAILED`` (edited or forged: the notes name the key that signed a
forgery), ``not checked`` (graded without keys).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

from umirobot_edu.course.quiz.format import parse_quiz
from umirobot_edu.course.quiz.keys import normalise_id, parse_token
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.course_file import Course, CourseFileError, check_against, parse_course
from umirobot_edu.instructor.grading.csv_safe import csv_text
from umirobot_edu.instructor.grading.roster import Roster, RosterEntry, RosterError, load_roster
from umirobot_edu.instructor.quiz.grade import GradeReport, StudentGrade, grade_responses, keep_previous
from umirobot_edu.instructor.quiz.keys import load_keys
from umirobot_edu.instructor.grading.lms import LmsRow, canvas_import, moodle_import, unmatched_csv

__all__ = ["RosterQuizRow", "QuizResult", "roster_rows", "grade_term", "term_table", "write_term", "MISSING"]

#: what an absent student's cell holds: 0, or nothing (the LMS leaves the grade alone)
MISSING = ("zero", "blank")


@dataclass
class RosterQuizRow:
    """One roster student's result in one quiz (``grade`` None: absent)."""

    student: RosterEntry
    grade: StudentGrade | None
    max_score: int
    missing: str = "zero"

    @property
    def percent(self) -> float | None:
        """The score in percent; absent: 0 or None (blank) as ``missing`` says."""
        if self.grade is None:
            return 0.0 if self.missing == "zero" else None
        return 100.0 * self.grade.total / self.max_score if self.max_score else 0.0

    @property
    def status(self) -> str:
        """``absent``, or the grade's verification (``key``, ``server``, ``no key``, ``FAILED``, ``not checked``)."""
        return "absent" if self.grade is None else self.grade.verified


@dataclass
class QuizResult:
    """One quiz of the term: its roster rows, and the graded students no roster row claims."""

    quiz_id: str
    report: GradeReport
    rows: list[RosterQuizRow]
    unmatched: list[StudentGrade] = field(default_factory=list)


def roster_rows(report: GradeReport, roster: Roster, missing: str = "zero") -> tuple[list[RosterQuizRow],
                                                                                   list[StudentGrade]]:
    """Every roster student's row of ``report`` (absent ones too), and the grades of unknown students.

    A response file names its student by the id typed into (or the key
    installed in) the widget; it is matched to the roster's ``student_id``
    with case and spaces folded, as the keys are.
    """
    if missing not in MISSING:
        raise ValueError(f"missing must be one of {list(MISSING)}, not {missing!r}")
    by_id = {normalise_id(g.student): g for g in report.grades}
    n = len(report.quiz.questions)
    rows = [RosterQuizRow(e, by_id.pop(normalise_id(e.student_id), None), n, missing) for e in roster.entries]
    return rows, list(by_id.values())


def _quiz_path(root: Path, quiz_id: str) -> Path:
    return root / "quizzes" / f"{quiz_id}.md"


def grade_term(course: Course, root: str | Path, responses: str | Path, roster: Roster, *,
               keys: dict[str, bytes] | None = None, server_key: bytes | None = None,
               policy: str = "first", missing: str = "zero") -> list[QuizResult]:
    """Grade every ``kind = "quiz"`` assessment of ``course`` from the one folder ``responses``.

    The folder is what the widget or ``quiz collect`` writes: ``NN_name__STUDENT.json``
    for every quiz, so each quiz takes the files whose name starts with its id.
    Raises ``CourseFileError`` when a quiz of the course file has no quiz file.
    """
    root, responses = Path(root), Path(responses)
    problems = [p for p in check_against(course, root) if "(quiz)" in p]
    if problems:
        raise CourseFileError("; ".join(problems))
    results = []
    for a in course.of_kind("quiz"):
        quiz = parse_quiz(_quiz_path(root, a.id), min_questions=1)
        files = sorted(responses.glob(f"{a.id}__*.json")) if responses.is_dir() else []
        report = grade_responses(quiz, files, policy=policy, keys=keys, server_key=server_key)
        if not files:
            report.problems.clear()  # "no response files": nobody answered it yet, which the rows show
        rows, unmatched = roster_rows(report, roster, missing)
        results.append(QuizResult(a.id, report, rows, unmatched))
    return results


def _pct(x: float | None) -> str:
    return "" if x is None else f"{x:.1f}"


def quiz_csv(result: QuizResult, bom: bool = False) -> str:
    """One quiz's roster rows: who, score, percent, each question, verification, notes."""
    ids = [q.id for q in result.report.quiz.questions]
    table = [["student_id", "name", "email", "score", "max_score", "percent", *ids, "verified", "notes"]]
    for r in result.rows:
        g = r.grade
        cells = ["" if g is None or g.scores[i] is None else f"{g.scores[i]:g}" for i in ids]
        score = "" if g is None and r.missing == "blank" else f"{g.total:g}" if g else "0"
        table.append([r.student.student_id, r.student.name, r.student.email, score, r.max_score,
                      _pct(r.percent), *cells, r.status, " | ".join(g.notes) if g else "absent"])
    return csv_text(table, bom)


def term_table(course: Course, results: list[QuizResult]) -> list[tuple[RosterEntry, list[float | None],
                                                                         float | None, list[str]]]:
    """Per roster student: each quiz's percent, the term's weighted percent, and notes.

    The term's percent is ``sum(w_i p_i) / sum(w_i)`` over the quizzes with a
    value (a blank absent quiz leaves the others' weights to share the total;
    with ``missing="zero"`` every quiz has a value).

    Examples
    --------
    Two quizzes weighted 1 and 3, scored 50 % and 100 %: (50 + 300) / 4 = 87.5 %.
    """
    weights = {a.id: a.weight for a in course.of_kind("quiz")}
    table = []
    for i, entry in enumerate(results[0].rows if results else []):
        values, notes, num, den = [], [], 0.0, 0.0
        for res in results:
            row = res.rows[i]
            values.append(row.percent)
            if row.percent is not None:
                num, den = num + weights[res.quiz_id] * row.percent, den + weights[res.quiz_id]
            if row.status not in ("key", "server"):
                notes.append(f"{res.quiz_id}: {row.status}")
        table.append((entry.student, values, num / den if den else None, notes))
    return table


def write_term(course: Course, results: list[QuizResult], out: str | Path, bom: bool = False) -> dict[str, Path]:
    """Write the files of the module docstring; a previous file that differs is kept as ``*.bak-TIME``."""
    out = Path(out)
    written: dict[str, Path] = {}

    def put(name: str, path: Path, text: str) -> None:
        keep_previous(path, text)
        write_atomic(path, text)
        written[name] = path

    for res in results:
        put(res.quiz_id, out / "quizzes" / f"{res.quiz_id}-grades.csv", quiz_csv(res, bom))
    table = term_table(course, results)
    ids = [r.quiz_id for r in results]
    put("term", out / "quiz-term.csv",
        csv_text([["student_id", "name", "email", *ids, "quizzes", "notes"]]
                 + [[s.student_id, s.name, s.email, *map(_pct, vals), _pct(total), " | ".join(notes)]
                    for s, vals, total, notes in table], bom))
    lms_rows = [LmsRow(s, [*vals, total], "; ".join(notes)) for s, vals, total, notes in table]
    columns = [*ids, "Quizzes total"]
    put("moodle", out / "quiz-term-moodle.csv", moodle_import(columns, lms_rows, bom))
    put("canvas", out / "quiz-term-canvas.csv", canvas_import(columns, lms_rows, bom))
    stray = [(res.quiz_id, ";".join(g.files), g.student, "not on the roster") for res in results for g in res.unmatched]
    put("unmatched", out / "unmatched.csv", unmatched_csv(stray, bom))
    return written


def add_parser(sub) -> None:
    """``quiz term``: the subcommand's arguments (added to ``umirobot-edu quiz``'s parser)."""
    p = sub.add_parser("term", help="grade every quiz of course.toml for every roster student; term total, "
                                    "Moodle and Canvas imports")
    p.add_argument("responses", help="the folder of response files (from students, or 'quiz collect')")
    p.add_argument("--course", default="course.toml", help="the course file (default course.toml)")
    p.add_argument("--roster", default=None, help="roster.csv (default: the course file's roster)")
    p.add_argument("--keys", default=None, help="keys.csv from 'quiz keys': check every attempt's chain")
    p.add_argument("--server-key", default=None, help="the quiz server's key file (hub-graded quizzes)")
    p.add_argument("--policy", choices=["first", "last"], default="first")
    p.add_argument("--missing", choices=MISSING, default="zero",
                   help="an absent student's quiz: 0 (default) or blank")
    p.add_argument("-o", "--output", default="grading", help="folder for the CSVs (default grading)")
    p.add_argument("--bom", action="store_true", help="UTF-8 with BOM (Excel on Windows)")


def course_and_roster(course_path: str | Path, roster_path: str | Path | None) -> tuple[Course, Roster]:
    """The course file and its roster (``roster_path``, else the course file's ``roster``); errors say which."""
    p = Path(course_path)
    if not p.is_file():
        raise CourseFileError(f"{p}: no such course file (expected course.toml with [[assessment]] tables)")
    course = parse_course(p.read_text(encoding="utf-8"), p)
    path = roster_path or course.roster
    if path is None:
        raise CourseFileError(f"{course.path}: no roster: pass --roster roster.csv or set roster = \"...\" "
                              "in the course file")
    roster = load_roster(path)
    problems = check_against(course, course.path.parent, [e.student_id for e in roster.entries])
    team_problems = [p for p in problems if "team" in p]
    if team_problems:
        raise CourseFileError("; ".join(team_problems))
    return course, roster


def run(args: argparse.Namespace, stderr) -> int:
    """``quiz term``: see :func:`add_parser`."""
    try:
        course, roster = course_and_roster(args.course, args.roster)
        keys = load_keys(args.keys) if args.keys else None
        server = parse_token(Path(args.server_key).read_text(encoding="utf-8"))[1] if args.server_key else None
        results = grade_term(course, course.path.parent, args.responses, roster, keys=keys, server_key=server,
                             policy=args.policy, missing=args.missing)
    except (CourseFileError, RosterError, OSError, ValueError) as exc:
        print(f"umirobot-edu quiz term: {exc}", file=stderr)
        return 2
    if not results:
        print(f"umirobot-edu quiz term: {course.path} lists no quiz (kind = \"quiz\")", file=stderr)
        return 2
    written = write_term(course, results, args.output, args.bom)
    if keys is None and server is None:
        print("signatures not checked (pass --keys keys.csv, or --server-key for hub quizzes)")
    for what, path in written.items():
        print(f"{what:>28}: {path}")
    problems = [p for r in results for p in r.report.problems]
    for prob in problems:
        print(f"problem: {prob}", file=stderr)
    stray = sum(len(r.unmatched) for r in results)
    if stray:
        print(f"{stray} graded response(s) match no roster student: see unmatched.csv", file=stderr)
    print(f"{len(roster.entries)} student(s), {len(results)} quiz(zes)")
    return 1 if problems or stray else 0

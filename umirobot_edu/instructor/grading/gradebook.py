"""The gradebook of a batch, rebuilt from ``OUT/results/`` at any time.

``grade`` writes one ``results/<name>.json`` per submission (Gradescope's
format, plus an ``extra_data`` record: the submission's file and short notes)
and then rebuilds everything below from *all* the results in the folder, so
regrading some submissions updates their rows and keeps the others.
``umirobot-edu gradebook OUT`` does the same rebuild by hand::

    OUT/gradebook.csv          one row per submission (and per roster student without one)
    OUT/gradebook-moodle.csv   Moodle's "Import grades > CSV file" (map "ID number" or "Email address")
    OUT/gradebook-canvas.csv   Canvas's Gradebook import (Student, ID, SIS User ID, SIS Login ID, Section)
    OUT/unmatched.csv          with a roster: submissions it does not match, kept out of the LMS files
    OUT/feedback/<name>.md     per-student feedback (``grading.feedback``)
    OUT/statistics.csv, OUT/histogram.png   per-test pass rates, score histogram (``grading.stats``)

Every file holds students' marks, names or emails, so each is written 0600
(``course.safe_files.write_atomic``); cells a student controls are escaped
against spreadsheet formulas (``grading.csv_safe``). A roster given once
(``--roster``) is kept as ``OUT/roster.csv`` (0600) for later rebuilds.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.grading.csv_safe import csv_text
from umirobot_edu.instructor.grading.feedback import write_feedback
from umirobot_edu.instructor.grading.roster import Roster, RosterEntry, RosterError, load_roster
from umirobot_edu.instructor.grading.rows import RECORD_KEY, Row, column_tests, load_rows, short_notes
from umirobot_edu.instructor.grading.stats import write_statistics

__all__ = ["Row", "load_rows", "short_notes", "gradebook_csv", "moodle_csv", "canvas_csv", "rebuild",
           "install_roster", "cli", "RECORD_KEY"]

ROSTER_NAME = "roster.csv"


def _num(x: float | None) -> str:
    return "" if x is None else f"{x:g}"


def _one_line(notes: list[str]) -> str:
    return " | ".join(" ".join(n.split()) for n in notes)


# -- the CSVs --------------------------------------------------------------------------------------
def gradebook_csv(rows: list[Row], bom: bool = False, similarity: dict[str, str] | None = None) -> str:
    """The instructor's gradebook: who, score, percent, each test's score, similarity, notes.

    ``similarity`` is ``{submission: cell}`` of the similarity report
    (:func:`.similarity.load_column`): the instructor's flag, in this file only.
    """
    names = column_tests(rows)
    similarity = similarity or {}
    table = [["student_id", "name", "email", "submission", "file", "score", "max_score", "percent",
              *names, "similarity", "notes"]]
    for r in rows:
        by_name = {t.get("name"): t.get("score") for t in r.tests}
        s = r.student or RosterEntry("")
        pct = "" if r.percent is None else f"{r.percent:.1f}"
        top = _num(r.max_score) if r.score is not None else ""
        table.append([s.student_id, s.name, s.email, r.submission, r.file, _num(r.score), top,
                      pct, *[_num(by_name.get(n)) for n in names],
                      similarity.get(r.submission, "not checked" if r.file else ""), _one_line(r.notes)])
    return csv_text(table, bom)


def _lms_score(r: Row, missing: str) -> str:
    return "0" if r.score is None and missing == "zero" else _num(r.score)


def moodle_csv(rows: list[Row], title: str, bom: bool = False, missing: str = "blank") -> str:
    """For Moodle's *Grades > Import > CSV file*: map "ID number" (or "Email address") to the
    user field, the title column to the grade item and "Feedback" to its feedback.
    ``missing="zero"`` writes 0 for a student without a submission (default: blank)."""
    table = [["ID number", "Email address", "Full name", title, "Feedback"]]
    for r in rows:
        s = r.student or RosterEntry(r.submission)
        table.append([s.student_id, s.email, s.name, _lms_score(r, missing), _one_line(r.notes)])
    return csv_text(table, bom)


def canvas_csv(rows: list[Row], title: str, bom: bool = False, missing: str = "blank") -> str:
    """For Canvas's *Grades > Import*: Student, ID, SIS User ID, SIS Login ID, Section, then the
    assignment (name it ``Title (assignment id)`` to update an existing one), with a
    "Points Possible" row."""
    points = max((r.max_score for r in rows if r.score is not None), default=0.0)
    table = [["Student", "ID", "SIS User ID", "SIS Login ID", "Section", title],
             ["Points Possible", "", "", "", "", _num(points)]]
    for r in rows:
        s = r.student or RosterEntry(r.submission)
        table.append([s.name or s.student_id, s.canvas_id, s.student_id, s.sis_login_id or s.email,
                      s.section, _lms_score(r, missing)])
    return csv_text(table, bom)


# -- the rebuild ---------------------------------------------------------------------------------
def install_roster(out_dir: str | Path, roster_path: str | Path) -> Roster:
    """Check ``roster_path`` and keep a private copy (0600) as ``OUT/roster.csv``."""
    roster = load_roster(roster_path)
    target = Path(out_dir) / ROSTER_NAME
    if Path(roster_path).resolve() != target.resolve():
        write_atomic(target, Path(roster_path).read_bytes())
    return roster


def rebuild(out_dir: str | Path, title: str | None = None, bom: bool = False, published: bool = False,
            roster_path: str | Path | None = None, missing: str = "blank") -> dict[str, Path]:
    """Rebuild the gradebook, the exports, the feedback files and the statistics from ``OUT/results``.

    With a roster, a submission it does not match (or matches twice) is listed
    in ``OUT/unmatched.csv`` and kept out of the Moodle and Canvas files: its
    folder name is no LMS id. Returns ``{what: path}`` of the files written.
    """
    out = Path(out_dir)
    if roster_path is not None:
        roster = install_roster(out, roster_path)
    else:
        roster = load_roster(out / ROSTER_NAME) if (out / ROSTER_NAME).is_file() else None
    rows, _ = load_rows(out, roster)
    title = title or batch_title(out) or out.name
    written = {"gradebook": out / "gradebook.csv", "moodle": out / "gradebook-moodle.csv",
               "canvas": out / "gradebook-canvas.csv"}
    from umirobot_edu.instructor.grading.similarity import load_column

    lms_rows = [r for r in rows if r.student is not None] if roster is not None else rows
    write_atomic(written["gradebook"], gradebook_csv(rows, bom, load_column(out)))
    write_atomic(written["moodle"], moodle_csv(lms_rows, title, bom, missing))
    write_atomic(written["canvas"], canvas_csv(lms_rows, title, bom, missing))
    if roster is not None:
        from umirobot_edu.instructor.grading.lms import unmatched_csv

        written["unmatched"] = out / "unmatched.csv"
        write_atomic(written["unmatched"], unmatched_csv(
            [(title, r.file or r.submission, r.submission, _one_line(r.notes[-1:])) for r in rows
             if r.student is None], bom))
    written.update(write_statistics(out, rows))
    written["feedback"] = write_feedback(out / "feedback", rows, title, published)
    return written


def batch_title(out: Path, key: str = "assignment") -> str | None:
    """The batch's assignment as its results record it: its title (``key="assignment"``) or its id
    (``key="assignment_id"``, the folder name, e.g. ``01_servo_maths``); None without results."""
    for path in sorted((out / "results").glob("*.json"))[:1]:
        try:
            return json.loads(path.read_text(encoding="utf-8"))["extra_data"][RECORD_KEY].get(key)
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None
    return None


def has_results(out: Path, command: str) -> bool:
    """Whether ``out`` holds a batch's ``results/``; if not, say on stderr how to make one."""
    if (out / "results").is_dir():
        return True
    print(f"umirobot-edu {command}: {out} has no results/ folder; run 'umirobot-edu grade ... "
          f"--out {out}' first", file=sys.stderr)
    return False


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu gradebook OUT [--roster R] [--bom] [--title T] [--published] [--missing M]``.

    With ``--course course.toml``: the course gradebook over every assessment
    (:mod:`umirobot_edu.instructor.term.gradebook`).
    """
    if any(a == "--course" or a.startswith("--course=") for a in argv):
        from umirobot_edu.instructor.term import gradebook as course_gradebook

        return course_gradebook.cli(command, argv)
    parser = argparse.ArgumentParser(prog=f"umirobot-edu {command}",
                                     description="Rebuild gradebook.csv, the Moodle and Canvas exports, "
                                                 "feedback and statistics from OUT/results/.")
    parser.add_argument("out", help="the --out folder of grade (holds results/)")
    parser.add_argument("--roster", default=None, help="roster.csv: student_id, email, name, submission")
    parser.add_argument("--bom", action="store_true", help="UTF-8 with BOM (Excel on Windows)")
    parser.add_argument("--title", default=None, help="the grade item's name in Moodle/Canvas")
    parser.add_argument("--published", action="store_true",
                        help="feedback files show every test (once grades are published)")
    parser.add_argument("--missing", choices=("zero", "blank"), default="blank",
                        help="a roster student without a submission: blank (default) or 0 in the LMS files")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if not has_results(out, command):
        return 2
    try:
        written = rebuild(out, args.title, args.bom, args.published, args.roster, args.missing)
    except (RosterError, OSError) as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2
    rows, problems = load_rows(out, load_roster(out / ROSTER_NAME) if (out / ROSTER_NAME).is_file() else None)
    for what, path in written.items():
        print(f"{what:>10}: {path}")
    for problem in problems:
        print(f"problem: {problem}", file=sys.stderr)
    print(f"{len(rows)} row(s)")
    return 1 if problems else 0

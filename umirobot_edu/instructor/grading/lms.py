"""Grade imports for Moodle and Canvas with several grade items in one file.

Moodle (*Grades > Import > CSV file*): the first columns identify the user
(map "ID number" or "Email address" to the user field); every other column
maps to a grade item. Canvas (*Grades > Import*): Student, ID, SIS User ID, SIS
Login ID, Section, then one column per assignment, and a "Points Possible"
row. Values here are percentages (0-100): give each grade item a maximum of
100 in the LMS (or let Canvas create them from the points row).

Only roster students appear: a row the roster does not know has no LMS id, so
it goes to ``unmatched.csv`` (:func:`unmatched_csv`) and never into an import.
"""
from __future__ import annotations

from dataclasses import dataclass

from umirobot_edu.instructor.grading.csv_safe import csv_text
from umirobot_edu.instructor.grading.roster import RosterEntry

__all__ = ["LmsRow", "moodle_import", "canvas_import", "unmatched_csv"]


@dataclass
class LmsRow:
    """One roster student's values, one per column (None: blank), and a feedback line."""

    student: RosterEntry
    values: list[float | None]
    feedback: str = ""


def _num(x: float | None) -> str:
    return "" if x is None else f"{round(x, 2):g}"


def moodle_import(columns: list[str], rows: list[LmsRow], bom: bool = False) -> str:
    """Moodle's grade import: ID number, Email address, Full name, the items, Feedback.

    Examples
    --------
    >>> row = LmsRow(RosterEntry("s1", "a@x.org", "Ada"), [90.0, None])
    >>> print(moodle_import(["Quiz 1", "Total"], [row]).strip())
    ID number,Email address,Full name,Quiz 1,Total,Feedback
    s1,a@x.org,Ada,90,,
    """
    table = [["ID number", "Email address", "Full name", *columns, "Feedback"]]
    for r in rows:
        table.append([r.student.student_id, r.student.email, r.student.name, *map(_num, r.values), r.feedback])
    return csv_text(table, bom)


def canvas_import(columns: list[str], rows: list[LmsRow], bom: bool = False) -> str:
    """Canvas's gradebook import with a "Points Possible" row of 100 per column.

    Examples
    --------
    >>> row = LmsRow(RosterEntry("s1", "a@x.org", "Ada", canvas_id="77"), [90.0])
    >>> print(canvas_import(["Quiz 1"], [row]).strip())
    Student,ID,SIS User ID,SIS Login ID,Section,Quiz 1
    Points Possible,,,,,100
    Ada,77,s1,a@x.org,,90
    """
    table = [["Student", "ID", "SIS User ID", "SIS Login ID", "Section", *columns],
             ["Points Possible", "", "", "", "", *["100"] * len(columns)]]
    for r in rows:
        s = r.student
        table.append([s.name or s.student_id, s.canvas_id, s.student_id, s.sis_login_id or s.email, s.section,
                      *map(_num, r.values)])
    return csv_text(table, bom)


def unmatched_csv(rows: list[tuple[str, str, str, str]], bom: bool = False) -> str:
    """What no roster row claimed: ``(assessment, source, name, why)`` per line."""
    return csv_text([["assessment", "source", "name", "why"], *map(list, rows)], bom)

"""The rows of a gradebook, read back from ``OUT/results/*.json``, and their short notes.

Each results file holds Gradescope's ``results.json`` plus our record in
``extra_data`` (the submission, its file, the short notes of
:func:`short_notes`); :func:`load_rows` turns the folder into :class:`Row`
objects, matched to the roster, for :mod:`.gradebook`, :mod:`.feedback` and
:mod:`.stats`.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from umirobot_edu.instructor.grading.roster import Roster, RosterEntry

__all__ = ["Row", "load_rows", "short_notes", "column_tests", "RECORD_KEY"]

RECORD_KEY = "umirobot_edu"  # our record inside results.json's "extra_data"


@dataclass
class Row:
    """One submission as the gradebook sees it (read back from its results file)."""

    submission: str
    file: str = ""
    score: float | None = None  # None: no submission
    max_score: float = 0.0
    tests: list[dict] = field(default_factory=list)  # Gradescope test entries
    notes: list[str] = field(default_factory=list)
    student: RosterEntry | None = None

    @property
    def percent(self) -> float | None:
        if self.score is None:
            return None
        return 100.0 * self.score / self.max_score if self.max_score else 0.0


# -- notes: why a submission scored what it did, in a few words ---------------------------------
_FORBIDDEN = re.compile(r"importing (\S+) is not allowed")
_CELL_SYNTAX = re.compile(r"cell (\d+): error: (?:SyntaxError|IndentationError|TabError)")


def short_notes(notes: list[str], test_outputs: list[str], path: str | Path | None = None) -> list[str]:
    """Classify a submission's notes for the gradebook's ``notes`` column.

    Forbidden import, unreadable or empty file, syntax error (with the cell),
    timeouts, a crash of the notebook or of the grader; one line each.
    """
    text = "\n".join(notes)
    everything = text + "\n" + "\n".join(test_outputs)
    found: list[str] = []
    p = Path(path) if path else None
    if p is not None and p.is_file() and p.stat().st_size == 0:
        found.append("empty file")
    elif "Could not read the notebook" in text:
        found.append("unreadable file (not a notebook)")
    elif p is not None and p.is_file() and p.suffix == ".ipynb" and _no_code(p):
        found.append("empty notebook (no code)")
    for what in dict.fromkeys(_FORBIDDEN.findall(everything)):
        found.append(f"forbidden import: {what}")
    cells = sorted(set(_CELL_SYNTAX.findall(text)), key=int)
    if cells:
        found.append("syntax error in cell " + ", ".join(cells))
    timeouts = everything.count("did not finish within") + everything.count("timed out") \
        + everything.count("used up its total time limit")
    if timeouts:
        found.append(f"timeout ({timeouts}x)")
    if "could not be run" in text:
        found.append("the notebook crashed")
    if "grader failed" in text:
        found.append("grader error (not the student's fault)")
    for line in notes:  # problems found before grading (a folder without a notebook)
        if line.startswith("the folder "):
            found.append(line)
    return found


def _no_code(path: Path) -> bool:
    try:
        cells = json.loads(path.read_text(encoding="utf-8")).get("cells", [])
    except (OSError, ValueError, AttributeError):
        return False
    sources = ["".join(c.get("source", "")) if isinstance(c.get("source"), list) else str(c.get("source", ""))
               for c in cells if isinstance(c, dict) and c.get("cell_type") == "code"]
    return not any(s.strip() for s in sources)


# -- reading results back ----------------------------------------------------------------------
def load_rows(out_dir: str | Path, roster: Roster | None = None) -> tuple[list[Row], list[str]]:
    """Rows from every ``OUT/results/*.json``, with roster matches; and the problems met.

    A results file that cannot be read becomes a row with a note (never dropped).
    Roster students with no submission get a row with no score.
    """
    rows, problems = [], []
    for path in sorted((Path(out_dir) / "results").glob("*.json")):
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            record = (data.get("extra_data") or {}).get(RECORD_KEY, {})
            tests = [t for t in data["tests"] if isinstance(t, dict)]
            row = Row(record.get("submission", path.stem), record.get("file", ""), float(data["score"]),
                      float(sum(float(t.get("max_score", 0)) for t in tests)), tests,
                      list(record.get("notes", [])))
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            problems.append(f"{path}: unreadable results file ({type(exc).__name__}: {exc})")
            row = Row(path.stem, notes=["results file unreadable: regrade this submission"])
        rows.append(row)
    if roster is not None:
        matched = set()
        for row in rows:
            entry, problem = roster.match(row.submission, row.file)
            if entry is not None and entry.student_id in matched:
                problem, entry = f"a second submission of {entry.student_id}", None
            row.student = entry
            if entry is not None:
                matched.add(entry.student_id)
            if problem:
                row.notes.append(problem)
        rows += [Row(e.submission, notes=["no submission"], student=e) for e in roster.entries
                 if e.student_id not in matched]
    return rows, problems


def column_tests(rows: list[Row]) -> list[str]:
    """Test names in the order of first appearance across results."""
    names: dict[str, None] = {}
    for row in rows:
        names.update((t.get("name", "?"), None) for t in row.tests)
    return list(names)

"""Moodle's feedback-files zip from a batch's feedback: ``umirobot-edu feedback OUT --moodle WORKSHEET.csv``.

``grade`` writes ``OUT/feedback/<student id>.md``, one file per roster student.
Moodle takes feedback back in bulk through *Assignment > View all submissions >
Upload multiple feedback files in a zip*, which expects the names of its own
download: one folder per participant, ``Full Name_<participant number>_assignsubmission_file_``.
The participant number is not a student id: it is in the assignment's
*grading worksheet* (*Download grading worksheet*), whose ``Identifier``
column reads ``Participant 123456``. So this module reads the worksheet,
matches each line to the roster (by email, else by full name), and writes::

    OUT/feedback-moodle.zip
        Ada Lovelace_123456_assignsubmission_file_/feedback.md
        ...

A worksheet line that no roster row matches (or several do) is refused with
its line number: a zip that gives one student another's feedback must not be
written. A roster student absent from the worksheet gets no folder and is
listed. A previous zip that differs is kept as ``*.bak-TIME``.
"""
from __future__ import annotations

import argparse
import csv
import io
import os
import re
import sys
import tempfile
import unicodedata
import zipfile
from dataclasses import dataclass
from pathlib import Path

from umirobot_edu.instructor.grading.gradebook import ROSTER_NAME
from umirobot_edu.instructor.grading.roster import Roster, RosterEntry, RosterError, load_roster, result_name
from umirobot_edu.instructor.quiz.grade import keep_previous

__all__ = ["WorksheetRow", "WorksheetError", "read_worksheet", "match_worksheet", "folder_name", "write_zip", "cli"]

_PARTICIPANT = re.compile(r"^\s*Participant\s+(\d+)\s*$", re.IGNORECASE)
#: the file name inside each participant's folder
FEEDBACK_FILE = "feedback.md"


class WorksheetError(ValueError):
    """The worksheet is malformed or does not match the roster; ``str()`` names the file and line."""


@dataclass
class WorksheetRow:
    line: int
    participant: str  # the digits of "Participant 123456"
    full_name: str
    email: str


def read_worksheet(path: str | Path) -> list[WorksheetRow]:
    """The worksheet's participants (``Identifier``, ``Full name``, ``Email address`` columns)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise WorksheetError(f"{p}: cannot read the grading worksheet ({exc})") from None
    reader = csv.DictReader(io.StringIO(text))
    header = {(h or "").strip().lower(): h for h in reader.fieldnames or []}
    missing = [c for c in ("identifier", "full name") if c not in header]
    if missing:
        raise WorksheetError(f"{p}: line 1 has no {missing} column(s); expected Moodle's grading worksheet "
                             f"(Identifier, Full name, Email address, ...), found {list(header.values())}")
    rows, seen = [], {}
    for line, raw in enumerate(reader, start=2):
        ident = (raw.get(header["identifier"]) or "").strip()
        m = _PARTICIPANT.match(ident)
        if not m:
            raise WorksheetError(f"{p}, line {line}: Identifier {ident!r} is not 'Participant N'")
        if m.group(1) in seen:
            raise WorksheetError(f"{p}, line {line}: participant {m.group(1)} is also on line {seen[m.group(1)]}")
        seen[m.group(1)] = line
        email = (raw.get(header.get("email address", ""), "") or "").strip() if "email address" in header else ""
        rows.append(WorksheetRow(line, m.group(1), (raw.get(header["full name"]) or "").strip(), email))
    return rows


def _name_key(name: str) -> str:
    return " ".join(unicodedata.normalize("NFC", name).casefold().split())


def match_worksheet(rows: list[WorksheetRow], roster: Roster, worksheet: str = "worksheet") -> dict[str, WorksheetRow]:
    """``{student_id: worksheet row}``; raises :class:`WorksheetError` naming the first line that does not match.

    A line matches the roster row with its email (case-insensitive); a line
    without an email, or whose email is on no roster row, matches by full name
    (case, spaces and Unicode normalisation folded) when exactly one row has it.
    """
    by_email: dict[str, list[RosterEntry]] = {}
    by_name: dict[str, list[RosterEntry]] = {}
    for e in roster.entries:
        if e.email:
            by_email.setdefault(e.email.casefold(), []).append(e)
        if e.name:
            by_name.setdefault(_name_key(e.name), []).append(e)
    out: dict[str, WorksheetRow] = {}
    for r in rows:
        hits = by_email.get(r.email.casefold(), []) if r.email else []
        if not hits:
            hits = by_name.get(_name_key(r.full_name), [])
        if len(hits) != 1:
            what = "no roster row" if not hits else f"{len(hits)} roster rows ({', '.join(e.student_id for e in hits)})"
            raise WorksheetError(f"{worksheet}, line {r.line}: {r.full_name!r} <{r.email}> (participant "
                                 f"{r.participant}) matches {what} by email or name; fix the roster's name/email "
                                 "columns so each participant is one student")
        sid = hits[0].student_id
        if sid in out:
            raise WorksheetError(f"{worksheet}, line {r.line}: {sid} is also participant {out[sid].participant} "
                                 f"(line {out[sid].line})")
        out[sid] = r
    return out


def folder_name(row: WorksheetRow) -> str:
    """Moodle's folder for a participant's files, as its own download names them.

    Examples
    --------
    >>> folder_name(WorksheetRow(2, "123456", "Ada Lovelace", "ada@uni.example"))
    'Ada Lovelace_123456_assignsubmission_file_'
    """
    # a name holding "/" would make a deeper path in the zip: keep it one folder
    safe = row.full_name.replace("/", "_").replace("\\", "_")
    return f"{safe}_{row.participant}_assignsubmission_file_"


def write_zip(out_dir: str | Path, worksheet: str | Path, roster: Roster | None = None,
              zip_path: str | Path | None = None) -> tuple[Path, list[str]]:
    """Write Moodle's feedback zip for ``OUT/feedback/``; returns the zip and the roster ids left out."""
    out = Path(out_dir)
    if roster is None:
        if not (out / ROSTER_NAME).is_file():
            raise WorksheetError(f"{out} has no {ROSTER_NAME}: grade or rebuild its gradebook with --roster first "
                                 "(the worksheet is matched to students through it)")
        roster = load_roster(out / ROSTER_NAME)
    matched = match_worksheet(read_worksheet(worksheet), roster, str(worksheet))
    feedback = out / "feedback"
    target = Path(zip_path) if zip_path else out / "feedback-moodle.zip"
    left_out: list[str] = []
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".feedback-", suffix=".zip")
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            for e in roster.entries:
                source = feedback / f"{result_name(e.student_id)}.md"
                if e.student_id not in matched or not source.is_file():
                    left_out.append(e.student_id + ("" if e.student_id in matched else " (not on the worksheet)"))
                    continue
                zf.writestr(f"{folder_name(matched[e.student_id])}/{FEEDBACK_FILE}", source.read_bytes())
        os.chmod(tmp, 0o600)  # it holds every student's marks
        if target.exists():
            with zipfile.ZipFile(tmp) as new, zipfile.ZipFile(target) as old:
                same = sorted((i.filename, i.CRC) for i in new.infolist()) == sorted(
                    (i.filename, i.CRC) for i in old.infolist())
            if not same:
                keep_previous(target, "")  # renames it: never overwrite a zip that may have been uploaded
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target, left_out


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu feedback OUT --moodle WORKSHEET.csv [--roster R] [-o ZIP]`` or ``... --hub URL``."""
    parser = argparse.ArgumentParser(prog=f"umirobot-edu {command}",
                                     description="Return a batch's feedback files to the students: Moodle's "
                                                 "feedback-files zip (--moodle), or the hub (--hub).")
    parser.add_argument("out", help="the --out folder of grade (holds feedback/ and roster.csv)")
    parser.add_argument("--moodle", default=None, metavar="WORKSHEET.csv",
                        help="the assignment's grading worksheet downloaded from Moodle")
    parser.add_argument("--roster", default=None, help="roster.csv (default: OUT/roster.csv)")
    parser.add_argument("-o", "--output", default=None, help="the zip (default OUT/feedback-moodle.zip)")
    parser.add_argument("--hub", default=None, metavar="URL",
                        help="publish to the course hub instead (admin token in $JUPYTERHUB_API_TOKEN); each "
                             "student sees only their own, in their server")
    parser.add_argument("--assignment", default=None, help="with --hub: the assignment's name on the hub "
                                                           "(default: the batch's assignment)")
    args = parser.parse_args(argv)
    if bool(args.moodle) == bool(args.hub):
        parser.error("say where the feedback goes: --moodle WORKSHEET.csv or --hub URL (one of them)")
    if args.hub:
        from umirobot_edu.instructor.grading.gradebook import batch_title
        from umirobot_edu.instructor.hub import feedback as hub_feedback

        assignment = args.assignment or batch_title(Path(args.out), "assignment_id")
        if not assignment:
            parser.error(f"{args.out} has no graded results to name the assignment: pass --assignment NAME")
        roster = args.roster or (Path(args.out) / ROSTER_NAME if (Path(args.out) / ROSTER_NAME).is_file() else None)
        return hub_feedback.main([str(args.out), assignment, "--hub", args.hub]
                                 + (["--roster", str(roster)] if roster else []))
    try:
        roster = load_roster(args.roster) if args.roster else None
        path, left_out = write_zip(args.out, args.moodle, roster, args.output)
    except (WorksheetError, RosterError, OSError) as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2
    print(f"Moodle feedback zip: {path}  (Assignment > View all submissions > Upload multiple feedback files "
          "in a zip)")
    for sid in left_out:
        print(f"no feedback in the zip for {sid}", file=sys.stderr)
    return 0

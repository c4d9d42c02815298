"""Laptop students' hand-in zips, unpacked into what ``grade`` and ``quiz term`` read.

A student without the hub runs ``umirobot-edu handin`` (:mod:`umirobot_edu.course.handin`)
and uploads the zip to the LMS; the LMS's "Download all submissions" gives a
folder per student holding it (or the zips side by side).
``umirobot-edu handins DOWNLOAD --out grading`` unpacks every one::

    OUT/<assignment>/submissions/<who>/<notebook>.ipynb   grade ASSIGNMENT OUT/<assignment>/submissions ...
    OUT/responses/<quiz>__<student>--<zip>.json            quiz term OUT/responses ...
    OUT/handins.csv                                        every zip: who, when, what was taken, problems

``<who>`` is the LMS folder the zip came in (so a roster's ``submission``
column matches it as it matches a plain download), else the student id the
zip names. Of several zips of one student, each assignment's notebook comes
from the newest that holds it (by the time inside the zip); every response
file is kept (``quiz grade`` merges one student's files by attempt, so nothing
answered is lost). Nothing already unpacked is overwritten: a differing file
is kept as ``*.bak-TIME``.

A zip is untrusted: a member outside ``assignments/<id>/`` and
``responses/``, an absolute or ``..`` path, a member larger than
:data:`MAX_MEMBER_BYTES`, more than :data:`MAX_ZIP_BYTES` in all, a member
whose SHA-256 differs from the zip's own ``handin.json``, or no
``handin.json`` at all: each is refused and listed, and the rest of the batch
goes on.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import zipfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path, PurePosixPath

from umirobot_edu.course.quiz.keys import file_stem
from umirobot_edu.course.safe_files import write_atomic
from umirobot_edu.instructor.grading.csv_safe import csv_text
from umirobot_edu.instructor.grading.roster import result_name

__all__ = ["Handin", "read_handin", "unpack_handins", "cli", "MAX_MEMBER_BYTES", "MAX_ZIP_BYTES"]

#: a notebook or a response file larger than this is not a student's hand-in
MAX_MEMBER_BYTES = 50_000_000
#: nor is a zip that unpacks to more than this
MAX_ZIP_BYTES = 200_000_000
HANDIN_FORMAT = "umirobot-edu-handin"


@dataclass
class Handin:
    """One zip as read: who and when (from its ``handin.json``), its members' bytes, and its problems."""

    zip_path: Path
    who: str  # the LMS folder name, or the student id
    student: str = ""
    time: str = ""
    notebooks: dict[str, tuple[str, bytes]] = field(default_factory=dict)  # assignment -> (file name, bytes)
    responses: dict[str, bytes] = field(default_factory=dict)  # file name -> bytes
    problems: list[str] = field(default_factory=list)


def _member_kind(name: str) -> tuple[str, str, str] | None:
    """``("notebook", assignment, file)`` or ``("response", "", file)`` for an accepted member, else None."""
    path = PurePosixPath(name)
    if path.is_absolute() or ".." in path.parts or "\\" in name:
        return None
    parts = path.parts
    if len(parts) == 3 and parts[0] == "assignments" and parts[2].endswith(".ipynb"):
        return "notebook", parts[1], parts[2]
    if len(parts) >= 2 and parts[-2] == "responses" and parts[-1].endswith(".json") and "__" in parts[-1]:
        return "response", "", parts[-1]
    return None


def read_handin(zip_path: Path, who: str) -> Handin:
    """Read and check one hand-in zip (see the module docstring); problems are listed, never raised."""
    h = Handin(zip_path, who)
    try:
        with zipfile.ZipFile(zip_path) as zf:
            infos = zf.infolist()
            if sum(i.file_size for i in infos) > MAX_ZIP_BYTES:
                h.problems.append(f"unpacks to more than {MAX_ZIP_BYTES} bytes: not read")
                return h
            try:
                manifest = json.loads(zf.read("handin.json"))
                if manifest.get("format") != HANDIN_FORMAT:
                    raise ValueError("not a hand-in manifest")
                expected = {f["path"]: f["sha256"] for f in manifest.get("files", [])}
            except (KeyError, ValueError, TypeError, AttributeError):
                h.problems.append("no readable handin.json: not a zip made by 'umirobot-edu handin'")
                return h
            h.student, h.time = str(manifest.get("student", "")), str(manifest.get("time", ""))
            for info in infos:
                if info.filename == "handin.json" or info.is_dir():
                    continue
                kind = _member_kind(info.filename)
                if kind is None:
                    h.problems.append(f"{info.filename!r}: not an assignment notebook or a quiz response; skipped")
                    continue
                if info.file_size > MAX_MEMBER_BYTES:
                    h.problems.append(f"{info.filename!r}: {info.file_size} bytes; skipped")
                    continue
                data = zf.read(info)
                if expected.get(info.filename) != hashlib.sha256(data).hexdigest():
                    h.problems.append(f"{info.filename!r}: its SHA-256 differs from handin.json (edited after "
                                      "the hand-in was made); skipped")
                    continue
                if kind[0] == "notebook":
                    h.notebooks[kind[1]] = (kind[2], data)
                else:
                    h.responses[kind[2]] = data
    except (OSError, zipfile.BadZipFile, RuntimeError) as exc:  # RuntimeError: an encrypted member
        h.problems.append(f"not a readable zip ({type(exc).__name__}: {exc})")
    return h


def _put(path: Path, data: bytes) -> None:
    """Write ``path`` (0600: students' work); a previous file that differs is kept as ``*.bak-TIME`` first."""
    if path.exists():
        if path.read_bytes() == data:
            return
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S%f")
        os.replace(path, path.with_name(f"{path.name}.bak-{stamp}"))
    write_atomic(path, data)


def find_zips(download: Path) -> list[tuple[Path, str]]:
    """``(zip, who)`` for every zip in ``download`` (one level of LMS folders, or side by side)."""
    found = []
    for path in sorted(download.rglob("*.zip")):
        rel = path.relative_to(download)
        who = rel.parts[0] if len(rel.parts) > 1 else ""
        found.append((path, who))
    return found


def unpack_handins(download: str | Path, out: str | Path) -> list[Handin]:
    """Unpack every hand-in zip under ``download`` into ``out`` (see the module docstring)."""
    download, out = Path(download), Path(out)
    handins = [read_handin(z, who) for z, who in find_zips(download)]
    for h in handins:
        h.who = result_name(h.who or h.student or h.zip_path.stem)
    newest: dict[tuple[str, str], Handin] = {}
    for h in sorted(handins, key=lambda h: h.time):
        for assignment in h.notebooks:
            newest[(h.who, assignment)] = h  # later times replace earlier ones
        for name, data in h.responses.items():
            stem = name.removesuffix(".json")
            _put(out / "responses" / f"{stem}--{file_stem(h.zip_path.stem)}.json", data)
    for (who, assignment), h in newest.items():
        file, data = h.notebooks[assignment]
        _put(out / result_name(assignment) / "submissions" / who / file, data)
    rows = [["zip", "folder", "student", "time", "notebooks", "responses", "problems"]]
    for h in handins:
        taken = [a for a in h.notebooks if newest.get((h.who, a)) is h]
        rows.append([str(h.zip_path.relative_to(download)), h.who, h.student, h.time, ";".join(taken),
                     len(h.responses), " | ".join(h.problems)])
    write_atomic(out / "handins.csv", csv_text(rows))
    return handins


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu handins DOWNLOAD --out DIR``."""
    parser = argparse.ArgumentParser(prog=f"umirobot-edu {command}",
                                     description="Unpack laptop students' hand-in zips (an LMS download) into "
                                                 "the folders grade and quiz term read.")
    parser.add_argument("download", help="the LMS's download of the hand-in assignment (folders or zips)")
    parser.add_argument("--out", default="grading", help="where to unpack (default grading)")
    args = parser.parse_args(argv)
    download = Path(args.download)
    if not download.is_dir():
        print(f"umirobot-edu {command}: {download} is not a folder (expected the LMS's download, unzipped once: "
              "a folder per student holding their handin-*.zip)", file=sys.stderr)
        return 2
    handins = unpack_handins(download, args.out)
    bad = [h for h in handins if h.problems]
    for h in bad:
        for p in h.problems:
            print(f"problem: {h.zip_path}: {p}", file=sys.stderr)
    print(f"{len(handins)} hand-in zip(s) -> {args.out} (see {Path(args.out) / 'handins.csv'})")
    return 1 if bad or not handins else 0


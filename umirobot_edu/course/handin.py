"""``umirobot-edu handin``: your quiz answers and assignment notebooks in one zip, to upload to the course's LMS.

On your own computer (a laptop, no course hub), run it in your course
workspace (the folder ``umirobot-edu lab`` or ``./course`` opens, by default
``~/umirobot-course``) or any folder inside it::

    umirobot-edu handin                            # every assignment notebook and every quiz response file
    umirobot-edu handin --assignment 01_servo_maths   # that assignment's notebook and the quiz response files

It writes ``handins/handin-STUDENT-[ASSIGNMENT-]YYYYMMDDTHHMMSSZ.zip`` in the
workspace and says where it is: upload that file to the assignment on your
course's LMS (Moodle, Canvas). ``STUDENT`` is the id of the quiz key you
installed (``umirobot-edu quiz install-key TOKEN``, the line your instructor
sent you), or ``--name YOUR_ID``; the time is UTC. The zip holds the files
under their workspace paths (``assignments/01_servo_maths/01_servo_maths.ipynb``,
``quizzes/responses/02_servo_motors__alice.json``) and ``handin.json``: who,
when, and each file's size and SHA-256.

Nothing is ever overwritten: each run makes a new zip (its name is reserved
with an exclusive create, so even two runs in the same second get two files),
and earlier zips stay. The assignment notebooks' Submit button runs the same
hand-in on a laptop (:mod:`umirobot_edu.ui.submit_button`).

On the course's JupyterHub nothing is needed: the Submit button uploads the
notebook and every quiz answer is recorded by the hub as you check it; there
the command says so and writes nothing.

Standard library only and no POSIX-only call (no ``fcntl``, no ``os.link``):
it runs the same on Windows, macOS and Linux; zip member names are always
``/``-separated.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path, PurePath

from umirobot_edu.course.hub_client import ENV_TOKEN, on_hub
from umirobot_edu.course.quiz.keys import file_stem, installed_ids, normalise_id

__all__ = ["HandinError", "Handin", "find_workspace", "collect_files", "student_for", "zip_name",
           "member_name", "make_handin", "on_hub_server", "cli"]

#: the workspace's manifest (``course.launcher.MANIFEST``): what makes a folder a course workspace. Named
#: here rather than imported, so this command loads no notebook machinery; tests check the two agree.
WORKSPACE_MANIFEST = ".umirobot-course.json"
#: the marker of a clone of the student edition (``instructor.release.content.MARKER``): not a workspace
EDITION_MARKER = ".umirobot-edition.json"
#: where the zips go, inside the workspace
HANDIN_DIR = "handins"
HANDIN_FORMAT = "umirobot-edu-handin"
#: what to tell a student about the upload (the LMS is the course's, so the wording stays general)
UPLOAD_HINT = ("Upload it to the assignment on your course's LMS (Moodle or Canvas: the assignment's page, "
               "'Add submission'), as your instructor said. Each hand-in makes a new zip; earlier ones are kept.")
#: folders never looked into: JupyterLab's checkpoints, version control, the zips themselves
_SKIPPED = {".ipynb_checkpoints", ".git", HANDIN_DIR, "__pycache__"}


class HandinError(ValueError):
    """The hand-in cannot be made; ``str()`` says what was expected and what to do."""


class NoStudentId(HandinError):
    """No ``--name`` and not exactly one installed quiz key: whose hand-in it is is unknown."""


@dataclass
class Handin:
    """A written hand-in: the zip, whose it is, the workspace paths it holds, and warnings."""

    path: Path
    student: str
    files: list[str]
    warnings: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """What a student reads: where the zip is, what it holds, where to upload it."""
        notebooks = [f for f in self.files if f.endswith(".ipynb")]
        responses = [f for f in self.files if f.endswith(".json")]
        lines = [f"Hand-in of {self.student}: {self.path}",
                 f"  {len(notebooks)} assignment notebook(s), {len(responses)} quiz response file(s)"]
        lines += [f"    {f}" for f in self.files]
        lines += [f"  note: {w}" for w in self.warnings]
        lines.append(UPLOAD_HINT)
        return "\n".join(lines)


def on_hub_server() -> bool:
    """Whether this runs in a user's server on a JupyterHub (its token is set), where nothing is handed in."""
    return bool(os.environ.get(ENV_TOKEN)) or on_hub()


def default_workspace() -> Path:
    """The launcher's default workspace (``$UMIROBOT_WORKSPACE``, else ``~/umirobot-course``), for messages."""
    return Path(os.environ.get("UMIROBOT_WORKSPACE", Path.home() / "umirobot-course")).expanduser()


def find_workspace(start: str | os.PathLike | None = None) -> Path:
    """The course workspace holding ``start`` (default: the current folder): it or its nearest parent with the manifest.

    Raises :class:`HandinError` naming what was expected when there is none.
    """
    start = Path(start if start is not None else Path.cwd()).expanduser().resolve()
    for folder in (start, *start.parents):
        if (folder / WORKSPACE_MANIFEST).is_file():
            return folder
    edition = next((f for f in (start, *start.parents) if (f / EDITION_MARKER).is_file()), None)
    hint = (f" {edition} is the course's repository (the student edition), not your workspace: your work is "
            f"in the workspace ./course opens." if edition else "")
    raise HandinError(f"{start} is not in a course workspace: expected a folder holding {WORKSPACE_MANIFEST} "
                      f"(the folder 'umirobot-edu lab' or ./course opens, by default {default_workspace()}), or "
                      f"a folder inside it.{hint} Run 'umirobot-edu handin' there, or pass --workspace DIR.")


def _skipped(rel: PurePath) -> bool:
    return any(part in _SKIPPED for part in rel.parts[:-1])


def collect_files(workspace: Path, assignment: str | None = None) -> list[Path]:
    """The files a hand-in holds: the assignment notebooks (or ``assignment``'s) and every quiz response file.

    Response files are the quiz widget's ``responses/NN_name__STUDENT.json``
    (:func:`umirobot_edu.course.quiz.student.response_path`), in whichever
    ``responses`` folder of the workspace it saved them (``quizzes/responses``
    when the lecture's last cell shows the quiz).
    """
    workspace = Path(workspace)
    assignments = workspace / "assignments"
    if assignment is not None:
        known = sorted(p.name for p in assignments.iterdir() if p.is_dir()) if assignments.is_dir() else []
        if assignment not in known:
            raise HandinError(f"no assignment {assignment!r} in {assignments}; expected one of {known}")
        folders = [assignments / assignment]
    else:
        folders = sorted(p for p in assignments.iterdir() if p.is_dir()) if assignments.is_dir() else []
    notebooks = [nb for folder in folders for nb in sorted(folder.rglob("*.ipynb"))
                 if nb.is_file() and not _skipped(nb.relative_to(workspace))]
    responses = [p for p in sorted(workspace.rglob("*__*.json"))
                 if p.parent.name == "responses" and p.is_file() and not _skipped(p.relative_to(workspace))]
    return notebooks + responses


def student_for(name: str | None = None, key_dir: str | Path | None = None) -> str:
    """Whose hand-in: ``name`` (normalised), else the one installed quiz key's id; :class:`NoStudentId` otherwise."""
    if name is not None and name.strip():
        try:
            file_stem(name)  # the id must be able to name a file (not empty, not too long)
        except ValueError as exc:
            raise HandinError(f"--name: {exc}") from None
        return normalise_id(name)
    ids = installed_ids(key_dir)
    if len(ids) == 1:
        return ids[0]
    if not ids:
        raise NoStudentId("no quiz key is installed, so the hand-in cannot be named after you: install the key "
                          "your instructor sent you (umirobot-edu quiz install-key uqk1....), or pass "
                          "--name YOUR_STUDENT_ID")
    raise NoStudentId(f"the quiz keys of several students are installed ({', '.join(ids)}): pass --name with yours")


def zip_name(student: str, when: datetime, assignment: str | None = None) -> str:
    """``handin-STUDENT-[ASSIGNMENT-]YYYYMMDDTHHMMSSZ.zip``: a valid file name on Windows, macOS and Linux.

    The time is UTC without ``:`` (Windows refuses it in a name); the student
    id is :func:`~umirobot_edu.course.quiz.keys.file_stem`'d (letters, digits, ``-``, ``_``),
    and so is an assignment name that is not plain ASCII letters, digits, ``_`` and ``-``.
    """
    stamp = when.astimezone(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    # an assignment's folder name (NN_name) is kept as it is when it is plain, so the name reads well
    plain = assignment and all(c.isascii() and (c.isalnum() or c in "_-") for c in assignment)
    part = f"{assignment if plain else file_stem(assignment)}-" if assignment else ""
    return f"handin-{file_stem(student)}-{part}{stamp}.zip"


def member_name(workspace: PurePath, path: PurePath) -> str:
    """A file's name inside the zip: its path in the workspace, ``/``-separated on every system."""
    return path.relative_to(workspace).as_posix()


def _reserve(folder: Path, name: str) -> Path:
    """A new file ``folder/name`` (or ``name-2``, ``-3``, ...), created exclusively: nothing existing is replaced."""
    stem, suffix = name.removesuffix(".zip"), ".zip"
    for n in range(1, 10_000):
        path = folder / (name if n == 1 else f"{stem}-{n}{suffix}")
        try:
            with open(path, "xb"):  # O_EXCL on every system: the name is ours, or taken and skipped
                return path
        except FileExistsError:
            continue
    raise HandinError(f"{folder} holds 10000 hand-ins named like {name}; move some away")


def _zip_info(rel: str, path: Path) -> zipfile.ZipInfo:
    # a zip stores local times from 1980 on; a file dated earlier (a clock reset) gets 1980-01-01
    when = max(datetime.fromtimestamp(path.stat().st_mtime), datetime(1980, 1, 1))
    info = zipfile.ZipInfo(rel, date_time=when.timetuple()[:6])
    info.compress_type = zipfile.ZIP_DEFLATED
    return info


def make_handin(workspace: str | Path, student: str | None = None, assignment: str | None = None,
                key_dir: str | Path | None = None, now: datetime | None = None) -> Handin:
    """Write a new hand-in zip into ``workspace/handins``; see the module docstring.

    Parameters
    ----------
    workspace : path
        The course workspace (:func:`find_workspace` finds it from a folder inside).
    student : str, optional
        The student's id; default the one installed quiz key's (:func:`student_for`).
    assignment : str, optional
        Hand in only this assignment's notebook (with every quiz response file).
    key_dir : path, optional
        Where the quiz keys are installed (default the key folder).
    now : datetime, optional
        The time the zip is named after (default now, UTC).

    Returns
    -------
    Handin

    Raises
    ------
    HandinError
        Nothing to hand in, an unknown assignment, or no student id (:class:`NoStudentId`).
    """
    workspace = Path(workspace)
    if not (workspace / WORKSPACE_MANIFEST).is_file():
        find_workspace(workspace)  # raises, saying what was expected
    who = student_for(student, key_dir)
    files = collect_files(workspace, assignment)
    if not files:
        raise HandinError(f"nothing to hand in: {workspace} holds no assignment notebook (assignments/*/) and no "
                          "quiz response file (responses/, written when you press Check in a quiz)")
    warnings = []
    others = sorted({p.name.rsplit("__", 1)[1].removesuffix(".json") for p in files if p.suffix == ".json"}
                    - {file_stem(who)})
    if others:  # answers saved under another id (a typo in the quiz's id box): handed in too, and said
        warnings.append(f"quiz answers saved under other ids are included too: {', '.join(others)} (the quiz's "
                        "'Student id' box); your instructor sees whose each file is")
    when = (now or datetime.now(timezone.utc)).astimezone(timezone.utc)
    out = workspace / HANDIN_DIR
    out.mkdir(exist_ok=True)
    manifest = {"format": HANDIN_FORMAT, "version": 1, "student": who, "assignment": assignment,
                "time": when.isoformat(timespec="seconds"), "files": []}
    fd, part = tempfile.mkstemp(dir=out, prefix=".handin-", suffix=".part")
    os.close(fd)
    try:
        with zipfile.ZipFile(part, "w") as zf:
            for path in files:
                data = path.read_bytes()
                rel = member_name(workspace, path)
                zf.writestr(_zip_info(rel, path), data)
                manifest["files"].append({"path": rel, "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()})
            zf.writestr("handin.json", json.dumps(manifest, indent=1) + "\n")
        final = _reserve(out, zip_name(who, when, assignment))
        os.replace(part, final)  # onto the empty file reserved just now, never onto an earlier zip
    except BaseException:
        Path(part).unlink(missing_ok=True)
        raise
    return Handin(final, who, [f["path"] for f in manifest["files"]], warnings)


HUB_MESSAGE = ("You are on the course's JupyterHub: nothing to hand in here. Press Submit in the assignment "
               "notebook (it uploads the notebook to the hub under your hub name); your quiz answers are "
               "recorded by the hub each time you press Check.")


def cli(command: str, argv: list[str]) -> int:
    """``umirobot-edu handin [--workspace DIR] [--name ID] [--assignment NAME]``; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog=f"umirobot-edu {command}",
        description="Bundle your quiz response files and assignment notebooks into one zip to upload to the "
                    "course's LMS (on your own computer; on the course hub nothing is needed).")
    parser.add_argument("--workspace", type=Path, default=None,
                        help="your course workspace (default: the one holding the current folder)")
    parser.add_argument("--name", default=None,
                        help="your student id (default: the id of the quiz key you installed)")
    parser.add_argument("--assignment", default=None, help="hand in only this assignment's notebook, e.g. 01_servo_maths")
    parser.add_argument("--key-dir", default=None, help="where your quiz key is installed (default: the key folder)")
    args = parser.parse_args(argv)
    if on_hub_server():
        print(HUB_MESSAGE)
        return 0
    try:
        workspace = find_workspace(args.workspace)
        handin = make_handin(workspace, args.name, args.assignment, args.key_dir)
    except (HandinError, OSError) as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2
    print(handin.summary())
    return 0

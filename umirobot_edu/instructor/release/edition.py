"""``umirobot-edu release --out DIR`` (instructors): write the student edition, the repository students clone.

This repository is the instructor's: it holds the solutions, the hidden tests
and the quiz keys. The edition holds the library, the lectures (with
``lectures/lecture_checks/``), the firmware, the docs, the student version of
each assignment, the quizzes' student files, the students' tests and the same
``./course`` script (see :mod:`.content` for the exact list).

Each release is built from scratch in a clean staging folder, scanned for
every secret line of the instructor's sources (:mod:`.scan`;
a leak stops the release before anything is committed) and committed on top
of the edition's previous commit in the edition's own repository
(:mod:`.repo`), so students can ``git pull`` mid-term and no
instructor object is ever in the edition's history. ``--out`` must be a
missing or empty folder (the first release) or a previous edition; any other
folder is refused with the reason.

For other tools (the JupyterHub image, tests)::

    from umirobot_edu.instructor.release.edition import build_edition
    edition = build_edition("/srv/umirobot-edition")   # -> Path of the edition's folder
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from datetime import datetime, timezone
from pathlib import Path

from umirobot_edu.instructor.release import repo
from umirobot_edu.instructor.release.content import EditionContentError, stage_edition
from umirobot_edu.instructor.release.repo import GitError, NotAnEdition
from umirobot_edu.instructor.release.scan import Leak, folder_files, history_blobs, instructor_secrets, scan

__all__ = ["build_edition", "check_edition", "ReleaseLeak", "NotAnEdition", "cli"]


class ReleaseLeak(RuntimeError):
    """The staged release holds a secret; nothing was committed. ``str()`` lists the leaks."""


def build_edition(out_dir: str | Path, source: str | Path | None = None, *, message: str | None = None) -> Path:
    """Release the course in ``source`` (default: this repository) into the edition at ``out_dir``.

    Parameters
    ----------
    out_dir : path
        The edition's folder: missing or empty for the first release, else a
        previous edition (its last commit carries the edition marker and it has
        no uncommitted changes).
    source : path, optional
        The instructor's course folder (``lectures/``, ``assignments/``,
        ``quizzes/``...); default the one the package was installed from.
    message : str, optional
        The release commit's message (default ``"Release N (date)"``).

    Returns
    -------
    Path
        ``out_dir``, now holding the new release checked out (branch ``main``).

    Raises
    ------
    NotAnEdition
        ``out_dir`` is neither empty nor a previous edition (nothing is written).
    ReleaseLeak
        The staged release holds a solution line, a hidden test, a quiz key or
        a grading file (nothing is committed).
    """
    if source is None:
        from umirobot_edu.course.launcher import course_root

        source = course_root()
    source, out = Path(source).resolve(), Path(out_dir).absolute()
    if out.resolve() == source or out.resolve() in source.parents:
        raise NotAnEdition(f"{out} is (or holds) the instructor's course folder {source}, not an edition")
    previous = repo.open_edition(out)
    number = previous.marker.get("release", 0) + 1
    now = datetime.now(timezone.utc).replace(microsecond=0)
    release = {"release": number, "released_at": now.isoformat()}
    with tempfile.TemporaryDirectory(prefix="umirobot-edition-") as staging:
        stage_edition(source, Path(staging), release)
        leaks = scan(folder_files(Path(staging)), instructor_secrets(source))
        if leaks:
            shown = "\n  ".join(map(str, leaks[:20]))
            raise ReleaseLeak(f"the release would give students {len(leaks)} secret(s); nothing was committed:\n"
                              f"  {shown}")
        text = message or f"Release {number} ({now:%Y-%m-%d})"
        repo.commit_staging(out, Path(staging), previous, text + "\n")
    return out


def check_edition(out_dir: str | Path, source: str | Path | None = None) -> list[Leak]:
    """Every secret of ``source`` found in any blob of the edition's whole history (empty: none)."""
    if source is None:
        from umirobot_edu.course.launcher import course_root

        source = course_root()
    if repo.open_edition(Path(out_dir)).commit is None:  # refuses a folder that is not an edition
        raise NotAnEdition(f"{out_dir} holds no edition yet (release into it first)")
    return scan(history_blobs(Path(out_dir)), instructor_secrets(Path(source)))


def cli(command: str, argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog=f"umirobot-edu {command}",
        description="instructors: write the student edition (the repository students clone), "
                    "as a new commit on top of its previous release")
    parser.add_argument("--out", required=True, help="the edition's folder: new/empty, or a previous edition")
    parser.add_argument("--source", default=None, help="the instructor course folder (default: this repository)")
    parser.add_argument("-m", "--message", default=None, help="the release commit's message")
    parser.add_argument("--check", action="store_true",
                        help="release nothing: search the edition's whole history for this course's secrets")
    args = parser.parse_args(argv)
    try:
        if args.check:
            leaks = check_edition(args.out, args.source)
            for leak in leaks:
                print(f"LEAK {leak}")
            print(f"{args.out}: {len(leaks)} secret(s) in the edition's history")
            return 1 if leaks else 0
        out = build_edition(args.out, args.source, message=args.message)
    except (NotAnEdition, ReleaseLeak, EditionContentError, GitError) as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2
    head = repo.git(out, "log", "-1", "--format=%h %s")
    print(f"edition: {out}\ncommit: {head}\nstudents: git clone {out}  (or git pull in their clone)")
    return 0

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
import shutil
import subprocess
import sys
import tempfile
from datetime import date, datetime, time, timezone
from pathlib import Path

from umirobot_edu.instructor.course_file import CourseFileError, load_course
from umirobot_edu.instructor.release import repo
from umirobot_edu.instructor.release.binder import github_repository
from umirobot_edu.instructor.release.content import EditionContentError, stage_edition
from umirobot_edu.instructor.release.repo import GitError, NotAnEdition
from umirobot_edu.instructor.release.scan import (
    Leak,
    archive_files,
    folder_files,
    history_blobs,
    instructor_secrets,
    scan,
)

__all__ = ["build_edition", "check_edition", "ReleaseLeak", "NotAnEdition", "DirtySource", "ALL", "cli"]


class ReleaseLeak(RuntimeError):
    """The staged release holds a secret; nothing was committed. ``str()`` lists the leaks."""


#: ``assignments="all"``: every assignment folder, whatever the course file says
ALL = "all"


class DirtySource(RuntimeError):
    """The instructor tree has changes not committed (or is not a git repository); nothing was released."""


def source_commit(source: Path, allow_dirty: bool = False) -> str | None:
    """The instructor commit a release is made from; refuse uncommitted changes unless ``allow_dirty``.

    A release records this commit in the edition's commit message, so the
    instructor can always tell which sources students got. Untracked files
    count as changes (a new lecture not yet committed would ship unrecorded);
    ignored ones do not.
    """
    try:
        top = repo.git(source, "rev-parse", "--show-toplevel")
        commit = repo.git(source, "rev-parse", "--verify", "-q", "HEAD^{commit}")
        changed = repo.git(source, "status", "--porcelain", "--", ".")
    except GitError:
        if allow_dirty:
            return None
        raise DirtySource(f"{source} is not a git repository with a commit, so the release could not say which "
                          "sources it was made from; commit the course first, or pass --allow-dirty") from None
    if changed and not allow_dirty:
        shown = "\n  ".join(changed.splitlines()[:10])
        raise DirtySource(f"{top} has changes not committed; a release records the commit it was made from, "
                          f"so commit (or stash) them first, or pass --allow-dirty:\n  {shown}")
    return commit + ("-dirty" if changed else "")


def _utc(on: date | datetime | None) -> datetime:
    if on is None:
        return datetime.now(timezone.utc).replace(microsecond=0)
    if isinstance(on, datetime):
        return on.replace(tzinfo=timezone.utc) if on.tzinfo is None else on.astimezone(timezone.utc)
    return datetime.combine(on, time(0), tzinfo=timezone.utc)


def released_assignments(source: Path, when: datetime, assignments=None, previous: list[str] = ()) -> list[str]:
    """The assignment folders a release at ``when`` ships (see :func:`build_edition`)."""
    folders = sorted(p.name for p in (source / "assignments").iterdir() if (p / "manifest.json").is_file())
    course = load_course(source)
    if assignments == ALL:
        chosen = set(folders)
    elif assignments is not None:
        chosen = set()
        for wanted in assignments:
            match = [f for f in folders if f == wanted or f.split("_", 1)[0] == wanted]
            if not match:
                raise EditionContentError(f"--assignments names {wanted!r}, which is not an assignment of "
                                          f"{source / 'assignments'} (it has {folders})")
            chosen |= set(match)
    elif course is None:
        chosen = set(folders)  # no course file: the whole course, as before there was one
    else:
        unknown = [a.id for a in course.assessments if a.kind == "assignment" and a.id not in folders]
        if unknown:
            raise EditionContentError(f"{course.path} lists {unknown}, which are not folders of {source / 'assignments'}")
        chosen = set(course.released(when))
    return sorted(chosen | set(previous))  # a later release never takes back what students have


def due_assignments(source: Path, when: datetime) -> list[str]:
    """The assignments whose due instant has passed at ``when`` (none without a course file)."""
    course = load_course(source)
    if course is None:
        return []
    return [a.id for a in course.assessments if a.kind == "assignment" and a.due_by(when)]


def build_edition(out_dir: str | Path, source: str | Path | None = None, *, message: str | None = None,
                  assignments: list[str] | str | None = None, on: date | datetime | None = None,
                  allow_dirty: bool = False, scan_distributions: bool = True, public_url: str | None = None) -> Path:
    """Release the course in ``source`` (default: this repository) into the edition at ``out_dir``.

    Parameters
    ----------
    out_dir : path
        The edition's folder: missing or empty for the first release, else a
        previous edition (its last commit carries the edition marker and it has
        no uncommitted changes).
    source : path, optional
        The instructor's course folder (``lectures/``, ``assignments/``,
        ``quizzes/``, ``course.toml``...); default the one the package was installed from.
    message : str, optional
        The release commit's message (default ``"Release N (date)"``).
    assignments : list of str or "all", optional
        The assignments to ship (folder names or their numbers, ``"01"``);
        default: those ``course.toml`` releases by ``on`` (every one when there
        is no course file). Assignments an earlier release shipped stay.
    on : date or datetime, optional
        The release's date (default now, UTC): what is released and what is due.
    allow_dirty : bool
        Release from a tree with uncommitted changes (recorded as ``<commit>-dirty``).
    scan_distributions : bool
        Also build the staged edition's wheel and sdist (setuptools, offline)
        and scan every file in them (default; ``False`` only where a test
        releases many times and another test covers the build).
    public_url : str, optional
        The edition's public GitHub repository (``https://github.com/OWNER/REPO``):
        its README gets Binder and Colab buttons and each lecture a first cell
        that installs the course on Colab (:mod:`.binder`). Kept in the marker,
        so later releases keep it; default: the previous release's (none at first).

    Returns
    -------
    Path
        ``out_dir``, now holding the new release checked out (branch ``main``).

    Raises
    ------
    NotAnEdition
        ``out_dir`` is neither empty nor a previous edition (nothing is written).
    DirtySource
        ``source`` has uncommitted changes and ``allow_dirty`` is false.
    ReleaseLeak
        The staged release holds a solution line not yet due, a hidden test, a
        quiz key or a grading file (nothing is committed; each leak names file and line).
    """
    if source is None:
        from umirobot_edu.course.launcher import course_root

        source = course_root()
    source, out = Path(source).resolve(), Path(out_dir).absolute()
    if out.resolve() == source or out.resolve() in source.parents:
        raise NotAnEdition(f"{out} is (or holds) the instructor's course folder {source}, not an edition")
    previous = repo.open_edition(out)
    commit = source_commit(source, allow_dirty)
    number = previous.marker.get("release", 0) + 1
    when = _utc(on)
    shipped = released_assignments(source, when, assignments, previous.marker.get("assignments", []))
    course = load_course(source)
    release = {"release": number, "released_at": when.isoformat(), "assignments": shipped,
               "source_commit": commit, "quiz_mode": course.quiz_mode if course else "local"}
    public_url = public_url or previous.marker.get("public_url")
    if public_url is not None:
        github_repository(public_url)  # a ValueError before anything is written
        release["public_url"] = public_url
    with tempfile.TemporaryDirectory(prefix="umirobot-edition-") as staging:
        stage_edition(source, Path(staging), release, shipped)
        secrets = instructor_secrets(source, due_assignments(source, when))
        leaks = scan(folder_files(Path(staging)), secrets)
        if release["quiz_mode"] == "hub":  # graded on the hub: a local quiz file would hand out every answer
            leaks += [Leak(path, "a local quiz file (salted answer hashes) in an edition whose quizzes the hub "
                                 "grades (course.toml quiz_mode = \"hub\")")
                      for path, data in folder_files(Path(staging))
                      if path.endswith(".quiz.json") and b'"salt"' in data]
        if not leaks and scan_distributions:  # what `pip install` of the edition gives: its wheel and sdist
            with tempfile.TemporaryDirectory(prefix="umirobot-edition-dist-") as dist:
                for archive in build_distributions(Path(staging), Path(dist)):
                    leaks += scan(archive_files(archive), secrets)
        if leaks:
            shown = "\n  ".join(map(str, leaks[:20]))
            raise ReleaseLeak(f"the release would give students {len(leaks)} secret(s); nothing was committed:\n"
                              f"  {shown}")
        text = message or f"Release {number} ({when:%Y-%m-%d})"
        text += (f"\n\nInstructor commit: {commit or 'none (not a git repository; --allow-dirty)'}\n"
                 f"Assignments: {', '.join(shipped) or 'none yet'}\n")
        repo.commit_staging(out, Path(staging), previous, text)
    return out


def check_edition(out_dir: str | Path, source: str | Path | None = None,
                  on: date | datetime | None = None) -> list[Leak]:
    """Every secret of ``source`` found in any blob of the edition's whole history (empty: none).

    A solution counts as secret until its assignment is due at ``on`` (default now).
    """
    if source is None:
        from umirobot_edu.course.launcher import course_root

        source = course_root()
    if repo.open_edition(Path(out_dir)).commit is None:  # refuses a folder that is not an edition
        raise NotAnEdition(f"{out_dir} holds no edition yet (release into it first)")
    source = Path(source)
    return scan(history_blobs(Path(out_dir)), instructor_secrets(source, due_assignments(source, _utc(on))))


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
    parser.add_argument("--assignments", default=None, metavar="01,02|all",
                        help="ship these assignments (numbers or folder names) instead of those course.toml "
                             "has released by the release's date")
    parser.add_argument("--date", default=None, metavar="YYYY-MM-DD",
                        help="the release's date (default today, UTC): what course.toml has released and what is due")
    parser.add_argument("--public-url", default=None, metavar="https://github.com/OWNER/REPO",
                        help="the edition's public GitHub repository: Binder and Colab buttons in its README and "
                             "a Colab install cell in each lecture (kept for later releases)")
    parser.add_argument("--allow-dirty", action="store_true",
                        help="release from uncommitted changes (the commit message says so)")
    args = parser.parse_args(argv)
    try:
        on = date.fromisoformat(args.date) if args.date else None
    except ValueError:
        print(f"umirobot-edu {command}: --date {args.date!r} is not a date like 2027-03-15", file=sys.stderr)
        return 2
    chosen = None
    if args.assignments:
        chosen = ALL if args.assignments == ALL else [a.strip() for a in args.assignments.split(",") if a.strip()]
    try:
        if args.check:
            leaks = check_edition(args.out, args.source, on)
            for leak in leaks:
                print(f"LEAK {leak}")
            print(f"{args.out}: {len(leaks)} secret(s) in the edition's history")
            return 1 if leaks else 0
        out = build_edition(args.out, args.source, message=args.message, assignments=chosen, on=on,
                            allow_dirty=args.allow_dirty, public_url=args.public_url)
    except (NotAnEdition, ReleaseLeak, EditionContentError, GitError, DirtySource, CourseFileError, ValueError) as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2
    head = repo.git(out, "log", "-1", "--format=%h %s")
    marker = repo.open_edition(out).marker
    print(f"edition: {out}\ncommit: {head}\nfrom instructor commit: {marker.get('source_commit')}\n"
          f"assignments: {', '.join(marker.get('assignments', [])) or 'none released yet'}\n"
          f"students: git clone {out}  (or git pull in their clone)")
    return 0


def build_distributions(project: Path, out: Path) -> list[Path]:
    """Build ``project``'s sdist and wheel into ``out`` with its PEP 517 backend (setuptools), offline.

    Built from a copy of ``project`` (without ``.git``), so the build's own
    ``build/`` and ``*.egg-info`` folders never reach the project; one
    process per hook, as a build frontend calls them. Raises ``RuntimeError``
    with the backend's output if a build fails.
    """
    out.mkdir(parents=True, exist_ok=True)
    built = []
    with tempfile.TemporaryDirectory(prefix="umirobot-dist-") as tmp:
        copy = Path(tmp) / "src"
        shutil.copytree(project, copy, ignore=shutil.ignore_patterns(".git"))
        for hook in ("build_sdist", "build_wheel"):
            # the name on a line of its own: setuptools logs to stdout too
            code = f"import sys, setuptools.build_meta as b; print('\\nUMIROBOT-DIST', b.{hook}(sys.argv[1]))"
            run = subprocess.run([sys.executable, "-c", code, str(out.resolve())], cwd=copy, capture_output=True,
                                 text=True)
            names = [line.split()[1] for line in run.stdout.splitlines() if line.startswith("UMIROBOT-DIST ")]
            if run.returncode != 0 or not names or not (out / names[-1]).is_file():
                raise RuntimeError(f"{hook} of the edition in {project} failed:\n{run.stderr[-3000:]}")
            built.append(out / names[-1])
    return built

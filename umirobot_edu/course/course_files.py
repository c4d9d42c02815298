"""Where the course's files are: a folder named, a clone of the repository, or the copy in the wheel.

The course is more than the library: thirteen lecture notebooks (and the
on-demand ones in ``lectures/on_demand/``) and their
exercise catalogues, the quizzes' student files, the firmware sketch and the
emulator's harness. A clone of the repository (or of the student edition)
holds them beside the package; a wheel carries them inside it, in
:data:`PACKAGED_DIR`, written there when the wheel is built
(:func:`stage_course`, called by ``setup.py``). :func:`course_root` finds
them, in this order:

1. the folder given (``umirobot-edu lab --course DIR``) or in ``$UMIROBOT_COURSE``;
2. the repository the package sits in (a clone, ``pip install -e .``);
3. the copy inside the installed package (``pip install umirobot_edu-*.whl``).

This module imports only the standard library at module level: ``setup.py``
loads it by path in the wheel's build environment, where numpy is not installed.
"""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

__all__ = ["PACKAGED_DIR", "ENV_COURSE", "ON_DEMAND_DIR", "QUIZ_NAME_GLOBS", "CourseFilesError", "course_root", "packaged_course", "source_tree",
           "missing_course_files", "stage_course", "student_quiz_files", "user_cache_dir"]

#: the course's folder inside the installed package (what the wheel carries)
PACKAGED_DIR = "_course"
#: the environment variable naming another course folder
ENV_COURSE = "UMIROBOT_COURSE"
#: the lectures' own files beside the notebooks (figures, meshes, data)
LECTURE_ASSETS = (".ipynb", ".stl", ".png", ".svg", ".md", ".csv", ".json")
#: the firmware's files a build and the emulator need: the sketch and the simavr harness
FIRMWARE_SUFFIXES = (".ino", ".cpp", ".c", ".h", ".md")
#: the number of lecture notebooks a complete course has (the weekly ones, ``lectures/NN_*.ipynb``)
N_LECTURES = 13
#: the on-demand lectures' folder, ``lectures/on_demand/L_name.ipynb`` (``L`` a capital letter): topics that
#: depend on the students' background, outside the weekly sequence, with a formative quiz each
ON_DEMAND_DIR = "on_demand"
#: the quizzes' names: a weekly lecture's two-digit number or an on-demand lecture's letter, then ``_name``
QUIZ_NAME_GLOBS = ("[0-9][0-9]_*", "[A-Z]_*")

_PACKAGE = Path(__file__).resolve().parents[1]  # .../umirobot_edu


class CourseFilesError(FileNotFoundError):
    """The course's files are not where they were looked for (the message says where and what to do)."""


def source_tree() -> Path | None:
    """The repository the package sits in (a clone; ``pip install -e .``), or ``None`` in a wheel's install."""
    root = _PACKAGE.parent
    return root if (root / "lectures").is_dir() and (root / "pyproject.toml").is_file() else None


def packaged_course() -> Path:
    """The course's folder inside the installed package (it exists only in a wheel's install)."""
    return _PACKAGE / PACKAGED_DIR


def course_root(explicit: str | os.PathLike | None = None) -> Path:
    """The folder holding ``lectures/``, ``quizzes/`` and ``firmware/`` (see the module's order).

    Raises
    ------
    CourseFilesError
        If ``explicit`` (or ``$UMIROBOT_COURSE``) has no ``lectures/``, or no
        course is found at all; the message names where it looked.
    """
    named = explicit if explicit is not None else os.environ.get(ENV_COURSE) or None
    if named is not None:
        root = Path(named).expanduser().resolve()
        if not (root / "lectures").is_dir():
            source = "--course" if explicit is not None else f"${ENV_COURSE}"
            raise CourseFilesError(f"{source} names {root}, which has no lectures/ folder; expected a clone of "
                                   "the course (or of its student edition), or leave it out to use the installed one")
        return root
    for root in (source_tree(), packaged_course()):
        if root is not None and (root / "lectures").is_dir():
            return root
    raise CourseFilesError(
        f"the course's files are not installed: neither {_PACKAGE.parent / 'lectures'} (a clone) nor "
        f"{packaged_course() / 'lectures'} (the wheel's copy) exists. Install the course's wheel "
        f"(pip install umirobot_edu-<version>-py3-none-any.whl), or name a clone with --course DIR or ${ENV_COURSE}")


def missing_course_files(root: Path) -> list[str]:
    """What a complete course folder lacks (relative paths, one line each); empty when it is complete."""
    root = Path(root)
    missing = []
    lectures = sorted((root / "lectures").glob("[0-9][0-9]_*.ipynb"))
    if len(lectures) != N_LECTURES:
        missing.append(f"lectures/: {len(lectures)} lecture notebooks, expected {N_LECTURES}")
    on_demand = sorted((root / "lectures" / ON_DEMAND_DIR).glob("[A-Z]_*.ipynb"))
    for nb in lectures + on_demand:
        catalogue = root / "lectures" / "lecture_checks" / f"lecture_{nb.name.split('_')[0]}.py"
        if not catalogue.is_file():
            missing.append(catalogue.relative_to(root).as_posix())
    if not (root / "lectures" / "lecture_checks" / "__init__.py").is_file():
        missing.append("lectures/lecture_checks/__init__.py")
    quizzes = root / "quizzes"
    if not [f for pattern in QUIZ_NAME_GLOBS for f in [*quizzes.glob(f"{pattern}.quiz.json"), *quizzes.glob(f"{pattern}.md")]]:
        missing.append("quizzes/: no quiz files")
    for rel in ("firmware/UMIRobot/UMIRobot.ino", "firmware/emulator/umirobot_sim.c"):
        if not (root / rel).is_file():
            missing.append(rel)
    return missing


def _copy(src: Path, dst: Path, written: list[str], out: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)
    written.append(dst.relative_to(out).as_posix())


def stage_course(root: str | os.PathLike, out: str | os.PathLike) -> list[str]:
    """Write the course's student files from the tree ``root`` into ``out``; return them (relative paths).

    What a wheel carries: the lectures (the on-demand ones in ``lectures/on_demand/``)
    with their assets and exercise catalogues; each quiz's student file (from an instructor's ``NN_name.md``,
    salted hashes only, never the key; an edition's ``.quiz.json`` as it is);
    the student edition's released assignments (folders with an
    ``assignment.json`` and no instructor ``manifest.json``: never a solution);
    the firmware sketch and the emulator's harness.

    Raises
    ------
    CourseFilesError
        If ``root`` has no ``lectures/``, or ``out`` exists and is not empty.
    """
    root, out = Path(root), Path(out)
    if not (root / "lectures").is_dir():
        raise CourseFilesError(f"{root} has no lectures/ folder: it is not a course tree")
    if out.exists() and any(out.iterdir()):
        raise CourseFilesError(f"{out} is not empty: the course is staged into a new folder")
    written: list[str] = []
    for folder in ("lectures", f"lectures/{ON_DEMAND_DIR}"):
        for f in sorted((root / folder).iterdir()) if (root / folder).is_dir() else []:
            if f.is_file() and f.suffix in LECTURE_ASSETS:
                _copy(f, out / folder / f.name, written, out)
    for f in sorted((root / "lectures" / "lecture_checks").glob("*.py")):
        _copy(f, out / "lectures" / "lecture_checks" / f.name, written, out)
    for f in student_quiz_files(root / "quizzes", out / "quizzes"):
        if f.parent == out / "quizzes":  # written there from the instructor's source
            written.append(f.relative_to(out).as_posix())
        else:  # an edition's own student file
            _copy(f, out / "quizzes" / f.name, written, out)
    assignments = root / "assignments"
    for folder in sorted(assignments.iterdir()) if assignments.is_dir() else []:
        if (folder / "assignment.json").is_file() and not (folder / "manifest.json").is_file():
            for f in sorted(folder.iterdir()):
                if f.is_file() and not f.name.startswith("."):
                    _copy(f, out / "assignments" / folder.name / f.name, written, out)
    for sub in ("UMIRobot", "emulator"):
        for f in sorted((root / "firmware" / sub).glob("*")):
            if f.is_file() and f.suffix in FIRMWARE_SUFFIXES:
                _copy(f, out / "firmware" / sub / f.name, written, out)
    if (root / "firmware" / "README.md").is_file():
        _copy(root / "firmware" / "README.md", out / "firmware" / "README.md", written, out)
    return written


def student_quiz_files(quizzes: Path, out: Path) -> list[Path]:
    """Each quiz's student file: written into ``out`` from an instructor's ``NN_name.md`` (salted hashes,
    never the key), or an edition's ``NN_name.quiz.json`` where it is. The launcher and the wheel both use it."""
    from umirobot_edu.course.quiz.student import STUDENT_SUFFIX, write_student_quizzes  # standard library only

    found: list[Path] = []
    if quizzes.is_dir() and any(f for pattern in QUIZ_NAME_GLOBS for f in quizzes.glob(f"{pattern}.md")):
        write_student_quizzes(quizzes, out)
        found = [f for pattern in QUIZ_NAME_GLOBS for f in sorted(out.glob(f"{pattern}{STUDENT_SUFFIX}"))]
    return found + [f for pattern in QUIZ_NAME_GLOBS for f in sorted(quizzes.glob(f"{pattern}{STUDENT_SUFFIX}"))]


def user_cache_dir(platform: str | None = None) -> Path:
    """This user's cache folder for the course (firmware builds from a wheel's install), per system.

    Windows ``%LOCALAPPDATA%\\umirobot-edu\\Cache``, macOS
    ``~/Library/Caches/umirobot-edu``, elsewhere ``$XDG_CACHE_HOME/umirobot-edu``
    (``~/.cache/umirobot-edu``); ``$UMIROBOT_CACHE`` overrides all three.
    """
    if os.environ.get("UMIROBOT_CACHE"):
        return Path(os.environ["UMIROBOT_CACHE"]).expanduser()
    platform = platform or sys.platform
    if platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or str(Path.home() / "AppData" / "Local")
        return Path(base) / "umirobot-edu" / "Cache"
    if platform == "darwin":
        return Path.home() / "Library" / "Caches" / "umirobot-edu"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "umirobot-edu"

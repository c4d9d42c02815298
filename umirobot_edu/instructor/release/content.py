"""What the student edition holds: the files of one release, written into a clean staging folder.

Everything is chosen by an allow-list (never "the repository minus the
secrets"): the library, the lectures with their exercise catalogues, the
firmware sources, the docs, the students' tests (:data:`STUDENT_TESTS`), the
image's install files (so a JupyterHub can be built from the edition), its
``binder/`` folder (written here, :mod:`.binder`: this repository has none), and,
made by the course's own machinery, the student version of each assignment
(:func:`..grading.commands.student_notebook`: no solution region, no
instructor-only cell, outputs cleared) and each quiz's student file
(:func:`umirobot_edu.course.quiz.student.write_student_quizzes`: no key in clear). The hidden
tests, the manifests (seed, hidden test names and weights), the grading
bundles, the autograder zips and the quiz sources never enter the staging
folder.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import nbformat

from umirobot_edu.course.course_files import FIRMWARE_SUFFIXES, LECTURE_ASSETS, ON_DEMAND_DIR
from umirobot_edu.instructor.release import binder, docs

#: the marker that makes a folder an edition: ``repo`` refuses any other folder
MARKER = ".umirobot-edition.json"
EDITION_FORMAT = "umirobot-edu-student-edition"
#: the public description of an assignment in the edition (the launcher reads it)
STUDENT_ASSIGNMENT = "assignment.json"
STUDENT_ASSIGNMENT_FORMAT = "umirobot-edu-assignment-student"

#: the library's tests that make sense for students: they need no solution, no hidden test,
#: no quiz source and no deployment secret (grading, quiz, hub and layout tests stay here)
STUDENT_TESTS = (
    "test_quaternion.py", "test_kinematics.py", "test_urdf.py",
    "test_control.py", "test_control_cvxpy.py", "test_control_fast.py", "test_control_limits.py",
    "test_arm.py", "test_sim.py", "test_protocol.py", "test_serial_arm.py", "test_serial_pacing.py",
    "test_shared_arm.py", "test_shared_arm_peers.py", "test_remote.py", "test_emulator_e2e.py",
    "test_firmware_core.py", "test_firmware_avr.py",
    "test_calibration.py", "test_teleop.py", "test_recording.py",
    "test_viz.py", "test_viz_browser.py", "test_widgets.py", "test_lab_e2e.py",
    "test_selfcheck.py", "test_course.py", "test_cli.py", "test_handin.py",
    "test_estop.py", "test_serial_board.py", "test_firmware_original.py", "test_widget_view.py",
    "test_on_demand.py", "test_book.py",
)
#: the tests that stay here: they grade with the solutions, read the quiz sources or the
#: instructor tree, or build the edition (tests/test_release.py checks every test file is in one list)
INSTRUCTOR_TESTS = (
    "test_grading.py", "test_grading_assignments.py", "test_grading_references.py", "test_gradebook.py",
    "test_quiz_format.py", "test_quiz_student.py", "test_quiz_grade.py", "test_quiz_export.py",
    "test_quiz_keys.py", "test_lectures.py", "test_layout.py", "test_hub.py", "test_hub_deploy.py", "test_hub_service.py",
    "test_hub_load.py", "test_release.py", "test_grading_no_library.py", "test_grading_seccomp.py",
    "test_grading_folders.py", "test_similarity.py", "test_hub_demo_auth.py", "test_quiz_hub_mode.py",
    "test_assignment_policy.py", "test_hub_quotas.py", "test_hub_feedback.py", "test_grading_fairness.py", "test_joint_names.py",
    "test_wheel.py", "test_pythons.py", "test_term.py",
    "test_course_launcher.py",  # it also tests the grading's POSIX guards, which the edition has not
    "test_licences.py",  # it builds a wheel from this tree's pyproject.toml and reads the instructor README
    "test_challenge.py",  # the hub service's challenge and survey, the instructor's results and report
    "test_binder.py",  # it stages the edition to render and run its binder/ (which only the edition has)
)
#: what those tests import from beside them (and the figure audit conftest.py gives the lectures' kernels)
TEST_HELPERS = ("conftest.py", "fake_board.py", "waiting.py", "state_checks.py",
                "figure_audit/umirobot_figure_audit.py")

#: top-level files copied as they are; ``README.md`` is the edition's own (see :mod:`.docs`) and
#: ``pyproject.toml`` is written without its instructor tables (:func:`edition_pyproject`);
#: ``course.py`` is the launcher on every system (``./course`` runs it), ``.gitattributes`` keeps
#: both LF in a Windows checkout; ``CITATION.cff`` and ``CHANGELOG.md`` as the instructor's (``LICENSES/`` below)
TOP_FILES = ("course", "course.py", "LICENSE", ".gitignore", ".gitattributes", "CITATION.cff", "CHANGELOG.md",
             "setup.py")  # setup.py: the build hook that makes the edition's wheel the course too
#: ``MANIFEST.in`` is the instructor's plus the released assignments (:func:`edition_manifest`)
WRITTEN_TOP_FILES = ("pyproject.toml", "MANIFEST.in")
#: folders copied whole (with these suffixes), never their build output or caches
TREES: dict[str, tuple[str, ...]] = {
    "umirobot_edu": (".py", ".json", ".typed", ".js"),
    "firmware": FIRMWARE_SUFFIXES,
    "docs": (".md", ".png", ".svg"),
    "LICENSES": (".txt",),  # the licence texts pyproject.toml's license-files names (LICENSE is in TOP_FILES)
    "deploy/jupyterhub/image": ("",),  # requirements.txt, apt.txt, postBuild, Dockerfile
    "book": (".yml",),  # the lectures as a website: `umirobot-edu book` reads _config.yml and _toc.yml
}
#: single files the edition ships as they are: Zero to JupyterHub's values, which docs/deploy.md's Kubernetes
#: steps edit in the edition (the one-machine hub runs from the instructor's checkout: its
#: jupyterhub_config.py needs umirobot_edu.instructor, which no edition holds)
FILES = ("deploy/jupyterhub/values.yaml",)
#: repo2docker's folder (mybinder.org): written by :func:`stage_edition`, in the edition only (the solutions are here)
BINDER_DIR = "binder"
#: the instructor's package (this module's grandparent): in no edition, whatever it holds
INSTRUCTOR_MODULE = __name__.rsplit(".", 2)[0]
INSTRUCTOR_PACKAGE = INSTRUCTOR_MODULE.replace(".", "/")
#: never copied, whatever their suffix: build output and caches
SKIPPED_PARTS = {"__pycache__", "build", ".ipynb_checkpoints", ".pytest_cache", ".hypothesis"}


class EditionContentError(RuntimeError):
    """The instructor tree lacks something the edition needs; ``str()`` names it."""


def _copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy2(src, dst)  # keeps the executable bit of ./course and postBuild


def _copy_tree(root: Path, rel: str, suffixes: tuple[str, ...], staging: Path) -> list[str]:
    base = root / rel
    if not base.is_dir():
        raise EditionContentError(f"{base} is missing: the edition needs it")
    written = []
    for path in sorted(base.rglob("*")):
        parts = set(path.relative_to(root).parts)
        if not path.is_file() or parts & SKIPPED_PARTS or any(p.endswith(".egg-info") for p in parts):
            continue
        if suffixes != ("",) and path.suffix not in suffixes:
            continue
        target = path.relative_to(root).as_posix()
        if target.startswith(INSTRUCTOR_PACKAGE + "/"):
            continue
        _copy(path, staging / target)
        written.append(target)
    return written


def edition_pyproject(text: str) -> str:
    """The instructor's ``pyproject.toml`` without its tables that name the instructor's package.

    The edition installs the same distribution, minus ``umirobot_edu.instructor``:
    an entry point naming it (the launcher's plug for student versions) would
    point at a module the edition does not have. Raises
    :class:`EditionContentError` if the package is still named outside such a table.
    """
    text = _without_instructor_extra(text)
    tables: list[list[str]] = [[]]  # the lines before the first header, then one list per [table]
    for line in text.splitlines(keepends=True):
        if line.startswith("["):
            tables.append([])
        tables[-1].append(line)
    kept = [line for i, table in enumerate(tables) if i == 0 or not any(INSTRUCTOR_MODULE in x for x in table)
            for line in table]
    out = "".join(kept).rstrip("\n") + "\n"
    if INSTRUCTOR_MODULE in out:
        raise EditionContentError(f"pyproject.toml names {INSTRUCTOR_MODULE} outside a table of its own; "
                                  "the edition cannot drop it: move it into a table of its own")
    return out


def edition_manifest(text: str) -> str:
    """The instructor's ``MANIFEST.in`` plus the edition's assignments (student versions only).

    The instructor's sdist leaves the assignments out (solutions, hidden
    tests); the edition's folders hold only what students get, and its wheel,
    built from its sdist, carries them (``course/course_files.stage_course``).
    """
    return text.rstrip("\n") + "\n# the edition: its released assignments, student versions only\ngraft assignments\n"


#: the extra of the instructor's own dependencies (grading, similarity, the course file): not the edition's
INSTRUCTOR_EXTRA = "instructor"


def _without_instructor_extra(text: str) -> str:
    """``text`` without the ``instructor = [...]`` extra and the comment lines just above it."""
    lines = text.splitlines(keepends=True)
    start = next((i for i, line in enumerate(lines) if line.startswith(f"{INSTRUCTOR_EXTRA} = [")), None)
    if start is None:
        return text
    end = next((i for i in range(start, len(lines)) if lines[i].rstrip().endswith("]")
                and not lines[i].lstrip().startswith("#") and (i > start or lines[i].count("[") == 1)), None)
    if end is None:
        raise EditionContentError(f"pyproject.toml: the {INSTRUCTOR_EXTRA!r} extra has no closing ']'")
    while start > 0 and lines[start - 1].lstrip().startswith("#"):
        start -= 1  # its comment goes with it
    return "".join(lines[:start] + lines[end + 1:])


def _lectures(root: Path, staging: Path, public_url: str | None = None) -> list[str]:
    written = []
    for path in sorted([*(root / "lectures").glob("*"), *(root / "lectures" / ON_DEMAND_DIR).glob("*")]):
        if path.is_file() and path.suffix in LECTURE_ASSETS:
            nb_rel = path.relative_to(root).as_posix()  # lectures/NN_name or lectures/on_demand/L_name
            if path.suffix == ".ipynb":
                from umirobot_edu.course.launcher import with_course_kernel

                # shipped without outputs, whatever the instructor's copy holds, naming the course's kernel
                nb = with_course_kernel(nbformat.read(str(path), as_version=4))
                nb = binder.with_colab_cell(nb, public_url)  # Colab installs the course (binder.colab_cell)
                for cell in nb.cells:
                    if cell.cell_type == "code":
                        cell.outputs, cell.execution_count = [], None
                (staging / nb_rel).parent.mkdir(parents=True, exist_ok=True)
                nbformat.write(nb, str(staging / nb_rel))
            else:
                _copy(path, staging / nb_rel)
            written.append(nb_rel)
    # the exercises' catalogues: every lecture does `from lecture_checks import check`
    return written + _copy_tree(root, "lectures/lecture_checks", (".py",), staging)


def _assignments(root: Path, staging: Path, chosen: list[str] | None = None) -> list[str]:
    """Each released assignment's student files and public description (never the manifest).

    ``chosen`` names the assignment folders to ship (``None``: every one).
    """
    from umirobot_edu.instructor.grading.commands import write_student_files
    from umirobot_edu.instructor.grading.runner import Assignment

    written = []
    sources = sorted(p for p in (root / "assignments").iterdir() if (p / "manifest.json").is_file())
    unknown = sorted(set(chosen or ()) - {p.name for p in sources})
    if unknown:
        raise EditionContentError(f"no assignment {unknown} in {root / 'assignments'} "
                                  f"(it has {[p.name for p in sources]})")
    for src in sources:
        if chosen is not None and src.name not in chosen:
            continue
        assignment = Assignment.load(src)
        folder = staging / "assignments" / src.name
        files = write_student_files(assignment, folder)
        public = {"format": STUDENT_ASSIGNMENT_FORMAT, "name": assignment.name, "title": assignment.title,
                  "notebook": assignment.notebook.name, "files": [f.name for f in files],
                  "functions": assignment.functions, "forbidden_imports": assignment.forbidden_imports}
        (folder / STUDENT_ASSIGNMENT).write_text(json.dumps(public, indent=1) + "\n")
        written += [f"assignments/{src.name}/{f.name}" for f in files]
        written.append(f"assignments/{src.name}/{STUDENT_ASSIGNMENT}")
    (staging / "assignments").mkdir(parents=True, exist_ok=True)  # before the first release date: none yet
    (staging / "assignments" / "README.md").write_text(docs.ASSIGNMENTS_README)
    return written + ["assignments/README.md"]


def _quizzes(root: Path, staging: Path, quiz_mode: str = "local") -> list[str]:
    """The quizzes' student files: ``hub`` files (no trace of an answer) when the hub's service grades them."""
    from umirobot_edu.course.quiz.student import hub_text, load_student_quiz, write_student_quizzes

    report = write_student_quizzes(root / "quizzes", staging / "quizzes")
    if quiz_mode == "hub":
        for path in report.written:
            if path.name.endswith(".quiz.json"):
                path.write_text(hub_text(load_student_quiz(path)), encoding="utf-8")
    (staging / "quizzes" / "README.md").write_text(docs.QUIZZES_README_HUB if quiz_mode == "hub"
                                                   else docs.QUIZZES_README)
    return sorted(p.relative_to(staging).as_posix() for p in report.written) + ["quizzes/README.md"]


def _tests(root: Path, staging: Path) -> list[str]:
    missing = [n for n in STUDENT_TESTS + TEST_HELPERS if not (root / "tests" / n).is_file()]
    if missing:
        raise EditionContentError(f"the students' tests {missing} are not in {root / 'tests'}; "
                                  "update STUDENT_TESTS in umirobot_edu/instructor/release/content.py")
    for name in STUDENT_TESTS + TEST_HELPERS:
        _copy(root / "tests" / name, staging / "tests" / name)
    return [f"tests/{n}" for n in STUDENT_TESTS + TEST_HELPERS]


def _binder(staging: Path, quiz_mode: str) -> list[str]:
    """The edition's ``binder/`` (:func:`.binder.binder_files`): written here, never a folder of this repository."""
    written = []
    for name, (text, mode) in binder.binder_files(quiz_mode).items():
        path = staging / BINDER_DIR / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        path.chmod(mode)
        written.append(f"{BINDER_DIR}/{name}")
    return written


def stage_edition(root: Path, staging: Path, release: dict, assignments: list[str] | None = None) -> list[str]:
    """Write one release of the edition into the empty folder ``staging``; return its files.

    ``release`` is the marker's content (``repo`` numbers releases);
    ``assignments`` the assignment folders released (``None``: all).
    """
    root, staging = Path(root), Path(staging)
    if any(staging.iterdir()):
        raise EditionContentError(f"the staging folder {staging} is not empty")
    missing = [root / name for name in TOP_FILES + WRITTEN_TOP_FILES if not (root / name).is_file()]
    if missing:
        raise EditionContentError(f"{missing[0]} is missing: the edition needs it")
    for name in TOP_FILES:
        _copy(root / name, staging / name)
    (staging / "pyproject.toml").write_text(edition_pyproject((root / "pyproject.toml").read_text()))
    (staging / "MANIFEST.in").write_text(edition_manifest((root / "MANIFEST.in").read_text()))
    written = [*TOP_FILES, *WRITTEN_TOP_FILES]
    public_url = release.get("public_url")  # the edition on GitHub: its Binder and Colab buttons
    (staging / "README.md").write_text(docs.edition_readme(binder.readme_section(public_url)))
    written.append("README.md")
    written += _binder(staging, release.get("quiz_mode", "local"))
    for rel, suffixes in TREES.items():
        written += _copy_tree(root, rel, suffixes, staging)
    for rel in FILES:
        if not (root / rel).is_file():
            raise EditionContentError(f"{root / rel} is missing: the edition needs it")
        _copy(root / rel, staging / rel)
        written.append(rel)
    written += _lectures(root, staging, public_url) + _assignments(root, staging, assignments)
    written += _quizzes(root, staging, release.get("quiz_mode", "local"))  # the course file's quiz_mode
    written += _tests(root, staging)
    (staging / MARKER).write_text(json.dumps({"format": EDITION_FORMAT, **release}, indent=1) + "\n")
    written.append(MARKER)
    return sorted(written)

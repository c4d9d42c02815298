"""The course launcher: the student's workspace, the course index, ``doctor``.

``python -m umirobot_edu`` (``umirobot-edu lab``) copies the course into the
student's own workspace (default ``~/umirobot-course``, or ``--workspace``, or
the ``UMIROBOT_WORKSPACE`` environment variable) and opens JupyterLab there at
the course index.

Copying never loses a student's work. The workspace keeps a manifest
(``.umirobot-course.json``) of the hash of every file as the course installed
it. On each run a file is

* **added** when the workspace lacks it,
* **updated** when the course changed it and the student did not (the file
  still has the hash the course installed),
* **kept** when the student changed it (its hash differs from the manifest),
  and reported, so a newer course version never overwrites a student's notebook.

A notebook is compared by its cells' sources, not its bytes: JupyterLab
rewrites a notebook's metadata (the kernel's ``language_info``) when it opens
it and autosaves that, and running cells saves outputs. The manifest also
keeps a digest of each installed notebook's cell sources (type and source of
every cell, in order); a notebook whose sources still equal the installed
ones, however its metadata, outputs or execution counts changed, was not
edited by the student and is updated when the course changes it.
Every notebook the course ships carries the course's kernel
(:data:`COURSE_NOTEBOOK_METADATA`), so JupyterLab never asks "Select Kernel".

JupyterLab runs with the workspace's own user settings (``.jupyterlab/user-settings``:
no "fetch Jupyter news?" pop-up over the course index) and, as root (Docker,
Colab, WSL), with ``--allow-root``, which the launcher says it passes. The index
links only to files the workspace holds.
"""
from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import nbformat

from umirobot_edu.course import course_files
from umirobot_edu.course.course_files import ENV_COURSE, CourseFilesError
from umirobot_edu.course.safe_files import write_atomic

MANIFEST = ".umirobot-course.json"
INDEX = "index.ipynb"

#: The kernel every shipped notebook names (ipykernel's default kernelspec, what ``pip install
#: ipykernel`` installs): with it JupyterLab starts the kernel instead of asking "Select Kernel"
#: and marking a fresh notebook changed.
COURSE_KERNELSPEC: dict[str, str] = {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}
#: The notebook-level metadata shipped notebooks carry (the kernelspec and the language's name).
COURSE_NOTEBOOK_METADATA: dict[str, dict] = {"kernelspec": COURSE_KERNELSPEC, "language_info": {"name": "python"}}

#: (number, file stem, title, goals) of the thirteen lectures
LECTURES: list[tuple[int, str, str, str]] = [
    (1, "01_welcome_and_the_kit", "Welcome and the kit", "the course, the challenge and its judging, the kit, safety, sim and real arm"),
    (2, "02_servo_motors", "Servo motors", "PWM at 50 Hz, pulse width to angle, MG996R vs SG90, slewing"),
    (3, "03_electronics_and_arduino", "Electronics and Arduino programming", "the shield, power, ADC, pull-ups, the firmware loop and protocol"),
    (4, "04_master_interfaces", "Master interfaces and configuration-space control", "potentiometer masters, calibration, deadband, filtering"),
    (5, "05_cad_for_grippers", "CAD for grippers", "gripper constraints, a parametric STL gripper, a torque budget"),
    (6, "06_rotations", "Rotations", "rotation matrices, axis-angle, Euler angles and gimbal lock"),
    (7, "07_quaternions", "Quaternions", "Hamilton product, composition order, rotating vectors, double cover, slerp, H+/H-, vec4"),
    (8, "08_dh_forward_kinematics", "DH convention and forward kinematics", "the UMIRobot's DH table, FK symbolically and numerically, the workspace"),
    (9, "09_differential_kinematics", "Differential kinematics", "translation and rotation Jacobians, singularities, manipulability"),
    (10, "10_task_space_control", "Task-space control without constraints", "pseudo-inverse and damped least squares, and their joint-limit problem"),
    (11, "11_quaternion_errors", "Quaternion errors and orientation control", "the switching error and the double cover, alpha"),
    (12, "12_constrained_control_qp", "Constrained control as a QP", "the paper's QP (with the working code's error Jacobian) in cvxpy, joint limits, quadprog's speed"),
    (13, "13_teleoperation_challenge", "Task-space teleoperation and the challenge", "the teleoperation loop, latency, recording, judging"),
]

#: (letter, file stem, title, goals) of the on-demand lectures, ``lectures/on_demand/<stem>.ipynb``: topics that
#: depend on the students' background (the paper's course taught some on demand), each with a formative quiz
ON_DEMAND: list[tuple[str, str, str, str]] = [
    ("A", "A_inverse_kinematics", "Inverse kinematics of the UMIRobot",
     "the wrist point in closed form with its branches, the reachable orientations, damped Gauss-Newton, "
     "the QP as IK with limits, where the cake can be"),
    ("B", "B_angular_velocity", "Angular velocity and the geometric Jacobian",
     "omega from the quaternion rate, the geometric Jacobian from vec4(r_dot) and from the axes, "
     "manipulability, joint speeds for a turn"),
]

#: assignment number -> the lecture it follows
ASSIGNMENT_AFTER_LECTURE: dict[str, int] = {"01": 4, "02": 7, "03": 8, "04": 9, "05": 11, "06": 12}


def course_root(explicit: str | os.PathLike | None = None) -> Path:
    """The folder holding ``lectures/``, ``quizzes/`` and ``firmware/``: named, the clone, or the wheel's copy.

    See :func:`umirobot_edu.course.course_files.course_root` (raises
    :class:`~umirobot_edu.course.course_files.CourseFilesError` naming where it looked).
    """
    return course_files.course_root(explicit)


def default_workspace() -> Path:
    return Path(os.environ.get("UMIROBOT_WORKSPACE", Path.home() / "umirobot-course")).expanduser()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def with_course_kernel(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """``nb`` with the course's kernelspec and language (:data:`COURSE_NOTEBOOK_METADATA`); changed in place.

    Other metadata (e.g. a lecture's own keys) is kept; a ``language_info`` the
    notebook already has keeps its other fields, with ``name`` set to python.
    """
    nb.metadata["kernelspec"] = nbformat.from_dict(dict(COURSE_KERNELSPEC))
    language = dict(nb.metadata.get("language_info") or {})
    language["name"] = COURSE_NOTEBOOK_METADATA["language_info"]["name"]
    nb.metadata["language_info"] = nbformat.from_dict(language)
    return nb


def cell_sources_digest(path: Path) -> str | None:
    """A digest of a notebook's cells (type and source of each, in order); ``None`` if ``path`` is no notebook.

    Two notebooks with the same digest differ at most in metadata, outputs and
    execution counts: nothing a student typed. A file that is not a readable
    notebook (JSON with a ``cells`` list) gets ``None`` and is compared by its bytes.
    """
    if path.suffix != ".ipynb":
        return None
    try:
        cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        # nbformat allows a source as one string or a list of lines: the same text either way
        sources = [[c["cell_type"], c["source"] if isinstance(c["source"], str) else "".join(c["source"])]
                   for c in cells]
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        return None
    return hashlib.sha256(json.dumps(sources).encode("utf-8")).hexdigest()


@dataclass
class SyncReport:
    """What :func:`sync_workspace` did, file by file (paths relative to the workspace)."""

    added: list[str] = field(default_factory=list)
    updated: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)  # changed by the student: left alone
    unchanged: list[str] = field(default_factory=list)

    def summary(self) -> str:
        lines = [
            f"{len(self.added)} added, {len(self.updated)} updated, "
            f"{len(self.unchanged)} unchanged, {len(self.kept)} kept as you changed them"
        ]
        lines += [f"  kept (yours): {p}" for p in self.kept]
        return "\n".join(lines)


#: where the instructor's tools plug in the writer of an assignment's student version (pyproject's
#: ``[project.entry-points]``): the students' library never imports the instructor's, and the
#: student edition, which ships no instructor module, declares no such entry point
STUDENT_VERSION_GROUP = "umirobot_edu.student_versions"


def student_version_maker() -> Callable[[Path, Path], Path] | None:
    """``make(assignment_dir, out_dir) -> folder``, the instructor's writer of a student version, if installed.

    ``folder`` holds exactly the files a student gets for that assignment. ``None``
    where the instructor's tools are not installed (the student edition); then an
    instructor's assignment folder is not installed at all, never as it is.
    """
    entry = next(iter(importlib.metadata.entry_points(group=STUDENT_VERSION_GROUP)), None)
    if entry is None:
        return None
    try:
        return entry.load()
    except ImportError:  # an entry point left by an older install whose module is gone
        return None


def _course_files(root: Path, staging: Path, quiz_mode: str = "local") -> dict[str, Path]:
    """Workspace-relative path -> the file to install, for everything students receive.

    ``quiz_mode="hub"``: each quiz's student file is the hub's (no salt, hash or
    sealed explanation: the hub's quiz service checks the answers).
    """
    _check_quiz_mode(quiz_mode)
    files: dict[str, Path] = {}
    for nb in sorted((root / "lectures").glob("*.ipynb")):
        files[f"lectures/{nb.name}"] = _with_course_kernel_file(nb, staging / "lectures" / nb.name)
    on_demand = f"lectures/{course_files.ON_DEMAND_DIR}"
    for nb in sorted((root / on_demand).glob("*.ipynb")):
        files[f"{on_demand}/{nb.name}"] = _with_course_kernel_file(nb, staging / on_demand / nb.name)
    for extra in sorted((root / "lectures").glob("*")):
        if extra.is_file() and extra.suffix in course_files.LECTURE_ASSETS and extra.suffix != ".ipynb":
            files[f"lectures/{extra.name}"] = extra
    # the exercises' catalogues: the lectures do `from lecture_checks import check`
    for catalogue in sorted((root / "lectures" / "lecture_checks").glob("*.py")):
        files[f"lectures/lecture_checks/{catalogue.name}"] = catalogue
    # assignments: only the student version (no solutions, no hidden tests)
    assignments = root / "assignments"
    if assignments.is_dir():
        # an instructor's folder (manifest.json: solutions, hidden tests) is never copied as it is; the
        # instructor's tools, when installed, write its student version (an edition has none of these)
        make_student_version = student_version_maker()
        instructor_sources = sorted(p for p in assignments.iterdir() if (p / "manifest.json").is_file())
        for src in instructor_sources if make_student_version else []:
            student = make_student_version(src, staging / "assignments" / src.name)
            for f in sorted(student.rglob("*")):
                if f.is_file():
                    files[f"assignments/{src.name}/{f.relative_to(student).as_posix()}"] = f
        # the student edition (umirobot-edu release) ships each assignment as its student version already
        # (the notebook and the files beside it that assignment.json lists: its provided module)
        for notebook in _edition_assignments(root).values():
            files[notebook] = _with_course_kernel_file(root / notebook, staging / notebook)
            for extra in _edition_assignment_files(root / notebook):
                files[f"{Path(notebook).parent.as_posix()}/{extra.name}"] = extra
    # quizzes: the student version (answers as salted hashes only)
    for f in course_files.student_quiz_files(root / "quizzes", staging / "quizzes"):
        files[f"quizzes/{f.name}"] = f
    if quiz_mode == "hub":
        from umirobot_edu.course.quiz.student import hub_text, load_student_quiz

        hub_dir = staging / "hub-quizzes"
        hub_dir.mkdir(parents=True, exist_ok=True)
        for rel in [r for r in files if r.startswith("quizzes/") and r.endswith(".quiz.json")]:
            local = load_student_quiz(files[rel])
            files[rel] = hub_dir / Path(rel).name
            files[rel].write_text(hub_text(local), encoding="utf-8")
    index = staging / INDEX
    nbformat.write(course_index(root, files=set(files) | {INDEX}), index)  # links only to what is installed
    files[INDEX] = index
    return files


def _with_course_kernel_file(src: Path, out: Path) -> Path:
    """``src`` itself if it already names the course's kernel, else a copy in ``out`` that does."""
    nb = nbformat.read(str(src), as_version=4)
    before = json.dumps(nb.metadata, sort_keys=True)
    if json.dumps(with_course_kernel(nb).metadata, sort_keys=True) == before:
        return src
    out.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, str(out))
    return out


def _check_quiz_mode(quiz_mode: str) -> None:
    """Raise ``ValueError`` naming the modes unless ``quiz_mode`` is one of them."""
    from umirobot_edu.course.quiz.student import QUIZ_MODES

    if quiz_mode not in QUIZ_MODES:
        raise ValueError(f"quiz_mode must be {' or '.join(map(repr, QUIZ_MODES))}, not {quiz_mode!r} (hub: the "
                         "hub's quiz service checks the answers; local: the notebook does, formative only)")


def _edition_assignment_files(notebook: Path) -> list[Path]:
    """The other files an edition's assignment ships beside its notebook (``assignment.json``'s ``files``).

    Only plain names of files in that folder: a damaged description cannot
    make the sync copy anything from elsewhere.
    """
    try:
        listed = json.loads((notebook.parent / "assignment.json").read_text(encoding="utf-8")).get("files", [])
    except (OSError, ValueError, AttributeError):
        return []
    return [notebook.parent / name for name in listed if isinstance(name, str) and name == Path(name).name
            and name != notebook.name and (notebook.parent / name).is_file()]


def _edition_assignments(root: Path) -> dict[int, str]:
    """Like :func:`_assignment_notebooks`, for the student edition's folders (``assignment.json``, no manifest)."""
    return _assignment_notebooks(root, descriptions=("assignment.json",))


def _assignment_notebooks(root: Path, descriptions=("manifest.json", "assignment.json")) -> dict[int, str]:
    """Lecture number -> the workspace path of the assignment notebook that follows it."""
    out: dict[int, str] = {}
    assignments = root / "assignments"
    if not assignments.is_dir():
        return out
    for a in sorted(assignments.iterdir()):
        # the instructor's manifest.json, or the edition's public assignment.json when there is none
        manifest = next((a / d for d in descriptions if (a / d).is_file()), None) if a.is_dir() else None
        if manifest is not None and ("manifest.json" not in descriptions) and (a / "manifest.json").is_file():
            continue  # an instructor folder: handled through grading.assign, never copied as it is
        if a.is_dir() and a.name[:2] in ASSIGNMENT_AFTER_LECTURE and manifest is not None:
            try:
                notebook = json.loads(manifest.read_text())["notebook"]
            except (ValueError, KeyError, TypeError):
                continue  # a damaged manifest: the assignment is left out of the index, not linked to nothing
            out[ASSIGNMENT_AFTER_LECTURE[a.name[:2]]] = f"assignments/{a.name}/{notebook}"
    return out


def course_index(root: Path | None = None, files: set[str] | None = None) -> nbformat.NotebookNode:
    """The course index notebook: every lecture with its goals, assignment, quiz and links.

    Every link points to a file the workspace holds: ``files`` is the set of
    workspace-relative paths the sync installs (by default the lectures and
    assignment notebooks found in ``root``). A quiz is taken in the last cell of
    its lecture (the workspace holds only the quiz's student file, which is data
    for that widget), so the quiz column links to the lecture.
    """
    root = root or course_root()
    quizzes = root / "quizzes"
    quiz_numbers = {p.name.split("_")[0] for pattern in course_files.QUIZ_NAME_GLOBS
                    for p in [*quizzes.glob(f"{pattern}.md"), *quizzes.glob(f"{pattern}.quiz.json")]}
    assignments = _assignment_notebooks(root)
    on_demand = f"lectures/{course_files.ON_DEMAND_DIR}"
    if files is None:
        files = ({f"lectures/{nb.name}" for nb in (root / "lectures").glob("*.ipynb")}
                 | {f"{on_demand}/{nb.name}" for nb in (root / on_demand).glob("*.ipynb")} | set(assignments.values()))
    lines = [
        "# Teleoperated robots: the basics of design, fabrication, and control",
        "",
        "Welcome! Work through the lectures in order; each ends with a short quiz, in its last cell. "
        "Everything runs on the simulated UMIRobot first; one argument switches to your kit.",
        "",
        "| # | Lecture | Goals | Assignment | Quiz |",
        "|---|---|---|---|---|",
    ]
    for number, stem, title, goals in LECTURES:
        lecture = f"lectures/{stem}.ipynb"
        exists = lecture in files
        link = f"[{title}]({lecture})" if exists else f"{title} *(coming soon)*"
        assignment = assignments.get(number)
        a_link = f"[{Path(assignment).parent.name}]({assignment})" if assignment in files else ""
        has_quiz = exists and f"{number:02d}" in quiz_numbers
        q_link = f"[quiz {number:02d}]({lecture}) (the lecture's last cell)" if has_quiz else ""
        lines.append(f"| {number:02d} | {link} | {goals} | {a_link} | {q_link} |")
    offered = [(letter, stem, title, goals) for letter, stem, title, goals in ON_DEMAND
               if f"{on_demand}/{stem}.ipynb" in files]
    if offered:
        lines += [
            "",
            "## On demand",
            "",
            "Topics for when your project needs them (a master device in task space needs both), at the depth of "
            "lectures 10 to 13. Their quizzes are for practice: they are not graded.",
            "",
            "| | Lecture | Goals | Quiz |",
            "|---|---|---|---|",
        ]
        for letter, stem, title, goals in offered:
            lecture = f"{on_demand}/{stem}.ipynb"
            q_link = f"[quiz {letter}]({lecture}) (practice, the lecture's last cell)" if letter in quiz_numbers else ""
            lines.append(f"| {letter} | [{title}]({lecture}) | {goals} | {q_link} |")
    lines += [
        "",
        "Your work lives in this folder. Running the course launcher again adds new course "
        "files but never overwrites a file you changed.",
    ]
    nb = with_course_kernel(nbformat.v4.new_notebook())  # a kernel named: no "Select Kernel", no autosave
    cell = nbformat.v4.new_markdown_cell("\n".join(lines))
    cell.id = "course-index"  # fixed, so an unchanged index is byte-identical between runs
    nb.cells = [cell]
    return nb


def sync_workspace(workspace: Path, root: Path | None = None, quiz_mode: str = "local") -> SyncReport:
    """Copy the course into ``workspace`` without ever overwriting a student's change.

    ``quiz_mode="hub"`` (the hub image's ``postBuild``) installs the hub's quiz
    files, which hold no trace of the answers; ``"local"`` the formative ones.
    """
    _check_quiz_mode(quiz_mode)  # before anything is written
    root = root or course_root()
    workspace = Path(workspace)
    workspace.mkdir(parents=True, exist_ok=True)
    manifest_path = workspace / MANIFEST
    manifest: dict[str, str] = {}
    sources: dict[str, str] = {}  # notebook -> the digest of the cell sources the course installed
    if manifest_path.exists():
        try:
            recorded = json.loads(manifest_path.read_text())
            manifest = recorded["files"]
            sources = recorded.get("sources", {})  # a manifest from before sources were kept has none
            if not isinstance(manifest, dict) or not isinstance(sources, dict):
                raise TypeError("'files' and 'sources' must be objects")
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ValueError(
                f"{manifest_path} is damaged ({exc}); move it away and run again "
                "(no course file you changed will be overwritten: existing files are kept)"
            ) from exc
    report = SyncReport()
    # write_atomic's temporary file is 0600 whatever the source: give each copy the mode of a
    # file the student made (their umask), editable even when the installed course is read-only
    umask = os.umask(0o022)
    os.umask(umask)
    file_mode = 0o666 & ~umask
    with tempfile.TemporaryDirectory() as staging:
        for rel, src in _course_files(root, Path(staging), quiz_mode).items():
            dst = workspace / rel
            new_hash, new_sources = _sha256(src), cell_sources_digest(src)
            if not dst.exists():
                report.added.append(rel)
            else:
                current = _sha256(dst)
                if current == new_hash:
                    report.unchanged.append(rel)
                    manifest[rel] = new_hash
                    _record(sources, rel, new_sources)
                    continue
                digest = cell_sources_digest(dst)
                if manifest.get(rel) == current:  # exactly as installed: the student did not touch it
                    _record(sources, rel, digest)  # (an older manifest lacks it)
                # only metadata, outputs or execution counts differ from what was installed (JupyterLab's
                # autosave, cells run): not the student's edit
                as_installed = manifest.get(rel) == current or (rel in sources and digest == sources[rel])
                if not as_installed:  # the student edited it (or it was never ours)
                    report.kept.append(rel)
                    continue
                if manifest.get(rel) == new_hash:  # the course did not change it: their outputs stay
                    report.unchanged.append(rel)
                    continue
                report.updated.append(rel)
            write_atomic(dst, src.read_bytes())
            os.chmod(dst, file_mode | (src.stat().st_mode & 0o111 & ~umask))  # scripts stay executable
            manifest[rel] = new_hash
            _record(sources, rel, new_sources)
    write_atomic(manifest_path, json.dumps({"files": manifest, "sources": sources}, indent=1, sort_keys=True))
    os.chmod(manifest_path, file_mode)
    return report


def _record(sources: dict[str, str], rel: str, digest: str | None) -> None:
    """Keep ``digest`` as the installed cell sources of ``rel`` (nothing for a file that is no notebook)."""
    if digest is None:
        sources.pop(rel, None)
    else:
        sources[rel] = digest


#: JupyterLab settings the course workspace starts with (a student's later change is kept):
#: no "fetch Jupyter news?" pop-up and no update check over the course's first page.
LAB_SETTINGS: dict[str, dict] = {
    "@jupyterlab/apputils-extension/notification.jupyterlab-settings": {"fetchNews": "false", "checkForUpdates": False},
}
#: where the workspace keeps its JupyterLab user settings (JupyterLab's ``--LabApp.user_settings_dir``)
LAB_SETTINGS_DIR = ".jupyterlab/user-settings"


def running_as_root() -> bool:
    """Whether this process runs as root (Docker, Colab, WSL): JupyterLab then needs ``--allow-root``."""
    return hasattr(os, "geteuid") and os.geteuid() == 0


def lab_settings(workspace: Path) -> Path:
    """Write the workspace's JupyterLab settings that are missing (:data:`LAB_SETTINGS`); return their folder.

    A settings file that exists is left as it is, so a student who turns the
    news back on keeps that choice.
    """
    folder = Path(workspace) / LAB_SETTINGS_DIR
    for rel, values in LAB_SETTINGS.items():
        path = folder / rel
        if not path.exists():
            write_atomic(path, json.dumps(values, indent=1))
    return folder


def lab_command(workspace: Path, open_browser: bool = True, extra: list[str] | None = None) -> list[str]:
    """The JupyterLab command line for ``workspace``, opened at the course index.

    Adds ``--allow-root`` when running as root (JupyterLab refuses to start as
    root without it) and points JupyterLab's user settings at the workspace's
    (:func:`lab_settings`).
    """
    cmd = [
        sys.executable, "-m", "jupyter", "lab",
        f"--ServerApp.root_dir={workspace}",
        f"--LabApp.default_url=/lab/tree/{INDEX}",
        f"--LabApp.user_settings_dir={Path(workspace) / LAB_SETTINGS_DIR}",
    ]
    if not open_browser:
        cmd.append("--no-browser")
    if running_as_root() and "--allow-root" not in (extra or []):
        cmd.append("--allow-root")
    return cmd + list(extra or [])


def jupyterlab_installed() -> bool:
    """Whether JupyterLab is installed: the ``[lab]`` extra, not the core (``pip install 'umirobot-edu[lab]'``)."""
    return importlib.util.find_spec("jupyterlab") is not None


def lab(workspace: Path, open_browser: bool = True, extra: list[str] | None = None, root: Path | None = None) -> int:
    """Sync the workspace from ``root`` (default :func:`course_root`) and run JupyterLab on it, at the course index."""
    if not jupyterlab_installed():
        print("JupyterLab is not installed: run the course's launcher again (python course.py), or "
              "pip install 'umirobot-edu[lab]'", file=sys.stderr)
        return 2
    report = sync_workspace(workspace, root)
    print(f"Your course workspace: {workspace}\n{report.summary()}")
    lab_settings(workspace)
    cmd = lab_command(workspace, open_browser, extra)
    if "--allow-root" in cmd and "--allow-root" not in (extra or []):
        print("Running as root (a container, Colab or WSL?): starting JupyterLab with --allow-root.")
    return run_child(cmd)


def run_child(cmd: list[str]) -> int:
    """Run ``cmd`` (JupyterLab) until it ends; stopping the launcher stops it too.

    ``kill`` (SIGTERM), a closed terminal (SIGHUP) or Ctrl-Break on Windows sent
    to the launcher is passed on to the child (``terminate``): JupyterLab shuts
    down instead of running on without its launcher. Ctrl-C reaches both; the
    launcher then waits for JupyterLab, which asks to confirm or stops.

    Returns
    -------
    int
        The child's exit code, or ``128 + signal`` when the launcher was stopped by one.
    """
    import signal
    import threading

    child = subprocess.Popen(cmd)
    stopped: list[int] = []

    def forward(signum, frame) -> None:
        stopped.append(signum)
        if child.poll() is None:
            child.terminate()  # SIGTERM on POSIX, TerminateProcess on Windows

    previous = {}
    if threading.current_thread() is threading.main_thread():  # signal handlers live in the main thread only
        for name in ("SIGTERM", "SIGHUP", "SIGBREAK"):
            if hasattr(signal, name):
                previous[name] = signal.signal(getattr(signal, name), forward)
    try:
        while True:
            try:
                code = child.wait()
                break
            except KeyboardInterrupt:
                continue  # Ctrl-C reached JupyterLab too: wait for it to confirm or stop
    finally:
        for name, handler in previous.items():
            signal.signal(getattr(signal, name), handler)
    return 128 + int(stopped[0]) if stopped else code


def cli(command: str, argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog=f"umirobot-edu {command}")
    parser.add_argument("--workspace", type=Path, default=default_workspace(), help="your course folder (default %(default)s)")
    parser.add_argument("--course", type=Path, default=None,
                        help="the course's files to install from: a clone of the course or of its student edition "
                             f"(default: ${ENV_COURSE}, else the clone this package is in, else the installed course)")
    parser.add_argument("--no-browser", action="store_true", help="do not open a browser")
    parser.add_argument("--sync-only", action="store_true", help="update the workspace and exit")
    args, extra = parser.parse_known_args(argv)
    workspace = args.workspace.expanduser().resolve()
    try:
        root = course_root(args.course)
    except CourseFilesError as exc:
        print(f"umirobot-edu {command}: {exc}", file=sys.stderr)
        return 2
    if args.sync_only:
        print(sync_workspace(workspace, root).summary())
        return 0
    return lab(workspace, open_browser=not args.no_browser, extra=extra, root=root)

"""The course launcher never overwrites a student's work; doctor says what to fix."""
import json
import os
import re
from pathlib import Path

import nbformat
import pytest

from umirobot_edu.course import course_files, doctor
from umirobot_edu.course import launcher as course


def make_course(root, lectures):
    (root / "lectures").mkdir(parents=True, exist_ok=True)
    for name, text in lectures.items():
        nb = nbformat.v4.new_notebook()
        nb.cells = [nbformat.v4.new_markdown_cell(text)]
        nbformat.write(nb, root / "lectures" / name)


def test_first_run_copies_and_later_runs_keep_student_changes(tmp_path):
    root, ws = tmp_path / "course", tmp_path / "ws"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1", "02_servo_motors.ipynb": "v1"})
    first = course.sync_workspace(ws, root)
    assert sorted(first.added) == ["index.ipynb", "lectures/01_welcome_and_the_kit.ipynb", "lectures/02_servo_motors.ipynb"]

    # the student edits lecture 01; the course then ships new versions of both and a new lecture
    mine = ws / "lectures" / "01_welcome_and_the_kit.ipynb"
    mine.write_text(mine.read_text().replace('"v1"', '"my notes"'))
    student_bytes = mine.read_bytes()
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v2", "02_servo_motors.ipynb": "v2", "03_electronics_and_arduino.ipynb": "v1"})
    second = course.sync_workspace(ws, root)

    assert mine.read_bytes() == student_bytes, "a student's change was overwritten"
    assert second.kept == ["lectures/01_welcome_and_the_kit.ipynb"]
    assert "lectures/02_servo_motors.ipynb" in second.updated
    assert "v2" in (ws / "lectures" / "02_servo_motors.ipynb").read_text()
    assert "lectures/03_electronics_and_arduino.ipynb" in second.added
    assert "kept (yours): lectures/01_welcome_and_the_kit.ipynb" in second.summary()

    # and a third run with nothing new changes nothing, still keeping the student's file
    third = course.sync_workspace(ws, root)
    assert third.added == [] and third.updated == [] and third.kept == ["lectures/01_welcome_and_the_kit.ipynb"]
    assert mine.read_bytes() == student_bytes


def test_a_file_the_student_created_with_a_course_name_is_kept(tmp_path):
    root, ws = tmp_path / "course", tmp_path / "ws"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1"})
    (ws / "lectures").mkdir(parents=True)
    (ws / "lectures" / "01_welcome_and_the_kit.ipynb").write_text("my own file")
    report = course.sync_workspace(ws, root)
    assert report.kept == ["lectures/01_welcome_and_the_kit.ipynb"]
    assert (ws / "lectures" / "01_welcome_and_the_kit.ipynb").read_text() == "my own file"


def test_synced_files_get_the_students_usual_mode_even_from_a_read_only_course(tmp_path):
    import os
    import stat

    root, ws = tmp_path / "course", tmp_path / "ws"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1", "02_servo_motors.ipynb": "v1"})
    read_only = root / "lectures" / "01_welcome_and_the_kit.ipynb"
    read_only.chmod(0o444)  # an installed course (site-packages of root, a read-only image)
    previous = os.umask(0o022)
    try:
        course.sync_workspace(ws, root)
        make_course(root, {"02_servo_motors.ipynb": "v2"})
        (root / "lectures" / "02_servo_motors.ipynb").chmod(0o400)
        report = course.sync_workspace(ws, root)  # an update goes through write_atomic's 0600 file too
    finally:
        os.umask(previous)
    assert "lectures/02_servo_motors.ipynb" in report.updated
    for rel in ("lectures/01_welcome_and_the_kit.ipynb", "lectures/02_servo_motors.ipynb", "index.ipynb",
                course.MANIFEST):
        assert stat.S_IMODE((ws / rel).stat().st_mode) == 0o644, rel  # readable, and the student's to edit


def test_damaged_manifest_is_reported_not_ignored(tmp_path):
    root, ws = tmp_path / "course", tmp_path / "ws"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1"})
    course.sync_workspace(ws, root)
    (ws / course.MANIFEST).write_text("{not json")
    with pytest.raises(ValueError, match="damaged"):
        course.sync_workspace(ws, root)


def test_real_course_gives_students_no_solutions_or_answer_keys(tmp_path):
    report = course.sync_workspace(tmp_path / "ws", course.course_root())
    assert "index.ipynb" in report.added
    installed = [p for p in (tmp_path / "ws").rglob("*") if p.is_file()]
    assert not any("hidden" in p.name or "grading" in p.parts for p in installed)
    for p in installed:
        text = p.read_text(errors="replace")
        assert "### BEGIN SOLUTION" not in text, p
    index = nbformat.read(tmp_path / "ws" / "index.ipynb", as_version=4)
    source = index.cells[0].source
    for number, stem, title, _ in course.LECTURES:
        assert title in source
    manifest = json.loads((tmp_path / "ws" / course.MANIFEST).read_text())
    assert set(manifest["files"]) == set(report.added)


def test_without_the_instructors_tools_no_assignment_source_is_installed(tmp_path, monkeypatch):
    # the students' library alone (the edition) never copies an instructor's assignment folder as it is
    root = tmp_path / "course"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1"})
    source = root / "assignments" / "01_servo_maths"
    source.mkdir(parents=True)
    (source / "manifest.json").write_text("{}")
    (source / "tests_hidden.py").write_text("def test_secret(student, ref, rng):\n    pass\n")
    (source / "01_servo_maths.ipynb").write_text('{"cells": ["### BEGIN SOLUTION"]}')
    monkeypatch.setattr(course, "student_version_maker", lambda: None)
    report = course.sync_workspace(tmp_path / "ws", root)
    assert not [f for f in report.added if f.startswith("assignments/")]
    assert not (tmp_path / "ws" / "assignments").exists()


def test_a_stale_instructor_entry_point_does_not_break_the_launcher(monkeypatch):
    # an edition installed into a venv that once held the instructor's tools keeps their metadata
    class Stale:
        name = "assignments"

        def load(self):
            raise ModuleNotFoundError("No module named 'umirobot_edu.instructor'")

    monkeypatch.setattr(course.importlib.metadata, "entry_points",
                        lambda group: [Stale()] if group == course.STUDENT_VERSION_GROUP else [])
    assert course.student_version_maker() is None


def test_doctor_reports_versions_and_ports(capsys):
    checks = doctor.doctor_checks(start_viewer=False)
    names = [c[0] for c in checks]
    assert "python" in names and "numpy" in names and "serial" in names and "course" in names
    assert all(isinstance(msg, str) and msg for _, _, msg in checks)
    code = doctor.cli("doctor", ["--no-viewer"])
    out = capsys.readouterr().out
    assert "numpy" in out and code in (0, 1)


def test_doctor_starts_the_viewer():
    name, ok, message = doctor.check_viewer()
    assert ok, message
    assert "http://127.0.0.1:" in message


# -- the launcher as a newcomer meets it ---------------------------------------------------
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def test_every_link_of_the_index_resolves_in_the_synced_workspace(tmp_path):
    ws = tmp_path / "ws"
    course.sync_workspace(ws, course.course_root())
    source = nbformat.read(ws / course.INDEX, as_version=4).cells[0].source
    targets = LINK.findall(source)
    # a lecture, an assignment and a quiz link per row (13 lectures, 6 assignments, a quiz per lecture)
    assert len(targets) >= 13 + 6 + 13, targets
    missing = [t for t in targets if not (ws / t.split("#")[0]).is_file()]
    assert not missing, f"index links to files the workspace does not hold: {missing}"
    assert not any(t.startswith("quizzes/") and t.endswith(".md") for t in targets)


def test_index_links_only_installed_files(tmp_path):
    root = tmp_path / "course"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1"})
    (root / "quizzes").mkdir()
    (root / "quizzes" / "01_welcome_and_the_kit.md").write_text("x")
    (root / "quizzes" / "02_servo_motors.md").write_text("x")  # its lecture is not shipped
    source = course.course_index(root).cells[0].source
    assert LINK.findall(source) == ["lectures/01_welcome_and_the_kit.ipynb"] * 2
    assert "Servo motors *(coming soon)*" in source


def test_lab_without_jupyterlab_says_how_to_install_it(monkeypatch, tmp_path, capsys):
    ran = []
    monkeypatch.setattr(course, "run_child", lambda cmd: ran.append(cmd) or 0)
    monkeypatch.setattr(course, "jupyterlab_installed", lambda: False)
    assert course.lab(tmp_path / "ws", open_browser=False) == 2
    assert ran == [] and "pip install 'umirobot-edu[lab]'" in capsys.readouterr().err


def _capture_lab(monkeypatch, tmp_path, euid):
    calls = []
    monkeypatch.setattr(course.os, "geteuid", lambda: euid, raising=False)
    monkeypatch.setattr(course, "run_child", lambda cmd: calls.append(cmd) or 0)
    monkeypatch.setattr(course, "jupyterlab_installed", lambda: True)  # the [lab] extra: not on every test venv
    root = tmp_path / "course"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1"})
    monkeypatch.setattr(course, "course_root", lambda: root)
    assert course.lab(tmp_path / "ws", open_browser=False, extra=["--ServerApp.port=0"]) == 0
    assert len(calls) == 1
    return calls[0]


def test_lab_as_root_passes_allow_root_and_says_so(monkeypatch, tmp_path, capsys):
    cmd = _capture_lab(monkeypatch, tmp_path, euid=0)
    assert cmd[1:4] == ["-m", "jupyter", "lab"] and "--allow-root" in cmd and "--no-browser" in cmd
    assert cmd[-1] == "--ServerApp.port=0"  # the student's own options stay last
    assert "--allow-root" in capsys.readouterr().out


def test_lab_as_a_user_does_not_allow_root(monkeypatch, tmp_path, capsys):
    cmd = _capture_lab(monkeypatch, tmp_path, euid=1000)
    assert "--allow-root" not in cmd
    assert "allow-root" not in capsys.readouterr().out


def test_the_workspace_turns_off_jupyterlab_news_and_keeps_a_students_choice(monkeypatch, tmp_path):
    cmd = _capture_lab(monkeypatch, tmp_path, euid=1000)
    settings_dir = tmp_path / "ws" / course.LAB_SETTINGS_DIR
    assert f"--LabApp.user_settings_dir={settings_dir}" in cmd
    notification = settings_dir / "@jupyterlab" / "apputils-extension" / "notification.jupyterlab-settings"
    assert json.loads(notification.read_text())["fetchNews"] == "false"
    notification.write_text(json.dumps({"fetchNews": "true"}))  # the student wants the news after all
    course.lab_settings(tmp_path / "ws")
    assert json.loads(notification.read_text()) == {"fetchNews": "true"}


def _autosave_like_jupyterlab(path):
    """What JupyterLab writes after opening a notebook: the kernel's language_info, a cell run (outputs)."""
    nb = nbformat.read(path, as_version=4)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}
    nb.metadata["language_info"] = {"name": "python", "version": "3.11.2", "mimetype": "text/x-python",
                                    "file_extension": ".py", "pygments_lexer": "ipython3"}
    for cell in nb.cells:
        cell.metadata["trusted"] = True
        if cell.cell_type == "code":
            cell.execution_count = 7
            cell.outputs = [nbformat.v4.new_output("stream", text="printed\n")]
    nbformat.write(nb, path)


def test_the_index_and_every_shipped_notebook_name_the_courses_kernel(tmp_path):
    nb = course.course_index(course.course_root())
    assert nb.metadata["kernelspec"] == course.COURSE_KERNELSPEC
    assert nb.metadata["language_info"]["name"] == "python"
    course.sync_workspace(tmp_path / "ws")  # the real course: lectures, assignments' student versions, index
    shipped = sorted((tmp_path / "ws").rglob("*.ipynb"))
    assert any(p.parent.name == "lectures" for p in shipped) and any("assignments" in p.parts for p in shipped)
    for path in shipped:
        meta = nbformat.read(path, as_version=4).metadata
        assert meta.get("kernelspec") == course.COURSE_KERNELSPEC, (path, meta.get("kernelspec"))
        assert meta.get("language_info", {}).get("name") == "python", path


def test_an_autosaved_index_still_receives_the_updated_index(tmp_path):
    root, ws = tmp_path / "course", tmp_path / "ws"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1"})
    course.sync_workspace(ws, root)
    index = ws / course.INDEX
    _autosave_like_jupyterlab(index)  # opened in JupyterLab: metadata only
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1", "02_servo_motors.ipynb": "v1"})
    report = course.sync_workspace(ws, root)
    assert course.INDEX in report.updated and course.INDEX not in report.kept, report.summary()
    assert "lectures/02_servo_motors.ipynb" in index.read_text()


def test_a_lecture_run_but_not_edited_is_updated_and_an_edited_one_kept(tmp_path):
    root, ws = tmp_path / "course", tmp_path / "ws"
    (root / "lectures").mkdir(parents=True)

    def write_lecture(name, code):
        nb = nbformat.v4.new_notebook()
        nb.cells = [nbformat.v4.new_markdown_cell("# notes"), nbformat.v4.new_code_cell(code)]
        nbformat.write(nb, root / "lectures" / name)

    write_lecture("01_welcome_and_the_kit.ipynb", "x = 1")
    write_lecture("02_servo_motors.ipynb", "y = 1")
    course.sync_workspace(ws, root)
    ran, edited = ws / "lectures" / "01_welcome_and_the_kit.ipynb", ws / "lectures" / "02_servo_motors.ipynb"
    _autosave_like_jupyterlab(ran)
    _autosave_like_jupyterlab(edited)
    nb = nbformat.read(edited, as_version=4)
    nb.cells[1].source = "y = 2  # my answer"
    nbformat.write(nb, edited)
    edited_bytes, ran_bytes = edited.read_bytes(), ran.read_bytes()

    # the course unchanged: the outputs of a lecture the student ran stay (nothing to update)
    again = course.sync_workspace(ws, root)
    assert ran.read_bytes() == ran_bytes and "lectures/01_welcome_and_the_kit.ipynb" in again.unchanged
    assert again.kept == ["lectures/02_servo_motors.ipynb"]

    # the course changes both: the one only run is updated, the student's answer is never overwritten
    write_lecture("01_welcome_and_the_kit.ipynb", "x = 2")
    write_lecture("02_servo_motors.ipynb", "y = 3")
    report = course.sync_workspace(ws, root)
    assert report.updated == ["lectures/01_welcome_and_the_kit.ipynb"], report.summary()
    assert report.kept == ["lectures/02_servo_motors.ipynb"]
    assert "x = 2" in ran.read_text() and edited.read_bytes() == edited_bytes
    # a cell added or reordered is an edit too
    nb = nbformat.read(ran, as_version=4)
    nb.cells = nb.cells[::-1]
    nbformat.write(nb, ran)
    write_lecture("01_welcome_and_the_kit.ipynb", "x = 3")
    assert "lectures/01_welcome_and_the_kit.ipynb" in course.sync_workspace(ws, root).kept


@pytest.mark.skipif(os.name != "posix", reason="signals to a process: POSIX here (Windows: TerminateProcess, same code)")
def test_stopping_the_launcher_stops_its_jupyterlab(tmp_path):
    """kill (SIGTERM) on the launcher: the child it runs (JupyterLab, here a stand-in) ends too."""
    import signal
    import subprocess
    import sys

    from waiting import wait_until

    pid_file = tmp_path / "child.pid"
    child = f"import os, time; open({str(pid_file)!r}, 'w').write(str(os.getpid())); time.sleep(600)"
    launcher = subprocess.Popen([sys.executable, "-c", "import sys; from umirobot_edu.course.launcher import run_child; "
                                 f"sys.exit(run_child([sys.executable, '-c', {child!r}]))"])
    try:
        wait_until(lambda: pid_file.is_file() and pid_file.read_text().strip(), "the child started")
        pid = int(pid_file.read_text())
        launcher.send_signal(signal.SIGTERM)
        assert launcher.wait(timeout=60) == 128 + signal.SIGTERM
        def gone() -> bool:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return True
            return False
        wait_until(gone, "the launcher's child stopped with it")
    finally:
        if launcher.poll() is None:
            launcher.kill()


# -- where the course's files are (issue 24): a folder named, the clone, the wheel's copy -----------------


@pytest.mark.parametrize("platform, expected", [
    ("win32", ("LOCALAPPDATA", "umirobot-edu", "Cache")),
    ("darwin", ("Library", "Caches", "umirobot-edu")),
    ("linux", (".cache", "umirobot-edu")),
])
def test_the_user_cache_folder_on_each_system(platform, expected, monkeypatch, tmp_path):
    monkeypatch.delenv("UMIROBOT_CACHE", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("LOCALAPPDATA", str(tmp_path / "LOCALAPPDATA"))
    got = course_files.user_cache_dir(platform)
    assert got.parts[-len(expected):] == expected and str(got).startswith(str(tmp_path))
    monkeypatch.setenv("UMIROBOT_CACHE", str(tmp_path / "mine"))
    assert course_files.user_cache_dir(platform) == tmp_path / "mine"


def test_the_course_root_is_named_then_the_clone_then_the_wheels(monkeypatch, tmp_path):
    monkeypatch.delenv(course_files.ENV_COURSE, raising=False)
    assert course_files.course_root() == course_files.source_tree() == Path(course.__file__).resolve().parents[2]
    other = tmp_path / "other"
    (other / "lectures").mkdir(parents=True)
    assert course_files.course_root(other) == other.resolve()
    monkeypatch.setenv(course_files.ENV_COURSE, str(other))
    assert course_files.course_root() == other.resolve()
    with pytest.raises(course_files.CourseFilesError, match=r"--course names .*nowhere, which has no lectures/"):
        course_files.course_root(tmp_path / "nowhere")
    monkeypatch.setenv(course_files.ENV_COURSE, str(tmp_path / "nowhere"))
    with pytest.raises(course_files.CourseFilesError, match=r"\$UMIROBOT_COURSE names"):
        course_files.course_root()
    # no clone, no wheel copy: the message says where it looked and what to install
    monkeypatch.delenv(course_files.ENV_COURSE)
    monkeypatch.setattr(course_files, "source_tree", lambda: None)
    monkeypatch.setattr(course_files, "packaged_course", lambda: tmp_path / "pkg" / "_course")
    with pytest.raises(course_files.CourseFilesError, match=r"not installed: neither .* nor .*_course.*wheel"):
        course_files.course_root()
    (tmp_path / "pkg" / "_course" / "lectures").mkdir(parents=True)
    assert course_files.course_root() == tmp_path / "pkg" / "_course"


def test_stage_course_writes_the_students_files_only(tmp_path):
    root = tmp_path / "tree"
    (root / "lectures" / "lecture_checks").mkdir(parents=True)
    (root / "lectures" / "01_welcome_and_the_kit.ipynb").write_text("{}")
    (root / "lectures" / "notes.txt").write_text("not an asset")
    (root / "lectures" / "lecture_checks" / "lecture_01.py").write_text("")
    (root / "quizzes").mkdir()
    (root / "quizzes" / "01_welcome_and_the_kit.quiz.json").write_text("{}")  # an edition's student file
    for folder, files in {"01_servo_maths": ("manifest.json", "01_servo_maths.ipynb", "tests_hidden.py"),
                          "02_quaternions": ("assignment.json", "02_quaternions.ipynb", "provided_02.py")}.items():
        (root / "assignments" / folder).mkdir(parents=True)
        for name in files:
            (root / "assignments" / folder / name).write_text("x")
    (root / "firmware" / "UMIRobot").mkdir(parents=True)
    (root / "firmware" / "UMIRobot" / "UMIRobot.ino").write_text("")
    (root / "firmware" / "build").mkdir()
    (root / "firmware" / "build" / "UMIRobot.hex").write_text("")
    written = course_files.stage_course(root, tmp_path / "out")
    assert sorted(written) == ["assignments/02_quaternions/02_quaternions.ipynb",
                               "assignments/02_quaternions/assignment.json",
                               "assignments/02_quaternions/provided_02.py", "firmware/UMIRobot/UMIRobot.ino",
                               "lectures/01_welcome_and_the_kit.ipynb", "lectures/lecture_checks/lecture_01.py",
                               "quizzes/01_welcome_and_the_kit.quiz.json"]
    with pytest.raises(course_files.CourseFilesError, match="not empty"):
        course_files.stage_course(root, tmp_path / "out")
    missing = course_files.missing_course_files(tmp_path / "out")
    assert "lectures/: 1 lecture notebooks, expected 13" in missing and "firmware/emulator/umirobot_sim.c" in missing
    assert course_files.missing_course_files(course_files.course_root()) == []


def test_the_instructors_quiz_sources_are_staged_as_student_files_never_as_keys(tmp_path):
    written = course_files.stage_course(course_files.course_root(), tmp_path / "out")
    quizzes = [w for w in written if w.startswith("quizzes/")]
    assert len(quizzes) == 13 + 2 and all(w.endswith(".quiz.json") for w in quizzes)  # + the on-demand A, B
    for w in quizzes:
        assert "answer_hash" in (tmp_path / "out" / w).read_text() and '"correct"' not in (tmp_path / "out" / w).read_text()


def test_doctor_reads_what_the_course_needs_from_the_packages_metadata(monkeypatch):
    """pyproject.toml names the packages once: a missing core or [lab] package fails, a missing cvxpy is reported."""
    wanted = doctor.requirements()
    assert wanted["numpy"] is None and wanted["jupyterlab"] == "lab" and wanted["cvxpy"] == "cvxpy"
    assert "pytest" not in wanted and "jupyterhub" not in wanted  # the tests' and the hub's extras are not a student's
    real = doctor.importlib.metadata.version

    def version(name):
        if name in ("jupyterlab", "cvxpy"):
            raise doctor.importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(doctor.importlib.metadata, "version", version)
    checks = {name: (ok, msg) for name, ok, msg in doctor.check_packages()}
    assert checks["jupyterlab"][0] is False and "python course.py" in checks["jupyterlab"][1]
    assert checks["cvxpy"][0] is True and "pip install 'umirobot-edu[cvxpy]'" in checks["cvxpy"][1]
    assert checks["numpy"][0] is True


def test_a_notebook_cut_short_by_a_killed_save_is_kept_and_reported_not_replaced(tmp_path):
    """A full disk or a killed JupyterLab can leave a truncated notebook: the sync cannot read its cells,
    so it cannot tell the student's work from ours, keeps the bytes and says so; the next good sync still works."""
    root, ws = tmp_path / "course", tmp_path / "ws"
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v1"})
    course.sync_workspace(ws, root)
    cut = ws / "lectures" / "01_welcome_and_the_kit.ipynb"
    damaged = cut.read_bytes()[: len(cut.read_bytes()) // 2] + b"\xff\xfe"
    cut.write_bytes(damaged)
    make_course(root, {"01_welcome_and_the_kit.ipynb": "v2"})
    report = course.sync_workspace(ws, root)
    assert "lectures/01_welcome_and_the_kit.ipynb" in report.kept and cut.read_bytes() == damaged
    assert course.cell_sources_digest(cut) is None

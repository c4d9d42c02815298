"""``umirobot-edu handin``: a laptop student's quiz answers and assignment notebooks in one zip for the LMS.

Run in a workspace made by the launcher's own sync (its manifest is what makes
a folder a workspace), with quiz answers saved by the quiz widget's own code
(``save_responses``) and a key installed by ``quiz install-key``. Windows and
macOS: the zip's member names and its file name are checked with Windows paths
(``PureWindowsPath``), and nothing here needs a POSIX-only call.
"""
from __future__ import annotations

import json
import zipfile
from datetime import datetime, timezone
from pathlib import Path, PurePosixPath, PureWindowsPath

import pytest

from umirobot_edu import cli
from umirobot_edu.course import handin
from umirobot_edu.course.quiz.keys import key_token
from umirobot_edu.course.quiz.student import new_attempt, response_path, save_responses

ASSIGNMENT = "01_servo_maths"
KEY = bytes(range(32))


@pytest.fixture
def workspace(tmp_path, monkeypatch):
    """A workspace as the launcher leaves it (manifest, an assignment notebook), a quiz answer saved, a key installed."""
    import nbformat

    from umirobot_edu.course.launcher import MANIFEST

    assert MANIFEST == handin.WORKSPACE_MANIFEST  # the one name, written twice so handin loads no nbformat
    ws = tmp_path / "umirobot-course"
    (ws / "assignments" / ASSIGNMENT).mkdir(parents=True)
    (ws / MANIFEST).write_text(json.dumps({"files": {}, "sources": {}}))
    nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 1")]),
                   str(ws / "assignments" / ASSIGNMENT / f"{ASSIGNMENT}.ipynb"))
    (ws / "assignments" / ASSIGNMENT / ".ipynb_checkpoints").mkdir()
    (ws / "assignments" / ASSIGNMENT / ".ipynb_checkpoints" / "old-checkpoint.ipynb").write_text("{}")
    keys = tmp_path / "keys"
    monkeypatch.setenv("UMIROBOT_EDU_QUIZ_KEYS", str(keys))
    for var in ("JUPYTERHUB_API_TOKEN", "JUPYTERHUB_SERVICE_PREFIX", "UMIROBOT_QUIZ_SERVICE_URL"):
        monkeypatch.delenv(var, raising=False)
    assert cli.main(["quiz", "install-key", key_token("Ada Lovelace", KEY)]) == 0
    path = response_path(ws / "quizzes" / "responses", "02_servo_motors", "Ada Lovelace")
    save_responses(path, "02_servo_motors", "digest", "Ada Lovelace", [new_attempt("q1", ["b"])], key=KEY)
    return ws


def test_handin_bundles_notebooks_and_responses_named_after_the_key(workspace, monkeypatch, capsys):
    monkeypatch.chdir(workspace / "assignments" / ASSIGNMENT)  # inside the workspace: found upwards
    assert cli.main(["handin"]) == 0
    out = capsys.readouterr().out
    (zip_path,) = (workspace / "handins").glob("*.zip")
    assert zip_path.name.startswith("handin-ada_20lovelace-") and str(zip_path) in out
    assert "LMS" in out and "Add submission" in out
    with zipfile.ZipFile(zip_path) as zf:
        names = set(zf.namelist())
        manifest = json.loads(zf.read("handin.json"))
    assert names == {f"assignments/{ASSIGNMENT}/{ASSIGNMENT}.ipynb",
                     "quizzes/responses/02_servo_motors__ada_20lovelace.json", "handin.json"}
    assert manifest["student"] == "ada lovelace" and len(manifest["files"]) == 2
    assert all(len(f["sha256"]) == 64 for f in manifest["files"])


def test_no_handin_is_ever_overwritten_even_in_the_same_second(workspace):
    when = datetime(2027, 3, 1, 12, 0, 0, tzinfo=timezone.utc)
    first = handin.make_handin(workspace, now=when)
    before = first.path.read_bytes()
    second = handin.make_handin(workspace, now=when, student="ada lovelace")
    third = handin.make_handin(workspace, now=when)
    assert len({first.path, second.path, third.path}) == 3
    assert first.path.name == "handin-ada_20lovelace-20270301T120000Z.zip"
    assert second.path.name == "handin-ada_20lovelace-20270301T120000Z-2.zip"
    assert first.path.read_bytes() == before
    assert not list((workspace / "handins").glob(".handin-*.part")), "a temporary file was left behind"


def test_one_assignment_only_and_an_unknown_one_is_refused(workspace, capsys):
    one = handin.make_handin(workspace, assignment=ASSIGNMENT)
    assert f"-{ASSIGNMENT}-" in one.path.name and len(one.files) == 2
    assert cli.main(["handin", "--workspace", str(workspace), "--assignment", "07_nope"]) == 2
    err = capsys.readouterr().err
    assert "no assignment '07_nope'" in err and ASSIGNMENT in err


def test_outside_a_workspace_refused_naming_what_was_expected(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("JUPYTERHUB_API_TOKEN", raising=False)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["handin"]) == 2
    err = capsys.readouterr().err
    assert ".umirobot-course.json" in err and "umirobot-edu lab" in err and "--workspace" in err
    assert not list(tmp_path.rglob("*.zip"))
    (tmp_path / ".umirobot-edition.json").write_text("{}")  # the edition's clone is not the workspace
    assert cli.main(["handin"]) == 2
    assert "student edition" in capsys.readouterr().err


def test_without_a_key_the_name_is_asked_for(workspace, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("UMIROBOT_EDU_QUIZ_KEYS", str(tmp_path / "no-keys"))
    assert cli.main(["handin", "--workspace", str(workspace)]) == 2
    err = capsys.readouterr().err
    assert "quiz install-key" in err and "--name" in err
    assert cli.main(["handin", "--workspace", str(workspace), "--name", "s123"]) == 0
    (zip_path,) = (workspace / "handins").glob("*.zip")
    assert zip_path.name.startswith("handin-s123-")
    assert "other ids" in capsys.readouterr().out  # ada's answers are in the zip, and it says so


def test_on_the_hub_nothing_is_needed(workspace, monkeypatch, capsys):
    monkeypatch.setenv("JUPYTERHUB_API_TOKEN", "t")
    monkeypatch.chdir(workspace)
    assert cli.main(["handin"]) == 0
    assert "nothing to hand in here" in capsys.readouterr().out
    assert not (workspace / "handins").exists()


def test_names_are_valid_on_windows_and_members_use_slashes():
    name = handin.zip_name("Zoë O'Neil/2", datetime(2027, 3, 1, 23, 59, 1, tzinfo=timezone.utc), ASSIGNMENT)
    assert not set(name) & set('<>:"/\\|?*'), name  # Windows refuses these in a file name
    assert name.endswith("-20270301T235901Z.zip") and name.isascii()
    root = PureWindowsPath(r"C:\Users\zoe\umirobot-course")
    member = handin.member_name(root, root / "assignments" / ASSIGNMENT / f"{ASSIGNMENT}.ipynb")
    assert member == f"assignments/{ASSIGNMENT}/{ASSIGNMENT}.ipynb"
    mac = PurePosixPath("/Users/zoe/umirobot-course")
    assert handin.member_name(mac, mac / "quizzes" / "responses" / "a.json") == "quizzes/responses/a.json"


def test_handin_imports_nothing_posix_only():
    import ast

    tree = ast.parse(Path(handin.__file__).read_text())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    called = {f"{n.func.value.id}.{n.func.attr}" for n in ast.walk(tree) if isinstance(n, ast.Call)
              and isinstance(n.func, ast.Attribute) and isinstance(n.func.value, ast.Name)}
    assert not imported & {"fcntl", "pwd", "grp", "termios"}, imported
    assert not called & {"os.link", "os.geteuid", "os.chown", "os.fork"}, called


def test_the_notebooks_submit_button_hands_in_on_a_laptop(workspace, tmp_path, monkeypatch):
    """Off the hub the Submit cell every assignment ends with makes this assignment's hand-in zip and says where."""
    from umirobot_edu.ui.submit_button import SubmitButton

    folder = workspace / "assignments" / ASSIGNMENT
    monkeypatch.chdir(folder)  # the kernel's folder is the notebook's
    button = SubmitButton(ASSIGNMENT)
    assert "umirobot-feedback" not in str(button.widget.children[0].children)  # off the hub: no feedback button
    got = button.submit(save=False)
    assert got is not None and got.path.parent == workspace / "handins"
    assert str(got.path) in button.status.value and "LMS" in button.status.value
    # no key: the id box appears, and the id typed names the next zip
    monkeypatch.setenv("UMIROBOT_EDU_QUIZ_KEYS", str(tmp_path / "no-keys"))
    assert button.submit(save=False) is None and button.student_box.layout.display is None
    assert "quiz install-key" in button.status.value
    button.student_box.value = "s42"
    assert button.submit(save=False).path.name.startswith("handin-s42-01_servo_maths-")


def test_the_quiz_widget_says_how_to_install_the_key_and_hand_in(monkeypatch):
    from umirobot_edu.ui.quiz_widget import QuizWidget

    quiz = {"quiz": "00_demo", "title": "Demo", "digest": "d", "salt": "s",
            "questions": [{"id": "q1", "multiple": False, "text": "?", "answer_hash": "", "explanation_sealed": "",
                           "choices": [{"letter": "a", "text": "A"}, {"letter": "b", "text": "B"}]}]}
    help_ = QuizWidget(quiz).widget.children[-1].value
    assert "umirobot-edu quiz install-key" in help_ and "umirobot-edu handin" in help_ and "LMS" in help_

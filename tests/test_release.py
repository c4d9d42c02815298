"""The student edition (``umirobot-edu release``): built twice here, its whole history checked for secrets.

The secrets are read from the instructor sources (every line of every
solution region and instructor-only cell, every hidden test, every quiz's
explanations and correct choices), and every blob of the edition's history
(``git rev-list --objects --all``) is searched for them. Besides, a few checks
that do not go through ``release_secrets`` at all: raw searches for hidden test
names, the count of stubs per assignment, the files' names.

The edition's own ``./course test`` runs in the built edition with a venv shim
(a venv without pip whose ``.pth`` puts the edition first on ``sys.path`` and
this repository's installed packages after it, with the install stamp
``./course`` expects, so nothing is installed): by default on a fast subset
(``-k`` over the full collection, so every edition test still has to import);
``UMIROBOT_EDITION_FULL_TEST=1`` runs all of it (every lecture: many minutes).
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import re
import subprocess
import sys
import shutil
import sysconfig
from datetime import date, datetime, timezone
from pathlib import Path

import pytest

from conftest import working_tree_files
from umirobot_edu import cli
from umirobot_edu.course import launcher
from umirobot_edu.instructor.release.content import INSTRUCTOR_TESTS, MARKER, STUDENT_ASSIGNMENT, STUDENT_TESTS
from umirobot_edu.instructor.release.edition import NotAnEdition, ReleaseLeak, build_edition, due_assignments
from umirobot_edu.instructor.release.scan import history_blobs, instructor_secrets, normalise, scan

ROOT = Path(__file__).resolve().parents[1]
NAMES = sorted(p.parent.name for p in ROOT.glob("assignments/*/manifest.json"))
FAST_SUBSET = "02_servo_motors or test_every_link_of_the_index_resolves"
FIRST_COMMIT: dict[Path, str] = {}
FIRST_ASSIGNMENTS: dict[Path, list[str]] = {}
#: course.toml's first day (01 out) and the day 06 is released (01-05 due)
FIRST_DAY, LAST_RELEASE = date(2027, 2, 1), date(2027, 4, 19)


def git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=True).stdout.strip()


@pytest.fixture(scope="module")
def edition(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("edition") / "umirobot-edu"
    # the term of course.toml: the first release ships 01 only, the second (after 05 is due) all six;
    # allow_dirty: colleagues' and the test run's own files come and go in ROOT (its refusal has a test)
    first = build_edition(out, ROOT, on=FIRST_DAY, allow_dirty=True, scan_distributions=False)
    assert first == out
    FIRST_COMMIT[out] = git(out, "rev-parse", "HEAD")
    FIRST_ASSIGNMENTS[out] = sorted(p.name for p in (out / "assignments").iterdir() if p.is_dir())
    build_edition(out, ROOT, message="Release 2: week 2", on=LAST_RELEASE, allow_dirty=True)
    return out


@pytest.fixture(scope="module")
def secrets():
    found = instructor_secrets(ROOT)
    # not vacuous: every assignment and every quiz contributes secret lines
    origins = " ".join(found.lines.values())
    for a in sorted(ROOT.glob("assignments/*/manifest.json")):
        assert f"solution or instructor-only line of {a.parent.name}/" in origins, a
        assert f"of {a.parent.name}/tests_hidden.py" in origins, a
    for q in sorted(ROOT.glob("quizzes/[0-9][0-9]_*.md")):
        assert f"quizzes/{q.name}" in origins, q
    return found


def test_every_test_file_is_either_the_students_or_the_instructors():
    found = {p.name for p in (ROOT / "tests").glob("test_*.py")}
    unlisted = found - set(STUDENT_TESTS) - set(INSTRUCTOR_TESTS)
    assert not unlisted, (f"{sorted(unlisted)}: add each to STUDENT_TESTS (ships in the edition) or "
                          "INSTRUCTOR_TESTS in umirobot_edu/instructor/release/content.py")
    assert not set(STUDENT_TESTS) & set(INSTRUCTOR_TESTS)


def test_two_releases_are_two_commits_of_one_continuous_history(edition):
    commits = git(edition, "rev-list", "--parents", "HEAD").splitlines()
    assert len(commits) == 2
    second, first = commits[0].split(), commits[1].split()
    assert second[1] == first[0] == FIRST_COMMIT[edition]  # release 2's parent is release 1
    assert len(first) == 1  # release 1 is the root: nothing before it
    assert git(edition, "symbolic-ref", "HEAD") == "refs/heads/main"
    assert git(edition, "log", "-1", "--format=%s") == "Release 2: week 2"
    assert json.loads((edition / MARKER).read_text())["release"] == 2
    assert git(edition, "status", "--porcelain", "--untracked-files=no") == ""  # the folder is the release
    # a student's clone follows: a fresh clone sees both releases
    assert len(git(edition, "rev-list", "--all").splitlines()) == 2


def test_no_secret_in_any_blob_of_the_edition_history(edition):
    blobs = list(history_blobs(edition))
    assert len(blobs) > 150
    due = due_assignments(ROOT, datetime.combine(LAST_RELEASE, datetime.min.time(), tzinfo=timezone.utc))
    assert due == NAMES[:5]  # 06's solutions are still secret; every hidden test always is
    assert scan(blobs, instructor_secrets(ROOT, due)) == []


def test_the_scan_finds_what_it_looks_for(secrets):
    """The detector is not blind: the instructor's own files, and one planted line, are caught."""
    for a in sorted(ROOT.glob("assignments/*/manifest.json")):
        for name in ("tests_hidden.py", json.loads(a.read_text())["notebook"]):
            path = a.parent / name
            leaks = scan([(f"x/{name}.txt", path.read_bytes())], secrets)
            assert any("copy of the instructor" in l.what for l in leaks), path
            # the same content one byte longer is no copy, but its lines still are secrets
            assert any("line of" in l.what for l in scan([("x.txt", path.read_bytes() + b"\n")], secrets)), path
    line = next(k for k, v in secrets.lines.items() if "solution" in v)
    planted = json.dumps({"cells": [{"cell_type": "code", "source": ["x = 1\n", f"    {line}\n"]}]})
    assert scan([("lectures/leak.ipynb", planted.encode())], secrets)
    assert scan([("quizzes/01_welcome_and_the_kit.md", b"x")], secrets)
    assert scan([("a/b_autograder.zip", b"PK\x03\x04...")], secrets)


def test_instructor_only_cells_and_solution_regions_are_secrets(tmp_path):
    folder = tmp_path / "assignments" / "99_demo"
    folder.mkdir(parents=True)
    cells = [{"cell_type": "markdown", "metadata": {"tags": ["instructor-only"]},
              "source": ["Grading note: accept any sign of the quaternion\n"]},
             {"cell_type": "code", "metadata": {}, "source": [
                 "def f(x):\n", "    ### BEGIN SOLUTION\n", "    return x * 2.5 + 0.125\n", "    ### END SOLUTION\n"]}]
    (folder / "99_demo.ipynb").write_text(json.dumps({"cells": cells, "nbformat": 4, "nbformat_minor": 5}))
    (folder / "tests_hidden.py").write_text("def test_f_doubles_and_a_half(student, ref, rng):\n    pass\n")
    (folder / "manifest.json").write_text(json.dumps({"notebook": "99_demo.ipynb"}))
    found = instructor_secrets(tmp_path)
    assert {normalise(x) for x in ("Grading note: accept any sign of the quaternion", "return x*2.5 + 0.125",
                                   "def test_f_doubles_and_a_half(student, ref, rng):")} <= set(found.lines)
    assert normalise("def f(x):") not in found.lines  # the student gets that line


def test_hidden_test_names_and_seeds_never_ship(edition):
    """Raw searches, independent of release_secrets: hidden tests' names, manifests' seeds."""
    everything = b"\n".join(data for _, data in history_blobs(edition))
    for manifest in sorted(ROOT.glob("assignments/*/manifest.json")):
        m = json.loads(manifest.read_text())
        hidden = [t["name"] for t in m["tests"] if t.get("visibility") != "visible"]
        assert hidden, manifest
        for name in hidden:
            assert f"def {name}(".encode() not in everything, name
        assert f'"seed": {m["seed"]}'.encode() not in everything, manifest


def test_the_edition_holds_student_files_only(edition):
    paths = set()
    for commit in git(edition, "rev-list", "HEAD").splitlines():
        paths |= set(git(edition, "ls-tree", "-r", "--name-only", commit).splitlines())
    assert not [p for p in paths if p.endswith(("tests_hidden.py", ".zip")) or "/grading/" in p and
                not p.startswith("umirobot_edu/")]
    assert not [p for p in paths if p.startswith("quizzes/") and p.endswith(".md") and p != "quizzes/README.md"]
    assert not [p for p in paths if p.startswith("assignments/") and p.endswith("manifest.json")]
    assert {f"tests/{t}" for t in STUDENT_TESTS} <= paths
    assert not {"tests/test_grading.py", "tests/test_quiz_grade.py", "tests/test_release.py"} & paths
    assert not [p for p in paths if p.startswith("tests/grading_submissions")]
    for required in ("course", "README.md", "pyproject.toml", "lectures/lecture_checks/__init__.py",
                     "firmware/UMIRobot/UMIRobot.ino", "deploy/jupyterhub/image/postBuild", "docs/robot-facts.md",
                     "LICENSE", "LICENSES/CC-BY-4.0.txt", "CITATION.cff", "CHANGELOG.md", "docs/serial-ports.md"):
        assert required in paths, required
    # the edition's own README: every relative link leads to a file the edition has
    readme = (edition / "README.md").read_text()
    links = [t.split("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", readme) if not re.match(r"[a-z]+:|#", t)]
    assert "docs/serial-ports.md" in links and "LICENSES/CC-BY-4.0.txt" in links
    assert not [t for t in links if not (edition / t).is_file()], links
    assert (edition / "course").stat().st_mode & 0o111  # still executable
    for quiz in sorted(ROOT.glob("quizzes/[0-9][0-9]_*.md")):
        data = json.loads((edition / "quizzes" / f"{quiz.stem}.quiz.json").read_text())
        assert data["format"] == "umirobot-edu-quiz-student"
        # course.toml grades the quizzes on the hub: the edition's files hold no trace of an answer
        assert data["mode"] == "hub" and "salt" not in data, quiz
        assert not [q for q in data["questions"] if set(q) - {"id", "multiple", "text", "choices"}], quiz
    assert "on the course's JupyterHub" in (edition / "quizzes" / "README.md").read_text()
    for manifest in sorted(ROOT.glob("assignments/*/manifest.json")):
        m = json.loads(manifest.read_text())
        public = json.loads((edition / "assignments" / manifest.parent.name / STUDENT_ASSIGNMENT).read_text())
        assert set(public) == {"format", "name", "title", "notebook", "files", "functions", "forbidden_imports"}
        instructor = (manifest.parent / m["notebook"]).read_text()
        student = (edition / "assignments" / manifest.parent.name / m["notebook"]).read_text()
        regions = instructor.count("### BEGIN SOLUTION")
        assert regions and student.count("raise NotImplementedError") >= regions, manifest
        assert "BEGIN SOLUTION" not in student and "instructor-only" not in student
    # the lectures ship without outputs
    for nb in sorted((edition / "lectures").glob("*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        assert all(not c.get("outputs") for c in cells if c["cell_type"] == "code"), nb


def test_no_instructor_commit_or_tree_in_the_edition(edition):
    if not (ROOT / ".git").exists():
        pytest.skip("the instructor tree is not a git repository here")
    ours = set(git(ROOT, "rev-list", "--all").splitlines())
    ours |= {git(ROOT, "rev-parse", f"{c}^{{tree}}") for c in list(ours)[:50]}
    theirs = {row.split()[0] for row in git(edition, "rev-list", "--objects", "--all").splitlines()}
    assert ours and not ours & theirs


def test_a_workspace_synced_from_the_edition_holds_the_whole_course(edition, tmp_path):
    report = launcher.sync_workspace(tmp_path / "ws", root=edition)
    files = set(report.added)
    assert len([f for f in files if f.startswith("assignments/") and f.endswith(".ipynb")]) == 6
    assert len([f for f in files if f.startswith("quizzes/") and f.endswith(".quiz.json")]) == 13 + 2  # + on demand
    assert "lectures/lecture_checks/__init__.py" in files
    assert not [f for f in files if f.endswith(("tests_hidden.py", ".md", "assignment.json"))]
    index = json.loads((tmp_path / "ws" / launcher.INDEX).read_text())["cells"][0]["source"]
    links = re.findall(r"\]\(([^)\s]+)\)", "".join(index))
    assert len([l for l in links if l.startswith("assignments/")]) == 6
    assert all((tmp_path / "ws" / l).is_file() for l in links), links


@pytest.mark.parametrize("kind", ["files", "foreign_repo", "instructor", "uncommitted", "a_file"])
def test_refuses_a_folder_that_is_not_a_previous_edition(kind, edition, tmp_path):
    out = tmp_path / "out"
    if kind == "files":
        out.mkdir()
        (out / "notes.txt").write_text("mine")
        expected = "not a git repository"
    elif kind == "foreign_repo":
        out.mkdir()
        subprocess.run(["git", "init", "-q", str(out)], check=True)
        (out / "x").write_text("x")
        subprocess.run(["git", "-C", str(out), "add", "x"], check=True)
        subprocess.run(["git", "-C", str(out), "-c", "user.name=a", "-c", "user.email=a@b", "commit", "-qm", "x"],
                       check=True)
        expected = "not a student edition"
    elif kind == "instructor":
        out, expected = ROOT, "instructor"
    elif kind == "uncommitted":
        subprocess.run(["git", "clone", "-q", str(edition), str(out)], check=True)
        (out / "README.md").write_text("edited by hand")
        expected = "changes no release made"
    else:
        out.write_text("x")
        expected = "is a file"
    listing = (lambda: None) if kind == "instructor" else (  # colleagues' files come and go in ROOT
        lambda: sorted(p.name for p in out.iterdir()) if out.is_dir() else out.read_text())
    before = listing()
    with pytest.raises(NotAnEdition, match=expected):
        build_edition(out, ROOT, allow_dirty=True)
    assert listing() == before  # nothing written


def test_cli_release_names_the_problem(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    assert cli.main(["release", "--out", str(tmp_path)]) == 2
    assert "not a student edition" in capsys.readouterr().err


def test_cli_check_searches_the_history(edition, capsys):
    assert cli.main(["release", "--out", str(edition), "--check", "--date", str(LAST_RELEASE)]) == 0
    assert "0 secret(s)" in capsys.readouterr().out
    # before 05 is due, 06's provided module (05's switching error) counts as a leak
    assert cli.main(["release", "--out", str(edition), "--check", "--date", "2027-04-01"]) == 1
    assert "provided_06.py" in capsys.readouterr().out


def test_a_leak_stops_the_release_before_any_commit(tmp_path, monkeypatch):
    from umirobot_edu.instructor.release import docs as release_docs
    from umirobot_edu.instructor.release import edition as release

    secret = next(k for k, v in instructor_secrets(ROOT).lines.items() if "tests_hidden" in v)
    for readme in ("QUIZZES_README", "QUIZZES_README_HUB"):  # whichever the course file's quiz mode ships
        monkeypatch.setattr(release_docs, readme, f"oops\n{secret}\n")
    with pytest.raises(ReleaseLeak, match="quizzes/README.md"):
        release.build_edition(tmp_path / "ed", ROOT, allow_dirty=True)
    assert not (tmp_path / "ed").exists()


# -- the schedule: course.toml releases assignments; later ones carry no earlier solution not yet due ---
def test_releases_follow_the_course_file_in_one_history(edition):
    assert FIRST_ASSIGNMENTS[edition] == ["01_servo_maths"]
    assert sorted(p.name for p in (edition / "assignments").iterdir() if p.is_dir()) == NAMES
    first = json.loads(git(edition, "show", f"{FIRST_COMMIT[edition]}:{MARKER}"))
    assert first["assignments"] == ["01_servo_maths"] and first["released_at"].startswith("2027-02-01")
    body = git(edition, "log", "-1", "--format=%b")
    assert "Instructor commit: " in body and "Assignments: 01_servo_maths, 02_quaternions" in body
    # 04's provided module came with it, built from the library: no import of the course library
    provided = (edition / "assignments" / "04_jacobians" / "provided_04.py").read_text()
    assert "def hamilton_product(" in provided and "def frames(" in provided
    assert not re.search(r"^\s*(import|from) umirobot_edu", provided, re.M), "a provided module imports nothing"


def _instructor_copy(tmp_path: Path) -> Path:
    """A committed copy of this instructor tree (the release refuses uncommitted changes)."""
    src = tmp_path / "instructor"
    # the files a commit would hold, and nothing else: a copy of the folder took the other Pythons' venvs
    # too (.venv-py3.X, .venv-colab: gigabytes, and half-written while tests/test_pythons.py installs them)
    for rel in working_tree_files(ROOT):
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, src / rel, follow_symlinks=False)
    for args in (["init", "-q", "-b", "main"], ["add", "-A"],
                 ["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "course"]):
        subprocess.run(["git", "-C", str(src), *args], check=True, capture_output=True)
    return src


def test_a_solution_line_pasted_into_a_lecture_or_a_doc_is_refused_by_file_and_line(tmp_path):
    """The paste that used to pass: a line is secret wherever else in the instructor tree it appears."""
    src = _instructor_copy(tmp_path)
    secrets = instructor_secrets(src)
    solution = []
    for cell in json.loads((src / "assignments/01_servo_maths/01_servo_maths.ipynb").read_text())["cells"]:
        for line in "".join(cell["source"]).splitlines():
            if "01_servo_maths.ipynb" in secrets.lines.get(normalise(line), ""):
                solution.append(line.strip())
    assert len(solution) >= 2
    lecture = sorted((src / "lectures").glob("03_*.ipynb"))[0]
    nb = json.loads(lecture.read_text())
    nb["cells"][-1]["source"] = "".join(nb["cells"][-1]["source"]) + "\n# a worked example\n" + solution[0] + "\n"
    lecture.write_text(json.dumps(nb, indent=1))
    doc = src / "docs" / "robot-facts.md"
    doc.write_text(doc.read_text() + "\n    " + solution[1] + "\n")
    subprocess.run(["git", "-C", str(src), "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qam", "paste"],
                   check=True)
    with pytest.raises(ReleaseLeak) as caught:
        build_edition(tmp_path / "ed", src, on=FIRST_DAY)
    text = str(caught.value)
    cell = len(nb["cells"]) - 1
    assert f"lectures/{lecture.name}, cell {cell}, line" in text, text
    doc_line = len(doc.read_text().splitlines())
    assert f"docs/robot-facts.md, line {doc_line}" in text, text
    assert not (tmp_path / "ed").exists()


def test_the_release_refuses_uncommitted_changes_and_records_its_commit(tmp_path):
    src = _instructor_copy(tmp_path)
    head = git(src, "rev-parse", "HEAD")
    (src / "docs" / "notes.md").write_text("not committed yet\n")
    with pytest.raises(Exception, match="not committed.*--allow-dirty"):
        build_edition(tmp_path / "ed", src, on=FIRST_DAY)
    assert not (tmp_path / "ed").exists()
    build_edition(tmp_path / "ed", src, on=FIRST_DAY, allow_dirty=True, scan_distributions=False)
    assert f"Instructor commit: {head}-dirty" in git(tmp_path / "ed", "log", "-1", "--format=%b")
    (src / "docs" / "notes.md").unlink()
    build_edition(tmp_path / "ed", src, on=date(2027, 2, 15), assignments=["03"], scan_distributions=False)
    marker = json.loads((tmp_path / "ed" / MARKER).read_text())
    # --assignments overrides the course file (02's date has come, but it is not named), 01 kept from release 1
    assert marker["assignments"] == ["01_servo_maths", "03_forward_kinematics"]
    assert marker["source_commit"] == head
    # --assignments cannot ship 06 early: its provided module holds 05's solution, not yet due
    with pytest.raises(ReleaseLeak, match="provided_06.py.*05_switching_control"):
        build_edition(tmp_path / "ed", src, on=date(2027, 2, 15), assignments=["06"])


def test_a_hub_graded_edition_refuses_a_local_quiz_file(tmp_path, monkeypatch):
    """quiz_mode = "hub": should the hub files ever come out as local ones (salted hashes), nothing ships."""
    from umirobot_edu.course.quiz import student

    monkeypatch.setattr(student, "hub_text", lambda local: json.dumps(local))  # a bug that keeps the salt
    with pytest.raises(ReleaseLeak, match=r"quizzes/01_\w+\.quiz\.json: a local quiz file"):
        build_edition(tmp_path / "ed", ROOT, on=FIRST_DAY, allow_dirty=True, scan_distributions=False)
    assert not (tmp_path / "ed").exists()


def test_a_course_file_that_is_wrong_says_what_and_where(tmp_path):
    from umirobot_edu.instructor.course_file import CourseFileError, parse_course

    good = (ROOT / "course.toml").read_text()
    bad = {good.replace('kind = "assignment"', 'kind = "homework"', 1): "kind 'homework' is not one of",
           good.replace("due = 2027-02-14", "due = 2027-01-14", 1): "must come after release",
           good.replace("due = 2027-02-14", "due = \"soon\"", 1): "expected a TOML date",
           good.replace('id = "02_quaternions"', 'id = "01_servo_maths"', 1): "listed twice",
           good + "[[assessment]]\nid = 'x'\n": "missing ['kind', 'release', 'due']",
           "[[assessment\n": "not valid TOML",
           good.replace('quiz_mode = "hub"', 'quiz_mode = "online"', 1): "quiz_mode is 'online'; expected one of",
           "quizmode = 'hub'\n" + good.replace('quiz_mode = "hub"', "", 1): "unknown key(s) ['quizmode']"}
    for text, message in bad.items():
        with pytest.raises(CourseFileError, match=re.escape(message)):
            parse_course(text, Path("course.toml"))
    course = parse_course(good)
    assert [a.id for a in course.of_kind("assignment")] == NAMES and course.quiz_mode == "hub"
    assert parse_course(good.replace('quiz_mode = "hub"', "", 1)).quiz_mode == "local"  # the default
    day = lambda d: datetime.combine(d, datetime.min.time(), tzinfo=timezone.utc)  # noqa: E731
    assert course.released(day(date(2027, 3, 15))) == NAMES[:4]


# -- the edition is the students' library only ---------------------------------------------------
INSTRUCTOR_COMMANDS = {"assign", "grade", "similarity", "gradebook", "feedback", "handins", "release", "hub", "collect"}


def _edition_python(edition: Path, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run Python on the edition's library alone: the edition first, our packages' folder after it, no .pth files.

    ``-S`` keeps ``site`` from running this repository's editable-install hook, which
    would find ``umirobot_edu.instructor`` in this tree for a package the edition lacks.
    """
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(edition), sysconfig.get_paths()["purelib"]])}
    return subprocess.run([sys.executable, "-S", *args], capture_output=True, text=True, env=env,
                          cwd=cwd or edition, timeout=120)


def test_the_edition_ships_no_instructor_module(edition):
    paths = set(git(edition, "ls-tree", "-r", "--name-only", "HEAD").splitlines())
    assert "umirobot_edu/course/launcher.py" in paths and "umirobot_edu/arms/serial/driver.py" in paths
    assert not [p for p in paths if p.startswith("umirobot_edu/instructor")]
    assert "umirobot_edu.instructor" not in (edition / "pyproject.toml").read_text()
    assert "umirobot_edu.student_versions" in (ROOT / "pyproject.toml").read_text()  # the table it dropped


def test_the_editions_help_lists_student_commands_only(edition):
    which = _edition_python(edition, "-c", "import umirobot_edu; print(umirobot_edu.__file__)")
    assert which.stdout.strip() == str(edition / "umirobot_edu" / "__init__.py"), which.stderr
    out = _edition_python(edition, "-m", "umirobot_edu", "--help")
    assert out.returncode == 0, out.stderr
    listed = set(re.findall(r"^  (\S+) ", out.stdout, re.M))
    assert listed == set(cli.COMMANDS), out.stdout
    assert not listed & INSTRUCTOR_COMMANDS
    quiz = _edition_python(edition, "-m", "umirobot_edu", "quiz", "--help")
    assert quiz.returncode == 0 and "install-key" in quiz.stdout, quiz.stderr
    assert not re.search(r"\b(check|grade|export|keys|collect)\b", quiz.stdout.split("positional arguments")[-1])
    refused = _edition_python(edition, "-m", "umirobot_edu", "grade", "--help")
    assert refused.returncode == 2 and "unknown command 'grade'" in refused.stderr


def test_the_instructors_help_lists_both_products():
    out = subprocess.run([sys.executable, "-m", "umirobot_edu", "--help"], capture_output=True, text=True,
                         timeout=120, cwd=ROOT)
    listed = set(re.findall(r"^  (\S+) ", out.stdout, re.M))
    assert set(cli.COMMANDS) | INSTRUCTOR_COMMANDS == listed, out.stdout


def test_the_editions_wheel_holds_no_instructor_module(edition, tmp_path):
    import zipfile

    source = tmp_path / "source"  # a copy: building writes build/ and *.egg-info/ beside the sources
    subprocess.run(["git", "clone", "-q", str(edition), str(source)], check=True)
    out = tmp_path / "dist"
    # the PEP 517 hook itself, with this environment's setuptools: no build isolation, nothing downloaded
    build = subprocess.run([sys.executable, "-c", "import sys, setuptools.build_meta as b; "
                            "print(b.build_wheel(sys.argv[1]))", str(out)],
                           capture_output=True, text=True, cwd=source, timeout=300)
    assert build.returncode == 0, build.stderr[-3000:]
    wheel = out / build.stdout.strip().splitlines()[-1]
    names = zipfile.ZipFile(wheel).namelist()
    assert "umirobot_edu/course/launcher.py" in names and "umirobot_edu/arms/serial/driver.py" in names
    assert not [n for n in names if n.startswith("umirobot_edu/instructor")]
    entry_points = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    text = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "umirobot_edu.viewer_transports" in text and "instructor" not in text
    # the edition's pyproject keeps the licence and its files: both texts in the wheel's metadata
    dist_info = entry_points.rsplit("/", 1)[0]
    metadata = zipfile.ZipFile(wheel).read(f"{dist_info}/METADATA").decode()
    assert "License-Expression: MIT AND CC-BY-4.0" in metadata.splitlines()
    assert {f"{dist_info}/licenses/LICENSE", f"{dist_info}/licenses/LICENSES/CC-BY-4.0.txt"} <= set(names)
    # and it is the course (issue 24): the lectures, their checks, the quizzes' student files, the released
    # assignments' student versions and the firmware, staged by the edition's own setup.py
    course = [n[len("umirobot_edu/_course/"):] for n in names if n.startswith("umirobot_edu/_course/")]
    assert len([n for n in course if n.startswith("lectures/") and n.endswith(".ipynb")]) == 13 + 2  # + on demand
    assert "lectures/lecture_checks/lecture_08.py" in course and "firmware/UMIRobot/UMIRobot.ino" in course
    assert len([n for n in course if n.startswith("quizzes/") and n.endswith(".quiz.json")]) == 13 + 2
    shipped = {p.relative_to(edition).as_posix() for folder in (edition / "assignments").iterdir()
               if (folder / "assignment.json").is_file() for p in folder.iterdir() if p.is_file()}
    assert shipped and {n for n in course if n.startswith("assignments/")} == shipped
    assert not [n for n in course if n.endswith(".md") and n.startswith("quizzes/")]
    assert not [n for n in course if "tests_hidden" in n or n.endswith("manifest.json")]


def test_the_wheel_and_sdist_a_release_builds_are_scanned_member_by_member(tmp_path, monkeypatch, secrets):
    """A release builds the edition's wheel and sdist and scans every file in them: a secret that only a
    build adds (a stray MANIFEST.in, a data file picked up by a glob) stops the release, naming archive and file."""
    import tarfile

    from umirobot_edu.instructor.release import edition as release
    from umirobot_edu.instructor.release.scan import archive_files, scan

    real = release.build_distributions
    built: list[Path] = []

    def with_a_stray_file(project, out):
        archives = real(project, out)
        for archive in archives:  # kept: the release's own folder is gone when it returns
            built.append(Path(shutil.copy(archive, tmp_path / archive.name)))
        sdist = next(a for a in archives if a.name.endswith(".tar.gz"))
        secret = next(k for k, v in secrets.lines.items() if "01_servo_maths.ipynb" in v)
        stray = tmp_path / "stray.py"
        stray.write_text(f"# picked up by a glob\n{secret}\n")
        with tarfile.open(sdist) as old:
            members = [(m, old.extractfile(m).read() if m.isfile() else None) for m in old.getmembers()]
        with tarfile.open(sdist, "w:gz") as new:
            for member, data in members:
                new.addfile(member, io.BytesIO(data) if data is not None else None)
            new.add(stray, arcname=f"{members[0][0].name.split('/')[0]}/umirobot_edu/data/stray.py")
        return archives

    monkeypatch.setattr(release, "build_distributions", with_a_stray_file)
    with pytest.raises(ReleaseLeak, match=r"\.tar\.gz!umirobot_edu/data/stray\.py, line 2: a solution"):
        release.build_edition(tmp_path / "ed", ROOT, on=FIRST_DAY, allow_dirty=True)
    assert not (tmp_path / "ed").exists()
    # the honest wheel of the same build: every member read, none a secret (01 not yet due)
    wheel = next(a for a in built if a.suffix == ".whl")
    members = list(archive_files(wheel))
    assert any(name.endswith("!umirobot_edu/maths/quaternion.py") for name, _ in members)
    assert scan(members, secrets) == []


def test_edition_pyproject_drops_only_the_instructors_tables():
    from umirobot_edu.instructor.release.content import EditionContentError, edition_pyproject

    text = (ROOT / "pyproject.toml").read_text()
    out = edition_pyproject(text)
    assert "umirobot_edu.instructor" not in out
    # nor the instructor's own extra: students install no grading sandbox, similarity tool or course file reader
    assert "instructor = [" in text and "instructor = [" not in out
    assert not {"pyseccomp", "copydetect"} & set(re.findall(r'"([a-z]+)[=<>]', out))
    dropped = set(text.splitlines()) - set(out.splitlines())
    assert any(line.startswith("[project.entry-points") for line in dropped)
    assert all("[project]" != line for line in dropped) and 'name = "umirobot-edu"' in out
    with pytest.raises(EditionContentError, match="outside a table of its own"):
        edition_pyproject('# see umirobot_edu.instructor\n[project]\nname = "x"\n')


# -- the edition's own ./course test ---------------------------------------------------------------
def _venv_shim(edition: Path) -> None:
    """A venv for the edition that reuses this repository's installed packages (see the module doc)."""
    venv = edition / ".venv"
    subprocess.run([getattr(sys, "_base_executable", sys.executable), "-m", "venv", "--without-pip", str(venv)],
                   check=True)
    purelib = subprocess.run([str(venv / "bin" / "python"), "-c",
                              "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    ours = sysconfig.get_paths()["purelib"]
    # the edition first (like its editable install), then our packages with their own .pth files
    (Path(purelib) / "_edition_test.pth").write_text(f"{edition}\nimport site; site.addsitedir({ours!r})\n")
    stamp = hashlib.sha256((edition / "pyproject.toml").read_bytes()).hexdigest()[:16]
    (venv / ".installed").write_text(f"{stamp} .[test]\n")  # ./course installs nothing
    proxy = Path(sys.prefix) / "node_modules"
    if proxy.is_dir():
        (venv / "node_modules").symlink_to(proxy)


def test_the_editions_course_test_passes(edition):
    _venv_shim(edition)
    check = subprocess.run([str(edition / ".venv" / "bin" / "python"), "-c",
                            "import umirobot_edu; print(umirobot_edu.__file__)"],
                           capture_output=True, text=True, cwd="/", check=True)
    assert check.stdout.strip() == str(edition / "umirobot_edu" / "__init__.py")  # the edition's library
    subset = [] if os.environ.get("UMIROBOT_EDITION_FULL_TEST") == "1" else ["-k", FAST_SUBSET]
    run = subprocess.run([str(edition / "course"), "test", "-q", *subset], cwd=edition,
                         capture_output=True, text=True, timeout=3600)
    tail = "\n".join((run.stdout + run.stderr).splitlines()[-30:])
    assert run.returncode == 0, tail
    assert re.search(r"\d+ passed", run.stdout), tail
    assert git(edition, "status", "--porcelain", "--untracked-files=no") == ""  # testing changed no file


# -- the edition in a browser (issue 30): binder/, the Binder and Colab buttons, the lectures' Colab cell ----
def test_only_the_edition_has_a_binder_folder_and_it_names_no_instructor_tool(edition):
    from umirobot_edu.instructor.release.content import BINDER_DIR

    assert not (ROOT / BINDER_DIR).exists(), "this repository holds the solutions: never one click from a Binder"
    shipped = git(edition, "ls-tree", "-r", "--name-only", "HEAD", f"{BINDER_DIR}/").splitlines()
    assert shipped == ["binder/postBuild", "binder/runtime.txt"]
    assert git(edition, "ls-files", "-s", "binder/postBuild").startswith("100755")  # repo2docker runs it
    for name in shipped:
        text = (edition / name).read_text().lower()
        for word in ("instructor", "solution", "hidden", "manifest", "grading", "key"):
            assert word not in text, f"{name} names {word!r}"
    # this course's quizzes are graded on the hub: Binder's workspace gets the hub's files too
    assert 'UMIROBOT_QUIZ_MODE="${UMIROBOT_QUIZ_MODE:-hub}"' in (edition / "binder/postBuild").read_text()
    # no public URL given: the README says how to make the buttons, and no lecture installs anything
    readme = (edition / "README.md").read_text()
    assert "## In a browser: Binder and Colab" in readme and "--public-url" in readme
    assert "mybinder.org/badge_logo.svg" not in readme
    assert not [nb for nb in (edition / "lectures").glob("*.ipynb") if "google.colab" in nb.read_text()]


def test_a_public_url_gives_the_buttons_and_each_lecture_a_colab_cell(tmp_path):
    from umirobot_edu.instructor.release.binder import COLAB_CELL_MARK
    from umirobot_edu.instructor.release.content import stage_edition

    url = "https://github.com/example/umirobot-course"
    stage_edition(ROOT, tmp_path, {"release": 1, "quiz_mode": "local", "public_url": url})
    readme = (tmp_path / "README.md").read_text()
    assert ("(https://mybinder.org/v2/gh/example/umirobot-course/main"
            "?urlpath=lab/tree/umirobot-course/index.ipynb)") in readme
    assert ("(https://colab.research.google.com/github/example/umirobot-course/blob/main/"
            "lectures/01_welcome_and_the_kit.ipynb)") in readme
    assert (tmp_path / "lectures/01_welcome_and_the_kit.ipynb").is_file()
    lectures = sorted((tmp_path / "lectures").glob("*.ipynb")) + sorted((tmp_path / "lectures/on_demand").glob("*.ipynb"))
    assert len(lectures) >= 13
    for nb in lectures:
        code = [c for c in json.loads(nb.read_text())["cells"] if c["cell_type"] == "code"]
        first = "".join(code[0]["source"])
        assert first.startswith(COLAB_CELL_MARK), nb.name
        assert "umirobot-edu @ git+https://github.com/example/umirobot-course@main" in first
        assert "from lecture_checks import check" in "".join(code[1]["source"]), nb.name  # the lecture's own
        assert sum(COLAB_CELL_MARK in "".join(c["source"]) for c in code) == 1


def test_the_colab_cell_does_nothing_elsewhere_and_on_colab_installs_and_syncs(tmp_path, monkeypatch):
    import types

    from umirobot_edu.instructor.release.binder import colab_cell

    cell = colab_cell("https://github.com/example/umirobot-course")
    ran: list[list[str]] = []
    monkeypatch.setattr(subprocess, "run", lambda argv, **kw: ran.append(argv))
    monkeypatch.chdir(tmp_path)
    monkeypatch.delitem(sys.modules, "google.colab", raising=False)
    exec(compile(cell, "colab-cell", "exec"), {})
    assert not ran and Path.cwd() == tmp_path and not list(tmp_path.iterdir())
    # on Colab (a stand-in module; the install itself is recorded, not run: the course is installed here)
    monkeypatch.setitem(sys.modules, "google.colab", types.ModuleType("google.colab"))
    monkeypatch.setenv("UMIROBOT_WORKSPACE", str(tmp_path / "ws"))
    exec(compile(cell, "colab-cell", "exec"), {})
    assert ran == [[sys.executable, "-m", "pip", "install", "-q",
                    "umirobot-edu @ git+https://github.com/example/umirobot-course@main"]]
    assert Path.cwd() == tmp_path / "ws" / "lectures"
    assert (Path.cwd() / "lecture_checks" / "__init__.py").is_file()  # `from lecture_checks import check`
    assert (tmp_path / "ws" / "quizzes").is_dir()  # show_quiz looks in ../quizzes


def test_the_public_url_is_checked_and_kept_by_later_releases(tmp_path):
    with pytest.raises(ValueError, match="GitHub"):
        build_edition(tmp_path / "e", ROOT, on=FIRST_DAY, allow_dirty=True, scan_distributions=False,
                      public_url="https://gitlab.example.edu/course")
    assert not (tmp_path / "e").exists() or not any((tmp_path / "e").iterdir())
    url = "https://github.com/example/umirobot-course"
    out = build_edition(tmp_path / "e", ROOT, on=FIRST_DAY, allow_dirty=True, scan_distributions=False, public_url=url)
    build_edition(out, ROOT, on=LAST_RELEASE, allow_dirty=True, scan_distributions=False)
    assert json.loads((out / MARKER).read_text())["public_url"] == url
    assert "mybinder.org/v2/gh/example/umirobot-course/main" in (out / "README.md").read_text()

"""The wheel is the course (issue 24): built, installed into a fresh venv outside the repository, run from there.

The wheel is built from a copy of the tracked files with the PEP 517 hook
(``pip wheel --no-build-isolation``: offline), installed with ``--no-deps``
into a new venv in a temporary folder, and every student command runs from a
folder outside the repository: ``lab --sync-only`` (then lecture 08 from the
synced workspace), ``doctor``, ``firmware build``, ``board --emulate`` and
``quiz install-key``. The venv gets its dependencies by a ``.pth`` line to this
venv's site-packages (not its editable install of the package, which only the
site folder's own ``.pth`` files would load): downloading numpy, JupyterLab
and the rest for every run would cost minutes and need the network; ``pip
check`` in the new venv checks that the wheel's declared dependencies are met.
"""
from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import require_tool, working_tree_files
from umirobot_edu.course.course_files import N_LECTURES

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 300


def _tracked_copy(dst: Path) -> Path:
    """The tracked files of this checkout (as they are in the working tree), copied to ``dst``."""
    for rel in working_tree_files(ROOT):
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, dst / rel)
    return dst


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv python, its bin folder, a folder outside the repository, the wheel) with the course's wheel installed."""
    require_tool(shutil.which("git") is not None, "git", "apt-get install -y git")
    base = tmp_path_factory.mktemp("wheel")
    source = _tracked_copy(base / "source")
    out = base / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                    "-q", "-w", str(out), str(source)], check=True, timeout=TIMEOUT_S)
    wheel = next(out.glob("umirobot_edu-*.whl"))
    venv = base / "venv"
    subprocess.run([getattr(sys, "_base_executable", sys.executable), "-m", "venv", str(venv)], check=True,
                   timeout=TIMEOUT_S)
    bindir = venv / ("Scripts" if os.name == "nt" else "bin")
    python = bindir / ("python.exe" if os.name == "nt" else "python")
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    # the dependencies: this venv's site-packages as a plain path (its .pth files, the editable install among
    # them, are not processed from there)
    Path(purelib, "umirobot-test-dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)], check=True,
                   timeout=TIMEOUT_S)
    outside = base / "elsewhere"
    outside.mkdir()
    return python, bindir, outside, wheel


def _env(outside: Path, **extra) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "UMIROBOT_COURSE", "VIRTUAL_ENV")}
    return dict(env, HOME=str(outside), UMIROBOT_CACHE=str(outside / "cache"), **extra)


def _run(installed, *args, **env) -> subprocess.CompletedProcess:
    python, bindir, outside, _ = installed
    return subprocess.run([str(bindir / "umirobot-edu"), *args], cwd=outside, env=_env(outside, **env),
                          capture_output=True, text=True, timeout=TIMEOUT_S)


def test_the_wheel_carries_the_course_and_no_secret(installed):
    *_, wheel = installed
    names = zipfile.ZipFile(wheel).namelist()
    course = [n for n in names if n.startswith("umirobot_edu/_course/")]
    lectures = [n for n in course if n.startswith("umirobot_edu/_course/lectures/") and n.endswith(".ipynb")]
    assert len(lectures) == N_LECTURES + 2  # and the on-demand A and B in lectures/on_demand/
    assert len([n for n in course if n.endswith(".quiz.json")]) == N_LECTURES + 2
    for needed in ("lectures/lecture_checks/lecture_08.py", "firmware/UMIRobot/UMIRobot.ino",
                   "firmware/emulator/umirobot_sim.c"):
        assert f"umirobot_edu/_course/{needed}" in names
    assert "umirobot_edu/ui/static/widget_view.js" in names
    # never the quiz sources (their keys), an instructor's assignment (solutions, hidden tests) or a build
    assert not [n for n in course if n.endswith(".md") and "/quizzes/" in n]
    assert not [n for n in course if "/assignments/" in n or "tests_hidden" in n or "/build/" in n]
    quiz = json.loads(zipfile.ZipFile(wheel).read("umirobot_edu/_course/quizzes/08_dh_and_forward_kinematics.quiz.json"))
    for question in quiz["questions"]:  # the student file: a salted hash of the answer, never which choice is right
        assert set(question) == {"id", "multiple", "text", "choices", "answer_hash", "explanation_sealed"}, question
        assert all(set(choice) == {"letter", "text"} for choice in question["choices"])


def test_the_installed_package_is_the_wheels_not_the_repositorys(installed):
    python, _, outside, _ = installed
    where = subprocess.run([str(python), "-c", "import umirobot_edu, umirobot_edu.course.course_files as c; "
                            "print(umirobot_edu.__file__); print(c.course_root())"],
                           cwd=outside, env=_env(outside), capture_output=True, text=True, check=True).stdout.split()
    assert not where[0].startswith(str(ROOT)) and where[1].endswith(os.path.join("umirobot_edu", "_course")), where
    check = subprocess.run([str(python), "-m", "pip", "check"], capture_output=True, text=True, env=_env(outside))
    assert check.returncode == 0, check.stdout + check.stderr


def test_lab_syncs_the_workspace_and_lecture_08_runs_from_it(installed):
    python, _, outside, _ = installed
    ws = outside / "my-course"
    done = _run(installed, "lab", "--sync-only", "--workspace", str(ws))
    assert done.returncode == 0, done.stdout + done.stderr
    assert (ws / "index.ipynb").is_file() and len(list((ws / "lectures").glob("*.ipynb"))) == N_LECTURES
    assert (ws / "quizzes" / "08_dh_and_forward_kinematics.quiz.json").is_file()
    code = ("import nbformat, sys; from nbclient import NotebookClient\n"
            "nb = nbformat.read(sys.argv[1], as_version=4)\n"
            "NotebookClient(nb, timeout=120, kernel_name='python3', resources={'metadata': {'path': sys.argv[2]}}).execute()\n"
            "print('ran', sum(c.cell_type == 'code' for c in nb.cells), 'cells')\n")
    lecture = ws / "lectures" / "08_dh_forward_kinematics.ipynb"
    run = subprocess.run([str(python), "-c", code, str(lecture), str(ws / "lectures")], cwd=outside,
                         env=_env(outside, MPLBACKEND="Agg"), capture_output=True, text=True, timeout=TIMEOUT_S)
    assert run.returncode == 0 and "ran" in run.stdout, run.stdout[-3000:] + run.stderr[-3000:]
    again = _run(installed, "lab", "--course", str(outside / "nowhere"), "--sync-only", "--workspace", str(ws))
    assert again.returncode == 2 and "has no lectures/ folder" in again.stderr, again.stderr


def test_doctor_finds_the_installed_course(installed):
    done = _run(installed, "doctor", "--no-viewer")
    assert "[ok] the course's files:" in done.stdout and "_course" in done.stdout, done.stdout
    assert done.returncode == 0 and "All good." in done.stdout, done.stdout


def test_doctor_fails_where_the_course_is_missing(installed):
    done = _run(installed, "doctor", "--no-viewer", UMIROBOT_COURSE=str(installed[2]))
    assert done.returncode == 1 and "[FIX]" in done.stdout and "has no lectures/ folder" in done.stdout, done.stdout


def test_firmware_build_and_the_emulated_board_from_the_wheel(installed):
    require_tool(shutil.which("avr-gcc") is not None and Path("/usr/share/arduino/hardware/arduino/avr").is_dir(),
                 "the AVR toolchain", "apt-get install -y gcc-avr avr-libc arduino-core-avr")
    require_tool(Path("/usr/include/simavr").is_dir() or Path("/usr/local/include/simavr").is_dir(),
                 "simavr's headers", "apt-get install -y simavr libsimavr-dev")
    python, bindir, outside, _ = installed
    built = _run(installed, "firmware", "build")
    assert built.returncode == 0, built.stdout + built.stderr
    assert list((outside / "cache" / "firmware-build").rglob("UMIRobot.hex")), "the build went to the user's cache"
    board = subprocess.Popen([str(bindir / "umirobot-edu"), "board", "--emulate", "--speed", "0"], cwd=outside,
                             env=_env(outside), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = board.stdout.readline().strip()  # blocks until the emulator is up (or the command ended)
        assert first.startswith("/dev/pts/"), (first, board.poll(), board.stderr.read() if board.poll() else "")
        import serial

        with serial.Serial(first, 115200, timeout=10) as port:
            line = port.readline()
        assert line.endswith(b"UMI\r\n") or b"UMI" in line, line
    finally:
        board.terminate()
        board.wait(timeout=30)


def test_quiz_install_key_from_the_wheel(installed):
    from umirobot_edu.course.quiz.keys import key_token

    token = key_token("ada", bytes(range(32)))
    done = _run(installed, "quiz", "install-key", token, "--dir", str(installed[2] / "keys"))
    assert done.returncode == 0, done.stdout + done.stderr
    assert list((installed[2] / "keys").iterdir()), "no key installed"

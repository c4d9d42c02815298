"""One launcher for every system (issue 24, item 2): ``course.py``, ``./course``, ``.gitattributes``.

``course.py`` is tested here on Linux with the system faked (``sys.platform``,
``os.name``, ``shutil.which``, ``os.geteuid``) and every command it would run
recorded instead of run (pip, venv, dpkg-query, apt-get, npm, the final exec):
nothing is installed. The code paths that only a real Windows or macOS machine
would take are therefore checked for what they decide and run, not run there.

The last test is real: a clone made with ``core.autocrlf=true`` (Git for
Windows' default) of this working tree keeps ``course`` and ``course.py`` LF
while its other text gets CRLF, and its ``./course lab --sync-only`` works
(in a venv that reuses this repository's installed packages, with a matching
install stamp, so nothing is installed).

Also here: the POSIX-only calls of the grading (``os.geteuid``) and of the
shared arm (``os.getuid``) are guarded, checked with those functions removed.
"""
from __future__ import annotations

import ast
import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path, PureWindowsPath

import pytest
from conftest import require_tool, working_tree_files
from waiting import wait_until

ROOT = Path(__file__).resolve().parents[1]
COURSE_PY = ROOT / "course.py"


def _load_course_py():
    spec = importlib.util.spec_from_file_location("course_py_under_test", COURSE_PY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


course_py = _load_course_py()


class Recorder:
    """Stands in for every command course.py runs: records them, answers dpkg-query from ``installed``."""

    def __init__(self, installed=()):
        self.installed = set(installed)
        self.calls: list[tuple[list[str], dict | None, bool]] = []
        self.queries: list[list[str]] = []
        self.replaced: list[list[str]] = []

    def call(self, argv, env=None, quiet=False):
        self.calls.append((list(argv), env, quiet))
        if argv[1:3] == ["-m", "venv"]:  # what python -m venv leaves: the folder and its interpreter
            make_venv(Path.cwd(), sys.platform)

    def query(self, argv):
        self.queries.append(list(argv))
        ok = argv[-1] in self.installed
        return subprocess.CompletedProcess(argv, 0 if ok else 1, stdout="install ok installed" if ok else "")

    def replace_process(self, argv, os_name=None):
        self.replaced.append(list(argv))
        return 0

    @property
    def argvs(self) -> list[list[str]]:
        return [argv for argv, _, _ in self.calls]


@pytest.fixture
def rec(monkeypatch):
    recorder = Recorder()
    for name in ("call", "query", "replace_process"):
        monkeypatch.setattr(course_py, name, getattr(recorder, name))
    monkeypatch.delenv("PYTHON", raising=False)
    monkeypatch.delenv("UMIROBOT_TEST_WORKERS", raising=False)
    return recorder


@pytest.fixture
def course_root(tmp_path, monkeypatch):
    """A course folder with a pyproject.toml; the cwd comes back after main() moves into it."""
    root = tmp_path / "course"
    root.mkdir()
    (root / "pyproject.toml").write_bytes(b'[project]\nname = "umirobot-edu"\n')
    monkeypatch.chdir(tmp_path)
    return root


class FakeMsvcrt:
    """Windows' ``msvcrt.locking`` as course.py calls it: busy for ``busy`` tries, then granted; every call kept."""

    LK_UNLCK, LK_LOCK, LK_NBLCK = 0, 1, 2

    def __init__(self, busy: int = 0):
        self.busy = busy
        self.calls: list[tuple[int, int, int]] = []  # (mode, position in the file, bytes)

    def locking(self, fd, mode, nbytes):
        self.calls.append((mode, os.lseek(fd, 0, os.SEEK_CUR), nbytes))
        if mode == self.LK_NBLCK and self.busy > 0:
            self.busy -= 1
            raise OSError(36, "Resource deadlock avoided")  # what msvcrt raises for a region another holds


@pytest.fixture
def msvcrt(monkeypatch):
    fake = FakeMsvcrt()
    monkeypatch.setitem(sys.modules, "msvcrt", fake)
    return fake


def fake_system(monkeypatch, platform: str, which: dict | None = None, euid: int | None = 1000):
    """Pretend to be ``platform``: ``shutil.which`` knows only ``which``; ``euid=None`` removes os.geteuid."""
    monkeypatch.setattr(sys, "platform", platform)
    known = dict(which or {})
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: known.get(name))
    if euid is None:
        monkeypatch.delattr(os, "geteuid", raising=False)
    else:
        monkeypatch.setattr(os, "geteuid", lambda: euid, raising=False)


def make_venv(root: Path, platform: str = "linux") -> Path:
    """``.venv`` and an executable file where its interpreter would be (course.py then makes no venv).

    For a faked Windows that is the file named ``.venv\\Scripts\\python.exe`` (backslashes and all) in
    ``root``: the name course.py looks for when ``sys.platform`` says win32 on this Linux.
    """
    python = root / course_py.venv_python(platform)
    (root / ".venv").mkdir(exist_ok=True)
    python.parent.mkdir(parents=True, exist_ok=True)
    python.write_text("")
    python.chmod(0o755)
    return python


def stamp(root: Path, spec: str) -> str:
    """The bash launcher's stamp line, computed here independently of course.py."""
    return hashlib.sha256((root / "pyproject.toml").read_bytes()).hexdigest()[:16] + " " + spec


# -- where the venv's interpreter is ------------------------------------------------------------
@pytest.mark.parametrize("platform, expected", [
    ("win32", ".venv\\Scripts\\python.exe"), ("darwin", ".venv/bin/python"), ("linux", ".venv/bin/python"),
    ("cygwin", ".venv/bin/python"),
])
def test_the_venv_interpreter_is_where_python_m_venv_puts_it(platform, expected, monkeypatch):
    assert course_py.venv_python(platform) == expected
    monkeypatch.setattr(sys, "platform", platform)  # the default reads sys.platform when called
    assert course_py.venv_python() == expected
    if platform == "win32":
        assert PureWindowsPath(expected).parts == (".venv", "Scripts", "python.exe")


# -- the install stamp: the bash launcher's format, so an existing venv is not installed again --------
def test_the_stamp_line_is_the_bash_launchers(tmp_path):
    text = b'[project]\r\nname = "x"\r\n'  # CRLF, as a Windows checkout has it: bytes, not text, are hashed
    (tmp_path / "pyproject.toml").write_bytes(text)
    expected = hashlib.sha256(text).hexdigest()[:16] + " .[test,instructor]"
    assert course_py.stamp_line(text, ".[test,instructor]") == expected
    require_tool(shutil.which("sha256sum") is not None and shutil.which("bash") is not None,
                 "sha256sum and bash (to compare with the old launcher's own line)", "sudo apt-get install coreutils")
    old = subprocess.run(["bash", "-c", 'echo "$(sha256sum pyproject.toml | cut -c1-16) .[test,instructor]"'],
                         cwd=tmp_path, capture_output=True, text=True, check=True).stdout.strip()
    assert old == expected


def test_a_matching_stamp_installs_nothing(rec, course_root, monkeypatch, capsys):
    fake_system(monkeypatch, "linux")
    make_venv(course_root)
    # the bash launcher appended one line per install: any line may match
    (course_root / ".venv" / ".installed").write_text("0123456789abcdef .[test]\n" + stamp(course_root, ".[lab,cvxpy]") + "\n")
    assert course_py.main(["lab", "--sync-only"], root=str(course_root)) == 0
    assert rec.calls == [] and "installing" not in capsys.readouterr().out
    python = str(course_root / ".venv" / "bin" / "python")
    assert rec.replaced == [[python, "-m", "umirobot_edu", "lab", "--sync-only"]]


@pytest.mark.parametrize("platform", ["linux", "darwin", "win32"])
def test_a_new_venv_is_made_installed_once_and_stamped(rec, course_root, monkeypatch, capsys, platform, msvcrt):
    fake_system(monkeypatch, platform)
    assert course_py.main([], root=str(course_root)) == 0  # no command: lab
    python = os.path.abspath(course_py.venv_python(platform))
    assert rec.argvs == [
        [sys.executable, "-m", "venv", ".venv"],  # $PYTHON unset: the Python running course.py makes it
        [python, "-m", "pip", "install", "--quiet", "--upgrade", "pip"],
        [python, "-m", "pip", "install", "--quiet", "-e", ".[lab,cvxpy]"],  # the core has neither
    ]
    if platform == "win32":
        assert python.endswith(".venv\\Scripts\\python.exe")
    assert "course: installing umirobot-edu with [lab,cvxpy] into .venv ..." in capsys.readouterr().out
    stamp_file = course_root / ".venv" / ".installed"
    assert stamp_file.read_bytes() == (stamp(course_root, ".[lab,cvxpy]") + "\n").encode()  # LF on every system
    assert rec.replaced == [[python, "-m", "umirobot_edu", "lab"]]
    # the next run makes no venv and installs nothing
    rec.calls.clear()
    assert course_py.main(["lab"], root=str(course_root)) == 0
    assert rec.calls == []
    # another pyproject.toml installs again, and the stamp keeps both lines (bash appended too)
    (course_root / "pyproject.toml").write_bytes(b'[project]\nname = "umirobot-edu"\nversion = "2"\n')
    assert course_py.main(["lab"], root=str(course_root)) == 0
    assert [a[-1] for a in rec.argvs if "pip" in a] == ["pip", ".[lab,cvxpy]"]
    assert stamp_file.read_text().splitlines()[-1] == stamp(course_root, ".[lab,cvxpy]")
    assert len(stamp_file.read_text().splitlines()) == 2


# -- one course.py at a time: a second waits for the first's install ----------------------------------
HOLDER = """
import sys
sys.path.insert(0, sys.argv[1])
import course
with course.InstallLock(sys.argv[2]):
    print("held", flush=True)
    sys.stdin.readline()
"""


def _holder(lock: Path) -> subprocess.Popen:
    """Another course.py's process holding the lock until its stdin closes (or it is killed)."""
    proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(ROOT), str(lock)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "held\n"
    return proc


@pytest.mark.skipif(os.name != "posix", reason="flock: the POSIX path (Windows' is the next test, faked)")
def test_a_second_course_py_waits_for_the_first_to_finish_and_a_killed_one_holds_nothing(tmp_path):
    import threading

    lock = tmp_path / ".venv.lock"
    holder = _holder(lock)
    noted, entered = threading.Event(), threading.Event()

    def second():
        with course_py.InstallLock(str(lock), note=noted.set):
            entered.set()

    thread = threading.Thread(target=second, daemon=True)
    thread.start()
    wait_until(noted.is_set, "the second course.py to say it waits")
    assert not entered.is_set(), "the second course.py went on while the first held the lock"
    holder.stdin.close()  # the first install ends
    holder.wait(10)
    wait_until(entered.is_set, "the second course.py to go on once the first finished")
    thread.join(10)
    # an install killed mid-way (Ctrl-C, a closed terminal, kill -9) leaves no lock behind
    holder = _holder(lock)
    holder.kill()
    holder.wait(10)
    waited = []
    with course_py.InstallLock(str(lock), note=lambda: waited.append(1)):
        pass
    assert waited == []


def test_on_windows_the_lock_is_msvcrt_on_the_files_first_byte_retried_until_free(tmp_path, monkeypatch, msvcrt):
    msvcrt.busy = 3  # another course.py holds it for three tries
    monkeypatch.setattr(course_py.time, "sleep", lambda s: None)
    notes = []
    with course_py.InstallLock(str(tmp_path / ".venv.lock"), platform="win32", note=lambda: notes.append(1)):
        assert [mode for mode, _, _ in msvcrt.calls] == [msvcrt.LK_NBLCK] * 4
    assert notes == [1]  # said once, however long the wait
    assert msvcrt.calls[-1][0] == msvcrt.LK_UNLCK
    assert {(position, nbytes) for _, position, nbytes in msvcrt.calls} == {(0, 1)}  # lock and unlock one region


@pytest.mark.skipif(os.name != "posix", reason="checks the lock with flock")
def test_pip_runs_while_the_lock_is_held(rec, course_root, monkeypatch):
    import fcntl

    held = []

    def call(argv, env=None, quiet=False):
        with open(course_py.LOCK, "a+b") as other:  # another open file: flock conflicts with it in one process too
            try:
                fcntl.flock(other.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                held.append(False)
            except BlockingIOError:
                held.append(True)
        rec.call(argv, env, quiet)

    monkeypatch.setattr(course_py, "call", call)
    assert course_py.main(["lab"], root=str(course_root)) == 0
    assert len(held) == 3 and all(held), held  # venv, pip upgrade, the install: each under the lock
    assert (course_root / ".venv.lock").is_file()
    assert ".venv.lock" in (ROOT / ".gitignore").read_text().split()


def test_python_env_var_names_the_interpreter_that_makes_the_venv(rec, course_root, monkeypatch, tmp_path):
    fake_system(monkeypatch, "linux")
    monkeypatch.setattr(shutil, "which", lambda name, *a, **k: name if os.path.isabs(name) else None)
    old = tmp_path / "python3.8"  # an old interpreter, as far as course.py can tell
    old.write_text("#!/bin/sh\n[ \"$1\" = --version ] && echo 'Python 3.8.18'\nexit 1\n")
    old.chmod(0o755)
    monkeypatch.setenv("PYTHON", str(old))
    with pytest.raises(SystemExit, match=r"Python >= 3\.10 is needed, below 3\.14 \(found: Python 3\.8\.18, from PYTHON=.*python3\.8\)"):
        course_py.main(["lab"], root=str(course_root))
    assert rec.calls == []
    monkeypatch.setenv("PYTHON", "")  # empty counts as unset, as ${PYTHON:-python3} did
    assert course_py.base_python() == (sys.executable, False)
    monkeypatch.setenv("PYTHON", sys.executable)  # the one running course.py: checked already
    assert course_py.base_python() == (sys.executable, False)
    good = tmp_path / "python3.12"
    good.write_text("#!/bin/sh\nexit 0\n")
    good.chmod(0o755)
    monkeypatch.setenv("PYTHON", str(good))
    assert course_py.main(["lab"], root=str(course_root)) == 0
    assert rec.argvs[0] == [str(good), "-m", "venv", ".venv"]


def test_a_missing_pyproject_says_where_to_run(rec, tmp_path, monkeypatch):
    fake_system(monkeypatch, "linux")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match="pyproject.toml is missing in .*run course.py from the course's folder"):
        course_py.main(["lab"], root=str(tmp_path))


# -- the Debian step ---------------------------------------------------------------------------------
@pytest.mark.parametrize("platform, name", [("darwin", "macOS"), ("win32", "Windows")])
def test_off_linux_the_debian_step_says_linux_only_and_runs_nothing(rec, monkeypatch, capsys, platform, name):
    # even with a dpkg-query on PATH (Homebrew has one) and as root: the system decides
    fake_system(monkeypatch, platform, {"dpkg-query": "/opt/homebrew/bin/dpkg-query"}, euid=0)
    course_py.setup_debian()
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "Debian/Ubuntu Linux only" in out[0] and f"on {name}" in out[0]
    assert "will skip" in out[0]
    assert rec.queries == [] and rec.calls == []


def test_as_a_user_the_missing_debian_packages_are_listed_not_installed(rec, monkeypatch, capsys):
    fake_system(monkeypatch, "linux", {"dpkg-query": "/usr/bin/dpkg-query"}, euid=1000)
    rec.installed = set(course_py.DEBIAN_PACKAGES) - {"simavr", "bubblewrap"}
    course_py.setup_debian()
    assert rec.queries == [["dpkg-query", "-W", "-f=${Status}", p] for p in course_py.DEBIAN_PACKAGES]
    assert rec.calls == []
    out = capsys.readouterr().out
    assert out == ("course: not root, so these tools are not installed: simavr bubblewrap\n"
                   "        (sudo apt-get install simavr bubblewrap); tests that need them will skip.\n")


def test_as_root_the_missing_debian_packages_are_installed_with_apt_get(rec, monkeypatch, capsys):
    fake_system(monkeypatch, "linux", {"dpkg-query": "/usr/bin/dpkg-query"}, euid=0)
    rec.installed = set(course_py.DEBIAN_PACKAGES) - {"gcc-avr", "chromium"}
    course_py.setup_debian()
    (update, env1, quiet1), (install, env2, quiet2) = rec.calls
    assert update == ["apt-get", "update", "-qq"] and not quiet1
    assert install == ["apt-get", "install", "-y", "-qq", "chromium", "gcc-avr"] and quiet2  # >/dev/null
    assert env1["DEBIAN_FRONTEND"] == env2["DEBIAN_FRONTEND"] == "noninteractive"
    assert "course: installing Debian packages: chromium gcc-avr" in capsys.readouterr().out
    # nothing missing: nothing said, nothing run
    rec.calls.clear()
    rec.installed = set(course_py.DEBIAN_PACKAGES)
    course_py.setup_debian()
    assert rec.calls == [] and capsys.readouterr().out == ""


def test_a_linux_without_dpkg_query_is_told_and_nothing_runs(rec, monkeypatch, capsys):
    fake_system(monkeypatch, "linux", {}, euid=0)
    course_py.setup_debian()
    out = capsys.readouterr().out
    assert "no dpkg-query" in out and "bubblewrap" in out and "will skip" in out
    assert rec.queries == [] and rec.calls == []


# -- the proxy (npm) ---------------------------------------------------------------------------------
NPM_ARGS = ["install", "--prefix", ".venv", "--no-save", "--no-fund", "--no-audit", "--loglevel=error",
            "configurable-http-proxy@5"]


@pytest.mark.parametrize("platform, npm", [("linux", "npm"), ("darwin", "npm"), ("win32", "npm.cmd")])
def test_npm_installs_the_proxy_into_the_venv(rec, tmp_path, monkeypatch, platform, npm):
    monkeypatch.chdir(tmp_path)
    # on Windows only npm.cmd is found: the extensionless npm there is a sh script CreateProcess cannot run
    fake_system(monkeypatch, platform, {npm: "/node/" + npm})
    course_py.setup_proxy()
    assert rec.calls == [(["/node/" + npm] + NPM_ARGS, None, True)]
    # installed already: nothing to do (npm writes configurable-http-proxy.cmd on Windows)
    rec.calls.clear()
    bin_dir = tmp_path / ".venv" / "node_modules" / ".bin"
    bin_dir.mkdir(parents=True)
    tool = bin_dir / ("configurable-http-proxy.cmd" if platform == "win32" else "configurable-http-proxy")
    tool.write_text("")
    tool.chmod(0o755)
    course_py.setup_proxy()
    assert rec.calls == []


def test_without_npm_the_hub_tests_skip(rec, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    fake_system(monkeypatch, "win32", {"npm": "C:/node/npm"})  # the sh script alone is not npm on Windows
    course_py.setup_proxy()
    assert rec.calls == []
    assert "npm (Node.js) not found" in capsys.readouterr().out


# -- test: the whole command, faked ------------------------------------------------------------------
def test_pytest_gets_exactly_the_old_arguments():
    base = ["py", "-m", "pytest", "tests", "lectures", "umirobot_edu/maths", "--doctest-modules", "--nbmake",
            "--nbmake-timeout=120", "-p", "no:cacheprovider", "-n", "2", "--dist", "loadgroup"]
    assert course_py.pytest_argv("py", ["-x", "-k", "quat"], {}) == base + ["-x", "-k", "quat"]
    assert course_py.pytest_argv("py", [], {"UMIROBOT_TEST_WORKERS": ""}) == base  # ${...:-2}: empty is 2
    one = course_py.pytest_argv("py", [], {"UMIROBOT_TEST_WORKERS": "1"})
    assert one[one.index("-n") + 1] == "1"


@pytest.mark.parametrize("instructor", [True, False])
def test_the_test_command_runs_its_steps_in_order(rec, course_root, monkeypatch, capsys, instructor):
    fake_system(monkeypatch, "linux", {"dpkg-query": "/usr/bin/dpkg-query", "npm": "/usr/bin/npm"}, euid=1000)
    rec.installed = set(course_py.DEBIAN_PACKAGES)
    if instructor:
        (course_root / "umirobot_edu" / "instructor").mkdir(parents=True)
    make_venv(course_root)
    assert course_py.main(["test", "tests/test_kinematics.py", "-x"], root=str(course_root)) == 0
    spec = ".[test,instructor]" if instructor else ".[test]"
    python = str(course_root / ".venv" / "bin" / "python")
    assert rec.argvs == [[python, "-m", "pip", "install", "--quiet", "--upgrade", "pip"],
                         [python, "-m", "pip", "install", "--quiet", "-e", spec],
                         ["/usr/bin/npm"] + NPM_ARGS]
    assert len(rec.queries) == len(course_py.DEBIAN_PACKAGES)  # the Debian step came first
    assert rec.replaced == [course_py.pytest_argv(python, ["tests/test_kinematics.py", "-x"], {})]
    extra = spec[2:-1]
    assert f"course: installing umirobot-edu with [{extra}] into .venv ..." in capsys.readouterr().out
    assert (course_root / ".venv" / ".installed").read_text() == stamp(course_root, spec) + "\n"


def test_a_failing_step_stops_with_its_exit_code(rec, course_root, monkeypatch, capsys):
    fake_system(monkeypatch, "linux")

    def pip_fails(argv, env=None, quiet=False):
        if "pip" in argv:
            raise course_py.CommandFailed(argv, 3)

    monkeypatch.setattr(course_py, "call", pip_fails)
    make_venv(course_root)
    assert course_py.main(["lab"], root=str(course_root)) == 3
    assert "failed (exit code 3)" in capsys.readouterr().err
    assert not (course_root / ".venv" / ".installed").exists() and rec.replaced == []


def test_call_raises_with_the_exit_code_or_when_nothing_can_start():
    course_py.call([sys.executable, "-c", "pass"])
    with pytest.raises(course_py.CommandFailed, match=r"failed \(exit code 3\)") as failed:
        course_py.call([sys.executable, "-c", "import sys; sys.exit(3)"])
    assert failed.value.code == 3
    with pytest.raises(course_py.CommandFailed, match="could not be started") as missing:
        course_py.call(["/no/such/apt-get", "update"])
    assert missing.value.code == 127


# -- the command line -------------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["nope"], ["", "x"], ["Test"]])
def test_an_unknown_command_prints_the_usage_and_exits_2(rec, argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert course_py.main(argv, root=str(tmp_path / "nowhere")) == 2
    assert capsys.readouterr().err.startswith("usage: ./course [lab|test] [args...]\n")
    assert rec.calls == rec.replaced == [] and Path.cwd() == tmp_path


def test_a_first_word_that_is_not_an_option_names_the_command():
    split = course_py.split_command
    assert split([]) == ("lab", [])
    assert split(["--sync-only"]) == ("lab", ["--sync-only"])
    assert split(["test", "-x", "lab"]) == ("test", ["-x", "lab"])
    assert split(["lab", "--workspace", "w"]) == ("lab", ["--workspace", "w"])


def test_a_python_older_than_3_10_is_refused(rec, monkeypatch, capsys, tmp_path):
    monkeypatch.chdir(tmp_path)
    with monkeypatch.context() as m:
        m.setattr(sys, "version_info", (3, 9, 6, "final", 0))  # macOS's own /usr/bin/python3
        code = course_py.main(["lab"], root=str(tmp_path))
    assert code == 1
    err = capsys.readouterr().err
    assert "course: Python >= 3.10 is needed (found: Python 3.9.6" in err and "py -3.12 course.py" in err
    assert rec.calls == rec.replaced == []
    assert course_py.python_too_old((3, 10, 0), "x") is None and course_py.python_too_old((3, 13, 5), "x") is None


def test_a_python_newer_than_the_tested_ones_is_refused(rec, monkeypatch, capsys, tmp_path):
    """requires-python is exactly what CI tests (3.10-3.13): pip would refuse a newer one less clearly."""
    monkeypatch.chdir(tmp_path)
    with monkeypatch.context() as m:
        m.setattr(sys, "version_info", (3, 14, 0, "final", 0))
        code = course_py.main(["lab"], root=str(tmp_path))
    assert code == 1 and rec.calls == rec.replaced == []
    err = capsys.readouterr().err
    assert "Python 3.10 to 3.13 is needed" in err and "found: Python 3.14.0" in err and "py -3.13 course.py" in err
    assert course_py.python_too_old((4, 0), "x") is not None


def test_course_py_parses_on_old_pythons():
    """No syntax newer than 3.4 (f-strings, walrus, ...): an old Python reaches the version check."""
    source = COURSE_PY.read_text(encoding="utf-8")
    ast.parse(source, feature_version=(3, 4))
    assert "from __future__" not in source  # 'annotations' is a SyntaxError before 3.7


def _old_pythons() -> list[str]:
    found = {shutil.which(f"python3.{minor}") for minor in range(6, 10)}
    found = {p for p in found if p and "shims" not in Path(p).parts}  # pyenv's shims may name no interpreter
    pyenv = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    found |= {str(p) for p in pyenv.glob("3.[6-9].*/bin/python3")}
    return sorted(p for p in found if p)


@pytest.mark.parametrize("old", _old_pythons() or [None])
def test_a_real_old_python_gets_the_message(old, tmp_path):
    if old is None:
        pytest.skip("no Python 3.6-3.9 here to run course.py with (the faked test above still runs)")
    shutil.copy(COURSE_PY, tmp_path / "course.py")
    run = subprocess.run([old, str(tmp_path / "course.py"), "test"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 1, run.stderr
    assert "course: Python >= 3.10 is needed (found: Python 3." in run.stderr and "Traceback" not in run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["course.py"]  # nothing made


# -- the process replacement ---------------------------------------------------------------------------
def test_on_posix_the_command_replaces_this_process(monkeypatch):
    seen = []

    class Replaced(Exception):
        pass

    def execv(path, argv):
        seen.append((path, argv))
        raise Replaced

    monkeypatch.setattr(os, "execv", execv)
    with pytest.raises(Replaced):
        course_py.replace_process(["/v/bin/python", "-m", "pytest"], os_name="posix")
    assert seen == [("/v/bin/python", ["/v/bin/python", "-m", "pytest"])]


def test_on_windows_the_command_runs_as_a_child_and_ctrl_c_is_left_to_it(monkeypatch):
    waits = []

    class Child:
        def __init__(self, argv):
            self.argv = argv

        def wait(self):
            waits.append(self.argv)
            if len(waits) == 1:
                raise KeyboardInterrupt  # Ctrl-C reached both; the child decides (here: it ends with 5)
            return 5

    monkeypatch.setattr(course_py.subprocess, "Popen", Child)
    monkeypatch.setattr(os, "execv", lambda *a: pytest.fail("os.execv used on Windows"))
    with monkeypatch.context() as m:  # os.name faked for this call only
        m.setattr(os, "name", "nt")
        code = course_py.replace_process(["C:\\c\\.venv\\Scripts\\python.exe", "-m", "umirobot_edu", "lab"])
    assert code == 5 and len(waits) == 2


# -- the POSIX-only calls are guarded -------------------------------------------------------------
def test_grading_without_the_sandbox_and_without_uids_refuses_naming_posix(tmp_path, monkeypatch, capsys):
    pytest.importorskip("umirobot_edu.instructor", reason="the student edition has no grading")
    from umirobot_edu import cli as top_cli
    from umirobot_edu.instructor.grading import isolation
    from umirobot_edu.instructor.grading.commands import GradingUnavailable, grade

    a01 = ROOT / "assignments" / "01_servo_maths"
    sub = tmp_path / "alice.ipynb"
    shutil.copy(a01 / "01_servo_maths.ipynb", sub)
    monkeypatch.setattr(isolation, "isolation_problem", lambda: "this is Windows, and the sandbox needs Linux")
    monkeypatch.delattr(os, "geteuid")
    with pytest.raises(GradingUnavailable, match="grading needs a POSIX system.*WSL"):
        grade(a01, [sub], tmp_path / "out", unsafe_no_sandbox=True, similarity=False)
    assert not (tmp_path / "out").exists()  # refused before anything ran
    assert top_cli.main(["grade", str(a01), str(sub), "--out", str(tmp_path / "out"), "--unsafe-no-sandbox",
                         "--no-similarity"]) == 2
    assert "POSIX" in capsys.readouterr().err


def test_the_gradescope_entry_without_uids_refuses_instead_of_crashing(monkeypatch):
    pytest.importorskip("umirobot_edu.instructor", reason="the student edition has no grading")
    from umirobot_edu.instructor.grading import gradescope, isolation

    monkeypatch.setattr(isolation, "isolation_problem", lambda: "this is Windows")
    monkeypatch.setattr(gradescope, "can_run_as", lambda user: pytest.fail("asked for a user without uids"))
    monkeypatch.delattr(os, "geteuid")
    assert gradescope._euid() is None
    overrides, why = gradescope.sandbox_overrides()
    assert overrides is None and "POSIX" in why and "this is Windows" in why
    monkeypatch.setattr(os, "geteuid", lambda: 1000, raising=False)  # a user on Linux: as before
    assert gradescope.sandbox_overrides() == ({"isolate": False}, "")


def test_the_grading_child_without_uids_refuses_to_run_unlimited(monkeypatch, capsys):
    pytest.importorskip("umirobot_edu.instructor", reason="the student edition has no grading")
    from umirobot_edu.instructor.grading import child

    class Exited(Exception):
        pass

    def exit_(code):
        raise Exited(code)

    with monkeypatch.context() as m:  # restored before anything else could call os._exit
        m.delattr(os, "geteuid")
        m.setattr(os, "_exit", exit_)
        with pytest.raises(Exited) as exited:
            child._apply_limits({"untrusted": True, "cpu_seconds": 1})
    assert exited.value.args == (97,)  # the child's refusal code, as for root
    err = capsys.readouterr().err
    assert "grading child: refusing to run" in err and "POSIX" in err


def test_the_shared_arm_without_uids_checks_no_owner(tmp_path, monkeypatch):
    from umirobot_edu.arms.shared import segment

    assert segment._posix() is (os.name == "posix")  # as before where uids exist
    monkeypatch.delattr(os, "getuid")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    assert segment._posix() is False
    assert segment.runtime_dir() == tmp_path / "umirobot"
    segment.check_own(os.stat(tmp_path), "anything")  # nothing to check, nothing raised


# -- a Windows checkout (core.autocrlf=true) keeps the launchers LF and ./course runs ------------------
def _venv_reusing_our_packages(clone: Path) -> Path:
    """The clone's .venv without pip, seeing this repository's installed packages (as test_release's shim)."""
    venv = clone / ".venv"
    subprocess.run([getattr(sys, "_base_executable", sys.executable), "-m", "venv", "--without-pip", str(venv)],
                   check=True)
    python = venv / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    ours = sysconfig.get_paths()["purelib"]
    (Path(purelib) / "_course_launcher_test.pth").write_text(f"import site; site.addsitedir({ours!r})\n")
    return python


def test_a_checkout_with_autocrlf_keeps_the_launchers_lf_and_course_runs(tmp_path):
    require_tool(shutil.which("git") is not None, "git", "sudo apt-get install git")
    require_tool(shutil.which("bash") is not None, "bash (./course is a bash script)", "sudo apt-get install bash")
    started = time.monotonic()
    src, clone, ws = tmp_path / "src", tmp_path / "clone", tmp_path / "ws"
    files = working_tree_files(ROOT)
    assert {"course", "course.py", ".gitattributes", "README.md"} <= set(files)
    for rel in files:
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, src / rel)  # keeps ./course executable
    quiet = {"capture_output": True, "check": True}
    git = ["git", "-c", "core.autocrlf=false", "-c", "user.name=t", "-c", "user.email=t@t", "-c",
           "commit.gpgsign=false", "-C", str(src)]
    subprocess.run(git + ["init", "-q"], **quiet)
    subprocess.run(git + ["add", "-A"], **quiet)
    subprocess.run(git + ["commit", "-qm", "the working tree"], **quiet)
    subprocess.run(["git", "-c", "core.autocrlf=true", "clone", "-q", str(src), str(clone)], **quiet)

    # autocrlf was on: ordinary text got CRLF; the launchers, scripts, notebooks and modules did not
    assert b"\r\n" in (clone / "README.md").read_bytes()
    for rel in ("course", "course.py", "deploy/jupyterhub/image/postBuild", ".ci/run", "umirobot_edu/cli.py"):
        assert b"\r" not in (clone / rel).read_bytes(), rel
    eol = subprocess.run(["git", "-C", str(clone), "ls-files", "--eol"], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    wrong = [row for row in eol if "eol=lf" in row and "w/crlf" in row]
    assert not wrong and len([row for row in eol if "eol=lf" in row]) > 300, wrong[:5]
    assert os.access(clone / "course", os.X_OK)

    python = _venv_reusing_our_packages(clone)
    # the stamp of the clone's own pyproject.toml (CRLF here: its bytes are hashed) for ".[lab,cvxpy]": nothing
    # is installed
    pyproject = (clone / "pyproject.toml").read_bytes()
    stamp_line = hashlib.sha256(pyproject).hexdigest()[:16] + " .[lab,cvxpy]"
    (clone / ".venv" / ".installed").write_text(stamp_line + "\n")
    env = dict(os.environ, PYTHON=sys.executable, PYTHONPATH=str(clone), UMIROBOT_WORKSPACE=str(ws))
    env.pop("UMIROBOT_TEST_WORKERS", None)
    where = subprocess.run([str(python), "-c", "import umirobot_edu; print(umirobot_edu.__file__)"], env=env,
                           cwd=tmp_path, capture_output=True, text=True, check=True).stdout.strip()
    assert where == str(clone / "umirobot_edu" / "__init__.py")  # the clone's library, not ours

    run = subprocess.run(["./course", "lab", "--sync-only"], cwd=clone, env=env, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "bash\r" not in run.stderr and "installing" not in run.stdout
    assert "added" in run.stdout  # the launcher's sync summary
    assert (clone / ".venv" / ".installed").read_text() == stamp_line + "\n"
    assert (ws / "index.ipynb").is_file()
    lectures = sorted(p.name for p in (clone / "lectures").glob("*.ipynb"))
    assert lectures and lectures == sorted(p.name for p in (ws / "lectures").glob("*.ipynb"))
    assert time.monotonic() - started < 60

#!/usr/bin/env python3
"""The course's two commands, on Windows, macOS and Linux (see README.md).

::

    py course.py           Windows      set up .venv and open the course in JupyterLab
    python3 course.py      macOS        the same
    ./course               Linux        the same (./course runs this file)
    ... test                            set up .venv (and, as root on Debian, the Debian tools)
                                        and run every test

Anything after the command is passed on (to the launcher, or to pytest).

It does what the bash script ``./course`` did before it: ``.venv`` is made with
``python -m venv`` by ``$PYTHON`` (default: the Python running this file), the
package is installed into it with pip only when ``pyproject.toml`` or the
extra asked for changed (the stamp ``.venv/.installed``, one line
``<first 16 hex digits of sha256(pyproject.toml)> <pip spec>`` per install),
one course.py at a time (a second one, started meanwhile, waits on the lock
``.venv.lock`` and then finds the install done), and the command then
replaces this process (``os.execv``; on Windows, which has no such thing, the
command runs as a child and its exit code is returned).

Only the standard library, and no syntax newer than Python 3.4 (no f-strings,
no walrus): an older Python must reach the version check just below and say
what is needed, not stop on a ``SyntaxError``. Names used only after the check
(``list[str]`` in annotations) are evaluated when the functions are defined,
which is after the check too.
"""
import sys

#: the oldest Python the course supports, and the first it does not (pyproject.toml's requires-python:
#: exactly the versions CI tests, tests/test_pythons.py)
MIN_PYTHON = (3, 10)
END_PYTHON = (3, 14)


def python_too_old(version_info, executable) -> "str | None":
    """The refusal for a Python older than :data:`MIN_PYTHON`, or ``None`` if it is new enough.

    Parameters
    ----------
    version_info : tuple
        ``sys.version_info`` of the interpreter to judge (only its first three fields are read).
    executable : str
        Where that interpreter is, named in the message.

    Returns
    -------
    str or None
        The message to print (what was found, what is needed, how to run another Python).
    """
    found = ".".join(str(n) for n in version_info[:3])
    if tuple(version_info[:2]) >= END_PYTHON:
        return ("course: Python %d.%d to %d.%d is needed, the versions the course is tested on (found: Python %s, "
                "%s); run this file with one of them: py -3.13 course.py (Windows), python3.13 course.py (macOS, "
                "Linux), or PYTHON=/path/to/python3.x ./course"
                % (MIN_PYTHON[0], MIN_PYTHON[1], END_PYTHON[0], END_PYTHON[1] - 1, found, executable))
    if tuple(version_info[:2]) >= MIN_PYTHON:
        return None
    return ("course: Python >= %d.%d is needed (found: Python %s, %s); install a newer one "
            "(https://www.python.org/downloads/) and run this file with it: py -3.12 course.py (Windows), "
            "python3.12 course.py (macOS, Linux), or PYTHON=/path/to/python3.x ./course"
            % (MIN_PYTHON[0], MIN_PYTHON[1], found, executable))


if __name__ == "__main__":  # before anything else runs: the rest of this file needs Python 3.10
    _refusal = python_too_old(sys.version_info, sys.executable)
    if _refusal:
        sys.stderr.write(_refusal + "\n")
        sys.exit(1)

import hashlib  # noqa: E402  (after the version check, on purpose)
import os  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402

VENV = ".venv"
#: held while .venv is made or installed into: a second course.py (a second double click, lab and test in
#: two terminals) waits for the first instead of running pip into the same venv at the same time
LOCK = ".venv.lock"
#: what the course in the browser installs: JupyterLab and cvxpy, the core's two extras (pyproject.toml)
LAB_EXTRA = "lab,cvxpy"
STAMP = os.path.join(VENV, ".installed")
#: Debian packages the tests need: the browser, the AVR toolchain, the emulator, the grading sandbox
DEBIAN_PACKAGES = ("chromium", "gcc-avr", "avr-libc", "arduino-core-avr", "avrdude", "simavr", "libsimavr-dev",
                   "pkg-config", "g++", "make", "bubblewrap", "libseccomp2",
                   # tests/test_binder.py: the Binder build runs as a second uid, which cannot run pyenv's Pythons
                   # under /root (mode 0700), so its fresh venv is made with Debian's python3
                   "python3-venv")
PROXY_PACKAGE = "configurable-http-proxy@5"
USAGE = ("usage: ./course [lab|test] [args...]\n"
         "       (or: py course.py [lab|test] [args...] on Windows, python3 course.py [lab|test] [args...])")
#: the system names used in messages
SYSTEM_NAMES = {"win32": "Windows", "darwin": "macOS", "cygwin": "Cygwin"}


class CommandFailed(Exception):
    """A step's command failed; ``str()`` names it and why, ``.code`` is the exit code to return."""

    def __init__(self, argv: list[str], code: int, why: str = "") -> None:
        super().__init__("course: this command %s: %s"
                         % (why or "failed (exit code %d)" % code, " ".join(argv)))
        self.code = code


def is_windows(platform: "str | None" = None) -> bool:
    """Whether ``platform`` (default ``sys.platform``, read at call time so tests can fake it) is Windows."""
    return (platform or sys.platform) == "win32"


def venv_python(platform: "str | None" = None) -> str:
    """The venv's interpreter, relative to the course folder.

    ``.venv\\Scripts\\python.exe`` on Windows, ``.venv/bin/python`` elsewhere
    (the layouts ``python -m venv`` makes), written with that system's separator.
    """
    if is_windows(platform):
        return "\\".join((VENV, "Scripts", "python.exe"))
    return "/".join((VENV, "bin", "python"))


def pip_spec(extra: str) -> str:
    """What pip installs: ``.`` (no extra) or ``.[extra]``."""
    return ".[%s]" % extra if extra else "."


def stamp_line(pyproject: bytes, spec: str) -> str:
    """The install stamp's line for ``pyproject.toml``'s bytes and a pip spec.

    The bash launcher wrote ``$(sha256sum pyproject.toml | cut -c1-16) $spec``:
    the same line here, so a ``.venv`` it installed is not installed again.
    """
    return hashlib.sha256(pyproject).hexdigest()[:16] + " " + spec


def stamp_matches(stamp_path: str, want: str) -> bool:
    """Whether the stamp file holds ``want`` as a whole line (``grep -qxF`` in the bash launcher)."""
    try:
        with open(stamp_path, encoding="utf-8", errors="replace") as fh:
            return want in fh.read().splitlines()
    except FileNotFoundError:
        return False


def install_plan(python: str, spec: str) -> list[list[str]]:
    """The commands that install ``spec`` into the venv whose interpreter is ``python``.

    No ``--pre``: it would take pre-releases of everything (a JupyterLab
    alpha); dqrobotics, which publishes pre-releases only, is allowed them by
    its own specifier in pyproject.toml.
    """
    return [[python, "-m", "pip", "install", "--quiet", "--upgrade", "pip"],
            [python, "-m", "pip", "install", "--quiet", "-e", spec]]


def extra_for_tests(root: str = ".") -> str:
    """The extra ``test`` installs: the instructor's repository also tests the instructor's tools."""
    return "test,instructor" if os.path.isdir(os.path.join(root, "umirobot_edu", "instructor")) else "test"


def pytest_argv(python: str, args: list[str], environ: "dict[str, str] | None" = None) -> list[str]:
    """The test run: the library's tests, the maths layer's doctests, every lecture under nbmake.

    On ``$UMIROBOT_TEST_WORKERS`` workers (default 2, also when it is empty),
    each test file whole on one of them (tests/conftest.py groups them); the
    user's ``args`` come last.
    """
    environ = os.environ if environ is None else environ
    workers = environ.get("UMIROBOT_TEST_WORKERS") or "2"
    return [python, "-m", "pytest", "tests", "lectures", "umirobot_edu/maths", "--doctest-modules",
            "--nbmake", "--nbmake-timeout=120", "-p", "no:cacheprovider", "-n", workers, "--dist", "loadgroup"
            ] + list(args)


def lab_argv(python: str, args: list[str]) -> list[str]:
    """The course launcher inside the venv (``python -m umirobot_edu lab ARGS``)."""
    return [python, "-m", "umirobot_edu", "lab"] + list(args)


# -- running things (one place, so the tests can record instead of run) ------------------------------
def call(argv: list[str], env: "dict[str, str] | None" = None, quiet: bool = False) -> None:
    """Run ``argv``; ``quiet`` sends its standard output to nowhere (its errors still show).

    Raises
    ------
    CommandFailed
        When it exits non-zero (the bash launcher stopped there too, ``set -e``).
    """
    sys.stdout.flush()  # our messages before the command's own output
    try:
        done = subprocess.run(argv, env=env, stdout=subprocess.DEVNULL if quiet else None)
    except OSError as exc:  # not found, not executable: bash said "command not found" and stopped (127)
        raise CommandFailed(argv, 127, "could not be started (%s)" % exc) from None
    if done.returncode != 0:
        raise CommandFailed(argv, done.returncode)


def query(argv: list[str]) -> "subprocess.CompletedProcess[str]":
    """Run ``argv`` for its output (text; errors discarded, as ``2>/dev/null`` did)."""
    return subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def replace_process(argv: list[str], os_name: "str | None" = None) -> int:
    """Become ``argv``: ``os.execv`` on POSIX (signals and the exit code are the command's own).

    Windows has no exec (its ``os.execv`` starts a new process and ends this
    one, so the console would get its prompt back while the command still
    runs): the command runs as a child, Ctrl-C is left to it (the console
    sends it to both), and its exit code is returned.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    if (os_name or os.name) == "nt":
        child = subprocess.Popen(argv)
        while True:
            try:
                return child.wait()
            except KeyboardInterrupt:
                continue  # the child got the same Ctrl-C: it decides whether to stop
    os.execv(argv[0], argv)
    raise AssertionError("os.execv returned")  # pragma: no cover  (it never does)


# -- the steps -----------------------------------------------------------------------------------------
def interpreter_problem(python: str) -> "str | None":
    """Why ``python`` (``$PYTHON``) cannot make the venv, or ``None`` if it is Python >= 3.10."""
    check = ("import sys; sys.exit(not (%d, %d) <= sys.version_info[:2] < (%d, %d))"
             % (MIN_PYTHON + END_PYTHON))
    try:
        if subprocess.run([python, "-c", check], stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL).returncode == 0:
            return None
        version = subprocess.run([python, "--version"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 text=True).stdout.strip()
    except OSError as exc:
        version = "none: %s" % exc
    return ("course: Python >= %d.%d is needed, below %d.%d (found: %s, from PYTHON=%s); set PYTHON=/path/to/python3.x"
            % (MIN_PYTHON[0], MIN_PYTHON[1], END_PYTHON[0], END_PYTHON[1], version or "no version", python))


def base_python() -> "tuple[str, bool]":
    """The interpreter that makes ``.venv`` (``$PYTHON``, else this one) and whether it must be checked.

    An empty ``$PYTHON`` counts as unset (bash's ``${PYTHON:-python3}``). The
    interpreter running this file passed the version check already.
    """
    chosen = os.environ.get("PYTHON") or ""
    if not chosen:
        return sys.executable, False
    found = shutil.which(chosen)
    same = found is not None and os.path.realpath(found) == os.path.realpath(sys.executable)
    return chosen, not same


class InstallLock:
    """An exclusive lock on :data:`LOCK` while ``.venv`` is set up (``with InstallLock(): ...``).

    ``flock`` on macOS and Linux, ``msvcrt.locking`` on Windows: the system drops
    either when the process ends, however it ends, so a killed install never
    leaves the course locked. ``note`` is called once if another process holds
    it (the wait is then as long as that install). ``platform`` is ``sys.platform``
    to lock as (default: this system's).
    """

    def __init__(self, path: str = LOCK, platform: "str | None" = None, note=None, poll_s: float = 0.5) -> None:
        self.path, self.platform, self.poll_s = path, platform, poll_s
        self.note = note or (lambda: print("course: another course.py is setting up %s; waiting for it to finish "
                                           "..." % VENV, flush=True))
        self._fh = None

    def __enter__(self) -> "InstallLock":
        self._fh = open(self.path, "a+b")
        try:
            if is_windows(self.platform):
                self._lock_windows()
            else:
                import fcntl
                try:
                    fcntl.flock(self._fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    self.note()
                    fcntl.flock(self._fh.fileno(), fcntl.LOCK_EX)
        except BaseException:
            self._fh.close()
            raise
        return self

    def _lock_windows(self) -> None:
        import msvcrt
        self._fh.seek(0)
        noted = False
        while True:
            try:
                msvcrt.locking(self._fh.fileno(), msvcrt.LK_NBLCK, 1)  # the file's first byte: one holder
                return
            except OSError:  # held by the other process (LK_LOCK would give up after 10 s)
                if not noted:
                    self.note()
                    noted = True
                time.sleep(self.poll_s)

    def __exit__(self, *exc) -> None:
        try:
            if is_windows(self.platform):
                import msvcrt
                self._fh.seek(0)
                msvcrt.locking(self._fh.fileno(), msvcrt.LK_UNLCK, 1)
            else:
                import fcntl
                fcntl.flock(self._fh.fileno(), fcntl.LOCK_UN)
        finally:
            self._fh.close()
            self._fh = None


def setup_venv(extra: str, platform: "str | None" = None) -> str:
    """Make ``.venv`` and install into it, one course.py at a time (:class:`InstallLock`); see :func:`_setup_venv`."""
    with InstallLock(platform=platform):
        return _setup_venv(extra, platform)


def _setup_venv(extra: str, platform: "str | None" = None) -> str:
    """Make ``.venv`` if it has no interpreter, install the package when the stamp says so.

    Parameters
    ----------
    extra : str
        The pip extra (``""``, ``"test"`` or ``"test,instructor"``).
    platform : str, optional
        ``sys.platform`` to lay the venv out for (default: this system's).

    Returns
    -------
    str
        The venv's interpreter (absolute, so Windows starts the right file).
    """
    python, check = base_python()
    if check:
        problem = interpreter_problem(python)
        if problem:
            raise SystemExit(problem)
    relative = venv_python(platform)
    if not (os.path.isfile(relative) and os.access(relative, os.X_OK)):
        call([python, "-m", "venv", VENV])
    spec = pip_spec(extra)
    # reinstall only when pyproject.toml changed or another extra is asked for
    try:
        with open("pyproject.toml", "rb") as fh:
            want = stamp_line(fh.read(), spec)
    except FileNotFoundError:
        raise SystemExit("course: pyproject.toml is missing in %s: run course.py from the course's folder "
                         "(a clone of the course repository)" % os.getcwd()) from None
    venv = os.path.abspath(relative)
    if not stamp_matches(STAMP, want):
        print("course: installing umirobot-edu%s into %s ..." % (" with [%s]" % extra if extra else "", VENV),
              flush=True)
        for argv in install_plan(venv, spec):
            call(argv)
        with open(STAMP, "a", encoding="utf-8", newline="\n") as fh:
            fh.write(want + "\n")
    return venv


def debian_installed(package: str) -> bool:
    """Whether dpkg says ``package`` is installed (``dpkg-query -W -f='${Status}'``)."""
    return "install ok installed" in query(["dpkg-query", "-W", "-f=${Status}", package]).stdout


def setup_debian(platform: "str | None" = None) -> None:
    """Install the Debian packages the tests need (as root), or say which are missing.

    Only on Linux with ``dpkg-query`` (Debian, Ubuntu, WSL): elsewhere one line
    says these tools are not installed here and the tests that need them skip.
    """
    platform = platform or sys.platform
    if not platform.startswith("linux"):
        print("course: the Debian tools the tests need (Chromium, the AVR toolchain, simavr, bubblewrap) are "
              "installed on Debian/Ubuntu Linux only; on %s the tests that need them will skip."
              % SYSTEM_NAMES.get(platform, platform), flush=True)
        return
    if shutil.which("dpkg-query") is None:
        print("course: no dpkg-query (this Linux is not Debian or Ubuntu), so these Debian packages are not "
              "checked: %s;\n        install their equivalents; tests that need them will skip."
              % " ".join(DEBIAN_PACKAGES), flush=True)
        return
    missing = [p for p in DEBIAN_PACKAGES if not debian_installed(p)]
    if not missing:
        return
    geteuid = getattr(os, "geteuid", None)  # POSIX only; a Linux always has it
    if geteuid is not None and geteuid() == 0:
        print("course: installing Debian packages: %s" % " ".join(missing), flush=True)
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        call(["apt-get", "update", "-qq"], env=env)
        call(["apt-get", "install", "-y", "-qq"] + missing, env=env, quiet=True)
    else:
        print("course: not root, so these tools are not installed: %s" % " ".join(missing))
        print("        (sudo apt-get install %s); tests that need them will skip." % " ".join(missing), flush=True)


def find_npm(platform: "str | None" = None) -> "str | None":
    """npm, if Node.js is installed: ``npm.cmd`` on Windows (the extensionless ``npm`` there is a sh script)."""
    if is_windows(platform):
        return shutil.which("npm.cmd") or shutil.which("npm.exe")
    return shutil.which("npm")


def setup_proxy(platform: "str | None" = None) -> None:
    """configurable-http-proxy (npm) for the demo hub and its tests, inside the venv."""
    names = ["configurable-http-proxy"]
    if is_windows(platform):
        names.insert(0, "configurable-http-proxy.cmd")  # what npm writes in .bin on Windows
    bin_dir = os.path.join(VENV, "node_modules", ".bin")
    if any(os.access(os.path.join(bin_dir, n), os.X_OK) and os.path.isfile(os.path.join(bin_dir, n))
           for n in names):
        return
    npm = find_npm(platform)
    if npm is None:
        print("course: npm (Node.js) not found, so configurable-http-proxy is not installed; "
              "the hub tests will skip.", flush=True)
        return
    print("course: installing configurable-http-proxy into %s ..." % os.path.join(VENV, "node_modules"), flush=True)
    call([npm, "install", "--prefix", VENV, "--no-save", "--no-fund", "--no-audit", "--loglevel=error",
          PROXY_PACKAGE], quiet=True)


def split_command(argv: list[str]) -> "tuple[str, list[str]]":
    """``(command, its arguments)``: a first word that is not an option names the command (default ``lab``)."""
    if argv and not argv[0].startswith("-"):
        return argv[0], list(argv[1:])
    return "lab", list(argv)


def main(argv: "list[str] | None" = None, root: "str | None" = None) -> int:
    """Run one course command; return its exit code (or never return: the command replaces this process).

    Parameters
    ----------
    argv : list of str, optional
        The command line after the program's name (default ``sys.argv[1:]``).
    root : str, optional
        The course folder (default: this file's); the commands run there.
    """
    refusal = python_too_old(sys.version_info, sys.executable)
    if refusal:
        print(refusal, file=sys.stderr)
        return 1
    command, args = split_command(sys.argv[1:] if argv is None else argv)
    if command not in ("lab", "test"):
        print(USAGE, file=sys.stderr)
        return 2
    os.chdir(root or os.path.dirname(os.path.abspath(__file__)))
    try:
        if command == "lab":
            return replace_process(lab_argv(setup_venv(LAB_EXTRA), args))
        setup_debian()
        python = setup_venv(extra_for_tests())
        setup_proxy()
        return replace_process(pytest_argv(python, args))
    except CommandFailed as exc:
        print(exc, file=sys.stderr)
        return exc.code


if __name__ == "__main__":
    sys.exit(main())

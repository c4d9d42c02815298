"""``umirobot-edu doctor``: check a student's set-up and say what to fix.

Each check is ``(name, ok, message)``; a failed check's message says what to
do. Checked: the Python version; the packages the course needs (the core,
the widget view's, JupyterLab) and the optional ones (cvxpy, for lecture 12's
modelling part: reported, never a failure); the course's files (a wheel's
install carries them, :mod:`umirobot_edu.course.course_files`); the meshcat
viewer starting; and every serial port, whether this user may open it.
"""
from __future__ import annotations

import argparse
import importlib.metadata
import os
import re
import subprocess
import sys

from umirobot_edu.course.course_files import CourseFilesError, course_root, missing_course_files

__all__ = ["NEEDED_EXTRAS", "OPTIONAL_EXTRAS", "requirements", "doctor_checks", "check_packages", "check_course_files", "check_viewer",
           "check_serial_ports", "cli", "main"]

#: the extras a student's course needs besides the core (the launcher installs them): a missing one fails
NEEDED_EXTRAS = ("lab",)
#: extra -> what it is for; a missing one is reported, not a failure
OPTIONAL_EXTRAS: dict[str, str] = {
    "cvxpy": "lecture 12's QP written in a modelling language (its quadprog parts run without it)",
}
INSTALL_HINT = "run the course's launcher again (python course.py), or pip install 'umirobot-edu[lab,cvxpy]'"
_EXTRA = re.compile(r"""extra\s*==\s*["']([A-Za-z0-9_.-]+)["']""")

Check = tuple[str, bool, str]


def requirements(dist: str = "umirobot-edu") -> dict[str, str | None]:
    """Distribution -> the extra that adds it (``None``: the core), from the installed package's metadata:
    pyproject.toml says it once, this reads it."""
    out: dict[str, str | None] = {}
    for line in importlib.metadata.requires(dist) or []:
        name = re.match(r"[A-Za-z0-9_.-]+", line).group(0)
        extra = _EXTRA.search(line)
        if extra is None or extra.group(1) in NEEDED_EXTRAS + tuple(OPTIONAL_EXTRAS):
            out.setdefault(name, extra.group(1) if extra else None)
    return out


def check_packages() -> list[Check]:
    """One check per distribution the course needs (its version, or how to add it); cvxpy's is only reported."""
    try:
        wanted = requirements()
    except importlib.metadata.PackageNotFoundError:
        return [("umirobot-edu", False, f"umirobot-edu itself is not installed: {INSTALL_HINT}")]
    checks: list[Check] = []
    for name, extra in wanted.items():
        try:
            checks.append((name, True, f"{name} {importlib.metadata.version(name)}"))
        except importlib.metadata.PackageNotFoundError:
            if extra in OPTIONAL_EXTRAS:
                checks.append((name, True, f"{name} is not installed (optional: {OPTIONAL_EXTRAS[extra]}); "
                                           f"to add it: pip install 'umirobot-edu[{extra}]'"))
            else:
                checks.append((name, False, f"{name} is missing: {INSTALL_HINT}"))
    return checks


def check_course_files() -> Check:
    """Whether the course's files are found and complete (the lectures, their checks, quizzes, firmware)."""
    try:
        root = course_root()
    except CourseFilesError as exc:
        return ("course", False, str(exc))
    missing = missing_course_files(root)
    if missing:
        return ("course", False, f"the course at {root} is incomplete: {'; '.join(missing)}. Install the course's "
                                 "wheel again, or name a complete clone with --course DIR")
    return ("course", True, f"the course's files: {root}")


def check_viewer() -> Check:
    """Start and close the meshcat viewer in a child process; ``("viewer", ok, message)``."""
    code = "from umirobot_edu.viz.viewer import Viewer\nv = Viewer()\nprint(v.web_url, v.mode)\nv.close()\n"
    try:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired:
        return ("viewer", False, "the meshcat viewer did not start within 60 s")
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["no message"])[-1]
        return ("viewer", False, f"the meshcat viewer failed to start: {last}")
    return ("viewer", True, f"the meshcat viewer starts ({out.stdout.strip().splitlines()[-1] if out.stdout.strip() else 'ok'})")


def check_serial_ports(ports=None, platform: str | None = None) -> list[Check]:
    """One ``("serial", ok, message)`` per serial port: can this user open it, and if not, how to fix it.

    ``ports`` (pyserial's ``list_ports.comports()`` by default) and ``platform``
    (``sys.platform``) are parameters so each system's advice is tested on any.
    """
    if ports is None:
        from serial.tools import list_ports

        ports = list(list_ports.comports())
    platform = platform or sys.platform
    if not ports:  # (the arms layer's port_names() says each system's names; the course layer cannot import it)
        return [("serial", True, "no serial ports found (fine without a kit; how the UNO's port is named on "
                                 "Windows, macOS and Linux: docs/serial-ports.md)")]
    out: list[Check] = []
    for p in ports:
        label = f"{p.device} ({p.description})"
        if platform.startswith("linux") and not os.access(p.device, os.R_OK | os.W_OK):
            out.append(("serial", False, f"{label}: you may not open it; add yourself to the dialout group: "
                                         "sudo usermod -aG dialout $USER, then log out and in again"))
        else:
            out.append(("serial", True, f"{label}: can be opened"))
    return out


def doctor_checks(start_viewer: bool = True) -> list[Check]:
    """Every check above, in order (the viewer's only when ``start_viewer``)."""
    ok_py = sys.version_info >= (3, 10)
    checks: list[Check] = [("python", ok_py, f"Python {sys.version.split()[0]}"
                            + ("" if ok_py else ": install Python >= 3.10"))]
    checks += check_packages()
    checks.append(check_course_files())
    if start_viewer:
        checks.append(check_viewer())
    checks += check_serial_ports()
    return checks


def cli(command: str, argv: list[str]) -> int:
    """The CLI's entry (``umirobot-edu doctor ...``)."""
    return main(argv)


def main(argv: list[str] | None = None) -> int:
    """``umirobot-edu doctor [--no-viewer]``: print each check; exit 1 if any failed."""
    parser = argparse.ArgumentParser(prog="umirobot-edu doctor")
    parser.add_argument("--no-viewer", action="store_true", help="skip starting the viewer")
    args = parser.parse_args(argv)
    checks = doctor_checks(start_viewer=not args.no_viewer)
    for _, ok, message in checks:
        print(f"[{'ok' if ok else 'FIX'}] {message}")
    bad = [c for c in checks if not c[1]]
    print("All good." if not bad else f"{len(bad)} thing(s) to fix, see [FIX] above.")
    return 0 if not bad else 1

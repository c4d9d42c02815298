"""Shared test set-up."""
import os
from pathlib import Path

import pytest

# notebooks under tests/ are grading fixtures (some deliberately broken), not lectures; the
# submissions' Python files are hostile on purpose and must never be imported by --doctest-modules
collect_ignore_glob = ["**/*.ipynb", "grading_submissions/*"]

IN_CI = os.environ.get("CI") == "true"

# The hubs this run starts give their users uids from a base of this process's own (its pid is unique while
# it runs): two runs on one machine, or a hub some earlier run left behind, never share a user's uid.
os.environ.setdefault("UMIROBOT_HUB_UID_BASE", str(1_000_000 + os.getpid() * 1000))


def require_tool(available: bool, what: str, install: str) -> None:
    """Skip on a laptop when a tool is missing; in CI that is a failure."""
    if available:
        return
    message = f"{what} is not available; install it with: {install}"
    if IN_CI:
        pytest.fail(f"CI must run this test: {message}")
    pytest.skip(message)


def require_chromium():
    """``(chromium's path, playwright's sync_playwright)``; without both, skip on a laptop and fail in CI."""
    import shutil

    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    require_tool(chromium is not None and sync_playwright is not None, "Chromium and Python Playwright",
                 "apt-get install -y chromium && pip install playwright")
    return chromium, sync_playwright


def working_tree_files(root: Path) -> list[str]:
    """The files of this checkout as they are now: tracked and untracked-but-not-ignored (relative, sorted).

    What a clean clone would hold once the change is committed: the wheel and the CRLF clone are built from it.
    """
    import subprocess

    listed = subprocess.run(["git", "-C", str(root), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                            capture_output=True, check=True).stdout.decode().split("\0")
    return sorted(p for p in listed if p and (root / p).is_file())  # a deleted, uncommitted file is not there


# -- the independent references: the only test dependencies a test may skip for, each with its reason ------
#: import name -> (why it may be missing, how to install it)
REFERENCE_LIBRARIES: dict[str, tuple[str, str]] = {
    "dqrobotics": ("DQ Robotics publishes pre-releases only, not always for the newest Python",
                   "pip install --pre dqrobotics"),
    "pinocchio": ("pinocchio's wheels (pin, cmeel) come late for a new Python and not at all for Windows "
                  "(pyproject.toml installs it only where it has them)", "pip install pin"),
}


def reference_library(module: str):
    """Import ``module`` (a module of a :data:`REFERENCE_LIBRARIES` entry), or skip saying why it is missing.

    In CI a missing reference fails, except pinocchio on Windows, which has no wheel.
    """
    import importlib
    import sys

    top = module.split(".")[0]
    if top not in REFERENCE_LIBRARIES:
        raise ValueError(f"{top} is not a reference library; only {sorted(REFERENCE_LIBRARIES)} may be missing")
    try:
        return importlib.import_module(module)
    except ImportError:
        why, install = REFERENCE_LIBRARIES[top]
        if IN_CI and not (top == "pinocchio" and sys.platform == "win32"):
            pytest.fail(f"CI must run this cross-check, but {top} is missing ({why}); {install}")
        pytest.skip(f"{top} is missing ({why}); {install}")


# -- where the run's time goes: printed at the end of every run (CI's log shows the hub test's time) --
_FILE_SECONDS: dict[str, float] = {}


#: what tests recorded as ``record_property("timing: WHAT", value)`` (tests/test_book.py's build), printed too
_TIMINGS: list[tuple[str, object]] = []


def pytest_runtest_logreport(report) -> None:
    path = report.nodeid.split("::", 1)[0]
    _FILE_SECONDS[path] = _FILE_SECONDS.get(path, 0.0) + report.duration
    if report.when == "call":
        _TIMINGS.extend((k, v) for k, v in report.user_properties if str(k).startswith("timing:"))


def pytest_terminal_summary(terminalreporter) -> None:
    if _TIMINGS:
        terminalreporter.write_sep("-", "timings the tests recorded")
        for key, value in _TIMINGS:
            terminalreporter.write_line(f"{key.removeprefix('timing:').strip()}: {value}")
    slowest = sorted(_FILE_SECONDS.items(), key=lambda item: -item[1])[:12]
    if slowest and sum(_FILE_SECONDS.values()) > 30:
        terminalreporter.write_sep("-", "seconds per test file (setup, call and teardown), slowest first")
        for path, seconds in slowest:
            terminalreporter.write_line(f"{seconds:8.1f}  {path}")


# -- two workers (./course test runs pytest -n 2 --dist loadgroup) -------------------------------------
def pytest_collection_modifyitems(config, items) -> None:
    """Each test file runs whole on one worker (its module fixtures are built once), and the hub's
    files all on the same one: they share one built student environment (a session fixture)."""
    for item in items:
        name = item.path.name
        item.add_marker(pytest.mark.xdist_group("hub" if name.startswith("test_hub") else name))


# -- every lecture figure audited (tests/figure_audit): its kernel draws with the auditing backend ----
FIGURE_AUDIT = Path(__file__).resolve().parent / "figure_audit"


class _FigureAudit:
    """For a notebook item only: the kernel nbmake starts inherits these variables; restored after."""

    def __init__(self) -> None:
        self._saved: dict[str, str | None] = {}

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_setup(self, item) -> None:
        if item.path.suffix != ".ipynb":
            return
        self._saved = {k: os.environ.get(k) for k in ("MPLBACKEND", "PYTHONPATH")}
        os.environ["MPLBACKEND"] = "module://umirobot_figure_audit"
        os.environ["PYTHONPATH"] = os.pathsep.join([str(FIGURE_AUDIT)] + [p for p in [self._saved["PYTHONPATH"]] if p])

    @pytest.hookimpl(trylast=True)
    def pytest_runtest_teardown(self, item) -> None:
        for key, value in self._saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        self._saved = {}


def pytest_configure(config) -> None:
    # a plugin, not a conftest hook: conftest hooks see only tests/ items, the lectures live in lectures/
    config.pluginmanager.register(_FigureAudit(), "umirobot-figure-audit")

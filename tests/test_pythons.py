"""Every Python the course supports (issue 24): the library's tests and lectures 08 and 12 on each.

The full suite runs on the Python that runs it; for every other version in
:data:`SUPPORTED` (pyenv's ``~/.pyenv/versions/3.X.*`` here) this makes a venv
beside the repository (``.venv-py3.X``, kept between local runs, reinstalled
when pyproject.toml changes), installs the course with its ``[test-core]``
extra and runs :data:`LIBRARY_TESTS` with the maths' doctests and the two
lectures under nbmake, with ``CI=true`` so that nothing skips for a missing
tool; only the reference libraries of ``tests/conftest.py``
(``REFERENCE_LIBRARIES``) may skip, and the run reports it. ``pyproject.toml``'s
classifiers name exactly these versions (``tests/test_layout.py``).
"""
from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import IN_CI, REFERENCE_LIBRARIES, require_tool

ROOT = Path(__file__).resolve().parents[1]
#: the Pythons the course is tested on (pyproject.toml's classifiers and requires-python say the same)
SUPPORTED = ("3.10", "3.11", "3.12", "3.13")
#: the library's tests (maths, control, arms, teleop, course): no browser, hub or grading sandbox
LIBRARY_TESTS = (
    "tests/test_quaternion.py", "tests/test_kinematics.py", "tests/test_urdf.py", "tests/test_joint_names.py",
    "tests/test_control.py", "tests/test_control_fast.py", "tests/test_control_limits.py",
    "tests/test_control_cvxpy.py", "tests/test_protocol.py", "tests/test_calibration.py", "tests/test_teleop.py",
    "tests/test_recording.py", "tests/test_selfcheck.py", "tests/test_course.py", "tests/test_layout.py",
)
LECTURES = ("lectures/08_dh_forward_kinematics.ipynb", "lectures/12_constrained_control_qp.ipynb")
INSTALL_TIMEOUT_S = 900
RUN_TIMEOUT_S = 900


def _yield_the_cpu() -> None:
    """Run at a lower priority (nice 10): these installs and runs share two cores with the main suite,
    whose timing-sensitive tests (grading fairness, serial pacing) must not be starved by them."""
    os.nice(10)


#: for every subprocess of this file, on systems that have nice (the Pythons here are pyenv's, POSIX)
NICE = {"preexec_fn": _yield_the_cpu} if hasattr(os, "nice") else {}


def pyenv_python(version: str) -> Path | None:
    """The newest ``~/.pyenv/versions/<version>.*`` interpreter, or ``None``."""
    root = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    found = sorted(root.glob(f"{version}.*/bin/python3"),
                   key=lambda p: tuple(int(x) for x in re.findall(r"\d+", p.parent.parent.name)))
    return found[-1] if found else None


def _venv(version: str, python: Path) -> Path:
    """``.venv-py<version>`` with the course and ``[test-core]`` installed (again when pyproject.toml changed)."""
    venv = ROOT / f".venv-py{version}"
    vpython = venv / "bin" / "python"
    stamp = venv / ".installed"
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()[:16] + " .[test-core]"
    if vpython.exists() and stamp.is_file() and stamp.read_text().strip() == want:
        return vpython
    subprocess.run([str(python), "-m", "venv", "--clear", str(venv)], check=True, timeout=INSTALL_TIMEOUT_S, **NICE)
    # --no-compile: the tests byte-compile only what they import (a third of the install's time, measured)
    subprocess.run([str(vpython), "-m", "pip", "install", "-q", "--no-compile", "--disable-pip-version-check",
                    "-e", ".[test-core]"], cwd=ROOT, check=True, timeout=INSTALL_TIMEOUT_S, **NICE)
    stamp.write_text(want + "\n")
    return vpython


@pytest.fixture(scope="module")
def venvs() -> dict[str, Path | None]:
    """Every other version's venv, made at once: the downloads and unpacking of one overlap another's."""
    from concurrent.futures import ThreadPoolExecutor

    found = {v: pyenv_python(v) for v in _other_versions()}
    with ThreadPoolExecutor(max_workers=len(found) or 1) as pool:
        made = {v: pool.submit(_venv, v, p) for v, p in found.items() if p is not None}
        return {v: made[v].result() if v in made else None for v in found}


def _other_versions() -> list[str]:
    here = f"{sys.version_info.major}.{sys.version_info.minor}"
    return [v for v in SUPPORTED if v != here]


def test_this_python_is_a_supported_one():
    assert f"{sys.version_info.major}.{sys.version_info.minor}" in SUPPORTED


@pytest.mark.parametrize("version", _other_versions())
def test_the_library_and_lectures_08_and_12_on(version, venvs):
    vpython = venvs[version]
    require_tool(vpython is not None, f"Python {version}", f"pyenv install {version}")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["CI"] = "true"  # nothing skips for a missing tool: only a reference library may (reported below)
    done = subprocess.run([str(vpython), "-m", "pytest", *LIBRARY_TESTS, *LECTURES, "umirobot_edu/maths",
                           "--doctest-modules", "--nbmake", "--nbmake-timeout=120", "-p", "no:cacheprovider",
                           "-q", "-rs", "-n", "0"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S, **NICE)
    tail = done.stdout[-4000:] + done.stderr[-2000:]
    assert done.returncode == 0, f"Python {version}:\n{tail}"
    summary = done.stdout.strip().splitlines()[-1]
    assert re.search(r"\d+ passed", summary), summary
    skips = [line for line in done.stdout.splitlines() if line.startswith("SKIPPED")]
    others = [s for s in skips if not any(name in s for name in REFERENCE_LIBRARIES)]
    assert not others, f"Python {version}: only a reference library may skip: {others}"
    if skips and IN_CI:  # reported, so a version without DQ Robotics or pinocchio is seen
        print(f"Python {version}: {skips}")
